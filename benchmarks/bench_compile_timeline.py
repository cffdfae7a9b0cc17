"""When each kernel compiles in each process of a cold `drake-afc run`: how the compile helper and this process share
the first run's compile.

A fresh copy of the package (bench_cli.fresh_install: no bytecode, empty numba and matplotlib caches) is run once
per ``--repeats`` with drake_afc.math.compiled_law's per-kernel context (``_naming_failures``) patched in the copy to
log each kernel's start and end (wall time from the run's start) and the process that compiled it: P0 is the first
process to log (the helper, which starts before this process's imports end), P1 the other. A kernel the other process
already cached shows as a short load. Reported per run: each process's last kernel end (the compile's critical path
is the later one) and the whole timeline. ``--source`` times another checkout (e.g. an older commit's `git worktree`)
for an A/B; interleave the two on a shared machine.

    .venv/bin/python benchmarks/bench_compile_timeline.py [--scenario diagrams/paper_fig3_sampled_1khz.yaml]
        [--repeats 2] [--source DIR]

Writes benchmarks/results/compile_timeline_<scenario>.json and .md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cli import ROOT, command, environment, fresh_install, load  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"

# Appended to the copy's compiled_law.py: the same context, which also logs the kernel's compile (or load) interval.
_PATCH = '''

import os as _timeline_os
import time as _timeline_time

_untimed_naming_failures = _naming_failures


@contextlib.contextmanager
def _naming_failures(name):
    start = _timeline_time.time()
    with _untimed_naming_failures(name):
        yield
    with open(_timeline_os.environ["DRAKE_AFC_COMPILE_TIMELINE"], "a") as stream:
        stream.write(f"{_timeline_os.getpid()} {name} {start:.4f} {_timeline_time.time():.4f}\\n")
'''


def cold_timeline(scenario: str, source: Path) -> dict:
    """One cold run of ``scenario`` from a fresh copy of ``source``: its wall time and per-process kernel intervals."""
    with tempfile.TemporaryDirectory(prefix="bench_compile_timeline_") as tmp:
        tmp = Path(tmp)
        root = fresh_install(tmp, source)
        module = root / "drake_afc" / "math" / "compiled_law.py"
        module.write_text(module.read_text() + _PATCH)
        log = tmp / "timeline.txt"
        env = dict(environment(root, tmp / "caches"), DRAKE_AFC_COMPILE_TIMELINE=str(log))
        start = time.time()
        done = subprocess.run(command() + ["run", scenario, "--out", str(tmp / "out"), "--quiet"], cwd=root, env=env,
                              capture_output=True, text=True)
        wall = time.time() - start
        if done.returncode != 0:
            raise RuntimeError(f"the cold run exited with {done.returncode}:\n{done.stderr[-3000:]}")
        names, kernels = {}, []
        for line in log.read_text().splitlines():
            pid, name, begin, end = line.split()
            process = names.setdefault(pid, f"P{len(names)}")
            kernels.append({"process": process, "kernel": name, "start_s": float(begin) - start,
                            "end_s": float(end) - start})
    ends = {p: max(k["end_s"] for k in kernels if k["process"] == p) for p in sorted(set(names.values()))}
    return {"wall_s": wall, "last_end_s": ends, "kernels": kernels}


def write_report(report: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    stem = f"compile_timeline_{Path(report['scenario']).stem}"
    (out / f"{stem}.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = [f"# The cold compile's timeline, `drake-afc run {report['scenario']}`", "",
             f"`benchmarks/bench_compile_timeline.py` ({report['repeats']} cold runs of `{report['source']}`; load "
             f"average {report['load_before']} before, {report['load_after']} after): each kernel's compile (or load, "
             "when the other process cached it first) in each process, s from the run's start.", ""]
    for i, run in enumerate(report["runs"]):
        ends = ", ".join(f"{p} {t:.2f} s" for p, t in run["last_end_s"].items())
        lines += [f"## Run {i + 1}: {run['wall_s']:.1f} s in all; the last kernel ends: {ends}", "",
                  "| process | kernel | start (s) | end (s) | took (s) |", "|---|---|---:|---:|---:|"]
        lines += [f"| {k['process']} | {k['kernel']} | {k['start_s']:.2f} | {k['end_s']:.2f} | "
                  f"{k['end_s'] - k['start_s']:.2f} |" for k in run["kernels"]]
        lines.append("")
    (out / f"{stem}.md").write_text("\n".join(lines))
    print("\n".join(lines))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="diagrams/paper_fig3_sampled_1khz.yaml")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--source", type=Path, default=ROOT)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    report = {"scenario": args.scenario, "repeats": args.repeats, "source": str(args.source), "load_before": load()}
    report["runs"] = [cold_timeline(args.scenario, args.source) for _ in range(args.repeats)]
    report["load_after"] = load()
    write_report(report, args.out)


if __name__ == "__main__":
    main()
