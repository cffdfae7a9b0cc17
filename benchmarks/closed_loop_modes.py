"""The fastest modes of the continuous closed loop, and the state that dominates the RK3 error estimate.

What limits an explicit integrator's step on the adaptive paper loop: at a few instants of paper_fig3, the
diagram's derivative function is linearised by forward differences in all of its continuous states
(plant, trajectory adapter, the controller's weights), and the eigenvalues of largest modulus are listed with
the states their eigenvectors load most. RK3 is stable for h |lambda| below ~2.5 on the real axis (~1.7 on the
imaginary one); a ~1 ms step needs |lambda| below ~1700. Also reported: Drake's RK3 error estimate
|x_c1 - (x_c0 + h xdot_a)| of one step of h = 1 ms from that state, and its largest entry (the error control is
absolute with unit weights).

    .venv/bin/python benchmarks/closed_loop_modes.py [--times 0.5,2,4] [--variants working,constant_damping]

Writes benchmarks/results/closed_loop_modes.json and .md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from bench_closed_loop import PAPER, RESULTS
from bench_closed_loop import VARIANTS as CLOSED_LOOP_VARIANTS
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from drake_afc.diagram import build_diagram
from drake_afc.nonfinite import leaf_systems
from drake_afc.scenario import load_scenario

# the variants' overrides are bench_closed_loop's (same directory), so that both benchmarks study the same loops
VARIANTS = {
    "working": CLOSED_LOOP_VARIANTS["paper_fig3"],
    "constant_damping": CLOSED_LOOP_VARIANTS["paper_fig3_no_damping_rate_limit"],
}


def state_names(diagram, handles) -> list[str]:
    """A name for every continuous state of the diagram, in the diagram's order."""
    names = []
    layout = handles.controller.layout
    for system in leaf_systems(diagram):  # the station's plant too, in the diagram's state order
        n = system.num_continuous_states()
        if n == 0:
            continue
        if system is handles.sim.plant:
            names += [f"plant q{i + 1}" for i in range(n // 2)] + [f"plant v{i + 1}" for i in range(n // 2)]
        elif system is handles.controller:
            local = []
            for spec, shape, sl in zip(layout.specs, layout.theta_shapes, layout.theta_slices):
                local += [f"Theta_{spec.name}[{i},{j},{l}]" for i, j, l in np.ndindex(*shape)]
            local += [f"delta_hat[{i}]" for i in range(7)]
            names += local
        else:
            names += [f"{system.get_name()}[{i}]" for i in range(n)]
    return names


def analyse(variant: list[str], times: list[float], h_error: float = 1e-3) -> list[dict]:
    scenario = load_scenario(PAPER, ["output.record_replay=false", f"simulation_duration={max(times)}"] + variant)
    diagram, handles = build_diagram(scenario)
    names = state_names(diagram, handles)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.Initialize()
    derivatives = diagram.AllocateTimeDerivatives()
    rows = []
    for t in times:
        simulator.AdvanceTo(t)
        context = simulator.get_mutable_context()
        x0 = context.get_continuous_state_vector().CopyToVector()

        def f(time, x):
            context.SetTime(time)
            context.SetContinuousState(x)
            diagram.CalcTimeDerivatives(context, derivatives)
            return derivatives.CopyToVector().copy()

        f0 = f(t, x0)
        A = np.empty((x0.size, x0.size))
        for j in range(x0.size):
            step = 1e-7 * max(1.0, abs(x0[j]))
            x = x0.copy()
            x[j] += step
            A[:, j] = (f(t, x) - f0) / step
        eigenvalues, vectors = np.linalg.eig(A)
        order = np.argsort(-np.abs(eigenvalues))
        modes, seen = [], set()
        for k in order:
            key = (round(eigenvalues[k].real, 3), round(abs(eigenvalues[k].imag), 3))
            if key in seen:  # the conjugate of a listed pair
                continue
            seen.add(key)
            loads = np.abs(vectors[:, k])
            top = np.argsort(-loads)[:3]
            modes.append({"eigenvalue": [float(eigenvalues[k].real), float(abs(eigenvalues[k].imag))],
                          "modulus": float(abs(eigenvalues[k])), "states": [names[i] for i in top]})
            if len(modes) == 3:
                break
        # Drake's RK3 step (runge_kutta3_integrator.cc) and its error estimate, from (t, x0)
        h = h_error
        k1 = f0
        ka = f(t + h / 2, x0 + h / 2 * k1)
        kb = f(t + h, x0 - h * k1 + 2 * h * ka)
        x1 = x0 + h / 6 * (k1 + 4 * ka + kb)
        error = np.abs(x0 + h * ka - x1)
        worst = int(np.argmax(error))
        context.SetTime(t)
        context.SetContinuousState(x0)
        rows.append({"time_s": t, "modes": modes, "rk3_error_step_s": h, "rk3_error_max": float(error.max()),
                     "rk3_error_state": names[worst], "accuracy": scenario.simulator.accuracy})
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--times", default="0.5,2,4")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    times = [float(v) for v in args.times.split(",")]
    report = {name: analyse(VARIANTS[name], times) for name in args.variants.split(",") if name}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "closed_loop_modes.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# Fastest closed-loop modes of paper_fig3 and the RK3 error estimate of a 1 ms step", "",
             "Variants: " + "; ".join(f"`{name}`: {VARIANTS[name] or 'the working set'}" for name in report), "",
             "| variant | t (s) | fastest modes (1/s: real ± imag; the states they load most) | "
             "RK3 error of a 1 ms step (accuracy 1e-5) |", "|---|---:|---|---|"]
    for name, rows in report.items():
        for row in rows:
            modes = "<br>".join(f"{m['eigenvalue'][0]:.0f} ± {m['eigenvalue'][1]:.0f}j ({', '.join(m['states'])})"
                                for m in row["modes"])
            lines.append(f"| {name} | {row['time_s']:g} | {modes} | {row['rk3_error_max']:.2e} "
                         f"({row['rk3_error_state']}) |")
    (args.out / "closed_loop_modes.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
