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

Case names are folder names: letters, digits and ``_ . = + -`` (not first: ``. = + -``), at most 100 characters,
unique ignoring case; a sweep expands to at most 10 000 cases. Every case writes its own run folder
``OUT/cases/<name>`` atomically (complete.json last, see drake_afc.simulation); a failed case is recorded with
its error and the sweep goes on; re-running with the same ``--out`` skips the finished cases whose folder is
complete and intact and whose inputs are unchanged: the resolved scenario (every default filled in) and a
fingerprint of the code and models that ran it (the package's Python sources and ``models/``), so results from
other code are re-run, never reused. ``OUT/results.csv`` has one row per case: its name, status, error, the
swept fields, and the metrics.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import fnmatch
import functools
import hashlib
import itertools
import json
import logging
import math
import os
import re
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from drake_afc.scenario import StrictLoader, load_scenario, read_input_file
from drake_afc.validation import ScenarioError, is_real, shown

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


# Bounds of a sweep: the cases it expands to, and a case name (also a folder name under OUT/cases).
MAX_CASES = 10000
MAX_CASE_NAME = 100
_SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.=+-]*")


def _require(condition: bool, where: str, message: str) -> None:
    if not condition:
        raise SweepError(f"{where} {message}")


def _format_value(value) -> str:
    """``value`` as YAML for an override (``null``, ``true``, ``[1, 2]``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    return str(value)


def _name_value(value) -> str:
    """``value`` for a case name: a list's entries joined by ``_`` (``[0, 1.5, 2]`` -> ``0_1.5_2``)."""
    if isinstance(value, (list, tuple)):
        return "_".join(_name_value(v) for v in value)
    return _format_value(value)


def _case_name(pairs) -> str:
    """A safe folder name from a case's (field, value) pairs (the values as read from the sweep file); a long one
    is cut and ends in a hash of the whole."""
    text = "__".join(f"{key.split('.')[-1]}={_name_value(value)}" for key, value in pairs)
    name = re.sub(r"[^A-Za-z0-9_.=+-]", "", text.replace(" ", "")).lstrip(".") or "case"
    if len(name) > MAX_CASE_NAME:
        name = name[:MAX_CASE_NAME - 9] + "-" + hashlib.sha256(text.encode()).hexdigest()[:8]
    return name


def _check_case_name(name, where: str) -> str:
    """Case names are folder names: letters, digits and _ . = + - (not first: . = + -), at most MAX_CASE_NAME."""
    _require(isinstance(name, str) and len(name) <= MAX_CASE_NAME and _SAFE_NAME.fullmatch(name) is not None, where,
             f"must be 1 to {MAX_CASE_NAME} of A-Z a-z 0-9 _ . = + - (not starting with . = + -), got {shown(name)}")
    return name


def _check_strings(values, where: str) -> list[str]:
    _require(isinstance(values, list) and all(isinstance(v, str) for v in values), where,
             f"must be a list of key.path=value strings, got {shown(values)}")
    return values


def _random_value(spec, rng, where: str):
    _require(isinstance(spec, dict) and len(spec) == 1, where,
             f"must be {{uniform: [lo, hi]}}, {{loguniform: [lo, hi]}} or {{choice: [...]}}, got {shown(spec)}")
    (kind, arg), = spec.items()
    if kind == "choice":
        _require(isinstance(arg, list) and len(arg) > 0, f"{where}.choice",
                 f"must be a non-empty list, got {shown(arg)}")
        return arg[int(rng.integers(len(arg)))]
    _require(kind in ("uniform", "loguniform"), where, f"has an unknown distribution {shown(kind)} (uniform, "
             "loguniform, choice)")
    ok = isinstance(arg, list) and len(arg) == 2 and all(is_real(v) for v in arg) and arg[0] <= arg[1]
    positive = kind == "loguniform"
    _require(ok and (arg[0] > 0 or not positive), f"{where}.{kind}",
             f"must be [lo, hi], finite numbers with {'0 < ' if positive else ''}lo <= hi, got {shown(arg)}")
    if kind == "uniform":
        return float(rng.uniform(*arg))
    return float(math.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]))))


def _same_value_key(value):
    """A hashable key equal for values a scenario reads the same (1 and 1.0, 1e-5 and 0.00001)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return (type(value).__name__, value)
    if isinstance(value, (int, float)):
        return ("number", float(value))
    if isinstance(value, (list, tuple)):
        return ("list", tuple(_same_value_key(v) for v in value))
    if isinstance(value, dict):
        return ("mapping", tuple(sorted((str(k), _same_value_key(v)) for k, v in value.items())))
    return ("other", repr(value))


def _grid_cases(grid, where: str) -> list[Case]:
    _require(isinstance(grid, dict), where, f"must map field names to lists of values, got {shown(grid)}")
    for key, values in grid.items():
        _require(isinstance(values, list) and len(values) > 0, f"{where}.{key}",
                 f"must be a non-empty list of values, got {shown(values)}")
        seen = {}
        for value in values:
            same = _same_value_key(value)
            _require(same not in seen, f"{where}.{key}", f"lists the same value twice ({shown(seen.get(same))} and "
                     f"{shown(value)}): both would run the same case")
            seen[same] = value
    count = math.prod(len(values) for values in grid.values())
    _require(count <= MAX_CASES, where, f"expands to {count} cases, more than {MAX_CASES}")
    cases = []
    for values in itertools.product(*grid.values()):
        pairs = tuple((k, _format_value(v)) for k, v in zip(grid, values))
        cases.append(Case(_case_name(zip(grid, values)), tuple(f"{k}={v}" for k, v in pairs), pairs))
    return cases


def _random_cases(sample, where: str) -> list[Case]:
    _require(isinstance(sample, dict) and set(sample) <= {"samples", "seed", "fields"}, where,
             f"must be a mapping of samples, seed and fields, got {shown(sample)}")
    samples, seed, fields = sample.get("samples"), sample.get("seed", 0), sample.get("fields")
    _require(isinstance(samples, int) and not isinstance(samples, bool) and 1 <= samples <= MAX_CASES,
             f"{where}.samples", f"must be an integer in [1, {MAX_CASES}], got {shown(samples)}")
    _require(isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0, f"{where}.seed",
             f"must be an integer >= 0, got {shown(seed)}")
    _require(isinstance(fields, dict) and len(fields) > 0, f"{where}.fields",
             f"must map field names to distributions, got {shown(fields)}")
    rng = np.random.default_rng(seed)
    cases = []
    for index in range(samples):
        pairs = tuple((k, _format_value(_random_value(spec, rng, f"{where}.fields.{k}"))) for k, spec in fields.items())
        cases.append(Case(f"random_{index:03d}", tuple(f"{k}={v}" for k, v in pairs), pairs))
    return cases


def _listed_cases(entries, where: str) -> list[Case]:
    _require(isinstance(entries, list), where, f"must be a list of {{name, set}} mappings, got {shown(entries)}")
    cases = []
    for i, entry in enumerate(entries):
        _require(isinstance(entry, dict) and "name" in entry and set(entry) <= {"name", "set"}, f"{where}[{i}]",
                 f"must be a mapping with a name and an optional set (a list of overrides), got {shown(entry)}")
        name = _check_case_name(entry["name"], f"{where}[{i}].name")
        overrides = tuple(_check_strings(entry.get("set", []), f"{where}[{i}].set"))
        cases.append(Case(name, overrides, tuple(tuple(o.split("=", 1)) for o in overrides)))
    return cases


def _matrix_cases(matrix, where: str) -> list[Case]:
    _require(isinstance(matrix, dict), where, f"must map group names to options, got {shown(matrix)}")
    for group, options in matrix.items():
        _require(isinstance(options, dict) and len(options) > 0, f"{where}.{group}",
                 f"must map option names to lists of overrides, got {shown(options)}")
        for name, overrides in options.items():
            _check_case_name(name, f"{where}.{group} option name")
            _check_strings(overrides or [], f"{where}.{group}.{name}")
    count = math.prod(len(options) for options in matrix.values())
    _require(count <= MAX_CASES, where, f"expands to {count} cases, more than {MAX_CASES}")
    cases = []
    for choice in itertools.product(*(list(options.items()) for options in matrix.values())):
        overrides = tuple(o for _, group_overrides in choice for o in (group_overrides or []))
        pairs = tuple((group, name) for group, (name, _) in zip(matrix, choice))
        cases.append(Case(_check_case_name("__".join(name for name, _ in choice), where), overrides, pairs))
    return cases


def load_sweep(path: str | Path, overrides=(), case_patterns=()) -> Sweep:
    """Reads a sweep file and expands it into cases (validated: every case's scenario must load). Raises SweepError
    naming the key for a malformed file (the module docstring shows the structure). ``overrides`` (e.g. the CLI's
    ``--set``) join the file's common overrides, after them: every case gets them, and a case's own overrides
    still come last, so a swept field keeps its values. ``case_patterns`` (the CLI's ``--case``): shell-style
    patterns of case names (``fnmatch``, case-sensitive); given, the sweep keeps only the cases that match one (each
    pattern must match some case), e.g. one task of a study to look at again."""
    path = Path(path)
    try:
        data = yaml.load(read_input_file(path, "sweep file"), Loader=StrictLoader)
    except ScenarioError as error:
        raise SweepError(str(error)) from None
    except yaml.YAMLError as error:
        raise SweepError(" ".join(f"{path}: not valid YAML: {error}".split())) from None
    except RecursionError:
        raise SweepError(f"{path}: not valid YAML: nested too deeply") from None
    if not isinstance(data, dict):
        raise SweepError(f"{path}: a sweep file must be a YAML mapping, got {type(data).__name__}")
    known = {"base", "overrides", "grid", "random", "cases", "matrix", "figures"}
    unknown = set(data) - known
    if unknown:
        raise SweepError(f"{path}: unknown keys {shown(sorted(map(str, unknown)))} (known: {sorted(known)})")
    if "base" not in data:
        raise SweepError(f"{path}: 'base' (the base scenario file) is required")
    where = f"{path}:"
    _require(isinstance(data["base"], str) and data["base"].strip(), f"{where} base",
             f"must be the path of a scenario file, got {shown(data['base'])}")
    _require(data.get("figures", "generic") in ("generic", "paper_fig4"), f"{where} figures",
             f"must be 'generic' or 'paper_fig4', got {shown(data.get('figures'))}")
    base = (path.parent / data["base"]).resolve()
    common = _check_strings(data.get("overrides") or [], f"{where} overrides") + list(overrides)
    cases: list[Case] = []
    for key, expand in (("grid", _grid_cases), ("random", _random_cases), ("cases", _listed_cases),
                        ("matrix", _matrix_cases)):
        if data.get(key) is not None:
            cases += expand(data[key], f"{where} {key}")
    if not cases:
        raise SweepError(f"{path}: no cases (give a grid, a random sample, cases or a matrix)")
    if len(cases) > MAX_CASES:
        raise SweepError(f"{path}: {len(cases)} cases, more than {MAX_CASES}")
    if case_patterns:
        cases = _selected_cases(cases, list(case_patterns), path)
    # Folder names must differ on a case-insensitive file system too.
    folded = collections.Counter(c.name.casefold() for c in cases)
    if len(folded) != len(cases):
        raise SweepError(f"{path}: duplicate case names (ignoring case) "
                         f"{shown(sorted({c.name for c in cases if folded[c.name.casefold()] > 1}))}")
    for case in cases:  # fail fast, before any worker starts
        try:
            load_scenario(base, common + list(case.overrides))
        except ScenarioError as error:
            raise SweepError(f"{path}: case {case.name}: {error}") from None
    return Sweep(base=base, overrides=common, cases=cases, figures=str(data.get("figures", "generic")), source=path)


def _selected_cases(cases: list[Case], patterns: list[str], path) -> list[Case]:
    """The cases whose name matches one of ``patterns`` (fnmatch, case-sensitive), in the sweep's order; SweepError
    for a pattern that matches none."""
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(case.name, pattern) for case in cases):
            raise SweepError(f"{path}: --case {shown(pattern)} matches none of its {len(cases)} cases (e.g. "
                             f"{', '.join(case.name for case in cases[:3])})")
    return [case for case in cases if any(fnmatch.fnmatchcase(case.name, pattern) for pattern in patterns)]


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
    """Runs one case in the calling process and writes its run folder ``case_dir`` (``OUT/cases/<name>`` of the
    sweep folder OUT, whose lock the sweep holds) atomically (drake_afc.run_folder.run_folder): the
    outputs, or for a failed case case.json (when it loaded) and error.txt, its complete.json saying "failed".
    Never raises for a failed case: its error is returned."""
    from drake_afc.run_folder import OutputError, run_folder, write_marker
    from drake_afc.simulation import simulate, write_outputs

    start = time.perf_counter()
    try:
        with run_folder(case_dir, within=Path(case_dir).parents[1]) as partial:  # OUT/cases/<name> in OUT
            try:
                scenario = load_scenario(base, overrides)
                (partial / "case.json").write_text(json.dumps(_case_record(base, overrides, scenario), indent=2))
                result = simulate(scenario, quiet=True)
                write_outputs(result, partial)
                return {"status": "ok", "error": "", "metrics": result.metrics}
            except Exception as error:  # a failed case is data, not a crash of the sweep
                message = f"{type(error).__name__}: {error}"
                (partial / "error.txt").write_text(message + "\n\n" + traceback.format_exc())
                write_marker(partial, "failed")
    except OutputError as error:  # the case folder is locked by another run or is not an earlier case's
        message = f"OutputError: {error}"
    return {"status": "failed", "error": message, "metrics": {"wall_time_s": time.perf_counter() - start}}


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 of the drake_afc sources and the model files (name and content): what a stored result ran with."""
    from drake_afc.plant_builder import MODELS_DIR

    package = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    sources = [(p.relative_to(package).as_posix(), p) for p in sorted(package.glob("**/*.py"))]
    models = [(p.name, p) for p in sorted(p for p in Path(MODELS_DIR).glob("**/*") if p.is_file())]
    for name, path in sources + models:
        digest.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _case_record(base: str, overrides: list[str], scenario=None) -> dict:
    """What identifies a case's inputs: the base file, the overrides, the resolved scenario with every default
    filled in (a changed default, e.g. a new controller field, is a new case) and the code fingerprint.
    ``scenario``: the one already loaded from ``base`` and ``overrides`` (else it is loaded here)."""
    from pydrake.common.yaml import yaml_dump_typed

    scenario = load_scenario(base, overrides) if scenario is None else scenario
    return {"base": base, "overrides": overrides, "scenario": yaml_dump_typed(scenario), "code": code_fingerprint()}


def _finished(case_dir: Path, base: str, overrides: list[str]):
    """The stored outcome of a case run before with the same inputs (_case_record) whose folder is complete and
    intact (run_folder.verified_marker), else None: failed and interrupted cases are run again, damaged ones
    refused (run_folder.refusal: a changed file may be someone's)."""
    from drake_afc.run_folder import verified_marker

    marker = verified_marker(case_dir)
    if marker is None or marker["kind"] != "run" or marker["status"] != "ok":
        return None
    try:
        stored = json.loads((case_dir / "case.json").read_text())
        metrics = json.loads((case_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    if stored != _case_record(base, overrides):
        return None
    return {"status": "ok", "error": "", "metrics": metrics}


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


MAX_WORKERS = 64
# Seconds a Dask scheduler (--scheduler) has to answer before the sweep gives up on it.
SCHEDULER_TIMEOUT = 10.0


def _check_cluster(workers: int, scheduler: str | None) -> None:
    """Raises SweepError for a number of local workers outside [1, MAX_WORKERS] or a malformed scheduler address
    (a known Dask scheme, a host and a port in [1, 65535])."""
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port
    from distributed.comm.registry import get_backend

    _require(isinstance(workers, int) and not isinstance(workers, bool) and 1 <= workers <= MAX_WORKERS, "--workers",
             f"must be an integer in [1, {MAX_WORKERS}], got {shown(workers)}")
    if scheduler is not None:
        try:
            scheme, location = parse_address(scheduler, strict=True)
            get_backend(scheme)
            host, port = parse_host_port(location)
            ok = bool(host) and 1 <= int(port) <= 65535
        except (TypeError, ValueError):
            ok = False
        _require(ok, "--scheduler", f"must be a Dask scheduler address like tcp://host:8786, got {shown(scheduler)}")


def _check_scheduler_answers(scheduler: str) -> None:
    """Raises SweepError unless a Dask scheduler at ``scheduler`` answers an identity request within
    SCHEDULER_TIMEOUT seconds (distributed's own connect timeout does not cover a listener that accepts and then
    never speaks)."""
    import asyncio

    from distributed.comm import connect

    timeout = SCHEDULER_TIMEOUT

    async def identity():
        comm = await connect(scheduler, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(identity(), timeout))
    except Exception as error:  # noqa: BLE001 -- whatever the listener did, it is not a scheduler to use
        raise SweepError(f"--scheduler {scheduler}: no Dask scheduler answered within {timeout:g} s "
                         f"({' '.join(str(error).split()) or type(error).__name__})") from None
    _require(isinstance(reply, dict) and reply.get("type") == "Scheduler", f"--scheduler {scheduler}",
             f"answered, but not as a Dask scheduler (got {shown(reply)})")


def run_sweep(sweep: Sweep, out_dir: str | Path, workers: int = 2, scheduler: str | None = None,
              quiet: bool = False) -> list[dict]:
    """Runs every case not finished yet on Dask; writes results.csv and the comparison figures.

    ``out_dir`` is checked and locked first (run_folder.claimed_folder: a sweep folder holds results.csv, cases/,
    figures/ and its complete.json only), and the scheduler (``scheduler``, else a local cluster of ``workers``)
    reached. Each case writes its folder OUT/cases/<name> atomically (run_case). On KeyboardInterrupt the pending
    cases are cancelled and the workers stopped before it propagates. The table, the figures and last the sweep's
    complete.json (run_folder.write_marker: results.csv and figures/, not the cases) are written with SIGINT and
    SIGTERM deferred. Returns one row (dict) per case, in the sweep's order.
    """
    from drake_afc.run_folder import claimed_folder, made_folders, signals_deferred, write_marker

    _check_cluster(workers, scheduler)
    with claimed_folder(out_dir, "sweep", [p for p in (sweep.source, sweep.base) if p is not None]) as out:
        if scheduler is not None:
            _check_scheduler_answers(scheduler)
        with made_folders(out / "cases"):
            outcomes = _run_cases(sweep, out, workers, scheduler, quiet)
            rows = [result_row(case, outcomes[case.name]) for case in sweep.cases]
            from drake_afc.plotting import write_sweep_figures

            with signals_deferred():
                write_results_csv(rows, out / "results.csv")
                write_sweep_figures(sweep, rows, out)
                write_marker(out, "ok" if all(row["status"] == "ok" for row in rows) else "failed", "sweep")
    return rows


def _forkserver_ignoring_sigint():
    """Starts multiprocessing's fork server (if it is not running) with SIGINT ignored, the local workers' parent:
    they inherit that (Python installs its KeyboardInterrupt handler only where SIGINT is not ignored). Ctrl-C
    reaches the terminal's whole process group, and the sweep process stops the workers itself (else each prints
    its KeyboardInterrupt traceback). Only the fork server's start (milliseconds) ignores SIGINT here, not the
    cluster's (seconds), so a Ctrl-C then still stops the sweep."""
    import multiprocessing.forkserver

    if threading.current_thread() is not threading.main_thread():
        multiprocessing.forkserver.ensure_running()
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _client(workers: int, scheduler: str | None):
    """Yields a Dask Client of the scheduler at ``scheduler``, else of a LocalCluster of ``workers`` processes forked
    from a fork server that ignores SIGINT, and closes both at the end. SIGINT and SIGTERM received while the
    cluster starts take effect once it has started (an interrupt inside distributed's start prints its
    tracebacks); the cluster is then closed as after any interrupt."""
    import dask
    from dask.distributed import Client, LocalCluster

    from drake_afc.run_folder import signals_deferred

    # Interrupted, the shut-down logs tracebacks of nothing wrong on stderr: the cancelled futures and the workers
    # stopped mid-case (distributed's CancelledError), and distributed's sync() whose wait the KeyboardInterrupt
    # cut short (its cancel callback's NameError, logged by tornado). Muted from the interrupt until the cluster
    # is closed, then restored.
    muted = {name: logging.getLogger(name).level for name in ("distributed", "tornado.application")}
    cluster = client = None
    try:
        if scheduler is None:
            _forkserver_ignoring_sigint()
            with signals_deferred(), dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
                # ":0": the scheduler's HTTP server on a free port (with None it still tries 8787 and warns on
                # stderr when another cluster holds it). The workers log only what is CRITICAL: a case's error
                # comes back as its outcome, and an interrupted transfer ("failed during get data", a worker
                # sending a result as the cluster closes) is no error of the sweep.
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=logging.CRITICAL)
        client = Client(cluster if cluster is not None else scheduler, timeout=SCHEDULER_TIMEOUT)
        yield client
    except BaseException:
        for name in muted:
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        for name, level in muted.items():
            logging.getLogger(name).setLevel(level)


def _run_cases(sweep: Sweep, out: Path, workers: int, scheduler: str | None, quiet: bool) -> dict[str, dict]:
    """The outcome of every case by name: the finished ones read back, the others run on Dask."""
    from dask.distributed import as_completed

    # Dask configures its loggers at import time at INFO; keep the sweep's own progress readable.
    logging.getLogger("distributed").setLevel(logging.WARNING)
    base = str(sweep.base)
    outcomes: dict[str, dict] = {}
    pending = []
    for case in sweep.cases:
        overrides = sweep.overrides + list(case.overrides)
        case_dir = out / "cases" / case.name
        done = _finished(case_dir, base, overrides)
        if done is not None:
            outcomes[case.name] = {**done, "skipped": True}
        else:
            pending.append((case, overrides, case_dir))
    progress = _ProgressBar(len(sweep.cases), quiet=quiet)
    for name in outcomes:
        progress.step(f"{name} (done before)")
    if not pending:
        return outcomes
    with _client(workers, scheduler) as client:
        futures = {}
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
        except BaseException:
            # Interrupted: a case a worker had begun leaves only a hidden partial folder (removed by the next run).
            client.cancel(list(futures))
            raise
    return outcomes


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
    """Writes the table to ``path`` atomically (a hidden partial file renamed over it)."""
    columns: list[str] = []
    for row in rows:
        for key in row:
            if key not in columns:
                columns.append(key)
    partial = path.with_name(f".{path.name}.partial")
    with partial.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    os.replace(partial, path)
