"""Writes diagrams/generalisation.yaml: the seeded random sample of tasks of the generalisation study.

Each task is a start posture drawn uniformly from the joint ranges (rejected where the manipulability of the tool
point is below 0.02 or the tool is lower than 0.3 m, and where the plan is out of the arm's reach: no joint
configuration puts the tool at the plan's start pose (q(0)'s pose shifted by the paper's initial error), at its end or
at the pressed point F_d / K_e inside the surface, found by Drake's InverseKinematics from q(0)), and where the
paper's initial error cannot be corrected within 1 s even with every joint at its full velocity limit
(drake_afc.correction.fastest_correction_time > 1 s: F1 is then out of every controller's reach), a surface
stiffness K_e log-uniform in [100, 10 000] N/m, a
desired force F_d in [2, 20] N, a payload in [0, 3] kg, per-link mass errors x[0.7, 1.3] (unknown to the
controllers) and a surface tilted up to 20 deg about a random horizontal axis, all with the force loop's
normalised step. The paper's initial error is kept; contact at 2 s, 3.5 s horizon. Every controller runs every task (a sweep matrix).

    .venv/bin/python tools/generalisation_cases.py                 # rewrites diagrams/generalisation.yaml
    .venv/bin/python tools/generalisation_cases.py --out diagrams/generalisation_1khz.yaml \
        --controllers model_free,nominal_prior,reference --control-period 0.001   # the same tasks at a 1 ms tick
    .venv/bin/python tools/generalisation_cases.py --out diagrams/generalisation_beyond.yaml --count 12 \
        --controllers model_free --beyond-filters     # starts the filters reject: is the run still safe?
    .venv/bin/drake-afc sweep diagrams/generalisation.yaml --out results/generalisation --workers 2
    .venv/bin/python tools/generalisation_report.py results/generalisation --out docs/generalisation.md
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from drake_afc.correction import correction_hold_slowdown, fastest_correction_time, plan_initial_error_correction
from drake_afc.scenario_plan import nominal_plan_for, plan_from_initial_pose
from drake_afc.math.adaptive_law import JOINT2, NullReference, damped_inverse
from drake_afc.math.null_clamp import limit_null_reference
from drake_afc.plant_builder import TOOL_FRAME, build_nominal_plant
from drake_afc.reach import reachable
from drake_afc.scenario import OutputConfig, load_scenario
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy
from drake_afc.systems.projector import TaskNullSpaceProjector

MIN_MANIPULABILITY = 0.02
# --beyond-filters: the tasks the study rejects for a near-singular start or a slow correction (the posture still at
# least this manipulable, the plan within reach), to check that a run there stays safe and says what it misses
BEYOND_MIN_MANIPULABILITY = 0.005
# --singular-passages: the tasks within the study's filters whose plan, walked kinematically, passes a manipulability
# below this (the singularity guard's band ends at 2e-3: its w_leave)
SINGULAR_PASSAGE = 2e-3
WRIST, WRIST_BAND = 5, 15.0  # q_6 (index 5), whose 0 is the wrist singularity; deg
MIN_TOOL_HEIGHT = 0.3  # m
MAX_FASTEST_CORRECTION = 1.0  # s: F1 asks for the initial error to be gone at 1 s
LOG_PERIOD = OutputConfig().log_period  # s, the scenario's default log sampling
# --slide: the tool slides along the surface from SLIDE_DELAY after the contact over SLIDE_DURATION, and the run
# goes on SLIDE_REST after the slide's end
SLIDE_DELAY, SLIDE_DURATION, SLIDE_REST = 0.5, 1.5, 0.5  # s
CONTACT_TIME, HORIZON = 2.0, 3.5  # s
JOINT_RANGE_FRACTION = 0.9  # draw inside 90 % of each joint range (the continuous plant has no joint stops)

CONTROLLERS = {
    "model_free": "controller=!AdaptiveFuzzy {}",
    "nominal_prior": "controller=!AdaptiveFuzzy {initial_weights: {kind: nominal_prior}}",
    # the model-free start with each fixed self-motion during the initial-error correction (the default, auto,
    # chooses between the first two per task): joint 2 held, timed on Jbar; speed-weighted; joint 2 held, timed
    # as fast as the limits allow
    "held_correction": "controller=!AdaptiveFuzzy {correction: {null_motion: none}}",
    "weighted_correction": "controller=!AdaptiveFuzzy {correction: {null_motion: speed_weighted}}",
    "fast_correction": "controller=!AdaptiveFuzzy {correction: {null_motion: hold}}",
    "oracle": "controller=!Oracle {}",
    "reference": "controller=!ReferenceImpedance {force_mode: track}",
}

HEADER = """\
# Generalisation study{tick}: {count} seeded random tasks x {controllers} controllers (written by
# tools/generalisation_cases.py {arguments}; edit that tool, not this file).
#   .venv/bin/drake-afc sweep diagrams/{stem}.yaml --out results/{stem} --workers 2
#   .venv/bin/python tools/generalisation_report.py results/{stem}{sweep} --out docs/{stem}.md
"""


def tool_kinematics(plant, context, q: np.ndarray) -> tuple[float, float]:
    """(manipulability sqrt(det(J J^T)), tool height z (m)) of the tool point at q (rad)."""
    plant.SetPositions(context, q)
    frame = plant.GetFrameByName(TOOL_FRAME)
    J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, np.zeros(3),
                                          plant.world_frame(), plant.world_frame())
    height = plant.CalcRelativeTransform(context, plant.world_frame(), frame).translation()[2]
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0))), float(height)


def plan_poses(plant, q: np.ndarray, task: dict, scenario) -> list[RigidTransform]:
    """The plan's start and end poses and the pressed point F_d / K_e beyond the end, for start posture ``q`` of
    the nominal ``plant``."""
    normal = np.asarray(task["surface.normal"], dtype=float)
    t = scenario.trajectory
    plan = plan_from_initial_pose(plant, q, normal, t.descent, t.contact_time, t.profile,
                                  t.initial_position_offset, t.initial_rotation_offset)
    depth = task["force_loop.desired_force"] / task["surface.stiffness"]
    rotation = RotationMatrix(plan.rotation)
    return [RigidTransform(rotation, plan.start_position), RigidTransform(rotation, plan.end_position),
            RigidTransform(rotation, plan.end_position + depth * normal)]


def fastest_correction(plant, q: np.ndarray, scenario) -> float:
    """drake_afc.correction.fastest_correction_time (s) of the paper's initial error from start posture ``q`` of the
    nominal ``plant`` (the plan's position does not depend on the surface, only its end does)."""
    c = scenario.projector
    projector = TaskNullSpaceProjector(plant, TOOL_FRAME, c.null_scaling, c.singular_threshold, c.max_damping)
    return fastest_correction_time(projector, nominal_plan_for(scenario, plant, q), q)


def hold_slowdown(plant, q: np.ndarray, scenario) -> float:
    """drake_afc.correction.correction_hold_slowdown of the paper's initial error from start posture ``q`` (what
    ``correction.null_motion: auto`` decides on), with the scenario's correction speed fraction and ramp."""
    c, t = scenario.projector, scenario.trajectory
    projector = TaskNullSpaceProjector(plant, TOOL_FRAME, c.null_scaling, c.singular_threshold, c.max_damping)
    return correction_hold_slowdown(projector, nominal_plan_for(scenario, plant, q), q, t.correction_speed_fraction,
                                    t.correction_ramp_time)


def path_manipulability(plant, q: np.ndarray, scenario, step: float = 1e-3) -> float:
    """The smallest manipulability (sqrt(det(J J^T))) along the plan from start posture ``q`` (rad) of the nominal
    ``plant``, walked as the defaults' reference moves: the planned initial-error correction and the descent to the
    study's contact at CONTACT_TIME, in steps of ``step`` s, at the joint velocity a + Z^T v_r of the reference
    task velocity xdot_d + Lambda e (a = Jbar of it; e the pose error, Lambda the default sliding slopes), v_r
    N2's hold of joint 2 (its damped division) clamped by the limit-aware clamp and the whole motion scaled by the
    governor (the default speed_governor.fraction of the velocity limits). A prediction of the path the controller
    takes, to find starts whose path passes near a singularity."""
    scenario = dataclasses.replace(scenario, trajectory=dataclasses.replace(scenario.trajectory,
                                                                            contact_time=CONTACT_TIME))
    c, t = scenario.projector, scenario.trajectory
    projector = TaskNullSpaceProjector(plant, TOOL_FRAME, c.null_scaling, c.singular_threshold, c.max_damping)
    plan = plan_initial_error_correction(projector, nominal_plan_for(scenario, plant, q), q,
                                         t.correction_speed_fraction, t.correction_ramp_time)
    defaults = AdaptiveFuzzy()
    slope = np.asarray(defaults.sliding_slope, dtype=float)
    limits = defaults.speed_governor.fraction * np.asarray(plant.GetVelocityUpperLimits(), dtype=float)
    zero = np.zeros(7)
    q = np.array(q, dtype=float)
    least = math.inf
    for time in np.arange(0.0, CONTACT_TIME, step):
        d = projector.compute(q, zero)
        least = min(least, float(d.manipulability))
        desired = plan.evaluate(float(time))
        angle_axis = RotationMatrix(desired.rotation @ d.rotation.T).ToAngleAxis()
        error = np.concatenate([desired.position - d.position, angle_axis.angle() * angle_axis.axis()])
        a = d.J_bar @ (np.concatenate([desired.linear_velocity, desired.angular_velocity]) + slope * error)
        z_min = defaults.null_task.joint2_min_abs_z
        hold = NullReference(-a[JOINT2] * damped_inverse(float(d.Z[JOINT2]), z_min)[0], 0.0)
        qdot = a + d.Z * limit_null_reference(hold, a, zero, d.Z, zero, limits).v_r
        q = q + step * min(1.0, float(np.min(limits / np.maximum(np.abs(qdot), 1e-300)))) * qdot
    return min(least, float(projector.compute(q, zero).manipulability))


def draw_tasks(count: int, seed: int, rejected: dict | None = None, beyond_filters: bool = False,
               singular_passages: bool = False) -> list[dict]:
    """``count`` tasks (overrides per task) from the seeded generator; ``rejected`` counts the draws rejected per
    reason. A task out of reach (or whose initial error the limits cannot correct in 1 s) is rejected after all
    its values are drawn, so the accepted tasks are those a generator without that rule draws. ``beyond_filters``:
    instead, only the tasks within reach that the study rejects for a start less manipulable than
    MIN_MANIPULABILITY (down to BEYOND_MIN_MANIPULABILITY) or a correction slower than MAX_FASTEST_CORRECTION.
    ``singular_passages``: tasks whose wrist starts within WRIST_BAND of its singularity (q_6 drawn uniformly in
    [-WRIST_BAND, WRIST_BAND], the start at least BEYOND_MIN_MANIPULABILITY manipulable, the study's other rules)
    and whose plan, walked kinematically (:func:`path_manipulability`), passes a manipulability below
    SINGULAR_PASSAGE: wrist passages, which the study's own sample hardly holds."""
    least = BEYOND_MIN_MANIPULABILITY if beyond_filters or singular_passages else MIN_MANIPULABILITY
    plant = build_nominal_plant()
    context = plant.CreateDefaultContext()
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    mid, half = 0.5 * (lower + upper), 0.5 * JOINT_RANGE_FRACTION * (upper - lower)
    rng = np.random.default_rng(seed)
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "diagrams" / "paper_fig3.yaml")
    rejected = {} if rejected is None else rejected
    tasks = []
    while len(tasks) < count:
        q = rng.uniform(mid - half, mid + half)
        if singular_passages:
            q[WRIST] = np.deg2rad(rng.uniform(-WRIST_BAND, WRIST_BAND))
        manipulability, height = tool_kinematics(plant, context, q)
        if manipulability < least or height < MIN_TOOL_HEIGHT:
            rejected["posture"] = rejected.get("posture", 0) + 1
            continue
        tilt = np.deg2rad(rng.uniform(0.0, 20.0))
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        normal = [float(np.sin(tilt) * np.cos(azimuth)), float(np.sin(tilt) * np.sin(azimuth)), float(-np.cos(tilt))]
        task = {
            "robot.initial_joint_positions_deg": [round(float(v), 3) for v in np.rad2deg(q)],
            "surface.stiffness": round(float(np.exp(rng.uniform(np.log(100.0), np.log(1e4)))), 1),
            "force_loop.desired_force": round(float(rng.uniform(2.0, 20.0)), 2),
            "robot.payload_mass": round(float(rng.uniform(0.0, 3.0)), 3),
            "robot.link_mass_scale": [round(float(v), 3) for v in rng.uniform(0.7, 1.3, 7)],
            "surface.normal": [round(v, 6) for v in normal],
            "_manipulability": manipulability,
        }
        if not reachable(plant, q, plan_poses(plant, q, task, scenario)):
            rejected["out of reach"] = rejected.get("out of reach", 0) + 1
            continue
        slow = fastest_correction(plant, q, scenario) > MAX_FASTEST_CORRECTION
        if beyond_filters and not (slow or manipulability < MIN_MANIPULABILITY):
            rejected["within the study's filters"] = rejected.get("within the study's filters", 0) + 1
            continue
        if slow and not beyond_filters:
            rejected["initial error not correctable in 1 s"] = rejected.get("initial error not correctable in 1 s", 0) + 1
            continue
        if singular_passages:
            task["_path_manipulability"] = path_manipulability(plant, q, scenario)
            if task["_path_manipulability"] >= SINGULAR_PASSAGE:
                rejected["no singular passage"] = rejected.get("no singular passage", 0) + 1
                continue
        tasks.append(task)
    return tasks


def slide_along(normal, length: float, seed: int, index: int) -> list[float]:
    """A displacement of ``length`` m in the plane of ``normal``, in a direction drawn uniformly from a generator of
    its own (seeded by the study's seed and the task's index, so that the tasks are those of the study without
    slides)."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    angle = np.random.default_rng([seed, index, 1]).uniform(0.0, 2.0 * np.pi)
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return [round(float(x), 6) for x in length * (np.cos(angle) * u + np.sin(angle) * v)]


def sweep_yaml(tasks: list[dict], seed: int, rejected: dict, stem: str = "generalisation",
               controllers=tuple(CONTROLLERS), control_period: float | None = None, slide: float | None = None,
               beyond_filters: bool = False, singular_passages: bool = False, count: int | None = None) -> str:
    """The sweep file ``diagrams/<stem>.yaml``: ``controllers`` (names of CONTROLLERS) x ``tasks``, every case
    sampled at ``control_period`` (s; None: the continuous loop); with ``slide`` (m) each task's tool also slides
    that far along the surface (:func:`slide_along`) from SLIDE_DELAY after the contact over SLIDE_DURATION."""
    counts = ", ".join(f"{number} {reason}" for reason, number in rejected.items()) or "none"
    arguments = f"--seed {seed}"
    if stem != "generalisation":
        arguments += f" --out diagrams/{stem}.yaml"
    if tuple(controllers) != tuple(CONTROLLERS):
        arguments += f" --controllers {','.join(controllers)}"
    if control_period is not None:
        arguments += f" --control-period {control_period:g}"
    if slide is not None:
        arguments += f" --slide {slide:g}"
    if beyond_filters:
        arguments += " --beyond-filters"
    if singular_passages:
        arguments += " --singular-passages"
    if count is not None and count != 24:
        arguments += f" --count {count}"
    tick = "" if control_period is None else f" at a {control_period * 1e3:g} ms control tick"
    if slide is not None:
        tick += f" with a {slide * 100:g} cm slide along the surface"
    if beyond_filters:
        tick += " beyond its filters (near-singular starts, slow corrections)"
    if singular_passages:
        tick += (f" through wrist passages (q6(0) within {WRIST_BAND:g} deg of 0, the walked path below w = "
                 f"{SINGULAR_PASSAGE:g})")
    sweep = "" if stem == "generalisation" else f" --sweep diagrams/{stem}.yaml"
    header = HEADER.format(tick=tick, count=len(tasks), controllers=len(controllers), arguments=arguments, stem=stem,
                           sweep=sweep)
    horizon = HORIZON if slide is None else CONTACT_TIME + SLIDE_DELAY + SLIDE_DURATION + SLIDE_REST
    lines = [header + f"# draws rejected: {counts}",
             "base: paper_fig3.yaml",
             "overrides:",
             '  - "output.record_replay=false"',
             '  - "force_loop.normalized_step=0.5"',
             f'  - "trajectory.contact_time={CONTACT_TIME}"',
             f'  - "simulation_duration={horizon}"',
             '  - "max_wall_time=900"']
    if slide is not None:
        lines += [f'  - "trajectory.slide_delay={SLIDE_DELAY:g}"',
                  f'  - "trajectory.slide_duration={SLIDE_DURATION:g}"']
    if control_period is not None:
        lines.append(f'  - "control_period={control_period:g}"')
        if control_period > LOG_PERIOD:  # no log sample between two ticks (each would end an integrator step)
            lines.append(f'  - "output.log_period={control_period:g}"')
    lines += ["matrix:", "  controller:"]
    lines += [f'    {name}: ["{CONTROLLERS[name]}"]' for name in controllers]
    lines.append("  task:")
    for index, task in enumerate(tasks):
        if slide is not None:
            task = dict(task, **{"trajectory.slide": slide_along(task["surface.normal"], slide, seed, index)})
        overrides = ", ".join(f'"{key}={value}"' for key, value in task.items() if not key.startswith("_"))
        walked = (f"; along the walked path: {task['_path_manipulability']:.5f}" if "_path_manipulability" in task
                  else "")
        lines.append(f"    # manipulability at q(0): {task['_manipulability']:.4f}{walked}")
        lines.append(f"    task_{index:02d}: [{overrides}]")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=24)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "diagrams" / "generalisation.yaml"))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS),
                        help=f"comma-separated subset of {', '.join(CONTROLLERS)}")
    parser.add_argument("--control-period", type=float, default=None,
                        help="sample every case's controller at this tick (s); default: the continuous loop")
    parser.add_argument("--slide", type=float, default=None,
                        help="each task's tool also slides this far (m) along the surface in a random direction "
                             f"after the contact ({SLIDE_DELAY:g} s after it, over {SLIDE_DURATION:g} s)")
    parser.add_argument("--beyond-filters", action="store_true",
                        help="draw only tasks the study rejects for a start with manipulability in "
                             f"[{BEYOND_MIN_MANIPULABILITY:g}, {MIN_MANIPULABILITY:g}) or an initial error the limits "
                             f"cannot correct within {MAX_FASTEST_CORRECTION:g} s (the plan within reach)")
    parser.add_argument("--singular-passages", action="store_true",
                        help=f"draw wrist passages: q6(0) within {WRIST_BAND:g} deg of 0 (the start at least "
                             f"{BEYOND_MIN_MANIPULABILITY:g} manipulable) and the plan, walked kinematically, passing "
                             f"a manipulability below {SINGULAR_PASSAGE:g}")
    args = parser.parse_args(argv)
    if args.beyond_filters and args.singular_passages:
        parser.error("--beyond-filters and --singular-passages draw different samples: give one")
    controllers = [name for name in args.controllers.split(",") if name]
    unknown = sorted(set(controllers) - set(CONTROLLERS))
    if unknown or not controllers:
        parser.error(f"unknown controllers {unknown}; known: {', '.join(CONTROLLERS)}")
    rejected = {}
    tasks = draw_tasks(args.count, args.seed, rejected, args.beyond_filters, args.singular_passages)
    Path(args.out).write_text(sweep_yaml(tasks, args.seed, rejected, Path(args.out).stem, controllers,
                                         args.control_period, args.slide, args.beyond_filters,
                                         args.singular_passages, args.count))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
