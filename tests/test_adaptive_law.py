"""Tests of the Theorem-1 law as plain numpy (drake_afc.math.adaptive_law; docs/method.md (References and sliding vector)).

C1–C3 (the fuzzy layer) are in tests/test_fuzzy.py; here: the reference signals are exact time derivatives,
the null references do what docs/method.md (References and sliding vector) says, the control law and update laws are assembled as (paper 16)–(paper 20) state, and
together they give the Lyapunov derivative of (paper 24)–(paper 31).
"""

from __future__ import annotations

import numpy as np
import pytest

from drake_afc.math.adaptive_law import (
    AdaptiveStateLayout,
    NullReference,
    UpdateLaw,
    activation_ramp,
    blend_null_references,
    control_force,
    fuzzy_estimates,
    joint_limit_cost,
    model_feedforward,
    null_reference_joint_limits,
    null_reference_n0,
    null_reference_n1,
    null_reference_n2,
    robust_gain_rate,
    robust_term,
    row_gains,
    sliding_vector,
    task_reference,
    weight_rates,
)
from drake_afc.math.fuzzy import ESTIMATOR_SPECS
from drake_afc.math.pose_error import orientation_error
from drake_afc.math.task_state import DesiredTaskState
from drake_afc.math.trajectory import rotation_from_rotation_vector

LAMBDA = np.array([25.0, 25.0, 45.0, 30.0, 140.0, 40.0])
H = 1e-6


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def _motion(t):
    """A smooth measured motion (p, R, twist) and desired state with nonzero w_d, wdot_d (world axes)."""
    k1 = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    k2 = np.array([-0.3, 0.4, 1.0]) / np.linalg.norm([-0.3, 0.4, 1.0])
    R0 = rotation_from_rotation_vector([0.3, -0.2, 0.1])
    th, thd = 0.4 * t + 0.3 * t**2, 0.4 + 0.6 * t
    ph, phd, phdd = 0.2 + 0.5 * t - 0.2 * t**2, 0.5 - 0.4 * t, -0.4
    p = np.array([0.3, 0.1, 1.0]) + np.array([0.02, -0.01, 0.03]) * t + np.array([0.1, 0.05, -0.2]) * t**2
    pdot = np.array([0.02, -0.01, 0.03]) + 2 * np.array([0.1, 0.05, -0.2]) * t
    R = rotation_from_rotation_vector(th * k1) @ R0
    w = thd * k1
    pd = np.array([0.31, 0.09, 1.01]) + np.array([0.0, 0.02, -0.05]) * t**2
    desired = DesiredTaskState(position=pd, rotation=rotation_from_rotation_vector(ph * k2) @ R0,
                               linear_velocity=2 * np.array([0.0, 0.02, -0.05]) * t,
                               angular_velocity=phd * k2,
                               linear_acceleration=2 * np.array([0.0, 0.02, -0.05]),
                               angular_acceleration=phdd * k2)
    return p, R, np.concatenate([pdot, w]), desired


def _reference(t):
    p, R, xdot, desired = _motion(t)
    return task_reference(p, R, xdot, desired, LAMBDA)


def test_task_reference_definitions():
    p, R, xdot, desired = _motion(0.37)
    ref = task_reference(p, R, xdot, desired, LAMBDA)
    e_o, eta, R_e = orientation_error(R, desired.rotation)
    np.testing.assert_allclose(ref.e[:3], p - desired.position, atol=1e-15)
    np.testing.assert_allclose(ref.e[3:], e_o, atol=1e-15)
    assert ref.eta >= 0.0
    np.testing.assert_allclose(ref.xdot_r[:3], desired.linear_velocity - LAMBDA[:3] * ref.e[:3], atol=1e-15)
    np.testing.assert_allclose(ref.xdot_r[3:], R_e @ desired.angular_velocity - LAMBDA[3:] * e_o, atol=1e-15)
    np.testing.assert_allclose(ref.s_x, xdot - ref.xdot_r, atol=1e-15)
    # s_x = [edot_p + Lp e_p; w_e + Lo e_o] (docs/method.md (References and sliding vector))
    w_e = xdot[3:] - R_e @ desired.angular_velocity
    np.testing.assert_allclose(ref.s_x[3:], w_e + LAMBDA[3:] * e_o, atol=1e-14)


def test_error_rate_and_reference_acceleration_are_exact_time_derivatives():
    """e_dot and xddot_r use velocities only, yet are the time derivatives of e and xdot_r (central FD)."""
    for t in (0.0, 0.4, 1.3):
        ref = _reference(t)
        plus, minus = _reference(t + H), _reference(t - H)
        np.testing.assert_allclose(ref.e_dot, (plus.e - minus.e) / (2 * H), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(ref.xddot_r, (plus.xdot_r - minus.xdot_r) / (2 * H), rtol=1e-6, atol=1e-6)


def test_orientation_error_decays_when_w_e_follows_the_reference():
    """w_e = -Lo e_o gives d|e_o|^2/dt = -eta e_o^T Lo e_o <= 0 (docs/method.md (References and sliding vector))."""
    _, R, _, desired = _motion(0.2)
    e_o, eta, R_e = orientation_error(R, desired.rotation)
    w = R_e @ desired.angular_velocity - LAMBDA[3:] * e_o  # measured twist with s_rot = 0
    ref = task_reference(np.zeros(3), R, np.concatenate([np.zeros(3), w]), desired, LAMBDA)
    rate = 2 * e_o @ ref.e_dot[3:]
    np.testing.assert_allclose(rate, -eta * e_o @ (LAMBDA[3:] * e_o), rtol=1e-12)
    assert rate < 0


def test_null_reference_n0():
    ref = null_reference_n0()
    assert (ref.v_r, ref.vdot_r) == (0.0, 0.0)


def test_null_reference_n1_rate_is_the_time_derivative(rng):
    """vdot_r of N1 is d/dt v_r along a motion q(t), given Zbar(q) and its rate along qdot."""
    c = rng.normal(size=7)
    q_ref = rng.normal(size=7)
    gain = np.array([5.0, 3.0, 0.0, 1.0, 5.0, 2.0, 4.0])

    def Z_bar(q):
        return c * np.sin(q) + 0.1 * np.roll(q, 1) ** 2

    def q_of(t):
        return q_ref + np.array([0.1, -0.2, 0.3, 0.05, 0.0, 0.1, -0.1]) + 0.3 * np.sin(2 * t + np.arange(7))

    def qdot_of(t):
        return 0.6 * np.cos(2 * t + np.arange(7))

    def v_r(t):
        return null_reference_n1(Z_bar(q_of(t)), np.zeros(7), q_of(t), qdot_of(t), q_ref, gain).v_r

    t = 0.3
    q, qdot = q_of(t), qdot_of(t)
    Z_bar_dot = (Z_bar(q + H * qdot) - Z_bar(q - H * qdot)) / (2 * H)
    ref = null_reference_n1(Z_bar(q), Z_bar_dot, q, qdot, q_ref, gain)
    np.testing.assert_allclose(ref.v_r, Z_bar(q) @ (-gain * (q - q_ref)), rtol=1e-14)
    np.testing.assert_allclose(ref.vdot_r, (v_r(t + H) - v_r(t - H)) / (2 * H), rtol=1e-6)
    # With a moving posture reference (path S2): v_r = Zbar [qdot_ref - lambda (q - q_ref)].
    qdr, qddr = rng.normal(size=7), rng.normal(size=7)
    moving = null_reference_n1(Z_bar(q), Z_bar_dot, q, qdot, q_ref, gain, qdr, qddr)
    np.testing.assert_allclose(moving.v_r, Z_bar(q) @ (qdr - gain * (q - q_ref)), rtol=1e-13)
    np.testing.assert_allclose(moving.vdot_r, Z_bar_dot @ (qdr - gain * (q - q_ref))
                               + Z_bar(q) @ (qddr - gain * (qdot - qdr)), rtol=1e-13)


def test_null_reference_n2_holds_joint_two_and_is_differentiated_exactly(rng):
    """Once s = 0 (qdot = Jbar xdot_r + Z^T v_r), N2 gives qdot_2 = -lambda_2 (q_2 - q_2,0); vdot_r is the
    time derivative of v_r along time-varying Jbar, Z, xdot_r, q_2."""
    gain, q20 = 5.0, 0.3
    J0, J1 = rng.normal(size=(7, 6)), rng.normal(size=(7, 6))
    Z0, Z1 = rng.normal(size=7), rng.normal(size=7)
    Z0[1] = 0.4

    def state(t):
        J_bar = J0 + t * J1 + 0.2 * t**2 * J0
        Z = Z0 + 0.3 * t * Z1
        xdot_r = np.sin(t + np.arange(6))
        return J_bar, Z, xdot_r, 0.5 + 0.2 * t**2

    def v_r(t):
        J_bar, Z, xdot_r, q2 = state(t)
        return null_reference_n2(J_bar[1], np.zeros(6), Z[1], 0.0, xdot_r, np.zeros(6), q2, 0.0, q20, gain,
                                 0.1).v_r

    t = 0.4
    J_bar, Z, xdot_r, q2 = state(t)
    J_bar_dot = J1 + 0.4 * t * J0
    Z_dot = 0.3 * Z1
    xddot_r = np.cos(t + np.arange(6))
    ref = null_reference_n2(J_bar[1], J_bar_dot[1], Z[1], Z_dot[1], xdot_r, xddot_r, q2, 0.4 * t, q20, gain, 0.1)
    qdot = J_bar @ xdot_r + Z * ref.v_r
    np.testing.assert_allclose(qdot[1], -gain * (q2 - q20), rtol=1e-12)
    np.testing.assert_allclose(ref.vdot_r, (v_r(t + H) - v_r(t - H)) / (2 * H), rtol=1e-6)
    # Below min_abs_z the division is damped (1/Z -> Z/min_abs_z^2): finite, zero at Z_2 = 0, continuous through a
    # sign change of Z_2 (the former sign-keeping clamp jumped from -num/0.1 to +num/0.1), and still differentiated
    # exactly.
    numerator = J_bar[1] @ xdot_r + gain * (q2 - q20)
    tiny = null_reference_n2(J_bar[1], J_bar_dot[1], -1e-9, 1.0, xdot_r, xddot_r, q2, 0.0, q20, gain, 0.1)
    np.testing.assert_allclose(tiny.v_r, numerator * 1e-9 / 0.01, rtol=1e-9)
    below = [null_reference_n2(J_bar[1], np.zeros(6), z, 0.0, xdot_r, np.zeros(6), q2, 0.0, q20, gain, 0.1).v_r
             for z in (-0.1 - 1e-12, -0.1 + 1e-12, -1e-12, 1e-12, 0.1 - 1e-12, 0.1 + 1e-12)]
    np.testing.assert_allclose(below[0], below[1], rtol=1e-9)
    np.testing.assert_allclose(below[2], below[3], atol=1e-9)
    np.testing.assert_allclose(below[4], below[5], rtol=1e-9)

    def v_r_small(t):  # the same motion with Z_2 passing through 0 near t
        J_bar, Z, xdot_r, q2 = state(t)
        return null_reference_n2(J_bar[1], np.zeros(6), 0.05 * (t - 0.38), 0.0, xdot_r, np.zeros(6), q2, 0.0, q20,
                                 gain, 0.1).v_r

    small = null_reference_n2(J_bar[1], J_bar_dot[1], 0.05 * (t - 0.38), 0.05, xdot_r, xddot_r, q2, 0.4 * t, q20,
                              gain, 0.1)
    np.testing.assert_allclose(small.vdot_r, (v_r_small(t + H) - v_r_small(t - H)) / (2 * H), rtol=1e-6)


def test_activation_ramp_is_a_c1_smoothstep():
    assert activation_ramp(0.1, 0.2, 0.6) == (0.0, 0.0)
    assert activation_ramp(0.6, 0.2, 0.6) == (1.0, 0.0) and activation_ramp(5.0, 0.2, 0.6) == (1.0, 0.0)
    assert activation_ramp(0.4, 0.2, 0.6) == pytest.approx((0.5, 1.5 / 0.4))
    assert activation_ramp(0.3, 0.3, 0.3) == (1.0, 0.0)  # empty window: a step at t_on
    ts = np.linspace(0.2, 0.6, 4001)
    beta = np.array([activation_ramp(t, 0.2, 0.6)[0] for t in ts])
    beta_dot = np.array([activation_ramp(t, 0.2, 0.6)[1] for t in ts])
    assert np.all(np.diff(beta) >= 0)  # monotone: the adaptation-gain ramp keeps Theorem 1's argument
    np.testing.assert_allclose(np.gradient(beta, ts)[1:-1], beta_dot[1:-1], atol=1e-5)
    assert beta_dot[0] == pytest.approx(0.0) and beta_dot[-1] == pytest.approx(0.0, abs=1e-9)


def test_blended_null_reference_rate_is_the_time_derivative():
    """(1 - beta) v1 + beta v2 with v1, v2, beta smooth functions of t: vdot_r of the blend equals its FD."""
    v1, v2 = (lambda t: np.sin(3 * t)), (lambda t: 2 + t**2)
    dv1, dv2 = (lambda t: 3 * np.cos(3 * t)), (lambda t: 2 * t)

    def blended(t):
        beta, beta_dot = activation_ramp(t, 0.2, 0.6)
        return blend_null_references(NullReference(v1(t), dv1(t)), NullReference(v2(t), dv2(t)), beta, beta_dot)

    for t in (0.1, 0.25, 0.4, 0.55, 0.8):
        h = 1e-6
        fd = (blended(t + h).v_r - blended(t - h).v_r) / (2 * h)
        assert blended(t).vdot_r == pytest.approx(fd, rel=1e-6, abs=1e-8)
    assert blended(0.1) == NullReference(v1(0.1), dv1(0.1)) and blended(0.7) == NullReference(v2(0.7), dv2(0.7))


def test_sliding_vector():
    s = sliding_vector(np.arange(6.0), 2.5, np.ones(6), 0.5)
    np.testing.assert_array_equal(s, [-1, 0, 1, 2, 3, 4, 2.0])


@pytest.mark.parametrize("shape", ["tanh", "sat", "sign"])
def test_robust_term_shapes(shape):
    s = np.array([-1.0, -0.005, 0.0, 0.002, 0.02, 3.0, -0.01])
    delta = np.arange(1.0, 8.0)
    phi = 0.01
    expected = {"tanh": np.tanh(s / phi), "sat": np.clip(s / phi, -1, 1), "sign": np.sign(s)}[shape]
    np.testing.assert_allclose(robust_term(delta, s, phi, shape), -delta * expected, rtol=1e-15)
    with pytest.raises(ValueError):
        robust_term(delta, s, phi, "cubic")


def test_robust_gain_rate_dead_zone_and_leakage():
    s = np.array([-0.5, -0.01, 0.0, 0.009, 0.011, 2.0, -0.02])
    gamma = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    delta = np.full(7, 0.5)
    rate = robust_gain_rate(s, delta, gamma, dead_zone=0.01)
    expected = np.where(np.abs(s) > 0.01, gamma * np.abs(s), 0.0)
    np.testing.assert_allclose(rate, expected, rtol=1e-15)
    np.testing.assert_allclose(robust_gain_rate(s, delta, gamma, 0.01, leakage=0.3), expected - 0.15, rtol=1e-15)


def _random_estimators(rng, R=9):
    return [rng.normal(size=spec.theta_shape(R)) for spec in ESTIMATOR_SPECS]


def _random_phis(rng, R=9):
    phis = []
    for _ in ESTIMATOR_SPECS:
        x = rng.uniform(0.05, 1.0, R)
        phis.append(x / x.sum())
    return phis


def test_control_force_is_p16_p17(rng):
    thetas, phis = _random_estimators(rng), _random_phis(rng)
    A, Btx, Btv, Gx, Gv = fuzzy_estimates(thetas, phis)
    for est, theta, phi in zip((A, Btx, Btv, Gx, Gv), thetas, phis):
        np.testing.assert_allclose(est, np.einsum("ijl,l->ij", theta, phi), rtol=1e-13)
    nu_r, nudot_r, s = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
    K = rng.uniform(1, 10, 7)
    wrench, delta = rng.normal(size=6), rng.uniform(0, 2, 7)
    u = control_force(model_feedforward(A, Btx, Btv, Gx, Gv, nu_r, nudot_r), s, K, wrench,
                      robust_term(delta, s, 0.01))
    F_x = (A @ nudot_r)[:6] + (Btx @ nu_r[:6])[:6] + Btv[:6, 0] * nu_r[6] + Gx[:, 0] - K[:6] * s[:6] - wrench \
        - delta[:6] * np.tanh(s[:6] / 0.01)
    F_n = A[6] @ nudot_r + Btx[6] @ nu_r[:6] + Btv[6, 0] * nu_r[6] + Gv[0, 0] - K[6] * s[6] \
        - delta[6] * np.tanh(s[6] / 0.01)
    np.testing.assert_allclose(u, np.concatenate([F_x, [F_n]]), rtol=1e-12, atol=1e-12)
    # The exact-model form (flat B_tv, G_x and a (1,) G_v, as drake_afc.math.task_space_dynamics returns them).
    np.testing.assert_allclose(model_feedforward(A, Btx, Btv[:, 0], Gx[:, 0], Gv[0], nu_r, nudot_r),
                               model_feedforward(A, Btx, Btv, Gx, Gv, nu_r, nudot_r), rtol=1e-15)
    # No wrench feed-forward and no robust term: only feedforward - K s.
    ff = model_feedforward(A, Btx, Btv, Gx, Gv, nu_r, nudot_r)
    np.testing.assert_allclose(control_force(ff, s, K), ff - K * s, rtol=1e-15)


def test_weight_rates_match_element_form_loops(rng):
    """(paper 20) element form, written out with loops: dtheta_ijl = -gamma_i (s_row(i) b_j phi_l + sigma theta_ijl)."""
    R = 4
    thetas, phis = _random_estimators(rng, R), _random_phis(rng, R)
    s, nudot_r, xdot_r, v_r = rng.normal(size=7), rng.normal(size=7), rng.normal(size=6), float(rng.normal())
    rho = rng.uniform(0.1, 2.0, 7)
    base = [1.5, 2.0, 3.0, 40.0, 50.0]
    gains = row_gains(base, rho)
    sigma = 0.07
    rates = weight_rates(thetas, phis, s, nudot_r, xdot_r, v_r, gains, sigma)
    regressors = [nudot_r, xdot_r, np.array([v_r]), np.ones(1), np.ones(1)]
    for spec, g, theta, phi, b, rate in zip(ESTIMATOR_SPECS, base, thetas, phis, regressors, rates):
        expected = np.empty(theta.shape)
        for i, row in enumerate(spec.rows):
            for j in range(theta.shape[1]):
                for l in range(R):
                    gamma = g * rho[row]
                    expected[i, j, l] = -gamma * (s[row] * b[j] * phi[l] + sigma * theta[i, j, l])
        np.testing.assert_allclose(rate, expected, rtol=1e-13, atol=1e-15)


def test_state_layout_sizes_views_and_round_trip(rng):
    layout = AdaptiveStateLayout(9)
    assert layout.num_consequents == 945 and layout.size == 952
    assert AdaptiveStateLayout(5).size == 105 * 5 + 7
    thetas, delta = _random_estimators(rng), rng.normal(size=7)
    x = layout.pack(thetas, delta)
    back, d = layout.unpack(x)
    for a, b in zip(thetas, back):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(d, delta)
    back[0][1, 2, 3] = 42.0  # views, not copies
    assert x[layout.theta_slices[0]][(1 * 7 + 2) * 9 + 3] == 42.0
    with pytest.raises(ValueError):
        layout.unpack(np.zeros(951))
    with pytest.raises(ValueError):
        layout.pack([np.zeros((7, 7, 8))] + thetas[1:], delta)


def test_lyapunov_derivative_of_the_assembled_law(rng):
    """(paper 24)–(paper 31) with the actual law and update laws: for a plant that the fuzzy systems represent exactly
    (constant A* SPD, skew B* so A*dot - 2B* is skew, constant G*), the derivative of
    V = 1/2 s^T A* s + 1/2 sum (theta* - theta)^2 / gamma + 1/2 sum (delta_i - delta_hat_i)^2 / (gamma rho_i)
    (delta_i = 0) is -s^T K s - sum delta_hat s tanh(s/phi) + sum_{|s|>dz} delta_hat |s|: the cross terms
    cancel. Also the sigma-modification adds exactly -sigma sum (theta* - theta) theta."""
    R = 9
    L = rng.normal(size=(7, 7))
    A_star = L @ L.T + 7 * np.eye(7)
    S = rng.normal(size=(7, 7))
    B_star = S - S.T
    G_star = rng.normal(size=7)
    phis = _random_phis(rng, R)
    star = [np.einsum("ij,l->ijl", A_star, np.ones(R)), np.einsum("ij,l->ijl", B_star[:, :6], np.ones(R)),
            np.einsum("ij,l->ijl", B_star[:, 6:], np.ones(R)), np.einsum("ij,l->ijl", G_star[:6, None], np.ones(R)),
            np.einsum("ij,l->ijl", G_star[6:, None], np.ones(R))]  # theta* (any phi with sum 1 reproduces A*)
    thetas = _random_estimators(rng, R)
    delta_hat = rng.uniform(0.0, 1.0, 7)
    nu_r, nudot_r, s = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
    K = rng.uniform(1, 10, 7)
    rho = rng.uniform(0.5, 2.0, 7)
    base = [2.0, 3.0, 4.0, 50.0, 60.0]
    gains = row_gains(base, rho)
    gamma_robust, phi_bl, dz = 0.7, 0.05, 0.02
    s[2] = 0.01  # one row inside the dead zone
    nu = s + nu_r
    u = control_force(model_feedforward(*fuzzy_estimates(thetas, phis), nu_r, nudot_r), s, K, None,
                      robust_term(delta_hat, s, phi_bl))
    s_dot = np.linalg.solve(A_star, u - B_star @ nu - G_star - A_star @ nudot_r)  # plant (paper 13), F_ext = 0
    for sigma in (0.0, 0.3):
        rates = weight_rates(thetas, phis, s, nudot_r, nu_r[:6], float(nu_r[6]), gains, sigma)
        delta_rate = robust_gain_rate(s, delta_hat, gamma_robust * rho, dz)
        V_dot = s @ A_star @ s_dot  # + 1/2 s^T A*dot s = 0
        for g, theta_star, theta, rate in zip(gains, star, thetas, rates):
            V_dot -= np.sum((theta_star - theta) * rate / g)
        V_dot -= np.sum((0.0 - delta_hat) * delta_rate / (gamma_robust * rho))
        expected = (-s @ (K * s) - np.sum(delta_hat * s * np.tanh(s / phi_bl))
                    + np.sum(np.where(np.abs(s) > dz, delta_hat * np.abs(s), 0.0)))
        expected += sigma * sum(np.sum((ts - t) * t) for ts, t in zip(star, thetas))
        np.testing.assert_allclose(V_dot, expected, rtol=1e-9)


@pytest.mark.parametrize("sigma", [0.0, 0.2])
@pytest.mark.parametrize("shared", [True, False])
def test_update_law_buffer_equals_the_reference_functions(rng, sigma, shared):
    """UpdateLaw (the controller's hot path, B_tx|B_tv and G_x|G_v fused) equals weight_rates + robust_gain_rate."""
    R = 9
    layout = AdaptiveStateLayout(R)
    x = rng.normal(size=layout.size)
    x[layout.robust_slice] = rng.uniform(0, 1, 7)
    phis = _random_phis(rng, R)
    if shared:
        phis[2], phis[4] = phis[1], phis[3]
    s, nudot_r, nu_r = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
    s[3] = 0.001
    base, rho = [1.0, 2.0, 3.0, 40.0, 50.0], rng.uniform(0.1, 3.0, 7)
    law = UpdateLaw(layout, base, rho, sigma, robust_rate=0.5, dead_zone=0.01, robust_leakage=0.1)
    out = np.full(layout.size, np.nan)
    law.rates(x, phis, s, nudot_r, nu_r, out)
    thetas, delta = layout.unpack(x)
    expected = np.empty(layout.size)
    for sl, rate in zip(layout.theta_slices, weight_rates(thetas, phis, s, nudot_r, nu_r[:6], float(nu_r[6]),
                                                           row_gains(base, rho), sigma)):
        expected[sl] = rate.ravel()
    expected[layout.robust_slice] = robust_gain_rate(s, delta, 0.5 * rho, 0.01, 0.1)
    np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-15)


IIWA_LOWER = np.deg2rad([-170.0, -120.0, -170.0, -120.0, -170.0, -120.0, -175.0])
IIWA_UPPER = -IIWA_LOWER


def test_joint_limit_cost_hand_values():
    # n = 2, ranges 2 and 4 rad, mid-range 0: offsets [0.5, 2] -> curvature 1/(n r^2) = [1/8, 1/32]
    H, gradient, curvature = joint_limit_cost(np.array([0.5, 2.0]), np.array([-1.0, -2.0]), np.array([1.0, 2.0]))
    assert H == pytest.approx(0.5 * (0.25 / 8 + 4.0 / 32))
    np.testing.assert_allclose(gradient, [0.5 / 8, 2.0 / 32])
    np.testing.assert_allclose(curvature, [1 / 8, 1 / 32])
    H_mid, gradient_mid, _ = joint_limit_cost(np.zeros(2), np.array([-1.0, -2.0]), np.array([1.0, 2.0]))
    assert H_mid == 0.0 and not np.any(gradient_mid)
    H_limit, _, _ = joint_limit_cost(IIWA_UPPER, IIWA_LOWER, IIWA_UPPER)
    assert H_limit == pytest.approx(7 / (8 * 7))  # 1/(8n) per joint at a limit


def test_joint_limit_gradient_and_curvature_match_finite_differences(rng):
    q = rng.uniform(IIWA_LOWER, IIWA_UPPER)
    _, gradient, curvature = joint_limit_cost(q, IIWA_LOWER, IIWA_UPPER)
    h = 1e-6
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        plus, g_plus, _ = joint_limit_cost(q + e, IIWA_LOWER, IIWA_UPPER)
        minus, g_minus, _ = joint_limit_cost(q - e, IIWA_LOWER, IIWA_UPPER)
        assert gradient[i] == pytest.approx((plus - minus) / (2 * h), rel=1e-6, abs=1e-12)
        assert curvature[i] == pytest.approx((g_plus[i] - g_minus[i]) / (2 * h), rel=1e-6)


def test_joint_limit_reference_moves_away_from_a_limit():
    # Self-motion along joint 7 only (Z = e_7), joint 7 at 167 deg (8 deg from +175): v_r < 0, i.e. back.
    Z = np.zeros(7)
    Z[6] = 1.0
    q = np.deg2rad([10.0, 20.0, 30.0, 10.0, 50.0, 60.0, 167.0])
    null = null_reference_joint_limits(Z, np.zeros(7), q, np.zeros(7), IIWA_LOWER, IIWA_UPPER, 150.0)
    assert null.v_r < 0
    q[6] = -q[6]  # near the lower limit: forward
    assert null_reference_joint_limits(Z, np.zeros(7), q, np.zeros(7), IIWA_LOWER, IIWA_UPPER, 150.0).v_r > 0


def test_joint_limit_self_motion_descends_the_cost(rng):
    # The self-motion Z^T v_r changes H at the rate -(k / Lambda_v) (Z grad H)^2 <= 0, for any Z.
    for _ in range(20):
        q = rng.uniform(IIWA_LOWER, IIWA_UPPER)
        Z, lambda_v = rng.normal(size=7), rng.uniform(0.5, 2.0)
        _, gradient, _ = joint_limit_cost(q, IIWA_LOWER, IIWA_UPPER)
        null = null_reference_joint_limits(Z, np.zeros(7), q, np.zeros(7), IIWA_LOWER, IIWA_UPPER, 150.0, lambda_v)
        rate = gradient @ (Z * null.v_r)
        assert rate == pytest.approx(-150.0 / lambda_v * (Z @ gradient) ** 2, rel=1e-12)
        assert rate <= 0


def test_joint_limit_reference_rate_is_the_time_derivative(rng):
    q, qdot = rng.uniform(IIWA_LOWER, IIWA_UPPER), rng.normal(size=7)
    Z, Z_dot = rng.normal(size=7), rng.normal(size=7)
    null = null_reference_joint_limits(Z, Z_dot, q, qdot, IIWA_LOWER, IIWA_UPPER, 150.0, 1.3)
    h = 1e-6

    def v_at(t):
        return null_reference_joint_limits(Z + t * Z_dot, Z_dot, q + t * qdot, qdot, IIWA_LOWER, IIWA_UPPER, 150.0,
                                           1.3).v_r

    assert null.vdot_r == pytest.approx((v_at(h) - v_at(-h)) / (2 * h), rel=1e-6)
