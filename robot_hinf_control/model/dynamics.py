"""Two-link arm dynamics: B, C, g, the Slotine-Li regressor and the plant vector fields.

All functions are scalarized numba kernels over float64 arrays (a 2x2 numpy solve alone
costs microseconds; these cost tens of nanoseconds).  Parameter vector ``a`` is
(a1..a5) of control-law.md §0.2; the elastic plant vector is (a1..a5, k1, k2, J1, J2).
"""

from __future__ import annotations

import math

import numpy as np

from .._types import ArrayLike, FloatArray
from ..jit import kernel


@kernel
def inertia(q: FloatArray, a: FloatArray) -> FloatArray:
    """B(q) of §0.2 (symmetric positive definite)."""
    c2 = math.cos(q[1])
    b = np.empty((2, 2))
    b[0, 0] = a[0] + 2.0 * a[1] * c2
    b[0, 1] = a[2] + a[1] * c2
    b[1, 0] = b[0, 1]
    b[1, 1] = a[2]
    return b


@kernel
def coriolis(q: FloatArray, qd: FloatArray, a: FloatArray) -> FloatArray:
    """C(q, qdot) in Christoffel form, so that Bdot - 2C is skew (P1)."""
    h = a[1] * math.sin(q[1])
    c = np.empty((2, 2))
    c[0, 0] = -h * qd[1]
    c[0, 1] = -h * (qd[0] + qd[1])
    c[1, 0] = h * qd[0]
    c[1, 1] = 0.0
    return c


@kernel
def inertia_dot(q: FloatArray, qd: FloatArray, a: FloatArray) -> FloatArray:
    """Bdot = -a2 sin q2 qdot2 [[2, 1], [1, 0]]."""
    h = -a[1] * math.sin(q[1]) * qd[1]
    bd = np.empty((2, 2))
    bd[0, 0] = 2.0 * h
    bd[0, 1] = h
    bd[1, 0] = h
    bd[1, 1] = 0.0
    return bd


@kernel
def gravity(q: FloatArray, a: FloatArray) -> FloatArray:
    """g(q) = (a4 cos q1 + a5 cos(q1+q2), a5 cos(q1+q2))."""
    c12 = math.cos(q[0] + q[1])
    g = np.empty(2)
    g[0] = a[3] * math.cos(q[0]) + a[4] * c12
    g[1] = a[4] * c12
    return g


@kernel
def regressor_into(q: FloatArray, qd: FloatArray, s: FloatArray, sd: FloatArray, y: FloatArray) -> None:
    """Slotine-Li regressor: Y(q, qdot, s, sdot) a = B(q) sdot + C(q, qdot) s + g(q) (§0.2).

    Writes the 2x5 matrix into ``y`` (no allocation: this sits in the 1 kHz loop).
    """
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c1 = math.cos(q[0])
    c12 = math.cos(q[0] + q[1])
    y[0, 0] = sd[0]
    y[0, 1] = c2 * (2.0 * sd[0] + sd[1]) - s2 * (qd[1] * s[0] + (qd[0] + qd[1]) * s[1])
    y[0, 2] = sd[1]
    y[0, 3] = c1
    y[0, 4] = c12
    y[1, 0] = 0.0
    y[1, 1] = c2 * sd[0] + s2 * qd[0] * s[0]
    y[1, 2] = sd[0] + sd[1]
    y[1, 3] = 0.0
    y[1, 4] = c12


@kernel
def regressor(q: FloatArray, qd: FloatArray, s: FloatArray, sd: FloatArray) -> FloatArray:
    y = np.empty((2, 5))
    regressor_into(q, qd, s, sd, y)
    return y


@kernel
def _link_accel(x: FloatArray, p: FloatArray, tau1: float, tau2: float, dx: FloatArray) -> None:
    """dx[0:4] = (qdot, qdd) of B(q) qdd + C(q, qdot) qdot + g(q) = tau, B^{-1} in closed form."""
    c2 = math.cos(x[1])
    h = p[1] * math.sin(x[1])
    c12 = math.cos(x[0] + x[1])
    qd1 = x[2]
    qd2 = x[3]
    b11 = p[0] + 2.0 * p[1] * c2
    b12 = p[2] + p[1] * c2
    b22 = p[2]
    r1 = tau1 + h * qd2 * qd1 + h * (qd1 + qd2) * qd2 - p[3] * math.cos(x[0]) - p[4] * c12
    r2 = tau2 - h * qd1 * qd1 - p[4] * c12
    det = b11 * b22 - b12 * b12
    dx[0] = qd1
    dx[1] = qd2
    dx[2] = (b22 * r1 - b12 * r2) / det
    dx[3] = (-b12 * r1 + b11 * r2) / det


@kernel
def rigid_rhs(x: FloatArray, u: FloatArray, w: FloatArray, p: FloatArray, dx: FloatArray) -> None:
    """Rigid plant B qdd + C qdot + g + w = u (paper eq. 5), state x = (q, qdot)."""
    _link_accel(x, p, u[0] - w[0], u[1] - w[1], dx)


@kernel
def elastic_rhs(x: FloatArray, u: FloatArray, w: FloatArray, p: FloatArray, dx: FloatArray) -> None:
    """Elastic-joint plant (Spong 1987, control-law.md §2), x = (ql, ql', qm, qm').

    B1(ql) ql'' + C ql' + g + K(ql - qm) + w1 = 0,   B2 qm'' - K(ql - qm) + w2 = u,
    with w = (w1, w2) and p = (a1..a5, k1, k2, J1, J2).
    """
    el1 = p[5] * (x[0] - x[4])
    el2 = p[6] * (x[1] - x[5])
    _link_accel(x, p, -w[0] - el1, -w[1] - el2, dx)
    dx[4] = x[6]
    dx[5] = x[7]
    dx[6] = (u[0] + el1 - w[2]) / p[7]
    dx[7] = (u[1] + el2 - w[3]) / p[8]


def elastic_energy(x: FloatArray, p: FloatArray) -> float:
    """Total mechanical energy of the elastic plant (for the u = w = 0 conservation test)."""
    q = np.asarray(x[0:2])
    b = inertia(q, p[:5])
    kin = 0.5 * x[2:4] @ b @ x[2:4] + 0.5 * (p[7] * x[6] ** 2 + p[8] * x[7] ** 2)
    pot = p[3] * math.sin(q[0]) + p[4] * math.sin(q[0] + q[1])
    spring = 0.5 * (p[5] * (x[0] - x[4]) ** 2 + p[6] * (x[1] - x[5]) ** 2)
    return kin + pot + spring


def rigid_energy(x: FloatArray, a: FloatArray) -> float:
    """Kinetic + potential energy of the rigid arm (gravity potential consistent with g(q))."""
    q = np.asarray(x[0:2])
    b = inertia(q, a)
    return 0.5 * x[2:4] @ b @ x[2:4] + a[3] * math.sin(q[0]) + a[4] * math.sin(q[0] + q[1])


def static_motor_positions(ql: ArrayLike, p: FloatArray) -> FloatArray:
    """Motor positions that hold the elastic arm at rest at ql: qm = ql + K^{-1} g(ql) (§2.7)."""
    ql = np.asarray(ql, dtype=float)
    return ql + gravity(ql, p[:5]) / np.asarray(p[5:7])
