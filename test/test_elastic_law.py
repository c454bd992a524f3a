"""Theorem 2 (elastic joints): labels, initial estimates, §2.8 check values, gain conditions,
the pointwise identity (I2), the plant energy balance and the §6.4 closed loop (through the
shared Plant, Law, simulator, storage and metrics, with the slack S of §5 in the RK4 state)."""

import functools
import math

import numpy as np
import pytest

from robot_hinf_control.control import elastic_law as E
from robot_hinf_control.model.arm import ArmParameters
from robot_hinf_control.model.dynamics import elastic_energy, elastic_rhs, gravity
from robot_hinf_control.simulation.experiment import load_config, resolved
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.analysis.metrics import compute_metrics, l2_incremental
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate
from robot_hinf_control.control.storage import storage_series

P = ArmParameters().elastic_vector()  # (10, 2.5, 5/3, 98.1, 24.525, 1000, 1000, .5, .5)
TRUTH = E.true_estimate_vector(P)
CFG = load_config('config/elastic.yaml')  # the §6.4 scenario at gamma = 1


def configured(gamma=1.0, disturb=True):
    """(Plant, Law) of config/elastic.yaml with the §6.4 weights of ``gamma``."""
    rec = E.ElasticGains.recommended(gamma)
    # §6.4 is the law without actuator limits (gamma = 0.1 peaks at 613 N m): limits off
    ctrl = {
        **CFG['controller'],
        'gamma': gamma,
        'c3': rec.c3,
        'c4': rec.c4,
        'alpha4': rec.alpha4,
        'alpha5': rec.alpha5,
        'effort_limit': [0.0],
    }
    sim = {**CFG['sim'], 'effort_limit': [0.0], **({} if disturb else {'disturbance.profile': 'none'})}
    s, c = resolved({'sim': sim, 'controller': ctrl}, 10.0)
    return make_plant(s), make_law(c)


@pytest.fixture(scope='module')
def nominal():
    plant, law = configured()
    g, c = E.ElasticGains().pack()
    np.testing.assert_array_equal(law.gains, g)
    np.testing.assert_array_equal(law.const, c)
    np.testing.assert_array_equal(plant.p, P)
    th0 = law.thhat0
    np.testing.assert_array_equal(th0, E.initial_estimates(P, 0.5))
    x0 = plant.initial_state()
    np.testing.assert_allclose(x0, [0, 0, 0, 0, 0.122625, 0.024525, 0, 0], atol=1e-15)
    ref = law.reference(0.0)
    return g, c, th0, x0, ref


# ----------------------------------------------------------------------------- labels, vectors


def test_labels():
    L = E.ELASTIC_ESTIMATE_LABELS
    assert len(L) == 105 and len(set(L)) == 105
    assert L[:9] == ('th1.a1', 'th1.a2', 'th1.a3', 'th1.a4', 'th1.a5', 'th1.k1', 'th1.k2', 'th2.k1', 'th2.k2')
    assert L[9] == 'th3.k2' and L[14] == 'th3.a3*k2' and L[18] == 'th3.a3^2' and L[29] == 'th3.a1^2'
    assert L[30:32] == ('th4.1', 'th4.2') and L[103:] == ('th6.1', 'th6.2')
    assert L[32] == 'th5.J2*a3' and L[102] == 'th5.a1^2*a3^2'
    assert 'th5.J1*J2*a2*a3' in L and L.index('th5.J1*J2*a2*a3') == 32 + 52


def test_true_vector_and_initial_estimates():
    a1, a2, a3, a4, a5, k1, k2, J1, J2 = P
    assert TRUTH.shape == (105,)
    np.testing.assert_allclose(TRUTH[:9], [a1, a2, a3, a4, a5, k1, k2, k1, k2])
    np.testing.assert_allclose(TRUTH[30:32], [125 / 9, 25 / 4])
    np.testing.assert_allclose(TRUTH[103:105], [125 / 9, 25 / 4])
    lab = {n: i for i, n in enumerate(E.ELASTIC_ESTIMATE_LABELS)}
    assert TRUTH[lab['th3.a3*k2']] == pytest.approx(a3 * k2)
    assert TRUTH[lab['th3.a1^2']] == pytest.approx(a1**2)
    assert TRUTH[lab['th5.J1*J2*a2*a3']] == pytest.approx(J1 * J2 * a2 * a3)
    assert TRUTH[lab['th5.a1*a2^2*a3']] == pytest.approx(a1 * a2**2 * a3)
    assert np.linalg.norm(E.theta3(P)) == pytest.approx(1.1e4, rel=0.01)
    assert np.linalg.norm(E.theta5(P)) == pytest.approx(2.7e4, rel=0.02)
    th0 = E.initial_estimates(P, 0.5)
    # evaluate, then halve (§2.7): not the monomials at p/2
    np.testing.assert_allclose(th0, TRUTH / 2)
    np.testing.assert_allclose(th0[30:32], [6.9444, 3.125], atol=1e-4)
    np.testing.assert_allclose(th0[7:9], [500.0, 500.0])
    with pytest.raises(ValueError):
        E.initial_estimates(P, 0.0)


# ----------------------------------------------------------------------------- check values (§2.8)


def test_check_values_t0(nominal):
    g, c, th0, x0, ref = nominal
    d = E.elastic_law_diagnostics(x0, ref, th0, g, c)
    approx = lambda v, digits: pytest.approx(v, abs=0.5 * 10.0 ** (-digits))  # noqa: E731
    assert (d['u3_1'], d['u3_2']) == (approx(0.129275, 6), approx(0.027175, 6))
    assert (d['tau2_1'], d['tau2_2']) == (approx(-0.025855, 6), approx(-0.005435, 6))
    np.testing.assert_allclose(d['thdot'][7:9], [-5.171, -1.087], atol=5e-4)  # first branch of (21)
    assert d['Ptau_1'] == 200.0 and d['Pth_1'] == 0.0
    assert (d['A_1'], d['A_2']) == (approx(0.342554, 6), approx(0.228742, 6))
    M = [[d['M_1_1'], d['M_1_2']], [d['M_2_1'], d['M_2_2']]]
    np.testing.assert_allclose(M, [[-0.027, -0.00625], [-0.00625, -0.007]], atol=5e-6)
    assert (d['eta1_1'], d['eta1_2']) == (approx(-0.00665, 5), approx(-0.00265, 5))
    assert d['den4'] / 100.0 == approx(3.819444, 6)  # thhat4^T Y4 (den4 = c3 thhat4^T Y4)
    assert (d['u4_1'], d['u4_2']) == (approx(0.604896, 6), approx(0.491574, 6))
    np.testing.assert_allclose(d['thdot'][30:32], [-0.532523, 0.532523], atol=5e-7)
    L = [[d['L_1_1'], d['L_1_2']], [d['L_2_1'], d['L_2_2']]]
    np.testing.assert_allclose(L, [[-2.242471, -1.011365], [-1.011263, -1.189998]], atol=5e-7)
    np.testing.assert_allclose([d['eta2_1'], d['eta2_2']], [-d['u4_1'], -d['u4_2']])
    np.testing.assert_allclose(d['u'], [129.6438, 27.6675], atol=5e-5)
    np.testing.assert_allclose(d['thdot'][103:105], [-9.202171, 9.202171], atol=5e-7)
    assert E.elastic_storage(x0, ref, th0, g, c, P) == pytest.approx(1.0357e8, abs=0.5e4)


def test_kernel_matches_diagnostics(nominal):
    g, c, th0, x0, ref = nominal
    u = np.zeros(2)
    thd = np.zeros(105)
    E.elastic_adaptive_hinf_kernel(x0, ref, th0, g, c, u, thd)
    d = E.elastic_law_diagnostics(x0, ref, th0, g, c)
    np.testing.assert_array_equal(u, d['u'])
    np.testing.assert_array_equal(thd, d['thdot'])
    # thhat1_dot = -G1 Y1^T r; thhat3_dot = -G3 Y3^T eta1 are not all zero
    assert np.all(np.isfinite(thd)) and np.count_nonzero(thd) > 90


# ----------------------------------------------------------------------------- gain conditions


@pytest.mark.parametrize(
    'change, message',
    [
        (dict(gamma=0.0), 'gamma > 0'),
        (dict(beta1=2.0, alpha2=1.0), 'beta1 > 2'),
        (dict(alpha2=2.7), 'mu1'),
        (dict(alpha2=0.3), 'mu1'),
        (dict(alpha3=0.0), 'alpha3 > 0'),
        (dict(alpha4=-1.0), 'alpha4 > 0'),
        (dict(alpha5=0.0), 'alpha5 > 0'),
        (dict(c3=0.0), 'c3 > 0'),
        (dict(c4=-0.1), 'c4 > 0'),
        (dict(G=(200, 200, 1, 0, 1, 1)), 'G4 > 0'),
        (dict(G=(200, 200, 1, 1, 1, -1)), 'G6 > 0'),
        (dict(delta=(400, 0)), 'delta_2 > 0'),
        (dict(alpha_sq=0.0), 'alpha_sq > 0'),
    ],
)
def test_gain_conditions(change, message):
    g, c = E.ElasticGains(**change).pack()
    with pytest.raises(ValueError, match=message.replace('(', r'\(')):
        E.check_elastic_gains(g, c)


def test_initial_estimate_conditions():
    g, c = E.ElasticGains().pack()
    th = E.initial_estimates(P, 0.5)
    assert E.check_elastic_gains(g, c, th) == []
    bad = th.copy()
    bad[8] = 200.0
    with pytest.raises(ValueError, match=r'thhat2_2\(0\) > delta_2/2'):
        E.check_elastic_gains(g, c, bad)
    soft = th.copy()
    soft[7] = 300.0
    assert 'second branch' in E.check_elastic_gains(g, c, soft)[0]
    out = th.copy()
    out[30:32] = (1.0, 5.0)
    with pytest.raises(ValueError, match=r'thhat4\(0\) in D'):
        E.check_elastic_gains(g, c, out)
    fixed, notes = E.check_initial_estimates(out, g, c)
    np.testing.assert_allclose(fixed[30:32], (4.0, 2.0))
    assert 'thhat4' in notes[0]
    g2, c2 = E.pack_gains({'gamma': 0.3, 'adaptation_gain': [200, 200, 1, 1, 1, 1], 'law': 'x'})
    assert g2[0] == 0.3 and list(g2[8:]) == [200, 200, 1, 1, 1, 1] and list(c2) == [400, 400, 2]
    with pytest.raises(ValueError, match='six'):
        E.pack_gains({'adaptation_gain': [200.0]})
    rec = E.ElasticGains.recommended(0.1)
    assert (rec.c3, rec.c4, rec.alpha4, rec.alpha5) == (10.0, 1e-3, 3.0, pytest.approx(1.5e-4))


def test_post_step_maps_onto_d():
    g, c = E.ElasticGains().pack()
    th = E.initial_estimates(P, 0.5)
    th[30:32] = (1.0, -3.0)
    th[103:105] = (-5.0, 0.5)
    keep = th.copy()
    E.elastic_post_step(th, g, c)
    assert tuple(th[30:32]) == (2.0, -3.0) and tuple(th[103:105]) == (2.0, 0.0)
    np.testing.assert_array_equal(np.delete(th, [30, 31, 103, 104]), np.delete(keep, [30, 31, 103, 104]))


# ----------------------------------------------------------------------------- identity (I2), §5


def _ref(t, A, om, ph):
    r = np.empty((5, 2))
    for k in range(5):
        r[k] = A * om**k * np.sin(om * t + ph + 0.5 * k * np.pi)
    return r


def _identity_error(rng, gamma, mode, p_model=P):
    g, c = E.ElasticGains.recommended(gamma).pack()
    ql = rng.uniform(-1.5, 1.5, 2)
    v = rng.uniform(-2, 2, 2)
    qm = ql + gravity(ql, P[:5]) / P[5:7] + rng.normal(0, 0.05, 2)
    x = np.concatenate([ql, v, qm, rng.uniform(-2, 2, 2)])
    A, om, ph, t = rng.uniform(0.05, 0.5, 2), rng.uniform(0.5, 3, 2), rng.uniform(0, 6, 2), rng.uniform(0, 10)
    th = TRUTH * rng.uniform(0.5, 1.5, 105)
    if mode == 'branch2':  # thhat2 in (delta/2, delta): second branch of (21) when tau2 < 0
        th[7:9] = rng.uniform(210, 390, 2)
    elif mode == 'face1':  # thhat4 on face 1, thhat6 on face 2
        th[30:32] = (2.0, -rng.uniform(0, 5))
        s1 = 2.0 + rng.uniform(0, 5)
        th[103:105] = (s1, s1 - 2.0)
    elif mode == 'vertex':
        th[30:32] = (2.0, 0.0)
        th[103:105] = (2.0, 0.0)
    w = rng.normal(0, 5, 4)
    ref = _ref(t, A, om, ph)
    d = E.elastic_law_diagnostics(x, ref, th, g, c)
    u, thd = d['u'], d['thdot']
    dx = np.zeros(8)
    elastic_rhs(x, u, w, P, dx)
    h = 1e-4 / max(1.0, np.max(np.abs(dx)))

    def vs(s):
        return E.elastic_storage_parts(x + s * dx, _ref(t + s, A, om, ph), th + s * thd, g, c, p_model)[0]

    dv = (-vs(2 * h) + 8 * vs(h) - 8 * vs(-h) + vs(-2 * h)) / (12 * h)
    est = E.estimate_rate_part(th, thd, g, p_model)  # exact: thtilde^T thhat_dot / G
    z2 = d['e1_1'] ** 2 + d['e1_2'] ** 2 + d['e2_1'] ** 2 + d['e2_2'] ** 2
    lhs = dv + est + z2 - gamma**2 * float(w @ w)
    rhs = E.elastic_identity_rhs(x, ref, th, w, g, c, p_model)
    scale = max(abs(dv), abs(est), abs(rhs))
    branch2 = any(th[7 + i] < 400.0 and d[f'tau2_{i + 1}'] < 0 for i in range(2))
    proj4 = not np.allclose(thd[30:32], g[11] * np.array([d['tau4_1'], d['tau4_2']]))
    proj6 = not np.allclose(thd[103:105], g[13] * np.array([d['tau6_1'], d['tau6_2']]))
    if p_model is P:
        assert rhs <= 1e-9 * scale  # every term of (I2) is <= 0
    return abs(lhs - rhs) / scale, branch2, proj4 or proj6


def test_pointwise_identity_I2():
    rng = np.random.default_rng(7)
    worst = 0.0
    n_branch2 = n_face = 0
    for gamma in (1.0, 0.3, 0.1):
        for mode in ('free', 'branch2', 'face1', 'vertex') * 3:
            err, b2, pf = _identity_error(rng, gamma, mode)
            worst = max(worst, err)
            n_branch2 += b2
            n_face += pf
    assert worst < 5e-7, worst
    assert n_branch2 >= 3 and n_face >= 3, (n_branch2, n_face)


def test_identity_check_can_fail():
    """The pointwise check must be able to fail: a 1 % error in J1 (motor inertia) in V and
    in the true vector, while the plant keeps the true J1, breaks (I2) by far."""
    wrong = P.copy()
    wrong[7] *= 1.01
    rng = np.random.default_rng(11)
    errs = [_identity_error(rng, 1.0, 'free', p_model=wrong)[0] for _ in range(3)]
    assert min(errs) > 1e-4, errs


# ----------------------------------------------------------------------------- plant energy balance


def test_elastic_plant_conserves_energy():
    x = np.array([0.3, -0.5, 0.45, -0.4, 0.2, 0.3, -0.1, 0.5])
    u = np.zeros(2)
    w = np.zeros(4)
    dt = 1e-3
    e0 = elastic_energy(x, P)
    k = [np.zeros(8) for _ in range(4)]
    emax = 0.0
    for _ in range(3000):
        elastic_rhs(x, u, w, P, k[0])
        elastic_rhs(x + 0.5 * dt * k[0], u, w, P, k[1])
        elastic_rhs(x + 0.5 * dt * k[1], u, w, P, k[2])
        elastic_rhs(x + dt * k[2], u, w, P, k[3])
        x = x + dt / 6 * (k[0] + 2 * k[1] + 2 * k[2] + k[3])
        emax = max(emax, abs(elastic_energy(x, P) - e0))
    assert emax < 1e-6 * max(1.0, abs(e0)) + 1e-6
    # and the energy does change under a constant motor torque (the test can fail)
    x2 = x.copy()
    for _ in range(100):
        elastic_rhs(x2, np.array([10.0, 0.0]), w, P, k[0])
        x2 = x2 + dt * k[0]
    assert abs(elastic_energy(x2, P) - elastic_energy(x, P)) > 1e-3


# ----------------------------------------------------------------------------- closed loop (§6.4)


class Run:
    """One continuous-variant run (§6.1) with R(t) and the identity error |R + S| of §5."""

    def __init__(self, gamma, disturb):
        plant, law = configured(gamma, disturb)
        self.res = res = simulate(plant, law, 10.0, 'continuous', slack=True)
        v = storage_series(law, res.x, res.ref, res.thhat, plant.p)
        self.m = compute_metrics(
            res.t,
            res.e1,
            res.e2,
            res.u,
            res.w,
            window=(5.0, 10.0),
            gamma=law.gamma,
            v=v,
            iz=res.iz,
            iw=res.iw,
        )
        self.identity_error = float(np.max(np.abs(self.m.residual + res.slack)))
        self.z = np.hstack([res.e1, res.e2])

    def rms_max_e1(self):
        return self.m.e1_norm_rms_window, self.m.e1_norm_max_window


@functools.lru_cache(maxsize=None)
def run(gamma, disturb):
    return Run(gamma, disturb)


def l2inc(rw, r0):
    np.testing.assert_array_equal(rw.res.t_ns, r0.res.t_ns)
    return l2_incremental(rw.res.t, rw.z, r0.z, rw.m.int_w2)


def test_closed_loop_gamma1_dissipation_and_tracking():
    run_w, run_0 = run(1.0, True), run(1.0, False)
    assert run_w.m.v0 == pytest.approx(1.0357e8, rel=1e-4)
    assert run_w.m.int_w2 == pytest.approx(505.99, abs=0.01)
    assert run_0.m.int_w2 == 0.0
    for r in (run_w, run_0):
        assert r.m.diverged_at is None and r.res.x.shape == (10001, 8)
        assert r.m.residual_max <= 1e-12 * r.m.v0  # R(t) <= 0 up to integration error
        assert r.identity_error <= 1e-13 * r.m.v0  # |R + S| (measured 6e-7 absolute)
        assert r.m.effort_peak_abs == pytest.approx(166, abs=2)
    rms, mx = run_w.rms_max_e1()
    assert rms == pytest.approx(0.0311, rel=0.03) and mx == pytest.approx(0.0606, rel=0.03)
    rms0, mx0 = run_0.rms_max_e1()
    assert 0.0054 / 1.5 < rms0 < 0.0054 * 1.5 and 0.0089 / 1.5 < mx0 < 0.0089 * 1.5
    assert run_w.m.l2_ratio == pytest.approx(0.019, abs=0.001)
    assert l2inc(run_w, run_0) == pytest.approx(0.0157, rel=0.05)
    # thhat2 stays near 500 (projection (21) inactive) and thhat4, thhat6 in D
    th = run_w.res.thhat[-1]
    assert np.all(np.abs(th[7:9] - 500.0) < 5.0)
    assert th[30] >= 2.0 and th[30] - th[31] >= 2.0 - 1e-12
    S = run_w.res.slack
    assert math.isfinite(S[-1]) and S[-1] > 0 and np.all(np.diff(S) >= -1e-12)  # integrand >= 0


def test_slack_mode_leaves_the_trajectory_alone():
    """slack=True only appends S to the RK4 state: every other recorded series is bitwise
    that of the plain continuous run."""
    plant, law = configured()
    plain = simulate(plant, law, 1.0, 'continuous')
    assert plain.slack is None
    with_s = run(1.0, True).res
    n = plain.t_ns.size
    for name in ('x', 'u', 'thhat', 'iz', 'iw'):
        np.testing.assert_array_equal(getattr(with_s, name)[:n], getattr(plain, name)[:n])
    with pytest.raises(ValueError, match='continuous'):
        simulate(plant, law, 1.0, 'sampled', slack=True)


# gamma -> (rms/max |e1| on [5, 10] with w, the same with w = 0, L2, L2inc, identity error, peak |u|), §6.4
ROWS = {
    1.0: ((0.0311, 0.0606), (0.0054, 0.0089), 0.019, 0.0157, 6.2e-7, 166),
    0.3: ((0.0261, 0.0554), (0.0060, 0.0099), 0.013, 0.0118, 9.7e-7, 164),
    0.1: ((0.0144, 0.0313), (0.0052, 0.0092), 0.006, 0.0055, 1.8e-6, 613),
}


@pytest.mark.parametrize('gamma', sorted(ROWS))
def test_section_6_4_rows(gamma):
    with_w, without_w, l2, l2inc_spec, ident, peak = ROWS[gamma]
    rw, r0 = run(gamma, True), run(gamma, False)
    assert rw.rms_max_e1() == (pytest.approx(with_w[0], rel=0.03), pytest.approx(with_w[1], rel=0.03))
    for measured, spec in zip(r0.rms_max_e1(), without_w):
        assert spec / 1.5 < measured < spec * 1.5
    assert rw.m.l2_ratio == pytest.approx(l2, abs=0.001)
    assert l2inc(rw, r0) == pytest.approx(l2inc_spec, rel=0.05)
    assert rw.m.residual_max <= 1e-12 * rw.m.v0 and r0.m.residual_max <= 1e-12 * r0.m.v0
    assert rw.identity_error < 3 * ident
    assert rw.m.effort_peak_abs == pytest.approx(peak, rel=0.02)
