"""rosbag2 MCAP writer / reader / CDR codecs (robot_hinf_control.bag), no ROS graph needed.

Conformance is judged by the independent checker ../shared/tools/check_bag.py (run as a
subprocess with this interpreter, --strict --rosbags) and by mcap-ros2-support decoding every
message; the encoders are compared byte for byte with rclpy's serialize_message.
"""

import os
import shutil
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from robot_hinf_control.bag import BagReadError, BagTruncatedWarning, BagWriter, cdr, read_bag, recover_bag
from robot_hinf_control.bag.schema import find_share_dir, full_text, type_hash

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHECK_BAG = os.environ.get(
    'CHECK_BAG', os.path.join(os.path.dirname(ROOT), 'shared', 'tools', 'check_bag.py')
)
NAMES2 = ['joint1', 'joint2']
NAMES4 = ['joint1', 'joint2', 'joint1_motor', 'joint2_motor']


def run_check_bag(bag, *extra):
    if not os.path.isfile(CHECK_BAG):
        pytest.skip(f'check_bag.py not found at {CHECK_BAG}')
    prefix = os.path.dirname(os.path.dirname(find_share_dir('sensor_msgs')))
    r = subprocess.run(
        [
            sys.executable,
            CHECK_BAG,
            str(bag),
            '--strict',
            '--rosbags',
            '-q',
            '--ament-prefix',
            prefix,
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, f'check_bag failed:\n{r.stdout}\n{r.stderr}'
    assert 'schema text differs' not in r.stdout
    return r.stdout


def make_run(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.int64) * 1_000_000 + 5_000_000_000
    return {
        't': t,
        'joint_states': (NAMES4, rng.normal(size=(n, 4)), rng.normal(size=(n, 4)), rng.normal(size=(n, 4))),
        'disturbance': (NAMES4, None, None, rng.normal(size=(n, 4))),
        'controller/parameter_estimates': (
            [f'a{i}' for i in range(1, 6)],
            rng.normal(size=(n, 5)),
            None,
            None,
        ),
        'controller/reference': (
            NAMES2,
            rng.normal(size=(n, 2)),
            rng.normal(size=(n, 2)),
            rng.normal(size=(n, 2)),
        ),
        'controller/tracking_error': (NAMES2, rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), None),
        'effort_commands': rng.normal(size=(n, 2)),
        'true': ([f'a{i}' for i in range(1, 6)], rng.normal(size=(1, 5))),
    }


def write_run(folder, run, custom=None):
    w = BagWriter(folder, custom_data={'sim_parameters': 'sim:\n  model: rigid_2link\n'})
    w.add_topic('sim/true_parameters', 'sensor_msgs/msg/JointState', qos='transient_local', depth=1)
    names, vals = run['true']
    w.write_joint_states('sim/true_parameters', run['t'][:1], names, vals)
    for topic in (
        'joint_states',
        'disturbance',
        'controller/parameter_estimates',
        'controller/reference',
        'controller/tracking_error',
    ):
        names, p, v, e = run[topic]
        w.write_joint_states(topic, run['t'], names, p, v, e)
    w.write_float64_multiarrays('effort_commands', run['t'], run['effort_commands'])
    w.write_clocks('/clock', run['t'])
    w.close(custom or {'controller_parameters': 'controller:\n  law: adaptive_hinf\n'})
    return w


# ----------------------------------------------------------------------------- CDR
def _masked_equal(ours_fn, theirs: bytes):
    """Compare our payload with rclpy's, ignoring alignment padding (rclpy leaves it
    uninitialized) and rclpy's trailing bytes. Returns the trailing byte count."""
    a = np.frombuffer(ours_fn(b'\x00'), np.uint8)
    b = np.frombuffer(ours_fn(b'\xff'), np.uint8)
    assert a.size == b.size
    pad = a != b
    r = np.frombuffer(theirs, np.uint8)
    assert r.size >= a.size, (r.size, a.size)
    assert np.array_equal(r[: a.size][~pad], a[~pad]), (theirs.hex(), a.tobytes().hex())
    return r.size - a.size


@pytest.mark.parametrize(
    'names,npos,nvel,neff,frame,stamp',
    [
        (NAMES2, 2, 2, 2, '', 1_234_567_891),
        (NAMES4, 4, 4, 4, 'base', 10**9),
        (NAMES2, 2, 2, 0, '', 0),
        ([f'a{i}' for i in range(1, 10)], 9, 0, 0, 'x', 7),
        ([], 0, 0, 0, '', 3),
        (['j'], 1, 1, 1, 'abc', -1_500_000_000),
        (NAMES4, 0, 0, 4, '', 123),  # disturbance: values in effort only
        (['ab', 'cde'], 0, 2, 0, 'xy', 5),
    ],
)
def test_joint_state_encoder_matches_rclpy(names, npos, nvel, neff, frame, stamp):
    pytest.importorskip('rclpy')
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    rng = np.random.default_rng(1)
    p, v, e = rng.normal(size=npos), rng.normal(size=nvel), rng.normal(size=neff)
    m = JointState()
    sec, nsec = cdr.split_stamp(stamp)
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id = frame
    m.name, m.position, m.velocity, m.effort = list(names), list(p), list(v), list(e)
    theirs = serialize_message(m)
    trailing = _masked_equal(
        lambda pad: cdr.encode_joint_state(stamp, names, p, v, e, frame, _pad=pad), theirs
    )
    ours = cdr.encode_joint_state(stamp, names, p, v, e, frame)
    # our exact payload deserializes with rclpy to the same message
    back = deserialize_message(ours, JointState)
    assert back.name == list(names) and back.header.frame_id == frame
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (sec, nsec)
    assert np.array_equal(back.position, p) and np.array_equal(back.effort, e)
    assert trailing >= 0
    # vectorized encoder == scalar encoder, row by row
    rows = cdr.encode_joint_states(
        [stamp, stamp + 1],
        names,
        np.vstack([p, p]) if npos else None,
        np.vstack([v, v]) if nvel else None,
        np.vstack([e, e]) if neff else None,
        frame,
    )
    assert bytes(rows[0]) == ours
    assert bytes(rows[1]) == cdr.encode_joint_state(stamp + 1, names, p, v, e, frame)
    # and our decoder reads it back
    s, fr, nm, p2, v2, e2 = cdr.decode_joint_state(ours)
    assert s == stamp and fr == frame and nm == list(names)
    assert np.array_equal(p2, p) and np.array_equal(v2, v) and np.array_equal(e2, e)


@pytest.mark.parametrize('n', [0, 1, 2, 4, 7])
def test_float64_multiarray_and_clock_encoders_match_rclpy(n):
    pytest.importorskip('rclpy')
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    vals = np.arange(n) * 1.5 - 2
    m = Float64MultiArray()
    m.data = list(vals)
    _masked_equal(lambda pad: cdr.encode_float64_multiarray(vals, _pad=pad), serialize_message(m))
    assert bytes(cdr.encode_float64_multiarrays(vals[None, :])[0]) == cdr.encode_float64_multiarray(vals)
    assert np.array_equal(cdr.decode_float64_multiarray(cdr.encode_float64_multiarray(vals)), vals)
    c = Clock()
    c.clock.sec, c.clock.nanosec = 12 + n, 345
    stamp = (12 + n) * 10**9 + 345
    theirs = serialize_message(c)
    assert theirs[:12] == cdr.encode_clock(stamp)
    assert bytes(cdr.encode_clocks([stamp])[0]) == cdr.encode_clock(stamp)


def test_schema_text_and_hash_match_installed_files():
    text = full_text('sensor_msgs/msg/JointState')
    assert text.startswith(open(os.path.join(find_share_dir('sensor_msgs'), 'msg', 'JointState.msg')).read())
    assert '\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' in text
    assert '\nMSG: builtin_interfaces/Time\n' in text
    assert type_hash('sensor_msgs/JointState').startswith('RIHS01_')
    assert len(type_hash('std_msgs/msg/Float64MultiArray')) == 7 + 64


# ----------------------------------------------------------------------------- writer
def test_writer_output_passes_check_bag(tmp_path):
    bag = tmp_path / 'run'
    run = make_run(1500)
    w = write_run(bag, run)
    assert os.path.isfile(bag / 'run_0.mcap') and os.path.isfile(bag / 'metadata.yaml')
    out = run_check_bag(
        bag,
        '--expect-topic',
        '/joint_states:sensor_msgs/msg/JointState:1500',
        '--expect-topic',
        '/effort_commands:std_msgs/msg/Float64MultiArray:1500',
        '--expect-topic',
        '/sim/true_parameters::1',
    )
    assert 'RESULT: PASS' in out
    assert w.message_count == 1 + 5 * 1500 + 1500 + 1500


def test_writer_write_raw_passes_check_bag_and_mixed_layouts(tmp_path):
    bag = tmp_path / 'raw'
    w = BagWriter(bag, chunk_size=4096)
    w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
    w.add_topic('/controller/parameter_estimates', 'sensor_msgs/msg/JointState')
    w.add_topic('effort_commands', 'std_msgs/msg/Float64MultiArray')
    w.add_topic('unused', 'std_msgs/msg/Float64MultiArray')
    for k in range(300):
        t = 10**9 + k * 10**6
        w.write_raw('joint_states', cdr.encode_joint_state(t, NAMES2, [k, -k], [1, 2], [3, 4]), t, t - 5)
        # the number of estimates changes half-way: per-message decoding path
        n = 3 if k < 150 else 5
        w.write_raw(
            'controller/parameter_estimates',
            cdr.encode_joint_state(t, [f'a{i}' for i in range(n)], np.arange(n) + k),
            t,
        )
        w.write_raw('effort_commands', cdr.encode_float64_multiarray([k, 2 * k]), t + 1)
    w.close({'k': 'v'})
    run_check_bag(bag)
    b = read_bag(bag)
    js = b['joint_states']
    assert np.array_equal(js.position[:, 0], np.arange(300))
    assert np.array_equal(js.publish_time_ns, js.log_time_ns - 5)
    pe = b['controller/parameter_estimates']
    assert pe.position.shape == (300, 5)
    assert np.isnan(pe.position[0, 3]) and pe.position[-1, 4] == 299 + 4
    assert pe.names_per_message is not None and pe.names_per_message[0] == ['a0', 'a1', 'a2']
    assert b['effort_commands'].data[7].tolist() == [7, 14]
    assert b.topics['/unused'].count == 0 and len(b['unused']) == 0
    assert b.custom_data == {'k': 'v'}


def test_writer_refuses_existing_bag_and_unknown_topic(tmp_path):
    write_run(tmp_path / 'a', make_run(10))
    with pytest.raises(Exception, match='already holds a bag'):
        BagWriter(tmp_path / 'a')
    w = BagWriter(tmp_path / 'b')
    with pytest.raises(Exception, match='add_topic'):
        w.write_raw('nope', b'\x00\x01\x00\x00', 1)
    with pytest.raises(Exception, match='already added'):
        w.add_topic('x', 'std_msgs/msg/Float64MultiArray')
        w.add_topic('x', 'sensor_msgs/msg/JointState')
    w.close()


def test_offline_write_of_a_10_s_run(tmp_path):
    """70k messages (10 s at 1 kHz x 7 topics) written and counted. How fast is a timing
    claim, measured by bench/bench_bag_read.py (docs/benchmarks.md), not asserted here: a
    loaded machine must not fail the suite."""
    run = make_run(10_000)
    t0 = time.perf_counter()
    w = write_run(tmp_path / 'speed', run)
    dt = time.perf_counter() - t0
    assert w.message_count == 70_001
    print(f'wrote {w.message_count} messages in {dt:.3f} s')


# ----------------------------------------------------------------------------- reader
def test_reader_round_trip(tmp_path):
    bag = tmp_path / 'rt'
    run = make_run(1200, seed=3)
    write_run(bag, run)
    b = read_bag(bag)
    assert not b.truncated and not b.missing and not b.warnings
    assert b.custom_data['sim_parameters'].startswith('sim:')
    assert b.custom_data['controller_parameters'].startswith('controller:')
    assert b.metadata['version'] == 9 and b.metadata['message_count'] == b.message_count
    for topic in (
        'joint_states',
        'disturbance',
        'controller/parameter_estimates',
        'controller/reference',
        'controller/tracking_error',
    ):
        names, p, v, e = run[topic]
        s = b[topic]
        assert s.names == names and s.names_per_message is None
        assert np.array_equal(s.stamps_ns, run['t']) and np.array_equal(s.log_time_ns, run['t'])
        for got, want in ((s.position, p), (s.velocity, v), (s.effort, e)):
            if want is None:
                assert got.shape == (1200, 0)
            else:
                assert np.array_equal(got, want)
    assert np.array_equal(b['effort_commands'].data, run['effort_commands'])
    assert np.array_equal(b['/clock'].stamps_ns, run['t'])
    tp = b['sim/true_parameters']
    assert len(tp) == 1 and np.array_equal(tp.position, run['true'][1])
    q = b.topics['/sim/true_parameters'].offered_qos_profiles[0]
    assert q['durability'] == 'transient_local' and q['depth'] == 1
    assert b.topics['/joint_states'].offered_qos_profiles[0]['depth'] == 1000
    assert b.topics['/joint_states'].type_hash == type_hash('sensor_msgs/msg/JointState')
    # subset + missing topics are reported, not fatal; single file path works too
    b2 = read_bag(bag / 'rt_0.mcap', topics=['joint_states', '/diagnostics'])
    assert list(b2.series) == ['/joint_states'] and b2.missing == ['/diagnostics']
    assert b2.custom_data == b.custom_data


def test_mcap_ros2_decodes_every_message(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / 'dec'
    run = make_run(400, seed=5)
    write_run(bag, run)
    seen = {}
    with open(bag / 'dec_0.mcap', 'rb') as f:
        for schema, channel, message, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(log_time_order=False):
            i = seen.get(channel.topic, 0)
            seen[channel.topic] = i + 1
            if channel.topic == '/joint_states':
                assert list(msg.position) == list(run['joint_states'][1][i])
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == run['t'][i]
            elif channel.topic == '/effort_commands':
                assert list(msg.data) == list(run['effort_commands'][i])
    assert seen['/joint_states'] == 400 and seen['/clock'] == 400
    assert sum(seen.values()) == 1 + 7 * 400


def _foreign_bag(path, chunked=True, compression='lz4'):
    """A file written by the `mcap` library (schemas and channels inside the chunks, like
    rosbag2's C++ writer; optionally lz4-compressed, or not chunked at all)."""
    from mcap.writer import CompressionType, Writer

    with open(path, 'wb') as f:
        comp = {'lz4': CompressionType.LZ4, 'zstd': CompressionType.ZSTD}.get(
            compression, CompressionType.NONE
        )
        w = Writer(f, compression=comp, use_chunking=chunked, chunk_size=2000)
        w.start(profile='ros2', library='test')
        sid = w.register_schema(
            'sensor_msgs/msg/JointState', 'ros2msg', full_text('sensor_msgs/msg/JointState').encode()
        )
        cid = w.register_channel(
            '/joint_states', 'cdr', sid, {'offered_qos_profiles': '', 'topic_type_hash': ''}
        )
        for k in range(500):
            t = k * 1000
            w.add_message(cid, t, cdr.encode_joint_state(t, NAMES2, [k, k], [0, 0], [1, 1]), t)
        w.finish()


@pytest.mark.parametrize('chunked,compression', [(True, 'lz4'), (True, 'zstd'), (True, ''), (False, '')])
def test_reader_accepts_foreign_mcap(tmp_path, chunked, compression):
    if compression:
        pytest.importorskip({'lz4': 'lz4', 'zstd': 'zstandard'}[compression])
    p = tmp_path / 'foreign.mcap'
    _foreign_bag(p, chunked, compression)
    b = read_bag(p)
    js = b['joint_states']
    assert len(js) == 500 and np.array_equal(js.position[:, 1], np.arange(500))
    assert np.array_equal(js.stamps_ns, np.arange(500) * 1000)


def test_index_fast_path_equals_record_walk(tmp_path, monkeypatch):
    """Finalized files are read through their message indexes (numpy); the result must be
    identical to walking every record."""
    from robot_hinf_control.bag import mcap_scan

    bag = tmp_path / 'fast'
    w = BagWriter(bag, chunk_size=3000)
    w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
    w.add_topic('effort_commands', 'std_msgs/msg/Float64MultiArray')
    rng = np.random.default_rng(9)
    for k in range(2000):  # irregular interleave, as a recorder writes
        t = k * 1000
        if rng.random() < 0.7:
            w.write_raw('joint_states', cdr.encode_joint_state(t, NAMES2, rng.normal(size=2)), t)
        if rng.random() < 0.5:
            w.write_raw('effort_commands', cdr.encode_float64_multiarray(rng.normal(size=2)), t)
    w.close()
    calls = []
    orig = mcap_scan._chunks_from_index
    monkeypatch.setattr(mcap_scan, '_chunks_from_index', lambda *a: calls.append(1) or orig(*a))
    fast = read_bag(bag)
    assert calls
    monkeypatch.setattr(mcap_scan, '_chunks_from_index', lambda *a: None)
    slow = read_bag(bag)
    for t in ('joint_states', 'effort_commands'):
        a, b = fast[t], slow[t]
        assert len(a) == len(b) > 500
        assert np.array_equal(a.log_time_ns, b.log_time_ns)
        if t == 'joint_states':
            assert np.array_equal(a.position, b.position)
            assert np.array_equal(a.stamps_ns, b.stamps_ns)
        else:
            assert np.array_equal(a.data, b.data)


def test_truncated_file_reads_prefix_with_warning(tmp_path):
    bag = tmp_path / 'cut'
    run = make_run(3000)
    write_run(bag, run)
    p = bag / 'cut_0.mcap'
    full = read_bag(bag)
    with open(p, 'r+b') as f:
        f.truncate(os.path.getsize(p) * 6 // 10)
    with pytest.warns(BagTruncatedWarning, match='cut_0.mcap'):
        b = read_bag(bag)
    assert b.truncated
    js = b['joint_states']
    assert 0 < len(js) < 3000
    assert np.array_equal(js.position, full['joint_states'].position[: len(js)])


def test_recovery_after_truncation(tmp_path):
    bag = tmp_path / 'rec'
    write_run(bag, make_run(3000))
    p = bag / 'rec_0.mcap'
    with open(p, 'r+b') as f:
        f.truncate(os.path.getsize(p) // 2 + 17)  # mid-record
    os.remove(bag / 'metadata.yaml')
    with pytest.warns(BagTruncatedWarning):
        n_cut = read_bag(bag).message_count
    md = recover_bag(bag)
    assert md['message_count'] == n_cut > 0
    run_check_bag(bag)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        b = read_bag(bag)
    assert not b.truncated and b.message_count == n_cut
    assert b.custom_data['sim_parameters'].startswith('sim:')  # from the in-file record
    # a finalized file is recovered to itself
    assert recover_bag(bag)['message_count'] == n_cut


def test_corrupted_files_give_clear_errors(tmp_path):
    bag = tmp_path / 'bad'
    write_run(bag, make_run(3000))
    p = bag / 'bad_0.mcap'
    data = bytearray(open(p, 'rb').read())
    data[len(data) // 3 : len(data) // 3 + 8] = b'\xde\xad\xbe\xef' * 2
    open(p, 'wb').write(data)
    with pytest.raises(BagReadError, match='bad_0.mcap.*corrupted'):
        read_bag(bag)
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'this is not an mcap file at all')
    with pytest.raises(BagReadError, match='junk.mcap.*not an MCAP'):
        read_bag(junk)
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(BagReadError, match='no .mcap'):
        read_bag(empty)
    (empty / 'metadata.yaml').write_text(': : not yaml [')
    with pytest.raises(BagReadError, match='metadata.yaml'):
        read_bag(empty)
    with pytest.raises(BagReadError, match='no such'):
        read_bag(tmp_path / 'nope')
    # bad length in the middle of a finalized file -> corruption, not truncation
    bag2 = tmp_path / 'bad2'
    write_run(bag2, make_run(100))
    p2 = bag2 / 'bad2_0.mcap'
    d2 = bytearray(open(p2, 'rb').read())
    hdr_len = 8 + 9 + int.from_bytes(d2[9:17], 'little')
    d2[hdr_len + 1 : hdr_len + 9] = (10**12).to_bytes(8, 'little')
    open(p2, 'wb').write(d2)
    with pytest.raises(BagReadError, match='bad2_0.mcap.*corrupted'):
        read_bag(bag2)


def test_metadata_snapshot_and_update_custom_data(tmp_path):
    bag = tmp_path / 'snap'
    w = BagWriter(bag, metadata_snapshot_s=0.0, chunk_flush_s=0.0)
    w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
    w.write_raw('joint_states', cdr.encode_joint_state(5, NAMES2, [1, 2]), 5)
    w.update_custom_data({'sim_parameters': 'a: 1\n'})
    w.write_raw('joint_states', cdr.encode_joint_state(6, NAMES2, [1, 2]), 6)
    import yaml

    md = yaml.safe_load(open(bag / 'metadata.yaml'))['rosbag2_bagfile_information']
    assert md['message_count'] == 2 and md['custom_data'] == {'sim_parameters': 'a: 1\n'}
    # simulate a kill: copy the unfinished file away, then check it reads
    w._f.flush()
    shutil.copytree(bag, tmp_path / 'killed')
    w.close()
    with pytest.warns(BagTruncatedWarning):
        b = read_bag(tmp_path / 'killed')
    assert len(b['joint_states']) == 2 and b.custom_data == {'sim_parameters': 'a: 1\n'}
    recover_bag(tmp_path / 'killed')
    run_check_bag(tmp_path / 'killed')
    run_check_bag(bag)


def test_split_bag_and_wire_padding(tmp_path):
    """A bag of two .mcap files (as rosbag2 splits) reads as one; payloads with up to 3
    trailing pad bytes (as on the wire) decode on the fast path."""
    import yaml

    a, b = tmp_path / 'split', tmp_path / 'part2'
    for folder, k0 in ((a, 0), (b, 100)):
        w = BagWriter(folder)
        w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
        for k in range(k0, k0 + 100):
            w.write_raw(
                'joint_states', cdr.encode_joint_state(k, NAMES2, [k, k], [], []) + b'\xaa\xbb\xcc', k
            )
        w.close()
    os.replace(b / 'part2_0.mcap', a / 'split_1.mcap')
    mp = a / 'metadata.yaml'
    doc = yaml.safe_load(open(mp))
    doc['rosbag2_bagfile_information']['relative_file_paths'].append('split_1.mcap')
    open(mp, 'w').write(yaml.safe_dump(doc))
    r = read_bag(a)
    js = r['joint_states']
    assert len(js) == 200 and r.topics['/joint_states'].count == 200
    assert np.array_equal(js.position[:, 0], np.arange(200))
    assert js.velocity.shape == (200, 0)
