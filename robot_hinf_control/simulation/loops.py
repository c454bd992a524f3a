"""The compiled closed loops of ``simulate`` (numba kernels, cached): one call runs a chunk
of samples of one variant of control-law.md §6.1 on the flat parameter arrays of a plant
and a law (their ``model_id`` / ``law_id`` select the dynamics and the law inside).

``sampled_chunk``: law at t_k, command held over the period, plant RK4 with substeps,
estimates by explicit Euler, the controller's limits and the recapture check as the node
applies them. ``continuous_chunk``: the law inside every RK4 stage (``closed_loop_rhs``),
with the integrals of |z|^2, |w|^2 and, on request, the slack of §5 in the state.
"""

from __future__ import annotations

import numpy as np

from .._types import FloatArray
from ..control.actuation import cap_rate, limit_command
from ..control.kernels import evaluate_law, law_post_step
from ..control.storage import law_slack
from ..jit import kernel
from ..model.limits import saturate
from ..model.plant import plant_rhs, plant_step


@kernel
def sampled_chunk(
    model_id: int,
    law_id: int,
    x: FloatArray,
    th: FloatArray,
    p: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    refs: FloatArray,
    ws: FloatArray,
    dt: float,
    substeps: int,
    law_limit: FloatArray,
    plant_limit: FloatArray,
    max_delta: float,
    freeze: int,
    u_prev: FloatArray,
    recap: float,
    guard: int,
    guard_cap: float,
    X: FloatArray,
    U: FloatArray,
    TH: FloatArray,
    last_applied: int,
) -> int:
    """The controller's limits and anti-windup (actuation.limit_command, §1.6), then the
    plant's own effort limit; ``u_prev`` carries the last command across chunks. Returns the
    sample count done: fewer than the chunk's when a link error beyond ``recap`` (> 0) asks
    for a recapture at that sample (the caller re-plans the reference and resumes there).
    The first ``guard`` samples lie in a recapture's transfer: the update's speed is capped
    at ``guard_cap`` (planner.guard_rate, recapture_adaptation, §0.4 R3)."""
    n = refs.shape[0]
    u = np.empty(2)
    thdot = np.zeros(th.size)
    for k in range(n):
        X[k, :] = x
        TH[k, :] = th
        if recap > 0.0:
            for j in range(2):
                if abs(x[j] - refs[k, 0, j]) > recap:
                    return k
        evaluate_law(law_id, x, refs[k], th, gains, const, u, thdot)
        changed = limit_command(u, law_limit, u_prev, max_delta)
        if u_prev.size == u.size:
            for i in range(u.size):
                u_prev[i] = u[i]
        saturate(u, plant_limit)
        U[k, :] = u
        if k == n - 1 and last_applied == 0:
            break
        plant_step(model_id, x, u, ws[k], p, dt, substeps)
        if not (freeze == 1 and changed > 0):
            if k < guard:
                cap_rate(thdot, guard_cap)
            for i in range(th.size):
                th[i] += dt * thdot[i]
        law_post_step(law_id, th, gains, const)
    return n


@kernel
def closed_loop_rhs(
    model_id: int,
    law_id: int,
    nx: int,
    ns: int,
    z: FloatArray,
    ref: FloatArray,
    w: FloatArray,
    p: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    limit: FloatArray,
    thtrue: FloatArray,
    dz: FloatArray,
    u: FloatArray,
) -> None:
    """d/dt of (x, thhat, Iz, Iw[, S]) with the law evaluated at this stage; ns = 1 appends the
    slack integrand of storage.law_slack (verification mode), ns = 0 leaves it out."""
    nth = z.size - nx - 2 - ns
    x = z[0:nx]
    th = z[nx : nx + nth]
    thdot = np.zeros(nth)
    evaluate_law(law_id, x, ref, th, gains, const, u, thdot)
    saturate(u, limit)
    dx = np.empty(nx)
    plant_rhs(model_id, x, u, w, p, dx)
    for i in range(nx):
        dz[i] = dx[i]
    for i in range(nth):
        dz[nx + i] = thdot[i]
    e = 0.0
    for j in range(2):
        e += (x[j] - ref[0, j]) ** 2 + (x[2 + j] - ref[1, j]) ** 2
    dz[nx + nth] = e
    ww = 0.0
    for i in range(w.size):
        ww += w[i] * w[i]
    dz[nx + nth + 1] = ww
    if ns:
        dz[nx + nth + 2] = law_slack(law_id, x, ref, th, thdot, w, gains, const, p, thtrue)


@kernel
def continuous_chunk(
    model_id: int,
    law_id: int,
    nx: int,
    ns: int,
    z: FloatArray,
    p: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    thtrue: FloatArray,
    refs: FloatArray,
    ws: FloatArray,
    dt: float,
    substeps: int,
    limit: FloatArray,
    X: FloatArray,
    U: FloatArray,
    TH: FloatArray,
    IZ: FloatArray,
    IW: FloatArray,
    SL: FloatArray,
    last_applied: int,
) -> None:
    """refs/ws on the half-substep grid: index 2*substeps*k + m is t_k + m h/2.

    z = (x, thhat, Iz, Iw) or, with ns = 1, (x, thhat, Iz, Iw, S) recorded into SL."""
    n = X.shape[0]
    nz = z.size
    nth = nz - nx - 2 - ns
    h = dt / substeps
    k1 = np.empty(nz)
    k2 = np.empty(nz)
    k3 = np.empty(nz)
    k4 = np.empty(nz)
    tmp = np.empty(nz)
    u = np.empty(2)
    th = np.empty(nth)
    for k in range(n):
        X[k, :] = z[0:nx]
        TH[k, :] = z[nx : nx + nth]
        IZ[k] = z[nx + nth]
        IW[k] = z[nx + nth + 1]
        if ns:
            SL[k] = z[nx + nth + 2]
        base = 2 * substeps * k
        closed_loop_rhs(
            model_id, law_id, nx, ns, z, refs[base], ws[base], p, gains, const, limit, thtrue, k1, u
        )
        U[k, :] = u
        if k == n - 1 and last_applied == 0:
            break
        for m in range(substeps):
            i0 = base + 2 * m
            closed_loop_rhs(
                model_id, law_id, nx, ns, z, refs[i0], ws[i0], p, gains, const, limit, thtrue, k1, u
            )
            for i in range(nz):
                tmp[i] = z[i] + 0.5 * h * k1[i]
            closed_loop_rhs(
                model_id, law_id, nx, ns, tmp, refs[i0 + 1], ws[i0 + 1], p, gains, const, limit, thtrue, k2, u
            )
            for i in range(nz):
                tmp[i] = z[i] + 0.5 * h * k2[i]
            closed_loop_rhs(
                model_id, law_id, nx, ns, tmp, refs[i0 + 1], ws[i0 + 1], p, gains, const, limit, thtrue, k3, u
            )
            for i in range(nz):
                tmp[i] = z[i] + h * k3[i]
            closed_loop_rhs(
                model_id, law_id, nx, ns, tmp, refs[i0 + 2], ws[i0 + 2], p, gains, const, limit, thtrue, k4, u
            )
            for i in range(nz):
                z[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(nth):
            th[i] = z[nx + i]
        law_post_step(law_id, th, gains, const)
        for i in range(nth):
            z[nx + i] = th[i]
