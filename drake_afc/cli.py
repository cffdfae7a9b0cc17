"""``drake-afc``: run a scenario file and write its outputs.

    drake-afc run diagrams/paper_fig3.yaml --out results/paper_fig3 [--set a.b=value ...] [--quiet]
    drake-afc sweep diagrams/paper_fig4_eta_sweep.yaml --out results/fig4 [--workers N] [--scheduler ADDRESS]
        [--set KEY=VALUE ...]
    drake-afc replay results/paper_fig3 [--html replay.html] [--fps 30] [--duration S]
    drake-afc robot sim|run SCENARIO ...  (an LCM robot: drake_afc.robot_cli, docs/hardware.md)

An error prints one line ``drake-afc: <what>: <message>`` on stderr and exits with 2 (bad input: arguments,
scenario, sweep, output folder, missing file) or 1 (the run failed); ``drake-afc --debug ...`` shows the traceback
instead. SIGINT (Ctrl-C) and SIGTERM stop a run or a sweep with one line and exit 130 or 143, leaving no partial
output, from the moment the command starts (docs/reliability.md); a stop that comes when a run's folder is already
in place says so and exits 0. A sweep whose every case failed exits 1.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys

# Standard library only until main() defers SIGINT and SIGTERM: the package's modules import pydrake and Dask
# (about a second), and a Ctrl-C inside those imports would surface as their tracebacks.
from drake_afc import robot_cli
from drake_afc.run_folder import OutputError, signals_deferred


def _summary(metrics: dict) -> str:
    keys = ["first_contact_time_s", "contact_force_final_n", "force_settling_time_s", "position_error_at_1s_m",
            "orientation_error_at_1s_rad", "stiffness_estimate_final_n_per_m", "slide_force_error_max_n",
            "slide_tangential_error_max_m", "max_joint_velocity_ratio", "wall_time_s", "realtime_factor"]
    lines = []
    for key in keys:
        if metrics.get(key) is not None or key in ("first_contact_time_s", "force_settling_time_s"):
            value = metrics[key]
            lines.append(f"  {key:38s} {value:.6g}" if isinstance(value, float) else f"  {key:38s} {value}")
    return "\n".join(lines)


def _run(args) -> int:
    from drake_afc.scenario import load_scenario
    from drake_afc.simulation import simulate

    scenario = load_scenario(args.scenario, args.overrides)
    if not args.quiet:
        print(f"drake-afc: running {scenario.name} ({scenario.simulation_duration} s simulated) -> {args.out}",
              file=sys.stderr)
    try:
        result = simulate(scenario, args.out, quiet=args.quiet, inputs=[args.scenario])
    except KeyboardInterrupt as stop:
        if getattr(stop, "committed", None) is None:
            raise
        # The stop came as the folder was put in place (run_folder.commit): the run is complete.
        print(f"drake-afc: {_signal_name(stop)} came after the run was complete: outputs in {stop.committed}",
              file=sys.stderr)
        return 0
    if not args.quiet:
        print(_summary(result.metrics))
        print(f"  outputs in {result.out_dir}")
    return 0


def _sweep(args) -> int:
    from drake_afc.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.sweep, args.overrides, args.cases)
    if not args.quiet:
        print(f"drake-afc: sweep of {len(sweep.cases)} cases on {args.scheduler or f'{args.workers} local workers'}"
              f" -> {args.out}", file=sys.stderr)
    rows = run_sweep(sweep, args.out, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet)
    failed = [row for row in rows if row["status"] != "ok"]
    if not args.quiet:
        print(f"  {len(rows) - len(failed)} ok, {len(failed)} failed; table in {args.out}/results.csv")
        for row in failed:
            print(f"  FAILED {row['case']}: {row['error']}")
    if len(failed) == len(rows):
        print(f"drake-afc: sweep failed: every case failed ({len(rows)} of {len(rows)}; the first: "
              f"{_one_line(failed[0]['error'])[:300]}); table in {args.out}/results.csv", file=sys.stderr)
        return 1
    return 0


def _replay(args) -> int:
    from drake_afc.replay import serve_replay, write_replay_html

    options = {"frames_per_second": args.fps} if args.fps is not None else {}
    if args.html is not None:
        path = write_replay_html(args.run_dir, args.html, **options)
        if not args.quiet:
            print(f"drake-afc: wrote {path}", file=sys.stderr)
        return 0
    try:
        serve_replay(args.run_dir, duration=args.duration, stream=None if args.quiet else sys.stderr, **options)
    except KeyboardInterrupt as stop:
        if isinstance(stop, _Stopped):
            raise
        return 0  # Ctrl-C is how a served replay ends ("Ctrl-C to stop")
    return 0


def _one_line(message) -> str:
    """``message`` on one line, printable whatever the terminal's encoding can hold."""
    text = " ".join(str(message).split())
    encoding = getattr(sys.stderr, "encoding", None) or "utf-8"
    return text.encode(encoding, "backslashreplace").decode(encoding, "replace")


def _errors() -> tuple:
    """(exception type, what it is called on stderr, exit status): bad input 2, a failed run 1; the first match
    wins. Imported when an error is reported (the modules import pydrake)."""
    from drake_afc.replay import ReplayError
    from drake_afc.sweep import SweepError
    from drake_afc.validation import ScenarioError

    return ((ScenarioError, "invalid scenario", 2), (SweepError, "invalid sweep", 2),
            (OutputError, "invalid output folder", 2), (ReplayError, "cannot replay", 2),
            (FileNotFoundError, "file not found", 2), (RuntimeError, "run failed", 1), (OSError, "I/O error", 1))


def _report(error: BaseException) -> int:
    """Prints ``drake-afc: <what>: <message>`` (one line) and returns the exit status."""
    for kind, what, status in _errors():
        if isinstance(error, kind):
            print(f"drake-afc: {what}: {_one_line(error)}", file=sys.stderr)
            return status
    print(f"drake-afc: internal error: {type(error).__name__}: {_one_line(error)} (--debug shows the traceback)",
          file=sys.stderr)
    return 1


class _Stopped(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt so that the same clean-up runs."""


def _stop(signum, frame):
    raise _Stopped()


def _signal_name(interrupt: KeyboardInterrupt) -> str:
    return "SIGTERM" if isinstance(interrupt, _Stopped) else "SIGINT"


def _interrupted(interrupt: KeyboardInterrupt) -> int:
    """Reports Ctrl-C or SIGTERM as one line; the exit status is 128 + the signal, as a shell's."""
    terminated = isinstance(interrupt, _Stopped)
    print(f"drake-afc: {'terminated (SIGTERM)' if terminated else 'interrupted'}", file=sys.stderr)
    return 128 + (signal.SIGTERM if terminated else signal.SIGINT)


def _interrupt_behind(error: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt (Ctrl-C or SIGTERM) that ``error`` was raised while handling, if any: a signal that
    lands inside a library's clean-up can surface as that library's error instead (numpy.savez interrupted
    mid-file raises zipfile's "Can't close the ZIP file while there is an open writing handle"), and the run was
    still interrupted, not broken."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return error
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return None


class _Parser(argparse.ArgumentParser):
    """Reports a bad command line as one line, as every other error (exit status 2)."""

    def error(self, message):
        self.exit(2, f"drake-afc: invalid arguments: {_one_line(message)} (see {self.prog} --help)\n")


def _import_commands(command: str) -> None:
    """Imports what ``command`` runs (pydrake, Dask, the package), with SIGINT and SIGTERM deferred to its end."""
    with signals_deferred():
        if command == "run":  # on a cold numba cache its compile helper starts now, working while these import
            from drake_afc.math import compiled_law

            compiled_law.start_compiling()
        import drake_afc.replay  # noqa: F401
        import drake_afc.simulation  # noqa: F401
        import drake_afc.sweep  # noqa: F401
        if command == "robot":
            import drake_afc.robot_loop  # noqa: F401


def main(argv=None) -> int:
    """Runs the command line ``argv`` (default: ``sys.argv[1:]``) and returns its exit status; SIGTERM stops it as
    Ctrl-C does from the start."""
    previous = signal.signal(signal.SIGTERM, _stop)
    try:
        return _main(argv)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _parser() -> _Parser:
    parser = _Parser(prog="drake-afc", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="on an error, show the traceback instead of one line")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="simulate one scenario and write metrics, timeseries, figures and replay")
    run.add_argument("scenario", help="scenario YAML file (e.g. diagrams/paper_fig3.yaml)")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario field, e.g. --set surface.stiffness=1000 (repeatable)")
    run.add_argument("--quiet", action="store_true", help="no progress or summary output")
    sweep = sub.add_parser("sweep", help="run a sweep file's cases in parallel (Dask) and tabulate them")
    sweep.add_argument("sweep", help="sweep YAML file (e.g. diagrams/paper_fig4_eta_sweep.yaml)")
    sweep.add_argument("--out", required=True, help="output directory (re-running resumes: finished cases are skipped)")
    sweep.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    sweep.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of an existing Dask scheduler (e.g. tcp://host:8786) instead of a local cluster")
    sweep.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario field in every case, after the file's common overrides (a case's "
                            "own overrides still win), e.g. --set control_period=0.001 (repeatable)")
    sweep.add_argument("--case", dest="cases", action="append", default=[], metavar="PATTERN",
                       help="run only the cases whose name matches (shell-style, e.g. '*task_14'; repeatable)")
    sweep.add_argument("--quiet", action="store_true", help="no progress output")
    replay = sub.add_parser("replay", help="replay a saved run folder in Meshcat, without simulating again")
    replay.add_argument("run_dir", help="a run's output folder (holding scenario.yaml and timeseries.npz)")
    replay.add_argument("--html", default=None, metavar="FILE",
                        help="write a self-contained replay file instead of serving a live Meshcat")
    replay.add_argument("--fps", type=float, default=None,
                        help="animation frames per simulated second (default: the run's output.replay_frames_per_second)")
    replay.add_argument("--duration", type=float, default=None, metavar="S",
                        help="serve for S seconds of wall time, then exit (default: until Ctrl-C)")
    replay.add_argument("--quiet", action="store_true", help="no progress output")
    robot_cli.add_commands(sub)  # drake-afc robot sim|run: the controller on an LCM robot (docs/hardware.md)
    for command in sub.choices.values():  # --debug also after the subcommand, without overriding the global one
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    return parser


def _main(argv) -> int:
    try:
        args = _parser().parse_args(argv)
    except KeyboardInterrupt as interrupt:  # before --debug is read
        return _interrupted(interrupt)
    try:
        _import_commands(args.command)
        level = logging.WARNING if args.quiet else logging.INFO
        logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
        logging.getLogger("distributed").setLevel(logging.WARNING)
        logging.getLogger("drake").setLevel(level)  # pydrake sets INFO on it (e.g. "Meshcat listening ...")
        if args.command == "run":
            return _run(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "replay":
            return _replay(args)
        if args.command == "robot":
            return robot_cli.run_command(args)
    except KeyboardInterrupt as interrupt:
        if args.debug:
            raise
        return _interrupted(interrupt)
    except Exception as error:  # noqa: BLE001 -- the CLI's one place that turns every error into one line
        if args.debug:
            raise
        interrupt = _interrupt_behind(error)
        return _report(error) if interrupt is None else _interrupted(interrupt)
    return 1


def run() -> None:
    """The console script: :func:`main`, then the process's exit. Once a stop has been reported (130, 143), the
    process ignores further SIGINT and SIGTERM while it exits: a second Ctrl-C (or one delivered late) would
    otherwise end the interpreter's teardown by the signal itself, after the one line was printed, and the exit
    status would be the signal's instead of 130."""
    status = main()
    if status in (128 + signal.SIGINT, 128 + signal.SIGTERM):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    sys.exit(status)


if __name__ == "__main__":
    run()
