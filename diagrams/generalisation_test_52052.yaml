# Generalisation study: 48 seeded random tasks x 1 controllers (written by
# tools/generalisation_cases.py --seed 52052 --out diagrams/generalisation_test_52052.yaml --controllers model_free --count 48; edit that tool, not this file).
#   .venv/bin/drake-afc sweep diagrams/generalisation_test_52052.yaml --out results/generalisation_test_52052 --workers 2
#   .venv/bin/python tools/generalisation_report.py results/generalisation_test_52052 --sweep diagrams/generalisation_test_52052.yaml --out docs/generalisation_test_52052.md
# draws rejected: 13 out of reach, 37 posture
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
    # manipulability at q(0): 0.1004
    task_00: ["robot.initial_joint_positions_deg=[30.115, -83.39, -62.743, -59.556, -1.989, -51.137, 84.893]", "surface.stiffness=1019.7", "force_loop.desired_force=3.8", "robot.payload_mass=0.185", "robot.link_mass_scale=[1.016, 1.166, 1.143, 1.05, 1.253, 1.06, 1.169]", "surface.normal=[0.143204, -0.206515, -0.967907]"]
    # manipulability at q(0): 0.1392
    task_01: ["robot.initial_joint_positions_deg=[125.963, 82.573, -65.148, -89.804, 148.145, -89.289, 134.224]", "surface.stiffness=694.5", "force_loop.desired_force=17.1", "robot.payload_mass=0.695", "robot.link_mass_scale=[0.784, 0.885, 0.778, 1.059, 1.02, 1.151, 1.266]", "surface.normal=[-0.061694, -0.307506, -0.949544]"]
    # manipulability at q(0): 0.0312
    task_02: ["robot.initial_joint_positions_deg=[75.628, -3.524, -122.132, 62.316, -12.312, 59.014, 139.092]", "surface.stiffness=350.5", "force_loop.desired_force=6.49", "robot.payload_mass=1.916", "robot.link_mass_scale=[0.841, 0.859, 1.259, 0.853, 1.119, 1.017, 0.989]", "surface.normal=[-0.038224, 0.020419, -0.999061]"]
    # manipulability at q(0): 0.0686
    task_03: ["robot.initial_joint_positions_deg=[94.03, -16.42, -139.35, -66.47, -143.077, -49.878, 11.594]", "surface.stiffness=113.1", "force_loop.desired_force=8.73", "robot.payload_mass=2.894", "robot.link_mass_scale=[0.855, 1.231, 1.031, 0.761, 0.711, 0.879, 0.933]", "surface.normal=[0.069343, -0.177709, -0.981637]"]
    # manipulability at q(0): 0.0717
    task_04: ["robot.initial_joint_positions_deg=[-100.903, 25.405, -19.678, 74.857, 115.625, -72.484, -100.306]", "surface.stiffness=166.8", "force_loop.desired_force=16.22", "robot.payload_mass=2.317", "robot.link_mass_scale=[1.215, 1.19, 0.975, 0.962, 1.271, 0.765, 1.179]", "surface.normal=[0.134979, 0.12958, -0.982339]"]
    # manipulability at q(0): 0.0739
    task_05: ["robot.initial_joint_positions_deg=[145.255, 61.113, -115.24, -39.904, -152.295, 54.713, -68.973]", "surface.stiffness=3191.2", "force_loop.desired_force=13.14", "robot.payload_mass=0.628", "robot.link_mass_scale=[1.152, 0.797, 1.288, 1.255, 0.786, 1.258, 1.282]", "surface.normal=[0.071169, 0.219703, -0.972967]"]
    # manipulability at q(0): 0.0276
    task_06: ["robot.initial_joint_positions_deg=[61.655, -19.336, -72.52, -86.931, -47.814, 14.627, -25.043]", "surface.stiffness=6926.9", "force_loop.desired_force=2.87", "robot.payload_mass=0.032", "robot.link_mass_scale=[0.757, 1.004, 1.01, 1.292, 1.234, 0.979, 0.728]", "surface.normal=[-0.171479, -0.058903, -0.983425]"]
    # manipulability at q(0): 0.0939
    task_07: ["robot.initial_joint_positions_deg=[83.171, 39.641, -122.268, 103.902, -147.232, 83.486, 156.951]", "surface.stiffness=8502.8", "force_loop.desired_force=8.25", "robot.payload_mass=1.478", "robot.link_mass_scale=[0.875, 0.775, 0.787, 1.202, 0.9, 1.279, 0.856]", "surface.normal=[0.023987, -0.036481, -0.999046]"]
    # manipulability at q(0): 0.0274
    task_08: ["robot.initial_joint_positions_deg=[88.657, 56.411, -65.589, -10.137, 42.024, 69.801, 49.044]", "surface.stiffness=339.5", "force_loop.desired_force=14.67", "robot.payload_mass=0.274", "robot.link_mass_scale=[0.901, 0.793, 1.18, 0.872, 1.277, 1.174, 1.031]", "surface.normal=[0.305636, 0.050167, -0.950826]"]
    # manipulability at q(0): 0.0890
    task_09: ["robot.initial_joint_positions_deg=[-74.036, 41.216, -28.909, 61.573, -128.487, 77.444, 82.611]", "surface.stiffness=6315.8", "force_loop.desired_force=11.26", "robot.payload_mass=2.327", "robot.link_mass_scale=[0.777, 1.285, 1.157, 1.134, 0.813, 0.792, 1.24]", "surface.normal=[-0.191287, -0.210252, -0.958751]"]
    # manipulability at q(0): 0.0221
    task_10: ["robot.initial_joint_positions_deg=[135.863, 30.689, 140.357, 25.344, -46.717, -23.15, 35.843]", "surface.stiffness=277.2", "force_loop.desired_force=17.01", "robot.payload_mass=0.599", "robot.link_mass_scale=[0.955, 1.266, 0.752, 0.984, 1.021, 0.909, 0.889]", "surface.normal=[-0.110528, -0.281394, -0.953206]"]
    # manipulability at q(0): 0.0946
    task_11: ["robot.initial_joint_positions_deg=[140.097, -23.68, -41.438, 82.001, 13.551, -60.593, -135.733]", "surface.stiffness=1057.7", "force_loop.desired_force=12.83", "robot.payload_mass=1.014", "robot.link_mass_scale=[1.281, 1.173, 1.3, 0.802, 0.941, 1.032, 0.903]", "surface.normal=[0.222355, -0.145617, -0.96403]"]
    # manipulability at q(0): 0.1164
    task_12: ["robot.initial_joint_positions_deg=[103.646, 84.962, -10.859, 104.927, -149.069, 70.926, -1.865]", "surface.stiffness=845.5", "force_loop.desired_force=2.87", "robot.payload_mass=1.531", "robot.link_mass_scale=[0.763, 1.216, 1.182, 1.12, 1.029, 0.987, 0.925]", "surface.normal=[-0.01202, 0.0328, -0.99939]"]
    # manipulability at q(0): 0.0515
    task_13: ["robot.initial_joint_positions_deg=[109.075, 50.321, 85.672, -60.237, 151.031, 26.075, 152.183]", "surface.stiffness=635.2", "force_loop.desired_force=13.26", "robot.payload_mass=2.167", "robot.link_mass_scale=[0.944, 0.961, 0.797, 0.957, 0.947, 1.093, 1.127]", "surface.normal=[-0.287987, 0.048884, -0.956386]"]
    # manipulability at q(0): 0.0744
    task_14: ["robot.initial_joint_positions_deg=[86.107, 12.168, -15.85, -99.053, -86.149, 48.595, 111.739]", "surface.stiffness=268.6", "force_loop.desired_force=11.63", "robot.payload_mass=0.994", "robot.link_mass_scale=[0.857, 0.762, 1.13, 0.704, 0.982, 0.9, 1.196]", "surface.normal=[0.026129, 0.197918, -0.97987]"]
    # manipulability at q(0): 0.0244
    task_15: ["robot.initial_joint_positions_deg=[36.684, -6.285, -101.786, -89.384, -36.795, -60.571, 96.775]", "surface.stiffness=187.3", "force_loop.desired_force=18.69", "robot.payload_mass=0.022", "robot.link_mass_scale=[0.709, 1.15, 0.794, 0.753, 1.29, 1.141, 0.742]", "surface.normal=[-0.075496, -0.226408, -0.971102]"]
    # manipulability at q(0): 0.0811
    task_16: ["robot.initial_joint_positions_deg=[114.428, -15.789, -139.472, -63.014, 76.585, -90.352, 106.057]", "surface.stiffness=8762.8", "force_loop.desired_force=10.38", "robot.payload_mass=1.352", "robot.link_mass_scale=[0.919, 1.066, 1.159, 1.295, 0.736, 0.729, 0.758]", "surface.normal=[-0.023504, 0.019802, -0.999528]"]
    # manipulability at q(0): 0.1127
    task_17: ["robot.initial_joint_positions_deg=[42.457, -61.285, -108.293, 47.622, 47.458, 103.561, 32.617]", "surface.stiffness=641.7", "force_loop.desired_force=16.37", "robot.payload_mass=1.095", "robot.link_mass_scale=[1.106, 1.011, 0.915, 1.271, 1.205, 1.283, 1.06]", "surface.normal=[-0.240294, 0.062593, -0.96868]"]
    # manipulability at q(0): 0.0598
    task_18: ["robot.initial_joint_positions_deg=[82.61, -14.76, -141.05, 100.038, 51.027, -62.161, -73.115]", "surface.stiffness=235.1", "force_loop.desired_force=3.84", "robot.payload_mass=0.229", "robot.link_mass_scale=[0.955, 1.264, 1.215, 1.292, 1.265, 0.935, 1.115]", "surface.normal=[0.16046, 0.037166, -0.986342]"]
    # manipulability at q(0): 0.0502
    task_19: ["robot.initial_joint_positions_deg=[132.761, -64.01, 122.213, 68.824, -89.329, -22.944, -136.738]", "surface.stiffness=458.4", "force_loop.desired_force=7.14", "robot.payload_mass=2.703", "robot.link_mass_scale=[1.228, 1.214, 1.18, 0.958, 1.22, 0.724, 1.229]", "surface.normal=[-0.177928, 0.021677, -0.983805]"]
    # manipulability at q(0): 0.0266
    task_20: ["robot.initial_joint_positions_deg=[-61.456, -19.053, -42.273, -30.475, -35.639, -82.055, -12.623]", "surface.stiffness=816.5", "force_loop.desired_force=5.23", "robot.payload_mass=1.062", "robot.link_mass_scale=[1.184, 0.79, 1.241, 1.033, 0.96, 0.968, 0.812]", "surface.normal=[0.056601, 0.197982, -0.97857]"]
    # manipulability at q(0): 0.0953
    task_21: ["robot.initial_joint_positions_deg=[52.77, 65.884, 113.461, 33.339, -88.522, 83.546, -49.139]", "surface.stiffness=3431.0", "force_loop.desired_force=18.3", "robot.payload_mass=0.732", "robot.link_mass_scale=[0.983, 1.182, 1.194, 1.096, 1.268, 0.814, 0.966]", "surface.normal=[-0.039276, 0.002698, -0.999225]"]
    # manipulability at q(0): 0.0605
    task_22: ["robot.initial_joint_positions_deg=[-141.607, -66.847, 117.394, -70.196, -110.902, -17.8, -38.218]", "surface.stiffness=115.3", "force_loop.desired_force=3.12", "robot.payload_mass=0.246", "robot.link_mass_scale=[0.904, 0.91, 0.851, 0.909, 0.86, 0.748, 0.783]", "surface.normal=[-0.201848, -0.009414, -0.979372]"]
    # manipulability at q(0): 0.0250
    task_23: ["robot.initial_joint_positions_deg=[-10.922, 10.73, -87.208, 61.39, 118.169, 100.906, -12.692]", "surface.stiffness=135.4", "force_loop.desired_force=3.74", "robot.payload_mass=1.467", "robot.link_mass_scale=[1.238, 1.087, 1.033, 1.166, 0.714, 0.88, 0.852]", "surface.normal=[0.092493, 0.091259, -0.991522]"]
    # manipulability at q(0): 0.0696
    task_24: ["robot.initial_joint_positions_deg=[-16.828, 57.984, 109.185, -26.785, -134.995, -73.005, 156.866]", "surface.stiffness=282.7", "force_loop.desired_force=6.15", "robot.payload_mass=2.39", "robot.link_mass_scale=[1.078, 1.003, 1.133, 0.855, 0.814, 0.925, 1.02]", "surface.normal=[-0.029052, -0.026059, -0.999238]"]
    # manipulability at q(0): 0.1325
    task_25: ["robot.initial_joint_positions_deg=[-43.353, -69.579, 61.775, -58.667, 51.913, -95.141, 13.932]", "surface.stiffness=2566.8", "force_loop.desired_force=7.33", "robot.payload_mass=1.296", "robot.link_mass_scale=[1.105, 0.978, 0.938, 1.027, 0.759, 1.218, 0.822]", "surface.normal=[0.106972, -0.09861, -0.98936]"]
    # manipulability at q(0): 0.0818
    task_26: ["robot.initial_joint_positions_deg=[-150.798, -65.153, 96.94, 63.128, 74.897, -33.827, -30.743]", "surface.stiffness=8925.9", "force_loop.desired_force=19.39", "robot.payload_mass=1.626", "robot.link_mass_scale=[1.192, 1.163, 1.185, 0.912, 0.899, 1.103, 1.024]", "surface.normal=[0.170646, -0.03315, -0.984775]"]
    # manipulability at q(0): 0.0937
    task_27: ["robot.initial_joint_positions_deg=[-0.91, 62.91, -31.594, 91.393, 23.991, -15.697, 92.199]", "surface.stiffness=7467.3", "force_loop.desired_force=12.86", "robot.payload_mass=2.193", "robot.link_mass_scale=[1.271, 1.242, 1.135, 1.017, 1.031, 0.859, 1.222]", "surface.normal=[0.034857, 0.108445, -0.993491]"]
    # manipulability at q(0): 0.0750
    task_28: ["robot.initial_joint_positions_deg=[144.671, 35.915, -60.557, 70.981, -35.361, -44.807, -70.212]", "surface.stiffness=236.7", "force_loop.desired_force=2.75", "robot.payload_mass=2.166", "robot.link_mass_scale=[1.233, 0.863, 0.822, 0.705, 1.071, 0.871, 1.08]", "surface.normal=[-0.035238, -0.0475, -0.99825]"]
    # manipulability at q(0): 0.0661
    task_29: ["robot.initial_joint_positions_deg=[37.345, -28.247, 98.761, 70.618, 102.184, 76.179, -112.006]", "surface.stiffness=6595.0", "force_loop.desired_force=2.73", "robot.payload_mass=0.566", "robot.link_mass_scale=[0.953, 0.913, 0.883, 0.914, 1.277, 0.74, 0.773]", "surface.normal=[0.270268, -0.126002, -0.954504]"]
    # manipulability at q(0): 0.1335
    task_30: ["robot.initial_joint_positions_deg=[-28.812, -71.411, -104.493, -82.794, -75.907, -74.741, -107.694]", "surface.stiffness=2011.5", "force_loop.desired_force=13.92", "robot.payload_mass=1.082", "robot.link_mass_scale=[1.23, 1.127, 1.017, 0.776, 0.852, 1.003, 0.891]", "surface.normal=[-0.004143, 0.272977, -0.962012]"]
    # manipulability at q(0): 0.0317
    task_31: ["robot.initial_joint_positions_deg=[6.672, -56.554, 36.052, 23.104, 129.096, -31.392, -152.528]", "surface.stiffness=879.5", "force_loop.desired_force=19.9", "robot.payload_mass=0.543", "robot.link_mass_scale=[1.125, 0.966, 0.852, 0.925, 0.808, 0.805, 1.053]", "surface.normal=[0.02145, -0.101005, -0.994655]"]
    # manipulability at q(0): 0.0618
    task_32: ["robot.initial_joint_positions_deg=[-129.801, 39.83, 150.482, -54.562, -74.895, 45.402, 11.601]", "surface.stiffness=6318.4", "force_loop.desired_force=7.86", "robot.payload_mass=1.881", "robot.link_mass_scale=[1.139, 1.216, 1.26, 1.066, 1.188, 0.962, 1.093]", "surface.normal=[0.042709, -0.188632, -0.981119]"]
    # manipulability at q(0): 0.0998
    task_33: ["robot.initial_joint_positions_deg=[-53.691, -54.143, 85.773, 43.881, -93.649, -77.429, 105.501]", "surface.stiffness=101.8", "force_loop.desired_force=14.48", "robot.payload_mass=2.717", "robot.link_mass_scale=[0.856, 1.255, 1.145, 0.851, 0.734, 0.973, 1.117]", "surface.normal=[0.010026, 0.337456, -0.941288]"]
    # manipulability at q(0): 0.0856
    task_34: ["robot.initial_joint_positions_deg=[73.56, 29.718, 2.991, 77.652, 10.305, 100.875, 105.233]", "surface.stiffness=236.0", "force_loop.desired_force=17.26", "robot.payload_mass=0.101", "robot.link_mass_scale=[1.294, 1.124, 1.24, 1.019, 1.063, 1.224, 1.282]", "surface.normal=[-0.179827, -0.18238, -0.966644]"]
    # manipulability at q(0): 0.0949
    task_35: ["robot.initial_joint_positions_deg=[44.544, 79.118, 70.304, 39.596, 87.184, 57.089, -29.776]", "surface.stiffness=404.1", "force_loop.desired_force=8.13", "robot.payload_mass=1.123", "robot.link_mass_scale=[0.873, 1.205, 0.764, 0.785, 0.981, 0.817, 1.107]", "surface.normal=[-0.155432, 0.063402, -0.98581]"]
    # manipulability at q(0): 0.0999
    task_36: ["robot.initial_joint_positions_deg=[21.135, 17.474, 151.234, 93.491, 82.229, 96.679, -32.004]", "surface.stiffness=8408.9", "force_loop.desired_force=15.77", "robot.payload_mass=2.059", "robot.link_mass_scale=[1.18, 1.285, 1.005, 0.833, 1.015, 1.135, 0.949]", "surface.normal=[-0.078812, 0.080678, -0.993619]"]
    # manipulability at q(0): 0.0930
    task_37: ["robot.initial_joint_positions_deg=[-129.969, 93.696, -139.62, -34.56, 130.096, 65.732, -64.214]", "surface.stiffness=1858.7", "force_loop.desired_force=12.33", "robot.payload_mass=1.582", "robot.link_mass_scale=[0.816, 1.23, 0.985, 1.02, 1.261, 1.067, 0.723]", "surface.normal=[0.278573, 0.00976, -0.960366]"]
    # manipulability at q(0): 0.1110
    task_38: ["robot.initial_joint_positions_deg=[-46.383, 77.015, 94.82, 56.422, -92.28, -52.934, 27.415]", "surface.stiffness=5766.7", "force_loop.desired_force=18.96", "robot.payload_mass=2.602", "robot.link_mass_scale=[1.066, 1.014, 0.872, 0.988, 0.776, 0.778, 0.835]", "surface.normal=[-0.133827, -0.069086, -0.988594]"]
    # manipulability at q(0): 0.0356
    task_39: ["robot.initial_joint_positions_deg=[124.11, 37.655, -3.819, 46.155, -43.508, -15.479, -42.259]", "surface.stiffness=228.9", "force_loop.desired_force=19.12", "robot.payload_mass=2.897", "robot.link_mass_scale=[1.14, 0.748, 1.272, 0.971, 1.128, 1.25, 1.039]", "surface.normal=[0.145883, 0.132494, -0.980389]"]
    # manipulability at q(0): 0.0717
    task_40: ["robot.initial_joint_positions_deg=[53.293, -54.296, -116.45, -82.547, 11.82, -20.101, 10.197]", "surface.stiffness=462.3", "force_loop.desired_force=3.18", "robot.payload_mass=1.306", "robot.link_mass_scale=[0.826, 0.71, 1.04, 1.07, 0.982, 1.188, 1.261]", "surface.normal=[-9.4e-05, -0.000921, -1.0]"]
    # manipulability at q(0): 0.0589
    task_41: ["robot.initial_joint_positions_deg=[75.929, -8.552, -55.903, 71.613, 94.738, 101.505, 36.481]", "surface.stiffness=150.1", "force_loop.desired_force=15.87", "robot.payload_mass=0.957", "robot.link_mass_scale=[0.938, 0.855, 1.254, 0.77, 0.863, 1.07, 0.943]", "surface.normal=[-0.05256, -0.02013, -0.998415]"]
    # manipulability at q(0): 0.0404
    task_42: ["robot.initial_joint_positions_deg=[-152.334, 60.197, 77.434, 14.155, -85.514, -82.11, 117.918]", "surface.stiffness=2617.2", "force_loop.desired_force=17.28", "robot.payload_mass=2.841", "robot.link_mass_scale=[1.13, 0.862, 1.29, 0.967, 1.239, 1.171, 0.782]", "surface.normal=[0.007191, 0.029205, -0.999548]"]
    # manipulability at q(0): 0.0449
    task_43: ["robot.initial_joint_positions_deg=[-32.136, -29.903, 55.616, -99.287, 35.578, 13.059, 117.613]", "surface.stiffness=3858.7", "force_loop.desired_force=4.85", "robot.payload_mass=1.683", "robot.link_mass_scale=[0.912, 1.277, 0.994, 0.76, 1.211, 1.129, 0.957]", "surface.normal=[-0.064822, -0.044777, -0.996892]"]
    # manipulability at q(0): 0.1148
    task_44: ["robot.initial_joint_positions_deg=[-21.856, 87.285, 104.408, -72.178, -134.301, -33.924, -151.257]", "surface.stiffness=4571.6", "force_loop.desired_force=8.3", "robot.payload_mass=1.515", "robot.link_mass_scale=[1.057, 0.841, 0.732, 0.979, 1.095, 1.045, 0.872]", "surface.normal=[-0.035016, 0.01291, -0.999303]"]
    # manipulability at q(0): 0.1134
    task_45: ["robot.initial_joint_positions_deg=[-89.195, -29.13, 5.118, 100.268, -60.209, 82.703, -77.287]", "surface.stiffness=2409.7", "force_loop.desired_force=19.87", "robot.payload_mass=2.984", "robot.link_mass_scale=[0.718, 0.926, 1.065, 0.931, 0.901, 1.08, 0.786]", "surface.normal=[-0.005901, 0.066849, -0.997746]"]
    # manipulability at q(0): 0.1240
    task_46: ["robot.initial_joint_positions_deg=[75.887, 83.221, 101.697, -100.16, 137.643, 99.687, -14.274]", "surface.stiffness=499.3", "force_loop.desired_force=12.43", "robot.payload_mass=2.568", "robot.link_mass_scale=[1.236, 0.733, 1.117, 1.112, 1.111, 0.824, 1.182]", "surface.normal=[0.04692, 0.006716, -0.998876]"]
    # manipulability at q(0): 0.0441
    task_47: ["robot.initial_joint_positions_deg=[47.654, -7.243, -123.359, -61.63, 98.612, 59.977, 86.159]", "surface.stiffness=310.5", "force_loop.desired_force=6.82", "robot.payload_mass=0.811", "robot.link_mass_scale=[1.296, 1.038, 1.048, 0.939, 0.982, 0.714, 0.855]", "surface.normal=[-0.060089, 0.044745, -0.99719]"]
