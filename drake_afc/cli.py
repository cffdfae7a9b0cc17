"""``drake-afc``: run a scenario file and write its outputs.

    drake-afc run diagrams/paper_fig3.yaml --out results/paper_fig3 [--set a.b=value ...] [--quiet]
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from drake_afc.scenario import ScenarioError, load_scenario


def _summary(metrics: dict) -> str:
    keys = ["first_contact_time_s", "contact_force_final_n", "force_settling_time_s", "position_error_at_1s_m",
            "orientation_error_at_1s_rad", "stiffness_estimate_final_n_per_m", "wall_time_s", "realtime_factor"]
    lines = []
    for key in keys:
        if key in metrics:
            value = metrics[key]
            lines.append(f"  {key:38s} {value:.6g}" if isinstance(value, float) else f"  {key:38s} {value}")
    return "\n".join(lines)


def _run(args) -> int:
    from drake_afc.simulation import simulate

    scenario = load_scenario(args.scenario, args.overrides)
    if not args.quiet:
        print(f"drake-afc: running {scenario.name} ({scenario.simulation_duration} s simulated) -> {args.out}",
              file=sys.stderr)
    result = simulate(scenario, args.out, quiet=args.quiet)
    if not args.quiet:
        print(_summary(result.metrics))
        print(f"  outputs in {result.out_dir}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="drake-afc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate one scenario and write metrics, timeseries, figures and replay")
    run.add_argument("scenario", help="scenario YAML file (e.g. diagrams/paper_fig3.yaml)")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario field, e.g. --set surface.stiffness=1000 (repeatable)")
    run.add_argument("--quiet", action="store_true", help="no progress or summary output")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.command == "run":
            return _run(args)
    except ScenarioError as error:
        print(f"drake-afc: invalid scenario: {error}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
