"""Scenario fields of the paper's adaptive fuzzy controller (Theorem 1) and of its oracle variant.

Read by ``yaml_load_typed`` (no ``from __future__ import annotations``: the field types are read at run time).
Gains follow the paper's numbers and the deviations a working set needs (docs/method.md, Deviations).

Two gain sets matter:

* the dataclass defaults are the project's WORKING set, which starts WITHOUT a model (zero initial weights) and
  meets the paper's claims F1-F6 on diagrams/paper_fig3.yaml (tests/test_paper_scenario.py);
* :func:`paper_literal_adaptive_fuzzy` (and ``diagrams/adaptive_paper_literal.yaml``) is the paper's LITERAL
  set: k_d,rot = 1e-5/1e-4/1e-4, U[0,1] initial consequents. It is expected not to work.

The fields come in groups (Damping, NullTask, CorrectionMotion, SpeedGovernor, WrenchFeedforward; Premise,
InitialWeights, Adaptation, RobustTerm): a scenario sets a group as a mapping (``damping: {rate_limit: 0}``, the rest
of the group at its defaults) or field by field (``--set controller.damping.rate_limit=0``); a flat name of before the
grouping is read at its new place with a warning naming it (``MOVED_FIELDS``), so older files and run folders load.

Units: Lambda in 1/s; k_d in N s/m (translation) and N m s/rad (rotation); k_n in 1/s with the mass-normalised
Z (projector.null_scaling = "mass"); adaptation gains gamma_A are in [A]/([s][b] s) per unit row scale.
"""

import copy
import dataclasses
import math
import typing
from dataclasses import dataclass, field

from drake_afc.math.adaptive_law import JOINT2
from drake_afc.validation import (
    MIN_IK_STEP,
    is_real,
    require,
    require_bool,
    require_choice,
    require_range,
    require_vector_range,
)

PREMISES = ("trajectory_tube", "time")
WEIGHT_INITS = ("zero", "scaled_uniform", "literal_uniform", "nominal_prior")
NULL_REFERENCES = ("N0", "N1", "N2", "joint_limits")
ROBUST_SHAPES = ("tanh", "sat", "sign")
NULL_RATE_SCHEMES = ("central", "forward")
MAX_RULES = 400

PAPER_SLIDING_SLOPE = [25.0, 25.0, 45.0, 30.0, 140.0, 40.0]
PAPER_TASK_DAMPING = [80.0, 80.0, 80.0, 1e-5, 1e-4, 1e-4]
PAPER_NULL_DAMPING = 25.0

# The working set (see the module docstring). The sliding slope sets the convergence rates once s = 0. The task
# damping acts as d Lambda_x (the damping rate limit) in all but the heaviest rows: the larger it is, the less the
# tracking error of the still-learning estimators moves the joints (k_d translation x2 took the model-free
# contact transient on joint 2 from 0.021 to 0.015 rad/s on paper_fig3).
WORKING_SLIDING_SLOPE = [12.0, 12.0, 12.0, 8.0, 8.0, 8.0]
WORKING_TASK_DAMPING = [4800.0, 4800.0, 9600.0, 80.0, 24.0, 40.0]
# k_n: the null-space velocity error decays at k_n (1/s), below the damping rate limit (1000 1/s); 600 rather than
# 200 lets a contact impulse's null-space transient decay before it shows on joint 2 (generalisation task_16: the
# joint-2 speed after contact 0.020 -> 0.015 rad/s; paper_fig3 still meets F1-F6, q2dot 0.005 rad/s after 1 s).
WORKING_NULL_DAMPING = 600.0
# N2 divides by Z_2; below z_min the division is damped (Z_2 / z_min^2, continuous through Z_2 = 0). The
# limit-aware clamp already keeps the self-motion within the joint speed bound, so the damping only has to keep
# the reference continuous near Z_2 = 0, not bounded: 0.03 lets N2 use the self-motion where Z_2 is small but not
# zero (generalisation task_13, Z_2 -0.03 -> 0 at contact: joint-2 speed above the unavoidable 0.023 -> 0.006 rad/s).
WORKING_JOINT2_MIN_ABS_Z = 0.03
# The paper's second task, "hold joint 2 still" (N2), from t = 0, at q_2(0): the initial error is removed by a
# planned correction (trajectory.initial_error_correction) and the limit-aware clamp keeps the null motion within
# the speed limits, so N2 needs no activation window (the speed-weighted correction has one of its own).
WORKING_NULL_REFERENCE = "N2"
# No damping mode faster than 1000 1/s (Damping.rate_limit): the iiwa's light wrist under a constant
# rotational damping makes a ~4000 1/s mode (tests/test_damping_rate_limit.py).
WORKING_DAMPING_RATE_LIMIT = 1000.0
# No joint mode decays slower than min(91, k_n) 1/s (Damping.rate_floor): near a singular direction
# (generalisation task_05, q6 through 0) k_d alone left joints 5 and 7 counter-rotating at 3.6x their limits.
WORKING_DAMPING_RATE_FLOOR = 100.0
WORKING_WRENCH_FILTER_TIME_CONSTANT = 0.05  # s
# N2 returns joint 2 to its hold target at lambda_2: a slow drift of the still-learning null-space estimate
# becomes a small position offset instead of a steady joint-2 speed. The target yields wherever something other
# than the hold moves joint 2 (the speed limits, a vanishing Z_2, the correction; adaptive_law.hold_target_rate),
# so the position term never drives the joint back where the limits forced it away from. 2.5 1/s lies well below
# the task rows' sliding slopes (8-12 1/s): the hold is the slower, secondary loop, and it answers the joint-2
# deviation of the model-free start's first tenths of a second (gravity not yet learned) only weakly (a larger
# lambda_2 adds null motion there: docs/robustness.md's peak joint speeds). The reference speed governor and
# the limit-aware null reference keep the joint reference within this fraction of the velocity limits at every
# manipulability (the rest is headroom for the tracking error).
WORKING_JOINT2_GAIN = 2.5
WORKING_SPEED_FRACTION = 0.8
# During a planned initial-error correction N2 holds joint 2 as everywhere else and the correction is timed on Jbar
# alone ("none"), unless holding joint 2 makes the correction slow: "auto" gives up the hold for the speed-weighted
# self-motion ("speed_weighted") when that corrects more than WORKING_CORRECTION_HOLD_SLOWDOWN times faster, or when the
# held correction ends after WORKING_CORRECTION_DEADLINE (F1's 1 s) and the speed-weighted one is shorter
# (drake_afc.correction.choose_correction_null_motion). Why a choice: the hold keeps joint 2 where the later pressing
# motion finds it (a posture reached by a free self-motion may make the hold costly there and slow the press:
# generalisation task_04 and task_19 miss F3 speed-weighted), while from some postures Jbar's motion is slow to correct
# (task_12: 1.45 s with the hold, 0.64 s speed-weighted). The factor is the price in correction time the secondary task
# is worth: 1.5 keeps the hold wherever it costs less than half again. "hold" times the correction for the self-motion
# that leaves the joint speeds lowest (as fast as the limits allow); there the limit-aware clamp works at its bound and
# the joint speeds and torques peak (task_12: over a torque limit). docs/generalisation.md compares all of them.
WORKING_CORRECTION_NULL_MOTION = "auto"
WORKING_CORRECTION_HOLD_SLOWDOWN = 1.5
WORKING_CORRECTION_DEADLINE = 1.0  # s: F1's time (docs/method.md, "Claims")
CORRECTION_NULL_MOTIONS = ("auto", "speed_weighted", "hold", "none")
WORKING_SPEED_BAND = [math.inf, math.inf]


@dataclass
class Damping:
    """k_d (N s/m translation, N m s/rad rotation), k_n (1/s, mass-normalised Z) and the damping rates (1/s)."""

    task: list[float] = field(default_factory=lambda: list(WORKING_TASK_DAMPING))  # k_d, 6 > 0
    null_space: float = WORKING_NULL_DAMPING  # k_n (1/s with the mass-normalised Z), > 0
    # Damping rate limit d_max (1/s, >= 0; 0: off, the paper's constant K). The task damping becomes
    # K_eff(q) = (K^-1 + (d_max Lambda_x(q))^-1)^-1 (adaptive_law.bounded_rate_task_damping): SPD, <= K, and no
    # damping mode of the closed loop (eigenvalue of M^-1 J^T K_eff J) is faster than d_max. Why: the constant
    # rotational K acting on the iiwa's light wrist (link 7 ~3e-4 kg m^2) makes a ~4000 1/s mode, damping no
    # actuator realises, which caps explicit integration at ~0.5 ms steps. K_eff = K wherever K / Lambda_x << d_max.
    rate_limit: float = WORKING_DAMPING_RATE_LIMIT
    # Damping rate floor d_min (1/s, >= 0; 0: off, the paper's K): K + d_min Lambda_x(q) in series with the rate
    # limit's d_max Lambda_x (adaptive_law.bounded_rate_task_damping), so that with k_n every joint mode is damped
    # at >= min(d_min d_max / (d_min + d_max), k_n), also the light modes near a singular direction that K hardly
    # reaches.
    rate_floor: float = WORKING_DAMPING_RATE_FLOOR

    def validate(self, path: str = "controller.damping") -> None:
        require_vector_range(self.task, 6, f"{path}.task", 0.0, open_low=True)
        require_range(self.null_space, f"{path}.null_space", 0.0, open_low=True)
        require_range(self.rate_limit, f"{path}.rate_limit", 0.0)
        require_range(self.rate_floor, f"{path}.rate_floor", 0.0)


@dataclass
class NullTask:
    """The null-space reference v_r (docs/method.md (References and sliding vector)): gains in 1/s, steps in rad."""

    # "N0" (v_r = 0), "N1" (projected posture hold), "N2" (joint-2 velocity zero at q_2(0), the paper's second
    # task), "joint_limits" (descend the joint-limit cost H(q) in the null space: the paper's motivation for
    # redundancy)
    reference: str = WORKING_NULL_REFERENCE
    posture_gain: list[float] = field(default_factory=lambda: [5.0] * 7)  # lambda_q per joint (1/s, >= 0), N1
    joint2_gain: float = WORKING_JOINT2_GAIN  # lambda_2 (1/s, >= 0), N2
    joint2_min_abs_z: float = WORKING_JOINT2_MIN_ABS_Z  # z_min > 0: below it N2's division by Z_2 is damped
    # k_jl (kg m^2 rad^2/s, > 0) of "joint_limits": v_r = -k_jl Zbar M^-1 grad H(q), H = 1/(2n) sum((q_i -
    # qbar_i)/(qmax_i - qmin_i))^2, qbar the mid-range, limits from the nominal plant
    # (adaptive_law.null_reference_joint_limits). 150: joint 7 started 8 deg from its limit stays >= 5.7 deg from
    # it on the paper's descent (N1: 20 deg past it), peak joint speed 2.8 rad/s (tests/test_fuzzy_adaptive_controller).
    joint_limit_gain: float = 150.0
    # Finite difference for Zbar_dot (and Jbar_dot, Z_dot for N2) along qdot: "forward" reuses the projector's
    # values at q (one extra Jacobian + mass-matrix evaluation), "central" needs two.
    rate_scheme: str = "forward"
    rate_step: float = 1e-6  # rad (> 0), length of the finite-difference step in joint space

    def validate(self, path: str = "controller.null_task") -> None:
        require_choice(self.reference, NULL_REFERENCES, f"{path}.reference")
        require_vector_range(self.posture_gain, 7, f"{path}.posture_gain", 0.0)
        require_range(self.joint2_gain, f"{path}.joint2_gain", 0.0)
        require_range(self.joint2_min_abs_z, f"{path}.joint2_min_abs_z", 0.0, open_low=True)
        require_range(self.joint_limit_gain, f"{path}.joint_limit_gain", 0.0, open_low=True)
        require_choice(self.rate_scheme, NULL_RATE_SCHEMES, f"{path}.rate_scheme")
        require_range(self.rate_step, f"{path}.rate_step", 0.0, open_low=True)


@dataclass
class CorrectionMotion:
    """The self-motion during a planned initial-error correction; the deadline in s, the slowdown a ratio."""

    # The self-motion while a planned initial-error correction runs (trajectory.initial_error_correction =
    # "planned"; without one this does nothing), and what the correction is timed on: "none": N2 within the
    # limit-aware clamp, the correction timed on Jbar alone; "speed_weighted" spreads the joint speeds over the
    # velocity limits (adaptive_law.null_reference_speed_weighted; the correction is timed for that motion) and N2
    # blends in over [T_c, T_c + ramp], once the correction is at rest (a smoothstep from the speed-weighted
    # reference); "hold": as "none", the correction timed for the self-motion that
    # leaves the joint speeds lowest; "auto": "speed_weighted" where its correction is more than
    # hold_slowdown times shorter than the one timed on Jbar or where the held one ends after
    # deadline and the speed-weighted one is shorter, else "none" (resolved when the diagram is built:
    # drake_afc.correction.resolve_correction_null_motion).
    null_motion: str = WORKING_CORRECTION_NULL_MOTION
    hold_slowdown: float = WORKING_CORRECTION_HOLD_SLOWDOWN  # >= 1, for "auto" (see above)
    # s, > 0, for "auto": where the held correction ends later and the speed-weighted one is shorter, "auto" takes
    # the speed-weighted one whatever the slowdown (F1 asks for the initial error to be gone at 1 s); where it
    # keeps the hold past the deadline, the plan says why (drake_afc.correction.choose_correction_null_motion)
    deadline: float = WORKING_CORRECTION_DEADLINE

    def validate(self, path: str = "controller.correction") -> None:
        require_choice(self.null_motion, CORRECTION_NULL_MOTIONS, f"{path}.null_motion")
        require_range(self.hold_slowdown, f"{path}.hold_slowdown", 1.0)
        require_range(self.deadline, f"{path}.deadline", 0.0, open_low=True)


@dataclass
class SpeedGovernor:
    """The reference speed governor: a fraction of the velocity limits (1) over a manipulability band (1)."""

    # Reference speed governor near singularities, where Jbar amplifies the pose correction: while the joint
    # reference velocity Jbar xdot_r + Z^T v_r exceeds this fraction of the nominal plant's velocity limits,
    # nu_r and nudot_r are scaled down (direction kept), fully below the manipulability band's lower end, not
    # at all above its upper end (C1 blend between). In [0, 1]; 0: off (the paper's law). The band lies below
    # the paper run's smallest manipulability (8.9e-3), so that run is untouched.
    fraction: float = WORKING_SPEED_FRACTION
    band: list[float] = field(default_factory=lambda: list(WORKING_SPEED_BAND))

    def validate(self, path: str = "controller.speed_governor") -> None:
        require_range(self.fraction, f"{path}.fraction", 0.0, 1.0)  # (0: off)
        band = self.band
        require(isinstance(band, (list, tuple)) and len(band) == 2
                and all(is_real(v) or v == math.inf for v in band)
                and 0.0 <= band[0] and (band[0] < band[1] or band[0] == band[1] == math.inf),
                f"{path}.band",
                f"must be [w_full, w_off] with 0 <= w_full < w_off (manipulability; [.inf, .inf]: at every "
                f"manipulability), got {band}")


@dataclass
class WrenchFeedforward:
    """The -F_ext feed-forward of (paper 16) from the measured wrench, through a low-pass filter (tau in s)."""

    compensate: bool = True  # the -F_ext feed-forward of (paper 16) (measured wrench)
    # tau (s, >= 0; 0: the raw samples, the paper's): the feed-forward reads the sensor's wrench through a
    # first-order low-pass filter at the sensor's sample period (drake_afc.systems.wrench_filter). Unfiltered, each
    # noisy sample is a torque step whose wrist transient the integrator resolves with extra steps (2.8x the steps
    # at sigma = 0.05 N; benchmarks/bench_noise_steps.py); the contact force itself changes slowly next to 50 ms.
    filter_time_constant: float = WORKING_WRENCH_FILTER_TIME_CONSTANT

    def validate(self, path: str = "controller.contact_wrench") -> None:
        require_bool(self.compensate, f"{path}.compensate")
        require_range(self.filter_time_constant, f"{path}.filter_time_constant", 0.0)


@dataclass
class TaskNullLawConfig:
    """The fields of the Theorem-1 law that the adaptive controller and its oracle share (drake_afc.math.control_law):
    sliding slope, damping, null reference, correction self-motion, reference speed governor, wrench feed-forward."""

    # --- sliding vector and damping (docs/method.md (References and sliding vector, Control law, Deviations)) ---------
    sliding_slope: list[float] = field(default_factory=lambda: list(WORKING_SLIDING_SLOPE))  # Lambda (1/s), 6 > 0
    damping: Damping = field(default_factory=Damping)
    # --- null task, the correction's self-motion, reference speed governor, wrench feed-forward -----------------------
    null_task: NullTask = field(default_factory=NullTask)
    correction: CorrectionMotion = field(default_factory=CorrectionMotion)
    speed_governor: SpeedGovernor = field(default_factory=SpeedGovernor)
    contact_wrench: WrenchFeedforward = field(default_factory=WrenchFeedforward)

    # Fields an older scenario file may still set: accepted only at the one value they ran at (name -> (value,
    # what does it now), with a warning; any other value is an error (drake_afc.scenario). Not fields.
    RETIRED_FIELDS = {
        "null_joint2_activation": ([0.0, 0.0], "N2 holds joint 2 from t = 0 (a speed-weighted correction blends it "
                                               "in over a window of its own)"),
        "null_joint2_reference": ("initial", "N2 holds joint 2 at q_2(0)"),
    }
    # Fields that moved into a group: old name -> its dotted path now. A scenario file or override that still sets
    # the old name is read there, with a warning naming the new place (drake_afc.scenario). Not fields.
    MOVED_FIELDS = {
        "task_damping": "damping.task",
        "null_damping": "damping.null_space",
        "damping_rate_limit": "damping.rate_limit",
        "damping_rate_floor": "damping.rate_floor",
        "null_reference": "null_task.reference",
        "null_posture_gain": "null_task.posture_gain",
        "null_joint2_gain": "null_task.joint2_gain",
        "null_joint2_min_abs_z": "null_task.joint2_min_abs_z",
        "joint_limit_gain": "null_task.joint_limit_gain",
        "null_rate_scheme": "null_task.rate_scheme",
        "null_rate_step": "null_task.rate_step",
        "correction_null_motion": "correction.null_motion",
        "correction_hold_slowdown": "correction.hold_slowdown",
        "correction_deadline": "correction.deadline",
        "reference_speed_fraction": "speed_governor.fraction",
        "reference_speed_band": "speed_governor.band",
        "compensate_contact_wrench": "contact_wrench.compensate",
        "contact_wrench_filter_time_constant": "contact_wrench.filter_time_constant",
    }

    @property
    def held_joint(self) -> typing.Optional[int]:
        """The joint (0-based) the null task holds still: N2 holds the paper's joint 2; None for the other null
        references. What the force loop's approach speed bound keeps still too (with null_task.joint2_min_abs_z)."""
        return JOINT2 if self.null_task.reference == "N2" else None

    def validate(self, path: str = "controller") -> None:
        require_vector_range(self.sliding_slope, 6, f"{path}.sliding_slope", 0.0, open_low=True)
        self.damping.validate(f"{path}.damping")
        self.null_task.validate(f"{path}.null_task")
        self.correction.validate(f"{path}.correction")
        self.speed_governor.validate(f"{path}.speed_governor")
        self.contact_wrench.validate(f"{path}.contact_wrench")


@dataclass
class Premise:
    """The fuzzy premises and rules (docs/method.md (Control law)) and the tube's IK pre-pass (K_ik in 1/s, step s)."""

    kind: str = "trajectory_tube"  # "trajectory_tube" (A: q and [q; qdot]) or "time" (C: u = t)
    num_rules: int = 9  # R, an integer in [2, MAX_RULES] (the time basis spaces its centres T/(R-1) apart)
    # Factor on every width of docs/method.md (Control law) (1 = the note's rule). With p inputs, neighbouring tube
    # centres one width apart per input are sqrt(p) widths apart in the rule's metric, so the rules hardly overlap
    # and each one must relearn gravity as the arm reaches it; 3 (working set) makes neighbouring rules share what
    # they learn.
    width_scale: float = 3.0  # > 0 (the time basis spans the scenario's simulation_duration)
    # K_ik (1/s, > 0) of the closed-loop IK pre-pass that places the tube's centres. None: the sliding slope Lambda
    # (per task row), so that the pre-pass is the ideal closed-loop motion (s = 0 from t = 0).
    ik_gain: typing.Optional[float] = None
    ik_step: float = 1e-3  # s, in [MIN_IK_STEP, 0.1]: explicit-Euler step of that pre-pass

    def validate(self, path: str = "controller.premise") -> None:
        require_choice(self.kind, PREMISES, f"{path}.kind")
        # Upper bound: 105 R + 7 continuous states and a pre-pass per rule; 400 rules (42 007 states) is far past
        # any measured use (R <= 81 in benchmarks) and keeps a typo from allocating millions of states.
        require(isinstance(self.num_rules, int) and not isinstance(self.num_rules, bool)
                and 2 <= self.num_rules <= MAX_RULES,
                f"{path}.num_rules", f"must be an integer in [2, {MAX_RULES}], got {self.num_rules!r}")
        require_range(self.width_scale, f"{path}.width_scale", 0.0, open_low=True)
        if self.ik_gain is not None:
            require_range(self.ik_gain, f"{path}.ik_gain", 0.0, open_low=True)
        require_range(self.ik_step, f"{path}.ik_step", MIN_IK_STEP, 0.1, unit="s")  # the pre-pass's cost


@dataclass
class InitialWeights:
    """The initial consequents Theta(0) (docs/method.md (Control law)), in the estimates' units per row scale."""

    # "zero", "scaled_uniform" (U[0,1] * row scale), "literal_uniform" (U[0,1]), or "nominal_prior": rule l's
    # consequents = the nominal model (A_t, B_tx, B_tv, G_x, G_v) at the rule's centre (q_l, qdot_l) of the
    # planned joint motion (R model evaluations of prior knowledge before the run), so that gravity and
    # inertia are compensated from t = 0 and adaptation learns only the model error.
    kind: str = "zero"
    seed: int = 0  # an integer >= 0
    row_scale: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3, 1e-3])  # 7 >= 0

    def validate(self, path: str = "controller.initial_weights") -> None:
        require_choice(self.kind, WEIGHT_INITS, f"{path}.kind")
        require(isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0, f"{path}.seed",
                f"must be a non-negative integer, got {self.seed!r}")
        require_vector_range(self.row_scale, 7, f"{path}.row_scale", 0.0)


@dataclass
class Adaptation:
    """The weight laws (paper 20): gains gamma_A in [A]/([s][b] s) per unit row scale, sigma in 1/s."""

    enabled: bool = True  # false: Theta and delta_hat are held at their initial values
    # Row scaling: gamma_ijl = gain_A * row_scale[i]. Working set: the G-laws act like an integral term on s (a PI on
    # s); with gain_G = 640 and these rows a model-free start learns gravity (G_x,z = 183 N at q(0)) within the
    # correction's first speed ramp (0.2 s).
    gain_A_t: float = 1.0  # every gain_*: >= 0 (0 = that estimator does not adapt)
    gain_B_tx: float = 1.0
    gain_B_tv: float = 1.0
    gain_G_x: float = 640.0
    gain_G_v: float = 640.0
    row_scale: list[float] = field(default_factory=lambda: [600.0, 600.0, 1200.0, 100.0, 30.0, 50.0, 20.0])  # 7 > 0
    sigma_modification: float = 0.0  # sigma (>= 0) of "-sigma W_hat" in the weight laws; 0 = off
    # The continuous state holds [Theta; delta_hat] / state_scale (> 0). Drake's error control is absolute with unit
    # weights (pydrake does not bind the weights), so this allows state_scale x accuracy on the weights
    # (magnitudes ~1-200): with 1, they alone held RK3 at ~0.6 ms steps on paper_fig3. A sampled controller's
    # discrete weights are not scaled.
    state_scale: float = 10.0

    def validate(self, path: str = "controller.adaptation") -> None:
        require_bool(self.enabled, f"{path}.enabled")
        for name in ("gain_A_t", "gain_B_tx", "gain_B_tv", "gain_G_x", "gain_G_v"):
            require_range(getattr(self, name), f"{path}.{name}", 0.0)
        require_vector_range(self.row_scale, 7, f"{path}.row_scale", 0.0, open_low=True)
        require_range(self.sigma_modification, f"{path}.sigma_modification", 0.0)
        require_range(self.state_scale, f"{path}.state_scale", 0.0, open_low=True)


@dataclass
class RobustTerm:
    """The robust terms (paper 18)-(paper 19) with boundary layer and dead zone (s's units; leakage in 1/s)."""

    gain_rate: float = 0.02  # gamma (>= 0) of (paper 19); row i uses gamma * adaptation.row_scale[i]
    initial_gain: float = 0.0  # delta_hat_i(0) >= 0 (units of F_i)
    boundary_layer: float = 0.05  # phi (> 0): tanh(s/phi) or sat(s/phi) replaces sgn(s)
    shape: str = "tanh"  # "tanh", "sat" or "sign" (the paper's discontinuous law)
    dead_zone: float = 0.02  # >= 0: delta_hat_i grows only while |s_i| > dead_zone
    leakage: float = 0.0  # >= 0: sigma-modification of the robust gains: - leakage * delta_hat (1/s)

    def validate(self, path: str = "controller.robust") -> None:
        require_range(self.gain_rate, f"{path}.gain_rate", 0.0)
        require_range(self.initial_gain, f"{path}.initial_gain", 0.0)
        require_range(self.boundary_layer, f"{path}.boundary_layer", 0.0, open_low=True)
        require_choice(self.shape, ROBUST_SHAPES, f"{path}.shape")
        require_range(self.dead_zone, f"{path}.dead_zone", 0.0)
        require_range(self.leakage, f"{path}.leakage", 0.0)


@dataclass
class AdaptiveFuzzy(TaskNullLawConfig):
    """Regressor-free adaptive fuzzy task/null-space controller (docs/method.md (Control law), Theorem 1).

    The defaults are the project's working gain set; see :func:`paper_literal_adaptive_fuzzy` for the
    paper's literal one.
    """

    premise: Premise = field(default_factory=Premise)
    initial_weights: InitialWeights = field(default_factory=InitialWeights)
    adaptation: Adaptation = field(default_factory=Adaptation)
    robust: RobustTerm = field(default_factory=RobustTerm)

    RETIRED_FIELDS = {  # (as TaskNullLawConfig's)
        **TaskNullLawConfig.RETIRED_FIELDS,
        "adaptation_ramp": ([0.0, 0.0], "the weights adapt at full gain from t = 0"),
        "premise_min_width_position": (0.05, "the trajectory tube's widths are at least 0.05 rad"),
        "premise_min_width_velocity": (0.1, "the trajectory tube's widths are at least 0.1 rad/s"),
        "time_basis_horizon": (None, "the time basis spans simulation_duration"),
    }
    MOVED_FIELDS = {  # (as TaskNullLawConfig's; "premise" was the kind's string, a mapping now)
        **TaskNullLawConfig.MOVED_FIELDS,
        "premise": "premise.kind",
        "num_rules": "premise.num_rules",
        "premise_width_scale": "premise.width_scale",
        "ik_gain": "premise.ik_gain",
        "ik_step": "premise.ik_step",
        "weight_init": "initial_weights.kind",
        "weight_init_seed": "initial_weights.seed",
        "weight_init_row_scale": "initial_weights.row_scale",
        "adapt": "adaptation.enabled",
        "gain_A_t": "adaptation.gain_A_t",
        "gain_B_tx": "adaptation.gain_B_tx",
        "gain_B_tv": "adaptation.gain_B_tv",
        "gain_G_x": "adaptation.gain_G_x",
        "gain_G_v": "adaptation.gain_G_v",
        "adaptation_row_scale": "adaptation.row_scale",
        "sigma_modification": "adaptation.sigma_modification",
        "weight_state_scale": "adaptation.state_scale",
        "robust_gain_rate": "robust.gain_rate",
        "robust_initial_gain": "robust.initial_gain",
        "boundary_layer": "robust.boundary_layer",
        "robust_shape": "robust.shape",
        "dead_zone": "robust.dead_zone",
        "robust_leakage": "robust.leakage",
    }

    def validate(self, path: str = "controller") -> None:
        super().validate(path)
        self.premise.validate(f"{path}.premise")
        self.initial_weights.validate(f"{path}.initial_weights")
        self.adaptation.validate(f"{path}.adaptation")
        self.robust.validate(f"{path}.robust")


@dataclass
class Oracle(TaskNullLawConfig):
    """The same control law with the exact nominal model (A_t, B_t, G of docs/method.md (Robot model and decomposition))
    in place of the fuzzy estimates: no adaptation, no robust term. A baseline and a test instrument. Its fields are the
    shared law's (:class:`TaskNullLawConfig`, the same defaults and ranges as AdaptiveFuzzy's)."""


def paper_literal_adaptive_fuzzy(**overrides) -> AdaptiveFuzzy:
    """The paper's literal gain set (docs/method.md (Deviations)): Lambda = diag(25,25,45,30,140,40),
    k_d = diag(80,80,80,1e-5,1e-4,1e-4), k_n = 25, consequents U[0,1], N1. The stripped update-law gains are
    the docs/method.md (Deviations) prototype values (gamma_A = 5 for A_t, B_tx, B_tv, 1000 for G_x, G_v,
    gamma = 5, phi = 0.01, rho = 1 (translation), 1.7e-3 (rotation), 1/3 (null row, mass-normalised Z)), the
    note's premise widths (scale 1). ``overrides`` set further fields by dotted path
    (``**{"initial_weights.seed": 3}``)."""
    config = AdaptiveFuzzy(
        sliding_slope=list(PAPER_SLIDING_SLOPE),
        damping=Damping(task=list(PAPER_TASK_DAMPING), null_space=PAPER_NULL_DAMPING, rate_limit=0.0, rate_floor=0.0),
        premise=Premise(width_scale=1.0, ik_gain=20.0),
        initial_weights=InitialWeights(kind="literal_uniform"),
        adaptation=Adaptation(gain_A_t=5.0, gain_B_tx=5.0, gain_B_tv=5.0, gain_G_x=1000.0, gain_G_v=1000.0,
                              row_scale=[1.0, 1.0, 1.0, 1.7e-3, 1.7e-3, 1.7e-3, 1.0 / 3.0]),
        robust=RobustTerm(gain_rate=5.0, boundary_layer=0.01, dead_zone=0.01),
        # the paper's structure without the working set's additions: N1 posture hold, adaptation from t = 0
        null_task=NullTask(reference="N1", joint2_gain=0.0), correction=CorrectionMotion(null_motion="none"),
        speed_governor=SpeedGovernor(fraction=0.0), contact_wrench=WrenchFeedforward(filter_time_constant=0.0))
    return with_fields(config, overrides)


def with_fields(config: TaskNullLawConfig, fields: dict) -> TaskNullLawConfig:
    """A copy of ``config`` with ``fields`` set, each by its dotted path (``{"damping.rate_limit": 0.0}``); a path
    that names no field is a ValueError."""
    config = copy.deepcopy(config)
    for key, value in fields.items():
        *groups, name = key.split(".")
        target = config
        for part in groups:
            target = getattr(target, part, None)
        if not dataclasses.is_dataclass(target) or name not in {f.name for f in dataclasses.fields(target)}:
            raise ValueError(f"controller.{key} is not a field of {type(config).__name__}")
        setattr(target, name, value)
    return config
