"""From a recorded bag to :class:`.run.Run` s and their analyses (``analyze_bag``): one Run
per timeline, the node parameters and URDF joints of each, the reference's origin, the plant's
divergence.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Mapping

import numpy as np

from .evaluate import Analysis

from .evaluate import _isnum, _short, analyze
from .pairing import _pair_by_stamp, _pair_commands, align
from .run import AnalysisError, LINK_JOINTS, MOTOR_JOINTS, Run, build_law
from .timelines import _drop_foreign_states, _slice_series, _timeline_cuts
from .topics import (
    BagError,
    _columns,
    _diagnostics,
    _expected_joints,
    _param_diff,
    _parameter_events,
    _params_of,
    _recorded_joints,
    _recorder_losses,
    _resolve_topics,
    run_namespace,
)


def run_from_bag(
    path: str | os.PathLike[str], allow_truncated: bool = False, topics: Mapping[str, str] | None = None
) -> Run:
    """Read a bag folder (or .mcap file) into a :class:`Run`; raises BagError naming the file.
    A bag of several runs (stamps that go back: :func:`runs_from_bag`) gives its last run."""
    return runs_from_bag(path, allow_truncated, topics)[-1]


def runs_from_bag(
    path: str | os.PathLike[str], allow_truncated: bool = False, topics: Mapping[str, str] | None = None
) -> list[Run]:
    """Read a bag into one :class:`Run` per timeline: [run] normally; a bag whose master
    stamps (joint_states, else tracking_error) go back and continue from there (a sim restart
    mid-recording) holds several runs, named ``<path>#1``, ``#2``, ..., each with the messages
    recorded in its log-time span, and a note saying so. ``topics``: {contract topic: bag
    topic} (``--topic``, :func:`parse_topic_map`)."""
    notes: list[str] = []
    data = _read(path, allow_truncated, notes)
    topic = _resolve_topics(data, topics, notes, _expected_joints(data.custom_data))
    data = _drop_foreign_states(data, topic, notes)
    missing = [name for name, t in topic.items() if t is None]
    for name in missing:
        if name not in ('/parameter_events', '/diagnostics', 'controller/parameter_estimates'):
            notes.append(f'topic {name} missing')
    master_topic = next(
        (topic[n] for n in ('joint_states', 'controller/tracking_error') if topic[n] and len(data[topic[n]])),
        None,
    )
    spans = _timeline_spans(data[master_topic]) if master_topic is not None else []
    try:
        if not spans:
            run = _run_from_data(path, data, topic, notes)
            run.missing = missing
            return [run]
        runs = _timeline_runs(path, data, topic, notes, master_topic, spans)
        for run in runs:
            run.missing = missing
        return runs
    except AnalysisError as exc:
        hints = [n for n in notes if 'could be it' in n]  # ambiguous by type: say so
        raise BagError(f'{path}: {exc}' + (f" ({'; '.join(hints)})" if hints else '')) from None
    except (KeyError, IndexError, ValueError, AttributeError, TypeError) as exc:
        raise BagError(f'{path}: malformed content: {type(exc).__name__}: {exc}') from None


def _read(path, allow_truncated, notes):
    """The bag's data (read_bag), its read errors as BagError; a truncated bag is refused
    unless ``allow_truncated`` (then noted), as is a custom_data conflict between
    metadata.yaml and the in-file record (noted, metadata.yaml wins)."""
    import warnings as _warnings
    from ..bag.mcap_scan import BagReadError, BagTruncatedWarning
    from ..bag.reader import read_bag

    try:
        with _warnings.catch_warnings():
            _warnings.simplefilter('ignore', BagTruncatedWarning)
            data = read_bag(path)
    except BagReadError as exc:
        raise BagError(str(exc)) from None
    except (OSError, ValueError, KeyError, IndexError, EOFError) as exc:
        raise BagError(f'{path}: cannot read the bag: {type(exc).__name__}: {exc}') from None
    if data.truncated:
        msg = '; '.join(w for w in data.warnings if 'truncated' in w) or f'{path}: truncated'
        if not allow_truncated:
            raise BagError(f'{msg} (use --allow-truncated to analyse the complete part)')
        notes.append(msg)
    for key, infile, used in getattr(data, 'custom_data_conflicts', ()):
        notes.append(
            f"custom_data['{key}'] of metadata.yaml differs from the in-file rosbag2 "
            f"metadata record ({data.custom_data_record}){_param_diff(infile, used)}: "
            'the metadata.yaml value is used'
        )
    return data


def _timeline_spans(master) -> list[tuple[int, int | None, int]]:
    """The log-time spans (lo, hi or None, first log time) of the timelines of the master
    series, cut where its stamps go back; [] when they never do."""
    order = np.argsort(master.log_time_ns, kind='stable')
    cuts = _timeline_cuts(master.stamps_ns[order])
    if not cuts:
        return []
    log = master.log_time_ns[order].astype(np.int64)
    # a cut between two states is half way between their log times
    bounds: list[int | None] = (
        [int(log[0]) - 1] + [int((log[c - 1] + log[c]) // 2) + 1 for c in cuts] + [None]
    )
    firsts = [0] + cuts
    return [
        (int(bounds[i]), bounds[i + 1], int(log[firsts[i]]))  # type: ignore[arg-type]
        for i in range(len(firsts))
    ]


def _timeline_runs(path, data, topic, notes, master_topic, spans) -> list[Run]:
    """One Run per timeline span: the messages recorded in its span (the latched true
    parameters: the newest before its end), the parameter changes before it applied."""
    import dataclasses

    events = []
    if topic['/parameter_events']:
        ns, strict = run_namespace(data.custom_data, topic)
        try:
            events = _parameter_events(data[topic['/parameter_events']], ns=ns, strict=strict)
        except Exception:  # noqa: BLE001 - reported by _run_from_data
            events = []
    runs = []
    k = len(spans)
    base = os.fspath(path)
    for i, (lo, hi, first_log) in enumerate(spans, 1):
        series = {}
        for t, ser in data.series.items():
            lt = np.asarray(ser.log_time_ns, dtype=np.int64)
            mask = np.ones(lt.size, bool) if hi is None else lt < hi
            # the true parameters are latched (sent once): the newest one before the end;
            # the first run also has what was recorded before its first state
            if i > 1 and t != topic['sim/true_parameters']:
                mask &= lt >= lo
            series[t] = _slice_series(ser, mask)
        sub = dataclasses.replace(data, series=series)
        st = series[master_topic].stamps_ns
        seg_notes = [
            f'{master_topic} stamps go back {k - 1} time(s) (a sim restart '
            f'mid-recording?): the bag holds {k} runs, analysed separately as '
            f'#1..#{k}; this is #{i}, stamps {st.min() * 1e-9:g} to '
            f'{st.max() * 1e-9:g} s'
        ] + list(notes)
        prior = {}
        for ev_log, _, ch in events:
            if i > 1 and ev_log < first_log:
                prior.update(ch)
        try:
            run = _run_from_data(path, sub, topic, seg_notes, prior_changes=prior, first_timeline=i == 1)
        except AnalysisError as exc:
            raise AnalysisError(f'run #{i}: {exc}') from None
        run.name = f'{base}#{i}'
        runs.append(run)
    return runs


def _urdf_joints(law, sim_p, ctrl_p, js, notes):
    """(joints, robot) of a URDF run: the rebuilt law's (the controller's URDF and ``joints``,
    command order), else the recorded ``joints`` / URDF, else every joint of joint_states."""
    if getattr(law, 'urdf', False):
        return tuple(law.joint_names), law.robot.name
    joints, robot = _recorded_joints(sim_p, ctrl_p)
    if joints:
        return joints, robot
    if js is not None and js.names:
        notes.append(
            'model urdf without a readable URDF or joints parameter: every joint of '
            'joint_states taken as controlled'
        )
        return tuple(js.names), None
    raise AnalysisError('model urdf: no joint names (no readable URDF, no joints parameter, no joint_states)')


def _reference_origin(ctrl_p, data, topic, t_ns, notes):
    """The stamp [ns] at which the controller's reference time is 0: 0 for ``reference_time:
    stamp`` (the default; simulation time), else (``first_state``: a real robot's wall-clock
    stamps) the first state the controller answered in this run: the earliest state a stamped
    command answers, else the first reference / tracking_error stamp (published for answered
    states only), else the first joint_states stamp. A ``~/reset`` restarts it in the
    controller; a bag does not show that (the residual after a reset is then off)."""
    if (ctrl_p or {}).get('reference_time', 'stamp') != 'first_state' or t_ns.size == 0:
        return 0
    first, how = None, ''
    if topic['effort_commands']:
        a = getattr(data[topic['effort_commands']], 'answered_ns', None)
        if a is not None:
            a = np.asarray(a, dtype=np.int64)
            a = a[np.isin(a, t_ns)]
            if a.size:
                first, how = int(a.min()), 'the first state a stamped command answers'
    for name in ('controller/reference', 'controller/tracking_error'):
        if first is None and topic[name] and len(data[topic[name]]):
            first, how = int(np.min(data[topic[name]].stamps_ns)), f'the first {name} stamp'
    if first is None:
        first, how = int(t_ns[0]), 'the first joint_states stamp'
    notes.append(f'reference_time first_state: the reference runs from t = {first * 1e-9:.9g} s ({how})')
    return first


def _run_from_data(path, data, topic, notes, prior_changes=None, first_timeline=True):
    sim_p = _params_of(data.custom_data, 'sim', notes)
    ctrl_p = _params_of(data.custom_data, 'controller', notes)
    if prior_changes and ctrl_p is not None:
        ctrl_p = {**ctrl_p, **prior_changes}
        notes.append(
            f'controller parameters of this run: the recorded ones with the '
            f"change(s) of /parameter_events before it ({', '.join(sorted(prior_changes))})"
        )
    js = data[topic['joint_states']] if topic['joint_states'] else None
    te = data[topic['controller/tracking_error']] if topic['controller/tracking_error'] else None
    master, rows, t_ns, log_ns = _master_timeline(js, te, notes)
    model = _model_of(sim_p, ctrl_p, js)
    elastic = model == 'elastic_2link'
    law = law_error = None
    if ctrl_p is not None:
        try:
            law = build_law(ctrl_p)
        except Exception as exc:  # noqa: BLE001 - noted below, the rest is still analysed
            law_error = exc
    joints, robot = LINK_JOINTS, None
    if model == 'urdf':
        joints, robot = _urdf_joints(law, sim_p, ctrl_p, js, notes)
    x, applied = _state(js, master, rows, joints, elastic, notes)
    if law_error is not None:
        notes.append(f'controller_parameters do not rebuild a law: {law_error}')
    origin_ns = _reference_origin(ctrl_p, data, topic, t_ns, notes)
    e1, e2 = _tracking_errors(data, topic, te, t_ns, joints, law, origin_ns, x, notes)
    u, answered = _commands(data, topic, t_ns, applied, len(joints), notes)
    w = None
    if topic['disturbance']:
        w = _disturbance(
            data[topic['disturbance']], t_ns, LINK_JOINTS + MOTOR_JOINTS if elastic else joints, notes
        )
    thhat, labels, est_exact = _estimates(data, topic, t_ns, law, ctrl_p, first_timeline, notes)
    true = None
    if topic['sim/true_parameters']:
        tp = data[topic['sim/true_parameters']]
        if len(tp):
            true = dict(zip(tp.names, np.asarray(tp.position[-1], dtype=float).tolist()))
    ns, strict = run_namespace(data.custom_data, topic)
    foreign: set[str] = set()
    gain_changes = []
    if topic['/parameter_events']:
        gain_changes = _gain_changes(
            data[topic['/parameter_events']], master, rows, log_ns, ns, strict, foreign, notes
        )
    diags = []
    if topic['/diagnostics']:
        try:
            diags = _diagnostics(data[topic['/diagnostics']], ns, strict, foreign)
        except Exception as exc:  # noqa: BLE001
            notes.append(f'/diagnostics not decodable: {exc}')
    if foreign:
        notes.append(
            f"/parameter_events and /diagnostics of other graphs' nodes ignored "
            f"({', '.join(sorted(foreign))}): this run's are {ns or ''}/sim, "
            f"{ns or ''}/controller"
        )
    run = Run(
        name=os.fspath(path),
        t_ns=t_ns,
        model=model,
        x=x,
        e1=e1,
        e2=e2,
        u=u,
        w=w,
        thhat=thhat,
        labels=labels,
        true=true,
        sim_params=sim_p,
        controller_params=ctrl_p,
        gain_changes=gain_changes,
        log_ns=log_ns,
        diagnostics=diags,
        notes=notes,
        est_exact=est_exact,
        answered=answered,
        applied=applied,
        joints=tuple(joints),
        robot=robot,
        ref_origin_ns=origin_ns,
    )
    run.recorder_losses = _recorder_losses(data.custom_data, notes)
    run.diverged_at, why = _divergence(run)
    if run.diverged_at is not None:
        notes.insert(
            0, f'plant diverged at t = {run.diverged_at:.6g} s ({why}): metrics cover the run up to there'
        )
    return run


def _master_timeline(js, te, notes):
    """The samples' timeline: joint_states' (else tracking_error's) sorted unique stamps;
    (master series, its rows on the timeline, t_ns, log_ns)."""
    master = js if js is not None and len(js) else te
    if master is None or len(master) < 2:
        raise AnalysisError('no joint_states (nor tracking_error) samples: nothing to align on')
    order = np.argsort(master.stamps_ns, kind='stable')
    st = master.stamps_ns[order]
    keep = np.ones(st.size, dtype=bool)
    keep[:-1] = st[1:] != st[:-1]
    dup = int(np.count_nonzero(~keep))
    if dup:
        notes.append(f'{dup} duplicate joint_states stamps (the last one kept)')
    rows = order[keep]
    return master, rows, st[keep].astype(np.int64), master.log_time_ns[rows].astype(np.int64)


def _model_of(sim_p, ctrl_p, js):
    """The plant model the run used: recorded, else told by the joint names."""
    model = (sim_p or {}).get('model') or (ctrl_p or {}).get('model')
    if model is None and js is not None:
        model = 'elastic_2link' if any(nm.endswith('_motor') for nm in js.names) else 'rigid_2link'
    return model or 'rigid_2link'


def _state(js, master, rows, joints, elastic, notes):
    """(x, applied): the state x_k and the effort applied over the period ending at t_k, from
    joint_states (NaN when the timeline is tracking_error's)."""
    n, nj = rows.size, len(joints)
    x = np.full((n, 8 if elastic else 2 * nj), np.nan)
    applied = np.full((n, nj), np.nan)
    if js is not None and master is js:
        act = MOTOR_JOINTS if elastic else joints
        pos = _columns(js, 'position', joints)[rows]
        vel = _columns(js, 'velocity', joints)[rows]
        x[:, 0:nj], x[:, nj : 2 * nj] = pos, vel
        if elastic:
            x[:, 4:6] = _columns(js, 'position', MOTOR_JOINTS)[rows]
            x[:, 6:8] = _columns(js, 'velocity', MOTOR_JOINTS)[rows]
        applied = _columns(js, 'effort', act)[rows]
        recorded = [a for a in (js.position, js.velocity) if a.size]
        if recorded and not any(np.isfinite(a).any() for a in recorded):
            raise AnalysisError(
                'joint_states hold no finite position or velocity (all NaN/inf): nothing to analyse'
            )
        if not np.all(np.isfinite(x)):
            notes.append('joint_states lacks some joints/fields of the state')
    elif js is None:
        notes.append('timeline from tracking_error stamps (no joint_states)')
    return x, applied


def _tracking_errors(data, topic, te, t_ns, joints, law, origin_ns, x, notes):
    """(e1, e2): recorded, else from the state and the reference (recorded, else the
    controller's own trajectory)."""
    n, nj = t_ns.size, len(joints)
    e1 = e2 = None
    if te is not None:
        p, miss = align(t_ns, te.stamps_ns, _columns(te, 'position', joints))
        v, _ = align(t_ns, te.stamps_ns, _columns(te, 'velocity', joints))
        if miss < n:
            e1, e2 = p, v
            if miss:
                notes.append(f'tracking_error missing at {miss} of {n} stamps')
    ref = None
    if topic['controller/reference']:
        rs = data[topic['controller/reference']]
        rp, miss = align(t_ns, rs.stamps_ns, _columns(rs, 'position', joints))
        rv, _ = align(t_ns, rs.stamps_ns, _columns(rs, 'velocity', joints))
        if miss < n:
            ref = (rp, rv)
    if e1 is None or np.any(~np.isfinite(e1)):
        if law is not None and (ref is None or not np.all(np.isfinite(ref[0]))):
            # the controller's own reference, t = t_ns * 1e-9 exactly as it evaluates it: also
            # at the states it skipped (answered a newer one), which have no recorded reference
            r5 = law.trajectory.eval_many((t_ns - origin_ns) * 1e-9)
            if ref is None:
                notes.append('reference rebuilt from the controller trajectory parameters')
                ref = (r5[:, 0], r5[:, 1])
            else:
                ref = (
                    np.where(np.isfinite(ref[0]), ref[0], r5[:, 0]),
                    np.where(np.isfinite(ref[1]), ref[1], r5[:, 1]),
                )
        if ref is not None and np.any(np.isfinite(x[:, 0])):
            c1, c2 = x[:, 0:nj] - ref[0], x[:, nj : 2 * nj] - ref[1]
            if e1 is None:
                e1, e2 = c1, c2
                notes.append('tracking errors computed from joint_states and the reference')
            else:
                assert e2 is not None  # recorded with e1
                bad = ~np.isfinite(e1)
                e1[bad], e2[bad] = c1[bad], c2[bad]
    if e1 is None:
        raise AnalysisError(
            'neither tracking_error nor (joint_states and a reference): no tracking error to score'
        )
    return e1, e2


def _commands(data, topic, t_ns, applied, nj, notes):
    """(u, answered): the command computed from each state, by the stamp of the state it
    answers when it carries it, else in order; gaps from the effort applied next."""
    n = t_ns.size
    answered = None
    if topic['effort_commands']:
        ec = data[topic['effort_commands']]
        cmd = np.asarray(ec.data, dtype=float)
        if cmd.ndim != 2 or cmd.shape[1] < nj:
            notes.append(f'effort_commands do not carry {nj} torques: ignored')
            u = np.full((n, nj), np.nan)
        elif getattr(ec, 'answered_ns', None) is not None:
            u, answered, note = _pair_by_stamp(cmd, ec.answered_ns, t_ns, nj)
            if note:
                notes.append(note)
        else:
            u, note = _pair_commands(cmd, applied)
            if note:
                notes.append(note)
    else:
        u = np.full((n, nj), np.nan)
    if np.any(~np.isfinite(u)) and np.any(np.isfinite(applied)):
        nxt = np.vstack([applied[1:], applied[-1:]])  # applied over [t_k, t_k+1) = u_k
        fill = ~np.isfinite(u) & np.isfinite(nxt)
        if np.any(fill):
            u[fill] = nxt[fill]
            notes.append(
                f'{int(np.count_nonzero(np.any(fill, axis=1)))} commands taken from the applied joint efforts'
            )
    return u, answered


def _disturbance(ds, t_ns, names, notes):
    w, miss = align(t_ns, ds.stamps_ns, _columns(ds, 'effort', names))
    if miss:
        notes.append(f'disturbance missing at {miss} of {t_ns.size} stamps (taken as 0 there)')
        w = np.where(np.isfinite(w), w, 0.0)
    return w


def _estimates(data, topic, t_ns, law, ctrl_p, first_timeline, notes):
    """(thhat, labels, est_exact): the estimates held between samples when decimated, and
    where they were recorded exactly (None: everywhere)."""
    n = t_ns.size
    thhat: np.ndarray | None = None
    labels: tuple[str, ...] = ()
    est_exact: np.ndarray | None = None
    if topic['controller/parameter_estimates']:
        es = data[topic['controller/parameter_estimates']]
        if len(es):
            labels = tuple(es.names)
            vals = _columns(es, 'position', list(labels))
            thhat, miss = align(t_ns, es.stamps_ns, vals, hold=True)
            exact_vals, held = align(t_ns, es.stamps_ns, vals)
            before = t_ns < np.min(es.stamps_ns)
            if (
                before.any()
                and law is not None
                and law.n_estimates
                and (first_timeline or (ctrl_p or {}).get('restart_estimates') == 'initial')
            ):
                # states the controller did not answer before its first answer (a realtime
                # start, the newest state wins): its estimates were thhat0 there, exactly
                th0 = dict(zip(law.labels, law.thhat0))
                row = np.array([th0.get(lab, np.nan) for lab in labels])
                thhat[before] = row
                exact_vals[before] = row
                held -= int(np.count_nonzero(before))
                notes.append(
                    f'estimates before the controller\'s first answer ({int(before.sum())} '
                    'stamps): its initial estimates thhat0'
                )
            if held:
                est_exact = np.all(np.isfinite(exact_vals), axis=1)
                notes.append(
                    f'estimates held between samples at {held} of {n} stamps '
                    '(decimated publishing): the residual is evaluated at the '
                    f'{int(np.count_nonzero(est_exact))} samples with estimates'
                )
    elif law is not None and law.n_estimates:
        notes.append('law adapts but controller/parameter_estimates is not recorded')
    return thhat, labels, est_exact


def _gain_changes(raw, master, rows, log_ns, ns, strict, foreign, notes):
    """[(sample index, changes)]: the controller's parameter changes, each placed at the
    first sample logged at or after it."""
    n = rows.size
    gain_changes = []
    try:
        events = _parameter_events(raw, ns=ns, strict=strict, foreign=foreign)
    except Exception as exc:  # noqa: BLE001 - a broken event stream must not hide the rest
        notes.append(f'/parameter_events not decodable: {exc}')
        events = []
    order_log = np.maximum.accumulate(log_ns)
    pub = getattr(master, 'publish_time_ns', None)
    order_pub = None
    if pub is not None and len(pub) == len(master.log_time_ns):
        pub = np.asarray(pub, dtype=np.int64)[rows]
        if pub.size and np.all(pub > 0):
            order_pub = np.maximum.accumulate(pub)
    for ev_log, ev_stamp, ch in events:
        k = int(np.searchsorted(order_log, ev_log, side='left'))
        if k >= n and order_pub is not None and 0 < ev_stamp <= order_pub[-1]:
            # logged after the last sample: the recorder fell behind on one topic more
            # than on the other; placed by when the change was made (the event's stamp)
            # among the samples' publish times instead
            k = int(np.searchsorted(order_pub, ev_stamp, side='left'))
        if k < n:
            gain_changes.append((k, ch))
    if gain_changes:
        notes.append(f'{len(gain_changes)} controller parameter change(s) in /parameter_events')
    return gain_changes


def _divergence(run):
    """(t, reason) of a plant divergence: the sim's diagnostics (``diverged_at_s``), else the
    first non-finite state; (None, '') for a sound run."""
    for _, status, kv in run.diagnostics:
        if _short(status) == 'sim' and _isnum(kv.get('diverged_at_s')):
            return float(kv['diverged_at_s']), 'reported by the sim'
    bad = ~np.all(np.isfinite(run.x), axis=1) if run.x.size else np.zeros(0, bool)
    # a complete state first: a bag that lacks a field everywhere (no velocities) has not diverged
    if run.x.size and np.any(~bad) and np.any(bad):
        first_good = int(np.argmax(~bad))
        later = np.flatnonzero(bad[first_good:])
        if later.size:
            return float(run.t[first_good + later[0]]), 'non-finite state in joint_states'
    return None, ''


def analyze_bag_runs(
    path: str | os.PathLike[str],
    window: tuple[float | None, float | None] | None = None,
    allow_truncated: bool = False,
    topics: Mapping[str, str] | None = None,
) -> list[Analysis]:
    """runs_from_bag + analyze: one Analysis per run of the bag (a sim restart mid-recording
    gives several, named ``<path>#1``, ...); raises BagError naming the file."""
    out = []
    for run in runs_from_bag(path, allow_truncated=allow_truncated, topics=topics):
        try:
            out.append(analyze(run, window))
        except AnalysisError as exc:
            raise BagError(f'{path}: {exc}') from None
    return out


def analyze_bag(
    path: str | os.PathLike[str],
    window: tuple[float | None, float | None] | None = None,
    allow_truncated: bool = False,
    topics: Mapping[str, str] | None = None,
) -> Analysis:
    """run_from_bag + analyze; raises BagError naming the file. A bag of several runs
    gives the analysis of its last one (``analyze_bag_runs`` gives all)."""
    return analyze_bag_runs(path, window, allow_truncated, topics)[-1]


def print_bag_summary(
    path: str | os.PathLike[str],
    out: Callable[[str], Any] = print,
    window: tuple[float | None, float | None] | None = None,
) -> Analysis:
    """The run_experiment summary (metrics.format_summary) of a recorded bag, plus notes."""
    a = analyze_bag(path, window)
    out(a.summary())
    for note in a.notes:
        out(f'  note: {note}')
    if a.residual_note:
        out(f'  note: no dissipation residual: {a.residual_note}')
    return a
