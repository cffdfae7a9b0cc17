"""`drake-afc replay`: a saved run is redrawn in Meshcat (live or as a self-contained file) without simulating."""

import io

import numpy as np
import pytest
from pydrake.geometry import Meshcat
from test_cli import recording_commands

from drake_afc.cli import main
from drake_afc.replay import (FORCE_ARROW_PATH, ReplayError, arrow_pose, load_run, record_run, replay_frames,
                              sample_signal, serve_replay)

SHORT_CONTACT = ["controller=!ReferenceImpedance {}", "trajectory.contact_time=0.3", "trajectory.descent=0.01",
                 "simulation_duration=0.5", "output.record_replay=false"]


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    """A 0.5 s run with contact from 0.3 s, saved without a replay (record_replay=false)."""
    out = tmp_path_factory.mktemp("saved_run")
    args = ["run", "diagrams/paper_fig3.yaml", "--out", str(out), "--quiet"]
    for override in SHORT_CONTACT:
        args += ["--set", override]
    assert main(args) == 0
    assert not (out / "replay.html").exists()
    return out


def test_replay_html_holds_the_recording_of_the_saved_run(saved_run, tmp_path):
    html_path = tmp_path / "replay.html"
    assert main(["replay", str(saved_run), "--html", str(html_path), "--fps", "20"]) == 0
    html = html_path.read_text()
    assert "<script src=" not in html  # self-contained
    commands = recording_commands(html)
    assert b"set_animation" in commands
    for path in [b"iiwa_link_7", b"probe", b"surface", f"/drake/{FORCE_ARROW_PATH}".encode()]:
        assert path in commands, path
    assert b"scale" in commands  # the arrow's length follows the force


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


def test_serving_a_replay_returns_after_its_duration(saved_run):
    stream = io.StringIO()
    serve_replay(saved_run, duration=0.2, stream=stream, frames_per_second=10)
    assert "looping" in stream.getvalue() and "http://" in stream.getvalue()


def test_bad_replay_arguments_fail_clearly(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "scenario.yaml").write_text("name: x\n")
    assert main(["replay", str(tmp_path), "--html", str(tmp_path / "r.html")]) == 2
    assert "has no timeseries.npz" in capsys.readouterr().err
    with pytest.raises(ReplayError, match="does not exist"):
        load_run(tmp_path / "nope")


def test_sample_signal_and_arrow_pose():
    times = np.array([0.0, 1.0, 2.0])
    values = np.array([[0.0, 10.0], [1.0, 20.0], [3.0, 20.0]])
    assert np.allclose(sample_signal(times, values, np.array([-1.0, 0.5, 1.5, 5.0])),
                       [[0.0, 10.0], [0.5, 15.0], [2.0, 20.0], [3.0, 20.0]])
    X = arrow_pose(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, -4.0]))
    assert np.allclose(X.rotation().matrix()[:, 2], [0, 0, -1]) and np.allclose(X.translation(), [1, 2, 3])
