"""Square-integrable disturbance profiles w(t) (control-law.md §6.1).

Every profile is zero outside a finite window, so int |w|^2 < inf as the L2-gain bound
requires. A profile maps times (N,) to an array (N, nw): rigid nw = 2 (w on the links),
elastic nw = 4 (w1 on the links, then w2 on the motors).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from .._types import ArrayLike, FloatArray
from ..param_structs import SimDisturbanceParams

EDGE = 0.1  # raised-cosine edge length of §6.1 [s]

# one channel of a profile: (channel, times (N,) -> values (N,), or a scalar for every time)
Term = tuple[int, Callable[[FloatArray], FloatArray | float]]


def window(t: ArrayLike, t0: float, t1: float, edge: float = EDGE) -> FloatArray:
    """win(t; t0, t1) of §6.1: 1 on [t0 + edge, t1 - edge], C^1 raised-cosine edges, 0 outside."""
    t = np.asarray(t, dtype=float)
    out = np.zeros_like(t)
    rise = (t > t0) & (t < t0 + edge)
    fall = (t > t1 - edge) & (t < t1)
    flat = (t >= t0 + edge) & (t <= t1 - edge)
    out[rise] = 0.5 * (1.0 - np.cos(np.pi * (t[rise] - t0) / edge))
    out[fall] = 0.5 * (1.0 - np.cos(np.pi * (t1 - t[fall]) / edge))
    out[flat] = 1.0
    return out


class Profile:
    """Sum of per-channel terms, scaled by ``scale``."""

    def __init__(self, name: str, nw: int, terms: list[Term], scale: float = 1.0):
        self.name = name
        self.nw = nw
        self.terms = terms  # list of (channel, callable t -> values)
        self.scale = float(scale)

    def eval_many(self, t: ArrayLike) -> FloatArray:
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.zeros((t.size, self.nw))
        for ch, f in self.terms:
            if ch < self.nw:
                out[:, ch] += f(t)
        return self.scale * out

    def eval(self, t: float) -> FloatArray:
        return self.eval_many(np.array([t]))[0]


def _paper_terms() -> list[Term]:
    """The documented stand-in for the paper's Fig. 1 (§6.1): pulses and sine bursts in [1, 9] s."""
    return [
        (0, lambda t: 10.0 * window(t, 1.0, 3.0) - 10.0 * window(t, 6.0, 7.5)),
        (1, lambda t: 5.0 * np.sin(4.0 * t) * window(t, 4.0, 9.0)),
        (2, lambda t: 5.0 * np.sin(7.0 * t) * window(t, 2.0, 8.0)),
        (3, lambda t: 4.0 * window(t, 5.5, 8.5)),
    ]


def _arr(v: Any, n: int, name: str) -> FloatArray:
    a = np.asarray(v if isinstance(v, (list, tuple, np.ndarray)) else [v], dtype=float).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, n)
    if a.size != n:
        raise ValueError(f'disturbance.{name} needs 1 or {n} values, got {a.size}')
    return a


def _noise_terms(
    nw: int, amplitude: FloatArray, t0: float, t1: float, seed: int, bandwidth: float
) -> list[Term]:
    """Seeded band-limited noise: random sines below ``bandwidth`` rad/s, windowed to [t0, t1]."""
    rng = np.random.default_rng(int(seed))
    n_modes = 16
    terms: list[Term] = []
    for ch in range(nw):
        freqs = rng.uniform(0.2, bandwidth, n_modes)
        phases = rng.uniform(0.0, 2 * np.pi, n_modes)
        gains = rng.normal(size=n_modes)
        gains *= amplitude[ch] / np.sqrt(0.5 * np.sum(gains**2))  # rms = amplitude
        # (the type: ignore of these lambdas: mypy cannot type bound default arguments)
        terms.append(
            (
                ch,
                lambda t, f=freqs, p=phases, g=gains: (  # type: ignore[misc]
                    window(t, t0, t1) * (np.sin(np.outer(t, f) + p) @ g)
                ),
            )
        )
    return terms


PROFILES = ('none', 'paper', 'pulses', 'steps', 'sine_bursts', 'noise')


def disturbance_params(spec: SimDisturbanceParams | Mapping[str, Any] | None) -> SimDisturbanceParams:
    """The sim's ``disturbance.*`` parameters as their typed group: a resolved one as it is
    (``SimParams.disturbance``), a partial dict without the prefix resolved against the table
    (its defaults, types and ranges; the table is the one place of a default)."""
    if isinstance(spec, SimDisturbanceParams):
        return spec
    from .. import params as P  # the tables import the model: resolved lazily

    return P.resolve('sim', {f'disturbance.{k}': v for k, v in (spec or {}).items()}).disturbance


def make_disturbance(spec: SimDisturbanceParams | Mapping[str, Any] | None, nw: int) -> Profile:
    """Build a profile of nw channels from the sim's ``disturbance.*`` parameters
    (:func:`disturbance_params`): ``profile`` (one of PROFILES), ``scale``, and for the
    parametric profiles ``amplitude`` (per channel), ``t_start``, ``t_end``, ``frequency``
    (rad/s), ``period``, ``duty``, ``seed``, ``bandwidth``.
    """
    d = disturbance_params(spec)
    name, scale, t0, t1 = d.profile, d.scale, d.t_start, d.t_end
    if not np.isfinite(scale):
        raise ValueError('disturbance.scale must be finite')
    if t1 < t0:  # an inverted window is a configuration error whatever the profile
        raise ValueError(
            f'disturbance.t_end = {t1:g} is before disturbance.t_start = {t0:g}: '
            'the disturbance window [t_start, t_end] is inverted'
        )
    if name not in ('none', 'paper') and not t1 > t0 + 2 * EDGE:
        raise ValueError(
            f'disturbance window needs disturbance.t_end > disturbance.t_start + {2 * EDGE}, got [{t0}, {t1}]'
        )
    amp = _arr(d.amplitude, nw, 'amplitude')
    terms: list[Term]
    if name == 'none':
        terms = []
    elif name == 'paper':
        terms = _paper_terms()
    elif name == 'steps':
        terms = [
            (ch, lambda t, a=amp[ch]: a * window(t, t0, t1))  # type: ignore[misc]
            for ch in range(nw)
        ]
    elif name == 'pulses':
        period, duty = d.period, d.duty
        if not (period > 0 and 0 < duty < 1 and duty * period > 2 * EDGE):
            raise ValueError('disturbance pulses need period > 0, 0 < duty < 1, duty*period > 0.2 s')
        starts = np.arange(t0, t1, period)

        def pulses(t: FloatArray, a: float) -> FloatArray | float:
            return a * sum(window(t, s, min(s + duty * period, t1)) for s in starts)

        terms = [
            (ch, lambda t, a=amp[ch] * (-1) ** ch: pulses(t, a))  # type: ignore[misc]
            for ch in range(nw)
        ]
    elif name == 'sine_bursts':
        freq = _arr(d.frequency, nw, 'frequency')
        terms = [
            (
                ch,
                lambda t, a=amp[ch], f=freq[ch]: (  # type: ignore[misc]
                    a * np.sin(f * t) * window(t, t0, t1)
                ),
            )
            for ch in range(nw)
        ]
    elif name == 'noise':
        terms = _noise_terms(nw, amp, t0, t1, d.seed, d.bandwidth)
    else:
        raise ValueError(f"unknown disturbance.profile '{name}' ({', '.join(PROFILES)})")
    return Profile(name, nw, terms, scale)
