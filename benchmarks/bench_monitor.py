"""Cost of the non-finite monitor (drake_afc.nonfinite.NonFiniteCheck) on a short paper_fig3 run.

    PYTHONPATH=. python benchmarks/bench_monitor.py [--duration 0.5]

Times the check's calls inside the run (per call = per step) and the whole run with and without the check, and
compares them with the cost of one derivative evaluation of the closed loop (wall / derivative evaluations).
"""

import argparse
import time

import drake_afc.nonfinite as nonfinite
import drake_afc.simulation as simulation
from drake_afc.scenario import load_scenario


def run(duration: float, with_check: bool):
    calls = [0, 0.0]
    original = nonfinite.NonFiniteCheck.__call__

    def timed(self, context):
        start = time.perf_counter()
        try:
            return original(self, context)
        finally:
            calls[0] += 1
            calls[1] += time.perf_counter() - start

    nonfinite.NonFiniteCheck.__call__ = timed if with_check else (lambda self, context: None)
    try:
        scenario = load_scenario("diagrams/paper_fig3.yaml", [f"simulation_duration={duration}",
                                                              "output.record_replay=false"])
        result = simulation.simulate(scenario)
    finally:
        nonfinite.NonFiniteCheck.__call__ = original
    stats = result.metrics["integrator"]
    return result.metrics["wall_time_s"], stats["steps"], stats["derivative_evaluations"], calls


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=0.5)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    for repeat in range(args.repeats):
        for with_check in (False, True):
            wall, steps, evaluations, (n, spent) = run(args.duration, with_check)
            line = (f"check={'on ' if with_check else 'off'} wall {wall:.2f} s, {steps} steps, {evaluations} derivative "
                    f"evaluations ({1e6 * wall / evaluations:.0f} us each)")
            if with_check:
                line += f"; check {1e6 * spent / n:.1f} us/call over {n} calls = {100 * spent / wall:.1f} % of the run"
            print(line, flush=True)


if __name__ == "__main__":
    main()
