"""Reference trajectories (analytic derivatives) and disturbance profiles (§0.3, §6.1)."""

import numpy as np
import pytest

from robot_hinf_control.model.disturbance import PROFILES, make_disturbance, window
from robot_hinf_control.motion.profiles import make_trajectory

SPECS = [
    {'type': 'sine'},
    {
        'type': 'sine',
        'amplitude': [0.2, -0.1],
        'frequency': [1.0, 3.0],
        'phase': [0.3, 1.0],
        'offset': [0.5, 0.0],
    },
    {'type': 'quintic', 'start': [0.0, 0.2], 'goal': [1.0, -0.3], 't0': 0.5, 'duration': 2.0},
    {'type': 'sum_of_sines', 'amplitudes': [0.05, 0.03, 0.02], 'frequencies': [1.0, 2.7, 5.1]},
]


@pytest.mark.parametrize('spec', SPECS)
def test_derivatives_are_consistent(spec):
    traj = make_trajectory(spec)
    t = np.linspace(0.6, 2.4, 37)  # inside the quintic's motion
    h = 1e-5
    a = traj.eval_many(t)
    ap = traj.eval_many(t + h)
    am = traj.eval_many(t - h)
    for k in range(4):
        fd = (ap[:, k] - am[:, k]) / (2 * h)
        scale = max(1.0, np.max(np.abs(a[:, k + 1])))
        np.testing.assert_allclose(a[:, k + 1], fd, atol=2e-5 * scale)


def test_paper_reference():
    ref = make_trajectory({}).eval_many(np.array([0.0, 0.3]))
    for k in range(5):
        np.testing.assert_allclose(
            ref[:, k, 0], 0.1 * 2**k * np.sin(2 * np.array([0.0, 0.3]) + k * np.pi / 2), atol=1e-15
        )
    np.testing.assert_allclose(ref[0, 1], [0.2, 0.2])


def test_quintic_is_at_rest_at_both_ends():
    traj = make_trajectory(
        {'type': 'quintic', 'start': [0.1, 0.2], 'goal': [0.7, -0.4], 't0': 1.0, 'duration': 2.0}
    )
    a = traj.eval_many(np.array([0.0, 1.0, 3.0, 5.0]))
    np.testing.assert_allclose(a[0, 0], [0.1, 0.2])
    np.testing.assert_allclose(a[-1, 0], [0.7, -0.4])
    np.testing.assert_allclose(a[:, 1:3], 0.0, atol=1e-12)


def test_unknown_trajectory_refused():
    # the table's choices refuse it, naming the parameter and what it may be
    with pytest.raises(ValueError, match=r"trajectory\.type' must be one of sine, quintic"):
        make_trajectory({'type': 'spiral'})


def test_paper_profile_energy_matches_spec():
    t = np.arange(0, 100001) * 1e-4
    w = make_disturbance({'profile': 'paper'}, 2).eval_many(t)
    assert np.trapezoid((w**2).sum(1), t) == pytest.approx(386.24, abs=0.01)
    w = make_disturbance({'profile': 'paper'}, 4).eval_many(t)
    assert np.trapezoid((w**2).sum(1), t) == pytest.approx(505.99, abs=0.01)


def test_window_is_c1_with_raised_cosine_edges():
    t = np.linspace(0, 4, 40001)
    win = window(t, 1.0, 3.0)
    assert win[0] == 0 and win[-1] == 0 and win[20000] == 1.0
    d = np.diff(win) / np.diff(t)
    # |second derivative| <= (pi/0.1)^2/2 = 493.5, so steps of 1e-4 change d by <= 0.05;
    # a kink (e.g. a linear ramp edge) would jump by ~10.
    assert np.max(np.abs(np.diff(d))) < 0.06
    assert np.max(d) == pytest.approx(np.pi / 0.2, rel=1e-3)


@pytest.mark.parametrize('profile', PROFILES)
def test_profiles_are_square_integrable_and_seeded(profile):
    spec = {'profile': profile, 'amplitude': [3.0, 2.0], 't_start': 1.0, 't_end': 6.0, 'seed': 7}
    t = np.arange(0, 12001) * 1e-3
    w = make_disturbance(spec, 2).eval_many(t)
    assert np.all(np.isfinite(w))
    outside = (t < 1.0) | (t > 9.0 if profile == 'paper' else t > 6.0)
    np.testing.assert_array_equal(w[outside], 0.0)
    if profile != 'none':
        assert np.sum(w**2) > 0
    again = make_disturbance(spec, 2).eval_many(t)
    np.testing.assert_array_equal(w, again)


def test_noise_seed_changes_the_signal():
    t = np.arange(0, 5001) * 1e-3
    a = make_disturbance({'profile': 'noise', 'seed': 1}, 2).eval_many(t)
    b = make_disturbance({'profile': 'noise', 'seed': 2}, 2).eval_many(t)
    assert np.max(np.abs(a - b)) > 0.1


def test_bad_disturbance_refused():
    with pytest.raises(ValueError, match=r"disturbance\.profile' must be one of none, paper"):
        make_disturbance({'profile': 'earthquake'}, 2)
    with pytest.raises(ValueError, match='t_end'):
        make_disturbance({'profile': 'steps', 't_start': 3.0, 't_end': 3.1}, 2)
