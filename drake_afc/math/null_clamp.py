"""The limit-aware clamp of the null reference (docs/method.md, "References and sliding vector"): v_r kept where
the joint reference velocity a + Z^T v_r stays within the velocity limits, with the least achievable peak speed
ratio and the speed bound of a joint whose task part exceeds its limit. Plain numpy, the reference of the compiled
kernels (drake_afc.math.compiled_law_step._limit_null_reference)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from drake_afc.math.adaptive_law import NullReference
from drake_afc.math.smoothstep import smoothstep, smoothstep_slope


# How far past 1 the least achievable peak speed ratio r_min may go before the clamp hands the joints whose task
# part exceeds their limit back to the reference speed governor (limit_null_reference): over r_min in [1, 1 +
# margin] the clamp opens just past r_min and blends into the governor's rule, so that v_r stays
# continuous; beyond it the task part itself is out of what a self-motion can bring within the limits (near a
# singular configuration), and the governor slows the whole reference instead.
LIMIT_MARGIN = 0.05


class ClampedNullReference(NamedTuple):
    """A null reference after :func:`limit_null_reference`: (v_r (m/s-like null speed), vdot_r) and whether a joint's
    bound is active, i.e. whether v_r and vdot_r follow a bound (in part, inside the blend band) rather than the
    reference that came in. The law reads the flag, never the identity or the value of the result."""

    v_r: float
    vdot_r: float
    bounded: bool


def limit_null_reference(null: NullReference, a: np.ndarray, a_dot: np.ndarray, Z: np.ndarray, Z_dot: np.ndarray,
                         limits: np.ndarray, margin: float = LIMIT_MARGIN) -> ClampedNullReference:
    """The null reference clamped so that the joint reference velocity qdot_r = a + Z^T v_r (rad/s; a = Jbar
    xdot_r, the task part, a_dot its rate) stays within +-``limits`` (rad/s) on every joint, where a self-motion
    can do it; elsewhere the joints that still exceed their limit are left to the reference speed governor.

    Joint i with Z_i != 0 keeps |qdot_r,i| <= r L_i for v_r in [c_i - r w_i, c_i + r w_i], c_i = -a_i / Z_i (the
    self-motion that stops joint i), w_i = L_i / |Z_i|. These intervals meet for r >= r_min (least_peak_ratio: the
    least largest ratio |qdot_r,i| / L_i any self-motion leaves).
    - r_min <= 1: v_r is clamped into the intersection at r = 1, every joint bounding it (a joint whose task part
      alone exceeds its limit, e.g. during an initial-error correction at the speed the limits allow, is brought
      back by the self-motion instead of the whole motion being slowed). Exact wherever no bound is active.
    - r_min >= 1 + ``margin``: no self-motion helps enough; a joint whose task part exceeds its limit keeps only
      |qdot_r,i| <= 2 |a_i| - L_i (the self-motion may leave it faster by no more than its excess; at |a_i| = L_i
      this is its own bound, so v_r stays continuous where a task part crosses its limit), the others their limit;
      every interval holds 0, and the governor scales the rest, so near a singular configuration the reference
      keeps its direction.
    - in between: a smoothstep in r_min from the first rule (its intersection opened to r = 2 r_min - 1, which
      holds the least-peak point and is 1 at r_min = 1) to the second, so v_r is continuous in a and Z.
    Joints with Z_i = 0 (the self-motion cannot move them) bound nothing; the governor handles them.
    Why: holding joint 2 (N2) where |Z_2| is small next to the other Z_i turns a joint-2 speed of 0.1 rad/s into
    null speeds of several rad/s on the other joints; clamped, joint 2 moves as little as the limits allow. Why the
    excess bound rather than dropping such a joint: dropped, its bound vanished at |a_i| = L_i and v_r jumped
    there; near the wrist singularity (q_6 -> 0) the loop then slid along |a_2| = L_2, chattering between the
    two, and the integrator's steps shrank below a microsecond (docs/faults.md, "A passage by the wrist singularity").
    vdot_r follows the active bound b = (sigma r L_i - a_i) / Z_i: -(a_dot_i + b Z_dot_i) / Z_i + sigma r_dot L_i / Z_i,
    and the blend's rate. ``bounded``: whether a bound is active in a rule that carries weight (the first with
    weight 1 - beta, the second with beta).
    """
    r_min, r_min_dot = least_peak_ratio(a, a_dot, Z, Z_dot, limits)[:2]
    if r_min <= 1.0:
        return _clamped(null, a, a_dot, Z, Z_dot, limits, 1.0, 0.0, every_joint=True)
    within = _clamped(null, a, a_dot, Z, Z_dot, limits, 1.0, 0.0, every_joint=False)
    if r_min >= 1.0 + margin:
        return within
    every = _clamped(null, a, a_dot, Z, Z_dot, limits, 2.0 * r_min - 1.0, 2.0 * r_min_dot, every_joint=True)
    x = (r_min - 1.0) / margin
    beta, beta_dot = smoothstep(x), smoothstep_slope(x) * r_min_dot / margin
    return ClampedNullReference(
        every.v_r + beta * (within.v_r - every.v_r),
        every.vdot_r + beta * (within.vdot_r - every.vdot_r) + beta_dot * (within.v_r - every.v_r),
        (every.bounded and beta < 1.0) or (within.bounded and beta > 0.0))


def excess_speed_bound(a_i: float, a_i_dot: float, bound: float, bound_dot: float) -> tuple[float, float]:
    """(B, B_dot): the speed bound (rad/s) of limit_null_reference's second rule for a joint whose task part a_i
    (rad/s, rate a_i_dot) may exceed its ``bound`` (rad/s, rate ``bound_dot``): the bound itself while |a_i| <=
    bound, else 2 |a_i| - bound, which holds |a_i| (v = 0 is allowed) and meets the bound at |a_i| = bound
    (continuous in a_i). Its excess over |a_i| also keeps the interval's near end at (|a_i| - bound) / |Z_i|, so a
    joint that the self-motion hardly moves (Z_i -> 0) bounds nothing, as at Z_i = 0."""
    if abs(a_i) <= bound:
        return bound, bound_dot
    sign = 1.0 if a_i > 0.0 else -1.0
    return 2.0 * abs(a_i) - bound, 2.0 * sign * a_i_dot - bound_dot


def _clamped(null: NullReference, a, a_dot, Z, Z_dot, limits, r: float, r_dot: float,
             every_joint: bool) -> ClampedNullReference:
    """``null`` clamped into the intersection of the joints' intervals {v: |a_i + Z_i v| <= B_i} over every joint
    with Z_i != 0 (see limit_null_reference): B_i = r L_i, or (``every_joint`` False) for a joint whose task part
    exceeds r L_i, B_i = excess_speed_bound (its interval then holds 0, as the others' do)."""
    lo, lo_dot, hi, hi_dot = -math.inf, 0.0, math.inf, 0.0
    for i in range(len(Z)):
        if abs(Z[i]) < 1e-9:
            continue
        bound, bound_dot = r * limits[i], r_dot * limits[i]
        if not every_joint:
            bound, bound_dot = excess_speed_bound(float(a[i]), float(a_dot[i]), bound, bound_dot)
        b1, b2 = (-bound - a[i]) / Z[i], (bound - a[i]) / Z[i]
        d1 = -(a_dot[i] + b1 * Z_dot[i] + bound_dot) / Z[i]
        d2 = -(a_dot[i] + b2 * Z_dot[i] - bound_dot) / Z[i]
        if Z[i] < 0.0:
            b1, b2, d1, d2 = b2, b1, d2, d1
        if b1 > lo:
            lo, lo_dot = b1, d1
        if b2 < hi:
            hi, hi_dot = b2, d2
    if null.v_r < lo:
        return ClampedNullReference(lo, lo_dot, True)
    if null.v_r > hi:
        return ClampedNullReference(hi, hi_dot, True)
    return ClampedNullReference(null.v_r, null.vdot_r, False)


def least_peak_ratio(a: np.ndarray, a_dot: np.ndarray, Z: np.ndarray, Z_dot: np.ndarray,
                     limits: np.ndarray) -> tuple[float, float, float]:
    """(r_min, its rate, the v that attains it): the least largest ratio max_i |a_i + Z_i v| / L_i over the joints
    with Z_i != 0 that a self-motion v leaves (a, a_dot: the task part of the joint motion and its rate, rad/s
    and rad/s^2; limits L in rad/s). With c_i = -a_i / Z_i (the v that stops joint i) and w_i = L_i / |Z_i|, joint
    i keeps its ratio <= r on [c_i - r w_i, c_i + r w_i]; intervals on a line meet when every two do, so r_min =
    max over pairs (c_i - c_k) / (w_i + w_k) (>= 0), attained at v = (c_i w_k + c_k w_i) / (w_i + w_k) of the
    binding pair (exact; v = c_i when no pair binds). The rate follows from c_i' = -(a_dot_i + c_i Z_dot_i) / Z_i
    and w_i' = -w_i Z_dot_i / Z_i."""
    best, pair = 0.0, None
    moving = [i for i in range(len(Z)) if abs(Z[i]) >= 1e-9]
    for i in moving:
        for k in moving:
            if k != i:
                r = (-a[i] / Z[i] + a[k] / Z[k]) / (limits[i] / abs(Z[i]) + limits[k] / abs(Z[k]))
                if r > best:
                    best, pair = r, (i, k)
    if pair is None:
        return 0.0, 0.0, (-float(a[moving[0]]) / float(Z[moving[0]]) if moving else 0.0)
    i, k = pair
    c_i, c_k = -a[i] / Z[i], -a[k] / Z[k]
    w_i, w_k = limits[i] / abs(Z[i]), limits[k] / abs(Z[k])
    c_i_dot, c_k_dot = -(a_dot[i] + c_i * Z_dot[i]) / Z[i], -(a_dot[k] + c_k * Z_dot[k]) / Z[k]
    w_i_dot, w_k_dot = -w_i * Z_dot[i] / Z[i], -w_k * Z_dot[k] / Z[k]
    width = w_i + w_k
    rate = ((c_i_dot - c_k_dot) * width - (c_i - c_k) * (w_i_dot + w_k_dot)) / (width * width)
    return float(best), float(rate), float((c_i * w_k + c_k * w_i) / width)


def unavoidable_joint_speed(a: np.ndarray, Z: np.ndarray, j: int, limits: np.ndarray) -> float:
    """The smallest abs(qdot_j) (rad/s) that the self-motion can leave while every joint stays within
    ``limits`` (rad/s): min over v of abs(a_j + Z_j v) subject to abs(a_i + Z_i v) <= limits_i, where
    a = Jbar xdot (7, rad/s) is the joint motion a task velocity xdot asks without self-motion. The feasible
    v form the interval of :func:`limit_null_reference` (without its margin), so the optimum is v = -a_j / Z_j
    clamped into it; where no v keeps every joint within the limits, the joints whose task part alone exceeds its
    limit bound it only by null_clamp.excess_speed_bound (as in the clamp). 0 where the null space can
    hold joint j still; abs(a_j) where Z_j = 0 (it cannot move the joint at all)."""
    if abs(Z[j]) < 1e-12:
        return abs(float(a[j]))
    hold = NullReference(-float(a[j]) / float(Z[j]), 0.0)
    zero = np.zeros(len(Z))
    v = limit_null_reference(hold, a, zero, Z, zero, limits, margin=0.0).v_r
    return abs(float(a[j]) + float(Z[j]) * v)
