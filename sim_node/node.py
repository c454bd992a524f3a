"""sim_node (node name ``sim``): the simulated arm (robot_hinf_control.plant.Plant) as a ROS 2 node.

Publishes ``joint_states`` (stamp = simulation time k * period_ns; position, velocity and the
effort applied over the period that ends at the stamp: u_{k-1}, zeros at k = 0, elastic link
joints: the spring torque K (qm - ql)), ``disturbance`` (w(t_k) in ``effort``, held by the
plant over the period that starts at the stamp), ``sim/true_parameters`` (transient-local,
once), ``/clock`` when ``publish_clock``, ``/diagnostics`` at 1 Hz. Subscribes
``effort_commands`` (joint1, joint2), applied with a zero-order hold (saturated at
``effort_limit``, 0 = none, the only live parameter).

Pairing: commands carry no stamp; the controller answers every state with one command, so
the n-th command received answers the n-th state published that is still unanswered. A
command that arrives while no state is unanswered (e.g. the controller's zero effort after
its state timeout) is ``unsolicited``: counted and dropped. A command of the wrong length or
with non-finite values still consumes its pairing slot (it *is* the answer), but is ignored
and the previous command is held (counted as ``wrong_length`` / ``non_finite`` /
``malformed``, logged once per kind, then at most every 5 s).

Start: before state 0 the node waits until ``joint_states`` has a matched subscriber (and as
many matched subscribers as the graph shows, so a recorder started first is matched too; after
2 s with at least one it goes on with a warning), ``effort_commands`` has a matched publisher,
and the ``disturbance`` (and ``/clock``) publishers are matched to every subscriber the graph
shows; then it waits until these counts have not changed for 0.5 s (endpoint discovery on a
busy host trickles in), so a recorder or probe that was started first is matched. Parameter services are served meanwhile.

Modes:

* ``lockstep``: publish state k, wait (without timeout) for its command, integrate one period
  (RK4, ``substeps``) with u_k and w(t_k) held, publish state k + 1. Deterministic; the samples
  are those of ``robot_hinf_control.simulate.simulate(plant, law, duration, 'sampled')``.
* ``realtime``: a wall-clock schedule at ``rate_hz``. State k is published at tick k; the plant
  is integrated as soon as its command arrives; if it has not arrived by tick k + 1 the last
  command is held, the period counted ``missed`` and the plant integrated then. A late
  command is kept as the latest command (held from then on). A tick that wakes more than one
  period late is not caught up by a burst: the schedule is re-anchored (``late_ticks``), so
  simulation time slips behind wall time instead.

With ``duration`` > 0 the node publishes states k = 0..N (t_N = duration), waits for the
command answering state N (lockstep: forever; realtime: at most 1 s), waits (at most 5 s) until
every reliable subscriber has acknowledged every sample, and exits 0, logging a
one-line summary ("sim finished: ...": achieved rate, state -> command latency median, p99,
max, missed periods, late ticks, speed as a multiple of real time).

Loop: see robot_hinf_control.nodes.common (raw CDR in and out via robot_hinf_control.bag.cdr,
a hand-rolled wait set, ``spin_once(0)`` every 20 ms for the parameter services) and
bench/bench_ros_loop.py.
SIGINT and SIGTERM end the node with exit code 0.
"""
import sys
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from robot_hinf_control import params as P
from robot_hinf_control.bag import cdr
from robot_hinf_control.nodes import common as C
from robot_hinf_control.plant import Plant

CMD_KINDS = ('malformed', 'wrong_length', 'non_finite', 'unsolicited')
SETTLE_S = 0.5            # the matched counts must hold still this long before state 0
ACK_TIMEOUT_S = 5.0       # at the end: wait this long for every subscriber to acknowledge
SLACK_NS = 400_000         # realtime: slow work only with this much time left before the tick
DIST_CHUNK = 200          # disturbance samples evaluated per numpy call
LAT_RING = 1 << 17        # latencies kept for percentiles when running unbounded


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim', **kwargs)
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.values = C.declare_table(self, 'sim')
        self.plant = Plant(self.values)
        pl = self.plant
        self.x = pl.initial_state()
        self.mode = self.values['mode']
        self.period_ns = pl.period_ns
        duration = float(self.values['duration'])
        self.n_last = int(round(duration * 1e9 / self.period_ns)) if duration > 0 else None

        qos = C.data_qos(self.values['qos_depth'])
        self.pub_js = self.create_publisher(JointState, 'joint_states', qos)
        self.pub_dist = self.create_publisher(JointState, 'disturbance', qos)
        self.pub_true = self.create_publisher(JointState, 'sim/true_parameters', C.latched_qos())
        self.pub_clock = (self.create_publisher(Clock, '/clock', qos)
                          if self.values['publish_clock'] else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', C.diagnostics_qos())
        self.sub_cmd = self.create_subscription(
            Float64MultiArray, 'effort_commands', lambda _m: None, qos,
            callback_group=C.ManualGroup(), raw=True)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        n = len(pl.joint_names)
        self.enc_js = cdr.JointStateEncoder(pl.joint_names, (n, n, n))
        self.enc_dist = cdr.JointStateEncoder(pl.disturbance_names, (0, 0, pl.nw))
        self.rejects = C.KindLog(self.get_logger(), CMD_KINDS)
        self.loop = C.FastLoop(self, [self.sub_cmd])
        pl.step(pl.initial_state(), np.zeros(2), np.zeros(pl.nw))   # load the numba kernels now

        self.k = 0                     # index of the last published state
        self.answered = 0              # states answered so far (= index of the oldest unanswered)
        self.u_held = np.zeros(2)      # latest valid command
        self.u_applied = np.zeros(2)
        self.stepped = False           # state k already integrated to k + 1
        self.w = np.zeros(pl.nw)
        self._dist_k0 = 0
        self._dist = np.zeros((0, pl.nw))
        self.t_pub = np.zeros(LAT_RING, dtype=np.int64)
        self.lat = []                  # state -> command latencies [ns]
        self.missed = 0
        self.late_ticks = 0
        self.step_stats = C.Stats()
        self.phase = 'waiting for subscribers'
        self.t_start = None
        self.rate_k0 = 0
        self.rate_t0 = time.monotonic()
        self.get_logger().info(
            f"model '{pl.model}', {self.mode} at {pl.rate_hz:g} Hz, "
            f"duration {'unbounded' if self.n_last is None else f'{duration:g} s ({self.n_last + 1} states)'}")

    # ----------------------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        for prm in parameters:
            if prm.name != 'effort_limit':
                continue
            try:
                v = P.coerce('sim', 'effort_limit', C.parameter_value(prm))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.plant.effort_limit = float(v)
        return SetParametersResult(successful=True)

    # -------------------------------------------------------------------------- helpers
    def _disturbance(self, k):
        i = k - self._dist_k0
        if not 0 <= i < self._dist.shape[0]:
            self._dist_k0 = k
            ks = np.arange(k, k + DIST_CHUNK, dtype=np.int64)
            self._dist = self.plant.disturbance.eval_many((ks * self.period_ns) * 1e-9)
            i = 0
        return self._dist[i]

    def publish_true_parameters(self):
        from sensor_msgs.msg import JointState
        labels, values = self.plant.true_parameters()
        msg = JointState()
        msg.name = list(labels)
        msg.position = [float(v) for v in values]
        self.pub_true.publish(msg)

    def publish_state(self):
        """Publish state self.k (x, applied effort, disturbance, clock)."""
        k = self.k
        t_ns = k * self.period_ns
        pos, vel = C.unpack_state(self.x)
        eff = self.plant.joint_efforts(self.x, self.u_applied)
        self.pub_js.publish(self.enc_js.encode(t_ns, pos, vel, eff))
        self.t_pub[k % LAT_RING] = time.perf_counter_ns()
        self.stepped = False
        self.w = self._disturbance(k)
        self.pub_dist.publish(self.enc_dist.encode(t_ns, (), (), self.w))
        if self.pub_clock is not None:
            self.pub_clock.publish(cdr.encode_clock(t_ns))

    def step(self, u):
        """Integrate state k -> k + 1 with u (and w(t_k)) held."""
        t0 = time.perf_counter()
        self.u_applied = self.plant.step(self.x, u, self.w)
        self.stepped = True
        self.step_stats.add(time.perf_counter() - t0)

    def take_commands(self):
        """Take every queued command; returns True if the answer to state k arrived."""
        got = False
        while True:
            data = self.loop.take(self.sub_cmd)
            if data is None:
                return got
            now = time.perf_counter_ns()
            if self.answered > self.k:
                self.rejects.hit('unsolicited', 'effort_commands with no state waiting for it')
                continue
            idx = self.answered
            self.answered += 1
            if idx == self.k:
                got = True
            self.lat.append(now - int(self.t_pub[idx % LAT_RING]))
            if len(self.lat) > 4 * LAT_RING:
                del self.lat[:-LAT_RING]
            try:
                u = cdr.decode_float64_multiarray(data)
            except cdr.CdrError as exc:
                self.rejects.hit('malformed', f'malformed effort_commands ({exc})')
                continue
            if u.size != 2:
                self.rejects.hit('wrong_length', f'effort_commands with {u.size} values (need 2)')
                continue
            if not np.isfinite(u).all():
                self.rejects.hit('non_finite', f'effort_commands not finite: {u.tolist()}')
                continue
            self.u_held = u

    # ------------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self, now):
        n, mean, mx = self.step_stats.take()
        dt = now - self.rate_t0
        rate = (self.k - self.rate_k0) / dt if dt > 0 else 0.0
        self.rate_k0, self.rate_t0 = self.k, now
        lat = np.asarray(self.lat[-2000:], dtype=float) * 1e-3
        if self.phase != 'running':
            level, msg = C.WARN, self.phase
        elif self.rejects.total or self.missed:
            level, msg = C.WARN, f'running; {self.missed} missed periods, {self.rejects.total} commands rejected'
        else:
            level, msg = C.OK, 'running'
        values = {'mode': self.mode, 'model': self.plant.model, 'state_index': self.k,
                  'sim_time_s': self.k * self.period_ns * 1e-9, 'rate_hz': rate,
                  'target_rate_hz': self.plant.rate_hz,
                  'step_compute_time_mean_us': mean * 1e6, 'step_compute_time_max_us': mx * 1e6,
                  'latency_median_us': float(np.median(lat)) if lat.size else float('nan'),
                  'latency_max_us': float(lat.max()) if lat.size else float('nan'),
                  'missed_periods': self.missed, 'late_ticks': self.late_ticks,
                  'rejected_total': self.rejects.total}
        for kk, c in self.rejects.counts.items():
            values[f'rejected_{kk}'] = c
        self.pub_diag.publish(cdr.encode_diagnostic_array(
            self.get_clock().now().nanoseconds,
            [(level, self.get_fully_qualified_name(), msg, 'robot_hinf_control', values)]))

    def summary(self):
        wall = time.monotonic() - self.t_start if self.t_start else 0.0
        lat = np.asarray(self.lat, dtype=float) * 1e-3
        sim_t = self.k * self.period_ns * 1e-9
        q = (lambda p: float(np.percentile(lat, p))) if lat.size else (lambda p: float('nan'))
        return (f'sim finished: mode={self.mode} states={self.k + 1} wall={wall:.3f}s '
                f'rate={self.k / wall if wall > 0 else 0:.1f}Hz xRT={sim_t / wall if wall > 0 else 0:.2f} '
                f'latency_us median={q(50):.1f} p99={q(99):.1f} max={lat.max() if lat.size else float("nan"):.1f} '
                f'missed={self.missed} late_ticks={self.late_ticks} '
                f'rejected={self.rejects.total} ({", ".join(f"{k}={v}" for k, v in self.rejects.counts.items() if v)})')

    # ------------------------------------------------------------------------------ loops
    def wait_for_match(self, executor):
        logged = 0.0
        settle = None
        last_counts = None
        t0 = time.monotonic()
        while C.ok(self):
            now = time.monotonic()
            js = self.pub_js.get_subscription_count()
            need = [js >= 1, self.sub_cmd.get_publisher_count() >= 1]
            relaxed = now - t0 > 2.0 and all(need)
            if not relaxed:
                need.append(js >= self.count_subscribers(self.pub_js.topic_name))
                need.append(self.pub_dist.get_subscription_count()
                            >= self.count_subscribers(self.pub_dist.topic_name))
                if self.pub_clock is not None:
                    need.append(self.pub_clock.get_subscription_count()
                                >= self.count_subscribers(self.pub_clock.topic_name))
            counts = (js, self.count_subscribers(self.pub_js.topic_name),
                      self.pub_dist.get_subscription_count(), self.sub_cmd.get_publisher_count())
            if counts != last_counts:
                settle = None          # the graph is still changing
                last_counts = counts
            if all(need):
                if settle is None:
                    settle = now + SETTLE_S
                elif now >= settle:
                    who = sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in
                                 self.get_subscriptions_info_by_topic(
                                     self.pub_js.topic_name))
                    self.get_logger().info(
                        f'matched ({js} joint_states subscribers {who}, '
                        f'{self.sub_cmd.get_publisher_count()} effort_commands publishers): starting')
                    return True
            else:
                settle = None
            if now - logged > 5.0:
                logged = now
                self.get_logger().info('waiting for a joint_states subscriber and an '
                                       'effort_commands publisher')
            executor.spin_once(timeout_sec=0.02)
        return False

    def run(self, executor):
        self.publish_true_parameters()
        if not self.wait_for_match(executor):
            return
        self.phase = 'running'
        self.t_start = time.monotonic()
        self.rate_t0 = self.t_start
        self.publish_state()
        if self.mode == 'lockstep':
            self._run_lockstep(executor)
        else:
            self._run_realtime(executor)
        if C.ok(self):
            self.phase = 'finished'
            self.publish_diagnostics(time.monotonic())
            self.get_logger().info(self.summary())
            # the last states must reach every (slower) subscriber before the node goes away
            from rclpy.duration import Duration
            end = time.monotonic() + ACK_TIMEOUT_S
            for pub in (self.pub_js, self.pub_dist, self.pub_clock, self.pub_true):
                left = max(end - time.monotonic(), 0.0)
                if pub is not None and not pub.wait_for_all_acked(Duration(seconds=left)):
                    self.get_logger().warning(f'{pub.topic_name}: not every sample acknowledged')

    def _maybe_diag(self, now):
        if now >= self._next_diag:
            self.publish_diagnostics(now)
            self._next_diag = now + 1.0

    def _run_lockstep(self, executor):
        loop = self.loop
        self._next_diag = time.monotonic() + 1.0
        last_warn = time.monotonic()
        while C.ok(self):
            if loop.wait(20_000_000) and self.take_commands():
                if self.n_last is not None and self.k >= self.n_last:
                    return
                self.step(self.u_held)
                self.k += 1
                self.publish_state()
                last_warn = time.monotonic()
            else:
                now = time.monotonic()
                if now - last_warn > 5.0:
                    last_warn = now
                    self.get_logger().warning(f'lockstep: still waiting for the command of state {self.k}')
            now = time.monotonic()
            self._maybe_diag(now)
            loop.service(executor)

    def _run_realtime(self, executor):
        loop = self.loop
        period = self.period_ns
        next_tick = time.monotonic_ns() + period
        self._next_diag = time.monotonic() + 1.0
        final_deadline = None
        self._slow_due = time.monotonic() + 0.2
        while C.ok(self):
            now = time.monotonic_ns()
            if final_deadline is not None:
                if self.answered > self.k or now >= final_deadline:
                    return
                timeout = final_deadline - now
            else:
                timeout = next_tick - now
            if timeout > 0 and loop.wait(timeout):
                if self.take_commands() and not self.stepped and final_deadline is None:
                    self.step(self.u_held)
                    # slack until the next tick: diagnostics and parameter services, only if
                    # enough of it is left (or they have waited too long)
                    t = time.monotonic()
                    if next_tick - time.monotonic_ns() > SLACK_NS or t > self._slow_due:
                        self._maybe_diag(t)
                        loop.service(executor)
                        self._slow_due = t + 0.2
                continue
            if final_deadline is not None:
                continue
            now = time.monotonic_ns()
            if now < next_tick:
                continue
            if not self.stepped:
                self.missed += 1
                self.step(self.u_held)
            self.k += 1
            self.publish_state()
            if self.n_last is not None and self.k >= self.n_last:
                final_deadline = time.monotonic_ns() + max(10 * period, 1_000_000_000)
            if now - next_tick > period:
                self.late_ticks += 1
                next_tick = now + period
            else:
                next_tick += period


def main(args=None):
    return C.run_node(SimNode, 'sim', args)


if __name__ == '__main__':
    sys.exit(main())
