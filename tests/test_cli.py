"""`drake-afc run` on a short horizon writes every output file, and the replay holds the recording."""

import base64
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from drake_afc.cli import main

REQUIRED_METRICS = ["first_contact_time_s", "contact_force_final_n", "position_error_max_m", "wall_time_s",
                    "realtime_factor", "integrator"]


def recording_commands(html: str) -> bytes:
    """The msgpack commands embedded in a Meshcat StaticHtml page (base64 data URLs), concatenated."""
    return b"".join(base64.b64decode(blob) for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html))


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    status = main(["run", "diagrams/paper_fig3.yaml", "--out", str(out), "--set", "simulation_duration=0.3",
                   "--quiet"])
    assert status == 0
    return out


def test_every_output_file_is_written(short_run):
    for name in ["metrics.json", "timeseries.npz", "replay.html", "scenario.yaml",
                 "figures/fig3_a_task_trajectory.png", "figures/fig3_b_tracking_errors.png",
                 "figures/fig3_c_joints.png", "figures/fig3_d_contact_force.png", "figures/fig3_combined.png"]:
        path = short_run / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert (short_run / "diagram.svg").is_file() or (short_run / "diagram.dot").is_file()


def test_metrics_and_timeseries_content(short_run):
    metrics = json.loads((short_run / "metrics.json").read_text())
    for key in REQUIRED_METRICS:
        assert key in metrics, key
    assert metrics["first_contact_time_s"] is None  # contact happens at 3 s, after this horizon
    assert metrics["integrator"]["steps"] > 0 and metrics["integrator"]["scheme"] == "runge_kutta3"
    assert metrics["simulation_duration_s"] == 0.3
    data = np.load(short_run / "timeseries.npz")
    assert data["state"].shape[1] == 14
    assert data["state/t"][-1] == pytest.approx(0.3, abs=0.003)
    assert data["contact_wrench"].shape == (len(data["contact_wrench/t"]), 6)


def test_replay_is_self_contained_and_holds_the_animation(short_run):
    html = (short_run / "replay.html").read_text()
    assert "<script src=" not in html  # the viewer's code is inline: it plays offline
    commands = recording_commands(html)
    assert b"set_animation" in commands
    for path in [b"iiwa_link_7", b"probe", b"surface"]:
        assert path in commands


def test_the_console_script_reports_a_bad_scenario(tmp_path):
    result = subprocess.run([sys.executable, "-m", "drake_afc.cli", "run", "diagrams/paper_fig3.yaml", "--out",
                             str(tmp_path), "--set", "surface.stiffness=-5"], capture_output=True, text=True)
    assert result.returncode == 2
    assert "surface.stiffness must be > 0" in result.stderr


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("drake-afc:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_a_bad_scenario_is_one_line_and_status_2(capsys, tmp_path):
    assert main(["run", "diagrams/paper_fig3.yaml", "--out", str(tmp_path), "--set", "surface.stiffness=-5"]) == 2
    assert _one_error_line(capsys).startswith("drake-afc: invalid scenario: surface.stiffness must be > 0 N/m")
    assert main(["run", str(tmp_path / "missing.yaml"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in _one_error_line(capsys)
    bad = tmp_path / "bad.yaml"
    bad.write_text("surface: {stiffness: [1,\n")
    assert main(["run", str(bad), "--out", str(tmp_path)]) == 2
    assert _one_error_line(capsys).startswith("drake-afc: invalid scenario: ")


def test_a_bad_sweep_is_one_line_and_status_2(capsys, tmp_path):
    bad = tmp_path / "sweep.yaml"
    bad.write_text("base: [unclosed\n")
    assert main(["sweep", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert _one_error_line(capsys).startswith("drake-afc: invalid sweep: ")
    bad.write_text("- a list\n")
    assert main(["sweep", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "must be a YAML mapping" in _one_error_line(capsys)
    assert main(["sweep", "diagrams/paper_fig4_eta_sweep.yaml", "--out", str(tmp_path / "out"), "--set",
                 "control_period=0.5"]) == 2  # a --set every case gets, out of range
    line = _one_error_line(capsys)
    assert line.startswith("drake-afc: invalid sweep: ") and "control_period" in line
    assert main(["sweep", "diagrams/paper_fig4_eta_sweep.yaml", "--out", str(tmp_path / "out"), "--case",
                 "eta_9*"]) == 2  # a --case that matches no case
    assert "--case 'eta_9*' matches none" in _one_error_line(capsys)


def test_a_failed_run_is_one_line_and_status_1(capsys, tmp_path):
    # A real simulation failure: the wall-time budget stops the run inside the simulator (a RuntimeError).
    status = main(["run", "diagrams/paper_fig3.yaml", "--out", str(tmp_path), "--quiet", "--set",
                   "controller=!ReferenceImpedance {}", "--set", "output.record_replay=false", "--set",
                   "max_wall_time=0.05"])
    assert status == 1
    assert _one_error_line(capsys).startswith("drake-afc: run failed: ")


@pytest.mark.parametrize("error, status, what", [
    (RuntimeError("Simulator stopped\n  at t = 0.1 s"), 1, "run failed: Simulator stopped at t = 0.1 s"),
    (FileNotFoundError(2, "No such file or directory", "models/x.sdf"), 2, "file not found: "),
    (ZeroDivisionError("division by zero"), 1, "internal error: ZeroDivisionError: division by zero"),
])
def test_every_error_is_one_line_and_debug_shows_the_traceback(monkeypatch, capsys, tmp_path, error, status, what):
    import drake_afc.simulation

    def fail(*args, **kwargs):
        raise error

    monkeypatch.setattr(drake_afc.simulation, "simulate", fail)
    argv = ["run", "diagrams/paper_fig3.yaml", "--out", str(tmp_path), "--quiet"]
    assert main(argv) == status
    assert _one_error_line(capsys).startswith(f"drake-afc: {what}")
    with pytest.raises(type(error)):
        main(["--debug"] + argv)
    with pytest.raises(type(error)):
        main(argv + ["--debug"])


def test_an_interrupt_that_surfaces_as_a_library_error_is_still_an_interrupt(monkeypatch, capsys, tmp_path):
    # Ctrl-C inside numpy.savez, while a member's write handle closes: the archive's own clean-up then raises a
    # ValueError while handling the KeyboardInterrupt (seen when SIGINT landed as the timeseries was written).
    import zipfile

    import drake_afc.simulation

    handles = []

    def interrupted_write(*args, **kwargs):
        with zipfile.ZipFile(tmp_path / f"{len(handles)}.npz", "w") as archive:
            handles.append(archive.open("x", "w"))  # still open when the signal lands
            raise KeyboardInterrupt

    try:
        with pytest.raises(ValueError) as raised:
            interrupted_write()
        assert isinstance(raised.value.__context__, KeyboardInterrupt)  # what the CLI sees
        monkeypatch.setattr(drake_afc.simulation, "simulate", interrupted_write)
        argv = ["run", "diagrams/paper_fig3.yaml", "--out", str(tmp_path / "out"), "--quiet"]
        assert main(argv) == 130
        assert _one_error_line(capsys) == "drake-afc: interrupted"
    finally:
        for handle in handles:
            handle.close()
