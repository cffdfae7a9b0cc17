"""The sampled law at its tick (drake_afc.math.adaptive_law): the tick normalisation keeps one forward-Euler tick of
the update laws stable whatever the gains and the task inertia and leaves small gains as they are; the damping rates
are capped at 1 / h, the robust term's boundary layer widened where its slope would exceed the tick's share, and N2's
division by Z_2 damped where its sensitivity to the self-motion would."""

import numpy as np
import pytest

from drake_afc.math.adaptive_law import (
    N2_TICK_MARGIN,
    ROBUST_TICK_MARGIN,
    AdaptiveStateLayout,
    UpdateLaw,
    adaptation_row_gains,
    bounded_rate_task_damping,
    row_gain_table,
    row_gains,
    robust_layer_factor,
    robust_layer_weights,
    tick_boundary_layer,
    damped_inverse,
    tick_damping,
    tick_joint2_min_abs_z,
    tick_normalisation,
)
from drake_afc.math.fuzzy import ESTIMATOR_SPECS
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy

H = 1e-3  # s, a robot's 1 kHz tick


def _random_task_inertia(rng) -> np.ndarray:
    """An SPD 6x6 with the spread of an arm's task inertia (~0.01 to ~200, strongly coupled)."""
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    return Q @ np.diag(10.0 ** rng.uniform(-2.0, 2.3, size=6)) @ Q.T


def _tick_matrix(Lambda: np.ndarray, K: np.ndarray, feedforward_gain: np.ndarray, h: float) -> np.ndarray:
    """One tick of s and the feed-forward error e = F_hat - F: Lambda sdot = e - K s with the force held, and
    e <- e - h Gamma s (the update laws' effect on the feed-forward, Gamma its gain on s)."""
    n = K.shape[0]
    L_inv = np.linalg.inv(Lambda)
    return np.block([[np.eye(n) - h * L_inv @ K, h * L_inv], [-h * feedforward_gain, np.eye(n)]])


def _spectral_radius(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def test_the_normalised_tick_is_stable_for_any_gain_and_task_inertia_where_the_raw_one_is_not():
    rng = np.random.default_rng(3)
    raw_unstable = 0
    for _ in range(300):
        Lambda = _random_task_inertia(rng)
        K = bounded_rate_task_damping(10.0 ** rng.uniform(0.5, 4.0, size=6), Lambda, 1.0 / H, 100.0)
        assert np.max(np.linalg.eigvals(H * np.linalg.solve(Lambda, K)).real) <= 1.0 + 1e-9  # the rate limit at 1/h
        c = 10.0 ** rng.uniform(1.0, 7.0, size=6)  # the laws' gains on s, up to far beyond the tick's bound
        raw = _spectral_radius(_tick_matrix(Lambda, K, np.diag(c), H))
        raw_unstable += raw > 1.0
        P = tick_normalisation(np.concatenate([c, [1.0]]), np.block([[K, np.zeros((6, 1))], [np.zeros((1, 6)), 600.0]]),
                               H)
        assert _spectral_radius(_tick_matrix(Lambda, K, P[:6, :6] @ np.diag(c), H)) < 1.0
        # the normalised gain is the laws' gain in series with (margin / h) K: SPD and below both
        gain = P[:6, :6] @ np.diag(c)
        np.testing.assert_allclose(gain, gain.T, rtol=1e-8, atol=1e-8 * np.max(np.abs(gain)))
        assert np.min(np.linalg.eigvalsh(np.diag(c) - 0.5 * (gain + gain.T))) > -1e-6 * np.max(c)
        assert np.min(np.linalg.eigvalsh(0.5 / H * K - 0.5 * (gain + gain.T))) > -1e-6 * np.max(c)
    assert raw_unstable > 100  # the draws really test the normalisation


def test_the_paper_start_posture_gains_diverge_raw_at_1khz_and_not_normalised():
    """paper_fig3's q(0): the working set's G-rows alone (adaptation.gain_G_x rho_i) give one 1 kHz tick a spectral
    radius above 1 (the divergence within 5 ms that the sampled run had before the normalisation)."""
    from drake_afc.plant_builder import build_nominal_plant
    from drake_afc.systems.projector import TaskNullSpaceProjector

    config = AdaptiveFuzzy()
    projector = TaskNullSpaceProjector(build_nominal_plant())
    d = projector.compute(np.deg2rad([10.0, 20.0, 30.0, 10.0, 50.0, 60.0, 70.0]), np.zeros(7))
    damping, adaptation = config.damping, config.adaptation
    K = bounded_rate_task_damping(np.array(damping.task), d.Lambda_x, damping.rate_limit, damping.rate_floor)
    c = adaptation.gain_G_x * np.array(adaptation.row_scale[:6])
    assert _spectral_radius(_tick_matrix(d.Lambda_x, K, np.diag(c), H)) > 2.0
    K7 = np.block([[K, np.zeros((6, 1))], [np.zeros((1, 6)), damping.null_space]])
    P = tick_normalisation(np.concatenate([c, [adaptation.gain_G_v * adaptation.row_scale[6]]]), K7, H)
    assert _spectral_radius(_tick_matrix(d.Lambda_x, K, P[:6, :6] @ np.diag(c), H)) < 1.0
    # the cut falls on the light wrist's rotational rows; the translational rows keep most of their gain
    assert np.all(np.diag(P)[:3] > 0.5) and np.all(np.diag(P)[4:6] < 0.5)


def test_small_gains_are_left_as_they_are():
    K = np.diag([3000.0, 3000.0, 20000.0, 400.0, 10.0, 40.0, 600.0])
    P = tick_normalisation(np.full(7, 1e-3), K, H)
    np.testing.assert_allclose(P, np.eye(7), atol=1e-6)
    np.testing.assert_array_equal(tick_normalisation(np.zeros(7), K, H), np.eye(7))


@pytest.mark.parametrize("period, margin", [(0.0, 0.5), (-1e-3, 0.5), (np.nan, 0.5), (1e-3, 0.0), (1e-3, 1.0)])
def test_a_bad_period_or_margin_is_refused(period, margin):
    with pytest.raises(ValueError):
        tick_normalisation(np.ones(7), np.eye(7), period, margin)


def test_the_row_gains_are_how_fast_the_laws_move_the_feedforward_against_s():
    """c_i = d/dt(feed-forward_i) / (-s_i) for s along row i: checked against the update laws themselves."""
    rng = np.random.default_rng(5)
    num_rules = 4
    layout = AdaptiveStateLayout(num_rules)
    gains = row_gains([1.0, 2.0, 3.0, 50.0, 40.0], rng.uniform(0.5, 5.0, size=7))
    update = UpdateLaw(layout, [1.0, 2.0, 3.0, 50.0, 40.0], np.ones(7))
    update.row_gains = gains
    phi_a, phi_b = rng.dirichlet(np.ones(num_rules)), rng.dirichlet(np.ones(num_rules))
    phis = (phi_a, phi_b, phi_b, phi_a, phi_a)
    nu_r, nudot_r = rng.normal(size=7), rng.normal(size=7) * 5.0
    c = adaptation_row_gains(row_gain_table(gains), phis, nu_r, nudot_r)
    x = np.zeros(layout.size)
    for i in range(7):
        s = np.zeros(7)
        s[i] = 1e-3
        rates = update.rates(x, phis, s, nudot_r, nu_r, np.zeros(layout.size))
        thetas = layout.thetas(rates)  # the consequents' rates, shaped per estimator
        regressors = (nudot_r, nu_r[:6], nu_r[6:7], np.ones(1), np.ones(1))
        feedforward_rate = np.zeros(7)
        for spec, theta_rate, phi, b in zip(ESTIMATOR_SPECS, thetas, phis, regressors):
            feedforward_rate[list(spec.rows)] += (theta_rate @ phi) @ b
        np.testing.assert_allclose(feedforward_rate[i], -c[i] * s[i], rtol=1e-12)
        assert np.all(np.abs(np.delete(feedforward_rate, i)) < 1e-12)  # each law acts on its own row's s


def test_normalise_mixes_the_rows_of_every_consequent_and_leaves_the_robust_gains():
    rng = np.random.default_rng(7)
    layout = AdaptiveStateLayout(3)
    update = UpdateLaw(layout, [1.0] * 5, np.ones(7))
    rates = rng.normal(size=layout.size)
    P = np.eye(7) + 0.1 * rng.normal(size=(7, 7))
    out = update.normalise(P, rates.copy())
    for before, after in zip(layout.thetas(rates)[:3], layout.thetas(out)[:3]):
        np.testing.assert_allclose(after.reshape(7, -1), P @ before.reshape(7, -1), rtol=1e-12)
    g_before = np.vstack([layout.thetas(rates)[3].reshape(6, -1), layout.thetas(rates)[4].reshape(1, -1)])
    g_after = np.vstack([layout.thetas(out)[3].reshape(6, -1), layout.thetas(out)[4].reshape(1, -1)])
    np.testing.assert_allclose(g_after, P @ g_before, rtol=1e-12)
    np.testing.assert_array_equal(out[layout.robust_slice], rates[layout.robust_slice])


@pytest.mark.parametrize("rate_limit, rate_floor", [(1000.0, 100.0), (1000.0, 0.0), (0.0, 100.0), (0.0, 0.0)])
def test_the_compiled_step_equals_the_reference(rate_limit, rate_floor):
    """compiled_law.tick_normalise (the compiled backend's step) against tick_normalisation + UpdateLaw.normalise,
    with the damping of bounded_rate_task_damping, on random inputs."""
    from drake_afc.math import compiled_law

    rng = np.random.default_rng(11)
    num_rules = 5
    layout = AdaptiveStateLayout(num_rules)
    update = UpdateLaw(layout, [1.0, 2.0, 3.0, 640.0, 640.0], rng.uniform(1.0, 1000.0, size=7))
    for _ in range(20):
        Lambda = _random_task_inertia(rng)
        damping = np.concatenate([10.0 ** rng.uniform(0.5, 4.0, size=6), [600.0]])
        phi_a, phi_b = rng.dirichlet(np.ones(num_rules)), rng.dirichlet(np.ones(num_rules))
        nu_r, nudot_r = rng.normal(size=7), rng.normal(size=7) * 10.0
        ramp = float(rng.uniform(0.2, 1.0))
        rates = rng.normal(size=layout.size)
        c = ramp * adaptation_row_gains(update.gain_table, (phi_a, phi_b, phi_b, phi_a, phi_a), nu_r, nudot_r)
        K = np.diag(damping)
        K[:6, :6] = bounded_rate_task_damping(damping[:6], Lambda, rate_limit, rate_floor)
        P_ref = tick_normalisation(c, K, H)
        expected = update.normalise(P_ref, rates.copy())
        P = np.zeros((7, 7))
        ok = compiled_law.tick_normalise(damping, rate_limit, rate_floor, Lambda, update.gain_table,
                                         np.vstack([phi_a, phi_b]), nu_r, nudot_r, ramp, H / 0.5, rates, P)
        assert ok
        np.testing.assert_allclose(P, P_ref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(rates, expected, rtol=1e-9, atol=1e-12 * np.max(np.abs(expected)))


def test_the_compiled_step_refuses_a_matrix_that_is_not_positive_definite():
    from drake_afc.math import compiled_law

    layout = AdaptiveStateLayout(3)
    rates = np.ones(layout.size)
    ok = compiled_law.tick_normalise(np.full(7, 10.0), 1000.0, 0.0, -np.eye(6), np.ones((5, 7)), np.ones((2, 3)) / 3,
                                     np.zeros(7), np.zeros(7), 1.0, 2e-3, rates, np.zeros((7, 7)))
    assert not ok and np.all(rates == 1.0)


def test_a_sampled_controller_readies_the_tick_kernel_and_the_continuous_path_does_not_compile_it(monkeypatch):
    """tick_normalise is compiled for sampled controllers only (a cold compile costs seconds the continuous paper
    run does not need), at construction, so that a compile failure is a clear error there."""
    from drake_afc.diagram import build_diagram
    from drake_afc.math import compiled_law
    from drake_afc.scenario import load_scenario

    assert not set(compiled_law._TICK_KERNEL_CALLS) & set(compiled_law._KERNEL_CALLS)
    monkeypatch.setattr(compiled_law, "_tick_kernels_ready", False)  # as in a new process
    build_diagram(load_scenario("diagrams/paper_fig3.yaml"))
    assert not compiled_law._tick_kernels_ready  # the continuous controller does not ready it
    build_diagram(load_scenario("diagrams/paper_fig3.yaml", ["control_period=0.001"]))
    assert compiled_law._tick_kernels_ready


# --- the damping and the robust term at the tick (adaptive_law.tick_damping, robust_layer_weights) -----------------


def test_the_damping_rates_are_capped_at_one_over_the_tick():
    assert tick_damping(1000.0, 600.0, 1e-3) == (1000.0, 600.0)  # 1 kHz: the defaults as they are
    assert tick_damping(1000.0, 600.0, 4e-3) == (250.0, 250.0)
    assert tick_damping(0.0, 600.0, 4e-3) == (0.0, 250.0)  # no rate limit (the constant K): left off
    with pytest.raises(ValueError, match="period"):
        tick_damping(1000.0, 600.0, 0.0)


def _random_arm(rng):
    """(J 6x7, M^-1 7x7) with an arm's spread: a random SPD M (eigenvalues 0.01-10 kg m^2) and a random J."""
    Q, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    M = Q @ np.diag(10.0 ** rng.uniform(-2.0, 1.0, size=7)) @ Q.T
    return rng.normal(size=(6, 7)) * 10.0 ** rng.uniform(-1.0, 0.5), np.linalg.inv(M)


def test_the_widened_boundary_layer_keeps_the_robust_slope_inside_the_tick_share():
    """300 random arms, robust gains (log-uniform 1e-3..100) and ticks (0.1..10 ms): with the per-row layers
    h lambda_max(Lambda^-1 diag(delta_hat / phi_i)) <= ROBUST_TICK_MARGIN, the task/null inertia
    Lambda = diag(Lambda_x, Lambda_v) with Lambda_x^-1 = J M^-1 J^T + lambda^2 I; with the plain phi it exceeds
    the tick's whole bound (2) in many draws."""
    rng = np.random.default_rng(5)
    beyond = 0
    for _ in range(300):
        J, M_inv = _random_arm(rng)
        damping, Lambda_v = rng.choice([0.0, 1e-4]), 10.0 ** rng.uniform(-1.0, 1.0)
        h, phi = 10.0 ** rng.uniform(-4.0, -2.0), 0.05
        delta_hat = 10.0 ** rng.uniform(-3.0, 2.0, size=7)
        inverse_inertia = np.zeros((7, 7))
        inverse_inertia[:6, :6] = J @ M_inv @ J.T + damping * np.eye(6)
        inverse_inertia[6, 6] = 1.0 / Lambda_v
        layer = tick_boundary_layer(phi, delta_hat, robust_layer_weights(J, M_inv, damping, Lambda_v, h))
        assert np.all(layer >= phi)
        widened = h * np.max(np.linalg.eigvals(inverse_inertia @ np.diag(delta_hat / layer)).real)
        assert widened <= ROBUST_TICK_MARGIN * (1.0 + 1e-9)
        beyond += h * np.max(np.linalg.eigvals(inverse_inertia @ np.diag(delta_hat / phi)).real) > 2.0
    assert beyond > 100


def test_small_robust_gains_keep_the_boundary_layer():
    rng = np.random.default_rng(6)
    J, M_inv = _random_arm(rng)
    weights = robust_layer_weights(J, M_inv, 0.0, 1.0, 1e-3)
    delta_hat = 0.5 * 0.05 / weights  # half the slope the tick allows on every row
    np.testing.assert_array_equal(tick_boundary_layer(0.05, delta_hat, weights), np.full(7, 0.05))
    np.testing.assert_allclose(tick_boundary_layer(0.05, 4.0 * delta_hat, weights), np.full(7, 0.1))
    with pytest.raises(ValueError, match="period"):
        robust_layer_weights(J, M_inv, 0.0, 1.0, float("nan"))


def test_the_compiled_layer_weights_equal_the_reference():
    """compiled_law.set_layer_weights (the compiled backend writes w into law_step's parameters) against
    robust_layer_weights, on random arms, damped and exact inverses, and ticks."""
    from drake_afc.math import compiled_law, compiled_layout

    rng = np.random.default_rng(12)
    for _ in range(20):
        J, M_inv = _random_arm(rng)
        damping, Lambda_v, h = rng.choice([0.0, 1e-4]), 10.0 ** rng.uniform(-1.0, 1.0), 10.0 ** rng.uniform(-4, -2)
        params = np.zeros(compiled_law.PARAM_SIZE)
        compiled_law.set_layer_weights(J, M_inv, damping, Lambda_v, robust_layer_factor(h), params)
        slots = np.arange(compiled_layout._P_LAYER_WEIGHTS, compiled_layout._P_LAYER_WEIGHTS + 7)
        np.testing.assert_allclose(params[slots], robust_layer_weights(J, M_inv, damping, Lambda_v, h), rtol=1e-12)
        assert not np.delete(params, slots).any()  # nothing else written


def _null_tick_matrix(a: float, b: float) -> np.ndarray:
    """One tick of the self-motion xi with the held null force -k_n (v - v_r(xi)), linearised, in [xi; h v]:
    a = h k_n r, b = a h G (G = -dv_r/dxi > 0, r the true over the nominal null inertia)."""
    return np.array([[1.0 - b / 2.0, 1.0 - a / 2.0], [-b, 1.0 - a]])


def test_the_self_motion_tick_is_stable_exactly_where_h_g_is_below_2():
    """adaptive_law.tick_joint2_min_abs_z's argument: for any damping share a < 2, the tick of the null row with a
    null reference of sensitivity G is stable where h G < 2 and unstable beyond, whatever k_n and r are."""
    rng = np.random.default_rng(21)
    for _ in range(500):
        a, hG = rng.uniform(0.01, 1.99), rng.uniform(0.0, 4.0)
        if abs(hG - 2.0) < 1e-3:
            continue
        radius = _spectral_radius(_null_tick_matrix(a, a * hG))
        assert (radius < 1.0) == (hG < 2.0), (a, hG, radius)


def test_the_sampled_n2_damping_keeps_its_sensitivity_inside_the_tick_share():
    """With z from tick_joint2_min_abs_z, h |n| |dZ_2/dxi| |d(1/Z)/dZ| <= the margin at every Z_2 (the damped
    division's slope, damped_inverse); with the continuous law's z the same draws exceed the whole bound 2."""
    rng = np.random.default_rng(22)
    z_min, beyond = 0.03, 0
    for _ in range(2000):
        h = 10.0 ** rng.uniform(-3.7, -2.3)
        numerator, slope = rng.uniform(-3.0, 3.0), rng.uniform(-5.0, 5.0)
        Z_j = rng.uniform(-0.3, 0.3)
        z = tick_joint2_min_abs_z(z_min, numerator, slope, h)
        assert z >= z_min
        sensitivity = abs(numerator * slope * damped_inverse(Z_j, z)[1])
        assert h * sensitivity <= N2_TICK_MARGIN * (1 + 1e-12)
        beyond += h * abs(numerator * slope * damped_inverse(Z_j, z_min)[1]) > 2.0
    assert beyond > 100


def test_the_sampled_n2_damping_is_the_continuous_one_where_the_task_hardly_moves_joint_2():
    assert tick_joint2_min_abs_z(0.03, 0.1, 1.8, 1e-3) == 0.03  # h |n| |dZ| = 1.8e-4 < 0.03^2
    # the soft-surface dive of the generalisation sample: n = 1.04 rad/s, dZ_2/dxi = -1.8
    assert tick_joint2_min_abs_z(0.03, 1.04, -1.8, 2e-3) == pytest.approx(np.sqrt(2e-3 * 1.04 * 1.8))
    with pytest.raises(ValueError, match="period"):
        tick_joint2_min_abs_z(0.03, 1.0, 1.0, 0.0)
