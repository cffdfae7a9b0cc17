# The paper's LITERAL gain set (docs/method.md (Deviations)) in the free-space run of adaptive_free_space.yaml:
# Lambda = diag(25,25,45,30,140,40), k_d = diag(80,80,80,1e-5,1e-4,1e-4), k_n = 25, consequents U[0,1].
# The update-law gains the paper does not give are the docs/method.md (Deviations) prototype values (same as
# drake_afc.systems.fuzzy_adaptive_controller_config.paper_literal_adaptive_fuzzy()). Expected not to converge in orientation.
name: adaptive_paper_literal
simulation_duration: 3.0
robot:
  initial_joint_positions_deg: [10, 20, 30, 10, 50, 60, 70]
surface:
  normal: [0, 0, -1]
  position: [0.25, 0.16, 1.09]
trajectory:
  contact_time: 3.0
  descent: 0.10
  profile: quintic
force_loop:
  enabled: false
output:
  record_replay: false
# The paper's law alone: no singularity fallback and no joint speed brake (drake_afc.systems.singularity_guard).
singularity_guard:
  enabled: false
controller: !AdaptiveFuzzy
  sliding_slope: [25, 25, 45, 30, 140, 40]
  damping:
    task: [80, 80, 80, 1.0e-5, 1.0e-4, 1.0e-4]
    null_space: 25.0
    rate_limit: 0.0  # the constant damping K of the paper (no rate limit)
    rate_floor: 0.0  # and no rate floor
  initial_weights:
    kind: literal_uniform
    seed: 0
  premise:
    width_scale: 1.0
    ik_gain: 20.0
  adaptation:
    gain_A_t: 5.0
    gain_B_tx: 5.0
    gain_B_tv: 5.0
    gain_G_x: 1000.0
    gain_G_v: 1000.0
    row_scale: [1.0, 1.0, 1.0, 1.7e-3, 1.7e-3, 1.7e-3, 0.3333333333333333]
  robust:
    gain_rate: 5.0
    boundary_layer: 0.01
    dead_zone: 0.01
  # the paper's structure without the working set's additions (see paper_literal_adaptive_fuzzy)
  null_task:
    reference: N1
    joint2_gain: 0.0
  correction:
    null_motion: none
  speed_governor:
    fraction: 0.0  # no reference speed governor (the paper has none)
  contact_wrench:
    filter_time_constant: 0.0  # the raw wrench samples in the -F_ext feed-forward
