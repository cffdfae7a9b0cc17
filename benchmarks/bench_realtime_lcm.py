"""The controller on a robot in real time: paper_fig3 against the simulated iiwa process over LCM.

For each control tick (1, 2 and 4 ms) the simulated robot (``drake-afc robot sim``: FRI step 1 ms, status and
F/T every step, real-time paced) runs in its own process and diagrams/paper_fig3_sampled_1khz.yaml's controller
runs here against it through the hardware station (udpm, ttl=0: nothing leaves the machine), in real time for
the whole scenario (6 s: approach, contact at 3 s, force regulation). Reported per tick:

* the controller's deadlines: tick k is due at k h (wall clock since the controller's start); its latency is the
  wall time from then until its command is published; a deadline is missed when the command leaves after the
  next tick was due (latency > h). Count, worst miss (latency - h), latency median, p99, max.
* the robot's: a status is late when it leaves more than 1 ms after its time (the robot's own real-time budget).
* what the run did: the final contact force, the 1 s tracking errors (the loop's quality at that tick) and the peak
  joint speed over its limit (a real iiwa stops at the first joint past its limit).

The goal: no missed deadline at 1 kHz over 6 s; until the tick allows it, the fastest tick with none.
The tick's cost is the controller's (benchmarks/bench_tick.py); when it drops, only these numbers change.

``--realtime-priority P`` and ``--robot-realtime-priority P`` run the controller's and the robot's loops under
SCHED_FIFO (drake_afc.realtime_scheduling; default 0: the default scheduler; on this 2-core machine, which the two
processes share, FIFO made the runs erratic: docs/hardware.md, "Real time, measured").

    .venv/bin/python benchmarks/bench_realtime_lcm.py [--ticks 0.001 0.002 0.004] [--duration 6] [--wrench sensor]
        [--realtime-priority 50] [--robot-realtime-priority 50]

Writes benchmarks/results/realtime_lcm.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from drake_afc.hardware_station_config import HardwareStationConfig
from drake_afc.robot_cli import WRENCH_CHOICES
from drake_afc.robot_loop import ControllerRun
from drake_afc.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
SAMPLED = ROOT / "diagrams" / "paper_fig3_sampled_1khz.yaml"
URL = "udpm://239.241.129.92:20187?ttl=0"


def run_tick(tick: float, duration: float, wrench: str, overrides=(), priority: int | None = None,
             robot_priority: int | None = None) -> dict:
    """One real-time run at ``tick`` (s) against a fresh robot process, the controller's loop under SCHED_FIFO at
    ``priority`` and the robot's at ``robot_priority`` (None: the default scheduler). Returns its row."""
    scenario = load_scenario(SAMPLED, [f"simulation_duration={duration}", f"control_period={tick}",
                                       f"output.log_period={max(tick, 0.002)}", "output.record_replay=false",
                                       *overrides])
    # The robot's first second runs behind real time (its start-up) and catches up: commanding it then would give the
    # loop a delay it does not have in steady state. A robot is started before its controller; here it gets 2 s.
    config = HardwareStationConfig(lcm_url=URL, wrench_source=WRENCH_CHOICES[wrench], status_timeout=0.5,
                                   start_command_guard=2.0, realtime_priority=priority)
    error = None
    with tempfile.TemporaryDirectory() as folder, threadpool_limits(limits=1, user_api="blas"):
        run = ControllerRun(scenario, config)  # built before the robot starts: its pre-passes take a core a while
        stats_path = Path(folder) / "robot.json"
        robot = subprocess.Popen([sys.executable, "-m", "drake_afc.cli", "robot", "sim", str(SAMPLED), "--quiet",
                                  "--lcm-url", URL, "--stats", str(stats_path),
                                  *(["--robot", f"realtime_priority={robot_priority}"] if robot_priority else []),
                                  *[arg for override in overrides for arg in ("--set", override)]], cwd=ROOT,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            run.wait_for_robot()
            run.initialize()
            try:
                run.run()
            except RuntimeError as failure:  # the robot lost (e.g. its driver stopped): a result too
                error = " ".join(str(failure).split())[:300]
            result = run.result()
        finally:
            # SIGTERM, not SIGINT: a process started from a background job of a non-interactive shell (this
            # benchmark under nohup or `&`) inherits SIGINT ignored, and the robot would run on until killed
            robot.send_signal(signal.SIGTERM)
            try:
                _, robot_stderr = robot.communicate(timeout=30)
            except subprocess.TimeoutExpired:  # not left running (it would load the next runs' cores)
                robot.kill()
                _, robot_stderr = robot.communicate()
                robot_stderr += "\ndrake-afc: the robot did not stop within 30 s of SIGTERM: killed (benchmark)"
        robot_stats = json.loads(stats_path.read_text()) if stats_path.exists() else None
    robot_said = [line for line in robot_stderr.splitlines() if line.startswith("drake-afc:")]
    metrics = result.metrics
    loop = metrics["robot_loop"]
    return {"tick_s": tick, "error": error, "robot_said": robot_said[-1] if robot_said else None,
            "controller": {k: loop[k] for k in ("ticks", "deadline_misses", "worst_miss_s",
                                                                 "latency_median_s", "latency_p99_s",
                                                                 "latency_max_s")},
            "robot": robot_stats,
            "simulated_s": float(result.timeseries["state/t"][-1]), "wall_time_s": metrics["wall_time_s"],
            "contact_force_final_n": metrics.get("contact_force_final_n"),
            "position_error_at_1s_m": metrics.get("position_error_at_1s_m"),
            "max_joint_velocity_ratio": metrics.get("max_joint_velocity_ratio"),
            "first_velocity_limit_violation_s": metrics.get("first_velocity_limit_violation_s"),
            "orientation_error_at_1s_rad": metrics.get("orientation_error_at_1s_rad")}


def _speed(row) -> str:
    """The peak joint speed over its limit, and when the first joint passed its limit (a real iiwa stops there)."""
    ratio, first = row.get("max_joint_velocity_ratio"), row.get("first_velocity_limit_violation_s")
    if ratio is None:
        return "–"
    return f"{ratio:.2f}×" + (f", past a limit at {first:.3f} s" if first is not None else "")


def _scheduling(priority) -> str:
    return f"under SCHED_FIFO at priority {priority}" if priority else "under the default scheduler"


def _ms(x) -> str:
    return "–" if x is None else f"{1e3 * x:.2f}"


def write_markdown(report: dict, path: Path) -> None:
    lines = [f"# Real time over LCM: paper_fig3 against the simulated iiwa process ({report['duration_s']:g} s)",
             "", f"`benchmarks/bench_realtime_lcm.py`, {report['date']}, {report['machine']}; wrench from the "
             f"{report['wrench']}; LCM `{URL}`; both processes at nice {report['nice']:+d} (the "
             "machine's other jobs at 0)"
             + f"; the controller's loop {_scheduling(report.get('realtime_priority'))}, the robot's "
               f"{_scheduling(report.get('robot_realtime_priority'))}"
             + (f"; overrides {', '.join(f'`{o}`' for o in report['overrides'])}"
             if report["overrides"] else "") + ".", "",
             "| tick (ms) | ticks | missed deadlines | worst miss (ms) | latency median / p99 / max (ms) | "
             "robot: late status (worst, ms) | force final (N) | position error at 1 s (mm) | peak joint speed "
             "(/ limit) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in report["rows"]:
        c, r = row["controller"], row["robot"] or {}
        force = row["contact_force_final_n"]
        position = row["position_error_at_1s_m"]
        lines.append(f"| {1e3 * row['tick_s']:g} | {c['ticks']} | {c['deadline_misses']} | {_ms(c['worst_miss_s'])} | "
                     f"{_ms(c['latency_median_s'])} / {_ms(c['latency_p99_s'])} / {_ms(c['latency_max_s'])} | "
                     f"{r.get('deadline_misses', '–')} of {r.get('ticks', '–')} ({_ms(r.get('worst_miss_s'))}) | "
                     f"{'–' if force is None else f'{force:.3f}'} | "
                     f"{'–' if position is None else f'{1e3 * position:.3f}'} | {_speed(row)} |")
        if row["error"]:
            lines.append(f"|  | stopped at {row['simulated_s']:.2f} s: {row['error']}"
                         + (f" (robot: {row['robot_said']})" if row["robot_said"] else "") + " | | | | | | | |")
    # whole: the run reached its end, and no joint passed its velocity limit (where a real iiwa would have stopped)
    completed = [row["tick_s"] for row in report["rows"]
                 if not row["error"] and row.get("first_velocity_limit_violation_s") is None]
    none = [row["tick_s"] for row in report["rows"]
            if row["tick_s"] in completed and row["controller"]["deadline_misses"] == 0]
    lines += ["", f"Fastest tick that ran the whole scenario within the velocity limits without a missed deadline: "
              f"{_ms(min(none)) + ' ms' if none else 'none of these'}; that ran it whole within the limits: "
              f"{', '.join(_ms(t) + ' ms' for t in completed) if completed else 'none'}.",
              "", "A tick's latency is the wall time from its due time (k h since the controller's start) until its "
              "command is published; a miss is a command that left after the next tick was due. The robot's "
              "column counts its own status messages that left more than its 1 ms FRI step late (the simulated "
              "robot's budget, not the controller's).", ""]
    path.write_text("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=float, nargs="+", default=[0.001, 0.002, 0.004])
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--wrench", choices=sorted(WRENCH_CHOICES), default="sensor")
    parser.add_argument("--out", default=str(RESULTS / "realtime_lcm"), help="results path without suffix")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="a scenario override for every run (repeatable)")
    parser.add_argument("--nice", type=int, default=-10,
                        help="the priority change of the robot and the controller processes (default -10: a robot's "
                             "driver and a real-time controller run with raised priority; 0: as the other jobs)")
    parser.add_argument("--realtime-priority", type=int, default=0, metavar="P",
                        help="the controller's loop under SCHED_FIFO at priority P (0, the default: the default "
                             "scheduler)")
    parser.add_argument("--robot-realtime-priority", type=int, default=0, metavar="P",
                        help="the simulated robot's loop under SCHED_FIFO at priority P (0, the default: the default "
                             "scheduler)")
    args = parser.parse_args(argv)
    os.chdir(ROOT)
    if args.nice:
        os.nice(args.nice)  # the robot processes inherit it
    rows = []
    for tick in args.ticks:
        start = time.perf_counter()
        rows.append(run_tick(tick, args.duration, args.wrench, args.overrides, args.realtime_priority or None,
                             args.robot_realtime_priority or None))
        c = rows[-1]["controller"]
        print(f"tick {1e3 * tick:g} ms: {c['deadline_misses']} of {c['ticks']} missed (worst {_ms(c['worst_miss_s'])}"
              f" ms); robot {rows[-1]['robot']}; {time.perf_counter() - start:.1f} s", file=sys.stderr)
    report = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": f"{platform.node()} "
              f"({os.cpu_count()} cores, load {os.getloadavg()[0]:.2f})", "duration_s": args.duration,
              "wrench": WRENCH_CHOICES[args.wrench], "nice": args.nice,
              "realtime_priority": args.realtime_priority or None,
              "robot_realtime_priority": args.robot_realtime_priority or None, "overrides": args.overrides, "rows": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")
    write_markdown(report, out.with_suffix(".md"))
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
