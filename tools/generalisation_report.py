"""Writes docs/generalisation.md from a generalisation sweep's results.csv (diagrams/generalisation.yaml).

Per case it checks the paper's claims F1-F6 (adapted to the task: contact at the task's t_c, K_e the task's)
and the robot's limits, then tabulates the pass rate per criterion and per controller and lists every failure.

    .venv/bin/drake-afc sweep diagrams/generalisation.yaml --out results/generalisation --workers 2
    .venv/bin/python tools/generalisation_report.py results/generalisation --out docs/generalisation.md
"""

from __future__ import annotations

import argparse
import csv
import math
import re
from pathlib import Path

import numpy as np

from drake_afc.scenario_plan import nominal_plan_for
from drake_afc.metrics import paper_errors_at, within_overshoot
from drake_afc.plant_builder import build_nominal_plant
from drake_afc.scenario import load_scenario
from drake_afc.sweep import load_sweep
from drake_afc.systems.fuzzy_adaptive_controller_config import (
    WORKING_CORRECTION_DEADLINE,
    WORKING_CORRECTION_HOLD_SLOWDOWN,
)

from generalisation_cases import (
    BEYOND_MIN_MANIPULABILITY,
    MAX_FASTEST_CORRECTION,
    MIN_MANIPULABILITY,
    SINGULAR_PASSAGE,
    WRIST_BAND,
)
from generalisation_cases import fastest_correction as task_fastest_correction  # tools/, beside this script
from generalisation_cases import hold_slowdown as task_hold_slowdown


def _number(row: dict, key: str):
    text = row.get(key, "")
    if text in ("", "None", "null"):
        return None
    value = float(text)
    return value if math.isfinite(value) else None


def _contact_time(out_dir: Path, case: str) -> float:
    """The task's planned contact time t_c (s), from the case's resolved scenario."""
    return float(load_scenario(out_dir / "cases" / case / "scenario.yaml").trajectory.contact_time)


_PER_TASK = {}  # (function, task) -> value


def _per_task(out_dir: Path, case: str, function) -> float:
    """``function(nominal plant, q(0), scenario)`` of the case's task (from tools/generalisation_cases), once per
    task."""
    task = case.split("__", 1)[1]
    if (function, task) not in _PER_TASK:
        scenario = load_scenario(out_dir / "cases" / case / "scenario.yaml")
        q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
        plant = build_nominal_plant(scenario.robot.model, scenario.robot.tool_length)
        _PER_TASK[function, task] = function(plant, q0, scenario)
    return _PER_TASK[function, task]


def fastest_correction(out_dir: Path, case: str) -> float:
    """drake_afc.correction.fastest_correction_time of the case's task (s)."""
    return _per_task(out_dir, case, task_fastest_correction)


def hold_slowdown(out_dir: Path, case: str) -> float:
    """drake_afc.correction.correction_hold_slowdown of the case's task."""
    return _per_task(out_dir, case, task_hold_slowdown)


def paper_errors_at_1s(out_dir: Path, case: str) -> tuple[float, float]:
    """(e_p (m), e_o (rad)) at 1 s against the task's plan without its initial-error correction (the yardstick of
    F1, as drake_afc.metrics.paper_errors_at), from the case's log and scenario."""
    scenario = load_scenario(out_dir / "cases" / case / "scenario.yaml")
    q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
    plan = nominal_plan_for(scenario, build_nominal_plant(scenario.robot.model, scenario.robot.tool_length), q0)
    with np.load(out_dir / "cases" / case / "timeseries.npz") as ts:
        return paper_errors_at(plan, ts["task_pose/t"], ts["task_pose"], 1.0)


# (key, title, check(row, t_c) -> bool | None)
CRITERIA = [
    ("F1", "e_p < 1 mm and e_o < 0.01 rad at 1 s (against the plan without its correction)",
     lambda r, tc: _both(_number(r, "position_error_at_1s_m"), _number(r, "orientation_error_at_1s_rad"),
                         lambda p, o: p < 1e-3 and o < 0.01)),
    ("F2", "first contact within t_c ± 0.1 s",
     lambda r, tc: None if _number(r, "first_contact_time_s") is None
     else abs(_number(r, "first_contact_time_s") - tc) <= 0.1),
    ("F3", "force within 5 % of F_d by 0.5 s after contact",
     lambda r, tc: _number(r, "force_settling_time_s") is not None and _number(r, "force_settling_time_s") <= 0.5),
    ("F4", "K̂_e within 1 % of K_e at the end",
     lambda r, tc: _both(_number(r, "stiffness_estimate_final_n_per_m"), _number(r, "true_stiffness_n_per_m"),
                         lambda k, K: abs(k - K) <= 0.01 * K)),
    ("F5", "abs(q̇₂) after 1 s within 0.02 rad/s of the least that a self-motion within the controller's joint "
           "speed bound leaves of the planned task motion (the paper's q̇₂ < 0.02 wherever the null space can hold "
           "joint 2; the planned motion: the nominal plan's task velocity plus the force loop's shift of it along the "
           "normal clipped to its approach speed bound, `drake_afc.metrics.planned_task_velocity`; the bound: "
           "`speed_governor.fraction` × the velocity limits for the adaptive controllers and the oracle, the "
           "limits themselves for the reference; `drake_afc.metrics.hold_speed_limit_fraction`)",
     lambda r, tc: _both(_number(r, "joint2_velocity_excess_over_plan_max_after_1s_rad_per_s"), 0.0,
                         lambda v, _: v < 0.02)),
    ("F6", "every joint within its velocity limit",
     lambda r, tc: _both(_number(r, "max_joint_velocity_ratio"), 0.0, lambda v, _: v <= 1.0)),
    ("F7", "no force overshoot: the peak force after contact at most F_d + max(10 % F_d, 0.2 N) "
           "(`drake_afc.metrics.within_overshoot`)",
     lambda r, tc: bool(within_overshoot(_number(r, "force_overshoot_n"), _number(r, "desired_force_n")))),
    ("τ", "no commanded torque above its effort limit",
     lambda r, tc: _both(_number(r, "max_torque_ratio"), 0.0, lambda v, _: v <= 1.0)),
]
REPORTED = [("force_overshoot_n", "force overshoot (N)", "{:.2f}"),
            ("stiffness_error_final_n_per_m", "K̂_e - K_e at the end (N/m)", "{:+.1f}"),
            ("max_joint_velocity_ratio", "peak joint speed / limit", "{:.2f}"),
            ("max_torque_ratio", "peak torque / limit", "{:.2f}"),
            ("joint2_velocity_max_after_1s_rad_per_s", "max abs(q̇₂) after 1 s (rad/s)", "{:.3f}"),
            ("joint2_planned_unavoidable_velocity_max_after_1s_rad_per_s",
             "max after 1 s of the joint-2 speed that no self-motion within the controller's joint speed bound "
             "removes from the planned task motion (rad/s; F5's yardstick)",
             "{:.3f}"),
            ("joint2_unavoidable_velocity_max_after_1s_rad_per_s",
             "max after 1 s of the joint-2 speed that no self-motion within the controller's joint speed bound "
             "removes from the measured task motion (rad/s; it moves with what the controller did)",
             "{:.3f}"),
            ("orientation_error_at_1s_rad", "e_o(1 s) (rad)", "{:.4f}"),
            ("manipulability_min", "the smallest manipulability of the run", "{:.4f}"),
            ("initial_error_correction_s", "T_c, the planned initial-error correction (s; F1 at 1 s needs T_c ≤ 1 s)",
             "{:.2f}"),
            ("fastest_correction_s", "the fastest the straight correction can be: every joint at its full limit, the "
             "self-motion as slow as it can make them, no ramps (s; `drake_afc.correction.fastest_correction_time`; "
             "above 1 s F1 is out of reach on this path)", "{:.2f}")]
SWEEP_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "generalisation.yaml"
TRAINING_SEED = 0  # the seed of diagrams/generalisation.yaml, the tasks the defaults were set on
# Samples drawn as test samples and scored once, whose misses a later change of the defaults was then designed on:
# training scores since (seed -> what was designed on them). A test sample's seed is none of these.
RETIRED_TEST_SEEDS = {
    52052: "the approach speed bound's cap on the held joint (`force_loop.approach_held_joint_speed`)",
}


def rejected_draws(sweep_file: Path = SWEEP_FILE) -> str:
    """The sample's rejected draws as the generator recorded them (its "# draws rejected:" line), or ""."""
    if not sweep_file.is_file():
        return ""
    for line in sweep_file.read_text().splitlines():
        if line.startswith("# draws rejected:"):
            return line.split(":", 1)[1].strip()
    return ""


def beyond_filters(sweep_file: Path = SWEEP_FILE) -> bool:
    """Whether the sample holds only tasks the study's filters reject (tools/generalisation_cases.py
    --beyond-filters, as the file's header records)."""
    return sweep_file.is_file() and "--beyond-filters" in sweep_file.read_text().split("\nbase:", 1)[0]


def sample_seed(sweep_file: Path = SWEEP_FILE) -> int | None:
    """The generator's seed of the sample (its header's ``--seed N``), or None if not recorded."""
    if not sweep_file.is_file():
        return None
    found = re.search(r"--seed (\d+)", sweep_file.read_text().split("\nbase:", 1)[0])
    return int(found.group(1)) if found else None


def is_test_sample(sweep_file: Path = SWEEP_FILE) -> bool:
    """Whether the sample is drawn from the study's distribution with a seed other than the training sample's and
    the retired test samples' (RETIRED_TEST_SEEDS)."""
    return (sample_seed(sweep_file) not in (None, TRAINING_SEED, *RETIRED_TEST_SEEDS)
            and not beyond_filters(sweep_file) and not singular_passages(sweep_file))


def singular_passages(sweep_file: Path = SWEEP_FILE) -> bool:
    """Whether the sample holds wrist passages (tools/generalisation_cases.py --singular-passages)."""
    return sweep_file.is_file() and "--singular-passages" in sweep_file.read_text().split("\nbase:", 1)[0]


def passages(controllers, tasks, table) -> list[str]:
    """Per controller, the runs whose path passed a manipulability below SINGULAR_PASSAGE (the metric
    manipulability_min) and the criteria they miss: what the joint limits do through singular passages."""
    lines = ["## Singular passages", "",
             f"Per controller, the runs whose smallest manipulability fell below {SINGULAR_PASSAGE:g} (the metric "
             "`manipulability_min`; the singularity guard's band ends there) and what they miss (✔: nothing):", ""]
    for c in controllers:
        rows = [(t, table[c, t]) for t in tasks if (c, t) in table and table[c, t][0]["status"] == "ok"
                and (_number(table[c, t][0], "manipulability_min") or 1.0) < SINGULAR_PASSAGE]
        within = sum(1 for _, (_, checks) in rows if checks.get("F6"))
        cells = [f"{t} (w {_number(row, 'manipulability_min'):.5f}, peak {_number(row, 'max_joint_velocity_ratio'):.2f}"
                 f"× the limits: {' '.join(k for k, v in checks.items() if not v) or '✔'})" for t, (row, checks) in rows]
        lines.append(f"- `{c}`: {len(rows)} run{'s' if len(rows) != 1 else ''}, {within} within the velocity limits"
                     + (": " + "; ".join(cells) if cells else ""))
    return lines + [""]


def _both(a, b, check):
    return None if a is None or b is None else bool(check(a, b))


def evaluate(out_dir: Path) -> tuple[list[str], list[str], dict]:
    """(controllers, tasks, {(controller, task): (row, {criterion: bool | None})}) of a finished sweep."""
    rows = list(csv.DictReader((out_dir / "results.csv").open()))
    table, controllers, tasks = {}, [], []
    for row in rows:
        controller, task = row["case"].split("__", 1)
        controllers += [controller] if controller not in controllers else []
        tasks += [task] if task not in tasks else []
        if row["status"] != "ok":
            table[controller, task] = (row, {key: False for key, _, _ in CRITERIA})
            continue
        tc = _contact_time(out_dir, row["case"])
        row = dict(row)
        row["position_error_at_1s_m"], row["orientation_error_at_1s_rad"] = paper_errors_at_1s(out_dir, row["case"])
        row["fastest_correction_s"] = str(fastest_correction(out_dir, row["case"]))
        table[controller, task] = (row, {key: check(row, tc) for key, _, check in CRITERIA})
    return controllers, tasks, table


def common_override(sweep_file: Path, key: str) -> str | None:
    """The value of the sweep's common override ``key=`` (the text after "="), or None."""
    for override in load_sweep(sweep_file).overrides:
        if override.startswith(key + "="):
            return override.split("=", 1)[1]
    return None


def control_period(sweep_file: Path) -> float | None:
    """The control tick (s) every case of the sweep runs at (its common override ``control_period=``), or None."""
    value = common_override(sweep_file, "control_period")
    return None if value is None else float(value)


# With a slide (tools/generalisation_cases.py --slide) the report adds these values of the metrics
SLIDE_REPORTED = [("slide_force_error_max_n", "largest force error while the tool slides, abs(f - F_d) (N)", "{:.3f}"),
                  ("slide_tangential_error_max_m", "largest tracking error in the surface plane while the tool "
                   "slides (mm)", "{:.3f}")]


def report(out_dir: Path, sweep_file: Path = SWEEP_FILE) -> str:
    controllers, tasks, table = evaluate(out_dir)
    period = control_period(sweep_file)
    title = "# Generalisation study" if period is None else f"# Generalisation study at a {period * 1e3:g} ms control tick"
    tick = ("" if period is None else f"Every case's controller is sampled at {period * 1e3:g} ms (`control_period`: "
            "the torque held between ticks, one normalised weight step per tick, docs/method.md (Sampled law)); the "
            "tasks are those of docs/generalisation.md, whose cases run the continuous loop. ")
    slide_duration = common_override(sweep_file, "trajectory.slide_duration")
    horizon = common_override(sweep_file, "simulation_duration") or "3.5"
    reported = REPORTED
    if slide_duration is not None:
        title += " with a slide along the surface"
        tick += (f"Each task's tool also slides along its surface, {common_override(sweep_file, 'trajectory.slide_delay')}"
                 f" s after the contact over {slide_duration} s, by the task's `trajectory.slide` (a seeded random "
                 "direction in the surface plane, `tools/generalisation_cases.py --slide`); the criteria are "
                 "unchanged, and the slide's force and tracking errors are under Measured values. ")
        reported = REPORTED + SLIDE_REPORTED
    postures = ("joint ranges with manipulability ≥ 0.02, the tool ≥ 0.3 m high and the plan within the arm's reach "
                "(Drake's InverseKinematics reaches its start, its end and the pressed point F_d / K_e beyond it) and "
                "an initial error that the velocity limits allow to be corrected within 1 s "
                "(`drake_afc.correction.fastest_correction_time` ≤ 1 s: beyond it no controller can meet F1), ")
    if beyond_filters(sweep_file):
        title += " beyond its filters"
        postures = ("joint ranges that the study's filters reject (`--beyond-filters`): a start with manipulability in "
                    f"[{BEYOND_MIN_MANIPULABILITY:g}, {MIN_MANIPULABILITY:g}) or an initial error that the velocity "
                    f"limits cannot correct within {MAX_FASTEST_CORRECTION:g} s "
                    f"(`drake_afc.correction.fastest_correction_time` > {MAX_FASTEST_CORRECTION:g} s: F1 is then out of "
                    "every controller's reach, "
                    "and F2 with it where the correction outlasts t_c), the tool ≥ 0.3 m high and the plan within "
                    "the arm's reach; ")
    if is_test_sample(sweep_file):
        title += f": a test sample (seed {sample_seed(sweep_file)}), no default set on it"
    if sample_seed(sweep_file) in RETIRED_TEST_SEEDS:
        title += f": a former test sample (seed {sample_seed(sweep_file)}), a training score since"
    if singular_passages(sweep_file):
        title += " through wrist passages"
        postures = ("joint ranges with the wrist joint q₆ drawn within "
                    f"{WRIST_BAND:g}° of its singularity q₆ = 0 (`--singular-passages`), manipulability ≥ "
                    f"{BEYOND_MIN_MANIPULABILITY:g} at q(0), the study's other filters, and a plan whose path, "
                    "walked as the defaults' reference moves (`generalisation_cases.path_manipulability`), passes a "
                    f"manipulability below {SINGULAR_PASSAGE:g}; ")
    lines = [title, "",
             tick + "Generated by `tools/generalisation_report.py` from `drake-afc sweep "
             f"diagrams/{sweep_file.name}` "
             f"({len(tasks)} seeded random tasks, seed {sample_seed(sweep_file)}, written by "
             "`tools/generalisation_cases.py`: start postures from the "
             + postures +
             f"draws rejected: {rejected_draws(sweep_file) or 'not recorded'}; K_e log-uniform in [100, 10 000] N/m, "
             "F_d in [2, 20] N, payload 0–3 kg, link masses ×0.7–1.3, the surface tilted up to 20°, the normalised "
             f"step; contact at t_c = 2 s, {horizon} s horizon). `model_free` is the AdaptiveFuzzy defaults (zero initial "
             "weights, `correction.null_motion: auto`); `nominal_prior` starts the estimators at the nominal model; "
             "`held_correction`, `weighted_correction` and `fast_correction` are `model_free` with a fixed self-motion "
             "during the initial-error correction: `correction.null_motion: none` (joint 2 held, the correction "
             "timed on Jbar), `speed_weighted` and `hold` (joint 2 held, the correction timed for the self-motion "
             "that leaves the joint speeds lowest, as fast as the limits allow); `oracle` is the same law with the "
             "exact nominal model; `reference` is Khatib's impedance controller with the nominal model. The nominal "
             "model never includes the payload or the mass errors.", "",
             "## Pass rate per criterion", "",
             "| criterion | " + " | ".join(f"`{c}`" for c in controllers) + " |",
             "|---|" + "---:|" * len(controllers)]
    for key, title, _ in CRITERIA:
        cells = []
        for c in controllers:
            results = [table[c, t][1][key] for t in tasks if (c, t) in table]
            cells.append(f"{sum(1 for r in results if r)}/{len(results)}")
        lines.append(f"| {key}: {title} | " + " | ".join(cells) + " |")
    cells = []
    for c in controllers:
        results = [all(v for v in table[c, t][1].values()) for t in tasks if (c, t) in table]
        cells.append(f"{sum(results)}/{len(results)}")
    lines += ["| **every criterion** | " + " | ".join(cells) + " |", ""]
    seed = sample_seed(sweep_file)
    if is_test_sample(sweep_file):
        lines += [f"This sample's seed ({seed}) is not the training sample's ({TRAINING_SEED}, "
                  "docs/generalisation.md): no default is set on its tasks, so it measures how the "
                  "defaults generalise.", ""]
    elif seed in RETIRED_TEST_SEEDS:
        lines += [f"This sample (seed {seed}) was a test sample, scored once; {RETIRED_TEST_SEEDS[seed]} was then "
                  "designed on its misses, so it is a training score now: the test sample is "
                  "docs/generalisation_test.md.", ""]
    lines += correction_choices(out_dir, controllers, tasks, table)
    lines += passages(controllers, tasks, table)
    lines += ["## Per task", "", "Each cell: the criteria a case misses (✔: none; `failed`: the run stopped).", "",
              "| task | " + " | ".join(f"`{c}`" for c in controllers) + " |", "|---|" + "---|" * len(controllers)]
    for t in tasks:
        cells = []
        for c in controllers:
            if (c, t) not in table:
                cells.append("—")
                continue
            row, checks = table[c, t]
            if row["status"] != "ok":
                cells.append("failed")
                continue
            missed = [k for k, v in checks.items() if not v]
            cells.append("✔" if not missed else " ".join(missed))
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    lines += ["", "## Measured values", ""]
    for key, title, fmt in reported:
        lines += [f"### {title}", "", "| task | " + " | ".join(f"`{c}`" for c in controllers) + " |",
                  "|---|" + "---:|" * len(controllers)]
        scale = 1e3 if key.endswith("_m") and "(mm)" in title else 1.0
        for t in tasks:
            cells = []
            for c in controllers:
                value = _number(table[c, t][0], key) if (c, t) in table else None
                cells.append("—" if value is None else fmt.format(scale * value))
            lines.append(f"| {t} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += explain(out_dir, controllers, tasks, table)
    failures = [(c, t, table[c, t][0]) for c in controllers for t in tasks
                if (c, t) in table and table[c, t][0]["status"] != "ok"]
    if failures:
        lines += ["## Runs that stopped", ""]
        lines += [f"- `{c}__{t}`: {row.get('error', '')[:300]}" for c, t, row in failures]
    return "\n".join(lines) + "\n"


def correction_choices(out_dir: Path, controllers, tasks, table) -> list[str]:
    """Per controller, which self-motion each task's initial-error correction is timed for (the metric
    initial_error_correction_null_motion): where `correction.null_motion: auto` kept the hold and where not."""
    lines = ["## The self-motion during the initial-error correction", "",
             "`correction.null_motion: auto` holds joint 2 during the correction (`none`: timed on Jbar) unless the "
             "speed-weighted self-motion corrects more than `correction.hold_slowdown` "
             f"({WORKING_CORRECTION_HOLD_SLOWDOWN:g}) times faster, or the held one ends after `correction.deadline` "
             f"({WORKING_CORRECTION_DEADLINE:g} s) and the speed-weighted one is shorter "
             "(`drake_afc.correction.resolve_correction_null_motion`). Per controller, the self-motion each task's "
             "correction is timed for (the metric `initial_error_correction_null_motion`; T_c in s):", ""]
    for c in controllers:
        groups: dict[str, list[str]] = {}
        for t in tasks:
            if (c, t) not in table or table[c, t][0]["status"] != "ok":
                continue
            row = table[c, t][0]
            duration = _number(row, "initial_error_correction_s")
            groups.setdefault(row.get("initial_error_correction_null_motion") or "—", []).append(
                f"{t} ({duration:.2f})" if duration is not None else t)
        parts = [f"`{motion}` in {'all ' if len(groups) == 1 else ''}{len(names)}"
                 + (f": {', '.join(names)}" if len(names) <= 4 else "") for motion, names in sorted(groups.items())]
        lines.append(f"- `{c}`: " + "; ".join(parts))
    cases = {t: next(table[c, t][0]["case"] for c in controllers if (c, t) in table) for t in tasks}
    ratios = sorted(((hold_slowdown(out_dir, case), t) for t, case in cases.items()), reverse=True)
    lines += ["", "How much longer each task's correction takes with joint 2 held than speed-weighted "
              "(`drake_afc.correction.correction_hold_slowdown`, what `auto` compares with "
              f"{WORKING_CORRECTION_HOLD_SLOWDOWN:g}), largest first: "
              + ", ".join(f"{t} {ratio:.2f}" for ratio, t in ratios) + "."]
    return lines + [""]


def _case_signals(out_dir: Path, case: str):
    """(t, |q̇₂|, manipulability, peak-speed time) of a case's log, or None without one."""
    log = out_dir / "cases" / case / "timeseries.npz"
    if not log.is_file():
        return None
    with np.load(log) as ts:
        t, qdot, w = ts["state/t"], ts["state"][:, 7:], ts["manipulability"][:, 0]
    return t, np.abs(qdot[:, 1]), w


def explain(out_dir: Path, controllers, tasks, table) -> list[str]:
    """Per failed F5 / F6 case, where it happened: the time of the largest |q̇₂| after 1 s relative to the first
    contact, and the smallest manipulability of the run (singular passages)."""
    lines = ["## Where F5 and F6 fail", "",
             "Per case that misses F5 or F6: when the largest |q̇₂| after 1 s occurs, relative to the first contact "
             "(negative: before it), and the smallest manipulability of the run (at q(0) every task has ≥ 0.02).", "",
             "| case | misses | largest \\|q̇₂\\| after 1 s (rad/s) at t − t_contact (s) | smallest manipulability | T_c (s) |",
             "|---|---|---|---|---:|"]
    counts = {c: {"F5": 0, "contact": 0, "early": 0, "F6": 0, "singular": 0} for c in controllers}
    for c in controllers:
        for t_name in tasks:
            if (c, t_name) not in table:
                continue
            row, checks = table[c, t_name]
            missed = [k for k in ("F5", "F6") if checks.get(k) is False]
            if row["status"] != "ok" or not missed:
                continue
            signals = _case_signals(out_dir, row["case"])
            if signals is None:
                continue
            t, q2, w = signals
            after = t >= 1.0
            k = int(np.argmax(np.where(after, q2, -1.0)))
            contact = _number(row, "first_contact_time_s")
            when = "—" if contact is None else f"{t[k] - contact:+.2f}"
            correction = _number(row, "initial_error_correction_s")
            lines.append(f"| `{row['case']}` | {' '.join(missed)} | {q2[k]:.3f} at {when} | {w.min():.4f} | "
                         f"{'—' if correction is None else f'{correction:.2f}'} |")
            if "F5" in missed and contact is not None:
                counts[c]["contact"] += 0.0 <= t[k] - contact <= 0.5
                counts[c]["early"] += t[k] < contact
            counts[c]["singular"] += "F6" in missed and w.min() < 5e-3
            counts[c]["F6"] += "F6" in missed
            counts[c]["F5"] += "F5" in missed
    summary = [f"- `{c}`: {n['F5']} F5 misses, {n['contact']} of them within 0.5 s after the first contact and "
               f"{n['early']} before it; {n['F6']} F6 misses, {n['singular']} of them in runs whose manipulability "
               "fell below 0.005 (a singular passage)." for c, n in counts.items()]
    return lines[:4] + summary + [""] + lines[4:] + [""]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="the sweep's --out folder")
    parser.add_argument("--out", type=Path, default=Path("docs/generalisation.md"))
    parser.add_argument("--sweep", type=Path, default=SWEEP_FILE, help="the sweep file the results are of")
    args = parser.parse_args(argv)
    args.out.write_text(report(args.results, args.sweep))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
