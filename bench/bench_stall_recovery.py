"""A stalled controller, offline (attack 1 of docs/robustness.md): the paper arm tracking its
sine, the controller silent for 3 s from t0 (the sim holds the last command for
command_timeout, then zero effort: the arm falls), then the recapture from the measured
position and velocity (§0.4 R3). For each t0 of a sweep: the largest fall, the recovery time
(|e1| < 0.05 rad from then on), |e1| 3-4 s after the resume, the saturated share of the
commands after it, and whether the arm ran away; with recapture_adaptation rate_limited
(default), freeze and on.

    .venv/bin/python bench/bench_stall_recovery.py [--step 0.5]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from robot_hinf_control.simulation.experiment import load_config, merge, resolved  # noqa: E402
from robot_hinf_control.control.laws import make_law  # noqa: E402
from robot_hinf_control.model.plant import make_plant  # noqa: E402
from robot_hinf_control.simulation.simulate import simulate_stepwise  # noqa: E402

CONFIG = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'config', 'paper_rigid.yaml')
TRACK = 0.05


def stall_run(t0, length=3.0, after=6.0, adaptation='rate_limited'):
    cfg = merge(load_config(CONFIG), {'controller': {'recapture_adaptation': adaptation}})
    sim_p, ctrl_p = resolved(cfg, None)
    plant, law = make_plant(sim_p), make_law(ctrl_p)
    res = simulate_stepwise(plant, law, t0 + length + after, stall=(t0, length))
    t = res.t
    e = res.e1
    t_r = res.extra['recaptures'][0] if res.extra.get('recaptures') else None
    out = {
        't0': t0,
        'fall_rad': float(np.max(np.abs(e[(t >= t0)]))),
        'diverged_at': res.extra.get('diverged_at'),
    }
    if out['diverged_at'] is not None or t_r is None:
        return out
    after_r = t >= t_r
    bad = np.flatnonzero(after_r & np.any(np.abs(e) >= TRACK, axis=1))
    out['recovery_s'] = (
        float('inf')
        if bad.size and bad[-1] == t.size - 1
        else (float(t[bad[-1] + 1] - t_r) if bad.size else 0.0)
    )
    late = (t >= t_r + 3.0) & (t <= t_r + 4.0)
    out['e1_3to4s'] = float(np.max(np.abs(e[late])))
    lim = np.asarray(law.effort_limit, float)
    out['saturated'] = float(np.mean(np.any(np.abs(res.u[after_r]) >= lim * (1 - 1e-12), axis=1)))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--step', type=float, default=0.5)
    a = ap.parse_args()
    for adaptation in ('rate_limited', 'freeze', 'on'):
        rows = [stall_run(float(t0), adaptation=adaptation) for t0 in np.arange(2.0, 12.0, a.step)]
        print(f'\nrecapture_adaptation {adaptation}')
        print(f"{'t0 s':>6} {'fall rad':>9} {'recovery s':>11} {'e1 3-4 s':>9} {'saturated':>9}")
        for r in rows:
            if r['diverged_at'] is not None:
                print(f"{r['t0']:6.2f} {r['fall_rad']:9.3f}   ran away at {r['diverged_at']:.3f} s")
            else:
                print(
                    f"{r['t0']:6.2f} {r['fall_rad']:9.3f} {r['recovery_s']:11.3f} "
                    f"{r['e1_3to4s']:9.4f} {r['saturated']:9.3f}"
                )
        ok = [r for r in rows if r['diverged_at'] is None]
        print(
            f'ran away: {len(rows) - len(ok)} of {len(rows)}; recovered within 3 s: '
            f"{sum(r['recovery_s'] <= 3.0 for r in ok)}; worst |e1| 3-4 s after: "
            f"{max((r['e1_3to4s'] for r in ok), default=float('nan')):.3f} rad"
        )


if __name__ == '__main__':
    main()
