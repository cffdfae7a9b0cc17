# The paper's scenario (equations.md §8): the iiwa14 starts at rest at q(0) = [10 20 30 10 50 60 70] deg with
# the paper's initial error, descends 10 cm in 3 s onto a compliant plane (K_e = 300 N/m) and presses with
# F_d = 5 N until t = 6 s.
#
# Controller: the reference operational-space impedance controller (exact nominal model) pressing by force
# feed-forward. The adaptive fuzzy controller of the paper replaces it when it lands (issue 4/6).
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
  # its stretched-elbow singularity (the other sign drives joint 4 through 0; see README, "Initial error").
  initial_position_offset: [-0.0024, -0.0113, -0.0072]
  initial_rotation_offset: [-0.2363, -0.0105, 0.2043]
force_loop:
  enabled: false
  desired_force: 5.0
controller: !ReferenceImpedance
  position_stiffness: 100.0
  orientation_stiffness: 100.0
  force_mode: feedforward
