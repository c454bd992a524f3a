"""analyze_bag: metrics of small synthetic bags against hand-computed values, missing topics,
corrupted/truncated bags, in-order command pairing, gain changes from /parameter_events, and
agreement with the offline ground truth (simulate + metrics)."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from robot_hinf_control.analysis import bag_runs as A
from robot_hinf_control.analysis.topics import BagError
from robot_hinf_control.analysis.pairing import _pair_commands
from robot_hinf_control.analysis.evaluate import convergence_time, parse_window
from robot_hinf_control.analysis.metrics import cumulative_held, cumulative_trapezoid, format_summary
from robot_hinf_control.analysis.tables import format_table
from robot_hinf_control.bag import BagWriter, cdr
from robot_hinf_control.bag.schema import full_text
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate
from robot_hinf_control.control.storage import storage_series

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LINK = ['joint1', 'joint2']
RIGID = ['a1', 'a2', 'a3', 'a4', 'a5']


def analyze_cli(*args):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.cli.analyze_bag', *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env=env,
    )


def encoder(type_name):
    from mcap_ros2._dynamic import serialize_dynamic

    return serialize_dynamic(type_name, full_text(type_name))[type_name]


def pvalue(v):
    """rcl_interfaces/ParameterValue dict for a double, double array or string."""
    d = {
        'type': 0,
        'bool_value': False,
        'integer_value': 0,
        'double_value': 0.0,
        'string_value': '',
        'byte_array_value': [],
        'bool_array_value': [],
        'integer_array_value': [],
        'double_array_value': [],
        'string_array_value': [],
    }
    if isinstance(v, str):
        d.update(type=4, string_value=v)
    elif isinstance(v, (list, tuple)):
        d.update(type=8, double_array_value=[float(x) for x in v])
    else:
        d.update(type=3, double_value=float(v))
    return d


def parameter_event(stamp_ns, changes, node='/controller'):
    sec, nsec = divmod(int(stamp_ns), 10**9)
    return encoder('rcl_interfaces/msg/ParameterEvent')(
        {
            'stamp': {'sec': sec, 'nanosec': nsec},
            'node': node,
            'new_parameters': [],
            'changed_parameters': [{'name': k, 'value': pvalue(v)} for k, v in changes.items()],
            'deleted_parameters': [],
        }
    )


def diagnostic_array(stamp_ns, statuses):
    sec, nsec = divmod(int(stamp_ns), 10**9)
    return encoder('diagnostic_msgs/msg/DiagnosticArray')(
        {
            'header': {'stamp': {'sec': sec, 'nanosec': nsec}, 'frame_id': ''},
            'status': [
                {
                    'level': 0,
                    'name': name,
                    'message': 'ok',
                    'hardware_id': 'sim',
                    'values': [{'key': k, 'value': str(v)} for k, v in kv.items()],
                }
                for name, kv in statuses
            ],
        }
    )


def params_text(d):
    return yaml.safe_dump(d, default_flow_style=None)


# ------------------------------------------------------------------ a hand-computed bag
# 5 samples, 100 ms apart (10 Hz): every number below is computed by hand.
T_NS = np.arange(5, dtype=np.int64) * 100_000_000
E1 = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.1, 0.0], [0.0, 0.0]])
E2 = np.zeros((5, 2))
U = np.array([[1.0, -2.0], [3.0, 2.0], [-1.0, 2.0], [1.0, -2.0], [1.0, 2.0]])
W = np.tile([1.0, 0.0], (5, 1))
TRUE = np.array([10.0, 2.5, 5 / 3, 98.1, 24.525])
# estimate error |thhat - theta| = 4, 2, 0.8, 0.2, 0.08 (x the unit vector along a4)
EST_ERR = np.array([4.0, 2.0, 0.8, 0.2, 0.08])


def write_hand_bag(folder, skip=(), controller=None, diagnostics=True):
    bw = BagWriter(folder)
    law = controller or {'law': 'pd', 'kp': [40.5], 'kd': [27.0]}
    ref = np.zeros((5, 2))
    q = ref + E1
    if 'joint_states' not in skip:
        applied = np.vstack([np.zeros((1, 2)), U[:-1]])
        bw.write_joint_states('/joint_states', T_NS, LINK, q, E2, applied)
    if 'effort_commands' not in skip:
        bw.write_float64_multiarrays('/effort_commands', T_NS, U)
    if 'disturbance' not in skip:
        bw.write_joint_states('/disturbance', T_NS, LINK, None, None, W)
    if 'tracking_error' not in skip:
        bw.write_joint_states('/controller/tracking_error', T_NS, LINK, E1, E2)
    if 'reference' not in skip:
        bw.write_joint_states('/controller/reference', T_NS, LINK, ref, ref, ref)
    if 'estimates' not in skip:
        th = np.tile(TRUE, (5, 1))
        th[:, 3] += EST_ERR
        bw.write_joint_states('/controller/parameter_estimates', T_NS, RIGID, th)
    if 'true' not in skip:
        bw.add_topic('/sim/true_parameters', 'sensor_msgs/msg/JointState', qos='transient_local', depth=1)
        bw.write_raw('/sim/true_parameters', cdr.encode_joint_state(0, RIGID, TRUE, [], []), 0)
    if diagnostics:
        bw.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        # the nodes' key-values: rejected_total and one counter per kind (not double counted)
        for k, (a, b) in enumerate([(0, 1), (2, 3)]):
            bw.write_raw(
                '/diagnostics',
                diagnostic_array(
                    T_NS[2 * k],
                    [
                        (
                            '/controller',
                            {
                                'rejected_total': a,
                                'rejected_nan': a,
                                'rate_hz': 9.9 + k,
                                'compute_time_mean_us': 10.0 * (k + 1),
                                'compute_time_max_us': 30.0 * (k + 1),
                            },
                        ),
                        (
                            '/sim',
                            {
                                'rejected_total': b,
                                'rejected_size': 1,
                                'rejected_nan': b - 1,
                                'rate_hz': 10.0,
                                'target_rate_hz': 10.0,
                                'missed_periods': k,
                            },
                        ),
                    ],
                ),
                int(T_NS[2 * k]) + 1,
            )
    bw.close(
        {
            'sim_parameters': params_text({'model': 'rigid_2link', 'rate_hz': 10.0}),
            'controller_parameters': params_text(law),
        }
    )
    return folder


def test_hand_computed_metrics(tmp_path):
    a = A.analyze_bag(write_hand_bag(tmp_path / 'hand'))
    m = a.metrics
    assert a.samples == 5 and m.duration == pytest.approx(0.4)
    assert m.e1_rms[0] == pytest.approx(math.sqrt(0.06 / 5)) and m.e1_rms[1] == 0.0
    assert m.e1_max == pytest.approx([0.2, 0.0])
    # default window = last half = [0.2, 0.4] s: samples 0.2, 0.1, 0.0
    assert m.window == pytest.approx((0.2, 0.4))
    assert m.e1_rms_window[0] == pytest.approx(math.sqrt(0.05 / 3))
    assert m.e1_norm_max_window == pytest.approx(0.2)
    assert m.effort_rms == pytest.approx([math.sqrt(13 / 5), 2.0])
    assert m.effort_peak == pytest.approx([3.0, 2.0])
    # int|z|^2 by the trapezoid rule = 0.1 (0.01 + 0.04 + 0.01) = 0.006; int|w|^2 held = 0.4
    assert m.int_z2 == pytest.approx(0.006)
    assert m.int_w2 == pytest.approx(0.4)
    assert m.l2_ratio == pytest.approx(math.sqrt(0.006 / 0.4))
    assert m.residual_max is None and 'storage' in a.residual_note  # PD: no V
    e = a.estimates
    assert e['error_initial'] == pytest.approx(4.0) and e['error_final'] == pytest.approx(0.08)
    assert e['error_final_rel'] == pytest.approx(0.02)
    assert e['convergence_time'] == pytest.approx(0.3)  # <= 0.4 = 10 % from t = 0.3 s on
    assert a.rejected_inputs == 2 + 3 and a.rejected_by_source == {'controller': 2, 'sim': 3}
    assert a.rate['rate_stamps_hz'] == pytest.approx(10.0)
    assert a.rate['rate_diagnostics_hz'] == pytest.approx({'controller': 10.9, 'sim': 10.0})
    d = a.rate['diagnostics']
    assert d['controller']['compute_time_mean_us'] == pytest.approx(15.0)
    assert d['controller']['compute_time_max_us'] == pytest.approx(60.0)
    assert d['sim']['missed_periods'] == 1 and d['sim']['rejected'] == {'rejected_size': 1, 'rejected_nan': 2}
    assert a.rate['stamp_gaps'] == 0


def test_window_option(tmp_path):
    a = A.analyze_bag(write_hand_bag(tmp_path / 'hand'), window=parse_window('0.1:0.2'))
    assert a.metrics.e1_rms_window[0] == pytest.approx(math.sqrt((0.01 + 0.04) / 2))
    assert parse_window('5:') == (5.0, None) and parse_window(':3') == (None, 3.0)
    with pytest.raises(ValueError):
        parse_window('3:1')
    with pytest.raises(BagError, match='window'):
        A.analyze_bag(tmp_path / 'hand', window=(10.0, 20.0))


def test_convergence_time_definition():
    t = np.arange(6.0)
    assert convergence_time(t, [1, 0.5, 0.05, 0.2, 0.05, 0.01]) == 4.0  # re-entry counts
    assert convergence_time(t, [1, 0.5, 0.05, 0.05, 0.05, 0.2]) is None  # leaves at the end
    assert convergence_time(t, [0, 0, 0, 0, 0, 0]) == 0.0


def test_cli_single_bag_table_and_json(tmp_path):
    bag = write_hand_bag(tmp_path / 'hand')
    js = tmp_path / 'm.json'
    proc = analyze_cli(str(bag), '--json', str(js), '--plots', str(tmp_path / 'figs'))
    assert proc.returncode == 0, proc.stderr
    assert len([f for f in os.listdir(tmp_path / 'figs') if f.endswith('.png')]) == 6
    out = proc.stdout
    assert 'L2 ratio ||z||/||w||' in out and 'rejected inputs' in out
    assert 'summary hand' in out and 'dissipation residual' in out  # format_summary lines
    doc = json.loads(js.read_text())
    m = doc['bags']['hand']['metrics']
    assert m['l2_ratio'] == pytest.approx(math.sqrt(0.015))
    assert doc['bags']['hand']['rejected_inputs'] == 5


def test_missing_topics_reported_not_a_crash(tmp_path):
    bag = write_hand_bag(
        tmp_path / 'partial',
        skip=('effort_commands', 'disturbance', 'estimates', 'true', 'tracking_error'),
        controller={'law': 'adaptive_hinf'},
        diagnostics=False,
    )
    a = A.analyze_bag(bag)
    text = ' | '.join(a.notes)
    assert 'controller/tracking_error missing' in text and 'disturbance missing' in text
    assert 'parameter_estimates is not recorded' in text
    assert a.metrics.e1_max[0] == pytest.approx(0.2)  # from joint_states - reference
    assert a.metrics.effort_peak == pytest.approx([3.0, 2.0])  # from the applied efforts
    assert a.metrics.residual_max is None and a.residual_note
    proc = analyze_cli(str(bag))
    assert proc.returncode == 0, proc.stderr
    assert 'missing' in proc.stdout and 'Traceback' not in proc.stderr


def test_bag_without_states_is_a_named_error(tmp_path):
    bag = write_hand_bag(tmp_path / 'nostates', skip=('joint_states', 'tracking_error'))
    good = write_hand_bag(tmp_path / 'good')
    proc = analyze_cli(str(bag), str(good))
    assert proc.returncode == 1
    assert str(bag) in proc.stderr and 'Traceback' not in proc.stderr
    assert 'good' in proc.stdout  # the other bag is still analysed


def test_corrupted_and_truncated_bags(tmp_path):
    src = write_hand_bag(tmp_path / 'src')
    mcap = next(p for p in os.listdir(src) if p.endswith('.mcap'))
    data = (src / mcap).read_bytes()
    cases = {}
    for name, payload in [
        ('truncated', data[: len(data) * 2 // 3]),
        ('garbage', b'this is not an mcap file at all' * 10),
        ('flipped', data[:200] + bytes(b ^ 0xFF for b in data[200:400]) + data[400:]),
    ]:
        folder = tmp_path / name
        folder.mkdir()
        (folder / mcap).write_bytes(payload)
        (folder / 'metadata.yaml').write_bytes((src / 'metadata.yaml').read_bytes())
        cases[name] = folder
    for name, folder in cases.items():
        proc = analyze_cli(str(folder))
        assert proc.returncode != 0, name
        assert str(folder) in proc.stderr, (name, proc.stderr)
        assert 'Traceback' not in proc.stderr, (name, proc.stderr)
    # a truncated bag can still be analysed on request: its complete part
    proc = analyze_cli(str(cases['truncated']), '--allow-truncated')
    assert 'Traceback' not in proc.stderr


def test_commands_paired_in_order_with_late_start(tmp_path):
    """A recorder that missed the first 3 commands: the shift is found from applied efforts."""
    plant, law = make_plant({}), make_law({})
    res = simulate(plant, law, 0.5)
    bw = BagWriter(tmp_path / 'late')
    applied = np.vstack([np.zeros((1, 2)), res.u[:-1]])
    bw.write_joint_states('/joint_states', res.t_ns, LINK, res.x[:, :2], res.x[:, 2:], applied)
    bw.write_float64_multiarrays('/effort_commands', res.t_ns[3:], res.u[3:])
    bw.write_joint_states('/controller/tracking_error', res.t_ns, LINK, res.e1, res.e2)
    bw.close({'controller_parameters': params_text({'law': 'adaptive_hinf'})})
    run = A.run_from_bag(tmp_path / 'late')
    assert any('shift of +3' in n for n in run.notes), run.notes
    np.testing.assert_array_equal(run.u[3:], res.u[3:])


def test_commands_lost_mid_run_do_not_shift_the_rest(tmp_path):
    """The recorder lost 40 commands in the middle (seen in a lockstep graph run)."""
    plant, law = make_plant({}), make_law({})
    res = simulate(plant, law, 0.5)
    keep = np.r_[0:100, 140 : res.t_ns.size]
    applied = np.vstack([np.zeros((1, 2)), res.u[:-1]])
    bw = BagWriter(tmp_path / 'lost')
    bw.write_joint_states('/joint_states', res.t_ns, LINK, res.x[:, :2], res.x[:, 2:], applied)
    bw.write_float64_multiarrays('/effort_commands', res.t_ns[keep], res.u[keep])
    bw.write_joint_states('/controller/tracking_error', res.t_ns, LINK, res.e1, res.e2)
    bw.close({'controller_parameters': params_text({'law': 'adaptive_hinf'})})
    run = A.run_from_bag(tmp_path / 'lost')
    assert any(
        '0 commands without a recorded state, 40 states without a recorded command' in n for n in run.notes
    ), run.notes
    np.testing.assert_array_equal(run.u[keep], res.u[keep])
    # the 40 lost ones are filled from the applied efforts of the next state (= u_k)
    np.testing.assert_array_equal(run.u[100:140], res.u[100:140])


def _sampled_with_gain_change(plant, law1, law2, duration, t_switch):
    """The sampled-data loop of simulate.py, switching law1 -> law2 at t_switch."""
    n = int(round(duration * plant.rate_hz)) + 1
    t_ns = np.arange(n, dtype=np.int64) * plant.period_ns
    t = t_ns * 1e-9
    refs = law1.trajectory.eval_many(t)
    ws = plant.disturbance.eval_many(t)
    x = plant.initial_state()
    th = law1.thhat0.copy()
    X, U, TH = np.empty((n, 4)), np.empty((n, 2)), np.empty((n, 5))
    k_switch = int(round(t_switch * plant.rate_hz))
    for k in range(n):
        law = law1 if k < k_switch else law2
        X[k], TH[k] = x, th
        u, thdot = law.evaluate(x, refs[k], th)
        U[k] = u
        if k < n - 1:
            plant.step(x, u, ws[k])
            th = th + plant.dt * thdot
    return t_ns, X, U, TH, refs, ws, k_switch


def test_gain_change_restarts_the_residual(tmp_path):
    plant = make_plant({})
    p1 = {'law': 'adaptive_hinf', 'gamma': 0.1, 'adaptation_gain': [200.0]}
    change = {'gamma': 0.3, 'adaptation_gain': [100.0]}
    law1 = make_law(p1)
    law2 = law1.with_changes(change)
    t_ns, X, U, TH, refs, ws, ks = _sampled_with_gain_change(plant, law1, law2, 2.5, 1.5)
    e1, e2 = X[:, :2] - refs[:, 0], X[:, 2:] - refs[:, 1]
    bw = BagWriter(tmp_path / 'change')
    bw.write_joint_states(
        '/joint_states', t_ns, LINK, X[:, :2], X[:, 2:], np.vstack([np.zeros((1, 2)), U[:-1]])
    )
    bw.write_float64_multiarrays('/effort_commands', t_ns, U)
    bw.write_joint_states('/disturbance', t_ns, LINK, None, None, ws)
    bw.write_joint_states('/controller/parameter_estimates', t_ns, RIGID, TH)
    bw.write_joint_states('/controller/tracking_error', t_ns, LINK, e1, e2)
    bw.add_topic('/sim/true_parameters', 'sensor_msgs/msg/JointState', qos='transient_local', depth=1)
    bw.write_raw('/sim/true_parameters', cdr.encode_joint_state(0, RIGID, plant.p, [], []), 0)
    bw.add_topic('/parameter_events', 'rcl_interfaces/msg/ParameterEvent')
    ev_log = int(t_ns[ks]) - 500_000  # published between states ks-1 and ks
    bw.write_raw('/parameter_events', parameter_event(ev_log, change), ev_log)
    bw.write_raw('/parameter_events', parameter_event(ev_log, {'gamma': 5.0}, node='/other'), ev_log + 1)
    late = int(t_ns[ks + 500])  # not a gain: same law, no restart
    bw.write_raw('/parameter_events', parameter_event(late, {'state_timeout': 2.0}), late)
    bw.close({'controller_parameters': params_text(p1)})
    a = A.analyze_bag(tmp_path / 'change')
    assert [s['t_start'] for s in a.segments] == pytest.approx([0.0, 1.5])
    assert a.segments[1]['gamma'] == 0.3
    # ground truth: residual of each segment with its own law, gamma and start
    iz = cumulative_trapezoid(np.sum(e1**2 + e2**2, axis=1), t_ns * 1e-9)
    iw = cumulative_held(np.sum(ws**2, axis=1), t_ns * 1e-9)
    v2 = storage_series(law2, X[ks:], refs[ks:], TH[ks:], plant.p)
    r2 = v2 - v2[0] + iz[ks:] - iz[ks] - 0.09 * (iw[ks:] - iw[ks])
    np.testing.assert_allclose(a.metrics.residual[ks:], r2, rtol=1e-12, atol=1e-12)
    assert a.residual_ok and a.metrics.residual_max <= a.residual_tolerance
    assert 'gain changes (restarts)' in format_table([a])


def test_bag_agrees_with_offline_ground_truth(tmp_path):
    """Offline run -> bag -> analyze_bag gives the numbers of metrics on the SimResult."""
    from robot_hinf_control.simulation import experiment as X
    from robot_hinf_control.analysis.metrics import compute_metrics

    plant, law = make_plant({}), make_law({})
    res = simulate(plant, law, 4.0)
    X.write_bag(str(tmp_path / 'gt'), res, plant, law, plant.params, law.params)
    v = storage_series(law, res.x, res.ref, res.thhat, plant.p)
    truth = compute_metrics(res.t, res.e1, res.e2, res.u, res.w, gamma=law.gamma, v=v)
    a = A.analyze_bag(tmp_path / 'gt')
    for key in ('e1_rms', 'e1_max_window', 'e2_rms', 'effort_rms', 'effort_peak'):
        np.testing.assert_allclose(getattr(a.metrics, key), getattr(truth, key), rtol=1e-12)
    assert a.metrics.l2_ratio == pytest.approx(truth.l2_ratio, rel=1e-12)
    assert a.metrics.residual_max == pytest.approx(truth.residual_max, abs=1e-12)
    assert a.metrics.v0 == pytest.approx(truth.v0, rel=1e-12)
    assert format_summary(a.metrics) == format_summary(truth)
    assert a.notes == []


def test_namespaced_topics_and_mcap_file_path(tmp_path):
    """A graph run under a namespace (/arm/joint_states ...), read from the .mcap file itself."""
    plant, law = make_plant({}), make_law({})
    res = simulate(plant, law, 0.3)
    bw = BagWriter(tmp_path / 'ns')
    applied = np.vstack([np.zeros((1, 2)), res.u[:-1]])
    bw.write_joint_states('/arm/joint_states', res.t_ns, LINK, res.x[:, :2], res.x[:, 2:], applied)
    bw.write_float64_multiarrays('/arm/effort_commands', res.t_ns, res.u)
    bw.write_joint_states('/arm/disturbance', res.t_ns, LINK, None, None, res.w)
    bw.write_joint_states('/arm/controller/tracking_error', res.t_ns, LINK, res.e1, res.e2)
    bw.close({'controller_parameters': params_text({'law': 'adaptive_hinf'})})
    mcap = next(p for p in os.listdir(tmp_path / 'ns') if p.endswith('.mcap'))
    a = A.analyze_bag(tmp_path / 'ns' / mcap)
    assert a.samples == res.t_ns.size
    np.testing.assert_allclose(a.metrics.effort_peak, np.max(np.abs(res.u), axis=0))
    assert not any('joint_states' in n or 'disturbance' in n for n in a.notes), a.notes


def test_late_commands_do_not_break_the_in_order_pairing():
    """Realtime sim: for 30 periods the command came after the tick, so the sim applied the
    previous one (held) and each late command one period later: still paired in order."""
    rng = np.random.default_rng(1)
    n = 3000
    u = rng.normal(size=(n, 2)) * 50
    applied = np.vstack([np.zeros((1, 2)), u[:-1]])
    for k in range(1200, 1230):  # over [t_k, t_k+1) the sim applied u_{k-1}, not u_k
        applied[k + 1] = u[k - 1]
    out, note = _pair_commands(u, applied)
    np.testing.assert_array_equal(out, u)
    assert note == ''
    # and with 25 commands lost in the middle as well
    keep = np.r_[0:2000, 2025:n]
    out, note = _pair_commands(u[keep], applied)
    np.testing.assert_array_equal(out[keep], u[keep])
    assert np.all(np.isnan(out[2000:2025])) and '25 states without' in note


def test_decimated_estimates_residual_at_published_samples(tmp_path):
    """estimate_publish_decimation = 10: V is evaluated only where thhat was published."""
    from robot_hinf_control.simulation import experiment as X

    plant, law = make_plant({}), make_law({})
    res = simulate(plant, law, 2.0)
    X.write_bag(str(tmp_path / 'full'), res, plant, law, plant.params, law.params)
    bw = BagWriter(tmp_path / 'dec')
    applied = np.vstack([np.zeros((1, 2)), res.u[:-1]])
    bw.write_joint_states('/joint_states', res.t_ns, LINK, res.x[:, :2], res.x[:, 2:], applied)
    bw.write_float64_multiarrays('/effort_commands', res.t_ns, res.u)
    bw.write_joint_states('/disturbance', res.t_ns, LINK, None, None, res.w)
    bw.write_joint_states('/controller/parameter_estimates', res.t_ns[::10], RIGID, res.thhat[::10])
    bw.write_joint_states('/controller/tracking_error', res.t_ns, LINK, res.e1, res.e2)
    bw.add_topic('/sim/true_parameters', 'sensor_msgs/msg/JointState', qos='transient_local', depth=1)
    bw.write_raw('/sim/true_parameters', cdr.encode_joint_state(0, RIGID, plant.p, [], []), 0)
    bw.close({'controller_parameters': params_text({'law': 'adaptive_hinf'})})
    full, dec = A.analyze_bag(tmp_path / 'full'), A.analyze_bag(tmp_path / 'dec')
    r = dec.metrics.residual
    assert np.all(np.isfinite(r[::10])) and np.all(np.isnan(r[1::10]))
    np.testing.assert_allclose(r[::10], full.metrics.residual[::10], rtol=1e-12, atol=1e-12)
    assert any('decimated' in n for n in dec.notes)
    assert dec.residual_ok
