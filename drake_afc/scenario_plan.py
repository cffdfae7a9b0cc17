"""A scenario's nominal plan and scene, from the nominal kinematics: the plan from the tool pose at q(0), where the
surface's top face lies, whether the plan's ends are within reach, and the replay's view of the task. What the
diagram (drake_afc.diagram), the simulated robot, the replay and the study tools share."""

from __future__ import annotations

import logging

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from drake_afc.math.trajectory import NominalPlan, make_nominal_plan
from drake_afc.plant_builder import ARM_LINKS, TIP_RADIUS, TOOL_FRAME
from drake_afc.reach import reachable
from drake_afc.scenario import Scenario
from drake_afc.task_view import TaskView, TaskViewConfig, task_view

__all__ = ["nominal_plan_for", "plan_from_initial_pose", "scenario_task_view", "surface_top_face",
           "warn_of_a_plan_out_of_reach"]

_log = logging.getLogger(__name__)


def scenario_task_view(scenario: Scenario, nominal_plant, plan: NominalPlan, q0) -> TaskView:
    """The replay's camera and plate for ``scenario``: the contact point (the middle of the pressed path, the plan's
    end or the middle of its slide, projected on the surface), the tool's axis and the arm's link origins at ``q0``
    (rad, the nominal kinematics), and room for the force arrow at 1.5 times the desired force."""
    context = nominal_plant.CreateDefaultContext()
    nominal_plant.SetPositions(context, np.asarray(q0, dtype=float))
    arm_points = [nominal_plant.GetBodyByName(name).EvalPoseInWorld(context).translation() for name in ARM_LINKS]
    tool_axis = nominal_plant.GetFrameByName(TOOL_FRAME).CalcPoseInWorld(context).rotation().col(2)
    outward = -scenario.surface.unit_normal()
    end = np.asarray(plan.end_position, dtype=float)
    if plan.slide is not None:
        end = end + 0.5 * plan.slide
    contact_point = end - np.dot(end - surface_top_face(scenario, plan), outward) * outward  # on the plane
    return task_view(contact_point, outward, tool_axis, arm_points,
                     arrow_length=1.5 * TaskViewConfig().arrow_length_at_desired_force)


def plan_from_initial_pose(nominal_plant, q0, surface_normal, descent: float, contact_time: float,
                           profile: str = "quintic", position_offset=(0.0, 0.0, 0.0),
                           rotation_offset=(0.0, 0.0, 0.0), frame_name: str = TOOL_FRAME,
                           slide=(0.0, 0.0, 0.0), slide_delay: float = 0.0,
                           slide_duration: float = 0.0) -> NominalPlan:
    """The plan from the pose of ``frame_name`` at ``q0`` (rad; the nominal kinematics), shifted by the initial
    error (``position_offset`` m, ``rotation_offset`` rad as a rotation vector: x(0) - x_d(0)), moving
    ``descent`` m along ``surface_normal`` to reach the surface at ``contact_time`` s, then sliding by ``slide``
    (m, in the surface plane) from ``slide_delay`` s after the contact over ``slide_duration`` s. ``nominal_plant``
    may also be a TaskNullSpaceProjector (its nominal plant is used)."""
    nominal_plant = getattr(nominal_plant, "nominal_plant", nominal_plant)
    context = nominal_plant.CreateDefaultContext()
    nominal_plant.SetPositions(context, np.asarray(q0, dtype=float))
    X_WE = nominal_plant.CalcRelativeTransform(context, nominal_plant.world_frame(),
                                               nominal_plant.GetFrameByName(frame_name))
    return make_nominal_plan(X_WE.translation(), X_WE.rotation().matrix(), surface_normal, descent, contact_time,
                             profile, position_offset, rotation_offset, slide, slide_delay, slide_duration)


def nominal_plan_for(scenario: Scenario, nominal_plant, q0: np.ndarray) -> NominalPlan:
    """The scenario's plan, starting from the tool pose at q(0) (nominal kinematics) with the initial error."""
    t = scenario.trajectory
    return plan_from_initial_pose(nominal_plant, q0, scenario.surface.unit_normal(), t.descent, t.contact_time,
                                  t.profile, t.initial_position_offset, t.initial_rotation_offset,
                                  slide=t.slide, slide_delay=t.slide_delay, slide_duration=t.slide_duration)


def warn_of_a_plan_out_of_reach(nominal_plant, plan: NominalPlan, q0) -> list[str]:
    """Logs a warning for each end of ``plan``'s motions (the descent's, and the slide's with one) that no joint
    configuration within the limits reaches from ``q0`` (Drake's InverseKinematics, drake_afc.reach.reachable):
    the tool will stop short of it, where the arm stretches into the singularity guard's region. Returns their
    names."""
    rotation = RotationMatrix(plan.rotation)
    ends = [("descent", plan.end_position)]
    if plan.slide is not None:
        ends.append(("slide", plan.end_position + plan.slide))
    out = []
    for name, position in ends:
        if not reachable(nominal_plant, q0, [RigidTransform(rotation, position)]):
            out.append(name)
            _log.warning("the plan's %s ends at %s m, out of the arm's reach from q(0) (no configuration within the "
                         "joint limits puts the tool there with the plan's orientation): the tool will stop short of "
                         "it", name, np.round(position, 4).tolist())
    return out


def surface_top_face(scenario: Scenario, plan: NominalPlan) -> np.ndarray:
    """A point (m, world) of the surface's top face: ``surface.position``, or else where the plan's end point
    puts the tip sphere just touching it (the tool point E is a tip radius above the face)."""
    if scenario.surface.position is not None:
        return np.asarray(scenario.surface.position, dtype=float)
    return plan.end_position + TIP_RADIUS * scenario.surface.unit_normal()
