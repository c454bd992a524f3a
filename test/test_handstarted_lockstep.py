"""A lockstep graph started by hand (the three executables, ``--params-file CONFIG``, as
``ros2 run`` starts them) stays deterministic when the sim waits: the recorder is stopped
(SIGSTOP) for 0.9 s; the controller's ``state_timeout`` is 0.3 s here (shipped: 0.5 s), so the
sim waits for the recorder's flow control about twice as long and the controller's watchdog
fires meanwhile.
(Under 1 s: a reader stopped longer can be cut off for good by Fast DDS's shared-memory
transport, docs/not-done.md, "Recorder losses in realtime".)

The sim integrates a period only with the command answering the state it published; the
watchdog's zeros (stamp -1, answering no state) are counted and never applied, so the
recorded states equal the offline run's bit for bit.
"""

import os
import re
import signal
import time

import numpy as np

from ros_fixtures import ROOT, NodeProcess, write_params
from test_nodes import CTRL, SIM, _no_traceback

REC = 'robot_hinf_control.nodes.bag_recorder'
DURATION = 3.0
STALL_S = 0.9
STATE_TIMEOUT = 0.3  # [s] the controller's watchdog: well inside the sim's wait for the recorder


def _hand_started_graph(tmp_path, config):
    """recorder, controller, sim with the config's params file (and a second one with the
    output and duration only); the recorder stopped for STALL_S early in the run."""
    cfg = os.path.join(ROOT, 'config', config)
    run = write_params(
        tmp_path / 'run.yaml',
        sim={'duration': DURATION},
        controller={'state_timeout': STATE_TIMEOUT},
        recorder={'output': str(tmp_path / 'bag')},
    )
    extra = ('--params-file', run)
    rec = NodeProcess(REC, tmp_path / 'rec.log', cfg, ros_args=extra)
    ctrl = sim = None
    try:
        assert rec.wait_log('recorder ready', 30), rec.log()
        ctrl = NodeProcess(CTRL, tmp_path / 'ctrl.log', cfg, ros_args=extra)
        assert ctrl.wait_log('controller ready', 120), ctrl.log()
        assert rec.wait_log('parameters of controller', 30), rec.log()
        sim = NodeProcess(SIM, tmp_path / 'sim.log', cfg, ros_args=extra)
        assert sim.wait_log('starting', 60), sim.log()
        time.sleep(0.2)
        rec.proc.send_signal(signal.SIGSTOP)
        try:
            time.sleep(STALL_S)
        finally:
            rec.proc.send_signal(signal.SIGCONT)
        # (the recorder's log too: a recorder that never resumes taking states stalls the run)
        assert sim.wait(120) == 0, sim.log()[-3000:] + '\n--- recorder:\n' + rec.log()[-3000:]
        assert ctrl.stop(signal.SIGINT) == 0, ctrl.log()
        time.sleep(0.5)
        assert rec.stop(signal.SIGINT, timeout=60) == 0, rec.log()
        for p in (rec, ctrl, sim):
            _no_traceback(p)
        return str(tmp_path / 'bag'), sim
    finally:
        for p in (sim, ctrl, rec):
            if p is not None:
                p.stop()


def _offline(tmp_path, config):
    from robot_hinf_control.simulation import experiment as E
    from robot_hinf_control.bag.reader import read_bag

    E.run_offline(os.path.join(ROOT, 'config', config), str(tmp_path / 'offline'), DURATION)
    return read_bag(str(tmp_path / 'offline'))


def _assert_states_equal(graph, offline):
    g, o = graph['/joint_states'], offline['/joint_states']
    assert len(g) == len(o) == int(round(DURATION * 1000)) + 1
    np.testing.assert_array_equal(g.stamps_ns, o.stamps_ns)
    for field in ('position', 'velocity', 'effort'):
        np.testing.assert_array_equal(getattr(g, field), getattr(o, field), err_msg=field)


def test_a_lockstep_sim_waiting_for_its_recorder_is_not_a_lost_robot(tmp_path):
    """PD, recorder stopped 0.9 s (three times the controller's state_timeout): the lockstep sim's
    states say 'lockstep' (frame_id), so the controller publishes no lost-state command while
    the sim waits, and the states are the offline run's."""
    from robot_hinf_control.bag.reader import read_bag

    bag, sim = _hand_started_graph(tmp_path, 'baseline_pd.yaml')
    graph = read_bag(bag)
    cmd = graph['/effort_commands']
    assert int(np.sum(cmd.answered_ns == -1)) == 0
    m = re.search(r'watchdog_commands=(\d+)', sim.log())
    assert m and int(m.group(1)) == 0, sim.log()[-2000:]
    m = re.search(r'recorder_waits=(\d+)', sim.log())  # (the warning line needs 1 s of one wait)
    assert m and int(m.group(1)) > 0, sim.log()[-2000:]
    # every state answered once, and the states are the offline run's
    states = graph['/joint_states']
    np.testing.assert_array_equal(np.sort(cmd.answered_ns[cmd.answered_ns >= 0]), states.stamps_ns)
    _assert_states_equal(graph, _offline(tmp_path, 'baseline_pd.yaml'))


def test_adaptive_lockstep_with_a_stalled_recorder_equals_offline(tmp_path):
    """paper_rigid.yaml (adaptive: the estimates too), recorder stopped 0.9 s: the recorded
    states and estimates are the offline run's bit for bit, every state answered once."""
    from robot_hinf_control.bag.reader import read_bag

    bag, sim = _hand_started_graph(tmp_path, 'paper_rigid.yaml')
    graph = read_bag(bag)
    offline = _offline(tmp_path, 'paper_rigid.yaml')
    _assert_states_equal(graph, offline)
    np.testing.assert_array_equal(
        graph['/controller/parameter_estimates'].position, offline['/controller/parameter_estimates'].position
    )
    cmd = graph['/effort_commands']
    np.testing.assert_array_equal(
        np.sort(cmd.answered_ns[cmd.answered_ns >= 0]), graph['/joint_states'].stamps_ns
    )


def test_lockstep_with_a_stalled_recorder_records_one_command_per_state(tmp_path):
    """A lockstep sim marks its states (frame_id 'lockstep'): the controller does not take a sim
    that waits for its recorder longer than state_timeout for a lost robot, so no lost-state
    command is published."""
    from robot_hinf_control.bag.reader import read_bag

    bag, _sim = _hand_started_graph(tmp_path, 'baseline_pd.yaml')
    graph = read_bag(bag)
    cmd = graph['/effort_commands']
    assert int(np.sum(cmd.answered_ns == -1)) == 0
    assert len(cmd) - int(np.sum(cmd.answered_ns == -2)) == len(graph['/joint_states'])


def test_an_unbounded_sim_prints_its_summary_on_sigint(tmp_path):
    """``duration: 0`` (a sim started by hand runs until Ctrl-C): SIGINT ends it with exit 0
    and the one-line summary of the run, as a bounded run ends with 'sim finished'."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from ros_fixtures import shared_probe

    probe = shared_probe()
    probe.subscribe(JointState, '/unb/joint_states')
    probe.publisher(Float64MultiArray, '/unb/effort_commands')
    cfg = write_params(tmp_path / 'p.yaml', sim={'mode': 'realtime', 'duration': 0.0})
    sim = NodeProcess(SIM, tmp_path / 'sim.log', cfg, namespace='/unb')
    try:
        assert sim.wait_log('starting', 60), sim.log()
        assert probe.wait_for(lambda: len(probe.messages('/unb/joint_states')) > 100, 30)
        assert sim.stop(signal.SIGINT) == 0, sim.log()
    finally:
        sim.stop()
        probe.close()
    m = re.search(r'sim stopped: mode=realtime states=(\d+) ', sim.log())
    assert m and int(m.group(1)) > 100, sim.log()[-2000:]
    _no_traceback(sim)
