"""The house style of the figures and the helpers every figure shares: colours, decimation to
``MAX_POINTS``, labels, the shaded disturbance window, log axes with a floor, the per-joint
grids of URDF arms, stamp time relative to a run's start; matplotlib, the Agg backend only.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402,F401
import numpy as np  # noqa: E402

from .._types import ArrayLike, FloatArray  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType


COLORS = (
    '#1f77b4',
    '#d62728',
    '#2ca02c',
    '#ff7f0e',
    '#9467bd',
    '#8c564b',
    '#e377c2',
    '#7f7f7f',
    '#bcbd22',
    '#17becf',
)
MAX_POINTS = 3000  # per line, after min/max decimation
DPI = 110
STYLE: dict[RcKeyType, Any] = {
    'axes.grid': True,
    'grid.alpha': 0.3,
    'grid.linewidth': 0.6,
    'axes.spines.top': False,
    'axes.spines.right': False,
    'font.size': 9,
    'axes.titlesize': 10,
    'axes.labelsize': 9,
    'legend.fontsize': 8,
    'legend.framealpha': 0.85,
    'lines.linewidth': 1.1,
    'figure.constrained_layout.use': True,
}


def decimate(t: ArrayLike, y: ArrayLike, max_points: int = MAX_POINTS) -> tuple[np.ndarray, FloatArray]:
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
    if m < n:  # the remainder (< size samples) as is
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
    starts: list[int] = (np.nonzero(d == 1)[0] + 1).tolist()
    stops: list[int] = (np.nonzero(d == -1)[0] + 1).tolist()
    if act[0]:
        starts = [0] + starts
    if act[-1]:
        stops = stops + [act.size - 1]
    spans: list[tuple[float, float]] = []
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
    lines = [np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines()]
    ys = np.concatenate(lines) if lines else np.zeros(0)
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size:
        hi = ax.get_ylim()[1]
        ax.set_ylim(max(np.percentile(ys, 2) / 2, hi * 10**-decades), hi)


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
    if t0:  # exact: seconds and nanoseconds of the stamp
        since = f';  t = stamp − {t0 // 10**9}.{t0 % 10**9:09d}'.rstrip('0').rstrip('.') + ' s'
    fig.suptitle(f"{text}  ({', '.join(sorted(models))}){since}", fontsize=11, fontweight='bold')


WALL_CLOCK_NS = 10**15  # stamps beyond 1e6 s (11.6 days) are wall-clock time, not sim time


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
        segs = [dict(sg, t_start=sg['t_start'] - t0 * 1e-9) if 't_start' in sg else sg for sg in a.segments]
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
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(5.0 * ncol, height * nrow + 1.0), sharex=True, squeeze=False
    )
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


RUN_STYLES = ('-', '--', ':', '-.')


def _palette(n):
    """n distinct colours (one per joint or body): tab10, tab20, else viridis."""
    if n <= 10:
        return list(COLORS[:n])
    cmap = matplotlib.colormaps['tab20' if n <= 20 else 'viridis']
    return [cmap(k) for k in range(n)] if n <= 20 else [cmap(k / (n - 1)) for k in range(n)]


def _log_ticks(ax):
    """Decade labels as plain numbers (0.01, 0.1, 1), no minor labels."""
    lo, hi = ax.get_ylim()
    narrow = lo > 0 and hi / lo < 10**2.5
    ax.yaxis.set_major_locator(
        matplotlib.ticker.LogLocator(base=10.0, subs=(1.0, 2.0, 5.0) if narrow else (1.0,))
    )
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
    ax.text(
        0.99,
        CONVERGENCE_FRACTION,
        f'{CONVERGENCE_FRACTION:.0%}: converged',
        transform=ax.get_yaxis_transform(),
        ha='right',
        va='bottom',
        fontsize=7,
    )
    ax.set_ylim(bottom=0)
    ax.set_title(title, loc='left', fontsize=9)
    ax.set_ylabel('relative error [-]')


def _auto_log(ax, ratio=20.0):
    """Log y-scale only if the plotted positive data span more than ``ratio``."""
    lines = [ln.get_ydata() for ln in ax.get_lines()]
    ys = np.concatenate([np.asarray(y, dtype=float) for y in lines]) if lines else np.zeros(0)
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size and ys.max() / ys.min() > ratio:
        ax.set_yscale('log')
