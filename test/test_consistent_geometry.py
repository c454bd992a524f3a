"""adaptation_geometry consistent (control-law.md §7.6): the pseudo-inertia, the log-det
barrier's Hessian and Bregman divergence, the identity (I1) with the storage (BV) pointwise,
the step safeguard (SG), and runs of the Panda whose estimates stay physically consistent
while today's Euclidean law's do not, with the residual of the bag within tolerance.
"""

import os

import numpy as np
import pytest

from robot_hinf_control.analysis import bag_runs as A
from robot_hinf_control.analysis.tables import table_rows
from robot_hinf_control.control import geometry as G
from robot_hinf_control.simulation.experiment import load_config, resolved, run_offline
from robot_hinf_control.control.conditions import GainError
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate_stepwise

from dissipation import central_rate, i1_sides, storage_rate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANDA = os.path.join(ROOT, 'config', 'panda.yaml')
CONSISTENT = {'adaptation_geometry': 'consistent'}


def panda_params():
    return resolved(load_config(PANDA))


def random_body(rng, scale=1.0):
    a = rng.standard_normal((4, 4))
    return G.parameters_of(scale * (a @ a.T + 0.05 * np.eye(4)))


def perturbed(theta, nb, rng, size=0.3):
    """Consistent parameters near theta: every body's J congruent to a random S J S^T."""
    out = theta.copy()
    for b in range(nb):
        s = np.eye(4) + size * rng.standard_normal((4, 4))
        J = G.pseudo_inertia(theta[10 * b : 10 * b + 10])
        out[10 * b : 10 * b + 10] = G.parameters_of(s @ J @ s.T)
    return out


# ------------------------------------------------------------------ the pseudo-inertia (PC)


def test_pseudo_inertia_of_a_box_and_of_a_point_mass():
    # uniform box of mass m and sides (a, b, c) with its centre at p: int x x^T dm about the
    # origin is m (diag(a^2, b^2, c^2) / 12 + p p^T)
    m, (a, b, c), p = 2.0, (0.3, 0.2, 0.1), np.array([0.1, -0.2, 0.05])
    ic = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    i0 = ic + m * (p @ p * np.eye(3) - np.outer(p, p))  # parallel axis
    th = np.array([m, *(m * p), i0[0, 0], i0[0, 1], i0[1, 1], i0[0, 2], i0[1, 2], i0[2, 2]])
    J = G.pseudo_inertia(th)
    want = np.zeros((4, 4))
    want[:3, :3] = m * (np.diag([a * a, b * b, c * c]) / 12 + np.outer(p, p))
    want[:3, 3] = want[3, :3] = m * p
    want[3, 3] = m
    assert np.allclose(J, want, rtol=0, atol=1e-15)
    assert np.allclose(G.parameters_of(J), th, rtol=0, atol=1e-15)
    assert G.consistent(th[None]).all()
    # a point mass is on the boundary (J of rank 1), a body breaking the triangle inequality
    # of its principal inertias (ixx > iyy + izz) and a negative mass are outside
    point = np.array([m, *(m * p), *[0.0] * 6])
    point[4:] = [
        m * (p @ p - p[0] ** 2),
        -m * p[0] * p[1],
        m * (p @ p - p[1] ** 2),
        -m * p[0] * p[2],
        -m * p[1] * p[2],
        m * (p @ p - p[2] ** 2),
    ]
    assert np.linalg.matrix_rank(G.pseudo_inertia(point), tol=1e-12) == 1
    assert not G.consistent(point[None]).all() or G.min_eigenvalues(point[None])[0] < 1e-12
    bad = th.copy()
    bad[4] = bad[6] + bad[9] + 0.01
    neg = th.copy()
    neg[0] = -0.1
    assert not G.consistent(np.array([bad, neg])).any()


def test_shipped_arms_are_consistent_and_the_euclidean_panda_run_is_not():
    """The premise of §7.6: every body of the Panda's URDF is physically consistent, and in
    the first second of the shipped run today's update makes bodies inconsistent."""
    sim_p, ctrl_p = panda_params()
    law = make_law(ctrl_p)
    assert G.consistent(G.bodies(law.nominal_theta, 7)).all()
    res = simulate_stepwise(make_plant(sim_p), law, 0.3)
    bad = np.array([~G.consistent(G.bodies(th, 7)) for th in res.thhat])
    assert bad[-1].sum() >= 3


# -------------------------------------------------- the barrier: Hessian, divergence (BD)


def test_hessian_is_that_of_minus_log_det_and_the_kernel_solves_the_update():
    rng = np.random.default_rng(3)
    th = np.array([random_body(rng) for _ in range(3)])
    H = G.hessian(th)
    eps = 1e-4
    E = eps * np.eye(10)
    ei, ej = E[:, None, :], E[None, :, :]  # (10, 1, 10) and (1, 10, 10): e_i, e_j
    for b in range(3):
        # the four-point central difference of psi at every (i, j), psi evaluated per body
        # on the whole (4, 10, 10) grid of perturbed parameters in one call
        pts = th[b] + np.stack([ei + ej, ei - ej, -ei + ej, -ei - ej])
        p = G.log_det_potential(pts.reshape(-1, 10)).reshape(4, 10, 10)
        fd = (p[0] - p[1] - p[2] + p[3]) / (4 * eps * eps)
        assert np.abs(fd - H[b]).max() <= 1e-5 * np.abs(H[b]).max()
        assert np.linalg.eigvalsh(H[b])[0] > 0
    # (MD): the compiled 10x10 solve equals numpy's, and the solution solves the system
    adapt = rng.uniform(0.1, 10.0, (3, 10))
    kappa = rng.uniform(0.1, 2.0, 3)
    g = rng.standard_normal((3, 10))
    v = G.consistent_rate(th, g, adapt, kappa)
    for b in range(3):
        res = (np.diag(1 / adapt[b]) + kappa[b] * H[b]) @ v[b] + g[b]
        assert np.abs(res).max() <= 1e-10 * np.abs(g[b]).max()
    flat = -g.reshape(-1).copy()
    G.consistent_rate_inplace(th.reshape(-1), flat, 1.0 / adapt.reshape(-1), kappa, 3)
    assert np.abs(flat.reshape(3, 10) - v).max() <= 1e-10 * np.abs(v).max()


def test_bregman_divergence_its_derivative_and_its_barrier():
    rng = np.random.default_rng(4)
    th = np.array([random_body(rng) for _ in range(2)])
    th_hat = np.array([random_body(rng) for _ in range(2)])
    assert np.allclose(G.bregman(th, th), 0.0, atol=1e-15)
    assert np.all(G.bregman(th, th_hat) > 0)
    # the closed form is psi(theta) - psi(thhat) - grad psi(thhat)^T (theta - thhat)
    psi = G.log_det_potential
    eps = 1e-6
    for b in range(2):
        grad = np.array(
            [
                (psi((th_hat[b] + eps * e)[None]) - psi((th_hat[b] - eps * e)[None]))[0] / (2 * eps)
                for e in np.eye(10)
            ]
        )
        direct = psi(th[b][None])[0] - psi(th_hat[b][None])[0] - grad @ (th[b] - th_hat[b])
        assert abs(direct - G.bregman(th[b][None], th_hat[b][None])[0]) <= 1e-7
    # d/dt D(theta, thhat(t)) = thtilde^T H(thhat) thhat' (§7.6), by central differences
    d = rng.standard_normal((2, 10))
    h = 1e-6
    fd = (G.bregman(th, th_hat + h * d) - G.bregman(th, th_hat - h * d)) / (2 * h)
    exact = np.einsum('bk,bkl,bl->b', th_hat - th, G.hessian(th_hat), d)
    assert np.allclose(fd, exact, rtol=1e-6)
    # a barrier: D grows without bound as thhat approaches the boundary of the set
    lam, vec = np.linalg.eigh(G.pseudo_inertia(th_hat[0]))
    ds = []
    for t in (1e-2, 1e-4, 1e-6):
        lt = lam.copy()
        lt[0] = t * lam[0]
        ds.append(G.bregman(th[:1], G.parameters_of((vec * lt) @ vec.T)[None])[0])
    assert ds[0] < ds[1] < ds[2] and ds[2] > 1e3 * ds[0] / 100


# ---------------------------------------------------------- the identity (I1) pointwise


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_identity_I1_holds_pointwise_with_the_bregman_storage(seed):
    """Vdot + |z|^2 - gamma^2 |w|^2 = -mu1 |e1|^2 - sum alpha3_i r_i^2 - gamma^2 |w - w*|^2 with
    V of (BV) and the update (MD), Vdot by central differences along the closed-loop vector
    field (state, reference time and estimates together); the estimate part alone gives
    d/dt V_est = -thtilde^T Y^T r exactly (the cancellation of §1.4)."""
    rng = np.random.default_rng(seed)
    sim_p, ctrl_p = panda_params()
    law = make_law(dict(ctrl_p, **CONSISTENT))
    plant = make_plant(sim_p)
    n, nb = law.n, 7
    theta = plant.true_for(law.model_labels)
    th = perturbed(theta, nb, rng, 0.1)
    t0 = 0.3 + rng.uniform()
    ref = law.reference(t0)
    x = np.concatenate([ref[0] + 0.02 * rng.standard_normal(n), ref[1] + 0.1 * rng.standard_normal(n)])
    w = rng.standard_normal(n)
    u, rate = law.evaluate(x, ref, th)
    h = 1e-3

    def est(lw, k):
        return lw.estimate_storage((th + k * h * rate)[None], theta)[0]

    vdot = storage_rate(law, plant, x, t0, th, u, rate, w, theta, h)
    lhs, rhs = i1_sides(law, x, ref, w, vdot)
    assert abs(lhs - rhs) <= 1e-6 * max(abs(rhs), abs(vdot))
    # the estimate part on its own
    _e1, _e2, r, s, sd = law.sliding(x, ref)
    y = law.robot.regressor(x[:n], x[n:], s, sd)
    want = -(y @ (th - theta)) @ r
    assert abs(central_rate(lambda k: est(law, k), h) - want) <= 1e-6 * abs(want)
    # ... which the Euclidean storage does not satisfy along this update (the test can fail)
    euclid = make_law(ctrl_p)
    assert abs(central_rate(lambda k: est(euclid, k), h) - want) > 1e-2 * abs(want)


# ------------------------------------------------------------------- the sampled step (SG)


def test_post_step_never_leaves_the_set():
    sim_p, ctrl_p = panda_params()
    law = make_law(dict(ctrl_p, **CONSISTENT))
    rng = np.random.default_rng(7)
    ref = law.reference(0.5)
    x = np.concatenate([ref[0] + 0.05 * rng.standard_normal(7), ref[1] + 0.5 * rng.standard_normal(7)])
    th = law.thhat0.copy()
    u, rate = law.evaluate(x, ref, th)
    # an ordinary step is kept as it is
    new = th + 1e-3 * rate
    kept = new.copy()
    law.post_step(kept)
    assert np.array_equal(kept, new) and law.halvings == 0
    # a step far too long (a stalled controller's dt) is halved body by body until
    # J(new) >= J(old) / 2: the estimate stays consistent
    big = th + 1e4 * rate
    assert not G.consistent(G.bodies(big, 7)).all()
    law.post_step(big)
    assert law.halvings > 0
    Jo, Jn = G.pseudo_inertia(G.bodies(th, 7)), G.pseudo_inertia(G.bodies(big, 7))
    assert np.all(np.linalg.eigvalsh(Jn - 0.5 * Jo) >= -1e-12)
    # a vector that is no step of the last evaluation (a reset, a foreign vector) is floored
    foreign = -law.thhat0
    law.post_step(foreign)
    assert G.consistent(G.bodies(foreign, 7)).all()


def test_inconsistent_initial_estimates_are_refused():
    # the paper's arm as a URDF has thin rods: their pseudo-inertia is singular
    with pytest.raises(GainError, match=r'consistent initial estimates.*link1'):
        make_law({'model': 'urdf', 'urdf_path': 'paper_2link.urdf', **CONSISTENT})
    sim_p, ctrl_p = panda_params()
    with pytest.raises(GainError, match='panda_link'):
        make_law(dict(ctrl_p, initial_estimate_scale=0.0, **CONSISTENT))


# ------------------------------------------------------------------- along trajectories


@pytest.fixture(scope='module')
def panda_bag(tmp_path_factory):
    d = tmp_path_factory.mktemp('consistent')
    out = str(d / 'bag')
    _, metrics, res = run_offline(PANDA, out, duration=1.5, overrides={'controller': dict(CONSISTENT)})
    return out, metrics, res


def test_panda_estimates_stay_consistent_and_the_bag_residual_is_within_tolerance(panda_bag):
    path, metrics, res = panda_bag
    lam = np.array([G.min_eigenvalues(G.bodies(th, 7)) for th in res.thhat])
    assert np.all(lam > 0), f'smallest eigenvalue {lam.min()}'
    assert res.extra.get('diverged_at') is None
    a = A.analyze_bag(path)
    assert a.residual_ok, (a.metrics.residual_max, a.residual_tolerance, a.residual_note)
    # analyze_bag reports the consistency of the estimates and names the geometry
    cons = a.estimates['consistency']
    assert cons['geometry'] == 'consistent' and cons['inconsistent_any'] == 0.0
    assert min(cons['min_eigenvalue'].values()) == pytest.approx(lam.min(), rel=1e-9)
    assert a.label.endswith(' consistent')
    rows = dict(table_rows([a]))
    assert rows['  samples with a body inconsistent / min eig J(th)'][0].startswith('0 %')
    assert abs(a.metrics.residual_max - metrics.residual_max) <= 1e-9 * max(1.0, metrics.v0)
    # the analysis scored it with the Bregman storage: V(0) is that of (BV), not the Euclidean
    sim_p, ctrl_p = panda_params()
    plant = make_plant(sim_p)
    theta = plant.true_for(make_law(ctrl_p).model_labels)
    lc = make_law(dict(ctrl_p, **CONSISTENT))
    v0 = lc.storage_series(res.x[:1], res.ref[:1], res.thhat[:1], theta)[0]
    v0e = make_law(ctrl_p).storage_series(res.x[:1], res.ref[:1], res.thhat[:1], theta)[0]
    assert abs(a.metrics.v0 - v0) <= 1e-9 * v0 and abs(v0 - v0e) > 1e-3 * v0


def test_analysis_reports_the_euclidean_estimates_inconsistent(tmp_path):
    out = str(tmp_path / 'bag')
    run_offline(PANDA, out, duration=0.3)
    a = A.analyze_bag(out)
    cons = a.estimates['consistency']
    assert cons['geometry'] == 'euclidean' and cons['inconsistent_any'] > 0.5
    assert min(cons['min_eigenvalue'].values()) < 0 and not a.label.endswith('consistent')


def test_consistent_run_keeps_its_residual_and_tracks(panda_bag):
    _, metrics, res = panda_bag
    assert metrics.residual_max <= 1e-3 * max(metrics.v0, 1.0)
    e1 = np.linalg.norm(res.x[:, :7] - res.ref[:, 0], axis=1)
    assert e1[-300:].max() < 0.1


def test_a_live_gain_change_keeps_the_pending_step_safeguarded():
    """The node evaluates, may swap the law (ros2 param set), then steps the estimates along
    the old rate: the new law still recognises the step as one and safeguards it (SG)."""
    sim_p, ctrl_p = panda_params()
    law = make_law(dict(ctrl_p, **CONSISTENT))
    ref = law.reference(0.5)
    rng = np.random.default_rng(8)
    x = np.concatenate([ref[0] + 0.05 * rng.standard_normal(7), ref[1] + 0.5 * rng.standard_normal(7)])
    th = law.thhat0.copy()
    _, rate = law.evaluate(x, ref, th)
    new_law = law.with_changes({'adaptation_gain': [5.0, 0.2, 0.2, 0.2] + [0.008] * 6})
    assert not np.array_equal(new_law._kappa, law._kappa)
    big = th + 1e4 * rate
    new_law.post_step(big)
    assert new_law.halvings > 0
    Jo, Jn = G.pseudo_inertia(G.bodies(th, 7)), G.pseudo_inertia(G.bodies(big, 7))
    assert np.all(np.linalg.eigvalsh(Jn - 0.5 * Jo) >= -1e-12)


def test_an_estimate_from_outside_the_set_gets_a_finite_rate_and_is_floored_back():
    """The node may hand the law estimates it did not produce (a restart that keeps Euclidean
    estimates, a user's vector): evaluate stays finite (the Euclidean rate for such a body)
    and post_step returns a consistent vector."""
    sim_p, ctrl_p = panda_params()
    law = make_law(dict(ctrl_p, **CONSISTENT))
    euclid = make_law(ctrl_p)
    res = simulate_stepwise(make_plant(sim_p), euclid, 0.2)
    th = res.thhat[-1].copy()
    assert not G.consistent(G.bodies(th, 7)).all()
    ref = law.reference(0.2)
    x = res.x[-1]
    u, rate = law.evaluate(x, ref, th)
    ue, rate_e = euclid.evaluate(x, ref, th)
    assert np.all(np.isfinite(rate)) and np.array_equal(u, ue)
    bad = ~G.consistent(G.bodies(th, 7))
    assert np.allclose(G.bodies(rate, 7)[bad], G.bodies(rate_e, 7)[bad], rtol=1e-14, atol=0)
    new = th + 1e-3 * rate
    law.post_step(new)
    assert G.consistent(G.bodies(new, 7)).all()
