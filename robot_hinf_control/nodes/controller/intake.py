"""The intake of joint_states: each wake-up takes what is queued (within a budget), judges
every state (its publisher, its form, its plausibility, its stamp) and answers only the newest
valid one; a sim restart and its revert. The rules are the controller node's docstring.
"""

import time

from ...bag import cdr
from ...control.supervisor import format_stamp

DRAIN_MAX = 64  # states taken per wake-up at most (the newest valid one is answered)
DRAIN_BUDGET_S = 0.002  # and at most this much work per wake-up


class StateIntake:
    """Part of ControllerNode: ``drain`` (the loop's per-wake-up work), ``_validate``, the
    restart and revert of a timeline, the publishers of joint_states from the graph."""

    def _validate(self, data):
        """(t_ns, x) of a well-formed, plausible state, or None (rejection counted)."""
        if len(data) > self.max_bytes:
            self.rejects.hit(
                'oversized',
                f'joint_states of {len(data)} bytes > max_state_bytes {self.max_bytes}: not decoded',
            )
            return None
        fast = self.dec_state.decode(data)
        lockstep = False
        if fast is None:
            fast = self.dec_lockstep.decode(data)
            lockstep = fast is not None
        if fast is not None:
            t_ns, pos, vel, eff = fast
            names = self.state_names
        else:
            try:
                t_ns, names, pos, vel, eff = cdr.decode_joint_state_arrays(data)
            except cdr.CdrError as exc:
                self.rejects.hit('malformed', f'malformed joint_states ({exc})')
                return None
        matcher = self.matcher
        pos, vel, kind = matcher.select(names, pos, vel, eff)
        if kind is not None:
            shown = list(names[:12]) + (['...'] if len(names) > 12 else [])
            why = f'{matcher.why}; ' if matcher.why else ''
            self.rejects.hit(kind, f'joint_states rejected: {kind} ({why}names {shown}, stamp {t_ns} ns)')
            return None
        why = self.plausible.check(pos, vel)
        if why is not None:
            self.rejects.hit('implausible', f'joint_states rejected: implausible ({why}, stamp {t_ns} ns)')
            return None
        self._state_lockstep = lockstep
        return t_ns, matcher.pack(pos, vel)

    def _restart(self, t_ns):
        """A new stamp timeline (sim restart): estimates per restart_estimates. Returns what
        restores the old timeline (the gate keeps it until the restart is final)."""
        memo = (self.thhat.copy(), self.pending, self.last_t_ns, self.period_ns, self.origin_ns)
        old = self.last_t_ns
        if self.restart_policy == 'initial':
            self.thhat[:] = self.law.thhat0
            self._count_reset()
        self._forget_timeline()
        self._event('restarts')
        self._warn(
            'restarts',
            f'joint_states stamps went from {format_stamp(old)} to {format_stamp(t_ns)}: '
            'sim restart followed, estimates '
            f"{'reset to the initial ones' if self.restart_policy == 'initial' else 'kept'} "
            f'(restart_estimates = {self.restart_policy})',
        )
        return memo

    def _revert(self, t_ns, memo):
        th, self.pending, self.last_t_ns, self.period_ns, self.origin_ns = memo
        self.thhat[:] = th
        self._ref_cache = None
        self._event('restarts_reverted')
        self._warn(
            'restarts_reverted',
            f'a state at {format_stamp(t_ns)} continues the timeline before the restart: the '
            'restart was a stray message, estimates restored',
        )

    def drain(self):
        """Take the queued states (within the budget) and answer the newest valid one.
        Returns True when the budget ran out with messages possibly left."""
        loop = self.loop
        sub = self.sub_state
        gate = self.gate
        t_end = time.perf_counter() + DRAIN_BUDGET_S
        newest = None
        resend = False
        taken = 0
        lock = self.lock
        while taken < DRAIN_MAX:
            got = loop.take_with_seq(sub)
            if got is None:
                break
            data, seq, src_ns = got
            taken += 1
            who = lock.classify(seq, time.monotonic())
            if who == 'foreign':
                self.rejects.hit(
                    'foreign_publisher',
                    'joint_states rejected: from a second '
                    f'publisher (sequence number {seq}, the locked stream is at '
                    f'{lock.last_seq}); see the ERROR naming the publishers',
                )
                self.next_graph_check = min(self.next_graph_check, time.monotonic() + 0.1)
                continue
            if who == 'handover':
                self._warn(
                    'handover',
                    'joint_states: the locked publisher was silent for '
                    f'{lock.handover_s:g} s and a new one publishes: following '
                    'it (a restarted driver or sim)',
                )
            cand = self._validate(data)
            if cand is not None and not self._state_lockstep and self.fresh.stale(src_ns, time.time_ns()):
                # a backlog (the history DDS replays after a stall of this process): skipped,
                # so the loop answers the first fresh state and re-plans from there
                self._event('stale_skipped')
                continue
            if cand is not None:
                t_ns, x = cand
                wall = time.monotonic()
                verdict = gate.classify(t_ns, wall)
                if (
                    verdict == 'old_stamp'
                    and t_ns == self.last_t_ns
                    and self.last_cmd is not None
                    and self.active
                ):
                    # the state answered last, published again: a realtime sim over a lossy
                    # link that did not get the answer (the command is re-sent, nothing stepped)
                    resend = True
                elif verdict == 'old_stamp' and newest is not None and t_ns == newest[0]:
                    pass  # a copy of the state about to be answered (a resend)
                elif verdict in ('old_stamp', 'stamp_jump'):
                    self.rejects.hit(
                        verdict,
                        f'joint_states rejected: {verdict} (stamp '
                        f'{format_stamp(t_ns)}, last accepted '
                        f'{format_stamp(gate.last_ns)}, '
                        f'{(t_ns - gate.last_ns) * 1e-9:+.6f} s)',
                    )
                else:
                    if newest is not None:
                        self._event('skipped')
                    if verdict == 'ok':
                        gate.accept(t_ns, wall)
                    elif verdict == 'restart':
                        gate.start_timeline(t_ns, wall, self._restart(t_ns))
                    else:
                        self._revert(t_ns, gate.revert(t_ns, wall))
                    newest = (t_ns, x)
            if time.perf_counter() > t_end:
                break
        if newest is not None:
            if self.active:
                self.answer(*newest)
            else:
                self.answer_inactive(*newest)
        elif resend:
            self.pub_cmd.publish(self.last_cmd)
            self._event('commands_resent')
        return taken >= DRAIN_MAX or (taken and time.perf_counter() > t_end)

    def _check_publishers(self):
        """Every publisher of joint_states, from the graph: more than one is reported at ERROR,
        naming them (the locked stream is still the only one acted on, StreamLock)."""
        try:
            infos = self.get_publishers_info_by_topic(self.sub_state.topic_name)
        except Exception:  # noqa: BLE001 - a graph query racing shutdown
            return
        pubs = tuple(
            sorted(
                f"{i.node_namespace.rstrip('/')}/{i.node_name} (gid {bytes(i.endpoint_gid[:16]).hex()})"
                for i in infos
            )
        )
        if len(pubs) > 1 and pubs != self.publishers_seen:
            self.get_logger().error(
                f'{len(pubs)} publishers on {self.sub_state.topic_name}: {", ".join(pubs)}; '
                'only the first stream is acted on, the others are rejected as foreign_publisher'
            )
        elif len(pubs) <= 1 and len(self.publishers_seen) > 1:
            self.get_logger().info(f'one publisher on {self.sub_state.topic_name} again')
        self.publishers_seen = pubs
