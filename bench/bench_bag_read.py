"""Benchmark: rosbag2 MCAP bag write and read (robot_hinf_control.bag; target >= 1 M msgs/min).

    .venv/bin/python bench/bench_bag_read.py [--minutes 10] [--topics 3|7] [--keep DIR]

Writes a synthetic 1 kHz run (default 10 minutes, joint_states + effort_commands +
parameter_estimates = 1.8 M messages; --topics 7 adds disturbance, reference, tracking_error
and /clock = 4.2 M) with BagWriter's vectorized helpers, in blocks of 60 s, then reads it back
with read_bag (records located + every payload decoded into numpy arrays) and prints messages
per minute for both, plus, for comparison, mcap-ros2-support's generic decoder (Python objects)
on a 10 s bag. Best of --repeat reads.
"""

import argparse
import os
import shutil
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from robot_hinf_control.bag import BagWriter, read_bag  # noqa: E402

NAMES4 = ['joint1', 'joint2', 'joint1_motor', 'joint2_motor']
NAMES2 = ['joint1', 'joint2']
LABELS = [f'a{i}' for i in range(1, 6)]


def write(folder, minutes, ntopics, block_s=60):
    rng = np.random.default_rng(0)
    n_total = int(minutes * 60 * 1000)
    w = BagWriter(folder, custom_data={'sim_parameters': 'model: elastic_2link\n'})
    t0 = time.perf_counter()
    for a in range(0, n_total, block_s * 1000):
        n = min(block_s * 1000, n_total - a)
        t = (np.arange(a, a + n, dtype=np.int64)) * 1_000_000
        w.write_joint_states(
            'joint_states',
            t,
            NAMES4,
            rng.normal(size=(n, 4)),
            rng.normal(size=(n, 4)),
            rng.normal(size=(n, 4)),
        )
        w.write_float64_multiarrays('effort_commands', t, rng.normal(size=(n, 2)))
        w.write_joint_states('controller/parameter_estimates', t, LABELS, rng.normal(size=(n, 5)))
        if ntopics == 7:
            w.write_joint_states('disturbance', t, NAMES4, None, None, rng.normal(size=(n, 4)))
            w.write_joint_states(
                'controller/reference',
                t,
                NAMES2,
                rng.normal(size=(n, 2)),
                rng.normal(size=(n, 2)),
                rng.normal(size=(n, 2)),
            )
            w.write_joint_states(
                'controller/tracking_error', t, NAMES2, rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
            )
            w.write_clocks('/clock', t)
        w.flush()
    md = w.close()
    return md['message_count'], time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--topics', type=int, choices=(3, 7), default=3)
    ap.add_argument('--repeat', type=int, default=2)
    ap.add_argument('--keep', metavar='DIR', help='write the bag here and keep it')
    args = ap.parse_args()
    tmp = None
    if args.keep:
        folder = args.keep
    else:
        tmp = tempfile.mkdtemp(prefix='bench_bag_')
        folder = os.path.join(tmp, 'bench')
    try:
        n, wt = write(folder, args.minutes, args.topics)
        size = sum(os.path.getsize(os.path.join(folder, f)) for f in os.listdir(folder))
        print(
            f'write: {n} messages ({args.minutes:g} min at 1 kHz x {args.topics} topics), '
            f'{size / 1e6:.0f} MB, {wt:.2f} s -> {n / wt * 60 / 1e6:.1f} M msgs/min '
            f'({n / wt / 1e3:.0f} k msgs/s)'
        )
        best = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            b = read_bag(folder)
            dt = time.perf_counter() - t0
            best = dt if best is None else min(best, dt)
        assert b.message_count == n, (b.message_count, n)
        js = b['joint_states']
        assert js.position.shape == (int(args.minutes * 60000), 4)
        print(
            f'read_bag: {n} messages decoded into arrays in {best:.2f} s -> '
            f'{n / best * 60 / 1e6:.1f} M msgs/min ({n / best / 1e6:.2f} M msgs/s)'
        )
        # generic decoder, for comparison, on a 10 s bag (it decodes every message into
        # Python objects, so the whole 10-minute bag would take minutes)
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        small = folder + '_10s'
        k, _ = write(small, 10 / 60, args.topics)
        t0 = time.perf_counter()
        with open(read_bag(small, decode=False).files[0], 'rb') as f:
            got = sum(
                1
                for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                    log_time_order=False
                )
            )
        dt = time.perf_counter() - t0
        assert got == k
        t0 = time.perf_counter()
        read_bag(small)
        dt2 = time.perf_counter() - t0
        print(
            f'10 s bag ({k} messages): mcap-ros2-support generic decoder '
            f'{k / dt * 60 / 1e6:.2f} M msgs/min, read_bag {k / dt2 * 60 / 1e6:.1f} M msgs/min'
        )
        if not args.keep:
            shutil.rmtree(small, ignore_errors=True)
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
