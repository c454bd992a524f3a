"""The simulated plants (rigid and elastic two-link arm) and their fixed-step integrator.

The sim node and the offline simulator both advance the plant with :func:`plant_step`:
classical RK4 with ``substeps`` steps per control period, command u and disturbance w held
(zero-order hold, control-law.md §6.1 sampled-data variant).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from .. import params as P
from .._types import ArrayLike, FloatArray, Params
from .arm import JOINTS, MOTOR_JOINTS, RIGID_LABELS, ArmParameters
from .disturbance import make_disturbance
from .dynamics import elastic_rhs, rigid_rhs, static_motor_positions
from .limits import effort_limits, saturate, urdf_effort_limits
from ..jit import kernel

if TYPE_CHECKING:
    from .urdf_model import UrdfModel

MODELS = ('rigid_2link', 'elastic_2link', 'urdf')
MODEL_ID = {m: i for i, m in enumerate(MODELS)}
ELASTIC_PHYSICAL_LABELS = RIGID_LABELS + ('k1', 'k2', 'J1', 'J2')


@kernel
def plant_rhs(
    model_id: int, x: FloatArray, u: FloatArray, w: FloatArray, p: FloatArray, dx: FloatArray
) -> None:
    if model_id == 0:
        rigid_rhs(x, u, w, p, dx)
    else:
        elastic_rhs(x, u, w, p, dx)


@kernel
def rk4_step(model_id: int, x: FloatArray, u: FloatArray, w: FloatArray, p: FloatArray, h: float) -> None:
    """One classical RK4 step of length h with u and w held; updates x in place."""
    n = x.size
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    plant_rhs(model_id, x, u, w, p, k1)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * h * k1[i]
    plant_rhs(model_id, tmp, u, w, p, k2)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * h * k2[i]
    plant_rhs(model_id, tmp, u, w, p, k3)
    for i in range(n):
        tmp[i] = x[i] + h * k3[i]
    plant_rhs(model_id, tmp, u, w, p, k4)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@kernel
def plant_step(
    model_id: int, x: FloatArray, u: FloatArray, w: FloatArray, p: FloatArray, dt: float, substeps: int
) -> None:
    """Advance x in place over one period dt = substeps RK4 steps (u, w held)."""
    h = dt / substeps
    for _ in range(substeps):
        rk4_step(model_id, x, u, w, p, h)


@kernel
def runaway_index(x: FloatArray, max_velocity: float, max_position: float) -> int:
    """-1 while x (blocks of (q1, q2, q1', q2')) is finite, every velocity within
    +-max_velocity and every position within +-max_position (0 = that check off); -2 if x is
    not finite; else the index into x of the first offending entry."""
    for i in range(x.size):
        if not np.isfinite(x[i]):
            return -2
    for i in range(x.size):
        v = abs(x[i])
        if (i % 4) >= 2:
            if max_velocity > 0.0 and v > max_velocity:
                return i
        elif max_position > 0.0 and v > max_position:
            return i
    return -1


def make_plant(params: Params | None) -> SimPlant:
    """The configured plant of the sim's parameters (names of params.SIM): :class:`UrdfPlant`
    for model urdf, else :class:`Plant` (the two-link arms), as
    :func:`robot_hinf_control.control.laws.make_law` builds the law."""
    if dict(params or {}).get('model') == 'urdf':
        return UrdfPlant(params)
    return Plant(params)


class Plant:
    """A two-link plant (rigid_2link, elastic_2link) from the sim's parameters (names of
    params.SIM). Build any plant with :func:`make_plant`: model urdf is a :class:`UrdfPlant`."""

    def __init__(self, params: Params | None):
        self.params = P.resolve('sim', params)
        p = self.params
        if p.model == 'urdf':
            # Plant(params) used to return a UrdfPlant here; say where that went
            raise ValueError(
                "Plant is the two-link plant: build model 'urdf' with "
                'make_plant(params), which returns a UrdfPlant'
            )
        self.model = p.model
        self.model_id = MODEL_ID[self.model]
        self.arm = ArmParameters.from_mapping(p)
        self.elastic = self.model == 'elastic_2link'
        self.p = self.arm.elastic_vector() if self.elastic else self.arm.rigid_vector()
        self.nx = 8 if self.elastic else 4
        self.nw = 4 if self.elastic else 2
        self.rate_hz = float(p.rate_hz)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.substeps = int(p.substeps)
        self.effort_limit = self.actuator_limits(p.effort_limit)
        self.disturbance = make_disturbance(p.disturbance, self.nw)
        self.link_joints = JOINTS
        self.joint_names = JOINTS + MOTOR_JOINTS if self.elastic else JOINTS
        self.disturbance_names = JOINTS + MOTOR_JOINTS if self.elastic else JOINTS
        self.saturated = 0

    @property
    def dt(self) -> float:
        return self.period_ns * 1e-9

    def actuator_limits(self, value: ArrayLike) -> FloatArray:
        """The per-joint actuator limits of an ``effort_limit`` value (also a live change)."""
        return effort_limits(value)

    def initial_state(self) -> FloatArray:
        q0 = np.asarray(self.params.initial_positions, dtype=float)
        v0 = np.asarray(self.params.initial_velocities, dtype=float)
        if q0.size != 2 or v0.size != 2:
            raise ValueError('initial_positions and initial_velocities need 2 values each')
        if not self.elastic:
            return np.concatenate([q0, v0])
        return np.concatenate([q0, v0, static_motor_positions(q0, self.p), v0])

    def true_parameters(self) -> tuple[tuple[str, ...], FloatArray]:
        """(labels, values): every parameter label the core defines for this model."""
        if not self.elastic:
            return RIGID_LABELS, self.p.copy()
        from ..control import elastic_law as E

        labels = ELASTIC_PHYSICAL_LABELS + tuple(E.ELASTIC_ESTIMATE_LABELS)
        return labels, np.concatenate([self.p, E.true_estimate_vector(self.p)])

    def true_for(self, labels: Sequence[str]) -> FloatArray:
        """The true values matching a law's estimate labels (NaN where the plant has none)."""
        names, values = self.true_parameters()
        lookup = dict(zip(names, values))
        return np.array([lookup.get(lab, np.nan) for lab in labels])

    def runaway(self, x: FloatArray, max_velocity: float, max_position: float = 0.0) -> str | None:
        """None while the state is finite, every joint (link and motor) is no faster than
        ``max_velocity`` and within +-``max_position`` (0 = that check off); else the reason,
        naming the joint."""
        i = runaway_index(x, float(max_velocity), float(max_position))
        if i == -1:
            return None
        if i == -2:
            return 'state not finite'
        joint = self.joint_names[2 * (i // 4) + i % 2]
        if i % 4 >= 2:
            return f'|velocity| of {joint} = {abs(x[i]):.4g} rad/s > runaway_velocity {max_velocity:g}'
        return f'|position| of {joint} = {abs(x[i]):.4g} rad > runaway_position {max_position:g}'

    def step(self, x: FloatArray, u: ArrayLike, w: ArrayLike) -> FloatArray:
        """One control period in place: saturate u by effort_limit, RK4 substeps.
        Returns the applied u; ``self.saturated`` is the number of entries clipped."""
        u = np.array(u, dtype=float)
        self.saturated = saturate(u, self.effort_limit)
        plant_step(self.model_id, x, u, np.asarray(w, dtype=float), self.p, self.dt, self.substeps)
        return u

    def joint_efforts(self, x: ArrayLike, u_applied: ArrayLike) -> FloatArray:
        """Effort field of joint_states: actuator torque; elastic link joints: spring torque
        K (qm - ql). One sample (x of shape (nx,)) or a series (shape (N, nx))."""
        u_applied = np.asarray(u_applied, dtype=float)
        if not self.elastic:
            return u_applied
        x = np.asarray(x, dtype=float)
        spring = self.p[5:7] * (x[..., 4:6] - x[..., 0:2])
        return np.concatenate([spring, u_applied], axis=-1)


URDF_VELOCITY_FACTOR = 1.5  # x <limit velocity>: beyond it a real arm's safety layer stops
URDF_POSITION_MARGIN = 0.1  # rad (m) beyond <limit lower/upper>: past the hardware end stops


class UrdfPlant:
    """A rigid URDF arm (control-law.md §7): B q'' + C q' + g + w = u by Pinocchio's ABA,
    integrated like the two-link plants (RK4, ``substeps`` per period, u and w held).

    State x = (q, q') of the controlled joints in command order (``joints``); the other
    movable joints are locked (:class:`urdf_model.UrdfModel`). With ``urdf_limits`` (default)
    the URDF's joint limits are the robot's safety stop in :meth:`runaway`: a joint faster
    than 1.5 x its velocity limit or 0.1 beyond its position limits ends the run. Actuators saturate at
    ``effort_limit``; its table default means the URDF's ``<limit effort>``, and an explicit
    value is still capped by the URDF's (a real joint cannot exceed its rating).
    """

    elastic = False
    model_id = -1

    def __init__(self, params: Params | None, model: UrdfModel | None = None):
        from .urdf_model import load_model
        from ..motion.profiles import per_joint

        self.params = P.resolve('sim', params)
        p = self.params
        self.model = 'urdf'
        self.robot = model if model is not None else load_model(p)
        rb = self.robot
        n = self.n = rb.n
        self.p = rb.theta.copy()
        self.labels = rb.labels
        self.nx = 2 * n
        self.nw = n
        self.rate_hz = float(p.rate_hz)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.substeps = int(p.substeps)
        self.effort_limit = self.actuator_limits(p.effort_limit)
        self.disturbance = make_disturbance(p.disturbance, n)
        self.link_joints = rb.joint_names
        self.joint_names = rb.joint_names
        self.disturbance_names = rb.joint_names
        # the URDF's limits as the robot's safety stop (§7.4): where the URDF gives them
        self.check_limits = bool(p.urdf_limits)
        vel = rb.velocity_limit
        self._vmax = np.where(np.isfinite(vel) & (vel > 0), URDF_VELOCITY_FACTOR * vel, np.inf)
        finite = np.isfinite(rb.lower) & np.isfinite(rb.upper) & (rb.upper - rb.lower < 1e6)
        self._qlo = np.where(finite, rb.lower - URDF_POSITION_MARGIN, -np.inf)
        self._qhi = np.where(finite, rb.upper + URDF_POSITION_MARGIN, np.inf)
        self._q0 = np.asarray(per_joint(p.initial_positions, n, 'initial_positions'))
        self._v0 = np.asarray(per_joint(p.initial_velocities, n, 'initial_velocities'))
        self.saturated = 0
        # joint friction F_v q' + F_c tanh(q'/v_s) (control-law.md §7.8), none by default
        self.friction_viscous = np.asarray(
            per_joint(p.friction_viscous, n, 'friction_viscous') if p.friction_viscous else np.zeros(n),
            dtype=float,
        )
        self.friction_coulomb = np.asarray(
            per_joint(p.friction_coulomb, n, 'friction_coulomb') if p.friction_coulomb else np.zeros(n),
            dtype=float,
        )
        self._friction = bool(np.any(self.friction_viscous) or np.any(self.friction_coulomb))

    @property
    def dt(self) -> float:
        return self.period_ns * 1e-9

    def actuator_limits(self, value: Sequence[float] | np.ndarray) -> FloatArray:
        """As :meth:`Plant.actuator_limits`: the URDF's limits by default, and a cap always."""
        return urdf_effort_limits(value, self.robot.effort_limit, cap=True)

    def initial_state(self) -> FloatArray:
        return np.concatenate([self._q0, self._v0])

    def true_parameters(self) -> tuple[tuple[str, ...], FloatArray]:
        """The URDF's standard parameters (``labels``, ``p``), and where the sim has friction
        the friction of every joint, ``<joint>.viscous`` and ``<joint>.coulomb`` (§7.8; a
        frictionless sim publishes what it always did, and the analysis takes a missing
        friction label as zero)."""
        if not self._friction:
            return self.labels, self.p.copy()
        names = self.robot.joint_names
        labels = self.labels + tuple(f'{j}.viscous' for j in names) + tuple(f'{j}.coulomb' for j in names)
        return labels, np.concatenate([self.p, self.friction_viscous, self.friction_coulomb])

    def true_for(self, labels: Sequence[str]) -> FloatArray:
        """True values for a law's labels (NaN where the plant has none; friction or armature
        the sim does not have is zero)."""
        lookup = dict(zip(*self.true_parameters()))
        zero = ('.viscous', '.coulomb', '.armature')
        return np.array([lookup.get(lab, 0.0 if lab.endswith(zero) else np.nan) for lab in labels])

    def rhs(self, x: FloatArray, u: FloatArray, w: FloatArray) -> FloatArray:
        n = self.n
        tau = u - w
        if self._friction:
            tau = tau - self.robot.friction_torque(x[n:], self.friction_viscous, self.friction_coulomb)
        return np.concatenate([x[n:], self.robot.acceleration(x[:n], x[n:], tau)])

    def step(self, x: FloatArray, u: ArrayLike, w: ArrayLike) -> FloatArray:
        """One control period in place (saturate u, RK4 substeps); returns the applied u."""
        u = np.array(u, dtype=float)
        self.saturated = saturate(u, self.effort_limit)
        w = np.asarray(w, dtype=float)
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = self.rhs(x, u, w)
            k2 = self.rhs(x + 0.5 * h * k1, u, w)
            k3 = self.rhs(x + 0.5 * h * k2, u, w)
            k4 = self.rhs(x + h * k3, u, w)
            x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return u

    def runaway(self, x: FloatArray, max_velocity: float, max_position: float = 0.0) -> str | None:
        """As :meth:`Plant.runaway`, on x = (q, q') of n joints."""
        n = self.n
        if not np.all(np.isfinite(x)):
            return 'state not finite'
        if max_velocity > 0:
            i = int(np.argmax(np.abs(x[n:])))
            if abs(x[n + i]) > max_velocity:
                return (
                    f'|velocity| of {self.joint_names[i]} = {abs(x[n + i]):.4g} rad/s > '
                    f'runaway_velocity {max_velocity:g}'
                )
        if max_position > 0:
            i = int(np.argmax(np.abs(x[:n])))
            if abs(x[i]) > max_position:
                return (
                    f'|position| of {self.joint_names[i]} = {abs(x[i]):.4g} rad > '
                    f'runaway_position {max_position:g}'
                )
        if self.check_limits:
            over = np.abs(x[n:]) > self._vmax
            if over.any():
                i = int(np.argmax(over))
                return (
                    f'|velocity| of {self.joint_names[i]} = {abs(x[n + i]):.4g} > '
                    f'{URDF_VELOCITY_FACTOR:g} x its URDF velocity limit '
                    f'{self._vmax[i] / URDF_VELOCITY_FACTOR:g} (urdf_limits)'
                )
            out = (x[:n] < self._qlo) | (x[:n] > self._qhi)
            if out.any():
                i = int(np.argmax(out))
                return (
                    f'position of {self.joint_names[i]} = {x[i]:.4g} is more than '
                    f'{URDF_POSITION_MARGIN:g} beyond its URDF limits '
                    f'[{self._qlo[i] + URDF_POSITION_MARGIN:g}, '
                    f'{self._qhi[i] - URDF_POSITION_MARGIN:g}] (urdf_limits)'
                )
        return None

    def joint_efforts(self, x: ArrayLike, u_applied: ArrayLike) -> FloatArray:
        return np.asarray(u_applied, dtype=float)


#: what :func:`make_plant` returns: the sim node and the offline loops take either
SimPlant = Plant | UrdfPlant
