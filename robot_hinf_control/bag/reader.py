"""Fast rosbag2 MCAP reader into numpy arrays, without rclpy.

``read_bag(path, topics=None) -> BagData`` accepts a bag folder (``metadata.yaml`` + the
``.mcap`` files it lists; without ``metadata.yaml`` every ``*.mcap`` in the folder) or one
``.mcap`` file, written by ``BagWriter``, by the ``bag_recorder`` node or by
``ros2 bag record -s mcap`` (chunked or not, uncompressed, zstd or lz4 chunks).

Per topic (``BagData[topic]``, the leading '/' optional):

* ``sensor_msgs/msg/JointState`` -> ``JointStateSeries``: ``stamps_ns`` (N,), ``names``,
  ``position`` / ``velocity`` / ``effort`` (N, n) float64 (NaN-padded if the length varies
  per message; ``names_per_message`` is then set), ``log_time_ns`` (N,);
* ``std_msgs/msg/Float64MultiArray`` -> ``Float64ArraySeries``: ``data`` (N, n),
  ``log_time_ns``;
* ``rosgraph_msgs/msg/Clock`` -> ``ClockSeries``: ``stamps_ns``;
* any other type -> ``RawSeries``: the payload bytes and times; ``.decode()`` decodes them with
  mcap-ros2-support from the bag's own schema text.

``BagData.metadata`` is the ``rosbag2_bagfile_information`` dict (``metadata.yaml``, else the
last in-file ``rosbag2`` record), ``custom_data`` its custom_data (both sources merged; where
they disagree metadata.yaml's value is used and the key is listed in
``custom_data_conflicts`` and ``warnings``), ``topics`` the per-topic
``TopicInfo`` (type, count, QoS, type hash, definition), ``missing`` the requested topics
not in the bag.

Decoding: the MCAP records are walked with ``struct`` (one loop iteration per message); the
payloads of a topic whose messages all have the same layout (the normal case) are gathered
into an (N, L) byte matrix and the fields are numpy views of its columns; other topics fall
back to a per-message CDR parser.

Errors: a file that is not MCAP, whose CRCs do not match, or whose records do not parse
raises ``BagReadError`` naming the file. A file cut short (no footer: the writer was killed)
yields every complete message before the cut, a ``BagTruncatedWarning`` and
``BagData.truncated = True`` (use ``recovery.recover_bag`` to finalize it).
"""

from __future__ import annotations

import glob
import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np
import yaml

from . import cdr
from .mcap_scan import BagReadError, BagTruncatedWarning, scan_mcap
from .series import RawSeries, TopicInfo, _DECODERS


__all__ = ['read_bag', 'BagData']
_Loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _yaml(text):
    return yaml.load(text, Loader=_Loader)


@dataclass
class BagData:
    path: str
    files: list
    metadata: dict
    custom_data: dict
    topics: dict
    series: dict
    missing: list
    warnings: list
    truncated: bool = False
    # custom_data keys whose metadata.yaml value (used) differs from the in-file rosbag2
    # metadata record's: [(key, in-file value, metadata.yaml value)], and that record's file
    custom_data_conflicts: list = field(default_factory=list)
    custom_data_record: str = ''

    def __getitem__(self, topic: str) -> Any:
        try:
            return self.series[topic]
        except KeyError:
            t = topic if topic.startswith('/') else '/' + topic
            if t in self.series:
                return self.series[t]
            raise KeyError(f'topic {topic!r} not in {self.path} (has {sorted(self.series)})') from None

    def __contains__(self, topic: str) -> bool:
        return topic in self.series or ('/' + topic) in self.series

    def get(self, topic: str, default: Any = None) -> Any:
        try:
            return self[topic]
        except KeyError:
            return default

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


# ----------------------------------------------------------------------------- read_bag
def _norm(t: str) -> str:
    return t if t.startswith('/') else '/' + t


def _load_yaml_qos(text):
    try:
        q = _yaml(text) if text and text.strip() else []
        return q if isinstance(q, list) else []
    except yaml.YAMLError:
        return []


def read_bag(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None, *, decode: bool = True
) -> BagData:
    """Read a rosbag2 MCAP bag (folder or .mcap file) into per-topic numpy series.

    ``topics``: names to read (default all); names not in the bag are listed in
    ``BagData.missing``. ``decode=False`` returns every topic as ``RawSeries``."""
    path = os.fspath(path)
    warn_list: list[str] = []
    files, md = _bag_files(path, warn_list)
    scans = [scan_mcap(f) for f in files]
    truncated = _scan_warnings(scans, warn_list)
    md, custom, conflicts, last = _merged_metadata(scans, md, warn_list)
    yaml_topics = {}
    for t in md.get('topics_with_message_count') or []:
        tm = (t or {}).get('topic_metadata') or {}
        if tm.get('name'):
            yaml_topics[tm['name']] = tm
    infos, per_topic = _topic_infos(scans, yaml_topics)
    wanted = None if topics is None else [_norm(t) for t in topics]
    missing = [] if wanted is None else [t for t in wanted if t not in infos]
    if missing:
        warn_list.append(f'{path}: topics not in the bag: {missing}')
    series = {}
    for topic, info in infos.items():
        parts = [(si, np.flatnonzero(scans[si].ch == cid)) for si, cid in per_topic.get(topic, [])]
        info.count = int(sum(p[1].size for p in parts))
        if wanted is None or topic in wanted:
            series[topic] = _topic_series(path, topic, info, scans, parts, decode)
    for k, _, _ in conflicts:
        warn_list.append(
            f'{path}: custom_data[{k!r}] of metadata.yaml differs from the in-file '
            f'rosbag2 metadata record of {os.path.basename(last[0])}: '
            'the metadata.yaml value is used'
        )
    return BagData(
        path,
        files,
        md,
        custom,
        infos,
        series,
        missing,
        warn_list,
        truncated,
        custom_data_conflicts=conflicts,
        custom_data_record=os.path.basename(last[0]) if last else '',
    )


def _bag_files(path, warn_list):
    """(the .mcap files of a bag, its metadata.yaml dict or None): the files metadata.yaml lists,
    else every .mcap in the folder; a path to one .mcap file is that file."""
    md = None
    if os.path.isdir(path):
        mpath = os.path.join(path, 'metadata.yaml')
        files = []
        if os.path.isfile(mpath):
            try:
                with open(mpath, encoding='utf-8') as f:
                    doc = _yaml(f.read())
                md = doc['rosbag2_bagfile_information']
                if not isinstance(md, dict):
                    raise TypeError('not a mapping')
            except (OSError, yaml.YAMLError, KeyError, TypeError) as e:
                raise BagReadError(f'{mpath}: not a rosbag2 metadata file: {e}') from None
            for rel in md.get('relative_file_paths') or []:
                p = os.path.join(path, rel)
                if os.path.isfile(p):
                    files.append(p)
                else:
                    warn_list.append(f'{mpath}: listed file {rel} does not exist')
        if not files:
            files = sorted(glob.glob(os.path.join(path, '*.mcap')))
            if md is not None and files:
                warn_list.append(f'{path}: reading {len(files)} .mcap files not listed in metadata.yaml')
        if not files:
            raise BagReadError(f'{path}: no .mcap file in the bag folder')
    elif os.path.isfile(path):
        files = [path]
    else:
        raise BagReadError(f'{path}: no such bag folder or file')
    return files, md


def _scan_warnings(scans, warn_list):
    """Warn of truncated files (also as a BagTruncatedWarning to read_bag's caller) and of a
    profile other than ros2; whether any file was truncated."""
    truncated = False
    for s in scans:
        if s.truncated:
            truncated = True
            msg = (
                f'{s.path}: truncated ({s.problem}; the writer was probably killed): '
                f'read the {s.ch.size} complete messages before the cut'
            )
            warn_list.append(msg)
            warnings.warn(msg, BagTruncatedWarning, stacklevel=3)
        if s.profile and s.profile != 'ros2':
            warn_list.append(f'{s.path}: MCAP profile {s.profile!r}, not ros2')
    return truncated


def _merged_metadata(scans, md, warn_list):
    """(metadata, custom_data, conflicts, (file, record) of the in-file metadata or None):
    metadata.yaml, else the last in-file rosbag2 record; custom_data of both, metadata.yaml's
    value where they differ (listed in conflicts)."""
    infile = None
    last = None
    for s in scans:
        for name, meta in s.metadata:
            if name == 'rosbag2' and 'serialized_metadata' in meta:
                last = (s.path, meta['serialized_metadata'])
    if last is not None:
        try:
            infile = _yaml(last[1])
        except yaml.YAMLError:
            warn_list.append(f'{last[0]}: rosbag2 metadata record is not YAML')
    if md is None:
        md = infile if isinstance(infile, dict) else {}
    custom = {}
    conflicts = []
    if isinstance(infile, dict) and isinstance(infile.get('custom_data'), dict):
        custom.update(infile['custom_data'])
    if isinstance(md.get('custom_data'), dict):
        if md is not infile:
            # metadata.yaml wins (what ``ros2 bag info`` shows), but never silently
            conflicts = [
                (k, custom[k], v)
                for k, v in md['custom_data'].items()
                if k in custom and str(custom[k]) != str(v)
            ]
        custom.update(md['custom_data'])
    return md, custom, conflicts, last


def _topic_infos(scans, yaml_topics):
    """({topic: TopicInfo}, {topic: [(scan index, channel id)]}) across the files, with what
    the files do not say taken from metadata.yaml."""
    per_topic: dict[str, list] = {}
    infos: dict[str, TopicInfo] = {}
    for si, s in enumerate(scans):
        for cid, (topic, sid, enc, meta) in s.channels.items():
            sch = s.schemas.get(sid)
            tname = sch[0] if sch else (yaml_topics.get(topic, {}).get('type', ''))
            if topic not in infos:
                qos = _load_yaml_qos(meta.get('offered_qos_profiles'))
                if not qos and isinstance(yaml_topics.get(topic, {}).get('offered_qos_profiles'), list):
                    qos = yaml_topics[topic]['offered_qos_profiles']
                infos[topic] = TopicInfo(
                    topic,
                    tname,
                    0,
                    enc,
                    qos,
                    meta.get('topic_type_hash', yaml_topics.get(topic, {}).get('type_description_hash', '')),
                    sch[2].decode('utf-8', 'replace') if sch else '',
                    sch[1] if sch else '',
                )
            per_topic.setdefault(topic, []).append((si, cid))
    for topic in yaml_topics:
        if topic not in infos:
            tm = yaml_topics[topic]
            infos[topic] = TopicInfo(
                topic,
                tm.get('type', ''),
                0,
                tm.get('serialization_format', 'cdr'),
                tm.get('offered_qos_profiles') or [],
                tm.get('type_description_hash', ''),
            )
    return infos, per_topic


def _topic_series(path, topic, info, scans, parts, decode):
    """One topic's messages across the files, decoded by its type's column decoder when it
    has one, else as RawSeries."""
    sources: list[Any] = []
    src_l: list[np.ndarray] = []
    off_l: list[np.ndarray] = []
    ln_l: list[np.ndarray] = []
    log_l: list[np.ndarray] = []
    pub_l: list[np.ndarray] = []
    for si, sel in parts:
        s = scans[si]
        base = len(sources)
        sources.extend(s.sources)
        src_l.append(s.src[sel].astype(np.int64) + base)
        off_l.append(s.off[sel])
        ln_l.append(s.ln[sel])
        log_l.append(s.log[sel])
        pub_l.append(s.pub[sel])
    cat = lambda lst: np.concatenate(lst) if lst else np.zeros(0, dtype=np.int64)
    src, off, ln, log, pub = (cat(src_l), cat(off_l), cat(ln_l), cat(log_l), cat(pub_l))
    dec = _DECODERS.get(info.type) if decode else None
    try:
        if dec is not None and info.serialization_format == 'cdr':
            return dec(topic, sources, src, off, ln, log, pub)
    except cdr.CdrError as e:
        raise BagReadError(f'{path}: topic {topic}: payload does not parse as {info.type}: {e}') from None
    payloads = [bytes(sources[int(a)][int(o) : int(o) + int(k)]) for a, o, k in zip(src, off, ln)]
    return RawSeries(topic, info.type, log, pub, payloads, info.definition)
