"""The controller as a lifecycle node (issue 15, item 3), over DDS with real processes.

The probe plays the sim (test_nodes.FakeSim: it publishes joint_states and collects the
controller's outputs) and drives the real transitions through ``/controller/change_state``
and ``/controller/get_state`` (lifecycle_msgs), as ``ros2 lifecycle set`` or a lifecycle
manager would. What the robot receives at each step is checked by value:

* unconfigured (``autostart: false``): no command for any state;
* configure -> inactive; with ``stop_behavior.deactivate: gravity`` every state is answered,
  with its stamp, by g(q, thhat) (planner.gravity_torque of the law built from the same
  parameters);
* activate -> the law's tracking command; the reference starts at the measured q at rest;
  the estimates integrate from the second active state on (the offline Euler step, to 1e-12);
* deactivate -> one stop command (stamp -2: gravity at the last q with the learned
  estimates), then gravity answers; activate again -> tracking starts again where the arm is
  now, with the learned estimates; deactivate with ``zero`` -> one zero command, then nothing;
* a trajectory sent while inactive is refused ``not_active``; one sent to a controller
  tracking its profile is refused ``wrong_source``; both counted in /diagnostics;
* a configure with gains the parameter ranges accept but the law refuses (alpha2 = 5 with
  beta1 = 3: mu1 = alpha2 beta1 - alpha2^2 - 1 < 0) fails and stays unconfigured;
* shutdown -> a stop command (zero, stop_behavior.shutdown), delivered, and the process
  exits 0; SIGINT -> exit 0 after exactly one stop command of zeros;
* with ``reference.source: trajectory``: a trajectory sent between a re-activation and the
  first state, or after ``~/reset`` before the next state, is refused ``not_active`` (there is
  no motion to join yet) and the controller goes on.
"""

import signal
import time

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition

from ros_fixtures import WAIT_S, NodeProcess, shared_probe, split_commands, write_params
from test_nodes import CTRL, NS, FakeSim, _no_traceback, _set, _wait_matched

PARAMS = {'law': 'adaptive_hinf', 'state_timeout': 5.0, 'autostart': False}
Q_A = np.array([0.3, -0.4])  # where the arm is at the first activation
Q_B = np.array([-0.2, 0.5])  # ... moved there (by hand) while inactive


def _law(**changes):
    from robot_hinf_control.control.laws import make_law

    return make_law(dict(PARAMS, **changes))


def _gravity(q, thhat):
    from robot_hinf_control.motion import planner

    return planner.gravity_torque(_law(), np.asarray(q, float), np.asarray(thhat, float))


def _change(probe, transition_id):
    from lifecycle_msgs.srv import ChangeState

    req = ChangeState.Request()
    req.transition.id = transition_id
    return probe.call(ChangeState, '/controller/change_state', req).success


def _shutdown(probe, proc, timeout=WAIT_S):
    """Request the shutdown transition without waiting for the answer (the process may exit
    before it is delivered) and wait for the process to exit; returns its exit code."""
    from lifecycle_msgs.srv import ChangeState

    cli = probe.node.create_client(ChangeState, '/controller/change_state')
    try:
        assert cli.wait_for_service(timeout_sec=WAIT_S)
        req = ChangeState.Request()
        req.transition.id = Transition.TRANSITION_ACTIVE_SHUTDOWN
        fut = cli.call_async(req)
        rc = proc.wait(timeout)
        assert not fut.done() or fut.result().success
        return rc
    finally:
        probe.node.destroy_client(cli)


def _state(probe):
    from lifecycle_msgs.srv import GetState

    return probe.call(GetState, '/controller/get_state', GetState.Request()).current_state.label


class Rig:
    """FakeSim plus the reference and trajectory topics; ``t_ns`` is the stamp clock."""

    def __init__(self, probe, proc):
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        self.probe, self.proc = probe, proc
        self.fake = FakeSim(probe)
        probe.subscribe(JointState, 'controller/reference')
        self.traj = probe.publisher(JointTrajectory, '/controller/joint_trajectory', depth=10)
        self.t_ns = NS  # away from 0: going back near 0 would be a sim restart

    def next(self):
        self.t_ns += 1_000_000
        return self.t_ns

    def step(self, q, v=(0.0, 0.0)):
        """One state at the next stamp; returns (stamp, the command answering it)."""
        t = self.next()
        u = self.fake.step(t, position=q, velocity=v)  # the command answering t
        return t, u

    def silent(self, q, n=5, settle=0.4):
        """n states that must not be answered: nothing new arrives on effort_commands."""
        before = len(self.fake.commands())
        for _ in range(n):
            self.fake.state(self.next(), position=q, velocity=(0.0, 0.0))
        time.sleep(settle)
        return self.fake.commands()[before:]

    def reference_at(self, t_ns):
        assert self.probe.wait_for(
            lambda: any(self._stamp(m) == t_ns for m in self.probe.messages('controller/reference'))
        )
        return next(m for m in self.probe.messages('controller/reference') if self._stamp(m) == t_ns)

    @staticmethod
    def _stamp(m):
        return m.header.stamp.sec * NS + m.header.stamp.nanosec

    def send_trajectory(self, positions=(0.1, 0.1)):
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory(joint_names=['joint1', 'joint2'])
        msg.points = [JointTrajectoryPoint(positions=list(positions), time_from_start=Duration(sec=2))]
        assert self.probe.wait_for(lambda: self.traj.get_subscription_count() >= 1)
        self.traj.publish(msg)

    def diag(self):
        return self.fake.fresh_diag()[1]


@pytest.fixture(scope='module')
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('lifecycle')
    cfg = write_params(tmp / 'p.yaml', controller=PARAMS)
    probe = shared_probe()
    proc = NodeProcess(CTRL, tmp / 'ctrl.log', cfg)
    try:
        r = Rig(probe, proc)
        assert proc.wait_log('controller unconfigured (autostart false)', WAIT_S), proc.log()
        assert _wait_matched(r.fake.subs), proc.log()
        assert probe.wait_for(lambda: r.fake.pub.get_subscription_count() >= 1), proc.log()
        yield r
    finally:
        rc = proc.stop(signal.SIGINT)
        probe.close()
    assert rc == 0, proc.log()[-3000:]
    _no_traceback(proc)


def test_configure_activate_deactivate_activate(rig):
    from robot_hinf_control.motion import planner

    probe, fake = rig.probe, rig.fake
    law = _law()
    th0 = law.thhat0.copy()

    # ---- unconfigured: states are taken and dropped, nothing is commanded
    assert _state(probe) == 'unconfigured'
    assert rig.silent(Q_A) == []
    assert rig.diag()['lifecycle_state'] == 'unconfigured'

    # ---- configure -> inactive: each state answered with g(q, thhat0), with its stamp
    assert _change(probe, Transition.TRANSITION_CONFIGURE), rig.proc.log()[-2000:]
    assert _state(probe) == 'inactive'
    g_a = _gravity(Q_A, th0)
    assert np.abs(g_a).max() > 10.0  # the paper's arm: not a zero command
    for _ in range(3):
        _t, u = rig.step(Q_A)
        np.testing.assert_allclose(u, g_a, rtol=1e-12, atol=1e-12)
    vals = rig.diag()
    assert vals['lifecycle_state'] == 'inactive', vals
    assert int(vals['inactive_commands']) == 3, vals
    assert int(vals['steps']) == 0  # no tracking step yet
    rig.send_trajectory()  # not tracking: refused, counted
    assert probe.wait_for(lambda: 'joint_trajectory refused' in rig.proc.log()), rig.proc.log()
    assert int(rig.diag()['trajectory_rejected_not_active']) == 1

    # ---- activate: tracking from where the arm is and how it moves (reference at Q_A with
    # the measured velocity: braked, then transferred, §0.4 R3), adapting
    assert _change(probe, Transition.TRANSITION_ACTIVATE), rig.proc.log()[-2000:]
    assert _state(probe) == 'active'
    x1 = np.concatenate([Q_A, [0.2, -0.1]])  # moving: the reference starts with its velocity
    t1, u1 = rig.step(Q_A, v=x1[2:])
    ref_obj, transfer = planner.initial_reference(law, t1 * 1e-9, Q_A, x1[2:])
    assert transfer > 0.0  # off the sine profile: a transfer onto it
    ref1 = ref_obj.evaluate(t1 * 1e-9)
    np.testing.assert_array_equal(ref1[0], Q_A)
    np.testing.assert_array_equal(ref1[1], x1[2:])
    np.testing.assert_array_equal(ref1[2:], 0.0)
    m = rig.reference_at(t1)
    np.testing.assert_array_equal(m.position, Q_A)
    np.testing.assert_array_equal(m.velocity, x1[2:])
    np.testing.assert_array_equal(m.effort, [0.0, 0.0])
    assert 'the arm moves at the first state' in rig.proc.log()
    u1_exp, rate1 = law.evaluate(x1, ref1, th0)
    np.testing.assert_allclose(u1, u1_exp, rtol=1e-12, atol=1e-12)
    assert np.abs(u1 - g_a).max() > 1e-3  # the law's output, not the holding torque
    # the second state: one Euler step of the estimates from the first (dt from the stamps)
    x2 = np.concatenate([Q_A + 1e-3 * x1[2:], [0.1, 0.0]])
    t2, u2 = rig.step(x2[:2], v=x2[2:])
    th2 = th0 + (t2 - t1) * 1e-9 * rate1
    law.post_step(th2)
    assert probe.wait_for(lambda: len(fake.estimates()) >= 2)
    np.testing.assert_allclose(fake.estimates()[-1].position, th2, rtol=1e-12, atol=1e-12)
    u2_exp, rate2 = law.evaluate(x2, ref_obj.evaluate(t2 * 1e-9), th2)
    np.testing.assert_allclose(u2, u2_exp, rtol=1e-10, atol=1e-10)
    # (the first state is on its reference, so its rate is 0; the second is not)
    x3 = np.concatenate([x2[:2] + 1e-3 * x2[2:], [0.1, 0.0]])
    t3, _u3 = rig.step(x3[:2], v=x3[2:])
    th3 = th2 + (t3 - t2) * 1e-9 * rate2
    law.post_step(th3)
    assert probe.wait_for(lambda: len(fake.estimates()) >= 3)
    np.testing.assert_allclose(fake.estimates()[-1].position, th3, rtol=1e-12, atol=1e-12)
    assert not np.allclose(th3, th0)
    x2, th2 = x3, th3  # the last state and estimates, below
    rig.send_trajectory()  # reference.source profile: wrong_source
    assert probe.wait_for(lambda: 'refused: reference.source' in rig.proc.log())
    vals = rig.diag()
    assert vals['lifecycle_state'] == 'active', vals
    assert int(vals['trajectory_rejected_wrong_source']) == 1, vals
    assert int(vals['trajectories_rejected']) == 2 and int(vals['trajectories_accepted']) == 0

    # ---- deactivate: one stop command (gravity at the last q, learned estimates), then
    # every state answered with the holding torque
    n = len(fake.commands())
    assert _change(probe, Transition.TRANSITION_DEACTIVATE)
    assert probe.wait_for(lambda: len(fake.commands()) > n)
    answered, stops, lost = split_commands(fake.commands()[n:])
    assert (len(answered), len(stops), len(lost)) == (0, 1, 0)
    np.testing.assert_allclose(stops[0].data, _gravity(x2[:2], th2), rtol=1e-12, atol=1e-12)
    assert _state(probe) == 'inactive'
    g_b = _gravity(Q_B, th2)  # moved by hand to Q_B: held there
    for _ in range(3):
        _t, u = rig.step(Q_B)
        np.testing.assert_allclose(u, g_b, rtol=1e-12, atol=1e-12)
    vals = rig.diag()
    assert vals['lifecycle_state'] == 'inactive'
    assert int(vals['stop_commands_sent']) == 1 and int(vals['inactive_commands']) == 6, vals

    # ---- activate again: the reference starts where the arm is now, estimates kept
    assert _change(probe, Transition.TRANSITION_ACTIVATE)
    x3 = np.concatenate([Q_B, [0.0, 0.0]])
    t3, u3 = rig.step(Q_B)
    m = rig.reference_at(t3)
    np.testing.assert_array_equal(m.position, Q_B)
    np.testing.assert_array_equal(m.velocity, [0.0, 0.0])
    ref_obj3, _ = planner.initial_reference(law, t3 * 1e-9, Q_B)
    u3_exp, _ = law.evaluate(x3, ref_obj3.evaluate(t3 * 1e-9), th2)
    np.testing.assert_allclose(u3, u3_exp, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(fake.estimates()[-1].position, th2, rtol=0, atol=0)
    rig.step(Q_B)

    # ---- deactivate with stop_behavior.deactivate zero: one zero command, then silence
    (r,) = _set(fake, **{'stop_behavior.deactivate': 'zero'})
    assert r.successful, r.reason
    n = len(fake.commands())
    assert _change(probe, Transition.TRANSITION_DEACTIVATE)
    assert probe.wait_for(lambda: len(fake.commands()) > n)
    assert rig.silent(Q_B) == []
    answered, stops, lost = split_commands(fake.commands()[n:])
    assert (len(answered), len(stops), len(lost)) == (0, 1, 0)
    assert list(stops[0].data) == [0.0, 0.0]
    (r,) = _set(fake, **{'stop_behavior.deactivate': 'gravity'})
    assert r.successful, r.reason


def test_failed_configure_stays_unconfigured_then_shutdown_exits_0(rig):
    probe, fake = rig.probe, rig.fake
    state = _state(probe)
    if state == 'active':
        assert _change(probe, Transition.TRANSITION_DEACTIVATE)
        state = _state(probe)
    if state == 'inactive':
        assert _change(probe, Transition.TRANSITION_CLEANUP)
    assert _state(probe) == 'unconfigured'
    assert rig.silent(Q_A) == []  # cleaned up: nothing commanded

    # in the descriptor's range (0..1e4), refused by the law: mu1 = 5*3 - 25 - 1 < 0
    (r,) = _set(fake, alpha2=5.0)
    assert r.successful, r.reason  # unconfigured: judged at configure
    from robot_hinf_control.control.conditions import GainError

    with pytest.raises(GainError):
        _law(alpha2=5.0)
    assert not _change(probe, Transition.TRANSITION_CONFIGURE)
    assert _state(probe) == 'unconfigured'
    assert rig.proc.wait_log('configure failed:', WAIT_S), rig.proc.log()[-2000:]
    line = next(ln for ln in rig.proc.log().splitlines() if 'configure failed:' in ln)
    assert 'mu1' in line, line
    assert rig.silent(Q_A) == []
    vals = rig.diag()
    assert vals['lifecycle_state'] == 'unconfigured', vals

    # fixed: configure, activate, track; then shutdown (from active)
    (r,) = _set(fake, alpha2=1.5)
    assert r.successful
    assert _change(probe, Transition.TRANSITION_CONFIGURE), rig.proc.log()[-2000:]
    assert _change(probe, Transition.TRANSITION_ACTIVATE)
    assert _state(probe) == 'active'
    rig.step(Q_A)
    _t, u = rig.step(Q_A)
    assert np.abs(u).max() > 10.0
    n = len(fake.commands())
    assert _shutdown(probe, rig.proc) == 0, rig.proc.log()[-3000:]
    log = rig.proc.log()
    assert log.count('shutdown: commanded zero effort [0.0, 0.0] N m') == 1, log[-2000:]
    assert 'shutting down: commanded' not in log  # no second stop command
    time.sleep(0.2)
    answered, _stops, lost = split_commands(fake.commands()[n:])
    assert (len(answered), len(lost)) == (0, 0)
    _no_traceback(rig.proc)


def _start(tmp_path, params=None):
    cfg = write_params(
        tmp_path / 'p.yaml', controller=params or {'law': 'adaptive_hinf', 'state_timeout': 5.0}
    )
    return NodeProcess(CTRL, tmp_path / 'ctrl.log', cfg)


def _track(proc, probe, fake, q=Q_A, n=5):
    """Wait until the autostarted controller is matched, then n tracked states."""
    assert proc.wait_log('controller ready', WAIT_S), proc.log()
    assert _wait_matched(fake.subs), proc.log()
    assert probe.wait_for(lambda: fake.pub.get_subscription_count() >= 1), proc.log()
    t = NS
    for _ in range(n):
        t += 1_000_000
        u = fake.step(t, position=q, velocity=(0.0, 0.0))
    assert np.abs(u).max() > 10.0  # tracking torques, not zero
    return t


def test_shutdown_stop_command_reaches_the_robot(tmp_path):
    """A lifecycle shutdown (no signal): the zero stop command is delivered before the process
    exits (it flushes the command publisher; it was lost in 3 of 9 runs before it did)."""
    probe = shared_probe()
    fake = FakeSim(probe)
    proc = _start(tmp_path)
    try:
        _track(proc, probe, fake)
        n = len(fake.commands())
        assert _shutdown(probe, proc) == 0, proc.log()[-3000:]
        assert 'shutdown: commanded zero effort' in proc.log()
        assert probe.wait_for(lambda: len(fake.commands()) > n), 'stop command lost'
        answered, stops, lost = split_commands(fake.commands()[n:])
        assert (len(answered), len(stops), len(lost)) == (0, 1, 0)
        assert list(stops[0].data) == [0.0, 0.0]
    finally:
        proc.stop()
        probe.close()


def test_sigint_sends_one_zero_stop_command_and_exits_0(tmp_path):
    """autostart (the default) tracks at once; SIGINT: one stop command of zeros, exit 0."""
    probe = shared_probe()
    fake = FakeSim(probe)
    proc = _start(tmp_path)
    try:
        _track(proc, probe, fake)
        n = len(fake.commands())
        assert proc.stop(signal.SIGINT) == 0, proc.log()[-3000:]
        assert probe.wait_for(lambda: len(fake.commands()) > n), 'stop command lost'
        time.sleep(0.2)  # room for a wrong second one (none may come)
        answered, stops, lost = split_commands(fake.commands()[n:])
        assert (len(answered), len(stops), len(lost)) == (0, 1, 0)
        assert list(stops[0].data) == [0.0, 0.0]
        _no_traceback(proc)
    finally:
        proc.stop()
        probe.close()


TRAJ_PARAMS = {'law': 'adaptive_hinf', 'state_timeout': 5.0, 'reference.source': 'trajectory'}


def _accepted_or_refused(proc, probe, n_before):
    """Wait for the controller's verdict on one more trajectory: 'accepted' or 'refused'."""

    def verdict():
        log = proc.log()
        acc = log.count('points accepted')
        return (
            'accepted'
            if acc > n_before[0]
            else ('refused' if log.count('joint_trajectory refused') > n_before[1] else None)
        )

    assert probe.wait_for(lambda: verdict() is not None), proc.log()[-2000:]
    return verdict()


def test_trajectory_sent_between_activation_and_the_first_state(tmp_path):
    """Deactivate, activate again, and send a trajectory before the next state arrives: it
    must either be refused (not_active: no state answered since activation) or be executed.
    What must not happen: accepted (logged, counted) and then dropped by the re-start of the
    reference at the next state."""
    probe = shared_probe()
    rig = Rig(probe, None)
    proc = rig.proc = _start(tmp_path, TRAJ_PARAMS)
    try:
        rig.t_ns = _track(proc, probe, rig.fake)
        assert _change(probe, Transition.TRANSITION_DEACTIVATE)
        rig.step(Q_A)  # inactive: gravity answer
        assert _change(probe, Transition.TRANSITION_ACTIVATE)
        log = proc.log()
        before = (log.count('points accepted'), log.count('joint_trajectory refused'))
        rig.send_trajectory(positions=Q_B)  # 1 point, 2 s, stamp 0
        verdict = _accepted_or_refused(proc, probe, before)
        for _ in range(300):  # 0.3 s of states at Q_A
            t, _u = rig.step(Q_A)
        m = rig.reference_at(t)
        moved = np.abs(np.array(m.position) - Q_A).max()
        vals = rig.diag()
        print(
            f'\nverdict {verdict}; reference moved {moved:.3e} rad in 0.3 s; '
            f"accepted {vals['trajectories_accepted']}, rejected {vals['trajectories_rejected']}"
        )
        if verdict == 'accepted':
            assert moved > 1e-3, (
                'accepted and counted, but the reference still holds Q_A: '
                'the trajectory was dropped at the first state'
            )
        else:
            assert int(vals['trajectory_rejected_not_active']) == 1, vals
            np.testing.assert_array_equal(m.position, Q_A)
    finally:
        rc = proc.stop()
        probe.close()
    assert rc == 0, proc.log()[-2000:]


def test_trajectory_sent_after_reset_before_the_next_state(tmp_path):
    """~/reset forgets the stamp timeline; a trajectory that arrives before the next state has
    no 'now' to start from: it must be refused (or held back), and the controller must go on
    answering states."""
    from test_nodes import _reset

    probe = shared_probe()
    rig = Rig(probe, None)
    proc = rig.proc = _start(tmp_path, TRAJ_PARAMS)
    try:
        rig.t_ns = _track(proc, probe, rig.fake)
        _reset(rig.fake)
        log = proc.log()
        before = (log.count('points accepted'), log.count('joint_trajectory refused'))
        rig.send_trajectory(positions=Q_B)
        probe.wait_for(
            lambda: (
                proc.proc.poll() is not None
                or proc.log().count('points accepted') > before[0]
                or proc.log().count('joint_trajectory refused') > before[1]
            )
        )
        assert proc.proc.poll() is None, 'the controller died: ' + proc.log()[-2500:]
        rig.t_ns = 1_000_000  # after ~/reset: a new timeline
        rig.fake.step(rig.t_ns, position=Q_A, velocity=(0.0, 0.0))
    finally:
        rc = proc.stop()
        probe.close()
    assert rc == 0, proc.log()[-2000:]
    _no_traceback(proc)
