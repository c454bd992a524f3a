# The paper's rigid-robot scenario of paper_rigid.yaml through model urdf: the same arm from
# robot_hinf_control/urdf/paper_2link.urdf (control-law.md §7), the same gains gamma = 0.1,
# beta1 = 3, alpha2 = 1.5, alpha3 = 1, estimates at half, rest at the origin, 10 s at 1 kHz,
# the `paper` disturbance. Only Gamma differs.
#
# Gamma = 20, not 200: the URDF law estimates the 20 standard parameters (10 per link), not
# the 5 base parameters a of §0.2, so it is a different estimator (§7.2) with a different
# transient. Measured (bench/urdf_margins.py, offline, sampled at 1 kHz; |e1| rms over 5-10 s,
# peak effort against the URDF limits 300 / 150 N m, residual max R(t)):
#   Gamma   5: 0.0114 rad, peak 175 N m (58 %), residual 0
#   Gamma  20: 0.0030 rad, peak 207 N m (69 %), residual 0; fastest adaptation mode 51 rad/s
#   Gamma  50: 0.0012 rad, peak 246 N m (82 %), residual 0; 2 periods of command delay: 93 %, +0.76
#   Gamma 100: 0.0006 rad, peak 293 N m (98 %), residual 0; 1 period of delay saturates
#   Gamma 200: 0.0005 rad, joint 1 saturates at 300 N m, residual +1.6 (saturation breaks (I1))
# Gamma = 20 is the largest of these whose peak stays below 3/4 of the limit also with 1-2
# periods of command delay (70 % / 71 %, what the realtime graph adds); it tracks 8x better
# than the closed-form law of paper_rigid.yaml (0.025 rad) at a 43 % higher peak.
/**/sim:
  ros__parameters:
    model: urdf
    urdf_path: paper_2link.urdf
    gravity: 9.81
    rate_hz: 1000.0
    substeps: 1
    initial_positions: [0.0, 0.0]
    initial_velocities: [0.0, 0.0]
    disturbance.profile: paper
    mode: lockstep     # deterministic; --set sim.mode=realtime for the live loop
    duration: 10.0
    publish_clock: false
/**/controller:
  ros__parameters:
    law: adaptive_hinf
    model: urdf
    urdf_path: paper_2link.urdf
    gravity: 9.81
    initial_estimate_scale: 0.5
    gamma: 0.1
    beta1: 3.0
    alpha2: 1.5
    alpha3: 1.0
    adaptation_gain: [20.0]
    trajectory.type: sine
    trajectory.amplitude: [0.1, 0.1]
    trajectory.frequency: [2.0, 2.0]
    state_timeout: 0.5
/**/recorder:
  ros__parameters: {}
