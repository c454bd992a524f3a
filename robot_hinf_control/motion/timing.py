"""How long a planned piece must last (§0.4, R2): the velocity, acceleration and effort limits
(:class:`Limits`), the check of a degree-9 segment against them on a fixed grid of samples
(:class:`_Check`), and the shortest duration that passes (:func:`transfer_duration`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from .._types import ArrayLike, FloatArray, IntArray
from .reference import DEGREE, ORDERS, _FALL, _coefficients

#: the nominal inverse dynamics tau(q, qd, qdd) of three (n,) arrays, (n,) (motion.planner.torque_fn)
TorqueFn = Callable[[FloatArray, FloatArray, FloatArray], ArrayLike]


@dataclass
class Limits:
    """Per joint (arrays of n); np.inf where unknown."""

    lower: np.ndarray  # position lower limit [rad] (already including any margin)
    upper: np.ndarray
    velocity: np.ndarray  # max |qd'|
    acceleration: np.ndarray  # max |qd''|

    def __post_init__(self) -> None:
        self.lower = np.asarray(self.lower, dtype=float).reshape(-1)
        n = self.lower.size
        for name in ('upper', 'velocity', 'acceleration'):
            v = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if v.size == 1 and n != 1:
                v = np.full(n, v[0])
            if v.size != n:
                raise ValueError(f'Limits.{name} needs {n} values (one per joint), got {v.size}')
            setattr(self, name, v)
        if np.any(np.isnan(self.lower)) or np.any(np.isnan(self.upper)):
            raise ValueError('Limits: position limits must not be NaN')
        if np.any(self.lower > self.upper):
            raise ValueError(f'Limits: lower {self.lower} above upper {self.upper}')
        for name in ('velocity', 'acceleration'):
            v = getattr(self, name)
            if np.any(~(v > 0.0)):
                raise ValueError(f'Limits.{name} must be > 0 (np.inf where unknown), got {v}')

    @property
    def n(self) -> int:
        return self.lower.size

    @classmethod
    def none(cls, n: int) -> Limits:
        inf = np.full(n, np.inf)
        return cls(-inf, inf.copy(), inf.copy(), inf.copy())

    def scaled(self, share: float) -> Limits:
        """Velocity and acceleration times ``share`` (positions unchanged)."""
        share = float(share)
        if not share > 0.0:
            raise ValueError(f'Limits.scaled: share must be > 0, got {share}')
        return Limits(self.lower.copy(), self.upper.copy(), self.velocity * share, self.acceleration * share)


# --- the transfer duration (R2) -------------------------------------------------------------

_SAMPLES = 129  # check points per candidate duration (ends included)
_GROW = 1.1  # geometric grid factor
_REFINE = 1.01  # bisection stops at this ratio
_PEAK_SAFETY = 2.0  # a sampled peak's estimated excess counts this many times
_EARLY = 8  # effort: samples of largest acceleration tried before all the others


def _basis(samples: FloatArray) -> FloatArray:
    """H[j, side, m, i]: j-th s-derivative at samples[i] of the Hermite basis polynomial (R1)
    that has m-th derivative 1 at the end ``side`` (0: s = 0, 1: s = 1), all others 0."""
    eye = np.eye(ORDERS)
    zero = np.zeros((ORDERS, ORDERS))
    H = np.empty((3, 2, ORDERS, samples.size))
    for side, (a, b) in enumerate(((eye, zero), (zero, eye))):
        c = _coefficients(a, b)  # (10, m)
        for j in range(3):
            k = np.arange(j, DEGREE + 1)
            powers = samples[:, None] ** (k - j)  # (N, 10 - j)
            H[j, side] = (powers @ (c[k] * _FALL[k, j][:, None])).T
    return H


_S = np.linspace(0.0, 1.0, _SAMPLES)
_H = _basis(_S)


def _peak_ratio(values: FloatArray, limit: FloatArray) -> float:
    """Largest |value| / limit over the samples, interior local maxima refined by the parabola
    through them and their neighbours: between two of the 129 samples a peak of a degree-9
    polynomial rises up to ~1e-3 (relative) above the larger sample; the parabola's vertex
    estimates that excess, counted twice for what the parabola misses. values (N, n), limit
    (n,) (np.inf: unchecked). The end samples are the given states, which may sit exactly on
    a limit; a plateau has no excess."""
    a = np.abs(values)
    worst = np.max(a / limit)
    y0, y1, y2 = a[:-2], a[1:-1], a[2:]
    den = 2.0 * y1 - y0 - y2
    local = (y1 >= y0) & (y1 >= y2) & (den > 0.0)
    if local.any():
        excess = np.where(local, (y2 - y0) ** 2 / (8.0 * np.where(local, den, 1.0)), 0.0)
        worst = max(worst, np.max((y1 + _PEAK_SAFETY * excess) / limit))
    return float(worst)


class _Ratio(Protocol):
    """What the duration searches call: the violation ratio of a candidate T, and whether
    T passes."""

    def ratio(self, T: float, early: bool = False) -> float: ...

    def __call__(self, T: float) -> bool: ...


class _Check:
    """Feasibility of Segment(0, d0, T, d1) for one pair of end states (R2).

    With the Hermite basis at the samples precomputed, the j-th time derivative of the
    segment of duration T is sum_m T^(m - j) P[j, m] (P[j, m] from the end states), so a
    candidate T costs a few array operations, not a segment.
    """

    def __init__(
        self,
        d0: ArrayLike,
        d1: ArrayLike,
        limits: Limits | None,
        torque: TorqueFn | None,
        effort_limit: ArrayLike | None,
        effort_share: float,
    ):
        self.d0 = np.array(d0, dtype=float)
        self.d1 = np.array(d1, dtype=float)
        n = self.d0.shape[1]
        self.limits = Limits.none(n) if limits is None else limits
        # P[j, m] (N, n) = H[j, 0, m] d0[m] + H[j, 1, m] d1[m]
        self.P = (
            _H[:, 0, :, :, None] * self.d0[None, :, None, :]
            + _H[:, 1, :, :, None] * self.d1[None, :, None, :]
        )
        # a hair of slack: an end state may sit exactly on a limit
        self.vmax = self.limits.velocity * (1.0 + 1e-9)
        self.amax = self.limits.acceleration * (1.0 + 1e-9)
        self.check_v = bool(np.isfinite(self.limits.velocity).any())
        self.check_a = bool(np.isfinite(self.limits.acceleration).any())
        self.torque = torque
        self.effort_joints: IntArray | None = None
        if torque is not None and effort_limit is not None:
            cap = float(effort_share) * np.broadcast_to(
                np.asarray(effort_limit, dtype=float).reshape(-1), (n,)
            )
            zero = np.zeros(n)
            static = np.maximum(
                np.abs(np.asarray(torque(self.d0[0], zero, zero), float)),
                np.abs(np.asarray(torque(self.d1[0], zero, zero), float)),
            )
            # a joint whose static torque alone exceeds its share cannot be helped by time
            joints = np.isfinite(cap) & (static <= cap)
            if joints.any():
                self.effort_joints = np.flatnonzero(joints)
                self.cap = cap[self.effort_joints] * (1.0 + 1e-9)

    def derivative(self, j: int, T: float) -> FloatArray:
        """(N, n): the j-th time derivative of the segment at the samples."""
        P = self.P[j]
        out = P[0] * T**-j
        for m in range(1, ORDERS):
            out = out + P[m] * T ** (m - j)
        return out

    def _torques(self, T: float, acc: FloatArray, early: bool) -> FloatArray | None:
        """|tau| / cap of the effort joints at the samples (N, k); with ``early``, None as soon
        as one of the samples of largest acceleration exceeds (the common rejection)."""
        q, qd = self.derivative(0, T), self.derivative(1, T)
        j, torque = self.effort_joints, self.torque
        assert j is not None and torque is not None  # ratio asks only then
        tau = np.empty((_SAMPLES, j.size))
        done = np.zeros(_SAMPLES, dtype=bool)
        if early:
            for i in np.argsort(-np.abs(acc).max(axis=1))[:_EARLY]:
                tau[i] = np.asarray(torque(q[i], qd[i], acc[i]), dtype=float)[j]
                done[i] = True
                if np.any(np.abs(tau[i]) > self.cap):
                    return None
        for i in np.flatnonzero(~done):
            tau[i] = np.asarray(torque(q[i], qd[i], acc[i]), dtype=float)[j]
        return tau

    def ratio(self, T: float, early: bool = False) -> float:
        """Largest |value| / limit over the checked quantities (<= 1: within), peaks refined
        (_peak_ratio); with ``early``, inf as soon as an effort sample is over."""
        T = float(T)
        worst = 0.0
        acc: FloatArray | None = None
        if self.check_v:
            worst = _peak_ratio(self.derivative(1, T), self.vmax)
            if early and worst > 1.0:
                return worst
        if self.check_a or self.effort_joints is not None:
            acc = self.derivative(2, T)
        if self.check_a:
            assert acc is not None
            worst = max(worst, _peak_ratio(acc, self.amax))
            if early and worst > 1.0:
                return worst
        if self.effort_joints is not None:
            assert acc is not None
            tau = self._torques(T, acc, early)
            if tau is None:
                return float('inf')
            worst = max(worst, _peak_ratio(tau, self.cap))
        return worst

    def __call__(self, T: float) -> bool:
        return self.ratio(T, early=True) <= 1.0


def _least_violating(check: _Ratio, t_lo: float, t_max: float) -> tuple[float, float]:
    """When no duration is within the limits (a splice inherits a state whose own continuation
    crosses a limit): the shortest T on the grid whose violation is within 1 % of the least."""
    grid = [float(t_lo)]
    while grid[-1] < t_max:
        grid.append(min(grid[-1] * _GROW, float(t_max)))
    ratios = np.array([check.ratio(T) for T in grid])
    best = ratios.min()
    i = int(np.argmax(ratios <= best * 1.01))
    return grid[i], float(ratios[i])


def _smallest(check: Callable[[float], Any], t_lo: float, t_max: float) -> float:
    """Smallest T in [t_lo, t_max] accepted by ``check``: geometric grid up from t_lo, then
    bisection to ~1 %; t_max when none is (the caller sees T == t_max)."""
    t_lo, t_max = float(t_lo), float(t_max)
    if check(t_lo):
        return t_lo
    bad, T = t_lo, t_lo
    while True:
        T = min(T * _GROW, t_max)
        if check(T):
            break
        if T >= t_max:
            return t_max
        bad = T
    good = T
    while good / bad > _REFINE:
        mid = np.sqrt(good * bad)
        if check(mid):
            good = mid
        else:
            bad = mid
    return good


def transfer_duration(
    d0: ArrayLike,
    d1: ArrayLike,
    limits: Limits | None,
    torque: TorqueFn | None = None,
    effort_limit: ArrayLike | None = None,
    effort_share: float = 0.5,
    t_min: float = 0.05,
    t_max: float = 120.0,
) -> float:
    """Smallest duration T of the transfer Segment(0, d0, T, d1) within the limits (R2).

    d0, d1: (5, n) end states. T is searched on a geometric grid (factor 1.1) from t_min and
    refined by bisection to ~1 %; a T is accepted when, at 129 points of the segment,
    |velocity| <= limits.velocity, |acceleration| <= limits.acceleration and, when ``torque``
    (a callable of q, qd, qdd, three (n,) arrays, returning the nominal inverse dynamics (n,))
    and ``effort_limit`` (n,) are given, |torque| <= effort_share * effort_limit per joint.
    The effort check is skipped for a joint where even the static torque torque(q, 0, 0) at
    one of the segment's end points exceeds its share (no duration helps it; the actuator
    limit is then the caller's and the safety layer's business). limits None: no limits.

    Velocity and acceleration at the END (d1) belong to the target: if the target itself (or
    the start) exceeds the limits, no T helps, and the search stops at t_max — the caller sees
    T == t_max.
    """
    check = _Check(d0, d1, limits, torque, effort_limit, effort_share)
    return _smallest(check, t_min, t_max)
