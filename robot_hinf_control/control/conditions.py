"""Gain conditions shared by Theorem 1 and Theorem 2 (control-law.md §1.3, §2.8).

Both theorems build on the same sliding variable r = e2 + alpha2 e1 and storage weight
beta1, so both require gamma > 0, beta1 > 2, mu1 = alpha2 beta1 - alpha2^2 - 1 > 0 and
alpha3 > 0; each law adds its own conditions on top.
"""

from __future__ import annotations

import math

import numpy as np

from .._types import ArrayLike, FloatArray


class GainError(ValueError):
    """A gain breaks a condition of the law; the message names the condition."""


def alpha2_interval(beta1: float) -> tuple[float, float] | None:
    """The open interval of alpha2 for which mu1 = alpha2 beta1 - alpha2^2 - 1 > 0 (§1.3)."""
    if beta1 <= 2.0:
        return None
    d = math.sqrt(beta1 * beta1 - 4.0)
    return (beta1 - d) / 2.0, (beta1 + d) / 2.0


def check_sliding_gains(gamma: float, beta1: float, alpha2: float, alpha3: float) -> float:
    """Raise GainError naming the first violated condition of §1.3; returns mu1."""
    if not gamma > 0.0:
        raise GainError(f'condition gamma > 0 violated: gamma = {gamma}')
    if not beta1 > 2.0:
        raise GainError(f'condition beta1 > 2 violated: beta1 = {beta1}')
    mu1 = alpha2 * beta1 - alpha2**2 - 1.0
    if not mu1 > 0.0:
        interval = alpha2_interval(beta1)
        assert interval is not None  # beta1 > 2 here
        lo, hi = interval
        raise GainError(
            f'condition mu1 = alpha2 beta1 - alpha2^2 - 1 > 0 violated: mu1 = {mu1:.6g} '
            f'(alpha2 = {alpha2} must lie in ({lo:.6g}, {hi:.6g}) for beta1 = {beta1})'
        )
    if not alpha3 > 0.0:
        raise GainError(f'condition alpha3 > 0 violated: alpha3 = {alpha3}')
    return mu1


def check_theorem1_gains(
    gamma: float, beta1: float, alpha2: float, alpha3: float, adaptation_gain: ArrayLike | None = None
) -> float:
    """Raise GainError naming the first violated condition of §1.3 (and Gamma > 0); returns mu1."""
    mu1 = check_sliding_gains(gamma, beta1, alpha2, alpha3)
    if adaptation_gain is not None:
        g = np.asarray(adaptation_gain, dtype=float)
        if g.size not in (1, 5):
            raise GainError(f'adaptation_gain needs 1 or 5 values (Gamma = diag), got {g.size}')
        if not np.all(g > 0.0):
            raise GainError(f'condition Gamma > 0 violated: adaptation_gain = {g.tolist()}')
    return mu1


# alpha3 per joint (a URDF arm, §7.3) gives per-joint gains
def linear_pd_gains(
    gamma: float, beta1: float, alpha2: float, alpha3: float | FloatArray
) -> tuple[float | FloatArray, float | FloatArray]:
    """The linear part of the H-inf law as PD gains (§1.5): Kd = 1/(4g^2) + alpha3 + 1,
    Kp = alpha2 (1/(4g^2) + alpha3) + beta1 - alpha2."""
    k_w = 1.0 / (4.0 * gamma**2)
    return alpha2 * (k_w + alpha3) + beta1 - alpha2, k_w + alpha3 + 1.0


def check_pd_gains(kp: FloatArray, kd: FloatArray) -> None:
    """Raise GainError unless every kp > 0 and kd > 0 (the PD baselines, either arm)."""
    if not np.all(kp > 0):
        raise GainError(f'condition kp > 0 violated: kp = {kp.tolist()}')
    if not np.all(kd > 0):
        raise GainError(f'condition kd > 0 violated: kd = {kd.tolist()}')
