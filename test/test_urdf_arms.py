"""Theorem 1 on URDF arms (control-law.md §7): the paper arm through the URDF path reproduces the
closed form, the gain conditions and refusals of the two-link laws hold on n joints, and the
dissipation identity holds along sampled runs of a 6-joint arm."""

import numpy as np
import pytest

from robot_hinf_control.simulation.experiment import load_config, resolved, score
from robot_hinf_control.control.conditions import GainError
from robot_hinf_control.control.laws import ClosedFormLaw, Law, make_law
from robot_hinf_control.control.urdf_law import UrdfLaw
from robot_hinf_control.model.plant import Plant, UrdfPlant, make_plant
from robot_hinf_control.simulation.simulate import simulate

PAPER = 'config/paper_rigid.yaml'
URDF = {'model': 'urdf', 'urdf_path': 'paper_2link.urdf'}
# The URDF path against the closed form: the same dynamics sample by sample, so the run needs
# the transient and both channels of the paper disturbance (a pulse on joint 1 from 1 s, a
# sine burst on joint 2 from 4 s), not the paper's 10 s (the URDF loop is Python, ~1 ms/step)
SAME_S = 5.0


@pytest.fixture(scope='module')
def paper():
    sim, ctrl = resolved(load_config(PAPER))
    return sim, ctrl


def test_factories_dispatch_on_the_model(paper):
    sim, ctrl = paper
    assert isinstance(make_plant(dict(sim, **URDF)), UrdfPlant)
    assert isinstance(make_law(dict(ctrl, **URDF)), UrdfLaw)
    assert type(make_plant(sim)) is Plant and type(make_law(ctrl)) is ClosedFormLaw
    # one abstraction: both kinds are a Law, with its with_changes
    assert isinstance(make_law(dict(ctrl, **URDF)), Law) and isinstance(make_law(ctrl), Law)
    # Plant itself is the two-link plant only (it used to turn into a UrdfPlant by __new__)
    with pytest.raises(ValueError, match='make_plant'):
        Plant(dict(sim, **URDF))


def test_urdf_plant_with_the_closed_form_law_is_the_paper_run(paper):
    """Pinocchio's ABA integrated by RK4 equals the closed-form plant along the adaptive paper
    scenario (its first SAME_S s at 1 kHz, disturbance on)."""
    sim, ctrl = paper
    law = make_law(ctrl)
    a = simulate(make_plant(sim), law, SAME_S)
    b = simulate(make_plant(dict(sim, **URDF)), law, SAME_S)
    assert np.abs(a.w[:, 0]).max() > 1.0 and np.abs(a.w[:, 1]).max() > 1.0  # both channels act
    np.testing.assert_allclose(b.e1, a.e1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.thhat, a.thhat, rtol=0, atol=1e-9)


@pytest.mark.parametrize('name', ['computed_torque_hinf', 'computed_torque', 'pd'])
def test_urdf_laws_without_adaptation_reproduce_the_closed_form(paper, name):
    sim, ctrl = paper
    cf_plant, cf_law = make_plant(sim), make_law(dict(ctrl, law=name))
    u_plant, u_law = make_plant(dict(sim, **URDF)), make_law(dict(ctrl, law=name, **URDF))
    a = simulate(cf_plant, cf_law, SAME_S)
    b = simulate(u_plant, u_law, SAME_S)
    np.testing.assert_allclose(b.e1, a.e1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9)
    ma, mb = score(a, cf_plant, cf_law), score(b, u_plant, u_law)
    if name == 'computed_torque_hinf':
        assert ma.residual_max == 0.0 and mb.residual_max <= 1e-9
        np.testing.assert_allclose(mb.residual, ma.residual, atol=1e-6)


def test_standard_parameter_estimates_start_at_half_and_keep_the_bound(paper):
    """The adaptive URDF law estimates the 20 standard parameters (a different estimator than
    the 5 base parameters, §7.2); with Gamma = 20 it keeps the dissipation bound."""
    sim, ctrl = paper
    plant = make_plant(dict(sim, **URDF))
    law = make_law(dict(ctrl, adaptation_gain=[20.0], **URDF))
    assert law.n_estimates == 20 and law.labels[0] == 'link1.m'
    np.testing.assert_allclose(law.thhat0, 0.5 * plant.p)
    res = simulate(plant, law, SAME_S)
    m = score(res, plant, law)
    assert m.residual_max <= 1e-3 * max(m.v0, 1.0)
    # the zero columns of the planar arm (link1 mass, off-axis inertia) never adapt
    i_m1, i_ixx = law.labels.index('link1.m'), law.labels.index('link2.ixx')
    assert res.thhat[-1, i_m1] == law.thhat0[i_m1] and res.thhat[-1, i_ixx] == law.thhat0[i_ixx]
    assert res.thhat[-1, law.labels.index('link2.iyy')] != law.thhat0[law.labels.index('link2.iyy')]


UR5E = {'model': 'urdf', 'urdf_path': 'ur5e.urdf'}
UR5E_POSE = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0]


def _ur5e(law='adaptive_hinf', disturbance='none', **extra):
    """The UR5e with the rotor inertia of config/ur5e.yaml (armature 0.1 kg m^2 per joint in the
    sim, estimated through the armature columns): its bare wrist 3 (1.3e-4 kg m^2) cannot be
    damped by any Kd >= 1 sampled at 1 kHz (control-law.md §7.4)."""
    sim = dict(
        UR5E,
        initial_positions=UR5E_POSE,
        armature=[0.1],
        **{
            'disturbance.profile': disturbance,
            'disturbance.amplitude': [2.0, 2.0, 1.0, 0.3, 0.3, 0.1],
            'disturbance.t_start': 0.5,
            'disturbance.t_end': 2.5,
        },
    )
    ctrl = dict(
        UR5E,
        law=law,
        gamma=0.5,
        beta1=3.0,
        alpha2=1.5,
        alpha3=0.5,
        armature_columns=True,
        adaptation_gain=[1.0],
        **{
            'trajectory.type': 'sine',
            'trajectory.offset': UR5E_POSE,
            'trajectory.amplitude': [0.05],
            'trajectory.phase': [-1.5707963267948966],
        },
    )
    ctrl.update(extra)
    return make_plant(sim), make_law(ctrl)


def test_six_joint_arm_tracks_without_disturbance_and_keeps_the_bound_with_it():
    plant, law = _ur5e()
    res = simulate(plant, law, 3.0)
    e = np.abs(res.e1).max(axis=1)
    assert e[-500:].max() < 0.2 * max(e[:500].max(), 1e-6) or e[-500:].max() < 1e-4
    plant, law = _ur5e(disturbance='sine_bursts')
    res = simulate(plant, law, 3.0)
    m = score(res, plant, law)
    # sampled data: R <= 1e-3 max(V(0), 1) is the bound of §6.1 (here about 1e-6 V(0))
    assert m.residual_max <= 1e-3 * max(m.v0, 1.0) and m.int_w2 > 0.1
    assert np.all(np.abs(res.u).max(axis=0) <= plant.effort_limit)


def test_urdf_effort_limits_are_the_default_and_cap_explicit_ones():
    plant, law = _ur5e()
    np.testing.assert_allclose(plant.effort_limit, [150, 150, 150, 28, 28, 28])
    np.testing.assert_allclose(law.effort_limit, [150, 150, 150, 28, 28, 28])
    capped = make_plant(dict(UR5E, effort_limit=[100.0]))
    np.testing.assert_allclose(capped.effort_limit, [100, 100, 100, 28, 28, 28])
    assert law.with_changes({'effort_limit': [10.0]}).effort_limit.tolist() == [10.0] * 6


@pytest.mark.parametrize(
    'change, match',
    [
        ({'law': 'elastic_adaptive_hinf'}, r'§7\.5'),
        ({'law': 'motor_pd'}, 'needs model elastic_2link'),
        ({'beta1': 2.0}, 'beta1 > 2'),
        ({'alpha2': 3.0}, 'mu1'),
        ({'alpha3_per_joint': [1.0, 2.0]}, 'needs 6 values'),
        ({'alpha3_per_joint': [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]}, 'alpha3 > 0'),
        ({'adaptation_gain': [1.0, 2.0]}, '1, 10 .* or 66'),  # 60 body + 6 armature
        ({'initial_estimates': [1.0]}, 'needs 66 values'),
        ({'joints': ['elbow_joint', 'nope']}, 'not movable joints'),
    ],
)
def test_bad_gains_and_models_are_refused_naming_the_condition(change, match):
    with pytest.raises(GainError, match=match):
        _ur5e(**change) if 'law' not in change else make_law(dict(UR5E, **change))


def test_per_joint_damping_and_gamma_per_kind_are_applied():
    _, law = _ur5e(
        alpha3_per_joint=[4.0, 4.0, 2.0, 0.5, 0.5, 0.25], adaptation_gain=[1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    )
    np.testing.assert_allclose(law.alpha3, [4.0, 4.0, 2.0, 0.5, 0.5, 0.25])
    np.testing.assert_allclose(law.adapt[:20], list(range(1, 11)) * 2)
    # live tuning keeps the model object (no URDF re-parse) and re-checks the conditions
    tuned = law.with_changes({'alpha3': 2.0, 'alpha3_per_joint': []})
    assert tuned.robot is law.robot and np.all(tuned.alpha3 == 2.0)
    with pytest.raises(GainError, match='beta1 > 2'):
        law.with_changes({'beta1': 1.5})


def test_a_runaway_urdf_plant_stops_the_offline_run():
    """Panda with the paper's gains at 1 kHz: the sampled loop is unstable (§7.4); the run is cut
    at the sim's runaway rule instead of overflowing."""
    pose = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
    joints = [f'panda_joint{i}' for i in range(1, 8)]
    plant = make_plant(
        {
            'model': 'urdf',
            'urdf_path': 'panda.urdf',
            'joints': joints,
            'initial_positions': pose,
            'effort_limit': [0.0],
            'disturbance.profile': 'none',
        }
    )
    plant.effort_limit[:] = 0.0  # no saturation: let it run away
    law = make_law(
        {
            'model': 'urdf',
            'urdf_path': 'panda.urdf',
            'joints': joints,
            'gamma': 0.1,
            'effort_limit': [0.0],
            'trajectory.offset': pose,
        }
    )
    res = simulate(plant, law, 1.0)
    assert 'diverged_at' in res.extra and res.extra['diverged_at'] < 0.5
    assert np.all(np.isfinite(res.x))


def test_urdf_limits_are_the_robots_safety_stop():
    """The paper's gains on the Panda at 1 kHz (§7.4): the saturated sampled loop swings the
    wrist far beyond the URDF's velocity limits without ever reaching runaway_velocity
    (100 rad/s). With urdf_limits (default) the run ends like a real arm's safety stop, naming
    the joint and the limit; without, only the 100 rad/s rule applies."""
    pose = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
    joints = [f'panda_joint{i}' for i in range(1, 8)]
    base = {
        'model': 'urdf',
        'urdf_path': 'panda.urdf',
        'joints': joints,
        'initial_positions': pose,
        'disturbance.profile': 'none',
    }
    # anti_windup none: the paper's law as published (with the default freeze the saturated
    # stretches stop adapting and the swing builds up later, 1.3 s instead of 0.09 s)
    law = make_law(
        {
            'model': 'urdf',
            'urdf_path': 'panda.urdf',
            'joints': joints,
            'gamma': 0.1,
            'trajectory.offset': pose,
            'anti_windup': 'none',
        }
    )
    plant = make_plant(base)
    res = simulate(plant, law, 2.0)
    assert 0.0 < res.extra['diverged_at'] < 0.5
    x = res.x[-1].copy()
    x[7 + 5] = 4.0  # joint 6: 4 rad/s > 1.5 x 2.61
    why = plant.runaway(x, 100.0, 100.0)
    assert why == ('|velocity| of panda_joint6 = 4 > 1.5 x its URDF velocity limit 2.61 (urdf_limits)'), why
    x = np.concatenate([pose, np.zeros(7)])
    x[3] = 0.1  # joint 4 above its upper limit -0.0698 by 0.17
    assert 'panda_joint4 = 0.1 is more than 0.1 beyond its URDF limits [-3.0718, -0.0698]' in plant.runaway(
        x, 100.0, 100.0
    )
    assert plant.runaway(np.concatenate([pose, np.zeros(7)]), 100.0, 100.0) is None
    free = make_plant(dict(base, urdf_limits=False))
    res = simulate(free, law, 2.0)
    assert 'diverged_at' not in res.extra  # a violent limit cycle, within 100 rad/s
    assert np.abs(res.x[:, 7:]).max() > 5.0
