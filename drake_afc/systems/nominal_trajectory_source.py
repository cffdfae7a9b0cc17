"""NominalTrajectorySource: the LeafSystem that plays a NominalPlan (drake_afc.math.trajectory)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_afc.math.task_state import (
    DESIRED_TASK_STATE_SIZE,
    quaternion_wxyz_from_rotation,
)
from drake_afc.math.trajectory import NominalPlan


class NominalTrajectorySource(LeafSystem):
    """Plays a NominalPlan: the desired pose, twist and acceleration of E as a function of time.

    .. pydrake_system::

        name: NominalTrajectorySource
        output_ports:
        - desired_task_state

    ``desired_task_state`` (19): see drake_afc.math.task_state (world frame, SI units).
    """

    def __init__(self, plan: NominalPlan):
        super().__init__()
        self._plan = plan
        self._quaternion = quaternion_wxyz_from_rotation(plan.rotation)  # R_d is constant
        self._packed = np.empty(DESIRED_TASK_STATE_SIZE)
        self.DeclareVectorOutputPort(
            "desired_task_state", BasicVector(DESIRED_TASK_STATE_SIZE), self._calc_output,
            prerequisites_of_calc={self.time_ticket()})

    @property
    def plan(self) -> NominalPlan:
        return self._plan

    def _calc_output(self, context, output):
        output.SetFromVector(self._plan.packed(context.get_time(), self._quaternion, self._packed))
