#!/usr/bin/env python3
"""A robot driver stamping joint_states with its own wall clock: does the controller take them all?

A real ros2_control robot stamps its states with the controller manager's clock (epoch time)
and delivers them with jitter. This bench starts a real ``controller_node`` (paper arm,
``reference_time: first_state``, ``reference.source: hold``) and publishes plausible states
stamped ``time.time_ns()`` when they are taken, at 100 Hz and 1 kHz, quiet and beside CPU
hogs (``python3 -c 'while True: pass'``), without SCHED_FIFO for the publisher. It prints, per
row, the states sent, answered and skipped, and the rejections and restarts from the
controller's /diagnostics (target: 0 rejected, 0 restarts).

    python bench/bench_wall_stamps.py [--seconds 10] [--hogs 0,1,2] [--rates 100,1000]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'test'))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--hogs', default='0,1')
    ap.add_argument('--rates', default='100,1000')
    a = ap.parse_args()
    from ros_fixtures import shared_probe, write_params  # the tests' real-node helpers
    from test_nodes import FakeSim
    from ros_fixtures import NodeProcess

    tmp = tempfile.mkdtemp(prefix='bench_wall_')
    cfg = write_params(
        os.path.join(tmp, 'p.yaml'),
        controller={'reference_time': 'first_state', 'reference.source': 'hold', 'state_timeout': 5.0},
    )
    probe = shared_probe()
    fake = FakeSim(probe)
    proc = NodeProcess('robot_hinf_control.nodes.controller_node', os.path.join(tmp, 'c.log'), cfg)
    rows = []
    try:
        assert proc.wait_log('controller ready', 120), proc.log()
        assert probe.wait_for(lambda: fake.pub.get_subscription_count() >= 1, 30)
        for hogs in [int(h) for h in a.hogs.split(',')]:
            hp = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(hogs)]
            try:
                for rate in [float(r) for r in a.rates.split(',')]:
                    _, v0 = fake.fresh_diag()
                    n = int(rate * a.seconds)
                    period = 1.0 / rate
                    nxt = time.monotonic()
                    for _ in range(n):
                        fake.state(time.time_ns(), position=(0.2, -0.3), velocity=(0.0, 0.0))
                        nxt += period
                        time.sleep(max(nxt - time.monotonic(), 0.0))
                    time.sleep(1.5)
                    _, v = fake.fresh_diag()

                    def d(k):
                        return int(float(v.get(k, 0)) - float(v0.get(k, 0)))

                    rows.append(
                        (hogs, rate, n, d('steps'), d('skipped_states'), d('rejected_total'), d('restarts'))
                    )
                    print(
                        f'hogs {hogs}  {rate:6.0f} Hz: sent {n}, answered {d("steps")}, skipped '
                        f'{d("skipped_states")}, rejected {d("rejected_total")}, restarts '
                        f'{d("restarts")}',
                        flush=True,
                    )
            finally:
                for p in hp:
                    p.kill()
                    p.wait(5)
    finally:
        proc.stop()
        probe.close()
    print(f'load average: {os.getloadavg()}')
    return 0 if all(r[5] == 0 and r[6] == 0 for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
