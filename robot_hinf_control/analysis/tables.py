"""Report tables of several analyses: one row a quantity, one column a run (plain text for
the terminal, Markdown for the docs).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable, Collection, Iterable, Sequence


from .run import CONVERGENCE_FRACTION, NO_ESTIMATES

if TYPE_CHECKING:
    from .evaluate import Analysis


# ------------------------------------------------------------------------------------ table


def _fmt(v, spec='{:.4g}'):
    if v is None:
        return '-'
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple)):
        return ' / '.join(_fmt(x, spec) for x in v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return 'nan'
    if math.isinf(f):
        return 'inf'
    return spec.format(f)


def compact_names(names: Iterable[str]) -> str:
    """Joint names for a table cell: ``panda_joint1..7`` for names that differ only by a
    trailing run of consecutive integers, else the names joined by ', '."""
    names = list(names)
    if len(names) > 2:
        import re

        found = [re.fullmatch(r'(.*?)(\d+)', nm) for nm in names]
        parts = [m for m in found if m is not None]
        if len(parts) == len(found) and len({m.group(1) for m in parts}) == 1:
            nums = [int(m.group(2)) for m in parts]
            if nums == list(range(nums[0], nums[0] + len(nums))):
                return f'{parts[0].group(1)}{nums[0]}..{nums[-1]}'
    return ', '.join(names)


# the cells of table_rows: one function of an Analysis a row


def _cell_window(a):
    return f'[{a.metrics.window[0]:g}, {a.metrics.window[1]:g}] s'


def _cell_residual(a):
    m = a.metrics
    if m.residual_max is None:
        return 'n/a' + (f' ({a.residual_note})' if a.residual_note else '')
    verdict = 'ok' if a.residual_ok else 'VIOLATED'
    return f'{m.residual_max:+.3e} {verdict}'


def _cell_estimate(a, key, spec='{:.4g}'):
    return _fmt(a.estimates[key], spec) if a.estimates else '-'


def _cell_convergence(a):
    if not a.estimates:
        return '-'
    tc = a.estimates['convergence_time']
    return 'not converged' if tc is None else f'{tc:.3g} s'


def _cell_conv_th1(a):
    g = (a.estimates or {}).get('groups', {}).get('th1')
    if not g:
        return '-'
    tc = g['convergence_time']
    return f"{g['error_final_rel']:.3g} / " + ('not converged' if tc is None else f'{tc:.3g} s')


def _cell_rejected(a):
    if a.rejected_inputs is None:
        return '-'
    parts = ', '.join(f'{k} {v}' for k, v in (a.rejected_by_source or {}).items())
    return f'{a.rejected_inputs} ({parts})' if parts else str(a.rejected_inputs)


def _cell_compute(a):
    d = (a.rate or {}).get('diagnostics', {}).get('controller', {})
    if 'compute_time_mean_us' not in d:
        return '-'
    return f"{d['compute_time_mean_us']:.1f} / {d.get('compute_time_max_us', float('nan')):.1f}"


def _cell_missing_topics(a):
    miss = [t for t in a.run.missing if not (t == 'controller/parameter_estimates' and a.law in NO_ESTIMATES)]
    # an offline run has no node diagnostics and no parameter changes: not a defect
    optional = [t for t in miss if t in ('/diagnostics', '/parameter_events')]
    required = [t for t in miss if t not in optional]
    text = ', '.join(required) or 'none'
    return text + (f" (optional, absent: {', '.join(optional)})" if optional else '')


def _cell_rate(a, key, spec='{:.1f}'):
    return _fmt((a.rate or {}).get(key), spec)


def _cell_answered(a):
    lp = a.loop
    if not lp:
        return '-'
    return f"{lp['answered']} / {lp['states']} ({lp['answered_share']:.1%}; {lp['skipped']} skipped)"


def _cell_lag(a):
    lp = a.loop
    if not lp or 'lag_p50' not in lp:
        return '-'
    hist = ' '.join(f'{k}:{v}' for k, v in lp['lag_hist'].items())
    return (
        f"{lp['lag_p50']:.0f} / {lp['lag_p99']:.0f} / {lp['lag_max']}  [{hist}"
        + (f"; unknown {lp['lag_unknown']}" if lp['lag_unknown'] else '')
        + ']'
    )


def _cell_joints(a):
    return compact_names(a.joints) if a.model == 'urdf' else '-'


def _cell_torque_error(a):
    te = (a.estimates or {}).get('model_torque_error')
    return _fmt([te['norm_initial'], te['norm_rms_window']]) if te else '-'


def _cell_consistency(a):
    c = (a.estimates or {}).get('consistency')
    if not c:
        return '-'
    return f"{100 * c['inconsistent_any']:.3g} % / {min(c['min_eigenvalue'].values()):.3g}"


def table_rows(analyses: Sequence[Analysis]) -> list[tuple[str, list[str]]]:
    """[(row title, [cell per analysis])]: the rows of the comparison table."""

    def row(title: str, fn: Callable[[Analysis], str]) -> tuple[str, list[str]]:
        cells = []
        for a in analyses:
            try:
                cells.append(fn(a))
            except Exception:  # noqa: BLE001 - a missing quantity is '-'
                cells.append('-')
        return title, cells

    two = all(len(a.joints) == 2 for a in analyses)
    per_joint = '(j1 / j2)' if two else '(per joint, order of joints)'
    rows = [
        row('plant diverged at [s]', lambda a: '-' if a.diverged_at is None else f'{a.diverged_at:.6g}'),
        row('law', lambda a: a.label),
        row('model', lambda a: a.model_text),
        row('joints', _cell_joints),
        row('samples / duration [s]', lambda a: f'{a.samples} / {a.metrics.duration:g}'),
        row('window', _cell_window),
        row(f'e1 rms all [rad] {per_joint}', lambda a: _fmt(a.metrics.e1_rms)),
        row('e1 max all [rad]', lambda a: _fmt(a.metrics.e1_max)),
        row('e1 rms window [rad]', lambda a: _fmt(a.metrics.e1_rms_window)),
        row('e1 max window [rad]', lambda a: _fmt(a.metrics.e1_max_window)),
        row('e2 rms all [rad/s]', lambda a: _fmt(a.metrics.e2_rms)),
        row('e2 max all [rad/s]', lambda a: _fmt(a.metrics.e2_max)),
        row('e2 rms window [rad/s]', lambda a: _fmt(a.metrics.e2_rms_window)),
        row('e2 max window [rad/s]', lambda a: _fmt(a.metrics.e2_max_window)),
        row(
            '|e1| rms / max window [rad]',
            lambda a: _fmt([a.metrics.e1_norm_rms_window, a.metrics.e1_norm_max_window]),
        ),
        row('effort rms [N m]', lambda a: _fmt(a.metrics.effort_rms)),
        row('effort peak [N m]', lambda a: _fmt(a.metrics.effort_peak)),
        row('L2 ratio ||z||/||w||', lambda a: _fmt(a.metrics.l2_ratio)),
        row('int|z|^2 / int|w|^2', lambda a: _fmt([a.metrics.int_z2, a.metrics.int_w2])),
        row('gamma / V(0)', lambda a: _fmt([a.metrics.gamma, a.metrics.v0])),
        row('residual max R(t)', _cell_residual),
        row('gain changes (restarts)', lambda a: str(max(len(a.segments) - 1, 0))),
        row('estimate error end |th-theta|', lambda a: _cell_estimate(a, 'error_final')),
        row('  relative to start', lambda a: _cell_estimate(a, 'error_final_rel', '{:.3g}')),
        row(f'  converged to {CONVERGENCE_FRACTION:.0%} at', _cell_convergence),
        row('  th1 rel. error / conv.', _cell_conv_th1),
        row('  model torque error |Y(th-theta)| t0 / rms window [N m]', _cell_torque_error),
        row('  samples with a body inconsistent / min eig J(th)', _cell_consistency),
        row('rejected inputs', _cell_rejected),
        row('states answered', _cell_answered),
        row('command lag p50/p99/max [periods]', _cell_lag),
        row(
            'diagnostics rate [Hz]',
            lambda a: (
                ', '.join(f'{k} {v:.1f}' for k, v in (a.rate or {}).get('rate_diagnostics_hz', {}).items())
                or '-'
            ),
        ),
        row('controller compute mean/max [us]', _cell_compute),
        row('loop rate stamps [Hz]', lambda a: _cell_rate(a, 'rate_stamps_hz')),
        row('loop rate recording [Hz]', lambda a: _cell_rate(a, 'rate_log_hz')),
        row('real-time factor', lambda a: _cell_rate(a, 'realtime_factor', '{:.3g}')),
        row('topics missing', _cell_missing_topics),
        row(
            'samples lost (recorder count)',
            lambda a: (
                '-'
                if a.recorder_losses is None
                else (
                    ', '.join(
                        f"{t.strip('/')} {d['lost']}"
                        for t, d in sorted(a.recorder_losses.items())
                        if d.get('lost')
                    )
                    or '0'
                )
            ),
        ),
        row(
            'stamp gaps / missing samples',
            lambda a: f"{(a.rate or {}).get('stamp_gaps', 0)} / {(a.rate or {}).get('missing_samples', 0)}",
        ),
    ]
    optional = {
        '  th1 rel. error / conv.',
        'joints',
        '  model torque error |Y(th-theta)| t0 / rms window [N m]',
        'diagnostics rate [Hz]',
        '  samples with a body inconsistent / min eig J(th)',
        'controller compute mean/max [us]',
        'plant diverged at [s]',
        'states answered',
        'command lag p50/p99/max [periods]',
        'samples lost (recorder count)',
    }
    rows = [r for r in rows if r[0] not in optional or any(c != '-' for c in r[1])]
    return rows


def format_table(analyses: Sequence[Analysis], names: Sequence[str] | None = None) -> str:
    """ONE plain-text table, one column per run."""
    rows = table_rows(analyses)
    heads = names or [a.name for a in analyses]
    w0 = max(len(r[0]) for r in rows)
    widths = [max(len(h), *(len(r[1][i]) for r in rows)) for i, h in enumerate(heads)]
    sep = '  '
    lines = [' ' * w0 + sep + sep.join(h.ljust(wd) for h, wd in zip(heads, widths))]
    lines.append('-' * len(lines[0]))
    for title, cells in rows:
        lines.append(title.ljust(w0) + sep + sep.join(c.ljust(wd) for c, wd in zip(cells, widths)))
    return '\n'.join(line.rstrip() for line in lines)


def markdown_table(
    analyses: Sequence[Analysis], names: Sequence[str] | None = None, rows: Collection[str] | None = None
) -> str:
    """The same table in GitHub markdown (README)."""
    all_rows = table_rows(analyses)
    if rows is not None:
        all_rows = [r for r in all_rows if r[0] in rows]
    heads = names or [a.label for a in analyses]
    out = ['| | ' + ' | '.join(heads) + ' |', '|---|' + '---|' * len(heads)]
    for title, cells in all_rows:
        out.append(f'| {title.strip()} | ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
    return '\n'.join(out)
