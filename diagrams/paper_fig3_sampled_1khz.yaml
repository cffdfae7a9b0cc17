# The paper scenario (paper_fig3.yaml) with the controller sampled at 1 kHz, as on a robot's control loop:
# the torque is held between ticks and the adaptive weights are advanced once per tick (control_period).
#
# The working gain set is unstable at 1 kHz: its rotational task damping (3-10 N m s/rad) on the iiwa's light
# wrist (link 7 ~3e-4 kg m^2, no reflected rotor inertia in the published parameters) gives d h / I ~ 17 per
# tick, far past the ~2 an explicit sampled loop tolerates. This file lowers the rotational damping to
# 0.3 N m s/rad and the rotational adaptation rows to 1 (measured: stable, 0.95x the velocity limit; the
# 6 s run takes ~7 s of wall time). It meets F1's position part, F2, F3, F4 and F6 but NOT F1's orientation part
# (0.027 rad at 1 s, F1 wants 0.01) nor F5 (joint-2 speed 0.27 rad/s after 1 s, F5 wants 0.02): with so
# little rotational damping the orientation settles slowly (README, Speed).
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
force_loop:
  enabled: true
  desired_force: 5.0
  initial_stiffness: 500.0
  eta: 1800.0
  update_period: 0.01
controller: !AdaptiveFuzzy
  task_damping: [300, 300, 600, 0.3, 0.3, 0.3]
  adaptation_row_scale: [600, 600, 1200, 1, 1, 1, 20]
