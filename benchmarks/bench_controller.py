"""Controller step cost: one output + time-derivative evaluation of the adaptive fuzzy controller.

For each rule count R, the controller of diagrams/paper_fig3.yaml is built, its inputs are fixed at
states sampled along the paper scenario, and every call perturbs its continuous state (so no cache can be
reused), then evaluates `task_force` and `EvalTimeDerivatives`, as the integrator does once per derivative
evaluation. The adaptive controller runs its compiled law (drake_afc.math.compiled_law); at the first R it is also
timed with ``backend="numpy"`` (the reference implementation), and the kernels' first-call JIT compile is
measured in fresh processes with an empty numba cache (cold) and with the cache written (warm). The projector
(the decomposition the controller reads) is timed the same way. A cProfile run splits the step into Drake
calls, numpy/scipy and the project's Python (the compiled kernels count as drake_afc).

    .venv/bin/python benchmarks/bench_controller.py [--calls 10000] [--rules 9,25,49,81]

Writes benchmarks/results/controller_step.json and .md.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from drake_afc.diagram import build_diagram
from drake_afc.scenario import load_scenario

RESULTS = Path(__file__).resolve().parent / "results"
PAPER = Path(__file__).resolve().parents[1] / "diagrams" / "paper_fig3.yaml"


def sample_states(handles, count: int, rng) -> list[np.ndarray]:
    """Joint states near the planned motion: q(0) plus small random offsets and velocities."""
    return [np.concatenate([handles.q0 + 0.05 * rng.standard_normal(7), 0.2 * rng.standard_normal(7)])
            for _ in range(count)]


def controller_step_times(controller, handles, calls: int, rng) -> np.ndarray:
    """Per-call wall times (us) of task_force + derivatives with fixed inputs and a perturbed state."""
    context = controller.CreateDefaultContext()
    context.SetTime(1.5)  # after the working set's N2 activation and adaptation ramp: the steady-state law
    states = sample_states(handles, 50, rng)
    kinematics = [handles.projector.compute(x[:7], x[7:]) for x in states]
    desired = [handles.plan.evaluate(t).pack() for t in np.linspace(0.0, 3.0, 50)]
    kin_port = controller.GetInputPort("kinematics")
    des_port = controller.GetInputPort("desired_task_state")
    controller.GetInputPort("contact_wrench").FixValue(context, np.zeros(6))
    output = controller.GetOutputPort("task_force")
    x0 = context.get_continuous_state_vector().CopyToVector()
    has_state = x0.size > 0
    kin_value = kin_port.FixValue(context, kinematics[0])
    des_port.FixValue(context, desired[0])
    times = np.empty(calls)
    perturbations = 1e-6 * rng.standard_normal((64, x0.size)) if has_state else None
    for i in range(calls):
        kin_value.GetMutableData().set_value(kinematics[i % 50])  # a new state of the arm
        if has_state:
            context.SetContinuousState(x0 + perturbations[i % 64])
        start = time.perf_counter_ns()
        output.Eval(context)
        if has_state:
            controller.EvalTimeDerivatives(context)
        times[i] = (time.perf_counter_ns() - start) * 1e-3
    return times


def projector_step_times(projector, handles, calls: int, rng) -> np.ndarray:
    context = projector.CreateDefaultContext()
    states = sample_states(handles, 64, rng)
    state_value = projector.GetInputPort("estimated_state").FixValue(context, states[0])
    projector.GetInputPort("task_force").FixValue(context, np.ones(7))
    kinematics = projector.GetOutputPort("kinematics")
    torque = projector.GetOutputPort("generalized_force")
    times = np.empty(calls)
    for i in range(calls):
        state_value.GetMutableData().get_mutable_value().SetFromVector(states[i % 64])
        start = time.perf_counter_ns()
        kinematics.Eval(context)
        torque.Eval(context)
        times[i] = (time.perf_counter_ns() - start) * 1e-3
    return times


def profile_breakdown(function) -> dict:
    """Self time (us per call) of Drake bindings, numpy/scipy and the project's Python inside ``function``."""
    profiler = cProfile.Profile()
    profiler.enable()
    calls = function()
    profiler.disable()
    stats = pstats.Stats(profiler)
    groups = {"drake": 0.0, "numpy_scipy": 0.0, "drake_afc": 0.0, "other": 0.0}
    for (filename, _, name), (_, _, self_time, _, _) in stats.stats.items():
        if "pydrake" in filename or "pydrake" in name or name.startswith("<built-in method pydrake"):
            groups["drake"] += self_time
        elif "numpy" in filename or "scipy" in filename or "numpy" in name or "scipy" in name:
            groups["numpy_scipy"] += self_time
        elif "drake_afc" in filename:
            groups["drake_afc"] += self_time
        else:
            groups["other"] += self_time
    total = sum(groups.values())
    return {key: {"us_per_call": 1e6 * value / calls, "share": value / total} for key, value in groups.items()}


def numpy_backend_twin(controller):
    """The same controller (config, premise, null rates, initial state) on the numpy reference path."""
    from drake_afc.systems.fuzzy_adaptive_controller import FuzzyAdaptiveController, FuzzyAdaptiveLaw

    law = controller.law
    return FuzzyAdaptiveController(FuzzyAdaptiveLaw(controller.config, controller.premise, law.null_rates, law.q_ref,
                                                    controller.initial_state(), law.joint2_reference,
                                                    backend="numpy"))


def jit_compile_seconds() -> dict:
    """Wall time (s) of drake_afc.math.compiled_law.compile_kernels() in a fresh process with an empty numba cache
    (cold: what a fresh CI venv pays once) and again with that cache (warm), plus the numba import."""
    code = ("import time; t = time.perf_counter(); import numba; t_import = time.perf_counter() - t; "
            "from drake_afc.math.compiled_law import compile_kernels; print(t_import, compile_kernels())")
    result = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
        for key in ("cold", "warm"):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            numba_import, seconds = (float(v) for v in out.stdout.split())
            result[f"{key}_s"] = seconds
            result["numba_import_s"] = numba_import
    return result


def summary(times: np.ndarray) -> dict:
    return {"median_us": float(np.median(times)), "p99_us": float(np.percentile(times, 99)),
            "mean_us": float(np.mean(times)), "calls": int(len(times))}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=10000)
    parser.add_argument("--rules", default="9,25,49,81")
    parser.add_argument("--controller", default="!AdaptiveFuzzy {}", help="the controller tag to benchmark")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    report = {"calls": args.calls, "controller": args.controller, "by_rules": {}}
    with threadpool_limits(limits=1, user_api="blas"):
        for rules in [int(r) for r in args.rules.split(",")]:
            overrides = ["output.record_replay=false", f"controller={args.controller}"]
            if "AdaptiveFuzzy" in args.controller:
                overrides.append(f"controller.premise.num_rules={rules}")
            scenario = load_scenario(PAPER, overrides)
            _, handles = build_diagram(scenario)
            controller_step_times(handles.controller, handles, 500, rng)  # warm-up
            times = controller_step_times(handles.controller, handles, args.calls, rng)
            entry = {"controller_step": summary(times),
                     "continuous_states": int(handles.controller.num_continuous_states())}
            if rules == int(args.rules.split(",")[0]):
                entry["profile"] = profile_breakdown(
                    lambda: (controller_step_times(handles.controller, handles, 2000, rng), 2000)[1])
                if "AdaptiveFuzzy" in args.controller:
                    twin = numpy_backend_twin(handles.controller)
                    controller_step_times(twin, handles, 500, rng)
                    entry["controller_step_numpy_backend"] = summary(
                        controller_step_times(twin, handles, args.calls, rng))
                    print(f"R = {rules:3d}: numpy backend median "
                          f"{entry['controller_step_numpy_backend']['median_us']:.1f} us")
                entry["projector_step"] = summary(projector_step_times(handles.projector, handles, args.calls, rng))
                entry["projector_profile"] = profile_breakdown(
                    lambda: (projector_step_times(handles.projector, handles, 2000, rng), 2000)[1])
            report["by_rules"][rules] = entry
            print(f"R = {rules:3d}: controller step median {entry['controller_step']['median_us']:.1f} us, "
                  f"p99 {entry['controller_step']['p99_us']:.1f} us ({entry['continuous_states']} states)")
    if "AdaptiveFuzzy" in args.controller:
        report["jit_compile"] = jit_compile_seconds()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "controller_step.json").write_text(json.dumps(report, indent=2) + "\n")
    first_rules = int(args.rules.split(",")[0])
    first = report["by_rules"][first_rules]
    lines = [f"# Controller step ({args.calls} calls each, `{args.controller}`)", "",
             "Medians on a 2-core machine shared with other jobs: expect ±20 % between runs.", "",
             "| rules R | continuous states | median (µs) | p99 (µs) |", "|---:|---:|---:|---:|"]
    for rules, entry in report["by_rules"].items():
        lines.append(f"| {rules} | {entry['continuous_states']} | {entry['controller_step']['median_us']:.1f} | "
                     f"{entry['controller_step']['p99_us']:.1f} |")
    if "controller_step_numpy_backend" in first:
        reference = first["controller_step_numpy_backend"]
        lines += ["", f"The same step on the numpy reference path (`backend=\"numpy\"`, R = {first_rules}): median "
                  f"{reference['median_us']:.1f} µs, p99 {reference['p99_us']:.1f} µs."]
    if "jit_compile" in report:
        jit = report["jit_compile"]
        lines += ["", f"JIT compile of the kernels (fresh process): {jit['cold_s']:.1f} s with an empty numba cache, "
                  f"{jit['warm_s']:.2f} s loading the cache (numba import {jit['numba_import_s']:.2f} s)."]
    lines += ["", f"Projector (kinematics + generalized_force for a new state): median "
              f"{first['projector_step']['median_us']:.1f} µs, p99 {first['projector_step']['p99_us']:.1f} µs.", "",
              "Self-time breakdown (µs per call, cProfile adds overhead; shares are the useful part):", "",
              "| part | controller step | projector step |", "|---|---:|---:|"]
    for key in first["profile"]:
        c, p = first["profile"][key], first["projector_profile"][key]
        lines.append(f"| {key} | {c['us_per_call']:.1f} ({100 * c['share']:.0f} %) | "
                     f"{p['us_per_call']:.1f} ({100 * p['share']:.0f} %) |")
    (args.out / "controller_step.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
