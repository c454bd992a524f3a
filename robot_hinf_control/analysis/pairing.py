"""Joining the stamped topics to the states: exact-stamp alignment, and which state each
``effort_commands`` message answered, by its layout label (:func:`_pair_by_stamp`) or, without
one, in order anchored on bit-equal applied efforts (:func:`_pair_commands`).
"""

from __future__ import annotations


import numpy as np

from .._types import ArrayLike, FloatArray, IntArray


def align(
    master_ns: IntArray, stamps_ns: ArrayLike, values: ArrayLike, hold: bool = False
) -> tuple[FloatArray, int]:
    """Rows of ``values`` at the master stamps: exact stamp matches (``hold``: the latest at or
    before), NaN elsewhere. Duplicate stamps: the last one recorded wins."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    values = np.asarray(values, dtype=float)
    out = np.full((master_ns.size,) + values.shape[1:], np.nan)
    if stamps_ns.size == 0:
        return out, 0
    order = np.argsort(stamps_ns, kind='stable')
    s = stamps_ns[order]
    idx = np.searchsorted(s, master_ns, side='right') - 1
    valid = idx >= 0
    ic = np.clip(idx, 0, None)
    sel = valid if hold else valid & (s[ic] == master_ns)
    out[sel] = values[order][ic[sel]]
    return out, int(np.count_nonzero(~sel))


def _pair_commands(cmd, applied):
    """Pair the unstamped commands with the states: command i answers one state k_i, in order
    (interfaces.md: exactly one command per state).

    1. Anchors: commands whose torques equal, bit for bit, the torques applied over the
       next period (joint_states effort at k + 1 is u_k, docs/architecture.md), kept while k
       increases.
    2. The commands between two anchors take the states after the first anchor in order;
       before the first anchor and after the last one, in order from it.
    Without usable efforts (no effort field, saturation everywhere) every command is paired
    in order from the first state. A recorder that lost commands therefore does not shift the
    rest. Returns (u (n_states, nu) with NaN where a state has no command, note); nu =
    applied.shape[1], the actuated joints (2, or n of a URDF arm)."""
    n_s, n_c = applied.shape[0], cmd.shape[0]
    nu = applied.shape[1]
    c2 = np.ascontiguousarray(cmd[:, :nu], dtype=np.float64)
    u = np.full((n_s, nu), np.nan)
    anchors_i = np.zeros(0, dtype=np.int64)
    anchors_k = np.zeros(0, dtype=np.int64)
    if n_s > 1 and n_c and np.any(np.isfinite(applied[1:])):
        row = f'V{8 * nu}'  # one row of nu float64 as one comparable item
        av = np.ascontiguousarray(applied[1:, :nu], dtype=np.float64).view(row).ravel()
        cv = c2.view(row).ravel()
        order = np.argsort(av, kind='stable')
        sa = av[order]
        pos = np.clip(np.searchsorted(sa, cv), 0, sa.size - 1)
        cand = np.where(sa[pos] == cv, order[pos], -1).astype(np.int64)
        prev_max = np.concatenate([[-1], np.maximum.accumulate(cand)[:-1]])
        ok = (cand >= 0) & (cand > prev_max)
        anchors_i, anchors_k = np.flatnonzero(ok), cand[ok]
    idx = np.arange(n_c, dtype=np.int64)
    if anchors_i.size:
        d = _robust_offsets(anchors_k - anchors_i)
        a = np.clip(np.searchsorted(anchors_i, idx, side='right') - 1, 0, None)
        k = idx + d[a]
        valid = (k >= 0) & (k < n_s)
        # a state recorded twice over (offset steps down: states lost): first command wins
        first = np.ones(n_c, dtype=bool)
        first[1:] = k[1:] > np.maximum.accumulate(k)[:-1]
        valid &= first
        offsets = np.unique(d)
    else:
        k = idx
        valid = k < n_s
        offsets = np.zeros(0, dtype=np.int64)
    u[k[valid]] = c2[valid]
    note = ''
    paired = int(np.count_nonzero(valid))
    if offsets.size == 1 and offsets[0] != 0:
        note = (
            f'effort_commands paired with a shift of {int(offsets[0]):+d} states (the applied '
            'efforts in joint_states match it; recorder started late?)'
        )
    elif offsets.size > 1:
        note = (
            f'{n_c} effort_commands for {n_s} joint_states, paired by the applied efforts: '
            f'{n_c - paired} commands without a recorded state, {n_s - paired} states '
            'without a recorded command (messages lost by the recorder?)'
        )
    elif n_c != n_s and not anchors_i.size:
        note = f'{n_c} effort_commands for {n_s} joint_states: paired in order from the first'
    return u, note


def _robust_offsets(d, width=501):
    """State-minus-command index offsets of the anchors made piecewise constant.

    A command the sim applied late (realtime mode: it arrived after the next tick) matches a
    later state, so lateness only *adds* to the true offset, for a while; losses by the
    recorder *step* it for good (lost commands or unanswered states: up, lost states: down).
    A grey opening (min then max filter over ``width`` anchors) removes the positive bumps
    narrower than ``width`` and keeps the steps."""
    from scipy.ndimage import grey_opening

    d = np.asarray(d, dtype=np.int64)
    if d.size < 3:
        return d.copy()
    w = min(width, d.size - (1 - d.size % 2))  # odd, <= size
    return grey_opening(d, size=w, mode='nearest')


def _pair_by_stamp(cmd, answered_ns, t_ns, nu=2):
    """Exact pairing of stamped commands (bag.cdr.CommandEncoder): command i answers the state
    stamped answered_ns[i]; -1 answers no state (the controller's lost-state commands), -2 is a
    stop command (deactivate, shutdown). Returns
    (u (n, nu) with NaN at the states no command answers, answered (n,) bool, note); ``nu``
    actuated joints (2, or n of a URDF arm)."""
    n = t_ns.size
    u = np.full((n, nu), np.nan)
    a = np.asarray(answered_ns, dtype=np.int64)
    valid = a >= 0
    k = np.searchsorted(t_ns, a)
    kc = np.clip(k, 0, max(n - 1, 0))
    hit = valid & (k < n) & (t_ns[kc] == a)
    u[kc[hit]] = cmd[hit, :nu]
    answered = np.zeros(n, dtype=bool)
    answered[kc[hit]] = True
    parts = []
    unknown = int(np.count_nonzero(valid & ~hit))
    if unknown:
        parts.append(f'{unknown} commands answer a state that is not in the bag')
    watchdog = int(np.count_nonzero(a == -1))
    if watchdog:
        parts.append(f'{watchdog} watchdog commands (lost state: zero or gravity effort, answering no state)')
    stops = int(np.count_nonzero(a == -2))
    if stops:
        parts.append(f'{stops} stop commands (deactivate or shutdown: stop_behavior)')
    skipped = n - int(np.count_nonzero(answered))
    if skipped:
        parts.append(
            f'{skipped} of {n} states ({skipped / n:.1%}) not answered: skipped by the '
            'controller (it answers the newest state) or their command was lost; '
            'their effort is the one the sim applied'
        )
    return u, answered, '; '.join(parts)
