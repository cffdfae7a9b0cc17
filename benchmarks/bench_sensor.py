"""What the simulated force sensor costs the 1 kHz loop per tick, against the sensors Drake's primitives allow.

The station's sensor (drake_afc.systems.force_sensor.ForceSensor) is a Python LeafSystem whose periodic discrete
update reads the plant's contact results and holds the tip wrench. Drake has no C++ system that reduces contact
results to a wrench at a point, so some Python per sample remains whatever the design; the question is which
arrangement costs the loop least. Each variant below replaces the station's sensor in
diagrams/paper_fig3_sampled_1khz.yaml and computes the same samples (the same function of the contact results and
the tip pose at each tick; Drake's ZeroOrderHold holds zero before its first sample, where the station's sensor
samples at initialisation: the same while the tool starts free, as here):

* ``station``: the project's ForceSensor;
* ``python_wrench_cpp_hold``: a Python system computing the wrench as an output (no state, no event), held by
  Drake's ZeroOrderHold (a vector, C++ discrete update);
* ``cpp_held_contacts``: Drake's ZeroOrderHold of the contact results and of the body poses (abstract values, C++),
  the wrench computed from the held values by a Python output;
* ``no_sensor``: a constant zero wrench (C++): the floor, comparable only before the first contact (the loop
  diverges from the others after it), so every variant is timed over the approach (t < 1.9 s) and, but this one,
  over contact (t >= 2.1 s).

The variants run interleaved in one process, ``--repeats`` rounds, one integrator step per tick; reported: the
median over the rounds of each variant's median tick wall time (µs) and the median over the rounds of its excess
over ``station`` in the same round.

    .venv/bin/python benchmarks/bench_sensor.py [--repeats 4] [--duration 3]

Writes benchmarks/results/sensor.json and .md.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, ZeroOrderHold

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_tick import TICK, _one_step_per_tick, _sampled_simulator, tick_wall_times  # noqa: E402

import drake_afc.station as station  # noqa: E402
from drake_afc.math.task_state import CONTACT_WRENCH_SIZE  # noqa: E402
from drake_afc.systems.force_sensor import tip_wrench_from_contacts  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
APPROACH_END, CONTACT_START = 1.9, 2.1  # s: the scenario's first contact is at t_c = 2 s


class _TipWrench(LeafSystem):
    """The tip wrench of the contact results and body poses at its inputs, as an output (no state)."""

    def __init__(self, tip_body_index: int, p_BE: np.ndarray):
        super().__init__()
        self._tip, self._p_BE1 = int(tip_body_index), np.append(p_BE, 1.0)
        self._results = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("contact_wrench", CONTACT_WRENCH_SIZE, self._calc)
        self._zero = np.zeros(CONTACT_WRENCH_SIZE)

    def _calc(self, context, output):
        results = self._results.Eval(context)
        if not results.num_point_pair_contacts():
            output.SetFromVector(self._zero)
            return
        p_WE = self._poses.Eval(context)[self._tip].GetAsMatrix34() @ self._p_BE1
        contacts = ((info.bodyA_index(), info.bodyB_index(), info.contact_force(), info.contact_point())
                    for info in map(results.point_pair_contact_info, range(results.num_point_pair_contacts())))
        output.SetFromVector(tip_wrench_from_contacts(contacts, self._tip, p_WE))


class _Port:
    """What add_station reads of its sensor: the output port named contact_wrench."""

    def __init__(self, port):
        self._port = port

    def GetOutputPort(self, name):  # noqa: N802 -- the System method add_station calls
        assert name == "contact_wrench"
        return self._port


def _tip(sim):
    return sim.tip_body.index(), sim.tool_frame.GetFixedPoseInBodyFrame().translation()


def python_wrench_cpp_hold(builder, sim, config=None, *, dropout=None, name="force_sensor"):
    wrench = builder.AddSystem(_TipWrench(*_tip(sim)))
    hold = builder.AddNamedSystem(name, ZeroOrderHold(config.sample_period, CONTACT_WRENCH_SIZE))
    builder.Connect(sim.plant.get_contact_results_output_port(), wrench.GetInputPort("contact_results"))
    builder.Connect(sim.plant.get_body_poses_output_port(), wrench.GetInputPort("body_poses"))
    builder.Connect(wrench.get_output_port(), hold.get_input_port())
    return _Port(hold.get_output_port())


def cpp_held_contacts(builder, sim, config=None, *, dropout=None, name="force_sensor"):
    wrench = builder.AddNamedSystem(name, _TipWrench(*_tip(sim)))
    for port, model in ((sim.plant.get_contact_results_output_port(), ContactResults()),
                        (sim.plant.get_body_poses_output_port(), [RigidTransform()])):
        hold = builder.AddSystem(ZeroOrderHold(config.sample_period, AbstractValue.Make(model)))
        builder.Connect(port, hold.get_input_port())
        builder.Connect(hold.get_output_port(), wrench.GetInputPort(port.get_name()))
    return _Port(wrench.get_output_port())


def no_sensor(builder, sim, config=None, *, dropout=None, name="force_sensor"):
    return _Port(builder.AddNamedSystem(name, ConstantVectorSource(np.zeros(CONTACT_WRENCH_SIZE))).get_output_port())


VARIANTS = {"station": station.add_force_sensor, "python_wrench_cpp_hold": python_wrench_cpp_hold,
            "cpp_held_contacts": cpp_held_contacts, "no_sensor": no_sensor}


def tick_times(variant: str, duration: float) -> np.ndarray:
    """Wall time (s) of each tick of the sampled loop with the sensor ``variant`` (loggers once per run)."""
    original = station.add_force_sensor
    station.add_force_sensor = VARIANTS[variant]
    try:
        _, simulator = _sampled_simulator(duration, (f"output.log_period={duration}",))
    finally:
        station.add_force_sensor = original
    times = tick_wall_times(simulator, duration)
    _one_step_per_tick(simulator, duration)
    return times


def measure(repeats: int, duration: float) -> dict:
    phases = {"approach": slice(0, round(APPROACH_END / TICK)), "contact": slice(round(CONTACT_START / TICK), None)}
    runs = {variant: {phase: [] for phase in phases} for variant in VARIANTS}
    for _ in range(repeats):
        for variant in VARIANTS:
            times = tick_times(variant, duration)
            for phase, part in phases.items():
                if phase == "contact" and variant == "no_sensor":
                    continue
                runs[variant][phase].append(1e6 * float(np.median(times[part])))
    medians = {variant: {phase: statistics.median(values) for phase, values in by_phase.items() if values}
               for variant, by_phase in runs.items()}
    # each round's difference to the station's sensor in the same round: the machine's speed changes between rounds
    # (by up to ~1.5x), so a difference of medians over rounds compares machine states; paired it compares sensors
    differences = {variant: {phase: statistics.median(a - b for a, b in zip(values, runs["station"][phase]))
                             for phase, values in by_phase.items() if values}
                   for variant, by_phase in runs.items() if variant != "station"}
    return {"repeats": repeats, "duration_s": duration, "runs_us": runs, "median_tick_us": medians,
            "median_difference_to_station_us": differences}


def write_report(report: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "sensor.json").write_text(json.dumps(report, indent=2) + "\n")
    medians, paired = report["median_tick_us"], report["median_difference_to_station_us"]
    lines = [f"# The force sensor's cost per 1 kHz tick (median of {report['repeats']} interleaved rounds)", "",
             "`benchmarks/bench_sensor.py`: diagrams/paper_fig3_sampled_1khz.yaml with the station's sensor replaced "
             "by each variant (the module docstring says what each is); each cell the median over the rounds of the "
             "run's median tick wall time (µs) and, in brackets, the median over the rounds of its difference to the "
             "station's sensor in the same round (the machine's speed changes between rounds).", "",
             "| sensor | approach (t < 1.9 s) | in contact (t ≥ 2.1 s) |", "|---|---:|---:|"]
    for variant, by_phase in medians.items():
        cells = []
        for phase in ("approach", "contact"):
            if phase not in by_phase:
                cells.append("—")
            elif variant == "station":
                cells.append(f"{by_phase[phase]:.0f}")
            else:
                cells.append(f"{by_phase[phase]:.0f} ({paired[variant][phase]:+.0f})")
        lines.append(f"| `{variant}` | {' | '.join(cells)} |")
    (out / "sensor.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if not args.duration > CONTACT_START + 0.2:
        parser.error(f"--duration must exceed {CONTACT_START + 0.2} s (the contact phase is timed)")
    write_report(measure(args.repeats, args.duration), args.out)


if __name__ == "__main__":
    main()
