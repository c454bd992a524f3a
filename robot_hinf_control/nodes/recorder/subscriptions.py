"""What the recorder subscribes to and how: the contract topics with their QoS, raw
subscriptions, a topic of ``topics`` subscribed once a publisher shows its type, a bag channel
per topic with the publishers' offered QoS (as rosbag2 does), a contract topic published with
another type reported.
"""

from __future__ import annotations

import yaml
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_parameter_events,
)

from ...bag.metadata import qos_profile
from ...bag.schema import normalize_type

# relative contract name -> (type, QoS kind)
CONTRACT_TOPICS = {
    'joint_states': ('sensor_msgs/msg/JointState', 'data'),
    'effort_commands': ('std_msgs/msg/Float64MultiArray', 'data'),
    'disturbance': ('sensor_msgs/msg/JointState', 'data'),
    'sim/true_parameters': ('sensor_msgs/msg/JointState', 'latched'),
    'controller/parameter_estimates': ('sensor_msgs/msg/JointState', 'data'),
    'controller/reference': ('sensor_msgs/msg/JointState', 'data'),
    'controller/tracking_error': ('sensor_msgs/msg/JointState', 'data'),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', 'data'),
    '/clock': ('rosgraph_msgs/msg/Clock', 'data'),
    '/parameter_events': ('rcl_interfaces/msg/ParameterEvent', 'parameter_events'),
}


def _msg_class(type_name: str):
    pkg, ns, name = normalize_type(type_name).split('/')
    mod = __import__(f'{pkg}.{ns}', fromlist=[name])
    return getattr(mod, name)


def _enum_name(v) -> str:
    name = getattr(v, 'name', None)
    return name.lower() if name else str(v)


def _duration(d) -> dict:
    ns = int(getattr(d, 'nanoseconds', 0))
    if ns < 0 or ns >= 2**63 - 1:
        return {'sec': 9223372036, 'nsec': 854775807}
    sec, nsec = divmod(ns, 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def offered_qos_dict(q) -> dict:
    """An rclpy QoSProfile in rosbag2 Jazzy's YAML form."""
    return qos_profile(
        reliability=_enum_name(q.reliability),
        durability=_enum_name(q.durability),
        history=_enum_name(q.history),
        depth=int(q.depth),
        deadline=_duration(q.deadline),
        lifespan=_duration(q.lifespan),
        liveliness=_enum_name(q.liveliness),
        liveliness_lease_duration=_duration(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions),
    )


class RecordedTopic:
    """One recorded topic: its raw subscription, whether its bag channel exists, its counts."""

    __slots__ = (
        'sub',
        'topic',
        'type',
        'count',
        'has_channel',
        'is_events',
        'tracked',
        'progress',
        'is_cmd',
        'last_seq',
        'lost',
        'gaps',
        'newest_ns',
        'untracked',
    )

    def __init__(self, sub, topic, type_name, tracked=False, progress=False):
        self.sub, self.topic, self.type = sub, topic, type_name
        self.count = 0
        self.has_channel = False
        self.is_events = type_name == 'rcl_interfaces/msg/ParameterEvent'
        self.tracked = tracked  # losses counted from publication sequence numbers
        self.progress = progress  # part of recorder/progress
        self.is_cmd = type_name == 'std_msgs/msg/Float64MultiArray'
        self.last_seq = None
        self.lost = 0
        self.gaps = 0
        self.newest_ns = None
        self.untracked = ''  # why losses cannot be counted exactly (several writers)


class Subscriptions:
    """Part of Recorder: its subscriptions and the bag's channels."""

    def _qos(self, kind):
        if kind == 'latched':
            return QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=1,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL,
            )
        if kind == 'parameter_events':
            return qos_profile_parameter_events
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )

    def _subscribe(self, topic, type_name, kind, qos=None):
        cls = _msg_class(type_name)
        sub = self.node.create_subscription(
            cls, topic, lambda m: None, qos or self._qos(kind), raw=True, callback_group=self.group
        )
        name = sub.topic_name
        self.subs.append(
            RecordedTopic(
                sub,
                name,
                normalize_type(type_name),
                tracked=name in getattr(self, '_tracked_names', ()),
                progress=name in getattr(self, '_progress_names', ()),
            )
        )

    def _ensure_channel(self, s: RecordedTopic):
        try:
            infos = self.node.get_publishers_info_by_topic(s.topic)
            offered = [offered_qos_dict(i.qos_profile) for i in infos]
        except Exception:  # noqa: BLE001 - graph unavailable (shutting down)
            offered = []
        if not offered:
            offered = None
        kind = (
            'transient_local'
            if s.sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            else 'reliable'
        )
        self.writer.add_topic(
            s.topic, s.type, qos=kind, depth=s.sub.qos_profile.depth, offered_qos_profiles=offered
        )
        s.has_channel = True

    def _graph_tick(self):
        """Create channels of subscribed topics whose publishers appeared; subscribe to
        non-contract topics whose type became known."""
        for s in self.subs:
            same = self._check_publishers(s)
            if not s.has_channel and same:
                self._ensure_channel(s)
        if self.pending:
            types = dict(self.node.get_topic_names_and_types())
            for topic in list(self.pending):
                if topic in types and types[topic]:
                    tname = types[topic][0]
                    infos = self.node.get_publishers_info_by_topic(topic)
                    tl = infos and all(
                        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
                    )
                    be = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
                    qos = QoSProfile(
                        history=HistoryPolicy.KEEP_LAST,
                        depth=self.depth,
                        reliability=ReliabilityPolicy.BEST_EFFORT if be else ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL if tl else DurabilityPolicy.VOLATILE,
                    )
                    try:
                        self._subscribe(topic, tname, 'data', qos)
                        self.log.info(f'subscribed to {topic} ({tname})')
                    except (ImportError, AttributeError, ValueError) as e:
                        self.log.warn(f'cannot record {topic} of type {tname}: {e}')
                    del self.pending[topic]

    def _check_publishers(self, s: RecordedTopic):
        """A contract topic published with another type is matched by nothing (DDS pairs by
        type): say so once, and keep it in custom_data so that analyze_bag can tell why the
        topic is missing. Several publishers on a tracked topic make sequence gaps ambiguous.
        Returns the number of publishers of the contract type."""
        try:
            infos = self.node.get_publishers_info_by_topic(s.topic)
        except Exception:  # noqa: BLE001 - graph unavailable (shutting down)
            return 0
        for i in infos:
            other = normalize_type(i.topic_type)
            if other != s.type and s.topic not in self.warnings:
                text = (
                    f'{s.topic} is published as {other} by {i.node_namespace.rstrip("/")}/'
                    f'{i.node_name}; the contract type is {s.type}: nothing of it is recorded'
                )
                self.warnings[s.topic] = text
                self.log.warn(text)
                self.writer.update_custom_data(
                    {'recorder_warnings': yaml.safe_dump(dict(self.warnings), sort_keys=True)},
                    write_record=False,
                )
        same = [i for i in infos if normalize_type(i.topic_type) == s.type]
        if s.tracked and not s.untracked and len(same) > 1:
            s.untracked = f'{len(same)} publishers: losses not counted exactly'
        return len(same)
