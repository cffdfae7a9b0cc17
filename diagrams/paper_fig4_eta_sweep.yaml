# Figure 4 of the paper: the stiffness update parameter eta swept over eta * Delta*^2 in
# {0.02, 0.1, 0.5, 1.5} (Delta* = F_d / K_e = 1/60 m, so eta in {72, 360, 1800, 5400} m^-2) plus one case above
# Theorem 2's bound 2 / Delta*^2 = 7200 m^-2 (eta * Delta*^2 = 2.5).
#   drake-afc sweep diagrams/paper_fig4_eta_sweep.yaml --out results/paper_fig4
base: paper_fig3.yaml
# The full paper diagram (fuzzy adaptive controller, working set); only eta changes.
overrides:
  - "output.record_replay=false"
  # The paper's estimator alone: the filter's target is x_hat* = x_e + F_d / K_hat, not bounded by the depth the
  # measured contact supports (force_loop.measured_depth_margin), which would hide what eta does to the force.
  - "force_loop.measured_depth_margin=null"
cases:
  - name: eta_0.02
    set: ["force_loop.eta=72"]
  - name: eta_0.1
    set: ["force_loop.eta=360"]
  - name: eta_0.5
    set: ["force_loop.eta=1800"]
  - name: eta_1.5
    set: ["force_loop.eta=5400"]
  # Above the bound the estimate oscillates between the clamps (10 and 1e4 N/m), the ideal position jumps by
  # up to 0.5 m and the integrator's steps shrink; 0.6 s of contact show the divergence.
  - name: eta_2.5_above_bound
    set: ["force_loop.eta=9000", "simulation_duration=3.6"]
figures: paper_fig4
