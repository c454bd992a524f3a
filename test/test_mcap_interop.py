"""Crash-safety interop with the `mcap` library (the point README "Dependency notes" rests on).

Our framing is kept because, on a file whose writer was SIGKILLed, our reader yields an exact
prefix and at least as much as the library: the library's indexed reader (``make_reader``)
cannot open a file without its footer at all, its ``StreamReader`` yields every complete
chunk and drops a partly written one, whose complete records ours still reads. Files the
library writes are covered the other way too: cut, they read as a prefix and
``recover_bag`` finalizes them. (Finalized library files, chunked zstd / lz4 / none, read by
``read_bag``: test_bag_io.test_reader_accepts_foreign_mcap and
test_bag_compression.test_mcap_library_zstd_bag_through_analyze_bag.)
"""

import os
import signal
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

from robot_hinf_control.bag import BagTruncatedWarning, cdr, read_bag, recover_bag
from robot_hinf_control.bag.schema import full_text

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAMES = ['joint1', 'joint2']
N = 3000


def _payload(k):
    return cdr.encode_joint_state(k * 1_000_000, NAMES, [float(k), 0.5], [0.0, 0.0], [1.0, -float(k)])


def _stream_library(f):
    """[(log_time, payload)] of every Message the library's StreamReader yields before the
    end (or cut) of the file, and the exception that stopped it (None at a footer)."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    got = []
    try:
        for rec in StreamReader(f, validate_crcs=True).records:
            if isinstance(rec, Message):
                got.append((rec.log_time, rec.data))
    except Exception as e:  # noqa: BLE001 - EndOfFile at the cut
        return got, e
    return got, None


def _library_indexed_count(path):
    from mcap.reader import make_reader

    with open(path, 'rb') as f:
        return sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())


def _is_prefix(js, m):
    return (
        len(js) == m
        and np.array_equal(js.position[:, 0], np.arange(m))
        and np.array_equal(js.stamps_ns, np.arange(m) * 1_000_000)
        and np.array_equal(js.effort[:, 1], -np.arange(m))
    )


def test_sigkilled_writer_exact_prefix_and_library_reads_every_complete_chunk(tmp_path):
    folder = tmp_path / 'live'
    child = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {ROOT!r})
        from robot_hinf_control.bag import BagWriter, cdr
        w = BagWriter({str(folder)!r}, chunk_size=20000, chunk_flush_s=3600.0)
        w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
        for k in range({N}):
            w.write_raw('joint_states', cdr.encode_joint_state(
                k * 1_000_000, {NAMES!r}, [float(k), 0.5], [0.0, 0.0], [1.0, -float(k)]),
                k * 1_000_000)
        print(w.message_count, flush=True)   # the last chunk is still buffered
        time.sleep(120)
        """)
    p = subprocess.Popen([sys.executable, '-c', child], stdout=subprocess.PIPE, text=True)
    try:
        handed = int(p.stdout.readline())
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(30)
    assert handed == N and p.returncode == -signal.SIGKILL
    path = folder / 'live_0.mcap'
    # ours: an exact prefix, with a warning
    with pytest.warns(BagTruncatedWarning, match='live_0.mcap'):
        b = read_bag(folder)
    assert b.truncated
    m = len(b['joint_states'])
    assert N - 200 < m < N  # only the buffered chunk is lost
    assert _is_prefix(b['joint_states'], m)
    # the library: its indexed reader refuses the file (no footer) ...
    with pytest.raises(Exception):
        _library_indexed_count(path)
    # ... its stream reader yields exactly the same complete chunks
    with open(path, 'rb') as f:
        got, stop = _stream_library(f)
    assert stop is not None and type(stop).__name__ == 'EndOfFile'
    assert [g[1] for g in got] == [_payload(k) for k in range(m)]
    # recover_bag finalizes it: both readers read every message of it
    md = recover_bag(folder)
    assert md['message_count'] == m
    assert _library_indexed_count(path) == m
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert _is_prefix(read_bag(folder)['joint_states'], m)


def _write_ours(folder):
    from robot_hinf_control.bag import BagWriter

    w = BagWriter(folder, chunk_size=20000)
    w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
    for k in range(N):
        w.write_raw('joint_states', _payload(k), k * 1_000_000)
    w.close()
    return os.path.join(folder, os.path.basename(folder) + '_0.mcap')


def _write_library(folder, compression):
    from mcap.writer import CompressionType, Writer

    os.makedirs(folder)
    path = os.path.join(folder, os.path.basename(folder) + '_0.mcap')
    with open(path, 'wb') as f:
        w = Writer(
            f,
            chunk_size=20000,
            compression={'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD}[compression],
        )
        w.start(profile='ros2', library='mcap python (test)')
        sid = w.register_schema(
            'sensor_msgs/msg/JointState', 'ros2msg', full_text('sensor_msgs/msg/JointState').encode()
        )
        cid = w.register_channel(
            '/joint_states', 'cdr', sid, {'offered_qos_profiles': '', 'topic_type_hash': ''}
        )
        for k in range(N):
            w.add_message(cid, k * 1_000_000, _payload(k), k * 1_000_000, k + 1)
        w.finish()
    return path


@pytest.mark.parametrize('writer', ['ours-none', 'mcap-none', 'mcap-zstd'])
def test_cut_anywhere_ours_is_an_exact_prefix_never_shorter_than_the_library(tmp_path, writer):
    """A file cut at any byte (a write cut short): ours reads an exact prefix, with at least
    the library StreamReader's messages (which never yields a damaged one), and strictly more
    when the cut falls inside an uncompressed chunk; recover_bag finalizes every cut."""
    kind, comp = writer.split('-')
    src = tmp_path / 'src'
    path = _write_ours(str(src)) if kind == 'ours' else _write_library(str(src), comp)
    data = open(path, 'rb').read()
    more = 0
    for j in range(12):
        at = 200 + (len(data) - 400) * j // 11 + 7 * j
        cut = tmp_path / f'cut{j}'
        os.makedirs(cut)
        cp = cut / f'cut{j}_0.mcap'
        cp.write_bytes(data[:at])
        with pytest.warns(BagTruncatedWarning):
            b = read_bag(cut)
        js = b.get('joint_states')
        m = 0 if js is None else len(js)
        if m:
            assert _is_prefix(js, m)
        with open(cp, 'rb') as f:
            got, stop = _stream_library(f)
        assert stop is not None
        assert [g[1] for g in got] == [_payload(k) for k in range(len(got))]
        assert m >= len(got)
        more += m > len(got)
        if m:
            assert recover_bag(cut)['message_count'] == m
            assert _library_indexed_count(cp) == m
    if comp == 'none':
        assert more >= 6  # the complete records of the partly written chunk
    else:
        assert more == 0  # a compressed chunk is all or nothing, for both
