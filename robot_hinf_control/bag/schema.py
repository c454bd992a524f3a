"""Message definition text and type hashes, exactly as rosbag2 (Jazzy) stores them.

No rclpy import: the interface files are found on disk.

* ``full_text(type_name)`` is rosbag2_cpp's ``LocalMessageDefinitionSource::get_full_text``
  (MSG branch): the root ``.msg`` text followed, for every dependency found by the same
  regular expression rosbag2 uses (each only once, depth first, in sorted order), by a blank
  line, 80 ``=`` characters, ``MSG: pkg/Type`` and that type's ``.msg`` text.
* ``type_hash(type_name)`` is the RIHS01 hash shipped in ``share/<pkg>/msg/<Type>.json``
  (the value rosbag2 stores as the channel's ``topic_type_hash``).

Interface packages are looked up under, in order: ``$AMENT_PREFIX_PATH`` entries, the prefix
the package's Python module is installed under (PyPI wheels put ``share/`` next to ``lib/``),
``sys.prefix`` and ``sys.base_prefix``.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import re
import sys

__all__ = [
    'DefinitionNotFoundError',
    'full_text',
    'type_hash',
    'find_share_dir',
    'normalize_type',
    'split_type',
    'SEPARATOR',
]

SEPARATOR = '=' * 80 + '\n'
# the expressions rosbag2_cpp's LocalMessageDefinitionSource uses
PACKAGE_TYPENAME_RE = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
MSG_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
PRIMITIVE_TYPES = frozenset(
    {
        'bool',
        'byte',
        'char',
        'float32',
        'float64',
        'int8',
        'uint8',
        'int16',
        'uint16',
        'int32',
        'uint32',
        'int64',
        'uint64',
        'string',
    }
)


class DefinitionNotFoundError(LookupError):
    """The .msg (or .json) file of an interface type is not installed where we looked."""


def split_type(type_name: str) -> tuple[str, str, str]:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> (pkg, 'msg', name)."""
    m = PACKAGE_TYPENAME_RE.match(type_name)
    if not m:
        raise ValueError(f'message type name not understood: {type_name!r}')
    return m.group(1), (m.group(2) or 'msg/').rstrip('/'), m.group(3)


def normalize_type(type_name: str) -> str:
    """Full ROS type name 'pkg/msg/Type' (what rosbag2 stores as schema name)."""
    pkg, ns, name = split_type(type_name)
    return f'{pkg}/{ns}/{name}'


def _candidate_prefixes(pkg: str) -> list[str]:
    out = []
    for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if p:
            out.append(p)
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        d = os.path.dirname(os.path.abspath(spec.origin))
        for _ in range(6):
            d = os.path.dirname(d)
            out.append(d)
    out += [sys.prefix, sys.base_prefix]
    seen, uniq = set(), []
    for p in out:
        if p not in seen:
            seen.add(p)
            uniq.append(p)
    return uniq


@functools.lru_cache(maxsize=None)
def find_share_dir(pkg: str) -> str:
    """Directory ``<prefix>/share/<pkg>`` of an installed interface package."""
    tried = _candidate_prefixes(pkg)
    for p in tried:
        d = os.path.join(p, 'share', pkg)
        if os.path.isdir(os.path.join(d, 'msg')) or os.path.isfile(os.path.join(d, 'package.xml')):
            return d
    raise DefinitionNotFoundError(
        f'interface package {pkg!r} not found (looked for share/{pkg} under {tried})'
    )


@functools.lru_cache(maxsize=None)
def _load_msg(type_name: str) -> tuple[str, str]:
    pkg, ns, name = split_type(type_name)
    path = os.path.join(find_share_dir(pkg), ns, name + '.msg')
    try:
        with open(path, 'rb') as f:  # bytes as on disk (no newline translation)
            return f.read().decode('utf-8'), pkg
    except FileNotFoundError:
        raise DefinitionNotFoundError(f'{pkg}/{ns}/{name}.msg not found at {path}') from None


def _dependencies(text: str, pkg: str) -> list[str]:
    deps = set()
    for m in MSG_FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVE_TYPES:
            continue
        deps.add(t if '/' in t else f'{pkg}/{t}')
    return sorted(deps)  # std::set<std::string> order


@functools.lru_cache(maxsize=None)
def full_text(type_name: str) -> str:
    """The concatenated ros2msg definition rosbag2 Jazzy writes as the MCAP schema data."""
    seen: set[str] = set()

    def rec(t: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f'max recursion depth resolving definition of {type_name}')
        text, pkg = _load_msg(t)
        result = text
        for dep in _dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                result += '\n' + SEPARATOR + 'MSG: ' + dep + '\n' + rec(dep, depth - 1)
        return result

    return rec(type_name, 50)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """RIHS01 type description hash of ``type_name`` from ``share/<pkg>/msg/<Type>.json``."""
    pkg, ns, name = split_type(type_name)
    full = f'{pkg}/{ns}/{name}'
    path = os.path.join(find_share_dir(pkg), ns, name + '.json')
    try:
        with open(path, encoding='utf-8') as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise DefinitionNotFoundError(f'type description {path} not found') from None
    for entry in doc.get('type_hashes', []):
        if entry.get('type_name') == full:
            return entry['hash_string']
    raise DefinitionNotFoundError(f'{path} has no hash for {full}')
