"""What the singularity guard's joint speed barrier costs the 1 kHz tick, with and without its pre-check.

Runs diagrams/paper_fig3_sampled_1khz.yaml (``--duration`` s, one integrator step per tick as in bench_tick.py)
with the guard's torque function (singularity_guard.guarded_torque, called once a tick by the sampled loop) timed,
for three guards, interleaved ``--repeats`` times: the opt-in brake alone (the default before the barrier: it
reads M and qdot only), the barrier reading the nominal model's C qdot and g every tick, and the barrier with its
free-acceleration pre-check (the default: drake_afc.math.free_acceleration), which skips them where no joint can
reach its bound. Prints the medians over the repeats of each run's median and mean µs per tick.

    .venv/bin/python benchmarks/bench_speed_barrier.py [--duration 6] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_tick import _sampled_simulator  # noqa: E402

import drake_afc.diagram as diagram  # noqa: E402
import drake_afc.systems.sampled_loop as sampled_loop  # noqa: E402

GUARDS = {  # name: (scenario overrides, with the pre-check)
    "brake (speed_brake_gain 1000, no barrier)": (("singularity_guard.speed_barrier_rate=0",
                                                   "singularity_guard.speed_brake_gain=1000"), True),
    "barrier, the model terms every tick": ((), False),
    "barrier with the pre-check (default)": ((), True),
}


def guard_times(duration: float, overrides, pre_check: bool) -> np.ndarray:
    """Wall time (s) of each guarded_torque call over ``duration`` s of the sampled paper run."""
    times, guarded, bound = [], sampled_loop.guarded_torque, diagram.free_acceleration_bound

    def timed(*args, **kwargs):
        start = time.perf_counter()
        tau = guarded(*args, **kwargs)
        times.append(time.perf_counter() - start)
        return tau

    sampled_loop.guarded_torque = timed
    diagram.free_acceleration_bound = bound if pre_check else (lambda plant: None)
    try:
        _, simulator = _sampled_simulator(duration, overrides)
        times.clear()  # the initialisation's calls
        with threadpool_limits(limits=1, user_api="blas"):
            simulator.AdvanceTo(duration)
    finally:
        sampled_loop.guarded_torque, diagram.free_acceleration_bound = guarded, bound
    return np.asarray(times)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    runs = {name: [] for name in GUARDS}
    for _ in range(args.repeats):
        for name, (overrides, pre_check) in GUARDS.items():
            times = 1e6 * guard_times(args.duration, overrides, pre_check)
            runs[name].append((float(np.median(times)), float(np.mean(times))))
    print(f"guarded_torque per tick, paper_fig3_sampled_1khz {args.duration:g} s, median of {args.repeats} runs:")
    for name, values in runs.items():
        median = statistics.median(v[0] for v in values)
        mean = statistics.median(v[1] for v in values)
        print(f"  {name}: median {median:.1f} us, mean {mean:.1f} us")


if __name__ == "__main__":
    main()
