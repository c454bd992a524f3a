"""run_experiment --offline end to end: the real command line, a real bag, independent readers."""

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
CHECK_BAG = os.path.join(os.path.dirname(ROOT), 'shared', 'tools', 'check_bag.py')
TOPICS = [
    '/joint_states',
    '/effort_commands',
    '/disturbance',
    '/sim/true_parameters',
    '/controller/parameter_estimates',
    '/controller/reference',
    '/controller/tracking_error',
]


def run_cli(*args, timeout=240):
    return subprocess.run(
        [os.path.join(BIN, 'run_experiment'), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope='module')
def paper_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp('offline') / 'paper'
    proc = run_cli('config/paper_rigid.yaml', '--offline', '--output', str(out))
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout


def decode_all(folder):
    mcaps = [f for f in os.listdir(folder) if f.endswith('.mcap')]
    assert len(mcaps) == 1
    msgs = {}
    with open(os.path.join(folder, mcaps[0]), 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return msgs


def test_summary_printed(paper_bag):
    _, out = paper_bag
    assert 'dissipation residual' in out and 'L2 ratio' in out
    resid = float(out.split('max_t R(t):')[1].split()[0])
    assert resid <= 1e-3 * 6.96


def test_bag_decodes_with_mcap_ros2_support(paper_bag):
    folder, _ = paper_bag
    msgs = decode_all(folder)
    assert sorted(msgs) == sorted(TOPICS)
    n = 10001  # k = 0..N at 1 kHz over 10 s
    for topic in TOPICS:
        assert len(msgs[topic]) == (1 if topic == '/sim/true_parameters' else n), topic
    js = [m for _, m in msgs['/joint_states']]
    assert list(js[0].name) == ['joint1', 'joint2']
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in js])
    np.testing.assert_array_equal(stamps, np.arange(n) * 1_000_000)
    err = [m for _, m in msgs['/controller/tracking_error']]
    e1 = np.array([m.position for m in err])
    q = np.array([m.position for m in js])
    ref = np.array([m.position for _, m in msgs['/controller/reference']])
    np.testing.assert_allclose(e1, q - ref, atol=1e-15)
    truth = msgs['/sim/true_parameters'][0][1]
    assert list(truth.name) == ['a1', 'a2', 'a3', 'a4', 'a5']
    est = msgs['/controller/parameter_estimates']
    assert list(est[0][1].name) == list(truth.name)
    np.testing.assert_allclose(est[0][1].position, np.array(truth.position) / 2)
    u = np.array([m.data for _, m in msgs['/effort_commands']])
    assert u.shape == (n, 2)
    # joint_states effort = the torque applied over the period ending at the stamp
    np.testing.assert_allclose(np.array([m.effort for m in js])[1:], u[:-1])


def test_custom_data_holds_both_nodes_parameters(paper_bag):
    folder, _ = paper_bag
    with open(os.path.join(folder, 'metadata.yaml')) as f:
        md = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert md['version'] == 9
    sim = yaml.safe_load(md['custom_data']['sim_parameters'])
    ctrl = yaml.safe_load(md['custom_data']['controller_parameters'])
    assert sim['rate_hz'] == 1000.0 and sim['disturbance.profile'] == 'paper'
    assert ctrl['law'] == 'adaptive_hinf' and ctrl['gamma'] == 0.1
    assert ctrl['adaptation_gain'] == [200.0]


def test_bag_passes_the_independent_checker(paper_bag):
    folder, _ = paper_bag
    if not os.path.exists(CHECK_BAG):
        pytest.skip('shared/tools/check_bag.py not beside the repository')
    proc = subprocess.run(
        [sys.executable, CHECK_BAG, str(folder), '--strict', '--rosbags', '-q'],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_set_and_duration_overrides(tmp_path):
    out = tmp_path / 'sl'
    proc = run_cli(
        'config/paper_rigid.yaml',
        '--offline',
        '--output',
        str(out),
        '--duration',
        '2',
        '--set',
        'controller.law=slotine_li',
        '--variant',
        'continuous',
    )
    assert proc.returncode == 0, proc.stderr
    msgs = decode_all(out)
    assert len(msgs['/joint_states']) == 2001
    with open(out / 'metadata.yaml') as f:
        md = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert yaml.safe_load(md['custom_data']['controller_parameters'])['law'] == 'slotine_li'


@pytest.mark.parametrize(
    'args, message',
    [
        (['--set', 'controller.beta1=2.0'], 'beta1 > 2'),
        (['--set', 'controller.alpha2=3.0'], 'mu1'),
        (['--set', 'controller.gamma=-1'], 'gamma > 0'),
        (['--set', 'nobody.gamma=1'], 'NODE.PARAM=VALUE'),
        (['--set', 'controller.nonsense=1'], "unknown parameter 'controller.nonsense'"),
        (['--set', 'sim.rate_hz=abc'], 'expects double'),
    ],
)
def test_bad_configuration_is_refused_clearly(tmp_path, args, message):
    proc = run_cli(
        'config/paper_rigid.yaml', '--offline', '--output', str(tmp_path / 'x'), '--duration', '0.1', *args
    )
    assert proc.returncode == 2
    assert message in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_offline_divergence_exits_3_naming_the_joint_and_the_limit(tmp_path):
    """As the graph run does (README, exit codes): the rigid law on the elastic arm without
    effort limits runs away; one stderr line in the sim node's words, the bag written."""
    out = tmp_path / 'div'
    proc = run_cli(
        'config/elastic.yaml',
        '--offline',
        '--output',
        str(out),
        '--duration',
        '1',
        '--set',
        'controller.law=adaptive_hinf',
        '--set',
        'controller.adaptation_gain=[200.0]',
        '--set',
        'sim.effort_limit=[0.0]',
        '--set',
        'controller.effort_limit=[0.0]',
    )
    assert proc.returncode == 3, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    import re

    m = re.match(
        r'run_experiment: plant diverged at t = ([0-9.]+) s: \|velocity\| of '
        r'(joint\d(_motor)?) = ([0-9.]+) rad/s > runaway_velocity 100 ',
        lines[0],
    )
    assert m, lines[0]
    assert float(m.group(4)) > 100.0
    assert 'CLOSED LOOP UNSTABLE' in proc.stdout
    msgs = decode_all(out)
    # the samples before the offending one are in the bag, the last one before t
    assert msgs['/joint_states'][-1][0] < float(m.group(1)) * 1e9


def test_a_shipped_config_by_its_bare_name_from_any_folder(tmp_path):
    """``run_experiment paper_rigid.yaml`` (or ``paper_rigid``) where no such file is: the
    shipped config (the source tree's here; colcon's share folder: test_launch.py)."""
    proc = subprocess.run(
        [
            os.path.join(BIN, 'run_experiment'),
            'paper_rigid',
            '--offline',
            '--duration',
            '0.01',
            '--output',
            'out',
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"offline run (sampled) of {os.path.join(ROOT, 'config', 'paper_rigid.yaml')}" in proc.stdout
    proc = subprocess.run(
        [os.path.join(BIN, 'run_experiment'), 'no_such_config.yaml', '--offline'],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 2 and 'no such file here nor among the shipped configs' in proc.stderr, (
        proc.stderr
    )
