"""The `ros` marker, set automatically: the fast inner loop is `bash scripts/test.sh -m "not ros"`.

Every test of a module that imports (anywhere in the file, also inside a function) rclpy,
launch / launch_ros, subprocess, multiprocessing, ros_fixtures, the package's ROS shells
(robot_hinf_control.nodes, .cli, .launch, sim_node) or a local module (test/, bench/) that does, is marked
`ros`: it may start a node, a process or DDS. The rest is the pure core (models, laws,
simulation, bags, analysis in one process). A new test file is covered
without anyone remembering the marker; a module can also mark itself with
`pytestmark = pytest.mark.ros`.
"""

import ast
import functools
import os

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
# local modules a test may import (test helpers, bench scripts): followed, so that a test
# importing a helper that starts processes is `ros` too
LOCAL_DIRS = (HERE, os.path.join(os.path.dirname(HERE), 'bench'))

# top-level module names whose import makes a test module `ros`
ROS_TOP = {'rclpy', 'launch', 'launch_ros', 'subprocess', 'multiprocessing', 'ros_fixtures', 'sim_node'}
# dotted prefixes inside the package: the ROS shells and the process launcher
ROS_PREFIXES = ('robot_hinf_control.nodes', 'robot_hinf_control.cli', 'robot_hinf_control.launch')


def _imported_names(path):
    with open(path, encoding='utf-8') as f:
        tree = ast.parse(f.read(), path)
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            # `from robot_hinf_control import launch` imports robot_hinf_control.launch
            names.update(f'{node.module}.{a.name}' for a in node.names)
    return names


@functools.lru_cache(maxsize=None)
def is_ros_module(path, _seen=()):
    """True if the test module at `path` (or a test module it imports) needs ROS or processes."""
    for name in _imported_names(path):
        if name.split('.')[0] in ROS_TOP or name.startswith(ROS_PREFIXES):
            return True
        top = name.split('.')[0]
        for d in LOCAL_DIRS:
            local = os.path.join(d, top + '.py')
            if (
                top != 'conftest'
                and os.path.isfile(local)
                and local != path
                and local not in _seen
                and is_ros_module(local, _seen + (path,))
            ):
                return True
    return False


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = str(getattr(item, 'path', '') or item.fspath)
        if path.endswith('.py') and is_ros_module(os.path.abspath(path)):
            item.add_marker(pytest.mark.ros)
