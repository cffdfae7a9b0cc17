"""The force loop's trajectory adaptation as compiled kernels: a sampled loop's tick and the continuous adapter's
values at one state.

What drake_afc.systems.trajectory_adapter.TrajectoryAdaptation computes (its ``x_star``, ``force``,
``normal_motion``, ``desired_task_state``, ``force_loop_state`` and ``tick``, the functions of
drake_afc.math.force_loop they call) with the same formulas in the same order: x_hat* (paper 33), the measured
normal force, the approach speed bound along n and its ramp, the filter's target (x_hat* or the measured contact's
secant depth), the filter and target-impedance rates (paper 39) and the adapted ``desired_task_state`` (paper 40);
then :func:`normal_motion_rates` returns the state's time derivative (the continuous TrajectoryAdapter) and
:func:`force_loop_tick` the exact held-input step of the filter and the impedance over a tick or, while inactive,
the activation check (the sampled loop). TrajectoryAdaptation's methods are the readable reference;
``tests/test_compiled_force_loop.py`` compares both kernels with it over the adaptation's options and branches and
the config's fields.

The parameters are one record (:data:`FORCE_LOOP_PARAMETERS`, built by :func:`pack_force_loop_parameters`): the
surface, the config's gains, the robot's velocity limits and a tick's exact steps (drake_afc.math.force_loop.
ForceLoopStep). Frames and units as the reference: world frame W, n the surface normal into the environment, m,
m/s, N; the ``desired_task_state`` layout of drake_afc.math.task_state.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_afc.math import compiled_layout  # noqa: F401 -- imported first: it drops stale cached kernels
from drake_afc.math.force_loop import HOLD_RELEASE
from drake_afc.math.task_state import DESIRED_TASK_STATE_SIZE, DesiredTaskState

__all__ = ["FORCE_LOOP_PARAMETERS", "TICK_INACTIVE", "TICK_STEPPED", "TICK_STIFFNESS_INVALID",
           "pack_force_loop_parameters", "force_loop_tick", "normal_motion_rates"]

FORCE_LOOP_PARAMETERS = np.dtype([
    ("normal", "f8", (3,)),  # n (unit, W)
    ("surface_point", "f8", (3,)),  # p_e (m, W)
    ("x_e", "f8"),  # n^T p_e (m)
    ("desired_force", "f8"),  # F_d (N)
    ("contact_threshold", "f8"),  # f_on (N)
    ("filter_frequency", "f8"),  # omega_f (rad/s)
    ("target_inertia", "f8"), ("target_damping", "f8"), ("target_stiffness", "f8"),  # M_m, B_m, K_m
    ("activation_time", "f8"), ("time_tolerance", "f8"),  # t_c (s, inf: on contact only) and its tolerance (s)
    ("limited", "?"),  # whether the approach speed is bounded (the robot's velocity limits are known)
    ("velocity_limits", "f8", (7,)),  # rad/s
    ("approach_speed_fraction", "f8"), ("approach_ramp_time", "f8"),
    ("held_joint", "i8"), ("min_abs_z", "f8"),  # the joint N2 holds still (-1: none) and its |Z_j| threshold
    ("held_joint_speed", "f8"),  # rad/s, the most the approach moves the held joint (inf: uncapped, the hold alone)
    ("measures_depth", "?"), ("measured_depth_margin", "f8"),
    ("filter_linear", "f8", (2, 3)), ("filter_clipped", "f8", (2, 3)), ("impedance", "f8", (2, 3)),  # [Phi Gamma]
], align=True)
"""The record of :func:`force_loop_tick`'s parameters (one element of an array of this dtype)."""

TICK_INACTIVE = 0  # inactive (and, at a tick, not activating: the next states are the current ones)
TICK_STEPPED = 1  # active: the rates (continuous) or the next filter and activation states (a tick) are written
TICK_STIFFNESS_INVALID = -1  # K_hat not finite or not > 0 (the reference raises RuntimeError)


def _slot_starts() -> tuple[int, int, int]:
    """The first entries of p_d, pdot_d and pddot_d in ``desired_task_state`` (three consecutive entries each)."""
    probe = DesiredTaskState.unpack(np.arange(DESIRED_TASK_STATE_SIZE, dtype=float))
    starts = []
    for part in (probe.position, probe.linear_velocity, probe.linear_acceleration):
        start = int(part[0])
        assert np.array_equal(part, np.arange(start, start + 3)), "task_state's translational parts are contiguous"
        starts.append(start)
    return tuple(starts)


_P, _V, _A = _slot_starts()


def pack_force_loop_parameters(*, normal, surface_point, x_e: float, config, activation_time: float,
                               time_tolerance: float, velocity_limits, held_joint, min_abs_z: float,
                               measures_depth: bool, step=None) -> np.ndarray:
    """The parameter record (an array of one :data:`FORCE_LOOP_PARAMETERS`) of a TrajectoryAdaptation's values:
    ``config`` its ForceLoopConfig, ``velocity_limits`` (rad/s, 7) or None (no speed bound), ``held_joint`` an
    index or None, ``step`` the ForceLoopStep of a sampled loop's tick (None for the continuous adapter: the steps
    stay zero, :func:`normal_motion_rates` does not read them)."""
    p = np.zeros(1, dtype=FORCE_LOOP_PARAMETERS)
    r = p[0]
    r["normal"], r["surface_point"], r["x_e"] = normal, surface_point, x_e
    r["desired_force"], r["contact_threshold"] = config.desired_force, config.contact_threshold
    r["filter_frequency"] = config.filter_frequency
    r["target_inertia"], r["target_damping"] = config.target_inertia, config.target_damping
    r["target_stiffness"] = config.target_stiffness
    r["activation_time"], r["time_tolerance"] = activation_time, time_tolerance
    r["limited"] = velocity_limits is not None
    if velocity_limits is not None:
        r["velocity_limits"] = velocity_limits
        r["approach_speed_fraction"] = config.approach_speed_fraction
    r["approach_ramp_time"] = config.approach_ramp_time
    r["held_joint"] = -1 if held_joint is None else int(held_joint)
    r["min_abs_z"] = min_abs_z
    speed = config.approach_held_joint_speed
    r["held_joint_speed"] = math.inf if speed is None else speed
    r["measures_depth"] = bool(measures_depth)
    if measures_depth:
        r["measured_depth_margin"] = config.measured_depth_margin
    for name in ("filter_linear", "filter_clipped", "impedance") if step is not None else ():
        Phi, Gamma = getattr(step, name)
        r[name][:, :2], r[name][:, 2] = Phi, Gamma[:, 0]
    return p


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _measurement(p, K_hat, wrench, nominal, desired, loop_state):
    """(x_hat* (m), whether the wrench is finite, f (N, NaN without one), the impedance's force (N)) at K_hat and the
    sensor's ``wrench``: TrajectoryAdaptation.x_star, force and impedance_force. Copies the plan into ``desired`` and
    writes x_hat* and f into ``loop_state``."""
    n = p.normal
    x_star = p.x_e + p.desired_force / K_hat
    has_force = True
    for i in range(6):
        if not math.isfinite(wrench[i]):
            has_force = False
    f = -(n[0] * wrench[0] + n[1] * wrench[1] + n[2] * wrench[2]) if has_force else math.nan
    for i in range(DESIRED_TASK_STATE_SIZE):
        desired[i] = nominal[i]
    loop_state[1], loop_state[4] = x_star, f
    return x_star, has_force, f, f if has_force else p.desired_force


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _approach_bound(rates, velocity_limits, fraction, held_joint, held_joint_speed):
    """force_loop.approach_speed_bound of the joint ``rates`` per unit speed, capped where the ``held_joint`` (-1:
    none) would move faster than ``held_joint_speed`` (rad/s; inf: uncapped): approach_speed_bound_at's two terms."""
    least = math.inf
    for i in range(7):
        if abs(rates[i]) > 0.0:
            least = min(least, velocity_limits[i] / abs(rates[i]))
    bound = fraction * least if least < math.inf else math.inf
    if held_joint >= 0 and math.isfinite(held_joint_speed) and abs(rates[held_joint]) > 0.0:
        bound = min(bound, held_joint_speed / abs(rates[held_joint]))
    return bound


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _motion(p, x_c, xdot_c, E, Edot, elapsed, initial_speed, x_star, has_force, f, f_impedance, position, J_bar, Z):
    """(speed bound (m/s), target (m), whether the filter is linear, xddot_c, Eddot) at the filter state:
    TrajectoryAdaptation.normal_motion's values for an activation ``elapsed`` s ago at ``initial_speed`` (m/s)."""
    n = p.normal
    # TrajectoryAdaptation.speed_bound: approach_speed_bound_at, ramped_speed_bound
    bound = math.inf
    if p.limited:
        free, held = np.empty(7), np.empty(7)
        for i in range(7):
            free[i] = J_bar[i, 0] * n[0] + J_bar[i, 1] * n[1] + J_bar[i, 2] * n[2]
        j = p.held_joint
        if j < 0:
            bound = _approach_bound(free, p.velocity_limits, p.approach_speed_fraction, -1, math.inf)
        else:  # with N2's null motion that keeps joint j still (its damped division below min_abs_z), or without
            z_j = Z[j]
            inverse = 1.0 / z_j if abs(z_j) >= p.min_abs_z else z_j / (p.min_abs_z * p.min_abs_z)
            c = free[j] * inverse
            for i in range(7):
                held[i] = free[i] - Z[i] * c
            bound = _approach_bound(held, p.velocity_limits, p.approach_speed_fraction, j, p.held_joint_speed)
            if math.isfinite(p.held_joint_speed):
                bound = max(bound, HOLD_RELEASE * _approach_bound(free, p.velocity_limits, p.approach_speed_fraction,
                                                                  j, p.held_joint_speed))
        if elapsed < p.approach_ramp_time and math.isfinite(bound):
            bound = initial_speed + (bound - initial_speed) * (max(elapsed, 0.0) / p.approach_ramp_time)
    # TrajectoryAdaptation.target: x_hat*, or the depth the measured contact supports where x_hat* is deeper
    target = x_star
    if p.measures_depth and has_force and f > p.contact_threshold:
        p_e = p.surface_point
        delta = n[0] * (position[0] - p_e[0]) + n[1] * (position[1] - p_e[1]) + n[2] * (position[2] - p_e[2])
        if delta > 0.0:  # (else the secant says nothing: min(x_hat*, x_e + inf))
            target = min(x_star, p.x_e + (1.0 + p.measured_depth_margin) * p.desired_force * delta / f)
    # reference_filter_derivatives (its regime) and target_impedance_derivatives
    w = p.filter_frequency
    linear = 0.5 * w * abs(target - x_c) <= bound
    if linear:
        xddot_c = w * w * (target - x_c) - 2.0 * w * xdot_c
    else:
        xddot_c = 2.0 * w * (math.copysign(bound, target - x_c) - xdot_c)
    Eddot = (p.desired_force - f_impedance - p.target_damping * Edot - p.target_stiffness * E) / p.target_inertia
    return bound, target, linear, xddot_c, Eddot


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _adapt(p, desired, loop_state, x_c, xdot_c, E, Edot, xddot_c, Eddot):
    """paper 40 into ``desired`` (the plan): the normal components replaced by x_d = x_c + E and its rates
    (adapt_desired_task_state); the active ``loop_state``."""
    n = p.normal
    for start, value in ((_P, x_c + E), (_V, xdot_c + Edot), (_A, xddot_c + Eddot)):
        shift = value - (n[0] * desired[start] + n[1] * desired[start + 1] + n[2] * desired[start + 2])
        for k in range(3):
            desired[start + k] += shift * n[k]
    loop_state[0], loop_state[2], loop_state[3] = 1.0, x_c, E


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _inactive(p, nominal, loop_state):
    """n^T p_d0 (m), the inactive ``loop_state`` written."""
    n = p.normal
    x0 = n[0] * nominal[_P] + n[1] * nominal[_P + 1] + n[2] * nominal[_P + 2]
    loop_state[0], loop_state[2], loop_state[3] = 0.0, x0, 0.0
    return x0


@njit(cache=True, error_model="numpy")
def normal_motion_rates(t, filter_state, activation, K_hat, wrench, nominal, position, J_bar, Z, params, desired,
                        loop_state, rates):
    """The continuous adapter's values at one state (TrajectoryAdapter) at time t (s): the filter state [x_c, xdot_c,
    E, Edot], the activation state [active, t_a, |xdot_c(t_a)|], K_hat (N/m), the sensor's ``wrench`` (6, NaN: none),
    the plan ``nominal`` (19) and the tool position and Jbar, Z of the nominal model (read only with velocity limits
    or the measured depth).

    Writes ``desired`` (19), ``force_loop_state`` (5) and, active, the state's time derivative [xdot_c, xddot_c, Edot,
    Eddot] into ``rates``. Returns TICK_STEPPED (active), TICK_INACTIVE (the plan; ``rates`` not written) or
    TICK_STIFFNESS_INVALID (nothing written)."""
    p = params[0]
    if not (math.isfinite(K_hat) and K_hat > 0.0):
        return TICK_STIFFNESS_INVALID
    x_star, has_force, f, f_impedance = _measurement(p, K_hat, wrench, nominal, desired, loop_state)
    if not activation[0] > 0.5:
        _inactive(p, nominal, loop_state)
        return TICK_INACTIVE
    x_c, xdot_c, E, Edot = filter_state[0], filter_state[1], filter_state[2], filter_state[3]
    _, _, _, xddot_c, Eddot = _motion(p, x_c, xdot_c, E, Edot, t - activation[1], activation[2], x_star, has_force, f,
                                      f_impedance, position, J_bar, Z)
    _adapt(p, desired, loop_state, x_c, xdot_c, E, Edot, xddot_c, Eddot)
    rates[0], rates[1], rates[2], rates[3] = xdot_c, xddot_c, Edot, Eddot
    return TICK_STEPPED


@njit(cache=True, error_model="numpy")
def force_loop_tick(t, filter_state, activation, K_hat, wrench, nominal, position, J_bar, Z, params, desired,
                    loop_state, filter_next, activation_next):
    """One tick of the sampled adaptation at time t (s) from the filter state [x_c, xdot_c, E, Edot], the activation
    state [active, t_a, |xdot_c(t_a)|], the estimate K_hat (N/m), the sensor's ``wrench`` (6, NaN: none), the plan
    ``nominal`` (19) and the tool position and Jbar, Z of the nominal model at the tick.

    Writes the tick's ``desired`` task state (19) and ``force_loop_state`` (5, [active, x_hat*, x_c, E, f]) and, on
    TICK_STEPPED, the states after the tick into ``filter_next`` (4) and ``activation_next`` (3). Returns
    TICK_STEPPED, TICK_INACTIVE (nothing changes; the outputs are the plan's) or TICK_STIFFNESS_INVALID (nothing
    written)."""
    p = params[0]
    if not (math.isfinite(K_hat) and K_hat > 0.0):
        return TICK_STIFFNESS_INVALID
    x_star, has_force, f, f_impedance = _measurement(p, K_hat, wrench, nominal, desired, loop_state)
    active = activation[0] > 0.5
    if active:
        x_c, xdot_c, E, Edot = filter_state[0], filter_state[1], filter_state[2], filter_state[3]
        elapsed, initial_speed = t - activation[1], activation[2]
        for k in range(3):
            activation_next[k] = activation[k]
    else:
        x0 = _inactive(p, nominal, loop_state)
        by_force = has_force and f > p.contact_threshold
        by_time = t >= p.activation_time - p.time_tolerance
        if not (by_force or by_time):
            return TICK_INACTIVE
        xdot0 = p.normal[0] * nominal[_V] + p.normal[1] * nominal[_V + 1] + p.normal[2] * nominal[_V + 2]
        x_c, xdot_c, E, Edot = x0, xdot0, 0.0, 0.0
        elapsed, initial_speed = 0.0, abs(xdot0)  # activated at this tick
        activation_next[0], activation_next[1], activation_next[2] = 1.0, t, initial_speed
    bound, target, linear, xddot_c, Eddot = _motion(p, x_c, xdot_c, E, Edot, elapsed, initial_speed, x_star,
                                                    has_force, f, f_impedance, position, J_bar, Z)
    if active:
        _adapt(p, desired, loop_state, x_c, xdot_c, E, Edot, xddot_c, Eddot)
    # advance_normal_motion: each part's exact step over the tick, [Phi Gamma] [state; held input]
    m = p.filter_linear if linear else p.filter_clipped
    u = target if linear else math.copysign(bound, target - x_c)
    filter_next[0] = m[0, 0] * x_c + m[0, 1] * xdot_c + m[0, 2] * u
    filter_next[1] = m[1, 0] * x_c + m[1, 1] * xdot_c + m[1, 2] * u
    m = p.impedance
    u = p.desired_force - f_impedance
    filter_next[2] = m[0, 0] * E + m[0, 1] * Edot + m[0, 2] * u
    filter_next[3] = m[1, 0] * E + m[1, 1] * Edot + m[1, 2] * u
    return TICK_STEPPED
