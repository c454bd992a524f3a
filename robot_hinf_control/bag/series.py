"""The decoded series of one topic (``JointStateSeries``, ``Float64ArraySeries``,
``ClockSeries``, ``RawSeries``) and their vectorized decoders: the payloads of a topic whose
messages all have one layout are gathered into an (N, L) byte matrix and the fields are numpy
views of its columns; other topics fall back to a per-message CDR parser.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import cdr
from .mcap_format import _U32


_GATHER_BLOCK = 1 << 16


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

    def __len__(self) -> int:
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

    def __len__(self) -> int:
        return int(self.log_time_ns.size)


@dataclass
class ClockSeries:
    topic: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    stamps_ns: np.ndarray

    def __len__(self) -> int:
        return int(self.log_time_ns.size)


@dataclass
class RawSeries:
    topic: str
    type: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    payloads: list
    definition: str = ''

    def __len__(self) -> int:
        return len(self.payloads)

    def decode(self) -> list:
        """Decode every payload with mcap-ros2-support (from the bag's schema text)."""
        from mcap.records import Schema
        from mcap_ros2.decoder import DecoderFactory

        dec = DecoderFactory().decoder_for(
            'cdr', Schema(id=1, name=self.type, encoding='ros2msg', data=self.definition.encode())
        )
        if dec is None:  # ros2msg schemas always decode; say so if that ever changes
            raise ValueError(f'no CDR decoder for {self.type}')
        return [dec(p) for p in self.payloads]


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
                view = np.lib.stride_tricks.as_strided(
                    arr[o0:], shape=(k, length), strides=(step, 1), writeable=False
                )
                if contiguous:
                    out[a:b] = view
                else:
                    out[rows[a:b]] = view
                done[a:b] = True
            rest = np.flatnonzero(~done)
        else:
            rest = np.arange(o.size)
        for a in range(0, rest.size, _GATHER_BLOCK):
            r = rest[a : a + _GATHER_BLOCK]
            out[rows[r]] = arr[o[r][:, None] + cols]
    return out


def _u32col(mat, o):
    return np.ascontiguousarray(mat[:, o : o + 4]).view('<u4').ravel()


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
            same = (mat[:, :2] == mat[0, :2]).all() and (mat[:, 12:prefix_end] == mat[0, 12:prefix_end]).all()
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
                arrs.append(np.ascontiguousarray(mat[:, do : do + 8 * cnt]).view('<f8').reshape(n, cnt))
            return JointStateSeries(
                topic, log, pub, sec * 1_000_000_000 + nsec, names, arrs[0], arrs[1], arrs[2], frame
            )
    # per-message fallback (any layout, either endianness)
    stamps = np.empty(n, dtype=np.int64)
    names_pm: list[Any] = []
    vals: tuple[list[Any], list[Any], list[Any]] = ([], [], [])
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
            m[i, : a.size] = a
        mats.append(m)
    constant = all(x == names_pm[0] for x in names_pm) if names_pm else True
    names = names_pm[0] if names_pm else []
    if not constant:
        names = max(names_pm, key=len)
    return JointStateSeries(
        topic, log, pub, stamps, list(names), mats[0], mats[1], mats[2], frame, None if constant else names_pm
    )


def _f64_arrays(topic, scan_sources, src, off, ln, log, pub) -> Float64ArraySeries:
    n = off.size
    if n and ln.min() == ln.max():
        L = int(ln[0])
        mat = _gather(scan_sources, src, off, L)
        if L >= 16 and (mat[:, :2] == np.array([0, 1], np.uint8)).all() and not _u32col(mat, 4).any():
            cnt = _u32col(mat, 12)
            m = int(cnt[0])
            if (cnt == m).all() and (L == 20 + 8 * m or (m == 0 and L == 16)):
                data = np.ascontiguousarray(mat[:, 20 : 20 + 8 * m]).view('<f8').reshape(n, m)
                return Float64ArraySeries(topic, log, pub, data)
        for m in range(1, 65):  # stamped commands (cdr.CommandEncoder) of m joints
            enc = _command_encoder(m)
            if enc.length > L:
                break
            if enc.length == L and enc.matches(mat).all():
                data = np.ascontiguousarray(mat[:, L - 8 * m :]).view('<f8').reshape(n, m)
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
        data[i, : r.size] = r
    answered = None
    if n and any(a is not None for a in stamps):
        answered = np.array([-1 if a is None else a for a in stamps], dtype=np.int64)
    return Float64ArraySeries(topic, log, pub, data, answered)


_CMD_ENCODERS: dict[int, cdr.CommandEncoder] = {}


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
            return ClockSeries(topic, log, pub, sec * 1_000_000_000 + _u32col(mat, 8).astype(np.int64))
    st = np.array(
        [cdr.decode_clock(scan_sources[int(s)], int(o), int(o) + int(k)) for s, o, k in zip(src, off, ln)],
        dtype=np.int64,
    )
    return ClockSeries(topic, log, pub, st)


_DECODERS = {
    'sensor_msgs/msg/JointState': _joint_states,
    'std_msgs/msg/Float64MultiArray': _f64_arrays,
    'rosgraph_msgs/msg/Clock': _clocks,
}
