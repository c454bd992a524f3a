"""robot_hinf_control.launch.run_graph (real processes) and the install layout ``ros2 run`` needs."""

import os
import shutil
import subprocess
import sys

import pytest
import yaml

from ros_fixtures import ROOT, ros_env, write_params

CHECK_BAG = os.path.join(os.path.dirname(ROOT), 'shared', 'tools', 'check_bag.py')


def test_ros_value_formatting():
    from robot_hinf_control.launch import ros_value

    assert ros_value('sim', 'gravity', 0) == '0.0'
    assert ros_value('sim', 'mass', [1, 2]) == '[1.0, 2.0]'
    assert ros_value('sim', 'mode', 'lockstep') == 'lockstep'
    assert ros_value('sim', 'publish_clock', True) == 'true'
    assert ros_value('sim', 'substeps', 2) == '2'
    assert ros_value('controller', 'kp', []) == '[]'
    with pytest.raises(ValueError):
        ros_value('sim', 'mode', 'warp')


def test_run_graph_lockstep_records_every_sample(tmp_path, monkeypatch):
    pytest.importorskip('robot_hinf_control.nodes.bag_recorder')
    from robot_hinf_control.launch import run_graph

    for k, v in ros_env().items():
        monkeypatch.setenv(k, v)
    cfg = write_params(
        tmp_path / 'cfg.yaml',
        sim={'mode': 'lockstep', 'duration': 5.0, 'initial_positions': [0.05, 0.0]},
        controller={'law': 'adaptive_hinf'},
        recorder={},
    )
    bag = run_graph(
        cfg,
        str(tmp_path / 'bag'),
        duration=0.5,
        overrides={'controller': {'gamma': 0.2}, 'sim': {'gravity': 9}},
        log_dir=str(tmp_path / 'logs'),
    )
    assert os.path.isdir(bag)
    with open(os.path.join(bag, 'metadata.yaml')) as f:
        md = yaml.safe_load(f)['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count'] for t in md['topics_with_message_count']}
    n = 501
    for topic in (
        '/joint_states',
        '/disturbance',
        '/controller/tracking_error',
        '/controller/reference',
        '/controller/parameter_estimates',
    ):
        assert counts.get(topic) == n, (topic, counts)
    # every state answered once; the controller's SIGINT adds its stop command (answering no
    # state, stamp -2: stop_behavior.shutdown), and nothing answers no state otherwise
    from robot_hinf_control.bag.reader import read_bag

    ans = read_bag(bag)['effort_commands'].answered_ns
    assert int((ans >= 0).sum()) == n and sorted(set(ans[ans < 0].tolist())) in ([], [-2]), ans[ans < 0]
    assert counts.get('/sim/true_parameters') == 1
    custom = md.get('custom_data') or {}
    ctrl = yaml.safe_load(custom['controller_parameters'])
    sim = yaml.safe_load(custom['sim_parameters'])
    assert ctrl['gamma'] == 0.2 and sim['gravity'] == 9.0 and sim['duration'] == 0.5
    if os.path.isfile(CHECK_BAG):
        proc = subprocess.run(
            [sys.executable, CHECK_BAG, bag, '--strict'], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]


def test_run_graph_refuses_unbounded_run(tmp_path):
    from robot_hinf_control.launch import run_graph

    cfg = write_params(tmp_path / 'cfg.yaml', sim={'duration': 0.0})
    with pytest.raises(ValueError, match='duration'):
        run_graph(cfg, str(tmp_path / 'bag'))


def _copy_package(dst):
    for name in (
        'setup.py',
        'setup.cfg',
        'package.xml',
        'resource',
        'robot_hinf_control',
        'sim_node',
        'config',
        'launch',
    ):
        src = os.path.join(ROOT, name)
        if os.path.isdir(src):
            shutil.copytree(
                src, os.path.join(dst, name), ignore=shutil.ignore_patterns('__pycache__', '*.egg-info')
            )
        elif os.path.exists(src):
            shutil.copy2(src, dst)


EXES = ('sim_node', 'controller_node', 'bag_recorder', 'run_experiment', 'analyze_bag')


def test_colcon_style_install_layout(tmp_path):
    """What ``colcon build`` runs for ament_python (setup.py install with setup.cfg's
    install_scripts = $base/lib/robot_hinf_control): the layout ``ros2 run`` relies on."""
    src = tmp_path / 'src'
    src.mkdir()
    _copy_package(str(src))
    prefix = tmp_path / 'install'
    proc = subprocess.run(
        [
            sys.executable,
            'setup.py',
            '-q',
            'egg_info',
            '--egg-base',
            str(tmp_path),
            'build',
            '--build-base',
            str(tmp_path / 'build'),
            'install',
            '--prefix',
            str(prefix),
            '--single-version-externally-managed',
            '--record',
            str(tmp_path / 'record.txt'),
        ],
        cwd=str(src),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'robot_hinf_control').is_file()
    assert (prefix / 'share' / 'robot_hinf_control' / 'package.xml').is_file()
    assert (prefix / 'share' / 'robot_hinf_control' / 'launch' / 'graph.launch.py').is_file()
    for exe in EXES:
        path = prefix / 'lib' / 'robot_hinf_control' / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    site = [p for p in prefix.rglob('site-packages')][0]
    assert (site / 'sim_node' / 'node.py').is_file()
    assert (site / 'robot_hinf_control' / 'nodes' / 'controller_node.py').is_file()
    # the installed console script starts the real entry point (imports resolve)
    env = ros_env({'PYTHONPATH': str(site) + os.pathsep + os.environ.get('PYTHONPATH', '')})
    script = prefix / 'lib' / 'robot_hinf_control' / 'controller_node'
    code = (
        f'import runpy, sys; sys.argv = ["controller_node", "--ros-args", "-p", "gamma:=-1.0"]; '
        f'runpy.run_path({str(script)!r}, run_name="__main__")'
    )
    run = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=60, env=env, cwd=str(tmp_path)
    )
    assert run.returncode == 1 and 'gamma > 0' in run.stderr, run.stderr[-2000:]
    # a shipped config by its bare name, from a folder that has none: the installed share/
    script = prefix / 'lib' / 'robot_hinf_control' / 'run_experiment'
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    code = (
        f'import runpy, sys; sys.argv = ["run_experiment", "paper_rigid.yaml", "--offline", '
        f'"--duration", "0.01", "--output", "out"]; '
        f'runpy.run_path({str(script)!r}, run_name="__main__")'
    )
    # a hang guard only: the installed copy's kernels are compiled on this first run (numba's
    # cache is per source path), about a minute on 2 quiet cores, over 2 beside 4 CPU hogs
    run = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=600, env=env, cwd=str(elsewhere)
    )
    assert run.returncode == 0, run.stderr[-2000:]
    shipped = prefix / 'share' / 'robot_hinf_control' / 'config' / 'paper_rigid.yaml'
    assert f'offline run (sampled) of {shipped}' in run.stdout, run.stdout[-2000:]


def test_pip_install_layout(tmp_path):
    """The PyPI-wheels path: the wheel pip builds carries the ament index marker, package.xml
    and the console scripts that pip puts in bin/ (on PATH). The wheel is inspected rather than
    installed: ``pip install --prefix`` would first uninstall this very package from the venv."""
    import configparser
    import zipfile

    src = tmp_path / 'src'
    src.mkdir()
    _copy_package(str(src))
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'pip',
            'wheel',
            '-q',
            '--no-deps',
            '--no-build-isolation',
            '--no-index',
            '-w',
            str(tmp_path / 'dist'),
            '.',
        ],
        cwd=str(src),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    (wheel,) = (tmp_path / 'dist').glob('robot_hinf_control-*.whl')
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        data = [n for n in names if '.data/data/' in n]
        assert any(n.endswith('share/ament_index/resource_index/packages/robot_hinf_control') for n in data)
        assert any(n.endswith('share/robot_hinf_control/package.xml') for n in data)
        assert any(n.endswith('share/robot_hinf_control/config/paper_rigid.yaml') for n in data)
        assert 'sim_node/node.py' in names and 'robot_hinf_control/nodes/controller_node.py' in names
        (ep,) = [n for n in names if n.endswith('entry_points.txt')]
        cp = configparser.ConfigParser()
        cp.read_string(zf.read(ep).decode())
    scripts = dict(cp['console_scripts'])
    assert set(EXES) <= set(scripts)
    assert scripts['sim_node'] == 'sim_node.node:main'
    # and the venv this suite runs in has them on PATH (the README's pip path)
    for exe in EXES:
        assert os.access(os.path.join(os.path.dirname(sys.executable), exe), os.X_OK), exe


LAUNCH_FILE = os.path.join(ROOT, 'launch', 'graph.launch.py')


def test_package_xml_declares_what_the_code_imports():
    import xml.etree.ElementTree as ET

    deps = {e.text for e in ET.parse(os.path.join(ROOT, 'package.xml')).getroot().findall('exec_depend')}
    assert {'pinocchio', 'rclpy', 'launch', 'launch_ros'} <= deps, deps


def test_launch_file_compiles_and_starts_the_three_executables():
    """Everywhere: the file is valid Python naming the three executables (the ROS launch
    packages are not on PyPI, so the run below needs a ROS install)."""
    import ast

    with open(LAUNCH_FILE) as f:
        tree = ast.parse(f.read(), LAUNCH_FILE)
    names = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert {'bag_recorder', 'controller_node', 'sim_node', 'recorder ready', 'controller ready'} <= names
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description' for n in tree.body)


def test_launch_file_runs_the_graph_where_launch_is_importable(tmp_path):
    """``ros2 launch robot_hinf_control graph.launch.py`` (the same LaunchService ros2 launch
    runs): a lockstep run of 0.3 s records 301 samples of every topic. Needs this package
    installed in the ROS install's ament index (colcon build)."""
    pytest.importorskip('launch')
    pytest.importorskip('launch_ros')
    ament = pytest.importorskip('ament_index_python')
    try:
        ament.get_package_share_directory('robot_hinf_control')
    except Exception:  # noqa: BLE001 - PackageNotFoundError
        pytest.skip('robot_hinf_control is not in the ament index (colcon build it)')
    bag = tmp_path / 'bag'
    code = f"""
import sys
from launch import LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
ls = LaunchService(argv=[])
ls.include_launch_description(IncludeLaunchDescription(
    PythonLaunchDescriptionSource({LAUNCH_FILE!r}),
    launch_arguments={{'config': 'paper_rigid.yaml', 'duration': '0.3',
                       'output': {str(bag)!r}}}.items()))
sys.exit(ls.run())
"""
    proc = subprocess.run(
        [sys.executable, '-c', code],
        capture_output=True,
        text=True,
        timeout=300,
        env=ros_env(),
        cwd=str(tmp_path),
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    with open(bag / 'metadata.yaml') as f:
        md = yaml.safe_load(f)['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count'] for t in md['topics_with_message_count']}
    for topic in ('/joint_states', '/effort_commands', '/controller/tracking_error'):
        assert counts.get(topic) == 301, (topic, counts)
