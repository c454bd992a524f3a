"""Benchmark: the consistent adaptation geometry of control-law.md §7.6 on the URDF arms.

    .venv/bin/python bench/bench_consistent.py [--calls N]

For config/ur5e.yaml (6 bodies) and config/panda.yaml (7 bodies) prints the control step as the
controller node calls it, ``UrdfLaw.evaluate(x, ref, thhat)`` followed by ``post_step`` of the
Euler step, with ``adaptation_geometry`` euclidean (today) and consistent (a 10x10 Cholesky
solve per body in evaluate, the step safeguard in post_step), and with
``adaptation_robust: projection``: median and p99 of N individually timed calls [us].
"""

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'bench'))

from bench_urdf import per_call_us  # noqa: E402
from robot_hinf_control.simulation import experiment as E  # noqa: E402
from robot_hinf_control.control.laws import make_law  # noqa: E402

CONFIGS = {'UR5e': 'config/ur5e.yaml', 'Panda': 'config/panda.yaml'}
VARIANTS = {
    'euclidean': {},
    'consistent': {'adaptation_geometry': 'consistent'},
    'euclidean + projection': {'adaptation_robust': 'projection', 'adaptation_bound': 0.1},
    'consistent + projection': {
        'adaptation_geometry': 'consistent',
        'adaptation_robust': 'projection',
        'adaptation_bound': 0.1,
    },
}


def timings(config, changes, calls):
    cfg = E.load_config(os.path.join(ROOT, config))
    _, ctrl_p = E.resolved(cfg)
    law = make_law(dict(ctrl_p, **changes))
    n = law.n
    ref = law.reference(0.7)
    rng = np.random.default_rng(1)
    x = np.concatenate([ref[0] + 0.01 * rng.standard_normal(n), ref[1] + 0.05 * rng.standard_normal(n)])
    th = law.thhat0.copy()

    def step():
        u, rate = law.evaluate(x, ref, th)
        th_new = th + 1e-3 * rate
        law.post_step(th_new)

    for _ in range(200):
        step()
    ev = per_call_us(lambda: law.evaluate(x, ref, th), calls)
    full = per_call_us(step, calls)
    return law, ev, full


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--calls', type=int, default=20000, help='timed calls per variant')
    args = ap.parse_args()
    print(f'load average at start: {os.getloadavg()}', flush=True)
    for arm, config in CONFIGS.items():
        for name, changes in VARIANTS.items():
            law, ev, full = timings(config, changes, args.calls)
            print(
                f'{arm} ({law.n} joints, {law.n_estimates} estimates) {name}: evaluate median '
                f'{ev[0]:.1f} us, p99 {ev[1]:.1f} us; evaluate + Euler + post_step median '
                f'{full[0]:.1f} us, p99 {full[1]:.1f} us',
                flush=True,
            )


if __name__ == '__main__':
    main()
