#!/usr/bin/env python3
"""Benchmark of the realtime graph (recorder + controller + sim, 10 s at 1 kHz) on a loaded machine.

For each config (default: the paper's rigid scenario and config/elastic.yaml): one lockstep
run (the deterministic reference, = the offline sampled run), then ``--runs`` realtime runs
quiet, beside one and beside two CPU hogs (``python3 -c 'while True: pass'``). Each run is
the real ``run_experiment`` graph (robot_hinf_control.launch.run_graph) analysed by
analyze_bag's code; per load it prints: runs completed / diverged / with non-finite values,
late-window |e1| rms (median and worst, and the worst as a multiple of lockstep's), the
dissipation residual (worst, against the target 1e-2 max(V0, 1)), the share of states
answered (worst, median), the lag of the applied command in periods (worst p99, the
aggregated histogram), and a bare 1 kHz sleep loop's wake-up lateness under the same load
(bench_ros_loop.platform_jitter, p99 / max), so the platform's share is visible.

    python bench/bench_realtime.py [--runs 10] [--loads 0,1,2] [--configs paper_rigid,elastic]
                                   [--duration 10] [--json OUT.json] [--set NODE.PARAM=VALUE]

About 15 s per run: the default 2 configs x 3 loads x 10 runs take about 17 minutes.
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'bench'))

from robot_hinf_control.analysis.bag_runs import analyze_bag  # noqa: E402
from robot_hinf_control.simulation.experiment import parse_set  # noqa: E402
from robot_hinf_control.launch import GraphError, PlantDiverged, run_graph  # noqa: E402

CONFIGS = {
    'paper_rigid': 'config/paper_rigid.yaml',
    'elastic': 'config/elastic.yaml',
    'paper_rigid_urdf': 'config/paper_rigid_urdf.yaml',
    'ur5e': 'config/ur5e.yaml',
    'panda': 'config/panda.yaml',
}


def hogs(n):
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def stop(procs):
    for p in procs:
        p.kill()
    for p in procs:
        p.wait(5)


SUMMARY_RE = re.compile(
    r'sim finished: .*?xRT=([\d.]+) latency_us median=([\d.na]+) '
    r'p99=([\d.na]+) .*?late_ticks=(\d+) lag_waits=(\d+)(?: late_periods=(\d+))?'
)


def sim_summary(log_dir):
    """The sim's own account of the run (its summary line): real-time factor, state ->
    command latency median / p99 [us], late ticks, lag waits, late periods."""
    try:
        with open(os.path.join(log_dir, 'sim.log')) as f:
            m = SUMMARY_RE.search(f.read())
    except OSError:
        return None
    if not m:
        return None
    return {
        'xrt': float(m.group(1)),
        'lat_p50_us': float(m.group(2)),
        'lat_p99_us': float(m.group(3)),
        'late_ticks': int(m.group(4)),
        'lag_waits': int(m.group(5)),
        'late_periods': int(m.group(6) or 0),
    }


def one_run(config, out, mode, duration, overrides):
    over = {k: dict(v) for k, v in overrides.items()}
    over.setdefault('sim', {})['mode'] = mode
    rec = {'ok': False}
    t0 = time.monotonic()
    log_dir = tempfile.mkdtemp(prefix='bench_realtime_logs_')
    try:
        run_graph(os.path.join(ROOT, config), out, duration=duration, overrides=over, log_dir=log_dir)
        rec['ok'] = True
    except PlantDiverged as exc:
        rec['diverged'] = exc.summary
    except GraphError as exc:
        rec['error'] = exc.summary
        return rec
    rec['wall_s'] = time.monotonic() - t0
    rec['sim'] = sim_summary(log_dir)
    shutil.rmtree(log_dir, ignore_errors=True)
    try:
        a = analyze_bag(out)
    except Exception as exc:  # noqa: BLE001 - report it as the run's result
        rec['error'] = f'analysis: {exc}'
        return rec
    run = a.run
    finite = [np.isfinite(v).all() for v in (run.x, run.e1, run.e2) if v is not None]
    finite.append(bool(np.isfinite(run.u[np.isfinite(run.u).all(axis=1)]).all()))
    if run.thhat is not None:
        th = run.thhat[np.isfinite(run.thhat).all(axis=1)]
        finite.append(bool(np.all(np.abs(th) < 1e8)))
    rec.update(
        rt_factor=a.rate.get('realtime_factor'),
        e1_rms=a.metrics.e1_norm_rms_window,
        residual=a.metrics.residual_max,
        v0=a.metrics.v0,
        diverged_at=a.diverged_at,
        finite=all(finite),
        loop=a.loop,
        samples=a.samples,
    )
    return rec


def summarize(name, load, runs, ref, jitter):
    done = [r for r in runs if 'e1_rms' in r]
    div = sum(1 for r in runs if r.get('diverged') or r.get('diverged_at') is not None)
    nonfinite = sum(1 for r in done if not r['finite'])
    errors = [r['error'] for r in runs if 'error' in r]
    line = {
        'config': name,
        'hogs': load,
        'runs': len(runs),
        'completed': len(done),
        'diverged': div,
        'non_finite': nonfinite,
        'errors': errors,
        'jitter_p99_us': float(np.percentile(jitter, 99)),
        'jitter_max_us': float(jitter.max()),
    }
    if done:
        e1 = np.array([r['e1_rms'] for r in done])
        res = np.array([r['residual'] if r['residual'] is not None else np.nan for r in done])
        tol = 1e-2 * max(ref['v0'] or 1.0, 1.0)
        share = np.array([r['loop']['answered_share'] for r in done if r.get('loop')])
        p99 = np.array([r['loop'].get('lag_p99', np.nan) for r in done if r.get('loop')])
        hist = {}
        for r in done:
            for k, v in (r.get('loop') or {}).get('lag_hist', {}).items():
                hist[k] = hist.get(k, 0) + v
        rtf = np.array([r['rt_factor'] if r.get('rt_factor') is not None else np.nan for r in done])
        line.update(
            rt_factor_median=float(np.nanmedian(rtf)) if np.isfinite(rtf).any() else None,
            rt_factor_worst=float(np.nanmin(rtf)) if np.isfinite(rtf).any() else None,
            sim_xrt_median=_med([r['sim']['xrt'] for r in done if r.get('sim')]),
            lat_p99_median_us=_med([r['sim']['lat_p99_us'] for r in done if r.get('sim')]),
            late_periods=int(sum(r['sim']['late_periods'] for r in done if r.get('sim'))),
            lag_waits=int(sum(r['sim']['lag_waits'] for r in done if r.get('sim'))),
            e1_rms_median=float(np.median(e1)),
            e1_rms_worst=float(e1.max()),
            e1_ratio_worst=float(e1.max() / ref['e1_rms']),
            residual_worst=float(np.nanmax(res)) if np.any(np.isfinite(res)) else None,
            residual_target=tol,
            answered_worst=float(share.min()) if share.size else None,
            answered_median=float(np.median(share)) if share.size else None,
            lag_p99_worst=float(np.nanmax(p99)) if p99.size else None,
            lag_hist=dict(sorted(hist.items(), key=lambda kv: int(kv[0].rstrip('+')))),
        )
    return line


def _med(v):
    return float(np.median(v)) if len(v) else None


def _g(v):
    return '-' if v is None else f'{v:.3f}'


def fmt(line, ref):
    if 'e1_rms_median' not in line:
        return (
            f"{line['config']:12s} {line['hogs']} hog(s): {line['completed']}/{line['runs']} "
            f"completed, errors: {line['errors']}"
        )
    tot = sum(line['lag_hist'].values()) or 1
    hist = ' '.join(f'{k}:{v / tot:.2%}' for k, v in line['lag_hist'].items())
    return (
        f"{line['config']:12s} {line['hogs']} hog(s): {line['completed']}/{line['runs']} completed, "
        f"{line['diverged']} diverged, {line['non_finite']} non-finite | real-time factor "
        f"worst {_g(line['rt_factor_worst'])} median {_g(line['rt_factor_median'])} (sim's "
        f"median {_g(line.get('sim_xrt_median'))}; state->command p99 median "
        f"{_g(line.get('lat_p99_median_us'))} us; lag waits {line.get('lag_waits')}, late "
        f"periods {line.get('late_periods')}) | |e1| rms window "
        f"median {line['e1_rms_median']:.5f} worst {line['e1_rms_worst']:.5f} "
        f"({line['e1_ratio_worst']:.3f}x lockstep {ref['e1_rms']:.5f}) | residual worst "
        f"{line['residual_worst']:+.3e} (target <= {line['residual_target']:.3g}) | answered "
        f"worst {line['answered_worst']:.2%} median {line['answered_median']:.2%} | lag p99 "
        f"worst {line['lag_p99_worst']:.0f} periods, all periods: {hist} | bare sleep loop "
        f"p99 {line['jitter_p99_us']:.0f} us max {line['jitter_max_us']:.0f} us"
        + (
            f" | lockstep xRT {', '.join(f'{x:.2f}' for x in line['lockstep_xrt'])}, "
            f"{line['lockstep_equal']}/{line['lockstep_runs']} equal to the reference"
            if line.get('lockstep_runs')
            else ''
        )
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--runs', type=int, default=10)
    ap.add_argument('--loads', default='0,1,2')
    ap.add_argument('--configs', default='paper_rigid,elastic')
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--json', help='write every run and the summary as JSON')
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE')
    ap.add_argument(
        '--lockstep-runs',
        type=int,
        default=2,
        help='lockstep runs per load: the real-time factor of the deterministic '
        'graph and whether it equals the reference bit for bit',
    )
    args = ap.parse_args()
    from bench_ros_loop import platform_jitter

    overrides = parse_set(args.set)
    tmp = tempfile.mkdtemp(prefix='bench_realtime_')
    print(f'load average at start: {os.getloadavg()}', flush=True)
    report = {'runs': [], 'summary': [], 'reference': {}}
    try:
        for name in args.configs.split(','):
            config = CONFIGS.get(name, name)
            ref = one_run(config, os.path.join(tmp, f'{name}_lockstep'), 'lockstep', args.duration, overrides)
            report['reference'][name] = ref
            print(
                f"{name}: lockstep reference |e1| rms window {ref.get('e1_rms')}, residual "
                f"{ref.get('residual')}, V0 {ref.get('v0')}",
                flush=True,
            )
            for load in (int(x) for x in args.loads.split(',')):
                hp = hogs(load)
                try:
                    time.sleep(1.0)
                    jitter = platform_jitter(1000.0, 3.0)
                    lock = []
                    for i in range(args.lockstep_runs):
                        out = os.path.join(tmp, f'{name}_h{load}_lockstep{i}')
                        r = one_run(config, out, 'lockstep', args.duration, overrides)
                        shutil.rmtree(out, ignore_errors=True)
                        lock.append(r)
                        report['runs'].append(dict(r, config=name, hogs=load, mode='lockstep'))
                        print(
                            f"  {name} hogs={load} lockstep run {i}: xRT "
                            f"{_g((r.get('sim') or {}).get('xrt'))} e1 {r.get('e1_rms')} "
                            f"{'== reference' if r.get('e1_rms') == ref.get('e1_rms') else '!= reference'}"
                            + (
                                f" ({r.get('error') or r.get('diverged')})"
                                if r.get('error') or r.get('diverged')
                                else ''
                            ),
                            flush=True,
                        )
                    runs = []
                    for i in range(args.runs):
                        out = os.path.join(tmp, f'{name}_h{load}_{i}')
                        r = one_run(config, out, 'realtime', args.duration, overrides)
                        r.update(config=name, hogs=load, index=i)
                        runs.append(r)
                        report['runs'].append(r)
                        shutil.rmtree(out, ignore_errors=True)
                        lp = r.get('loop') or {}
                        print(
                            f"  {name} hogs={load} run {i}: "
                            + (
                                f"xRT {_g(r.get('rt_factor'))} sim {r.get('sim')} e1 {r['e1_rms']:.5f} residual {r['residual']} answered "
                                f"{lp.get('answered_share', float('nan')):.2%} lag p99 "
                                f"{lp.get('lag_p99')} diverged {r.get('diverged_at')}"
                                if 'e1_rms' in r
                                else str(r)
                            ),
                            flush=True,
                        )
                finally:
                    stop(hp)
                line = summarize(name, load, runs, ref, jitter)
                xl = [r['sim']['xrt'] for r in lock if r.get('sim')]
                line.update(
                    lockstep_runs=len(lock),
                    lockstep_xrt=xl,
                    lockstep_equal=sum(1 for r in lock if r.get('e1_rms') == ref.get('e1_rms')),
                )
                report['summary'].append(line)
                print(fmt(line, ref), flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print('\nsummary')
    for line in report['summary']:
        print(fmt(line, report['reference'][line['config']]))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(report, f, indent=1, default=float)
    return 0


if __name__ == '__main__':
    sys.exit(main())
