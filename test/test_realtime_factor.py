"""The sim says it when real time is lost (issue 19): its /diagnostics carry the real-time
factor (simulated time / wall time, over the last window and over the run), WARN with one
throttled log line when it falls below 0.9 in realtime mode, and its summary line reports it.

The "controller" is the probe, answering every state after a sleep: a realtime sim that waits
for fresh commands (sim.lag_policy = wait) then runs far below real time. No rate is asserted
beyond "below 0.9 when forced to"; every wait is generous.
"""

import signal
import time

import numpy as np
import pytest

from ros_fixtures import WAIT_S, NodeProcess, shared_probe, write_params
from test_faults import FakeController, _sim_diag
from test_nodes import SIM, _no_traceback

NS = 1_000_000_000
SLOW_S = 0.005  # the probe answers each state after this long (5 periods)


def _level(st):
    return st.level[0] if isinstance(st.level, bytes) else int(st.level)  # WARN = 1


def _slow_answer(enc):
    def answer(m):
        time.sleep(SLOW_S)
        return enc.encode(m.header.stamp.sec * NS + m.header.stamp.nanosec, (0.0, 0.0))

    return answer


def test_realtime_sim_warns_when_real_time_is_lost(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from robot_hinf_control.bag.cdr import CommandEncoder

    cfg = write_params(
        tmp_path / 'p.yaml',
        sim={
            'mode': 'realtime',
            'duration': 0.0,
            'lag_policy': 'wait',
            'realtime_priority': 0,
            'disturbance.profile': 'none',
        },
    )
    probe = shared_probe()
    probe.subscribe(DiagnosticArray, '/diagnostics', depth=100)
    fc = FakeController(probe, _slow_answer(CommandEncoder(2)), ns='/rtf')
    wall0 = time.monotonic()
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/rtf')
    name = '/rtf/sim'
    try:

        def lost():
            st, vals = _sim_diag(probe, name)
            return st is not None and _level(st) == 1 and 'real time lost' in st.message

        assert probe.wait_for(lost), (_sim_diag(probe, name), sim.log())
        st, vals = _sim_diag(probe, name)
        assert float(vals['realtime_factor']) < 0.9, vals
        assert float(vals['realtime_factor_run']) < 0.9, vals
        assert float(vals['realtime_factor_min']) <= float(vals['realtime_factor']), vals
        assert sim.wait_log('real time lost: simulation time ran at', WAIT_S), sim.log()
        assert len(fc.states) > 10
        assert sim.stop(signal.SIGINT) == 0, sim.log()
    finally:
        sim.stop()
        probe.close()
    wall = time.monotonic() - wall0
    log = sim.log()
    # one throttled line (every 10 s at most), however many windows were slow: at most one
    # per started 10 s of the run (a loaded machine makes the run, not the rule, longer)
    assert 1 <= log.count('real time lost: simulation time ran at') <= 1 + int(wall // 10), (wall, log)
    line = next(x for x in log.splitlines() if 'sim stopped:' in x)
    rtf = float(line.split('realtime_factor=', 1)[1].split()[0])
    assert rtf < 0.9 and 'REAL TIME LOST' in line, line
    _no_traceback(sim)


def test_lockstep_reports_the_factor_without_a_warning(tmp_path):
    """Lockstep is not meant to keep real time: the factor is in the summary, no WARN."""
    from robot_hinf_control.bag.cdr import CommandEncoder

    cfg = write_params(
        tmp_path / 'p.yaml',
        sim={'mode': 'lockstep', 'duration': 0.3, 'realtime_priority': 0, 'disturbance.profile': 'none'},
    )
    probe = shared_probe()
    fc = FakeController(probe, _slow_answer(CommandEncoder(2)), ns='/rtl')
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/rtl')
    try:
        assert sim.wait(WAIT_S) == 0, sim.log()
    finally:
        sim.stop()
        probe.close()
    log = sim.log()
    line = next(x for x in log.splitlines() if 'sim finished:' in x)
    assert 'realtime_factor=' in line and 'REAL TIME LOST' not in line, line
    assert 'real time lost' not in log, log
    assert len(fc.states) == 301
    _no_traceback(sim)


def _stall_once(enc, at, stall_s, log):
    """Answer every state at once, but stall stall_s once at state ``at``; log (wall, stamp)."""

    def answer(m):
        t = m.header.stamp.sec * NS + m.header.stamp.nanosec
        log.append((time.monotonic_ns(), t))
        if len(log) == at:
            time.sleep(stall_s)
        return enc.encode(t, (0.0, 0.0))

    return answer


def _offset_shift(tmp_path, catch_up, ns):
    """How much later (wall clock against simulated time) the states come after a 30 ms
    stall of the controller than before it [s]."""
    from robot_hinf_control.bag.cdr import CommandEncoder

    cfg = write_params(
        tmp_path / f'c{catch_up}.yaml',
        sim={
            'mode': 'realtime',
            'duration': 1.5,
            'catch_up': catch_up,
            'realtime_priority': 0,
            'disturbance.profile': 'none',
        },
    )
    probe = shared_probe()
    log = []
    FakeController(probe, _stall_once(CommandEncoder(2), 400, 0.030, log), ns=ns)
    sim = NodeProcess(SIM, tmp_path / f's{catch_up}.log', cfg, namespace=ns)
    try:
        assert sim.wait(WAIT_S) == 0, sim.log()
    finally:
        sim.stop()
        probe.close()
    _no_traceback(sim)
    a = np.array(log, dtype=np.int64)
    off = (a[:, 0] - a[:, 1]) * 1e-9
    stamps = a[:, 1]
    before = off[(stamps >= 200 * 1_000_000) & (stamps < 390 * 1_000_000)]
    after = off[stamps >= 1200 * 1_000_000]
    assert before.size > 50 and after.size > 50, (before.size, after.size)
    return float(np.median(after) - np.median(before))


@pytest.mark.xfail(
    strict=False,
    reason='a wall-clock claim (30 ms of stall against the '
    'schedule): failed once on a quiet machine, passes most runs; the catch-up '
    'is measured by bench/bench_realtime.py (docs/benchmarks.md)',
)
def test_a_late_controller_costs_no_simulated_time_with_catch_up(tmp_path):
    """catch_up: after the controller stalled 30 ms (30 periods), the ticks due meanwhile
    follow at once (each still waiting for its own answer), so 0.8 s later the states are
    back on the wall-clock schedule; with catch_up 0 the schedule re-anchors and keeps the
    30 ms (the control: the same run must show the difference). Judged on the difference of
    the two runs, which a uniformly slower (loaded) machine leaves alone: ideally 30 ms."""
    kept = _offset_shift(tmp_path, 50, '/cu50')
    lost = _offset_shift(tmp_path, 0, '/cu0')
    assert lost - kept > 0.015, (
        f'catch_up 50: {kept * 1e3:.1f} ms later, catch_up 0: {lost * 1e3:.1f} ms later after the 30 ms stall'
    )
