"""The nodes on model ``urdf`` (issue 11): a Franka Panda from its URDF, 7 joints controlled,
its two finger joints locked. Real processes over DDS, no mocks.

* lockstep sim + controller == robot_hinf_control.simulation.simulate.simulate() bit for bit: states,
  commands (7 values in ``joints`` order), tracking errors, the 70 estimates, the disturbance;
  ``sim/true_parameters`` carries the URDF's standard-parameter labels;
* the controller fed by a hand-made publisher: a JointState with joints it does not control
  (the fingers, a tool joint) and in another order is answered (the extra names are ignored,
  logged once, listed in diagnostics); a missing controlled joint is rejected
  (``missing_name``) and, with no valid state for ``state_timeout``, the controller commands
  zero effort on its 7 joints; duplicated names stay a rejection; the effort field is not
  judged (NaN, as joint_state_broadcaster fills it in, is accepted);
* the ros2_control worked example of docs/interfaces.md: remapped to a joint_state_broadcaster's
  and a JointGroupEffortController's topics, robot_description on the command line;
* refusals in one line with exit 1: Theorem 2 on model urdf, a joint the URDF does not have;
  the sim rejects a command with the two-link arm's 2 values (``wrong_length``).
"""

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ros_fixtures import (
    WAIT_S,
    NodeProcess,
    ROOT,
    answered_stamp,
    ros_env,
    shared_probe,
    split_commands,
    write_params,
)
from test_nodes import CTRL, NS, SIM, _no_traceback, _reset, _set, _wait_matched, controller_process

J = tuple(f'panda_joint{i}' for i in range(1, 8))
Q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]  # a rest pose inside every joint's limits
PANDA = {'model': 'urdf', 'urdf_path': 'panda.urdf', 'joints': list(J)}
SIM_P = dict(
    PANDA,
    mode='lockstep',
    duration=0.6,
    rate_hz=1000.0,
    initial_positions=Q0,
    initial_velocities=[0.05, -0.05, 0.0, 0.1, 0.0, -0.1, 0.05],
    **{
        'disturbance.profile': 'sine_bursts',
        'disturbance.t_start': 0.1,
        'disturbance.t_end': 0.5,
        'disturbance.amplitude': [2.0],
        'disturbance.frequency': [20.0],
    },
)
# gamma 0.5: at 1 kHz the default 0.1 (1/(4 gamma^2) = 25 N m s/rad on r) is too stiff for the
# Panda's light wrist joints sampled at 1 kHz
CTRL_P = dict(
    PANDA,
    law='adaptive_hinf',
    gamma=0.5,
    adaptation_gain=[1.0],
    state_timeout=5.0,
    **{'trajectory.offset': Q0},
)


def _stamps(msgs):
    return np.array([m.header.stamp.sec * NS + m.header.stamp.nanosec for m in msgs], dtype=np.int64)


# ------------------------------------------------------------------ lockstep == offline


def test_panda_lockstep_equals_offline_bit_for_bit(tmp_path):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from robot_hinf_control.control.laws import make_law
    from robot_hinf_control.model.plant import make_plant
    from robot_hinf_control.simulation.simulate import simulate

    plant = make_plant(SIM_P)
    law = make_law(CTRL_P)
    assert plant.n == 7 and plant.robot.locked_joints == ('panda_finger_joint1', 'panda_finger_joint2')
    res = simulate(plant, law, SIM_P['duration'], 'sampled')
    n = res.t_ns.size
    assert n == 601 and not res.extra and res.u.shape == (n, 7)

    cfg = write_params(tmp_path / 'p.yaml', sim=SIM_P, controller=CTRL_P)
    probe = shared_probe()
    topics = [
        'controller/tracking_error',
        'effort_commands',
        'joint_states',
        'disturbance',
        'controller/parameter_estimates',
        'controller/reference',
    ]
    sim = ctrl = None
    try:
        subs = [
            probe.subscribe(Float64MultiArray if t == 'effort_commands' else JointState, t) for t in topics
        ]
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        probe.subscribe(JointState, 'sim/true_parameters', qos=latched)
        sim = NodeProcess(SIM, tmp_path / 'sim.log', cfg)
        assert _wait_matched([s for s, t in zip(subs, topics) if t in ('joint_states', 'disturbance')]), (
            sim.log()
        )
        ctrl = NodeProcess(CTRL, tmp_path / 'ctrl.log', cfg)
        assert _wait_matched(subs[:2]), ctrl.log()
        assert sim.wait(WAIT_S) == 0, sim.log()
        assert probe.wait_for(lambda: all(len(probe.messages(t)) >= n for t in topics)), [
            len(probe.messages(t)) for t in topics
        ]
        assert probe.wait_for(lambda: probe.messages('sim/true_parameters'))
        assert ctrl.stop(signal.SIGINT) == 0, ctrl.log()
        _no_traceback(ctrl)
        _no_traceback(sim)
        assert f'sim finished: mode=lockstep states={n}' in sim.log()
        assert 'rejected=0' in sim.log(), sim.log()[-2000:]
    finally:
        for p in (sim, ctrl):
            if p is not None:
                p.stop()
        probe.close()

    js, cmd, err, est, ref, dist = (
        probe.messages(t)
        for t in (
            'joint_states',
            'effort_commands',
            'controller/tracking_error',
            'controller/parameter_estimates',
            'controller/reference',
            'disturbance',
        )
    )
    cmd, stops, lost = split_commands(cmd)  # SIGINT: one stop command (stamp -2)
    assert len(stops) == 1 and not lost
    assert len(js) == len(cmd) == len(err) == len(est) == len(ref) == len(dist) == n
    for msgs in (js, err, est, ref, dist):
        np.testing.assert_array_equal(_stamps(msgs), res.t_ns)
    # names: the controlled joints in command order (the locked fingers are not published)
    for msgs in (js, err, ref, dist):
        assert tuple(msgs[0].name) == J
    assert [c.layout.dim[0].label for c in cmd[:2]] == [f'stamp_ns:{0:019d}', f'stamp_ns:{1_000_000:019d}']
    assert {c.layout.dim[0].size for c in cmd} == {7}
    # bit for bit: the same law evaluations, the same Pinocchio integration, the same stamps
    np.testing.assert_array_equal(np.array([m.position for m in js]), res.x[:, :7])
    np.testing.assert_array_equal(np.array([m.velocity for m in js]), res.x[:, 7:])
    np.testing.assert_array_equal(np.array([m.data for m in cmd]), res.u)
    np.testing.assert_array_equal(np.array([m.effort for m in js]), np.vstack([np.zeros((1, 7)), res.u[:-1]]))
    np.testing.assert_array_equal(np.array([m.position for m in err]), res.e1)
    np.testing.assert_array_equal(np.array([m.velocity for m in err]), res.e2)
    np.testing.assert_array_equal(np.array([m.position for m in ref]), res.ref[:, 0])
    np.testing.assert_array_equal(np.array([m.effort for m in dist]), res.w)
    assert tuple(est[0].name) == tuple(law.labels) and len(law.labels) == 70
    np.testing.assert_array_equal(np.array([m.position for m in est]), res.thhat)
    (true,) = probe.messages('sim/true_parameters')
    labels, values = plant.true_parameters()
    assert tuple(true.name) == tuple(labels) == tuple(law.labels)
    np.testing.assert_array_equal(true.position, values)
    # not trivially about zeros: the loop moved, the disturbance acted, the estimates adapted
    assert np.abs(res.e1).max() > 1e-3 and np.abs(res.w).max() > 1.0
    assert np.abs(res.thhat[-1] - res.thhat[0]).max() > 1e-3


# --------------------------------------------------------- controller against a fake sim

JOINTS_CMD = tuple(reversed(J))  # a command order that is not the URDF's tree order
# the fake jumps the arm between states: no transfer or recapture (test_motion covers them);
# lost states command zero effort here (the gravity default is tested in test_nodes)
FAKE_CTRL = dict(
    PANDA,
    joints=list(JOINTS_CMD),
    law='adaptive_hinf',
    gamma=0.5,
    adaptation_gain=[1.0],
    state_timeout=5.0,
    recapture_gap=0.0,
    **{'trajectory.offset': Q0[::-1], 'reference.start_tolerance': 10.0, 'stop_behavior.lost_state': 'zero'},
)
EXTRA = ('panda_finger_joint1', 'panda_finger_joint2', 'tool_changer_joint')
# what a joint_state_broadcaster might publish: every joint, in its own order
BROADCAST = (
    'panda_finger_joint2',
    J[3],
    J[0],
    'tool_changer_joint',
    J[6],
    J[1],
    J[5],
    J[2],
    J[4],
    'panda_finger_joint1',
)


def _broadcast(q, qd, names=BROADCAST, effort=0.0):
    """position / velocity / effort lists for ``names`` from q, qd in URDF order (as J); the
    extra joints get values the controller must not look at."""
    pos, vel = dict(zip(J, q)), dict(zip(J, qd))
    extra = {'panda_finger_joint1': 0.04, 'panda_finger_joint2': 0.04, 'tool_changer_joint': 1e9}
    return dict(
        names=names,
        position=[pos.get(nm, extra.get(nm)) for nm in names],
        velocity=[vel.get(nm, math.nan) for nm in names],
        effort=[effort] * len(names),
    )


@pytest.fixture(scope='module')
def panda_controller(tmp_path_factory):
    yield from controller_process(tmp_path_factory, 'panda_ctrl', FAKE_CTRL)


def _law():
    from robot_hinf_control.control.laws import make_law

    return make_law(FAKE_CTRL)


def test_extra_and_reordered_joints_are_accepted(panda_controller):
    proc, fake = panda_controller
    law = _law()
    assert law.joint_names == JOINTS_CMD
    _reset(fake)
    q = np.array(Q0) + 0.01 * np.arange(7)
    qd = 0.02 * np.arange(7) - 0.05
    x = np.concatenate([q[::-1], qd[::-1]])  # (q, q') in the controller's joints order
    _, before = fake.fresh_diag()
    t1 = 3 * NS
    n_est = len(fake.estimates())
    u1 = fake.step(t1, **_broadcast(q, qd))
    cmd = fake.answer(t1)
    assert cmd.layout.dim[0].label == f'stamp_ns:{t1:019d}' and cmd.layout.dim[0].size == 7
    u_exp, rate1 = law.evaluate(x, law.reference(t1 * 1e-9), law.thhat0)
    np.testing.assert_allclose(
        u1, np.clip(u_exp, -law.effort_limit, law.effort_limit), rtol=1e-12, atol=1e-12
    )
    assert np.abs(u1).max() > 0.1
    assert fake.probe.wait_for(lambda: fake.estimate(t1, n_est) is not None)
    assert tuple(fake.estimates()[-1].name) == tuple(law.labels)
    # the next state (names in yet another order; effort NaN, as joint_state_broadcaster
    # fills it in without an effort state interface): one Euler step of the 70 estimates
    t2 = t1 + 1_000_000
    th2 = law.thhat0 + 1e-3 * rate1
    n_est = len(fake.estimates())
    u2 = fake.step(t2, **_broadcast(q, qd, names=tuple(reversed(BROADCAST)), effort=math.nan))
    assert fake.probe.wait_for(lambda: fake.estimate(t2, n_est) is not None)
    np.testing.assert_allclose(fake.estimate(t2, n_est).position, th2, rtol=1e-13, atol=1e-13)
    u2_exp, _ = law.evaluate(x, law.reference(t2 * 1e-9), th2)
    np.testing.assert_allclose(
        u2, np.clip(u2_exp, -law.effort_limit, law.effort_limit), rtol=1e-12, atol=1e-12
    )
    # information, not a rejection: the names in diagnostics, one INFO line
    st, vals = fake.fresh_diag()
    assert set(vals['ignored_joints'].split(', ')) == set(EXTRA), vals
    assert int(vals['rejected_total']) == int(before['rejected_total']), vals
    assert vals['model'] == 'urdf' and st.hardware_id == 'urdf'
    log = proc.log()
    assert log.count('not controlled, ignored') == 1, log[-3000:]
    assert all(nm in log for nm in EXTRA)


def test_missing_joint_is_rejected_and_the_watchdog_commands_zero(panda_controller):
    proc, fake = panda_controller
    _reset(fake)
    q, qd = np.array(Q0), np.zeros(7)
    t = 5 * NS
    fake.step(t, **_broadcast(q, qd))
    _, before = fake.fresh_diag()
    n = len(fake.commands())
    without7 = tuple(nm for nm in BROADCAST if nm != 'panda_joint7')
    twice = BROADCAST + ('panda_finger_joint1',)
    fake.state(t + 1_000_000, **_broadcast(q, qd, names=without7))
    fake.state(t + 2_000_000, **_broadcast(q, qd, names=twice))
    _, vals = fake.fresh_diag()
    assert int(vals['rejected_missing_name']) - int(before['rejected_missing_name']) == 1, vals
    assert int(vals['rejected_duplicate_name']) - int(before['rejected_duplicate_name']) == 1
    # both judged (counted above), none answered
    assert fake.answered_since(n) == [], 'a state without panda_joint7 was answered'
    assert "missing ['panda_joint7']" in proc.log()
    # only incomplete states for longer than state_timeout (0.4 s): zero effort on 7 joints,
    # stamped -1 (it answers no state), and ERROR
    (r,) = _set(fake, state_timeout=0.4)
    assert r.successful, r.reason
    k = 3

    def incomplete_until_zeros():
        # one incomplete state per poll (20 ms), until the watchdog's zeros have come
        nonlocal k
        fake.state(t + k * 1_000_000, **_broadcast(q, qd, names=without7))
        k += 1
        return len(fake.commands()) > n + 3

    assert fake.probe.wait_for(incomplete_until_zeros)
    zeros = fake.commands()[n:]
    assert all(list(m.data) == [0.0] * 7 for m in zeros)
    assert all(m.layout.dim[0].label == 'stamp_ns:-000000000000000001' for m in zeros)
    st, vals = fake.fresh_diag()
    assert st.level == b'\x02', (st.message, vals)
    # every incomplete state judged and counted (k - 2 of them; waited for, not slept)
    assert fake.probe.wait_for(
        lambda: (
            int(fake.fresh_diag()[1]['rejected_missing_name']) - int(before['rejected_missing_name']) >= k - 2
        )
    ), vals
    # a complete state again: answered (a watchdog zero may still come first)
    t_ok = t + (k + 1) * 1_000_000
    fake.state(t_ok, **_broadcast(q, qd))
    label = f'stamp_ns:{t_ok:019d}'

    def answer():
        return [m for m in fake.commands() if m.layout.dim[0].label == label]

    assert fake.probe.wait_for(answer), 'the complete state was not answered'
    u = np.array(answer()[0].data)
    assert u.size == 7 and np.all(np.isfinite(u)) and np.abs(u).max() > 0
    (r,) = _set(fake, state_timeout=FAKE_CTRL['state_timeout'])
    assert r.successful, r.reason


def test_diagnostics_carry_the_learned_model(panda_controller):
    """Per body: mass, centre of mass, smallest pseudo-inertia eigenvalue, consistent or not,
    from the estimates the controller holds (here thhat0 = 0.5 x the URDF's: consistent)."""
    from robot_hinf_control.control import geometry as G

    _proc, fake = panda_controller
    _reset(fake)
    st, vals = fake.fresh_diag()
    law = _law()
    assert vals['inconsistent_bodies'] == ''
    th = G.bodies(law.thhat0, len(law.robot.bodies))
    for b, row in zip(law.robot.bodies, th):
        text = vals[f'learned_{b}']
        assert text.startswith(f'm {row[0]:.4g} kg, c ({row[1] / row[0]:.4g}, ') and text.endswith(
            'consistent'
        ), text


def test_live_tuning_on_seven_joints(panda_controller):
    """ros2 param set on a URDF controller: per-joint damping and gamma take effect at the next
    state (the model is kept, not re-parsed); a wrong length or a broken condition is refused
    naming it, and the running law stays."""
    proc, fake = panda_controller
    _reset(fake)
    law = _law()
    a3 = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5]
    (r1, r2) = _set(fake, alpha3_per_joint=a3, gamma=0.7)
    assert r1.successful and r2.successful, (r1.reason, r2.reason)
    q, qd = np.array(Q0) + 0.01, np.full(7, 0.03)
    x = np.concatenate([q[::-1], qd[::-1]])
    t = 9 * NS
    u = fake.step(t, **_broadcast(q, qd))
    tuned = law.with_changes({'alpha3_per_joint': a3, 'gamma': 0.7})
    u_exp, _ = tuned.evaluate(x, tuned.reference(t * 1e-9), tuned.thhat0)
    np.testing.assert_allclose(
        u, np.clip(u_exp, -tuned.effort_limit, tuned.effort_limit), rtol=1e-12, atol=1e-12
    )
    (bad,) = _set(fake, alpha3_per_joint=[1.0, 2.0])
    assert not bad.successful and 'needs 7 values' in bad.reason, bad.reason
    (bad,) = _set(fake, beta1=2.0)
    assert not bad.successful and 'beta1 > 2' in bad.reason, bad.reason
    u2 = fake.step(t + 1_000_000, **_broadcast(q, qd))
    assert np.all(np.isfinite(u2)) and not np.allclose(u2, 0.0)
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    req = SetParameters.Request(
        parameters=[  # an empty list needs its type spelled out
            Parameter('alpha3_per_joint', Parameter.Type.DOUBLE_ARRAY, []).to_parameter_msg(),
            Parameter('gamma', value=FAKE_CTRL['gamma']).to_parameter_msg(),
        ]
    )
    res = fake.probe.call(SetParameters, '/controller/set_parameters', req).results
    assert all(r.successful for r in res), [r.reason for r in res]


def test_mostly_saturated_commands_warn_with_the_likely_cause(panda_controller):
    """Commands saturated in most steps of a diagnostics window: WARN naming the share and the
    likely cause (gains too high for the arm and rate, §7.4), not just a counter."""
    proc, fake = panda_controller
    _reset(fake)
    (r,) = _set(fake, effort_limit=[0.01])
    assert r.successful, r.reason
    try:
        q, qd = np.array(Q0) + 0.05, np.full(7, 0.2)
        t = 20 * NS
        fake.probe.clear('/diagnostics')
        warned = None
        end = time.monotonic() + WAIT_S  # a hang guard: the event ends the loop
        k = 0
        while warned is None and time.monotonic() < end:  # steps across >= 1 whole window
            u = fake.step(t + k * 1_000_000, **_broadcast(q, qd))
            assert np.all(np.abs(u) <= 0.01)
            k += 1
            st = fake.diag('/controller')
            if st is not None and 'saturated at effort_limit' in st.message:
                warned = st
        assert warned is not None, f'no saturation warning in {WAIT_S} s ({k} steps)'
        vals = {kv.key: kv.value for kv in warned.values}
        assert float(vals['saturated_share']) > 0.5 and warned.level == b'\x01', vals
        assert proc.wait_log('the gains may be too high for this arm and rate', WAIT_S)
    finally:
        (r,) = _set(fake, effort_limit=list(map(float, _law().effort_limit)))
        assert r.successful, r.reason


# ------------------------------------------------------- ros2_control (docs/interfaces.md)


def test_ros2_control_remapping_as_documented(tmp_path):
    """The worked example of docs/interfaces.md ("ros2_control robots"): the controller
    remapped to a joint_state_broadcaster's joint_states and a JointGroupEffortController's
    commands, the URDF given as robot_description on the command line; the probe plays both
    (every joint, effort NaN, stamps from the epoch as a real controller manager's clock)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from robot_hinf_control.model.urdf_model import resolve_urdf_path

    xml = open(resolve_urdf_path('panda.urdf')).read()
    law = _law()
    args = [
        '-r',
        'joint_states:=/panda/joint_states',
        '-r',
        'effort_commands:=/panda/effort_controller/commands',
        '-p',
        'model:=urdf',
        '-p',
        f'robot_description:={xml}',
        '-p',
        f"joints:=[{', '.join(JOINTS_CMD)}]",
        '-p',
        f"trajectory.offset:=[{', '.join(map(repr, Q0[::-1]))}]",
        '-p',
        'gamma:=0.5',
        '-p',
        'adaptation_gain:=[1.0]',
        '-p',
        'reference_time:=first_state',
    ]
    probe = shared_probe()
    pub = probe.publisher(JointState, '/panda/joint_states')
    sub = probe.subscribe(Float64MultiArray, '/panda/effort_controller/commands')
    proc = NodeProcess(CTRL, tmp_path / 'c.log', ros_args=args, namespace='/r2c')
    try:
        assert proc.wait_log('controller ready', WAIT_S), proc.log()
        assert _wait_matched([sub]), proc.log()
        assert probe.wait_for(lambda: pub.get_subscription_count() >= 1), proc.log()
        q = np.array(Q0) + 0.02
        qd = np.full(7, 0.01)
        t = time.time_ns()
        kw = _broadcast(q, qd, effort=math.nan)
        m = JointState(
            name=list(kw['names']), position=kw['position'], velocity=kw['velocity'], effort=kw['effort']
        )
        m.header.stamp.sec, m.header.stamp.nanosec = t // NS, t % NS
        pub.publish(m)

        def answer(stamp):  # by its label: a lost-state command (-1) is none
            return next(
                (
                    c
                    for c in probe.messages('/panda/effort_controller/commands')
                    if answered_stamp(c) == stamp
                ),
                None,
            )

        assert probe.wait_for(lambda: answer(t) is not None), proc.log()[-3000:]
        cmd = answer(t)
        # the second state at once (the node's default state_timeout, 0.5 s, is the watchdog
        # of a real robot: the expected values below are computed after both are answered)
        t2 = t + 2_000_000
        m.header.stamp.sec, m.header.stamp.nanosec = t2 // NS, t2 % NS
        pub.publish(m)
        assert probe.wait_for(lambda: answer(t2) is not None), proc.log()[-3000:]
        cmd2 = answer(t2)
        x = np.concatenate([q[::-1], qd[::-1]])
        # reference_time first_state: the reference starts at the first state, whatever the
        # clock of the stamps; 0.02 rad off the profile, it starts where the arm is, braked
        # from how it moves (R3), and transfers onto it (control-law.md §0.4)
        from robot_hinf_control.motion import planner
        from robot_hinf_control.control.laws import make_law

        law = make_law(
            {
                **law.params,
                'reference.start_tolerance': 1e-3,
                'recapture_gap': 0.1,
                'stop_behavior.lost_state': 'gravity',
            }
        )  # this node's defaults
        ref_obj, T = planner.initial_reference(law, 0.0, x[:7], x[7:])
        assert T > 0.0
        np.testing.assert_array_equal(ref_obj.evaluate(0.0)[0], x[:7])
        np.testing.assert_array_equal(ref_obj.evaluate(0.0)[1], x[7:])
        u_exp, rate = law.evaluate(x, ref_obj.evaluate(0.0), law.thhat0)
        # data: one effort per joint in the joints order (all JointGroupEffortController reads)
        np.testing.assert_allclose(
            cmd.data, np.clip(u_exp, -law.effort_limit, law.effort_limit), rtol=1e-12, atol=1e-12
        )
        assert cmd.layout.dim[0].label == f'stamp_ns:{t:019d}'
        u2_exp, _ = law.evaluate(x, ref_obj.evaluate(2e-3), law.thhat0 + 2e-3 * rate)
        np.testing.assert_allclose(
            cmd2.data, np.clip(u2_exp, -law.effort_limit, law.effort_limit), rtol=1e-12, atol=1e-12
        )
        assert proc.stop(signal.SIGINT) == 0, proc.log()
        _no_traceback(proc)
    finally:
        proc.stop()
        probe.close()


# ------------------------------------------------------------------------------ refusals


def _run_node(module, params, timeout=60):
    return subprocess.run(
        [sys.executable, '-m', module, '--ros-args', '--params-file', params],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=ros_env(),
    )


def _one_line(proc, code):
    out = proc.stdout + proc.stderr
    assert proc.returncode == code, out[-3000:]
    assert 'Traceback' not in out, out[-3000:]
    err = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(err) == 1, proc.stderr
    return err[0]


def test_controller_refuses_theorem2_on_model_urdf(tmp_path):
    cfg = write_params(tmp_path / 'p.yaml', controller=dict(PANDA, law='elastic_adaptive_hinf'))
    line = _one_line(_run_node(CTRL, cfg), 1)
    assert line.startswith(
        'controller: invalid configuration: law elastic_adaptive_hinf needs model elastic_2link'
    ), line
    assert 'model urdf runs' in line, line


def test_nodes_refuse_a_joint_the_urdf_does_not_have(tmp_path):
    bad = dict(PANDA, joints=list(J[:6]) + ['panda_joint8'])
    for module, node, section in ((SIM, 'sim', 'sim'), (CTRL, 'controller', 'controller')):
        cfg = write_params(tmp_path / f'{node}.yaml', **{section: bad})
        line = _one_line(_run_node(module, cfg), 1)
        assert line.startswith(f'{node}: invalid configuration: ') and 'panda_joint8' in line, line


def test_sim_rejects_a_command_of_the_wrong_length(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from test_faults import FakeController, _sim_diag

    from robot_hinf_control.bag.cdr import CommandEncoder

    enc2, enc7 = CommandEncoder(2), CommandEncoder(7)
    seen = []

    def answer(m):  # the two-link arm's command first, then a 7-joint one
        t = m.header.stamp.sec * NS + m.header.stamp.nanosec
        seen.append(t)
        return enc2.encode(t, (1.0, 2.0)) if len(seen) == 1 else enc7.encode(t, np.full(7, 0.5))

    def answer_twice(m):
        out = answer(m)
        if len(seen) == 1:
            fc.pub.publish(enc7.encode(seen[0], np.full(7, 0.5)))
        return out

    cfg = write_params(tmp_path / 'p.yaml', sim=dict(SIM_P, duration=0.01))
    probe = shared_probe()
    probe.subscribe(DiagnosticArray, '/diagnostics', depth=100)
    fc = FakeController(probe, answer_twice, ns='/wrong_len')
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/wrong_len')
    try:
        assert sim.wait(WAIT_S) == 0, sim.log()
        assert probe.wait_for(lambda: len(fc.states) >= 11)
        assert tuple(fc.states[0].name) == J
        np.testing.assert_array_equal(fc.states[0].position, Q0)
        eff = np.array([list(m.effort) for m in fc.states])
        np.testing.assert_array_equal(eff[1:], np.full((len(eff) - 1, 7), 0.5))
        log = sim.log()
        assert 'effort_commands with 2 values (need 7)' in log, log[-2000:]
        assert 'wrong_length=1' in log, log[-2000:]
        assert probe.wait_for(lambda: _sim_diag(probe, '/wrong_len/sim')[0] is not None)
        _, vals = _sim_diag(probe, '/wrong_len/sim')
        assert int(vals['rejected_wrong_length']) == 1 and vals['model'] == 'urdf', vals
    finally:
        sim.stop()
        probe.close()
    _no_traceback(sim)
