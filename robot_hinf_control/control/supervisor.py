"""Which joint_states a controller may act on: plausibility and the stamp timeline.

The controller node answers the newest valid state (docs/interfaces.md, "Realtime loop and
failure handling"); this module decides what *valid* means beyond the message's form, with no
rclpy, so that every rule is testable alone:

* :class:`Plausibility`: a state whose positions or velocities lie beyond the configured
  bounds is ``implausible`` (a finite but absurd q = 1e6 rad must not reach the law, whose
  regressor would command 4e7 N m and move the estimates by as much).
* :class:`StampGate`: the stamp of a state against the timeline of the states accepted so far.

  - ``ok``: newer than the last accepted state by at most ``max_jump`` plus twice the
    wall-clock time since it was accepted. The allowance grows with wall time because a
    controller that stalled for 100 ms and skipped the states in between legitimately meets a
    state 100 ms ahead; the factor 2 admits a sim running up to twice as fast as the wall
    clock. A far-future stamp (sec = 2^31 - 1, or +1e6 s) is ``stamp_jump``: rejected, so it
    can neither integrate the estimates over 1e9 s nor make every later real state look old.
    A robot's driver stamps its states with its own wall clock, and delivery adds jitter: a
    state that was delivered late, followed by one on time, looks like a jump against the
    wall time between the two deliveries. So a state is also ``ok`` when its stamp is at most
    ``max_jump`` ahead of the *lead* clock relation: the largest stamp-minus-arrival offset
    of the accepted states (the least-delayed delivery). Delays only lower a state's offset,
    so jitter never trips it, while a far-future stamp still does.
  - ``old_stamp``: not newer than the last accepted one (a duplicate, a late copy).
  - ``restart``: a stamp that went back to the start of a timeline (at most ``max_jump``
    after 0: a restarted sim publishes t = 0 first) or a run of ``rebase_after`` rejected
    states that are consistent among themselves (a peer that switched clocks). The caller
    starts a new timeline at once, so a lockstep sim, which waits for the answer to its state
    0, is answered; the old timeline is kept *provisionally*.
  - ``revert``: while provisional, a state that continues the old timeline. The "restart" was
    one stray message (e.g. a probe publishing stamp 0): the caller restores what it saved
    (its estimates), so one forged stamp can move them by no more than one answered step.
    After ``confirm_after`` accepted states of the new timeline the restart is final.

Times are integer nanoseconds (stamps) and float seconds (wall clock, ``time.monotonic()``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._types import FloatArray
from ..jit import kernel


@kernel
def finite_within(a: FloatArray, limit: float) -> bool:
    """Every entry of ``a`` finite and of magnitude <= limit (the 1 kHz loops' checks)."""
    for i in range(a.size):
        v = a[i]
        if not np.isfinite(v) or abs(v) > limit:
            return False
    return True


class Plausibility:
    """|position| <= position_bound and |velocity| <= velocity_bound for every joint
    (a bound of 0 disables that check)."""

    def __init__(self, position_bound: float, velocity_bound: float):
        self.position_bound = float(position_bound)
        self.velocity_bound = float(velocity_bound)

    def check(self, position: FloatArray, velocity: FloatArray) -> str | None:
        """None if plausible, else a short reason naming the worst joint value."""
        if finite_within(position, self.position_bound or np.inf) and finite_within(
            velocity, self.velocity_bound or np.inf
        ):
            return None
        if self.position_bound > 0:
            a = np.abs(position)
            if a.size and a.max() > self.position_bound:
                return f'|position| = {a.max():.6g} rad > position_bound {self.position_bound:g}'
        if self.velocity_bound > 0:
            a = np.abs(velocity)
            if a.size and a.max() > self.velocity_bound:
                return f'|velocity| = {a.max():.6g} rad/s > velocity_bound {self.velocity_bound:g}'
        return None


def format_stamp(t_ns: int | None) -> str:
    """A stamp [ns] as a log shows it: seconds with every nanosecond (1797895680.123456789 s),
    so that two wall-clock stamps 5 ms apart do not print alike."""
    if t_ns is None:
        return 'none'
    t_ns = int(t_ns)
    sign = '-' if t_ns < 0 else ''
    sec, ns = divmod(abs(t_ns), 1_000_000_000)
    return f'{sign}{sec}.{ns:09d} s'


class StampGate:
    """The stamp timeline of the accepted states (see the module docstring).

    ``classify(t_ns, wall)`` returns 'ok', 'old_stamp', 'stamp_jump', 'restart' or 'revert'
    and changes nothing but the rebase candidate; the caller then calls ``accept(t_ns, wall)``
    for an 'ok' state, ``start_timeline(t_ns, wall, memo)`` for a 'restart' (``memo``: what
    the caller needs to restore the old timeline, e.g. its estimates; kept while the restart is
    provisional and dropped when it is final), or ``revert(t_ns, wall)``, which returns that
    memo. ``provisional`` tells whether a restart can still be reverted.
    """

    def __init__(
        self,
        max_jump_s: float,
        rebase_after: int = 20,
        confirm_after: int = 50,
        wall_factor: float = 2.0,
        restart_holdoff_s: float = 1.0,
    ):
        self.max_jump_ns = int(round(float(max_jump_s) * 1e9))
        self.rebase_after = int(rebase_after)
        self.confirm_after = int(confirm_after)
        self.wall_factor = float(wall_factor)
        # a flood of stamp-0 states must not restart the timeline again and again: after a
        # restart, restart-looking states are old for this long (a real sim restart takes
        # longer than that: a process starts)
        self.restart_holdoff_s = float(restart_holdoff_s)
        self._last_restart_wall: float | None = None
        self.reset()

    def reset(self) -> None:
        self.last_ns: int | None = None
        self.last_wall: float | None = None
        self.lead_ns: int | None = None  # max of stamp - arrival over the accepted states
        # (last_ns, last_wall, memo, lead_ns) of the provisional old timeline
        self._saved: tuple[int, float, Any, int | None] | None = None
        self._confirm_left = 0
        self._cand: tuple[int, float, int] | None = None  # (t_ns, wall, count) of consistent rejected stamps

    @property
    def provisional(self) -> bool:
        return self._saved is not None

    def _follows(self, last_ns: int, last_wall: float, t_ns: int, wall: float) -> bool:
        gap = t_ns - last_ns
        allowance = self.max_jump_ns + self.wall_factor * max(wall - last_wall, 0.0) * 1e9
        return 0 < gap <= allowance

    def _within_lead(self, lead_ns: int | None, last_ns: int, t_ns: int, wall: float) -> bool:
        return lead_ns is not None and t_ns > last_ns and t_ns - int(wall * 1e9) <= lead_ns + self.max_jump_ns

    def _lead(self, t_ns: int, wall: float) -> None:
        off = int(t_ns) - int(wall * 1e9)
        self.lead_ns = off if self.lead_ns is None else max(self.lead_ns, off)

    def classify(self, t_ns: int, wall: float) -> str:
        if self.last_ns is None:
            return 'ok'
        if self._saved is not None and (
            self._follows(self._saved[0], self._saved[1], t_ns, wall)
            or self._within_lead(self._saved[3], self._saved[0], t_ns, wall)
        ):
            return 'revert'
        last_wall = self.last_wall
        assert last_wall is not None  # accepted and set with last_ns
        if self._follows(self.last_ns, last_wall, t_ns, wall) or self._within_lead(
            self.lead_ns, self.last_ns, t_ns, wall
        ):
            return 'ok'
        if t_ns < self.last_ns and 0 <= t_ns <= self.max_jump_ns:
            if (
                self._last_restart_wall is not None
                and wall - self._last_restart_wall < self.restart_holdoff_s
            ):
                return 'old_stamp'
            return 'restart'
        kind = 'stamp_jump' if t_ns > self.last_ns else 'old_stamp'
        c = self._cand
        if c is not None and self._follows(c[0], c[1], t_ns, wall):
            self._cand = (t_ns, wall, c[2] + 1)
            if c[2] + 1 >= self.rebase_after:
                return 'restart'
        else:
            self._cand = (t_ns, wall, 1)
        return kind

    def accept(self, t_ns: int, wall: float) -> None:
        self.last_ns, self.last_wall = int(t_ns), float(wall)
        self._lead(t_ns, wall)
        self._cand = None
        if self._saved is not None:
            self._confirm_left -= 1
            if self._confirm_left <= 0:
                self._saved = None

    def start_timeline(self, t_ns: int, wall: float, memo: Any = None) -> None:
        """A restart: the state t_ns opens a new timeline; the old one (and ``memo``) stays
        provisional. A second restart while provisional keeps the first old timeline."""
        self._last_restart_wall = float(wall)
        if self.last_ns is not None and self.last_wall is not None and self._saved is None:
            self._saved = (self.last_ns, self.last_wall, memo, self.lead_ns)
        self._confirm_left = self.confirm_after
        self.last_ns, self.last_wall = int(t_ns), float(wall)
        self.lead_ns = None
        self._lead(t_ns, wall)
        self._cand = None

    def revert(self, t_ns: int, wall: float) -> Any:
        """Back to the provisional old timeline, which t_ns continues; returns its memo."""
        memo = self._saved[2] if self._saved is not None else None
        self.lead_ns = self._saved[3] if self._saved is not None else None
        self._saved = None
        self._confirm_left = 0
        self.last_ns, self.last_wall = int(t_ns), float(wall)
        self._lead(t_ns, wall)
        self._cand = None
        return memo


class StreamLock:
    """One sensor: the publisher whose ``joint_states`` the controller acts on.

    rclpy (Jazzy) hands a taken message's *publication sequence number* with it, not its
    publisher's GID, so a publisher is told apart by its stream of sequence numbers: every
    DataWriter numbers its samples 1, 2, 3, ..., so a sample with number s continues the
    locked stream iff last < s <= last + ``max_gap`` (lost samples leave gaps, and a keep-last
    queue drops up to its depth between two takes under a flood: the node allows ten depths).
    The first sample locks; samples of any other stream
    are ``foreign`` (a second publisher, stamped ahead or not, can neither displace the locked
    stream nor make its states look old). A legitimate hand-over (a driver or sim restarted: a
    new writer, numbering from 1 again) is a new stream after the locked one has been silent
    for ``handover_s`` of wall time: its first sample is accepted and locks.

    ``classify(seq, wall)`` returns 'locked', 'handover' (lock moved to this stream) or
    'foreign'; a sample without a sequence number (an rmw that gives none) is 'locked'.
    What it cannot tell: a second writer whose numbers happen to lie just above the locked
    one's (both started at the same moment); the graph check of the node (publishers of the
    topic, by name) reports any second publisher at ERROR anyway.
    """

    def __init__(self, max_gap: int = 1000, handover_s: float = 0.5):
        self.max_gap = int(max_gap)
        self.handover_s = float(handover_s)
        self.reset()

    def reset(self) -> None:
        self.last_seq: int | None = None
        self.last_wall: float | None = None
        self.foreign = 0
        self.handovers = 0

    def classify(self, seq: int | None, wall: float) -> str:
        if seq is None or seq <= 0:
            return 'locked'
        seq = int(seq)
        if self.last_seq is None:
            self.last_seq, self.last_wall = seq, float(wall)
            return 'locked'
        if self.last_seq < seq <= self.last_seq + self.max_gap:
            self.last_seq, self.last_wall = seq, float(wall)
            return 'locked'
        if self.last_wall is not None and wall - self.last_wall >= self.handover_s:
            self.last_seq, self.last_wall = seq, float(wall)
            self.handovers += 1
            return 'handover'
        self.foreign += 1
        return 'foreign'


class Freshness:
    """Whether a taken state is fresh or part of a backlog (a replayed history).

    After a stall of the controller process (SIGSTOP, a long GC, a starved CPU) DDS delivers
    the writer's kept history: up to a second of old states, which the newest-wins drain
    would answer batch by batch, re-planning from where the arm *was*. A sample's age is its
    arrival (wall clock) minus its source timestamp (the writer's clock); clocks of two hosts
    differ, so the age is taken relative to the smallest age seen (the best delivery): a state
    more than ``max_age_s`` older than that is ``stale`` and skipped (counted, never
    answered). A lockstep sim never has a backlog and is never judged (its states are
    published after the answer, fresh by construction). ``max_age_s`` <= 0 disables it.
    """

    def __init__(self, max_age_s: float):
        self.max_age_ns = int(round(float(max_age_s) * 1e9))
        self.best_ns: int | None = None

    def stale(self, source_ns: int, now_ns: int) -> bool:
        if self.max_age_ns <= 0 or not source_ns:
            return False
        age = int(now_ns) - int(source_ns)
        if self.best_ns is None or age < self.best_ns:
            self.best_ns = age
            return False
        return age - self.best_ns > self.max_age_ns
