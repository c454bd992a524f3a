"""Hand-written CDR (XCDR1, little endian) encoders and decoders for the contract's messages.

The one CDR codec of the package: the bag writer/reader and the offline runner use it, and so do
the rclpy nodes (``sim_node``, ``controller_node``), whose 1 kHz loops take and publish
serialized bytes and never build Python message objects (that alone costs ~40 us per JointState
in rclpy). No rclpy import here.

Payloads start with the 4-byte encapsulation header ``00 01 00 00`` (CDR_LE), as rmw_fastrtps
puts on the wire; alignment is relative to the byte after that header, padding bytes are zeros
and an empty sequence gets no alignment for its (absent) elements. Encoders produce the exact
length (no trailing bytes beyond the last field), which is what ``rosbags`` and the MCAP readers
accept; rclpy's ``serialize_message`` may return extra bytes (its size estimate), see
``test/test_bag_io.py``. Decoders accept any valid payload of either endianness (trailing
padding ignored) and raise :class:`CdrError` on a truncated or malformed one.

Single-message encoders: ``encode_joint_state``, ``encode_float64_multiarray``,
``encode_clock``, ``encode_diagnostic_array``. Vectorized encoders return an (N, L) uint8
array, one payload per row: ``encode_joint_states``, ``encode_float64_multiarrays``,
``encode_clocks``. :class:`JointStateEncoder`: one fixed layout (names, array lengths,
frame_id) as a template, for the hot loops: ``encode`` packs stamp and values into it,
``decode`` is the fast path of the decoder for payloads of exactly that layout.
Decoders: ``decode_joint_state`` (one message, any layout; frame_id and names list),
``decode_joint_state_arrays`` (the same parse; names as a tuple, no frame_id, strict UTF-8:
what the controller validates), ``decode_float64_multiarray``, ``decode_clock``; the bag
reader decodes rows of one layout vectorized itself.
"""

from __future__ import annotations

import struct
from typing import Any, Sequence

import numpy as np

from .._types import ArrayLike, FloatArray, IntArray

#: what the decoders read: a payload, or a buffer of several (``b[start:end]``)
Buffer = bytes | bytearray | memoryview

__all__ = [
    'CDR_LE_HEADER',
    'encode_joint_state',
    'encode_float64_multiarray',
    'encode_clock',
    'encode_diagnostic_array',
    'encode_joint_states',
    'encode_float64_multiarrays',
    'encode_clocks',
    'JointStateEncoder',
    'decode_joint_state',
    'decode_joint_state_arrays',
    'decode_float64_multiarray',
    'decode_clock',
    'joint_state_layout',
    'CdrError',
    'split_stamp',
    'CommandEncoder',
    'decode_command',
]

CDR_LE_HEADER = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_I32U32 = struct.Struct('<iI')
_NS = 1_000_000_000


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

    def f64seq(self, values: ArrayLike) -> None:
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


def encode_joint_state(
    stamp_ns: int,
    names: Sequence[str],
    position: ArrayLike = (),
    velocity: ArrayLike = (),
    effort: ArrayLike = (),
    frame_id: str = '',
    *,
    _pad: bytes = b'\x00',
) -> bytes:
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


_F64MA_HEAD = CDR_LE_HEADER + bytes(8)  # empty layout.dim, layout.data_offset 0
_F64MA_EMPTY = _F64MA_HEAD + _U32.pack(0)


def encode_float64_multiarray(values: np.ndarray | Sequence[float], *, _pad: bytes = b'\x00') -> bytes:
    """std_msgs/msg/Float64MultiArray with an empty layout (the ros2_controllers convention).

    ``values``: a numpy array (any shape, flattened) or a flat sequence of numbers."""
    if isinstance(values, np.ndarray):
        data = np.ascontiguousarray(values, dtype='<f8').ravel().tobytes()
        n = len(data) >> 3
    else:
        try:
            n = len(values)
            data = struct.pack(f'<{n}d', *values)
        except (TypeError, struct.error):
            data = np.ascontiguousarray(values, dtype='<f8').ravel().tobytes()
            n = len(data) >> 3
    if not n:
        return _F64MA_EMPTY
    return _F64MA_HEAD + _U32.pack(n) + _pad * 4 + data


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


def joint_state_layout(
    names: Sequence[str], n_pos: int, n_vel: int, n_eff: int, frame_id: str = ''
) -> tuple[bytes, dict]:
    """Template bytes of a JointState with zero stamp/values and the byte offsets of its
    fields (absolute, including the 4-byte encapsulation header)."""
    proto = encode_joint_state(0, names, np.zeros(n_pos), np.zeros(n_vel), np.zeros(n_eff), frame_id)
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


def encode_joint_states(
    stamps_ns: ArrayLike,
    names: Sequence[str],
    position: ArrayLike | None = None,
    velocity: ArrayLike | None = None,
    effort: ArrayLike | None = None,
    frame_id: str = '',
) -> np.ndarray:
    """N JointState payloads of one layout at once -> (N, L) uint8 array (row i = message i).

    ``position``, ``velocity``, ``effort``: (N, n_i) arrays or None (empty field)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).ravel()
    n = stamps.size
    arrays = {
        k: _as_2d(v, n, k) for k, v in (('position', position), ('velocity', velocity), ('effort', effort))
    }
    counts = {k: (0 if v is None else v.shape[1]) for k, v in arrays.items()}
    proto, off = joint_state_layout(names, counts['position'], counts['velocity'], counts['effort'], frame_id)
    out = np.empty((n, len(proto)), dtype=np.uint8)
    out[:] = np.frombuffer(proto, dtype=np.uint8)
    sec, nsec = _stamp_arrays(stamps)
    out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    for k, arr in arrays.items():
        if arr is not None and arr.shape[1]:
            o = off[k]
            out[:, o : o + 8 * arr.shape[1]] = np.ascontiguousarray(arr).view(np.uint8)
    return out


def encode_float64_multiarrays(values: ArrayLike) -> np.ndarray:
    """N Float64MultiArray payloads (empty layout) -> (N, L) uint8 array."""
    arr = np.ascontiguousarray(values, dtype='<f8')
    if arr.ndim != 2:
        raise ValueError(f'values must be (N, n), got {arr.shape}')
    n, m = arr.shape
    proto = encode_float64_multiarray(np.zeros(m))
    out = np.empty((n, len(proto)), dtype=np.uint8)
    out[:] = np.frombuffer(proto, dtype=np.uint8)
    if m:
        out[:, len(proto) - 8 * m :] = arr.view(np.uint8)
    return out


def encode_clocks(stamps_ns: ArrayLike) -> np.ndarray:
    """N rosgraph_msgs/Clock payloads -> (N, 12) uint8 array."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).ravel()
    n = stamps.size
    out = np.empty((n, 12), dtype=np.uint8)
    out[:, :4] = np.frombuffer(CDR_LE_HEADER, dtype=np.uint8)
    sec, nsec = _stamp_arrays(stamps)
    out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    return out


# ----------------------------------------------------------------------------- hot loops
# header.frame_id of the joint_states of a lockstep sim: "I wait for the answer to this state"
# (the controller's state_timeout then does not apply: a waiting sim has lost nothing)
LOCKSTEP_FRAME = 'lockstep'


class JointStateEncoder:
    """Fast JointState codec for a fixed name list and fixed array lengths (one template,
    ``pack_into``): what the 1 kHz node loops use.

    ``lengths`` = (n_position, n_velocity, n_effort), default all ``len(names)``.
    """

    def __init__(self, names: Sequence[str], lengths: Sequence[int] | None = None, frame_id: str = ''):
        n = len(names)
        self.names = tuple(names)
        self.lengths = tuple(lengths) if lengths is not None else (n, n, n)
        n_pos, n_vel, n_eff = self.lengths
        tmpl = encode_joint_state(
            0, self.names, np.zeros(n_pos), np.zeros(n_vel), np.zeros(n_eff), frame_id=frame_id
        )
        self._template = bytearray(tmpl)
        # locate the fields: re-walk the layout (payload offsets; absolute = + 4)
        off = 8
        off += 4 + len(frame_id.encode()) + 1
        off += (-off) % 4 + 4
        for s in self.names:
            off += (-off) % 4
            off += 4 + len(s.encode()) + 1
        self._names_end = 4 + off
        self._names_block = bytes(tmpl[12 : self._names_end])
        self._offsets: list[tuple[int, struct.Struct, int] | None] = []
        counts = []
        for k in self.lengths:
            off += (-off) % 4 + 4
            counts.append((off, k))  # absolute offset of the count: off - 4 + 4
            if k:
                off += (-off) % 8
                self._offsets.append((off + 4, struct.Struct(f'<{k}d'), k))
                off += 8 * k
            else:
                self._offsets.append(None)
        assert off + 4 == len(tmpl), (off, len(tmpl))
        self._counts = tuple(counts)

    def decode(self, data: Buffer) -> tuple[Any, ...] | None:
        """Fast path of decode_joint_state_arrays for payloads with exactly this layout (names,
        array lengths, frame_id): (t_ns, position, velocity, effort), or None for any other
        layout (the caller then takes the general decoder)."""
        tmpl = self._template
        if not len(tmpl) <= len(data) < len(tmpl) + 8 or data[12 : self._names_end] != self._names_block:
            return None
        for o, k in self._counts:
            if _U32.unpack_from(data, o)[0] != k:
                return None
        sec, nsec = _I32U32.unpack_from(data, 4)
        out = [sec * _NS + nsec]
        for slot in self._offsets:
            out.append(np.array(slot[1].unpack_from(data, slot[0])) if slot is not None else np.zeros(0))
        return tuple(out)

    def encode(self, t_ns: int, *arrays: Sequence[float]) -> bytes:
        """Payload bytes for stamp t_ns and the arrays (position, velocity, effort), in order."""
        buf = self._template
        _I32U32.pack_into(buf, 4, int(t_ns // _NS), int(t_ns % _NS))
        for slot, a in zip(self._offsets, arrays):
            if slot is not None:
                slot[1].pack_into(buf, slot[0], *a)
        return bytes(buf)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def encode_diagnostic_array(
    stamp_ns: int, statuses: Sequence[tuple[int, str, str, str, dict[str, Any]]]
) -> bytes:
    """diagnostic_msgs/msg/DiagnosticArray -> exact CDR payload bytes (raw publishing: ~20 us
    instead of ~1 ms for building the Python message). ``statuses`` = [(level, name, message,
    hardware_id, {key: value})]; float values are written with ``%.6g``."""
    w = _header_prefix(*split_stamp(stamp_ns), '')
    w.u32(len(statuses))
    for level, name, message, hw, values in statuses:
        w.b.append(int(level) & 0xFF)
        w.string(name)
        w.string(message)
        w.string(hw)
        w.u32(len(values))
        for k, v in values.items():
            w.string(str(k))
            w.string(_fmt(v))
    return bytes(w.b)


# ----------------------------------------------------------------------------- decoders
_LE = (struct.Struct('<I'), struct.Struct('<iI'), np.dtype('<f8'))
_BE = (struct.Struct('>I'), struct.Struct('>iI'), np.dtype('>f8'))


def _open(b, start, end):
    """Check the encapsulation header; (structs of its endianness, payload base, end)."""
    if end is None:
        end = len(b)
    if end - start < 4:
        raise CdrError('payload shorter than the CDR encapsulation header')
    if b[start] != 0 or b[start + 1] not in (0, 1):
        raise CdrError(f'unsupported CDR encapsulation {bytes(b[start : start + 4]).hex()}')
    return (_LE if b[start + 1] == 1 else _BE), start + 4, end


def _decode_joint_state(b, start, end, errors):
    (u32, stamp, f8), base, end = _open(b, start, end)
    if base + 12 > end:
        raise CdrError('payload too short (header)')
    sec, nsec = stamp.unpack_from(b, base)
    p = base + 8
    strings = []
    nn = 0
    while True:  # frame_id, then the name count and the names
        p += (base - p) % 4
        if p + 4 > end:
            raise CdrError('payload too short (uint32)')
        (sl,) = u32.unpack_from(b, p)
        p += 4
        if sl == 0 or p + sl > end:
            raise CdrError('bad string length')
        strings.append(bytes(b[p : p + sl - 1]))
        p += sl
        if len(strings) == 1:
            p += (base - p) % 4
            if p + 4 > end:
                raise CdrError('payload too short (uint32)')
            (nn,) = u32.unpack_from(b, p)
            p += 4
            if 5 * nn > end - p:  # a name takes >= 5 bytes (length, NUL)
                raise CdrError('bad name count')
        if len(strings) > nn:
            break
    arrays = []
    for _ in range(3):
        p += (base - p) % 4
        if p + 4 > end:
            raise CdrError('payload too short (uint32)')
        (k,) = u32.unpack_from(b, p)
        p += 4
        if k:
            p += (base - p) % 8
            if p + 8 * k > end:
                raise CdrError('payload too short (float64[])')
            arrays.append(np.frombuffer(b, dtype=f8, count=k, offset=p).astype(np.float64))
            p += 8 * k
        else:
            arrays.append(np.zeros(0))
    try:
        frame = strings[0].decode('utf-8', 'replace')
        names = [s.decode('utf-8', errors) for s in strings[1:]]
    except UnicodeDecodeError as exc:
        raise CdrError(f'bad name encoding: {exc}') from None
    return sec * _NS + nsec, frame, names, arrays[0], arrays[1], arrays[2]


def decode_joint_state(
    b: Buffer, start: int = 0, end: int | None = None
) -> tuple[int, str, list[str], FloatArray, FloatArray, FloatArray]:
    """One JointState payload (``b[start:end]``) -> (stamp_ns, frame_id, names, position,
    velocity, effort); names a list, undecodable UTF-8 replaced, arrays float64 copies."""
    return _decode_joint_state(b, start, end, 'replace')


def decode_joint_state_arrays(
    b: Buffer, start: int = 0, end: int | None = None
) -> tuple[int, tuple[str, ...], FloatArray, FloatArray, FloatArray]:
    """One JointState payload -> (stamp_ns, names, position, velocity, effort): names a tuple
    (hashable, what the controller's StateMatcher keys on), a name that is not valid UTF-8 is a
    CdrError (a malformed message), frame_id not returned."""
    s, _frame, names, pos, vel, eff = _decode_joint_state(b, start, end, 'strict')
    return s, tuple(names), pos, vel, eff


_F64x2 = struct.Struct('<4xIII4x2d')  # the common case: CDR_LE, no dims, 2 values


def decode_float64_multiarray(b: Buffer, start: int = 0, end: int | None = None) -> FloatArray:
    """One Float64MultiArray payload -> data (float64 copy; layout ignored)."""
    return decode_command(b, start, end)[0]


def decode_command(b: Buffer, start: int = 0, end: int | None = None) -> tuple[FloatArray, int | None]:
    """One effort_commands payload -> (data, answered_ns): ``answered_ns`` is the stamp of the
    state the command answers when the first layout dimension is labelled
    ``stamp_ns:<int>`` (what our controller writes, see :class:`CommandEncoder`), else None."""
    if end is None:
        end = len(b)
    if end - start >= 36 and b[start + 1] == 1 and b[start] == 0:
        nd, _o, n, x, y = _F64x2.unpack_from(b, start)
        if n == 2 and nd == 0:
            return np.array((x, y)), None
        # the stamped layout of CommandEncoder(2): fixed offsets, no parsing
        if end - start == _CMD2_LEN and nd == 1 and b[start + 12 : start + 21] == COMMAND_STAMP_LABEL:
            try:
                answered = int(b[start + 21 : start + 21 + _CMD_DIGITS])
            except ValueError:
                answered = None
            if answered is not None:
                return np.array(_CMD2_DATA.unpack_from(b, start + _CMD2_LEN - 16)), answered
    (u32, _stamp, f8), base, end = _open(b, start, end)
    answered = None
    p = base
    if p + 4 > end:
        raise CdrError('payload too short (uint32)')
    (nd,) = u32.unpack_from(b, p)
    p += 4
    if 12 * nd > end - p:
        raise CdrError('bad dim count')
    for _ in range(nd):  # layout.dim[]: label, size, stride
        p += (base - p) % 4
        if p + 4 > end:
            raise CdrError('payload too short (uint32)')
        (sl,) = u32.unpack_from(b, p)
        p += 4
        if sl == 0 or p + sl > end:
            raise CdrError('bad string length')
        if (
            answered is None
            and sl > len(COMMAND_STAMP_LABEL)
            and bytes(b[p : p + len(COMMAND_STAMP_LABEL)]) == COMMAND_STAMP_LABEL
        ):
            try:
                answered = int(bytes(b[p + len(COMMAND_STAMP_LABEL) : p + sl - 1]))
            except ValueError:
                raise CdrError('bad stamp_ns label') from None
        p += sl
        p += (base - p) % 4
        p += 8
    p += (base - p) % 4
    p += 4  # data_offset
    if p + 4 > end:
        raise CdrError('payload too short (uint32)')
    (k,) = u32.unpack_from(b, p)
    p += 4
    if not k:
        return np.zeros(0), answered
    p += (base - p) % 8
    if p + 8 * k > end:
        raise CdrError('payload too short (float64[])')
    return np.frombuffer(b, dtype=f8, count=k, offset=p).astype(np.float64), answered


COMMAND_STAMP_LABEL = b'stamp_ns:'
_CMD_DIGITS = 19  # int64 nanoseconds, zero-padded: every command has the same length
_CMD2_LEN = 76  # CommandEncoder(2).length (checked in the tests)
_CMD2_DATA = struct.Struct('<2d')


class CommandEncoder:
    """effort_commands (std_msgs/Float64MultiArray) that say which state they answer.

    ``data`` holds one torque per actuated joint, as ros2_controllers'
    JointGroupEffortController expects (it reads ``data`` only). The layout has one dimension
    of size and stride n, labelled ``stamp_ns:<19 digits>`` with the header stamp of the
    joint_states the command was computed from: the sim applies the newest command and knows its
    lag exactly, and a bag pairs every command with its state by stamp even when the
    controller skipped states (docs/interfaces.md, "Time and pairing"). The label has a fixed
    width, so every payload of one controller has the same length (vectorized bag reading).
    """

    def __init__(self, n: int):
        self.n = int(n)
        w = _Buf()
        w.u32(1)
        w.string(COMMAND_STAMP_LABEL.decode() + '0' * _CMD_DIGITS)
        w.u32(self.n)
        w.u32(self.n)
        w.u32(0)  # data_offset
        w.f64seq(np.zeros(self.n))
        self._template = bytearray(w.b)
        self._label_at = 4 + 8 + len(COMMAND_STAMP_LABEL)
        self._data_at = len(w.b) - 8 * self.n
        self._pack = struct.Struct(f'<{self.n}d')
        self.length = len(w.b)

    def encode(self, answered_ns: int, values: Sequence[float]) -> bytes:
        buf = self._template
        t = int(answered_ns)
        if not -(10 ** (_CMD_DIGITS - 1)) < t < 10**_CMD_DIGITS:
            t = -1  # does not fit the label: answers no state (never state 0)
        digits = f'{t:0{_CMD_DIGITS}d}'
        buf[self._label_at : self._label_at + _CMD_DIGITS] = digits.encode()
        self._pack.pack_into(buf, self._data_at, *values)
        return bytes(buf)

    def stamps(self, mat: np.ndarray) -> IntArray:
        """answered_ns of an (N, length) uint8 matrix of payloads of this layout (bag reader)."""
        d = mat[:, self._label_at : self._label_at + _CMD_DIGITS]
        neg = d[:, 0] == ord('-')
        dd = d.astype(np.int64) - ord('0')
        dd[neg, 0] = 0
        out = np.zeros(mat.shape[0], dtype=np.int64)
        for j in range(_CMD_DIGITS):
            out = out * 10 + dd[:, j]
        return np.where(neg, -out, out)

    def matches(self, mat: np.ndarray) -> np.ndarray:
        """Rows of ``mat`` that have exactly this layout (everything but stamp and data)."""
        t = np.frombuffer(bytes(self._template), dtype=np.uint8)
        fixed = np.r_[0 : self._label_at, self._label_at + _CMD_DIGITS : self._data_at]
        return (mat[:, fixed] == t[fixed]).all(axis=1)


def decode_clock(b: Buffer, start: int = 0, end: int | None = None) -> int:
    """One rosgraph_msgs/Clock payload -> stamp_ns."""
    (_u32, stamp, _f8), base, end = _open(b, start, end)
    if base + 8 > end:
        raise CdrError('payload too short (Clock)')
    sec, nsec = stamp.unpack_from(b, base)
    return sec * _NS + nsec
