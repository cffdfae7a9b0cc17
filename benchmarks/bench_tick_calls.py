"""The 1 kHz tick's callbacks called on their own: a stable figure to compare two versions of the code.

``bench_tick.py`` times the ticks inside the simulation, where the machine's load moves the figures by half between
runs. This benchmark runs diagrams/paper_fig3_sampled_1khz.yaml to a few states (approach, just after the contact,
force regulation) and there calls each Python callback of the tick on that one context, many times: the sampled
loop's tick computation (``SampledLoop._calc_tick``, into a spare cache value), its update (``_advance``, into a
spare discrete state), its ``record`` output (``_record_of``) and the force sensor's sample (``_take_sample``).
Reported: the fastest of ``--repeats`` batches of ``--calls`` calls (µs per call; the least disturbed batch, what
an A/B of two commits compares). The inputs are evaluated once (cached), and the code and data stay in the caches:
inside the simulation the same callbacks take about twice as long (bench_tick.py --breakdown).

    .venv/bin/python benchmarks/bench_tick_calls.py [--times 1.0,3.5,5.5] [--calls 100] [--repeats 25]

Writes benchmarks/results/tick_calls.json and .md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pydrake.common.value import AbstractValue

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_tick import _sampled_simulator  # noqa: E402

from drake_afc.nonfinite import leaf_systems  # noqa: E402
from drake_afc.systems.force_sensor import ForceSensor  # noqa: E402
from drake_afc.systems.sampled_loop import SampledLoop  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def fastest_batch(call, calls: int, repeats: int) -> float:
    """The least wall time per call (µs) over ``repeats`` batches of ``calls`` calls, after a warm-up batch."""
    for _ in range(calls):
        call()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        best = min(best, (time.perf_counter() - start) / calls)
    return 1e6 * best


def callback_times(times, calls: int, repeats: int) -> dict:
    """{time (s): {callback: µs per call}} at the states of one run reached at ``times``."""
    diagram, simulator = _sampled_simulator(max(times) + 0.01)
    loop = next(s for s in leaf_systems(diagram) if isinstance(s, SampledLoop))
    sensor = next(s for s in leaf_systems(diagram) if isinstance(s, ForceSensor))
    out = {}
    for t in sorted(times):
        simulator.AdvanceTo(t)
        root = simulator.get_context()
        context, sensor_context = loop.GetMyContextFromRoot(root), sensor.GetMyContextFromRoot(root)
        spare_value = AbstractValue.Make(loop.evaluate_tick(context).__deepcopy__({}))
        spare_state = context.get_discrete_state().Clone()
        spare_sample = sensor_context.get_discrete_state().Clone()
        callbacks = {"SampledLoop._calc_tick": lambda: loop._calc_tick(context, spare_value),
                     "SampledLoop._advance": lambda: loop._advance(context, spare_state),
                     "SampledLoop._record_of": lambda: loop._record_of(context),
                     "ForceSensor._take_sample": lambda: sensor._take_sample(sensor_context, spare_sample)}
        out[t] = {name: fastest_batch(call, calls, repeats) for name, call in callbacks.items()}
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--times", default="1.0,3.5,5.5", help="states of the run, s (comma-separated)")
    parser.add_argument("--calls", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=25)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    times = [float(t) for t in args.times.split(",")]
    results = callback_times(times, args.calls, args.repeats)
    names = list(next(iter(results.values())))
    lines = ["# The 1 kHz tick's callbacks called on their own (paper_fig3_sampled_1khz)", "",
             f"µs per call, the fastest of {args.repeats} batches of {args.calls} calls on the context of the run at "
             "each time (`benchmarks/bench_tick_calls.py`; the same callbacks inside the simulation: "
             "`bench_tick.py --breakdown`).", "",
             "| callback | " + " | ".join(f"t = {t:g} s" for t in results) + " |",
             "|---|" + "---:|" * len(results)]
    lines += [f"| {name} | " + " | ".join(f"{row[name]:.1f}" for row in results.values()) + " |" for name in names]
    lines.append("| sum | " + " | ".join(f"{sum(row.values()):.1f}" for row in results.values()) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tick_calls.json").write_text(json.dumps(
        {"calls": args.calls, "repeats": args.repeats, "us_per_call": {str(t): row for t, row in results.items()}},
        indent=2) + "\n")
    (args.out / "tick_calls.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
