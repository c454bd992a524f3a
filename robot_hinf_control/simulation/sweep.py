"""Parameter sweeps: every combination of the swept values, one bag each, and the
attenuation curve (``run_experiment --sweep``).

Theorem 1/2 bound (control-law.md (D) integrated over [0, T]):

    int|z|^2 <= gamma^2 int|w|^2 + V(0) - V(T) <= gamma^2 int|w|^2 + V(0),

so the measured ratio ||z||/||w|| = sqrt(int|z|^2 / int|w|^2) obeys

    ratio <= sqrt(gamma^2 + V(0) / int|w|^2)                                  (B)

which is the line ratio = gamma when the run starts with zero error and exact estimates
(q(0) = qd(0), q'(0) = qd'(0), thhat(0) = theta: V(0) = 0). :func:`l2_bound` computes (B);
``slack`` adds the sampled-data tolerance of the residual (§6.1, 1e-3 max(V(0), 1)) to V(0).

A sweep key is ``node.param`` (``sim.``/``controller.`` prefix) or a bare parameter name,
looked up in the controller table first, then the sim's (``gamma``, ``law``,
``adaptation_gain``, ``disturbance.scale``, ...).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

from .. import params as P
from .._types import Params

if TYPE_CHECKING:
    from ..analysis.evaluate import Analysis

NODES = ('sim', 'controller', 'recorder')


def l2_bound(gamma: float, v0: float | None, int_w2: float | None, slack: float = 0.0) -> float:
    """(B): the largest ||z||/||w|| Theorems 1/2 allow, sqrt(gamma^2 + (V(0) + slack)/int|w|^2)."""
    if int_w2 is None or not int_w2 > 0:
        return math.inf
    return math.sqrt(gamma**2 + max(float(v0 or 0.0) + slack, 0.0) / int_w2)


THEOREM_LAWS = ('adaptive_hinf', 'elastic_adaptive_hinf', 'computed_torque_hinf')


def bound_of(analysis: Analysis, with_tolerance: bool = True) -> float:
    """(B) for an :class:`analysis.Analysis`; inf for laws without the guarantee (Slotine-Li,
    PD, computed torque: the theorem says nothing about them) or without a storage function."""
    m = analysis.metrics
    if m.v0 is None or m.gamma is None or analysis.law not in THEOREM_LAWS:
        return math.inf
    slack = analysis.residual_tolerance or 0.0 if with_tolerance else 0.0
    return l2_bound(m.gamma, m.v0, m.int_w2, slack)


def resolve_key(key: str) -> tuple[str, str]:
    """'gamma' -> ('controller', 'gamma'); 'sim.disturbance.scale' -> ('sim', 'disturbance.scale')."""
    node, dot, rest = key.partition('.')
    if dot and node in NODES:
        names = {p.name for p in P.TABLES[node]}
        if rest not in names:
            raise ValueError(f"sweep key '{key}': {node} has no parameter '{rest}'")
        return node, rest
    for node in ('controller', 'sim'):
        if key in {p.name for p in P.TABLES[node]}:
            return node, key
    raise ValueError(f"sweep key '{key}' is neither NODE.PARAM nor a controller/sim parameter")


def _text(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return ','.join(_text(x) for x in v)
    if isinstance(v, float):
        return f'{v:g}'
    return str(v)


def point_name(point: Mapping[str, Any]) -> str:
    """Folder name of a sweep point, e.g. ``gamma=0.1_law=pd`` (filesystem-safe)."""
    parts = [
        f'{k.split(".", 1)[1] if k.split(".", 1)[0] in NODES else k}={_text(v)}' for k, v in point.items()
    ]
    return re.sub(r'[^A-Za-z0-9_.,=+-]', '_', '_'.join(parts)) or 'point'


def combinations(sweeps: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Cartesian product of ``{key: [values]}`` -> list of {key: value} (order kept)."""
    keys = list(sweeps)
    for k in keys:
        if not isinstance(sweeps[k], (list, tuple)) or not sweeps[k]:
            raise ValueError(f"sweep '{k}' needs a non-empty list of values")
    return [dict(zip(keys, vals)) for vals in itertools.product(*(sweeps[k] for k in keys))]


def _merge(overrides: Mapping[str, Params] | None, point: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    out = {n: dict((overrides or {}).get(n, {})) for n in NODES}
    for key, value in point.items():
        node, name = resolve_key(key)
        out[node][name] = value
    return out


def _run_one(
    config_path: str,
    folder: str,
    offline: bool,
    duration: float | None,
    overrides: Mapping[str, Params],
    variant: str,
) -> str:
    from . import experiment as X

    if hasattr(X, 'run'):
        return X.run(
            config_path, folder, offline=offline, duration=duration, overrides=overrides, variant=variant
        )
    if offline:
        return X.run_offline(config_path, folder, duration, overrides, variant)[0]
    from ..launch import run_graph

    return run_graph(config_path, folder, duration=duration, overrides=overrides)


def run_sweep(
    config_path: str,
    sweeps: Mapping[str, Sequence[Any]],
    output_dir: str,
    offline: bool = True,
    duration: float | None = None,
    overrides: Mapping[str, Params] | None = None,
    variant: str = 'sampled',
    out: Callable[[str], Any] = print,
    plot: bool = True,
) -> list[tuple[dict[str, Any], str]]:
    """Run every combination of ``sweeps`` ({key: [values]}); returns [(point, bag folder)].

    Each bag is kept under ``output_dir/<point-name>/``. Prints the comparison table and the
    attenuation table (measured ratio, bound (B), late-window error), writes
    ``output_dir/sweep.json`` and, with ``plot``, ``output_dir/attenuation.png``.
    """
    from ..analysis import bag_runs as A
    from ..analysis.tables import format_table

    points = combinations(sweeps)
    for key in sweeps:
        resolve_key(key)
    os.makedirs(output_dir, exist_ok=True)
    results: list[tuple[dict[str, Any], str]] = []
    analyses: list[Analysis] = []
    for i, point in enumerate(points, 1):
        name = point_name(point)
        folder = os.path.join(output_dir, name)
        out(f'[{i}/{len(points)}] {name}')
        bag = _run_one(config_path, folder, offline, duration, _merge(overrides, point), variant)
        results.append((point, bag))
        analyses.append(A.analyze_bag(bag))
    names = [point_name(p) for p, _ in results]
    out(format_table(analyses, names))
    rows = attenuation_points(results, analyses)
    out('')
    out(format_attenuation(rows))
    with open(os.path.join(output_dir, 'sweep.json'), 'w') as f:
        json.dump(
            {
                'config': os.fspath(config_path),
                'sweeps': sweeps,
                'points': rows,
                'bags': {n: a.as_dict() for n, a in zip(names, analyses)},
            },
            f,
            indent=1,
            default=str,
        )
    if plot and rows:
        from ..analysis.figures import fig_attenuation

        path = fig_attenuation(rows, os.path.join(output_dir, 'attenuation.png'))
        out(f'attenuation curve: {path}')
    return results


def attenuation_points(
    results: Sequence[tuple[Mapping[str, Any], str]], analyses: Sequence[Analysis]
) -> list[dict[str, Any]]:
    """One dict per point: gamma, measured l2_ratio, bound (B), e1_window, V(0), series."""
    rows: list[dict[str, Any]] = []
    for (point, bag), a in zip(results, analyses):
        m = a.metrics
        others = {k: v for k, v in point.items() if resolve_key(k) != ('controller', 'gamma')}
        series = ', '.join(f'{k}={_text(v)}' for k, v in others.items())
        rows.append(
            {
                'point': {k: v for k, v in point.items()},
                'bag': os.fspath(bag),
                'series': series or a.label.split(' γ=')[0],
                'law': a.law,
                'gamma': m.gamma,
                'l2_ratio': m.l2_ratio,
                'bound': bound_of(a),
                'bound_exact': bound_of(a, with_tolerance=False),
                'v0': m.v0,
                'int_w2': m.int_w2,
                'e1_window': m.e1_norm_rms_window,
                'e1_window_max': m.e1_norm_max_window,
                'residual_max': m.residual_max,
                'residual_ok': a.residual_ok,
                'under_bound': bool(m.l2_ratio <= bound_of(a)),
            }
        )
    return rows


def format_attenuation(rows: Sequence[Mapping[str, Any]]) -> str:
    lines = [
        'attenuation: measured ||z||/||w|| against the bound sqrt(gamma^2 + V(0)/int|w|^2)',
        f'{"point":40s} {"gamma":>8s} {"ratio":>10s} {"bound":>10s} {"V(0)":>10s} '
        f'{"|e1| rms win":>12s}  verdict',
    ]
    for r in rows:
        name = point_name(r['point'])
        v0 = '-' if r['v0'] is None else f"{r['v0']:.4g}"
        verdict = 'no guarantee' if math.isinf(r['bound']) else ('under' if r['under_bound'] else 'ABOVE')
        bound = '-' if math.isinf(r['bound']) else f"{r['bound']:.4g}"
        lines.append(
            f"{name:40s} {r['gamma']:8.4g} {r['l2_ratio']:10.4g} {bound:>10s} "
            f"{v0:>10s} {r['e1_window']:12.4g}  {verdict}"
        )
    return '\n'.join(lines)
