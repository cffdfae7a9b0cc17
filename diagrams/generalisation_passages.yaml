# Generalisation study through wrist passages (q6(0) within 15 deg of 0, the walked path below w = 0.002): 24 seeded random tasks x 3 controllers (written by
# tools/generalisation_cases.py --seed 0 --out diagrams/generalisation_passages.yaml --controllers model_free,nominal_prior,reference --singular-passages; edit that tool, not this file).
#   .venv/bin/drake-afc sweep diagrams/generalisation_passages.yaml --out results/generalisation_passages --workers 2
#   .venv/bin/python tools/generalisation_report.py results/generalisation_passages --sweep diagrams/generalisation_passages.yaml --out docs/generalisation_passages.md
# draws rejected: 3048 posture, 4060 no singular passage, 803 initial error not correctable in 1 s, 772 out of reach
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
    nominal_prior: ["controller=!AdaptiveFuzzy {initial_weights: {kind: nominal_prior}}"]
    reference: ["controller=!ReferenceImpedance {force_mode: track}"]
  task:
    # manipulability at q(0): 0.0058; along the walked path: 0.00085
    task_00: ["robot.initial_joint_positions_deg=[19.71, -3.348, 122.04, -89.422, 60.023, 5.244, -102.246]", "surface.stiffness=7715.3", "force_loop.desired_force=5.59", "robot.payload_mass=1.537", "robot.link_mass_scale=[0.714, 0.798, 1.23, 1.174, 1.034, 0.833, 1.035]", "surface.normal=[-0.060778, 0.110726, -0.991991]"]
    # manipulability at q(0): 0.0081; along the walked path: 0.00107
    task_01: ["robot.initial_joint_positions_deg=[22.185, 5.452, 27.789, -84.893, -125.954, -3.648, -129.502]", "surface.stiffness=2576.1", "force_loop.desired_force=2.43", "robot.payload_mass=1.767", "robot.link_mass_scale=[0.91, 1.151, 1.181, 0.769, 0.94, 0.913, 1.083]", "surface.normal=[0.014318, 0.024611, -0.999595]"]
    # manipulability at q(0): 0.0549; along the walked path: 0.00126
    task_02: ["robot.initial_joint_positions_deg=[102.4, 30.87, -96.077, 92.156, 20.371, -14.284, -151.386]", "surface.stiffness=1277.5", "force_loop.desired_force=11.51", "robot.payload_mass=2.466", "robot.link_mass_scale=[0.8, 1.011, 1.21, 0.732, 1.009, 0.859, 1.28]", "surface.normal=[-0.02399, 0.01999, -0.999512]"]
    # manipulability at q(0): 0.0076; along the walked path: 0.00177
    task_03: ["robot.initial_joint_positions_deg=[-13.984, -43.752, -36.275, 18.504, 151.399, 3.161, -22.16]", "surface.stiffness=123.2", "force_loop.desired_force=13.6", "robot.payload_mass=2.451", "robot.link_mass_scale=[0.968, 0.822, 0.817, 1.188, 1.01, 0.893, 1.025]", "surface.normal=[0.006236, 0.238187, -0.971199]"]
    # manipulability at q(0): 0.0225; along the walked path: 0.00105
    task_04: ["robot.initial_joint_positions_deg=[-68.813, 64.311, 12.946, 32.486, -126.965, 6.876, -70.041]", "surface.stiffness=2533.6", "force_loop.desired_force=17.16", "robot.payload_mass=2.904", "robot.link_mass_scale=[1.223, 1.212, 1.126, 1.088, 0.956, 0.905, 1.021]", "surface.normal=[0.007163, 0.013848, -0.999878]"]
    # manipulability at q(0): 0.0467; along the walked path: 0.00033
    task_05: ["robot.initial_joint_positions_deg=[4.523, -53.644, 97.16, -79.543, -127.455, 0.808, -77.175]", "surface.stiffness=687.4", "force_loop.desired_force=8.05", "robot.payload_mass=1.534", "robot.link_mass_scale=[1.199, 0.852, 0.952, 0.897, 0.703, 1.054, 1.123]", "surface.normal=[-0.070462, 0.014044, -0.997416]"]
    # manipulability at q(0): 0.0158; along the walked path: 0.00078
    task_06: ["robot.initial_joint_positions_deg=[57.373, -75.634, -117.475, 66.76, 102.325, -2.627, -149.725]", "surface.stiffness=323.4", "force_loop.desired_force=19.16", "robot.payload_mass=0.362", "robot.link_mass_scale=[0.73, 1.083, 1.244, 1.285, 0.926, 0.899, 1.081]", "surface.normal=[0.034081, 0.026378, -0.999071]"]
    # manipulability at q(0): 0.0083; along the walked path: 0.00169
    task_07: ["robot.initial_joint_positions_deg=[46.394, 9.405, 85.281, -58.171, 56.359, 6.981, -131.234]", "surface.stiffness=790.4", "force_loop.desired_force=19.54", "robot.payload_mass=0.869", "robot.link_mass_scale=[0.924, 1.299, 1.255, 1.268, 0.826, 1.249, 1.162]", "surface.normal=[-0.051417, 0.070893, -0.996158]"]
    # manipulability at q(0): 0.0085; along the walked path: 0.00194
    task_08: ["robot.initial_joint_positions_deg=[-2.682, 9.993, 117.254, -57.531, -125.816, -5.167, 25.846]", "surface.stiffness=1678.4", "force_loop.desired_force=16.37", "robot.payload_mass=2.608", "robot.link_mass_scale=[1.084, 1.001, 0.879, 0.753, 1.286, 1.063, 0.963]", "surface.normal=[-0.248528, -0.143008, -0.95801]"]
    # manipulability at q(0): 0.0263; along the walked path: 0.00142
    task_09: ["robot.initial_joint_positions_deg=[-44.612, 52.963, 21.094, 79.943, -108.588, 1.935, 42.325]", "surface.stiffness=5395.2", "force_loop.desired_force=14.53", "robot.payload_mass=2.349", "robot.link_mass_scale=[0.823, 0.957, 1.199, 1.179, 0.728, 0.865, 1.024]", "surface.normal=[0.108899, -0.223629, -0.968572]"]
    # manipulability at q(0): 0.0076; along the walked path: 0.00128
    task_10: ["robot.initial_joint_positions_deg=[-88.17, 6.535, 70.573, -50.519, -5.308, 4.375, 156.524]", "surface.stiffness=2469.7", "force_loop.desired_force=5.39", "robot.payload_mass=1.062", "robot.link_mass_scale=[1.256, 0.924, 0.83, 0.823, 0.766, 1.245, 1.259]", "surface.normal=[-0.18711, 0.01899, -0.982155]"]
    # manipulability at q(0): 0.0071; along the walked path: 0.00174
    task_11: ["robot.initial_joint_positions_deg=[1.283, -60.036, -93.407, -11.574, 67.452, 10.943, -91.206]", "surface.stiffness=3077.9", "force_loop.desired_force=4.07", "robot.payload_mass=2.72", "robot.link_mass_scale=[1.076, 0.738, 1.217, 0.979, 1.298, 0.885, 1.016]", "surface.normal=[-0.235109, -0.030779, -0.971481]"]
    # manipulability at q(0): 0.0177; along the walked path: 0.00157
    task_12: ["robot.initial_joint_positions_deg=[78.275, -42.221, 74.696, -35.285, -123.375, -6.726, -90.338]", "surface.stiffness=5366.9", "force_loop.desired_force=16.35", "robot.payload_mass=0.606", "robot.link_mass_scale=[0.783, 1.002, 0.755, 1.286, 0.952, 1.034, 0.714]", "surface.normal=[0.015402, 0.029039, -0.99946]"]
    # manipulability at q(0): 0.0183; along the walked path: 0.00115
    task_13: ["robot.initial_joint_positions_deg=[93.91, -70.352, 31.371, -24.017, -48.174, 8.821, -59.536]", "surface.stiffness=4008.1", "force_loop.desired_force=19.4", "robot.payload_mass=2.182", "robot.link_mass_scale=[1.034, 0.835, 1.166, 1.088, 1.193, 1.03, 1.049]", "surface.normal=[0.25455, 0.118719, -0.959745]"]
    # manipulability at q(0): 0.0073; along the walked path: 0.00157
    task_14: ["robot.initial_joint_positions_deg=[-150.447, 37.125, 45.166, 24.978, -109.954, 5.977, 100.128]", "surface.stiffness=2026.0", "force_loop.desired_force=9.43", "robot.payload_mass=1.792", "robot.link_mass_scale=[1.009, 1.1, 0.779, 1.118, 1.052, 0.775, 0.726]", "surface.normal=[0.163014, 0.254648, -0.953195]"]
    # manipulability at q(0): 0.0081; along the walked path: 0.00158
    task_15: ["robot.initial_joint_positions_deg=[124.057, -8.275, 133.404, 56.958, 50.644, -5.438, -60.455]", "surface.stiffness=4805.6", "force_loop.desired_force=2.47", "robot.payload_mass=0.603", "robot.link_mass_scale=[0.727, 1.178, 1.204, 1.165, 0.871, 1.006, 1.001]", "surface.normal=[0.175406, -0.040132, -0.983678]"]
    # manipulability at q(0): 0.0077; along the walked path: 0.00164
    task_16: ["robot.initial_joint_positions_deg=[-28.961, -2.074, 55.689, 76.499, -65.404, -8.129, 39.739]", "surface.stiffness=748.2", "force_loop.desired_force=8.79", "robot.payload_mass=2.096", "robot.link_mass_scale=[0.907, 0.915, 1.074, 1.252, 1.248, 0.764, 0.947]", "surface.normal=[0.280723, 0.013497, -0.959694]"]
    # manipulability at q(0): 0.0052; along the walked path: 0.00155
    task_17: ["robot.initial_joint_positions_deg=[-135.729, 26.763, -75.215, -54.522, -95.608, -2.695, 108.026]", "surface.stiffness=1767.6", "force_loop.desired_force=19.14", "robot.payload_mass=0.881", "robot.link_mass_scale=[1.204, 1.136, 0.859, 0.927, 1.117, 0.882, 1.262]", "surface.normal=[-0.003405, -0.236618, -0.971597]"]
    # manipulability at q(0): 0.0649; along the walked path: 0.00166
    task_18: ["robot.initial_joint_positions_deg=[-62.2, 76.385, 87.933, -99.392, -54.493, 11.013, -55.733]", "surface.stiffness=9168.3", "force_loop.desired_force=6.11", "robot.payload_mass=0.237", "robot.link_mass_scale=[0.861, 1.005, 1.098, 0.88, 1.063, 1.17, 0.931]", "surface.normal=[-0.104721, 0.012937, -0.994418]"]
    # manipulability at q(0): 0.0056; along the walked path: 0.00001
    task_19: ["robot.initial_joint_positions_deg=[-104.798, 87.906, 121.499, 15.355, -152.945, -1.669, 77.962]", "surface.stiffness=1506.4", "force_loop.desired_force=4.71", "robot.payload_mass=0.196", "robot.link_mass_scale=[0.753, 0.952, 1.274, 0.842, 1.245, 0.843, 0.74]", "surface.normal=[-0.035356, 0.129666, -0.990927]"]
    # manipulability at q(0): 0.0080; along the walked path: 0.00192
    task_20: ["robot.initial_joint_positions_deg=[-87.242, -0.274, 69.128, 89.188, -118.772, 13.562, -69.001]", "surface.stiffness=7257.9", "force_loop.desired_force=11.98", "robot.payload_mass=0.211", "robot.link_mass_scale=[0.807, 1.096, 0.884, 1.181, 1.121, 1.203, 0.8]", "surface.normal=[0.306459, 0.016003, -0.951749]"]
    # manipulability at q(0): 0.0319; along the walked path: 0.00160
    task_21: ["robot.initial_joint_positions_deg=[-129.854, -52.753, 12.184, -66.569, -57.52, -6.741, 28.238]", "surface.stiffness=342.3", "force_loop.desired_force=16.97", "robot.payload_mass=0.185", "robot.link_mass_scale=[0.887, 1.275, 1.134, 0.909, 1.113, 1.07, 0.858]", "surface.normal=[0.179923, -0.187294, -0.965686]"]
    # manipulability at q(0): 0.0135; along the walked path: 0.00160
    task_22: ["robot.initial_joint_positions_deg=[27.058, -23.125, 18.549, -77.259, -106.578, -4.313, 100.977]", "surface.stiffness=317.3", "force_loop.desired_force=12.98", "robot.payload_mass=2.014", "robot.link_mass_scale=[1.138, 1.175, 1.09, 1.24, 0.935, 1.286, 1.263]", "surface.normal=[-0.011041, 0.144533, -0.989438]"]
    # manipulability at q(0): 0.0619; along the walked path: 0.00197
    task_23: ["robot.initial_joint_positions_deg=[-110.422, 60.791, -86.348, 89.653, -125.433, 11.41, -129.076]", "surface.stiffness=154.2", "force_loop.desired_force=5.28", "robot.payload_mass=0.88", "robot.link_mass_scale=[0.744, 1.045, 1.264, 0.771, 0.822, 1.224, 1.128]", "surface.normal=[-0.318122, -0.101044, -0.94265]"]
