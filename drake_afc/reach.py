"""Whether the tool reaches a sequence of poses inside the joint limits (Drake's InverseKinematics)."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve

from drake_afc.plant_builder import TOOL_FRAME

REACH_TOLERANCE = 1e-4  # m and rad: the pose an IK solution reaches


def reachable(plant, q_start: np.ndarray, poses: list[RigidTransform], frame_name: str = TOOL_FRAME) -> bool:
    """Whether the frame ``frame_name`` of ``plant`` reaches every pose of ``poses`` (world frame, in order, each IK
    seeded with the last solution, the first with ``q_start`` (rad)) within REACH_TOLERANCE, inside the joint limits.
    Each IK also stays near its seed (a quadratic cost), so that the sequence follows one branch of the arm."""
    frame = plant.GetFrameByName(frame_name)
    q = np.asarray(q_start, dtype=float)
    for pose in poses:
        ik = InverseKinematics(plant)
        ik.AddPositionConstraint(frame, np.zeros(3), plant.world_frame(), pose.translation() - REACH_TOLERANCE,
                                 pose.translation() + REACH_TOLERANCE)
        ik.AddOrientationConstraint(frame, RotationMatrix(), plant.world_frame(), pose.rotation(), REACH_TOLERANCE)
        ik.prog().AddQuadraticErrorCost(np.eye(len(q)), q, ik.q())
        result = Solve(ik.prog(), q)
        if not result.is_success():
            return False
        q = result.GetSolution(ik.q())
    return True
