"""Storage functions V along sampled trajectories, for the dissipation residual of §5.

V is evaluated with the *true* plant parameters (only an analysis knows them):
Theorem 1 (§1.4) V = 1/2 beta1 |e1|^2 + 1/2 r^T B(q) r + 1/2 thtilde^T Gamma^{-1} thtilde;
Theorem 2 (I2) uses the storage function of ``elastic_law``.
"""
import numpy as np

from .jit import kernel
from .laws import rigid_storage


@kernel
def _rigid_series(x, ref, thhat, gains, a_true, with_est, out):
    for k in range(x.shape[0]):
        out[k] = rigid_storage(x[k], ref[k], thhat[k], gains, a_true, with_est)


def storage_series(law, x, ref, thhat, p_true):
    """V(t_k) for every sample, or None when the law has no storage function (PD laws).

    ``p_true`` is the plant vector (rigid a, or elastic (a, k, J)). For the rigid laws
    the estimate error is taken against a = p_true[:5] (Slotine-Li and the computed-torque
    laws are scored with the same V, at the configured gamma, as the paper's comparison).
    """
    x = np.ascontiguousarray(x, dtype=float)
    n = x.shape[0]
    out = np.empty(n)
    if law.name in ('adaptive_hinf', 'slotine_li', 'computed_torque', 'computed_torque_hinf'):
        with_est = 1 if law.n_estimates else 0
        th = np.ascontiguousarray(thhat if with_est else np.zeros((n, 0)), dtype=float)
        _rigid_series(x, np.ascontiguousarray(ref, dtype=float), th, law.gains,
                      np.asarray(p_true[:5], dtype=float), with_est, out)
        return out
    if law.name == 'elastic_adaptive_hinf':
        from .elastic_law import elastic_storage
        for k in range(n):
            out[k] = elastic_storage(x[k], ref[k], thhat[k], law.gains, law.const, p_true)
        return out
    return None
