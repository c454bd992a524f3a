"""controller_node (node name ``controller``): the sampled-data control law as a ROS 2 node.

Topics (interfaces.md): subscribes ``joint_states``; publishes ``effort_commands``,
``controller/parameter_estimates``, ``controller/reference``, ``controller/tracking_error``,
``/diagnostics``; service ``~/reset`` (std_srvs/Trigger) restores the initial estimates.
Every parameter of ``params.CONTROLLER`` is declared with a descriptor.

Each wake-up of the loop takes what is queued on ``joint_states`` (at most ``DRAIN_MAX``
messages or ``DRAIN_BUDGET_S`` of work, so diagnostics and the watchdog keep their cadence
under a flood) and answers only the **newest valid** state; the valid ones it did not answer
are ``skipped`` (counted, never an error: the newest data wins over a backlog, so the lag
from a state to its command stays about one compute time however busy the machine is).
One step per answered state (docs/architecture.md "Sampled-data step"), at the state's stamp
t_k (simulation time, never wall time):

1. the pending Euler update of the estimates, ``thhat_k = thhat_j + dt * rate_j`` from the
   last answered state j, ``dt = min((t_k - t_j) * 1e-9, max_stamp_jump)``, then
   ``law.post_step(thhat_k)``; an update that would leave the estimates non-finite or beyond
   ``ESTIMATE_LIMIT`` is not applied (``estimate_rejected``);
2. ``u_k, rate_k = law.evaluate(x_k, ref(t_k), thhat_k)``; a non-finite u or rate is replaced
   by zero effort and no adaptation (``output_non_finite``); u saturated at ``effort_limit``
   (per joint; ``saturated_commands`` counts the commands clipped);
3. publish ``effort_commands`` first (it is what the sim waits for), with the stamp t_k in its
   layout (bag.cdr.CommandEncoder), then tracking error, reference and (every
   ``estimate_publish_decimation``-th step) the estimates thhat_k, all stamped t_k.

Validation of a state, in this order (each rejection counted per kind in diagnostics
``rejected_<kind>``, logged once per kind then at most every 5 s, never answered, never
touching the estimator): ``oversized`` (more than ``max_state_bytes``, before any decoding),
``malformed`` (CDR parse), names (``duplicate_name``, ``missing_name``; matched by name, any
order; names of joints that are not controlled are **ignored**, not rejected: a robot's
joint_state_broadcaster publishes every joint, fingers and tool joints too; they are logged
once at INFO and listed as ``ignored_joints`` in diagnostics), ``wrong_length`` (the arrays
against the message's own names), ``non_finite`` (a position or velocity of a controlled
joint; the effort field is not read: ros2_control's joint_state_broadcaster fills NaN in for a
joint without an effort state interface), ``implausible`` (beyond
``position_bound`` / ``velocity_bound``), then the stamp (robot_hinf_control.supervisor
.StampGate): ``old_stamp``, ``stamp_jump`` (further ahead than ``max_stamp_jump`` plus twice
the wall time since the last accepted state). A stamp that goes back to the start of a
timeline is a **sim restart**: followed at once, without ``~/reset``; the estimates start
again from thhat0 (``restart_estimates: initial``, the default: a restarted sim is a new run,
and a lockstep re-run then equals a fresh one bit for bit) or keep the learned values
(``keep``); reported in the log and as ``restarts`` in diagnostics. Until 50 states of the new
timeline are answered the old one is kept; a state continuing it means the "restart" was a
stray message: the saved estimates are restored (``restarts_reverted``).

Joints: the two-link models expect ``joint1, joint2`` (elastic: and ``joint1_motor,
joint2_motor``) and command two efforts; model ``urdf`` expects the URDF's controlled
``joints`` (command order) and commands one effort per joint in that order, the reference and
tracking error carry those names and the estimates the URDF's standard-parameter labels
(``<link>.<kind>``, the labels of the sim's ``sim/true_parameters``).

Decisions where the contract is silent:

* ``state_timeout`` is armed by the first accepted state. After ``state_timeout`` wall-clock
  seconds without an accepted state the node is ERROR and publishes zero effort every 20 ms
  (stamped -1: it answers no state). When states resume, the pending estimate update is
  discarded (a stale rate over a long gap would be an arbitrary jump) and the loop restarts.
* Live gain changes (``ros2 param set``): the new values are merged into a new
  ``Law.with_changes``; a value outside the descriptor's range is refused by rclpy, a
  GainError refuses the whole change with the law's reason; the running law keeps its
  gains. On success the gains are swapped between two steps; the estimates are kept.
* Start-up: the kernels are loaded and the law evaluated once before the node logs
  ``controller ready`` (run_experiment starts the sim only then). When the first state
  arrives, the controller waits (at most 3 s) until it has been up for 1 s and each output
  publisher is matched with every subscriber the graph shows, so a recorder started first
  records every step.
* ``~/reset`` sets thhat = thhat0, drops the pending update and forgets the stamp timeline;
  effective at once.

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
from ..supervisor import Plausibility, StampGate, finite_within
from . import common as C

REF_CHUNK = 200
OUTPUT_MATCH_TIMEOUT = 3.0
DISCOVERY_S = 1.0      # a node younger than this may not have discovered every subscriber yet
DRAIN_MAX = 64         # states taken per wake-up at most (the newest valid one is answered)
DRAIN_BUDGET_S = 0.002  # and at most this much work per wake-up
ESTIMATE_LIMIT = 1e8   # |thhat| beyond this is numerically absurd for any arm
NO_STATE_NS = -1       # the answered stamp of a command that answers no state (watchdog zeros)
NODE_ONLY = ('realtime_priority', 'state_timeout', 'estimate_publish_decimation', 'qos_depth', 'position_bound',
             'velocity_bound', 'max_stamp_jump', 'restart_estimates', 'max_state_bytes')
EVENT_KINDS = ('skipped', 'restarts', 'restarts_reverted', 'saturated_commands',
               'output_non_finite', 'estimate_rejected')


SATURATION_WARN_SHARE = 0.5  # WARN above this share of saturated commands per window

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
        self.matcher = C.StateMatcher(
            self.state_names, C.state_block(self.law.model, len(self.state_names)),
            on_ignored=self._on_ignored)
        self.state_timeout = float(self.values['state_timeout'])
        self.decimation = int(self.values['estimate_publish_decimation'])
        self.max_bytes = int(self.values['max_state_bytes'])
        self.restart_policy = self.values['restart_estimates']
        self.plausible = Plausibility(self.values['position_bound'], self.values['velocity_bound'])
        self.max_jump_s = float(self.values['max_stamp_jump'])
        self.gate = StampGate(self.max_jump_s)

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
        nj = self.n_joints = len(link)      # commanded (link) joints: 2, or the URDF's n
        self.enc_ref = cdr.JointStateEncoder(link, (nj, nj, nj))
        self.enc_err = cdr.JointStateEncoder(link, (nj, nj, 0))
        self.enc_cmd = cdr.CommandEncoder(nj)
        self._make_est_encoder()
        self.zero_cmd = self.enc_cmd.encode(NO_STATE_NS, np.zeros(nj))
        n = len(self.state_names)
        self.dec_state = cdr.JointStateEncoder(self.state_names, (n, n, n))
        self._ref_cache = None

        self.rejects = C.KindLog(self.get_logger(), C.REJECT_KINDS)
        self.events = {k: 0 for k in EVENT_KINDS}
        self._events_window = dict(self.events)
        self.event_log = C.KindLog(self.get_logger(), ())   # throttled warnings of events
        self.pending = None          # rate_j of the last answered state j
        self.last_t_ns = None        # stamp of the last answered state
        self.period_ns = None        # smallest stamp step seen (the reference cache's grid)
        # reference_time first_state: a robot's stamps are wall-clock time (about 1.7e9 s), so
        # the reference runs from the first answered state of the timeline instead
        self.origin_from_first = self.values['reference_time'] == 'first_state'
        self.origin_ns = 0 if not self.origin_from_first else None
        self.steps = 0
        self.last_valid_wall = None
        self.timed_out = False
        self.zero_period = 0.02
        self.next_zero = 0.0
        self.zero_sent = 0
        self.compute = C.Stats()
        self.rate_steps = 0
        self.rate_t0 = time.monotonic()
        self.loop = C.FastLoop(self, [self.sub_state])
        self._t_created = time.monotonic()
        # load the numba kernels now (from the on-disk cache, compiled by scripts/bootstrap.sh),
        # not at the first state
        x0 = np.zeros(2 * len(self.state_names))
        self.law.evaluate(x0, self.law.reference(0.0), self.thhat)
        self.law.post_step(self.thhat.copy())
        saturate(np.zeros(nj), self.law.effort_limit)
        finite_within(np.zeros(nj), 1.0)
        self.plausible.check(np.zeros(nj), np.zeros(nj))
        robot = getattr(self.law, 'robot', None)
        where = (f" (robot '{robot.name}', {robot.n} joints"
                 + (f", locked {', '.join(robot.locked_joints)}" if robot.locked_joints else '')
                 + ')') if robot is not None else ''
        self.get_logger().info(
            f"law '{self.law.name}' on model '{self.law.model}'{where}, {self.law.n_estimates} "
            f"estimates, expecting joints {', '.join(self.state_names)}, commanding "
            f"{', '.join(link)}, effort limit {self.law.effort_limit.tolist()} N m")
        self.get_logger().info('controller ready: kernels loaded, first evaluation done')

    # ------------------------------------------------------------------ configuration
    def _make_est_encoder(self):
        labels = tuple(self.law.labels)
        self.enc_est = cdr.JointStateEncoder(labels, (len(labels), 0, 0)) if labels else None

    def _on_ignored(self, names):
        self.get_logger().info(
            f"joint_states also carries {', '.join(names)}: not controlled, ignored (listed as "
            "ignored_joints in diagnostics)")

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
        if 'position_bound' in changes or 'velocity_bound' in changes:
            self.plausible = Plausibility(changes.get('position_bound', self.plausible.position_bound),
                                          changes.get('velocity_bound', self.plausible.velocity_bound))
        if 'max_stamp_jump' in changes:
            self.max_jump_s = float(changes['max_stamp_jump'])
            self.gate.max_jump_ns = int(round(self.max_jump_s * 1e9))
        if 'restart_estimates' in changes:
            self.restart_policy = changes['restart_estimates']
        return SetParametersResult(successful=True)

    def _forget_timeline(self):
        """No pending update, no last stamp: the next state starts a timeline."""
        self.pending = None
        self.last_t_ns = None
        self.period_ns = None
        self._ref_cache = None
        if self.origin_from_first:
            self.origin_ns = None

    def _on_reset(self, _request, response):
        # runs in the loop's thread between two steps, so it may act at once
        self.thhat[:] = self.law.thhat0
        self._forget_timeline()
        self.gate.reset()
        response.success = True
        response.message = (f'estimates reset to thhat0 ({self.law.n_estimates} values); '
                            'stamp history cleared')
        self.get_logger().info('estimates reset to thhat0')
        return response

    # ------------------------------------------------------------------------ validation
    def _event(self, kind, n=1):
        self.events[kind] += n

    def _warn(self, kind, text):
        """Log ``text`` at once the first time, then at most every 5 s per kind."""
        n = self.events.get(kind, 0)
        self.event_log.throttled(kind, text + (f' ({n} so far)' if n > 1 else ''))

    def _validate(self, data):
        """(t_ns, x) of a well-formed, plausible state, or None (rejection counted)."""
        if len(data) > self.max_bytes:
            self.rejects.hit('oversized', f'joint_states of {len(data)} bytes > max_state_bytes '
                                          f'{self.max_bytes}: not decoded')
            return None
        fast = self.dec_state.decode(data)
        if fast is not None:
            t_ns, pos, vel, eff = fast
            names = self.state_names
        else:
            try:
                t_ns, names, pos, vel, eff = cdr.decode_joint_state_arrays(data)
            except cdr.CdrError as exc:
                self.rejects.hit('malformed', f'malformed joint_states ({exc})')
                return None
        matcher = self.matcher
        pos, vel, kind = matcher.select(names, pos, vel, eff)
        if kind is not None:
            shown = list(names[:12]) + (['...'] if len(names) > 12 else [])
            why = f'{matcher.why}; ' if matcher.why else ''
            self.rejects.hit(kind, f'joint_states rejected: {kind} ({why}names {shown}, '
                                   f'stamp {t_ns} ns)')
            return None
        why = self.plausible.check(pos, vel)
        if why is not None:
            self.rejects.hit('implausible', f'joint_states rejected: implausible ({why}, stamp {t_ns} ns)')
            return None
        return t_ns, matcher.pack(pos, vel)

    def _restart(self, t_ns):
        """A new stamp timeline (sim restart): estimates per restart_estimates. Returns what
        restores the old timeline (the gate keeps it until the restart is final)."""
        memo = (self.thhat.copy(), self.pending, self.last_t_ns, self.period_ns, self.origin_ns)
        old = self.last_t_ns
        if self.restart_policy == 'initial':
            self.thhat[:] = self.law.thhat0
        self._forget_timeline()
        self._event('restarts')
        self._warn('restarts',
            f'joint_states stamps went from {old * 1e-9 if old is not None else float("nan"):.6g} s '
            f'to {t_ns * 1e-9:.6g} s: sim restart followed, estimates '
            f"{'reset to the initial ones' if self.restart_policy == 'initial' else 'kept'} "
            f'(restart_estimates = {self.restart_policy})')
        return memo

    def _revert(self, t_ns, memo):
        th, self.pending, self.last_t_ns, self.period_ns, self.origin_ns = memo
        self.thhat[:] = th
        self._ref_cache = None
        self._event('restarts_reverted')
        self._warn('restarts_reverted',
            f'a state at {t_ns * 1e-9:.6g} s continues the timeline before the restart: the '
            'restart was a stray message, estimates restored')

    def drain(self):
        """Take the queued states (within the budget) and answer the newest valid one.
        Returns True when the budget ran out with messages possibly left."""
        loop = self.loop
        sub = self.sub_state
        gate = self.gate
        t_end = time.perf_counter() + DRAIN_BUDGET_S
        newest = None
        taken = 0
        while taken < DRAIN_MAX:
            data = loop.take(sub)
            if data is None:
                break
            taken += 1
            cand = self._validate(data)
            if cand is not None:
                t_ns, x = cand
                wall = time.monotonic()
                verdict = gate.classify(t_ns, wall)
                if verdict in ('old_stamp', 'stamp_jump'):
                    self.rejects.hit(verdict, f'joint_states rejected: {verdict} (stamp '
                                              f'{t_ns * 1e-9:.9g} s, last accepted '
                                              f'{gate.last_ns * 1e-9:.9g} s)')
                else:
                    if newest is not None:
                        self._event('skipped')
                    if verdict == 'ok':
                        gate.accept(t_ns, wall)
                    elif verdict == 'restart':
                        gate.start_timeline(t_ns, wall, self._restart(t_ns))
                    else:
                        self._revert(t_ns, gate.revert(t_ns, wall))
                    newest = (t_ns, x)
            if time.perf_counter() > t_end:
                break
        if newest is not None:
            self.answer(*newest)
        return taken >= DRAIN_MAX or (taken and time.perf_counter() > t_end)

    # ------------------------------------------------------------------------ control step
    def answer(self, t_ns, x):
        t0 = time.perf_counter()
        law = self.law
        th = self.thhat
        if self.pending is not None:
            gap = t_ns - self.last_t_ns
            dt = min(gap * 1e-9, self.max_jump_s)
            th_new = th + dt * self.pending
            law.post_step(th_new)
            if finite_within(th_new, ESTIMATE_LIMIT):
                th[:] = th_new
            else:
                self._event('estimate_rejected')
                self._warn('estimate_rejected', 'estimate update not applied: it would leave the '
                                                'estimates non-finite or beyond 1e8')
            if self.period_ns is None or gap < self.period_ns:
                self.period_ns = gap
        if self.origin_ns is None:
            self.origin_ns = t_ns
        t_ref_ns = t_ns - self.origin_ns
        ref = self._reference(law, t_ref_ns)
        u, rate = law.evaluate(x, ref, th)
        if not (finite_within(u, np.inf) and finite_within(rate, np.inf)):
            self._event('output_non_finite')
            self._warn('output_non_finite', f'law output not finite (u = {u.tolist()}): zero '
                                            'effort, no adaptation this step')
            u = np.zeros(self.n_joints)
            rate = np.zeros_like(rate)
        if saturate(u, law.effort_limit):
            self._event('saturated_commands')
        self.pub_cmd.publish(self.enc_cmd.encode(t_ns, u))
        nj = self.n_joints      # x starts with (q, q') of the link joints in every model
        self.pub_err.publish(self.enc_err.encode(t_ns, x[0:nj] - ref[0], x[nj:2 * nj] - ref[1]))
        self.pub_ref.publish(self.enc_ref.encode(t_ns, ref[0], ref[1], ref[2]))
        if self.enc_est is not None and self.steps % self.decimation == 0:
            self.pub_est.publish(self.enc_est.encode(t_ns, th))
        self.pending = rate
        self._prefetch_reference(law, t_ref_ns)
        self.last_t_ns = t_ns
        self.steps += 1
        self.rate_steps += 1
        self.last_valid_wall = time.monotonic()
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info('joint_states resumed')
        self.compute.add(time.perf_counter() - t0)

    def _reference(self, law, t_ns):
        """ref(t_k), evaluated REF_CHUNK samples ahead on the stamp grid (one numpy call per
        chunk instead of one per step; t = t_ns * 1e-9 exactly as offline)."""
        c = self._ref_cache
        if c is not None and c[0] is law.trajectory:
            i, r = divmod(t_ns - c[1], c[2])
            if r == 0 and 0 <= i < c[3].shape[0]:
                return c[3][i]
        step = self.period_ns
        if not step or step <= 0:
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
        if c is not None and c[0] is law.trajectory and (t_ns - c[1]) // c[2] >= REF_CHUNK - 1:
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
        window = self.rejects.take_window()
        ev_window = {k: v - self._events_window[k] for k, v in self.events.items()}
        self._events_window = dict(self.events)
        if self.timed_out:
            level, msg = C.ERROR, (f'no valid joint_states for {age:.3g} s (timeout '
                                   f'{self.state_timeout} s): zero effort')
            if window:
                msg += '; ' + C.window_message(window, 'joint_states')
        elif self.last_valid_wall is None:
            level, msg = C.WARN, 'waiting for joint_states'
            if window:
                msg += '; ' + C.window_message(window, 'joint_states')
        elif window:
            level, msg = C.WARN, 'running; ' + C.window_message(window, 'joint_states')
        elif ev_window['output_non_finite'] or ev_window['estimate_rejected']:
            level, msg = C.WARN, ('running; non-finite law output or estimate update in the last '
                                  'second: zero effort / estimates held (check the gains)')
        else:
            level, msg = C.OK, 'running'
        sat_share = ev_window['saturated_commands'] / n if n else 0.0   # n: steps this window
        if sat_share > SATURATION_WARN_SHARE and n >= 10:
            # saturation breaks (I1) while it acts; most of the time saturated is a gain
            # problem, not a disturbance: say so instead of only counting
            text = (f'{100 * sat_share:.0f} % of the commands saturated at effort_limit in the '
                    'last window: the gains may be too high for this arm and rate '
                    '(docs/control-law.md §7.4)')
            self._warn('saturated_commands', text)
            if level == C.OK:
                level, msg = C.WARN, 'running; ' + text
        if ev_window['restarts']:
            msg += f"; sim restart followed (estimates: {self.restart_policy})"
        values = {'law': self.law.name, 'model': self.law.model, 'steps': self.steps,
                  'rate_hz': rate, 'compute_time_mean_us': mean * 1e6,
                  'compute_time_max_us': mx * 1e6, 'state_age_s': age,
                  'rejected_total': self.rejects.total}
        for k, c in self.rejects.counts.items():
            values[f'rejected_{k}'] = c
        answered = n
        skipped = ev_window['skipped']
        values['skipped_states'] = self.events['skipped']
        values['skipped_share'] = skipped / (answered + skipped) if answered + skipped else 0.0
        for k in EVENT_KINDS[1:]:
            values[k] = self.events[k]
        values['saturated_share'] = sat_share
        values['estimate_norm'] = float(np.linalg.norm(self.thhat)) if self.thhat.size else 0.0
        values['zero_commands_sent'] = self.zero_sent
        values['last_stamp_ns'] = self.last_t_ns if self.last_t_ns is not None else -1
        values['ignored_joints'] = ', '.join(self.matcher.ignored)
        return level, msg, values

    def publish_diagnostics(self, now):
        level, msg, values = self.status(now)
        self.pub_diag.publish(cdr.encode_diagnostic_array(
            self.get_clock().now().nanoseconds,
            [(level, self.get_fully_qualified_name(), msg, self.law.model, values)]))

    # -------------------------------------------------------------------------------- loop
    def flush_outputs(self, timeout=5.0):
        """On SIGINT/SIGTERM: the last commands, errors, references and estimates reach a
        recorder that lags (at most ``timeout`` s), as the sim does with its states."""
        C.flush_publishers(self, (self.pub_cmd, self.pub_err, self.pub_ref, self.pub_est), timeout)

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
        try:
            self._run(executor)
        finally:
            try:
                self.get_logger().info(
                    f"controller stopped: {self.steps} states answered, {self.events['skipped']} "
                    f'skipped, {self.rejects.total} rejected, {self.events["restarts"]} restarts')
            except Exception:  # noqa: BLE001 - logging at shutdown is best effort
                pass

    def _run(self, executor):
        C.raise_priority(self, self.values['realtime_priority'])
        loop = self.loop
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
        more = False
        while C.ok(self):
            now = time.monotonic()
            wait = min(next_diag - now, 0.02)
            if self.timed_out:
                wait = min(wait, self.next_zero - now)
            elif self.last_valid_wall is not None and self.state_timeout > 0:
                wait = min(wait, self.last_valid_wall + self.state_timeout - now + 1e-4)
            if more or loop.wait(int(max(wait, 0.0) * 1e9)):
                more = self.drain()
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
