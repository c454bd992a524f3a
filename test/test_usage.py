"""`--help` / `-h` of the node executables: usage from the parameter table, exit 0, no node.

The real console scripts (and `python -m sim_node.node`) run as subprocesses in an empty
temporary working directory, so a help request that started the recorder would leave its
default `bags/<UTC timestamp>` folder behind.
"""

import os
import subprocess
import sys

import pytest

import domains
from robot_hinf_control import params as P
from robot_hinf_control.nodes.usage import usage_requested, usage_text

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
EXES = {'sim': 'sim_node', 'controller': 'controller_node', 'recorder': 'bag_recorder'}
TOPICS = {
    'sim': ['effort_commands', 'joint_states', 'disturbance', 'sim/true_parameters'],
    'controller': [
        'joint_states',
        'effort_commands',
        'controller/parameter_estimates',
        'controller/reference',
        'controller/tracking_error',
    ],
    'recorder': ['joint_states', '/parameter_events', 'metadata.yaml'],
}


def _env():
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domains.reserve(50, 50))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    return env


def _run(cmd, cwd):
    return subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=60)


def _check_output(node, out):
    for p in P.TABLES[node]:
        assert f'  {p.name} ({p.type}, default ' in out, p.name
        assert p.description in out
    for t in TOPICS[node]:
        assert t in out, t
    assert '--ros-args -p ' in out and '--params-file' in out
    assert 'README.md' in out and 'interfaces.md' in out


@pytest.mark.parametrize('node', sorted(EXES))
@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_executable_help_exits_0_without_a_node(tmp_path, node, flag):
    exe = os.path.join(BIN, EXES[node])
    if not os.path.exists(exe):
        pytest.skip(f'{exe} not installed')
    proc = _run([exe, flag], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f'usage: {EXES[node]} ')
    _check_output(node, proc.stdout)
    assert os.listdir(tmp_path) == []  # no bags/<timestamp> folder, nothing at all
    assert '[INFO]' not in proc.stderr and 'recorder ready' not in proc.stderr


def test_module_help_and_ros_args_after_help(tmp_path):
    proc = _run([sys.executable, '-m', 'sim_node.node', '--help'], tmp_path)
    assert proc.returncode == 0, proc.stderr
    _check_output('sim', proc.stdout)
    # help before --ros-args wins; the ROS arguments are not even parsed
    proc = _run([os.path.join(BIN, 'bag_recorder'), '-h', '--ros-args', '-p', 'output:=x'], tmp_path)
    assert proc.returncode == 0, proc.stderr
    _check_output('recorder', proc.stdout)
    assert os.listdir(tmp_path) == []


def test_usage_text_marks_live_and_read_only():
    for node in EXES:
        lines = usage_text(node).splitlines()
        for p in P.TABLES[node]:
            head = [ln for ln in lines if ln.startswith(f'  {p.name} ({p.type}, default ')]
            assert len(head) == 1, p.name
            assert head[0].endswith(', read-only)' if p.read_only else ', live)'), head
            if p.choices:
                assert ' | '.join(p.choices) in head[0]
    text = usage_text('controller')
    assert '  law (string, default adaptive_hinf, range adaptive_hinf | ' in text
    assert '  gamma (double, default 0.1' in text


def test_only_arguments_before_ros_args_count():
    assert usage_requested(['--help'])
    assert usage_requested(['-h', '--ros-args', '-p', 'a:=1'])
    assert not usage_requested([])
    assert not usage_requested(['--ros-args', '-p', 'output:=-h'])
    assert not usage_requested(['--ros-args', '-r', '__node:=x', '--', '--help'])
    assert not usage_requested(['--helpful'])
