"""Closed-loop speed: the project's diagrams against a C++-only reference, in the same process.

The reference is the same simulated plant (`add_simulation_plant`), the same integrator settings, and Drake's
C++ `InverseDynamicsController` tracking the same motion (the nominal plan resolved to joints by IK at
construction); it has no Python system and no logger. Every variant runs `--repeats` times, interleaved, and
the medians are reported, with the ratio of each variant's wall time to the reference's.

    .venv/bin/python benchmarks/bench_closed_loop.py [--duration 6] [--repeats 3] [--variants reference,adaptive]
    .venv/bin/python benchmarks/bench_closed_loop.py --scaling [--rules 9,25,49,81] [--horizons 3,6,12]

Writes benchmarks/results/closed_loop.json and .md; with ``--scaling``, closed_loop_scaling.json and .md: the
adaptive paper_fig3 diagram for every rule count R and horizon (one run each, the C++ reference of the same
horizon next to it).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from threadpoolctl import threadpool_limits

from drake_afc.diagram import (
    add_joint_inverse_dynamics,
    build_diagram,
    nominal_plan_for,
)
from drake_afc.plant_builder import (
    TIP_RADIUS,
    add_simulation_plant,
    build_nominal_plant,
)
from drake_afc.scenario import JointInverseDynamics, load_scenario
from drake_afc.systems.projector import TaskNullSpaceProjector

RESULTS = Path(__file__).resolve().parent / "results"
PAPER = Path(__file__).resolve().parents[1] / "diagrams" / "paper_fig3.yaml"
SAMPLED_1KHZ = PAPER.with_name("paper_fig3_sampled_1khz.yaml")


def _file_overrides(path) -> list[str]:
    """The 1 kHz file's controller and initial-error fields as overrides on paper_fig3 (one source: the file)."""
    scenario = load_scenario(path)
    fields = [f"controller.{name}={value}" for name, value in vars(scenario.controller).items()
              if value != getattr(type(scenario.controller)(), name)]
    return fields + [f"trajectory.initial_error_correction={scenario.trajectory.initial_error_correction}"]


FILE_1KHZ = _file_overrides(SAMPLED_1KHZ)

VARIANTS = {
    # name: overrides on diagrams/paper_fig3.yaml
    "paper_fig3": [],
    # the same diagram with the paper's constant damping K and unscaled weight states (the loop before
    # damping_rate_limit and weight_state_scale): RK3 is held at ~0.5 ms steps by the wrist's ~4000 1/s mode
    "paper_fig3_constant_damping": ["controller.damping_rate_limit=0", "controller.weight_state_scale=1"],
    # the same diagram with a looser error tolerance: fewer steps (the metrics barely move, see the note)
    "paper_fig3_accuracy_1e-4": ["simulator.accuracy=1e-4"],
    # sampled control: the torque held between ticks, the weights advanced per tick (a robot's control loop);
    # 5 kHz: the working gains as they are (docs/performance.md)
    "paper_fig3_sampled_5khz": ["control_period=0.0002"],
    # 1 kHz with diagrams/paper_fig3_sampled_1khz.yaml's controller (the model-free defaults diverge at 1 kHz)
    "paper_fig3_sampled_1khz": ["control_period=0.001"] + FILE_1KHZ,
    "reference_impedance": ["controller=!ReferenceImpedance {force_mode: track}"],
    "reference_impedance_sampled_1khz": ["controller=!ReferenceImpedance {force_mode: track}", "control_period=0.001"],
    "joint_idc_in_project_diagram": ["controller=!JointInverseDynamics {}"],
}


def cpp_reference(scenario):
    """Plant + C++ InverseDynamicsController + C++ trajectory sources; nothing else."""
    builder = DiagramBuilder()
    q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
    projector = TaskNullSpaceProjector(build_nominal_plant())  # IK pre-pass only, not in the diagram
    plan = nominal_plan_for(scenario, projector.nominal_plant, q0)
    top_face = plan.end_position + TIP_RADIUS * scenario.surface.unit_normal()
    sim = add_simulation_plant(builder, scenario.plant, scenario.robot, scenario.surface, top_face)
    sim.plant.SetDefaultPositions(sim.arm, q0)
    controller = add_joint_inverse_dynamics(builder, JointInverseDynamics(), projector, plan, q0,
                                            sim.plant.get_state_output_port(sim.arm),
                                            duration=scenario.simulation_duration)
    builder.Connect(controller.get_output_port_control(), sim.plant.get_actuation_input_port(sim.arm))
    return builder.Build()


def timed_run(diagram, scenario) -> dict:
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    with threadpool_limits(limits=1, user_api="blas"):
        simulator.Initialize()
        start = time.perf_counter()
        simulator.AdvanceTo(scenario.simulation_duration)
        wall = time.perf_counter() - start
    integrator = simulator.get_integrator()
    return {"wall_time_s": wall, "realtime_factor": scenario.simulation_duration / wall,
            "steps": integrator.get_num_steps_taken(),
            "derivative_evaluations": integrator.get_num_derivative_evaluations(),
            "step_shrinkages": integrator.get_num_step_shrinkages_from_error_control()}


def scaling(rules: list[int], horizons: list[float], out: Path) -> dict:
    """Wall time of the adaptive paper_fig3 loop for each R and horizon, against the C++ reference."""
    rows = []
    for horizon in horizons:
        common = ["output.record_replay=false", f"simulation_duration={horizon}"]
        cpp_scenario = load_scenario(PAPER, common)
        reference = timed_run(cpp_reference(cpp_scenario), cpp_scenario)
        for r in rules:
            scenario = load_scenario(PAPER, common + [f"controller.num_rules={r}"])
            diagram, handles = build_diagram(scenario)
            run = timed_run(diagram, scenario)
            rows.append({"rules": r, "horizon_s": horizon, "continuous_states": handles.controller.num_continuous_states(),
                         "cpp_reference_wall_time_s": reference["wall_time_s"],
                         "ratio_to_cpp_reference": run["wall_time_s"] / reference["wall_time_s"],
                         "us_per_derivative_evaluation": 1e6 * run["wall_time_s"] / run["derivative_evaluations"],
                         **run})
            print(f"R = {r:3d}, T = {horizon:4.1f} s: {run['wall_time_s']:7.1f} s wall "
                  f"({rows[-1]['ratio_to_cpp_reference']:.0f}x the C++ reference), {run['steps']} steps")
    out.mkdir(parents=True, exist_ok=True)
    report = {"machine": platform.processor() or platform.machine(), "runs": rows}
    (out / "closed_loop_scaling.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# Closed-loop scaling: adaptive paper_fig3 by rule count R and horizon (one run each)", "",
             "| R | states | horizon (s) | wall (s) | real-time factor | ratio to C++ reference | steps | "
             "derivative evals | µs / eval |", "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| {row['rules']} | {row['continuous_states']} | {row['horizon_s']:g} | {row['wall_time_s']:.1f} | "
                     f"{row['realtime_factor']:.3f} | {row['ratio_to_cpp_reference']:.0f} | {row['steps']} | "
                     f"{row['derivative_evaluations']} | {row['us_per_derivative_evaluation']:.0f} |")
    (out / "closed_loop_scaling.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return report


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--scaling", action="store_true", help="the R x horizon scaling study instead")
    parser.add_argument("--rules", default="9,25,49,81")
    parser.add_argument("--horizons", default="3,6,12")
    args = parser.parse_args(argv)
    if args.scaling:
        scaling([int(r) for r in args.rules.split(",")], [float(h) for h in args.horizons.split(",")], args.out)
        return
    names = [v for v in args.variants.split(",") if v]
    common = ["output.record_replay=false", f"simulation_duration={args.duration}"]
    scenarios = {name: load_scenario(PAPER, common + VARIANTS[name]) for name in names}
    cpp_scenario = load_scenario(PAPER, common)

    runs = {"cpp_reference": []} | {name: [] for name in names}
    for _ in range(args.repeats):  # interleaved, so machine-load drifts hit every variant alike
        runs["cpp_reference"].append(timed_run(cpp_reference(cpp_scenario), cpp_scenario))
        for name in names:
            diagram, _ = build_diagram(scenarios[name])
            runs[name].append(timed_run(diagram, scenarios[name]))

    def median(values):
        return statistics.median(values)

    reference_wall = median([r["wall_time_s"] for r in runs["cpp_reference"]])
    summary = {}
    for name, results in runs.items():
        wall = median([r["wall_time_s"] for r in results])
        summary[name] = {
            "controller": "InverseDynamicsController (C++ only)" if name == "cpp_reference"
            else type(scenarios[name].controller).__name__,
            "wall_time_s_median": wall,
            "realtime_factor_median": args.duration / wall,
            "ratio_to_cpp_reference": wall / reference_wall,
            "steps": results[0]["steps"], "derivative_evaluations": results[0]["derivative_evaluations"],
            "step_shrinkages": results[0]["step_shrinkages"],
            "us_per_derivative_evaluation": 1e6 * wall / results[0]["derivative_evaluations"],
            "wall_times_s": [r["wall_time_s"] for r in results],
        }
    report = {"duration_s": args.duration, "repeats": args.repeats, "machine": platform.processor() or platform.machine(),
              "integrator": {"scheme": cpp_scenario.simulator.integration_scheme,
                             "accuracy": cpp_scenario.simulator.accuracy,
                             "max_step_size_s": cpp_scenario.simulator.max_step_size},
              "variants": summary}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "closed_loop.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = [f"# Closed-loop speed ({args.duration} s simulated, median of {args.repeats})", "",
             f"Integrator: {report['integrator']}", "",
             "| variant | controller | wall (s) | real-time factor | ratio to C++ reference | steps | derivative evals | µs / eval |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for name, s in summary.items():
        lines.append(f"| {name} | {s['controller']} | {s['wall_time_s_median']:.2f} | {s['realtime_factor_median']:.2f} | "
                     f"{s['ratio_to_cpp_reference']:.2f} | {s['steps']} | {s['derivative_evaluations']} | "
                     f"{s['us_per_derivative_evaluation']:.0f} |")
    (args.out / "closed_loop.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
