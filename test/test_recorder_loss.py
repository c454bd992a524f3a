"""No recorded sample lost silently: the real graph (recorder, controller, sim processes over
DDS) with the recorder stalled (SIGSTOP, then SIGCONT) in the middle of a run.

* lockstep: the sim never runs more than 500 states ahead of the recorder's progress
  (``recorder/progress``), so a stalled recorder stalls the run and every sample of every
  topic is recorded (counted with the independent mcap-ros2-support decoder);
* realtime: the run goes on (the control loop never waits for the recorder); what the
  recorder lost is counted exactly, per topic, from the publishers' sequence numbers, and
  equals published - recorded; analyze_bag puts it at the top of its notes.
"""

import os
import re
import signal
import time


from ros_fixtures import NodeProcess, write_params
from test_nodes import CTRL, SIM, _no_traceback

REC = 'robot_hinf_control.nodes.bag_recorder'
TOPICS = (
    '/joint_states',
    '/disturbance',
    '/effort_commands',
    '/controller/tracking_error',
    '/controller/reference',
    '/controller/parameter_estimates',
)


NO_STATE_LABEL = 'stamp_ns:-'  # -1: the watchdog's zeros, -2: a stop command


def _count(bag):
    """Messages per topic, decoded by mcap-ros2-support (not our reader); the controller's
    commands answering no state (watchdog, stop) also under 'no_state'."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = [os.path.join(bag, f) for f in os.listdir(bag) if f.endswith('.mcap')][0]
    counts = {'no_state': 0}
    with open(path, 'rb') as f:
        for _schema, channel, _message, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if (
                channel.topic == '/effort_commands'
                and msg.layout.dim
                and msg.layout.dim[0].label.startswith(NO_STATE_LABEL)
            ):
                counts['no_state'] += 1
    return counts


def _graph(tmp_path, mode, duration, stall_at, stall_s, recorder_depth=1000):
    # the controller's shipped state_timeout (0.5 s): a lockstep sim that waits longer for
    # the recorder is not a lost sim
    cfg = write_params(
        tmp_path / 'p.yaml',
        sim={'mode': mode, 'duration': duration},
        recorder={'output': str(tmp_path / 'bag'), 'qos_depth': recorder_depth},
    )
    rec = NodeProcess(REC, tmp_path / 'rec.log', cfg)
    ctrl = sim = None
    try:
        assert rec.wait_log('recorder ready', 30), rec.log()
        ctrl = NodeProcess(CTRL, tmp_path / 'ctrl.log', cfg)
        assert ctrl.wait_log('controller ready', 60), ctrl.log()
        assert rec.wait_log('parameters of controller', 30), rec.log()
        sim = NodeProcess(SIM, tmp_path / 'sim.log', cfg)
        assert sim.wait_log('starting', 60), sim.log()
        time.sleep(stall_at)
        rec.proc.send_signal(signal.SIGSTOP)
        try:
            time.sleep(stall_s)
        finally:
            rec.proc.send_signal(signal.SIGCONT)
        assert sim.wait(120) == 0, sim.log()
        assert ctrl.stop(signal.SIGINT) == 0, ctrl.log()
        time.sleep(0.5)
        assert rec.stop(signal.SIGINT, timeout=60) == 0, rec.log()
        for p in (rec, ctrl, sim):
            _no_traceback(p)
        return tmp_path / 'bag', rec, ctrl, sim
    finally:
        for p in (sim, ctrl, rec):
            if p is not None:
                p.stop()  # resumes a recorder left stopped, then stops it


def test_lockstep_with_a_stalled_recorder_loses_nothing(tmp_path):
    # (a stall under 1 s: a reader stopped longer can be cut off for good by Fast DDS's
    # shared-memory transport, docs/not-done.md; the sim waits all the same, it runs only
    # half a second ahead of its recorder)
    bag, rec, _ctrl, sim = _graph(tmp_path, 'lockstep', 3.0, stall_at=0.3, stall_s=0.9)
    counts = _count(str(bag))
    # the controller's wall-clock watchdog may fire during the stall: its zeros are recorded
    # (the sim ignored them, so it says: watchdog_commands=N (ignored)); every other command
    # answers one state (once controller_node stops its watchdog for a waiting lockstep sim,
    # no_state is its stop command alone)
    m = re.search(r'watchdog_commands=(\d+) \(ignored\)', sim.log())
    assert m and int(m.group(1)) <= counts['no_state'], (sim.log()[-2000:], counts)
    counts['/effort_commands'] -= counts['no_state']
    for t in TOPICS:
        assert counts.get(t) == 3001, (t, counts)
    assert 'samples lost' not in rec.log()
    # the sim runs at most half a second ahead of its recorder: it must have waited for it
    # (counted per wait; the warning line only comes after 1 s of one wait)
    m = re.search(r'recorder_waits=(\d+)', sim.log())
    assert m and int(m.group(1)) > 0, sim.log()[-2000:]


def test_realtime_losses_are_counted_exactly(tmp_path):
    import yaml
    from robot_hinf_control.analysis.bag_runs import analyze_bag

    # the recorder's queues are 100 deep here (the writers' 1000): after the stall the samples
    # the writers kept overflow them for sure, so the counting path is exercised
    # (a stall shorter than ~1 s: beside a writer that goes on at 1 kHz, a longer one was seen
    # to wedge Fast DDS's shared-memory delivery to the stopped reader for good, a trailing loss
    # no sequence number can reveal; see the README's not-done list)
    bag, rec, ctrl, sim = _graph(tmp_path, 'realtime', 4.0, stall_at=0.5, stall_s=0.8, recorder_depth=100)
    counts = _count(str(bag))
    with open(os.path.join(bag, 'metadata.yaml')) as f:
        md = yaml.safe_load(f)['rosbag2_bagfile_information']
    losses = yaml.safe_load(md['custom_data']['recorder_losses'])
    # the sim published states 0..4000, the controller one command (etc.) per answered state
    published = {'/joint_states': 4001, '/disturbance': 4001}
    # plus the states published again while the sim waited for a lost answer (state_resends)
    r = re.search(r'state_resends=(\d+)', sim.log())
    assert r, sim.log()[-2000:]
    published['/joint_states'] += int(r.group(1))
    m = re.search(r'controller stopped: (\d+) states answered', ctrl.log())
    assert m, ctrl.log()[-2000:]
    for t in (
        '/effort_commands',
        '/controller/tracking_error',
        '/controller/reference',
        '/controller/parameter_estimates',
    ):
        published[t] = int(m.group(1))
    # and the commands answering no state (a stop command at the end, after the stall), and
    # the last command published again for a state the sim resent (commands_resent)
    published['/effort_commands'] += counts['no_state']
    r = re.search(r'(\d+) commands resent', ctrl.log())
    assert r, ctrl.log()[-2000:]
    published['/effort_commands'] += int(r.group(1))
    lost_any = 0
    for t, n in published.items():
        assert losses[t]['recorded'] == counts[t], (t, losses[t], counts[t])
        assert losses[t]['lost'] == n - counts[t], (t, losses[t], n, counts[t])
        lost_any += losses[t]['lost']
    assert lost_any > 0, 'a 0.8 s stall at 1 kHz must overflow 100-deep queues'
    assert 'samples lost' in rec.log()
    a = analyze_bag(str(bag))
    assert a.notes[0].startswith('THE RECORDER LOST'), a.notes


def test_a_sigkilled_recording_keeps_its_loss_count_and_recover_clears_ready(tmp_path):
    """Realtime, the recorder's queues overflow in a stall, then the recorder is SIGKILLed:
    the loss it counted is in the file's own rosbag2 record (metadata.yaml is deleted here:
    a snapshot may be older or cut), so ``--recover`` restores it; the stale ``.ready``
    marker goes with the recovery."""
    import subprocess
    import sys
    import yaml
    from ros_fixtures import ROOT, ros_env

    bag = tmp_path / 'bag'
    cfg = write_params(
        tmp_path / 'p.yaml',
        sim={'mode': 'realtime', 'duration': 8.0},
        recorder={'output': str(bag), 'qos_depth': 100},
    )
    rec = NodeProcess(REC, tmp_path / 'rec.log', cfg)
    ctrl = sim = None
    try:
        assert rec.wait_log('recorder ready', 30), rec.log()
        ctrl = NodeProcess(CTRL, tmp_path / 'ctrl.log', cfg)
        assert ctrl.wait_log('controller ready', 60), ctrl.log()
        assert rec.wait_log('parameters of controller', 30), rec.log()
        sim = NodeProcess(SIM, tmp_path / 'sim.log', cfg)
        assert sim.wait_log('starting', 60), sim.log()
        time.sleep(0.5)
        rec.proc.send_signal(signal.SIGSTOP)
        try:
            time.sleep(0.8)
        finally:
            rec.proc.send_signal(signal.SIGCONT)
        assert rec.wait_log('samples lost before this one', 20), rec.log()[-3000:]
        time.sleep(2.5)  # the recorder saves a new loss within a second
        rec.proc.send_signal(signal.SIGKILL)
        rec.proc.wait(10)
    finally:
        for p in (sim, ctrl, rec):
            if p is not None:
                p.stop()
    assert (bag / '.ready').exists()
    (bag / 'metadata.yaml').unlink()
    proc = subprocess.run(
        [sys.executable, '-m', REC, '--recover', str(bag)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env=ros_env(),
    )
    assert proc.returncode == 0, proc.stderr
    assert not (bag / '.ready').exists()
    with open(bag / 'metadata.yaml') as f:
        md = yaml.safe_load(f)['rosbag2_bagfile_information']
    losses = yaml.safe_load(md['custom_data']['recorder_losses'])
    lost = sum(v['lost'] for v in losses.values())
    assert lost > 0, losses
    assert f'{lost} samples lost while recording' in proc.stdout, proc.stdout
    # each count at least what the log said before the kill
    for topic, n in re.findall(
        r'(/[\w/]+): \d+ samples lost before this one \(sequence '
        r'\d+\.\.\d+\); (\d+) lost so far',
        rec.log(),
    ):
        assert losses[topic]['lost'] >= int(n), (topic, n, losses)


def test_recover_refuses_a_recording_in_progress(tmp_path):
    import subprocess
    import sys
    from ros_fixtures import ROOT, ros_env

    bag = tmp_path / 'live'
    bag.mkdir()
    (bag / '.ready').write_text(f'{os.getpid()}\n')  # this very process: alive
    # (the recover process itself is not it: refused without touching the folder)
    proc = subprocess.run(
        [sys.executable, '-m', REC, '--recover', str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env=ros_env(),
    )
    assert proc.returncode == 1 and 'is still recording' in proc.stderr, proc.stderr
    assert (bag / '.ready').exists()
