"""Replays a saved run in Meshcat without simulating again: ``drake-afc replay DIR [--html FILE]``.

A run folder written by :func:`drake_afc.simulation.simulate` holds ``scenario.yaml`` (the scene: arm, tool
and surface) and ``timeseries.npz`` (the logged arm state, contact wrench and tool pose). The replay poses a
plant built from the scenario (the iiwa's visual meshes) at the logged joint positions, one Meshcat animation
frame per 1/fps s of simulated time (so it plays at real-time speed), frames the task as a run's own replay does
(drake_afc.task_view: the camera on the tool and the surface plate, the measured contact force as an arrow and
a label in N), and loops.

A folder that cannot be replayed faithfully is a :class:`ReplayError` (the CLI's "cannot replay", exit 2): one
without a complete.json that verifies its files (drake_afc.run_folder.verified_marker: an interrupted run, or a
file changed since, e.g. another scenario.yaml) or of a failed run, a missing or damaged file, a logged state
that is not finite, or a scenario.yaml whose q(0) or tool does not match the log (it would replay the wrong
geometry).
"""

from __future__ import annotations

import os
import tempfile
import time
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatAnimation,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
)
from pydrake.systems.framework import DiagramBuilder

from drake_afc.scenario_plan import nominal_plan_for, scenario_task_view, surface_top_face
from drake_afc.plant_builder import (
    TOOL_FRAME,
    add_simulation_plant,
    build_nominal_plant,
)
from drake_afc.run_folder import COMPLETE_MARKER, verified_marker
from drake_afc.scenario import Scenario, load_scenario
from drake_afc.task_view import ForceDisplay, force_drawn, show_task
from drake_afc.validation import ScenarioError

MAX_FRAMES_PER_SECOND = 1000.0  # a replay's frames per simulated second are in (0, this]
# How closely the log's first sample must match the scenario (it starts at rest at q(0)): rad, m.
Q0_TOLERANCE = 1e-6
TOOL_POINT_TOLERANCE = 1e-6
# The files of a run folder a replay must never overwrite.
RUN_INPUTS = ("scenario.yaml", "timeseries.npz", "metrics.json")


class ReplayError(ValueError):
    """A run folder that cannot be replayed (missing, damaged, or not matching its scenario), or a bad replay
    argument."""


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


# The signals a replay reads and the columns it needs: the arm state (q, v), the wrench (force first), the
# tool pose (position first).
_REQUIRED_SIGNALS = {"state": 14, "contact_wrench": 3, "task_pose": 3}


def read_timeseries(path: Path) -> dict:
    """The arrays of the npz file ``path``. Raises ReplayError for a file that is not a complete npz (truncated,
    damaged, not a zip, or holding pickled objects)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError) as error:
        raise ReplayError(f"{path} is damaged or truncated ({type(error).__name__}: {error}); "
                          f"re-run the scenario to write it again") from None


def check_signals(timeseries: dict, path: Path) -> None:
    """Raises ReplayError unless every signal a replay reads is there, numeric, with one increasing, finite
    sample time per row, and (but for the contact wrench, NaN during a sensor dropout) finite."""
    for name, columns in _REQUIRED_SIGNALS.items():
        values, times = timeseries.get(name), timeseries.get(f"{name}/t")
        if values is None or times is None or len(times) == 0:
            raise ReplayError(f"{path} has no logged signal {name!r}")
        if (values.dtype.kind not in "fiu" or times.dtype.kind not in "fiu" or values.ndim != 2
                or times.ndim != 1 or values.shape[0] != times.shape[0] or values.shape[1] < columns):
            raise ReplayError(f"{path}: signal {name!r} is not a table of {columns}+ columns, one row per sample "
                              f"time (shape {values.shape}, times {times.shape})")
        if not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0):
            raise ReplayError(f"{path}: the sample times of {name!r} are not finite and increasing")
        if name != "contact_wrench":
            bad = ~np.all(np.isfinite(values[:, :columns]), axis=1)
            if np.any(bad):
                raise ReplayError(f"{path}: signal {name!r} is not finite from t = {times[np.argmax(bad)]:.6g} s "
                                  f"on (a diverged run cannot be replayed)")


def check_matches_scenario(run: SavedRun) -> None:
    """Raises ReplayError unless the log starts where the scenario puts the arm: the first logged joint
    positions are q(0) (robot.initial_joint_positions_deg) and the first tool point is where the scenario's tool
    (robot.tool_length) puts it at q(0) (the arm starts at rest at q(0))."""
    robot = run.scenario.robot
    yaml_path = run.directory / "scenario.yaml"
    q0 = np.deg2rad(robot.initial_joint_positions_deg)
    logged_q0 = run.timeseries["state"][0, :7]
    if np.max(np.abs(logged_q0 - q0)) > Q0_TOLERANCE:
        raise ReplayError(f"{yaml_path}: robot.initial_joint_positions_deg {np.round(np.rad2deg(q0), 4).tolist()} "
                          f"does not match the log's q(0) = {np.round(np.rad2deg(logged_q0), 4).tolist()} deg: "
                          f"not the scenario of this log")
    nominal = build_nominal_plant(robot.model, tool_length=robot.tool_length)
    context = nominal.CreateDefaultContext()
    nominal.SetPositions(context, logged_q0)
    p_WE = nominal.GetFrameByName(TOOL_FRAME).CalcPoseInWorld(context).translation()
    logged_p_WE = run.timeseries["task_pose"][0, :3]
    error = float(np.linalg.norm(p_WE - logged_p_WE))
    if error > TOOL_POINT_TOLERANCE:
        raise ReplayError(f"{yaml_path}: the tool of robot.tool_length = {robot.tool_length} m puts the tool point "
                          f"{error * 1e3:.3g} mm from the log's at t = 0: not the scenario of this log")


def check_complete(directory: Path) -> dict:
    """``directory``'s verified completion marker; raises ReplayError for a folder without one (an interrupted
    run, or not a drake-afc run folder), with a file that is not as the run wrote it, or of a failed run."""
    marker = verified_marker(directory)
    if marker is None:
        if not (directory / COMPLETE_MARKER).is_file():
            raise ReplayError(f"run folder {directory} has no {COMPLETE_MARKER}: not a finished drake-afc run "
                              "(interrupted, or not written by drake-afc)")
        raise ReplayError(f"run folder {directory}: its files are not those its {COMPLETE_MARKER} lists (changed "
                          "or damaged since the run, e.g. another scenario.yaml): re-run the scenario")
    if marker["kind"] != "run" or marker["status"] != "ok":
        raise ReplayError(f"run folder {directory} is a {marker['status']} {marker['kind']}, not a run to replay")
    return marker


def load_run(directory) -> SavedRun:
    """Reads ``directory``/scenario.yaml and timeseries.npz, checks that they are the run's (check_complete) and
    belong together. Raises ReplayError naming what is missing, damaged or mismatched."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ReplayError(f"run folder {directory} does not exist (write one with: drake-afc run SCENARIO --out "
                          f"{directory})")
    for name in ("scenario.yaml", "timeseries.npz"):
        if not (directory / name).is_file():
            raise ReplayError(f"run folder {directory} has no {name}: not a drake-afc run folder")
    check_complete(directory)
    try:
        scenario = load_scenario(directory / "scenario.yaml")
    except ScenarioError as error:
        raise ReplayError(f"{directory / 'scenario.yaml'}: {error}") from None
    timeseries = read_timeseries(directory / "timeseries.npz")
    check_signals(timeseries, directory / "timeseries.npz")
    run = SavedRun(directory=directory, scenario=scenario, timeseries=timeseries)
    check_matches_scenario(run)
    return run


def sample_signal(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The logged ``values`` (rows at ``times``) linearly interpolated at the times ``t`` (held at the ends)."""
    return np.stack([np.interp(t, times, values[:, column]) for column in range(values.shape[1])], axis=1)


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
    if not (np.isfinite(frames_per_second) and 0 < frames_per_second <= MAX_FRAMES_PER_SECOND):
        raise ReplayError(f"frames per second must be > 0 and <= {MAX_FRAMES_PER_SECOND:g}, got {frames_per_second}")
    ts = run.timeseries
    times = np.arange(0.0, run.duration + 0.5 / frames_per_second, 1.0 / frames_per_second)
    force = sample_signal(ts["contact_wrench/t"], ts["contact_wrench"][:, :3], times)
    return ReplayFrames(times=times, positions=sample_signal(ts["state/t"], ts["state"][:, :7], times),
                        force=force, tool_point=sample_signal(ts["task_pose/t"], ts["task_pose"][:, :3], times),
                        arrow_visible=force_drawn(force))


class ReplayScene:
    """A plant built from a run's scenario, drawn in ``meshcat`` (illustration geometry), with the task framed
    and the contact force drawn as in the run's own replay (drake_afc.task_view)."""

    def __init__(self, run: SavedRun, meshcat: Meshcat):
        scenario = run.scenario
        q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
        nominal = build_nominal_plant(scenario.robot.model, tool_length=scenario.robot.tool_length)
        plan = nominal_plan_for(scenario, nominal, q0)  # where the run placed the surface
        builder = DiagramBuilder()
        self._sim = add_simulation_plant(builder, scenario.plant, scenario.robot, scenario.surface,
                                         surface_top_face(scenario, plan))
        MeshcatVisualizer.AddToBuilder(builder, self._sim.scene_graph, meshcat,
                                       MeshcatVisualizerParams(role=Role.kIllustration))
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._plant_context = self._sim.plant.GetMyMutableContextFromRoot(self._context)
        view = scenario_task_view(scenario, nominal, plan, q0)
        show_task(meshcat, view)
        self._display = ForceDisplay(meshcat, view, scenario.force_loop.desired_force)

    def show(self, t: float, q, force, tool_point, recorded: bool = True) -> None:
        """Poses the arm at ``q`` (rad) and draws ``force`` (N, W) at ``tool_point`` (m, W), at time ``t`` (s) of
        the recording (or, unless ``recorded``, in the live scene)."""
        self._context.SetTime(float(t))
        self._sim.plant.SetPositions(self._plant_context, self._sim.arm, q)
        self._diagram.ForcedPublish(self._context)
        self._display.draw(force, tool_point, float(t) if recorded else None)


def record_run(run: SavedRun, meshcat: Meshcat, *, frames_per_second: float | None = None,
               loop: bool = True) -> int:
    """Records ``run`` as a Meshcat animation (and publishes it). Returns the number of frames.

    ``frames_per_second`` defaults to the run's output.replay_frames_per_second (and must be in (0, 1000])."""
    scenario = run.scenario
    fps = scenario.output.replay_frames_per_second if frames_per_second is None else frames_per_second
    frames = replay_frames(run, fps)
    scene = ReplayScene(run, meshcat)
    meshcat.StartRecording(fps, False)
    for t, q, force, point in zip(frames.times, frames.positions, frames.force, frames.tool_point):
        scene.show(t, q, force, point)
    meshcat.StopRecording()
    animation = meshcat.get_mutable_recording()
    animation.set_autoplay(True)
    if loop:
        animation.set_loop_mode(MeshcatAnimation.LoopMode.kLoopRepeat)
        animation.set_repetitions(1_000_000)
    meshcat.PublishRecording()
    return len(frames.times)


def show_still(run: SavedRun, meshcat: Meshcat, time_s: float) -> None:
    """Draws ``run`` at ``time_s`` (s, clipped to the log) in ``meshcat``, without an animation (one still frame
    of the replay, e.g. for a screenshot)."""
    t = float(np.clip(time_s, 0.0, run.duration))
    ts = run.timeseries
    at = np.array([t])
    scene = ReplayScene(run, meshcat)
    scene.show(t, sample_signal(ts["state/t"], ts["state"][:, :7], at)[0],
               sample_signal(ts["contact_wrench/t"], ts["contact_wrench"][:, :3], at)[0],
               sample_signal(ts["task_pose/t"], ts["task_pose"][:, :3], at)[0], recorded=False)


def check_html_target(run_dir: Path, html_path: Path) -> None:
    """Raises ReplayError unless ``html_path`` may be written: its folder exists, and it is not a directory, not
    one of the run's inputs (RUN_INPUTS) or files (those its complete.json lists: the run's own replay.html) and,
    when it exists, an .html file (a previous replay)."""
    if not html_path.parent.is_dir():
        raise ReplayError(f"cannot write {html_path}: folder {html_path.parent} does not exist")
    if html_path.is_dir():
        raise ReplayError(f"cannot write {html_path}: it is a folder")
    marker = verified_marker(Path(run_dir)) or {"files": {}}
    inputs = {(Path(run_dir) / name).resolve() for name in (*RUN_INPUTS, *marker["files"], COMPLETE_MARKER)}
    if html_path.resolve() in inputs:
        raise ReplayError(f"refusing to write the replay over {html_path}: it is one of the run's files")
    if html_path.exists() and html_path.suffix.lower() not in (".html", ".htm"):
        raise ReplayError(f"refusing to overwrite {html_path}: not an .html file")


def write_text_atomically(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file beside it, renamed into place when complete."""
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as file:
            file.write(text)
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_replay_html(run_dir, html_path, **options) -> Path:
    """Writes a self-contained HTML replay of the run in ``run_dir`` (opens offline in a browser)."""
    html_path = Path(html_path)
    check_html_target(Path(run_dir), html_path)
    run = load_run(run_dir)
    meshcat = Meshcat()
    record_run(run, meshcat, **options)
    write_text_atomically(html_path, meshcat.StaticHtml())
    return html_path


def serve_replay(run_dir, *, duration: float | None = None, stream=None, **options) -> None:
    """Serves the run in ``run_dir`` in a local Meshcat (looping) for ``duration`` s, or until interrupted (the
    KeyboardInterrupt propagates: the CLI ends a Ctrl-C as a normal stop, a SIGTERM as a termination)."""
    if duration is not None and not (np.isfinite(duration) and duration >= 0):
        raise ReplayError(f"--duration must be a finite number of seconds >= 0, got {duration}")
    run = load_run(run_dir)
    meshcat = Meshcat()
    frames = record_run(run, meshcat, **options)
    if stream is not None:
        print(f"drake-afc: replaying {run.directory} ({run.duration:.2f} s, {frames} frames, looping) at "
              f"{meshcat.web_url()} -- Ctrl-C to stop", file=stream, flush=True)
    start = time.monotonic()
    while duration is None or time.monotonic() - start < duration:
        time.sleep(0.1 if duration is None else min(0.1, max(0.0, duration - (time.monotonic() - start))))
