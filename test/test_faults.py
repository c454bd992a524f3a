"""How the realtime loop fails: real controller and sim processes over DDS, each fault injected
from a probe (docs/interfaces.md, "Realtime loop and failure handling").

Every test asserts behaviour, never rates: a rejected input leaves the estimates exactly where
one ordinary step puts them, the commands finite and within the effort limits, and the loop
answering the next valid state.
"""

import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from ros_fixtures import WAIT_S, NodeProcess, ROOT, answered_stamp, ros_env, shared_probe, write_params
from test_nodes import (
    CTRL,
    CTRL_PARAMS,
    NS,
    SIM,
    _no_traceback,
    _reset,
    controller,  # noqa: F401 - a fixture
)

LIMITS = np.array([300.0, 150.0])  # the default effort limits (params.EFFORT_LIMIT)


@pytest.fixture(scope='module')
def ctrl(controller):  # noqa: F811 (the imported fixture, by name)
    """test_nodes' controller process against the probe's fake sim (one per module)."""
    return controller


def _law():
    from robot_hinf_control.control.laws import make_law

    return make_law(CTRL_PARAMS)


X = np.array([0.01, -0.02, 0.0, 0.1])


def _start(fake, t0_s):
    """~/reset, then one answered state at t0 (s): returns (t0_ns, thhat after it, rate)."""
    law = _law()
    _reset(fake)
    t0 = int(t0_s * NS)
    fake.step(t0)
    assert fake.probe.wait_for(lambda: fake.estimates() and fake.estimates()[-1].header.stamp.sec == t0 // NS)
    _, rate = law.evaluate(X, law.reference(t0 * 1e-9), law.thhat0)
    return t0, law.thhat0.copy(), rate


def _expect_step(fake, t_prev, th_prev, rate_prev, t_ns, dt_cap=0.02):
    """The next valid state t_ns is answered with exactly one Euler step from (th_prev, rate_prev)."""
    law = _law()
    n_est = len(fake.estimates())
    u = fake.step(t_ns)
    assert fake.probe.wait_for(lambda: fake.estimate(t_ns, n_est) is not None)
    assert len(fake.estimates()) == n_est + 1, 'more than one estimator step'
    th = th_prev + min((t_ns - t_prev) * 1e-9, dt_cap) * rate_prev
    law.post_step(th)
    np.testing.assert_allclose(fake.estimates()[-1].position, th, rtol=1e-13, atol=1e-13)
    u_exp, rate = law.evaluate(X, law.reference(t_ns * 1e-9), th)
    np.testing.assert_allclose(u, np.clip(u_exp, -LIMITS, LIMITS), rtol=1e-12, atol=1e-12)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= LIMITS)
    return th, rate


def _counts(fake):
    _, vals = fake.fresh_diag()
    return vals


def test_far_future_and_jumping_stamps_are_rejected(ctrl):
    _proc, fake = ctrl
    t0, th0, rate0 = _start(fake, 10.0)
    before = _counts(fake)
    n = len(fake.commands())
    fake.state((2**31 - 1) * NS)  # sec = 2^31 - 1
    fake.state(t0 + int(1e6) * NS)  # +1e6 s
    # +20 s a second or two of wall time later (one diagnostics report): the allowance is
    # max_stamp_jump + 2 x the wall time, so this stays a jump unless 10 s of wall time pass
    fake.state(t0 + 20 * NS)
    after = _counts(fake)
    assert int(after['rejected_stamp_jump']) - int(before['rejected_stamp_jump']) == 3
    # the real timeline goes on: one ordinary step from the last accepted state, the only
    # state answered since (an event: the states of one publisher are judged in order)
    _expect_step(fake, t0, th0, rate0, t0 + 1_000_000)
    assert fake.answered_since(n) == [t0 + 1_000_000], 'a jumping stamp was answered'


def test_absurd_but_finite_states_are_rejected(ctrl):
    _proc, fake = ctrl
    t0, th0, rate0 = _start(fake, 20.0)
    before = _counts(fake)
    n = len(fake.commands())
    fake.state(t0 + 1_000_000, position=(1e6, 0.0))
    fake.state(t0 + 2_000_000, velocity=(0.0, -1e4))
    fake.state(t0 + 3_000_000, position=(1e300, 1e300), velocity=(1e300, 0.0))
    after = _counts(fake)
    assert int(after['rejected_implausible']) - int(before['rejected_implausible']) == 3
    th, _ = _expect_step(fake, t0, th0, rate0, t0 + 4_000_000)
    assert fake.answered_since(n) == [t0 + 4_000_000], 'an implausible state was answered'
    assert np.all(np.abs(th) < 1e3)


def test_oversized_state_is_rejected_before_decoding(ctrl):
    from robot_hinf_control.bag.cdr import encode_joint_state

    _proc, fake = ctrl
    t0, th0, rate0 = _start(fake, 30.0)
    before = _counts(fake)
    names = [f'joint{i}' for i in range(100_000)]
    big = encode_joint_state(
        t0 + 1_000_000, names, np.zeros(len(names)), np.zeros(len(names)), np.zeros(len(names))
    )
    assert len(big) > 3_000_000
    # the controller reads joint_states best effort (a lossy link must not stall the loop):
    # a 3 MB sample travels in fragments and may be lost whole on a busy machine, so it is
    # sent until one arrives; each that arrives is rejected, none reaches the law
    sent = 0
    for _ in range(5):
        fake.pub.publish(big)
        sent += 1
        if fake.probe.wait_for(
            lambda: int(_counts(fake)['rejected_oversized']) > int(before['rejected_oversized']), 10
        ):
            break
    _expect_step(fake, t0, th0, rate0, t0 + 2_000_000)
    after = _counts(fake)
    assert 1 <= int(after['rejected_oversized']) - int(before['rejected_oversized']) <= sent


def test_flood_of_junk_keeps_diagnostics_and_loop_alive(ctrl):
    from robot_hinf_control.bag.cdr import encode_joint_state

    _proc, fake = ctrl
    t0, th0, rate0 = _start(fake, 40.0)
    junk = encode_joint_state(t0, ('a', 'b'), [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    stop = threading.Event()
    sent = [0]

    def flood():
        while not stop.is_set():
            for _ in range(200):
                fake.pub.publish(junk)
            sent[0] += 200

    th = threading.Thread(target=flood, daemon=True)
    fake.probe.clear('/diagnostics')

    def during():
        return [
            st for arr in fake.probe.messages('/diagnostics') for st in arr.status if st.name == '/controller'
        ]

    th.start()
    try:
        # the flood goes on until two diagnostics came through it (an event; how fast they
        # come on a loaded machine is no claim here) and more than 5000 junk states were sent
        alive = fake.probe.wait_for(lambda: len(during()) >= 2 and sent[0] > 5000)
    finally:
        stop.set()
        th.join(WAIT_S)
    assert not th.is_alive()
    assert sent[0] > 5000
    assert alive, f'{len(during())} diagnostics during a flood of {sent[0]} messages'
    _expect_step(fake, t0, th0, rate0, t0 + 1_000_000)
    vals = _counts(fake)
    assert int(vals['rejected_missing_name']) > 1000  # 'a', 'b' ignored; joint1, joint2 missing


def test_stalled_controller_answers_the_newest_state_only(ctrl):
    """SIGSTOP the controller, queue 30 states, SIGCONT: it answers the newest only (the others
    are skipped and counted), integrating the estimates over the gap capped at max_stamp_jump."""
    proc, fake = ctrl
    t0, th0, rate0 = _start(fake, 50.0)
    before = _counts(fake)
    n = len(fake.commands())
    proc.proc.send_signal(signal.SIGSTOP)
    try:
        stamps = [t0 + (i + 1) * 1_000_000 for i in range(30)]
        for t in stamps:
            fake.state(t)
        time.sleep(0.3)
    finally:
        proc.proc.send_signal(signal.SIGCONT)
    # the newest state is answered at last (no earlier one can be after it: they are old then)
    assert fake.probe.wait_for(lambda: fake.answer(stamps[-1], n) is not None)
    new = [c for c in fake.commands()[n:] if answered_stamp(c) != -1]  # no lost-state zeros
    labels = [c.layout.dim[0].label for c in new]
    assert labels[-1] == f'stamp_ns:{stamps[-1]:019d}', labels
    assert len(new) < len(stamps)
    after = _counts(fake)
    skipped = int(after['skipped_states']) - int(before['skipped_states'])
    assert skipped == len(stamps) - len(new)
    if len(new) == 1:  # one answer for the whole backlog: one step over the capped gap
        law = _law()
        th = th0 + 0.02 * rate0
        law.post_step(th)
        np.testing.assert_allclose(fake.estimates()[-1].position, th, rtol=1e-13, atol=1e-13)


def test_sim_restart_is_followed_and_a_stray_restart_reverted(ctrl):
    _proc, fake = ctrl
    law = _law()
    t0, th0, rate0 = _start(fake, 60.0)
    th1, rate1 = _expect_step(fake, t0, th0, rate0, t0 + 1_000_000)
    t1 = t0 + 1_000_000
    before = _counts(fake)
    # a stray state stamped 0 (e.g. a probe): answered from thhat0, then reverted
    n_est = len(fake.estimates())
    fake.step(0)
    assert fake.probe.wait_for(lambda: fake.estimate(0, n_est) is not None)
    np.testing.assert_array_equal(fake.estimate(0, n_est).position, law.thhat0)
    _expect_step(fake, t1, th1, rate1, t1 + 1_000_000)  # the old timeline, restored
    vals = _counts(fake)
    assert int(vals['restarts']) - int(before['restarts']) == 1
    assert int(vals['restarts_reverted']) - int(before['restarts_reverted']) == 1
    # a real restart: stamps start again at 0 and go on; the estimates start from thhat0.
    # Not within a second of the stray one: restart-looking states are old that long (a
    # stamp-0 flood must not restart again and again; a restarted process takes longer)
    time.sleep(1.1)
    n_est = len(fake.estimates())
    fake.step(0)
    assert fake.probe.wait_for(lambda: fake.estimate(0, n_est) is not None)
    np.testing.assert_array_equal(fake.estimate(0, n_est).position, law.thhat0)
    _, r0 = law.evaluate(X, law.reference(0.0), law.thhat0)
    th, rate = _expect_step(fake, 0, law.thhat0, r0, 1_000_000)
    t = 1_000_000
    n = len(fake.commands())
    for _ in range(55):  # past confirm_after: the restart is final
        t += 1_000_000
        fake.state(t)
    assert fake.probe.wait_for(lambda: fake.answer(t, n) is not None)  # all 55 judged
    n = len(fake.commands())
    fake.state(t1 + 3_000_000)  # the old timeline again: now only a jump
    fake.step(t + 1_000_000)  # ... and the new one goes on: the only answer
    assert fake.answered_since(n) == [t + 1_000_000], fake.answered_since(n)
    st, vals = fake.fresh_diag()
    assert int(vals['restarts']) - int(before['restarts']) == 2
    assert int(vals['restarts_reverted']) - int(before['restarts_reverted']) == 1


def test_diagnostics_level_follows_the_current_condition(ctrl):
    """diagnostic_aggregator conventions: WARN while rejections happen (last second), OK again
    after; hardware_id names the controlled arm's model."""
    _proc, fake = ctrl
    t0, _th0, _rate0 = _start(fake, 70.0)
    fake.probe.clear('/diagnostics')
    fake.state(t0 + 1_000_000, position=(1e6, 0.0))  # one implausible state
    # the level is judged on the rejections since the last report: the next one is WARN
    assert fake.probe.wait_for(
        lambda: (
            fake.diag() is not None and fake.diag().level == b'\x01' and 'implausible' in fake.diag().message
        )
    ), fake.diag()
    st = fake.diag()
    assert st.hardware_id == 'rigid_2link'
    fake.step(t0 + 2_000_000)  # a valid state: running again
    assert fake.probe.wait_for(lambda: fake.diag() is not None and fake.diag().level == b'\x00'), fake.diag()


def test_descriptors_carry_ranges_and_array_lengths(ctrl):
    """What `ros2 param describe /controller gamma adaptation_gain` shows."""
    from rcl_interfaces.srv import DescribeParameters

    _proc, fake = ctrl
    res = fake.probe.call(
        DescribeParameters,
        '/controller/describe_parameters',
        DescribeParameters.Request(
            names=['gamma', 'adaptation_gain', 'kp', 'effort_limit', 'max_stamp_jump']
        ),
    )
    d = {x.name: x for x in res.descriptors}
    assert (d['gamma'].floating_point_range[0].from_value, d['gamma'].floating_point_range[0].to_value) == (
        1e-3,
        1e3,
    )
    assert 'every value in [0.0, 100000.0]' in d['adaptation_gain'].additional_constraints
    assert 'Theorem 2: 6' in d['adaptation_gain'].additional_constraints
    assert 'one per joint' in d['kp'].additional_constraints
    assert 'one per joint' in d['effort_limit'].additional_constraints
    assert d['max_stamp_jump'].floating_point_range[0].from_value == 1e-6


def test_misspelled_ros__parameters_is_an_error_naming_the_key(tmp_path):
    cfg = tmp_path / 'p.yaml'
    cfg.write_text('/**/controller:\n  ros_parameters:\n    gamma: 0.3\n')
    proc = NodeProcess(CTRL, tmp_path / 'c.log', cfg)
    try:
        assert proc.wait(WAIT_S) == 1, proc.log()
        lines = [ln for ln in proc.log().splitlines() if ln.strip()]
        assert len(lines) == 1 and 'ros_parameters' in lines[0] and 'misspelled' in lines[0], lines
    finally:
        proc.stop()


# ------------------------------------------------------------------------------- the sim


class FakeController:
    """The probe plays the controller: answers each joint_states with ``answer(msg)``."""

    def __init__(self, probe, answer, ns=''):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from robot_hinf_control.nodes.qos import data_qos

        self.probe = probe
        self.pub = probe.publisher(Float64MultiArray, f'{ns}/effort_commands')
        self.states = []
        self.answer = answer

        def cb(msg):
            self.states.append(msg)
            out = answer(msg)
            if out is not None:
                self.pub.publish(out)

        self.sub = probe.node.create_subscription(JointState, f'{ns}/joint_states', cb, data_qos(10000))
        probe.entities.append(self.sub)


def _sim_diag(probe, name):
    for arr in reversed(probe.messages('/diagnostics')):
        for st in arr.status:
            if st.name == name:
                return st, {kv.key: kv.value for kv in st.values}
    return None, None


def test_sim_saturates_an_absurd_command(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from robot_hinf_control.bag.cdr import encode_float64_multiarray

    cfg = write_params(tmp_path / 'p.yaml', sim={'mode': 'lockstep', 'duration': 0.05})
    probe = shared_probe()
    probe.subscribe(DiagnosticArray, '/diagnostics', depth=100)
    fc = FakeController(probe, lambda m: encode_float64_multiarray([1e300, -1e300]), ns='/sat')
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/sat')
    try:
        assert sim.wait(WAIT_S) == 0, sim.log()
        assert probe.wait_for(lambda: len(fc.states) >= 51)
        eff = np.array([list(m.effort) for m in fc.states])
        pos = np.array([list(m.position) + list(m.velocity) for m in fc.states])
        assert np.all(np.isfinite(pos))
        np.testing.assert_array_equal(eff[1:], np.tile([300.0, -150.0], (len(eff) - 1, 1)))
        assert 'saturated=50' in sim.log()
    finally:
        sim.stop()
        probe.close()
    _no_traceback(sim)


def test_sim_diverged_stops_integrating_and_keeps_serving(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import GetParameters
    from robot_hinf_control.bag.cdr import encode_float64_multiarray

    cfg = write_params(tmp_path / 'p.yaml', sim={'mode': 'lockstep', 'duration': 5.0, 'effort_limit': [0.0]})
    probe = shared_probe()
    probe.subscribe(DiagnosticArray, '/diagnostics', depth=100)
    fc = FakeController(probe, lambda m: encode_float64_multiarray([1e300, 1e300]), ns='/div')
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/div')
    try:
        assert sim.wait_log('plant diverged at t =', WAIT_S), sim.log()
        n = len(fc.states)
        assert n < 10
        assert all(np.all(np.isfinite(list(m.position) + list(m.velocity))) for m in fc.states)
        assert probe.wait_for(
            lambda: (
                _sim_diag(probe, '/div/sim')[0] is not None
                and _sim_diag(probe, '/div/sim')[0].level == b'\x02'
            )
        )
        st, vals = _sim_diag(probe, '/div/sim')
        assert 'plant diverged at t =' in st.message and math.isfinite(float(vals['diverged_at_s']))
        res = probe.call(
            GetParameters, '/div/sim/get_parameters', GetParameters.Request(names=['effort_limit', 'mode'])
        )
        assert res.values[1].string_value == 'lockstep'
        time.sleep(0.3)
        assert len(fc.states) == n, 'states published after the divergence'
        assert sim.proc.poll() is None, 'the sim must stay up (parameters, diagnostics)'
        assert sim.stop(signal.SIGINT) == 0, sim.log()
    finally:
        sim.stop()
        probe.close()
    _no_traceback(sim)


def _stamp(m):
    return m.header.stamp.sec * NS + m.header.stamp.nanosec


def test_realtime_sim_zeroes_a_stale_command(tmp_path):
    from robot_hinf_control.bag.cdr import CommandEncoder

    enc = CommandEncoder(2)
    cfg = write_params(
        tmp_path / 'p.yaml',
        sim={'mode': 'realtime', 'duration': 0.0, 'gravity': 0.0, 'disturbance.profile': 'none'},
    )
    probe = shared_probe()
    answered = []

    def answer(m):  # answers state 0 only, then the "controller" stalls
        t = m.header.stamp.sec * NS + m.header.stamp.nanosec
        if not answered:
            answered.append(t)
            return enc.encode(t, (5.0, -5.0))
        return None

    fc = FakeController(probe, answer, ns='/stale')
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/stale')
    try:
        assert probe.wait_for(lambda: len({_stamp(m) for m in fc.states}) > 200), sim.log()
        # while it waits the sim publishes state k again every period (state_resends): one
        # state per stamp, the last copy (as the recorder keeps it)
        by_stamp = {_stamp(m): m for m in list(fc.states)}
        assert len(by_stamp) < len(fc.states), 'no state was published again while waiting'
        eff = np.array([list(by_stamp[t].effort) for t in sorted(by_stamp)[:200]])
        held = np.flatnonzero(np.all(eff == [5.0, -5.0], axis=1))
        # the answer to state 0 acts over periods 0..max_lag (2) at most: then the sim waits
        # command_timeout (0.1 s) for a fresher one, declares the controller lost and goes on
        # with zero effort
        assert held.size >= 1 and held[-1] <= 3 and np.all(np.diff(held) == 1), held
        assert np.all(eff[held[-1] + 1 :] == 0.0)
        assert 'the controller is lost' in sim.log()
        assert sim.stop(signal.SIGINT) == 0, sim.log()
    finally:
        sim.stop()
        probe.close()
    _no_traceback(sim)


# ------------------------------------------------------------------ run_experiment, graph


def _run_experiment(tmp_path, *args, timeout=240):
    return subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.cli.run_experiment', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=ros_env(),
    )


def test_run_experiment_reports_a_divergence_in_one_line(tmp_path):
    """The rigid law on the elastic arm runs away: the sim stops, run_experiment exits 3 with
    one line, analyze_bag shows the run up to the divergence."""
    out = tmp_path / 'bag'
    r = _run_experiment(
        tmp_path,
        'config/elastic.yaml',
        '--output',
        str(out),
        '--duration',
        '3',
        '--set',
        'sim.mode=lockstep',
        '--set',
        'controller.law=adaptive_hinf',
        '--set',
        'controller.adaptation_gain=[200.0]',
        '--set',
        'sim.effort_limit=[0.0]',
        '--set',
        'controller.effort_limit=[0.0]',
    )
    assert r.returncode == 3, r.stdout[-2000:] + r.stderr[-2000:]
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and 'plant diverged at t =' in lines[0], r.stderr
    a = subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.cli.analyze_bag', str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env=ros_env(),
    )
    assert a.returncode == 0, a.stderr[-2000:]
    assert 'plant diverged at [s]' in a.stdout and 'Traceback' not in a.stderr


def test_run_experiment_startup_failure_is_one_line(tmp_path):
    r = _run_experiment(
        tmp_path,
        'config/paper_rigid.yaml',
        '--output',
        str(tmp_path / 'b'),
        '--duration',
        '1',
        '--set',
        'controller.alpha2=2.9',
    )
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert 'controller failed at start-up' in lines[0] and 'mu1' in lines[0], lines[0]
    assert 'Traceback' not in r.stderr
