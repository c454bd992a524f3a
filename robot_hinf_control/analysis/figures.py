"""PNG figures of one or several runs, like the paper's Figs. 1-4, plus estimates and R(t).

Every figure overlays the runs given (one colour per run, the legend is each run's law and
gains, :func:`analysis.law_label`); time is stamp time in seconds, units are on every axis.
The interval where a disturbance acts is shaded light grey on the response figures.

=========================  ===============================================================
file                       content
=========================  ===============================================================
fig1_disturbance.png       w per joint (elastic: link side w1 and motor side w2) [N m]
fig2_control.png           commanded torque u per actuator [N m]
fig3_position_error.png    e1 = q - qd per joint [rad], and |e1| on a log scale
fig4_velocity_error.png    e2 = q' - qd' per joint [rad/s], and |e2| on a log scale
estimates.png              estimates against their true values (rigid: a1..a5; Theorem 2:
                           th1.*, th2.* and the normalized error norms of th3..th6)
residual.png               dissipation residual R(t) of control-law.md §5, with tolerance
elastic_motor.png          (elastic only) motor positions qm and link deflection ql - qm
=========================  ===============================================================

URDF arms with n joints (model ``urdf``, more than two joints): figs. 1-4 are grids of one
panel per joint, titled with the URDF's joint name (two columns up to 8 panels, else three),
figs. 3-4 end with the norm over the joints on a log scale: every joint keeps its own scale
(:func:`_per_joint_grid`). estimates.png shows the masses per body (thhat_m / m), the
per-body normalized error, the model torque error Y(thhat - theta) per joint and the
relative error over all estimates instead of one panel per estimate
(:func:`_fig_estimates_urdf` says why). A two-joint URDF arm keeps the paper's layout.

matplotlib only, the Agg backend (no display needed).
"""
from __future__ import annotations

import os

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402,F401
import numpy as np  # noqa: E402

COLORS = ('#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2',
          '#7f7f7f', '#bcbd22', '#17becf')
MAX_POINTS = 3000          # per line, after min/max decimation
DPI = 110
STYLE = {
    'axes.grid': True, 'grid.alpha': 0.3, 'grid.linewidth': 0.6, 'axes.spines.top': False,
    'axes.spines.right': False, 'font.size': 9, 'axes.titlesize': 10, 'axes.labelsize': 9,
    'legend.fontsize': 8, 'legend.framealpha': 0.85, 'lines.linewidth': 1.1,
    'figure.constrained_layout.use': True,
}
FIGURE_FILES = ('fig1_disturbance.png', 'fig2_control.png', 'fig3_position_error.png',
                'fig4_velocity_error.png', 'estimates.png', 'residual.png')


def decimate(t, y, max_points=MAX_POINTS):
    """Min/max envelope decimation: keeps every peak of ``y`` with <= ~max_points points."""
    t = np.asarray(t)
    y = np.asarray(y, dtype=float)
    n = t.size
    if n <= max_points:
        return t, y
    size = int(np.ceil(n / (max_points // 2)))
    buckets = n // size
    m = buckets * size
    yb = y[:m].reshape(buckets, size)
    tb = t[:m].reshape(buckets, size)
    with np.errstate(invalid='ignore'):
        ok = np.isfinite(yb).any(axis=1)
        safe = np.where(np.isfinite(yb), yb, np.nan)
        imin = np.nanargmin(np.where(ok[:, None], safe, 0.0), axis=1)
        imax = np.nanargmax(np.where(ok[:, None], safe, 0.0), axis=1)
    lo, hi = np.minimum(imin, imax), np.maximum(imin, imax)
    rows = np.arange(buckets)
    tt = np.stack([tb[rows, lo], tb[rows, hi]], axis=1).reshape(-1)
    yy = np.stack([yb[rows, lo], yb[rows, hi]], axis=1).reshape(-1)
    yy[np.repeat(~ok, 2)] = np.nan
    if m < n:                      # the remainder (< size samples) as is
        tt = np.concatenate([tt, t[m:]])
        yy = np.concatenate([yy, y[m:]])
    return tt, yy


def _labels(analyses):
    labels = [a.label for a in analyses]
    out = []
    for i, lab in enumerate(labels):
        if labels.count(lab) > 1:
            lab = f'{lab} ({os.path.basename(os.path.normpath(analyses[i].name))})'
        out.append(lab)
    return out


def _active_spans(t, w, eps=1e-12):
    """Intervals where |w| > eps (merged), for shading."""
    if w is None:
        return []
    act = np.any(np.abs(np.nan_to_num(w)) > eps, axis=1)
    if not np.any(act):
        return []
    d = np.diff(act.astype(np.int8))
    starts = list(np.nonzero(d == 1)[0] + 1)
    stops = list(np.nonzero(d == -1)[0] + 1)
    if act[0]:
        starts = [0] + starts
    if act[-1]:
        stops = stops + [act.size - 1]
    spans = []
    for a, b in zip(starts, stops):
        if spans and t[a] - spans[-1][1] < 0.3:
            spans[-1] = (spans[-1][0], t[b])
        else:
            spans.append((t[a], t[b]))
    return spans


def _shade(ax, spans):
    for a, b in spans:
        ax.axvspan(a, b, color='0.5', alpha=0.08, lw=0)


def _plot(ax, t, y, color, label=None, **kw):
    tt, yy = decimate(t, y)
    return ax.plot(tt, yy, color=color, label=label, **kw)


def _shade_handle(spans):
    if not spans:
        return []
    from matplotlib.patches import Patch
    return [Patch(color='0.5', alpha=0.15, lw=0, label='disturbance active')]


def _log_floor(ax, decades=4.0):
    """Keep a log axis readable: zero crossings dip to ~0, so the floor is set by the bulk
    of the data (2nd percentile / 2), never more than ``decades`` below the top."""
    ys = [np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines()]
    ys = np.concatenate(ys) if ys else np.zeros(0)
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size:
        hi = ax.get_ylim()[1]
        ax.set_ylim(max(np.percentile(ys, 2) / 2, hi * 10 ** -decades), hi)


def _finish(fig, path, handles_ax=None, ncol=None, extra=()):
    if handles_ax is not None:
        h, lab = [], []
        for ax in np.atleast_1d(handles_ax):
            for hh, ll in zip(*ax.get_legend_handles_labels()):
                if ll not in lab:
                    h.append(hh)
                    lab.append(ll)
        tail = [k for k, ll in enumerate(lab) if ll.startswith(('tolerance', 'true value'))]
        order = [k for k in range(len(lab)) if k not in tail] + tail
        h = [h[k] for k in order] + list(extra)
        lab = [lab[k] for k in order] + [e.get_label() for e in extra]
        if h:
            fig.legend(h, lab, loc='outside lower center', ncol=ncol or min(len(h), 4), frameon=False)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _title(fig, text, analyses):
    models = {getattr(a, 'model_text', a.model) for a in analyses}
    t0 = getattr(analyses[0], 'figure_t0_ns', 0) if analyses else 0
    since = ''
    if t0:                              # exact: seconds and nanoseconds of the stamp
        since = f';  t = stamp − {t0 // 10 ** 9}.{t0 % 10 ** 9:09d}'.rstrip('0').rstrip('.') + ' s'
    fig.suptitle(f"{text}  ({', '.join(sorted(models))}){since}", fontsize=11, fontweight='bold')


WALL_CLOCK_NS = 10 ** 15      # stamps beyond 1e6 s (11.6 days) are wall-clock time, not sim time


def _relative_time(analyses):
    """Runs stamped with wall-clock time (a real robot's controller manager: ~1.7e9 s) drawn
    against the time since the earliest first stamp, every figure's title says from when;
    simulation stamps (from 0) are drawn as they are. Returns shifted copies."""
    import dataclasses
    firsts = [int(a.run.t_ns[0]) for a in analyses if a.run is not None and a.run.t_ns.size]
    if not firsts or min(firsts) < WALL_CLOCK_NS:
        return analyses
    t0 = min(firsts)
    out = []
    for a in analyses:
        run = dataclasses.replace(a.run, t_ns=a.run.t_ns - t0)
        segs = [dict(sg, t_start=sg['t_start'] - t0 * 1e-9) if 't_start' in sg else sg
                for sg in a.segments]
        b = dataclasses.replace(a, run=run, segments=segs)
        b.figure_t0_ns = t0
        out.append(b)
    return out


def _time_axes(axes, t_end):
    for ax in np.atleast_1d(axes).ravel():
        ax.set_xlim(left=0 if t_end > 0 else None)
    for ax in np.atleast_2d(axes)[-1]:
        ax.set_xlabel('t [s]')


def _spans(analyses):
    for a in analyses:
        if a.run.w is not None:
            return _active_spans(a.run.t, a.run.w)
    return []


# ------------------------------------------------------------------------- the figures

def fig_disturbance(analyses, path):
    """Fig. 1: disturbances per joint [N m]."""
    if _grid_joints(analyses) is not None:
        return _per_joint_grid(analyses, path, lambda a: a.run.w, 'w [N m]',
                               'Fig. 1: disturbances', _grid_joints(analyses), shade=False)
    elastic = any(a.run.elastic for a in analyses)
    with plt.rc_context(STYLE):
        if elastic:
            fig, axes = plt.subplots(2, 2, figsize=(10, 5.2), sharex=True)
            names = [('w1 link 1 [N m]', 0), ('w1 link 2 [N m]', 1), ('w2 motor 1 [N m]', 2),
                     ('w2 motor 2 [N m]', 3)]
        else:
            fig, axes = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True)
            names = [('w joint 1 [N m]', 0), ('w joint 2 [N m]', 1)]
        flat = np.atleast_1d(axes).ravel()
        labels = _labels(analyses)
        drawn = False
        shown = []
        for i, a in enumerate(analyses):
            w = a.run.w
            if w is None:
                continue
            same = [k for k, (t0, w0) in enumerate(shown)
                    if w0.shape == w.shape and np.array_equal(t0, a.run.t_ns) and np.allclose(w0, w)]
            if same:
                continue      # identical disturbance: drawn once
            shown.append((a.run.t_ns, w))
            if len(analyses) > 1 and i == 0 and all(
                    b.run.w is not None and b.run.w.shape == w.shape and b.run.t_ns.size == w.shape[0]
                    and np.allclose(b.run.w, w) for b in analyses):
                labels = ['all runs (identical)'] + labels[1:]
            for ax, (name, col) in zip(flat, names):
                if col < w.shape[1]:
                    _plot(ax, a.run.t, w[:, col], COLORS[i % 10], labels[i],
                          ls='-' if len(shown) == 1 else '--')
                    drawn = True
        for ax, (name, _) in zip(flat, names):
            ax.set_ylabel(name)
            if not drawn:
                ax.text(0.5, 0.5, 'no disturbance recorded', transform=ax.transAxes, ha='center')
        _time_axes(axes if elastic else axes[:, None], 1)
        _title(fig, 'Fig. 1: disturbances', analyses)
        return _finish(fig, path, flat[0])


def _joints(a):
    return tuple(getattr(a, 'joints', None) or a.run.joints)


def _grid_joints(analyses):
    """None when every run has two joints (the paper's layout: one row per joint), else the
    joint names of all runs (union, in order of appearance): one panel per joint name."""
    if all(len(_joints(a)) == 2 for a in analyses):
        return None
    names = []
    for a in analyses:
        names += [j for j in _joints(a) if j not in names]
    return names


def _joint_grid(npanel, height=1.9):
    """(fig, axes (nrow, ncol), flat) of ``npanel`` panels sharing the time axis: two
    columns up to 8 panels, else three; the unused panels are switched off, the lowest
    panel of every column carries the time axis."""
    ncol = 2 if npanel <= 8 else 3
    nrow = int(np.ceil(npanel / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.0 * ncol, height * nrow + 1.0), sharex=True,
                             squeeze=False)
    flat = axes.ravel()
    for q in range(npanel, flat.size):
        flat[q].set_axis_off()
    return fig, axes, flat


def _grid_time_axes(axes, npanel):
    nrow, ncol = axes.shape
    for ax in axes.ravel()[:npanel]:
        ax.set_xlim(left=0)
    for c in range(ncol):
        col = [axes[r, c] for r in range(nrow) if r * ncol + c < npanel]
        if col:
            col[-1].set_xlabel('t [s]')
            col[-1].xaxis.set_tick_params(labelbottom=True)


def _per_joint_grid(analyses, path, series, ylabel, title, names, log_norm_label=None,
                    shade=True):
    """n joints (URDF arms): one panel per joint (titled with its name, the runs overlaid in
    their colours), then the norm over the joints on a log scale. A grid keeps every joint on
    its own scale: on a 7-joint arm the errors of the wrist and of the base differ by orders
    of magnitude, and one shared axis would show the largest only."""
    with plt.rc_context(STYLE):
        npanel = len(names) + (1 if log_norm_label else 0)
        fig, axes, flat = _joint_grid(npanel)
        labels = _labels(analyses)
        spans = _spans(analyses) if shade else []
        for ax in flat[:npanel]:
            _shade(ax, spans)
        drawn = False
        for i, a in enumerate(analyses):
            y = series(a)
            if y is None:
                continue
            drawn = True
            for c, jn in enumerate(_joints(a)):
                if c < y.shape[1]:
                    _plot(flat[names.index(jn)], a.run.t, y[:, c], COLORS[i % 10], labels[i])
            if log_norm_label:
                nrm = np.linalg.norm(y, axis=1)
                nrm = np.where(nrm > 0, nrm, np.nan)
                _plot(flat[len(names)], a.run.t, nrm, COLORS[i % 10], labels[i])
        for p, jn in enumerate(names):
            flat[p].set_title(jn, loc='left', fontsize=9)
            flat[p].set_ylabel(ylabel)
            flat[p].axhline(0, color='k', lw=0.5)
            if not drawn:
                flat[p].text(0.5, 0.5, 'not recorded', transform=flat[p].transAxes, ha='center')
        if log_norm_label:
            ax = flat[len(names)]
            ax.set_title(f'norm over the {len(names)} joints', loc='left', fontsize=9)
            if _has_positive(ax):
                ax.set_yscale('log')
            ax.set_ylabel(log_norm_label)
        _grid_time_axes(axes, npanel)
        _title(fig, title, analyses)
        if log_norm_label and flat[len(names)].get_yscale() == 'log':
            _log_floor(flat[len(names)])
            _log_ticks(flat[len(names)])
        return _finish(fig, path, flat[0], extra=_shade_handle(spans))


def _per_joint_figure(analyses, path, series, ylabel, title, log_norm_label=None):
    names = _grid_joints(analyses)
    if names is not None:
        return _per_joint_grid(analyses, path, series, ylabel, title, names, log_norm_label)
    with plt.rc_context(STYLE):
        nrow = 3 if log_norm_label else 2
        fig, axes = plt.subplots(nrow, 1, figsize=(8, 2.2 * nrow + 0.6), sharex=True)
        labels = _labels(analyses)
        spans = _spans(analyses)
        for ax in axes:
            _shade(ax, spans)
        for i, a in enumerate(analyses):
            y = series(a)
            if y is None:
                continue
            for j in range(2):
                _plot(axes[j], a.run.t, y[:, j], COLORS[i % 10], labels[i])
            if log_norm_label:
                nrm = np.linalg.norm(y, axis=1)
                nrm = np.where(nrm > 0, nrm, np.nan)
                _plot(axes[2], a.run.t, nrm, COLORS[i % 10], labels[i])
        side = 'motor' if ylabel.startswith('u') and any(a.run.elastic for a in analyses) else 'joint'
        own = _joints(analyses[0])      # a two-joint URDF arm with other names: its names
        for j in range(2):
            axes[j].set_ylabel(f'{ylabel} {side} {j + 1}' if own == ('joint1', 'joint2')
                               else f'{ylabel} {own[j]}')
            axes[j].axhline(0, color='k', lw=0.5)
        if log_norm_label:
            if _has_positive(axes[2]):
                axes[2].set_yscale('log')
            axes[2].set_ylabel(log_norm_label)
        _time_axes(axes[:, None], 1)
        _title(fig, title, analyses)
        if log_norm_label and axes[2].get_yscale() == 'log':
            _log_floor(axes[2])
            _log_ticks(axes[2])
        return _finish(fig, path, axes[0], extra=_shade_handle(spans))


def fig_control(analyses, path):
    """Fig. 2: control inputs [N m] (the command computed at each sample)."""
    return _per_joint_figure(analyses, path, lambda a: a.run.u, 'u [N m]',
                             'Fig. 2: control inputs')


def fig_position_error(analyses, path):
    """Fig. 3: position errors e1 = q - qd [rad]."""
    return _per_joint_figure(analyses, path, lambda a: a.run.e1, 'e1 [rad]',
                             'Fig. 3: position errors', '|e1| [rad] (log)')


def fig_velocity_error(analyses, path):
    """Fig. 4: velocity errors e2 = q' - qd' [rad/s]."""
    return _per_joint_figure(analyses, path, lambda a: a.run.e2, 'e2 [rad/s]',
                             'Fig. 4: velocity errors', '|e2| [rad/s] (log)')


def _estimate_columns(a):
    """(labels, index) of the estimates to draw against truth individually."""
    labs = list(a.run.labels)
    if any(lab.startswith('th') for lab in labs):
        idx = [i for i, lab in enumerate(labs) if lab.startswith(('th1.', 'th2.'))]
    else:
        idx = list(range(len(labs)))
    return [labs[i] for i in idx], idx


def fig_estimates(analyses, path):
    """Estimates against their true values (dashed black)."""
    with_est = [(i, a) for i, a in enumerate(analyses) if a.run.thhat is not None and a.run.labels]
    labels = _labels(analyses)
    with plt.rc_context(STYLE):
        if not with_est:
            fig, ax = plt.subplots(figsize=(6, 2.5))
            ax.text(0.5, 0.5, 'no adaptive estimates in these runs\n(' + '; '.join(labels) + ')',
                    ha='center', va='center', transform=ax.transAxes)
            ax.set_axis_off()
            return _finish(fig, path)
        if any(a.model == 'urdf' for _, a in with_est):
            return _fig_estimates_urdf(with_est, labels, path, analyses)
        names = []
        for _, a in with_est:
            for lab in _estimate_columns(a)[0]:
                if lab not in names:
                    names.append(lab)
        groups = []
        for _, a in with_est:
            for lab in a.run.labels:
                g = lab.split('.', 1)[0] if '.' in lab else None
                if g and g not in ('th1', 'th2') and g not in groups:
                    groups.append(g)
        npanel = len(names) + 1          # + the error-norm panel
        ncol = 2 if npanel <= 6 else 3
        nrow = int(np.ceil(npanel / ncol))
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.1 * nrow + 0.8), sharex=True,
                                 squeeze=False)
        flat = axes.ravel()
        for p, lab in enumerate(names):
            ax = flat[p]
            truth = None
            for i, a in with_est:
                labs = list(a.run.labels)
                if lab in labs:
                    _plot(ax, a.run.t, a.run.thhat[:, labs.index(lab)], COLORS[i % 10], labels[i])
                    if a.run.true and lab in a.run.true:
                        truth = a.run.true[lab]
            if truth is not None:
                ax.axhline(truth, color='k', ls='--', lw=1.0, label='true value')
            ax.set_title(lab, loc='left', fontsize=9)
            ax.set_ylabel(_estimate_unit(lab))
        if groups:
            ax = flat[len(names)]
            styles = ['-', '--', ':', '-.']
            for i, a in with_est:
                labs = list(a.run.labels)
                for s, g in enumerate(groups):
                    cols = [k for k, lab in enumerate(labs) if lab.startswith(g + '.')]
                    if not cols or not a.run.true:
                        continue
                    theta = np.array([a.run.true.get(labs[k], np.nan) for k in cols])
                    if not np.all(np.isfinite(theta)) or np.linalg.norm(theta) == 0:
                        continue
                    err = np.linalg.norm(a.run.thhat[:, cols] - theta, axis=1) / np.linalg.norm(theta)
                    _plot(ax, a.run.t, err, COLORS[i % 10],
                          f'{g} ({len(cols)})' if i == with_est[0][0] else None, ls=styles[s % 4])
            _auto_log(ax)
            if ax.get_yscale() == 'log':
                _log_ticks(ax)
            ax.set_title('|th_i - theta_i| / |theta_i|', loc='left', fontsize=9)
            ax.set_ylabel('normalized error [-]')
            ax.legend(loc='best', fontsize=7)
        if not groups:
            ax = flat[len(names)]
            for i, a in with_est:
                err = a.est_error_series
                if err is None or not np.any(np.isfinite(err)) or not err[0] > 0:
                    continue
                _plot(ax, a.run.t, err / err[0], COLORS[i % 10], labels[i])
            _convergence_axes(ax, '|th - theta| / |th(0) - theta|')
        for q in range(npanel, flat.size):
            flat[q].set_axis_off()
        for c in range(ncol):
            col_axes = [axes[r, c] for r in range(nrow) if r * ncol + c < npanel]
            if col_axes:
                col_axes[-1].set_xlabel('t [s]')
                col_axes[-1].xaxis.set_tick_params(labelbottom=True)
        _title(fig, 'Parameter estimates (dashed: true value)', analyses)
        return _finish(fig, path, flat[0], ncol=min(len(with_est) + 1, 4))


RUN_STYLES = ('-', '--', ':', '-.')


def _palette(n):
    """n distinct colours (one per joint or body): tab10, tab20, else viridis."""
    if n <= 10:
        return list(COLORS[:n])
    cmap = matplotlib.colormaps['tab20' if n <= 20 else 'viridis']
    return [cmap(k) for k in range(n)] if n <= 20 else [cmap(k / (n - 1)) for k in range(n)]


def _bodies(a):
    """The bodies of a URDF run's estimates (labels ``<link>.<kind>``), in label order."""
    out = []
    for lab in a.run.labels:
        body, _, kind = lab.rpartition('.')
        if kind == 'm' and body not in out:
            out.append(body)
    return out


def _fig_estimates_urdf(with_est, labels, path, analyses):
    """Estimates of a URDF arm: 10 standard parameters per body (m, m c, inertia about the
    joint frame), 70 on a 7-joint arm. Seventy panels of thhat_i against theta_i are
    unreadable, and thhat_i / theta_i is undefined for the many parameters that are zero
    (the products of inertia and first moments of a symmetric link). Four panels a control
    engineer can read instead:

    * the **mass** estimates as thhat_m / m per body (one curve per body, 1 = true): the one
      kind every body has, non-zero, and in one unit;
    * per body the normalized error |thhat_b - theta_b| / |theta_b| of its 10 parameters;
    * the **model torque error** Y(q, q', s, s') (thhat - theta) per joint [N m]
      (analysis.residual._model_torque_error): the estimate error as the loop feels it. A single
      reference excites only some parameter combinations, so the parameter errors need not
      shrink (no persistent excitation) while this torque error, the part that matters for
      tracking, does;
    * |thhat - theta| / |thhat(0) - theta| over all estimates per run, with the 10 %
      convergence line of the two-link figure.

    Colours are per body or per joint (legends in the panels); with several runs the line
    style tells the runs apart (the figure legend)."""
    bodies, joints = [], []
    for _, a in with_est:
        bodies += [b for b in _bodies(a) if b not in bodies]
        joints += [j for j in _joints(a) if j not in joints]
    bcol = dict(zip(bodies, _palette(len(bodies))))
    jcol = dict(zip(joints, _palette(len(joints))))
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=(11, 7.6), sharex=True)
        (ax_m, ax_b), (ax_t, ax_e) = axes
        has_tau = False
        named = set()             # (panel, name) already in a legend: the first run drawing it

        def once(ax, name):
            if (id(ax), name) in named:
                return None
            named.add((id(ax), name))
            return name

        for r, (i, a) in enumerate(with_est):
            ls = RUN_STYLES[r % len(RUN_STYLES)]
            labs = list(a.run.labels)
            true = a.run.true or {}
            th, t = a.run.thhat, a.run.t
            for b in _bodies(a):
                m = true.get(b + '.m')
                if m and np.isfinite(m):
                    _plot(ax_m, t, th[:, labs.index(b + '.m')] / m, bcol[b], once(ax_m, b), ls=ls)
                cols = [k for k, lab in enumerate(labs) if lab.rpartition('.')[0] == b
                        and lab in true and np.isfinite(true[lab])]
                theta = np.array([true[labs[k]] for k in cols])
                if cols and np.linalg.norm(theta) > 0:
                    err = np.linalg.norm(th[:, cols] - theta, axis=1) / np.linalg.norm(theta)
                    _plot(ax_b, t, err, bcol[b], once(ax_b, b), ls=ls)
            tau = getattr(a, 'torque_error_series', None)
            has_tau = has_tau or tau is not None
            if tau is not None:
                for c, jn in enumerate(_joints(a)):
                    _plot(ax_t, t, tau[:, c], jcol[jn], once(ax_t, jn), ls=ls)
            err = a.est_error_series
            if err is not None and np.any(np.isfinite(err)) and err[0] > 0:
                _plot(ax_e, t, err / err[0], COLORS[i % 10], labels[i], ls=ls)
        ax_m.axhline(1.0, color='k', ls='--', lw=1.0)
        ax_m.set_title('mass estimates / true mass, per body  (dashed: true)', loc='left',
                       fontsize=9)
        ax_m.set_ylabel('m̂ / m [-]')
        ax_b.set_title('|θ̂_b − θ_b| / |θ_b| per body (its 10 parameters)', loc='left', fontsize=9)
        ax_b.set_ylabel('normalized error [-]')
        _auto_log(ax_b)
        if ax_b.get_yscale() == 'log':
            _log_ticks(ax_b)
        ax_t.axhline(0, color='k', lw=0.5)
        ax_t.set_title("model torque error Y(q, q', s, ṡ)(θ̂ − θ) per joint", loc='left', fontsize=9)
        ax_t.set_ylabel('[N m]')
        if not has_tau:
            ax_t.text(0.5, 0.5, 'no true parameters: not computed', transform=ax_t.transAxes,
                      ha='center')
        _convergence_axes(ax_e, '|θ̂ − θ| / |θ̂(0) − θ|, all estimates')
        for ax, names in ((ax_m, bodies), (ax_t, joints)):
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc='best', fontsize=7, ncol=2 if len(names) > 4 else 1)
        for ax in axes[-1]:
            ax.set_xlabel('t [s]')
        for ax in axes.ravel():
            ax.set_xlim(left=0)
        n_est = max(len(a.run.labels) for _, a in with_est)
        runs = '; line style: run' if len(with_est) > 1 else ''
        _title(fig, f'Parameter estimates ({n_est} standard parameters{runs})', analyses)
        return _finish(fig, path, ax_e, ncol=min(len(with_est), 4))


def _log_ticks(ax):
    """Decade labels as plain numbers (0.01, 0.1, 1), no minor labels."""
    lo, hi = ax.get_ylim()
    narrow = lo > 0 and hi / lo < 10 ** 2.5
    ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(
        base=10.0, subs=(1.0, 2.0, 5.0) if narrow else (1.0,)))
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f'{v:g}'))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())


def _has_positive(ax):
    for ln in ax.get_lines():
        y = np.asarray(ln.get_ydata(), dtype=float)
        if np.any(np.isfinite(y) & (y > 0)):
            return True
    return False


def _convergence_axes(ax, title):
    """A relative estimate-error panel: the convergence threshold of analyze_bag marked and
    labelled, y from 0."""
    from .run import CONVERGENCE_FRACTION
    ax.axhline(CONVERGENCE_FRACTION, color='k', ls=':', lw=1.0)
    ax.text(0.99, CONVERGENCE_FRACTION, f'{CONVERGENCE_FRACTION:.0%}: converged',
            transform=ax.get_yaxis_transform(), ha='right', va='bottom', fontsize=7)
    ax.set_ylim(bottom=0)
    ax.set_title(title, loc='left', fontsize=9)
    ax.set_ylabel('relative error [-]')


def _auto_log(ax, ratio=20.0):
    """Log y-scale only if the plotted positive data span more than ``ratio``."""
    ys = [ln.get_ydata() for ln in ax.get_lines()]
    ys = np.concatenate([np.asarray(y, dtype=float) for y in ys]) if ys else np.zeros(0)
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size and ys.max() / ys.min() > ratio:
        ax.set_yscale('log')


def _estimate_unit(lab):
    base = lab.split('.', 1)[-1]
    return {'a1': 'a1 [kg m²]', 'a2': 'a2 [kg m²]', 'a3': 'a3 [kg m²]', 'a4': 'a4 [N m]',
            'a5': 'a5 [N m]', 'k1': 'k1 [N m/rad]', 'k2': 'k2 [N m/rad]'}.get(base, base)


def fig_residual(analyses, path):
    """R(t) = V(t) - V(t0) + int|z|^2 - gamma^2 int|w|^2 (§5); <= 0 is what Theorems 1/2 promise."""
    labels = _labels(analyses)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 1, figsize=(8, 5.4), sharex=True,
                                 gridspec_kw={'height_ratios': [2, 1]})
        missing = []
        maxima = []
        tol = None
        for i, a in enumerate(analyses):
            r = a.metrics.residual
            if r is None:
                missing.append(f'{labels[i]}: {a.residual_note or "n/a"}')
                continue
            fin = np.isfinite(r)           # decimated estimates: R only where they were published
            _plot(axes[0], a.run.t[fin], r[fin], COLORS[i % 10], labels[i])
            tol = max(tol or 0.0, a.residual_tolerance or 0.0)
            for s in a.segments[1:]:
                if 't_start' in s and 'error' not in s:
                    axes[0].axvline(s['t_start'], color=COLORS[i % 10], ls=':', lw=0.8)
            k = int(np.nanargmax(r))
            axes[0].plot(a.run.t[k], r[k], 'o', color=COLORS[i % 10], ms=5)
            maxima.append((COLORS[i % 10], f"max R = {r[k]:+.3g} at t = {a.run.t[k]:.3g} s  "
                           f"({'ok' if a.residual_ok else 'VIOLATED'})"))
        for i, a in enumerate(analyses):
            z, w = a.iz, a.iw
            if z is None or w is None or not np.any(w > 0):
                continue
            # from where 1 % of the disturbance energy has entered (before: ratio meaningless)
            ok = w >= 0.01 * w[-1]
            ratio = np.full(w.shape, np.nan)
            ratio[ok] = np.sqrt(np.maximum(z[ok], 0.0) / w[ok])
            _plot(axes[1], a.run.t, ratio, COLORS[i % 10], labels[i])
            g = a.metrics.gamma
            if g and a.law not in ('pd', 'motor_pd', 'computed_torque'):
                axes[1].axhline(g, color=COLORS[i % 10], ls='--', lw=0.8)
        axes[0].axhline(0, color='k', lw=0.7)
        if tol:
            lo, hi = axes[0].get_ylim()
            span = hi - lo
            axes[0].axhspan(0, tol, color='tab:green', alpha=0.12, lw=0,
                            label=f'tolerance 1e-3·max(V(0),1) = {tol:.2g}')
            # the band must not set the scale: show it up to 15 % of the data range above 0
            axes[0].set_ylim(lo, max(hi, min(tol, 0.15 * span)) + 0.05 * span)
        axes[0].set_ylabel('R(t) [J]  (unit weights)')
        axes[0].set_title('dissipation residual: V(t) - V(0) + ∫|z|² - γ²∫|w|²  (must stay ≤ 0; '
                          'dotted: gain change, restart)', loc='left', fontsize=9)
        maxima += [('0.35', f'no residual: {text}') for text in missing]
        for m, (col, text) in enumerate(maxima):
            axes[0].text(0.99, 0.97 - 0.075 * m, text, transform=axes[0].transAxes, ha='right',
                         va='top', fontsize=8, color=col,
                         bbox=dict(facecolor='white', edgecolor='none', alpha=0.8, pad=1))
        if _has_positive(axes[1]):
            axes[1].set_yscale('log')
            _log_ticks(axes[1])
        axes[1].set_ylabel('running ||z||/||w|| [-]')
        axes[1].set_title('running L2 ratio sqrt(∫|z|²/∫|w|²), from 1 % of ∫|w|²  (dashed: γ)',
                          loc='left', fontsize=9)
        axes[1].set_xlabel('t [s]')
        _title(fig, 'Dissipation inequality (D)', analyses)
        return _finish(fig, path, axes)


def fig_elastic_motor(analyses, path):
    """Elastic arm: motor positions qm, and link deflection ql - qm [rad]."""
    el = [(i, a) for i, a in enumerate(analyses) if a.run.elastic and a.run.x.shape[1] >= 8]
    if not el:
        return None
    labels = _labels(analyses)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=(10, 5.2), sharex=True)
        for i, a in el:
            x = a.run.x
            for j in range(2):
                _plot(axes[0, j], a.run.t, x[:, 4 + j], COLORS[i % 10], labels[i])
                _plot(axes[1, j], a.run.t, x[:, j] - x[:, 4 + j], COLORS[i % 10], labels[i])
        for j in range(2):
            axes[0, j].set_ylabel(f'qm{j + 1} [rad]')
            axes[1, j].set_ylabel(f'ql{j + 1} - qm{j + 1} [rad]')
            axes[0, j].set_title(f'motor {j + 1} position', loc='left', fontsize=9)
            axes[1, j].set_title(f'joint {j + 1} deflection', loc='left', fontsize=9)
        _time_axes(axes, 1)
        _title(fig, 'Elastic joints: motor side', analyses)
        return _finish(fig, path, axes[0, 0])


def make_figures(analyses, out_dir):
    """Write every figure for ``analyses`` (a list of analysis.Analysis) into ``out_dir``."""
    os.makedirs(out_dir, exist_ok=True)
    analyses = _relative_time(list(analyses))
    out = [
        fig_disturbance(analyses, os.path.join(out_dir, 'fig1_disturbance.png')),
        fig_control(analyses, os.path.join(out_dir, 'fig2_control.png')),
        fig_position_error(analyses, os.path.join(out_dir, 'fig3_position_error.png')),
        fig_velocity_error(analyses, os.path.join(out_dir, 'fig4_velocity_error.png')),
        fig_estimates(analyses, os.path.join(out_dir, 'estimates.png')),
        fig_residual(analyses, os.path.join(out_dir, 'residual.png')),
    ]
    m = fig_elastic_motor(analyses, os.path.join(out_dir, 'elastic_motor.png'))
    if m:
        out.append(m)
    return out


def fig_attenuation(points, path, title='Attenuation: measured L2 ratio against γ'):
    """Sweep curve. ``points``: dicts with gamma, l2_ratio, bound (sqrt(gamma^2 + V(0)/int|w|^2)),
    e1_window (|e1| rms over the late window) and series (text of the other swept values)."""
    fmt = matplotlib.ticker.FuncFormatter(lambda v, _: f'{v:g}')
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
        series = {}
        for p in points:
            series.setdefault(p.get('series', ''), []).append(p)
        gs_all = np.array(sorted({float(p['gamma']) for p in points}), dtype=float)
        g_line = np.geomspace(gs_all.min() * 0.8, gs_all.max() * 1.25, 50)
        axes[0].plot(g_line, g_line, color='k', lw=1.0, label='bound for V(0) = 0: ratio = γ')
        for c, (name, pts) in enumerate(series.items()):
            pts = sorted(pts, key=lambda p: p['gamma'])
            g = np.array([p['gamma'] for p in pts], dtype=float)
            col = COLORS[c % 10]
            lab = name or 'measured'
            axes[0].plot(g, [p['l2_ratio'] for p in pts], 'o-', color=col,
                         label=f'{lab}: measured ||z||/||w||')
            b = np.array([p['bound'] for p in pts], dtype=float)
            if np.any(np.isfinite(b) & (np.abs(b - g) > 0.01 * g)):
                axes[0].plot(g, b, 'v--', color=col, ms=5, lw=0.8,
                             label=f'{lab}: bound sqrt(γ² + V(0)/∫|w|²)')
            axes[1].plot(g, [p['e1_window'] for p in pts], 's-', color=col, label=lab)
        for ax in axes:
            ax.set_xscale('log')
            ax.set_xlabel('γ [-]')
            ax.set_xticks(gs_all)
            ax.xaxis.set_major_formatter(fmt)
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        axes[0].set_yscale('log')
        axes[0].yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        axes[0].yaxis.set_major_formatter(fmt)
        axes[0].yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        axes[1].set_ylim(bottom=0)
        axes[0].set_ylabel('||z||₂ / ||w||₂  [-]')
        axes[0].set_title('empirical L2 gain (z = (e1, e2)) vs. Theorem bound', loc='left')
        axes[1].set_ylabel('|e1| rms, late window [rad]')
        axes[1].set_title('late-window position error', loc='left')
        h, lab = axes[0].get_legend_handles_labels()
        fig.legend(h, lab, loc='outside lower center', ncol=2, frameon=False, fontsize=8)
        fig.suptitle(title, fontsize=11, fontweight='bold')
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        return path
