"""How much loop delay the 1 kHz controller tolerates: paper_fig3 over LCM in lockstep with the simulated iiwa,
the command acting 0, 1, 2 or 4 FRI steps after the status it was computed from (SimIiwaConfig.command_delay_steps;
a real loop has at least 1: FRI applies a command at its next step), with the sampled law's damping rates at the
paper defaults (damping_rate_limit 1000 1/s, null_damping 600 1/s) and lowered.

    .venv/bin/python tools/delay_margin_study.py [--delays 0 1 2 4] [--rates 1000 300 100] [--duration 6]

Prints a Markdown table (docs/hardware.md, "Loop delay").
"""

from __future__ import annotations

import argparse
import re
import sys

from drake_afc.robot_loop import run_lockstep
from drake_afc.scenario import load_scenario
from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig

PAPER = "diagrams/paper_fig3_sampled_1khz.yaml"
PAPER_NULL_DAMPING = 600.0  # 1/s, the AdaptiveFuzzy default


def run(delay: int, rate: float, duration: float) -> str:
    overrides = [f"simulation_duration={duration}", "output.record_replay=false",
                 f"controller=!AdaptiveFuzzy {{damping_rate_limit: {rate:g}, "
                 f"null_damping: {min(rate, PAPER_NULL_DAMPING):g}}}"]
    try:
        controller, _ = run_lockstep(load_scenario(PAPER, overrides), SimIiwaConfig(command_delay_steps=delay))
    except RuntimeError as error:
        text = " ".join(str(error).split())
        when = re.search(r"at t = ([0-9.]+) s", text)
        what = "the driver's external-torque stop" if "unsafe state" in text else text[:80]
        return f"stopped at t = {when.group(1) if when else '?'} s: {what}"
    m = controller.result().metrics
    settle = m.get("force_settling_time_s")
    return (f"e_p(1 s) {1e3 * m['position_error_at_1s_m']:.2f} mm, peak speed {m['max_joint_velocity_ratio']:.2f}× "
            f"the limit, force {m['contact_force_final_n']:.2f} N"
            + (f", settled in {settle:.2f} s" if settle is not None else ", not settled"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--delays", type=int, nargs="+", default=[0, 1, 2, 4])
    parser.add_argument("--rates", type=float, nargs="+", default=[1000.0, 300.0, 100.0])
    parser.add_argument("--duration", type=float, default=6.0)
    args = parser.parse_args(argv)
    print("| command delay (FRI steps of 1 ms) | " + " | ".join(
        f"damping_rate_limit {rate:g} 1/s (null_damping {min(rate, PAPER_NULL_DAMPING):g})" for rate in args.rates)
        + " |")
    print("|---|" + "---|" * len(args.rates))
    for delay in args.delays:
        cells = [run(delay, rate, args.duration) for rate in args.rates]
        print(f"| {delay} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
