"""Closed-loop verification of Theorem 1 (control-law.md §5, §6.3): dissipation, tracking,
attenuation figures, and the baselines' failures."""

import numpy as np
import pytest

from robot_hinf_control.control.laws import make_law
from robot_hinf_control.analysis.metrics import compute_metrics
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate
from robot_hinf_control.control.storage import storage_series


def run(law_params=None, sim_params=None, variant='continuous', duration=10.0, gamma_v=None):
    plant = make_plant(sim_params or {})
    law = make_law(law_params or {})
    res = simulate(plant, law, duration, variant)
    # score every rigid law with the storage function of the gamma it claims (§6.3 notes)
    v = storage_series(law, res.x, res.ref, res.thhat, plant.p)
    m = compute_metrics(
        res.t,
        res.e1,
        res.e2,
        res.u,
        res.w,
        window=(duration / 2, duration),
        gamma=gamma_v or law.gamma,
        v=v,
        iz=res.iz,
        iw=res.iw,
    )
    return res, m


DISTURBANCES = (
    [{'disturbance.profile': 'paper'}]
    + [
        {
            'disturbance.profile': 'noise',
            'disturbance.seed': s,
            'disturbance.amplitude': [8.0, 4.0],
            'disturbance.bandwidth': 30.0,
        }
        for s in (1, 2, 3)
    ]
    + [
        {'disturbance.profile': 'pulses', 'disturbance.amplitude': [15.0, 6.0]},
        {
            'disturbance.profile': 'sine_bursts',
            'disturbance.amplitude': [6.0, 6.0],
            'disturbance.frequency': [9.0, 13.0],
        },
    ]
)


@pytest.mark.parametrize('gamma', [0.1, 0.3, 1.0])
@pytest.mark.parametrize('dist', range(len(DISTURBANCES)))
def test_dissipation_inequality_continuous(gamma, dist):
    _, m = run({'gamma': gamma}, DISTURBANCES[dist], 'continuous')
    assert m.residual_max <= 1e-6 * max(m.v0, 1.0)


@pytest.mark.parametrize('gamma', [0.1, 0.3, 1.0])
@pytest.mark.parametrize('dist', range(len(DISTURBANCES)))
def test_dissipation_inequality_sampled(gamma, dist):
    _, m = run({'gamma': gamma}, DISTURBANCES[dist], 'sampled')
    assert m.residual_max <= 1e-3 * max(m.v0, 1.0)


def test_dissipation_with_paper_gamma_one_adaptation():
    _, m = run({'adaptation_gain': [1.0]}, {}, 'continuous')
    assert m.v0 == pytest.approx(1292, rel=1e-3)  # §5: V(0) = 1292 for Gamma = I
    assert m.residual_max <= 1e-6 * m.v0


def test_tracking_error_goes_to_zero_without_disturbance():
    res, _ = run({}, {'disturbance.profile': 'none'}, 'sampled', duration=40.0)
    e = np.linalg.norm(res.e1, axis=1)
    t = res.t
    early = np.max(e[(t > 2) & (t < 5)])
    late = np.max(e[t > 35])
    assert late < 0.25 * early
    assert late < 2e-3
    # known parameters (computed torque + H-inf, eq. 15): exponential convergence
    res, _ = run({'law': 'computed_torque_hinf'}, {'disturbance.profile': 'none'}, 'sampled', 10.0)
    e = np.linalg.norm(res.e1, axis=1)
    assert np.max(e[res.t > 8]) < 0.01 * np.max(e[(res.t > 2) & (res.t < 4)])


# §6.3: (law params) -> rms/max |e1| on [5, 10] with w, without w, L2, peak |u|
TABLE = [
    ({'gamma': 0.1, 'adaptation_gain': [1.0]}, (0.780, 0.887), (0.815, 0.892), 0.141, 113),
    ({'gamma': 0.3, 'adaptation_gain': [1.0]}, (1.325, 1.478), (1.353, 1.524), 0.257, 93),
    ({'gamma': 1.0, 'adaptation_gain': [1.0]}, (1.416, 1.589), (1.447, 1.634), 0.308, 90),
    ({'gamma': 0.1}, (0.0250, 0.0546), (0.0028, 0.0051), 0.025, 145),
    ({'gamma': 0.3}, (0.0293, 0.0662), (0.0013, 0.0020), 0.040, 192),
    ({'gamma': 1.0}, (0.0306, 0.0711), (0.0111, 0.0198), 0.042, 160),
    ({'law': 'slotine_li', 'adaptation_gain': [1.0]}, (1.466, 1.667), (1.501, 1.696), 0.333, 92),
    ({'law': 'slotine_li'}, (0.0308, 0.0712), (0.0110, 0.0204), 0.043, 165),
    ({'law': 'pd'}, (1.132, 1.189), (1.151, 1.219), 0.208, 96),
]


@pytest.mark.parametrize('row', range(len(TABLE)))
def test_section_6_3_figures_continuous(row):
    params, with_w, without_w, l2, peak = TABLE[row]
    _, m = run(params, {}, 'continuous')
    _, m0 = run(params, {'disturbance.profile': 'none'}, 'continuous')
    assert m.e1_norm_rms_window == pytest.approx(with_w[0], rel=0.03)
    assert m.e1_norm_max_window == pytest.approx(with_w[1], rel=0.03)
    # the undisturbed late errors are a few mrad for Gamma = 200: sensitive, 5 %
    assert m0.e1_norm_rms_window == pytest.approx(without_w[0], rel=0.05)
    assert m0.e1_norm_max_window == pytest.approx(without_w[1], rel=0.05)
    assert m.l2_ratio == pytest.approx(l2, rel=0.05, abs=6e-4)
    assert m.effort_peak_abs == pytest.approx(peak, rel=0.02)


def test_section_6_3_paper_row_sampled():
    _, m = run({}, {}, 'sampled')
    _, m0 = run({}, {'disturbance.profile': 'none'}, 'sampled')
    assert m.e1_norm_rms_window == pytest.approx(0.0250, rel=0.01)
    assert m.e1_norm_max_window == pytest.approx(0.0546, rel=0.01)
    assert m0.e1_norm_rms_window == pytest.approx(0.0028, rel=0.05)
    assert m.effort_peak_abs == pytest.approx(145, rel=0.01)


def test_incremental_l2_gain_of_paper_row():
    """L2inc = ||z_w - z_0|| / ||w|| = 0.0117 for gamma = 0.1, Gamma = 200 I (§6.3)."""
    rw, m = run({}, {}, 'continuous')
    r0, _ = run({}, {'disturbance.profile': 'none'}, 'continuous')
    dz = np.hstack([rw.e1 - r0.e1, rw.e2 - r0.e2])
    l2inc = np.sqrt(np.trapezoid(np.sum(dz**2, axis=1), rw.t) / m.int_w2)
    assert l2inc == pytest.approx(0.0117, rel=0.05)
    assert l2inc < 0.1


@pytest.mark.parametrize('variant, expected', [('continuous', 0.150), ('sampled', 0.41)])
def test_slotine_li_breaks_the_gamma_bound(variant, expected):
    _, m_sl = run({'law': 'slotine_li'}, {}, variant, gamma_v=0.1)
    _, m_h = run({}, {}, variant)
    assert m_sl.residual_max == pytest.approx(expected, rel=0.05)
    assert m_sl.residual_max > 1e-3 * max(m_sl.v0, 1.0) * 10
    assert m_h.residual_max <= 1e-3 * max(m_h.v0, 1.0)


def test_late_window_ranking():
    _, hinf = run({}, {}, 'sampled')
    _, sl = run({'law': 'slotine_li'}, {}, 'sampled')
    _, pd = run({'law': 'pd'}, {}, 'sampled')
    assert hinf.e1_norm_rms_window < sl.e1_norm_rms_window
    assert hinf.e1_norm_rms_window < 0.05 * pd.e1_norm_rms_window


@pytest.mark.parametrize('gain, v0', [([1.0], 1292.0), ([200.0], 6.96)])
def test_slack_identity_theorem1(gain, v0):
    """§5 sharper check: with S = int (mu1|e1|^2 + alpha3|r|^2 + gamma^2|w - w*|^2) dt in the RK4
    state, R(t) + S(t) = 0 to integration error (spec: 1e-10 to 4e-8 absolute at dt = 1 ms)
    for the paper row gamma = 0.1, Gamma = I and 200 I; Slotine-Li has no such identity."""
    plant, law = make_plant({}), make_law({'gamma': 0.1, 'adaptation_gain': gain})
    res = simulate(plant, law, 10.0, 'continuous', slack=True)
    v = storage_series(law, res.x, res.ref, res.thhat, plant.p)
    m = compute_metrics(res.t, res.e1, res.e2, res.u, res.w, gamma=law.gamma, v=v, iz=res.iz, iw=res.iw)
    assert m.v0 == pytest.approx(v0, rel=1e-3)
    assert res.slack.shape == (10001,) and res.slack[0] == 0.0
    assert np.all(np.diff(res.slack) >= 0.0) and res.slack[-1] > 1.0
    assert np.max(np.abs(m.residual + res.slack)) <= 1e-7
    assert m.residual_max <= 1e-12 * m.v0
    # the check can fail: Slotine-Li's slack is 0 (no identity), so |R + S| = |R| is large
    sl = make_law({'law': 'slotine_li', 'gamma': 0.1, 'adaptation_gain': gain})
    r_sl = simulate(plant, sl, 10.0, 'continuous', slack=True)
    assert np.all(r_sl.slack == 0.0)
    v_sl = storage_series(sl, r_sl.x, r_sl.ref, r_sl.thhat, plant.p)
    resid = v_sl - v_sl[0] + r_sl.iz - 0.1**2 * r_sl.iw
    assert np.max(np.abs(resid + r_sl.slack)) > 1e-2
