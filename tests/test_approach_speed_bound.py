"""The force loop's approach speed bound (drake_afc.force_loop): the filter never asks more joint speed than the
bound allows, and is the linear filter exactly where the bound is not active."""

import math

import numpy as np
import pytest

from drake_afc.math.force_loop import (
    ForceLoopConfig,
    advance_normal_motion,
    approach_speed_bound,
    HOLD_RELEASE,
    approach_speed_bound_at,
    force_loop_step,
    joint_rates_along_normal,
    ramped_speed_bound,
    reference_filter_derivatives,
    target_impedance_derivatives,
)

LIMITS = np.array([1.48, 1.48, 1.75, 1.31, 2.27, 2.36, 2.36])


def _random_decomposition(rng):
    J_bar = rng.normal(size=(7, 6))
    Z = rng.normal(size=7)
    n = rng.normal(size=3)
    return J_bar, Z, n / np.linalg.norm(n)


def test_linear_filter_where_the_bound_is_not_active():
    for x_c, xdot_c, x_star in [(0.0, 0.0, 0.01), (0.3, -0.2, 0.29), (-1.0, 0.5, -1.0)]:
        linear = (xdot_c, 30.0 ** 2 * (x_star - x_c) - 2.0 * 30.0 * xdot_c)
        assert reference_filter_derivatives(x_c, xdot_c, x_star, 30.0) == linear
        assert reference_filter_derivatives(x_c, xdot_c, x_star, 30.0, 10.0) == linear


def test_bounded_filter_approaches_at_the_bound_without_overshoot():
    x, v, bound, dt = 0.0, 0.0, 0.05, 1e-4
    peak = 0.0
    for _ in range(20000):  # 2 s
        _, a = reference_filter_derivatives(x, v, 0.072, 30.0, bound)
        v += a * dt
        x += v * dt
        peak = max(peak, abs(v))
    assert peak <= bound * (1 + 1e-9)
    assert x == pytest.approx(0.072, abs=1e-6)
    assert x <= 0.072 + 1e-9


def _integrated(state, x_star, f, bound, config, h, substeps=20000):
    """The continuous filter and impedance over h with the inputs held: RK4 in many substeps."""
    def rates(y):
        return np.array([*reference_filter_derivatives(y[0], y[1], x_star, config.filter_frequency, bound),
                         *target_impedance_derivatives(y[2], y[3], config.desired_force, f, config.target_inertia,
                                                       config.target_damping, config.target_stiffness)])
    y, dt = np.array(state, dtype=float), h / substeps
    for _ in range(substeps):
        k1 = rates(y)
        k2 = rates(y + 0.5 * dt * k1)
        k3 = rates(y + 0.5 * dt * k2)
        k4 = rates(y + dt * k3)
        y = y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


@pytest.mark.parametrize("bound", [math.inf, 0.02])
def test_the_sampled_step_is_the_exact_solution_for_inputs_held_over_the_tick(bound):
    """One tick of advance_normal_motion = the continuous filter and impedance integrated over the tick with
    x_hat*, f and the bound held (linear regime, and clipped: x_hat* 5 cm away, bound 2 cm/s)."""
    config, h = ForceLoopConfig(), 1e-3
    state = [0.01, 0.015, 1e-5, -2e-3]
    stepped = advance_normal_motion(state, 0.06, 4.2, bound, config, force_loop_step(config, h))
    np.testing.assert_allclose(stepped, _integrated(state, 0.06, 4.2, bound, config, h), rtol=1e-9, atol=1e-13)


def test_the_sampled_filter_approaches_at_the_bound_without_overshoot():
    config, h = ForceLoopConfig(), 1e-3
    step = force_loop_step(config, h)
    state, bound, peak = np.zeros(4), 0.05, 0.0
    for _ in range(2000):  # 2 s of 1 ms ticks, x_hat* 72 mm away (a soft surface)
        state = advance_normal_motion(state, 0.072, config.desired_force, bound, config, step)
        peak = max(peak, abs(state[1]))
    assert peak <= bound * (1 + 1e-9)
    assert state[0] == pytest.approx(0.072, abs=1e-6) and state[0] <= 0.072 + 1e-9
    assert state[2:] == pytest.approx([0.0, 0.0], abs=1e-15)  # no force error: E stays 0


def test_the_sampled_impedance_is_stable_where_an_euler_step_is_not():
    """The target impedance's modes (-375, -400 1/s with the defaults) at a 10 ms tick: the exact step decays to
    the static deviation (F_d - f) / K_m where forward Euler (|1 + h lambda| = 3) would diverge."""
    config = ForceLoopConfig()
    step = force_loop_step(config, 1e-2)
    state = np.zeros(4)
    for _ in range(200):
        state = advance_normal_motion(state, 0.0, config.desired_force - 3.0, math.inf, config, step)
    assert state[2] == pytest.approx(3.0 / config.target_stiffness, rel=1e-9) and abs(state[3]) < 1e-12


def test_joint_rates_hold_the_held_joint_and_move_the_tool_along_n():
    rng = np.random.default_rng(1)
    for _ in range(20):
        J_bar, Z, n = _random_decomposition(rng)
        Z[1] = math.copysign(max(abs(Z[1]), 0.2), Z[1])
        rates = joint_rates_along_normal(J_bar, Z, n, held_joint=1, min_abs_z=0.1)
        assert abs(rates[1]) < 1e-12
        # the added motion is self-motion only: a multiple of Z
        difference = rates - J_bar[:, :3] @ n
        assert np.allclose(difference, Z * (difference @ Z) / (Z @ Z), atol=1e-12)
    J_bar, Z, n = _random_decomposition(rng)
    assert np.array_equal(joint_rates_along_normal(J_bar, Z, n), J_bar[:, :3] @ n)


def test_joint_rates_release_the_hold_continuously_where_z_vanishes():
    rng = np.random.default_rng(2)
    J_bar, Z, n = _random_decomposition(rng)
    Z[1] = 0.0
    assert np.array_equal(joint_rates_along_normal(J_bar, Z, n, held_joint=1, min_abs_z=0.1), J_bar[:, :3] @ n)
    Z[1] = 1e-6
    assert np.allclose(joint_rates_along_normal(J_bar, Z, n, held_joint=1, min_abs_z=0.1), J_bar[:, :3] @ n,
                       atol=1e-3)


def test_speed_bound_never_lets_a_joint_pass_its_fraction_of_the_limit():
    rng = np.random.default_rng(3)
    for fraction in (0.2, 0.5, 1.0):
        for _ in range(50):
            rates = rng.normal(size=7) * rng.uniform(0.1, 20.0)
            bound = approach_speed_bound(rates, LIMITS, fraction)
            assert np.all(np.abs(rates) * bound <= fraction * LIMITS * (1 + 1e-12))
            assert np.max(np.abs(rates) * bound / LIMITS) == pytest.approx(fraction)  # and uses it fully
    assert approach_speed_bound(np.zeros(7), LIMITS, 0.5) == math.inf


def test_ramp_starts_at_the_activation_speed_and_reaches_the_bound():
    assert ramped_speed_bound(0.2, 0.0, 0.0, 0.1) == 0.0
    assert ramped_speed_bound(0.2, 0.0, 0.05, 0.1) == pytest.approx(0.1)
    assert ramped_speed_bound(0.2, 0.0, 0.1, 0.1) == 0.2
    assert ramped_speed_bound(0.2, 0.3, 0.05, 0.1) == pytest.approx(0.25)
    assert ramped_speed_bound(0.2, 0.0, 0.0, 0.0) == 0.2
    assert ramped_speed_bound(math.inf, 0.0, 0.0, 0.1) == math.inf


@pytest.mark.parametrize("value", [0.0, -0.1, 1.5, math.nan, math.inf])
def test_config_rejects_a_fraction_outside_0_1(value):
    with pytest.raises(ValueError, match="approach_speed_fraction"):
        ForceLoopConfig(approach_speed_fraction=value).validate()


def test_config_accepts_no_bound_and_rejects_a_negative_ramp():
    ForceLoopConfig(approach_speed_fraction=None).validate()
    with pytest.raises(ValueError, match="approach_ramp_time"):
        ForceLoopConfig(approach_ramp_time=-0.1).validate()


def _soft_surface_adaptation():
    """(config, surface normal, J_bar, Z, kinematics) of an activated adaptation far from x_hat* (a soft surface)."""
    from types import SimpleNamespace

    rng = np.random.default_rng(4)
    J_bar, Z, _ = _random_decomposition(rng)
    config = ForceLoopConfig(desired_force=20.0, initial_stiffness=100.0, approach_ramp_time=0.05)
    return config, np.array([0.0, 0.0, -1.0]), J_bar, Z, SimpleNamespace(J_bar=J_bar, Z=Z, position=np.zeros(3))


def test_adapter_bounds_its_filter_speed_by_the_joint_limits():
    """An activated adapter far from x_hat* (a soft surface): the filter state's speed never passes the bound of
    the kinematics it is given, and that bound keeps every joint within the fraction of its limit."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

    from drake_afc.systems.trajectory_adapter import TrajectoryAdapter

    config, n, J_bar, Z, d = _soft_surface_adaptation()
    builder = DiagramBuilder()
    adapter = builder.AddSystem(TrajectoryAdapter(config, n, np.zeros(3), activation_time=0.0,
                                                  velocity_limits=LIMITS, held_joint=1, min_abs_z=0.1))
    nominal = np.zeros(19)
    nominal[3] = 1.0  # identity quaternion
    sources = [ConstantVectorSource(nominal), ConstantVectorSource([100.0]), ConstantVectorSource(np.zeros(6))]
    for source, port in zip(sources, (adapter.GetInputPort("nominal_task_state"),
                                      adapter.GetInputPort("stiffness_estimate"),
                                      adapter.GetInputPort("contact_wrench"))):
        builder.Connect(builder.AddSystem(source).get_output_port(), port)
    kinematics = builder.AddSystem(ConstantValueSource(AbstractValue.Make(d)))
    builder.Connect(kinematics.get_output_port(), adapter.GetInputPort("kinematics"))
    simulator = Simulator(builder.Build())
    context = adapter.GetMyContextFromRoot(simulator.get_context())
    assert context.num_continuous_states() == 4

    bound = approach_speed_bound(joint_rates_along_normal(J_bar, Z, n, 1, 0.1), LIMITS, config.approach_speed_fraction)
    peak = 0.0
    for t in np.linspace(0.01, 1.0, 100):
        simulator.AdvanceTo(t)
        peak = max(peak, abs(context.get_continuous_state_vector()[1]))
        assert adapter.approach_speed_bound(context) <= bound * (1 + 1e-12)
    assert peak <= bound * (1 + 1e-6)
    assert peak >= 0.9 * bound  # the bound is used, not just respected (x_hat* is 0.2 m away)


def test_the_sampled_adaptation_bounds_its_filter_speed_by_the_joint_limits():
    """The same adaptation stepped at 1 ms ticks by the sampled loop's kernel: activated at the first tick, its
    filter's speed never passes the bound and reaches it."""
    from drake_afc.math.compiled_force_loop import TICK_STEPPED, force_loop_tick
    from drake_afc.systems.trajectory_adapter import TrajectoryAdaptation

    config, n, J_bar, Z, _ = _soft_surface_adaptation()
    h = 1e-3
    adaptation = TrajectoryAdaptation(config, n, np.zeros(3), 0.0, velocity_limits=LIMITS, held_joint=1,
                                      min_abs_z=0.1)
    nominal = np.zeros(19)
    nominal[3] = 1.0
    filter_state, activation = np.zeros(4), TrajectoryAdaptation.initial_activation()
    parameters = adaptation.tick_parameters(force_loop_step(config, h))
    bound = approach_speed_bound(joint_rates_along_normal(J_bar, Z, n, 1, 0.1), LIMITS, config.approach_speed_fraction)
    peak = 0.0
    desired, loop_state, position = np.zeros(19), np.zeros(5), np.zeros(3)
    for k in range(1000):
        t = k * h
        after, activated = filter_state.copy(), activation.copy()
        assert force_loop_tick(t, filter_state, activation, 100.0, np.zeros(6), nominal, position, J_bar, Z,
                               parameters, desired, loop_state, after, activated) == TICK_STEPPED
        filter_state, activation = after, activated
        assert activation[0] == 1.0 and activation[1] == 0.0  # activated at t = 0 (activation_time), once
        peak = max(peak, abs(filter_state[1]))
    assert peak <= bound * (1 + 1e-9)
    assert peak >= 0.9 * bound


def _joint_speeds(J_bar, Z, n, bound, held_joint, min_abs_z):
    """Both resolutions of the motion along n at ``bound`` (m/s): with the held joint's self-motion, and without."""
    return (joint_rates_along_normal(J_bar, Z, n, held_joint, min_abs_z) * bound, J_bar[:, :3] @ n * bound)


def test_the_bound_is_the_faster_resolution_within_the_limits_and_the_held_joint_speed():
    """approach_speed_bound_at: at its bound one of the two resolutions (holding the joint, or not, the latter at
    HOLD_RELEASE of its own bound) keeps every joint within the fraction of its limit and the held joint within its
    speed, and no faster speed does."""
    rng = np.random.default_rng(4)
    fraction, cap, checked = 0.7, 0.2, 0
    for _ in range(200):
        J_bar, Z, n = _random_decomposition(rng)
        Z[1] *= rng.choice([1.0, 0.1, 0.01, 0.0])  # a hold that costs little, much, or is impossible
        bound = approach_speed_bound_at(J_bar, Z, n, LIMITS, fraction, 1, 0.03, cap)

        def fits(rates, speed, share=1.0):
            return (np.all(np.abs(rates) * speed <= share * fraction * LIMITS * (1 + 1e-12))
                    and abs(rates[1]) * speed <= share * cap * (1 + 1e-12))

        held, free = _joint_speeds(J_bar, Z, n, 1.0, 1, 0.03)
        assert fits(held, bound) or fits(free, bound, HOLD_RELEASE)
        faster = bound * 1.001
        assert not (fits(held, faster, 1 / (1 + 1e-12)) or fits(free, faster, HOLD_RELEASE / (1 + 1e-12)))
        checked += 1
    assert checked == 200


def test_where_the_hold_is_cheap_the_bound_is_the_holds():
    """Away from Z_2 = 0 the hold keeps joint 2 exactly still: the bound is the hold's unless moving joint 2 at its
    cap is faster; without a cap (None) it is the hold's alone, as without a held joint it is Jbar n's."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        J_bar, Z, n = _random_decomposition(rng)
        Z[1] = math.copysign(max(abs(Z[1]), 0.5), Z[1])
        hold = approach_speed_bound(joint_rates_along_normal(J_bar, Z, n, 1, 0.03), LIMITS, 0.7)
        free = J_bar[:, :3] @ n
        moving = HOLD_RELEASE * min(approach_speed_bound(free, LIMITS, 0.7), 0.2 / abs(free[1]))
        assert approach_speed_bound_at(J_bar, Z, n, LIMITS, 0.7, 1, 0.03, 0.2) == max(hold, moving)
        assert approach_speed_bound_at(J_bar, Z, n, LIMITS, 0.7, 1, 0.03, None) == hold
        assert approach_speed_bound_at(J_bar, Z, n, LIMITS, 0.7) == approach_speed_bound(free, LIMITS, 0.7)


def test_where_no_self_motion_moves_the_held_joint_its_speed_bounds_the_approach():
    """Z_2 = 0: the dive's own speed sets joint 2's, so the cap bounds the approach (the hold's bound alone would let
    the dive move joint 2 as fast as the other joints' limits allow)."""
    rng = np.random.default_rng(6)
    J_bar, Z, n = _random_decomposition(rng)
    Z[1], J_bar[1, :3] = 0.0, 1.5 * n  # the dive moves joint 2 at 1.5 rad/s per m/s
    rate = abs(float((J_bar[:, :3] @ n)[1]))
    bound = approach_speed_bound_at(J_bar, Z, n, LIMITS, 0.7, 1, 0.03, 0.2)
    assert bound == min(0.2 / rate, approach_speed_bound(J_bar[:, :3] @ n, LIMITS, 0.7))
    assert bound * rate <= 0.2 * (1 + 1e-12)
    assert approach_speed_bound_at(J_bar, Z, n, LIMITS, 0.7, 1, 0.03, None) * rate > 0.2  # uncapped, joint 2 faster


@pytest.mark.parametrize("value", [0.0, -0.1, math.nan, math.inf])
def test_config_rejects_a_held_joint_speed_that_is_not_a_positive_number(value):
    with pytest.raises(ValueError, match="approach_held_joint_speed"):
        ForceLoopConfig(approach_held_joint_speed=value).validate()
    ForceLoopConfig(approach_held_joint_speed=None).validate()
