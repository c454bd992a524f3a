"""The reference generator: profiles, holds, smooth transfers and JointTrajectory splices (§0.4).

A :class:`Reference` is a piecewise function of the reference time t whose value is the array
``ref[k, j] = qd_j^(k)(t)``, k = 0..4, exactly like the profiles of ``motion/profiles.py`` (§0.3).
Its pieces are profiles (evaluated at t itself, no time shift), degree-9 Hermite
:class:`Segment` s (R1) and holds. Every junction the functions of this module build is C^4,
the continuity Theorem 2 needs for a continuous storage function and torque (§0.4).

Pure numpy, no ROS: the controller node, the offline simulator and the lifecycle call it.
"""
import itertools
from dataclasses import dataclass

import numpy as np

ORDERS = 5   # derivative orders 0..4 (same as trajectory.ORDERS)
DEGREE = 2 * ORDERS - 1   # 9: matches ORDERS derivatives at both ends

# Every Reference change takes a fresh number from one process-wide counter: versions grow
# with every change (as "+= 1" would) and, besides, never repeat across Reference objects,
# so a cache keyed on the version alone also notices that the node swapped its Reference.
_VERSIONS = itertools.count(1)


def _factorial_table():
    f = np.ones(DEGREE + 1)
    for k in range(1, DEGREE + 1):
        f[k] = f[k - 1] * k
    return f


_FACT = _factorial_table()
# _FALL[k, m] = k! / (k - m)!: the factor d^m/ds^m s^k = _FALL[k, m] s^(k - m) (0 for m > k)
_FALL = np.array([[_FACT[k] / _FACT[k - m] if m <= k else 0.0 for m in range(ORDERS)]
                  for k in range(DEGREE + 1)])
# The end conditions on the upper coefficients c5..c9 (R1): M c_hi = b - (lower part)
_HI = np.arange(ORDERS, DEGREE + 1)
_M_HI_INV = np.linalg.inv(_FALL[_HI, :].T)          # (5, 5), rows m, columns k - 5
_M_LO = _FALL[:ORDERS, :].T                          # (5, 5): rows m, columns k = 0..4


@dataclass
class Limits:
    """Per joint (arrays of n); np.inf where unknown."""

    lower: np.ndarray          # position lower limit [rad] (already including any margin)
    upper: np.ndarray
    velocity: np.ndarray       # max |qd'|
    acceleration: np.ndarray   # max |qd''|

    def __post_init__(self):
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
    def n(self):
        return self.lower.size

    @classmethod
    def none(cls, n):
        inf = np.full(n, np.inf)
        return cls(-inf, inf.copy(), inf.copy(), inf.copy())

    def scaled(self, share):
        """Velocity and acceleration times ``share`` (positions unchanged)."""
        share = float(share)
        if not share > 0.0:
            raise ValueError(f'Limits.scaled: share must be > 0, got {share}')
        return Limits(self.lower.copy(), self.upper.copy(), self.velocity * share,
                      self.acceleration * share)


class Segment:
    """Degree-9 polynomial per joint on [t0, t1] with derivatives d0 (5, n) at t0 and d1 (5, n)
    at t1: the Hermite segment (R1).

    With h = t1 - t0 and s = (t - t0)/h, q(t) = sum_k c_k s^k, k = 0..9. The ten coefficients of
    each joint follow from the ten end conditions; c0..c4 are the Taylor coefficients at t0 and
    c5..c9 solve a constant 5 x 5 system (inverted once, at import). All derivative
    coefficients (divided by h^m) are precomputed, so evaluation is one matrix product.
    """

    kind = 'segment'

    def __init__(self, t0, d0, t1, d1):
        self.t0, self.t1 = float(t0), float(t1)
        self.h = self.t1 - self.t0
        if not (np.isfinite(self.t0) and np.isfinite(self.t1) and self.h > 0.0):
            raise ValueError(f'Segment needs finite t0 < t1, got [{t0}, {t1}]')
        d0 = np.array(d0, dtype=float)
        d1 = np.array(d1, dtype=float)
        if d0.ndim != 2 or d0.shape[0] != ORDERS or d0.shape != d1.shape:
            raise ValueError(f'Segment end conditions must both be ({ORDERS}, n), got '
                             f'{d0.shape} and {d1.shape}')
        if not (np.all(np.isfinite(d0)) and np.all(np.isfinite(d1))):
            raise ValueError('Segment end conditions must be finite')
        self.n = d0.shape[1]
        self.d0, self.d1 = d0, d1
        hp = self.h ** np.arange(ORDERS)[:, None]            # (5, 1): d^m/ds^m = h^m d^m/dt^m
        sign = (-1.0) ** np.arange(ORDERS)[:, None]
        # Two expansions of the same polynomial, about t0 in s and about t1 in u = 1 - s: each
        # reproduces its own end state to rounding (one expansion alone loses digits at the
        # far end when h is small and the high derivatives are tiny against the position).
        self.coef = _coefficients(d0 * hp, d1 * hp)
        self._fwd = _table(self.coef, self.h, np.ones((ORDERS, 1)))
        self._bwd = _table(_coefficients(d1 * hp * sign, d0 * hp * sign), self.h, sign)

    def eval_many(self, t):
        """(N, 5, n) at the times t; meant for t inside [t0, t1] (the polynomial itself outside)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        s = (t - self.t0) / self.h
        near_end = s >= 0.5
        x = np.where(near_end, 1.0 - s, s)
        powers = np.empty((t.size, DEGREE + 1))
        powers[:, 0] = 1.0
        for k in range(1, DEGREE + 1):
            powers[:, k] = powers[:, k - 1] * x
        if not near_end.any():
            out = powers @ self._fwd
        elif near_end.all():
            out = powers @ self._bwd
        else:
            out = np.where(near_end[:, None], powers @ self._bwd, powers @ self._fwd)
        return out.reshape(t.size, ORDERS, self.n)


def _coefficients(a, b):
    """c0..c9 (10, n) of p(x) on [0, 1] with p^(m)(0) = a[m], p^(m)(1) = b[m], m = 0..4 (R1)."""
    c = np.empty((DEGREE + 1, a.shape[1]))
    c[:ORDERS] = a / _FACT[:ORDERS, None]
    c[ORDERS:] = _M_HI_INV @ (b - _M_LO @ c[:ORDERS])
    return c


def _table(c, h, sign):
    """(10, 5 n): coefficient of x^k in the m-th time derivative, c_{k+m} (k+m)!/k! sign_m/h^m."""
    n = c.shape[1]
    tab = np.zeros((DEGREE + 1, ORDERS, n))
    for m in range(ORDERS):
        k = np.arange(DEGREE + 1 - m)
        tab[k, m, :] = c[k + m] * _FALL[k + m, m][:, None] * (sign[m, 0] / h ** m)
    return tab.reshape(DEGREE + 1, ORDERS * n)


class Hold:
    """Constant position q, all derivatives zero."""

    kind = 'hold'

    def __init__(self, q):
        self.q = np.array(q, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.q)):
            raise ValueError(f'hold position must be finite, got {self.q}')
        self.n = self.q.size

    def eval_many(self, t):
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.zeros((t.size, ORDERS, self.n))
        out[:, 0, :] = self.q
        return out


class Reference:
    """A piecewise reference of n joints: a list of pieces, each valid from its start time until
    the next piece's start time; the last piece extends to +inf (times before the first start
    belong to the first piece). A piece is one of

      - a profile (any object with eval_many, e.g. trajectory.Sine) evaluated at t (no time
        shift: a profile is a function of the reference time itself, so a Reference made of just
        one profile returns EXACTLY profile.eval_many(t) bit for bit — the paper's runs depend
        on it),
      - a :class:`Segment` (R1), evaluated at t clipped to its own [t0, t1] (a segment left as
        the final piece then freezes at its end state instead of running away),
      - a :class:`Hold`: constant position, all derivatives zero.

    ``version`` grows with every change and is unique across Reference objects (one counter).
    """

    def __init__(self, n, profile=None, hold=None, t0=0.0):
        self.n = int(n)
        if profile is not None and hold is not None:
            raise ValueError('Reference: give a profile or a hold position, not both')
        if profile is not None:
            piece = profile
        else:
            piece = Hold(np.zeros(self.n) if hold is None else hold)
        self._check_piece(piece)
        self._starts = np.array([float(t0)])
        self._pieces = [piece]
        self.version = next(_VERSIONS)

    def _check_piece(self, piece):
        if not hasattr(piece, 'eval_many'):
            raise TypeError(f'Reference piece {piece!r} has no eval_many')
        pn = getattr(piece, 'n', self.n)
        if pn != self.n:
            raise ValueError(f'Reference of {self.n} joints got a piece of {pn}')

    @property
    def pieces(self):
        """[(t_start, piece), ...] (a copy)."""
        return list(zip(self._starts.tolist(), self._pieces))

    def piece_at(self, t):
        i = max(int(np.searchsorted(self._starts, float(t), side='right')) - 1, 0)
        return self._starts[i], self._pieces[i]

    def _eval_piece(self, piece, t):
        if isinstance(piece, Segment):
            t = np.clip(t, piece.t0, piece.t1)
        return piece.eval_many(t)

    def eval_many(self, t):
        """(N, 5, n) at the times t [s] (an array in any order)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if len(self._pieces) == 1:
            return self._eval_piece(self._pieces[0], t)
        idx = np.searchsorted(self._starts, t, side='right') - 1
        np.maximum(idx, 0, out=idx)
        if t.size == 0:
            return np.empty((0, ORDERS, self.n))
        lo, hi = int(idx.min()), int(idx.max())
        if lo == hi:          # the usual chunk: all samples in one piece
            return self._eval_piece(self._pieces[lo], t)
        out = np.empty((t.size, ORDERS, self.n))
        for i in range(lo, hi + 1):
            mask = idx == i
            if mask.any():
                out[mask] = self._eval_piece(self._pieces[i], t[mask])
        return out

    def evaluate(self, t):
        """(5, n) at one time t."""
        return self.eval_many(np.array([float(t)]))[0]

    def replace_from(self, t, pieces):
        """Drop every piece starting at or after t, append ``pieces`` (a list of (t_start,
        piece), start times non-decreasing and >= t). The caller makes the junction at t
        smooth (plan_trajectory and start start their first segment at the current state)."""
        t = float(t)
        new = [(float(ts), p) for ts, p in pieces]
        prev = t
        for ts, p in new:
            if not np.isfinite(ts) or ts < prev:
                raise ValueError(f'replace_from({t}): piece start times must be finite, '
                                 f'non-decreasing and >= {t}, got {[s for s, _ in new]}')
            prev = ts
            self._check_piece(p)
        keep = self._starts < t
        if not keep.any() and not new:
            raise ValueError(f'replace_from({t}) with no pieces would leave the reference empty')
        self._starts = np.concatenate([self._starts[keep], [ts for ts, _ in new]])
        self._pieces = [p for p, k in zip(self._pieces, keep) if k] + [p for _, p in new]
        self.version = next(_VERSIONS)

    def end_time(self):
        """Start of the final piece if it is a hold, else inf."""
        return float(self._starts[-1]) if self.holding else float('inf')

    @property
    def holding(self):
        """True when the final piece is a hold (the reference comes to rest for good)."""
        return isinstance(self._pieces[-1], Hold)

    def holding_at(self, t):
        """True when the final piece is a hold and t has reached its start."""
        return self.holding and float(t) >= self._starts[-1]


def hold(t0, q):
    """A Reference resting at q from t0 on (all derivatives zero)."""
    q = np.asarray(q, dtype=float).reshape(-1)
    return Reference(q.size, hold=q, t0=t0)


# --- the transfer duration (R2) -------------------------------------------------------------

_SAMPLES = 129     # check points per candidate duration (ends included)
_GROW = 1.1        # geometric grid factor
_REFINE = 1.01     # bisection stops at this ratio
_PEAK_SAFETY = 2.0    # a sampled peak's estimated excess counts this many times
_EARLY = 8            # effort: samples of largest acceleration tried before all the others


def _basis(samples):
    """H[j, side, m, i]: j-th s-derivative at samples[i] of the Hermite basis polynomial (R1)
    that has m-th derivative 1 at the end ``side`` (0: s = 0, 1: s = 1), all others 0."""
    eye = np.eye(ORDERS)
    zero = np.zeros((ORDERS, ORDERS))
    H = np.empty((3, 2, ORDERS, samples.size))
    for side, (a, b) in enumerate(((eye, zero), (zero, eye))):
        c = _coefficients(a, b)                                  # (10, m)
        for j in range(3):
            k = np.arange(j, DEGREE + 1)
            powers = samples[:, None] ** (k - j)                 # (N, 10 - j)
            H[j, side] = (powers @ (c[k] * _FALL[k, j][:, None])).T
    return H


_S = np.linspace(0.0, 1.0, _SAMPLES)
_H = _basis(_S)


def _peak_ratio(values, limit):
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


class _Check:
    """Feasibility of Segment(0, d0, T, d1) for one pair of end states (R2).

    With the Hermite basis at the samples precomputed, the j-th time derivative of the
    segment of duration T is sum_m T^(m - j) P[j, m] (P[j, m] from the end states), so a
    candidate T costs a few array operations, not a segment.
    """

    def __init__(self, d0, d1, limits, torque, effort_limit, effort_share):
        self.d0 = np.array(d0, dtype=float)
        self.d1 = np.array(d1, dtype=float)
        n = self.d0.shape[1]
        self.limits = Limits.none(n) if limits is None else limits
        # P[j, m] (N, n) = H[j, 0, m] d0[m] + H[j, 1, m] d1[m]
        self.P = (_H[:, 0, :, :, None] * self.d0[None, :, None, :]
                  + _H[:, 1, :, :, None] * self.d1[None, :, None, :])
        # a hair of slack: an end state may sit exactly on a limit
        self.vmax = self.limits.velocity * (1.0 + 1e-9)
        self.amax = self.limits.acceleration * (1.0 + 1e-9)
        self.check_v = bool(np.isfinite(self.limits.velocity).any())
        self.check_a = bool(np.isfinite(self.limits.acceleration).any())
        self.torque = torque
        self.effort_joints = None
        if torque is not None and effort_limit is not None:
            cap = float(effort_share) * np.broadcast_to(
                np.asarray(effort_limit, dtype=float).reshape(-1), (n,))
            zero = np.zeros(n)
            static = np.maximum(np.abs(np.asarray(torque(self.d0[0], zero, zero), float)),
                                np.abs(np.asarray(torque(self.d1[0], zero, zero), float)))
            # a joint whose static torque alone exceeds its share cannot be helped by time
            joints = np.isfinite(cap) & (static <= cap)
            if joints.any():
                self.effort_joints = np.flatnonzero(joints)
                self.cap = cap[self.effort_joints] * (1.0 + 1e-9)

    def derivative(self, j, T):
        """(N, n): the j-th time derivative of the segment at the samples."""
        P = self.P[j]
        out = P[0] * T ** -j
        for m in range(1, ORDERS):
            out = out + P[m] * T ** (m - j)
        return out

    def _torques(self, T, acc, early):
        """|tau| / cap of the effort joints at the samples (N, k); with ``early``, None as soon
        as one of the samples of largest acceleration exceeds (the common rejection)."""
        q, qd = self.derivative(0, T), self.derivative(1, T)
        j = self.effort_joints
        tau = np.empty((_SAMPLES, j.size))
        done = np.zeros(_SAMPLES, dtype=bool)
        if early:
            for i in np.argsort(-np.abs(acc).max(axis=1))[:_EARLY]:
                tau[i] = np.asarray(self.torque(q[i], qd[i], acc[i]), dtype=float)[j]
                done[i] = True
                if np.any(np.abs(tau[i]) > self.cap):
                    return None
        for i in np.flatnonzero(~done):
            tau[i] = np.asarray(self.torque(q[i], qd[i], acc[i]), dtype=float)[j]
        return tau

    def ratio(self, T, early=False):
        """Largest |value| / limit over the checked quantities (<= 1: within), peaks refined
        (_peak_ratio); with ``early``, inf as soon as an effort sample is over."""
        T = float(T)
        worst = 0.0
        acc = None
        if self.check_v:
            worst = _peak_ratio(self.derivative(1, T), self.vmax)
            if early and worst > 1.0:
                return worst
        if self.check_a or self.effort_joints is not None:
            acc = self.derivative(2, T)
        if self.check_a:
            worst = max(worst, _peak_ratio(acc, self.amax))
            if early and worst > 1.0:
                return worst
        if self.effort_joints is not None:
            tau = self._torques(T, acc, early)
            if tau is None:
                return float('inf')
            worst = max(worst, _peak_ratio(tau, self.cap))
        return worst

    def __call__(self, T):
        return self.ratio(T, early=True) <= 1.0


def _least_violating(check, t_lo, t_max):
    """When no duration is within the limits (a splice inherits a state whose own continuation
    crosses a limit): the shortest T on the grid whose violation is within 1 % of the least."""
    grid = [float(t_lo)]
    while grid[-1] < t_max:
        grid.append(min(grid[-1] * _GROW, float(t_max)))
    ratios = np.array([check.ratio(T) for T in grid])
    best = ratios.min()
    i = int(np.argmax(ratios <= best * 1.01))
    return grid[i], float(ratios[i])


def _smallest(check, t_lo, t_max):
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


def transfer_duration(d0, d1, limits, torque=None, effort_limit=None, effort_share=0.5,
                      t_min=0.05, t_max=120.0):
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


def _rest(q, n):
    d = np.zeros((ORDERS, n))
    d[0] = q
    return d


def _within_velocity(v, n, limits):
    """A measured velocity as a segment may start with it: finite, within 0.999 x the limits."""
    v = np.asarray(v, dtype=float).reshape(n)
    vmax = limits.velocity if limits is not None else np.full(n, np.inf)
    return np.clip(np.where(np.isfinite(v), v, 0.0), -0.999 * vmax, 0.999 * vmax)


BRAKE_MAX_S = 5.0   # a brake longer than this is no brake: the least violating one is taken


def brake(t0, q, v, limits=None, torque=None, effort_limit=None, effort_share=0.5,
          t_min=0.05, t_max=BRAKE_MAX_S):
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

    def stop(T):
        return _rest(q + 0.5 * float(T) * d0[1], n)

    class _Own:
        # _Check with the stop of each candidate T
        def ratio(self, T, early=False):
            return _Check(d0, stop(T), limits, torque, effort_limit, effort_share).ratio(T, early)

        def __call__(self, T):
            return self.ratio(T, early=True) <= 1.0

    check = _Own()
    T = _smallest(check, t_min, t_max)
    if T >= t_max and not check(T):
        T, _ratio = _least_violating(check, t_min, t_max)
    return Segment(t0, d0, t0 + T, stop(T)), T


def start(profile, t0, q, limits=None, tolerance=1e-3, torque=None, effort_limit=None,
          effort_share=0.5, t_min=0.05, t_max=120.0, v=None):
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
            seg, T_b = brake(t0, q, v, limits, torque, effort_limit, effort_share,
                             t_min=min(t_min, 0.05))
            rest_ref, T_t = start(profile, t0 + T_b, seg.d1[0], limits, -1.0, torque,
                                  effort_limit, effort_share, t_min, t_max)
            ref = Reference(n, hold=q, t0=t0)
            ref.replace_from(t0, [(t0, seg)] + list(rest_ref.pieces))
            return ref, T_b + T_t

    def target(T):
        return profile.eval_many(np.array([t0 + T]))[0]

    def check(T):
        return _Check(d_rest, target(T), limits, torque, effort_limit, effort_share)(T)

    # Searching T with its own target is the fixed point of T <- (R2)(rest(q), profile(t0+T))
    # found directly: iterating that map may settle on different fixed points (or none).
    T = _smallest(check, t_min, t_max)
    ref = Reference(n, hold=q, t0=t0)
    ref.replace_from(t0, [(t0, Segment(t0, d_rest, t0 + T, target(T))), (t0 + T, profile)])
    return ref, T


# --- JointTrajectory (joint_trajectory_controller semantics) --------------------------------

class TrajectoryError(ValueError):
    """A refused JointTrajectory; ``kind`` is one of KINDS, the message one line naming the
    joint / point index / value."""

    KINDS = ('unknown_joint', 'missing_joint', 'duplicate_joint', 'empty', 'non_finite',
             'time_not_increasing', 'wrong_length', 'position_limit')

    def __init__(self, kind, message):
        assert kind in self.KINDS, kind
        super().__init__(message)
        self.kind = kind


def _estimate_velocities(times, pos, given, vmax):
    """Velocities at knots 1..m: the given ones, else the mean of the adjacent slopes (0 where
    the slope changes sign or vanishes: a local extremum), clipped to the limit; the last 0.
    times (m + 1,), pos (m + 1, n) include knot 0 (the current reference)."""
    m = len(times) - 1
    slopes = np.diff(pos, axis=0) / np.diff(times)[:, None]     # (m, n): slope into knot i+1
    v = np.zeros((m + 1, pos.shape[1]))
    for i in range(1, m):
        if given[i] is not None:
            v[i] = given[i]
            continue
        a, b = slopes[i - 1], slopes[i]
        est = np.where(a * b > 0.0, 0.5 * (a + b), 0.0)
        v[i] = np.clip(est, -vmax, vmax)
    return v


def plan_trajectory(reference, t_start, joint_names, msg_joint_names, points, limits,
                    torque=None, effort_limit=None, effort_share=0.5):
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
        raise ValueError(f'plan_trajectory: reference has {reference.n} joints, '
                         f'joint_names {n}')
    seen = set()
    for name in msg_joint_names:
        if name in seen:
            raise TrajectoryError('duplicate_joint', f"joint '{name}' appears twice in joint_names")
        seen.add(name)
    for name in msg_joint_names:
        if name not in joint_names:
            raise TrajectoryError('unknown_joint', f"unknown joint '{name}' (controlled: "
                                  f"{', '.join(joint_names)})")
    for name in joint_names:
        if name not in seen:
            raise TrajectoryError('missing_joint', f"joint '{name}' missing from the trajectory "
                                  '(every controlled joint must be given)')
    points = list(points)
    if not points:
        raise TrajectoryError('empty', 'trajectory has no points')
    perm = [msg_joint_names.index(name) for name in joint_names]
    t_start = float(t_start)
    times, pos, vel, acc = [0.0], [], [], []
    for i, pt in enumerate(points):
        tfs, p, v, a = pt
        p, v, a = (np.asarray(x if x is not None else [], dtype=float).reshape(-1)
                   for x in (p, v, a))
        if p.size != n:
            raise TrajectoryError('wrong_length', f'point {i}: {p.size} positions for {n} joints')
        for what, x in (('velocities', v), ('accelerations', a)):
            if x.size not in (0, n):
                raise TrajectoryError('wrong_length',
                                      f'point {i}: {x.size} {what} for {n} joints (0 or {n})')
        tfs = float(tfs)
        for what, x in (('time_from_start', np.array([tfs])), ('positions', p),
                        ('velocities', v), ('accelerations', a)):
            bad = ~np.isfinite(x)
            if bad.any():
                j = int(np.argmax(bad))
                who = '' if what == 'time_from_start' else f" joint '{msg_joint_names[j]}'"
                raise TrajectoryError('non_finite', f'point {i}{who}: {what} = {x[j]}')
        if not tfs > times[-1]:
            raise TrajectoryError(
                'time_not_increasing',
                f'point {i}: time_from_start {tfs} s must be > 0' if i == 0 else
                f'point {i}: time_from_start {tfs} s not after point {i - 1} ({times[-1]} s)')
        p, v, a = p[perm], (v[perm] if v.size else None), (a[perm] if a.size else None)
        out = (p < limits.lower) | (p > limits.upper)
        if out.any():
            j = int(np.argmax(out))
            raise TrajectoryError('position_limit',
                                  f"point {i} joint '{joint_names[j]}': position {p[j]} outside "
                                  f'[{limits.lower[j]}, {limits.upper[j]}]')
        times.append(tfs)
        pos.append(p)
        vel.append(v)
        acc.append(a)

    m = len(points)
    k0 = reference.evaluate(t_start)
    end_zeroed = (vel[-1] is not None and np.any(vel[-1] != 0.0)) or \
                 (acc[-1] is not None and np.any(acc[-1] != 0.0))
    positions = np.vstack([k0[0]] + pos)                      # (m + 1, n)
    given_v = [None] + vel
    offsets = np.array(times)                                 # from t_start, before retiming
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
        worst = {}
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
    knot_times = t_start + offsets
    pieces = [(knot_times[i - 1], Segment(knot_times[i - 1], knots[i - 1], knot_times[i],
                                          knots[i])) for i in range(1, m + 1)]
    pieces.append((knot_times[-1], Hold(positions[-1])))
    reference.replace_from(t_start, pieces)
    stretch = float(offsets[-1] - times[-1])
    return {'t_end': float(knot_times[-1]), 'retimed': bool(stretch > 1e-12),
            'stretch_s': max(stretch, 0.0), 'segments': m, 'times': knot_times[1:].copy(),
            'end_state_zeroed': bool(end_zeroed), 'limits_met': not worst,
            'over_limit': max(worst.values(), default=0.0)}
