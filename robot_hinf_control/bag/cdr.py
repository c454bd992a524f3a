"""Hand-written CDR (XCDR1, little endian) encoders and decoders for the contract's messages.

Payloads start with the 4-byte encapsulation header ``00 01 00 00`` (CDR_LE), as rmw_fastrtps
puts on the wire; alignment is relative to the byte after that header and padding bytes are
zeros. Encoders produce the exact length (no trailing bytes beyond the last field), which is
what ``rosbags`` and the MCAP readers accept; rclpy's ``serialize_message`` may return extra
bytes (its size estimate), see ``test/test_bag_io.py``.

Single-message encoders: ``encode_joint_state``, ``encode_float64_multiarray``,
``encode_clock``. Vectorized encoders return an (N, L) uint8 array, one payload per row:
``encode_joint_states``, ``encode_float64_multiarrays``, ``encode_clocks``.
Decoders: ``decode_joint_state`` (one message, any layout), ``decode_joint_states_fixed``
(rows of equal layout, vectorized), ``decode_float64_multiarray``.
"""
from __future__ import annotations

import struct
from typing import Sequence

import numpy as np

__all__ = ['CDR_LE_HEADER', 'encode_joint_state', 'encode_float64_multiarray', 'encode_clock',
           'encode_joint_states', 'encode_float64_multiarrays', 'encode_clocks',
           'decode_joint_state', 'decode_float64_multiarray', 'decode_clock',
           'joint_state_layout', 'CdrError', 'split_stamp']

CDR_LE_HEADER = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_I32U32 = struct.Struct('<iI')


class CdrError(ValueError):
    """A payload does not parse as the expected message type."""


def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """Nanoseconds -> (sec, nanosec) as builtin_interfaces/Time (nanosec in [0, 1e9))."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return sec, nsec


class _Buf:
    """Tiny CDR writer; offsets are relative to the end of the encapsulation header."""

    __slots__ = ('b', 'pad')

    def __init__(self, pad: bytes = b'\x00'):
        self.b = bytearray(CDR_LE_HEADER)
        self.pad = pad

    def align(self, n: int) -> None:
        pad = (-(len(self.b) - 4)) % n
        if pad:
            self.b += self.pad * pad

    def u32(self, v: int) -> None:
        self.align(4)
        self.b += _U32.pack(v)

    def string(self, s: str) -> None:
        data = s.encode('utf-8')
        self.u32(len(data) + 1)
        self.b += data + b'\x00'

    def f64seq(self, values) -> None:
        arr = np.ascontiguousarray(values, dtype='<f8').ravel()
        self.u32(arr.size)
        if arr.size:
            self.align(8)
            self.b += arr.tobytes()


def _header_prefix(sec: int, nsec: int, frame_id: str, pad: bytes = b'\x00') -> _Buf:
    w = _Buf(pad)
    w.b += _I32U32.pack(sec, nsec)
    w.string(frame_id)
    return w


def encode_joint_state(stamp_ns: int, names: Sequence[str], position=(), velocity=(),
                       effort=(), frame_id: str = '', *, _pad: bytes = b'\x00') -> bytes:
    """sensor_msgs/msg/JointState -> exact CDR payload bytes.

    (``_pad`` is the alignment padding byte, for tests that mask padding out.)"""
    w = _header_prefix(*split_stamp(stamp_ns), frame_id, _pad)
    w.u32(len(names))
    for n in names:
        w.string(n)
    w.f64seq(position)
    w.f64seq(velocity)
    w.f64seq(effort)
    return bytes(w.b)


def encode_float64_multiarray(values, *, _pad: bytes = b'\x00') -> bytes:
    """std_msgs/msg/Float64MultiArray with an empty layout (the ros2_controllers convention)."""
    w = _Buf(_pad)
    w.u32(0)   # layout.dim: empty sequence
    w.u32(0)   # layout.data_offset
    w.f64seq(values)
    return bytes(w.b)


def encode_clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/msg/Clock -> exact CDR payload bytes."""
    return CDR_LE_HEADER + _I32U32.pack(*split_stamp(stamp_ns))


# ----------------------------------------------------------------------------- vectorized
def _stamp_arrays(stamps_ns) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(stamps_ns, dtype=np.int64)
    sec = np.floor_divide(s, 1_000_000_000)
    nsec = s - sec * 1_000_000_000
    return sec.astype('<i4'), nsec.astype('<u4')


def _as_2d(a, n_msgs: int, name: str) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.asarray(a, dtype='<f8')
    if arr.ndim == 1 and n_msgs == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[0] != n_msgs:
        raise ValueError(f'{name} must have shape (N, n) with N = {n_msgs}, got {arr.shape}')
    return arr


def joint_state_layout(names: Sequence[str], n_pos: int, n_vel: int, n_eff: int,
                       frame_id: str = '') -> tuple[bytes, dict]:
    """Template bytes of a JointState with zero stamp/values and the byte offsets of its
    fields (absolute, including the 4-byte encapsulation header)."""
    proto = encode_joint_state(0, names, np.zeros(n_pos), np.zeros(n_vel), np.zeros(n_eff),
                               frame_id)
    # walk the prototype to find the offsets
    off = {}
    p = 12  # encapsulation header (4) + stamp (8)
    (flen,) = _U32.unpack_from(proto, p)
    p += 4 + flen
    p += (-(p - 4)) % 4
    (nn,) = _U32.unpack_from(proto, p)
    p += 4
    for _ in range(nn):
        p += (-(p - 4)) % 4
        (sl,) = _U32.unpack_from(proto, p)
        p += 4 + sl
    for key, count in (('position', n_pos), ('velocity', n_vel), ('effort', n_eff)):
        p += (-(p - 4)) % 4
        p += 4
        if count:
            p += (-(p - 4)) % 8
        off[key] = p
        p += 8 * count
    assert p == len(proto), (p, len(proto))
    return proto, off


def encode_joint_states(stamps_ns, names: Sequence[str], position=None, velocity=None,
                        effort=None, frame_id: str = '') -> np.ndarray:
    """N JointState payloads of one layout at once -> (N, L) uint8 array (row i = message i).

    ``position``, ``velocity``, ``effort``: (N, n_i) arrays or None (empty field)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).ravel()
    n = stamps.size
    arrays = {k: _as_2d(v, n, k) for k, v in
              (('position', position), ('velocity', velocity), ('effort', effort))}
    counts = {k: (0 if v is None else v.shape[1]) for k, v in arrays.items()}
    proto, off = joint_state_layout(names, counts['position'], counts['velocity'],
                                    counts['effort'], frame_id)
    out = np.empty((n, len(proto)), dtype=np.uint8)
    out[:] = np.frombuffer(proto, dtype=np.uint8)
    sec, nsec = _stamp_arrays(stamps)
    out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    for k, arr in arrays.items():
        if arr is not None and arr.shape[1]:
            o = off[k]
            out[:, o:o + 8 * arr.shape[1]] = np.ascontiguousarray(arr).view(np.uint8)
    return out


def encode_float64_multiarrays(values) -> np.ndarray:
    """N Float64MultiArray payloads (empty layout) -> (N, L) uint8 array."""
    arr = np.ascontiguousarray(values, dtype='<f8')
    if arr.ndim != 2:
        raise ValueError(f'values must be (N, n), got {arr.shape}')
    n, m = arr.shape
    proto = encode_float64_multiarray(np.zeros(m))
    out = np.empty((n, len(proto)), dtype=np.uint8)
    out[:] = np.frombuffer(proto, dtype=np.uint8)
    if m:
        out[:, len(proto) - 8 * m:] = arr.view(np.uint8)
    return out


def encode_clocks(stamps_ns) -> np.ndarray:
    """N rosgraph_msgs/Clock payloads -> (N, 12) uint8 array."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).ravel()
    n = stamps.size
    out = np.empty((n, 12), dtype=np.uint8)
    out[:, :4] = np.frombuffer(CDR_LE_HEADER, dtype=np.uint8)
    sec, nsec = _stamp_arrays(stamps)
    out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    return out


# ----------------------------------------------------------------------------- decoders
class _Reader:
    """Minimal CDR reader used by the per-message (any layout) decoders."""

    __slots__ = ('b', 'p', 'end', 'base', 'le')

    def __init__(self, b, start=0, end=None):
        if end is None:
            end = len(b)
        if end - start < 4:
            raise CdrError('payload shorter than the CDR encapsulation header')
        if b[start] != 0 or b[start + 1] not in (0, 1):
            raise CdrError(f'unsupported CDR encapsulation {bytes(b[start:start + 4]).hex()}')
        self.b, self.le = b, b[start + 1] == 1
        self.base = start + 4
        self.p = self.base
        self.end = end

    def _align(self, n):
        self.p += (-(self.p - self.base)) % n

    def u32(self):
        self._align(4)
        if self.p + 4 > self.end:
            raise CdrError('payload too short (uint32)')
        v = struct.unpack_from('<I' if self.le else '>I', self.b, self.p)[0]
        self.p += 4
        return v

    def i32(self):
        self._align(4)
        if self.p + 4 > self.end:
            raise CdrError('payload too short (int32)')
        v = struct.unpack_from('<i' if self.le else '>i', self.b, self.p)[0]
        self.p += 4
        return v

    def string(self):
        n = self.u32()
        if n == 0 or self.p + n > self.end:
            raise CdrError('bad string length')
        s = bytes(self.b[self.p:self.p + n - 1]).decode('utf-8', 'replace')
        self.p += n
        return s

    def f64seq(self):
        n = self.u32()
        if n:
            self._align(8)
        if self.p + 8 * n > self.end:
            raise CdrError('payload too short (float64[])')
        a = np.frombuffer(self.b, dtype='<f8' if self.le else '>f8', count=n, offset=self.p)
        self.p += 8 * n
        return a.astype(np.float64)


def decode_joint_state(b, start=0, end=None):
    """One JointState payload -> (stamp_ns, frame_id, names, position, velocity, effort)."""
    r = _Reader(b, start, end)
    sec = r.i32()
    nsec = r.u32()
    frame = r.string()
    names = [r.string() for _ in range(r.u32())]
    pos = r.f64seq()
    vel = r.f64seq()
    eff = r.f64seq()
    return sec * 1_000_000_000 + nsec, frame, names, pos, vel, eff


def decode_float64_multiarray(b, start=0, end=None) -> np.ndarray:
    """One Float64MultiArray payload -> data (layout ignored)."""
    r = _Reader(b, start, end)
    for _ in range(r.u32()):  # layout.dim[]: label, size, stride
        r.string()
        r.u32()
        r.u32()
    r.u32()  # data_offset
    return r.f64seq()


def decode_clock(b, start=0, end=None) -> int:
    r = _Reader(b, start, end)
    sec = r.i32()
    return sec * 1_000_000_000 + r.u32()
