"""Parameter projections of Theorem 2 (control-law.md §2.5, §2.6).

* :func:`smooth_projection` -- the C^1 projection Pi of paper eq. (21) that keeps the
  stiffness estimate thhat2_i >= delta_i / 2, with its partial derivatives (needed by
  layer 2 of §2.4, because A contains thhat2_dot and u4 differentiates A).
* :func:`proj_d` -- Proj_D of paper eqs. (24)/(27): the Euclidean projection of a rate
  tau onto the tangent cone of the polytope D = {s : s1 >= alpha^2, s1 - s2 >= alpha^2}
  at s (§2.6, with the exact face / vertex rules).
* :func:`map_onto_d` -- the Euclidean projection of a *point* onto D, applied to thhat4
  and thhat6 after every complete integration step (§2.6).

All kernels are scalar numba code returning tuples (no allocation), so they can be
called from the 1 kHz law kernel.
"""

from __future__ import annotations

import math

from .._types import FloatArray
from ..jit import kernel

#: Face-activity tolerance of §2.6 ("s1 - b <= 1e-12" counts as on the face).
FACE_TOL = 1e-12
#: Acceptance tolerance of a one-face candidate against the other face (§2.6).
CANDIDATE_TOL = 1e-14


@kernel
def smooth_projection(th: float, tau: float, delta: float, g2: float) -> tuple[float, float, float]:
    """Smooth projection (21) for one joint, G2 included (§2.5).

    Pi(th, tau) = tau                 if th >= delta or tau >= 0,
                = f(th)^(-tau) tau    otherwise,
    f(th) = 3 y^2 - 2 y^3,  y = clip((th - delta/2)/(delta/2), 0, 1).

    Returns ``(P, P_theta, P_tau)`` = ``G2 * (Pi, dPi/dth, dPi/dtau)`` evaluated at
    ``(th, tau)``: P is thhat2_dot_i of (21); P_theta and P_tau are the layer-2
    placeholders of §2.4.  In the second branch with f = 0 (th <= delta/2) all three are
    0 (the limits; ln 0 is never evaluated).  Pi is C^1 across tau = 0 and th = delta.
    """
    if th >= delta or tau >= 0.0:
        return g2 * tau, 0.0, g2
    half = 0.5 * delta
    y = (th - half) / half
    if y <= 0.0:
        return 0.0, 0.0, 0.0
    if y > 1.0:  # unreachable for th < delta; kept for safety
        y = 1.0
    f = y * y * (3.0 - 2.0 * y)
    fp = 6.0 * y * (1.0 - y) / half
    lf = math.log(f)
    fmt = math.exp(-tau * lf)  # f^(-tau), in (0, 1]
    pi = fmt * tau
    dth = -tau * tau * fmt / f * fp  # -tau^2 f^(-tau-1) f'
    dtau = fmt * (1.0 - tau * lf)
    return g2 * pi, g2 * dth, g2 * dtau


@kernel
def proj_d(s1: float, s2: float, tau1: float, tau2: float, b: float) -> tuple[float, float]:
    """Proj_D(s, tau) of (24)/(27) for D = {s1 >= b, s1 - s2 >= b}, b = alpha^2 (§2.6).

    Face 1 (normal n1 = (-1, 0)) is active when s1 - b <= 1e-12, face 2 (n2 = (-1, 1))
    when s1 - s2 - b <= 1e-12; an active face blocks tau when n_j^T tau > 0.  No block:
    tau.  Otherwise the candidates c_1 = (0, tau2) then c_2 = ((tau1+tau2)/2)(1, 1) are
    tried (active faces only); the first one with the other face inactive or
    n_other^T c_j <= 1e-14 is returned; if none, 0.  Returns the projected pair (not
    multiplied by G4/G6).  tau - Proj_D is a non-negative combination of the active
    outward normals, so thtilde^T (Proj_D - tau) <= 0 whenever theta lies in D.
    """
    act1 = s1 - b <= FACE_TOL
    act2 = s1 - s2 - b <= FACE_TOL
    n1t = -tau1
    n2t = -tau1 + tau2
    block1 = act1 and n1t > 0.0
    block2 = act2 and n2t > 0.0
    if not (block1 or block2):
        return tau1, tau2
    if act1:
        c1 = 0.0
        c2 = tau2
        if (not act2) or (-c1 + c2 <= CANDIDATE_TOL):
            return c1, c2
    if act2:
        m = 0.5 * (tau1 + tau2)
        if (not act1) or (-m <= CANDIDATE_TOL):
            return m, m
    return 0.0, 0.0


@kernel
def map_onto_d(s1: float, s2: float, b: float) -> tuple[float, float]:
    """Euclidean projection of the point s onto D = {s1 >= b, s1 - s2 >= b} (§2.6).

    1. inside: keep; 2. s2 <= 0: (b, s2) (face 1); 3. closest point on the line of
    face 2, c = (s1 - t, s2 + t) with t = (s1 - s2 - b)/2, if c1 >= b; 4. the vertex (b, 0).
    """
    if s1 >= b and s1 - s2 >= b:
        return s1, s2
    if s2 <= 0.0:
        return b, s2
    t = 0.5 * (s1 - s2 - b)
    c1 = s1 - t
    c2 = s2 + t
    if c1 >= b:
        return c1, c2
    return b, 0.0


@kernel
def map_onto_d_inplace(v: FloatArray, i0: int, b: float) -> bool:
    """Map the pair ``v[i0], v[i0 + 1]`` onto D in place (§2.6); returns True if it moved."""
    n1, n2 = map_onto_d(v[i0], v[i0 + 1], b)
    moved = n1 != v[i0] or n2 != v[i0 + 1]
    v[i0] = n1
    v[i0 + 1] = n2
    return moved


def in_d(s: FloatArray, b: float, tol: float = 0.0) -> bool:
    """True if s = (s1, s2) lies in D (closed) for b = alpha^2, up to ``tol``.

    A point mapped onto face 2 by :func:`map_onto_d` satisfies s1 - s2 = b only up to
    rounding (a few ulps), so callers checking a mapped point should pass tol ~ 1e-12.
    """
    return bool(s[0] >= b - tol and s[0] - s[1] >= b - tol)
