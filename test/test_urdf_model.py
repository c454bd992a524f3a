"""Model identities of URDF arms through Pinocchio (control-law.md §7.1) at random states."""

import numpy as np
import pytest

from robot_hinf_control.model.arm import ArmParameters
from robot_hinf_control.model.dynamics import coriolis, gravity, inertia, regressor
from robot_hinf_control.model.urdf_model import UrdfModel, load_model, resolve_urdf_path, urdf_xml

PANDA_JOINTS = tuple(f'panda_joint{i}' for i in range(1, 8))
ARMS = {
    'ur5e': dict(urdf_path='ur5e.urdf'),
    'panda': dict(urdf_path='panda.urdf', joints=list(PANDA_JOINTS)),
    # command order unlike the tree order: every identity must hold in command order too
    'panda_reordered': dict(
        urdf_path='panda.urdf',
        joints=[
            'panda_joint7',
            'panda_joint2',
            'panda_joint5',
            'panda_joint1',
            'panda_joint3',
            'panda_joint6',
            'panda_joint4',
        ],
    ),
}
RNG = np.random.default_rng(11)


@pytest.fixture(scope='module', params=sorted(ARMS))
def arm(request):
    return load_model(ARMS[request.param])


def _states(n, k=12):
    return [tuple(RNG.uniform(-2.0, 2.0, n) for _ in range(4)) for _ in range(k)]


def test_regressor_times_standard_parameters_is_the_model(arm):
    scale = 0.0
    for q, qd, s, sd in _states(arm.n):
        lhs = arm.regressor(q, qd, s, sd) @ arm.theta
        rhs = arm.inertia(q) @ sd + arm.coriolis(q, qd) @ s + arm.gravity(q)
        scale = max(scale, np.abs(rhs).max())
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-10)
        # with s = q' it is inverse dynamics (RNEA)
        np.testing.assert_allclose(
            arm.regressor(q, qd, qd, sd) @ arm.theta, arm.inverse_dynamics(q, qd, sd), rtol=0, atol=1e-10
        )
    assert scale > 1.0  # the identity is checked on torques of a real size, not on zeros


def test_bdot_minus_2c_is_skew_and_b_positive_definite(arm):
    h = 1e-6
    for q, qd, _, _ in _states(arm.n):
        b = arm.inertia(q)
        np.testing.assert_array_equal(b, b.T)
        assert np.linalg.eigvalsh(b).min() > 0
        bdot = (arm.inertia(q + h * qd) - arm.inertia(q - h * qd)) / (2 * h)
        n = bdot - 2.0 * arm.coriolis(q, qd)
        np.testing.assert_allclose(n, -n.T, atol=1e-7 * max(1.0, np.abs(bdot).max()))


def test_our_c_is_pinocchios_christoffel_c(arm):
    """The bilinear form behind Y is C(q, q') s with Pinocchio's C (whose Bdot - 2C is skew)."""
    z = np.zeros(arm.n)
    for q, qd, s, _ in _states(arm.n, 5):
        cs = arm.regressor(q, qd, s, z) @ arm.theta - arm.gravity(q)
        np.testing.assert_allclose(cs, arm.coriolis(q, qd) @ s, atol=1e-10)


def test_paper_arm_urdf_is_the_closed_form_model():
    m = UrdfModel(urdf_xml(urdf_path='paper_2link.urdf'))
    a = ArmParameters().a
    assert m.joint_names == ('joint1', 'joint2') and m.n_parameters == 20
    for q, qd, s, sd in _states(2, 20):
        np.testing.assert_allclose(
            m.regressor(q, qd, s, sd) @ m.theta, regressor(q, qd, s, sd) @ a, atol=1e-12
        )
        np.testing.assert_allclose(m.inertia(q), inertia(q, a), atol=1e-13)
        np.testing.assert_allclose(m.coriolis(q, qd), coriolis(q, qd, a), atol=1e-12)
        np.testing.assert_allclose(m.gravity(q), gravity(q, a), atol=1e-12)


def test_labels_are_standard_parameters_by_link_in_tree_order():
    m = load_model(ARMS['ur5e'])
    assert m.n == 6 and m.n_parameters == 60
    assert m.labels[:10] == tuple(
        f'shoulder_link.{k}' for k in ('m', 'mx', 'my', 'mz', 'ixx', 'ixy', 'iyy', 'ixz', 'iyz', 'izz')
    )
    assert m.labels[-10] == 'wrist_3_link.m'
    assert m.theta[0] == pytest.approx(3.761)  # the URDF's shoulder_link mass (UR's)
    np.testing.assert_allclose(m.effort_limit, [150, 150, 150, 28, 28, 28])


# The UR5e's DH table (Universal Robots' "DH parameters for calculations of kinematics and
# dynamics"): (d, a, alpha) per joint, from UR's base frame to the tool flange.
UR5E_DH = (
    (0.1625, 0.0, np.pi / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.3922, 0.0),
    (0.1333, 0.0, np.pi / 2),
    (0.0997, 0.0, -np.pi / 2),
    (0.0996, 0.0, 0.0),
)


def _dh(q):
    t = np.eye(4)
    for (d, a, al), th in zip(UR5E_DH, q):
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        t = t @ np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return t


def test_ur5e_forward_kinematics_is_the_dh_table():
    """ur5e.urdf's chain (UR's default_kinematics.yaml through ur_macro.xacro's frames) puts
    tool0, seen from UR's base frame `base`, where the DH table does: the published kinematics
    were transcribed without a slip (their calibration residue is 2e-11 m, 2e-10 rad)."""
    import pinocchio as pin

    m = load_model(ARMS['ur5e'])
    md = m.model
    d = md.createData()
    base, tool = md.getFrameId('base'), md.getFrameId('tool0')
    rng = np.random.default_rng(5)
    postures = [
        np.zeros(6),
        np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]),
        np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0]),
    ] + [rng.uniform(-np.pi, np.pi, 6) for _ in range(20)]
    for q in postures:
        qp = np.zeros(md.nq)
        qp[m.index] = q
        pin.framesForwardKinematics(md, d, qp)
        t = d.oMf[base].actInv(d.oMf[tool]).homogeneous
        np.testing.assert_allclose(t, _dh(q), rtol=0, atol=1e-9)
    # at zero the arm is stretched along -x of UR's base: a2 + a3 = -0.8172 m
    np.testing.assert_allclose(_dh(np.zeros(6))[:3, 3], [-0.8172, -0.2329, 0.0628], atol=1e-12)


def test_ur5e_bodies_are_physically_consistent():
    """Every body of ur5e.urdf (UR's published masses, centres of mass and inertias) is a
    mass distribution: its pseudo-inertia J (control-law.md §7.6) is positive definite, and its
    rotational inertia about the centre of mass satisfies the triangle inequalities. (The UR5
    URDF it replaces had a wrist izz of 0.219 kg m^2 for a 1.2 kg link.)"""
    from robot_hinf_control.control import geometry

    m = load_model(ARMS['ur5e'])
    th = geometry.bodies(m.theta, m.n)
    assert geometry.consistent(th).all()
    assert geometry.min_eigenvalues(th).min() > 1e-5
    for b in th:
        mass, c = b[0], b[1:4] / b[0]
        ixx, ixy, iyy, ixz, iyz, izz = b[4:]
        i_o = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        i_c = i_o - mass * (c @ c * np.eye(3) - np.outer(c, c))  # parallel axis theorem
        p = np.linalg.eigvalsh(i_c)
        assert p.min() > 0 and p[2] <= p[0] + p[1] + 1e-15
    np.testing.assert_allclose(th[:, 0], [3.761, 8.058, 2.846, 1.37, 1.3, 0.365])
    # the wrist 3 about its own axis (its centre of mass is on it): izz = 1.3e-4 kg m^2
    assert m.inertia(np.zeros(6))[5, 5] == pytest.approx(1.321171875e-4, rel=1e-9)


def test_fingers_are_locked_and_lumped_into_the_hand():
    full = load_model(
        {
            'urdf_path': 'panda.urdf',
            'joints': list(PANDA_JOINTS) + ['panda_finger_joint1', 'panda_finger_joint2'],
        }
    )
    arm = load_model(ARMS['panda'])
    assert arm.locked_joints == ('panda_finger_joint1', 'panda_finger_joint2')
    assert arm.locked_positions == (0.0, 0.0)
    # the locked fingers' mass moved into link 7's body: total mass is conserved
    assert arm.theta[0::10].sum() == pytest.approx(full.theta[0::10].sum(), rel=1e-12)
    opened = load_model(dict(ARMS['panda'], locked_positions=[0.04, 0.04]))
    assert opened.locked_positions == (0.04, 0.04)
    q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
    # the fingers open symmetrically: the hand's centre of mass stays, its inertia grows
    np.testing.assert_allclose(opened.gravity(q), arm.gravity(q), atol=1e-12)
    assert opened.inertia(q)[6, 6] > arm.inertia(q)[6, 6] + 1e-6


def test_armature_gets_its_own_columns():
    m = load_model(ARMS['ur5e'])
    m.model.armature[:] = np.linspace(0.1, 0.6, 6)
    with_arm = UrdfModel.__new__(UrdfModel)  # rebuild the parameter vector with armature
    with_arm.__dict__.update(m.__dict__)
    with_arm.armature = np.asarray(m.model.armature)[m.index].copy()
    with_arm._with_armature = True
    with_arm.theta = np.concatenate([m.theta, with_arm.armature])
    for q, qd, s, sd in _states(6, 5):
        np.testing.assert_allclose(
            with_arm.regressor(q, qd, s, sd) @ with_arm.theta,
            with_arm.inertia(q) @ sd + with_arm.coriolis(q, qd) @ s + with_arm.gravity(q),
            atol=1e-10,
        )


@pytest.mark.parametrize(
    'bad, match',
    [
        ({'joints': ['panda_joint1', 'nope']}, 'not movable joints'),
        ({'joints': ['panda_joint1', 'panda_joint1']}, 'more than once'),
        ({'joints': list(PANDA_JOINTS), 'locked_positions': [0.0]}, 'locked_positions needs 2'),
        ({'urdf_path': 'no_such.urdf'}, 'neither a file nor one of the shipped'),
    ],
)
def test_bad_model_parameters_are_refused_with_a_clear_error(bad, match):
    with pytest.raises(ValueError, match=match):
        load_model({'urdf_path': 'panda.urdf'} | bad)


def test_continuous_joints_and_bad_xml_are_refused():
    xml = urdf_xml(urdf_path='paper_2link.urdf').replace('type="revolute"', 'type="continuous"', 1)
    with pytest.raises(ValueError, match='only 1-DoF revolute and prismatic'):
        UrdfModel(xml)
    # not controlled, a continuous joint is locked at its angle (here joint1 at 90 degrees)
    locked = UrdfModel(xml, joints=['joint2'], locked_positions=[np.pi / 2])
    assert locked.locked_joints == ('joint1',)
    assert locked.locked_positions[0] == pytest.approx(np.pi / 2)
    assert locked.gravity(np.zeros(1))[0] == pytest.approx(0.0, abs=1e-12)  # link2 hangs vertical
    with pytest.raises(ValueError, match='needs robot_description'):
        urdf_xml('', '')
    assert resolve_urdf_path('panda.urdf').endswith('urdf/panda.urdf')


def test_inertia_regressor_is_b_times_a(arm):
    for q, _, _, a in _states(arm.n, 5):
        np.testing.assert_allclose(arm.inertia_regressor(q, a) @ arm.theta, arm.inertia(q) @ a, atol=1e-12)


def test_urdf_plant_conserves_energy_without_input():
    """u = w = 0 from a moving start: Pinocchio's ABA under the project's RK4 (the plant's
    command-order mapping and substeps included) keeps Pinocchio's kinetic + potential
    energy to 1e-6 over 0.5 s."""
    from robot_hinf_control.model.plant import make_plant

    pose = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
    plant = make_plant(
        {
            'model': 'urdf',
            'urdf_path': 'panda.urdf',
            'joints': list(PANDA_JOINTS),
            'initial_positions': pose,
            'initial_velocities': [0.5, -0.4, 0.3, 0.6, -0.8, 0.7, 1.0],
            'substeps': 4,
            'disturbance.profile': 'none',
        }
    )
    x = plant.initial_state()
    rb = plant.robot
    e0 = rb.energy(x[:7], x[7:])
    speed = 0.0
    for _ in range(500):
        plant.step(x, np.zeros(7), np.zeros(7))
        speed = max(speed, np.abs(x[7:]).max())
    assert speed > 0.5  # it really moved
    assert abs(rb.energy(x[:7], x[7:]) - e0) < 1e-6 * max(abs(e0), 1.0)
