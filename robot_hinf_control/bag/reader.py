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
``BagData.truncated = True`` (use ``writer.recover_bag`` to finalize it).
"""
from __future__ import annotations

import glob
import os
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np
import yaml

from . import cdr

__all__ = ['read_bag', 'BagData', 'TopicInfo', 'JointStateSeries', 'Float64ArraySeries',
           'ClockSeries', 'RawSeries', 'BagReadError', 'BagTruncatedWarning', 'scan_mcap',
           'McapScan']

MAGIC = b'\x89MCAP0\r\n'
_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<BQHIQQ')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_CHUNK_HEAD = struct.Struct('<QQQI')
_GATHER_BLOCK = 1 << 16
_Loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _yaml(text):
    return yaml.load(text, Loader=_Loader)


class BagReadError(RuntimeError):
    """The bag (or one of its files) cannot be read; the message names the file."""


class BagTruncatedWarning(UserWarning):
    """A file ends before its footer (writer killed); messages before the cut were read."""


# ----------------------------------------------------------------------------- raw scan
@dataclass
class McapScan:
    """Everything found in one .mcap file (messages as offsets into ``sources``)."""
    path: str
    profile: str = ''
    library: str = ''
    schemas: dict = field(default_factory=dict)    # id -> (name, encoding, data bytes)
    channels: dict = field(default_factory=dict)   # id -> (topic, schema_id, encoding, meta)
    metadata: list = field(default_factory=list)   # [(name, {k: v})]
    statistics: tuple | None = None
    sources: list = field(default_factory=list)    # [bytes-like]
    ch: np.ndarray = None
    log: np.ndarray = None
    pub: np.ndarray = None
    seq: np.ndarray = None
    off: np.ndarray = None
    ln: np.ndarray = None
    src: np.ndarray = None
    truncated: bool = False
    problem: str = ''

    def payload(self, i: int) -> bytes:
        o = int(self.off[i])
        return bytes(self.sources[int(self.src[i])][o:o + int(self.ln[i])])


def _rd_str(b, p):
    (n,) = _U32.unpack_from(b, p)
    p += 4
    return bytes(b[p:p + n]).decode('utf-8'), p + n


def _rd_map(b, p):
    (n,) = _U32.unpack_from(b, p)
    p += 4
    end = p + n
    out = {}
    while p < end:
        k, p = _rd_str(b, p)
        v, p = _rd_str(b, p)
        out[k] = v
    return out, end


def _decompress(path, compression, data, usize):
    if compression == 'zstd':
        try:
            import zstandard
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
        except ImportError:
            try:
                from compression import zstd  # Python 3.14
            except ImportError:
                try:
                    from backports import zstd
                except ImportError:
                    raise BagReadError(f'{path}: zstd-compressed chunks need the '
                                       '`zstandard` package') from None
            return zstd.decompress(data)
    if compression == 'lz4':
        try:
            import lz4.frame
        except ImportError:
            raise BagReadError(f'{path}: lz4-compressed chunks need the `lz4` package') \
                from None
        return lz4.frame.decompress(data)
    raise BagReadError(f'{path}: unsupported chunk compression {compression!r}')


def scan_mcap(path: str) -> McapScan:
    """Walk every record of one .mcap file (tolerating a cut at the end)."""
    try:
        with open(path, 'rb') as f:
            buf = f.read()
    except OSError as e:
        raise BagReadError(f'{path}: cannot read: {e}') from None
    res = McapScan(path=path)
    size = len(buf)
    if size < 8 or buf[:8] != MAGIC:
        raise BagReadError(f'{path}: not an MCAP file (leading magic missing; '
                           f'{size} bytes)')
    finalized = size >= 16 and buf[-8:] == MAGIC
    res.sources = [buf]
    chs, logs, pubs, seqs, offs, lns = [], [], [], [], [], []
    src_marks = []  # (first message index, source id)
    dec = None

    def cut(where, msg):
        if finalized:
            raise BagReadError(f'{path}: corrupted: {msg} at byte {where} (file has its '
                               'trailing magic, so this is not a truncation)')
        res.truncated = True
        res.problem = f'{msg} at byte {where} of {size}'

    def scan_records(b, p, end, top_level):
        """Returns (position reached, ok)."""
        unpack_rec = _REC.unpack_from
        unpack_msg = _MSG.unpack_from
        ch_a, lo_a, pu_a, se_a, of_a, ln_a = (chs.append, logs.append, pubs.append,
                                              seqs.append, offs.append, lns.append)
        while p < end:
            if p + 9 > end:
                return p, False
            op = b[p]
            if op == 5:
                if p + 31 > end:
                    return p, False
                _, ln, c, s, lt, pt = unpack_msg(b, p)
                q = p + 9 + ln
                if q > end or ln < 22:
                    return p, False
                ch_a(c)
                lo_a(lt)
                pu_a(pt)
                se_a(s)
                of_a(p + 31)
                ln_a(ln - 22)
                p = q
                continue
            _, ln = unpack_rec(b, p)
            q = p + 9 + ln
            if q > end:
                return p, False
            body = p + 9
            try:
                if op == 3:
                    (sid,) = _U16.unpack_from(b, body)
                    name, r = _rd_str(b, body + 2)
                    enc, r = _rd_str(b, r)
                    (dl,) = _U32.unpack_from(b, r)
                    res.schemas.setdefault(sid, (name, enc, bytes(b[r + 4:r + 4 + dl])))
                elif op == 4:
                    cid, sid = struct.unpack_from('<HH', b, body)
                    topic, r = _rd_str(b, body + 4)
                    enc, r = _rd_str(b, r)
                    meta, r = _rd_map(b, r)
                    res.channels.setdefault(cid, (topic, sid, enc, meta))
                elif op == 1:
                    res.profile, r = _rd_str(b, body)
                    res.library, r = _rd_str(b, r)
                elif op == 12:
                    name, r = _rd_str(b, body)
                    meta, r = _rd_map(b, r)
                    res.metadata.append((name, meta))
                elif op == 11:
                    mc, = _U64.unpack_from(b, body)
                    res.statistics = (mc,)
                elif op == 6 and top_level:
                    handle_chunk(body, q)
                elif op == 7 and top_level:
                    if chunks and chunks[-1]['index'] is not None:
                        (cid,) = _U16.unpack_from(b, body)
                        (nb,) = _U32.unpack_from(b, body + 2)
                        chunks[-1]['index'][cid] = np.frombuffer(
                            b, dtype='<u8', count=(nb // 16) * 2, offset=body + 6)
                elif op == 2 and top_level:
                    return q, True
                elif op in (7, 8, 9, 10, 13, 14, 15) or op >= 0x80:
                    if op == 15:
                        data_end[0] = True
                    pass
                else:
                    raise BagReadError(f'{path}: corrupted: invalid record opcode 0x{op:02x} '
                                       f'at byte {p}')
            except struct.error as e:
                raise BagReadError(f'{path}: corrupted record (opcode 0x{op:02x}) at byte '
                                   f'{p}: {e}') from None
            p = q
        return p, True

    def handle_chunk(body, q):
        nonlocal dec
        start, end_t, usize, crc = _CHUNK_HEAD.unpack_from(buf, body)
        comp, r = _rd_str(buf, body + 28)
        (rlen,) = _U64.unpack_from(buf, r)
        rs = r + 8
        if rs + rlen > q:
            raise BagReadError(f'{path}: corrupted chunk at byte {body - 9}')
        if comp == '':
            data_src, a, b_end, sid = buf, rs, rs + rlen, 0
            if crc and zlib.crc32(memoryview(buf)[rs:rs + rlen]) != crc:
                raise BagReadError(f'{path}: corrupted: chunk at byte {body - 9} fails its '
                                   'CRC check')
        else:
            data = _decompress(path, comp, bytes(buf[rs:rs + rlen]), usize)
            if len(data) != usize or (crc and zlib.crc32(data) != crc):
                raise BagReadError(f'{path}: corrupted: compressed chunk at byte {body - 9} '
                                   'fails its size/CRC check')
            if dec is None:
                dec = bytearray()
            a = len(dec)
            dec.extend(data)
            data_src, b_end, sid = dec, len(dec), 1
        chunks.append({'src': data_src, 'a': a, 'b': b_end, 'sid': sid, 'index': {},
                       'pos': body - 9})

    chunks = []
    data_end = [False]
    p = 8
    src_marks.append((0, 0))
    while p < size:
        if p + 9 > size:
            cut(p, 'incomplete record header')
            break
        op = buf[p]
        _, ln = _REC.unpack_from(buf, p)
        q = p + 9 + ln
        if q > size:
            if op == 6 and not finalized:
                chunks.append({'salvage': p, 'index': None})
            cut(p, f'record (opcode 0x{op:02x}, {ln} bytes) runs past the end of the file')
            break
        p2, ok = scan_records(buf, p, q, True)
        if not ok:
            cut(p, 'incomplete record')
            break
        if buf[p] == 2:  # footer
            p = q
            break
        p = q
    else:
        if not finalized:
            cut(size, 'file ends without footer')
    if not res.truncated and p + 8 != size and not finalized:
        cut(p, 'no trailing magic')
    if dec is not None:
        res.sources.append(dec)
    n_top = len(chs)
    fast = None
    if finalized and data_end[0] and res.statistics is not None and chunks and \
            all(c['index'] for c in chunks):
        fast = _chunks_from_index(chunks, set(res.channels))
        if fast is not None and fast[0].size + n_top != res.statistics[0]:
            fast = None
    if fast is None:
        for c in chunks:
            if 'salvage' in c:
                salvage_chunk(buf, c['salvage'], size, chs, src_marks, scan_records)
                continue
            src_marks.append((len(chs), c['sid']))
            pos, ok = scan_records(c['src'], c['a'], c['b'], False)
            if not ok:
                raise BagReadError(f'{path}: corrupted: record inside the chunk at byte '
                                   f'{c["pos"]} runs past the chunk end')
            src_marks.append((len(chs), 0))
    n = len(chs)
    res.ch = np.array(chs, dtype=np.int64)
    res.log = np.array(logs, dtype=np.int64)
    res.pub = np.array(pubs, dtype=np.int64)
    res.seq = np.array(seqs, dtype=np.int64)
    res.off = np.array(offs, dtype=np.int64)
    res.ln = np.array(lns, dtype=np.int64)
    if fast is not None:
        f_ch, f_log, f_pub, f_seq, f_off, f_ln, f_src = fast
        res.ch = np.concatenate([res.ch, f_ch])
        res.log = np.concatenate([res.log, f_log])
        res.pub = np.concatenate([res.pub, f_pub])
        res.seq = np.concatenate([res.seq, f_seq])
        res.off = np.concatenate([res.off, f_off])
        res.ln = np.concatenate([res.ln, f_ln])
        res.src = np.concatenate([np.zeros(n, dtype=np.int8), f_src])
        return res
    src = np.zeros(n, dtype=np.int8)
    for (i0, sid), (i1, _) in zip(src_marks, src_marks[1:] + [(n, 0)]):
        if sid:
            src[i0:i1] = sid
    res.src = src
    return res


_HDR_COLS = np.arange(31, dtype=np.int64)


def _chunks_from_index(chunks, channel_ids):
    """Message records of finalized chunks located through their Message Index records,
    decoded with numpy (no per-message Python). None if anything does not check out (the
    caller then walks the chunks record by record)."""
    out = [[], [], [], [], [], [], []]
    for c in chunks:
        if 'salvage' in c:
            return None
        parts = [e.reshape(-1, 2)[:, 1] for e in c['index'].values()]
        if not parts:
            continue
        offs = np.sort(np.concatenate(parts).astype(np.int64)) + c['a']
        if offs.size == 0:
            continue
        if offs[0] < c['a'] or offs[-1] + 31 > c['b']:
            return None
        arr = np.frombuffer(c['src'], dtype=np.uint8)
        hdr = arr[offs[:, None] + _HDR_COLS]
        if not (hdr[:, 0] == 5).all():
            return None
        ln = np.ascontiguousarray(hdr[:, 1:9]).view('<u8').ravel().astype(np.int64)
        ends = offs + 9 + ln
        if (ln < 22).any() or ends[-1] > c['b'] or (ends[:-1] > offs[1:]).any():
            return None
        ch = np.ascontiguousarray(hdr[:, 9:11]).view('<u2').ravel().astype(np.int64)
        if not np.isin(ch, list(channel_ids)).all():
            return None
        out[0].append(ch)
        out[1].append(np.ascontiguousarray(hdr[:, 15:23]).view('<u8').ravel().astype(np.int64))
        out[2].append(np.ascontiguousarray(hdr[:, 23:31]).view('<u8').ravel().astype(np.int64))
        out[3].append(np.ascontiguousarray(hdr[:, 11:15]).view('<u4').ravel().astype(np.int64))
        out[4].append(offs + 31)
        out[5].append(ln - 22)
        out[6].append(np.full(offs.size, c['sid'], dtype=np.int8))
    if not out[0]:
        return None
    return tuple(np.concatenate(x) for x in out)


def salvage_chunk(buf, p, size, chs, src_marks, scan_records):
    """A chunk cut by the end of the file: read its complete inner records (uncompressed)."""
    try:
        body = p + 9
        if body + 28 > size:
            return
        comp, r = _rd_str(buf, body + 28)
        if comp != '' or r + 8 > size:
            return
        rs = r + 8
        src_marks.append((len(chs), 0))
        scan_records(buf, rs, size, False)
    except (struct.error, UnicodeDecodeError, BagReadError):
        return


# ----------------------------------------------------------------------------- series
@dataclass
class TopicInfo:
    name: str
    type: str
    count: int
    serialization_format: str = 'cdr'
    offered_qos_profiles: list = field(default_factory=list)
    type_hash: str = ''
    definition: str = ''
    schema_encoding: str = 'ros2msg'


@dataclass
class JointStateSeries:
    topic: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    stamps_ns: np.ndarray
    names: list
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    frame_id: str = ''
    names_per_message: list | None = None

    def __len__(self):
        return int(self.stamps_ns.size)

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclass
class Float64ArraySeries:
    topic: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    data: np.ndarray
    # effort_commands of our controller: the stamp of the state each one answers (cdr.CommandEncoder)
    answered_ns: np.ndarray | None = None

    def __len__(self):
        return int(self.log_time_ns.size)


@dataclass
class ClockSeries:
    topic: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    stamps_ns: np.ndarray

    def __len__(self):
        return int(self.log_time_ns.size)


@dataclass
class RawSeries:
    topic: str
    type: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    payloads: list
    definition: str = ''

    def __len__(self):
        return len(self.payloads)

    def decode(self) -> list:
        """Decode every payload with mcap-ros2-support (from the bag's schema text)."""
        from mcap.records import Schema
        from mcap_ros2.decoder import DecoderFactory
        dec = DecoderFactory().decoder_for('cdr', Schema(id=1, name=self.type,
                                                         encoding='ros2msg',
                                                         data=self.definition.encode()))
        return [dec(p) for p in self.payloads]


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

    def __getitem__(self, topic: str):
        try:
            return self.series[topic]
        except KeyError:
            t = topic if topic.startswith('/') else '/' + topic
            if t in self.series:
                return self.series[t]
            raise KeyError(f'topic {topic!r} not in {self.path} (has {sorted(self.series)})') \
                from None

    def __contains__(self, topic: str) -> bool:
        return topic in self.series or ('/' + topic) in self.series

    def get(self, topic: str, default=None):
        try:
            return self[topic]
        except KeyError:
            return default

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


# ----------------------------------------------------------------------------- decoding
def _gather(scan_sources, src, off, length):
    """(N, length) uint8 matrix of equal-length payloads."""
    n = off.size
    out = np.empty((n, length), dtype=np.uint8)
    if n == 0:
        return out
    cols = np.arange(length, dtype=np.int64)
    for sid in np.unique(src).tolist():
        arr = np.frombuffer(scan_sources[sid], dtype=np.uint8)
        if len(scan_sources) > 1 and not (src == sid).all():
            rows, contiguous = np.flatnonzero(src == sid), False
            o = off[rows]
        else:
            rows, contiguous, o = np.arange(n), True, off
        # runs of equally spaced payloads (offline bags: whole chunks) -> strided block copies
        if o.size > 1:
            d = np.diff(o)
            brk = np.flatnonzero(d[1:] != d[:-1]) + 1
            starts = np.concatenate([[0], brk])
            stops = np.concatenate([brk + 1, [o.size]])
        else:
            starts, stops = np.array([0]), np.array([o.size])
        long_runs = (stops - starts) >= 16
        if long_runs.any() and (stops - starts)[long_runs].sum() * 2 >= o.size:
            done = np.zeros(o.size, dtype=bool)
            for a, b in zip(starts[long_runs].tolist(), stops[long_runs].tolist()):
                k = b - a
                step = int(o[a + 1] - o[a])
                o0 = int(o[a])
                if step < 0 or o0 + step * (k - 1) + length > arr.size:
                    continue
                view = np.lib.stride_tricks.as_strided(arr[o0:], shape=(k, length),
                                                       strides=(step, 1), writeable=False)
                if contiguous:
                    out[a:b] = view
                else:
                    out[rows[a:b]] = view
                done[a:b] = True
            rest = np.flatnonzero(~done)
        else:
            rest = np.arange(o.size)
        for a in range(0, rest.size, _GATHER_BLOCK):
            r = rest[a:a + _GATHER_BLOCK]
            out[rows[r]] = arr[o[r][:, None] + cols]
    return out


def _u32col(mat, o):
    return np.ascontiguousarray(mat[:, o:o + 4]).view('<u4').ravel()


def _js_layout(row: bytes):
    """Offsets of one LE JointState payload: (prefix_end, [(count_off, data_off, n)] * 3)."""
    p = 12
    (flen,) = _U32.unpack_from(row, p)
    p += 4 + flen
    p += (-(p - 4)) % 4
    (nn,) = _U32.unpack_from(row, p)
    p += 4
    for _ in range(nn):
        p += (-(p - 4)) % 4
        (sl,) = _U32.unpack_from(row, p)
        p += 4 + sl
    prefix_end = p
    fields = []
    for _ in range(3):
        p += (-(p - 4)) % 4
        co = p
        (cnt,) = _U32.unpack_from(row, p)
        p += 4
        if cnt:
            p += (-(p - 4)) % 8
        fields.append((co, p, cnt))
        p += 8 * cnt
    return prefix_end, fields, p


def _joint_states(topic, scan_sources, src, off, ln, log, pub) -> JointStateSeries:
    n = off.size
    if n and ln.min() == ln.max():
        L = int(ln[0])
        mat = _gather(scan_sources, src, off, L)
        try:
            row0 = mat[0].tobytes()
            if row0[:2] != b'\x00\x01':
                raise ValueError('not CDR_LE')
            prefix_end, fields, end = _js_layout(row0)
            if not 0 <= L - end <= 3:  # <= 3 alignment pad bytes may end a wire payload
                raise ValueError('length mismatch')
            same = (mat[:, :2] == mat[0, :2]).all() and \
                (mat[:, 12:prefix_end] == mat[0, 12:prefix_end]).all()
            for co, _, cnt in fields:
                same = same and bool((_u32col(mat, co) == cnt).all())
            if not same:
                raise ValueError('layout varies')
        except (ValueError, struct.error):
            pass
        else:
            sec = np.ascontiguousarray(mat[:, 4:8]).view('<i4').ravel().astype(np.int64)
            nsec = _u32col(mat, 8).astype(np.int64)
            _, frame, names, _, _, _ = cdr.decode_joint_state(row0)
            arrs = []
            for _, do, cnt in fields:
                arrs.append(np.ascontiguousarray(mat[:, do:do + 8 * cnt]).view('<f8')
                            .reshape(n, cnt))
            return JointStateSeries(topic, log, pub, sec * 1_000_000_000 + nsec, names,
                                    arrs[0], arrs[1], arrs[2], frame)
    # per-message fallback (any layout, either endianness)
    stamps = np.empty(n, dtype=np.int64)
    names_pm, vals = [], ([], [], [])
    frame = ''
    for i in range(n):
        sid, o = int(src[i]), int(off[i])
        s, frame, names, p, v, e = cdr.decode_joint_state(scan_sources[sid], o, o + int(ln[i]))
        stamps[i] = s
        names_pm.append(names)
        for lst, a in zip(vals, (p, v, e)):
            lst.append(a)
    mats = []
    for lst in vals:
        width = max((a.size for a in lst), default=0)
        m = np.full((n, width), np.nan)
        for i, a in enumerate(lst):
            m[i, :a.size] = a
        mats.append(m)
    constant = all(x == names_pm[0] for x in names_pm) if names_pm else True
    names = names_pm[0] if names_pm else []
    if not constant:
        names = max(names_pm, key=len)
    return JointStateSeries(topic, log, pub, stamps, list(names), mats[0], mats[1], mats[2],
                            frame, None if constant else names_pm)


def _f64_arrays(topic, scan_sources, src, off, ln, log, pub) -> Float64ArraySeries:
    n = off.size
    if n and ln.min() == ln.max():
        L = int(ln[0])
        mat = _gather(scan_sources, src, off, L)
        if L >= 16 and (mat[:, :2] == np.array([0, 1], np.uint8)).all() and \
                not _u32col(mat, 4).any():
            cnt = _u32col(mat, 12)
            m = int(cnt[0])
            if (cnt == m).all() and (L == 20 + 8 * m or (m == 0 and L == 16)):
                data = np.ascontiguousarray(mat[:, 20:20 + 8 * m]).view('<f8').reshape(n, m)
                return Float64ArraySeries(topic, log, pub, data)
        for m in range(1, 65):        # stamped commands (cdr.CommandEncoder) of m joints
            enc = _command_encoder(m)
            if enc.length > L:
                break
            if enc.length == L and enc.matches(mat).all():
                data = np.ascontiguousarray(mat[:, L - 8 * m:]).view('<f8').reshape(n, m)
                return Float64ArraySeries(topic, log, pub, data, enc.stamps(mat))
    rows = []
    stamps = []
    for i in range(n):
        sid, o = int(src[i]), int(off[i])
        r, a = cdr.decode_command(scan_sources[sid], o, o + int(ln[i]))
        rows.append(r)
        stamps.append(a)
    width = max((r.size for r in rows), default=0)
    data = np.full((n, width), np.nan)
    for i, r in enumerate(rows):
        data[i, :r.size] = r
    answered = None
    if n and any(a is not None for a in stamps):
        answered = np.array([-1 if a is None else a for a in stamps], dtype=np.int64)
    return Float64ArraySeries(topic, log, pub, data, answered)


_CMD_ENCODERS = {}


def _command_encoder(m):
    enc = _CMD_ENCODERS.get(m)
    if enc is None:
        enc = _CMD_ENCODERS[m] = cdr.CommandEncoder(m)
    return enc


def _clocks(topic, scan_sources, src, off, ln, log, pub) -> ClockSeries:
    n = off.size
    if n and ln.min() == ln.max() and int(ln[0]) in (12, 13, 14, 15):
        mat = _gather(scan_sources, src, off, int(ln[0]))
        if (mat[:, :2] == np.array([0, 1], np.uint8)).all():
            sec = np.ascontiguousarray(mat[:, 4:8]).view('<i4').ravel().astype(np.int64)
            return ClockSeries(topic, log, pub, sec * 1_000_000_000 +
                               _u32col(mat, 8).astype(np.int64))
    st = np.array([cdr.decode_clock(scan_sources[int(s)], int(o), int(o) + int(k))
                   for s, o, k in zip(src, off, ln)], dtype=np.int64)
    return ClockSeries(topic, log, pub, st)


_DECODERS = {'sensor_msgs/msg/JointState': _joint_states,
             'std_msgs/msg/Float64MultiArray': _f64_arrays,
             'rosgraph_msgs/msg/Clock': _clocks}


# ----------------------------------------------------------------------------- read_bag
def _norm(t: str) -> str:
    return t if t.startswith('/') else '/' + t


def _load_yaml_qos(text):
    try:
        q = _yaml(text) if text and text.strip() else []
        return q if isinstance(q, list) else []
    except yaml.YAMLError:
        return []


def read_bag(path, topics: Iterable[str] | None = None, *, decode: bool = True) -> BagData:
    """Read a rosbag2 MCAP bag (folder or .mcap file) into per-topic numpy series.

    ``topics``: names to read (default all); names not in the bag are listed in
    ``BagData.missing``. ``decode=False`` returns every topic as ``RawSeries``."""
    path = os.fspath(path)
    warn_list: list[str] = []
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
                warn_list.append(f'{path}: reading {len(files)} .mcap files not listed in '
                                 'metadata.yaml')
        if not files:
            raise BagReadError(f'{path}: no .mcap file in the bag folder')
    elif os.path.isfile(path):
        files = [path]
    else:
        raise BagReadError(f'{path}: no such bag folder or file')

    scans = [scan_mcap(f) for f in files]
    truncated = False
    for s in scans:
        if s.truncated:
            truncated = True
            msg = (f'{s.path}: truncated ({s.problem}; the writer was probably killed): '
                   f'read the {s.ch.size} complete messages before the cut')
            warn_list.append(msg)
            warnings.warn(msg, BagTruncatedWarning, stacklevel=2)
        if s.profile and s.profile != 'ros2':
            warn_list.append(f'{s.path}: MCAP profile {s.profile!r}, not ros2')
    # in-file rosbag2 metadata (last record of the last file that has one)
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
            conflicts = [(k, custom[k], v) for k, v in md['custom_data'].items()
                         if k in custom and str(custom[k]) != str(v)]
        custom.update(md['custom_data'])
    yaml_topics = {}
    for t in md.get('topics_with_message_count') or []:
        tm = (t or {}).get('topic_metadata') or {}
        if tm.get('name'):
            yaml_topics[tm['name']] = tm

    # collect per topic across files
    per_topic: dict[str, list] = {}
    infos: dict[str, TopicInfo] = {}
    for si, s in enumerate(scans):
        for cid, (topic, sid, enc, meta) in s.channels.items():
            sch = s.schemas.get(sid)
            tname = sch[0] if sch else (yaml_topics.get(topic, {}).get('type', ''))
            if topic not in infos:
                qos = _load_yaml_qos(meta.get('offered_qos_profiles'))
                if not qos and isinstance(yaml_topics.get(topic, {}).get(
                        'offered_qos_profiles'), list):
                    qos = yaml_topics[topic]['offered_qos_profiles']
                infos[topic] = TopicInfo(
                    topic, tname, 0, enc, qos,
                    meta.get('topic_type_hash', yaml_topics.get(topic, {}).get(
                        'type_description_hash', '')),
                    sch[2].decode('utf-8', 'replace') if sch else '',
                    sch[1] if sch else '')
            per_topic.setdefault(topic, []).append((si, cid))
    for topic in yaml_topics:
        if topic not in infos:
            tm = yaml_topics[topic]
            infos[topic] = TopicInfo(topic, tm.get('type', ''), 0,
                                     tm.get('serialization_format', 'cdr'),
                                     tm.get('offered_qos_profiles') or [],
                                     tm.get('type_description_hash', ''))
    wanted = None if topics is None else [_norm(t) for t in topics]
    missing = [] if wanted is None else [t for t in wanted if t not in infos]
    if missing:
        warn_list.append(f'{path}: topics not in the bag: {missing}')

    series = {}
    for topic, info in infos.items():
        refs = per_topic.get(topic, [])
        parts = []
        for si, cid in refs:
            s = scans[si]
            sel = np.flatnonzero(s.ch == cid)
            parts.append((si, sel))
        info.count = int(sum(p[1].size for p in parts))
        if wanted is not None and topic not in wanted:
            continue
        # unify sources across files
        sources, src_l, off_l, ln_l, log_l, pub_l = [], [], [], [], [], []
        for si, sel in parts:
            s = scans[si]
            base = len(sources)
            sources.extend(s.sources)
            src_l.append(s.src[sel].astype(np.int64) + base)
            off_l.append(s.off[sel])
            ln_l.append(s.ln[sel])
            log_l.append(s.log[sel])
            pub_l.append(s.pub[sel])
        cat = (lambda lst: np.concatenate(lst) if lst else np.zeros(0, dtype=np.int64))
        src, off, ln, log, pub = (cat(src_l), cat(off_l), cat(ln_l), cat(log_l), cat(pub_l))
        dec = _DECODERS.get(info.type) if decode else None
        try:
            if dec is not None and info.serialization_format == 'cdr':
                series[topic] = dec(topic, sources, src, off, ln, log, pub)
                continue
        except cdr.CdrError as e:
            raise BagReadError(f'{path}: topic {topic}: payload does not parse as '
                               f'{info.type}: {e}') from None
        payloads = [bytes(sources[int(a)][int(o):int(o) + int(k)])
                    for a, o, k in zip(src, off, ln)]
        series[topic] = RawSeries(topic, info.type, log, pub, payloads, info.definition)
    for k, _, _ in conflicts:
        warn_list.append(f'{path}: custom_data[{k!r}] of metadata.yaml differs from the in-file '
                         f'rosbag2 metadata record of {os.path.basename(last[0])}: '
                         'the metadata.yaml value is used')
    return BagData(path, files, md, custom, infos, series, missing, warn_list, truncated,
                   custom_data_conflicts=conflicts,
                   custom_data_record=os.path.basename(last[0]) if last else '')
