"""PNG figures of one or several runs, like the paper's Figs. 1-4, plus estimates and R(t).

Every figure overlays the runs given (one colour per run, the legend is each run's law and
gains, :func:`analysis.run.law_label`); time is stamp time in seconds, units are on every axis.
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
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402,F401
import numpy as np  # noqa: E402

from .estimate_figures import fig_estimates
from .plotting import (
    COLORS,
    DPI,
    STYLE,
    _finish,
    _grid_joints,
    _grid_time_axes,
    _has_positive,
    _joint_grid,
    _joints,
    _labels,
    _log_floor,
    _log_ticks,
    _plot,
    _relative_time,
    _shade,
    _shade_handle,
    _spans,
    _time_axes,
    _title,
)

if TYPE_CHECKING:
    from .evaluate import Analysis


FIGURE_FILES = (
    'fig1_disturbance.png',
    'fig2_control.png',
    'fig3_position_error.png',
    'fig4_velocity_error.png',
    'estimates.png',
    'residual.png',
)


# ------------------------------------------------------------------------- the figures


def fig_disturbance(analyses: Sequence[Analysis], path: str) -> str:
    """Fig. 1: disturbances per joint [N m]."""
    if _grid_joints(analyses) is not None:
        return _per_joint_grid(
            analyses,
            path,
            lambda a: a.run.w,
            'w [N m]',
            'Fig. 1: disturbances',
            _grid_joints(analyses),
            shade=False,
        )
    elastic = any(a.run.elastic for a in analyses)
    with plt.rc_context(STYLE):
        if elastic:
            fig, axes = plt.subplots(2, 2, figsize=(10, 5.2), sharex=True)
            names = [
                ('w1 link 1 [N m]', 0),
                ('w1 link 2 [N m]', 1),
                ('w2 motor 1 [N m]', 2),
                ('w2 motor 2 [N m]', 3),
            ]
        else:
            fig, axes = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True)
            names = [('w joint 1 [N m]', 0), ('w joint 2 [N m]', 1)]
        flat = np.atleast_1d(axes).ravel()
        labels = _labels(analyses)
        drawn = False
        shown: list[Any] = []
        for i, a in enumerate(analyses):
            w = a.run.w
            if w is None:
                continue
            same = [
                k
                for k, (t0, w0) in enumerate(shown)
                if w0.shape == w.shape and np.array_equal(t0, a.run.t_ns) and np.allclose(w0, w)
            ]
            if same:
                continue  # identical disturbance: drawn once
            shown.append((a.run.t_ns, w))
            if (
                len(analyses) > 1
                and i == 0
                and all(
                    b.run.w is not None
                    and b.run.w.shape == w.shape
                    and b.run.t_ns.size == w.shape[0]
                    and np.allclose(b.run.w, w)
                    for b in analyses
                )
            ):
                labels = ['all runs (identical)'] + labels[1:]
            for ax, (name, col) in zip(flat, names):
                if col < w.shape[1]:
                    _plot(
                        ax, a.run.t, w[:, col], COLORS[i % 10], labels[i], ls='-' if len(shown) == 1 else '--'
                    )
                    drawn = True
        for ax, (name, _) in zip(flat, names):
            ax.set_ylabel(name)
            if not drawn:
                ax.text(0.5, 0.5, 'no disturbance recorded', transform=ax.transAxes, ha='center')
        _time_axes(axes if elastic else axes[:, None], 1)
        _title(fig, 'Fig. 1: disturbances', analyses)
        return _finish(fig, path, flat[0])


def _per_joint_grid(analyses, path, series, ylabel, title, names, log_norm_label=None, shade=True):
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
        own = _joints(analyses[0])  # a two-joint URDF arm with other names: its names
        for j in range(2):
            axes[j].set_ylabel(
                f'{ylabel} {side} {j + 1}' if own == ('joint1', 'joint2') else f'{ylabel} {own[j]}'
            )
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


def fig_control(analyses: Sequence[Analysis], path: str) -> str:
    """Fig. 2: control inputs [N m] (the command computed at each sample)."""
    return _per_joint_figure(analyses, path, lambda a: a.run.u, 'u [N m]', 'Fig. 2: control inputs')


def fig_position_error(analyses: Sequence[Analysis], path: str) -> str:
    """Fig. 3: position errors e1 = q - qd [rad]."""
    return _per_joint_figure(
        analyses, path, lambda a: a.run.e1, 'e1 [rad]', 'Fig. 3: position errors', '|e1| [rad] (log)'
    )


def fig_velocity_error(analyses: Sequence[Analysis], path: str) -> str:
    """Fig. 4: velocity errors e2 = q' - qd' [rad/s]."""
    return _per_joint_figure(
        analyses, path, lambda a: a.run.e2, 'e2 [rad/s]', 'Fig. 4: velocity errors', '|e2| [rad/s] (log)'
    )


def fig_residual(analyses: Sequence[Analysis], path: str) -> str:
    """R(t) = V(t) - V(t0) + int|z|^2 - gamma^2 int|w|^2 (§5); <= 0 is what Theorems 1/2 promise."""
    labels = _labels(analyses)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 1, figsize=(8, 5.4), sharex=True, gridspec_kw={'height_ratios': [2, 1]})
        missing = []
        maxima = []
        tol = None
        for i, a in enumerate(analyses):
            r = a.metrics.residual
            if r is None:
                missing.append(f'{labels[i]}: {a.residual_note or "n/a"}')
                continue
            fin = np.isfinite(r)  # decimated estimates: R only where they were published
            _plot(axes[0], a.run.t[fin], r[fin], COLORS[i % 10], labels[i])
            tol = max(tol or 0.0, a.residual_tolerance or 0.0)
            for s in a.segments[1:]:
                if 't_start' in s and 'error' not in s:
                    axes[0].axvline(s['t_start'], color=COLORS[i % 10], ls=':', lw=0.8)
            k = int(np.nanargmax(r))
            axes[0].plot(a.run.t[k], r[k], 'o', color=COLORS[i % 10], ms=5)
            maxima.append(
                (
                    COLORS[i % 10],
                    f"max R = {r[k]:+.3g} at t = {a.run.t[k]:.3g} s  "
                    f"({'ok' if a.residual_ok else 'VIOLATED'})",
                )
            )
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
            axes[0].axhspan(
                0, tol, color='tab:green', alpha=0.12, lw=0, label=f'tolerance 1e-3·max(V(0),1) = {tol:.2g}'
            )
            # the band must not set the scale: show it up to 15 % of the data range above 0
            axes[0].set_ylim(lo, max(hi, min(tol, 0.15 * span)) + 0.05 * span)
        axes[0].set_ylabel('R(t) [J]  (unit weights)')
        axes[0].set_title(
            'dissipation residual: V(t) - V(0) + ∫|z|² - γ²∫|w|²  (must stay ≤ 0; '
            'dotted: gain change, restart)',
            loc='left',
            fontsize=9,
        )
        maxima += [('0.35', f'no residual: {text}') for text in missing]
        for m, (col, text) in enumerate(maxima):
            axes[0].text(
                0.99,
                0.97 - 0.075 * m,
                text,
                transform=axes[0].transAxes,
                ha='right',
                va='top',
                fontsize=8,
                color=col,
                bbox=dict(facecolor='white', edgecolor='none', alpha=0.8, pad=1),
            )
        if _has_positive(axes[1]):
            axes[1].set_yscale('log')
            _log_ticks(axes[1])
        axes[1].set_ylabel('running ||z||/||w|| [-]')
        axes[1].set_title(
            'running L2 ratio sqrt(∫|z|²/∫|w|²), from 1 % of ∫|w|²  (dashed: γ)', loc='left', fontsize=9
        )
        axes[1].set_xlabel('t [s]')
        _title(fig, 'Dissipation inequality (D)', analyses)
        return _finish(fig, path, axes)


def fig_elastic_motor(analyses: Sequence[Analysis], path: str) -> str | None:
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


def make_figures(analyses: Iterable[Analysis], out_dir: str) -> list[str]:
    """Write every figure for ``analyses`` (a list of analysis.Analysis) into ``out_dir``."""
    os.makedirs(out_dir, exist_ok=True)
    runs: list[Analysis] = _relative_time(list(analyses))
    out = [
        fig_disturbance(runs, os.path.join(out_dir, 'fig1_disturbance.png')),
        fig_control(runs, os.path.join(out_dir, 'fig2_control.png')),
        fig_position_error(runs, os.path.join(out_dir, 'fig3_position_error.png')),
        fig_velocity_error(runs, os.path.join(out_dir, 'fig4_velocity_error.png')),
        fig_estimates(runs, os.path.join(out_dir, 'estimates.png')),
        fig_residual(runs, os.path.join(out_dir, 'residual.png')),
    ]
    m = fig_elastic_motor(runs, os.path.join(out_dir, 'elastic_motor.png'))
    if m:
        out.append(m)
    return out


def fig_attenuation(
    points: Sequence[Mapping[str, Any]], path: str, title: str = 'Attenuation: measured L2 ratio against γ'
) -> str:
    """Sweep curve. ``points``: dicts with gamma, l2_ratio, bound (sqrt(gamma^2 + V(0)/int|w|^2)),
    e1_window (|e1| rms over the late window) and series (text of the other swept values)."""
    fmt = matplotlib.ticker.FuncFormatter(lambda v, _: f'{v:g}')
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
        series: dict[str, list[Mapping[str, Any]]] = {}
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
            axes[0].plot(
                g, [p['l2_ratio'] for p in pts], 'o-', color=col, label=f'{lab}: measured ||z||/||w||'
            )
            b = np.array([p['bound'] for p in pts], dtype=float)
            if np.any(np.isfinite(b) & (np.abs(b - g) > 0.01 * g)):
                axes[0].plot(
                    g, b, 'v--', color=col, ms=5, lw=0.8, label=f'{lab}: bound sqrt(γ² + V(0)/∫|w|²)'
                )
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
