"""Closed-loop speed: the project's diagrams against a C++-only reference, in the same process.

The reference is the same simulated plant (`add_simulation_plant`), the same integrator settings, and Drake's
C++ `InverseDynamicsController` tracking the same motion (the nominal plan resolved to joints by IK at
construction); it has no Python system and no logger. Every variant runs `--repeats` times, interleaved, and
each variant's ratio to the reference is the median of its runs' ratios to a reference run just before each.

Floors run beside them (FLOORS): the reference with its torque held by a 1 kHz ZeroOrderHold (C++ only; the
integrator stops at every tick), and the reference's torque passed through one Python system that only evaluates the
nominal kinematics a task-space controller needs (pose, J, Jdot qdot, M), at every derivative evaluation or once per
1 kHz tick. No Python task-space controller of that structure can be faster than its floor.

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
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ZeroOrderHold
from threadpoolctl import threadpool_limits

from drake_afc.diagram import add_joint_inverse_dynamics, build_diagram
from drake_afc.plant_builder import (
    TIP_RADIUS,
    TOOL_FRAME,
    add_simulation_plant,
    build_nominal_plant,
)
from drake_afc.scenario import JointInverseDynamics, load_scenario
from drake_afc.scenario_plan import nominal_plan_for
from drake_afc.simulation import frozen_heap
from drake_afc.systems.projector import JacobianAndMass, TaskNullSpaceProjector

RESULTS = Path(__file__).resolve().parent / "results"
PAPER = Path(__file__).resolve().parents[1] / "diagrams" / "paper_fig3.yaml"


VARIANTS = {
    # name: overrides on diagrams/paper_fig3.yaml
    "paper_fig3": [],
    # the same diagram without the damping rate limit and with unscaled weight states (the loop before
    # damping.rate_limit and adaptation.state_scale): RK3 is then held at the light wrist's fast damping modes
    "paper_fig3_no_damping_rate_limit": ["controller.damping.rate_limit=0", "controller.adaptation.state_scale=1"],
    # the same diagram with a looser error tolerance: fewer steps (the metrics barely move, see the note)
    "paper_fig3_accuracy_1e-4": ["simulator.accuracy=1e-4"],
    # sampled control: the torque held between ticks, the weights advanced per tick (a robot's control loop);
    # 5 kHz: the working gains as they are (docs/performance.md)
    "paper_fig3_sampled_5khz": ["control_period=0.0002"],
    # 1 kHz: diagrams/paper_fig3_sampled_1khz.yaml (the same defaults, control_period = 1 ms)
    "paper_fig3_sampled_1khz": ["control_period=0.001"],
    "reference_impedance": ["controller=!ReferenceImpedance {force_mode: track}"],
    "reference_impedance_sampled_1khz": ["controller=!ReferenceImpedance {force_mode: track}", "control_period=0.001"],
    "joint_idc_in_project_diagram": ["controller=!JointInverseDynamics {}"],
}
# Floors, not scenarios (keyword arguments of cpp_reference): the C++ reference with its torque held at 1 kHz;
# the reference's torque through a Python system that only evaluates the nominal kinematics, continuous and at 1 kHz
FLOORS = {
    "cpp_reference_sampled_1khz": dict(control_period=1e-3),
    "python_kinematics_floor": dict(python_kinematics=True),
    "python_kinematics_floor_sampled_1khz": dict(control_period=1e-3, python_kinematics=True),
    # the model queries of the sampled adaptive law's tick and nothing else: the pose, J and M at the state and J and
    # M at the two displaced configurations of its finite differences (the compiled chain's, as the law's)
    "python_law_queries_floor_sampled_1khz": dict(control_period=1e-3, python_kinematics="law"),
}


class KinematicsPassThrough(LeafSystem):
    """The least a Python task-space controller computes per evaluation: it reads the arm's state, evaluates the
    nominal kinematics the projector needs (pose, J, Jdot qdot, M of the nominal plant) and passes the C++
    controller's torque through unchanged. Continuous: at every derivative evaluation; with ``period``: once per
    tick in a periodic event, the torque held between ticks (a zero-order hold). A floor, not a controller."""

    def __init__(self, nominal_plant, period: float | None = None, queries: str = "kinematics"):
        super().__init__()
        self._plant, self._context = nominal_plant, nominal_plant.CreateDefaultContext()
        self._law_queries = queries == "law"  # the sampled law's: pose, J, M, then J and M at two displaced q
        self._displaced = JacobianAndMass(nominal_plant, TOOL_FRAME)
        self._directions = np.eye(7)[:2] * 1e-6
        self._frame, self._world = nominal_plant.GetFrameByName(TOOL_FRAME), nominal_plant.world_frame()
        self._origin = np.zeros(3)
        self._state = self.DeclareVectorInputPort("estimated_state", 14)
        self._torque = self.DeclareVectorInputPort("torque", 7)
        if period is None:
            self.DeclareVectorOutputPort("generalized_force", 7, self._calc_torque)
        else:
            held = self.DeclareDiscreteState(7)
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)
            self.DeclareStateOutputPort("generalized_force", held)

    def _torque_after_kinematics(self, context) -> np.ndarray:
        x = self._state.Eval(context)
        if self._law_queries:
            self._displaced.with_pose(x[:7])
            for direction in self._directions:
                self._displaced(x[:7] + direction)
            return self._torque.Eval(context)
        plant, ctx, frame, world, origin = self._plant, self._context, self._frame, self._world, self._origin
        plant.SetPositionsAndVelocities(ctx, x)
        plant.CalcRelativeTransform(ctx, world, frame)
        plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frame, origin, world, world)
        plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, frame, origin, world, world)
        plant.CalcMassMatrix(ctx)
        return self._torque.Eval(context)

    def _calc_torque(self, context, output):
        output.SetFromVector(self._torque_after_kinematics(context))

    def _tick(self, context, discrete_state):
        discrete_state.get_mutable_vector(0).SetFromVector(self._torque_after_kinematics(context))


def cpp_reference(scenario, control_period: float | None = None, python_kinematics: bool | str = False):
    """Plant + C++ InverseDynamicsController + C++ trajectory sources; nothing else.

    With ``control_period`` its torque is held by a ZeroOrderHold (the C++ floor of a sampled loop: an
    integrator stop per tick); with ``python_kinematics`` it passes through a KinematicsPassThrough (at every
    evaluation or, with ``control_period``, at every tick instead of the hold): the floor of any Python
    task-space controller (``python_kinematics="law"``: the sampled adaptive law's queries instead)."""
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
    torque = controller.get_output_port_control()
    if python_kinematics:
        queries = "law" if python_kinematics == "law" else "kinematics"
        floor = builder.AddSystem(KinematicsPassThrough(projector.nominal_plant, control_period, queries))
        builder.Connect(sim.plant.get_state_output_port(sim.arm), floor.GetInputPort("estimated_state"))
        builder.Connect(torque, floor.GetInputPort("torque"))
        torque = floor.get_output_port()
    elif control_period is not None:
        hold = builder.AddSystem(ZeroOrderHold(control_period, torque.size()))
        builder.Connect(torque, hold.get_input_port())
        torque = hold.get_output_port()
    builder.Connect(torque, sim.plant.get_actuation_input_port(sim.arm))
    return builder.Build()


def timed_run(diagram, scenario) -> dict:
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    with threadpool_limits(limits=1, user_api="blas"):
        simulator.Initialize()
        start = time.perf_counter()
        with frozen_heap():  # as drake_afc.simulation runs a scenario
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
            scenario = load_scenario(PAPER, common + [f"controller.premise.num_rules={r}"])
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


def _controller_name(variant: str, scenarios: dict) -> str:
    if variant == "cpp_reference":
        return "InverseDynamicsController (C++ only)"
    if variant in FLOORS:
        floor = FLOORS[variant]
        through = {True: " through Python kinematics", "law": " through the sampled law's model queries (compiled)"}
        return ("InverseDynamicsController" + through.get(floor.get("python_kinematics"), "")
                + (", 1 kHz hold" if floor.get("control_period") else ""))
    return type(scenarios[variant].controller).__name__


def _control_period(variant: str, scenarios: dict) -> float | None:
    if variant == "cpp_reference":
        return None
    if variant in FLOORS:
        return FLOORS[variant].get("control_period")
    return scenarios[variant].control_period


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--variants", default=",".join([*VARIANTS, *FLOORS]))
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--scaling", action="store_true", help="the R x horizon scaling study instead")
    parser.add_argument("--rules", default="9,25,49,81")
    parser.add_argument("--horizons", default="3,6,12")
    args = parser.parse_args(argv)
    if args.scaling:
        scaling([int(r) for r in args.rules.split(",")], [float(h) for h in args.horizons.split(",")], args.out)
        return
    names = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(names) - set(VARIANTS) - set(FLOORS))
    if unknown:
        parser.error(f"unknown variants {unknown}; known: {', '.join([*VARIANTS, *FLOORS])}")
    common = ["output.record_replay=false", f"simulation_duration={args.duration}"]
    cpp_scenario = load_scenario(PAPER, common)
    scenarios = {name: load_scenario(PAPER, common + VARIANTS[name]) if name in VARIANTS else cpp_scenario
                 for name in names}

    # Each variant right after a run of the reference, and its ratio to that run: this machine's speed changes by up to
    # ~1.5x from one second to the next (every variant alike), so a ratio of medians taken at different moments
    # compares machine states; the median of the adjacent pairs' ratios compares the loops.
    runs = {"cpp_reference": []} | {name: [] for name in names}
    ratios = {name: [] for name in names}
    for _ in range(args.repeats):
        for name in names:
            reference = timed_run(cpp_reference(cpp_scenario), cpp_scenario)
            runs["cpp_reference"].append(reference)
            diagram = cpp_reference(cpp_scenario, **FLOORS[name]) if name in FLOORS else build_diagram(scenarios[name])[0]
            runs[name].append(timed_run(diagram, scenarios[name]))
            ratios[name].append(runs[name][-1]["wall_time_s"] / reference["wall_time_s"])

    def median(values):
        return statistics.median(values)

    summary = {}
    for name, results in runs.items():
        wall = median([r["wall_time_s"] for r in results])
        summary[name] = {
            "controller": _controller_name(name, scenarios),
            "wall_time_s_median": wall,
            "realtime_factor_median": args.duration / wall,
            "ratio_to_cpp_reference": median(ratios[name]) if name in ratios else 1.0,
            "ratios_to_the_reference_before": ratios.get(name, []),
            "steps": results[0]["steps"], "derivative_evaluations": results[0]["derivative_evaluations"],
            "step_shrinkages": results[0]["step_shrinkages"],
            "us_per_derivative_evaluation": 1e6 * wall / results[0]["derivative_evaluations"],
            "wall_times_s": [r["wall_time_s"] for r in results],
        }
    # A sampled variant's Python time per tick: its wall time beyond the C++ reference held at the same rate (the
    # plant's share of a tick), divided by the ticks; what a real 1 kHz loop would have to fit into its period
    # (in the reference's time: the two ratios times the reference's median wall time, so that both come from pairs)
    hold_floor = summary.get("cpp_reference_sampled_1khz")
    reference_wall = summary["cpp_reference"]["wall_time_s_median"]
    for name, entry in summary.items():
        period = _control_period(name, scenarios)
        if hold_floor is not None and period == 1e-3 and name != "cpp_reference_sampled_1khz":
            ticks = round(args.duration / period)
            excess = entry["ratio_to_cpp_reference"] - hold_floor["ratio_to_cpp_reference"]
            entry["python_us_per_tick"] = 1e6 * excess * reference_wall / ticks
    report = {"duration_s": args.duration, "repeats": args.repeats, "machine": platform.processor() or platform.machine(),
              "integrator": {"scheme": cpp_scenario.simulator.integration_scheme,
                             "accuracy": cpp_scenario.simulator.accuracy,
                             "max_step_size_s": cpp_scenario.simulator.max_step_size},
              "variants": summary}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "closed_loop.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = [f"# Closed-loop speed ({args.duration} s simulated, median of {args.repeats})", "",
             f"Integrator: {report['integrator']}", "",
             "Each variant's ratio is the median of its runs' ratios to the reference's run just before each (the "
             "machine's speed drifts between runs); the wall times are the medians of all runs; a 1 kHz variant's "
             "Python per tick is its ratio beyond the held reference's, times the reference's median wall time, per "
             "tick.", "",
             "| variant | controller | wall (s) | real-time factor | ratio to C++ reference | steps | derivative evals | "
             "µs / eval | Python µs / 1 kHz tick |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in summary.items():
        per_tick = f"{s['python_us_per_tick']:.0f}" if "python_us_per_tick" in s else "—"
        lines.append(f"| {name} | {s['controller']} | {s['wall_time_s_median']:.2f} | {s['realtime_factor_median']:.2f} | "
                     f"{s['ratio_to_cpp_reference']:.2f} | {s['steps']} | {s['derivative_evaluations']} | "
                     f"{s['us_per_derivative_evaluation']:.0f} | {per_tick} |")
    (args.out / "closed_loop.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
