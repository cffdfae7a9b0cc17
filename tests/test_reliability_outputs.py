"""What a run leaves: strict JSON, a completion marker, nothing beside its folder, a lock against a
second run, nothing new after a failure, a sweep resume that re-runs damaged cases; clean stops and a valid
probe at every tool length."""

import errno
import json
import logging
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drake_afc.cli import main
from drake_afc.scenario import load_scenario
from drake_afc.run_folder import COMPLETE_MARKER, PARTIAL_OWNER, folder_lock, verified_marker, write_marker
from drake_afc.simulation import simulate
from drake_afc.sweep import load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "diagrams/paper_fig3.yaml")
SHORT = ["controller=!ReferenceImpedance {}", "simulation_duration=0.2"]


def _sets(overrides) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def _strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"{constant} is not strict JSON")

    return json.loads(text, parse_constant=refuse)


def test_a_quiet_run_without_error_control_writes_strict_json_and_a_complete_marker(tmp_path):
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "drake_afc.cli", "run", PAPER, "--out", str(out), "--quiet",
                             *_sets(SHORT + ["simulator.use_error_control=false"])],
                            capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)
    assert result.returncode == 0 and result.stderr == "" and result.stdout == ""  # no "Meshcat listening" line
    metrics = _strict_json((out / "metrics.json").read_text())
    assert metrics["integrator"]["smallest_adapted_step_s"] is None  # NaN without error control
    assert metrics["position_error_at_1s_m"] is None and metrics["orientation_error_at_1s_rad"] is None
    marker = verified_marker(out)
    assert marker["status"] == "ok"
    written = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} - {COMPLETE_MARKER}
    assert set(marker["files"]) == written and "replay.html" in written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no partial folder or lock left beside it


def test_a_second_run_into_a_locked_folder_is_refused_before_it_simulates(tmp_path, capsys):
    out = tmp_path / "out"
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(f"base: {PAPER}\ngrid: {{surface.stiffness: [300]}}\n")
    with folder_lock(out.absolute()):  # another run holds it
        assert main(["run", PAPER, "--out", str(out), "--quiet", *_sets(SHORT)]) == 2
        assert "another drake-afc run is writing into it" in capsys.readouterr().err
        assert main(["sweep", str(sweep), "--out", str(out), "--quiet"]) == 2
        assert "another drake-afc run is writing into it" in capsys.readouterr().err
    assert not out.exists()


def test_a_failed_run_leaves_nothing_new(tmp_path, capsys):
    out = tmp_path / "out"
    failing = ["run", PAPER, "--out", str(out), "--quiet", *_sets(SHORT + ["max_wall_time=0.01"])]
    assert main(failing) == 1 and "wall-time budget" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    earlier = out / "metrics.json"  # an earlier run's folder (verified): replaced only by a success
    out.mkdir()
    earlier.write_text("{}")
    write_marker(out, "ok")
    assert main(failing) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and earlier.read_text() == "{}"
    assert verified_marker(out) is not None
    deep = ["run", PAPER, "--out", str(tmp_path / "deep1/deep2/deep3"), "--quiet", *_sets(SHORT + ["max_wall_time=0.01"])]
    assert main(deep) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # not the empty folders made for it


def test_the_resume_runs_changed_cases_again_and_refuses_damaged_ones(tmp_path):
    """A case whose inputs changed (its case.json, rewritten with its marker, as other code would have written it)
    is run again; a case folder whose files no longer match its complete.json may hold someone's edits: it is
    recorded as failed, naming why, and left as it is."""
    path = tmp_path / "sweep.yaml"
    path.write_text(f"base: {PAPER}\noverrides: {SHORT + ['output.record_replay=false', 'simulation_duration=0.05']}\n"
                    "grid: {surface.stiffness: [300, 1000, 3000]}\n")
    sweep = load_sweep(path)
    out = tmp_path / "out"
    assert all(row["status"] == "ok" for row in run_sweep(sweep, out, workers=1, quiet=True))
    truncated, garbled, intact = (out / "cases" / case.name for case in sweep.cases)
    data = (truncated / "timeseries.npz").read_bytes()
    (truncated / "timeseries.npz").write_bytes(data[:len(data) // 2])
    (garbled / "case.json").write_text("{not json")
    write_marker(garbled, "ok")  # consistent, but not this case's inputs
    stamps = {case: (case / COMPLETE_MARKER).stat().st_mtime_ns for case in (truncated, garbled, intact)}
    rows = run_sweep(sweep, out, workers=1, quiet=True)  # the code before the fix stopped with BadZipFile here
    assert [row["status"] for row in rows] == ["failed", "ok", "ok"]
    assert "no complete.json that verifies them" in rows[0]["error"]
    assert (truncated / "timeseries.npz").read_bytes() == data[:len(data) // 2]  # left as it was
    assert (intact / COMPLETE_MARKER).stat().st_mtime_ns == stamps[intact]  # skipped
    assert (garbled / COMPLETE_MARKER).stat().st_mtime_ns != stamps[garbled] and verified_marker(garbled) is not None
    assert json.loads((garbled / "case.json").read_text())["overrides"]


def test_a_diverging_fixed_step_run_ends_in_the_non_finite_stop():
    """Explicit Euler on a 1e7 N/m contact: |qdot| overflows inside a step, and the adaptive law's finite-difference
    step |qdot|^-1 becomes 0 (a ZeroDivisionError before the fix). Without the guard's speed barrier, which keeps
    this run finite for 0.4 s (joint 7 at 24x its limit, not overflowing)."""
    scenario = load_scenario(PAPER, ["simulation_duration=0.4", "simulator.integration_scheme=explicit_euler",
                                     "simulator.use_error_control=false", "output.record_replay=false",
                                     "surface.stiffness=1e7", "trajectory.contact_time=0.2", "trajectory.descent=0.01",
                                     "singularity_guard.speed_barrier_rate=0",
                                     # the approach bound of the hold alone: with the cap on joint 2 the diverging
                                     # states reach the plant's division by zero first (also a named stop)
                                     "force_loop.approach_held_joint_speed=null"])
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(
            RuntimeError, match=r"non-finite value at t = 0\.\d+ s in controller: controller raised ZeroDivisionError"):
        simulate(scenario)


@pytest.mark.parametrize("length", [0.02, 0.022, 1.0])
def test_the_probe_is_a_valid_rigid_body_at_every_tool_length(length, caplog):
    from drake_afc.plant_builder import build_nominal_plant

    with caplog.at_level(logging.WARNING, logger="drake"):
        plant = build_nominal_plant(tool_length=length)
    assert "invalid inertia" not in caplog.text  # Drake replaced the probe's inertia before the fix
    probe = plant.GetBodyByName("probe")
    stretch = (length - 0.01) / 0.04  # the rod from the 10 mm mount to the tip, against the 50 mm probe
    inertia = probe.default_spatial_inertia().Shift(probe.default_com()).CalcRotationalInertia()
    # A cylinder of fixed radius stretched: izz ~ mass, ixx = iyy = izz / 2 + a part ~ mass * length^2
    np.testing.assert_allclose(sorted(inertia.get_moments()),
                               sorted([1e-5 * stretch, *[0.5e-5 * stretch + 3.5e-5 * stretch ** 3] * 2]), rtol=1e-9)
    assert inertia.CouldBePhysicallyValid()


def test_a_signal_inside_signals_deferred_takes_effect_when_the_block_ends():
    import signal

    from drake_afc.run_folder import signals_deferred

    finished = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler would have run by now
            finished.append(True)
    assert finished == [True]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def _short_run(out: Path) -> list[str]:
    return ["run", PAPER, "--out", str(out), "--quiet", *_sets(SHORT + ["output.record_replay=false"])]


def test_a_file_put_into_the_folder_during_the_run_is_kept(tmp_path, monkeypatch, capsys):
    """The folder is checked again once it is moved aside at the commit: a file someone put there
    meanwhile is not removed; the run's outputs are discarded, saying why."""
    import drake_afc.simulation

    out = tmp_path / "race"
    real = drake_afc.simulation.write_outputs

    def write_outputs_while_someone_writes(result, folder):
        out.mkdir()
        (out / "notes.txt").write_text("important\n")
        return real(result, folder)

    monkeypatch.setattr(drake_afc.simulation, "write_outputs", write_outputs_while_someone_writes)
    assert main(_short_run(out)) == 2
    assert re.match(r"drake-afc: invalid output folder: --out .*race holds files that are not a drake-afc run's "
                    r"\(notes\.txt\) by the end of the run, so it was not replaced", capsys.readouterr().err)
    assert (out / "notes.txt").read_text() == "important\n" and sorted(p.name for p in tmp_path.iterdir()) == ["race"]


def test_only_a_dead_runs_partial_folders_are_removed(tmp_path):
    """A killed run's partial folder (its owner file, its process gone) is removed by the next run into the folder;
    a user's folder of a similar name stays."""
    mine = tmp_path / ".out.partial-mybackup"
    mine.mkdir()
    (mine / "data.txt").write_text("mine\n")
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    killed = tmp_path / f".out.partial-{int(gone.stdout)}"
    killed.mkdir()
    (killed / PARTIAL_OWNER).write_text("1\n")
    assert main(_short_run(tmp_path / "out")) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.partial-mybackup", "out"]
    assert (mine / "data.txt").read_text() == "mine\n"


def test_a_stop_that_comes_as_the_folder_is_put_in_place_reports_the_complete_run(tmp_path, monkeypatch, capsys):
    """SIGINT right after the new folder replaced the old one: the run is complete, and says so (exit 0)."""
    out = tmp_path / "out"
    real = os.rename

    def rename_then_ctrl_c(source, target):
        real(source, target)
        if ".out.partial-" in str(source):
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(os, "rename", rename_then_ctrl_c)
    assert main(_short_run(out)) == 0
    assert capsys.readouterr().err == f"drake-afc: SIGINT came after the run was complete: outputs in {out}\n"
    assert verified_marker(out) is not None and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_folder_that_cannot_be_replaced_is_refused_before_the_run(tmp_path, monkeypatch, capsys):
    """A mount point or an immutable folder cannot be renamed: refused (exit 2) before anything is simulated,
    nothing left beside it."""
    import drake_afc.simulation

    out = tmp_path / "out"
    assert main(_short_run(out)) == 0
    marker = verified_marker(out)
    real = os.rename

    def busy(source, target):
        if Path(source) == out:
            raise OSError(errno.EBUSY, os.strerror(errno.EBUSY))
        real(source, target)

    def not_simulated(*args):
        raise AssertionError("simulated")

    monkeypatch.setattr(os, "rename", busy)
    monkeypatch.setattr(drake_afc.simulation, "_simulate", not_simulated)
    assert main(_short_run(out)) == 2
    assert re.match(r"drake-afc: invalid output folder: --out .*out cannot be replaced \(Device or resource busy\)",
                    capsys.readouterr().err)
    assert verified_marker(out) == marker and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def _sweep_file(tmp_path: Path, overrides=()) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(f"base: {PAPER}\noverrides: {SHORT + ['output.record_replay=false', 'simulation_duration=0.05']}"
                    f"\ngrid: {{surface.stiffness: [300, 1000]}}\n")
    return path


def test_a_sweep_whose_every_case_failed_exits_1(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["sweep", str(_sweep_file(tmp_path)), "--out", str(out), "--workers", "1", "--quiet",
            "--set", "max_wall_time=1e-4"]
    assert main(argv) == 1
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("drake-afc: sweep failed: every case failed (2 of 2; the first: "
                                                   "RuntimeError: "), lines
    assert "wall-time budget" in lines[0] and (out / "results.csv").read_text().count(",failed,") == 2


def test_a_scheduler_that_never_answers_is_refused_in_seconds(tmp_path, monkeypatch, capsys):
    """A TCP listener that accepts and never speaks Dask (silent for > 300 s): refused within
    SCHEDULER_TIMEOUT, leaving neither the sweep folder nor its cases/."""
    import socket
    import threading

    import drake_afc.sweep

    monkeypatch.setattr(drake_afc.sweep, "SCHEDULER_TIMEOUT", 1.0)
    listener = socket.create_server(("127.0.0.1", 0))
    accepted = []
    threading.Thread(target=lambda: accepted.append(listener.accept()), daemon=True).start()
    out = tmp_path / "new" / "out"
    start = time.monotonic()
    argv = ["sweep", str(_sweep_file(tmp_path)), "--out", str(out), "--quiet",
            "--scheduler", f"tcp://127.0.0.1:{listener.getsockname()[1]}"]
    try:
        assert main(argv) == 2
    finally:
        listener.close()
    assert time.monotonic() - start < 10.0
    assert re.match(r"drake-afc: invalid sweep: --scheduler tcp://127\.0\.0\.1:\d+: no Dask scheduler answered "
                    r"within 1 s", capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.yaml"]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_a_stop_while_the_local_cluster_starts_ends_the_sweep(tmp_path, monkeypatch, capfd, signum):
    """Ctrl-C (or SIGTERM) while the local workers start (SIGINT was lost there, and every case ran; a
    SIGTERM printed distributed's tracebacks): one line, 130 (143), no case run."""
    import dask.distributed

    class StoppedWhileStarting(dask.distributed.LocalCluster):
        def __init__(self, *args, **kwargs):
            os.kill(os.getpid(), signum)
            time.sleep(0.05)  # the handler would have run by now
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(dask.distributed, "LocalCluster", StoppedWhileStarting)
    out = tmp_path / "out"
    assert main(["sweep", str(_sweep_file(tmp_path)), "--out", str(out), "--workers", "1", "--quiet"]) == 128 + signum
    assert capfd.readouterr().err.splitlines() == [
        "drake-afc: interrupted" if signum == signal.SIGINT else "drake-afc: terminated (SIGTERM)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.yaml"]  # no case, no empty folder made for one
