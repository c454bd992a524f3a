#!/usr/bin/env python3
"""Benchmark of the sim <-> controller loop over DDS: which loop holds 1 kHz?

Variants (each = two processes, the sim side measures):

* ``loop``: the real ``sim_node`` and ``controller_node`` (raw CDR, hand-rolled wait set,
  ``spin_once(0)`` every 20 ms for the slow entities);
* ``loop+recorder``: the same with ``bag_recorder`` recording every topic (the real graph);
* ``loop-async``: the real nodes with ``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS``;
* ``single``: a textbook rclpy pair, SingleThreadedExecutor, typed messages, a wall timer at
  ``rate_hz`` in the sim and a subscription callback in the controller (same Plant/Law work,
  same four controller outputs);
* ``events``: the same pair on rclpy.experimental EventsExecutor.

For each: a realtime run of ``--duration`` s at ``--rate`` Hz prints the achieved rate,
latency from state publication to command arrival at the sim (median, p99, max), missed
periods (states whose command had not arrived by the next tick) and late ticks (timer wake-ups
more than one period late; none of the loops catches up with a burst), then a lockstep run
prints its speed as a multiple of real time. The load average is printed because this is a
shared 2-core machine.

    python bench/bench_ros_loop.py [--duration 10] [--rate 1000] [--variants loop,single,events]

Findings on the project's 2-vCPU VM (2026-12-12, 10 s at 1 kHz, load average 0.4-1.8 from other
users' jobs; numbers vary run to run by +-20 %):

* platform: even a bare ``time.sleep`` loop at 1 kHz wakes > 1 ms late 1.5-2.5 % of the time,
  max 30-160 ms, with or without SCHED_FIFO (the stalls are the host's, not the guest's
  scheduler). That alone rules out p99 <= 1 ms for anything here; realtime runs reach
  ~880-920 Hz (late ticks re-anchor the schedule instead of bursting), 3-5 % missed periods,
  latency median 370-430 us, p99 5-11 ms.
* realtime, the executors vs the loop: ``events`` ~840-940 Hz with about as many missed
  periods as ``loop`` (the platform dominates), ``single`` ~870-920 Hz with 3x more misses.
* lockstep (no timer, back-to-back round trips): ``loop`` 2.3-2.6x real time (median
  state -> command 190-230 us); ``single`` 1.5-1.75x, ``events`` 1.8-2.3x;
  ``loop-async`` (Fast DDS asynchronous publication) 1.3-1.4x, i.e. worse: the publisher
  thread hop costs more than it saves; with the recorder as a third process 1.6-2.0x.
* what limits the rate: per-message DDS cost, not Python arithmetic. Law evaluation, Euler
  update, RK4 step, CDR encode/decode together take ~20 us per step; one inter-process
  publish costs ~30 us (rclpy -> rcl -> rmw_fastrtps -> Fast DDS SHM), and every hop costs
  ~60-100 us of wake-up (DDS receive thread -> wait set -> Python). A cycle has 7 publishes
  (sim: joint_states, disturbance; controller: command, error, reference, estimates) and 2
  hops. Typed rclpy messages add ~25 us per JointState and the executors ~150-300 us per
  callback, hence the gap to ``single``/``events``.
* rclpy 7.1.6 EventsExecutor: ``spin()`` runs no callback at all (``spin_once`` works, used
  here) and the process ignores SIGTERM/SIGINT in ``spin()``.
"""

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

SUMMARY = re.compile(
    r'sim finished: mode=(\w+) states=(\d+) wall=([\d.]+)s rate=([\d.]+)Hz '
    r'xRT=([\d.]+) latency_us median=([\d.na]+) p99=([\d.na]+) max=([\d.na]+) '
    r'.*?missed=(\d+) late_ticks=(\d+)'
)


def env_for(domain, extra=None):
    env = dict(os.environ)
    env['PYTHONPATH'] = ROOT + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    env.update(extra or {})
    return env


def _start(cmd, log, env):
    return subprocess.Popen(cmd, stdout=open(log, 'w'), stderr=subprocess.STDOUT, env=env, cwd=ROOT)


def _stop(p, timeout=10):
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    try:
        p.wait(timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5)


def run_pair(variant, mode, duration, rate, domain, tmp):
    """One run; returns the parsed summary dict (or an error string)."""
    py = sys.executable
    extra = {'RMW_FASTRTPS_PUBLICATION_MODE': 'ASYNCHRONOUS'} if variant == 'loop-async' else {}
    env = env_for(domain, extra)
    procs = []
    sim_log = os.path.join(tmp, f'{variant}_{mode}_sim.log')
    try:
        if variant.startswith('loop'):
            p = ['-p', f'mode:={mode}', '-p', f'duration:={float(duration)}', '-p', f'rate_hz:={float(rate)}']
            if variant == 'loop+recorder':
                out = os.path.join(tmp, f'bag_{mode}')
                procs.append(
                    _start(
                        [
                            py,
                            '-m',
                            'robot_hinf_control.nodes.bag_recorder',
                            '--ros-args',
                            '-p',
                            f'output:={out}',
                        ],
                        os.path.join(tmp, f'rec_{mode}.log'),
                        env,
                    )
                )
                end = time.time() + 30
                while not os.path.exists(os.path.join(out, '.ready')) and time.time() < end:
                    time.sleep(0.05)
            procs.append(
                _start(
                    [
                        py,
                        '-m',
                        'robot_hinf_control.nodes.controller_node',
                        '--ros-args',
                        '-p',
                        'state_timeout:=5.0',
                    ],
                    os.path.join(tmp, f'{variant}_{mode}_ctrl.log'),
                    env,
                )
            )
            if variant == 'loop+recorder':
                time.sleep(1.0)
            sim = _start([py, '-m', 'sim_node.node', '--ros-args', *p], sim_log, env)
        else:
            procs.append(
                _start(
                    [py, __file__, '--role', 'ctrl', '--executor', variant],
                    os.path.join(tmp, f'{variant}_{mode}_ctrl.log'),
                    env,
                )
            )
            sim = _start(
                [
                    py,
                    __file__,
                    '--role',
                    'sim',
                    '--executor',
                    variant,
                    '--mode',
                    mode,
                    '--duration',
                    str(duration),
                    '--rate',
                    str(rate),
                ],
                sim_log,
                env,
            )
        try:
            sim.wait(60 + 10 * duration)
        except subprocess.TimeoutExpired:
            sim.kill()
            return 'timeout'
    finally:
        for p in reversed(procs):
            _stop(p)
    text = open(sim_log).read()
    m = SUMMARY.search(text)
    if not m:
        return 'no summary: ' + text[-500:]
    keys = ('mode', 'states', 'wall', 'rate', 'xrt', 'median', 'p99', 'max', 'missed', 'late')
    return dict(zip(keys, [m.group(1)] + [float(g) for g in m.groups()[1:]]))


# ------------------------------------------------------------- executor-based reference pair


def _executor(kind, context=None):
    if kind == 'events':
        from rclpy.experimental.events_executor import EventsExecutor

        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def role_ctrl(kind):
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from robot_hinf_control.control.laws import make_law
    from robot_hinf_control.nodes.qos import data_qos
    from robot_hinf_control.model.limits import saturate

    rclpy.init()
    node = Node('controller')
    law = make_law({})
    th = law.thhat0.copy()
    state = {'pending': None, 't': None}
    qos = data_qos(1000)
    pub = node.create_publisher(Float64MultiArray, 'effort_commands', qos)
    pubs = [
        node.create_publisher(JointState, t, qos)
        for t in ('controller/tracking_error', 'controller/reference', 'controller/parameter_estimates')
    ]

    def on_state(msg):
        try:
            _on_state(msg)
        except Exception as exc:  # noqa: BLE001 - EventsExecutor would swallow it
            print(f'controller callback failed: {exc!r}', flush=True)
            raise

    def _on_state(msg):
        t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        x = np.array([*msg.position, *msg.velocity])
        if state['pending'] is not None:
            th[:] += (t_ns - state['t']) * 1e-9 * state['pending']
            law.post_step(th)
        ref = law.reference(t_ns * 1e-9)
        u, rate = law.evaluate(x, ref, th)
        saturate(u, law.effort_limit)
        pub.publish(Float64MultiArray(data=u.tolist()))
        stamp = msg.header.stamp
        e = JointState(
            name=['joint1', 'joint2'],
            position=(x[0:2] - ref[0]).tolist(),
            velocity=(x[2:4] - ref[1]).tolist(),
        )
        e.header.stamp = stamp
        r = JointState(
            name=['joint1', 'joint2'],
            position=ref[0].tolist(),
            velocity=ref[1].tolist(),
            effort=ref[2].tolist(),
        )
        r.header.stamp = stamp
        est = JointState(name=list(law.labels), position=th.tolist())
        est.header.stamp = stamp
        for p, m in zip(pubs, (e, r, est)):
            p.publish(m)
        state['pending'], state['t'] = rate, t_ns

    node.create_subscription(JointState, 'joint_states', on_state, qos)
    ex = _executor(kind)
    ex.add_node(node)
    try:
        # EventsExecutor.spin() of rclpy 7.1.6 runs nothing at all (spin_once works)
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


def role_sim(kind, mode, duration, rate):
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from robot_hinf_control.nodes.qos import data_qos
    from robot_hinf_control.model.plant import make_plant

    rclpy.init()
    node = Node('sim')
    plant = make_plant({'rate_hz': rate})
    qos = data_qos(1000)
    pub = node.create_publisher(JointState, 'joint_states', qos)
    n_last = int(round(duration * 1e9 / plant.period_ns))
    s = {
        'k': 0,
        'answered': 0,
        'u': np.zeros(2),
        'x': plant.initial_state(),
        'stepped': False,
        'missed': 0,
        'late': 0,
        'tick0': None,
        'lat': [],
        't_pub': {},
        'uap': np.zeros(2),
    }
    done = Future()

    def publish():
        k = s['k']
        t_ns = k * plant.period_ns
        x = s['x']
        m = JointState(
            name=['joint1', 'joint2'],
            position=x[0:2].tolist(),
            velocity=x[2:4].tolist(),
            effort=s['uap'].tolist(),
        )
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        pub.publish(m)
        s['t_pub'][k] = time.perf_counter_ns()
        s['stepped'] = False
        s['w'] = plant.disturbance.eval(t_ns * 1e-9)

    def step():
        s['uap'] = plant.step(s['x'], s['u'], s['w'])
        s['stepped'] = True

    def on_cmd(msg):
        now = time.perf_counter_ns()
        if s['answered'] > s['k']:
            return
        idx = s['answered']
        s['answered'] += 1
        s['lat'].append(now - s['t_pub'].pop(idx))
        s['u'] = np.array(msg.data)
        if idx != s['k']:
            return
        if mode == 'lockstep':
            if s['k'] >= n_last:
                done.set_result(True)
                return
            step()
            s['k'] += 1
            publish()
        elif not s['stepped']:
            step()

    def on_tick():
        now = time.monotonic_ns()
        expected = s['tick0'] + (s['k'] + 1) * plant.period_ns
        if now - expected > plant.period_ns:
            s['late'] += 1
            s['tick0'] = now - (s['k'] + 1) * plant.period_ns
        if s['k'] >= n_last:
            if s['answered'] > s['k'] or now - expected > 1e9:
                done.set_result(True)
            return
        if not s['stepped']:
            s['missed'] += 1
            step()
        s['k'] += 1
        publish()

    node.create_subscription(Float64MultiArray, 'effort_commands', on_cmd, qos)
    ex = _executor(kind)
    ex.add_node(node)
    try:
        while pub.get_subscription_count() < 1 or node.count_publishers('effort_commands') < 1:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.3)
        t0 = time.monotonic()
        s['tick0'] = time.monotonic_ns()
        publish()
        if mode == 'realtime':
            node.create_timer(plant.period_ns * 1e-9, on_tick)
        ex.spin_until_future_complete(done, timeout_sec=60 + 10 * duration)
        wall = time.monotonic() - t0
        lat = np.asarray(s['lat'], dtype=float) * 1e-3
        sim_t = s['k'] * plant.period_ns * 1e-9
        print(
            f"sim finished: mode={mode} states={s['k'] + 1} wall={wall:.3f}s "
            f"rate={s['k'] / wall:.1f}Hz xRT={sim_t / wall:.2f} latency_us median={np.median(lat):.1f} "
            f"p99={np.percentile(lat, 99):.1f} max={lat.max():.1f} missed={s['missed']} "
            f"late_ticks={s['late']}",
            flush=True,
        )
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


# ------------------------------------------------------------------------ platform baseline


def platform_jitter(rate, seconds):
    """A bare 1/rate sleep loop in this process: how late does the OS wake us (no DDS)?"""
    import ctypes

    try:
        ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK = 1 ns
    except (OSError, AttributeError):
        pass
    period = int(round(1e9 / rate))
    n = int(seconds * rate)
    over = np.empty(n)
    nxt = time.monotonic_ns() + period
    for i in range(n):
        d = nxt - time.monotonic_ns()
        if d > 0:
            time.sleep(d * 1e-9)
        now = time.monotonic_ns()
        over[i] = (now - nxt) * 1e-3
        nxt += period
        if now - nxt > period:
            nxt = now + period
    return over


# --------------------------------------------------------------------------------- main


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=10.0, help='realtime run [s]')
    ap.add_argument(
        '--lockstep-duration',
        type=float,
        default=None,
        help='lockstep run [s of sim time] (default = --duration)',
    )
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--variants', default='loop,loop+recorder,loop-async,single,events')
    ap.add_argument('--domain', type=int, default=None)
    ap.add_argument('--role', choices=('sim', 'ctrl'), help=argparse.SUPPRESS)
    ap.add_argument('--executor', default='single', help=argparse.SUPPRESS)
    ap.add_argument('--mode', default='realtime', help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role == 'ctrl':
        return role_ctrl(a.executor)
    if a.role == 'sim':
        return role_sim(a.executor, a.mode, a.duration, a.rate)
    domain = a.domain if a.domain is not None else 101 + os.getpid() % 100
    domain = 1 + domain % 100
    tmp = tempfile.mkdtemp(prefix='bench_ros_loop_')
    print(
        f'# {a.rate:g} Hz, realtime {a.duration:g} s, logs in {tmp}, ROS_DOMAIN_ID={domain}, '
        f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}'
    )
    hdr = (
        f'{"variant":14s} {"mode":9s} {"rate Hz":>8s} {"med us":>8s} {"p99 us":>8s} {"max us":>9s} '
        f'{"missed":>7s} {"late":>5s} {"xRT":>6s} {"load":>5s}'
    )
    over = platform_jitter(a.rate, min(a.duration, 5.0))
    print(
        f'# platform: bare sleep loop at {a.rate:g} Hz, wake-up lateness median {np.median(over):.1f} us, '
        f'p99 {np.percentile(over, 99):.1f} us, max {over.max():.1f} us, '
        f'{int((over > 1e6 / a.rate).sum())} of {over.size} wake-ups > 1 period late'
    )
    print(hdr)
    for v in a.variants.split(','):
        for mode, dur in (('realtime', a.duration), ('lockstep', a.lockstep_duration or a.duration)):
            load = os.getloadavg()[0]
            r = run_pair(v, mode, dur, a.rate, domain, tmp)
            if isinstance(r, str):
                print(f'{v:14s} {mode:9s} FAILED {r}')
                continue
            print(
                f"{v:14s} {mode:9s} {r['rate']:8.1f} {r['median']:8.1f} {r['p99']:8.1f} "
                f"{r['max']:9.1f} {int(r['missed']):7d} {int(r['late']):5d} {r['xrt']:6.2f} {load:5.2f}",
                flush=True,
            )
    return 0


if __name__ == '__main__':
    sys.exit(main())
