"""Helpers for tests that run the real nodes over DDS (no mocks).

* Every test process gets its own ``ROS_DOMAIN_ID`` (derived from the pid, 1..49) and
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; node processes inherit it.
* :class:`NodeProcess` starts ``python -m <module> --ros-args ...`` with its output in a log
  file and stops it with a signal and a timeout (killed if it does not exit).
* :class:`Probe` is an rclpy node in its own context spun by a background thread, with
  helpers to subscribe (messages stored in lists), publish and wait with timeouts.
"""

import atexit
import os
import signal
import subprocess
import sys
import threading
import time

import yaml

import domains

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The hang guard of every wait on an event or a condition [s]. A wait returns as soon as what
# it waits for has happened, so this is no claim on speed: it only ends a test that would
# otherwise hang (a lost message, a dead process). Generous on purpose: a loaded machine
# (other jobs on both cores) must not fail the suite. Timing claims belong in bench/.
WAIT_S = 120.0
# a domain of its own, reserved host-wide (domains.py); test_recorder.py draws from 50..99
DOMAIN_ID = domains.reserve(1, 49)


def ros_env(extra=None):
    env = dict(os.environ)
    env['PYTHONPATH'] = ROOT + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    env['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    env.update(extra or {})
    return env


os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Participant announcements every 0.25 s instead of 3 s (see robot_hinf_control.launch):
# a participant that joins a running graph is otherwise sometimes matched only seconds later.
if 'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ:
    from robot_hinf_control.launch import discovery_profile

    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = discovery_profile()


class _NoAliases(yaml.SafeDumper):
    """rcl's params-file parser refuses YAML aliases ("Will not support aliasing"): a list
    shared by two sections (the same ``joints`` for sim and controller) is written twice."""

    def ignore_aliases(self, data):
        return True


def write_params(path, sim=None, controller=None, recorder=None):
    body = {}
    for name, vals in (('sim', sim), ('controller', controller), ('recorder', recorder)):
        if vals is not None:
            body[f'/**/{name}'] = {'ros__parameters': dict(vals)}  # any namespace
    with open(path, 'w') as f:
        yaml.dump(body, f, Dumper=_NoAliases)
    return str(path)


class NodeProcess:
    """One node process; ``stop()`` returns its exit code."""

    def __init__(self, module, log_path, params_file=None, ros_args=(), namespace=None):
        args = [sys.executable, '-m', module, '--ros-args']
        if params_file:
            args += ['--params-file', str(params_file)]
        if namespace:
            args += ['-r', f'__ns:={namespace}']
        args += list(ros_args)
        self.log_path = str(log_path)
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(
            args, stdout=self._log, stderr=subprocess.STDOUT, env=ros_env(), cwd=ROOT
        )

    def log(self):
        with open(self.log_path) as f:
            return f.read()

    def wait_log(self, text, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.log():
                return True
            if self.proc.poll() is not None:
                return text in self.log()
            time.sleep(0.05)
        return False

    def wait(self, timeout):
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sig=signal.SIGINT, timeout=60.0):
        if self.proc.poll() is None:
            # a process stopped by a test (SIGSTOP) acts on no other signal until continued
            self.proc.send_signal(signal.SIGCONT)
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            rc = None
        self._log.close()
        return rc


_SHARED = None


def _close_shared():
    """At interpreter exit: stop the shared probe's executor thread and shut its context down
    (a daemon thread still inside rclpy at finalization aborts the process)."""
    global _SHARED
    if _SHARED is not None:
        _SHARED.shared = False
        try:
            _SHARED.close()
        except Exception:  # noqa: BLE001 - best effort at exit
            pass
        _SHARED = None


atexit.register(_close_shared)


def shared_probe():
    """The process-wide Probe (one DDS participant per test process: participants created and
    shut down one after the other inside one process were discovered by new processes only
    after the 3 s announcement period). ``close()`` on it only drops its entities (inboxes stay readable until the topic is
    subscribed again)."""
    global _SHARED
    if _SHARED is None or not _SHARED.context.ok():
        _SHARED = Probe('test_probe')
        _SHARED.shared = True
    return _SHARED


class Probe:
    """A test-side rclpy node (own context, background executor thread)."""

    shared = False

    def __init__(self, name='probe'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.inbox = {}
        self.entities = []
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races
                if self._stop:
                    return

    def subscribe(self, msg_type, topic, depth=10000, qos=None):
        from robot_hinf_control.nodes.qos import data_qos

        with self.lock:
            box = self.inbox[topic] = []  # a new subscription starts a new inbox

        def cb(msg):
            with self.lock:
                box.append(msg)

        sub = self.node.create_subscription(msg_type, topic, cb, qos or data_qos(depth))
        self.entities.append(sub)
        return sub

    def publisher(self, msg_type, topic, depth=1000):
        from robot_hinf_control.nodes.qos import data_qos

        pub = self.node.create_publisher(msg_type, topic, data_qos(depth))
        self.entities.append(pub)
        return pub

    def messages(self, topic):
        with self.lock:
            return list(self.inbox.get(topic, []))

    def clear(self, topic):
        with self.lock:
            self.inbox.get(topic, []).clear()

    def wait_for(self, predicate, timeout=WAIT_S):
        """True as soon as ``predicate()`` holds (polled every 20 ms); False after ``timeout``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.02)
        return bool(predicate())

    def call(self, srv_type, name, request, timeout=WAIT_S):
        cli = self.node.create_client(srv_type, name)
        try:
            if not cli.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f'service {name} not available')
            fut = cli.call_async(request)
            end = time.monotonic() + timeout
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.01)
            if not fut.done():
                raise TimeoutError(f'service {name} did not answer')
            return fut.result()
        finally:
            self.node.destroy_client(cli)

    def close(self):
        if self.shared:
            for e in self.entities:
                if hasattr(e, 'get_subscription_count'):
                    self.node.destroy_publisher(e)
                else:
                    self.node.destroy_subscription(e)
            self.entities.clear()
            return
        self._stop = True
        self.thread.join(5)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def answered_stamp(cmd):
    """The stamp [ns] of the state a Float64MultiArray effort command answers (its layout
    label, bag.cdr.CommandEncoder): -1 lost-state commands, -2 stop commands."""
    label = cmd.layout.dim[0].label if cmd.layout.dim else ''
    return int(label.split(':', 1)[1]) if label.startswith('stamp_ns:') else None


def split_commands(msgs):
    """(commands answering a state, stop commands (stamp -2), lost-state commands (-1))."""
    answered, stops, lost = [], [], []
    for m in msgs:
        a = answered_stamp(m)
        (stops if a == -2 else lost if a == -1 else answered).append(m)
    return answered, stops, lost


def recorder_progress_ns(probe, topic='recorder/progress'):
    """The newest recorder/progress stamp [ns] the probe received (-1: none), after
    ``probe.subscribe(Clock, topic)``: the recorder has taken and written every progress topic
    up to it, the event to wait for before stopping a recorder at the end of a lockstep run."""
    msgs = probe.messages(topic)
    return max((m.clock.sec * 1_000_000_000 + m.clock.nanosec for m in msgs), default=-1)


def _stamp_of(msg):
    """The state stamp [ns] a message carries: its header, a command's label, a clock."""
    if hasattr(msg, 'header'):
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    if hasattr(msg, 'clock'):
        return msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
    a = answered_stamp(msg)
    return a if a is not None else -1


class ProbeProgress:
    """The probe as a lockstep sim's recorder: publishes ``recorder/progress`` (the newest
    stamp every topic in ``topics`` has reached in the probe's inboxes) every 10 ms, so the
    sim never runs more than its window ahead of what the probe has taken. Without it a probe
    that falls behind on a loaded machine loses the samples the exiting sim never delivered.
    Create it before the sim starts, ``close()`` it in the test's ``finally``."""

    def __init__(self, probe, topics, name='recorder/progress'):
        from rosgraph_msgs.msg import Clock

        self.probe, self.topics, self.Clock = probe, list(topics), Clock
        self.pub = probe.publisher(Clock, name, depth=10)
        self.timer = probe.node.create_timer(0.01, self._publish)

    def progress_ns(self):
        newest = []
        for t in self.topics:
            msgs = self.probe.messages(t)
            newest.append(max((_stamp_of(m) for m in msgs[-3:]), default=-1))
        return min(newest) if newest else -1

    def _publish(self):
        t = self.progress_ns()
        if t >= 0:
            m = self.Clock()
            m.clock.sec, m.clock.nanosec = int(t // 1_000_000_000), int(t % 1_000_000_000)
            self.pub.publish(m)

    def matched(self):
        return self.pub.get_subscription_count() >= 1

    def close(self):
        self.probe.node.destroy_timer(self.timer)
