"""What a law tracks and commands off its reference (motion/planner.py, control/actuation.py, §0.4, §1.6), offline.

* The Panda and the UR5e started at their usual home posture and 0.4 rad off the profile on
  every joint: no safety stop, peak effort within the limits, the profile reached by the
  transfer, then the late-window error of the shipped configs to a few per cent.
* The paper's runs (arm on the reference) are unchanged: no transfer, the profile itself.
* Anti-windup (§1.6): a run that saturates; with ``freeze`` the estimates stay exactly where
  they were in every saturated period, with ``none`` they wind up; both recover.
* Theorem 2 with a trajectory source: the residual of (I2) within tolerance along a
  5-waypoint JointTrajectory sent to the elastic arm (continuous variant, §5).
* The effort-rate limit and the gravity torque of the estimated model.
"""

import numpy as np
import pytest

from robot_hinf_control.motion import planner
from robot_hinf_control.motion import joint_trajectory as R
from robot_hinf_control.simulation.experiment import load_config, merge, resolved, score
from robot_hinf_control.control.conditions import GainError
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate

PANDA_HOME = [0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4]
UR5E_HOME = [0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]


def _setup(config, sim=None, controller=None, duration=None):
    over = {'sim': dict(sim or {}), 'controller': dict(controller or {})}
    sim_p, ctrl_p = resolved(merge(load_config(config), over), duration)
    return make_plant(sim_p), make_law(ctrl_p), sim_p


_BASE = {}


def _baseline(config):
    if config not in _BASE:
        plant, law, sim_p = _setup(config)
        res = simulate(plant, law, sim_p['duration'])
        _BASE[config] = (res, score(res, plant, law))
    return _BASE[config]


OFF_REFERENCE = [
    ('config/panda.yaml', PANDA_HOME),
    ('config/panda.yaml', 'offset'),
    ('config/ur5e.yaml', UR5E_HOME),
    ('config/ur5e.yaml', 'offset'),
]
AFTER_TRANSFER_S = 0.5  # the short run: the transfer and this much of the profile after it


def _started_off(config, start, full):
    """The shipped config with the arm started at ``start`` (its home posture, or 0.4 rad off
    the profile on every joint): the whole run (``full``) or its first T + AFTER_TRANSFER_S
    seconds (T: the transfer), which are the whole run's first samples exactly."""
    plant0, law0, _ = _setup(config)
    q_ref0 = law0.trajectory.eval_many(np.array([0.0]))[0][0]
    q0 = q_ref0 + 0.4 if start == 'offset' else np.array(start)
    plant, law, sim_p = _setup(config, sim={'initial_positions': q0.tolist()})
    ref, T = planner.initial_reference(law, 0.0, q0)
    assert 1.0 <= T < 5.0
    duration = sim_p['duration'] if full else min(T + AFTER_TRANSFER_S, sim_p['duration'])
    res = simulate(plant, law, duration)
    return res, score(res, plant, law), law, q0, T


def _check_the_transfer(res, m, law, q0, T):
    assert res.extra.get('diverged_at') is None, res.extra
    n = law.n
    # the reference starts where the arm is, at rest, and joins the profile after the transfer
    np.testing.assert_array_equal(res.ref[0, 0], q0)
    np.testing.assert_array_equal(res.ref[0, 1:], np.zeros((4, n)))
    after = res.t >= T
    assert after.sum() > 100
    np.testing.assert_array_equal(res.ref[after], law.trajectory.eval_many(res.t[after]))
    # effort within the limits, with room (the transfer may use half of each limit)
    peak = np.abs(res.u).max(axis=0)
    limit = law.effort_limit
    assert np.all(peak < 0.75 * limit), (peak / limit).round(3).tolist()
    # the transfer respects the planned velocity limits
    lim = planner.limits_for(law)
    assert np.all(np.abs(res.ref[:, 1]).max(axis=0) <= lim.velocity * (1 + 1e-6))
    # the dissipation inequality along the run (sampled data: the bound of §6.1)
    assert m.residual_max <= 1e-3 * max(m.v0, 1.0)


@pytest.mark.parametrize('config, start', OFF_REFERENCE)
def test_urdf_arm_started_off_the_reference(config, start):
    """Before: the Panda tripped the safety stop at 0.002 s from its home posture and stopped
    for offsets >= 0.05 rad; the UR5 (the URDF before the UR5e's) saturated at 0.05 rad and
    stopped at 0.1. The transfer and AFTER_TRANSFER_S s of the profile (the prefix of the
    shipped run; the whole run is the slow test below)."""
    _check_the_transfer(*_started_off(config, start, full=False))


@pytest.mark.slow
@pytest.mark.parametrize('config, start', OFF_REFERENCE)
def test_urdf_arm_started_off_the_reference_ends_like_the_shipped_run(config, start):
    """The whole shipped run (10 s, about 1 ms per step of Python and Pinocchio): the transfer
    as above, then the late-window error is the shipped config's to a few per cent."""
    res, m, law, q0, T = _started_off(config, start, full=True)
    _check_the_transfer(res, m, law, q0, T)
    _, m0 = _baseline(config)
    assert abs(m.e1_norm_rms_window / m0.e1_norm_rms_window - 1) < 0.03, (
        m.e1_norm_rms_window,
        m0.e1_norm_rms_window,
    )


def test_paper_start_on_the_reference_has_no_transfer():
    """The paper's arm starts at the profile's first point (its velocity differs: the law's
    job): the reference object is the profile itself, so the run is the paper's bit for bit."""
    plant, law, _ = _setup('config/paper_rigid.yaml')
    ref, T = planner.initial_reference(law, 0.0, plant.initial_state()[:2])
    assert T == 0.0
    t = np.arange(0, 10001) * 1e-3
    np.testing.assert_array_equal(ref.eval_many(t), law.trajectory.eval_many(t))


def test_hold_and_trajectory_sources_hold_the_measured_position():
    plant, law, _ = _setup('config/paper_rigid.yaml', controller={'reference.source': 'hold'})
    q = np.array([0.3, -0.4])
    ref, T = planner.initial_reference(law, 2.0, q)
    r = ref.eval_many(np.array([2.0, 5.0, 100.0]))
    np.testing.assert_array_equal(r[:, 0], np.tile(q, (3, 1)))
    assert not np.any(r[:, 1:])


def test_profile_outside_the_urdf_limits_is_refused():
    plant, law, _ = _setup('config/panda.yaml')
    p = dict(law.params)
    p['trajectory.offset'] = [0.0, -0.3, 0.0, -0.2, 0.0, 2.0, 0.8]  # joint 4 up to 0.1 > -0.07 - margin
    with pytest.raises(GainError, match='panda_joint4'):
        planner.check_reference_params(make_law(p))


def test_gravity_torque_is_the_model_gravity():
    """g(q, theta) = Y(q, 0, 0, 0) theta: the closed form's g(q) with theta = a, and the
    URDF model's gravity (Pinocchio) with the nominal standard parameters."""
    from robot_hinf_control.model.dynamics import gravity

    plant, law, _ = _setup('config/paper_rigid.yaml')
    q = np.array([0.3, -1.1])
    np.testing.assert_allclose(
        planner.gravity_torque(law, q, law.nominal.a), gravity(q, law.nominal.a), rtol=1e-13
    )
    np.testing.assert_allclose(planner.gravity_torque(law, q, law.thhat0), gravity(q, law.thhat0), rtol=1e-13)
    plant, law, _ = _setup('config/panda.yaml')
    q = np.array(PANDA_HOME)
    np.testing.assert_allclose(
        planner.gravity_torque(law, q, law.nominal_theta), law.robot.gravity(q), rtol=1e-9, atol=1e-9
    )


def _saturating(anti_windup):
    """A heavy payload for one second: 120 / 30 N m more load on the paper arm, whose
    actuators are limited to 200 / 60 N m (gravity alone takes 122.6 / 24.5): the commands
    saturate for about a second and the arm sags until recapture_error re-plans. The
    recapture's own cap on the update (recapture_adaptation, RL) is off: this compares the
    anti-windup rules alone."""
    lim = [200.0, 60.0]
    plant, law, _ = _setup(
        'config/paper_rigid.yaml',
        sim={
            'disturbance.profile': 'steps',
            'disturbance.amplitude': [120.0, 30.0],
            'disturbance.t_start': 1.0,
            'disturbance.t_end': 2.0,
            'effort_limit': lim,
        },
        controller={
            'effort_limit': lim,
            'anti_windup': anti_windup,
            'recapture_error': 0.5,
            'recapture_adaptation': 'on',
        },
    )
    res = simulate(plant, law, 8.0)
    sat = np.any(np.abs(res.u) >= law.effort_limit * (1 - 1e-12), axis=1)
    return res, law, sat


def test_anti_windup_freezes_the_estimates_while_saturated():
    """Measured (README): freeze saturates 0.91 s, the estimates move by 22 (max entry) over
    the saturated stretch against 5607 without the rule, which then saturates until the end."""
    res_f, law, sat_f = _saturating('freeze')
    res_n, _, sat_n = _saturating('none')
    assert res_f.extra.get('diverged_at') is None and res_n.extra.get('diverged_at') is None
    assert 0.5 < sat_f.sum() * 1e-3 < 1.5, sat_f.sum()  # it does saturate, about a second
    k = np.flatnonzero(sat_f[:-1])
    # freeze: the update of every saturated period is dropped, so th_{k+1} = th_k there
    np.testing.assert_array_equal(res_f.thhat[k + 1], res_f.thhat[k])
    drift_f = np.abs(res_f.thhat[k[-1]] - res_f.thhat[k[0]]).max()
    kn = np.flatnonzero(sat_n)
    drift_n = np.abs(res_n.thhat[kn[-1]] - res_n.thhat[kn[0]]).max()
    # none: the estimates integrate the rate of a torque that was not applied (wind-up)
    assert drift_n > 50 * drift_f, (drift_n, drift_f)
    # the frozen estimates recover; the wound-up ones keep the arm saturated
    late = res_f.t > 6.0
    e_f = np.abs(res_f.e1[late]).max()
    e_n = np.abs(res_n.e1[late]).max()
    assert e_f < 0.1 < e_n, (e_f, e_n)
    assert not sat_f[res_f.t > 3.0].any() and sat_n[res_n.t > 6.0].mean() > 0.5
    # the arm was recaptured instead of chased: no error beyond recapture_error
    assert np.abs(res_f.e1).max() <= law.params['recapture_error'] + 1e-3
    assert res_f.extra['recaptures']


def test_effort_rate_limit_bounds_every_change():
    plant, law, _ = _setup('config/paper_rigid.yaml', controller={'effort_rate_limit': 200.0})
    res = simulate(plant, law, 2.0)
    du = np.abs(np.diff(res.u, axis=0))
    assert du.max() <= 200.0 * 1e-3 * (1 + 1e-12)
    plant0, law0, _ = _setup('config/paper_rigid.yaml')
    res0 = simulate(plant0, law0, 2.0)
    assert np.abs(np.diff(res0.u, axis=0)).max() > 0.4  # the limit does act on this run


def test_theorem2_with_a_trajectory_source_keeps_the_bound():
    """A 5-waypoint trajectory spliced into a hold on the elastic arm; the continuous variant
    with the slack of §5: R(t) + S(t) = 0 up to integration error, so R <= tol along a reference
    built by the trajectory machinery (C^4 at every knot, §0.4)."""
    plant, law, sim_p = _setup(
        'config/elastic.yaml',
        sim={'disturbance.profile': 'paper'},
        controller={'reference.source': 'trajectory'},
    )
    x0 = plant.initial_state()
    ref, _ = planner.initial_reference(law, 0.0, x0[:2])
    pts = [
        (0.5, [0.05, 0.0], [], []),
        (1.0, [0.1, -0.05], [], []),
        (1.5, [0.05, 0.05], [], []),
        (2.0, [0.0, 0.1], [], []),
        (2.5, [0.0, 0.0], [], []),
    ]
    info = planner.apply_trajectory(law, ref, 0.2, ['joint1', 'joint2'], pts)
    assert info['t_end'] >= 2.7 - 1e-9
    res = simulate(plant, law, 3.5, variant='continuous', reference=ref)
    m = score(res, plant, law)
    assert res.extra.get('diverged_at') is None
    r = ref.eval_many(res.t)
    np.testing.assert_array_equal(res.ref, r)
    # the trajectory was tracked: the waypoints are passed
    for ts, q, _, _ in pts:
        k = int(round((0.2 + ts) * 1000))
        np.testing.assert_allclose(r[k, 0], q, atol=1e-9)
    assert np.abs(res.e1).max() < 0.2
    assert m.residual_max <= 1e-4 * m.v0, (m.residual_max, m.v0)


def test_trajectory_refusals_leave_the_reference_alone():
    plant, law, _ = _setup('config/panda.yaml', controller={'reference.source': 'trajectory'})
    q = np.array(PANDA_HOME)
    ref, _ = planner.initial_reference(law, 0.0, q)
    v = ref.version
    names = list(law.joint_names)
    bad = {
        'unknown_joint': (names[:-1] + ['elbow'], [(1.0, q.tolist(), [], [])]),
        'missing_joint': (names[:-1], [(1.0, q[:-1].tolist(), [], [])]),
        'non_finite': (names, [(1.0, np.r_[np.nan, q[1:]].tolist(), [], [])]),
        'time_not_increasing': (names, [(1.0, q.tolist(), [], []), (1.0, q.tolist(), [], [])]),
        'position_limit': (names, [(1.0, (q + [0, 0, 0, 3.0, 0, 0, 0]).tolist(), [], [])]),
    }
    for kind, (nm, pts) in bad.items():
        with pytest.raises(R.TrajectoryError) as exc:
            planner.apply_trajectory(law, ref, 0.5, nm, pts)
        assert exc.value.kind == kind, (kind, exc.value.kind, str(exc.value))
        assert ref.version == v
    np.testing.assert_array_equal(ref.evaluate(3.0)[0], q)
