"""The contact criteria of the metrics (drake_afc.metrics): the overshoot allowance, and F5's two yardsticks, the
joint-2 speed no self-motion removes from the measured task motion and from the planned one."""

from types import SimpleNamespace

import numpy as np
import pytest

from drake_afc.metrics import (
    ApproachBound,
    joint2_hold_metrics,
    overshoot_allowance,
    planned_task_velocity,
    within_overshoot,
)


@pytest.mark.parametrize("desired_force, allowance", [(5.0, 0.5), (20.0, 2.0), (2.0, 0.2), (1.0, 0.2), (0.0, 0.2)])
def test_the_overshoot_allowance_is_a_tenth_of_the_desired_force_and_at_least_0_2_n(desired_force, allowance):
    assert overshoot_allowance(desired_force) == pytest.approx(allowance)


def test_the_overshoot_criterion():
    assert within_overshoot(0.5, 5.0) and not within_overshoot(0.51, 5.0)
    assert within_overshoot(0.2, 1.0) and not within_overshoot(0.21, 1.0)
    assert within_overshoot(None, 5.0) is None  # no contact: nothing to judge


def test_the_planned_velocity_clips_only_the_force_loops_normal_shift():
    normal = np.array([0.0, 0.6, -0.8])
    tangent = np.array([1.0, 0.0, 0.0])
    desired = np.concatenate([0.3 * normal + 0.1 * tangent, [0.2, -0.1, 0.05]])
    nominal = np.concatenate([0.1 * tangent, [0.2, -0.1, 0.05]])  # the plan has no motion along n: all is the shift
    planned = planned_task_velocity(desired, nominal, normal, 0.05)
    np.testing.assert_allclose(planned, np.concatenate([0.05 * normal + 0.1 * tangent, [0.2, -0.1, 0.05]]),
                               atol=1e-15)
    assert planned_task_velocity(-desired, -nominal, normal, 0.05)[:3] @ normal == pytest.approx(-0.05)
    np.testing.assert_array_equal(planned_task_velocity(desired, nominal, normal, np.inf), desired)


def test_the_plans_own_approach_along_the_normal_is_not_clipped():
    """The nominal plan descends toward the surface at 0.09 m/s where the force loop's bound is 0.01 m/s: the plan's
    motion is what it asks (a test sample's F5 counted joint 2's share of it as avoidable); only the force loop's
    shift beyond it is clipped."""
    normal = np.array([0.0, 0.0, -1.0])
    nominal = np.array([0.02, 0.0, -0.09, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(planned_task_velocity(nominal, nominal, normal, 0.01), nominal, atol=1e-15)
    desired = nominal + np.array([0.0, 0.0, -0.05, 0.0, 0.0, 0.0])  # the force loop dives 0.05 m/s more
    np.testing.assert_allclose(planned_task_velocity(desired, nominal, normal, 0.01),
                               nominal + np.array([0.0, 0.0, -0.01, 0.0, 0.0, 0.0]), atol=1e-15)


def _projector(measured_speed_x: float):
    """A stand-in projector: a task velocity v_x asks the joints a = [0.5, 0.2, 0, ...] v_x, Z = [1, 0.1, 0, ...]
    (the example of tests/test_null_hold.py: holding joint 2 at v_x = 1 drives joint 1 past its limit)."""
    J_bar = np.zeros((7, 6))
    J_bar[:2, 0] = [0.5, 0.2]
    Z = np.array([1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    velocity = np.array([measured_speed_x, 0.0, 0.0, 0.0, 0.0, 0.0])
    return SimpleNamespace(compute=lambda q, qdot: SimpleNamespace(J_bar=J_bar, Z=Z, task_velocity=velocity))


def test_f5_against_the_plan_does_not_excuse_a_motion_faster_than_the_plan_asks():
    """A dive along n at 1 m/s that the plan and the force loop's bound (0.5 m/s) do not ask: the measured
    yardstick calls 0.05 rad/s of joint 2 unavoidable, the planned one none of it."""
    times = np.array([0.5, 1.0, 1.5])
    state = np.zeros((3, 14))
    state[:, 7 + 1] = 0.05  # |qdot_2|
    limits = np.ones(7)
    normal = np.array([1.0, 0.0, 0.0, ])
    desired = np.tile([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], (3, 1))  # the force loop's reference dives at 1 m/s
    nominal = np.zeros((3, 6))  # from a plan at rest
    # approach bound 0.25 * min(1 / 0.5, 1 / 0.2) = 0.5 m/s with no joint held
    metrics = joint2_hold_metrics(_projector(1.0), times, state, limits, desired_velocity=desired,
                                  nominal_velocity=nominal, normal=normal, approach=ApproachBound(limits, 0.25, None, 0.1, None))
    assert metrics["joint2_unavoidable_velocity_max_after_1s_rad_per_s"] == pytest.approx(0.05)
    assert metrics["joint2_velocity_excess_max_after_1s_rad_per_s"] == pytest.approx(0.0, abs=1e-12)
    assert metrics["joint2_planned_unavoidable_velocity_max_after_1s_rad_per_s"] == pytest.approx(0.0, abs=1e-12)
    assert metrics["joint2_velocity_excess_over_plan_max_after_1s_rad_per_s"] == pytest.approx(0.05)
    # without the bound the reference's own 1 m/s is the plan: the same 0.05 rad/s is unavoidable
    unbounded = joint2_hold_metrics(_projector(1.0), times, state, limits, desired_velocity=desired,
                                    nominal_velocity=nominal, normal=normal)
    assert unbounded["joint2_planned_unavoidable_velocity_max_after_1s_rad_per_s"] == pytest.approx(0.05)
    # the same 1 m/s as the plan's own motion (no force-loop shift) is not clipped: unavoidable too
    planned = joint2_hold_metrics(_projector(1.0), times, state, limits, desired_velocity=desired,
                                  nominal_velocity=desired, normal=normal, approach=ApproachBound(limits, 0.25, None, 0.1, None))
    assert planned["joint2_planned_unavoidable_velocity_max_after_1s_rad_per_s"] == pytest.approx(0.05)
    # a run shorter than 1 s, or without a logged plan: None
    assert set(joint2_hold_metrics(_projector(1.0), times[:1], state[:1], limits).values()) == {None}
    partial = joint2_hold_metrics(_projector(1.0), times, state, limits)
    assert partial["joint2_planned_unavoidable_velocity_max_after_1s_rad_per_s"] is None
