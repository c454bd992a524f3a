"""What a node's threads get from the scheduler where SCHED_FIFO is refused (no root, no
CAP_SYS_NICE, no rtprio limit: most users), robot_hinf_control.nodes.scheduling.raise_priority:

* the loop's threads (the main thread, the DDS receive threads) a short EEVDF slice
  (sched_setattr, SCHED_OTHER, 0.1 ms), their niceness unchanged;
* Fast DDS's timer threads (``dds.ev.*``) SCHED_BATCH: they never preempt the loop;
* and with SCHED_FIFO allowed, FIFO for every thread as before.

Each case runs in a child process (the test process keeps its own scheduling). Where the test
runs as root, the child drops CAP_SYS_NICE with ``setpriv`` so FIFO is really refused.
"""

import json
import os
import shutil
import subprocess
import sys

import pytest

CHILD = r'''
import ctypes, json, os, sys, threading, time
from robot_hinf_control.nodes import scheduling as S

libc = ctypes.CDLL(None)
started = threading.Event()
def timer_thread():
    libc.prctl(15, b'dds.ev.0', 0, 0, 0)      # PR_SET_NAME: named like Fast DDS's event thread
    started.set()
    time.sleep(30)
def receive_thread():
    libc.prctl(15, b'dds.shm.1', 0, 0, 0)
    time.sleep(30)
threading.Thread(target=timer_thread, daemon=True).start()
threading.Thread(target=receive_thread, daemon=True).start()
started.wait(60)          # a hang guard: set once the thread is named
time.sleep(0.1)
nice = min(os.getpriority(os.PRIO_PROCESS, 0) + 1, 19)
os.setpriority(os.PRIO_PROCESS, 0, nice)        # the main thread's niceness must survive

class Log:
    lines = []
    def warning(self, m): self.lines.append(m)
    info = warning
class Node:
    def get_logger(self): return Log()

fn = S.recorder_priority if sys.argv[2:] == ['recorder'] else S.raise_priority
out = {'result': fn(Node(), int(sys.argv[1])), 'log': Log.lines, 'threads': {},
       'nice': nice}
for tid in S.task_ids():
    name = open(f'/proc/self/task/{tid}/comm').read().strip()
    sl = None
    for line in open(f'/proc/self/task/{tid}/sched'):
        if line.startswith('se.slice'):
            sl = int(line.split()[-1])
    out['threads'][name if tid != os.getpid() else 'main'] = {
        'policy': os.sched_getscheduler(tid), 'slice_ns': sl,
        'nice': os.getpriority(os.PRIO_PROCESS, tid)}
print(json.dumps(out))
'''


def _kernel_has_slices():
    try:
        with open('/proc/self/sched') as f:
            return any(line.startswith('se.slice') for line in f)
    except OSError:
        return False


def _child(priority, drop_fifo, recorder=False):
    cmd = [sys.executable, '-c', CHILD, str(priority)] + (['recorder'] if recorder else [])
    if drop_fifo:
        cmd = ['setpriv', '--bounding-set', '-sys_nice', '--inh-caps', '-sys_nice'] + cmd
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def _fifo_refused_child(priority=10, recorder=False):
    """Run the child where FIFO is refused: as a normal user it is (unless an rtprio limit
    allows it: then skip), as root drop CAP_SYS_NICE."""
    if os.geteuid() == 0:
        if shutil.which('setpriv') is None:
            pytest.skip('running as root without setpriv: cannot refuse SCHED_FIFO here')
        return _child(priority, drop_fifo=True, recorder=recorder)
    out = _child(priority, drop_fifo=False, recorder=recorder)
    if out['result'] == 'fifo':
        pytest.skip('this user may use SCHED_FIFO (rtprio limit): nothing to fall back from')
    return out


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='Linux scheduler')
def test_fifo_refused_gives_a_short_slice_and_batch_timer_threads():
    if not _kernel_has_slices():
        pytest.skip('kernel without EEVDF custom slices (Linux < 6.12)')
    out = _fifo_refused_child()
    assert out['result'] == 'short_slice', out
    th = out['threads']
    assert th['main']['policy'] == os.SCHED_OTHER
    assert th['main']['slice_ns'] == 100_000, th['main']
    assert th['main']['nice'] == out['nice'], 'the slice must not reset the niceness'
    assert th['dds.shm.1']['slice_ns'] == 100_000, 'a receive thread is on the loop path'
    assert th['dds.ev.0']['policy'] == os.SCHED_BATCH, th['dds.ev.0']
    assert th['dds.ev.0']['slice_ns'] != 100_000
    assert any('SCHED_FIFO not allowed' in m and 'slice' in m for m in out['log']), out['log']


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='Linux scheduler')
def test_priority_zero_leaves_the_threads_alone():
    out = _child(0, drop_fifo=False)
    assert out['result'] == 'normal'
    for name, t in out['threads'].items():
        assert t['policy'] == os.SCHED_OTHER, (name, t)
        if t['slice_ns'] is not None:
            assert t['slice_ns'] != 100_000, (name, t)


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='Linux scheduler')
def test_fifo_where_allowed():
    out = _child(10, drop_fifo=False)
    if out['result'] != 'fifo':
        pytest.skip('SCHED_FIFO is not allowed for this user')
    assert all(t['policy'] == os.SCHED_FIFO for t in out['threads'].values()), out['threads']


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='Linux scheduler')
def test_the_recorder_runs_fifo_below_the_loops_where_allowed():
    """The recorder (scheduling.recorder_priority) at realtime_priority 1: FIFO below the
    loops' 10 for every thread, so CPU hogs cannot starve it."""
    out = _child(1, drop_fifo=False, recorder=True)
    if out['result'] != 'fifo':
        pytest.skip('SCHED_FIFO is not allowed for this user')
    assert all(t['policy'] == os.SCHED_FIFO for t in out['threads'].values()), out['threads']


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='Linux scheduler')
def test_the_recorder_falls_back_to_batch_where_fifo_is_refused_and_at_zero():
    out = _fifo_refused_child(1, recorder=True)
    assert out['result'] == 'batch', out
    assert all(t['policy'] == os.SCHED_BATCH for t in out['threads'].values()), out['threads']
    assert any('SCHED_FIFO not allowed' in m for m in out['log']), out['log']
    out = _child(0, drop_fifo=False, recorder=True)
    assert out['result'] == 'batch', out
    assert all(t['policy'] == os.SCHED_BATCH for t in out['threads'].values()), out['threads']
