"""Parameter sweeps: a base scenario plus a grid, a seeded random sample or a list of override cases,
run in parallel on Dask distributed (a LocalCluster of processes by default, or an existing scheduler).

A sweep file (YAML):

    base: paper_fig3.yaml            # the base scenario, relative to the sweep file
    overrides: ["output.record_replay=false"]   # applied to every case
    grid:                            # Cartesian product of field values
      force_loop.eta: [72, 360, 1800]
      surface.stiffness: [300, 1000]
    random:                          # and/or a seeded random sample
      samples: 8
      seed: 0
      fields:
        robot.payload_mass: {uniform: [0.0, 3.0]}
        surface.stiffness: {choice: [100, 300, 1000]}
    cases:                           # and/or explicit named cases
      - name: soft
        set: ["surface.stiffness=100"]
    matrix:                          # and/or the product of named groups of overrides
      controller:
        adaptive: ["controller=!AdaptiveFuzzy {}"]
        reference: ["controller=!ReferenceImpedance {force_mode: track}"]
      condition:
        nominal: []
        payload_2kg: ["robot.payload_mass=2"]
    figures: generic                 # or paper_fig4

Every case writes its own run directory under ``OUT/cases/<name>``; a failed case is recorded with its error
and the sweep goes on; re-running with the same ``--out`` skips the finished cases whose inputs are unchanged: the
resolved scenario (every default filled in) and a fingerprint of the code and models that ran it (the package's
Python sources and ``models/``), so results from other code are re-run, never reused. ``OUT/results.csv`` has
one row per case: its name, status, error, the swept fields, and the metrics.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import itertools
import json
import logging
import math
import re
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from drake_afc.scenario import ScenarioError, load_scenario

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Case:
    name: str
    overrides: tuple[str, ...]  # applied after the sweep's common overrides
    fields: tuple[tuple[str, str], ...] = ()  # (field, value) pairs that define the case, for the table


@dataclass
class Sweep:
    base: Path
    overrides: list[str]
    cases: list[Case]
    figures: str = "generic"
    source: Path | None = None


class SweepError(ValueError):
    """A malformed sweep file."""


def _format_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    return str(value)


def _case_name(pairs) -> str:
    text = "__".join(f"{key.split('.')[-1]}={value}" for key, value in pairs)
    return re.sub(r"[^A-Za-z0-9_.=+-]", "", text.replace(" ", "")) or "case"


def _random_value(spec, rng, where: str):
    if not isinstance(spec, dict) or len(spec) != 1:
        raise SweepError(f"{where} must be {{uniform: [lo, hi]}}, {{loguniform: [lo, hi]}} or {{choice: [...]}}")
    (kind, arg), = spec.items()
    if kind == "uniform":
        return float(rng.uniform(*arg))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]))))
    if kind == "choice":
        return arg[int(rng.integers(len(arg)))]
    raise SweepError(f"{where}: unknown distribution {kind!r} (uniform, loguniform, choice)")


def load_sweep(path: str | Path) -> Sweep:
    """Reads a sweep file and expands it into cases (validated: every case's scenario must load)."""
    path = Path(path)
    if not path.is_file():
        raise SweepError(f"sweep file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise SweepError(" ".join(f"{path}: not valid YAML: {error}".split())) from None
    if not isinstance(data, dict):
        raise SweepError(f"{path}: a sweep file must be a YAML mapping, got {type(data).__name__}")
    known = {"base", "overrides", "grid", "random", "cases", "matrix", "figures"}
    unknown = set(data) - known
    if unknown:
        raise SweepError(f"{path}: unknown keys {sorted(unknown)} (known: {sorted(known)})")
    if "base" not in data:
        raise SweepError(f"{path}: 'base' (the base scenario file) is required")
    base = (path.parent / data["base"]).resolve()
    common = [str(o) for o in data.get("overrides", [])]
    cases: list[Case] = []
    grid = data.get("grid") or {}
    if grid:
        keys = list(grid)
        for values in itertools.product(*(grid[k] for k in keys)):
            pairs = tuple((k, _format_value(v)) for k, v in zip(keys, values))
            cases.append(Case(_case_name(pairs), tuple(f"{k}={v}" for k, v in pairs), pairs))
    sample = data.get("random")
    if sample:
        rng = np.random.default_rng(int(sample.get("seed", 0)))
        for index in range(int(sample["samples"])):
            pairs = tuple((k, _format_value(_random_value(spec, rng, f"random.fields.{k}")))
                          for k, spec in sample["fields"].items())
            cases.append(Case(f"random_{index:03d}", tuple(f"{k}={v}" for k, v in pairs), pairs))
    for entry in data.get("cases") or []:
        if "name" not in entry:
            raise SweepError(f"{path}: every entry of 'cases' needs a name")
        overrides = tuple(str(o) for o in entry.get("set", []))
        pairs = tuple(tuple(o.split("=", 1)) for o in overrides)
        cases.append(Case(str(entry["name"]), overrides, pairs))
    matrix = data.get("matrix") or {}
    if matrix:
        groups = list(matrix)
        for group in groups:
            if not isinstance(matrix[group], dict) or not matrix[group]:
                raise SweepError(f"{path}: matrix.{group} must map option names to lists of overrides")
        for choice in itertools.product(*(list(matrix[g].items()) for g in groups)):
            overrides = tuple(str(o) for _, group_overrides in choice for o in (group_overrides or []))
            pairs = tuple((group, name) for group, (name, _) in zip(groups, choice))
            cases.append(Case("__".join(name for name, _ in choice), overrides, pairs))
    if not cases:
        raise SweepError(f"{path}: no cases (give a grid, a random sample, cases or a matrix)")
    names = [c.name for c in cases]
    if len(set(names)) != len(names):
        raise SweepError(f"{path}: duplicate case names {sorted({n for n in names if names.count(n) > 1})}")
    for case in cases:  # fail fast, before any worker starts
        try:
            load_scenario(base, common + list(case.overrides))
        except ScenarioError as error:
            raise SweepError(f"{path}: case {case.name}: {error}") from None
    return Sweep(base=base, overrides=common, cases=cases, figures=str(data.get("figures", "generic")), source=path)


def _flatten(metrics: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def run_case(base: str, overrides: list[str], case_dir: str) -> dict:
    """Runs one case in the calling process and writes its outputs; never raises (errors are returned)."""
    from drake_afc.simulation import simulate

    case_dir = Path(case_dir)
    case_dir.mkdir(parents=True, exist_ok=True)
    # An earlier run's outcome must not outlive this one: interrupted after case.json, the case would otherwise
    # count as finished with the old metrics.
    for stale in ("metrics.json", "error.txt"):
        (case_dir / stale).unlink(missing_ok=True)
    start = time.perf_counter()
    try:
        scenario = load_scenario(base, overrides)
        (case_dir / "case.json").write_text(json.dumps(_case_record(base, overrides, scenario), indent=2))
        result = simulate(scenario, case_dir, quiet=True)
        return {"status": "ok", "error": "", "metrics": result.metrics}
    except Exception as error:  # a failed case is data, not a crash of the sweep
        message = f"{type(error).__name__}: {error}"
        (case_dir / "error.txt").write_text(message + "\n\n" + traceback.format_exc())
        return {"status": "failed", "error": message, "metrics": {"wall_time_s": time.perf_counter() - start}}


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 of the drake_afc sources and the model files (name and content): what a stored result ran with."""
    from drake_afc.plant_builder import MODELS_DIR

    package = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(package.glob("*.py")) + sorted(p for p in Path(MODELS_DIR).glob("**/*") if p.is_file()):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _case_record(base: str, overrides: list[str], scenario=None) -> dict:
    """What identifies a case's inputs: the base file, the overrides, the resolved scenario with every default
    filled in (a changed default, e.g. a new controller field, is a new case) and the code fingerprint.
    ``scenario``: the one already loaded from ``base`` and ``overrides`` (else it is loaded here)."""
    from pydrake.common.yaml import yaml_dump_typed

    scenario = load_scenario(base, overrides) if scenario is None else scenario
    return {"base": base, "overrides": overrides, "scenario": yaml_dump_typed(scenario), "code": code_fingerprint()}


def _finished(case_dir: Path, base: str, overrides: list[str]):
    """The stored outcome of a case already run with the same inputs (_case_record), else None."""
    record = case_dir / "case.json"
    if not record.is_file():
        return None
    stored = json.loads(record.read_text())
    if stored != _case_record(base, overrides):
        return None
    if (case_dir / "metrics.json").is_file():
        return {"status": "ok", "error": "", "metrics": json.loads((case_dir / "metrics.json").read_text())}
    return None  # failed or interrupted cases are retried


class _ProgressBar:
    def __init__(self, total: int, stream=sys.stderr, quiet: bool = False):
        self.total, self.done, self.stream, self.quiet = total, 0, stream, quiet

    def step(self, label: str):
        self.done += 1
        if self.quiet:
            return
        width = 30
        filled = int(width * self.done / self.total)
        self.stream.write(f"\r  [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} {label[:40]:40s}")
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def run_sweep(sweep: Sweep, out_dir: str | Path, workers: int = 2, scheduler: str | None = None,
              quiet: bool = False) -> list[dict]:
    """Runs every case not finished yet on Dask; writes results.csv and the comparison figures.

    Returns one row (dict) per case, in the sweep's order.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    # Dask configures its loggers at import time at INFO; keep the sweep's own progress readable.
    logging.getLogger("distributed").setLevel(logging.WARNING)

    out_dir = Path(out_dir)
    (out_dir / "cases").mkdir(parents=True, exist_ok=True)
    base = str(sweep.base)
    outcomes: dict[str, dict] = {}
    pending = []
    for case in sweep.cases:
        overrides = sweep.overrides + list(case.overrides)
        case_dir = out_dir / "cases" / case.name
        done = _finished(case_dir, base, overrides)
        if done is not None:
            outcomes[case.name] = {**done, "skipped": True}
        else:
            pending.append((case, overrides, case_dir))
    progress = _ProgressBar(len(sweep.cases), quiet=quiet)
    for name in outcomes:
        progress.step(f"{name} (done before)")
    if pending:
        cluster = None
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        try:
            futures = {client.submit(run_case, base, overrides, str(case_dir), key=f"case-{case.name}",
                                     pure=False): case for case, overrides, case_dir in pending}
            for future in as_completed(futures):
                case = futures[future]
                try:
                    outcomes[case.name] = future.result()
                except Exception as error:  # the worker itself died
                    outcomes[case.name] = {"status": "failed", "error": f"{type(error).__name__}: {error}",
                                           "metrics": {}}
                progress.step(f"{case.name} {outcomes[case.name]['status']}")
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    rows = [result_row(case, outcomes[case.name]) for case in sweep.cases]
    write_results_csv(rows, out_dir / "results.csv")
    from drake_afc.plotting import write_sweep_figures

    write_sweep_figures(sweep, rows, out_dir)
    return rows


def result_row(case, outcome: dict) -> dict:
    """One results.csv row: case name, status, error, the swept fields, then the flattened metrics.

    A swept field's label wins over a metric of the same name (the matrix axis "controller" vs the metric
    "controller", the class name); that metric is kept as "<name>_metric"."""
    fields = dict(case.fields)
    row = {"case": case.name, "status": outcome["status"], "error": outcome["error"], **fields}
    for key, value in _flatten(outcome["metrics"]).items():
        row[f"{key}_metric" if key in fields else key] = value
    return row


def write_results_csv(rows: list[dict], path: Path) -> None:
    columns: list[str] = []
    for row in rows:
        for key in row:
            if key not in columns:
                columns.append(key)
    with path.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
