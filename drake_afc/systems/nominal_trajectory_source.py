"""NominalTrajectorySource: plays a NominalPlan (drake_afc.math.trajectory) with Drake's C++ trajectory sources."""

from __future__ import annotations

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain, Multiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_afc.math.task_state import (
    DESIRED_ANGULAR_ACCELERATION,
    DESIRED_ANGULAR_VELOCITY,
    DESIRED_LINEAR_ACCELERATION,
    DESIRED_LINEAR_VELOCITY,
    DESIRED_POSITION,
    DESIRED_QUATERNION,
    DESIRED_TASK_STATE_SIZE,
)
from drake_afc.math.trajectory import MOTION_ROWS, NominalPlan, motion_pieces, quaternion_knots

QUATERNION_KNOT_SPACING = 1e-3  # s: the rotation's cubic Hermite knots during the correction (error ~5e-12 rad)


def motion_trajectory(plan: NominalPlan) -> PiecewisePolynomial:
    """[p_d (m); r (rad)] of ``plan`` (drake_afc.math.trajectory.motion_pieces) as a PiecewisePolynomial."""
    breaks, coefficients = motion_pieces(plan)
    pieces = [np.array([[Polynomial(row)] for row in piece]) for piece in coefficients]
    return PiecewisePolynomial(pieces, breaks.tolist())


def quaternion_trajectory(plan: NominalPlan, spacing: float = QUATERNION_KNOT_SPACING) -> PiecewisePolynomial:
    """R_d(t)'s quaternion (w, x, y, z): a cubic Hermite spline through drake_afc.math.trajectory.quaternion_knots
    during the correction, constant after it (and throughout without one)."""
    times, quaternions, rates = quaternion_knots(plan, spacing)
    if times.size == 1:
        return PiecewisePolynomial(quaternions[0].reshape(4, 1))
    return PiecewisePolynomial.CubicHermite(times, quaternions.T, rates.T)


def desired_state_selection() -> np.ndarray:
    """The 19 x 22 matrix from [p; r; pdot; rdot; pddot; rddot; quaternion] (the sources' outputs, stacked) to the
    desired_task_state layout (drake_afc.math.task_state); w = rdot and wdot = rddot (the correction's axis is
    fixed)."""
    rows = MOTION_ROWS
    selection = np.zeros((DESIRED_TASK_STATE_SIZE, 3 * rows + 4))
    blocks = ((DESIRED_POSITION, 0), (DESIRED_LINEAR_VELOCITY, rows), (DESIRED_ANGULAR_VELOCITY, rows + 3),
              (DESIRED_LINEAR_ACCELERATION, 2 * rows), (DESIRED_ANGULAR_ACCELERATION, 2 * rows + 3))
    for target, source in blocks:
        selection[target:target + 3, source:source + 3] = np.eye(3)
    selection[DESIRED_QUATERNION:DESIRED_QUATERNION + 4, 3 * rows:] = np.eye(4)
    return selection


class NominalTrajectorySource(Diagram):
    """Plays a NominalPlan: the desired pose, twist and acceleration of E as a function of time.

    .. pydrake_system::

        name: NominalTrajectorySource
        output_ports:
        - desired_task_state

    ``desired_task_state`` (19): see drake_afc.math.task_state (world frame, SI units); the quaternion is a unit
    quaternion whose sign is continuous in time.

    Drake's C++ systems only (nothing of it runs Python in a simulation): a TrajectorySource of the position and of
    the rotation vector of the initial error still in R_d, both exact polynomial pieces, with their first two
    derivatives; a TrajectorySource of R_d's quaternion (constant after the correction, a cubic Hermite spline
    during it); a Multiplexer and a MatrixGain that lay them out. It equals NominalPlan.evaluate to round-off
    (tests/test_trajectory.py).
    """

    def __init__(self, plan: NominalPlan, quaternion_knot_spacing: float = QUATERNION_KNOT_SPACING):
        super().__init__()
        self._plan = plan
        builder = DiagramBuilder()
        motion = builder.AddNamedSystem("motion", TrajectorySource(motion_trajectory(plan), output_derivative_order=2))
        rotation = builder.AddNamedSystem("rotation", TrajectorySource(
            quaternion_trajectory(plan, quaternion_knot_spacing)))
        stack = builder.AddNamedSystem("stack", Multiplexer([3 * MOTION_ROWS, 4]))
        layout = builder.AddNamedSystem("layout", MatrixGain(desired_state_selection()))
        builder.Connect(motion.get_output_port(), stack.get_input_port(0))
        builder.Connect(rotation.get_output_port(), stack.get_input_port(1))
        builder.Connect(stack.get_output_port(), layout.get_input_port())
        builder.ExportOutput(layout.get_output_port(), "desired_task_state")
        builder.BuildInto(self)

    @property
    def plan(self) -> NominalPlan:
        return self._plan
