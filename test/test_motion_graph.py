"""Starting off the reference and wall-clock stamps, over the ROS graph (real processes, DDS).

* config/panda_offset.yaml (the Panda 0.4 rad off its reference on every joint) through
  ``run_experiment`` in lockstep: exit 0, no safety stop, and the analysis of the recorded bag
  (which rebuilds the transfer the controller planned, analysis.tracked_reference) gives the
  offline run's numbers.
* A driver stamping its states with its own wall clock at 100 Hz and 1 kHz (time.time_ns(),
  the publisher's clock, with the jitter of a Python loop): 0 rejected, 0 restarts.
"""

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_fixtures import ros_env  # noqa: E402
from test_nodes import controller_process  # noqa: E402

from robot_hinf_control.simulation import experiment as E  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


UR5E_OFF = '[0.8,-0.5,2.1,-1.0,-0.77,0.9]'  # config/ur5e.yaml's profile start + 0.4 rad


@pytest.mark.parametrize(
    'name, extra', [('panda_offset.yaml', []), ('ur5e.yaml', [f'sim.initial_positions={UR5E_OFF}'])]
)
def test_arm_started_off_its_reference_over_the_graph(tmp_path, name, extra):
    cfg = os.path.join(ROOT, 'config', name)
    out = tmp_path / 'graph'
    sets = [a for x in extra for a in ('--set', x)]
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'robot_hinf_control.cli.run_experiment',
            cfg,
            '--duration',
            '1.5',
            '--output',
            str(out),
        ]
        + sets,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env=ros_env(),
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    doc = subprocess.run(
        [sys.executable, '-m', 'robot_hinf_control.cli.analyze_bag', str(out), '--json', '-'],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert doc.returncode == 0, doc.stderr
    (run,) = json.loads(doc.stdout)['bags'].values()
    over = E.parse_set(extra) if extra else None
    _, m, res = E.run_offline(cfg, str(tmp_path / 'offline'), duration=1.5, overrides=over)
    assert res.extra.get('diverged_at') is None
    assert run['samples'] == 1501 and run['loop']['answered'] == 1501
    np.testing.assert_allclose(run['metrics']['e1_rms'], m.e1_rms, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(run['metrics']['effort_peak'], m.effort_peak, rtol=1e-9)
    # the residual from the bag uses the transfer the controller tracked: V(0) has no
    # tracking term (the reference starts where the arm is), as offline
    assert abs(run['metrics']['v0'] - m.v0) <= 1e-9 * m.v0
    assert abs(run['metrics']['residual_max'] - m.residual_max) <= 1e-9 * max(m.v0, 1.0)
    assert run['residual_ok'] is True


@pytest.fixture(scope='module')
def wall_controller(tmp_path_factory):
    yield from controller_process(
        tmp_path_factory,
        'wallctrl',
        {'law': 'adaptive_hinf', 'reference_time': 'first_state', 'reference.source': 'hold'},
    )


@pytest.mark.parametrize('rate_hz, seconds', [(100.0, 3.0), (1000.0, 2.0)])
def test_wall_clock_stamps_from_the_publisher_are_all_accepted(wall_controller, rate_hz, seconds):
    _proc, fake = wall_controller
    st0, v0 = fake.fresh_diag()
    before = {k: float(v0.get(k, 0)) for k in ('rejected_total', 'restarts', 'steps', 'skipped_states')}
    n = int(rate_hz * seconds)
    sent = []

    def driver():
        period = 1.0 / rate_hz
        nxt = time.monotonic()
        for _ in range(n):
            t_ns = time.time_ns()  # the driver's own clock, taken, then sent
            fake.state(t_ns, position=(0.2, -0.3), velocity=(0.0, 0.0))
            sent.append(t_ns)
            nxt += period
            time.sleep(max(nxt - time.monotonic(), 0.0))

    th = threading.Thread(target=driver)
    th.start()
    th.join(timeout=seconds * 10 + 30)
    assert not th.is_alive()
    assert fake.probe.wait_for(lambda: True, 0.5) or True
    time.sleep(1.2)
    st, v = fake.fresh_diag()
    after = {k: float(v.get(k, 0)) for k in before}
    assert after['rejected_total'] - before['rejected_total'] == 0, (st.message, v)
    assert after['restarts'] - before['restarts'] == 0, (st.message, v)
    # every state was answered or (newest-wins) skipped; none lost to the gate
    handled = (after['steps'] - before['steps']) + (after['skipped_states'] - before['skipped_states'])
    assert handled == n, (handled, n)
    # it holds the measured position: the commands are the hold torque, not a runaway
    u = np.array(fake.commands()[-1].data)
    assert np.all(np.isfinite(u)) and np.abs(u).max() < 300.0
