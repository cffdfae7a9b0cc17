# The paper's scenario (docs/method.md (Claims), Figure 3): the iiwa14 starts at rest at q(0) = [10 20 30 10 50 60 70] deg
# with the paper's initial error, descends 10 cm in 3 s onto a compliant plane (K_e = 300 N/m, unknown to the
# controller) and presses with F_d = 5 N until t = 6 s.
#
# The full diagram: plant, force sensor, task/null-space projector, the fuzzy adaptive controller (Theorem 1)
# with the project's WORKING gain set (the AdaptiveFuzzy defaults, see drake_afc/systems/fuzzy_adaptive_controller_config.py), the
# stiffness estimator (Theorem 2) and the trajectory adapter. paper_fig3_literal.yaml is the paper's numbers.
#   drake-afc run diagrams/paper_fig3.yaml --out results/paper_fig3
name: paper_fig3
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
force_loop:
  enabled: true
  desired_force: 5.0
  initial_stiffness: 500.0
  # eta * Delta*^2 = 0.5 with Delta* = F_d / K_e = 1/60 m: the middle of the paper's Figure 4 sweep.
  eta: 1800.0
  update_period: 0.01
controller: !AdaptiveFuzzy {}
