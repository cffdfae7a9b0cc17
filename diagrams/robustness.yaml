# Robustness study: six controllers x fifteen conditions on the paper scenario with the force loop.
#   drake-afc sweep diagrams/robustness.yaml --out results/robustness --workers 2
#   .venv/bin/python tools/robustness_report.py results/robustness --out docs/robustness.md
base: paper_fig3.yaml
overrides:
  - "output.record_replay=false"
  - "force_loop.enabled=true"
  - "max_wall_time=600"  # a case that crawls (stiff or diverging) is recorded as failed instead of stalling the study
  # eta = 1800 m^-2 is tuned for K_e = 300 (eta Delta*^2 = 0.5); for K_e = 100 it is above Theorem 2's bound
  # (4.5 > 2) and the estimate diverges: stop such a case with the bound error instead of integrating the divergence
  - "force_loop.bound_policy=strict"
matrix:
  controller:
    adaptive_fuzzy: ["controller=!AdaptiveFuzzy {}"]
    # the same law started from the nominal model (initial_weights.kind: nominal_prior) instead of zero weights
    adaptive_fuzzy_prior: ["controller=!AdaptiveFuzzy {initial_weights: {kind: nominal_prior}}"]
    # the working set with the N1 posture hold instead of N2's joint-2 hold: what the second task costs
    adaptive_fuzzy_n1: ["controller=!AdaptiveFuzzy {null_task: {reference: N1}}"]
    oracle: ["controller=!Oracle {}"]
    reference_fixed_guess: ["controller=!ReferenceImpedance {force_mode: track}", "force_loop.estimate_stiffness=false"]
    joint_idc: ["controller=!JointInverseDynamics {}"]
  condition:
    nominal: []
    payload_1kg: ["robot.payload_mass=1"]
    payload_3kg: ["robot.payload_mass=3"]
    link_mass_x0.7: ["robot.link_mass_scale=[0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7]"]
    link_mass_x1.3: ["robot.link_mass_scale=[1.3, 1.3, 1.3, 1.3, 1.3, 1.3, 1.3]"]
    Ke_100: ["surface.stiffness=100"]
    # the same surface with the normalised step eta(k) = 0.5 / Delta(k)^2, inside the bound for any K_e
    Ke_100_normalized_step: ["surface.stiffness=100", "force_loop.normalized_step=0.5"]
    Ke_1000: ["surface.stiffness=1000"]
    Ke_3000: ["surface.stiffness=3000"]
    Ke_10000: ["surface.stiffness=10000"]
    # stiff surfaces: the fixed eta gives eta Delta*^2 = 0.0045 (K_hat far too slow); the normalised step does not
    Ke_10000_normalized_step: ["surface.stiffness=10000", "force_loop.normalized_step=0.5"]
    # contact detection f_on above 5 sigma of the noise (the scenario check requires it)
    noise_0.1N: ["force_sensor.noise_std=0.1", "force_loop.contact_threshold=0.55"]
    noise_0.5N: ["force_sensor.noise_std=0.5", "force_loop.contact_threshold=2.55"]
    Ke_step_300_to_1000: ["surface.stiffness_step_time=4.5", "surface.stiffness_after_step=1000"]
    tilted_15deg: ["surface.normal=[0, 0.25881904510252074, -0.9659258262890683]"]
