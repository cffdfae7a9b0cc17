# Generalisation study beyond its filters (near-singular starts, slow corrections): 12 seeded random tasks x 1 controllers (written by
# tools/generalisation_cases.py --seed 0 --out diagrams/generalisation_beyond.yaml --controllers model_free --beyond-filters; edit that tool, not this file).
#   .venv/bin/drake-afc sweep diagrams/generalisation_beyond.yaml --out results/generalisation_beyond --workers 2
#   .venv/bin/python tools/generalisation_report.py results/generalisation_beyond --sweep diagrams/generalisation_beyond.yaml --out docs/generalisation_beyond.md
# draws rejected: 44 within the study's filters, 12 posture, 11 out of reach
base: paper_fig3.yaml
overrides:
  - "output.record_replay=false"
  - "force_loop.normalized_step=0.5"
  - "trajectory.contact_time=2.0"
  - "simulation_duration=3.5"
  - "max_wall_time=900"
matrix:
  controller:
    model_free: ["controller=!AdaptiveFuzzy {}"]
  task:
    # manipulability at q(0): 0.0432
    task_00: ["robot.initial_joint_positions_deg=[98.748, -18.277, 100.92, -105.85, -41.296, -91.016, 48.074]", "surface.stiffness=7719.7", "force_loop.desired_force=4.28", "robot.payload_mass=2.594", "robot.link_mass_scale=[0.736, 0.928, 0.958, 0.993, 1.286, 1.165, 0.885]", "surface.normal=[-0.027978, -0.091253, -0.995435]"]
    # manipulability at q(0): 0.0074
    task_01: ["robot.initial_joint_positions_deg=[-70.43, 78.434, 116.68, 2.313, -47.646, 106.902, -57.978]", "surface.stiffness=4213.8", "force_loop.desired_force=14.02", "robot.payload_mass=2.875", "robot.link_mass_scale=[1.255, 1.149, 1.216, 0.848, 0.785, 1.102, 1.129]", "surface.normal=[0.046488, -0.043601, -0.997967]"]
    # manipulability at q(0): 0.0052
    task_02: ["robot.initial_joint_positions_deg=[83.708, 0.203, -96.893, -44.08, 22.77, -77.112, -153.173]", "surface.stiffness=1691.7", "force_loop.desired_force=7.83", "robot.payload_mass=2.152", "robot.link_mass_scale=[0.991, 1.3, 1.166, 1.198, 0.856, 0.791, 0.82]", "surface.normal=[0.011552, -0.150435, -0.988552]"]
    # manipulability at q(0): 0.0058
    task_03: ["robot.initial_joint_positions_deg=[-20.727, 2.624, -93.45, 60.468, 112.74, -39.743, 2.54]", "surface.stiffness=197.2", "force_loop.desired_force=7.06", "robot.payload_mass=2.192", "robot.link_mass_scale=[1.041, 1.24, 0.969, 0.944, 0.884, 0.839, 1.09]", "surface.normal=[-0.035571, -0.202896, -0.978554]"]
    # manipulability at q(0): 0.0934
    task_04: ["robot.initial_joint_positions_deg=[-12.339, 55.106, -4.551, 45.08, -55.943, 84.211, -73.802]", "surface.stiffness=2255.3", "force_loop.desired_force=13.82", "robot.payload_mass=2.062", "robot.link_mass_scale=[1.052, 0.769, 1.102, 0.704, 0.81, 0.953, 0.927]", "surface.normal=[-0.000388, -0.002121, -0.999998]"]
    # manipulability at q(0): 0.0166
    task_05: ["robot.initial_joint_positions_deg=[-116.597, -15.777, 37.827, -26.468, 63.801, -58.121, -112.195]", "surface.stiffness=722.3", "force_loop.desired_force=4.46", "robot.payload_mass=1.991", "robot.link_mass_scale=[1.15, 0.798, 1.114, 0.913, 1.249, 1.151, 0.864]", "surface.normal=[-0.126314, -0.225478, -0.966025]"]
    # manipulability at q(0): 0.0173
    task_06: ["robot.initial_joint_positions_deg=[-113.259, -28.927, -36.444, -55.388, -62.925, -17.298, 145.613]", "surface.stiffness=115.1", "force_loop.desired_force=3.19", "robot.payload_mass=0.083", "robot.link_mass_scale=[1.1, 0.832, 1.046, 1.177, 0.899, 0.847, 1.135]", "surface.normal=[0.151724, -0.049156, -0.9872]"]
    # manipulability at q(0): 0.0132
    task_07: ["robot.initial_joint_positions_deg=[83.531, -104.671, 19.624, -66.687, 81.598, -4.455, 15.46]", "surface.stiffness=123.4", "force_loop.desired_force=16.57", "robot.payload_mass=2.722", "robot.link_mass_scale=[1.152, 0.997, 1.206, 0.702, 1.1, 1.16, 0.896]", "surface.normal=[-0.098458, 0.027549, -0.99476]"]
    # manipulability at q(0): 0.0139
    task_08: ["robot.initial_joint_positions_deg=[-15.612, -45.102, 8.533, 76.315, -98.087, -5.351, 25.988]", "surface.stiffness=1262.5", "force_loop.desired_force=18.59", "robot.payload_mass=1.01", "robot.link_mass_scale=[1.159, 1.158, 1.031, 0.804, 0.932, 0.875, 1.28]", "surface.normal=[0.247447, -0.096218, -0.964112]"]
    # manipulability at q(0): 0.0081
    task_09: ["robot.initial_joint_positions_deg=[49.611, -9.807, -119.407, -44.009, 3.354, -0.612, -80.747]", "surface.stiffness=4908.1", "force_loop.desired_force=6.78", "robot.payload_mass=2.826", "robot.link_mass_scale=[0.767, 1.162, 0.712, 0.842, 1.222, 0.91, 1.259]", "surface.normal=[-0.259539, 0.115593, -0.95879]"]
    # manipulability at q(0): 0.0105
    task_10: ["robot.initial_joint_positions_deg=[41.732, 73.704, -65.244, 4.607, 124.273, 43.839, -92.383]", "surface.stiffness=4450.5", "force_loop.desired_force=10.15", "robot.payload_mass=2.369", "robot.link_mass_scale=[1.253, 1.242, 1.183, 0.894, 1.248, 0.792, 0.856]", "surface.normal=[-0.180991, 0.277142, -0.943629]"]
    # manipulability at q(0): 0.0119
    task_11: ["robot.initial_joint_positions_deg=[-38.15, 3.064, -81.25, -70.422, -34.064, 38.236, -152.848]", "surface.stiffness=461.6", "force_loop.desired_force=12.06", "robot.payload_mass=0.166", "robot.link_mass_scale=[1.03, 0.717, 0.824, 0.969, 1.014, 0.775, 0.975]", "surface.normal=[0.017242, -0.045107, -0.998833]"]
