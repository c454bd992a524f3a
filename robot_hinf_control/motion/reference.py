"""The reference generator: profiles, holds, smooth transfers and JointTrajectory splices (§0.4).

A :class:`Reference` is a piecewise function of the reference time t whose value is the array
``ref[k, j] = qd_j^(k)(t)``, k = 0..4, exactly like the profiles of ``motion/profiles.py`` (§0.3).
Its pieces are profiles (evaluated at t itself, no time shift), degree-9 Hermite
:class:`Segment` s (R1) and holds. Every junction the functions of this module build is C^4,
the continuity Theorem 2 needs for a continuous storage function and torque (§0.4).

Pure numpy, no ROS: the controller node, the offline simulator and the lifecycle call it.
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING, Sequence

import numpy as np

from .._types import ArrayLike, FloatArray

if TYPE_CHECKING:
    from .profiles import Trajectory


ORDERS = 5  # derivative orders 0..4 (same as trajectory.ORDERS)
DEGREE = 2 * ORDERS - 1  # 9: matches ORDERS derivatives at both ends

# Every Reference change takes a fresh number from one process-wide counter: versions grow
# with every change (as "+= 1" would) and, besides, never repeat across Reference objects,
# so a cache keyed on the version alone also notices that the node swapped its Reference.
_VERSIONS = itertools.count(1)


def _factorial_table() -> FloatArray:
    f = np.ones(DEGREE + 1)
    for k in range(1, DEGREE + 1):
        f[k] = f[k - 1] * k
    return f


_FACT = _factorial_table()
# _FALL[k, m] = k! / (k - m)!: the factor d^m/ds^m s^k = _FALL[k, m] s^(k - m) (0 for m > k)
_FALL = np.array(
    [[_FACT[k] / _FACT[k - m] if m <= k else 0.0 for m in range(ORDERS)] for k in range(DEGREE + 1)]
)
# The end conditions on the upper coefficients c5..c9 (R1): M c_hi = b - (lower part)
_HI = np.arange(ORDERS, DEGREE + 1)
_M_HI_INV = np.linalg.inv(_FALL[_HI, :].T)  # (5, 5), rows m, columns k - 5
_M_LO = _FALL[:ORDERS, :].T  # (5, 5): rows m, columns k = 0..4


class Segment:
    """Degree-9 polynomial per joint on [t0, t1] with derivatives d0 (5, n) at t0 and d1 (5, n)
    at t1: the Hermite segment (R1).

    With h = t1 - t0 and s = (t - t0)/h, q(t) = sum_k c_k s^k, k = 0..9. The ten coefficients of
    each joint follow from the ten end conditions; c0..c4 are the Taylor coefficients at t0 and
    c5..c9 solve a constant 5 x 5 system (inverted once, at import). All derivative
    coefficients (divided by h^m) are precomputed, so evaluation is one matrix product.
    """

    kind = 'segment'

    def __init__(self, t0: float, d0: ArrayLike, t1: float, d1: ArrayLike):
        self.t0, self.t1 = float(t0), float(t1)
        self.h = self.t1 - self.t0
        if not (np.isfinite(self.t0) and np.isfinite(self.t1) and self.h > 0.0):
            raise ValueError(f'Segment needs finite t0 < t1, got [{t0}, {t1}]')
        d0 = np.array(d0, dtype=float)
        d1 = np.array(d1, dtype=float)
        if d0.ndim != 2 or d0.shape[0] != ORDERS or d0.shape != d1.shape:
            raise ValueError(
                f'Segment end conditions must both be ({ORDERS}, n), got {d0.shape} and {d1.shape}'
            )
        if not (np.all(np.isfinite(d0)) and np.all(np.isfinite(d1))):
            raise ValueError('Segment end conditions must be finite')
        self.n = d0.shape[1]
        self.d0, self.d1 = d0, d1
        hp = self.h ** np.arange(ORDERS)[:, None]  # (5, 1): d^m/ds^m = h^m d^m/dt^m
        sign = (-1.0) ** np.arange(ORDERS)[:, None]
        # Two expansions of the same polynomial, about t0 in s and about t1 in u = 1 - s: each
        # reproduces its own end state to rounding (one expansion alone loses digits at the
        # far end when h is small and the high derivatives are tiny against the position).
        self.coef = _coefficients(d0 * hp, d1 * hp)
        self._fwd = _table(self.coef, self.h, np.ones((ORDERS, 1)))
        self._bwd = _table(_coefficients(d1 * hp * sign, d0 * hp * sign), self.h, sign)

    def eval_many(self, t: ArrayLike) -> FloatArray:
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


def _coefficients(a: FloatArray, b: FloatArray) -> FloatArray:
    """c0..c9 (10, n) of p(x) on [0, 1] with p^(m)(0) = a[m], p^(m)(1) = b[m], m = 0..4 (R1)."""
    c = np.empty((DEGREE + 1, a.shape[1]))
    c[:ORDERS] = a / _FACT[:ORDERS, None]
    c[ORDERS:] = _M_HI_INV @ (b - _M_LO @ c[:ORDERS])
    return c


def _table(c: FloatArray, h: float, sign: np.ndarray) -> FloatArray:
    """(10, 5 n): coefficient of x^k in the m-th time derivative, c_{k+m} (k+m)!/k! sign_m/h^m."""
    n = c.shape[1]
    tab = np.zeros((DEGREE + 1, ORDERS, n))
    for m in range(ORDERS):
        k = np.arange(DEGREE + 1 - m)
        tab[k, m, :] = c[k + m] * _FALL[k + m, m][:, None] * (sign[m, 0] / h**m)
    return tab.reshape(DEGREE + 1, ORDERS * n)


class Hold:
    """Constant position q, all derivatives zero."""

    kind = 'hold'

    def __init__(self, q: ArrayLike):
        self.q = np.array(q, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.q)):
            raise ValueError(f'hold position must be finite, got {self.q}')
        self.n = self.q.size

    def eval_many(self, t: ArrayLike) -> FloatArray:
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

    def __init__(
        self, n: int, profile: Trajectory | None = None, hold: ArrayLike | None = None, t0: float = 0.0
    ):
        self.n = int(n)
        if profile is not None and hold is not None:
            raise ValueError('Reference: give a profile or a hold position, not both')
        if profile is not None:
            piece: Trajectory = profile
        else:
            piece = Hold(np.zeros(self.n) if hold is None else hold)
        self._check_piece(piece)
        self._starts = np.array([float(t0)])
        self._pieces: list[Trajectory] = [piece]
        self.version = next(_VERSIONS)

    def _check_piece(self, piece: Trajectory) -> None:
        if not hasattr(piece, 'eval_many'):
            raise TypeError(f'Reference piece {piece!r} has no eval_many')
        pn = getattr(piece, 'n', self.n)
        if pn != self.n:
            raise ValueError(f'Reference of {self.n} joints got a piece of {pn}')

    @property
    def pieces(self) -> list[tuple[float, Trajectory]]:
        """[(t_start, piece), ...] (a copy)."""
        return list(zip(self._starts.tolist(), self._pieces))

    def piece_at(self, t: float) -> tuple[float, Trajectory]:
        i = max(int(np.searchsorted(self._starts, float(t), side='right')) - 1, 0)
        return self._starts[i], self._pieces[i]

    def _eval_piece(self, piece: Trajectory, t: FloatArray) -> FloatArray:
        if isinstance(piece, Segment):
            t = np.clip(t, piece.t0, piece.t1)
        return piece.eval_many(t)

    def eval_many(self, t: ArrayLike) -> FloatArray:
        """(N, 5, n) at the times t [s] (an array in any order)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if len(self._pieces) == 1:
            return self._eval_piece(self._pieces[0], t)
        idx = np.searchsorted(self._starts, t, side='right') - 1
        np.maximum(idx, 0, out=idx)
        if t.size == 0:
            return np.empty((0, ORDERS, self.n))
        lo, hi = int(idx.min()), int(idx.max())
        if lo == hi:  # the usual chunk: all samples in one piece
            return self._eval_piece(self._pieces[lo], t)
        out = np.empty((t.size, ORDERS, self.n))
        for i in range(lo, hi + 1):
            mask = idx == i
            if mask.any():
                out[mask] = self._eval_piece(self._pieces[i], t[mask])
        return out

    def evaluate(self, t: float) -> FloatArray:
        """(5, n) at one time t."""
        return self.eval_many(np.array([float(t)]))[0]

    def replace_from(self, t: float, pieces: Sequence[tuple[float, Trajectory]]) -> None:
        """Drop every piece starting at or after t, append ``pieces`` (a list of (t_start,
        piece), start times non-decreasing and >= t). The caller makes the junction at t
        smooth (plan_trajectory and start start their first segment at the current state)."""
        t = float(t)
        new = [(float(ts), p) for ts, p in pieces]
        prev = t
        for ts, p in new:
            if not np.isfinite(ts) or ts < prev:
                raise ValueError(
                    f'replace_from({t}): piece start times must be finite, '
                    f'non-decreasing and >= {t}, got {[s for s, _ in new]}'
                )
            prev = ts
            self._check_piece(p)
        keep = self._starts < t
        if not keep.any() and not new:
            raise ValueError(f'replace_from({t}) with no pieces would leave the reference empty')
        self._starts = np.concatenate([self._starts[keep], [ts for ts, _ in new]])
        self._pieces = [p for p, k in zip(self._pieces, keep) if k] + [p for _, p in new]
        self.version = next(_VERSIONS)

    def end_time(self) -> float:
        """Start of the final piece if it is a hold, else inf."""
        return float(self._starts[-1]) if self.holding else float('inf')

    @property
    def holding(self) -> bool:
        """True when the final piece is a hold (the reference comes to rest for good)."""
        return isinstance(self._pieces[-1], Hold)

    def holding_at(self, t: float) -> bool:
        """True when the final piece is a hold and t has reached its start."""
        return self.holding and float(t) >= self._starts[-1]


def hold(t0: float, q: ArrayLike) -> Reference:
    """A Reference resting at q from t0 on (all derivatives zero)."""
    q = np.asarray(q, dtype=float).reshape(-1)
    return Reference(q.size, hold=q, t0=t0)
