# A pressing task that also moves (e.g. polishing): the paper's scenario (paper_fig3.yaml) whose tool, once it
# presses F_d = 5 N on the plane, slides 10 cm along it (+y) from 0.5 s after the contact over 2 s and presses on
# until t = 7 s. The same controller (the model-free AdaptiveFuzzy defaults), the same unknown K_e = 300 N/m; the
# plane's friction (mu = 0.05) drags on the tool while it slides.
#   drake-afc run diagrams/press_and_slide.yaml --out results/press_and_slide
name: press_and_slide
simulation_duration: 7.0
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
  slide: [0.0, 0.10, 0.0]
  slide_delay: 0.5
  slide_duration: 2.0
force_loop:
  enabled: true
  desired_force: 5.0
  initial_stiffness: 500.0
  eta: 1800.0
  update_period: 0.01
controller: !AdaptiveFuzzy {}
