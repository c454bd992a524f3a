"""The controller's configuration: the law and everything sized by it built from the
parameters (lifecycle *configure*), and live parameter changes (``ros2 param set``).
"""

import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult

from ... import params as P
from ...bag import cdr
from ...control.actuation import ANTI_WINDUP, cap_rate, limit_command
from ...control.conditions import GainError
from ...control.laws import make_law
from ...control.supervisor import Freshness, Plausibility, StampGate, StreamLock, finite_within
from ...motion import planner as motion
from ..inputs import StateMatcher, state_block, state_joint_names
from ..parameters import parameter_value

# parameters of the node, not of the law: a live change never builds a new law
NODE_ONLY = (
    'realtime_priority',
    'state_timeout',
    'estimate_publish_decimation',
    'qos_depth',
    'position_bound',
    'velocity_bound',
    'max_stamp_jump',
    'restart_estimates',
    'max_state_bytes',
    'autostart',
    'stop_behavior.deactivate',
    'stop_behavior.shutdown',
    'stop_behavior.lost_state',
    'recapture_gap',
    'estimates_resets',
)


class Configuration:
    """Part of ControllerNode: ``_configure`` (the law, the supervisors, the encoders, the
    timeline's state) and ``_on_set_parameters``."""

    def _read_values(self):
        out = {}
        for spec in P.CONTROLLER:
            v = parameter_value(self.get_parameter(spec.name))
            out[spec.name] = P.coerce('controller', spec.name, v if v is not None else spec.default)
        return out

    def _configure(self, values):
        """Build the law (GainError names a broken condition) and everything sized by it."""
        law = make_law(values)
        motion.check_reference_params(law)
        self.law = law
        self.thhat = law.thhat0.copy()
        self.state_names = tuple(getattr(law, 'state_joint_names', None) or state_joint_names(law.model))
        self.matcher = StateMatcher(
            self.state_names, state_block(law.model, len(self.state_names)), on_ignored=self._on_ignored
        )
        self._configure_supervisors(values)
        link = tuple(law.joint_names)
        nj = self.n_joints = len(link)  # commanded (link) joints: 2, or the URDF's n
        self.enc_ref = cdr.JointStateEncoder(link, (nj, nj, nj))
        self.enc_err = cdr.JointStateEncoder(link, (nj, nj, 0))
        self.enc_cmd = cdr.CommandEncoder(nj)
        self._make_est_encoder()
        n = len(self.state_names)
        self.dec_state = cdr.JointStateEncoder(self.state_names, (n, n, n))
        self.dec_lockstep = cdr.JointStateEncoder(self.state_names, (n, n, n), frame_id=cdr.LOCKSTEP_FRAME)
        self.peer_lockstep = False  # the last valid state came from a lockstep sim
        self._ref_cache = None
        self.ref_obj = None  # reference.Reference, planned at the first active state
        self.need_start = True
        self.u_prev = np.zeros(0)
        self.pending = None  # rate_j of the last answered state j
        self.last_t_ns = None  # stamp of the last answered state
        self.period_ns = None  # smallest stamp step seen (the reference cache's grid)
        # reference_time first_state: a robot's stamps are wall-clock time (about 1.7e9 s), so
        # the reference runs from the first answered state of the timeline instead
        self.origin_from_first = values['reference_time'] == 'first_state'
        self.origin_ns = 0 if not self.origin_from_first else None
        self.last_valid_wall = None
        self.timed_out = False
        self.next_zero = 0.0
        self.last_x = None
        self._state_lockstep = False
        self._load_kernels(law, nj)
        robot = getattr(law, 'robot', None)
        where = (
            (
                f" (robot '{robot.name}', {robot.n} joints"
                + (f", locked {', '.join(robot.locked_joints)}" if robot.locked_joints else '')
                + ')'
            )
            if robot is not None
            else ''
        )
        self.get_logger().info(
            f"configured: law '{law.name}' on model '{law.model}'{where}, {law.n_estimates} "
            f"estimates, expecting joints {', '.join(self.state_names)}, commanding "
            f"{', '.join(link)}, effort limit {law.effort_limit.tolist()} N m, reference "
            f"{values['reference.source']}"
        )

    def _configure_supervisors(self, values):
        """What judges the states (timeout, plausibility, stamps, stream, freshness) and what
        bounds the command, from the parameters."""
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
        self.lock = StreamLock(
            max_gap=max(1000, 10 * int(values['qos_depth'])),
            handover_s=self.state_timeout if self.state_timeout > 0 else 0.5,
        )
        self.anti_windup = ANTI_WINDUP[values['anti_windup']]
        self.rate_limit = float(values['effort_rate_limit'])
        self.recapture_gap_ns = int(round(float(values['recapture_gap']) * 1e9))

    def _load_kernels(self, law, nj):
        # load the numba kernels now (from the on-disk cache, compiled by scripts/bootstrap.sh),
        # not at the first state
        x0 = np.zeros(2 * len(self.state_names))
        law.evaluate(x0, law.reference(0.0), self.thhat)
        law.post_step(self.thhat.copy())
        limit_command(np.zeros(nj), law.effort_limit, np.zeros(nj), 1.0)
        cap_rate(np.ones(max(law.n_estimates, 1)), 0.5)  # a recapture's cap (RL)
        finite_within(np.zeros(nj), 1.0)
        self.plausible.check(np.zeros(nj), np.zeros(nj))

    def _make_est_encoder(self):
        labels = tuple(self.law.labels)
        self.enc_est = cdr.JointStateEncoder(labels, (len(labels), 0, 0)) if labels else None

    def _on_ignored(self, names):
        self.get_logger().info(
            f"joint_states also carries {', '.join(names)}: not controlled, ignored (listed as "
            "ignored_joints in diagnostics)"
        )

    GAIN_LOG_PERIOD = 1.0  # [s] between two 'gains changed' lines
    _gain_changes = 0  # changes since the last 'gains changed' line
    _gain_log_t = -1e9  # when it was logged [monotonic s]

    def _log_gain_change(self, law_changes):
        # rclpy's logger inspects the caller's frame (about 1 ms): this runs in the loop thread,
        # so a storm of parameter calls is logged once per GAIN_LOG_PERIOD with a count
        now = time.monotonic()
        self._gain_changes += 1
        if now - self._gain_log_t < self.GAIN_LOG_PERIOD:
            return
        more = self._gain_changes - 1
        self._gain_changes, self._gain_log_t = 0, now
        self.get_logger().info(
            f'gains changed: {law_changes}' + (f' ({more} earlier changes not logged)' if more else '')
        )

    def _on_set_parameters(self, parameters):
        changes = {}
        table = {p.name for p in P.CONTROLLER}
        for prm in parameters:
            if prm.name not in table:
                continue
            if prm.name == 'estimates_resets' and not getattr(self, '_own_change', False):
                return SetParametersResult(
                    successful=False,
                    reason='estimates_resets is set by the controller (call ~/reset to reset the estimates)',
                )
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
                    successful=False, reason='the change would alter the estimate vector'
                )
        if new_law is not None:
            self.law = new_law
            self._log_gain_change(law_changes)
            self.anti_windup = ANTI_WINDUP[new_law.params['anti_windup']]
            self.rate_limit = float(new_law.params['effort_rate_limit'])
        self.values.update(changes)
        if 'state_timeout' in changes:
            self.state_timeout = float(changes['state_timeout'])
        if 'estimate_publish_decimation' in changes:
            self.decimation = int(changes['estimate_publish_decimation'])
        if 'position_bound' in changes or 'velocity_bound' in changes:
            self.plausible = Plausibility(
                changes.get('position_bound', self.plausible.position_bound),
                changes.get('velocity_bound', self.plausible.velocity_bound),
            )
        if 'max_stamp_jump' in changes:
            self.max_jump_s = float(changes['max_stamp_jump'])
            self.gate.max_jump_ns = int(round(self.max_jump_s * 1e9))
        if 'restart_estimates' in changes:
            self.restart_policy = changes['restart_estimates']
        if 'recapture_gap' in changes:
            self.recapture_gap_ns = int(round(float(changes['recapture_gap']) * 1e9))
            self.fresh = Freshness(changes['recapture_gap'])
        return SetParametersResult(successful=True)
