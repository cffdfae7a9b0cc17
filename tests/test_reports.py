"""The report generators in tools/: robustness comparison (docs/robustness.md) on a small synthetic sweep."""

import csv
import functools
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def report():
    return _load("robustness_report")


def _row(controller, condition, status="ok", **metrics):
    return {"case": f"{controller}__{condition}", "controller": controller, "condition": condition,
            "status": status, "error": "" if status == "ok" else "RuntimeError: boom", **metrics}


def test_comparison_marks_wins_losses_and_failures(report):
    rows = [
        _row("adaptive_fuzzy", "nominal", position_error_rms_last_second_before_contact_m="1e-5",
             force_settling_time_s="0.30", force_error_final_n="-0.001", max_joint_velocity_ratio="0.9"),
        _row("oracle", "nominal", position_error_rms_last_second_before_contact_m="2e-5",
             force_settling_time_s="0.20", force_error_final_n="0.002", max_joint_velocity_ratio="0.95"),
        _row("adaptive_fuzzy", "payload", status="failed"),
        _row("oracle", "payload", position_error_rms_last_second_before_contact_m="3e-3",
             force_settling_time_s="0.5", force_error_final_n="0.1", max_joint_velocity_ratio="1.0"),
    ]
    table = {(r["controller"], r["condition"]): r for r in rows}
    lines = report.comparison(table, ["adaptive_fuzzy", "oracle"], ["nominal", "payload"])
    nominal = next(line for line in lines if line.startswith("| nominal"))
    cells = [c.strip() for c in nominal.strip("|").split("|")][1:]
    assert cells[0].startswith("0.010 mm / 0.020 mm (oracle) ✔")  # RMS e_p: adaptive best
    assert cells[1].endswith("✘")  # settling: oracle faster by more than 5 %
    assert cells[2].endswith("✔") and cells[3].endswith("✔")
    payload = next(line for line in lines if line.startswith("| payload"))
    assert payload.count("✘") == 4  # a failed case loses everywhere
    assert "Tally: 3 ✔, 5 ✘." in lines


def test_report_main_writes_tables_and_plots(report, tmp_path):
    rows = [_row(c, k, position_error_rms_last_second_before_contact_m="1e-4", force_settling_time_s="0.3",
                 force_error_final_n="0.01", max_joint_velocity_ratio="0.5", max_torque_ratio="0.4",
                 force_overshoot_n="0.0", stiffness_estimate_final_n_per_m="300",
                 joint2_velocity_max_after_1s_rad_per_s="0.01", wall_time_s="40")
            for c in ("adaptive_fuzzy", "oracle") for k in ("nominal", "Ke_1000")]
    rows.append(_row("oracle", "Ke_100", status="failed"))
    (tmp_path / "sweep").mkdir()
    with (tmp_path / "sweep" / "results.csv").open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=sorted({k for r in rows for k in r}))
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "docs" / "robustness.md"
    out.parent.mkdir()
    report.main([str(tmp_path / "sweep"), "--out", str(out)])
    text = out.read_text()
    assert "Where `adaptive_fuzzy` wins and loses" in text and "`oracle__Ke_100`: RuntimeError: boom" in text
    assert (out.parent / "robustness" / "max_torque_ratio.png").is_file()
    # the same study sampled (drake-afc sweep --set control_period=0.001): its own title, commands and figure folder
    sampled = out.parent / "robustness_1khz.md"
    report.main([str(tmp_path / "sweep"), "--set", "control_period=0.001", "--out", str(sampled)])
    text = sampled.read_text()
    assert text.startswith("# Robustness: the adaptive fuzzy controller against standard controllers, sampled at 1 ms")
    assert "drake-afc sweep diagrams/robustness.yaml --set control_period=0.001 --out" in text
    assert "(robustness_1khz/max_torque_ratio.png)" in text
    assert (out.parent / "robustness_1khz" / "max_torque_ratio.png").is_file()


@functools.lru_cache(maxsize=1)
def _continuous_study():
    """diagrams/generalisation.yaml, loaded once (every case is validated: a few seconds) for the tests below that
    compare the other studies with it."""
    from drake_afc.sweep import load_sweep

    return load_sweep(Path(__file__).resolve().parents[1] / "diagrams" / "generalisation.yaml")


def test_the_1khz_generalisation_study_is_the_continuous_one_sampled(monkeypatch):
    """diagrams/generalisation_1khz.yaml (tools/generalisation_cases.py --control-period 0.001) runs the same tasks
    and controller settings as diagrams/generalisation.yaml, with control_period added and nothing else."""
    from drake_afc.sweep import load_sweep

    monkeypatch.syspath_prepend(str(TOOLS))  # the report imports its sibling generalisation_cases
    diagrams = Path(__file__).resolve().parents[1] / "diagrams"
    continuous, sampled = _continuous_study(), load_sweep(diagrams / "generalisation_1khz.yaml")
    assert sampled.base == continuous.base
    assert sampled.overrides == continuous.overrides + ["control_period=0.001"]
    by_name = {case.name: case.overrides for case in continuous.cases}
    assert len(sampled.cases) == 72 and all(by_name[case.name] == case.overrides for case in sampled.cases)
    report = _load("generalisation_report")
    assert report.control_period(diagrams / "generalisation_1khz.yaml") == 0.001
    assert report.control_period(diagrams / "generalisation.yaml") is None


@pytest.mark.parametrize("milliseconds", [2, 4])
def test_the_longer_tick_generalisation_studies_are_the_continuous_one_sampled(monkeypatch, milliseconds):
    """diagrams/generalisation_{2,4}ms.yaml: the same tasks with the two adaptive controllers, control_period added
    and the log sampled no faster than the tick (no log sample between two ticks)."""
    from drake_afc.sweep import load_sweep

    monkeypatch.syspath_prepend(str(TOOLS))
    diagrams = Path(__file__).resolve().parents[1] / "diagrams"
    name = f"generalisation_{milliseconds}ms.yaml"
    continuous, sampled = _continuous_study(), load_sweep(diagrams / name)
    period = f"{milliseconds * 1e-3:g}"
    log = [f"output.log_period={period}"] if milliseconds > 2 else []  # the default log period is 2 ms
    assert sampled.overrides == continuous.overrides + [f"control_period={period}"] + log
    by_name = {case.name: case.overrides for case in continuous.cases}
    assert len(sampled.cases) == 48 and all(by_name[case.name] == case.overrides for case in sampled.cases)
    assert {case.name.split("__")[0] for case in sampled.cases} == {"model_free", "nominal_prior"}
    assert _load("generalisation_report").control_period(diagrams / name) == milliseconds * 1e-3


def test_the_slide_generalisation_study_is_the_continuous_one_with_a_slide_per_task(monkeypatch):
    """diagrams/generalisation_slide_1khz.yaml: the same tasks, each with an 8 cm slide in its surface plane, the
    slide's timing and a longer horizon in common, sampled at 1 kHz; the report reads the slide from the file."""
    from drake_afc.sweep import load_sweep

    monkeypatch.syspath_prepend(str(TOOLS))
    diagrams = Path(__file__).resolve().parents[1] / "diagrams"
    continuous = _continuous_study()
    slide = load_sweep(diagrams / "generalisation_slide_1khz.yaml")
    expected = [o if not o.startswith("simulation_duration=") else "simulation_duration=4.5"
                for o in continuous.overrides]
    assert slide.overrides == expected + ["trajectory.slide_delay=0.5", "trajectory.slide_duration=1.5",
                                          "control_period=0.001"]
    by_name = {case.name: case.overrides for case in continuous.cases}
    assert len(slide.cases) == 48
    for case in slide.cases:
        *rest, last = case.overrides
        assert tuple(rest) == tuple(by_name[case.name]) and last.startswith("trajectory.slide=")
        vector = np.array(json.loads(last.split("=", 1)[1]))
        normal = np.array(json.loads(next(o for o in rest if o.startswith("surface.normal=")).split("=", 1)[1]))
        assert np.linalg.norm(vector) == pytest.approx(0.08, abs=1e-5) and abs(vector @ normal) < 1e-5
    report = _load("generalisation_report")
    assert report.common_override(diagrams / "generalisation_slide_1khz.yaml", "trajectory.slide_duration") == "1.5"


def test_the_robustness_report_judges_every_contact_by_f3_and_the_overshoot(report):
    contact = {"first_contact_time_s": "3.0", "desired_force_n": "5.0"}
    rows = [_row("adaptive_fuzzy", "nominal", force_settling_time_s="0.3", force_overshoot_n="0.5", **contact),
            _row("oracle", "nominal", force_settling_time_s="0.3", force_overshoot_n="0.6", **contact),
            _row("adaptive_fuzzy", "payload", force_settling_time_s="0.6", force_overshoot_n="0.6", **contact),
            _row("oracle", "payload", status="failed"),
            _row("adaptive_fuzzy", "no_contact", first_contact_time_s="", desired_force_n="5.0")]
    table = {(r["controller"], r["condition"]): r for r in rows}
    lines = report.contact_criteria(table, ["adaptive_fuzzy", "oracle"], ["nominal", "payload", "no_contact"])
    assert "| nominal | ✔ | F7 |" in lines and "| payload | F3 F7 | failed |" in lines
    assert "| no_contact | — | — |" in lines
    assert "Both met: `adaptive_fuzzy` 1 of 3, `oracle` 0 of 3." in lines


def test_the_generalisation_report_judges_f5_against_the_plan_and_the_overshoot(monkeypatch):
    monkeypatch.syspath_prepend(str(TOOLS))
    criteria = {key: check for key, _, check in _load("generalisation_report").CRITERIA}
    # F5: the excess over the planned yardstick, whatever the measured one excuses
    excused = {"joint2_velocity_excess_max_after_1s_rad_per_s": "0.0",
               "joint2_velocity_excess_over_plan_max_after_1s_rad_per_s": "0.05"}
    assert criteria["F5"](excused, 2.0) is False
    assert criteria["F5"]({**excused, "joint2_velocity_excess_over_plan_max_after_1s_rad_per_s": "0.01"}, 2.0)
    # F7: F_d + max(10 % F_d, 0.2 N)
    for overshoot, desired, ok in (("0.5", "5.0", True), ("0.6", "5.0", False), ("0.2", "1.0", True),
                                   ("0.25", "1.0", False)):
        assert criteria["F7"]({"force_overshoot_n": overshoot, "desired_force_n": desired}, 2.0) is ok
    assert criteria["F7"]({"force_overshoot_n": "", "desired_force_n": "5.0"}, 2.0) is False  # no contact


def test_the_paper_table_marks_the_overshoot():
    claims = _load("paper_report").claims({"force_overshoot_n": 0.0, "desired_force_n": 5.0})
    assert claims[-1] == "0.00 N over F_d (allowed 0.50 N) ✔"
    assert _load("paper_report").claims({"force_overshoot_n": 0.7, "desired_force_n": 5.0})[-1].endswith("✘")


def test_the_wrist_passage_sample_is_drawn_by_the_wrist_and_walked_below_the_guards_band(monkeypatch):
    """diagrams/generalisation_passages.yaml (tools/generalisation_cases.py --singular-passages): every start has
    q6 within WRIST_BAND of 0 and a walked path below SINGULAR_PASSAGE (the generator's comments record it); the
    report lists the runs that passed below it."""
    from drake_afc.sweep import load_sweep

    monkeypatch.syspath_prepend(str(TOOLS))
    cases = _load("generalisation_cases")
    path = Path(__file__).resolve().parents[1] / "diagrams" / "generalisation_passages.yaml"
    sweep = load_sweep(path)
    walked = [float(line.rsplit(":", 1)[1]) for line in path.read_text().splitlines()
              if "along the walked path" in line]
    assert len(walked) == 24 and max(walked) < cases.SINGULAR_PASSAGE
    for case in sweep.cases:
        q = json.loads(next(o for o in case.overrides if o.startswith("robot.initial_joint_positions_deg=")).split(
            "=", 1)[1])
        assert abs(q[cases.WRIST]) <= cases.WRIST_BAND
    report = _load("generalisation_report")
    assert report.singular_passages(path) and not report.singular_passages(
        path.parent / "generalisation.yaml")
    row = {"status": "ok", "manipulability_min": "0.0012", "max_joint_velocity_ratio": "0.93"}
    lines = report.passages(["model_free"], ["task_00", "task_01"],
                            {("model_free", "task_00"): (row, {"F6": True, "F1": False}),
                             ("model_free", "task_01"): ({**row, "manipulability_min": "0.01"}, {"F6": True})})
    assert "- `model_free`: 1 run, 1 within the velocity limits: task_00 (w 0.00120, peak 0.93× the limits: F1)" in lines


def test_the_test_sample_is_the_studys_distribution_with_a_seed_no_default_was_set_on(monkeypatch):
    """diagrams/generalisation_test.yaml: the training study's draw (its filters, its horizon, the model-free
    defaults) with another seed and 48 tasks; the report names it a test sample, the others not."""
    from drake_afc.sweep import load_sweep

    monkeypatch.syspath_prepend(str(TOOLS))
    diagrams = Path(__file__).resolve().parents[1] / "diagrams"
    report = _load("generalisation_report")
    test, training = diagrams / "generalisation_test.yaml", diagrams / "generalisation.yaml"
    assert report.sample_seed(training) == report.TRAINING_SEED and report.sample_seed(test) != report.TRAINING_SEED
    assert report.is_test_sample(test) and not report.is_test_sample(training)
    assert not report.is_test_sample(diagrams / "generalisation_passages.yaml")
    retired = diagrams / "generalisation_test_52052.yaml"  # a former test sample, a training score since
    assert report.sample_seed(retired) in report.RETIRED_TEST_SEEDS and not report.is_test_sample(retired)
    assert report.sample_seed(test) not in report.RETIRED_TEST_SEEDS
    sample, study = load_sweep(test), load_sweep(training)
    assert len(sample.cases) >= 48 and sample.overrides == study.overrides

    def starts(sweep):
        return {next(o for o in case.overrides if o.startswith("robot.initial_joint_positions_deg="))
                for case in sweep.cases}

    assert not starts(study) & starts(sample) and not starts(load_sweep(retired)) & starts(sample)


def test_the_contact_profile_finds_the_runs_own_f5_excess_and_contact(tmp_path):
    """tools/contact_profile.py on a short paper run: its first contact is the run's, its largest joint-2 excess over
    the plan's yardstick (F5's) the metric's where the window holds the metric's maximum, and every column one
    value per logged sample of the window."""
    from drake_afc.scenario import load_scenario
    from drake_afc.simulation import simulate

    profile_tool = _load("contact_profile")
    scenario = load_scenario("diagrams/paper_fig3.yaml", ["simulation_duration=3.4", "output.record_replay=false"])
    result = simulate(scenario, out_dir=tmp_path / "run", quiet=True)
    profile = profile_tool.contact_profile(tmp_path / "run", start=1.0, end=3.4)
    summary = profile["summary"]
    assert summary["first_contact_s"] == pytest.approx(result.metrics["first_contact_time_s"], abs=3e-3)
    assert summary["excess_max_rad_per_s"] == pytest.approx(
        result.metrics["joint2_velocity_excess_over_plan_max_after_1s_rad_per_s"], rel=1e-9, abs=1e-12)
    sizes = {name: values.size for name, values in profile.items() if name != "summary"}
    assert len(set(sizes.values())) == 1 and sizes["t"] > 100
