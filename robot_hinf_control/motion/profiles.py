"""Desired link trajectories with analytic derivatives up to order 4 (control-law.md §0.3).

Theorem 1 needs qd, qd', qd''; Theorem 2 needs qd up to qd''''. Every trajectory returns
an array of shape (..., 5, n): derivative order 0..4, joint 1..n (n = 2 for the closed-form
arm, the controlled joints of a URDF arm, §7).
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from .._types import ArrayLike, FloatArray
from ..param_structs import ControllerTrajectoryParams

ORDERS = 5


class Trajectory(Protocol):
    """What a law's ``trajectory`` is: a profile of this module (or a
    :class:`.reference.Reference`), evaluated at many times at once."""

    n: int

    def eval_many(self, t: ArrayLike) -> FloatArray: ...


class Sine:
    """qd_j(t) = offset_j + amplitude_j sin(frequency_j t + phase_j); the paper's 0.1 sin 2t."""

    kind = 'sine'

    def __init__(
        self,
        amplitude: ArrayLike = (0.1, 0.1),
        frequency: ArrayLike = (2.0, 2.0),
        phase: ArrayLike = (0.0, 0.0),
        offset: ArrayLike = (0.0, 0.0),
    ):
        self.amplitude = np.asarray(amplitude, dtype=float).reshape(-1)
        n = self.n = self.amplitude.size
        self.frequency = np.asarray(frequency, dtype=float).reshape(n)
        self.phase = np.asarray(phase, dtype=float).reshape(n)
        self.offset = np.asarray(offset, dtype=float).reshape(n)

    def eval_many(self, t: ArrayLike) -> FloatArray:
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.empty((t.size, ORDERS, self.n))
        for j in range(self.n):
            arg = self.frequency[j] * t + self.phase[j]
            s, c = np.sin(arg), np.cos(arg)
            w = self.frequency[j]
            a = self.amplitude[j]
            # d^k/dt^k sin = w^k sin(arg + k pi/2): cycle through (s, c, -s, -c)
            cyc = (s, c, -s, -c, s)
            for k in range(ORDERS):
                out[:, k, j] = a * w**k * cyc[k]
            out[:, 0, j] += self.offset[j]
        return out


class SumOfSines:
    """qd_j(t) = offset_j + sum_i A_ij sin(w_i t + phi_ij): a richer, persistently exciting reference."""

    kind = 'sum_of_sines'

    def __init__(
        self,
        amplitudes: ArrayLike,
        frequencies: ArrayLike,
        phases: Sequence[Any] | np.ndarray | None = None,
        offset: ArrayLike = (0.0, 0.0),
    ):
        a = np.asarray(amplitudes, dtype=float).reshape(-1)
        self.frequencies = np.asarray(frequencies, dtype=float).reshape(-1)
        self.offset = np.asarray(offset, dtype=float).reshape(-1)
        nj = self.n = self.offset.size
        n = self.frequencies.size
        if a.size == n:
            a = np.repeat(a[:, None], nj, axis=1)
        self.amplitudes = a.reshape(n, nj)
        ph = np.zeros((n, nj)) if phases is None or len(phases) == 0 else np.asarray(phases, float)
        if ph.size == n:
            ph = np.repeat(ph.reshape(n, 1), nj, axis=1)
        self.phases = ph.reshape(n, nj)

    def eval_many(self, t: ArrayLike) -> FloatArray:
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.zeros((t.size, ORDERS, self.n))
        for i, w in enumerate(self.frequencies):
            for j in range(self.n):
                arg = w * t + self.phases[i, j]
                s, c = np.sin(arg), np.cos(arg)
                cyc = (s, c, -s, -c, s)
                for k in range(ORDERS):
                    out[:, k, j] += self.amplitudes[i, j] * w**k * cyc[k]
        out[:, 0, :] += self.offset
        return out


class Quintic:
    """Point-to-point quintic from ``start`` to ``goal`` over [t0, t0 + duration], at rest at both ends.

    qd = start + (goal - start) (10 s^3 - 15 s^4 + 6 s^5), s = (t - t0)/duration clipped to [0, 1].
    Its fourth derivative jumps at the ends (a quintic is only C^2 there; Theorem 2 still
    only needs qd'''' to exist pointwise).
    """

    kind = 'quintic'

    def __init__(
        self,
        start: ArrayLike = (0.0, 0.0),
        goal: ArrayLike = (0.5, 0.5),
        t0: float = 0.0,
        duration: float = 2.0,
    ):
        self.start = np.asarray(start, dtype=float).reshape(-1)
        self.n = self.start.size
        self.goal = np.asarray(goal, dtype=float).reshape(self.n)
        self.t0 = float(t0)
        self.duration = float(duration)
        if not self.duration > 0.0:
            raise ValueError(f'quintic duration must be > 0, got {self.duration}')

    def eval_many(self, t: ArrayLike) -> FloatArray:
        t = np.asarray(t, dtype=float).reshape(-1)
        T = self.duration
        s = (t - self.t0) / T
        inside = (s > 0.0) & (s < 1.0)
        s = np.clip(s, 0.0, 1.0)
        polys = (
            10 * s**3 - 15 * s**4 + 6 * s**5,
            (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
            (60 * s - 180 * s**2 + 120 * s**3) / T**2,
            (60 - 360 * s + 360 * s**2) / T**3,
            (-360 + 720 * s) / T**4,
        )
        out = np.empty((t.size, ORDERS, self.n))
        d = self.goal - self.start
        for k in range(ORDERS):
            p = polys[k] if k == 0 else np.where(inside, polys[k], 0.0)
            out[:, k, :] = p[:, None] * d[None, :]
        out[:, 0, :] += self.start
        return out


def evaluate(traj: Trajectory, t: float) -> FloatArray:
    """Reference at one time t: array (5, n)."""
    return traj.eval_many(np.array([t]))[0]


def per_joint(v: Any, n: int, name: str) -> list[float]:
    """One value per joint from 1 value (every joint) or n; two equal values (the parameter
    tables' two-link defaults) also count as one for every joint."""
    v = [float(x) for x in (v if isinstance(v, (list, tuple, np.ndarray)) else [v])]
    if len(v) == 2 and n != 2 and v[0] == v[1]:
        v = v[:1]
    if len(v) == 1:
        return v * n
    if len(v) != n:
        raise ValueError(f'{name} needs 1 value (every joint) or {n} (one per joint), got {len(v)}')
    return v


def trajectory_params(
    spec: ControllerTrajectoryParams | Mapping[str, Any] | None,
) -> ControllerTrajectoryParams:
    """The controller's ``trajectory.*`` parameters as their typed group: a resolved one as it
    is (``ControllerParams.trajectory``), a partial dict without the prefix resolved against the
    table (its defaults, types and ranges; the table is the one place of a default)."""
    if isinstance(spec, ControllerTrajectoryParams):
        return spec
    from .. import params as P  # the tables import the model: resolved lazily

    return P.resolve('controller', {f'trajectory.{k}': v for k, v in (spec or {}).items()}).trajectory


def make_trajectory(
    spec: ControllerTrajectoryParams | Mapping[str, Any] | None, n: int = 2
) -> Sine | Quintic | SumOfSines:
    """Build a trajectory for n joints from the controller's ``trajectory.*`` parameters
    (:func:`trajectory_params`)."""
    t = trajectory_params(spec)

    def pair(key: str, value: list[float]) -> list[float]:
        return per_joint(value, n, f'trajectory.{key}')

    if t.type == 'sine':
        return Sine(
            pair('amplitude', t.amplitude),
            pair('frequency', t.frequency),
            pair('phase', t.phase),
            pair('offset', t.offset),
        )
    if t.type == 'quintic':
        return Quintic(pair('start', t.start), pair('goal', t.goal), t.t0, t.duration)
    if t.type == 'sum_of_sines':
        return SumOfSines(t.amplitudes, t.frequencies, None, pair('offset', t.offset))
    raise ValueError(f"unknown trajectory.type '{t.type}' (sine, quintic, sum_of_sines)")
