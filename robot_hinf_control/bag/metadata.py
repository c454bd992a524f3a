"""rosbag2's YAML: ``metadata.yaml`` (``rosbag2_bagfile_information`` version 9), QoS profiles
in Jazzy's form (string enums, RMW_DURATION_INFINITE) and block-style dumping.
"""

from __future__ import annotations

from typing import Any, Mapping

import yaml


INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}  # RMW_DURATION_INFINITE


class _Dumper(yaml.SafeDumper):
    pass


def _str_representer(dumper, data):
    if '\n' in data:
        return dumper.represent_scalar('tag:yaml.org,2002:str', data, style='|')
    return dumper.represent_scalar('tag:yaml.org,2002:str', data)


_Dumper.add_representer(str, _str_representer)


def dump_yaml(obj: Any) -> str:
    """Block-style YAML (multi-line strings as literal blocks), key order kept."""
    return yaml.dump(
        obj, Dumper=_Dumper, sort_keys=False, default_flow_style=False, allow_unicode=True, width=100000
    )


def qos_profile(
    reliability: str = 'reliable',
    durability: str = 'volatile',
    history: str = 'keep_last',
    depth: int = 1000,
    deadline: Mapping[str, int] | None = None,
    lifespan: Mapping[str, int] | None = None,
    liveliness: str = 'automatic',
    liveliness_lease_duration: Mapping[str, int] | None = None,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One QoS profile in rosbag2 Jazzy's (metadata version 9) YAML form."""
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(deadline or INFINITE_DURATION),
        'lifespan': dict(lifespan or INFINITE_DURATION),
        'liveliness': liveliness,
        'liveliness_lease_duration': dict(liveliness_lease_duration or INFINITE_DURATION),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def _qos_list(qos, depth: int) -> list[dict]:
    if isinstance(qos, str):
        if qos == 'reliable':
            return [qos_profile('reliable', 'volatile', depth=depth)]
        if qos == 'transient_local':
            return [qos_profile('reliable', 'transient_local', depth=depth)]
        if qos == 'best_effort':
            return [qos_profile('best_effort', 'volatile', depth=depth)]
        raise ValueError(
            f"qos must be 'reliable', 'transient_local', 'best_effort', a profile "
            f"dict or a list of them, got {qos!r}"
        )
    if isinstance(qos, Mapping):
        return [dict(qos)]
    return [dict(q) for q in qos]


def _norm_topic(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def bag_metadata_yaml(md: dict) -> str:
    return dump_yaml({'rosbag2_bagfile_information': md})
