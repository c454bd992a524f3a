"""Walking one MCAP file without a library: ``scan_mcap`` reads its records with ``struct`` (one
loop iteration per message) into an :class:`McapScan` of schemas, channels and every message's
(channel, times, payload offset); chunks found by their index, else by walking the data section;
zstd and lz4 chunks decompressed; a file cut short (no footer) is salvaged up to the cut.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .mcap_format import _MSG, _REC, _U16, _U32, _U64, MAGIC


_CHUNK_HEAD = struct.Struct('<QQQI')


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
    schemas: dict = field(default_factory=dict)  # id -> (name, encoding, data bytes)
    channels: dict = field(default_factory=dict)  # id -> (topic, schema_id, encoding, meta)
    metadata: list = field(default_factory=list)  # [(name, {k: v})]
    statistics: tuple | None = None
    sources: list = field(default_factory=list)  # [bytes-like]
    # the message columns, (N,) each, set by the scan (_Scan.result; an empty file: size 0)
    ch: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    log: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pub: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    seq: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    off: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ln: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    src: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))
    truncated: bool = False
    problem: str = ''

    def payload(self, i: int) -> bytes:
        o = int(self.off[i])
        return bytes(self.sources[int(self.src[i])][o : o + int(self.ln[i])])


def _rd_str(b, p):
    (n,) = _U32.unpack_from(b, p)
    p += 4
    return bytes(b[p : p + n]).decode('utf-8'), p + n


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
                from compression import zstd  # type: ignore[import-not-found]  # Python 3.14
            except ImportError:
                try:
                    from backports import zstd
                except ImportError:
                    raise BagReadError(
                        f'{path}: zstd-compressed chunks need the `zstandard` package'
                    ) from None
            return zstd.decompress(data)
    if compression == 'lz4':
        try:
            import lz4.frame
        except ImportError:
            raise BagReadError(f'{path}: lz4-compressed chunks need the `lz4` package') from None
        return lz4.frame.decompress(data)
    raise BagReadError(f'{path}: unsupported chunk compression {compression!r}')


def scan_mcap(path: str) -> McapScan:
    """Walk every record of one .mcap file (tolerating a cut at the end)."""
    try:
        with open(path, 'rb') as f:
            buf = f.read()
    except OSError as e:
        raise BagReadError(f'{path}: cannot read: {e}') from None
    size = len(buf)
    if size < 8 or buf[:8] != MAGIC:
        raise BagReadError(f'{path}: not an MCAP file (leading magic missing; {size} bytes)')
    scan = _Scan(path, buf)
    scan.top_level()
    return scan.result(scan.chunk_messages())


class _Scan:
    """One walk of a file's bytes (:func:`scan_mcap`): the records at top level, then the
    messages inside the chunks (by their indexes when the file is finalized, else by walking
    them), gathered into the columns of an :class:`McapScan`."""

    def __init__(self, path, buf):
        self.path, self.buf, self.size = path, buf, len(buf)
        self.finalized = self.size >= 16 and buf[-8:] == MAGIC
        self.res = McapScan(path=path)
        self.res.sources = [buf]
        self.chs, self.logs, self.pubs, self.seqs, self.offs, self.lns = [], [], [], [], [], []
        self.src_marks = [(0, 0)]  # (first message index, source id)
        self.dec = None  # the decompressed chunks, one buffer (source 1)
        self.chunks = []
        self.data_end = False

    def cut(self, where, msg):
        if self.finalized:
            raise BagReadError(
                f'{self.path}: corrupted: {msg} at byte {where} (file has its '
                'trailing magic, so this is not a truncation)'
            )
        self.res.truncated = True
        self.res.problem = f'{msg} at byte {where} of {self.size}'

    def records(self, b, p, end, top_level):
        """Walk the records of b[p:end]; returns (position reached, ok)."""
        res, path = self.res, self.path
        unpack_rec = _REC.unpack_from
        unpack_msg = _MSG.unpack_from
        ch_a, lo_a, pu_a, se_a, of_a, ln_a = (
            self.chs.append,
            self.logs.append,
            self.pubs.append,
            self.seqs.append,
            self.offs.append,
            self.lns.append,
        )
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
                    res.schemas.setdefault(sid, (name, enc, bytes(b[r + 4 : r + 4 + dl])))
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
                    (mc,) = _U64.unpack_from(b, body)
                    res.statistics = (mc,)
                elif op == 6 and top_level:
                    self.chunk(body, q)
                elif op == 7 and top_level:
                    chunks = self.chunks
                    if chunks and chunks[-1]['index'] is not None:
                        (cid,) = _U16.unpack_from(b, body)
                        (nb,) = _U32.unpack_from(b, body + 2)
                        chunks[-1]['index'][cid] = np.frombuffer(
                            b, dtype='<u8', count=(nb // 16) * 2, offset=body + 6
                        )
                elif op == 2 and top_level:
                    return q, True
                elif op in (7, 8, 9, 10, 13, 14, 15) or op >= 0x80:
                    if op == 15:
                        self.data_end = True
                else:
                    raise BagReadError(f'{path}: corrupted: invalid record opcode 0x{op:02x} at byte {p}')
            except struct.error as e:
                raise BagReadError(f'{path}: corrupted record (opcode 0x{op:02x}) at byte {p}: {e}') from None
            p = q
        return p, True

    def chunk(self, body, q):
        """A chunk record at top level: checked (CRC, size), decompressed into the second
        source when compressed, and queued for chunk_messages."""
        buf, path = self.buf, self.path
        start, end_t, usize, crc = _CHUNK_HEAD.unpack_from(buf, body)
        comp, r = _rd_str(buf, body + 28)
        (rlen,) = _U64.unpack_from(buf, r)
        rs = r + 8
        if rs + rlen > q:
            raise BagReadError(f'{path}: corrupted chunk at byte {body - 9}')
        if comp == '':
            data_src, a, b_end, sid = buf, rs, rs + rlen, 0
            if crc and zlib.crc32(memoryview(buf)[rs : rs + rlen]) != crc:
                raise BagReadError(f'{path}: corrupted: chunk at byte {body - 9} fails its CRC check')
        else:
            data = _decompress(path, comp, bytes(buf[rs : rs + rlen]), usize)
            if len(data) != usize or (crc and zlib.crc32(data) != crc):
                raise BagReadError(
                    f'{path}: corrupted: compressed chunk at byte {body - 9} fails its size/CRC check'
                )
            if self.dec is None:
                self.dec = bytearray()
            a = len(self.dec)
            self.dec.extend(data)
            data_src, b_end, sid = self.dec, len(self.dec), 1
        self.chunks.append({'src': data_src, 'a': a, 'b': b_end, 'sid': sid, 'index': {}, 'pos': body - 9})

    def top_level(self):
        """The records outside chunks, up to the footer or where the file was cut."""
        buf, size = self.buf, self.size
        p = 8
        while p < size:
            if p + 9 > size:
                self.cut(p, 'incomplete record header')
                break
            op = buf[p]
            _, ln = _REC.unpack_from(buf, p)
            q = p + 9 + ln
            if q > size:
                if op == 6 and not self.finalized:
                    self.chunks.append({'salvage': p, 'index': None})
                self.cut(p, f'record (opcode 0x{op:02x}, {ln} bytes) runs past the end of the file')
                break
            p2, ok = self.records(buf, p, q, True)
            if not ok:
                self.cut(p, 'incomplete record')
                break
            if buf[p] == 2:  # footer
                p = q
                break
            p = q
        else:
            if not self.finalized:
                self.cut(size, 'file ends without footer')
        if not self.res.truncated and p + 8 != size and not self.finalized:
            self.cut(p, 'no trailing magic')
        if self.dec is not None:
            self.res.sources.append(self.dec)

    def chunk_messages(self):
        """The chunks' messages: from the message indexes (numpy, the columns returned) when
        the file is finalized and they account for every message, else by walking each chunk
        into the lists (None returned)."""
        res, chunks = self.res, self.chunks
        n_top = len(self.chs)
        fast = None
        if (
            self.finalized
            and self.data_end
            and res.statistics is not None
            and chunks
            and all(c['index'] for c in chunks)
        ):
            fast = _chunks_from_index(chunks, set(res.channels))
            if fast is not None and fast[0].size + n_top != res.statistics[0]:
                fast = None
        if fast is None:
            for c in chunks:
                if 'salvage' in c:
                    salvage_chunk(self.buf, c['salvage'], self.size, self.chs, self.src_marks, self.records)
                    continue
                self.src_marks.append((len(self.chs), c['sid']))
                pos, ok = self.records(c['src'], c['a'], c['b'], False)
                if not ok:
                    raise BagReadError(
                        f'{self.path}: corrupted: record inside the chunk at byte '
                        f'{c["pos"]} runs past the chunk end'
                    )
                self.src_marks.append((len(self.chs), 0))
        return fast

    def result(self, fast):
        res = self.res
        n = len(self.chs)
        res.ch = np.array(self.chs, dtype=np.int64)
        res.log = np.array(self.logs, dtype=np.int64)
        res.pub = np.array(self.pubs, dtype=np.int64)
        res.seq = np.array(self.seqs, dtype=np.int64)
        res.off = np.array(self.offs, dtype=np.int64)
        res.ln = np.array(self.lns, dtype=np.int64)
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
        marks = self.src_marks
        for (i0, sid), (i1, _) in zip(marks, marks[1:] + [(n, 0)]):
            if sid:
                src[i0:i1] = sid
        res.src = src
        return res


_HDR_COLS = np.arange(31, dtype=np.int64)


def _chunks_from_index(chunks, channel_ids):
    """Message records of finalized chunks located through their Message Index records,
    decoded with numpy (no per-message Python). None if anything does not check out (the
    caller then walks the chunks record by record)."""
    out: list[list[np.ndarray]] = [[], [], [], [], [], [], []]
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


def salvage_chunk(
    buf: bytes | memoryview,
    p: int,
    size: int,
    chs: list[Any],
    src_marks: list[tuple[int, int]],
    scan_records: Callable[..., Any],
) -> None:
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
