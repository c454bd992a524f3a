"""rosbag2 (ROS 2 Jazzy) MCAP bag writer, without rclpy.

A bag is a folder ``<folder>`` holding ``<basename(folder)>_0.mcap`` and ``metadata.yaml``,
laid out like ``ros2 bag record -s mcap`` writes them:

* MCAP header profile ``ros2``; one Schema per type (encoding ``ros2msg``, data = the full
  definition text rosbag2 builds, see ``schema.full_text``); one Channel per topic (message
  encoding ``cdr``, metadata ``offered_qos_profiles`` (YAML list, Jazzy string enums) and
  ``topic_type_hash`` (RIHS01));
* a Metadata record ``rosbag2`` (key ``serialized_metadata``) at open and an updated one at
  close, exactly as rosbag2's SequentialWriter calls ``update_metadata``;
* indexed chunks (with the CRC of their uncompressed records) and message indexes, a summary
  section (schemas, channels, statistics, chunk and metadata indexes, summary offsets) and the
  footer;
* ``metadata.yaml``: ``rosbag2_bagfile_information`` version 9, equal to the close-time record.

Compression (``compression='zstd'`` or ``'lz4'``): every chunk's records are compressed on
their own (MCAP-internal chunk compression, what ``ros2 bag record -s mcap
--storage-preset-profile zstd_fast`` / ``zstd_small`` writes). As with those presets, rosbag2's
own compression layer is not involved, so ``metadata.yaml`` keeps ``compression_format: ''``
and ``compression_mode: ''`` (rosbag2's SequentialWriter leaves them empty; ``file`` /
``message`` there would mean a whole compressed ``.mcap.zstd`` file or compressed payloads,
and make rosbag2's reader decompress what is not). Message indexes, chunk indexes and the
crash-safety below are unchanged: a chunk is compressed and written whole when it is flushed.
zstd needs the ``zstandard`` package, lz4 the ``lz4`` package (both pinned in
requirements.txt; the ``mcap`` library needs them as well).

Crash safety: Schema and Channel records go straight to the file when a topic is added;
messages are buffered in the current chunk, which is written and flushed to the OS when it
reaches ``chunk_size`` bytes or is ``chunk_flush_s`` old (checked on every write and by
``maybe_flush()``, which a recorder calls from a timer). A SIGKILLed writer therefore leaves a
file whose complete records cover everything but the last ``chunk_flush_s`` seconds;
``reader.read_bag`` reads it (with a warning) and ``recover_bag(folder)`` rewrites it into a
finalized bag with a matching ``metadata.yaml``. With ``metadata_snapshot_s`` set, the writer
also rewrites ``metadata.yaml`` after a chunk flush at most that often, so the folder always
has a current description.

Offline writing of whole runs: ``write_joint_states`` / ``write_float64_multiarrays`` /
``write_clocks`` / ``write_batch`` encode N messages at once (numpy) and queue them; queued
batches are merged by log time (stable: ties keep the order in which the batches were queued)
and written at the next ``flush()``, ``write_raw()`` or ``close()``.
"""

from __future__ import annotations

import os
import struct
import time
import zlib
from typing import Any, Iterable, Literal, Mapping, Sequence

import numpy as np

from .._types import ArrayLike
from . import cdr
from .schema import full_text, normalize_type, type_hash as lookup_type_hash
from .mcap_format import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    OP_SUMMARY_OFFSET,
    _MSG,
    _REC,
    _U16,
    _U32,
    _U64,
    _map_ss,
    _record,
    _s,
)
from .batches import chunk_slices, merge_by_log_time, message_records
from .metadata import _norm_topic, _qos_list, bag_metadata_yaml, dump_yaml


__all__ = ['BagWriter', 'BagWriteError', 'write_messages', 'COMPRESSIONS']
PROFILE = 'ros2'
LIBRARY = 'robot_hinf_control.bag (rosbag2 jazzy layout)'
INT64_MAX = 9223372036854775807


class BagWriteError(RuntimeError):
    pass


COMPRESSIONS = ('none', 'zstd', 'lz4')
ZSTD_LEVEL = 1  # zstandard's fastest non-negative level (the zstd_fast preset uses the fastest)


def _compressor(compression: str, level: int | None = None):
    """(MCAP compression name, bytes -> bytes) for 'none' / '' / 'zstd' / 'lz4'."""
    c = (compression or 'none').lower()
    if c == 'none':
        return '', None
    if c == 'zstd':
        try:
            import zstandard
        except ImportError:
            raise BagWriteError('compression zstd needs the `zstandard` package') from None
        z = zstandard.ZstdCompressor(
            level=ZSTD_LEVEL if level is None else int(level), write_content_size=True
        )
        return 'zstd', z.compress
    if c == 'lz4':
        try:
            import lz4.frame
        except ImportError:
            raise BagWriteError('compression lz4 needs the `lz4` package') from None
        lvl = 0 if level is None else int(level)
        return 'lz4', lambda b: lz4.frame.compress(b, compression_level=lvl, store_size=True)
    raise BagWriteError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")


class _Topic:
    __slots__ = (
        'name',
        'type',
        'channel_id',
        'schema_id',
        'qos',
        'type_hash',
        'count',
        'seq',
        'serialization_format',
    )

    def __init__(self, name, type_name, channel_id, schema_id, qos, thash):
        self.name, self.type, self.channel_id, self.schema_id = name, type_name, channel_id, schema_id
        self.qos, self.type_hash = qos, thash
        self.count = 0
        self.seq = 0
        self.serialization_format = 'cdr'


class _Batch:
    __slots__ = ('topic', 'payloads', 'log', 'pub')

    def __init__(self, topic, payloads, log, pub):
        self.topic, self.payloads, self.log, self.pub = topic, payloads, log, pub


# ----------------------------------------------------------------------------- writer
class BagWriter:
    """Write one rosbag2 MCAP bag folder. See the module docstring.

    Parameters: ``folder`` (created; an existing folder is accepted only if it holds no bag
    yet, unless ``exist_ok``), ``chunk_flush_s`` (max age of the buffered chunk),
    ``chunk_size`` (bytes; rosbag2's default 768 KiB), ``custom_data`` (initial
    ``custom_data``; ``close(custom_data)`` adds to it), ``metadata_snapshot_s`` (rewrite
    ``metadata.yaml`` at most this often after chunk flushes; None = only at close),
    ``file_name`` (default ``<basename>_0.mcap``), ``ros_distro``, ``compression``
    ('none' (default), 'zstd' or 'lz4': chunk compression, see the module docstring) and
    ``compression_level`` (zstd level, default 1; lz4 frame level, default 0).
    """

    _final: dict[str, Any]  # the BagMetadata dict, once closed

    def __init__(
        self,
        folder: str | os.PathLike,
        *,
        chunk_flush_s: float = 0.5,
        chunk_size: int = 768 * 1024,
        custom_data: Mapping[str, str] | None = None,
        metadata_snapshot_s: float | None = None,
        file_name: str | None = None,
        ros_distro: str = 'jazzy',
        exist_ok: bool = False,
        tmp_suffix: str | None = None,
        compression: str = 'none',
        compression_level: int | None = None,
    ):
        self.folder = os.fspath(folder)
        self.compression, self._compress = _compressor(compression, compression_level)
        base = os.path.basename(os.path.normpath(os.path.abspath(self.folder)))
        self.file_name = file_name or f'{base}_0.mcap'
        self.path = os.path.join(self.folder, self.file_name)
        if os.path.isdir(self.folder) and not exist_ok:
            existing = [f for f in os.listdir(self.folder) if f.endswith('.mcap') or f == 'metadata.yaml']
            if existing:
                raise BagWriteError(f'{self.folder}: already holds a bag ({existing}); refusing to overwrite')
        os.makedirs(self.folder, exist_ok=True)
        self._write_path = self.path + tmp_suffix if tmp_suffix else self.path
        self._f = open(self._write_path, 'wb', buffering=1 << 20)
        self._pos = 0
        self.chunk_flush_s = float(chunk_flush_s)
        self.chunk_size = int(chunk_size)
        self.metadata_snapshot_s = metadata_snapshot_s
        self.ros_distro = ros_distro
        self.custom_data: dict[str, str] = dict(custom_data or {})
        self._topics: dict[str, _Topic] = {}
        self._by_id: dict[int, _Topic] = {}
        self._schemas: dict[str, tuple[int, str, bytes]] = {}  # type -> (id, encoding, data)
        self._schema_records: list[bytes] = []
        self._channel_records: list[bytes] = []
        self._chunk = bytearray()
        self._chunk_idx: dict[int, list[int]] = {}
        self._chunk_start: int | None = None
        self._chunk_end: int | None = None
        self._chunk_t0 = time.monotonic()
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._metadata_count = 0
        self._msg_count = 0
        self._start: int | None = None
        self._end: int | None = None
        self._pending: list[_Batch] = []
        self._last_snapshot = 0.0
        self._closed = False
        self._write(MAGIC)
        self._write(_record(OP_HEADER, _s(PROFILE) + _s(LIBRARY)))
        self._write_metadata_record(
            'rosbag2', {'serialized_metadata': dump_yaml(self._bag_metadata(initial=True))}
        )
        self._f.flush()

    # ---------------------------------------------------------------- low level
    def _write(self, b: bytes) -> None:
        self._f.write(b)
        self._pos += len(b)

    def _write_metadata_record(self, name: str, data: Mapping[str, str]) -> None:
        rec = _record(OP_METADATA, _s(name) + _map_ss(data))
        offset = self._pos
        self._write(rec)
        self._metadata_indexes.append(
            _record(OP_METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(rec)) + _s(name))
        )
        self._metadata_count += 1

    # ---------------------------------------------------------------- topics
    def add_topic(
        self,
        topic: str,
        type_name: str,
        qos: str | Mapping[str, Any] | Sequence[Mapping[str, Any]] = 'reliable',
        depth: int = 1000,
        *,
        offered_qos_profiles: Sequence[Mapping] | None = None,
        type_hash: str | None = None,
        definition: str | None = None,
        schema_encoding: str = 'ros2msg',
    ) -> int:
        """Create the channel of ``topic`` (leading '/' added) of type ``type_name``.

        ``qos``: 'reliable' (reliable, volatile, keep-last ``depth``), 'transient_local'
        (reliable, transient-local, keep-last ``depth``), 'best_effort', a profile dict or a
        list (``offered_qos_profiles`` overrides it: the publishers' offered profiles).
        ``type_hash`` / ``definition`` default to the installed interface files.
        Returns the channel id; adding an existing topic with the same type is a no-op."""
        if self._closed:
            raise BagWriteError('writer is closed')
        name = _norm_topic(topic)
        tname = normalize_type(type_name)
        if name in self._topics:
            t = self._topics[name]
            if t.type != tname:
                raise BagWriteError(f'topic {name} already added with type {t.type}, not {tname}')
            return t.channel_id
        if tname not in self._schemas:
            text = full_text(tname) if definition is None else definition
            sid = len(self._schemas) + 1
            data = text.encode('utf-8')
            self._schemas[tname] = (sid, schema_encoding, data)
            rec = _record(
                OP_SCHEMA, _U16.pack(sid) + _s(tname) + _s(schema_encoding) + _U32.pack(len(data)) + data
            )
            self._schema_records.append(rec)
            self._write(rec)
        sid = self._schemas[tname][0]
        thash = lookup_type_hash(tname) if type_hash is None else type_hash
        qlist = _qos_list(offered_qos_profiles if offered_qos_profiles is not None else qos, depth)
        cid = len(self._topics) + 1
        t = _Topic(name, tname, cid, sid, qlist, thash)
        meta = {'offered_qos_profiles': dump_yaml(qlist) if qlist else '', 'topic_type_hash': thash}
        rec = _record(OP_CHANNEL, _U16.pack(cid) + _U16.pack(sid) + _s(name) + _s('cdr') + _map_ss(meta))
        self._channel_records.append(rec)
        self._write(rec)
        self._topics[name] = t
        self._by_id[cid] = t
        self._f.flush()
        return cid

    def has_topic(self, topic: str) -> bool:
        return _norm_topic(topic) in self._topics

    @property
    def topics(self) -> dict[str, str]:
        return {n: t.type for n, t in self._topics.items()}

    def _topic(self, topic: str) -> _Topic:
        try:
            return self._topics[topic]
        except KeyError:
            try:
                return self._topics[_norm_topic(topic)]
            except KeyError:
                raise BagWriteError(f'unknown topic {topic!r}: call add_topic first') from None

    # ---------------------------------------------------------------- streaming writes
    def write_raw(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one message: ``data`` = the CDR payload as received on the wire."""
        if self._pending:
            self.flush_batches()
        t = self._topic(topic)
        lt = int(log_time_ns)
        pt = lt if publish_time_ns is None else int(publish_time_ns)
        t.seq += 1
        t.count += 1
        buf = self._chunk
        off = len(buf)
        if not off:
            self._chunk_t0 = time.monotonic()  # chunk age counts from its first message
        buf += _MSG.pack(OP_MESSAGE, 22 + len(data), t.channel_id, t.seq & 0xFFFFFFFF, lt, pt)
        buf += data
        idx = self._chunk_idx.get(t.channel_id)
        if idx is None:
            idx = self._chunk_idx[t.channel_id] = []
        idx.append(lt)
        idx.append(off)
        if self._chunk_start is None:
            self._chunk_start = self._chunk_end = lt
        else:
            assert self._chunk_end is not None  # set with _chunk_start
            if lt < self._chunk_start:
                self._chunk_start = lt
            if lt > self._chunk_end:
                self._chunk_end = lt
        self._msg_count += 1
        if len(buf) >= self.chunk_size or time.monotonic() - self._chunk_t0 >= self.chunk_flush_s:
            self._flush_chunk()

    def maybe_flush(self) -> bool:
        """Flush the buffered chunk if it is older than ``chunk_flush_s`` (call from a timer).
        Returns True if something was written."""
        if self._pending:
            self.flush_batches()
            return True
        if self._chunk and time.monotonic() - self._chunk_t0 >= self.chunk_flush_s:
            self._flush_chunk()
            return True
        return False

    def flush(self) -> None:
        """Write queued batches and the buffered chunk, and flush the file to the OS."""
        self.flush_batches()
        self._flush_chunk()
        self._f.flush()

    def _flush_chunk(self) -> None:
        self._chunk_t0 = time.monotonic()
        if not self._chunk:
            return
        records = bytes(self._chunk)
        index = {ch: np.asarray(v, dtype='<u8').tobytes() for ch, v in self._chunk_idx.items()}
        start, end = self._chunk_start, self._chunk_end
        assert start is not None and end is not None  # set by the chunk's first message
        self._chunk = bytearray()
        self._chunk_idx = {}
        self._chunk_start = self._chunk_end = None
        self._write_chunk(records, start, end, index)
        self._f.flush()
        self._maybe_snapshot()

    def _write_chunk(self, records: bytes, start: int, end: int, index: Mapping[int, bytes]) -> None:
        """One Chunk record + its Message Index records; ``index[ch]`` = packed
        (log_time u64, offset u64) pairs."""
        n = len(records)
        crc = zlib.crc32(records)
        data = records if self._compress is None else self._compress(records)
        m = len(data)
        content = struct.pack('<QQQI', start, end, n, crc) + _s(self.compression) + _U64.pack(m)
        chunk_offset = self._pos
        self._write(_REC.pack(OP_CHUNK, len(content) + m) + content)
        self._write(data)
        chunk_length = self._pos - chunk_offset
        mi_offsets = {}
        mi_start = self._pos
        for ch in sorted(index):
            entries = index[ch]
            mi_offsets[ch] = self._pos
            self._write(_record(OP_MESSAGE_INDEX, _U16.pack(ch) + _U32.pack(len(entries)) + entries))
        mi_len = self._pos - mi_start
        mio = b''.join(_U16.pack(ch) + _U64.pack(o) for ch, o in mi_offsets.items())
        self._chunk_indexes.append(
            _record(
                OP_CHUNK_INDEX,
                struct.pack('<QQQQ', start, end, chunk_offset, chunk_length)
                + _U32.pack(len(mio))
                + mio
                + _U64.pack(mi_len)
                + _s(self.compression)
                + _U64.pack(m)
                + _U64.pack(n),
            )
        )
        self._start = start if self._start is None else min(self._start, start)
        self._end = end if self._end is None else max(self._end, end)

    def _maybe_snapshot(self) -> None:
        if self.metadata_snapshot_s is None:
            return
        now = time.monotonic()
        if now - self._last_snapshot >= self.metadata_snapshot_s:
            self._last_snapshot = now
            self.write_metadata_yaml()

    # ---------------------------------------------------------------- batch writes
    def write_batch(
        self,
        topic: str,
        payloads: np.ndarray | Iterable[bytes],
        log_times_ns: ArrayLike,
        publish_times_ns: ArrayLike | None = None,
    ) -> None:
        """Queue N messages of one topic: ``payloads`` an (N, L) uint8 array (equal sizes)
        or a list of bytes; ``log_times_ns`` (N,). Written, merged by log time with the
        other queued batches, at the next flush()/write_raw()/close()."""
        t = self._topic(topic)
        log = np.asarray(log_times_ns, dtype=np.int64).ravel()
        pub = log if publish_times_ns is None else np.asarray(publish_times_ns, dtype=np.int64).ravel()
        if isinstance(payloads, np.ndarray):
            if payloads.ndim != 2 or payloads.dtype != np.uint8:
                raise ValueError('payloads must be an (N, L) uint8 array or a list of bytes')
        elif not isinstance(payloads, list):
            payloads = list(payloads)
        if len(payloads) != log.size or pub.size != log.size:
            raise ValueError(
                f'{t.name}: {len(payloads)} payloads, {log.size} log times, {pub.size} publish times'
            )
        if log.size:
            self._pending.append(_Batch(t, payloads, log, pub))

    def write_joint_states(
        self,
        topic: str,
        stamps_ns: ArrayLike,
        names: Sequence[str],
        position: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
        effort: ArrayLike | None = None,
        *,
        log_times_ns: ArrayLike | None = None,
        frame_id: str = '',
    ) -> None:
        """Queue N sensor_msgs/JointState messages from (N, n) arrays (None = empty field);
        log time = stamp unless ``log_times_ns`` is given. The topic is added (reliable) if
        new."""
        self.add_topic(topic, 'sensor_msgs/msg/JointState')
        payloads = cdr.encode_joint_states(stamps_ns, names, position, velocity, effort, frame_id)
        self.write_batch(topic, payloads, stamps_ns if log_times_ns is None else log_times_ns)

    def write_float64_multiarrays(self, topic: str, log_times_ns: ArrayLike, values: ArrayLike) -> None:
        """Queue N std_msgs/Float64MultiArray messages (rows of ``values``)."""
        self.add_topic(topic, 'std_msgs/msg/Float64MultiArray')
        self.write_batch(topic, cdr.encode_float64_multiarrays(values), log_times_ns)

    def write_clocks(
        self, topic: str, stamps_ns: ArrayLike, *, log_times_ns: ArrayLike | None = None
    ) -> None:
        """Queue N rosgraph_msgs/Clock messages."""
        self.add_topic(topic, 'rosgraph_msgs/msg/Clock')
        self.write_batch(
            topic, cdr.encode_clocks(stamps_ns), stamps_ns if log_times_ns is None else log_times_ns
        )

    def flush_batches(self) -> None:
        """Merge the queued batches by log time and write them as chunks."""
        if not self._pending:
            return
        self._flush_chunk()
        batches, self._pending = self._pending, []
        mats = []
        for b in batches:
            t = b.topic
            mats.append(message_records(t.channel_id, t.seq, b.payloads, b.log, b.pub))
            t.seq += b.log.size
            t.count += b.log.size
        self._msg_count += sum(b.log.size for b in batches)
        blob, log, ch, sizes = merge_by_log_time(
            [b.log for b in batches], [b.topic.channel_id for b in batches], mats
        )
        mv = memoryview(blob)
        for base, stop, lg, index in chunk_slices(log, ch, sizes, self.chunk_size):
            self._write_chunk(bytes(mv[base:stop]), int(lg.min()), int(lg.max()), index)
        self._f.flush()
        self._maybe_snapshot()

    # ---------------------------------------------------------------- metadata
    def _bag_metadata(self, initial: bool = False) -> dict:
        if initial or self._start is None:
            start, dur = INT64_MAX, 0
        else:
            assert self._end is not None  # set with _start
            start, dur = self._start, self._end - self._start
        topics: list[dict[str, Any]] = (
            []
            if initial
            else [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.type,
                        'serialization_format': t.serialization_format,
                        'offered_qos_profiles': t.qos,
                        'type_description_hash': t.type_hash,
                    },
                    'message_count': t.count - self._buffered_count(t),
                }
                for t in self._topics.values()
            ]
        )
        count = 0 if initial else sum(x['message_count'] for x in topics)
        return {
            'version': 9,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': int(dur)},
            'starting_time': {'nanoseconds_since_epoch': int(start)},
            'message_count': int(count),
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [
                {
                    'path': self.file_name,
                    'starting_time': {'nanoseconds_since_epoch': int(start)},
                    'duration': {'nanoseconds': int(dur)},
                    'message_count': int(count),
                }
            ],
            'custom_data': dict(self.custom_data) if self.custom_data else None,
            'ros_distro': self.ros_distro,
        }

    def _buffered_count(self, t: _Topic) -> int:
        idx = self._chunk_idx.get(t.channel_id)  # queued batches are not counted yet
        return len(idx) // 2 if idx else 0

    def metadata(self) -> dict:
        """The BagMetadata (``rosbag2_bagfile_information``) of what is written so far."""
        return self._bag_metadata()

    def write_metadata_yaml(self) -> None:
        """(Re)write ``metadata.yaml`` describing the messages written to the file so far."""
        text = bag_metadata_yaml(self._bag_metadata())
        tmp = os.path.join(self.folder, '.metadata.yaml.tmp')
        with open(tmp, 'w', encoding='utf-8') as f:
            f.write(text)
        os.replace(tmp, os.path.join(self.folder, 'metadata.yaml'))

    def update_custom_data(self, custom_data: Mapping[str, str], *, write_record: bool = True) -> None:
        """Add ``custom_data`` entries now; with ``write_record`` also write an updated
        ``rosbag2`` metadata record into the file (so a crash keeps them)."""
        for k, v in custom_data.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise TypeError('custom_data must map str to str')
            self.custom_data[k] = v
        if write_record:
            self._flush_chunk()
            self._write_metadata_record('rosbag2', {'serialized_metadata': dump_yaml(self._bag_metadata())})
            self._f.flush()
            if self.metadata_snapshot_s is not None:
                self._last_snapshot = time.monotonic()
                self.write_metadata_yaml()

    # ---------------------------------------------------------------- close
    def close(self, custom_data: Mapping[str, str] | None = None) -> dict:
        """Finalize the .mcap (summary, footer) and write metadata.yaml. Returns the
        BagMetadata dict. Idempotent."""
        if self._closed:
            return self._final
        if custom_data:
            self.update_custom_data(custom_data, write_record=False)
        self.flush_batches()
        self._flush_chunk()
        md = self._bag_metadata()
        self._write_metadata_record('rosbag2', {'serialized_metadata': dump_yaml(md)})
        self._write(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = self._pos
        summary = bytearray()
        groups = []

        def group(op, recs):
            if recs:
                s = summary_start + len(summary)
                for r in recs:
                    summary.extend(r)
                groups.append((op, s, summary_start + len(summary) - s))

        group(OP_SCHEMA, self._schema_records)
        group(OP_CHANNEL, self._channel_records)
        counts = b''.join(
            _U16.pack(t.channel_id) + _U64.pack(t.count) for t in self._topics.values() if t.count
        )
        stats = (
            struct.pack(
                '<QHIIII',
                self._msg_count,
                len(self._schemas),
                len(self._topics),
                0,
                self._metadata_count,
                len(self._chunk_indexes),
            )
            + struct.pack('<QQ', self._start or 0, self._end or 0)
            + _U32.pack(len(counts))
            + counts
        )
        group(OP_STATISTICS, [_record(OP_STATISTICS, stats)])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + len(summary)
        for op, s, ln in groups:
            summary.extend(_record(OP_SUMMARY_OFFSET, struct.pack('<BQQ', op, s, ln)))
        # footer: CRC32 over the summary section up to and including summary_offset_start
        summary.extend(_REC.pack(OP_FOOTER, 20) + _U64.pack(summary_start) + _U64.pack(summary_offset_start))
        crc = zlib.crc32(summary)
        self._write(bytes(summary) + _U32.pack(crc) + MAGIC)
        self._f.close()
        if self._write_path != self.path:
            os.replace(self._write_path, self.path)
        self._closed = True
        self._final = md
        self.write_metadata_yaml_final(md)
        return md

    def write_metadata_yaml_final(self, md: dict) -> None:
        tmp = os.path.join(self.folder, '.metadata.yaml.tmp')
        with open(tmp, 'w', encoding='utf-8') as f:
            f.write(bag_metadata_yaml(md))
        os.replace(tmp, os.path.join(self.folder, 'metadata.yaml'))

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        return self._msg_count

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    def __del__(self) -> None:  # best effort: never leave an unfinalized file behind silently
        try:
            if not self._closed and not self._f.closed:
                self._f.flush()
        except Exception:  # noqa: BLE001
            pass


def write_messages(
    folder: str | os.PathLike[str],
    messages: Iterable[tuple[str, str, bytes, int]],
    *,
    custom_data: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Convenience: write (topic, type, payload, log_time_ns) tuples to a new bag."""
    with BagWriter(folder, custom_data=custom_data) as w:
        for topic, type_name, data, t in messages:
            w.add_topic(topic, type_name)
            w.write_raw(topic, data, t)
    return w._final
