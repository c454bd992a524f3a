"""Analysis of one run (a recorded bag or an offline result): the numbers of ``analyze_bag``.

Alignment. A :class:`Run` is the sampled series of one experiment aligned on the
``joint_states`` stamps t_k (docs/architecture.md, "Bag samples at stamp t_k"); every stamped
topic joins by exact stamp (estimates: the latest at or before, for decimated publishing);
``effort_commands`` pair with the state whose stamp their layout label carries
(bag.cdr.CommandEncoder, :func:`_pair_by_stamp`): exact, whatever the controller skipped (it
answers the newest state) or the recorder lost; a skipped state's effort is the one the sim
applied (joint_states effort at k + 1). Commands without the label (older bags, other
controllers) are paired in order, anchored where a command equals bit for bit the effort
applied over the next period (:func:`_pair_commands`), so commands a recorder lost do not shift
the rest. :func:`_loop_report` gives the answered share and the exact lag of every applied
command; :func:`_divergence` the time a plant diverged (the sim's ``diverged_at_s``, or the
first non-finite state), after which :func:`analyze` scores the run up to there. A Run holds the state x_k, errors e1, e2,
the command u_k computed from x_k, the disturbance w(t_k), the estimates thhat_k, the true
parameters, the node parameters and the gain changes. :func:`run_from_bag` builds one from
any conformant rosbag2 MCAP bag (a subset of the interfaces.md topics is fine: what is
missing is reported in ``Run.notes``), :func:`run_from_sim` from a :class:`SimResult`.

:func:`analyze` scores a Run with :func:`metrics.compute_metrics` (so ``run_experiment`` and
``analyze_bag`` print the same numbers) and adds:

* the dissipation residual R(t) = V(t) - V(t0) + int_t0^t |z|^2 - gamma^2 int_t0^t |w|^2 of
  control-law.md §5, V from :func:`storage.storage_series` with the *true* parameters and the
  law rebuilt from the recorded controller parameters; t0 restarts at every change of
  ``/parameter_events`` (node ``controller``) that alters the law: from the first sample
  recorded after the event the law is rebuilt with the changed gains, and its own gamma
  weighs |w|^2. A run passes when max R <= 1e-3 max(V(0), 1), the tolerance of §6.1 for the
  sampled-data variant. Quadrature of a recorded (sampled) run, on the samples' stamps
  (metrics.cumulative_trapezoid / cumulative_held): Iz = int |z|^2 by the **trapezoid rule**
  (z = (e1, e2) is a continuous signal known at the samples: second order in the period),
  Iw = int |w|^2 by **held samples**, sum |w_k|^2 (t_k+1 - t_k) (the sim holds w(t_k) over
  the period that starts at t_k, docs/interfaces.md ``disturbance``, so this sum is the exact
  integral of the w the plant saw, not an approximation of it). The continuous variant's
  run carries its RK4-integrated Iz, Iw instead (§5: the integrals in the integrator state).
* Parameter-estimate error: E(t) = |thhat(t) - theta| over every estimate whose label has a
  true value. Reported: E(T), E(T)/E(0), and the **convergence time** t_c = the first sample
  time after which E stays <= ``CONVERGENCE_FRACTION`` (10 %) of E(0) until the end (None:
  not converged; 0 when E(0) = 0). Theorem 2 runs also report it per estimate vector th1..th6.
* URDF arms (model ``urdf``, control-law.md §7): everything above on the n controlled joints
  of the run, named as the URDF names them (the controller's ``joints``, command order): the
  state x = (q, q') of 2n entries, e1, e2, u, w with n columns, per-joint metrics. V uses B
  of the controller's URDF recorded with the run (``robot_description``, else ``urdf_path``,
  a file or a shipped URDF: urdf_model.resolve_urdf_path) with the *true* standard inertial
  parameters of ``/sim/true_parameters`` matched by label to the law's ``model_labels``.
  The estimate report adds per body (``<link>``) errors and the **model torque error**
  e_tau(t) = Y(q, q', s, s') (thhat - theta) per joint [N m] (:func:`_model_torque_error`):
  of the 10 n standard parameters only some combinations act on the joint torques along a
  given trajectory, so |thhat - theta| need not shrink while the loop's model error does.
  It also reports per body whether the estimate is physically consistent, its pseudo-inertia
  positive definite (control-law.md §7.6): the share of samples where it is not, and the
  smallest eigenvalue (:func:`_consistency_report`).
  The JSON adds ``robot``, ``joints`` and ``per_joint`` (the metrics keyed by joint name).
* Reference time: the controller's ``reference_time`` (``stamp``, or ``first_state``: from
  the first answered state, a real robot's wall-clock stamps) is honoured wherever the
  analysis evaluates the reference (V, a reference not recorded), :func:`_reference_origin`;
  the integrals run over the time since the first stamp (wall-clock seconds as doubles
  resolve only 2.4e-7 s).
* rejected inputs (from ``/diagnostics``: per node its last ``rejected_total``, else the sum
  of its last ``rejected_*`` counters; summed over the nodes) and the achieved loop rate:
  samples per second of stamp time, of recording (log) time, their ratio (real-time
  factor), gaps in the stamps, and the nodes' own ``rate_hz`` (mean) and compute times.
"""
from __future__ import annotations

import bisect
import math
import os
from dataclasses import dataclass, field

import numpy as np

from .. import params as P
from .metrics import Metrics, compute_metrics, cumulative_held, cumulative_trapezoid, format_summary

CONVERGENCE_FRACTION = 0.10
RESIDUAL_TOLERANCE = 1e-3      # relative to max(V(0), 1): §6.1 sampled-data tolerance
LINK_JOINTS = ('joint1', 'joint2')
MOTOR_JOINTS = ('joint1_motor', 'joint2_motor')

TOPICS = {
    'joint_states': 'sensor_msgs/msg/JointState',
    'effort_commands': 'std_msgs/msg/Float64MultiArray',
    'disturbance': 'sensor_msgs/msg/JointState',
    'sim/true_parameters': 'sensor_msgs/msg/JointState',
    'controller/parameter_estimates': 'sensor_msgs/msg/JointState',
    'controller/reference': 'sensor_msgs/msg/JointState',
    'controller/tracking_error': 'sensor_msgs/msg/JointState',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
}


NO_ESTIMATES = ('pd', 'motor_pd', 'computed_torque', 'computed_torque_hinf')


class AnalysisError(ValueError):
    """A run cannot be analysed (e.g. no joint states); the message says why."""


# ---------------------------------------------------------------------------------- the data

@dataclass
class Run:
    """Sampled series of one experiment, row k = the sample at stamp ``t_ns[k]``."""

    name: str
    t_ns: np.ndarray                  # (N,) int64 stamps of joint_states
    model: str                        # 'rigid_2link' | 'elastic_2link' | 'urdf'
    x: np.ndarray                     # (N, 4 | 8 | 2n) state (NaN where unknown)
    e1: np.ndarray                    # (N, 2 | n)
    e2: np.ndarray                    # (N, 2 | n)
    u: np.ndarray                     # (N, 2 | n) command computed at t_k
    w: np.ndarray = None              # (N, 2 | 4 | n) disturbance at t_k (None: not recorded)
    thhat: np.ndarray = None          # (N, n) estimates at t_k (None: none)
    labels: tuple = ()
    true: dict = None                 # label -> true value (sim/true_parameters)
    sim_params: dict = None
    controller_params: dict = None
    gain_changes: list = field(default_factory=list)   # [(sample index, {param: value})]
    log_ns: np.ndarray = None         # recording time of each joint_states sample
    diagnostics: list = field(default_factory=list)    # [(log_ns, status name, {key: value})]
    notes: list = field(default_factory=list)
    missing: list = field(default_factory=list)        # contract topics not in the bag
    est_exact: np.ndarray = None      # samples whose estimates were published (None: all)
    answered: np.ndarray = None       # samples a stamped command answers (None: unknown)
    applied: np.ndarray = None        # joint_states effort of the actuated joints (u_{k-1})
    diverged_at: float = None         # plant divergence time [s] (None: none)
    recorder_losses: dict = None      # {topic: {recorded, lost, gaps}} (the recorder's count)
    iz: np.ndarray = None             # optional RK4-integrated int|z|^2 (continuous variant)
    iw: np.ndarray = None
    joints: tuple = LINK_JOINTS       # controlled (link) joints, command order (URDF: n names)
    robot: str = None                 # URDF arms: the robot's name (<robot name=...>)
    ref_origin_ns: int = 0            # stamp where the reference's time is 0 (reference_time)

    @property
    def t(self):
        return self.t_ns * 1e-9

    @property
    def t_ref(self):
        """The time the controller evaluated its reference at: the stamp, or with
        ``reference_time: first_state`` the stamp minus the first answered state's (as the
        controller computes it: (t_ns - origin_ns) * 1e-9)."""
        if not self.ref_origin_ns:
            return self.t
        return (self.t_ns - self.ref_origin_ns) * 1e-9

    @property
    def n_joints(self):
        return len(self.joints)

    @property
    def urdf(self):
        return self.model == 'urdf'

    @property
    def elastic(self):
        return self.model == 'elastic_2link'


def run_from_sim(result, plant, law, name='offline', sim_params=None, controller_params=None):
    """A Run from an offline :class:`simulate.SimResult` (the ground truth of the tests)."""
    labels, values = plant.true_parameters()
    robot = getattr(plant, 'robot', None)
    return Run(name=name, t_ns=np.asarray(result.t_ns), model=plant.model, x=result.x,
               e1=result.e1, e2=result.e2, u=result.u, w=result.w,
               thhat=result.thhat if law.n_estimates else None, labels=tuple(law.labels),
               true=dict(zip(labels, np.asarray(values, dtype=float).tolist())),
               sim_params=dict(plant.params if sim_params is None else sim_params),
               controller_params=dict(law.params if controller_params is None else controller_params),
               log_ns=np.asarray(result.t_ns), iz=result.iz, iw=result.iw,
               joints=tuple(plant.link_joints), robot=robot.name if robot is not None else None)


# ------------------------------------------------------------------------- parameter helpers

def known_params(node, d):
    """Only the parameters the table of ``node`` defines (drops use_sim_time etc.)."""
    names = {p.name for p in P.TABLES[node]}
    return {k: v for k, v in (d or {}).items() if k in names}


def build_law(controller_params):
    from ..control.laws import Law
    return Law(known_params('controller', controller_params))


def law_label(params):
    """Short legend text of a law and its gains, e.g. ``adaptive_hinf γ=0.1 Γ=200``."""
    p = P.resolve('controller', known_params('controller', params or {}))
    name = p['law']

    def num(v):
        v = np.atleast_1d(np.asarray(v, dtype=float))
        if v.size and np.all(v == v[0]):
            return f'{v[0]:g}'
        return ','.join(f'{x:g}' for x in v)

    if name in ('pd', 'motor_pd'):
        gains = build_law(p).gains  # the law resolves its default gains: one place decides them
        h = gains.size // 2         # (Kp per joint, Kd per joint): 2 + 2, or n + n (URDF)
        return f"{name} Kp={num(gains[0:h])} Kd={num(gains[h:])}"
    # URDF adaptation options that change the update (control-law.md §7.6-§7.8), when not default
    extra = ''.join(f' {p[k]}' for k, default in (('adaptation_geometry', 'euclidean'),
                                                   ('adaptation_robust', 'none'))
                    if p['model'] == 'urdf' and p[k] != default)
    extra += ' friction' if p['model'] == 'urdf' and p['friction_columns'] else ''
    if name == 'slotine_li':
        return f"{name} Γ={num(p['adaptation_gain'])}{extra}"
    if name == 'computed_torque':
        return name
    if name == 'computed_torque_hinf':
        return f"{name} γ={p['gamma']:g}"
    if name == 'elastic_adaptive_hinf':
        return f"{name} γ={p['gamma']:g} G={num(p['adaptation_gain'])}"
    return f"{name} γ={p['gamma']:g} Γ={num(p['adaptation_gain'])}{extra}"


# --------------------------------------------------------------------------------- analysis

@dataclass
class Analysis:
    """Everything ``analyze_bag`` reports about one run (``as_dict`` is the JSON)."""

    name: str
    label: str
    law: str
    model: str
    metrics: Metrics
    samples: int
    residual_tolerance: float = None
    residual_ok: bool = None
    residual_note: str = ''
    segments: list = field(default_factory=list)      # [{t_start, changes, gamma}]
    estimates: dict = None
    rejected_inputs: int = None
    rejected_by_source: dict = None
    rate: dict = None
    notes: list = field(default_factory=list)
    run: Run = field(default=None, repr=False)
    iz: np.ndarray = field(default=None, repr=False)
    iw: np.ndarray = field(default=None, repr=False)
    est_error_series: np.ndarray = field(default=None, repr=False)
    loop: dict = None                 # answered states and command lag (stamped commands)
    recorder_losses: dict = None
    diverged_at: float = None
    joints: tuple = LINK_JOINTS       # controlled joints (the columns of e1, e2, u)
    robot: str = None                 # URDF arms: the robot's name
    torque_error_series: np.ndarray = field(default=None, repr=False)  # URDF: e_tau (N, n)

    @property
    def model_text(self):
        """The model for tables and titles: ``urdf panda (7 joints)`` for a URDF arm."""
        if self.model != 'urdf':
            return self.model
        return f"urdf {self.robot or '?'} ({len(self.joints)} joints)"

    def per_joint(self):
        """{joint name: its metrics} (the per-joint lists of Metrics keyed by joint name)."""
        m = self.metrics
        keys = ('e1_rms', 'e1_max', 'e1_rms_window', 'e1_max_window', 'e2_rms', 'e2_max',
                'e2_rms_window', 'e2_max_window', 'effort_rms', 'effort_peak')
        out = {}
        for j, name in enumerate(self.joints):
            out[name] = {k: getattr(m, k)[j] for k in keys if j < len(getattr(m, k))}
        return out

    def as_dict(self):
        m = self.metrics.as_dict()
        m['window'] = list(m['window'])
        extra = {}
        if self.model == 'urdf':      # (the two-link JSON stays as it was)
            extra = {'robot': self.robot, 'joints': list(self.joints),
                     'per_joint': self.per_joint()}
        return _jsonable({
            'name': self.name, 'label': self.label, 'law': self.law, 'model': self.model,
            'samples': self.samples, 'metrics': m,
            'residual_tolerance': self.residual_tolerance, 'residual_ok': self.residual_ok,
            'residual_note': self.residual_note, 'segments': self.segments,
            'estimates': self.estimates, 'rejected_inputs': self.rejected_inputs,
            'rejected_by_source': self.rejected_by_source, 'rate': self.rate, 'notes': self.notes,
            'loop': self.loop, 'diverged_at': self.diverged_at,
            'recorder_losses': self.recorder_losses,
            'missing_topics': self.run.missing if self.run is not None else [],
            **extra,
        })

    def summary(self):
        """The run_experiment summary lines (metrics.format_summary) for this run."""
        return format_summary(self.metrics, title=f'{self.name}: {self.label}')


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return f if math.isfinite(f) else (None if math.isnan(f) else ('inf' if f > 0 else '-inf'))
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def parse_window(text):
    """``'T0:T1'`` (either side may be empty) -> (t0 or None, t1 or None) in seconds."""
    if text is None:
        return None
    if ':' not in text:
        raise ValueError(f"--window expects T0:T1 (seconds), got {text!r}")
    a, b = text.split(':', 1)
    t0 = float(a) if a.strip() else None
    t1 = float(b) if b.strip() else None
    if t0 is not None and t1 is not None and t1 <= t0:
        raise ValueError(f'--window {text}: T1 must be greater than T0')
    return t0, t1


def convergence_time(t, err, fraction=CONVERGENCE_FRACTION):
    """First time after which ``err`` stays <= fraction * err[0] (None: never; 0 if err[0] = 0)."""
    err = np.asarray(err, dtype=float)
    if err.size == 0 or not np.isfinite(err[0]):
        return None
    if err[0] == 0.0:
        return 0.0 if np.all(err == 0.0) else None
    above = np.nonzero(~(err <= fraction * err[0]))[0]
    if above.size == 0:
        return float(t[0])
    last = above[-1]
    if last == err.size - 1:
        return None
    return float(t[last + 1])


def _estimate_report(run):
    """Estimate-error figures, or (None, None) when the run has no estimates or no truth."""
    if run.thhat is None or not run.labels or not run.true:
        return None, None
    idx = [i for i, lab in enumerate(run.labels) if lab in run.true and np.isfinite(run.true[lab])]
    if not idx:
        return None, None
    th = run.thhat[:, idx]
    ok = np.all(np.isfinite(th), axis=1)
    if not np.any(ok):
        return None, None
    t = run.t[ok]
    th = th[ok]
    theta = np.array([run.true[run.labels[i]] for i in idx])
    diff = th - theta
    err = np.linalg.norm(diff, axis=1)
    rep = {
        'labels_compared': len(idx),
        'error_initial': float(err[0]), 'error_final': float(err[-1]),
        'error_final_rel': float(err[-1] / err[0]) if err[0] > 0 else 0.0,
        'convergence_fraction': CONVERGENCE_FRACTION,
        'convergence_time': convergence_time(t, err),
        'final': {run.labels[i]: float(th[-1, j]) for j, i in enumerate(idx)},
        'true': {run.labels[i]: float(theta[j]) for j, i in enumerate(idx)},
    }
    groups = {}
    for j, i in enumerate(idx):
        lab = run.labels[i]
        if '.' in lab:
            groups.setdefault(lab.split('.', 1)[0], []).append(j)
    if len(groups) > 1:
        rep['groups'] = {}
        for g, cols in groups.items():
            e = np.linalg.norm(diff[:, cols], axis=1)
            rep['groups'][g] = {
                'n': len(cols), 'error_initial': float(e[0]), 'error_final': float(e[-1]),
                'error_final_rel': float(e[-1] / e[0]) if e[0] > 0 else 0.0,
                'convergence_time': convergence_time(t, e),
                'norm_true': float(np.linalg.norm(theta[cols])),
            }
    full = np.full(run.t.size, np.nan)
    full[ok] = err
    return rep, full


def _true_plant_vector(run, law=None):
    """The true plant vector storage.storage_series expects: rigid (a1..a5), elastic
    (a, k, J), or for a URDF law its true standard parameters in ``law.model_labels`` order
    (matched by label to /sim/true_parameters). None when a label has no true value."""
    if getattr(law, 'urdf', False):
        labs = law.model_labels
    else:
        labs = ('a1', 'a2', 'a3', 'a4', 'a5') + (('k1', 'k2', 'J1', 'J2') if run.elastic else ())
    true = run.true or {}
    if getattr(law, 'urdf', False) and true:
        # a sim without friction or armature publishes no such labels (control-law.md §7.8)
        true = {lab: 0.0 for lab in labs
                if lab.endswith(('.viscous', '.coulomb', '.armature'))} | true
    if not true or any(lab not in true for lab in labs):
        return None
    return np.array([true[lab] for lab in labs], dtype=float)


def _no_truth_note(run, law):
    if getattr(law, 'urdf', False) and run.true:
        have = sum(lab in run.true for lab in law.model_labels)
        miss = [lab for lab in law.model_labels if lab not in run.true]
        return (f'sim/true_parameters has {have} of the {len(law.model_labels)} standard '
                f"parameters of the controller's URDF (missing e.g. {', '.join(miss[:3])}): "
                "the sim's URDF has other bodies or joints")
    return 'no true parameters in the bag (sim/true_parameters)'


def tracked_reference(run, law):
    """(N, 5, n): the reference the controller tracked (control-law.md §0.4). Planned as the
    controller plans it at activation (planner.initial_reference from the first state's
    position: the profile itself when the arm started on it, else the transfer onto it);
    where the recorded tracking errors say the controller tracked something else (a
    trajectory it was sent, a recapture), orders 0 and 1 are the recorded x - e."""
    from ..motion import planner
    n = len(law.joint_names)
    t = run.t_ref
    q0 = run.x[0, :n] if run.x.shape[1] >= n else np.full(n, np.nan)
    v0 = run.x[0, n:2 * n] if run.x.shape[1] >= 2 * n else None
    if np.all(np.isfinite(q0)):
        ref = planner.initial_reference(law, float(t[0]), q0, v0)[0].eval_many(t)
    else:
        ref = law.trajectory.eval_many(t)
    if run.e1 is not None and run.e2 is not None and run.x.shape[1] >= 2 * n:
        with np.errstate(invalid='ignore'):
            r0 = run.x[:, :n] - run.e1[:, :n]
            r1 = run.x[:, n:2 * n] - run.e2[:, :n]
            off = np.all(np.isfinite(r0) & np.isfinite(r1), axis=1) & (
                np.any(np.abs(r0 - ref[:, 0]) > 1e-9, axis=1)
                | np.any(np.abs(r1 - ref[:, 1]) > 1e-9, axis=1))
        ref[off, 0] = r0[off]
        ref[off, 1] = r1[off]
    return ref


def _model_torque_error(run, law):
    """URDF arms: e_tau(t_k) = Y(q, q', s, s') (thhat_k - theta) [N m], (N, n) in command
    order (NaN where a sample lacks state or estimates), or None (no estimates or no truth).

    This is the estimate error as the loop feels it: the torque by which the adapted model
    term Y thhat of the law differs from the true Y theta at the reference's s, s' (§7.1).
    Along one trajectory only some combinations of the 10 n standard parameters are excited
    (no persistent excitation); |thhat - theta| may stay large while e_tau goes to zero.
    The law of the first segment (the recorded controller parameters) gives s, s'."""
    if not getattr(law, 'urdf', False) or not law.n_estimates or run.thhat is None:
        return None
    theta = _true_plant_vector(run, law)
    th = _reorder(run.thhat, run.labels, law.labels)
    if theta is None or th is None:
        return None
    n = law.n
    if run.x.shape[1] < 2 * n:
        return None
    ref = tracked_reference(run, law)
    out = np.full((run.t_ns.size, n), np.nan)
    ok = np.all(np.isfinite(run.x[:, :2 * n]), axis=1) & np.all(np.isfinite(th), axis=1)
    rb = law.robot
    for k in np.flatnonzero(ok):
        x = run.x[k]
        _, _, _, s, sd = law.sliding(x, ref[k])
        out[k] = rb.regressor(x[:n], x[n:2 * n], s, sd) @ (th[k] - theta)
    return out


def _consistency_report(run, law):
    """URDF arms: is each body's estimate physically consistent (its pseudo-inertia positive
    definite, control-law.md §7.6 (PC))? Per body the share of samples where it is not and
    the smallest eigenvalue over the run; the share of samples with any body inconsistent.
    None without estimates of every body."""
    from ..control import geometry as G
    if not getattr(law, 'urdf', False) or not law.n_estimates or run.thhat is None:
        return None
    th = _reorder(run.thhat, run.labels, law.labels)
    nb = len(law.robot.bodies)
    if th is None or th.shape[1] < G.N_BODY * nb:
        return None
    th = th[np.all(np.isfinite(th), axis=1)]
    if not th.shape[0]:
        return None
    lam = np.linalg.eigvalsh(G.pseudo_inertia(th[:, :G.N_BODY * nb].reshape(-1, nb, G.N_BODY)))[..., 0]
    bad = lam <= 0.0
    return {'geometry': getattr(law, 'geometry', 'euclidean'),
            'inconsistent_any': float(np.mean(bad.any(axis=1))),
            'inconsistent': {b: float(np.mean(bad[:, i])) for i, b in enumerate(law.robot.bodies)},
            'min_eigenvalue': {b: float(lam[:, i].min()) for i, b in enumerate(law.robot.bodies)}}


def _torque_error_report(t, tau, win):
    """Report of the model torque error: rms per joint over the run and the window, |e_tau|
    at the first sample and its rms over the window."""
    ok = np.all(np.isfinite(tau), axis=1)
    if np.count_nonzero(ok) < 2:
        return None
    t, tau = t[ok], tau[ok]
    sel = (t >= win[0] - 1e-12) & (t <= win[1] + 1e-12)
    if not np.any(sel):
        sel = np.ones(t.size, bool)
    nrm = np.linalg.norm(tau, axis=1)
    return {'rms': np.sqrt(np.mean(tau ** 2, axis=0)).tolist(),
            'rms_window': np.sqrt(np.mean(tau[sel] ** 2, axis=0)).tolist(),
            'norm_initial': float(nrm[0]), 'norm_rms_window': float(np.sqrt(np.mean(nrm[sel] ** 2))),
            'norm_max': float(nrm.max())}


def _residual(run, law, iz, iw):
    """(R(t) or None, V(0), segments, note): the §5 residual restarted at every gain change;
    ``iz``, ``iw``: the cumulative integrals (trapezoid for |z|^2, held samples for |w|^2,
    see the module docstring)."""
    from ..control.laws import GainError
    from ..control.storage import storage_series
    p_true = _true_plant_vector(run, law)
    if p_true is None:
        return None, None, [], _no_truth_note(run, law)
    if not law.has_storage:
        return None, None, [], f'law {law.name} has no storage function'
    nx = 8 if run.elastic else (2 * law.n if getattr(law, 'urdf', False) else 4)
    if run.x.shape[1] < nx or not np.all(np.isfinite(run.x[:, :nx])):
        return None, None, [], 'state incomplete (joint_states lacks joints or velocities)'
    if law.n_estimates:
        if run.thhat is None or run.thhat.shape[1] != law.n_estimates:
            return None, None, [], 'parameter estimates not recorded'
        th = _reorder(run.thhat, run.labels, law.labels)
        if th is None or not np.all(np.isfinite(th)):
            return None, None, [], 'parameter estimates incomplete'
    else:
        th = np.zeros((run.t_ns.size, 0))
    ref = tracked_reference(run, law)
    n = run.t_ns.size
    bounds = [0]
    laws = [law]
    segments = [{'t_start': float(run.t[0]), 'changes': {}, 'gamma': law.gamma,
                 'label': law_label(law.params)}]
    exact = run.est_exact if (law.n_estimates and run.est_exact is not None) else np.ones(n, bool)
    resets = []
    for k, changes in sorted(run.gain_changes, key=lambda c: c[0]):
        if 'estimates_resets' in changes:
            # ~/reset or a restart with initial estimates (controller_node counts them): the
            # residual starts again where the recorded estimates jump back to thhat0
            k = _reset_sample(th, exact, law.thhat0, k) if law.n_estimates else k
            changes = {c: v for c, v in changes.items() if c != 'estimates_resets'}
            if 0 < k < n and k not in resets:
                resets.append(k)
            if not changes:
                continue
        if not 0 < k < n:
            continue
        try:
            new = laws[-1].with_changes(known_params('controller', changes))
        except (GainError, ValueError) as exc:
            segments.append({'t_start': float(run.t[k]), 'changes': changes, 'error': str(exc)})
            continue
        if np.array_equal(new.gains, laws[-1].gains) and np.array_equal(new.const, laws[-1].const):
            continue          # e.g. state_timeout, decimation: the same law, V unchanged
        if k == bounds[-1]:
            laws[-1] = new
            segments[-1]['changes'].update(changes)
            segments[-1]['gamma'] = new.gamma
            segments[-1]['label'] = law_label(new.params)
            continue
        bounds.append(k)
        laws.append(new)
        segments.append({'t_start': float(run.t[k]), 'changes': changes, 'gamma': new.gamma,
                         'label': law_label(new.params)})
    segments = [s for s in segments if 'error' not in s] + [s for s in segments if 'error' in s]
    if resets:
        note = (f'{len(resets)} estimate reset(s) (estimates_resets in /parameter_events): the '
                'residual starts again there')
        if note not in run.notes:
            run.notes.append(note)
        # the same law from the reset on, its integration restarted there
        for k in resets:
            if k not in bounds:
                i = int(np.searchsorted(bounds, k))
                bounds.insert(i, k)
                laws.insert(i, laws[i - 1])
    bounds.append(n)
    # V needs the estimates *of that sample*: with decimated publishing only at those samples
    r = np.full(n, np.nan)
    v0 = None
    for a, b, lw in zip(bounds[:-1], bounds[1:], laws):
        sel = a + np.flatnonzero(exact[a:b])
        if sel.size == 0:
            continue
        v = storage_series(lw, run.x[sel, :nx], ref[sel], th[sel], p_true)
        if v is None:
            return None, None, segments, f'law {lw.name} has no storage function'
        if v0 is None:
            v0 = float(v[0])
        s0 = sel[0]
        r[sel] = v - v[0] + (iz[sel] - iz[s0]) - lw.gamma ** 2 * (iw[sel] - iw[s0])
    if v0 is None:
        return None, None, segments, 'no sample with its own parameter estimates'
    return r, v0, segments, ''


RESET_SEARCH = 2000     # samples either side of a reset event searched for the jump to thhat0


def _reset_sample(th, exact, thhat0, k):
    """The sample near ``k`` (the event's) where the estimates jump back to thhat0: the first
    sample with its own estimates equal to thhat0 whose previous such sample is not; ``k``
    when there is none in the window."""
    n = th.shape[0]
    a, b = max(k - RESET_SEARCH, 0), min(k + RESET_SEARCH, n)
    sel = a + np.flatnonzero(exact[a:b])
    if sel.size == 0:
        return k
    tol = 1e-12 * np.maximum(np.abs(thhat0), 1.0)
    at0 = np.all(np.abs(th[sel] - thhat0) <= tol, axis=1)
    jumps = sel[at0 & ~np.concatenate(([False], at0[:-1]))]
    jumps = jumps[jumps > 0]
    if jumps.size == 0:
        return k
    return int(jumps[np.argmin(np.abs(jumps - k))])


def _reorder(th, have, want):
    if tuple(have) == tuple(want):
        return th
    pos = {lab: i for i, lab in enumerate(have)}
    if any(lab not in pos for lab in want):
        return None
    return th[:, [pos[lab] for lab in want]]


def _rate_report(run):
    t = run.t_ns
    rep = {'samples': int(t.size)}
    if t.size > 1:
        d = np.diff(t)
        period = float(np.median(d))
        span = (t[-1] - t[0]) * 1e-9
        rep['period_s'] = period * 1e-9
        rep['rate_stamps_hz'] = (t.size - 1) / span if span > 0 else None
        rep['stamp_gaps'] = int(np.count_nonzero(d > 1.5 * period))
        rep['missing_samples'] = int(np.sum(np.maximum(np.round(d / period) - 1, 0))) if period > 0 else 0
        if run.log_ns is not None and run.log_ns.size == t.size:
            lspan = (run.log_ns[-1] - run.log_ns[0]) * 1e-9
            rep['rate_log_hz'] = (t.size - 1) / lspan if lspan > 0 else None
            rep['realtime_factor'] = span / lspan if lspan > 0 else None
    diag = _diagnostics_report(run)
    if diag:
        rep['diagnostics'] = diag
        rates = {src: d['rate_hz_mean'] for src, d in diag.items() if 'rate_hz_mean' in d}
        if rates:
            rep['rate_diagnostics_hz'] = rates
    return rep


def _isnum(v):
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _short(status):
    return status.strip('/').split('/')[-1] or status


def _diagnostics_report(run):
    """Per status name (node): mean achieved ``rate_hz`` (messages after the first), compute
    time mean/max, missed periods, last reject counters (diagnostics key-values of the nodes)."""
    per = {}
    for _, status, kv in run.diagnostics:
        per.setdefault(_short(status), []).append(kv)
    out = {}
    for src, msgs in per.items():
        d = {'messages': len(msgs)}
        rates = [float(kv['rate_hz']) for kv in msgs[1:] if _isnum(kv.get('rate_hz'))]
        if not rates:
            rates = [float(v) for kv in msgs for k, v in kv.items()
                     if 'achieved' in k.lower() and _isnum(v)]
        if rates:
            d['rate_hz_mean'] = float(np.mean(rates))
            d['rate_hz_min'] = float(np.min(rates))
        for key, agg in (('compute_time_mean_us', np.mean), ('step_compute_time_mean_us', np.mean),
                         ('compute_time_max_us', np.max), ('step_compute_time_max_us', np.max)):
            vals = [float(kv[key]) for kv in msgs if _isnum(kv.get(key))]
            if vals:
                d[key.replace('step_', '')] = float(agg(vals))
        for key in ('missed_periods', 'late_ticks', 'zero_commands_sent'):
            if _isnum(msgs[-1].get(key)):
                d[key] = int(float(msgs[-1][key]))
        last = {}
        for kv in msgs:
            for k, v in kv.items():
                if 'reject' in k.lower() and _isnum(v):
                    last[k] = int(float(v))
        if last:
            total = [v for k, v in last.items() if 'total' in k.lower()]
            d['rejected_total'] = total[-1] if total else int(sum(last.values()))
            d['rejected'] = {k: v for k, v in last.items() if 'total' not in k.lower()}
        out[src] = d
    return out


def _loop_report(run):
    """Answered states and the lag of the applied commands, exact from a bag of stamped
    commands: the effort applied over [t_k, t_k+1) (joint_states effort at k + 1) is matched
    bit for bit with the command that answered state j; its lag is k - j periods. Periods whose
    applied effort matches no command (a tighter sim limit, the sim's zero effort after
    ``command_timeout``) are counted as ``lag_unknown``. None without stamped commands."""
    if run.answered is None or run.applied is None:
        return None
    n = run.t_ns.size
    rep = {'states': int(n), 'answered': int(np.count_nonzero(run.answered))}
    rep['skipped'] = rep['states'] - rep['answered']
    rep['answered_share'] = rep['answered'] / n if n else None
    idx = np.flatnonzero(run.answered & np.all(np.isfinite(run.u), axis=1))
    lookup = {}                 # command bytes -> the answered states with it (increasing)
    u = np.ascontiguousarray(run.u, dtype=np.float64)
    for k in idx:
        lookup.setdefault(u[k].tobytes(), []).append(int(k))
    app = np.ascontiguousarray(run.applied, dtype=np.float64)
    lags = []
    unknown = 0
    for k in range(n - 1):
        # equal commands (e.g. saturated at the limits) answer several states: the newest one
        # at or before k (the sim applies the newest command it has)
        js = lookup.get(app[k + 1].tobytes())
        i = bisect.bisect_right(js, k) - 1 if js else -1
        if i < 0:
            unknown += 1
        else:
            lags.append(k - js[i])
    rep['lag_unknown'] = unknown
    if lags:
        lg = np.asarray(lags)
        rep['lag_p50'] = float(np.percentile(lg, 50, method='lower'))
        rep['lag_p99'] = float(np.percentile(lg, 99, method='higher'))
        rep['lag_max'] = int(lg.max())
        vals, cnt = np.unique(np.minimum(lg, 10), return_counts=True)
        rep['lag_hist'] = {(f'{int(v)}' if v < 10 else '10+'): int(c) for v, c in zip(vals, cnt)}
    return rep


def _rejected(run):
    """(total, {source: count}) of rejected inputs over the diagnostics' sources, or (None, None)."""
    diag = _diagnostics_report(run)
    by = {src: d['rejected_total'] for src, d in diag.items() if 'rejected_total' in d}
    if not by:
        return None, None
    return int(sum(by.values())), by


def analyze(run, window=None):
    """Score one Run; ``window`` = (t0, t1) in seconds of stamp time (None parts: run ends)."""
    if run.t_ns.size < 2:
        raise AnalysisError(f'{run.name}: fewer than 2 joint_states samples')
    t = run.t
    notes = list(run.notes)
    if run.diverged_at is not None:
        keep = t < run.diverged_at
        if np.count_nonzero(keep) >= 2 and not np.all(keep):
            run = _cut(run, keep)
            t = run.t
    if window is None:
        win = (t[0] + 0.5 * (t[-1] - t[0]), t[-1])
    else:
        win = (t[0] if window[0] is None else window[0], t[-1] if window[1] is None else window[1])
        if not np.any((t >= win[0] - 1e-12) & (t <= win[1] + 1e-12)):
            raise AnalysisError(f'{run.name}: window [{win[0]:g}, {win[1]:g}] s holds no sample '
                                f'(run spans [{t[0]:g}, {t[-1]:g}] s)')
    w = run.w
    if w is None:
        w = np.zeros((t.size, run.e1.shape[1]))
    e1, e2 = run.e1, run.e2
    good = np.all(np.isfinite(e1), axis=1) & np.all(np.isfinite(e2), axis=1)
    if not np.all(good):
        notes.append(f'{int(np.count_nonzero(~good))} samples without tracking error dropped')
    if np.count_nonzero(good) < 2:
        raise AnalysisError(f'{run.name}: fewer than 2 samples with a finite tracking error'
                            + (f' (plant diverged at t = {run.diverged_at:.6g} s)'
                               if run.diverged_at is not None else ''))
    u = np.where(np.isfinite(run.u), run.u, np.nan)
    z2 = np.sum(e1 ** 2, axis=1) + np.sum(e2 ** 2, axis=1)
    w2 = np.sum(w ** 2, axis=1)
    # integrate over time since the first stamp: wall-clock stamps (~1.7e9 s, a robot's) have
    # a resolution of 2.4e-7 s as doubles, 2.4e-4 of a 1 ms period; sim stamps start at 0
    ti = t if run.t_ns[0] == 0 else (run.t_ns - run.t_ns[0]) * 1e-9
    iz = run.iz if run.iz is not None else cumulative_trapezoid(np.where(good, z2, 0.0), ti)
    iw = run.iw if run.iw is not None else cumulative_held(np.where(np.isfinite(w2), w2, 0.0), ti)
    law = None
    gamma = None
    label = run.name
    law_name = '?'
    if run.controller_params is not None:
        try:
            law = build_law(run.controller_params)
            gamma = law.gamma
            label = law_label(run.controller_params)
            law_name = law.name
        except Exception as exc:  # noqa: BLE001 - report, keep the other metrics
            notes.append(f'controller parameters do not rebuild a law: {exc}')
    else:
        notes.append('no controller_parameters in metadata: no law, no residual')
    uu = u[good]
    if not np.all(np.isfinite(uu)):
        notes.append('effort metrics over the samples with a command only')
        uu = np.where(np.isfinite(uu), uu, 0.0)
    m = compute_metrics(t[good], e1[good], e2[good], uu, w[good], window=win, gamma=gamma,
                        iz=iz[good], iw=iw[good])
    a = Analysis(name=run.name, label=label, law=law_name, model=run.model, metrics=m,
                 samples=int(t.size), run=run, iz=iz, iw=iw, joints=tuple(run.joints),
                 robot=run.robot)
    if run.w is None:
        notes.append('no disturbance topic: L2 ratio undefined (w taken as 0)')
    if law is not None:
        r, v0, segs, why = _residual(run, law, iz, iw)
        notes.extend(x for x in run.notes if x not in notes)   # e.g. the estimate resets
        a.segments = segs
        changed = [sg for sg in segs[1:] if 'error' not in sg]
        if changed:
            last = changed[-1]
            gains = last['label'].split(' ', 1)[1] if ' ' in last['label'] else last['label']
            a.label += f" → {gains} at {last['t_start']:.3g} s"
        if r is not None:
            m.residual = r
            m.v0 = v0
            m.residual_max = float(np.nanmax(r))
            m.residual_final = float(r[np.flatnonzero(np.isfinite(r))[-1]])
            a.residual_tolerance = RESIDUAL_TOLERANCE * max(v0, 1.0)
            a.residual_ok = bool(m.residual_max <= a.residual_tolerance)
        else:
            a.residual_note = why
    a.estimates, a.est_error_series = _estimate_report(run)
    if a.estimates is not None and getattr(law, 'urdf', False):
        a.torque_error_series = _model_torque_error(run, law)
        if a.torque_error_series is not None:
            a.estimates['model_torque_error'] = _torque_error_report(t, a.torque_error_series, win)
        a.estimates['mass_ratio_final'] = {
            lab[:-2]: a.estimates['final'][lab] / a.estimates['true'][lab]
            for lab in a.estimates['final'] if lab.endswith('.m') and a.estimates['true'][lab]}
        a.estimates['consistency'] = _consistency_report(run, law)
    a.rejected_inputs, a.rejected_by_source = _rejected(run)
    a.rate = _rate_report(run)
    a.loop = _loop_report(run)
    a.diverged_at = run.diverged_at
    a.recorder_losses = run.recorder_losses
    a.notes = notes
    return a


def _cut(run, keep):
    """The Run restricted to the samples ``keep`` (a prefix: before a divergence)."""
    import dataclasses
    changes = {}
    for f in dataclasses.fields(run):
        v = getattr(run, f.name)
        if isinstance(v, np.ndarray) and v.shape[:1] == keep.shape:
            changes[f.name] = v[keep]
    changes['gain_changes'] = [(k, c) for k, c in run.gain_changes if k < np.count_nonzero(keep)]
    return dataclasses.replace(run, **changes)


# ------------------------------------------------------------------------------------ table

def _fmt(v, spec='{:.4g}'):
    if v is None:
        return '-'
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple)):
        return ' / '.join(_fmt(x, spec) for x in v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return 'nan'
    if math.isinf(f):
        return 'inf'
    return spec.format(f)


def compact_names(names):
    """Joint names for a table cell: ``panda_joint1..7`` for names that differ only by a
    trailing run of consecutive integers, else the names joined by ', '."""
    names = list(names)
    if len(names) > 2:
        import re
        parts = [re.fullmatch(r'(.*?)(\d+)', nm) for nm in names]
        if all(parts) and len({m.group(1) for m in parts}) == 1:
            nums = [int(m.group(2)) for m in parts]
            if nums == list(range(nums[0], nums[0] + len(nums))):
                return f'{parts[0].group(1)}{nums[0]}..{nums[-1]}'
    return ', '.join(names)


def table_rows(analyses):
    """[(row title, [cell per analysis])]: the rows of the comparison table."""
    def row(title, fn):
        cells = []
        for a in analyses:
            try:
                cells.append(fn(a))
            except Exception:  # noqa: BLE001 - a missing quantity is '-'
                cells.append('-')
        return title, cells

    def w(a):
        return f'[{a.metrics.window[0]:g}, {a.metrics.window[1]:g}] s'

    def resid(a):
        m = a.metrics
        if m.residual_max is None:
            return 'n/a' + (f' ({a.residual_note})' if a.residual_note else '')
        verdict = 'ok' if a.residual_ok else 'VIOLATED'
        return f'{m.residual_max:+.3e} {verdict}'

    def est(a, key, spec='{:.4g}'):
        return _fmt(a.estimates[key], spec) if a.estimates else '-'

    def conv(a):
        if not a.estimates:
            return '-'
        tc = a.estimates['convergence_time']
        return 'not converged' if tc is None else f'{tc:.3g} s'

    def conv_th1(a):
        g = (a.estimates or {}).get('groups', {}).get('th1')
        if not g:
            return '-'
        tc = g['convergence_time']
        return f"{g['error_final_rel']:.3g} / " + ('not converged' if tc is None else f'{tc:.3g} s')

    def rejected(a):
        if a.rejected_inputs is None:
            return '-'
        parts = ', '.join(f'{k} {v}' for k, v in (a.rejected_by_source or {}).items())
        return f'{a.rejected_inputs} ({parts})' if parts else str(a.rejected_inputs)

    def compute(a):
        d = (a.rate or {}).get('diagnostics', {}).get('controller', {})
        if 'compute_time_mean_us' not in d:
            return '-'
        return f"{d['compute_time_mean_us']:.1f} / {d.get('compute_time_max_us', float('nan')):.1f}"

    def missing_topics(a):
        miss = [t for t in a.run.missing
                if not (t == 'controller/parameter_estimates' and a.law in NO_ESTIMATES)]
        # an offline run has no node diagnostics and no parameter changes: not a defect
        optional = [t for t in miss if t in ('/diagnostics', '/parameter_events')]
        required = [t for t in miss if t not in optional]
        text = ', '.join(required) or 'none'
        return text + (f" (optional, absent: {', '.join(optional)})" if optional else '')

    def rate(a, key, spec='{:.1f}'):
        return _fmt((a.rate or {}).get(key), spec)

    def answered(a):
        lp = a.loop
        if not lp:
            return '-'
        return f"{lp['answered']} / {lp['states']} ({lp['answered_share']:.1%}; {lp['skipped']} skipped)"

    def lag(a):
        lp = a.loop
        if not lp or 'lag_p50' not in lp:
            return '-'
        hist = ' '.join(f'{k}:{v}' for k, v in lp['lag_hist'].items())
        return (f"{lp['lag_p50']:.0f} / {lp['lag_p99']:.0f} / {lp['lag_max']}  [{hist}"
                + (f"; unknown {lp['lag_unknown']}" if lp['lag_unknown'] else '') + ']')

    def joints(a):
        return compact_names(a.joints) if a.model == 'urdf' else '-'

    def torque_error(a):
        te = (a.estimates or {}).get('model_torque_error')
        return _fmt([te['norm_initial'], te['norm_rms_window']]) if te else '-'

    def consistency(a):
        c = (a.estimates or {}).get('consistency')
        if not c:
            return '-'
        return f"{100 * c['inconsistent_any']:.3g} % / {min(c['min_eigenvalue'].values()):.3g}"

    two = all(len(a.joints) == 2 for a in analyses)
    per_joint = '(j1 / j2)' if two else '(per joint, order of joints)'
    rows = [
        row('plant diverged at [s]', lambda a: '-' if a.diverged_at is None else f'{a.diverged_at:.6g}'),
        row('law', lambda a: a.label),
        row('model', lambda a: a.model_text),
        row('joints', joints),
        row('samples / duration [s]', lambda a: f'{a.samples} / {a.metrics.duration:g}'),
        row('window', w),
        row(f'e1 rms all [rad] {per_joint}', lambda a: _fmt(a.metrics.e1_rms)),
        row('e1 max all [rad]', lambda a: _fmt(a.metrics.e1_max)),
        row('e1 rms window [rad]', lambda a: _fmt(a.metrics.e1_rms_window)),
        row('e1 max window [rad]', lambda a: _fmt(a.metrics.e1_max_window)),
        row('e2 rms all [rad/s]', lambda a: _fmt(a.metrics.e2_rms)),
        row('e2 max all [rad/s]', lambda a: _fmt(a.metrics.e2_max)),
        row('e2 rms window [rad/s]', lambda a: _fmt(a.metrics.e2_rms_window)),
        row('e2 max window [rad/s]', lambda a: _fmt(a.metrics.e2_max_window)),
        row('|e1| rms / max window [rad]',
            lambda a: _fmt([a.metrics.e1_norm_rms_window, a.metrics.e1_norm_max_window])),
        row('effort rms [N m]', lambda a: _fmt(a.metrics.effort_rms)),
        row('effort peak [N m]', lambda a: _fmt(a.metrics.effort_peak)),
        row('L2 ratio ||z||/||w||', lambda a: _fmt(a.metrics.l2_ratio)),
        row('int|z|^2 / int|w|^2', lambda a: _fmt([a.metrics.int_z2, a.metrics.int_w2])),
        row('gamma / V(0)', lambda a: _fmt([a.metrics.gamma, a.metrics.v0])),
        row('residual max R(t)', resid),
        row('gain changes (restarts)', lambda a: str(max(len(a.segments) - 1, 0))),
        row('estimate error end |th-theta|', lambda a: est(a, 'error_final')),
        row('  relative to start', lambda a: est(a, 'error_final_rel', '{:.3g}')),
        row(f'  converged to {CONVERGENCE_FRACTION:.0%} at', conv),
        row('  th1 rel. error / conv.', conv_th1),
        row('  model torque error |Y(th-theta)| t0 / rms window [N m]', torque_error),
        row('  samples with a body inconsistent / min eig J(th)', consistency),
        row('rejected inputs', rejected),
        row('states answered', answered),
        row('command lag p50/p99/max [periods]', lag),
        row('diagnostics rate [Hz]', lambda a: ', '.join(
            f'{k} {v:.1f}' for k, v in (a.rate or {}).get('rate_diagnostics_hz', {}).items()) or '-'),
        row('controller compute mean/max [us]', compute),
        row('loop rate stamps [Hz]', lambda a: rate(a, 'rate_stamps_hz')),
        row('loop rate recording [Hz]', lambda a: rate(a, 'rate_log_hz')),
        row('real-time factor', lambda a: rate(a, 'realtime_factor', '{:.3g}')),
        row('topics missing', missing_topics),
        row('samples lost (recorder count)', lambda a: '-' if a.recorder_losses is None else (
            ', '.join(f"{t.strip('/')} {d['lost']}" for t, d in sorted(a.recorder_losses.items())
                      if d.get('lost')) or '0')),
        row('stamp gaps / missing samples',
            lambda a: f"{a.rate.get('stamp_gaps', 0)} / {a.rate.get('missing_samples', 0)}"),
    ]
    optional = {'  th1 rel. error / conv.', 'joints',
                '  model torque error |Y(th-theta)| t0 / rms window [N m]', 'diagnostics rate [Hz]',
                '  samples with a body inconsistent / min eig J(th)', 'controller compute mean/max [us]',
                'plant diverged at [s]', 'states answered', 'command lag p50/p99/max [periods]',
                'samples lost (recorder count)'}
    rows = [r for r in rows if r[0] not in optional or any(c != '-' for c in r[1])]
    return rows


def format_table(analyses, names=None):
    """ONE plain-text table, one column per run."""
    rows = table_rows(analyses)
    heads = names or [a.name for a in analyses]
    w0 = max(len(r[0]) for r in rows)
    widths = [max(len(h), *(len(r[1][i]) for r in rows)) for i, h in enumerate(heads)]
    sep = '  '
    lines = [' ' * w0 + sep + sep.join(h.ljust(wd) for h, wd in zip(heads, widths))]
    lines.append('-' * len(lines[0]))
    for title, cells in rows:
        lines.append(title.ljust(w0) + sep + sep.join(c.ljust(wd) for c, wd in zip(cells, widths)))
    return '\n'.join(line.rstrip() for line in lines)


def markdown_table(analyses, names=None, rows=None):
    """The same table in GitHub markdown (README)."""
    all_rows = table_rows(analyses)
    if rows is not None:
        all_rows = [r for r in all_rows if r[0] in rows]
    heads = names or [a.label for a in analyses]
    out = ['| | ' + ' | '.join(heads) + ' |', '|---|' + '---|' * len(heads)]
    for title, cells in all_rows:
        out.append(f'| {title.strip()} | ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
    return '\n'.join(out)


# ------------------------------------------------------------------------------ from a bag

class BagError(ValueError):
    """A bag cannot be read or analysed; the message names the file."""


def _find_topic(data, name):
    """The bag topic for contract topic ``name``: '/name', else a unique '/<ns>/name'."""
    want = name if name.startswith('/') else '/' + name
    if want in data.series:
        return want
    if name.startswith('/'):
        return None
    hits = [t for t in data.series if t.endswith(want)]
    return hits[0] if len(hits) == 1 else None


def _contract_name(name):
    """'joint_states', '/joint_states', '/diagnostics', 'diagnostics' -> the TOPICS key."""
    for key in (name, name.lstrip('/'), '/' + name.lstrip('/')):
        if key in TOPICS:
            return key
    return None


def parse_topic_map(items):
    """``--topic NAME=BAGTOPIC`` items -> {contract topic: bag topic}; ValueError if malformed."""
    out = {}
    for item in items or ():
        name, sep, bag_topic = str(item).partition('=')
        key = _contract_name(name.strip())
        bag_topic = bag_topic.strip()
        if not sep or not bag_topic or key is None:
            raise ValueError(f"--topic expects NAME=BAGTOPIC with NAME one of "
                             f"{', '.join(TOPICS)}, got {item!r}")
        out[key] = bag_topic if bag_topic.startswith('/') else '/' + bag_topic
    return out


# contract topics found by type (and a look at the content) when not found by name; the
# other JointState topics (reference, tracking_error, estimates) look alike: --topic only
_BY_TYPE = ('joint_states', 'effort_commands', 'disturbance', 'sim/true_parameters',
            '/diagnostics', '/parameter_events')


def _fits(name, series, joints=LINK_JOINTS):
    """Whether a bag series of the right type can be contract topic ``name`` (by content).
    ``joints``: the controlled joints the run's parameters name (None: a URDF run whose
    joints are unknown; then any JointState with the right fields fits)."""
    names = set(getattr(series, 'names', None) or ())
    has = set(joints or ()) <= names and bool(names)
    if name == 'joint_states':
        return has and series.position.size > 0 and series.velocity.size > 0
    if name == 'disturbance':
        return has and series.position.size == 0 and series.effort.size > 0
    if name == 'sim/true_parameters':     # latched, published once (estimates: every step)
        if joints is None or tuple(joints) != LINK_JOINTS:      # URDF: <link>.m, ...
            return any(nm.endswith('.m') for nm in names) and len(series) <= 10
        return {'a1', 'a2', 'a3', 'a4', 'a5'} <= names and len(series) <= 10
    if name == 'effort_commands':
        d = np.asarray(series.data)
        return d.ndim == 2 and d.shape[1] >= 2
    return True


def _resolve_topics(data, topic_map, notes, joints=LINK_JOINTS):
    """{contract topic: bag topic or None}: ``topic_map`` (``--topic``) first, then by name
    ('/name' or a unique '/<ns>/name'), then by type for the topics of ``_BY_TYPE``: the one
    bag topic of that type that no contract topic claimed and whose content fits (a remapped
    ``joint_states``: JointState with joint1 and joint2). Every choice not by name is a note."""
    topic = {}
    for name, bag_topic in (topic_map or {}).items():
        info = data.topics.get(bag_topic)
        if info is None:
            same = sorted(t for t, i in data.topics.items() if i.type == TOPICS[name])
            raise BagError(f"{data.path}: --topic {name}={bag_topic}: no such topic in the bag "
                           f"({TOPICS[name]} topics: {', '.join(same) or 'none'})")
        if info.type != TOPICS[name]:
            raise BagError(f'{data.path}: --topic {name}={bag_topic}: {bag_topic} is '
                           f'{info.type}, not {TOPICS[name]}')
        topic[name] = bag_topic
        if bag_topic != _find_topic(data, name):
            notes.append(f'topic {name} read from {bag_topic} (--topic)')
    claimed = set(topic.values())
    for name in TOPICS:
        if name not in topic:
            t = _find_topic(data, name)
            topic[name] = t if t not in claimed else None
            if topic[name]:
                claimed.add(t)
    for name in _BY_TYPE:
        if topic[name] is not None:
            continue
        # never a topic named like another contract topic (a namespaced reference is no state)
        free = [t for t in data.series
                if t not in claimed and data.topics[t].type == TOPICS[name]
                and not any(t.endswith('/' + o.lstrip('/')) for o in TOPICS if o != name)]
        cand = [t for t in free if _fits(name, data.series[t], joints)]
        if len(cand) == 1:
            topic[name] = cand[0]
            claimed.add(cand[0])
            what = (f" with joints {', '.join(joints)}" if joints else '') \
                if name in ('joint_states', 'disturbance') else ''
            notes.append(f'topic {name} not in the bag by that name: read from {cand[0]}, the '
                         f'only unclaimed {TOPICS[name]} topic{what} (--topic '
                         f'{name}=BAGTOPIC chooses another)')
        elif len(cand) > 1:
            notes.append(f"topic {name} not in the bag by that name and {len(cand)} unclaimed "
                         f"{TOPICS[name]} topics could be it ({', '.join(sorted(cand))}): "
                         f'choose one with --topic {name}=BAGTOPIC')
    return topic


def _columns(series, field_name, names):
    """(N, len(names)) array of one JointState field for the given joint names (NaN: absent)."""
    arr = getattr(series, field_name)
    n = len(series)
    out = np.full((n, len(names)), np.nan)
    if series.names_per_message is None:
        for j, nm in enumerate(names):
            if nm in series.names:
                c = series.names.index(nm)
                if c < arr.shape[1]:
                    out[:, j] = arr[:, c]
        return out
    for i, msg_names in enumerate(series.names_per_message):
        for j, nm in enumerate(names):
            if nm in msg_names:
                c = msg_names.index(nm)
                if c < arr.shape[1]:
                    out[i, j] = arr[i, c]
    return out


def align(master_ns, stamps_ns, values, hold=False):
    """Rows of ``values`` at the master stamps: exact stamp matches (``hold``: the latest at or
    before), NaN elsewhere. Duplicate stamps: the last one recorded wins."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    values = np.asarray(values, dtype=float)
    out = np.full((master_ns.size,) + values.shape[1:], np.nan)
    if stamps_ns.size == 0:
        return out, 0
    order = np.argsort(stamps_ns, kind='stable')
    s = stamps_ns[order]
    idx = np.searchsorted(s, master_ns, side='right') - 1
    valid = idx >= 0
    ic = np.clip(idx, 0, None)
    sel = valid if hold else valid & (s[ic] == master_ns)
    out[sel] = values[order][ic[sel]]
    return out, int(np.count_nonzero(~sel))


def _pair_commands(cmd, applied):
    """Pair the unstamped commands with the states: command i answers one state k_i, in order
    (interfaces.md: exactly one command per state).

    1. Anchors: commands whose torques equal, bit for bit, the torques applied over the
       next period (joint_states effort at k + 1 is u_k, docs/architecture.md), kept while k
       increases.
    2. The commands between two anchors take the states after the first anchor in order;
       before the first anchor and after the last one, in order from it.
    Without usable efforts (no effort field, saturation everywhere) every command is paired
    in order from the first state. A recorder that lost commands therefore does not shift the
    rest. Returns (u (n_states, nu) with NaN where a state has no command, note); nu =
    applied.shape[1], the actuated joints (2, or n of a URDF arm)."""
    n_s, n_c = applied.shape[0], cmd.shape[0]
    nu = applied.shape[1]
    c2 = np.ascontiguousarray(cmd[:, :nu], dtype=np.float64)
    u = np.full((n_s, nu), np.nan)
    anchors_i = np.zeros(0, dtype=np.int64)
    anchors_k = np.zeros(0, dtype=np.int64)
    if n_s > 1 and n_c and np.any(np.isfinite(applied[1:])):
        row = f'V{8 * nu}'                  # one row of nu float64 as one comparable item
        av = np.ascontiguousarray(applied[1:, :nu], dtype=np.float64).view(row).ravel()
        cv = c2.view(row).ravel()
        order = np.argsort(av, kind='stable')
        sa = av[order]
        pos = np.clip(np.searchsorted(sa, cv), 0, sa.size - 1)
        cand = np.where(sa[pos] == cv, order[pos], -1).astype(np.int64)
        prev_max = np.concatenate([[-1], np.maximum.accumulate(cand)[:-1]])
        ok = (cand >= 0) & (cand > prev_max)
        anchors_i, anchors_k = np.flatnonzero(ok), cand[ok]
    idx = np.arange(n_c, dtype=np.int64)
    if anchors_i.size:
        d = _robust_offsets(anchors_k - anchors_i)
        a = np.clip(np.searchsorted(anchors_i, idx, side='right') - 1, 0, None)
        k = idx + d[a]
        valid = (k >= 0) & (k < n_s)
        # a state recorded twice over (offset steps down: states lost): first command wins
        first = np.ones(n_c, dtype=bool)
        first[1:] = k[1:] > np.maximum.accumulate(k)[:-1]
        valid &= first
        offsets = np.unique(d)
    else:
        k = idx
        valid = k < n_s
        offsets = np.zeros(0, dtype=np.int64)
    u[k[valid]] = c2[valid]
    note = ''
    paired = int(np.count_nonzero(valid))
    if offsets.size == 1 and offsets[0] != 0:
        note = (f'effort_commands paired with a shift of {int(offsets[0]):+d} states (the applied '
                'efforts in joint_states match it; recorder started late?)')
    elif offsets.size > 1:
        note = (f'{n_c} effort_commands for {n_s} joint_states, paired by the applied efforts: '
                f'{n_c - paired} commands without a recorded state, {n_s - paired} states '
                'without a recorded command (messages lost by the recorder?)')
    elif n_c != n_s and not anchors_i.size:
        note = f'{n_c} effort_commands for {n_s} joint_states: paired in order from the first'
    return u, note


def _robust_offsets(d, width=501):
    """State-minus-command index offsets of the anchors made piecewise constant.

    A command the sim applied late (realtime mode: it arrived after the next tick) matches a
    later state, so lateness only *adds* to the true offset, for a while; losses by the
    recorder *step* it for good (lost commands or unanswered states: up, lost states: down).
    A grey opening (min then max filter over ``width`` anchors) removes the positive bumps
    narrower than ``width`` and keeps the steps."""
    from scipy.ndimage import grey_opening
    d = np.asarray(d, dtype=np.int64)
    if d.size < 3:
        return d.copy()
    w = min(width, d.size - (1 - d.size % 2))       # odd, <= size
    return grey_opening(d, size=w, mode='nearest')


def _param_value(v):
    """rcl_interfaces/ParameterValue -> Python value (None: not set)."""
    t = int(getattr(v, 'type', 0))
    return {1: lambda: bool(v.bool_value), 2: lambda: int(v.integer_value),
            3: lambda: float(v.double_value), 4: lambda: str(v.string_value),
            5: lambda: list(v.byte_array_value), 6: lambda: [bool(x) for x in v.bool_array_value],
            7: lambda: [int(x) for x in v.integer_array_value],
            8: lambda: [float(x) for x in v.double_array_value],
            9: lambda: [str(x) for x in v.string_array_value]}.get(t, lambda: None)()


OUR_NODES = ('sim', 'controller', 'recorder')


def _fqn(name):
    """'/arm1/controller' of 'arm1/controller/' (a node's or a status's full name)."""
    return '/' + str(name).strip('/')


def run_namespace(custom, topic):
    """(namespace of the graph a bag recorded, '' for the root; strict): our recorder
    stores its own (custom_data ``recorder_namespace``, strict: only the nodes of exactly
    that namespace are the run's); else the namespace of the joint_states topic (a foreign
    recording, which may have remapped topics: not strict)."""
    ns = (custom or {}).get('recorder_namespace')
    if ns is not None:
        return ns.strip('/') and _fqn(ns), True
    t = topic.get('joint_states') or topic.get('controller/tracking_error')
    return (t.rsplit('/', 1)[0] if t and t.startswith('/') else ''), False


def own_node(names, node, ns, strict):
    """The full name among ``names`` (of /parameter_events or /diagnostics, which are global:
    every graph of the domain publishes there) of this run's ``node``: ``<ns>/<node>``; not
    strict and absent, the only name ending in ``/<node>`` (a foreign recording whose topics
    were remapped); else ``<ns>/<node>`` (matches nothing: another graph's node is never this
    run's)."""
    exact = f'{ns}/{node}'
    if strict or exact in names:
        return exact
    cands = sorted({n for n in names if n.split('/')[-1] == node})
    return cands[0] if len(cands) == 1 else exact


def _parameter_events(raw, node='controller', ns=None, strict=False, foreign=None):
    """[(log_ns, stamp_ns, {name: value})] of changed parameters of ``node`` of namespace
    ``ns`` (:func:`own_node`; None: any namespace). The other nodes called ``node`` go into
    the set ``foreign``."""
    out = []
    msgs = list(zip(raw.log_time_ns, raw.decode()))
    names = {_fqn(getattr(m, 'node', '')) for _, m in msgs}
    own = own_node(names, node, ns, strict) if ns is not None else None
    for log, msg in msgs:
        name = _fqn(getattr(msg, 'node', ''))
        if name.split('/')[-1] != node:
            continue
        if own is not None and name != own:
            if foreign is not None:
                foreign.add(name)
            continue
        ch = {p.name: _param_value(p.value) for p in getattr(msg, 'changed_parameters', [])}
        ch = {k: v for k, v in ch.items() if v is not None}
        if ch:
            st = msg.stamp
            out.append((int(log), int(st.sec) * 1_000_000_000 + int(st.nanosec), ch))
    return out


def _diagnostics(raw, ns=None, strict=False, foreign=None):
    """[(log_ns, status name, {key: value})]; with ``ns``, the statuses of another graph's
    sim, controller or recorder (:func:`own_node`) are left out (their names into the set
    ``foreign``)."""
    out = []
    for log, msg in zip(raw.log_time_ns, raw.decode()):
        for st in getattr(msg, 'status', []):
            out.append((int(log), str(st.name), {kv.key: kv.value for kv in st.values}))
    if ns is None:
        return out
    names = {_fqn(name) for _, name, _ in out}
    own = {node: own_node(names, node, ns, strict) for node in OUR_NODES}
    keep = []
    for item in out:
        name = _fqn(item[1])
        node = name.split('/')[-1]
        if node in own and name != own[node]:
            if foreign is not None:
                foreign.add(name)
            continue
        keep.append(item)
    return keep


def _expected_joints(custom):
    """The controlled joints a bag's recorded parameters name, for finding topics by content:
    the two links, or a URDF run's joints (None: a URDF run whose joints are unknown)."""
    quiet = []
    sim_p = _params_of(custom, 'sim', quiet)
    ctrl_p = _params_of(custom, 'controller', quiet)
    if ((sim_p or {}).get('model') or (ctrl_p or {}).get('model')) != 'urdf':
        return LINK_JOINTS
    return _recorded_joints(sim_p, ctrl_p)[0]


def _params_of(custom, node, notes):
    """A node's recorded parameters; for a URDF run from ``urdf_path`` with the URDF text
    recorded next to them (custom_data ``<node>_urdf``) as its robot_description, so the bag
    is analysed with the arm it ran with, wherever the file is now."""
    p = _load_yaml_params(custom.get(f'{node}_parameters'), f'{node}_parameters', notes)
    xml = custom.get(f'{node}_urdf')
    if p is not None and xml and not p.get('robot_description'):
        p['robot_description'] = xml
    return p


def _load_yaml_params(text, what, notes):
    import yaml
    if text is None:
        notes.append(f'no {what} in metadata custom_data')
        return None
    try:
        d = yaml.safe_load(text) if isinstance(text, str) else text
    except yaml.YAMLError as exc:
        notes.append(f'{what} in custom_data is not YAML: {exc}')
        return None
    return P.flatten_params(d) if isinstance(d, dict) else None


def run_from_bag(path, allow_truncated=False, topics=None):
    """Read a bag folder (or .mcap file) into a :class:`Run`; raises BagError naming the file.
    A bag of several runs (stamps that go back: :func:`runs_from_bag`) gives its last run."""
    return runs_from_bag(path, allow_truncated, topics)[-1]


# a timeline goes back (sim restart) when the stamps after the step stay below the old ones
_RESTART_CONFIRM = 3          # samples after the step that must stay below the old timeline
_MAX_BACK_STEPS = 1000        # beyond this the stamps are just unordered: one timeline


def _timeline_cuts(stamps):
    """Indices (into ``stamps``, in recording order) where a new timeline starts: the stamp
    goes back below the current timeline's newest one and the next samples (up to
    ``_RESTART_CONFIRM``) stay below it too. A single stray old stamp is no cut."""
    st = np.asarray(stamps, dtype=np.int64)
    back = np.flatnonzero(st[1:] < st[:-1]) + 1
    if back.size == 0 or back.size > _MAX_BACK_STEPS:
        return []
    cuts = []
    for b in back:
        start = cuts[-1] if cuts else 0
        newest = st[start:b].max()
        nxt = st[b + 1:b + 1 + _RESTART_CONFIRM]
        if st[b] < newest and nxt.size and np.all(nxt < newest):
            cuts.append(int(b))
    return cuts


def _drop_foreign_states(data, topic, notes):
    """The joint_states of another publisher (a probe, a second sim) left out of the run.
    With our controller's stamped commands a state is the loop's when a command answers its
    stamp (as many states as commands answer it), or when its stamp lies between the answered stamps recorded before and after it
    (a state the controller skipped; across a sim restart, beyond either); any other state is
    off the loop's timeline, and the controller rejected it: dropped, with a note. A bag
    without stamped commands is taken as it is."""
    import dataclasses
    js_t, cmd_t = topic.get('joint_states'), topic.get('effort_commands')
    if not js_t or not cmd_t:
        return data
    js, cmd = data[js_t], data[cmd_t]
    ans = getattr(cmd, 'answered_ns', None)
    if ans is None or not len(js):
        return data
    ans = np.asarray(ans, dtype=np.int64)
    ans = ans[ans >= 0]
    if not ans.size:
        return data
    order = np.argsort(js.log_time_ns, kind='stable')
    st = np.asarray(js.stamps_ns, dtype=np.int64)[order]
    n = st.size
    # a stamp answered m times answers the first m states with it (a copy of state 0 by a
    # probe is not answered because the real state 0 was)
    values, counts = np.unique(ans, return_counts=True)
    by_stamp = np.argsort(st, kind='stable')
    s_sorted = st[by_stamp]
    first = np.searchsorted(s_sorted, s_sorted, side='left')
    rank = np.empty(n, dtype=np.int64)
    rank[by_stamp] = np.arange(n) - first
    i = np.minimum(np.searchsorted(values, st), values.size - 1)
    answered = (values[i] == st) & (rank < counts[i])
    if answered.all():
        return data
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(answered, idx, -1))
    nxt = np.minimum.accumulate(np.where(answered, idx, n)[::-1])[::-1]
    lo = np.where(prev >= 0, st[np.maximum(prev, 0)], np.iinfo(np.int64).min)
    hi = np.where(nxt < n, st[np.minimum(nxt, n - 1)], np.iinfo(np.int64).max)
    between = np.where(lo < hi, (st > lo) & (st < hi), (st > lo) | (st < hi))
    ours_sorted = answered | between
    if ours_sorted.all():
        return data
    ours = np.empty(n, bool)
    ours[order] = ours_sorted
    bad = st[~ours_sorted]
    notes.append(f'{bad.size} {js_t} message(s) answered by no command and off the '
                 f'timeline of the controlled loop (another publisher? stamps '
                 f'{bad.min() * 1e-9:.6g} to {bad.max() * 1e-9:.6g} s): ignored')
    return dataclasses.replace(data, series={**data.series, js_t: _slice_series(js, ours)})


def _slice_series(series, mask):
    """The messages ``mask`` of one reader series (any kind)."""
    import dataclasses
    n = len(series)
    idx = np.flatnonzero(mask)
    ch = {}
    for f in dataclasses.fields(series):
        v = getattr(series, f.name)
        if isinstance(v, np.ndarray) and v.shape[:1] == (n,):
            ch[f.name] = v[mask]
        elif f.name in ('payloads', 'names_per_message') and isinstance(v, list) and len(v) == n:
            ch[f.name] = [v[i] for i in idx]
    return dataclasses.replace(series, **ch)


def runs_from_bag(path, allow_truncated=False, topics=None):
    """Read a bag into one :class:`Run` per timeline: [run] normally; a bag whose master
    stamps (joint_states, else tracking_error) go back and continue from there (a sim restart
    mid-recording) holds several runs, named ``<path>#1``, ``#2``, ..., each with the messages
    recorded in its log-time span, and a note saying so. ``topics``: {contract topic: bag
    topic} (``--topic``, :func:`parse_topic_map`)."""
    import dataclasses
    import warnings as _warnings
    from ..bag.reader import BagReadError, BagTruncatedWarning, read_bag
    notes = []
    try:
        with _warnings.catch_warnings():
            _warnings.simplefilter('ignore', BagTruncatedWarning)
            data = read_bag(path)
    except BagReadError as exc:
        raise BagError(str(exc)) from None
    except (OSError, ValueError, KeyError, IndexError, EOFError) as exc:
        raise BagError(f'{path}: cannot read the bag: {type(exc).__name__}: {exc}') from None
    if data.truncated:
        msg = '; '.join(w for w in data.warnings if 'truncated' in w) or f'{path}: truncated'
        if not allow_truncated:
            raise BagError(f'{msg} (use --allow-truncated to analyse the complete part)')
        notes.append(msg)
    for key, infile, used in getattr(data, 'custom_data_conflicts', ()):
        notes.append(f"custom_data['{key}'] of metadata.yaml differs from the in-file rosbag2 "
                     f"metadata record ({data.custom_data_record}){_param_diff(infile, used)}: "
                     'the metadata.yaml value is used')
    topic = _resolve_topics(data, topics, notes, _expected_joints(data.custom_data))
    data = _drop_foreign_states(data, topic, notes)
    missing = [name for name, t in topic.items() if t is None]
    for name in missing:
        if name not in ('/parameter_events', '/diagnostics', 'controller/parameter_estimates'):
            notes.append(f'topic {name} missing')
    master_topic = next((topic[n] for n in ('joint_states', 'controller/tracking_error')
                         if topic[n] and len(data[topic[n]])), None)
    spans = []
    if master_topic is not None:
        master = data[master_topic]
        order = np.argsort(master.log_time_ns, kind='stable')
        cuts = _timeline_cuts(master.stamps_ns[order])
        if cuts:
            log = master.log_time_ns[order].astype(np.int64)
            bounds = [int(log[0]) - 1] + [int((log[c - 1] + log[c]) // 2) + 1 for c in cuts] \
                + [None]
            firsts = [0] + cuts
            spans = [(bounds[i], bounds[i + 1], int(log[firsts[i]]))
                     for i in range(len(firsts))]
    try:
        if not spans:
            run = _run_from_data(path, data, topic, notes)
            run.missing = missing
            return [run]
        events = []
        if topic['/parameter_events']:
            ns, strict = run_namespace(data.custom_data, topic)
            try:
                events = _parameter_events(data[topic['/parameter_events']], ns=ns,
                                           strict=strict)
            except Exception:  # noqa: BLE001 - reported by _run_from_data
                events = []
        runs = []
        k = len(spans)
        base = os.fspath(path)
        for i, (lo, hi, first_log) in enumerate(spans, 1):
            series = {}
            for t, ser in data.series.items():
                lt = np.asarray(ser.log_time_ns, dtype=np.int64)
                mask = np.ones(lt.size, bool) if hi is None else lt < hi
                # the true parameters are latched (sent once): the newest one before the end;
                # the first run also has what was recorded before its first state
                if i > 1 and t != topic['sim/true_parameters']:
                    mask &= lt >= lo
                series[t] = _slice_series(ser, mask)
            sub = dataclasses.replace(data, series=series)
            st = series[master_topic].stamps_ns
            seg_notes = [f'{master_topic} stamps go back {k - 1} time(s) (a sim restart '
                         f'mid-recording?): the bag holds {k} runs, analysed separately as '
                         f'#1..#{k}; this is #{i}, stamps {st.min() * 1e-9:g} to '
                         f'{st.max() * 1e-9:g} s'] + list(notes)
            prior = {}
            for ev_log, _, ch in events:
                if i > 1 and ev_log < first_log:
                    prior.update(ch)
            try:
                run = _run_from_data(path, sub, topic, seg_notes, prior_changes=prior,
                                     first_timeline=i == 1)
            except AnalysisError as exc:
                raise AnalysisError(f'run #{i}: {exc}') from None
            run.name = f'{base}#{i}'
            run.missing = missing
            runs.append(run)
        return runs
    except AnalysisError as exc:
        hints = [n for n in notes if 'could be it' in n]      # ambiguous by type: say so
        raise BagError(f'{path}: {exc}' + (f" ({'; '.join(hints)})" if hints else '')) from None
    except (KeyError, IndexError, ValueError, AttributeError, TypeError) as exc:
        raise BagError(f'{path}: malformed content: {type(exc).__name__}: {exc}') from None


def _param_diff(a, b, limit=4):
    """' (gamma: 0.1 in the record, 0.3 in metadata.yaml)' for two parameter YAML texts."""
    import yaml
    try:
        da = P.flatten_params(yaml.safe_load(a) or {})
        db = P.flatten_params(yaml.safe_load(b) or {})
    except (yaml.YAMLError, AttributeError, TypeError):
        return ''
    if not da or not db:
        return ''
    keys = sorted(k for k in set(da) | set(db) if da.get(k) != db.get(k))
    if not keys:
        return ''
    parts = [f'{k}: {da.get(k, "absent")!r} in the record, {db.get(k, "absent")!r} in '
             'metadata.yaml' for k in keys[:limit]]
    return ' (' + '; '.join(parts) + (f'; {len(keys) - limit} more' if len(keys) > limit else '') + ')'


def _recorded_joints(sim_p, ctrl_p):
    """(controlled joints, robot name) of a URDF run from its recorded parameters alone:
    the ``joints`` parameter, else every movable joint of the recorded URDF (the controller's
    first); (None, None) when neither names them (no parameters, URDF not found)."""
    for p in (ctrl_p, sim_p):
        if p and p.get('joints'):
            return tuple(str(j) for j in p['joints']), None
    from ..model.urdf_model import load_model
    for p in (ctrl_p, sim_p):
        if p and (p.get('robot_description') or p.get('urdf_path')):
            try:
                rb = load_model(p)
            except Exception:  # noqa: BLE001 - unreadable URDF: the caller falls back
                continue
            return tuple(rb.joint_names), rb.name
    return None, None


def _urdf_joints(law, sim_p, ctrl_p, js, notes):
    """(joints, robot) of a URDF run: the rebuilt law's (the controller's URDF and ``joints``,
    command order), else the recorded ``joints`` / URDF, else every joint of joint_states."""
    if getattr(law, 'urdf', False):
        return tuple(law.joint_names), law.robot.name
    joints, robot = _recorded_joints(sim_p, ctrl_p)
    if joints:
        return joints, robot
    if js is not None and js.names:
        notes.append('model urdf without a readable URDF or joints parameter: every joint of '
                     'joint_states taken as controlled')
        return tuple(js.names), None
    raise AnalysisError('model urdf: no joint names (no readable URDF, no joints parameter, no '
                        'joint_states)')


def _reference_origin(ctrl_p, data, topic, t_ns, notes):
    """The stamp [ns] at which the controller's reference time is 0: 0 for ``reference_time:
    stamp`` (the default; simulation time), else (``first_state``: a real robot's wall-clock
    stamps) the first state the controller answered in this run: the earliest state a stamped
    command answers, else the first reference / tracking_error stamp (published for answered
    states only), else the first joint_states stamp. A ``~/reset`` restarts it in the
    controller; a bag does not show that (the residual after a reset is then off)."""
    if (ctrl_p or {}).get('reference_time', 'stamp') != 'first_state' or t_ns.size == 0:
        return 0
    first, how = None, ''
    if topic['effort_commands']:
        a = getattr(data[topic['effort_commands']], 'answered_ns', None)
        if a is not None:
            a = np.asarray(a, dtype=np.int64)
            a = a[np.isin(a, t_ns)]
            if a.size:
                first, how = int(a.min()), 'the first state a stamped command answers'
    for name in ('controller/reference', 'controller/tracking_error'):
        if first is None and topic[name] and len(data[topic[name]]):
            first, how = int(np.min(data[topic[name]].stamps_ns)), f'the first {name} stamp'
    if first is None:
        first, how = int(t_ns[0]), 'the first joint_states stamp'
    notes.append(f'reference_time first_state: the reference runs from t = {first * 1e-9:.9g} s '
                 f'({how})')
    return first


def _run_from_data(path, data, topic, notes, prior_changes=None, first_timeline=True):
    sim_p = _params_of(data.custom_data, 'sim', notes)
    ctrl_p = _params_of(data.custom_data, 'controller', notes)
    if prior_changes and ctrl_p is not None:
        ctrl_p = {**ctrl_p, **prior_changes}
        notes.append(f'controller parameters of this run: the recorded ones with the '
                     f"change(s) of /parameter_events before it ({', '.join(sorted(prior_changes))})")
    js = data[topic['joint_states']] if topic['joint_states'] else None
    te = data[topic['controller/tracking_error']] if topic['controller/tracking_error'] else None
    master = js if js is not None and len(js) else te
    if master is None or len(master) < 2:
        raise AnalysisError('no joint_states (nor tracking_error) samples: nothing to align on')
    # master timeline: sorted unique stamps
    order = np.argsort(master.stamps_ns, kind='stable')
    st = master.stamps_ns[order]
    keep = np.ones(st.size, dtype=bool)
    keep[:-1] = st[1:] != st[:-1]
    dup = int(np.count_nonzero(~keep))
    if dup:
        notes.append(f'{dup} duplicate joint_states stamps (the last one kept)')
    rows = order[keep]
    t_ns = st[keep].astype(np.int64)
    log_ns = master.log_time_ns[rows].astype(np.int64)
    n = t_ns.size
    model = (sim_p or {}).get('model') or (ctrl_p or {}).get('model')
    if model is None and js is not None:
        model = 'elastic_2link' if any(nm.endswith('_motor') for nm in js.names) else 'rigid_2link'
    model = model or 'rigid_2link'
    elastic = model == 'elastic_2link'
    law = law_error = None
    if ctrl_p is not None:
        try:
            law = build_law(ctrl_p)
        except Exception as exc:  # noqa: BLE001 - noted below, the rest is still analysed
            law_error = exc
    joints, robot = LINK_JOINTS, None
    if model == 'urdf':
        joints, robot = _urdf_joints(law, sim_p, ctrl_p, js, notes)
    nj = len(joints)
    nx = 8 if elastic else 2 * nj
    x = np.full((n, nx), np.nan)
    applied = np.full((n, nj), np.nan)
    if js is not None and master is js:
        act = MOTOR_JOINTS if elastic else joints
        pos = _columns(js, 'position', joints)[rows]
        vel = _columns(js, 'velocity', joints)[rows]
        x[:, 0:nj], x[:, nj:2 * nj] = pos, vel
        if elastic:
            x[:, 4:6] = _columns(js, 'position', MOTOR_JOINTS)[rows]
            x[:, 6:8] = _columns(js, 'velocity', MOTOR_JOINTS)[rows]
        applied = _columns(js, 'effort', act)[rows]
        recorded = [a for a in (js.position, js.velocity) if a.size]
        if recorded and not any(np.isfinite(a).any() for a in recorded):
            raise AnalysisError('joint_states hold no finite position or velocity (all NaN/inf): '
                                'nothing to analyse')
        if not np.all(np.isfinite(x)):
            notes.append('joint_states lacks some joints/fields of the state')
    elif js is None:
        notes.append('timeline from tracking_error stamps (no joint_states)')
    if law_error is not None:
        notes.append(f'controller_parameters do not rebuild a law: {law_error}')
    origin_ns = _reference_origin(ctrl_p, data, topic, t_ns, notes)
    # tracking errors: recorded, else from the reference, else from the law's trajectory
    e1 = e2 = None
    if te is not None:
        p, miss = align(t_ns, te.stamps_ns, _columns(te, 'position', joints))
        v, _ = align(t_ns, te.stamps_ns, _columns(te, 'velocity', joints))
        if miss < n:
            e1, e2 = p, v
            if miss:
                notes.append(f'tracking_error missing at {miss} of {n} stamps')
    ref = None
    if topic['controller/reference']:
        rs = data[topic['controller/reference']]
        rp, miss = align(t_ns, rs.stamps_ns, _columns(rs, 'position', joints))
        rv, _ = align(t_ns, rs.stamps_ns, _columns(rs, 'velocity', joints))
        if miss < n:
            ref = (rp, rv)
    if e1 is None or np.any(~np.isfinite(e1)):
        if law is not None and (ref is None or not np.all(np.isfinite(ref[0]))):
            # the controller's own reference, t = t_ns * 1e-9 exactly as it evaluates it: also
            # at the states it skipped (answered a newer one), which have no recorded reference
            r5 = law.trajectory.eval_many((t_ns - origin_ns) * 1e-9)
            if ref is None:
                notes.append('reference rebuilt from the controller trajectory parameters')
                ref = (r5[:, 0], r5[:, 1])
            else:
                ref = (np.where(np.isfinite(ref[0]), ref[0], r5[:, 0]),
                       np.where(np.isfinite(ref[1]), ref[1], r5[:, 1]))
        if ref is not None and np.any(np.isfinite(x[:, 0])):
            c1, c2 = x[:, 0:nj] - ref[0], x[:, nj:2 * nj] - ref[1]
            if e1 is None:
                e1, e2 = c1, c2
                notes.append('tracking errors computed from joint_states and the reference')
            else:
                bad = ~np.isfinite(e1)
                e1[bad], e2[bad] = c1[bad], c2[bad]
    if e1 is None:
        raise AnalysisError('neither tracking_error nor (joint_states and a reference): '
                            'no tracking error to score')
    # commands: by the stamp of the state they answer when they carry it, else in order
    answered = None
    if topic['effort_commands']:
        ec = data[topic['effort_commands']]
        cmd = np.asarray(ec.data, dtype=float)
        if cmd.ndim != 2 or cmd.shape[1] < nj:
            notes.append(f'effort_commands do not carry {nj} torques: ignored')
            u = np.full((n, nj), np.nan)
        elif getattr(ec, 'answered_ns', None) is not None:
            u, answered, note = _pair_by_stamp(cmd, ec.answered_ns, t_ns, nj)
            if note:
                notes.append(note)
        else:
            u, note = _pair_commands(cmd, applied)
            if note:
                notes.append(note)
    else:
        u = np.full((n, nj), np.nan)
    if np.any(~np.isfinite(u)) and np.any(np.isfinite(applied)):
        nxt = np.vstack([applied[1:], applied[-1:]])       # applied over [t_k, t_k+1) = u_k
        fill = ~np.isfinite(u) & np.isfinite(nxt)
        if np.any(fill):
            u[fill] = nxt[fill]
            notes.append(f'{int(np.count_nonzero(np.any(fill, axis=1)))} commands taken from the '
                         'applied joint efforts')
    # disturbance
    w = None
    if topic['disturbance']:
        ds = data[topic['disturbance']]
        names = LINK_JOINTS + MOTOR_JOINTS if elastic else joints
        w, miss = align(t_ns, ds.stamps_ns, _columns(ds, 'effort', names))
        if miss:
            notes.append(f'disturbance missing at {miss} of {n} stamps (taken as 0 there)')
            w = np.where(np.isfinite(w), w, 0.0)
    # estimates (held between samples when decimated)
    thhat, labels, est_exact = None, (), None
    if topic['controller/parameter_estimates']:
        es = data[topic['controller/parameter_estimates']]
        if len(es):
            labels = tuple(es.names)
            vals = _columns(es, 'position', list(labels))
            thhat, miss = align(t_ns, es.stamps_ns, vals, hold=True)
            exact_vals, held = align(t_ns, es.stamps_ns, vals)
            before = t_ns < np.min(es.stamps_ns)
            if before.any() and law is not None and law.n_estimates and (
                    first_timeline or (ctrl_p or {}).get('restart_estimates') == 'initial'):
                # states the controller did not answer before its first answer (a realtime
                # start, the newest state wins): its estimates were thhat0 there, exactly
                th0 = dict(zip(law.labels, law.thhat0))
                row = np.array([th0.get(lab, np.nan) for lab in labels])
                thhat[before] = row
                exact_vals[before] = row
                held -= int(np.count_nonzero(before))
                notes.append(f'estimates before the controller\'s first answer ({int(before.sum())} '
                             'stamps): its initial estimates thhat0')
            if held:
                est_exact = np.all(np.isfinite(exact_vals), axis=1)
                notes.append(f'estimates held between samples at {held} of {n} stamps '
                             '(decimated publishing): the residual is evaluated at the '
                             f'{int(np.count_nonzero(est_exact))} samples with estimates')
    elif law is not None and law.n_estimates:
        notes.append('law adapts but controller/parameter_estimates is not recorded')
    true = None
    if topic['sim/true_parameters']:
        tp = data[topic['sim/true_parameters']]
        if len(tp):
            true = dict(zip(tp.names, np.asarray(tp.position[-1], dtype=float).tolist()))
    gain_changes = []
    ns, strict = run_namespace(data.custom_data, topic)
    foreign = set()
    if topic['/parameter_events']:
        try:
            events = _parameter_events(data[topic['/parameter_events']], ns=ns, strict=strict,
                                       foreign=foreign)
        except Exception as exc:  # noqa: BLE001 - a broken event stream must not hide the rest
            notes.append(f'/parameter_events not decodable: {exc}')
            events = []
        order_log = np.maximum.accumulate(log_ns)
        pub = getattr(master, 'publish_time_ns', None)
        order_pub = None
        if pub is not None and len(pub) == len(master.log_time_ns):
            pub = np.asarray(pub, dtype=np.int64)[rows]
            if pub.size and np.all(pub > 0):
                order_pub = np.maximum.accumulate(pub)
        for ev_log, ev_stamp, ch in events:
            k = int(np.searchsorted(order_log, ev_log, side='left'))
            if k >= n and order_pub is not None and 0 < ev_stamp <= order_pub[-1]:
                # logged after the last sample: the recorder fell behind on one topic more
                # than on the other; placed by when the change was made (the event's stamp)
                # among the samples' publish times instead
                k = int(np.searchsorted(order_pub, ev_stamp, side='left'))
            if k < n:
                gain_changes.append((k, ch))
        if gain_changes:
            notes.append(f'{len(gain_changes)} controller parameter change(s) in /parameter_events')
    diags = []
    if topic['/diagnostics']:
        try:
            diags = _diagnostics(data[topic['/diagnostics']], ns, strict, foreign)
        except Exception as exc:  # noqa: BLE001
            notes.append(f'/diagnostics not decodable: {exc}')
    if foreign:
        notes.append(f"/parameter_events and /diagnostics of other graphs' nodes ignored "
                     f"({', '.join(sorted(foreign))}): this run's are {ns or ''}/sim, "
                     f"{ns or ''}/controller")
    run = Run(name=os.fspath(path), t_ns=t_ns, model=model, x=x, e1=e1, e2=e2, u=u, w=w,
              thhat=thhat, labels=labels, true=true, sim_params=sim_p, controller_params=ctrl_p,
              gain_changes=gain_changes, log_ns=log_ns, diagnostics=diags, notes=notes,
              est_exact=est_exact, answered=answered, applied=applied, joints=tuple(joints),
              robot=robot, ref_origin_ns=origin_ns)
    run.recorder_losses = _recorder_losses(data.custom_data, notes)
    run.diverged_at, why = _divergence(run)
    if run.diverged_at is not None:
        notes.insert(0, f'plant diverged at t = {run.diverged_at:.6g} s ({why}): metrics cover '
                        'the run up to there')
    return run


def _recorder_losses(custom, notes):
    """The recorder's own count of lost samples (custom_data ``recorder_losses``, from the
    publishers' sequence numbers) and its warnings (a topic published with another type)."""
    import yaml
    warn = custom.get('recorder_warnings')
    if warn:
        try:
            for topic, text in (yaml.safe_load(warn) or {}).items():
                notes.append(f'topic {topic} not recorded: {text}')
        except yaml.YAMLError:
            pass
    text = custom.get('recorder_losses')
    if not text:
        return None
    try:
        losses = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        return None
    lost = {t: int(d.get('lost', 0)) for t, d in losses.items() if isinstance(d, dict)}
    if any(lost.values()):
        parts = ', '.join(f'{t} {n}' for t, n in sorted(lost.items()) if n)
        notes.insert(0, f'THE RECORDER LOST {sum(lost.values())} SAMPLES ({parts}): the '
                        'metrics and the residual are computed over the samples recorded only')
    return losses


def _pair_by_stamp(cmd, answered_ns, t_ns, nu=2):
    """Exact pairing of stamped commands (bag.cdr.CommandEncoder): command i answers the state
    stamped answered_ns[i]; -1 answers no state (the controller's lost-state commands), -2 is a
    stop command (deactivate, shutdown). Returns
    (u (n, nu) with NaN at the states no command answers, answered (n,) bool, note); ``nu``
    actuated joints (2, or n of a URDF arm)."""
    n = t_ns.size
    u = np.full((n, nu), np.nan)
    a = np.asarray(answered_ns, dtype=np.int64)
    valid = a >= 0
    k = np.searchsorted(t_ns, a)
    kc = np.clip(k, 0, max(n - 1, 0))
    hit = valid & (k < n) & (t_ns[kc] == a)
    u[kc[hit]] = cmd[hit, :nu]
    answered = np.zeros(n, dtype=bool)
    answered[kc[hit]] = True
    parts = []
    unknown = int(np.count_nonzero(valid & ~hit))
    if unknown:
        parts.append(f'{unknown} commands answer a state that is not in the bag')
    watchdog = int(np.count_nonzero(a == -1))
    if watchdog:
        parts.append(f'{watchdog} watchdog commands (lost state: zero or gravity effort, '
                     'answering no state)')
    stops = int(np.count_nonzero(a == -2))
    if stops:
        parts.append(f'{stops} stop commands (deactivate or shutdown: stop_behavior)')
    skipped = n - int(np.count_nonzero(answered))
    if skipped:
        parts.append(f'{skipped} of {n} states ({skipped / n:.1%}) not answered: skipped by the '
                     'controller (it answers the newest state) or their command was lost; '
                     'their effort is the one the sim applied')
    return u, answered, '; '.join(parts)


def _divergence(run):
    """(t, reason) of a plant divergence: the sim's diagnostics (``diverged_at_s``), else the
    first non-finite state; (None, '') for a sound run."""
    for _, status, kv in run.diagnostics:
        if _short(status) == 'sim' and _isnum(kv.get('diverged_at_s')):
            return float(kv['diverged_at_s']), 'reported by the sim'
    bad = ~np.all(np.isfinite(run.x), axis=1) if run.x.size else np.zeros(0, bool)
    # a complete state first: a bag that lacks a field everywhere (no velocities) has not diverged
    if run.x.size and np.any(~bad) and np.any(bad):
        first_good = int(np.argmax(~bad))
        later = np.flatnonzero(bad[first_good:])
        if later.size:
            return float(run.t[first_good + later[0]]), 'non-finite state in joint_states'
    return None, ''


def analyze_bag_runs(path, window=None, allow_truncated=False, topics=None):
    """runs_from_bag + analyze: one Analysis per run of the bag (a sim restart mid-recording
    gives several, named ``<path>#1``, ...); raises BagError naming the file."""
    out = []
    for run in runs_from_bag(path, allow_truncated=allow_truncated, topics=topics):
        try:
            out.append(analyze(run, window))
        except AnalysisError as exc:
            raise BagError(f'{path}: {exc}') from None
    return out


def analyze_bag(path, window=None, allow_truncated=False, topics=None):
    """run_from_bag + analyze; raises BagError naming the file. A bag of several runs
    gives the analysis of its last one (``analyze_bag_runs`` gives all)."""
    return analyze_bag_runs(path, window, allow_truncated, topics)[-1]


def print_bag_summary(path, out=print, window=None):
    """The run_experiment summary (metrics.format_summary) of a recorded bag, plus notes."""
    a = analyze_bag(path, window)
    out(a.summary())
    for note in a.notes:
        out(f'  note: {note}')
    if a.residual_note:
        out(f'  note: no dissipation residual: {a.residual_note}')
    return a
