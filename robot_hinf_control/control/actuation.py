"""From the law's torque to the command a controller publishes (control-law.md §1.6).

Two limits on the controller's side, in this order: the effort limit (clip to +-limit per
joint) and the optional effort-rate limit (at most ``max_delta`` change per period). While
either changed the command, the applied torque is not the law's and the identity (I1) does
not hold; ``anti_windup`` = freeze then skips that period's estimate update, so the
estimates never integrate the rate of a law that is not acting (§1.6). The controller node and
the offline loops (simulation/simulate.py) call the same kernel.
"""

from __future__ import annotations

import numpy as np

from .._types import FloatArray, Params
from ..jit import kernel
from ..model.limits import saturate

ANTI_WINDUP = {'none': 0, 'freeze': 1}


@kernel
def limit_command(u: FloatArray, limit: FloatArray, u_prev: FloatArray, max_delta: float) -> int:
    """Clip u to +-limit (limit[i] = 0: joint i unlimited), then, when ``max_delta`` > 0 and
    ``u_prev`` holds the last command, to u_prev +- max_delta; in place. Returns the number of
    entries the two limits changed (0: u is the law's torque)."""
    n = saturate(u, limit)
    if max_delta > 0.0 and u_prev.size == u.size:
        for i in range(u.size):
            lo = u_prev[i] - max_delta
            hi = u_prev[i] + max_delta
            if u[i] > hi:
                u[i] = hi
                n += 1
            elif u[i] < lo:
                u[i] = lo
                n += 1
    return n


@kernel
def cap_rate(rate: FloatArray, cap: float) -> int:
    """Scale the estimates' update ``rate`` in place so that |rate| <= cap (a recapture's
    window, control-law.md §0.4 (RL); cap 0 = freeze). Returns 1 when it was scaled."""
    nrm = 0.0
    for i in range(rate.size):
        nrm += rate[i] * rate[i]
    nrm = np.sqrt(nrm)
    if nrm <= cap:
        return 0
    s = cap / nrm
    for i in range(rate.size):
        rate[i] *= s
    return 1


def rate_delta(params: Params, period_s: float) -> float:
    """The largest command change per period from ``effort_rate_limit`` [N m/s] (0 = none)."""
    r = float(params.get('effort_rate_limit', 0.0) or 0.0)
    return r * float(period_s) if r > 0 else 0.0
