"""Pose errors between the tool pose and a desired pose (docs/method.md (References and sliding vector)), world frame."""

from __future__ import annotations

import numpy as np

from drake_afc.math.task_state import quaternion_wxyz_from_rotation


def orientation_error(R: np.ndarray, R_d: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """(e_o, eta_e, R_e): the vector part of the unit quaternion of R_e = R R_d^T with eta_e >= 0.

    |e_o| = sin(theta/2) for a rotation error of theta rad about a world-frame axis."""
    R_e = R @ R_d.T
    quat = quaternion_wxyz_from_rotation(R_e)
    return quat[1:], float(quat[0]), R_e


def orientation_error_angle(R: np.ndarray, R_d: np.ndarray) -> float:
    """The angle (rad) of the rotation R R_d^T, in [0, pi]."""
    cos_angle = 0.5 * (np.trace(R @ R_d.T) - 1.0)
    return float(np.arccos(np.clip(cos_angle, -1.0, 1.0)))
