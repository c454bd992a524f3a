"""What the nodes count and report: throttled once-per-kind logging with per-kind counters
(:class:`KindLog`), the one-line summary of a window of rejections, the /diagnostics levels and
the running mean/max of a duration (:class:`Stats`).
"""

import time


class KindLog:
    """Counters per kind; the first occurrence of a kind is logged at once, later ones at most
    every ``period`` seconds as a summary ("... (N so far)")."""

    def __init__(self, logger, kinds, period=5.0):
        self.logger = logger
        self.counts = {k: 0 for k in kinds}
        self.period = period
        self._last = {}
        self._window = {}

    def hit(self, kind, detail=''):
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self._window[kind] = self._window.get(kind, 0) + 1
        self.throttled(kind, lambda: f'{detail or kind}: dropped ({self.counts[kind]} so far)')

    def throttled(self, key, text):
        """Warn ``text`` (a string or a callable making it) at once the first time for
        ``key``, then at most every ``period`` s; True if it was logged."""
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            return False
        self._last[key] = now
        self.logger.warning(text() if callable(text) else text)
        return True

    @property
    def total(self):
        return sum(self.counts.values())

    def take_window(self):
        """{kind: count} since the last call (what the diagnostics level is judged on)."""
        w, self._window = self._window, {}
        return w


def window_message(window, what):
    """'3 joint_states rejected in the last second (stamp_jump 2, implausible 1)'."""
    n = sum(window.values())
    kinds = ', '.join(f'{k} {v}' for k, v in sorted(window.items(), key=lambda kv: -kv[1]))
    return f'{n} {what} rejected in the last second ({kinds})'


OK, WARN, ERROR = 0, 1, 2


class Stats:
    """Running mean/max of a duration (seconds), reset at every report."""

    def __init__(self):
        self.n = 0
        self.sum = 0.0
        self.max = 0.0

    def add(self, v):
        self.n += 1
        self.sum += v
        if v > self.max:
            self.max = v

    def take(self):
        mean = self.sum / self.n if self.n else 0.0
        out = (self.n, mean, self.max)
        self.n, self.sum, self.max = 0, 0.0, 0.0
        return out
