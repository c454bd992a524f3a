"""What a configured law tracks, and what it commands when it does not track (control-law.md §0.4).

The generic reference machinery (pieces, degree-9 segments, transfers, JointTrajectory
splicing) is :mod:`robot_hinf_control.motion.reference`; this module binds it to a law: the
``reference.*`` parameters, the arm's limits (URDF position limits minus a margin, velocity
limits times a share), and the law's *nominal* model as the torque a planned motion may ask
for (a share of the effort limit; the rest is the feedback's headroom). The controller node,
the offline simulator and the bag analysis all plan through these functions, so a run started
off the reference is planned the same way in all three.

Also here: the torque a controller commands when it does not track (inactive, lost state,
shutdown): the gravity torque of the *estimated* model, g(q, thhat) = Y(q, 0, 0, 0) thhat
(with q' = s = s' = 0 the Slotine-Li regressor (P2) is the gravity regressor).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Sequence, TypeGuard, cast

import numpy as np

from .._types import ArrayLike, FloatArray, Params
from . import joint_trajectory as RJ
from . import reference as R
from . import timing as RT
from . import transfer as RS
from ..model.dynamics import regressor
from ..control.conditions import GainError

if TYPE_CHECKING:
    from ..control.laws import ClosedFormLaw, Law
    from ..control.urdf_law import UrdfLaw

SOURCES = ('profile', 'hold', 'trajectory')


def _per_joint_or_inf(value: ArrayLike, n: int, name: str) -> FloatArray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.size == 0:
        return np.full(n, np.inf)
    if v.size == 1:
        v = np.repeat(v, n)
    if v.size != n:
        raise GainError(f'{name} needs 1 value (every joint) or {n} (one per joint), got {v.size}')
    return np.where(v > 0, v, np.inf)


def limits_for(law: Law) -> RT.Limits:
    """reference.Limits of the motions the controller plans for ``law`` (§0.4): positions
    within the URDF limits minus ``reference.position_margin``; velocity
    ``reference.velocity_share`` x (``reference.max_velocity`` or the URDF's <limit
    velocity>); acceleration ``reference.max_acceleration`` (else unlimited: the effort share
    bounds it through the nominal torque)."""
    p = law.params
    n = len(law.joint_names)
    robot = getattr(law, 'robot', None)
    lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
    vel = np.full(n, np.inf)
    if robot is not None:
        m = float(p['reference.position_margin'])
        lo, hi = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
        finite = np.isfinite(lo) & np.isfinite(hi) & (hi - lo > 2 * m)
        lower = np.where(finite, lo + m, -np.inf)
        upper = np.where(finite, hi - m, np.inf)
        vl = np.asarray(robot.velocity_limit, float)
        vel = np.where(np.isfinite(vl) & (vl > 0), vl, np.inf)
    if p['reference.max_velocity']:
        vel = _per_joint_or_inf(p['reference.max_velocity'], n, 'reference.max_velocity')
    vel = vel * float(p['reference.velocity_share'])
    acc = _per_joint_or_inf(p['reference.max_acceleration'], n, 'reference.max_acceleration')
    return RT.Limits(lower=lower, upper=upper, velocity=vel, acceleration=acc)


def model_vector(law: Law, thhat: ArrayLike | None = None) -> FloatArray:
    """The parameter vector of the law's model torque: ``thhat`` for an adaptive law (its
    current estimates), else the nominal parameters (``law.const``'s model part)."""
    if (
        thhat is not None
        and law.n_estimates
        and np.size(thhat) == law.n_estimates
        and law.name != 'elastic_adaptive_hinf'
    ):
        return np.asarray(thhat, dtype=float)
    if getattr(law, 'urdf', False):
        return cast('UrdfLaw', law).nominal_theta
    return cast('ClosedFormLaw', law).nominal.a


def _regressor_of(law: Law) -> Callable[..., FloatArray]:
    robot = getattr(law, 'robot', None)
    if robot is not None:
        return robot.regressor
    return regressor


def torque_fn(law: Law, theta: ArrayLike | None = None) -> RT.TorqueFn:
    """tau(q, q', q'') = Y(q, q', q', q'') theta: the inverse dynamics of the law's model
    (nominal unless ``theta`` is given; the link side of an elastic arm), for planning."""
    theta = model_vector(law) if theta is None else np.asarray(theta, dtype=float)
    reg = _regressor_of(law)

    def tau(q: FloatArray, qd: FloatArray, qdd: FloatArray) -> FloatArray:
        return (
            reg(np.asarray(q, float), np.asarray(qd, float), np.asarray(qd, float), np.asarray(qdd, float))
            @ theta
        )

    return tau


def gravity_torque(law: Law, q: ArrayLike, thhat: ArrayLike | None = None) -> FloatArray:
    """g(q, theta) = Y(q, 0, 0, 0) theta with the current estimates (adaptive laws) or the
    nominal parameters: what a controller that stops tracking commands to hold the arm."""
    q = np.asarray(q, dtype=float)
    z = np.zeros_like(q)
    return _regressor_of(law)(q, z, z, z) @ model_vector(law, thhat)


def _plan_kwargs(law: Law) -> dict[str, Any]:
    p = law.params
    return dict(
        torque=torque_fn(law),
        effort_limit=np.asarray(law.effort_limit, float),
        effort_share=float(p['reference.effort_share']),
    )


def _initial_with(
    law: Law, p: Params, t0: float, q: ArrayLike, v: ArrayLike | None = None
) -> tuple[R.Reference, float]:
    kw = _plan_kwargs(law)
    return RS.start(
        law.trajectory,
        t0,
        np.asarray(q, dtype=float),
        limits=limits_for(law),
        tolerance=float(p['reference.start_tolerance']),
        t_min=float(p['reference.min_duration']),
        v=v,
        **kw,
    )


AT_REST = 1e-3  # [rad/s]: a measured speed below this on every joint is a sensor's noise, not motion


def moving(v: ArrayLike | None) -> TypeGuard[ArrayLike]:
    """True when a measured velocity ``v`` says the arm moves (any joint beyond AT_REST)."""
    if v is None:
        return False
    v = np.asarray(v, dtype=float)
    return bool(np.any(np.abs(np.where(np.isfinite(v), v, 0.0)) > AT_REST))


def _brake_then(law: Law, t0: float, q: FloatArray, v: ArrayLike) -> tuple[R.Reference, float]:
    """A moving arm (R3): the brake to rest, then the transfer onto the profile (profile
    source) or a hold where it came to rest (hold, trajectory)."""
    p = law.params
    if p['reference.source'] == 'profile':
        return _initial_with(law, p, t0, q, v)
    seg, T = RS.brake(t0, np.asarray(q, dtype=float), v, limits=limits_for(law), **_plan_kwargs(law))
    new = R.Reference(len(q), hold=seg.d1[0], t0=t0)
    new.replace_from(t0, [(t0, seg), (t0 + T, R.Hold(seg.d1[0]))])
    return new, T


def initial_reference(
    law: Law, t0: float, q: ArrayLike, v: ArrayLike | None = None
) -> tuple[R.Reference, float]:
    """(Reference, transfer time) for an activation at reference time ``t0`` with the arm at
    ``q``: the profile, reached by a transfer (R2) unless the arm is within
    ``reference.start_tolerance`` of it (then the profile itself, bit for bit); a hold at q for
    ``hold`` and ``trajectory`` (which holds until the first trajectory arrives). ``v``: the
    measured velocity; an arm that moves (:func:`moving`: it fell before the first state was
    answered, or the controller was activated on a moving arm) is braked first (R3)."""
    q = np.asarray(q, dtype=float)
    if moving(v):
        return _brake_then(law, t0, q, v)
    source = law.params['reference.source']
    if source != 'profile':
        return R.hold(t0, q), 0.0
    kw = _plan_kwargs(law)
    return RS.start(
        law.trajectory,
        t0,
        q,
        limits=limits_for(law),
        tolerance=float(law.params['reference.start_tolerance']),
        t_min=float(law.params['reference.min_duration']),
        **kw,
    )


def recapture(
    law: Law, ref: R.Reference, t: float, q: FloatArray, force: bool = False, v: ArrayLike | None = None
) -> float:
    """After an interruption (a gap in the states, a timeout, a link error beyond
    ``recapture_error``): re-plan from where the arm is, in place. The profile source
    transfers back onto the profile (which kept running); hold and trajectory hold the
    measured position (an interrupted trajectory is abandoned, as joint_trajectory_controller
    aborts a goal it cannot follow). ``force``: re-plan even when the arm is within the start
    tolerance of the profile (the error was measured against a transfer or a trajectory).
    ``v``: the measured velocity: a moving arm is braked first (R3), so a falling arm is
    caught, not asked to stop at once. Returns the transfer time."""
    if moving(v):
        new, T = _brake_then(law, t, q, v)
    elif law.params['reference.source'] == 'profile' and force:
        p = dict(law.params)
        p['reference.start_tolerance'] = 0.0
        new, T = _initial_with(law, p, t, q)
    else:
        new, T = initial_reference(law, t, q)
    if law.params['reference.source'] == 'profile' and T == 0.0:
        # on the profile again: nothing to re-plan, keep the reference object (and its cache)
        return 0.0
    ref.replace_from(t, [(max(ts, t), piece) for ts, piece in new.pieces])
    return T


def guard_until_ns(law: Law, t_ns: int, T: float) -> int:
    """End [ns] of a recapture's brake and transfer of duration T [s] started at t_ns, during
    which the estimates' update is limited (``recapture_adaptation``, §0.4 R3; :func:`guard_rate`);
    -1 when it is not (``on``, or nothing was re-planned). Only recaptures are limited: a first
    plan (activation, reset, restart) adapts freely, as its estimates may still be the initial
    guess (frozen at the paper's thhat0 = a/2 they hold only half the arm's weight)."""
    if law.params.get('recapture_adaptation', 'rate_limited') == 'on' or not T > 0.0:
        return -1
    return int(t_ns) + int(round(float(T) * 1e9))


def guard_rate(law: Law) -> float:
    """The largest |thhat'| during a recapture's window: 2 |thhat0| per second (rate_limited),
    0 (freeze). Scale-free: the estimates may move by twice their initial size per second (on
    the paper arm any cap from 0.6 to 20 |thhat0| / s kept all 20 stalls of
    bench/bench_stall_recovery.py from running away; 17 to 20 of them were back within 3 s)."""
    if law.params.get('recapture_adaptation', 'rate_limited') == 'freeze':
        return 0.0
    return 2.0 * float(np.linalg.norm(law.thhat0)) if law.n_estimates else 0.0


def apply_trajectory(
    law: Law, ref: R.Reference, t_start: float, names: Sequence[str], points: Sequence[RJ.Point]
) -> dict[str, Any]:
    """Validate and splice a JointTrajectory (``points``: (time_from_start, positions,
    velocities, accelerations)) into ``ref`` from ``t_start``; raises reference
    .TrajectoryError (kind, one line) and leaves ``ref`` untouched when it is refused."""
    return RJ.plan_trajectory(
        ref, t_start, tuple(law.joint_names), tuple(names), points, limits_for(law), **_plan_kwargs(law)
    )


def check_profile(law: Law, horizon: float | None = None) -> None:
    """GainError when the profile leaves the position limits (with the margin) or exceeds the
    velocity limits anywhere within ``horizon`` seconds (default: 60 s at 1 ms): a profile
    the arm cannot follow is refused at configuration, naming the joint."""
    if law.params['reference.source'] != 'profile':
        return
    lim = limits_for(law)
    if not (np.isfinite(lim.lower).any() or np.isfinite(lim.upper).any() or np.isfinite(lim.velocity).any()):
        return
    t = np.arange(0.0, horizon or 60.0, 1e-3)
    r = law.trajectory.eval_many(t)
    names = law.joint_names
    for j, name in enumerate(names):
        lo, hi = r[:, 0, j].min(), r[:, 0, j].max()
        if lo < lim.lower[j] or hi > lim.upper[j]:
            raise GainError(
                f'the trajectory profile takes {name} to [{lo:.4g}, {hi:.4g}] rad, '
                f'outside its limits with the margin [{lim.lower[j]:.4g}, '
                f'{lim.upper[j]:.4g}] (reference.position_margin)'
            )
        v = np.abs(r[:, 1, j]).max()
        if v > lim.velocity[j] * (1 + 1e-9):
            raise GainError(
                f'the trajectory profile moves {name} at {v:.4g} rad/s, beyond '
                f'reference.velocity_share x its velocity limit = {lim.velocity[j]:.4g}'
            )


def check_reference_params(law: Law) -> None:
    """Refuse reference.* values that cannot work with this law (called by the node at
    configure and by run_offline): a source name, the limits' lengths, the profile."""
    p = law.params
    if p['reference.source'] not in SOURCES:
        raise GainError(f"reference.source must be one of {', '.join(SOURCES)}")
    limits_for(law)
    check_profile(law)


__all__ = [
    'limits_for',
    'torque_fn',
    'gravity_torque',
    'initial_reference',
    'recapture',
    'moving',
    'guard_until_ns',
    'guard_rate',
    'apply_trajectory',
    'check_profile',
    'check_reference_params',
    'model_vector',
]
