"""Tests of the fuzzy layer (docs/method.md (Control law, Update laws); acceptance checks C1–C3 of docs/method.md (Claims))."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from drake_afc.math.fuzzy import (
    ESTIMATOR_SPECS,
    INIT_MODES,
    EstimatorSpec,
    GaussianRuleBase,
    estimate_matrix,
    estimate_matrix_times_vector,
    huang_chien_matrices,
    initial_weights,
    time_basis_rule_base,
    total_consequents,
    trajectory_tube_rule_base,
    weight_rate,
)

R = 9
MATRIX_SHAPES = [(7, 7), (7, 6), (7, 1), (6, 1), (1, 1)]


def _direct_strengths(centres, widths, u):
    """(paper 15) literally: product of Gaussians over normalisation, no log domain."""
    mu = np.exp(-(((u - centres) / widths) ** 2))  # (R, p) memberships
    prod = np.prod(mu, axis=1)
    return prod / prod.sum()


def _difference_form_strengths(centres, widths, u):
    """Independent reference for far inputs: relative log-strengths from the factored
    difference a_k - a_j = Σ_i (c_ij - c_ik)(2u_i - c_ij - c_ik)/σ_i^2 (no cancellation
    of the huge common term), with j the nearest rule."""
    dist = np.sum(((u - centres) / widths) ** 2, axis=1)
    j = int(np.argmin(dist))
    rel = np.sum((centres[j] - centres) * (2 * u - centres[j] - centres) / widths**2, axis=1)
    e = np.exp(-rel)
    return e / e.sum()


def _random_phi(rng, n=R):
    x = rng.uniform(0.05, 1.0, n)
    return x / x.sum()


@pytest.fixture
def rng():
    return np.random.default_rng(20240611)


# ---------------------------------------------------------------------------------------
# C1: firing strengths
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("p", [1, 7, 14])
@pytest.mark.parametrize("per_rule_widths", [False, True])
def test_c1_strengths_match_direct_formula_near_centres(rng, p, per_rule_widths):
    centres = rng.normal(size=(R, p))
    widths = rng.uniform(0.5, 2.0, size=(R, p) if per_rule_widths else (p,))
    rb = GaussianRuleBase(centres, widths)
    assert rb.num_rules == R and rb.num_inputs == p
    for _ in range(20):
        u = centres[rng.integers(R)] + 0.5 * rng.normal(size=p)
        phi = rb.firing_strengths(u)
        assert phi.shape == (R,)
        assert np.all(phi > 0.0) and np.all(phi <= 1.0)
        assert abs(phi.sum() - 1.0) < 1e-12
        ref = _direct_strengths(centres, widths, u)
        assert ref.sum() > 0  # the direct formula did not underflow here
        np.testing.assert_allclose(phi, ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("p", [1, 7, 14])
def test_c1_far_inputs_no_nan_and_normalised(rng, p):
    """1e3·σ from every centre: the direct formula underflows to 0/0, ours must not."""
    centres = rng.normal(size=(R, p))
    widths = rng.uniform(0.5, 2.0, size=p)
    rb = GaussianRuleBase(centres, widths)
    for sign in (+1.0, -1.0):
        direction = sign * rng.uniform(0.5, 1.0, size=p)
        direction /= np.linalg.norm(direction)
        u = centres.mean(axis=0) + 1e3 * widths * direction * np.sqrt(p) + sign * 3 * np.abs(centres).max()
        d = np.sqrt(np.sum(((u - centres) / widths) ** 2, axis=1))
        assert d.min() > 1e3  # far from all centres
        with np.errstate(invalid="ignore", under="ignore"):
            naive = _direct_strengths(centres, widths, u)
        assert np.all(np.isnan(naive))  # documents why the log domain is needed
        phi = rb.firing_strengths(u)
        assert np.all(np.isfinite(phi))
        assert np.all(phi >= 0.0) and np.all(phi <= 1.0)
        assert abs(phi.sum() - 1.0) < 1e-12
        assert np.argmax(phi) == np.argmin(d)
        np.testing.assert_allclose(phi, _difference_form_strengths(centres, widths, u),
                                   rtol=1e-9, atol=1e-300)


def test_c1_far_inputs_strictly_positive_when_representable(rng):
    """Far input with closely spaced centres: every true φ_j is representable, so each
    must be strictly inside (0, 1] and match the independent reference."""
    p = 7
    widths = rng.uniform(0.5, 2.0, size=p)
    centres = 1e-3 * widths * rng.normal(size=(R, p))
    rb = GaussianRuleBase(centres, widths)
    u = 1e3 * widths * np.array([1, -1, 1, 1, -1, 1, -1]) / np.sqrt(p)
    phi = rb.firing_strengths(u)
    assert np.all(phi > 0.0) and np.all(phi <= 1.0)
    assert abs(phi.sum() - 1.0) < 1e-12
    np.testing.assert_allclose(phi, _difference_form_strengths(centres, widths, u), rtol=1e-9)


def test_c1_common_offset_drops_out(rng):
    """A dimension in which all centres coincide shifts every log-strength equally (docs/method.md (Control law)),
    so moving u 1e3·σ along it must leave φ unchanged and strictly positive."""
    p = 3
    centres = rng.normal(size=(R, p))
    centres[:, 2] = 0.7
    widths = np.array([1.0, 1.5, 0.05])
    rb = GaussianRuleBase(centres, widths)
    u = np.array([0.1, -0.2, 0.7])
    phi0 = rb.firing_strengths(u)
    u_far = u + np.array([0.0, 0.0, 1e3 * widths[2]])
    phi = rb.firing_strengths(u_far)
    assert np.all(phi > 0.0)
    assert abs(phi.sum() - 1.0) < 1e-12
    # Each a_j now carries a common ~1e6 term, so its O(1) differences keep only about
    # eps·1e6 ≈ 1e-10 absolute accuracy: that is the conditioning of the docs/method.md (Control law) formula.
    np.testing.assert_allclose(phi, phi0, rtol=1e-9, atol=1e-15)


def test_single_rule_is_always_one():
    rb = GaussianRuleBase([[0.0, 1.0]], [0.1, 0.1])
    np.testing.assert_array_equal(rb.firing_strengths([1e5, -1e5]), [1.0])


def test_strengths_are_fresh_arrays_and_inputs_copied(rng):
    centres = rng.normal(size=(R, 2))
    rb = GaussianRuleBase(centres, [1.0, 1.0])
    phi1 = rb.firing_strengths([0.0, 0.0])
    phi1_copy = phi1.copy()
    rb.firing_strengths([3.0, -3.0])
    np.testing.assert_array_equal(phi1, phi1_copy)
    centres[:] = 100.0  # caller mutates its array; the rule base owns a copy
    np.testing.assert_array_equal(rb.firing_strengths([0.0, 0.0]), phi1_copy)
    with pytest.raises(ValueError):
        rb.centres[0, 0] = 1.0  # read-only view


# ---------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad, message", [(0.0, "strictly positive"), (-1.0, "strictly positive"),
                                          (np.nan, "finite"), (np.inf, "finite")])
def test_bad_widths_rejected(bad, message):
    widths = np.array([1.0, bad, 1.0])
    with pytest.raises(ValueError, match=message):
        GaussianRuleBase(np.zeros((R, 3)), widths)


def test_bad_shapes_rejected():
    with pytest.raises(ValueError, match=r"centres .*\(R, p\)"):
        GaussianRuleBase(np.zeros(5), np.ones(5))
    with pytest.raises(ValueError, match="R >= 1"):
        GaussianRuleBase(np.zeros((0, 3)), np.ones(3))
    with pytest.raises(ValueError, match="widths must have shape"):
        GaussianRuleBase(np.zeros((R, 3)), np.ones(4))
    with pytest.raises(ValueError, match="widths must have shape"):
        GaussianRuleBase(np.zeros((R, 3)), np.ones((R + 1, 3)))
    with pytest.raises(ValueError, match="centres must be finite"):
        GaussianRuleBase(np.full((R, 3), np.nan), np.ones(3))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_rejected(rng, bad):
    rb = GaussianRuleBase(rng.normal(size=(R, 7)), np.ones(7))
    u = np.zeros(7)
    u[3] = bad
    with pytest.raises(ValueError, match="NaN or inf"):
        rb.firing_strengths(u)


def test_wrong_input_shape_rejected(rng):
    rb = GaussianRuleBase(rng.normal(size=(R, 7)), np.ones(7))
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        rb.firing_strengths(np.zeros(6))


# ---------------------------------------------------------------------------------------
# Premise builders (docs/method.md (Control law))
# ---------------------------------------------------------------------------------------
def test_time_basis_rule_base():
    T = 6.0
    rb = time_basis_rule_base(T, num_rules=9)
    assert rb.num_rules == 9 and rb.num_inputs == 1
    np.testing.assert_allclose(rb.centres[:, 0], [(j - 1) * T / 8 for j in range(1, 10)], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rb.widths, [T / 8])
    # the rule centred at t_j fires hardest at t_j; scalar input accepted for p = 1
    for j, tj in enumerate(rb.centres[:, 0]):
        assert np.argmax(rb.firing_strengths(tj)) == j
    assert time_basis_rule_base(2.0, num_rules=5).widths[0] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="horizon_s"):
        time_basis_rule_base(0.0)
    with pytest.raises(ValueError, match="horizon_s"):
        time_basis_rule_base(np.nan)
    with pytest.raises(ValueError, match="num_rules"):
        time_basis_rule_base(3.0, num_rules=1)


def test_trajectory_tube_rule_base_centres_and_min_width_rule(rng):
    t = np.linspace(0.0, 3.0, R)
    samples = np.column_stack([
        0.8 * t,                      # spread 2.4 -> 2.4/8 = 0.3 > min width
        np.full(R, 0.3),              # constant -> min width
        0.2 + 0.01 * np.sin(t),       # tiny spread -> min width
        -1.6 * t,                     # spread 4.8 -> 0.6
    ])
    min_widths = np.array([0.05, 0.05, 0.1, 0.05])
    rb = trajectory_tube_rule_base(samples, min_widths)
    np.testing.assert_array_equal(rb.centres, samples)
    np.testing.assert_allclose(rb.widths, [0.3, 0.05, 0.1, 0.6], rtol=1e-14)
    # scalar min width broadcasts
    np.testing.assert_allclose(trajectory_tube_rule_base(samples, 0.5).widths, [0.5, 0.5, 0.5, 0.6])
    # nearest-centre behaviour along the plan
    for j in range(R):
        assert np.argmax(rb.firing_strengths(samples[j])) == j
    with pytest.raises(ValueError, match="min_widths"):
        trajectory_tube_rule_base(samples, [0.05, 0.0, 0.1, 0.05])
    with pytest.raises(ValueError, match="min_widths"):
        trajectory_tube_rule_base(samples, [0.05, 0.05])
    with pytest.raises(ValueError, match="R >= 2"):
        trajectory_tube_rule_base(samples[:1], min_widths)


# ---------------------------------------------------------------------------------------
# C2: einsum estimate == Huang–Chien W^T Phi
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", MATRIX_SHAPES)
def test_huang_chien_layout_matches_section_5_4(rng, shape):
    p, q = shape
    theta = rng.normal(size=(p, q, R))
    phi = _random_phi(rng)
    W, Phi = huang_chien_matrices(theta, phi)
    assert W.shape == (p * q * R, p) and Phi.shape == (p * q * R, q)
    W_ref = np.zeros_like(W)
    Phi_ref = np.zeros_like(Phi)
    for r, (i, j, l) in enumerate(itertools.product(range(p), range(q), range(R))):
        W_ref[r, i] = theta[i, j, l]
        Phi_ref[r, j] = phi[l]
    np.testing.assert_array_equal(W, W_ref)
    np.testing.assert_array_equal(Phi, Phi_ref)


@pytest.mark.parametrize("shape", MATRIX_SHAPES)
def test_c2_estimate_equals_huang_chien(rng, shape):
    p, q = shape
    for _ in range(5):
        theta = rng.normal(size=(p, q, R))
        phi = _random_phi(rng)
        A = estimate_matrix(theta, phi)
        assert A.shape == (p, q)
        W, Phi = huang_chien_matrices(theta, phi)
        np.testing.assert_allclose(A, W.T @ Phi, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(A, np.einsum("ijl,l->ij", theta, phi), rtol=1e-13, atol=1e-14)
        b = rng.normal(size=q)
        Ab = estimate_matrix_times_vector(theta, phi, b)
        assert Ab.shape == (p,)
        np.testing.assert_allclose(Ab, A @ b, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(Ab, np.einsum("ijl,l,j->i", theta, phi, b), rtol=1e-13, atol=1e-14)
        if q == 1:  # G estimators: b is the scalar 1
            np.testing.assert_allclose(estimate_matrix_times_vector(theta, phi, 1.0), A[:, 0], rtol=1e-15)


def test_scalar_b_needs_single_column(rng):
    with pytest.raises(ValueError, match="q = 1"):
        estimate_matrix_times_vector(rng.normal(size=(7, 6, R)), _random_phi(rng), 1.0)


# ---------------------------------------------------------------------------------------
# C3: the update law cancels the Lyapunov cross term (docs/method.md (Update laws))
# ---------------------------------------------------------------------------------------
def _gain_variants(rng, p, q):
    return {
        "scalar": 3.7,
        "per_row": rng.uniform(0.01, 10.0, size=(p, 1, 1)),
        "full": rng.uniform(0.01, 10.0, size=(p, q, R)),
    }


def _cross_and_adaptation_terms(Wt, s, b, phi, theta_dot, gain):
    """tr(W̃ᵀ Φ b sᵀ) and tr(W̃ᵀ Q Ẇ) in the explicit Huang–Chien layout."""
    p, q, _ = Wt.shape
    b_vec = np.atleast_1d(np.asarray(b, dtype=float))
    Wt_hc, Phi = huang_chien_matrices(Wt, phi)
    Wdot_hc, _ = huang_chien_matrices(theta_dot, phi)
    Q = np.diag(1.0 / np.broadcast_to(gain, Wt.shape).ravel())
    cross = np.trace(Wt_hc.T @ Phi @ np.outer(b_vec, s))
    adapt = np.trace(Wt_hc.T @ Q @ Wdot_hc)
    return cross, adapt


@pytest.mark.parametrize("shape", MATRIX_SHAPES)
@pytest.mark.parametrize("gain_kind", ["scalar", "per_row", "full"])
def test_c3_update_cancels_cross_term(rng, shape, gain_kind):
    p, q = shape
    for _ in range(5):
        gain = _gain_variants(rng, p, q)[gain_kind]
        Wt = rng.normal(size=(p, q, R))
        s = rng.normal(size=p)
        b = rng.normal(size=q) if q > 1 or rng.random() < 0.5 else 1.0
        phi = _random_phi(rng)
        theta_dot = weight_rate(gain, s, b, phi)
        assert theta_dot.shape == (p, q, R)
        cross, adapt = _cross_and_adaptation_terms(Wt, s, b, phi, theta_dot, gain)
        assert abs(cross) > 1e-6  # non-trivial check
        assert abs(cross + adapt) <= 1e-12 * max(abs(cross), abs(adapt))
        # element-wise form of the same identity
        b_vec = np.atleast_1d(b)
        direct = np.sum(Wt * np.einsum("i,j,l->ijl", s, b_vec, phi)) + np.sum(Wt * theta_dot / gain)
        assert abs(direct) <= 1e-12 * abs(cross)


@pytest.mark.parametrize("shape", [(7, 7), (6, 1)])
def test_element_form_is_structural_part_of_full_product(rng, shape):
    """docs/method.md (Update laws): the element form is -Q^{-1} Φ b sᵀ restricted to the sparsity pattern of W_A."""
    p, q = shape
    gain = rng.uniform(0.1, 5.0, size=(p, q, R))
    s, b, phi = rng.normal(size=p), rng.normal(size=q), _random_phi(rng)
    W_pattern, Phi = huang_chien_matrices(np.ones((p, q, R)), phi)
    full = -np.diag(gain.ravel()) @ Phi @ np.outer(b, s)
    Wdot_hc, _ = huang_chien_matrices(weight_rate(gain, s, b, phi), phi)
    np.testing.assert_allclose(Wdot_hc, full * W_pattern, rtol=1e-13, atol=1e-15)


def test_weight_rate_value_and_sign(rng):
    p, q = 7, 6
    s, b, phi = rng.normal(size=p), rng.normal(size=q), _random_phi(rng)
    rate = weight_rate(2.5, s, b, phi)
    np.testing.assert_allclose(rate, -2.5 * np.einsum("i,j,l->ijl", s, b, phi), rtol=1e-15)
    # G estimator: b is the scalar 1, q = 1
    rate_g = weight_rate(4.0, s[:6], 1.0, phi)
    assert rate_g.shape == (6, 1, R)
    np.testing.assert_allclose(rate_g[:, 0, :], -4.0 * np.outer(s[:6], phi), rtol=1e-15)


@pytest.mark.parametrize("gain_kind", ["scalar", "per_row", "full"])
def test_sigma_modification_term(rng, gain_kind):
    p, q = 7, 7
    gain = _gain_variants(rng, p, q)[gain_kind]
    s, b, phi = rng.normal(size=p), rng.normal(size=q), _random_phi(rng)
    theta = rng.normal(size=(p, q, R))
    sigma = 0.3
    plain = weight_rate(gain, s, b, phi)
    mod = weight_rate(gain, s, b, phi, theta=theta, sigma=sigma)
    np.testing.assert_allclose(mod - plain, -sigma * gain * theta, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(mod, -gain * (np.einsum("i,j,l->ijl", s, b, phi) + sigma * theta),
                               rtol=1e-13, atol=1e-15)
    # Lyapunov bracket then equals -σ tr(W̃ᵀ Ŵ) instead of 0
    Wt = rng.normal(size=(p, q, R))
    cross, adapt = _cross_and_adaptation_terms(Wt, s, b, phi, mod, gain)
    np.testing.assert_allclose(cross + adapt, -sigma * np.sum(Wt * theta), rtol=1e-10)
    with pytest.raises(ValueError, match="theta"):
        weight_rate(gain, s, b, phi, sigma=sigma)
    with pytest.raises(ValueError, match="sigma"):
        weight_rate(gain, s, b, phi, theta=theta, sigma=-0.1)
    with pytest.raises(ValueError, match="theta must have shape"):
        weight_rate(gain, s, b, phi, theta=theta[:, :, :-1], sigma=sigma)


def test_per_row_gain_broadcasting(rng):
    p, q = 7, 6
    rho = np.array([1, 1, 1, 1.7e-3, 1.7e-3, 1.7e-3, 1 / 3])
    gain_row = (5.0 * rho).reshape(-1, 1, 1)
    s, b, phi = rng.normal(size=p), rng.normal(size=q), _random_phi(rng)
    rate_row = weight_rate(gain_row, s, b, phi)
    rate_full = weight_rate(np.broadcast_to(gain_row, (p, q, R)).copy(), s, b, phi)
    np.testing.assert_allclose(rate_row, rate_full, rtol=1e-15, atol=0)
    unit = weight_rate(1.0, s, b, phi)
    for i in range(p):
        np.testing.assert_allclose(rate_row[i], 5.0 * rho[i] * unit[i], rtol=1e-15)
    # a 1-D per-row gain would broadcast along the rule axis: refused
    with pytest.raises(ValueError, match="reshape"):
        weight_rate(np.ones(R), s, b, phi)


# ---------------------------------------------------------------------------------------
# Initial weights (docs/method.md (Control law))
# ---------------------------------------------------------------------------------------
def test_initial_weights_modes_shapes_ranges_and_seeding():
    shape = (7, 6, R)
    z = initial_weights(shape, "zero")
    assert z.shape == shape and not z.any()

    lit = initial_weights(shape, "literal_uniform", rng=np.random.default_rng(1))
    assert lit.shape == shape and lit.min() >= 0.0 and lit.max() < 1.0
    assert lit.max() > 0.9 and lit.min() < 0.1  # really U[0,1], not scaled

    scale = np.array([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3, 1e-3])
    sc = initial_weights(shape, "scaled_uniform", row_scale=scale, rng=np.random.default_rng(2))
    assert sc.shape == shape
    for i in range(7):
        assert sc[i].min() >= 0.0 and sc[i].max() <= scale[i]
        assert sc[i].max() > 0.5 * scale[i]
    # row scaling applied to the same uniform draw
    np.testing.assert_allclose(sc, initial_weights(shape, "literal_uniform", rng=np.random.default_rng(2))
                               * scale.reshape(-1, 1, 1), rtol=1e-15)

    a = initial_weights(shape, "literal_uniform", rng=np.random.default_rng(42))
    b = initial_weights(shape, "literal_uniform", rng=np.random.default_rng(42))
    c = initial_weights(shape, "literal_uniform", rng=np.random.default_rng(43))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    np.testing.assert_array_equal(initial_weights(shape, "literal_uniform", rng=42), a)


def test_initial_weights_errors():
    with pytest.raises(ValueError) as exc:
        initial_weights((7, 7, R), "gaussian")
    for mode in INIT_MODES:
        assert mode in str(exc.value)
    with pytest.raises(ValueError, match="rng"):
        initial_weights((7, 7, R), "literal_uniform")
    with pytest.raises(ValueError, match="row_scale"):
        initial_weights((7, 7, R), "scaled_uniform", rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="row_scale"):
        initial_weights((7, 7, R), "scaled_uniform", row_scale=np.ones(6), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="shape"):
        initial_weights((7, 7), "zero")


# ---------------------------------------------------------------------------------------
# The paper's five estimators (docs/method.md (Control law))
# ---------------------------------------------------------------------------------------
def test_estimator_specs_and_945_consequents():
    specs = {spec.name: spec for spec in ESTIMATOR_SPECS}
    assert list(specs) == ["A_t", "B_tx", "B_tv", "G_x", "G_v"]
    assert specs["A_t"].shape == (7, 7) and specs["A_t"].rows == tuple(range(7))
    assert specs["B_tx"].shape == (7, 6) and specs["B_tx"].rows == tuple(range(7))
    assert specs["B_tv"].shape == (7, 1) and specs["B_tv"].rows == tuple(range(7))
    assert specs["G_x"].shape == (6, 1) and specs["G_x"].rows == tuple(range(6))
    assert specs["G_v"].shape == (1, 1) and specs["G_v"].rows == (6,)
    assert sum(sp.shape[0] * sp.shape[1] for sp in ESTIMATOR_SPECS) == 105  # fuzzy systems
    assert total_consequents(9) == 945
    assert sum(int(np.prod(sp.theta_shape(9))) for sp in ESTIMATOR_SPECS) == 945
    with pytest.raises(Exception):
        specs["A_t"].name = "x"  # frozen
    with pytest.raises(ValueError, match="rows"):
        EstimatorSpec("bad", (0, 1), (3, 1))


def test_estimator_rows_select_sliding_variable(rng):
    """The rows of each spec pick the right part of s for its update law."""
    s = rng.normal(size=7)
    phi = _random_phi(rng)
    specs = {spec.name: spec for spec in ESTIMATOR_SPECS}
    for name in ("G_x", "G_v"):
        sp = specs[name]
        rate = weight_rate(1.0, s[list(sp.rows)], 1.0, phi)
        assert rate.shape == sp.theta_shape(R)
    np.testing.assert_allclose(weight_rate(1.0, s[list(specs["G_v"].rows)], 1.0, phi)[0, 0], -s[6] * phi)
