"""Realtime mode: a wall-clock schedule at ``rate_hz`` with the lag of the applied command
bounded by ``max_lag`` (the rules are the sim node's docstring): a due tick waits for its own
answer, then for a fresh enough command, re-sends its state over a lossy link, declares the
controller lost after ``command_timeout``; late ticks are caught up.
"""

import time

from robot_hinf_control.nodes import process

SLACK_NS = 400_000  # realtime: slow work only with this much time left before the tick
SLOW_MAX_S = 0.2  # ... but at least this often, whatever the load


class Realtime:
    """Part of SimNode: ``_run_realtime``."""

    def _wait_limit_ns(self):
        """How long a due tick waits for a command within max_lag: ``command_timeout``
        (lag_policy wait), ``lag_wait`` periods (hold; then the held command acts late)."""
        if self.lag_policy == 'hold':
            return int(min(self.lag_wait * self.period_ns, self.command_timeout * 1e9))
        return int(self.command_timeout * 1e9)

    def _fresh(self):
        """The newest command answers a state at most max_lag periods before state k (and
        there is one: before the first command the held effort is no answer at all, so a
        realtime sim waits for it instead of integrating the first periods at zero effort)."""
        return self.answered_k >= 0 and self.k - self.answered_k <= self.max_lag

    def _run_realtime(self, executor):
        loop = self.loop
        period = self.period_ns
        next_tick = time.monotonic_ns() + period
        self._next_diag = time.monotonic() + 1.0
        final_deadline = None
        due = _DueTick(period)
        self._slow_due = time.monotonic() + SLOW_MAX_S
        while process.ok(self):
            now = time.monotonic_ns()
            if final_deadline is not None:
                if self.answered_k >= self.k or now >= final_deadline:
                    return
                timeout = final_deadline - now
            elif due.waiting_since is not None:
                # integrated while waiting: the tick is past due, publish the next state now
                # (it once waited on here until command_timeout: nothing more comes while the
                # controller has answered the newest state; 0.044x real time beside a hog)
                timeout = (
                    0
                    if self.stepped
                    else min(due.waiting_since + self._wait_limit_ns(), due.next_resend) - now
                )
            elif due.answer_since is not None:
                timeout = 0 if self.stepped else due.answer_since + int(self.answer_wait * period) - now
            else:
                timeout = next_tick - now
            if timeout > 0 and loop.wait(timeout):
                got = self.take_commands()
                if (
                    final_deadline is None
                    and not self.stepped
                    and (got or (due.waiting_since is not None and self._fresh()))
                ):
                    if not self.step():
                        return
                    if due.waiting_since is None and due.answer_since is None:
                        # slack until the next tick: diagnostics and parameter services, only
                        # if enough of it is left (or they have waited too long)
                        t = time.monotonic()
                        if next_tick - time.monotonic_ns() > SLACK_NS or t > self._slow_due:
                            self._slow(executor, t)
                continue
            if final_deadline is not None:
                continue
            now = time.monotonic_ns()
            if now < next_tick:
                continue
            if not self.stepped:
                if not self._act_late(now, due):
                    continue
                if not self.step():
                    return
            else:
                due.stale_since = None
            due.waiting_since = None
            due.answer_since = None
            self.k += 1
            self.publish_state()
            if self._finished():
                final_deadline = time.monotonic_ns() + max(10 * period, 1_000_000_000)
            if now - next_tick > period:
                self.events['late_ticks'] += 1
                if now - next_tick <= self.catch_up * period:
                    # simulation time stays on the wall clock: the next ticks are due at once,
                    # each still waiting (answer_wait) for its own answer, so a late wake-up
                    # costs no simulated time (re-anchoring cost 10 % of it without FIFO)
                    next_tick += period
                else:
                    next_tick = now + period
            else:
                next_tick += period
            t = time.monotonic()
            if t > self._slow_due:
                self._slow(executor, t)

    def _act_late(self, now, due):
        """A due tick whose state k has not been integrated: True to integrate the period now
        (with the held command, or zero effort once the controller is lost), False to wait on
        (for state k's own answer, for a command within max_lag; re-sending state k)."""
        timeout_ns = int(self.command_timeout * 1e9)
        if due.answer_since is None and self.answer_wait > 0 and self._fresh() and not self.controller_lost:
            # the newest command answers an older state: give state k's own answer a
            # moment (a controller at normal priority wakes late) before acting on
            # the older one; a caught-up tick waits so too, so a burst of late ticks
            # does not outrun the controller
            due.answer_since = now
            return False
        if self._fresh() or self.controller_lost:
            self.events['missed'] += 1
            due.stale_since = None
        elif due.waiting_since is None:
            due.waiting_since = now  # simulation time stops until a fresh command
            # state k again after 2 periods, then 4, 8, ...: only if the controller kept
            # up until now (a lost packet, not a slow controller: that one would only
            # get more to answer)
            due.resend_gap = 2 * self.period_ns
            due.next_resend = (
                now + due.resend_gap if self.arrival_lag is not None and self.arrival_lag <= 1 else 1 << 62
            )
            if due.stale_since is None:
                due.stale_since = now
            self.events['lag_waits'] += 1
            return False
        elif now - due.stale_since >= timeout_ns:
            self.controller_lost = True
            due.stale_since = None
            self.events['missed'] += 1
            self.get_logger().warning(
                f'no command fresher than {self.max_lag} periods for '
                f'{self.command_timeout:g} s: the controller is lost, zero effort '
                'until fresh commands come back'
            )
        elif now - due.waiting_since >= self._wait_limit_ns():
            # lag_policy hold: simulation time stays on the wall clock, the period
            # acts on the held command (older than max_lag), counted
            self.events['missed'] += 1
            self.events['late_periods'] += 1
        else:
            if now >= due.next_resend:
                self.resend_state()
                due.resend_gap *= 2
                due.next_resend = now + due.resend_gap
            return False
        return True


class _DueTick:
    """What a due tick whose answer has not come waits for, and since when (the state of
    _run_realtime across its iterations)."""

    __slots__ = ('waiting_since', 'next_resend', 'resend_gap', 'stale_since', 'answer_since')

    def __init__(self, period):
        self.waiting_since = None  # at a due tick, waiting for a fresh enough command
        self.next_resend = 1 << 62  # while waiting: when state k is published again
        self.resend_gap = period
        self.stale_since = None  # since when no command within max_lag has come
        self.answer_since = None  # at a due tick, waiting (answer_wait) for state k's answer
