"""Scoring one :class:`.run.Run` (:func:`analyze`): metrics, the estimates' errors and
convergence time, the estimate rates, rejected inputs and the achieved loop rate.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._types import ArrayLike, FloatArray

from .metrics import Metrics, compute_metrics, cumulative_held, cumulative_trapezoid, format_summary
from .residual import _consistency_report, _model_torque_error, _residual, _torque_error_report
from .run import (
    AnalysisError,
    CONVERGENCE_FRACTION,
    LINK_JOINTS,
    RESIDUAL_TOLERANCE,
    Run,
    build_law,
    law_label,
)


# --------------------------------------------------------------------------------- analysis


@dataclass
class Analysis:
    """Everything ``analyze_bag`` reports about one run (``as_dict`` is the JSON)."""

    name: str
    label: str
    law: str
    model: str
    metrics: Metrics
    samples: int
    residual_tolerance: float | None = None
    residual_ok: bool | None = None
    residual_note: str = ''
    segments: list[dict[str, Any]] = field(default_factory=list)  # [{t_start, changes, gamma}]
    estimates: dict[str, Any] | None = None
    rejected_inputs: int | None = None
    rejected_by_source: dict[str, int] | None = None
    rate: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)
    # analyze() always sets it; None only in an Analysis built by hand (as_dict allows that)
    run: Run = field(default=None, repr=False)  # type: ignore[assignment]
    iz: FloatArray | None = field(default=None, repr=False)
    iw: FloatArray | None = field(default=None, repr=False)
    est_error_series: FloatArray | None = field(default=None, repr=False)
    loop: dict[str, Any] | None = None  # answered states and command lag (stamped commands)
    recorder_losses: dict[str, Any] | None = None
    diverged_at: float | None = None
    joints: tuple[str, ...] = LINK_JOINTS  # controlled joints (the columns of e1, e2, u)
    robot: str | None = None  # URDF arms: the robot's name
    torque_error_series: FloatArray | None = field(default=None, repr=False)  # URDF: e_tau (N, n)

    @property
    def model_text(self) -> str:
        """The model for tables and titles: ``urdf panda (7 joints)`` for a URDF arm."""
        if self.model != 'urdf':
            return self.model
        return f"urdf {self.robot or '?'} ({len(self.joints)} joints)"

    def per_joint(self) -> dict[str, dict[str, float]]:
        """{joint name: its metrics} (the per-joint lists of Metrics keyed by joint name)."""
        m = self.metrics
        keys = (
            'e1_rms',
            'e1_max',
            'e1_rms_window',
            'e1_max_window',
            'e2_rms',
            'e2_max',
            'e2_rms_window',
            'e2_max_window',
            'effort_rms',
            'effort_peak',
        )
        out = {}
        for j, name in enumerate(self.joints):
            out[name] = {k: getattr(m, k)[j] for k in keys if j < len(getattr(m, k))}
        return out

    def as_dict(self) -> dict[str, Any]:
        m = self.metrics.as_dict()
        m['window'] = list(m['window'])
        extra = {}
        if self.model == 'urdf':  # (the two-link JSON stays as it was)
            extra = {'robot': self.robot, 'joints': list(self.joints), 'per_joint': self.per_joint()}
        return _jsonable(
            {
                'name': self.name,
                'label': self.label,
                'law': self.law,
                'model': self.model,
                'samples': self.samples,
                'metrics': m,
                'residual_tolerance': self.residual_tolerance,
                'residual_ok': self.residual_ok,
                'residual_note': self.residual_note,
                'segments': self.segments,
                'estimates': self.estimates,
                'rejected_inputs': self.rejected_inputs,
                'rejected_by_source': self.rejected_by_source,
                'rate': self.rate,
                'notes': self.notes,
                'loop': self.loop,
                'diverged_at': self.diverged_at,
                'recorder_losses': self.recorder_losses,
                'missing_topics': self.run.missing if self.run is not None else [],
                **extra,
            }
        )

    def summary(self) -> str:
        """The run_experiment summary lines (metrics.format_summary) for this run."""
        return format_summary(self.metrics, title=f'{self.name}: {self.label}')


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return f if math.isfinite(f) else (None if math.isnan(f) else ('inf' if f > 0 else '-inf'))
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def parse_window(text: str | None) -> tuple[float | None, float | None] | None:
    """``'T0:T1'`` (either side may be empty) -> (t0 or None, t1 or None) in seconds."""
    if text is None:
        return None
    if ':' not in text:
        raise ValueError(f"--window expects T0:T1 (seconds), got {text!r}")
    a, b = text.split(':', 1)
    t0 = float(a) if a.strip() else None
    t1 = float(b) if b.strip() else None
    if t0 is not None and t1 is not None and t1 <= t0:
        raise ValueError(f'--window {text}: T1 must be greater than T0')
    return t0, t1


def convergence_time(t: FloatArray, err: ArrayLike, fraction: float = CONVERGENCE_FRACTION) -> float | None:
    """First time after which ``err`` stays <= fraction * err[0] (None: never; 0 if err[0] = 0)."""
    err = np.asarray(err, dtype=float)
    if err.size == 0 or not np.isfinite(err[0]):
        return None
    if err[0] == 0.0:
        return 0.0 if np.all(err == 0.0) else None
    above = np.nonzero(~(err <= fraction * err[0]))[0]
    if above.size == 0:
        return float(t[0])
    last = above[-1]
    if last == err.size - 1:
        return None
    return float(t[last + 1])


def _estimate_report(run):
    """Estimate-error figures, or (None, None) when the run has no estimates or no truth."""
    if run.thhat is None or not run.labels or not run.true:
        return None, None
    idx = [i for i, lab in enumerate(run.labels) if lab in run.true and np.isfinite(run.true[lab])]
    if not idx:
        return None, None
    th = run.thhat[:, idx]
    ok = np.all(np.isfinite(th), axis=1)
    if not np.any(ok):
        return None, None
    t = run.t[ok]
    th = th[ok]
    theta = np.array([run.true[run.labels[i]] for i in idx])
    diff = th - theta
    err = np.linalg.norm(diff, axis=1)
    rep: dict[str, Any] = {
        'labels_compared': len(idx),
        'error_initial': float(err[0]),
        'error_final': float(err[-1]),
        'error_final_rel': float(err[-1] / err[0]) if err[0] > 0 else 0.0,
        'convergence_fraction': CONVERGENCE_FRACTION,
        'convergence_time': convergence_time(t, err),
        'final': {run.labels[i]: float(th[-1, j]) for j, i in enumerate(idx)},
        'true': {run.labels[i]: float(theta[j]) for j, i in enumerate(idx)},
    }
    groups: dict[str, list[int]] = {}
    for j, i in enumerate(idx):
        lab = run.labels[i]
        if '.' in lab:
            groups.setdefault(lab.split('.', 1)[0], []).append(j)
    if len(groups) > 1:
        rep['groups'] = {}
        for g, cols in groups.items():
            e = np.linalg.norm(diff[:, cols], axis=1)
            rep['groups'][g] = {
                'n': len(cols),
                'error_initial': float(e[0]),
                'error_final': float(e[-1]),
                'error_final_rel': float(e[-1] / e[0]) if e[0] > 0 else 0.0,
                'convergence_time': convergence_time(t, e),
                'norm_true': float(np.linalg.norm(theta[cols])),
            }
    full = np.full(run.t.size, np.nan)
    full[ok] = err
    return rep, full


def _rate_report(run):
    t = run.t_ns
    rep: dict[str, Any] = {'samples': int(t.size)}
    if t.size > 1:
        d = np.diff(t)
        period = float(np.median(d))
        span = (t[-1] - t[0]) * 1e-9
        rep['period_s'] = period * 1e-9
        rep['rate_stamps_hz'] = (t.size - 1) / span if span > 0 else None
        rep['stamp_gaps'] = int(np.count_nonzero(d > 1.5 * period))
        rep['missing_samples'] = int(np.sum(np.maximum(np.round(d / period) - 1, 0))) if period > 0 else 0
        if run.log_ns is not None and run.log_ns.size == t.size:
            lspan = (run.log_ns[-1] - run.log_ns[0]) * 1e-9
            rep['rate_log_hz'] = (t.size - 1) / lspan if lspan > 0 else None
            rep['realtime_factor'] = span / lspan if lspan > 0 else None
    diag = _diagnostics_report(run)
    if diag:
        rep['diagnostics'] = diag
        rates = {src: d['rate_hz_mean'] for src, d in diag.items() if 'rate_hz_mean' in d}
        if rates:
            rep['rate_diagnostics_hz'] = rates
    return rep


def _isnum(v):
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _short(status):
    return status.strip('/').split('/')[-1] or status


def _diagnostics_report(run):
    """Per status name (node): mean achieved ``rate_hz`` (messages after the first), compute
    time mean/max, missed periods, last reject counters (diagnostics key-values of the nodes)."""
    per: dict[str, list[dict[str, Any]]] = {}
    for _, status, kv in run.diagnostics:
        per.setdefault(_short(status), []).append(kv)
    out: dict[str, dict[str, Any]] = {}
    for src, msgs in per.items():
        d: dict[str, Any] = {'messages': len(msgs)}
        rates = [float(kv['rate_hz']) for kv in msgs[1:] if _isnum(kv.get('rate_hz'))]
        if not rates:
            rates = [float(v) for kv in msgs for k, v in kv.items() if 'achieved' in k.lower() and _isnum(v)]
        if rates:
            d['rate_hz_mean'] = float(np.mean(rates))
            d['rate_hz_min'] = float(np.min(rates))
        for key, agg in (
            ('compute_time_mean_us', np.mean),
            ('step_compute_time_mean_us', np.mean),
            ('compute_time_max_us', np.max),
            ('step_compute_time_max_us', np.max),
        ):
            vals = [float(kv[key]) for kv in msgs if _isnum(kv.get(key))]
            if vals:
                d[key.replace('step_', '')] = float(agg(vals))
        for key in ('missed_periods', 'late_ticks', 'zero_commands_sent'):
            if _isnum(msgs[-1].get(key)):
                d[key] = int(float(msgs[-1][key]))
        last = {}
        for kv in msgs:
            for k, v in kv.items():
                if 'reject' in k.lower() and _isnum(v):
                    last[k] = int(float(v))
        if last:
            total = [v for k, v in last.items() if 'total' in k.lower()]
            d['rejected_total'] = total[-1] if total else int(sum(last.values()))
            d['rejected'] = {k: v for k, v in last.items() if 'total' not in k.lower()}
        out[src] = d
    return out


def _loop_report(run):
    """Answered states and the lag of the applied commands, exact from a bag of stamped
    commands: the effort applied over [t_k, t_k+1) (joint_states effort at k + 1) is matched
    bit for bit with the command that answered state j; its lag is k - j periods. Periods whose
    applied effort matches no command (a tighter sim limit, the sim's zero effort after
    ``command_timeout``) are counted as ``lag_unknown``. None without stamped commands."""
    if run.answered is None or run.applied is None:
        return None
    n = run.t_ns.size
    rep: dict[str, Any] = {'states': int(n), 'answered': int(np.count_nonzero(run.answered))}
    rep['skipped'] = rep['states'] - rep['answered']
    rep['answered_share'] = rep['answered'] / n if n else None
    idx = np.flatnonzero(run.answered & np.all(np.isfinite(run.u), axis=1))
    lookup: dict[bytes, list[int]] = {}  # command bytes -> the answered states with it (increasing)
    u = np.ascontiguousarray(run.u, dtype=np.float64)
    for k in idx.tolist():
        lookup.setdefault(u[k].tobytes(), []).append(k)
    app = np.ascontiguousarray(run.applied, dtype=np.float64)
    lags: list[int] = []
    unknown = 0
    for k in range(n - 1):
        # equal commands (e.g. saturated at the limits) answer several states: the newest one
        # at or before k (the sim applies the newest command it has)
        js = lookup.get(app[k + 1].tobytes())
        i = bisect.bisect_right(js, k) - 1 if js else -1
        if i < 0 or js is None:
            unknown += 1
        else:
            lags.append(k - js[i])
    rep['lag_unknown'] = unknown
    if lags:
        lg = np.asarray(lags)
        rep['lag_p50'] = float(np.percentile(lg, 50, method='lower'))
        rep['lag_p99'] = float(np.percentile(lg, 99, method='higher'))
        rep['lag_max'] = int(lg.max())
        vals, cnt = np.unique(np.minimum(lg, 10), return_counts=True)
        rep['lag_hist'] = {(f'{int(v)}' if v < 10 else '10+'): int(c) for v, c in zip(vals, cnt)}
    return rep


def _rejected(run):
    """(total, {source: count}) of rejected inputs over the diagnostics' sources, or (None, None)."""
    diag = _diagnostics_report(run)
    by = {src: d['rejected_total'] for src, d in diag.items() if 'rejected_total' in d}
    if not by:
        return None, None
    return int(sum(by.values())), by


def analyze(run: Run, window: tuple[float | None, float | None] | None = None) -> Analysis:
    """Score one Run; ``window`` = (t0, t1) in seconds of stamp time (None parts: run ends)."""
    if run.t_ns.size < 2:
        raise AnalysisError(f'{run.name}: fewer than 2 joint_states samples')
    t = run.t
    notes = list(run.notes)
    if run.diverged_at is not None:
        keep = t < run.diverged_at
        if np.count_nonzero(keep) >= 2 and not np.all(keep):
            run = _cut(run, keep)
            t = run.t
    win = _window(run.name, t, window)
    w = run.w
    if w is None:
        w = np.zeros((t.size, run.e1.shape[1]))
    e1, e2 = run.e1, run.e2
    good = np.all(np.isfinite(e1), axis=1) & np.all(np.isfinite(e2), axis=1)
    if not np.all(good):
        notes.append(f'{int(np.count_nonzero(~good))} samples without tracking error dropped')
    if np.count_nonzero(good) < 2:
        raise AnalysisError(
            f'{run.name}: fewer than 2 samples with a finite tracking error'
            + (f' (plant diverged at t = {run.diverged_at:.6g} s)' if run.diverged_at is not None else '')
        )
    u = np.where(np.isfinite(run.u), run.u, np.nan)
    z2 = np.sum(e1**2, axis=1) + np.sum(e2**2, axis=1)
    w2 = np.sum(w**2, axis=1)
    # integrate over time since the first stamp: wall-clock stamps (~1.7e9 s, a robot's) have
    # a resolution of 2.4e-7 s as doubles, 2.4e-4 of a 1 ms period; sim stamps start at 0
    ti = t if run.t_ns[0] == 0 else (run.t_ns - run.t_ns[0]) * 1e-9
    iz = run.iz if run.iz is not None else cumulative_trapezoid(np.where(good, z2, 0.0), ti)
    iw = run.iw if run.iw is not None else cumulative_held(np.where(np.isfinite(w2), w2, 0.0), ti)
    law, label, law_name = _law_of(run, notes)
    gamma = law.gamma if law is not None else None
    uu = u[good]
    if not np.all(np.isfinite(uu)):
        notes.append('effort metrics over the samples with a command only')
        uu = np.where(np.isfinite(uu), uu, 0.0)
    m = compute_metrics(
        t[good], e1[good], e2[good], uu, w[good], window=win, gamma=gamma, iz=iz[good], iw=iw[good]
    )
    a = Analysis(
        name=run.name,
        label=label,
        law=law_name,
        model=run.model,
        metrics=m,
        samples=int(t.size),
        run=run,
        iz=iz,
        iw=iw,
        joints=tuple(run.joints),
        robot=run.robot,
    )
    if run.w is None:
        notes.append('no disturbance topic: L2 ratio undefined (w taken as 0)')
    if law is not None:
        _add_residual(a, law, iz, iw)
        notes.extend(x for x in run.notes if x not in notes)  # e.g. the estimate resets
    a.estimates, a.est_error_series = _estimate_report(run)
    if a.estimates is not None and getattr(law, 'urdf', False):
        _add_urdf_estimates(a, law, win)
    a.rejected_inputs, a.rejected_by_source = _rejected(run)
    a.rate = _rate_report(run)
    a.loop = _loop_report(run)
    a.diverged_at = run.diverged_at
    a.recorder_losses = run.recorder_losses
    a.notes = notes
    return a


def _window(name: str, t: np.ndarray, window: tuple[float | None, float | None] | None):
    """The metrics window [s]: the second half of the run by default; None parts are the
    run's ends; a window without a sample is refused."""
    if window is None:
        return (t[0] + 0.5 * (t[-1] - t[0]), t[-1])
    win = (t[0] if window[0] is None else window[0], t[-1] if window[1] is None else window[1])
    if not np.any((t >= win[0] - 1e-12) & (t <= win[1] + 1e-12)):
        raise AnalysisError(
            f'{name}: window [{win[0]:g}, {win[1]:g}] s holds no sample (run spans [{t[0]:g}, {t[-1]:g}] s)'
        )
    return win


def _law_of(run: Run, notes: list[str]):
    """(law, label, law name) rebuilt from the run's controller parameters; (None, run name,
    '?') with a note when there are none or they do not build a law."""
    if run.controller_params is None:
        notes.append('no controller_parameters in metadata: no law, no residual')
        return None, run.name, '?'
    try:
        law = build_law(run.controller_params)
        return law, law_label(run.controller_params), law.name
    except Exception as exc:  # noqa: BLE001 - report, keep the other metrics
        notes.append(f'controller parameters do not rebuild a law: {exc}')
        return None, run.name, '?'


def _add_residual(a: Analysis, law, iz: np.ndarray, iw: np.ndarray) -> None:
    """The dissipation residual R(t) of §5 into ``a`` (its segments where the gains changed,
    the label naming the last change, the verdict against RESIDUAL_TOLERANCE)."""
    m = a.metrics
    r, v0, segs, why = _residual(a.run, law, iz, iw)
    a.segments = segs
    changed = [sg for sg in segs[1:] if 'error' not in sg]
    if changed:
        last = changed[-1]
        gains = last['label'].split(' ', 1)[1] if ' ' in last['label'] else last['label']
        a.label += f" → {gains} at {last['t_start']:.3g} s"
    if r is None:
        a.residual_note = why
        return
    m.residual = r
    m.v0 = v0
    m.residual_max = float(np.nanmax(r))
    m.residual_final = float(r[np.flatnonzero(np.isfinite(r))[-1]])
    a.residual_tolerance = RESIDUAL_TOLERANCE * max(v0, 1.0)
    a.residual_ok = bool(m.residual_max <= a.residual_tolerance)


def _add_urdf_estimates(a: Analysis, law, win) -> None:
    """What only a URDF arm's estimates show (§7.6): the model torque error, the final mass
    ratios and the physical consistency of the estimates."""
    run, est = a.run, a.estimates
    assert est is not None
    a.torque_error_series = _model_torque_error(run, law)
    if a.torque_error_series is not None:
        est['model_torque_error'] = _torque_error_report(run.t, a.torque_error_series, win)
    est['mass_ratio_final'] = {
        lab[:-2]: est['final'][lab] / est['true'][lab]
        for lab in est['final']
        if lab.endswith('.m') and est['true'][lab]
    }
    est['consistency'] = _consistency_report(run, law)


def _cut(run, keep):
    """The Run restricted to the samples ``keep`` (a prefix: before a divergence)."""
    import dataclasses

    changes = {}
    for f in dataclasses.fields(run):
        v = getattr(run, f.name)
        if isinstance(v, np.ndarray) and v.shape[:1] == keep.shape:
            changes[f.name] = v[keep]
    changes['gain_changes'] = [(k, c) for k, c in run.gain_changes if k < np.count_nonzero(keep)]
    return dataclasses.replace(run, **changes)
