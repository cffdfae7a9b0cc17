"""The nominal task-space plan (docs/method.md (Initial error and its correction)).

drake_afc.systems.nominal_trajectory_source plays it with Drake's trajectory sources (motion_pieces,
quaternion_knots).

A rest-to-rest descent of the tool point E along the surface normal n by ``descent`` metres, reaching the
surface at ``contact_time``, then optionally a rest-to-rest slide along the surface (a displacement in its plane,
from ``slide_start`` over ``slide_duration``), and held afterwards, with constant orientation. The paper's initial error is
reproduced by shifting the whole plan: p_d(t) = p_path(t) - p_off and R_d = Exp(-phi_off) R_path, so that
the robot, at rest at q(0), starts with e_p(0) = p_off and a rotation error of |phi_off|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_afc.math.task_state import DesiredTaskState, quaternion_wxyz_from_rotation


def rest_to_rest_profile(t: float, duration: float, kind: str = "quintic") -> tuple[float, float, float]:
    """(sigma, sigma_dot, sigma_ddot) of a rest-to-rest profile from 0 to 1 over [0, duration].

    ``quintic``: 10 tau^3 - 15 tau^4 + 6 tau^5 (velocity and acceleration zero at both ends, C2).
    ``cubic``: 3 tau^2 - 2 tau^3 (the paper's spline; its acceleration jumps at the ends).
    Constant (1, 0, 0) from ``duration`` on and (0, 0, 0) before 0: at each end the value after it (right-continuous,
    like Drake's trajectories; it matters for the cubic's acceleration at t = 0).
    """
    if t < 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return 1.0, 0.0, 0.0
    tau = t / duration
    if kind == "quintic":
        sigma = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        sigma_dot = 30.0 * tau * tau * (1.0 - tau) ** 2 / duration
        sigma_ddot = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * tau * tau) / duration**2
    elif kind == "cubic":
        sigma = tau * tau * (3.0 - 2.0 * tau)
        sigma_dot = 6.0 * tau * (1.0 - tau) / duration
        sigma_ddot = (6.0 - 12.0 * tau) / duration**2
    else:
        raise ValueError(f"unknown profile {kind!r} (choose 'quintic' or 'cubic')")
    return sigma, sigma_dot, sigma_ddot


def smooth_trapezoid_profile(t: float, duration: float, ramp: float) -> tuple[float, float, float]:
    """(sigma, sigma_dot, sigma_ddot) of a rest-to-rest motion from 0 to 1 over [0, duration] (s) whose speed
    rises along a quintic smoothstep over ``ramp`` s, cruises, and falls over the last ``ramp`` s: the
    time-optimal shape under a speed bound, made C2 (jerk continuous). Needs duration >= 2 ramp > 0. The cruise
    speed is 1 / (duration - ramp) (1/s). Constant (1, 0, 0) after ``duration`` and (0, 0, 0) before 0.
    """
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return 1.0, 0.0, 0.0
    cruise = 1.0 / (duration - ramp)

    def ramp_up(u: float) -> tuple[float, float, float]:  # integral, value and slope of the smoothstep at u
        return (u**4 * (2.5 - 3.0 * u + u * u), u**3 * (10.0 - 15.0 * u + 6.0 * u * u),
                30.0 * u * u * (1.0 - u) ** 2)

    if t < ramp:
        area, value, slope = ramp_up(t / ramp)
        return cruise * ramp * area, cruise * value, cruise * slope / ramp
    if t <= duration - ramp:
        return cruise * (t - 0.5 * ramp), cruise, 0.0
    area, value, slope = ramp_up((duration - t) / ramp)
    return 1.0 - cruise * ramp * area, cruise * value, -cruise * slope / ramp


def rotation_from_rotation_vector(phi: np.ndarray) -> np.ndarray:
    """Exp(phi): the rotation by |phi| rad about phi/|phi| (Rodrigues)."""
    phi = np.asarray(phi, dtype=float)
    angle = float(np.linalg.norm(phi))
    if angle < 1e-12:
        return np.eye(3)
    k = phi / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


@dataclass(frozen=True)
class InitialErrorCorrection:
    """A planned removal of the initial error x(0) - x_d(0): the desired pose starts at the robot's pose and
    reaches the plan after ``duration`` s along a rest-to-rest smooth trapezoid (a cruise at constant speed
    between two smoothstep ramps: the fastest motion under a joint-speed bound),

        p_d'(t) = p_d(t) + (1 - sigma(t)) position,     R_d'(t) = Exp((1 - sigma(t)) rotation) R_d(t),

    so the law starts with e(0) = 0 and s(0) = 0 instead of commanding Lambda e(0) at once (a step in the
    reference velocity). ``position`` (m) and ``rotation`` (rad, a world-frame rotation vector) are the error
    at t = 0. With a constant R_d the added twist is exact: w_d' = -sigma_dot rotation, wdot_d' =
    -sigma_ddot rotation.
    """

    position: np.ndarray  # m, world
    rotation: np.ndarray  # rad, world-frame rotation vector
    duration: float  # s, >= 2 ramp
    ramp: float  # s, > 0: the speed rises and falls over this time (smooth_trapezoid_profile)
    # the controller's self-motion the duration is timed for (its correction.null_motion: "none", Jbar alone with
    # joint 2 held; "speed_weighted"; "hold")
    null_motion: str = "none"
    reason: str = ""  # why that self-motion (correction.null_motion: auto's choice, drake_afc.correction)


def correction_timing(plan) -> tuple[float, float] | None:
    """(duration T_c, ramp) in s of ``plan``'s planned initial-error correction, or None without one."""
    correction = getattr(plan, "correction", None)
    return None if correction is None else (float(correction.duration), float(correction.ramp))


@dataclass(frozen=True)
class NominalPlan:
    """Straight-line rest-to-rest motion of E from ``start_position`` by ``descent`` along ``direction``, then (with
    a ``slide``) a quintic rest-to-rest displacement by ``slide`` from ``slide_start`` over ``slide_duration``."""

    start_position: np.ndarray  # p_d(0), world (m)
    rotation: np.ndarray  # R_d, constant
    direction: np.ndarray  # unit vector of the motion (the surface normal, into the environment)
    descent: float  # m
    contact_time: float  # s
    profile: str = "quintic"
    correction: InitialErrorCorrection | None = None  # None: the initial error is a step (the paper's law)
    slide: np.ndarray | None = None  # m, world, orthogonal to direction; None: no slide
    slide_start: float = 0.0  # s, >= contact_time
    slide_duration: float = 0.0  # s, > 0 with a slide

    @property
    def end_position(self) -> np.ndarray:
        """Where the descent ends: the contact point of the plan (m, world)."""
        return self.start_position + self.descent * self.direction

    @property
    def end_time(self) -> float:
        """When the plan comes to rest for good (s): the contact time, or the slide's end."""
        return self.contact_time if self.slide is None else self.slide_start + self.slide_duration

    def translation(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_d (m), pdot_d (m/s), pddot_d (m/s^2)) of E at time t (s); the rotation is constant."""
        sigma, sigma_dot, sigma_ddot = rest_to_rest_profile(t, self.contact_time, self.profile)
        step = self.descent * self.direction
        position, velocity, acceleration = self.start_position + sigma * step, sigma_dot * step, sigma_ddot * step
        if self.slide is not None:
            sigma, sigma_dot, sigma_ddot = rest_to_rest_profile(t - self.slide_start, self.slide_duration)
            position = position + sigma * self.slide
            velocity = velocity + sigma_dot * self.slide
            acceleration = acceleration + sigma_ddot * self.slide
        return position, velocity, acceleration

    def correcting(self, t: float) -> bool:
        """Whether the desired pose at t (s) still holds part of the initial error (before the correction ends)."""
        return self.correction is not None and t < self.correction.duration

    def evaluate(self, t: float) -> DesiredTaskState:
        position, velocity, acceleration = self.translation(t)
        rotation = self.rotation
        angular_velocity, angular_acceleration = np.zeros(3), np.zeros(3)
        if self.correcting(t):
            c = self.correction
            # the share of the initial error still in the desired pose (1 - sigma) and its rates
            sigma, sigma_dot, sigma_ddot = smooth_trapezoid_profile(t, c.duration, c.ramp)
            share, rate, rate_dot = 1.0 - sigma, -sigma_dot, -sigma_ddot
            position = position + share * c.position
            velocity = velocity + rate * c.position
            acceleration = acceleration + rate_dot * c.position
            rotation = rotation_from_rotation_vector(share * c.rotation) @ rotation
            angular_velocity = rate * c.rotation
            angular_acceleration = rate_dot * c.rotation
        return DesiredTaskState(
            position=position, rotation=rotation, linear_velocity=velocity, angular_velocity=angular_velocity,
            linear_acceleration=acceleration, angular_acceleration=angular_acceleration)


def tangential_slide(slide, direction) -> np.ndarray | None:
    """``slide`` (m, 3) without its component along the unit ``direction`` (the surface normal), or None for no
    slide (all zero). Raises ValueError if that component is more than 1 % of the slide's length: such a slide is
    not a motion along the surface."""
    slide, direction = np.asarray(slide, dtype=float), np.asarray(direction, dtype=float)
    length = float(np.linalg.norm(slide))
    if length == 0.0:
        return None
    normal_part = float(slide @ direction)
    if abs(normal_part) > 0.01 * length:
        raise ValueError(f"trajectory.slide must lie in the surface plane: its component along surface.normal is "
                         f"{normal_part:.4g} m of {length:.4g} m (in the plane: "
                         f"{np.round(slide - normal_part * direction, 6).tolist()})")
    return slide - normal_part * direction


def make_nominal_plan(tool_position: np.ndarray, tool_rotation: np.ndarray, direction: np.ndarray,
                      descent: float, contact_time: float, profile: str,
                      position_offset=(0.0, 0.0, 0.0), rotation_offset=(0.0, 0.0, 0.0),
                      slide=(0.0, 0.0, 0.0), slide_delay: float = 0.0, slide_duration: float = 0.0) -> NominalPlan:
    """The plan that starts at the tool pose at q(0) shifted by the initial error (x(0) - x_d(0)), descends, and
    slides by ``slide`` (m, in the surface plane: :func:`tangential_slide`) from ``slide_delay`` s after the contact
    time over ``slide_duration`` s."""
    direction = np.asarray(direction, dtype=float)
    direction = direction / np.linalg.norm(direction)
    slide = tangential_slide(slide, direction)
    if slide is not None and not (slide_delay >= 0.0 and slide_duration > 0.0):
        raise ValueError(f"a slide needs slide_delay >= 0 and slide_duration > 0 s, got {slide_delay}, {slide_duration}")
    return NominalPlan(
        start_position=np.asarray(tool_position, dtype=float) - np.asarray(position_offset, dtype=float),
        rotation=rotation_from_rotation_vector(-np.asarray(rotation_offset, dtype=float)) @ tool_rotation,
        direction=direction, descent=float(descent), contact_time=float(contact_time), profile=profile,
        slide=slide, slide_start=float(contact_time) + float(slide_delay) if slide is not None else 0.0,
        slide_duration=float(slide_duration) if slide is not None else 0.0)


# ---------------------------------------------------------------------------------------------------------
# The plan as polynomial pieces, for Drake's C++ trajectory sources (drake_afc.systems.nominal_trajectory_source)
# ---------------------------------------------------------------------------------------------------------
MOTION_ROWS = 6  # [p_d (3, m); r (3, rad)], r the rotation vector of the initial error still in R_d
MOTION_DEGREE = 6  # the smooth trapezoid's ramps are degree 6 in t, the quintic descent degree 5
HOLD_SPAN = 1e6  # s: the span of the constant last piece (beyond it a trajectory holds its end value)


def plan_breaks(plan: NominalPlan) -> np.ndarray:
    """The instants (s) between which every part of ``plan`` is one polynomial in t: 0, the descent's end
    (contact_time), with a slide its start and end, and with a correction its ramps' ends and its end. Sorted,
    unique."""
    breaks = {0.0, float(plan.contact_time)}
    if plan.slide is not None:
        breaks |= {float(plan.slide_start), float(plan.slide_start + plan.slide_duration)}
    if plan.correction is not None:
        c = plan.correction
        breaks |= {float(c.ramp), float(c.duration - c.ramp), float(c.duration)}
    return np.array(sorted(breaks))


def motion_sample(plan: NominalPlan, t: float) -> np.ndarray:
    """[p_d (m); r (rad)] of ``plan`` at t (s): the desired position and the rotation vector r = (1 - sigma_c) phi
    of the initial error still in the desired rotation, R_d(t) = Exp(r(t)) R_d (zero without a correction). With a
    fixed axis, the desired angular velocity and acceleration are exactly rdot and rddot."""
    out = np.zeros(MOTION_ROWS)
    out[:3] = plan.translation(t)[0]
    if plan.correction is not None:
        c = plan.correction
        share = 1.0 - smooth_trapezoid_profile(t, c.duration, c.ramp)[0]
        out[:3] += share * c.position
        out[3:] = share * c.rotation
    return out


def motion_pieces(plan: NominalPlan) -> tuple[np.ndarray, np.ndarray]:
    """``plan``'s [p_d; r] (:func:`motion_sample`) as polynomial pieces: (breaks (n + 1), coefficients (n, 6,
    MOTION_DEGREE + 1)); piece i is sum_k coefficients[i, :, k] (t - breaks[i])^k on [breaks[i], breaks[i + 1]],
    and the last piece (from the last break on) is the constant end value.

    Each piece is the interpolant of the plan's own profile functions at Chebyshev points of its interval, so it
    is that polynomial (every profile is one of degree <= MOTION_DEGREE between two breaks) up to round-off.
    Raises ValueError if a profile is not (the interpolant misses the plan at three interior points by more than
    1e-12 of its size)."""
    breaks = plan_breaks(plan)
    nodes = 0.5 * (1.0 - np.cos(np.pi * (np.arange(MOTION_DEGREE + 1) + 0.5) / (MOTION_DEGREE + 1)))  # in (0, 1)
    powers = np.arange(MOTION_DEGREE + 1)
    vandermonde = nodes[:, None] ** powers[None, :]
    coefficients = np.zeros((len(breaks), MOTION_ROWS, MOTION_DEGREE + 1))
    for i, (a, b) in enumerate(zip(breaks[:-1], breaks[1:])):
        h = b - a
        samples = np.array([motion_sample(plan, a + h * u) for u in nodes])  # (nodes, rows)
        scaled = np.linalg.solve(vandermonde, samples)  # coefficients in u = (t - a) / h
        check = np.array([motion_sample(plan, a + h * u) for u in (0.25, 0.5, 0.75)])
        fitted = np.array([[0.25, 0.5, 0.75]]).T ** powers[None, :] @ scaled
        size = max(1.0, float(np.abs(samples).max()))
        if np.abs(fitted - check).max() > 1e-12 * size:
            raise ValueError(f"the plan is not a polynomial of degree <= {MOTION_DEGREE} on [{a}, {b}] s")
        coefficients[i] = (scaled / h ** powers[:, None]).T  # in t - a
    coefficients[-1, :, 0] = motion_sample(plan, breaks[-1])  # held from the last break on
    return np.append(breaks, breaks[-1] + HOLD_SPAN), coefficients


def quaternion_knots(plan: NominalPlan, spacing: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times (s), quaternions (k, 4) wxyz, their time derivatives (k, 4)) of R_d(t) = Exp(r(t)) R_d at knots at
    most ``spacing`` apart over the correction [0, T_c] (one knot without a correction: R_d is then constant).

    q(t) = (cos(theta/2), sin(theta/2) k) (x) q_d with r = theta k (:func:`motion_sample`, the axis k fixed: a
    formula continuous in t, so no sign flips between knots) and q_d R_d's quaternion with w >= 0; qdot = 1/2 (0, w) (x) q with the
    world-frame angular velocity w = rdot. A cubic Hermite spline through them misses R_d(t) by O(spacing^4)
    (~5e-12 rad at 1 ms on the paper's correction)."""
    if not spacing > 0.0:
        raise ValueError(f"spacing must be > 0 s, got {spacing!r}")
    q_d = quaternion_wxyz_from_rotation(plan.rotation)
    c = plan.correction
    angle = 0.0 if c is None else float(np.linalg.norm(c.rotation))
    if angle == 0.0:
        return np.zeros(1), q_d[None, :], np.zeros((1, 4))
    times = np.linspace(0.0, float(c.duration), int(np.ceil(c.duration / spacing)) + 1)
    profile = np.array([smooth_trapezoid_profile(float(t), c.duration, c.ramp)[:2] for t in times])
    half = 0.5 * (1.0 - profile[:, 0]) * angle  # theta / 2
    axis = c.rotation / angle
    error = np.column_stack([np.cos(half), np.sin(half)[:, None] * axis])  # Exp(r) as quaternions
    quaternions = quaternion_products(error, q_d)
    angular_velocity = np.column_stack([np.zeros(times.size), -profile[:, 1:2] * c.rotation])  # (0, rdot)
    return times, quaternions, 0.5 * quaternion_products(angular_velocity, quaternions)


def quaternion_products(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a (x) b of quaternions (w, x, y, z): a (k, 4) and b (k, 4) or (4,)."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    w1, v1, w2, v2 = a[:, :1], a[:, 1:], b[:, :1], b[:, 1:]
    return np.column_stack([w1 * w2 - np.sum(v1 * v2, axis=1, keepdims=True), w1 * v2 + w2 * v1 + np.cross(v1, v2)])
