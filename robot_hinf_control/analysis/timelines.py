"""One bag, several timelines: where the stamps restart (a sim restarted while the recorder
ran) and dropping the states of a foreign publisher.
"""

from __future__ import annotations


import numpy as np


# a timeline goes back (sim restart) when the stamps after the step stay below the old ones
_RESTART_CONFIRM = 3  # samples after the step that must stay below the old timeline
_MAX_BACK_STEPS = 1000  # beyond this the stamps are just unordered: one timeline


def _timeline_cuts(stamps):
    """Indices (into ``stamps``, in recording order) where a new timeline starts: the stamp
    goes back below the current timeline's newest one and the next samples (up to
    ``_RESTART_CONFIRM``) stay below it too. A single stray old stamp is no cut."""
    st = np.asarray(stamps, dtype=np.int64)
    back = np.flatnonzero(st[1:] < st[:-1]) + 1
    if back.size == 0 or back.size > _MAX_BACK_STEPS:
        return []
    cuts: list[int] = []
    for b in back:
        start = cuts[-1] if cuts else 0
        newest = st[start:b].max()
        nxt = st[b + 1 : b + 1 + _RESTART_CONFIRM]
        if st[b] < newest and nxt.size and np.all(nxt < newest):
            cuts.append(int(b))
    return cuts


def _drop_foreign_states(data, topic, notes):
    """The joint_states of another publisher (a probe, a second sim) left out of the run.
    With our controller's stamped commands a state is the loop's when a command answers its
    stamp (as many states as commands answer it), or when its stamp lies between the answered stamps recorded before and after it
    (a state the controller skipped; across a sim restart, beyond either); any other state is
    off the loop's timeline, and the controller rejected it: dropped, with a note. A bag
    without stamped commands is taken as it is."""
    import dataclasses

    js_t, cmd_t = topic.get('joint_states'), topic.get('effort_commands')
    if not js_t or not cmd_t:
        return data
    js, cmd = data[js_t], data[cmd_t]
    ans = getattr(cmd, 'answered_ns', None)
    if ans is None or not len(js):
        return data
    ans = np.asarray(ans, dtype=np.int64)
    ans = ans[ans >= 0]
    if not ans.size:
        return data
    order = np.argsort(js.log_time_ns, kind='stable')
    st = np.asarray(js.stamps_ns, dtype=np.int64)[order]
    n = st.size
    # a stamp answered m times answers the first m states with it (a copy of state 0 by a
    # probe is not answered because the real state 0 was)
    values, counts = np.unique(ans, return_counts=True)
    by_stamp = np.argsort(st, kind='stable')
    s_sorted = st[by_stamp]
    first = np.searchsorted(s_sorted, s_sorted, side='left')
    rank = np.empty(n, dtype=np.int64)
    rank[by_stamp] = np.arange(n) - first
    i = np.minimum(np.searchsorted(values, st), values.size - 1)
    answered = (values[i] == st) & (rank < counts[i])
    if answered.all():
        return data
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(answered, idx, -1))
    nxt = np.minimum.accumulate(np.where(answered, idx, n)[::-1])[::-1]
    lo = np.where(prev >= 0, st[np.maximum(prev, 0)], np.iinfo(np.int64).min)
    hi = np.where(nxt < n, st[np.minimum(nxt, n - 1)], np.iinfo(np.int64).max)
    between = np.where(lo < hi, (st > lo) & (st < hi), (st > lo) | (st < hi))
    ours_sorted = answered | between
    if ours_sorted.all():
        return data
    ours = np.empty(n, bool)
    ours[order] = ours_sorted
    bad = st[~ours_sorted]
    notes.append(
        f'{bad.size} {js_t} message(s) answered by no command and off the '
        f'timeline of the controlled loop (another publisher? stamps '
        f'{bad.min() * 1e-9:.6g} to {bad.max() * 1e-9:.6g} s): ignored'
    )
    return dataclasses.replace(data, series={**data.series, js_t: _slice_series(js, ours)})


def _slice_series(series, mask):
    """The messages ``mask`` of one reader series (any kind)."""
    import dataclasses

    n = len(series)
    idx = np.flatnonzero(mask)
    ch = {}
    for f in dataclasses.fields(series):
        v = getattr(series, f.name)
        if isinstance(v, np.ndarray) and v.shape[:1] == (n,):
            ch[f.name] = v[mask]
        elif f.name in ('payloads', 'names_per_message') and isinstance(v, list) and len(v) == n:
            ch[f.name] = [v[i] for i in idx]
    return dataclasses.replace(series, **ch)
