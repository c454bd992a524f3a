"""Physically consistent inertial parameters and the log-det barrier geometry of §7.6.

A body's 10 standard parameters theta = (m, mx, my, mz, ixx, ixy, iyy, ixz, iyz, izz)
(Pinocchio's order, inertia about the joint frame's origin, §7.2) are those of a physical mass
distribution iff its 4x4 *pseudo-inertia*

    J(theta) = [[Sigma, h], [h^T, m]],   Sigma = 1/2 tr(I) 1 - I  (= int p p^T dm),  h = m c,

is positive definite (PC) (Wensing, Kim, Slotine, RA-L 2018). J is linear and one to one in theta
(10 numbers, the 10 entries of a symmetric 4x4), J(theta) = sum_k theta_k E_k.
psi(theta) = -log det J(theta) is a barrier of that set; its Bregman divergence is

    D(theta, thhat) = tr(Jhat^-1 J) - log det(Jhat^-1 J) - 4  >= 0                  (BD)

and its Hessian H(thhat)_kl = tr(Jhat^-1 E_k Jhat^-1 E_l). The consistent update (MD) of §7.6
solves (Gamma_b^-1 + kappa_b H(thhat_b)) thhat_b' = -(Y^T r)_b per body
(:func:`consistent_rate_inplace`, compiled: a 10x10 Cholesky solve per body), and its sampled
form (SG) halves a step that would shrink J by more than half (:func:`safeguard_step_inplace`).

The numpy functions work on arrays of bodies, theta of shape (nb, 10) and J of shape
(nb, 4, 4) (tests, the storage function, the gain rule); the kernels on flat vectors.
"""

from __future__ import annotations

import numpy as np

from .._types import ArrayLike, BoolArray, FloatArray, IntArray
from ..jit import kernel

N_BODY = 10


def pseudo_inertia(theta: ArrayLike) -> FloatArray:
    """J(theta) of (PC) for theta of shape (..., 10): shape (..., 4, 4)."""
    th = np.asarray(theta, dtype=float)
    m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = np.moveaxis(th, -1, 0)
    J = np.empty(th.shape[:-1] + (4, 4))
    J[..., 0, 0] = 0.5 * (iyy + izz - ixx)
    J[..., 1, 1] = 0.5 * (ixx + izz - iyy)
    J[..., 2, 2] = 0.5 * (ixx + iyy - izz)
    J[..., 0, 1] = J[..., 1, 0] = -ixy
    J[..., 0, 2] = J[..., 2, 0] = -ixz
    J[..., 1, 2] = J[..., 2, 1] = -iyz
    J[..., 0, 3] = J[..., 3, 0] = hx
    J[..., 1, 3] = J[..., 3, 1] = hy
    J[..., 2, 3] = J[..., 3, 2] = hz
    J[..., 3, 3] = m
    return J


def parameters_of(J: ArrayLike) -> FloatArray:
    """The inverse map E^-1: standard parameters (..., 10) of a symmetric J (..., 4, 4)
    (I = tr(Sigma) 1 - Sigma)."""
    J = np.asarray(J, dtype=float)
    s00, s11, s22 = J[..., 0, 0], J[..., 1, 1], J[..., 2, 2]
    return np.stack(
        [
            J[..., 3, 3],
            J[..., 0, 3],
            J[..., 1, 3],
            J[..., 2, 3],
            s11 + s22,
            -J[..., 0, 1],
            s00 + s22,
            -J[..., 0, 2],
            -J[..., 1, 2],
            s00 + s11,
        ],
        axis=-1,
    )


def bodies(theta: ArrayLike, n_bodies: int) -> FloatArray:
    """The (nb, 10) view of the body parameters of a parameter vector (armature entries after
    them are not included)."""
    return np.asarray(theta, dtype=float)[: N_BODY * n_bodies].reshape(n_bodies, N_BODY)


def min_eigenvalues(theta: ArrayLike) -> FloatArray:
    """Smallest eigenvalue of each body's pseudo-inertia, theta (nb, 10) -> (nb,)."""
    return np.asarray(np.linalg.eigvalsh(pseudo_inertia(theta))[..., 0], dtype=np.float64)


def consistent(theta: ArrayLike) -> BoolArray:
    """Per body: is J(theta) positive definite (a Cholesky factor exists)? (nb,) bools."""
    J = pseudo_inertia(theta)
    out = np.empty(J.shape[0], dtype=bool)
    for b in range(J.shape[0]):
        try:
            np.linalg.cholesky(J[b])
            out[b] = True
        except np.linalg.LinAlgError:
            out[b] = False
    return out


def log_det_potential(theta: ArrayLike) -> FloatArray:
    """psi(theta) = -log det J(theta) per body (+inf where J is not positive definite)."""
    sign, logdet = np.linalg.slogdet(pseudo_inertia(theta))
    return np.where(sign > 0, -logdet, np.inf)


def bregman(theta: ArrayLike, thhat: ArrayLike) -> FloatArray:
    """D(theta, thhat) of (BD) per body, as sum_i (x_i - log(1 + x_i)) over the eigenvalues x
    of Jhat^-1/2 (J - Jhat) Jhat^-1/2: J - Jhat = J(theta - thhat) is formed from the
    parameter difference, so the rounding is relative to the error, not to J (a divergence of
    1e-12 survives, and so does a difference quotient of D). +inf where J(theta) is
    singular; raises LinAlgError where J(thhat) is not positive definite."""
    th = np.asarray(theta, dtype=float)
    hat = np.asarray(thhat, dtype=float)
    Linv = np.linalg.inv(np.linalg.cholesky(pseudo_inertia(hat)))
    x = np.linalg.eigvalsh(Linv @ pseudo_inertia(th - hat) @ np.swapaxes(Linv, -1, -2))
    with np.errstate(divide='ignore', invalid='ignore'):
        d = np.where(x > -1.0, x - np.log1p(np.maximum(x, -1.0 + 1e-300)), np.inf)
    return np.sum(d, axis=-1)


def hessian(thhat: ArrayLike) -> FloatArray:
    """H(thhat)_kl = tr(Jhat^-1 E_k Jhat^-1 E_l), one 10x10 matrix per body (nb, 10, 10)
    (tests and the gain rule; the law never forms it)."""
    P = np.linalg.inv(pseudo_inertia(thhat))
    PE = np.einsum('bij,kjl->bkil', P, pseudo_inertia(np.eye(N_BODY)))  # P E_k
    return np.einsum('bkij,blji->bkl', PE, PE)  # tr(P E_k P E_l)


def consistent_rate(thhat: ArrayLike, g: ArrayLike, adapt: ArrayLike, kappa: ArrayLike) -> FloatArray:
    """The update (MD) per body, v_b = -(Gamma_b^-1 + kappa_b H(thhat_b))^-1 g_b, by
    numpy's solver (the reference of :func:`consistent_rate_inplace`). thhat, g, adapt of
    shape (nb, 10), kappa (nb,)."""
    A = np.asarray(kappa, dtype=float)[:, None, None] * hessian(thhat)
    A += np.eye(N_BODY) / np.asarray(adapt, dtype=float)[:, None, :]
    return -np.linalg.solve(A, np.asarray(g, dtype=float)[..., None])[..., 0]


# ------------------------------------------------------------- compiled per-step kernels (§7.6)


@kernel
def _fill_j(th: FloatArray, o: int, J: FloatArray) -> None:
    """J of (PC) from th[o:o + 10] into the 4x4 array J."""
    m, hx, hy, hz = th[o], th[o + 1], th[o + 2], th[o + 3]
    ixx, ixy, iyy, ixz, iyz, izz = th[o + 4], th[o + 5], th[o + 6], th[o + 7], th[o + 8], th[o + 9]
    J[0, 0] = 0.5 * (iyy + izz - ixx)
    J[1, 1] = 0.5 * (ixx + izz - iyy)
    J[2, 2] = 0.5 * (ixx + iyy - izz)
    J[0, 1] = J[1, 0] = -ixy
    J[0, 2] = J[2, 0] = -ixz
    J[1, 2] = J[2, 1] = -iyz
    J[0, 3] = J[3, 0] = hx
    J[1, 3] = J[3, 1] = hy
    J[2, 3] = J[3, 2] = hz
    J[3, 3] = m


@kernel
def _chol4(A: FloatArray, L: FloatArray) -> bool:
    """Cholesky factor of a symmetric 4x4 A into L (lower); False where A is not positive
    definite (a pivot <= 0 or not finite)."""
    for i in range(4):
        for j in range(i + 1):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
        for j in range(i + 1, 4):
            L[i, j] = 0.0
    return True


def _basis_entries() -> tuple[IntArray, FloatArray, IntArray]:
    """The nonzero entries (i, j, value) of each E_k, at most 3, as padded arrays."""
    E = pseudo_inertia(np.eye(N_BODY))
    idx = np.zeros((N_BODY, 3, 2), dtype=np.int64)
    val = np.zeros((N_BODY, 3))
    cnt = np.zeros(N_BODY, dtype=np.int64)
    for k in range(N_BODY):
        for i in range(4):
            for j in range(4):
                if E[k, i, j] != 0.0:
                    idx[k, cnt[k]] = (i, j)
                    val[k, cnt[k]] = E[k, i, j]
                    cnt[k] += 1
    return idx, val, cnt


_E_IDX, _E_VAL, _E_CNT = _basis_entries()


@kernel
def _inverse4(J: FloatArray, L: FloatArray, P: FloatArray) -> None:
    """P = J^-1 of a positive definite 4x4 J via its Cholesky factor L (computed here)."""
    _chol4(J, L)
    y = np.empty(4)
    for c in range(4):
        for i in range(4):
            acc = 1.0 if i == c else 0.0
            for k in range(i):
                acc -= L[i, k] * y[k]
            y[i] = acc / L[i, i]
        for i in range(3, -1, -1):
            acc = y[i]
            for k in range(i + 1, 4):
                acc -= L[k, i] * P[k, c]
            P[i, c] = acc / L[i, i]


@kernel
def _hessian_into(J: FloatArray, L: FloatArray, P: FloatArray, H: FloatArray) -> None:
    """H_kl = tr(P E_k P E_l) = sum over the nonzeros (i, j, a) of E_k and (m, n, b) of E_l
    of a b P[j, m] P[n, i], P = J^-1, of one body into the 10x10 array H (E_k has at most
    three nonzeros, so about 300 products per body). J must be positive definite."""
    _inverse4(J, L, P)
    for k in range(10):
        for l in range(k + 1):
            acc = 0.0
            for u in range(_E_CNT[k]):
                i = _E_IDX[k, u, 0]
                j = _E_IDX[k, u, 1]
                a = _E_VAL[k, u]
                for v in range(_E_CNT[l]):
                    acc += a * _E_VAL[l, v] * P[j, _E_IDX[l, v, 0]] * P[_E_IDX[l, v, 1], i]
            H[k, l] = acc
            H[l, k] = acc


@kernel
def consistent_rate_inplace(
    thhat: FloatArray, thdot: FloatArray, winv: FloatArray, kappa: FloatArray, n_bodies: int
) -> None:
    """thdot holds -(Y^T r) on the body entries (theorem1_core with unit gains there);
    replace it, body by body, by the solution v of (Gamma_b^-1 + kappa_b H(thhat_b)) v =
    -(Y^T r)_b, the update (MD) of §7.6 (a 10x10 Cholesky solve per body; winv = 1/Gamma
    per entry). Entries after the bodies (armature) are left as they are. A body whose J is not
    positive definite (an estimate handed in from outside the set) gets the Euclidean rate
    Gamma_b thdot_b, finite; post_step then floors it into the set."""
    J = np.empty((4, 4))
    L = np.empty((4, 4))
    P = np.empty((4, 4))
    H = np.empty((10, 10))
    C = np.empty((10, 10))
    y = np.empty(10)
    for b in range(n_bodies):
        o = 10 * b
        _fill_j(thhat, o, J)
        if not _chol4(J, L):
            for i in range(10):
                thdot[o + i] /= winv[o + i]
            continue
        _hessian_into(J, L, P, H)
        for i in range(10):
            for j in range(10):
                H[i, j] *= kappa[b]
            H[i, i] += winv[o + i]
        # Cholesky of the SPD 10x10 system matrix, then two triangular solves
        for i in range(10):
            for j in range(i + 1):
                acc = H[i, j]
                for k in range(j):
                    acc -= C[i, k] * C[j, k]
                if i == j:
                    C[i, i] = np.sqrt(acc)
                else:
                    C[i, j] = acc / C[j, j]
        for i in range(10):
            acc = thdot[o + i]
            for k in range(i):
                acc -= C[i, k] * y[k]
            y[i] = acc / C[i, i]
        for i in range(9, -1, -1):
            acc = y[i]
            for k in range(i + 1, 10):
                acc -= C[k, i] * thdot[o + k]
            thdot[o + i] = acc / C[i, i]


@kernel
def safeguard_step_inplace(
    th_old: FloatArray, th_new: FloatArray, n_bodies: int, max_halvings: int, halvings: IntArray
) -> None:
    """The sampled update (SG) of §7.6: the Euler step th_old -> th_new of each body, halved until
    J(th_new) - J(th_old)/2 is positive definite (one period may shrink J by at most half in
    any direction); halvings[b] = how often (-1: none worked, the body keeps th_old)."""
    Jo = np.empty((4, 4))
    Je = np.empty((4, 4))
    M = np.empty((4, 4))
    L = np.empty((4, 4))
    for b in range(n_bodies):
        o = 10 * b
        _fill_j(th_old, o, Jo)
        _fill_j(th_new, o, Je)
        scale = 1.0
        done = False
        for h in range(max_halvings + 1):
            for i in range(4):
                for j in range(4):
                    M[i, j] = 0.5 * Jo[i, j] + scale * (Je[i, j] - Jo[i, j])
            if _chol4(M, L):
                halvings[b] = h
                if h:
                    for k in range(10):
                        th_new[o + k] = th_old[o + k] + scale * (th_new[o + k] - th_old[o + k])
                done = True
                break
            scale *= 0.5
        if not done:
            halvings[b] = -1
            for k in range(10):
                th_new[o + k] = th_old[o + k]


@kernel
def is_euler_step(th_old: FloatArray, rate: FloatArray, th_new: FloatArray) -> bool:
    """Is th_new = th_old + h rate for some h >= 0, up to the rounding of that step?"""
    rr = 0.0
    dr = 0.0
    dmax = 0.0
    tmax = 0.0
    for i in range(th_old.size):
        d = th_new[i] - th_old[i]
        rr += rate[i] * rate[i]
        dr += d * rate[i]
        dmax = max(dmax, abs(d))
        tmax = max(tmax, abs(th_old[i]))
    if rr == 0.0:
        return dmax == 0.0
    h = dr / rr
    if h < 0.0:
        return False
    tol = 1e-9 * dmax + 1e-14 * tmax
    for i in range(th_old.size):
        if abs(th_new[i] - th_old[i] - h * rate[i]) > tol:
            return False
    return True


@kernel
def all_consistent(th: FloatArray, n_bodies: int) -> bool:
    """Is every body of the flat vector th physically consistent, (PC)? (compiled: the step's
    check)."""
    J = np.empty((4, 4))
    L = np.empty((4, 4))
    for b in range(n_bodies):
        _fill_j(th, 10 * b, J)
        if not _chol4(J, L):
            return False
    return True
