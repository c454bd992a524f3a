"""The realtime paper scenario across a lossy link (issue 16, item 3): sim and recorder in one
network namespace, the controller in another, joined by a veth pair (10.216.16.1/30 and
10.216.16.2/30, on that veth only: no traffic leaves this machine), DDS over UDPv4 only (no
shared memory across the namespaces), and random loss both ways with
``iptables -m statistic --mode random --probability P -j DROP`` on each end's veth output.

    python bench/bench_lossy.py [--loss 0,1,5,10] [--duration 10] [--json FILE]

Needs root, ``ip netns`` and iptables with the statistic match (:func:`unavailable` says
what is missing). Prints one row per loss rate: |e1| rms and max per joint, the dissipation
residual against its tolerance, the sim's lost (zero-effort) and missed periods, the
controller's skipped states, and the packets iptables dropped. The namespaces and the veth
are removed in every case (also on Ctrl-C). test/test_lossy_network.py uses
:func:`run_lossy`.
"""

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

CONFIG = os.path.join(ROOT, 'config', 'paper_rigid.yaml')
MODULES = {
    'recorder': 'robot_hinf_control.nodes.bag_recorder',
    'controller': 'robot_hinf_control.nodes.controller_node',
    'sim': 'sim_node.node',
}
ADDR = ('10.216.16.1', '10.216.16.2')  # sim side, controller side (a private /30)


def _run(*args, check=True):
    return subprocess.run(list(args), capture_output=True, text=True, timeout=30, check=check)


def unavailable():
    """None when the lossy setup can run here, else why not (one line)."""
    if os.geteuid() != 0:
        return 'needs root (network namespaces, iptables)'
    for tool in ('ip', 'iptables'):
        if shutil.which(tool) is None:
            return f'{tool} not installed'
    ns = f't16chk{os.getpid() % 100000}'
    try:
        r = _run('ip', 'netns', 'add', ns, check=False)
        if r.returncode:
            return f'ip netns add failed: {r.stderr.strip()}'
        r = _run(
            'ip',
            'netns',
            'exec',
            ns,
            'iptables',
            '-A',
            'OUTPUT',
            '-o',
            'lo',
            '-m',
            'statistic',
            '--mode',
            'random',
            '--probability',
            '0.05',
            '-j',
            'DROP',
            check=False,
        )
        if r.returncode:
            return f'iptables statistic match unavailable: {r.stderr.strip()}'
    finally:
        _run('ip', 'netns', 'del', ns, check=False)
    return None


class LossyLink:
    """Two namespaces joined by a veth pair, ``loss`` (0..1) dropped at each end's output."""

    def __init__(self, loss):
        tag = f't16{os.getpid() % 100000}'
        self.ns = (tag + 's', tag + 'c')
        self.veth = (tag + 'a', tag + 'b')
        self.loss = float(loss)

    def __enter__(self):
        try:
            for ns in self.ns:
                _run('ip', 'netns', 'add', ns)
            _run('ip', 'link', 'add', self.veth[0], 'type', 'veth', 'peer', 'name', self.veth[1])
            for ns, veth, addr in zip(self.ns, self.veth, ADDR):
                _run('ip', 'link', 'set', veth, 'netns', ns)
                _run('ip', '-n', ns, 'addr', 'add', f'{addr}/30', 'dev', veth)
                _run('ip', '-n', ns, 'link', 'set', 'lo', 'up')
                _run('ip', '-n', ns, 'link', 'set', veth, 'up')
                # discovery multicast goes out on the veth (the namespace has no default route)
                _run('ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', veth)
                if self.loss > 0:
                    _run(
                        'ip',
                        'netns',
                        'exec',
                        ns,
                        'iptables',
                        '-A',
                        'OUTPUT',
                        '-o',
                        veth,
                        '-m',
                        'statistic',
                        '--mode',
                        'random',
                        '--probability',
                        f'{self.loss:.4f}',
                        '-j',
                        'DROP',
                    )
        except BaseException:
            self.__exit__()
            raise
        return self

    def dropped(self):
        """Packets iptables dropped (sim side, controller side)."""
        out = []
        for ns in self.ns:
            r = _run('ip', 'netns', 'exec', ns, 'iptables', '-L', 'OUTPUT', '-v', '-x', '-n', check=False)
            m = re.search(r'^\s*(\d+)\s+\d+\s+DROP', r.stdout, re.M)
            out.append(int(m.group(1)) if m else 0)
        return tuple(out)

    def __exit__(self, *exc):
        for ns in self.ns:  # deleting a namespace deletes its end of the veth (both)
            _run('ip', 'netns', 'del', ns, check=False)
        _run('ip', 'link', 'del', self.veth[0], check=False)
        return False


def _env():
    from robot_hinf_control.launch import discovery_profile

    env = dict(os.environ)
    # BENCH_LOSSY_SRC: run the nodes of another source tree (a copy with a QoS change to try)
    src = os.environ.get('BENCH_LOSSY_SRC') or ROOT
    env['PYTHONPATH'] = src + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    env['ROS_STATIC_PEERS'] = ';'.join(ADDR)
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'  # no shared memory across the namespaces
    env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', discovery_profile())
    env.setdefault('ROS_DOMAIN_ID', '42')  # the namespaces isolate it anyway
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    return env


class _Proc:
    def __init__(self, ns, node, params, log_path):
        self.log_path = log_path
        self._log = open(log_path, 'w')
        self.proc = subprocess.Popen(
            [
                'ip',
                'netns',
                'exec',
                ns,
                sys.executable,
                '-m',
                MODULES[node],
                '--ros-args',
                '--params-file',
                CONFIG,
                '--params-file',
                params,
            ],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=_env(),
            cwd=os.environ.get('BENCH_LOSSY_SRC') or ROOT,
        )

    def log(self):
        with open(self.log_path) as f:
            return f.read()

    def wait_log(self, text, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.log():
                return True
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        return text in self.log()

    def stop(self, sig=signal.SIGINT, timeout=20.0):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                pass
            rc = None
        self._log.close()
        return rc


class GraphFailed(RuntimeError):
    pass


def run_lossy(out, loss, duration=10.0, log_dir=None, extra=None):
    """One realtime run of the paper scenario across the lossy link; returns a dict of the
    numbers (analysis of the recorded bag ``out``) and the bag path. ``extra``: params
    overrides {node: {param: value}} (e.g. a controller qos change to try)."""
    import yaml
    from robot_hinf_control.analysis.bag_runs import analyze_bag

    log_dir = log_dir or tempfile.mkdtemp(prefix='bench_lossy_')
    os.makedirs(log_dir, exist_ok=True)
    params = {
        'sim': {'mode': 'realtime', 'duration': float(duration)},
        'recorder': {'output': os.path.abspath(out)},
    }
    for node, vals in (extra or {}).items():
        params.setdefault(node, {}).update(vals)
    run_yaml = os.path.join(log_dir, 'run.yaml')
    with open(run_yaml, 'w') as f:
        yaml.safe_dump({f'/**/{n}': {'ros__parameters': v} for n, v in params.items()}, f)
    procs = {}
    diverged = False
    with LossyLink(loss) as link:
        try:
            ns_sim, ns_ctrl = link.ns
            procs['recorder'] = _Proc(ns_sim, 'recorder', run_yaml, os.path.join(log_dir, 'rec.log'))
            if not procs['recorder'].wait_log('recorder ready', 60):
                raise GraphFailed('recorder not ready:\n' + procs['recorder'].log()[-2000:])
            procs['controller'] = _Proc(ns_ctrl, 'controller', run_yaml, os.path.join(log_dir, 'ctrl.log'))
            if not procs['controller'].wait_log('controller ready', 120):
                raise GraphFailed('controller not ready:\n' + procs['controller'].log()[-2000:])
            if not procs['recorder'].wait_log('parameters of controller', 60):
                raise GraphFailed(
                    'the recorder did not discover the controller across the '
                    'link:\n' + procs['recorder'].log()[-2000:]
                )
            procs['sim'] = _Proc(ns_sim, 'sim', run_yaml, os.path.join(log_dir, 'sim.log'))
            end = time.monotonic() + 120 + 10 * duration
            while procs['sim'].proc.poll() is None:
                if 'plant diverged at t =' in procs['sim'].log():
                    diverged = True  # it keeps serving until stopped: the run is over
                    procs['sim'].stop()
                    break
                if time.monotonic() > end:
                    raise GraphFailed('the sim did not finish:\n' + procs['sim'].log()[-2000:])
                time.sleep(0.1)
            rc = procs['sim'].proc.returncode
            if rc != 0:
                raise GraphFailed(f'sim exited {rc}:\n' + procs['sim'].log()[-2000:])
            procs['controller'].stop()
            time.sleep(0.5)
            if procs['recorder'].stop(timeout=60) != 0:
                raise GraphFailed('recorder did not stop cleanly:\n' + procs['recorder'].log()[-2000:])
            dropped = link.dropped()
        finally:
            for p in procs.values():
                p.stop(timeout=10)
    sim_log = procs['sim'].log()
    ctrl_log = procs['controller'].log()
    a = analyze_bag(out)
    m = a.metrics

    def num(key, text):
        mm = re.search(rf'{key}=(\d+)', text)
        return int(mm.group(1)) if mm else None

    res = {
        'loss': loss,
        'bag': os.path.abspath(out),
        'log_dir': log_dir,
        'diverged_at': a.diverged_at if a.diverged_at is not None else (float('nan') if diverged else None),
        'e1_rms': [float(v) for v in m.e1_rms],
        'e1_max': [float(v) for v in m.e1_max],
        'residual_max': m.residual_max,
        'residual_tolerance': a.residual_tolerance,
        'residual_ok': a.residual_ok,
        'states': num('states', sim_log),
        'lost_periods': num('lost_periods', sim_log),
        'missed_periods': num('missed', sim_log),
        'lag_waits': num('lag_waits', sim_log),
        'skipped_states': (
            int(mm.group(1)) if (mm := re.search(r'states answered, (\d+) skipped', ctrl_log)) else None
        ),
        'dropped_packets': dropped,
        'sim_summary': next((ln for ln in sim_log.splitlines() if 'sim finished' in ln), ''),
    }
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--loss', default='0,1,5,10', help='loss rates in percent (comma-separated)')
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--json', help='write the results here')
    ap.add_argument('--keep', help='keep the bags and logs under this folder')
    args = ap.parse_args(argv)

    def on_term(signum, _frame):  # SIGTERM too: the finally clauses remove the namespaces
        raise KeyboardInterrupt(f'signal {signum}')

    signal.signal(signal.SIGTERM, on_term)
    why = unavailable()
    if why:
        print(f'bench_lossy: cannot run here: {why}', file=sys.stderr)
        return 2
    base = args.keep or tempfile.mkdtemp(prefix='bench_lossy_')
    rows = []
    print(
        f'{"loss %":>6} {"e1 rms [rad]":>22} {"e1 max [rad]":>22} {"residual/tol":>14} '
        f'{"lost":>6} {"missed":>7} {"skipped":>8} {"dropped (s,c)":>14}'
    )
    for pct in [float(x) for x in args.loss.split(',')]:
        d = os.path.join(base, f'loss_{pct:g}')
        try:
            r = run_lossy(os.path.join(d, 'bag'), pct / 100.0, args.duration, os.path.join(d, 'logs'))
        except GraphFailed as exc:
            print(f'{pct:6g} failed: {str(exc).splitlines()[0]}')
            rows.append({'loss': pct / 100.0, 'error': str(exc)})
            continue
        rows.append(r)
        if r['diverged_at'] is not None:
            print(
                f'{pct:6g} plant diverged at t = {r["diverged_at"]:.3f} s (e1 max '
                f"{[round(v, 3) for v in r['e1_max']]} rad)"
            )
            continue
        rt = (
            f"{r['residual_max']:.3g}/{r['residual_tolerance']:.3g}"
            if r['residual_max'] is not None
            else 'n/a'
        )
        print(
            f"{pct:6g} {str([round(v, 4) for v in r['e1_rms']]):>22} "
            f"{str([round(v, 4) for v in r['e1_max']]):>22} {rt:>14} {r['lost_periods']!s:>6} "
            f"{r['missed_periods']!s:>7} {r['skipped_states']!s:>8} {str(r['dropped_packets']):>14}"
        )
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(rows, f, indent=1)
    if not args.keep:
        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
