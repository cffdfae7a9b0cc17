"""How much loop delay the 1 kHz controller tolerates, undelayed and designed for the delay: paper_fig3 over LCM in
lockstep with the simulated iiwa, the command acting 0, 1, 2 or 4 FRI steps after the status it was computed from
(SimIiwaConfig.command_delay_steps; a real loop has at least 1: FRI applies a command at its next step).

Columns: the sampled law's defaults, designed for no delay (control_delay 0: damping.rate_limit 1000 1/s,
damping.null_space 600 1/s, weight-step margin 1/2); the law designed for the run's delay (control_delay = the delay,
docs/method.md "A loop delay"); and, with --rates, the defaults with both damping rates lowered by hand. Then the
runs whose design was told another delay than the robot has (--mismatch DESIGNED:RUN, in steps), and the model's
prediction for every run (drake_afc.math.delayed_tick: the worst-case row's spectral radius at the run's delay).

    .venv/bin/python tools/delay_margin_study.py [--delays 0 1 2 4] [--mismatch 1:2 2:3] [--rates 300 100]
        [--duration 6]

Prints Markdown tables (docs/hardware.md, "Loop delay").
"""

from __future__ import annotations

import argparse
import re
import sys

import numpy as np

from drake_afc.math import delayed_tick
from drake_afc.robot_loop import run_lockstep
from drake_afc.scenario import load_scenario
from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig

PAPER = "diagrams/paper_fig3_sampled_1khz.yaml"
PAPER_NULL_DAMPING = 600.0  # 1/s, the AdaptiveFuzzy default


def run(delay: int, designed_for: float | None = None, rate: float | None = None, duration: float = 6.0) -> str:
    """paper_fig3 at 1 kHz in lockstep with the command ``delay`` steps late; the law designed for ``designed_for``
    steps (None: the robot's delay), or undelayed with both damping rates at ``rate`` (1/s)."""
    overrides = [f"simulation_duration={duration}", "output.record_replay=false"]
    if rate is not None:
        overrides.append(f"controller=!AdaptiveFuzzy {{damping: {{rate_limit: {rate:g}, "
                         f"null_space: {min(rate, PAPER_NULL_DAMPING):g}}}}}")
    scenario = load_scenario(PAPER, overrides)
    if designed_for is not None:
        overrides.append(f"control_delay={designed_for * scenario.control_period:g}")
        scenario = load_scenario(PAPER, overrides)
    try:
        controller, _ = run_lockstep(scenario, SimIiwaConfig(command_delay_steps=delay),
                                     design_for_robot_delay=designed_for is None and rate is None)
    except RuntimeError as error:
        text = " ".join(str(error).split())
        when = re.search(r"at t = ([0-9.]+) s", text)
        what = "the driver's external-torque stop" if "unsafe state" in text else text[:80]
        return f"stopped at t = {when.group(1) if when else '?'} s: {what}"
    result = controller.result()
    m = result.metrics
    settle = m.get("force_settling_time_s")
    # where the peak joint speed is (metrics.json has its size): the joint and the time
    limits = result.handles.projector.nominal_plant.GetVelocityUpperLimits()[:7]
    ratio = np.abs(result.timeseries["state"][:, 7:14]) / limits
    when, joint = np.unravel_index(np.argmax(ratio), ratio.shape)
    return (f"e_p(1 s) {1e3 * m['position_error_at_1s_m']:.2f} mm, e_o(1 s) {m['orientation_error_at_1s_rad']:.4f} "
            f"rad, peak speed {m['max_joint_velocity_ratio']:.2f}× the limit (joint {joint + 1} at "
            f"{result.timeseries['state/t'][when]:.2f} s), force {m['contact_force_final_n']:.2f} N"
            + (f", settled in {settle:.2f} s" if settle is not None else ", not settled"))


def predicted(designed_for: float, delay: float, rate: float | None = None, period: float = 1e-3) -> str:
    """The model's worst-case row (drake_afc.math.delayed_tick) for a law designed for ``designed_for`` steps (or
    undelayed with the damping rate ``rate``) run with ``delay`` steps: the largest spectral radius over the
    adaptation's range [0, beta] and the sliding slope's kinematic share."""
    scenario = load_scenario(PAPER)
    slope = scenario.controller.sliding_slope
    if rate is None:
        design = delayed_tick.design(designed_for * period, period, slope)
        damping, beta = design.damping, design.adaptation
    else:
        damping, beta = min(1.0, rate * period), delayed_tick.ADAPTATION_TO_DAMPING
    kinematic = period * max(slope)
    radius = max(delayed_tick.spectral_radius(float(delay), damping, c, kinematic) for c in (0.0, beta))
    return f"{'stable' if radius < 1.0 else 'unstable'} ({radius:.4f})"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--delays", type=int, nargs="+", default=[0, 1, 2, 4])
    parser.add_argument("--mismatch", nargs="*", default=["1:2", "2:3"], metavar="DESIGNED:RUN",
                        help="runs designed for DESIGNED steps of delay with RUN steps")
    parser.add_argument("--rates", type=float, nargs="*", default=[], help="undelayed, both rates lowered to these")
    parser.add_argument("--duration", type=float, default=6.0)
    args = parser.parse_args(argv)
    mismatches = [tuple(int(v) for v in pair.split(":")) for pair in args.mismatch]
    columns = ["defaults: designed for no delay (damping.rate_limit 1000 1/s, damping.null_space 600)",
               "designed for the delay (control_delay = the delay)"]
    columns += [f"undelayed, damping.rate_limit {rate:g} 1/s (damping.null_space {min(rate, PAPER_NULL_DAMPING):g})"
                for rate in args.rates]
    print("| command delay (FRI steps of 1 ms) | " + " | ".join(columns) + " |")
    print("|---|" + "---|" * len(columns))
    for delay in args.delays:
        cells = [run(delay, 0.0, duration=args.duration), run(delay, duration=args.duration)]
        cells += [run(delay, rate=rate, duration=args.duration) for rate in args.rates]
        print(f"| {delay} | " + " | ".join(cells) + " |", flush=True)
    if mismatches:
        print()
        print("| designed for (steps) | run with (steps) | result |")
        print("|---|---|---|")
        for designed, delay in mismatches:
            print(f"| {designed} | {delay} | {run(delay, float(designed), duration=args.duration)} |", flush=True)
    print()
    print("| design | " + " | ".join(f"run with {d}" for d in sorted({*args.delays, *(d for _, d in mismatches)}))
          + " |")
    delays = sorted({*args.delays, *(d for _, d in mismatches)})
    print("|---|" + "---|" * len(delays))
    designs = [("defaults (no delay)", 0.0, None)] + [(f"designed for {d}", float(d), None)
                                                       for d in sorted({*args.delays, *(d for d, _ in mismatches)})
                                                       if d > 0]
    designs += [(f"undelayed, {rate:g} 1/s", 0.0, rate) for rate in args.rates]
    for name, designed, rate in designs:
        print(f"| {name} | " + " | ".join(predicted(designed, d, rate) for d in delays) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
