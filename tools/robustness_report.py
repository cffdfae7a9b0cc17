"""Writes docs/robustness.md (tables and plots) from a robustness sweep's results.csv.

    .venv/bin/drake-afc sweep diagrams/robustness.yaml --out results/robustness --workers 2
    .venv/bin/python tools/robustness_report.py results/robustness --out docs/robustness.md

The same study as a 1 kHz loop (``--set`` names the sweep's extra overrides in the report):

    .venv/bin/drake-afc sweep diagrams/robustness.yaml --set control_period=0.001 --out results/robustness_1khz
    .venv/bin/python tools/robustness_report.py results/robustness_1khz --set control_period=0.001 \
        --out docs/robustness_1khz.md
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

METRICS = [
    ("force_error_final_n", "final force error f - F_d (N)", "{:+.3f}"),
    ("force_settling_time_s", "force settling time after first contact, 5 % band (s)", "{:.2f}"),
    ("force_overshoot_n", "force overshoot (N)", "{:.2f}"),
    ("position_error_rms_last_second_before_contact_m", "RMS position error, last second before contact (mm)", "{:.3f}"),
    ("stiffness_estimate_final_n_per_m", "final K_e estimate (N/m)", "{:.0f}"),
    ("max_torque_ratio", "peak commanded torque / effort limit", "{:.2f}"),
    ("max_joint_velocity_ratio", "peak joint velocity / velocity limit", "{:.2f}"),
    ("joint2_velocity_max_after_1s_rad_per_s", "max |joint-2 velocity| after 1 s (rad/s), the null-space task", "{:.3f}"),
    ("wall_time_s", "wall time of the 6 s run (s)", "{:.0f}"),
]
SCALE = {"position_error_rms_last_second_before_contact_m": 1e3}


def _value(row, key):
    text = row.get(key, "")
    if row.get("status") != "ok" or text in ("", "None"):
        return None
    value = float(text) * SCALE.get(key, 1.0)
    return value if math.isfinite(value) else None


# Lower is better for these (absolute values); the comparison section ranks the subject against the rest.
# (key, title, format, absolute tolerance: differences below it are ties, in the reported unit)
COMPARED = [("position_error_rms_last_second_before_contact_m", "RMS e_p before contact", "{:.3f} mm", 1e-3),
            ("force_settling_time_s", "force settling", "{:.2f} s", 0.01),
            ("force_error_final_n", "final force error", "{:.3f} N", 0.005),
            ("max_joint_velocity_ratio", "peak joint velocity / limit", "{:.2f}", 0.01)]


def comparison(table, controllers, conditions, subject="adaptive_fuzzy") -> list[str]:
    """Per condition: the subject's value of each COMPARED metric, the best other controller's, and a win/loss
    mark (win: the subject is best or within 5 % plus the metric's tie tolerance of the best; a failed or
    missing case counts as a loss)."""
    if subject not in controllers:
        return []
    others = [c for c in controllers if c != subject]
    lines = [f"## Where `{subject}` wins and loses", "",
             f"Each cell: `{subject}`'s value / the best of {', '.join(f'`{c}`' for c in others)} (which one); "
             "✔ = best or within 5 % (plus a small absolute tie: 1 µm, 0.01 s, 5 mN, 0.01) of the best, ✘ = worse, "
             "— = not available.", "",
             "| condition | " + " | ".join(title for _, title, _, _ in COMPARED) + " |",
             "|---|" + "---|" * len(COMPARED)]
    tally = {"win": 0, "loss": 0}
    for condition in conditions:
        cells = []
        for key, _, fmt, tolerance in COMPARED:
            mine = _value(table.get((subject, condition), {}), key)
            rivals = [(abs(v), c) for c in others
                      if (v := _value(table.get((c, condition), {}), key)) is not None]
            best = min(rivals) if rivals else None
            if mine is None and best is None:
                cells.append("—")
                continue
            if mine is None:
                cells.append(f"— / {fmt.format(best[0])} ({best[1]}) ✘")
                tally["loss"] += 1
                continue
            if best is None:
                cells.append(f"{fmt.format(abs(mine))} / — ✔")
                tally["win"] += 1
                continue
            win = abs(mine) <= 1.05 * best[0] + tolerance
            tally["win" if win else "loss"] += 1
            cells.append(f"{fmt.format(abs(mine))} / {fmt.format(best[0])} ({best[1]}) {'✔' if win else '✘'}")
        lines.append(f"| {condition} | " + " | ".join(cells) + " |")
    lines += ["", f"Tally: {tally['win']} ✔, {tally['loss']} ✘.", ""]
    return lines


def contact_criteria(table, controllers, conditions) -> list[str]:
    """Per condition and controller, the contact criteria a case misses: F3 (the force within 5 % of F_d by 0.5 s
    after contact) and F7 (no overshoot: the peak force after contact at most F_d + max(10 % F_d, 0.2 N),
    drake_afc.metrics.within_overshoot); ✔ for none, `failed` for a run that stopped, — without a contact."""
    from drake_afc.metrics import within_overshoot

    lines = ["## Contact criteria", "",
             "Each cell: the contact criteria a case misses, F3 (the force within 5 % of F_d by 0.5 s after contact) "
             "and F7 (the peak force after contact at most F_d + max(10 % F_d, 0.2 N), "
             "`drake_afc.metrics.within_overshoot`); ✔ = none, — = no contact.", "",
             "| condition | " + " | ".join(controllers) + " |", "|---|" + "---|" * len(controllers)]
    passed = dict.fromkeys(controllers, 0)
    for condition in conditions:
        cells = []
        for controller in controllers:
            row = table.get((controller, condition), {})
            if row.get("status") != "ok":
                cells.append("failed" if row else "—")
                continue
            settle, overshoot = _value(row, "force_settling_time_s"), _value(row, "force_overshoot_n")
            if _value(row, "first_contact_time_s") is None:
                cells.append("—")
                continue
            missed = [name for name, ok in (("F3", settle is not None and settle <= 0.5),
                                            ("F7", within_overshoot(overshoot, float(row["desired_force_n"]))))
                      if not ok]
            passed[controller] += not missed
            cells.append(" ".join(missed) or "✔")
        lines.append(f"| {condition} | " + " | ".join(cells) + " |")
    lines += ["", "Both met: " + ", ".join(f"`{c}` {n} of {len(conditions)}" for c, n in passed.items()) + ".", ""]
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="the sweep's --out directory")
    parser.add_argument("--out", type=Path, default=Path("docs/robustness.md"))
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="the sweep's --set overrides (named in the report)")
    args = parser.parse_args(argv)
    with (args.results / "results.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    table = {(r["controller"], r["condition"]): r for r in rows}
    figure_dir = args.out.parent / args.out.stem  # docs/robustness.md's figures in docs/robustness/
    figure_dir.mkdir(parents=True, exist_ok=True)
    sets = "".join(f" --set {override}" for override in args.overrides)
    period = [float(o.split("=", 1)[1]) for o in args.overrides if o.startswith("control_period=")]
    heading = "# Robustness: the adaptive fuzzy controller against standard controllers"
    if period:
        heading += f", sampled at {period[-1] * 1e3:g} ms"
    lines = [heading, "",
             "Generated by", "", "```bash",
             f".venv/bin/drake-afc sweep diagrams/robustness.yaml{sets} --out {args.results} --workers 2",
             f".venv/bin/python tools/robustness_report.py {args.results}{sets} --out {args.out}", "```", "",
             "Every case is the paper scenario (6 s, contact at 3 s, F_d = 5 N) with the force loop on, one controller "
             "and one condition; the nominal model the controllers know is never changed. `—` marks a metric that "
             "does not apply or a case that failed (its error is in results.csv)."
             + ("" if not period else f" Every controller runs as a sampled loop (`control_period` = "
                f"{period[-1] * 1e3:g} ms: the torque held between ticks); docs/robustness.md has the continuous "
                "study."), ""]
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["Failed cases:", ""] + [f"- `{r['case']}`: {r['error']}" for r in failed] + [""]
    lines += comparison(table, controllers, conditions)
    lines += contact_criteria(table, controllers, conditions)
    for key, title, fmt in METRICS:
        lines += [f"## {title}", "", "| condition | " + " | ".join(controllers) + " |",
                  "|---|" + "---:|" * len(controllers)]
        for condition in conditions:
            cells = []
            for controller in controllers:
                value = _value(table.get((controller, condition), {}), key)
                cells.append("—" if value is None else fmt.format(value))
            lines.append(f"| {condition} | " + " | ".join(cells) + " |")
        fig, ax = plt.subplots(figsize=(11, 4))
        width = 0.8 / len(controllers)
        x = np.arange(len(conditions))
        for i, controller in enumerate(controllers):
            values = [_value(table.get((controller, c), {}), key) for c in conditions]
            ax.bar(x + i * width, [np.nan if v is None else abs(v) for v in values], width, label=controller)
        ax.set_xticks(x + 0.4 - width / 2, conditions, rotation=30, ha="right", fontsize="small")
        ax.set_ylabel(f"|{key}|", fontsize="small")
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.legend(fontsize="small")
        fig.tight_layout()
        image = figure_dir / f"{key}.png"
        fig.savefig(image, dpi=100)
        plt.close(fig)
        lines += ["", f"![{title}]({figure_dir.name}/{image.name})", ""]
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out} and {figure_dir}/")


if __name__ == "__main__":
    main()
