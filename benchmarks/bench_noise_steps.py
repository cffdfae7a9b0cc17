"""Integrator steps with force-sensor noise: a noisy run against its noise-free twin.

Runs ``--duration`` s of diagrams/paper_fig3.yaml (continuous) and diagrams/paper_fig3_sampled_1khz.yaml (the
controller sampled at 1 kHz), each noise-free and with sensor noise (``force_sensor.noise_std`` N, the contact
threshold above it), with the defaults (the -F_ext feed-forward reads the wrench through its 50 ms filter,
``controller.contact_wrench.filter_time_constant``), and on paper_fig3 two diagnostic variants: the raw samples
in the feed-forward (filter off) and no feed-forward at all. Prints the RK3 steps, the step shrinkages from
error control, the wall time, the final force and the force settling time of each, with the steps as a ratio to
the noise-free twin of the same scenario (one process pool, so the ratios compare runs of one machine state).

    .venv/bin/python benchmarks/bench_noise_steps.py [--duration 4.0] [--noise 0.05]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"continuous": "paper_fig3.yaml", "sampled 1 kHz": "paper_fig3_sampled_1khz.yaml"}


def run(job: tuple[str, list[str]]) -> dict:
    from drake_afc.scenario import load_scenario
    from drake_afc.simulation import simulate

    scenario_file, overrides = job
    metrics = simulate(load_scenario(ROOT / "diagrams" / scenario_file, overrides)).metrics
    return {"steps": metrics["integrator"]["steps"],
            "shrinkages": metrics["integrator"]["step_shrinkages_from_error_control"],
            "wall_time_s": metrics["wall_time_s"], "final_force_n": metrics["contact_force_final_n"],
            "settling_s": metrics["force_settling_time_s"]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=4.0)
    parser.add_argument("--noise", type=float, default=0.05)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    base = ["output.record_replay=false", f"simulation_duration={args.duration}"]
    noise = [f"force_sensor.noise_std={args.noise}", f"force_loop.contact_threshold={6 * args.noise}"]
    variants = {}  # (scenario, variant) -> (file, overrides, twin variant)
    for scenario, scenario_file in SCENARIOS.items():
        variants[scenario, "noise-free"] = (scenario_file, base, "noise-free")
        variants[scenario, "noise"] = (scenario_file, base + noise, "noise-free")
    variants["continuous", "noise, raw samples in the feed-forward"] = (
        "paper_fig3.yaml", base + noise + ["controller.contact_wrench.filter_time_constant=0"], "noise-free")
    variants["continuous", "noise, no feed-forward"] = (
        "paper_fig3.yaml", base + noise + ["controller.contact_wrench.compensate=false"], "noise-free")
    with ProcessPoolExecutor(args.workers) as pool:
        results = dict(zip(variants, pool.map(run, [(f, o) for f, o, _ in variants.values()])))
    print("| scenario | variant | RK3 steps | / noise-free twin | shrinkages (error control) | wall time (s) | "
          "final force (N) | force settled after contact (s) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for (scenario, name), r in results.items():
        twin = results[scenario, variants[scenario, name][2]]["steps"]
        settle = "—" if r["settling_s"] is None else f"{r['settling_s']:.3f}"
        print(f"| {scenario} | {name} | {r['steps']} | {r['steps'] / twin:.2f} | {r['shrinkages']} | "
              f"{r['wall_time_s']:.1f} | {r['final_force_n']:.3f} | {settle} |")


if __name__ == "__main__":
    main()
