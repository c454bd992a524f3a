"""What needs the true plant: the dissipation residual R(t) of control-law.md §5 (restarted at
every gain change and estimate reset), the model torque error e_tau = Y (thhat - theta) and the
physical consistency of the estimates of a URDF arm (§7.6).
"""

from __future__ import annotations


from typing import TYPE_CHECKING

import numpy as np

from .._types import FloatArray
from .run import Run, known_params, law_label

if TYPE_CHECKING:
    from ..control.laws import Law


def _true_plant_vector(run, law=None):
    """The true plant vector storage.storage_series expects: rigid (a1..a5), elastic
    (a, k, J), or for a URDF law its true standard parameters in ``law.model_labels`` order
    (matched by label to /sim/true_parameters). None when a label has no true value."""
    if getattr(law, 'urdf', False):
        labs = law.model_labels
    else:
        labs = ('a1', 'a2', 'a3', 'a4', 'a5') + (('k1', 'k2', 'J1', 'J2') if run.elastic else ())
    true = run.true or {}
    if getattr(law, 'urdf', False) and true:
        # a sim without friction or armature publishes no such labels (control-law.md §7.8)
        true = {lab: 0.0 for lab in labs if lab.endswith(('.viscous', '.coulomb', '.armature'))} | true
    if not true or any(lab not in true for lab in labs):
        return None
    return np.array([true[lab] for lab in labs], dtype=float)


def _no_truth_note(run, law):
    if getattr(law, 'urdf', False) and run.true:
        have = sum(lab in run.true for lab in law.model_labels)
        miss = [lab for lab in law.model_labels if lab not in run.true]
        return (
            f'sim/true_parameters has {have} of the {len(law.model_labels)} standard '
            f"parameters of the controller's URDF (missing e.g. {', '.join(miss[:3])}): "
            "the sim's URDF has other bodies or joints"
        )
    return 'no true parameters in the bag (sim/true_parameters)'


def tracked_reference(run: Run, law: Law) -> FloatArray:
    """(N, 5, n): the reference the controller tracked (control-law.md §0.4). Planned as the
    controller plans it at activation (planner.initial_reference from the first state's
    position: the profile itself when the arm started on it, else the transfer onto it);
    where the recorded tracking errors say the controller tracked something else (a
    trajectory it was sent, a recapture), orders 0 and 1 are the recorded x - e."""
    from ..motion import planner

    n = len(law.joint_names)
    t = run.t_ref
    q0 = run.x[0, :n] if run.x.shape[1] >= n else np.full(n, np.nan)
    v0 = run.x[0, n : 2 * n] if run.x.shape[1] >= 2 * n else None
    if np.all(np.isfinite(q0)):
        ref = planner.initial_reference(law, float(t[0]), q0, v0)[0].eval_many(t)
    else:
        ref = law.trajectory.eval_many(t)
    if run.e1 is not None and run.e2 is not None and run.x.shape[1] >= 2 * n:
        with np.errstate(invalid='ignore'):
            r0 = run.x[:, :n] - run.e1[:, :n]
            r1 = run.x[:, n : 2 * n] - run.e2[:, :n]
            off = np.all(np.isfinite(r0) & np.isfinite(r1), axis=1) & (
                np.any(np.abs(r0 - ref[:, 0]) > 1e-9, axis=1) | np.any(np.abs(r1 - ref[:, 1]) > 1e-9, axis=1)
            )
        ref[off, 0] = r0[off]
        ref[off, 1] = r1[off]
    return ref


def _model_torque_error(run, law):
    """URDF arms: e_tau(t_k) = Y(q, q', s, s') (thhat_k - theta) [N m], (N, n) in command
    order (NaN where a sample lacks state or estimates), or None (no estimates or no truth).

    This is the estimate error as the loop feels it: the torque by which the adapted model
    term Y thhat of the law differs from the true Y theta at the reference's s, s' (§7.1).
    Along one trajectory only some combinations of the 10 n standard parameters are excited
    (no persistent excitation); |thhat - theta| may stay large while e_tau goes to zero.
    The law of the first segment (the recorded controller parameters) gives s, s'."""
    if not getattr(law, 'urdf', False) or not law.n_estimates or run.thhat is None:
        return None
    theta = _true_plant_vector(run, law)
    th = _reorder(run.thhat, run.labels, law.labels)
    if theta is None or th is None:
        return None
    n = law.n
    if run.x.shape[1] < 2 * n:
        return None
    ref = tracked_reference(run, law)
    out = np.full((run.t_ns.size, n), np.nan)
    ok = np.all(np.isfinite(run.x[:, : 2 * n]), axis=1) & np.all(np.isfinite(th), axis=1)
    rb = law.robot
    for k in np.flatnonzero(ok):
        x = run.x[k]
        _, _, _, s, sd = law.sliding(x, ref[k])
        out[k] = rb.regressor(x[:n], x[n : 2 * n], s, sd) @ (th[k] - theta)
    return out


def _consistency_report(run, law):
    """URDF arms: is each body's estimate physically consistent (its pseudo-inertia positive
    definite, control-law.md §7.6 (PC))? Per body the share of samples where it is not and
    the smallest eigenvalue over the run; the share of samples with any body inconsistent.
    None without estimates of every body."""
    from ..control import geometry as G

    if not getattr(law, 'urdf', False) or not law.n_estimates or run.thhat is None:
        return None
    th = _reorder(run.thhat, run.labels, law.labels)
    nb = len(law.robot.bodies)
    if th is None or th.shape[1] < G.N_BODY * nb:
        return None
    th = th[np.all(np.isfinite(th), axis=1)]
    if not th.shape[0]:
        return None
    lam = np.linalg.eigvalsh(G.pseudo_inertia(th[:, : G.N_BODY * nb].reshape(-1, nb, G.N_BODY)))[..., 0]
    bad = lam <= 0.0
    return {
        'geometry': getattr(law, 'geometry', 'euclidean'),
        'inconsistent_any': float(np.mean(bad.any(axis=1))),
        'inconsistent': {b: float(np.mean(bad[:, i])) for i, b in enumerate(law.robot.bodies)},
        'min_eigenvalue': {b: float(lam[:, i].min()) for i, b in enumerate(law.robot.bodies)},
    }


def _torque_error_report(t, tau, win):
    """Report of the model torque error: rms per joint over the run and the window, |e_tau|
    at the first sample and its rms over the window."""
    ok = np.all(np.isfinite(tau), axis=1)
    if np.count_nonzero(ok) < 2:
        return None
    t, tau = t[ok], tau[ok]
    sel = (t >= win[0] - 1e-12) & (t <= win[1] + 1e-12)
    if not np.any(sel):
        sel = np.ones(t.size, bool)
    nrm = np.linalg.norm(tau, axis=1)
    return {
        'rms': np.sqrt(np.mean(tau**2, axis=0)).tolist(),
        'rms_window': np.sqrt(np.mean(tau[sel] ** 2, axis=0)).tolist(),
        'norm_initial': float(nrm[0]),
        'norm_rms_window': float(np.sqrt(np.mean(nrm[sel] ** 2))),
        'norm_max': float(nrm.max()),
    }


def _residual(run, law, iz, iw):
    """(R(t) or None, V(0), segments, note): the §5 residual restarted at every gain change;
    ``iz``, ``iw``: the cumulative integrals (trapezoid for |z|^2, held samples for |w|^2,
    see the module docstring)."""
    from ..control.conditions import GainError
    from ..control.storage import storage_series

    p_true = _true_plant_vector(run, law)
    if p_true is None:
        return None, None, [], _no_truth_note(run, law)
    if not law.has_storage:
        return None, None, [], f'law {law.name} has no storage function'
    nx = 8 if run.elastic else (2 * law.n if getattr(law, 'urdf', False) else 4)
    if run.x.shape[1] < nx or not np.all(np.isfinite(run.x[:, :nx])):
        return None, None, [], 'state incomplete (joint_states lacks joints or velocities)'
    if law.n_estimates:
        if run.thhat is None or run.thhat.shape[1] != law.n_estimates:
            return None, None, [], 'parameter estimates not recorded'
        th = _reorder(run.thhat, run.labels, law.labels)
        if th is None or not np.all(np.isfinite(th)):
            return None, None, [], 'parameter estimates incomplete'
    else:
        th = np.zeros((run.t_ns.size, 0))
    ref = tracked_reference(run, law)
    n = run.t_ns.size
    bounds = [0]
    laws = [law]
    segments = [
        {'t_start': float(run.t[0]), 'changes': {}, 'gamma': law.gamma, 'label': law_label(law.params)}
    ]
    exact = run.est_exact if (law.n_estimates and run.est_exact is not None) else np.ones(n, bool)
    resets = []
    for k, changes in sorted(run.gain_changes, key=lambda c: c[0]):
        if 'estimates_resets' in changes:
            # ~/reset or a restart with initial estimates (controller_node counts them): the
            # residual starts again where the recorded estimates jump back to thhat0
            k = _reset_sample(th, exact, law.thhat0, k) if law.n_estimates else k
            changes = {c: v for c, v in changes.items() if c != 'estimates_resets'}
            if 0 < k < n and k not in resets:
                resets.append(k)
            if not changes:
                continue
        if not 0 < k < n:
            continue
        try:
            new = laws[-1].with_changes(known_params('controller', changes))
        except (GainError, ValueError) as exc:
            segments.append({'t_start': float(run.t[k]), 'changes': changes, 'error': str(exc)})
            continue
        if np.array_equal(new.gains, laws[-1].gains) and np.array_equal(new.const, laws[-1].const):
            continue  # e.g. state_timeout, decimation: the same law, V unchanged
        if k == bounds[-1]:
            laws[-1] = new
            segments[-1]['changes'].update(changes)
            segments[-1]['gamma'] = new.gamma
            segments[-1]['label'] = law_label(new.params)
            continue
        bounds.append(k)
        laws.append(new)
        segments.append(
            {
                't_start': float(run.t[k]),
                'changes': changes,
                'gamma': new.gamma,
                'label': law_label(new.params),
            }
        )
    segments = [s for s in segments if 'error' not in s] + [s for s in segments if 'error' in s]
    if resets:
        note = (
            f'{len(resets)} estimate reset(s) (estimates_resets in /parameter_events): the '
            'residual starts again there'
        )
        if note not in run.notes:
            run.notes.append(note)
        # the same law from the reset on, its integration restarted there
        for k in resets:
            if k not in bounds:
                i = int(np.searchsorted(bounds, k))
                bounds.insert(i, k)
                laws.insert(i, laws[i - 1])
    bounds.append(n)
    # V needs the estimates *of that sample*: with decimated publishing only at those samples
    r = np.full(n, np.nan)
    v0 = None
    for a, b, lw in zip(bounds[:-1], bounds[1:], laws):
        sel = a + np.flatnonzero(exact[a:b])
        if sel.size == 0:
            continue
        v = storage_series(lw, run.x[sel, :nx], ref[sel], th[sel], p_true)
        if v is None:
            return None, None, segments, f'law {lw.name} has no storage function'
        if v0 is None:
            v0 = float(v[0])
        s0 = sel[0]
        r[sel] = v - v[0] + (iz[sel] - iz[s0]) - lw.gamma**2 * (iw[sel] - iw[s0])
    if v0 is None:
        return None, None, segments, 'no sample with its own parameter estimates'
    return r, v0, segments, ''


RESET_SEARCH = 2000  # samples either side of a reset event searched for the jump to thhat0


def _reset_sample(th, exact, thhat0, k):
    """The sample near ``k`` (the event's) where the estimates jump back to thhat0: the first
    sample with its own estimates equal to thhat0 whose previous such sample is not; ``k``
    when there is none in the window."""
    n = th.shape[0]
    a, b = max(k - RESET_SEARCH, 0), min(k + RESET_SEARCH, n)
    sel = a + np.flatnonzero(exact[a:b])
    if sel.size == 0:
        return k
    tol = 1e-12 * np.maximum(np.abs(thhat0), 1.0)
    at0 = np.all(np.abs(th[sel] - thhat0) <= tol, axis=1)
    jumps = sel[at0 & ~np.concatenate(([False], at0[:-1]))]
    jumps = jumps[jumps > 0]
    if jumps.size == 0:
        return k
    return int(jumps[np.argmin(np.abs(jumps - k))])


def _reorder(th, have, want):
    if tuple(have) == tuple(want):
        return th
    pos = {lab: i for i, lab in enumerate(have)}
    if any(lab not in pos for lab in want):
        return None
    return th[:, [pos[lab] for lab in want]]
