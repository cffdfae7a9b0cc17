"""The paper's Theorem-1 controller as LeafSystems: the fuzzy adaptive controller and its oracle variant.

Both implement the same task/null-space law (docs/method.md (References and sliding vector), drake_afc.adaptive_law):

    [F_x; F_n] = A nudot_r + B_tx xdot_r + B_tv v_r + [G_x; G_v] - K s - [F_ext; 0] + robust,

``FuzzyAdaptiveController`` with the fuzzy estimates (docs/method.md (Control law)) whose consequents Theta and robust gains delta_hat are
its continuous state (integrated with the plant by the error-controlled integrator; the update laws (paper 19)–(paper 20)
are its time derivatives); ``OracleController`` with the exact nominal model of
:func:`drake_afc.task_space_dynamics.combined_model` and no adaptation (and no robust term).

The null reference N1 (and N2) needs the time derivative of Zbar (and Jbar, Z) along qdot. It is a finite
difference of the nominal model along qdot (:class:`NullSpaceRates`), step h with h |qdot| = ``null_rate_step``
(1e-6 rad): by default "forward", [f(q + h qdot) - f(q)] / h reusing the projector's f(q) (one extra Jacobian +
mass-matrix + cofactor evaluation of the nominal plant, ~15-20 us); "central", [f(q + h qdot) - f(q - h qdot)] / 2h,
costs two. Truncation error O(h |qdot|) relative (forward, ~1e-6) or O((h |qdot|)^2) (central), rounding ~1e-10:
both far below the model error the controller tolerates.

``FuzzyAdaptiveController`` evaluates its law by default with the fused numba kernels of
:mod:`drake_afc.compiled_law` (``backend="compiled"``, ~40 us per output + derivative evaluation with R = 9 instead
of ~220 us): the kernels write the law into a per-context workspace (the "law" cache value) and the update-law
rates straight into Drake's derivative buffer. ``backend="numpy"`` runs the reference functions of
drake_afc.adaptive_law; a premise other than the two built-in ones runs it too. The two agree to rounding
(tests/test_compiled_law.py). The kernels compile on the first controller of a process (~5-10 s in a fresh
environment, then loaded from numba's cache in __pycache__ in ~0.3 s).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_afc.adaptive_config import AdaptiveFuzzy, Oracle
from drake_afc.adaptive_law import (AdaptiveStateLayout, NullReference, TaskReference, UpdateLaw, activation_ramp,
                                    blend_null_references, control_force, fuzzy_estimates, model_feedforward,
                                    limit_null_reference, null_reference_n0, null_reference_joint_limits,
                                    null_reference_n1,
                                    null_reference_n2, rate_limited_task_damping, robust_term, sliding_vector,
                                    task_reference)
from drake_afc.decomposition import (cofactor_null_vector, damping_for_manipulability, mass_normalised_null_basis,
                                     null_dual,
                                     permute_drake_jacobian, singular_null_vector, spd_inverse, task_inertia,
                                     unit_null_basis)
from drake_afc.fuzzy import (GaussianRuleBase, initial_weights, time_basis_rule_base,
                             trajectory_tube_rule_base)
from drake_afc.plant_builder import TOOL_FRAME
from drake_afc.pose_error import orientation_error
from drake_afc.singularity_guard import singular_blend
from drake_afc.task_state import CONTACT_WRENCH_SIZE, DESIRED_TASK_STATE_SIZE, DesiredTaskState

__all__ = [
    "NullSpaceRates",
    "TimePremise",
    "TrajectoryTubePremise",
    "plan_joint_motion",
    "make_premise",
    "initial_adaptive_state",
    "nominal_prior_models",
    "ControlLaw",
    "LawEvaluation",
    "FuzzyAdaptiveController",
    "OracleController",
    "add_fuzzy_adaptive_controller",
]

_log = logging.getLogger(__name__)
_JOINT2 = 1  # 0-based index of the paper's joint 2 (the N2 reference holds its velocity at zero)


# ---------------------------------------------------------------------------------------------------------
# Directional derivatives of the null-space objects along qdot
# ---------------------------------------------------------------------------------------------------------
class NullSpaceRates:
    """Z, Zbar (and Jbar) of the nominal model at displaced configurations, and their rates along qdot.

    Uses its own scratch context of ``plant`` (the controllers' nominal plant) and the same formulas and
    options as drake_afc.decomposition (cofactor null vector, ``null_scaling``, damped task inertia), so its
    values at q equal the projector's Decomposition.
    """

    def __init__(self, plant, frame_name: str = TOOL_FRAME, null_scaling: str = "mass",
                 singular_threshold: float = 1e-3, max_damping: float = 1e-4, step: float = 1e-6,
                 scheme: str = "forward"):
        if scheme not in ("central", "forward"):
            raise ValueError(f"scheme must be 'central' or 'forward', got {scheme!r}")
        if null_scaling not in ("mass", "unit"):
            raise ValueError(f"null_scaling must be 'mass' or 'unit', got {null_scaling!r}")
        if not (step > 0.0 and math.isfinite(step)):
            raise ValueError(f"step must be > 0, got {step!r}")
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._frame = plant.GetFrameByName(frame_name)
        self._world = plant.world_frame()
        self._null_scaling = null_scaling
        self._singular_threshold = singular_threshold
        self._max_damping = max_damping
        self._zero3 = np.zeros(3)
        self.step = float(step)
        self.scheme = scheme

    def velocity_limits(self) -> np.ndarray:
        """The nominal plant's joint velocity limits (rad/s), for the reference speed governor."""
        return np.asarray(self._plant.GetVelocityUpperLimits(), dtype=float)

    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_min, q_max) of the nominal plant (rad), for the joint-limit null reference."""
        return self._plant.GetPositionLowerLimits(), self._plant.GetPositionUpperLimits()

    @property
    def null_scaling(self) -> str:
        return self._null_scaling

    @property
    def singular_threshold(self) -> float:
        return self._singular_threshold

    @property
    def max_damping(self) -> float:
        return self._max_damping

    def drake_jacobian_and_mass(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J in Drake's row order [w; v], 6x7; M, 7x7) of the nominal plant at q: E in W, scratch context."""
        plant, ctx = self._plant, self._context
        plant.SetPositions(ctx, q)
        return (plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, self._frame, self._zero3,
                                                  self._world, self._world),
                plant.CalcMassMatrix(ctx))

    def evaluate(self, q: np.ndarray, with_jbar: bool = False):
        """(Z, Zbar, Jbar or None) at q (flat 7-vectors; Jbar 7x6)."""
        J_drake, M = self.drake_jacobian_and_mass(q)
        J = permute_drake_jacobian(J_drake)
        z = cofactor_null_vector(J)
        w = float(np.linalg.norm(z))
        if w < 1e-12:
            z = singular_null_vector(J)
        # decompose's formulas, so that the forward difference against the projector's values at q is consistent
        Z = (mass_normalised_null_basis(z, M) if self._null_scaling == "mass" else unit_null_basis(z))[0]
        Z_bar = null_dual(Z, M)[0]
        J_bar = None
        if with_jbar:
            M_inv_JT = spd_inverse(M) @ J.T  # direct LAPACK: scipy's cho_* wrappers cost more than the solve
            damping = damping_for_manipulability(w, self._singular_threshold, self._max_damping)
            J_bar = M_inv_JT @ task_inertia(J, M_inv_JT, damping)
        return Z, Z_bar, J_bar

    def rates(self, q: np.ndarray, qdot: np.ndarray, with_jbar: bool = False, at_q=None):
        """(Zdot, Zbar_dot, Jbar_dot or None): time derivatives along qdot by finite differences.

        ``at_q`` = (Z, Zbar, Jbar) at q (e.g. from the projector's Decomposition) is needed by the forward
        scheme and ignored by the central one.
        """
        speed = float(np.linalg.norm(qdot))
        if speed < 1e-12:
            return np.zeros(7), np.zeros(7), (np.zeros((7, 6)) if with_jbar else None)
        h = self.step / speed
        plus = self.evaluate(q + h * qdot, with_jbar)
        if self.scheme == "central":
            minus = self.evaluate(q - h * qdot, with_jbar)
            scale = 0.5 / h
        else:
            if at_q is None:
                raise ValueError("the forward scheme needs the values at q (at_q)")
            minus = at_q
            scale = 1.0 / h
        Z_dot = (plus[0] - minus[0]) * scale
        Z_bar_dot = (plus[1] - minus[1]) * scale
        J_bar_dot = (plus[2] - minus[2]) * scale if with_jbar else None
        return Z_dot, Z_bar_dot, J_bar_dot


# ---------------------------------------------------------------------------------------------------------
# Premises (docs/method.md (Control law))
# ---------------------------------------------------------------------------------------------------------
def _scaled(rule_base: GaussianRuleBase, width_scale: float) -> GaussianRuleBase:
    if width_scale == 1.0:
        return rule_base
    return GaussianRuleBase(rule_base.centres, width_scale * rule_base.widths)


class TimePremise:
    """Option (C): one rule base on u = t shared by all five estimators (centres (j-1) T/(R-1), width
    ``width_scale`` T/(R-1))."""

    kind = "time"

    def __init__(self, horizon: float, num_rules: int = 9, width_scale: float = 1.0):
        self.rule_base = _scaled(time_basis_rule_base(horizon, num_rules), width_scale)

    def strengths(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, ...]:
        phi = self.rule_base.firing_strengths(np.array([t]))
        return (phi, phi, phi, phi, phi)


class TrajectoryTubePremise:
    """Option (A): u = q for A_t, G_x, G_v and u = [q; qdot] for B_tx, B_tv, with the rules centred on samples
    of the planned joint motion (:func:`plan_joint_motion`); widths of docs/method.md (Control law) times ``width_scale``."""

    kind = "trajectory_tube"

    def __init__(self, q_samples: np.ndarray, qdot_samples: np.ndarray, min_width_position: float = 0.05,
                 min_width_velocity: float = 0.1, width_scale: float = 1.0):
        q_samples = np.asarray(q_samples, dtype=float)
        qdot_samples = np.asarray(qdot_samples, dtype=float)
        n = q_samples.shape[1]
        self.q_samples, self.qdot_samples = q_samples, qdot_samples
        self.position_rules = _scaled(trajectory_tube_rule_base(q_samples, min_width_position), width_scale)
        self.state_rules = _scaled(trajectory_tube_rule_base(
            np.hstack([q_samples, qdot_samples]),
            np.concatenate([np.full(n, min_width_position), np.full(n, min_width_velocity)])), width_scale)
        self._u = np.empty(2 * n)
        self._n = n

    def strengths(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, ...]:
        u = self._u
        u[:self._n] = q
        u[self._n:] = qdot
        phi_q = self.position_rules.firing_strengths(q)
        phi_x = self.state_rules.firing_strengths(u)
        return (phi_q, phi_x, phi_x, phi_q, phi_q)


def velocity_limit_scale(qdot: np.ndarray, limits: np.ndarray) -> float:
    """The factor in (0, 1] that brings qdot (rad/s) within |qdot_i| <= limits_i, keeping its direction."""
    ratio = float(np.max(np.abs(qdot) / limits))
    return 1.0 / ratio if ratio > 1.0 else 1.0


def plan_joint_motion(projector, plan, q0: np.ndarray, sample_times, gain=20.0, step: float = 1e-3,
                      posture_gain=5.0, null_reference: str = "N1", joint2_gain: float = 0.0,
                      joint2_activation=(0.0, 0.0), joint2_min_abs_z: float = 0.1,
                      joint2_reference: float | None = None, joint_limit_gain: float = 0.0,
                      limit_velocity: bool = True, null_speed_fraction: float = 0.0,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Kinematic pre-pass of docs/method.md (Control law): closed-loop IK along ``plan`` from q(0) with the nominal model,

        qdot = Jbar (xdot_d + K_ik e_ik) + Z^T v_r,   e_ik = -[p - p_d; e_o],   v_r = Zbar (-lambda_q (q - q0))

    (explicit Euler, ``step``), sampled at ``sample_times`` (increasing, from 0). ``gain`` K_ik (1/s) is a
    scalar or 6 values per task row (the sliding slope: the ideal closed-loop motion). Returns (q, qdot) at
    the samples, shapes (R, 7). ``projector.compute`` supplies the kinematics; ``plan.evaluate(t)`` the desired
    state. With ``null_reference = "N2"`` the null velocity follows the controller's N2 reference (blended in
    over ``joint2_activation``): v_r = -(Jbar[2] xdot + lambda_2 (q_2 - q_2,ref)) / Z_2, i.e. qdot_2 -> 0, so
    that the rules sit on the motion the controller will produce (q_2,ref = ``joint2_reference``, default
    q_2(0)). With ``null_reference = "joint_limits"``: v_r = -k_jl Zbar grad H(q) (``joint_limit_gain``, the
    nominal plant's limits).

    With ``null_speed_fraction`` > 0 the N2 velocity is clamped as the controller's (limit_null_reference):
    the joint speeds stay within that fraction of the velocity limits where the null space can do it.

    With ``limit_velocity``, while the projector's inverse is damped (near a singularity, e.g. the stretched
    arm q = 0, where the damped inverse asks for tens of rad/s and rule centres on such a motion are
    meaningless), qdot is scaled down uniformly (direction kept) to the nominal plant's joint velocity limits.
    Away from singularities (the whole paper scenario) it changes nothing.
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
    q2_ref = float(q[_JOINT2]) if joint2_reference is None else float(joint2_reference)
    zero6 = np.zeros(6)
    velocity_limits = np.asarray(projector.nominal_plant.GetVelocityUpperLimits(), dtype=float)
    limits = velocity_limits if limit_velocity else None
    null_limits = null_speed_fraction * velocity_limits
    if null_reference == "joint_limits":
        plant = projector.nominal_plant
        q_min, q_max = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()

    def velocity(t, q):
        d = projector.compute(q, zero)
        desired = plan.evaluate(t)
        e_o, _, R_e = orientation_error(d.rotation, desired.rotation)
        xdot = np.concatenate([desired.linear_velocity - gain_p * (d.position - desired.position),
                               R_e @ desired.angular_velocity - gain_o * e_o])
        # the controller's null references at s = 0 (only v_r is used: rates are passed as zero)
        v_r = float(d.Z_bar @ (-posture_gain * (q - q0)))
        if null_reference == "N2":
            beta, _ = activation_ramp(t, *joint2_activation)
            if beta > 0.0:
                j = _JOINT2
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
        n_steps = int(math.ceil((t_sample - t) / step - 1e-9))
        if n_steps > 0:
            h = (t_sample - t) / n_steps
            for _ in range(n_steps):
                q = q + h * velocity(t, q)
                t += h
        t = float(t_sample)
        q_samples.append(q.copy())
        qdot_samples.append(velocity(t, q))
    return np.array(q_samples), np.array(qdot_samples)


def _pre_pass_options(config, joint2_reference: float | None = None) -> dict:
    """plan_joint_motion's options from a controller config's IK and null-reference fields (the Oracle config
    has no IK fields: K_ik = Lambda, 1 ms)."""
    ik_gain = getattr(config, "ik_gain", None)
    gain = np.asarray(config.sliding_slope, dtype=float) if ik_gain is None else ik_gain
    return dict(gain=gain, step=getattr(config, "ik_step", 1e-3),
                posture_gain=np.asarray(config.null_posture_gain, dtype=float),
                null_reference=config.null_reference, joint2_gain=config.null_joint2_gain,
                joint2_activation=tuple(config.null_joint2_activation),
                joint2_min_abs_z=config.null_joint2_min_abs_z, joint2_reference=joint2_reference,
                joint_limit_gain=config.joint_limit_gain, null_speed_fraction=config.reference_speed_fraction)


def joint2_hold_position(config, projector, plan, q0: np.ndarray) -> float:
    """The joint-2 position (rad) the N2 reference holds: q_2(0) for ``null_joint2_reference = "initial"``;
    for "ideal_at_activation" q_2 at the end of the activation window of the ideal closed-loop motion under
    N1 (the pre-pass with K_ik = Lambda), i.e. where correcting the initial error leaves joint 2."""
    if config.null_joint2_reference == "initial":
        return float(q0[_JOINT2])
    options = _pre_pass_options(config)
    options["null_reference"] = "N1"
    q_s, _ = plan_joint_motion(projector, plan, q0, [float(config.null_joint2_activation[1])], **options)
    return float(q_s[0][_JOINT2])


def make_premise(config: AdaptiveFuzzy, projector=None, plan=None, q0=None, contact_time: float | None = None,
                 horizon: float | None = None, joint2_reference: float | None = None):
    """The premise of ``config``: the time basis over ``config.time_basis_horizon`` (or ``horizon``), or the
    trajectory tube from a pre-pass over ``plan`` on [0, contact_time] (R samples)."""
    if config.premise == "time":
        T = config.time_basis_horizon if config.time_basis_horizon is not None else horizon
        if T is None:
            raise ValueError("the time premise needs a horizon (controller.time_basis_horizon or the duration)")
        return TimePremise(T, config.num_rules, config.premise_width_scale)
    if config.premise == "trajectory_tube":
        if projector is None or plan is None or q0 is None or contact_time is None:
            raise ValueError("the trajectory-tube premise needs the projector, the plan, q(0) and the contact time")
        times = np.linspace(0.0, contact_time, config.num_rules)
        q_s, qdot_s = plan_joint_motion(projector, plan, q0, times, **_pre_pass_options(config, joint2_reference))
        return TrajectoryTubePremise(q_s, qdot_s, config.premise_min_width_position,
                                     config.premise_min_width_velocity, config.premise_width_scale)
    raise ValueError(f"controller.premise must be 'trajectory_tube' or 'time', got {config.premise!r}")


def initial_adaptive_state(config: AdaptiveFuzzy, layout: AdaptiveStateLayout | None = None,
                           nominal_models=None) -> np.ndarray:
    """Theta(0) (config.weight_init, seeded, per-row scale of each estimator's rows) and delta_hat(0).

    ``weight_init = "nominal_prior"`` needs ``nominal_models``: R CombinedModels (A_t, B_tx, B_tv, G_x, G_v),
    model l evaluated at rule l's centre (:func:`nominal_prior_models`); rule l's consequents are set to it.
    """
    layout = layout or AdaptiveStateLayout(config.num_rules)
    delta0 = np.full(7, float(config.robust_initial_gain))
    if config.weight_init == "nominal_prior":
        if nominal_models is None or len(nominal_models) != layout.num_rules:
            raise ValueError(f"weight_init 'nominal_prior' needs {layout.num_rules} nominal models, one per rule "
                             "(nominal_prior_models(premise, projector, plan, q0, config)); build the controller "
                             "with add_fuzzy_adaptive_controller or pass its initial_state")
        thetas = []
        for spec, shape in zip(layout.specs, layout.theta_shapes):
            thetas.append(np.stack([np.asarray(getattr(m, spec.name), dtype=float).reshape(shape[:2])
                                    for m in nominal_models], axis=2))
        return layout.pack(thetas, delta0)
    rng = np.random.default_rng(config.weight_init_seed)
    scale = np.asarray(config.weight_init_row_scale, dtype=float)
    thetas = [initial_weights(shape, config.weight_init, scale[list(spec.rows)], rng)
              for spec, shape in zip(layout.specs, layout.theta_shapes)]
    return layout.pack(thetas, delta0)


def nominal_prior_models(premise, projector, plan=None, q0=None, config: AdaptiveFuzzy | None = None,
                         joint2_reference: float | None = None):
    """The nominal model (:func:`drake_afc.task_space_dynamics.combined_model`) at each rule's centre: the tube
    premise's samples (q_l, qdot_l), or for the time premise the planned joint motion at the rule times
    (the same kinematic pre-pass, from ``q0`` along ``plan``)."""
    from drake_afc.task_space_dynamics import combined_model

    if premise.kind == "trajectory_tube":
        q_s, qdot_s = premise.q_samples, premise.qdot_samples
    else:
        q_s, qdot_s = plan_joint_motion(projector, plan, q0, premise.rule_base.centres[:, 0],
                                        **_pre_pass_options(config, joint2_reference))
    return [combined_model(projector, q, qdot) for q, qdot in zip(q_s, qdot_s)]


# ---------------------------------------------------------------------------------------------------------
# The shared law: reference signals and sliding vector
# ---------------------------------------------------------------------------------------------------------
class LawEvaluation:
    """Everything one evaluation of the law computes (what the output and the update laws share)."""

    __slots__ = ("task", "null", "nu_r", "nudot_r", "s", "task_force", "phis", "state", "delta_hat", "estimates")

    def __init__(self, task, null, nu_r, nudot_r, s, task_force, phis=None, state=None, delta_hat=None,
                 estimates=None):
        self.task, self.null, self.nu_r, self.nudot_r, self.s = task, null, nu_r, nudot_r, s
        self.task_force, self.phis, self.state, self.delta_hat, self.estimates = (
            task_force, phis, state, delta_hat, estimates)


class ControlLaw:
    """Sliding slope, damping and null reference of the law (the part shared by both controllers)."""

    def __init__(self, config, q_ref: np.ndarray, null_rates: NullSpaceRates | None,
                 joint2_reference: float | None = None):
        self.sliding_slope = np.asarray(config.sliding_slope, dtype=float)
        self.damping = np.concatenate([np.asarray(config.task_damping, dtype=float), [float(config.null_damping)]])
        self.damping_rate_limit = float(config.damping_rate_limit)  # 1/s; 0: the constant K
        self.null_reference = config.null_reference
        self.posture_gain = np.asarray(config.null_posture_gain, dtype=float)
        self.joint2_gain = float(config.null_joint2_gain)
        self.joint2_min_abs_z = float(config.null_joint2_min_abs_z)
        self.joint2_activation = tuple(float(v) for v in config.null_joint2_activation)
        self.joint_limit_gain = float(config.joint_limit_gain)
        self.compensate_contact_wrench = bool(config.compensate_contact_wrench)
        self.q_ref = np.array(q_ref, dtype=float)
        # the joint-2 position N2 holds (rad); default q_ref[2] (joint2_hold_position computes the others)
        self.joint2_reference = float(self.q_ref[_JOINT2] if joint2_reference is None else joint2_reference)
        self.null_rates = null_rates
        if self.null_reference in ("N1", "N2", "joint_limits") and null_rates is None:
            raise ValueError(f"null reference {self.null_reference} needs a NullSpaceRates")
        if self.null_reference == "joint_limits":
            self.q_min, self.q_max = null_rates.position_limits()
        self._n1_static = self.null_reference == "N1" and not np.any(self.posture_gain)
        fraction = float(config.reference_speed_fraction)
        self.speed_limits = None  # the governor's limits (rad/s, the fraction applied); None: off
        self.speed_band = (0.0, 0.0)  # manipulability: governed fully below [0], not at all above [1]
        if fraction > 0.0:
            if null_rates is None:
                raise ValueError("the reference speed governor needs a NullSpaceRates (for the velocity limits)")
            self.speed_limits = fraction * null_rates.velocity_limits()
            self.speed_band = tuple(float(v) for v in config.reference_speed_band)

    def task_damping_matrix(self, d) -> np.ndarray | None:
        """K_eff of the task rows at the Decomposition ``d`` (adaptive_law.rate_limited_task_damping with the
        nominal Lambda_x), or None when the rate limit is off (then diag(k_d) acts)."""
        if self.damping_rate_limit <= 0.0:
            return None
        return rate_limited_task_damping(self.damping[:6], d.Lambda_x, self.damping_rate_limit)

    def govern_throughout(self) -> None:
        """Keeps the reference speed governor on at every manipulability (for a run that starts in the singular
        region: leaving it, the law has a plan to catch up on, which it would do at many times the speed limits)."""
        if self.speed_limits is None:
            raise ValueError("the reference speed governor is off (reference_speed_fraction = 0)")
        self.speed_band = (math.inf, math.inf)

    def references(self, d, desired: DesiredTaskState, t: float = math.inf):
        """(task reference, null reference, nu_r, nudot_r, s) at the Decomposition ``d`` and time ``t`` (s; it
        only matters inside the N2 activation window)."""
        task = task_reference(d.position, d.rotation, d.task_velocity, desired, self.sliding_slope)
        kind = self.null_reference
        beta, beta_dot = activation_ramp(t, *self.joint2_activation) if kind == "N2" else (0.0, 0.0)
        if kind == "N0" or self._n1_static:
            null = null_reference_n0()
        elif kind == "joint_limits":
            Z_dot, _, _ = self.null_rates.rates(d.q, d.qdot, at_q=(d.Z, d.Z_bar, None))
            null = null_reference_joint_limits(d.Z, Z_dot, d.q, d.qdot, self.q_min, self.q_max,
                                               self.joint_limit_gain, float(d.Lambda_v))
        elif beta == 0.0:  # N1, or N2 before its activation window
            _, Z_bar_dot, _ = self.null_rates.rates(d.q, d.qdot, at_q=(d.Z, d.Z_bar, None))
            null = null_reference_n1(d.Z_bar, Z_bar_dot, d.q, d.qdot, self.q_ref, self.posture_gain)
        else:
            Z_dot, Z_bar_dot, J_bar_dot = self.null_rates.rates(d.q, d.qdot, with_jbar=True,
                                                                at_q=(d.Z, d.Z_bar, d.J_bar))
            j = _JOINT2
            null = null_reference_n2(d.J_bar[j], J_bar_dot[j], float(d.Z[j]), float(Z_dot[j]), task.xdot_r,
                                     task.xddot_r, float(d.q[j]), float(d.qdot[j]), self.joint2_reference,
                                     self.joint2_gain, self.joint2_min_abs_z)
            if beta < 1.0:
                posture = null_reference_n1(d.Z_bar, Z_bar_dot, d.q, d.qdot, self.q_ref, self.posture_gain)
                null = blend_null_references(posture, null, beta, beta_dot)
            if self.speed_limits is not None:
                null = limit_null_reference(null, d.J_bar @ task.xdot_r,
                                            J_bar_dot @ task.xdot_r + d.J_bar @ task.xddot_r, d.Z, Z_dot,
                                            self.speed_limits)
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
        s = sliding_vector(d.task_velocity, d.null_velocity, nu_r[:6], nu_r[6])
        return task, null, nu_r, nudot_r, s


# ---------------------------------------------------------------------------------------------------------
# The compiled hot path (drake_afc.compiled_law)
# ---------------------------------------------------------------------------------------------------------
BACKENDS = ("compiled", "numpy")
def _compiled_kernels():
    """drake_afc.compiled_law, its kernels compiled (or loaded from numba's on-disk cache) once per process."""
    from drake_afc import compiled_law

    seconds = compiled_law.ensure_compiled()
    _log.debug("controller kernels ready (first compile/load %.2f s)", seconds)
    return compiled_law


def compiled_path_supports(premise, null_rates) -> bool:
    """Whether the compiled kernels cover this premise and null-rate model (the built-in premises of docs/method.md (Control law) and
    NullSpaceRates; any other premise object runs the numpy path)."""
    premise_ok = type(premise) in (TimePremise, TrajectoryTubePremise)
    if premise_ok and type(premise) is TrajectoryTubePremise:
        premise_ok = premise.position_rules.num_inputs == 7 and premise.state_rules.num_inputs == 14
    return premise_ok and (null_rates is None or type(null_rates) is NullSpaceRates)


def _full_inverse_widths(rule_base: GaussianRuleBase) -> np.ndarray:
    """1/sigma as an (R, p) array (the same division GaussianRuleBase does, so the same bits)."""
    return np.ascontiguousarray(np.broadcast_to(1.0 / rule_base.widths, rule_base.centres.shape))


class _LawWorkspace:
    """Per-context buffers of the compiled law (the controller's cache value): the law's output and
    intermediates (drake_afc.compiled_law.OUT_* layout), the firing strengths, the null-space values at the
    displaced configurations, and whether the projector's inverse was damped."""

    def __init__(self, num_rules: int, out_size: int):
        from drake_afc.compiled_law import OUT_NU_R, OUT_NUDOT_R, OUT_S, OUT_U

        self.out = np.zeros(out_size)
        # views (made once: slicing costs ~0.2 us a call)
        self.u, self.s = self.out[OUT_U:OUT_U + 7], self.out[OUT_S:OUT_S + 7]
        self.nu_r, self.nudot_r = self.out[OUT_NU_R:OUT_NU_R + 7], self.out[OUT_NUDOT_R:OUT_NUDOT_R + 7]
        self.phis = np.zeros((2, num_rules))
        self.Z_hi, self.Z_bar_hi, self.J_bar_hi = np.zeros(7), np.zeros(7), np.zeros((7, 6))
        self.Z_lo, self.Z_bar_lo, self.J_bar_lo = np.zeros(7), np.zeros(7), np.zeros((7, 6))
        self.status = 0  # compiled_law.STATUS_*
        self.is_damped = False

    def __deepcopy__(self, memo):  # Drake clones the cache value per context: fresh buffers, same sizes
        return _LawWorkspace(self.phis.shape[1], self.out.size)


class _CompiledLaw:
    """The adaptive controller's law bound to the compiled kernels: the controller's constants packed once,
    and the Python glue around the kernels (Drake's J and M at the finite-difference configurations)."""

    def __init__(self, config: AdaptiveFuzzy, law: ControlLaw, premise, update: UpdateLaw,
                 layout: AdaptiveStateLayout):
        k = _compiled_kernels()
        self._k = k
        self._law = law
        self._premise = premise
        self._layout = layout
        if law.null_reference == "N0" or law._n1_static:
            self._null_mode = k.NULL_MODES["N0"]
        else:
            self._null_mode = k.NULL_MODES[law.null_reference]
        rates = law.null_rates
        self._rates = rates
        if rates is not None:
            self._step, self._central = rates.step, rates.scheme == "central"
            self._unit = rates.null_scaling == "unit"
            self._threshold, self._max_damping = rates.singular_threshold, rates.max_damping
        q_min = getattr(law, "q_min", np.zeros(7))
        q_max = getattr(law, "q_max", np.ones(7))
        self._params = k.pack_parameters(law.sliding_slope, law.damping, law.posture_gain, law.q_ref, q_min, q_max,
                                         law.joint2_reference, law.joint2_gain, law.joint2_min_abs_z,
                                         law.joint_limit_gain, config.boundary_layer, law.damping_rate_limit)
        self._robust_shape = k.ROBUST_SHAPES[config.robust_shape]
        if isinstance(premise, TimePremise):
            self._premise_kind = k.PREMISE_TIME
            rules_a = rules_b = premise.rule_base
        else:
            self._premise_kind = k.PREMISE_TUBE
            rules_a, rules_b = premise.position_rules, premise.state_rules
        self._centres_a = np.ascontiguousarray(rules_a.centres)
        self._inv_widths_a = _full_inverse_widths(rules_a)
        self._centres_b = np.ascontiguousarray(rules_b.centres)
        self._inv_widths_b = _full_inverse_widths(rules_b)
        gains = np.zeros((5, 7))  # gamma_k rho_i per estimator row (UpdateLaw.row_gains)
        for row, g in zip(gains, update.row_gains):
            row[:g.shape[0]] = g[:, 0, 0]
        self._gains = gains
        self._sigma, self._robust_rates = update.sigma, update.robust_rates
        self._dead_zone, self._leakage = update.dead_zone, update.robust_leakage
        self._compensate = law.compensate_contact_wrench
        self._no_wrench = np.zeros(6)
        self._speed_limits = law.speed_limits if law.speed_limits is not None else np.ones(7)

    def new_workspace(self) -> _LawWorkspace:
        return _LawWorkspace(self._layout.num_rules, self._k.OUT_SIZE)

    def _null_space_at(self, q, with_jbar, Z, Z_bar, J_bar):
        """Z, Zbar (, Jbar) of the nominal model at q into the buffers (NullSpaceRates.evaluate)."""
        J_drake, M = self._rates.drake_jacobian_and_mass(q)
        w = self._k.null_space_values(J_drake, M, self._unit, self._threshold, self._max_damping, with_jbar,
                                      Z, Z_bar, J_bar)
        if w < 1e-12:  # singular J (SVD null vector) or a matrix that is not positive definite: the reference
            values = self._rates.evaluate(q, with_jbar)  # raises numpy.linalg.LinAlgError for the latter
            Z[:], Z_bar[:] = values[0], values[1]
            if with_jbar:
                J_bar[:] = values[2]

    def evaluate(self, d, desired, wrench, t: float, x, ws: _LawWorkspace) -> None:
        """The law at the decomposition ``d``, the desired 19-vector, the wrench (6, or None), time t (s) and
        the adaptive state x, into ``ws``."""
        law, mode = self._law, self._null_mode
        beta = beta_dot = 0.0
        if mode == 3:  # N2: blended in from N1 over the activation window
            beta, beta_dot = activation_ramp(t, *law.joint2_activation)
        q, qdot, Z, Z_bar, J_bar = d.q, d.qdot, d.Z, d.Z_bar, d.J_bar
        Z_hi, Z_bar_hi, J_bar_hi = Z_lo, Z_bar_lo, J_bar_lo = Z, Z_bar, J_bar
        scale = 0.0
        if mode != 0:
            # |qdot| as np.linalg.norm computes it (sqrt of the dot product): the same h as NullSpaceRates.rates
            speed = math.sqrt(qdot.dot(qdot))
            if speed >= 1e-12:
                with_jbar = mode == 3 and beta > 0.0
                h = self._step / speed
                Z_hi, Z_bar_hi, J_bar_hi = ws.Z_hi, ws.Z_bar_hi, ws.J_bar_hi
                self._null_space_at(q + h * qdot, with_jbar, Z_hi, Z_bar_hi, J_bar_hi)
                if self._central:
                    Z_lo, Z_bar_lo, J_bar_lo = ws.Z_lo, ws.Z_bar_lo, ws.J_bar_lo
                    self._null_space_at(q - h * qdot, with_jbar, Z_lo, Z_bar_lo, J_bar_lo)
                    scale = 0.5 / h
                else:
                    scale = 1.0 / h
        use_wrench = self._compensate and wrench is not None
        ws.status = self._k.law_step(
            t, q, qdot, d.position, d.rotation, d.task_velocity, d.null_velocity, desired,
            wrench if use_wrench else self._no_wrench, use_wrench, x, Z, Z_bar, J_bar, d.Lambda_v,
            np.ascontiguousarray(d.Lambda_x),
            Z_hi, Z_bar_hi, J_bar_hi, Z_lo, Z_bar_lo, J_bar_lo, scale, mode, beta, beta_dot, d.manipulability,
            self._speed_limits, law.speed_band[0], law.speed_band[1], law.speed_limits is not None, self._params,
            self._robust_shape, self._premise_kind, self._centres_a, self._inv_widths_a, self._centres_b,
            self._inv_widths_b, ws.phis, ws.out)
        ws.is_damped = d.damping > 0.0
        if ws.status == self._k.STATUS_PREMISE_NOT_FINITE:
            self._premise.strengths(t, d.q, d.qdot)  # raises the reference's ValueError naming the input
            raise ValueError(f"premise input not finite at t={t}")

    def rates(self, ws: _LawWorkspace, x, ramp: float, out) -> None:
        """d/dt of the adaptive state x times ``ramp`` (0 holds the weights) into ``out``."""
        self._k.weight_rates(x, ws.phis, ws.s, ws.nu_r, ws.nudot_r, self._gains, self._sigma, self._robust_rates,
                             self._dead_zone, self._leakage, ramp, out)

    def law_evaluation(self, ws: _LawWorkspace, x) -> LawEvaluation:
        """The workspace as a LawEvaluation (copies; diagnostics, not the hot path)."""
        k, o = self._k, ws.out.copy()
        nu_r, nudot_r, s = o[k.OUT_NU_R:k.OUT_NU_R + 7], o[k.OUT_NUDOT_R:k.OUT_NUDOT_R + 7], o[k.OUT_S:k.OUT_S + 7]
        task = TaskReference(e=o[k.OUT_E:k.OUT_E + 6], e_dot=o[k.OUT_E_DOT:k.OUT_E_DOT + 6], eta=float(o[k.OUT_ETA]),
                             R_e=o[k.OUT_R_E:k.OUT_R_E + 9].reshape(3, 3), xdot_r=nu_r[:6], xddot_r=nudot_r[:6],
                             s_x=s[:6])
        phi_a, phi_b = ws.phis[0].copy(), ws.phis[1].copy()
        phis = (phi_a, phi_b, phi_b, phi_a, phi_a)
        x = np.array(x)
        return LawEvaluation(task, NullReference(float(nu_r[6]), float(nudot_r[6])), nu_r, nudot_r, s,
                             o[k.OUT_U:k.OUT_U + 7], phis, x, x[self._layout.robust_slice],
                             fuzzy_estimates(self._layout.thetas(x), phis))


# ---------------------------------------------------------------------------------------------------------
# LeafSystems
# ---------------------------------------------------------------------------------------------------------
class _TaskNullLawSystem(LeafSystem):
    """What the adaptive and the oracle controller share: the ports, the per-context "law" cache entry that
    both outputs read (the law is evaluated once per context; it depends on all sources: inputs, time,
    state), the references at the inputs, and the outputs. Subclasses set ``_law`` (a ControlLaw) and
    implement ``_calc_law(context, value)``. ``cache_prototype``: the cache value each context clones (None:
    ``_calc_law`` sets a new value each time)."""

    def __init__(self, cache_prototype=None):
        super().__init__()
        self._kinematics = self.DeclareAbstractInputPort("kinematics", AbstractValue.Make(None))
        self._desired = self.DeclareVectorInputPort("desired_task_state", DESIRED_TASK_STATE_SIZE)
        self._wrench = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self._cache = self.DeclareCacheEntry(
            "law", ValueProducer(allocate=AbstractValue.Make(cache_prototype).Clone, calc=self._calc_law),
            prerequisites_of_calc={self.all_sources_ticket()})
        ticket = {self._cache.ticket()}
        self.DeclareVectorOutputPort("task_force", BasicVector(7), self._calc_task_force,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("sliding_vector", BasicVector(7), self._calc_sliding_vector,
                                     prerequisites_of_calc=ticket)

    @property
    def law(self) -> ControlLaw:
        return self._law

    def get_input_port_kinematics(self):
        return self._kinematics

    def get_input_port_desired_task_state(self):
        return self._desired

    def get_input_port_contact_wrench(self):
        return self._wrench

    def evaluate_law(self, context) -> LawEvaluation:
        """The cached evaluation at ``context`` (this system's context)."""
        return self._cache.Eval(context)

    def _references(self, context):
        """(Decomposition, task reference, null reference, nu_r, nudot_r, s) at the inputs of ``context``."""
        d = self._kinematics.Eval(context)
        desired = DesiredTaskState.unpack(self._desired.Eval(context))
        return (d, *self._law.references(d, desired, context.get_time()))

    def _measured_wrench(self, context):
        """The contact wrench for the -F_ext feed-forward of (paper 16), or None when it is off."""
        return self._wrench.Eval(context) if self._law.compensate_contact_wrench else None

    def _calc_task_force(self, context, output):
        u = self._cache.Eval(context).task_force
        if not np.isfinite(u).all():
            raise RuntimeError(f"{type(self).__name__}: non-finite task_force {u} at t={context.get_time()}")
        output.SetFromVector(u)

    def _calc_sliding_vector(self, context, output):
        output.SetFromVector(self._cache.Eval(context).s)


class FuzzyAdaptiveController(_TaskNullLawSystem):
    """Theorem 1: fuzzy estimates of the task/null-space model, robust terms and their update laws.

    .. pydrake_system::

        name: FuzzyAdaptiveController
        input_ports:
        - kinematics
        - desired_task_state
        - contact_wrench
        output_ports:
        - task_force
        - sliding_vector

    * ``kinematics`` (abstract): the projector's Decomposition (nominal model at the measured state).
    * ``desired_task_state`` (19): pose, twist and acceleration of E in the world frame W
      (m, quaternion wxyz, m/s, rad/s, m/s^2, rad/s^2; layout in drake_afc.task_state).
    * ``contact_wrench`` (6): the environment's wrench on the robot at E, W, [force (N); moment (N m)].
    * ``task_force`` (7): [F_x; F_n] of (paper 16)–(paper 17): F_x = [force (N); moment (N m)] at E in W and the
      null-space force F_n, for the projector's ``task_force`` input.
    * ``sliding_vector`` (7): s = nu - nu_r = [v - v_r (m/s); w - w_r (rad/s); null velocity error]
      (diagnostics).

    Continuous state (:class:`drake_afc.adaptive_law.AdaptiveStateLayout`): Theta of A_t, B_tx, B_tv, G_x,
    G_v (945 with R = 9) then delta_hat (7). Its time derivatives are (paper 20) (element form, optional
    sigma-modification) and (paper 19) (dead zone); zero when ``config.adapt`` is false.

    One cache entry ("law") computes the references, firing strengths, estimates and the force once per
    context; the output and the derivatives both read it.

    ``backend``: "compiled" (default) evaluates the law with the fused numba kernels of
    drake_afc.compiled_law (~10x faster; a premise other than TimePremise/TrajectoryTubePremise runs the
    numpy path); "numpy" with the reference functions of drake_afc.adaptive_law. Both give the same numbers
    (tests/test_compiled_law.py).
    """

    def __init__(self, config: AdaptiveFuzzy, premise, null_rates: NullSpaceRates | None, q_ref: np.ndarray,
                 initial_state: np.ndarray | None = None, joint2_reference: float | None = None,
                 sample_period: float | None = None, backend: str = "compiled"):
        if sample_period is not None and not (math.isfinite(sample_period) and sample_period > 0):
            raise ValueError(f"sample_period must be > 0 s or None, got {sample_period}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {backend!r}")
        config.validate()
        law = ControlLaw(config, q_ref, null_rates, joint2_reference)
        layout = AdaptiveStateLayout(config.num_rules)
        update = UpdateLaw(
            layout, [config.gain_A_t, config.gain_B_tx, config.gain_B_tv, config.gain_G_x, config.gain_G_v],
            config.adaptation_row_scale, config.sigma_modification, config.robust_gain_rate, config.dead_zone,
            config.robust_leakage)
        compiled = None
        if backend == "compiled" and compiled_path_supports(premise, null_rates):
            compiled = _CompiledLaw(config, law, premise, update, layout)
        super().__init__(compiled.new_workspace() if compiled is not None else None)
        self._compiled = compiled
        self._config = config
        self._premise = premise
        self._law = law
        self._layout = layout
        x0 = initial_adaptive_state(config, self._layout) if initial_state is None else np.array(
            initial_state, dtype=float)
        if x0.shape != (self._layout.size,):
            raise ValueError(f"initial_state must have {self._layout.size} entries, got {x0.shape}")
        self._x0 = x0
        self._update = update
        self._rates = np.zeros(self._layout.size)  # reused derivative buffer
        self._sample_period = sample_period
        # The continuous state is x / scale, so that the integrator's absolute error control allows scale x its
        # accuracy on the weights (AdaptiveFuzzy.weight_state_scale); the discrete state is x itself.
        self._state_scale = float(config.weight_state_scale) if sample_period is None else 1.0
        self._scaled_state = np.empty(x0.size)  # x = scale * (continuous state), reused
        if sample_period is None:
            self.DeclareContinuousState(BasicVector(x0 / self._state_scale))
        else:
            # A sampled controller (a real robot's 1 kHz loop): the weights are discrete state, advanced by one
            # forward-Euler step of the same update laws at each tick; nothing is integrated between ticks.
            self._state_index = self.DeclareDiscreteState(x0)
            self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._advance_weights)

    # --- accessors ---------------------------------------------------------------------------------------
    @property
    def config(self) -> AdaptiveFuzzy:
        return self._config

    @property
    def layout(self) -> AdaptiveStateLayout:
        return self._layout

    @property
    def premise(self):
        return self._premise

    @property
    def update_law(self) -> UpdateLaw:
        """The update laws (gains gamma_A rho_i, gamma rho_i, sigma, dead zone)."""
        return self._update

    @property
    def sample_period(self) -> float | None:
        """None for the continuous-time law; else the tick (s) of the sampled law's discrete weights."""
        return self._sample_period

    @property
    def backend(self) -> str:
        """"compiled" when the numba kernels evaluate the law, else "numpy"."""
        return "numpy" if self._compiled is None else "compiled"

    def initial_state(self) -> np.ndarray:
        return self._x0.copy()

    @property
    def state_scale(self) -> float:
        """The continuous state is [Theta; delta_hat] / state_scale (1 when sampled); see weight_state_scale."""
        return self._state_scale

    def adaptive_state(self, context) -> np.ndarray:
        """[Theta; delta_hat] in ``context`` (continuous state times state_scale or, when sampled, discrete)."""
        if self._sample_period is None:
            return self._state_scale * context.get_continuous_state_vector().CopyToVector()
        return context.get_discrete_state(self._state_index).CopyToVector()

    def set_adaptive_state(self, context, x) -> None:
        """Sets [Theta; delta_hat] = ``x`` in this system's ``context`` (the inverse of adaptive_state)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self._layout.size,):
            raise ValueError(f"x must have {self._layout.size} entries, got {x.shape}")
        if self._sample_period is None:
            context.SetContinuousState(x / self._state_scale)
        else:
            context.SetDiscreteState(self._state_index, x)

    def evaluate_law(self, context) -> LawEvaluation:
        if self._compiled is None:
            return super().evaluate_law(context)
        return self._compiled.law_evaluation(self._cache.Eval(context), self.adaptive_state(context))

    # --- calculations ------------------------------------------------------------------------------------
    def _state_view(self, context) -> np.ndarray:
        """[Theta; delta_hat] in ``context``, read only: a view of the state, or of a reused buffer when scaled."""
        if self._sample_period is None:
            stored = context.get_continuous_state_vector().get_value()
            if self._state_scale == 1.0:
                return stored
            return np.multiply(stored, self._state_scale, out=self._scaled_state)
        return context.get_discrete_state(self._state_index).get_value()

    def _calc_law(self, context, value):
        if self._compiled is not None:
            self._compiled.evaluate(self._kinematics.Eval(context), self._desired.Eval(context),
                                    self._measured_wrench(context), context.get_time(), self._state_view(context),
                                    value.get_mutable_value())
            return
        d, task, null, nu_r, nudot_r, s = self._references(context)
        x = self.adaptive_state(context)
        thetas, delta_hat = self._layout.thetas(x), x[self._layout.robust_slice]
        phis = self._premise.strengths(context.get_time(), d.q, d.qdot)
        estimates = fuzzy_estimates(thetas, phis)
        cfg = self._config
        u = control_force(model_feedforward(*estimates, nu_r, nudot_r), s, self._law.damping,
                          self._measured_wrench(context),
                          robust_term(delta_hat, s, cfg.boundary_layer, cfg.robust_shape),
                          self._law.task_damping_matrix(d))
        value.set_value(LawEvaluation(task, null, nu_r, nudot_r, s, u, phis, x, delta_hat, estimates))

    def _calc_task_force(self, context, output):
        if self._compiled is None:
            return super()._calc_task_force(context, output)
        ws = self._cache.Eval(context)
        u = ws.u
        if ws.status != 0:
            raise RuntimeError(f"{type(self).__name__}: non-finite task_force {u} at t={context.get_time()}")
        output.SetFromVector(u)

    def _calc_sliding_vector(self, context, output):
        if self._compiled is None:
            return super()._calc_sliding_vector(context, output)
        output.SetFromVector(self._cache.Eval(context).s)

    def _ramp(self, context) -> float:
        """The adaptation ramp at ``context``'s time; 0 when adaptation is off."""
        return activation_ramp(context.get_time(), *self._config.adaptation_ramp)[0] if self._config.adapt else 0.0

    def _compiled_rates(self, context, out: np.ndarray) -> np.ndarray:
        """The compiled _weight_rates, into ``out``."""
        ws = self._cache.Eval(context)
        ramp = self._ramp(context)
        if ws.is_damped:  # see _weight_rates
            ramp = 0.0
        self._compiled.rates(ws, self._state_view(context), ramp, out)
        return out

    def _weight_rates(self, context) -> np.ndarray:
        """d/dt [Theta; delta_hat] at ``context``: the update laws, scaled by the adaptation ramp."""
        rates = self._rates
        if self._compiled is not None:
            return self._compiled_rates(context, rates)
        ramp = self._ramp(context)
        if ramp > 0.0 and self._kinematics.Eval(context).is_damped:
            # Near a singularity the projector's inverse is damped: the task coordinates of Theorem 1 (J of full
            # rank) do not exist, and adapting on that data diverges (q = 0: torques ~1e6 N m within 0.7 s).
            # The weights are held until the decomposition is exact again.
            ramp = 0.0
        if ramp > 0.0:
            ev = self._cache.Eval(context)
            self._update.rates(ev.state, ev.phis, ev.s, ev.nudot_r, ev.nu_r, rates)
            if ramp < 1.0:
                rates *= ramp
        else:
            rates[:] = 0.0  # adaptation off, or not yet ramped in
        return rates

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self._sample_period is not None:
            return  # no continuous state
        if self._compiled is not None:  # straight into Drake's derivative buffer
            out = derivatives.get_mutable_vector().get_mutable_value()
            self._compiled_rates(context, out)
            if self._state_scale != 1.0:
                out /= self._state_scale
            return
        derivatives.get_mutable_vector().SetFromVector(self._weight_rates(context) / self._state_scale)

    def _advance_weights(self, context, discrete_state):
        x = context.get_discrete_state(self._state_index).get_value()
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            x + self._sample_period * self._weight_rates(context))


class OracleController(_TaskNullLawSystem):
    """The Theorem-1 law with the exact nominal model in place of the fuzzy estimates (no adaptation, no
    robust term): a baseline and a test instrument.

    .. pydrake_system::

        name: OracleController
        input_ports:
        - kinematics
        - desired_task_state
        - contact_wrench
        output_ports:
        - task_force
        - sliding_vector

    Ports as for :class:`FuzzyAdaptiveController`. ``model(projector, q, qdot, decomposition)`` returns the
    combined model (A_t, B_tx, B_tv, G_x, G_v) of the nominal plant at the measured state; by default
    :func:`drake_afc.task_space_dynamics.combined_model` (exact closed forms, Christoffel C by polarisation).
    """

    def __init__(self, config: Oracle, projector, null_rates: NullSpaceRates | None, q_ref: np.ndarray,
                 model=None, joint2_reference: float | None = None):
        super().__init__()
        config.validate()
        if model is None:
            from drake_afc.task_space_dynamics import combined_model as model
        self._config = config
        self._projector = projector
        self._model = model
        self._law = ControlLaw(config, q_ref, null_rates, joint2_reference)

    @property
    def config(self) -> Oracle:
        return self._config

    def _calc_law(self, context, value):
        d, task, null, nu_r, nudot_r, s = self._references(context)
        m = self._model(self._projector, d.q, d.qdot, d)
        u = control_force(model_feedforward(m.A_t, m.B_tx, m.B_tv, m.G_x, m.G_v, nu_r, nudot_r), s,
                          self._law.damping, self._measured_wrench(context),
                          task_damping_matrix=self._law.task_damping_matrix(d))
        value.set_value(LawEvaluation(task, null, nu_r, nudot_r, s, u, estimates=m))


# ---------------------------------------------------------------------------------------------------------
# Diagram hook (drake_afc.diagram._add_controller)
# ---------------------------------------------------------------------------------------------------------
def null_space_rates_for(config, projector) -> NullSpaceRates:
    """The NullSpaceRates matching ``projector``'s frame and options and the controller's rate settings."""
    return NullSpaceRates(projector.nominal_plant, projector.frame_name, projector.null_scaling,
                          projector.singular_threshold, projector.max_damping, config.null_rate_step,
                          config.null_rate_scheme)


def add_fuzzy_adaptive_controller(builder, config, projector, plan, q0, desired_port, wrench_port, *,
                                  contact_time: float, duration: float, name: str = "controller",
                                  sample_period: float | None = None):
    """Adds the paper's controller (an ``AdaptiveFuzzy`` config) or its exact-model variant (an ``Oracle``
    config) to ``builder`` as ``name`` and wires it in a loop with ``projector``:

    projector.kinematics -> controller.kinematics, ``desired_port`` (a DesiredTaskState vector, e.g. the
    nominal trajectory or the force loop's adapter) -> desired_task_state, ``wrench_port`` (the measured
    contact wrench) -> contact_wrench, controller.task_force -> projector.task_force.

    ``plan`` (a NominalPlan) and ``q0`` (rad) feed the pre-pass that places the rule centres and the nominal
    prior; ``contact_time`` (s) ends the trajectory-tube premise, ``duration`` (s) is the time premise's default
    horizon. The joint torques are the projector's ``generalized_force`` output: connect it to the plant (or
    through :func:`drake_afc.diagram.add_torque_saturation`). ``sample_period`` (s): the adaptive weights are
    discrete state advanced at that tick (pair it with a zero-order hold on the torque,
    :func:`drake_afc.diagram.add_zero_order_hold`); None: continuous. Returns the controller.
    """
    null_rates = null_space_rates_for(config, projector)
    joint2_reference = None
    if config.null_reference == "N2":
        joint2_reference = joint2_hold_position(config, projector, plan, q0)
    if isinstance(config, AdaptiveFuzzy):
        premise = make_premise(config, projector, plan, q0, contact_time, duration, joint2_reference)
        initial_state = None
        if config.weight_init == "nominal_prior":
            models = nominal_prior_models(premise, projector, plan, q0, config, joint2_reference)
            initial_state = initial_adaptive_state(config, AdaptiveStateLayout(config.num_rules), models)
        controller = FuzzyAdaptiveController(config, premise, null_rates, q0, initial_state, joint2_reference,
                                             sample_period)
        _log.debug("adaptive fuzzy controller: %s premise, R = %d, %d continuous states, adapt = %s",
                   premise.kind, config.num_rules, controller.layout.size, config.adapt)
    elif isinstance(config, Oracle):
        controller = OracleController(config, projector, null_rates, q0, joint2_reference=joint2_reference)
    else:
        raise TypeError(f"add_fuzzy_adaptive_controller: not an AdaptiveFuzzy/Oracle config: {type(config).__name__}")
    start = projector.compute(np.asarray(q0, dtype=float), np.zeros(7))
    if controller.law.speed_limits is not None and start.manipulability < controller.law.speed_band[1]:
        # A start inside the singular region (e.g. q = 0): measured from q = 0 with the paper's error, the adaptive
        # law peaked at 10.7x the velocity limits with the governor on in the band only, 1.2x with it throughout.
        controller.law.govern_throughout()
        _log.info("%s: singular start (manipulability %.3g): reference speed governor on throughout", name,
                  start.manipulability)
    builder.AddNamedSystem(name, controller)
    builder.Connect(projector.GetOutputPort("kinematics"), controller.GetInputPort("kinematics"))
    builder.Connect(desired_port, controller.GetInputPort("desired_task_state"))
    builder.Connect(wrench_port, controller.GetInputPort("contact_wrench"))
    builder.Connect(controller.GetOutputPort("task_force"), projector.GetInputPort("task_force"))
    return controller
