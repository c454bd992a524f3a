# Universal Robots UR5e (robot_hinf_control/urdf/ur5e.urdf: Universal Robots' published
# kinematics, limits and inertials; 6 joints, 60 standard parameters + 6 armature estimates),
# Theorem 1 sampled at 1 kHz. Numbers: bench/urdf_margins.py; design: docs/urdf-arms.md and
# control-law.md §7.4.
#
# Rotor inertia. UR's link inertials give the bare wrist 3 1.3e-4 kg m^2 about its axis; the
# law's Kd_i = 1/(4 gamma^2) + alpha3_i + 1 > 1 then gives Kd dt / b > 7 at 1 kHz for any
# gamma, and the sampled loop diverges within 5 ms. A geared joint also moves its motor's rotor
# (times the gear ratio squared), which no URDF gives: the sim takes armature 0.1 kg m^2 per
# joint, the value of MuJoCo Menagerie's UR5e (google-deepmind/mujoco_menagerie,
# universal_robots_ur5e/ur5e.xml), and the controller, which does not know it, estimates it
# from 0 through the armature columns (control-law.md §7.8).
#
# Reference: a sine per joint around q0 = (0, -1.2, 1.4, -1.8, -1.57, 0) (elbow bent at
# 1.1-1.7 rad, wrist 2 at -1.97..-1.17 rad: far from the elbow and wrist singularities; the
# tool Jacobian's smallest singular value stays >= 0.167; >= 1.44 rad from every joint limit,
# peak speed 32 % of the velocity limits). Phase pi/2: the reference starts at rest at
# q0 + amplitude, where the sim starts.
#
# Disturbance: sine bursts in [1, 9] s, 10 % of the gravity torque at q0 where gravity loads
# the joint (g = (0, -34.9, -19.9, -1.84, 0, 0) N m: 3.49 and 1.99 N m on joints 2 and 3),
# 5 % of the effort limit on the others (7.5 N m on joint 1, 1.4 N m on the wrists; 10 % of
# wrist 1's 1.84 N m would be below it).
#
# Gains. Velocity loop (B of the sim, with the armature): Kd_i = 1/(4 gamma^2) + alpha3_i + 1
# = omega b_eff,i with b_eff,i = min over the reference of 1/(B^-1)_ii = (1.04, 1.53, 0.442,
# 0.114, 0.105, 0.100) kg m^2 and omega = 166 rad/s, the largest with max_t
# lambda_max(B^-1 Kd) dt <= 0.3 (b_min = 0.100 kg m^2, wrist 3). gamma = 0.5 as for the UR5:
# every joint keeps 1 + alpha3_i > 1/(4 gamma^2) (the worst-case w* stays a stabilising
# feedback); any gamma >= 0.13 gives the same Kd and the same run. Position loop: alpha2 = 30
# (midpoint beta1 / 2, mu1 = 899), alpha2 <= omega /4. Gamma per kind (m; mx, my, mz; the six
# inertias) = G0 (1, L^2, L^4) with L = 0.2 m and G0 = 30 (the armature: that of izz): fastest
# adaptation mode 55 rad/s (about omega / 3).
/**/sim:
  ros__parameters:
    model: urdf
    urdf_path: ur5e.urdf
    gravity: 9.81
    armature: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]   # rotor inertia (MuJoCo Menagerie's UR5e), not in the URDF
    rate_hz: 1000.0
    substeps: 1        # substeps 4 changes |e1| rms by 8e-13 (relative)
    initial_positions: [0.4, -0.9, 1.7, -1.4, -1.17, 0.5]
    initial_velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    disturbance.profile: sine_bursts
    disturbance.amplitude: [7.5, 3.49, 1.99, 1.4, 1.4, 1.4]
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
    urdf_path: ur5e.urdf
    gravity: 9.81
    armature_columns: true     # estimates <joint>.armature from 0
    initial_estimate_scale: 0.5
    gamma: 0.5
    beta1: 60.0
    alpha2: 30.0
    alpha3: 1.0
    alpha3_per_joint: [171.0, 253.0, 71.5, 16.9, 15.5, 14.7]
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
