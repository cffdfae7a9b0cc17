"""The sweep engine on a real Dask LocalCluster: tidy table, failures recorded, resumable."""

import csv
import json

import pytest

from drake_afc.run_folder import write_marker
from drake_afc.sweep import (
    SweepError,
    code_fingerprint,
    load_sweep,
    run_case,
    run_sweep,
)

SWEEP = """
base: {base}
# The reference controller: the cheapest case that runs the whole sweep path (the controller is not what is tested)
overrides: ["output.record_replay=false", "simulation_duration=0.05", "controller=!ReferenceImpedance {{}}"]
grid:
  surface.stiffness: [300, 1000]
  robot.payload_mass: [0.0]
random:
  samples: 1
  seed: 3
  fields:
    robot.payload_mass: {{uniform: [0.0, 3.0]}}
cases:
  - name: broken_integrator
    set: ["max_wall_time=1e-4"]
"""


@pytest.fixture()
def sweep_file(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP.format(base="/".join([str(__import__("pathlib").Path.cwd()), "diagrams/paper_fig3.yaml"])))
    return path


def _read(path):
    with path.open() as stream:
        return list(csv.DictReader(stream))


def test_four_cases_on_two_workers_failure_recorded_and_resume(sweep_file, tmp_path):
    sweep = load_sweep(sweep_file)
    assert [c.name for c in sweep.cases][:2] == ["stiffness=300__payload_mass=0.0", "stiffness=1000__payload_mass=0.0"]
    assert len(sweep.cases) == 4
    out = tmp_path / "out"
    rows = run_sweep(sweep, out, workers=2, quiet=True)
    table = _read(out / "results.csv")
    assert len(table) == 4 and [r["case"] for r in table] == [c.name for c in sweep.cases]
    status = {r["case"]: r["status"] for r in table}
    assert status["broken_integrator"] == "failed"
    # a run-time failure (an unknown integrator name is now rejected when the sweep loads)
    assert "wall-time budget" in {r["case"]: r["error"] for r in table}["broken_integrator"]
    assert (out / "cases" / "broken_integrator" / "error.txt").is_file()
    ok = [r for r in table if r["status"] == "ok"]
    assert len(ok) == 3 and all(float(r["simulation_duration_s"]) == 0.05 for r in ok)
    assert {r["surface.stiffness"] for r in ok} >= {"300", "1000"}
    assert 0.0 <= float(table[2]["robot.payload_mass"]) <= 3.0
    first_walls = {r["case"]: r["wall_time_s"] for r in rows}

    # One re-run checks every resume rule, a case each (the checks ran as three re-runs before):
    # - a result from other defaults (here: a stored resolved scenario that differs) is re-run, not reused;
    scenario_changed, code_changed, finished = (out / "cases" / case.name for case in sweep.cases[:3])
    record_file = scenario_changed / "case.json"
    record = json.loads(record_file.read_text())
    assert "surface:" in record["scenario"]
    record["scenario"] = record["scenario"].replace("surface:", "surface:\n  # older defaults", 1)
    record_file.write_text(json.dumps(record))
    # - and so is a result from other code (another fingerprint of the sources and models);
    record_file = code_changed / "case.json"
    record = json.loads(record_file.read_text())
    assert record["code"] == code_fingerprint() and len(record["code"]) == 64
    record["code"] = "0" * 64
    record_file.write_text(json.dumps(record))
    for case in (scenario_changed, code_changed):  # as that code would have written them: complete and intact
        write_marker(case, "ok")
    # - a finished case with the same inputs is skipped (same metrics, untouched files); the failed one is retried.
    stamps = {case: (case / "metrics.json").stat().st_mtime_ns for case in (scenario_changed, code_changed, finished)}
    error_stamp = (out / "cases" / "broken_integrator" / "error.txt").stat().st_mtime_ns
    again = run_sweep(sweep, out, workers=2, quiet=True)
    assert (finished / "metrics.json").stat().st_mtime_ns == stamps[finished]
    assert again[2]["case"] == finished.name and again[2]["wall_time_s"] == first_walls[finished.name]
    for case in (scenario_changed, code_changed):
        assert (case / "metrics.json").stat().st_mtime_ns != stamps[case]
        assert json.loads((case / "case.json").read_text())["code"] == code_fingerprint()
    assert (out / "cases" / "broken_integrator" / "error.txt").stat().st_mtime_ns != error_stamp
    assert [r["status"] for r in again] == ["ok", "ok", "ok", "failed"]
    assert len(_read(out / "results.csv")) == 4


def test_malformed_sweeps_are_rejected(tmp_path, sweep_file):
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: nothere.yaml\ngrid: {surface.stiffness: [1]}\n")
    with pytest.raises(SweepError):
        load_sweep(bad)
    bad.write_text(sweep_file.read_text().replace("surface.stiffness: [300, 1000]", "surface.stiffness: [-3]"))
    with pytest.raises(SweepError, match="surface.stiffness"):
        load_sweep(bad)
    bad.write_text(sweep_file.read_text() + "\nextra: 1\n")
    with pytest.raises(SweepError, match="unknown keys"):
        load_sweep(bad)


def test_matrix_is_the_product_of_named_groups(tmp_path):
    path = tmp_path / "matrix.yaml"
    path.write_text(f"""
base: {__import__("pathlib").Path.cwd()}/diagrams/paper_fig3.yaml
matrix:
  controller:
    reference: ["controller=!ReferenceImpedance {{force_mode: track}}"]
    idc: ["controller=!JointInverseDynamics {{}}"]
  condition:
    nominal: []
    payload_2kg: ["robot.payload_mass=2"]
""")
    sweep = load_sweep(path)
    assert [c.name for c in sweep.cases] == ["reference__nominal", "reference__payload_2kg", "idc__nominal",
                                             "idc__payload_2kg"]
    case = sweep.cases[3]
    assert case.overrides == ("controller=!JointInverseDynamics {}", "robot.payload_mass=2")
    assert dict(case.fields) == {"controller": "idc", "condition": "payload_2kg"}


def test_result_row_keeps_the_matrix_labels_over_metrics_of_the_same_name():
    from types import SimpleNamespace

    from drake_afc.sweep import result_row

    case = SimpleNamespace(name="adaptive__nominal", fields=(("controller", "adaptive"), ("condition", "nominal")))
    row = result_row(case, {"status": "ok", "error": "", "metrics": {"controller": "AdaptiveFuzzy",
                                                                      "integrator": {"steps": 5}}})
    assert row["controller"] == "adaptive" and row["controller_metric"] == "AdaptiveFuzzy"
    assert row["condition"] == "nominal" and row["integrator.steps"] == 5


def test_a_rerun_case_drops_the_outcome_of_the_run_before(tmp_path):
    """A failed re-run replaces the case's earlier folder whole: the old metrics.json, which the resume check would
    take for this run's result, is not left beside its error."""
    case_dir = tmp_path / "out" / "cases" / "case"
    case_dir.mkdir(parents=True)
    (case_dir / "metrics.json").write_text("{}")
    write_marker(case_dir, "ok")
    outcome = run_case("diagrams/paper_fig3.yaml", ["simulation_duration=0.05", "output.record_replay=false",
                                                    "max_wall_time=1e-4"], str(case_dir))  # fails at run time
    assert outcome["status"] == "failed"
    assert not (case_dir / "metrics.json").exists() and (case_dir / "error.txt").is_file()


def test_set_overrides_join_the_common_ones_and_a_case_keeps_its_own(sweep_file):
    """``drake-afc sweep --set``: every case gets the override, after the file's common ones; a case's own override
    of the same field still wins (a swept field keeps its values)."""
    from drake_afc.scenario import load_scenario

    sweep = load_sweep(sweep_file, ["control_period=0.001", "surface.stiffness=5000"])
    assert sweep.overrides[-2:] == ["control_period=0.001", "surface.stiffness=5000"]
    scenarios = {case.name: load_scenario(sweep.base, sweep.overrides + list(case.overrides)) for case in sweep.cases}
    assert all(s.control_period == 0.001 for s in scenarios.values())
    stiffness = {name: s.surface.stiffness for name, s in scenarios.items()}
    assert sorted(stiffness.values()) == [300.0, 1000.0, 5000.0, 5000.0]  # two grid cases keep theirs
    with pytest.raises(SweepError, match="control_period"):
        load_sweep(sweep_file, ["control_period=-1"])


def test_case_patterns_keep_only_the_matching_cases_in_the_sweeps_order(sweep_file):
    """``drake-afc sweep --case``: the cases whose name matches a pattern (shell-style), in the file's order; a
    pattern that matches none is an error naming it (a typo must not run an empty or a whole sweep)."""
    names = [case.name for case in load_sweep(sweep_file).cases]
    picked = load_sweep(sweep_file, case_patterns=[names[-1], names[0]]).cases
    assert [case.name for case in picked] == [names[0], names[-1]]
    assert [case.name for case in load_sweep(sweep_file, case_patterns=["*"]).cases] == names
    with pytest.raises(SweepError, match=r"--case 'no_such_case' matches none of its 4 cases"):
        load_sweep(sweep_file, case_patterns=["no_such_case"])
    study = load_sweep("diagrams/generalisation_test.yaml", case_patterns=["*task_14"])
    assert [case.name for case in study.cases] == ["model_free__task_14"]
