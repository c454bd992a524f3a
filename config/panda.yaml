# Franka Emika Panda (robot_hinf_control/urdf/panda.urdf): joints panda_joint1..7 controlled
# (70 standard parameters), the two finger joints locked at 0 (their bodies lumped into the
# hand). Theorem 1 sampled at 1 kHz. Numbers: bench/urdf_margins.py; design: docs/urdf-arms.md
# and control-law.md §7.4.
#
# Reference: a sine per joint around q0 = (0, -0.3, 0, -2.2, 0, 2.0, 0.8); joint 2 stays in
# -0.45..-0.15 rad, away from 0 where the axes of joints 1 and 3 align (there the inertia of
# their opposite motion, b_eff of joints 1 and 3, goes to 0); >= 0.57 rad from every joint
# limit, peak speed 38 % of the velocity limits, tool Jacobian singular values >= 0.17.
# Phase pi/2: the reference starts at rest at q0 + amplitude, where the sim starts.
#
# Disturbance: sine bursts in [1, 9] s, 10 % of the gravity torque at q0 where gravity loads
# the joint (g = (0, -20.2, -0.27, 22.9, 0.60, 2.44, 0) N m: 2.02, 2.29, 0.244 N m on joints
# 2, 4, 6), 5 % of the effort limit where it is ~0 (4.35 N m on joints 1 and 3, 0.6 N m on 5
# and 7).
#
# Gains. b_min = 0.0054 kg m^2 (mostly joint 7). Kd_i = 1/(4 gamma^2) + alpha3_i + 1 =
# omega b_eff,i (b_eff,i = min over the reference of 1/(B^-1)_ii; with diag(B) instead,
# joints 1 and 3 would get Kd ~ 140-180 through an opposite-motion inertia of 0.05 and the loop
# saturates in a limit cycle) with omega = 143 rad/s: max_t lambda_max(B^-1 Kd) dt = 0.3.
# Joint 7 would get Kd = 0.82 < 1 + 1/(4 gamma^2) for any gamma, so it takes the floor
# 1 + 1/(4 gamma^2) + 0.1 = 1.35 with gamma = 1 (gamma = 0.7 forces omega down to 80 rad/s).
# alpha2 = 30, beta1 = 60 as for the UR5e. Gamma per kind = G0 (1, L^2, L^4), L = 0.2 m,
# G0 = 10: fastest adaptation mode 61 rad/s; with 2 periods of command delay the loop
# saturates at G0 = 30 (mode 107 rad/s), with 1 period at G0 = 100.
/**/sim:
  ros__parameters:
    model: urdf
    urdf_path: panda.urdf
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    locked_positions: [0.0, 0.0]
    gravity: 9.81
    rate_hz: 1000.0
    substeps: 1        # substeps 4 changes |e1| rms by 1e-11 (relative)
    initial_positions: [0.4, -0.15, 0.3, -1.9, 0.4, 2.3, 1.3]
    initial_velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    disturbance.profile: sine_bursts
    disturbance.amplitude: [4.35, 2.02, 4.35, 2.29, 0.6, 0.244, 0.6]
    disturbance.frequency: [3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
    disturbance.t_start: 1.0
    disturbance.t_end: 9.0
    mode: lockstep     # deterministic; --set sim.mode=realtime for the live loop
    duration: 10.0
    publish_clock: false
    # effort_limit: table default = the URDF's <limit effort> (87 x 4, 12 x 3) N m
/**/controller:
  ros__parameters:
    law: adaptive_hinf
    model: urdf
    urdf_path: panda.urdf
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    locked_positions: [0.0, 0.0]
    gravity: 9.81
    initial_estimate_scale: 0.5
    gamma: 1.0
    beta1: 60.0
    alpha2: 30.0
    alpha3: 1.0
    alpha3_per_joint: [5.76, 130.0, 6.15, 38.3, 1.81, 2.54, 0.1]
    adaptation_gain: [10.0, 0.4, 0.4, 0.4, 0.016, 0.016, 0.016, 0.016, 0.016, 0.016]
    trajectory.type: sine
    trajectory.amplitude: [0.4, 0.15, 0.3, 0.3, 0.4, 0.3, 0.5]
    trajectory.frequency: [0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0]
    trajectory.phase: [1.5707963267948966]
    trajectory.offset: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
    state_timeout: 0.5
    recapture_error: 0.5   # a fallen or pushed arm is re-planned from where it is (never reached here)
/**/recorder:
  ros__parameters: {}
