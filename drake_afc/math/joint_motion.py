"""The kinematic pre-pass: the joint motion the nominal model makes along a task plan (closed-loop IK).

It places the trajectory-tube rule centres and the nominal prior (drake_afc.math.premises,
drake_afc.math.weight_init) and the joint-2 position the N2 reference holds. ``projector`` is anything with
``compute(q, qdot)`` returning a drake_afc.math.decomposition.Decomposition and a ``nominal_plant`` (its joint
limits), e.g. drake_afc.systems.projector.TaskNullSpaceProjector.
"""

from __future__ import annotations

import math

import numpy as np

from drake_afc.math.adaptive_law import (
    JOINT2,
    NullReference,
    activation_ramp,
    hold_target_rate,
    hold_window_after_correction,
    null_reference_joint_limits,
    null_reference_n2,
    null_reference_speed_weighted,
)
from drake_afc.math.null_clamp import least_peak_ratio, limit_null_reference
from drake_afc.math.pose_error import orientation_error
from drake_afc.math.trajectory import correction_timing, rest_to_rest_profile


def velocity_limit_scale(qdot: np.ndarray, limits: np.ndarray) -> float:
    """The factor in (0, 1] that brings qdot (rad/s) within |qdot_i| <= limits_i, keeping its direction."""
    ratio = float(np.max(np.abs(qdot) / limits))
    return 1.0 / ratio if ratio > 1.0 else 1.0


def least_peak_speed_ratio(a: np.ndarray, Z: np.ndarray, limits: np.ndarray) -> tuple[float, float]:
    """(min over v of max_i abs(a_i + Z_i v) / limits_i, the v that attains it): the self-motion v that makes the
    joint motion a (rad/s) plus Z v slowest relative to the limits (rad/s), null_clamp.least_peak_ratio (exact).
    Joints the self-motion cannot move (Z_i = 0) count in the ratio, not in v."""
    a, Z, limits = (np.asarray(x, dtype=float) for x in (a, Z, limits))
    zero = np.zeros(len(a))
    v = least_peak_ratio(a, zero, Z, zero, limits)[2]
    return float(np.max(np.abs(a + Z * v) / limits)), v


def plan_joint_motion(projector, plan, q0: np.ndarray, sample_times, gain=20.0, step: float = 1e-3,
                      posture_gain=5.0, null_reference: str = "N1", joint2_gain: float = 0.0,
                      joint2_min_abs_z: float = 0.1,
                      joint2_reference: float | None = None, joint_limit_gain: float = 0.0,
                      limit_velocity: bool = True, null_speed_fraction: float = 0.0, press_depth: float = 0.0,
                      gain_ramp_time: float = 0.0,
                      correction_null_motion: str = "none") -> tuple[np.ndarray, np.ndarray]:
    """Kinematic pre-pass of docs/method.md (Control law): closed-loop IK along ``plan`` from q(0) with the nominal model,

        qdot = Jbar (xdot_d + K_ik e_ik) + Z^T v_r,   e_ik = -[p - p_d; e_o],   v_r = Zbar (-lambda_q (q - q0))

    (explicit Euler, ``step``), sampled at ``sample_times`` (increasing, from 0). ``gain`` K_ik (1/s) is a
    scalar or 6 values per task row (the sliding slope: the ideal closed-loop motion). Returns (q, qdot) at
    the samples, shapes (R, 7). ``projector.compute`` supplies the kinematics; ``plan.evaluate(t)`` the desired
    state. With ``null_reference = "N2"`` the null velocity follows the controller's N2 reference:
    v_r = -(Jbar[2] xdot + lambda_2 (q_2 - q_2,ref)) / Z_2, i.e. qdot_2 -> 0, so
    that the rules sit on the motion the controller will produce (q_2,ref = ``joint2_reference``, default
    q_2(0)); with lambda_2 > 0 that target yields as the controller's does (adaptive_law.hold_target_rate,
    integrated with the same Euler steps). With ``null_reference = "joint_limits"``: v_r = -k_jl Zbar grad H(q)
    (``joint_limit_gain``, the nominal plant's limits).

    With ``correction_null_motion = "speed_weighted"`` and a planned correction in ``plan``, the null velocity
    before N2 is the controller's limit-weighted one (adaptive_law.null_reference_speed_weighted) and N2 blends
    in over the correction's last ramp, as in ControlLaw.

    With ``null_speed_fraction`` > 0 the N2 velocity is clamped as the controller's (limit_null_reference):
    the joint speeds stay within that fraction of the velocity limits where the null space can do it.

    With ``limit_velocity``, while the projector's inverse is damped (near a singularity, e.g. the stretched
    arm q = 0, where the damped inverse asks for tens of rad/s and rule centres on such a motion are
    meaningless), qdot is scaled down uniformly (direction kept) to the nominal plant's joint velocity limits.
    Away from singularities (the whole paper scenario) it changes nothing.

    For the joint-space baseline (drake_afc.diagram.add_joint_inverse_dynamics, which has no force loop): with
    ``press_depth`` > 0 (m) the plan continues along its direction past the contact time to that depth
    (:func:`pressing_offset`), and with ``gain_ramp_time`` > 0 (s) K_ik rises from 0 along a quintic over that
    time, so that the motion starts at rest at q(0) and absorbs the initial error without a velocity jump.
    """
    times = np.asarray(sample_times, dtype=float)
    if times.ndim != 1 or len(times) < 1 or times[0] < 0 or np.any(np.diff(times) < 0):
        raise ValueError(f"sample_times must be non-negative and increasing, got {sample_times}")
    q = np.array(q0, dtype=float)
    zero = np.zeros(7)
    q_samples, qdot_samples = [], []
    gain = np.broadcast_to(np.asarray(gain, dtype=float), (6,))
    gain_p, gain_o = gain[:3], gain[3:]
    posture_gain = np.asarray(posture_gain, dtype=float)
    q2_ref = float(q[JOINT2]) if joint2_reference is None else float(joint2_reference)
    zero6 = np.zeros(6)
    velocity_limits = np.asarray(projector.nominal_plant.GetVelocityUpperLimits(), dtype=float)
    limits = velocity_limits if limit_velocity else None
    null_limits = null_speed_fraction * velocity_limits
    if null_reference == "joint_limits":
        plant = projector.nominal_plant
        q_min, q_max = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()

    yields = null_reference == "N2" and joint2_gain > 0.0
    timing = correction_timing(plan)
    speed_weights = None
    joint2_activation = (0.0, 0.0)  # N2 throughout, but after a speed-weighted correction
    if null_reference == "N2" and correction_null_motion == "speed_weighted" and timing is not None:
        joint2_activation = hold_window_after_correction(*timing)
        speed_weights = 1.0 / velocity_limits ** 2

    def velocity(t, q, q2_ref):
        d = projector.compute(q, zero)
        desired = plan.evaluate(t)
        p_d, v_d = desired.position, desired.linear_velocity
        if press_depth > 0.0:
            offset, offset_rate = pressing_offset(t, plan.contact_time, press_depth)
            p_d, v_d = p_d + offset * plan.direction, v_d + offset_rate * plan.direction
        k_p, k_o = gain_p, gain_o
        if gain_ramp_time > 0.0:
            ramp = rest_to_rest_profile(t, gain_ramp_time)[0]
            k_p, k_o = gain_p * ramp, gain_o * ramp
        e_o, _, R_e = orientation_error(d.rotation, desired.rotation)
        xdot = np.concatenate([v_d - k_p * (d.position - p_d), R_e @ desired.angular_velocity - k_o * e_o])
        # the controller's null references at s = 0 (only v_r is used: rates are passed as zero)
        v_r = float(d.Z_bar @ (-posture_gain * (q - q0)))
        if null_reference == "N2":
            beta, _ = activation_ramp(t, *joint2_activation)
            if speed_weights is not None and beta < 1.0:
                v_r = null_reference_speed_weighted(d.J_bar @ xdot, zero, d.Z, zero, speed_weights).v_r
            if beta > 0.0 or speed_weights is not None:
                j = JOINT2
                hold = null_reference_n2(d.J_bar[j], zero6, float(d.Z[j]), 0.0, xdot, zero6, float(q[j]), 0.0,
                                         q2_ref, joint2_gain, joint2_min_abs_z)
                v_r = (1.0 - beta) * v_r + beta * hold.v_r
                if null_speed_fraction > 0.0:
                    v_r = limit_null_reference(NullReference(v_r, 0.0), d.J_bar @ xdot, zero, d.Z, zero,
                                               null_limits).v_r
        elif null_reference == "N0":
            v_r = 0.0
        elif null_reference == "joint_limits":
            v_r = null_reference_joint_limits(d.Z, zero, q, zero, q_min, q_max, joint_limit_gain,
                                              float(d.Lambda_v)).v_r
        qdot = d.J_bar @ xdot + d.Z * v_r
        return qdot * velocity_limit_scale(qdot, limits) if limits is not None and d.is_damped else qdot

    t = 0.0
    for t_sample in times:
        n_steps = math.ceil((t_sample - t) / step - 1e-9)
        if n_steps > 0:
            h = (t_sample - t) / n_steps
            for _ in range(n_steps):
                qdot = velocity(t, q, q2_ref)
                if yields:
                    q2_ref += h * hold_target_rate(qdot[JOINT2], q[JOINT2], q2_ref, joint2_gain)
                q = q + h * qdot
                t += h
        t = float(t_sample)
        q_samples.append(q.copy())
        qdot_samples.append(velocity(t, q, q2_ref))
    return np.array(q_samples), np.array(qdot_samples)


def pre_pass_options(config, joint2_reference: float | None = None) -> dict:
    """plan_joint_motion's options from a controller config's IK (premise) and null-task fields (the Oracle config
    has no premise: K_ik = Lambda, 1 ms)."""
    premise = getattr(config, "premise", None)
    ik_gain = None if premise is None else premise.ik_gain
    gain = np.asarray(config.sliding_slope, dtype=float) if ik_gain is None else ik_gain
    null = config.null_task
    return {"gain": gain, "step": 1e-3 if premise is None else premise.ik_step,
            "posture_gain": np.asarray(null.posture_gain, dtype=float),
            "null_reference": null.reference, "joint2_gain": null.joint2_gain,
            "joint2_min_abs_z": null.joint2_min_abs_z, "joint2_reference": joint2_reference,
            "joint_limit_gain": null.joint_limit_gain, "null_speed_fraction": config.speed_governor.fraction,
            "correction_null_motion": config.correction.null_motion}


def pressing_offset(t: float, contact_time: float, press_depth: float, ramp: float = 0.5) -> tuple[float, float]:
    """Extra travel (m) along the normal after the contact time, and its rate, rising smoothly over ``ramp``."""
    sigma, sigma_dot, _ = rest_to_rest_profile(t - contact_time, ramp)
    return press_depth * sigma, press_depth * sigma_dot
