"""A :class:`Run`: the sampled series of one experiment aligned on the ``joint_states`` stamps
(docs/architecture.md, "Bag samples at stamp t_k"), from an offline result
(:func:`run_from_sim`) or a bag (:mod:`.bag_runs`); the law a Run's controller parameters build.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from .. import params as P
from .._types import FloatArray, IntArray, Params

if TYPE_CHECKING:
    from ..control.laws import Law
    from ..model.plant import SimPlant
    from ..simulation.simulate import SimResult


CONVERGENCE_FRACTION = 0.10
RESIDUAL_TOLERANCE = 1e-3  # relative to max(V(0), 1): §6.1 sampled-data tolerance
LINK_JOINTS = ('joint1', 'joint2')
MOTOR_JOINTS = ('joint1_motor', 'joint2_motor')

TOPICS = {
    'joint_states': 'sensor_msgs/msg/JointState',
    'effort_commands': 'std_msgs/msg/Float64MultiArray',
    'disturbance': 'sensor_msgs/msg/JointState',
    'sim/true_parameters': 'sensor_msgs/msg/JointState',
    'controller/parameter_estimates': 'sensor_msgs/msg/JointState',
    'controller/reference': 'sensor_msgs/msg/JointState',
    'controller/tracking_error': 'sensor_msgs/msg/JointState',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
}


NO_ESTIMATES = ('pd', 'motor_pd', 'computed_torque', 'computed_torque_hinf')


class AnalysisError(ValueError):
    """A run cannot be analysed (e.g. no joint states); the message says why."""


# ---------------------------------------------------------------------------------- the data


@dataclass
class Run:
    """Sampled series of one experiment, row k = the sample at stamp ``t_ns[k]``."""

    name: str
    t_ns: IntArray  # (N,) int64 stamps of joint_states
    model: str  # 'rigid_2link' | 'elastic_2link' | 'urdf'
    x: FloatArray  # (N, 4 | 8 | 2n) state (NaN where unknown)
    e1: FloatArray  # (N, 2 | n)
    e2: FloatArray  # (N, 2 | n)
    u: FloatArray  # (N, 2 | n) command computed at t_k
    w: FloatArray | None = None  # (N, 2 | 4 | n) disturbance at t_k (None: not recorded)
    thhat: FloatArray | None = None  # (N, n) estimates at t_k (None: none)
    labels: tuple[str, ...] = ()
    true: dict[str, float] | None = None  # label -> true value (sim/true_parameters)
    sim_params: dict[str, Any] | None = None
    controller_params: dict[str, Any] | None = None
    # [(sample index, {param: value})]
    gain_changes: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    log_ns: IntArray | None = None  # recording time of each joint_states sample
    # [(log_ns, status name, {key: value})]
    diagnostics: list[tuple[int, str, dict[str, Any]]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # contract topics not in the bag
    est_exact: np.ndarray | None = None  # samples whose estimates were published (None: all)
    answered: np.ndarray | None = None  # samples a stamped command answers (None: unknown)
    applied: FloatArray | None = None  # joint_states effort of the actuated joints (u_{k-1})
    diverged_at: float | None = None  # plant divergence time [s] (None: none)
    recorder_losses: dict[str, Any] | None = None  # {topic: {recorded, lost, gaps}} (the recorder's count)
    iz: FloatArray | None = None  # optional RK4-integrated int|z|^2 (continuous variant)
    iw: FloatArray | None = None
    joints: tuple[str, ...] = LINK_JOINTS  # controlled (link) joints, command order (URDF: n names)
    robot: str | None = None  # URDF arms: the robot's name (<robot name=...>)
    ref_origin_ns: int = 0  # stamp where the reference's time is 0 (reference_time)

    @property
    def t(self) -> FloatArray:
        return np.asarray(self.t_ns * 1e-9, dtype=np.float64)

    @property
    def t_ref(self) -> FloatArray:
        """The time the controller evaluated its reference at: the stamp, or with
        ``reference_time: first_state`` the stamp minus the first answered state's (as the
        controller computes it: (t_ns - origin_ns) * 1e-9)."""
        if not self.ref_origin_ns:
            return self.t
        return np.asarray((self.t_ns - self.ref_origin_ns) * 1e-9, dtype=np.float64)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def urdf(self) -> bool:
        return self.model == 'urdf'

    @property
    def elastic(self) -> bool:
        return self.model == 'elastic_2link'


def run_from_sim(
    result: SimResult,
    plant: SimPlant,
    law: Law,
    name: str = 'offline',
    sim_params: Params | None = None,
    controller_params: Params | None = None,
) -> Run:
    """A Run from an offline :class:`simulate.SimResult` (the ground truth of the tests)."""
    labels, values = plant.true_parameters()
    robot = getattr(plant, 'robot', None)
    return Run(
        name=name,
        t_ns=np.asarray(result.t_ns),
        model=plant.model,
        x=result.x,
        e1=result.e1,
        e2=result.e2,
        u=result.u,
        w=result.w,
        thhat=result.thhat if law.n_estimates else None,
        labels=tuple(law.labels),
        true=dict(zip(labels, np.asarray(values, dtype=float).tolist())),
        sim_params=dict(plant.params if sim_params is None else sim_params),
        controller_params=dict(law.params if controller_params is None else controller_params),
        log_ns=np.asarray(result.t_ns),
        iz=result.iz,
        iw=result.iw,
        joints=tuple(plant.link_joints),
        robot=robot.name if robot is not None else None,
    )


# ------------------------------------------------------------------------- parameter helpers


def known_params(node: str, d: Mapping[str, Any] | None) -> dict[str, Any]:
    """Only the parameters the table of ``node`` defines (drops use_sim_time etc.)."""
    names = {p.name for p in P.TABLES[node]}
    return {k: v for k, v in (d or {}).items() if k in names}


def build_law(controller_params: Mapping[str, Any] | None) -> Law:
    from ..control.laws import make_law

    return make_law(known_params('controller', controller_params))


def law_label(params: Mapping[str, Any] | None) -> str:
    """Short legend text of a law and its gains, e.g. ``adaptive_hinf γ=0.1 Γ=200``."""
    p = P.resolve('controller', known_params('controller', params or {}))
    name = p['law']

    def num(v: Any) -> str:
        v = np.atleast_1d(np.asarray(v, dtype=float))
        if v.size and np.all(v == v[0]):
            return f'{v[0]:g}'
        return ','.join(f'{x:g}' for x in v)

    if name in ('pd', 'motor_pd'):
        gains = build_law(p).gains  # the law resolves its default gains: one place decides them
        h = gains.size // 2  # (Kp per joint, Kd per joint): 2 + 2, or n + n (URDF)
        return f"{name} Kp={num(gains[0:h])} Kd={num(gains[h:])}"
    # URDF adaptation options that change the update (control-law.md §7.6-§7.8), when not default
    extra = ''.join(
        f' {p[k]}'
        for k, default in (('adaptation_geometry', 'euclidean'), ('adaptation_robust', 'none'))
        if p['model'] == 'urdf' and p[k] != default
    )
    extra += ' friction' if p['model'] == 'urdf' and p['friction_columns'] else ''
    if name == 'slotine_li':
        return f"{name} Γ={num(p['adaptation_gain'])}{extra}"
    if name == 'computed_torque':
        return name
    if name == 'computed_torque_hinf':
        return f"{name} γ={p['gamma']:g}"
    if name == 'elastic_adaptive_hinf':
        return f"{name} γ={p['gamma']:g} G={num(p['adaptation_gain'])}"
    return f"{name} γ={p['gamma']:g} Γ={num(p['adaptation_gain'])}{extra}"
