"""Before state 0: the sim waits until its endpoints are matched with every subscriber and
publisher the graph shows, and the counts hold still (endpoint discovery on a busy host
trickles in); a controller's command publisher must read joint_states too.
"""

import time

from robot_hinf_control.nodes import process

SETTLE_S = 0.5  # the matched counts must hold still this long before state 0
PAIR_WAIT_S = 10.0  # how long state 0 waits for each command publisher to read joint_states too


class SimStartup:
    """Part of SimNode: ``wait_for_match``."""

    def wait_for_match(self, executor):
        logged = 0.0
        settle = None
        last_counts = None
        t0 = time.monotonic()
        while process.ok(self):
            now = time.monotonic()
            js = self.pub_js.get_subscription_count()
            need = [js >= 1, self.sub_cmd.get_publisher_count() >= 1]
            relaxed = now - t0 > 2.0 and all(need)
            if not relaxed:
                need.append(js >= self.count_subscribers(self.pub_js.topic_name))
                need.append(
                    self.pub_dist.get_subscription_count() >= self.count_subscribers(self.pub_dist.topic_name)
                )
                if self.pub_clock is not None:
                    need.append(
                        self.pub_clock.get_subscription_count()
                        >= self.count_subscribers(self.pub_clock.topic_name)
                    )
            if now - t0 <= PAIR_WAIT_S:
                # a controller's command publisher seen before its joint_states subscription (a
                # slow or lossy discovery): starting then lets the arm fall until the controller
                # sees its first state; a commander that reads no joint_states (a hand-made
                # publisher) is accepted after PAIR_WAIT_S
                need.append(self._commanders_read_states())
            counts = (
                js,
                self.count_subscribers(self.pub_js.topic_name),
                self.pub_dist.get_subscription_count(),
                self.sub_cmd.get_publisher_count(),
            )
            if counts != last_counts:
                settle = None  # the graph is still changing
                last_counts = counts
            if all(need):
                if settle is None:
                    settle = now + SETTLE_S
                elif now >= settle:
                    who = sorted(
                        f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                        for i in self.get_subscriptions_info_by_topic(self.pub_js.topic_name)
                    )
                    self.get_logger().info(
                        f'matched ({js} joint_states subscribers {who}, '
                        f'{self.sub_cmd.get_publisher_count()} effort_commands publishers): starting'
                    )
                    return True
            else:
                settle = None
            if now - logged > 5.0:
                logged = now
                self.get_logger().info(
                    'waiting for a joint_states subscriber and an effort_commands publisher'
                )
            executor.spin_once(timeout_sec=0.02)
        return False

    def _commanders_read_states(self):
        """Every node publishing effort_commands also subscribes to joint_states (graph). An
        endpoint whose node is not known yet (its node's graph info has not arrived: seen
        across network namespaces) proves nothing: not yet."""

        def nodes(infos):
            return {(i.node_namespace, i.node_name) for i in infos}

        cmd = nodes(self.get_publishers_info_by_topic(self.sub_cmd.topic_name))
        js = nodes(self.get_subscriptions_info_by_topic(self.pub_js.topic_name))
        if any(name == '_NODE_NAME_UNKNOWN_' for _, name in cmd | js):
            return False
        return cmd <= js
