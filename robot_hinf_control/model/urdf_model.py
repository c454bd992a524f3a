"""Any serial arm from its URDF: the rigid model of control-law.md §7 through Pinocchio.

Theorem 1 needs only the Slotine-Li regressor Y(q, q', s, sdot) with
Y theta = B(q) sdot + C(q, q') s + g(q) (§1.1) and B(q) for the storage function (§1.4).
Pinocchio gives the joint-torque regressor R(q, v, a) of the *standard* inertial parameters
(10 per moving body: m, m c, and the inertia about the joint frame's origin) with
R(q, v, a) theta = B(q) a + C(q, v) v + g(q). With C in Christoffel form, C(q, v) w is a
symmetric bilinear form in (v, w), so (§7.1)

    Y(q, q', s, sdot) = R(q, 0, sdot) + [R(q, q' + s, 0) - R(q, q' - s, 0)] / 4,

gravity cancelling in the difference; folded into two regressor evaluations (:meth:`regressor`),
no derivative.

Joints: ``joints`` names the controlled joints in command order (default: every movable
joint of the URDF in its tree order). Every other movable joint is *locked*
(``pin.buildReducedModel``) at its entry of ``locked_positions`` (URDF order of the locked
joints; default 0 clipped into the joint's limits), so its body is lumped into its parent's
inertia. Only 1-DoF revolute and prismatic joints can be controlled (a ``continuous`` joint
has two configuration coordinates in Pinocchio: declare it ``revolute`` with limits); a
continuous joint that is not controlled is locked at its angle.

Joint armature (Pinocchio's ``model.armature``; zero for a URDF) enters the dynamics but not
the regressor of the standard parameters; where it is non-zero, one column per joint is
appended (label ``<joint>.armature``), so Y theta stays exact. ``armature`` (a sim's, per
joint) sets it on the model; ``armature_columns`` appends the columns even where it is zero
(a controller that does not know its arm's rotor inertias, §7.8).

Joint friction (``friction=True``, control-law.md §7.8): tau_f = F_v q' + F_c tanh(q'/v_s) per
joint, linear in (F_v, F_c); two columns per joint, diag(q') and diag(tanh(q'/v_s)) at the
*measured* velocity (the plant's friction acts on q', not on s), labels ``<joint>.viscous``
and ``<joint>.coulomb``, nominal values the URDF's ``<dynamics damping friction>``. B has no
friction, so :meth:`inertia_regressor` has zero columns there.

Everything here works in *command order*; Pinocchio's own order is the tree order, and the
two are mapped by an index array. The parameter vector is ordered by Pinocchio's joint order
(the tree order of the controlled joints), 10 labels per body ``<link>.<kind>`` with the
kinds of :data:`KINDS`.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np

from .._types import ArrayLike, FloatArray, Params

KINDS = ('m', 'mx', 'my', 'mz', 'ixx', 'ixy', 'iyy', 'ixz', 'iyz', 'izz')
_SQRT2 = float(np.sqrt(2.0))
URDF_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'urdf')


def resolve_urdf_path(path: str) -> str:
    """A URDF path as given, else relative to the package's ``urdf/`` folder (configs name the
    shipped arms by file name: ``panda.urdf``)."""
    if os.path.isfile(path):
        return path
    shipped = os.path.join(URDF_DIR, path)
    if os.path.isfile(shipped):
        return shipped
    shipped = os.path.join(URDF_DIR, os.path.basename(path))
    if os.path.isfile(shipped):
        return shipped
    raise ValueError(
        f"urdf_path '{path}' is neither a file nor one of the shipped URDFs "
        f"({', '.join(sorted(f for f in os.listdir(URDF_DIR) if f.endswith('.urdf')))})"
    )


def urdf_xml(robot_description: str = '', urdf_path: str = '') -> str:
    """The URDF text: ``robot_description`` (the ROS convention: the XML itself) wins over
    ``urdf_path``."""
    if robot_description:
        return robot_description
    if not urdf_path:
        raise ValueError("model 'urdf' needs robot_description (the URDF XML) or urdf_path")
    with open(resolve_urdf_path(urdf_path)) as f:
        return f.read()


class UrdfModel:
    """The rigid dynamics of a URDF arm in command order (q, q' of length n)."""

    def __init__(
        self,
        xml: str,
        joints: Sequence[str] = (),
        locked_positions: ArrayLike = (),
        gravity: float = 9.81,
        friction: bool = False,
        friction_velocity_scale: float = 0.05,
        armature: ArrayLike = (),
        armature_columns: bool = False,
    ):
        import pinocchio as pin

        self._pin = pin
        try:
            full = pin.buildModelFromXML(xml)
        except (RuntimeError, ValueError) as exc:
            raise ValueError(f'the URDF cannot be parsed: {exc}') from None
        joints, locked = _controlled_joints(full, tuple(joints))
        q_ref = _locking_configuration(pin, full, locked, locked_positions)
        model = pin.buildReducedModel(full, [full.getJointId(n) for n in locked], q_ref) if locked else full
        model.gravity.linear = np.array([0.0, 0.0, -float(gravity)])
        self.model = model
        self.data = model.createData()
        self.name = full.name
        self.joint_names: tuple[str, ...] = joints
        self.locked_joints = tuple(locked)
        self.locked_positions = tuple(self._locked_value(full, q_ref, n) for n in locked)
        self.n = len(joints)
        # command order -> Pinocchio's velocity index
        self.index: np.ndarray = np.array([model.joints[model.getJointId(j)].idx_v for j in joints])
        self.lower: FloatArray = model.lowerPositionLimit[self.index].copy()
        self.upper: FloatArray = model.upperPositionLimit[self.index].copy()
        self.effort_limit: FloatArray = model.effortLimit[self.index].copy()
        self.velocity_limit: FloatArray = model.velocityLimit[self.index].copy()
        arm = np.asarray(armature, dtype=float).reshape(-1)
        if arm.size:
            if arm.size not in (1, self.n) or np.any(arm < 0):
                raise ValueError(
                    f'armature needs 1 or {self.n} values >= 0 (one per joint), got {arm.tolist()}'
                )
            full_arm = np.asarray(model.armature, dtype=float).copy()
            full_arm[self.index] = np.resize(arm, self.n)
            model.armature = full_arm
        self.armature = np.asarray(model.armature)[self.index].copy()
        self._with_armature = bool(np.any(self.armature != 0.0) or armature_columns)
        self.friction = bool(friction)
        self.friction_velocity_scale = float(friction_velocity_scale)
        if self.friction and not self.friction_velocity_scale > 0:
            raise ValueError(
                'friction_velocity_scale must be > 0 (the tanh of the smooth '
                f'Coulomb term), got {friction_velocity_scale}'
            )
        labels, values = self._parameter_vector()
        self.labels = tuple(labels)
        self.theta = np.concatenate(values)
        self.bodies = tuple(self._body_name(i) for i in range(1, model.njoints))
        self._qp = np.zeros(model.nq)
        self._vp = np.zeros(model.nv)
        self._ap = np.zeros(model.nv)
        self._zero = np.zeros(model.nv)

    def _parameter_vector(self) -> tuple[list[str], list[FloatArray]]:
        """The labels and values of θ (§7.2, §7.8): 10 standard parameters per body, then the
        armatures (when modelled) and the friction coefficients (when on), per joint."""
        model = self.model
        labels: list[str] = []
        values: list[FloatArray] = []
        for i in range(1, model.njoints):
            link = self._body_name(i)
            labels += [f'{link}.{k}' for k in KINDS]
            values.append(np.asarray(model.inertias[i].toDynamicParameters()).reshape(-1))
        if self._with_armature:
            labels += [f'{j}.armature' for j in self.joint_names]
            values.append(self.armature)
        if self.friction:
            labels += [f'{j}.viscous' for j in self.joint_names]
            labels += [f'{j}.coulomb' for j in self.joint_names]
            values += [
                np.asarray(model.damping)[self.index].copy(),
                np.asarray(model.friction)[self.index].copy(),
            ]
        return labels, values

    @staticmethod
    def _locked_value(full: Any, q_ref: FloatArray, name: str) -> float:
        jm = full.joints[full.getJointId(name)]
        if jm.nq == 2:
            return float(np.arctan2(q_ref[jm.idx_q + 1], q_ref[jm.idx_q]))
        return float(q_ref[jm.idx_q])

    def _body_name(self, i: int) -> str:
        for f in self.model.frames:
            if f.parentJoint == i and f.type == self._pin.FrameType.BODY:
                return f.name
        return self.model.names[i]

    @property
    def n_parameters(self) -> int:
        return self.theta.size

    # ---- Pinocchio order <-> command order
    def _to_pin(self, v: ArrayLike, out: FloatArray) -> FloatArray:
        out[self.index] = v
        return out

    def regressor(self, q: ArrayLike, qd: ArrayLike, s: ArrayLike, sdot: ArrayLike) -> FloatArray:
        """Y(q, q', s, sdot) of §7.1 (n x p, rows in command order), from two regressor calls:
        2 R(q, q' + s/8, sdot/2) - R(q, sqrt2 (q' - s/8), 0) = B sdot + 2 [h(q' + s/8)
        - h(q' - s/8)] + g = B sdot + C(q, q') s + g (h quadratic, gravity once)."""
        pin, m, d = self._pin, self.model, self.data
        qd = np.asarray(qd, dtype=float)
        s = np.asarray(s, dtype=float)
        qp = self._to_pin(q, self._qp)
        vp = self._vp
        vp[self.index] = qd + 0.125 * s
        ap = self._ap
        ap[self.index] = 0.5 * np.asarray(sdot, dtype=float)
        y = pin.computeJointTorqueRegressor(m, d, qp, vp, ap).copy()
        y *= 2.0
        vp[self.index] = _SQRT2 * (qd - 0.125 * s)
        y -= pin.computeJointTorqueRegressor(m, d, qp, vp, self._zero)
        y = y[self.index]
        if self._with_armature:
            y = np.hstack([y, np.diag(np.asarray(sdot, dtype=float))])
        if self.friction:
            y = np.hstack([y, np.diag(qd), np.diag(np.tanh(qd / self.friction_velocity_scale))])
        return y

    def friction_torque(self, qd: ArrayLike, viscous: ArrayLike, coulomb: ArrayLike) -> FloatArray:
        """F_v q' + F_c tanh(q'/v_s) per joint (§7.8), the plant's and the regressor's."""
        qd = np.asarray(qd, dtype=float)
        return viscous * qd + coulomb * np.tanh(qd / self.friction_velocity_scale)

    def inertia_regressor(self, q: ArrayLike, a: ArrayLike) -> FloatArray:
        """The n x p matrix W with W theta = B(q) a for any parameters theta: R(q, 0, a) -
        R(q, 0, 0) (two calls), so a storage function needs B only of the true parameters."""
        pin, m, d = self._pin, self.model, self.data
        qp = self._to_pin(q, self._qp)
        w = pin.computeJointTorqueRegressor(m, d, qp, self._zero, self._to_pin(a, self._ap)).copy()
        w -= pin.computeJointTorqueRegressor(m, d, qp, self._zero, self._zero)
        w = w[self.index]
        if self._with_armature:
            w = np.hstack([w, np.diag(np.asarray(a, dtype=float))])
        if self.friction:
            w = np.hstack([w, np.zeros((self.n, 2 * self.n))])
        return w

    def inertia(self, q: ArrayLike) -> FloatArray:
        """B(q) in command order (symmetric: Pinocchio's crba fills the upper triangle)."""
        b = self._pin.crba(self.model, self.data, self._to_pin(q, self._qp))
        b = np.triu(b) + np.triu(b, 1).T
        return b[np.ix_(self.index, self.index)]

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> FloatArray:
        """C(q, q') in command order, Christoffel form (so Bdot - 2C is skew, (P1))."""
        c = self._pin.computeCoriolisMatrix(
            self.model, self.data, self._to_pin(q, self._qp), self._to_pin(qd, self._vp)
        )
        return c[np.ix_(self.index, self.index)]

    def gravity(self, q: ArrayLike) -> FloatArray:
        g = self._pin.computeGeneralizedGravity(self.model, self.data, self._to_pin(q, self._qp))
        return g[self.index]

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> FloatArray:
        """B(q) q'' + C(q, q') q' + g(q) (RNEA) in command order."""
        tau = self._pin.rnea(
            self.model,
            self.data,
            self._to_pin(q, self._qp),
            self._to_pin(qd, self._vp),
            self._to_pin(qdd, self._ap),
        )
        return tau[self.index]

    def acceleration(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> FloatArray:
        """q'' of B q'' + C q' + g = tau by the articulated-body algorithm, command order."""
        qdd = self._pin.aba(
            self.model,
            self.data,
            self._to_pin(q, self._qp),
            self._to_pin(qd, self._vp),
            self._to_pin(tau, self._ap),
        )
        return qdd[self.index]

    def energy(self, q: ArrayLike, qd: ArrayLike) -> float:
        """Kinetic + potential energy (the u = w = 0 conservation check)."""
        pin, m, d = self._pin, self.model, self.data
        qp = self._to_pin(q, self._qp).copy()
        vp = self._to_pin(qd, self._vp).copy()
        return pin.computeKineticEnergy(m, d, qp, vp) + pin.computePotentialEnergy(m, d, qp)


def urdf_text_of(params: Params | None) -> str | None:
    """The URDF text a node's parameters ran with when it came from ``urdf_path`` (None when
    ``robot_description`` holds it already, the model is not urdf, or the file is gone): a
    recorder and the offline writer store it next to the parameters (custom_data
    ``<node>_urdf``), so a bag carries its arm wherever it is analysed."""
    p = params or {}
    if p.get('model') != 'urdf' or p.get('robot_description') or not p.get('urdf_path'):
        return None
    try:
        return urdf_xml('', p['urdf_path'])
    except (OSError, ValueError):
        return None


def load_model(params: Params) -> UrdfModel:
    """The UrdfModel of a node's flat parameters (``robot_description`` / ``urdf_path``,
    ``joints``, ``locked_positions``, ``gravity``; the controller's ``friction_columns``,
    ``friction_velocity_scale`` and ``armature_columns``, the sim's ``armature``, §7.8)."""
    return UrdfModel(
        urdf_xml(params.get('robot_description', ''), params.get('urdf_path', '')),
        params.get('joints') or (),
        params.get('locked_positions') or (),
        params.get('gravity', 9.81),
        bool(params.get('friction_columns', False)),
        params.get('friction_velocity_scale', 0.05),
        params.get('armature') or (),
        bool(params.get('armature_columns', False)),
    )


def _controlled_joints(full: Any, joints: tuple[str, ...]) -> tuple[tuple[str, ...], list[str]]:
    """(the controlled joints, the locked ones) of a full Pinocchio model: ``joints`` (default:
    every movable joint), each a 1-DoF movable joint named once; the other movable joints
    are locked."""
    movable: list[str] = []
    unsupported: dict[str, Any] = {}
    for i in range(1, full.njoints):
        jm = full.joints[i]
        if jm.nv == 0:
            continue
        movable.append(full.names[i])
        if jm.nq != 1 or jm.nv != 1:
            unsupported[full.names[i]] = jm
    joints = joints or tuple(movable)
    for name in joints:
        if name in unsupported:
            jm = unsupported[name]
            raise ValueError(
                f"joint '{name}' ({jm.shortname()}) has {jm.nq} position "
                "coordinates: only 1-DoF revolute and prismatic joints can be "
                "controlled (declare a continuous joint revolute with limits, or "
                "leave it out of joints to lock it)"
            )
    dup = sorted({j for j in joints if joints.count(j) > 1})
    if dup:
        raise ValueError(f'joints names {dup} more than once')
    unknown = [j for j in joints if j not in movable]
    if unknown:
        raise ValueError(
            f'joints {unknown} are not movable joints of the URDF (its movable joints: {movable})'
        )
    return joints, [j for j in movable if j not in joints]


def _locking_configuration(pin: Any, full: Any, locked: list[str], locked_positions: ArrayLike) -> FloatArray:
    """The configuration of the full model the locked joints are frozen at: their
    ``locked_positions`` (one per locked joint, or none: 0 clipped into the joint's limits;
    a continuous joint at angle 0)."""
    lp = np.asarray(locked_positions, dtype=float).reshape(-1)
    if lp.size not in (0, len(locked)):
        raise ValueError(
            f'locked_positions needs {len(locked)} values (one per locked joint '
            f'{locked}) or none, got {lp.size}'
        )
    q_ref = np.asarray(pin.neutral(full), dtype=float)
    for k, name in enumerate(locked):
        jm = full.joints[full.getJointId(name)]
        iq = jm.idx_q
        if jm.nq == 2 and jm.nv == 1:  # continuous: (cos, sin) of the angle
            angle = lp[k] if lp.size else 0.0
            q_ref[iq : iq + 2] = (np.cos(angle), np.sin(angle))
        elif jm.nq != 1:
            raise ValueError(
                f"joint '{name}' ({jm.shortname()}) cannot be locked at a "
                "position: only 1-DoF joints are supported"
            )
        else:
            lo, hi = full.lowerPositionLimit[iq], full.upperPositionLimit[iq]
            q_ref[iq] = lp[k] if lp.size else float(np.clip(0.0, lo, hi))
    return q_ref
