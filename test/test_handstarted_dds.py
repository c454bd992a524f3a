"""The Fast DDS settings of the graph (0.25 s participant announcements, 0.1 s writer
heartbeats: robot_hinf_control.launch.discovery_profile) are applied by the nodes
themselves, so three nodes started by hand (``ros2 run``, no environment variable) perform
as under run_experiment; a profile the user chose (either environment variable, or the
``DEFAULT_FASTRTPS_PROFILES.xml`` Fast DDS loads from the working directory) or another RMW
is left alone."""

import subprocess
import sys

import pytest

from ros_fixtures import ros_env

from robot_hinf_control.launch import DISCOVERY_XML, apply_dds_profile, discovery_profile


def test_the_nodes_profile_unless_the_user_chose_one(tmp_path):
    env = {}
    path, ours = apply_dds_profile(env, cwd=str(tmp_path))
    assert ours and path == discovery_profile() == env['FASTRTPS_DEFAULT_PROFILES_FILE']
    with open(path) as f:
        assert f.read() == DISCOVERY_XML
    for var in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        env = {var: '/home/me/my_profile.xml'}
        assert apply_dds_profile(env, cwd=str(tmp_path)) == ('/home/me/my_profile.xml', False)
        assert env == {var: '/home/me/my_profile.xml'}
    env = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert apply_dds_profile(env, cwd=str(tmp_path)) == (None, False)
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env
    local = tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml'
    local.write_text(DISCOVERY_XML)
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}
    assert apply_dds_profile(env, cwd=str(tmp_path)) == (str(local), False)
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env


def _start(tmp_path, module, env_changes):
    env = ros_env()
    for var in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        env.pop(var, None)
    env.update(env_changes)
    log = open(tmp_path / 'node.log', 'w')
    proc = subprocess.Popen(
        [sys.executable, '-m', module, '--ros-args', '-p', 'duration:=0.0'],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=env,
        cwd=str(tmp_path),
    )
    return proc, log


@pytest.mark.parametrize('user', [False, True])
def test_a_node_started_by_hand_applies_it(tmp_path, user):
    import time

    mine = tmp_path / 'mine.xml'
    mine.write_text(DISCOVERY_XML.replace('robot_hinf_control_discovery', 'mine'))
    proc, log = _start(
        tmp_path, 'sim_node.node', {'FASTDDS_DEFAULT_PROFILES_FILE': str(mine)} if user else {}
    )
    try:
        end = time.monotonic() + 120  # a hang guard: the log line ends the wait
        text = ''
        while time.monotonic() < end and 'waiting for a joint_states subscriber' not in text:
            time.sleep(0.1)
            text = (tmp_path / 'node.log').read_text()
            assert proc.poll() is None, text
    finally:
        proc.terminate()
        try:
            rc = proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait(5)
        log.close()
    text = (tmp_path / 'node.log').read_text()
    want = (
        f'Fast DDS profile {mine} (yours)'
        if user
        else f'Fast DDS profile {discovery_profile()} (0.25 s announcements, 0.1 s heartbeats)'
    )
    assert want in text, text[-3000:]
    assert 'XMLPARSER' not in text and 'Error' not in text, text[-3000:]
    assert rc == 0, text[-3000:]
