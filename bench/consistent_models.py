"""The learned model of the URDF arms against the truth (control-law.md §7.6), Euclidean and
consistent geometry: gravity torque at 5 postures before and after the configured 10 s run.

    .venv/bin/python bench/consistent_models.py

For config/panda.yaml and config/ur5e.yaml: the offline run of the config with each geometry;
the gravity torque g(q; thhat) = Y(q, 0, 0, 0) thhat of the estimates at t = 0 and at the end,
against g(q; theta) at the reference's centre and 4 postures around it (seeded, 0.3 rad per
joint, inside the joint limits): relative error |g_hat - g| / |g| per posture, and how many
bodies end physically inconsistent. Not a timing: prints numbers for the docs.
"""

import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from robot_hinf_control.simulation import experiment as E  # noqa: E402
from robot_hinf_control.control import geometry as G  # noqa: E402
from robot_hinf_control.control.laws import make_law  # noqa: E402
from robot_hinf_control.model.plant import make_plant  # noqa: E402
from robot_hinf_control.simulation.simulate import simulate_stepwise  # noqa: E402

CONFIGS = {'Panda': 'config/panda.yaml', 'UR5e': 'config/ur5e.yaml'}


def postures(law, k=5, spread=0.3, seed=0):
    rng = np.random.default_rng(seed)
    offset = np.asarray(law.params['trajectory.offset'], dtype=float)
    centre = offset if offset.size == law.n else law.reference(0.0)[0]
    rb = law.robot
    out = [centre]
    while len(out) < k:
        q = centre + rng.uniform(-spread, spread, law.n)
        if np.all(q > rb.lower) and np.all(q < rb.upper):
            out.append(q)
    return out


def gravity_errors(law, th, theta, qs):
    z = np.zeros(law.n)
    errs = []
    for q in qs:
        y = law.robot.regressor(q, z, z, z)
        g = y @ theta
        errs.append(np.linalg.norm(y @ th - g) / np.linalg.norm(g))
    return np.array(errs)


def main():
    for arm, config in CONFIGS.items():
        cfg = E.load_config(os.path.join(ROOT, config))
        sim_p, ctrl_p = E.resolved(cfg)
        for geometry in ('euclidean', 'consistent'):
            law = make_law(dict(ctrl_p, adaptation_geometry=geometry))
            plant = make_plant(sim_p)
            res = simulate_stepwise(plant, law, sim_p['duration'])
            theta = plant.true_for(law.model_labels)
            qs = postures(law)
            e0 = gravity_errors(law, res.thhat[0], theta, qs)
            e1 = gravity_errors(law, res.thhat[-1], theta, qs)
            bad = int(np.sum(~G.consistent(G.bodies(res.thhat[-1], len(law.robot.bodies)))))
            print(
                f'{arm} {geometry}: gravity torque relative error at 5 postures, t = 0: '
                f'{np.round(e0, 3).tolist()}; after {sim_p["duration"]:g} s: '
                f'{np.round(e1, 3).tolist()}; bodies inconsistent at the end: {bad}',
                flush=True,
            )


if __name__ == '__main__':
    main()
