"""Projections of Theorem 2: smooth Pi of (21) (§2.5), Proj_D of (24)/(27) and the map onto D (§2.6)."""

import math

import numpy as np
import pytest

from robot_hinf_control.control.projection import (
    in_d,
    map_onto_d,
    map_onto_d_inplace,
    proj_d,
    smooth_projection,
)

DELTA = 400.0
B = 2.0  # alpha^2
RNG = np.random.default_rng(20260101)


def pi_ref(th, tau, delta):
    """Independent transcription of (21) (G2 = 1)."""
    if th >= delta or tau >= 0:
        return tau
    y = min(max((th - delta / 2) / (delta / 2), 0.0), 1.0)
    f = 3 * y * y - 2 * y**3
    return 0.0 if f == 0 else f ** (-tau) * tau


# ----------------------------------------------------------------------------- (21)


@pytest.mark.parametrize('th, tau', [(500.0, -3.0), (400.0, -3.0), (250.0, 2.0), (250.0, 0.0), (100.0, 0.0)])
def test_first_branch(th, tau):
    g2 = 7.0
    assert smooth_projection(th, tau, DELTA, g2) == (g2 * tau, 0.0, g2)


def test_second_branch_values_and_partials():
    g2 = 3.0
    for _ in range(200):
        th = RNG.uniform(0.5 * DELTA + 1.0, DELTA - 1e-3)
        tau = -RNG.uniform(1e-3, 5.0)
        P, Pth, Ptau = smooth_projection(th, tau, DELTA, g2)
        assert P == pytest.approx(g2 * pi_ref(th, tau, DELTA), rel=1e-12)
        assert tau <= P / g2 <= 0.0
        h = 1e-5
        dth = (pi_ref(th + h, tau, DELTA) - pi_ref(th - h, tau, DELTA)) / (2 * h)
        ht = 1e-6
        dtau = (pi_ref(th, tau + ht, DELTA) - pi_ref(th, tau - ht, DELTA)) / (2 * ht)
        assert Pth == pytest.approx(g2 * dth, rel=1e-5, abs=1e-9)
        assert Ptau == pytest.approx(g2 * dtau, rel=1e-6, abs=1e-9)


def test_zero_below_half_delta():
    for th in (0.0, 100.0, 0.5 * DELTA):
        assert smooth_projection(th, -2.0, DELTA, 5.0) == (0.0, 0.0, 0.0)


def test_c1_across_tau_zero():
    th = 0.7 * DELTA
    for eps in (1e-6, 1e-8):
        pm = smooth_projection(th, -eps, DELTA, 1.0)
        pp = smooth_projection(th, eps, DELTA, 1.0)
        assert abs(pm[0] - pp[0]) < 3 * eps
        assert pm[2] == pytest.approx(pp[2], abs=1e-5)  # dPi/dtau -> 1 from both sides
        assert abs(pm[1]) < 1e-5  # dPi/dth -> 0
    assert smooth_projection(th, 0.0, DELTA, 1.0) == (0.0, 0.0, 1.0)


def test_c1_across_theta_delta():
    tau = -4.0
    for eps in (1e-4, 1e-6):
        lo = smooth_projection(DELTA - eps, tau, DELTA, 1.0)
        hi = smooth_projection(DELTA + eps, tau, DELTA, 1.0)
        assert lo[0] == pytest.approx(hi[0], abs=1e-6)
        assert lo[1] == pytest.approx(hi[1], abs=1e-5)  # f'(delta) = 0
        assert lo[2] == pytest.approx(hi[2], abs=1e-6)


def test_projection_term_nonpositive_and_keeps_half_delta():
    # (th - k)(Pi - tau) <= 0 for any true k > delta (projection term of (I2))
    for _ in range(2000):
        th = RNG.uniform(0.3 * DELTA, 1.5 * DELTA)
        tau = RNG.normal(0.0, 5.0)
        k = RNG.uniform(DELTA * 1.0001, 5 * DELTA)
        P = smooth_projection(th, tau, DELTA, 1.0)[0]
        assert (th - k) * (P - tau) <= 1e-12
        if th <= 0.5 * DELTA:
            assert P >= 0.0
    # adversarial: a constant strongly negative drive never takes thhat2 below delta/2
    g2 = 200.0
    for tau in (-0.05, -1.0, -50.0):
        th = DELTA
        dt = 1e-3
        for _ in range(20000):
            th += dt * smooth_projection(th, tau, DELTA, g2)[0]
            assert th >= 0.5 * DELTA


# ----------------------------------------------------------------------------- Proj_D (24)/(27)

N1 = np.array([-1.0, 0.0])
N2 = np.array([-1.0, 1.0])


def random_point_of_d(n):
    s1 = B + RNG.exponential(3.0, n)
    s2 = s1 - B - RNG.exponential(3.0, n)
    return np.stack([s1, s2], axis=1)


def boundary_points(n):
    pts = []
    for _ in range(n):
        kind = RNG.integers(3)
        if kind == 0:  # face 1 only
            pts.append((B, -RNG.exponential(3.0)))
        elif kind == 1:  # face 2 only
            s1 = B + RNG.exponential(3.0)
            pts.append((s1, s1 - B))
        else:
            pts.append((B, 0.0))
    return np.array(pts)


def test_proj_d_interior_is_identity():
    for s in random_point_of_d(200):
        tau = RNG.normal(0, 10, 2)
        if s[0] - B > 1e-9 and s[0] - s[1] - B > 1e-9:
            assert proj_d(s[0], s[1], tau[0], tau[1], B) == (tau[0], tau[1])


def test_proj_d_on_boundary_cone_and_dissipative():
    thetas = random_point_of_d(50)
    for s in boundary_points(400):
        tau = RNG.normal(0, 10, 2)
        p = np.array(proj_d(s[0], s[1], tau[0], tau[1], B))
        act1 = s[0] - B <= 1e-12
        act2 = s[0] - s[1] - B <= 1e-12
        # stays in the tangent cone: no active face is crossed
        if act1:
            assert N1 @ p <= 1e-12
        if act2:
            assert N2 @ p <= 1e-12
        assert np.linalg.norm(p) <= np.linalg.norm(tau) + 1e-12
        # never increases the distance to any true parameter in D (compared with tau)
        for th in thetas:
            assert (s - th) @ (p - tau) <= 1e-9


def test_proj_d_vertex_rules():
    # both faces block: n1^T tau > 0 (tau1 < 0) and n2^T tau > 0 (tau2 > tau1)
    assert proj_d(B, 0.0, -3.0, -1.0, B) == (0.0, -1.0)  # tau2 <= 0 -> (0, tau2)
    assert proj_d(B, 0.0, -1.0, 3.0, B) == (1.0, 1.0)  # tau1 + tau2 >= 0 -> c2
    assert proj_d(B, 0.0, -3.0, 1.0, B) == (0.0, 0.0)  # otherwise 0
    # only face 2 blocks at the vertex: (0, tau2) is rejected by face 2, c2 accepted
    assert proj_d(B, 0.0, 1.0, 3.0, B) == (2.0, 2.0)
    # only face 1 blocks at the vertex
    assert proj_d(B, 0.0, -2.0, -5.0, B) == (0.0, -5.0)
    # neither blocks at the vertex
    assert proj_d(B, 0.0, 2.0, 1.0, B) == (2.0, 1.0)
    # single faces
    assert proj_d(B, -4.0, -2.0, 7.0, B) == (0.0, 7.0)
    assert proj_d(5.0, 3.0, -2.0, 4.0, B) == (1.0, 1.0)
    # small violation counts as active
    assert proj_d(B - 1e-3, -1.0, -2.0, 1.0, B) == (0.0, 1.0)


def test_estimates_stay_in_d_under_adversarial_rates():
    """Euler steps of s' = G Proj_D(s, tau) plus the map onto D never leave D."""
    for trial in range(20):
        s = random_point_of_d(1)[0]
        theta = random_point_of_d(1)[0]
        dist0 = np.linalg.norm(s - theta)
        dt = 1e-2
        for k in range(500):
            # adversarial: push towards the vertex / out of D most of the time
            tau = np.array([-20.0, 20.0 * math.sin(0.1 * k + trial)]) + RNG.normal(0, 3, 2)
            p = proj_d(s[0], s[1], tau[0], tau[1], B)
            y = s + dt * np.array(p)
            before = np.linalg.norm(y - theta)
            s = np.array(map_onto_d(y[0], y[1], B))
            assert in_d(s, B, tol=1e-12)  # face 2 holds up to rounding (a few ulps)
            assert np.linalg.norm(s - theta) <= before + 1e-12  # the map never moves away
        assert np.all(np.isfinite(s)) and dist0 >= 0


# ----------------------------------------------------------------------------- map onto D


def test_map_onto_d_is_euclidean_projection():
    samples = np.concatenate([random_point_of_d(300), boundary_points(100), [[B, 0.0]]])
    for _ in range(500):
        y = RNG.normal(0, 6, 2)
        c = np.array(map_onto_d(y[0], y[1], B))
        assert in_d(c, B, tol=1e-12)
        # variational inequality of the projection onto a convex set
        assert np.max((samples - c) @ (y - c)) <= 1e-9
        if in_d(y, B):
            assert np.array_equal(c, y)


def test_map_onto_d_cases_and_inplace():
    assert map_onto_d(5.0, 1.0, B) == (5.0, 1.0)
    assert map_onto_d(1.0, -3.0, B) == (B, -3.0)
    assert map_onto_d(3.0, 2.0, B) == (3.5, 1.5)
    assert map_onto_d(-5.0, 0.5, B) == (B, 0.0)
    v = np.array([9.0, 1.0, 5.0, 4.0])
    assert map_onto_d_inplace(v, 2, B)
    assert v.tolist() == [9.0, 1.0, 5.5, 3.5]
    assert not map_onto_d_inplace(v, 0, B)
