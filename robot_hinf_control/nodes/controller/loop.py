"""The controller's loop (robot_hinf_control.nodes.fast_loop.FastLoop, bench/bench_ros_loop.py):
the states taken in the main thread, the watchdog, the graph check, diagnostics and the slow
services between steps; the wait for a recorder's subscriptions before the first state; the
last commands at the end.
"""

import time

from .. import process
from ..scheduling import raise_priority
from .intake import DRAIN_MAX

OUTPUT_MATCH_TIMEOUT = 3.0
DISCOVERY_S = 1.0  # a node younger than this may not have discovered every subscriber yet


class ControllerLoop:
    """Part of ControllerNode: ``run`` (returns on shutdown or when finalized)."""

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
                    f'skipped, {self.rejects.total} rejected, {self.events["restarts"]} restarts, '
                    f'{self.events["commands_resent"]} commands resent'
                )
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
                elif self.last_valid_wall is not None and self.state_timeout > 0 and not self.peer_lockstep:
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
