"""A cold start says it is compiling: with an empty numba kernel cache the first process of
a source version compiles every kernel it calls (about a minute on a busy 2-core machine,
before the controller is ready); robot_hinf_control.jit says so on stderr at import, so a
node started by hand does not look hung. A warm cache says nothing."""

import subprocess
import sys

from ros_fixtures import ROOT, ros_env


def _run(args, cache):
    env = ros_env({'NUMBA_CACHE_DIR': str(cache)})
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=120, cwd=ROOT, env=env
    )


def test_an_empty_cache_is_announced_a_warm_one_is_not(tmp_path):
    cold = tmp_path / 'cold'
    proc = _run(['-c', 'import robot_hinf_control.jit'], cold)
    assert proc.returncode == 0, proc.stderr
    assert f'the numba kernel cache {cold} is empty: compiling the kernels now' in proc.stderr, proc.stderr
    warm = tmp_path / 'warm' / 'robot_hinf_control_x'
    warm.mkdir(parents=True)
    (warm / 'plant.plant_step-1.py311.nbi').write_bytes(b'')
    proc = _run(['-c', 'import robot_hinf_control.jit'], tmp_path / 'warm')
    assert proc.returncode == 0 and proc.stderr == '', proc.stderr


def test_the_controller_executable_says_it_before_anything_else(tmp_path):
    """``controller_node`` (here ``--help``, which stops before any kernel runs): the notice
    is its first line on stderr, naming the cache and how to compile ahead."""
    proc = _run(['-m', 'robot_hinf_control.nodes.controller_node', '--help'], tmp_path / 'c')
    assert proc.returncode == 0, proc.stderr
    first = proc.stderr.splitlines()[0]
    assert 'compiling the kernels now' in first and 'robot_hinf_control.warmup' in first, first
