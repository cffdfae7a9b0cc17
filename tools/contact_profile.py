"""The contact of one run, sample by sample: what the force loop asked, what the arm did, and F5's yardstick.

For a run folder written by ``drake-afc run`` (or a sweep's ``cases/<name>``: its scenario.yaml and timeseries.npz),
prints from ``--start`` to ``--end`` (s; default: 50 ms before the first contact to 0.7 s after it) every
``--stride``-th logged sample: the normal force f (N), K̂ (N/m), the force loop's x̂* and x_c (m, along the surface
normal n), the desired and the measured tool speed along n (m/s), the force loop's approach speed bound (m/s), Z_2
(the null space's joint-2 component, mass-normalised), abs(q̇₂) (rad/s), the joint-2 speed that no self-motion
within the controller's joint speed bound removes from the planned task motion (F5's yardstick,
drake_afc.metrics.joint2_hold_metrics) and abs(q̇₂)'s excess over it. Then the largest excess and when, and when
the force entered F3's band (5 % of F_d) for good.

    .venv/bin/drake-afc sweep diagrams/generalisation_test.yaml --out results/one --case '*task_14'
    .venv/bin/python tools/contact_profile.py results/one/cases/model_free__task_14
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from drake_afc.diagram import build_diagram
from drake_afc.math.adaptive_law import JOINT2
from drake_afc.math.task_state import DESIRED_ANGULAR_VELOCITY, DESIRED_LINEAR_VELOCITY
from drake_afc.metrics import _rows_at, approach_bound_of, hold_speed_limit_fraction, planned_joint2_floor
from drake_afc.scenario import load_scenario

_TWIST = slice(DESIRED_LINEAR_VELOCITY, DESIRED_ANGULAR_VELOCITY + 3)


def contact_profile(run: Path, start: float | None = None, end: float | None = None) -> dict:
    """The columns of the module docstring (arrays over the logged samples in [start, end]) and the summary."""
    scenario = load_scenario(run / "scenario.yaml")
    _, handles = build_diagram(scenario)
    ts = dict(np.load(run / "timeseries.npz"))
    n = scenario.surface.unit_normal()
    t = ts["state/t"]
    wrench = _rows_at(ts, "contact_wrench", t)
    f = -(wrench[:, :3] @ n)
    touching = np.flatnonzero(f > scenario.force_loop.contact_threshold)
    contact = float(t[touching[0]]) if touching.size else math.nan
    start = (contact - 0.05 if math.isfinite(contact) else t[0]) if start is None else start
    end = (contact + 0.7 if math.isfinite(contact) else t[-1]) if end is None else end
    rows = np.flatnonzero((t >= start) & (t <= end))
    limits = handles.projector.nominal_plant.GetVelocityUpperLimits()
    hold_limits = hold_speed_limit_fraction(scenario.controller) * limits
    approach = approach_bound_of(scenario, limits)
    desired = _rows_at(ts, "desired_task_state", t)[:, _TWIST]
    nominal = _rows_at(ts, "nominal_task_state", t)[:, _TWIST] if "nominal_task_state" in ts else desired
    loop = _rows_at(ts, "force_loop_state", t) if "force_loop_state" in ts else np.full((t.size, 5), math.nan)
    stiffness = _rows_at(ts, "stiffness_estimate", t)[:, 0] if "stiffness_estimate" in ts else np.full(t.size, math.nan)
    columns = {name: [] for name in ("t", "f", "K_hat", "x_star", "x_c", "desired_speed", "speed", "bound", "Z2",
                                     "qdot2", "planned_qdot2", "excess")}
    for k in rows:
        x = ts["state"][k]
        d = handles.projector.compute(x[:7], x[7:14])
        floor, bound = planned_joint2_floor(d, desired[k], nominal[k], n, approach, hold_limits)
        qdot2 = abs(float(x[7 + JOINT2]))
        for name, value in (("t", t[k]), ("f", f[k]), ("K_hat", stiffness[k]), ("x_star", loop[k, 1]),
                            ("x_c", loop[k, 2]), ("desired_speed", float(desired[k][:3] @ n)),
                            ("speed", float(d.task_velocity[:3] @ n)), ("bound", bound), ("Z2", d.Z[JOINT2]),
                            ("qdot2", qdot2),
                            ("planned_qdot2", floor), ("excess", qdot2 - floor)):
            columns[name].append(float(value))
    profile = {name: np.array(values) for name, values in columns.items()}
    worst = int(np.argmax(profile["excess"])) if rows.size else None
    band = 0.05 * scenario.force_loop.desired_force
    outside = np.flatnonzero((t >= contact) & (np.abs(f - scenario.force_loop.desired_force) > band))
    settled = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else math.nan
    profile["summary"] = {"first_contact_s": contact, "force_in_band_from_s": settled,
                          "excess_max_rad_per_s": None if worst is None else float(profile["excess"][worst]),
                          "excess_max_at_s": None if worst is None else float(profile["t"][worst])}
    return profile


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run folder (scenario.yaml, timeseries.npz)")
    parser.add_argument("--start", type=float, default=None)
    parser.add_argument("--end", type=float, default=None)
    parser.add_argument("--stride", type=int, default=3)
    args = parser.parse_args(argv)
    profile = contact_profile(args.run, args.start, args.end)
    print("t (s)   f (N)   K_hat   x_star   x_c      v_d,n   v_n     bound   Z_2     |qd2|   plan    excess")
    for k in range(0, profile["t"].size, max(1, args.stride)):
        print(f"{profile['t'][k]:6.3f} {profile['f'][k]:7.2f} {profile['K_hat'][k]:7.1f} {profile['x_star'][k]:8.4f} "
              f"{profile['x_c'][k]:8.4f} {profile['desired_speed'][k]:7.4f} {profile['speed'][k]:7.4f} "
              f"{profile['bound'][k]:7.4f} {profile['Z2'][k]:7.4f} {profile['qdot2'][k]:7.3f} "
              f"{profile['planned_qdot2'][k]:7.3f} "
              f"{profile['excess'][k]:+7.3f}")
    summary = profile["summary"]
    print(f"first contact {summary['first_contact_s']:.3f} s; the force within 5 % of F_d from "
          f"{summary['force_in_band_from_s']:.3f} s; abs(qdot_2) over the plan's yardstick by at most "
          f"{summary['excess_max_rad_per_s']:.3f} rad/s, at {summary['excess_max_at_s']:.3f} s")


if __name__ == "__main__":
    main()
