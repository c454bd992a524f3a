"""Benchmark: Theorem 2 control step and the offline 10 s elastic scenario (issue 4 targets:
<= 100 us per step, 10 s scenario >= 5x faster than real time).

    .venv/bin/python bench/bench_elastic_step.py

Prints: the step as a node calls it (Python -> numba kernel, preallocated buffers), the same
step inside a compiled loop (amortized), the post-step map onto D, and the whole 10 s / 1 kHz
scenario in the continuous-time variant (RK4, law in every stage = 4 law evaluations per step,
plus the storage function V after each step for the dissipation residual), best of several
repetitions after a warm-up (numba's cache is warm after the first run on a machine).
"""
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from robot_hinf_control import elastic_law as E  # noqa: E402
from robot_hinf_control.arm import ArmParameters  # noqa: E402
from robot_hinf_control.jit import kernel  # noqa: E402


@kernel
def _loop(n, x, ref, th, gains, const, u, thd):
    acc = 0.0
    for i in range(n):
        x[0] = 1e-9 * i          # defeat loop-invariant hoisting
        E.elastic_adaptive_hinf_kernel(x, ref, th, gains, const, u, thd)
        acc += u[0]
    return acc


def best(fn, reps):
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def main():
    p = ArmParameters().elastic_vector()
    gains, const = E.ElasticGains().pack()
    th = E.initial_estimates(p, 0.5)
    x = np.array([0.01, -0.02, 0.1, 0.2, 0.13, 0.02, 0.1, -0.1])
    ref = np.zeros((5, 2))
    E.sine_reference(0.3, 0.1, 2.0, ref)
    u = np.empty(2)
    thd = np.empty(105)

    t0 = time.perf_counter()
    E.elastic_adaptive_hinf_kernel(x, ref, th, gains, const, u, thd)
    _loop(10, x, ref, th, gains, const, u, thd)
    E.run_elastic_scenario(p, gains, const, T=0.01)
    print(f'warm-up (compile or cache load): {time.perf_counter() - t0:.2f} s')

    n = 20000

    def node_calls():
        for _ in range(n):
            E.elastic_adaptive_hinf_kernel(x, ref, th, gains, const, u, thd)

    b, m = best(node_calls, 5)
    print(f'Theorem 2 step, Python -> kernel (node path): {1e6 * b / n:.2f} us (median {1e6 * m / n:.2f} us)')

    nl = 200000
    b, m = best(lambda: _loop(nl, x, ref, th, gains, const, u, thd), 5)
    print(f'Theorem 2 step, inside a compiled loop:       {1e6 * b / nl:.3f} us (median {1e6 * m / nl:.3f} us)')

    def post():
        for _ in range(n):
            E.elastic_post_step(th, gains, const)

    b, _ = best(post, 3)
    print(f'post_step (map thhat4, thhat6 onto D), Python -> kernel: {1e6 * b / n:.2f} us')

    for disturb in (True, False):
        b, m = best(lambda: E.run_elastic_scenario(p, gains, const, T=10.0, disturb=disturb), 5)
        print(f'10 s elastic scenario, continuous variant, w {"on " if disturb else "off"}: '
              f'{b:.3f} s (median {m:.3f} s) = {10.0 / b:.0f}x real time '
              f'(40000 law evaluations + 10000 storage evaluations + bookkeeping)')


if __name__ == '__main__':
    main()
