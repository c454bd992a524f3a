"""Benchmark: the recorder's write cost at 1 kHz with chunk compression none / zstd / lz4.

    .venv/bin/python bench/bench_bag_write.py [--minutes 10] [--repeat 2] [--keep DIR]

A real stream of the contract's messages: the paper scenario (config/paper_rigid.yaml) run
offline for --minutes of simulated time at 1 kHz (joint_states, effort_commands, disturbance,
controller/parameter_estimates, controller/reference, controller/tracking_error at 1 kHz and
sim/true_parameters once: 3.6 M messages for 10 minutes), read back and then streamed, message by message in log-time
order, through ``BagWriter.write_raw`` exactly as ``bag_recorder`` does (chunks of 768 KiB,
written when full or 0.5 s old), once per compression. Prints the file size, the write time
(best of --repeat), messages per second, the real-time factor against the 1 kHz stream and
the size ratio against the uncompressed file; then reads each bag back with ``read_bag``.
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
from robot_hinf_control.bag.mcap_scan import scan_mcap  # noqa: E402
from robot_hinf_control.simulation.experiment import run_offline  # noqa: E402

from timing import best  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def contract_stream(tmp, minutes):
    """[(topic, type, ...)], [(topic, payload, log_time_ns)] of a real offline run."""
    src = os.path.join(tmp, 'source')
    run_offline(os.path.join(ROOT, 'config', 'paper_rigid.yaml'), src, duration=minutes * 60.0)
    files = [f for f in os.listdir(src) if f.endswith('.mcap')]
    scan = scan_mcap(os.path.join(src, files[0]))
    topics = {cid: (topic, scan.schemas[sid][0]) for cid, (topic, sid, _, _) in scan.channels.items()}
    order = np.argsort(scan.log, kind='stable')
    ch, log = scan.ch[order].tolist(), scan.log[order].tolist()
    msgs = [(topics[c][0], scan.payload(int(i)), lt) for c, i, lt in zip(ch, order.tolist(), log)]
    return sorted(set(topics.values())), msgs


def write(folder, compression, topics, msgs):
    shutil.rmtree(folder, ignore_errors=True)
    w = BagWriter(folder, chunk_flush_s=0.5, metadata_snapshot_s=1.0, compression=compression)
    for topic, type_name in topics:
        w.add_topic(topic, type_name)
    wr = w.write_raw
    for topic, data, lt in msgs:
        wr(topic, data, lt)
    w.close()
    return w.path


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--repeat', type=int, default=2)
    ap.add_argument('--keep', metavar='DIR', help='write the bags under DIR and keep them')
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix='bench_write_')
    out = args.keep or tmp
    try:
        topics, msgs = contract_stream(tmp, args.minutes)
        n = len(msgs)
        stream_s = args.minutes * 60.0
        print(
            f'stream: {n} messages, {len(topics)} topics, {stream_s:g} s at 1 kHz (paper scenario, offline)'
        )
        base = None
        for comp in ('none', 'zstd', 'lz4'):
            folder = os.path.join(out, f'bag_{comp}')
            path = {}
            tb, tm = best(lambda: path.update(p=write(folder, comp, topics, msgs)), args.repeat)
            size = os.path.getsize(path['p'])
            base = base or size
            t0 = time.perf_counter()
            b = read_bag(folder)
            rt = time.perf_counter() - t0
            assert b.message_count == n, (b.message_count, n)
            print(
                f'{comp:>5}: {size / 1e6:7.1f} MB (ratio {base / size:4.2f}x, '
                f'{size / base * 100:5.1f} %)  write {tb:5.2f} s (median {tm:5.2f}) = '
                f'{n / tb / 1e3:5.0f} k msgs/s = {stream_s / tb:5.0f}x real time; '
                f'read_bag {rt:4.2f} s'
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
