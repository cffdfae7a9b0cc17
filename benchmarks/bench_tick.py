"""The 1 kHz tick's compute budget: how much of each 1 ms period the sampled loop's Python side takes.

A real 1 kHz loop must compute a tick's torque in well under its period, every tick (a late tick is a missed
deadline, so the tail matters as much as the median). This benchmark runs diagrams/paper_fig3_sampled_1khz.yaml
(6 s: approach, contact, force regulation) and, in the same process, Drake's C++ reference held at 1 kHz
(bench_closed_loop.cpp_reference: the same plant and integrator, no Python). With one integrator step per tick
(the tick bounds the steps; checked), a simulator monitor timestamps every step, so each tick's wall time is
measured whole; its excess over the reference's median tick is the loop's Python work (controller, force loop,
guard, the simulated sensor and the loggers' reads). Reported: median, p99 and max of that excess over the
ticks, and the share of a 1 ms period.

``--breakdown`` runs the loop once more with every calc callback and event handler of the Python systems timed
(exclusive of nested ones; the timers add ~1 µs a call) and lists the median-tick share of each.

    .venv/bin/python benchmarks/bench_tick.py [--duration 6] [--repeats 3] [--breakdown]

Writes benchmarks/results/tick.json and .md.
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus, LeafSystem
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_closed_loop import cpp_reference  # noqa: E402

from drake_afc.diagram import build_diagram  # noqa: E402
from drake_afc.nonfinite import leaf_systems  # noqa: E402
from drake_afc.scenario import load_scenario  # noqa: E402
from drake_afc.simulation import frozen_heap, prepared_simulator  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
SAMPLED = ROOT / "diagrams" / "paper_fig3_sampled_1khz.yaml"
PAPER = ROOT / "diagrams" / "paper_fig3.yaml"
TICK = 1e-3  # s


def tick_wall_times(simulator, duration: float) -> np.ndarray:
    """Wall time (s) of every integrator step of ``simulator`` over ``duration``, from a monitor's timestamps, run as
    drake_afc.simulation runs a scenario (in frozen_heap)."""
    stamps = []

    def monitor(context):
        stamps.append(time.perf_counter())
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    with threadpool_limits(limits=1, user_api="blas"), frozen_heap():
        simulator.AdvanceTo(duration)
    simulator.clear_monitor()
    return np.diff(np.asarray(stamps))


def _sampled_simulator(duration: float, overrides=()):
    scenario = load_scenario(SAMPLED, ["output.record_replay=false", f"simulation_duration={duration}", *overrides])
    diagram, handles = build_diagram(scenario)
    simulator = prepared_simulator(scenario, diagram, handles)
    simulator.Initialize()
    return diagram, simulator


def _reference_simulator(duration: float):
    scenario = load_scenario(PAPER, ["output.record_replay=false", f"simulation_duration={duration}"])
    simulator = Simulator(cpp_reference(scenario, control_period=TICK))
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.Initialize()
    return simulator


def _one_step_per_tick(simulator, duration: float) -> None:
    steps = simulator.get_integrator().get_num_steps_taken()
    ticks = round(duration / TICK)
    if abs(steps - ticks) > 2:
        raise RuntimeError(f"{steps} integrator steps for {ticks} ticks: the per-step times are not per tick")


def _per_tick_summary(loop: list, reference_tick: float) -> tuple[dict, list]:
    """(medians over the runs of the median, p99 and max Python work per tick (µs), the runs' own figures)."""
    excess = [1e6 * (r - reference_tick) for r in loop]  # µs per tick
    runs = [{"median_us": float(np.median(e)), "mean_us": float(np.mean(e)), "p99_us": float(np.percentile(e, 99)),
             "max_us": float(np.max(e)), "ticks": int(e.size)} for e in excess]
    keys = ("median_us", "mean_us", "p99_us", "max_us")
    return {key: statistics.median(run[key] for run in runs) for key in keys}, runs


def budget(duration: float, repeats: int) -> dict:
    """Per-tick wall times of the sampled loop logging at every tick, of the same loop logging once per run (what
    the loggers' reads cost: a robot logs off the control thread), and of the held C++ reference, interleaved
    ``repeats`` times.

    Why every tick: a logger's publish at t_k ends the step before the tick's update at t_k and reads the tick's
    outputs, so it computes the tick there; at the scenario's 2 ms every second step would hold two ticks' work and
    the next one none. Logging at every tick puts each tick's work in its own step (and reads twice as often)."""
    loop, quiet, reference = [], [], []
    for _ in range(repeats):
        simulator = _reference_simulator(duration)
        reference.append(tick_wall_times(simulator, duration))
        _one_step_per_tick(simulator, duration)
        for times, overrides in ((loop, (f"output.log_period={TICK}",)),
                                 (quiet, (f"output.log_period={min(duration, 10.0)}",))):
            _, simulator = _sampled_simulator(duration, overrides)
            times.append(tick_wall_times(simulator, duration))
            _one_step_per_tick(simulator, duration)
    reference_tick = statistics.median(float(np.median(r)) for r in reference)
    summary, runs = _per_tick_summary(loop, reference_tick)
    without_logs, _ = _per_tick_summary(quiet, reference_tick)
    return {"reference_tick_us": 1e6 * reference_tick, "python_per_tick": summary, "runs": runs,
            "python_per_tick_without_logging": without_logs}


def _timed(key, method, totals, stack):
    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        stack.append(0.0)
        try:
            return method(*args, **kwargs)
        finally:
            elapsed = time.perf_counter() - start
            nested = stack.pop()
            totals[key] += elapsed - nested
            if stack:
                stack[-1] += elapsed
    return wrapper


def breakdown(duration: float) -> dict:
    """µs per tick of each Python calc callback and event handler of the sampled loop (exclusive), one run."""
    diagram, _ = _sampled_simulator(duration)
    classes = {type(s) for s in leaf_systems(diagram) if type(s).__module__.startswith("drake_afc")}
    totals, stack, originals = collections.Counter(), [], []
    for cls in classes:
        for klass in cls.__mro__:
            if klass is LeafSystem or not klass.__module__.startswith("drake_afc"):
                continue
            for name, member in list(vars(klass).items()):
                if callable(member) and name.startswith(("_calc", "_tick", "_advance", "_update", "_take", "_check")):
                    originals.append((klass, name, member))
                    setattr(klass, name, _timed(f"{klass.__name__}.{name}", member, totals, stack))
    try:
        _, simulator = _sampled_simulator(duration)
        tick_wall_times(simulator, duration)
    finally:
        for klass, name, member in originals:
            setattr(klass, name, member)
    ticks = duration / TICK
    return {key: 1e6 * value / ticks for key, value in totals.most_common()}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--breakdown", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    report = {"duration_s": args.duration, "repeats": args.repeats, "tick_s": TICK,
              "machine": platform.processor() or platform.machine(), **budget(args.duration, args.repeats)}
    if args.breakdown:
        report["breakdown_us_per_tick"] = breakdown(args.duration)
    p, q = report["python_per_tick"], report["python_per_tick_without_logging"]
    lines = [f"# The 1 kHz tick's Python work ({args.duration:g} s of paper_fig3_sampled_1khz, median of "
             f"{args.repeats} runs)", "",
             "Each tick's wall time minus the median tick of Drake's C++ reference held at 1 kHz (the plant's share), "
             "`benchmarks/bench_tick.py`.", "",
             "| | median | mean | p99 | max |", "|---|---:|---:|---:|---:|",
             f"| Python work per tick (µs) | {p['median_us']:.0f} | {p['mean_us']:.0f} | {p['p99_us']:.0f} | "
             f"{p['max_us']:.0f} |",
             f"| share of the 1 ms period | {p['median_us'] / 10:.0f} % | {p['mean_us'] / 10:.0f} % | "
             f"{p['p99_us'] / 10:.0f} % | {p['max_us'] / 10:.0f} % |",
             f"| the same, logging once per run instead of every tick (µs) | {q['median_us']:.0f} | "
             f"{q['mean_us']:.0f} | {q['p99_us']:.0f} | {q['max_us']:.0f} |", "",
             "The loggers read at every tick (not every 2 ms as the scenario: a log at t_k computes the tick in the "
             "step before its update, so every second step would hold two ticks' work), so each step holds one "
             "tick's work.", "",
             f"The reference's median tick: {report['reference_tick_us']:.0f} µs (plant, RK3 step, hold)."]
    if args.breakdown:
        lines += ["", "Where it goes (one run, each callback's own time, timers included):", "",
                  "| callback | µs per tick |", "|---|---:|"]
        lines += [f"| {key} | {value:.1f} |" for key, value in report["breakdown_us_per_tick"].items() if value >= 0.5]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tick.json").write_text(json.dumps(report, indent=2) + "\n")
    (args.out / "tick.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
