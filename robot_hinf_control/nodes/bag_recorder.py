"""bag_recorder: records the contract topics into a rosbag2 (Jazzy) MCAP bag (interfaces.md).

Node name ``recorder``. Parameters (every one with a descriptor; the table is
``robot_hinf_control.params.RECORDER``): ``output`` (bag folder; default
``bags/<UTC timestamp>``), ``topics`` (default: every contract topic and
``/parameter_events``), ``max_duration`` (s, 0 = until stopped), ``qos_depth``; plus
``parameter_timeout`` (s after which still missing ``sim`` / ``controller`` parameters are
reported; the recorder keeps trying until it stops) and ``compression`` (``none`` | ``zstd`` |
``lz4``: MCAP chunk compression, as ``ros2 bag record -s mcap --storage-preset-profile
zstd_fast``; every chunk is compressed when it is flushed, so the crash safety below holds).

How it works (losses and flow control: docs/interfaces.md, "Recording without silent loss"):

* Subscriptions are created at start with the contract QoS (reliable, volatile, keep-last
  ``qos_depth``; ``sim/true_parameters`` transient-local depth 1; ``/parameter_events`` with
  rclpy's parameter-events profile), as raw (serialized) subscriptions. Topics of ``topics``
  that are not contract topics are subscribed once a publisher shows their type.
* A wait-set loop (no executor callbacks on the hot path) takes every ready message and writes
  the bytes as received (``BagWriter.write_raw``); log time = wall clock at take
  (non-decreasing), publish time = the sender's source timestamp. A topic's channel is created
  at its first message, or as soon as a publisher is seen, with the publishers' offered QoS
  (as rosbag2 does).
* The executor is spun (``spin_once(0)``) every 20 ms for the parameter clients: once the
  ``sim`` / ``controller`` parameter services appear, every parameter is read
  (list_parameters + get_parameters) and stored as YAML text in ``custom_data`` under
  ``sim_parameters`` / ``controller_parameters`` (and in an in-file ``rosbag2`` record at once,
  so a killed recorder keeps them). The log line ``stored N parameters of <node> in
  custom_data[<key>]`` tells a launcher it is done. A node whose services never answered
  (e.g. it exited first) falls back, at close, to the parameters it declared on the recorded
  ``/parameter_events``; otherwise it is reported with a warning and left out.
* Readiness: after the subscriptions exist the node logs ``recorder ready`` and creates
  ``<output>/.ready`` (removed when the bag is finalized).
* SIGINT / SIGTERM (own handlers: a flag and a wake-up, so a signal never interrupts a write)
  or ``max_duration`` finalize the bag (summary, footer, ``metadata.yaml``); exit code 0.
  A SIGKILL loses at most the last ``chunk_flush_s`` (0.5 s) of messages: chunks are flushed
  that often and ``metadata.yaml`` is rewritten every second; a new loss count
  (``recorder_losses``) also goes into an in-file ``rosbag2`` record within a second.
  ``bag_recorder --recover BAG`` (``robot_hinf_control.bag.recover_bag``) finalizes such a
  bag with that count and removes the stale ``.ready`` (it refuses while the pid in
  ``.ready`` still runs). Samples the killed recorder had not yet taken from DDS are not in
  the bag and no count can show them: a killed recording ends where its file ends.
* ``custom_data['recorder_namespace']``: the recorder's namespace, so analyze_bag keeps only
  that graph's nodes from the global ``/parameter_events`` and ``/diagnostics``.
"""
from __future__ import annotations

import datetime
import os
import signal
import struct
import sys
import time

import rclpy
import yaml
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_parameter_events)
from rclpy.signals import SignalHandlerOptions

from ..bag import cdr
from ..bag.writer import BagWriter
from ..bag.metadata import qos_profile
from ..bag.schema import normalize_type
from .diagnostics import KindLog
from .fast_loop import ManualGroup
from .parameters import declare_table
from .scheduling import batch, lower_priority, task_ids

# relative contract name -> (type, QoS kind)
CONTRACT_TOPICS = {
    'joint_states': ('sensor_msgs/msg/JointState', 'data'),
    'effort_commands': ('std_msgs/msg/Float64MultiArray', 'data'),
    'disturbance': ('sensor_msgs/msg/JointState', 'data'),
    'sim/true_parameters': ('sensor_msgs/msg/JointState', 'latched'),
    'controller/parameter_estimates': ('sensor_msgs/msg/JointState', 'data'),
    'controller/reference': ('sensor_msgs/msg/JointState', 'data'),
    'controller/tracking_error': ('sensor_msgs/msg/JointState', 'data'),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', 'data'),
    '/clock': ('rosgraph_msgs/msg/Clock', 'data'),
    '/parameter_events': ('rcl_interfaces/msg/ParameterEvent', 'parameter_events'),
}
PARAMETER_NODES = (('sim', 'sim_parameters'), ('controller', 'controller_parameters'))
# topics whose newest stamp makes the recorder's progress (what a lockstep sim may not run
# ahead of): every one of them carries the stamp of a state, once per answered state
PROGRESS_TOPICS = ('joint_states', 'disturbance', 'effort_commands', 'controller/reference',
                   'controller/tracking_error')
# one publisher each: a gap in its DDS publication sequence numbers is a lost sample
TRACKED_TOPICS = PROGRESS_TOPICS + ('controller/parameter_estimates', '/clock')
PROGRESS_PERIOD_S = 0.005  # publish recorder/progress at most this often (when it advanced)
PROGRESS_REPEAT_S = 0.2    # ... and at least this often (a sim that subscribed later, e.g. a
#                            lockstep sim restarted under this recorder, gets the value too)
DRAIN_MAX = 5000          # messages taken from one subscription per loop iteration
SLOW_PERIOD = 0.02        # s between executor spins (parameter clients, discovery)
_STAMP = struct.Struct('<iI')
CHUNK_FLUSH_S = 0.5
METADATA_SNAPSHOT_S = 1.0
# niceness added to the recorder's threads (no permission needed), so that it yields the CPU
# to the sim and the controller (issue 19). Off by default: measured at +5 beside one CPU hog
# with FIFO nodes, the recorder fell 1.7 s behind in a 10 s run (more than its qos_depth
# queues hold). ROBOT_HINF_RECORDER_NICE=N sets it.
RECORDER_NICE = 0
# wall time the recorder lets messages queue after a drain (far below the 1 s its keep-last
# queues hold at 1 kHz, and below a lockstep sim's RECORDER_WINDOW); 0 = wake on each message
try:
    BATCH_S = float(os.environ.get('ROBOT_HINF_RECORDER_BATCH_S', 0.004))
except ValueError:
    BATCH_S = 0.004


def _msg_class(type_name: str):
    pkg, ns, name = normalize_type(type_name).split('/')
    mod = __import__(f'{pkg}.{ns}', fromlist=[name])
    return getattr(mod, name)


def _enum_name(v) -> str:
    name = getattr(v, 'name', None)
    return name.lower() if name else str(v)


def _duration(d) -> dict:
    ns = int(getattr(d, 'nanoseconds', 0))
    if ns < 0 or ns >= 2**63 - 1:
        return {'sec': 9223372036, 'nsec': 854775807}
    sec, nsec = divmod(ns, 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def offered_qos_dict(q) -> dict:
    """An rclpy QoSProfile in rosbag2 Jazzy's YAML form."""
    return qos_profile(reliability=_enum_name(q.reliability),
                       durability=_enum_name(q.durability),
                       history=_enum_name(q.history), depth=int(q.depth),
                       deadline=_duration(q.deadline), lifespan=_duration(q.lifespan),
                       liveliness=_enum_name(q.liveliness),
                       liveliness_lease_duration=_duration(q.liveliness_lease_duration),
                       avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


def parameter_value(pv):
    """rcl_interfaces/ParameterValue -> plain Python value."""
    t = pv.type
    if t == ParameterType.PARAMETER_BOOL:
        return bool(pv.bool_value)
    if t == ParameterType.PARAMETER_INTEGER:
        return int(pv.integer_value)
    if t == ParameterType.PARAMETER_DOUBLE:
        return float(pv.double_value)
    if t == ParameterType.PARAMETER_STRING:
        return str(pv.string_value)
    if t == ParameterType.PARAMETER_BYTE_ARRAY:
        return [int(b) if not isinstance(b, bytes) else b[0] for b in pv.byte_array_value]
    if t == ParameterType.PARAMETER_BOOL_ARRAY:
        return [bool(x) for x in pv.bool_array_value]
    if t == ParameterType.PARAMETER_INTEGER_ARRAY:
        return [int(x) for x in pv.integer_array_value]
    if t == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return [float(x) for x in pv.double_array_value]
    if t == ParameterType.PARAMETER_STRING_ARRAY:
        return [str(x) for x in pv.string_array_value]
    return None


def parameters_yaml(values: dict) -> str:
    """Flat {name: value} as YAML (the same form the offline runner writes)."""
    return yaml.safe_dump(values, sort_keys=True, default_flow_style=None)


class _ParamFetch:
    """Reads every parameter of one node through its parameter services, asynchronously."""

    def __init__(self, node, target: str, key: str):
        self.node, self.target, self.key = node, target, key
        self.list_cli = node.create_client(ListParameters, f'{target}/list_parameters')
        self.get_cli = node.create_client(GetParameters, f'{target}/get_parameters')
        self.state = 'waiting'   # waiting -> listing -> getting -> done | failed
        self.names: list[str] = []
        self.result: dict | None = None
        self.sent_at = 0.0

    def step(self, on_done):
        now = time.monotonic()
        if self.state == 'waiting':
            if self.list_cli.service_is_ready() and self.get_cli.service_is_ready():
                self.state = 'listing'
                self.sent_at = now
                fut = self.list_cli.call_async(ListParameters.Request(prefixes=[], depth=0))
                fut.add_done_callback(lambda f: self._listed(f, on_done))
        elif self.state in ('listing', 'getting') and now - self.sent_at > 2.0:
            self.node.get_logger().warn(f'no answer from {self.target} parameter services; '
                                        'retrying')
            self.state = 'waiting'

    def _listed(self, fut, on_done):
        if self.state != 'listing':
            return
        try:
            names = sorted(fut.result().result.names)
        except Exception as e:  # noqa: BLE001
            self.node.get_logger().warn(f'list_parameters of {self.target} failed: {e}')
            self.state = 'waiting'
            return
        self.names = names
        self.state = 'getting'
        self.sent_at = time.monotonic()
        fut2 = self.get_cli.call_async(GetParameters.Request(names=names))
        fut2.add_done_callback(lambda f: self._got(f, on_done))

    def _got(self, fut, on_done):
        if self.state != 'getting':
            return
        try:
            values = fut.result().values
        except Exception as e:  # noqa: BLE001
            self.node.get_logger().warn(f'get_parameters of {self.target} failed: {e}')
            self.state = 'waiting'
            return
        self.result = {n: parameter_value(v) for n, v in zip(self.names, values)}
        self.state = 'done'
        on_done(self)


class _Sub:
    __slots__ = ('sub', 'topic', 'type', 'count', 'has_channel', 'is_events', 'tracked',
                 'progress', 'is_cmd', 'last_seq', 'lost', 'gaps', 'newest_ns', 'untracked')

    def __init__(self, sub, topic, type_name, tracked=False, progress=False):
        self.sub, self.topic, self.type = sub, topic, type_name
        self.count = 0
        self.has_channel = False
        self.is_events = type_name == 'rcl_interfaces/msg/ParameterEvent'
        self.tracked = tracked          # losses counted from publication sequence numbers
        self.progress = progress        # part of recorder/progress
        self.is_cmd = type_name == 'std_msgs/msg/Float64MultiArray'
        self.last_seq = None
        self.lost = 0
        self.gaps = 0
        self.newest_ns = None
        self.untracked = ''             # why losses cannot be counted exactly (several writers)


class Recorder:
    def __init__(self, node):
        self.node = node
        log = node.get_logger()
        self.log = log
        self.params = self._declare()
        out = self.params['output'] or os.path.join(
            'bags', datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ'))
        self.output = out
        self.depth = int(self.params['qos_depth'])
        self.group = ManualGroup()
        self.subs: list[_Sub] = []
        self.pending: dict[str, str] = {}  # resolved topic -> '' (type unknown yet)
        self.stop_reason = None
        self.events: list[bytes] = []   # recorded /parameter_events payloads (fallback)
        self.writer = BagWriter(out, chunk_flush_s=CHUNK_FLUSH_S,
                                metadata_snapshot_s=METADATA_SNAPSHOT_S,
                                compression=self.params.get('compression', 'none'))
        self._last_lt = 0
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from .qos import diagnostics_qos
        # flow control for lockstep sims: the newest state stamp every progress topic has
        # reached, taken and written (sim_node waits when it runs too far ahead of it)
        self.pub_progress = node.create_publisher(Clock, 'recorder/progress', QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE)) if self.params['flow_control'] else None
        self.pub_diag = node.create_publisher(DiagnosticArray, '/diagnostics', diagnostics_qos())
        self._progress_sent = None
        self._next_progress = 0.0
        self._repeat_progress = 0.0
        self._next_diag = time.monotonic() + 1.0
        self._lost_window = 0
        self._loss_log = KindLog(log, ())
        self._losses_saved = None
        self._lost_saved = 0
        self.warnings = {}              # topic -> warning text (type mismatch)
        self._tracked_names = {node.resolve_topic_name(t) for t in TRACKED_TOPICS}
        self._progress_names = {node.resolve_topic_name(t) for t in PROGRESS_TOPICS}
        requested = list(self.params['topics']) or list(CONTRACT_TOPICS)
        for name in requested:
            known = CONTRACT_TOPICS.get(name) or CONTRACT_TOPICS.get(name.lstrip('/'))
            resolved = node.resolve_topic_name(name)
            if known is None:
                for rel, spec in CONTRACT_TOPICS.items():
                    if node.resolve_topic_name(rel) == resolved:
                        known = spec
            if known is None:
                self.pending[resolved] = ''
            else:
                self._subscribe(resolved, known[0], known[1])
        self.fetch = [_ParamFetch(node, target, key) for target, key in PARAMETER_NODES]
        self.param_deadline = time.monotonic() + float(self.params['parameter_timeout'])
        self.param_warned = False
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.guard = node.create_guard_condition(lambda: None, callback_group=self.group)
        self._ws = None
        self._ws_size = -1
        self.started = time.monotonic()
        self._next_graph = 0.0
        # the graph this bag belongs to: /parameter_events and /diagnostics are global, so
        # analyze_bag keeps only the nodes of this namespace (<ns>/sim, <ns>/controller)
        self.writer.update_custom_data(
            {'recorder_namespace': node.get_namespace().rstrip('/') or '/'}, write_record=False)
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, '.ready'), 'w') as f:
            f.write(f'{os.getpid()}\n')
        log.info(f'recorder ready: recording {len(self.subs)} topics'
                 f'{f" (+{len(self.pending)} awaiting a publisher)" if self.pending else ""}'
                 f' to {out}')

    # ------------------------------------------------------------------ parameters
    def _declare(self):
        values = declare_table(self.node, 'recorder')
        values['parameter_timeout'] = float(values['parameter_timeout'])
        values['topics'] = [t for t in (values.get('topics') or []) if t]
        return values

    def _params_done(self, fetch: _ParamFetch):
        from ..model.urdf_model import urdf_text_of
        text = parameters_yaml(fetch.result)
        data = {fetch.key: text}
        xml = urdf_text_of(fetch.result)
        if xml:   # the arm the node ran with, whatever happens to its file later
            data[fetch.key.replace('_parameters', '_urdf')] = xml
        self.writer.update_custom_data(data)
        self.log.info(f'stored {len(fetch.result)} parameters of {fetch.target} in '
                      f'custom_data[{fetch.key}]')

    def _params_from_events(self, fetch: _ParamFetch):
        """Fallback when a node's parameter services were never reached (e.g. it exited
        first): its declarations (new_parameters) recorded on /parameter_events."""
        if not self.events:
            return
        from rclpy.serialization import deserialize_message
        from rcl_interfaces.msg import ParameterEvent
        ns = self.node.get_namespace().rstrip('/')
        fqn = f'{ns}/{fetch.target}'
        values = {}
        for data in self.events:
            try:
                ev = deserialize_message(data, ParameterEvent)
            except Exception:  # noqa: BLE001
                continue
            if ev.node == fqn:
                for p in ev.new_parameters:
                    values.setdefault(p.name, parameter_value(p.value))
        if values:
            fetch.result = values
            fetch.state = 'done'
            self.writer.update_custom_data({fetch.key: parameters_yaml(values)},
                                           write_record=False)
            self.log.info(f'stored {len(values)} parameters of {fetch.target} in '
                          f'custom_data[{fetch.key}] (from its /parameter_events '
                          'declarations; its parameter services never answered)')

    # ------------------------------------------------------------------ subscriptions
    def _qos(self, kind):
        if kind == 'latched':
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        if kind == 'parameter_events':
            return qos_profile_parameter_events
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)

    def _subscribe(self, topic, type_name, kind, qos=None):
        cls = _msg_class(type_name)
        sub = self.node.create_subscription(cls, topic, lambda m: None,
                                            qos or self._qos(kind), raw=True,
                                            callback_group=self.group)
        name = sub.topic_name
        self.subs.append(_Sub(sub, name, normalize_type(type_name),
                              tracked=name in getattr(self, '_tracked_names', ()),
                              progress=name in getattr(self, '_progress_names', ())))

    def _ensure_channel(self, s: _Sub):
        try:
            infos = self.node.get_publishers_info_by_topic(s.topic)
            offered = [offered_qos_dict(i.qos_profile) for i in infos]
        except Exception:  # noqa: BLE001 - graph unavailable (shutting down)
            offered = []
        if not offered:
            offered = None
        kind = 'transient_local' if s.sub.qos_profile.durability == \
            DurabilityPolicy.TRANSIENT_LOCAL else 'reliable'
        self.writer.add_topic(s.topic, s.type, qos=kind, depth=s.sub.qos_profile.depth,
                              offered_qos_profiles=offered)
        s.has_channel = True

    def _graph_tick(self):
        """Create channels of subscribed topics whose publishers appeared; subscribe to
        non-contract topics whose type became known."""
        for s in self.subs:
            same = self._check_publishers(s)
            if not s.has_channel and same:
                self._ensure_channel(s)
        if self.pending:
            types = dict(self.node.get_topic_names_and_types())
            for topic in list(self.pending):
                if topic in types and types[topic]:
                    tname = types[topic][0]
                    infos = self.node.get_publishers_info_by_topic(topic)
                    tl = infos and all(i.qos_profile.durability ==
                                       DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
                    be = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                             for i in infos)
                    qos = QoSProfile(
                        history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                        reliability=ReliabilityPolicy.BEST_EFFORT if be else
                        ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL if tl else
                        DurabilityPolicy.VOLATILE)
                    try:
                        self._subscribe(topic, tname, 'data', qos)
                        self.log.info(f'subscribed to {topic} ({tname})')
                    except (ImportError, AttributeError, ValueError) as e:
                        self.log.warn(f'cannot record {topic} of type {tname}: {e}')
                    del self.pending[topic]

    def _check_publishers(self, s: _Sub):
        """A contract topic published with another type is matched by nothing (DDS pairs by
        type): say so once, and keep it in custom_data so that analyze_bag can tell why the
        topic is missing. Several publishers on a tracked topic make sequence gaps ambiguous.
        Returns the number of publishers of the contract type."""
        try:
            infos = self.node.get_publishers_info_by_topic(s.topic)
        except Exception:  # noqa: BLE001 - graph unavailable (shutting down)
            return 0
        for i in infos:
            other = normalize_type(i.topic_type)
            if other != s.type and s.topic not in self.warnings:
                text = (f'{s.topic} is published as {other} by {i.node_namespace.rstrip("/")}/'
                        f'{i.node_name}; the contract type is {s.type}: nothing of it is recorded')
                self.warnings[s.topic] = text
                self.log.warn(text)
                self.writer.update_custom_data({'recorder_warnings': yaml.safe_dump(
                    dict(self.warnings), sort_keys=True)}, write_record=False)
        same = [i for i in infos if normalize_type(i.topic_type) == s.type]
        if s.tracked and not s.untracked and len(same) > 1:
            s.untracked = f'{len(same)} publishers: losses not counted exactly'
        return len(same)

    # ------------------------------------------------------------------ losses, progress
    def _sequence(self, s: _Sub, seq):
        """Count the samples lost before this one from the writer's sequence numbers."""
        last = s.last_seq
        s.last_seq = seq
        if last is None or s.untracked:
            return
        if seq > last + 1:
            n = seq - last - 1
            s.lost += n
            s.gaps += 1
            self._lost_window += n
            # each topic's loss at once, then at most every 5 s
            self._loss_log.throttled(s.topic, f'{s.topic}: {n} samples lost before this one '
                                              f'(sequence {last + 1}..{seq - 1}); {s.lost} lost so '
                                              f'far in {s.gaps} gaps: the recorder fell behind '
                                              'the keep-last depth')
        # seq <= last: a new writer (a restarted node): its numbering starts again

    def _stamp(self, s: _Sub, data):
        """The state stamp a progress-topic message carries (header, or a command's label)."""
        try:
            if s.is_cmd:
                _, ans = cdr.decode_command(data)
                return ans if ans is not None and ans >= 0 else None
            if len(data) >= 12 and data[1] == 1:
                sec, nsec = _STAMP.unpack_from(data, 4)
                return sec * 1_000_000_000 + nsec
        except (cdr.CdrError, struct.error):
            return None
        return None

    def progress_ns(self):
        """min over the progress topics seen so far of the newest stamp taken (None: none)."""
        vals = [s.newest_ns for s in self.subs if s.progress and s.newest_ns is not None]
        return min(vals) if vals else None

    def _maybe_progress(self, now):
        if self.pub_progress is None:
            return
        p = self.progress_ns()
        if p is None or now < self._next_progress or (
                p == self._progress_sent and now < self._repeat_progress):
            return
        self._progress_sent = p
        self._next_progress = now + PROGRESS_PERIOD_S
        self._repeat_progress = now + PROGRESS_REPEAT_S
        self.pub_progress.publish(cdr.encode_clock(p))

    def losses(self):
        """{topic: {recorded, lost, gaps[, note]}} of the tracked topics that were seen."""
        out = {}
        for s in self.subs:
            if s.tracked and (s.count or s.lost):
                d = {'recorded': s.count, 'lost': s.lost, 'gaps': s.gaps}
                if s.untracked:
                    d['note'] = s.untracked
                out[s.topic] = d
        return out

    def _save_losses(self, force=False):
        text = yaml.safe_dump(self.losses(), sort_keys=True)
        if force or text != self._losses_saved:
            self._losses_saved = text
            lost = sum(s.lost for s in self.subs)
            # a new loss goes into the file's own rosbag2 record at once (at most every
            # second): a SIGKILLed recording keeps its count, which --recover reads (the
            # metadata.yaml snapshot may be older or cut)
            new_loss = lost != self._lost_saved and not force
            self._lost_saved = lost
            self.writer.update_custom_data({'recorder_losses': text}, write_record=new_loss)

    def publish_diagnostics(self, now):
        lost = sum(s.lost for s in self.subs)
        recorded = sum(s.count for s in self.subs)
        if self.warnings:
            level, msg = 2, '; '.join(self.warnings.values())
        elif self._lost_window:
            level, msg = 1, (f'{self._lost_window} samples lost in the last second ({lost} in '
                             'all): the recorder falls behind; see lost_<topic>')
        else:
            level, msg = 0, 'recording'
        self._lost_window = 0
        values = {'recorded_total': recorded, 'lost_total': lost}
        for s in self.subs:
            if s.tracked:
                key = s.topic.strip('/').replace('/', '.')
                values[f'recorded_{key}'] = s.count
                values[f'lost_{key}'] = s.lost
        p = self.progress_ns()
        values['progress_stamp_ns'] = p if p is not None else -1
        self.pub_diag.publish(cdr.encode_diagnostic_array(
            self.node.get_clock().now().nanoseconds,
            [(level, self.node.get_fully_qualified_name(), msg, 'bag_recorder', values)]))

    # ------------------------------------------------------------------ main loop
    def request_stop(self, reason):
        if self.stop_reason is None:
            self.stop_reason = reason
        try:
            self.guard.trigger()
        except Exception:  # noqa: BLE001
            pass

    def _drain(self, s: _Sub) -> None:
        handle = s.sub.handle
        cls = s.sub.msg_type
        w = self.writer
        topic = s.topic
        for _ in range(DRAIN_MAX):
            res = handle.take_message(cls, True)
            if res is None:
                return
            data, info = res
            lt = time.time_ns()
            if lt < self._last_lt:
                lt = self._last_lt
            self._last_lt = lt
            if not s.has_channel:
                self._ensure_channel(s)
            pt = info.get('source_timestamp') if isinstance(info, dict) else None
            w.write_raw(topic, data, lt, pt or lt)
            s.count += 1
            if s.tracked and isinstance(info, dict):
                seq = info.get('publication_sequence_number')
                if seq:
                    self._sequence(s, int(seq))
            if s.progress:
                t = self._stamp(s, data)
                if t is not None and (s.newest_ns is None or t > s.newest_ns):
                    s.newest_ns = t
            if s.is_events:
                self.events.append(data)

    def run(self):
        ctx = self.node.context
        try:
            nice = int(os.environ.get('ROBOT_HINF_RECORDER_NICE', RECORDER_NICE))
        except ValueError:
            nice = RECORDER_NICE
        lower_priority(self.node, nice)
        if os.environ.get('ROBOT_HINF_RECORDER_BATCH_POLICY', '1') != '0':
            # the recorder is never on the loop's path: its wake-ups must not preempt the
            # sim's and the controller's threads (same CPU share, no wake-up preemption)
            for tid in task_ids():
                batch(tid)
        max_d = float(self.params['max_duration'])
        next_slow = 0.0
        while self.stop_reason is None and ctx.ok():
            if self._ws_size != len(self.subs):
                self._ws = _rclpy.WaitSet(len(self.subs), 1, 0, 0, 0, 0, ctx.handle)
                self._ws_size = len(self.subs)
            ws = self._ws
            ws.clear_entities()
            for s in self.subs:
                ws.add_subscription(s.sub.handle)
            ws.add_guard_condition(self.guard.handle)
            ws.wait(int(SLOW_PERIOD * 1e9))
            ready = ws.get_ready_entities('subscription')
            if ready:
                for s in self.subs:
                    if s.sub.handle.pointer in ready:
                        self._drain(s)
                if BATCH_S > 0:
                    # let the next messages queue (DDS keeps qos_depth of them) and take them
                    # in one wake-up: woken by each of the 7 messages of a period, this thread
                    # was preempting the sim and the controller thousands of times a second
                    time.sleep(BATCH_S)
            now = time.monotonic()
            self._maybe_progress(now)
            self.writer.maybe_flush()
            if now >= self._next_diag:
                self._next_diag = now + 1.0
                self.publish_diagnostics(now)
                self._save_losses()
            if now >= next_slow:
                next_slow = now + SLOW_PERIOD
                self._slow(now)
            if max_d > 0 and now - self.started >= max_d:
                self.request_stop(f'max_duration {max_d:g} s reached')

    def _slow(self, now):
        for f in self.fetch:
            if f.state != 'done':
                f.step(self._params_done)
        if not self.param_warned and now > self.param_deadline:
            missing = [f.target for f in self.fetch if f.state != 'done']
            if missing:
                self.log.warn(f'parameters of {missing} not available after '
                              f'{self.params["parameter_timeout"]:g} s; recording without them '
                              '(still trying)')
            self.param_warned = True
        for _ in range(8):
            if not self.node.context.ok():
                break
            self.executor.spin_once(timeout_sec=0.0)
        if now >= self._next_graph:
            self._next_graph = now + 0.5
            self._graph_tick()

    def close(self):
        """Take what is still queued, finalize the bag, remove the .ready marker."""
        if self.writer.closed:
            return
        try:
            if self.node.context.ok():
                for s in self.subs:
                    self._drain(s)
        except Exception:  # noqa: BLE001 - shutting down
            pass
        for f in self.fetch:
            if f.state != 'done':
                self._params_from_events(f)
        missing = [f.target for f in self.fetch if f.state != 'done']
        if missing:
            self.log.warn(f'no parameters recorded for {missing} (node(s) not found)')
        self._save_losses(force=True)
        lost = {s.topic: s.lost for s in self.subs if s.lost}
        if lost:
            self.log.warn(f'samples lost (from the publishers\' sequence numbers): {lost}')
        md = self.writer.close()
        try:
            os.remove(os.path.join(self.output, '.ready'))
        except OSError:
            pass
        counts = ', '.join(f'{s.topic}={s.count}' for s in self.subs if s.count)
        self.log.info(f'recorder finished ({self.stop_reason or "shutdown"}): '
                      f'{md["message_count"]} messages in {self.output} [{counts}]')


def recover_main(argv):
    """``bag_recorder --recover BAG [BAG ...]``: finalize bags whose recorder was killed."""
    from ..bag import BagReadError, recover_bag
    if not argv:
        print('usage: bag_recorder --recover BAG [BAG ...]', file=sys.stderr)
        return 2
    rc = 0
    for folder in argv:
        ready = os.path.join(folder, '.ready')
        pid = _ready_pid(ready)
        if pid is not None and _alive(pid):
            print(f'bag_recorder: cannot recover {folder}: its recorder (pid {pid}) is still '
                  'recording', file=sys.stderr)
            rc = 1
            continue
        try:
            md = recover_bag(folder)
        except (BagReadError, OSError, ValueError) as exc:
            print(f'bag_recorder: cannot recover {folder}: {exc}', file=sys.stderr)
            rc = 1
            continue
        try:
            os.remove(ready)       # the marker of a live recorder, whose process is gone
        except OSError:
            pass
        lost = _lost_total(md)
        print(f'{folder}: recovered, {md.get("message_count", "?")} messages'
              + (f'; {lost} samples lost while recording (recorder_losses)' if lost else ''))
    return rc


def _ready_pid(path):
    try:
        with open(path) as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _alive(pid):
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:                           # a zombie (killed, not yet reaped) records nothing
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except (OSError, IndexError):
        return True


def _lost_total(md):
    try:
        losses = yaml.safe_load((md.get('custom_data') or {}).get('recorder_losses') or '{}')
        return sum(int(v.get('lost', 0)) for v in losses.values())
    except (yaml.YAMLError, AttributeError, TypeError, ValueError):
        return 0


def main(args=None):
    from .usage import handle_help
    argv = sys.argv[1:] if args is None else list(args)
    if argv[:1] == ['--recover']:
        return recover_main(argv[1:])
    if handle_help('recorder', args):   # -h / --help: usage, exit 0, no node, no bag folder
        return 0
    from ..launch import apply_dds_profile
    profile, ours = apply_dds_profile()  # as the other nodes (process.run_node)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    rec = None
    rc = 0

    def on_signal(signum, _frame):
        if rec is not None:
            rec.request_stop(signal.Signals(signum).name)
        else:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        node = rclpy.create_node('recorder')
        if profile:
            node.get_logger().info(f"Fast DDS profile {profile} "
                                   f"({'0.25 s announcements, 0.1 s heartbeats' if ours else 'yours'})")
        rec = Recorder(node)
        rec.run()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as e:  # noqa: BLE001 - report, finalize what we have, fail
        if node is not None:
            node.get_logger().error(f'recorder failed: {type(e).__name__}: {e}')
        else:
            print(f'recorder failed: {type(e).__name__}: {e}', file=sys.stderr)
        rc = 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if rec is not None:
            try:
                rec.close()
            except Exception as e:  # noqa: BLE001
                print(f'recorder: finalizing the bag failed: {e}', file=sys.stderr)
                rc = 1
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()
    return rc


if __name__ == '__main__':
    sys.exit(main())
