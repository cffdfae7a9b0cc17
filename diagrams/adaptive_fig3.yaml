# The paper's scenario (docs/method.md (Claims)) with the paper's Theorem-1 adaptive fuzzy controller (working gain set)
# and the force loop of Theorem 2: free motion from the initial error, contact at t = 3 s on the K_e = 300 N/m
# plane, pressing with F_d = 5 N to t = 6 s.
name: adaptive_fig3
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
force_loop:
  enabled: true
  desired_force: 5.0
output:
  record_replay: false
controller: !AdaptiveFuzzy {}
