# The paper scenario (paper_fig3.yaml) with the controller sampled at 1 kHz, as on a robot's control loop:
# the torque is held between ticks, the adaptive weights and the force loop's filter are advanced once per tick
# (control_period), and between ticks only the plant and Drake's C++ systems are evaluated.
#
# The nominal-prior gain set below (not the model-free defaults, which diverge at 1 kHz: see the controller
# section) with the rotational adaptation rows 5x lower (20, 6, 10 instead of 100, 30, 50). Measured over the
# 6 s: F1-F6 all hold, e_p(1 s) 0.01 mm, e_o(1 s) 0.0079 rad, peak joint speed 0.90x the limit, joint 2 at
# 0.003 rad/s after 1 s, contact at 3.026 s, force in the 5 % band 0.30 s after it, K_hat 299.99 N/m.
# Both are needed at 1 kHz (benchmarks/results/closed_loop_modes.md). With the rows of paper_fig3 the rotational
# G_x weights and joint 7 form a -441 +- 1229j 1/s mode: |1 + h lambda| = 1.35 > 1 for a 1 ms Euler step, so
# the loop diverges; these rows make it -443 +- 386j (0.68). Without the damping rate limit
# (controller.damping_rate_limit = 0) joint 7 alone is a -3957 1/s mode, and the loop diverges too.
#   drake-afc run diagrams/paper_fig3_sampled_1khz.yaml --out results/paper_fig3_sampled_1khz
name: paper_fig3_sampled_1khz
simulation_duration: 6.0
control_period: 0.001
robot:
  initial_joint_positions_deg: [10, 20, 30, 10, 50, 60, 70]
surface:
  normal: [0, 0, -1]
  stiffness: 300.0
trajectory:
  contact_time: 3.0
  descent: 0.10
  profile: quintic
  initial_position_offset: [-0.0024, -0.0113, -0.0072]
  initial_rotation_offset: [-0.2363, -0.0105, 0.2043]
  initial_error_correction: step
force_loop:
  enabled: true
  desired_force: 5.0
  initial_stiffness: 500.0
  eta: 1800.0
  update_period: 0.01
controller: !AdaptiveFuzzy
  adaptation_row_scale: [600, 600, 1200, 20, 6, 10, 20]
  # The nominal-prior set with constant damping, the joint-2 hold blended in after the initial error, the error as a
  # step and the governor only near singularities: the model-free defaults diverge at 1 kHz when N2 acts from the
  # first tick (tests/test_sampled_control.py, docs/performance.md).
  weight_init: nominal_prior
  task_damping: [300, 300, 600, 10, 3, 5]
  null_damping: 20
  # No damping rate floor: with the error as a step, s(0) = Lambda e(0), and the floor's d_min Lambda_x s(0) pushes
  # joint 3 to 1.21x its limit at 36 ms (d_min = 30 1/s; 1.60x with the default 100)
  damping_rate_floor: 0.0
  # N2 holds joint 2's velocity (no position term: with lambda_2 = 2.5 or 5 and the target yielding, joint 2 and
  # the peak joint speed reach 0.17 rad/s and 1.006x, or 0.020 rad/s and 0.999x, on this tick and gain set)
  null_joint2_activation: [0.2, 0.6]
  null_joint2_gain: 0.0
  adaptation_ramp: [0.2, 1.0]
  gain_G_x: 160.0
  gain_G_v: 160.0
  reference_speed_fraction: 1.0
  reference_speed_band: [2.0e-3, 6.0e-3]
