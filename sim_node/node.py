"""sim_node (node name ``sim``): the simulated arm (robot_hinf_control.plant.Plant) as a ROS 2 node.

Publishes ``joint_states`` (stamp = simulation time k * period_ns; position, velocity and the
effort applied over the period that ends at the stamp: u_{k-1}, zeros at k = 0, elastic link
joints: the spring torque K (qm - ql)), ``disturbance`` (w(t_k) in ``effort``, held by the
plant over the period that starts at the stamp), ``sim/true_parameters`` (transient-local,
once), ``/clock`` when ``publish_clock``, ``/diagnostics`` at 1 Hz. Subscribes
``effort_commands`` (joint1, joint2), applied with a zero-order hold and saturated at
``effort_limit`` (per joint, default (300, 150) N m, live).

Model ``urdf`` (robot_hinf_control.plant.UrdfPlant): ``joint_states`` and ``disturbance``
carry the URDF's controlled ``joints`` (command order; the locked joints are not published),
``effort_commands`` needs one value per controlled joint in that order, ``sim/true_parameters``
the URDF's standard inertial parameters (labels ``<link>.<kind>``), and ``effort_limit``
defaults to the URDF's ``<limit effort>`` (an explicit value is capped by it, live too).

Commands: the **newest** valid command is the one held. Our controller stamps each command
with the state it answers (layout label ``stamp_ns:<t>``, bag.cdr.CommandEncoder), so the
sim knows the lag of what it applies exactly, in periods; a command without that label (a
foreign controller, ``ros2 topic pub``) answers the newest published state; one labelled -1
(the controller's watchdog zeros) answers no state. Rejected, counted per kind and logged once
per kind then at most every 5 s: ``oversized``, ``malformed``, ``wrong_length``, ``non_finite``,
``unknown_stamp`` (answers a state never published). A command older than the one held is
dropped (``stale_commands``). Saturation is not an error: counted as ``saturated_commands``.

Modes:

* ``lockstep``: publish state k, wait (without timeout) for its command, integrate one period
  (RK4, ``substeps``) with u_k and w(t_k) held, publish state k + 1. Deterministic; the samples
  are those of ``robot_hinf_control.simulate.simulate(plant, law, duration, 'sampled')``.
  Period k is integrated only with a command that answers state k (labelled with its stamp,
  or unlabelled: a foreign controller's). Nothing in lockstep depends on wall time: the
  controller's watchdog zeros (stamp -1: the sim waited longer than its ``state_timeout``
  for the recorder or for the CPU), its stop commands (-2) and commands answering another
  state are counted (``watchdog_commands``, ``stop_commands``, ``stale_commands``) and never
  applied; the summary line says so.
* ``realtime``: a wall-clock schedule at ``rate_hz``. State k is published at tick k; the plant
  is integrated as soon as the command answering state k arrives; if it has not arrived by
  tick k + 1 the newest command is held (``missed``) and the plant integrated then. The lag of
  every applied command (periods between the state it answers and the period it is applied
  over) is recorded: ``lag_p99_periods`` and a histogram in diagnostics and the summary.
  **Bounded lag by construction**: a period is never integrated with a command answering a
  state more than ``max_lag`` (2) periods older: at such a tick the sim waits for a fresher
  command (``lag_waits``; simulation time slips behind wall time, as a simulator of a plant
  whose controller is late may), publishing state k again after 2, 4, 8, ... periods of the
  wait when the controller had kept up until then (``state_resends``: over a lossy link state
  k or its answer was lost, and a best-effort reader gets no repair; the controller re-sends
  its command for a state it already answered; a slow controller gets no copies to answer).
  After ``command_timeout`` (0.1 s) of wall time without one
  the controller is *lost*: zero effort, the sim goes on at the wall-clock rate
  (``lost_periods``, WARN) until fresh commands come back. A due tick whose own answer has
  not come waits ``answer_wait`` (1 period) for it before acting on an older command within
  ``max_lag``. A tick that wakes late by at most ``catch_up`` periods (default 50) is caught up: the
  ticks due meanwhile follow at once, each waiting for its answer as above, so simulation time
  stays on the wall clock without bursting past the controller; a later one re-anchors the
  schedule (both counted as ``late_ticks``). Parameter services and diagnostics run in the
  slack before a tick, and at least every 0.2 s whatever the load. A tick that got its fresh
  command while waiting publishes the next state at once. ``lag_policy`` ``hold`` instead
  waits at most ``lag_wait`` periods, then integrates with the held command
  (``late_periods``): the lag is no longer bounded by ``max_lag`` (docs/benchmarks.md: the
  measured trade-off).
  Real-time factor (simulated / wall time) in /diagnostics (``realtime_factor`` over the last
  window, ``realtime_factor_run``, ``realtime_factor_min``) and the summary; a window below
  0.9 in realtime is WARN and one log line at most every 10 s ("real time lost: ...").

Fail-safe: after every period the state is checked (robot_hinf_control.plant.Plant.runaway):
non-finite, a joint faster than ``runaway_velocity`` or beyond ``runaway_position``, and the
plant has **diverged**: the
node logs "plant diverged at t = ... s: <reason>", stops integrating and publishing states,
reports ERROR with ``diverged_at_s`` in /diagnostics and keeps serving its parameters and
diagnostics until it is stopped (run_experiment stops the graph and exits non-zero).

Start: before state 0 the node waits until ``joint_states`` has a matched subscriber (and as
many matched subscribers as the graph shows, so a recorder started first is matched too; after
2 s with at least one it goes on with a warning), ``effort_commands`` has a matched publisher,
and the ``disturbance`` (and ``/clock``) publishers are matched to every subscriber the graph
shows; then it waits until these counts have not changed for 0.5 s (endpoint discovery on a
busy host trickles in). Parameter services are served meanwhile.

With ``duration`` > 0 the node publishes states k = 0..N (t_N = duration), waits for the
command answering state N (lockstep: forever; realtime: at most 1 s), waits (at most 5 s) until
every reliable subscriber has acknowledged every sample, and exits 0, logging a
one-line summary ("sim finished: ...": achieved rate, state -> command latency median, p99,
max, lag percentiles, missed periods, late ticks, speed as a multiple of real time).

Loop: see robot_hinf_control.nodes.fast_loop (raw CDR in and out via robot_hinf_control.bag.cdr,
a hand-rolled wait set, ``spin_once(0)`` for the parameter services) and
bench/bench_ros_loop.py.
SIGINT and SIGTERM end the node with exit code 0, after the same one-line summary
("sim stopped: ...", e.g. of an unbounded run).
"""

import sys
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from robot_hinf_control import params as P
from robot_hinf_control.bag import cdr
from robot_hinf_control.nodes import process
from robot_hinf_control.nodes.diagnostics import KindLog, Stats
from robot_hinf_control.nodes.fast_loop import FastLoop, ManualGroup
from robot_hinf_control.nodes.inputs import state_block, unpack_state
from robot_hinf_control.nodes.parameters import declare_table, parameter_value
from robot_hinf_control.nodes.qos import data_qos, diagnostics_qos, latched_qos, loop_reader_qos
from robot_hinf_control.nodes.scheduling import raise_priority
from robot_hinf_control.control.supervisor import StreamLock
from robot_hinf_control.model.plant import make_plant

from .diagnostics import LAG_BINS, LAT_RING, SimDiagnostics
from .lockstep import Lockstep
from .realtime import SLOW_MAX_S, Realtime
from .startup import SimStartup

CMD_KINDS = ('oversized', 'malformed', 'wrong_length', 'non_finite', 'unknown_stamp', 'foreign_publisher')
HANDOVER_S = 0.5  # a silent commander hands over to a new one (a restarted controller)
ACK_TIMEOUT_S = 5.0  # at the end: wait this long for every subscriber to acknowledge
DIST_CHUNK = 200  # disturbance samples evaluated per numpy call
CMD_DRAIN_MAX = 64  # commands taken per wake-up at most (the newest valid one is held)
MAX_COMMAND_BYTES = 4096  # far above any command for a few joints


class SimNode(Lockstep, Realtime, SimStartup, SimDiagnostics, Node):
    """The simulated arm; ``run()`` publishes the states and integrates the plant until the
    run ends (or the node is stopped). Its parts are the mixins of the sim_node package;
    here are its construction, its live parameters, the step of the plant, the states it
    publishes and the commands it takes."""

    def __init__(self, **kwargs):
        super().__init__('sim', **kwargs)
        self.values = declare_table(self, 'sim')
        self.plant = make_plant(self.values)
        pl = self.plant
        self.x = pl.initial_state()
        self._read_values()
        self._create_endpoints()
        n = len(pl.joint_names)
        self.block = state_block(pl.model, n)  # layout of x (inputs.pack_state)
        self.nu = int(pl.effort_limit.size)  # actuators: values per command
        # a lockstep sim says so in every state (frame_id LOCKSTEP_FRAME): it waits for the
        # answer, so a controller never takes its silence (waiting for the recorder, for the
        # CPU) for a lost robot
        self.enc_js = cdr.JointStateEncoder(
            pl.joint_names, (n, n, n), frame_id=cdr.LOCKSTEP_FRAME if self.lockstep else ''
        )
        self.enc_dist = cdr.JointStateEncoder(pl.disturbance_names, (0, 0, pl.nw))
        self.rejects = KindLog(self.get_logger(), CMD_KINDS)
        # one commander: the stamps of a second controller's commands (another graph in the
        # same DDS domain, a stray test node) look just as valid, since every sim's time
        # starts at 0; taken as answers they ended a lockstep run's determinism and
        # diverged the elastic arm. Its stream of sequence numbers tells it apart.
        self.cmd_lock = StreamLock(handover_s=HANDOVER_S)
        self.loop = FastLoop(self, [self.sub_cmd])
        # its own wait set: waiting for the recorder must not wake on queued commands (the
        # controller's watchdog zeros), nor the command wait on progress messages
        self.progress_loop = FastLoop(self, [self.sub_progress])
        self._load_kernels()
        self._init_run()
        self._log_start()

    def _read_values(self):
        """The node's own settings from the declared values."""
        pl = self.plant
        self.mode = self.values['mode']
        self.lockstep = self.mode == 'lockstep'
        self.period_ns = pl.period_ns
        duration = float(self.values['duration'])
        self.n_last = int(round(duration * 1e9 / self.period_ns)) if duration > 0 else None
        self.runaway_velocity = float(self.values['runaway_velocity'])
        self.runaway_position = float(self.values['runaway_position'])
        self.command_timeout = float(self.values['command_timeout'])
        self.max_lag = int(self.values['max_lag'])
        self.lag_policy = self.values['lag_policy']
        self.lag_wait = float(self.values['lag_wait'])
        self.answer_wait = float(self.values['answer_wait'])
        self.catch_up = int(self.values['catch_up'])
        self.controller_lost = False

    def _create_endpoints(self):
        """The publishers and the raw (loop-taken) subscriptions of the contract."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        qos = data_qos(self.values['qos_depth'])
        self.pub_js = self.create_publisher(JointState, 'joint_states', qos)
        self.pub_dist = self.create_publisher(JointState, 'disturbance', qos)
        self.pub_true = self.create_publisher(JointState, 'sim/true_parameters', latched_qos())
        self.pub_clock = self.create_publisher(Clock, '/clock', qos) if self.values['publish_clock'] else None
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', diagnostics_qos())
        # realtime: the loop's reader is best effort (a lost packet must not hold the newer
        # commands back until its repair: across a lossy link the sim then starved to zero
        # effort); lockstep waits for every answer, so it reads reliably
        self.sub_cmd = self.create_subscription(
            Float64MultiArray,
            'effort_commands',
            lambda _m: None,
            qos if self.lockstep else loop_reader_qos(self.values['qos_depth']),
            callback_group=ManualGroup(),
            raw=True,
        )
        # lockstep flow control: a recorder's progress (the newest state stamp it has taken
        # on every topic); the sim never runs more than RECORDER_WINDOW states ahead of it
        self.sub_progress = self.create_subscription(
            Clock, 'recorder/progress', lambda _m: None, data_qos(10), callback_group=ManualGroup(), raw=True
        )
        self.progress_ns = -1
        self.recorder_waits = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _load_kernels(self):
        pl = self.plant
        nu = self.nu
        t0 = time.monotonic()
        pl.step(pl.initial_state(), np.zeros(nu), np.zeros(pl.nw))  # load the numba kernels now
        pl.runaway(pl.initial_state(), 1.0, 1.0)
        if time.monotonic() - t0 > 2.0:  # not from the cache (jit.COLD_NOTICE said so)
            self.get_logger().info(f'numba kernels compiled in {time.monotonic() - t0:.0f} s')

    def _init_run(self):
        """The state of a run before state 0: the held command, the latency and lag records,
        the counters."""
        pl = self.plant
        nu = self.nu
        self.k = 0  # index of the last published state
        self.u_held = np.zeros(nu)  # newest valid command
        self.held_j = None  # index of the state it answers (None: no state)
        self.answered_k = -1  # newest state index a command has answered
        self.u_applied = np.zeros(nu)
        self.stepped = False  # state k already integrated to k + 1
        self.w = np.zeros(pl.nw)
        self._dist_k0 = 0
        self._dist = np.zeros((0, pl.nw))
        self.t_pub = np.zeros(LAT_RING, dtype=np.int64)
        self.lat = np.zeros(LAT_RING, dtype=np.int64)  # state -> command latencies [ns], a ring
        self.lat_n = 0
        self.lag_hist = np.zeros(LAG_BINS, dtype=np.int64)
        self.arrival_lag = None  # periods between the newest command's state and its arrival
        self.events = {
            'missed': 0,
            'late_ticks': 0,
            'lag_waits': 0,
            'late_periods': 0,
            'lost_periods': 0,
            'state_resends': 0,
            'stale_commands': 0,
            'saturated_commands': 0,
            'watchdog_commands': 0,
            'stop_commands': 0,
        }
        self._events_window = dict(self.events)
        self.step_stats = Stats()
        self.phase = 'waiting for subscribers'
        self.diverged = None  # (t_s, reason)
        self.t_start = None
        self.rate_k0 = 0
        self.rate_t0 = time.monotonic()
        self._slow_due = 0.0
        self.rt_window = float('nan')  # real-time factor over the last diagnostics window
        self.rt_window_min = float('nan')
        self._rt_logged = None  # when "real time lost" was last logged

    def _log_start(self):
        pl = self.plant
        duration = float(self.values['duration'])
        robot = getattr(pl, 'robot', None)
        if robot is not None:
            self.get_logger().info(
                f"robot '{robot.name}': joints {', '.join(pl.joint_names)}"
                + (
                    f"; locked {', '.join(f'{j} at {v:g}' for j, v in zip(robot.locked_joints, robot.locked_positions))}"
                    if robot.locked_joints
                    else ''
                )
            )
        self.get_logger().info(
            f"model '{pl.model}', {self.mode} at {pl.rate_hz:g} Hz, "
            f"duration {'unbounded' if self.n_last is None else f'{duration:g} s ({self.n_last + 1} states)'}, "
            f"effort limit {pl.effort_limit.tolist()} N m"
        )

    # ----------------------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        for prm in parameters:
            if prm.name not in ('effort_limit', 'command_timeout', 'max_lag', 'lag_wait', 'answer_wait'):
                continue
            try:
                v = P.coerce('sim', prm.name, parameter_value(prm))
                if prm.name == 'effort_limit':
                    v = self.plant.actuator_limits(v)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if prm.name == 'effort_limit':
                self.plant.effort_limit = v
            elif prm.name == 'max_lag':
                self.max_lag = int(v)
            elif prm.name == 'lag_wait':
                self.lag_wait = float(v)
            elif prm.name == 'answer_wait':
                self.answer_wait = float(v)
            else:
                self.command_timeout = float(v)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------- states, commands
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
        pos, vel = unpack_state(self.x, self.block)
        eff = self.plant.joint_efforts(self.x, self.u_applied)
        self._js_msg = self.enc_js.encode(t_ns, pos, vel, eff)
        self.pub_js.publish(self._js_msg)
        self.t_pub[k % LAT_RING] = time.perf_counter_ns()
        self.stepped = False
        self.w = self._disturbance(k)
        self.pub_dist.publish(self.enc_dist.encode(t_ns, (), (), self.w))
        if self.pub_clock is not None:
            self.pub_clock.publish(cdr.encode_clock(t_ns))

    def resend_state(self):
        """Publish state k once more (the same message): while a due tick waits for a command
        within max_lag over a lossy link, either state k or its answer was lost, and nothing
        else would come until command_timeout (then zero effort); the controller answers a
        state it has not seen, and re-sends its command for one it has answered."""
        self.pub_js.publish(self._js_msg)
        self.events['state_resends'] += 1

    def step(self):
        """Integrate state k -> k + 1 with the held command (and w(t_k)); False if the plant
        diverged (then nothing more is integrated)."""
        t0 = time.perf_counter()
        k = self.k
        u = self.u_held
        j = self.held_j
        if self.controller_lost:
            u = np.zeros(self.nu)
            self.events['lost_periods'] += 1
        elif j is not None:
            self.lag_hist[min(k - j, LAG_BINS - 1)] += 1
        self.u_applied = self.plant.step(self.x, u, self.w)
        if self.plant.saturated:
            self.events['saturated_commands'] += 1
        self.stepped = True
        self.step_stats.add(time.perf_counter() - t0)
        why = self.plant.runaway(self.x, self.runaway_velocity, self.runaway_position)
        if why is not None:
            t = (k + 1) * self.period_ns * 1e-9
            self.diverged = (t, why)
            self.phase = 'diverged'
            self.get_logger().error(
                f'plant diverged at t = {t:.6g} s: {why}; stopped integrating '
                '(parameters and diagnostics stay served)'
            )
            return False
        return True

    def take_commands(self):
        """Take the queued commands (at most CMD_DRAIN_MAX); the newest valid one is held.
        Returns True if one of them answers state k (or answers no particular state)."""
        got = False
        for _ in range(CMD_DRAIN_MAX):
            taken = self.loop.take_with_seq(self.sub_cmd)
            if taken is None:
                break
            data, seq, _src = taken
            who = self.cmd_lock.classify(seq, time.monotonic())
            if who == 'foreign':
                self.rejects.hit(
                    'foreign_publisher',
                    'effort_commands rejected: from a second '
                    f'publisher (sequence number {seq}, the locked stream is at '
                    f'{self.cmd_lock.last_seq}): only the first controller commands',
                )
                continue
            if who == 'handover':
                self.get_logger().warning(
                    'effort_commands: the commanding publisher was silent '
                    f'for {HANDOVER_S:g} s and a new one publishes: following it'
                )
            now = time.perf_counter_ns()
            if len(data) > MAX_COMMAND_BYTES:
                self.rejects.hit('oversized', f'effort_commands of {len(data)} bytes: not decoded')
                continue
            try:
                u, ans = cdr.decode_command(data)
            except cdr.CdrError as exc:
                self.rejects.hit('malformed', f'malformed effort_commands ({exc})')
                continue
            if u.size != self.nu:
                self.rejects.hit('wrong_length', f'effort_commands with {u.size} values (need {self.nu})')
                continue
            if not np.isfinite(u).all():
                self.rejects.hit('non_finite', f'effort_commands not finite: {u.tolist()}')
                continue
            if ans is None:
                j = self.k  # unstamped: answers the newest state
            elif ans < 0:
                # -1: the controller's watchdog (lost states); -2: a stop command (deactivated)
                self.events['watchdog_commands' if ans == -1 else 'stop_commands'] += 1
                if self.lockstep:
                    # answers no state: a lockstep sim that waits (for the recorder, for the
                    # CPU) holds its plant still, so a controller whose wall-clock watchdog
                    # fired meanwhile has lost nothing; applying its zeros would integrate a
                    # period open loop and end determinism
                    continue
                j = None  # realtime: the watchdog's zeros are applied
            else:
                j, r = divmod(ans, self.period_ns)
                if r or j > self.k:
                    self.rejects.hit(
                        'unknown_stamp',
                        f'effort_commands answering stamp {ans} ns, which was never published',
                    )
                    continue
                if j < self.answered_k or (self.lockstep and j != self.k):
                    # lockstep: state k is integrated with the answer to state k, nothing else
                    self.events['stale_commands'] += 1
                    continue
                if self.k - j < LAT_RING:
                    self.lat[self.lat_n % LAT_RING] = now - int(self.t_pub[j % LAT_RING])
                    self.lat_n += 1
            self.u_held = u
            self.held_j = j
            if j is not None:
                self.answered_k = j
                self.arrival_lag = self.k - j
                if self.controller_lost and self._fresh():
                    self.controller_lost = False
                    self.get_logger().info('fresh commands again: the controller is back')
            if j is None or j == self.k:
                got = True
        return got

    # ------------------------------------------------------------------------------ run
    def run(self, executor):
        self.publish_true_parameters()
        if not self.wait_for_match(executor):
            return
        # both modes: in lockstep too, because a FIFO controller woken by our publish would
        # otherwise preempt this process in the middle of it (measured: 86 us per publish)
        raise_priority(self, self.values['realtime_priority'])
        self.phase = 'running'
        self.t_start = time.monotonic()
        self.rate_t0 = self.t_start
        self.publish_state()
        if self.mode == 'lockstep':
            self._run_lockstep(executor)
        else:
            self._run_realtime(executor)
        if not process.ok(self):
            # SIGINT/SIGTERM (an unbounded run ends so): the same one-line summary
            if self.diverged is None and self.context.ok():
                self.get_logger().info(self.summary('sim stopped'))
            return
        if self.diverged is not None:
            self._serve(executor)
            return
        self.phase = 'finished'
        self.publish_diagnostics(time.monotonic())
        self.get_logger().info(self.summary())
        if self.mode == 'lockstep' and not self._wait_for_recorder(executor, self.k, timeout=ACK_TIMEOUT_S):
            self.get_logger().warning(f'the recorder has not taken the last states within {ACK_TIMEOUT_S} s')
        # the last states must reach every (slower) subscriber before the node goes away
        process.flush_publishers(
            self,
            [p for p in (self.pub_js, self.pub_dist, self.pub_clock, self.pub_true) if p is not None],
            ACK_TIMEOUT_S,
        )

    def _serve(self, executor):
        """After a divergence: no more states; parameters and diagnostics until stopped."""
        self.publish_diagnostics(time.monotonic())
        self._next_diag = time.monotonic() + 1.0
        while process.ok(self):
            if self.loop.wait(20_000_000):
                while self.loop.take(self.sub_cmd) is not None:
                    pass
            self._slow(executor, time.monotonic(), force=True)

    def _slow(self, executor, now, force=False):
        """Diagnostics (1 Hz) and parameter services."""
        if now >= self._next_diag:
            self.publish_diagnostics(now)
            self._next_diag = now + 1.0
        self.loop.service(executor, force=force)
        self._slow_due = now + SLOW_MAX_S

    def _finished(self):
        return self.n_last is not None and self.k >= self.n_last


def main(args=None):
    return process.run_node(SimNode, 'sim', args)


if __name__ == '__main__':
    sys.exit(main())
