"""analyze_bag on bags of the rebuilt realtime loop: stamped effort_commands (exact pairing,
answered / skipped states, the command-lag histogram), plant divergence (NaN states, the sim's
``diverged_at_s`` diagnostics), unusable bags, and the offline runaway cut."""

import json
import os
import subprocess

import numpy as np
import pytest

from robot_hinf_control.analysis import bag_runs as A
from robot_hinf_control.analysis.topics import BagError
from robot_hinf_control.analysis.run import Run
from robot_hinf_control.analysis.evaluate import _loop_report
from robot_hinf_control.analysis.tables import table_rows
from robot_hinf_control import params as P
from robot_hinf_control.bag import BagWriter, cdr
from robot_hinf_control.simulation.experiment import (
    load_config,
    merge,
    params_yaml,
    resolved,
    run_offline,
    score,
)
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'paper_rigid.yaml')
ANALYZE = os.path.join(ROOT, '.venv', 'bin', 'analyze_bag')
DURATION = 2.0
N = 2001  # samples k = 0..2000 at 1 kHz
# the states the controller "skipped": every 7th, plus every 100th from 4 (runs of two)
SKIP = np.array([k % 7 == 3 or k % 100 == 4 for k in range(N)])
WATCHDOG = 2  # zero commands answering no state (-1)


@pytest.fixture(scope='module')
def offline(tmp_path_factory):
    """The paper run for 2 s: run_offline's own bag, plus the Plant and Law it ran."""
    folder = tmp_path_factory.mktemp('offline') / 'full'
    overrides = {'sim': {'disturbance.profile': 'paper'}}
    _, metrics, res = run_offline(CONFIG, str(folder), duration=DURATION, overrides=overrides)
    sim_p, ctrl_p = resolved(merge(load_config(CONFIG), overrides), DURATION)
    plant, law = make_plant(sim_p), make_law(ctrl_p)
    assert res.t_ns.size == N and res.extra.get('diverged_at') is None
    return {'full': folder, 'res': res, 'plant': plant, 'law': law, 'sim_p': sim_p, 'metrics': metrics}


def held_answers(answered):
    """held[k] = the newest answered state j <= k (what the sim applies over [t_k, t_k+1))."""
    held = np.empty(answered.size, dtype=np.int64)
    last = -1
    for k, a in enumerate(answered):
        if a:
            last = k
        held[k] = last
    return held


def write_loop_bag(
    folder, off, skip=None, nan_from=None, stop_at=None, diagnostics=(), stamped=True, extra_commands=()
):
    """The offline run as the realtime nodes would have recorded it (experiment.write_bag's
    topics): the controller answers the states not in ``skip`` with a stamped command, and
    publishes estimates, reference and tracking error for those only; the sim holds the newest
    command, so the effort recorded at k + 1 is the command of the newest answered j <= k.
    ``nan_from``: states from this index on are NaN (the controller answers none of them);
    ``stop_at``: no joint_states from this index on (the sim stopped)."""
    res, plant, law = off['res'], off['plant'], off['law']
    t = res.t_ns
    n = t.size
    answered = np.ones(n, bool) if skip is None else ~skip
    pos, vel = res.x[:, 0:2].copy(), res.x[:, 2:4].copy()
    if nan_from is not None:
        answered[nan_from:] = False
        pos[nan_from:] = np.nan
        vel[nan_from:] = np.nan
    held = held_answers(answered)
    applied = np.zeros((n, 2))
    applied[1:] = res.u[held[:-1]]
    keep = np.arange(n) if stop_at is None else np.arange(stop_at)
    link = ['joint1', 'joint2']
    bw = BagWriter(folder)
    labels, values = plant.true_parameters()
    bw.add_topic('/sim/true_parameters', 'sensor_msgs/msg/JointState', qos='transient_local', depth=1)
    bw.write_raw('/sim/true_parameters', cdr.encode_joint_state(0, list(labels), values, [], []), 0)
    bw.write_joint_states('/joint_states', t[keep], link, pos[keep], vel[keep], applied[keep])
    bw.write_joint_states('/disturbance', t[keep], link, None, None, res.w[keep])
    a = np.flatnonzero(answered)
    bw.add_topic('/effort_commands', 'std_msgs/msg/Float64MultiArray')
    if stamped:
        enc = cdr.CommandEncoder(2)
        cmds = [enc.encode(int(t[k]), res.u[k]) for k in a]
        logs = list(t[a] + 1000)  # published 1 us after the state
        for stamp, log in extra_commands:
            cmds.append(enc.encode(stamp, [0.0, 0.0]))
            logs.append(log)
        order = np.argsort(logs, kind='stable')
        bw.write_batch('/effort_commands', [cmds[i] for i in order], np.asarray(logs)[order])
    else:
        bw.write_float64_multiarrays('/effort_commands', t[a], res.u[a])
    bw.write_joint_states('/controller/parameter_estimates', t[a], list(law.labels), res.thhat[a])
    bw.write_joint_states('/controller/reference', t[a], link, res.ref[a, 0], res.ref[a, 1], res.ref[a, 2])
    bw.write_joint_states('/controller/tracking_error', t[a], link, res.e1[a], res.e2[a])
    if diagnostics:
        bw.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        for log, statuses in diagnostics:
            bw.write_raw('/diagnostics', cdr.encode_diagnostic_array(log, statuses), log)
    bw.close({'sim_parameters': params_yaml(off['sim_p']), 'controller_parameters': params_yaml(law.params)})
    return folder


def cli(*args):
    proc = subprocess.run([ANALYZE, *map(str, args)], capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert 'Traceback' not in proc.stdout + proc.stderr, proc.stderr
    return proc


def json_part(stdout):
    """--json -: stdout is the JSON document alone (the table and the summaries go to stderr)."""
    return json.loads(stdout)


# --------------------------------------------------------------- (a) stamped, skipped states
def test_skipped_states_exact_pairing_answered_and_lag(offline, tmp_path):
    res = offline['res']
    bag = write_loop_bag(
        tmp_path / 'skip',
        offline,
        skip=SKIP,
        extra_commands=[(-1, int(res.t_ns[-1]) + 5000)] * WATCHDOG
        + [(int(res.t_ns[10]) + 1, int(res.t_ns[10]) + 2000)],
    )
    assert int(SKIP.sum()) == 303
    a = A.analyze_bag(bag)
    run = a.run
    # exact pairing: every answered state holds its own command, bit for bit
    assert run.answered.tolist() == (~SKIP).tolist()
    assert run.u[~SKIP].tobytes() == res.u[~SKIP].tobytes()
    # a skipped state: the effort the sim applied over its period (the held command)
    held = held_answers(~SKIP)
    assert run.u[SKIP].tobytes() == res.u[held[SKIP]].tobytes()
    assert run.applied[1:].tobytes() == res.u[held[:-1]].tobytes()
    # the loop report, constructed by hand: 303 skipped, 5 of them the second of a pair
    # (3-4, 604-605, 703-704, 1304-1305, 1403-1404), over the 2000 periods k -> k + 1
    assert a.loop == {
        'states': N,
        'answered': 1698,
        'skipped': 303,
        'answered_share': 1698 / N,
        'lag_unknown': 0,
        'lag_p50': 0.0,
        'lag_p99': 1.0,
        'lag_max': 2,
        'lag_hist': {'0': 1697, '1': 298, '2': 5},
    }
    notes = ' | '.join(a.notes)
    assert '1 commands answer a state that is not in the bag' in notes
    assert f'{WATCHDOG} watchdog commands (lost state: zero or gravity effort, answering no state)' in notes
    assert '303 of 2001 states (15.1%) not answered' in notes
    # the table rows
    rows = dict(table_rows([a]))
    assert rows['states answered'] == ['1698 / 2001 (84.9%; 303 skipped)']
    assert rows['command lag p50/p99/max [periods]'] == ['0 / 1 / 2  [0:1697 1:298 2:5]']
    assert 'plant diverged at [s]' not in rows  # optional row, absent for a sound run
    assert a.diverged_at is None
    # the dissipation residual over the samples with estimates, equal to the full bag's there
    full = A.analyze_bag(offline['full'])
    assert full.loop['answered'] == N and full.loop['lag_max'] == 0  # offline: stamped too
    r, r_full = a.metrics.residual, full.metrics.residual
    assert r is not None and a.residual_ok
    assert np.isfinite(r[~SKIP]).all() and np.isnan(r[SKIP]).all()
    np.testing.assert_allclose(r[~SKIP], r_full[~SKIP], rtol=0, atol=1e-9 * full.metrics.v0)
    assert a.metrics.v0 == full.metrics.v0
    assert a.metrics.residual_max == pytest.approx(full.metrics.residual_max, abs=1e-9)
    # tracking errors at the skipped states come from the states and the law's reference
    np.testing.assert_allclose(run.e1, res.e1, rtol=0, atol=1e-15)


def test_no_skips_all_lag_zero_and_stamped_equals_unstamped_metrics(offline, tmp_path):
    a = A.analyze_bag(write_loop_bag(tmp_path / 'all', offline))
    full = A.analyze_bag(offline['full'])
    assert a.loop == {
        'states': N,
        'answered': N,
        'skipped': 0,
        'answered_share': 1.0,
        'lag_unknown': 0,
        'lag_p50': 0.0,
        'lag_p99': 0.0,
        'lag_max': 0,
        'lag_hist': {'0': N - 1},
    }
    assert a.run.u.tobytes() == offline['res'].u.tobytes() == full.run.u.tobytes()
    assert a.metrics.effort_rms == full.metrics.effort_rms
    assert a.metrics.residual_max == full.metrics.residual_max


def test_lag_of_repeated_commands_is_the_newest_answer(offline):
    """Saturated commands repeat bit for bit: the lag of an applied command is measured from
    the newest state at or before the period that it answered, not from a later one."""
    n = 8
    u = np.array(
        [
            [300.0, 150.0],
            [300.0, 150.0],
            [1.0, 2.0],
            [300.0, 150.0],
            [3.0, 4.0],
            [300.0, 150.0],
            [300.0, 150.0],
            [5.0, 6.0],
        ]
    )
    answered = np.ones(n, bool)
    applied = np.vstack([np.zeros((1, 2)), u[:-1]])
    applied[4] = u[2]  # period 3 -> 4: held command of state 2
    run = Run(
        name='r',
        t_ns=np.arange(n, dtype=np.int64) * 1_000_000,
        model='rigid_2link',
        x=np.zeros((n, 4)),
        e1=np.zeros((n, 2)),
        e2=np.zeros((n, 2)),
        u=u,
        answered=answered,
        applied=applied,
    )
    rep = _loop_report(run)
    assert rep['lag_unknown'] == 0
    assert rep['lag_hist'] == {'0': 6, '1': 1}
    assert rep['lag_max'] == 1


# ------------------------------------------------------------------------- (b) divergence
@pytest.mark.parametrize('how', ['nan', 'diagnostics', 'both'])
def test_diverged_bag_cli_reports_the_time(offline, tmp_path, how):
    k_div = 1234  # t = 1.234 s
    diags = []
    if how in ('diagnostics', 'both'):
        diags = [
            (
                int(t),
                [(0, '/sim', 'running', 'rigid_2link', {'rate_hz': 1000.0, 'diverged_at_s': float('nan')})],
            )
            for t in (500_000_000, 1_000_000_000)
        ]
        diags.append(
            (
                1_300_000_000,
                [
                    (
                        2,
                        '/sim',
                        'plant diverged at t = 1.234 s',
                        'rigid_2link',
                        {'rate_hz': 1000.0, 'diverged_at_s': 1.234},
                    )
                ],
            )
        )
    bag = write_loop_bag(
        tmp_path / how,
        offline,
        diagnostics=diags,
        nan_from=k_div if how != 'diagnostics' else None,
        stop_at=1300 if how == 'diagnostics' else None,
    )
    proc = cli(bag, '--json', '-')
    assert proc.returncode == 0, proc.stderr
    row = [ln for ln in proc.stderr.splitlines() if ln.startswith('plant diverged at [s]')]
    assert len(row) == 1 and row[0].split()[-1] == '1.234'
    assert 'analyze_bag: error' not in proc.stderr
    doc = json_part(proc.stdout)
    assert doc['failed'] == []
    (rep,) = doc['bags'].values()
    assert rep['diverged_at'] == pytest.approx(1.234, abs=1e-12)
    assert rep['samples'] == k_div  # cut before the divergence
    why = 'reported by the sim' if how != 'nan' else 'non-finite state in joint_states'
    assert rep['notes'][0] == (f'plant diverged at t = 1.234 s ({why}): metrics cover the run up to there')
    assert rep['loop']['states'] == k_div and rep['loop']['answered'] == k_div
    assert rep['loop']['lag_hist'] == {'0': k_div - 1}
    assert rep['metrics']['residual_max'] is not None and rep['residual_ok'] is True
    a = A.analyze_bag(bag)
    assert a.diverged_at == pytest.approx(1.234, abs=1e-12)
    assert a.run.t_ns[-1] == 1_233_000_000
    assert np.isfinite(a.run.x).all()


def test_bag_lacking_velocities_everywhere_has_not_diverged(offline, tmp_path):
    """A state field absent from every sample is not a divergence at t = 0."""
    res = offline['res']
    bw = BagWriter(tmp_path / 'posonly')
    bw.write_joint_states('/joint_states', res.t_ns, ['joint1', 'joint2'], res.x[:, :2])
    bw.write_joint_states('/controller/tracking_error', res.t_ns, ['joint1', 'joint2'], res.e1, res.e2)
    bw.close(
        {
            'sim_parameters': params_yaml(offline['sim_p']),
            'controller_parameters': params_yaml(offline['law'].params),
        }
    )
    a = A.analyze_bag(tmp_path / 'posonly')
    assert a.diverged_at is None
    assert a.samples == N
    assert 'joint_states lacks some joints/fields of the state' in a.notes
    assert not any('diverged' in n for n in a.notes)


# ------------------------------------------------------------------ (c) no finite state at all
@pytest.mark.parametrize('with_controller_topics', [False, True])
def test_all_non_finite_joint_states_is_a_named_error(offline, tmp_path, with_controller_topics):
    res = offline['res']
    folder = tmp_path / f'nan_{with_controller_topics}'
    bw = BagWriter(folder)
    bad = np.full((N, 2), np.nan)
    bad[::2] = np.inf
    bw.write_joint_states('/joint_states', res.t_ns, ['joint1', 'joint2'], bad, -bad, np.zeros((N, 2)))
    bw.write_joint_states('/disturbance', res.t_ns, ['joint1', 'joint2'], None, None, res.w)
    if with_controller_topics:
        bw.write_joint_states('/controller/tracking_error', res.t_ns, ['joint1', 'joint2'], res.e1, res.e2)
        bw.write_joint_states(
            '/controller/reference',
            res.t_ns,
            ['joint1', 'joint2'],
            res.ref[:, 0],
            res.ref[:, 1],
            res.ref[:, 2],
        )
        bw.write_float64_multiarrays('/effort_commands', res.t_ns, res.u)
    bw.close(
        {
            'sim_parameters': params_yaml(offline['sim_p']),
            'controller_parameters': params_yaml(offline['law'].params),
        }
    )
    proc = cli(folder)
    assert proc.returncode == 1
    assert proc.stdout == ''
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f'analyze_bag: error: {folder}: ')
    assert 'finite' in lines[0]
    with pytest.raises(BagError, match='joint_states hold no finite position or velocity'):
        A.analyze_bag(folder)


# ---------------------------------------------------------- (d) the offline runaway rule
def test_rigid_law_on_the_elastic_arm_runs_away_with_default_limits():
    cfg = load_config(os.path.join(ROOT, 'config', 'elastic.yaml'))
    rigid = {'law': 'adaptive_hinf', 'adaptation_gain': [200.0], 'gamma': 0.1}

    def run(sim_extra=None):
        s, c = resolved(
            {'sim': {**cfg['sim'], **(sim_extra or {})}, 'controller': {**cfg['controller'], **rigid}}, 3.0
        )
        plant, law = make_plant(s), make_law(c)
        return plant, law, simulate(plant, law, 3.0, 'sampled')

    plant, law, res = run()
    assert plant.effort_limit.tolist() == [300.0, 150.0]  # the default limits
    assert law.effort_limit.tolist() == [300.0, 150.0]
    assert plant.params['runaway_velocity'] == 100.0
    d = res.extra.get('diverged_at')
    assert d is not None and d < 2.0
    # saturated, the state stays finite: only the runaway rule can have ended the run; it
    # ends at the first sample with a joint faster than 100 rad/s
    off = {p.name: 0.0 for p in P.TABLES['sim'] if p.name.startswith('runaway_')}
    _, _, free = run(off)  # no runaway rule at all (velocity, position if any)
    assert free.extra.get('diverged_at') is None and np.isfinite(free.x).all()
    reasons = [plant.runaway(x, 100.0) for x in free.x]
    k = next(i for i, r in enumerate(reasons) if r is not None)
    assert 'velocity' in reasons[k] and 'runaway_velocity 100' in reasons[k]
    assert d == float(free.t[k])
    assert res.t_ns.size == k and res.t_ns.tolist() == free.t_ns[:k].tolist()
    assert res.x.tobytes() == free.x[:k].tobytes()
    assert np.isfinite(res.x).all() and np.abs(res.x[:, [2, 3, 6, 7]]).max() <= 100.0
    m = score(res, plant, law)
    assert m.diverged_at == d
