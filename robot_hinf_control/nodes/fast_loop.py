"""The nodes' realtime loop without an executor: :class:`FastLoop` waits on a few raw-taking
subscriptions that are invisible to the node's executor (:class:`ManualGroup`), with
``executor.spin_once(0)`` for the slow entities (parameter services, ``~/reset``) at a bounded
cadence. The 1 kHz loops take and publish serialized bytes (:mod:`robot_hinf_control.bag.cdr`)
and never build Python message objects.
"""

import time

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy


class ManualGroup(CallbackGroup):
    """Callback group whose entities the executor never runs: FastLoop takes them itself."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


class FastLoop:
    """Wait on a few raw subscriptions (plus a wake-up guard condition) without an executor.

    ``wait(timeout_ns)`` returns the list of ready subscriptions (possibly empty);
    ``take(sub)`` returns the next serialized message (bytes) or None. ``service(executor)``
    runs ready slow entities (parameter services, ~/reset) via ``spin_once(0)`` at most every
    ``slow_period`` seconds.
    """

    def __init__(self, node, subscriptions, slow_period=0.02):
        self.node = node
        self.subs = list(subscriptions)
        self.context = node.context
        self.guard = node.create_guard_condition(lambda: None, callback_group=ManualGroup())
        self.context.on_shutdown(self.wake)
        self._ws = _rclpy.WaitSet(len(self.subs), 1, 0, 0, 0, 0, self.context.handle)
        self.slow_period = slow_period
        self._next_slow = 0.0

    def wake(self):
        try:
            self.guard.trigger()
        except Exception:  # noqa: BLE001 - destroyed at shutdown
            pass

    def wait(self, timeout_ns):
        ws = self._ws
        ws.clear_entities()
        for s in self.subs:
            ws.add_subscription(s.handle)
        ws.add_guard_condition(self.guard.handle)
        ws.wait(int(max(timeout_ns, 0)))
        ready = ws.get_ready_entities('subscription')
        if not ready:
            return ()
        return [s for s in self.subs if s.handle.pointer in ready]

    @staticmethod
    def take(sub):
        res = sub.handle.take_message(sub.msg_type, True)
        if res is None:
            return None
        return res[0]

    @staticmethod
    def take_with_seq(sub):
        """(bytes, publication sequence number or None, source timestamp [ns] or None), or
        None: the number tells the publishers of one topic apart (supervisor.StreamLock), the
        source timestamp how long a sample waited (supervisor.Freshness)."""
        res = sub.handle.take_message(sub.msg_type, True)
        if res is None:
            return None
        info = res[1] if len(res) > 1 and isinstance(res[1], dict) else {}
        return res[0], info.get('publication_sequence_number'), info.get('source_timestamp')

    SERVICE_SHARE = 0.1  # parameter/lifecycle/reset services get at most this share of the time

    def service(self, executor, force=False):
        """One ``spin_once(0)`` of the node's executor, at most every ``slow_period`` s and at
        most ``SERVICE_SHARE`` of the wall time: a storm of parameter calls then waits (its own
        latency grows) instead of starving the control loop."""
        now = time.monotonic()
        if not force and now < self._next_slow:
            return
        if self.context.ok():
            executor.spin_once(timeout_sec=0.0)
        spent = time.monotonic() - now
        # (capped: one long transition, a configure loading a URDF, must not delay the next
        # service call by ten times its length)
        self._next_slow = now + min(max(self.slow_period, spent / self.SERVICE_SHARE), 0.2)
