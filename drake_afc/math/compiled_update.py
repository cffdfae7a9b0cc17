"""Compiled kernels of the update laws (paper 19)-(paper 20) and the sampled law's normalised step
(drake_afc.math.adaptive_law.UpdateLaw, tick_normalisation).

Part of the compiled law (drake_afc.math.compiled_law: the kernels' entry points and their compilation)."""

from __future__ import annotations

import numpy as np
from numba import njit

from drake_afc.math.compiled_layout import (
    _CONSEQUENTS_PER_RULE,
    _O_A,
    _O_BTV,
    _O_BTX,
    _O_GV,
    _O_GX,
)
from drake_afc.math.compiled_linalg import _spd_inverse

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
