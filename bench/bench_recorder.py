#!/usr/bin/env python3
"""Benchmark of the recorder: does it lose samples, and what does lossless lockstep cost?

Three parts (each the real graph: recorder, controller and sim processes over DDS):

* ``stall``: lockstep, ``--duration`` s at 1 kHz beside ``--hogs`` CPU hogs, the recorder
  stopped (SIGSTOP) for ``--stall`` s in the middle of the run, then SIGCONT: the samples of
  every contract topic in the bag (counted with mcap-ros2-support), ``--runs`` times.
* ``speed``: lockstep speed (the sim's xRT) with the recorder's flow control on and off
  (``recorder.flow_control``), quiet and beside the hogs.
* ``realtime``: realtime beside one hog with the recorder stalled: the recorder's own count of
  lost samples against the truth (published - recorded) per topic.
* ``soak``: realtime for ``--soak`` s with the recorder: RSS of each node at start and end,
  recorded = published, the recorder's loss count.

    python bench/bench_recorder.py [--parts stall,speed,realtime,soak] [--runs 10]
                                   [--duration 10] [--stall 5] [--hogs 2] [--soak 600]
"""

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'test'))

from ros_fixtures import NodeProcess, write_params  # noqa: E402

REC = 'robot_hinf_control.nodes.bag_recorder'
CTRL = 'robot_hinf_control.nodes.controller_node'
SIM = 'sim_node.node'
TOPICS = (
    '/joint_states',
    '/disturbance',
    '/effort_commands',
    '/controller/tracking_error',
    '/controller/reference',
    '/controller/parameter_estimates',
)


def hogs(n):
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def kill(procs):
    for p in procs:
        p.kill()
        p.wait(5)


def count(bag):
    from mcap.reader import make_reader

    path = [os.path.join(bag, f) for f in os.listdir(bag) if f.endswith('.mcap')][0]
    out = {}
    with open(path, 'rb') as f:
        for _s, ch, _m in make_reader(f).iter_messages():
            out[ch.topic] = out.get(ch.topic, 0) + 1
    return out


def against_offline(tmp, cfg, duration):
    """(the recorded joint_states and estimates equal the offline run's bit for bit, the
    number of recorded watchdog commands)."""
    import numpy as np
    from robot_hinf_control.simulation import experiment as E
    from robot_hinf_control.bag.reader import read_bag

    E.run_offline(cfg, os.path.join(tmp, 'offline'), duration)
    g, o = read_bag(os.path.join(tmp, 'bag')), read_bag(os.path.join(tmp, 'offline'))
    same = len(g['/joint_states']) == len(o['/joint_states']) and all(
        np.array_equal(getattr(g[t], f), getattr(o[t], f))
        for t, f in (
            ('/joint_states', 'position'),
            ('/joint_states', 'velocity'),
            ('/joint_states', 'effort'),
            ('/controller/parameter_estimates', 'position'),
        )
    )
    return same, int(np.sum(g['/effort_commands'].answered_ns < 0))


def rss_kb(pid):
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def graph(tmp, mode, duration, stall_at=None, stall_s=0.0, flow=True, rss=False):
    # the controller's shipped state_timeout (0.5 s), however long the sim waits
    cfg = write_params(
        os.path.join(tmp, 'p.yaml'),
        sim={'mode': mode, 'duration': duration},
        recorder={'output': os.path.join(tmp, 'bag'), 'flow_control': flow},
    )
    rec = NodeProcess(REC, os.path.join(tmp, 'rec.log'), cfg)
    ctrl = sim = None
    out = {}
    try:
        assert rec.wait_log('recorder ready', 60), rec.log()
        ctrl = NodeProcess(CTRL, os.path.join(tmp, 'ctrl.log'), cfg)
        assert ctrl.wait_log('controller ready', 120), ctrl.log()
        rec.wait_log('parameters of controller', 30)
        sim = NodeProcess(SIM, os.path.join(tmp, 'sim.log'), cfg)
        assert sim.wait_log('starting', 60), sim.log()
        if rss:
            time.sleep(5.0)
            out['rss_start'] = {
                n: rss_kb(p.proc.pid) for n, p in (('recorder', rec), ('controller', ctrl), ('sim', sim))
            }
        if stall_at is not None:
            time.sleep(stall_at)
            rec.proc.send_signal(signal.SIGSTOP)
            time.sleep(stall_s)
            rec.proc.send_signal(signal.SIGCONT)
        if rss:
            time.sleep(max(duration - 10.0, 0.0))
            out['rss_end'] = {
                n: rss_kb(p.proc.pid) for n, p in (('recorder', rec), ('controller', ctrl), ('sim', sim))
            }
        assert sim.wait(duration * 20 + 120) == 0, sim.log()
        assert ctrl.stop(signal.SIGINT) == 0, ctrl.log()
        time.sleep(0.5)
        assert rec.stop(signal.SIGINT, timeout=120) == 0, rec.log()
        out['counts'] = count(os.path.join(tmp, 'bag'))
        if mode == 'lockstep':
            out['equal_offline'], out['watchdog'] = against_offline(tmp, cfg, duration)
        with open(os.path.join(tmp, 'bag', 'metadata.yaml')) as f:
            md = yaml.safe_load(f)['rosbag2_bagfile_information']
        out['losses'] = yaml.safe_load(md['custom_data'].get('recorder_losses') or '{}')
        m = re.search(r'xRT=([0-9.]+)', sim.log())
        out['xrt'] = float(m.group(1)) if m else None
        m = re.search(r'states=(\d+)', sim.log())
        out['states'] = int(m.group(1)) if m else None
        m = re.search(r'controller stopped: (\d+) states answered', ctrl.log())
        out['answered'] = int(m.group(1)) if m else None
        return out
    finally:
        for p in (sim, ctrl, rec):
            if p is not None:
                p.stop()  # resumes a recorder left stopped, then stops it


def published(out):
    n = {'/joint_states': out['states'], '/disturbance': out['states']}
    for t in TOPICS[2:]:
        n[t] = out['answered']
    return n


def part_stall(args):
    ok = same = 0
    h = hogs(args.hogs)
    try:
        for i in range(args.runs):
            with tempfile.TemporaryDirectory() as tmp:
                out = graph(tmp, 'lockstep', args.duration, stall_at=1.0, stall_s=args.stall)
            n = int(round(args.duration * 1000)) + 1
            good = all(out['counts'].get(t) == n for t in TOPICS)
            ok += good
            same += out['equal_offline']
            print(
                f'  stall run {i}: '
                + ', '.join(f"{t.split('/')[-1]} {out['counts'].get(t)}" for t in TOPICS)
                + f"  xRT {out['xrt']}  {'all ' + str(n) if good else 'NOT ' + str(n)}"
                f"  watchdog commands {out['watchdog']}"
                f"  {'= offline' if out['equal_offline'] else 'DIFFERS from offline'}",
                flush=True,
            )
    finally:
        kill(h)
    print(
        f'stall: {ok} of {args.runs} lockstep runs ({args.duration:g} s, {args.hogs} hogs, '
        f'recorder stopped {args.stall:g} s) recorded exactly one sample per state on every '
        f'topic; {same} equal the offline run bit for bit',
        flush=True,
    )


def part_speed(args):
    for load in (0, args.hogs):
        h = hogs(load)
        try:
            res = {}
            for flow in (False, True):
                xs = []
                for _ in range(3):
                    with tempfile.TemporaryDirectory() as tmp:
                        xs.append(graph(tmp, 'lockstep', args.duration, flow=flow)['xrt'])
                res[flow] = sorted(xs)[1]
            print(
                f'speed: lockstep xRT with {load} hogs: flow control off {res[False]:.2f}, '
                f'on {res[True]:.2f} ({(res[True] / res[False] - 1) * 100:+.1f} %), median of 3',
                flush=True,
            )
        finally:
            kill(h)


def part_realtime(args):
    h = hogs(1)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = graph(tmp, 'realtime', args.duration, stall_at=1.0, stall_s=min(args.stall, 3.0))
    finally:
        kill(h)
    pub = published(out)
    for t in TOPICS:
        true = pub[t] - out['counts'].get(t, 0)
        print(
            f"realtime: {t}: published {pub[t]}, recorded {out['counts'].get(t)}, lost (truth) "
            f"{true}, recorder's count {out['losses'].get(t, {}).get('lost')}"
            f"{'  OK' if true == out['losses'].get(t, {}).get('lost') else '  MISMATCH'}",
            flush=True,
        )


def part_soak(args):
    with tempfile.TemporaryDirectory() as tmp:
        out = graph(tmp, 'realtime', args.soak, rss=True)
    pub = published(out)
    print(f"soak: {args.soak:g} s realtime at 1 kHz, xRT {out['xrt']}", flush=True)
    for n in ('recorder', 'controller', 'sim'):
        print(
            f"soak: RSS {n}: {out['rss_start'][n] / 1024:.1f} MB at 5 s, "
            f"{out['rss_end'][n] / 1024:.1f} MB at {args.soak - 5:g} s",
            flush=True,
        )
    for t in TOPICS:
        print(
            f"soak: {t}: published {pub[t]}, recorded {out['counts'].get(t)}, recorder's lost "
            f"count {out['losses'].get(t, {}).get('lost')}",
            flush=True,
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--parts', default='stall,speed,realtime,soak')
    ap.add_argument('--runs', type=int, default=10)
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--stall', type=float, default=5.0)
    ap.add_argument('--hogs', type=int, default=2)
    ap.add_argument('--soak', type=float, default=600.0)
    args = ap.parse_args()
    print(f'load average at start: {os.getloadavg()}', flush=True)
    for part in args.parts.split(','):
        globals()[f'part_{part}'](args)
    return 0


if __name__ == '__main__':
    sys.exit(main())
