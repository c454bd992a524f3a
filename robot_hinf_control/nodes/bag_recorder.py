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
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..bag.writer import BagWriter
from .diagnostics import KindLog
from .fast_loop import ManualGroup
from .parameters import declare_table
from .recorder.losses import TRACKED_TOPICS, Losses
from .recorder.parameters import PARAMETER_NODES, ParamFetch, RecordedParameters
from .recorder.progress import PROGRESS_TOPICS, Progress
from .recorder.subscriptions import CONTRACT_TOPICS, RecordedTopic, Subscriptions
from .scheduling import batch, lower_priority, task_ids

DRAIN_MAX = 5000  # messages taken from one subscription per loop iteration
SLOW_PERIOD = 0.02  # s between executor spins (parameter clients, discovery)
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


class Recorder(Subscriptions, RecordedParameters, Losses, Progress):
    """The recording of one bag: construction (the subscriptions, the ``.ready`` marker), the
    loop that takes every ready message and writes it, the close. Its parts are the mixins of
    robot_hinf_control.nodes.recorder."""

    def __init__(self, node):
        self.node = node
        log = node.get_logger()
        self.log = log
        self.params = self._declare()
        out = self.params['output'] or os.path.join(
            'bags', datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
        )
        self.output = out
        self.depth = int(self.params['qos_depth'])
        self.group = ManualGroup()
        self.subs: list[RecordedTopic] = []
        self.pending: dict[str, str] = {}  # resolved topic -> '' (type unknown yet)
        self.stop_reason = None
        self.events: list[bytes] = []  # recorded /parameter_events payloads (fallback)
        self.writer = BagWriter(
            out,
            chunk_flush_s=CHUNK_FLUSH_S,
            metadata_snapshot_s=METADATA_SNAPSHOT_S,
            compression=self.params.get('compression', 'none'),
        )
        self._last_lt = 0
        self._create_publishers()
        self._progress_sent = None
        self._next_progress = 0.0
        self._repeat_progress = 0.0
        self._next_diag = time.monotonic() + 1.0
        self._lost_window = 0
        self._loss_log = KindLog(log, ())
        self._losses_saved = None
        self._lost_saved = 0
        self.warnings = {}  # topic -> warning text (type mismatch)
        self._tracked_names = {node.resolve_topic_name(t) for t in TRACKED_TOPICS}
        self._progress_names = {node.resolve_topic_name(t) for t in PROGRESS_TOPICS}
        self._subscribe_requested()
        self.fetch = [ParamFetch(node, target, key) for target, key in PARAMETER_NODES]
        self.param_deadline = time.monotonic() + float(self.params['parameter_timeout'])
        self.param_warned = False
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.guard = node.create_guard_condition(lambda: None, callback_group=self.group)
        self._ws = None
        self._ws_size = -1
        self.started = time.monotonic()
        self._next_graph = 0.0
        self._announce_ready()

    def _create_publishers(self):
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from .qos import diagnostics_qos

        node = self.node
        # flow control for lockstep sims: the newest state stamp every progress topic has
        # reached, taken and written (sim_node waits when it runs too far ahead of it)
        self.pub_progress = (
            node.create_publisher(
                Clock,
                'recorder/progress',
                QoSProfile(
                    history=HistoryPolicy.KEEP_LAST,
                    depth=10,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE,
                ),
            )
            if self.params['flow_control']
            else None
        )
        self.pub_diag = node.create_publisher(DiagnosticArray, '/diagnostics', diagnostics_qos())

    def _subscribe_requested(self):
        """Every topic of ``topics`` (default: the contract's): a contract topic (by its name,
        relative or resolved) at once, any other once a publisher shows its type."""
        node = self.node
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

    def _announce_ready(self):
        node, out = self.node, self.output
        # the graph this bag belongs to: /parameter_events and /diagnostics are global, so
        # analyze_bag keeps only the nodes of this namespace (<ns>/sim, <ns>/controller)
        self.writer.update_custom_data(
            {'recorder_namespace': node.get_namespace().rstrip('/') or '/'}, write_record=False
        )
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, '.ready'), 'w') as f:
            f.write(f'{os.getpid()}\n')
        self.log.info(
            f'recorder ready: recording {len(self.subs)} topics'
            f'{f" (+{len(self.pending)} awaiting a publisher)" if self.pending else ""}'
            f' to {out}'
        )

    def _declare(self):
        values = declare_table(self.node, 'recorder')
        values['parameter_timeout'] = float(values['parameter_timeout'])
        values['topics'] = [t for t in (values.get('topics') or []) if t]
        return values

    # ------------------------------------------------------------------ main loop
    def request_stop(self, reason):
        if self.stop_reason is None:
            self.stop_reason = reason
        try:
            self.guard.trigger()
        except Exception:  # noqa: BLE001
            pass

    def _drain(self, s: RecordedTopic) -> None:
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
        # answers first, then the fetches' retry clocks: a turn that took longer than the
        # retry interval must not expire the answer that is waiting to be read
        for _ in range(8):
            if not self.node.context.ok():
                break
            self.executor.spin_once(timeout_sec=0.0)
        for f in self.fetch:
            f.step(self._params_done)
        if not self.param_warned and now > self.param_deadline:
            missing = [f.target for f in self.fetch if f.state != 'done']
            if missing:
                self.log.warn(
                    f'parameters of {missing} not available after '
                    f'{self.params["parameter_timeout"]:g} s; recording without them '
                    '(still trying)'
                )
            self.param_warned = True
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
        self.log.info(
            f'recorder finished ({self.stop_reason or "shutdown"}): '
            f'{md["message_count"]} messages in {self.output} [{counts}]'
        )


def main(args=None):
    from .recorder.recover import recover_main
    from .usage import handle_help

    argv = sys.argv[1:] if args is None else list(args)
    if argv[:1] == ['--recover']:
        return recover_main(argv[1:])
    if handle_help('recorder', args):  # -h / --help: usage, exit 0, no node, no bag folder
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
            node.get_logger().info(
                f"Fast DDS profile {profile} "
                f"({'0.25 s announcements, 0.1 s heartbeats' if ours else 'yours'})"
            )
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
