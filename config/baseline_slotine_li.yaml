# Baseline: Slotine-Li (Theorem 1 without mu2, control-law.md §1.5) on the same scenario and
# disturbance as paper_rigid.yaml, same alpha2, alpha3 and Gamma = 200 I.
/**/sim:
  ros__parameters:
    model: rigid_2link
    mass: [10.0, 5.0]
    length: [1.0, 1.0]
    com: [0.5, 0.5]
    inertia: [0.8333333333333334, 0.4166666666666667]
    gravity: 9.81
    rate_hz: 1000.0
    substeps: 1
    initial_positions: [0.0, 0.0]
    initial_velocities: [0.0, 0.0]
    disturbance.profile: paper
    mode: lockstep     # deterministic: the paper numbers bit for bit; --set sim.mode=realtime for the live loop
    duration: 10.0
    publish_clock: false
/**/controller:
  ros__parameters:
    law: slotine_li
    model: rigid_2link
    mass: [10.0, 5.0]
    length: [1.0, 1.0]
    com: [0.5, 0.5]
    inertia: [0.8333333333333334, 0.4166666666666667]
    gravity: 9.81
    initial_estimate_scale: 0.5
    gamma: 0.1
    beta1: 3.0
    alpha2: 1.5
    alpha3: 1.0
    adaptation_gain: [200.0]
    trajectory.type: sine
    trajectory.amplitude: [0.1, 0.1]
    trajectory.frequency: [2.0, 2.0]
    state_timeout: 0.5
/**/recorder:
  ros__parameters: {}
