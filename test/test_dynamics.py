"""Model identities of the two-link arm (control-law.md §0.2) on random states."""

import numpy as np
import pytest

from robot_hinf_control.model.arm import ArmParameters, theta4
from robot_hinf_control.model.dynamics import (
    coriolis,
    elastic_rhs,
    gravity,
    inertia,
    inertia_dot,
    regressor,
    rigid_energy,
    rigid_rhs,
    static_motor_positions,
)
from robot_hinf_control.model.plant import rk4_step

A = ArmParameters().a
RNG = np.random.default_rng(1)
STATES = [RNG.uniform(-4, 4, 8) for _ in range(50)]


def test_nominal_parameters_match_spec():
    np.testing.assert_allclose(A, [10.0, 2.5, 5.0 / 3.0, 98.1, 24.525], rtol=1e-12)
    np.testing.assert_allclose(gravity(np.zeros(2), A), [122.625, 24.525])
    np.testing.assert_allclose(theta4(A), [125 / 9, 25 / 4])


@pytest.mark.parametrize('v', STATES)
def test_regressor_times_parameters_is_the_model(v):
    q, qd, s, sd = v[0:2], v[2:4], v[4:6], v[6:8]
    lhs = regressor(q, qd, s, sd) @ A
    rhs = inertia(q, A) @ sd + coriolis(q, qd, A) @ s + gravity(q, A)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize('v', STATES)
def test_inertia_symmetric_positive_definite_and_det(v):
    b = inertia(v[0:2], A)
    np.testing.assert_array_equal(b, b.T)
    assert np.all(np.linalg.eigvalsh(b) > 0)
    det = np.linalg.det(b)
    assert np.isclose(det, theta4(A) @ [1.0, -(np.cos(v[1]) ** 2)])
    assert 275 / 36 - 1e-9 <= det <= 125 / 9 + 1e-9


@pytest.mark.parametrize('v', STATES)
def test_bdot_minus_2c_is_skew_and_bdot_is_the_derivative(v):
    q, qd = v[0:2], v[2:4]
    n = inertia_dot(q, qd, A) - 2.0 * coriolis(q, qd, A)
    np.testing.assert_allclose(n, -n.T, atol=1e-12)
    h = 1e-6
    fd = (inertia(q + h * qd, A) - inertia(q - h * qd, A)) / (2 * h)
    np.testing.assert_allclose(inertia_dot(q, qd, A), fd, atol=1e-7)
    # Christoffel form: C qdot is the Coriolis/centrifugal vector of the Lagrangian
    ekin = lambda qq, vv: 0.5 * vv @ inertia(qq, A) @ vv  # noqa: E731
    dk_dq = np.array([(ekin(q + h * e, qd) - ekin(q - h * e, qd)) / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(coriolis(q, qd, A) @ qd, inertia_dot(q, qd, A) @ qd - dk_dq, atol=1e-6)


@pytest.mark.parametrize('v', STATES[:10])
def test_rigid_rhs_solves_the_equation_of_motion(v):
    x, u, w = v[0:4], v[4:6] * 30, v[6:8] * 5
    dx = np.empty(4)
    rigid_rhs(x, u, w, A, dx)
    q, qd = x[0:2], x[2:4]
    res = inertia(q, A) @ dx[2:4] + coriolis(q, qd, A) @ qd + gravity(q, A) + w - u
    np.testing.assert_allclose(res, 0.0, atol=1e-9)
    np.testing.assert_array_equal(dx[0:2], qd)


def test_rigid_energy_is_conserved_without_input():
    x = np.array([0.3, -0.5, 1.0, -2.0])
    e0 = rigid_energy(x, A)
    for _ in range(3000):  # 3 s at 1 ms
        rk4_step(0, x, np.zeros(2), np.zeros(2), A, 1e-3)
    assert abs(rigid_energy(x, A) - e0) < 1e-6 * abs(e0) + 1e-6


def test_elastic_rhs_link_and_motor_equations():
    p = ArmParameters().elastic_vector()
    x = RNG.uniform(-1, 1, 8)
    u = np.array([12.0, -3.0])
    w = np.array([1.0, 2.0, -0.5, 0.7])
    dx = np.empty(8)
    elastic_rhs(x, u, w, p, dx)
    ql, qld, qm = x[0:2], x[2:4], x[4:6]
    k = np.diag(p[5:7])
    link = inertia(ql, A) @ dx[2:4] + coriolis(ql, qld, A) @ qld + gravity(ql, A) + k @ (ql - qm) + w[0:2]
    motor = np.diag(p[7:9]) @ dx[6:8] - k @ (ql - qm) + w[2:4] - u
    np.testing.assert_allclose(link, 0.0, atol=1e-9)
    np.testing.assert_allclose(motor, 0.0, atol=1e-9)


def test_static_equilibrium_of_elastic_arm():
    p = ArmParameters().elastic_vector()
    qm = static_motor_positions(np.zeros(2), p)
    np.testing.assert_allclose(qm, [0.122625, 0.024525])
    dx = np.empty(8)
    elastic_rhs(np.concatenate([[0, 0, 0, 0], qm, [0, 0]]), np.zeros(2), np.zeros(4), p, dx)
    np.testing.assert_allclose(dx[2:4], 0.0, atol=1e-12)


def test_bad_physical_parameters_are_refused():
    with pytest.raises(ValueError, match='mass'):
        ArmParameters(mass=[1.0, -1.0])
    with pytest.raises(ValueError, match='one value per joint'):
        ArmParameters(length=[1.0])
    with pytest.raises(ValueError, match='gravity'):
        ArmParameters(gravity=float('nan'))
