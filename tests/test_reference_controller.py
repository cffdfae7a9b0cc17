"""The reference operational-space controller: the law alone, and the paper scenario closed loop."""

import numpy as np
import pytest

from drake_afc.math.task_state import DesiredTaskState
from drake_afc.math.trajectory import rotation_from_rotation_vector
from drake_afc.plant_builder import build_nominal_plant
from drake_afc.systems.projector import TaskNullSpaceProjector
from drake_afc.systems.reference_controller import (
    ReferenceImpedanceController,
    operational_space_task_force,
)
from drake_afc.systems.reference_controller_config import ReferenceImpedance

Q0 = np.deg2rad([10, 20, 30, 10, 50, 60, 70])
NORMAL = np.array([0.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def projector():
    return TaskNullSpaceProjector(build_nominal_plant())


def _law(d, desired, **overrides):
    gains = dict(kp_position=100.0, kp_orientation=100.0, kd_position=20.0, kd_orientation=20.0, q_ref=Q0,
                 null_stiffness=0.0, null_damping=0.0, normal=NORMAL, press_weight=0.0, press_force=5.0,
                 normal_damping=10.0, contact_wrench=None)
    gains.update(overrides)
    return operational_space_task_force(d, desired, **gains)


def _task_acceleration(d, task_force, external_wrench=np.zeros(6)):
    """xddot of the nominal model under tau = J^T F_x + Zbar^T F_n and an external wrench on E."""
    tau = d.torque(task_force) + d.J.T @ external_wrench
    qddot = d.M_inv @ (tau - d.bias - d.gravity)
    return d.J @ qddot + d.Jdot_qdot, qddot


def test_commanded_task_acceleration_is_realised_with_the_exact_model(projector):
    rng = np.random.default_rng(0)
    d = projector.compute(Q0 + 0.2 * rng.standard_normal(7), 0.3 * rng.standard_normal(7))
    desired = DesiredTaskState(d.position + [0.01, -0.02, 0.005], rotation_from_rotation_vector([0.05, 0, 0.1]) @ d.rotation,
                               np.array([0.1, 0, 0]), np.array([0, 0.2, 0]), np.array([0.5, 0, 0]), np.zeros(3))
    xddot, _ = _task_acceleration(d, _law(d, desired))
    from drake_afc.math.pose_error import orientation_error

    e_o, _, R_e = orientation_error(d.rotation, desired.rotation)
    expected_lin = desired.linear_acceleration - 20 * (d.task_velocity[:3] - desired.linear_velocity) \
        - 100 * (d.position - desired.position)
    expected_rot = -20 * (d.task_velocity[3:] - R_e @ desired.angular_velocity) - 200 * e_o
    np.testing.assert_allclose(xddot, np.concatenate([expected_lin, expected_rot]), atol=1e-8)


def test_null_posture_task_does_not_accelerate_the_tool(projector):
    d = projector.compute(Q0 + 0.1, np.zeros(7))
    desired = DesiredTaskState(d.position, d.rotation, *[np.zeros(3)] * 4)
    with_null = _law(d, desired, null_stiffness=50.0, null_damping=5.0)
    without = _law(d, desired)
    assert abs(with_null[6] - without[6]) > 1e-3
    np.testing.assert_allclose(with_null[:6], without[:6])
    xddot, qddot = _task_acceleration(d, with_null)
    np.testing.assert_allclose(xddot, 0.0, atol=1e-9)
    assert np.linalg.norm(qddot) > 1e-3


def test_pressing_pushes_with_the_desired_force_along_the_normal(projector):
    d = projector.compute(Q0, np.zeros(7))
    desired = DesiredTaskState(d.position, d.rotation, *[np.zeros(3)] * 4)
    pressing = _law(d, desired, press_weight=1.0)
    free = _law(d, desired)
    np.testing.assert_allclose(pressing[:3] - free[:3], 5.0 * NORMAL, atol=1e-9)
    # Against a surface wrench of F_d the tool is in equilibrium along the normal.
    xddot, _ = _task_acceleration(d, pressing, np.concatenate([-5.0 * NORMAL, np.zeros(3)]))
    assert abs(xddot @ np.concatenate([NORMAL, np.zeros(3)])) < 1e-9


def test_press_weight_blends_from_the_contact_time():
    controller = ReferenceImpedanceController(ReferenceImpedance(blend_time=0.1), Q0, NORMAL, 5.0, 3.0)
    assert controller.press_weight(2.99) == 0.0
    assert 0.0 < controller.press_weight(3.05) < 1.0
    assert controller.press_weight(3.1) == 1.0
    tracking = ReferenceImpedanceController(ReferenceImpedance(force_mode="track"), Q0, NORMAL, 5.0, 3.0)
    assert tracking.press_weight(4.0) == 0.0


def test_paper_scenario_reaches_the_surface_on_time_and_holds_the_force(reference_paper_run):
    """Acceptance: contact at t_c +- 0.1 s, force within 10 % of F_d over the last second."""
    m = reference_paper_run.metrics
    assert m["first_contact_time_s"] == pytest.approx(3.0, abs=0.1)
    assert m["force_max_abs_error_last_second_n"] < 0.1 * m["desired_force_n"]
    assert abs(m["force_error_final_n"]) < 0.05


def test_paper_scenario_steady_force_matches_stiffness_times_depth(reference_paper_run):
    """The plant's contact force equals K_e * penetration of the tool point (within 1 %)."""
    ts = reference_paper_run.timeseries
    handles = reference_paper_run.handles
    depth = (ts["task_pose"][:, :3] - handles.surface_point) @ handles.surface_normal
    force = -ts["contact_wrench"][:, :3] @ handles.surface_normal
    last = ts["task_pose/t"] > 5.5
    np.testing.assert_allclose(force[last], 300.0 * depth[last], rtol=0.01)
