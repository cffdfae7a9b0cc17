"""The nominal plan: rest-to-rest profiles, the initial-error offset, its polynomial pieces, the source."""

import dataclasses

import numpy as np
import pytest

from drake_afc.math.pose_error import orientation_error_angle
from drake_afc.math.task_state import (
    DesiredTaskState,
    quaternion_wxyz_from_rotation,
    rotation_from_quaternion_wxyz,
)
from drake_afc.math.trajectory import (
    InitialErrorCorrection,
    make_nominal_plan,
    motion_pieces,
    motion_sample,
    quaternion_knots,
    rest_to_rest_profile,
    rotation_from_rotation_vector,
    tangential_slide,
)
from drake_afc.nonfinite import leaf_systems
from drake_afc.systems.nominal_trajectory_source import NominalTrajectorySource


@pytest.mark.parametrize("kind", ["quintic", "cubic"])
def test_profile_ends_and_derivatives(kind):
    T = 3.0
    assert rest_to_rest_profile(-1.0, T, kind) == (0.0, 0.0, 0.0)
    # right-continuous at the start: the cubic's acceleration jumps to 6 / T^2 there
    assert rest_to_rest_profile(0.0, T, kind) == (0.0, 0.0, 0.0 if kind == "quintic" else 6.0 / T**2)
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


def _plans() -> dict:
    """The test's plan without a correction, with one (the paper's error over 1.11 s, 0.2 s ramps), the same with
    the cubic descent, and with R_d a half turn (its quaternion's w = 0)."""
    plan = make_nominal_plan([0.2, 0.1, 1.2], rotation_from_rotation_vector([0.3, -0.2, 1.0]), [0, 0, -1], 0.1, 3.0,
                             "quintic", [0.0024, 0.0113, 0.0072], [0.2363, 0.0105, -0.2043])
    corrected = dataclasses.replace(plan, correction=InitialErrorCorrection(
        np.array([0.0024, 0.0113, 0.0072]), np.array([0.2363, 0.0105, -0.2043]), 1.11, 0.2))
    return {"step": plan, "corrected": corrected, "cubic": dataclasses.replace(corrected, profile="cubic"),
            "half_turn": dataclasses.replace(corrected, rotation=rotation_from_rotation_vector([np.pi, 0.0, 0.0])),
            "slide": dataclasses.replace(corrected, slide=np.array([0.0, 0.1, 0.05]), slide_start=3.5,
                                         slide_duration=1.5)}


TIMES = np.concatenate([np.linspace(0.0, 5.5, 1101), [0.2, 0.91, 1.11, 2.999, 3.0, 3.5, 5.0, 1e3]])


def test_a_slide_moves_along_the_surface_after_the_contact_and_rests_smoothly():
    plan = make_nominal_plan([0.2, 0.1, 1.2], np.eye(3), [0, 0, -1], 0.1, 3.0, "quintic", slide=[0.1, -0.05, 0.0],
                             slide_delay=0.5, slide_duration=2.0)
    assert (plan.slide_start, plan.end_time) == (3.5, 5.5)
    np.testing.assert_allclose(plan.evaluate(3.5).position, plan.end_position)  # pressing still until 3.5 s
    np.testing.assert_allclose(plan.evaluate(5.5).position, plan.end_position + [0.1, -0.05, 0.0])
    np.testing.assert_allclose(plan.evaluate(4.5).linear_velocity, np.array([0.1, -0.05, 0.0]) * 1.875 / 2.0)
    for t in (3.5, 5.5):  # C2 at both ends of the slide: velocity and acceleration continuous
        before, after = plan.evaluate(t - 1e-7), plan.evaluate(t + 1e-7)
        np.testing.assert_allclose(after.linear_velocity, before.linear_velocity, atol=1e-9)
        np.testing.assert_allclose(after.linear_acceleration, before.linear_acceleration, atol=1e-5)
    still = make_nominal_plan([0.2, 0.1, 1.2], np.eye(3), [0, 0, -1], 0.1, 3.0, "quintic")
    assert still.slide is None and still.end_time == 3.0


def test_a_slide_must_lie_in_the_surface_plane():
    n = np.array([0.0, 0.6, -0.8])
    assert tangential_slide([0, 0, 0], n) is None
    nearly = np.array([0.1, 0.0, 0.0]) + 5e-4 * n  # 0.5 % of its length along n: removed
    np.testing.assert_allclose(tangential_slide(nearly, n), [0.1, 0.0, 0.0], atol=1e-15)
    with pytest.raises(ValueError, match="must lie in the surface plane: its component along surface.normal is"):
        tangential_slide([0.1, 0.0, 0.01], [0, 0, -1])
    from drake_afc.scenario import load_scenario
    from drake_afc.validation import ScenarioError
    with pytest.raises(ScenarioError, match="trajectory.slide must lie in the surface plane"):
        load_scenario("diagrams/paper_fig3.yaml", ["trajectory.slide=[0, 0.1, 0.1]"]).validate()
    with pytest.raises(ScenarioError, match="trajectory.slide_duration"):
        load_scenario("diagrams/paper_fig3.yaml", ["trajectory.slide_duration=0"]).validate()


@pytest.mark.parametrize("name", ["step", "corrected", "cubic", "half_turn", "slide"])
def test_the_source_plays_what_the_plan_evaluates_to_round_off(name):
    plan = _plans()[name]
    source = NominalTrajectorySource(plan)
    context = source.CreateDefaultContext()
    port = source.GetOutputPort("desired_task_state")
    for t in TIMES:
        context.SetTime(t)
        out, expected = DesiredTaskState.unpack(port.Eval(context)), plan.evaluate(t)
        np.testing.assert_allclose(out.position, expected.position, rtol=0, atol=1e-14)
        np.testing.assert_allclose(out.linear_velocity, expected.linear_velocity, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.linear_acceleration, expected.linear_acceleration, rtol=0, atol=1e-10)
        np.testing.assert_allclose(out.angular_velocity, expected.angular_velocity, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.angular_acceleration, expected.angular_acceleration, rtol=0, atol=1e-10)
        np.testing.assert_allclose(out.rotation, expected.rotation, rtol=0, atol=1e-10)
        assert np.linalg.norm(port.Eval(context)[3:7]) == pytest.approx(1.0, abs=1e-10)


def test_the_source_is_drakes_cpp_systems_only():
    source = NominalTrajectorySource(_plans()["corrected"])
    assert source.GetOutputPort("desired_task_state").size() == 19
    assert all(type(system).__module__.startswith("pydrake") for system in leaf_systems(source))


@pytest.mark.parametrize("name", ["step", "corrected", "cubic", "slide"])
def test_the_motion_pieces_are_the_plan(name):
    """Evaluated with numpy, each piece reproduces motion_sample: the position and the remaining rotation error."""
    plan = _plans()[name]
    breaks, coefficients = motion_pieces(plan)
    assert coefficients.shape == (breaks.size - 1, 6, 7)
    for t in TIMES:
        i = min(int(np.searchsorted(breaks, t, side="right")) - 1, breaks.size - 2)
        value = coefficients[i] @ (t - breaks[i]) ** np.arange(7)
        np.testing.assert_allclose(value, motion_sample(plan, t), rtol=0, atol=1e-13)


def test_the_motion_pieces_refuse_a_profile_that_is_not_a_polynomial(monkeypatch):
    import drake_afc.math.trajectory as trajectory
    plan = _plans()["step"]
    monkeypatch.setattr(trajectory, "rest_to_rest_profile", lambda t, T, kind: (np.sin(min(max(t, 0.0), T)), 0, 0))
    with pytest.raises(ValueError, match="not a polynomial"):
        motion_pieces(plan)


def test_quaternion_knots_follow_the_correction():
    plan = _plans()["corrected"]
    times, quaternions, rates = quaternion_knots(plan, 1e-3)
    assert times[0] == 0.0 and times[-1] == pytest.approx(1.11) and np.diff(times).max() <= 1e-3 + 1e-15
    for t, q, qdot in zip(times[::100], quaternions[::100], rates[::100]):
        desired = plan.evaluate(t)
        np.testing.assert_allclose(rotation_from_quaternion_wxyz(q), desired.rotation, rtol=0, atol=1e-14)
        h = 1e-7  # qdot against a central difference of the exact rotation (sign fixed by q)
        ahead, behind = (quaternion_wxyz_from_rotation(plan.evaluate(t + s).rotation) for s in (h, -h))
        ahead, behind = (x if x @ q > 0 else -x for x in (ahead, behind))
        np.testing.assert_allclose(qdot, (ahead - behind) / (2 * h), atol=1e-7)
    assert np.all(np.sum(quaternions[1:] * quaternions[:-1], axis=1) > 0.99)  # no sign flip between knots
    with pytest.raises(ValueError):
        quaternion_knots(plan, 0.0)


def test_a_plan_that_ends_out_of_reach_is_reported(caplog):
    """Before the run: an end of the plan's motions that no configuration within the joint limits reaches (Drake's
    InverseKinematics from q(0)) is named in a warning; the shipped press-and-slide plan is within reach."""
    from drake_afc.scenario_plan import nominal_plan_for, warn_of_a_plan_out_of_reach
    from drake_afc.plant_builder import build_nominal_plant
    from drake_afc.scenario import load_scenario

    scenario = load_scenario("diagrams/press_and_slide.yaml")
    plant = build_nominal_plant(scenario.robot.model, tool_length=scenario.robot.tool_length)
    q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
    assert warn_of_a_plan_out_of_reach(plant, nominal_plan_for(scenario, plant, q0), q0) == []
    far = dataclasses.replace(scenario, trajectory=dataclasses.replace(scenario.trajectory, slide=[0.0, 1.0, 0.0]))
    with caplog.at_level("WARNING", logger="drake_afc.diagram"):
        assert warn_of_a_plan_out_of_reach(plant, nominal_plan_for(far, plant, q0), q0) == ["slide"]
    assert "the plan's slide ends at" in caplog.text and "out of the arm's reach from q(0)" in caplog.text
