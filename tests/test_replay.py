"""`drake-afc replay`: a saved run is redrawn in Meshcat (live or as a self-contained file) without simulating,
with the iiwa's meshes and the task framed; a folder that cannot be replayed faithfully is bad input (exit 2)."""

import base64
import io
import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.geometry import Meshcat
from test_cli import recording_commands

from drake_afc.cli import main
from drake_afc.plant_builder import MODELS_DIR, TOOL_FRAME, build_nominal_plant
from drake_afc.replay import (
    ReplayError,
    load_run,
    record_run,
    replay_frames,
    sample_signal,
    serve_replay,
)
from drake_afc.run_folder import write_marker
from drake_afc.scenario import load_scenario
from drake_afc.task_view import (
    FORCE_ARROW_PATH,
    FORCE_LABEL_PATH,
    PLATE_PATH,
    TaskViewConfig,
    arrow_pose,
    label_segments,
    plate_pose,
    task_view,
)

PAPER = "diagrams/paper_fig3.yaml"
SHORT_CONTACT = ["controller=!ReferenceImpedance {}", "trajectory.contact_time=0.3", "trajectory.descent=0.01",
                 "simulation_duration=0.5", "output.record_replay=false"]
MESHES = sorted((Path(MODELS_DIR) / "iiwa14_visual").glob("*.bin"))


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    """A 0.5 s run with contact from 0.3 s, saved without a replay (record_replay=false)."""
    out = tmp_path_factory.mktemp("saved_run")
    args = ["run", PAPER, "--out", str(out), "--quiet"]
    for override in SHORT_CONTACT:
        args += ["--set", override]
    assert main(args) == 0
    assert not (out / "replay.html").exists()
    return out


def write_synthetic_run(folder: Path, overrides=(), force=5.0, samples=5) -> Path:
    """A run folder without a simulation (complete: its complete.json verifies): the paper scenario's arm at rest
    at q(0) for 0.2 s, pressing with ``force`` N along the outward normal (+z) from the second sample on."""
    scenario = load_scenario(PAPER, ["simulation_duration=0.2", *overrides])
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scenario.yaml").write_text(yaml_dump_typed(scenario))
    q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
    plant = build_nominal_plant(tool_length=scenario.robot.tool_length)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q0)
    X_WE = plant.GetFrameByName(TOOL_FRAME).CalcPoseInWorld(context)
    t = np.linspace(0.0, 0.2, samples)
    wrench = np.zeros((samples, 6))
    wrench[1:, 2] = force
    pose = np.hstack([X_WE.translation(), X_WE.rotation().ToQuaternion().wxyz()])
    series = {"state": np.tile(np.hstack([q0, np.zeros(7)]), (samples, 1)), "contact_wrench": wrench,
              "task_pose": np.tile(pose, (samples, 1))}
    np.savez_compressed(folder / "timeseries.npz", **series, **{f"{name}/t": t for name in series})
    write_marker(folder, "ok")
    return folder


@pytest.fixture
def synthetic_run(tmp_path):
    return write_synthetic_run(tmp_path / "run")


def html_commands(html: str) -> list:
    """The Meshcat commands embedded in a StaticHtml page, one bytes object each."""
    return [base64.b64decode(blob) for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html)]


def _floats(command: bytes, key: bytes, count: int) -> list:
    """The ``count`` msgpack float64 values after ``key`` in one Meshcat command (0xcb-prefixed doubles)."""
    start = command.index(key) + len(key)
    values = []
    while len(values) < count:
        start = command.index(b"\xcb", start) + 1
        values.append(struct.unpack(">d", command[start:start + 8])[0])
        start += 8
    return values


def test_replay_file_holds_the_meshes_the_camera_and_the_task_drawing(synthetic_run, tmp_path):
    html_path = tmp_path / "replay.html"
    assert main(["replay", str(synthetic_run), "--html", str(html_path), "--fps", "20", "--quiet"]) == 0
    html = html_path.read_text()
    assert "<script src=" not in html and "package://" not in html  # self-contained, nothing to fetch
    commands = recording_commands(html)
    assert len(MESHES) == 13
    for mesh in MESHES:  # every visual mesh's buffer is embedded, whole
        assert mesh.read_bytes() in commands, mesh.name
    assert commands.count(b"_meshfile_object") >= 15  # the arm's 15 visuals (band and kuka on links 3 and 5)
    for path in [PLATE_PATH, FORCE_ARROW_PATH, f"{FORCE_LABEL_PATH}/digit3/a", "iiwa_link_7", "probe"]:
        assert f"/drake/{path}".encode() in commands or path.encode() in commands, path
    assert b"set_animation" in commands and b"scale" in commands  # the arrow's length follows the force
    # The camera the page opens with: aimed near the tool, from a distance that holds the arm.
    (target_command,) = [c for c in html_commands(html) if b"set_target" in c]
    target_threejs = _floats(target_command, b"value", 3)  # three.js is y-up: (x, z, -y) of Drake's world
    run = load_run(synthetic_run)
    tool = run.timeseries["task_pose"][0, :3]
    target = np.array([target_threejs[0], -target_threejs[2], target_threejs[1]])
    assert 0.1 < np.linalg.norm(target - tool) < 0.6  # between the tool and the arm's middle
    assert b"/Cameras/default/rotated/<object>" in commands


def test_run_replay_is_framed_and_draws_the_measured_force_as_replay_does(tmp_path):
    """The run's own replay.html (recorded while it simulates) has the same camera, plate, arrow and label."""
    out = tmp_path / "run"
    assert main(["run", PAPER, "--out", str(out), "--quiet", "--set", "simulation_duration=0.02",
                 "--set", "controller=!ReferenceImpedance {}",
                 "--set", "output.replay_frames_per_second=100"]) == 0
    commands = recording_commands((out / "replay.html").read_text())
    for path in [PLATE_PATH, FORCE_ARROW_PATH, FORCE_LABEL_PATH, "set_target", "iiwa_link_7"]:
        assert path.encode() in commands, path
    for mesh in MESHES[:2]:
        assert mesh.read_bytes() in commands, mesh.name


def test_one_frame_per_fps_and_the_arrow_only_in_contact(saved_run):
    run = load_run(saved_run)
    frames = replay_frames(run, 20.0)
    assert np.allclose(frames.times, np.arange(11) * 0.05)  # 0, 0.05, ..., 0.5 s: real time at 20 fps
    state = run.timeseries["state"]
    assert np.allclose(frames.positions[0], state[0, :7]) and np.allclose(frames.positions[-1], state[-1, :7])
    force = np.linalg.norm(run.timeseries["contact_wrench"][:, :3], axis=1)
    first_contact = run.timeseries["contact_wrench/t"][np.argmax(force > 1e-3)]
    assert 0.1 < first_contact < 0.4  # the initial-error correction touches a little before t_c = 0.3 s
    assert not np.any(frames.arrow_visible[frames.times < first_contact - 0.01])
    assert np.all(frames.arrow_visible[frames.times > first_contact + 0.05])
    # The force on the tool points out of the surface (against the normal it presses along).
    assert np.all(frames.force[frames.arrow_visible] @ run.scenario.surface.unit_normal() < 0)
    with pytest.raises(ReplayError, match="frames per second must be > 0"):
        replay_frames(run, 0.0)
    meshcat = Meshcat()
    assert record_run(run, meshcat, frames_per_second=20) == 11


def test_serving_a_replay_returns_after_its_duration(synthetic_run):
    stream = io.StringIO()
    serve_replay(synthetic_run, duration=0.2, stream=stream, frames_per_second=10)
    assert "looping" in stream.getvalue() and "http://" in stream.getvalue()


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _nan_state(path: Path) -> None:
    with np.load(path) as data:
        series = {key: data[key] for key in data.files}
    series["state"][3, 2] = np.nan
    np.savez_compressed(path, **series)


def _edit_scenario(old: str, new: str):
    def edit(path: Path) -> None:
        text = path.read_text()
        assert old in text
        path.write_text(text.replace(old, new))
    return edit


# (what is damaged, the file it edits, the edit, the message) -- each is "cannot replay", exit 2, one line. The
# folder's complete.json is written again after the edit (as a run writing such files would have), so that the
# checks behind it are reached.
DAMAGED_RUNS = [
    ("truncated npz", "timeseries.npz", _truncate, "damaged or truncated"),
    ("not an npz", "timeseries.npz", lambda p: p.write_bytes(b"\x00" * 100), "damaged or truncated"),
    ("NaN in the state", "timeseries.npz", _nan_state, "'state' is not finite from t = 0.15 s"),
    ("another q(0)", "scenario.yaml", _edit_scenario("[10.0, 20.0, 30.0", "[12.0, 20.0, 30.0"),
     "does not match the log's q(0)"),
    ("another tool", "scenario.yaml", _edit_scenario("tool_length: 0.05", "tool_length: 0.08"),
     "30 mm from the log's"),
    ("no scenario", "scenario.yaml", lambda p: p.unlink(), "has no scenario.yaml"),
    ("a bad scenario", "scenario.yaml", lambda p: p.write_text("surface: {stiffness: -5}\n"), "surface.stiffness"),
]


@pytest.mark.parametrize("name, file, damage, message", DAMAGED_RUNS, ids=[row[0] for row in DAMAGED_RUNS])
def test_a_run_folder_that_cannot_be_replayed_faithfully_is_bad_input(synthetic_run, tmp_path, capsys, name,
                                                                      file, damage, message):
    damage(synthetic_run / file)
    write_marker(synthetic_run, "ok")
    assert main(["replay", str(synthetic_run), "--html", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("drake-afc:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("drake-afc: cannot replay: ") and message in lines[0], lines[0]
    assert not (tmp_path / "r.html").exists()


@pytest.mark.parametrize("fps", ["0", "-1", "nan", "inf", "1e9"])
def test_frames_per_second_out_of_range_is_bad_input(synthetic_run, tmp_path, capsys, fps):
    assert main(["replay", str(synthetic_run), "--html", str(tmp_path / "r.html"), "--fps", fps]) == 2
    assert "frames per second must be > 0 and <= 1000" in capsys.readouterr().err  # not silently 30


@pytest.mark.parametrize("target", ["timeseries.npz", "scenario.yaml", "metrics.json", "notes.txt", "."])
def test_the_replay_never_writes_over_the_run_or_other_files(synthetic_run, capsys, target):
    (synthetic_run / "metrics.json").write_text("{}\n")
    (synthetic_run / "notes.txt").write_text("mine\n")
    before = {path.name: path.read_bytes() for path in synthetic_run.iterdir()}
    assert main(["replay", str(synthetic_run), "--html", str(synthetic_run / target)]) == 2
    assert "cannot replay" in capsys.readouterr().err
    assert {path.name: path.read_bytes() for path in synthetic_run.iterdir()} == before


def test_a_previous_replay_is_replaced(synthetic_run):
    html_path = synthetic_run / "replay.html"
    html_path.write_text("<html>old</html>")
    assert main(["replay", str(synthetic_run), "--html", str(html_path), "--fps", "10", "--quiet"]) == 0
    assert "set_animation" in recording_commands(html_path.read_text()).decode("latin-1")
    assert [p.name for p in synthetic_run.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_a_force_that_is_not_finite_hides_the_arrow(tmp_path):
    run_dir = write_synthetic_run(tmp_path / "run")
    with np.load(run_dir / "timeseries.npz") as data:
        series = {key: data[key] for key in data.files}
    series["contact_wrench"][2, 0] = np.inf
    series["contact_wrench"][3:, :] = np.nan  # a NaN-mode dropout from 0.15 s on: a reading that is not there
    np.savez_compressed(run_dir / "timeseries.npz", **series)
    write_marker(run_dir, "ok")
    frames = replay_frames(load_run(run_dir), 20.0)
    assert frames.arrow_visible[1] and not np.any(frames.arrow_visible[frames.times > 0.06])
    record_run(load_run(run_dir), Meshcat(), frames_per_second=20)


def test_bad_replay_arguments_fail_clearly(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "scenario.yaml").write_text("name: x\n")
    assert main(["replay", str(tmp_path), "--html", str(tmp_path / "r.html")]) == 2
    assert "has no timeseries.npz" in capsys.readouterr().err
    with pytest.raises(ReplayError, match="does not exist"):
        load_run(tmp_path / "nope")
    assert main(["replay", str(tmp_path), "--duration", "-1"]) == 2
    assert "--duration must be" in capsys.readouterr().err


def test_sample_signal_and_arrow_pose():
    times = np.array([0.0, 1.0, 2.0])
    values = np.array([[0.0, 10.0], [1.0, 20.0], [3.0, 20.0]])
    assert np.allclose(sample_signal(times, values, np.array([-1.0, 0.5, 1.5, 5.0])),
                       [[0.0, 10.0], [0.5, 15.0], [2.0, 20.0], [3.0, 20.0]])
    X = arrow_pose(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, -4.0]))
    assert np.allclose(X.rotation().matrix()[:, 2], [0, 0, -1]) and np.allclose(X.translation(), [1, 2, 3])


def test_label_segments():
    assert label_segments(5.04) == {2: "acdfg", 3: "abcdef"}  # " 5.0"
    assert label_segments(0.46) == {2: "abcdef", 3: "acdfg"}  # " 0.5"
    assert label_segments(123.4) == {0: "bc", 1: "abdeg", 2: "abcdg", 3: "bcfg"}
    assert label_segments(5000.0) == {cell: "abcdfg" for cell in range(4)}  # clipped: 999.9


def test_the_plate_reaches_forward_from_just_behind_the_contact():
    config = TaskViewConfig()
    contact = np.array([0.25, 0.16, 1.14])
    X = plate_pose(contact, [0, 0, 1], [0.0, 0.6, 0.8], config)
    np.testing.assert_allclose(X.rotation().col(2), [0, 0, 1], atol=1e-12)
    offset = X.translation() - contact
    np.testing.assert_allclose(offset, [0.0, 0.5 * config.plate_size - config.plate_margin, 0.0], atol=1e-12)
    # A tool along the normal: the plate is centred on the contact point.
    np.testing.assert_allclose(plate_pose(contact, [0, 0, 1], [0, 0, -1]).translation(), contact)


def test_the_camera_holds_the_arm_the_contact_and_the_arrow():
    config = TaskViewConfig()
    arm = np.array([[0, 0, 0], [0, 0, 0.36], [0.14, 0.03, 0.76], [0.23, 0.07, 1.19]])
    contact = np.array([0.25, 0.16, 1.14])
    view = task_view(contact, [0, 0, 1], [0.0, 0.6, 0.8], arm, arrow_length=0.3, config=config)
    look = (view.target - view.camera) / np.linalg.norm(view.target - view.camera)
    assert math.degrees(math.asin(-look[2])) == pytest.approx(config.camera_elevation_deg)  # looks down
    right = np.cross(look, [0, 0, 1])
    right /= np.linalg.norm(right)
    up = np.cross(right, look)
    tan_half_fov = math.tan(math.radians(config.camera_fov_deg / 2))
    for point in [*arm, contact, contact + [0, 0, 0.3]]:  # in the (square) field of view
        offset = point - view.camera
        depth = offset @ look
        assert abs(offset @ right) < tan_half_fov * depth and abs(offset @ up) < tan_half_fov * depth, point


def test_the_replay_frames_the_middle_of_a_slide():
    """With a slide the plate and the camera's target move to the middle of the pressed path (the plan's end plus half
    the slide), so that the whole slide lies on the plate."""
    from drake_afc.scenario_plan import nominal_plan_for, scenario_task_view

    slide = load_scenario("diagrams/press_and_slide.yaml")
    still = load_scenario("diagrams/press_and_slide.yaml", ["trajectory.slide=[0, 0, 0]"])
    plant = build_nominal_plant(slide.robot.model, tool_length=slide.robot.tool_length)
    q0 = np.deg2rad(slide.robot.initial_joint_positions_deg)
    views = [scenario_task_view(s, plant, nominal_plan_for(s, plant, q0), q0) for s in (slide, still)]
    shift = views[0].X_WPlate.translation() - views[1].X_WPlate.translation()
    np.testing.assert_allclose(shift, 0.5 * np.asarray(slide.trajectory.slide), atol=1e-12)
