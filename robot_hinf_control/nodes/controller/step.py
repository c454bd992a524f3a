"""The control step of an answered state (docs/architecture.md, "Sampled-data step"): the
pending estimate update, the reference (planned at the first state, re-planned at a
recapture, evaluated in chunks on the stamp grid), the law, the command's limits, the
published outputs.
"""

import time

import numpy as np

from ...control.actuation import cap_rate, limit_command
from ...control.supervisor import finite_within
from ...motion import planner as motion

REF_CHUNK = 200
ESTIMATE_LIMIT = 1e8  # |thhat| beyond this is numerically absurd for any arm


class ControlStep:
    """Part of ControllerNode: ``answer`` (one step per answered state) and the reference it
    tracks."""

    def answer(self, t_ns, x):
        t0 = time.perf_counter()
        law = self.law
        th = self.thhat
        gap = None
        if self.pending is not None:
            gap = t_ns - self.last_t_ns
            dt = min(gap * 1e-9, self.max_jump_s)
            th_new = th + dt * self.pending
            law.post_step(th_new)
            if finite_within(th_new, ESTIMATE_LIMIT):
                th[:] = th_new
            else:
                self._event('estimate_rejected')
                self._warn(
                    'estimate_rejected',
                    'estimate update not applied: it would leave the estimates non-finite or beyond 1e8',
                )
            if self.period_ns is None or gap < self.period_ns:
                self.period_ns = gap
        elif self.last_t_ns is not None:
            gap = t_ns - self.last_t_ns
        if self.origin_ns is None:
            self.origin_ns = t_ns
        t_ref_ns = t_ns - self.origin_ns
        nj = self.n_joints  # x starts with (q, q') of the link joints in every model
        if self.need_start:
            self._start_reference(t_ref_ns, x[:nj], x[nj : 2 * nj])
        elif self.recapture_gap_ns and gap is not None and gap > self.recapture_gap_ns:
            self._recapture(t_ref_ns, x[:nj], gap, v=x[nj : 2 * nj])
        ref = self._reference(t_ref_ns)
        recap = law.params['recapture_error']
        if recap > 0.0 and np.any(np.abs(x[:nj] - ref[0]) > recap):
            # the arm is far from its reference (it fell, was pushed, could not follow): track
            # a transfer from where it is, as offline (simulate.py) at the same sample
            # (from rest: the controller was there and the arm could not follow; the
            # transfer from the measured velocity is for an arm the controller lost, below)
            self._recapture(t_ref_ns, x[:nj], None, force=True)
            ref = self._reference(t_ref_ns)
        u, rate = law.evaluate(x, ref, th)
        if not (finite_within(u, np.inf) and finite_within(rate, np.inf)):
            self._event('output_non_finite')
            self._warn(
                'output_non_finite',
                f'law output not finite (u = {u.tolist()}): zero effort, no adaptation this step',
            )
            u = np.zeros(nj)
            rate = np.zeros_like(rate)
        if t_ref_ns < self.guard_until_ns and rate.size:
            # a recapture's brake and transfer: the update's speed limited (recapture_adaptation)
            rate = np.array(rate, dtype=float)
            if cap_rate(rate, motion.guard_rate(law)):
                self._event('adaptation_guarded')
        max_delta = self.rate_limit * gap * 1e-9 if self.rate_limit > 0 and gap else 0.0
        changed = limit_command(u, law.effort_limit, self.u_prev, max_delta)
        if changed:
            self._event('saturated_commands')
            if self.anti_windup == 1 and rate.size:
                # §1.6: the applied torque is not the law's, so its update is not integrated
                rate = np.zeros_like(rate)
                self._event('adaptation_frozen')
        if self.rate_limit > 0:
            self.u_prev = u.copy()
        self.last_cmd = self.enc_cmd.encode(t_ns, u)
        self.pub_cmd.publish(self.last_cmd)
        self.pub_err.publish(self.enc_err.encode(t_ns, x[0:nj] - ref[0], x[nj : 2 * nj] - ref[1]))
        self.pub_ref.publish(self.enc_ref.encode(t_ns, ref[0], ref[1], ref[2]))
        if self.enc_est is not None and self.steps % self.decimation == 0:
            self.pub_est.publish(self.enc_est.encode(t_ns, th))
        self.pending = rate
        self._prefetch_reference(t_ref_ns)
        self.last_t_ns = t_ns
        self.last_x = x
        self.peer_lockstep = self._state_lockstep
        self.steps += 1
        self.rate_steps += 1
        self.last_valid_wall = time.monotonic()
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info('joint_states resumed')
        self.compute.add(time.perf_counter() - t0)

    def _start_reference(self, t_ref_ns, q, v):
        """Activation (or a new timeline): the reference starts where the arm is (§0.4, R2),
        braking it first if it moves (R3: it fell before the first state was answered)."""
        self.need_start = False
        self.ref_obj, T = motion.initial_reference(self.law, t_ref_ns * 1e-9, q, v)
        self.guard_until_ns = -1  # a first plan adapts freely (motion.guard_until_ns)
        if motion.moving(v):
            self.get_logger().warn(
                f'the arm moves at the first state ({np.round(v, 4).tolist()} rad/s): '
                f'braked, then transferred ({T:.3f} s)'
            )
        self._ref_cache = None
        self.u_prev = np.zeros(0)
        src = self.law.params['reference.source']
        if T > 0.0:
            off = np.abs(q - self.law.trajectory.eval_many(np.array([t_ref_ns * 1e-9]))[0][0])
            self.get_logger().info(
                f'started {off.max():.4g} rad off the profile ({self.law.joint_names[int(off.argmax())]}): '
                f'transfer of {T:.3f} s from the measured position onto it'
            )
        elif src != 'profile':
            self.get_logger().info(
                f'holding the measured position {np.round(q, 5).tolist()} (reference.source = {src})'
            )

    def _recapture(self, t_ref_ns, q, gap, force=False, v=None):
        """After a gap in the answered states, or with the arm beyond recapture_error from its
        reference: re-plan from where the arm is, and how fast it moves (§0.4)."""
        T = motion.recapture(self.law, self.ref_obj, t_ref_ns * 1e-9, q, force=force, v=v)
        self._ref_cache = None
        self.guard_until_ns = motion.guard_until_ns(self.law, t_ref_ns, T)
        self._event('recaptures')
        why = (
            f'no state answered for {gap * 1e-9:.3f} s'
            if gap is not None
            else f"link error beyond recapture_error {self.law.params['recapture_error']} rad"
        )
        self._warn(
            'recaptures', f'{why}: reference re-planned from the measured position (transfer {T:.3f} s)'
        )

    def _reference(self, t_ns):
        """ref(t_k), evaluated REF_CHUNK samples ahead on the stamp grid (one numpy call per
        chunk instead of one per step; t = t_ns * 1e-9 exactly as offline)."""
        ro = self.ref_obj
        c = self._ref_cache
        if c is not None and c[0] == ro.version:
            i, r = divmod(t_ns - c[1], c[2])
            if r == 0 and 0 <= i < c[3].shape[0]:
                return c[3][i]
        step = self.period_ns
        if not step or step <= 0:
            return ro.evaluate(t_ns * 1e-9)
        return self._fill_reference(t_ns, step)[0]

    def _fill_reference(self, t_ns, step):
        ts = t_ns + np.arange(REF_CHUNK, dtype=np.int64) * step
        ro = self.ref_obj
        refs = ro.eval_many(ts * 1e-9)
        self._ref_cache = (ro.version, t_ns, step, refs)
        return refs

    def _prefetch_reference(self, t_ns):
        """After the step's messages are out: the next chunk before this one runs out."""
        c = self._ref_cache
        if c is not None and c[0] == self.ref_obj.version and (t_ns - c[1]) // c[2] >= REF_CHUNK - 1:
            self._fill_reference(t_ns + c[2], c[2])
