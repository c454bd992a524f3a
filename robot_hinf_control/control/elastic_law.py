"""Theorem 2: adaptive nonlinear H-infinity tracking for elastic-joint arms (control-law.md §2).

The law itself is generated (``elastic_generated.elastic_law_eval``, §2.4); this module
adds the labels, monomial parameter vectors, initial estimates (§2.7), gain packing and
conditions (§2.8), the post-step map onto D (§2.6), the storage function of (I2) and its
right-hand side (§5). The closed loop that verifies them is the shared one
(``simulate(plant, law, T, 'continuous', slack=True)`` with ``storage.law_slack``).

Array layouts
-------------
``gains`` (float64, length 14, :data:`GAINS_LAYOUT`)::

    0 gamma  1 beta1  2 alpha2  3 alpha3  4 alpha4  5 alpha5  6 c3  7 c4
    8 G1  9 G2  10 G3  11 G4  12 G5  13 G6

``const`` (float64, length 3, :data:`CONST_LAYOUT`): ``0 delta_1  1 delta_2  2 alpha_sq``
(the a priori knowledge: K > diag(delta), Delta(ql) >= alpha_sq).

``thhat`` (105): thhat1 (7: a1..a5, k1, k2) | thhat2 (2: k) | thhat3 (21, §2.2 order) |
thhat4 (2) | thhat5 (71, §2.3 order) | thhat6 (2); labels :data:`ELASTIC_ESTIMATE_LABELS`.

``x`` = (ql1, ql2, ql'1, ql'2, qm1, qm2, qm'1, qm'2); ``ref[k, j]`` = qd_j^(k), k = 0..4;
plant vector ``p`` = (a1..a5, k1, k2, J1, J2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .._types import ArrayLike, FloatArray
from ..model.arm import theta4 as _theta4
from .conditions import check_sliding_gains
from .elastic_generated import (
    DIAG_NAMES,
    THETA3_EXPONENTS,
    THETA3_MONOMIALS,
    THETA5_EXPONENTS,
    THETA5_MONOMIALS,
    elastic_law_eval,
)
from ..jit import kernel
from .elastic_layout import CONST_LAYOUT, GAINS_LAYOUT, SCALAR_GAINS  # noqa: F401 - the law's layout
from .projection import in_d, map_onto_d, map_onto_d_inplace


#: (name, offset, length) of the six estimate blocks inside the 105-vector (§2.8).
BLOCKS = (('th1', 0, 7), ('th2', 7, 2), ('th3', 9, 21), ('th4', 30, 2), ('th5', 32, 71), ('th6', 103, 2))
N_ESTIMATES = 105
TH4 = 30
TH6 = 103

ELASTIC_ESTIMATE_LABELS = tuple(
    [f'th1.{n}' for n in ('a1', 'a2', 'a3', 'a4', 'a5', 'k1', 'k2')]
    + ['th2.k1', 'th2.k2']
    + [f'th3.{m}' for m in THETA3_MONOMIALS]
    + ['th4.1', 'th4.2']
    + [f'th5.{m}' for m in THETA5_MONOMIALS]
    + ['th6.1', 'th6.2']
)
assert len(ELASTIC_ESTIMATE_LABELS) == N_ESTIMATES

#: Index of each entry of the tuple returned by the generated law.
DIAG_INDEX = {n: i for i, n in enumerate(DIAG_NAMES)}


# ---------------------------------------------------------------------------------------
# parameter vectors (§2.2, §2.3, §2.7)


def _monomials(p: ArrayLike, exps: Sequence[Sequence[int]]) -> FloatArray:
    p = np.asarray(p, dtype=float)
    out = np.empty(len(exps))
    for i, e in enumerate(exps):
        v = 1.0
        for base, k in zip(p, e):
            if k:
                v *= base**k
        out[i] = v
    return out


def theta3(p: ArrayLike) -> FloatArray:
    """theta3(p) of §2.2 (21 monomials in a1..a5, k1, k2), p = (a1..a5, k1, k2[, J1, J2])."""
    return _monomials(np.asarray(p, dtype=float)[:7], THETA3_EXPONENTS)


def theta5(p: ArrayLike) -> FloatArray:
    """theta5(p) of §2.3 (71 monomials in a1..a5, k1, k2, J1, J2), p of length 9."""
    return _monomials(np.asarray(p, dtype=float)[:9], THETA5_EXPONENTS)


def theta4(p: ArrayLike) -> FloatArray:
    """theta4 = (a1 a3 - a3^2, a2^2) (§0.2); also the true value of theta6."""
    return _theta4(np.asarray(p, dtype=float)[:5])


def true_estimate_vector(p: ArrayLike) -> FloatArray:
    """The 105 true values, labels as ELASTIC_ESTIMATE_LABELS (§2.8).

    ((a, k), k, theta3(p), theta4(a), theta5(p), theta4(a)) for p = (a1..a5, k1, k2, J1, J2).
    """
    p = np.asarray(p, dtype=float)
    if p.shape != (9,):
        raise ValueError(f'elastic plant vector needs 9 entries (a1..a5, k1, k2, J1, J2), got {p.shape}')
    t4 = theta4(p)
    return np.concatenate([p[:7], p[5:7], theta3(p), t4, theta5(p), t4])


def initial_estimates(p0: ArrayLike, sigma: float = 0.5) -> FloatArray:
    """Initial estimates of §2.7: evaluate the monomial lists at the nominal p0, then scale.

    thhat1 = sigma (a0, k0), thhat2 = sigma k0, thhat3 = sigma theta3(p0),
    thhat4 = thhat6 = sigma theta4(a0), thhat5 = sigma theta5(p0) (not theta(sigma p0)).
    """
    sigma = float(sigma)
    if not (sigma > 0.0 and math.isfinite(sigma)):
        raise ValueError(f'initial estimate scale sigma must be > 0, got {sigma}')
    return sigma * true_estimate_vector(p0)


# ---------------------------------------------------------------------------------------
# gains


@dataclass
class ElasticGains:
    """Theorem 2 gains and a priori knowledge, defaults of §2.8 / §6.4 for gamma = 1."""

    gamma: float = 1.0
    beta1: float = 3.0
    alpha2: float = 1.5
    alpha3: float = 1.0
    alpha4: float = 30.0
    alpha5: float = 0.015
    c3: float = 100.0
    c4: float = 0.1
    G: tuple[float, ...] = (200.0, 200.0, 1.0, 1.0, 1.0, 1.0)
    delta: tuple[float, ...] = (400.0, 400.0)
    alpha_sq: float = 2.0

    @classmethod
    def recommended(cls, gamma: float = 1.0, **kw: Any) -> ElasticGains:
        """§6.4 weights: c3 = 100, c4 = 0.1 for gamma >= 0.3, c3 = 10, c4 = 1e-3 below;
        alpha4 = 0.3 c3, alpha5 = 0.15 c4."""
        c3, c4 = (100.0, 0.1) if gamma >= 0.3 - 1e-12 else (10.0, 1e-3)
        base: dict[str, Any] = dict(gamma=gamma, c3=c3, c4=c4, alpha4=0.3 * c3, alpha5=0.15 * c4)
        base.update(kw)
        return cls(**base)

    def pack(self) -> tuple[FloatArray, FloatArray]:
        """Return (gains, const) float64 arrays in GAINS_LAYOUT / CONST_LAYOUT order."""
        G = tuple(float(g) for g in self.G)
        d = tuple(float(x) for x in self.delta)
        if len(G) != 6:
            raise ValueError(f'G needs six scalars G1..G6, got {len(G)}')
        if len(d) != 2:
            raise ValueError(f'delta needs one value per joint (2), got {len(d)}')
        gains = np.array(
            [
                self.gamma,
                self.beta1,
                self.alpha2,
                self.alpha3,
                self.alpha4,
                self.alpha5,
                self.c3,
                self.c4,
                *G,
            ],
            dtype=float,
        )
        const = np.array([*d, self.alpha_sq], dtype=float)
        return gains, const


def pack_gains(mapping: Mapping[str, Any], strict: bool = False) -> tuple[FloatArray, FloatArray]:
    """dict-based packer -> (gains, const) in GAINS_LAYOUT / CONST_LAYOUT order.

    Keys: gamma, beta1, alpha2, alpha3, alpha4, alpha5, c3, c4, alpha_sq; the adaptation
    gains as ``G`` (six scalars), ``G1``..``G6`` or ``adaptation_gain`` (the controller
    parameter name; six scalars G1..G6); ``delta`` (per joint) or ``delta_1``, ``delta_2``.
    Missing keys take the ElasticGains defaults (§6.4, gamma = 1).  Other keys are ignored
    unless ``strict``.  The values are not checked here: see :func:`check_elastic_gains`.
    """
    m = dict(mapping)
    kw: dict[str, float] = {}
    for k in ('gamma', 'beta1', 'alpha2', 'alpha3', 'alpha4', 'alpha5', 'c3', 'c4', 'alpha_sq'):
        if k in m:
            kw[k] = float(m.pop(k))
    G = list(ElasticGains().G)
    for key in ('adaptation_gain', 'G'):
        if key in m:
            vals = np.atleast_1d(np.asarray(m.pop(key), dtype=float)).tolist()
            if len(vals) != 6:
                raise ValueError(
                    f'{key}: Theorem 2 needs six scalar adaptation gains G1..G6, got {len(vals)} value(s)'
                )
            G = vals
    for i in range(6):
        if f'G{i + 1}' in m:
            G[i] = float(m.pop(f'G{i + 1}'))
    d = list(ElasticGains().delta)
    if 'delta' in m:
        d = np.atleast_1d(np.asarray(m.pop('delta'), dtype=float)).tolist()
        if len(d) == 1:
            d = d * 2
    for i in range(2):
        if f'delta_{i + 1}' in m:
            d[i] = float(m.pop(f'delta_{i + 1}'))
    if strict and m:
        raise ValueError(f'unknown Theorem 2 gain(s): {sorted(m)}')
    return ElasticGains(G=tuple(G), delta=tuple(d), **kw).pack()


def check_initial_estimates(
    thhat0: ArrayLike, gains: ArrayLike, const: FloatArray
) -> tuple[FloatArray, list[str]]:
    """Check the gains, map thhat4(0), thhat6(0) onto D if needed (§2.7) and check thhat2(0).

    Returns (thhat0 as used, list of notes).  Raises ValueError naming the violated condition.
    """
    check_elastic_gains(gains, const)
    th, notes = map_initial_onto_d(thhat0, const)
    notes = notes + check_elastic_gains(gains, const, th)
    return th, notes


def check_elastic_gains(gains: ArrayLike, const: ArrayLike, thhat0: ArrayLike | None = None) -> list[str]:
    """Raise ValueError naming the first violated condition of §2.8 (and §2.7 if thhat0).

    gamma > 0, beta1 > 2, mu1 = alpha2 beta1 - alpha2^2 - 1 > 0 (alpha2 in
    ((beta1 - sqrt(beta1^2 - 4))/2, (beta1 + sqrt(beta1^2 - 4))/2)), alpha3, alpha4,
    alpha5 > 0, c3, c4 > 0, G1..G6 > 0, delta_i > 0, alpha_sq > 0; with thhat0:
    thhat2_i(0) > delta_i/2 (hard; recommended >= delta_i) and thhat4(0), thhat6(0) in D.
    Returns a list of warnings (thhat2_i(0) in (delta_i/2, delta_i)).
    """
    g = np.asarray(gains, dtype=float)
    c = np.asarray(const, dtype=float)
    if g.shape != (len(GAINS_LAYOUT),):
        raise ValueError(f'gains must have {len(GAINS_LAYOUT)} entries {GAINS_LAYOUT}, got {g.shape}')
    if c.shape != (len(CONST_LAYOUT),):
        raise ValueError(f'const must have {len(CONST_LAYOUT)} entries {CONST_LAYOUT}, got {c.shape}')
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(c))):
        raise ValueError('gains and const must be finite')
    gamma, beta1, alpha2, alpha3, alpha4, alpha5, c3, c4 = g[:8]
    check_sliding_gains(gamma, beta1, alpha2, alpha3)
    for name, val in (('alpha4', alpha4), ('alpha5', alpha5), ('c3', c3), ('c4', c4)):
        if not val > 0:
            raise ValueError(f'{name} > 0 violated ({name} = {val})')
    for i in range(6):
        if not g[8 + i] > 0:
            raise ValueError(f'G{i + 1} > 0 violated (G{i + 1} = {g[8 + i]})')
    for i in range(2):
        if not c[i] > 0:
            raise ValueError(f'delta_{i + 1} > 0 violated (delta_{i + 1} = {c[i]})')
    if not c[2] > 0:
        raise ValueError(f'alpha_sq > 0 violated (alpha_sq = {c[2]})')
    warnings: list[str] = []
    if thhat0 is not None:
        th = np.asarray(thhat0, dtype=float)
        if th.shape != (N_ESTIMATES,):
            raise ValueError(f'thhat0 must have {N_ESTIMATES} entries, got {th.shape}')
        for i in range(2):
            t2 = th[7 + i]
            if not t2 > 0.5 * c[i]:
                raise ValueError(
                    f'thhat2_{i + 1}(0) > delta_{i + 1}/2 violated '
                    f'(thhat2_{i + 1}(0) = {t2}, delta_{i + 1} = {c[i]})'
                )
            if t2 < c[i]:
                warnings.append(
                    f'thhat2_{i + 1}(0) = {t2} < delta_{i + 1} = {c[i]}: '
                    f'projection (21) starts in its second branch'
                )
        for name, o in (('thhat4', TH4), ('thhat6', TH6)):
            if not in_d(th[o : o + 2], c[2]):
                raise ValueError(
                    f'{name}(0) in D violated ({name}(0) = {tuple(float(v) for v in th[o : o + 2])}, '
                    f'D = {{s1 >= {c[2]}, s1 - s2 >= {c[2]}}}); map it onto D first'
                )
    return warnings


def map_initial_onto_d(thhat0: ArrayLike, const: FloatArray) -> tuple[FloatArray, list[str]]:
    """Return (thhat0 with thhat4, thhat6 mapped onto D, list of messages) (§2.7)."""
    th = np.array(thhat0, dtype=float)
    msgs: list[str] = []
    for name, o in (('thhat4', TH4), ('thhat6', TH6)):
        old = (float(th[o]), float(th[o + 1]))
        n = map_onto_d(old[0], old[1], float(const[2]))
        if n != old:
            th[o], th[o + 1] = n
            msgs.append(f'{name}(0) = {old} outside D, mapped onto D: {n}')
    return th, msgs


# ---------------------------------------------------------------------------------------
# the law kernel


@kernel
def elastic_adaptive_hinf_kernel(
    x: FloatArray,
    ref: FloatArray,
    thhat: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    u_out: FloatArray,
    thdot_out: FloatArray,
) -> None:
    """Theorem 2 law (§2.8 steps 1-6): writes u_out[2] (motor torques), thdot_out[105]."""
    elastic_law_eval(x, ref, thhat, gains, const, u_out, thdot_out)


@kernel
def elastic_post_step(thhat: FloatArray, gains: FloatArray, const: FloatArray) -> None:
    """Map thhat4 and thhat6 back onto D in place, after each complete step (§2.6)."""
    map_onto_d_inplace(thhat, TH4, const[2])
    map_onto_d_inplace(thhat, TH6, const[2])


def elastic_law_diagnostics(
    x: ArrayLike, ref: ArrayLike, thhat: ArrayLike, gains: ArrayLike, const: ArrayLike
) -> dict[str, Any]:
    """Evaluate the law once; return a dict of u, thdot and every DIAG_NAMES intermediate."""
    u = np.zeros(2)
    thd = np.zeros(N_ESTIMATES)
    d = elastic_law_eval(
        np.asarray(x, float),
        np.asarray(ref, float),
        np.asarray(thhat, float),
        np.asarray(gains, float),
        np.asarray(const, float),
        u,
        thd,
    )
    out: dict[str, Any] = {n: d[i] for i, n in enumerate(DIAG_NAMES)}
    out['u'] = u
    out['thdot'] = thd
    return out


# ---------------------------------------------------------------------------------------
# storage function and identity (I2)


@kernel
def _storage_parts_d(
    x: FloatArray, th: FloatArray, gains: FloatArray, p: FloatArray, thtrue: FloatArray, d: tuple[float, ...]
) -> tuple[float, float]:
    """(V_state, V_est) of (I2) from the law's diagnostic tuple d (true p for Delta, B1, B2)."""
    beta1 = gains[1]
    c3 = gains[6]
    c4 = gains[7]
    c2 = math.cos(x[1])
    b11 = p[0] + 2.0 * p[1] * c2
    b12 = p[2] + p[1] * c2
    b22 = p[2]
    delta = p[0] * p[2] - p[2] * p[2] - p[1] * p[1] * c2 * c2
    e11 = d[38]
    e12 = d[39]
    r1 = d[36]
    r2 = d[37]
    n1 = d[16]
    n2 = d[17]
    m1 = d[29]
    m2 = d[30]
    vs = (
        0.5 * beta1 * (e11 * e11 + e12 * e12)
        + 0.5 * (b11 * r1 * r1 + 2.0 * b12 * r1 * r2 + b22 * r2 * r2)
        + 0.5 * c3 * delta * (n1 * n1 + n2 * n2)
        + 0.5 * c4 * delta * (p[7] * m1 * m1 + p[8] * m2 * m2)
    )
    ve = 0.0
    for i in range(105):
        gi = _block_gain(i, gains)
        dt = th[i] - thtrue[i]
        ve += 0.5 * dt * dt / gi
    return vs, ve


@kernel
def _block_gain(i: int, gains: FloatArray) -> float:
    if i < 7:
        return gains[8]
    if i < 9:
        return gains[9]
    if i < 30:
        return gains[10]
    if i < 32:
        return gains[11]
    if i < 103:
        return gains[12]
    return gains[13]


@kernel
def _i2_rhs_d(
    x: FloatArray,
    th: FloatArray,
    thd: FloatArray,
    w: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    p: FloatArray,
    d: tuple[float, ...],
) -> float:
    """Right-hand side of (I2) (slack terms) from the law's diagnostic tuple d."""
    gamma = gains[0]
    beta1 = gains[1]
    alpha2 = gains[2]
    alpha3 = gains[3]
    alpha4 = gains[4]
    alpha5 = gains[5]
    c3 = gains[6]
    c4 = gains[7]
    mu1 = alpha2 * beta1 - alpha2 * alpha2 - 1.0
    c2 = math.cos(x[1])
    a1 = p[0]
    a2 = p[1]
    a3 = p[2]
    j1 = p[7]
    j2 = p[8]
    delta = a1 * a3 - a3 * a3 - a2 * a2 * c2 * c2
    ad11 = a3
    ad12 = -(a3 + a2 * c2)
    ad22 = a1 + 2.0 * a2 * c2
    e11 = d[38]
    e12 = d[39]
    r1 = d[36]
    r2 = d[37]
    n1 = d[16]
    n2 = d[17]
    m1 = d[29]
    m2 = d[30]
    M11 = d[12]
    M12 = d[13]
    M21 = d[14]
    M22 = d[15]
    L11 = d[25]
    L12 = d[26]
    L21 = d[27]
    L22 = d[28]
    # rho1 = -r + c3 adjB1 M^T eta1 + c4 adjB1 L^T B2 eta2,  rho2 = -c4 Delta eta2
    mt1 = M11 * n1 + M21 * n2
    mt2 = M12 * n1 + M22 * n2
    lt1 = L11 * j1 * m1 + L21 * j2 * m2
    lt2 = L12 * j1 * m1 + L22 * j2 * m2
    q1 = c3 * mt1 + c4 * lt1
    q2 = c3 * mt2 + c4 * lt2
    rho11 = -r1 + ad11 * q1 + ad12 * q2
    rho12 = -r2 + ad12 * q1 + ad22 * q2
    rho21 = -c4 * delta * m1
    rho22 = -c4 * delta * m2
    g2i = 1.0 / (2.0 * gamma * gamma)
    dw1 = w[0] - rho11 * g2i
    dw2 = w[1] - rho12 * g2i
    dw3 = w[2] - rho21 * g2i
    dw4 = w[3] - rho22 * g2i
    rhs = (
        -mu1 * (e11 * e11 + e12 * e12)
        - alpha3 * (r1 * r1 + r2 * r2)
        - alpha4 * (n1 * n1 + n2 * n2)
        - alpha5 * (m1 * m1 + m2 * m2)
        - gamma * gamma * (dw1 * dw1 + dw2 * dw2 + dw3 * dw3 + dw4 * dw4)
    )
    # projection terms thtilde^T (thhat_dot / G - tau)
    t4a = a1 * a3 - a3 * a3
    t4b = a2 * a2
    rhs += (th[7] - p[5]) * (thd[7] / gains[9] - d[2])
    rhs += (th[8] - p[6]) * (thd[8] / gains[9] - d[3])
    rhs += (th[30] - t4a) * (thd[30] / gains[11] - d[21])
    rhs += (th[31] - t4b) * (thd[31] / gains[11] - d[22])
    rhs += (th[103] - t4a) * (thd[103] / gains[13] - d[34])
    rhs += (th[104] - t4b) * (thd[104] / gains[13] - d[35])
    return rhs


def elastic_storage_parts(
    x: ArrayLike, ref: ArrayLike, thhat: ArrayLike, gains: ArrayLike, const: ArrayLike, p_true: ArrayLike
) -> tuple[float, float]:
    """(V_state, V_est): V of (I2) split into its state part and sum 1/2 |thtilde_i|^2 / G_i."""
    p = np.asarray(p_true, dtype=float)
    u = np.zeros(2)
    thd = np.zeros(N_ESTIMATES)
    x = np.asarray(x, float)
    th = np.asarray(thhat, float)
    g = np.asarray(gains, float)
    d = elastic_law_eval(x, np.asarray(ref, float), th, g, np.asarray(const, float), u, thd)
    return _storage_parts_d(x, th, g, p, true_estimate_vector(p), d)


def elastic_storage(
    x: ArrayLike, ref: ArrayLike, thhat: ArrayLike, gains: ArrayLike, const: ArrayLike, p_true: ArrayLike
) -> float:
    """V of (I2): V2 + 1/2 c3 Delta |eta1|^2 + 1/2 c4 Delta eta2^T B2 eta2 + sum 1/2|thtilde_i|^2/G_i.

    Delta, B1, B2 use the true plant p_true; thtilde = thhat - true_estimate_vector(p_true).
    """
    vs, ve = elastic_storage_parts(x, ref, thhat, gains, const, p_true)
    return vs + ve


def elastic_identity_rhs(
    x: ArrayLike,
    ref: ArrayLike,
    thhat: ArrayLike,
    w: ArrayLike,
    gains: ArrayLike,
    const: ArrayLike,
    p_true: ArrayLike,
) -> float:
    """Right-hand side of (I2) at one point (the slack terms, <= 0):

    -mu1|e1|^2 - alpha3|r|^2 - alpha4|eta1|^2 - alpha5|eta2|^2 - gamma^2|w - w*|^2
    + thtilde2^T(thhat2_dot/G2 - tau2) + thtilde4^T(thhat4_dot/G4 - tau4)
    + thtilde6^T(thhat6_dot/G6 - tau6).
    """
    p = np.asarray(p_true, dtype=float)
    u = np.zeros(2)
    thd = np.zeros(N_ESTIMATES)
    x = np.asarray(x, float)
    th = np.asarray(thhat, float)
    g = np.asarray(gains, float)
    c = np.asarray(const, float)
    d = elastic_law_eval(x, np.asarray(ref, float), th, g, c, u, thd)
    return _i2_rhs_d(x, th, thd, np.asarray(w, float), g, c, p, d)


def estimate_rate_part(thhat: ArrayLike, thdot: ArrayLike, gains: ArrayLike, p_true: ArrayLike) -> float:
    """d/dt of sum 1/2|thtilde_i|^2/G_i along the estimate rates, exactly (§5)."""
    thtrue = true_estimate_vector(p_true)
    G = np.array([_block_gain(i, np.asarray(gains, float)) for i in range(N_ESTIMATES)])
    return float(np.sum((np.asarray(thhat) - thtrue) * np.asarray(thdot) / G))


# the kernels above index the diagnostic tuple by position: keep them in sync
assert (
    DIAG_INDEX['tau2_1'],
    DIAG_INDEX['M_1_1'],
    DIAG_INDEX['eta1_1'],
    DIAG_INDEX['tau4_1'],
    DIAG_INDEX['L_1_1'],
    DIAG_INDEX['eta2_1'],
    DIAG_INDEX['tau6_1'],
    DIAG_INDEX['r_1'],
    DIAG_INDEX['e1_1'],
    DIAG_INDEX['e2_1'],
) == (2, 12, 16, 21, 25, 29, 34, 36, 38, 40)
