# The paper scenario (paper_fig3.yaml) with the controller sampled at 1 kHz, as on a robot's control loop, and the
# same controller (the model-free AdaptiveFuzzy defaults): the torque is held between ticks, the adaptive weights
# and the force loop's filter are advanced once per tick (control_period), and between ticks only the plant and
# Drake's C++ systems are evaluated. Each tick's weight step is normalised so that it is stable at the tick
# (drake_afc.math.adaptive_law.tick_normalisation; docs/method.md, "Sampled law").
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
