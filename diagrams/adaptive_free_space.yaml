# Free-space tracking with the paper's Theorem-1 adaptive fuzzy controller (working gain set: the
# AdaptiveFuzzy defaults, drake_afc/systems/fuzzy_adaptive_controller_config.py). The iiwa14 starts at rest at the paper's q(0) with
# the initial error of trajectory.initial_*_offset (1.4 cm, 0.31 rad) and follows the 10 cm descent to the
# contact time; the surface is moved 5 cm below the end of the descent and the force loop is off, so nothing
# touches. Swap in the oracle with --set 'controller=!Oracle {}', freeze adaptation with
# --set controller.adaptation.enabled=false, add model error with --set robot.payload_mass=2
# --set 'robot.link_mass_scale=[1.2,1.2,1.2,1.2,1.2,1.2,1.2]'.
name: adaptive_free_space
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
controller: !AdaptiveFuzzy {}
