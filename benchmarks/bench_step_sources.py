"""Where the continuous loop's integrator steps come from: RK3 steps of `paper_fig3` per interval, with one part of
the loop changed at a time.

Every variant runs paper_fig3 to ``--until`` and counts the steps over [``--from``, ``--until``] (by default the
half second from 4 s, after the contact: the force loop has settled, the arm holds still), and over [0, from]. Step
counts do not depend on the machine. The floor is one step per millisecond: the force sensor's 1 kHz samples and
the adapter's 1 kHz checks end a step each.

    .venv/bin/python benchmarks/bench_step_sources.py [--from 4.0] [--until 4.5]

Writes benchmarks/results/step_sources.json and .md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from threadpoolctl import threadpool_limits

from drake_afc.diagram import build_diagram
from drake_afc.scenario import load_scenario

RESULTS = Path(__file__).resolve().parent / "results"
PAPER = Path(__file__).resolve().parents[1] / "diagrams" / "paper_fig3.yaml"

VARIANTS = {
    # name: overrides on diagrams/paper_fig3.yaml
    "defaults": [],
    "accuracy_1e-4": ["simulator.accuracy=1e-4"],  # if accuracy set the step, a 10x looser one would take fewer
    "no_adaptation": ["controller.adaptation.enabled=false"],  # the weights held at their initial values
    "rotational_rows_5x_lower": ["controller.adaptation.row_scale=[600, 600, 1200, 20, 6, 10, 20]"],
    "translational_rows_5x_lower": ["controller.adaptation.row_scale=[120, 120, 240, 100, 30, 50, 20]"],
}


def steps(overrides: list[str], start: float, end: float) -> dict:
    scenario = load_scenario(PAPER, ["output.record_replay=false", f"simulation_duration={end}", *overrides])
    diagram, _ = build_diagram(scenario)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    integrator = simulator.get_integrator()
    with threadpool_limits(limits=1, user_api="blas"):
        simulator.Initialize()
        simulator.AdvanceTo(start)
        before = integrator.get_num_steps_taken()
        shrinkages = integrator.get_num_step_shrinkages_from_error_control()
        simulator.AdvanceTo(end)
    return {"steps_before": before, "steps_in_window": integrator.get_num_steps_taken() - before,
            "shrinkages_in_window": integrator.get_num_step_shrinkages_from_error_control() - shrinkages,
            "largest_step_s": integrator.get_largest_step_size_taken()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--from", dest="start", type=float, default=4.0)
    parser.add_argument("--until", dest="end", type=float, default=4.5)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if not 0.0 < args.start < args.end:
        parser.error("need 0 < --from < --until")
    names = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(names) - set(VARIANTS))
    if unknown:
        parser.error(f"unknown variants {unknown}; known: {', '.join(VARIANTS)}")
    rows = {}
    for name in names:
        rows[name] = {"overrides": VARIANTS[name], **steps(VARIANTS[name], args.start, args.end)}
        print(name, rows[name], flush=True)
    floor = round((args.end - args.start) / 1e-3)
    report = {"from_s": args.start, "until_s": args.end, "one_step_per_ms": floor, "variants": rows}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "step_sources.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = [f"# RK3 steps of paper_fig3 over [{args.start}, {args.end}] s (one per ms: {floor})", "",
             f"| variant | overrides | steps in [0, {args.start}] s | steps in [{args.start}, {args.end}] s | "
             "error-control shrinkages in it |", "|---|---|---:|---:|---:|"]
    for name, row in rows.items():
        lines.append(f"| {name} | {', '.join(f'`{o}`' for o in row['overrides']) or '—'} | {row['steps_before']} | "
                     f"{row['steps_in_window']} | {row['shrinkages_in_window']} |")
    (args.out / "step_sources.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
