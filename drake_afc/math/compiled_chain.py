"""Kinematics and dynamics terms of a serial chain of revolute joints, compiled: what the controllers need of the
nominal model at a configuration (the tool frame's pose and Jacobian J, the mass matrix M, C(q, qdot) qdot and g(q))
without a round trip through pydrake (drake_afc.systems.serial_chain builds the chain's constants from a
MultibodyPlant).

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
Zbar (and Jbar) at q + h d and, for the central scheme, at q - h d; :func:`chain_bias_and_gravity` gives C(q, qdot)
qdot and g(q) by recursive Newton-Euler.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_afc.math.compiled_linalg import null_space_values

__all__ = ["chain_jacobian_and_mass", "displaced_null_spaces", "chain_bias_and_gravity"]


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _poses(q, frames, axes, tool, axes_W, joints_W, bodies):
    """The chain's poses at q in W, into the buffers: each joint's axis ``axes_W`` and origin ``joints_W`` (n, 3;
    F and M share both), each body's pose ``bodies`` (n + 1, 3, 4; the last one E's): X_WB X_{B F} R(axis, q_i)
    X_{M B'} joint after joint, then X_WB X_{B E}."""
    n = q.shape[0]
    X_WB, X_WF, X_WM, R = np.zeros((3, 4)), np.empty((3, 4)), np.empty((3, 4)), np.empty((3, 3))
    X_WB[0, 0] = X_WB[1, 1] = X_WB[2, 2] = 1.0
    for i in range(n):
        for r in range(3):
            for c in range(4):
                X_WF[r, c] = X_WB[r, 0] * frames[i, 0, 0, c] + X_WB[r, 1] * frames[i, 0, 1, c] + (
                    X_WB[r, 2] * frames[i, 0, 2, c])
            X_WF[r, 3] += X_WB[r, 3]
            axes_W[i, r] = X_WF[r, 0] * axes[i, 0] + X_WF[r, 1] * axes[i, 1] + X_WF[r, 2] * axes[i, 2]
            joints_W[i, r] = X_WF[r, 3]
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
        for r in range(3):
            for c in range(4):
                bodies[i, r, c] = X_WB[r, c]
    for r in range(3):
        for c in range(4):
            bodies[n, r, c] = X_WB[r, 0] * tool[0, c] + X_WB[r, 1] * tool[1, c] + X_WB[r, 2] * tool[2, c]
        bodies[n, r, 3] += X_WB[r, 3]


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _motion_columns(axes_W, joints_W, bodies, i, count, out):
    """out[:, j] = [a_j; a_j x (p - o_j)] for j < count: the spatial velocity Jacobian's columns (W, [w; v]) of the
    origin p of ``bodies[i]``."""
    for j in range(count):
        a0, a1, a2 = axes_W[j, 0], axes_W[j, 1], axes_W[j, 2]
        d0 = bodies[i, 0, 3] - joints_W[j, 0]
        d1 = bodies[i, 1, 3] - joints_W[j, 1]
        d2 = bodies[i, 2, 3] - joints_W[j, 2]
        out[0, j], out[1, j], out[2, j] = a0, a1, a2
        out[3, j], out[4, j], out[5, j] = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0


@njit(cache=True, error_model="numpy")
def chain_jacobian_and_mass(q, frames, axes, tool, inertias, reflected, J, M, X_WE):
    """J (6 x n, rows [w; v]) of the tool frame E, M (n x n) and E's pose X_WE (3x4 [R | p], m) of the chain at q
    (module docstring), into the given buffers."""
    n = q.shape[0]
    axes_W, joints_W, bodies = np.empty((n, 3)), np.empty((n, 3)), np.empty((n + 1, 3, 4))
    _poses(q, frames, axes, tool, axes_W, joints_W, bodies)
    for r in range(n):
        for c in range(n):
            M[r, c] = 0.0
        M[r, r] = reflected[r]
    columns, body_columns, momentum = np.empty((6, n)), np.empty((6, n)), np.empty((6, n))
    for i in range(n):
        # M += J_B^T I_B J_B over the joints up to i: the body origin's columns re-expressed in B (R_WB^T [w; v])
        _motion_columns(axes_W, joints_W, bodies, i, i + 1, columns)
        for j in range(i + 1):
            for r in range(3):
                body_columns[r, j] = bodies[i, 0, r] * columns[0, j] + bodies[i, 1, r] * columns[1, j] + (
                    bodies[i, 2, r] * columns[2, j])
                body_columns[r + 3, j] = bodies[i, 0, r] * columns[3, j] + bodies[i, 1, r] * columns[4, j] + (
                    bodies[i, 2, r] * columns[5, j])
        for j in range(i + 1):
            for r in range(6):
                total = 0.0
                for k in range(6):
                    total += inertias[i, r, k] * body_columns[k, j]
                momentum[r, j] = total
        for j in range(i + 1):
            for k in range(j + 1):
                total = 0.0
                for r in range(6):
                    total += body_columns[r, j] * momentum[r, k]
                M[j, k] += total
                if k != j:
                    M[k, j] += total
    _motion_columns(axes_W, joints_W, bodies, n, n, columns)
    for r in range(6):
        for j in range(n):
            J[r, j] = columns[r, j]
    for r in range(3):
        for c in range(4):
            X_WE[r, c] = bodies[n, r, c]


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


@njit(cache=True, error_model="numpy")
def chain_bias_and_gravity(q, qdot, frames, axes, tool, inertias, gravity_W, bias, gravity):
    """C(q, qdot) qdot and g(q) (N m; g the torque that holds the chain against gravity, -MultibodyPlant.
    CalcGravityGeneralizedForces) into the buffers, by recursive Newton-Euler in W: once with qdot and no
    gravity, once at rest in a frame accelerating at -``gravity_W`` (m/s^2)."""
    n = q.shape[0]
    axes_W, joint_W, bodies = np.empty((n, 3)), np.empty((n, 3)), np.empty((n + 1, 3, 4))
    _poses(q, frames, axes, tool, axes_W, joint_W, bodies)
    body_W, rotations = bodies[:n, :, 3], bodies[:n, :, :3]
    # each body's mass, first moment m c and rotational inertia about its origin, in W
    mass, moment_W, inertia_W = np.empty(n), np.empty((n, 3)), np.empty((n, 3, 3))
    for i in range(n):
        mass[i] = inertias[i, 3, 3]
        first = (-inertias[i, 1, 5], inertias[i, 0, 5], -inertias[i, 0, 4])  # m [c]x is the top right block
        for r in range(3):
            moment_W[i, r] = rotations[i, r, 0] * first[0] + rotations[i, r, 1] * first[1] + (
                rotations[i, r, 2] * first[2])
            for c in range(3):
                total = 0.0
                for k in range(3):
                    for m in range(3):
                        total += rotations[i, r, k] * inertias[i, k, m] * rotations[i, c, m]
                inertia_W[i, r, c] = total
    w, wd, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    force, torque = np.empty((n, 3)), np.empty((n, 3))
    for moving in (True, False):
        out = bias if moving else gravity
        w_p, wd_p, p_p = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        a_p = (0.0, 0.0, 0.0) if moving else (-gravity_W[0], -gravity_W[1], -gravity_W[2])
        for i in range(n):  # forward: angular velocity, angular and origin accelerations (qddot = 0)
            rate = qdot[i] if moving else 0.0
            r_o = _sub(_row(joint_W, i), p_p)
            r_b = _sub(_row(body_W, i), _row(joint_W, i))
            spin = (axes_W[i, 0] * rate, axes_W[i, 1] * rate, axes_W[i, 2] * rate)
            w_i = _add(w_p, spin)
            wd_i = _add(wd_p, _cross(w_p, spin))
            a_o = _add(_add(a_p, _cross(wd_p, r_o)), _cross(w_p, _cross(w_p, r_o)))
            a_i = _add(_add(a_o, _cross(wd_i, r_b)), _cross(w_i, _cross(w_i, r_b)))
            for r in range(3):
                w[i, r], wd[i, r], acc[i, r] = w_i[r], wd_i[r], a_i[r]
            w_p, wd_p, a_p, p_p = w_i, wd_i, a_i, _row(body_W, i)
        for i in range(n):  # each body's force and moment about its origin
            mc, w_i, wd_i, a_i = _row(moment_W, i), _row(w, i), _row(wd, i), _row(acc, i)
            f = _add(_add(_scale(mass[i], a_i), _cross(wd_i, mc)), _cross(w_i, _cross(w_i, mc)))
            m = _add(_add(_apply(inertia_W, i, wd_i), _cross(w_i, _apply(inertia_W, i, w_i))), _cross(mc, a_i))
            for r in range(3):
                force[i, r], torque[i, r] = f[r], m[r]
        for i in range(n - 1, -1, -1):  # backward: the subtree's wrench, its moment about the joint on its axis
            if i < n - 1:
                lever = _cross(_sub(_row(body_W, i + 1), _row(body_W, i)), _row(force, i + 1))
                for r in range(3):
                    force[i, r] += force[i + 1, r]
                    torque[i, r] += torque[i + 1, r] + lever[r]
            about_joint = _add(_row(torque, i), _cross(_sub(_row(body_W, i), _row(joint_W, i)), _row(force, i)))
            out[i] = axes_W[i, 0] * about_joint[0] + axes_W[i, 1] * about_joint[1] + axes_W[i, 2] * about_joint[2]


@njit(cache=True, no_cpython_wrapper=True)
def _row(a, i):
    return (a[i, 0], a[i, 1], a[i, 2])


@njit(cache=True, no_cpython_wrapper=True)
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, no_cpython_wrapper=True)
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, no_cpython_wrapper=True)
def _scale(k, a):
    return (k * a[0], k * a[1], k * a[2])


@njit(cache=True, no_cpython_wrapper=True)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, no_cpython_wrapper=True)
def _apply(matrices, i, a):
    """matrices[i] a for a 3x3 matrices[i] and a 3-tuple a."""
    return (matrices[i, 0, 0] * a[0] + matrices[i, 0, 1] * a[1] + matrices[i, 0, 2] * a[2],
            matrices[i, 1, 0] * a[0] + matrices[i, 1, 1] * a[1] + matrices[i, 1, 2] * a[2],
            matrices[i, 2, 0] * a[0] + matrices[i, 2, 1] * a[1] + matrices[i, 2, 2] * a[2])
