"""The declarative parameter table of every node (one source for declaration, validation,
defaults of offline runs and the README's parameter table), after ros2_controllers'
generate_parameter_library.

A ``Param`` has a ROS type, a default, an optional range and a read-only flag. Gains
are *live* (changeable with ``ros2 param set``); whatever defines the model or the
experiment's structure is read-only. Every gain has a *numerically safe* range in its
descriptor (``ros2 param describe`` shows it; offline configs are checked against it too):
wide enough for any sensible tuning, narrow enough that no product of gains, states and
periods can overflow (gamma >= 1e-3 keeps 1/(4 gamma^2) <= 2.5e5; Gamma <= 1e5; kp <= 1e6).
The law's own conditions (gamma > 0, beta1 > 2, mu1 > 0, ...) are checked on top by
:mod:`robot_hinf_control.control.laws`, which names the broken condition in its refusal.

Safety defaults (docs/interfaces.md, "Realtime loop and failure handling"): both nodes limit
the actuator effort to ``EFFORT_LIMIT`` = (300, 150) N m. The paper's arm (10 kg and 5 kg links
of 1 m) needs 122.6 / 24.5 N m just to hold itself horizontal and peaks at 145 / 32 N m in the
paper scenario (192 N m at gamma = 0.3); arms of that size and reach have joint torque limits of
that order (KUKA LBR iiwa 14: 320 / 176 N m at its shoulder / elbow class joints; UR10: 330 /
150 N m), so the limits never bind in the paper's runs but stop an absurd command.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Mapping, TypeVar, overload

import numpy as np

from .model.arm import ArmParameters
from .param_group import ParamGroup
from .param_structs import STRUCTS, ControllerParams, RecorderParams, SimParams

_ARM = ArmParameters()
EFFORT_LIMIT = [300.0, 150.0]
_GAIN_MAX = 1e6


@dataclass(frozen=True)
class Param:
    name: str
    type: str  # 'double', 'integer', 'bool', 'string', 'double_array', 'string_array'
    default: object
    description: str
    lo: float | None = None  # inclusive bounds of the ROS descriptor (None = unbounded)
    hi: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] = ()
    condition: str = ''  # the law's own condition, named in a range refusal (e.g. 'gamma > 0')
    length: str = ''  # array length rule, shown in the descriptor (checked by the law/plant)


def _physical(prefix_desc: str) -> list[Param]:
    return [
        Param(
            'model',
            'string',
            'rigid_2link',
            f'{prefix_desc} model (urdf: any serial arm '
            'from robot_description or urdf_path, rigid, Theorem 1 laws)',
            read_only=True,
            choices=('rigid_2link', 'elastic_2link', 'urdf'),
        ),
        Param(
            'robot_description',
            'string',
            '',
            'model urdf: the URDF XML itself (the ROS '
            'convention, as robot_state_publisher has it); wins over urdf_path',
            read_only=True,
        ),
        Param(
            'urdf_path',
            'string',
            '',
            'model urdf: a URDF file, or the name of one shipped '
            'in robot_hinf_control/urdf/ (paper_2link.urdf, ur5e.urdf, panda.urdf)',
            read_only=True,
        ),
        Param(
            'joints',
            'string_array',
            [],
            'model urdf: the controlled joints in command order '
            '(empty: every movable joint, URDF tree order); other joints in a JointState are '
            'ignored',
            read_only=True,
        ),
        Param(
            'locked_positions',
            'double_array',
            [],
            'model urdf: positions the uncontrolled '
            'movable joints are locked at, in URDF order (empty: 0 clipped into each joint\'s '
            'limits) [rad or m]',
            read_only=True,
        ),
        Param(
            'mass',
            'double_array',
            _ARM.mass,
            'link masses m_i [kg]',
            read_only=True,
            length='2 values, one per joint',
        ),
        Param(
            'length',
            'double_array',
            _ARM.length,
            'link lengths l_i [m]',
            read_only=True,
            length='2 values, one per joint',
        ),
        Param(
            'com',
            'double_array',
            _ARM.com,
            'distance of link i centre of mass from its joint lc_i [m]',
            read_only=True,
            length='2 values, one per joint',
        ),
        Param(
            'inertia',
            'double_array',
            _ARM.inertia,
            'link inertia about its centre of mass I_i [kg m^2]',
            read_only=True,
            length='2 values, one per joint',
        ),
        Param(
            'gravity',
            'double',
            _ARM.gravity,
            'gravity g0 [m/s^2]; 0 = horizontal arm',
            lo=0.0,
            hi=100.0,
            read_only=True,
        ),
        Param(
            'stiffness',
            'double_array',
            _ARM.stiffness,
            'elastic joint stiffness k_i [N m/rad] (elastic model)',
            read_only=True,
            length='2 values, one per joint',
        ),
        Param(
            'motor_inertia',
            'double_array',
            _ARM.motor_inertia,
            'motor inertia reflected to the link side J_i [kg m^2] (elastic model)',
            read_only=True,
            length='2 values, one per joint',
        ),
    ]


# the same in both nodes of the control loop
_REALTIME_PRIORITY = Param(
    'realtime_priority',
    'integer',
    10,
    'SCHED_FIFO priority of the node\'s threads (its loop and the DDS threads) where the OS '
    'allows it (root, CAP_SYS_NICE or an rtprio limit), so that other processes cannot '
    'delay the control loop; where it refuses, a short scheduler slice for the loop threads '
    'and SCHED_BATCH for the DDS timer threads (no permission needed); 0 = normal '
    'scheduling',
    lo=0,
    hi=98,
    read_only=True,
)

SIM = [
    *_physical('plant'),
    Param(
        'rate_hz',
        'double',
        1000.0,
        'state publishing and command period 1/rate [Hz]',
        lo=1.0,
        hi=20000.0,
        read_only=True,
    ),
    Param('substeps', 'integer', 1, 'RK4 steps per period', lo=1, hi=1000, read_only=True),
    Param(
        'initial_positions',
        'double_array',
        [0.0, 0.0],
        'initial link positions [rad] (elastic: motors start at qm = ql + K^-1 g(ql))',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param(
        'initial_velocities',
        'double_array',
        [0.0, 0.0],
        'initial link velocities [rad/s]',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param(
        'disturbance.profile',
        'string',
        'paper',
        'disturbance profile (paper = control-law.md §6.1)',
        read_only=True,
        choices=('none', 'paper', 'pulses', 'steps', 'sine_bursts', 'noise'),
    ),
    Param('disturbance.scale', 'double', 1.0, 'multiplier on the whole profile', read_only=True),
    Param(
        'disturbance.amplitude',
        'double_array',
        [5.0],
        'per-channel amplitude [N m] (parametric profiles)',
        read_only=True,
    ),
    Param('disturbance.t_start', 'double', 1.0, 'window start [s]', lo=0.0, read_only=True),
    Param('disturbance.t_end', 'double', 9.0, 'window end [s]', lo=0.0, read_only=True),
    Param('disturbance.frequency', 'double_array', [4.0], 'sine_bursts frequency [rad/s]', read_only=True),
    Param('disturbance.period', 'double', 2.0, 'pulses period [s]', lo=0.0, read_only=True),
    Param('disturbance.duty', 'double', 0.5, 'pulses duty cycle', lo=0.0, hi=1.0, read_only=True),
    Param('disturbance.seed', 'integer', 0, 'noise seed', read_only=True),
    Param('disturbance.bandwidth', 'double', 20.0, 'noise bandwidth [rad/s]', lo=0.0, read_only=True),
    Param(
        'mode',
        'string',
        'realtime',
        'realtime (wall-clock period) or lockstep (wait for the command of each state; deterministic)',
        read_only=True,
        choices=('realtime', 'lockstep'),
    ),
    Param(
        'duration',
        'double',
        0.0,
        'stop after this simulated time [s]; 0 = run until stopped',
        lo=0.0,
        read_only=True,
    ),
    Param('publish_clock', 'bool', False, 'publish /clock with the simulation time', read_only=True),
    Param(
        'effort_limit',
        'double_array',
        EFFORT_LIMIT,
        'actuator limit: applied efforts saturate at +-limit [N m], one value for every '
        'joint or one per joint; 0 = none (for that joint)',
        lo=0.0,
        hi=1e6,
        length='1 value (every joint) or 2 (one per joint)',
    ),
    Param(
        'max_lag',
        'integer',
        2,
        'realtime: a period is never integrated with a command answering a state more than '
        'this many periods older; the sim waits for a fresher one instead (simulation time '
        'slips behind wall time, counted as lag_waits), so the lag is bounded by construction',
        lo=0,
        hi=1000,
    ),
    Param(
        'command_timeout',
        'double',
        0.1,
        'realtime: after this much wall time without a fresh enough command the controller is '
        'lost: zero effort, the sim goes on at the wall-clock rate until fresh commands '
        'come back [s]',
        lo=0.001,
        hi=60.0,
    ),
    Param(
        'runaway_velocity',
        'double',
        100.0,
        'a joint (link or motor) faster than this, or a non-finite state, ends the run: '
        '"plant diverged at t = ..." and ERROR [rad/s]; 0 = non-finite only',
        lo=0.0,
        hi=1e6,
        read_only=True,
    ),
    Param(
        'runaway_position',
        'double',
        100.0,
        'a joint (link or motor) beyond +-this ends the run like runaway_velocity [rad]; '
        '0 = no position check',
        lo=0.0,
        hi=1e6,
        read_only=True,
    ),
    Param(
        'urdf_limits',
        'bool',
        True,
        'model urdf: the URDF\'s joint limits act as the robot\'s safety stop: a joint more '
        'than 0.1 rad (m) beyond its <limit lower/upper> or faster than 1.5 x its <limit '
        'velocity> ends the run like runaway_velocity; false = runaway_velocity/position only',
        read_only=True,
    ),
    _REALTIME_PRIORITY,
    Param('qos_depth', 'integer', 1000, 'keep-last depth of every topic', lo=1, hi=100000, read_only=True),
    Param(
        'friction_viscous',
        'double_array',
        [],
        'model urdf: viscous joint friction F_v per joint, tau_f = F_v q\' + F_c tanh(q\'/v_s) '
        '(control-law.md §7.8) [N m s/rad]; empty = none',
        lo=0.0,
        hi=1e6,
        read_only=True,
        length='empty, 1 value (every joint) or one per joint',
    ),
    Param(
        'friction_coulomb',
        'double_array',
        [],
        'model urdf: smooth Coulomb joint friction F_c per joint [N m]; empty = none',
        lo=0.0,
        hi=1e6,
        read_only=True,
        length='empty, 1 value (every joint) or one per joint',
    ),
    Param(
        'friction_velocity_scale',
        'double',
        0.05,
        'model urdf: velocity scale v_s of the smooth Coulomb term tanh(q\'/v_s) [rad/s]',
        lo=1e-6,
        hi=1e3,
        read_only=True,
    ),
    Param(
        'armature',
        'double_array',
        [],
        'model urdf: joint armature (rotor inertia seen by the joint) per joint, added to B '
        '(control-law.md §7.8) [kg m^2]; empty = the URDF\'s (none)',
        lo=0.0,
        hi=1e6,
        read_only=True,
        length='empty, 1 value (every joint) or one per joint',
    ),
    Param(
        'lag_policy',
        'string',
        'wait',
        'realtime: at a tick whose newest command answers a state more than max_lag periods '
        'older, wait (for a fresher one, up to command_timeout: simulation time slips until '
        'catch_up recovers it, the lag stays bounded) or hold (wait at most lag_wait, then integrate the period with '
        'the held command, counted as late_periods: simulation time stays on the wall clock, '
        'the lag is bounded by command_timeout only)',
        read_only=True,
        choices=('wait', 'hold'),
    ),
    Param(
        'lag_wait',
        'double',
        0.5,
        'realtime, lag_policy hold: the longest wall time a tick waits for a command within '
        'max_lag before the period acts on the held one [periods]',
        lo=0.0,
        hi=1000.0,
    ),
    Param(
        'answer_wait',
        'double',
        1.0,
        'realtime: at a due tick whose own answer has not come but a command within max_lag '
        'has, the longest wall time to wait for the answer before the period acts on the '
        'newer-than-max_lag one [periods]; 0 = act at once',
        lo=0.0,
        hi=10.0,
    ),
    Param(
        'catch_up',
        'integer',
        50,
        'realtime: a tick that wakes late by at most this many periods is caught up (the '
        'next periods follow at once, each waiting at most answer_wait for its answer) '
        'instead of re-anchoring the schedule; late ticks are counted either way [periods]',
        lo=0,
        hi=1000,
        read_only=True,
    ),
]

CONTROLLER = [
    Param(
        'law',
        'string',
        'adaptive_hinf',
        'control law',
        read_only=True,
        choices=(
            'adaptive_hinf',
            'elastic_adaptive_hinf',
            'slotine_li',
            'computed_torque',
            'computed_torque_hinf',
            'pd',
            'motor_pd',
        ),
    ),
    *_physical('controller nominal'),
    Param(
        'initial_estimate_scale',
        'double',
        0.5,
        'initial estimates = scale x nominal parameter vectors (paper: 0.5)',
        lo=0.0,
        read_only=True,
    ),
    Param(
        'initial_estimates',
        'double_array',
        [],
        'explicit initial estimates (overrides the scale; empty = unused)',
        read_only=True,
    ),
    Param('gamma', 'double', 0.1, 'L2-gain bound gamma (> 0)', lo=1e-3, hi=1e3, condition='gamma > 0'),
    Param('beta1', 'double', 3.0, 'storage weight beta1 (> 2)', lo=2.0, hi=1e4, condition='beta1 > 2'),
    Param(
        'alpha2',
        'double',
        1.5,
        'sliding gain alpha2 (mu1 = alpha2 beta1 - alpha2^2 - 1 > 0)',
        lo=0.0,
        hi=1e4,
        condition='mu1 > 0',
    ),
    Param('alpha3', 'double', 1.0, 'damping gain alpha3 (> 0)', lo=0.0, hi=1e5, condition='alpha3 > 0'),
    Param(
        'alpha3_per_joint',
        'double_array',
        [],
        'Theorem 1: damping gain per joint (n values, '
        'each > 0), replacing alpha3 (empty: alpha3 on every joint)',
        lo=0.0,
        hi=1e5,
        condition='alpha3 > 0',
        length='empty or one value per joint',
    ),
    Param(
        'alpha4',
        'double',
        30.0,
        'Theorem 2 eta1 gain alpha4 (> 0)',
        lo=0.0,
        hi=_GAIN_MAX,
        condition='alpha4 > 0',
    ),
    Param(
        'alpha5',
        'double',
        0.015,
        'Theorem 2 eta2 gain alpha5 (> 0)',
        lo=0.0,
        hi=_GAIN_MAX,
        condition='alpha5 > 0',
    ),
    Param(
        'c3', 'double', 100.0, 'Theorem 2 storage weight c3 (> 0)', lo=1e-6, hi=_GAIN_MAX, condition='c3 > 0'
    ),
    Param(
        'c4', 'double', 0.1, 'Theorem 2 storage weight c4 (> 0)', lo=1e-6, hi=_GAIN_MAX, condition='c4 > 0'
    ),
    Param(
        'delta',
        'double_array',
        [400.0, 400.0],
        'Theorem 2 a priori lower bounds delta_i < k_i [N m/rad]',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param(
        'alpha_sq', 'double', 2.0, 'Theorem 2 a priori lower bound alpha^2 of det B1', lo=0.0, read_only=True
    ),
    Param(
        'adaptation_gain',
        'double_array',
        [200.0],
        'Theorem 1: Gamma (one scalar, or one value per estimate; model urdf also 10: one '
        'per kind m, mx, my, mz, ixx, ixy, iyy, ixz, iyz, izz, for every link); Theorem 2: G1..G6',
        lo=0.0,
        hi=1e5,
        condition='Gamma > 0',
        length='Theorem 1: 1 value or one per estimate (urdf: or 10, per kind); Theorem 2: 6 (G1..G6)',
    ),
    Param(
        'kp',
        'double_array',
        [],
        'PD position gains [N m/rad] (empty: pd = H-inf linear gains of §1.5, motor_pd = 1000)',
        lo=0.0,
        hi=_GAIN_MAX,
        condition='kp > 0',
        length='empty, 1 value (every joint) or 2 (one per joint)',
    ),
    Param(
        'kd',
        'double_array',
        [],
        'PD velocity gains [N m s/rad] (empty: pd = H-inf linear gains of §1.5, motor_pd = 60)',
        lo=0.0,
        hi=1e5,
        condition='kd > 0',
        length='empty, 1 value (every joint) or 2 (one per joint)',
    ),
    Param(
        'trajectory.type',
        'string',
        'sine',
        'reference trajectory',
        read_only=True,
        choices=('sine', 'quintic', 'sum_of_sines'),
    ),
    Param(
        'trajectory.amplitude',
        'double_array',
        [0.1, 0.1],
        'sine amplitude [rad]',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param(
        'trajectory.frequency',
        'double_array',
        [2.0, 2.0],
        'sine angular frequency [rad/s]',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param(
        'trajectory.phase',
        'double_array',
        [0.0, 0.0],
        'sine phase [rad]',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param(
        'trajectory.offset',
        'double_array',
        [0.0, 0.0],
        'offset [rad]',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param(
        'trajectory.start',
        'double_array',
        [0.0, 0.0],
        'quintic start [rad]',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param(
        'trajectory.goal',
        'double_array',
        [0.5, 0.5],
        'quintic goal [rad]',
        read_only=True,
        length='2 values, one per joint',
    ),
    Param('trajectory.t0', 'double', 0.0, 'quintic start time [s]', read_only=True),
    Param('trajectory.duration', 'double', 2.0, 'quintic duration [s]', lo=0.0, read_only=True),
    Param(
        'trajectory.amplitudes', 'double_array', [0.05, 0.03], 'sum_of_sines amplitudes [rad]', read_only=True
    ),
    Param(
        'trajectory.frequencies',
        'double_array',
        [1.0, 3.0],
        'sum_of_sines frequencies [rad/s]',
        read_only=True,
    ),
    Param(
        'reference.source',
        'string',
        'profile',
        'what the controller tracks (control-law.md §0.4): profile = the trajectory.* profile, '
        'reached from where the arm is by a transfer; hold = the position measured at '
        'activation; trajectory = trajectory_msgs/JointTrajectory on ~/joint_trajectory '
        '(holding until the first one)',
        read_only=True,
        choices=('profile', 'hold', 'trajectory'),
    ),
    Param(
        'reference.start_tolerance',
        'double',
        1e-3,
        'profile: an arm within this of the profile\'s first point at activation follows it at '
        'once (no transfer; the paper\'s runs) [rad]',
        lo=0.0,
        hi=10.0,
    ),
    Param(
        'reference.velocity_share',
        'double',
        0.5,
        'share of each joint\'s velocity limit (URDF <limit velocity>, or '
        'reference.max_velocity) a planned motion (transfer, trajectory) may use',
        lo=1e-3,
        hi=1.0,
    ),
    Param(
        'reference.effort_share',
        'double',
        0.5,
        'share of each joint\'s effort limit the nominal model\'s torque along a planned motion '
        'may use (the rest is the feedback\'s headroom)',
        lo=1e-3,
        hi=1.0,
    ),
    Param(
        'reference.max_velocity',
        'double_array',
        [],
        'velocity limit of planned motions per joint [rad/s] (empty: the URDF\'s <limit '
        'velocity>, none on the two-link arm)',
        lo=0.0,
        hi=1e4,
        length='empty, 1 value (every joint) or one per joint',
    ),
    Param(
        'reference.max_acceleration',
        'double_array',
        [],
        'acceleration limit of planned motions per joint [rad/s^2] (empty: none beyond the effort share)',
        lo=0.0,
        hi=1e6,
        length='empty, 1 value (every joint) or one per joint',
    ),
    Param(
        'reference.position_margin',
        'double',
        0.05,
        'model urdf: planned and profile positions stay this far inside the URDF\'s <limit '
        'lower/upper> (a trajectory point outside is refused) [rad or m]',
        lo=0.0,
        hi=10.0,
    ),
    Param(
        'reference.min_duration',
        'double',
        1.0,
        'shortest transfer from the measured position to the profile [s]',
        lo=0.0,
        hi=60.0,
    ),
    Param(
        'anti_windup',
        'string',
        'freeze',
        'adaptation while a command saturates (control-law.md §1.6): freeze = no estimate update '
        'in a period whose command was clipped at effort_limit; none = integrate the unsaturated '
        'rate (the paper)',
        choices=('freeze', 'none'),
    ),
    Param(
        'effort_rate_limit',
        'double',
        0.0,
        'largest change of a command per second [N m/s] (0 = none); applied after the effort '
        'limit, counted as rate_limited_commands',
        lo=0.0,
        hi=1e9,
    ),
    Param(
        'autostart',
        'bool',
        True,
        'configure and activate at start-up (false: wait in unconfigured for ros2 lifecycle '
        'set or a lifecycle manager)',
        read_only=True,
    ),
    Param(
        'stop_behavior.deactivate',
        'string',
        'gravity',
        'what an inactive controller commands for each state: gravity = the estimated model\'s '
        'gravity torque g(q, thhat) (the arm stays where it is and can be moved by hand); zero '
        '= one zero-effort command, then nothing',
        choices=('gravity', 'zero'),
    ),
    Param(
        'stop_behavior.shutdown',
        'string',
        'zero',
        'last command on SIGINT/SIGTERM/shutdown: zero effort (a JointGroupEffortController '
        'would apply the last command forever) or gravity at the last measured position',
        choices=('gravity', 'zero'),
    ),
    Param(
        'stop_behavior.lost_state',
        'string',
        'gravity',
        'command every 20 ms after state_timeout without a valid state: gravity = the '
        'estimated gravity torque at the last measured position, zero = zero effort',
        choices=('gravity', 'zero'),
    ),
    Param(
        'recapture_error',
        'double',
        0.0,
        'a link position error beyond this on any joint (an arm that fell, was pushed, or '
        'could not follow) re-plans the reference from where the arm is, as at activation, '
        'instead of letting the law saturate towards a reference far away [rad]; 0 = never '
        '(default: the paper\'s scenarios and baselines stay as published, PD\'s error reaches '
        '1.6 rad; the Panda and UR5e configs use 0.5)',
        lo=0.0,
        hi=1e3,
    ),
    Param(
        'estimates_resets',
        'integer',
        0,
        'set by the controller itself: the number of times its estimates were reset to '
        'thhat0 (~/reset, a sim restart with restart_estimates initial); every change appears '
        'in /parameter_events, so a bag shows where the residual starts again (set from '
        'outside: refused)',
        lo=0,
    ),
    Param(
        'recapture_adaptation',
        'string',
        'rate_limited',
        'the estimates during a recapture\'s brake and transfer (control-law.md §0.4, R3): '
        'rate_limited = the update\'s speed capped at |thhat\'| <= 2 |thhat0| per second (the '
        'fault\'s transient drove the paper arm\'s Theorem 1 update to 2e4 per second and wound '
        'its estimates up until the arm spun away); freeze = not updated; on = updated as '
        'always',
        choices=('rate_limited', 'freeze', 'on'),
    ),
    Param(
        'recapture_gap',
        'double',
        0.1,
        'a gap longer than this between two answered states (a stalled controller, lost '
        'states) re-plans the reference from where the arm is, as at activation [s]; 0 = never',
        lo=0.0,
        hi=3600.0,
    ),
    Param(
        'effort_limit',
        'double_array',
        EFFORT_LIMIT,
        'commands saturate at +-limit [N m], one value for every joint or one per joint; '
        '0 = none (for that joint)',
        lo=0.0,
        hi=1e6,
        length='1 value (every joint) or 2 (one per joint)',
    ),
    Param(
        'state_timeout',
        'double',
        0.5,
        'wall-clock seconds without a valid state before zero effort and ERROR',
        lo=0.0,
    ),
    Param(
        'position_bound',
        'double',
        100.0,
        'plausibility: a joint_states position beyond +-bound is rejected (implausible) [rad]; '
        'the default is the sim\'s runaway_position, so the controller never goes blind on a '
        'plant the sim still runs; 0 = no check',
        lo=0.0,
        hi=1e6,
    ),
    Param(
        'velocity_bound',
        'double',
        100.0,
        'plausibility: a joint_states velocity beyond +-bound is rejected (implausible) '
        '[rad/s]; default = the sim\'s runaway_velocity; 0 = no check',
        lo=0.0,
        hi=1e6,
    ),
    Param(
        'max_stamp_jump',
        'double',
        0.02,
        'a state stamped further ahead of the last accepted one than this plus twice the '
        'wall-clock time since is rejected (stamp_jump); the estimates never integrate over '
        'more than this per step [s]',
        lo=1e-6,
        hi=3600.0,
    ),
    Param(
        'reference_time',
        'string',
        'stamp',
        'time of the reference trajectory: stamp = the state\'s stamp (simulation time, as '
        'the sim publishes it), first_state = the stamp minus that of the first answered state '
        '(a real robot\'s wall-clock stamps; again from 0 after a restart or ~/reset)',
        read_only=True,
        choices=('stamp', 'first_state'),
    ),
    Param(
        'restart_estimates',
        'string',
        'initial',
        'estimates after a sim restart (stamps starting again): initial = thhat0 (a fresh '
        'run), keep = the learned ones',
        choices=('initial', 'keep'),
    ),
    _REALTIME_PRIORITY,
    Param(
        'max_state_bytes',
        'integer',
        65536,
        'a joint_states message larger than this is rejected before decoding (oversized)',
        lo=256,
        hi=1 << 24,
        read_only=True,
    ),
    Param('estimate_publish_decimation', 'integer', 1, 'publish estimates every N-th step', lo=1),
    Param('qos_depth', 'integer', 1000, 'keep-last depth of every topic', lo=1, hi=100000, read_only=True),
    Param(
        'adaptation_geometry',
        'string',
        'euclidean',
        'model urdf, adaptive laws: euclidean = thhat\' = -Gamma Y^T r (the paper); consistent = '
        'the Bregman (mirror descent) update of control-law.md §7.6, Gamma^-1 plus a log-det '
        'barrier per body, which keeps every body\'s pseudo-inertia positive definite '
        '(physically consistent estimates; needs consistent initial estimates)',
        read_only=True,
        choices=('euclidean', 'consistent'),
    ),
    Param(
        'adaptation_robust',
        'string',
        'none',
        'model urdf, adaptive laws: none = the update as is; projection = estimates kept in the '
        'ball |thhat - theta_nominal| <= adaptation_bound |theta_nominal| in the Gamma^-1 metric '
        '(control-law.md §7.7; bounded under any disturbance, the dissipation inequality kept '
        'if the true parameters lie in the ball)',
        read_only=True,
        choices=('none', 'projection'),
    ),
    Param(
        'adaptation_bound',
        'double',
        1.0,
        'adaptation_robust projection: radius of the ball around the nominal (the URDF\'s) '
        'parameters, relative to |theta_nominal| in the Gamma^-1 metric',
        lo=1e-6,
        hi=1e6,
        read_only=True,
    ),
    Param(
        'adaptation_barrier',
        'double',
        1.0,
        'adaptation_geometry consistent: weight of the log-det barrier per body (control-law.md '
        '§7.6): at the initial estimates its metric is this x Gamma^-1 or more in every '
        'direction (larger: slower, further from the boundary)',
        lo=1e-9,
        hi=1e9,
        read_only=True,
    ),
    Param(
        'friction_columns',
        'bool',
        False,
        'model urdf: two regressor columns per joint for viscous and smooth Coulomb friction '
        '(control-law.md §7.8), estimates <joint>.viscous and <joint>.coulomb starting at the '
        'URDF\'s <dynamics damping friction> x initial_estimate_scale',
        read_only=True,
    ),
    Param(
        'friction_velocity_scale',
        'double',
        0.05,
        'friction_columns: velocity scale v_s of the smooth Coulomb column tanh(q\'/v_s) '
        '[rad/s] (the sim\'s friction_velocity_scale for an exact model)',
        lo=1e-6,
        hi=1e3,
        read_only=True,
    ),
    Param(
        'friction_adaptation_gain',
        'double_array',
        [1.0],
        'friction_columns: Gamma of the friction estimates, one value or two (viscous, '
        'Coulomb), used unless adaptation_gain has one value per estimate',
        lo=0.0,
        hi=1e5,
        condition='Gamma > 0',
        length='1 or 2 values',
    ),
    Param(
        'armature_columns',
        'bool',
        False,
        'model urdf: one regressor column diag(sdot) per joint for an armature the URDF does '
        'not give (control-law.md §7.8), estimates <joint>.armature from 0 (Gamma: that of '
        'izz)',
        read_only=True,
    ),
]

RECORDER = [
    Param('output', 'string', '', 'bag folder (default bags/<UTC timestamp>)', read_only=True),
    Param(
        'topics',
        'string_array',
        [],
        'topics to record (default: every topic of the contract)',
        read_only=True,
    ),
    Param(
        'max_duration',
        'double',
        0.0,
        'stop after this many seconds; 0 = until stopped',
        lo=0.0,
        read_only=True,
    ),
    Param('qos_depth', 'integer', 1000, 'keep-last depth of every subscription', lo=1, read_only=True),
    Param(
        'realtime_priority',
        'integer',
        0,
        'SCHED_FIFO priority of the recorder\'s threads where the OS allows it (root, CAP_SYS_NICE '
        'or an rtprio limit), e.g. 1: below the nodes\' loops (their realtime_priority, default 10), '
        'above every normal process, so that CPU hogs cannot make a realtime recording fall behind '
        'its queues; 0 (default), or where the OS refuses, SCHED_BATCH (the same share as a normal '
        'process, without preempting the loops)',
        lo=0,
        hi=98,
        read_only=True,
    ),
    Param(
        'flow_control',
        'bool',
        True,
        'publish recorder/progress (the newest state stamp recorded on every topic) so that '
        'a lockstep sim never runs more than 500 states ahead of what is recorded: nothing is '
        'lost whatever the load; false = a stalled recorder loses (and counts) samples',
        read_only=True,
    ),
    Param(
        'parameter_timeout',
        'double',
        30.0,
        'seconds after which sim/controller parameters '
        'that could not be read yet are reported (reading is retried until the recorder stops)',
        lo=0.0,
        read_only=True,
    ),
    Param(
        'compression',
        'string',
        'none',
        'MCAP chunk compression (as rosbag2\'s zstd_fast '
        'preset; metadata.yaml compression fields stay empty)',
        read_only=True,
        choices=('none', 'zstd', 'lz4'),
    ),
]

TABLES = {'sim': SIM, 'controller': CONTROLLER, 'recorder': RECORDER}
# name -> spec per node: coerce runs once per parameter of every law (re)build, and a live
# set_parameters rebuilds the law inside the controller's loop thread
_SPECS = {node: {p.name: p for p in table} for node, table in TABLES.items()}


def defaults(node: str) -> dict[str, Any]:
    return {p.name: (list(p.default) if isinstance(p.default, list) else p.default) for p in TABLES[node]}


def _is_bool(x: object) -> bool:
    return isinstance(x, (bool, np.bool_))


def _is_number(x: object) -> bool:
    """An int or float (numpy's too), never a bool or a string."""
    return isinstance(x, (int, float, np.integer, np.floating)) and not _is_bool(x)


def _type_error(node: str, name: str, spec: Param, value: object, why: str = '') -> ValueError:
    return ValueError(
        f"parameter '{node}.{name}' expects {spec.type}, got {value!r}" + (f' ({why})' if why else '')
    )


def _numeric_text(x: str) -> int | float:
    """A string holding a number (PyYAML reads ``1e-3`` as a string; rcl as a double)."""
    try:
        return int(x.strip())
    except ValueError:
        try:
            return float(x.strip())
        except ValueError:
            raise TypeError from None


def _to_double(x: Any) -> float:
    if isinstance(x, str):
        x = _numeric_text(x)
    if not _is_number(x):
        raise TypeError
    v = float(x)
    if not np.isfinite(v):
        raise ArithmeticError('not finite')
    return v


def _to_integer(x: Any) -> int:
    if isinstance(x, str):
        x = _numeric_text(x)
    if _is_number(x) and isinstance(x, (float, np.floating)):
        if not np.isfinite(x):
            raise ArithmeticError('not finite')
        if float(x) != int(x):
            raise ArithmeticError('not a whole number')
        return int(x)
    if not _is_number(x):
        raise TypeError
    return int(x)


_BOOL_TEXT = {'true': True, 'false': False}


def coerce(node: str, name: str, value: Any) -> Any:
    """Convert ``value`` to the table's type for ``node.name``; raises ValueError naming it.

    Strict like ROS: a bool is not a number (``gamma: true`` is refused, not 1.0), an integer
    parameter takes a whole number only (``substeps: 2.5`` is refused; 2.0 is 2), a number
    or a string is not a bool (only ``true``/``false``), a string parameter takes a string, an
    array takes a list of its element type (or one scalar of it) and never a mix. A string
    that spells a number counts as that number (PyYAML reads ``1e-3`` as a string).
    The message names the parameter: ``parameter 'controller.gamma' expects double, got True``.
    """
    spec = _SPECS[node].get(name)
    v: Any
    if spec is None:
        raise ValueError(f"unknown parameter '{node}.{name}'")
    try:
        if spec.type == 'double':
            v = _to_double(value)
        elif spec.type == 'integer':
            v = _to_integer(value)
        elif spec.type == 'bool':
            if _is_bool(value):
                v = bool(value)
            elif isinstance(value, str) and value.strip().lower() in _BOOL_TEXT:
                v = _BOOL_TEXT[value.strip().lower()]
            else:
                raise TypeError
        elif spec.type == 'string':
            if not isinstance(value, str):
                raise TypeError
            v = value
        elif spec.type == 'double_array':
            seq = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value]
            v = [_to_double(x) for x in seq]
        else:
            seq = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value]
            if not all(isinstance(x, str) for x in seq):
                raise TypeError
            v = list(seq)
    except TypeError:
        raise _type_error(node, name, spec, value) from None
    except ArithmeticError as exc:
        raise _type_error(node, name, spec, value, str(exc)) from None
    if spec.choices and v not in spec.choices:
        raise ValueError(f"parameter '{node}.{name}' must be one of {', '.join(spec.choices)}, got {v!r}")
    vals = v if isinstance(v, list) else [v]
    if spec.type in ('double', 'integer', 'double_array'):
        for x in vals:
            if spec.lo is not None and x < spec.lo or spec.hi is not None and x > spec.hi:
                why = f' (and the law needs {spec.condition})' if spec.condition else ''
                raise ValueError(f"parameter '{node}.{name}' = {x} outside [{spec.lo}, {spec.hi}]{why}")
    return v


@overload
def resolve(node: Literal['sim'], overrides: Mapping[str, Any] | None) -> SimParams: ...
@overload
def resolve(node: Literal['controller'], overrides: Mapping[str, Any] | None) -> ControllerParams: ...
@overload
def resolve(node: Literal['recorder'], overrides: Mapping[str, Any] | None) -> RecorderParams: ...
@overload
def resolve(node: str, overrides: Mapping[str, Any] | None) -> ParamGroup: ...
def resolve(node: str, overrides: Mapping[str, Any] | None) -> ParamGroup:
    """The typed struct of ``node`` (:mod:`.param_structs`): the defaults updated with
    ``overrides`` (a flat ``{dotted.name: value}`` mapping, each value coerced and
    range-checked). A struct of ``node`` is returned as it is: parameters are resolved once,
    where they enter (a config file, the ROS parameters, a bag), and the constructors that
    take them (``make_plant``, ``make_law``) do not parse them again."""
    struct = STRUCTS[node]
    if isinstance(overrides, struct):
        return overrides
    out = defaults(node)
    for k, v in (overrides or {}).items():
        out[k] = coerce(node, k, v)
    return struct.from_flat(out)


G = TypeVar('G', bound=ParamGroup)


def changed(params: G, changes: Mapping[str, Any]) -> G:
    """``params`` (a resolved struct) with ``changes`` (flat dotted names) coerced,
    range-checked and applied; the other values are not parsed again."""
    return params.replace({k: coerce(params.NODE, k, v) for k, v in changes.items()})


def sub(params: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """The ``prefix.*`` entries of a flat parameter dict, without the prefix."""
    n = len(prefix) + 1
    return {k[n:]: v for k, v in params.items() if k.startswith(prefix + '.')}


def markdown_table(node: str) -> str:
    rows = ['| parameter | type | default | range | live | description |', '|---|---|---|---|---|---|']
    for p in TABLES[node]:
        rng = (
            ''
            if p.lo is None and p.hi is None
            else f'[{p.lo if p.lo is not None else "-inf"}, {p.hi if p.hi is not None else "inf"}]'
        )
        if p.choices:
            rng = ' \\| '.join(p.choices)
        rows.append(
            f'| `{p.name}` | {p.type} | `{p.default}` | {rng} | '
            f'{"no" if p.read_only else "yes"} | {p.description} |'
        )
    return '\n'.join(rows)


def flatten_params(d: Any, prefix: str = '') -> dict[str, Any]:
    """A node's parameters as a flat ``{dotted.name: value}`` dict.

    Accepts the flat form, nested dicts, and the ROS parameter-file form
    ``{node: {ros__parameters: {...}}}``.
    """
    if not isinstance(d, dict):
        return {}
    if len(d) == 1:
        ((k, v),) = d.items()
        if isinstance(v, dict) and 'ros__parameters' in v:
            return flatten_params(v['ros__parameters'], prefix)
    if 'ros__parameters' in d and isinstance(d['ros__parameters'], dict):
        return flatten_params(d['ros__parameters'], prefix)
    out = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten_params(v, key + '.'))
        else:
            out[key] = v
    return out
