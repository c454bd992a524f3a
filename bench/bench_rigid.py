"""Benchmark: Theorem 1 control step and the offline paper scenario (issue 2 targets:
<= 20 us per step, 10 s scenario >= 100x faster than real time).

    .venv/bin/python bench/bench_rigid.py

Prints: the step as a node calls it (Python -> numba kernel, preallocated buffers), the same
step inside the compiled loop (amortized), and the whole 10 s / 1 kHz scenario for both
simulator variants, best of several repetitions after a warm-up (numba's cache is warm after
the first run on a machine).
"""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from timing import best  # noqa: E402
from robot_hinf_control.control.laws import make_law  # noqa: E402
from robot_hinf_control.control.kernels import evaluate_law  # noqa: E402
from robot_hinf_control.model.plant import make_plant  # noqa: E402
from robot_hinf_control.simulation.simulate import simulate  # noqa: E402


def main():
    law = make_law({})
    plant = make_plant({})
    x = np.array([0.01, -0.02, 0.1, 0.2])
    ref = law.reference(0.3)
    th = law.thhat0.copy()
    u = np.empty(2)
    thdot = np.empty(5)
    evaluate_law(law.law_id, x, ref, th, law.gains, law.const, u, thdot)
    n = 100000

    def calls():
        for _ in range(n):
            evaluate_law(law.law_id, x, ref, th, law.gains, law.const, u, thdot)

    b, m = best(calls, 5)
    print(f'Theorem 1 step, Python call into the kernel: {b / n * 1e6:.2f} us (median {m / n * 1e6:.2f})')

    def wrapper():
        for _ in range(n // 10):
            law.evaluate(x, ref, th)

    b, m = best(wrapper, 5)
    print(f'Theorem 1 step via Law.evaluate (allocating): {b / (n // 10) * 1e6:.2f} us')

    def traj():
        for _ in range(n // 10):
            law.reference(0.3)

    b, m = best(traj, 5)
    print(f'reference evaluation at one time:            {b / (n // 10) * 1e6:.2f} us')

    for variant in ('sampled', 'continuous'):
        simulate(plant, law, 10.0, variant)
        b, m = best(lambda: simulate(plant, law, 10.0, variant), 7)
        print(
            f'offline 10 s paper scenario, {variant:10s}: {b * 1e3:.1f} ms (median {m * 1e3:.1f}) '
            f'= {10.0 / b:.0f}x real time; {b / 10001 * 1e6:.2f} us per closed-loop step'
        )


if __name__ == '__main__':
    main()
