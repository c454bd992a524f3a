"""Theorem 1 (adaptive nonlinear H-infinity, paper eq. 10) and the rigid baselines.

Every law is a numba kernel ``kernel(x, ref, thhat, gains, const, u_out, thdot_out)``
(docs/architecture.md) wrapped by :class:`Law`, which owns the gains, checks their
conditions (§1.3) and packs them. ``make_law(params)`` builds one from the controller's
ROS parameters (:mod:`robot_hinf_control.params`), so the controller node, the offline
simulator and the bag analysis all build the very same object.

Rigid gains vector: ``(gamma, beta1, alpha2, alpha3, Gamma_1..Gamma_5)``.
"""

import numpy as np

from .. import params as P
from ..model.arm import JOINTS, RIGID_LABELS, ArmParameters
from .conditions import GainError, alpha2_interval, check_sliding_gains  # noqa: F401 (re-exported)
from ..model.dynamics import gravity, inertia, regressor_into
from .elastic_law import elastic_adaptive_hinf_kernel, elastic_post_step
from ..jit import kernel
from ..model.limits import effort_limits, urdf_effort_limits
from ..motion.profiles import make_trajectory


# -------------------------------------------------------------------------------------- kernels

@kernel
def _sliding(x, ref, alpha2, e1, e2, r, s, sd):
    """e1, e2, r = e2 + alpha2 e1, s = qd' - alpha2 e1, sdot = qd'' - alpha2 e2 (§1.1)."""
    for j in range(2):
        e1[j] = x[j] - ref[0, j]
        e2[j] = x[2 + j] - ref[1, j]
        r[j] = e2[j] + alpha2 * e1[j]
        s[j] = ref[1, j] - alpha2 * e1[j]
        sd[j] = ref[2, j] - alpha2 * e2[j]


@kernel
def theorem1_core(e1, e2, r, y, th, gamma, beta1, alpha2, alpha3, adapt, mode, u_out, thdot_out):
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
def rigid_kernel(x, ref, thhat, gains, const, mode, u_out, thdot_out):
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
    theorem1_core(e1, e2, r, y, th, gains[0], gains[1], alpha2, a3, gains[4:9], mode,
                  u_out, thdot_out)


@kernel
def pd_kernel(x, ref, gains, u_out):
    """PD on the link errors (§1.5): u = -Kp e1 - Kd e2; gains = (kp1, kp2, kd1, kd2)."""
    for j in range(2):
        u_out[j] = -gains[j] * (x[j] - ref[0, j]) - gains[2 + j] * (x[2 + j] - ref[1, j])


@kernel
def motor_pd_kernel(x, ref, gains, const, u_out):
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
def rigid_storage(x, ref, thhat, gains, a_true, with_estimates):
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

LAWS = ('adaptive_hinf', 'slotine_li', 'computed_torque', 'computed_torque_hinf', 'pd',
        'motor_pd', 'elastic_adaptive_hinf')
_RIGID_MODE = {'adaptive_hinf': 0, 'slotine_li': 1, 'computed_torque': 2, 'computed_torque_hinf': 3}
LAW_ID = {name: i for i, name in enumerate(LAWS)}


def check_theorem1_gains(gamma, beta1, alpha2, alpha3, adaptation_gain=None):
    """Raise GainError naming the first violated condition of §1.3 (and Gamma > 0); returns mu1."""
    mu1 = check_sliding_gains(gamma, beta1, alpha2, alpha3)
    if adaptation_gain is not None:
        g = np.asarray(adaptation_gain, dtype=float)
        if g.size not in (1, 5):
            raise GainError(f'adaptation_gain needs 1 or 5 values (Gamma = diag), got {g.size}')
        if not np.all(g > 0.0):
            raise GainError(f'condition Gamma > 0 violated: adaptation_gain = {g.tolist()}')
    return mu1


def linear_pd_gains(gamma, beta1, alpha2, alpha3):
    """The linear part of the H-inf law as PD gains (§1.5): Kd = 1/(4g^2) + alpha3 + 1,
    Kp = alpha2 (1/(4g^2) + alpha3) + beta1 - alpha2."""
    k_w = 1.0 / (4.0 * gamma ** 2)
    return alpha2 * (k_w + alpha3) + beta1 - alpha2, k_w + alpha3 + 1.0


# Motor PD: kp = the joint stiffness (1000 N m/rad) makes the series stiffness k kp/(k + kp)
# = 500 N m/rad, four times the gravity gradient at the origin (122.6 N m/rad), so the
# gravity-compensated equilibrium is stable (Tomei 1991); kd = 60 damps the motor
# (J = 0.5). The linear H-inf gains of §1.5 (Kp = 40.5) would let the arm fall over.
MOTOR_PD_DEFAULT = (1000.0, 60.0)


def _per_joint(v, name):
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 2)
    if a.size != 2:
        raise GainError(f'{name} needs 1 or 2 values (one per joint), got {a.size}')
    return a


class Law:
    """A configured control law: gains checked and packed, initial estimates built.

    ``params`` is the controller's flat parameter dict (names of params.CONTROLLER);
    missing entries take the table's defaults.
    """

    def __new__(cls, params=None, *args, **kwargs):
        # model urdf is the n-joint family of the same laws: Law(params) builds it too
        if cls is Law and dict(params or {}).get('model') == 'urdf':
            return UrdfLaw(params)
        return super().__new__(cls)

    def __init__(self, params):
        try:
            self.params = P.resolve('controller', params)
        except ValueError as exc:      # a value outside its numerically safe range
            raise GainError(str(exc)) from None
        p = self.params
        self.name = p['law']
        self.model = p['model']
        self.law_id = LAW_ID[self.name]
        self.nominal = ArmParameters.from_mapping(p)
        self.trajectory = make_trajectory(P.sub(p, 'trajectory'))
        self.gamma = float(p['gamma'])
        self.effort_limit = effort_limits(p['effort_limit'])
        self.joint_names = JOINTS
        self.notes = []  # non-fatal remarks of the configuration (e.g. an estimate mapped onto D)
        if self.name == 'elastic_adaptive_hinf' and self.model != 'elastic_2link':
            raise GainError('law elastic_adaptive_hinf needs model elastic_2link')
        if self.name == 'motor_pd' and self.model != 'elastic_2link':
            raise GainError('law motor_pd needs model elastic_2link')
        self._configure()

    # ---- configuration per family
    def _configure(self):
        p = self.params
        n = self.name
        if n in _RIGID_MODE:
            self.mode = _RIGID_MODE[n]
            adaptive = self.mode < 2
            check_theorem1_gains(p['gamma'], p['beta1'], p['alpha2'], p['alpha3'],
                                 p['adaptation_gain'] if adaptive else None)
            gam = np.asarray(p['adaptation_gain'], dtype=float)
            gam = np.repeat(gam, 5) if gam.size == 1 else gam
            self.gains = np.concatenate([[p['gamma'], p['beta1'], p['alpha2'], p['alpha3']], gam])
            self.const = self.nominal.a.copy()
            if adaptive:
                self.labels = RIGID_LABELS
                self.thhat0 = self._initial(self.nominal.a)
            else:
                self.labels, self.thhat0 = (), np.zeros(0)
        elif n in ('pd', 'motor_pd'):
            if n == 'pd':
                kp0, kd0 = linear_pd_gains(p['gamma'] if p['gamma'] > 0 else 0.1, p['beta1'],
                                           p['alpha2'], p['alpha3'])
            else:
                kp0, kd0 = MOTOR_PD_DEFAULT
            kp = _per_joint(p['kp'] or [kp0], 'kp')
            kd = _per_joint(p['kd'] or [kd0], 'kd')
            if not np.all(kp > 0):
                raise GainError(f'condition kp > 0 violated: kp = {kp.tolist()}')
            if not np.all(kd > 0):
                raise GainError(f'condition kd > 0 violated: kd = {kd.tolist()}')
            self.gains = np.concatenate([kp, kd])
            self.const = np.concatenate([self.nominal.a, self.nominal.k])
            self.labels, self.thhat0 = (), np.zeros(0)
        else:
            self._configure_elastic()

    def _configure_elastic(self):
        """Theorem 2 (§2.8): gains, a priori bounds, initial estimates per §2.7."""
        from . import elastic_law as E
        p = self.params
        G = np.asarray(p['adaptation_gain'], dtype=float).reshape(-1)
        if G.size != 6:
            raise GainError(f'Theorem 2 needs six adaptation gains G1..G6 in adaptation_gain, got {G.size}')
        delta = np.asarray(p['delta'], dtype=float).reshape(-1)
        if delta.size != 2:
            raise GainError(f'delta needs one value per joint (2), got {delta.size}')
        try:
            self.gains, self.const = E.pack_gains({
                k: p[k] for k in ('gamma', 'beta1', 'alpha2', 'alpha3', 'alpha4', 'alpha5',
                                  'c3', 'c4', 'alpha_sq')} | {'G': tuple(G), 'delta': tuple(delta)})
            self.labels = E.ELASTIC_ESTIMATE_LABELS
            if p['initial_estimates']:
                th0 = self._explicit_initial(len(self.labels))
            else:
                th0 = E.initial_estimates(self.nominal.elastic_vector(), p['initial_estimate_scale'])
            th0, self.notes = E.check_initial_estimates(th0, self.gains, self.const)
        except ValueError as exc:
            raise GainError(str(exc)) from None
        self.thhat0 = th0

    def _initial(self, vector):
        if self.params['initial_estimates']:
            return self._explicit_initial(vector.size)
        return float(self.params['initial_estimate_scale']) * vector

    def _explicit_initial(self, n):
        th = np.asarray(self.params['initial_estimates'], dtype=float)
        if th.size != n:
            raise GainError(f'initial_estimates needs {n} values for law {self.name}, got {th.size}')
        return th.copy()

    # ---- evaluation
    @property
    def n_estimates(self):
        return len(self.labels)

    @property
    def has_storage(self):
        return self.name in ('adaptive_hinf', 'slotine_li', 'computed_torque_hinf',
                             'computed_torque', 'elastic_adaptive_hinf')

    def reference(self, t):
        return self.trajectory.eval_many(np.array([t]))[0]

    def evaluate(self, x, ref, thhat):
        """One law evaluation: returns (u, thhat_dot); nothing is stored."""
        u = np.empty(2)
        thdot = np.zeros(self.n_estimates)
        evaluate_law(self.law_id, np.asarray(x, dtype=float), ref, np.asarray(thhat, dtype=float),
                     self.gains, self.const, u, thdot)
        return u, thdot

    def post_step(self, thhat):
        """After an Euler/RK4 step of the estimates (elastic: map thhat4, thhat6 onto D)."""
        law_post_step(self.law_id, thhat, self.gains, self.const)

    def with_changes(self, changes):
        """A new Law with some parameters changed, or GainError naming the broken condition."""
        merged = dict(self.params)
        merged.update(changes)
        return make_law(merged)


@kernel
def evaluate_law(law_id, x, ref, thhat, gains, const, u_out, thdot_out):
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
def law_post_step(law_id, thhat, gains, const):
    """After each complete step of the estimates (Theorem 2: map thhat4, thhat6 onto D, §2.6)."""
    if law_id == 6:
        elastic_post_step(thhat, gains, const)


# ------------------------------------------------------------------------- any arm (URDF, §7)

_URDF_LAWS = ('adaptive_hinf', 'slotine_li', 'computed_torque', 'computed_torque_hinf', 'pd')


class UrdfLaw:
    """Theorem 1 and the rigid baselines on a URDF arm of n joints (control-law.md §7).

    Same interface as :class:`Law` (evaluate, post_step, with_changes, labels, thhat0, ...),
    the same gain conditions (§1.3, per joint for alpha3_per_joint) and the same kernel
    (:func:`theorem1_core`); the regressor comes from :class:`urdf_model.UrdfModel`. The
    estimates are the standard inertial parameters of the controller's URDF (its nominal
    model), labelled ``<link>.<kind>`` in the model's joint order, starting at
    ``initial_estimate_scale`` x the URDF's values.
    """

    urdf = True
    law_id = -1
    geometry, robust = 'euclidean', 'none'
    halvings = 0                            # safeguarded (halved) body steps so far, §7.6
    _kappa = _ball = _memo = None          # set by _configure_adaptation (adaptive laws)

    def __init__(self, params, model=None):
        try:
            self.params = P.resolve('controller', params)
        except ValueError as exc:
            raise GainError(str(exc)) from None
        p = self.params
        self.name = p['law']
        self.model = 'urdf'
        if self.name not in _URDF_LAWS:
            raise GainError(f"law {self.name} needs model elastic_2link: Theorem 2 is written for the "
                            "two-link elastic arm (its regressors are generated for it, §2.4; what n joints "
                            "would need: docs/control-law.md §7.5); "
                            f"model urdf runs {', '.join(_URDF_LAWS)}")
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
        self.trajectory = make_trajectory(P.sub(p, 'trajectory'), n)
        self.gamma = float(p['gamma'])
        self.effort_limit = urdf_effort_limits(p['effort_limit'], rb.effort_limit)
        self.notes = []
        self.mode = _RIGID_MODE.get(self.name, -1)
        if self.name == 'pd':
            self._configure_pd()
        else:
            self._configure_theorem1()

    def _alpha3(self):
        p = self.params
        if p['alpha3_per_joint']:
            a3 = np.asarray(p['alpha3_per_joint'], dtype=float)
            if a3.size != self.n:
                raise GainError(f'alpha3_per_joint needs {self.n} values (one per joint), got {a3.size}')
            if not np.all(a3 > 0):
                raise GainError(f'condition alpha3 > 0 violated: alpha3_per_joint = {a3.tolist()}')
            return a3
        return np.full(self.n, float(p['alpha3']))

    def _adaptation_gain(self):
        g = np.asarray(self.params['adaptation_gain'], dtype=float).reshape(-1)
        npar = self.nominal_theta.size
        nbody = len(self.robot.bodies)
        per_estimate = g.size == npar and not (npar == 10 and g.size == 10)
        if g.size == 1:
            g = np.repeat(g, npar)
        elif g.size == 10 and npar != 10:
            g = np.concatenate([np.tile(g, nbody), np.repeat(g[-1:], npar - 10 * nbody)])
        if g.size == npar and self.robot.friction and not per_estimate:
            # the friction entries (the last 2 n, §7.8) take their own gains
            fg = np.asarray(self.params['friction_adaptation_gain'], dtype=float).reshape(-1)
            if fg.size not in (1, 2):
                raise GainError('friction_adaptation_gain needs 1 or 2 values (viscous, Coulomb), '
                                f'got {fg.size}')
            g = g.copy()
            g[npar - 2 * self.n:] = np.repeat(np.resize(fg, 2), self.n)
        if g.size != npar:
            raise GainError(f'adaptation_gain needs 1, 10 (one per kind) or {npar} values (one per '
                            f'estimate) on this model, got {g.size}')
        if not np.all(g > 0.0):
            raise GainError(f'condition Gamma > 0 violated: adaptation_gain has {int(np.sum(g <= 0))} '
                            'entries <= 0')
        return g

    def _configure_theorem1(self):
        p = self.params
        adaptive = self.mode < 2
        check_sliding_gains(p['gamma'], p['beta1'], p['alpha2'], p['alpha3'])
        self.alpha3 = self._alpha3()
        self.adapt = self._adaptation_gain() if adaptive else np.zeros(0)
        self.beta1, self.alpha2 = float(p['beta1']), float(p['alpha2'])
        self.gains = np.concatenate([[p['gamma'], p['beta1'], p['alpha2']], self.alpha3, self.adapt])
        self.const = self.nominal_theta.copy()
        if adaptive:
            self.labels = self.model_labels
            if p['initial_estimates']:
                th = np.asarray(p['initial_estimates'], dtype=float)
                if th.size != self.nominal_theta.size:
                    raise GainError(f'initial_estimates needs {self.nominal_theta.size} values for '
                                    f'law {self.name} on this model, got {th.size}')
                self.thhat0 = th.copy()
            else:
                self.thhat0 = float(p['initial_estimate_scale']) * self.nominal_theta
        else:
            self.labels, self.thhat0 = (), np.zeros(0)
        self._configure_adaptation(adaptive)

    def _configure_adaptation(self, adaptive):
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
        self.geometry = p['adaptation_geometry'] if adaptive else 'euclidean'
        self.robust = p['adaptation_robust'] if adaptive else 'none'
        nb = self._nb = len(self.robot.bodies)
        if self.geometry == 'consistent':
            th0 = G.bodies(self.thhat0, nb)
            ok = G.consistent(th0)
            if not ok.all():
                lam = G.min_eigenvalues(th0)
                bad = [f'{self.robot.bodies[b]} ({lam[b]:.3g})' for b in np.flatnonzero(~ok)]
                raise GainError('adaptation_geometry consistent needs physically consistent '
                                'initial estimates (every pseudo-inertia positive definite, '
                                'control-law.md §7.6); smallest eigenvalue <= 0 for '
                                + ', '.join(bad))
            gam = np.sqrt(G.bodies(self.adapt, nb))
            sym = gam[:, :, None] * G.hessian(th0) * gam[:, None, :]
            self._kappa = float(p['adaptation_barrier']) / np.linalg.eigvalsh(sym)[:, 0]
            self._winv = 1.0 / self.adapt
            self._core_adapt = self.adapt.copy()
            self._core_adapt[:G.N_BODY * nb] = 1.0
            self._halvings = np.zeros(nb, dtype=np.int64)
            # floor of the fallback retraction (a vector that is no step of the last evaluate)
            self._floor = 1e-6 * np.linalg.eigvalsh(G.pseudo_inertia(th0))[:, -1]
        if self.robust == 'projection':
            c = self.nominal_theta
            rho2 = float(p['adaptation_bound']) ** 2 * float(np.sum(c * c / self.adapt))
            if not rho2 > 0:
                raise GainError('adaptation_robust projection needs a ball of positive radius '
                                '(nominal parameters all zero)')
            self._ball = (c.copy(), rho2)

    def _configure_pd(self):
        from ..motion.profiles import per_joint
        p = self.params
        a3 = self._alpha3()
        kp0, kd0 = linear_pd_gains(p['gamma'], p['beta1'], p['alpha2'], a3)
        try:
            kp = np.asarray(per_joint(p['kp'], self.n, 'kp') if p['kp'] else kp0, dtype=float)
            kd = np.asarray(per_joint(p['kd'], self.n, 'kd') if p['kd'] else kd0, dtype=float)
        except ValueError as exc:
            raise GainError(str(exc)) from None
        if not np.all(kp > 0):
            raise GainError(f'condition kp > 0 violated: kp = {kp.tolist()}')
        if not np.all(kd > 0):
            raise GainError(f'condition kd > 0 violated: kd = {kd.tolist()}')
        self.kp, self.kd = kp, kd
        self.gains = np.concatenate([kp, kd])
        self.const = self.nominal_theta.copy()
        self.labels, self.thhat0 = (), np.zeros(0)

    @property
    def n_estimates(self):
        return len(self.labels)

    @property
    def has_storage(self):
        return self.name != 'pd'

    def reference(self, t):
        return self.trajectory.eval_many(np.array([t]))[0]

    def sliding(self, x, ref):
        """e1, e2, r, s, sdot of §1.1 on n joints."""
        n = self.n
        a2 = self.params['alpha2']
        e1 = x[:n] - ref[0]
        e2 = x[n:2 * n] - ref[1]
        return e1, e2, e2 + a2 * e1, ref[1] - a2 * e1, ref[2] - a2 * e2

    def evaluate(self, x, ref, thhat):
        """One law evaluation: returns (u, thhat_dot); nothing is stored but, with the
        consistent geometry, this (thhat, rate) for post_step to recognise its Euler step."""
        x = np.asarray(x, dtype=float)
        n = self.n
        u = np.empty(n)
        thdot = np.zeros(self.n_estimates)
        if self.name == 'pd':
            u[:] = -self.kp * (x[:n] - ref[0]) - self.kd * (x[n:2 * n] - ref[1])
            return u, thdot
        e1, e2, r, s, sd = self.sliding(x, ref)
        y = self.robot.regressor(x[:n], x[n:2 * n], s, sd)
        th = np.asarray(thhat, dtype=float) if self.mode < 2 else self.const
        theorem1_core(e1, e2, r, y, th, self.gamma, self.beta1, self.alpha2, self.alpha3,
                      self._core_adapt, self.mode, u, thdot)
        if self.mode < 2:
            if self._kappa is not None:
                self._geo.consistent_rate_inplace(th, thdot, self._winv, self._kappa,
                                                  self._nb)
            if self._ball is not None:
                self._project_rate(th, thdot)
            if self._kappa is not None:
                # post_step safeguards the Euler step along this rate
                self._memo = (th.copy(), thdot.copy())
        return u, thdot

    def _metric_inverse(self, th, v):
        """M^-1 v for the metric M of the update (Gamma^-1, or Gamma_b^-1 + kappa_b H_b per
        body, (MD))."""
        out = self.adapt * v
        if self._kappa is not None:
            out[:10 * self._nb] = v[:10 * self._nb]
            self._geo.consistent_rate_inplace(th, out, self._winv, self._kappa, self._nb)
        return out

    def _project_rate(self, th, thdot):
        """§7.7, (PR): on or outside the ball, remove the outward component of the rate in the
        update's own metric M: thdot - M^-1 n (n^T thdot) / (n^T M^-1 n), n = Gamma^-1 (thhat - c)."""
        c, rho2 = self._ball
        eps = th - c
        n = eps / self.adapt
        if float(eps @ n) < rho2 * (1.0 - 1e-9):     # (the retraction lands on it up to rounding)
            return
        out = float(n @ thdot)
        if out <= 0.0:
            return
        mn = self._metric_inverse(th, n)
        thdot -= mn * (out / float(n @ mn))

    def post_step(self, thhat):
        """After the Euler step of the estimates, in place: consistent geometry -> the step
        halved per body until J(thhat_new) >= J(thhat_old)/2 (§7.6; ``halvings`` counts the
        halved steps, none in a well-tuned run); projection -> the radial retraction onto the
        ball (§7.7)."""
        if self._kappa is not None:
            memo = self._memo
            if memo is not None and memo[0].shape == np.shape(thhat) \
                    and self._geo.is_euler_step(memo[0], memo[1], thhat) \
                    and self._geo.all_consistent(memo[0], self._nb):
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

    def _clip_to_set(self, thhat):
        """A vector that is no step of the last evaluate (a reset, a foreign vector): every
        body's pseudo-inertia with its eigenvalues floored at 1e-6 of its largest at thhat0."""
        G = self._geo
        nb = self._nb
        th = G.bodies(thhat, nb)
        ok = G.consistent(th)
        for b in np.flatnonzero(~ok):
            lam, vec = np.linalg.eigh(G.pseudo_inertia(th[b]))
            J = (vec * np.maximum(lam, self._floor[b])) @ vec.T
            thhat[10 * b:10 * b + 10] = G.parameters_of(J)

    def with_changes(self, changes):
        merged = dict(self.params)
        merged.update(changes)
        structural = {k for k in changes if k in ('robot_description', 'urdf_path', 'joints',
                                                  'locked_positions', 'gravity')}
        new = UrdfLaw(merged, None if structural else self.robot)
        if getattr(new, '_kappa', None) is not None and self._memo is not None \
                and not structural:
            new._memo = self._memo      # the pending step was taken along the old law's rate
        return new

    def storage_series(self, x, ref, thhat, theta_true):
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

    def estimate_storage(self, thhat, theta_true):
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


def make_law(params):
    """The configured law of the controller's parameters: :class:`UrdfLaw` for model urdf,
    else :class:`Law` (``Law(params)`` itself dispatches so)."""
    return Law(params)
