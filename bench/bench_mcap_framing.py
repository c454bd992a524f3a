"""Benchmark: MCAP record framing, ours (robot_hinf_control.bag) vs the `mcap` library (1.6.0).

    .venv/bin/python bench/bench_mcap_framing.py [--minutes 10] [--repeat 2] [--kills 1]
                        [--cuts 10] [--skip-write] [--skip-crash] [--skip-read]

(about 10 minutes in all on a 2-core machine; the crash checks are the slow part, since the
library's StreamReader parses every message in Python; --kills 0 runs only the cut sweep)

The same data for every variant: the paper scenario (config/paper_rigid.yaml) run offline for
--minutes of simulated time at 1 kHz (7 contract topics, 3.6 M messages for 10 minutes; the
helper of bench/bench_bag_write.py), streamed message by message in log-time order.

a. writing: ``BagWriter.write_raw`` as the recorder uses it (chunk flushed when 0.5 s old or
   full) against ``mcap.writer.Writer`` with a recorder-style wrapper (``Writer.flush()`` when the
   chunk is 0.5 s old, checked per message like ours); both with a chunk size equal to 0.5 s of
   the 1 kHz stream (about 3500 messages), compression none and zstd. Messages/s, file size.
b. crash safety: each writer in a forked child, SIGKILLed mid-stream (full speed: --kills
   times from 2 s on; paced at 1 kHz like a live recorder: once at 2.2 s). On the cut file:
   our reader's truncated-file scan (count, exact prefix of what the child handed to the
   writer), ``mcap.reader.make_reader(f).iter_messages()``, ``mcap.stream_reader.StreamReader``
   (records until the cut, with and without CRC validation; is what it yields an exact prefix,
   or does it yield a damaged message), and ``recover_bag``; then (b2) finalized files of the
   stream's first 10 s cut at --cuts random byte positions, the same checks.
c. reading into arrays, on the 10-minute bag (written by our writer, as analyze_bag reads it)
   and on the library's zstd file from (a): ``read_bag`` against two library-framed readers
   that feed the payloads to the same vectorized column decoders (``reader._DECODERS``):
   ``lib-iter`` = ``make_reader(f).iter_messages()`` (one Python ``Message`` per message),
   ``lib-chunks`` = ``StreamReader(emit_chunks=True)`` for the top-level records (chunks,
   message indexes, CRCs, decompression by the library) and numpy for the message headers
   inside each chunk, located through the Message Index records. Messages/min; the derived
   analyze_bag speed = measured analyze_bag time - read_bag time + that reader's time.
"""

import argparse
import ctypes
import multiprocessing as mp
import os
import shutil
import signal
import sys
import tempfile
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from robot_hinf_control.bag import BagWriter, read_bag, recover_bag  # noqa: E402
from robot_hinf_control.bag import series as R  # noqa: E402
from robot_hinf_control.bag.mcap_scan import BagTruncatedWarning, scan_mcap  # noqa: E402
from robot_hinf_control.bag.schema import full_text, type_hash  # noqa: E402
from robot_hinf_control.bag.metadata import dump_yaml, qos_profile  # noqa: E402

from bench_bag_write import contract_stream  # noqa: E402
from timing import best  # noqa: E402

FLUSH_S = 0.5
MSG_HEADER = 31


# ----------------------------------------------------------------------------- writers
class LibRecorder:
    """What a recorder built on ``mcap.writer.Writer`` would be: rosbag2 profile, schemas and
    channels as ours (the library puts them inside the chunks), chunk finished and the stream
    flushed when the chunk is ``flush_s`` old (the library itself only cuts chunks by size)."""

    def __init__(self, path, compression, topics, chunk_size, flush_s=FLUSH_S):
        from mcap.writer import CompressionType, Writer

        self.f = open(path, 'wb', buffering=1 << 20)
        comp = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}[
            compression
        ]
        self.w = Writer(self.f, chunk_size=chunk_size, compression=comp)
        self.w.start(profile='ros2', library='mcap python 1.6.0 (bench)')
        self.cid, self.seq = {}, {}
        for topic, tname in topics:
            sid = self.w.register_schema(tname, 'ros2msg', full_text(tname).encode())
            meta = {'offered_qos_profiles': dump_yaml([qos_profile()]), 'topic_type_hash': type_hash(tname)}
            self.cid[topic] = self.w.register_channel(topic, 'cdr', sid, meta)
            self.seq[topic] = 0
        self.f.flush()
        self.flush_s = flush_s
        self.t0 = time.monotonic()

    def write_raw(self, topic, data, lt):
        s = self.seq[topic] = self.seq[topic] + 1
        self.w.add_message(self.cid[topic], lt, data, lt, s)
        now = time.monotonic()
        if now - self.t0 >= self.flush_s:
            self.w.flush()
            self.t0 = now

    def close(self):
        self.w.finish()
        self.f.close()


def make_writer(kind, folder, compression, topics, chunk_size):
    """(write_raw, close, path) of a fresh bag in ``folder``."""
    shutil.rmtree(folder, ignore_errors=True)
    if kind == 'ours':
        w = BagWriter(
            folder,
            chunk_flush_s=FLUSH_S,
            chunk_size=chunk_size,
            metadata_snapshot_s=1.0,
            compression=compression,
        )
        for topic, tname in topics:
            w.add_topic(topic, tname)
        return w.write_raw, w.close, w.path
    os.makedirs(folder)
    path = os.path.join(folder, os.path.basename(folder) + '_0.mcap')
    w = LibRecorder(path, compression, topics, chunk_size)
    return w.write_raw, w.close, path


def write_all(kind, folder, compression, topics, msgs, chunk_size):
    wr, close, path = make_writer(kind, folder, compression, topics, chunk_size)
    for topic, data, lt in msgs:
        wr(topic, data, lt)
    close()
    return path


# ----------------------------------------------------------------------------- crash test
def _child(kind, folder, compression, topics, msgs, chunk_size, counter, started, paced):
    wr, _, _ = make_writer(kind, folder, compression, topics, chunk_size)
    started.set()
    t0 = time.monotonic()
    lt0 = msgs[0][2]
    last = None
    for i, (topic, data, lt) in enumerate(msgs):
        if paced and lt != last:  # one 1 kHz period = 7 messages, sleep up to its time
            last = lt
            ahead = (lt - lt0) * 1e-9 - (time.monotonic() - t0)
            if ahead > 0.0005:
                time.sleep(ahead)
        wr(topic, data, lt)
        counter.value = i + 1
    started.wait()
    time.sleep(3600)  # never finalize: the parent kills us


def killed_file(kind, folder, compression, topics, msgs, chunk_size, kill_at, paced):
    """Run a writer in a forked child, SIGKILL it ``kill_at`` s after it started writing;
    returns (path, messages handed to the writer before the kill)."""
    ctx = mp.get_context('fork')
    counter = ctx.Value(ctypes.c_longlong, 0, lock=False)
    started = ctx.Event()
    p = ctx.Process(
        target=_child, args=(kind, folder, compression, topics, msgs, chunk_size, counter, started, paced)
    )
    p.start()
    if not started.wait(60):
        p.kill()
        raise RuntimeError('writer child did not start')
    time.sleep(kill_at)
    os.kill(p.pid, signal.SIGKILL)
    p.join()
    files = [f for f in os.listdir(folder) if f.endswith('.mcap')]
    return os.path.join(folder, files[0]), int(counter.value)


def prefix_ok(topic_seq, payload_seq, log_seq, msgs):
    """Is the sequence (topic, payload, log time) exactly msgs[:k]?"""
    for (t, p, lt), (mt, mp_, mlt) in zip(zip(topic_seq, payload_seq, log_seq), msgs):
        if t != mt or lt != mlt or p != mp_:
            return False
    return True


def evaluate_cut(path, handed, msgs):
    out = {'handed': handed}
    # ours: the truncated-file scan (what read_bag / analyze_bag --allow-truncated use)
    with warnings.catch_warnings(record=True) as wl:
        warnings.simplefilter('always')
        try:
            b = read_bag(path)
            out['ours'] = b.message_count
            out['ours_warned'] = any(issubclass(w.category, BagTruncatedWarning) for w in wl)
        except Exception as e:  # noqa: BLE001
            out['ours'] = f'{type(e).__name__}: {e}'
    try:
        s = scan_mcap(path)
        topic_of = {c: v[0] for c, v in s.channels.items()}
        out['ours_prefix'] = (
            prefix_ok(
                (topic_of[int(c)] for c in s.ch),
                (s.payload(i) for i in range(s.ch.size)),
                s.log.tolist(),
                msgs,
            )
            and s.ch.size <= handed
        )
    except Exception as e:  # noqa: BLE001
        out['ours_prefix'] = f'{type(e).__name__}'
    # the library's indexed reader
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    try:
        with open(path, 'rb') as f:
            out['lib_make_reader'] = sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))
    except Exception as e:  # noqa: BLE001
        out['lib_make_reader'] = f'{type(e).__name__}'
    # the library's stream reader: records until the cut
    for crc in (False, True):
        key = 'lib_stream_crc' if crc else 'lib_stream'
        got, err = [], ''
        channels = {}
        try:
            with open(path, 'rb') as f:
                for rec in StreamReader(f, validate_crcs=crc).records:
                    n = type(rec).__name__
                    if n == 'Channel':
                        channels[rec.id] = rec.topic
                    elif n == 'Message':
                        got.append((channels.get(rec.channel_id), rec.data, rec.log_time))
        except Exception as e:  # noqa: BLE001
            err = type(e).__name__
        ok = len(got) <= handed and prefix_ok(
            (g[0] for g in got), (g[1] for g in got), (g[2] for g in got), msgs
        )
        bad = 0
        if not ok:  # how many of the yielded messages differ from what was written
            bad = sum(1 for g, m in zip(got, msgs) if g != m) + max(0, len(got) - handed)
        out[key] = (len(got), err, ok, bad)
    # recover_bag on a copy
    rec_dir = os.path.join(os.path.dirname(os.path.dirname(path)), 'recovered')
    shutil.rmtree(rec_dir, ignore_errors=True)
    os.makedirs(rec_dir)
    shutil.copy(path, rec_dir)
    try:
        md = recover_bag(rec_dir)
        rp = os.path.join(rec_dir, os.path.basename(path))
        with open(rp, 'rb') as f:
            lib_after = sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False))
        out['recovered'] = (md['message_count'], lib_after)
    except Exception as e:  # noqa: BLE001
        out['recovered'] = f'{type(e).__name__}: {e}'
    shutil.rmtree(rec_dir, ignore_errors=True)
    return out


# ----------------------------------------------------------------------------- readers
def _decode_topics(channels, schemas, per_ch):
    """{topic: series} from per channel (sources, src, off, ln, log, pub), with the reader's
    own vectorized column decoders."""
    series = {}
    for cid, (topic, sid) in channels.items():
        if cid not in per_ch:
            continue
        sources, src, off, ln, log, pub = per_ch[cid]
        tname = schemas[sid]
        dec = R._DECODERS.get(tname)
        if dec is None:
            series[topic] = [
                bytes(sources[int(a)][int(o) : int(o) + int(k)]) for a, o, k in zip(src, off, ln)
            ]
        else:
            series[topic] = dec(topic, sources, src, off, ln, log, pub)
    return series


def read_lib_iter(path):
    """make_reader(f).iter_messages(): one library Message per message; payloads joined per
    channel, then the vectorized decoders."""
    from mcap.reader import make_reader

    data, logs, pubs = {}, {}, {}
    channels, schemas = {}, {}
    with open(path, 'rb') as f:
        for sch, ch, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            c = m.channel_id
            lst = data.get(c)
            if lst is None:
                lst = data[c] = []
                logs[c], pubs[c] = [], []
                channels[c] = (ch.topic, ch.schema_id)
                schemas[ch.schema_id] = sch.name
            lst.append(m.data)
            logs[c].append(m.log_time)
            pubs[c].append(m.publish_time)
    per_ch = {}
    for c, lst in data.items():
        ln = np.fromiter((len(p) for p in lst), dtype=np.int64, count=len(lst))
        off = np.concatenate([[0], np.cumsum(ln)[:-1]])
        per_ch[c] = (
            [b''.join(lst)],
            np.zeros(ln.size, dtype=np.int64),
            off,
            ln,
            np.array(logs[c], dtype=np.int64),
            np.array(pubs[c], dtype=np.int64),
        )
    return _decode_topics(channels, schemas, per_ch)


_HDR_COLS = np.arange(MSG_HEADER, dtype=np.int64)


def read_lib_chunks(path):
    """StreamReader(emit_chunks=True): the library frames the top-level records, checks CRCs
    and decompresses each chunk; the message headers inside a chunk are decoded with numpy
    at the offsets of its Message Index records (no per-message Python)."""
    from mcap.records import Channel, Chunk, MessageIndex, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream

    channels, schemas = {}, {}
    sources, parts = [], []  # parts: (source id, offsets of the message records)
    pending = None  # (source id, chunk records) awaiting its indexes
    pend_offs = []

    def close_pending():
        nonlocal pending
        if pending is None:
            return
        sid, buf = pending
        if not pend_offs:
            raise NotImplementedError('chunk without message indexes (prototype)')
        parts.append((sid, np.sort(np.concatenate(pend_offs))))
        pending = None
        pend_offs.clear()

    def _register(rec):
        if isinstance(rec, Schema):
            schemas[rec.id] = rec.name
        else:
            channels[rec.id] = (rec.topic, rec.schema_id)

    with open(path, 'rb') as f:
        # chunk CRCs checked (get_chunk_data_stream), as read_bag does; the data-section CRC
        # (an extra pass over the whole file) is not, as read_bag does not
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                close_pending()
                stream, _ = get_chunk_data_stream(rec, validate_crc=True)
                raw = stream._stream.getbuffer()  # the decompressed chunk records
                sources.append(raw)
                pending = (len(sources) - 1, raw)
                # schemas / channels inside the chunk (the library's writer puts them there)
                arr = np.frombuffer(raw, dtype=np.uint8)
                if arr.size and arr[0] in (3, 4):
                    for r in breakup_chunk(rec):
                        if isinstance(r, (Schema, Channel)):
                            _register(r)
                        else:
                            break
            elif isinstance(rec, MessageIndex):
                if pending is not None and rec.records:
                    pend_offs.append(np.array([o for _, o in rec.records], dtype=np.int64))
            elif isinstance(rec, (Schema, Channel)):
                _register(rec)
        close_pending()
    # vectorized headers, as reader._chunks_from_index
    cols = {k: [] for k in ('ch', 'log', 'pub', 'off', 'ln', 'src')}
    for sid, offs in parts:
        arr = np.frombuffer(sources[sid], dtype=np.uint8)
        hdr = arr[offs[:, None] + _HDR_COLS]
        assert (hdr[:, 0] == 5).all()
        ln = np.ascontiguousarray(hdr[:, 1:9]).view('<u8').ravel().astype(np.int64)
        cols['ch'].append(np.ascontiguousarray(hdr[:, 9:11]).view('<u2').ravel().astype(np.int64))
        cols['log'].append(np.ascontiguousarray(hdr[:, 15:23]).view('<u8').ravel().astype(np.int64))
        cols['pub'].append(np.ascontiguousarray(hdr[:, 23:31]).view('<u8').ravel().astype(np.int64))
        cols['off'].append(offs + MSG_HEADER)
        cols['ln'].append(ln - 22)
        cols['src'].append(np.full(offs.size, sid, dtype=np.int64))
    c = {k: np.concatenate(v) for k, v in cols.items()}
    per_ch = {}
    for cid in np.unique(c['ch']).tolist():
        sel = np.flatnonzero(c['ch'] == cid)
        per_ch[cid] = (sources, c['src'][sel], c['off'][sel], c['ln'][sel], c['log'][sel], c['pub'][sel])
    return _decode_topics(channels, schemas, per_ch)


def same_series(ref, series):
    """The library readers' arrays equal read_bag's."""
    for topic, s in series.items():
        r = ref[topic]
        if hasattr(r, 'position'):
            if not (
                np.array_equal(r.position, s.position, equal_nan=True)
                and np.array_equal(r.stamps_ns, s.stamps_ns)
                and np.array_equal(r.effort, s.effort, equal_nan=True)
                and np.array_equal(r.log_time_ns, s.log_time_ns)
            ):
                return False
        elif hasattr(r, 'data'):
            if not (
                np.array_equal(r.data, s.data, equal_nan=True)
                and np.array_equal(r.log_time_ns, s.log_time_ns)
            ):
                return False
    return set(series) == set(ref.series)


# ----------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--repeat', type=int, default=2)
    ap.add_argument('--kills', type=int, default=1)
    ap.add_argument('--cuts', type=int, default=10)
    ap.add_argument('--skip-write', action='store_true')
    ap.add_argument('--skip-crash', action='store_true')
    ap.add_argument('--skip-read', action='store_true')
    args = ap.parse_args()
    print(
        f'load average at start: {" ".join(f"{x:.2f}" for x in os.getloadavg())} ({os.cpu_count()} cores)',
        flush=True,
    )
    import mcap

    print(f'mcap {getattr(mcap, "__version__", "1.6.0")}', flush=True)
    tmp = tempfile.mkdtemp(prefix='bench_mcap_')
    try:
        t0 = time.perf_counter()
        topics, msgs = contract_stream(tmp, args.minutes)
        n = len(msgs)
        chunk = sum(len(p) + MSG_HEADER for _, p, _ in msgs[:3500])
        print(
            f'stream: {n} messages, {len(topics)} topics, {args.minutes:g} min at 1 kHz '
            f'(built in {time.perf_counter() - t0:.0f} s); chunk size {chunk} B '
            f'(= 3500 messages = 0.5 s)',
            flush=True,
        )
        source = os.path.join(tmp, 'source')

        lib_zstd = None
        if not args.skip_write:
            print('\n(a) writing, message by message (best of %d)' % args.repeat)
            base = None
            for kind in ('ours', 'mcap'):
                for comp in ('none', 'zstd'):
                    folder = os.path.join(tmp, f'w_{kind}_{comp}')
                    res = {}
                    tb, tm = best(
                        lambda: res.update(p=write_all(kind, folder, comp, topics, msgs, chunk)), args.repeat
                    )
                    size = os.path.getsize(res['p'])
                    base = base or size
                    b = read_bag(folder)
                    assert b.message_count == n, (kind, comp, b.message_count, n)
                    print(
                        f'  {kind:>4} {comp:>4}: {n / tb / 1e3:5.0f} k msgs/s '
                        f'({tb:5.2f} s, median {tm:5.2f}), {size / 1e6:6.1f} MB '
                        f'({size / base * 100:5.1f} %)',
                        flush=True,
                    )
                    if kind == 'mcap' and comp == 'zstd':
                        lib_zstd = res['p']
                    else:
                        shutil.rmtree(folder, ignore_errors=True)

        if not args.skip_crash:
            print('\n(b) crash safety: SIGKILL mid-stream, then read the cut file')
            runs = [(False, 2.0 + 0.137 * k) for k in range(args.kills)] + [(True, 2.2)]
            if args.kills == 0:
                runs = []
            for kind in ('ours', 'mcap'):
                for comp in ('none', 'zstd'):
                    for paced, at in runs:
                        folder = os.path.join(tmp, 'cut', f'{kind}_{comp}')
                        path, handed = killed_file(kind, folder, comp, topics, msgs, chunk, at, paced)
                        r = evaluate_cut(path, handed, msgs)
                        ours = r['ours']
                        frac = f'{ours / handed * 100:5.1f} %' if isinstance(ours, int) else '  -  '
                        print(
                            f'  {kind:>4} {comp:>4} {"1 kHz" if paced else "full "} '
                            f'kill@{at:.2f}s: handed {handed:8d}; ours {ours} ({frac}, '
                            f'prefix {r["ours_prefix"]}, warned {r.get("ours_warned")}); '
                            f'make_reader {r["lib_make_reader"]}; '
                            f'StreamReader (n, stop, exact prefix, bad) {r["lib_stream"]}, '
                            f'crc {r["lib_stream_crc"]}; recover_bag (ours, lib reads) '
                            f'{r["recovered"]}',
                            flush=True,
                        )
                        shutil.rmtree(folder, ignore_errors=True)

        if not args.skip_crash:
            print(
                '\n(b2) the file cut at %d byte positions (any byte: a write cut by the kill or '
                'a power loss), the first 10 s of the stream' % args.cuts
            )
            sub = msgs[: min(len(msgs), 70_000)]
            for kind in ('ours', 'mcap'):
                for comp in ('none', 'zstd'):
                    folder = os.path.join(tmp, f'sweep_{kind}_{comp}')
                    path = write_all(kind, folder, comp, topics, sub, chunk)
                    size = os.path.getsize(path)
                    tally = {}
                    # random positions: evenly spaced ones alias with the regular chunk size
                    cuts = np.random.default_rng(1).integers(200, size - 100, args.cuts)
                    for j, at in enumerate(sorted(cuts.tolist())):
                        cut_dir = os.path.join(tmp, 'sweep_cut', 'c')
                        shutil.rmtree(os.path.dirname(cut_dir), ignore_errors=True)
                        os.makedirs(cut_dir)
                        cp = os.path.join(cut_dir, 'c_0.mcap')
                        with open(path, 'rb') as f:
                            data = f.read(at)
                        with open(cp, 'wb') as f:
                            f.write(data)
                        r = evaluate_cut(cp, len(sub), sub)
                        for key, v in (
                            ('ours', r['ours_prefix'] is True),
                            ('stream', r['lib_stream'][2]),
                            ('stream_crc', r['lib_stream_crc'][2]),
                            ('stream_bad', r['lib_stream'][3] > 0),
                            ('recover', isinstance(r['recovered'], tuple) and r['recovered'][0] == r['ours']),
                        ):
                            tally[key] = tally.get(key, 0) + bool(v)
                        if isinstance(r['ours'], int):
                            tally['n_ours'] = tally.get('n_ours', 0) + r['ours']
                        tally['n_stream'] = tally.get('n_stream', 0) + r['lib_stream'][0]
                        tally['make_reader_fails'] = tally.get('make_reader_fails', 0) + (
                            not isinstance(r['lib_make_reader'], int)
                        )
                    print(
                        f'  {kind:>4} {comp:>4}: exact prefix: ours {tally["ours"]}/{args.cuts}, '
                        f'StreamReader {tally["stream"]}/{args.cuts} (with CRCs '
                        f'{tally["stream_crc"]}/{args.cuts}; yielded a damaged message '
                        f'{tally["stream_bad"]}/{args.cuts}); make_reader fails '
                        f'{tally["make_reader_fails"]}/{args.cuts}; recover_bag = ours '
                        f'{tally["recover"]}/{args.cuts}; messages kept, all cuts: ours '
                        f'{tally.get("n_ours", 0)}, StreamReader {tally["n_stream"]}',
                        flush=True,
                    )
                    shutil.rmtree(folder, ignore_errors=True)
            shutil.rmtree(os.path.join(tmp, 'sweep_cut'), ignore_errors=True)

        if not args.skip_read:
            print('\n(c) reading into arrays (best of %d)' % args.repeat)
            del msgs
            from robot_hinf_control.analysis import bag_runs as A

            files = [('10-min bag (ours, offline run)', source)]
            if lib_zstd:
                files.append(('10-min bag, mcap library zstd', lib_zstd))
            for label, bag in files:
                mfile = (
                    bag
                    if bag.endswith('.mcap')
                    else [os.path.join(bag, f) for f in os.listdir(bag) if f.endswith('.mcap')][0]
                )
                ref = read_bag(mfile)
                nmsg = ref.message_count
                t_ours, _ = best(lambda: read_bag(mfile), args.repeat)
                line = [
                    f'  {label}: {nmsg} messages; read_bag {t_ours:5.2f} s = '
                    f'{nmsg / t_ours * 60 / 1e6:5.1f} M msgs/min'
                ]
                times = {'ours': t_ours}
                for name, fn in (('lib-chunks', read_lib_chunks), ('lib-iter', read_lib_iter)):
                    out = {}
                    t, _ = best(lambda: out.update(s=fn(mfile)), 1 if name == 'lib-iter' else args.repeat)
                    ok = same_series(ref, out['s'])
                    times[name] = t
                    line.append(
                        f'{name} {t:5.2f} s = {nmsg / t * 60 / 1e6:5.1f} M msgs/min (arrays equal: {ok})'
                    )
                print('; '.join(line), flush=True)
                if bag == source:
                    A.analyze_bag(bag, window=(0.0, 0.5))
                    t_an, _ = best(lambda: A.analyze_bag(bag), 1)
                    print(
                        f'  analyze_bag (measured, our reader) {t_an:5.2f} s = '
                        f'{nmsg / t_an * 60 / 1e6:5.1f} M msgs/min; derived with '
                        + ', '.join(
                            f'{k}: {nmsg / (t_an - t_ours + t) * 60 / 1e6:5.1f} M msgs/min'
                            for k, t in times.items()
                            if k != 'ours'
                        ),
                        flush=True,
                    )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
