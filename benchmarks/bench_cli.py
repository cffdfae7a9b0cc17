"""The whole process: wall time of ``drake-afc run diagrams/paper_fig3.yaml`` end to end, first run after a fresh
install (cold) and again (warm).

Cold: a fresh copy of the package (``drake_afc/`` without ``__pycache__``: no bytecode, no numba cache),
``models/`` and ``diagrams/`` in a new temporary directory, run with an empty ``NUMBA_CACHE_DIR`` and an empty
``MPLCONFIGDIR`` (matplotlib's font cache), as a fresh clone and install on a new machine has them. Warm: the
same copy and caches again, as every later run. The installed dependencies (pydrake, numpy, ...) keep the
bytecode pip wrote at install time. The operating system's page cache is not dropped (that would slow the
other jobs on a shared machine), so the cold figure leaves out reading pydrake's shared libraries from disk.

Each run is the ``drake-afc`` console script next to this Python (``python -m drake_afc.cli`` without it), in a
new process, timed from start to exit; the medians of ``--repeats`` runs each are reported. One more cold and
warm run, instrumented in-process, splits the time into imports, kernel compilation
(drake_afc.math.compiled_law.compile_kernels and ensure_compiled_for_ticks), the simulation (metrics.json's
``wall_time_s``) and the rest (building the diagram, the nominal prior, writing the figures, replay and diagram).

    .venv/bin/python benchmarks/bench_cli.py [--repeats 3] [--scenario diagrams/paper_fig3.yaml]

Writes benchmarks/results/cli.json and cli.md (another ``--scenario``: cli_<its name>.json and .md). Times on a shared 2-core machine vary 2x between hours: compare
the cold-minus-warm difference and ratios within one run, not absolute times across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"

# In-process phases of one run (the instrumented run): the same cli.main the console script calls.
_PHASES = r"""
import json, sys, time
t0 = time.perf_counter()
import drake_afc.cli as cli
import drake_afc.simulation
t_import = time.perf_counter() - t0
from drake_afc.math import compiled_law
spent = {"kernels_s": 0.0}
def _timed(function):
    def timed(*args, **kwargs):
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            spent["kernels_s"] += time.perf_counter() - start
    return timed
compiled_law.compile_kernels = _timed(compiled_law.compile_kernels)
# the sampled law's kernels, where they are not compiled inside compile_kernels
compiled_law.ensure_compiled_for_ticks = _timed(compiled_law.ensure_compiled_for_ticks)
status = cli.main(sys.argv[2:])
spent.update(imports_s=t_import, main_s=time.perf_counter() - t0 - t_import, status=status)
with open(sys.argv[1], "w") as stream:
    json.dump(spent, stream)
"""


def fresh_install(where: Path, source: Path = ROOT) -> Path:
    """A copy of ``source``'s package, models and diagrams under ``where`` without any cache; returns its root."""
    root = where / "drake_afc_copy"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("drake_afc", "models", "diagrams"):
        shutil.copytree(source / name, root / name, ignore=ignore)
    return root


def environment(root: Path, caches: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root), NUMBA_CACHE_DIR=str(caches / "numba"),
               MPLCONFIGDIR=str(caches / "matplotlib"), DRAKE_AFC_MODELS=str(root / "models"))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env.pop("PYTHONPYCACHEPREFIX", None)
    return env


def command() -> list[str]:
    script = Path(sys.executable).with_name("drake-afc")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "drake_afc.cli"]


def timed_run(root: Path, caches: Path, scenario: str, out: Path, instrumented: Path | None = None) -> dict:
    """Runs ``drake-afc run SCENARIO --out OUT --quiet`` in ``root``; returns wall time and the run's metrics."""
    argv = ["run", scenario, "--out", str(out), "--quiet"]
    cmd = [sys.executable, "-c", _PHASES, str(instrumented)] + argv if instrumented else command() + argv
    start = time.perf_counter()
    done = subprocess.run(cmd, cwd=root, env=environment(root, caches), capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])}... exited with {done.returncode}:\n{done.stderr[-3000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    entry = {"wall_s": wall, "simulation_s": metrics["wall_time_s"], "steps": metrics["integrator"]["steps"]}
    if instrumented:
        entry.update(json.loads(instrumented.read_text()))
    return entry


def load() -> str:
    with open("/proc/loadavg") as stream:
        return " ".join(stream.read().split()[:3])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="diagrams/paper_fig3.yaml")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--source", type=Path, default=ROOT,
                        help="the checkout whose drake_afc/, models/, diagrams/ are timed (e.g. an older commit's "
                             "`git archive` in a temporary directory); default this one")
    args = parser.parse_args(argv)
    report = {"scenario": args.scenario, "repeats": args.repeats, "command": command()[-1], "source": str(args.source),
              "load_before": load(), "cold": [], "warm": []}
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        tmp = Path(tmp)
        for i in range(args.repeats + 1):  # the last pair is the instrumented one
            where = tmp / f"install_{i}"
            root, caches = fresh_install(where, args.source), where / "caches"
            probe = where / "phases_cold.json" if i == args.repeats else None
            cold = timed_run(root, caches, args.scenario, where / "out_cold", probe)
            probe = where / "phases_warm.json" if i == args.repeats else None
            warm = timed_run(root, caches, args.scenario, where / "out_warm", probe)
            if i == args.repeats:
                report["phases"] = {"cold": cold, "warm": warm}
            else:
                report["cold"].append(cold)
                report["warm"].append(warm)
            print(f"run {i}: cold {cold['wall_s']:.1f} s, warm {warm['wall_s']:.1f} s"
                  + (" (instrumented)" if i == args.repeats else ""), flush=True)
            shutil.rmtree(where, ignore_errors=True)
    report["load_after"] = load()
    for key in ("cold", "warm"):
        report[f"{key}_median_s"] = statistics.median(r["wall_s"] for r in report[key])
        report[f"{key}_simulation_median_s"] = statistics.median(r["simulation_s"] for r in report[key])
    # each cold run is followed by its warm run: their difference sees the same load, the medians may not
    report["pair_differences_s"] = [c["wall_s"] - w["wall_s"] for c, w in zip(report["cold"], report["warm"])]
    report["difference_s"] = statistics.median(report["pair_differences_s"])
    write_report(report, args.out)
    print(f"cold {report['cold_median_s']:.1f} s, warm {report['warm_median_s']:.1f} s "
          f"(first run +{report['difference_s']:.1f} s, median of the pairs)")
    return report


def _each(runs) -> str:
    return ", ".join(f"{r['wall_s']:.1f}" for r in runs)


def write_report(report: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    scenario = Path(report["scenario"])
    stem = "cli" if scenario.name == "paper_fig3.yaml" else f"cli_{scenario.stem}"
    (out / f"{stem}.json").write_text(json.dumps(report, indent=2) + "\n")
    cold, warm = report["cold"], report["warm"]
    lines = [f"# `drake-afc run {report['scenario']}` end to end", "",
             f"Medians of {report['repeats']} runs each, each a new process timed from start to exit "
             f"(`benchmarks/bench_cli.py`); load average {report['load_before']} before, "
             f"{report['load_after']} after (2 cores, shared: compare within this table).", "",
             "| run | wall time (s) | of which the simulation (s) | each run (s) |", "|---|---:|---:|---|",
             f"| first after a fresh install (cold) | {report['cold_median_s']:.1f} | "
             f"{report['cold_simulation_median_s']:.1f} | {_each(cold)} |",
             f"| again (warm) | {report['warm_median_s']:.1f} | {report['warm_simulation_median_s']:.1f} | "
             f"{_each(warm)} |", "",
             f"The first run takes {report['difference_s']:.1f} s longer than the second (median of the differences "
             f"within each cold-then-warm pair: {', '.join(f'{d:.1f}' for d in report['pair_differences_s'])} s; "
             "target: at most 10 s)."]
    phases = report.get("phases")
    if phases:
        lines += ["", "One more cold and warm run, instrumented in the process (s):", "",
                  "| phase | cold | warm |", "|---|---:|---:|"]
        rows = [("imports (drake_afc.cli, drake_afc.simulation: pydrake, numpy, numba)", "imports_s"),
                ("compile or load the numba kernels", "kernels_s"), ("the simulation (AdvanceTo)", "simulation_s")]
        for label, key in rows:
            lines.append(f"| {label} | {phases['cold'][key]:.1f} | {phases['warm'][key]:.1f} |")
        for key in ("cold", "warm"):
            p = phases[key]
            p["rest_s"] = p["main_s"] - p["kernels_s"] - p["simulation_s"]
            p["startup_s"] = p["wall_s"] - p["imports_s"] - p["main_s"]
        lines.append(f"| the rest of the run (diagram, nominal prior, figures, replay) | "
                     f"{phases['cold']['rest_s']:.1f} | {phases['warm']['rest_s']:.1f} |")
        lines.append(f"| interpreter start and exit | {phases['cold']['startup_s']:.1f} | "
                     f"{phases['warm']['startup_s']:.1f} |")
        lines.append(f"| total | {phases['cold']['wall_s']:.1f} | {phases['warm']['wall_s']:.1f} |")
    lines += ["", "Cold: a fresh copy of `drake_afc/` (no `__pycache__`), `models/` and `diagrams/`, an empty "
              "`NUMBA_CACHE_DIR` and `MPLCONFIGDIR`; the dependencies keep the bytecode pip wrote at install "
              "time and the OS page cache is not dropped."]
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
