"""Compile every numba kernel ahead of the first run (``python -m robot_hinf_control.warmup``).

scripts/bootstrap.sh runs this once per source version, so that neither a node's start-up nor
the first experiment pays numba's compilation (about a minute on a busy 2-core machine: long
enough, before this existed, for a launcher to start the sim while the controller was still
compiling). The kernels land in the on-disk cache of :mod:`robot_hinf_control.jit`; a second
run only loads them. Every law on its model, both simulation variants (and the slack), the
plant step and the storage functions are exercised, and the URDF path (§7) once.
"""

from __future__ import annotations

import sys
import time


def warm() -> float:
    import numpy as np

    from .control.kernels import LAW_ID
    from .control.laws import make_law
    from .model.plant import make_plant
    from .simulation.simulate import simulate
    from .control.storage import storage_series

    t0 = time.perf_counter()
    for model, laws in (
        ('rigid_2link', ('adaptive_hinf', 'slotine_li', 'computed_torque', 'computed_torque_hinf', 'pd')),
        ('elastic_2link', ('elastic_adaptive_hinf', 'motor_pd', 'adaptive_hinf')),
    ):
        plant = make_plant({'model': model, 'disturbance.profile': 'paper'})
        for name in laws:
            assert name in LAW_ID
            params: dict[str, object] = {'model': model, 'law': name}
            if name == 'elastic_adaptive_hinf':
                params.update(gamma=1.0, adaptation_gain=[200.0, 200.0, 1.0, 1.0, 1.0, 1.0])
            law = make_law(params)
            for variant in ('sampled', 'continuous'):
                res = simulate(plant, law, 0.002, variant)
            if law.has_storage:
                simulate(plant, law, 0.002, 'continuous', slack=True)
                storage_series(law, res.x, res.ref, res.thhat, plant.p)
            u, _ = law.evaluate(plant.initial_state(), law.reference(0.0), law.thhat0)
            law.post_step(law.thhat0.copy())
            plant.step(plant.initial_state(), np.asarray(u), np.zeros(plant.nw))
            plant.runaway(plant.initial_state(), 1.0, 1.0)
    # model urdf calls the shared Theorem 1 kernel from Python (its own specialisation)
    plant = make_plant({'model': 'urdf', 'urdf_path': 'paper_2link.urdf'})
    for name in ('adaptive_hinf', 'computed_torque_hinf'):
        law = make_law({'model': 'urdf', 'urdf_path': 'paper_2link.urdf', 'law': name})
        simulate(plant, law, 0.002)
    from .control.actuation import cap_rate, limit_command

    for n in (2, 6, 7):  # the controller node calls it per step, from Python
        limit_command(np.zeros(n), np.ones(n), np.zeros(0), 0.0)
        limit_command(np.zeros(n), np.ones(n), np.zeros(n), 1.0)
    cap_rate(np.ones(5), 0.5)  # ... and this one in a recapture's window
    from .control.supervisor import Plausibility, finite_within

    finite_within(np.zeros(2), 1.0)
    Plausibility(1.0, 1.0).check(np.zeros(2), np.zeros(2))
    return time.perf_counter() - t0


def main() -> int:
    dt = warm()
    print(f'numba kernels ready ({dt:.1f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
