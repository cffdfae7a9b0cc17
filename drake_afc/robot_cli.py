"""``drake-afc robot``: the controller on an LCM robot (docs/hardware.md).

    drake-afc robot sim SCENARIO [--lcm-url URL] [--duration S] [--realistic] [--robot KEY=VALUE ...]
        [--config FILE] [--set KEY=VALUE ...]
    drake-afc robot run SCENARIO --out DIR [--lcm-url URL] [--wrench sensor|estimate] [--hardware KEY=VALUE ...]
        [--config FILE] [--set KEY=VALUE ...]

``sim`` starts the simulated iiwa (drake_afc.sim_iiwa_lcm) for the scenario's scene, real-time paced, until its
duration or Ctrl-C; ``run`` runs the scenario's controller against whatever robot answers on the bus (that one,
or drake-iiwa-driver's torque-only app on an LBR iiwa) and writes what ``drake-afc run`` writes, with the
missed deadlines in metrics.json's ``robot_loop``; its sampled law is designed for the scenario's control_delay,
at least two robot steps and a tick (HardwareStationConfig.loop_delay, from ``--hardware robot_period``; a longer
measured delay: ``--set control_delay=...``). Both
end on Ctrl-C (130), SIGTERM (143) or a lost robot (1) with one line, leaving no partial output. cli.py registers
these (:func:`add_commands`, :func:`run_command`).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

# The standard library only at import: the CLI registers these commands before it imports pydrake (with the stops
# deferred, drake_afc.cli._import_commands); run_command and load_config import what they run.

WRENCH_CHOICES = {"sensor": "force_torque_sensor", "estimate": "external_torques"}


def load_config(schema, path=None, overrides=(), what: str = "config"):
    """A ``schema`` dataclass from the YAML file ``path`` (None: the defaults) and ``key=value`` overrides of its
    fields; validated. Errors are ScenarioError naming the file or the override."""
    import yaml
    from pydrake.common.yaml import yaml_load_typed

    from drake_afc.scenario import read_input_file
    from drake_afc.validation import ScenarioError, shown, validated

    config = schema()
    texts = [] if path is None else [(read_input_file(path, f"{what} file"), str(path))]
    for override in overrides:
        if "=" not in override:
            raise ScenarioError(f"--{what} {shown(override)} must look like key=value")
        key, value = override.split("=", 1)
        if key.strip() not in {f.name for f in dataclasses.fields(schema)}:
            raise ScenarioError(f"--{what} {shown(override)}: {shown(key)} is not a field of {schema.__name__}")
        texts.append((f"{key.strip()}: {value}", f"--{what} {shown(override)}"))
    for text, origin in texts:
        try:
            data = yaml.safe_load(text)
            if data is not None and not isinstance(data, dict):
                raise ScenarioError(f"{origin}: must be a YAML mapping")
            config = yaml_load_typed(schema=schema, data=text, defaults=config)
        except (RuntimeError, ValueError, TypeError, yaml.YAMLError) as error:
            if isinstance(error, ScenarioError):
                raise
            raise ScenarioError(f"{origin}: {' '.join(str(error).split())}") from None
    return validated(config, what)


def add_commands(sub) -> None:
    """Registers ``robot sim`` and ``robot run`` on the CLI's subparsers ``sub``."""
    robot = sub.add_parser("robot", help="the controller on an LCM robot: start a simulated iiwa, or run a "
                                         "scenario's controller against one (docs/hardware.md)")
    commands = robot.add_subparsers(dest="robot_command", required=True, parser_class=type(robot))
    sim = commands.add_parser("sim", help="start the simulated iiwa for the scenario's scene, real-time paced")
    run = commands.add_parser("run", help="run the scenario's controller against the LCM robot; write its outputs")
    for parser in (sim, run):
        parser.add_argument("scenario", help="scenario YAML file (its robot, surface and control_period)")
        parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                            help="override a scenario field (repeatable)")
        parser.add_argument("--lcm-url", default=None, help="the LCM bus (default: udpm, ttl=0)")
        parser.add_argument("--config", default=None, metavar="FILE", help="a YAML file of the config's fields")
        parser.add_argument("--quiet", action="store_true", help="no progress output")
        parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    sim.add_argument("--robot", dest="fields", action="append", default=[], metavar="KEY=VALUE",
                     help="a SimIiwaConfig field, e.g. --robot torque_noise_std=0.05 (repeatable)")
    sim.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default: until "
                                                                               "Ctrl-C)")
    sim.add_argument("--nice", type=int, default=0, metavar="N",
                     help="change the process's scheduling priority by N (negative: higher; needs the privilege), "
                          "as a robot's driver runs with real-time priority")
    sim.add_argument("--stats", default=None, metavar="FILE",
                     help="write the status deadlines (JSON) there when the robot stops, however it stops")
    sim.add_argument("--realistic", action="store_true",
                     help="joint friction, reflected inertia and torque noise on (sim_iiwa_lcm_config.realistic_arm)")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--hardware", dest="fields", action="append", default=[], metavar="KEY=VALUE",
                     help="a HardwareStationConfig field, e.g. --hardware status_timeout=0.1 (repeatable)")
    run.add_argument("--wrench", choices=sorted(WRENCH_CHOICES), default=None,
                     help="contact wrench from the F/T sensor's messages or estimated from the external torques")


def run_command(args) -> int:
    """Runs a parsed ``robot`` command. Errors propagate to the CLI's one-line reporting."""
    from drake_afc.hardware_station_config import HardwareStationConfig
    from drake_afc.scenario import load_scenario
    from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig, realistic_arm
    from drake_afc.validation import validated

    scenario = load_scenario(args.scenario, args.overrides)
    if args.robot_command == "sim":
        from drake_afc.robot_loop import run_sim_iiwa

        config = load_config(SimIiwaConfig, args.config, args.fields, "robot")
        if args.realistic:
            config = realistic_arm(config)
        changes = {"lcm_url": args.lcm_url} if args.lcm_url else {}
        if args.duration is not None:
            changes["duration"] = args.duration
        config = validated(dataclasses.replace(config, **changes), "robot")
        if args.nice:
            os.nice(args.nice)  # PermissionError (an OSError): "I/O error", exit 1
        if not args.quiet:
            print(f"drake-afc: simulated iiwa for {scenario.name} on {config.lcm_url} (status every "
                  f"{1e3 * config.period:g} ms); Ctrl-C stops it", file=sys.stderr)
        stats = run_sim_iiwa(scenario, config, quiet=args.quiet, stats_path=args.stats).summary()
        if not args.quiet:
            print(f"  {stats['ticks']} status periods, {stats['deadline_misses']} late "
                  f"(worst by {1e3 * stats['worst_miss_s']:.2f} ms)", file=sys.stderr)
        return 0
    from drake_afc.robot_loop import designed_for_loop_delay, run_on_robot

    config = load_config(HardwareStationConfig, args.config, args.fields, "hardware")
    changes = {"lcm_url": args.lcm_url} if args.lcm_url else {}
    if args.wrench is not None:
        changes["wrench_source"] = WRENCH_CHOICES[args.wrench]
    config = validated(dataclasses.replace(config, **changes), "hardware")
    if not args.quiet:
        delay = designed_for_loop_delay(scenario, config.loop_delay(scenario.control_period)).control_delay
        print(f"drake-afc: {scenario.name}'s controller on the robot at {config.lcm_url} "
              f"({scenario.simulation_duration} s, designed for a loop delay of {1e3 * delay:g} ms) -> {args.out}",
              file=sys.stderr)
    result = run_on_robot(scenario, config, args.out, quiet=args.quiet, inputs=[args.scenario])
    loop = result.metrics["robot_loop"]
    if not args.quiet:
        print(f"  contact force final {result.metrics.get('contact_force_final_n')} N; "
              f"{loop['deadline_misses']} of {loop['ticks']} ticks missed their deadline (worst by "
              f"{1e3 * loop['worst_miss_s']:.2f} ms)\n  outputs in {result.out_dir}")
    return 0
