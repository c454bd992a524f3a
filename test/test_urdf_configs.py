"""The shipped URDF-arm configs (issue 11): config/paper_rigid_urdf.yaml, config/ur5e.yaml and
config/panda.yaml run offline and keep their design margins.

Short runs (2 s: the disturbance starts at 1 s) through experiment.run_offline, the code path
of ``run_experiment --offline``: no divergence, finite and small tracking errors, the
dissipation residual <= 0 up to the sampling error of the startup (about 1.5e-4 at t = 3 ms
against V(0) = 3.4 / 9.0 on the UR5e / Panda; it shrinks with the period), and peak efforts
below the URDF's limits (saturation would break (I1)). Static checks of each config: the sim
starts at rest where the reference starts, the reference stays inside the joint limits, the
sampled velocity loop keeps max_t lambda_max(B^-1 Kd) dt <= 0.3 (control-law.md §7.4) and the
effort limits are the URDF's. The 10 s numbers are in the README ("Robot arms from URDF"),
printed by bench/urdf_margins.py.
"""

import os

import numpy as np
import pytest

from robot_hinf_control.simulation import experiment as E
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANDA_JOINTS = tuple(f'panda_joint{i}' for i in range(1, 8))

# config: (joints, URDF effort limits, late-window |e1| max bound [rad])
CONFIGS = {
    'paper_rigid_urdf.yaml': (('joint1', 'joint2'), (300.0, 150.0), 0.03),
    'ur5e.yaml': (
        (
            'shoulder_pan_joint',
            'shoulder_lift_joint',
            'elbow_joint',
            'wrist_1_joint',
            'wrist_2_joint',
            'wrist_3_joint',
        ),
        (150.0, 150.0, 150.0, 28.0, 28.0, 28.0),
        0.03,
    ),
    'panda.yaml': (PANDA_JOINTS, (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0), 0.05),
}


def build(name, overrides=None):
    cfg = E.merge(E.load_config(os.path.join(ROOT, 'config', name)), overrides)
    sim_p, ctrl_p = E.resolved(cfg)
    return make_plant(sim_p), make_law(ctrl_p)


@pytest.fixture(scope='module', params=sorted(CONFIGS))
def short_run(request, tmp_path_factory):
    name = request.param
    out = tmp_path_factory.mktemp('urdf_configs') / name.split('.')[0]
    bag, m, res = E.run_offline(os.path.join(ROOT, 'config', name), str(out), duration=2.0)
    return name, bag, m, res


def test_short_run_tracks_within_the_bound_and_the_limits(short_run):
    name, bag, m, res = short_run
    joints, limits, e1_bound = CONFIGS[name]
    assert m.diverged_at is None
    assert res.x.shape == (2001, 2 * len(joints))
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.u)) and np.all(np.isfinite(res.thhat))
    assert m.e1_norm_max_window < e1_bound, m.e1_norm_max_window
    # (D) along the run: R(t) <= 0 up to the startup's sampling error
    assert m.residual_max <= 1e-4 * max(m.v0, 1.0), (m.residual_max, m.v0)
    peak = np.asarray(m.effort_peak)
    assert np.all(peak < 0.9 * np.asarray(limits)), (peak.tolist(), limits)
    assert os.path.isfile(os.path.join(bag, 'metadata.yaml'))


@pytest.mark.parametrize('name', sorted(CONFIGS))
def test_config_is_what_its_comments_say(name):
    joints, limits, _ = CONFIGS[name]
    plant, law = build(name)
    assert law.urdf and law.name == 'adaptive_hinf'
    assert tuple(law.joint_names) == joints == tuple(plant.joint_names)
    assert plant.rate_hz == 1000.0 and plant.params['mode'] == 'lockstep'
    assert plant.params['duration'] == 10.0
    # the table default of effort_limit means the URDF's <limit effort>, in both nodes
    np.testing.assert_array_equal(plant.effort_limit, limits)
    np.testing.assert_array_equal(law.effort_limit, limits)
    np.testing.assert_allclose(law.thhat0, 0.5 * law.nominal_theta)
    # the sim starts at rest where the reference starts
    ref0 = law.reference(0.0)
    x0 = plant.initial_state()
    n = law.n
    np.testing.assert_allclose(x0[:n], ref0[0], atol=1e-12)
    np.testing.assert_allclose(x0[n:], 0.0)
    if name != 'paper_rigid_urdf.yaml':
        np.testing.assert_allclose(ref0[1], 0.0, atol=1e-12)
    # the reference stays inside the joint limits; the velocity loop keeps its margin (§7.4)
    times = np.linspace(0.0, 10.0, 101)
    q = law.trajectory.eval_many(times)[:, 0]
    assert np.all(q > law.robot.lower + 0.5) and np.all(q < law.robot.upper - 0.5)
    kd = 0.25 / law.gamma**2 + 1.0 + law.alpha3
    worst = 0.0
    for qk in q[::5]:
        li = np.linalg.inv(np.linalg.cholesky(plant.robot.inertia(qk)))  # the sim's B
        worst = max(worst, np.linalg.eigvalsh(li @ np.diag(kd) @ li.T)[-1] * plant.dt)
    assert worst <= 0.301, worst


def test_panda_locks_the_fingers_and_estimates_seven_links():
    plant, law = build('panda.yaml')
    assert law.robot.locked_joints == ('panda_finger_joint1', 'panda_finger_joint2')
    assert law.n_estimates == 70 and plant.n == 7


def test_ur5e_adaptation_gain_is_per_kind_and_estimates_the_armature():
    """60 body estimates with Gamma per kind, and the 6 armature columns (control-law.md §7.8)
    for the rotor inertia the sim has and the URDF lacks, estimated from 0 with the gain of izz."""
    plant, law = build('ur5e.yaml')
    assert law.n_estimates == 66 and law.labels[-1] == 'wrist_3_joint.armature'
    per_kind = np.array([30.0, 1.2, 1.2, 1.2] + [0.048] * 6)
    np.testing.assert_allclose(law.adapt, np.concatenate([np.tile(per_kind, 6), [0.048] * 6]))
    np.testing.assert_array_equal(law.thhat0[60:], 0.0)
    np.testing.assert_allclose(plant.robot.armature, 0.1)


def test_slotine_li_breaks_the_bound_on_the_paper_arm(tmp_path):
    """Theorem 1 without mu2 has no storage inequality: on the paper arm (gamma = 0.1) its
    residual goes positive within the first 4 s of the paper disturbance."""
    _, m, _ = E.run_offline(
        os.path.join(ROOT, 'config', 'paper_rigid_urdf.yaml'),
        str(tmp_path),
        duration=4.0,
        overrides={'controller': {'law': 'slotine_li'}},
    )
    assert m.residual_max > 1e-2, m.residual_max


@pytest.mark.parametrize('name', ['ur5e.yaml', 'panda.yaml'])
def test_config_runs_over_the_ros_graph_as_offline(name, tmp_path):
    """`run_experiment CONFIG` (sim, controller and recorder as processes over DDS, lockstep):
    exit 0, every sample answered and recorded, and the analysis of the recorded bag gives the
    offline run's numbers."""
    import json
    import subprocess
    import sys

    pytest.importorskip('rclpy')
    from ros_fixtures import ros_env

    cfg = os.path.join(ROOT, 'config', name)
    out = tmp_path / 'graph'
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'robot_hinf_control.cli.run_experiment',
            cfg,
            '--duration',
            '0.5',
            '--output',
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
        env=ros_env(),
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert 'residual max R(t)' in proc.stdout and ' ok' in proc.stdout
    doc = subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.cli.analyze_bag', str(out), '--json', '-'],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert doc.returncode == 0, doc.stderr
    (run,) = json.loads(doc.stdout)['bags'].values()
    _, m, _ = E.run_offline(cfg, str(tmp_path / 'offline'), duration=0.5)
    assert run['samples'] == 501 and run['loop']['answered'] == 501
    assert run['residual_ok'] is True
    np.testing.assert_allclose(run['metrics']['e1_rms'], m.e1_rms, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(run['metrics']['effort_peak'], m.effort_peak, rtol=1e-9)
    assert abs(run['metrics']['residual_max'] - m.residual_max) <= 1e-9 * max(m.v0, 1.0)
