"""From where the arm is onto what it should track (R2): :func:`start` (the transfer at
activation, from rest or after a brake) and :func:`brake` (a moving arm brought to rest within
the limits).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._types import ArrayLike, FloatArray
from .reference import ORDERS, Reference, Segment, hold
from .timing import Limits, TorqueFn, _Check, _least_violating, _smallest

if TYPE_CHECKING:
    from .profiles import Trajectory


def _rest(q: ArrayLike, n: int) -> FloatArray:
    d = np.zeros((ORDERS, n))
    d[0] = q
    return d


def _within_velocity(v: ArrayLike, n: int, limits: Limits | None) -> FloatArray:
    """A measured velocity as a segment may start with it: finite, within 0.999 x the limits."""
    v = np.asarray(v, dtype=float).reshape(n)
    vmax = limits.velocity if limits is not None else np.full(n, np.inf)
    return np.clip(np.where(np.isfinite(v), v, 0.0), -0.999 * vmax, 0.999 * vmax)


BRAKE_MAX_S = 5.0  # a brake longer than this is no brake: the least violating one is taken


def brake(
    t0: float,
    q: ArrayLike,
    v: ArrayLike,
    limits: Limits | None = None,
    torque: TorqueFn | None = None,
    effort_limit: ArrayLike | None = None,
    effort_share: float = 0.5,
    t_min: float = 0.05,
    t_max: float = BRAKE_MAX_S,
) -> tuple[Segment, float]:
    """(Segment, T): the arm measured at q moving at v (n,) brought to rest (R3); v is taken
    finite (non-finite entries 0) and within 0.999 x the velocity limits.

    The segment runs from (q, v, 0, 0, 0) to rest at q + v T/2: with every higher derivative
    zero at both ends the velocity is v (1 - S) for the symmetric smoothstep S, so the stop
    lies exactly half the coasting distance ahead and no joint reverses. T is the smallest
    duration whose segment (with its own stop) is within the limits, as in (R2), searched in
    [t_min, t_max]. A fast arm may ask for more torque than any T allows (the Coriolis torque
    at the start belongs to the measured state, not to T): then the T whose violation is
    least, so the brake stays short and the stop near, never the t_max of a transfer.
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    n = q.size
    d0 = _rest(q, n)
    d0[1] = _within_velocity(v, n, limits)

    def stop(T: float) -> FloatArray:
        return _rest(q + 0.5 * float(T) * d0[1], n)

    class _Own:
        # _Check with the stop of each candidate T
        def ratio(self, T: float, early: bool = False) -> float:
            return _Check(d0, stop(T), limits, torque, effort_limit, effort_share).ratio(T, early)

        def __call__(self, T: float) -> bool:
            return self.ratio(T, early=True) <= 1.0

    check = _Own()
    T = _smallest(check, t_min, t_max)
    if T >= t_max and not check(T):
        T, _ratio = _least_violating(check, t_min, t_max)
    return Segment(t0, d0, t0 + T, stop(T)), T


def start(
    profile: Trajectory | None,
    t0: float,
    q: ArrayLike,
    limits: Limits | None = None,
    tolerance: float = 1e-3,
    torque: TorqueFn | None = None,
    effort_limit: ArrayLike | None = None,
    effort_share: float = 0.5,
    t_min: float = 0.05,
    t_max: float = 120.0,
    v: ArrayLike | None = None,
) -> tuple[Reference, float]:
    """The reference for an activation at time t0 with the arm measured at q (n,) (R2).

    If max |q - profile(t0)[0]| <= tolerance (per joint): Reference(n, profile=profile)
    unchanged and transfer time 0.0 (the paper's runs: the arm starts on the reference; the
    velocity mismatch of the paper's sine is the law's job). Otherwise the pieces are
    [(t0, Segment(t0, rest(q), t0+T, profile(t0+T))), (t0+T, profile)], rest(q) = q with zero
    derivatives. The target state depends on T, so T must satisfy
    T = transfer_duration(rest(q), profile(t0+T)): T is searched like transfer_duration's, each
    candidate checked with its own target profile(t0+T) — the smallest consistent T on the grid
    (refined to ~1 %), t_max when none is. Returns (reference, T). With profile None: hold at
    q, T = 0.0. ``v``: the measured velocity, for a recapture of a moving arm (the segment
    then starts at (q, v) instead of at rest, v clipped into the velocity limits, so the
    reference does not ask a falling arm to stop at once); activation starts at rest.
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    n = q.size
    t0 = float(t0)
    if not np.all(np.isfinite(q)):
        raise ValueError(f'start: measured position must be finite, got {q}')
    if profile is None:
        return hold(t0, q), 0.0
    p0 = profile.eval_many(np.array([t0]))[0]
    if p0.shape[1] != n:
        raise ValueError(f'start: the profile has {p0.shape[1]} joints, the measurement {n}')
    if np.all(np.abs(q - p0[0]) <= tolerance):
        return Reference(n, profile=profile, t0=t0), 0.0
    d_rest = _rest(q, n)
    if v is not None:
        v = _within_velocity(v, n, limits)
        if np.any(v != 0.0):
            # a moving arm: brake it to rest first (R3), then the transfer from that rest;
            # one segment from (q, v) onto the profile would carry the arm along v for as long
            # as the transfer lasts (120 s when no duration is feasible: hundreds of radians)
            seg, T_b = brake(t0, q, v, limits, torque, effort_limit, effort_share, t_min=min(t_min, 0.05))
            rest_ref, T_t = start(
                profile, t0 + T_b, seg.d1[0], limits, -1.0, torque, effort_limit, effort_share, t_min, t_max
            )
            ref = Reference(n, hold=q, t0=t0)
            ref.replace_from(t0, [(t0, seg)] + list(rest_ref.pieces))
            return ref, T_b + T_t

    def target(T: float) -> FloatArray:
        return profile.eval_many(np.array([t0 + T]))[0]

    def check(T: float) -> bool:
        return _Check(d_rest, target(T), limits, torque, effort_limit, effort_share)(T)

    # Searching T with its own target is the fixed point of T <- (R2)(rest(q), profile(t0+T))
    # found directly: iterating that map may settle on different fixed points (or none).
    T = _smallest(check, t_min, t_max)
    ref = Reference(n, hold=q, t0=t0)
    ref.replace_from(t0, [(t0, Segment(t0, d_rest, t0 + T, target(T))), (t0 + T, profile)])
    return ref, T
