"""How a node's threads are scheduled: SCHED_FIFO where the OS allows it, else a short EEVDF
slice for the loop's threads and SCHED_BATCH for the DDS timer threads; a higher niceness for a
non-critical process; 1 ns timer slack (docs/interfaces.md, "Realtime loop and failure
handling", Scheduling).
"""

import ctypes
import struct


def task_ids():
    import os

    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


# sched_setattr(2) has no wrapper in Python's os module; its number per architecture
_SYS_SCHED_SETATTR = {'x86_64': 314, 'aarch64': 274, 'riscv64': 274, 'armv7l': 380, 'i686': 351}
_SCHED_ATTR = struct.Struct('IIQiIQQQII')  # struct sched_attr, SCHED_ATTR_SIZE_VER1 (56 bytes)
SHORT_SLICE_NS = 100_000  # the kernel's smallest custom slice (0.1 ms)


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
    for tid in tids if tids is not None else task_ids():
        try:
            nice = os.getpriority(os.PRIO_PROCESS, tid)
        except OSError:
            continue
        buf = ctypes.create_string_buffer(
            _SCHED_ATTR.pack(_SCHED_ATTR.size, 0, 0, nice, 0, int(slice_ns), 0, 0, 0, 0)
        )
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


def recorder_priority(node, priority, batch_fallback=True):
    """SCHED_FIFO at ``priority`` (below the loops') for every thread of a non-critical process
    that must still keep up (the recorder), where the OS allows it; else, or at 0, SCHED_BATCH
    (``batch_fallback``). Logs the outcome once; returns 'fifo', 'batch' or 'normal'.

    Why: beside two CPU hogs a recorder at normal priority gets a third of a core, less than
    seven topics at 1 kHz need, and lost 60 % of a realtime run's samples (counted, but lost).
    At FIFO 1 it runs before any normal process and is still preempted by the loops."""
    import os

    failed = None
    if priority > 0 and hasattr(os, 'sched_setscheduler'):
        tids = task_ids()
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
            except (OSError, ValueError) as exc:
                failed = exc
                break
        if failed is None:
            node.get_logger().info(f'SCHED_FIFO priority {priority} for {len(tids)} threads')
            return 'fifo'
    if not batch_fallback:
        return 'normal'
    tids = task_ids()
    for tid in tids:
        batch(tid)  # also undoes a partial FIFO
    why = f'SCHED_FIFO not allowed here ({failed})' if failed is not None else 'realtime_priority 0'
    node.get_logger().info(f'{why}: SCHED_BATCH for {len(tids)} threads')
    return 'batch'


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
    if (
        failed is not None
        and len(tids) == 1
        or failed is not None
        and os.sched_getscheduler(0) != os.SCHED_FIFO
    ):
        timers = [t for t in tids if _thread_name(t).startswith(TIMER_THREADS)]
        for tid in timers:
            batch(tid)
        n = short_slice([t for t in tids if t not in timers])
        if n:
            node.get_logger().warning(
                f'realtime_priority {priority}: SCHED_FIFO not allowed here ({failed}); '
                f'running at normal priority with a {SHORT_SLICE_NS // 1000} us scheduler '
                f'slice for {n} threads (wakes ahead of CPU hogs, no extra CPU share), '
                f'SCHED_BATCH for {len(timers)} DDS timer threads'
            )
            return 'short_slice'
        node.get_logger().warning(
            f'realtime_priority {priority}: SCHED_FIFO not allowed here '
            f'({failed}); running at normal priority'
        )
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
