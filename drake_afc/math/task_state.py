"""Fixed vector layouts of the signals that cross system boundaries.

All quantities are expressed in the world frame W and refer to the tool point E
(the centre of the probe's tip sphere). Task ordering is [translational; rotational].

``task_pose`` (7)              : [p (m); quaternion of R_WE as (w, x, y, z)]
``desired_task_state`` (19)    : [p_d (3, m); quat_d (4); pdot_d (3, m/s); w_d (3, rad/s);
                                  pddot_d (3, m/s^2); wdot_d (3, rad/s^2)]
``contact_wrench`` (6)         : the wrench the environment applies to the robot at E,
                                  [force (3, N); moment about E (3, N m)]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TASK_POSE_SIZE = 7
DESIRED_TASK_STATE_SIZE = 19
CONTACT_WRENCH_SIZE = 6
# Offsets of the desired_task_state's parts (each 3 long but the quaternion, 4).
DESIRED_POSITION, DESIRED_QUATERNION, DESIRED_LINEAR_VELOCITY = 0, 3, 7
DESIRED_ANGULAR_VELOCITY, DESIRED_LINEAR_ACCELERATION, DESIRED_ANGULAR_ACCELERATION = 10, 13, 16


def _sqrt(value: float) -> float:
    """numpy's sqrt of a Python float: NaN below 0 (math.sqrt raises)."""
    return math.sqrt(value) if value >= 0.0 else math.nan


def quaternion_wxyz_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    # on Python floats: the same IEEE operations as on numpy scalars, at a fraction of their call cost
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    trace = r00 + r11 + r22
    diag = (trace, r00, r11, r22)
    k = 0  # np.argmax(diag): the first largest, or the first NaN
    for i in (1, 2, 3):
        if diag[i] > diag[k] or (diag[i] != diag[i] and diag[k] == diag[k]):
            k = i
    if k == 0:
        w = 0.5 * _sqrt(1.0 + trace)
        f = 0.25 / w
        q = (w, (r21 - r12) * f, (r02 - r20) * f, (r10 - r01) * f)
    elif k == 1:
        x = 0.5 * _sqrt(1.0 + 2.0 * r00 - trace)
        f = 0.25 / x
        q = ((r21 - r12) * f, x, (r01 + r10) * f, (r02 + r20) * f)
    elif k == 2:
        y = 0.5 * _sqrt(1.0 + 2.0 * r11 - trace)
        f = 0.25 / y
        q = ((r02 - r20) * f, (r01 + r10) * f, y, (r12 + r21) * f)
    else:
        z = 0.5 * _sqrt(1.0 + 2.0 * r22 - trace)
        f = 0.25 / z
        q = ((r10 - r01) * f, (r02 + r20) * f, (r12 + r21) * f, z)
    return np.array(q) if q[0] >= 0.0 else -np.array(q)


def rotation_from_quaternion_wxyz(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix of a (not necessarily unit) quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def pack_task_pose(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    return np.concatenate([p, quaternion_wxyz_from_rotation(R)])


def unpack_task_pose(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Returns (p, R) of a ``task_pose`` vector."""
    x = np.asarray(x)
    return x[:3], rotation_from_quaternion_wxyz(x[3:7])


@dataclass(frozen=True)
class DesiredTaskState:
    """The desired motion of E, world frame: pose, twist and its time derivative."""

    position: np.ndarray  # (3,) m
    rotation: np.ndarray  # (3, 3) R_WEd
    linear_velocity: np.ndarray  # (3,) m/s
    angular_velocity: np.ndarray  # (3,) rad/s
    linear_acceleration: np.ndarray  # (3,) m/s^2
    angular_acceleration: np.ndarray  # (3,) rad/s^2

    def pack(self) -> np.ndarray:
        return np.concatenate([
            self.position, quaternion_wxyz_from_rotation(self.rotation),
            self.linear_velocity, self.angular_velocity,
            self.linear_acceleration, self.angular_acceleration])

    @staticmethod
    def unpack(x: np.ndarray) -> "DesiredTaskState":
        x = np.asarray(x, dtype=float)
        if x.shape != (DESIRED_TASK_STATE_SIZE,):
            raise ValueError(f"desired_task_state must have {DESIRED_TASK_STATE_SIZE} entries, got {x.shape}")
        return DesiredTaskState(
            position=x[0:3], rotation=rotation_from_quaternion_wxyz(x[3:7]),
            linear_velocity=x[7:10], angular_velocity=x[10:13],
            linear_acceleration=x[13:16], angular_acceleration=x[16:19])

    @property
    def twist(self) -> np.ndarray:
        """[pdot; w] (6)."""
        return np.concatenate([self.linear_velocity, self.angular_velocity])

    @property
    def acceleration(self) -> np.ndarray:
        """[pddot; wdot] (6)."""
        return np.concatenate([self.linear_acceleration, self.angular_acceleration])


def normal_force(contact_wrench: np.ndarray, normal: np.ndarray) -> float:
    """Contact-force magnitude f >= 0 pushing back against a robot that presses along ``normal``.

    ``normal`` points into the environment; the environment pushes the robot along -normal.
    """
    return float(-np.dot(normal, np.asarray(contact_wrench)[:3]))
