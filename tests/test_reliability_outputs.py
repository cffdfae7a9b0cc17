"""What a run leaves (issue 21): strict JSON, a completion marker, nothing beside its folder, a lock against a
second run, nothing new after a failure, a sweep resume that re-runs damaged cases; clean stops and a valid
probe at every tool length."""

import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drake_afc.cli import main
from drake_afc.scenario import load_scenario
from drake_afc.run_folder import COMPLETE_MARKER, folder_lock, verified_marker, write_marker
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
    rows = run_sweep(sweep, out, workers=1, quiet=True)  # the code before issue 21 stopped with BadZipFile here
    assert [row["status"] for row in rows] == ["failed", "ok", "ok"]
    assert "no complete.json that verifies them" in rows[0]["error"]
    assert (truncated / "timeseries.npz").read_bytes() == data[:len(data) // 2]  # left as it was
    assert (intact / COMPLETE_MARKER).stat().st_mtime_ns == stamps[intact]  # skipped
    assert (garbled / COMPLETE_MARKER).stat().st_mtime_ns != stamps[garbled] and verified_marker(garbled) is not None
    assert json.loads((garbled / "case.json").read_text())["overrides"]


def test_a_diverging_fixed_step_run_ends_in_the_non_finite_stop():
    """Explicit Euler on a 1e7 N/m contact: |qdot| overflows inside a step, and the adaptive law's finite-difference
    step |qdot|^-1 becomes 0 (a ZeroDivisionError before issue 21)."""
    scenario = load_scenario(PAPER, ["simulation_duration=0.4", "simulator.integration_scheme=explicit_euler",
                                     "simulator.use_error_control=false", "output.record_replay=false",
                                     "surface.stiffness=1e7", "trajectory.contact_time=0.2", "trajectory.descent=0.01"])
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(
            RuntimeError, match=r"non-finite value at t = 0\.\d+ s in controller: controller raised ZeroDivisionError"):
        simulate(scenario)


@pytest.mark.parametrize("length", [0.02, 0.022, 1.0])
def test_the_probe_is_a_valid_rigid_body_at_every_tool_length(length, caplog):
    from drake_afc.plant_builder import build_nominal_plant

    with caplog.at_level(logging.WARNING, logger="drake"):
        plant = build_nominal_plant(tool_length=length)
    assert "invalid inertia" not in caplog.text  # Drake replaced the probe's inertia before issue 21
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
