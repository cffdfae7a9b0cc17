"""Kinematics and joint inertia of a serial chain of revolute joints, compiled: what the null-space rates need of
the nominal model at a displaced configuration (the tool frame's Jacobian J and the mass matrix M), without a
round trip through pydrake (drake_afc.systems.serial_chain builds the chain's constants from a MultibodyPlant).

The chain: joint i (0 .. n-1) rotates its child body B_i relative to its parent body B_(i-1) (B_(-1) = the world)
by q_i about ``axes[i]`` (a unit vector in the joint's frames F = M). Poses are 3x4 [R | p]:

* ``frames[i, 0]`` = X_{B(i-1) F_i}: the joint's parent frame F in its parent body's frame;
* ``frames[i, 1]`` = X_{M_i B_i}: the child body's frame in the joint's child frame M;
* ``tool`` = X_{B(n-1) E}: the tool frame E in the last body's frame;
* ``inertias[i]`` (6x6): the spatial inertia of B_i and everything welded to it, about B_i's origin, in B_i,
  rows and columns [w; v] (Drake's SpatialInertia.CopyToFullMatrix6);
* ``reflected[i]`` (kg m^2): the joint's reflected rotor inertia (gear ratio^2 rotor inertia), on M's diagonal.

J (6 x n, Drake's row order [w; v]) is the spatial velocity Jacobian of E's origin measured and expressed in the
world (MultibodyPlant.CalcJacobianSpatialVelocity with kV); M (n x n) is MultibodyPlant.CalcMassMatrix; X_WE is
MultibodyPlant.CalcRelativeTransform(world, E). All equal Drake's to round-off (tests/test_compiled_chain.py), not bit
for bit (another summation order).

:func:`displaced_null_spaces` is what the null-space rates' finite differences need of the model in one call: Z,
Zbar (and Jbar) at q + h d and, for the central scheme, at q - h d.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_afc.math.compiled_linalg import null_space_values

__all__ = ["chain_jacobian_and_mass", "displaced_null_spaces"]


@njit(cache=True, error_model="numpy")
def chain_jacobian_and_mass(q, frames, axes, tool, inertias, reflected, J, M, X_WE):
    """J (6 x n, rows [w; v]) of the tool frame E, M (n x n) and E's pose X_WE (3x4 [R | p], m) of the chain at q
    (module docstring), into the given buffers. One function without helpers: each helper would be compiled once
    per argument layout."""
    n = q.shape[0]
    X_WB = np.zeros((3, 4))  # the current body's pose in W, then E's
    X_WB[0, 0] = X_WB[1, 1] = X_WB[2, 2] = 1.0
    X_WF, X_WM, R = np.empty((3, 4)), np.empty((3, 4)), np.empty((3, 3))
    axes_W, origins_W = np.empty((n, 3)), np.empty((n, 3))
    columns, momentum = np.empty((6, n)), np.empty((6, n))
    for r in range(n):
        for c in range(n):
            M[r, c] = 0.0
        M[r, r] = reflected[r]
    for i in range(n + 1):
        # the next body's pose: X_WB X_{B F} R(axis, q_i) X_{M B'}; after the last joint, E's: X_WB X_{B E}
        if i < n:
            for r in range(3):
                for c in range(4):
                    X_WF[r, c] = X_WB[r, 0] * frames[i, 0, 0, c] + X_WB[r, 1] * frames[i, 0, 1, c] + (
                        X_WB[r, 2] * frames[i, 0, 2, c])
                X_WF[r, 3] += X_WB[r, 3]
                axes_W[i, r] = X_WF[r, 0] * axes[i, 0] + X_WF[r, 1] * axes[i, 1] + X_WF[r, 2] * axes[i, 2]
                origins_W[i, r] = X_WF[r, 3]  # F and M share the joint's origin and axis
            cos, sin = math.cos(q[i]), math.sin(q[i])
            x, y, z, v = axes[i, 0], axes[i, 1], axes[i, 2], 1.0 - cos  # Rodrigues' formula
            R[0, 0], R[0, 1], R[0, 2] = cos + x * x * v, x * y * v - z * sin, x * z * v + y * sin
            R[1, 0], R[1, 1], R[1, 2] = y * x * v + z * sin, cos + y * y * v, y * z * v - x * sin
            R[2, 0], R[2, 1], R[2, 2] = z * x * v - y * sin, z * y * v + x * sin, cos + z * z * v
            for r in range(3):
                for c in range(3):
                    X_WM[r, c] = X_WF[r, 0] * R[0, c] + X_WF[r, 1] * R[1, c] + X_WF[r, 2] * R[2, c]
                X_WM[r, 3] = X_WF[r, 3]
            for r in range(3):
                for c in range(4):
                    X_WB[r, c] = X_WM[r, 0] * frames[i, 1, 0, c] + X_WM[r, 1] * frames[i, 1, 1, c] + (
                        X_WM[r, 2] * frames[i, 1, 2, c])
                X_WB[r, 3] += X_WM[r, 3]
        else:
            for r in range(3):
                for c in range(4):
                    X_WF[r, c] = X_WB[r, 0] * tool[0, c] + X_WB[r, 1] * tool[1, c] + X_WB[r, 2] * tool[2, c]
                X_WF[r, 3] += X_WB[r, 3]
        # the spatial velocity Jacobian's columns of the pose's origin p (W, [w; v]): [a_j; a_j x (p - o_j)]
        point = X_WF if i == n else X_WB
        count = min(i + 1, n)
        for j in range(count):
            a0, a1, a2 = axes_W[j, 0], axes_W[j, 1], axes_W[j, 2]
            d0, d1, d2 = point[0, 3] - origins_W[j, 0], point[1, 3] - origins_W[j, 1], point[2, 3] - origins_W[j, 2]
            w0, w1, w2 = a0, a1, a2
            v0, v1, v2 = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0
            if i == n:
                J[0, j], J[1, j], J[2, j], J[3, j], J[4, j], J[5, j] = w0, w1, w2, v0, v1, v2
                continue
            for r in range(3):  # re-expressed in B: R_WB^T [w; v]
                columns[r, j] = X_WB[0, r] * w0 + X_WB[1, r] * w1 + X_WB[2, r] * w2
                columns[r + 3, j] = X_WB[0, r] * v0 + X_WB[1, r] * v1 + X_WB[2, r] * v2
        if i == n:
            for r in range(3):
                for c in range(4):
                    X_WE[r, c] = X_WF[r, c]
            break
        # M += J_B^T I_B J_B over the joints up to i (the body's spatial inertia about its origin, in B)
        for j in range(count):
            for r in range(6):
                total = 0.0
                for k in range(6):
                    total += inertias[i, r, k] * columns[k, j]
                momentum[r, j] = total
        for j in range(count):
            for k in range(j + 1):
                total = 0.0
                for r in range(6):
                    total += columns[r, j] * momentum[r, k]
                M[j, k] += total
                if k != j:
                    M[k, j] += total


@njit(cache=True, error_model="numpy")
def displaced_null_spaces(q, direction, h, central, frames, axes, tool, inertias, reflected, unit_scaling,
                          singular_threshold, max_damping, with_jbar, Z_hi, Z_bar_hi, J_bar_hi, Z_lo, Z_bar_lo,
                          J_bar_lo):
    """Z, Zbar (7) and, with ``with_jbar``, Jbar (7x6) of the chain at q + h ``direction`` into the ``_hi``
    buffers and, with ``central``, at q - h ``direction`` into the ``_lo`` ones (drake_afc.math.compiled_linalg.
    null_space_values' formulas and options). Returns the manipulabilities (w_hi, w_lo) (w_lo 0 without
    ``central``): a side whose w is < 1e-12 (singular J) or -1 (an inertia not positive definite) has its buffers
    unset, and the caller takes the reference there."""
    n = q.shape[0]
    # J, M and X_WE in Fortran order, as pydrake returns them: the same compiled versions of chain_jacobian_and_mass and
    # null_space_values as JacobianAndMass and the pydrake path call (each layout would be compiled once more)
    J, M, X_WE = np.empty((n, 6)).T, np.empty((n, n)).T, np.empty((4, 3)).T
    displaced = np.empty(n)
    for i in range(n):
        displaced[i] = q[i] + h * direction[i]
    chain_jacobian_and_mass(displaced, frames, axes, tool, inertias, reflected, J, M, X_WE)
    w_hi = null_space_values(J, M, unit_scaling, singular_threshold, max_damping, with_jbar, Z_hi, Z_bar_hi,
                             J_bar_hi)
    w_lo = 0.0
    if central:
        for i in range(n):
            displaced[i] = q[i] - h * direction[i]
        chain_jacobian_and_mass(displaced, frames, axes, tool, inertias, reflected, J, M, X_WE)
        w_lo = null_space_values(J, M, unit_scaling, singular_threshold, max_damping, with_jbar, Z_lo, Z_bar_lo,
                                 J_bar_lo)
    return w_hi, w_lo
