"""Sweep throughput: ``drake-afc sweep`` on a small sweep of short cases with 1 and 2 local Dask workers.

The sweep is ``--cases`` variations (surface stiffness and payload) of diagrams/paper_fig3.yaml, each
``--duration`` s long without the replay, written to a temporary sweep file. Each worker count runs the whole
command (``drake-afc sweep SWEEP --out NEW_DIR --workers N --quiet``) in a new process, timed from start to
exit: the local cluster's start, every worker's imports and kernel loading (the numba cache is warmed first, as
after any earlier run), the cases and the table and figures. Throughput is cases per hour of wall time; the
scaling efficiency of 2 workers is throughput(2) / (2 throughput(1)). ``--repeats`` runs per worker count, the
medians reported.

    .venv/bin/python benchmarks/bench_sweep.py [--cases 8] [--duration 0.5] [--repeats 1]

Writes benchmarks/results/sweep.json and sweep.md. On a 2-core machine shared with other jobs the 2-worker figure
depends on what else runs: the load average before and after each run is recorded.
"""

from __future__ import annotations

import argparse
import csv
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"


def sweep_text(cases: int, duration: float) -> str:
    stiffness = [300, 600, 1000, 2000]
    payload = [0.0, 1.0, 2.0, 3.0]
    entries = [f'  - name: case_{i:02d}\n    set: ["surface.stiffness={stiffness[i % 4]}", '
               f'"robot.payload_mass={payload[(i // 4) % 4]}"]' for i in range(cases)]
    return (f"base: {ROOT / 'diagrams' / 'paper_fig3.yaml'}\n"
            f'overrides: ["output.record_replay=false", "simulation_duration={duration}"]\n'
            "cases:\n" + "\n".join(entries) + "\n")


def command() -> list[str]:
    script = Path(sys.executable).with_name("drake-afc")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "drake_afc.cli"]


def load() -> str:
    with open("/proc/loadavg") as stream:
        return " ".join(stream.read().split()[:3])


def timed_sweep(sweep: Path, out: Path, workers: int) -> dict:
    before = load()
    cpu_before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command() + ["sweep", str(sweep), "--out", str(out), "--workers", str(workers),
                                       "--quiet"], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    cpu_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # CPU time of the command and its (reaped) workers: what the sweep cost, whatever else ran on the machine
    cpu = (cpu_after.ru_utime - cpu_before.ru_utime) + (cpu_after.ru_stime - cpu_before.ru_stime)
    if done.returncode != 0:
        raise RuntimeError(f"drake-afc sweep exited with {done.returncode}:\n{done.stderr[-3000:]}")
    with (out / "results.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    failed = [r["case"] for r in rows if r["status"] != "ok"]
    if failed:
        raise RuntimeError(f"cases failed: {failed}")
    case_walls = [float(r["wall_time_s"]) for r in rows]
    return {"workers": workers, "wall_s": wall, "cases": len(rows), "cases_per_hour": 3600.0 * len(rows) / wall,
            "cpu_s": cpu, "cores_used": cpu / wall,
            "case_simulation_median_s": statistics.median(case_walls), "load_before": before, "load_after": load()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=8)
    parser.add_argument("--duration", type=float, default=0.5, help="simulated seconds per case")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",")]
    # Warm numba's kernel cache (and the bytecode) first: every sweep below loads it, as after any earlier run.
    subprocess.run([sys.executable, "-c", "from drake_afc.math.compiled_law import compile_kernels; compile_kernels()"],
                   cwd=ROOT, check=True)
    report = {"cases": args.cases, "duration_s": args.duration, "repeats": args.repeats, "runs": []}
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        sweep = Path(tmp) / "sweep.yaml"
        sweep.write_text(sweep_text(args.cases, args.duration))
        for repeat in range(args.repeats):
            for workers in counts:
                run = timed_sweep(sweep, Path(tmp) / f"out_{workers}_{repeat}", workers)
                report["runs"].append(run)
                print(f"{workers} worker(s): {run['wall_s']:.1f} s for {run['cases']} cases, "
                      f"{run['cases_per_hour']:.0f} cases/h, {run['cpu_s']:.0f} CPU s ({run['cores_used']:.2f} cores; "
                      f"load {run['load_before']} -> {run['load_after']})", flush=True)
    report["by_workers"] = {}
    for workers in counts:
        runs = [r for r in report["runs"] if r["workers"] == workers]
        report["by_workers"][workers] = {"wall_median_s": statistics.median(r["wall_s"] for r in runs),
                                         "cases_per_hour": statistics.median(r["cases_per_hour"] for r in runs),
                                         "cores_used": statistics.median(r["cores_used"] for r in runs),
                                         "cpu_s_per_case": statistics.median(r["cpu_s"] / r["cases"] for r in runs)}
    if 1 in report["by_workers"]:
        single = report["by_workers"][1]["cases_per_hour"]
        for workers, entry in report["by_workers"].items():
            entry["efficiency"] = entry["cases_per_hour"] / (workers * single)
    write_report(report, args.out)
    return report


def write_report(report: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = [f"# `drake-afc sweep` throughput: {report['cases']} cases of {report['duration_s']} s "
             "(paper_fig3, no replay)", "",
             f"Each row: the whole command in a new process, start to exit, median of {report['repeats']} "
             "(`benchmarks/bench_sweep.py`). 2-core machine shared with other jobs: the load average is "
             "given per run.", "",
             "| local workers | wall time (s) | cases per hour | scaling efficiency | cores used (CPU time / wall) | "
             "CPU s per case |", "|---:|---:|---:|---:|---:|---:|"]
    for workers, entry in report["by_workers"].items():
        efficiency = f"{entry['efficiency']:.2f}" if "efficiency" in entry else "—"
        lines.append(f"| {workers} | {entry['wall_median_s']:.1f} | {entry['cases_per_hour']:.0f} | {efficiency} | "
                     f"{entry['cores_used']:.2f} | {entry['cpu_s_per_case']:.1f} |")
    lines += ["", "| run | workers | wall (s) | CPU (s) | median simulation per case (s, metrics.json `wall_time_s`) | "
              "load before | load after |",
              "|---:|---:|---:|---:|---:|---|---|"]
    for i, run in enumerate(report["runs"]):
        lines.append(f"| {i} | {run['workers']} | {run['wall_s']:.1f} | {run['cpu_s']:.0f} | "
                     f"{run['case_simulation_median_s']:.2f} | {run['load_before']} | {run['load_after']} |")
    lines += ["", "Scaling efficiency: throughput with N workers / (N × throughput with 1). Cores used: the CPU time "
              "of the command and its workers over its wall time; below N, the workers waited for cores that other "
              "jobs held (the efficiency then measures the machine's load, not the sweep). The wall time includes "
              "the local cluster's start and each worker's imports (numba's cache warm); a case's time beyond its "
              "simulation is building the diagram (nominal prior, rule centres) and writing its figures."]
    (out / "sweep.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
