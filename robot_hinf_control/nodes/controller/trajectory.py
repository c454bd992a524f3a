"""``~/joint_trajectory``: a JointTrajectory (joint_trajectory_controller's semantics, §0.4)
validated and spliced into the reference (motion.planner.apply_trajectory), or refused.
"""

from ...motion import planner as motion
from ...motion.joint_trajectory import TrajectoryError

# the planner's refusals, then the node's own (a trajectory outside reference.source
# 'trajectory', or before activation)
TRAJECTORY_REJECT_KINDS = TrajectoryError.KINDS + ('wrong_source', 'not_active')


class Trajectories:
    """Part of ControllerNode: the ``~/joint_trajectory`` callback."""

    def _on_trajectory(self, msg):
        """~/joint_trajectory (joint_trajectory_controller's semantics, §0.4): validated and
        spliced into the reference from its start time; a refused one changes nothing."""
        if (
            self.law is None
            or not self.active
            or self.ref_obj is None
            or self.need_start
            or self.last_t_ns is None
            or self.origin_ns is None
        ):
            # nothing to join yet: activation (or a reset, a restart) starts the reference at
            # the next state, which would replace a trajectory spliced now
            self.traj_rejects.hit(
                'not_active',
                'joint_trajectory refused: the controller is '
                f'{self.lifecycle_label()}'
                + (
                    ''
                    if self.law is None or not self.active
                    else ' and has no state since its activation (or reset) yet'
                ),
            )
            return
        if self.law.params['reference.source'] != 'trajectory':
            self.traj_rejects.hit(
                'wrong_source',
                'joint_trajectory refused: reference.source is '
                f"{self.law.params['reference.source']!r}, not 'trajectory'",
            )
            return
        now = (self.last_t_ns - self.origin_ns) * 1e-9
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        t_start = now if stamp == 0 else max((stamp - self.origin_ns) * 1e-9, now)
        points = [
            (
                p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                list(p.positions),
                list(p.velocities),
                list(p.accelerations),
            )
            for p in msg.points
        ]
        try:
            info = motion.apply_trajectory(self.law, self.ref_obj, t_start, list(msg.joint_names), points)
        except TrajectoryError as exc:
            self.traj_rejects.hit(
                exc.kind, f'joint_trajectory refused ({exc.kind}): {exc}; the current motion goes on'
            )
            return
        self._ref_cache = None
        self._event('trajectories_accepted')
        if info.get('retimed'):
            self._event('trajectories_retimed')
        self.get_logger().info(
            f"joint_trajectory of {len(points)} points accepted: from {t_start:.4f} s to "
            f"{info['t_end']:.4f} s (reference time)"
            + (
                f", slowed down by {info['stretch_s']:.3f} s to respect the limits"
                if info.get('retimed')
                else ''
            )
        )
