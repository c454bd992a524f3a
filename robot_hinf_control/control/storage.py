"""Storage functions V along sampled trajectories, and the slack of the dissipation identity (§5).

V is evaluated with the *true* plant parameters (only an analysis knows them):
Theorem 1 (§1.4) V = 1/2 beta1 |e1|^2 + 1/2 r^T B(q) r + 1/2 thtilde^T Gamma^{-1} thtilde;
Theorem 2 (I2) uses the storage function of ``elastic_law``.

The slack is minus the right-hand side of the exact identities (I1) / (I2),
Vdot + |z|^2 - gamma^2 |w|^2 = -(slack integrand); :func:`law_slack` is its one dispatch
kernel, integrated in the RK4 state by ``simulate(..., 'continuous', slack=True)`` so that
R(t) + S(t) = 0 up to integration error (§5).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np

from .._types import ArrayLike, FloatArray
from .elastic_generated import elastic_law_eval
from .elastic_law import N_ESTIMATES, _i2_rhs_d, _storage_parts_d, true_estimate_vector
from ..jit import kernel
from .kernels import _sliding, rigid_storage

if TYPE_CHECKING:
    from .laws import Law
    from .urdf_law import UrdfLaw


@kernel
def _rigid_series(
    x: FloatArray,
    ref: FloatArray,
    thhat: FloatArray,
    gains: FloatArray,
    a_true: FloatArray,
    with_est: int,
    out: FloatArray,
) -> None:
    for k in range(x.shape[0]):
        out[k] = rigid_storage(x[k], ref[k], thhat[k], gains, a_true, with_est)


@kernel
def _elastic_series(
    x: FloatArray,
    ref: FloatArray,
    thhat: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    p_true: FloatArray,
    thtrue: FloatArray,
    out: FloatArray,
) -> None:
    u = np.empty(2)
    thd = np.empty(N_ESTIMATES)
    for k in range(x.shape[0]):
        d = elastic_law_eval(x[k], ref[k], thhat[k], gains, const, u, thd)
        vs, ve = _storage_parts_d(x[k], thhat[k], gains, p_true, thtrue, d)
        out[k] = vs + ve


def storage_series(
    law: Law, x: ArrayLike, ref: FloatArray, thhat: FloatArray, p_true: FloatArray
) -> FloatArray | None:
    """V(t_k) for every sample, or None when the law has no storage function (PD laws).

    ``p_true`` is the plant vector (rigid a, or elastic (a, k, J)). For the rigid laws
    the estimate error is taken against a = p_true[:5] (Slotine-Li and the computed-torque
    laws are scored with the same V, at the configured gamma, as the paper's comparison).
    """
    x = np.ascontiguousarray(x, dtype=float)
    if getattr(law, 'urdf', False):
        # p_true: the true standard parameters in law.model_labels order (§7.2)
        return cast('UrdfLaw', law).storage_series(x, ref, thhat, p_true) if law.has_storage else None
    n = x.shape[0]
    out = np.empty(n)
    ref = np.ascontiguousarray(ref, dtype=float)
    if law.name in ('adaptive_hinf', 'slotine_li', 'computed_torque', 'computed_torque_hinf'):
        with_est = 1 if law.n_estimates else 0
        th = np.ascontiguousarray(thhat if with_est else np.zeros((n, 0)), dtype=float)
        _rigid_series(x, ref, th, law.gains, np.asarray(p_true[:5], dtype=float), with_est, out)
        return out
    if law.name == 'elastic_adaptive_hinf':
        p = np.asarray(p_true, dtype=float)
        _elastic_series(
            x,
            ref,
            np.ascontiguousarray(thhat, dtype=float),
            law.gains,
            law.const,
            p,
            true_estimate_vector(p),
            out,
        )
        return out
    return None


# ------------------------------------------------------------------------------ slack (§5)


@kernel
def rigid_slack(x: FloatArray, ref: FloatArray, w: FloatArray, gains: FloatArray) -> float:
    """-(right-hand side of (I1)) = mu1 |e1|^2 + alpha3 |r|^2 + gamma^2 |w - w*|^2,
    w* = -r/(2 gamma^2), mu1 = alpha2 beta1 - alpha2^2 - 1 (Theorem 1, §1.4)."""
    gamma = gains[0]
    beta1 = gains[1]
    alpha2 = gains[2]
    alpha3 = gains[3]
    mu1 = alpha2 * beta1 - alpha2 * alpha2 - 1.0
    e1 = np.empty(2)
    e2 = np.empty(2)
    r = np.empty(2)
    s = np.empty(2)
    sd = np.empty(2)
    _sliding(x, ref, alpha2, e1, e2, r, s, sd)
    g2 = gamma * gamma
    acc = 0.0
    for j in range(2):
        dw = w[j] + r[j] / (2.0 * g2)
        acc += mu1 * e1[j] * e1[j] + alpha3 * r[j] * r[j] + g2 * dw * dw
    return acc


@kernel
def law_slack(
    law_id: int,
    x: FloatArray,
    ref: FloatArray,
    thhat: FloatArray,
    thdot: FloatArray,
    w: FloatArray,
    gains: FloatArray,
    const: FloatArray,
    p_true: FloatArray,
    thtrue: FloatArray,
) -> float:
    """Slack integrand of the law ``law_id`` (kernels.LAW_ID) at one point, >= 0.

    Theorem 1 (adaptive_hinf 0, computed_torque_hinf 3): :func:`rigid_slack`; Theorem 2
    (elastic_adaptive_hinf 6): minus (I2) incl. the projection terms (the law is evaluated
    once more here for its intermediates: verification only); laws without an identity: 0.
    ``thdot`` are the estimate rates of this stage, ``p_true`` the plant vector and
    ``thtrue`` the true estimate vector (used by no slack term at present).
    """
    if law_id == 0 or law_id == 3:
        return rigid_slack(x, ref, w, gains)
    if law_id == 6:
        u = np.empty(2)
        thd = np.empty(thhat.size)
        d = elastic_law_eval(x, ref, thhat, gains, const, u, thd)
        return -_i2_rhs_d(x, thhat, thdot, w, gains, const, p_true, d)
    return 0.0
