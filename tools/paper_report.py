"""Regenerates the README's table of the paper's claims (one column per start of the estimators) from run outputs.

    .venv/bin/drake-afc run diagrams/paper_fig3.yaml --out results/paper_fig3
    .venv/bin/drake-afc run diagrams/paper_fig3.yaml --out results/paper_fig3_uniform \\
        --set controller.initial_weights.kind=literal_uniform
    .venv/bin/drake-afc run diagrams/paper_fig3.yaml --out results/paper_fig3_prior \\
        --set controller.initial_weights.kind=nominal_prior
    .venv/bin/drake-afc run diagrams/paper_fig3_literal.yaml --out results/paper_fig3_literal
    .venv/bin/drake-afc sweep diagrams/paper_fig4_eta_sweep.yaml --out results/paper_fig4
    .venv/bin/python tools/paper_report.py --readme README.md
    cp results/paper_fig3/figures/fig3_combined.png docs/paper_fig3_combined.png   # the README's figure

The table goes between the README's `<!-- paper-table:start -->` and `<!-- paper-table:end -->` markers.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from drake_afc.metrics import overshoot_allowance, within_overshoot
from drake_afc.scenario import load_scenario

START, END = "<!-- paper-table:start -->", "<!-- paper-table:end -->"


def _fmt(value, fmt, scale=1.0):
    return "—" if value is None else fmt.format(value * scale)


def _verdict(ok):
    return "" if ok is None else (" ✔" if ok else " ✘")


def path_deviation(run_dir: Path):
    """|n . (p - p_nominal)| at the end of a run (m): how far the force loop moved the tool off the nominal path
    along the surface normal (the paper's "small tracking error along z"; F_d / K_e at steady state)."""
    log = run_dir / "timeseries.npz"
    if not log.is_file():
        return None
    with np.load(log) as ts:
        nominal, pose = ts["nominal_task_state"][-1, :3], ts["task_pose"][-1, :3]
    normal = load_scenario(run_dir / "scenario.yaml").surface.unit_normal()
    return float(abs(normal @ (pose - nominal)))


def claims(m: dict) -> list[tuple[str, str]]:
    """(criterion, measured) cells of one run, with a pass mark against the claims F1-F7 (docs/method.md, Claims)."""
    def get(key):
        return m.get(key) if m else None

    e_p, e_o = get("position_error_at_1s_m"), get("orientation_error_at_1s_rad")
    contact = get("first_contact_time_s")
    settle = get("force_settling_time_s")
    k_hat = get("stiffness_estimate_final_n_per_m")
    q2 = get("joint2_velocity_max_after_1s_rad_per_s")
    ratio = get("max_joint_velocity_ratio")
    after = get("position_error_max_after_contact_m")
    deviation = get("path_deviation_m")
    overshoot, desired_force = get("force_overshoot_n"), get("desired_force_n")
    return [
        (f"{_fmt(e_p, '{:.3f} mm', 1e3)}, {_fmt(e_o, '{:.2g} rad')}"
         + _verdict(None if e_p is None or e_o is None else (e_p < 1e-3 and e_o < 0.01))),
        _fmt(contact, "{:.3f} s") + _verdict(None if contact is None else abs(contact - 3.0) <= 0.1),
        _fmt(settle, "{:.2f} s") + _verdict(None if settle is None else settle <= 0.5),
        f"{_fmt(after, '{:.2f} mm', 1e3)} from x_d; {_fmt(deviation, '{:.1f} mm', 1e3)} off the nominal path",
        _fmt(k_hat, "{:.2f} N/m") + _verdict(None if k_hat is None else abs(k_hat - 300.0) < 3.0),
        _fmt(q2, "{:.3f} rad/s") + _verdict(None if q2 is None else q2 < 0.02),
        _fmt(ratio, "{:.2f}× the limit") + _verdict(None if ratio is None else ratio <= 1.0),
        (_fmt(overshoot, "{:.2f} N over F_d") + (f" (allowed {overshoot_allowance(desired_force):.2f} N)"
                                                 if desired_force is not None and overshoot is not None else "")
         + _verdict(None if desired_force is None else within_overshoot(overshoot, desired_force))),
    ]


CLAIMS = [
    "initial position and orientation errors converge in 1 s (F1: ‖e_p‖ < 1 mm, ‖e_o‖ < 0.01 rad at 1 s)",
    "contact at the third second (F2: 3.0 ± 0.1 s)",
    "force tracking within 0.5 s after contact (5 % band of F_d)",
    "a small tracking error along z after contact, from the force loop (max ‖e_p‖ after contact; the final "
    "offset from the nominal path, F_d/K_e = 16.7 mm)",
    "K̂_e converges to K_e = 300 N/m (F4: within 3 N/m at 6 s)",
    "joint-2 velocity held at zero by the null space (F5: max abs(q̇₂) after 1 s < 0.02 rad/s)",
    "joint velocities stay inside the limits (F6: peak abs(q̇_i) / limit_i)",
    "no force overshoot after contact (F7, this project's: peak force ≤ F_d + max(10 % F_d, 0.2 N))",
]


def eta_trend(results_csv: Path) -> str:
    if not results_csv.is_file():
        return "—"
    cells = []
    with results_csv.open() as stream:
        for row in csv.DictReader(stream):
            settle = row.get("stiffness_settling_time_s") or ""
            over = row.get("force_overshoot_n") or ""
            k = row.get("stiffness_estimate_final_n_per_m") or ""
            if row["status"] != "ok":
                cells.append(f"{row['case']}: failed ({row['error'][:60]})")
            elif settle:
                low = row.get("stiffness_estimate_min_n_per_m") or ""
                cells.append(f"{row['case']}: K̂ settles in {float(settle):.2f} s, overshoot {float(over or 0):.2f} N"
                             + (f", K̂ ≥ {float(low):.1f} N/m" if low else ""))
            else:
                cells.append(f"{row['case']}: K̂ does not settle (final {float(k):.0f} N/m)")
    return "; ".join(cells)


COLUMNS = [("model-free: zero weights (default)", "paper_fig3"),
           ("model-free: the paper's U[0,1] weights", "paper_fig3_uniform"),
           ("nominal prior (= the plant here)", "paper_fig3_prior"),
           ("the paper's literal gains", "paper_fig3_literal")]


def table(runs: list[dict], labels: list[str], sweep_csv: Path) -> str:
    lines = ["| paper's claim | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    cells = [claims(m) for m in runs]
    for row, claim in enumerate(CLAIMS):
        lines.append(f"| {claim} | " + " | ".join(c[row] for c in cells) + " |")
    lines.append(f"| small η: slow convergence, long force rise; large η: fast, with overshoot (Fig. 4) | "
                 f"{eta_trend(sweep_csv)} |" + " — |" * (len(labels) - 1))
    return "\n".join(lines)


def load_run(run_dir: Path) -> dict:
    metrics = run_dir / "metrics.json"
    if not metrics.is_file():
        return {}
    m = json.loads(metrics.read_text())
    m["path_deviation_m"] = path_deviation(run_dir)
    return m


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results"), help="the folder holding the runs")
    parser.add_argument("--sweep", type=Path, default=Path("results/paper_fig4/results.csv"))
    parser.add_argument("--readme", type=Path, default=None, help="update this README in place")
    args = parser.parse_args(argv)
    runs = [load_run(args.results / folder) for _, folder in COLUMNS]
    text = table(runs, [label for label, _ in COLUMNS], args.sweep)
    if args.readme is None:
        print(text)
        return
    readme = args.readme.read_text()
    if START not in readme or END not in readme:
        raise SystemExit(f"{args.readme} has no {START} ... {END} markers")
    head, rest = readme.split(START, 1)
    _, tail = rest.split(END, 1)
    args.readme.write_text(f"{head}{START}\n{text}\n{END}{tail}")
    print(f"updated {args.readme}")


if __name__ == "__main__":
    main()
