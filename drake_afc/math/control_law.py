"""The Theorem-1 law's references (docs/method.md (References and sliding vector)): the part both controllers share.

:class:`ControlLaw` holds the sliding slope, the damping and the null reference of a controller config and
computes the task and null references, nu_r, nudot_r and the sliding vector s at a Decomposition;
:class:`LawEvaluation` is everything one evaluation of the law computes.
"""

from __future__ import annotations

import math

import numpy as np

from drake_afc.math.adaptive_law import (
    JOINT2,
    NullMode,
    NullReference,
    activation_ramp,
    blend_null_references,
    hold_target_rate,
    hold_window_after_correction,
    n2_moving_target_term,
    n2_numerator,
    null_reference_joint_limits,
    null_reference_n0,
    null_reference_n1,
    null_reference_n2,
    null_reference_speed_weighted,
    bounded_rate_task_damping,
    sliding_vector,
    task_reference,
    tick_damping,
    tick_joint2_min_abs_z,
)
from drake_afc.math.delayed_tick import UNDELAYED, design
from drake_afc.math.null_clamp import limit_null_reference
from drake_afc.math.joint_motion import velocity_limit_scale
from drake_afc.math.smoothstep import singular_blend
from drake_afc.math.task_state import DesiredTaskState


class LawEvaluation:
    """Everything one evaluation of the law computes (what the output and the update laws share)."""

    __slots__ = ("damped", "delta_hat", "estimates", "nu_r", "nudot_r", "null", "phis", "s", "state", "task",
                 "task_force")

    def __init__(self, task, null, nu_r, nudot_r, s, task_force, phis=None, state=None, delta_hat=None,
                 estimates=None, damped: bool = False):
        self.task, self.null, self.nu_r, self.nudot_r, self.s = task, null, nu_r, nudot_r, s
        self.task_force, self.phis, self.state, self.delta_hat, self.estimates = (
            task_force, phis, state, delta_hat, estimates)
        self.damped = damped  # whether the projector's inverse was damped at the evaluation


class ControlLaw:
    """Sliding slope, damping and null reference of the law (the part shared by both controllers)."""

    def __init__(self, config, q_ref: np.ndarray, null_rates, joint2_reference: float | None = None,
                 govern_throughout: bool = False, correction: tuple[float, float] | None = None,
                 control_period: float | None = None, control_delay: float = 0.0):
        self.sliding_slope = np.asarray(config.sliding_slope, dtype=float)
        self.control_period = control_period  # s: the tick of a sampled law, None: continuous
        # s: the loop delay the sampled law is designed for (the torque computed at t_k acts from t_k + delay)
        self.control_delay = float(control_delay)
        if self.control_delay != 0.0 and control_period is None:
            raise ValueError("a loop delay is designed for by a sampled law: give its control_period")
        # The tick's shares (drake_afc.math.delayed_tick.design): the damping caps and the weight step's
        # normalisation margin (adaptation_tick_margin) are applied here, the robust term's and N2's margins where
        # the references and the boundary layer are computed (both backends read tick_design).
        self.tick_design = UNDELAYED if control_period is None else design(self.control_delay, control_period,
                                                                           self.sliding_slope)
        self.adaptation_tick_margin = self.tick_design.adaptation  # beta of adaptive_law.tick_normalisation
        rate_limit, null_damping = float(config.damping.rate_limit), float(config.damping.null_space)
        if control_period is not None:
            # no damping mode faster than the tick and the delay allow (adaptive_law.tick_damping; at 1 kHz without
            # a delay no change)
            rate_limit, null_damping = tick_damping(rate_limit, null_damping, control_period,
                                                    self.tick_design.damping)
        self.damping = np.concatenate([np.asarray(config.damping.task, dtype=float), [null_damping]])
        self.damping_rate_limit = rate_limit  # 1/s; 0: the constant K
        self.damping_rate_floor = float(config.damping.rate_floor)  # 1/s; 0: none
        self.null_reference = config.null_task.reference
        self.posture_gain = np.asarray(config.null_task.posture_gain, dtype=float)
        self.joint2_gain = float(config.null_task.joint2_gain)
        self.joint2_min_abs_z = float(config.null_task.joint2_min_abs_z)
        self.joint2_activation = (0.0, 0.0)  # N2 throughout, but after a speed-weighted correction (below)
        self.joint_limit_gain = float(config.null_task.joint_limit_gain)
        self.compensate_contact_wrench = bool(config.contact_wrench.compensate)
        self.q_ref = np.array(q_ref, dtype=float)
        # the joint-2 position N2 holds (rad); default q_ref[2], the start's
        self.joint2_reference = float(self.q_ref[JOINT2] if joint2_reference is None else joint2_reference)
        self.null_rates = null_rates
        if self.null_reference in ("N1", "N2", "joint_limits") and null_rates is None:
            raise ValueError(f"null reference {self.null_reference} needs a NullSpaceRates")
        self.q_min = self.q_max = None  # the nominal plant's joint limits (rad), for "joint_limits" only
        if self.null_reference == "joint_limits":
            self.q_min, self.q_max = null_rates.position_limits()
        # the null reference evaluated: N1 without a posture gain is N0 (v_r = 0, no null-space rates needed)
        self.null_mode = NullMode.named(self.null_reference)
        if self.null_mode == NullMode.N1 and not np.any(self.posture_gain):
            self.null_mode = NullMode.N0
        # Before (and blended into) N2: N1, or with a planned correction ((T_c, ramp) in s) and
        # correction.null_motion = "speed_weighted" the limit-weighted self-motion, N2 blended in over
        # [T_c, T_c + ramp] (adaptive_law.hold_window_after_correction).
        self.speed_weights = None  # 1 / L^2 (s^2/rad^2) of null_reference_speed_weighted; None: N1
        if self.null_mode == NullMode.N2 and correction is not None and config.correction.null_motion == "auto":
            raise ValueError("correction.null_motion 'auto' is resolved with the plan (drake_afc.diagram."
                             "add_fuzzy_adaptive_controller uses the plan's correction.null_motion): pass the config "
                             "with the self-motion the correction was timed for")
        if (self.null_mode == NullMode.N2 and correction is not None
                and config.correction.null_motion == "speed_weighted"):
            self.joint2_activation = hold_window_after_correction(*correction)
            self.speed_weights = 1.0 / null_rates.velocity_limits() ** 2
        fraction = float(config.speed_governor.fraction)
        self.speed_limits = None  # the governor's limits (rad/s, the fraction applied); None: off
        self.speed_band = (0.0, 0.0)  # manipulability: governed fully below [0], not at all above [1]
        if fraction > 0.0:
            if null_rates is None:
                raise ValueError("the reference speed governor needs a NullSpaceRates (for the velocity limits)")
            self.speed_limits = fraction * null_rates.velocity_limits()
            self.speed_band = tuple(float(v) for v in config.speed_governor.band)
        if govern_throughout:
            # For a run that starts in the singular region: leaving it, the law has a plan to catch up on, which it
            # would do at many times the speed limits (see governs_throughout).
            if self.speed_limits is None:
                raise ValueError("the reference speed governor is off (speed_governor.fraction = 0)")
            self.speed_band = (math.inf, math.inf)

    def task_damping_matrix(self, d) -> np.ndarray | None:
        """K_eff of the task rows at the Decomposition ``d`` (adaptive_law.bounded_rate_task_damping with the
        projector's Lambda_x), or None when neither the rate limit nor the floor is on (then diag(k_d) acts)."""
        if self.damping_rate_limit <= 0.0 and self.damping_rate_floor <= 0.0:
            return None
        return bounded_rate_task_damping(self.damping[:6], d.Lambda_x, self.damping_rate_limit,
                                         self.damping_rate_floor)

    def damping_matrix(self, d) -> np.ndarray:
        """The damping that acts on s at the Decomposition ``d`` (7x7): K_eff of the task rows
        (:meth:`task_damping_matrix`, diag(k_d) without the rate limit and floor) and k_n on the null row."""
        K = np.diag(self.damping)
        task = self.task_damping_matrix(d)
        if task is not None:
            K[:6, :6] = task
        return K

    @property
    def yields_hold(self) -> bool:
        """Whether N2's hold target moves (adaptive_law.hold_target_rate): N2 with a position gain lambda_2 > 0.
        The target is then joint2_reference + an offset (rad) that the diagram integrates from
        :meth:`hold_offset_rate`."""
        return self.null_mode == NullMode.N2 and self.joint2_gain > 0.0

    def hold_offset_rate(self, d, nu_r: np.ndarray, hold_offset: float) -> float:
        """d/dt of the hold target's offset (rad/s) at the Decomposition ``d`` and the final reference ``nu_r``
        (7, from :meth:`references` with the same ``hold_offset``); 0 unless :attr:`yields_hold`."""
        if not self.yields_hold:
            return 0.0
        j = JOINT2
        joint_reference_velocity = float(d.J_bar[j] @ nu_r[:6]) + float(d.Z[j]) * float(nu_r[6])
        return hold_target_rate(joint_reference_velocity, float(d.q[j]), self.joint2_reference + hold_offset,
                                self.joint2_gain)

    def joint2_slope_along_self_motion(self, d) -> float:
        """dZ_2/dxi at the Decomposition ``d``: the rate of Z_2 as q moves along the self-motion Z (dq = Z dxi), the
        null rates' difference, forward or central by their scheme (one or two more nominal-model evaluations)."""
        return float(self.null_rates.rates(d.q, d.Z, at_q=(d.Z, d.Z_bar, None))[0][JOINT2])

    def references(self, d, desired: DesiredTaskState, t: float = math.inf, hold_offset: float = 0.0):
        """(task reference, null reference, nu_r, nudot_r, s) at the Decomposition ``d`` and time ``t`` (s; it
        only matters inside the N2 activation window); N2 holds joint 2 at joint2_reference + ``hold_offset``
        (rad). The stages of docs/method.md ("References and sliding vector"), in its order: the task reference
        (adaptive_law.task_reference), the null reference of the mode (:meth:`mode_null_reference`), the reference
        speed governor (:meth:`governed_references`), the sliding vector (adaptive_law.sliding_vector)."""
        task = task_reference(d.position, d.rotation, d.task_velocity, desired, self.sliding_slope)
        null = self.mode_null_reference(d, task, t, hold_offset)
        task, null, nu_r, nudot_r = self.governed_references(d, task, null)
        s = sliding_vector(d.task_velocity, d.null_velocity, nu_r[:6], nu_r[6])
        return task, null, nu_r, nudot_r, s

    def mode_null_reference(self, d, task, t: float, hold_offset: float) -> NullReference:
        """The null reference (v_r, vdot_r) of the null mode at the Decomposition ``d`` and the task reference: N0,
        the joint-limit reference, N1 (also N2 before its activation window) or N2 (:meth:`joint2_null_reference`)."""
        mode = self.null_mode
        beta, beta_dot = activation_ramp(t, *self.joint2_activation) if mode == NullMode.N2 else (0.0, 0.0)
        if mode == NullMode.N0:
            return null_reference_n0()
        if mode == NullMode.JOINT_LIMITS:
            Z_dot, _, _ = self.null_rates.rates(d.q, d.qdot, at_q=(d.Z, d.Z_bar, None))
            return null_reference_joint_limits(d.Z, Z_dot, d.q, d.qdot, self.q_min, self.q_max,
                                               self.joint_limit_gain, float(d.Lambda_v))
        if beta == 0.0 and self.speed_weights is None:  # N1, or N2 before its activation window
            _, Z_bar_dot, _ = self.null_rates.rates(d.q, d.qdot, at_q=(d.Z, d.Z_bar, None))
            return null_reference_n1(d.Z_bar, Z_bar_dot, d.q, d.qdot, self.q_ref, self.posture_gain)
        return self.joint2_null_reference(d, task, beta, beta_dot, hold_offset)

    def joint2_null_reference(self, d, task, beta: float, beta_dot: float, hold_offset: float) -> NullReference:
        """N2 blended in from the reference before it (N1, or the speed-weighted one) by the activation ramp
        ``beta`` (its rate ``beta_dot``, 1/s), limited to the joint speed bound (null_clamp.limit_null_reference) and,
        with a moving hold target, with the target's term in vdot_r."""
        Z_dot, Z_bar_dot, J_bar_dot = self.null_rates.rates(d.q, d.qdot, with_jbar=True, at_q=(d.Z, d.Z_bar, d.J_bar))
        j = JOINT2
        before = None  # the reference N2 is blended in from
        if beta < 1.0 and self.speed_weights is None:
            before = null_reference_n1(d.Z_bar, Z_bar_dot, d.q, d.qdot, self.q_ref, self.posture_gain)
        elif beta < 1.0:
            before = null_reference_speed_weighted(d.J_bar @ task.xdot_r,
                                                   J_bar_dot @ task.xdot_r + d.J_bar @ task.xddot_r, d.Z,
                                                   Z_dot, self.speed_weights)
        min_abs_z = self.joint2_min_abs_z
        if beta == 0.0:
            null = before
        else:
            if self.control_period is not None:  # N2's sensitivity to the self-motion within the tick's bound
                min_abs_z = tick_joint2_min_abs_z(
                    min_abs_z, n2_numerator(d.J_bar[j], task.xdot_r, float(d.q[j]),
                                            self.joint2_reference + hold_offset, self.joint2_gain),
                    self.joint2_slope_along_self_motion(d), self.control_period, self.tick_design.joint2)
            null = null_reference_n2(d.J_bar[j], J_bar_dot[j], float(d.Z[j]), float(Z_dot[j]), task.xdot_r,
                                     task.xddot_r, float(d.q[j]), float(d.qdot[j]),
                                     self.joint2_reference + hold_offset, self.joint2_gain, min_abs_z)
            if before is not None:
                null = blend_null_references(before, null, beta, beta_dot)
        bounded = False
        if self.speed_limits is not None:
            clamped = limit_null_reference(null, d.J_bar @ task.xdot_r,
                                           J_bar_dot @ task.xdot_r + d.J_bar @ task.xddot_r, d.Z, Z_dot,
                                           self.speed_limits)
            null, bounded = NullReference(clamped.v_r, clamped.vdot_r), clamped.bounded
        if self.yields_hold and not bounded:  # (a clamped vdot_r follows its bound instead)
            term = n2_moving_target_term(d.J_bar[j], task.xdot_r, float(d.Z[j]), null.v_r, float(d.q[j]),
                                         self.joint2_reference + hold_offset, self.joint2_gain, min_abs_z)
            null = NullReference(null.v_r, null.vdot_r + beta * term)
        return null

    def governed_references(self, d, task, null: NullReference):
        """(task, null, nu_r, nudot_r): the references stacked as nu_r = [xdot_r; v_r] and nudot_r, scaled down
        (direction kept) by the reference speed governor where J̄ ẋ_r + Z v_r would pass the joint speed bound
        inside its manipulability band; the task and null references then reported as scaled."""
        nu_r = np.empty(7)
        nu_r[:6] = task.xdot_r
        nu_r[6] = null.v_r
        nudot_r = np.empty(7)
        nudot_r[:6] = task.xddot_r
        nudot_r[6] = null.vdot_r
        if self.speed_limits is not None and d.manipulability < self.speed_band[1]:
            # Near a singularity Jbar turns the pose correction into joint speeds past the limits (q = 0 start:
            # joint 1 at 6x); scaling the reference (direction kept) bounds what s = 0 asks of the joints.
            scale = velocity_limit_scale(d.J_bar @ nu_r[:6] + d.Z * nu_r[6], self.speed_limits)
            if scale < 1.0:
                scale = 1.0 - singular_blend(d.manipulability, *self.speed_band) * (1.0 - scale)
                nu_r *= scale
                nudot_r *= scale
                # what the law uses, reported as its references (as the compiled law_evaluation does)
                task = task._replace(xdot_r=nu_r[:6].copy(), xddot_r=nudot_r[:6].copy(),
                                     s_x=d.task_velocity - nu_r[:6])
                null = NullReference(float(nu_r[6]), float(nudot_r[6]))
        return task, null, nu_r, nudot_r

def governs_throughout(config, start_manipulability: float) -> bool:
    """Whether a controller starting at ``start_manipulability`` (the projector's at q(0)) keeps the reference speed
    governor on at every manipulability (``govern_throughout`` of ControlLaw): a start inside the governed band
    (e.g. q = 0). Measured from q = 0 with the paper's error, the adaptive law peaked at 10.7x the velocity limits
    with the governor on in the band only, 1.2x with it throughout."""
    governor = config.speed_governor
    return governor.fraction > 0.0 and start_manipulability < governor.band[1]
