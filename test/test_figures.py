"""Figures: every PNG is written, non-trivial in size and not blank, for one and several
runs, rigid and elastic (the Theorem 2 estimate panel, the motor-side figure)."""

import os

import numpy as np
import pytest

matplotlib = pytest.importorskip('matplotlib')
matplotlib.use('Agg')
from matplotlib.image import imread  # noqa: E402

from robot_hinf_control.analysis import evaluate as A  # noqa: E402
from robot_hinf_control.analysis.run import run_from_sim  # noqa: E402
from robot_hinf_control.analysis import figures as F  # noqa: E402
from robot_hinf_control.analysis.plotting import decimate  # noqa: E402
from robot_hinf_control.analysis.estimate_figures import fig_estimates  # noqa: E402
from robot_hinf_control.control.laws import make_law  # noqa: E402
from robot_hinf_control.model.plant import make_plant  # noqa: E402
from robot_hinf_control.simulation.simulate import simulate  # noqa: E402


def _analysis(sim, ctrl, duration):
    plant, law = make_plant(sim), make_law(ctrl)
    res = simulate(plant, law, duration)
    return A.analyze(run_from_sim(res, plant, law, name=ctrl.get('law', 'adaptive_hinf')))


def _check_png(path, min_bytes=15_000):
    assert os.path.isfile(path), path
    assert os.path.getsize(path) > min_bytes, (path, os.path.getsize(path))
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 500
    rgb = img[..., :3]
    # not blank: a good share of non-white pixels and several distinct colours
    non_white = np.mean(np.any(rgb < 0.95, axis=2))
    assert non_white > 0.02, (path, non_white)
    # several distinct colours: each RGB triple packed into one integer (np.unique along
    # axis 0 of the (pixels, 3) array gives the same count, ten times slower)
    c = (rgb * 255).astype(np.uint8).reshape(-1, 3).astype(np.uint32)
    assert np.unique((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).size > 50


@pytest.fixture(scope='module')
def rigid_runs():
    return [
        _analysis({}, {}, 3.0),
        _analysis({}, {'law': 'slotine_li'}, 3.0),
        _analysis({}, {'law': 'pd'}, 3.0),
    ]


@pytest.mark.slow
def test_rigid_figures_overlay(rigid_runs, tmp_path):
    paths = F.make_figures(rigid_runs, tmp_path)
    assert [os.path.basename(p) for p in paths] == list(F.FIGURE_FILES)
    for p in paths:
        _check_png(p)


def test_single_run_figures(rigid_runs, tmp_path):
    pd = rigid_runs[2:]  # PD: no estimates, no residual
    p = fig_estimates(pd, tmp_path / 'estimates.png')  # a note saying so
    assert os.path.getsize(p) > 3_000
    _check_png(F.fig_residual(pd, tmp_path / 'residual.png'))


def test_legend_labels_name_law_and_gains(rigid_runs):
    assert [a.label for a in rigid_runs] == [
        'adaptive_hinf γ=0.1 Γ=200',
        'slotine_li Γ=200',
        'pd Kp=40.5 Kd=27',
    ]


def test_decimation_keeps_peaks_and_ends():
    t = np.arange(100_001) * 1e-3
    y = np.sin(t)
    y[54_321] = 7.0
    tt, yy = decimate(t, y, 2000)
    assert tt.size <= 2100 and np.all(np.diff(tt) >= 0)
    assert yy.max() == 7.0 and tt[-1] == t[-1] and tt[0] == t[0]


@pytest.mark.slow
def test_elastic_figures(tmp_path):
    sim = {'model': 'elastic_2link'}
    ctrl = {
        'model': 'elastic_2link',
        'law': 'elastic_adaptive_hinf',
        'gamma': 1.0,
        'adaptation_gain': [200.0, 200.0, 1.0, 1.0, 1.0, 1.0],
    }
    runs = [_analysis(sim, ctrl, 0.6), _analysis(sim, {'model': 'elastic_2link', 'law': 'motor_pd'}, 0.6)]
    paths = F.make_figures(runs, tmp_path)
    assert os.path.basename(paths[-1]) == 'elastic_motor.png'
    for p in paths:
        _check_png(p)


def test_attenuation_figure(tmp_path):
    pts = [
        {
            'gamma': g,
            'l2_ratio': 0.02 + 0.01 * g,
            'bound': np.hypot(g, 0.1),
            'e1_window': 0.02 + 0.005 * g,
            'series': 'adaptive_hinf',
        }
        for g in (0.1, 0.3, 1.0)
    ]
    _check_png(F.fig_attenuation(pts, tmp_path / 'att.png'))
