"""The effort limits of an arm (§1.6): per-joint limits from a parameter value, a URDF arm's
own ``<limit effort>``, the tighter of two limits, and the clip to them. Both the plant (its
actuators) and the laws (the controller's limit) read them from here."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .. import params as P
from .._types import ArrayLike, FloatArray
from ..jit import kernel


@kernel
def saturate(u: FloatArray, limits: FloatArray) -> int:
    """Clip u[i] to +-limits[i] in place (limits[i] = 0: joint i unlimited); returns the
    number of entries clipped."""
    n = 0
    for i in range(u.size):
        lim = limits[i]
        if lim > 0.0:
            if u[i] > lim:
                u[i] = lim
                n += 1
            elif u[i] < -lim:
                u[i] = -lim
                n += 1
    return n


def effort_limits(value: ArrayLike, n: int = 2, name: str = 'effort_limit') -> FloatArray:
    """Per-joint limits (float64, shape (n,)) from one value for every joint or one per joint."""
    a = np.atleast_1d(np.asarray(value, dtype=float)).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, n)
    if a.size != n or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f'{name} needs 1 or {n} non-negative values, got {np.asarray(value).tolist()}')
    return a


def urdf_effort_limits(
    value: Sequence[float] | np.ndarray, urdf_limits: ArrayLike, cap: bool = False
) -> FloatArray:
    """Per-joint limits of a URDF arm from an ``effort_limit`` value (§7.4): the table's
    two-link default means the URDF's own ``<limit effort>``; ``cap`` (actuators): any other
    value is capped by them too."""
    urdf_limits = np.asarray(urdf_limits, dtype=float)
    if list(value) == list(P.EFFORT_LIMIT):
        return urdf_limits.copy()
    lim = effort_limits(value, urdf_limits.size)
    return combined_limits(lim, urdf_limits) if cap else lim


def combined_limits(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Both sides saturate (controller and actuator): the tighter positive limit acts."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.where((a > 0) & (b > 0), np.minimum(a, b), np.maximum(a, b))
