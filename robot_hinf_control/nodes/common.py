"""Helpers shared by the rclpy nodes (sim_node, controller_node): the ROS plumbing only.

* :func:`declare_table` declares every parameter of a :mod:`robot_hinf_control.params` table
  with a ``ParameterDescriptor`` (description, type, range where the table gives one, choices as
  ``additional_constraints``, read-only) and returns the flat value dict the core expects.
  Two rclpy quirks are handled here: an integer given in a params file for a double parameter
  (``gravity: 0``) is coerced instead of aborting the node, and an empty-array default
  (``kp: []``) is declared as a typed, empty array (rclpy would infer ``BYTE_ARRAY``).
* QoS profiles of the contract (:func:`data_qos`, :func:`latched_qos`).
* The CDR codec is :mod:`robot_hinf_control.bag.cdr` (rclpy-free, shared with the bag
  writer/reader): the 1 kHz loops take and publish serialized bytes with its
  ``JointStateEncoder`` and raw encoders/decoders and never build Python message objects.
* :class:`StateMatcher` validates a decoded JointState against the expected joint names
  (matched by name, never by index; names not controlled are ignored) and returns the state
  vector or the kind of rejection.
* :class:`KindLog`: throttled once-per-kind logging with per-kind counters.
* :class:`FastLoop`: a tiny wait-set loop over raw-taking subscriptions that are invisible to
  the node's executor, with ``executor.spin_once(0)`` for the slow entities (parameter
  services, ``~/reset``) at a bounded cadence.
"""
import array
import ctypes
import math
import struct
import time

import numpy as np
import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from .. import params as P

# ------------------------------------------------------------------------------ parameters

_TYPES = {
    'double': (ParameterType.PARAMETER_DOUBLE, Parameter.Type.DOUBLE),
    'integer': (ParameterType.PARAMETER_INTEGER, Parameter.Type.INTEGER),
    'bool': (ParameterType.PARAMETER_BOOL, Parameter.Type.BOOL),
    'string': (ParameterType.PARAMETER_STRING, Parameter.Type.STRING),
    'double_array': (ParameterType.PARAMETER_DOUBLE_ARRAY, Parameter.Type.DOUBLE_ARRAY),
    'string_array': (ParameterType.PARAMETER_STRING_ARRAY, Parameter.Type.STRING_ARRAY),
}
_INT64_MAX = 2 ** 63 - 1


def descriptor_for(spec):
    """The ParameterDescriptor of one params.Param."""
    d = ParameterDescriptor(name=spec.name, type=_TYPES[spec.type][0],
                            description=spec.description, read_only=bool(spec.read_only))
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.lo is not None or spec.hi is not None:
        if spec.type == 'double':
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.lo) if spec.lo is not None else -math.inf,
                to_value=float(spec.hi) if spec.hi is not None else math.inf, step=0.0)]
        elif spec.type == 'integer':
            d.integer_range = [IntegerRange(
                from_value=int(spec.lo) if spec.lo is not None else -_INT64_MAX,
                to_value=int(spec.hi) if spec.hi is not None else _INT64_MAX, step=0)]
        else:  # array bounds are checked by params.coerce (descriptors range scalars only)
            d.additional_constraints = (d.additional_constraints + '; ' if d.additional_constraints
                                        else '') + f'every value in [{spec.lo}, {spec.hi}]'
    if spec.length:
        d.additional_constraints = (d.additional_constraints + '; ' if d.additional_constraints
                                    else '') + spec.length
    return d


def _coerced_override(node, spec):
    """A params-file value of a compatible but different type (int for double), coerced."""
    overrides = getattr(node, '_parameter_overrides', {})
    ov = overrides.get(spec.name)
    if ov is None:
        return None
    t = ov.type_
    if spec.type == 'double' and t == Parameter.Type.INTEGER:
        return float(ov.value)
    if spec.type == 'integer' and t == Parameter.Type.DOUBLE:
        return int(ov.value)   # a whole number: params.coerce refused 2.5 before
    if spec.type == 'double_array' and t == Parameter.Type.INTEGER_ARRAY:
        return [float(v) for v in ov.value]
    if spec.type == 'double_array' and t in (Parameter.Type.DOUBLE, Parameter.Type.INTEGER):
        return [float(ov.value)]
    if spec.type == 'string_array' and t == Parameter.Type.STRING:
        return [ov.value]
    if spec.type.endswith('_array') and t == Parameter.Type.NOT_SET:
        return []    # ``[]`` in a params file (``ros2 param dump`` of an empty array): untyped
    return None


# parameters every rclpy node has or reads (a ``ros2 param dump`` holds them too)
ROS_OWNED = ('use_sim_time', 'start_type_description_service')


def unknown_overrides(node, table_name):
    """The params-file/``-p`` names given to ``node`` that its table does not have (a typo:
    ``gama``), sorted; rclpy would silently leave them undeclared."""
    known = {p.name for p in P.TABLES[table_name]}
    return sorted(n for n in getattr(node, '_parameter_overrides', {})
                  if n not in known and n not in ROS_OWNED and not n.startswith('qos_overrides.'))


def declare_table(node, table_name):
    """Declare every parameter of ``params.TABLES[table_name]`` on ``node``; returns {name: value}.

    Values are validated by ``params.coerce`` (choices, array ranges); a bad value raises
    ValueError naming the parameter, so the node fails at start-up with a clear message. So
    does a name the table lacks (``gama: 0.3``), as ``run_experiment`` refuses it.
    """
    unknown = unknown_overrides(node, table_name)
    if unknown:
        raise ValueError(f"unknown parameter '{table_name}.{unknown[0]}'"
                         + (f" (and {', '.join(unknown[1:])})" if unknown[1:] else '')
                         + f': not a parameter of {table_name} (misspelled?)')
    out = {}
    overrides = getattr(node, '_parameter_overrides', {})
    for spec in P.TABLES[table_name]:
        desc = descriptor_for(spec)
        coerced = _coerced_override(node, spec)
        if spec.name in overrides and coerced != []:   # our message (naming the condition)
            P.coerce(table_name, spec.name, parameter_value(overrides[spec.name]))
        default = spec.default
        if coerced is not None:
            value, ignore = coerced, True
        else:
            value, ignore = default, False
        if isinstance(value, (list, tuple)) and len(value) == 0:
            param = node.declare_parameter(spec.name, _TYPES[spec.type][1], desc,
                                           ignore_override=ignore)
            if param.type_ == Parameter.Type.NOT_SET:
                # rclpy infers BYTE_ARRAY from [], so store the typed empty array directly.
                empty = Parameter(spec.name, _TYPES[spec.type][1], [])
                store = getattr(node, '_parameters', None)
                if isinstance(store, dict):
                    store[spec.name] = empty
                param = empty
        else:
            if isinstance(value, tuple):
                value = list(value)
            param = node.declare_parameter(spec.name, value, desc, ignore_override=ignore)
        v = param.value
        if isinstance(v, (array.array, np.ndarray, tuple)):
            v = list(v)
        out[spec.name] = P.coerce(table_name, spec.name, v if v is not None else default)
    return out


def parameter_value(param):
    """Plain Python value of an rclpy Parameter (lists for arrays)."""
    v = param.value
    if isinstance(v, (array.array, np.ndarray, tuple)):
        v = list(v)
    return v


# ------------------------------------------------------------------------------------- QoS

def data_qos(depth):
    """Contract QoS of every data topic: reliable, volatile, keep-last ``depth``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def loop_reader_qos(depth):
    """The control loop's own readers (the controller's joint_states): best effort, keep-last
    ``depth``. A reliable reader delivers in order, so one lost packet holds every later
    state back until it is repaired (a heartbeat, 0.1 s and more): across a lossy link the
    loop then starves. Best effort matches the reliable writers of the contract (a recorder
    still gets every sample reliably) and simply skips what was lost; the newest state wins
    anyway (docs/interfaces.md, "Realtime loop and failure handling")."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos():
    """``sim/true_parameters``: reliable, transient-local, depth 1."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def diagnostics_qos():
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


# ------------------------------------------------------------------------- state matching

REJECT_KINDS = ('oversized', 'malformed', 'non_finite', 'missing_name', 'duplicate_name',
                'wrong_length', 'implausible', 'old_stamp', 'stamp_jump')


def state_joint_names(model):
    from ..model.arm import JOINTS, MOTOR_JOINTS
    return JOINTS + MOTOR_JOINTS if model == 'elastic_2link' else JOINTS


def state_block(model, n):
    """Joints per block of the state vector of ``n`` joints (docs/architecture.md): the
    elastic arm's x = (ql, ql', qm, qm') has blocks of 2 (links, then motors); every other
    model's x = (q, q') is one block of all n joints (rigid two-link arm, a URDF arm)."""
    return 2 if model == 'elastic_2link' else int(n)


def pack_state(position, velocity, block=None):
    """State vector from per-joint arrays in the expected name order: blocks of ``block``
    joints (default: one block of every joint), each (positions, velocities).

    Rigid two-link arm and URDF arms: (q, q'); elastic (block 2, links then motors):
    (ql, ql', qm, qm').
    """
    n = len(position)
    if block is None or block >= n:
        return np.concatenate((position, velocity))
    out = np.empty(2 * n)
    for b in range(n // block):
        out[2 * block * b:2 * block * b + block] = position[block * b:block * (b + 1)]
        out[2 * block * b + block:2 * block * (b + 1)] = velocity[block * b:block * (b + 1)]
    return out


def unpack_state(x, block=None):
    """(position, velocity) per joint in the joint_states order from a state vector of
    blocks of ``block`` joints (default: one block, x = (q, q'))."""
    n = x.size // 2
    if block is None or block >= n:
        return x[:n], x[n:]
    nb = n // block
    pos = np.concatenate([x[2 * block * b:2 * block * b + block] for b in range(nb)])
    vel = np.concatenate([x[2 * block * b + block:2 * block * (b + 1)] for b in range(nb)])
    return pos, vel


class StateMatcher:
    """Validate a decoded JointState against the expected names (matched by name, any order).

    Names in the message that are not expected are **ignored** (a robot's
    joint_state_broadcaster publishes every joint: a gripper's fingers, a tool joint); an
    expected name that is absent is ``missing_name``, a name given twice ``duplicate_name``.
    ``ignored`` holds every name ignored so far (in the order first seen); ``on_ignored(names)``
    is called with the names ignored for the first time when a state carrying them is accepted.

    ``select(names, position, velocity, effort)`` returns ``(position, velocity, None)`` of the
    expected joints in the expected order (non-finite values there are ``non_finite``; the
    ignored joints' values and the effort field are not judged, only the arrays' lengths), or
    ``(None, None, kind)`` with kind in REJECT_KINDS
    (the form of the message; its stamp is judged by robot_hinf_control.supervisor.StampGate);
    ``why`` then details it (the missing or duplicated names). ``pack(position, velocity)`` is
    the state vector (blocks of ``block`` joints, :func:`pack_state`); ``check`` does both.
    """

    CACHE = 64     # layouts whose permutation is kept

    def __init__(self, names, block=None, on_ignored=None):
        self.names = tuple(names)
        self.block = len(self.names) if block is None else int(block)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._perm_cache = {self.names: (None, ())}
        self.ignored = {}
        self._last_ignored = ()
        self.on_ignored = on_ignored
        self.why = ''

    def _perm(self, names):
        """(perm, ignored names, None) of an acceptable name list, else (None, (), kind)."""
        hit = self._perm_cache.get(names)
        if hit is not None:
            return hit[0], hit[1], None
        where = {}
        dup = []
        for i, n in enumerate(names):
            if n in where:
                dup.append(n)
            where[n] = i
        if dup:
            self.why = f'{sorted(set(dup))} given more than once'
            return None, (), 'duplicate_name'
        missing = [n for n in self.names if n not in where]
        if missing:
            self.why = f'missing {missing}'
            return None, (), 'missing_name'
        perm = np.array([where[n] for n in self.names])
        ignored = tuple(n for n in names if n not in self._index)
        if not ignored and np.array_equal(perm, np.arange(len(names))):
            perm = None
        if len(self._perm_cache) < self.CACHE:
            self._perm_cache[names] = (perm, ignored)
        return perm, ignored, None

    def select(self, names, position, velocity, effort):
        perm, ignored, kind = self._perm(names)
        if kind:
            return None, None, kind
        n = len(names)
        if position.size != n or velocity.size != n or effort.size not in (0, n):
            self.why = (f'{n} names, {position.size} positions, {velocity.size} velocities, '
                        f'{effort.size} efforts')
            return None, None, 'wrong_length'
        if perm is not None:
            position = position[perm]
            velocity = velocity[perm]
        # effort is not read: only its length is checked (ros2_control's joint_state_broadcaster
        # fills NaN in for a joint without an effort state interface)
        if not (np.isfinite(position).all() and np.isfinite(velocity).all()):
            self.why = ''
            return None, None, 'non_finite'
        if ignored and ignored is not self._last_ignored:
            self._last_ignored = ignored
            new = [n for n in ignored if n not in self.ignored]
            if new:
                self.ignored.update(dict.fromkeys(new))
                if self.on_ignored is not None:
                    self.on_ignored(new)
        return position, velocity, None

    def pack(self, position, velocity):
        return pack_state(position, velocity, self.block)

    def check(self, names, position, velocity, effort):
        """``(x, None)`` or ``(None, kind)``: :meth:`select` then :meth:`pack`."""
        pos, vel, kind = self.select(names, position, velocity, effort)
        if kind:
            return None, kind
        return self.pack(pos, vel), None


# --------------------------------------------------------------------------------- logging

class KindLog:
    """Counters per kind; the first occurrence of a kind is logged at once, later ones at most
    every ``period`` seconds as a summary ("... (N so far)")."""

    def __init__(self, logger, kinds, period=5.0):
        self.logger = logger
        self.counts = {k: 0 for k in kinds}
        self.period = period
        self._last = {}
        self._window = {}

    def hit(self, kind, detail=''):
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self._window[kind] = self._window.get(kind, 0) + 1
        self.throttled(kind, lambda: f'{detail or kind}: dropped ({self.counts[kind]} so far)')

    def throttled(self, key, text):
        """Warn ``text`` (a string or a callable making it) at once the first time for
        ``key``, then at most every ``period`` s; True if it was logged."""
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            return False
        self._last[key] = now
        self.logger.warning(text() if callable(text) else text)
        return True

    @property
    def total(self):
        return sum(self.counts.values())

    def take_window(self):
        """{kind: count} since the last call (what the diagnostics level is judged on)."""
        w, self._window = self._window, {}
        return w


def window_message(window, what):
    """'3 joint_states rejected in the last second (stamp_jump 2, implausible 1)'."""
    n = sum(window.values())
    kinds = ', '.join(f'{k} {v}' for k, v in sorted(window.items(), key=lambda kv: -kv[1]))
    return f'{n} {what} rejected in the last second ({kinds})'


# ----------------------------------------------------------------------------- diagnostics

OK, WARN, ERROR = 0, 1, 2


class Stats:
    """Running mean/max of a duration (seconds), reset at every report."""

    def __init__(self):
        self.n = 0
        self.sum = 0.0
        self.max = 0.0

    def add(self, v):
        self.n += 1
        self.sum += v
        if v > self.max:
            self.max = v

    def take(self):
        mean = self.sum / self.n if self.n else 0.0
        out = (self.n, mean, self.max)
        self.n, self.sum, self.max = 0, 0.0, 0.0
        return out


# ------------------------------------------------------------------------------- fast loop

class ManualGroup(CallbackGroup):
    """Callback group whose entities the executor never runs: FastLoop takes them itself."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


def task_ids():
    import os
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


# sched_setattr(2) has no wrapper in Python's os module; its number per architecture
_SYS_SCHED_SETATTR = {'x86_64': 314, 'aarch64': 274, 'riscv64': 274, 'armv7l': 380,
                      'i686': 351}
_SCHED_ATTR = struct.Struct('IIQiIQQQII')   # struct sched_attr, SCHED_ATTR_SIZE_VER1 (56 bytes)
SHORT_SLICE_NS = 100_000                    # the kernel's smallest custom slice (0.1 ms)


def short_slice(tids=None, slice_ns=SHORT_SLICE_NS):
    """Ask the EEVDF scheduler (Linux >= 6.12) for a short time slice on every thread of the
    process: ``sched_setattr`` with SCHED_OTHER and ``sched_runtime = slice_ns``. Returns the
    number of threads set (0 where the kernel or the architecture does not have it).

    Why: without real-time permission a loop thread waiting for its message competes with
    the other runnable threads at normal priority. EEVDF gives a waking thread with a
    shorter slice an earlier virtual deadline, so it preempts a CPU hog (whose default slice
    is ~3 ms) at once instead of at the end of the hog's slice; its share of the CPU is
    unchanged (the slice sets latency, not weight). A normal user may set it (no capability
    is checked for a SCHED_OTHER slice), and the niceness stays what it was."""
    import os
    import platform
    nr = _SYS_SCHED_SETATTR.get(platform.machine())
    if nr is None:
        return 0
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return 0
    done = 0
    for tid in (tids if tids is not None else task_ids()):
        try:
            nice = os.getpriority(os.PRIO_PROCESS, tid)
        except OSError:
            continue
        buf = ctypes.create_string_buffer(
            _SCHED_ATTR.pack(_SCHED_ATTR.size, 0, 0, nice, 0, int(slice_ns), 0, 0, 0, 0))
        if libc.syscall(nr, tid, buf, 0) == 0:
            done += 1
    return done


# Fast DDS's timed-event threads (heartbeats, acknowledgement timers): woken by every publish
# of the loop thread, not on the path of a message
TIMER_THREADS = ('dds.ev',)


def _thread_name(tid):
    try:
        with open(f'/proc/self/task/{tid}/comm') as f:
            return f.read().strip()
    except OSError:
        return ''


def batch(tid=0):
    """SCHED_BATCH for one thread (0 = the caller; no permission needed): the same CPU share,
    but its wake-ups never preempt a running thread. For threads that are not on the path of
    the loop's messages: at normal priority a publish that woke Fast DDS's event thread
    preempted the loop thread in the middle of its period (SCHED_FIFO threads of equal
    priority do not preempt each other, which is much of why FIFO ran lockstep 2.3x faster)."""
    import os
    try:
        os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
        return True
    except (OSError, AttributeError):
        return False


def raise_priority(node, priority):
    """SCHED_FIFO at ``priority`` for every thread of the process (the loop and the DDS
    threads, which deliver its messages), where the OS allows it; where it does not (no root,
    no CAP_SYS_NICE, no rtprio limit), the short EEVDF slice of :func:`short_slice` instead.
    ``priority`` 0 asks for neither. Logs the outcome once; returns 'fifo', 'short_slice' or
    'normal'.

    Why: on a 2-core machine beside CPU hogs, a loop at normal priority waits for its time
    slice (ms), which is what made the realtime loop fall behind. A FIFO thread runs as soon as
    its message arrives; the kernel's RT throttling (95 % by default) still leaves the others
    time, and every loop of this package blocks in a wait between steps."""
    import os
    if priority <= 0 or not hasattr(os, 'sched_setscheduler'):
        return 'normal'
    tids = task_ids()
    failed = None
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
        except (OSError, ValueError) as exc:
            failed = exc
    if failed is not None and len(tids) == 1 or failed is not None and \
            os.sched_getscheduler(0) != os.SCHED_FIFO:
        timers = [t for t in tids if _thread_name(t).startswith(TIMER_THREADS)]
        for tid in timers:
            batch(tid)
        n = short_slice([t for t in tids if t not in timers])
        if n:
            node.get_logger().warning(
                f'realtime_priority {priority}: SCHED_FIFO not allowed here ({failed}); '
                f'running at normal priority with a {SHORT_SLICE_NS // 1000} us scheduler '
                f'slice for {n} threads (wakes ahead of CPU hogs, no extra CPU share), '
                f'SCHED_BATCH for {len(timers)} DDS timer threads')
            return 'short_slice'
        node.get_logger().warning(f'realtime_priority {priority}: SCHED_FIFO not allowed here '
                                  f'({failed}); running at normal priority')
        return 'normal'
    node.get_logger().info(f'SCHED_FIFO priority {priority} for {len(tids)} threads')
    return 'fifo'


def lower_priority(node, niceness):
    """Raise the niceness of every thread of the process by ``niceness`` (Linux keeps it per
    thread: setpriority on each of /proc/self/task, the DDS threads included), so that a
    non-critical process (the recorder) yields the CPU to a control loop at normal
    priority. Needs no permission (lowering one's priority is always allowed). Logs once."""
    import os
    if niceness <= 0 or not hasattr(os, 'setpriority'):
        return False
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tids = [0]
    done = 0
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + niceness)
            done += 1
        except OSError:
            pass
    if node is not None:
        node.get_logger().info(f'nice +{niceness} for {done} threads')
    return done > 0


def reduce_timer_slack():
    """Ask Linux for 1 ns timer slack (default 50 us), so timed waits wake on time."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_TIMERSLACK = 29
        libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except (OSError, AttributeError):
        pass


class FastLoop:
    """Wait on a few raw subscriptions (plus a wake-up guard condition) without an executor.

    ``wait(timeout_ns)`` returns the list of ready subscriptions (possibly empty);
    ``take(sub)`` returns the next serialized message (bytes) or None. ``service(executor)``
    runs ready slow entities (parameter services, ~/reset) via ``spin_once(0)`` at most every
    ``slow_period`` seconds.
    """

    def __init__(self, node, subscriptions, slow_period=0.02):
        self.node = node
        self.subs = list(subscriptions)
        self.context = node.context
        self.guard = node.create_guard_condition(lambda: None, callback_group=ManualGroup())
        self.context.on_shutdown(self.wake)
        self._ws = _rclpy.WaitSet(len(self.subs), 1, 0, 0, 0, 0, self.context.handle)
        self.slow_period = slow_period
        self._next_slow = 0.0

    def wake(self):
        try:
            self.guard.trigger()
        except Exception:  # noqa: BLE001 - destroyed at shutdown
            pass

    def wait(self, timeout_ns):
        ws = self._ws
        ws.clear_entities()
        for s in self.subs:
            ws.add_subscription(s.handle)
        ws.add_guard_condition(self.guard.handle)
        ws.wait(int(max(timeout_ns, 0)))
        ready = ws.get_ready_entities('subscription')
        if not ready:
            return ()
        return [s for s in self.subs if s.handle.pointer in ready]

    @staticmethod
    def take(sub):
        res = sub.handle.take_message(sub.msg_type, True)
        if res is None:
            return None
        return res[0]

    @staticmethod
    def take_with_seq(sub):
        """(bytes, publication sequence number or None, source timestamp [ns] or None), or
        None: the number tells the publishers of one topic apart (supervisor.StreamLock), the
        source timestamp how long a sample waited (supervisor.Freshness)."""
        res = sub.handle.take_message(sub.msg_type, True)
        if res is None:
            return None
        info = res[1] if len(res) > 1 and isinstance(res[1], dict) else {}
        return res[0], info.get('publication_sequence_number'), info.get('source_timestamp')

    SERVICE_SHARE = 0.1     # parameter/lifecycle/reset services get at most this share of the time

    def service(self, executor, force=False):
        """One ``spin_once(0)`` of the node's executor, at most every ``slow_period`` s and at
        most ``SERVICE_SHARE`` of the wall time: a storm of parameter calls then waits (its own
        latency grows) instead of starving the control loop."""
        now = time.monotonic()
        if not force and now < self._next_slow:
            return
        if self.context.ok():
            executor.spin_once(timeout_sec=0.0)
        spent = time.monotonic() - now
        # (capped: one long transition, a configure loading a URDF, must not delay the next
        # service call by ten times its length)
        self._next_slow = now + min(max(self.slow_period, spent / self.SERVICE_SHARE), 0.2)


_STOP = []   # the signal that asked the process to stop (run_node's handler), if any


def ok(node):
    """The loop goes on: no stop signal yet and the context is up."""
    return not _STOP and rclpy.ok(context=node.context)


def flush_publishers(node, publishers, timeout):
    """Before the node goes away: wait (at most ``timeout`` s in all) until every reliable
    subscriber has acknowledged every sample, so a slower recorder gets the last ones."""
    from rclpy.duration import Duration
    end = time.monotonic() + timeout
    for pub in publishers:
        left = max(end - time.monotonic(), 0.0)
        try:
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                node.get_logger().warning(f'{pub.topic_name}: not every sample acknowledged')
        except Exception:  # noqa: BLE001 - best effort at shutdown
            return


def check_params_files(argv):
    """The structure of every ``--params-file`` in ``argv``: each node section must hold its
    parameters under ``ros__parameters``. rcl silently ignores a section with that key
    misspelled, so the node would run its defaults; raises ValueError naming the key."""
    import yaml
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']
    for path in files:
        try:
            with open(path) as f:
                doc = yaml.safe_load(f) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f'params file {path}: {exc}') from None
        if not isinstance(doc, dict):
            raise ValueError(f'params file {path}: not a mapping of node sections')
        for section, body in doc.items():
            extra = sorted(set(body) - {'ros__parameters'}) if isinstance(body, dict) else body
            if extra:
                raise ValueError(f"params file {path}: section '{section}' holds {extra!r}: its "
                                 "parameters belong under 'ros__parameters' (misspelled?)")


TEARDOWN_S = 10.0   # run_node: the longest the DDS teardown may take after the loop ended


def run_node(make_node, name, args=None):
    """The ``main`` of a fast-loop node: init, build, run its loop, exit 0 on SIGINT/SIGTERM.

    ``make_node()`` raising ValueError (GainError, a parameter outside the table) is an
    invalid configuration: one line on stderr, exit code 1, no traceback.
    ``-h`` / ``--help`` before any ``--ros-args``: usage (nodes/usage.py), exit 0, no node.
    """
    from .usage import handle_help
    if handle_help(name, args):
        return 0
    import gc
    import sys
    try:
        check_params_files(sys.argv[1:] if args is None else list(args))
    except ValueError as exc:
        print(f'{name}: invalid configuration: {exc}', file=sys.stderr)
        return 1

    import signal

    # before the DDS participant exists: the graph's discovery and heartbeat settings, so a
    # node started by hand performs as under run_experiment (an explicit user profile wins)
    from ..launch import apply_dds_profile
    profile, ours = apply_dds_profile()

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    # own SIGINT/SIGTERM handlers: a flag the loops check (within 20 ms), so that a node can
    # finish cleanly (e.g. the controller lets a lagging recorder acknowledge its last
    # samples) instead of rclpy shutting its context down under it
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:   # e.g. a params file rcl cannot parse (YAML aliases)
        print(f'{name}: invalid configuration: ' + ' '.join(str(exc).split()), file=sys.stderr)
        return 1
    node = None
    executor = None

    def on_signal(signum, _frame):
        _STOP.append(signum)
        loop = getattr(node, 'loop', None)
        if loop is not None:
            loop.wake()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        from rclpy.exceptions import ParameterException
        try:
            node = make_node()
        except (ValueError, ParameterException) as exc:
            print(f'{name}: invalid configuration: {exc}', file=sys.stderr)
            return 1
        if profile:
            node.get_logger().info(f"Fast DDS profile {profile} "
                                   f"({'0.25 s announcements, 0.1 s heartbeats' if ours else 'yours'})")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        reduce_timer_slack()
        gc.collect()
        gc.freeze()      # start-up objects leave the collector: no long gen-2 pauses in the loop
        node.run(executor)
        if _STOP and hasattr(node, 'flush_outputs'):
            node.flush_outputs()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:   # noqa: BLE001 - a publish racing the signal handler's shutdown
        if rclpy.ok():
            raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        # a node told to stop stops: the loop has ended and its last messages are flushed, so
        # if tearing down the DDS entities hangs (seen once in a while after a run with a
        # recorder: the process never exited), leave after TEARDOWN_S anyway
        import os
        import threading
        guard = threading.Timer(TEARDOWN_S, lambda: os._exit(0))
        guard.daemon = True
        guard.start()
        if executor is not None:
            executor.shutdown(timeout_sec=0.1)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        guard.cancel()
    return 0
