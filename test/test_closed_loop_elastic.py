"""Closed-loop verification of Theorem 2 on the elastic arm (control-law.md §6.4), through the
same simulator, plant and Law objects as the offline runs and the nodes."""

import numpy as np
import pytest

from robot_hinf_control.simulation.experiment import load_config, resolved, score
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate

CFG = load_config('config/elastic.yaml')


def weights(gamma):
    c3, c4 = (100.0, 0.1) if gamma >= 0.3 else (10.0, 1e-3)
    return {'gamma': gamma, 'c3': c3, 'c4': c4, 'alpha4': 0.3 * c3, 'alpha5': 0.15 * c4}


# §6.4 is the law without actuator limits (the gamma = 0.1 row peaks at 613 N m, beyond the
# nodes' default (300, 150) N m): the verification runs switch the limits off.
NO_LIMIT = {'effort_limit': [0.0]}


def run(ctrl=None, sim=None, variant='continuous', duration=10.0):
    s, c = resolved(
        {
            'sim': {**CFG['sim'], **NO_LIMIT, **(sim or {})},
            'controller': {**CFG['controller'], **NO_LIMIT, **(ctrl or {})},
        },
        duration,
    )
    plant, law = make_plant(s), make_law(c)
    res = simulate(plant, law, duration, variant)
    return res, score(res, plant, law)


# gamma -> (rms/max |e1| on [5, 10] with w, without w, L2, peak |u|), spec §6.4
ROWS = {
    1.0: ((0.0311, 0.0606), (0.0054, 0.0089), 0.019, 166),
    0.3: ((0.0261, 0.0554), (0.0060, 0.0099), 0.013, 164),
    0.1: ((0.0144, 0.0313), (0.0052, 0.0092), 0.006, 613),
}


@pytest.mark.parametrize('gamma', sorted(ROWS))
def test_section_6_4_figures_continuous(gamma):
    with_w, without_w, l2, peak = ROWS[gamma]
    _, m = run(weights(gamma))
    _, m0 = run(weights(gamma), {'disturbance.profile': 'none'})
    assert m.diverged_at is None
    assert m.e1_norm_rms_window == pytest.approx(with_w[0], rel=0.03)
    assert m.e1_norm_max_window == pytest.approx(with_w[1], rel=0.03)
    # undisturbed figures are a few mrad and sensitive to details: factor 1.5 (spec tolerance)
    assert without_w[0] / 1.5 < m0.e1_norm_rms_window < without_w[0] * 1.5
    assert m.l2_ratio == pytest.approx(l2, rel=0.1)
    assert m.effort_peak_abs == pytest.approx(peak, rel=0.02)
    # dissipation residual: 0 up to integration error against V(0) ~ 1e8
    assert m.v0 == pytest.approx(1.0357e8, rel=2e-3) if gamma >= 0.3 else m.v0 > 1e7
    assert m.residual_max <= 1e-8 * m.v0


def test_section_6_1_sampled_elastic_figures():
    """Sampled variant at gamma = 1: 0.0326/0.0627 with w, 0.0038/0.0062 without (§6.1)."""
    _, m = run(variant='sampled')
    _, m0 = run(sim={'disturbance.profile': 'none'}, variant='sampled')
    assert m.e1_norm_rms_window == pytest.approx(0.0326, rel=0.02)
    assert m.e1_norm_max_window == pytest.approx(0.0627, rel=0.02)
    assert m0.e1_norm_rms_window == pytest.approx(0.0038, rel=0.05)
    assert m.residual_max <= 1e-3 * m.v0


def test_link_error_goes_to_zero_without_disturbance():
    """With w = 0, (D) gives int_0^T |z|^2 <= V(0): z is in L2 with a bounded derivative, so
    z -> 0 (Barbalat). The decay is slow (the 105 estimates keep adapting): checked on the
    windowed peaks and, with exact initial estimates (V(0) = 0.58), on the L2 bound itself."""
    res, m = run({'initial_estimate_scale': 1.0}, {'disturbance.profile': 'none'}, 'continuous', 30.0)
    assert m.v0 == pytest.approx(0.578, abs=0.01)
    assert m.int_z2 <= m.v0
    e = np.linalg.norm(res.e1, axis=1)
    peaks = [np.max(e[(res.t >= a) & (res.t < a + 5)]) for a in range(0, 30, 5)]
    assert all(b < a for a, b in zip(peaks, peaks[1:]))
    assert peaks[-1] < 0.3 * peaks[0]
    res, _ = run(sim={'disturbance.profile': 'none'}, variant='sampled', duration=30.0)
    e = np.linalg.norm(res.e1, axis=1)
    assert np.max(e[res.t > 25]) < 0.25 * np.max(e[res.t < 5])


def test_estimates_keep_their_constraints_along_the_run():
    res, _ = run(variant='sampled')
    from robot_hinf_control.control.elastic_law import TH4, TH6

    th = res.thhat
    assert np.all(th[:, 7:9] >= 200.0)  # thhat2 >= delta/2
    for o in (TH4, TH6):
        assert np.all(th[:, o] >= 2.0 - 1e-12)  # D: s1 >= alpha^2
        assert np.all(th[:, o] - th[:, o + 1] >= 2.0 - 1e-12)  # s1 - s2 >= alpha^2


def test_rigid_law_on_the_elastic_arm_fails():
    """The common shortcut: Theorem 1 applied as if the joints were rigid. It destabilises
    the elastic modes; Theorem 2 on the same plant tracks to a few centiradians."""
    _, rigid = run({'law': 'adaptive_hinf', 'adaptation_gain': [200.0], 'gamma': 0.1}, variant='sampled')
    _, thm2 = run(variant='sampled')
    assert rigid.diverged_at is not None and rigid.diverged_at < 2.0
    assert thm2.diverged_at is None and thm2.e1_norm_max_window < 0.07


def test_motor_pd_baseline_runs():
    _, m = run({'law': 'motor_pd'}, variant='sampled')
    assert m.diverged_at is None
    assert m.residual_max is None  # a PD has no storage function
    assert m.e1_norm_max_window < 0.2


def test_bad_elastic_configuration_is_refused():
    from robot_hinf_control.control.conditions import GainError

    base = resolved(CFG)[1]
    with pytest.raises(GainError, match='six adaptation gains'):
        make_law({**base, 'adaptation_gain': [200.0]})
    with pytest.raises(GainError, match='c3 > 0'):
        make_law({**base, 'c3': 0.0})
    with pytest.raises(GainError, match='mu1'):
        make_law({**base, 'alpha2': 3.0})
    with pytest.raises(GainError, match='delta'):
        make_law({**base, 'initial_estimate_scale': 0.1})  # thhat2(0) = 100 < delta/2 = 200
