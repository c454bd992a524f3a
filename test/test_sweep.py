"""Sweeps: one bag per point, the attenuation curve, and every measured L2 ratio under the
Theorem 1 bound sqrt(gamma^2 + V(0)/int|w|^2) (= gamma from zero error, exact estimates)."""

import json
import math
import os

import pytest

from robot_hinf_control.simulation import sweep as S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'paper_rigid.yaml')
GAMMAS = [0.1, 0.3, 1.0]


def test_keys_names_and_bound():
    assert S.resolve_key('gamma') == ('controller', 'gamma')
    assert S.resolve_key('sim.disturbance.scale') == ('sim', 'disturbance.scale')
    assert S.resolve_key('disturbance.scale') == ('sim', 'disturbance.scale')
    assert S.resolve_key('controller.trajectory.amplitude') == ('controller', 'trajectory.amplitude')
    with pytest.raises(ValueError, match='no parameter'):
        S.resolve_key('sim.gamma')
    with pytest.raises(ValueError):
        S.resolve_key('nonsense')
    assert S.point_name({'gamma': 0.1, 'controller.law': 'pd'}) == 'gamma=0.1_law=pd'
    assert S.point_name({'adaptation_gain': [200.0, 100.0]}) == 'adaptation_gain=200,100'
    assert len(S.combinations({'a': [1, 2], 'b': [3, 4, 5]})) == 6
    assert S.l2_bound(0.1, 0.0, 386.0) == pytest.approx(0.1)
    assert S.l2_bound(0.1, 6.96, 386.24) == pytest.approx(math.sqrt(0.01 + 6.96 / 386.24))
    assert S.l2_bound(0.1, 1.0, 0.0) == math.inf


@pytest.fixture(scope='module')
def sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp('sweep')
    # zero initial error: q(0) = qd(0) = 0, q'(0) = qd'(0) = 0.2 rad/s; exact (scale 1) or the
    # paper's (scale 0.5) initial estimates
    lines = []
    results = S.run_sweep(
        CONFIG,
        {'gamma': GAMMAS, 'initial_estimate_scale': [1.0, 0.5]},
        out,
        overrides={'sim': {'initial_velocities': [0.2, 0.2]}},
        out=lines.append,
    )
    return out, results, '\n'.join(lines)


def test_one_bag_per_point(sweep):
    out, results, text = sweep
    assert len(results) == 6
    for point, bag in results:
        assert os.path.dirname(os.path.normpath(bag)) == os.path.normpath(str(out))
        assert os.path.basename(bag) == S.point_name(point)
        assert os.path.isfile(os.path.join(bag, 'metadata.yaml'))
    assert os.path.getsize(out / 'attenuation.png') > 20_000
    assert 'attenuation' in text and 'ABOVE' not in text


def test_every_ratio_under_its_bound_and_curve_monotone(sweep):
    out, _, _ = sweep
    rows = json.loads((out / 'sweep.json').read_text())['points']
    for exact in (True, False):
        pts = sorted(
            [r for r in rows if (r['point']['initial_estimate_scale'] == 1.0) == exact],
            key=lambda r: r['gamma'],
        )
        assert [r['gamma'] for r in pts] == GAMMAS
        for r in pts:
            assert r['residual_ok'], r
            assert r['l2_ratio'] <= r['bound'], r
            if exact:
                assert r['v0'] == pytest.approx(0.0, abs=1e-12)
                assert r['l2_ratio'] < r['gamma']  # under the line ratio = gamma
            else:
                assert r['bound'] == pytest.approx(
                    math.sqrt(r['gamma'] ** 2 + (r['v0'] + 1e-3 * max(r['v0'], 1)) / r['int_w2'])
                )
        ratios = [r['l2_ratio'] for r in pts]
        assert all(b >= 0.95 * a for a, b in zip(ratios, ratios[1:])), ratios  # monotone enough
        assert ratios[-1] > ratios[0]


def test_analyze_bag_on_the_sweep_folder(sweep):
    """analyze_bag OUTPUT_DIR compares every point's bag side by side."""
    from robot_hinf_control.cli.analyze_bag import expand_bags

    out, results, _ = sweep
    assert expand_bags([str(out)]) == sorted(str(b) for _, b in results)
