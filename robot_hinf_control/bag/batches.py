"""Batch writes as arrays: N messages of several topics turned into MCAP Message records,
merged by log time and cut into chunks, without a Python loop per message where the
payloads have equal sizes (the offline runner writes a whole run at once).

The writer (``writer.BagWriter.flush_batches``) owns the file; these functions only build
bytes and indices from arrays, so each is testable alone.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .mcap_format import _MSG, OP_MESSAGE

# bytes of a Message record before its payload: opcode u8, length u64, then channel u16,
# sequence u32, log time u64, publish time u64 (22 bytes counted by the length)
_MESSAGE_HEAD = 22


def message_records(channel_id: int, seq0: int, payloads, log: np.ndarray, pub: np.ndarray):
    """The Message records of one topic's batch: an (N, record size) uint8 array for an
    (N, L) uint8 payload array (equal sizes, vectorized), else a list of bytes. Sequence
    numbers continue from ``seq0`` (wrapped to u32, as the field is)."""
    n = log.size
    seq = np.arange(seq0 + 1, seq0 + 1 + n, dtype=np.uint64) & 0xFFFFFFFF
    if isinstance(payloads, np.ndarray):
        length = payloads.shape[1]
        dt = np.dtype(
            [
                ('op', 'u1'),
                ('len', '<u8'),
                ('ch', '<u2'),
                ('seq', '<u4'),
                ('log', '<u8'),
                ('pub', '<u8'),
                ('data', 'u1', (length,)),
            ]
        )
        rec = np.empty(n, dtype=dt)
        rec['op'] = OP_MESSAGE
        rec['len'] = _MESSAGE_HEAD + length
        rec['ch'] = channel_id
        rec['seq'] = seq
        rec['log'] = log
        rec['pub'] = pub
        rec['data'] = payloads
        return rec.view(np.uint8).reshape(n, dt.itemsize)
    return [
        _MSG.pack(OP_MESSAGE, _MESSAGE_HEAD + len(p), channel_id, int(s), int(lt), int(pt)) + bytes(p)
        for p, s, lt, pt in zip(payloads, seq.tolist(), log.tolist(), pub.tolist())
    ]


def merge_by_log_time(logs: Sequence[np.ndarray], channels: Sequence[int], mats: Sequence):
    """The records of several batches in one stream ordered by log time (stable: a tie keeps
    the batches' order). Returns (bytes, log times, channel ids, record sizes), one entry per
    record."""
    same_times = all(isinstance(m, np.ndarray) for m in mats) and all(
        lg.size == logs[0].size and np.array_equal(lg, logs[0]) for lg in logs[1:]
    )
    if same_times:
        # every topic has a message at every log time: a row-wise interleave, vectorized
        blob = np.hstack(mats).tobytes() if len(mats) > 1 else mats[0].tobytes()
        n = logs[0].size
        log = np.broadcast_to(logs[0][:, None], (n, len(logs))).ravel()
        ch = np.tile(np.asarray(channels, dtype=np.int64), n)
        sizes = np.tile(np.array([m.shape[1] for m in mats], dtype=np.int64), n)
        return blob, log, ch, sizes
    log_all = np.concatenate(logs)
    order = np.argsort(log_all, kind='stable')
    bidx = np.concatenate([np.full(lg.size, i, dtype=np.int64) for i, lg in enumerate(logs)])[order]
    ridx = np.concatenate([np.arange(lg.size, dtype=np.int64) for lg in logs])[order]
    views: list[Sequence[bytes | memoryview]] = []
    for m in mats:
        if isinstance(m, np.ndarray):
            mv = memoryview(m.tobytes())
            w = m.shape[1]
            views.append([mv[i * w : (i + 1) * w] for i in range(m.shape[0])])
        else:
            views.append(m)
    blob = b''.join([views[bi][ri] for bi, ri in zip(bidx.tolist(), ridx.tolist())])
    ch = np.asarray(channels, dtype=np.int64)[bidx]
    sizes_per = [
        np.full(lg.size, m.shape[1], dtype=np.int64)
        if isinstance(m, np.ndarray)
        else np.array([len(r) for r in m], dtype=np.int64)
        for lg, m in zip(logs, mats)
    ]
    return blob, log_all[order], ch, np.concatenate(sizes_per)[order]


def chunk_slices(log: np.ndarray, ch: np.ndarray, sizes: np.ndarray, chunk_size: int):
    """Cut a merged record stream into chunks of about ``chunk_size`` bytes. Yields
    (start byte, end byte, log times, message index) per chunk; the index maps a channel id
    to its (log time, offset in the chunk) pairs as little-endian u64 bytes (the MCAP
    MessageIndex body)."""
    ends = np.cumsum(sizes)
    starts = ends - sizes
    cno = starts // max(chunk_size, 1)
    cuts = np.flatnonzero(np.diff(cno)) + 1
    bounds = np.concatenate([[0], cuts, [sizes.size]])
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
        base = int(starts[a])
        lg = log[a:b]
        chs = ch[a:b]
        offs = (starts[a:b] - base).astype('<u8')
        index = {}
        for c in np.unique(chs).tolist():
            sel = chs == c
            pairs = np.empty((int(sel.sum()), 2), dtype='<u8')
            pairs[:, 0] = lg[sel]
            pairs[:, 1] = offs[sel]
            index[c] = pairs.tobytes()
        yield base, int(ends[b - 1]), lg, index
