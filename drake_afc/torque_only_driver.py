"""drake-iiwa-driver's torque-only logic on the simulated robot's side (kuka-driver/kuka_driver.cc, --torque_only):
the FRI torque of each step from the latest lcmt_iiwa_command, or a position hold when there is none or it is
stale; the start guard and the external-torque safety stop. The robot's gravity compensation is added after it
(drake_afc.sim_iiwa_lcm)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_afc.lcm_vectors import IIWA_COMMAND_SIZE, vector_value

NUM_JOINTS = 7
# The discrete state's layout: [has_command, holding, last utime (us), receipt time (s), q_hold (7), hold torque (7)]
_HAS, _HOLD, _UTIME, _RECEIPT, _Q_HOLD, _TAU_HOLD = 0, 1, 2, 3, slice(4, 11), slice(11, 18)


class DriverAbort(RuntimeError):
    """The driver stops, as drake-iiwa-driver does (it throws): an unsafe external torque, an early command. Raised
    (not an EventStatus.Failed naming this subsystem: that crashed pydrake 1.51, drake_afc.simulation._Monitor)."""


def hold_torque(q: np.ndarray, qdot: np.ndarray, q_hold: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """The driver's holding torque (N m): -kp (q - q_hold) - kd qdot."""
    return -kp * (q - q_hold) - kd * qdot


def stable_hold_gains(kp: np.ndarray, kd: np.ndarray, inertia: np.ndarray,
                      period: float) -> tuple[np.ndarray, np.ndarray]:
    """The hold's gains capped so that the PD, computed once per ``period`` s and held, is stable on joints of
    (diagonal) inertia ``inertia`` (kg m^2): kd <= 0.5 I / h, kp <= kd^2 / (4 I) (critically damped). The real
    driver's gains (DRIVER_HOLD_KP/KD) assume the motors' reflected inertia; a simulated wrist without it (a few
    1e-3 kg m^2) diverges under them at 1 ms."""
    kd = np.minimum(kd, 0.5 * inertia / period)
    return np.minimum(kp, kd ** 2 / (4.0 * inertia)), kd


def is_new_command(command: np.ndarray, last_utime: float) -> bool:
    """Whether ``command`` (an lcmt_iiwa_command as drake_afc.lcm_vectors.iiwa_command_vector: [utime,
    num_torques, torques]) is a torque command the driver has not seen (by its utime)."""
    return command[1] >= NUM_JOINTS and command[0] != last_utime


def external_torque_violation(tau_external: np.ndarray, limits: np.ndarray) -> str | None:
    """A message naming the joints whose |external torque| exceeds ``limits`` (N m), or None."""
    over = np.flatnonzero(np.abs(tau_external) > limits)
    if over.size == 0:
        return None
    return ", ".join(f"joint {i + 1}: {tau_external[i]:.3g} N m (limit {limits[i]:g})" for i in over)


class TorqueOnlyDriver(LeafSystem):
    """The torque-only driver's FRI step.

    .. pydrake_system::

        name: TorqueOnlyDriver
        input_ports:
        - lcmt_iiwa_command
        - state
        - torque_external
        output_ports:
        - torque

    ``lcmt_iiwa_command`` (abstract: the latest command as a BasicVector [utime, num_torques, torques (7)],
    drake_afc.lcm_command_latch.LcmCommandLatch); ``state`` (14): [q; qdot] (rad, rad/s);
    ``torque_external`` (7, N m): what the safety check reads. ``torque`` (7, N m): the newest command's torque as
    soon as it arrives; until the first one, and from ``command_expire`` s after the last one on, the holding PD
    torque (:func:`hold_torque` about the position where the hold began, recomputed every ``period``).

    Every ``period`` s (the FRI step) it records a new command's arrival, enters or leaves the hold, and stops the
    simulation (the driver aborts) on a first command within ``start_command_guard`` s of the start or an external
    torque above ``external_torque_limits`` (a DriverAbort, a RuntimeError, out of the Simulator).
    """

    def __init__(self, period: float, command_expire: float = 0.05, start_command_guard: float = 0.25,
                 external_torque_limits=None, kp=None, kd=None):
        super().__init__()
        from drake_afc.sim_iiwa_lcm_config import DRIVER_EXTERNAL_TORQUE_LIMITS, DRIVER_HOLD_KD, DRIVER_HOLD_KP

        self._expire = float(command_expire)
        self._guard = float(start_command_guard)
        self._limits = np.asarray(DRIVER_EXTERNAL_TORQUE_LIMITS if external_torque_limits is None
                                  else external_torque_limits, dtype=float)
        self._kp = np.asarray(DRIVER_HOLD_KP if kp is None else kp, dtype=float)
        self._kd = np.asarray(DRIVER_HOLD_KD if kd is None else kd, dtype=float)
        self._command = self.DeclareAbstractInputPort("lcmt_iiwa_command", vector_value(IIWA_COMMAND_SIZE))
        self._state = self.DeclareVectorInputPort("state", 2 * NUM_JOINTS)
        self._external = self.DeclareVectorInputPort("torque_external", NUM_JOINTS)
        initial = np.zeros(18)
        initial[_HOLD], initial[_UTIME] = 1.0, -1.0
        self._xd = self.DeclareDiscreteState(initial)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._step)
        self.DeclareVectorOutputPort("torque", BasicVector(NUM_JOINTS), self._calc_torque,
                                     prerequisites_of_calc={self.xd_ticket(),
                                                            self.input_port_ticket(self._command.get_index())})

    def _initialize(self, context, discrete_state):
        x = np.array(context.get_discrete_state(self._xd).get_value())
        state = self._state.Eval(context)
        x[_Q_HOLD] = state[:NUM_JOINTS]
        x[_TAU_HOLD] = hold_torque(state[:NUM_JOINTS], state[NUM_JOINTS:], x[_Q_HOLD], self._kp, self._kd)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)

    def _step(self, context, discrete_state):
        t = context.get_time()
        x = np.array(context.get_discrete_state(self._xd).get_value())
        message = self._command.Eval(context).get_value()
        violation = external_torque_violation(self._external.Eval(context), self._limits)
        if violation is not None:
            raise DriverAbort(f"the robot is in an unsafe state at t = {t:.3f} s: external torque above the "
                              f"driver's limits ({violation})")
        if is_new_command(message, x[_UTIME]):
            if x[_HAS] == 0.0 and t < self._guard:
                raise DriverAbort(f"first command received within the driver's start guard ({t:.3f} s < "
                                  f"start_command_guard = {self._guard} s): aborting")
            x[_HAS], x[_HOLD], x[_UTIME], x[_RECEIPT] = 1.0, 0.0, message[0], t
        state = self._state.Eval(context)
        q, qdot = state[:NUM_JOINTS], state[NUM_JOINTS:]
        if x[_HAS] == 1.0 and x[_HOLD] == 0.0 and t - x[_RECEIPT] > self._expire:
            x[_HOLD], x[_Q_HOLD] = 1.0, q  # torque command expired: hold where the arm is
        if x[_HOLD] == 1.0:
            x[_TAU_HOLD] = hold_torque(q, qdot, x[_Q_HOLD], self._kp, self._kd)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)

    def _calc_torque(self, context, output):
        x = context.get_discrete_state(self._xd).get_value()
        message = self._command.Eval(context).get_value()
        if is_new_command(message, x[_UTIME]) or (x[_HAS] == 1.0 and x[_HOLD] == 0.0):
            output.SetFromVector(message[2:])
        else:
            output.SetFromVector(x[_TAU_HOLD])
