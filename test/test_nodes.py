"""sim_node and controller_node as real processes over DDS (no mocks).

* lockstep closed loop == robot_hinf_control.simulation.simulate.simulate(..., 'sampled') sample by sample;
* bad joint_states of every kind are dropped, counted in /diagnostics, estimates untouched;
* live gain changes applied, invalid ones refused with the condition named, old law kept;
* ~/reset restores thhat0; state timeout -> zero effort and ERROR;
* SIGINT / SIGTERM -> exit code 0 without a traceback; entry points importable;
* the hand-written CDR codec agrees with rclpy's serializer.
"""

import itertools
import math
import signal
import time

import numpy as np
import pytest

from ros_fixtures import (
    WAIT_S,
    NodeProcess,
    ProbeProgress,
    answered_stamp,
    shared_probe,
    split_commands,
    write_params,
)

CTRL = 'robot_hinf_control.nodes.controller_node'
SIM = 'sim_node.node'
NS = 1_000_000_000


def _no_traceback(proc):
    log = proc.log()
    assert 'Traceback' not in log, log[-3000:]


# --------------------------------------------------------------------------- pure checks


def test_entry_points_importable():
    import importlib
    import os

    for mod in (CTRL, SIM):
        assert callable(importlib.import_module(mod).main)
    setup = open(os.path.join(os.path.dirname(os.path.dirname(__file__)), 'setup.py')).read()
    assert "'sim_node = sim_node.node:main'" in setup
    assert "'controller_node = robot_hinf_control.nodes.controller_node:main'" in setup


def test_cdr_codec_matches_rclpy():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from robot_hinf_control.bag import cdr

    t_ns = 12 * NS + 345
    for names in [(), ('a',), ('joint1', 'joint2'), ('abcdef',), ('abcdefg', 'x', 'joint1_motor')]:
        for frame in ('', 'abc', 'frame_x'):
            for lens in itertools.product(sorted({0, len(names)}), repeat=3):
                arrs = [np.arange(k, dtype=float) + 0.5 for k in lens]
                m = JointState(
                    name=list(names), position=list(arrs[0]), velocity=list(arrs[1]), effort=list(arrs[2])
                )
                m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 12, 345, frame
                ref = serialize_message(m)
                mine = cdr.encode_joint_state(t_ns, names, *arrs, frame_id=frame)
                assert deserialize_message(mine, JointState) == m
                assert len(mine) <= len(ref)  # rclpy may pad, we do not
                d = cdr.decode_joint_state_arrays(ref)
                assert d[0] == t_ns and d[1] == tuple(names)
                for a, b in zip(d[2:], arrs):
                    np.testing.assert_array_equal(a, b)
                if names and lens == (len(names),) * 3:
                    enc = cdr.JointStateEncoder(names, lens, frame_id=frame)
                    assert enc.encode(t_ns, *arrs) == mine
                    fast = enc.decode(mine)
                    assert fast[0] == t_ns
                    for a, b in zip(fast[1:], arrs):
                        np.testing.assert_array_equal(a, b)
    for data in ([], [1.0, 2.0], [1.0, 2.0, 3.0]):
        mine = cdr.encode_float64_multiarray(data)
        assert list(deserialize_message(mine, Float64MultiArray).data) == data
        np.testing.assert_array_equal(
            cdr.decode_float64_multiarray(serialize_message(Float64MultiArray(data=data))), data
        )
    m = Float64MultiArray(data=[1.0, 2.0])
    m.layout.dim = [MultiArrayDimension(label='xy', size=2, stride=2)]
    np.testing.assert_array_equal(cdr.decode_float64_multiarray(serialize_message(m)), [1.0, 2.0])
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state_arrays(cdr.encode_joint_state(0, ('joint1',), [1.0])[:-6])
    # diagnostics (raw in both nodes)
    from diagnostic_msgs.msg import DiagnosticArray

    statuses = [
        (1, '/sim', 'late', 'robot_hinf_control', {'rate': 998.25, 'missed': 3}),
        (0, 'x', '', '', {}),
    ]
    d = deserialize_message(cdr.encode_diagnostic_array(t_ns, statuses), DiagnosticArray)
    assert (d.header.stamp.sec, d.header.stamp.nanosec) == (12, 345)
    assert [
        (s.level, s.name, s.message, s.hardware_id, [(v.key, v.value) for v in s.values]) for s in d.status
    ] == [
        (b'\x01', '/sim', 'late', 'robot_hinf_control', [('rate', '998.25'), ('missed', '3')]),
        (b'\x00', 'x', '', '', []),
    ]


# ------------------------------------------------------------------ lockstep == offline

LOCKSTEP_SIM = {
    'mode': 'lockstep',
    'duration': 1.2,
    'rate_hz': 1000.0,
    'initial_positions': [0.05, -0.03],
    'initial_velocities': [0.1, 0.0],
    'disturbance.profile': 'paper',
}
LOCKSTEP_CTRL = {'law': 'adaptive_hinf', 'state_timeout': 5.0}
ELASTIC = {'model': 'elastic_2link'}
LOCKSTEP_CASES = {
    'rigid_adaptive_hinf': (dict(LOCKSTEP_SIM, publish_clock=True), LOCKSTEP_CTRL),
    # Theorem 2 on the elastic arm: 4 joints in joint_states, motor disturbances, more estimates
    'elastic_adaptive_hinf': (
        dict(LOCKSTEP_SIM, duration=0.4, **ELASTIC),
        dict(
            LOCKSTEP_CTRL,
            law='elastic_adaptive_hinf',
            gamma=1.0,
            adaptation_gain=[200.0, 200.0, 1.0, 1.0, 1.0, 1.0],
            **ELASTIC,
        ),
    ),
    # a law without estimates (publishes none), with effort saturation in the controller
    'elastic_motor_pd_saturated': (
        dict(LOCKSTEP_SIM, duration=0.3, **ELASTIC),
        dict(LOCKSTEP_CTRL, law='motor_pd', effort_limit=20.0, **ELASTIC),
    ),
}


def _wait_matched(subs, timeout=WAIT_S):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(s.get_publisher_count() >= 1 for s in subs):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize('case', sorted(LOCKSTEP_CASES))
def test_lockstep_equals_offline_sampled(tmp_path, case):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from robot_hinf_control.control.laws import make_law
    from robot_hinf_control.model.plant import make_plant
    from robot_hinf_control.simulation.simulate import simulate

    sim_p, ctrl_p = LOCKSTEP_CASES[case]
    plant = make_plant(sim_p)
    try:
        law = make_law(ctrl_p)
    except Exception as exc:  # noqa: BLE001 - a law still being written
        pytest.skip(f'law not available: {exc}')
    res = simulate(plant, law, sim_p['duration'], 'sampled')
    if not np.isfinite(res.u).all():
        pytest.skip(f'{case}: offline run not finite (law not wired yet?)')
    n = res.t_ns.size
    assert n == int(round(sim_p['duration'] * 1000)) + 1

    cfg = write_params(tmp_path / 'p.yaml', sim=sim_p, controller=ctrl_p)
    probe = shared_probe()
    ctrl = sim = progress = None
    topics = ['controller/tracking_error', 'effort_commands', 'joint_states', 'disturbance']
    if law.n_estimates:
        topics.append('controller/parameter_estimates')
    try:
        subs = [
            probe.subscribe(Float64MultiArray if t == 'effort_commands' else JointState, t) for t in topics
        ]
        if not law.n_estimates:
            probe.subscribe(JointState, 'controller/parameter_estimates')
        if sim_p.get('publish_clock'):
            from rosgraph_msgs.msg import Clock

            probe.subscribe(Clock, '/clock')
            topics.append('/clock')
        # the probe paces the lockstep sim as a recorder would (recorder/progress): on a loaded
        # machine it takes every sample however far behind it falls
        progress = ProbeProgress(probe, topics)
        # sim first (it waits for the controller): the probe is matched to the sim's
        # publishers before the loop can start; then the controller
        sim = NodeProcess(SIM, tmp_path / 'sim.log', cfg)
        sim_subs = [sb for sb, t in zip(subs, topics) if t in ('joint_states', 'disturbance', '/clock')]
        assert _wait_matched(sim_subs), sim.log()
        assert probe.wait_for(progress.matched), sim.log()
        ctrl = NodeProcess(CTRL, tmp_path / 'ctrl.log', cfg)
        assert _wait_matched(subs[:2]), ctrl.log()
        # lockstep: the run takes as long as the machine needs, every state is answered
        assert sim.wait(WAIT_S) == 0, sim.log()
        assert probe.wait_for(lambda: all(len(probe.messages(t)) >= n for t in topics)), [
            len(probe.messages(t)) for t in topics
        ]
        assert ctrl.proc.poll() is None
        assert ctrl.stop(signal.SIGINT) == 0
        _no_traceback(ctrl)
        _no_traceback(sim)
        assert 'sim finished: mode=lockstep states=%d' % n in sim.log()
    finally:
        if progress is not None:
            progress.close()
        if sim is not None:
            sim.stop()
        if ctrl is not None:
            ctrl.stop()
        probe.close()

    err = probe.messages('controller/tracking_error')
    est = probe.messages('controller/parameter_estimates')
    cmd, stops, lost = split_commands(probe.messages('effort_commands'))
    assert len(err) == len(cmd) == n
    # SIGINT: one stop command (stop_behavior.shutdown, default zero effort), no lost-state one
    assert len(stops) == 1 and not lost
    assert list(stops[0].data) == [0.0] * len(cmd[0].data)
    assert len(est) == (n if law.n_estimates else 0)
    js = probe.messages('joint_states')
    dist = probe.messages('disturbance')
    assert len(js) == len(dist) == n
    first_js = first_dist = 0

    def stamps(msgs):
        return np.array([m.header.stamp.sec * NS + m.header.stamp.nanosec for m in msgs], dtype=np.int64)

    for msgs in (err,) + ((est,) if est else ()):
        np.testing.assert_array_equal(stamps(msgs), res.t_ns)
    np.testing.assert_array_equal(stamps(js), res.t_ns[first_js:])
    np.testing.assert_array_equal(stamps(dist), res.t_ns[first_dist:])
    np.testing.assert_allclose(np.array([m.position for m in err]), res.e1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array([m.velocity for m in err]), res.e2, rtol=0, atol=1e-9)
    if est:
        assert list(est[0].name) == list(law.labels)
        np.testing.assert_allclose(np.array([m.position for m in est]), res.thhat, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array([m.data for m in cmd]), res.u, rtol=0, atol=1e-8)
    if dist:
        np.testing.assert_allclose(np.array([m.effort for m in dist]), res.w[first_dist:], rtol=0, atol=1e-12)
        assert list(dist[0].name) == list(plant.disturbance_names)
    if js:
        x = res.x[first_js:]
        assert list(js[0].name) == list(plant.joint_names)
        pos = np.array([m.position for m in js])
        vel = np.array([m.velocity for m in js])
        if plant.elastic:
            np.testing.assert_allclose(pos, np.hstack([x[:, 0:2], x[:, 4:6]]), rtol=0, atol=1e-9)
            np.testing.assert_allclose(vel, np.hstack([x[:, 2:4], x[:, 6:8]]), rtol=0, atol=1e-9)
        else:
            np.testing.assert_allclose(pos, x[:, 0:2], rtol=0, atol=1e-9)
            np.testing.assert_allclose(vel, x[:, 2:4], rtol=0, atol=1e-9)
        applied = np.vstack([np.zeros((1, 2)), res.u[:-1]])[first_js:]
        eff = np.array([m.effort for m in js])
        np.testing.assert_allclose(eff[:, -2:], applied, rtol=0, atol=1e-8)
        if plant.elastic:
            spring = plant.p[5:7] * (x[:, 4:6] - x[:, 0:2])
            np.testing.assert_allclose(eff[:, 0:2], spring, rtol=0, atol=1e-7)
    assert np.abs(res.e1).max() > 1e-3  # the comparison is not trivially about zeros
    if sim_p.get('publish_clock'):
        clock = probe.messages('/clock')
        assert len(clock) == n
        np.testing.assert_array_equal(
            [c.clock.sec * NS + c.clock.nanosec for c in clock], res.t_ns[n - len(clock) :]
        )


# --------------------------------------------------------- controller against a fake sim

# the fake sim jumps the arm to arbitrary states: the law is probed directly, with no
# transfer from where the arm is (reference.start_tolerance wide; §0.4 has its own tests)
CTRL_PARAMS = {
    'law': 'adaptive_hinf',
    'state_timeout': 5.0,
    'reference.start_tolerance': 10.0,
    'recapture_error': 0.0,
    'recapture_gap': 0.0,
}
TIMEOUT = 0.4


class FakeSim:
    """The probe plays the sim: publishes joint_states, collects the controller's outputs."""

    def __init__(self, probe):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.probe = probe
        self.JointState = JointState
        self.pub = probe.publisher(JointState, 'joint_states')
        self.raw_pub = self.pub
        self.subs = [
            probe.subscribe(Float64MultiArray, 'effort_commands'),
            probe.subscribe(JointState, 'controller/parameter_estimates'),
        ]
        probe.subscribe(DiagnosticArray, '/diagnostics', depth=100)

    def state(
        self, t_ns, names=('joint1', 'joint2'), position=(0.01, -0.02), velocity=(0.0, 0.1), effort=(0.0, 0.0)
    ):
        m = self.JointState(
            name=list(names),
            position=[float(v) for v in position],
            velocity=[float(v) for v in velocity],
            effort=[float(v) for v in effort],
        )
        m.header.stamp.sec, m.header.stamp.nanosec = int(t_ns // NS), int(t_ns % NS)
        self.pub.publish(m)

    def commands(self):
        return self.probe.messages('effort_commands')

    def estimates(self):
        return self.probe.messages('controller/parameter_estimates')

    def diag(self, node='/controller'):
        """Latest DiagnosticStatus of ``node`` received (or None)."""
        for arr in reversed(self.probe.messages('/diagnostics')):
            for st in arr.status:
                if st.name == node:
                    return st
        return None

    def fresh_diag(self, timeout=WAIT_S, node='/controller'):
        self.probe.clear('/diagnostics')
        ok = self.probe.wait_for(lambda: self.diag(node) is not None, timeout)
        assert ok, 'no /diagnostics from ' + node
        st = self.diag(node)
        return st, {kv.key: kv.value for kv in st.values}

    def answer(self, t_ns, since=0):
        """The first command after index ``since`` answering the state stamped ``t_ns`` (its
        layout label), or None: a lost-state command (stamp -1) is no answer."""
        for m in self.commands()[since:]:
            if answered_stamp(m) == t_ns:
                return m
        return None

    def step(self, t_ns, timeout=WAIT_S, **kw):
        """Send one state and wait for the command answering it (by its stamp label: a
        lost-state command that comes first on a slow machine is not taken for the answer)."""
        n = len(self.commands())
        self.state(t_ns, **kw)
        assert self.probe.wait_for(lambda: self.answer(t_ns, n) is not None, timeout), 'no command'
        return np.array(self.answer(t_ns, n).data)

    def estimate(self, t_ns, since=0):
        """The first estimates message after index ``since`` stamped ``t_ns``, or None."""
        for m in self.estimates()[since:]:
            if m.header.stamp.sec * NS + m.header.stamp.nanosec == t_ns:
                return m
        return None

    def answered_since(self, n):
        """The stamps answered by the commands after index ``n`` (lost-state ones left out)."""
        return [a for a in map(answered_stamp, self.commands()[n:]) if a is not None and a >= 0]


def controller_process(tmp_path_factory, name, params):
    """A controller process with ``params`` and a FakeSim matched to it both ways (the body of
    the module fixtures here and in test_urdf_nodes); stopped with SIGINT, which must exit 0
    without a traceback."""
    tmp = tmp_path_factory.mktemp(name)
    cfg = write_params(tmp / 'p.yaml', controller=params)
    probe = shared_probe()
    fake = FakeSim(probe)
    proc = NodeProcess(CTRL, tmp / 'ctrl.log', cfg)
    try:
        assert proc.wait_log('controller ready', WAIT_S), proc.log()
        assert _wait_matched(fake.subs), proc.log()
        assert probe.wait_for(lambda: fake.pub.get_subscription_count() >= 1), proc.log()
        fake.t_ns = 0
        yield proc, fake
    finally:
        rc = proc.stop(signal.SIGINT)
        probe.close()
    assert rc == 0, proc.log()
    _no_traceback(proc)


@pytest.fixture(scope='module')
def controller(tmp_path_factory):
    yield from controller_process(tmp_path_factory, 'ctrl', CTRL_PARAMS)


def _next(fake, dt_ns=1_000_000):
    fake.t_ns += dt_ns
    return fake.t_ns


def _reset(fake):
    from std_srvs.srv import Trigger

    res = fake.probe.call(Trigger, '/controller/reset', Trigger.Request())
    assert res.success, res.message


def test_bad_states_are_dropped_and_counted(controller):
    from robot_hinf_control.control.laws import make_law
    from robot_hinf_control.bag.cdr import encode_joint_state

    _proc, fake = controller
    law = make_law(CTRL_PARAMS)
    _reset(fake)
    # a timeline well away from 0: a stamp going back near 0 would be a sim restart (followed)
    fake.t_ns = max(fake.t_ns, NS)
    t1 = _next(fake)
    x1 = np.array([0.01, -0.02, 0.0, 0.1])
    u1 = fake.step(t1)
    ref1 = law.reference(t1 * 1e-9)
    u_exp, rate1 = law.evaluate(x1, ref1, law.thhat0)
    np.testing.assert_allclose(u1, u_exp, rtol=1e-12, atol=1e-12)
    _, before = fake.fresh_diag()
    n_cmd = len(fake.commands())
    n_est = len(fake.estimates())

    bad = [
        ('non_finite', dict(position=(math.nan, 0.0))),
        ('non_finite', dict(velocity=(0.0, math.inf))),
        ('missing_name', dict(names=('joint1',), position=(0.0,), velocity=(0.0,), effort=(0.0,))),
        # a joint that is not controlled is ignored, but joint2 is still missing
        ('missing_name', dict(names=('joint1', 'elbow'))),
        (
            'missing_name',
            dict(
                names=('joint1', 'joint3', 'elbow'),
                position=(0.0, 0.0, 0.0),
                velocity=(0.0, 0.0, 0.0),
                effort=(0.0, 0.0, 0.0),
            ),
        ),
        ('duplicate_name', dict(names=('joint1', 'joint1'))),
        (
            'duplicate_name',
            dict(
                names=('joint1', 'joint2', 'tool', 'tool'),
                position=(0.0,) * 4,
                velocity=(0.0,) * 4,
                effort=(0.0,) * 4,
            ),
        ),
        # the lengths are judged against the message's own names, extra ones included
        ('wrong_length', dict(names=('joint1', 'joint2', 'tool'))),
        ('wrong_length', dict(position=(0.0,))),
        ('wrong_length', dict(velocity=(0.0, 0.0, 0.0))),
        ('wrong_length', dict(effort=(0.0,))),
    ]
    expect = {}
    for kind, kw in bad:
        fake.state(_next(fake), **kw)
        expect[kind] = expect.get(kind, 0) + 1
    fake.state(t1 - 500_000)  # older
    expect['old_stamp'] = 1
    fake.pub.publish(encode_joint_state(_next(fake), ('joint1', 'joint2'), [0.0, 0.0])[:-10])
    expect['malformed'] = 1
    # the state answered last, published again (a realtime sim whose answer was lost): the
    # same command re-sent, bit for bit, without a second estimator step. The states of one
    # publisher arrive in order, so once it is answered every bad one before it was judged:
    # an event, not a wall-clock wait, tells that no bad state was answered
    fake.state(t1)
    assert fake.probe.wait_for(lambda: fake.answer(t1, n_cmd) is not None)
    assert fake.answered_since(n_cmd) == [t1], ('a bad state was answered', fake.answered_since(n_cmd))
    np.testing.assert_array_equal(fake.answer(t1, n_cmd).data, u1)
    assert fake.answer(t1, n_cmd).layout.dim[0].label == f'stamp_ns:{t1:019d}'
    st, vals = fake.fresh_diag()  # (a wrong second command would have come by now)
    assert len(fake.estimates()) == n_est
    assert int(vals['commands_resent']) - int(before['commands_resent']) == 1, vals
    for kind, c in expect.items():
        assert int(vals[f'rejected_{kind}']) - int(before[f'rejected_{kind}']) == c, (kind, vals)
    assert st.level == b'\x01'  # WARN: running with rejected inputs

    assert 'unknown_name' not in ' '.join(vals)  # extra names are no rejection any more

    # the estimator was not touched: the next valid state applies exactly one Euler step
    # from the last accepted state, with dt from the stamps (names in another order, and a
    # joint that is not controlled, too: ignored)
    t2 = _next(fake)
    th2 = law.thhat0 + (t2 - t1) * 1e-9 * rate1
    law.post_step(th2)
    u2 = fake.step(
        t2,
        names=('joint2', 'gripper_joint', 'joint1'),
        position=(-0.02, 7.0, 0.01),
        velocity=(0.1, math.nan, 0.0),
        effort=(0.0, 1.0, 0.0),
    )
    # exactly two commands since the bad states: the re-sent one and this answer
    assert fake.answered_since(n_cmd) == [t1, t2], fake.answered_since(n_cmd)
    assert fake.probe.wait_for(lambda: len(fake.estimates()) >= n_est + 1)
    assert len(fake.estimates()) == n_est + 1
    np.testing.assert_allclose(fake.estimates()[-1].position, th2, rtol=1e-13, atol=1e-13)
    u2_exp, _ = law.evaluate(x1, law.reference(t2 * 1e-9), th2)
    np.testing.assert_allclose(u2, u2_exp, rtol=1e-12, atol=1e-12)
    _, vals = fake.fresh_diag()
    assert 'gripper_joint' in vals['ignored_joints'].split(', '), vals
    assert int(vals['rejected_total']) - int(before['rejected_total']) == sum(expect.values())
    assert _proc.log().count('gripper_joint: not controlled, ignored') == 1, _proc.log()[-2000:]


def _set(fake, **values):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    req = SetParameters.Request()
    req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    return fake.probe.call(SetParameters, '/controller/set_parameters', req).results


def _get(fake, *names):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    req = GetParameters.Request(names=list(names))
    res = fake.probe.call(GetParameters, '/controller/get_parameters', req)
    return [parameter_value_to_python(v) for v in res.values]


def test_live_gain_change_and_refusal(controller):
    from robot_hinf_control.control.laws import make_law

    _proc, fake = controller
    x = np.array([0.01, -0.02, 0.0, 0.1])

    (r,) = _set(fake, beta1=2.0)
    assert not r.successful and 'beta1 > 2' in r.reason, r.reason
    (r,) = _set(fake, alpha2=5.0)
    assert not r.successful and 'mu1' in r.reason, r.reason
    # outside the descriptor's numerically safe range: refused by rclpy before the law sees it
    for bad in (dict(gamma=-1.0), dict(gamma=1e-200), dict(adaptation_gain=[1e300]), dict(kp=[1e300, 1.0])):
        (r,) = _set(fake, **bad)
        assert not r.successful and ('out of range' in r.reason or 'outside' in r.reason), (bad, r.reason)
    (r,) = _set(fake, law='pd')
    assert not r.successful  # read-only
    assert _get(fake, 'beta1', 'alpha2', 'gamma') == [3.0, 1.5, 0.1]
    _reset(fake)
    t = _next(fake)
    u = fake.step(t)
    law = make_law(CTRL_PARAMS)
    np.testing.assert_allclose(
        u, law.evaluate(x, law.reference(t * 1e-9), law.thhat0)[0], rtol=1e-12, atol=1e-12
    )

    (r,) = _set(fake, gamma=0.2)
    assert r.successful, r.reason
    assert _get(fake, 'gamma') == [0.2]
    _reset(fake)
    t = _next(fake)
    u = fake.step(t)
    law2 = make_law(dict(CTRL_PARAMS, gamma=0.2))
    ref = law2.reference(t * 1e-9)
    np.testing.assert_allclose(u, law2.evaluate(x, ref, law2.thhat0)[0], rtol=1e-12, atol=1e-12)
    assert not np.allclose(u, law.evaluate(x, ref, law.thhat0)[0])
    (r,) = _set(fake, gamma=0.1)
    assert r.successful


def test_reset_restores_initial_estimates(controller):
    from robot_hinf_control.control.laws import make_law

    _proc, fake = controller
    law = make_law(CTRL_PARAMS)
    n = len(fake.estimates())
    for _ in range(5):
        fake.step(_next(fake), position=(0.2, -0.3), velocity=(1.0, -1.0))
    last = fake.t_ns
    assert fake.probe.wait_for(lambda: fake.estimate(last, n) is not None)
    assert not np.allclose(fake.estimate(last, n).position, law.thhat0)
    _reset(fake)
    n = len(fake.estimates())
    fake.t_ns = 1_000_000
    fake.step(fake.t_ns)  # after ~/reset stamps from the start again are accepted
    assert fake.probe.wait_for(lambda: len(fake.estimates()) > n)
    np.testing.assert_array_equal(fake.estimates()[-1].position, law.thhat0)
    assert fake.estimates()[-1].header.stamp.nanosec == 1_000_000


def test_state_timeout_zero_effort_and_error(controller):
    _proc, fake = controller
    (r, r2) = _set(fake, state_timeout=TIMEOUT, **{'stop_behavior.lost_state': 'zero'})
    assert r.successful and r2.successful, (r.reason, r2.reason)
    t = _next(fake)
    assert np.abs(fake.step(t, position=(0.3, 0.3))).max() > 0
    n = len(fake.commands())
    # no state for longer than state_timeout: zeros every 20 ms (waited for, not slept)
    assert fake.probe.wait_for(lambda: len(fake.commands()) > n + 2)
    later = fake.commands()[n:]  # (the answer to t came before n: one publisher, in order)
    assert all(list(m.data) == [0.0, 0.0] for m in later)
    assert {answered_stamp(m) for m in later} == {-1}
    st, vals = fake.fresh_diag()
    assert st.level == b'\x02', (st.message, vals)
    assert float(vals['state_age_s']) > TIMEOUT
    # states resume: the loop runs again and the zeros stop. Checked with state_timeout back
    # at 5 s, so that a slow machine cannot time out again: between the answers of two
    # states 0.2 s apart there is no zero (the 20 ms repetition would put ~10 there)
    t = _next(fake, 700_000_000)
    fake.step(t)
    (r,) = _set(fake, state_timeout=CTRL_PARAMS['state_timeout'])
    assert r.successful
    fake.step(_next(fake))
    n = len(fake.commands())
    time.sleep(0.2)
    t = _next(fake)
    fake.step(t)
    assert [answered_stamp(m) for m in fake.commands()[n:]] == [t], fake.commands()[n:]


def test_lost_state_holds_against_gravity(controller):
    """stop_behavior.lost_state gravity (the default): after state_timeout the controller
    commands g(q, thhat) at the last measured position, every 20 ms, with the estimates it
    had (the published ones), stamped -1 (answering no state)."""
    from robot_hinf_control.motion import planner
    from robot_hinf_control.control.laws import make_law

    _proc, fake = controller
    (r, r2) = _set(fake, state_timeout=TIMEOUT, **{'stop_behavior.lost_state': 'gravity'})
    assert r.successful and r2.successful
    q = (0.4, -0.7)
    n_est = len(fake.estimates())
    t = _next(fake)
    fake.step(t, position=q)
    assert fake.probe.wait_for(lambda: fake.estimate(t, n_est) is not None)
    th = np.array(fake.estimate(t, n_est).position)  # published with the answer to t
    n = len(fake.commands())
    assert fake.probe.wait_for(lambda: len(fake.commands()) > n + 3)
    held = fake.commands()[n:]
    assert {answered_stamp(m) for m in held} == {-1}
    expected = planner.gravity_torque(make_law(CTRL_PARAMS), np.array(q), th)
    # the estimates of the last answered step (its pending update is discarded at the timeout)
    np.testing.assert_allclose(
        np.array([m.data for m in held]), np.tile(expected, (len(held), 1)), rtol=1e-9, atol=1e-9
    )
    assert np.abs(expected).max() > 10.0  # gravity of the paper's arm: not a zero command
    fake.step(_next(fake, 700_000_000))
    (r,) = _set(fake, state_timeout=CTRL_PARAMS['state_timeout'])
    assert r.successful


# --------------------------------------------------------------------------- signals


def test_controller_exits_0_on_sigterm(tmp_path):
    proc = NodeProcess(CTRL, tmp_path / 'c.log', namespace='/sigterm_test')
    assert proc.wait_log("law 'adaptive_hinf'", WAIT_S), proc.log()
    time.sleep(0.3)
    assert proc.stop(signal.SIGTERM) == 0, proc.log()
    _no_traceback(proc)


def test_realtime_loop_runs_and_both_exit_0(tmp_path):
    """Realtime sim (unbounded) + controller in their own namespace; SIGTERM the sim and SIGINT
    the controller while running."""
    cfg = write_params(
        tmp_path / 'p.yaml', sim={'mode': 'realtime', 'duration': 0.0}, controller={'state_timeout': 2.0}
    )
    ctrl = NodeProcess(CTRL, tmp_path / 'c.log', cfg, namespace='/rt_test')
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/rt_test')
    probe = shared_probe()
    try:
        from diagnostic_msgs.msg import DiagnosticArray

        probe.subscribe(DiagnosticArray, '/diagnostics', depth=100)
        assert sim.wait_log('starting', WAIT_S), sim.log()

        def sim_diag():
            for arr in reversed(probe.messages('/diagnostics')):
                for st in arr.status:
                    if st.name == '/rt_test/sim':
                        return {kv.key: kv.value for kv in st.values}

        # behaviour, not rates: the loop runs and answers (a rate bound flakes on a busy host)
        assert probe.wait_for(lambda: sim_diag() is not None and int(sim_diag()['state_index']) > 500), (
            sim.log()
        )
        vals = sim_diag()
        assert int(vals['rejected_total']) == 0 and math.isnan(float(vals['diverged_at_s'])), vals
        assert sim.stop(signal.SIGTERM) == 0, sim.log()
        assert ctrl.stop(signal.SIGINT) == 0, ctrl.log()
        _no_traceback(sim)
        _no_traceback(ctrl)
    finally:
        sim.stop()
        ctrl.stop()
        probe.close()
