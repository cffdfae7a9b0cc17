"""Replays a saved run in Meshcat without simulating again: ``drake-afc replay DIR [--html FILE]``.

A run folder written by :func:`drake_afc.simulation.simulate` holds ``scenario.yaml`` (the scene: arm, tool
and surface) and ``timeseries.npz`` (the logged arm state, contact wrench and tool pose). The replay poses a
plant built from the scenario at the logged joint positions, one Meshcat animation frame per 1/fps s of
simulated time (so it plays at real-time speed), draws the measured contact force as an arrow at the tool
point, and loops.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (Cylinder, Meshcat, MeshcatAnimation, MeshcatCone, MeshcatVisualizer,
                              MeshcatVisualizerParams, Rgba, Role)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from drake_afc.diagram import nominal_plan_for, surface_top_face
from drake_afc.plant_builder import add_simulation_plant, build_nominal_plant
from drake_afc.scenario import Scenario, ScenarioError, load_scenario

FORCE_ARROW_PATH = "contact_force"
_ARROW_RGBA = Rgba(0.9, 0.2, 0.1, 1.0)
_SHAFT_RADIUS = 0.004  # m
_HEAD_LENGTH = 0.02  # m
_MIN_DRAWN_FORCE = 1e-3  # N: below this the arrow is hidden


class ReplayError(ValueError):
    """A run folder that cannot be replayed (missing, or without the files a replay needs)."""


@dataclass
class SavedRun:
    """A run folder's scenario and logged signals (``timeseries[name]``, sample times in ``name + "/t"``)."""

    directory: Path
    scenario: Scenario
    timeseries: dict

    @property
    def duration(self) -> float:
        """The logged simulated time span (s)."""
        return float(self.timeseries["state/t"][-1])


_REQUIRED_SIGNALS = ("state", "contact_wrench", "task_pose")


def load_run(directory) -> SavedRun:
    """Reads ``directory``/scenario.yaml and timeseries.npz. Raises ReplayError naming what is missing."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ReplayError(f"run folder {directory} does not exist (write one with: drake-afc run SCENARIO --out "
                          f"{directory})")
    for name in ("scenario.yaml", "timeseries.npz"):
        if not (directory / name).is_file():
            raise ReplayError(f"run folder {directory} has no {name}: not a drake-afc run folder")
    try:
        scenario = load_scenario(directory / "scenario.yaml")
    except ScenarioError as error:
        raise ReplayError(f"{directory / 'scenario.yaml'}: {error}") from None
    with np.load(directory / "timeseries.npz") as data:
        timeseries = {key: data[key] for key in data.files}
    for name in _REQUIRED_SIGNALS:
        if name not in timeseries or f"{name}/t" not in timeseries or len(timeseries[f"{name}/t"]) == 0:
            raise ReplayError(f"{directory / 'timeseries.npz'} has no logged signal {name!r}")
    return SavedRun(directory=directory, scenario=scenario, timeseries=timeseries)


def sample_signal(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The logged ``values`` (rows at ``times``) linearly interpolated at the times ``t`` (held at the ends)."""
    return np.stack([np.interp(t, times, values[:, column]) for column in range(values.shape[1])], axis=1)


def arrow_pose(origin: np.ndarray, force: np.ndarray) -> RigidTransform:
    """The pose whose +z axis points along ``force`` with its origin at ``origin`` (world)."""
    return RigidTransform(RotationMatrix.MakeFromOneVector(force, 2), origin)


@dataclass
class ReplayFrames:
    """What each animation frame shows: times (s), joint positions q (rad, 7 per frame), and the contact-force
    arrow: ``force`` (N, world) on the tool at ``tool_point`` (m, world), drawn where ``arrow_visible``."""

    times: np.ndarray
    positions: np.ndarray
    force: np.ndarray
    tool_point: np.ndarray
    arrow_visible: np.ndarray


def replay_frames(run: SavedRun, frames_per_second: float) -> ReplayFrames:
    """Samples ``run``'s logs at ``frames_per_second`` from t = 0 to the end of the log (linear interpolation)."""
    if not (np.isfinite(frames_per_second) and frames_per_second > 0):
        raise ReplayError(f"frames per second must be > 0, got {frames_per_second}")
    ts = run.timeseries
    times = np.arange(0.0, run.duration + 0.5 / frames_per_second, 1.0 / frames_per_second)
    force = sample_signal(ts["contact_wrench/t"], ts["contact_wrench"][:, :3], times)
    return ReplayFrames(times=times, positions=sample_signal(ts["state/t"], ts["state"][:, :7], times),
                        force=force, tool_point=sample_signal(ts["task_pose/t"], ts["task_pose"][:, :3], times),
                        arrow_visible=np.linalg.norm(force, axis=1) > _MIN_DRAWN_FORCE)


def record_run(run: SavedRun, meshcat: Meshcat, *, frames_per_second: float | None = None,
               newtons_per_meter: float = 50.0, loop: bool = True) -> int:
    """Records ``run`` as a Meshcat animation (and publishes it). Returns the number of frames.

    The arrow is the measured contact wrench's force on the tool (N), drawn from the tool point, one metre
    per ``newtons_per_meter`` N (as the live ContactVisualizer of a run).
    """
    scenario = run.scenario
    fps = frames_per_second or scenario.output.replay_frames_per_second
    frames = replay_frames(run, fps)
    q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
    nominal = build_nominal_plant(scenario.robot.model, tool_length=scenario.robot.tool_length)
    plan = nominal_plan_for(scenario, nominal, q0)  # where the run placed the surface
    builder = DiagramBuilder()
    sim = add_simulation_plant(builder, scenario.plant, scenario.robot, scenario.surface,
                               surface_top_face(scenario, plan))
    MeshcatVisualizer.AddToBuilder(builder, sim.scene_graph, meshcat,
                                   MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = sim.plant.GetMyMutableContextFromRoot(context)

    meshcat.Delete(FORCE_ARROW_PATH)
    meshcat.SetObject(f"{FORCE_ARROW_PATH}/shaft", Cylinder(_SHAFT_RADIUS, 1.0), _ARROW_RGBA)
    meshcat.SetTransform(f"{FORCE_ARROW_PATH}/shaft", RigidTransform([0.0, 0.0, 0.5]))
    meshcat.SetObject(f"{FORCE_ARROW_PATH}_head", MeshcatCone(_HEAD_LENGTH, 2 * _SHAFT_RADIUS, 2 * _SHAFT_RADIUS),
                      _ARROW_RGBA)
    meshcat.StartRecording(fps, False)
    for t, q, force, point, visible in zip(frames.times, frames.positions, frames.force, frames.tool_point,
                                           frames.arrow_visible):
        context.SetTime(float(t))
        sim.plant.SetPositions(plant_context, sim.arm, q)
        diagram.ForcedPublish(context)
        for path in (FORCE_ARROW_PATH, f"{FORCE_ARROW_PATH}_head"):
            meshcat.SetProperty(path, "visible", bool(visible), float(t))
        if visible:
            length = float(np.linalg.norm(force)) / newtons_per_meter
            X_WA = arrow_pose(point, force)
            meshcat.SetTransform(FORCE_ARROW_PATH, X_WA, float(t))
            meshcat.SetProperty(FORCE_ARROW_PATH, "scale", [1.0, 1.0, length], float(t))
            # The cone's apex is its frame origin and it opens along +z: flip it so the apex is the arrow tip.
            X_AH = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, length + _HEAD_LENGTH])
            meshcat.SetTransform(f"{FORCE_ARROW_PATH}_head", X_WA @ X_AH, float(t))
    meshcat.StopRecording()
    animation = meshcat.get_mutable_recording()
    animation.set_autoplay(True)
    if loop:
        animation.set_loop_mode(MeshcatAnimation.LoopMode.kLoopRepeat)
        animation.set_repetitions(1_000_000)
    meshcat.PublishRecording()
    return len(frames.times)


def write_replay_html(run_dir, html_path, **options) -> Path:
    """Writes a self-contained HTML replay of the run in ``run_dir`` (opens offline in a browser)."""
    run = load_run(run_dir)
    html_path = Path(html_path)
    if not html_path.parent.is_dir():
        raise ReplayError(f"cannot write {html_path}: folder {html_path.parent} does not exist")
    meshcat = Meshcat()
    record_run(run, meshcat, **options)
    html_path.write_text(meshcat.StaticHtml())
    return html_path


def serve_replay(run_dir, *, duration: float | None = None, stream=None, **options) -> None:
    """Serves the run in ``run_dir`` in a local Meshcat (looping) until interrupted, or for ``duration`` s."""
    run = load_run(run_dir)
    meshcat = Meshcat()
    frames = record_run(run, meshcat, **options)
    if stream is not None:
        print(f"drake-afc: replaying {run.directory} ({run.duration:.2f} s, {frames} frames, looping) at "
              f"{meshcat.web_url()} -- Ctrl-C to stop", file=stream, flush=True)
    start = time.monotonic()
    try:
        while duration is None or time.monotonic() - start < duration:
            time.sleep(0.1 if duration is None else min(0.1, max(0.0, duration - (time.monotonic() - start))))
    except KeyboardInterrupt:
        pass
