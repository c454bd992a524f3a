"""Joint friction and armature on URDF arms (control-law.md §7.8): the friction and armature
columns keep Y theta exact,
the sim's friction dissipates energy at the rate q'^T tau_f, the identity (I1) holds
pointwise with friction in the plant and in the law, and along a Panda run the analysis'
residual is within tolerance with the columns and violated without them.
"""

import os

import numpy as np
import pytest

from robot_hinf_control.simulation.experiment import load_config, resolved, score
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.model.plant import make_plant
from robot_hinf_control.simulation.simulate import simulate_stepwise

from dissipation import i1_sides, storage_rate
from robot_hinf_control.model.urdf_model import UrdfModel, urdf_xml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANDA = os.path.join(ROOT, 'config', 'panda.yaml')
J7 = tuple(f'panda_joint{i}' for i in range(1, 8))
VS = 0.05
FRICTION = {'friction_viscous': [1.0], 'friction_coulomb': [0.5], 'friction_velocity_scale': VS}


def panda_model(friction):
    return UrdfModel(urdf_xml('', 'panda.urdf'), J7, (0.0, 0.0), 9.81, friction, VS)


def test_friction_columns_keep_the_regressor_exact():
    rb, plain = panda_model(True), panda_model(False)
    n = rb.n
    assert rb.labels[-2 * n :] == tuple(f'{j}.viscous' for j in J7) + tuple(f'{j}.coulomb' for j in J7)
    assert rb.labels[: -2 * n] == plain.labels
    # nominal friction: the URDF's <dynamics damping="0.003" friction="0.0">
    assert np.allclose(rb.theta[-2 * n : -n], 0.003) and np.all(rb.theta[-n:] == 0.0)
    rng = np.random.default_rng(0)
    th = rb.theta.copy()
    fv, fc = rng.uniform(0.1, 2.0, n), rng.uniform(0.1, 1.0, n)
    th[-2 * n :] = np.concatenate([fv, fc])
    for _ in range(3):
        q, qd = rng.uniform(-1, 1, n), rng.uniform(-0.3, 0.3, n)
        s, sd = rng.standard_normal(n), rng.standard_normal(n)
        f = fv * qd + fc * np.tanh(qd / VS)
        want = plain.inertia(q) @ sd + plain.coriolis(q, qd) @ s + plain.gravity(q) + f
        assert np.allclose(rb.regressor(q, qd, s, sd) @ th, want, rtol=0, atol=1e-10)
        # with s = q' it is the plant's torque: RNEA plus friction
        assert np.allclose(
            rb.regressor(q, qd, qd, sd) @ th, plain.inverse_dynamics(q, qd, sd) + f, rtol=0, atol=1e-10
        )
        # B has no friction: the storage function's B r
        assert np.array_equal(rb.inertia_regressor(q, s)[:, -2 * n :], np.zeros((n, 2 * n)))
        assert np.allclose(rb.inertia_regressor(q, s) @ th, plain.inertia(q) @ s, atol=1e-12)


def test_sim_friction_dissipates_energy_at_its_power_and_is_published():
    sim_p, _ = resolved(load_config(PANDA))
    plant = make_plant(dict(sim_p, **FRICTION))
    labels, values = plant.true_parameters()
    lookup = dict(zip(labels, values))
    assert lookup['panda_joint3.viscous'] == 1.0 and lookup['panda_joint3.coulomb'] == 0.5
    assert make_plant(sim_p).true_for(['panda_joint3.viscous', 'panda_joint3.coulomb']).tolist() == [0, 0]
    rng = np.random.default_rng(1)
    n = plant.n
    x = np.concatenate([plant.initial_state()[:n], rng.uniform(-0.5, 0.5, n)])
    u = plant.robot.gravity(x[:n])
    w = np.zeros(n)
    h = 1e-6
    xd = plant.rhs(x, u, w)
    # power balance of kinetic plus potential energy: dE/dt = q'^T u - q'^T tau_f
    e = plant.robot.energy
    de = (e((x + h * xd)[:n], (x + h * xd)[n:]) - e((x - h * xd)[:n], (x - h * xd)[n:])) / (2 * h)
    qd = x[n:]
    tau_f = 1.0 * qd + 0.5 * np.tanh(qd / VS)
    assert abs(de - (qd @ u - qd @ tau_f)) <= 1e-6 * abs(qd @ tau_f)
    assert qd @ tau_f > 0


@pytest.mark.parametrize('geometry', ['euclidean', 'consistent'])
def test_identity_I1_pointwise_with_friction_in_plant_and_law(geometry):
    sim_p, ctrl_p = resolved(load_config(PANDA))
    plant = make_plant(dict(sim_p, **FRICTION))
    law = make_law(
        dict(ctrl_p, friction_columns=True, friction_velocity_scale=VS, adaptation_geometry=geometry)
    )
    theta = plant.true_for(law.model_labels)
    assert np.all(np.isfinite(theta)) and theta[-1] == 0.5
    rng = np.random.default_rng(2)
    n = law.n
    th = law.thhat0.copy()
    t0 = 0.6
    ref = law.reference(t0)
    x = np.concatenate([ref[0] + 0.02 * rng.standard_normal(n), ref[1] + 0.1 * rng.standard_normal(n)])
    w = rng.standard_normal(n)
    u, rate = law.evaluate(x, ref, th)
    vdot = storage_rate(law, plant, x, t0, th, u, rate, w, theta, h=1e-4)
    lhs, rhs = i1_sides(law, x, ref, w, vdot)
    assert abs(lhs - rhs) <= 1e-6 * max(abs(rhs), abs(vdot))
    # the friction estimates adapt at their own gain
    assert np.allclose(law.adapt[-2 * n :], 1.0)


def test_panda_with_friction_and_armature_residual_needs_the_columns():
    """A sim with viscous and Coulomb friction and a rotor inertia on every joint (the issue's
    independent Panda): the law without friction and armature columns sees them as a
    disturbance that is not in w, and the residual of (D) is violated; with the columns it
    holds (V's B includes the true armature), and the tracking error is smaller."""
    sim_p, ctrl_p = resolved(load_config(PANDA))
    sim_p = dict(sim_p, duration=2.0, armature=[0.1], **FRICTION)
    out = {}
    for cols in (False, True):
        plant = make_plant(sim_p)
        law = make_law(
            dict(
                ctrl_p,
                friction_columns=cols,
                friction_velocity_scale=VS,
                friction_adaptation_gain=[10.0],
                armature_columns=cols,
            )
        )
        res = simulate_stepwise(plant, law, 2.0)
        m = score(res, plant, law)
        e1 = np.linalg.norm(res.x[:, :7] - res.ref[:, 0], axis=1)
        out[cols] = (m.residual_max / max(m.v0, 1.0), np.sqrt(np.mean(e1[-1000:] ** 2)))
    assert out[False][0] > 1e-3 and out[True][0] <= 1e-3
    assert out[True][1] < out[False][1]


def test_frictionless_sim_publishes_what_it_did_and_the_bag_is_scored_with_zero_friction(tmp_path):
    from robot_hinf_control.analysis import bag_runs as A
    from robot_hinf_control.simulation.experiment import run_offline

    sim_p, _ = resolved(load_config(PANDA))
    labels, _ = make_plant(sim_p).true_parameters()
    assert len(labels) == 70 and not any(lab.endswith('.viscous') for lab in labels)
    out = str(tmp_path / 'bag')
    _, metrics, res = run_offline(
        PANDA,
        out,
        duration=1.0,
        overrides={
            'controller': {'friction_columns': True, 'friction_velocity_scale': VS, 'armature_columns': True}
        },
    )
    a = A.analyze_bag(out)
    assert a.residual_note == '' and a.residual_ok
    assert abs(a.metrics.residual_max - metrics.residual_max) <= 1e-9 * max(1.0, metrics.v0)
    assert res.thhat.shape[1] == 70 + 7 + 14


def test_armature_in_the_sim_and_armature_columns_in_the_law():
    xml = urdf_xml('', 'panda.urdf')
    arm = np.linspace(0.05, 0.2, 7)
    sim = UrdfModel(xml, J7, (0.0, 0.0), 9.81, armature=arm)
    plain = panda_model(False)
    law_model = UrdfModel(xml, J7, (0.0, 0.0), 9.81, armature_columns=True)
    n = 7
    assert sim.labels[-n:] == law_model.labels[-n:] == tuple(f'{j}.armature' for j in J7)
    assert np.array_equal(sim.theta[-n:], arm) and np.all(law_model.theta[-n:] == 0.0)
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n)
    s, sd = rng.standard_normal(n), rng.standard_normal(n)
    # the sim's dynamics carry the armature: B = B_urdf + diag(armature), in ABA too
    assert np.allclose(sim.inertia(q), plain.inertia(q) + np.diag(arm), atol=1e-12)
    tau = rng.standard_normal(n)
    qdd = sim.acceleration(q, qd, tau)
    assert np.allclose(sim.inertia(q) @ qdd + plain.coriolis(q, qd) @ qd + plain.gravity(q), tau, atol=1e-9)
    # the law's columns: Y theta = (B + diag(a)) sdot + C s + g with the sim's true vector
    want = sim.inertia(q) @ sd + plain.coriolis(q, qd) @ s + plain.gravity(q)
    assert np.allclose(law_model.regressor(q, qd, s, sd) @ sim.theta, want, atol=1e-10)
    assert np.allclose(law_model.inertia_regressor(q, s) @ sim.theta, sim.inertia(q) @ s, atol=1e-12)
    # the sim publishes it, a sim without reads as zero
    sim_p, _ = resolved(load_config(PANDA))
    lookup = dict(zip(*make_plant(dict(sim_p, armature=arm.tolist())).true_parameters()))
    assert lookup['panda_joint7.armature'] == arm[-1]
    assert make_plant(sim_p).true_for(['panda_joint7.armature']).tolist() == [0.0]
