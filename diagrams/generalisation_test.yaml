# Generalisation study: 48 seeded random tasks x 1 controllers (written by
# tools/generalisation_cases.py --seed 20261225 --out diagrams/generalisation_test.yaml --controllers model_free --count 48; edit that tool, not this file).
#   .venv/bin/drake-afc sweep diagrams/generalisation_test.yaml --out results/generalisation_test --workers 2
#   .venv/bin/python tools/generalisation_report.py results/generalisation_test --sweep diagrams/generalisation_test.yaml --out docs/generalisation_test.md
# draws rejected: 39 posture, 7 out of reach, 2 initial error not correctable in 1 s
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
    # manipulability at q(0): 0.1088
    task_00: ["robot.initial_joint_positions_deg=[150.55, 58.716, -30.378, 52.349, -118.038, -89.491, 72.528]", "surface.stiffness=7543.2", "force_loop.desired_force=13.77", "robot.payload_mass=1.539", "robot.link_mass_scale=[1.004, 1.17, 0.964, 1.182, 1.114, 1.008, 1.148]", "surface.normal=[-0.18375, 0.033692, -0.982395]"]
    # manipulability at q(0): 0.0700
    task_01: ["robot.initial_joint_positions_deg=[41.631, 33.805, -152.057, -54.164, -57.988, 93.943, 107.456]", "surface.stiffness=282.9", "force_loop.desired_force=11.99", "robot.payload_mass=1.451", "robot.link_mass_scale=[0.774, 1.103, 0.854, 1.027, 1.086, 0.746, 1.221]", "surface.normal=[0.091466, -0.05034, -0.994535]"]
    # manipulability at q(0): 0.0527
    task_02: ["robot.initial_joint_positions_deg=[-85.853, 32.339, -125.203, 27.658, 45.499, -85.904, -79.237]", "surface.stiffness=133.7", "force_loop.desired_force=5.09", "robot.payload_mass=1.944", "robot.link_mass_scale=[0.719, 0.861, 1.287, 0.762, 1.025, 1.204, 1.134]", "surface.normal=[-0.124315, 0.064528, -0.990142]"]
    # manipulability at q(0): 0.0658
    task_03: ["robot.initial_joint_positions_deg=[-126.703, -38.482, -27.431, 41.707, -24.407, -36.773, 143.929]", "surface.stiffness=138.7", "force_loop.desired_force=9.27", "robot.payload_mass=2.86", "robot.link_mass_scale=[1.174, 0.999, 1.078, 1.128, 1.119, 0.92, 1.216]", "surface.normal=[0.049796, -0.238205, -0.969938]"]
    # manipulability at q(0): 0.0926
    task_04: ["robot.initial_joint_positions_deg=[36.417, -69.804, 34.87, -52.651, 12.317, 27.263, -87.766]", "surface.stiffness=2708.5", "force_loop.desired_force=7.37", "robot.payload_mass=0.074", "robot.link_mass_scale=[0.923, 0.83, 1.151, 1.249, 0.909, 0.722, 0.872]", "surface.normal=[0.039567, -0.162301, -0.985948]"]
    # manipulability at q(0): 0.0571
    task_05: ["robot.initial_joint_positions_deg=[-140.275, -35.249, 54.594, -58.613, 137.323, -31.735, 93.615]", "surface.stiffness=1479.3", "force_loop.desired_force=6.96", "robot.payload_mass=0.435", "robot.link_mass_scale=[1.19, 1.163, 0.732, 1.277, 1.059, 1.086, 1.141]", "surface.normal=[-0.055715, -0.005555, -0.998431]"]
    # manipulability at q(0): 0.0268
    task_06: ["robot.initial_joint_positions_deg=[-4.456, 67.456, -53.538, 12.909, 132.436, 40.28, -8.257]", "surface.stiffness=1145.3", "force_loop.desired_force=17.17", "robot.payload_mass=0.628", "robot.link_mass_scale=[0.904, 1.185, 1.152, 0.822, 0.765, 1.15, 1.047]", "surface.normal=[-0.005193, -0.250685, -0.968055]"]
    # manipulability at q(0): 0.1068
    task_07: ["robot.initial_joint_positions_deg=[-61.101, 56.143, -33.211, -39.491, -124.651, 95.376, 112.214]", "surface.stiffness=3924.7", "force_loop.desired_force=18.49", "robot.payload_mass=1.706", "robot.link_mass_scale=[0.767, 0.712, 0.878, 0.809, 1.005, 0.814, 1.13]", "surface.normal=[0.119578, 0.034831, -0.992214]"]
    # manipulability at q(0): 0.1202
    task_08: ["robot.initial_joint_positions_deg=[-60.424, 91.124, 148.239, -84.411, -16.434, -63.325, 124.898]", "surface.stiffness=2974.0", "force_loop.desired_force=16.98", "robot.payload_mass=0.047", "robot.link_mass_scale=[0.984, 1.01, 1.247, 0.889, 0.746, 1.082, 1.061]", "surface.normal=[0.3246, 0.058323, -0.944051]"]
    # manipulability at q(0): 0.0844
    task_09: ["robot.initial_joint_positions_deg=[-83.435, 33.442, -134.849, 103.256, 114.449, 57.751, -104.7]", "surface.stiffness=1417.8", "force_loop.desired_force=12.96", "robot.payload_mass=2.919", "robot.link_mass_scale=[0.813, 0.718, 1.023, 0.781, 0.922, 0.928, 0.811]", "surface.normal=[0.102534, -0.21433, -0.971365]"]
    # manipulability at q(0): 0.0567
    task_10: ["robot.initial_joint_positions_deg=[68.157, 54.255, -35.682, -21.425, 152.287, 74.739, -55.713]", "surface.stiffness=1513.7", "force_loop.desired_force=11.9", "robot.payload_mass=0.27", "robot.link_mass_scale=[0.804, 1.177, 1.113, 0.852, 1.035, 1.256, 1.162]", "surface.normal=[-0.15362, -0.049078, -0.98691]"]
    # manipulability at q(0): 0.0771
    task_11: ["robot.initial_joint_positions_deg=[48.453, -77.084, -63.918, 53.301, -81.597, -31.881, -132.962]", "surface.stiffness=737.9", "force_loop.desired_force=12.73", "robot.payload_mass=1.89", "robot.link_mass_scale=[0.81, 1.206, 0.836, 0.741, 0.821, 1.014, 0.74]", "surface.normal=[-0.337042, 0.018839, -0.941301]"]
    # manipulability at q(0): 0.0205
    task_12: ["robot.initial_joint_positions_deg=[18.775, -27.76, -5.591, -34.033, 24.259, 14.098, -117.605]", "surface.stiffness=5048.2", "force_loop.desired_force=8.25", "robot.payload_mass=0.697", "robot.link_mass_scale=[1.082, 1.017, 0.708, 1.082, 0.755, 0.754, 1.134]", "surface.normal=[0.10987, -0.112984, -0.987503]"]
    # manipulability at q(0): 0.0414
    task_13: ["robot.initial_joint_positions_deg=[-13.264, -27.982, 107.597, 80.848, -138.298, 13.485, 146.119]", "surface.stiffness=3080.9", "force_loop.desired_force=11.34", "robot.payload_mass=2.668", "robot.link_mass_scale=[0.944, 0.959, 1.006, 0.903, 1.112, 1.289, 1.224]", "surface.normal=[-0.15277, -0.181926, -0.971372]"]
    # manipulability at q(0): 0.1386
    task_14: ["robot.initial_joint_positions_deg=[55.294, 103.764, 117.242, -62.355, -17.93, 101.782, -33.229]", "surface.stiffness=2567.5", "force_loop.desired_force=2.71", "robot.payload_mass=2.349", "robot.link_mass_scale=[1.124, 1.179, 1.144, 1.113, 1.043, 1.118, 0.882]", "surface.normal=[0.060214, -0.146471, -0.987381]"]
    # manipulability at q(0): 0.0637
    task_15: ["robot.initial_joint_positions_deg=[84.855, -42.728, -44.91, -92.317, -6.336, -6.908, 148.841]", "surface.stiffness=1688.1", "force_loop.desired_force=14.75", "robot.payload_mass=0.968", "robot.link_mass_scale=[1.298, 0.84, 0.994, 1.081, 0.739, 0.884, 1.238]", "surface.normal=[-0.170879, 0.171549, -0.970243]"]
    # manipulability at q(0): 0.0458
    task_16: ["robot.initial_joint_positions_deg=[7.683, -35.148, -12.597, 35.709, 144.389, 29.825, -48.029]", "surface.stiffness=229.6", "force_loop.desired_force=9.67", "robot.payload_mass=1.388", "robot.link_mass_scale=[1.102, 1.169, 1.103, 0.907, 1.16, 0.886, 1.151]", "surface.normal=[-0.097672, 0.006331, -0.995199]"]
    # manipulability at q(0): 0.0662
    task_17: ["robot.initial_joint_positions_deg=[-7.059, -28.1, 61.617, -69.502, 36.473, 80.558, 95.636]", "surface.stiffness=2171.2", "force_loop.desired_force=4.36", "robot.payload_mass=0.439", "robot.link_mass_scale=[0.763, 0.979, 0.806, 1.259, 1.296, 1.114, 0.897]", "surface.normal=[-0.217604, 0.175924, -0.960052]"]
    # manipulability at q(0): 0.0765
    task_18: ["robot.initial_joint_positions_deg=[-18.911, -58.668, -87.49, 40.479, -81.375, -47.234, 55.358]", "surface.stiffness=6417.6", "force_loop.desired_force=13.3", "robot.payload_mass=0.841", "robot.link_mass_scale=[0.926, 1.2, 1.256, 1.283, 0.915, 0.872, 1.104]", "surface.normal=[0.15563, -0.01263, -0.987735]"]
    # manipulability at q(0): 0.0304
    task_19: ["robot.initial_joint_positions_deg=[-144.879, 3.255, 8.304, -36.37, 99.424, 56.804, 143.33]", "surface.stiffness=735.6", "force_loop.desired_force=10.08", "robot.payload_mass=1.49", "robot.link_mass_scale=[0.98, 0.811, 1.106, 1.227, 1.214, 0.934, 1.163]", "surface.normal=[-0.022968, -0.056499, -0.998138]"]
    # manipulability at q(0): 0.0227
    task_20: ["robot.initial_joint_positions_deg=[78.737, -27.868, -88.432, 29.379, 51.115, -25.899, -151.86]", "surface.stiffness=4832.3", "force_loop.desired_force=13.14", "robot.payload_mass=1.482", "robot.link_mass_scale=[1.259, 1.142, 0.949, 1.213, 0.853, 1.21, 1.161]", "surface.normal=[0.084534, 0.230204, -0.969464]"]
    # manipulability at q(0): 0.1349
    task_21: ["robot.initial_joint_positions_deg=[32.866, -82.351, -45.378, -53.244, 88.758, -83.662, -98.779]", "surface.stiffness=5538.5", "force_loop.desired_force=3.89", "robot.payload_mass=2.539", "robot.link_mass_scale=[1.015, 1.05, 1.022, 0.978, 1.171, 0.963, 0.727]", "surface.normal=[-0.151313, -0.22195, -0.963246]"]
    # manipulability at q(0): 0.1383
    task_22: ["robot.initial_joint_positions_deg=[8.571, 94.501, 21.466, 61.447, -137.554, -74.823, -35.383]", "surface.stiffness=191.6", "force_loop.desired_force=14.93", "robot.payload_mass=1.889", "robot.link_mass_scale=[0.793, 1.207, 0.876, 0.917, 1.246, 0.782, 1.06]", "surface.normal=[-0.161571, 0.203793, -0.96559]"]
    # manipulability at q(0): 0.1173
    task_23: ["robot.initial_joint_positions_deg=[-56.79, 56.186, -98.935, -81.215, -50.804, -86.647, -3.947]", "surface.stiffness=8867.6", "force_loop.desired_force=17.04", "robot.payload_mass=2.441", "robot.link_mass_scale=[1.198, 1.107, 1.029, 0.88, 0.898, 0.969, 0.813]", "surface.normal=[0.226224, 0.165503, -0.959912]"]
    # manipulability at q(0): 0.0712
    task_24: ["robot.initial_joint_positions_deg=[131.068, 37.003, -45.452, 71.866, 90.357, 58.871, -103.695]", "surface.stiffness=7598.5", "force_loop.desired_force=17.5", "robot.payload_mass=1.746", "robot.link_mass_scale=[0.972, 0.813, 1.16, 1.02, 1.069, 0.779, 0.966]", "surface.normal=[-0.120446, 0.031268, -0.992227]"]
    # manipulability at q(0): 0.0437
    task_25: ["robot.initial_joint_positions_deg=[39.495, -16.659, -68.126, -87.585, -7.047, 70.182, -120.081]", "surface.stiffness=4481.2", "force_loop.desired_force=5.61", "robot.payload_mass=0.915", "robot.link_mass_scale=[1.294, 1.21, 0.987, 1.268, 1.253, 0.854, 0.971]", "surface.normal=[-0.164156, -0.049557, -0.985189]"]
    # manipulability at q(0): 0.1283
    task_26: ["robot.initial_joint_positions_deg=[145.237, 102.76, 47.24, 55.281, -4.791, 71.723, 105.453]", "surface.stiffness=946.8", "force_loop.desired_force=6.12", "robot.payload_mass=0.852", "robot.link_mass_scale=[0.853, 1.125, 0.703, 1.28, 0.982, 1.166, 1.176]", "surface.normal=[0.018828, 0.117929, -0.992843]"]
    # manipulability at q(0): 0.1434
    task_27: ["robot.initial_joint_positions_deg=[30.287, -105.061, -143.497, 87.077, -78.321, 84.279, 49.922]", "surface.stiffness=178.1", "force_loop.desired_force=16.18", "robot.payload_mass=1.621", "robot.link_mass_scale=[1.198, 1.179, 0.813, 0.736, 0.744, 0.904, 1.128]", "surface.normal=[0.102261, -0.192469, -0.97596]"]
    # manipulability at q(0): 0.0442
    task_28: ["robot.initial_joint_positions_deg=[96.184, -28.729, -49.568, 25.028, 56.06, 91.069, 152.324]", "surface.stiffness=407.7", "force_loop.desired_force=15.31", "robot.payload_mass=2.912", "robot.link_mass_scale=[0.963, 1.139, 1.261, 0.957, 1.252, 1.244, 1.269]", "surface.normal=[-0.144515, 0.130624, -0.980843]"]
    # manipulability at q(0): 0.0367
    task_29: ["robot.initial_joint_positions_deg=[6.29, 2.685, -130.287, 82.476, 108.914, -35.485, 40.743]", "surface.stiffness=509.3", "force_loop.desired_force=19.39", "robot.payload_mass=0.094", "robot.link_mass_scale=[1.277, 1.051, 1.234, 1.126, 0.752, 1.285, 1.242]", "surface.normal=[0.049557, 0.105436, -0.99319]"]
    # manipulability at q(0): 0.1252
    task_30: ["robot.initial_joint_positions_deg=[78.717, 59.624, -45.346, -54.392, 150.963, -57.207, -66.93]", "surface.stiffness=378.0", "force_loop.desired_force=14.43", "robot.payload_mass=1.232", "robot.link_mass_scale=[0.765, 1.076, 0.959, 0.895, 0.933, 0.815, 0.947]", "surface.normal=[-0.118146, 0.108979, -0.986998]"]
    # manipulability at q(0): 0.0208
    task_31: ["robot.initial_joint_positions_deg=[-124.885, 33.931, 146.968, 29.64, -35.827, -13.125, 93.284]", "surface.stiffness=100.6", "force_loop.desired_force=2.91", "robot.payload_mass=2.086", "robot.link_mass_scale=[0.891, 1.131, 1.23, 0.937, 0.949, 1.026, 1.147]", "surface.normal=[0.107592, 0.009695, -0.994148]"]
    # manipulability at q(0): 0.1456
    task_32: ["robot.initial_joint_positions_deg=[-27.342, 89.958, 138.079, -82.028, 88.802, -91.251, -69.562]", "surface.stiffness=1002.4", "force_loop.desired_force=18.9", "robot.payload_mass=2.208", "robot.link_mass_scale=[0.964, 0.879, 0.804, 1.08, 0.864, 0.704, 0.952]", "surface.normal=[-0.297247, -0.121308, -0.947063]"]
    # manipulability at q(0): 0.1181
    task_33: ["robot.initial_joint_positions_deg=[112.41, 92.206, -129.379, -75.163, -112.045, -45.112, 92.517]", "surface.stiffness=399.2", "force_loop.desired_force=8.25", "robot.payload_mass=2.987", "robot.link_mass_scale=[1.093, 0.81, 0.719, 1.042, 1.002, 0.941, 0.878]", "surface.normal=[0.182044, 0.030432, -0.982819]"]
    # manipulability at q(0): 0.0723
    task_34: ["robot.initial_joint_positions_deg=[-120.796, 58.601, 8.807, 30.103, 120.147, 68.581, -35.153]", "surface.stiffness=655.0", "force_loop.desired_force=18.18", "robot.payload_mass=0.965", "robot.link_mass_scale=[0.779, 1.228, 1.25, 0.938, 1.073, 1.079, 1.213]", "surface.normal=[0.12584, 0.090042, -0.987956]"]
    # manipulability at q(0): 0.0387
    task_35: ["robot.initial_joint_positions_deg=[-104.503, 42.088, -107.614, -23.877, 99.615, -49.494, 134.007]", "surface.stiffness=163.5", "force_loop.desired_force=14.67", "robot.payload_mass=2.243", "robot.link_mass_scale=[1.05, 0.78, 1.201, 1.28, 0.975, 1.051, 0.824]", "surface.normal=[-0.104899, -0.210239, -0.972006]"]
    # manipulability at q(0): 0.0233
    task_36: ["robot.initial_joint_positions_deg=[-119.046, -19.274, 136.719, 59.55, 101.082, 24.468, -60.601]", "surface.stiffness=178.8", "force_loop.desired_force=13.11", "robot.payload_mass=0.39", "robot.link_mass_scale=[1.181, 0.97, 0.893, 1.018, 0.95, 0.91, 1.216]", "surface.normal=[0.003719, -0.023805, -0.99971]"]
    # manipulability at q(0): 0.0892
    task_37: ["robot.initial_joint_positions_deg=[-138.932, 34.577, -81.433, -72.8, 67.651, 76.298, -128.175]", "surface.stiffness=642.7", "force_loop.desired_force=9.97", "robot.payload_mass=0.722", "robot.link_mass_scale=[1.007, 1.0, 1.083, 1.116, 0.9, 0.727, 1.223]", "surface.normal=[0.079929, 0.101537, -0.991616]"]
    # manipulability at q(0): 0.0331
    task_38: ["robot.initial_joint_positions_deg=[116.605, -6.323, 129.581, 89.654, 36.567, -34.05, -65.014]", "surface.stiffness=1849.4", "force_loop.desired_force=2.03", "robot.payload_mass=1.626", "robot.link_mass_scale=[0.779, 1.29, 1.055, 0.904, 0.709, 0.874, 1.014]", "surface.normal=[0.03948, -0.006724, -0.999198]"]
    # manipulability at q(0): 0.0505
    task_39: ["robot.initial_joint_positions_deg=[-25.1, -31.712, 108.855, 34.733, -40.578, -65.989, 119.309]", "surface.stiffness=143.4", "force_loop.desired_force=5.57", "robot.payload_mass=2.008", "robot.link_mass_scale=[0.968, 0.853, 1.243, 0.707, 1.229, 0.795, 1.288]", "surface.normal=[-0.302072, -0.050343, -0.951955]"]
    # manipulability at q(0): 0.0781
    task_40: ["robot.initial_joint_positions_deg=[-122.789, -60.552, 51.895, -100.71, 6.775, -49.433, 104.492]", "surface.stiffness=5126.5", "force_loop.desired_force=4.25", "robot.payload_mass=2.528", "robot.link_mass_scale=[1.196, 0.851, 1.122, 1.107, 0.992, 0.762, 1.213]", "surface.normal=[-0.186525, 0.081997, -0.979022]"]
    # manipulability at q(0): 0.0738
    task_41: ["robot.initial_joint_positions_deg=[-46.841, -69.173, 2.014, -54.915, -6.117, 10.049, -143.901]", "surface.stiffness=275.5", "force_loop.desired_force=17.86", "robot.payload_mass=1.158", "robot.link_mass_scale=[1.013, 1.135, 1.078, 0.913, 1.139, 0.944, 0.725]", "surface.normal=[-0.192371, -0.035341, -0.980686]"]
    # manipulability at q(0): 0.0431
    task_42: ["robot.initial_joint_positions_deg=[41.809, -36.137, 133.122, -25.448, -38.893, -56.961, 74.569]", "surface.stiffness=332.4", "force_loop.desired_force=12.56", "robot.payload_mass=2.521", "robot.link_mass_scale=[1.198, 0.727, 0.815, 0.805, 1.182, 1.113, 0.758]", "surface.normal=[0.090163, -0.306374, -0.947632]"]
    # manipulability at q(0): 0.0331
    task_43: ["robot.initial_joint_positions_deg=[98.334, -55.591, -5.491, -62.234, -94.546, 18.519, -95.851]", "surface.stiffness=215.8", "force_loop.desired_force=6.03", "robot.payload_mass=1.39", "robot.link_mass_scale=[1.007, 0.855, 1.19, 0.82, 1.237, 1.23, 1.118]", "surface.normal=[0.009415, 0.052179, -0.998593]"]
    # manipulability at q(0): 0.0678
    task_44: ["robot.initial_joint_positions_deg=[-33.148, 52.642, -7.1, -60.398, -148.057, -13.089, 76.029]", "surface.stiffness=561.3", "force_loop.desired_force=16.29", "robot.payload_mass=2.922", "robot.link_mass_scale=[1.005, 1.176, 0.914, 1.277, 0.92, 0.921, 1.088]", "surface.normal=[-0.082454, 0.0075, -0.996567]"]
    # manipulability at q(0): 0.0712
    task_45: ["robot.initial_joint_positions_deg=[67.594, 30.11, -109.661, 54.228, 112.841, 58.219, 59.676]", "surface.stiffness=5643.1", "force_loop.desired_force=14.2", "robot.payload_mass=1.449", "robot.link_mass_scale=[1.155, 0.724, 0.849, 0.754, 1.08, 1.282, 0.823]", "surface.normal=[0.077736, -0.076988, -0.993997]"]
    # manipulability at q(0): 0.1058
    task_46: ["robot.initial_joint_positions_deg=[-37.058, -43.087, 61.892, 54.392, -77.764, 81.044, -146.651]", "surface.stiffness=8305.0", "force_loop.desired_force=10.05", "robot.payload_mass=0.351", "robot.link_mass_scale=[0.827, 1.266, 0.774, 0.955, 0.997, 0.705, 1.086]", "surface.normal=[-0.136742, 0.013564, -0.990514]"]
    # manipulability at q(0): 0.0411
    task_47: ["robot.initial_joint_positions_deg=[-88.516, 20.91, 52.992, 55.737, 38.294, -43.585, 120.848]", "surface.stiffness=623.8", "force_loop.desired_force=13.24", "robot.payload_mass=1.382", "robot.link_mass_scale=[0.876, 1.009, 0.774, 1.035, 0.926, 0.848, 1.132]", "surface.normal=[0.081927, 0.150204, -0.985255]"]
