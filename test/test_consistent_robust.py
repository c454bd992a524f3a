"""adaptation_robust projection (control-law.md §7.7): the projected update (PR) keeps the
estimates in the ball, and the identity (I1) turns into (D) with the extra term -pi <= 0,
pointwise for both geometries; under a constant bias the estimates of the Panda drift out of
the ball without it and stay in it with it, with the residual of (D) within tolerance.
"""

import os

import numpy as np
import pytest

from robot_hinf_control.control import geometry as G
from robot_hinf_control.simulation.experiment import load_config, resolved, score
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate_stepwise

from dissipation import i1_sides, storage_rate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANDA = os.path.join(ROOT, 'config', 'panda.yaml')


def relative_distance(law, th):
    """|thhat - theta_c|_{Gamma^-1} / |theta_c|_{Gamma^-1} per row of th."""
    c = law.nominal_theta
    d = np.atleast_2d(th) - c
    return np.sqrt(np.sum(d * d / law.adapt, axis=1) / np.sum(c * c / law.adapt))


@pytest.mark.parametrize('geometry', ['euclidean', 'consistent'])
def test_projection_is_tangent_and_turns_I1_into_D_pointwise(geometry):
    sim_p, ctrl_p = resolved(load_config(PANDA))
    free = make_law(dict(ctrl_p, adaptation_geometry=geometry))
    plant = make_plant(sim_p)
    n = free.n
    theta = plant.true_for(free.model_labels)  # = theta_c: inside the ball
    rng = np.random.default_rng(5)
    t0 = 0.8
    ref = free.reference(t0)
    x = np.concatenate([ref[0] + 0.02 * rng.standard_normal(n), ref[1] + 0.1 * rng.standard_normal(n)])
    w = rng.standard_normal(n)
    # a consistent estimate near the truth (every body's J congruent to S J S^T), where the
    # free update points outwards, and a ball whose sphere passes through it
    c = free.nominal_theta
    for _ in range(50):
        th = c.copy()
        for b in range(7):
            S = np.eye(4) + 0.05 * rng.standard_normal((4, 4))
            th[10 * b : 10 * b + 10] = G.parameters_of(S @ G.pseudo_inertia(c[10 * b : 10 * b + 10]) @ S.T)
        _, v = free.evaluate(x, ref, th)
        if ((th - c) / free.adapt) @ v > 0:
            break
    bound = relative_distance(free, th)[0]
    law = make_law(
        dict(ctrl_p, adaptation_geometry=geometry, adaptation_robust='projection', adaptation_bound=bound)
    )
    u, rate = law.evaluate(x, ref, th)
    uf, v = free.evaluate(x, ref, th)
    nrm = (th - c) / law.adapt
    assert np.array_equal(u, uf) and nrm @ v > 0  # active
    assert abs(nrm @ rate) <= 1e-9 * abs(nrm @ v)  # tangent: the ball is invariant
    # (I1) with the extra term: Vdot + |z|^2 - gamma^2 |w|^2 = rhs(I1) - pi, pi >= 0 the
    # projection's term -(thtilde^T n)(n^T v)/(n^T M^-1 n) of §7.7
    vdot = storage_rate(law, plant, x, t0, th, u, rate, w, theta, h=1e-3)
    lhs, rhs = i1_sides(law, x, ref, w, vdot)
    minv_n = law._metric_inverse(th, nrm)
    pi = ((th - theta) @ nrm) * (nrm @ v) / (nrm @ minv_n)
    assert pi > 0
    assert abs(lhs - (rhs - pi)) <= 1e-6 * max(abs(rhs), abs(vdot))


def bias_run(ctrl_changes, duration=3.0):
    """The Panda config started at the exact parameters, under a constant bias of 5 % of
    each joint's effort limit from 0.2 s on (not square integrable)."""
    sim_p, ctrl_p = resolved(load_config(PANDA))
    lim = make_plant(sim_p).effort_limit
    sim_p = dict(
        sim_p,
        duration=duration,
        **{
            'disturbance.profile': 'steps',
            'disturbance.t_start': 0.2,
            'disturbance.t_end': duration + 10.0,
            'disturbance.amplitude': list(0.05 * lim),
        },
    )
    law = make_law(dict(ctrl_p, initial_estimate_scale=1.0, **ctrl_changes))
    plant = make_plant(sim_p)
    res = simulate_stepwise(plant, law, duration)
    return law, plant, res


def test_constant_bias_drives_the_estimates_out_of_the_ball_without_projection():
    bound = 0.1
    law, plant, res = bias_run({})
    d = relative_distance(law, res.thhat)
    assert d[0] == 0.0 and d.max() > 1.5 * bound
    law_p, plant_p, res_p = bias_run({'adaptation_robust': 'projection', 'adaptation_bound': bound})
    dp = relative_distance(law_p, res_p.thhat)
    assert dp.max() <= bound * (1 + 1e-12) and dp.max() > 0.99 * bound
    assert res_p.extra.get('diverged_at') is None
    # (D) survives the projection: the truth (the URDF values) lies in the ball
    m = score(res_p, plant_p, law_p)
    assert m.residual_max <= 1e-3 * max(m.v0, 1.0)


def test_projection_with_the_consistent_geometry_keeps_both_sets():
    bound = 0.03
    law, _, res = bias_run(
        {'adaptation_geometry': 'consistent', 'adaptation_robust': 'projection', 'adaptation_bound': bound},
        duration=2.0,
    )
    d = relative_distance(law, res.thhat)
    assert d.max() <= bound * (1 + 1e-12) and d.max() > 0.99 * bound
    lam = np.array([G.min_eigenvalues(G.bodies(th, 7)) for th in res.thhat])
    assert np.all(lam > 0)
