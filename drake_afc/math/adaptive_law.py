"""Theorem 1 as plain numpy: reference signals, sliding vector, control law and update laws (docs/method.md (Control law)).

Conventions (docs/method.md (Conventions), drake_afc.math.decomposition): world frame W, tool point E, task rows
[translational; rotational]; ``nu = [xdot; v]`` (7) stacks the task twist and the null-space velocity
v = Zbar qdot; every 7-vector of forces is ``[F_x (6); F_n (1)]``.

Pieces (each a pure function, tested alone):

* :func:`task_reference` — e = [e_p; e_o] (quaternion error, eta_e >= 0), xdot_r, xddot_r and s_x (docs/method.md (References and sliding vector));
* :func:`null_reference_n0`, :func:`null_reference_n1`, :func:`null_reference_n2` — v_r and vdot_r (docs/method.md (References and sliding vector));
  :func:`joint_limit_cost`, :func:`null_reference_joint_limits` — the joint-limit avoidance reference (Liégeois);
* :func:`fuzzy_estimates` — A_t, B_tx, B_tv, G_x, G_v from the consequents and the firing strengths (docs/method.md (Control law));
* :func:`robust_term`, :func:`control_force` — (paper 16)–(paper 18) with the boundary layer of D1;
  :func:`bounded_rate_task_damping` — the task damping K with its joint-space rates bounded (a working-set addition);
* :func:`weight_rates`, :func:`robust_gain_rate` — the update laws (paper 20) (element form, via
  :func:`drake_afc.math.fuzzy.weight_rate`, optional sigma-modification) and (paper 19) with D1's dead zone;
  :class:`UpdateLaw` — the same into a caller-owned buffer (the numpy backend's);
* :class:`AdaptiveStateLayout` — the controller's continuous state [Theta_A_t, Theta_B_tx, Theta_B_tv,
  Theta_G_x, Theta_G_v (each raveled in C order, shape (p, q, R)); delta_hat (7)]: 945 + 7 with R = 9.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np

from drake_afc.math.faults import finite_wrench
from drake_afc.math.fuzzy import ESTIMATOR_SPECS, weight_rate
from drake_afc.math.pose_error import orientation_error
from drake_afc.math.smoothstep import smoothstep, smoothstep_slope
from drake_afc.math.task_state import DesiredTaskState

JOINT2 = 1  # 0-based index of the paper's joint 2 (the N2 reference holds its velocity at zero)


class NullMode(enum.IntEnum):
    """The null reference a law evaluates (the values are the compiled kernels' codes)."""

    N0 = 0  # v_r = 0
    JOINT_LIMITS = 1  # descend the joint-limit cost in the null space
    N1 = 2  # projected posture hold
    N2 = 3  # joint-2 velocity zero (after a speed-weighted correction, blended in over its activation window)

    @classmethod
    def named(cls, name: str) -> "NullMode":
        """The mode of a config's ``null_task.reference`` ("N0", "N1", "N2", "joint_limits")."""
        return cls.JOINT_LIMITS if name == "joint_limits" else cls[name]


class RobustShape(enum.IntEnum):
    """The robust term's shape (AdaptiveFuzzy.robust.shape; the values are the compiled kernels' codes)."""

    TANH = 0
    SAT = 1
    SIGN = 2

__all__ = [
    "TaskReference",
    "NullReference",
    "task_reference",
    "null_reference_n0",
    "null_reference_n1",
    "null_reference_n2",
    "joint_limit_cost",
    "null_reference_joint_limits",
    "activation_ramp",
    "blend_null_references",
    "sliding_vector",
    "fuzzy_estimates",
    "model_feedforward",
    "robust_term",
    "control_force",
    "bounded_rate_task_damping",
    "weight_rates",
    "robust_gain_rate",
    "row_gains",
    "UpdateLaw",
    "AdaptiveStateLayout",
]



def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross costs ~40 us per call through its axis handling)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


# ---------------------------------------------------------------------------------------------------------
# Reference signals and sliding vector (docs/method.md (References and sliding vector))
# ---------------------------------------------------------------------------------------------------------
class TaskReference(NamedTuple):
    """Task part of docs/method.md (References and sliding vector) at one state (world frame, task rows [lin; rot]).

    ``e`` = [e_p (m); e_o (quaternion vector part, dimensionless)], ``e_dot`` = [pdot - pdot_d; edot_o],
    ``eta`` the quaternion scalar part (>= 0), ``R_e`` = R R_d^T, ``xdot_r`` and ``xddot_r`` the reference
    twist and its time derivative, ``s_x`` = xdot - xdot_r.
    """

    e: np.ndarray
    e_dot: np.ndarray
    eta: float
    R_e: np.ndarray
    xdot_r: np.ndarray
    xddot_r: np.ndarray
    s_x: np.ndarray


class NullReference(NamedTuple):
    """v_r and its time derivative vdot_r (units of v, i.e. (kg m^2)^1/2 rad/s with the mass-normalised Z)."""

    v_r: float
    vdot_r: float


def task_reference(position: np.ndarray, rotation: np.ndarray, task_velocity: np.ndarray,
                   desired: DesiredTaskState, sliding_slope: np.ndarray) -> TaskReference:
    """Reference signals of docs/method.md (References and sliding vector) from the measured pose (p, R), the measured twist xdot = J qdot and the
    desired state. ``sliding_slope`` is Lambda = diag(Lambda_p, Lambda_o) as 6 numbers (1/s).

        xdot_r  = [pdot_d - Lp e_p;  R_e w_d - Lo e_o]
        xddot_r = [pddot_d - Lp edot_p;  w x (R_e w_d) + R_e wdot_d - Lo edot_o]
        edot_o  = 1/2 (eta I - S(e_o)) w_e,   w_e = w - R_e w_d

    Only measured q, qdot enter (never qddot).
    """
    lam_p, lam_o = sliding_slope[:3], sliding_slope[3:]
    e_p = position - desired.position
    e_o, eta, R_e = orientation_error(rotation, desired.rotation)
    pdot, w = task_velocity[:3], task_velocity[3:]
    w_d = R_e @ desired.angular_velocity
    edot_p = pdot - desired.linear_velocity
    w_e = w - w_d
    edot_o = 0.5 * (eta * w_e - _cross(e_o, w_e))
    xdot_r = np.concatenate([desired.linear_velocity - lam_p * e_p, w_d - lam_o * e_o])
    xddot_r = np.concatenate([desired.linear_acceleration - lam_p * edot_p,
                              _cross(w, w_d) + R_e @ desired.angular_acceleration - lam_o * edot_o])
    return TaskReference(e=np.concatenate([e_p, e_o]), e_dot=np.concatenate([edot_p, edot_o]), eta=eta, R_e=R_e,
                         xdot_r=xdot_r, xddot_r=xddot_r, s_x=task_velocity - xdot_r)


def null_reference_n0() -> NullReference:
    """N0: v_r = 0, vdot_r = 0 (pure self-motion damping)."""
    return NullReference(0.0, 0.0)


def null_reference_n1(Z_bar: np.ndarray, Z_bar_dot: np.ndarray, q: np.ndarray, qdot: np.ndarray,
                      q_ref: np.ndarray, gain, qdot_ref=None, qddot_ref=None) -> NullReference:
    """N1, projected posture hold: v_r = Zbar [qdot_ref - lambda_q (q - q_ref)] and
    vdot_r = Zbar_dot [qdot_ref - lambda_q (q - q_ref)] + Zbar [qddot_ref - lambda_q (qdot - qdot_ref)].

    ``gain`` is lambda_q (scalar or 7 per-joint values, 1/s; e.g. only joint 2 nonzero). ``Z_bar_dot`` is the
    time derivative of Zbar along qdot (e.g. a finite difference). ``qdot_ref``/``qddot_ref`` default to 0
    (q_ref = q(0) for path S1).
    """
    dq = q - q_ref
    dqdot = qdot if qdot_ref is None else qdot - qdot_ref
    w = -gain * dq if qdot_ref is None else qdot_ref - gain * dq
    wdot = -gain * dqdot if qddot_ref is None else qddot_ref - gain * dqdot
    return NullReference(float(Z_bar @ w), float(Z_bar_dot @ w + Z_bar @ wdot))


def null_reference_speed_weighted(a: np.ndarray, a_dot: np.ndarray, Z: np.ndarray, Z_dot: np.ndarray,
                                  weights: np.ndarray) -> NullReference:
    """The self-motion that spreads a task motion's joint speeds over the velocity limits: v_r minimises
    sum_i w_i (a_i + Z_i v)^2 with w_i = 1 / L_i^2 (``weights``, s^2/rad^2; L the velocity limits), where
    a = Jbar xdot_r (rad/s) is the joint motion the task reference asks without self-motion:

        v_r = -N / D,  N = sum_i w_i a_i Z_i,  D = sum_i w_i Z_i^2,
        vdot_r = -(Ndot D - N Ddot) / D^2,  Ndot = sum_i w_i (adot_i Z_i + a_i Zdot_i),  Ddot = 2 sum_i w_i Z_i Zdot_i,

    with a_dot = Jbar_dot xdot_r + Jbar xddot_r. Jbar alone (v = 0) minimises the kinetic energy: the heavy
    shoulder joints move least and the light wrist joints, whose limits are no larger, most; weighting by the
    limits instead lets every joint use its share, so a motion bounded by the limits can be faster."""
    wz = weights * Z
    denominator = float(wz @ Z)
    numerator = float(wz @ a)
    numerator_dot = float(wz @ a_dot + (weights * Z_dot) @ a)
    denominator_dot = 2.0 * float(wz @ Z_dot)
    return NullReference(-numerator / denominator,
                         -(numerator_dot * denominator - numerator * denominator_dot) / (denominator * denominator))


def hold_window_after_correction(duration: float, ramp: float) -> tuple[float, float]:
    """N2's activation window (s) after a planned initial-error correction of ``duration`` T_c with speed ramps
    of ``ramp`` (s): [T_c, T_c + ramp]. The hold blends in once the correction has come to rest, where the
    references it blends between change slowly (inside the correction's deceleration the speed-weighted
    self-motion and the hold's clamp bounds both move fast)."""
    return float(duration), float(duration) + float(ramp)


def damped_inverse(Z_j: float, min_abs_z: float) -> tuple[float, float]:
    """(1/Z_j, its derivative d/dZ_j) with N2's damping: below |Z_j| = ``min_abs_z`` the division becomes
    Z_j / min_abs_z^2, continuous in Z_j and zero at Z_j = 0 (see :func:`null_reference_n2`)."""
    if abs(Z_j) >= min_abs_z:
        return 1.0 / Z_j, -1.0 / (Z_j * Z_j)
    return Z_j / (min_abs_z * min_abs_z), 1.0 / (min_abs_z * min_abs_z)


# The bound h G <= N2_TICK_MARGIN that a sampled N2 keeps on the sensitivity G of its null reference to the
# self-motion (tick_joint2_min_abs_z): half of the tick's stability bound h G < 2.
N2_TICK_MARGIN = 1.0


def n2_numerator(J_bar_row: np.ndarray, xdot_r: np.ndarray, q_j: float, q_j_ref: float, gain: float) -> float:
    """Jbar[j] xdot_r + gain (q_j - q_j_ref) (rad/s): what N2 divides by Z_j (:func:`null_reference_n2`)."""
    return float(J_bar_row @ xdot_r) + gain * (q_j - q_j_ref)


def joint2_slope_factor(period: float, margin: float = N2_TICK_MARGIN) -> float:
    """h / ``margin`` (s): :func:`tick_joint2_min_abs_z`'s z^2 per unit of |n| |dZ_j/dxi|."""
    h = float(period)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"period must be a finite number > 0 s, got {period}")
    if not margin > 0.0:
        raise ValueError(f"margin must be > 0, got {margin}")
    return h / margin


def tick_joint2_min_abs_z(min_abs_z: float, numerator: float, Z_j_slope: float, period: float,
                          margin: float = N2_TICK_MARGIN) -> float:
    """N2's damping z (> 0) of the division by Z_j in a law sampled every ``period`` h (s):
    max(``min_abs_z``, sqrt(h |n| |dZ_j/dxi| / margin)), with n the N2 numerator (:func:`n2_numerator`, rad/s) and
    ``Z_j_slope`` = dZ_j/dxi, the rate of Z_j along the self-motion (q moving along Z: dq = Z dxi).

    Why: N2's v_r = -n / Z_j depends on the configuration through Z_j, with the sensitivity
    G = |dv_r/dxi| <= |n| |dZ_j/dxi| / max(Z_j^2, z^2) (the damped division's slope is 1/z^2 below z). Along the
    self-motion that is a stiffness: linearised, the held null force -k_n (v - v_r(xi)) gives
    [xi; h v] <- [[1 - b/2, 1 - a/2], [-b, 1 - a]] [xi; h v] per tick, a = h k_n r, b = a h G (r the true over the
    nominal null inertia), whose eigenvalues lie inside the unit circle for a < 2 exactly where h G < 2, whatever
    k_n and r. Where the task drives joint j fast while Z_j passes zero the continuous law's z (0.03) gives G ~
    2000 1/s (a soft-surface dive measured at 1.04 rad/s on joint 2, dZ_2/dxi = -1.8): stable at 1 ms, the wrist
    and null rows diverging at 2 ms. With this z, h G <= ``margin``; unchanged where h |n| |dZ_j/dxi| <= margin z^2."""
    return max(float(min_abs_z), math.sqrt(joint2_slope_factor(period, margin) * abs(numerator) * abs(Z_j_slope)))


def null_reference_n2(J_bar_row: np.ndarray, J_bar_row_dot: np.ndarray, Z_j: float, Z_j_dot: float,
                      xdot_r: np.ndarray, xddot_r: np.ndarray, q_j: float, qdot_j: float, q_j_ref: float,
                      gain: float, min_abs_z: float) -> NullReference:
    """N2, exact "joint-j velocity zero" (j = joint 2 in the paper): with qdot = Jbar xdot + Z^T v, s = 0 gives
    qdot_j = -gain (q_j - q_j_ref) for

        v_r = -(Jbar[j] xdot_r + gain (q_j - q_j_ref)) / Z_j,
        vdot_r = -(Jbar_dot[j] xdot_r + Jbar[j] xddot_r + gain qdot_j) / Z_j + (numerator) Z_j_dot / Z_j^2.

    Ill-conditioned for small |Z_j| (docs/method.md (References and sliding vector)): below ``min_abs_z`` the division by Z_j becomes the
    damped one, 1/Z_j -> Z_j / min_abs_z^2, continuous in Z_j and zero at Z_j = 0: where the self-motion hardly
    moves joint j the hold is released instead of amplified. (A clamp of |Z_j| keeping its sign jumps from
    +1/min_abs_z to -1/min_abs_z when Z_j changes sign; from the stretched arm q = 0 that jump spun joint 1 to 10x
    its velocity limit.) Unchanged wherever |Z_j| >= ``min_abs_z``.
    """
    numerator = n2_numerator(J_bar_row, xdot_r, q_j, q_j_ref, gain)
    numerator_dot = float(J_bar_row_dot @ xdot_r + J_bar_row @ xddot_r) + gain * qdot_j
    inverse, inverse_rate = damped_inverse(Z_j, min_abs_z)
    return NullReference(-numerator * inverse, -numerator_dot * inverse - numerator * inverse_rate * Z_j_dot)


def hold_target_rate(joint_reference_velocity: float, q_j: float, target: float, gain: float) -> float:
    """How fast (rad/s) the N2 hold target q_j,ref yields: the part of the joint's final reference velocity
    (rad/s; Jbar[j] xdot_r + Z_j v_r after the damped inverse, the speed clamp, the activation blend and the
    governor) that differs from the hold's own -``gain`` (q_j - ``target``).

    Integrated, it moves the target wherever something other than the hold moves joint j: where the velocity
    limits, a vanishing Z_j or the activation window keep the null space from holding the joint, the target
    follows it, so that the position term never drives the joint back to where the limits forced it away
    from (ideal tracking then gives d/dt (q_j - target) = -gain (q_j - target) in every case). Zero wherever
    the hold acts unmodified, so the target then stays put and the position term rejects a slow drift of
    the still-learning estimators.
    """
    return float(joint_reference_velocity) + gain * (q_j - target)


def n2_moving_target_term(J_bar_row: np.ndarray, xdot_r: np.ndarray, Z_j: float, v_r: float, q_j: float,
                          target: float, gain: float, min_abs_z: float) -> float:
    """The term (1/s^2 in the null coordinate's units) that N2's vdot_r gains when its hold target moves at
    :func:`hold_target_rate`: :func:`null_reference_n2` differentiates the target as a constant; with
    d/dt target = Jbar[j] xdot_r + Z_j v_r + gain (q_j - target) (``v_r`` the final null reference, after the
    activation blend) its numerator's rate loses gain * d/dt target, so vdot_r gains gain * (d/dt target) / Z_j
    (the damped division below ``min_abs_z``). Zero where the hold acts unmodified (then d/dt target = 0)."""
    target_rate = float(J_bar_row @ xdot_r) + Z_j * v_r + gain * (q_j - target)
    return gain * target_rate * damped_inverse(Z_j, min_abs_z)[0]


def joint_limit_cost(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Liégeois' joint-limit cost H(q) = 1/(2n) sum_i ((q_i - qbar_i) / (q_max,i - q_min,i))^2 (dimensionless; qbar
    the mid-range, n = len(q)), its gradient (1/rad) and its Hessian's diagonal (1/rad^2; H is separable, so the
    Hessian is diagonal). H = 0 at mid-range and 1/(8n) per joint at a limit."""
    q = np.asarray(q, dtype=float)
    q_min = np.asarray(q_min, dtype=float)
    q_max = np.asarray(q_max, dtype=float)
    curvature = 1.0 / (len(q) * (q_max - q_min) ** 2)
    offset = q - 0.5 * (q_min + q_max)
    return 0.5 * float(curvature @ (offset * offset)), curvature * offset, curvature


def null_reference_joint_limits(Z: np.ndarray, Z_dot: np.ndarray, q: np.ndarray, qdot: np.ndarray,
                                q_min: np.ndarray, q_max: np.ndarray, gain: float,
                                lambda_v: float = 1.0) -> NullReference:
    """Joint-limit avoidance in the null space (Liégeois): the self-motion descends H of :func:`joint_limit_cost`,

        v_r = -k_jl Zbar M^-1 grad H = -(k_jl / Lambda_v) Z grad H,
        vdot_r = -(k_jl / Lambda_v) (Z_dot grad H + Z diag(hess H) qdot)   (grad H is linear in q),

    i.e. the null component of the inertia-weighted gradient step qdot = -k_jl M^-1 grad H (Zbar =
    Lambda_v^-1 Z M, drake_afc.math.decomposition). Once s = 0 the self-motion Z^T v_r changes H at the rate
    -(k_jl / Lambda_v) (Z grad H)^2 <= 0. (The unweighted
    Zbar grad H, N1's form, does not descend H: its sign differs from Z grad H at 37 % of random iiwa
    configurations.) ``gain`` k_jl > 0 (kg m^2 rad^2/s: M^-1 grad H is a joint velocity); ``lambda_v`` the
    null-space inertia (1 with the mass-normalised Z; taken constant in vdot_r, exact in that case).
    """
    _, gradient, curvature = joint_limit_cost(q, q_min, q_max)
    scale = -gain / lambda_v
    return NullReference(scale * float(Z @ gradient),
                         scale * float(Z_dot @ gradient + Z @ (curvature * np.asarray(qdot, dtype=float))))


def activation_ramp(t: float, t_on: float, t_full: float) -> tuple[float, float]:
    """(beta, beta_dot): a C^1 smoothstep 3 x^2 - 2 x^3 of x = (t - t_on)/(t_full - t_on), 0 before t_on and 1
    from t_full on (a step at t_on when t_full == t_on). Units: beta 1, beta_dot 1/s."""
    if t >= t_full:
        return 1.0, 0.0
    if t < t_on:
        return 0.0, 0.0
    width = t_full - t_on
    x = (t - t_on) / width
    return smoothstep(x), smoothstep_slope(x) / width


def blend_null_references(first: NullReference, second: NullReference, beta: float,
                          beta_dot: float) -> NullReference:
    """(1 - beta) first + beta second, with the derivative of the blend (beta_dot (v2 - v1) included)."""
    v_r = (1.0 - beta) * first.v_r + beta * second.v_r
    vdot_r = (1.0 - beta) * first.vdot_r + beta * second.vdot_r + beta_dot * (second.v_r - first.v_r)
    return NullReference(v_r, vdot_r)


def sliding_vector(task_velocity: np.ndarray, null_velocity: float, xdot_r: np.ndarray, v_r: float) -> np.ndarray:
    """s = nu - nu_r = [xdot - xdot_r; v - v_r] (7)."""
    s = np.empty(7)
    np.subtract(task_velocity, xdot_r, out=s[:6])
    s[6] = null_velocity - v_r
    return s


# ---------------------------------------------------------------------------------------------------------
# Control law (paper 16)–(paper 18)
# ---------------------------------------------------------------------------------------------------------
def fuzzy_estimates(thetas, phis):
    """(A_t, B_tx, B_tv, G_x, G_v) estimates Theta_A @ phi_A (shapes 7x7, 7x6, 7x1, 6x1, 1x1; docs/method.md (Control law)).

    ``thetas`` and ``phis`` are 5-sequences in the order of :data:`drake_afc.math.fuzzy.ESTIMATOR_SPECS`.
    """
    return tuple(theta @ phi for theta, phi in zip(thetas, phis))


def model_feedforward(A_t, B_tx, B_tv, G_x, G_v, nu_r: np.ndarray, nudot_r: np.ndarray) -> np.ndarray:
    """A_t nudot_r + B_tx xdot_r + B_tv v_r + [G_x; G_v] (7): the model part of (paper 16)–(paper 17).

    Works with the fuzzy estimates (B_tv 7x1, G_x 6x1, G_v 1x1 arrays) and with the exact model
    (B_tv, G_x as flat arrays, G_v a scalar or a (1,) array)."""
    u = A_t @ nudot_r
    u += B_tx @ nu_r[:6]
    u += B_tv.reshape(7) * nu_r[6]
    u[:6] += G_x.reshape(6)
    u[6] += G_v.reshape(-1)[0] if isinstance(G_v, np.ndarray) else G_v
    return u


def robust_term(delta_hat: np.ndarray, s: np.ndarray, boundary_layer, shape: str = "tanh") -> np.ndarray:
    """[F_x,robust; F_n,robust] = -delta_hat * sgn(s) with D1's boundary layer (7): one phi, or one per row (7,
    the sampled law's :func:`tick_boundary_layer`).

    ``shape``: "tanh" -> tanh(s/phi), "sat" -> clip(s/phi, -1, 1), "sign" -> sgn(s) (the literal law).
    """
    if shape == "tanh":
        switching = np.tanh(s / boundary_layer)
    elif shape == "sat":
        switching = np.clip(s / boundary_layer, -1.0, 1.0)
    elif shape == "sign":
        switching = np.sign(s)
    else:
        raise ValueError(f"robust shape must be 'tanh', 'sat' or 'sign', got {shape!r}")
    return -delta_hat * switching


def bounded_rate_task_damping(task_damping: np.ndarray, Lambda_x: np.ndarray, rate_limit: float,
                              rate_floor: float) -> np.ndarray:
    """The task damping (6x6; N s/m and N m s/rad) with its joint-space damping rates bounded on both sides:
    K_f = diag(``task_damping``) + d_min Lambda_x (``rate_floor`` d_min >= 0, 1/s) in series with the damper
    d_max Lambda_x (``rate_limit`` d_max, 1/s; 0: no series damper, K_f itself), i.e.
    K_eff = K_f (K_f + d_max Lambda_x)^-1 d_max Lambda_x, SPD; computed so, it needs no inverse of the
    (ill-conditioned) Lambda_x. Without the floor it is (K^-1 + (d_max Lambda_x)^-1)^-1, <= K, and K where
    K << d_max Lambda_x.

    K_eff <= d_max Lambda_x keeps every joint-space damping rate (eigenvalue of M^-1 J^T K_eff J; M^-1 J^T
    Lambda_x J is a projection) below d_max, and
    K_eff >= d_min d_max / (d_min + d_max) Lambda_x (91 1/s for 100 and 1000) bounds it from below. Why the floor:
    K alone damps a joint mode e at eᵀ Jᵀ K J e / eᵀ M e, which vanishes for the modes J hardly sees. Near a
    singular direction (the wrist with q6 -> 0 on the iiwa: joints 5 and 7 counter-rotating) such a light mode
    was left undamped while the estimators' errors, amplified by the large Lambda_x there, drove it: one task spun
    joints 5 and 7 to 2.7-3.6x their limits. With the floor, since Jᵀ Lambda_x J + Zbarᵀ Lambda_v Zbar = M where
    the decomposition is exact, every joint mode decays at least at min(d_min d_max / (d_min + d_max), k_n) (k_n
    with the mass-normalised Z, Lambda_v = 1)."""
    Lambda_x = np.asarray(Lambda_x, dtype=float)
    Lambda_x = 0.5 * (Lambda_x + Lambda_x.T)
    K_floor = rate_floor * Lambda_x
    K_floor.flat[::7] += np.asarray(task_damping, dtype=float)  # + diag(k_d)
    if rate_limit <= 0.0:
        return K_floor
    scaled = rate_limit * Lambda_x
    K_eff = K_floor @ np.linalg.solve(K_floor + scaled, scaled)
    return 0.5 * (K_eff + K_eff.T)


def control_force(feedforward: np.ndarray, s: np.ndarray, damping: np.ndarray, contact_wrench=None,
                  robust=None, task_damping_matrix=None) -> np.ndarray:
    """[F_x; F_n] of (paper 16)–(paper 17): feedforward - K s - [F_ext; 0] + robust (7).

    ``feedforward`` from :func:`model_feedforward`; ``damping`` K = diag(k_d, k_n) as 7 numbers;
    ``task_damping_matrix`` (6x6 or None) replaces diag(k_d) on the task rows (:func:`bounded_rate_task_damping`);
    ``contact_wrench`` the measured wrench of the environment on the robot [force; moment] (6) or None.
    A non-finite wrench (sensor dropout) is no measurement: the -F_ext term is dropped for that instant (the
    sliding-mode loop it wraps stays), never a NaN torque.
    """
    u = feedforward - damping * s
    if task_damping_matrix is not None:
        u[:6] = feedforward[:6] - task_damping_matrix @ s[:6]
    wrench = None if contact_wrench is None else finite_wrench(contact_wrench)
    if wrench is not None:
        u[:6] -= wrench
    if robust is not None:
        u += robust
    return u


# ---------------------------------------------------------------------------------------------------------
# Update laws (paper 19), (paper 20)
# ---------------------------------------------------------------------------------------------------------
def row_gains(gains, row_scale: np.ndarray, specs=ESTIMATOR_SPECS) -> tuple[np.ndarray, ...]:
    """Per-row adaptation gains gamma_A * rho[rows of A] shaped (p, 1, 1) for :func:`fuzzy.weight_rate`."""
    row_scale = np.asarray(row_scale, dtype=float)
    return tuple((float(g) * row_scale[list(spec.rows)]).reshape(-1, 1, 1) for g, spec in zip(gains, specs))


def weight_rates(thetas, phis, s: np.ndarray, nudot_r: np.ndarray, xdot_r: np.ndarray, v_r: float,
                 gains, sigma: float = 0.0) -> tuple[np.ndarray, ...]:
    """dTheta/dt of the five estimators, element form of (paper 20) (docs/method.md (Update laws)):

        dtheta_ijl/dt = -gamma_ijl (s_i b_j phi_l + sigma theta_ijl)

    with regressors b = nudot_r (A_t), xdot_r (B_tx), v_r (B_tv), 1 (G_x on s_x, G_v on s_v).
    ``gains`` are 5 per-row arrays of shape (p, 1, 1) (:func:`row_gains`) or scalars.
    """
    g_at, g_btx, g_btv, g_gx, g_gv = gains
    th_at, th_btx, th_btv, th_gx, th_gv = thetas
    ph_at, ph_btx, ph_btv, ph_gx, ph_gv = phis
    return (
        weight_rate(g_at, s, nudot_r, ph_at, th_at, sigma),
        weight_rate(g_btx, s, xdot_r, ph_btx, th_btx, sigma),
        weight_rate(g_btv, s, np.array([v_r]), ph_btv, th_btv, sigma),
        weight_rate(g_gx, s[:6], 1.0, ph_gx, th_gx, sigma),
        weight_rate(g_gv, s[6:], 1.0, ph_gv, th_gv, sigma),
    )


# The fraction of the tick's stability bound that a sampled law's adaptation may use (tick_normalisation).
TICK_GAIN_MARGIN = 0.5


def row_gain_table(row_gains, specs=ESTIMATOR_SPECS) -> np.ndarray:
    """The per-row gains of :func:`row_gains` as one (5, 7) table: estimator k's gain on row i, 0 where it has
    no row i."""
    table = np.zeros((len(specs), 7))
    for row, spec, gain in zip(table, specs, row_gains):
        row[list(spec.rows)] = np.asarray(gain, dtype=float).reshape(-1)
    return table


def adaptation_row_gains(gain_table: np.ndarray, phis, nu_r: np.ndarray, nudot_r: np.ndarray) -> np.ndarray:
    """c (7, [F]/([s] s)): how fast the update laws move the feed-forward of each row against s. With
    dtheta_ijl/dt = -gamma_i s_i b_j phi_l (:func:`weight_rates`) the estimates change the feed-forward
    sum_jl theta_ijl b_j phi_l at -c_i s_i, c_i = sum over the estimators of gamma_i |b|^2 |phi|^2, with the
    regressors b = nudot_r (A_t), xdot_r (B_tx), v_r (B_tv), 1 (G_x, G_v) and the strengths ``phis``
    (ESTIMATOR_SPECS order). ``gain_table`` (5, 7): :func:`row_gain_table`."""
    p_at, p_btx, p_btv, p_gx, p_gv = phis
    weights = np.array([nudot_r @ nudot_r * (p_at @ p_at), nu_r[:6] @ nu_r[:6] * (p_btx @ p_btx),
                        nu_r[6] * nu_r[6] * (p_btv @ p_btv), p_gx @ p_gx, p_gv @ p_gv])
    return weights @ gain_table


def tick_normalisation(row_gains: np.ndarray, damping: np.ndarray, period: float,
                       margin: float = TICK_GAIN_MARGIN) -> np.ndarray:
    """P (7x7) that makes one forward-Euler tick of the update laws stable: the sampled law advances the
    consequents of every row by P times their rates (:meth:`UpdateLaw.normalise`).

    ``row_gains`` c (7, :func:`adaptation_row_gains`), ``damping`` K (7x7 SPD, the damping acting on s:
    ControlLaw.damping_matrix), ``period`` h (s). P = K (K + (h / margin) C)^-1 with C = diag(c), so that the
    feed-forward's change per unit s becomes P C = (C^-1 + (margin / h K)^-1)^-1: the laws' own gain C in
    series with (margin / h) K. P ~ I wherever c_i << margin K_ii / h (the continuous law's Euler step), and
    P C <= (margin / h) K always.

    Why: the laws integrate s (a PI on s). One tick of that pair on Lambda sdot = F_hat - F - K s, with the force
    held, is [s; e] <- [[I - h Lambda^-1 K, h Lambda^-1], [-h Gamma, I]] [s; e] (e = F_hat - F, Gamma the
    feed-forward's gain). For Gamma = (b / h) K its eigenvalues solve z^2 - (2 - a) z + 1 - (1 - b) a = 0 per
    eigenvalue a of h Lambda^-1 K: inside the unit circle for every b < 1 and a < 2 / (1 - b / 2), whatever the
    task inertia Lambda is. The gains made for the continuous law can be far above it (paper_fig3's rotational
    G-rows at 1 kHz: h gamma up to 1.7 K_ii, a spectral radius of 4.8), and the regressor laws' gains grow with
    |nudot_r|^2. P keeps every law's direction and their ratios, and only shortens the step where it is too long:
    the discrete-time normalised gradient, with the damping as the normaliser. The eigenvalue argument covers
    Gamma proportional to K; for the series form P C (SPD, <= (margin / h) K, not proportional to K) the stability
    is checked numerically (tests/test_tick_normalisation.py: 300 random task inertias and gains)."""
    h = float(period)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"period must be a finite number > 0 s, got {period}")
    if not 0.0 < margin < 1.0:
        raise ValueError(f"margin must be in (0, 1), got {margin}")
    K = np.asarray(damping, dtype=float)
    shifted = K.copy()
    shifted.flat[::8] += (h / margin) * np.asarray(row_gains, dtype=float)
    # P = K (K + a C)^-1, i.e. P^T solves (K + a C)^T P^T = K^T
    return np.linalg.solve(shifted.T, K.T).T


# The share of one tick's stability bound that the robust term's slope may take in a sampled law
# (robust_layer_weights), beside the damping (up to h d = 1, tick_damping) and the adaptation (TICK_GAIN_MARGIN).
ROBUST_TICK_MARGIN = 0.25


def tick_damping(damping_rate_limit: float, null_damping: float, period: float,
                 share: float = 1.0) -> tuple[float, float]:
    """(d_max, k_n) of a law sampled every ``period`` h (s): each capped at ``share`` / h (1/s), so that one tick of
    the fastest damping mode, s <- (1 - h d) s, is at most dead-beat (share 1) instead of growing beyond h d = 2. A
    rate limit of 0 (the constant K, no series damper) is left as it is. At 1 kHz the defaults (1000 and 600 1/s)
    are unchanged. ``share`` < 1: the damping share a* of a loop delay (drake_afc.math.delayed_tick.design)."""
    h = float(period)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"period must be a finite number > 0 s, got {period}")
    if not 0.0 < share <= 1.0:
        raise ValueError(f"share must be in (0, 1], got {share}")
    cap = 1.0 / h if share == 1.0 else share / h
    limit = min(damping_rate_limit, cap) if damping_rate_limit > 0.0 else damping_rate_limit
    return float(limit), float(min(null_damping, cap))


def normalisation_period(period: float, margin: float) -> float:
    """The period to give a law backend's ``normalise_for_tick`` (which normalises with period / TICK_GAIN_MARGIN,
    drake_afc.systems.law_backends) for a tick of ``period`` h (s) normalised with ``margin`` beta instead:
    h TICK_GAIN_MARGIN / beta, h itself for beta = TICK_GAIN_MARGIN."""
    h = float(period)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"period must be a finite number > 0 s, got {period}")
    if not 0.0 < margin < 1.0:
        raise ValueError(f"margin must be in (0, 1), got {margin}")
    return h if margin == TICK_GAIN_MARGIN else h * TICK_GAIN_MARGIN / margin


def robust_layer_factor(period: float, margin: float = ROBUST_TICK_MARGIN) -> float:
    """7 h / ``margin``: the factor of :func:`robust_layer_weights` on each row's inverse inertia (each of the 7 rows
    may take 1/7 of the margin)."""
    h = float(period)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"period must be a finite number > 0 s, got {period}")
    if not margin > 0.0:
        raise ValueError(f"margin must be > 0, got {margin}")
    return 7.0 * h / margin


def robust_layer_weights(J: np.ndarray, M_inv: np.ndarray, damping: float, Lambda_v: float, period: float,
                         margin: float = ROBUST_TICK_MARGIN) -> np.ndarray:
    """w (7, 1 per unit of F_i) such that the boundary layers phi_i = max(phi, w_i delta_hat_i)
    (:func:`tick_boundary_layer`) keep one tick of the robust term stable: h lambda_max(Lambda^-1 D) <= ``margin``
    for its slope D = diag(delta_hat_i / phi_i).

    Why: inside its boundary layer the robust term -delta_hat tanh(s / phi) is a damping of slope delta_hat / phi
    per row, added to K; delta_hat only grows (paper 19), and the light wrist's rotational rows have an inverse
    inertia (Lambda^-1)_ii of a few hundred, so with a 4 ms tick the slope took those rows past the tick's bound
    and the loop diverged at 1.7 s. The task/null inertia is block-diagonal, Lambda = diag(Lambda_x, Lambda_v),
    with Lambda_x^-1 = J M^-1 J^T + ``damping`` I (the projector's damped inverse), and
    lambda_max(Lambda^-1 D) <= trace(D^1/2 Lambda^-1 D^1/2) = sum_i D_ii (Lambda^-1)_ii; each row may take
    1/7 of the margin: w_i = 7 h (Lambda^-1)_ii / margin (:func:`robust_layer_factor`). ``J`` (6x7, rows [v; w]),
    ``M_inv`` (7x7)."""
    factor = robust_layer_factor(period, margin)
    J = np.asarray(J, dtype=float)
    inverse_inertia = np.empty(7)
    inverse_inertia[:6] = np.einsum("ij,jk,ik->i", J, np.asarray(M_inv, dtype=float), J) + damping
    inverse_inertia[6] = 1.0 / float(Lambda_v)
    return factor * inverse_inertia


def tick_boundary_layer(boundary_layer: float, delta_hat: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """phi_i = max(phi, w_i delta_hat_i) (7): the boundary layer of each row, widened where the robust gain's slope
    would exceed the tick's share (:func:`robust_layer_weights`); phi itself while delta_hat is small."""
    return np.maximum(float(boundary_layer), np.asarray(weights, dtype=float) * np.asarray(delta_hat, dtype=float))


class UpdateLaw:
    """The update laws (paper 19)–(paper 20) for a fixed set of gains, writing d/dt of the controller's state into a
    caller-owned buffer: :func:`weight_rates` (the one numpy reference of the weight laws, which the compiled
    kernel drake_afc.math.compiled_law.weight_rates is tested against) and :func:`robust_gain_rate`, laid out as
    :class:`AdaptiveStateLayout`."""

    def __init__(self, layout: "AdaptiveStateLayout", gains, row_scale, sigma: float = 0.0,
                 robust_rate: float = 0.0, dead_zone: float = 0.0, robust_leakage: float = 0.0):
        self.layout = layout
        self.row_gains = row_gains(gains, row_scale, layout.specs)
        self.gain_table = row_gain_table(self.row_gains, layout.specs)  # (5, 7), for adaptation_row_gains
        self.sigma = float(sigma)
        self.robust_rates = float(robust_rate) * np.asarray(row_scale, dtype=float)
        self.dead_zone = float(dead_zone)
        self.robust_leakage = float(robust_leakage)

    def rates(self, x: np.ndarray, phis, s: np.ndarray, nudot_r: np.ndarray, nu_r: np.ndarray,
              out: np.ndarray) -> np.ndarray:
        """d/dt of the state ``x`` (consequents and delta_hat, :class:`AdaptiveStateLayout`) into ``out``."""
        layout = self.layout
        thetas = layout.thetas(x) if self.sigma else (None,) * 5
        for sl, rate in zip(layout.theta_slices, weight_rates(thetas, phis, s, nudot_r, nu_r[:6], float(nu_r[6]),
                                                              self.row_gains, self.sigma)):
            out[sl] = rate.ravel()
        out[layout.robust_slice] = robust_gain_rate(s, x[layout.robust_slice], self.robust_rates, self.dead_zone,
                                                    self.robust_leakage)
        return out

    def normalise(self, P: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The consequents' rates in ``out`` (a state vector's layout) with their rows mixed by P (7x7,
        :func:`tick_normalisation`), in place: A_t, B_tx, B_tv on rows 0-6, [G_x; G_v] stacked as rows 0-6 (one
        basis and regressor). The robust gains are left as they are."""
        layout = self.layout
        for sl in layout.theta_slices[:3]:
            rates = out[sl].reshape(7, -1)
            rates[:] = P @ rates
        g_x, g_v = layout.theta_slices[3], layout.theta_slices[4]
        stacked = np.vstack([out[g_x].reshape(6, -1), out[g_v].reshape(1, -1)])
        stacked = P @ stacked
        out[g_x] = stacked[:6].ravel()
        out[g_v] = stacked[6]
        return out


def robust_gain_rate(s: np.ndarray, delta_hat: np.ndarray, gamma_rows: np.ndarray, dead_zone: float,
                     leakage: float = 0.0) -> np.ndarray:
    """d delta_hat/dt of (paper 19) with D1's dead zone: gamma_i |s_i| where |s_i| > dead_zone, else 0; minus the
    optional leakage * delta_hat (7)."""
    a = np.abs(s)
    rate = gamma_rows * a
    rate[a <= dead_zone] = 0.0
    if leakage:
        rate -= leakage * delta_hat
    return rate


# ---------------------------------------------------------------------------------------------------------
# The controller's continuous state
# ---------------------------------------------------------------------------------------------------------
class AdaptiveStateLayout:
    """Layout of the adaptive controller's continuous state: the five Theta's (ESTIMATOR_SPECS order, each
    raveled in C order from shape (p, q, R)) followed by delta_hat (7). Size 105 R + 7 (952 for R = 9)."""

    def __init__(self, num_rules: int = 9, specs=ESTIMATOR_SPECS):
        self.num_rules = int(num_rules)
        self.specs = tuple(specs)
        self.theta_shapes = tuple(spec.theta_shape(self.num_rules) for spec in self.specs)
        sizes = [int(np.prod(shape)) for shape in self.theta_shapes]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.theta_slices = tuple(slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:]))
        self.num_consequents = int(offsets[-1])
        self.robust_slice = slice(self.num_consequents, self.num_consequents + 7)
        self.size = self.num_consequents + 7

    def thetas(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """Views (p, q, R) of the consequents inside the state vector ``x`` (no copy for a contiguous x)."""
        return tuple(x[sl].reshape(shape) for sl, shape in zip(self.theta_slices, self.theta_shapes))

    def robust_gains(self, x: np.ndarray) -> np.ndarray:
        """View of delta_hat (7) inside ``x``."""
        return x[self.robust_slice]

    def pack(self, thetas, delta_hat, out: np.ndarray | None = None) -> np.ndarray:
        """The state vector from the five Theta's and delta_hat (into ``out`` if given)."""
        x = np.empty(self.size) if out is None else out
        for sl, shape, theta in zip(self.theta_slices, self.theta_shapes, thetas):
            if np.shape(theta) != shape:
                raise ValueError(f"Theta has shape {np.shape(theta)}, expected {shape}")
            x[sl] = np.ravel(theta)
        x[self.robust_slice] = delta_hat
        return x

    def unpack(self, x: np.ndarray) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """(thetas, delta_hat) views of ``x``."""
        x = np.asarray(x)
        if x.shape != (self.size,):
            raise ValueError(f"adaptive state must have {self.size} entries, got shape {x.shape}")
        return self.thetas(x), self.robust_gains(x)
