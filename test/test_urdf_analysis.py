"""analyze_bag and the figures on URDF arms (issue 11): a Franka Panda from its URDF, 7 joints
controlled (fingers locked), and the paper arm's URDF (2 joints).

* offline bag (run_offline) -> ``analyze_bag`` as a subprocess -> the same numbers as
  experiment.score() of that run: per-joint metrics, and the dissipation residual (V with B of
  the controller's URDF recorded with the run and the true standard parameters of
  /sim/true_parameters matched by label) to 1e-9 relative; adaptive_hinf within the
  tolerance, slotine_li reported;
* the estimate report by label against the URDF's true values; the model torque error
  Y(thhat - theta) checked by hand at one sample;
* the figures for n = 7 (one panel per joint, the URDF estimates figure) and for n = 2;
* the bag read back with the independent decoder mcap_ros2 carries the URDF joint names;
* the bag format of the ROS graph: stamped 7-wide commands, skipped states, parameters as the
  recorder reads them from the nodes (robot_description XML, use_sim_time), a urdf_path of
  another machine, an unreadable URDF; and a real lockstep graph == the offline score.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml

from robot_hinf_control.analysis import bag_runs as A
from robot_hinf_control.bag import BagWriter, cdr
from robot_hinf_control.simulation.experiment import load_config, merge, params_yaml, resolved, run_offline
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.model.urdf_model import URDF_DIR

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER = os.path.join(ROOT, 'config', 'paper_rigid.yaml')
J = tuple(f'panda_joint{i}' for i in range(1, 8))
Q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
DURATION = 1.5
N = 1501
PANDA = {'model': 'urdf', 'urdf_path': 'panda.urdf', 'joints': list(J)}
SIM = dict(
    PANDA,
    initial_positions=Q0,
    rate_hz=1000.0,
    mode='lockstep',
    duration=DURATION,
    publish_clock=False,
    **{
        'disturbance.profile': 'sine_bursts',
        'disturbance.t_start': 0.1,
        'disturbance.t_end': 1.2,
        'disturbance.amplitude': [2.0],
        'disturbance.frequency': [20.0],
    },
)
CTRL = dict(
    PANDA,
    law='adaptive_hinf',
    gamma=0.5,
    alpha3=0.5,
    adaptation_gain=[1.0],
    state_timeout=5.0,
    **{'trajectory.type': 'sine', 'trajectory.offset': Q0, 'trajectory.amplitude': [0.05]},
)
PAPER_URDF = {'model': 'urdf', 'urdf_path': 'paper_2link.urdf'}
REL = 1e-9


def write_config(path, sim=SIM, ctrl=CTRL):
    body = {
        '/**/sim': {'ros__parameters': dict(sim)},
        '/**/controller': {'ros__parameters': dict(ctrl)},
        '/**/recorder': {'ros__parameters': {}},
    }
    with open(path, 'w') as f:
        f.write(yaml.dump(body, Dumper=_NoAliases))  # rcl refuses YAML aliases
    return str(path)


class _NoAliases(yaml.SafeDumper):
    def ignore_aliases(self, data):
        return True


def cli(*args):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.cli.analyze_bag', *map(str, args)],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
        env=env,
    )
    assert 'Traceback' not in proc.stdout + proc.stderr, proc.stderr
    return proc


def offline(config, folder, overrides=None, duration=None):
    """run_offline's bag with its score (metrics), SimResult, Plant and Law."""
    _, metrics, res = run_offline(config, str(folder), duration=duration, overrides=overrides)
    sim_p, ctrl_p = resolved(merge(load_config(config), overrides), duration)
    return {
        'bag': str(folder),
        'metrics': metrics,
        'res': res,
        'plant': make_plant(sim_p),
        'law': make_law(ctrl_p),
        'sim_p': sim_p,
    }


def close(a, b, scale):
    """|a - b| <= 1e-9 relative (to |b|, or to ``scale`` where b is 0: R(0) = 0)."""
    return abs(a - b) <= REL * max(abs(b), scale)


@pytest.fixture(scope='module')
def panda(tmp_path_factory):
    d = tmp_path_factory.mktemp('panda')
    cfg = write_config(d / 'panda.yaml')
    runs = {
        law: offline(cfg, d / law, {'controller': {'law': law}}) for law in ('adaptive_hinf', 'slotine_li')
    }
    proc = cli(
        runs['adaptive_hinf']['bag'], runs['slotine_li']['bag'], '--json', '-', '--plots', d / 'figures'
    )
    assert proc.returncode == 0, proc.stderr
    return {
        'dir': d,
        'config': cfg,
        'runs': runs,
        'json': json.loads(proc.stdout),
        'text': proc.stderr,
        'figures': d / 'figures',
    }


def test_offline_run_is_seven_joints(panda):
    for r in panda['runs'].values():
        res, law = r['res'], r['law']
        assert res.t_ns.size == N and not res.extra
        assert res.x.shape == (N, 14) and res.u.shape == (N, 7)
        assert law.joint_names == J and len(law.model_labels) == 70


@pytest.mark.parametrize('law', ['adaptive_hinf', 'slotine_li'])
def test_cli_numbers_equal_score(panda, law):
    """The analysis of the bag == experiment.score() of the run (1e-9 relative): per-joint
    metrics and the dissipation residual from the controller's URDF and the recorded truth."""
    r = panda['runs'][law]
    m = r['metrics']
    doc = panda['json']['bags'][law]
    got = doc['metrics']
    assert doc['model'] == 'urdf' and doc['robot'] == 'panda' and doc['joints'] == list(J)
    assert doc['samples'] == N and doc['residual_note'] == ''
    for key in (
        'e1_rms',
        'e1_max',
        'e1_rms_window',
        'e1_max_window',
        'e2_rms',
        'e2_max',
        'effort_rms',
        'effort_peak',
    ):
        assert len(got[key]) == 7, key
        for g, s in zip(got[key], getattr(m, key)):
            assert close(g, s, 0.0), (key, g, s)
    for key in (
        'e1_norm_rms_window',
        'e1_norm_max_window',
        'l2_ratio',
        'int_z2',
        'int_w2',
        'v0',
        'residual_final',
    ):
        assert close(got[key], getattr(m, key), 0.0), (key, got[key], getattr(m, key))
    assert close(got['residual_max'], m.residual_max, m.v0), (got['residual_max'], m.residual_max)
    # per joint, keyed by the URDF's names
    pj = doc['per_joint']
    assert list(pj) == list(J)
    assert pj['panda_joint4']['e1_rms'] == got['e1_rms'][3]
    assert pj['panda_joint7']['effort_peak'] == got['effort_peak'][6]
    assert m.int_w2 > 0.5  # the disturbance acts within the run


def test_residual_series_equals_score_in_process(panda):
    """The whole R(t), not only its maximum."""
    from robot_hinf_control.analysis.metrics import dissipation_residual
    from robot_hinf_control.control.storage import storage_series

    r = panda['runs']['adaptive_hinf']
    a = A.analyze_bag(r['bag'])
    res, law, plant = r['res'], r['law'], r['plant']
    v = storage_series(law, res.x, res.ref, res.thhat, plant.true_for(law.model_labels))
    m = r['metrics']
    ref = dissipation_residual(v, a.iz, a.iw, law.gamma)
    np.testing.assert_allclose(a.metrics.residual, ref, rtol=0, atol=REL * m.v0)
    np.testing.assert_allclose(a.metrics.residual, m.residual, rtol=0, atol=REL * m.v0)


def test_adaptive_hinf_residual_within_tolerance_slotine_li_reported(panda):
    ah = panda['json']['bags']['adaptive_hinf']
    sl = panda['json']['bags']['slotine_li']
    tol = ah['residual_tolerance']
    assert tol == pytest.approx(1e-3 * max(ah['metrics']['v0'], 1.0))
    assert ah['residual_ok'] is True and ah['metrics']['residual_max'] <= tol
    # Slotine-Li has no H-inf term: its residual is scored with the same V and reported
    assert sl['metrics']['residual_max'] is not None and np.isfinite(sl['metrics']['residual_max'])
    assert sl['metrics']['residual_max'] > ah['metrics']['residual_max']
    text = panda['text']
    assert 'urdf panda (7 joints)' in text and 'panda_joint1..7' in text
    assert 'e1 rms all [rad] (per joint, order of joints)' in text
    assert 'VIOLATED' in text.split('residual max R(t)')[1].split('\n')[0]  # slotine_li's


def test_estimate_report_by_label(panda):
    r = panda['runs']['adaptive_hinf']
    est = panda['json']['bags']['adaptive_hinf']['estimates']
    labels, values = r['plant'].true_parameters()
    truth = dict(zip(labels, values))
    assert est['labels_compared'] == 70
    assert list(est['true']) == list(r['law'].model_labels)
    for lab, v in est['true'].items():
        assert v == truth[lab]
    np.testing.assert_array_equal([est['final'][lab] for lab in r['law'].labels], r['res'].thhat[-1])
    # per body (the link of the label), and the mass ratios thhat_m / m at the end
    assert sorted(est['groups']) == [f'panda_link{i}' for i in range(1, 8)]
    assert all(g['n'] == 10 for g in est['groups'].values())
    assert sorted(est['mass_ratio_final']) == sorted(est['groups'])
    for body, ratio in est['mass_ratio_final'].items():
        assert ratio == est['final'][body + '.m'] / truth[body + '.m']
    te = est['model_torque_error']
    assert len(te['rms']) == len(te['rms_window']) == 7
    assert te['norm_initial'] > 1.0  # estimates start at theta/2: gravity misses ~half


def test_model_torque_error_by_hand(panda):
    """e_tau(t_k) = Y(q, q', s, s')(thhat_k - theta) with the URDF model built here."""
    from robot_hinf_control.model.urdf_model import UrdfModel

    r = panda['runs']['adaptive_hinf']
    a = A.analyze_bag(r['bag'])
    with open(os.path.join(URDF_DIR, 'panda.urdf')) as f:
        rb = UrdfModel(f.read(), J)
    theta = r['plant'].true_for(rb.labels)
    res = r['res']
    for k in (0, 700, N - 1):
        q, qd = res.x[k, :7], res.x[k, 7:]
        e1, e2 = q - res.ref[k, 0], qd - res.ref[k, 1]
        a2 = r['law'].alpha2
        s, sd = res.ref[k, 1] - a2 * e1, res.ref[k, 2] - a2 * e2
        want = rb.regressor(q, qd, s, sd) @ (res.thhat[k] - theta)
        np.testing.assert_allclose(a.torque_error_series[k], want, rtol=1e-12, atol=1e-12)


def _check_png(path, min_bytes=15_000, min_height=300):
    from matplotlib.image import imread

    assert os.path.isfile(path), path
    assert os.path.getsize(path) > min_bytes, (path, os.path.getsize(path))
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > min_height and img.shape[1] > 500
    rgb = img[..., :3]
    assert np.mean(np.any(rgb < 0.95, axis=2)) > 0.02, path
    c = (rgb * 255).astype(np.uint32).reshape(-1, 3)
    assert np.unique((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).size > 50  # distinct colours
    return img


def test_figures_for_seven_joints(panda):
    from robot_hinf_control.analysis import figures as F

    d = panda['figures']
    assert sorted(os.listdir(d)) == sorted(F.FIGURE_FILES)
    for name in F.FIGURE_FILES:
        # the per-joint figures are grids of 7 joint panels + the norm: taller than the
        # paper's two rows
        tall = name.startswith(('fig2', 'fig3', 'fig4')) or name == 'fig1_disturbance.png'
        _check_png(d / name, min_height=800 if tall else 300)
    assert 'figures:' in panda['text']


def test_figure_panels_name_the_joints(panda, tmp_path, monkeypatch):
    """One panel per URDF joint, titled with its name, the norm panel last; the estimates
    figure: masses per body, per-body error, torque error per joint, relative error."""
    import matplotlib.pyplot as plt
    from robot_hinf_control.analysis import figures as F
    from robot_hinf_control.analysis.estimate_figures import fig_estimates

    seen = {}
    orig = plt.Figure.savefig

    def grab(fig, path, *args, **kw):
        seen[os.path.basename(str(path))] = [
            (
                ax.get_title(loc='left'),
                len(ax.get_lines()),
                [t.get_text() for t in (ax.get_legend().get_texts() if ax.get_legend() else [])],
            )
            for ax in fig.axes
            if ax.axison
        ]
        return orig(fig, path, *args, **kw)

    monkeypatch.setattr(plt.Figure, 'savefig', grab)
    a = A.analyze_bag(panda['runs']['adaptive_hinf']['bag'])
    for fig in (F.fig_position_error, F.fig_disturbance, fig_estimates):
        fig([a], tmp_path / 'x.png')
        seen[fig.__name__] = seen.pop('x.png')
    e1 = seen['fig_position_error']
    assert [t for t, _, _ in e1] == list(J) + ['norm over the 7 joints']
    assert all(n == 2 for _, n, _ in e1[:7]) and e1[7][1] == 1  # curve + zero line; norm
    w = seen['fig_disturbance']
    assert [t for t, _, _ in w] == list(J)
    est = seen['fig_estimates']
    assert len(est) == 4
    assert est[0][2] == [f'panda_link{i}' for i in range(1, 8)]  # masses per body
    assert est[2][2] == list(J)  # torque error
    assert est[0][1] == 7 + 1 and est[2][1] == 7 + 1  # + reference line


def test_bag_decodes_with_mcap_ros2_and_names_the_urdf_joints(panda):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    r = panda['runs']['adaptive_hinf']
    folder = r['bag']
    mcaps = [f for f in os.listdir(folder) if f.endswith('.mcap')]
    msgs = {}
    with open(os.path.join(folder, mcaps[0]), 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append(decoded)
    js = msgs['/joint_states']
    assert len(js) == N
    assert tuple(js[0].name) == J and len(js[0].position) == len(js[0].velocity) == 7
    np.testing.assert_array_equal(np.array([m.position for m in js]), r['res'].x[:, :7])
    assert tuple(msgs['/disturbance'][0].name) == J
    assert tuple(msgs['/controller/reference'][0].name) == J
    assert tuple(msgs['/controller/tracking_error'][0].name) == J
    u = np.array([m.data for m in msgs['/effort_commands']])
    assert u.shape == (N, 7)
    np.testing.assert_array_equal(u, r['res'].u)
    truth = msgs['/sim/true_parameters'][0]
    assert tuple(truth.name) == r['plant'].labels and len(truth.name) == 70
    assert truth.name[0] == 'panda_link1.m'
    assert tuple(msgs['/controller/parameter_estimates'][0].name) == r['law'].labels
    with open(os.path.join(folder, 'metadata.yaml')) as f:
        custom = yaml.safe_load(f)['rosbag2_bagfile_information']['custom_data']
    ctrl = yaml.safe_load(custom['controller_parameters'])
    assert ctrl['model'] == 'urdf' and ctrl['urdf_path'] == 'panda.urdf'
    assert ctrl['joints'] == list(J)


def test_bag_passes_the_independent_checker(panda):
    check = os.path.join(os.path.dirname(ROOT), 'shared', 'tools', 'check_bag.py')
    if not os.path.exists(check):
        pytest.skip('shared/tools/check_bag.py not beside the repository')
    proc = subprocess.run(
        [sys.executable, check, panda['runs']['adaptive_hinf']['bag'], '--strict', '-q'],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


# ------------------------------------------------------------- two joints from a URDF


@pytest.fixture(scope='module')
def paper_urdf(tmp_path_factory):
    d = tmp_path_factory.mktemp('paper_urdf')
    ov = {
        'sim': dict(
            PAPER_URDF,
            **{'disturbance.profile': 'sine_bursts', 'disturbance.t_start': 0.1, 'disturbance.t_end': 1.0},
        ),
        'controller': dict(PAPER_URDF, adaptation_gain=[20.0]),
    }
    return offline(PAPER, d / 'bag', ov, duration=1.2), d


def test_two_joint_urdf_through_run_offline_and_analyze_bag(paper_urdf):
    r, d = paper_urdf
    m = r['metrics']
    proc = cli(r['bag'], '--json', '-', '--plots', d / 'figures')
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)['bags']['bag']
    assert doc['model'] == 'urdf' and doc['joints'] == ['joint1', 'joint2']
    assert doc['robot'] == 'paper_2link'
    got = doc['metrics']
    for key in ('e1_rms', 'e1_max', 'effort_peak'):
        assert len(got[key]) == 2
        assert all(close(g, s, 0.0) for g, s in zip(got[key], getattr(m, key))), key
    assert close(got['residual_max'], m.residual_max, m.v0)
    assert doc['residual_ok'] is True
    assert doc['estimates']['labels_compared'] == 20  # 2 bodies x 10
    assert 'e1 rms all [rad] (j1 / j2)' in proc.stderr  # the two-joint table
    for name in os.listdir(d / 'figures'):
        _check_png(d / 'figures' / name)


# --------------------------------------------------- the bag format of the ROS graph


def write_graph_bag(folder, r, ctrl_params, skip=None, sim_params=None, t0_ns=0):
    """The offline run as the nodes and the recorder write it: stamped commands of 7 values
    (cdr.CommandEncoder), the states in ``skip`` not answered (the sim holds the newest
    command; no reference, error, estimates for them), the parameters as the recorder reads
    them from the nodes (``ctrl_params``, ``sim_params``); stamps shifted by ``t0_ns``."""
    res, plant, law = r['res'], r['plant'], r['law']
    t = res.t_ns + t0_ns
    n = t.size
    answered = np.ones(n, bool) if skip is None else ~skip
    held = np.maximum.accumulate(np.where(answered, np.arange(n), -1))
    applied = np.zeros((n, 7))
    applied[1:] = res.u[held[:-1]]
    bw = BagWriter(folder)
    labels, values = plant.true_parameters()
    bw.add_topic('/sim/true_parameters', 'sensor_msgs/msg/JointState', qos='transient_local', depth=1)
    bw.write_raw(
        '/sim/true_parameters', cdr.encode_joint_state(int(t[0]), list(labels), values, [], []), int(t[0])
    )
    bw.write_joint_states('/joint_states', t, list(J), res.x[:, :7], res.x[:, 7:], applied)
    bw.write_joint_states('/disturbance', t, list(J), None, None, res.w)
    a = np.flatnonzero(answered)
    enc = cdr.CommandEncoder(7)
    bw.add_topic('/effort_commands', 'std_msgs/msg/Float64MultiArray')
    bw.write_batch('/effort_commands', [enc.encode(int(t[k]), res.u[k]) for k in a], t[a] + 1000)
    bw.write_joint_states('/controller/parameter_estimates', t[a], list(law.labels), res.thhat[a])
    bw.write_joint_states('/controller/reference', t[a], list(J), res.ref[a, 0], res.ref[a, 1], res.ref[a, 2])
    bw.write_joint_states('/controller/tracking_error', t[a], list(J), res.e1[a], res.e2[a])
    bw.close(
        {
            'sim_parameters': params_yaml(sim_params or r['sim_p']),
            'controller_parameters': params_yaml(ctrl_params),
        }
    )
    return str(folder)


def test_graph_format_with_robot_description(panda, tmp_path):
    """Stamped 7-wide commands and the controller's parameters as read from the node: the
    URDF as robot_description XML (no urdf_path), ROS's own use_sim_time: the same numbers."""
    r = panda['runs']['adaptive_hinf']
    with open(os.path.join(URDF_DIR, 'panda.urdf')) as f:
        xml = f.read()
    ctrl = dict(r['law'].params, urdf_path='', robot_description=xml, use_sim_time=False)
    bag = write_graph_bag(tmp_path / 'g', r, ctrl)
    a = A.analyze_bag(bag)
    m = r['metrics']
    assert a.joints == J and a.robot == 'panda' and a.residual_note == ''
    assert a.loop['answered'] == N and a.loop['lag_max'] == 0
    np.testing.assert_array_equal(a.run.u, r['res'].u)
    assert close(a.metrics.residual_max, m.residual_max, m.v0)
    assert all(close(g, s, 0.0) for g, s in zip(a.metrics.effort_peak, m.effort_peak))


def test_graph_format_skipped_states_pair_by_stamp(panda, tmp_path):
    r = panda['runs']['adaptive_hinf']
    skip = np.array([k % 9 == 4 for k in range(N)])
    bag = write_graph_bag(tmp_path / 'g', r, r['law'].params, skip=skip)
    a = A.analyze_bag(bag)
    assert a.run.answered.tolist() == (~skip).tolist()
    np.testing.assert_array_equal(a.run.u[~skip], r['res'].u[~skip])
    # a skipped state's effort is the one the sim applied (the newest answered command)
    k = int(np.flatnonzero(skip)[3])
    np.testing.assert_array_equal(a.run.u[k], r['res'].u[k - 1])
    assert a.loop['skipped'] == int(skip.sum()) and a.loop['lag_max'] == 1
    assert a.residual_ok is True  # at the samples with their own estimates


def test_reference_time_first_state_with_epoch_stamps(panda, tmp_path):
    """reference_time first_state (a robot's wall-clock stamps): the controller's reference
    runs from its first answered state; the analysis evaluates V (and rebuilds a reference
    that was not recorded) at the same time, so the residual is the offline one."""
    r = panda['runs']['adaptive_hinf']
    m = r['metrics']
    t0 = 1_734_000_123_456_789_000
    ctrl = dict(r['law'].params, reference_time='first_state')
    skip = np.zeros(N, bool)
    skip[:3] = True  # the first states come before the controller is up
    a = A.analyze_bag(write_graph_bag(tmp_path / 'epoch', r, ctrl, t0_ns=t0))
    assert a.run.ref_origin_ns == t0
    assert any('reference_time first_state' in n for n in a.notes)
    assert close(a.metrics.residual_max, m.residual_max, m.v0)
    assert close(a.metrics.residual_final, m.residual_final, m.v0)
    np.testing.assert_allclose(
        a.torque_error_series, A.analyze_bag(r['bag']).torque_error_series, rtol=0, atol=1e-12
    )
    # first answered state 3: its stamp is the origin
    a = A.analyze_bag(write_graph_bag(tmp_path / 'late', r, ctrl, skip=skip, t0_ns=t0))
    assert a.run.ref_origin_ns == t0 + 3_000_000


def test_urdf_path_of_another_machine_and_unreadable_urdf(panda, tmp_path):
    """A recorded urdf_path that does not exist here resolves to the shipped URDF of the same
    name (urdf_model.resolve_urdf_path); a URDF found nowhere still gives the metrics on the
    joints the parameters name, and says why there is no residual."""
    r = panda['runs']['adaptive_hinf']
    m = r['metrics']
    moved = dict(r['law'].params, urdf_path='/opt/robots/franka/panda.urdf')
    a = A.analyze_bag(
        write_graph_bag(
            tmp_path / 'moved', r, moved, sim_params=dict(r['sim_p'], urdf_path=moved['urdf_path'])
        )
    )
    assert a.residual_note == '' and close(a.metrics.residual_max, m.residual_max, m.v0)
    gone = dict(r['law'].params, urdf_path='no_such_robot.urdf')
    bag = write_graph_bag(
        tmp_path / 'gone', r, gone, sim_params=dict(r['sim_p'], urdf_path='no_such_robot.urdf')
    )
    a = A.analyze_bag(bag)
    assert a.joints == J and a.metrics.residual_max is None
    assert any('do not rebuild a law' in n and 'no_such_robot.urdf' in n for n in a.notes)
    assert all(close(g, s, 0.0) for g, s in zip(a.metrics.e1_rms, m.e1_rms))
    proc = cli(bag)
    assert proc.returncode == 0 and 'no_such_robot.urdf' in proc.stdout


def test_real_graph_lockstep_equals_offline_score(tmp_path):
    """sim + controller + recorder over DDS on the Panda (lockstep): analyze_bag of the
    recorded bag == experiment.score() of the offline run of the same config."""
    pytest.importorskip('rclpy')
    pytest.importorskip('robot_hinf_control.nodes.bag_recorder')
    from ros_fixtures import ros_env
    from robot_hinf_control.launch import run_graph
    from robot_hinf_control.model.urdf_model import resolve_urdf_path

    # the nodes run an arm from a private file, which is gone when the bag is analysed: the
    # recorder stored its text next to the parameters (custom_data <node>_urdf)
    own = tmp_path / 'my_panda.urdf'
    shutil.copy(resolve_urdf_path('panda.urdf'), own)
    cfg = write_config(
        tmp_path / 'panda.yaml',
        sim=dict(SIM, duration=0.6, urdf_path=str(own)),
        ctrl=dict(CTRL, urdf_path=str(own)),
    )
    off = offline(cfg, tmp_path / 'offline')
    bag = run_graph(cfg, str(tmp_path / 'graph'), env=ros_env(), log_dir=str(tmp_path / 'logs'))
    with open(own) as f:
        xml = f.read()
    os.remove(own)
    with open(os.path.join(bag, 'metadata.yaml')) as f:
        custom = yaml.safe_load(f)['rosbag2_bagfile_information']['custom_data']
    assert custom['controller_urdf'] == xml and custom['sim_urdf'] == xml
    proc = cli(bag, '--json', '-')
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)['bags']['graph']
    m = off['metrics']
    assert doc['samples'] == 601 and doc['joints'] == list(J)
    assert doc['loop']['answered'] == 601
    assert close(doc['metrics']['residual_max'], m.residual_max, m.v0)
    assert close(doc['metrics']['residual_final'], m.residual_final, m.v0)
    assert all(close(g, s, 0.0) for g, s in zip(doc['metrics']['e1_rms'], m.e1_rms))
    assert doc['residual_ok'] is True


def test_ros2_control_recording_of_a_real_arm(panda, tmp_path, monkeypatch):
    """A real Panda under ros2_control, recorded without our sim: joint_state_broadcaster's
    joint_states carry the finger joints too, in another order, effort NaN (no effort state
    interface); our commands on /effort_controller/commands; no sim parameters, no truth, no
    disturbance, no tracking error recorded (reference_time first_state: the errors come from
    the states and the controller's reference from its first answered state). The metrics are
    those of the 7 controlled joints; no residual, and why."""
    r = panda['runs']['adaptive_hinf']
    res, law = r['res'], r['law']
    t = res.t_ns + 1_734_000_000 * 10**9  # controller manager: epoch stamps
    names = ['panda_finger_joint1', 'panda_finger_joint2'] + list(J)[::-1]
    pos = np.hstack([np.full((N, 2), 0.04), res.x[:, 6::-1]])
    vel = np.hstack([np.zeros((N, 2)), res.x[:, :6:-1]])
    bw = BagWriter(tmp_path / 'hw')
    bw.write_joint_states('/joint_states', t, names, pos, vel, np.full((N, 9), np.nan))
    enc = cdr.CommandEncoder(7)
    bw.add_topic('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
    bw.write_batch(
        '/effort_controller/commands', [enc.encode(int(t[k]), res.u[k]) for k in range(N)], t + 1000
    )
    bw.write_joint_states('/controller/parameter_estimates', t, list(law.labels), res.thhat)
    bw.close(
        {
            'controller_parameters': params_yaml(
                dict(law.params, use_sim_time=False, reference_time='first_state')
            )
        }
    )
    a = A.analyze_bag(str(tmp_path / 'hw'))
    m = r['metrics']
    assert a.joints == J and a.robot == 'panda'
    np.testing.assert_array_equal(a.run.x[:, :7], res.x[:, :7])
    np.testing.assert_array_equal(a.run.e1, res.e1)
    np.testing.assert_array_equal(a.run.e2, res.e2)
    np.testing.assert_array_equal(a.run.u, res.u)
    assert all(close(g, s, 0.0) for g, s in zip(a.metrics.e1_rms, m.e1_rms))
    assert all(close(g, s, 0.0) for g, s in zip(a.metrics.effort_peak, m.effort_peak))
    assert a.metrics.residual_max is None and 'sim/true_parameters' in a.residual_note
    assert a.estimates is None  # nothing to compare with
    assert any('effort_commands not in the bag by that name' in n for n in a.notes), a.notes
    # the figures: time since the first stamp (not 0 .. 1.7e9 s), the title says from when
    import matplotlib.pyplot as plt
    from robot_hinf_control.analysis import figures as F

    seen = {}
    orig = plt.Figure.savefig

    def grab(fig, path, *args, **kw):
        seen[os.path.basename(str(path))] = (fig.axes[0].get_xlim(), fig._suptitle.get_text())
        return orig(fig, path, *args, **kw)

    monkeypatch.setattr(plt.Figure, 'savefig', grab)
    F.make_figures([a], tmp_path / 'figures')
    assert len(seen) == 6
    for name, ((lo, hi), title) in seen.items():
        assert 't = stamp − 1734000000 s' in title, (name, title)
        if name.startswith(('fig2', 'fig3', 'fig4')):  # (no w, no truth: the rest is empty)
            assert lo <= 0.0 and 1.5 <= hi < 2.0, (name, lo, hi)


def test_offline_bag_carries_the_urdf_of_a_private_file(tmp_path):
    """run_offline of an arm from a private URDF file: the bag keeps the URDF text
    (custom_data controller_urdf / sim_urdf), so the residual is computed after the file is
    gone; robot_description given directly is not stored twice."""
    from robot_hinf_control.model.urdf_model import resolve_urdf_path

    own = tmp_path / 'my_panda.urdf'
    shutil.copy(resolve_urdf_path('panda.urdf'), own)
    cfg = write_config(
        tmp_path / 'p.yaml',
        sim=dict(SIM, duration=0.3, urdf_path=str(own)),
        ctrl=dict(CTRL, urdf_path=str(own)),
    )
    off = offline(cfg, tmp_path / 'bag')
    os.remove(own)
    a = A.analyze_bag(str(tmp_path / 'bag'))
    m = off['metrics']
    assert a.residual_note == '' and close(a.metrics.residual_max, m.residual_max, m.v0)
    with open(tmp_path / 'bag' / 'metadata.yaml') as f:
        custom = yaml.safe_load(f)['rosbag2_bagfile_information']['custom_data']
    assert custom['controller_urdf'].startswith('<?xml') and 'sim_urdf' in custom
    shutil.copy(resolve_urdf_path('panda.urdf'), own)
    xml = own.read_text()
    cfg = write_config(
        tmp_path / 'q.yaml',
        sim=dict(SIM, duration=0.1, urdf_path='', robot_description=xml),
        ctrl=dict(CTRL, urdf_path='', robot_description=xml),
    )
    offline(cfg, tmp_path / 'bag2')
    with open(tmp_path / 'bag2' / 'metadata.yaml') as f:
        custom = yaml.safe_load(f)['rosbag2_bagfile_information']['custom_data']
    assert 'controller_urdf' not in custom and 'sim_urdf' not in custom


def test_states_before_the_first_answer_have_the_initial_estimates(panda, tmp_path):
    """A realtime start where the controller's first answer is state 3 (states 0-2 skipped,
    the newest wins): before its first answer the controller held thhat0, so the residual is
    evaluated there too instead of 'parameter estimates incomplete'. (The states of this bag
    come from the offline run, whose estimates had moved by states 1-2: V there differs a
    little from the offline one; V(0) is the same.)"""
    r = panda['runs']['adaptive_hinf']
    skip = np.zeros(N, bool)
    skip[:3] = True
    a = A.analyze_bag(write_graph_bag(tmp_path / 'g', r, r['law'].params, skip=skip))
    m = r['metrics']
    assert a.residual_note == '', a.residual_note
    np.testing.assert_array_equal(a.run.thhat[:3], np.repeat(r['law'].thhat0[None], 3, axis=0))
    assert any("before the controller's first answer (3 stamps)" in n for n in a.notes)
    assert a.metrics.v0 == pytest.approx(m.v0, rel=1e-12) and a.residual_ok is True
