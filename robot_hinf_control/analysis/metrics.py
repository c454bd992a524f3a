"""Metrics of one run from its sampled series (control-law.md §6.1 definitions).

The same function scores an offline result and a recorded bag, so the numbers printed by
``run_experiment`` and ``analyze_bag`` agree. Integrals: z by the trapezoid rule; w by the
left rectangle rule, exact for the sim's zero-order-held disturbance (interfaces.md
``disturbance``); a continuous-variant run passes its RK4-integrated Iz, Iw instead.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Sequence

import numpy as np

from .._types import ArrayLike, FloatArray


def cumulative_trapezoid(y: FloatArray, t: FloatArray) -> FloatArray:
    out = np.zeros_like(t, dtype=float)
    if t.size > 1:
        out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def cumulative_held(y: FloatArray, t: FloatArray) -> FloatArray:
    """int_0^t of a signal held constant from each sample to the next."""
    out = np.zeros_like(t, dtype=float)
    if t.size > 1:
        out[1:] = np.cumsum(y[:-1] * np.diff(t))
    return out


def _rms(a: FloatArray, axis: int = 0) -> FloatArray:
    return np.sqrt(np.mean(np.square(a), axis=axis)) if a.size else np.full(a.shape[1:], np.nan)


@dataclass
class Metrics:
    duration: float
    window: tuple[float, float]
    e1_rms: list[float]  # per joint, whole run
    e1_max: list[float]
    e1_rms_window: list[float]  # per joint, window
    e1_max_window: list[float]
    e2_rms: list[float]
    e2_max: list[float]
    e2_rms_window: list[float]
    e2_max_window: list[float]
    e1_norm_rms_window: float  # rms/max of |e1| (Euclidean) over the window (§6.1)
    e1_norm_max_window: float
    effort_rms: list[float]
    effort_peak: list[float]
    effort_peak_abs: float
    l2_ratio: float  # sqrt(int|z|^2 / int|w|^2)
    int_z2: float
    int_w2: float
    gamma: float | None = None
    v0: float | None = None
    residual_max: float | None = None  # max_t V(t) - V(0) + int|z|^2 - gamma^2 int|w|^2
    residual_final: float | None = None
    residual: FloatArray | None = field(default=None, repr=False)
    diverged_at: float | None = None  # time the closed loop blew up (samples after it are dropped)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop('residual')
        return d


def compute_metrics(
    t: ArrayLike,
    e1: ArrayLike,
    e2: ArrayLike,
    u: ArrayLike,
    w: ArrayLike | None,
    window: tuple[float, float] | None = None,
    gamma: float | None = None,
    v: ArrayLike | None = None,
    iz: ArrayLike | None = None,
    iw: ArrayLike | None = None,
    restarts: Sequence[int] = (),
) -> Metrics:
    """Metrics of sampled series (t in s). ``v`` = storage V(t_k) (None: no residual).

    ``window`` defaults to the last half of the run. ``restarts`` are sample indices where
    the residual restarts (a gain change makes V a different function).
    """
    t = np.asarray(t, dtype=float)
    e1 = np.asarray(e1, dtype=float)
    e2 = np.asarray(e2, dtype=float)
    u = np.asarray(u, dtype=float)
    w = np.asarray(w, dtype=float) if w is not None else np.zeros((t.size, 2))
    if window is None:
        window = (t[0] + 0.5 * (t[-1] - t[0]), t[-1])
    win = (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)
    z2 = np.sum(e1**2, axis=1) + np.sum(e2**2, axis=1)
    w2 = np.sum(w**2, axis=1)
    iz = cumulative_trapezoid(z2, t) if iz is None else np.asarray(iz, dtype=float)
    iw = cumulative_held(w2, t) if iw is None else np.asarray(iw, dtype=float)
    norm1 = np.linalg.norm(e1, axis=1)
    m = Metrics(
        duration=float(t[-1] - t[0]),
        window=(float(window[0]), float(window[1])),
        e1_rms=_rms(e1).tolist(),
        e1_max=np.max(np.abs(e1), axis=0).tolist(),
        e1_rms_window=_rms(e1[win]).tolist(),
        e1_max_window=np.max(np.abs(e1[win]), axis=0).tolist(),
        e2_rms=_rms(e2).tolist(),
        e2_max=np.max(np.abs(e2), axis=0).tolist(),
        e2_rms_window=_rms(e2[win]).tolist(),
        e2_max_window=np.max(np.abs(e2[win]), axis=0).tolist(),
        e1_norm_rms_window=float(np.sqrt(np.mean(norm1[win] ** 2))),
        e1_norm_max_window=float(np.max(norm1[win])),
        effort_rms=_rms(u).tolist(),
        effort_peak=np.max(np.abs(u), axis=0).tolist(),
        effort_peak_abs=float(np.max(np.abs(u))),
        l2_ratio=float(np.sqrt(iz[-1] / iw[-1])) if iw[-1] > 0 else float('inf'),
        int_z2=float(iz[-1]),
        int_w2=float(iw[-1]),
        gamma=gamma,
    )
    if v is not None and gamma is not None:
        m.residual = dissipation_residual(v, iz, iw, gamma, restarts)
        m.v0 = float(np.asarray(v, dtype=float)[0])
        m.residual_max = float(np.max(m.residual))
        m.residual_final = float(m.residual[-1])
    return m


def dissipation_residual(
    v: ArrayLike, iz: FloatArray, iw: FloatArray, gamma: float, restarts: Sequence[int] = ()
) -> FloatArray:
    """R(t) = V(t) - V(t0) + int_t0^t |z|^2 - gamma^2 int_t0^t |w|^2 (§5), restarted at t0 in restarts."""
    v = np.asarray(v, dtype=float)
    r = np.empty_like(v)
    starts = sorted({0, *[int(i) for i in restarts if 0 < int(i) < v.size]})
    bounds = starts + [v.size]
    for a, b in zip(bounds[:-1], bounds[1:]):
        r[a:b] = v[a:b] - v[a] + (iz[a:b] - iz[a]) - gamma**2 * (iw[a:b] - iw[a])
    return r


def l2_incremental(t: ArrayLike, z_w: ArrayLike, z_0: ArrayLike, int_w2: float) -> float:
    """L2inc = sqrt(int |z_w - z_0|^2 dt / int |w|^2 dt) (§6.1): z_w, z_0 (N, nz) from the
    disturbed and the undisturbed run on the same samples t (s), trapezoid rule; int_w2 of
    the disturbed run."""
    dz = np.asarray(z_w, dtype=float) - np.asarray(z_0, dtype=float)
    integ = cumulative_trapezoid(np.sum(dz * dz, axis=1), np.asarray(t, dtype=float))[-1]
    return float(np.sqrt(integ / int_w2)) if int_w2 > 0 else float('inf')


def format_summary(m: Metrics, title: str = '') -> str:
    """Human-readable multi-line summary of one run."""

    def j(vals: Sequence[float], fmt: str = '{:.4g}') -> str:
        return ', '.join(fmt.format(x) for x in vals)

    lines = [title] if title else []
    if m.diverged_at is not None:
        lines.append(
            f'  CLOSED LOOP UNSTABLE: the state diverged at t = {m.diverged_at:.3f} s; '
            f'metrics cover [0, {m.diverged_at:.3f}) s only'
        )
    w0, w1 = m.window
    lines += [
        f'  e1 rms [rad]        all: ({j(m.e1_rms)})   [{w0:g}, {w1:g}] s: ({j(m.e1_rms_window)})',
        f'  e1 max [rad]        all: ({j(m.e1_max)})   [{w0:g}, {w1:g}] s: ({j(m.e1_max_window)})',
        f'  |e1| rms/max window: {m.e1_norm_rms_window:.4g} / {m.e1_norm_max_window:.4g} rad',
        f'  effort rms [N m]: ({j(m.effort_rms)})   peak: ({j(m.effort_peak)})',
        f'  L2 ratio ||z||/||w||: {m.l2_ratio:.4g}   (int|z|^2 = {m.int_z2:.4g}, int|w|^2 = {m.int_w2:.4g})',
    ]
    if m.residual_max is not None:
        lines.append(
            f'  dissipation residual max_t R(t): {m.residual_max:+.3e}   '
            f'(gamma = {m.gamma:g}, V(0) = {m.v0:.4g})'
        )
    else:
        lines.append('  dissipation residual: n/a (law has no storage function)')
    return '\n'.join(lines)
