"""What the controller commands when it does not track: the stop behaviours
(``stop_behavior.*``: gravity at the last measured position with the current estimates, or
zero effort) at deactivation, shutdown and error, an inactive controller's answers, and the
watchdog of lost states (``state_timeout``).
"""

import time

import numpy as np

from ...control.actuation import limit_command
from ...control.supervisor import finite_within
from ...motion import planner as motion

NO_STATE_NS = -1  # the answered stamp of a command that answers no state (lost state)
STOP_NS = -2  # ... and of a stop command (deactivate, shutdown: stop_behavior.*)


class Stopping:
    """Part of ControllerNode: the commands of a controller that does not track."""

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
        u = motion.gravity_torque(self.law, x[: self.n_joints], self.thhat)
        if not finite_within(u, np.inf):
            return np.zeros(self.n_joints)
        limit_command(u, self.law.effort_limit, np.zeros(0), 0.0)
        return u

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
                + (
                    'the estimated gravity torque at the last measured position '
                    f'{np.round(self.lost_u, 3).tolist()} N m'
                    if how == 'gravity'
                    else 'zero effort'
                )
                + ' (stop_behavior.lost_state)'
            )
        if now >= self.next_zero:
            self.pub_cmd.publish(self.enc_cmd.encode(NO_STATE_NS, self.lost_u))
            self.zero_sent += 1
            self.next_zero = now + self.zero_period
