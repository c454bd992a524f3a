"""Config and parameter type errors, and run_experiment's output folder (what a ROS engineer
trips over): real files, the real command-line tools and nodes as subprocesses, no mocks.

* ``params.coerce`` is strict like ROS: ``gamma: true`` is not 1.0, ``substeps: 2.5`` is not 2,
  an array is not a mix of types; the message names the parameter.
* ``run_experiment CONFIG --offline`` exits 2 with one line naming the key; the nodes exit 1
  with one line ``<node>: invalid configuration: ...`` and no traceback.
* ``disturbance.t_end < disturbance.t_start`` is an error naming both keys (offline, sim node).
* ``run_experiment --output DIR`` refuses an existing non-empty DIR (offline and graph mode)
  unless ``--force``.
"""

import os
import subprocess
import sys

import pytest
import yaml

from ros_fixtures import ROOT, ros_env, write_params

from robot_hinf_control import params as P

TIMEOUT = 120


def run_tool(module, *args, timeout=TIMEOUT):
    return subprocess.run(
        [sys.executable, '-m', module, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=ros_env(),
    )


def run_experiment(*args, timeout=TIMEOUT):
    return run_tool('robot_hinf_control.cli.run_experiment', *args, timeout=timeout)


def lines(text):
    return [ln for ln in text.splitlines() if ln.strip()]


def one_line_error(proc, code):
    """The process failed with ``code`` and said so in exactly one stderr line."""
    out = proc.stdout + proc.stderr
    assert proc.returncode == code, out[-3000:]
    assert 'Traceback' not in out, out[-3000:]
    err = lines(proc.stderr)
    assert len(err) == 1, proc.stderr
    return err[0]


def offline_config(tmp_path, sim=None, controller=None):
    return write_params(
        tmp_path / 'cfg.yaml',
        sim={'duration': 0.05, **(sim or {})},
        controller=dict(controller or {}),
        recorder={},
    )


# ------------------------------------------------------------------------------ coerce


@pytest.mark.parametrize(
    'node,name,value,why',
    [
        ('controller', 'gamma', True, "parameter 'controller.gamma' expects double, got True"),
        ('controller', 'gamma', False, "parameter 'controller.gamma' expects double, got False"),
        ('controller', 'gamma', 'fast', "parameter 'controller.gamma' expects double, got 'fast'"),
        ('controller', 'gamma', [0.1], "parameter 'controller.gamma' expects double, got [0.1]"),
        ('sim', 'substeps', True, "parameter 'sim.substeps' expects integer, got True"),
        ('sim', 'substeps', 2.5, "parameter 'sim.substeps' expects integer, got 2.5 (not a whole number)"),
        ('sim', 'substeps', float('inf'), "parameter 'sim.substeps' expects integer"),
        ('sim', 'mass', [10.0, True], "parameter 'sim.mass' expects double_array, got [10.0, True]"),
        ('sim', 'mass', [10.0, 'x'], "parameter 'sim.mass' expects double_array, got [10.0, 'x']"),
        ('sim', 'mass', [[10.0, 5.0]], "parameter 'sim.mass' expects double_array"),
        ('sim', 'mass', 'heavy', "parameter 'sim.mass' expects double_array, got 'heavy'"),
        ('sim', 'publish_clock', 1, "parameter 'sim.publish_clock' expects bool, got 1"),
        ('sim', 'publish_clock', 'maybe', "parameter 'sim.publish_clock' expects bool"),
        ('sim', 'mode', 5, "parameter 'sim.mode' expects string, got 5"),
        ('recorder', 'topics', ['joint_states', 5], "parameter 'recorder.topics' expects string_array"),
        ('recorder', 'topics', {'a': 1}, "parameter 'recorder.topics' expects string_array"),
    ],
)
def test_coerce_refuses_wrong_types_naming_the_parameter(node, name, value, why):
    with pytest.raises(ValueError) as exc:
        P.coerce(node, name, value)
    assert str(exc.value).startswith(why), str(exc.value)


def test_coerce_still_accepts_what_ros_accepts():
    assert P.coerce('sim', 'gravity', 0) == 0.0 and isinstance(P.coerce('sim', 'gravity', 0), float)
    assert P.coerce('controller', 'gamma', '1e-3') == 1e-3  # PyYAML: '1e-3' is a string
    assert P.coerce('sim', 'substeps', 2) == 2
    assert P.coerce('sim', 'substeps', 2.0) == 2 and isinstance(P.coerce('sim', 'substeps', 2.0), int)
    assert P.coerce('sim', 'mass', [10, 5.0]) == [10.0, 5.0]
    assert P.coerce('sim', 'effort_limit', 300) == [300.0]  # one value for every joint
    assert P.coerce('sim', 'publish_clock', True) is True
    assert P.coerce('sim', 'publish_clock', 'false') is False
    assert P.coerce('recorder', 'topics', 'joint_states') == ['joint_states']
    assert P.coerce('controller', 'kp', []) == []
    # ranges and defaults are unchanged
    with pytest.raises(ValueError, match=r"'controller.gamma' = 0.0001 outside \[0.001, 1000.0\]"):
        P.coerce('controller', 'gamma', 1e-4)
    assert P.defaults('controller')['gamma'] == 0.1 and P.defaults('sim')['substeps'] == 1


# --------------------------------------------------------------- offline: exit 2, one line


@pytest.mark.parametrize(
    'sim,controller,key,text',
    [
        ({}, {'gamma': True}, 'controller.gamma', 'expects double, got True'),
        ({'substeps': 2.5}, {}, 'sim.substeps', 'expects integer, got 2.5'),
        ({'mass': [10.0, 'x']}, {}, 'sim.mass', 'expects double_array'),
        ({'publish_clock': 1}, {}, 'sim.publish_clock', 'expects bool, got 1'),
    ],
)
def test_offline_bad_type_exits_2_with_one_line_naming_the_key(tmp_path, sim, controller, key, text):
    cfg = offline_config(tmp_path, sim, controller)
    proc = run_experiment(cfg, '--offline', '--output', tmp_path / 'bag')
    line = one_line_error(proc, 2)
    assert f"'{key}'" in line and text in line, line
    assert not (tmp_path / 'bag').exists()


@pytest.mark.parametrize('profile', ['steps', 'paper'])
def test_offline_inverted_disturbance_window_names_both_keys(tmp_path, profile):
    cfg = offline_config(
        tmp_path, {'disturbance.profile': profile, 'disturbance.t_start': 5.0, 'disturbance.t_end': 2.0}
    )
    proc = run_experiment(cfg, '--offline', '--output', tmp_path / 'bag')
    line = one_line_error(proc, 2)
    assert 'disturbance.t_end' in line and 'disturbance.t_start' in line, line
    assert not (tmp_path / 'bag').exists()


def test_disturbance_window_check_in_the_core():
    from robot_hinf_control.model.disturbance import make_disturbance

    with pytest.raises(ValueError, match=r'disturbance\.t_end = 2 is before disturbance\.t_start = 5'):
        make_disturbance({'profile': 'none', 't_start': 5.0, 't_end': 2.0}, 2)
    with pytest.raises(ValueError, match=r'disturbance\.t_end > disturbance\.t_start'):
        make_disturbance({'profile': 'steps', 't_start': 5.0, 't_end': 5.1}, 2)
    make_disturbance({'profile': 'steps', 't_start': 1.0, 't_end': 9.0}, 2)  # the default window


# ------------------------------------------------------------- nodes: exit 1, one line


def run_node(module, params, timeout=60):
    return subprocess.run(
        [sys.executable, '-m', module, '--ros-args', '--params-file', params],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=ros_env(),
    )


def test_controller_node_refuses_bool_gamma_in_one_line(tmp_path):
    params = write_params(tmp_path / 'p.yaml', controller={'gamma': True})
    line = one_line_error(run_node('robot_hinf_control.nodes.controller_node', params), 1)
    assert line.startswith('controller: invalid configuration: ') and 'gamma' in line, line
    assert "expects double, got True" in line, line


def test_sim_node_refuses_fractional_substeps_in_one_line(tmp_path):
    params = write_params(tmp_path / 'p.yaml', sim={'substeps': 2.5})
    line = one_line_error(run_node('sim_node.node', params), 1)
    assert line.startswith('sim: invalid configuration: ') and "'sim.substeps'" in line, line


def test_sim_node_takes_a_whole_double_for_an_integer_like_offline(tmp_path):
    """``substeps: 2.0`` is 2 offline; the node agrees (rclpy alone would refuse the DOUBLE)."""
    from ros_fixtures import NodeProcess

    params = write_params(tmp_path / 'p.yaml', sim={'substeps': 2.0})
    node = NodeProcess('sim_node.node', tmp_path / 'sim.log', params_file=params)
    try:
        started = node.wait_log("model 'rigid_2link'", 60)
    finally:
        rc = node.stop()
    log = node.log()
    assert started and 'invalid configuration' not in log, log[-3000:]
    assert rc == 0, log[-3000:]


def test_sim_node_refuses_inverted_disturbance_window_in_one_line(tmp_path):
    params = write_params(
        tmp_path / 'p.yaml',
        sim={'disturbance.profile': 'steps', 'disturbance.t_start': 5.0, 'disturbance.t_end': 2.0},
    )
    line = one_line_error(run_node('sim_node.node', params), 1)
    assert (
        line.startswith('sim: invalid configuration: ')
        and 'disturbance.t_end' in line
        and 'disturbance.t_start' in line
    ), line


# --------------------------------------------------------------------- --output / --force


def _non_empty(folder):
    folder.mkdir()
    (folder / 'notes.txt').write_text('keep me\n')
    (folder / 'old_0.mcap').write_bytes(b'not a bag')
    (folder / 'metadata.yaml').write_text('stale: true\n')
    return folder


def test_offline_refuses_a_non_empty_output_unless_force(tmp_path):
    cfg = offline_config(tmp_path)
    out = _non_empty(tmp_path / 'bag')
    proc = run_experiment(cfg, '--offline', '--output', out)
    line = one_line_error(proc, 2)
    assert str(out) in line and 'not empty' in line and '--force' in line, line
    assert (out / 'metadata.yaml').read_text() == 'stale: true\n'  # nothing touched
    proc = run_experiment(cfg, '--offline', '--output', out, '--force')
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(os.listdir(out)) == ['bag_0.mcap', 'metadata.yaml', 'notes.txt']
    md = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert md['relative_file_paths'] == ['bag_0.mcap']
    a = run_tool('robot_hinf_control.cli.analyze_bag', out)
    assert a.returncode == 0, a.stderr[-3000:]
    # a bad config with --force leaves the old folder alone (checked before anything is removed)
    proc = run_experiment(
        offline_config(tmp_path, controller={'gamma': True}), '--offline', '--output', out, '--force'
    )
    one_line_error(proc, 2)
    assert (out / 'bag_0.mcap').is_file()


def test_graph_mode_refuses_a_non_empty_output_in_one_line(tmp_path):
    cfg = write_params(
        tmp_path / 'cfg.yaml', sim={'mode': 'lockstep', 'duration': 0.2}, controller={}, recorder={}
    )
    out = _non_empty(tmp_path / 'bag')
    line = one_line_error(run_experiment(cfg, '--output', out), 2)
    assert str(out) in line and 'not empty' in line, line
    assert (out / 'old_0.mcap').read_bytes() == b'not a bag'


def test_graph_mode_force_replaces_the_bag(tmp_path):
    pytest.importorskip('robot_hinf_control.nodes.bag_recorder')
    cfg = write_params(
        tmp_path / 'cfg.yaml', sim={'mode': 'lockstep', 'duration': 0.2}, controller={}, recorder={}
    )
    out = _non_empty(tmp_path / 'bag')
    proc = run_experiment(cfg, '--output', out, '--force', timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert sorted(os.listdir(out)) == ['bag_0.mcap', 'metadata.yaml', 'notes.txt']
    md = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count'] for t in md['topics_with_message_count']}
    assert counts['/joint_states'] == 201, counts


# -------------------------------------------- strictness parity, parameter dumps (issue 17)


@pytest.mark.parametrize(
    'module,node,section',
    [
        ('robot_hinf_control.nodes.controller_node', 'controller', {'controller': {'gama': 0.3}}),
        ('sim_node.node', 'sim', {'sim': {'durration': 1.0}}),
    ],
)
def test_node_refuses_a_misspelled_parameter_as_offline_does(tmp_path, module, node, section):
    """``gama: 0.3``: run_experiment --offline refuses it; so does the node (rclpy alone would
    leave it undeclared and run with gamma 0.1)."""
    params = write_params(tmp_path / 'p.yaml', **section)
    (name,) = section[node]
    line = one_line_error(run_node(module, params), 1)
    assert (
        line.startswith(f'{node}: invalid configuration: ')
        and f"unknown parameter '{node}.{name}'" in line
        and 'misspelled' in line
    ), line
    off = one_line_error(
        run_experiment(offline_config(tmp_path, **section), '--offline', '--output', tmp_path / 'o'), 2
    )
    assert f"unknown parameter '{node}.{name}'" in off, off


def dump_parameters(probe, node):
    """What ``ros2 param dump /<node>`` writes (ros2param's format: the node's every parameter,
    dotted names nested, block style), from the node's list/get_parameters services."""
    from rcl_interfaces.srv import GetParameters, ListParameters

    names = probe.call(ListParameters, f'/{node}/list_parameters', ListParameters.Request()).result.names
    values = probe.call(
        GetParameters, f'/{node}/get_parameters', GetParameters.Request(names=list(names))
    ).values
    from robot_hinf_control.analysis.topics import _param_value

    body = {}
    for name, v in zip(names, values):
        d = body
        *path, last = name.split('.')
        for p in path:
            d = d.setdefault(p, {})
        d[last] = _param_value(v)
    return {f'/{node}': {'ros__parameters': body}}, dict(zip(names, map(_param_value, values)))


@pytest.mark.parametrize(
    'module,node,ready',
    [
        ('robot_hinf_control.nodes.controller_node', 'controller', 'controller ready'),
        ('sim_node.node', 'sim', "model 'rigid_2link'"),
    ],
)
def test_a_parameter_dump_restarts_the_node_with_the_same_parameters(tmp_path, module, node, ready):
    """Every empty array (``joints: []``, ``kp: []``) and the ROS-owned parameters
    (use_sim_time, qos_overrides) of a dump are taken: the restarted node has the dumped
    values, also ``alpha3_per_joint: []`` accepted as offline."""
    from ros_fixtures import NodeProcess, shared_probe

    cfg = os.path.join(ROOT, 'config', 'paper_rigid.yaml')
    probe = shared_probe()
    first = NodeProcess(module, tmp_path / 'first.log', cfg)
    try:
        assert first.wait_log(ready, 120), first.log()
        dump, before = dump_parameters(probe, node)
    finally:
        assert first.stop() == 0, first.log()[-3000:]
    empty = sorted(k for k, v in before.items() if v == [])
    assert empty, before  # the case of the issue: the dump holds empty arrays
    if node == 'controller':
        assert {'joints', 'alpha3_per_joint'} <= set(empty), empty
    path = tmp_path / 'dump.yaml'
    path.write_text(yaml.safe_dump(dump, default_flow_style=False))
    again = NodeProcess(module, tmp_path / 'again.log', path)
    try:
        assert again.wait_log(ready, 120), again.log()
        _, after = dump_parameters(probe, node)
    finally:
        assert again.stop() == 0, again.log()[-3000:]
    assert after == before
    assert 'invalid configuration' not in again.log()
