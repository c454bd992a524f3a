"""Theorem 1 and the rigid baselines on a URDF arm of n joints (control-law.md §7): the regressor
from :class:`..model.urdf_model.UrdfModel`, the estimates the standard inertial parameters of
the controller's URDF, optionally adapted in the consistent geometry of §7.6.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._types import ArrayLike, FloatArray, IntArray, Params
from .conditions import GainError, check_pd_gains, check_sliding_gains, linear_pd_gains
from ..model.limits import urdf_effort_limits
from ..motion.profiles import make_trajectory
from .kernels import _RIGID_MODE, theorem1_core
from .laws import Law

if TYPE_CHECKING:
    from ..model.urdf_model import UrdfModel


# ------------------------------------------------------------------------- any arm (URDF, §7)

_URDF_LAWS = ('adaptive_hinf', 'slotine_li', 'computed_torque', 'computed_torque_hinf', 'pd')


class UrdfLaw(Law):
    """Theorem 1 and the rigid baselines on a URDF arm of n joints (control-law.md §7).

    A :class:`.laws.Law` like the closed-form ones (evaluate, post_step, with_changes, labels,
    thhat0, ...), the same gain conditions (§1.3, per joint for alpha3_per_joint) and the same kernel
    (:func:`theorem1_core`); the regressor comes from :class:`urdf_model.UrdfModel`. The
    estimates are the standard inertial parameters of the controller's URDF (its nominal
    model), labelled ``<link>.<kind>`` in the model's joint order, starting at
    ``initial_estimate_scale`` x the URDF's values.
    """

    urdf = True
    law_id = -1
    geometry, robust = 'euclidean', 'none'
    halvings = 0  # safeguarded (halved) body steps so far, §7.6
    # set by _configure_adaptation (adaptive laws)
    _kappa: FloatArray | None = None
    _ball: tuple[FloatArray, float] | None = None
    _memo: tuple[FloatArray, FloatArray] | None = None
    _halvings: IntArray

    def __init__(self, params: Params | None, model: UrdfModel | None = None):
        p = self._resolve(params)
        self.model = 'urdf'
        if self.name not in _URDF_LAWS:
            raise GainError(
                f"law {self.name} needs model elastic_2link: Theorem 2 is written for the "
                "two-link elastic arm (its regressors are generated for it, §2.4; what n joints "
                "would need: docs/control-law.md §7.5); "
                f"model urdf runs {', '.join(_URDF_LAWS)}"
            )
        from ..model.urdf_model import load_model

        try:
            self.robot = model if model is not None else load_model(p)
        except ValueError as exc:
            raise GainError(str(exc)) from None
        rb = self.robot
        n = self.n = rb.n
        self.joint_names = rb.joint_names
        self.state_joint_names = rb.joint_names
        self.model_labels = rb.labels
        self.nominal_theta = rb.theta.copy()
        self.trajectory = make_trajectory(p.trajectory, n)
        self.effort_limit = urdf_effort_limits(p.effort_limit, rb.effort_limit)
        self.mode = _RIGID_MODE.get(self.name, -1)
        if self.name == 'pd':
            self._configure_pd()
        else:
            self._configure_theorem1()

    def _alpha3(self) -> FloatArray:
        p = self.params
        if p.alpha3_per_joint:
            a3 = np.asarray(p.alpha3_per_joint, dtype=float)
            if a3.size != self.n:
                raise GainError(f'alpha3_per_joint needs {self.n} values (one per joint), got {a3.size}')
            if not np.all(a3 > 0):
                raise GainError(f'condition alpha3 > 0 violated: alpha3_per_joint = {a3.tolist()}')
            return a3
        return np.full(self.n, float(p.alpha3))

    def _adaptation_gain(self) -> FloatArray:
        g = np.asarray(self.params.adaptation_gain, dtype=float).reshape(-1)
        npar = self.nominal_theta.size
        nbody = len(self.robot.bodies)
        per_estimate = g.size == npar and not (npar == 10 and g.size == 10)
        if g.size == 1:
            g = np.repeat(g, npar)
        elif g.size == 10 and npar != 10:
            g = np.concatenate([np.tile(g, nbody), np.repeat(g[-1:], npar - 10 * nbody)])
        if g.size == npar and self.robot.friction and not per_estimate:
            # the friction entries (the last 2 n, §7.8) take their own gains
            fg = np.asarray(self.params.friction_adaptation_gain, dtype=float).reshape(-1)
            if fg.size not in (1, 2):
                raise GainError(
                    f'friction_adaptation_gain needs 1 or 2 values (viscous, Coulomb), got {fg.size}'
                )
            g = g.copy()
            g[npar - 2 * self.n :] = np.repeat(np.resize(fg, 2), self.n)
        if g.size != npar:
            raise GainError(
                f'adaptation_gain needs 1, 10 (one per kind) or {npar} values (one per '
                f'estimate) on this model, got {g.size}'
            )
        if not np.all(g > 0.0):
            raise GainError(
                f'condition Gamma > 0 violated: adaptation_gain has {int(np.sum(g <= 0))} entries <= 0'
            )
        return g

    def _configure_theorem1(self) -> None:
        p = self.params
        adaptive = self.mode < 2
        check_sliding_gains(p.gamma, p.beta1, p.alpha2, p.alpha3)
        self.alpha3 = self._alpha3()
        self.adapt = self._adaptation_gain() if adaptive else np.zeros(0)
        self.beta1, self.alpha2 = float(p.beta1), float(p.alpha2)
        self.gains = np.concatenate([[p.gamma, p.beta1, p.alpha2], self.alpha3, self.adapt])
        self.const = self.nominal_theta.copy()
        if adaptive:
            self.labels = self.model_labels
            self.thhat0 = self._initial(self.nominal_theta, ' on this model')
        else:
            self.labels, self.thhat0 = (), np.zeros(0)
        self._configure_adaptation(adaptive)

    def _configure_adaptation(self, adaptive: bool) -> None:
        """adaptation_geometry (§7.6) and adaptation_robust (§7.7) of the adaptive laws.

        consistent: theorem1_core runs with unit gains on the body entries, so that it returns
        -(Y^T r) there, and evaluate solves (Gamma_b^-1 + kappa_b H_b(thhat_b)) thhat_b' =
        -(Y^T r)_b per body (MD). The barrier weight kappa_b = adaptation_barrier / g_b with
        g_b the largest gain such that g_b H_b(thhat0_b)^-1 <= Gamma_b, so that at thhat0
        the barrier's metric is adaptation_barrier x Gamma_b^-1 or more in every direction;
        the update is never faster than -Gamma Y^T r anywhere. Armature and friction entries
        stay Euclidean."""
        from . import geometry as G

        p = self.params
        self._geo = G
        self._core_adapt = self.adapt
        self._kappa = None
        self._memo = None
        self._ball = None
        self.geometry = p.adaptation_geometry if adaptive else 'euclidean'
        self.robust = p.adaptation_robust if adaptive else 'none'
        nb = self._nb = len(self.robot.bodies)
        if self.geometry == 'consistent':
            th0 = G.bodies(self.thhat0, nb)
            ok = G.consistent(th0)
            if not ok.all():
                lam = G.min_eigenvalues(th0)
                bad = [f'{self.robot.bodies[b]} ({lam[b]:.3g})' for b in np.flatnonzero(~ok)]
                raise GainError(
                    'adaptation_geometry consistent needs physically consistent '
                    'initial estimates (every pseudo-inertia positive definite, '
                    'control-law.md §7.6); smallest eigenvalue <= 0 for ' + ', '.join(bad)
                )
            gam = np.sqrt(G.bodies(self.adapt, nb))
            sym = gam[:, :, None] * G.hessian(th0) * gam[:, None, :]
            self._kappa = float(p.adaptation_barrier) / np.linalg.eigvalsh(sym)[:, 0]
            self._winv = 1.0 / self.adapt
            self._core_adapt = self.adapt.copy()
            self._core_adapt[: G.N_BODY * nb] = 1.0
            self._halvings = np.zeros(nb, dtype=np.int64)
            # floor of the fallback retraction (a vector that is no step of the last evaluate)
            self._floor = 1e-6 * np.linalg.eigvalsh(G.pseudo_inertia(th0))[:, -1]
        if self.robust == 'projection':
            c = self.nominal_theta
            rho2 = float(p.adaptation_bound) ** 2 * float(np.sum(c * c / self.adapt))
            if not rho2 > 0:
                raise GainError(
                    'adaptation_robust projection needs a ball of positive radius '
                    '(nominal parameters all zero)'
                )
            self._ball = (c.copy(), rho2)

    def _configure_pd(self) -> None:
        from ..motion.profiles import per_joint

        p = self.params
        a3 = self._alpha3()
        kp0, kd0 = linear_pd_gains(p.gamma, p.beta1, p.alpha2, a3)
        try:
            kp = np.asarray(per_joint(p.kp, self.n, 'kp') if p.kp else kp0, dtype=float)
            kd = np.asarray(per_joint(p.kd, self.n, 'kd') if p.kd else kd0, dtype=float)
        except ValueError as exc:
            raise GainError(str(exc)) from None
        check_pd_gains(kp, kd)
        self.kp, self.kd = kp, kd
        self.gains = np.concatenate([kp, kd])
        self.const = self.nominal_theta.copy()
        self.labels, self.thhat0 = (), np.zeros(0)

    @property
    def has_storage(self) -> bool:
        return self.name != 'pd'

    def sliding(
        self, x: FloatArray, ref: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """e1, e2, r, s, sdot of §1.1 on n joints."""
        n = self.n
        a2 = self.params.alpha2
        e1 = x[:n] - ref[0]
        e2 = x[n : 2 * n] - ref[1]
        return e1, e2, e2 + a2 * e1, ref[1] - a2 * e1, ref[2] - a2 * e2

    def evaluate(self, x: ArrayLike, ref: FloatArray, thhat: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """One law evaluation: returns (u, thhat_dot); nothing is stored but, with the
        consistent geometry, this (thhat, rate) for post_step to recognise its Euler step."""
        x = np.asarray(x, dtype=float)
        n = self.n
        u = np.empty(n)
        thdot = np.zeros(self.n_estimates)
        if self.name == 'pd':
            u[:] = -self.kp * (x[:n] - ref[0]) - self.kd * (x[n : 2 * n] - ref[1])
            return u, thdot
        e1, e2, r, s, sd = self.sliding(x, ref)
        y = self.robot.regressor(x[:n], x[n : 2 * n], s, sd)
        th = np.asarray(thhat, dtype=float) if self.mode < 2 else self.const
        theorem1_core(
            e1,
            e2,
            r,
            y,
            th,
            self.gamma,
            self.beta1,
            self.alpha2,
            self.alpha3,
            self._core_adapt,
            self.mode,
            u,
            thdot,
        )
        if self.mode < 2:
            if self._kappa is not None:
                self._geo.consistent_rate_inplace(th, thdot, self._winv, self._kappa, self._nb)
            if self._ball is not None:
                self._project_rate(th, thdot)
            if self._kappa is not None:
                # post_step safeguards the Euler step along this rate
                self._memo = (th.copy(), thdot.copy())
        return u, thdot

    def _metric_inverse(self, th: FloatArray, v: FloatArray) -> FloatArray:
        """M^-1 v for the metric M of the update (Gamma^-1, or Gamma_b^-1 + kappa_b H_b per
        body, (MD))."""
        out = self.adapt * v
        if self._kappa is not None:
            out[: 10 * self._nb] = v[: 10 * self._nb]
            self._geo.consistent_rate_inplace(th, out, self._winv, self._kappa, self._nb)
        return out

    def _project_rate(self, th: FloatArray, thdot: FloatArray) -> None:
        """§7.7, (PR): on or outside the ball, remove the outward component of the rate in the
        update's own metric M: thdot - M^-1 n (n^T thdot) / (n^T M^-1 n), n = Gamma^-1 (thhat - c)."""
        assert self._ball is not None  # evaluate calls it only then
        c, rho2 = self._ball
        eps = th - c
        n = eps / self.adapt
        if float(eps @ n) < rho2 * (1.0 - 1e-9):  # (the retraction lands on it up to rounding)
            return
        out = float(n @ thdot)
        if out <= 0.0:
            return
        mn = self._metric_inverse(th, n)
        thdot -= mn * (out / float(n @ mn))

    def post_step(self, thhat: FloatArray) -> None:
        """After the Euler step of the estimates, in place: consistent geometry -> the step
        halved per body until J(thhat_new) >= J(thhat_old)/2 (§7.6; ``halvings`` counts the
        halved steps, none in a well-tuned run); projection -> the radial retraction onto the
        ball (§7.7)."""
        if self._kappa is not None:
            memo = self._memo
            if (
                memo is not None
                and memo[0].shape == np.shape(thhat)
                and self._geo.is_euler_step(memo[0], memo[1], thhat)
                and self._geo.all_consistent(memo[0], self._nb)
            ):
                self._geo.safeguard_step_inplace(memo[0], thhat, self._nb, 60, self._halvings)
                self.halvings += int(np.count_nonzero(self._halvings))
            else:
                self._clip_to_set(thhat)
        if self._ball is not None:
            c, rho2 = self._ball
            eps = thhat - c
            q = float(eps @ (eps / self.adapt))
            if q > rho2:
                thhat[:] = c + eps * np.sqrt(rho2 / q)

    def _clip_to_set(self, thhat: FloatArray) -> None:
        """A vector that is no step of the last evaluate (a reset, a foreign vector): every
        body's pseudo-inertia with its eigenvalues floored at 1e-6 of its largest at thhat0."""
        G = self._geo
        nb = self._nb
        th = G.bodies(thhat, nb)
        ok = G.consistent(th)
        for b in np.flatnonzero(~ok):
            lam, vec = np.linalg.eigh(G.pseudo_inertia(th[b]))
            J = (vec * np.maximum(lam, self._floor[b])) @ vec.T
            thhat[10 * b : 10 * b + 10] = G.parameters_of(J)

    def with_changes(self, changes: Params) -> UrdfLaw:
        merged = self._changed(changes)
        structural = {
            k
            for k in changes
            if k in ('robot_description', 'urdf_path', 'joints', 'locked_positions', 'gravity')
        }
        new = UrdfLaw(merged, None if structural else self.robot)
        if getattr(new, '_kappa', None) is not None and self._memo is not None and not structural:
            new._memo = self._memo  # the pending step was taken along the old law's rate
        return new

    def storage_series(
        self, x: ArrayLike, ref: FloatArray, thhat: FloatArray, theta_true: ArrayLike
    ) -> FloatArray:
        """V of §1.4 per sample with the true standard parameters ``theta_true`` (in
        ``model_labels`` order): r^T B r = r^T (R(q, 0, r) - R(q, 0, 0)) theta_true, so the
        true B needs no second model."""
        x = np.asarray(x, dtype=float)
        n = self.n
        out = np.empty(x.shape[0])
        tt = np.asarray(theta_true, dtype=float)
        est = self.n_estimates > 0
        for k in range(x.shape[0]):
            e1, e2, r, s, sd = self.sliding(x[k], ref[k])
            q = x[k, :n]
            br = self.robot.inertia_regressor(q, r) @ tt
            v = 0.5 * self.beta1 * (e1 @ e1) + 0.5 * (r @ br)
            if est and self._kappa is None:
                d = thhat[k] - tt
                v += 0.5 * np.sum(d * d / self.adapt)
            out[k] = v
        if est and self._kappa is not None:
            out += self.estimate_storage(np.asarray(thhat, dtype=float), tt)
        return out

    def estimate_storage(self, thhat: FloatArray, theta_true: FloatArray) -> FloatArray:
        """The estimate part of V per sample (thhat of shape (N, p)): consistent geometry
        1/2 thtilde^T Gamma^-1 thtilde + sum_b kappa_b D(theta_b, thhat_b) (BV); euclidean
        1/2 thtilde^T Gamma^-1 thtilde. +inf where an estimate is not
        consistent or a true body is singular (the storage is not defined there)."""
        thhat = np.atleast_2d(thhat)
        d = thhat - theta_true
        if self._kappa is None:
            return 0.5 * np.sum(d * d / self.adapt, axis=1)
        G = self._geo
        nb = self._nb
        nbe = G.N_BODY * nb
        tb = G.bodies(theta_true, nb)
        hb = thhat[:, :nbe].reshape(-1, nb, G.N_BODY)
        try:
            D = G.bregman(tb[None], hb)
        except np.linalg.LinAlgError:
            D = np.full((thhat.shape[0], nb), np.inf)
            for k in range(thhat.shape[0]):
                if G.consistent(hb[k]).all():
                    D[k] = G.bregman(tb, hb[k])
        return 0.5 * np.sum(d * d / self.adapt, axis=1) + np.sum(D * self._kappa, axis=1)
