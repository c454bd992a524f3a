"""The configured laws: Theorem 1 (adaptive nonlinear H-infinity, paper eq. 10), the rigid
baselines, Theorem 2 and the motor PD.

Every law is a numba kernel ``kernel(x, ref, thhat, gains, const, u_out, thdot_out)``
(docs/architecture.md, :mod:`.kernels`) wrapped by a :class:`Law`, which owns the gains,
checks their conditions (§1.3) and packs them. ``make_law(params)`` builds one from the controller's
ROS parameters (:mod:`robot_hinf_control.params`), so the controller node, the offline
simulator and the bag analysis all build the very same object.

Rigid gains vector: ``(gamma, beta1, alpha2, alpha3, Gamma_1..Gamma_5)``.
"""

from __future__ import annotations


import numpy as np

from .. import params as P
from .._types import ArrayLike, FloatArray, Params
from ..param_structs import ControllerParams
from ..model.arm import JOINTS, RIGID_LABELS, ArmParameters
from .conditions import GainError, check_pd_gains, check_theorem1_gains, linear_pd_gains
from ..model.limits import effort_limits
from ..motion.profiles import Trajectory, make_trajectory
from .kernels import LAW_ID, _RIGID_MODE, evaluate_law, law_post_step


# Motor PD: kp = the joint stiffness (1000 N m/rad) makes the series stiffness k kp/(k + kp)
# = 500 N m/rad, four times the gravity gradient at the origin (122.6 N m/rad), so the
# gravity-compensated equilibrium is stable (Tomei 1991); kd = 60 damps the motor
# (J = 0.5). The linear H-inf gains of §1.5 (Kp = 40.5) would let the arm fall over.
MOTOR_PD_DEFAULT = (1000.0, 60.0)


def _per_joint(v: ArrayLike, name: str) -> FloatArray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 2)
    if a.size != 2:
        raise GainError(f'{name} needs 1 or 2 values (one per joint), got {a.size}')
    return a


class Law:
    """What every configured law is, on either arm: the controller's parameters resolved
    (names of params.CONTROLLER; missing entries take the table's defaults), gains checked and
    packed, initial estimates built, and ``evaluate`` / ``post_step`` / ``with_changes``.
    Build one with :func:`make_law`; :class:`ClosedFormLaw` (the two-link arms) and
    :class:`.urdf_law.UrdfLaw` (model urdf) are the two kinds.
    """

    urdf = False
    law_id: int  # the kernels' law id (kernels.LAW_ID); -1: evaluated in Python
    # what every law has once configured (set by the subclass's __init__)
    params: ControllerParams
    name: str
    model: str
    gamma: float
    notes: list[str]
    trajectory: Trajectory
    effort_limit: FloatArray
    joint_names: tuple[str, ...]
    gains: FloatArray
    const: FloatArray
    labels: tuple[str, ...]
    thhat0: FloatArray

    def _resolve(self, params: Params | None) -> ControllerParams:
        """self.params, name, gamma and notes from the controller's parameters."""
        try:
            self.params = P.resolve('controller', params)
        except ValueError as exc:  # a value outside its numerically safe range
            raise GainError(str(exc)) from None
        p = self.params
        self.name = p.law
        self.gamma = float(p.gamma)
        self.notes = []  # non-fatal remarks of the configuration (e.g. an estimate mapped onto D)
        return p

    def _initial(self, vector: FloatArray, where: str = '') -> FloatArray:
        """thhat0: ``initial_estimates`` when given (one per entry of vector), else
        ``initial_estimate_scale`` x vector (the nominal model's values)."""
        if self.params.initial_estimates:
            return self._explicit_initial(vector.size, where)
        return float(self.params.initial_estimate_scale) * vector

    def _explicit_initial(self, n: int, where: str = '') -> FloatArray:
        th = np.asarray(self.params.initial_estimates, dtype=float)
        if th.size != n:
            raise GainError(f'initial_estimates needs {n} values for law {self.name}{where}, got {th.size}')
        return th.copy()

    @property
    def n_estimates(self) -> int:
        return len(self.labels)

    def reference(self, t: float) -> FloatArray:
        return self.trajectory.eval_many(np.array([t]))[0]

    @property
    def has_storage(self) -> bool:
        """Whether the law has a storage function V (:mod:`.storage`)."""
        raise NotImplementedError

    def evaluate(self, x: ArrayLike, ref: FloatArray, thhat: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """One law evaluation: returns (u, thhat_dot)."""
        raise NotImplementedError

    def post_step(self, thhat: FloatArray) -> None:
        """After each complete step of the estimates, in place."""
        raise NotImplementedError

    def with_changes(self, changes: Params) -> Law:
        """A new law with some parameters changed, or GainError naming the broken condition."""
        return make_law(self._changed(changes))

    def _changed(self, changes: Params) -> ControllerParams:
        """self.params with ``changes`` coerced and checked (only those: the rest is resolved)."""
        try:
            return P.changed(self.params, changes)
        except ValueError as exc:  # a value outside its numerically safe range
            raise GainError(str(exc)) from None


class ClosedFormLaw(Law):
    """A law on the closed-form two-link arms (rigid_2link, elastic_2link): Theorem 1, the
    rigid baselines, Theorem 2 and the motor PD, evaluated by the kernels of
    :mod:`.kernels` (Theorem 2: :mod:`.elastic_law`)."""

    def __init__(self, params: Params | None):
        p = self._resolve(params)
        self.model = p.model
        self.law_id = LAW_ID[self.name]
        self.nominal = ArmParameters.from_mapping(p)
        self.trajectory = make_trajectory(p.trajectory)
        self.effort_limit = effort_limits(p.effort_limit)
        self.joint_names = JOINTS
        if self.name == 'elastic_adaptive_hinf' and self.model != 'elastic_2link':
            raise GainError('law elastic_adaptive_hinf needs model elastic_2link')
        if self.name == 'motor_pd' and self.model != 'elastic_2link':
            raise GainError('law motor_pd needs model elastic_2link')
        self._configure()

    # ---- configuration per family
    def _configure(self) -> None:
        p = self.params
        n = self.name
        if n in _RIGID_MODE:
            self.mode = _RIGID_MODE[n]
            adaptive = self.mode < 2
            check_theorem1_gains(
                p.gamma, p.beta1, p.alpha2, p.alpha3, p.adaptation_gain if adaptive else None
            )
            gam = np.asarray(p.adaptation_gain, dtype=float)
            gam = np.repeat(gam, 5) if gam.size == 1 else gam
            self.gains = np.concatenate([[p.gamma, p.beta1, p.alpha2, p.alpha3], gam])
            self.const = self.nominal.a.copy()
            if adaptive:
                self.labels = RIGID_LABELS
                self.thhat0 = self._initial(self.nominal.a)
            else:
                self.labels, self.thhat0 = (), np.zeros(0)
        elif n in ('pd', 'motor_pd'):
            if n == 'pd':
                kp0, kd0 = linear_pd_gains(p.gamma if p.gamma > 0 else 0.1, p.beta1, p.alpha2, p.alpha3)
            else:
                kp0, kd0 = MOTOR_PD_DEFAULT
            kp = _per_joint(p.kp or np.atleast_1d(kp0), 'kp')
            kd = _per_joint(p.kd or np.atleast_1d(kd0), 'kd')
            check_pd_gains(kp, kd)
            self.gains = np.concatenate([kp, kd])
            self.const = np.concatenate([self.nominal.a, self.nominal.k])
            self.labels, self.thhat0 = (), np.zeros(0)
        else:
            self._configure_elastic()

    def _configure_elastic(self) -> None:
        """Theorem 2 (§2.8): gains, a priori bounds, initial estimates per §2.7."""
        from . import elastic_law as E

        p = self.params
        G = np.asarray(p.adaptation_gain, dtype=float).reshape(-1)
        if G.size != 6:
            raise GainError(f'Theorem 2 needs six adaptation gains G1..G6 in adaptation_gain, got {G.size}')
        delta = np.asarray(p.delta, dtype=float).reshape(-1)
        if delta.size != 2:
            raise GainError(f'delta needs one value per joint (2), got {delta.size}')
        try:
            self.gains, self.const = E.pack_gains(
                {k: p[k] for k in E.SCALAR_GAINS} | {'G': tuple(G), 'delta': tuple(delta)}
            )
            self.labels = E.ELASTIC_ESTIMATE_LABELS
            if p.initial_estimates:
                th0 = self._explicit_initial(len(self.labels))
            else:
                th0 = E.initial_estimates(self.nominal.elastic_vector(), p.initial_estimate_scale)
            th0, self.notes = E.check_initial_estimates(th0, self.gains, self.const)
        except ValueError as exc:
            raise GainError(str(exc)) from None
        self.thhat0 = th0

    # ---- evaluation
    @property
    def has_storage(self) -> bool:
        return self.name in (
            'adaptive_hinf',
            'slotine_li',
            'computed_torque_hinf',
            'computed_torque',
            'elastic_adaptive_hinf',
        )

    def evaluate(self, x: ArrayLike, ref: FloatArray, thhat: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """One law evaluation: returns (u, thhat_dot); nothing is stored."""
        u = np.empty(2)
        thdot = np.zeros(self.n_estimates)
        evaluate_law(
            self.law_id,
            np.asarray(x, dtype=float),
            ref,
            np.asarray(thhat, dtype=float),
            self.gains,
            self.const,
            u,
            thdot,
        )
        return u, thdot

    def post_step(self, thhat: FloatArray) -> None:
        """After an Euler/RK4 step of the estimates (elastic: map thhat4, thhat6 onto D)."""
        law_post_step(self.law_id, thhat, self.gains, self.const)


def make_law(params: Params | None) -> Law:
    """The configured law of the controller's parameters: :class:`.urdf_law.UrdfLaw` for model
    urdf, else :class:`ClosedFormLaw`. Raises GainError naming a broken condition."""
    if dict(params or {}).get('model') == 'urdf':
        from .urdf_law import UrdfLaw  # Pinocchio's side loads only for a URDF arm

        return UrdfLaw(params)
    return ClosedFormLaw(params)
