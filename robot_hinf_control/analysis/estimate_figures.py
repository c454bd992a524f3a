"""estimates.png: the estimates against their true values (rigid: a1..a5; Theorem 2: th1.*,
th2.* and the normalized error norms of th3..th6); URDF arms: masses per body, per-body
normalized error, model torque error Y(thhat - theta) per joint (:func:`_fig_estimates_urdf`
says why).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402,F401
import numpy as np  # noqa: E402
from .plotting import (
    COLORS,
    RUN_STYLES,
    STYLE,
    _auto_log,
    _convergence_axes,
    _finish,
    _joints,
    _labels,
    _log_ticks,
    _palette,
    _plot,
    _title,
)

if TYPE_CHECKING:
    from .evaluate import Analysis


def _estimate_columns(a):
    """(labels, index) of the estimates to draw against truth individually."""
    labs = list(a.run.labels)
    if any(lab.startswith('th') for lab in labs):
        idx = [i for i, lab in enumerate(labs) if lab.startswith(('th1.', 'th2.'))]
    else:
        idx = list(range(len(labs)))
    return [labs[i] for i in idx], idx


def fig_estimates(analyses: Sequence[Analysis], path: str) -> str:
    """Estimates against their true values (dashed black)."""
    with_est = [(i, a) for i, a in enumerate(analyses) if a.run.thhat is not None and a.run.labels]
    labels = _labels(analyses)
    with plt.rc_context(STYLE):
        if not with_est:
            fig, ax = plt.subplots(figsize=(6, 2.5))
            ax.text(
                0.5,
                0.5,
                'no adaptive estimates in these runs\n(' + '; '.join(labels) + ')',
                ha='center',
                va='center',
                transform=ax.transAxes,
            )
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
        npanel = len(names) + 1  # + the error-norm panel
        ncol = 2 if npanel <= 6 else 3
        nrow = int(np.ceil(npanel / ncol))
        fig, axes = plt.subplots(
            nrow, ncol, figsize=(4.2 * ncol, 2.1 * nrow + 0.8), sharex=True, squeeze=False
        )
        flat = axes.ravel()
        for p, lab in enumerate(names):
            ax = flat[p]
            truth = None
            for i, a in with_est:
                labs = list(a.run.labels)
                if lab in labs:
                    assert a.run.thhat is not None  # with_est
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
                    assert a.run.thhat is not None  # with_est
                    err = np.linalg.norm(a.run.thhat[:, cols] - theta, axis=1) / np.linalg.norm(theta)
                    _plot(
                        ax,
                        a.run.t,
                        err,
                        COLORS[i % 10],
                        f'{g} ({len(cols)})' if i == with_est[0][0] else None,
                        ls=styles[s % 4],
                    )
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
        named = set()  # (panel, name) already in a legend: the first run drawing it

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
                cols = [
                    k
                    for k, lab in enumerate(labs)
                    if lab.rpartition('.')[0] == b and lab in true and np.isfinite(true[lab])
                ]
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
        ax_m.set_title('mass estimates / true mass, per body  (dashed: true)', loc='left', fontsize=9)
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
            ax_t.text(0.5, 0.5, 'no true parameters: not computed', transform=ax_t.transAxes, ha='center')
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


def _estimate_unit(lab):
    base = lab.split('.', 1)[-1]
    return {
        'a1': 'a1 [kg m²]',
        'a2': 'a2 [kg m²]',
        'a3': 'a3 [kg m²]',
        'a4': 'a4 [N m]',
        'a5': 'a5 [N m]',
        'k1': 'k1 [N m/rad]',
        'k2': 'k2 [N m/rad]',
    }.get(base, base)
