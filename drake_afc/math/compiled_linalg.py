"""Compiled kernels: small linear algebra (hand-written: LAPACK call overhead dominates at 6x6/7x7) and the
task/null-space decomposition of drake_afc.math.decomposition.

Part of the compiled law (drake_afc.math.compiled_law: the kernels' entry points and their compilation)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_afc.math.compiled_layout import _TASK_ROWS_FROM_DRAKE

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


@njit(cache=True, error_model="numpy")
def barrier_leaves_torque(M_inv, tau, qdot, bound, rate, paths, gravity_term, cross_term, square_term, rotational):
    """The speed barrier's pre-check (drake_afc.systems.singularity_guard.speed_barrier_torque): whether
    (1 + 1e-9) (|M^-1 tau|_i + B_i) <= rate (bound_i - |qdot_i|) for every joint i, with B the free-acceleration
    bound of drake_afc.math.free_acceleration.free_acceleration_limit (its constants ``paths`` .. ``rotational``,
    the fields of a FreeAccelerationBound). True: no joint's acceleration can leave its interval, the barrier
    leaves ``tau`` as it is. Only a decision: a round-off here can change which path finds that, not the torque."""
    n, bodies = qdot.shape[0], paths.shape[0]
    s2 = np.empty(bodies)
    cross = gravity_term
    for j in range(bodies):
        total = 0.0
        for k in range(n):
            total += paths[j, k] * abs(qdot[k])
        s2[j] = total * total
        cross += cross_term[j] * s2[j] + square_term[j] * (s2[j] * s2[j])
    scale = math.sqrt(cross)
    rotational_sum = 0.0
    for k in range(n):
        row = 0.0
        for j in range(bodies):
            row += rotational[k, j] * s2[j]
        rotational_sum += math.sqrt(M_inv[k, k]) * row
    for i in range(n):
        acceleration = 0.0
        for j in range(n):
            acceleration += M_inv[i, j] * tau[j]
        asked = abs(acceleration) + math.sqrt(M_inv[i, i]) * (scale + rotational_sum)
        if not (1.0 + 1e-9) * asked <= rate * (bound[i] - abs(qdot[i])):
            return False
    return True


@njit(cache=True, error_model="numpy")
def barrier_keeps_acceleration(M_inv, tau, bias, gravity, qdot, bound, rate):
    """The speed barrier's second check, with the model terms: whether qddot = M^-1 (tau - bias - gravity) lies
    in [-rate (bound_i + qdot_i), rate (bound_i - qdot_i)] for every joint i with a margin of 1e-9 of
    sum_j |M^-1_ij (tau - bias - gravity)_j| (the round-off of numpy's product, whose summation order differs).
    True: numpy's qddot lies inside too and the barrier leaves ``tau`` as it is; False (also for a non-finite
    qddot): the numpy path decides. Only a decision, as :func:`barrier_leaves_torque`."""
    n = qdot.shape[0]
    for i in range(n):
        acceleration = 0.0
        size = 0.0
        for j in range(n):
            term = M_inv[i, j] * (tau[j] - bias[j] - gravity[j])
            acceleration += term
            size += abs(term)
        margin = 1e-9 * size
        if not (-rate * (bound[i] + qdot[i]) <= acceleration - margin
                and acceleration + margin <= rate * (bound[i] - qdot[i])):
            return False
    return True
