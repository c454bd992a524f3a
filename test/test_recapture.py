"""A stalled controller, offline (simulate_stepwise with ``stall``; control-law.md §0.4 R3).

The paper arm tracks its sine, the controller is silent for 3 s (the sim holds the last
command for command_timeout, then zero effort: the arm falls 3-7 rad and moves at up to
14 rad/s), then recaptures from the measured position and velocity. The stall starts are the
ones where the recapture without the brake and the freeze ran the arm away or saturated it
for seconds (bench/bench_stall_recovery.py sweeps them all).
"""

import numpy as np
import pytest

from robot_hinf_control.simulation.experiment import load_config, merge, resolved
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate_stepwise

from ros_fixtures import ROOT

CONFIG = f'{ROOT}/config/paper_rigid.yaml'


def stalled(t0, adaptation='rate_limited', length=3.0, after=5.0):
    cfg = merge(load_config(CONFIG), {'controller': {'recapture_adaptation': adaptation}})
    sim_p, ctrl_p = resolved(cfg, None)
    plant, law = make_plant(sim_p), make_law(ctrl_p)
    return simulate_stepwise(plant, law, t0 + length + after, stall=(t0, length)), law


@pytest.mark.parametrize('t0', [3.0, 4.0, 6.5])
def test_a_fallen_arm_is_braked_and_brought_back_within_3_s(t0):
    res, law = stalled(t0)
    assert res.extra.get('diverged_at') is None, res.extra
    t, e = res.t, res.e1
    (t_r,) = res.extra['recaptures']
    assert t0 + 3.0 <= t_r < t0 + 3.0 + 2e-3
    assert np.max(np.abs(e[(t >= t0) & (t < t_r)])) > 2.5  # the arm did fall
    after = t >= t_r
    lim = np.asarray(law.effort_limit, float)
    saturated = np.mean(np.any(np.abs(res.u[after]) >= lim * (1 - 1e-12), axis=1))
    assert saturated < 0.1, saturated
    # the criterion: |e1| < 0.05 rad within 3 s of the resume, and from then on
    assert np.max(np.abs(e[t >= t_r + 3.0])) < 0.05
    # over the brake and transfer the estimates move at most 2 |thhat0| per second
    cap = 2.0 * float(np.linalg.norm(law.thhat0))
    k = np.flatnonzero(after & (t < t_r + 1.0))
    speed = np.linalg.norm(np.diff(res.thhat[k], axis=0), axis=1) / law_dt(res)
    assert speed.max() <= cap * (1 + 1e-9), (speed.max(), cap)
    assert speed.max() > 0.5 * cap  # limited, not frozen


def law_dt(res):
    return (res.t_ns[1] - res.t_ns[0]) * 1e-9


def test_frozen_estimates_track_the_transfer_back_too_loosely():
    """recapture_adaptation freeze: safe (no runaway, no saturation) but the paper arm's
    estimates are poor, and |e1| is still above 0.05 rad 3 s after this resume."""
    res, law = stalled(4.0, 'freeze')
    assert res.extra.get('diverged_at') is None
    (t_r,) = res.extra['recaptures']
    th_r = res.thhat[np.argmax(res.t >= t_r)]
    win = (res.t >= t_r) & (res.t < t_r + 1.0)
    assert np.array_equal(res.thhat[win], np.broadcast_to(th_r, res.thhat[win].shape))
    assert np.max(np.abs(res.e1[res.t >= t_r + 3.0])) > 0.05


def test_learning_from_the_stall_transient_winds_the_estimates_up():
    """The same stall with recapture_adaptation on: the Theorem 1 update driven by the
    recapture's transient winds the estimates up until the saturated arm spins away (what the
    freeze prevents)."""
    res, law = stalled(6.5, 'on')
    assert res.extra.get('diverged_at') is not None or np.max(np.abs(res.e1[res.t >= res.t[-1] - 1.0])) > 1.0


def test_an_arm_moving_at_the_first_state_is_braked_first_offline_as_in_the_node():
    """The first state of a run may find the arm falling (a realtime sim that started before the
    controller's subscription was discovered): the reference starts at the measured velocity,
    brakes, transfers (R3), adapting (a first plan is not guarded: frozen at thhat0 the
    estimates hold half the arm's weight), and the compiled loop (simulate) and the node's step
    order (simulate_stepwise) agree."""
    from robot_hinf_control.simulation.simulate import simulate

    over = {'sim': {'initial_positions': [0.3, -0.5], 'initial_velocities': [-3.0, 4.0]}}
    sim_p, ctrl_p = resolved(merge(load_config(CONFIG), over), 6.0)
    runs = [f(make_plant(sim_p), make_law(ctrl_p), 6.0) for f in (simulate, simulate_stepwise)]
    for res in runs:
        assert res.extra.get('diverged_at') is None
        np.testing.assert_array_equal(res.ref[0, 0], [0.3, -0.5])
        np.testing.assert_array_equal(res.ref[0, 1], [-3.0, 4.0])
        assert np.max(np.abs(res.e1[res.t >= 5.0])) < 0.05
        lim = np.asarray(make_law(ctrl_p).effort_limit, float)
        assert np.mean(np.any(np.abs(res.u) >= lim * (1 - 1e-12), axis=1)) < 0.1
        assert not np.allclose(res.thhat[100], res.thhat[0])  # adapting from the start
    np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=0, atol=1e-9)


def test_frozen_initial_estimates_would_drop_the_arm():
    """Why a first plan adapts: the same start with the estimates held at thhat0 (half the
    true parameters) the whole time cannot hold the arm's weight: it hangs 0.9 rad below its
    reference (with the adaptation frozen over the transfer only, it fell and spun away)."""
    over = {
        'sim': {'initial_positions': [0.2, 0.2], 'initial_velocities': [1.0, -1.0]},
        'controller': {'adaptation_gain': [1e-12]},
    }
    sim_p, ctrl_p = resolved(merge(load_config(CONFIG), over), 4.0)
    res = simulate_stepwise(make_plant(sim_p), make_law(ctrl_p), 4.0)
    assert res.extra.get('diverged_at') is not None or np.max(np.abs(res.e1[-500:])) > 0.5
    sim_p, ctrl_p = resolved(merge(load_config(CONFIG), {'sim': over['sim']}), 4.0)
    res = simulate_stepwise(make_plant(sim_p), make_law(ctrl_p), 4.0)
    assert res.extra.get('diverged_at') is None and np.max(np.abs(res.e1[-500:])) < 0.05
