"""Lockstep mode: publish state k, wait (without timeout) for its command, integrate one
period, publish state k + 1; never more than RECORDER_WINDOW states ahead of a recorder's
progress, so a stalled recorder stalls the run instead of losing samples.
"""

import time

from robot_hinf_control.bag import cdr
from robot_hinf_control.nodes import process

RECORDER_WINDOW = 500  # lockstep: states the sim may run ahead of a recorder's progress
# (half the keep-last depth: the recorder's queues never overflow)


class Lockstep:
    """Part of SimNode: ``_run_lockstep`` and the recorder's flow control."""

    def _take_progress(self):
        while True:
            data = self.progress_loop.take(self.sub_progress)
            if data is None:
                return
            try:
                t = cdr.decode_clock(data)
            except cdr.CdrError:
                continue
            if t > self.progress_ns:
                self.progress_ns = t

    def _wait_for_recorder(self, executor, k, timeout=None):
        """Lockstep: block until a recorder (if one publishes its progress) has taken state
        k - RECORDER_WINDOW on every topic: a stalled recorder (SIGSTOP, a busy machine) then
        stalls the run instead of losing samples. False if ``timeout`` s passed."""
        self._take_progress()
        need = (k - RECORDER_WINDOW) * self.period_ns if timeout is None else k * self.period_ns
        if self.progress_ns >= need or self.sub_progress.get_publisher_count() == 0:
            return True
        self.recorder_waits += 1
        t0 = time.monotonic()
        last_log = t0 - 4.0  # the first line after 1 s of waiting, then every 5 s
        while process.ok(self) and self.progress_ns < need:
            if self.sub_progress.get_publisher_count() == 0:
                return True  # the recorder went away: nothing to wait for
            now = time.monotonic()
            if timeout is not None and now - t0 > timeout:
                return False
            if now - last_log > 5.0:
                last_log = now
                self.get_logger().warning(
                    f'lockstep: waiting for the recorder (it has state '
                    f'{self.progress_ns * 1e-9:.4g} s, the sim is at {k * self.period_ns * 1e-9:.4g} s)'
                )
            self.progress_loop.wait(20_000_000)
            self._take_progress()
            self._slow(executor, now)
        return True

    def _run_lockstep(self, executor):
        loop = self.loop
        self._next_diag = time.monotonic() + 1.0
        last_warn = time.monotonic()
        while process.ok(self):
            if loop.wait(20_000_000) and self.take_commands():
                if self._finished():
                    return
                if not self.step():
                    return
                self.k += 1
                self._wait_for_recorder(executor, self.k)
                self.publish_state()
                last_warn = time.monotonic()
            else:
                now = time.monotonic()
                if now - last_warn > 5.0:
                    last_warn = now
                    self.get_logger().warning(f'lockstep: still waiting for the command of state {self.k}')
            now = time.monotonic()
            if now >= self._next_diag:
                self.publish_diagnostics(now)
                self._next_diag = now + 1.0
            loop.service(executor)
