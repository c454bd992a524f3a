"""bag_recorder over real DDS: a test node publishes, the recorder (a subprocess) records.

* SIGTERM -> finalized bag, exactly N messages per topic, passes check_bag --strict --rosbags,
  the `sim` node's parameters in custom_data (no `controller` node: recorded without, warned);
* SIGKILL while publishing -> the file reads (truncation warning) and holds an exact prefix of
  what was published, missing at most the last ~1 s; recover_bag makes it a conformant bag.
"""

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from robot_hinf_control.bag import BagTruncatedWarning, cdr, read_bag, recover_bag  # noqa: E402

import domains  # noqa: E402
from test_bag_io import run_check_bag  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOMAIN = domains.reserve(50, 50)
# the hang guard of every wait on an event (ros_fixtures.WAIT_S; that module is not imported
# here: it sets another ROS_DOMAIN_ID at import)
WAIT_S = 120.0
NAMES = ['joint1', 'joint2']


def _env():
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(DOMAIN)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture(scope='module')
def ros():
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    yield ctx
    rclpy.shutdown(context=ctx)


class Publisher:
    """A node named `sim` (with a few parameters, spun in a thread) publishing raw CDR."""

    def __init__(self, ctx):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.node = rclpy.create_node('sim', context=ctx)
        self.node.declare_parameter('model', 'rigid_2link')
        self.node.declare_parameter('mass', [1.5, 2.5])
        self.node.declare_parameter('rate_hz', 1000.0)
        data = QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
        )
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.pubs = {
            'joint_states': self.node.create_publisher(JointState, 'joint_states', data),
            'effort_commands': self.node.create_publisher(Float64MultiArray, 'effort_commands', data),
            'controller/tracking_error': self.node.create_publisher(
                JointState, 'controller/tracking_error', data
            ),
            'sim/true_parameters': self.node.create_publisher(JointState, 'sim/true_parameters', latched),
        }
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.running = True
        self.thread.start()

    def _spin(self):
        while self.running:
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                return

    def wait_matched(self, topics, timeout=WAIT_S):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(self.pubs[t].get_subscription_count() >= 1 for t in topics):
                return
            time.sleep(0.05)
        raise AssertionError(f'recorder did not match {topics} within {timeout} s')

    def publish_step(self, k, topics):
        t = 10**9 + k * 1_000_000
        for topic in topics:
            if topic == 'effort_commands':
                data = cdr.encode_float64_multiarray([k, -k])
            else:
                data = cdr.encode_joint_state(t, NAMES, [k, 2 * k], [0.5, 0.25], [1.0, k])
            self.pubs[topic].publish(data)

    def close(self):
        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()


def start_recorder(out, *extra):
    cmd = [
        sys.executable,
        '-m',
        'robot_hinf_control.nodes.bag_recorder',
        '--ros-args',
        '-p',
        f'output:={out}',
        '-p',
        'parameter_timeout:=5.0',
        *extra,
    ]
    log = open(str(out) + '.log', 'w')
    proc = subprocess.Popen(cmd, env=_env(), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    end = time.monotonic() + WAIT_S
    while not os.path.exists(os.path.join(out, '.ready')):
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            proc.wait(timeout=10)
            raise AssertionError(f'recorder not ready: {open(str(out) + ".log").read()}')
        time.sleep(0.05)
    return proc


def stop(proc, sig=signal.SIGTERM, timeout=60):
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
        raise AssertionError('recorder did not exit after signal') from None


def cleanup(proc, pub=None):
    """The ``finally`` of every recorder test: a recorder still running is killed, the
    publisher's node closed."""
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)
    if pub is not None:
        pub.close()


def test_sigterm_records_everything(ros, tmp_path):
    out = tmp_path / 'rec'
    proc = start_recorder(out)
    pub = None
    try:
        pub = Publisher(ros)
        # a `controller` without parameter services: its declarations on /parameter_events
        # are the recorder's fallback
        ctrl = rclpy.create_node('controller', context=ros, start_parameter_services=False)
        evpub = getattr(ctrl, '_parameter_event_publisher', None)
        end = time.monotonic() + WAIT_S
        while evpub is not None and evpub.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.05)
        ctrl.declare_parameter('law', 'adaptive_hinf')
        ctrl.declare_parameter('gamma', 0.2)
        topics = ['joint_states', 'effort_commands', 'controller/tracking_error']
        pub.wait_matched(topics + ['sim/true_parameters'])
        pub.publish_step(0, ['sim/true_parameters'])
        n = 1500
        for k in range(n):
            pub.publish_step(k, topics)
            if k % 50 == 0:
                time.sleep(0.02)  # ~1.5 kHz bursts, well inside the depth of 1000
        # let parameters be fetched (the `sim` node answers; there is no `controller`)
        end = time.monotonic() + WAIT_S
        while time.monotonic() < end:
            if 'sim_parameters' in open(out / 'metadata.yaml').read():
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f'sim parameters not stored within {WAIT_S} s')
        # a gain change (-> /parameter_events) and a diagnostics message, both serialized
        # by rclpy itself
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rclpy.parameter import Parameter
        from rclpy.qos import QoSProfile

        diag = pub.node.create_publisher(DiagnosticArray, '/diagnostics', QoSProfile(depth=10))
        end = time.monotonic() + WAIT_S
        while diag.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.05)
        da = DiagnosticArray()
        da.status = [
            DiagnosticStatus(
                level=DiagnosticStatus.OK,
                name='sim',
                message='ok',
                values=[KeyValue(key='rate', value='1000')],
            )
        ]
        diag.publish(da)
        pub.node.set_parameters([Parameter('rate_hz', value=500.0)])
        time.sleep(1.0)
        rc = stop(proc)
    finally:
        cleanup(proc, pub)
        if pub is not None:
            ctrl.destroy_node()
    log = open(str(out) + '.log').read()
    assert rc == 0, log
    assert 'recorder ready' in log and 'parameters of sim in custom_data[sim_parameters]' in log, log
    assert (
        'parameters of controller in custom_data[controller_parameters] (from its /parameter_events' in log
    ), log
    assert not os.path.exists(out / '.ready')
    run_check_bag(out, '--expect-topic', f'/joint_states:sensor_msgs/msg/JointState:{n}')
    b = read_bag(out)
    assert not b.truncated
    for topic in ('joint_states', 'controller/tracking_error'):
        s = b[topic]
        assert len(s) == n, (topic, len(s))
        assert np.array_equal(s.position[:, 0], np.arange(n))
        assert np.array_equal(s.stamps_ns, 10**9 + np.arange(n) * 1_000_000)
    assert len(b['effort_commands']) == n
    assert np.array_equal(b['effort_commands'].data[:, 0], np.arange(n))
    assert len(b['sim/true_parameters']) == 1
    assert b.topics['/sim/true_parameters'].offered_qos_profiles[0]['durability'] == 'transient_local'
    assert np.all(np.diff(b['joint_states'].log_time_ns) >= 0)
    import yaml

    simp = yaml.safe_load(b.custom_data['sim_parameters'])
    assert simp['model'] == 'rigid_2link' and simp['mass'] == [1.5, 2.5]
    assert simp['rate_hz'] == 1000.0
    ctrlp = yaml.safe_load(b.custom_data['controller_parameters'])
    assert ctrlp['law'] == 'adaptive_hinf' and ctrlp['gamma'] == 0.2
    events = [e for e in b['/parameter_events'].decode() if e.node == '/sim']
    assert any(
        p.name == 'rate_hz' and p.value.double_value == 500.0 for e in events for p in e.changed_parameters
    ), (events, log)
    # the recorder's own status (recorded / lost per topic) is recorded too: leave it out
    d = [m for m in b['/diagnostics'].decode() if m.status[0].name != '/recorder']
    assert len(d) == 1 and d[0].status[0].values[0].value == '1000', (d, log)
    own = [m for m in b['/diagnostics'].decode() if m.status[0].name == '/recorder']
    assert own and {kv.key for kv in own[-1].status[0].values} >= {'recorded_total', 'lost_total'}


def test_sigkill_loses_at_most_the_last_second(ros, tmp_path):
    out = tmp_path / 'killed'
    proc = start_recorder(out, '-p', 'topics:=[joint_states]')
    pub = None
    sent_at = []
    try:
        pub = Publisher(ros)
        pub.wait_matched(['joint_states'])
        t0 = time.monotonic()
        k = 0
        killed_at = None
        while time.monotonic() - t0 < 4.0:
            pub.publish_step(k, ['joint_states'])
            sent_at.append(time.monotonic())
            k += 1
            if killed_at is None and time.monotonic() - t0 > 3.0:
                proc.kill()
                killed_at = time.monotonic()
            time.sleep(0.002)
        proc.wait(timeout=10)
    finally:
        cleanup(proc, pub)
    sent_at = np.array(sent_at)
    with pytest.warns(BagTruncatedWarning):
        b = read_bag(out)
    assert b.truncated
    js = b['joint_states']
    m = len(js)
    # an exact prefix of what was published ...
    assert np.array_equal(js.position[:, 0], np.arange(m))
    # ... missing at most what was published in the last ~1 s before the kill
    must_have = int(np.count_nonzero(sent_at < killed_at - 1.0))
    assert m >= must_have > 100, (m, must_have)
    md = recover_bag(out)
    assert md['message_count'] >= m
    run_check_bag(out)


def test_max_duration_and_refuses_existing_bag(ros, tmp_path):
    out = tmp_path / 'short'
    proc = start_recorder(out, '-p', 'max_duration:=1.5', '-p', 'topics:=[joint_states]')
    try:
        rc = proc.wait(timeout=WAIT_S)
    finally:
        cleanup(proc)
    assert rc == 0, open(str(out) + '.log').read()
    assert 'max_duration' in open(str(out) + '.log').read()
    assert os.path.isfile(out / 'metadata.yaml')
    # a second recorder into the same folder refuses (exit 1, bag untouched)
    before = open(out / 'metadata.yaml').read()
    cmd = [
        sys.executable,
        '-m',
        'robot_hinf_control.nodes.bag_recorder',
        '--ros-args',
        '-p',
        f'output:={out}',
    ]
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=30, cwd=ROOT)
    assert r.returncode == 1 and 'already holds a bag' in (r.stdout + r.stderr)
    assert open(out / 'metadata.yaml').read() == before


def test_sigint_finalizes(ros, tmp_path):
    out = tmp_path / 'int'
    proc = start_recorder(out, '-p', 'topics:=[joint_states, /custom_topic]')
    pub = None
    try:
        pub = Publisher(ros)
        pub.wait_matched(['joint_states'])
        for k in range(200):
            pub.publish_step(k, ['joint_states'])
        # a topic outside the contract: subscribed once its publisher shows the type
        from std_msgs.msg import String

        cp = pub.node.create_publisher(String, '/custom_topic', 10)
        end = time.monotonic() + WAIT_S
        while cp.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.05)
        for k in range(10):
            cp.publish(String(data=f'hello {k}'))
        time.sleep(0.5)
        rc = stop(proc, signal.SIGINT)
    finally:
        cleanup(proc, pub)
    assert rc == 0, open(str(out) + '.log').read()
    run_check_bag(out)
    b = read_bag(out)
    assert len(b['joint_states']) == 200
    assert [m.data for m in b['/custom_topic'].decode()] == [f'hello {k}' for k in range(10)]
    assert b.topics['/custom_topic'].type == 'std_msgs/msg/String'


def test_recover_command_finalizes_a_killed_recording(ros, tmp_path):
    """`bag_recorder --recover BAG`: the entry point of recover_bag."""
    out = tmp_path / 'killed'
    proc = start_recorder(out, '-p', 'topics:=[joint_states]')
    pub = None
    try:
        pub = Publisher(ros)
        pub.wait_matched(['joint_states'])
        for k in range(300):
            pub.publish_step(k, ['joint_states'])
            time.sleep(0.002)
        time.sleep(1.2)  # past a chunk flush
        proc.kill()
        proc.wait(timeout=10)
    finally:
        cleanup(proc, pub)
    r = subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.nodes.bag_recorder', '--recover', str(out)],
        capture_output=True,
        text=True,
        timeout=60,
        env=_env(),
        cwd=ROOT,
    )
    assert r.returncode == 0 and 'recovered' in r.stdout, r.stdout + r.stderr
    b = read_bag(out)  # finalized: no truncation warning any more
    assert not b.truncated and len(b['joint_states']) == 300
    run_check_bag(out)
    r = subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.nodes.bag_recorder', '--recover', str(tmp_path / 'nope')],
        capture_output=True,
        text=True,
        timeout=60,
        env=_env(),
        cwd=ROOT,
    )
    assert r.returncode == 1 and 'cannot recover' in r.stderr, r.stderr


def test_topic_of_another_type_is_reported_not_recorded(ros, tmp_path):
    """A plant node that publishes `disturbance` as Float64MultiArray: the recorder warns and
    keeps the reason in custom_data; analyze_bag names the topic as not recorded, and why."""
    import yaml
    from std_msgs.msg import Float64MultiArray
    from robot_hinf_control.analysis.bag_runs import analyze_bag

    out = tmp_path / 'typed'
    proc = start_recorder(out, '-p', 'topics:=[joint_states, disturbance, controller/tracking_error]')
    pub = None
    try:
        pub = Publisher(ros)
        wrong = pub.node.create_publisher(Float64MultiArray, 'disturbance', 10)
        pub.wait_matched(['joint_states'])
        log_path = str(out) + '.log'
        end = time.monotonic() + WAIT_S
        while 'is published as std_msgs/msg/Float64MultiArray' not in open(log_path).read():
            wrong.publish(Float64MultiArray(data=[1.0, 2.0]))
            assert time.monotonic() < end, open(log_path).read()
            time.sleep(0.1)
        pub.wait_matched(['controller/tracking_error'])
        for k in range(50):
            pub.publish_step(k, ['joint_states', 'controller/tracking_error'])
            time.sleep(0.002)
        time.sleep(0.5)
        assert stop(proc) == 0
    finally:
        cleanup(proc, pub)
    b = read_bag(out)
    assert 'disturbance' not in b and '/disturbance' not in b
    warn = yaml.safe_load(b.custom_data['recorder_warnings'])
    assert 'Float64MultiArray' in warn['/disturbance'], warn
    a = analyze_bag(str(out))
    assert any('/disturbance not recorded' in n and 'Float64MultiArray' in n for n in a.notes), a.notes


def test_parameter_fetch_survives_turns_longer_than_its_retry_interval(ros):
    """A recorder far behind takes its answers late: each of its turns here lasts 2.5 s, more
    than the fetch's 2 s retry interval, and the answer of a turn is there only after the
    turn's own spin (the target node is spun by the test, after the fetch). A late answer
    still counts and the retry clock also counts turns, so the fetch completes in a few turns
    (it used to expire each answer just before the executor read it, and never finished:
    CI, stop 22)."""
    from rclpy.executors import SingleThreadedExecutor
    from robot_hinf_control.nodes.recorder.parameters import ParamFetch

    target = rclpy.create_node('slow_target', context=ros)
    target.declare_parameter('model', 'rigid_2link')
    target.declare_parameter('mass', [1.5, 2.5])
    node = rclpy.create_node('fetch_probe', context=ros)
    ex_target, ex = SingleThreadedExecutor(context=ros), SingleThreadedExecutor(context=ros)
    ex_target.add_node(target)
    ex.add_node(node)
    done = []
    fetch = ParamFetch(node, 'slow_target', 'slow_target_parameters')
    try:
        end = time.monotonic() + WAIT_S
        while not (fetch.list_cli.service_is_ready() and fetch.get_cli.service_is_ready()):
            assert time.monotonic() < end, 'the parameter services never appeared'
            ex.spin_once(timeout_sec=0.05)
        turns = 0
        while not done and turns < 8:
            fetch.step(done.append)  # the recorder's slow tick: step, then spin
            for _ in range(8):
                ex.spin_once(timeout_sec=0.0)
            end = time.monotonic() + 0.5  # the target answers what it was asked
            while time.monotonic() < end:
                ex_target.spin_once(timeout_sec=0.05)
            turns += 1
            if not done:
                time.sleep(2.0)  # the rest of a turn that drains a backlog
        assert done, f'no parameters after {turns} turns of 2.5 s (state {fetch.state})'
        assert turns <= 4, turns
        assert fetch.result['model'] == 'rigid_2link'
        assert fetch.result['mass'] == [1.5, 2.5]
        assert 'use_sim_time' in fetch.result
    finally:
        node.destroy_node()
        target.destroy_node()
