# Universal Robots UR5 (robot_hinf_control/urdf/ur5.urdf, 6 joints, 60 standard parameters),
# Theorem 1 sampled at 1 kHz. Numbers: bench/urdf_margins.py; design: docs/urdf-arms.md and
# control-law.md §7.4.
#
# Reference: a sine per joint around q0 = (0, -1.2, 1.4, -1.8, -1.57, 0) (elbow bent at
# 1.1-1.7 rad, wrist 2 at -1.97..-1.17 rad: far from the elbow and wrist singularities; the
# tool Jacobian's smallest singular value stays >= 0.17; >= 1.4 rad from every joint limit,
# peak speed 31 % of the velocity limits). Phase pi/2: the reference starts at rest at
# q0 + amplitude, where the sim starts.
#
# Disturbance: sine bursts in [1, 9] s, 10 % of the gravity torque at q0 where gravity loads
# the joint (g = (0, -31.3, -15.5, -0.17, 0, 0) N m: 3.13 and 1.55 N m on joints 2 and 3),
# 5 % of the effort limit where it is ~0 (7.5 N m on joint 1, 1.4 N m on the wrists).
#
# Gains. Velocity loop: Kd_i = 1/(4 gamma^2) + alpha3_i + 1 = omega b_eff,i with
# b_eff,i = min over the reference of 1/(B^-1)_ii (the inertia joint i sees with the others
# free; diag(B) would over-damp through the coupling) and omega = 145 rad/s, the largest
# with max_t lambda_max(B^-1 Kd) dt <= 0.3 (b_min = 0.0167 kg m^2, wrist 3). gamma = 0.5
# leaves wrist 3 (Kd = 2.42) alpha3 = 0.42 > 0 on top of 1 + 1/(4 gamma^2) = 2.
# Position loop: alpha2 = 30 (midpoint beta1 / 2, mu1 = 899): Kp ~ alpha2 Kd, the e1/r
# cascade stays overdamped (alpha2 <= omega / 4). Gamma per kind (m; mx, my, mz; the six
# inertias) = G0 (1, L^2, L^4) with L = 0.2 m (unit scaling kg, kg m, kg m^2) and G0 = 30:
# fastest adaptation mode 47 rad/s (about omega / 3); 2 periods of delay start to destabilise
# the adaptation at G0 ~ 200-300.
/**/sim:
  ros__parameters:
    model: urdf
    urdf_path: ur5.urdf
    gravity: 9.81
    rate_hz: 1000.0
    substeps: 1        # substeps 4 changes |e1| rms by 1e-12 (relative)
    initial_positions: [0.4, -0.9, 1.7, -1.4, -1.17, 0.5]
    initial_velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    disturbance.profile: sine_bursts
    disturbance.amplitude: [7.5, 3.13, 1.55, 1.4, 1.4, 1.4]
    disturbance.frequency: [3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    disturbance.t_start: 1.0
    disturbance.t_end: 9.0
    mode: lockstep     # deterministic; --set sim.mode=realtime for the live loop
    duration: 10.0
    publish_clock: false
    # effort_limit: table default = the URDF's <limit effort> (150, 150, 150, 28, 28, 28) N m
/**/controller:
  ros__parameters:
    law: adaptive_hinf
    model: urdf
    urdf_path: ur5.urdf
    gravity: 9.81
    initial_estimate_scale: 0.5
    gamma: 0.5
    beta1: 60.0
    alpha2: 30.0
    alpha3: 1.0
    alpha3_per_joint: [136.0, 211.0, 43.0, 22.0, 29.0, 0.42]
    adaptation_gain: [30.0, 1.2, 1.2, 1.2, 0.048, 0.048, 0.048, 0.048, 0.048, 0.048]
    trajectory.type: sine
    trajectory.amplitude: [0.4, 0.3, 0.3, 0.4, 0.4, 0.5]
    trajectory.frequency: [0.8, 1.0, 1.2, 1.4, 1.6, 2.0]
    trajectory.phase: [1.5707963267948966]
    trajectory.offset: [0.0, -1.2, 1.4, -1.8, -1.57, 0.0]
    state_timeout: 0.5
    recapture_error: 0.5   # a fallen or pushed arm is re-planned from where it is (never reached here)
/**/recorder:
  ros__parameters: {}
