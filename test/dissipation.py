"""The pointwise check of Theorem 1's dissipation inequality (I1) (docs/control-law.md §5),
shared by the tests of the URDF laws: dV/dt along the closed loop by 4th-order central
differences, and the two sides of (I1) at one state."""

import numpy as np


def central_rate(f, h):
    """d/dt f at 0 from f(-2), f(-1), f(1), f(2) (steps of h): 4th-order central differences
    (the barrier terms of the storage are large against their derivative)."""
    return (8 * (f(1) - f(-1)) - (f(2) - f(-2))) / (12 * h)


def storage_rate(law, plant, x, t0, th, u, rate, w, theta, h):
    """dV/dt at (x, t0, th) along x' = plant.rhs(x, u, w), th' = rate; V = law.storage_series
    with the true parameters ``theta``."""
    xdot = plant.rhs(x, u, w)

    def V(k):
        return law.storage_series(
            (x + k * h * xdot)[None], law.reference(t0 + k * h)[None], (th + k * h * rate)[None], theta
        )[0]

    return central_rate(V, h)


def i1_sides(law, x, ref, w, vdot):
    """(Vdot + |z|^2 - gamma^2 |w|^2, the right-hand side of (I1)) at one state: the right-hand
    side is -mu1 |e1|^2 - sum alpha3 r^2 - gamma^2 |w + r / (2 gamma^2)|^2."""
    e1, e2, r, _s, _sd = law.sliding(x, ref)
    g2 = law.gamma**2
    lhs = vdot + e1 @ e1 + e2 @ e2 - g2 * (w @ w)
    mu1 = law.alpha2 * law.beta1 - law.alpha2**2 - 1
    dw = w + r / (2 * g2)
    rhs = -mu1 * (e1 @ e1) - np.sum(law.alpha3 * r * r) - g2 * (dw @ dw)
    return lhs, rhs
