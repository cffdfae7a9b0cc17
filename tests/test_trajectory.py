"""The nominal plan: rest-to-rest profiles, the initial-error offset, the LeafSystem."""

import numpy as np
import pytest

from drake_afc.math.pose_error import orientation_error_angle
from drake_afc.math.task_state import DesiredTaskState
from drake_afc.math.trajectory import (
    make_nominal_plan,
    rest_to_rest_profile,
    rotation_from_rotation_vector,
)
from drake_afc.systems.nominal_trajectory_source import NominalTrajectorySource


@pytest.mark.parametrize("kind", ["quintic", "cubic"])
def test_profile_ends_and_derivatives(kind):
    T = 3.0
    assert rest_to_rest_profile(0.0, T, kind) == (0.0, 0.0, 0.0)
    assert rest_to_rest_profile(T, T, kind) == (1.0, 0.0, 0.0)
    assert rest_to_rest_profile(5.0, T, kind) == (1.0, 0.0, 0.0)
    h = 1e-6
    for t in np.linspace(0.1, 2.9, 15):
        s_minus, sd_minus, _ = rest_to_rest_profile(t - h, T, kind)
        s_plus, sd_plus, _ = rest_to_rest_profile(t + h, T, kind)
        _, sd, sdd = rest_to_rest_profile(t, T, kind)
        assert sd == pytest.approx((s_plus - s_minus) / (2 * h), rel=1e-6, abs=1e-9)
        assert sdd == pytest.approx((sd_plus - sd_minus) / (2 * h), rel=1e-5, abs=1e-7)
    # Only the quintic starts and ends with zero acceleration (C2).
    start_acc = rest_to_rest_profile(1e-9, T, kind)[2]
    assert (abs(start_acc) < 1e-6) == (kind == "quintic")
    with pytest.raises(ValueError):
        rest_to_rest_profile(1.0, T, "linear")


def test_rotation_vector_exponential():
    phi = np.array([0.2363, 0.0105, -0.2043])
    R = rotation_from_rotation_vector(phi)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(R @ phi, phi, atol=1e-14)  # the axis is fixed
    assert orientation_error_angle(R, np.eye(3)) == pytest.approx(np.linalg.norm(phi))


def test_plan_applies_the_initial_error_and_reaches_the_end_at_contact_time():
    p0, R0 = np.array([0.2, 0.1, 1.2]), rotation_from_rotation_vector([0.3, -0.2, 1.0])
    offset_p, offset_r = [0.0024, 0.0113, 0.0072], [0.2363, 0.0105, -0.2043]
    plan = make_nominal_plan(p0, R0, [0, 0, -2.0], 0.1, 3.0, "quintic", offset_p, offset_r)
    start = plan.evaluate(0.0)
    np.testing.assert_allclose(p0 - start.position, offset_p)
    assert orientation_error_angle(R0, start.rotation) == pytest.approx(np.linalg.norm(offset_r))
    np.testing.assert_allclose(plan.evaluate(3.0).position, start.position + [0, 0, -0.1])
    np.testing.assert_allclose(plan.evaluate(4.5).position, plan.end_position)
    np.testing.assert_allclose(plan.evaluate(1.5).linear_velocity, [0, 0, -0.1 * 1.875 / 3.0])


def test_source_outputs_the_plan_at_the_context_time():
    plan = make_nominal_plan(np.zeros(3), np.eye(3), [0, 0, -1], 0.1, 3.0, "quintic")
    source = NominalTrajectorySource(plan)
    context = source.CreateDefaultContext()
    context.SetTime(1.2)
    out = DesiredTaskState.unpack(source.GetOutputPort("desired_task_state").Eval(context))
    expected = plan.evaluate(1.2)
    np.testing.assert_allclose(out.position, expected.position)
    np.testing.assert_allclose(out.linear_acceleration, expected.linear_acceleration)
    np.testing.assert_allclose(out.rotation, np.eye(3), atol=1e-15)


def test_the_source_packs_exactly_what_the_plan_evaluates():
    plan = make_nominal_plan([0.2, 0.1, 1.2], rotation_from_rotation_vector([0.3, -0.2, 1.0]), [0, 0, -1], 0.1, 3.0,
                             "quintic", [0.0024, 0.0113, 0.0072], [0.2363, 0.0105, -0.2043])
    source = NominalTrajectorySource(plan)
    context = source.CreateDefaultContext()
    for t in (0.0, 0.7, 1.5, 2.999, 3.0, 5.0):
        context.SetTime(t)
        np.testing.assert_array_equal(source.GetOutputPort("desired_task_state").Eval(context),
                                      plan.evaluate(t).pack())
