"""Integrator steps with force-sensor noise (issue 20, point 3): which path of the noisy wrench costs the steps.

Runs diagrams/paper_fig3.yaml (``--duration`` s, no replay) noise-free, with sensor noise, and with noise plus one
path of the wrench cut or changed, and prints the RK3 steps, the step shrinkages from error control and the wall
time of each, with the steps as a ratio to the noise-free run of the same process:

- ``noise``: ``force_sensor.noise_std`` (N) with the contact threshold above it;
- ``noise, no -F_ext feed-forward``: the controller's ``compensate_contact_wrench: false``;
- ``noise, softer target impedance``: the adapter's K_m and B_m 10x and sqrt(10)x lower.

    .venv/bin/python benchmarks/bench_noise_steps.py [--duration 4.0] [--noise 0.05]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(overrides: list[str]) -> dict:
    from drake_afc.scenario import load_scenario
    from drake_afc.simulation import simulate

    metrics = simulate(load_scenario(ROOT / "diagrams" / "paper_fig3.yaml", overrides)).metrics
    return {"steps": metrics["integrator"]["steps"],
            "shrinkages": metrics["integrator"]["step_shrinkages_from_error_control"],
            "wall_time_s": metrics["wall_time_s"], "final_force_n": metrics["contact_force_final_n"]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=4.0)
    parser.add_argument("--noise", type=float, default=0.05)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    base = ["output.record_replay=false", f"simulation_duration={args.duration}"]
    noise = [f"force_sensor.noise_std={args.noise}", f"force_loop.contact_threshold={6 * args.noise}"]
    variants = {
        "noise-free": [],
        "noise": noise,
        "noise, no -F_ext feed-forward": noise + ["controller=!AdaptiveFuzzy {compensate_contact_wrench: false}"],
        "noise, softer target impedance": noise + ["force_loop.target_stiffness=1.5e4",
                                                   "force_loop.target_damping=245"],
    }
    with ProcessPoolExecutor(args.workers) as pool:
        results = dict(zip(variants, pool.map(run, [base + v for v in variants.values()])))
    reference = results["noise-free"]["steps"]
    print("| variant | RK3 steps | / noise-free | shrinkages (error control) | wall time (s) | final force (N) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, r in results.items():
        print(f"| {name} | {r['steps']} | {r['steps'] / reference:.2f} | {r['shrinkages']} | {r['wall_time_s']:.1f} | "
              f"{r['final_force_n']:.3f} |")


if __name__ == "__main__":
    main()
