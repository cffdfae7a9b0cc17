# The paper's numbers taken literally (docs/method.md (Deviations)): Lambda = diag(25,25,45,30,140,40),
# k_d = diag(80,80,80,1e-5,1e-4,1e-4), k_n = 25, U[0,1] initial consequents, and the prototype adaptation gains
# of docs/method.md (Deviations); otherwise the same scenario as paper_fig3.yaml. Expected NOT to work (docs/method.md (Deviations)); run it to see.
#   drake-afc run diagrams/paper_fig3_literal.yaml --out results/paper_fig3_literal
name: paper_fig3_literal
simulation_duration: 6.0
robot:
  initial_joint_positions_deg: [10, 20, 30, 10, 50, 60, 70]
surface:
  normal: [0, 0, -1]
  stiffness: 300.0
trajectory:
  contact_time: 3.0
  descent: 0.10
  profile: quintic
  # x(0) - x_d(0): the paper's initial error (1.4 cm, 0.31 rad) with the sign that keeps the iiwa14 away from
  # its stretched-elbow singularity (the other sign drives joint 4 through 0; see docs/paper.md, "Initial error").
  initial_position_offset: [-0.0024, -0.0113, -0.0072]
  initial_rotation_offset: [-0.2363, -0.0105, 0.2043]
  initial_error_correction: step  # the paper's law: the initial error enters the reference at once (s(0) = Lambda e(0))
force_loop:
  enabled: true
  desired_force: 5.0
  initial_stiffness: 500.0
  # eta * Delta*^2 = 0.5 with Delta* = F_d / K_e = 1/60 m: the middle of the paper's Figure 4 sweep.
  eta: 1800.0
  update_period: 0.01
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
