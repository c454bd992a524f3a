"""The controller's /diagnostics (1 Hz): its level and message from the last window, its
counters, and on a URDF arm the learned body parameters; the event counters behind them.
"""

import numpy as np

from ...bag import cdr
from ..diagnostics import ERROR, OK, WARN, window_message

EVENT_KINDS = (
    'skipped',
    'restarts',
    'restarts_reverted',
    'saturated_commands',
    'output_non_finite',
    'estimate_rejected',
    'adaptation_frozen',
    'recaptures',
    'trajectories_accepted',
    'trajectories_retimed',
    'inactive_commands',
    'stale_skipped',
    'adaptation_guarded',
    'commands_resent',
)
SATURATION_WARN_SHARE = 0.5  # WARN above this share of saturated commands per window


class ControllerDiagnostics:
    """Part of ControllerNode: the event counters (``_event``, ``_warn``) and ``status``."""

    def _event(self, kind, n=1):
        self.events[kind] += n

    def _warn(self, kind, text):
        """Log ``text`` at once the first time, then at most every 5 s per kind."""
        n = self.events.get(kind, 0)
        self.event_log.throttled(kind, text + (f' ({n} so far)' if n > 1 else ''))

    def status(self, now):
        """(level, message, values) of /diagnostics over the window since the last call."""
        if self.law is None:
            return self._status_unconfigured()
        n, mean, mx = self.compute.take()
        dt = now - self.rate_t0
        rate = self.rate_steps / dt if dt > 0 else 0.0
        self.rate_steps, self.rate_t0 = 0, now
        age = (now - self.last_valid_wall) if self.last_valid_wall is not None else float('nan')
        window = self.rejects.take_window()
        ev_window = {k: v - self._events_window[k] for k, v in self.events.items()}
        self._events_window = dict(self.events)
        level, msg = self._status_message(window, ev_window, age)
        sat_share = ev_window['saturated_commands'] / n if n else 0.0  # n: steps this window
        if sat_share > SATURATION_WARN_SHARE and n >= 10:
            # saturation breaks (I1) while it acts; most of the time saturated is a gain
            # problem, not a disturbance: say so instead of only counting
            text = (
                f'{100 * sat_share:.0f} % of the commands saturated at effort_limit in the '
                'last window: the gains may be too high for this arm and rate '
                '(docs/control-law.md §7.4)'
            )
            self._warn('saturated_commands', text)
            if level == OK:
                level, msg = WARN, 'running; ' + text
        if ev_window['restarts']:
            msg += f"; sim restart followed (estimates: {self.restart_policy})"
        values = {
            'law': self.law.name,
            'model': self.law.model,
            'steps': self.steps,
            'rate_hz': rate,
            'compute_time_mean_us': mean * 1e6,
            'compute_time_max_us': mx * 1e6,
            'state_age_s': age,
            'rejected_total': self.rejects.total,
        }
        self._status_counters(values, n, ev_window['skipped'], sat_share)
        return level, msg, values

    def _status_unconfigured(self):
        values = {'lifecycle_state': self.lifecycle_label(), 'trajectories_rejected': self.traj_rejects.total}
        for k, c in self.traj_rejects.counts.items():
            values[f'trajectory_rejected_{k}'] = c
        return (
            WARN,
            f'{self.lifecycle_label()}: not configured'
            + (f' ({self._configure_error})' if getattr(self, '_configure_error', '') else ''),
            values,
        )

    def _status_message(self, window, ev_window, age):
        """The level and message of a configured controller (before saturation and restarts)."""
        if self.timed_out:
            level, msg = (
                ERROR,
                (f'no valid joint_states for {age:.3g} s (timeout {self.state_timeout} s): zero effort'),
            )
            if window:
                msg += '; ' + window_message(window, 'joint_states')
        elif self.last_valid_wall is None:
            level, msg = WARN, 'waiting for joint_states'
            if window:
                msg += '; ' + window_message(window, 'joint_states')
        elif window:
            level, msg = WARN, 'running; ' + window_message(window, 'joint_states')
        elif ev_window['output_non_finite'] or ev_window['estimate_rejected']:
            level, msg = (
                WARN,
                (
                    'running; non-finite law output or estimate update in the last '
                    'second: zero effort / estimates held (check the gains)'
                ),
            )
        else:
            level, msg = OK, 'running'
        if not self.active:
            msg = msg.replace('running', f'inactive ({self.values["stop_behavior.deactivate"]} effort)', 1)
        if len(self.publishers_seen) > 1:
            level = ERROR
            msg += (
                f'; {len(self.publishers_seen)} publishers on joint_states '
                f'({", ".join(self.publishers_seen)}): the first stream is followed'
            )
        return level, msg

    def _status_counters(self, values, answered, skipped, sat_share):
        """The counters of /diagnostics after the timing ones, in their order."""
        for k, c in self.rejects.counts.items():
            values[f'rejected_{k}'] = c
        values['skipped_states'] = self.events['skipped']
        values['skipped_share'] = skipped / (answered + skipped) if answered + skipped else 0.0
        for k in EVENT_KINDS[1:]:
            values[k] = self.events[k]
        values['saturated_share'] = sat_share
        values['estimate_norm'] = float(np.linalg.norm(self.thhat)) if self.thhat.size else 0.0
        values['zero_commands_sent'] = self.zero_sent
        values['last_stamp_ns'] = self.last_t_ns if self.last_t_ns is not None else -1
        values['ignored_joints'] = ', '.join(self.matcher.ignored)
        values.update(self._learned_model())
        values['lifecycle_state'] = self.lifecycle_label()
        values['joint_states_publishers'] = len(self.publishers_seen)
        values['publisher_handovers'] = self.lock.handovers
        values['stop_commands_sent'] = self.stop_commands
        values['trajectories_rejected'] = self.traj_rejects.total
        for k, c in self.traj_rejects.counts.items():
            values[f'trajectory_rejected_{k}'] = c

    def _learned_model(self):
        """URDF arms: the estimated body parameters as a user reads them (control-law.md §7.6):
        per body mass, centre of mass, smallest pseudo-inertia eigenvalue and whether it is
        physically consistent; and the bodies that are not."""
        law = self.law
        if not getattr(law, 'urdf', False) or not law.n_estimates:
            return {}
        from ...control import geometry as G

        nb = len(law.robot.bodies)
        th = G.bodies(self.thhat, nb)
        ok = G.consistent(th)
        lam = G.min_eigenvalues(th)
        out = {'inconsistent_bodies': ', '.join(b for b, k in zip(law.robot.bodies, ok) if not k)}
        for b, row, k, lm in zip(law.robot.bodies, th, ok, lam):
            m = row[0]
            c = row[1:4] / m if m > 0 else np.full(3, np.nan)
            out[f'learned_{b}'] = (
                f'm {m:.4g} kg, c ({c[0]:.4g}, {c[1]:.4g}, {c[2]:.4g}) m, '
                f'J_min {lm:.3g}, ' + ('consistent' if k else 'INCONSISTENT')
            )
        return out

    def publish_diagnostics(self, now):
        level, msg, values = self.status(now)
        self.pub_diag.publish(
            cdr.encode_diagnostic_array(
                self.get_clock().now().nanoseconds,
                [
                    (
                        level,
                        self.get_fully_qualified_name(),
                        msg,
                        self.law.model if self.law is not None else '',
                        values,
                    )
                ],
            )
        )
