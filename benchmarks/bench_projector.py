"""Evaluation time of the TaskNullSpaceProjector.

One evaluation = what a controller step costs the projector: a new estimated_state on a context (the fixed
input's value is changed in place, which invalidates the cache entry), then Eval of the ``kinematics`` and
``generalized_force`` outputs (the decomposition is computed once, in the cache entry).

Timed for both backends (the compiled decomposition, the default, and ``backend="numpy"``). Also reported, for
the numpy backend: the breakdown of ``TaskNullSpaceProjector.compute`` into the numpy ``decompose`` and the rest,
the Drake calls of the same model terms (each timed alone on the nominal plant) and the compiled chain's calls that
compute them instead (drake_afc.systems.projector.JacobianAndMass), and the cost of
``drake_afc.math.task_space_dynamics.combined_model`` (the oracle's ground-truth model).

    .venv/bin/python benchmarks/bench_projector.py [--calls 10000] [--out benchmarks/results]

Writes ``projector.json`` and ``projector.md`` to --out.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import pydrake
from pydrake.multibody.tree import JacobianWrtVariable

import drake_afc.systems.projector as projector_module
from drake_afc.math.decomposition import decompose, permute_drake_jacobian
from drake_afc.math.task_space_dynamics import combined_model
from drake_afc.plant_builder import TOOL_FRAME, build_nominal_plant
from drake_afc.systems.projector import JacobianAndMass, TaskNullSpaceProjector

Q0 = np.deg2rad([10, 20, 30, 10, 50, 60, 70])


def _states(n: int, seed: int = 0) -> np.ndarray:
    """n distinct states near the paper's q(0) (regular configurations, joint velocities up to 1 rad/s)."""
    rng = np.random.default_rng(seed)
    q = Q0 + rng.uniform(-0.2, 0.2, size=(n, 7))
    q[:, 3] = np.abs(q[:, 3]) + 0.1  # keep the elbow bent
    return np.hstack([q, rng.uniform(-1.0, 1.0, size=(n, 7))])


def _summary(samples_ns) -> dict:
    us = np.asarray(samples_ns, dtype=float) * 1e-3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "mean_us": float(np.mean(us)), "min_us": float(np.min(us)), "calls": int(us.size)}


def bench_evaluation(projector: TaskNullSpaceProjector, states: np.ndarray, warmup: int = 200) -> dict:
    context = projector.CreateDefaultContext()
    fixed_state = projector.GetInputPort("estimated_state").FixValue(context, states[0])
    projector.GetInputPort("task_force").FixValue(context, np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3, 0.5]))
    kinematics = projector.GetOutputPort("kinematics")
    torque = projector.GetOutputPort("generalized_force")
    clock = time.perf_counter_ns
    samples = np.empty(len(states), dtype=np.int64)
    for k in range(-warmup, len(states)):
        x = states[k % len(states)]
        start = clock()
        # GetMutableData() notifies the dependents (the cache entry goes out of date).
        fixed_state.GetMutableData().get_mutable_value().SetFromVector(x)
        kinematics.Eval(context)
        torque.Eval(context)
        samples[max(k, 0)] = clock() - start
    # the last evaluation really used the last state
    if not np.array_equal(np.concatenate([kinematics.Eval(context).q, kinematics.Eval(context).qdot]), states[-1]):
        raise RuntimeError("the projector did not see the new state: the benchmark measures a cache hit")
    return _summary(samples)


def bench_compute_breakdown(projector: TaskNullSpaceProjector, states: np.ndarray) -> dict:
    """compute() split into the numpy decompose() (timed inside the real compute()) and the rest; beside it the
    Drake calls of the model terms (timed one by one on a fresh context of the same nominal plant) and the compiled
    chain's calls that compute() makes instead."""
    plant = build_nominal_plant()
    ctx = plant.CreateDefaultContext()
    frame, world = plant.GetFrameByName(TOOL_FRAME), plant.world_frame()
    zero = np.zeros(3)
    calls = {
        "SetPositionsAndVelocities": lambda x: plant.SetPositionsAndVelocities(ctx, x),
        "CalcRelativeTransform": lambda x: plant.CalcRelativeTransform(ctx, world, frame),
        "CalcJacobianSpatialVelocity": lambda x: permute_drake_jacobian(plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, frame, zero, world, world)),
        "CalcBiasSpatialAcceleration": lambda x: plant.CalcBiasSpatialAcceleration(
            ctx, JacobianWrtVariable.kV, frame, zero, world, world),
        "CalcMassMatrix": lambda x: plant.CalcMassMatrix(ctx),
        "CalcBiasTerm": lambda x: plant.CalcBiasTerm(ctx),
        "CalcGravityGeneralizedForces": lambda x: plant.CalcGravityGeneralizedForces(ctx),
    }
    model = JacobianAndMass(plant, TOOL_FRAME)  # the compiled chain, what compute() calls instead
    chain_calls = {
        "JacobianAndMass.with_pose (J, M, X_WE)": lambda x: model.with_pose(x[:7]),
        "JacobianAndMass.bias_and_gravity (C qdot, g)": lambda x: model.bias_and_gravity(x[:7], x[7:]),
    }
    clock = time.perf_counter_ns
    drake = {name: np.empty(len(states), dtype=np.int64) for name in calls}
    chain = {name: np.empty(len(states), dtype=np.int64) for name in chain_calls}
    for k, x in enumerate(states):
        for name, call in calls.items():
            start = clock()
            call(x)
            drake[name][k] = clock() - start
        for name, call in chain_calls.items():
            start = clock()
            call(x)
            chain[name][k] = clock() - start

    decompose_ns = []

    def timed_decompose(*args, **kwargs):
        start = clock()
        result = decompose(*args, **kwargs)
        decompose_ns.append(clock() - start)
        return result

    compute_ns = np.empty(len(states), dtype=np.int64)
    original = projector_module.decompose
    projector_module.decompose = timed_decompose
    try:
        for k, x in enumerate(states):
            start = clock()
            projector.compute(x[:7], x[7:])
            compute_ns[k] = clock() - start
    finally:
        projector_module.decompose = original
    compute = _summary(compute_ns)
    numpy_part = _summary(decompose_ns)
    drake_summaries = {name: _summary(v) for name, v in drake.items()}
    drake_total = _summary(np.sum(list(drake.values()), axis=0))
    return {
        "compute": compute,
        "decompose_numpy": numpy_part,
        "drake_calls": drake_summaries,
        "drake_calls_total": drake_total,
        "chain_calls": {name: _summary(v) for name, v in chain.items()},
        "compute_minus_decompose": _summary(compute_ns - np.asarray(decompose_ns)),
    }


def bench_combined_model(projector: TaskNullSpaceProjector, states: np.ndarray) -> dict:
    clock = time.perf_counter_ns
    with_decomposition, alone = [], []
    for x in states:
        d = projector.compute(x[:7], x[7:])
        start = clock()
        combined_model(projector, x[:7], x[7:], d)
        with_decomposition.append(clock() - start)
        start = clock()
        combined_model(projector, x[:7], x[7:])
        alone.append(clock() - start)
    return {"given_decomposition": _summary(with_decomposition), "including_compute": _summary(alone)}


def _drake_version() -> str:
    try:
        return importlib.metadata.version("drake")
    except importlib.metadata.PackageNotFoundError:
        return getattr(pydrake, "__version__", "?")


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _markdown(result: dict) -> str:
    e, n, b = result["evaluation"], result["evaluation_numpy"], result["compute_breakdown"]
    lines = [
        "# TaskNullSpaceProjector evaluation time",
        "",
        f"{result['date']} · {result['environment']['cpu']} · Python {result['environment']['python']} · "
        f"pydrake {result['environment']['pydrake']} · numpy {result['environment']['numpy']}",
        "",
        f"One evaluation = new `estimated_state` value + Eval of `kinematics` and `generalized_force`, "
        f"{e['calls']} calls (distinct states near q(0)).",
        "",
        "| quantity | median µs | p99 µs | mean µs |",
        "|---|---:|---:|---:|",
        f"| **projector evaluation** (compiled decomposition, the default) | **{e['median_us']:.1f}** | "
        f"**{e['p99_us']:.1f}** | {e['mean_us']:.1f} |",
        f"| projector evaluation, `backend=\"numpy\"` | {n['median_us']:.1f} | {n['p99_us']:.1f} | {n['mean_us']:.1f} |",
        "| *breakdown of the numpy backend:* | | | |",
        f"| `compute(q, qdot)` | {b['compute']['median_us']:.1f} | {b['compute']['p99_us']:.1f} | "
        f"{b['compute']['mean_us']:.1f} |",
        f"| ├ numpy `decompose` | {b['decompose_numpy']['median_us']:.1f} | {b['decompose_numpy']['p99_us']:.1f} | "
        f"{b['decompose_numpy']['mean_us']:.1f} |",
        f"| ├ rest of `compute` (the compiled chain's J, M and pose + glue) | {b['compute_minus_decompose']['median_us']:.1f} | "
        f"{b['compute_minus_decompose']['p99_us']:.1f} | {b['compute_minus_decompose']['mean_us']:.1f} |",
        f"| └ Drake's calls for the same terms (sum, each alone) | {b['drake_calls_total']['median_us']:.1f} | "
        f"{b['drake_calls_total']['p99_us']:.1f} | {b['drake_calls_total']['mean_us']:.1f} |",
    ]
    for name, s in b["drake_calls"].items():
        lines.append(f"| &nbsp;&nbsp;&nbsp;`{name}` | {s['median_us']:.1f} | {s['p99_us']:.1f} | {s['mean_us']:.1f} |")
    lines.append("| *the compiled chain's calls that replace them (drake_afc.math.compiled_chain):* | | | |")
    for name, s in b["chain_calls"].items():
        lines.append(f"| &nbsp;&nbsp;&nbsp;`{name}` | {s['median_us']:.1f} | {s['p99_us']:.1f} | {s['mean_us']:.1f} |")
    c = result["combined_model"]
    lines += [
        f"| `combined_model` (decomposition given) | {c['given_decomposition']['median_us']:.1f} | "
        f"{c['given_decomposition']['p99_us']:.1f} | {c['given_decomposition']['mean_us']:.1f} |",
        f"| `combined_model` (incl. `compute`) | {c['including_compute']['median_us']:.1f} | "
        f"{c['including_compute']['p99_us']:.1f} | {c['including_compute']['mean_us']:.1f} |",
        "",
        "The evaluation minus `compute` is the LeafSystem overhead (input Eval, cache bookkeeping, output copies).",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=10_000, help="evaluations to time (default 10000)")
    parser.add_argument("--breakdown-calls", type=int, default=2_000, help="calls for the compute breakdown")
    parser.add_argument("--model-calls", type=int, default=1_000, help="calls for combined_model")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    if args.calls < 1:
        parser.error("--calls must be >= 1")

    projector = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)  # the compiled decomposition
    # the breakdown times the numpy decompose() inside compute(): the numpy reference backend
    reference = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, backend="numpy")
    result = {
        "benchmark": "projector",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "environment": {"python": platform.python_version(), "pydrake": _drake_version(),
                        "numpy": np.__version__, "cpu": _cpu_name(), "platform": platform.platform()},
        "evaluation": bench_evaluation(projector, _states(args.calls)),
        "evaluation_numpy": bench_evaluation(reference, _states(args.calls)),
        "compute_breakdown": bench_compute_breakdown(reference, _states(args.breakdown_calls, seed=1)),
        "combined_model": bench_combined_model(projector, _states(args.model_calls, seed=2)),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "projector.json").write_text(json.dumps(result, indent=2) + "\n")
    markdown = _markdown(result)
    (args.out / "projector.md").write_text(markdown)
    print(markdown)
    print(f"wrote {args.out / 'projector.json'} and {args.out / 'projector.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
