"""The rigid law kernels (numba, no allocation): the one Theorem 1 kernel ``theorem1_core`` (paper
eq. 10, n joints, given the regressor Y), the two-link closed-form wrapper, the PD baselines, the
storage function of Theorem 1 and the dispatch by law id that the compiled loops call.

Every kernel has the signature ``kernel(x, ref, thhat, gains, const, u_out, thdot_out)``
(docs/architecture.md); rigid gains vector: ``(gamma, beta1, alpha2, alpha3, Gamma_1..Gamma_5)``.
"""

from __future__ import annotations

import numpy as np

from .._types import FloatArray
from ..model.dynamics import gravity, inertia, regressor_into
from .elastic_law import elastic_adaptive_hinf_kernel, elastic_post_step
from ..jit import kernel


# -------------------------------------------------------------------------------------- kernels


@kernel
def _sliding(
    x: FloatArray,
    ref: FloatArray,
    alpha2: float,
    e1: FloatArray,
    e2: FloatArray,
    r: FloatArray,
    s: FloatArray,
    sd: FloatArray,
) -> None:
    """e1, e2, r = e2 + alpha2 e1, s = qd' - alpha2 e1, sdot = qd'' - alpha2 e2 (§1.1)."""
    for j in range(2):
        e1[j] = x[j] - ref[0, j]
        e2[j] = x[2 + j] - ref[1, j]
        r[j] = e2[j] + alpha2 * e1[j]
        s[j] = ref[1, j] - alpha2 * e1[j]
        sd[j] = ref[2, j] - alpha2 * e2[j]


@kernel
def theorem1_core(
    e1: FloatArray,
    e2: FloatArray,
    r: FloatArray,
    y: FloatArray,
    th: FloatArray,
    gamma: float,
    beta1: float,
    alpha2: float,
    alpha3: FloatArray,
    adapt: FloatArray,
    mode: int,
    u_out: FloatArray,
    thdot_out: FloatArray,
) -> None:
    """The Theorem 1 family on any number of joints n, given the regressor y = Y (n x p).

    mode 0: adaptive H-inf (10):  u = Y thhat - mu2 - alpha3 r,  thhat_dot = -Gamma Y^T r
    mode 1: Slotine-Li (§1.5):    u = Y thhat - alpha3 r,        same update
    mode 2: computed torque:      u = Y a0 - alpha3 r            (th = a0, known parameters)
    mode 3: computed torque + H-inf (paper eq. 15, §1.4): u = Y a0 - mu2 - alpha3 r
    with mu2 = r/(4 gamma^2) + (beta1 - alpha2) e1 + e2; alpha3 is per joint (§7.3),
    adapt = diag(Gamma). The one copy of the law: the closed-form two-link kernel and the
    URDF arms (urdf_model) both call it.
    """
    n = e1.size
    p = th.size
    k_w = 1.0 / (4.0 * gamma * gamma)
    for i in range(n):
        acc = 0.0
        for j in range(p):
            acc += y[i, j] * th[j]
        acc -= alpha3[i] * r[i]
        if mode == 0 or mode == 3:
            acc -= k_w * r[i] + (beta1 - alpha2) * e1[i] + e2[i]
        u_out[i] = acc
    if mode < 2:
        for j in range(p):
            acc = 0.0
            for i in range(n):
                acc += y[i, j] * r[i]
            thdot_out[j] = -adapt[j] * acc


@kernel
def rigid_kernel(
    x: FloatArray,
    ref: FloatArray,
    thhat: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    mode: int,
    u_out: FloatArray,
    thdot_out: FloatArray,
) -> None:
    """Theorem 1 family (:func:`theorem1_core`) on the closed-form two-link arm, x[0:4]."""
    alpha2 = gains[2]
    e1 = np.empty(2)
    e2 = np.empty(2)
    r = np.empty(2)
    s = np.empty(2)
    sd = np.empty(2)
    _sliding(x, ref, alpha2, e1, e2, r, s, sd)
    y = np.empty((2, 5))
    regressor_into(x[0:2], x[2:4], s, sd, y)
    th = thhat if mode < 2 else const
    a3 = np.empty(2)
    a3[0] = gains[3]
    a3[1] = gains[3]
    theorem1_core(e1, e2, r, y, th, gains[0], gains[1], alpha2, a3, gains[4:9], mode, u_out, thdot_out)


@kernel
def pd_kernel(x: FloatArray, ref: FloatArray, gains: FloatArray, u_out: FloatArray) -> None:
    """PD on the link errors (§1.5): u = -Kp e1 - Kd e2; gains = (kp1, kp2, kd1, kd2)."""
    for j in range(2):
        u_out[j] = -gains[j] * (x[j] - ref[0, j]) - gains[2 + j] * (x[2 + j] - ref[1, j])


@kernel
def motor_pd_kernel(
    x: FloatArray, ref: FloatArray, gains: FloatArray, const: FloatArray, u_out: FloatArray
) -> None:
    """Motor-side PD with gravity compensation for the elastic arm (Tomei-style baseline).

    qmd = qd + K0^{-1} g0(qd) is the motor position that holds the link at qd statically;
    u = g0(qd) + Kp (qmd - qm) + Kd (qd' - qm'). gains = (kp1, kp2, kd1, kd2),
    const = nominal (a1..a5, k1, k2).
    """
    g = gravity(ref[0], const[0:5])
    for j in range(2):
        qmd = ref[0, j] + g[j] / const[5 + j]
        u_out[j] = g[j] + gains[j] * (qmd - x[4 + j]) + gains[2 + j] * (ref[1, j] - x[6 + j])


@kernel
def rigid_storage(
    x: FloatArray,
    ref: FloatArray,
    thhat: FloatArray,
    gains: FloatArray,
    a_true: FloatArray,
    with_estimates: int,
) -> float:
    """V of §1.4: 1/2 beta1 |e1|^2 + 1/2 r^T B(q) r + 1/2 thtilde^T Gamma^{-1} thtilde."""
    beta1 = gains[1]
    alpha2 = gains[2]
    e1 = np.empty(2)
    e2 = np.empty(2)
    r = np.empty(2)
    s = np.empty(2)
    sd = np.empty(2)
    _sliding(x, ref, alpha2, e1, e2, r, s, sd)
    b = inertia(x[0:2], a_true)
    v = 0.5 * beta1 * (e1[0] ** 2 + e1[1] ** 2)
    v += 0.5 * (r[0] * (b[0, 0] * r[0] + b[0, 1] * r[1]) + r[1] * (b[1, 0] * r[0] + b[1, 1] * r[1]))
    if with_estimates:
        for j in range(5):
            d = thhat[j] - a_true[j]
            v += 0.5 * d * d / gains[4 + j]
    return v


# ----------------------------------------------------------------------------------- wrappers

LAWS = (
    'adaptive_hinf',
    'slotine_li',
    'computed_torque',
    'computed_torque_hinf',
    'pd',
    'motor_pd',
    'elastic_adaptive_hinf',
)
_RIGID_MODE = {'adaptive_hinf': 0, 'slotine_li': 1, 'computed_torque': 2, 'computed_torque_hinf': 3}
LAW_ID = {name: i for i, name in enumerate(LAWS)}


@kernel
def evaluate_law(
    law_id: int,
    x: FloatArray,
    ref: FloatArray,
    thhat: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    u_out: FloatArray,
    thdot_out: FloatArray,
) -> None:
    """Dispatch on the law id (numba: no first-class functions, so the cache stays valid)."""
    if law_id <= 3:
        rigid_kernel(x, ref, thhat, gains, const, law_id, u_out, thdot_out)
    elif law_id == 4:
        pd_kernel(x, ref, gains, u_out)
    elif law_id == 5:
        motor_pd_kernel(x, ref, gains, const, u_out)
    else:
        elastic_adaptive_hinf_kernel(x, ref, thhat, gains, const, u_out, thdot_out)


@kernel
def law_post_step(law_id: int, thhat: FloatArray, gains: FloatArray, const: FloatArray) -> None:
    """After each complete step of the estimates (Theorem 2: map thhat4, thhat6 onto D, §2.6)."""
    if law_id == 6:
        elastic_post_step(thhat, gains, const)
