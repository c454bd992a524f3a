"""controller_node (node name ``controller``): the sampled-data control law as a ROS 2 node.

Topics (interfaces.md): subscribes ``joint_states``; publishes ``effort_commands``,
``controller/parameter_estimates``, ``controller/reference``, ``controller/tracking_error``,
``/diagnostics``; service ``~/reset`` (std_srvs/Trigger) restores the initial estimates.
Every parameter of ``params.CONTROLLER`` is declared with a descriptor.

One step per accepted state (docs/architecture.md "Sampled-data step"), at the state's
stamp t_k (simulation time, never wall time):

1. the pending Euler update of the estimates, ``thhat_k = thhat_{k-1} + dt * rate_{k-1}``
   with ``dt = (t_k - t_{k-1}) * 1e-9`` from the stamps, then ``law.post_step(thhat_k)``;
2. ``u_k, rate_k = law.evaluate(x_k, ref(t_k), thhat_k)``, u_k saturated at the law's
   ``effort_limit`` (0 = none);
3. publish ``effort_commands`` first (it is what the sim waits for), then tracking error,
   reference and (every ``estimate_publish_decimation``-th step, counted from the first
   accepted state) the estimates thhat_k, all stamped t_k. A law without estimates
   (``pd``, ``computed_torque``, ...) publishes no estimates at all.

Decisions where the contract is silent:

* Validation, in this order: CDR parse (``malformed``), names (``duplicate_name``,
  ``unknown_name``: any name that is not an expected joint, ``missing_name``), array lengths
  (``wrong_length``: position and velocity must have one value per name, effort none or one
  per name), ``non_finite`` (position, velocity, effort), ``old_stamp`` (stamp <= the last
  accepted one). Expected names: rigid ``joint1, joint2``; elastic also ``joint1_motor,
  joint2_motor`` (matched by name, any order). A rejected state is dropped without an answer
  (the sim sees a missing command, which is what happened), counted per kind (diagnostics
  ``rejected_<kind>``) and logged once per kind, then at most every 5 s; the estimator is
  never touched.
* ``state_timeout`` is armed by the first accepted state (before it the node is WARN
  "waiting for joint_states" and publishes nothing: an unsolicited command would be paired
  with a state the sim has not published yet). After ``state_timeout`` wall-clock seconds
  without an accepted state the node is ERROR and publishes zero effort every 20 ms (a
  watchdog that keeps the actuators at zero without flooding a graph that has stopped). When states resume, the pending estimate update is
  discarded (a stale rate over a long gap would be an arbitrary jump) and the loop restarts.
* Live gain changes (``ros2 param set``): the new values are merged into a new
  ``Law.with_changes``; a GainError (or a value outside the table's type/range) refuses the
  whole change with the law's reason and the running law keeps its gains. On success the
  gains are swapped between two steps; the estimates and the pending update are kept.
  ``state_timeout`` and ``estimate_publish_decimation`` apply to the node itself.
* Start-up: when the first state arrives, the controller first waits (at most 3 s) until it
  has been up for 1 s (time to discover the participants already running) and each output
  publisher is matched with every subscriber the graph shows (the sim applies the same rule
  to its own topics), so a recorder started first records every step. Started before the
  sim, as run_graph does, this costs nothing.
* ``~/reset`` sets thhat = thhat0, drops the pending update and forgets the last accepted
  stamp (so a restarted sim, whose stamps start again at 0, is followed); effective at once.

Loop (see robot_hinf_control.nodes.common.FastLoop and bench/bench_ros_loop.py): the state
subscription is raw and taken by a hand-rolled wait-set loop in the main thread (it is in a
callback group the executor never runs); JointState is decoded and every outgoing message
encoded by the raw CDR codec robot_hinf_control.bag.cdr, so no Python message object is built
per step.
Parameter services and ``~/reset`` run through ``SingleThreadedExecutor.spin_once(0)`` every
20 ms in the same thread, so parameter callbacks never race the control step. On this
project's 2-vCPU VM the lockstep loop runs at 2.3-2.6x real time at 1 kHz, against 1.5-1.7x
for the same work in executor callbacks with typed messages (1.8x with the EventsExecutor).
/diagnostics at 1 Hz (raw too). SIGINT and SIGTERM end the node with exit code 0.
"""
import sys
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from .. import params as P
from ..bag import cdr
from ..laws import GainError, Law
from ..plant import saturate
from . import common as C

REF_CHUNK = 200
OUTPUT_MATCH_TIMEOUT = 3.0
DISCOVERY_S = 1.0      # a node younger than this may not have discovered every subscriber yet
NODE_ONLY = ('state_timeout', 'estimate_publish_decimation', 'qos_depth')


class ControllerNode(Node):
    """The controller; ``run()`` is its loop (returns on shutdown)."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        self.values = C.declare_table(self, 'controller')
        self.law = Law(self.values)
        self.thhat = self.law.thhat0.copy()
        self.state_names = tuple(getattr(self.law, 'state_joint_names', None)
                                 or C.state_joint_names(self.law.model))
        self.matcher = C.StateMatcher(self.state_names)
        self.state_timeout = float(self.values['state_timeout'])
        self.decimation = int(self.values['estimate_publish_decimation'])

        qos = C.data_qos(self.values['qos_depth'])
        self.sub_state = self.create_subscription(
            JointState, 'joint_states', lambda _m: None, qos,
            callback_group=C.ManualGroup(), raw=True)
        self.pub_cmd = self.create_publisher(Float64MultiArray, 'effort_commands', qos)
        self.pub_est = self.create_publisher(JointState, 'controller/parameter_estimates', qos)
        self.pub_ref = self.create_publisher(JointState, 'controller/reference', qos)
        self.pub_err = self.create_publisher(JointState, 'controller/tracking_error', qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', C.diagnostics_qos())
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        link = tuple(self.law.joint_names)
        self.enc_ref = cdr.JointStateEncoder(link, (2, 2, 2))
        self.enc_err = cdr.JointStateEncoder(link, (2, 2, 0))
        self._make_est_encoder()
        self.zero_cmd = cdr.encode_float64_multiarray((0.0, 0.0))
        n = len(self.state_names)
        self.dec_state = cdr.JointStateEncoder(self.state_names, (n, n, n))
        self._ref_cache = None

        self.rejects = C.KindLog(self.get_logger(), C.REJECT_KINDS)
        self.pending = None          # rate_{k-1}
        self.last_t_ns = None
        self.steps = 0
        self.last_valid_wall = None
        self.timed_out = False
        self.zero_period = 0.02
        self.next_zero = 0.0
        self.zero_sent = 0
        self.compute = C.Stats()
        self.rate_steps = 0
        self.rate_t0 = time.monotonic()
        self.last_rate = 0.0
        self.loop = C.FastLoop(self, [self.sub_state])
        self._t_created = time.monotonic()
        # load the numba kernels now (from the on-disk cache), not at the first state
        x0 = np.zeros(2 * len(self.state_names))
        self.law.evaluate(x0, self.law.reference(0.0), self.thhat)
        self.law.post_step(self.thhat.copy())
        saturate(np.zeros(2), 0.0)
        self.get_logger().info(
            f"law '{self.law.name}' on model '{self.law.model}', {self.law.n_estimates} estimates, "
            f"expecting joints {', '.join(self.state_names)}")

    # ------------------------------------------------------------------ configuration
    def _make_est_encoder(self):
        labels = tuple(self.law.labels)
        self.enc_est = cdr.JointStateEncoder(labels, (len(labels), 0, 0)) if labels else None

    def _on_set_parameters(self, parameters):
        changes = {}
        table = {p.name for p in P.CONTROLLER}
        for prm in parameters:
            if prm.name not in table:
                continue
            try:
                changes[prm.name] = P.coerce('controller', prm.name, C.parameter_value(prm))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        law_changes = {k: v for k, v in changes.items() if k not in NODE_ONLY}
        new_law = None
        if law_changes:
            try:
                new_law = self.law.with_changes(law_changes)
            except (GainError, ValueError) as exc:
                self.get_logger().warning(f'refused parameter change {law_changes}: {exc}')
                return SetParametersResult(successful=False, reason=str(exc))
            if tuple(new_law.labels) != tuple(self.law.labels):
                return SetParametersResult(
                    successful=False, reason='the change would alter the estimate vector')
        if new_law is not None:
            self.law = new_law
            self.get_logger().info(f'gains changed: {law_changes}')
        if 'state_timeout' in changes:
            self.state_timeout = float(changes['state_timeout'])
        if 'estimate_publish_decimation' in changes:
            self.decimation = int(changes['estimate_publish_decimation'])
        return SetParametersResult(successful=True)

    def _on_reset(self, _request, response):
        # runs in the loop's thread between two steps, so it may act at once
        self.thhat[:] = self.law.thhat0
        self.pending = None
        self.last_t_ns = None
        self.matcher.last_t_ns = None
        response.success = True
        response.message = (f'estimates reset to thhat0 ({self.law.n_estimates} values); '
                            'stamp history cleared')
        self.get_logger().info('estimates reset to thhat0')
        return response

    # ------------------------------------------------------------------------ control step
    def on_state(self, data):
        fast = self.dec_state.decode(data)
        if fast is not None:
            t_ns, pos, vel, eff = fast
            names = self.state_names
        else:
            try:
                t_ns, names, pos, vel, eff = cdr.decode_joint_state_arrays(data)
            except cdr.CdrError as exc:
                self.rejects.hit('malformed', f'malformed joint_states ({exc})')
                return
        x, kind = self.matcher.check(names, pos, vel, eff, t_ns)
        if kind is not None:
            self.rejects.hit(kind, f'joint_states rejected: {kind} (names {list(names)}, stamp {t_ns} ns)')
            return
        t0 = time.perf_counter()
        law = self.law
        th = self.thhat
        if self.pending is not None:
            dt = (t_ns - self.last_t_ns) * 1e-9
            th += dt * self.pending
            law.post_step(th)
        ref = self._reference(law, t_ns)
        u, rate = law.evaluate(x, ref, th)
        saturate(u, law.effort_limit)
        self.pub_cmd.publish(cdr.encode_float64_multiarray(u))
        self.pub_err.publish(self.enc_err.encode(t_ns, x[0:2] - ref[0], x[2:4] - ref[1]))
        self.pub_ref.publish(self.enc_ref.encode(t_ns, ref[0], ref[1], ref[2]))
        if self.enc_est is not None and self.steps % self.decimation == 0:
            self.pub_est.publish(self.enc_est.encode(t_ns, th))
        self.pending = rate
        self._prefetch_reference(law, t_ns)
        self.last_t_ns = t_ns
        self.matcher.last_t_ns = t_ns
        self.steps += 1
        self.rate_steps += 1
        now = time.monotonic()
        self.last_valid_wall = now
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info('joint_states resumed')
        self.compute.add(time.perf_counter() - t0)

    def _reference(self, law, t_ns):
        """ref(t_k), evaluated REF_CHUNK samples ahead on the observed stamp grid (one numpy
        call per chunk instead of one per step; t = t_ns * 1e-9 exactly as offline)."""
        c = self._ref_cache
        if c is not None and c[0] is law.trajectory:
            i, r = divmod(t_ns - c[1], c[2])
            if r == 0 and 0 <= i < c[3].shape[0]:
                return c[3][i]
        step = t_ns - self.last_t_ns if self.last_t_ns is not None else 0
        if step <= 0:
            return law.reference(t_ns * 1e-9)
        return self._fill_reference(law, t_ns, step)[0]

    def _fill_reference(self, law, t_ns, step):
        ts = t_ns + np.arange(REF_CHUNK, dtype=np.int64) * step
        refs = law.trajectory.eval_many(ts * 1e-9)
        self._ref_cache = (law.trajectory, t_ns, step, refs)
        return refs

    def _prefetch_reference(self, law, t_ns):
        """After the step's messages are out: the next chunk before this one runs out."""
        c = self._ref_cache
        if c is not None and c[0] is law.trajectory and (t_ns - c[1]) // c[2] == REF_CHUNK - 1:
            self._fill_reference(law, t_ns + c[2], c[2])

    def _check_timeout(self, now):
        if self.last_valid_wall is None or self.state_timeout <= 0.0:
            return
        if now - self.last_valid_wall <= self.state_timeout:
            return
        if not self.timed_out:
            self.timed_out = True
            self.pending = None
            self.next_zero = now
            self.get_logger().error(
                f'no valid joint_states for {self.state_timeout} s: publishing zero effort')
        if now >= self.next_zero:
            self.pub_cmd.publish(self.zero_cmd)
            self.zero_sent += 1
            self.next_zero = now + self.zero_period

    # ------------------------------------------------------------------------- diagnostics
    def status(self, now):
        n, mean, mx = self.compute.take()
        dt = now - self.rate_t0
        rate = self.rate_steps / dt if dt > 0 else 0.0
        self.rate_steps, self.rate_t0 = 0, now
        age = (now - self.last_valid_wall) if self.last_valid_wall is not None else float('nan')
        if self.timed_out:
            level, msg = C.ERROR, f'no valid joint_states for {age:.3g} s (timeout {self.state_timeout} s): zero effort'
        elif self.last_valid_wall is None:
            level, msg = C.WARN, 'waiting for joint_states'
        elif self.rejects.total:
            level, msg = C.WARN, f'running; {self.rejects.total} joint_states rejected so far'
        else:
            level, msg = C.OK, 'running'
        values = {'law': self.law.name, 'model': self.law.model, 'steps': self.steps,
                  'rate_hz': rate, 'compute_time_mean_us': mean * 1e6,
                  'compute_time_max_us': mx * 1e6, 'state_age_s': age,
                  'rejected_total': self.rejects.total}
        for k, c in self.rejects.counts.items():
            values[f'rejected_{k}'] = c
        values['estimate_norm'] = float(np.linalg.norm(self.thhat)) if self.thhat.size else 0.0
        values['zero_commands_sent'] = self.zero_sent
        values['last_stamp_ns'] = self.last_t_ns if self.last_t_ns is not None else -1
        return level, msg, values

    def publish_diagnostics(self, now):
        level, msg, values = self.status(now)
        self.pub_diag.publish(cdr.encode_diagnostic_array(
            self.get_clock().now().nanoseconds,
            [(level, self.get_fully_qualified_name(), msg, 'robot_hinf_control', values)]))

    # -------------------------------------------------------------------------------- loop
    def outputs_matched(self):
        """Every output publisher matched with every subscriber the graph shows."""
        for pub in (self.pub_cmd, self.pub_est, self.pub_ref, self.pub_err):
            if pub.get_subscription_count() < self.count_subscribers(pub.topic_name):
                return False
        return True

    def wait_for_outputs(self, executor):
        """Before the first state is taken: at most OUTPUT_MATCH_TIMEOUT s for the outputs to be
        matched with every subscriber already discovered (a recorder started first), so the
        first samples reach it. The state itself stays queued; the sim waits for its command."""
        end = time.monotonic() + OUTPUT_MATCH_TIMEOUT
        up = self._t_created + DISCOVERY_S
        while C.ok(self) and time.monotonic() < end:
            if time.monotonic() >= up and self.outputs_matched():
                return
            executor.spin_once(timeout_sec=0.005)
        if C.ok(self):
            self.get_logger().warning('not every subscriber of the outputs is matched; starting anyway')

    def run(self, executor):
        loop = self.loop
        sub = self.sub_state
        next_diag = time.monotonic() + 1.0
        started = False
        while not started and C.ok(self):
            # until the first state: keep the outputs' matches up to date, answer nothing yet
            if loop.wait(20_000_000):
                self.wait_for_outputs(executor)
                started = True
                break
            loop.service(executor)
            now = time.monotonic()
            if now >= next_diag:
                self.publish_diagnostics(now)
                next_diag = now + 1.0
        while C.ok(self):
            now = time.monotonic()
            wait = min(next_diag - now, 0.02)
            if self.timed_out:
                wait = min(wait, self.next_zero - now)
            elif self.last_valid_wall is not None and self.state_timeout > 0:
                wait = min(wait, self.last_valid_wall + self.state_timeout - now + 1e-4)
            if loop.wait(int(max(wait, 0.0) * 1e9)):
                while True:
                    data = loop.take(sub)
                    if data is None:
                        break
                    self.on_state(data)
            now = time.monotonic()
            self._check_timeout(now)
            if now >= next_diag:
                self.publish_diagnostics(now)
                next_diag = now + 1.0
            loop.service(executor)


def main(args=None):
    return C.run_node(ControllerNode, 'controller', args)


if __name__ == '__main__':
    sys.exit(main())
