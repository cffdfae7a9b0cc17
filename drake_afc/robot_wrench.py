"""The contact wrench of an LCM robot at the tool point E, world frame, [force (N); moment about E (N m)]: the
conversions (pure functions) and the two LeafSystems of the hardware station that apply them.

* :class:`ExternalTorqueWrench`: the estimate F = pinv(J^T) tau_ext from the robot's external joint torques, J the
  6x7 Jacobian of E (translational rows on top).
* :class:`ForceTorqueMessageWrench`: an F/T sensor's ``lcmt_force_torque`` message, in the world frame or along
  the tool frame E's axes (moments about E either way).

The robot side's encoder (wrench -> lcmt_force_torque) is :class:`ForceTorqueMessageEncoder`; the messages travel
in the diagram as vectors (drake_afc.lcm_vectors).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_afc.lcm_vectors import FORCE_TORQUE_SIZE, vector_value
from drake_afc.math.task_state import CONTACT_WRENCH_SIZE


def force_first_jacobian(J_spatial: np.ndarray) -> np.ndarray:
    """Drake's spatial-velocity Jacobian (6 x n, rows [omega; v]) reordered as [v; omega], so that its transpose
    maps a wrench [force; moment] to joint torques."""
    return np.vstack([J_spatial[3:], J_spatial[:3]])


def wrench_from_external_torques(J: np.ndarray, tau_external: np.ndarray, damping: float = 0.0) -> np.ndarray:
    """The wrench F (6: [force (N); moment (N m)]) with J^T F closest to ``tau_external`` (n, N m):
    F = (J J^T + damping^2 I)^-1 J tau, the pseudoinverse of J^T for ``damping`` = 0 and J (6 x n, [v; omega] rows,
    :func:`force_first_jacobian`) of full row rank. A torque the joints feel from elsewhere than E (a link
    touching, friction the robot's model misses) is attributed to E."""
    J = np.asarray(J, dtype=float)
    A = J @ J.T
    if damping > 0.0:
        A = A + damping ** 2 * np.eye(A.shape[0])
    return np.linalg.solve(A, J @ np.asarray(tau_external, dtype=float))


def estimated_force_noise_std(J: np.ndarray, torque_std: float, direction, damping: float = 0.0) -> float:
    """The standard deviation (N) of the estimated force along ``direction`` (unit, world) when each external
    joint torque carries independent noise of ``torque_std`` (N m): torque_std ||A^T n|| with A the force rows of
    :func:`wrench_from_external_torques`'s map. A contact threshold on the estimate must lie well above it."""
    J = np.asarray(J, dtype=float)
    A = J @ J.T + (damping ** 2 * np.eye(6) if damping > 0.0 else 0.0)
    rows = np.linalg.solve(A, J)[:3]
    return float(torque_std * np.linalg.norm(rows.T @ np.asarray(direction, dtype=float)))


def tool_to_world_wrench(R_WE: np.ndarray, wrench_E: np.ndarray) -> np.ndarray:
    """A wrench whose force and moment (about E) are expressed along E's axes, re-expressed in the world frame."""
    wrench_E = np.asarray(wrench_E, dtype=float)
    return np.concatenate([R_WE @ wrench_E[:3], R_WE @ wrench_E[3:]])


class KinematicsAtE:
    """A reused context of the nominal plant answering pose and Jacobian of E at a configuration q."""

    def __init__(self, nominal_plant, frame_name: str):
        self._plant = nominal_plant
        self._context = nominal_plant.CreateDefaultContext()
        self._frame = nominal_plant.GetFrameByName(frame_name)
        self._world = nominal_plant.world_frame()
        self._nq = nominal_plant.num_positions()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        self._plant.SetPositions(self._context, q)
        return force_first_jacobian(self._plant.CalcJacobianSpatialVelocity(
            self._context, JacobianWrtVariable.kV, self._frame, np.zeros(3), self._world, self._world))

    def rotation(self, q: np.ndarray) -> np.ndarray:
        self._plant.SetPositions(self._context, q)
        return self._frame.CalcPoseInWorld(self._context).rotation().matrix()


class ExternalTorqueWrench(LeafSystem):
    """The contact wrench at E estimated from the external joint torques.

    .. pydrake_system::

        name: ExternalTorqueWrench
        input_ports:
        - state
        - torque_external
        output_ports:
        - contact_wrench

    ``state`` (14): [q (rad); qdot (rad/s)]; ``torque_external`` (7, N m): the torque the environment applies at
    the joints (Drake's sign: J^T F for a wrench F on the robot); ``contact_wrench`` (6): F at E, world frame,
    [N; N m] (:func:`wrench_from_external_torques` with ``damping``). Computed when its inputs change (one status
    message), from ``nominal_plant``'s frame ``frame_name``.
    """

    def __init__(self, nominal_plant, frame_name: str, damping: float = 0.0):
        super().__init__()
        self._kinematics = KinematicsAtE(nominal_plant, frame_name)
        self._damping = float(damping)
        nq = nominal_plant.num_positions()
        self._nq = nq
        self._state = self.DeclareVectorInputPort("state", 2 * nq)
        self._torque = self.DeclareVectorInputPort("torque_external", nq)
        self.DeclareVectorOutputPort("contact_wrench", BasicVector(CONTACT_WRENCH_SIZE), self._calc,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        q = self._state.Eval(context)[:self._nq]
        output.SetFromVector(wrench_from_external_torques(self._kinematics.jacobian(q), self._torque.Eval(context),
                                                          self._damping))


class ForceTorqueMessageWrench(LeafSystem):
    """The contact wrench at E from an F/T sensor's lcmt_force_torque messages.

    .. pydrake_system::

        name: ForceTorqueMessageWrench
        input_ports:
        - lcmt_force_torque
        - state
        output_ports:
        - contact_wrench

    ``lcmt_force_torque`` (abstract: the message as a BasicVector [timestamp (ms), wrench (6)],
    drake_afc.lcm_vectors.force_torque_serializer): the latest message, [force (N); moment about E (N m)] in the world
    frame (``frame`` = "world") or along the tool frame E's axes (``frame`` = "tool", rotated into the world with
    the pose of E at ``state``'s q, nominal kinematics); ``contact_wrench`` (6): world frame. Zero before the
    first message.
    """

    def __init__(self, nominal_plant, frame_name: str, frame: str = "world"):
        super().__init__()
        if frame not in ("world", "tool"):
            raise ValueError(f"frame must be 'world' or 'tool', got {frame!r}")
        self._tool = frame == "tool"
        self._kinematics = KinematicsAtE(nominal_plant, frame_name)
        self._nq = nominal_plant.num_positions()
        self._message = self.DeclareAbstractInputPort("lcmt_force_torque", vector_value(FORCE_TORQUE_SIZE))
        self._state = self.DeclareVectorInputPort("state", 2 * self._nq)
        self.DeclareVectorOutputPort("contact_wrench", BasicVector(CONTACT_WRENCH_SIZE), self._calc,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        wrench = self._message.Eval(context).get_value()[1:]
        if self._tool:
            wrench = tool_to_world_wrench(self._kinematics.rotation(self._state.Eval(context)[:self._nq]), wrench)
        output.SetFromVector(wrench)


class ForceTorqueMessageEncoder(LeafSystem):
    """The robot side of an F/T sensor on LCM: ``contact_wrench`` (6, world frame at E, [N; N m]) in, the
    ``lcmt_force_torque`` message out as a BasicVector [timestamp (ms): the context time; wrench] for a publisher
    with drake_afc.lcm_vectors.force_torque_serializer."""

    def __init__(self):
        super().__init__()
        self._wrench = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self.DeclareAbstractOutputPort("lcmt_force_torque", lambda: vector_value(FORCE_TORQUE_SIZE), self._calc)

    def _calc(self, context, output):
        vector = output.get_mutable_value()
        vector.SetAtIndex(0, round(context.get_time() * 1e3))
        vector.get_mutable_value()[1:] = self._wrench.Eval(context)
