"""The null task's hold of joint 2 and the self-motion during a planned correction (drake_afc.math.adaptive_law):
the moving hold target, the speed-weighted self-motion, and the unavoidable joint-2 speed that F5 is judged by."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.systems.primitives import Integrator

from drake_afc.correction import (
    choose_correction_null_motion,
    correction_hold_slowdown,
    fastest_correction_time,
    resolve_correction_null_motion,
)
from drake_afc.diagram import build_diagram
from drake_afc.scenario_plan import nominal_plan_for
from drake_afc.math.adaptive_law import (
    JOINT2,
    damped_inverse,
    hold_target_rate,
    hold_window_after_correction,
    n2_moving_target_term,
    null_reference_n2,
    null_reference_speed_weighted,
)
from drake_afc.math.null_clamp import unavoidable_joint_speed
from drake_afc.math.control_law import ControlLaw
from drake_afc.math.joint_motion import least_peak_speed_ratio
from drake_afc.scenario import load_scenario

LIMITS = np.array([1.483, 1.483, 1.745, 1.309, 2.269, 2.356, 2.356])  # iiwa14 (rad/s)


def _joint_motion(rng):
    """A task part a = Jbar xdot_r (rad/s) and a null vector Z of plausible size, with their rates."""
    return (0.5 * rng.normal(size=7), 0.3 * rng.normal(size=7), rng.normal(size=7), 0.2 * rng.normal(size=7))


def test_the_hold_target_stays_put_where_the_hold_acts_unmodified():
    # the reference velocity is the hold's own -gain (q - target): nothing moves the target
    assert hold_target_rate(-5.0 * (0.3 - 0.25), 0.3, 0.25, 5.0) == pytest.approx(0.0, abs=1e-15)
    # a clamp left joint 2 moving at 0.1 rad/s where the hold wanted -0.25: the target follows the difference
    assert hold_target_rate(0.1, 0.3, 0.25, 5.0) == pytest.approx(0.1 + 0.25)


def test_with_a_yielding_target_the_hold_error_decays_whatever_limits_the_joint():
    """Ideal tracking of a reference that a clamp holds at a fixed speed: q - target decays at the gain."""
    gain, h = 5.0, 1e-4
    q, target = 0.4, 0.3
    for _ in range(int(1.0 / h)):
        qdot_r = float(np.clip(-gain * (q - target), -0.05, 0.05))  # the limits let joint 2 move at most 0.05
        target += h * hold_target_rate(qdot_r, q, target, gain)
        q += h * qdot_r
    # each Euler step: e <- e + h (qdot_r - target_rate) = (1 - gain h) e, clamped or not
    assert q - target == pytest.approx(0.1 * (1.0 - gain * h) ** int(1.0 / h), rel=1e-9)
    assert q - target < 0.1 * np.exp(-gain * 1.0) * 1.01


@pytest.mark.parametrize("seed", range(5))
def test_the_moving_target_term_is_the_rate_of_the_hold_reference(seed):
    """d/dt of N2's v_r along a motion whose target moves at hold_target_rate equals vdot_r plus the term."""
    rng = np.random.default_rng(seed)
    row, row_dot = rng.normal(size=6), 0.3 * rng.normal(size=6)
    xdot, xddot = 0.2 * rng.normal(size=6), 0.5 * rng.normal(size=6)
    Z_j, Z_j_dot, q, qdot = 0.4 + 0.1 * seed, 0.3, 0.2, -0.1
    gain, min_abs_z, target, beta = 5.0, 0.1, 0.15, 0.7
    posture = 0.3  # the reference blended with N2 (constant here)

    def blended(dt, target_now):
        hold = null_reference_n2(row + dt * row_dot, row_dot, Z_j + dt * Z_j_dot, Z_j_dot, xdot + dt * xddot, xddot,
                                 q + dt * qdot, qdot, target_now, gain, min_abs_z)
        return (1 - beta) * posture + beta * hold.v_r, hold

    v_r, hold = blended(0.0, target)
    target_rate = hold_target_rate(float(row @ xdot) + Z_j * v_r, q, target, gain)
    dt = 1e-7
    rate = (blended(dt, target + dt * target_rate)[0] - blended(-dt, target - dt * target_rate)[0]) / (2 * dt)
    term = n2_moving_target_term(row, xdot, Z_j, v_r, q, target, gain, min_abs_z)
    assert rate == pytest.approx(beta * (hold.vdot_r + term), rel=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_the_speed_weighted_self_motion_minimises_the_limit_weighted_speed(seed):
    a, _, Z, _ = _joint_motion(np.random.default_rng(seed))
    weights = 1.0 / LIMITS**2
    v = null_reference_speed_weighted(a, np.zeros(7), Z, np.zeros(7), weights).v_r
    grid = v + np.linspace(-1.0, 1.0, 2001)
    costs = [np.sum(weights * (a + Z * g) ** 2) for g in grid]
    assert np.argmin(costs) == 1000  # the grid's centre, v itself


@pytest.mark.parametrize("seed", range(5))
def test_the_speed_weighted_rate_is_the_time_derivative(seed):
    a, a_dot, Z, Z_dot = _joint_motion(np.random.default_rng(seed))
    weights = 1.0 / LIMITS**2
    dt = 1e-7
    ahead = null_reference_speed_weighted(a + dt * a_dot, a_dot, Z + dt * Z_dot, Z_dot, weights).v_r
    behind = null_reference_speed_weighted(a - dt * a_dot, a_dot, Z - dt * Z_dot, Z_dot, weights).v_r
    assert (ahead - behind) / (2 * dt) == pytest.approx(
        null_reference_speed_weighted(a, a_dot, Z, Z_dot, weights).vdot_r, rel=1e-6)


def test_the_hold_blends_in_after_the_correction_comes_to_rest():
    assert hold_window_after_correction(0.64, 0.2) == (0.64, pytest.approx(0.84))


def test_the_unavoidable_joint_speed_is_zero_where_the_null_space_can_hold_the_joint():
    a = np.array([0.2, 0.1, -0.1, 0.0, 0.1, 0.0, 0.1])
    Z = np.array([1.0, 0.5, 0.2, 0.0, -0.3, 0.1, 0.4])
    assert unavoidable_joint_speed(a, Z, JOINT2, LIMITS) == pytest.approx(0.0, abs=1e-15)


def test_the_unavoidable_joint_speed_where_the_limits_stop_the_hold():
    # holding joint 1 (index 1) needs v = -0.2 / 0.1 = -2, which would take joint 0 to 0.5 - 2 = -1.5 < -1:
    # the limits allow v >= -1.5, leaving qdot_1 = 0.2 - 0.15
    a, Z, limits = np.array([0.5, 0.2, 0.0]), np.array([1.0, 0.1, 0.0]), np.ones(3)
    assert unavoidable_joint_speed(a, Z, 1, limits) == pytest.approx(0.05)
    # where Z_j = 0 the self-motion does not move the joint at all
    assert unavoidable_joint_speed(a, np.array([1.0, 0.0, 0.0]), 1, limits) == pytest.approx(0.2)


@pytest.mark.parametrize("seed", range(10))
def test_the_unavoidable_joint_speed_is_the_minimum_over_every_admissible_self_motion(seed):
    a, _, Z, _ = _joint_motion(np.random.default_rng(seed))
    grid = np.linspace(-10.0, 10.0, 200001)
    speeds = a[None, :] + Z[None, :] * grid[:, None]
    constrained = np.abs(a) <= LIMITS  # a joint already over its limit imposes nothing (as the clamp)
    admissible = np.all(np.abs(speeds[:, constrained]) <= LIMITS[constrained], axis=1)
    expected = np.min(np.abs(speeds[admissible, JOINT2]))
    assert unavoidable_joint_speed(a, Z, JOINT2, LIMITS) == pytest.approx(expected, abs=2e-4)


def test_the_damped_division_is_shared_by_the_moving_target_term():
    """Below min |Z_j| the term divides as N2 does (damped_inverse): continuous and zero at Z_j = 0."""
    row, xdot = np.ones(6), 0.1 * np.ones(6)
    assert n2_moving_target_term(row, xdot, 0.0, 0.3, 0.0, 0.0, 5.0, 0.1) == 0.0
    small = n2_moving_target_term(row, xdot, 0.05, 0.3, 0.0, 0.0, 5.0, 0.1)
    assert small == pytest.approx(5.0 * (0.6 + 0.05 * 0.3) * damped_inverse(0.05, 0.1)[0])


# A posture whose initial-error correction is slow on Jbar alone: Jbar drives the light wrist hardest (task_12 of the
# generalisation sample).
WRIST_BOUND_POSTURE = ["robot.initial_joint_positions_deg=[44.69, 24.049, -130.443, -54.776, 22.76, -22.856, 154.988]",
                       "trajectory.contact_time=2.0", "simulation_duration=0.01", "output.record_replay=false"]


def _built(overrides):
    return build_diagram(load_scenario("diagrams/paper_fig3.yaml", overrides))


def _timed(plan):
    return plan.correction.duration, plan.correction.null_motion


def test_the_speed_weighted_correction_is_timed_for_its_self_motion_and_the_hold_follows_it():
    _, held = _built([*WRIST_BOUND_POSTURE, "controller.correction.null_motion=none"])
    _, weighted = _built([*WRIST_BOUND_POSTURE, "controller.correction.null_motion=speed_weighted"])
    t_held, t_weighted = held.plan.correction.duration, weighted.plan.correction.duration
    assert t_weighted < 0.6 * t_held  # measured: 0.64 s against 1.45 s
    assert held.controller.law.joint2_activation == (0.0, 0.0)  # N2 throughout
    assert weighted.controller.law.joint2_activation == (t_weighted, pytest.approx(t_weighted + 0.2))
    assert (held.plan.correction.null_motion, weighted.plan.correction.null_motion) == ("none", "speed_weighted")
    plan = nominal_plan_for(load_scenario("diagrams/paper_fig3.yaml", WRIST_BOUND_POSTURE),
                            held.projector.nominal_plant, held.q0)
    assert correction_hold_slowdown(held.projector, plan, held.q0) == pytest.approx(t_held / t_weighted, rel=1e-12)


def test_auto_gives_up_the_hold_during_the_correction_only_where_holding_makes_it_slow():
    """correction.null_motion: auto (the default) holds joint 2 unless the speed-weighted correction is more than
    correction.hold_slowdown times shorter: from the wrist-bound posture (1.45 s held, 0.64 s weighted) it takes
    the speed-weighted one, from the paper's start (1.11 s either way) it keeps the hold; the plan and the
    controller say which (the run's metric: tests/test_paper_scenario.py)."""
    _, wrist = _built(WRIST_BOUND_POSTURE)
    _, weighted = _built([*WRIST_BOUND_POSTURE, "controller.correction.null_motion=speed_weighted"])
    assert _timed(wrist.plan) == _timed(weighted.plan) == (pytest.approx(0.64, abs=0.01), "speed_weighted")
    assert wrist.controller.law.joint2_activation == weighted.controller.law.joint2_activation
    _, paper = _built(["simulation_duration=0.01", "output.record_replay=false"])
    _, paper_held = _built(["simulation_duration=0.01", "output.record_replay=false",
                            "controller.correction.null_motion=none"])
    assert _timed(paper.plan) == _timed(paper_held.plan) == (pytest.approx(1.11, abs=0.01), "none")
    assert paper.controller.law.joint2_activation == (0.0, 0.0)
    # the paper's held correction ends after 1 s, but the speed-weighted one is no shorter: the plan says so
    assert "no shorter" in paper.plan.correction.reason
    # at a slowdown above the wrist posture's ratio of durations the hold stays only where it meets the deadline:
    # the held 1.45 s misses 1 s, so the faster one is taken
    plan = nominal_plan_for(load_scenario("diagrams/paper_fig3.yaml", WRIST_BOUND_POSTURE),
                            wrist.projector.nominal_plant, wrist.q0)
    ratio = correction_hold_slowdown(wrist.projector, plan, wrist.q0)  # measured 2.25
    slow = f"controller.correction.hold_slowdown={ratio * 1.05:.3f}"
    _, deadline = _built([*WRIST_BOUND_POSTURE, slow])
    assert deadline.plan.correction.null_motion == "speed_weighted"
    assert "deadline" in deadline.plan.correction.reason
    _, strict = _built([*WRIST_BOUND_POSTURE, slow, "controller.correction.deadline=2.0"])
    assert strict.plan.correction.null_motion == "none" and strict.controller.law.joint2_activation == (0.0, 0.0)
    for slowdown, time, expected in ((1.0, 2.0, "speed_weighted"), (ratio * 1.05, 2.0, "none"),
                                     (ratio * 1.05, 1.0, "speed_weighted")):
        choice = resolve_correction_null_motion(wrist.projector, plan, wrist.q0, slowdown, deadline=time)
        assert choice.null_motion == expected
    # without an initial error there is nothing to choose
    start = wrist.projector.compute(wrist.q0, np.zeros(7))
    no_error = dataclasses.replace(plan, start_position=start.position, rotation=start.rotation)
    assert resolve_correction_null_motion(wrist.projector, no_error, wrist.q0, 1.0).null_motion == "none"


@pytest.mark.parametrize("held, weighted, expected, says", [
    (1.46, 1.2, "speed_weighted", "deadline"),  # the hold misses 1 s, the speed-weighted one is faster
    (1.46, 0.9, "speed_weighted", "deadline"),
    (0.9, 0.5, "speed_weighted", "times"),  # within the deadline, but holding is more than 1.5 times slower
    (0.9, 0.7, "none", "within"),  # within both
    (1.11, 1.11, "none", "no shorter"),  # paper_fig3: the elbow limits both
])
def test_auto_takes_the_faster_correction_where_the_held_one_misses_the_deadline(held, weighted, expected, says):
    choice = choose_correction_null_motion(held, weighted, slowdown=1.5, deadline=1.0)
    assert choice.null_motion == expected and says in choice.reason


def test_a_controller_given_auto_with_a_timed_correction_takes_the_plans_self_motion():
    scenario = load_scenario("diagrams/paper_fig3.yaml", WRIST_BOUND_POSTURE)
    _, handles = build_diagram(scenario)
    assert scenario.controller.correction.null_motion == "auto"
    assert handles.controller.law.speed_weights is not None  # the plan's speed_weighted, not auto
    with pytest.raises(ValueError, match=r"correction\.null_motion 'auto'"):
        ControlLaw(scenario.controller, handles.q0, handles.controller.law.null_rates, correction=(0.6, 0.2))


def test_the_hold_target_is_a_drake_integrator_continuous_and_a_state_of_the_sampled_loop():
    diagram, handles = _built(WRIST_BOUND_POSTURE)
    assert handles.controller.law.yields_hold
    assert isinstance(diagram.GetSubsystemByName("controller_hold_target"), Integrator)
    sampled, handles = _built([*WRIST_BOUND_POSTURE, "control_period=0.001"])
    assert not sampled.HasSubsystemNamed("controller_hold_target") and handles.controller.HasOutputPort("hold_offset")
    assert "hold" in handles.controller.memory_layout
    fixed, handles = _built([*WRIST_BOUND_POSTURE, "controller.null_task.joint2_gain=0"])
    assert not handles.controller.law.yields_hold and not fixed.HasSubsystemNamed("controller_hold_target")


@pytest.mark.parametrize("seed", range(10))
def test_the_least_peak_speed_ratio_is_the_minimum_over_every_self_motion(seed):
    a, _, Z, _ = _joint_motion(np.random.default_rng(seed))
    ratio, v = least_peak_speed_ratio(a, Z, LIMITS)
    assert np.max(np.abs(a + Z * v) / LIMITS) == pytest.approx(ratio, rel=1e-12)
    grid = np.linspace(v - 2.0, v + 2.0, 40001)
    brute = np.min(np.max(np.abs(a[None, :] + Z[None, :] * grid[:, None]) / LIMITS, axis=1))
    assert ratio <= brute + 1e-12 and ratio == pytest.approx(brute, abs=1e-4)


def test_the_fastest_correction_bounds_the_planned_one_from_below():
    """The yardstick of F1: full limits, the speed-optimal self-motion and no ramps cannot be slower than the
    planned correction (0.8 of the limits, Jbar or the speed-weighted self-motion, ramps)."""
    for overrides in (WRIST_BOUND_POSTURE, [*WRIST_BOUND_POSTURE, "controller.correction.null_motion=speed_weighted"]):
        scenario = load_scenario("diagrams/paper_fig3.yaml", overrides)
        _, handles = build_diagram(scenario)
        plan = nominal_plan_for(scenario, handles.projector.nominal_plant, handles.q0)
        fastest = fastest_correction_time(handles.projector, plan, handles.q0)
        assert 0.0 < fastest < handles.plan.correction.duration
    # without an initial error there is nothing to correct
    start = dataclasses.replace(plan, start_position=handles.projector.compute(handles.q0, np.zeros(7)).position,
                                rotation=handles.projector.compute(handles.q0, np.zeros(7)).rotation)
    assert fastest_correction_time(handles.projector, start, handles.q0) == 0.0


def test_f5_is_judged_within_the_joint_speed_bound_the_controller_keeps():
    from drake_afc.metrics import hold_speed_limit_fraction
    from drake_afc.scenario import AdaptiveFuzzy, Oracle, ReferenceImpedance
    from drake_afc.systems.fuzzy_adaptive_controller_config import SpeedGovernor

    assert hold_speed_limit_fraction(AdaptiveFuzzy()) == AdaptiveFuzzy().speed_governor.fraction == 0.8
    assert hold_speed_limit_fraction(Oracle(speed_governor=SpeedGovernor(fraction=0.6))) == 0.6
    no_bound = AdaptiveFuzzy(speed_governor=SpeedGovernor(fraction=0.0))
    assert hold_speed_limit_fraction(no_bound) == 1.0  # no bound: the limits
    assert hold_speed_limit_fraction(ReferenceImpedance()) == 1.0
    # A tighter bound leaves more of joint 2's speed unavoidable (the example above: v >= -1.3 at 0.8).
    a, Z = np.array([0.5, 0.2, 0.0]), np.array([1.0, 0.1, 0.0])
    assert unavoidable_joint_speed(a, Z, 1, 0.8 * np.ones(3)) == pytest.approx(0.07)


def test_the_generalisation_sample_leaves_out_starts_whose_error_no_controller_corrects_in_1_s():
    import sys
    from pathlib import Path

    from drake_afc.plant_builder import build_nominal_plant

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from generalisation_cases import MAX_FASTEST_CORRECTION, fastest_correction

    plant = build_nominal_plant()
    scenario = load_scenario("diagrams/paper_fig3.yaml")
    # The paper's start can be corrected in 0.73 s; seed 0's draw rejected by the rule cannot within 2 s.
    assert fastest_correction(plant, np.deg2rad(scenario.robot.initial_joint_positions_deg), scenario) < MAX_FASTEST_CORRECTION
    rejected = np.deg2rad([67.677, 38.147, 48.012, 40.482, 26.397, -83.1, 53.299])
    assert fastest_correction(plant, rejected, scenario) > 2.0 > MAX_FASTEST_CORRECTION
