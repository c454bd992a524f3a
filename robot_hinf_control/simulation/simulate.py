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
computed and reported but not applied. The loop itself is one numba kernel per chunk (``loops``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Iterator

import numpy as np

from .._types import ArrayLike, FloatArray, IntArray
from ..motion import planner
from ..control.actuation import ANTI_WINDUP, cap_rate, limit_command, rate_delta
from ..model.limits import combined_limits, saturate
from .loops import continuous_chunk, sampled_chunk

if TYPE_CHECKING:
    from ..control.laws import Law
    from ..model.plant import SimPlant
    from ..motion.reference import Reference

CHUNK = 20000  # samples per numba call: bounds the memory of precomputed references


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
    x = (plant.initial_state() if x0 is None else np.array(x0, dtype=float)).copy()
    th = (law.thhat0 if thhat0 is None else np.asarray(thhat0, dtype=float)).copy()
    track = run_reference(law, x, reference)
    X = np.empty((n, plant.nx))
    U = np.empty((n, 2))
    TH = np.empty((n, th.size))
    ref_all = np.empty((n, 5, 2))
    w_all = np.empty((n, plant.nw))
    out = (X, U, TH, ref_all, w_all)
    iz = iw = sl = None
    recaptures: list[float] = []
    if variant == 'sampled':
        recaptures = _run_sampled(plant, law, t_ns, x, th, track, out)
    else:
        iz, iw, sl = _run_continuous(plant, law, t_ns, x, th, track, out, slack)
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
        slack=sl,
    )
    if recaptures:
        res.extra['recaptures'] = recaptures
    return _cut_at_divergence(
        res,
        float(plant.params.get('runaway_velocity', 0.0)),
        float(plant.params.get('runaway_position', 0.0)),
    )


def _chunks(
    t: np.ndarray, track: Reference, plant: SimPlant, ref_all: FloatArray, w_all: FloatArray
) -> Iterator[tuple[int, int, int]]:
    """(start, stop, last) of each CHUNK of samples (last = 1 unless it ends the run), its
    references and disturbances filled in before it is yielded."""
    n = t.size
    for start in range(0, n, CHUNK):
        stop = min(start + CHUNK, n)
        ref_all[start:stop] = track.eval_many(t[start:stop])
        w_all[start:stop] = plant.disturbance.eval_many(t[start:stop])
        yield start, stop, 1 if stop < n else 0


# the arrays a run fills row by row: X, U, TH, ref, w
_Series = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]


def _run_sampled(
    plant: SimPlant,
    law: Law,
    t_ns: IntArray,
    x: FloatArray,
    th: FloatArray,
    track: Reference,
    out: _Series,
) -> list[float]:
    """The compiled sampled loop over ``t_ns``, CHUNK samples at a time, into ``out`` =
    (X, U, TH, ref, w); ``x`` and ``th`` advance in place. A link error beyond
    ``recapture_error`` stops a chunk: the reference is re-planned from where the arm is (as
    the node does at that state) and the chunk goes on from that sample. Returns the
    recapture times [s]."""
    X, U, TH, ref_all, w_all = out
    t = t_ns * 1e-9
    guard_ns = -1  # a first plan adapts freely (planner.guard_until_ns)
    cap = planner.guard_rate(law)
    law_limit, plant_limit, max_delta, freeze, u_prev = _controller_limits(plant, law)
    recap = float(law.params.get('recapture_error', 0.0))
    recaptures: list[float] = []
    for start, stop, last in _chunks(t, track, plant, ref_all, w_all):
        k = start
        while k < stop:
            guard = int(np.count_nonzero(t_ns[k:stop] < guard_ns))
            done = sampled_chunk(
                plant.model_id,
                law.law_id,
                x,
                th,
                plant.p,
                law.gains,
                law.const,
                ref_all[k:stop],
                w_all[k:stop],
                plant.dt,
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
                T = planner.recapture(law, track, t[k], x[:2], force=True)
                guard_ns = planner.guard_until_ns(law, t_ns[k], T)
                recaptures.append(float(t[k]))
                ref_all[k:stop] = track.eval_many(t[k:stop])
    return recaptures


def _run_continuous(
    plant: SimPlant,
    law: Law,
    t_ns: IntArray,
    x: FloatArray,
    th: FloatArray,
    track: Reference,
    out: _Series,
    slack: bool,
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """The compiled continuous loop (RK4 on the half-substep grid, §5) over ``t_ns`` into
    ``out`` = (X, U, TH, ref, w). Returns (int |z|^2, int |w|^2, the slack S or None)."""
    X, U, TH, ref_all, w_all = out
    n = t_ns.size
    t = t_ns * 1e-9
    dt, s = plant.dt, plant.substeps
    ns = 1 if slack else 0
    # controller and sim may both saturate (0 = none): the tighter limit acts
    limit = combined_limits(plant.effort_limit, law.effort_limit)
    iz = np.empty(n)
    iw = np.empty(n)
    z = np.concatenate([x, th, [0.0, 0.0], [0.0] * ns])
    sl = np.empty(n) if ns else np.empty(0)
    thtrue = plant.true_for(law.labels) if ns else np.empty(0)
    for start, stop, last in _chunks(t, track, plant, ref_all, w_all):
        m = stop - start
        # half-substep grid from t_start to t_{stop-1} + dt (one extra period when last)
        fine = t[start] + np.arange(2 * s * m + 1) * (dt / (2 * s))
        continuous_chunk(
            plant.model_id,
            law.law_id,
            plant.nx,
            ns,
            z,
            plant.p,
            law.gains,
            law.const,
            thtrue,
            track.eval_many(fine),
            plant.disturbance.eval_many(fine),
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
    return iz, iw, (sl if ns else None)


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
