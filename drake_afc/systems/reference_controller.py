"""The baseline: operational-space impedance control with the exact nominal model (Khatib 1987)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_afc.math.decomposition import Decomposition
from drake_afc.math.faults import finite_wrench
from drake_afc.math.pose_error import orientation_error
from drake_afc.math.task_state import (
    CONTACT_WRENCH_SIZE,
    DESIRED_TASK_STATE_SIZE,
    DesiredTaskState,
)
from drake_afc.math.trajectory import rest_to_rest_profile


def operational_space_task_force(d: Decomposition, desired: DesiredTaskState, *, kp_position: float,
                                 kp_orientation: float, kd_position: float, kd_orientation: float,
                                 q_ref: np.ndarray, null_stiffness: float, null_damping: float,
                                 normal: np.ndarray, press_weight: float, press_force: float,
                                 normal_damping: float, contact_wrench: np.ndarray | None) -> np.ndarray:
    """[F_x; F_n] of Khatib's operational-space controller with a null-space posture task.

    Task: F_x = Lambda_x (a* - Jdot qdot) + Jbar^T (C qdot + g), with the commanded acceleration
    a* = xddot_d - K_d (xdot - xdot_d) - K_p e  (e = [p - p_d; 2 e_o], e_o the quaternion error).
    Hybrid pressing (``press_weight`` w in [0, 1]): along the normal n the motion command is replaced by
    w * (-normal_damping * n.pdot) and a force w * press_force * n is added (the robot pushes along n).
    ``contact_wrench`` (the measured wrench on the robot), when given, is cancelled: F_x -= F_ext; a
    non-finite one (sensor dropout) is no measurement and is not cancelled (never a NaN torque).
    Null space: F_n = Z (M a0 + C qdot + g), a0 = -null_stiffness (q - q_ref) - null_damping qdot, i.e. the
    null-space part of a joint posture controller with full gravity and Coriolis compensation.
    """
    e_p = d.position - desired.position
    e_o, _, R_e = orientation_error(d.rotation, desired.rotation)
    v, w = d.task_velocity[:3], d.task_velocity[3:]
    a_lin = desired.linear_acceleration - kd_position * (v - desired.linear_velocity) - kp_position * e_p
    w_d = R_e @ desired.angular_velocity
    a_rot = desired.angular_acceleration - kd_orientation * (w - w_d) - kp_orientation * 2.0 * e_o
    force_ff = np.zeros(6)
    if press_weight > 0.0:
        along_n = np.outer(normal, normal)
        a_lin = a_lin - press_weight * (along_n @ a_lin) - press_weight * normal_damping * (along_n @ v)
        force_ff[:3] = press_weight * press_force * normal
    a = np.concatenate([a_lin, a_rot])
    nonlinear = d.bias + d.gravity
    F_x = d.Lambda_x @ (a - d.Jdot_qdot) + d.J_bar.T @ nonlinear + force_ff
    wrench = None if contact_wrench is None else finite_wrench(contact_wrench)
    if wrench is not None:
        F_x = F_x - wrench
    a0 = -null_stiffness * (d.q - q_ref) - null_damping * d.qdot
    F_n = d.Z @ (d.M @ a0 + nonlinear)
    return np.concatenate([F_x, [F_n]])


class ReferenceImpedanceLaw:
    """The operational-space impedance law as a plain object (no Drake context): what
    :class:`ReferenceImpedanceController` evaluates and the sampled loop (drake_afc.systems.sampled_loop) runs at
    each tick. Arguments as the controller's."""

    def __init__(self, config, q_ref: np.ndarray, normal: np.ndarray, desired_force: float, contact_time: float):
        self.config = config
        self._q_ref = np.asarray(q_ref, dtype=float)
        self._normal = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
        self._desired_force = float(desired_force)
        self._contact_time = float(contact_time)
        kp_p, kp_o = config.position_stiffness, config.orientation_stiffness
        self._gains = dict(
            kp_position=kp_p, kp_orientation=kp_o,
            kd_position=2.0 * config.damping_ratio * np.sqrt(kp_p),
            kd_orientation=2.0 * config.damping_ratio * np.sqrt(kp_o),
            null_stiffness=config.null_stiffness, null_damping=config.null_damping,
            normal_damping=config.contact_normal_damping)

    @property
    def reads_wrench(self) -> bool:
        """Whether the law cancels the measured wrench (``force_mode="track"``)."""
        return self.config.force_mode == "track"

    def press_weight(self, t: float) -> float:
        """0 before the contact time, 1 after contact_time + blend_time, C2-smooth in between."""
        if self.config.force_mode != "feedforward":
            return 0.0
        if self.config.blend_time <= 0.0:
            return 1.0 if t >= self._contact_time else 0.0
        return rest_to_rest_profile(t - self._contact_time, self.config.blend_time)[0]

    def task_force(self, d: Decomposition, desired, wrench, t: float) -> np.ndarray:
        """[F_x; F_n] at the Decomposition ``d``, the desired 19-vector and the measured wrench (6; read only with
        ``force_mode="track"``) at time t (s)."""
        return operational_space_task_force(
            d, DesiredTaskState.unpack(desired), q_ref=self._q_ref, normal=self._normal,
            press_weight=self.press_weight(t), press_force=self._desired_force,
            contact_wrench=wrench if self.reads_wrench else None, **self._gains)


class ReferenceImpedanceController(LeafSystem):
    """Operational-space impedance control with the exact nominal model, pressing by force feed-forward.

    .. pydrake_system::

        name: ReferenceImpedanceController
        input_ports:
        - kinematics
        - desired_task_state
        - contact_wrench
        output_ports:
        - task_force

    * ``kinematics`` (abstract): the projector's Decomposition (nominal model at the measured state).
    * ``desired_task_state`` (19): pose, twist and acceleration of E in the world frame W (m, quaternion wxyz,
      m/s, rad/s, m/s^2, rad/s^2; layout in drake_afc.math.task_state).
    * ``contact_wrench`` (6): the environment's wrench on the robot at E, W, [force (N); moment (N m)].
    * ``task_force`` (7): [F_x; F_n], F_x = [force (N); moment (N m)] at E in W and the null-space force F_n,
      for the projector's ``task_force`` input.

    ``force_mode="feedforward"``: from ``contact_time`` on, blended over ``blend_time``, the normal
    direction n becomes force controlled (F_d along n plus damping, no stiffness), the others stay
    motion controlled. ``force_mode="track"``: the full desired state is tracked and the measured contact
    wrench is cancelled (use with the force loop, which shapes the normal reference).
    """

    def __init__(self, config, q_ref: np.ndarray, normal: np.ndarray, desired_force: float,
                 contact_time: float):
        super().__init__()
        self._core = ReferenceImpedanceLaw(config, q_ref, normal, desired_force, contact_time)
        self._config = config
        self._kinematics = self.DeclareAbstractInputPort("kinematics", AbstractValue.Make(None))
        self._desired = self.DeclareVectorInputPort("desired_task_state", DESIRED_TASK_STATE_SIZE)
        self._wrench = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self.DeclareVectorOutputPort("task_force", BasicVector(7), self._calc_task_force)

    @property
    def core(self) -> ReferenceImpedanceLaw:
        return self._core

    def press_weight(self, t: float) -> float:
        """0 before the contact time, 1 after contact_time + blend_time, C2-smooth in between."""
        return self._core.press_weight(t)

    def _calc_task_force(self, context, output):
        wrench = self._wrench.Eval(context) if self._core.reads_wrench else None
        output.SetFromVector(self._core.task_force(self._kinematics.Eval(context), self._desired.Eval(context),
                                                   wrench, context.get_time()))
