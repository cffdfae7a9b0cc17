"""Runs a scenario: builds the diagram, simulates, computes the metrics and writes the run's outputs."""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits
from pydrake.common.yaml import yaml_dump_typed
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus

from drake_afc.diagram import DiagramHandles, build_diagram, latch_initial_sample
from drake_afc.metrics import compute_metrics
from drake_afc.nonfinite import NonFiniteCheck
from drake_afc.plant_builder import set_surface_offset, set_surface_stiffness
from drake_afc.scenario import Scenario

_log = logging.getLogger(__name__)


@dataclass
class Result:
    """The outcome of one run: ``metrics`` (JSON-ready dict, SI units) and ``timeseries`` (name -> array;
    each signal ``name`` has its sample times in ``name + "/t"``)."""

    scenario: Scenario
    metrics: dict
    timeseries: dict
    handles: DiagramHandles | None = None
    diagram: object = None
    replay_html: str | None = None
    out_dir: Path | None = None
    files: dict = field(default_factory=dict)


class _Monitor:
    """Simulator monitor, called after every step: stops the run with a failed status at the first non-finite
    state, watched input or output (``check``, a :class:`drake_afc.nonfinite.NonFiniteCheck`; Drake's integrators
    accept NaN derivatives), or once ``max_wall_time`` seconds of wall time have passed; prints simulated time
    and real-time factor about once a second (wall) on ``stream`` (None: silent)."""

    def __init__(self, system, duration: float, stream=sys.stderr, max_wall_time: float | None = None,
                 check: NonFiniteCheck | None = None):
        self._system = system
        self._duration = duration
        self._stream = stream
        self._max_wall_time = max_wall_time
        self._check = check
        self._start = time.perf_counter()
        self._last = self._start

    def __call__(self, context):
        if self._check is not None:
            failure = self._check(context)
            if failure is not None:
                # Reported as the diagram's failure (the message names the subsystem): a subsystem of a
                # Python-built diagram as the failing system crashed pydrake 1.51 here (segfault).
                return EventStatus.Failed(self._system, failure[1])
        now = time.perf_counter()
        if self._max_wall_time is not None and now - self._start > self._max_wall_time:
            return EventStatus.Failed(self._system, f"wall-time budget max_wall_time = {self._max_wall_time} s "
                                                    f"exceeded at t = {context.get_time():.4f} s of "
                                                    f"{self._duration} s")
        if self._stream is not None and now - self._last >= 1.0:
            self._last = now
            t = context.get_time()
            self._stream.write(f"\r  t = {t:6.3f} / {self._duration:.3f} s   real-time factor {t / (now - self._start):.2f}")
            self._stream.flush()
        return EventStatus.Succeeded()

    def close(self):
        if self._stream is not None:
            self._stream.write("\n")


def advance_to(simulator, t_final: float, check: NonFiniteCheck) -> None:
    """``simulator.AdvanceTo(t_final)``; when the simulator throws before the monitor saw a non-finite value (e.g.
    MultibodyPlant: "Actuation input port for model instance iiwa14 contains NaN."), the error (a RuntimeError)
    names the time and the system from the context it stopped at; any other error is re-raised unchanged."""
    try:
        simulator.AdvanceTo(t_final)
    except Exception as error:  # noqa: BLE001 -- re-raised unchanged unless a non-finite value explains it
        try:
            failure = check.explain(simulator.get_context()) if check.failure is None else None
        except Exception:  # noqa: BLE001 -- the check met the simulator's own error: report that one
            failure = None
        if failure is None:
            raise
        raise RuntimeError(f"{failure[1]} (the simulator stopped with: {' '.join(str(error).split())})") from error


def _collect_timeseries(handles: DiagramHandles, root_context) -> dict:
    series = {}
    for name, logger in handles.loggers.items():
        log = logger.FindLog(root_context)
        series[name] = log.data().T.copy()
        series[f"{name}/t"] = log.sample_times().copy()
    return series


def timed_context_edits(scenario: Scenario, handles: DiagramHandles) -> list:
    """The scenario's mid-run events as (time (s), edit(root_context)) pairs, in time order, before the end:
    the surface-stiffness step and the surface retraction and return (faults.surface_retraction)."""
    edits = []
    surface = scenario.surface
    if surface.stiffness_step_time is not None:
        edits.append((surface.stiffness_step_time, lambda context: set_surface_stiffness(
            handles.sim, context, surface, surface.stiffness_after_step)))
    retraction = scenario.faults.surface_retraction
    if retraction is not None:
        edits.append((retraction.start_time,
                      lambda context: set_surface_offset(handles.sim, context, retraction.distance)))
        edits.append((retraction.return_time(), lambda context: set_surface_offset(handles.sim, context, 0.0)))
    return sorted((e for e in edits if e[0] < scenario.simulation_duration), key=lambda e: e[0])


def simulate(scenario: Scenario, out_dir: str | Path | None = None, *, quiet: bool = True,
             record_replay: bool | None = None) -> Result:
    """Simulates ``scenario`` for ``scenario.simulation_duration`` seconds.

    With ``out_dir`` it writes metrics.json, timeseries.npz, figures/*.png, replay.html (when recording),
    scenario.yaml and diagram.svg (or diagram.dot without Graphviz) there. A run that fails inside the
    simulator (e.g. the strict Theorem-2 policy) raises; nothing half-written is left without an error.
    """
    scenario.validate()
    record = scenario.output.record_replay if record_replay is None else record_replay
    meshcat = Meshcat() if record else None
    diagram, handles = build_diagram(scenario, meshcat=meshcat)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    # Always monitored: a NaN/inf in a state stops the run naming the time and the system that produced it (a NaN
    # torque makes the plant throw; advance_to names its origin then). Not watching the actuation every step: it
    # would recompute the controller (~470 us/step, +20 % run time, benchmarks/bench_monitor.py).
    dropout = scenario.faults.sensor_dropout
    check = NonFiniteCheck(diagram, nan_allowed=[handles.sensor] if dropout is not None and dropout.mode == "nan"
                           else ())
    monitor = _Monitor(diagram, scenario.simulation_duration, None if quiet else sys.stderr,
                       scenario.max_wall_time, check)
    simulator.set_monitor(monitor)
    if meshcat is not None:
        # Record at the Meshcat level so the contact-force arrows are recorded with the bodies.
        meshcat.StartRecording(scenario.output.replay_frames_per_second, False)

    wall_start = time.perf_counter()
    # Small matrices: one BLAS thread (multithreaded BLAS only spins and contends here).
    with threadpool_limits(limits=1, user_api="blas"):
        try:
            if handles.control_hold is not None:
                latch_initial_sample(handles.control_hold, simulator.get_mutable_context())
            simulator.Initialize()
            for edit_time, edit in timed_context_edits(scenario, handles):
                advance_to(simulator, edit_time, check)
                edit(simulator.get_mutable_context())
            advance_to(simulator, scenario.simulation_duration, check)
        finally:
            monitor.close()
    wall_time = time.perf_counter() - wall_start

    root_context = simulator.get_context()
    timeseries = _collect_timeseries(handles, root_context)
    integrator = simulator.get_integrator()
    integrator_stats = {
        "scheme": scenario.simulator.integration_scheme,
        "accuracy": scenario.simulator.accuracy,
        "max_step_size_s": scenario.simulator.max_step_size,
        "steps": int(integrator.get_num_steps_taken()),
        "derivative_evaluations": int(integrator.get_num_derivative_evaluations()),
        "step_shrinkages_from_error_control": int(integrator.get_num_step_shrinkages_from_error_control()),
        "step_shrinkages_from_substep_failures": int(integrator.get_num_step_shrinkages_from_substep_failures()),
        "smallest_adapted_step_s": float(integrator.get_smallest_adapted_step_size_taken()),
        "largest_step_s": float(integrator.get_largest_step_size_taken()),
    }
    metrics = compute_metrics(scenario, handles, timeseries)
    metrics["wall_time_s"] = wall_time
    metrics["realtime_factor"] = scenario.simulation_duration / wall_time
    metrics["integrator"] = integrator_stats

    replay_html = None
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        replay_html = meshcat.StaticHtml()

    result = Result(scenario=scenario, metrics=metrics, timeseries=timeseries, handles=handles, diagram=diagram,
                    replay_html=replay_html)
    if out_dir is not None:
        write_outputs(result, Path(out_dir))
    return result


def write_outputs(result: Result, out_dir: Path) -> None:
    """Writes the run's files into ``out_dir`` (created if needed)."""
    from drake_afc.plotting import write_run_figures

    out_dir.mkdir(parents=True, exist_ok=True)
    files = {}
    files["metrics"] = out_dir / "metrics.json"
    files["metrics"].write_text(json.dumps(result.metrics, indent=2, sort_keys=True) + "\n")
    files["timeseries"] = out_dir / "timeseries.npz"
    np.savez_compressed(files["timeseries"], **result.timeseries)
    files["scenario"] = out_dir / "scenario.yaml"
    files["scenario"].write_text(yaml_dump_typed(result.scenario))
    if result.replay_html is not None:
        files["replay"] = out_dir / "replay.html"
        files["replay"].write_text(result.replay_html)
    files.update(write_diagram_drawing(result.diagram, out_dir))
    files.update(write_run_figures(result, out_dir / "figures"))
    result.out_dir = out_dir
    result.files = files


def write_diagram_drawing(diagram, out_dir: Path) -> dict:
    """diagram.svg when Graphviz's ``dot`` is installed, else diagram.dot (render it with ``dot -Tsvg``)."""
    dot_text = diagram.GetGraphvizString(max_depth=1)
    dot = shutil.which("dot")
    if dot is not None:
        svg = subprocess.run([dot, "-Tsvg"], input=dot_text.encode(), capture_output=True, check=False)
        if svg.returncode == 0:
            path = out_dir / "diagram.svg"
            path.write_bytes(svg.stdout)
            return {"diagram": path}
        _log.warning("dot failed (%s); writing diagram.dot instead", svg.stderr.decode(errors="replace")[:200])
    path = out_dir / "diagram.dot"
    path.write_text(dot_text)
    return {"diagram": path}
