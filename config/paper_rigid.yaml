# The paper's rigid-robot scenario (Battilotti & Lanari 1997, section 5) with the gains of
# control-law.md §6.2: gamma = 0.1, beta1 = 3, alpha2 = 1.5, alpha3 = 1, Gamma = 200 I,
# estimates start at half the true values, robot at rest at the origin, 10 s at 1 kHz,
# disturbance = the documented stand-in for the paper's Fig. 1 (§6.1 "paper" profile).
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
    law: adaptive_hinf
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
