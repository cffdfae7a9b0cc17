# Generalisation study at a 1 ms control tick: 24 seeded random tasks x 3 controllers (written by
# tools/generalisation_cases.py --seed 0 --out diagrams/generalisation_1khz.yaml --controllers model_free,nominal_prior,reference --control-period 0.001; edit that tool, not this file).
#   .venv/bin/drake-afc sweep diagrams/generalisation_1khz.yaml --out results/generalisation_1khz --workers 2
#   .venv/bin/python tools/generalisation_report.py results/generalisation_1khz --sweep diagrams/generalisation_1khz.yaml --out docs/generalisation_1khz.md
# draws rejected: 18 posture, 3 out of reach, 1 initial error not correctable in 1 s
base: paper_fig3.yaml
overrides:
  - "output.record_replay=false"
  - "force_loop.normalized_step=0.5"
  - "trajectory.contact_time=2.0"
  - "simulation_duration=3.5"
  - "max_wall_time=900"
  - "control_period=0.001"
matrix:
  controller:
    model_free: ["controller=!AdaptiveFuzzy {}"]
    nominal_prior: ["controller=!AdaptiveFuzzy {initial_weights: {kind: nominal_prior}}"]
    reference: ["controller=!ReferenceImpedance {force_mode: track}"]
  task:
    # manipulability at q(0): 0.1107
    task_00: ["robot.initial_joint_positions_deg=[41.91, -49.726, -140.462, -104.43, 95.861, 89.155, 33.59]", "surface.stiffness=7415.6", "force_loop.desired_force=16.69", "robot.payload_mass=0.008", "robot.link_mass_scale=[1.214, 0.72, 1.138, 0.805, 1.218, 1.025, 0.88]", "surface.normal=[-0.242495, -0.068185, -0.967753]"]
    # manipulability at q(0): 0.0410
    task_01: ["robot.initial_joint_positions_deg=[-23.658, -101.883, -114.969, 36.855, 45.04, 24.923, -36.642]", "surface.stiffness=2350.1", "force_loop.desired_force=13.71", "robot.payload_mass=2.065", "robot.link_mass_scale=[0.933, 0.781, 1.133, 1.015, 0.886, 0.992, 1.234]", "surface.normal=[0.338635, -0.040975, -0.940025]"]
    # manipulability at q(0): 0.0250
    task_02: ["robot.initial_joint_positions_deg=[132.817, -30.716, 21.888, -38.476, 28.856, -35.011, -34.14]", "surface.stiffness=1763.5", "force_loop.desired_force=3.51", "robot.payload_mass=2.498", "robot.link_mass_scale=[1.172, 0.844, 1.226, 0.735, 0.902, 0.79, 0.97]", "surface.normal=[0.043737, 0.302642, -0.9521]"]
    # manipulability at q(0): 0.0597
    task_03: ["robot.initial_joint_positions_deg=[90.675, -58.181, -137.081, -20.617, -92.255, -88.398, 25.305]", "surface.stiffness=250.6", "force_loop.desired_force=18.96", "robot.payload_mass=1.095", "robot.link_mass_scale=[0.763, 1.077, 1.256, 0.964, 1.273, 1.0, 0.955]", "surface.normal=[-0.048992, -0.091824, -0.994569]"]
    # manipulability at q(0): 0.0481
    task_04: ["robot.initial_joint_positions_deg=[87.45, -18.434, 71.752, 45.607, 132.21, -83.175, 72.14]", "surface.stiffness=107.0", "force_loop.desired_force=17.55", "robot.payload_mass=2.944", "robot.link_mass_scale=[1.274, 0.789, 1.284, 1.234, 1.193, 0.988, 0.839]", "surface.normal=[0.311669, -0.063674, -0.948055]"]
    # manipulability at q(0): 0.0643
    task_05: ["robot.initial_joint_positions_deg=[-26.654, 68.714, 38.711, 99.161, -39.962, 11.364, 29.586]", "surface.stiffness=650.2", "force_loop.desired_force=18.38", "robot.payload_mass=0.129", "robot.link_mass_scale=[1.194, 0.949, 1.198, 0.706, 0.919, 0.747, 1.092]", "surface.normal=[0.17816, 0.231099, -0.956479]"]
    # manipulability at q(0): 0.0926
    task_06: ["robot.initial_joint_positions_deg=[-69.202, 43.773, 135.803, -80.608, 111.622, -95.156, -37.557]", "surface.stiffness=8972.7", "force_loop.desired_force=15.96", "robot.payload_mass=0.927", "robot.link_mass_scale=[0.862, 1.218, 1.229, 1.006, 0.907, 1.297, 0.89]", "surface.normal=[-0.149091, 0.010462, -0.988768]"]
    # manipulability at q(0): 0.1082
    task_07: ["robot.initial_joint_positions_deg=[-97.09, 82.101, 95.575, 36.264, 140.275, 91.955, 78.198]", "surface.stiffness=191.6", "force_loop.desired_force=14.06", "robot.payload_mass=2.144", "robot.link_mass_scale=[0.8, 0.937, 1.246, 1.037, 1.047, 0.816, 1.016]", "surface.normal=[0.005305, 0.295894, -0.955206]"]
    # manipulability at q(0): 0.0456
    task_08: ["robot.initial_joint_positions_deg=[7.171, -88.79, 147.474, 15.421, -151.039, 58.892, 150.654]", "surface.stiffness=237.1", "force_loop.desired_force=14.11", "robot.payload_mass=0.585", "robot.link_mass_scale=[1.047, 1.061, 1.277, 0.743, 1.0, 1.146, 0.806]", "surface.normal=[-0.086681, 0.185167, -0.978877]"]
    # manipulability at q(0): 0.1429
    task_09: ["robot.initial_joint_positions_deg=[-34.252, -94.415, 69.12, -89.042, -32.102, 80.681, -8.725]", "surface.stiffness=6770.9", "force_loop.desired_force=4.29", "robot.payload_mass=0.221", "robot.link_mass_scale=[0.742, 1.221, 1.08, 0.998, 0.798, 1.104, 0.891]", "surface.normal=[0.031271, -0.311639, -0.949686]"]
    # manipulability at q(0): 0.0266
    task_10: ["robot.initial_joint_positions_deg=[64.529, -8.563, 2.286, 62.568, -124.62, 17.012, -95.371]", "surface.stiffness=9492.7", "force_loop.desired_force=5.29", "robot.payload_mass=2.889", "robot.link_mass_scale=[1.181, 0.989, 1.188, 1.062, 1.093, 1.248, 0.739]", "surface.normal=[-0.277683, 0.019493, -0.960475]"]
    # manipulability at q(0): 0.0926
    task_11: ["robot.initial_joint_positions_deg=[111.319, 43.539, -63.059, 57.813, 21.63, -87.73, -34.215]", "surface.stiffness=719.6", "force_loop.desired_force=9.63", "robot.payload_mass=1.759", "robot.link_mass_scale=[0.774, 1.26, 1.11, 1.194, 1.238, 1.05, 0.724]", "surface.normal=[-0.02545, 0.00384, -0.999669]"]
    # manipulability at q(0): 0.0223
    task_12: ["robot.initial_joint_positions_deg=[44.69, 24.049, -130.443, -54.776, 22.76, -22.856, 154.988]", "surface.stiffness=1513.3", "force_loop.desired_force=14.53", "robot.payload_mass=0.41", "robot.link_mass_scale=[0.888, 1.13, 1.241, 0.905, 0.843, 1.193, 1.051]", "surface.normal=[0.183014, 0.258698, -0.948463]"]
    # manipulability at q(0): 0.0970
    task_13: ["robot.initial_joint_positions_deg=[-7.164, -52.672, -130.767, -104.136, 24.471, -66.72, 149.793]", "surface.stiffness=615.6", "force_loop.desired_force=6.18", "robot.payload_mass=2.246", "robot.link_mass_scale=[1.086, 1.135, 0.75, 0.912, 1.012, 0.956, 0.724]", "surface.normal=[-0.035821, 0.011121, -0.999296]"]
    # manipulability at q(0): 0.0951
    task_14: ["robot.initial_joint_positions_deg=[99.145, 39.028, 103.105, 55.641, 58.529, 89.203, 101.684]", "surface.stiffness=149.1", "force_loop.desired_force=9.67", "robot.payload_mass=1.19", "robot.link_mass_scale=[0.821, 1.263, 0.757, 0.703, 0.894, 1.294, 0.859]", "surface.normal=[-0.000697, -0.06246, -0.998047]"]
    # manipulability at q(0): 0.1094
    task_15: ["robot.initial_joint_positions_deg=[147.9, 72.802, 85.144, 83.914, 40.236, -31.025, 8.909]", "surface.stiffness=218.9", "force_loop.desired_force=12.39", "robot.payload_mass=1.608", "robot.link_mass_scale=[1.103, 1.156, 0.766, 1.075, 0.948, 1.069, 1.116]", "surface.normal=[0.013601, -0.077801, -0.996876]"]
    # manipulability at q(0): 0.0884
    task_16: ["robot.initial_joint_positions_deg=[59.888, -65.776, 144.382, 36.969, 9.552, 73.694, -4.246]", "surface.stiffness=205.2", "force_loop.desired_force=14.81", "robot.payload_mass=2.532", "robot.link_mass_scale=[1.107, 0.921, 1.045, 1.038, 1.262, 0.933, 0.799]", "surface.normal=[-0.008594, 0.165149, -0.986231]"]
    # manipulability at q(0): 0.1441
    task_17: ["robot.initial_joint_positions_deg=[115.341, 85.262, -138.231, -65.184, 41.703, 62.391, 33.608]", "surface.stiffness=1027.9", "force_loop.desired_force=16.68", "robot.payload_mass=0.651", "robot.link_mass_scale=[0.745, 1.031, 0.815, 0.74, 1.164, 1.193, 0.939]", "surface.normal=[0.049388, 0.04502, -0.997765]"]
    # manipulability at q(0): 0.0252
    task_18: ["robot.initial_joint_positions_deg=[-63.013, -48.142, -42.543, 16.612, 8.513, -31.245, 43.288]", "surface.stiffness=595.1", "force_loop.desired_force=13.23", "robot.payload_mass=1.776", "robot.link_mass_scale=[0.904, 0.882, 1.027, 1.067, 1.066, 0.93, 1.039]", "surface.normal=[-0.218212, -0.083678, -0.972307]"]
    # manipulability at q(0): 0.0505
    task_19: ["robot.initial_joint_positions_deg=[148.646, -15.547, 104.963, -90.434, 114.82, 95.409, -75.013]", "surface.stiffness=232.0", "force_loop.desired_force=19.49", "robot.payload_mass=2.693", "robot.link_mass_scale=[1.276, 1.062, 1.009, 1.2, 1.091, 0.849, 1.261]", "surface.normal=[-0.0042, 0.00045, -0.999991]"]
    # manipulability at q(0): 0.1086
    task_20: ["robot.initial_joint_positions_deg=[152.847, 59.623, 101.173, -51.938, -106.398, -64.951, -21.337]", "surface.stiffness=3629.9", "force_loop.desired_force=17.63", "robot.payload_mass=0.948", "robot.link_mass_scale=[1.005, 1.057, 1.133, 0.788, 0.869, 1.138, 1.041]", "surface.normal=[0.060646, 0.167162, -0.984062]"]
    # manipulability at q(0): 0.0421
    task_21: ["robot.initial_joint_positions_deg=[-127.064, 17.691, 72.193, 63.843, 27.091, -79.796, -131.122]", "surface.stiffness=881.5", "force_loop.desired_force=18.12", "robot.payload_mass=1.379", "robot.link_mass_scale=[1.153, 0.991, 1.125, 0.89, 1.234, 0.859, 0.704]", "surface.normal=[0.101072, -0.049468, -0.993649]"]
    # manipulability at q(0): 0.0241
    task_22: ["robot.initial_joint_positions_deg=[51.631, -15.256, -111.149, 35.356, 76.486, -72.589, 59.63]", "surface.stiffness=3184.8", "force_loop.desired_force=6.93", "robot.payload_mass=2.814", "robot.link_mass_scale=[0.715, 0.811, 0.845, 1.139, 1.016, 0.979, 0.834]", "surface.normal=[0.106626, -0.062951, -0.992304]"]
    # manipulability at q(0): 0.1429
    task_23: ["robot.initial_joint_positions_deg=[78.479, -82.705, -77.314, 66.174, -14.979, 81.393, 32.024]", "surface.stiffness=429.0", "force_loop.desired_force=8.78", "robot.payload_mass=1.483", "robot.link_mass_scale=[0.983, 1.193, 0.804, 1.211, 1.233, 0.745, 0.706]", "surface.normal=[0.104291, 0.25135, -0.962261]"]
