"""analyze_bag on bags it did not write: remapped topics, a ros2_control /joint_states with
extra joints, a sim restart mid-recording, ``--json -``, and a metadata.yaml whose custom_data
disagrees with the in-file rosbag2 metadata record.

The foreign bags are written with the ``rosbags`` library (``rosbags.rosbag2.Writer``, MCAP
storage, ``rosbags.typesys`` serialization), from the series of a real offline run of the
paper scenario, so every analysis of a foreign bag has a ground truth: the analysis of the
offline run's own bag. analyze_bag runs as a subprocess (the real command line).
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from robot_hinf_control.analysis import topics as A
from robot_hinf_control.analysis.evaluate import _diagnostics_report, _rejected
from robot_hinf_control.analysis.timelines import _timeline_cuts
from robot_hinf_control.analysis.bag_runs import analyze_bag
from robot_hinf_control.bag.reader import read_bag
from robot_hinf_control.simulation.experiment import run_offline

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'paper_rigid.yaml')
BASE_LOG = 1_765_000_000 * 10**9  # wall-clock log times of the foreign recordings
JS = 'sensor_msgs/msg/JointState'
F64 = 'std_msgs/msg/Float64MultiArray'

rosbags = pytest.importorskip('rosbags')
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types


def cli(*args, timeout=180):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.cli.analyze_bag', *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=env,
    )
    assert 'Traceback' not in proc.stdout + proc.stderr, proc.stderr[-3000:]
    return proc


# ------------------------------------------------------------------- ground-truth runs


@pytest.fixture(scope='module')
def offline(tmp_path_factory):
    """Two offline runs of the paper scenario (1.0 s and 0.6 s) and their own analyses."""
    d = tmp_path_factory.mktemp('offline')
    out = {}
    for key, duration in (('long', 1.0), ('short', 0.6)):
        bag = str(d / key)
        run_offline(CONFIG, bag, duration=duration)
        out[key] = {'bag': bag, 'data': read_bag(bag), 'analysis': analyze_bag(bag)}
    return out


# ------------------------------------------------------------------- a rosbags writer


def _time(ns):
    sec, nsec = divmod(int(ns), 10**9)
    return T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)


def joint_state(stamp_ns, names, pos=(), vel=(), eff=()):
    return T[JS](
        header=T['std_msgs/msg/Header'](stamp=_time(stamp_ns), frame_id=''),
        name=list(names),
        position=np.asarray(pos, dtype=np.float64),
        velocity=np.asarray(vel, dtype=np.float64),
        effort=np.asarray(eff, dtype=np.float64),
    )


def command(values):
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    return T[F64](layout=layout, data=np.asarray(values, dtype=np.float64))


def parameter_event(stamp_ns, name, value):
    pv = T['rcl_interfaces/msg/ParameterValue'](
        type=3,
        bool_value=False,
        integer_value=0,
        double_value=float(value),
        string_value='',
        byte_array_value=np.zeros(0, np.uint8),
        bool_array_value=np.zeros(0, bool),
        integer_array_value=np.zeros(0, np.int64),
        double_array_value=np.zeros(0),
        string_array_value=[],
    )
    return T['rcl_interfaces/msg/ParameterEvent'](
        stamp=_time(stamp_ns),
        node='/controller',
        new_parameters=[],
        changed_parameters=[T['rcl_interfaces/msg/Parameter'](name=name, value=pv)],
        deleted_parameters=[],
    )


def write_foreign(folder, messages, custom_data):
    """``messages``: [(topic, type, log_ns, message object)], written in log-time order."""
    w = Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP)
    for k, v in custom_data.items():
        w.set_custom_data(k, v)
    with w:
        conns = {}
        for topic, typ, log, msg in sorted(messages, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=TS)
            w.write(conns[topic], int(log), TS.serialize_cdr(msg, typ))
    return str(folder)


def messages_of(
    run,
    log0,
    *,
    states='/joint_states',
    state_names=None,
    extra=None,
    commands='/effort_commands',
    reference=True,
    tracking_error=True,
    reversed_errors=False,
):
    """The messages of one offline run (``run['data']``, a BagData) as a foreign recorder
    would log them: every topic of the sample at stamp t logged at ``log0 + t`` (+ a few us).
    ``state_names``: joint_states names in another order with ``extra`` joints
    ({name: value}) mixed in."""
    d = run['data']
    js = d['/joint_states']
    t = js.stamps_ns
    msgs = []
    names = state_names or list(js.names)
    col = {n: i for i, n in enumerate(js.names)}
    extra = extra or {}
    for k, stamp in enumerate(t):

        def pick(arr):
            return [arr[k, col[n]] if n in col else extra[n] for n in names]

        msgs.append(
            (
                states,
                JS,
                log0 + stamp,
                joint_state(stamp, names, pick(js.position), pick(js.velocity), pick(js.effort)),
            )
        )
    ds = d['/disturbance']
    for k, stamp in enumerate(ds.stamps_ns):
        msgs.append(
            ('/disturbance', JS, log0 + stamp + 1000, joint_state(stamp, ds.names, (), (), ds.effort[k]))
        )
    ec = d['/effort_commands']
    for k, stamp in enumerate(t):  # one command per state, in order
        msgs.append((commands, F64, log0 + stamp + 3000, command(ec.data[k])))
    es = d['/controller/parameter_estimates']
    for k, stamp in enumerate(es.stamps_ns):
        msgs.append(
            (
                '/controller/parameter_estimates',
                JS,
                log0 + stamp + 2000,
                joint_state(stamp, es.names, es.position[k]),
            )
        )
    if reference:
        rs = d['/controller/reference']
        for k, stamp in enumerate(rs.stamps_ns):
            msgs.append(
                (
                    '/controller/reference',
                    JS,
                    log0 + stamp + 2000,
                    joint_state(stamp, rs.names, rs.position[k], rs.velocity[k], rs.effort[k]),
                )
            )
    if tracking_error:
        te = d['/controller/tracking_error']
        order = [1, 0] if reversed_errors else [0, 1]
        for k, stamp in enumerate(te.stamps_ns):
            msgs.append(
                (
                    '/controller/tracking_error',
                    JS,
                    log0 + stamp + 2000,
                    joint_state(
                        stamp, [te.names[i] for i in order], te.position[k, order], te.velocity[k, order]
                    ),
                )
            )
    tp = d['/sim/true_parameters']
    msgs.append(
        ('/sim/true_parameters', JS, log0 - 1000, joint_state(tp.stamps_ns[0], tp.names, tp.position[0]))
    )
    return msgs


def custom(run):
    c = run['data'].custom_data
    return {'sim_parameters': c['sim_parameters'], 'controller_parameters': c['controller_parameters']}


METRICS = (
    'e1_rms',
    'e1_max',
    'e2_rms',
    'e1_rms_window',
    'effort_rms',
    'effort_peak',
    'l2_ratio',
    'int_z2',
    'int_w2',
    'residual_max',
)


def assert_same_metrics(doc, truth):
    """A JSON report of analyze_bag against the in-process analysis of the offline bag."""
    want = truth.as_dict()
    assert doc['samples'] == want['samples']
    assert doc['label'] == want['label']
    for key in METRICS:
        got, ref = doc['metrics'][key], want['metrics'][key]
        assert got == pytest.approx(ref, rel=1e-9, abs=1e-12), key
    assert doc['estimates']['error_final'] == pytest.approx(want['estimates']['error_final'], rel=1e-12)
    assert doc['residual_ok'] is True


def json_doc(proc):
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


# --------------------------------------------------------------------- 1. renamed topics


def test_remapped_topics_found_by_type_with_a_note(offline, tmp_path):
    """joint_states recorded as /my_states (with a gripper joint), the commands as a
    JointGroupEffortController's /arm_controller/commands, no reference and no tracking error:
    found by type (one unclaimed JointState topic with joint1, joint2: a gripper-only
    JointState topic does not fit), the reference rebuilt, the same numbers as our own bag."""
    run = offline['long']
    msgs = messages_of(
        run,
        BASE_LOG,
        states='/my_states',
        state_names=['gripper_joint', 'joint2', 'joint1'],
        extra={'gripper_joint': 0.01},
        commands='/arm_controller/commands',
        reference=False,
        tracking_error=False,
    )
    msgs += [('/gripper/states', JS, BASE_LOG + 5, joint_state(0, ['gripper_joint'], [0.0], [0.0]))]
    bag = write_foreign(tmp_path / 'remapped', msgs, custom(run))
    doc = json_doc(cli(bag, '--json', '-'))
    (rep,) = doc['bags'].values()
    notes = ' | '.join(rep['notes'])
    assert 'topic joint_states not in the bag by that name: read from /my_states' in notes, notes
    assert 'topic effort_commands not in the bag by that name: read from /arm_controller/commands' in notes, (
        notes
    )
    assert 'reference rebuilt from the controller trajectory parameters' in notes
    assert_same_metrics(rep, run['analysis'])


def test_topic_option_resolves_an_ambiguous_recording(offline, tmp_path):
    run = offline['short']
    msgs = messages_of(run, BASE_LOG, states='/my_states', tracking_error=False)
    # a second JointState topic with joint1 and joint2 (a filtered copy): by type is ambiguous
    msgs += [
        (t, JS, lg + 7, m) for (tp, _, lg, m) in msgs if tp == '/my_states' for t in ('/my_states_filtered',)
    ]
    bag = write_foreign(tmp_path / 'ambiguous', msgs, custom(run))
    proc = cli(bag)
    assert proc.returncode == 1
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and 'choose one with --topic joint_states=BAGTOPIC' in err[0], proc.stderr
    assert '/my_states, /my_states_filtered' in err[0]
    doc = json_doc(cli(bag, '--topic', 'joint_states=/my_states', '--json', '-'))
    (rep,) = doc['bags'].values()
    assert 'topic joint_states read from /my_states (--topic)' in rep['notes']
    assert_same_metrics(rep, run['analysis'])
    # a topic that is not there, or of another type, is an error naming it; a bad NAME is usage
    proc = cli(bag, '--topic', 'joint_states=/nope')
    assert proc.returncode == 1 and '--topic joint_states=/nope: no such topic' in proc.stderr
    assert '/my_states' in proc.stderr  # the candidates are listed
    proc = cli(bag, '--topic', 'joint_states=/effort_commands')
    assert proc.returncode == 1 and 'is std_msgs/msg/Float64MultiArray, not ' in proc.stderr
    proc = cli(bag, '--topic', 'states=/my_states')
    assert proc.returncode == 2 and '--topic expects NAME=BAGTOPIC' in proc.stderr


# ------------------------------------------------------------- 2. ros2_control extras


def test_ros2_control_joint_states_with_extra_joints_in_another_order(offline, tmp_path):
    run = offline['long']
    msgs = messages_of(
        run,
        BASE_LOG,
        state_names=['joint2', 'gripper_joint', 'joint1'],
        extra={'gripper_joint': -0.02},
        commands='/forward_effort_controller/commands',
        reversed_errors=True,
    )
    bag = write_foreign(tmp_path / 'ros2_control', msgs, custom(run))
    doc = json_doc(cli(bag, '--json', '-'))
    (rep,) = doc['bags'].values()
    assert 'joint_states lacks some joints/fields of the state' not in rep['notes']
    assert not any(n.startswith('topic joint_states') for n in rep['notes']), rep['notes']
    assert rep['model'] == 'rigid_2link'
    assert_same_metrics(rep, run['analysis'])


# ------------------------------------------------------------------ 3. a sim restart


def test_timeline_cuts():
    cuts = _timeline_cuts
    assert cuts([0, 1, 2, 3, 0, 1, 2]) == [4]  # a restart
    assert cuts([0, 1, 2, 3, 1, 4, 5, 6]) == []  # one stray old stamp
    assert cuts([0, 1, 2, 3, 4, 0]) == []  # a stray at the very end
    assert cuts([5, 6, 7, 0, 1, 2, 0, 1]) == [3, 6]  # two restarts
    assert cuts([0, 1, 2, 2, 3]) == []  # a duplicate is no restart


def test_sim_restart_mid_recording_is_analysed_as_two_runs(offline, tmp_path):
    """Run 1 (1 s), then the sim restarts 2 s later (stamps from 0 again) and runs 0.6 s. A
    live parameter change during run 1 that does not alter the law (state_timeout) carries
    over to run 2. Each run is analysed on its own: the numbers of its own offline bag."""
    first, second = offline['long'], offline['short']
    log2 = BASE_LOG + 3 * 10**9
    msgs = messages_of(first, BASE_LOG) + messages_of(second, log2)
    msgs.append(
        (
            '/parameter_events',
            'rcl_interfaces/msg/ParameterEvent',
            BASE_LOG + 500_000_000,
            parameter_event(BASE_LOG + 500_000_000, 'state_timeout', 0.7),
        )
    )
    bag = write_foreign(tmp_path / 'restart', msgs, custom(first))
    js = tmp_path / 'restart.json'
    proc = cli(bag, '--json', js)
    assert proc.returncode == 0, proc.stderr[-3000:]
    header = proc.stdout.splitlines()[0].split()
    assert header == ['restart#1', 'restart#2'], proc.stdout[:500]
    doc = json.loads(js.read_text())
    assert list(doc['bags']) == ['restart#1', 'restart#2']
    one, two = doc['bags']['restart#1'], doc['bags']['restart#2']
    assert one['samples'] == 1001 and two['samples'] == 601  # not merged
    assert one['notes'][0] == (
        '/joint_states stamps go back 1 time(s) (a sim restart '
        'mid-recording?): the bag holds 2 runs, analysed separately as '
        '#1..#2; this is #1, stamps 0 to 1 s'
    )
    assert two['notes'][0].endswith('this is #2, stamps 0 to 0.6 s')
    assert not any('duplicate joint_states stamps' in n for n in one['notes'] + two['notes'])
    assert any('change(s) of /parameter_events before it (state_timeout)' in n for n in two['notes']), two[
        'notes'
    ]
    assert_same_metrics(one, first['analysis'])
    assert_same_metrics(two, second['analysis'])
    assert 'note: /joint_states stamps go back' in proc.stdout
    # the library's single-analysis call gives the last run
    assert analyze_bag(bag).samples == 601


# ---------------------------------------------------------------------- 4. --json -


def test_json_stdout_is_json_only(offline, tmp_path):
    run = offline['short']
    bag = write_foreign(tmp_path / 'plain', messages_of(run, BASE_LOG), custom(run))
    proc = cli(bag, '--json', '-', '--plots', tmp_path / 'figs')
    doc = json_doc(proc)  # the whole of stdout parses
    assert set(doc) == {'bags', 'failed'} and doc['failed'] == []
    assert 'L2 ratio ||z||/||w||' in proc.stderr and 'summary plain' in proc.stderr
    assert 'figures:' in proc.stderr
    assert not any(n.startswith('custom_data') for n in doc['bags']['plain']['notes'])
    proc = cli(bag)  # without --json - the table stays on stdout
    assert proc.returncode == 0 and 'L2 ratio ||z||/||w||' in proc.stdout and proc.stderr == ''


# ------------------------------------------------- 5. custom_data sources that disagree


def test_custom_data_disagreement_is_reported(offline, tmp_path):
    run = offline['short']
    bag = write_foreign(tmp_path / 'edited', messages_of(run, BASE_LOG), custom(run))
    assert read_bag(bag).custom_data_conflicts == []  # rosbags wrote both the same
    md_path = os.path.join(bag, 'metadata.yaml')
    with open(md_path) as f:
        md = yaml.safe_load(f)
    info = md['rosbag2_bagfile_information']
    ctrl = yaml.safe_load(info['custom_data']['controller_parameters'])
    assert ctrl['gamma'] == 0.1
    ctrl['gamma'] = 0.3  # someone edited metadata.yaml
    info['custom_data']['controller_parameters'] = yaml.safe_dump(ctrl)
    with open(md_path, 'w') as f:
        yaml.safe_dump(md, f)
    doc = json_doc(cli(bag, '--json', '-'))
    (rep,) = doc['bags'].values()
    notes = [n for n in rep['notes'] if n.startswith('custom_data')]
    assert len(notes) == 1, rep['notes']
    assert notes[0] == (
        "custom_data['controller_parameters'] of metadata.yaml differs from the "
        'in-file rosbag2 metadata record (edited.mcap) (gamma: 0.1 in the record, '
        '0.3 in metadata.yaml): the metadata.yaml value is used'
    ), notes[0]
    assert 'γ=0.3' in rep['label']  # the source named is the one used


# ------------------------------------------- 5. namespaces and foreign publishers (issue 17)


def graph_bag(folder, run, ns='', custom_extra=None, extra_states=(), events=(), statuses=()):
    """The offline run as our recorder in namespace ``ns`` records it (stamped commands,
    custom_data recorder_namespace), plus ``extra_states`` [(log_ns, stamp_ns, pos)] on
    joint_states from another publisher, ``events`` [(log_ns, node, {param: value})] on
    /parameter_events and ``statuses`` [(log_ns, name, {key: value})] on /diagnostics (both
    global topics: every graph of the domain publishes there)."""
    from robot_hinf_control.bag import cdr
    from robot_hinf_control.bag.writer import BagWriter
    from test_analysis import diagnostic_array, parameter_event as ros_parameter_event

    d = run['data']
    bw = BagWriter(str(folder))
    js = d['/joint_states']
    bw.write_joint_states(f'{ns}/joint_states', js.stamps_ns, js.names, js.position, js.velocity, js.effort)
    for lg, stamp, pos in extra_states:
        bw.write_raw(
            f'{ns}/joint_states',
            cdr.encode_joint_state(int(stamp), js.names, pos, [0.0, 0.0], [0.0, 0.0]),
            int(lg),
        )
    c = d['/effort_commands']
    assert c.answered_ns is not None and np.array_equal(c.answered_ns, js.stamps_ns)
    enc = cdr.CommandEncoder(2)
    bw.add_topic(f'{ns}/effort_commands', F64)
    bw.write_batch(
        f'{ns}/effort_commands',
        [enc.encode(s, u) for s, u in zip(c.answered_ns, c.data)],
        c.log_time_ns + 3000,
    )
    for topic in (
        '/disturbance',
        '/controller/parameter_estimates',
        '/controller/reference',
        '/controller/tracking_error',
    ):
        s = d[topic]
        bw.write_joint_states(
            ns + topic,
            s.stamps_ns,
            s.names,
            s.position if s.position.size else None,
            s.velocity if s.velocity.size else None,
            s.effort if s.effort.size else None,
            log_times_ns=s.stamps_ns + 2000,
        )
    tp = d['/sim/true_parameters']
    bw.add_topic(f'{ns}/sim/true_parameters', JS, qos='transient_local', depth=1)
    bw.write_raw(f'{ns}/sim/true_parameters', cdr.encode_joint_state(0, tp.names, tp.position[0], [], []), 0)
    bw.add_topic('/parameter_events', 'rcl_interfaces/msg/ParameterEvent')
    for lg, node, ch in events:
        bw.write_raw('/parameter_events', ros_parameter_event(lg, ch, node=node), int(lg))
    bw.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
    for lg, name, kv in statuses:
        bw.write_raw('/diagnostics', diagnostic_array(lg, [(name, kv)]), int(lg))
    bw.close({**custom(run), **(custom_extra or {})})
    return str(folder)


@pytest.mark.parametrize('ns', ['/arm1', ''])
def test_another_namespace_gain_change_and_diagnostics_are_not_this_runs(offline, tmp_path, ns):
    """Two graphs in one domain: /arm2's gain change, its diverged sim and its rejections
    are on the same global topics, and are not reported against this bag's run."""
    run = offline['long']
    other = '/arm2' if ns else '/arm2'
    ok = {'rate_hz': 1000.0, 'diverged_at_s': float('nan'), 'rejected_total': 0}
    bag = graph_bag(
        tmp_path / 'ns',
        run,
        ns,
        custom_extra={'recorder_namespace': ns or '/'},
        events=[
            (300_000_000, f'{other}/controller', {'gamma': 0.5}),
            (500_000_000, f'{ns}/controller', {'state_timeout': 0.7}),
        ],
        statuses=[(100_000_000 * k, f'{ns}/sim', ok) for k in range(1, 10)]
        + [
            (400_000_000, f'{other}/sim', {'rate_hz': 1000.0, 'diverged_at_s': 0.4}),
            (600_000_000, f'{other}/controller', {'rejected_total': 7}),
        ],
    )
    a = analyze_bag(bag)
    assert a.run.gain_changes == [(500, {'state_timeout': 0.7})]
    assert a.diverged_at is None
    assert set(_diagnostics_report(a.run)) == {'sim'}
    assert _rejected(a.run) == (0, {'sim': 0})
    notes = ' | '.join(a.notes)
    assert f"other graphs' nodes ignored ({other}/controller, {other}/sim)" in notes, notes
    assert_same_metrics(a.as_dict(), run['analysis'])
    # the own gain change, had it been the other graph's, is gone as well
    bag2 = graph_bag(
        tmp_path / 'ns2',
        run,
        ns,
        custom_extra={'recorder_namespace': ns or '/'},
        events=[(300_000_000, f'{other}/controller', {'gamma': 0.5})],
    )
    assert analyze_bag(bag2).run.gain_changes == []


def test_own_nodes_by_namespace_and_a_foreign_recording_by_its_only_candidate():
    assert (
        A.own_node({'/arm1/controller', '/arm2/controller'}, 'controller', '/arm1', True)
        == '/arm1/controller'
    )
    # our recorder's bag: only its namespace, even if the other graph's node is the only one
    assert A.own_node({'/arm2/controller'}, 'controller', '/arm1', True) == '/arm1/controller'
    # a foreign recording (remapped topics): the only node of that name
    assert A.own_node({'/robot/controller'}, 'controller', '', False) == '/robot/controller'
    assert A.own_node({'/a/controller', '/b/controller'}, 'controller', '', False) == '/controller'
    assert A.run_namespace({'recorder_namespace': '/'}, {}) == ('', True)
    assert A.run_namespace({'recorder_namespace': '/arm1'}, {}) == ('/arm1', True)
    assert A.run_namespace({}, {'joint_states': '/arm3/joint_states'}) == ('/arm3', False)


def test_a_second_joint_states_publisher_is_ignored(offline, tmp_path):
    """A probe publishing joint_states during the recording (stamps 0 and 2e6 s, which the
    controller rejected: no command answers them): one run, the offline run's numbers, a
    note; not hundreds of 'runs' nor a divergence at t = 2e6 s."""
    run = offline['long']
    extra = []
    for k in range(5, 1000, 7):
        stamp = 0 if k % 2 else 2_000_000 * 10**9
        extra.append((k * 1_000_000 + 500, stamp, [1e3, -1e3] if k % 3 else [np.nan, 0.0]))
    bag = graph_bag(tmp_path / 'probe', run, custom_extra={'recorder_namespace': '/'}, extra_states=extra)
    doc = json_doc(cli(bag, '--json', '-'))
    (rep,) = doc['bags'].values()
    notes = ' | '.join(rep['notes'])
    assert f'{len(extra)} /joint_states message(s) answered by no command and off the timeline' in notes, (
        notes
    )
    assert rep['samples'] == 1001 and rep.get('diverged_at') is None
    assert not any('go back' in n for n in rep['notes'])
    assert_same_metrics(rep, run['analysis'])
