"""Force outer loop: configuration and pure math (docs/method.md, "Stiffness estimation and trajectory adaptation").

The force loop turns a desired contact force ``F_d`` into a modified desired trajectory along
the contact normal, in three pieces:

1. a discrete gradient-descent estimate of the environment stiffness (paper 34)-(paper 37), checked
   against the Theorem-2 bound (paper 38) -- wrapped by :class:`drake_afc.systems.stiffness_estimator.StiffnessEstimator`;
2. the ideal normal position ``x_hat* = x_e + F_d / K_hat_e`` (paper 33), smoothed by a critically
   damped second-order filter into the commanded reference ``x_c``;
3. a target impedance on the deviation ``E = x_d - x_c`` driven by the force error (paper 39), and
   the replacement of the normal component of the nominal plan by ``x_d = x_c + E`` (paper 40) --
   both wrapped by :class:`drake_afc.systems.trajectory_adapter.TrajectoryAdapter`.

Conventions: everything is in the world frame W and refers to the tool point
E. ``n`` is the unit surface normal pointing INTO the environment (the direction in which the
robot pushes), ``p_e`` a point of the plane on which E lies at first touch, ``x := n^T p``,
``x_e := n^T p_e`` and the penetration is ``Delta = n^T (p - p_e)`` (m, positive inside).
The measured force magnitude ``f >= 0`` (N) is :func:`drake_afc.math.task_state.normal_force`.

Everything here is a plain function of numpy arrays / floats, with no Drake dependency, so that
it can be unit-tested alone.
"""

# NOTE: no ``from __future__ import annotations`` here: pydrake's yaml_load_typed reads the
# dataclass field types from ``dataclasses.fields`` and does not resolve string annotations.
import math
import typing
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from drake_afc.math.adaptive_law import damped_inverse
from drake_afc.math.task_state import DESIRED_TASK_STATE_SIZE, DesiredTaskState
from drake_afc.validation import (
    is_real,
    require,
    require_bool,
    require_choice,
    require_non_negative,
    require_positive,
    require_range,
    shown,
)

BOUND_POLICIES = ("warn", "strict")


@dataclass
class ForceLoopConfig:
    """Parameters of the force outer loop (docs/method.md, "Stiffness estimation and trajectory adaptation").

    Plain, defaulted fields so that ``pydrake.common.yaml.yaml_load_typed`` can load it.
    Call :meth:`validate` after loading.
    """

    enabled: bool = True
    """If False the estimator never updates and the adapter never activates (pass-through)."""
    estimate_stiffness: bool = True
    """If False the estimate stays at ``initial_stiffness``: a fixed stiffness guess (a baseline)."""
    desired_force: float = 5.0
    """F_d, desired normal contact force (N), >= 0 (the contact is unilateral: the robot can only press)."""
    eta: float = 360.0
    """eta, update parameter of the stiffness estimate (m^-2), > 0; Theorem 2 needs eta < 2/Delta^2."""
    normalized_step: typing.Optional[float] = None
    """If set (0 < value < 2), a normalised update replaces the fixed eta: eta(k) = normalized_step / Delta(k)^2,
    so eta(k) Delta(k)^2 = normalized_step satisfies Theorem 2 at every update whatever K_e is (normalised
    gradient descent, not in the paper). Updates with Delta below ``min_penetration`` are skipped."""
    min_penetration: float = 1e-4
    """Smallest penetration (m, > 0) at which the normalised update runs (it divides by Delta^2)."""
    contact_loss_rollback: float = 0.05
    """On a loss of contact (f drops to <= f_on after an in-contact update), K_hat_e is restored to its value
    this long (s, >= 0, rounded up to whole T_u) before the loss: the last updates saw the force collapse while
    the penetration (measured from the fixed p_e) did not, i.e. a surface moving away, not a softer one."""
    recontact_delay: float = 0.1
    """After a loss of contact, updates resume only once f > f_on has held this long (s, >= 0): while the
    surface is coming back the penetration from the fixed p_e overstates the real one. Not applied at the
    first contact, so a run without a contact loss is unchanged."""
    update_period: float = 0.01
    """T_u, period of the stiffness update (s), > 0."""
    initial_stiffness: float = 500.0
    """K_hat_e(0), initial stiffness estimate (N/m), in [stiffness_min, stiffness_max]."""
    contact_threshold: float = 0.05
    """f_on, contact-detection threshold on the normal force (N), >= 0."""
    stiffness_min: float = 10.0
    """Lower clamp of K_hat_e (N/m), > 0 and < stiffness_max."""
    stiffness_max: float = 1e6
    """Upper clamp of K_hat_e (N/m), finite. Why this high: on a surface stiffer than the clamp the estimate stops
    there and x_hat* = x_e + F_d / K_hat lies too deep, so the loop presses with K_e / stiffness_max times F_d (with
    10^4 N/m, 18.8 N instead of 10 N on K_e = 2 10^4 N/m); a large estimate is harmless (x_hat* tends to the
    surface). The estimator counts the updates that the clamps cut (``estimator_status``) and warns at the first."""
    bound_policy: str = "warn"
    """What to do when eta >= 2/Delta^2 at an update: "warn" (count, log once) or "strict" (raise)."""
    target_inertia: float = 1.0
    """M_m, target-impedance inertia (kg), > 0."""
    target_damping: float = 775.0
    """B_m, target-impedance damping (N s/m), >= 0."""
    target_stiffness: float = 1.5e5
    """K_m, target-impedance stiffness (N/m), > 0."""
    filter_frequency: float = 30.0
    """omega_f, natural frequency of the critically damped reference filter (rad/s), > 0."""
    approach_speed_fraction: typing.Optional[float] = 0.7
    """The share, in (0, 1], of each joint's velocity limit that the filter's motion along n may ask: its speed is
    bounded by :func:`approach_speed_bound_at` at the current configuration, with the null task's held joint kept
    still (:func:`joint_rates_along_normal`) or, where that costs the approach its speed, moving at most
    ``approach_held_joint_speed``. Why: on a soft surface x_hat* lies centimetres inside it and the linear
    filter reaches 0.7 m/s there (K_e = 205 N/m, F_d = 14.8 N: 72 mm); that speed took the joints to their limits
    and joint 2 to 0.4 rad/s. 0.7 lets the approach use most of what the reference speed governor allows (0.8 of
    the limits), the rest left for the tangential tracking and the hold. ``None``: no bound (the paper's linear
    filter)."""
    approach_held_joint_speed: typing.Optional[float] = 0.2
    """rad/s (> 0): how fast the approach may move the joint the null task holds still (N2: joint 2) where holding it
    costs the approach its speed. The bound is the larger of two ways to resolve the motion along n, each within
    ``approach_speed_fraction`` of the limits (:func:`approach_speed_bound_at`): with the self-motion that holds the
    joint, whose damped division (|Z_j| below N2's threshold) leaves it this fast at most; or without that
    self-motion, the joint then this fast at most. Why: where Z_j nears 0 the hold takes ever more self-motion per
    unit of pressing and the bound collapses (a press stalled at 45 % of F_d), and where Z_j is 0 no self-motion
    holds the joint, so the dive's own speed sets the joint's, and a dive tracked a few per cent ahead of its
    reference moves it that much faster than the plan. 0.2 rad/s, ten times the hold's tolerance of 0.02 rad/s: a dive
    tracked within 10 % of its speed keeps the joint within that tolerance of the planned motion. ``None``: the hold
    alone bounds the speed (no cap on the joint's motion)."""
    measured_depth_margin: typing.Optional[float] = 0.05
    """m (>= 0): the filter's target never lies deeper than (1 + m) F_d Delta / f, the depth at which the
    measured secant stiffness f / Delta of the contact reaches F_d (:func:`secant_depth_bound`; while in contact:
    f > f_on and Delta > 0). x_hat* = x_e + F_d / K_hat lies too deep while K_hat is below K_e, and a stiff
    surface is pressed past F_d before the estimate has converged (K_e = 6771 N/m from K_hat(0) = 500 N/m: 57 %
    over F_d); the measured secant gives the depth from the first samples of the contact. The margin keeps the
    bound inactive while K_hat is within it of the secant (a converged estimate, or one converging from above, as
    on paper_fig3), so the estimate alone (paper 33) sets the target there. ``None``: x_hat* alone (the paper)."""
    approach_ramp_time: float = 0.1
    """T_r (s, >= 0): after the activation the speed bound rises linearly from the filter's speed at the activation
    to its full value over T_r, so the reference acceleration along n is continuous at the switch-on (a step in it
    is what the null space cannot follow: joint 2 jumped to 0.02-0.03 rad/s within 30 ms)."""

    def validate(self, prefix: str = "force_loop") -> None:
        """Raises ScenarioError naming the offending field as ``<prefix>.<field>``."""

        def name(field: str) -> str:
            return f"{prefix}.{field}" if prefix else field

        for field in ("eta", "update_period", "initial_stiffness", "stiffness_min",
                      "stiffness_max", "target_inertia", "target_stiffness", "filter_frequency", "min_penetration"):
            require_positive(getattr(self, field), name(field))
        for field in ("target_damping", "contact_threshold", "desired_force"):
            require_non_negative(getattr(self, field), name(field))
        require(self.stiffness_min < self.stiffness_max, name("stiffness_min"),
                f"must be < {name('stiffness_max')}, got {self.stiffness_min} >= {self.stiffness_max}")
        require(self.stiffness_min <= self.initial_stiffness <= self.stiffness_max, name("initial_stiffness"),
                f"must lie in [{name('stiffness_min')}, {name('stiffness_max')}] = "
                f"[{self.stiffness_min}, {self.stiffness_max}], got {self.initial_stiffness}")
        if self.normalized_step is not None:  # (null: the paper's eta)
            step = self.normalized_step
            require(is_real(step) and 0.0 < step < 2.0, name("normalized_step"),
                    f"must lie in (0, 2) (Theorem 2), got {shown(step)}")
        if self.measured_depth_margin is not None:  # (null: x_hat* alone)
            require_non_negative(self.measured_depth_margin, name("measured_depth_margin"))
        if self.approach_speed_fraction is not None:  # (null: no speed bound)
            require_range(self.approach_speed_fraction, name("approach_speed_fraction"), 0.0, 1.0, open_low=True)
        if self.approach_held_joint_speed is not None:  # (null: the hold alone)
            require_positive(self.approach_held_joint_speed, name("approach_held_joint_speed"), "rad/s")
        for field in ("contact_loss_rollback", "recontact_delay", "approach_ramp_time"):
            require_non_negative(getattr(self, field), name(field), "s")
        require_choice(self.bound_policy, BOUND_POLICIES, name("bound_policy"))
        for field in ("enabled", "estimate_stiffness"):
            require_bool(getattr(self, field), name(field))


# ---------------------------------------------------------------------------------------------
# Geometry helpers.


def validate_surface(surface_normal, surface_point) -> tuple[np.ndarray, np.ndarray]:
    """Checks and returns ``(n, p_e)`` as float arrays of shape (3,).

    ``n`` must be a finite unit vector (|n| = 1 within 1e-6; it is not silently normalised,
    since a wrong length would scale every penetration); ``p_e`` must be finite.
    """
    n = np.asarray(surface_normal, dtype=float).reshape(-1)
    p_e = np.asarray(surface_point, dtype=float).reshape(-1)
    if n.shape != (3,) or not np.all(np.isfinite(n)):
        raise ValueError(f"surface_normal must be a finite 3-vector, got {surface_normal!r}")
    if abs(np.linalg.norm(n) - 1.0) > 1e-6:
        raise ValueError(
            f"surface_normal must be a unit vector (pointing into the environment), "
            f"got {surface_normal!r} with norm {np.linalg.norm(n)}")
    if p_e.shape != (3,) or not np.all(np.isfinite(p_e)):
        raise ValueError(f"surface_point must be a finite 3-vector, got {surface_point!r}")
    return n, p_e


def penetration(p, surface_point, normal) -> float:
    """Delta = n^T (p - p_e) (m); positive when E is inside the environment."""
    return float(np.dot(normal, np.asarray(p, dtype=float) - np.asarray(surface_point, dtype=float)))


# ---------------------------------------------------------------------------------------------
# Stiffness estimation (paper 34)-(paper 38).


def update_parameter(config: "ForceLoopConfig", delta: float) -> float:
    """eta (m^-2) of an update at penetration ``delta``: the fixed ``eta``, or the normalised
    ``normalized_step / delta^2``."""
    if config.normalized_step is None:
        return config.eta
    return config.normalized_step / (delta * delta)


def rollback_length(config: "ForceLoopConfig") -> int:
    """Number of past estimates kept for the contact-loss rollback: ceil(contact_loss_rollback / T_u)."""
    return int(math.ceil(config.contact_loss_rollback / config.update_period - 1e-9))


class ContactSupervision(typing.NamedTuple):
    """Result of :func:`supervise_contact` at one update."""

    in_contact: bool  # f > f_on now
    lost: bool  # contact was lost and updates have not resumed yet
    contact_since: float  # s, start of the current in-contact stretch (inf out of contact)
    update: bool  # whether the gradient step may run
    rollback: bool  # whether K_hat_e is restored to its value before the loss (true at the loss only)


def supervise_contact(f: float, t: float, f_on: float, was_in_contact: bool, lost: bool,
                      contact_since: float, recontact_delay: float) -> ContactSupervision:
    """Contact state machine of the estimator at an update at time t (s) with the measured force f (N).

    A loss (in contact at the previous update, f <= f_on now) asks for a rollback and marks the contact
    lost; after a loss the update resumes once f > f_on has held for ``recontact_delay`` (s). The first
    contact of a run updates at once, as in the paper.
    """
    in_contact = bool(f > f_on)
    if not in_contact:
        return ContactSupervision(False, lost or was_in_contact, math.inf, False, was_in_contact)
    since = contact_since if was_in_contact else t
    settled = t - since >= recontact_delay - 1e-9
    update = not lost or settled
    return ContactSupervision(True, lost and not update, since, update, False)


def stiffness_update(K_hat: float, f: float, delta: float, eta: float) -> float:
    """One gradient-descent step (paper 37): K_hat + eta (f - K_hat Delta) Delta (N/m).

    K_hat (N/m), f (N), delta (m), eta (m^-2). For a static spring f = K_e Delta the error
    K_e - K_hat is multiplied by exactly (1 - eta Delta^2). No clamping here.
    """
    return K_hat + eta * (f - K_hat * delta) * delta


def stability_bound(delta: float) -> float:
    """Theorem-2 bound 2/Delta^2 (m^-2) on eta at one update; inf for Delta = 0."""
    d2 = float(delta) * float(delta)
    return math.inf if d2 == 0.0 else 2.0 / d2


def clamp_stiffness(K_hat: float, stiffness_min: float, stiffness_max: float) -> float:
    """K_hat clamped to [stiffness_min, stiffness_max] (N/m)."""
    return float(min(max(K_hat, stiffness_min), stiffness_max))


def ideal_normal_position(x_e: float, F_d: float, K_hat: float) -> float:
    """x_hat* = x_e + F_d / K_hat (paper 33), in m along n."""
    return x_e + F_d / K_hat


def secant_depth_bound(f: float, delta: float, F_d: float, margin: float, f_on: float) -> float:
    """The deepest target depth (m, along n from the surface plane) that the measured contact supports: (1 +
    ``margin``) F_d Delta / f, where the secant stiffness f / Delta (N/m) of the force f (N) at the penetration
    ``delta`` (m) reaches F_d (N). For a linear spring f = K_e Delta it is (1 + margin) F_d / K_e whatever K_hat
    is. inf where the measurement says nothing: out of contact (f <= ``f_on``, N) or the tool not below the plane
    (Delta <= 0: the force is noise or bias, as for the estimator)."""
    if not (f > f_on and delta > 0.0):
        return math.inf
    return (1.0 + margin) * F_d * delta / f


# ---------------------------------------------------------------------------------------------
# Reference filter and target impedance (paper 39).


def reference_filter_derivatives(x_c: float, xdot_c: float, x_star: float, omega_f: float,
                                 speed_bound: float = math.inf) -> tuple[float, float]:
    """Time derivative of the critically damped filter state (x_c, xdot_c), in (m/s, m/s^2).

    Written as a velocity loop: xddot_c = 2 omega_f (v_c - xdot_c) with the speed command
    v_c = omega_f / 2 (x_star - x_c) clipped to +-``speed_bound`` (m/s). Where the clip is not active this is
    the linear filter xddot_c = omega_f^2 (x_star - x_c) - 2 omega_f xdot_c (computed as such, so an unbounded
    filter gives the same bits); with it, x_c approaches x_star at most at ``speed_bound`` once the loop has
    caught up, without overshoot.
    """
    if 0.5 * omega_f * abs(x_star - x_c) <= speed_bound:
        return xdot_c, omega_f * omega_f * (x_star - x_c) - 2.0 * omega_f * xdot_c
    command = math.copysign(speed_bound, x_star - x_c)
    return xdot_c, 2.0 * omega_f * (command - xdot_c)


def joint_rates_along_normal(J_bar: np.ndarray, Z: np.ndarray, n: np.ndarray, held_joint: int | None = None,
                             min_abs_z: float = 0.1) -> np.ndarray:
    """Joint velocity (rad/s) per unit speed (m/s) of the tool point along n, as the task/null-space controllers
    resolve it: Jbar [n; 0] (Jbar 7x6, rows [v; w]), plus with ``held_joint`` the null motion Z^T c that keeps
    that joint still, c = -(Jbar n)_j / Z_j (N2's rule, :func:`drake_afc.math.adaptive_law.null_reference_n2`,
    with its damped division :func:`drake_afc.math.adaptive_law.damped_inverse`)."""
    rates = J_bar[:, :3] @ n
    if held_joint is None:
        return rates
    inverse, _ = damped_inverse(float(Z[held_joint]), min_abs_z)
    return rates - Z * (rates[held_joint] * inverse)


def approach_speed_bound(joint_rates: np.ndarray, velocity_limits: np.ndarray, fraction: float) -> float:
    """The largest speed (m/s) along n at which no joint exceeds ``fraction`` of its velocity limit (rad/s), for
    the joint velocity per unit speed ``joint_rates``: fraction min_i L_i / |r_i| (inf if no joint moves)."""
    # plain floats: the same divisions as numpy's, at a fifth of the cost on seven joints
    ratios = [limit / abs(rate) for limit, rate in zip(np.asarray(velocity_limits, dtype=float).tolist(),
                                                        np.asarray(joint_rates, dtype=float).tolist())
              if abs(rate) > 0.0]
    return float(fraction * min(ratios)) if ratios else math.inf


# The approach gives up the hold only where holding would cost it more than a tenth of the speed that moving the
# held joint (at most approach_held_joint_speed) allows: where both resolutions allow about the same speed (on
# paper_fig3 they differ by 1-5 %, either way) the hold stays, and the bound does not switch between them.
HOLD_RELEASE = 0.9


def approach_speed_bound_at(J_bar: np.ndarray, Z: np.ndarray, n: np.ndarray, velocity_limits: np.ndarray,
                            fraction: float, held_joint: int | None = None, min_abs_z: float = 0.1,
                            held_joint_speed: float | None = None) -> float:
    """The force loop's approach speed bound (m/s) at a configuration (Jbar 7x6, rows [v; w], and Z of the nominal
    model; n the unit normal): the largest speed along n at which no joint exceeds ``fraction`` of its velocity limit
    (rad/s). With a ``held_joint`` (the joint the null task holds still) the larger of two resolutions of the motion
    (ForceLoopConfig.approach_held_joint_speed says why): Jbar n with the self-motion that holds the joint
    (:func:`joint_rates_along_normal`), the joint's motion its damped division leaves at most ``held_joint_speed``
    (rad/s); and Jbar n alone, the held joint then moving at most ``held_joint_speed``, at :data:`HOLD_RELEASE` of
    its bound. ``held_joint_speed`` None: the first alone, uncapped."""
    free = J_bar[:, :3] @ n
    if held_joint is None:
        return approach_speed_bound(free, velocity_limits, fraction)
    held = joint_rates_along_normal(J_bar, Z, n, held_joint, min_abs_z)
    if held_joint_speed is None:
        return approach_speed_bound(held, velocity_limits, fraction)

    def capped(rates: np.ndarray) -> float:
        rate = abs(float(rates[held_joint]))
        bound = approach_speed_bound(rates, velocity_limits, fraction)
        return min(bound, held_joint_speed / rate) if rate > 0.0 else bound

    return max(capped(held), HOLD_RELEASE * capped(free))


def ramped_speed_bound(full_bound: float, initial_speed: float, elapsed: float, ramp_time: float) -> float:
    """The speed bound (m/s) ``elapsed`` s after the activation: linear from ``initial_speed`` (the filter's speed
    at the activation) to ``full_bound`` over ``ramp_time`` s, then ``full_bound``."""
    if elapsed >= ramp_time or not math.isfinite(full_bound):
        return full_bound
    fraction = max(elapsed, 0.0) / ramp_time
    return initial_speed + (full_bound - initial_speed) * fraction


def impedance_force(f: typing.Optional[float], F_d: float) -> float:
    """The force (N) that drives the target impedance (paper 39): the measurement f, or F_d when there is none.

    Why F_d: without a measurement there is no force error, so E relaxes to 0 and x_d to the
    estimate-based position x_c -> x_hat* = x_e + F_d / K_hat_e, the open-loop target that gives F_d on the
    estimated surface (never a NaN reference, and no wind-up of E during a dropout).
    """
    return F_d if f is None else float(f)


def target_impedance_derivatives(E: float, Edot: float, F_d: float, f: float, M_m: float,
                                 B_m: float, K_m: float) -> tuple[float, float]:
    """Time derivative of the target-impedance state (E, Edot) of (paper 39).

    M_m Eddot + B_m Edot + K_m E = F_d - f. Returns (Edot, Eddot) in (m/s, m/s^2).
    """
    return Edot, (F_d - f - B_m * Edot - K_m * E) / M_m


# ---------------------------------------------------------------------------------------------
# The same filter and impedance sampled: one exact step per tick (a sampled controller, control_period).


def held_input_step(A, B, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of the exact step of xdot = A x + B u over ``h`` s with u held constant (zero-order hold):
    x(t + h) = Phi x(t) + Gamma u, Phi = e^(A h), Gamma = int_0^h e^(A s) ds B (from one matrix exponential)."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n], augmented[:n, n:] = A, B
    exponential = scipy.linalg.expm(h * augmented)
    return exponential[:n, :n], exponential[:n, n:]


class ForceLoopStep(typing.NamedTuple):
    """The exact held-input steps of one tick h (:func:`force_loop_step`), each (Phi 2x2, Gamma 2x1)."""

    filter_linear: tuple  # (x_c, xdot_c) <- x_hat* (m): xddot_c = omega_f^2 (x_hat* - x_c) - 2 omega_f xdot_c
    filter_clipped: tuple  # (x_c, xdot_c) <- the clipped speed command (m/s): xddot_c = 2 omega_f (v_c - xdot_c)
    impedance: tuple  # (E, Edot) <- F_d - f (N): M_m Eddot + B_m Edot + K_m E = F_d - f


def force_loop_step(config: "ForceLoopConfig", h: float) -> ForceLoopStep:
    """The steps of :func:`advance_normal_motion` for a tick of ``h`` s (> 0): the three linear systems of
    :func:`reference_filter_derivatives` (each of its two regimes) and :func:`target_impedance_derivatives`,
    discretised exactly for an input held over the tick."""
    w = config.filter_frequency
    M, B, K = config.target_inertia, config.target_damping, config.target_stiffness
    return ForceLoopStep(
        filter_linear=held_input_step([[0.0, 1.0], [-w * w, -2.0 * w]], [0.0, w * w], h),
        filter_clipped=held_input_step([[0.0, 1.0], [0.0, -2.0 * w]], [0.0, 2.0 * w], h),
        impedance=held_input_step([[0.0, 1.0], [-K / M, -B / M]], [0.0, 1.0 / M], h))


def advance_normal_motion(state, x_star: float, f: float, speed_bound: float, config: "ForceLoopConfig",
                          step: ForceLoopStep) -> np.ndarray:
    """[x_c, xdot_c, E, Edot] (m, m/s, m, m/s) one tick after ``state``: the sampled force loop.

    x_hat* (m), the impedance's force f (N, :func:`impedance_force`) and the speed bound (m/s) are held over the
    tick, as the sampled controller holds its inputs; each linear part is then stepped exactly (``step``, from
    :func:`force_loop_step` with the tick). The filter's regime (linear, or its speed command clipped to
    +-``speed_bound``) is the one of :func:`reference_filter_derivatives` at the tick's start: clipped, x_c moves
    toward x_hat* at most at the bound (the command is reached from below, without overshoot); the linear part
    is the exact solution of the critically damped filter, stable for any tick."""
    x_c, xdot_c, E, Edot = (float(value) for value in state)
    if 0.5 * config.filter_frequency * abs(x_star - x_c) <= speed_bound:
        (Phi, Gamma), u = step.filter_linear, x_star
    else:
        (Phi, Gamma), u = step.filter_clipped, math.copysign(speed_bound, x_star - x_c)
    filtered = Phi @ np.array([x_c, xdot_c]) + Gamma[:, 0] * u
    Phi_m, Gamma_m = step.impedance
    deviation = Phi_m @ np.array([E, Edot]) + Gamma_m[:, 0] * (config.desired_force - f)
    return np.concatenate([filtered, deviation])


# ---------------------------------------------------------------------------------------------
# Replacement of the normal component (paper 40).


def replace_normal_component(p0, x_n: float, n) -> np.ndarray:
    """(I - n n^T) p0 + x_n n (paper 40): keeps the tangential part of p0, sets n^T p = x_n.

    Works the same for positions, velocities and accelerations.
    """
    p0 = np.asarray(p0, dtype=float)
    n = np.asarray(n, dtype=float)
    return p0 + (x_n - float(np.dot(n, p0))) * n


def _translational_slots() -> tuple[slice, slice, slice]:
    """The slices of (p_d, pdot_d, pddot_d) in ``desired_task_state``, read from task_state's unpack (each three
    consecutive entries: basic slices, not index arrays, so that reading and writing them makes no copies)."""
    probe = DesiredTaskState.unpack(np.arange(DESIRED_TASK_STATE_SIZE, dtype=float))
    slots = []
    for part in (probe.position, probe.linear_velocity, probe.linear_acceleration):
        start = int(part[0])
        assert np.array_equal(part, np.arange(start, start + 3)), "task_state's translational parts are contiguous"
        slots.append(slice(start, start + 3))
    return tuple(slots)


_P_SLOT, _V_SLOT, _A_SLOT = _translational_slots()


def normal_components(desired_task_state, n) -> tuple[float, float, float]:
    """(n^T p_d, n^T pdot_d, n^T pddot_d) of a ``desired_task_state`` vector (m, m/s, m/s^2)."""
    x = np.asarray(desired_task_state, dtype=float)
    return (float(np.dot(n, x[_P_SLOT])), float(np.dot(n, x[_V_SLOT])),
            float(np.dot(n, x[_A_SLOT])))


def adapt_desired_task_state(nominal, n, x_d: float, xdot_d: float,
                             xddot_d: float) -> np.ndarray:
    """The nominal ``desired_task_state`` (19) with its normal components replaced (paper 40).

    Position, linear velocity and linear acceleration get normal components x_d, xdot_d,
    xddot_d; their tangential parts and the whole rotational part (quaternion, angular
    velocity and acceleration) are copied bit-for-bit from ``nominal``.
    """
    out = np.array(nominal, dtype=float)
    if out.shape != (DESIRED_TASK_STATE_SIZE,):
        raise ValueError(
            f"desired_task_state must have {DESIRED_TASK_STATE_SIZE} entries, got {out.shape}")
    n = np.asarray(n, dtype=float)
    for slot, value in ((_P_SLOT, x_d), (_V_SLOT, xdot_d), (_A_SLOT, xddot_d)):
        part = out[slot]  # a view: replace_normal_component's arithmetic, in place
        part += (value - float(np.dot(n, part))) * n
    return out
