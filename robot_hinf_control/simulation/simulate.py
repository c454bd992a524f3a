"""Offline closed-loop simulation, both variants of control-law.md §6.1.

``sampled`` (default, what the nodes do): the law once per period at t_k, u_k and w(t_k)
held over the period, estimates by explicit Euler, plant by RK4 with substeps.
``continuous`` (verification): the law inside every RK4 stage, estimates and the
bookkeeping integrals Iz = int|z|^2, Iw = int|w|^2 in the RK4 state, w varying inside
the step; with it the dissipation identity of §5 holds to integration error.
``continuous`` with ``slack=True`` (the sharper check of §5): the RK4 state also carries the
slack S(t) = int -(right-hand side of (I1)/(I2)) dt (integrand: ``storage.law_slack``), so
R(t) + S(t) = 0 up to integration error; recorded as ``SimResult.slack``.

A run records N + 1 samples k = 0..N (t_N = duration); the command of the last sample is
computed and reported but not applied. The loop itself is one numba kernel per chunk.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from .._types import ArrayLike, FloatArray, IntArray
from ..jit import kernel
from ..motion import planner
from ..control.actuation import ANTI_WINDUP, cap_rate, limit_command, rate_delta
from ..control.kernels import evaluate_law, law_post_step
from ..model.limits import combined_limits, saturate
from ..model.plant import plant_rhs, plant_step
from ..control.storage import law_slack

if TYPE_CHECKING:
    from ..control.laws import Law
    from ..model.plant import SimPlant
    from ..motion.reference import Reference

CHUNK = 20000  # samples per numba call: bounds the memory of precomputed references


@kernel
def _sampled_chunk(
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
def _closed_loop_rhs(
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
def _continuous_chunk(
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
        _closed_loop_rhs(
            model_id, law_id, nx, ns, z, refs[base], ws[base], p, gains, const, limit, thtrue, k1, u
        )
        U[k, :] = u
        if k == n - 1 and last_applied == 0:
            break
        for m in range(substeps):
            i0 = base + 2 * m
            _closed_loop_rhs(
                model_id, law_id, nx, ns, z, refs[i0], ws[i0], p, gains, const, limit, thtrue, k1, u
            )
            for i in range(nz):
                tmp[i] = z[i] + 0.5 * h * k1[i]
            _closed_loop_rhs(
                model_id, law_id, nx, ns, tmp, refs[i0 + 1], ws[i0 + 1], p, gains, const, limit, thtrue, k2, u
            )
            for i in range(nz):
                tmp[i] = z[i] + 0.5 * h * k2[i]
            _closed_loop_rhs(
                model_id, law_id, nx, ns, tmp, refs[i0 + 1], ws[i0 + 1], p, gains, const, limit, thtrue, k3, u
            )
            for i in range(nz):
                tmp[i] = z[i] + h * k3[i]
            _closed_loop_rhs(
                model_id, law_id, nx, ns, tmp, refs[i0 + 2], ws[i0 + 2], p, gains, const, limit, thtrue, k4, u
            )
            for i in range(nz):
                z[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(nth):
            th[i] = z[nx + i]
        law_post_step(law_id, th, gains, const)
        for i in range(nth):
            z[nx + i] = th[i]


@dataclass
class SimResult:
    """Sampled series of one run; row k is the sample at t_ns[k]."""

    t_ns: IntArray
    x: FloatArray  # (N+1, nx) plant state
    u: FloatArray  # (N+1, 2) command computed at t_k (applied over [t_k, t_k+1))
    thhat: FloatArray  # (N+1, n_est) estimates that produced u_k
    ref: FloatArray  # (N+1, 5, 2)
    w: FloatArray  # (N+1, nw) disturbance at t_k
    variant: str
    iz: FloatArray | None = None  # continuous variant: int_0^t |z|^2 (RK4 state)
    iw: FloatArray | None = None
    slack: FloatArray | None = None  # continuous variant with slack=True: S(t) of §5 (RK4 state)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def t(self) -> FloatArray:
        return np.asarray(self.t_ns * 1e-9, dtype=np.float64)

    @property
    def e1(self) -> FloatArray:
        n = self.ref.shape[2]
        return self.x[:, 0:n] - self.ref[:, 0, :]

    @property
    def e2(self) -> FloatArray:
        n = self.ref.shape[2]
        return self.x[:, n : 2 * n] - self.ref[:, 1, :]


def sample_times_ns(duration: float, period_ns: int) -> IntArray:
    n = int(round(duration * 1e9 / period_ns))
    return np.arange(n + 1, dtype=np.int64) * period_ns


def run_reference(law: Law, x0: ArrayLike, reference: Reference | None = None) -> Reference:
    """The reference a run tracks: ``reference`` if given (a reference.Reference, e.g. with
    trajectories spliced in), else what the controller plans at activation for an arm
    starting at x0 (planner.initial_reference at t = 0: the profile itself when the arm starts
    on it, §0.4; an arm moving at x0 is braked first, R3)."""
    if reference is not None:
        return reference
    n = len(law.joint_names)
    x0 = np.asarray(x0, dtype=float)
    v0 = x0[n : 2 * n] if x0.size >= 2 * n else None
    return planner.initial_reference(law, 0.0, x0[:n], v0)[0]


def _controller_limits(plant: SimPlant, law: Law) -> tuple[FloatArray, FloatArray, float, int, FloatArray]:
    """(law limit, plant limit, max change per period, freeze flag, previous-command buffer)."""
    delta = rate_delta(law.params, plant.dt)
    n = len(law.joint_names)
    return (
        np.asarray(law.effort_limit, dtype=float),
        np.asarray(plant.effort_limit, dtype=float),
        delta,
        ANTI_WINDUP[law.params.get('anti_windup', 'freeze')],
        np.full(n, np.nan) if delta > 0 else np.zeros(0),
    )


def simulate(
    plant: SimPlant,
    law: Law,
    duration: float,
    variant: str = 'sampled',
    x0: ArrayLike | None = None,
    thhat0: ArrayLike | None = None,
    slack: bool = False,
    reference: Reference | None = None,
) -> SimResult:
    """Run the closed loop of ``plant`` (plant.Plant) and ``law`` (laws.Law) offline.

    ``slack=True`` (continuous variant only, verification): integrate the slack S of §5 in
    the RK4 state and return it as ``SimResult.slack`` (zero for laws without an identity).
    ``reference``: what the law tracks (default :func:`run_reference`).
    """
    if variant not in ('sampled', 'continuous'):
        raise ValueError(f"variant must be 'sampled' or 'continuous', got {variant!r}")
    if plant.model_id < 0 or law.law_id < 0:
        if variant != 'sampled':
            raise ValueError(
                'model urdf runs the sampled variant only (Pinocchio is called '
                'from Python, not inside the compiled RK4 loop)'
            )
        return simulate_stepwise(plant, law, duration, x0, thhat0, reference)
    if slack and variant != 'continuous':
        raise ValueError(
            "slack=True needs the continuous variant (the identity of §5 holds only in continuous time)"
        )
    t_ns = sample_times_ns(duration, plant.period_ns)
    n = t_ns.size
    dt = plant.dt
    x = (plant.initial_state() if x0 is None else np.array(x0, dtype=float)).copy()
    th = (law.thhat0 if thhat0 is None else np.asarray(thhat0, dtype=float)).copy()
    track = run_reference(law, x, reference)
    guard_ns = -1  # a first plan adapts freely (planner.guard_until_ns)
    cap = planner.guard_rate(law)
    law_limit, plant_limit, max_delta, freeze, u_prev = _controller_limits(plant, law)
    recap = float(law.params.get('recapture_error', 0.0)) if variant == 'sampled' else 0.0
    recaptures: list[float] = []
    X = np.empty((n, plant.nx))
    U = np.empty((n, 2))
    TH = np.empty((n, th.size))
    t = t_ns * 1e-9
    ref_all = np.empty((n, 5, 2))
    w_all = np.empty((n, plant.nw))
    iz = iw = sl = None
    ns = 1 if slack else 0
    # controller and sim may both saturate (0 = none): the tighter limit acts
    limit = combined_limits(plant.effort_limit, law.effort_limit)
    if variant == 'continuous':
        iz = np.empty(n)
        iw = np.empty(n)
        z = np.concatenate([x, th, [0.0, 0.0], [0.0] * ns])
        sl = np.empty(n) if ns else np.empty(0)
        thtrue = plant.true_for(law.labels) if ns else np.empty(0)
    for start in range(0, n, CHUNK):
        stop = min(start + CHUNK, n)
        last = 1 if stop < n else 0
        ts = t[start:stop]
        ref_all[start:stop] = track.eval_many(ts)
        w_all[start:stop] = plant.disturbance.eval_many(ts)
        if variant == 'sampled':
            k = start
            while k < stop:
                guard = int(np.count_nonzero(t_ns[k:stop] < guard_ns))
                done = _sampled_chunk(
                    plant.model_id,
                    law.law_id,
                    x,
                    th,
                    plant.p,
                    law.gains,
                    law.const,
                    ref_all[k:stop],
                    w_all[k:stop],
                    dt,
                    plant.substeps,
                    law_limit,
                    plant_limit,
                    max_delta,
                    freeze,
                    u_prev,
                    recap,
                    guard,
                    cap,
                    X[k:stop],
                    U[k:stop],
                    TH[k:stop],
                    last,
                )
                k += done
                if k < stop:
                    # a link error beyond recapture_error: re-plan from where the arm is
                    # (as the node does at that state), then go on from sample k
                    T = planner.recapture(law, track, t[k], x[:2], force=True)
                    guard_ns = planner.guard_until_ns(law, t_ns[k], T)
                    recaptures.append(float(t[k]))
                    ref_all[k:stop] = track.eval_many(t[k:stop])
        else:
            assert iz is not None and iw is not None and sl is not None  # set above
            s = plant.substeps
            m = stop - start
            # half-substep grid from t_start to t_{stop-1} + dt (one extra period when last)
            fine = t[start] + np.arange(2 * s * m + 1) * (dt / (2 * s))
            refs = track.eval_many(fine)
            ws = plant.disturbance.eval_many(fine)
            _continuous_chunk(
                plant.model_id,
                law.law_id,
                plant.nx,
                ns,
                z,
                plant.p,
                law.gains,
                law.const,
                thtrue,
                refs,
                ws,
                dt,
                s,
                limit,
                X[start:stop],
                U[start:stop],
                TH[start:stop],
                iz[start:stop],
                iw[start:stop],
                sl[start:stop] if ns else sl,
                last,
            )
    res = SimResult(
        t_ns=t_ns,
        x=X,
        u=U,
        thhat=TH,
        ref=ref_all,
        w=w_all,
        variant=variant,
        iz=iz,
        iw=iw,
        slack=sl if ns else None,
    )
    if recaptures:
        res.extra['recaptures'] = recaptures
    return _cut_at_divergence(
        res,
        float(plant.params.get('runaway_velocity', 0.0)),
        float(plant.params.get('runaway_position', 0.0)),
    )


def _cut_at_divergence(res: SimResult, max_velocity: float = 0.0, max_position: float = 0.0) -> SimResult:
    """An unstable loop (e.g. the rigid law on the elastic arm) overflows to inf/NaN or, with
    the actuators saturated, runs away: keep the samples before the first non-finite one or the
    first with a joint faster than ``max_velocity`` (the sim node's ``runaway_velocity`` rule,
    plant.Plant.runaway) and say when it happened in ``extra``."""
    finite = (
        np.isfinite(res.x).all(axis=1) & np.isfinite(res.u).all(axis=1) & np.isfinite(res.thhat).all(axis=1)
    )
    if max_velocity > 0:
        nb = res.x.shape[1] // 4
        vel = np.concatenate([res.x[:, 4 * b + 2 : 4 * b + 4] for b in range(nb)], axis=1)
        with np.errstate(invalid='ignore'):
            finite &= ~(np.abs(vel) > max_velocity).any(axis=1)
    if max_position > 0:
        nb = res.x.shape[1] // 4
        pos = np.concatenate([res.x[:, 4 * b : 4 * b + 2] for b in range(nb)], axis=1)
        with np.errstate(invalid='ignore'):
            finite &= ~(np.abs(pos) > max_position).any(axis=1)
    if finite.all():
        return res
    k = int(np.argmin(finite))
    res.extra['diverged_at'] = float(res.t[k])
    for name in ('t_ns', 'x', 'u', 'thhat', 'ref', 'w', 'iz', 'iw', 'slack'):
        arr = getattr(res, name)
        if arr is not None:
            setattr(res, name, arr[: max(k, 1)])
    return res


def simulate_stepwise(
    plant: SimPlant,
    law: Law,
    duration: float,
    x0: ArrayLike | None = None,
    thhat0: ArrayLike | None = None,
    reference: Reference | None = None,
    stall: tuple[float, float] | None = None,
    delay: int = 0,
    w_of: Callable[[int, FloatArray, FloatArray], ArrayLike] | None = None,
) -> SimResult:
    """The sampled variant as a Python loop over ``law.evaluate`` and ``plant.step``: what the
    nodes do, for any plant and law (a URDF arm, §7, or a closed-form law on a URDF plant).

    Same order of operations as the compiled loop: sample, evaluate, saturate (the tighter of
    both limits), integrate the plant, Euler step of the estimates, post_step. The run stops
    at the first sample the sim's runaway rule rejects (``extra['diverged_at']``).

    ``stall`` = (t0, length) [s]: the controller stops answering for ``length`` seconds from
    t0 (attack 1 of docs/robustness.md, offline): the sim holds the last command for its
    ``command_timeout``, then applies zero effort; at the first sample after, the controller
    recaptures from the measured position and velocity, as the node does after a gap longer
    than ``recapture_gap`` (§0.4 R3); its time is in ``extra['recaptures']``.

    ``delay`` [periods]: the command computed at t_k is applied over [t_{k+delay},
    t_{k+delay+1}), zero effort before the first one arrives (what a realtime graph adds).
    ``w_of(k, x, ref_k)``: the disturbance at sample k as a function of the state, instead of
    the sim's profile (a state feedback such as the worst case w* of (I1)).
    """
    t_ns = sample_times_ns(duration, plant.period_ns)
    n = t_ns.size
    dt = plant.dt
    t = t_ns * 1e-9
    x = (plant.initial_state() if x0 is None else np.array(x0, dtype=float)).copy()
    th = (law.thhat0 if thhat0 is None else np.asarray(thhat0, dtype=float)).copy()
    nu = len(law.joint_names)
    X = np.empty((n, plant.nx))
    U = np.empty((n, nu))
    TH = np.empty((n, th.size))
    track = run_reference(law, x, reference)
    guard_ns = -1  # a first plan adapts freely (planner.guard_until_ns)
    cap = planner.guard_rate(law)
    ref_all = track.eval_many(t)
    w_all = plant.disturbance.eval_many(t)
    law_limit, plant_limit, max_delta, freeze, u_prev = _controller_limits(plant, law)
    recap = float(law.params.get('recapture_error', 0.0))
    recaptures: list[float] = []
    vmax = float(plant.params.get('runaway_velocity', 0.0))
    pmax = float(plant.params.get('runaway_position', 0.0))
    stop = n
    diverged = None
    s0_ns = s1_ns = hold_ns = None
    if stall is not None:
        s0_ns = int(round(float(stall[0]) * 1e9))
        s1_ns = s0_ns + int(round(float(stall[1]) * 1e9))
        hold_ns = s0_ns + int(round(float(plant.params.get('command_timeout', 0.1)) * 1e9))
    u = np.zeros(nu)
    queue = [np.zeros(nu)] * delay
    stalled = False
    for k in range(n):
        X[k] = x
        TH[k] = th
        if plant.runaway(x, vmax, pmax) is not None:
            stop, diverged = max(k, 1), float(t[k])
            break
        if w_of is not None:
            w_all[k] = w_of(k, x, ref_all[k])
        if s0_ns is not None and s0_ns <= t_ns[k] < s1_ns:
            # the controller is stalled: the sim's command_timeout rule, no law evaluated
            stalled = True
            if t_ns[k] >= hold_ns:
                u = np.zeros(nu)
            U[k] = u
            if k < n - 1:
                plant.step(x, u, w_all[k])
            continue
        if stalled:
            stalled = False
            T = planner.recapture(law, track, t[k], x[:nu], v=x[nu : 2 * nu].copy())
            guard_ns = planner.guard_until_ns(law, t_ns[k], T)
            recaptures.append(float(t[k]))
            ref_all[k:] = track.eval_many(t[k:])
        if recap > 0.0 and np.any(np.abs(x[:nu] - ref_all[k, 0]) > recap):
            T = planner.recapture(law, track, t[k], x[:nu], force=True)
            guard_ns = planner.guard_until_ns(law, t_ns[k], T)
            recaptures.append(float(t[k]))
            ref_all[k:] = track.eval_many(t[k:])
        u, thdot = law.evaluate(x, ref_all[k], th)
        changed = limit_command(u, law_limit, u_prev, max_delta)
        if u_prev.size:
            u_prev[:] = u
        saturate(u, plant_limit)
        U[k] = u
        if k == n - 1:
            break
        if delay:
            queue.append(u.copy())
            plant.step(x, queue.pop(0), w_all[k])
        else:
            plant.step(x, u, w_all[k])
        if not (freeze == 1 and changed > 0):
            if t_ns[k] < guard_ns:
                thdot = np.array(thdot, dtype=float)
                cap_rate(thdot, cap)
            th += dt * thdot
        law.post_step(th)
    res = SimResult(
        t_ns=t_ns[:stop],
        x=X[:stop],
        u=U[:stop],
        thhat=TH[:stop],
        ref=ref_all[:stop],
        w=w_all[:stop],
        variant='sampled',
    )
    if diverged is not None:
        res.extra['diverged_at'] = diverged
    if recaptures:
        res.extra['recaptures'] = recaptures
    return res
