# Stiff surfaces: the paper scenario with the AdaptiveFuzzy defaults pressing F_d = 10 N on surfaces from a soft pad
# to hard rubber, with the normalised step of the stiffness estimate (eta(k) = 0.5 / Delta(k)^2, inside Theorem 2's
# bound for any K_e; the paper's fixed eta is tuned for one K_e). Delta* = F_d / K_e goes from 0.5 mm to 20 um.
#   .venv/bin/drake-afc sweep diagrams/stiff_surfaces.yaml --out results/stiff_surfaces --workers 2
base: paper_fig3.yaml
overrides:
  - "output.record_replay=false"
  - "force_loop.normalized_step=0.5"
  - "force_loop.desired_force=10"
  - "max_wall_time=900"
matrix:
  surface:
    Ke_20000: ["surface.stiffness=20000"]
    Ke_100000: ["surface.stiffness=100000"]
    Ke_500000: ["surface.stiffness=500000"]
