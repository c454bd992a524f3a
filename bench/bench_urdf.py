"""Benchmark: Theorem 1 on URDF arms (issue 11 targets: control step <= 200 us, the offline
10 s Panda scenario >= 5x real time), quiet and beside two CPU hogs.

    .venv/bin/python bench/bench_urdf.py [--calls N] [--reps R] [--hogs 0,2]

Prints, for each load (0 and 2 hogs by default; a hog is ``python3 -c 'while True: pass'``
with its own 600 s deadline, started and killed by this script):

* the control step as the controller node calls it, ``UrdfLaw.evaluate(x, ref, thhat)`` on a
  state of config/ur5e.yaml (6 joints, 66 estimates) and config/panda.yaml (7 joints, 70
  estimates): Python call, the regressor's two Pinocchio evaluations and the compiled
  Theorem 1 kernel; median and p99 of N individually timed calls, and the regressor alone;
  the plant's RK4 period (``UrdfPlant.step``, four ABA calls) for reference;
* the offline 10 s scenario of each config: the closed loop alone
  (``simulate.simulate``, stepwise: law, saturation, RK4, Euler) and the whole
  ``experiment.run_offline`` (plus the bag and the metrics with the storage function), best
  and median of R runs, as a multiple of real time.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'bench'))

from timing import best  # noqa: E402
from robot_hinf_control.simulation import experiment as E  # noqa: E402
from robot_hinf_control.control.laws import make_law  # noqa: E402
from robot_hinf_control.model.plant import make_plant  # noqa: E402
from robot_hinf_control.simulation.simulate import simulate  # noqa: E402

CONFIGS = {'UR5e': 'config/ur5e.yaml', 'Panda': 'config/panda.yaml'}
HOG = 'import time\nend = time.monotonic() + 600.0\nwhile time.monotonic() < end: pass'


def hogs(n):
    return [subprocess.Popen([sys.executable, '-c', HOG]) for _ in range(n)]


def stop(procs):
    for p in procs:
        p.kill()
    for p in procs:
        p.wait(5)


def build(config):
    cfg = E.load_config(os.path.join(ROOT, config))
    sim_p, ctrl_p = E.resolved(cfg)
    return make_plant(sim_p), make_law(ctrl_p), sim_p


def per_call_us(fn, calls):
    """Median and p99 of ``calls`` individually timed calls of fn() [us]."""
    out = np.empty(calls)
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    out *= 1e-3
    return float(np.median(out)), float(np.percentile(out, 99))


def step_timings(config, calls):
    plant, law, _ = build(config)
    n = law.n
    ref = law.reference(0.7)
    rng = np.random.default_rng(1)
    x = np.concatenate([ref[0] + 0.01 * rng.standard_normal(n), ref[1] + 0.05 * rng.standard_normal(n)])
    th = law.thhat0.copy()
    e1, e2, r, s, sd = law.sliding(x, ref)
    for _ in range(200):
        law.evaluate(x, ref, th)
    step = per_call_us(lambda: law.evaluate(x, ref, th), calls)
    reg = per_call_us(lambda: law.robot.regressor(x[:n], x[n:], s, sd), calls)
    xp = plant.initial_state()
    u, w = np.zeros(n), np.zeros(n)
    rk4 = per_call_us(lambda: plant.step(xp.copy(), u, w), max(calls // 4, 100))
    return law, step, reg, rk4


def offline_timings(config, reps):
    plant, law, sim_p = build(config)
    dur = sim_p['duration']
    simulate(plant, law, 1.0)
    b, m = best(lambda: simulate(plant, law, dur), reps)
    with tempfile.TemporaryDirectory() as tmp:
        bo, mo = best(lambda: E.run_offline(os.path.join(ROOT, config), tmp), reps)
    return dur, (b, m), (bo, mo)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--calls', type=int, default=20000, help='timed control steps per arm')
    ap.add_argument('--reps', type=int, default=3, help='offline runs per measurement')
    ap.add_argument('--hogs', default='0,2', help='loads to measure, comma separated')
    args = ap.parse_args()
    print(f'load average at start: {os.getloadavg()}', flush=True)
    for load in (int(h) for h in args.hogs.split(',')):
        hp = hogs(load)
        try:
            if load:
                time.sleep(1.0)
            print(f'--- {load} CPU hog(s)', flush=True)
            for arm, config in CONFIGS.items():
                law, step, reg, rk4 = step_timings(config, args.calls)
                print(
                    f'{arm} ({law.n} joints, {law.n_estimates} estimates) control step '
                    f'UrdfLaw.evaluate: median {step[0]:.1f} us, p99 {step[1]:.1f} us '
                    f'(regressor alone {reg[0]:.1f} / {reg[1]:.1f} us); plant RK4 period '
                    f'{rk4[0]:.1f} / {rk4[1]:.1f} us',
                    flush=True,
                )
            for arm, config in CONFIGS.items():
                dur, (b, m), (bo, mo) = offline_timings(config, args.reps)
                print(
                    f'{arm} offline {dur:g} s scenario: closed loop {b:.2f} s (median {m:.2f}) = '
                    f'{dur / b:.1f}x real time; run_offline with bag and metrics {bo:.2f} s '
                    f'(median {mo:.2f}) = {dur / bo:.1f}x',
                    flush=True,
                )
        finally:
            stop(hp)


if __name__ == '__main__':
    main()
