"""The damping rate limit (AdaptiveFuzzy/Oracle.damping.rate_limit) and the scaled weight state
(AdaptiveFuzzy.adaptation.state_scale): what they compute, and that together they let RK3 take the sensor's 1 ms
steps on the paper scenario instead of ~0.5 ms (benchmarks/results/closed_loop.md has the wall times)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.linalg
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from drake_afc.diagram import build_diagram
from drake_afc.math import compiled_linalg
from drake_afc.math.adaptive_law import bounded_rate_task_damping, control_force
from drake_afc.plant_builder import TOOL_FRAME, build_nominal_plant
from drake_afc.scenario import load_scenario
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, with_fields
from drake_afc.systems.projector import TaskNullSpaceProjector

PAPER = "diagrams/paper_fig3.yaml"
Q0 = np.deg2rad([10.0, 20.0, 30.0, 10.0, 50.0, 60.0, 70.0])
# A constant task damping of the size whose wrist mode the limit exists for (the working set's K is 8x larger and
# acts almost everywhere as d Lambda_x: the tests below show the limit on a K it leaves unchanged in heavy rows).
K_WORKING = np.array([300.0, 300.0, 600.0, 10.0, 3.0, 5.0])
CONSTANT_DAMPING = ["controller.damping.task=[300, 300, 600, 10, 3, 5]", "controller.damping.null_space=20"]


@pytest.fixture(scope="module")
def projector():
    return TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)


def _random_spd(rng, condition: float) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    return Q @ np.diag(np.geomspace(1.0, 1.0 / condition, 6) * rng.uniform(0.5, 2.0)) @ Q.T


def _joint_space_damping_rates(d, K6):
    """Eigenvalues (1/s) of M^-1 J^T K6 J: the decay rates the task damping alone gives the joints."""
    return scipy.linalg.eigh(d.J.T @ K6 @ d.J, d.M, eigvals_only=True)


def test_far_below_the_limit_it_is_the_constant_damping(projector):
    d = projector.compute(Q0, np.zeros(7))
    np.testing.assert_allclose(bounded_rate_task_damping(K_WORKING, d.Lambda_x, 1e12, 0.0), np.diag(K_WORKING),
                               rtol=1e-5, atol=1e-6)


def test_it_is_the_series_combination_spd_and_below_both_dampers():
    rng = np.random.default_rng(4)
    for condition in (1.0, 1e3, 1e6):
        Lambda = _random_spd(rng, condition)
        k, limit = rng.uniform(0.5, 600.0, 6), rng.uniform(10.0, 2000.0)
        K_eff = bounded_rate_task_damping(k, Lambda, limit, 0.0)
        np.testing.assert_array_equal(K_eff, K_eff.T)
        np.testing.assert_allclose(K_eff, np.linalg.inv(np.diag(1 / k) + np.linalg.inv(limit * Lambda)),
                                   rtol=1e-6 * condition, atol=1e-9 * k.max())
        assert np.linalg.eigvalsh(K_eff).min() > 0
        tol = 1e-9 * k.max()
        assert np.linalg.eigvalsh(np.diag(k) - K_eff).min() > -tol  # K_eff <= K
        assert np.linalg.eigvalsh(limit * Lambda - K_eff).min() > -tol  # K_eff <= d Lambda


def test_no_joint_space_damping_mode_is_faster_than_the_limit(projector):
    """At the paper's q(0), the constant working K gives joint 7 (link 7 ~3e-4 kg m^2) a ~4000 1/s mode."""
    d = projector.compute(Q0, np.zeros(7))
    constant = _joint_space_damping_rates(d, np.diag(K_WORKING))
    assert constant.max() > 3000.0
    for limit in (1000.0, 200.0):
        limited = _joint_space_damping_rates(d, bounded_rate_task_damping(K_WORKING, d.Lambda_x, limit, 0.0))
        assert limited.max() <= limit * (1 + 1e-9)
        assert limited.min() > -1e-9
    # where the constant damping is slow (the heavy directions) the limit leaves it almost unchanged
    slow = _joint_space_damping_rates(d, bounded_rate_task_damping(K_WORKING, d.Lambda_x, 1000.0, 0.0))
    np.testing.assert_allclose(np.sort(slow)[:4], np.sort(constant)[:4], rtol=0.2, atol=1e-6)


def test_control_force_takes_the_task_damping_matrix():
    rng = np.random.default_rng(1)
    ff, s, k = rng.normal(size=7), rng.normal(size=7), rng.uniform(1, 10, 7)
    np.testing.assert_array_equal(control_force(ff, s, k, task_damping_matrix=np.diag(k[:6])), ff - k * s)
    K6 = _random_spd(rng, 10.0)
    u = control_force(ff, s, k, task_damping_matrix=K6)
    np.testing.assert_allclose(u[:6], ff[:6] - K6 @ s[:6], rtol=1e-14)
    assert u[6] == ff[6] - k[6] * s[6]


def test_the_kernel_solve_matches_and_refuses_an_indefinite_inertia():
    rng = np.random.default_rng(2)
    k, s = rng.uniform(1.0, 600.0, 6), rng.normal(size=6)
    Lambda = _random_spd(rng, 1e4)
    force = np.empty(6)
    assert compiled_linalg._rate_limited_damping_force(k, 1000.0, 0.0, Lambda, s, force)
    np.testing.assert_allclose(force, bounded_rate_task_damping(k, Lambda, 1000.0, 0.0) @ s, rtol=1e-9,
                               atol=1e-12 * np.abs(force).max())
    assert compiled_linalg._rate_limited_damping_force(k, 1000.0, 100.0, Lambda, s, force)  # with the floor
    np.testing.assert_allclose(force, bounded_rate_task_damping(k, Lambda, 1000.0, 100.0) @ s, rtol=1e-9,
                               atol=1e-12 * np.abs(force).max())
    indefinite = Lambda - 2.0 * np.linalg.eigvalsh(Lambda).max() * np.eye(6)
    assert not compiled_linalg._rate_limited_damping_force(k, 1000.0, 0.0, indefinite, s, force)


def test_config_rejects_a_bad_limit_or_scale():
    for path, bad in [("damping.rate_limit", -1.0), ("damping.rate_limit", float("nan")),
                      ("adaptation.state_scale", 0.0), ("adaptation.state_scale", float("inf"))]:
        with pytest.raises(ValueError, match=rf"controller\.{re.escape(path)} "):
            with_fields(AdaptiveFuzzy(), {path: bad}).validate()


def test_the_continuous_state_holds_the_scaled_weights():
    scenario = load_scenario(PAPER, ["output.record_replay=false"])
    diagram, handles = build_diagram(scenario)
    controller = handles.controller
    assert controller.state_scale == scenario.controller.adaptation.state_scale == 10.0
    context = controller.CreateDefaultContext()
    x0 = controller.initial_state()
    np.testing.assert_array_equal(controller.adaptive_state(context), 10.0 * (x0 / 10.0))
    np.testing.assert_allclose(context.get_continuous_state_vector().CopyToVector(), x0 / 10.0, rtol=1e-15)
    x = x0 + 1.0
    controller.set_adaptive_state(context, x)
    np.testing.assert_allclose(controller.adaptive_state(context), x, rtol=1e-15)
    with pytest.raises(ValueError, match="entries"):
        controller.set_adaptive_state(context, x[:-1])


def _run(overrides, duration=1.0):
    scenario = load_scenario(PAPER, ["output.record_replay=false", f"simulation_duration={duration}"] + overrides)
    diagram, handles = build_diagram(scenario)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    plant = handles.sim.plant
    plant_state = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(root))
    weights = handles.controller.adaptive_state(handles.controller.GetMyContextFromRoot(root))
    return simulator.get_integrator().get_num_steps_taken(), plant_state, weights


def test_limit_and_scale_together_let_rk3_take_the_sensor_steps():
    """Step counts, not timings: 0.5 s of paper_fig3 at accuracy 1e-5. Neither change alone gets past ~0.5 ms
    steps (the wrist's mode, then the weights' absolute error); together ~1 ms, and the run is the same.
    Steps (neither / limit / both): 2570 / 2731 / 1468 in 0.5 s (1.06x, 0.57x), as in 1 s: 4083 / 4284 / 2497
    (1.05x, 0.61x)."""
    baseline = _run(CONSTANT_DAMPING + ["controller.damping.rate_limit=0", "controller.adaptation.state_scale=1"], 0.5)
    limit_only = _run(CONSTANT_DAMPING + ["controller.adaptation.state_scale=1"], 0.5)
    both = _run(CONSTANT_DAMPING, 0.5)
    print(f"RK3 steps in 0.5 s: {baseline[0]} (neither), {limit_only[0]} (limit), {both[0]} (limit and scale)")
    assert limit_only[0] > 0.8 * baseline[0]
    assert both[0] < 0.7 * baseline[0], f"steps: {both[0]} vs {baseline[0]} without the limit and the scale"
    # the scale changes the error control, not the run: joints to ~1e-5 rad, weights to ~1e-4 relative
    np.testing.assert_allclose(both[1], limit_only[1], rtol=0, atol=1e-4)
    np.testing.assert_allclose(both[2], limit_only[2], rtol=1e-3, atol=1e-3 * np.abs(limit_only[2]).max())


def _closed_loop_damping_rates(d, K6, null_damping):
    """Eigenvalues (1/s) of M^-1 (J^T K6 J + Zbar^T k_n Zbar): every joint mode's decay rate under the task and
    null damping (mass-normalised Z, Lambda_v = 1)."""
    D = d.J.T @ K6 @ d.J + null_damping * np.outer(d.Z_bar, d.Z_bar)
    return scipy.linalg.eigh(0.5 * (D + D.T), d.M, eigvals_only=True)


def test_the_floor_off_is_the_rate_limited_damping(projector):
    d = projector.compute(Q0, np.zeros(7))
    np.testing.assert_allclose(bounded_rate_task_damping(K_WORKING, d.Lambda_x, 1000.0, 0.0),
                               np.linalg.inv(np.diag(1.0 / K_WORKING) + np.linalg.inv(1000.0 * d.Lambda_x)),
                               rtol=1e-6, atol=1e-9 * K_WORKING.max())
    np.testing.assert_array_equal(bounded_rate_task_damping(K_WORKING, d.Lambda_x, 0.0, 0.0), np.diag(K_WORKING))


def test_the_floor_keeps_the_rate_limit(projector):
    """With the floor the damping rates still stay below d_max (the series damper), and above
    d_min d_max / (d_min + d_max)."""
    rng = np.random.default_rng(3)
    for _ in range(6):
        d = projector.compute(rng.uniform(-2.0, 2.0, 7), np.zeros(7))
        if d.is_damped:
            continue
        rates = _joint_space_damping_rates(d, bounded_rate_task_damping(K_WORKING, d.Lambda_x, 1000.0, 100.0))
        assert rates.max() <= 1000.0 * (1 + 1e-6)
        assert np.sort(rates)[1:].min() >= 100.0 * 1000.0 / 1100.0 * (1 - 1e-6)  # the null direction has rate 0


def test_with_the_floor_every_joint_mode_decays_at_least_at_the_floor(projector):
    """Without the floor the light wrist modes near q6 = 0 (joints 5 and 7 counter-rotating) decay at a small
    fraction of k_n; with it no mode is slower than min(d_min d_max / (d_min + d_max), k_n), at every configuration
    where the projector's inverse is exact (where it is damped, Jᵀ Lambda_x J + Zbarᵀ Zbar < M and the singularity
    guard takes over)."""
    rng = np.random.default_rng(7)
    floor, k_n = 100.0, 200.0
    slowest_without = []
    while len(slowest_without) < 12:
        for q6 in (0.02, 0.2, 1.0):
            q = rng.uniform(-2.0, 2.0, 7)
            q[5] = q6 * rng.choice([-1.0, 1.0])
            d = projector.compute(q, np.zeros(7))
            if d.is_damped:
                continue
            with_floor = _closed_loop_damping_rates(d, bounded_rate_task_damping(K_WORKING, d.Lambda_x, 1000.0,
                                                                                 floor), k_n)
            without = _closed_loop_damping_rates(d, bounded_rate_task_damping(K_WORKING, d.Lambda_x, 1000.0, 0.0), k_n)
            assert with_floor.min() >= min(floor * 1000.0 / (floor + 1000.0), k_n) * (1.0 - 1e-6)
            slowest_without.append(without.min())
    assert min(slowest_without) < 0.5 * floor  # the floor is what lifts them
