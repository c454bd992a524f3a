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
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from ..control.conditions import GainError
from . import process
from .controller.configuration import Configuration
from .controller.diagnostics import EVENT_KINDS, ControllerDiagnostics
from .controller.intake import StateIntake
from .controller.loop import ControllerLoop
from .controller.step import ControlStep
from .controller.stopping import Stopping
from .controller.trajectory import TRAJECTORY_REJECT_KINDS, Trajectories
from .diagnostics import KindLog, Stats
from .fast_loop import FastLoop, ManualGroup
from .inputs import REJECT_KINDS
from .parameters import declare_table
from .qos import data_qos, diagnostics_qos, loop_reader_qos

STATE_LABELS = {
    LcState.PRIMARY_STATE_UNCONFIGURED: 'unconfigured',
    LcState.PRIMARY_STATE_INACTIVE: 'inactive',
    LcState.PRIMARY_STATE_ACTIVE: 'active',
    LcState.PRIMARY_STATE_FINALIZED: 'finalized',
}


class ControllerNode(
    ControllerLoop,
    StateIntake,
    ControlStep,
    Stopping,
    Trajectories,
    ControllerDiagnostics,
    Configuration,
    LifecycleNode,
):
    """The controller; ``run()`` is its loop (returns on shutdown or when finalized). Its
    parts are the mixins of robot_hinf_control.nodes.controller; here are its construction,
    its lifecycle transitions and ``~/reset``.

    Lifecycle (rclpy.lifecycle, as a ros2_control controller): *configure* builds the law
    from the parameters (model, gains and their conditions, the profile against the limits);
    *activate* arms tracking: the next state starts the reference where the arm is (§0.4);
    *deactivate* stops tracking (``stop_behavior.deactivate``); *cleanup* forgets the law and
    the estimates; *shutdown* sends the ``stop_behavior.shutdown`` command and ends the loop.
    ``autostart`` (default) configures and activates at start-up.
    """

    guard_until_ns = -1  # end of a recapture's transfer, on the reference clock (motion.guard_until_ns)
    last_cmd = None  # the encoded command of the last answered state (re-sent on a resend)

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
            JointState,
            'joint_states',
            lambda _m: None,
            loop_reader_qos(self.values['qos_depth']),
            callback_group=ManualGroup(),
            raw=True,
        )
        self.sub_traj = self.create_subscription(
            JointTrajectory, '~/joint_trajectory', self._on_trajectory, 10
        )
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
        self.event_log = KindLog(self.get_logger(), ())  # throttled warnings of events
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
            self._quiet_failure = True  # run_node prints the one line of a refused config
            self.trigger_configure()
            self._quiet_failure = False
            if self.law is None:
                raise ValueError(self._configure_error)
            self.trigger_activate()
            self.get_logger().info('controller ready: kernels loaded, first evaluation done')
        else:
            self.get_logger().info(
                "controller unconfigured (autostart false): waiting for "
                "'ros2 lifecycle set /controller configure'"
            )

    # ------------------------------------------------------------------ lifecycle
    def lifecycle_label(self):
        try:
            sid = self._state_machine.current_state[0]
        except Exception:  # noqa: BLE001 - rclpy internals differ between releases
            return 'active' if self.active else ('inactive' if self.law is not None else 'unconfigured')
        return STATE_LABELS.get(sid, 'transitioning')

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
        self.get_logger().info(
            'activated: the next state starts the reference where the arm is '
            f"(reference.source = {self.law.params['reference.source']})"
        )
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

    # ------------------------------------------------------------------ reset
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
        response.message = f'estimates reset to thhat0 ({self.law.n_estimates} values); stamp history cleared'
        self.get_logger().info('estimates reset to thhat0')
        return response


def main(args=None):
    return process.run_node(ControllerNode, 'controller', args)


if __name__ == '__main__':
    sys.exit(main())
