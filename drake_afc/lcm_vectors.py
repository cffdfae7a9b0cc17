"""LCM messages held as BasicVectors in the diagram: the subscriber's state, a delay's samples and the values
passed between systems are then C++ values (copied without Python), where a Python message object is
deep-copied at every copy (~8 µs each, several per tick). The serializers decode and encode with the
lcm-generated Python classes.

* :func:`force_torque_serializer`: lcmt_force_torque <-> [timestamp (ms), fx, fy, fz, tx, ty, tz] (7).
* :func:`iiwa_command_vector`: lcmt_iiwa_command -> [utime (us), num_torques, joint_torque (7)] (9), what the
  simulated robot's command latch holds (drake_afc.lcm_command_latch).
"""

from __future__ import annotations

import numpy as np
from drake import lcmt_force_torque
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector
from pydrake.systems.lcm import SerializerInterface

FORCE_TORQUE_SIZE = 7
IIWA_COMMAND_SIZE = 9
NUM_JOINTS = 7


def force_torque_vector(message) -> np.ndarray:
    return np.array([message.timestamp, message.fx, message.fy, message.fz, message.tx, message.ty, message.tz],
                    dtype=float)


def force_torque_from_vector(vector):
    message = lcmt_force_torque()
    message.timestamp = int(round(vector[0]))
    message.fx, message.fy, message.fz, message.tx, message.ty, message.tz = (float(x) for x in vector[1:7])
    return message


def iiwa_command_vector(message) -> np.ndarray:
    """[utime, num_torques, the first 7 torques (0 without them)]."""
    torques = np.zeros(NUM_JOINTS)
    if message.num_torques >= NUM_JOINTS:
        torques[:] = message.joint_torque[:NUM_JOINTS]
    return np.concatenate([[float(message.utime), float(message.num_torques)], torques])


class VectorSerializer(SerializerInterface):
    """An LCM message type <-> a BasicVector of ``size``, by ``to_vector(message)`` and ``from_vector(vector)``
    on the lcm-generated class ``lcm_type``. Before the first message the vector is zero."""

    def __init__(self, lcm_type, size: int, to_vector, from_vector):
        SerializerInterface.__init__(self)
        self._type, self._size = lcm_type, size
        self._to_vector, self._from_vector = to_vector, from_vector

    def CreateDefaultValue(self):
        return AbstractValue.Make(BasicVector(np.zeros(self._size)))

    def Deserialize(self, buffer, abstract_value):
        abstract_value.get_mutable_value().SetFromVector(self._to_vector(self._type.decode(buffer)))

    def Serialize(self, abstract_value):
        return self._from_vector(abstract_value.get_value().get_value()).encode()


def force_torque_serializer() -> VectorSerializer:
    return VectorSerializer(lcmt_force_torque, FORCE_TORQUE_SIZE, force_torque_vector, force_torque_from_vector)


def vector_value(size: int) -> AbstractValue:
    """The abstract value (a zero BasicVector of ``size``) that ports and delays of these messages hold."""
    return AbstractValue.Make(BasicVector(np.zeros(size)))
