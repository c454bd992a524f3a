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

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOMAIN_ID = 1 + os.getpid() % 49   # test_recorder.py uses 50..99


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
            body[f'/**/{name}'] = {'ros__parameters': dict(vals)}   # any namespace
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
        self.proc = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=ros_env(), cwd=ROOT)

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

    def stop(self, sig=signal.SIGINT, timeout=10.0):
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
            box = self.inbox[topic] = []      # a new subscription starts a new inbox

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

    def wait_for(self, predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.02)
        return bool(predicate())

    def call(self, srv_type, name, request, timeout=10.0):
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
