"""Margins of the URDF-arm configs (issue 11): the numbers behind the gains of
config/paper_rigid_urdf.yaml, config/ur5e.yaml and config/panda.yaml (docs/urdf-arms.md,
control-law.md §7.4).

    .venv/bin/python bench/urdf_margins.py [CONFIG ...] [--quick]

For each config it prints

* the reference: joint range against the URDF limits, peak |qd'| against the velocity limits,
  the smallest singular value of the tool Jacobian (6 x n) and the gravity torque at the
  reference's centre (what the disturbance amplitudes are scaled to);
* the sampled velocity loop: b_min = the smallest eigenvalue of B (the sim's, with its armature) over the reference,
  b_eff,i = min over the reference of 1 / (B^-1)_ii (the inertia joint i sees when the other
  joints move freely), the law's Kd_i = 1/(4 gamma^2) + alpha3_i + 1 and Kp_i, and
  max_t lambda_max(B(qd)^-1 Kd) dt, the velocity-loop pole's distance from 1 (a diagonal Kd
  acts through the *coupled* inertia, so this, not Kd_i dt / B_ii, is the number to keep
  small; target <= 0.3: with two periods of delay the scalar loop v+ = v - k v(-2) has its
  slowest root at |z| = 0.81 for k = 0.3 and is unstable beyond k = 0.618);
* the adaptation: the eigenvalues of the closed loop linearised about the reference with the
  time frozen (state e1, r, Gamma^-1/2 thtilde; §1.4's storage metric); an *adaptation mode*
  is one with at least 30 % of its storage in the estimates (oscillatory exchange modes carry
  about half); the fastest over 21 times in [0, 10] s is printed;
* closed-loop runs, sampled at rate_hz: the config as it is (experiment.run_offline, i.e.
  what ``run_experiment --offline`` prints), with substeps 4 instead of 1, with the command
  applied 1 and 2 periods late (what the realtime graph adds; zero effort before the first
  command arrives), laws slotine_li and pd on the same scenario, and both Theorem 1 and
  Slotine-Li under the worst-case disturbance w* = -r / (2 gamma^2) of (I1) in [1, 9] s (a
  state feedback, so not one of the sim's profiles): Theorem 1's residual stays <= 0 under
  any w, Slotine-Li's need not.

The delayed and worst-case loops are simulate.simulate_stepwise with its ``delay`` and ``w_of``
(with delay 0 and the config's disturbance the result equals simulate, checked below).
Takes about 40 s for the three configs (--quick: the config runs only).
"""

import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from robot_hinf_control.simulation import experiment as E  # noqa: E402
from robot_hinf_control.model.disturbance import window  # noqa: E402
from robot_hinf_control.control.laws import make_law  # noqa: E402
from robot_hinf_control.model.plant import make_plant  # noqa: E402
from robot_hinf_control.simulation.simulate import sample_times_ns, simulate, simulate_stepwise  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = ('config/paper_rigid_urdf.yaml', 'config/ur5e.yaml', 'config/panda.yaml')
TOOL_FRAMES = ('tool0', 'panda_hand_tcp', 'link2')


def build(config, overrides=None, duration=None):
    cfg = E.merge(E.load_config(config), overrides)
    sim_p, ctrl_p = E.resolved(cfg, duration)
    return make_plant(sim_p), make_law(ctrl_p), sim_p


def run_loop(plant, law, duration, delay=0, worst_case=None):
    """simulate.simulate_stepwise with the command applied ``delay`` periods late and, with
    worst_case = (t0, t1), w = w* = -r/(2 gamma^2) in that window instead of the sim's profile."""
    w_of = None
    if worst_case is not None:
        nj = law.n
        a2 = law.params['alpha2']
        t_ns = sample_times_ns(duration, plant.period_ns)
        win = window(t_ns * 1e-9, *worst_case)

        def w_of(k, x, ref_k):
            r = (x[nj : 2 * nj] - ref_k[1]) + a2 * (x[:nj] - ref_k[0])
            return -r / (2.0 * law.gamma**2) * win[k]

    return simulate_stepwise(plant, law, duration, delay=delay, w_of=w_of)


def reference_checks(law, times):
    """Joint range, velocity, Jacobian conditioning and gravity along the reference."""
    import pinocchio as pin

    rb = law.robot
    refs = law.trajectory.eval_many(times)
    md, d = rb.model, rb.data
    fid = next((md.getFrameId(f) for f in TOOL_FRAMES if md.existFrame(f)), md.nframes - 1)
    svmin = np.inf
    for k in range(times.size):
        qp = np.zeros(md.nq)
        qp[rb.index] = refs[k, 0]
        pin.computeJointJacobians(md, d, qp)
        pin.updateFramePlacements(md, d)
        jac = pin.getFrameJacobian(md, d, fid, pin.LOCAL_WORLD_ALIGNED)[:, rb.index]
        svmin = min(svmin, np.linalg.svd(jac, compute_uv=False)[min(jac.shape) - 1])
    q = refs[:, 0]
    margin = np.minimum(q.min(0) - rb.lower, rb.upper - q.max(0))
    centre = law.trajectory.offset if hasattr(law.trajectory, 'offset') else q.mean(0)
    return dict(
        q_min=q.min(0),
        q_max=q.max(0),
        limit_margin=margin,
        vel_ratio=np.abs(refs[:, 1]).max(0) / rb.velocity_limit,
        jac_svmin=svmin,
        frame=md.frames[fid].name,
        g_centre=rb.gravity(np.asarray(centre)),
    )


def velocity_loop(law, times, dt, plant=None):
    """B is the plant's (the sim's: with its armature, which the velocity loop acts through);
    the controller's model where no plant is given."""
    rb = (plant or law).robot
    kw = 0.25 / law.gamma**2
    kd = law.kd if law.name == 'pd' else kw + 1.0 + law.alpha3
    kp = law.kp if law.name == 'pd' else law.alpha2 * (kw + law.alpha3) + law.beta1 - law.alpha2
    bmin, worst, beff = np.inf, 0.0, np.full(law.n, np.inf)
    for t in times:
        b = rb.inertia(law.reference(t)[0])
        li = np.linalg.inv(np.linalg.cholesky(b))
        worst = max(worst, np.linalg.eigvalsh(li @ np.diag(kd) @ li.T)[-1])
        bmin = min(bmin, np.linalg.eigvalsh(b)[0])
        beff = np.minimum(beff, 1.0 / np.diag(np.linalg.inv(b)))
    floor = (1.0 + kw) * dt / bmin if law.name != 'pd' else np.nan
    return dict(
        kd=kd, kp=kp, b_min=bmin, b_eff=beff, ratio=worst * dt, ratio_diag=np.max(kd * dt / beff), floor=floor
    )


def adaptation_modes(law, t, plant=None):
    """(spectral radius, fastest adaptation mode) of the frozen linearisation at time t (B, C
    the plant's, with its armature; Y the controller's, with its armature columns)."""
    n, rb = law.n, law.robot
    pb = (plant or law).robot
    ref = law.reference(t)
    q, qd, qdd = ref[0], ref[1], ref[2]
    y = rb.regressor(q, qd, qd, qdd)
    b, c = pb.inertia(q), pb.coriolis(q, qd)
    kw = 0.25 / law.gamma**2
    sg = np.sqrt(law.adapt)
    p = y.shape[1]
    bi = np.linalg.inv(b)
    a = np.zeros((2 * n + p, 2 * n + p))
    a[:n, :n] = -law.alpha2 * np.eye(n)
    a[:n, n : 2 * n] = np.eye(n)
    a[n : 2 * n, :n] = -bi * (law.beta1 - 2 * law.alpha2)
    a[n : 2 * n, n : 2 * n] = -bi @ (np.diag(kw + 1 + law.alpha3) + c)
    a[n : 2 * n, 2 * n :] = bi @ y * sg[None, :]
    a[2 * n :, n : 2 * n] = -(sg[:, None] * y.T)
    lam, vec = np.linalg.eig(a)
    fastest = 0.0
    for i in range(lam.size):
        v = vec[:, i]
        se = law.beta1 * np.vdot(v[:n], v[:n]).real
        sr = np.vdot(v[n : 2 * n], b @ v[n : 2 * n]).real
        sp = np.vdot(v[2 * n :], v[2 * n :]).real
        if sp > 0.3 * (se + sr + sp):
            fastest = max(fastest, abs(lam[i]))
    return float(np.max(np.abs(lam))), fastest


def fmt(v, f='{:.3g}'):
    return '[' + ', '.join(f.format(x) for x in np.atleast_1d(v)) + ']'


def line(tag, m, plant):
    lim = plant.effort_limit
    peak = np.asarray(m.effort_peak)
    res = 'n/a' if m.residual_max is None else f'{m.residual_max:+.2e} (V0 {m.v0:.3g})'
    div = '' if m.diverged_at is None else f'  DIVERGED at {m.diverged_at:.3f} s'
    return (
        f'  {tag:34s} |e1| rms/max [5,10] s {m.e1_norm_rms_window:.5f} / {m.e1_norm_max_window:.5f}'
        f'  residual max {res}  L2 {m.l2_ratio:.4f}  peak/limit max {np.max(peak / lim):.3f}'
        f' (joint {int(np.argmax(peak / lim)) + 1}){div}'
    )


def report(config, quick=False):
    plant, law, sim_p = build(config)
    dt, dur = plant.dt, sim_p['duration']
    print(
        f'== {config}: {law.n} joints {list(law.joint_names)}, {law.n_estimates} estimates, '
        f'{plant.rate_hz:g} Hz, substeps {plant.substeps}, law {law.name}, gamma {law.gamma:g}, '
        f'beta1 {law.beta1:g}, alpha2 {law.alpha2:g}'
    )
    times = np.linspace(0.0, dur, 201)
    rc = reference_checks(law, times)
    print(
        f'  reference: q in {fmt(rc["q_min"])} .. {fmt(rc["q_max"])}; margin to the URDF limits '
        f'{np.min(rc["limit_margin"]):.3g} rad (min); peak |qd\'| / velocity limit '
        f'{np.max(rc["vel_ratio"]):.3f}; min singular value of the {rc["frame"]} Jacobian '
        f'{rc["jac_svmin"]:.3f}'
    )
    print(
        f'  gravity at the reference centre g = {fmt(rc["g_centre"], "{:.3f}")} N m; '
        f'effort limits {fmt(plant.effort_limit, "{:g}")} N m'
    )
    vl = velocity_loop(law, times, dt, plant)
    print(f'  b_min {vl["b_min"]:.4f} kg m^2, b_eff {fmt(vl["b_eff"], "{:.4f}")}')
    print(f'  alpha3 {fmt(law.alpha3)}, Kd {fmt(vl["kd"])}, Kp {fmt(vl["kp"])}')
    print(
        f'  max_t lambda_max(B^-1 Kd) dt = {vl["ratio"]:.3f} (per joint Kd_i dt / b_eff,i <= '
        f'{vl["ratio_diag"]:.3f}; the part every joint gets, (1 + 1/(4 gamma^2)) dt / b_min = '
        f'{vl["floor"]:.3f})'
    )
    gains = law.adapt
    per_kind = gains[:10] if gains.size >= 10 else gains
    rho, ad = zip(*[adaptation_modes(law, t, plant) for t in np.linspace(0.0, dur, 21)])
    print(
        f'  Gamma per kind {fmt(per_kind, "{:g}")}; fastest adaptation mode {max(ad):.1f} rad/s; '
        f'spectral radius x dt {max(rho) * dt:.3f}'
    )
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        _, m, res = E.run_offline(os.path.join(ROOT, config), tmp)
        wall = time.perf_counter() - t0
    print(line('config (run_offline)', m, plant) + f'  [{wall:.1f} s wall]')
    print(
        f'    per joint: e1 rms [5,10] s {fmt(m.e1_rms_window, "{:.4f}")}; '
        f'peak {fmt(m.effort_peak, "{:.3g}")} N m'
    )
    if quick:
        return
    same = run_loop(plant, law, dur)
    assert np.array_equal(same.x, res.x) and np.array_equal(same.u, res.u), 'stepwise != simulate'
    p4, l4, _ = build(config, {'sim': {'substeps': 4}})
    m4 = E.score(simulate(p4, l4, dur), p4, l4)
    print(
        line('substeps 4', m4, p4)
        + f'  (|e1| rms change {m4.e1_norm_rms_window / m.e1_norm_rms_window - 1:+.1e})'
    )
    for d in (1, 2):
        md = E.score(run_loop(plant, law, dur, delay=d), plant, law)
        print(line(f'command {d} period{"s" if d > 1 else ""} late', md, plant))
    for other in ('slotine_li', 'pd'):
        po, lo, _ = build(config, {'controller': {'law': other}})
        print(line(f'law {other}', E.score(simulate(po, lo, dur), po, lo), po))
    if np.any(1.0 + law.alpha3 - 0.25 / law.gamma**2 <= 0):
        print(
            '  (here 1 + alpha3 < 1/(4 gamma^2): w* = -r/(2 gamma^2) is a destabilising feedback for '
            'Theorem 1 too; (I1) lets V grow with the injected energy, and the run saturates)'
        )
    for other in ('adaptive_hinf', 'slotine_li'):
        # the laws as published: w* drives them into saturation, where the node's anti-windup
        # freeze (not part of (I1)) would change what the bound is measured on
        po, lo, _ = build(config, {'controller': {'law': other, 'anti_windup': 'none'}})
        mw = E.score(run_loop(po, lo, dur, worst_case=(1.0, 9.0)), po, lo)
        print(line(f'{other}, worst-case w*', mw, po))


def main():
    args = [a for a in sys.argv[1:] if not a.startswith('--')]
    for config in args or CONFIGS:
        report(config, quick='--quick' in sys.argv)


if __name__ == '__main__':
    main()
