"""Each controller kernel's cold numba compile, one after another in one process: where the first run's time goes.

The first run after a fresh install compiles the kernels of drake_afc.math.compiled_law once (numba's on-disk cache
keeps them after). ``compile_kernels`` splits them between this process and a helper (numba's compiler holds a
process-wide lock); this benchmark compiles them sequentially instead, in compile_kernels' order, each into an
empty cache directory (``NUMBA_CACHE_DIR``, set before numba is imported), so that each figure is that kernel's own
compile, with the callees it is the first to need. Run ``--repeats`` times, each in a new process.

    .venv/bin/python benchmarks/bench_compile.py [--repeats 3]

Writes benchmarks/results/compile.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]

# Run in a child process with NUMBA_CACHE_DIR pointing at an empty directory: prints {kernel: seconds} as JSON.
_CHILD = """
import json, time
from drake_afc.math import compiled_law as k
times = {}
start = time.perf_counter()
k._compile_law_step_callees()
times["law_step's last callees"] = time.perf_counter() - start
for name in k._KERNEL_CALLS + k._ADAPTER_KERNEL_CALLS + k._TICK_KERNEL_CALLS:
    start = time.perf_counter()
    k._compile_named((name,))
    times[name] = time.perf_counter() - start
print(json.dumps(times))
"""


def cold_compile_times() -> dict:
    """{kernel: s} of one sequential cold compile in a new process."""
    with tempfile.TemporaryDirectory(prefix="numba_cache_") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        done = subprocess.run([sys.executable, "-c", _CHILD], cwd=ROOT, env=env, capture_output=True, text=True,
                              check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    runs = [cold_compile_times() for _ in range(args.repeats)]
    names = list(runs[0])
    medians = {name: statistics.median(run[name] for run in runs) for name in names}
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    lines = ["# The controller kernels' cold compile, one after another", "",
             f"`benchmarks/bench_compile.py`, median of {args.repeats} runs, each a new process with an empty numba "
             f"cache (load average {load[0]:.2f} after the runs; in compile_kernels' order, each with the callees "
             "it is the first to need).", "", "| kernel | s |", "|---|---:|"]
    lines += [f"| {name} | {medians[name]:.2f} |" for name in names]
    lines.append(f"| total | {sum(medians.values()):.2f} |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "compile.json").write_text(json.dumps({"runs": runs, "median_s": medians}, indent=2) + "\n")
    (args.out / "compile.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
