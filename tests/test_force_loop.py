"""Tests of the force outer loop: pure math, StiffnessEstimator, TrajectoryAdapter.

The method: docs/method.md, "Stiffness estimation and trajectory adaptation"."""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import Simulator

from drake_afc.math.force_loop import (
    ForceLoopConfig,
    adapt_desired_task_state,
    clamp_stiffness,
    ideal_normal_position,
    normal_components,
    penetration,
    reference_filter_derivatives,
    replace_normal_component,
    stability_bound,
    stiffness_update,
    target_impedance_derivatives,
)
from drake_afc.math.task_state import DesiredTaskState, normal_force, pack_task_pose
from drake_afc.systems.stiffness_estimator import StiffnessEstimator
from drake_afc.systems.trajectory_adapter import TrajectoryAdapter

K_E = 300.0  # true environment stiffness of the scenario (N/m)
N_DOWN = np.array([0.0, 0.0, -1.0])  # default scenario: surface below the tool
P_E = np.array([0.4, 0.1, 0.3])  # point of the contact plane (m)
N_TILTED = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])


def wrench_for_force(f: float, n=N_DOWN) -> np.ndarray:
    """Contact wrench whose normal force is f (the environment pushes along -n)."""
    return np.concatenate([-f * np.asarray(n), [0.01, -0.02, 0.03]])


def pose_at_penetration(delta: float, n=N_DOWN, p_e=P_E) -> np.ndarray:
    """task_pose with E at penetration delta, displaced tangentially too."""
    tangential = np.cross(n, [1.0, 0.0, 0.0])
    p = p_e + delta * n + 0.05 * tangential
    return pack_task_pose(p, np.eye(3))


def nominal_task_state(p=(0.4, 0.1, 0.35), pdot=(0.01, -0.02, -0.05), pddot=(0.1, 0.2, -0.3)):
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return DesiredTaskState(
        position=np.array(p), rotation=R, linear_velocity=np.array(pdot),
        angular_velocity=np.array([0.1, -0.2, 0.3]), linear_acceleration=np.array(pddot),
        angular_acceleration=np.array([-1.0, 2.0, -3.0])).pack()


# =============================================================================================
# Pure math.


@pytest.mark.parametrize("eta_delta2", [0.02, 0.1, 0.5, 0.9, 1.0, 1.2, 1.5, 1.9, 2.5, 4.0])
def test_e1_error_recursion_ratio_is_exactly_one_minus_eta_delta2(eta_delta2):
    delta = 1.0 / 60.0
    eta = eta_delta2 / delta**2
    K_hat = 500.0
    errors = [K_E - K_hat]
    for _ in range(6):
        K_hat = stiffness_update(K_hat, K_E * delta, delta, eta)  # static spring f = K_e Delta
        errors.append(K_E - K_hat)
    errors = np.array(errors)
    expected = 1.0 - eta_delta2
    if expected == 0.0:
        np.testing.assert_allclose(errors[1:], 0.0, atol=1e-10)
        return
    ratios = errors[1:] / errors[:-1]
    np.testing.assert_allclose(ratios, expected, rtol=1e-9, atol=0.0)
    mags = np.abs(errors)
    signs = np.sign(errors)
    if eta_delta2 < 1.0:  # monotone convergence
        assert np.all(signs == signs[0])
        assert np.all(np.diff(mags) < 0.0)
    elif eta_delta2 < 2.0:  # alternating, converging: overshoot of the estimate
        assert np.all(signs[1:] == -signs[:-1])
        assert np.all(np.diff(mags) < 0.0)
    else:  # divergence
        assert np.all(signs[1:] == -signs[:-1])
        assert np.all(np.diff(mags) > 0.0)


def test_stiffness_update_matches_p37_by_hand():
    assert stiffness_update(500.0, 4.0, 0.01, 360.0) == pytest.approx(500.0 + 360.0 * (4.0 - 5.0) * 0.01)
    assert stiffness_update(500.0, 3.0, 0.0, 360.0) == 500.0  # no information at Delta = 0


def test_stability_bound_and_clamp():
    assert stability_bound(0.01) == pytest.approx(2e4)
    assert stability_bound(-0.01) == pytest.approx(2e4)
    assert stability_bound(0.0) == math.inf
    assert stability_bound(1.0 / 60.0) == pytest.approx(7200.0)  # Theorem 2 (docs/method.md)
    assert clamp_stiffness(-3.0, 10.0, 1e4) == 10.0
    assert clamp_stiffness(2e4, 10.0, 1e4) == 1e4
    assert clamp_stiffness(300.0, 10.0, 1e4) == 300.0


def test_penetration_and_ideal_position():
    p = P_E + 0.02 * N_TILTED + np.cross(N_TILTED, [0.0, 1.0, 0.0])  # tangential offset ignored
    assert penetration(p, P_E, N_TILTED) == pytest.approx(0.02, abs=1e-15)
    assert penetration(P_E - 0.01 * N_TILTED, P_E, N_TILTED) == pytest.approx(-0.01, abs=1e-15)
    assert ideal_normal_position(-0.3, 5.0, 300.0) == pytest.approx(-0.3 + 5.0 / 300.0)


def test_reference_filter_and_target_impedance_derivatives():
    assert reference_filter_derivatives(0.1, 0.2, 0.15, 30.0) == pytest.approx(
        (0.2, 900.0 * 0.05 - 60.0 * 0.2))
    assert reference_filter_derivatives(0.15, 0.0, 0.15, 30.0) == (0.0, 0.0)  # equilibrium
    Edot, Eddot = target_impedance_derivatives(1e-4, 2e-3, 5.0, 3.0, 2.0, 775.0, 1.5e5)
    assert Edot == 2e-3
    assert Eddot == pytest.approx((5.0 - 3.0 - 775.0 * 2e-3 - 1.5e5 * 1e-4) / 2.0)
    assert target_impedance_derivatives(0.0, 0.0, 5.0, 5.0, 1.0, 775.0, 1.5e5) == (0.0, 0.0)


def test_replace_normal_component():
    p0 = np.array([0.3, -0.4, 0.5])
    p = replace_normal_component(p0, 0.123, N_TILTED)
    P_t = np.eye(3) - np.outer(N_TILTED, N_TILTED)
    assert np.dot(N_TILTED, p) == pytest.approx(0.123, abs=1e-15)
    np.testing.assert_allclose(P_t @ p, P_t @ p0, atol=1e-15)
    np.testing.assert_allclose(p, P_t @ p0 + 0.123 * N_TILTED, atol=1e-15)


def test_adapt_desired_task_state_follows_task_state_layout():
    nominal = nominal_task_state()
    out = adapt_desired_task_state(nominal, N_TILTED, 0.1, -0.2, 0.3)
    got, nom = DesiredTaskState.unpack(out), DesiredTaskState.unpack(nominal)
    assert normal_components(out, N_TILTED) == pytest.approx((0.1, -0.2, 0.3), abs=1e-15)
    P_t = np.eye(3) - np.outer(N_TILTED, N_TILTED)
    for a, b in [(got.position, nom.position), (got.linear_velocity, nom.linear_velocity),
                 (got.linear_acceleration, nom.linear_acceleration)]:
        np.testing.assert_allclose(P_t @ a, P_t @ b, atol=1e-15)
    # The rotational part is copied bit-for-bit (quaternion, angular velocity and acceleration).
    changed = np.flatnonzero(out != nominal)
    rotational = np.setdiff1d(np.arange(19), np.r_[0:3, 7:10, 13:16])
    assert not np.intersect1d(changed, rotational).size
    with pytest.raises(ValueError, match="19"):
        adapt_desired_task_state(nominal[:18], N_DOWN, 0.0, 0.0, 0.0)


# =============================================================================================
# Configuration.


def test_default_config_is_valid_and_matches_design():
    cfg = ForceLoopConfig()
    cfg.validate()
    assert (cfg.desired_force, cfg.eta, cfg.update_period, cfg.initial_stiffness) == (5.0, 360.0, 0.01, 500.0)
    assert (cfg.target_inertia, cfg.target_damping, cfg.target_stiffness) == (1.0, 775.0, 1.5e5)


@pytest.mark.parametrize("field, value, message", [
    ("eta", -1.0, r"force_loop\.eta must be > 0, got -1"),
    ("eta", 0.0, r"force_loop\.eta must be > 0"),
    ("update_period", 0.0, r"force_loop\.update_period must be > 0"),
    ("initial_stiffness", -5.0, r"force_loop\.initial_stiffness must be > 0"),
    ("stiffness_min", 0.0, r"force_loop\.stiffness_min must be > 0"),
    ("stiffness_max", -1.0, r"force_loop\.stiffness_max must be > 0"),
    ("target_inertia", 0.0, r"force_loop\.target_inertia must be > 0"),
    ("target_stiffness", -1.0, r"force_loop\.target_stiffness must be > 0"),
    ("filter_frequency", 0.0, r"force_loop\.filter_frequency must be > 0"),
    ("target_damping", -0.1, r"force_loop\.target_damping must be >= 0"),
    ("contact_threshold", -0.1, r"force_loop\.contact_threshold must be >= 0"),
    ("eta", float("nan"), r"force_loop\.eta must be > 0, got nan"),
    ("stiffness_min", 2e6, r"force_loop\.stiffness_min must be < force_loop\.stiffness_max"),
    ("initial_stiffness", 5.0, r"force_loop\.initial_stiffness must lie in"),
    ("initial_stiffness", 2e6, r"force_loop\.initial_stiffness must lie in"),
    ("bound_policy", "ignore", r"force_loop\.bound_policy must be one of"),
    ("measured_depth_margin", -0.01, r"force_loop\.measured_depth_margin must be >= 0"),
])
def test_config_validation_names_the_field(field, value, message):
    cfg = dataclasses.replace(ForceLoopConfig(), **{field: value})
    with pytest.raises(ValueError, match=message):
        cfg.validate()


def test_config_validation_uses_the_prefix_and_systems_validate():
    cfg = ForceLoopConfig(eta=-1.0)
    with pytest.raises(ValueError, match=r"^scenario\.force_loop\.eta must be > 0"):
        cfg.validate(prefix="scenario.force_loop")
    with pytest.raises(ValueError, match=r"force_loop\.eta"):
        StiffnessEstimator(cfg, N_DOWN, P_E)
    with pytest.raises(ValueError, match=r"force_loop\.eta"):
        TrajectoryAdapter(cfg, N_DOWN, P_E, activation_time=3.0)


def test_config_loads_with_yaml_load_typed():
    cfg = yaml_load_typed(schema=ForceLoopConfig,
                          data="eta: 1800\nbound_policy: strict\nenabled: false\n")
    assert cfg.eta == 1800.0 and cfg.bound_policy == "strict" and cfg.enabled is False
    assert cfg.desired_force == 5.0  # untouched default
    cfg.validate()


@pytest.mark.parametrize("normal, point, message", [
    ([0.0, 0.0, -2.0], P_E, "unit vector"),
    ([0.0, 0.0], P_E, "surface_normal must be a finite 3-vector"),
    ([0.0, float("nan"), -1.0], P_E, "surface_normal must be a finite 3-vector"),
    (N_DOWN, [0.0, float("inf"), 0.3], "surface_point must be a finite 3-vector"),
])
def test_systems_validate_surface(normal, point, message):
    with pytest.raises(ValueError, match=message):
        StiffnessEstimator(ForceLoopConfig(), normal, point)
    with pytest.raises(ValueError, match=message):
        TrajectoryAdapter(ForceLoopConfig(), normal, point, activation_time=3.0)


def test_adapter_validates_its_times():
    with pytest.raises(ValueError, match="check_period"):
        TrajectoryAdapter(ForceLoopConfig(), N_DOWN, P_E, activation_time=3.0, check_period=0.0)
    with pytest.raises(ValueError, match="activation_time"):
        TrajectoryAdapter(ForceLoopConfig(), N_DOWN, P_E, activation_time=float("nan"))


# =============================================================================================
# StiffnessEstimator.


def make_estimator(f: float, delta: float, n=N_DOWN, **config):
    system = StiffnessEstimator(ForceLoopConfig(**config), n, P_E)
    context = system.CreateDefaultContext()
    system.GetInputPort("contact_wrench").FixValue(context, wrench_for_force(f, n))
    system.GetInputPort("task_pose").FixValue(context, pose_at_penetration(delta, n))
    return system, context


def estimator_outputs(system, context):
    return (system.GetOutputPort("stiffness_estimate").Eval(context)[0],
            system.GetOutputPort("stability_bound").Eval(context)[0],
            system.GetOutputPort("estimator_status").Eval(context).copy())


def test_estimator_ports_and_initial_outputs():
    system, context = make_estimator(0.0, 0.0)
    assert system.get_input_port(0).get_name() == "contact_wrench" and system.get_input_port(0).size() == 6
    assert system.get_input_port(1).get_name() == "task_pose" and system.get_input_port(1).size() == 7
    sizes = {system.get_output_port(i).get_name(): system.get_output_port(i).size()
             for i in range(system.num_output_ports())}
    assert sizes == {"stiffness_estimate": 1, "stability_bound": 1, "estimator_status": 3,
                     "measurement_status": 2}
    K, bound, status = estimator_outputs(system, context)
    assert K == 500.0 and bound == math.inf and list(status) == [0.0, 0.0, 0.0]
    assert not system.HasAnyDirectFeedthrough()
    period = system.GetUniquePeriodicDiscreteUpdateAttribute()
    assert period.period_sec() == 0.01 and period.offset_sec() == 0.0


@pytest.mark.parametrize("n", [N_DOWN, N_TILTED], ids=["down", "tilted"])
def test_one_forced_discrete_update_equals_p37(n):
    f, delta = 4.0, 0.01
    system, context = make_estimator(f, delta, n=n)
    expected = 500.0 + 360.0 * (f - 500.0 * delta) * delta  # 496.4 N/m
    forced = system.AllocateDiscreteVariables()
    system.CalcForcedDiscreteVariableUpdate(context, forced)
    periodic = system.EvalUniquePeriodicDiscreteUpdate(context)
    for values in (forced, periodic):
        assert values.get_vector(0).GetAtIndex(0) == pytest.approx(expected, rel=1e-12)
        assert values.get_vector(1).GetAtIndex(0) == pytest.approx(2.0 / delta**2, rel=1e-9)
        assert list(values.get_vector(2).value()) == [1.0, 0.0, 0.0]
    assert estimator_outputs(system, context)[0] == 500.0  # the context is not modified
    context.SetDiscreteState(forced)
    K, bound, status = estimator_outputs(system, context)
    assert K == pytest.approx(expected, rel=1e-12) and bound == pytest.approx(2e4) and list(status) == [1, 0, 0]


@pytest.mark.parametrize("f, eta, clamp", [(5e5, 360.0, 1e6), (0.1, 1.9e4, 10.0)])
def test_update_is_clamped_counted_and_warned_once(f, eta, clamp, caplog):
    """An update the clamp cuts is counted in estimator_status[2]; the first one logs a warning naming the
    range (the force will not settle at F_d), the later ones are only counted."""
    delta = 0.01
    system, context = make_estimator(f, delta, eta=eta)
    assert abs(stiffness_update(500.0, f, delta, eta) - clamp) > 100.0  # unclamped is far outside
    values = system.EvalUniquePeriodicDiscreteUpdate(context)
    assert values.get_vector(0).GetAtIndex(0) == clamp
    assert list(values.get_vector(2).value()) == [1.0, 0.0, 1.0]
    caplog.clear()  # that evaluation left the context as it was: the simulation's first update warns again
    with caplog.at_level(logging.WARNING, logger="drake_afc.systems.stiffness_estimator"):
        Simulator(system, context).AdvanceTo(0.045)  # 5 updates, each clamped
    assert list(estimator_outputs(system, context)[2]) == [5.0, 0.0, 5.0]
    warnings = [r.getMessage() for r in caplog.records if "clamped to" in r.getMessage()]
    assert len(warnings) == 1 and "stiffness_min/stiffness_max = [10, 1e+06] N/m" in warnings[0]


def test_a_stiff_surface_is_inside_the_default_range():
    """K_e = 10^5 N/m (a hard rubber pad): the normalised step reaches it without touching the clamp (with the
    former 10^4 N/m clamp the estimate stopped there and the loop pressed with 10x F_d)."""
    K_e, delta = 1e5, 2e-4  # F = 20 N
    system, context = make_estimator(K_e * delta, delta, normalized_step=0.5)
    Simulator(system, context).AdvanceTo(0.195)  # 20 updates: K_tilde halves at each
    K, _, status = estimator_outputs(system, context)
    assert K == pytest.approx(K_e, rel=1e-5) and list(status) == [20.0, 0.0, 0.0]


@pytest.mark.parametrize("f", [0.0, 0.03, 0.05, -2.0])
def test_e5_no_update_while_force_at_or_below_threshold(f):
    system, context = make_estimator(f, 0.01)
    values = system.EvalUniquePeriodicDiscreteUpdate(context)
    assert values.get_vector(0).GetAtIndex(0) == 500.0
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.2)
    K, bound, status = estimator_outputs(system, context)
    assert K == 500.0 and bound == math.inf and list(status) == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("delta", [0.0, -0.0928])
def test_no_update_while_the_tool_is_not_below_the_surface(delta):
    """A force above f_on with the tool at or above the plane (sensor noise or bias in free space) is not
    contact: no update, no Theorem-2 check (measured before the fix: K_hat clamped to 10 N/m at t = 0 with
    0.1 N noise, and the strict policy stopped the run at t = 0)."""
    system, context = make_estimator(0.3, delta, bound_policy="strict")
    Simulator(system, context).AdvanceTo(0.2)
    K, bound, status = estimator_outputs(system, context)
    assert K == 500.0 and bound == math.inf and list(status) == [0.0, 0.0, 0.0]


def test_e5_update_starts_just_above_threshold():
    system, context = make_estimator(0.0500001, 0.01)
    Simulator(system, context).AdvanceTo(0.095)
    assert list(estimator_outputs(system, context)[2]) == [10.0, 0.0, 0.0]  # t = 0, 0.01, ..., 0.09


def test_e1_through_the_leaf_system_in_a_simulation():
    delta = 1.0 / 60.0
    for eta_delta2 in (0.1, 1.5):
        eta = eta_delta2 / delta**2
        system, context = make_estimator(K_E * delta, delta, eta=eta)
        Simulator(system, context).AdvanceTo(0.095)  # 10 updates
        K, _, status = estimator_outputs(system, context)
        assert list(status) == [10.0, 0.0, 0.0]
        assert K_E - K == pytest.approx((1.0 - eta_delta2) ** 10 * (K_E - 500.0), rel=1e-9)


def test_strict_policy_raises_naming_the_bound():
    delta = 0.01  # bound 2/Delta^2 = 20000 m^-2
    system, context = make_estimator(4.0, delta, eta=3e4, bound_policy="strict")
    pattern = r"eta = 30000 m\^-2 >= 2/Delta\^2 = 20000 m\^-2 \(Delta = 0\.01 m"
    with pytest.raises(RuntimeError, match=pattern):
        system.EvalUniquePeriodicDiscreteUpdate(context)
    with pytest.raises(RuntimeError, match=pattern):
        Simulator(system, context).AdvanceTo(0.05)
    # Just below the bound nothing is raised.
    system, context = make_estimator(4.0, delta, eta=1.99e4, bound_policy="strict")
    Simulator(system, context).AdvanceTo(0.05)
    assert estimator_outputs(system, context)[2][0] > 0


def test_warn_policy_counts_violations_and_warns_once(caplog):
    system, context = make_estimator(4.0, 0.01, eta=3e4, bound_policy="warn")
    with caplog.at_level(logging.WARNING, logger="drake_afc.systems.stiffness_estimator"):
        Simulator(system, context).AdvanceTo(0.045)  # 5 updates, all violating
    K, bound, status = estimator_outputs(system, context)
    assert list(status[:2]) == [5.0, 5.0]
    assert bound == pytest.approx(2e4)
    assert 10.0 <= K <= 1e4
    warnings = [r for r in caplog.records if "Theorem-2 bound violated" in r.getMessage()]
    assert len(warnings) == 1
    assert "2/Delta^2 = 20000" in warnings[0].getMessage()


def test_warn_policy_does_not_count_within_the_bound():
    system, context = make_estimator(4.0, 0.01, eta=1.99e4, bound_policy="warn")
    Simulator(system, context).AdvanceTo(0.045)
    assert list(estimator_outputs(system, context)[2]) == [5.0, 0.0, 0.0]


def test_nan_task_pose_raises():
    # A NaN wrench is a sensor dropout (held, tests/test_faults.py); a NaN pose is a diverged state.
    system, context = make_estimator(4.0, 0.01)
    system.GetInputPort("task_pose").FixValue(context, np.full(7, np.nan))
    with pytest.raises(RuntimeError, match="non-finite task_pose"):
        system.EvalUniquePeriodicDiscreteUpdate(context)


def test_disabled_estimator_never_updates():
    system, context = make_estimator(4.0, 0.01, enabled=False)
    Simulator(system, context).AdvanceTo(0.1)
    assert estimator_outputs(system, context)[0] == 500.0


# =============================================================================================
# TrajectoryAdapter.


def make_adapter(f=0.0, K_hat=K_E, activation_time=0.05, nominal=None, n=N_DOWN, **config):
    system = TrajectoryAdapter(ForceLoopConfig(**config), n, P_E, activation_time=activation_time)
    context = system.CreateDefaultContext()
    nominal = nominal_task_state() if nominal is None else nominal
    system.GetInputPort("nominal_task_state").FixValue(context, nominal)
    system.GetInputPort("stiffness_estimate").FixValue(context, [K_hat])
    system.GetInputPort("contact_wrench").FixValue(context, wrench_for_force(f, n))
    return system, context, nominal


def desired(system, context):
    return system.GetOutputPort("desired_task_state").Eval(context).copy()


def test_adapter_ports():
    system, context, _ = make_adapter()
    inputs = {system.get_input_port(i).get_name(): system.get_input_port(i).size()
              for i in range(system.num_input_ports())}
    outputs = {system.get_output_port(i).get_name(): system.get_output_port(i).size()
               for i in range(system.num_output_ports())}
    assert inputs == {"nominal_task_state": 19, "stiffness_estimate": 1, "contact_wrench": 6}
    assert outputs == {"desired_task_state": 19, "force_loop_state": 5}
    assert context.num_continuous_states() == 4
    assert system.x_e == pytest.approx(-0.3)


def test_adapter_before_activation_passes_nominal_through():
    system, context, nominal = make_adapter(f=0.0, activation_time=0.05)
    context.SetContinuousState([0.7, 0.2, 0.1, 0.3])  # arbitrary: must be ignored and frozen
    np.testing.assert_array_equal(desired(system, context), nominal)
    np.testing.assert_array_equal(system.EvalTimeDerivatives(context).CopyToVector(), np.zeros(4))
    state = system.GetOutputPort("force_loop_state").Eval(context)
    np.testing.assert_allclose(state, [0.0, -0.3 + 5.0 / K_E, -0.35, 0.0, 0.0], atol=1e-15)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.045)
    assert not system.is_active(context)
    np.testing.assert_array_equal(desired(system, context), nominal)
    np.testing.assert_array_equal(context.get_continuous_state_vector().CopyToVector(),
                                  [0.7, 0.2, 0.1, 0.3])


def test_forced_activation_check_initialises_bumplessly():
    system, context, nominal = make_adapter(f=1.0, activation_time=10.0, n=N_TILTED)
    scratch = context.Clone()
    state = scratch.get_mutable_state()
    system.CalcForcedUnrestrictedUpdate(context, state)
    x0, xdot0, _ = normal_components(nominal, N_TILTED)
    np.testing.assert_array_equal(state.get_continuous_state().CopyToVector(), [x0, xdot0, 0.0, 0.0])
    # [active, t_a, |xdot_c(t_a)|]
    np.testing.assert_array_equal(state.get_discrete_state().get_vector(0).value(), [1.0, 0.0, abs(xdot0)])


def test_activation_by_force():
    system, context, _ = make_adapter(f=0.0, activation_time=10.0)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.0045)
    assert not system.is_active(context)
    system.GetInputPort("contact_wrench").FixValue(context, wrench_for_force(0.051))
    simulator.AdvanceTo(0.0065)
    assert system.is_active(context)
    assert system.get_activation_time(context) == pytest.approx(0.005, abs=1e-12)
    assert system.GetOutputPort("force_loop_state").Eval(context)[0] == 1.0
    # Latched: losing contact does not deactivate.
    system.GetInputPort("contact_wrench").FixValue(context, wrench_for_force(0.0))
    simulator.AdvanceTo(0.02)
    assert system.is_active(context)


def test_force_at_threshold_does_not_activate():
    system, context, nominal = make_adapter(f=0.05, activation_time=10.0)
    Simulator(system, context).AdvanceTo(0.01)
    assert not system.is_active(context)
    np.testing.assert_array_equal(desired(system, context), nominal)


def test_activation_by_time():
    system, context, nominal = make_adapter(f=0.0, activation_time=0.01)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.0095)
    assert not system.is_active(context)
    simulator.AdvanceTo(0.0105)
    assert system.is_active(context)
    assert system.get_activation_time(context) == pytest.approx(0.01, abs=1e-12)
    assert not np.array_equal(desired(system, context), nominal)


def test_activation_is_bumpless():
    t_a = 0.02
    system, context, nominal = make_adapter(f=0.0, activation_time=t_a, n=N_TILTED)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(t_a)  # the event at t_a is handled at the start of the next step
    before = desired(system, context)
    np.testing.assert_array_equal(before, nominal)
    simulator.AdvanceTo(t_a + 1e-7)
    assert system.is_active(context)
    after = desired(system, context)
    got, nom = DesiredTaskState.unpack(after), DesiredTaskState.unpack(before)
    # Position and velocity continuous (within what 0.1 us of motion can change).
    np.testing.assert_allclose(got.position, nom.position, atol=1e-7)
    np.testing.assert_allclose(got.linear_velocity, nom.linear_velocity, atol=1e-4)
    np.testing.assert_array_equal(after[3:7], before[3:7])
    np.testing.assert_array_equal(after[10:13], before[10:13])


@pytest.mark.parametrize("n", [N_DOWN, N_TILTED], ids=["down", "tilted"])
def test_adapter_converges_to_ideal_position_and_keeps_tangential_plan(n):
    K_hat, F_d = 250.0, 5.0
    system, context, nominal = make_adapter(f=F_d, K_hat=K_hat, activation_time=0.0, n=n)
    Simulator(system, context).AdvanceTo(1.0)
    assert system.is_active(context)
    out = desired(system, context)
    x_d, xdot_d, xddot_d = normal_components(out, n)
    x_star = float(np.dot(n, P_E)) + F_d / K_hat
    assert x_d == pytest.approx(x_star, abs=1e-8)
    assert abs(xdot_d) < 1e-6 and abs(xddot_d) < 1e-4
    assert x_d != pytest.approx(normal_components(nominal, n)[0], abs=1e-3)  # it did move
    got, nom = DesiredTaskState.unpack(out), DesiredTaskState.unpack(nominal)
    P_t = np.eye(3) - np.outer(n, n)
    for a, b in [(got.position, nom.position), (got.linear_velocity, nom.linear_velocity),
                 (got.linear_acceleration, nom.linear_acceleration)]:
        np.testing.assert_allclose(P_t @ a, P_t @ b, atol=1e-14)
    np.testing.assert_array_equal(out[3:7], nominal[3:7])
    np.testing.assert_array_equal(out[10:13], nominal[10:13])
    np.testing.assert_array_equal(out[16:19], nominal[16:19])
    loop = system.GetOutputPort("force_loop_state").Eval(context)
    np.testing.assert_allclose(loop, [1.0, x_star, x_star, 0.0, F_d], atol=1e-8)


def test_adapter_impedance_deviation_follows_force_error():
    """f < F_d pushes x_d further into the environment: E_ss = (F_d - f)/K_m > 0."""
    f, K_hat = 2.0, K_E
    system, context, _ = make_adapter(f=f, K_hat=K_hat, activation_time=0.0)
    Simulator(system, context).AdvanceTo(1.5)
    x_star = -0.3 + 5.0 / K_hat
    E_ss = (5.0 - f) / 1.5e5
    loop = system.GetOutputPort("force_loop_state").Eval(context)
    assert loop[3] == pytest.approx(E_ss, rel=1e-6)
    assert normal_components(desired(system, context), N_DOWN)[0] == pytest.approx(x_star + E_ss, abs=1e-9)


def test_adapter_time_derivatives_while_active():
    system, context, _ = make_adapter(f=3.0, K_hat=400.0, activation_time=0.0)
    context.SetDiscreteState(0, [1.0, 0.0, 0.0])
    context.SetContinuousState([-0.29, 0.01, 2e-5, -1e-3])
    x_star = -0.3 + 5.0 / 400.0
    expected = [0.01, 900.0 * (x_star + 0.29) - 60.0 * 0.01,
                -1e-3, 5.0 - 3.0 - 775.0 * (-1e-3) - 1.5e5 * 2e-5]
    np.testing.assert_allclose(system.EvalTimeDerivatives(context).CopyToVector(), expected, rtol=1e-12)
    x_d, xdot_d, xddot_d = normal_components(desired(system, context), N_DOWN)
    assert (x_d, xdot_d) == pytest.approx((-0.29 + 2e-5, 0.01 - 1e-3), abs=1e-15)
    assert xddot_d == pytest.approx(expected[1] + expected[3], rel=1e-12)


def test_adapter_feedthrough():
    system, _, _ = make_adapter()
    desired_index = system.GetOutputPort("desired_task_state").get_index()
    for port in ("nominal_task_state", "stiffness_estimate", "contact_wrench"):
        assert system.HasDirectFeedthrough(system.GetInputPort(port).get_index(), desired_index)


def test_adapter_rejects_bad_stiffness_input():
    system, context, _ = make_adapter(K_hat=0.0, activation_time=0.0)
    context.SetDiscreteState(0, [1.0, 0.0, 0.0])
    with pytest.raises(RuntimeError, match="stiffness_estimate must be finite and > 0"):
        system.EvalTimeDerivatives(context)


def test_disabled_adapter_passes_through():
    system, context, nominal = make_adapter(f=4.0, activation_time=0.0, enabled=False)
    Simulator(system, context).AdvanceTo(0.01)
    assert not system.is_active(context)
    np.testing.assert_array_equal(desired(system, context), nominal)


def test_normal_force_sign_convention_used_by_the_helpers():
    # Guards the test helper itself: the environment pushes back along -n.
    assert normal_force(wrench_for_force(3.0, N_TILTED), N_TILTED) == pytest.approx(3.0)


class TestNormalizedUpdate:
    """The optional normalised step eta(k) = c / Delta(k)^2 (not in the paper): contraction 1 - c always."""

    def test_contraction_is_one_minus_the_step_whatever_the_penetration(self):
        from drake_afc.math.force_loop import (
            ForceLoopConfig,
            stiffness_update,
            update_parameter,
        )

        config = ForceLoopConfig(normalized_step=0.5)
        for delta in (1e-3, 1.7e-2, 5e-2):
            K_e, K_hat = 300.0, 500.0
            K_new = stiffness_update(K_hat, K_e * delta, delta, update_parameter(config, delta))
            assert (K_e - K_new) / (K_e - K_hat) == pytest.approx(0.5, abs=1e-12)
        assert update_parameter(ForceLoopConfig(eta=360.0), 0.02) == 360.0

    @pytest.mark.parametrize("step", [0.0, 2.0, -0.1, 3.0])
    def test_step_outside_the_theorem_2_range_is_rejected(self, step):
        from drake_afc.math.force_loop import ForceLoopConfig

        with pytest.raises(ValueError, match="normalized_step"):
            ForceLoopConfig(normalized_step=step).validate()


class TestMeasuredDepth:
    """The filter's target never lies deeper than the measured contact supports (measured_depth_margin)."""

    @pytest.mark.parametrize("K_e", [100.0, 800.0, 1e4, 5e5])
    @pytest.mark.parametrize("delta", [5e-6, 1e-4, 3e-3])
    def test_a_linear_spring_gives_the_true_depth_whatever_the_penetration(self, K_e, delta):
        from drake_afc.math.force_loop import secant_depth_bound

        assert secant_depth_bound(K_e * delta, delta, 6.0, 0.05, 0.0) == pytest.approx(1.05 * 6.0 / K_e, rel=1e-12)

    @pytest.mark.parametrize("f, delta", [(0.05, 1e-3), (0.01, 1e-3), (2.0, 0.0), (2.0, -1e-4)])
    def test_no_bound_out_of_contact_or_above_the_plane(self, f, delta):
        from drake_afc.math.force_loop import secant_depth_bound

        assert secant_depth_bound(f, delta, 6.0, 0.05, 0.05) == math.inf

    @staticmethod
    def _adaptation(**overrides):
        from drake_afc.systems.trajectory_adapter import TrajectoryAdaptation

        return TrajectoryAdaptation(ForceLoopConfig(desired_force=6.0, **overrides), N_TILTED, P_E, 2.0,
                                    velocity_limits=np.ones(7))

    def test_the_target_is_the_shallower_of_the_estimate_and_the_measured_depth(self):
        from types import SimpleNamespace

        adaptation, K_e, delta = self._adaptation(), 800.0, 2e-3
        at = SimpleNamespace(position=P_E + delta * N_TILTED)
        f = K_e * delta
        # K_hat = 500 < K_e: x_hat* lies 12 mm deep, the measured contact supports 1.05 * 7.5 mm
        deep = adaptation.x_star(500.0, 2.1)
        assert adaptation.target(deep, f, at) - adaptation.x_e == pytest.approx(1.05 * 6.0 / K_e, rel=1e-12)
        # within the margin of the secant (converged, or converging from above) the estimate alone: the same bits
        for K_hat in (K_e / 1.05, K_e * 0.99, K_e, 3.0 * K_e):
            x_star = adaptation.x_star(K_hat, 2.1)
            assert adaptation.target(x_star, f, at) == x_star
        # no measurement, or the bound off: x_hat*
        assert adaptation.target(deep, None, at) == deep
        assert self._adaptation(measured_depth_margin=None).target(deep, f, at) == deep

    def test_an_adaptation_without_a_robot_has_no_measured_depth(self):
        from drake_afc.systems.trajectory_adapter import TrajectoryAdaptation

        bare = TrajectoryAdaptation(ForceLoopConfig(), N_DOWN, P_E, 2.0)
        assert not bare.needs_kinematics and bare.target(0.1, 5.0, None) == 0.1
        assert self._adaptation(approach_speed_fraction=None).needs_kinematics
