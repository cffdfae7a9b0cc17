"""A bound, at any configuration, of the joint acceleration a serial arm's gravity and velocity products cause.

The joint speed barrier (drake_afc.systems.singularity_guard.speed_barrier_torque) needs the free acceleration
f = M^-1 (C(q, qdot) qdot + g(q)) (rad/s^2) of the nominal model only where a joint could pass its bound within
the barrier's interval; :func:`free_acceleration_limit` bounds |f_i| from M^-1 and qdot alone, so the common tick,
every joint far from its bound, skips the model terms' kinematics query (~15 us of a 1 kHz tick).

Why it holds. For a tree of revolute joints (welds allowed) with bodies j of mass m_j, centre of mass c_j and
central inertia I_j (world frame W), the inverse dynamics at zero joint acceleration are

    C qdot + g = sum_j J_j^T m_j (a_j - g_W) + sum_j Jw_j^T tau_j,   tau_j = I_j alpha_j + omega_j x I_j omega_j,

with J_j, Jw_j the translational Jacobian of c_j and the rotational one of body j, and a_j, alpha_j their bias
accelerations (qddot = 0). With s_j = sum of |qdot_k| over the joints k on body j's path to the world (rad/s):
|omega_j| <= s_j, |alpha_j| <= s_j^2, |a_j| <= 2 R_j s_j^2 (R_j >= |c_j - p_k| for every joint point p_k on the
path), so |tau_j| <= 2 lambda_max(I_j) s_j^2. The inertia M >= sum_j m_j J_j^T J_j, so the translational part u
has u^T M^-1 u <= sum_j m_j |a_j - g_W|^2, and by Cauchy-Schwarz in the M^-1 metric

    |f_i| <= sqrt((M^-1)_ii) sqrt(sum_j m_j (|g_W| + 2 R_j s_j^2)^2) + sum_k |(M^-1)_ik| sum_j 2 lambda_max(I_j) s_j^2

(the inner sum over the bodies j whose path holds joint k). R_j is read at one configuration: distances between
points fixed in one rigid group of bodies do not change with q, and summed along the path (the triangle
inequality) they bound the distance across it at every q (drake_afc.dynamics_bounds.free_acceleration_bound
reads the constants from a MultibodyPlant).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["FreeAccelerationBound", "bound_from_bodies", "free_acceleration_limit"]


class FreeAccelerationBound(NamedTuple):
    """The model constants of :func:`free_acceleration_limit`, one row per moving body j (built by
    :func:`bound_from_bodies`)."""

    paths: np.ndarray  # (bodies x velocities) 1 where joint k lies on body j's path to the world, else 0
    gravity_term: float  # |g_W|^2 sum_j m_j (m^2/s^4 kg)
    cross_term: np.ndarray  # 4 |g_W| m_j R_j (kg m^2/s^2 per (rad/s)^2)
    square_term: np.ndarray  # 4 m_j R_j^2 (kg m^2 per (rad/s)^4)
    rotational: np.ndarray  # (velocities x bodies): 2 lambda_max(I_j) (kg m^2) where joint k is on j's path


def bound_from_bodies(masses: np.ndarray, reach: np.ndarray, rotational_inertia: np.ndarray, paths: np.ndarray,
                      gravity: float) -> FreeAccelerationBound:
    """The bound's constants from each moving body's mass m_j (kg), reach R_j (m: it bounds |c_j - p_k| for every
    joint point p_k on its path, at every q), largest central principal moment lambda_max(I_j) (kg m^2), path
    (bodies x velocities, 0/1) and |g_W| (m/s^2)."""
    masses, reach = np.asarray(masses, dtype=float), np.asarray(reach, dtype=float)
    paths = np.asarray(paths, dtype=float)
    rotational = (paths * (2.0 * np.asarray(rotational_inertia, dtype=float))[:, None]).T.copy()
    return FreeAccelerationBound(paths, gravity * gravity * float(masses.sum()), 4.0 * gravity * masses * reach,
                                 4.0 * masses * reach * reach, rotational)


def free_acceleration_limit(bound: FreeAccelerationBound, M_inv: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """Per joint, an upper bound (rad/s^2) of |M^-1 (C(q, qdot) qdot + g(q))| at the inverse inertia ``M_inv`` of
    the model ``bound`` describes and the joint velocity ``qdot`` (rad/s), whatever q (the module docstring; the
    rotational sum taken through |(M^-1)_ik| <= sqrt((M^-1)_ii (M^-1)_kk), which keeps it to one scalar per call)."""
    s2 = bound.paths @ np.abs(qdot)
    s2 *= s2
    root = np.sqrt(M_inv.diagonal())
    scale = math.sqrt(bound.gravity_term + bound.cross_term @ s2 + bound.square_term @ (s2 * s2))
    return root * (scale + root @ (bound.rotational @ s2))
