"""Benchmark: Theorem 2 control step and the offline 10 s elastic scenario (issue 4 targets:
<= 100 us per step, 10 s scenario >= 5x faster than real time).

    .venv/bin/python bench/bench_elastic_step.py

Prints: the step as a node calls it (Python -> numba kernel, preallocated buffers), the same
step inside a compiled loop (amortized), the post-step map onto D, and the whole 10 s / 1 kHz
scenario of config/elastic.yaml in the continuous-time variant of the shared simulator (RK4,
law in every stage = 4 law evaluations per step), plain and in the verification mode
(slack=True: the slack S of §5 in the RK4 state, one more law evaluation per stage for its
intermediates, then the storage function V at every sample for R(t) and |R + S|), best of
several repetitions after a warm-up (numba's cache is warm after the first run on a machine).
"""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from timing import best  # noqa: E402
from robot_hinf_control.control import elastic_law as E  # noqa: E402
from robot_hinf_control.simulation.experiment import load_config, resolved  # noqa: E402
from robot_hinf_control.jit import kernel  # noqa: E402
from robot_hinf_control.control.laws import make_law  # noqa: E402
from robot_hinf_control.analysis.metrics import dissipation_residual  # noqa: E402
from robot_hinf_control.model.plant import make_plant  # noqa: E402
from robot_hinf_control.simulation.simulate import simulate  # noqa: E402
from robot_hinf_control.control.storage import storage_series  # noqa: E402

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config', 'elastic.yaml')


@kernel
def _loop(n, x, ref, th, gains, const, u, thd):
    acc = 0.0
    for i in range(n):
        x[0] = 1e-9 * i  # defeat loop-invariant hoisting
        E.elastic_adaptive_hinf_kernel(x, ref, th, gains, const, u, thd)
        acc += u[0]
    return acc


def configured(disturb):
    cfg = load_config(CONFIG)
    if not disturb:
        cfg['sim']['disturbance.profile'] = 'none'
    s, c = resolved(cfg, 10.0)
    return make_plant(s), make_law(c)


def verification_run(plant, law):
    """Continuous run with the slack, V at every sample, max R and max |R + S| (§5)."""
    res = simulate(plant, law, 10.0, 'continuous', slack=True)
    v = storage_series(law, res.x, res.ref, res.thhat, plant.p)
    r = dissipation_residual(v, res.iz, res.iw, law.gamma)
    return float(np.max(r)), float(np.max(np.abs(r + res.slack)))


def main():
    plant, law = configured(True)
    gains, const = law.gains, law.const
    th = law.thhat0.copy()
    x = np.array([0.01, -0.02, 0.1, 0.2, 0.13, 0.02, 0.1, -0.1])
    ref = law.reference(0.3)
    u = np.empty(2)
    thd = np.empty(105)

    t0 = time.perf_counter()
    E.elastic_adaptive_hinf_kernel(x, ref, th, gains, const, u, thd)
    _loop(10, x, ref, th, gains, const, u, thd)
    simulate(plant, law, 0.01, 'continuous')
    verification_run(plant, law)
    print(f'warm-up (compile or cache load): {time.perf_counter() - t0:.2f} s')

    n = 20000

    def node_calls():
        for _ in range(n):
            E.elastic_adaptive_hinf_kernel(x, ref, th, gains, const, u, thd)

    b, m = best(node_calls, 5)
    print(f'Theorem 2 step, Python -> kernel (node path): {1e6 * b / n:.2f} us (median {1e6 * m / n:.2f} us)')

    nl = 200000
    b, m = best(lambda: _loop(nl, x, ref, th, gains, const, u, thd), 5)
    print(
        f'Theorem 2 step, inside a compiled loop:       {1e6 * b / nl:.3f} us (median {1e6 * m / nl:.3f} us)'
    )

    def post():
        for _ in range(n):
            E.elastic_post_step(th, gains, const)

    b, _ = best(post, 3)
    print(f'post_step (map thhat4, thhat6 onto D), Python -> kernel: {1e6 * b / n:.2f} us')

    for disturb in (True, False):
        pl, lw = configured(disturb)
        tag = 'on ' if disturb else 'off'
        b, m = best(lambda: simulate(pl, lw, 10.0, 'continuous'), 5)
        print(
            f'10 s elastic scenario, continuous variant, w {tag}: '
            f'{b:.3f} s (median {m:.3f} s) = {10.0 / b:.0f}x real time (40000 law evaluations)'
        )
        b, m = best(lambda: verification_run(pl, lw), 5)
        rmax, ident = verification_run(pl, lw)
        print(
            f'  same with slack=True + V at every sample:   {b:.3f} s (median {m:.3f} s) = '
            f'{10.0 / b:.0f}x real time (80000 law evaluations + 10001 storage evaluations); '
            f'max R = {rmax:.2e}, max |R + S| = {ident:.2e}'
        )


if __name__ == '__main__':
    main()
