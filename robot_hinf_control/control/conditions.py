"""Gain conditions shared by Theorem 1 and Theorem 2 (control-law.md §1.3, §2.8).

Both theorems build on the same sliding variable r = e2 + alpha2 e1 and storage weight
beta1, so both require gamma > 0, beta1 > 2, mu1 = alpha2 beta1 - alpha2^2 - 1 > 0 and
alpha3 > 0; each law adds its own conditions on top.
"""
import math


class GainError(ValueError):
    """A gain breaks a condition of the law; the message names the condition."""


def alpha2_interval(beta1):
    """The open interval of alpha2 for which mu1 = alpha2 beta1 - alpha2^2 - 1 > 0 (§1.3)."""
    if beta1 <= 2.0:
        return None
    d = math.sqrt(beta1 * beta1 - 4.0)
    return (beta1 - d) / 2.0, (beta1 + d) / 2.0


def check_sliding_gains(gamma, beta1, alpha2, alpha3):
    """Raise GainError naming the first violated condition of §1.3; returns mu1."""
    if not gamma > 0.0:
        raise GainError(f'condition gamma > 0 violated: gamma = {gamma}')
    if not beta1 > 2.0:
        raise GainError(f'condition beta1 > 2 violated: beta1 = {beta1}')
    mu1 = alpha2 * beta1 - alpha2 ** 2 - 1.0
    if not mu1 > 0.0:
        lo, hi = alpha2_interval(beta1)
        raise GainError(f'condition mu1 = alpha2 beta1 - alpha2^2 - 1 > 0 violated: mu1 = {mu1:.6g} '
                        f'(alpha2 = {alpha2} must lie in ({lo:.6g}, {hi:.6g}) for beta1 = {beta1})')
    if not alpha3 > 0.0:
        raise GainError(f'condition alpha3 > 0 violated: alpha3 = {alpha3}')
    return mu1
