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

Loop (see robot_hinf_control.nodes.fast_loop.FastLoop and bench/bench_ros_loop.py): the state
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
from lifecycle_msgs.msg import State as LcState
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from ..motion import planner as motion
from .. import params as P
from ..control.actuation import ANTI_WINDUP, cap_rate, limit_command
from ..bag import cdr
from ..control.conditions import GainError
from ..control.laws import make_law
from ..motion.joint_trajectory import TrajectoryError
from ..control.supervisor import (Freshness, Plausibility, StampGate, StreamLock, finite_within,
                          format_stamp)
from . import process
from .diagnostics import ERROR, OK, WARN, KindLog, Stats, window_message
from .fast_loop import FastLoop, ManualGroup
from .inputs import REJECT_KINDS, StateMatcher, state_block, state_joint_names
from .parameters import declare_table, parameter_value
from .qos import data_qos, diagnostics_qos, loop_reader_qos
from .scheduling import raise_priority

REF_CHUNK = 200
OUTPUT_MATCH_TIMEOUT = 3.0
DISCOVERY_S = 1.0      # a node younger than this may not have discovered every subscriber yet
DRAIN_MAX = 64         # states taken per wake-up at most (the newest valid one is answered)
DRAIN_BUDGET_S = 0.002  # and at most this much work per wake-up
ESTIMATE_LIMIT = 1e8   # |thhat| beyond this is numerically absurd for any arm
NO_STATE_NS = -1       # the answered stamp of a command that answers no state (lost state)
STOP_NS = -2           # ... and of a stop command (deactivate, shutdown: stop_behavior.*)
NODE_ONLY = ('realtime_priority', 'state_timeout', 'estimate_publish_decimation', 'qos_depth', 'position_bound',
             'velocity_bound', 'max_stamp_jump', 'restart_estimates', 'max_state_bytes', 'autostart',
             'stop_behavior.deactivate', 'stop_behavior.shutdown', 'stop_behavior.lost_state',
             'recapture_gap', 'estimates_resets')
EVENT_KINDS = ('skipped', 'restarts', 'restarts_reverted', 'saturated_commands',
               'output_non_finite', 'estimate_rejected', 'adaptation_frozen', 'recaptures',
               'trajectories_accepted', 'trajectories_retimed', 'inactive_commands',
               'stale_skipped', 'adaptation_guarded', 'commands_resent')
TRAJECTORY_REJECT_KINDS = ('unknown_joint', 'missing_joint', 'duplicate_joint', 'empty',
                           'non_finite', 'time_not_increasing', 'wrong_length', 'position_limit',
                           'wrong_source', 'not_active')
STATE_LABELS = {LcState.PRIMARY_STATE_UNCONFIGURED: 'unconfigured',
                LcState.PRIMARY_STATE_INACTIVE: 'inactive', LcState.PRIMARY_STATE_ACTIVE: 'active',
                LcState.PRIMARY_STATE_FINALIZED: 'finalized'}


SATURATION_WARN_SHARE = 0.5  # WARN above this share of saturated commands per window


class ControllerNode(LifecycleNode):
    """The controller; ``run()`` is its loop (returns on shutdown or when finalized).

    Lifecycle (rclpy.lifecycle, as a ros2_control controller): *configure* builds the law
    from the parameters (model, gains and their conditions, the profile against the limits);
    *activate* arms tracking: the next state starts the reference where the arm is (§0.4);
    *deactivate* stops tracking (``stop_behavior.deactivate``); *cleanup* forgets the law and
    the estimates; *shutdown* sends the ``stop_behavior.shutdown`` command and ends the loop.
    ``autostart`` (default) configures and activates at start-up.
    """

    guard_until_ns = -1   # end of a recapture's transfer, on the reference clock (motion.guard_until_ns)
    last_cmd = None       # the encoded command of the last answered state (re-sent on a resend)

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory

        self.values = declare_table(self, 'controller')
        qos = data_qos(self.values['qos_depth'])
        self.sub_state = self.create_subscription(
            JointState, 'joint_states', lambda _m: None, loop_reader_qos(self.values['qos_depth']),
            callback_group=ManualGroup(), raw=True)
        self.sub_traj = self.create_subscription(
            JointTrajectory, '~/joint_trajectory', self._on_trajectory, 10)
        self.pub_cmd = self.create_publisher(Float64MultiArray, 'effort_commands', qos)
        self.pub_est = self.create_publisher(JointState, 'controller/parameter_estimates', qos)
        self.pub_ref = self.create_publisher(JointState, 'controller/reference', qos)
        self.pub_err = self.create_publisher(JointState, 'controller/tracking_error', qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', diagnostics_qos())
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.law = None
        self.rejects = KindLog(self.get_logger(), REJECT_KINDS + ('foreign_publisher',))
        self.publishers_seen = ()
        self.next_graph_check = 0.0
        self.traj_rejects = KindLog(self.get_logger(), TRAJECTORY_REJECT_KINDS)
        self.events = {k: 0 for k in EVENT_KINDS}
        self._events_window = dict(self.events)
        self.event_log = KindLog(self.get_logger(), ())   # throttled warnings of events
        self.active = False
        self.finalized = False
        self.steps = 0
        self.compute = Stats()
        self.rate_steps = 0
        self.rate_t0 = time.monotonic()
        self.loop = FastLoop(self, [self.sub_state])
        self._t_created = time.monotonic()
        self.zero_period = 0.02
        self.zero_sent = 0
        self.stop_commands = 0
        self.last_x = None
        self._configure_error = ''
        if self.values['autostart']:
            self._quiet_failure = True      # run_node prints the one line of a refused config
            self.trigger_configure()
            self._quiet_failure = False
            if self.law is None:
                raise ValueError(self._configure_error)
            self.trigger_activate()
            self.get_logger().info('controller ready: kernels loaded, first evaluation done')
        else:
            self.get_logger().info("controller unconfigured (autostart false): waiting for "
                                   "'ros2 lifecycle set /controller configure'")

    # ------------------------------------------------------------------ lifecycle
    def lifecycle_label(self):
        try:
            sid = self._state_machine.current_state[0]
        except Exception:  # noqa: BLE001 - rclpy internals differ between releases
            return 'active' if self.active else ('inactive' if self.law is not None else 'unconfigured')
        return STATE_LABELS.get(sid, 'transitioning')

    def _read_values(self):
        out = {}
        for spec in P.CONTROLLER:
            v = parameter_value(self.get_parameter(spec.name))
            out[spec.name] = P.coerce('controller', spec.name,
                                      v if v is not None else spec.default)
        return out

    def on_configure(self, state):
        self._configure_error = ''
        try:
            self.values = self._read_values()
            self._configure(self.values)
        except (GainError, ValueError) as exc:
            self._configure_error = str(exc)
            self.law = None
            if not getattr(self, '_quiet_failure', False):
                self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        self.active = True
        self.need_start = True
        self.pending = None
        self.get_logger().info('activated: the next state starts the reference where the arm is '
                               f"(reference.source = {self.law.params['reference.source']})")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        self.active = False
        self.pending = None
        how = self.values['stop_behavior.deactivate']
        self._stop_command(how, 'deactivated')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        self.law = None
        self.active = False
        self.get_logger().info('cleaned up: law and estimates dropped')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        if self.law is not None:
            self._stop_command(self.values['stop_behavior.shutdown'], 'shutdown')
        self.active = False
        self.finalized = True
        self.loop.wake()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state):
        self.active = False
        if self.law is not None:
            self._stop_command('zero', 'error')
        return TransitionCallbackReturn.SUCCESS

    def _stop_command(self, how, why):
        """The command of a controller that stops tracking (stop_behavior.*): gravity at the
        last measured position with the current estimates, or zero effort. Stamped STOP_NS:
        it answers no state (a lockstep sim never integrates it; a realtime one applies it)."""
        if self.law is None:
            return
        u = self._hold_torque() if how == 'gravity' else np.zeros(self.n_joints)
        self.pub_cmd.publish(self.enc_cmd.encode(STOP_NS, u))
        self.stop_commands += 1
        self.get_logger().info(f'{why}: commanded {how} effort {np.round(u, 4).tolist()} N m')

    def _hold_torque(self, x=None):
        """g(q, thhat) at the last measured q (motion.gravity_torque), within the effort limit;
        zero when no state was seen yet."""
        x = self.last_x if x is None else x
        if x is None:
            return np.zeros(self.n_joints)
        u = motion.gravity_torque(self.law, x[:self.n_joints], self.thhat)
        if not finite_within(u, np.inf):
            return np.zeros(self.n_joints)
        limit_command(u, self.law.effort_limit, np.zeros(0), 0.0)
        return u

    def _configure(self, values):
        """Build the law (GainError names a broken condition) and everything sized by it."""
        law = make_law(values)
        motion.check_reference_params(law)
        self.law = law
        self.thhat = law.thhat0.copy()
        self.state_names = tuple(getattr(law, 'state_joint_names', None)
                                 or state_joint_names(law.model))
        self.matcher = StateMatcher(
            self.state_names, state_block(law.model, len(self.state_names)),
            on_ignored=self._on_ignored)
        self.state_timeout = float(values['state_timeout'])
        self.decimation = int(values['estimate_publish_decimation'])
        self.max_bytes = int(values['max_state_bytes'])
        self.restart_policy = values['restart_estimates']
        self.plausible = Plausibility(values['position_bound'], values['velocity_bound'])
        self.max_jump_s = float(values['max_stamp_jump'])
        self.gate = StampGate(self.max_jump_s)
        self.fresh = Freshness(values['recapture_gap'])
        # a keep-last queue drops up to qos_depth samples between two takes under a flood;
        # network losses add a few: the locked stream's numbers may jump by that much
        self.lock = StreamLock(max_gap=max(1000, 10 * int(values['qos_depth'])),
                               handover_s=self.state_timeout if self.state_timeout > 0 else 0.5)
        self.anti_windup = ANTI_WINDUP[values['anti_windup']]
        self.rate_limit = float(values['effort_rate_limit'])
        self.recapture_gap_ns = int(round(float(values['recapture_gap']) * 1e9))
        link = tuple(law.joint_names)
        nj = self.n_joints = len(link)      # commanded (link) joints: 2, or the URDF's n
        self.enc_ref = cdr.JointStateEncoder(link, (nj, nj, nj))
        self.enc_err = cdr.JointStateEncoder(link, (nj, nj, 0))
        self.enc_cmd = cdr.CommandEncoder(nj)
        self._make_est_encoder()
        n = len(self.state_names)
        self.dec_state = cdr.JointStateEncoder(self.state_names, (n, n, n))
        self.dec_lockstep = cdr.JointStateEncoder(self.state_names, (n, n, n),
                                                  frame_id=cdr.LOCKSTEP_FRAME)
        self.peer_lockstep = False   # the last valid state came from a lockstep sim
        self._ref_cache = None
        self.ref_obj = None          # reference.Reference, planned at the first active state
        self.need_start = True
        self.u_prev = np.zeros(0)
        self.pending = None          # rate_j of the last answered state j
        self.last_t_ns = None        # stamp of the last answered state
        self.period_ns = None        # smallest stamp step seen (the reference cache's grid)
        # reference_time first_state: a robot's stamps are wall-clock time (about 1.7e9 s), so
        # the reference runs from the first answered state of the timeline instead
        self.origin_from_first = values['reference_time'] == 'first_state'
        self.origin_ns = 0 if not self.origin_from_first else None
        self.last_valid_wall = None
        self.timed_out = False
        self.next_zero = 0.0
        self.last_x = None
        self._state_lockstep = False
        # load the numba kernels now (from the on-disk cache, compiled by scripts/bootstrap.sh),
        # not at the first state
        x0 = np.zeros(2 * len(self.state_names))
        law.evaluate(x0, law.reference(0.0), self.thhat)
        law.post_step(self.thhat.copy())
        limit_command(np.zeros(nj), law.effort_limit, np.zeros(nj), 1.0)
        cap_rate(np.ones(max(law.n_estimates, 1)), 0.5)   # a recapture's cap (RL)
        finite_within(np.zeros(nj), 1.0)
        self.plausible.check(np.zeros(nj), np.zeros(nj))
        robot = getattr(law, 'robot', None)
        where = (f" (robot '{robot.name}', {robot.n} joints"
                 + (f", locked {', '.join(robot.locked_joints)}" if robot.locked_joints else '')
                 + ')') if robot is not None else ''
        self.get_logger().info(
            f"configured: law '{law.name}' on model '{law.model}'{where}, {law.n_estimates} "
            f"estimates, expecting joints {', '.join(self.state_names)}, commanding "
            f"{', '.join(link)}, effort limit {law.effort_limit.tolist()} N m, reference "
            f"{values['reference.source']}")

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
            if prm.name == 'estimates_resets' and not getattr(self, '_own_change', False):
                return SetParametersResult(successful=False, reason='estimates_resets is set by '
                                           'the controller (call ~/reset to reset the estimates)')
            try:
                changes[prm.name] = P.coerce('controller', prm.name, parameter_value(prm))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if self.law is None:
            # unconfigured: the values are read (and the law checked) at configure
            return SetParametersResult(successful=True)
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
            self.anti_windup = ANTI_WINDUP[new_law.params['anti_windup']]
            self.rate_limit = float(new_law.params['effort_rate_limit'])
        self.values.update(changes)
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
        if 'recapture_gap' in changes:
            self.recapture_gap_ns = int(round(float(changes['recapture_gap']) * 1e9))
            self.fresh = Freshness(changes['recapture_gap'])
        return SetParametersResult(successful=True)

    def _forget_timeline(self):
        """No pending update, no last stamp: the next state starts a timeline (and, active,
        plans the reference from where the arm is)."""
        self.last_cmd = None
        self.pending = None
        self.last_t_ns = None
        self.period_ns = None
        self._ref_cache = None
        self.need_start = True
        self.u_prev = np.zeros(0)
        if self.origin_from_first:
            self.origin_ns = None

    def _count_reset(self):
        """Record an estimate reset in /parameter_events (the bag's trace of it: the analysis
        restarts the residual where the estimates jump back to thhat0)."""
        from rclpy.parameter import Parameter
        n = int(self.get_parameter('estimates_resets').value) + 1
        self._own_change = True
        try:
            self.set_parameters([Parameter('estimates_resets', value=n)])
        finally:
            self._own_change = False

    def _on_reset(self, _request, response):
        # runs in the loop's thread between two steps, so it may act at once
        if self.law is None:
            response.success = False
            response.message = 'not configured'
            return response
        self.thhat[:] = self.law.thhat0
        self._forget_timeline()
        self.gate.reset()
        self.lock.reset()
        self._count_reset()
        response.success = True
        response.message = (f'estimates reset to thhat0 ({self.law.n_estimates} values); '
                            'stamp history cleared')
        self.get_logger().info('estimates reset to thhat0')
        return response

    # ------------------------------------------------------------------------ trajectories
    def _on_trajectory(self, msg):
        """~/joint_trajectory (joint_trajectory_controller's semantics, §0.4): validated and
        spliced into the reference from its start time; a refused one changes nothing."""
        if self.law is None or not self.active or self.ref_obj is None or self.need_start \
                or self.last_t_ns is None or self.origin_ns is None:
            # nothing to join yet: activation (or a reset, a restart) starts the reference at
            # the next state, which would replace a trajectory spliced now
            self.traj_rejects.hit('not_active', 'joint_trajectory refused: the controller is '
                                  f'{self.lifecycle_label()}' + ('' if self.law is None or not self.active
                                                                  else ' and has no state since its '
                                                                  'activation (or reset) yet'))
            return
        if self.law.params['reference.source'] != 'trajectory':
            self.traj_rejects.hit('wrong_source', 'joint_trajectory refused: reference.source is '
                                  f"{self.law.params['reference.source']!r}, not 'trajectory'")
            return
        now = (self.last_t_ns - self.origin_ns) * 1e-9
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        t_start = now if stamp == 0 else max((stamp - self.origin_ns) * 1e-9, now)
        points = [(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                   list(p.positions), list(p.velocities), list(p.accelerations))
                  for p in msg.points]
        try:
            info = motion.apply_trajectory(self.law, self.ref_obj, t_start, list(msg.joint_names),
                                           points)
        except TrajectoryError as exc:
            self.traj_rejects.hit(exc.kind, f'joint_trajectory refused ({exc.kind}): {exc}; the '
                                            'current motion goes on')
            return
        self._ref_cache = None
        self._event('trajectories_accepted')
        if info.get('retimed'):
            self._event('trajectories_retimed')
        self.get_logger().info(
            f"joint_trajectory of {len(points)} points accepted: from {t_start:.4f} s to "
            f"{info['t_end']:.4f} s (reference time)"
            + (f", slowed down by {info['stretch_s']:.3f} s to respect the limits"
               if info.get('retimed') else ''))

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
        lockstep = False
        if fast is None:
            fast = self.dec_lockstep.decode(data)
            lockstep = fast is not None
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
        self._state_lockstep = lockstep
        return t_ns, matcher.pack(pos, vel)

    def _restart(self, t_ns):
        """A new stamp timeline (sim restart): estimates per restart_estimates. Returns what
        restores the old timeline (the gate keeps it until the restart is final)."""
        memo = (self.thhat.copy(), self.pending, self.last_t_ns, self.period_ns, self.origin_ns)
        old = self.last_t_ns
        if self.restart_policy == 'initial':
            self.thhat[:] = self.law.thhat0
            self._count_reset()
        self._forget_timeline()
        self._event('restarts')
        self._warn('restarts',
            f'joint_states stamps went from {format_stamp(old)} to {format_stamp(t_ns)}: '
            'sim restart followed, estimates '
            f"{'reset to the initial ones' if self.restart_policy == 'initial' else 'kept'} "
            f'(restart_estimates = {self.restart_policy})')
        return memo

    def _revert(self, t_ns, memo):
        th, self.pending, self.last_t_ns, self.period_ns, self.origin_ns = memo
        self.thhat[:] = th
        self._ref_cache = None
        self._event('restarts_reverted')
        self._warn('restarts_reverted',
            f'a state at {format_stamp(t_ns)} continues the timeline before the restart: the '
            'restart was a stray message, estimates restored')

    def drain(self):
        """Take the queued states (within the budget) and answer the newest valid one.
        Returns True when the budget ran out with messages possibly left."""
        loop = self.loop
        sub = self.sub_state
        gate = self.gate
        t_end = time.perf_counter() + DRAIN_BUDGET_S
        newest = None
        resend = False
        taken = 0
        lock = self.lock
        while taken < DRAIN_MAX:
            got = loop.take_with_seq(sub)
            if got is None:
                break
            data, seq, src_ns = got
            taken += 1
            who = lock.classify(seq, time.monotonic())
            if who == 'foreign':
                self.rejects.hit('foreign_publisher', 'joint_states rejected: from a second '
                                 f'publisher (sequence number {seq}, the locked stream is at '
                                 f'{lock.last_seq}); see the ERROR naming the publishers')
                self.next_graph_check = min(self.next_graph_check, time.monotonic() + 0.1)
                continue
            if who == 'handover':
                self._warn('handover', 'joint_states: the locked publisher was silent for '
                                       f'{lock.handover_s:g} s and a new one publishes: following '
                                       'it (a restarted driver or sim)')
            cand = self._validate(data)
            if cand is not None and not self._state_lockstep and \
                    self.fresh.stale(src_ns, time.time_ns()):
                # a backlog (the history DDS replays after a stall of this process): skipped,
                # so the loop answers the first fresh state and re-plans from there
                self._event('stale_skipped')
                continue
            if cand is not None:
                t_ns, x = cand
                wall = time.monotonic()
                verdict = gate.classify(t_ns, wall)
                if verdict == 'old_stamp' and t_ns == self.last_t_ns and self.last_cmd is not None \
                        and self.active:
                    # the state answered last, published again: a realtime sim over a lossy
                    # link that did not get the answer (the command is re-sent, nothing stepped)
                    resend = True
                elif verdict == 'old_stamp' and newest is not None and t_ns == newest[0]:
                    pass        # a copy of the state about to be answered (a resend)
                elif verdict in ('old_stamp', 'stamp_jump'):
                    self.rejects.hit(verdict, f'joint_states rejected: {verdict} (stamp '
                                              f'{format_stamp(t_ns)}, last accepted '
                                              f'{format_stamp(gate.last_ns)}, '
                                              f'{(t_ns - gate.last_ns) * 1e-9:+.6f} s)')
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
            if self.active:
                self.answer(*newest)
            else:
                self.answer_inactive(*newest)
        elif resend:
            self.pub_cmd.publish(self.last_cmd)
            self._event('commands_resent')
        return taken >= DRAIN_MAX or (taken and time.perf_counter() > t_end)

    # ------------------------------------------------------------------------ control step
    def answer(self, t_ns, x):
        t0 = time.perf_counter()
        law = self.law
        th = self.thhat
        gap = None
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
        elif self.last_t_ns is not None:
            gap = t_ns - self.last_t_ns
        if self.origin_ns is None:
            self.origin_ns = t_ns
        t_ref_ns = t_ns - self.origin_ns
        nj = self.n_joints      # x starts with (q, q') of the link joints in every model
        if self.need_start:
            self._start_reference(t_ref_ns, x[:nj], x[nj:2 * nj])
        elif self.recapture_gap_ns and gap is not None and gap > self.recapture_gap_ns:
            self._recapture(t_ref_ns, x[:nj], gap, v=x[nj:2 * nj])
        ref = self._reference(t_ref_ns)
        recap = law.params['recapture_error']
        if recap > 0.0 and np.any(np.abs(x[:nj] - ref[0]) > recap):
            # the arm is far from its reference (it fell, was pushed, could not follow): track
            # a transfer from where it is, as offline (simulate.py) at the same sample
            # (from rest: the controller was there and the arm could not follow; the
            # transfer from the measured velocity is for an arm the controller lost, below)
            self._recapture(t_ref_ns, x[:nj], None, force=True)
            ref = self._reference(t_ref_ns)
        u, rate = law.evaluate(x, ref, th)
        if not (finite_within(u, np.inf) and finite_within(rate, np.inf)):
            self._event('output_non_finite')
            self._warn('output_non_finite', f'law output not finite (u = {u.tolist()}): zero '
                                            'effort, no adaptation this step')
            u = np.zeros(nj)
            rate = np.zeros_like(rate)
        if t_ref_ns < self.guard_until_ns and rate.size:
            # a recapture's brake and transfer: the update's speed limited (recapture_adaptation)
            rate = np.array(rate, dtype=float)
            if cap_rate(rate, motion.guard_rate(law)):
                self._event('adaptation_guarded')
        max_delta = self.rate_limit * gap * 1e-9 if self.rate_limit > 0 and gap else 0.0
        changed = limit_command(u, law.effort_limit, self.u_prev, max_delta)
        if changed:
            self._event('saturated_commands')
            if self.anti_windup == 1 and rate.size:
                # §1.6: the applied torque is not the law's, so its update is not integrated
                rate = np.zeros_like(rate)
                self._event('adaptation_frozen')
        if self.rate_limit > 0:
            self.u_prev = u.copy()
        self.last_cmd = self.enc_cmd.encode(t_ns, u)
        self.pub_cmd.publish(self.last_cmd)
        self.pub_err.publish(self.enc_err.encode(t_ns, x[0:nj] - ref[0], x[nj:2 * nj] - ref[1]))
        self.pub_ref.publish(self.enc_ref.encode(t_ns, ref[0], ref[1], ref[2]))
        if self.enc_est is not None and self.steps % self.decimation == 0:
            self.pub_est.publish(self.enc_est.encode(t_ns, th))
        self.pending = rate
        self._prefetch_reference(t_ref_ns)
        self.last_t_ns = t_ns
        self.last_x = x
        self.peer_lockstep = self._state_lockstep
        self.steps += 1
        self.rate_steps += 1
        self.last_valid_wall = time.monotonic()
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info('joint_states resumed')
        self.compute.add(time.perf_counter() - t0)

    def answer_inactive(self, t_ns, x):
        """Configured but not active: stop_behavior.deactivate 'gravity' answers every state
        with g(q, thhat) (stamped: a lockstep sim goes on, the arm stays where it is); 'zero'
        answers nothing (its one zero command was sent at deactivation)."""
        self.last_t_ns = t_ns
        self.last_x = x
        self.last_cmd = None
        self.peer_lockstep = self._state_lockstep
        self.last_valid_wall = time.monotonic()
        self.pending = None
        self.need_start = True
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info('joint_states resumed')
        if self.law is None or self.values['stop_behavior.deactivate'] != 'gravity':
            return
        self.pub_cmd.publish(self.enc_cmd.encode(t_ns, self._hold_torque(x)))
        self._event('inactive_commands')

    def _start_reference(self, t_ref_ns, q, v):
        """Activation (or a new timeline): the reference starts where the arm is (§0.4, R2),
        braking it first if it moves (R3: it fell before the first state was answered)."""
        self.need_start = False
        self.ref_obj, T = motion.initial_reference(self.law, t_ref_ns * 1e-9, q, v)
        self.guard_until_ns = -1        # a first plan adapts freely (motion.guard_until_ns)
        if motion.moving(v):
            self.get_logger().warn(f'the arm moves at the first state ({np.round(v, 4).tolist()} rad/s): '
                                   f'braked, then transferred ({T:.3f} s)')
        self._ref_cache = None
        self.u_prev = np.zeros(0)
        src = self.law.params['reference.source']
        if T > 0.0:
            off = np.abs(q - self.law.trajectory.eval_many(np.array([t_ref_ns * 1e-9]))[0][0])
            self.get_logger().info(
                f'started {off.max():.4g} rad off the profile ({self.law.joint_names[int(off.argmax())]}): '
                f'transfer of {T:.3f} s from the measured position onto it')
        elif src != 'profile':
            self.get_logger().info(f'holding the measured position {np.round(q, 5).tolist()} '
                                   f'(reference.source = {src})')

    def _recapture(self, t_ref_ns, q, gap, force=False, v=None):
        """After a gap in the answered states, or with the arm beyond recapture_error from its
        reference: re-plan from where the arm is, and how fast it moves (§0.4)."""
        T = motion.recapture(self.law, self.ref_obj, t_ref_ns * 1e-9, q, force=force, v=v)
        self._ref_cache = None
        self.guard_until_ns = motion.guard_until_ns(self.law, t_ref_ns, T)
        self._event('recaptures')
        why = (f'no state answered for {gap * 1e-9:.3f} s' if gap is not None else
               f"link error beyond recapture_error {self.law.params['recapture_error']} rad")
        self._warn('recaptures', f'{why}: reference re-planned from the measured position '
                                 f'(transfer {T:.3f} s)')

    def _reference(self, t_ns):
        """ref(t_k), evaluated REF_CHUNK samples ahead on the stamp grid (one numpy call per
        chunk instead of one per step; t = t_ns * 1e-9 exactly as offline)."""
        ro = self.ref_obj
        c = self._ref_cache
        if c is not None and c[0] == ro.version:
            i, r = divmod(t_ns - c[1], c[2])
            if r == 0 and 0 <= i < c[3].shape[0]:
                return c[3][i]
        step = self.period_ns
        if not step or step <= 0:
            return ro.evaluate(t_ns * 1e-9)
        return self._fill_reference(t_ns, step)[0]

    def _fill_reference(self, t_ns, step):
        ts = t_ns + np.arange(REF_CHUNK, dtype=np.int64) * step
        ro = self.ref_obj
        refs = ro.eval_many(ts * 1e-9)
        self._ref_cache = (ro.version, t_ns, step, refs)
        return refs

    def _prefetch_reference(self, t_ns):
        """After the step's messages are out: the next chunk before this one runs out."""
        c = self._ref_cache
        if c is not None and c[0] == self.ref_obj.version and (t_ns - c[1]) // c[2] >= REF_CHUNK - 1:
            self._fill_reference(t_ns + c[2], c[2])

    def _check_timeout(self, now):
        if self.law is None or self.last_valid_wall is None or self.state_timeout <= 0.0:
            return
        if self.peer_lockstep:
            # a lockstep sim waits for its recorder or the CPU with the answer to its last
            # state in hand: nothing is lost, and lockstep never depends on wall time
            return
        if now - self.last_valid_wall <= self.state_timeout:
            return
        how = self.values['stop_behavior.lost_state']
        if not self.timed_out:
            # the pending update is kept: its step is capped at max_stamp_jump anyway, and a
            # lockstep sim that waited (for the recorder, for the CPU) lost nothing, so the
            # next state must integrate exactly as offline
            self.timed_out = True
            self.next_zero = now
            self.lost_u = self._hold_torque() if how == 'gravity' else np.zeros(self.n_joints)
            self.get_logger().error(
                f'no valid joint_states for {self.state_timeout} s: commanding '
                + ('the estimated gravity torque at the last measured position '
                   f'{np.round(self.lost_u, 3).tolist()} N m' if how == 'gravity' else 'zero effort')
                + ' (stop_behavior.lost_state)')
        if now >= self.next_zero:
            self.pub_cmd.publish(self.enc_cmd.encode(NO_STATE_NS, self.lost_u))
            self.zero_sent += 1
            self.next_zero = now + self.zero_period

    # ------------------------------------------------------------------------- diagnostics
    def status(self, now):
        if self.law is None:
            values = {'lifecycle_state': self.lifecycle_label(),
                      'trajectories_rejected': self.traj_rejects.total}
            for k, c in self.traj_rejects.counts.items():
                values[f'trajectory_rejected_{k}'] = c
            return (WARN, f'{self.lifecycle_label()}: not configured'
                    + (f' ({self._configure_error})' if getattr(self, '_configure_error', '') else ''),
                    values)
        n, mean, mx = self.compute.take()
        dt = now - self.rate_t0
        rate = self.rate_steps / dt if dt > 0 else 0.0
        self.rate_steps, self.rate_t0 = 0, now
        age = (now - self.last_valid_wall) if self.last_valid_wall is not None else float('nan')
        window = self.rejects.take_window()
        ev_window = {k: v - self._events_window[k] for k, v in self.events.items()}
        self._events_window = dict(self.events)
        if self.timed_out:
            level, msg = ERROR, (f'no valid joint_states for {age:.3g} s (timeout '
                                   f'{self.state_timeout} s): zero effort')
            if window:
                msg += '; ' + window_message(window, 'joint_states')
        elif self.last_valid_wall is None:
            level, msg = WARN, 'waiting for joint_states'
            if window:
                msg += '; ' + window_message(window, 'joint_states')
        elif window:
            level, msg = WARN, 'running; ' + window_message(window, 'joint_states')
        elif ev_window['output_non_finite'] or ev_window['estimate_rejected']:
            level, msg = WARN, ('running; non-finite law output or estimate update in the last '
                                  'second: zero effort / estimates held (check the gains)')
        else:
            level, msg = OK, 'running'
        if not self.active:
            msg = msg.replace('running', f'inactive ({self.values["stop_behavior.deactivate"]} '
                                         'effort)', 1)
        if len(self.publishers_seen) > 1:
            level = ERROR
            msg += (f'; {len(self.publishers_seen)} publishers on joint_states '
                    f'({", ".join(self.publishers_seen)}): the first stream is followed')
        sat_share = ev_window['saturated_commands'] / n if n else 0.0   # n: steps this window
        if sat_share > SATURATION_WARN_SHARE and n >= 10:
            # saturation breaks (I1) while it acts; most of the time saturated is a gain
            # problem, not a disturbance: say so instead of only counting
            text = (f'{100 * sat_share:.0f} % of the commands saturated at effort_limit in the '
                    'last window: the gains may be too high for this arm and rate '
                    '(docs/control-law.md §7.4)')
            self._warn('saturated_commands', text)
            if level == OK:
                level, msg = WARN, 'running; ' + text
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
        values.update(self._learned_model())
        values['lifecycle_state'] = self.lifecycle_label()
        values['joint_states_publishers'] = len(self.publishers_seen)
        values['publisher_handovers'] = self.lock.handovers
        values['stop_commands_sent'] = self.stop_commands
        values['trajectories_rejected'] = self.traj_rejects.total
        for k, c in self.traj_rejects.counts.items():
            values[f'trajectory_rejected_{k}'] = c
        return level, msg, values

    def _learned_model(self):
        """URDF arms: the estimated body parameters as a user reads them (control-law.md §7.6):
        per body mass, centre of mass, smallest pseudo-inertia eigenvalue and whether it is
        physically consistent; and the bodies that are not."""
        law = self.law
        if not getattr(law, 'urdf', False) or not law.n_estimates:
            return {}
        from ..control import geometry as G
        nb = len(law.robot.bodies)
        th = G.bodies(self.thhat, nb)
        ok = G.consistent(th)
        lam = G.min_eigenvalues(th)
        out = {'inconsistent_bodies': ', '.join(b for b, k in zip(law.robot.bodies, ok) if not k)}
        for b, row, k, lm in zip(law.robot.bodies, th, ok, lam):
            m = row[0]
            c = row[1:4] / m if m > 0 else np.full(3, np.nan)
            out[f'learned_{b}'] = (f'm {m:.4g} kg, c ({c[0]:.4g}, {c[1]:.4g}, {c[2]:.4g}) m, '
                                   f'J_min {lm:.3g}, ' + ('consistent' if k else 'INCONSISTENT'))
        return out

    def publish_diagnostics(self, now):
        level, msg, values = self.status(now)
        self.pub_diag.publish(cdr.encode_diagnostic_array(
            self.get_clock().now().nanoseconds,
            [(level, self.get_fully_qualified_name(), msg,
              self.law.model if self.law is not None else '', values)]))

    # -------------------------------------------------------------------------------- loop
    def flush_outputs(self, timeout=5.0):
        """On SIGINT/SIGTERM: the last commands, errors, references and estimates reach a
        recorder that lags (at most ``timeout`` s), as the sim does with its states."""
        process.flush_publishers(self, (self.pub_cmd, self.pub_err, self.pub_ref, self.pub_est), timeout)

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
        while process.ok(self) and time.monotonic() < end:
            if time.monotonic() >= up and self.outputs_matched():
                return
            executor.spin_once(timeout_sec=0.005)
        if process.ok(self):
            self.get_logger().warning('not every subscriber of the outputs is matched; starting anyway')

    def run(self, executor):
        try:
            self._run(executor)
        finally:
            try:
                if self.law is not None and not self.finalized:
                    # a JointGroupEffortController applies the last command until told
                    # otherwise: leave it the documented one, not the last tracking torque
                    self._stop_command(self.values['stop_behavior.shutdown'], 'shutting down')
                if self.finalized and not process.stop_signalled():
                    # a lifecycle shutdown (no signal: run_node will not flush): the stop
                    # command reaches the driver before the process goes
                    process.flush_publishers(self, (self.pub_cmd,), 2.0)
                self.get_logger().info(
                    f"controller stopped: {self.steps} states answered, {self.events['skipped']} "
                    f'skipped, {self.rejects.total} rejected, {self.events["restarts"]} restarts')
            except Exception:  # noqa: BLE001 - logging at shutdown is best effort
                pass

    def _discard(self):
        """Unconfigured: states are taken and dropped (no law to judge them by)."""
        for _ in range(DRAIN_MAX):
            if self.loop.take(self.sub_state) is None:
                break

    def _run(self, executor):
        raise_priority(self, self.values['realtime_priority'])
        loop = self.loop
        next_diag = time.monotonic() + 1.0
        started = False
        more = False
        while process.ok(self) and not self.finalized:
            now = time.monotonic()
            wait = min(next_diag - now, 0.02)
            if self.law is not None:
                if self.timed_out:
                    wait = min(wait, self.next_zero - now)
                elif self.last_valid_wall is not None and self.state_timeout > 0 \
                        and not self.peer_lockstep:
                    # (a lockstep peer never times out: without this guard the wait went
                    # negative once the timeout had passed and the loop spun at full speed)
                    wait = min(wait, self.last_valid_wall + self.state_timeout - now + 1e-4)
            if more or loop.wait(int(max(wait, 0.0) * 1e9)):
                if self.law is None:
                    self._discard()
                    more = False
                else:
                    if not started:
                        # the first state stays queued (the sim waits for its command) while
                        # the outputs match a recorder started first
                        self.wait_for_outputs(executor)
                        started = True
                    more = self.drain()
            now = time.monotonic()
            self._check_timeout(now)
            if now >= self.next_graph_check:
                self._check_publishers()
                self.next_graph_check = now + 1.0
            if now >= next_diag:
                self.publish_diagnostics(now)
                next_diag = now + 1.0
            loop.service(executor)

    def _check_publishers(self):
        """Every publisher of joint_states, from the graph: more than one is reported at ERROR,
        naming them (the locked stream is still the only one acted on, StreamLock)."""
        try:
            infos = self.get_publishers_info_by_topic(self.sub_state.topic_name)
        except Exception:  # noqa: BLE001 - a graph query racing shutdown
            return
        pubs = tuple(sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name} (gid "
                            f"{bytes(i.endpoint_gid[:16]).hex()})" for i in infos))
        if len(pubs) > 1 and pubs != self.publishers_seen:
            self.get_logger().error(
                f'{len(pubs)} publishers on {self.sub_state.topic_name}: {", ".join(pubs)}; '
                'only the first stream is acted on, the others are rejected as foreign_publisher')
        elif len(pubs) <= 1 and len(self.publishers_seen) > 1:
            self.get_logger().info(f'one publisher on {self.sub_state.topic_name} again')
        self.publishers_seen = pubs


def main(args=None):
    return process.run_node(ControllerNode, 'controller', args)


if __name__ == '__main__':
    sys.exit(main())
