"""Compiled kernel of the law (docs/method.md (References and sliding vector), (paper 15)-(paper 18)): law_step and
its parts, the numpy functions of drake_afc.math.adaptive_law, control_law and null_clamp with the same formulas.

Part of the compiled law (drake_afc.math.compiled_law: the kernels' entry points and their compilation)."""

from __future__ import annotations

import math
import typing

import numpy as np
from numba import njit

from drake_afc.math.adaptive_law import JOINT2
from drake_afc.math.compiled_layout import (
    _CONSEQUENTS_PER_RULE,
    _D_A,
    _D_ALPHA,
    _D_QUAT,
    _D_V,
    _D_W,
    _JOINT_LIMITS,
    _N0,
    _N2,
    _n2_min_abs_z,
    OUT_E,
    OUT_ETA,
    OUT_E_DOT,
    OUT_NUDOT_R,
    OUT_NU_R,
    OUT_R_E,
    OUT_S,
    OUT_U,
    _O_A,
    _O_BTV,
    _O_BTX,
    _O_GV,
    _O_GX,
    _PREMISE_TIME,
    _P_DAMPING,
    _P_GOVERNED,
    _P_J2GAIN,
    _P_J2REF,
    _P_JLGAIN,
    _P_LAYER_WEIGHTS,
    _P_LIMIT_MARGIN,
    _P_NULL_MODE,
    _P_PHI,
    _P_PREMISE_KIND,
    _P_POSTURE,
    _P_QMAX,
    _P_QMIN,
    _P_QREF,
    _P_RATE_FLOOR,
    _P_RATE_LIMIT,
    _P_ROBUST_SHAPE,
    _P_SLOPE,
    _P_SPEED_BAND,
    _P_SPEED_LIMITS,
    _P_SPEED_WEIGHTS,
    _SAT,
    STATUS_FORCE_NOT_FINITE,
    STATUS_OK,
    STATUS_PREMISE_NOT_FINITE,
    _TANH,
)
from drake_afc.math.compiled_linalg import _rate_limited_damping_force

# ---------------------------------------------------------------------------------------------------------
# The law (docs/method.md (References and sliding vector), (paper 15)-(paper 18))
# ---------------------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _quaternion_from_rotation(R, out):
    """Unit quaternion (w, x, y, z), w >= 0, of R (Shepperd; drake_afc.math.task_state.quaternion_wxyz_from_rotation)."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    k, best = 0, trace
    if R[0, 0] > best:
        k, best = 1, R[0, 0]
    if R[1, 1] > best:
        k, best = 2, R[1, 1]
    if R[2, 2] > best:
        k = 3
    if k == 0:
        w = 0.5 * math.sqrt(1.0 + trace)
        f = 0.25 / w
        out[0], out[1], out[2], out[3] = w, (R[2, 1] - R[1, 2]) * f, (R[0, 2] - R[2, 0]) * f, (R[1, 0] - R[0, 1]) * f
    elif k == 1:
        x = 0.5 * math.sqrt(1.0 + 2.0 * R[0, 0] - trace)
        f = 0.25 / x
        out[0], out[1], out[2], out[3] = (R[2, 1] - R[1, 2]) * f, x, (R[0, 1] + R[1, 0]) * f, (R[0, 2] + R[2, 0]) * f
    elif k == 2:
        y = 0.5 * math.sqrt(1.0 + 2.0 * R[1, 1] - trace)
        f = 0.25 / y
        out[0], out[1], out[2], out[3] = (R[0, 2] - R[2, 0]) * f, (R[0, 1] + R[1, 0]) * f, y, (R[1, 2] + R[2, 1]) * f
    else:
        z = 0.5 * math.sqrt(1.0 + 2.0 * R[2, 2] - trace)
        f = 0.25 / z
        out[0], out[1], out[2], out[3] = (R[1, 0] - R[0, 1]) * f, (R[0, 2] + R[2, 0]) * f, (R[1, 2] + R[2, 1]) * f, z
    if out[0] < 0.0:
        for i in range(4):
            out[i] = -out[i]


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _rotation_from_quaternion(w, x, y, z, R):
    """R of a (not necessarily unit) quaternion (drake_afc.math.task_state.rotation_from_quaternion_wxyz)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _task_reference(position, rotation, task_velocity, desired, params, out):
    """adaptive_law.task_reference into ``out``: e, e_dot, R_e, eta, xdot_r (nu_r[:6]), xddot_r (nudot_r[:6]),
    s_x (s[:6]). ``desired`` is the 19-vector of drake_afc.math.task_state."""
    R_d = np.empty((3, 3))
    _rotation_from_quaternion(desired[_D_QUAT], desired[_D_QUAT + 1], desired[_D_QUAT + 2], desired[_D_QUAT + 3],
                              R_d)
    R_e = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R_e[i, j] = rotation[i, 0] * R_d[j, 0] + rotation[i, 1] * R_d[j, 1] + rotation[i, 2] * R_d[j, 2]
            out[OUT_R_E + 3 * i + j] = R_e[i, j]
    quat = np.empty(4)
    _quaternion_from_rotation(R_e, quat)
    eta = quat[0]
    out[OUT_ETA] = eta
    w_d = np.empty(3)  # R_e w_d (the desired angular velocity in the current frame)
    alpha_d = np.empty(3)  # R_e wdot_d
    for i in range(3):
        w_d[i] = R_e[i, 0] * desired[_D_W] + R_e[i, 1] * desired[_D_W + 1] + R_e[i, 2] * desired[_D_W + 2]
        alpha_d[i] = (R_e[i, 0] * desired[_D_ALPHA] + R_e[i, 1] * desired[_D_ALPHA + 1]
                      + R_e[i, 2] * desired[_D_ALPHA + 2])
    w_e = np.empty(3)
    for i in range(3):
        w_e[i] = task_velocity[3 + i] - w_d[i]
    e_o = quat[1:]
    w = task_velocity[3:]
    for i in range(3):
        a, b = (i + 1) % 3, (i + 2) % 3
        lam_p, lam_o = params[_P_SLOPE + i], params[_P_SLOPE + 3 + i]
        e_p = position[i] - desired[i]
        edot_p = task_velocity[i] - desired[_D_V + i]
        edot_o = 0.5 * (eta * w_e[i] - (e_o[a] * w_e[b] - e_o[b] * w_e[a]))
        out[OUT_E + i], out[OUT_E + 3 + i] = e_p, e_o[i]
        out[OUT_E_DOT + i], out[OUT_E_DOT + 3 + i] = edot_p, edot_o
        out[OUT_NU_R + i] = desired[_D_V + i] - lam_p * e_p
        out[OUT_NU_R + 3 + i] = w_d[i] - lam_o * e_o[i]
        out[OUT_NUDOT_R + i] = desired[_D_A + i] - lam_p * edot_p
        out[OUT_NUDOT_R + 3 + i] = (w[a] * w_d[b] - w[b] * w_d[a]) + alpha_d[i] - lam_o * edot_o
    for i in range(6):
        out[OUT_S + i] = task_velocity[i] - out[OUT_NU_R + i]


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _null_reference(mode, q, qdot, Z, Z_bar, J_bar, Z_dot, Z_bar_dot, J_bar_row_dot, lambda_v, beta, beta_dot,
                    params, out, speed_weighted, v_sw, vdot_sw):
    """(v_r, vdot_r) of adaptive_law's N1, N2 (blended from N1, or with ``speed_weighted`` from the
    speed-weighted (v_sw, vdot_sw), while beta < 1) or joint-limit reference; 0 for N0. Reads xdot_r, xddot_r
    from ``out``."""
    if mode == _N0:
        return 0.0, 0.0
    if mode == _JOINT_LIMITS:  # joint limits (Liegeois), adaptive_law.null_reference_joint_limits
        scale = -params[_P_JLGAIN] / lambda_v
        g_z = 0.0
        g_zdot = 0.0
        h_z = 0.0
        for i in range(7):
            q_min, q_max = params[_P_QMIN + i], params[_P_QMAX + i]
            curvature = 1.0 / (7 * (q_max - q_min) ** 2)
            gradient = curvature * (q[i] - 0.5 * (q_min + q_max))
            g_z += Z[i] * gradient
            g_zdot += Z_dot[i] * gradient
            h_z += Z[i] * (curvature * qdot[i])
        return scale * g_z, scale * (g_zdot + h_z)
    # N1: v_r = Zbar w, vdot_r = Zbar_dot w + Zbar wdot, w = -lambda_q (q - q_ref), wdot = -lambda_q qdot
    v1 = 0.0
    a = 0.0
    b = 0.0
    for i in range(7):
        gain = params[_P_POSTURE + i]
        w = -gain * (q[i] - params[_P_QREF + i])
        v1 += Z_bar[i] * w
        a += Z_bar_dot[i] * w
        b += Z_bar[i] * (-gain * qdot[i])
    vdot1 = a + b
    if speed_weighted:
        v1, vdot1 = v_sw, vdot_sw
    if mode == 2 or beta == 0.0:
        return v1, vdot1
    # N2: qdot_j -> -lambda_2 (q_j - q_j,ref) at s = 0, damped division by Z_j below min |Z_j|
    j = JOINT2
    num = 0.0
    num_dot_a = 0.0
    num_dot_b = 0.0
    for c in range(6):
        num += J_bar[j, c] * out[OUT_NU_R + c]
        num_dot_a += J_bar_row_dot[c] * out[OUT_NU_R + c]
        num_dot_b += J_bar[j, c] * out[OUT_NUDOT_R + c]
    gain2 = params[_P_J2GAIN]
    num += gain2 * (q[j] - params[_P_J2REF])
    num_dot = (num_dot_a + num_dot_b) + gain2 * qdot[j]
    Z_j, Z_j_dot = Z[j], Z_dot[j]
    min_abs_z = _n2_min_abs_z(num, params)
    if abs(Z_j) >= min_abs_z:
        inverse, inverse_rate = 1.0 / Z_j, -1.0 / (Z_j * Z_j)
    else:  # damped division below min |Z_j| (adaptive_law.null_reference_n2)
        inverse, inverse_rate = Z_j / (min_abs_z * min_abs_z), 1.0 / (min_abs_z * min_abs_z)
    v2 = -num * inverse
    vdot2 = -num_dot * inverse - num * inverse_rate * Z_j_dot
    if beta >= 1.0:
        return v2, vdot2
    return ((1.0 - beta) * v1 + beta * v2,
            (1.0 - beta) * vdot1 + beta * vdot2 + beta_dot * (v2 - v1))


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _task_part(i, J_bar, J_bar_hi, J_bar_lo, rate_scale, out):
    """(a_i, a_dot_i): joint i's motion a = Jbar xdot_r and its rate Jbar_dot xdot_r + Jbar xddot_r (Jbar_dot a
    finite difference of the Jbar's, as the null rates). Reads xdot_r, xddot_r from ``out``."""
    a = 0.0
    a_dot = 0.0
    for c in range(6):
        a += J_bar[i, c] * out[OUT_NU_R + c]
        a_dot += ((J_bar_hi[i, c] - J_bar_lo[i, c]) * rate_scale * out[OUT_NU_R + c]
                  + J_bar[i, c] * out[OUT_NUDOT_R + c])
    return a, a_dot


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _speed_weighted_null_reference(Z, Z_dot, J_bar, J_bar_hi, J_bar_lo, rate_scale, params, out):
    """adaptive_law.null_reference_speed_weighted with a = Jbar xdot_r, a_dot = Jbar_dot xdot_r + Jbar xddot_r
    (Jbar_dot a finite difference, as the null rates). Reads xdot_r, xddot_r from ``out``."""
    numerator = 0.0
    numerator_dot = 0.0
    denominator = 0.0
    denominator_dot = 0.0
    for i in range(7):
        w = params[_P_SPEED_WEIGHTS + i]
        a, a_dot = _task_part(i, J_bar, J_bar_hi, J_bar_lo, rate_scale, out)
        numerator += w * Z[i] * a
        numerator_dot += w * (a_dot * Z[i] + a * Z_dot[i])
        denominator += w * Z[i] * Z[i]
        denominator_dot += 2.0 * w * Z[i] * Z_dot[i]
    return (-numerator / denominator,
            -(numerator_dot * denominator - numerator * denominator_dot) / (denominator * denominator))


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _n2_moving_target_term(q, Z, J_bar, v_r, params, out):
    """adaptive_law.n2_moving_target_term at the final null reference v_r (reads xdot_r from ``out``)."""
    j = JOINT2
    gain2 = params[_P_J2GAIN]
    target_rate = Z[j] * v_r + gain2 * (q[j] - params[_P_J2REF])
    num = gain2 * (q[j] - params[_P_J2REF])  # N2's numerator, for the sampled law's z
    for c in range(6):
        target_rate += J_bar[j, c] * out[OUT_NU_R + c]
        num += J_bar[j, c] * out[OUT_NU_R + c]
    Z_j = Z[j]
    min_abs_z = _n2_min_abs_z(num, params)
    inverse = 1.0 / Z_j if abs(Z_j) >= min_abs_z else Z_j / (min_abs_z * min_abs_z)
    return gain2 * target_rate * inverse


@njit(cache=True, error_model="numpy")
def _limit_null_reference(v_r, vdot_r, Z, Z_dot, J_bar, J_bar_hi, J_bar_lo, rate_scale, limits, margin, out):
    """null_clamp.limit_null_reference with its ``margin``: (v_r, vdot_r) clamped so that Jbar xdot_r +
    Z v_r stays within +-limits where a self-motion can do it, else the joints beyond their limit left to the
    governor (blended over r_min in [1, 1 + margin]), with a = Jbar xdot_r and a_dot = Jbar_dot xdot_r + Jbar
    xddot_r (Jbar_dot a finite difference of the Jbar's, as the null rates). Reads xdot_r, xddot_r from ``out``.
    Returns (v_r, vdot_r, bounded): ``bounded`` as null_clamp.ClampedNullReference's."""
    a = np.empty(7)
    a_dot = np.empty(7)
    for i in range(7):
        a[i], a_dot[i] = _task_part(i, J_bar, J_bar_hi, J_bar_lo, rate_scale, out)
    r_min, r_min_dot = _least_peak_ratio(a, a_dot, Z, Z_dot, limits)
    if r_min <= 1.0:
        return _clamped(v_r, vdot_r, a, a_dot, Z, Z_dot, limits, 1.0, 0.0, True)
    within_v, within_vdot, within_bounded = _clamped(v_r, vdot_r, a, a_dot, Z, Z_dot, limits, 1.0, 0.0, False)
    if r_min >= 1.0 + margin:
        return within_v, within_vdot, within_bounded
    every_v, every_vdot, every_bounded = _clamped(v_r, vdot_r, a, a_dot, Z, Z_dot, limits, 2.0 * r_min - 1.0,
                                                  2.0 * r_min_dot, True)
    x = (r_min - 1.0) / margin
    beta, beta_dot = x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x) * r_min_dot / margin
    return (every_v + beta * (within_v - every_v),
            every_vdot + beta * (within_vdot - every_vdot) + beta_dot * (within_v - every_v),
            (every_bounded and beta < 1.0) or (within_bounded and beta > 0.0))


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _clamped(v_r, vdot_r, a, a_dot, Z, Z_dot, limits, r, r_dot, every_joint):
    """null_clamp._clamped: (v_r, vdot_r) clamped into the joints' intervals at r times the limits (with
    ``every_joint`` False, a joint whose task part exceeds them at null_clamp.excess_speed_bound)."""
    lo, lo_dot, hi, hi_dot = -math.inf, 0.0, math.inf, 0.0
    for i in range(7):
        if abs(Z[i]) < 1e-9:
            continue
        bound = r * limits[i]
        bound_dot = r_dot * limits[i]
        if not every_joint and abs(a[i]) > bound:
            sign = 1.0 if a[i] > 0.0 else -1.0
            bound, bound_dot = 2.0 * abs(a[i]) - bound, 2.0 * sign * a_dot[i] - bound_dot
        b1 = (-bound - a[i]) / Z[i]
        b2 = (bound - a[i]) / Z[i]
        d1 = -(a_dot[i] + b1 * Z_dot[i] + bound_dot) / Z[i]
        d2 = -(a_dot[i] + b2 * Z_dot[i] - bound_dot) / Z[i]
        if Z[i] < 0.0:
            b1, b2, d1, d2 = b2, b1, d2, d1
        if b1 > lo:
            lo, lo_dot = b1, d1
        if b2 < hi:
            hi, hi_dot = b2, d2
    if v_r < lo:
        return lo, lo_dot, True
    if v_r > hi:
        return hi, hi_dot, True
    return v_r, vdot_r, False


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _least_peak_ratio(a, a_dot, Z, Z_dot, limits):
    """null_clamp.least_peak_ratio (the same pair search, in the same order)."""
    best = 0.0
    pi = pk = -1
    for i in range(7):
        if abs(Z[i]) < 1e-9:
            continue
        for k in range(7):
            if k == i or abs(Z[k]) < 1e-9:
                continue
            r = (-a[i] / Z[i] + a[k] / Z[k]) / (limits[i] / abs(Z[i]) + limits[k] / abs(Z[k]))
            if r > best:
                best, pi, pk = r, i, k
    if pi < 0:
        return 0.0, 0.0
    c_i, c_k = -a[pi] / Z[pi], -a[pk] / Z[pk]
    w_i, w_k = limits[pi] / abs(Z[pi]), limits[pk] / abs(Z[pk])
    c_i_dot, c_k_dot = -(a_dot[pi] + c_i * Z_dot[pi]) / Z[pi], -(a_dot[pk] + c_k * Z_dot[pk]) / Z[pk]
    w_i_dot, w_k_dot = -w_i * Z_dot[pi] / Z[pi], -w_k * Z_dot[pk] / Z[pk]
    width = w_i + w_k
    return best, ((c_i_dot - c_k_dot) * width - (c_i - c_k) * (w_i_dot + w_k_dot)) / (width * width)


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _numpy_sum(a, start, n):
    """a[start] + ... + a[start + n - 1] (n >= 1) in the order of numpy's add.reduce (the first element, then
    the pairwise sum of the rest, whose first block of 8 is summed as a tree), so that the firing strengths
    match GaussianRuleBase's to the last bit for n <= 129."""
    res = a[start]
    m = n - 1
    if m < 8:
        for i in range(1, n):
            res += a[start + i]
        return res
    b = start + 1
    r = np.empty(8)
    for k in range(8):
        r[k] = a[b + k]
    i = 8
    while i < m - (m % 8):
        for k in range(8):
            r[k] += a[b + i + k]
        i += 8
    tail = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < m:
        tail += a[b + i]
        i += 1
    return res + tail


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _firing_strengths(u, centres, inv_widths, phi, scratch):
    """Normalised Gaussian firing strengths (paper 15) in the log domain (fuzzy.GaussianRuleBase.firing_strengths)
    into ``phi``. Returns the smallest squared distance (not finite: u not finite, or too far from every
    centre). ``scratch`` holds at least p entries."""
    R, p = centres.shape
    m = np.inf
    for l in range(R):
        for i in range(p):
            d = (u[i] - centres[l, i]) * inv_widths[l, i]
            scratch[i] = d * d
        a = _numpy_sum(scratch, 0, p)
        phi[l] = a
        if a < m:
            m = a
    if not math.isfinite(m):
        return m
    for l in range(R):
        phi[l] = math.exp(m - phi[l])
    total = _numpy_sum(phi, 0, R)
    for l in range(R):
        phi[l] /= total
    return m


class LawKinematics(typing.NamedTuple):
    """What law_step reads of the projector's decomposition at (q, qdot): the fields of these names of
    drake_afc.math.decomposition.Decomposition (W, E, task rows [v; w])."""

    q: np.ndarray  # 7, rad
    qdot: np.ndarray  # 7, rad/s
    position: np.ndarray  # 3, p_WE (m)
    rotation: np.ndarray  # 3x3, R_WE
    task_velocity: np.ndarray  # 6, J qdot
    null_velocity: float  # Zbar qdot
    Z: np.ndarray  # 7, the null basis
    Z_bar: np.ndarray  # 7
    J_bar: np.ndarray  # 7x6, M^-1 J^T Lambda_x
    Lambda_v: float  # Z M Z^T
    Lambda_x: np.ndarray  # 6x6, C order: the task inertia the damping rate limit uses
    manipulability: float  # where the reference speed governor applies


class NullSpaceDifferences(typing.NamedTuple):
    """The null-space rates along qdot as finite differences (NullSpaceRates.rates): Zdot = (Z_hi - Z_lo) *
    rate_scale, etc.: forward, hi at q + h qdot, lo at q, rate_scale = 1/h; central, hi/lo at q +- h qdot, rate_scale =
    1/2h (law_step reads only the joint-2 rows of the Jbar's)."""

    Z_hi: np.ndarray
    Z_bar_hi: np.ndarray
    J_bar_hi: np.ndarray
    Z_lo: np.ndarray
    Z_bar_lo: np.ndarray
    J_bar_lo: np.ndarray
    rate_scale: float  # 1/s


class RuleBases(typing.NamedTuple):
    """The premise's two Gaussian rule bases as law_step evaluates them (PremiseKind.TIME: a on u = t, b = a;
    TUBE: a on q, b on [q; qdot]): centres (R x n) and inverse widths (R x n) of each."""

    centres_a: np.ndarray
    inv_widths_a: np.ndarray
    centres_b: np.ndarray
    inv_widths_b: np.ndarray


@njit(cache=True, error_model="numpy")
def law_step(t, kinematics, differences, desired, wrench, use_wrench, x, beta, beta_dot, params, rules, phis, out):
    """One evaluation of the adaptive law into ``out`` (layout OUTPUT) and ``phis`` (2 x R: the rule bases' firing
    strengths; row 0 drives A_t, G_x, G_v; row 1 B_tx, B_tv). Returns a STATUS_* code.

    Inputs: time t (s), the projector's decomposition (:class:`LawKinematics`), the null-space rates along qdot
    (:class:`NullSpaceDifferences`), the desired state (19), the measured wrench [N; N m] (used when
    ``use_wrench`` and finite), the adaptive state x, ``beta``/``beta_dot`` the N2 activation, the premise's
    :class:`RuleBases`. ``params`` (layout PARAMETERS, pack_parameters): the law's constants, among them its null
    mode (adaptive_law.NullMode), robust shape (adaptive_law.RobustShape), premise kind (PremiseKind) and, when
    governed, the governor's speed limits (rad/s, the fraction applied), applied fully below the first
    manipulability of its band and blended out up to the second.
    """
    q, qdot, position, rotation = kinematics.q, kinematics.qdot, kinematics.position, kinematics.rotation
    task_velocity, null_velocity = kinematics.task_velocity, kinematics.null_velocity
    Z, Z_bar, J_bar, lambda_v = kinematics.Z, kinematics.Z_bar, kinematics.J_bar, kinematics.Lambda_v
    Lambda_x, manipulability = kinematics.Lambda_x, kinematics.manipulability
    Z_hi, Z_bar_hi, J_bar_hi = differences.Z_hi, differences.Z_bar_hi, differences.J_bar_hi
    Z_lo, Z_bar_lo, J_bar_lo = differences.Z_lo, differences.Z_bar_lo, differences.J_bar_lo
    rate_scale = differences.rate_scale
    centres_a, inv_widths_a = rules.centres_a, rules.inv_widths_a
    centres_b, inv_widths_b = rules.centres_b, rules.inv_widths_b
    null_mode = int(params[_P_NULL_MODE])
    robust_shape = int(params[_P_ROBUST_SHAPE])
    premise_kind = int(params[_P_PREMISE_KIND])
    governed = params[_P_GOVERNED] > 0.5
    speed_limits = params[_P_SPEED_LIMITS:_P_SPEED_LIMITS + 7]
    band_full, band_off = params[_P_SPEED_BAND], params[_P_SPEED_BAND + 1]
    _task_reference(position, rotation, task_velocity, desired, params, out)
    # null-space rates along qdot (finite differences, NullSpaceRates.rates)
    Z_dot = np.empty(7)
    Z_bar_dot = np.empty(7)
    J_bar_row_dot = np.empty(6)
    for i in range(7):
        Z_dot[i] = (Z_hi[i] - Z_lo[i]) * rate_scale
        Z_bar_dot[i] = (Z_bar_hi[i] - Z_bar_lo[i]) * rate_scale
    for c in range(6):
        J_bar_row_dot[c] = (J_bar_hi[JOINT2, c] - J_bar_lo[JOINT2, c]) * rate_scale
    speed_weighted = null_mode == _N2 and params[_P_SPEED_WEIGHTS] > 0.0 and beta < 1.0
    v_sw = vdot_sw = 0.0
    if speed_weighted:
        v_sw, vdot_sw = _speed_weighted_null_reference(Z, Z_dot, J_bar, J_bar_hi, J_bar_lo, rate_scale, params, out)
    v_r, vdot_r = _null_reference(null_mode, q, qdot, Z, Z_bar, J_bar, Z_dot, Z_bar_dot, J_bar_row_dot, lambda_v,
                                  beta, beta_dot, params, out, speed_weighted, v_sw, vdot_sw)
    limited = False
    if governed and null_mode == _N2 and (beta > 0.0 or speed_weighted):  # ControlLaw.references: limit-aware
        v_r, vdot_r, limited = _limit_null_reference(v_r, vdot_r, Z, Z_dot, J_bar, J_bar_hi, J_bar_lo, rate_scale,
                                                     speed_limits, params[_P_LIMIT_MARGIN], out)
    if null_mode == _N2 and beta > 0.0 and params[_P_J2GAIN] > 0.0 and not limited:
        vdot_r += beta * _n2_moving_target_term(q, Z, J_bar, v_r, params, out)
    out[OUT_NU_R + 6] = v_r
    out[OUT_NUDOT_R + 6] = vdot_r
    if governed and manipulability < band_off:  # the reference speed governor (ControlLaw.references)
        ratio = 0.0
        for i in range(7):
            qdot_r = Z[i] * v_r
            for c in range(6):
                qdot_r += J_bar[i, c] * out[OUT_NU_R + c]
            ratio = max(ratio, abs(qdot_r) / speed_limits[i])
        if ratio > 1.0:
            weight = 1.0
            if manipulability > band_full:
                u_band = (band_off - manipulability) / (band_off - band_full)
                weight = u_band * u_band * (3.0 - 2.0 * u_band)
            scale = 1.0 - weight * (1.0 - 1.0 / ratio)
            for i in range(7):
                out[OUT_NU_R + i] *= scale
                out[OUT_NUDOT_R + i] *= scale
            for i in range(6):
                out[OUT_S + i] = task_velocity[i] - out[OUT_NU_R + i]
            v_r = out[OUT_NU_R + 6]
    out[OUT_S + 6] = null_velocity - v_r

    # firing strengths of the premise
    R = phis.shape[1]
    phi_a = phis[0]
    phi_b = phis[1]
    scratch = np.empty(max(centres_a.shape[1], centres_b.shape[1]))
    if premise_kind == _PREMISE_TIME:
        u_t = np.empty(1)
        u_t[0] = t
        if not math.isfinite(_firing_strengths(u_t, centres_a, inv_widths_a, phi_a, scratch)):
            return STATUS_PREMISE_NOT_FINITE
        for l in range(R):
            phi_b[l] = phi_a[l]
    else:
        if not math.isfinite(_firing_strengths(q, centres_a, inv_widths_a, phi_a, scratch)):
            return STATUS_PREMISE_NOT_FINITE
        u_x = np.empty(14)
        for i in range(7):
            u_x[i] = q[i]
            u_x[7 + i] = qdot[i]
        if not math.isfinite(_firing_strengths(u_x, centres_b, inv_widths_b, phi_b, scratch)):
            return STATUS_PREMISE_NOT_FINITE

    # fuzzy estimates times their regressors: A_t nudot_r + B_tx xdot_r + B_tv v_r + [G_x; G_v]
    o_btx = _O_BTX * R
    o_btv = _O_BTV * R
    o_gx = _O_GX * R
    o_gv = _O_GV * R
    o_a = _O_A * R
    o_delta = _CONSEQUENTS_PER_RULE * R
    finite = True
    rate_limit = params[_P_RATE_LIMIT]
    rate_floor = params[_P_RATE_FLOOR]
    for i in range(7):
        ff = 0.0
        for j in range(7):
            a_ij = 0.0
            base = o_a + (i * 7 + j) * R
            for l in range(R):
                a_ij += x[base + l] * phi_a[l]
            ff += a_ij * out[OUT_NUDOT_R + j]
        bx = 0.0
        for j in range(6):
            b_ij = 0.0
            base = o_btx + (i * 6 + j) * R
            for l in range(R):
                b_ij += x[base + l] * phi_b[l]
            bx += b_ij * out[OUT_NU_R + j]
        ff += bx
        b_iv = 0.0
        base = o_btv + i * R
        for l in range(R):
            b_iv += x[base + l] * phi_b[l]
        ff += b_iv * v_r
        g_i = 0.0
        base = o_gx + i * R if i < 6 else o_gv
        for l in range(R):
            g_i += x[base + l] * phi_a[l]
        ff += g_i
        if rate_limit > 0.0 and i < 6:
            out[OUT_U + i] = ff  # the damping force follows, from all six rows of s
        else:
            out[OUT_U + i] = ff - params[_P_DAMPING + i] * out[OUT_S + i]
    if rate_limit > 0.0:
        force = np.empty(6)
        if not _rate_limited_damping_force(params[_P_DAMPING:_P_DAMPING + 6], rate_limit, rate_floor, Lambda_x,
                                           out[OUT_S:OUT_S + 6], force):
            return STATUS_FORCE_NOT_FINITE
        for i in range(6):
            out[OUT_U + i] -= force[i]
    elif rate_floor > 0.0:  # no series damper: K s + d_min Lambda_x s (adaptive_law.bounded_rate_task_damping)
        for i in range(6):
            v = 0.0
            for j in range(6):
                v += 0.5 * (Lambda_x[i, j] + Lambda_x[j, i]) * out[OUT_S + j]
            out[OUT_U + i] -= rate_floor * v
    if use_wrench:
        ok = True
        for i in range(6):
            if not math.isfinite(wrench[i]):
                ok = False  # a sensor dropout: no measurement, the -F_ext term is dropped (adaptive_law.control_force)
        if ok:
            for i in range(6):
                out[OUT_U + i] -= wrench[i]
    for i in range(7):
        s_i = out[OUT_S + i]
        delta_i = x[o_delta + i]
        phi_i = max(params[_P_PHI], params[_P_LAYER_WEIGHTS + i] * delta_i)  # adaptive_law.tick_boundary_layer
        if robust_shape == _TANH:
            switching = math.tanh(s_i / phi_i)
        elif robust_shape == _SAT:
            switching = min(max(s_i / phi_i, -1.0), 1.0)
        else:
            switching = 1.0 if s_i > 0.0 else (-1.0 if s_i < 0.0 else 0.0)
        out[OUT_U + i] += -delta_i * switching
        if not math.isfinite(out[OUT_U + i]):
            finite = False
    return STATUS_OK if finite else STATUS_FORCE_NOT_FINITE
