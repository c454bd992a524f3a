"""Benchmark: read and analyse a long 1 kHz bag; prints messages per minute.

    PYTHONPATH=. python bench/bench_analysis.py [--duration 600] [--bag DIR] [--keep]

Writes (once, cached under --bag) the offline run of --config (config/paper_rigid.yaml) over
``--duration`` simulated seconds at 1 kHz (600 s: 600,001 samples on each of 6 topics, about
3.6 million messages, ~0.5 GB), then times ``read_bag`` and ``analyze`` separately and
together (what ``analyze_bag`` does, without the figures). Target: >= 1e6 messages/minute.
"""

import argparse
import os
import shutil
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=600.0, help='simulated seconds (default 600)')
    ap.add_argument('--bag', help='bag folder to (re)use (default: a temporary folder)')
    ap.add_argument('--keep', action='store_true', help='keep the temporary bag')
    ap.add_argument(
        '--config',
        default=os.path.join(ROOT, 'config', 'paper_rigid.yaml'),
        help='experiment config (default config/paper_rigid.yaml; e.g. config/elastic.yaml)',
    )
    ap.add_argument('--figures', action='store_true', help='also time the PNG figures')
    args = ap.parse_args(argv)
    from robot_hinf_control.analysis import bag_runs as A
    from robot_hinf_control.simulation import experiment as X
    from robot_hinf_control.bag.reader import read_bag

    tmp = None
    bag = args.bag
    if bag is None:
        tmp = tempfile.mkdtemp(prefix='bench_analysis_')
        bag = os.path.join(tmp, 'long')
    if not os.path.isfile(os.path.join(bag, 'metadata.yaml')):
        t0 = time.perf_counter()
        X.run_offline(args.config, bag, args.duration)
        print(f'wrote {bag} ({args.duration:g} s at 1 kHz) in {time.perf_counter() - t0:.1f} s')
    size = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag))
    try:
        A.analyze_bag(bag, window=(0.0, 0.5))  # warm numba caches / imports (tiny window)
        t0 = time.perf_counter()
        data = read_bag(bag)
        t1 = time.perf_counter()
        n = data.message_count
        del data
        t2 = time.perf_counter()
        a = A.analyze_bag(bag)
        t3 = time.perf_counter()
        print(f'bag: {n:,} messages, {size / 1e6:.0f} MB, {a.samples:,} samples ({a.metrics.duration:g} s)')
        print(f'read_bag:            {t1 - t0:6.2f} s  {n / (t1 - t0) * 60 / 1e6:6.2f} M msgs/min')
        print(
            f'analyze_bag (total): {t3 - t2:6.2f} s  {n / (t3 - t2) * 60 / 1e6:6.2f} M msgs/min'
            f'   (target >= 1 M msgs/min)'
        )
        if args.figures:
            from robot_hinf_control.analysis.figures import make_figures

            t4 = time.perf_counter()
            make_figures([a], os.path.join(tmp or os.path.dirname(bag), 'bench_figures'))
            print(f'figures:             {time.perf_counter() - t4:6.2f} s')
        print(f'residual max {a.metrics.residual_max:+.3e}, L2 ratio {a.metrics.l2_ratio:.4g}')
    finally:
        if tmp and not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp:
            print(f'kept {bag}')


if __name__ == '__main__':
    main()
