"""A JointTrajectory spliced into a :class:`.reference.Reference` (§0.4): validated, its missing
velocities estimated, every segment retimed to the limits (never refused for speed) and joined
C^4 to what the arm tracks now.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .._types import ArrayLike, FloatArray
from .reference import Hold, ORDERS, Reference, Segment
from .timing import Limits, TorqueFn, _Check, _least_violating, _smallest

#: one JointTrajectory point: (time_from_start [s], positions, velocities or [], accelerations or [])
Point = tuple[float, ArrayLike | None, ArrayLike | None, ArrayLike | None]


# --- JointTrajectory (joint_trajectory_controller semantics) --------------------------------


class TrajectoryError(ValueError):
    """A refused JointTrajectory; ``kind`` is one of KINDS, the message one line naming the
    joint / point index / value."""

    KINDS = (
        'unknown_joint',
        'missing_joint',
        'duplicate_joint',
        'empty',
        'non_finite',
        'time_not_increasing',
        'wrong_length',
        'position_limit',
    )

    def __init__(self, kind: str, message: str):
        assert kind in self.KINDS, kind
        super().__init__(message)
        self.kind = kind


def _estimate_velocities(
    times: FloatArray, pos: FloatArray, given: Sequence[FloatArray | None], vmax: FloatArray
) -> FloatArray:
    """Velocities at knots 1..m: the given ones, else the mean of the adjacent slopes (0 where
    the slope changes sign or vanishes: a local extremum), clipped to the limit; the last 0.
    times (m + 1,), pos (m + 1, n) include knot 0 (the current reference)."""
    m = len(times) - 1
    slopes = np.diff(pos, axis=0) / np.diff(times)[:, None]  # (m, n): slope into knot i+1
    v = np.zeros((m + 1, pos.shape[1]))
    for i in range(1, m):
        if given[i] is not None:
            v[i] = given[i]
            continue
        a, b = slopes[i - 1], slopes[i]
        est = np.where(a * b > 0.0, 0.5 * (a + b), 0.0)
        v[i] = np.clip(est, -vmax, vmax)
    return v


def plan_trajectory(
    reference: Reference,
    t_start: float,
    joint_names: Sequence[str],
    msg_joint_names: Sequence[str],
    points: Sequence[Point],
    limits: Limits,
    torque: TorqueFn | None = None,
    effort_limit: ArrayLike | None = None,
    effort_share: float = 0.5,
) -> dict[str, Any]:
    """Validate and splice a JointTrajectory into ``reference`` (mutates it on success only).

    points: list of (time_from_start_s, positions, velocities or [], accelerations or []) in
    the message's joint order; msg_joint_names in any order, must be exactly the controlled
    joint_names. Refusals (TrajectoryError.kind): 'duplicate_joint', 'unknown_joint',
    'missing_joint', 'empty' (no points), 'wrong_length' (positions not one per message joint,
    velocities/accelerations neither empty nor of length n), 'non_finite',
    'time_not_increasing' (time_from_start strictly increasing, the first > 0),
    'position_limit' (a point outside [limits.lower, limits.upper]). On any error the
    reference is untouched.

    Semantics (joint_trajectory_controller, §0.4): the motion starts at t_start (the caller
    resolves header.stamp zero = now); it replaces the part of the current reference from
    t_start on; knot 0 is the CURRENT reference's derivatives 0..4 at t_start (so the splice is
    C^4 by construction, also mid-motion); knot i is at t_start + time_from_start_i. Missing
    velocities: interior knots get the mean of the adjacent segment slopes (0 at a local
    extremum), clipped to limits.velocity; missing accelerations: 0; jerk and snap at knots: 0.
    The last knot has every derivative but the position 0 (given velocities/accelerations
    there are ignored, reported as 'end_state_zeroed'), so holding it afterwards is C^4; after
    it: a hold. Consecutive knots are joined by Segments (R1).

    Limits: a segment that needs more than the limits allow (R2) is stretched to the smallest
    feasible duration above its own, and all later knots shift by the same amount; never
    refused for speed. A splice mid-motion inherits the current jerk and snap, whose own
    continuation may cross a limit for every duration: that segment then takes the shortest
    duration whose violation is within 1 % of the least possible (over_limit > 1 reports it,
    limits_met is False) instead of an endless stretch. Returns {'t_end', 'retimed',
    'stretch_s', 'segments', 'times' (the knot times used, after retiming),
    'end_state_zeroed', 'limits_met', 'over_limit' (the worst sampled |value|/limit of such a
    segment, 0.0 when every segment is within)}.
    """
    joint_names = list(joint_names)
    msg_joint_names = list(msg_joint_names)
    n = len(joint_names)
    if reference.n != n:
        raise ValueError(f'plan_trajectory: reference has {reference.n} joints, joint_names {n}')
    _check_joint_names(joint_names, msg_joint_names)
    points = list(points)
    if not points:
        raise TrajectoryError('empty', 'trajectory has no points')
    t_start = float(t_start)
    times, pos, vel, acc = _validated_points(points, joint_names, msg_joint_names, limits)
    m = len(points)
    k0 = reference.evaluate(t_start)
    end_zeroed = (vel[-1] is not None and np.any(vel[-1] != 0.0)) or (
        acc[-1] is not None and np.any(acc[-1] != 0.0)
    )
    positions = np.vstack([k0[0]] + pos)  # (m + 1, n)
    knots, offsets, worst = _retimed_knots(
        k0, positions, [None] + vel, acc, np.array(times), limits, torque, effort_limit, effort_share
    )
    knot_times = t_start + offsets
    pieces: list[tuple[float, Segment | Hold]] = [
        (knot_times[i - 1], Segment(knot_times[i - 1], knots[i - 1], knot_times[i], knots[i]))
        for i in range(1, m + 1)
    ]
    pieces.append((knot_times[-1], Hold(positions[-1])))
    reference.replace_from(t_start, pieces)
    stretch = float(offsets[-1] - times[-1])
    return {
        't_end': float(knot_times[-1]),
        'retimed': bool(stretch > 1e-12),
        'stretch_s': max(stretch, 0.0),
        'segments': m,
        'times': knot_times[1:].copy(),
        'end_state_zeroed': bool(end_zeroed),
        'limits_met': not worst,
        'over_limit': max(worst.values(), default=0.0),
    }


def _check_joint_names(joint_names: list[str], msg_joint_names: list[str]) -> None:
    """The message names every controlled joint exactly once, and no other."""
    seen: set[str] = set()
    for name in msg_joint_names:
        if name in seen:
            raise TrajectoryError('duplicate_joint', f"joint '{name}' appears twice in joint_names")
        seen.add(name)
    for name in msg_joint_names:
        if name not in joint_names:
            raise TrajectoryError(
                'unknown_joint', f"unknown joint '{name}' (controlled: {', '.join(joint_names)})"
            )
    for name in joint_names:
        if name not in seen:
            raise TrajectoryError(
                'missing_joint',
                f"joint '{name}' missing from the trajectory (every controlled joint must be given)",
            )


def _validated_points(
    points: list[Point], joint_names: list[str], msg_joint_names: list[str], limits: Limits
) -> tuple[list[float], list[FloatArray], list[FloatArray | None], list[FloatArray | None]]:
    """(times from start with 0 first, positions, velocities or None, accelerations or None)
    per point in the controlled joints' order, or the TrajectoryError of the first bad one."""
    n = len(joint_names)
    perm = [msg_joint_names.index(name) for name in joint_names]
    times: list[float] = [0.0]
    pos: list[FloatArray] = []
    vel: list[FloatArray | None] = []
    acc: list[FloatArray | None] = []
    for i, pt in enumerate(points):
        tfs, p, v, a = pt
        p, v, a = (np.asarray(x if x is not None else [], dtype=float).reshape(-1) for x in (p, v, a))
        if p.size != n:
            raise TrajectoryError('wrong_length', f'point {i}: {p.size} positions for {n} joints')
        for what, x in (('velocities', v), ('accelerations', a)):
            if x.size not in (0, n):
                raise TrajectoryError('wrong_length', f'point {i}: {x.size} {what} for {n} joints (0 or {n})')
        tfs = float(tfs)
        for what, x in (
            ('time_from_start', np.array([tfs])),
            ('positions', p),
            ('velocities', v),
            ('accelerations', a),
        ):
            bad = ~np.isfinite(x)
            if bad.any():
                j = int(np.argmax(bad))
                who = '' if what == 'time_from_start' else f" joint '{msg_joint_names[j]}'"
                raise TrajectoryError('non_finite', f'point {i}{who}: {what} = {x[j]}')
        if not tfs > times[-1]:
            raise TrajectoryError(
                'time_not_increasing',
                f'point {i}: time_from_start {tfs} s must be > 0'
                if i == 0
                else f'point {i}: time_from_start {tfs} s not after point {i - 1} ({times[-1]} s)',
            )
        p, v, a = p[perm], (v[perm] if v.size else None), (a[perm] if a.size else None)
        out = (p < limits.lower) | (p > limits.upper)
        if out.any():
            j = int(np.argmax(out))
            raise TrajectoryError(
                'position_limit',
                f"point {i} joint '{joint_names[j]}': position {p[j]} outside "
                f'[{limits.lower[j]}, {limits.upper[j]}]',
            )
        times.append(tfs)
        pos.append(p)
        vel.append(v)
        acc.append(a)
    return times, pos, vel, acc


def _retimed_knots(
    k0: FloatArray,
    positions: FloatArray,
    given_v: Sequence[FloatArray | None],
    acc: Sequence[FloatArray | None],
    offsets: FloatArray,
    limits: Limits,
    torque: TorqueFn | None,
    effort_limit: ArrayLike | None,
    effort_share: float,
) -> tuple[list[FloatArray], FloatArray, dict[int, float]]:
    """(knot states, knot offsets from t_start after retiming, {segment: over_limit} of the
    segments no duration brings within the limits) (R2)."""
    m, n = positions.shape[0] - 1, positions.shape[1]
    # Knot states follow the timing (estimated velocities use the slopes); stretching changes
    # the timing, so the estimate and the check repeat until no segment needs more time.
    for _ in range(4):
        v = _estimate_velocities(offsets, positions, given_v, limits.velocity)
        knots = [k0]
        for i in range(1, m + 1):
            d = np.zeros((ORDERS, n))
            d[0] = positions[i]
            if i < m:
                d[1] = v[i]
                if acc[i - 1] is not None:
                    d[2] = acc[i - 1]
            knots.append(d)
        new = offsets.copy()
        worst: dict[int, float] = {}
        for i in range(1, m + 1):
            h = offsets[i] - offsets[i - 1]
            check = _Check(knots[i - 1], knots[i], limits, torque, effort_limit, effort_share)
            if not check(h):
                cap = max(120.0, 10.0 * h)
                h_ok = _smallest(check, h, cap)
                if h_ok >= cap and not check(cap):
                    h_ok, over = _least_violating(check, h, cap)
                    worst[i] = over
                h = h_ok
            new[i] = new[i - 1] + h
        stretched = np.any(new > offsets * (1.0 + 1e-12) + 1e-12)
        offsets = new
        if not stretched:
            break
    return knots, offsets, worst
