"""Which recorded topic is which (docs/interfaces.md): topic resolution by name, by type and
shape (a foreign bag), the run's namespace and own nodes, the controller's parameter events,
``/diagnostics``, and the node parameters a recorder stored with the bag.
"""

from __future__ import annotations


from typing import Collection, Iterable, Mapping

import numpy as np

from .. import params as P
from .run import LINK_JOINTS, TOPICS


# ------------------------------------------------------------------------------ from a bag


class BagError(ValueError):
    """A bag cannot be read or analysed; the message names the file."""


def _find_topic(data, name):
    """The bag topic for contract topic ``name``: '/name', else a unique '/<ns>/name'."""
    want = name if name.startswith('/') else '/' + name
    if want in data.series:
        return want
    if name.startswith('/'):
        return None
    hits = [t for t in data.series if t.endswith(want)]
    return hits[0] if len(hits) == 1 else None


def _contract_name(name):
    """'joint_states', '/joint_states', '/diagnostics', 'diagnostics' -> the TOPICS key."""
    for key in (name, name.lstrip('/'), '/' + name.lstrip('/')):
        if key in TOPICS:
            return key
    return None


def parse_topic_map(items: Iterable[str] | None) -> dict[str, str]:
    """``--topic NAME=BAGTOPIC`` items -> {contract topic: bag topic}; ValueError if malformed."""
    out = {}
    for item in items or ():
        name, sep, bag_topic = str(item).partition('=')
        key = _contract_name(name.strip())
        bag_topic = bag_topic.strip()
        if not sep or not bag_topic or key is None:
            raise ValueError(
                f"--topic expects NAME=BAGTOPIC with NAME one of {', '.join(TOPICS)}, got {item!r}"
            )
        out[key] = bag_topic if bag_topic.startswith('/') else '/' + bag_topic
    return out


# contract topics found by type (and a look at the content) when not found by name; the
# other JointState topics (reference, tracking_error, estimates) look alike: --topic only
_BY_TYPE = (
    'joint_states',
    'effort_commands',
    'disturbance',
    'sim/true_parameters',
    '/diagnostics',
    '/parameter_events',
)


def _fits(name, series, joints=LINK_JOINTS):
    """Whether a bag series of the right type can be contract topic ``name`` (by content).
    ``joints``: the controlled joints the run's parameters name (None: a URDF run whose
    joints are unknown; then any JointState with the right fields fits)."""
    names = set(getattr(series, 'names', None) or ())
    has = set(joints or ()) <= names and bool(names)
    if name == 'joint_states':
        return has and series.position.size > 0 and series.velocity.size > 0
    if name == 'disturbance':
        return has and series.position.size == 0 and series.effort.size > 0
    if name == 'sim/true_parameters':  # latched, published once (estimates: every step)
        if joints is None or tuple(joints) != LINK_JOINTS:  # URDF: <link>.m, ...
            return any(nm.endswith('.m') for nm in names) and len(series) <= 10
        return {'a1', 'a2', 'a3', 'a4', 'a5'} <= names and len(series) <= 10
    if name == 'effort_commands':
        d = np.asarray(series.data)
        return d.ndim == 2 and d.shape[1] >= 2
    return True


def _resolve_topics(data, topic_map, notes, joints=LINK_JOINTS):
    """{contract topic: bag topic or None}: ``topic_map`` (``--topic``) first, then by name
    ('/name' or a unique '/<ns>/name'), then by type for the topics of ``_BY_TYPE``: the one
    bag topic of that type that no contract topic claimed and whose content fits (a remapped
    ``joint_states``: JointState with joint1 and joint2). Every choice not by name is a note."""
    topic = {}
    for name, bag_topic in (topic_map or {}).items():
        info = data.topics.get(bag_topic)
        if info is None:
            same = sorted(t for t, i in data.topics.items() if i.type == TOPICS[name])
            raise BagError(
                f"{data.path}: --topic {name}={bag_topic}: no such topic in the bag "
                f"({TOPICS[name]} topics: {', '.join(same) or 'none'})"
            )
        if info.type != TOPICS[name]:
            raise BagError(
                f'{data.path}: --topic {name}={bag_topic}: {bag_topic} is {info.type}, not {TOPICS[name]}'
            )
        topic[name] = bag_topic
        if bag_topic != _find_topic(data, name):
            notes.append(f'topic {name} read from {bag_topic} (--topic)')
    claimed = set(topic.values())
    for name in TOPICS:
        if name not in topic:
            t = _find_topic(data, name)
            topic[name] = t if t not in claimed else None
            if topic[name]:
                claimed.add(t)
    for name in _BY_TYPE:
        if topic[name] is not None:
            continue
        # never a topic named like another contract topic (a namespaced reference is no state)
        free = [
            t
            for t in data.series
            if t not in claimed
            and data.topics[t].type == TOPICS[name]
            and not any(t.endswith('/' + o.lstrip('/')) for o in TOPICS if o != name)
        ]
        cand = [t for t in free if _fits(name, data.series[t], joints)]
        if len(cand) == 1:
            topic[name] = cand[0]
            claimed.add(cand[0])
            what = (
                (f" with joints {', '.join(joints)}" if joints else '')
                if name in ('joint_states', 'disturbance')
                else ''
            )
            notes.append(
                f'topic {name} not in the bag by that name: read from {cand[0]}, the '
                f'only unclaimed {TOPICS[name]} topic{what} (--topic '
                f'{name}=BAGTOPIC chooses another)'
            )
        elif len(cand) > 1:
            notes.append(
                f"topic {name} not in the bag by that name and {len(cand)} unclaimed "
                f"{TOPICS[name]} topics could be it ({', '.join(sorted(cand))}): "
                f'choose one with --topic {name}=BAGTOPIC'
            )
    return topic


def _columns(series, field_name, names):
    """(N, len(names)) array of one JointState field for the given joint names (NaN: absent)."""
    arr = getattr(series, field_name)
    n = len(series)
    out = np.full((n, len(names)), np.nan)
    if series.names_per_message is None:
        for j, nm in enumerate(names):
            if nm in series.names:
                c = series.names.index(nm)
                if c < arr.shape[1]:
                    out[:, j] = arr[:, c]
        return out
    for i, msg_names in enumerate(series.names_per_message):
        for j, nm in enumerate(names):
            if nm in msg_names:
                c = msg_names.index(nm)
                if c < arr.shape[1]:
                    out[i, j] = arr[i, c]
    return out


def _param_value(v):
    """rcl_interfaces/ParameterValue -> Python value (None: not set)."""
    t = int(getattr(v, 'type', 0))
    return {
        1: lambda: bool(v.bool_value),
        2: lambda: int(v.integer_value),
        3: lambda: float(v.double_value),
        4: lambda: str(v.string_value),
        5: lambda: list(v.byte_array_value),
        6: lambda: [bool(x) for x in v.bool_array_value],
        7: lambda: [int(x) for x in v.integer_array_value],
        8: lambda: [float(x) for x in v.double_array_value],
        9: lambda: [str(x) for x in v.string_array_value],
    }.get(t, lambda: None)()


OUR_NODES = ('sim', 'controller', 'recorder')


def _fqn(name):
    """'/arm1/controller' of 'arm1/controller/' (a node's or a status's full name)."""
    return '/' + str(name).strip('/')


def run_namespace(custom: Mapping[str, str] | None, topic: Mapping[str, str | None]) -> tuple[str, bool]:
    """(namespace of the graph a bag recorded, '' for the root; strict): our recorder
    stores its own (custom_data ``recorder_namespace``, strict: only the nodes of exactly
    that namespace are the run's); else the namespace of the joint_states topic (a foreign
    recording, which may have remapped topics: not strict)."""
    ns = (custom or {}).get('recorder_namespace')
    if ns is not None:
        return ns.strip('/') and _fqn(ns), True
    t = topic.get('joint_states') or topic.get('controller/tracking_error')
    return (t.rsplit('/', 1)[0] if t and t.startswith('/') else ''), False


def own_node(names: Collection[str], node: str, ns: str, strict: bool) -> str:
    """The full name among ``names`` (of /parameter_events or /diagnostics, which are global:
    every graph of the domain publishes there) of this run's ``node``: ``<ns>/<node>``; not
    strict and absent, the only name ending in ``/<node>`` (a foreign recording whose topics
    were remapped); else ``<ns>/<node>`` (matches nothing: another graph's node is never this
    run's)."""
    exact = f'{ns}/{node}'
    if strict or exact in names:
        return exact
    cands = sorted({n for n in names if n.split('/')[-1] == node})
    return cands[0] if len(cands) == 1 else exact


def _parameter_events(raw, node='controller', ns=None, strict=False, foreign=None):
    """[(log_ns, stamp_ns, {name: value})] of changed parameters of ``node`` of namespace
    ``ns`` (:func:`own_node`; None: any namespace). The other nodes called ``node`` go into
    the set ``foreign``."""
    out = []
    msgs = list(zip(raw.log_time_ns, raw.decode()))
    names = {_fqn(getattr(m, 'node', '')) for _, m in msgs}
    own = own_node(names, node, ns, strict) if ns is not None else None
    for log, msg in msgs:
        name = _fqn(getattr(msg, 'node', ''))
        if name.split('/')[-1] != node:
            continue
        if own is not None and name != own:
            if foreign is not None:
                foreign.add(name)
            continue
        ch = {p.name: _param_value(p.value) for p in getattr(msg, 'changed_parameters', [])}
        ch = {k: v for k, v in ch.items() if v is not None}
        if ch:
            st = msg.stamp
            out.append((int(log), int(st.sec) * 1_000_000_000 + int(st.nanosec), ch))
    return out


def _diagnostics(raw, ns=None, strict=False, foreign=None):
    """[(log_ns, status name, {key: value})]; with ``ns``, the statuses of another graph's
    sim, controller or recorder (:func:`own_node`) are left out (their names into the set
    ``foreign``)."""
    out = []
    for log, msg in zip(raw.log_time_ns, raw.decode()):
        for st in getattr(msg, 'status', []):
            out.append((int(log), str(st.name), {kv.key: kv.value for kv in st.values}))
    if ns is None:
        return out
    names = {_fqn(name) for _, name, _ in out}
    own = {node: own_node(names, node, ns, strict) for node in OUR_NODES}
    keep = []
    for item in out:
        name = _fqn(item[1])
        node = name.split('/')[-1]
        if node in own and name != own[node]:
            if foreign is not None:
                foreign.add(name)
            continue
        keep.append(item)
    return keep


def _expected_joints(custom):
    """The controlled joints a bag's recorded parameters name, for finding topics by content:
    the two links, or a URDF run's joints (None: a URDF run whose joints are unknown)."""
    quiet: list[str] = []
    sim_p = _params_of(custom, 'sim', quiet)
    ctrl_p = _params_of(custom, 'controller', quiet)
    if ((sim_p or {}).get('model') or (ctrl_p or {}).get('model')) != 'urdf':
        return LINK_JOINTS
    return _recorded_joints(sim_p, ctrl_p)[0]


def _params_of(custom, node, notes):
    """A node's recorded parameters; for a URDF run from ``urdf_path`` with the URDF text
    recorded next to them (custom_data ``<node>_urdf``) as its robot_description, so the bag
    is analysed with the arm it ran with, wherever the file is now."""
    p = _load_yaml_params(custom.get(f'{node}_parameters'), f'{node}_parameters', notes)
    xml = custom.get(f'{node}_urdf')
    if p is not None and xml and not p.get('robot_description'):
        p['robot_description'] = xml
    return p


def _load_yaml_params(text, what, notes):
    import yaml

    if text is None:
        notes.append(f'no {what} in metadata custom_data')
        return None
    try:
        d = yaml.safe_load(text) if isinstance(text, str) else text
    except yaml.YAMLError as exc:
        notes.append(f'{what} in custom_data is not YAML: {exc}')
        return None
    return P.flatten_params(d) if isinstance(d, dict) else None


def _param_diff(a, b, limit=4):
    """' (gamma: 0.1 in the record, 0.3 in metadata.yaml)' for two parameter YAML texts."""
    import yaml

    try:
        da = P.flatten_params(yaml.safe_load(a) or {})
        db = P.flatten_params(yaml.safe_load(b) or {})
    except (yaml.YAMLError, AttributeError, TypeError):
        return ''
    if not da or not db:
        return ''
    keys = sorted(k for k in set(da) | set(db) if da.get(k) != db.get(k))
    if not keys:
        return ''
    parts = [
        f'{k}: {da.get(k, "absent")!r} in the record, {db.get(k, "absent")!r} in metadata.yaml'
        for k in keys[:limit]
    ]
    return ' (' + '; '.join(parts) + (f'; {len(keys) - limit} more' if len(keys) > limit else '') + ')'


def _recorded_joints(sim_p, ctrl_p):
    """(controlled joints, robot name) of a URDF run from its recorded parameters alone:
    the ``joints`` parameter, else every movable joint of the recorded URDF (the controller's
    first); (None, None) when neither names them (no parameters, URDF not found)."""
    for p in (ctrl_p, sim_p):
        if p and p.get('joints'):
            return tuple(str(j) for j in p['joints']), None
    from ..model.urdf_model import load_model

    for p in (ctrl_p, sim_p):
        if p and (p.get('robot_description') or p.get('urdf_path')):
            try:
                rb = load_model(p)
            except Exception:  # noqa: BLE001 - unreadable URDF: the caller falls back
                continue
            return tuple(rb.joint_names), rb.name
    return None, None


def _recorder_losses(custom, notes):
    """The recorder's own count of lost samples (custom_data ``recorder_losses``, from the
    publishers' sequence numbers) and its warnings (a topic published with another type)."""
    import yaml

    warn = custom.get('recorder_warnings')
    if warn:
        try:
            for topic, text in (yaml.safe_load(warn) or {}).items():
                notes.append(f'topic {topic} not recorded: {text}')
        except yaml.YAMLError:
            pass
    text = custom.get('recorder_losses')
    if not text:
        return None
    try:
        losses = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        return None
    lost = {t: int(d.get('lost', 0)) for t, d in losses.items() if isinstance(d, dict)}
    if any(lost.values()):
        parts = ', '.join(f'{t} {n}' for t, n in sorted(lost.items()) if n)
        notes.insert(
            0,
            f'THE RECORDER LOST {sum(lost.values())} SAMPLES ({parts}): the '
            'metrics and the residual are computed over the samples recorded only',
        )
    return losses
