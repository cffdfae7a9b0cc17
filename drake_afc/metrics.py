"""The figures a run is judged by, computed from its logged signals (SI units)."""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np

from drake_afc.math.adaptive_law import JOINT2
from drake_afc.math.force_loop import approach_speed_bound_at
from drake_afc.math.null_clamp import unavoidable_joint_speed
from drake_afc.math.pose_error import orientation_error_angle
from drake_afc.math.task_state import (
    DESIRED_ANGULAR_VELOCITY,
    DESIRED_LINEAR_VELOCITY,
    rotation_from_quaternion_wxyz,
)
from drake_afc.systems.fuzzy_adaptive_controller_config import TaskNullLawConfig


def value_at(times: np.ndarray, values: np.ndarray, t: float):
    """The logged sample at or just after ``t`` (the last one if ``t`` is past the end)."""
    index = min(int(np.searchsorted(times, t - 1e-12)), len(times) - 1)
    return values[index]


def tracking_errors(task_pose: np.ndarray, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample position error norm (m) and orientation error angle (rad) between two logs
    (rows: samples; task_pose 7 columns, desired 19 columns)."""
    position = np.linalg.norm(task_pose[:, :3] - desired[:, :3], axis=1)
    angle = np.array([orientation_error_angle(rotation_from_quaternion_wxyz(a[3:7]), rotation_from_quaternion_wxyz(b[3:7]))
                      for a, b in zip(task_pose, desired)])
    return position, angle


def paper_errors_at(plan, times: np.ndarray, task_pose: np.ndarray, t: float) -> tuple[float, float]:
    """(position error (m), orientation error angle (rad)) of the logged pose at ``t`` (s) against the plan WITHOUT
    its initial-error correction: the paper's desired trajectory, against which the claim "the initial errors
    converge in 1 s" is made (the corrected reference the controller tracks is not the yardstick)."""
    paper_plan = dataclasses.replace(plan, correction=None)
    sample_time, pose = value_at(times, times, t), value_at(times, task_pose, t)
    position, angle = tracking_errors(pose[None], paper_plan.evaluate(float(sample_time)).pack()[None])
    return float(position[0]), float(angle[0])


def first_time_above(times: np.ndarray, values: np.ndarray, threshold: float) -> float | None:
    above = np.nonzero(values > threshold)[0]
    return float(times[above[0]]) if len(above) else None


def settling_time(times: np.ndarray, values: np.ndarray, target: float, tolerance: float, start: float) -> float | None:
    """Time after ``start`` from which |value - target| <= tolerance holds to the end; None if never."""
    mask = times >= start
    t, v = times[mask], values[mask]
    if len(t) == 0:
        return None
    outside = np.nonzero(np.abs(v - target) > tolerance)[0]
    if len(outside) == 0:
        return 0.0
    if outside[-1] == len(t) - 1:
        return None
    return float(t[outside[-1] + 1] - start)


def _rms_in(times: np.ndarray, values: np.ndarray, start: float, end: float):
    mask = (times >= start) & (times <= end)
    return float(np.sqrt(np.mean(values[mask] ** 2))) if np.any(mask) else None


def _nan_reduce(reduce, values: np.ndarray):
    """``reduce`` (np.nanmean, np.nanmax) over the finite samples; None when there is none."""
    return float(reduce(values)) if np.any(np.isfinite(values)) else None


def _finite_or_none(x):
    return None if x is None or not math.isfinite(x) else float(x)


def json_ready(value):
    """``value`` (nested dicts, lists, numbers) with every NaN and inf replaced by None: strict JSON has neither,
    and a value that does not exist is null."""
    if isinstance(value, dict):
        return {key: json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def time_at_limit(times: np.ndarray, values: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Per column, the time (s) during which abs(value) >= limit: each sample counts for the interval up to
    the next one (zero-order hold of the logged signal; the last sample counts for nothing)."""
    at_limit = np.abs(values[:-1]) >= limits
    return np.diff(times) @ at_limit if len(times) > 1 else np.zeros(values.shape[1])


def first_limit_violation(times: np.ndarray, values: np.ndarray, limits: np.ndarray) -> tuple[float, int] | None:
    """(time (s), column) of the first sample where abs(value) > limit in some column (the column furthest past its
    limit at that sample), or None if no sample is. Resolved to the log's sampling."""
    beyond = np.abs(values) > limits
    rows = np.flatnonzero(beyond.any(axis=1))
    if rows.size == 0:
        return None
    row = int(rows[0])
    return float(times[row]), int(np.argmax(np.abs(values[row]) / limits))


def slide_metrics(plan, normal: np.ndarray, t_pose: np.ndarray, task_pose: np.ndarray, desired: np.ndarray,
                  t_wrench: np.ndarray, force: np.ndarray, desired_force: float) -> dict:
    """While the plan slides along the surface (plan.slide_start to its end): the largest tracking error in the
    surface plane (m; the force loop moves the desired pose only along ``normal``) and the largest force error
    (N, |f - F_d|). Both None without a slide or without samples in its window."""
    out = {"slide_tangential_error_max_m": None, "slide_force_error_max_n": None}
    if plan.slide is None:
        return out
    start, end = plan.slide_start, plan.slide_start + plan.slide_duration
    in_pose = (t_pose >= start) & (t_pose <= end)
    if np.any(in_pose):
        error = task_pose[in_pose, :3] - desired[in_pose, :3]
        out["slide_tangential_error_max_m"] = float(np.max(np.linalg.norm(
            error - np.outer(error @ normal, normal), axis=1)))
    in_wrench = (t_wrench >= start) & (t_wrench <= end)
    if np.any(in_wrench):
        out["slide_force_error_max_n"] = _nan_reduce(np.nanmax, np.abs(force[in_wrench] - desired_force))
    return out


OVERSHOOT_FRACTION, OVERSHOOT_FLOOR = 0.10, 0.2  # of F_d, N: the overshoot criterion's allowance


def overshoot_allowance(desired_force: float) -> float:
    """How far (N) the contact force may rise above F_d (N) after contact: max(10 % F_d, 0.2 N), the floor for
    small forces (a sensor's noise, the contact's first impact)."""
    return max(OVERSHOOT_FRACTION * float(desired_force), OVERSHOOT_FLOOR)


def within_overshoot(overshoot: float | None, desired_force: float) -> bool | None:
    """The overshoot criterion: the peak force after contact at most F_d + :func:`overshoot_allowance`, given the
    overshoot max(0, peak - F_d) (N; None without a contact: nothing to judge)."""
    return None if overshoot is None else bool(overshoot <= overshoot_allowance(desired_force))


def planned_task_velocity(desired_velocity: np.ndarray, nominal_velocity: np.ndarray, normal: np.ndarray,
                          speed_bound: float) -> np.ndarray:
    """The task velocity [v; w] (m/s, rad/s, W) the plan asks: the nominal plan's own (``nominal_velocity``, the
    approach toward the surface included) plus the force loop's shift of it along the unit ``normal`` (the desired
    minus the nominal, along n) clipped to +-``speed_bound`` (m/s), the force loop's approach speed bound
    (force_loop.approach_speed_bound_at; inf: no clip). What the plan and the force loop may ask by design, whatever
    the loop's filter did. The bound is on the force loop's shift: the plan's own motion along n is the plan."""
    velocity = np.array(desired_velocity, dtype=float)
    shift = float((velocity[:3] - np.asarray(nominal_velocity, dtype=float)[:3]) @ normal)
    clipped = min(max(shift, -speed_bound), speed_bound)
    velocity[:3] += (clipped - shift) * normal
    return velocity


def hold_speed_limit_fraction(controller) -> float:
    """The fraction of the velocity limits within which ``controller`` (a scenario's controller config) keeps its
    joint reference (speed_governor.fraction, the rest being headroom for the tracking error), 1 for a
    controller without such a bound: F5's yardstick, the joint-2 speed no self-motion within that bound removes,
    is measured against the speeds the controller allows itself, not against speeds it never commands."""
    fraction = controller.speed_governor.fraction if isinstance(controller, TaskNullLawConfig) else 0.0
    return float(fraction) if fraction > 0.0 else 1.0


_JOINT2_KEYS = ("joint2_unavoidable_velocity_max_after_1s_rad_per_s", "joint2_velocity_excess_max_after_1s_rad_per_s",
                "joint2_planned_unavoidable_velocity_max_after_1s_rad_per_s",
                "joint2_velocity_excess_over_plan_max_after_1s_rad_per_s")


class ApproachBound(typing.NamedTuple):
    """The force loop's approach speed bound as a run's scenario configures it: the arguments of
    force_loop.approach_speed_bound_at after the configuration (Jbar, Z, n), in its order."""

    velocity_limits: np.ndarray  # rad/s
    fraction: float  # force_loop.approach_speed_fraction
    held_joint: int | None  # the joint the controller's null task holds still (N2: joint 2), or None
    min_abs_z: float  # N2's |Z_j| threshold
    held_joint_speed: float | None  # force_loop.approach_held_joint_speed (rad/s), None: the hold alone


def approach_bound_of(scenario, velocity_limits: np.ndarray) -> ApproachBound | None:
    """The ``approach`` argument of :func:`joint2_hold_metrics` for ``scenario``, as drake_afc.diagram gives its
    adaptation; None without a force loop or without the bound."""
    loop, controller = scenario.force_loop, scenario.controller
    if not loop.enabled or loop.approach_speed_fraction is None:
        return None
    holds = isinstance(controller, TaskNullLawConfig) and controller.null_task.reference == "N2"
    return ApproachBound(np.asarray(velocity_limits, dtype=float), float(loop.approach_speed_fraction),
                         JOINT2 if holds else None, float(controller.null_task.joint2_min_abs_z) if holds else 0.1,
                         loop.approach_held_joint_speed)


def planned_joint2_floor(d, desired_velocity: np.ndarray, nominal_velocity: np.ndarray, normal, approach,
                         velocity_limits: np.ndarray) -> tuple[float, float]:
    """(F5's yardstick at one sample: the joint-2 speed (rad/s) that no self-motion within ``velocity_limits`` removes
    from the planned task motion (:func:`planned_task_velocity`), the force loop's approach speed bound (m/s) it
    was clipped to) at the Decomposition ``d``; ``approach`` as :func:`joint2_hold_metrics`' (None: no bound)."""
    bound = np.inf
    if approach is not None:
        bound = approach_speed_bound_at(d.J_bar, d.Z, normal, *approach)
    planned = planned_task_velocity(desired_velocity, nominal_velocity, normal, bound)
    return unavoidable_joint_speed(d.J_bar @ planned, d.Z, JOINT2, velocity_limits), bound


def joint2_hold_metrics(projector, times: np.ndarray, state: np.ndarray, velocity_limits: np.ndarray,
                        start: float = 1.0, desired_velocity: np.ndarray | None = None,
                        nominal_velocity: np.ndarray | None = None, normal=None, approach=None) -> dict:
    """F5 where the null space cannot hold joint 2: after ``start`` (s), the largest joint-2 speed that no
    self-motion within ``velocity_limits`` (rad/s) could have removed (null_clamp.unavoidable_joint_speed at the
    measured configuration, nominal kinematics) and the largest excess of abs(qdot_2) over it (rad/s), for two task
    motions:

    - the measured one (``joint2_unavoidable_...``, ``joint2_velocity_excess_...``): it moves with the controller,
      so a force loop that dives faster than it should makes its own joint-2 speed look unavoidable;
    - the planned one (``joint2_planned_unavoidable_...``, ``joint2_velocity_excess_over_plan_...``), from
      ``desired_velocity`` (rows [v; w] per sample of ``times``, the logged desired task velocity) whose force-loop
      shift from ``nominal_velocity`` (the same rows of the nominal plan; None: the desired is the plan) is clipped
      along ``normal`` to the force loop's speed bound (:func:`planned_task_velocity`; ``approach`` an
      :class:`ApproachBound`, None: no clip). F5's yardstick: what the plan asks, not what the controller
      did.

    None for a run shorter than ``start`` (the planned pair also without ``desired_velocity``).
    compute_metrics passes the bound the controller keeps its joint reference within (hold_speed_limit_fraction)."""
    out = dict.fromkeys(_JOINT2_KEYS)
    after = np.flatnonzero(times >= start)
    if not after.size:
        return out
    floor, excess, planned_floor, planned_excess = [], [], [], []
    for k in after:
        x = state[k]
        d = projector.compute(x[:7], x[7:14])
        speed = unavoidable_joint_speed(d.J_bar @ d.task_velocity, d.Z, JOINT2, velocity_limits)
        floor.append(speed)
        excess.append(abs(x[7 + JOINT2]) - speed)
        if desired_velocity is None:
            continue
        nominal = desired_velocity[k] if nominal_velocity is None else nominal_velocity[k]
        speed, _ = planned_joint2_floor(d, desired_velocity[k], nominal, normal, approach, velocity_limits)
        planned_floor.append(speed)
        planned_excess.append(abs(x[7 + JOINT2]) - speed)
    out.update(zip(_JOINT2_KEYS[:2], (float(max(floor)), float(max(excess)))))
    if planned_floor:
        out.update(zip(_JOINT2_KEYS[2:], (float(max(planned_floor)), float(max(planned_excess)))))
    return out


def _rows_at(ts: dict, name: str, times: np.ndarray) -> np.ndarray:
    """The rows of the logged signal ``name`` at ``times`` (s): each the last sample at or before its time."""
    logged = ts[f"{name}/t"]
    return ts[name][np.clip(np.searchsorted(logged, times - 1e-12), 0, len(logged) - 1)]


def compute_metrics(scenario, handles, ts: dict) -> dict:
    """metrics.json of a run (keys end in their unit; None where a value does not exist, e.g. the errors at 1 s of a
    shorter run)."""
    n = handles.surface_normal
    desired_force = scenario.force_loop.desired_force
    t_wrench = ts["contact_wrench/t"]
    force = -ts["contact_wrench"][:, :3] @ n  # f >= 0 pushes the robot back along -n
    t_pose = ts["task_pose/t"]
    position_error, orientation_error = tracking_errors(ts["task_pose"], ts["desired_task_state"])
    contact_time = first_time_above(t_wrench, force, scenario.force_loop.contact_threshold)
    end = scenario.simulation_duration
    last_second = t_wrench >= end - 1.0
    final_window = t_wrench >= end - 0.1

    plant = handles.projector.nominal_plant  # the arm's limits, as the robot's model file gives them
    velocity_limits = plant.GetVelocityUpperLimits()[:7]
    effort_limits = plant.GetEffortUpperLimits()[:7]
    qdot = ts["state"][:, 7:14]
    t_state = ts["state/t"]
    commanded = ts["commanded_torque"]
    free = t_pose <= scenario.trajectory.contact_time
    reaches_1s = t_pose[-1] >= 1.0 - 1e-9  # "at 1 s" does not exist for a shorter run
    errors_at_1s = paper_errors_at(handles.plan, t_pose, ts["task_pose"], 1.0) if reaches_1s else None
    metrics = {
        "scenario": scenario.name,
        "controller": type(scenario.controller).__name__,
        "true_stiffness_n_per_m": scenario.surface.stiffness,
        "desired_force_n": desired_force,
        "simulation_duration_s": end,
        "first_contact_time_s": contact_time,
        # nan-aware: a sensor dropout (faults.sensor_dropout, mode "nan") logs NaN samples, which carry no force.
        "contact_force_final_n": _nan_reduce(np.nanmean, force[final_window]),
        "force_error_final_n": _nan_reduce(np.nanmean, force[final_window] - desired_force),
        "force_max_abs_error_last_second_n": _nan_reduce(np.nanmax, np.abs(force[last_second] - desired_force)),
        "force_samples_missing": int(np.count_nonzero(~np.isfinite(force))),
        "position_error_at_1s_m": float(errors_at_1s[0]) if reaches_1s else None,
        "orientation_error_at_1s_rad": float(errors_at_1s[1]) if reaches_1s else None,
        # T_c of the planned initial-error correction (0: none, a step or no error): F1 at 1 s needs T_c <= 1 s
        "initial_error_correction_s": float(handles.plan.correction.duration) if handles.plan.correction else 0.0,
        # the self-motion it was timed for: "none" (joint 2 held, Jbar alone), "speed_weighted" or "hold"
        "initial_error_correction_null_motion": handles.plan.correction.null_motion if handles.plan.correction
        else "none",
        # why that one (correction.null_motion: auto's choice; "" for a fixed choice)
        "initial_error_correction_reason": handles.plan.correction.reason if handles.plan.correction else "",
        "position_error_max_m": float(np.max(position_error)),
        "position_error_max_after_1s_free_motion_m": float(np.max(position_error[free & (t_pose >= 1.0)]))
        if np.any(free & (t_pose >= 1.0)) else None,
        "position_error_rms_last_second_before_contact_m": _rms_in(
            t_pose, position_error, scenario.trajectory.contact_time - 1.0, scenario.trajectory.contact_time),
        "position_error_final_m": float(position_error[-1]),
        "orientation_error_final_rad": float(orientation_error[-1]),
        "joint2_velocity_max_after_1s_rad_per_s": float(np.max(np.abs(qdot[t_state >= 1.0, 1])))
        if np.any(t_state >= 1.0) else None,
        "max_joint_velocity_ratio": float(np.max(np.abs(qdot) / velocity_limits)),
        # where a robot that stops at its first velocity-limit violation would have stopped (null: never)
        "first_velocity_limit_violation_s": None,
        "first_velocity_limit_violation_joint": None,
        "max_torque_ratio": float(np.max(np.abs(commanded) / effort_limits)),
        "torque_saturated_fraction": float(np.mean(np.any(np.abs(commanded) >= effort_limits, axis=1))),
        # The commanded torque is saturated at the effort limits before the plant (station.add_torque_saturation).
        "torque_saturation_time_per_joint_s": [float(x) for x in time_at_limit(
            ts["commanded_torque/t"], commanded, effort_limits)],
    }
    violation = first_limit_violation(t_state, qdot, velocity_limits)
    if violation is not None:
        metrics["first_velocity_limit_violation_s"] = violation[0]
        metrics["first_velocity_limit_violation_joint"] = violation[1] + 1  # joints numbered 1-7, as the paper's
    # How close the run came to a singularity: the projector's smallest manipulability and, with the guard, the time
    # its blend was on (the guard slows the tracking there: a task whose path runs through it may not reach F_d).
    metrics["manipulability_min"] = float(np.min(ts["manipulability"][:, 0]))
    if "singular_blend" in ts:
        metrics["singular_region_time_s"] = float(time_at_limit(
            ts["singular_blend/t"], ts["singular_blend"], np.array([np.finfo(float).tiny]))[0])
    metrics["joint2_hold_speed_limit_fraction"] = hold_speed_limit_fraction(scenario.controller)
    twist = slice(DESIRED_LINEAR_VELOCITY, DESIRED_ANGULAR_VELOCITY + 3)
    metrics.update(joint2_hold_metrics(handles.projector, t_state, ts["state"],
                                       metrics["joint2_hold_speed_limit_fraction"] * velocity_limits,
                                       desired_velocity=_rows_at(ts, "desired_task_state", t_state)[:, twist],
                                       nominal_velocity=_rows_at(ts, "nominal_task_state", t_state)[:, twist]
                                       if "nominal_task_state" in ts else None,
                                       normal=n, approach=approach_bound_of(scenario, velocity_limits)))
    if contact_time is not None:
        metrics["position_error_max_after_contact_m"] = float(np.max(position_error[t_pose >= contact_time]))
        after = t_wrench >= contact_time
        metrics["force_settling_time_s"] = settling_time(t_wrench, force, desired_force, 0.05 * desired_force,
                                                         contact_time)
        metrics["force_peak_after_contact_n"] = _nan_reduce(np.nanmax, force[after])
        metrics["force_overshoot_n"] = float(max(0.0, np.nanmax(force[after]) - desired_force))
    else:
        metrics["force_settling_time_s"] = None
        metrics["force_peak_after_contact_n"] = None
        metrics["force_overshoot_n"] = None
        metrics["position_error_max_after_contact_m"] = None
    metrics.update(slide_metrics(handles.plan, n, t_pose, ts["task_pose"], ts["desired_task_state"], t_wrench,
                                 force, desired_force))
    if "stiffness_estimate" in ts:
        k_hat = ts["stiffness_estimate"][:, 0]
        status = ts["estimator_status"][-1]
        metrics["stiffness_estimate_final_n_per_m"] = float(k_hat[-1])
        metrics["stiffness_error_final_n_per_m"] = float(k_hat[-1] - scenario.surface.stiffness)
        # below K_e the ideal position x_e + F_d / K_hat lies too deep: the force overshoots (Fig. 4's large eta)
        metrics["stiffness_estimate_min_n_per_m"] = float(np.min(k_hat))
        metrics["stiffness_settling_time_s"] = settling_time(
            ts["stiffness_estimate/t"], k_hat, scenario.surface.stiffness, 0.01 * scenario.surface.stiffness,
            contact_time) if contact_time is not None else None
        metrics["stiffness_updates"] = int(status[0])
        metrics["theorem2_bound_violations"] = int(status[1])
        metrics["stiffness_clamped_updates"] = int(status[2])  # updates cut by [stiffness_min, stiffness_max]
        metrics["stability_bound_final_per_m2"] = _finite_or_none(ts["stability_bound"][-1, 0])
    return metrics
