"""The recorder's progress, what a lockstep sim may not run ahead of (flow control): the
newest state stamp taken on every progress topic, published on ``recorder/progress``.
"""

from __future__ import annotations

import struct

from ...bag import cdr
from .subscriptions import RecordedTopic

# topics whose newest stamp makes the recorder's progress (what a lockstep sim may not run
# ahead of): every one of them carries the stamp of a state, once per answered state
PROGRESS_TOPICS = (
    'joint_states',
    'disturbance',
    'effort_commands',
    'controller/reference',
    'controller/tracking_error',
)
PROGRESS_PERIOD_S = 0.005  # publish recorder/progress at most this often (when it advanced)
PROGRESS_REPEAT_S = 0.2  # ... and at least this often (a sim that subscribed later, e.g. a
#                            lockstep sim restarted under this recorder, gets the value too)
_STAMP = struct.Struct('<iI')


class Progress:
    """Part of Recorder: the stamp a message carries, the progress, its publication."""

    def _stamp(self, s: RecordedTopic, data):
        """The state stamp a progress-topic message carries (header, or a command's label)."""
        try:
            if s.is_cmd:
                _, ans = cdr.decode_command(data)
                return ans if ans is not None and ans >= 0 else None
            if len(data) >= 12 and data[1] == 1:
                sec, nsec = _STAMP.unpack_from(data, 4)
                return sec * 1_000_000_000 + nsec
        except (cdr.CdrError, struct.error):
            return None
        return None

    def progress_ns(self):
        """min over the progress topics seen so far of the newest stamp taken (None: none)."""
        vals = [s.newest_ns for s in self.subs if s.progress and s.newest_ns is not None]
        return min(vals) if vals else None

    def _maybe_progress(self, now):
        if self.pub_progress is None:
            return
        p = self.progress_ns()
        if (
            p is None
            or now < self._next_progress
            or (p == self._progress_sent and now < self._repeat_progress)
        ):
            return
        self._progress_sent = p
        self._next_progress = now + PROGRESS_PERIOD_S
        self._repeat_progress = now + PROGRESS_REPEAT_S
        self.pub_progress.publish(cdr.encode_clock(p))
