"""Compressed bags (MCAP chunk compression zstd / lz4, as rosbag2's zstd_fast preset).

* our writer (streaming and batch writes) -> the independent `mcap` + `mcap-ros2-support`
  decoders, check_bag --strict --rosbags, and our reader: the same messages;
* metadata.yaml keeps rosbag2's empty compression fields (storage-internal compression);
* a compressed file cut like a SIGKILLed recorder's reads as a prefix; recover_bag keeps the
  compression;
* a zstd bag written by the `mcap` library's own writer gives analyze_bag the same metrics as
  the uncompressed original;
* the recorder node with compression:=zstd (real DDS, test_recorder's helpers).
"""

import json
import os
import shutil
import warnings

import numpy as np
import pytest
import yaml

from robot_hinf_control.bag import BagTruncatedWarning, BagWriter, cdr, read_bag, recover_bag
from robot_hinf_control.bag.mcap_scan import scan_mcap
from robot_hinf_control.bag.writer import BagWriteError
from robot_hinf_control.bag.mcap_format import chunk_compression

from test_bag_io import run_check_bag

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAMES = ['joint1', 'joint2']
N = 3000


def _write(folder, compression, chunk_size=20000):
    """N joint_states + N effort_commands (streaming writes) and N batch-written tracking
    errors."""
    w = BagWriter(
        folder,
        compression=compression,
        chunk_size=chunk_size,
        custom_data={'sim_parameters': 'model: rigid_2link\n'},
    )
    w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
    w.add_topic('effort_commands', 'std_msgs/msg/Float64MultiArray')
    t = 10**9 + np.arange(N, dtype=np.int64) * 1_000_000
    for k in range(N):
        w.write_raw(
            'joint_states',
            cdr.encode_joint_state(int(t[k]), NAMES, [np.sin(k / 50), k], [0.5, 0.25], [1.0, -k]),
            int(t[k]),
        )
        w.write_raw('effort_commands', cdr.encode_float64_multiarray([k, -k]), int(t[k]) + 1)
    w.write_joint_states(
        'controller/tracking_error',
        t,
        NAMES,  # logged after the stream
        np.column_stack([np.arange(N), -np.arange(N)]) * 1e-3,
        np.zeros((N, 2)),
        log_times_ns=t + N * 1_000_000,
    )
    return w.close(), t


def _check_read(folder, t):
    b = read_bag(folder)
    assert not b.truncated
    js = b['joint_states']
    assert len(js) == N and np.array_equal(js.stamps_ns, t)
    assert np.array_equal(js.position[:, 1], np.arange(N))
    assert np.array_equal(js.effort[:, 1], -np.arange(N))
    assert np.array_equal(b['effort_commands'].data[:, 0], np.arange(N))
    assert np.allclose(b['controller/tracking_error'].position[:, 0], np.arange(N) * 1e-3)
    assert b.custom_data['sim_parameters'] == 'model: rigid_2link\n'
    return b


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_compressed_bag_read_by_independent_decoders_and_ours(tmp_path, compression):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    folder = tmp_path / compression
    md, t = _write(folder, compression)
    assert md['message_count'] == 3 * N
    path = folder / f'{compression}_0.mcap'
    assert chunk_compression(path) == compression
    # the independent reader: every chunk compressed, every message decoded
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) > 5
        assert all(
            ci.compression == compression and ci.compressed_size < ci.uncompressed_size
            for ci in summary.chunk_indexes
        )
        seen = {}
        for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            i = seen.get(channel.topic, 0)
            seen[channel.topic] = i + 1
            if channel.topic == '/joint_states':
                assert list(msg.position) == [np.sin(i / 50), i]
                assert message.log_time == t[i]
            elif channel.topic == '/effort_commands':
                assert list(msg.data) == [i, -i]
    assert seen == {'/joint_states': N, '/effort_commands': N, '/controller/tracking_error': N}
    run_check_bag(folder, '--expect-topic', f'/joint_states:sensor_msgs/msg/JointState:{N}')
    _check_read(folder, t)
    # rosbag2 writes empty compression fields for storage-internal (preset) compression
    doc = yaml.safe_load(open(folder / 'metadata.yaml'))['rosbag2_bagfile_information']
    assert doc['compression_format'] == '' and doc['compression_mode'] == ''
    # much smaller than the same bag uncompressed
    plain, _ = _write(tmp_path / 'plain', 'none')
    assert os.path.getsize(path) < 0.6 * os.path.getsize(tmp_path / 'plain' / 'plain_0.mcap')
    assert chunk_compression(tmp_path / 'plain' / 'plain_0.mcap') == ''


def test_unknown_compression_is_refused(tmp_path):
    with pytest.raises(BagWriteError, match='compression must be one of none, zstd, lz4'):
        BagWriter(tmp_path / 'x', compression='gzip')


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_cut_compressed_bag_reads_a_prefix_and_recovers(tmp_path, compression):
    """The file as a SIGKILL leaves it: complete (flushed) compressed chunks, no summary."""
    folder = tmp_path / 'live'
    w = BagWriter(folder, compression=compression, chunk_size=5000, metadata_snapshot_s=0.0)
    w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
    for k in range(2000):
        w.write_raw('joint_states', cdr.encode_joint_state(k * 1000, NAMES, [k, 0.0]), k * 1000)
    w.maybe_flush()
    cut = tmp_path / 'cut'
    shutil.copytree(folder, cut)  # what is on disk now, writer still open
    w.close()
    with pytest.warns(BagTruncatedWarning):
        b = read_bag(cut)
    m = len(b['joint_states'])
    assert b.truncated and 1500 < m <= 2000
    assert np.array_equal(b['joint_states'].position[:, 0], np.arange(m))
    md = recover_bag(cut)
    assert md['message_count'] == m
    assert chunk_compression(cut / 'live_0.mcap') == compression
    run_check_bag(cut)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert len(read_bag(cut)['joint_states']) == m


def _rewrite_with_mcap_library(src_folder, dst_folder, compression):
    """The same bag (schemas, channels with their metadata, rosbag2 records, messages,
    metadata.yaml) written by the `mcap` library's own writer with chunk compression."""
    from mcap.writer import CompressionType, Writer

    os.makedirs(dst_folder)
    name = [f for f in os.listdir(src_folder) if f.endswith('.mcap')][0]
    scan = scan_mcap(os.path.join(src_folder, name))
    with open(os.path.join(dst_folder, name), 'wb') as f:
        w = Writer(
            f,
            compression={'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}[compression],
            chunk_size=64 * 1024,
        )
        w.start(profile='ros2', library='mcap python (test)')
        sids = {sid: w.register_schema(n, enc, data) for sid, (n, enc, data) in scan.schemas.items()}
        cids = {
            cid: w.register_channel(topic, enc, sids[sid], meta)
            for cid, (topic, sid, enc, meta) in scan.channels.items()
        }
        for rec_name, meta in scan.metadata:
            w.add_metadata(rec_name, meta)
        for i in np.argsort(scan.log, kind='stable').tolist():
            w.add_message(
                cids[int(scan.ch[i])], int(scan.log[i]), scan.payload(i), int(scan.pub[i]), int(scan.seq[i])
            )
        w.finish()
    shutil.copy(os.path.join(src_folder, 'metadata.yaml'), dst_folder)
    return os.path.join(dst_folder, name)


def test_mcap_library_zstd_bag_through_analyze_bag(tmp_path):
    from robot_hinf_control.analysis import bag_runs as A
    from robot_hinf_control.analysis.evaluate import parse_window
    from robot_hinf_control.simulation.experiment import run_offline

    src = tmp_path / 'paper'
    run_offline(os.path.join(ROOT, 'config', 'paper_rigid.yaml'), str(src), duration=2.0)
    dst = tmp_path / 'zstd' / 'paper'
    path = _rewrite_with_mcap_library(str(src), str(dst), 'zstd')
    assert chunk_compression(path) == 'zstd'
    window = parse_window(None)
    a0 = A.analyze_bag(str(src), window)
    a1 = A.analyze_bag(str(dst), window)

    def doc(a):
        d = json.loads(json.dumps(a.as_dict(), default=str))
        for k in ('path', 'name', 'bag'):
            d.pop(k, None)
        return d

    d0 = doc(a0)
    assert len(json.dumps(d0)) > 500  # the whole metrics document, not an empty shell
    assert doc(a1) == d0
    b = read_bag(str(dst))
    assert len(b['joint_states']) == 2001 and 'controller_parameters' in b.custom_data


# ------------------------------------------------------------------- the recorder node
def test_recorder_records_zstd(tmp_path):
    pytest.importorskip('rclpy')
    import test_recorder as R
    import rclpy

    os.environ['ROS_DOMAIN_ID'] = str(R.DOMAIN)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=R.DOMAIN)
    out = tmp_path / 'rec'
    proc = R.start_recorder(out, '-p', 'compression:=zstd', '-p', 'topics:=[joint_states, effort_commands]')
    pub = None
    n = 300
    try:
        pub = R.Publisher(ctx)
        topics = ['joint_states', 'effort_commands']
        pub.wait_matched(topics)
        for k in range(n):
            pub.publish_step(k, topics)
        import time

        time.sleep(1.0)
        rc = R.stop(proc)
    finally:
        R.cleanup(proc, pub)
        rclpy.shutdown(context=ctx)
    log = open(str(out) + '.log').read()
    assert rc == 0, log
    assert chunk_compression(out / 'rec_0.mcap') == 'zstd', log
    run_check_bag(out, '--expect-topic', f'/joint_states:sensor_msgs/msg/JointState:{n}')
    b = read_bag(out)
    assert np.array_equal(b['joint_states'].position[:, 0], np.arange(n))
    assert np.array_equal(b['effort_commands'].data[:, 0], np.arange(n))
    doc = yaml.safe_load(open(out / 'metadata.yaml'))['rosbag2_bagfile_information']
    assert doc['compression_format'] == '' and doc['message_count'] == 2 * n
