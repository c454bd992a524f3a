"""Regenerate docs/figures/: the paper's rigid scenario under adaptive_hinf, slotine_li and pd.

    PYTHONPATH=. python scripts/make_figures.py [--out docs/figures] [--keep-bags DIR]

Runs offline (sampled variant, what the nodes do) config/paper_rigid.yaml,
config/baseline_slotine_li.yaml and config/baseline_pd.yaml with and without the disturbance,
analyses the disturbed bags with analyze_bag's code, and writes into --out:

* fig1_disturbance.png ... residual.png: the analyze_bag --plots figures of the three laws;
* attenuation.png: the gamma sweep (0.1, 0.3, 1) of adaptive_hinf from zero initial error
  (q'(0) = qd'(0) = 0.2 rad/s) with exact and with the paper's initial estimates, against the
  bound sqrt(gamma^2 + V(0)/int|w|^2);
* elastic/*.png: the same figures for the elastic arm (Theorem 2 vs motor-side PD, with the
  motor positions and the joint deflections);
* panda/*.png: the figures of a URDF arm, the Franka Panda of config/panda.yaml (7 joints, 70
  estimates; Theorem 1 vs Slotine-Li and PD), one panel per joint;
* README_table.md: the metrics tables for the README (control-law.md §6.3 / §6.4 columns,
  plus the attenuation table).
"""

import argparse
import os
import shutil
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

LAWS = [
    ('adaptive_hinf', 'config/paper_rigid.yaml', None),
    ('slotine_li', 'config/baseline_slotine_li.yaml', None),
    ('pd', 'config/baseline_pd.yaml', None),
]
ELASTIC = [
    ('elastic_adaptive_hinf', 'config/elastic.yaml', None),
    ('motor_pd', 'config/elastic.yaml', {'controller': {'law': 'motor_pd'}}),
]
PANDA = [
    ('adaptive_hinf', 'config/panda.yaml', None),
    ('slotine_li', 'config/panda.yaml', {'controller': {'law': 'slotine_li'}}),
    ('pd', 'config/panda.yaml', {'controller': {'law': 'pd'}}),
]
NO_W = {'sim': {'disturbance.profile': 'none'}}


def l2_inc(a_w, a_0):
    """L2inc = sqrt(int|z_w - z_0|^2 / int|w|^2) (§6.1): the disturbance-induced part."""
    import numpy as np
    from robot_hinf_control.analysis.metrics import cumulative_trapezoid

    rw, r0 = a_w.run, a_0.run
    assert np.array_equal(rw.t_ns, r0.t_ns)
    dz = np.sum((rw.e1 - r0.e1) ** 2 + (rw.e2 - r0.e2) ** 2, axis=1)
    return float(np.sqrt(cumulative_trapezoid(dz, rw.t)[-1] / a_w.metrics.int_w2))


def run_laws(laws, work):
    """Offline runs with and without w; returns (analyses with w, analyses without)."""
    from robot_hinf_control.analysis import bag_runs as A
    from robot_hinf_control.simulation import experiment as X

    rows_w, rows_0 = [], []
    for name, cfg, ov in laws:
        bag_w = os.path.join(work, name)
        bag_0 = os.path.join(work, name + '_no_w')
        ov0 = X.merge(X.merge({}, ov), NO_W)
        for bag, o in ((bag_w, ov), (bag_0, ov0)):
            if os.path.isdir(bag):
                shutil.rmtree(bag)
            X.run_offline(os.path.join(ROOT, cfg), bag, None, o)
        rows_w.append(A.analyze_bag(bag_w))
        rows_0.append(A.analyze_bag(bag_0))
    return rows_w, rows_0


def table(rows_w, rows_0):
    head = (
        '| controller | rms / max \\|e1\\|, 5-10 s, with w [rad] | rms / max \\|e1\\|, w = 0 [rad] '
        '| rms e1 per joint, with w [rad] | L2 | L2inc | max residual R | peak \\|u\\| [N m] '
        '| effort rms [N m] | estimate error at 10 s (rel.) |'
    )
    lines = [head, '|' + '---|' * head.count(' | ') + '---|']
    for a, b in zip(rows_w, rows_0):
        m, m0 = a.metrics, b.metrics
        if m.residual_max is None:
            resid = 'n/a (no V)'
        else:
            val = '0' if m.residual_max == 0 else f'{m.residual_max:+.3g}'
            resid = f"{val} ({'ok' if a.residual_ok else '**violated**'})"
        est = (
            '-'
            if not a.estimates
            else f"{a.estimates['error_final']:.3g} ({a.estimates['error_final_rel']:.2f})"
        )
        lines.append(
            f'| {a.label} | {m.e1_norm_rms_window:.4f} / {m.e1_norm_max_window:.4f} '
            f'| {m0.e1_norm_rms_window:.4f} / {m0.e1_norm_max_window:.4f} '
            f'| {m.e1_rms_window[0]:.4f}, {m.e1_rms_window[1]:.4f} | {m.l2_ratio:.4f} '
            f'| {l2_inc(a, b):.4f} | {resid} | {m.effort_peak_abs:.0f} '
            f'| {m.effort_rms[0]:.1f}, {m.effort_rms[1]:.1f} | {est} |'
        )
    return '\n'.join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--out', default=os.path.join(ROOT, 'docs', 'figures'))
    ap.add_argument('--keep-bags', metavar='DIR', help='write the bags here and keep them')
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use('Agg')
    from robot_hinf_control.analysis import bag_runs as A
    from robot_hinf_control.analysis.tables import format_table
    from robot_hinf_control.simulation import sweep as S
    from robot_hinf_control.analysis.figures import make_figures

    work = args.keep_bags or tempfile.mkdtemp(prefix='make_figures_')
    os.makedirs(args.out, exist_ok=True)
    try:
        rows_w, rows_0 = run_laws(LAWS, work)
        paths = make_figures(rows_w, args.out)
        el_w, el_0 = run_laws(ELASTIC, os.path.join(work, 'elastic'))
        el_paths = make_figures(el_w, os.path.join(args.out, 'elastic'))
        pa_w, _ = run_laws(PANDA, os.path.join(work, 'panda'))
        make_figures(pa_w, os.path.join(args.out, 'panda'))
        lines = []
        sweep_dir = os.path.join(work, 'sweep')
        if os.path.isdir(sweep_dir):
            shutil.rmtree(sweep_dir)
        results = S.run_sweep(
            os.path.join(ROOT, 'config/paper_rigid.yaml'),
            {'gamma': [0.1, 0.3, 1.0], 'initial_estimate_scale': [1.0, 0.5]},
            sweep_dir,
            overrides={'sim': {'initial_velocities': [0.2, 0.2]}},
            out=lines.append,
        )
        shutil.copy(os.path.join(sweep_dir, 'attenuation.png'), os.path.join(args.out, 'attenuation.png'))
        paths.append(os.path.join(args.out, 'attenuation.png'))
        analyses = [A.analyze_bag(bag) for _, bag in results]
        att = S.attenuation_points(results, analyses)
        doc = [
            '<!-- generated by scripts/make_figures.sh; do not edit by hand -->',
            '### Paper scenario (rigid arm, control-law.md §6.2/§6.3), offline, sampled at 1 kHz',
            '',
            'gamma = 0.1, beta1 = 3, alpha2 = 1.5, alpha3 = 1, Gamma = 200 I, estimates start at '
            'theta/2, arm at rest at q = 0, 10 s, the `paper` disturbance; PD with the linear '
            'gains of the H-inf law. Window = last 5 s. The residual R(t) of Theorem 1 is scored '
            'for all three laws with the gamma = 0.1 storage function (tolerance 1e-3 max(V(0), 1)).',
            '',
            table(rows_w, rows_0),
            '',
            '### Attenuation (adaptive_hinf, q(0) = qd(0), q\'(0) = qd\'(0))',
            '',
            '| gamma | initial estimates | V(0) | measured L2 ratio | bound sqrt(gamma^2 + V(0)/int\\|w\\|^2) '
            '| rms \\|e1\\| 5-10 s [rad] |',
            '|---|---|---|---|---|---|',
        ]
        for r in sorted(att, key=lambda r: (-r['point']['initial_estimate_scale'], r['gamma'])):
            init = 'exact' if r['point']['initial_estimate_scale'] == 1.0 else 'theta/2 (paper)'
            doc.append(
                f"| {r['gamma']:g} | {init} | {r['v0']:.3g} | {r['l2_ratio']:.4f} "
                f"| {r['bound']:.4f} | {r['e1_window']:.4f} |"
            )
        doc += [
            '',
            '### Elastic joints (Theorem 2, control-law.md §6.4), offline, sampled at 1 kHz',
            '',
            'config/elastic.yaml: gamma = 1, c3 = 100, c4 = 0.1, alpha4 = 30, alpha5 = 0.015, '
            'G = (200, 200, 1, 1, 1, 1), all 105 estimates start at theta/2, k = 1000 N m/rad, '
            'J = 0.5 kg m^2, the `paper` disturbance on links (w1) and motors (w2). motor_pd: PD on '
            'the motor side with gravity compensation from the (here exact) nominal model, at its '
            'default gains Kp = 1000 N m/rad (the joint stiffness), Kd = 60 (with the H-inf linear '
            'gains Kp = 40.5, Kd = 27 the arm falls over). It knows the exact gravity model, which '
            'Theorem 2 must learn from theta/2: it wins with w, loses without. adaptive_hinf, the rigid law '
            'applied to the elastic arm, diverges within 0.4 s. The estimate error is dominated by the '
            '71 monomials th5 (G5 = 1: they hardly move); no estimate converges on this '
            'single-sine reference (no persistent excitation), nor does it need to.',
            '',
            table(el_w, el_0),
            '',
            'Figures: '
            + ', '.join(f'`{os.path.basename(p)}`' for p in paths)
            + '; elastic: '
            + ', '.join(f'`elastic/{os.path.basename(p)}`' for p in el_paths),
            '',
        ]
        with open(os.path.join(args.out, 'README_table.md'), 'w') as f:
            f.write('\n'.join(doc))
        print(format_table(rows_w, [a.law for a in rows_w]))
        print('\n'.join(doc))
        print('wrote', ', '.join(paths + el_paths))
    finally:
        if not args.keep_bags:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    main()
