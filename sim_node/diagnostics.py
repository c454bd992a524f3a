"""The sim's reports: /diagnostics at 1 Hz (level and message of the last window, the
real-time factor, command latencies and lags, the counters) and the one-line summary of a run.
"""

import time

import numpy as np

from robot_hinf_control.bag import cdr
from robot_hinf_control.nodes.diagnostics import ERROR, OK, WARN, window_message

LAT_RING = 1 << 17  # latencies kept for percentiles when running unbounded
LAG_BINS = 12  # lag histogram: 0 .. 10 periods, and more
RT_WARN = 0.9  # realtime: WARN when simulation time runs slower than this x wall time
RT_WINDOW_MIN_S = 0.5  # ... over a diagnostics window at least this long
RT_LOG_EVERY_S = 10.0  # the "real time lost" log line at most this often


class SimDiagnostics:
    """Part of SimNode: ``publish_diagnostics``, ``realtime_factor`` and ``summary``."""

    def _latencies(self, n):
        """The newest min(n, recorded, LAT_RING) latencies in microseconds."""
        n = min(n, self.lat_n, LAT_RING)
        idx = (self.lat_n - n + np.arange(n)) % LAT_RING
        return self.lat[idx].astype(float) * 1e-3

    def lag_percentile(self, p, hist=None):
        h = self.lag_hist if hist is None else hist
        n = int(h.sum())
        if not n:
            return float('nan')
        c = np.cumsum(h)
        return float(np.searchsorted(c, p / 100.0 * n))

    def publish_diagnostics(self, now):
        n, mean, mx = self.step_stats.take()
        dt = now - self.rate_t0
        rate = (self.k - self.rate_k0) / dt if dt > 0 else 0.0
        self.rate_k0, self.rate_t0 = self.k, now
        rt_run = self.realtime_factor(now)
        rt_lost = self._realtime_window(now, dt, rate, rt_run)
        lat = self._latencies(2000)
        window = self.rejects.take_window()
        ev = {k: v - self._events_window[k] for k, v in self.events.items()}
        self._events_window = dict(self.events)
        level, msg = self._status_message(n, dt, rt_run, rt_lost, window, ev)
        values = {
            'mode': self.mode,
            'model': self.plant.model,
            'state_index': self.k,
            'sim_time_s': self.k * self.period_ns * 1e-9,
            'rate_hz': rate,
            'target_rate_hz': self.plant.rate_hz,
            'realtime_factor': self.rt_window,
            'realtime_factor_run': rt_run,
            'realtime_factor_min': self.rt_window_min,
            'step_compute_time_mean_us': mean * 1e6,
            'step_compute_time_max_us': mx * 1e6,
            'latency_median_us': float(np.median(lat)) if lat.size else float('nan'),
            'latency_max_us': float(lat.max()) if lat.size else float('nan'),
            'lag_p50_periods': self.lag_percentile(50),
            'lag_p99_periods': self.lag_percentile(99),
            'lag_max_periods': float(np.flatnonzero(self.lag_hist).max())
            if self.lag_hist.any()
            else float('nan'),
            'missed_periods': self.events['missed'],
            'late_ticks': self.events['late_ticks'],
            'rejected_total': self.rejects.total,
            'recorder_waits': self.recorder_waits,
            'diverged_at_s': self.diverged[0] if self.diverged else float('nan'),
        }
        for kk in (
            'lag_waits',
            'late_periods',
            'lost_periods',
            'state_resends',
            'stale_commands',
            'saturated_commands',
            'watchdog_commands',
            'stop_commands',
        ):
            values[kk] = self.events[kk]
        for kk, c in self.rejects.counts.items():
            values[f'rejected_{kk}'] = c
        self.pub_diag.publish(
            cdr.encode_diagnostic_array(
                self.get_clock().now().nanoseconds,
                [(level, self.get_fully_qualified_name(), msg, self.plant.model, values)],
            )
        )

    def _realtime_window(self, now, dt, rate, rt_run):
        """The real-time factor of the window that ends now (and its minimum); True when a
        realtime sim lost real time in it (logged at most every RT_LOG_EVERY_S)."""
        rt_lost = False
        if self.phase == 'running' and dt >= RT_WINDOW_MIN_S:
            self.rt_window = rate / self.plant.rate_hz
            if not self.rt_window >= self.rt_window_min:
                self.rt_window_min = self.rt_window
            rt_lost = not self.lockstep and self.rt_window < RT_WARN
            if rt_lost and (self._rt_logged is None or now - self._rt_logged >= RT_LOG_EVERY_S):
                self._rt_logged = now
                self.get_logger().warning(
                    f'real time lost: simulation time ran at {self.rt_window:.2f}x wall time over '
                    f'the last {dt:.1f} s ({rt_run:.2f}x over the run; WARN below {RT_WARN:g}): '
                    f"{self.events['lag_waits']} lag waits, {self.events['late_ticks']} late ticks "
                    'so far (a slow controller or a busy CPU; realtime_priority needs root or an '
                    'rtprio limit)'
                )
        return rt_lost

    def _status_message(self, n, dt, rt_run, rt_lost, window, ev):
        """The level and message of /diagnostics for the window (``ev``: its events)."""
        if self.diverged is not None:
            level, msg = (
                ERROR,
                (
                    f'plant diverged at t = {self.diverged[0]:.6g} s: '
                    f'{self.diverged[1]}; stopped (restart the sim)'
                ),
            )
        elif self.phase != 'running':
            level, msg = WARN, self.phase
        elif window:
            level, msg = WARN, 'running; ' + window_message(window, 'effort_commands')
        elif ev['lost_periods']:
            level, msg = (
                WARN,
                (
                    f"running; {ev['lost_periods']} periods with zero effort in the "
                    f'last second: no fresh command for {self.command_timeout:g} s '
                    '(is the controller running?)'
                ),
            )
        elif rt_lost:
            level, msg = (
                WARN,
                (
                    f'running; real time lost: simulation time at '
                    f'{self.rt_window:.2f}x wall time over the last {dt:.1f} s '
                    f'({rt_run:.2f}x over the run; below {RT_WARN:g}; '
                    f"{ev['lag_waits']} lag waits, {ev['late_ticks']} late ticks)"
                ),
            )
        elif ev['lag_waits']:
            level, msg = (
                WARN,
                (
                    f"running; waited {ev['lag_waits']} times in the last second for "
                    f'a command fresher than max_lag = {self.max_lag} periods '
                    '(simulation time slips: the controller is slow)'
                ),
            )
        elif ev['missed'] > 0.05 * max(n, 1):
            level, msg = (
                WARN,
                (f"running; {ev['missed']} of {n} periods missed their command in the last second"),
            )
        else:
            level, msg = OK, 'running'
        return level, msg

    def realtime_factor(self, now=None):
        """Simulated time / wall time since state 0 (nan before it)."""
        if not self.t_start:
            return float('nan')
        wall = (time.monotonic() if now is None else now) - self.t_start
        return self.k * self.period_ns * 1e-9 / wall if wall > 0 else float('nan')

    def summary(self, title='sim finished'):
        wall = time.monotonic() - self.t_start if self.t_start else 0.0
        lat = self._latencies(LAT_RING)
        sim_t = self.k * self.period_ns * 1e-9
        q = (lambda p: float(np.percentile(lat, p))) if lat.size else (lambda p: float('nan'))
        hist = ' '.join(
            f'{i}{"+" if i == LAG_BINS - 1 else ""}:{int(c)}' for i, c in enumerate(self.lag_hist) if c
        )
        e = self.events
        return (
            f'{title}: mode={self.mode} states={self.k + 1} wall={wall:.3f}s '
            f'rate={self.k / wall if wall > 0 else 0:.1f}Hz xRT={sim_t / wall if wall > 0 else 0:.2f} '
            f'latency_us median={q(50):.1f} p99={q(99):.1f} max={lat.max() if lat.size else float("nan"):.1f} '
            f'lag_periods p50={self.lag_percentile(50):.0f} p99={self.lag_percentile(99):.0f} '
            f'hist=[{hist}] '
            f"missed={e['missed']} late_ticks={e['late_ticks']} lag_waits={e['lag_waits']} "
            f"late_periods={e['late_periods']} "
            f"lost_periods={e['lost_periods']} state_resends={e['state_resends']} "
            f"recorder_waits={self.recorder_waits} "
            f"watchdog_commands={e['watchdog_commands']}"
            f"{' (ignored)' if self.lockstep else ''} stop_commands={e['stop_commands']} "
            f"stale={e['stale_commands']} "
            f"saturated={e['saturated_commands']} "
            f'rejected={self.rejects.total} ({", ".join(f"{k}={v}" for k, v in self.rejects.counts.items() if v)}) '
            f'realtime_factor={sim_t / wall if wall > 0 else float("nan"):.3f} '
            f'window_min={self.rt_window_min:.3f}'
            + (
                f' REAL TIME LOST (below {RT_WARN:g})'
                if not self.lockstep and wall > 0 and sim_t / wall < RT_WARN
                else ''
            )
        )
