"""The consistent geometry and the projection run in the nodes as offline (control-law.md
§7.6, §7.7): a lockstep sim + controller on the Panda with ``adaptation_geometry:
consistent`` and ``adaptation_robust: projection`` publish the estimates of
``simulate()`` bit for bit. The controller node steps the estimates by
thhat + dt * rate and calls ``post_step`` (docs/architecture.md), the offline loop the same,
so the safeguard (SG) and the retraction act identically; the estimates stay consistent and
in the ball. Real processes over DDS.
"""

import signal

import numpy as np

from ros_fixtures import WAIT_S, NodeProcess, shared_probe, split_commands, write_params
from test_nodes import CTRL, SIM, _no_traceback, _wait_matched
from test_urdf_nodes import CTRL_P, SIM_P, _stamps

from robot_hinf_control.control import geometry as G

BOUND = 0.5  # thhat(0) = theta_c / 2 starts on the sphere: the projection acts at once
# (for the first periods, until the estimates turn inwards)
CONSISTENT_P = dict(
    CTRL_P, adaptation_geometry='consistent', adaptation_robust='projection', adaptation_bound=BOUND
)


def test_consistent_projected_estimates_over_the_graph_equal_offline(tmp_path):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from robot_hinf_control.control.laws import make_law
    from robot_hinf_control.model.plant import make_plant
    from robot_hinf_control.simulation.simulate import simulate

    plant = make_plant(SIM_P)
    law = make_law(CONSISTENT_P)
    res = simulate(plant, law, SIM_P['duration'], 'sampled')
    n = res.t_ns.size
    c = law.nominal_theta
    d = res.thhat - c
    dist = np.sqrt(np.sum(d * d / law.adapt, axis=1) / np.sum(c * c / law.adapt))
    assert dist.max() <= BOUND * (1 + 1e-12) and np.sum(dist > BOUND * (1 - 1e-9)) >= 5
    assert all(G.consistent(G.bodies(th, 7)).all() for th in res.thhat)

    cfg = write_params(tmp_path / 'p.yaml', sim=SIM_P, controller=CONSISTENT_P)
    probe = shared_probe()
    topics = ['effort_commands', 'joint_states', 'controller/parameter_estimates']
    sim = ctrl = None
    try:
        subs = [
            probe.subscribe(Float64MultiArray if t == 'effort_commands' else JointState, t) for t in topics
        ]
        sim = NodeProcess(SIM, tmp_path / 'sim.log', cfg)
        assert _wait_matched([subs[1]]), sim.log()
        ctrl = NodeProcess(CTRL, tmp_path / 'ctrl.log', cfg)
        assert _wait_matched(subs[:1]), ctrl.log()
        assert sim.wait(WAIT_S) == 0, sim.log()
        assert probe.wait_for(lambda: all(len(probe.messages(t)) >= n for t in topics)), [
            len(probe.messages(t)) for t in topics
        ]
        assert ctrl.stop(signal.SIGINT) == 0, ctrl.log()
        _no_traceback(ctrl)
        _no_traceback(sim)
        assert 'estimate_rejected' not in ctrl.log()
    finally:
        for p in (sim, ctrl):
            if p is not None:
                p.stop()
        probe.close()

    js, cmd, est = (probe.messages(t) for t in topics[1:2] + topics[:1] + topics[2:])
    cmd, _, _ = split_commands(cmd)
    assert len(js) == len(cmd) == len(est) == n
    np.testing.assert_array_equal(_stamps(est), res.t_ns)
    np.testing.assert_array_equal(np.array([m.position for m in est]), res.thhat)
    np.testing.assert_array_equal(np.array([m.data for m in cmd]), res.u)
    np.testing.assert_array_equal(np.array([m.position for m in js]), res.x[:, :7])
