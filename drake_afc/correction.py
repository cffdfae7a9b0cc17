"""Planning the correction of the initial error: how long the straight correction from the tool pose at q(0) to the
plan's start takes at the joint velocity limits, with the self-motion the controller makes during it
(docs/method.md, "Initial error and its correction"). Walks the nominal kinematics (a TaskNullSpaceProjector);
:func:`drake_afc.diagram.build_diagram` plans a scenario's correction with it, the generalisation tools judge
tasks by it."""

from __future__ import annotations

import dataclasses
import logging
import math
import typing

import numpy as np
from pydrake.math import RotationMatrix

from drake_afc.math.adaptive_law import null_reference_speed_weighted
from drake_afc.math.joint_motion import least_peak_speed_ratio
from drake_afc.math.trajectory import InitialErrorCorrection, NominalPlan
from drake_afc.scenario import Scenario
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, Oracle

_log = logging.getLogger(__name__)

LONG_CORRECTION = 5.0  # s: a correction this slow means a near-singular or unreachable path (logged)


def plan_initial_error_correction(projector, plan: NominalPlan, q0, speed_fraction: float = 0.8,
                                  ramp: float = 0.2, steps: int = 50, null_motion: str = "none",
                                  reason: str = "") -> NominalPlan:
    """``plan`` with an InitialErrorCorrection from the tool pose at ``q0`` (rad) to the plan's start, timed so
    that the correction alone asks at most ``speed_fraction`` of the nominal plant's joint velocity limits.

    The duration follows from the motion: the correction's joint path is walked kinematically in ``steps``
    steps (dq = Jbar dx, the projector's inertia-weighted inverse, plus the self-motion the controller makes:
    ``null_motion = "hold"``, the limit-aware hold of joint 2, timed on the self-motion that leaves the joint
    speeds lowest (joint_motion.least_peak_speed_ratio), so that the clamp (null_clamp.limit_null_reference)
    always finds one within its bound; "speed_weighted", the controller's limit-weighted self-motion,
    adaptive_law.null_reference_speed_weighted; "none": none). A smooth trapezoid of duration T cruises at
    1 / (T - ramp), so its joint speeds peak at the path's largest per-joint slope max_i(|dq_i / dsigma| / v_i)
    over T - ramp, and T = ramp + slope / speed_fraction (at least 2 ramp).
    The correction records ``null_motion`` (what the controller must do during it) and ``reason`` (why that one,
    e.g. :class:`CorrectionChoice`'s). Without an initial error
    (below 1e-9 m and rad) the plan is returned unchanged.
    """
    position, rotation = correction_error(projector, plan, q0)
    if np.linalg.norm(position) < 1e-9 and np.linalg.norm(rotation) < 1e-9:
        return plan
    limits = np.asarray(projector.nominal_plant.GetVelocityUpperLimits(), dtype=float)
    weights = 1.0 / limits ** 2
    zero = np.zeros(7)

    def joint_rate(d, a):
        if null_motion == "speed_weighted":
            return a + d.Z * null_reference_speed_weighted(a, zero, d.Z, zero, weights).v_r
        if null_motion == "hold":
            return a + d.Z * least_peak_speed_ratio(a, d.Z, limits)[1]
        return a

    slope = peak_speed_ratio_along_correction(projector, -np.concatenate([position, rotation]), q0, joint_rate,
                                              steps)
    duration = max(2.0 * ramp, ramp + slope / float(speed_fraction))
    if duration > LONG_CORRECTION:
        _log.warning("the initial error correction takes %.3g s at %g of the joint velocity limits: the straight "
                     "path from the tool pose at q(0) to the plan's start passes near a singularity or out of the "
                     "arm's reach", duration, speed_fraction)
    return dataclasses.replace(plan, correction=InitialErrorCorrection(position, rotation, duration, ramp, null_motion,
                                                                         reason))


def correction_error(projector, plan: NominalPlan, q0) -> tuple[np.ndarray, np.ndarray]:
    """(position (m), rotation vector (rad)) of the tool pose at ``q0`` (nominal kinematics) relative to ``plan``'s
    start, world frame: what an initial-error correction removes."""
    d = projector.compute(np.asarray(q0, dtype=float), np.zeros(7))
    angle_axis = RotationMatrix(d.rotation @ plan.rotation.T).ToAngleAxis()
    return d.position - plan.start_position, angle_axis.angle() * angle_axis.axis()


def peak_speed_ratio_along_correction(projector, rate: np.ndarray, q0, joint_rate, steps: int = 50) -> float:
    """The largest max_i |dq_i / dsigma| / v_max,i along the straight correction walked kinematically from ``q0``
    in ``steps`` steps, where ``rate`` = dx / dsigma (6, task rows) and ``joint_rate(d, a)`` turns the task part
    a = Jbar rate at the Decomposition d into the joint rate dq / dsigma (the self-motion added)."""
    limits = np.asarray(projector.nominal_plant.GetVelocityUpperLimits(), dtype=float)
    q = np.array(q0, dtype=float)
    zero = np.zeros(7)
    d = projector.compute(q, zero)
    slope = 0.0
    for k in range(steps + 1):
        dq = joint_rate(d, d.J_bar @ rate)
        slope = max(slope, float(np.max(np.abs(dq) / limits)))
        if k < steps:
            q = q + dq / steps
            d = projector.compute(q, zero)
    return slope


def fastest_correction_time(projector, plan: NominalPlan, q0, steps: int = 50) -> float:
    """A yardstick for F1 (s): how long the straight correction from the tool pose at ``q0`` to ``plan``'s start
    takes at least when every joint may run at its full velocity limit and, at each point of the path, the
    self-motion makes the joints as slow as it can (joint_motion.least_peak_speed_ratio), with no speed ramps:
    the largest peak speed ratio along the walked path, per unit of correction. 0 without an initial error."""
    position, rotation = correction_error(projector, plan, q0)
    rate = -np.concatenate([position, rotation])
    if np.linalg.norm(rate) < 1e-9:
        return 0.0
    limits = np.asarray(projector.nominal_plant.GetVelocityUpperLimits(), dtype=float)

    def joint_rate(d, a):
        return a + d.Z * least_peak_speed_ratio(a, d.Z, limits)[1]

    return peak_speed_ratio_along_correction(projector, rate, q0, joint_rate, steps)


def correction_null_motion(scenario: Scenario) -> str:
    """The self-motion the scenario's controller makes during a planned correction (what the correction is timed
    on): a Theorem-1 controller (AdaptiveFuzzy, Oracle) holding joint 2 (N2) makes its correction.null_motion
    ("hold" only with the limit-aware clamp, speed_governor.fraction > 0: without it the hold is not limited
    and the correction is timed on Jbar alone; "auto" still to be resolved, :func:`resolve_correction_null_motion`);
    any other controller "none" (Jbar alone)."""
    config = scenario.controller
    if isinstance(config, (AdaptiveFuzzy, Oracle)) and config.null_task.reference == "N2":
        if config.correction.null_motion == "hold" and config.speed_governor.fraction <= 0.0:
            return "none"
        return config.correction.null_motion
    return "none"


def correction_durations(projector, plan: NominalPlan, q0, speed_fraction: float = 0.8,
                         ramp: float = 0.2) -> tuple[float, float]:
    """(T_c with joint 2 held, timed on Jbar; T_c speed-weighted) in s of the correction from the tool pose at
    ``q0`` to ``plan``'s start (:func:`plan_initial_error_correction`); (0, 0) without an initial error."""
    held = plan_initial_error_correction(projector, plan, q0, speed_fraction, ramp, null_motion="none").correction
    if held is None:
        return 0.0, 0.0
    weighted = plan_initial_error_correction(projector, plan, q0, speed_fraction, ramp,
                                             null_motion="speed_weighted").correction
    return float(held.duration), float(weighted.duration)


def correction_hold_slowdown(projector, plan: NominalPlan, q0, speed_fraction: float = 0.8,
                             ramp: float = 0.2) -> float:
    """How much longer the correction from the tool pose at ``q0`` to ``plan``'s start takes with joint 2 held
    (timed on Jbar) than with the speed-weighted self-motion (:func:`plan_initial_error_correction`): the ratio of
    the two durations, 1 without an initial error."""
    held, weighted = correction_durations(projector, plan, q0, speed_fraction, ramp)
    return 1.0 if held == 0.0 else held / weighted


class CorrectionChoice(typing.NamedTuple):
    """What ``correction.null_motion: auto`` chose (:func:`choose_correction_null_motion`)."""

    null_motion: str  # "none" (joint 2 held, timed on Jbar) or "speed_weighted"
    reason: str  # why, in a sentence (recorded in the plan's InitialErrorCorrection and metrics.json)


def choose_correction_null_motion(held: float, weighted: float, slowdown: float,
                                  deadline: float = math.inf) -> CorrectionChoice:
    """``correction.null_motion: auto`` from the correction's durations (s) with joint 2 held (``held``) and
    speed-weighted (``weighted``):

    1. "speed_weighted" if the held correction ends after ``deadline`` (s; F1 asks for the initial error to be
       gone at 1 s) and the speed-weighted one is shorter: the hold is not worth missing the deadline;
    2. "speed_weighted" if holding makes the correction more than ``slowdown`` (>= 1) times longer;
    3. else "none", and where the held correction ends after the deadline the reason says why the hold is kept
       (the speed-weighted one is no shorter: the joint that limits it is one the self-motion cannot help, e.g.
       the elbow of an SRS arm, Z_4 = 0)."""
    if held > deadline and weighted < held:
        return CorrectionChoice("speed_weighted", f"held {held:.3g} s ends after the {deadline:g} s deadline, "
                                f"speed-weighted {weighted:.3g} s")
    if held > slowdown * weighted:
        return CorrectionChoice("speed_weighted", f"held {held:.3g} s, more than {slowdown:g} times the "
                                f"speed-weighted {weighted:.3g} s")
    if held > deadline:
        return CorrectionChoice("none", f"held {held:.3g} s ends after the {deadline:g} s deadline, but the "
                                f"speed-weighted one is no shorter ({weighted:.3g} s): the self-motion cannot "
                                "relieve the joint that limits it")
    return CorrectionChoice("none", f"held {held:.3g} s, within the {deadline:g} s deadline and {slowdown:g} times "
                            f"the speed-weighted {weighted:.3g} s")


def resolve_correction_null_motion(projector, plan: NominalPlan, q0, slowdown: float, speed_fraction: float = 0.8,
                                   ramp: float = 0.2, deadline: float = math.inf) -> CorrectionChoice:
    """``correction.null_motion: auto`` for the correction from the tool pose at ``q0`` to ``plan``'s start
    (:func:`choose_correction_null_motion` of :func:`correction_durations`); "none" without an initial error."""
    held, weighted = correction_durations(projector, plan, q0, speed_fraction, ramp)
    if held == 0.0:
        return CorrectionChoice("none", "no initial error")
    return choose_correction_null_motion(held, weighted, slowdown, deadline)
