"""Two graphs started by hand in one ROS domain, /arm1 and /arm2 (each: recorder,
controller, sim with the same params file, ``-r __ns:=/armN``), one live gain change in /arm2
(``ros2 param set /arm2/controller gamma 0.5``): /parameter_events and /diagnostics are
global, yet each bag's analysis shows only its own graph: /arm1's has no gain change and
equals its offline run bit for bit, /arm2's has the change."""

import os
import signal
import time

import numpy as np

from ros_fixtures import WAIT_S, NodeProcess, shared_probe, write_params
from test_nodes import CTRL, SIM, _no_traceback

REC = 'robot_hinf_control.nodes.bag_recorder'


def test_two_namespaced_graphs_each_analysis_shows_only_its_own(tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from robot_hinf_control.analysis import bag_runs as A
    from robot_hinf_control.analysis.evaluate import _diagnostics_report
    from robot_hinf_control.simulation import experiment as E
    from robot_hinf_control.bag.reader import read_bag

    probe = shared_probe()
    procs = {}
    cfgs = {}
    try:
        for arm, mode in (('arm1', 'lockstep'), ('arm2', 'realtime')):
            cfgs[arm] = write_params(
                tmp_path / f'{arm}.yaml',
                sim={'mode': mode, 'duration': 3.0},
                controller={'law': 'adaptive_hinf'},
                recorder={'output': str(tmp_path / arm)},
            )
            ns = f'/{arm}'
            procs[arm, 'rec'] = NodeProcess(REC, tmp_path / f'{arm}_rec.log', cfgs[arm], namespace=ns)
            assert procs[arm, 'rec'].wait_log('recorder ready', WAIT_S), procs[arm, 'rec'].log()
            procs[arm, 'ctrl'] = NodeProcess(CTRL, tmp_path / f'{arm}_ctrl.log', cfgs[arm], namespace=ns)
            assert procs[arm, 'ctrl'].wait_log('controller ready', 120), procs[arm, 'ctrl'].log()
            assert procs[arm, 'rec'].wait_log('parameters of controller', WAIT_S)
        for arm in ('arm1', 'arm2'):
            procs[arm, 'sim'] = NodeProcess(SIM, tmp_path / f'{arm}_sim.log', cfgs[arm], namespace=f'/{arm}')
        assert procs['arm2', 'sim'].wait_log('starting', WAIT_S), procs['arm2', 'sim'].log()
        time.sleep(0.5)
        res = probe.call(
            SetParameters,
            '/arm2/controller/set_parameters',
            SetParameters.Request(
                parameters=[
                    Parameter(
                        name='gamma',
                        value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.5),
                    )
                ]
            ),
        )
        assert res.results[0].successful, res.results[0].reason
        for arm in ('arm1', 'arm2'):
            assert procs[arm, 'sim'].wait(120) == 0, procs[arm, 'sim'].log()
        for arm in ('arm1', 'arm2'):
            assert procs[arm, 'ctrl'].stop(signal.SIGINT) == 0, procs[arm, 'ctrl'].log()
        time.sleep(0.5)
        for arm in ('arm1', 'arm2'):
            assert procs[arm, 'rec'].stop(signal.SIGINT, timeout=60) == 0
        for p in procs.values():
            _no_traceback(p)
    finally:
        for p in procs.values():
            p.stop()
    one, two = A.analyze_bag(str(tmp_path / 'arm1')), A.analyze_bag(str(tmp_path / 'arm2'))
    # both bags recorded both controllers' parameter events and both graphs' diagnostics
    for bag in ('arm1', 'arm2'):
        raw = read_bag(str(tmp_path / bag))['/diagnostics'].decode()
        assert {s.name for m in raw for s in m.status} >= {'/arm1/sim', '/arm2/sim'}
    assert one.run.gain_changes == []
    assert [c for _, c in two.run.gain_changes] == [{'gamma': 0.5}]
    assert any("other graphs' nodes ignored (/arm2/controller" in n for n in one.notes), one.notes
    assert set(_diagnostics_report(one.run)) <= {'sim', 'controller', 'recorder'}
    # /arm1 is the offline run, bit for bit
    E.run_offline(cfgs['arm1'], str(tmp_path / 'offline'), 3.0)
    g, o = read_bag(str(tmp_path / 'arm1')), read_bag(str(tmp_path / 'offline'))
    np.testing.assert_array_equal(g['/arm1/joint_states'].position, o['/joint_states'].position)
    np.testing.assert_array_equal(g['/arm1/joint_states'].velocity, o['/joint_states'].velocity)
    assert os.path.isdir(tmp_path / 'arm2')
