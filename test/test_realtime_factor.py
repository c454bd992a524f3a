"""The sim says it when real time is lost (issue 19): its /diagnostics carry the real-time
factor (simulated time / wall time, over the last window and over the run), WARN with one
throttled log line when it falls below 0.9 in realtime mode, and its summary line reports it.

The "controller" is the probe, answering every state after a sleep: a realtime sim that waits
for fresh commands (sim.lag_policy = wait) then runs far below real time. No rate is asserted
beyond "below 0.9 when forced to"; every wait is generous.
"""
import signal
import time

from ros_fixtures import NodeProcess, shared_probe, write_params
from test_faults import FakeController, _sim_diag
from test_nodes import SIM, _no_traceback

NS = 1_000_000_000
SLOW_S = 0.005                   # the probe answers each state after this long (5 periods)


def _level(st):
    return st.level[0] if isinstance(st.level, bytes) else int(st.level)   # WARN = 1


def _slow_answer(enc):
    def answer(m):
        time.sleep(SLOW_S)
        return enc.encode(m.header.stamp.sec * NS + m.header.stamp.nanosec, (0.0, 0.0))
    return answer


def test_realtime_sim_warns_when_real_time_is_lost(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from robot_hinf_control.bag.cdr import CommandEncoder
    cfg = write_params(tmp_path / 'p.yaml', sim={'mode': 'realtime', 'duration': 0.0,
                                                 'lag_policy': 'wait', 'realtime_priority': 0,
                                                 'disturbance.profile': 'none'})
    probe = shared_probe()
    probe.subscribe(DiagnosticArray, '/diagnostics', depth=100)
    fc = FakeController(probe, _slow_answer(CommandEncoder(2)), ns='/rtf')
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/rtf')
    name = '/rtf/sim'
    try:
        def lost():
            st, vals = _sim_diag(probe, name)
            return st is not None and _level(st) == 1 and 'real time lost' in st.message
        assert probe.wait_for(lost, 60), (_sim_diag(probe, name), sim.log())
        st, vals = _sim_diag(probe, name)
        assert float(vals['realtime_factor']) < 0.9, vals
        assert float(vals['realtime_factor_run']) < 0.9, vals
        assert float(vals['realtime_factor_min']) <= float(vals['realtime_factor']), vals
        assert sim.wait_log('real time lost: simulation time ran at', 10), sim.log()
        assert len(fc.states) > 10
        assert sim.stop(signal.SIGINT) == 0, sim.log()
    finally:
        sim.stop()
        probe.close()
    log = sim.log()
    # one throttled line (every 10 s at most), however many windows were slow
    assert 1 <= log.count('real time lost: simulation time ran at') <= 3, log
    line = next(x for x in log.splitlines() if 'sim stopped:' in x)
    rtf = float(line.split('realtime_factor=', 1)[1].split()[0])
    assert rtf < 0.9 and 'REAL TIME LOST' in line, line
    _no_traceback(sim)


def test_lockstep_reports_the_factor_without_a_warning(tmp_path):
    """Lockstep is not meant to keep real time: the factor is in the summary, no WARN."""
    from robot_hinf_control.bag.cdr import CommandEncoder
    cfg = write_params(tmp_path / 'p.yaml', sim={'mode': 'lockstep', 'duration': 0.3,
                                                 'realtime_priority': 0,
                                                 'disturbance.profile': 'none'})
    probe = shared_probe()
    fc = FakeController(probe, _slow_answer(CommandEncoder(2)), ns='/rtl')
    sim = NodeProcess(SIM, tmp_path / 's.log', cfg, namespace='/rtl')
    try:
        assert sim.wait(120) == 0, sim.log()
    finally:
        sim.stop()
        probe.close()
    log = sim.log()
    line = next(x for x in log.splitlines() if 'sim finished:' in x)
    assert 'realtime_factor=' in line and 'REAL TIME LOST' not in line, line
    assert 'real time lost' not in log, log
    assert len(fc.states) == 301
    _no_traceback(sim)
