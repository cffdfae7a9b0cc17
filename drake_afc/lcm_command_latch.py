"""The simulated robot's command input: the newest ``lcmt_iiwa_command`` on the bus, read at each FRI step.

A robot's driver reads the newest command at each step of its servo cycle (FRI: 1 ms) and applies it over that
step. :class:`LcmCommandLatch` does that in the simulated robot's diagram: at every ``period`` (offset 0, with the
driver's step) and at initialisation it handles the bus's pending messages and holds the newest command until the
next step.

Why not Drake's ``LcmSubscriberSystem`` (with an ``LcmInterfaceSystem``): it schedules an update at the current
time for each message it finds, which the Simulator takes as one more step of zero length, and the robot's RK3
integrator evaluated the plant in it as in a whole step: with one command per FRI step the simulated robot took two
steps per millisecond, half of them empty (``tests/test_lcm_loop.py`` counts them). The command is the same: the
subscriber's message, found at the step boundary, also acted from that step on.
"""

from __future__ import annotations

from drake import lcmt_iiwa_command
from pydrake.systems.framework import LeafSystem

from drake_afc.lcm_vectors import IIWA_COMMAND_SIZE, iiwa_command_vector, vector_value

__all__ = ["LcmCommandLatch"]


class LcmCommandLatch(LeafSystem):
    """The newest ``lcmt_iiwa_command`` on ``channel`` of ``lcm`` (a DrakeLcm), taken at every ``period`` s.

    .. pydrake_system::

        name: LcmCommandLatch
        output_ports:
        - lcmt_iiwa_command

    ``lcmt_iiwa_command`` (abstract: a BasicVector [utime (us), num_torques, torques (7, N m)],
    drake_afc.lcm_vectors.iiwa_command_vector; zero before the first message, i.e. no torque command): the newest
    message handled at the last step. The system handles every subscription of ``lcm`` at its steps (the simulated
    robot's process subscribes to nothing else; in one process with the controller, whichever side handles the bus
    delivers the other's messages too).
    """

    def __init__(self, lcm, channel: str, period: float):
        super().__init__()
        if not period > 0.0:
            raise ValueError(f"LcmCommandLatch: period must be > 0 s, got {period!r}")
        self._lcm = lcm
        self._newest = None  # the newest message's bytes as received (decoded at the next step)
        self._subscription = lcm.Subscribe(channel, self._receive)
        self._command = self.DeclareDiscreteState(IIWA_COMMAND_SIZE)
        self.DeclareInitializationDiscreteUpdateEvent(self._latch)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._latch)
        self.DeclareAbstractOutputPort(
            "lcmt_iiwa_command", lambda: vector_value(IIWA_COMMAND_SIZE),
            lambda context, output: output.get_mutable_value().SetFromVector(
                context.get_discrete_state(self._command).get_value()),
            prerequisites_of_calc={self.discrete_state_ticket(self._command)})

    def _receive(self, data: bytes) -> None:
        self._newest = data

    def _latch(self, context, discrete_state):
        self._lcm.HandleSubscriptions(0)
        if self._newest is not None:  # the newest one stays latched when none came since
            discrete_state.get_mutable_vector(self._command).SetFromVector(
                iiwa_command_vector(lcmt_iiwa_command.decode(self._newest)))
