"""Compiled (numba) kernels of the adaptive controller's hot path: Theorem 1 fused into a few calls.

The numpy functions of drake_afc.math.adaptive_law, drake_afc.math.fuzzy and drake_afc.math.decomposition are the reference
(tested one by one against independent formulas); the kernels here compute the same numbers with the same
formulas, fused so that one controller step (output + derivatives, R = 9) costs a few microseconds of
arithmetic instead of ~200 us of numpy calls on 7-vectors. ``tests/test_compiled_law.py`` compares both paths.

Kernels (all write into caller-owned buffers; none allocates more than small scratch):

* :func:`null_space_values` — Z, Zbar (and Jbar) of the nominal model from Drake's J (rows [w; v]) and M at
  one configuration (drake_afc.math.decomposition's cofactor vector, mass/unit scaling, damped task inertia);
* :func:`decomposition_values` — the projector's decomposition (drake_afc.math.decomposition.decompose) at one state;
* :func:`law_step` — task reference and quaternion error (docs/method.md (References and sliding vector)), the null reference (N0, N1, N2 with its
  activation blend, joint limits) from finite-difference rates, s, the firing strengths of the premise (paper 15),
  the fuzzy estimates, feed-forward, damping, -F_ext and the robust term: [F_x; F_n] of (paper 16)-(paper 18);
* :func:`weight_rates` — the update laws (paper 19)-(paper 20) (sigma-modification, dead zone, leakage, ramp), written
  straight into the derivative (or Euler-step) buffer.

Frames and units as in drake_afc.math.adaptive_law: world frame W, tool point E, task rows [lin; rot], 7-vectors
[F_x (6); F_n (1)]. The controller's state layout is :class:`drake_afc.math.adaptive_law.AdaptiveStateLayout`:
Theta of A_t (7, 7, R), B_tx (7, 6, R), B_tv (7, 1, R), G_x (6, 1, R), G_v (1, 1, R), each C order, then
delta_hat (7).

Compiled on first use with ``cache=True`` (machine code in ``__pycache__``; a fresh environment compiles once,
:func:`compile_kernels`, over two processes). Kernels only other kernels call have no Python wrapper (less to
compile); the two that tests call directly keep theirs. Each kernel compiles under a file lock beside numba's
cache, so that processes starting together (pytest-xdist or Dask workers, or compile_kernels' helper) compile it
once and the others load it, instead of writing the same cache files concurrently.
"""

from __future__ import annotations

import contextlib
import enum
import math
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
from numba import njit

from drake_afc.math.adaptive_law import JOINT2, AdaptiveStateLayout, NullMode, RobustShape
from drake_afc.math.null_clamp import LIMIT_MARGIN
from drake_afc.math.task_state import (
    DESIRED_ANGULAR_ACCELERATION,
    DESIRED_ANGULAR_VELOCITY,
    DESIRED_LINEAR_ACCELERATION,
    DESIRED_LINEAR_VELOCITY,
    DESIRED_QUATERNION,
)

__all__ = [
    "OUT_SIZE", "OUT_U", "OUT_S", "OUT_NU_R", "OUT_NUDOT_R", "OUT_E", "OUT_E_DOT", "OUT_R_E", "OUT_ETA",
    "PARAM_SIZE", "PremiseKind",
    "STATUS_OK", "STATUS_PREMISE_NOT_FINITE", "STATUS_FORCE_NOT_FINITE",
    "DECOMPOSITION_OK", "DECOMPOSITION_SINGULAR", "DECOMPOSITION_NOT_SPD",
    "pack_parameters", "set_joint2_reference", "set_joint2_slope", "set_layer_weights", "null_space_values",
    "decomposition_values",
    "law_step", "weight_rates", "compile_kernels",
    "ensure_compiled",
]

# ---------------------------------------------------------------------------------------------------------
# Buffer layouts (offsets into flat float64 arrays, so that a call passes a few arrays, not dozens)
# ---------------------------------------------------------------------------------------------------------
# law_step's output buffer: [u (7); s (7); nu_r (7); nudot_r (7); e (6); e_dot (6); R_e (9, row-major); eta]
OUT_U, OUT_S, OUT_NU_R, OUT_NUDOT_R, OUT_E, OUT_E_DOT, OUT_R_E, OUT_ETA = 0, 7, 14, 21, 28, 34, 40, 49
OUT_SIZE = 50

# the law's constant parameters: [Lambda (6); K (7); lambda_q (7); q_ref (7); q_min (7); q_max (7);
#  q_2,ref; lambda_2; min |Z_2|; k_jl; boundary layer phi; damping rate limit d_max (0: off);
#  speed weights (7); damping rate floor d_min (0: off); the limit clamp's margin; the boundary layer's weights
#  w (7; phi_i = max(phi, w_i delta_hat_i), adaptive_law.tick_boundary_layer; all 0: phi, the continuous law)]
_P_SLOPE, _P_DAMPING, _P_POSTURE, _P_QREF, _P_QMIN, _P_QMAX = 0, 6, 13, 20, 27, 34
_P_J2REF, _P_J2GAIN, _P_MINZ, _P_JLGAIN, _P_PHI, _P_RATE_LIMIT = 41, 42, 43, 44, 45, 46
_P_SPEED_WEIGHTS = 47  # 7 weights 1 / L^2 of the speed-weighted self-motion before N2; all 0: N1 before N2
_P_RATE_FLOOR = 54
_P_LIMIT_MARGIN = 55  # null_clamp.LIMIT_MARGIN (a parameter: numba's cache does not see other modules' constants)
_P_LAYER_WEIGHTS = 56  # 7, written per tick by set_layer_weights
# h |dZ_2/dxi| / margin, written per tick by set_joint2_slope (adaptive_law.tick_joint2_min_abs_z; 0: the
# continuous law's z)
_P_MINZ_SLOPE = 63
PARAM_SIZE = 64



class PremiseKind(enum.IntEnum):
    """The premise law_step evaluates: TIME, rule base a on u = t (b = a); TUBE, a on q and b on [q; qdot]."""

    TIME = 0
    TUBE = 1


# The kernels compare plain ints (numba constants): the enums' values, named.
_N0, _JOINT_LIMITS, _N2 = int(NullMode.N0), int(NullMode.JOINT_LIMITS), int(NullMode.N2)
_TANH, _SAT = int(RobustShape.TANH), int(RobustShape.SAT)
_PREMISE_TIME = int(PremiseKind.TIME)
# The adaptive state's layout (adaptive_law.AdaptiveStateLayout): estimator k's consequents start at R times
# their start with one rule (each block is (p, q, R) in C order), delta_hat after 105 R.
_RULE1 = AdaptiveStateLayout(1)
_O_A, _O_BTX, _O_BTV, _O_GX, _O_GV = (int(sl.start) for sl in _RULE1.theta_slices)
_CONSEQUENTS_PER_RULE = int(_RULE1.num_consequents)
# desired_task_state offsets (drake_afc.math.task_state)
_D_QUAT, _D_V, _D_W, _D_A, _D_ALPHA = (DESIRED_QUATERNION, DESIRED_LINEAR_VELOCITY, DESIRED_ANGULAR_VELOCITY,
                                      DESIRED_LINEAR_ACCELERATION, DESIRED_ANGULAR_ACCELERATION)
STATUS_OK, STATUS_PREMISE_NOT_FINITE, STATUS_FORCE_NOT_FINITE = 0, 1, 2
_TASK_ROWS_FROM_DRAKE = (3, 4, 5, 0, 1, 2)  # Drake's spatial rows are [w; v], task rows [v; w]


def pack_parameters(sliding_slope, damping, posture_gain, q_ref, q_min, q_max, joint2_reference: float,
                    joint2_gain: float, joint2_min_abs_z: float, joint_limit_gain: float,
                    boundary_layer: float, damping_rate_limit: float, speed_weights=None,
                    damping_rate_floor: float = 0.0, limit_margin: float = LIMIT_MARGIN) -> np.ndarray:
    """The law's constants as law_step's parameter vector (units as in drake_afc.systems.fuzzy_adaptive_controller_config)."""
    p = np.zeros(PARAM_SIZE)
    p[_P_SLOPE:_P_SLOPE + 6] = sliding_slope
    p[_P_DAMPING:_P_DAMPING + 7] = damping
    p[_P_POSTURE:_P_POSTURE + 7] = posture_gain
    p[_P_QREF:_P_QREF + 7] = q_ref
    p[_P_QMIN:_P_QMIN + 7] = q_min
    p[_P_QMAX:_P_QMAX + 7] = q_max
    p[_P_J2REF], p[_P_J2GAIN], p[_P_MINZ] = joint2_reference, joint2_gain, joint2_min_abs_z
    p[_P_JLGAIN], p[_P_PHI], p[_P_RATE_LIMIT] = joint_limit_gain, boundary_layer, damping_rate_limit
    if speed_weights is not None:
        p[_P_SPEED_WEIGHTS:_P_SPEED_WEIGHTS + 7] = speed_weights
    p[_P_RATE_FLOOR] = damping_rate_floor
    p[_P_LIMIT_MARGIN] = limit_margin
    return p


@njit(cache=True, error_model="numpy")
def set_layer_weights(J, M_inv, damping, lambda_v, factor, params):
    """Writes the sampled law's boundary-layer weights into law_step's parameter vector (adaptive_law.
    robust_layer_weights, the numpy reference): w_i = ``factor`` (Lambda^-1)_ii with (Lambda_x^-1)_ii =
    (J M^-1 J^T)_ii + ``damping`` for the task rows and 1 / ``lambda_v`` for the null row; ``factor`` = 7 h / margin.
    law_step then uses phi_i = max(phi, w_i delta_hat_i)."""
    for i in range(6):
        v = 0.0
        for j in range(7):
            row = 0.0
            for k in range(7):
                row += M_inv[j, k] * J[i, k]
            v += J[i, j] * row
        params[_P_LAYER_WEIGHTS + i] = factor * (v + damping)
    params[_P_LAYER_WEIGHTS + 6] = factor / lambda_v


def set_joint2_slope(params: np.ndarray, scaled_slope: float) -> None:
    """Writes h |dZ_2/dxi| / margin (adaptive_law.tick_joint2_min_abs_z) into law_step's parameter vector: N2 then
    damps its division by Z_2 with z = max(min |Z_2|, sqrt(that |n|)), n its numerator."""
    params[_P_MINZ_SLOPE] = scaled_slope


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _n2_min_abs_z(numerator, params):
    """adaptive_law.tick_joint2_min_abs_z with the slope factor from ``params`` (0: min |Z_2| itself)."""
    return max(params[_P_MINZ], math.sqrt(params[_P_MINZ_SLOPE] * abs(numerator)))


def set_joint2_reference(params: np.ndarray, joint2_reference: float) -> None:
    """Writes the joint-2 position N2 holds (rad) into law_step's parameter vector (the hold target moves:
    adaptive_law.hold_target_rate)."""
    params[_P_J2REF] = joint2_reference


# ---------------------------------------------------------------------------------------------------------
# Small linear algebra (hand-written: LAPACK call overhead dominates at 6x6/7x7)
# ---------------------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _det_lu(A):
    """det(A) by LU with partial pivoting, destroying A (n x n scratch)."""
    n = A.shape[0]
    det = 1.0
    for k in range(n):
        p = k
        best = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > best:
                best = abs(A[i, k])
                p = i
        if best == 0.0:
            return 0.0
        if p != k:
            for j in range(k, n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            det = -det
        pivot = A[k, k]
        det *= pivot
        for i in range(k + 1, n):
            f = A[i, k] / pivot
            for j in range(k + 1, n):
                A[i, j] -= f * A[k, j]
    return det


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _cofactor_null_vector(J, z, scratch):
    """z_i = (-1)^i det(J without column i) (6x7 J; drake_afc.math.decomposition.cofactor_null_vector)."""
    for i in range(7):
        for r in range(6):
            c = 0
            for j in range(7):
                if j != i:
                    scratch[r, c] = J[r, j]
                    c += 1
        d = _det_lu(scratch)
        z[i] = d if i % 2 == 0 else -d


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _cholesky(A, L):
    """A = L L^T into the lower triangle of L (zeros above), reading A's lower triangle. False if A is not
    positive definite."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    return True


@njit(cache=True, error_model="numpy")
def _rate_limited_damping_force(damping, rate_limit, rate_floor, Lambda_x, s, force):
    """force = K_eff s on the 6 task rows, K_eff = K_f (K_f + d Lambda_x)^-1 d Lambda_x with K_f = K + d_min Lambda_x
    (adaptive_law.bounded_rate_task_damping; K = diag(damping[:6]), d = rate_limit > 0, d_min = rate_floor), by a
    Cholesky solve of (K + (d + d_min) Lambda_x) y = d Lambda_x s, then force = K y + d_min Lambda_x y. False if
    that matrix is not positive definite."""
    A = np.empty((6, 6))
    b = np.empty(6)
    for i in range(6):
        v = 0.0
        for j in range(6):
            sym = 0.5 * (Lambda_x[i, j] + Lambda_x[j, i])
            A[i, j] = (rate_limit + rate_floor) * sym
            v += sym * s[j]
        A[i, i] += damping[i]
        b[i] = rate_limit * v
    L = np.zeros((6, 6))
    if not _cholesky(A, L):
        return False
    y = np.empty(6)
    for i in range(6):  # L y = b
        v = b[i]
        for k in range(i):
            v -= L[i, k] * y[k]
        y[i] = v / L[i, i]
    for i in range(5, -1, -1):  # L^T y = y
        v = y[i]
        for k in range(i + 1, 6):
            v -= L[k, i] * y[k]
        y[i] = v / L[i, i]
    for i in range(6):
        v = damping[i] * y[i]
        if rate_floor > 0.0:
            for j in range(6):
                v += rate_floor * 0.5 * (Lambda_x[i, j] + Lambda_x[j, i]) * y[j]
        force[i] = v
    return True


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _spd_inverse(A, out):
    """out = A^-1 for a symmetric positive-definite A (Cholesky A = L L^T, then L^-T L^-1). False if A is not
    positive definite. Reads the lower triangle of A only."""
    n = A.shape[0]
    L = np.zeros((n, n))
    if not _cholesky(A, L):
        return False
    # W = L^-1 (lower triangular), by forward substitution column by column
    W = np.zeros((n, n))
    for j in range(n):
        W[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            v = 0.0
            for k in range(j, i):
                v -= L[i, k] * W[k, j]
            W[i, j] = v / L[i, i]
    # A^-1 = W^T W (symmetric)
    for i in range(n):
        for j in range(i, n):
            v = 0.0
            for k in range(j, n):
                v += W[k, i] * W[k, j]
            out[i, j] = v
            out[j, i] = v
    return True


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _task_jacobian_and_null_vector(J_drake, J, z):
    """J (task rows [v; w]) from Drake's rows [w; v] and the cofactor vector z of J into the buffers; returns |z|."""
    for r in range(6):
        for j in range(7):
            J[r, j] = J_drake[_TASK_ROWS_FROM_DRAKE[r], j]
    _cofactor_null_vector(J, z, np.empty((6, 6)))
    w2 = 0.0
    for i in range(7):
        w2 += z[i] * z[i]
    w = math.sqrt(w2)
    return w


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _null_basis(z, w, M_c, unit_scaling, Z, Z_bar):
    """Z (mass-normalised, or |Z| = 1 with ``unit_scaling``) and Zbar = Z M / Lambda_v into the buffers, from the
    cofactor vector z (|z| = w > 0) and the C-order inertia M_c (decomposition.mass_normalised_null_basis or
    unit_null_basis, then null_dual); returns Lambda_v = Z M Z^T."""
    if unit_scaling:
        scale = w
    else:  # kappa^2 = z M z^T
        kappa2 = 0.0
        for j in range(7):
            v = 0.0
            for i in range(7):
                v += z[i] * M_c[i, j]
            kappa2 += v * z[j]
        scale = math.sqrt(kappa2)
    for i in range(7):
        Z[i] = z[i] / scale
    lambda_v = 0.0
    for j in range(7):
        v = 0.0
        for i in range(7):
            v += Z[i] * M_c[i, j]
        Z_bar[j] = v
        lambda_v += v * Z[j]
    for j in range(7):
        Z_bar[j] /= lambda_v
    return lambda_v


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _damped_task_inverse(J, M_c, w, singular_threshold, max_damping, M_inv, Lambda_x, J_bar):
    """M^-1, Lambda_x = (J M^-1 J^T + lambda^2 I)^-1 and Jbar = M^-1 J^T Lambda_x into the buffers (J 6x7 task rows,
    M_c the C-order inertia, w the manipulability for the damping schedule of
    drake_afc.math.decomposition.damping_for_manipulability). Returns lambda^2, or -1 if M or the task inertia is not
    positive definite."""
    if not _spd_inverse(M_c, M_inv):
        return -1.0
    M_inv_JT = np.empty((7, 6))
    for i in range(7):
        for c in range(6):
            v = 0.0
            for k in range(7):
                v += M_inv[i, k] * J[c, k]
            M_inv_JT[i, c] = v
    damping = 0.0
    if w < singular_threshold and singular_threshold > 0.0:
        ratio = w / singular_threshold
        damping = max_damping * (1.0 - ratio * ratio)
    A = np.empty((6, 6))
    for r in range(6):
        for c in range(6):
            v = 0.0
            for k in range(7):
                v += J[r, k] * M_inv_JT[k, c]
            A[r, c] = v
        if damping > 0.0:
            A[r, r] += damping
    if not _spd_inverse(A, Lambda_x):
        return -1.0
    for i in range(7):
        for c in range(6):
            v = 0.0
            for k in range(6):
                v += M_inv_JT[i, k] * Lambda_x[k, c]
            J_bar[i, c] = v
    return damping


@njit(cache=True, error_model="numpy")
def null_space_values(J_drake, M, unit_scaling, singular_threshold, max_damping, with_jbar, Z, Z_bar, J_bar):
    """Z, Zbar (7) and, with ``with_jbar``, Jbar = M^-1 J^T Lambda_x (7x6) of the nominal model at one
    configuration, into the given buffers (drake_afc.systems.null_space_rates.NullSpaceRates.evaluate).

    ``J_drake`` (6x7): Drake's spatial-velocity Jacobian of E in W (rows [w; v]); ``M`` (7x7) the joint inertia.
    ``unit_scaling``: |Z| = 1, else mass-normalised (Lambda_v = 1). Lambda_x is damped below
    ``singular_threshold`` (drake_afc.math.decomposition.damping_for_manipulability).

    Returns the manipulability w = |z| (>= 0); the buffers are unset when w < 1e-12 (the caller takes the SVD
    null vector instead) and -1 when M or the task inertia is not positive definite.
    """
    J = np.empty((6, 7))
    z = np.empty(7)
    w = _task_jacobian_and_null_vector(J_drake, J, z)
    if w < 1e-12:
        return w
    M_c = np.empty((7, 7))  # Drake's M is column-major: one C-order copy, one specialisation of the helpers
    for i in range(7):
        for j in range(7):
            M_c[i, j] = M[i, j]
    _null_basis(z, w, M_c, unit_scaling, Z, Z_bar)
    if with_jbar:
        if _damped_task_inverse(J, M_c, w, singular_threshold, max_damping, np.empty((7, 7)), np.empty((6, 6)),
                                J_bar) < 0.0:
            return -1.0
    return w


DECOMPOSITION_OK, DECOMPOSITION_SINGULAR, DECOMPOSITION_NOT_SPD = 0, 1, 2


@njit(cache=True, error_model="numpy")
def decomposition_values(J_drake, M, unit_scaling, singular_threshold, max_damping, J, M_inv, Lambda_x, J_bar, z,
                         Z, Z_bar):
    """drake_afc.math.decomposition.decompose's matrices into the given buffers, with its formulas: J (6x7, task rows
    [v; w]) from Drake's ``J_drake`` (rows [w; v]), M^-1, Lambda_x = (J M^-1 J^T + lambda^2 I)^-1 (damped below
    ``singular_threshold``), Jbar = M^-1 J^T Lambda_x, the cofactor vector z, Z (mass-normalised, or |Z| = 1 with
    ``unit_scaling``) and Zbar = Z M / Lambda_v.

    Returns (manipulability |z|, lambda^2, Lambda_v, status): DECOMPOSITION_SINGULAR when |z| < 1e-12 (the caller
    takes decompose's SVD null vector) and DECOMPOSITION_NOT_SPD when M or the task inertia is not positive
    definite (decompose raises then); the buffers are not all set in those cases.
    """
    w = _task_jacobian_and_null_vector(J_drake, J, z)
    M_c = np.empty((7, 7))  # Drake's M is column-major: one C-order copy, one specialisation of _spd_inverse
    for i in range(7):
        for j in range(7):
            M_c[i, j] = M[i, j]
    damping = _damped_task_inverse(J, M_c, w, singular_threshold, max_damping, M_inv, Lambda_x, J_bar)
    if damping < 0.0:
        return w, 0.0, 0.0, DECOMPOSITION_NOT_SPD
    if w < 1e-12:
        return w, damping, 0.0, DECOMPOSITION_SINGULAR
    lambda_v = _null_basis(z, w, M_c, unit_scaling, Z, Z_bar)
    return w, damping, lambda_v, DECOMPOSITION_OK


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


@njit(cache=True, error_model="numpy")
def law_step(t, q, qdot, position, rotation, task_velocity, null_velocity, desired, wrench, use_wrench, x,
             Z, Z_bar, J_bar, lambda_v, Lambda_x, Z_hi, Z_bar_hi, J_bar_hi, Z_lo, Z_bar_lo, J_bar_lo, rate_scale,
             null_mode,
             beta, beta_dot, manipulability, speed_limits, band_full, band_off, governed,
             params, robust_shape, premise_kind, centres_a, inv_widths_a, centres_b, inv_widths_b, phis, out):
    """One evaluation of the adaptive law into ``out`` (layout OUT_*) and ``phis`` (2 x R: the rule bases' firing
    strengths; row 0 drives A_t, G_x, G_v; row 1 B_tx, B_tv). Returns a STATUS_* code.

    Inputs: time t (s), the projector's decomposition at (q, qdot) (position (m), rotation R_WE, J qdot,
    Zbar qdot, Z, Zbar, Jbar, Lambda_v, Lambda_x (the task inertia the damping rate limit uses)), the desired
    state (19), the measured wrench [N; N m] (used when
    ``use_wrench`` and finite), the adaptive state x. The null-space rates along qdot are finite differences
    (Z_hi - Z_lo) * rate_scale, etc.: forward, hi at q + h qdot, lo at q, rate_scale = 1/h; central, hi/lo at
    q +- h qdot, rate_scale = 1/2h (NullSpaceRates.rates); only the joint-2 rows of the Jbar's are read.
    ``null_mode`` (adaptive_law.NullMode), ``beta``/``beta_dot`` the N2 activation; with ``governed``, the reference speed
    governor (ControlLaw.references) at the ``manipulability``: ``speed_limits`` (rad/s, the fraction applied),
    fully below ``band_full``, blended out up to ``band_off``; ``params`` (pack_parameters);
    ``robust_shape`` (adaptive_law.RobustShape); ``premise_kind`` PremiseKind.TIME (rule base a on u = t) or .TUBE
    (a on q, b on [q; qdot]).
    """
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


# ---------------------------------------------------------------------------------------------------------
# Update laws (paper 19)-(paper 20)
# ---------------------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def weight_rates(x, phis, s, nu_r, nudot_r, gains, sigma, robust_rates, dead_zone, leakage, ramp, out):
    """d/dt [Theta; delta_hat] (adaptive_law.UpdateLaw.rates) times the adaptation ramp, into ``out``.

    dtheta_ijl/dt = -gamma_i (s_i b_j phi_l + sigma theta_ijl) with b = nudot_r (A_t), xdot_r (B_tx), v_r
    (B_tv), 1 (G_x, G_v); d delta_i/dt = rho_i gamma |s_i| outside the dead zone, minus leakage delta_i.
    ``gains`` (5 x 7): UpdateLaw.gain_table, row k holding gamma_k rho_i on estimator k's rows (G_v: row 6). ``phis`` as law_step's.
    ``ramp`` in [0, 1] scales every rate (0: all zero; the product with 1 is exact, as the reference's skip).
    """
    n = out.shape[0]
    if ramp <= 0.0:
        for k in range(n):
            out[k] = 0.0
        return
    R = phis.shape[1]
    phi_a = phis[0]
    phi_b = phis[1]
    o_btx = _O_BTX * R
    o_btv = _O_BTV * R
    o_gx = _O_GX * R
    o_gv = _O_GV * R
    o_a = _O_A * R
    o_delta = _CONSEQUENTS_PER_RULE * R
    for i in range(7):
        # A_t (7x7): regressor nudot_r, strengths a
        g = gains[0, i]
        gs = -(g * s[i])
        for j in range(7):
            base = o_a + (i * 7 + j) * R
            for l in range(R):
                r = gs * (nudot_r[j] * phi_a[l])
                if sigma:
                    r -= (sigma * g) * x[base + l]
                out[base + l] = r * ramp
        # B_tx (7x6) and B_tv (7x1): regressor nu_r, strengths b
        for j in range(7):
            g = gains[1, i] if j < 6 else gains[2, i]
            base = o_btx + (i * 6 + j) * R if j < 6 else o_btv + i * R
            for l in range(R):
                r = -s[i] * (nu_r[j] * phi_b[l])
                if sigma:
                    r -= sigma * x[base + l]
                r *= g
                out[base + l] = r * ramp
        # G_x (6x1), G_v (1x1): regressor 1, strengths a
        g = gains[3, i] if i < 6 else gains[4, 6]
        gs = -(g * s[i])
        base = o_gx + i * R if i < 6 else o_gv
        for l in range(R):
            r = gs * phi_a[l]
            if sigma:
                r -= (sigma * g) * x[base + l]
            out[base + l] = r * ramp
        # robust gain (paper 19) with the dead zone
        a = abs(s[i])
        r = robust_rates[i] * a if a > dead_zone else 0.0
        if leakage:
            r -= leakage * x[o_delta + i]
        out[o_delta + i] = r * ramp


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _square_product(A, B, out):
    """out = A B for n x n matrices."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            v = 0.0
            for k in range(n):
                v += A[i, k] * B[k, j]
            out[i, j] = v


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _mix_rows(P, p_null, rates, offset, width):
    """rates[offset + i * width + m] (7 rows of ``width``) <- P rows 0-5 mixed, row 6 times p_null."""
    old = np.empty((6, width))
    for i in range(6):
        for m in range(width):
            old[i, m] = rates[offset + i * width + m]
    for i in range(6):
        for m in range(width):
            v = 0.0
            for k in range(6):
                v += P[i, k] * old[k, m]
            rates[offset + i * width + m] = v
    for m in range(width):
        rates[offset + 6 * width + m] *= p_null


@njit(cache=True, error_model="numpy")
def tick_normalise(damping, rate_limit, rate_floor, Lambda_x, gain_table, phis, nu_r, nudot_r, ramp, step, rates,
                   P):
    """The sampled law's normalised weight step (adaptive_law.tick_normalisation and UpdateLaw.normalise): P
    (7x7, into ``P``) from the damping K (K_eff of bounded_rate_task_damping from ``damping``[:6], ``rate_limit``,
    ``rate_floor`` and ``Lambda_x``; k_n = ``damping``[6]) and c = ``ramp`` * adaptation_row_gains(``gain_table``,
    ...) with ``step`` = h / margin; then the consequents' rows of ``rates`` (a state vector's layout) mixed by P in
    place (the robust gains as they are). ``phis`` as law_step's. False if a matrix is not positive definite
    (``rates`` then untouched)."""
    R = phis.shape[1]
    phi_a, phi_b = phis[0], phis[1]
    a2 = 0.0
    b2 = 0.0
    for l in range(R):
        a2 += phi_a[l] * phi_a[l]
        b2 += phi_b[l] * phi_b[l]
    nudot2 = 0.0
    xdot2 = 0.0
    for j in range(7):
        nudot2 += nudot_r[j] * nudot_r[j]
    for j in range(6):
        xdot2 += nu_r[j] * nu_r[j]
    weights = (ramp * nudot2 * a2, ramp * xdot2 * b2, ramp * (nu_r[6] * nu_r[6]) * b2, ramp * a2, ramp * a2)
    c = np.zeros(7)
    for k in range(5):
        for i in range(7):
            c[i] += weights[k] * gain_table[k, i]
    # K_eff = K_f (K_f + d Lambda)^-1 d Lambda, K_f = diag(k_d) + d_min Lambda (symmetrised Lambda)
    sym = np.empty((6, 6))
    K_f = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            sym[i, j] = 0.5 * (Lambda_x[i, j] + Lambda_x[j, i])
            K_f[i, j] = rate_floor * sym[i, j]
        K_f[i, i] += damping[i]
    K = np.empty((6, 6))
    if rate_limit > 0.0:
        A = np.empty((6, 6))
        for i in range(6):
            for j in range(6):
                A[i, j] = K_f[i, j] + rate_limit * sym[i, j]
        A_inv = np.empty((6, 6))
        if not _spd_inverse(A, A_inv):
            return False
        X = np.empty((6, 6))  # A^-1 d Lambda
        _square_product(A_inv, sym, X)
        X *= rate_limit
        _square_product(K_f, X, K)
        for i in range(6):
            for j in range(i + 1, 6):
                v = 0.5 * (K[i, j] + K[j, i])
                K[i, j] = v
                K[j, i] = v
    else:
        for i in range(6):
            for j in range(6):
                K[i, j] = K_f[i, j]
    # P = K (K + step C)^-1: block-diagonal, the null row k_n / (k_n + step c_6)
    B = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            B[i, j] = K[i, j]
        B[i, i] += step * c[i]
    B_inv = np.empty((6, 6))
    if not _spd_inverse(B, B_inv):
        return False
    P_task = np.empty((6, 6))
    _square_product(K, B_inv, P_task)
    for i in range(7):
        for j in range(7):
            P[i, j] = P_task[i, j] if i < 6 and j < 6 else 0.0
    k_n = damping[6]
    p_null = k_n / (k_n + step * c[6])
    P[6, 6] = p_null
    _mix_rows(P, p_null, rates, _O_A * R, 7 * R)
    _mix_rows(P, p_null, rates, _O_BTX * R, 6 * R)
    _mix_rows(P, p_null, rates, _O_BTV * R, R)
    _mix_rows(P, p_null, rates, _O_GX * R, R)  # G_x's 6 rows, then G_v's (its block follows G_x's)
    return True


# ---------------------------------------------------------------------------------------------------------
# Compilation
# ---------------------------------------------------------------------------------------------------------
def compile_kernels(parallel: bool = True) -> float:
    """Compiles (or loads from the on-disk cache) every kernel for the argument types the controller uses, and
    returns the wall time (s). Raises RuntimeError naming the kernel on a compile failure (no silent fallback).

    numba compiles one machine-code version per argument type, and a read-only array (a Drake output's view, the
    premise's rule centres) is another type than a writable one: the arrays below are read-only where the
    controller of the default scenario passes read-only ones, so that its run loads this version rather than
    compiling law_step (the largest kernel, ~60 % of the compile time) a second time.

    With ``parallel`` and no cached law_step (the first run after an install), a helper process compiles
    law_step into the cache while this one compiles the other kernels, then this one loads law_step: numba's
    compiler holds a process-wide lock, so a second process is the only way to use a second core. The per-kernel
    file locks make either order safe; if the helper fails, this process compiles law_step itself.
    """
    start = time.perf_counter()
    helper = _start_compile_helper(("law_step",)) if parallel and not _is_cached(law_step) else None
    try:
        if helper is not None:  # law_step's last callees from this side, while the helper types its first ones
            _compile_law_step_callees()
        _compile_named(tuple(_KERNEL_CALLS))  # law_step last: by then the helper has it in the cache
    finally:
        if helper is not None:
            _stop_compile_helper(helper)
    return time.perf_counter() - start


def _kernel_calls() -> dict:
    """One call per kernel with the argument types the controller passes, law_step last."""
    R = 2
    J = np.asfortranarray(np.eye(6, 7))
    M = np.asfortranarray(np.eye(7))
    Z, Z_bar, J_bar = np.zeros(7), np.zeros(7), np.zeros((7, 6))
    rotation = np.asfortranarray(np.eye(3))
    desired = np.zeros(19)
    desired[3] = 1.0
    x = np.zeros(_CONSEQUENTS_PER_RULE * R + 7)
    centres, inv_widths = np.zeros((R, 7)), np.ones((R, 7))
    phis, out = np.zeros((2, R)), np.zeros(OUT_SIZE)
    params = pack_parameters(np.ones(6), np.ones(7), np.ones(7), np.zeros(7), -np.ones(7), np.ones(7),
                             0.0, 1.0, 0.1, 1.0, 0.05, 1000.0)
    zeros7 = np.zeros(7)
    position, centres_b = _read_only(np.zeros(3)), _read_only(np.zeros((R, 14)))
    centres = _read_only(centres)
    return {
        "weight_rates": lambda: weight_rates(x, phis, np.zeros(7), zeros7, zeros7, np.ones((5, 7)), 0.0, zeros7,
                                             0.0, 0.0, 1.0, np.zeros(x.size)),
        "decomposition_values": lambda: decomposition_values(
            J, M, False, 1e-3, 1e-4, np.zeros((6, 7)), np.zeros((7, 7)), np.zeros((6, 6)), np.zeros((7, 6)),
            np.zeros(7), np.zeros(7), np.zeros(7)),
        "null_space_values": lambda: null_space_values(J, M, False, 1e-3, 1e-4, True, Z, Z_bar, J_bar),
        "set_layer_weights": lambda: set_layer_weights(np.zeros((6, 7)), np.eye(7), 0.0, 1.0, 1.0,
                                                       np.zeros(PARAM_SIZE)),
        "tick_normalise": lambda: tick_normalise(zeros7 + 1.0, 1000.0, 100.0, np.eye(6), np.zeros((5, 7)), phis,
                                                 zeros7, zeros7, 1.0, 1e-3, np.zeros(x.size), np.zeros((7, 7))),
        "law_step": lambda: law_step(
            0.0, zeros7, zeros7, position, rotation, np.zeros(6), 0.0, desired, np.zeros(6), True, x,
            Z, Z_bar, J_bar, 1.0, np.eye(6), Z, Z_bar, J_bar, Z, Z_bar, J_bar, 0.0, 0, 0.0, 0.0, 1.0, np.ones(7),
            0.0, 0.0, False, params, 0, int(PremiseKind.TUBE), centres, inv_widths, centres_b, np.ones((R, 14)),
            phis, out),
    }


_KERNEL_CALLS = ("weight_rates", "decomposition_values", "null_space_values", "law_step")
# Kernels only a sampled controller calls, compiled by ensure_compiled_for_ticks (not on the continuous path: a cold
# compile of tick_normalise costs ~2.4 s)
_TICK_KERNEL_CALLS = ("tick_normalise", "set_layer_weights")


def _law_step_callee_signatures() -> dict:
    """The argument types law_step passes to its last three callees (a test checks them against a cold compile
    of law_step: a wrong type here costs only one superfluous compile)."""
    from numba import types

    c1, c2 = types.float64[::1], types.float64[:, ::1]
    c2_read_only = types.Array(types.float64, 2, "C", readonly=True)
    f8 = types.float64
    return {
        "_rate_limited_damping_force": (c1, f8, f8, c2, c1, c1),
        "_firing_strengths": (c1, c2_read_only, c2, c1, c1),
        "_limit_null_reference": (f8, f8, c1, c1, c2, c2, c2, f8, c1, f8, c1),
    }


def _compile_law_step_callees() -> None:
    for name, signature in _law_step_callee_signatures().items():
        with _naming_failures(name):
            globals()[name].compile(signature)


def _compile_named(names: tuple) -> None:
    calls = _kernel_calls()
    for name in names:
        with _naming_failures(name):
            calls[name]()


@contextlib.contextmanager
def _naming_failures(name: str):
    """numba's TypingError/LoweringError (or any other) as a RuntimeError that names the kernel and the way out."""
    try:
        yield
    except Exception as error:
        raise RuntimeError(
            f"drake_afc.math.compiled_law: compiling the controller kernel {name} failed "
            f"({type(error).__name__}: {error}); construct the controller with backend='numpy' to run the "
            "numpy reference instead") from error


def _is_cached(dispatcher) -> bool:
    """Whether numba's cache holds an index for ``dispatcher`` (True where that cannot be told: no helper)."""
    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:  # no cache (cache directory not writable) or another numba layout
        return True


def _start_compile_helper(names: tuple):
    """A process that compiles ``names`` into numba's cache (output discarded: a failure only costs time, this
    process then compiles them itself); None where it cannot start."""
    package_parent = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (package_parent,
                                                                      os.environ.get("PYTHONPATH")))))
    code = f"from drake_afc.math import compiled_law; compiled_law._compile_named({names!r})"
    try:
        return subprocess.Popen([sys.executable, "-c", code], env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


def _stop_compile_helper(helper) -> None:
    """Ends the helper if it still runs and reaps it. Once this process has loaded law_step the helper has at
    most its exit left (it writes the cache under the kernel's lock, which this process waited for); if this
    process leaves early (an error or Ctrl-C), an orphan would go on compiling."""
    if helper.poll() is None:
        helper.terminate()
    helper.wait()


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


_lock_guard = threading.RLock()
_lock_depth: dict = {}


@contextlib.contextmanager
def _compile_lock(name: str):
    """An exclusive lock, across processes, on the file ``drake_afc_compiled_law.NAME.lock`` in numba's cache
    directory for these kernels (fcntl.flock; reentrant within the process; a no-op where fcntl is missing or the
    directory is not writable). One lock per function: a kernel's compile takes its callees' locks inside its own
    (the call graph orders them, so two processes cannot wait on each other)."""
    with _lock_guard:
        if _lock_depth.get(name):
            _lock_depth[name] += 1
            try:
                yield
            finally:
                _lock_depth[name] -= 1
            return
        try:
            import fcntl

            directory = getattr(getattr(law_step, "_cache", None), "cache_path", None) or tempfile.gettempdir()
            os.makedirs(directory, exist_ok=True)
            stream = open(os.path.join(directory, f"drake_afc_compiled_law.{name}.lock"), "a")
        except (ImportError, OSError):
            stream = None
        try:
            if stream is not None:
                fcntl.flock(stream, fcntl.LOCK_EX)
            _lock_depth[name] = 1
            yield
        finally:
            _lock_depth[name] = 0
            if stream is not None:
                stream.close()  # releases the lock


def _locked(dispatcher):
    """``dispatcher`` with its compile() (a new argument type: load the cached version or compile and write it)
    under _compile_lock. numba numbers a function's cached versions by the index it reads: two processes adding
    different versions at once would both write version 2, each index naming the other's machine code."""
    compile_signature, name = dispatcher.compile, dispatcher.py_func.__name__

    def compile(sig):
        with _compile_lock(name):
            return compile_signature(sig)

    dispatcher.compile = compile
    return dispatcher


for _name, _value in list(globals().items()):
    if hasattr(_value, "py_func") and hasattr(_value, "compile"):  # the @njit dispatchers above
        _locked(_value)


_compile_seconds = None  # wall time of this process's compile_kernels(), once it ran
_tick_kernels_ready = False


def ensure_compiled() -> float:
    """compile_kernels() once per process (the controller and the projector share the kernels); returns the time
    that first call took (s)."""
    global _compile_seconds
    if _compile_seconds is None:
        _compile_seconds = compile_kernels()
    return _compile_seconds


def ensure_compiled_for_ticks() -> None:
    """The sampled law's kernels (tick_normalise, set_layer_weights) compiled or loaded from the cache, once per
    process; a compile failure raises the RuntimeError of compile_kernels."""
    global _tick_kernels_ready
    if not _tick_kernels_ready:
        _compile_named(_TICK_KERNEL_CALLS)
        _tick_kernels_ready = True
