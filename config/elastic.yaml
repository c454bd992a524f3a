# The recommended elastic-joint scenario (control-law.md §6.4, Theorem 2): the nominal arm with
# k = 1000 N m/rad and J = 0.5 kg m^2 per joint, gamma = 1, weights c3 = 100, c4 = 0.1,
# alpha4 = 0.3 c3, alpha5 = 0.15 c4, G = (200, 200, 1, 1, 1, 1), a priori bounds delta = 400,
# alpha^2 = 2; link at rest at the origin, motors at the static equilibrium; every estimate
# starts at half its nominal value (§2.7); the paper disturbance on links (w1) and motors (w2).
/**/sim:
  ros__parameters:
    model: elastic_2link
    mass: [10.0, 5.0]
    length: [1.0, 1.0]
    com: [0.5, 0.5]
    inertia: [0.8333333333333334, 0.4166666666666667]
    gravity: 9.81
    stiffness: [1000.0, 1000.0]
    motor_inertia: [0.5, 0.5]
    rate_hz: 1000.0
    substeps: 1
    initial_positions: [0.0, 0.0]
    initial_velocities: [0.0, 0.0]
    disturbance.profile: paper
    mode: lockstep     # deterministic: the paper numbers bit for bit; --set sim.mode=realtime for the live loop
    duration: 10.0
/**/controller:
  ros__parameters:
    law: elastic_adaptive_hinf
    model: elastic_2link
    mass: [10.0, 5.0]
    length: [1.0, 1.0]
    com: [0.5, 0.5]
    inertia: [0.8333333333333334, 0.4166666666666667]
    gravity: 9.81
    stiffness: [1000.0, 1000.0]
    motor_inertia: [0.5, 0.5]
    initial_estimate_scale: 0.5
    gamma: 1.0
    beta1: 3.0
    alpha2: 1.5
    alpha3: 1.0
    alpha4: 30.0
    alpha5: 0.015
    c3: 100.0
    c4: 0.1
    delta: [400.0, 400.0]
    alpha_sq: 2.0
    adaptation_gain: [200.0, 200.0, 1.0, 1.0, 1.0, 1.0]
    trajectory.type: sine
    trajectory.amplitude: [0.1, 0.1]
    trajectory.frequency: [2.0, 2.0]
    state_timeout: 0.5
/**/recorder:
  ros__parameters: {}
