# Generalisation study: 48 seeded random tasks x 1 controllers (written by
# tools/generalisation_cases.py --seed 36036 --out diagrams/generalisation_test.yaml --controllers model_free --count 48; edit that tool, not this file).
#   .venv/bin/drake-afc sweep diagrams/generalisation_test.yaml --out results/generalisation_test --workers 2
#   .venv/bin/python tools/generalisation_report.py results/generalisation_test --sweep diagrams/generalisation_test.yaml --out docs/generalisation_test.md
# draws rejected: 34 posture, 10 out of reach, 1 initial error not correctable in 1 s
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
    # manipulability at q(0): 0.0435
    task_00: ["robot.initial_joint_positions_deg=[-124.611, -7.657, 127.772, 66.48, -77.045, 99.245, -140.207]", "surface.stiffness=409.1", "force_loop.desired_force=7.29", "robot.payload_mass=2.307", "robot.link_mass_scale=[0.917, 1.141, 0.771, 1.214, 0.947, 1.088, 0.996]", "surface.normal=[0.121572, -0.210197, -0.970071]"]
    # manipulability at q(0): 0.0756
    task_01: ["robot.initial_joint_positions_deg=[-114.83, -61.9, -145.024, -42.622, -36.674, 30.39, -50.838]", "surface.stiffness=1153.7", "force_loop.desired_force=9.44", "robot.payload_mass=0.818", "robot.link_mass_scale=[0.917, 0.797, 1.267, 1.182, 1.079, 0.888, 1.106]", "surface.normal=[0.022759, 0.017786, -0.999583]"]
    # manipulability at q(0): 0.0411
    task_02: ["robot.initial_joint_positions_deg=[-30.012, 19.041, 65.392, 54.367, 66.13, 87.752, 26.386]", "surface.stiffness=5627.8", "force_loop.desired_force=10.67", "robot.payload_mass=1.381", "robot.link_mass_scale=[0.988, 1.094, 0.999, 1.178, 1.212, 1.166, 0.717]", "surface.normal=[0.045441, 0.025726, -0.998636]"]
    # manipulability at q(0): 0.0459
    task_03: ["robot.initial_joint_positions_deg=[113.608, 34.928, -48.616, 65.966, 56.549, -22.178, 57.657]", "surface.stiffness=148.8", "force_loop.desired_force=12.34", "robot.payload_mass=1.407", "robot.link_mass_scale=[0.96, 1.233, 0.967, 1.264, 0.764, 1.012, 0.742]", "surface.normal=[0.001737, 0.018815, -0.999821]"]
    # manipulability at q(0): 0.0403
    task_04: ["robot.initial_joint_positions_deg=[-8.7, 19.511, -60.086, -32.242, -44.537, -105.159, 120.52]", "surface.stiffness=117.5", "force_loop.desired_force=5.59", "robot.payload_mass=1.096", "robot.link_mass_scale=[0.974, 0.916, 0.797, 1.152, 0.948, 1.04, 1.253]", "surface.normal=[0.070851, -0.182665, -0.980619]"]
    # manipulability at q(0): 0.0683
    task_05: ["robot.initial_joint_positions_deg=[-121.027, -44.598, 86.25, -85.782, -149.525, 46.637, -47.202]", "surface.stiffness=222.0", "force_loop.desired_force=9.52", "robot.payload_mass=1.998", "robot.link_mass_scale=[0.987, 0.756, 0.879, 0.815, 0.975, 0.733, 1.093]", "surface.normal=[-0.111306, 0.026841, -0.993424]"]
    # manipulability at q(0): 0.0663
    task_06: ["robot.initial_joint_positions_deg=[77.663, 66.148, -92.281, -106.759, -80.224, 37.824, 114.943]", "surface.stiffness=976.9", "force_loop.desired_force=18.22", "robot.payload_mass=1.555", "robot.link_mass_scale=[0.939, 0.887, 1.182, 0.893, 1.179, 1.055, 1.187]", "surface.normal=[0.087366, 0.282009, -0.955426]"]
    # manipulability at q(0): 0.0547
    task_07: ["robot.initial_joint_positions_deg=[-75.458, 17.297, 77.783, -70.114, -16.533, -98.337, 117.722]", "surface.stiffness=1328.9", "force_loop.desired_force=15.29", "robot.payload_mass=2.142", "robot.link_mass_scale=[1.197, 1.02, 1.005, 1.074, 0.942, 1.038, 0.82]", "surface.normal=[0.01133, 0.32469, -0.945753]"]
    # manipulability at q(0): 0.1289
    task_08: ["robot.initial_joint_positions_deg=[-37.295, 41.041, -20.809, -66.706, -97.137, 104.053, 33.45]", "surface.stiffness=383.6", "force_loop.desired_force=6.27", "robot.payload_mass=1.103", "robot.link_mass_scale=[1.007, 0.765, 1.147, 0.976, 1.24, 1.261, 0.74]", "surface.normal=[-0.024112, 0.159754, -0.986862]"]
    # manipulability at q(0): 0.0298
    task_09: ["robot.initial_joint_positions_deg=[-98.121, -12.92, -78.007, -62.687, 89.551, -86.743, 100.454]", "surface.stiffness=1222.1", "force_loop.desired_force=19.3", "robot.payload_mass=2.115", "robot.link_mass_scale=[0.754, 1.078, 1.222, 0.794, 1.069, 0.794, 0.741]", "surface.normal=[-0.009483, 0.03353, -0.999393]"]
    # manipulability at q(0): 0.0306
    task_10: ["robot.initial_joint_positions_deg=[-115.446, -34.883, -42.89, -80.788, -76.814, -24.282, 43.911]", "surface.stiffness=3247.0", "force_loop.desired_force=2.56", "robot.payload_mass=1.376", "robot.link_mass_scale=[0.99, 1.154, 1.098, 0.755, 0.86, 0.798, 1.245]", "surface.normal=[-0.036083, 0.08684, -0.995569]"]
    # manipulability at q(0): 0.0785
    task_11: ["robot.initial_joint_positions_deg=[-47.656, 32.928, -78.678, -50.571, 41.909, -106.872, 149.717]", "surface.stiffness=513.7", "force_loop.desired_force=2.35", "robot.payload_mass=1.293", "robot.link_mass_scale=[0.946, 0.751, 1.093, 1.219, 0.735, 0.991, 1.235]", "surface.normal=[-0.26553, 0.04302, -0.963142]"]
    # manipulability at q(0): 0.0986
    task_12: ["robot.initial_joint_positions_deg=[-56.932, 77.101, -10.266, 77.814, -45.097, -25.048, 2.286]", "surface.stiffness=476.0", "force_loop.desired_force=13.09", "robot.payload_mass=2.709", "robot.link_mass_scale=[1.107, 0.877, 1.236, 1.292, 1.096, 1.16, 0.89]", "surface.normal=[0.107555, 0.253166, -0.961425]"]
    # manipulability at q(0): 0.0918
    task_13: ["robot.initial_joint_positions_deg=[-33.103, 67.484, 104.761, -54.165, 122.098, 51.151, 103.103]", "surface.stiffness=4919.1", "force_loop.desired_force=10.96", "robot.payload_mass=0.915", "robot.link_mass_scale=[1.197, 0.964, 0.901, 1.179, 0.861, 1.155, 1.128]", "surface.normal=[-0.045793, 0.056768, -0.997337]"]
    # manipulability at q(0): 0.0770
    task_14: ["robot.initial_joint_positions_deg=[-79.799, -31.088, -25.585, -98.724, -72.061, 73.957, -58.971]", "surface.stiffness=7949.1", "force_loop.desired_force=19.23", "robot.payload_mass=2.432", "robot.link_mass_scale=[0.879, 1.124, 1.025, 0.876, 0.915, 1.251, 0.715]", "surface.normal=[0.013392, -0.143177, -0.989607]"]
    # manipulability at q(0): 0.1480
    task_15: ["robot.initial_joint_positions_deg=[54.73, -94.654, 25.736, -73.359, 107.309, -72.14, 83.846]", "surface.stiffness=2222.4", "force_loop.desired_force=18.69", "robot.payload_mass=0.575", "robot.link_mass_scale=[1.134, 0.936, 1.085, 0.943, 0.971, 1.242, 0.722]", "surface.normal=[0.22354, 0.144774, -0.963883]"]
    # manipulability at q(0): 0.0844
    task_16: ["robot.initial_joint_positions_deg=[29.714, -76.349, 33.606, -42.382, -137.717, -36.562, -116.596]", "surface.stiffness=396.7", "force_loop.desired_force=6.05", "robot.payload_mass=2.116", "robot.link_mass_scale=[1.192, 1.067, 0.96, 0.713, 0.912, 1.158, 0.854]", "surface.normal=[0.049552, 0.01336, -0.998682]"]
    # manipulability at q(0): 0.0345
    task_17: ["robot.initial_joint_positions_deg=[98.581, -73.801, -81.629, 40.404, 117.795, -19.865, -74.829]", "surface.stiffness=8146.4", "force_loop.desired_force=9.46", "robot.payload_mass=2.391", "robot.link_mass_scale=[1.228, 0.845, 0.864, 1.16, 1.144, 1.197, 0.92]", "surface.normal=[0.060283, -0.021709, -0.997945]"]
    # manipulability at q(0): 0.0699
    task_18: ["robot.initial_joint_positions_deg=[6.794, -31.444, 76.185, -53.031, -19.377, -104.121, -61.64]", "surface.stiffness=281.6", "force_loop.desired_force=8.94", "robot.payload_mass=1.963", "robot.link_mass_scale=[0.751, 0.916, 0.95, 0.766, 0.882, 0.827, 1.211]", "surface.normal=[-0.118132, 0.180866, -0.976388]"]
    # manipulability at q(0): 0.1166
    task_19: ["robot.initial_joint_positions_deg=[-54.901, 66.24, 38.98, 91.447, 11.019, -91.066, -92.921]", "surface.stiffness=1494.1", "force_loop.desired_force=15.92", "robot.payload_mass=2.321", "robot.link_mass_scale=[0.893, 0.957, 1.042, 1.27, 0.801, 1.09, 0.775]", "surface.normal=[0.152194, -0.095909, -0.983686]"]
    # manipulability at q(0): 0.0696
    task_20: ["robot.initial_joint_positions_deg=[110.009, 32.381, 105.196, -75.224, 58.76, 57.511, 71.994]", "surface.stiffness=1152.8", "force_loop.desired_force=7.89", "robot.payload_mass=0.949", "robot.link_mass_scale=[1.005, 1.263, 0.964, 1.122, 0.739, 1.159, 1.061]", "surface.normal=[0.233246, 0.10774, -0.966431]"]
    # manipulability at q(0): 0.0900
    task_21: ["robot.initial_joint_positions_deg=[-76.669, -66.316, -119.751, 85.898, -1.023, 48.372, -58.09]", "surface.stiffness=149.7", "force_loop.desired_force=17.05", "robot.payload_mass=1.144", "robot.link_mass_scale=[0.84, 0.799, 1.149, 1.108, 1.087, 1.101, 0.986]", "surface.normal=[-0.125202, -0.285151, -0.95027]"]
    # manipulability at q(0): 0.1352
    task_22: ["robot.initial_joint_positions_deg=[111.262, -97.127, 86.285, 65.85, 149.933, -74.136, -99.54]", "surface.stiffness=5302.0", "force_loop.desired_force=17.58", "robot.payload_mass=2.903", "robot.link_mass_scale=[0.863, 0.756, 1.116, 1.275, 0.853, 0.873, 0.704]", "surface.normal=[0.127399, -0.128849, -0.983447]"]
    # manipulability at q(0): 0.1025
    task_23: ["robot.initial_joint_positions_deg=[77.459, 40.955, 116.259, 58.422, 95.874, 105.876, 96.557]", "surface.stiffness=268.7", "force_loop.desired_force=10.74", "robot.payload_mass=0.604", "robot.link_mass_scale=[0.777, 0.898, 1.064, 0.863, 0.914, 1.01, 1.007]", "surface.normal=[0.297834, -0.030671, -0.954125]"]
    # manipulability at q(0): 0.1153
    task_24: ["robot.initial_joint_positions_deg=[41.758, -62.714, -147.424, 70.072, 80.011, -66.027, -153.97]", "surface.stiffness=846.8", "force_loop.desired_force=18.14", "robot.payload_mass=2.185", "robot.link_mass_scale=[0.79, 1.12, 0.935, 1.056, 0.936, 1.088, 1.069]", "surface.normal=[-0.104084, 0.008119, -0.994535]"]
    # manipulability at q(0): 0.1044
    task_25: ["robot.initial_joint_positions_deg=[-65.33, -42.217, 116.124, -89.694, -78.161, -77.059, 94.994]", "surface.stiffness=8691.5", "force_loop.desired_force=18.64", "robot.payload_mass=2.56", "robot.link_mass_scale=[1.152, 1.084, 1.031, 1.037, 0.914, 0.717, 1.289]", "surface.normal=[0.121879, -0.037476, -0.991837]"]
    # manipulability at q(0): 0.0248
    task_26: ["robot.initial_joint_positions_deg=[24.062, -70.007, 30.073, 8.043, -122.866, 104.939, -113.512]", "surface.stiffness=183.6", "force_loop.desired_force=15.85", "robot.payload_mass=2.178", "robot.link_mass_scale=[1.125, 1.074, 1.076, 0.703, 0.869, 0.839, 0.86]", "surface.normal=[-0.205095, 0.258706, -0.943932]"]
    # manipulability at q(0): 0.0481
    task_27: ["robot.initial_joint_positions_deg=[-49.465, 15.368, -123.775, 87.626, 69.444, -39.185, -83.927]", "surface.stiffness=946.9", "force_loop.desired_force=8.63", "robot.payload_mass=1.65", "robot.link_mass_scale=[1.097, 0.927, 1.111, 1.047, 0.957, 1.195, 1.148]", "surface.normal=[0.17878, -0.007894, -0.983857]"]
    # manipulability at q(0): 0.0482
    task_28: ["robot.initial_joint_positions_deg=[19.688, 73.211, -36.478, 15.723, 55.286, 104.526, -6.01]", "surface.stiffness=7417.8", "force_loop.desired_force=9.75", "robot.payload_mass=0.515", "robot.link_mass_scale=[1.099, 0.874, 0.802, 0.714, 1.026, 0.871, 0.744]", "surface.normal=[0.017528, 0.157177, -0.987415]"]
    # manipulability at q(0): 0.0979
    task_29: ["robot.initial_joint_positions_deg=[78.166, 59.275, -140.613, 42.338, -34.467, -49.852, 21.504]", "surface.stiffness=1866.6", "force_loop.desired_force=13.69", "robot.payload_mass=0.413", "robot.link_mass_scale=[0.751, 0.747, 1.153, 0.944, 0.844, 1.239, 1.109]", "surface.normal=[-0.103194, 0.073765, -0.991922]"]
    # manipulability at q(0): 0.1292
    task_30: ["robot.initial_joint_positions_deg=[-126.83, -45.598, 24.923, 59.952, -73.217, -79.044, -79.164]", "surface.stiffness=841.7", "force_loop.desired_force=7.71", "robot.payload_mass=2.125", "robot.link_mass_scale=[1.075, 0.99, 1.266, 1.119, 1.251, 0.888, 1.001]", "surface.normal=[0.130574, -0.053778, -0.989979]"]
    # manipulability at q(0): 0.0239
    task_31: ["robot.initial_joint_positions_deg=[18.154, -39.316, 145.666, 22.197, -23.289, -26.934, -136.542]", "surface.stiffness=2428.7", "force_loop.desired_force=9.6", "robot.payload_mass=0.89", "robot.link_mass_scale=[0.864, 0.898, 0.843, 0.951, 1.249, 0.726, 1.024]", "surface.normal=[0.076871, -0.125192, -0.98915]"]
    # manipulability at q(0): 0.0921
    task_32: ["robot.initial_joint_positions_deg=[-97.748, 39.443, 142.011, 41.966, 65.818, -91.36, 100.704]", "surface.stiffness=102.8", "force_loop.desired_force=2.46", "robot.payload_mass=2.365", "robot.link_mass_scale=[1.176, 1.132, 1.01, 0.98, 1.175, 0.95, 1.165]", "surface.normal=[-0.01727, 0.011596, -0.999784]"]
    # manipulability at q(0): 0.0478
    task_33: ["robot.initial_joint_positions_deg=[105.273, -25.229, 63.107, -51.468, 36.23, 105.465, 86.113]", "surface.stiffness=521.3", "force_loop.desired_force=3.34", "robot.payload_mass=2.908", "robot.link_mass_scale=[0.921, 1.13, 0.782, 0.985, 0.989, 1.091, 1.077]", "surface.normal=[0.136043, -0.161933, -0.977379]"]
    # manipulability at q(0): 0.1459
    task_34: ["robot.initial_joint_positions_deg=[-14.202, 79.533, 36.916, -54.354, -8.065, -101.578, 116.747]", "surface.stiffness=190.5", "force_loop.desired_force=3.16", "robot.payload_mass=2.919", "robot.link_mass_scale=[0.77, 0.899, 1.204, 1.021, 0.888, 0.754, 1.203]", "surface.normal=[-0.165857, -0.061155, -0.984252]"]
    # manipulability at q(0): 0.0363
    task_35: ["robot.initial_joint_positions_deg=[-110.424, 96.866, 118.717, -36.86, -66.024, -21.435, -49.874]", "surface.stiffness=9069.3", "force_loop.desired_force=6.92", "robot.payload_mass=1.412", "robot.link_mass_scale=[0.77, 0.708, 0.888, 0.856, 0.736, 0.991, 0.729]", "surface.normal=[-0.058522, 0.130344, -0.98974]"]
    # manipulability at q(0): 0.0444
    task_36: ["robot.initial_joint_positions_deg=[45.921, -44.359, 112.581, 59.734, 127.99, 12.269, -12.943]", "surface.stiffness=2238.4", "force_loop.desired_force=13.43", "robot.payload_mass=2.01", "robot.link_mass_scale=[0.89, 0.802, 1.238, 0.882, 1.018, 1.279, 0.942]", "surface.normal=[-0.057531, 0.136709, -0.988939]"]
    # manipulability at q(0): 0.0631
    task_37: ["robot.initial_joint_positions_deg=[-93.156, -48.437, -27.06, -105.335, -1.561, -20.21, 19.346]", "surface.stiffness=8106.0", "force_loop.desired_force=9.57", "robot.payload_mass=1.188", "robot.link_mass_scale=[1.071, 1.028, 0.899, 0.945, 1.218, 1.019, 0.943]", "surface.normal=[0.18569, 0.031625, -0.982099]"]
    # manipulability at q(0): 0.0428
    task_38: ["robot.initial_joint_positions_deg=[-81.232, 15.429, 113.834, -88.076, -7.97, 78.71, -8.055]", "surface.stiffness=6715.2", "force_loop.desired_force=7.22", "robot.payload_mass=2.796", "robot.link_mass_scale=[1.231, 1.282, 0.886, 1.268, 1.264, 1.039, 1.267]", "surface.normal=[-0.000949, 0.053695, -0.998557]"]
    # manipulability at q(0): 0.0458
    task_39: ["robot.initial_joint_positions_deg=[83.887, -18.595, 119.168, 69.677, -80.596, -72.448, 38.783]", "surface.stiffness=415.0", "force_loop.desired_force=8.44", "robot.payload_mass=1.42", "robot.link_mass_scale=[1.247, 0.967, 0.879, 0.82, 0.825, 0.998, 1.236]", "surface.normal=[0.147142, -0.252679, -0.956296]"]
    # manipulability at q(0): 0.0918
    task_40: ["robot.initial_joint_positions_deg=[-146.119, 52.257, 122.679, 52.7, 121.489, 43.366, -25.365]", "surface.stiffness=233.4", "force_loop.desired_force=13.25", "robot.payload_mass=0.091", "robot.link_mass_scale=[0.965, 0.896, 1.141, 0.892, 1.082, 0.988, 0.802]", "surface.normal=[0.133553, 0.149055, -0.979769]"]
    # manipulability at q(0): 0.0814
    task_41: ["robot.initial_joint_positions_deg=[-138.666, 76.249, -151.048, -96.397, -30.584, -1.442, -93.411]", "surface.stiffness=138.1", "force_loop.desired_force=15.4", "robot.payload_mass=1.532", "robot.link_mass_scale=[0.866, 1.235, 1.286, 1.041, 0.977, 0.813, 1.103]", "surface.normal=[-0.294185, -0.100222, -0.950479]"]
    # manipulability at q(0): 0.0846
    task_42: ["robot.initial_joint_positions_deg=[129.784, -37.068, -80.501, 63.819, -72.494, -59.713, -88.994]", "surface.stiffness=104.9", "force_loop.desired_force=11.52", "robot.payload_mass=1.998", "robot.link_mass_scale=[1.263, 1.163, 0.774, 0.867, 0.702, 0.758, 1.131]", "surface.normal=[0.051723, -0.121012, -0.991303]"]
    # manipulability at q(0): 0.0885
    task_43: ["robot.initial_joint_positions_deg=[-45.757, 48.559, -140.44, -101.838, -148.616, 95.555, 104.873]", "surface.stiffness=285.8", "force_loop.desired_force=5.91", "robot.payload_mass=1.416", "robot.link_mass_scale=[1.088, 0.772, 0.812, 0.995, 0.828, 1.051, 0.857]", "surface.normal=[-0.288228, 0.080024, -0.954212]"]
    # manipulability at q(0): 0.0364
    task_44: ["robot.initial_joint_positions_deg=[73.907, -22.047, 87.35, -36.69, 76.036, -65.031, 13.536]", "surface.stiffness=120.7", "force_loop.desired_force=2.83", "robot.payload_mass=1.807", "robot.link_mass_scale=[0.796, 0.737, 0.794, 1.15, 1.095, 1.17, 1.101]", "surface.normal=[0.039098, 0.056932, -0.997612]"]
    # manipulability at q(0): 0.0440
    task_45: ["robot.initial_joint_positions_deg=[12.828, -43.038, 21.994, -46.531, 98.459, 35.675, 139.431]", "surface.stiffness=646.2", "force_loop.desired_force=17.49", "robot.payload_mass=1.777", "robot.link_mass_scale=[1.199, 1.295, 1.074, 1.124, 0.975, 1.167, 0.939]", "surface.normal=[-0.032627, -0.048793, -0.998276]"]
    # manipulability at q(0): 0.1041
    task_46: ["robot.initial_joint_positions_deg=[77.777, -38.599, -61.022, 59.13, -133.397, -107.549, 38.674]", "surface.stiffness=332.3", "force_loop.desired_force=7.32", "robot.payload_mass=2.049", "robot.link_mass_scale=[1.292, 0.711, 0.99, 0.951, 1.064, 1.245, 1.212]", "surface.normal=[0.232943, -0.155531, -0.959973]"]
    # manipulability at q(0): 0.1032
    task_47: ["robot.initial_joint_positions_deg=[-131.303, -33.321, 54.574, 85.077, -131.367, -107.894, -24.715]", "surface.stiffness=241.8", "force_loop.desired_force=15.72", "robot.payload_mass=0.796", "robot.link_mass_scale=[0.836, 1.113, 1.081, 0.949, 1.179, 0.92, 1.212]", "surface.normal=[-0.010616, 0.157223, -0.987506]"]
