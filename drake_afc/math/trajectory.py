"""The nominal task-space plan (docs/method.md (Initial error and its correction)).

drake_afc.systems.nominal_trajectory_source plays it as a LeafSystem.

A rest-to-rest descent of the tool point E along the surface normal n by ``descent`` metres, reaching the
surface at ``contact_time`` and held afterwards, with constant orientation. The paper's initial error is
reproduced by shifting the whole plan: p_d(t) = p_path(t) - p_off and R_d = Exp(-phi_off) R_path, so that
the robot, at rest at q(0), starts with e_p(0) = p_off and a rotation error of |phi_off|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_afc.math.task_state import DesiredTaskState


def rest_to_rest_profile(t: float, duration: float, kind: str = "quintic") -> tuple[float, float, float]:
    """(sigma, sigma_dot, sigma_ddot) of a rest-to-rest profile from 0 to 1 over [0, duration].

    ``quintic``: 10 tau^3 - 15 tau^4 + 6 tau^5 (velocity and acceleration zero at both ends, C2).
    ``cubic``: 3 tau^2 - 2 tau^3 (the paper's spline; its acceleration jumps at the ends).
    Constant (1, 0, 0) after ``duration`` and (0, 0, 0) before 0.
    """
    if t <= 0.0:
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
    # the controller's self-motion the duration is timed for (its correction_null_motion: "none", Jbar alone with
    # joint 2 held; "speed_weighted"; "hold")
    null_motion: str = "none"


def correction_timing(plan) -> tuple[float, float] | None:
    """(duration T_c, ramp) in s of ``plan``'s planned initial-error correction, or None without one."""
    correction = getattr(plan, "correction", None)
    return None if correction is None else (float(correction.duration), float(correction.ramp))


@dataclass(frozen=True)
class NominalPlan:
    """Straight-line rest-to-rest motion of E from ``start_position`` by ``descent`` along ``direction``."""

    start_position: np.ndarray  # p_d(0), world (m)
    rotation: np.ndarray  # R_d, constant
    direction: np.ndarray  # unit vector of the motion (the surface normal, into the environment)
    descent: float  # m
    contact_time: float  # s
    profile: str = "quintic"
    correction: InitialErrorCorrection | None = None  # None: the initial error is a step (the paper's law)

    @property
    def end_position(self) -> np.ndarray:
        return self.start_position + self.descent * self.direction

    def translation(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_d (m), pdot_d (m/s), pddot_d (m/s^2)) of E at time t (s); the rotation is constant."""
        sigma, sigma_dot, sigma_ddot = rest_to_rest_profile(t, self.contact_time, self.profile)
        step = self.descent * self.direction
        return self.start_position + sigma * step, sigma_dot * step, sigma_ddot * step

    def correcting(self, t: float) -> bool:
        """Whether the desired pose at t (s) still holds part of the initial error (before the correction ends)."""
        return self.correction is not None and t < self.correction.duration

    def packed(self, t: float, quaternion_wxyz: np.ndarray, out: np.ndarray) -> np.ndarray:
        """evaluate(t).pack() written into ``out`` (19), given R_d's quaternion (w, x, y, z): the source's hot
        path, without the per-call rotation-to-quaternion conversion of a constant rotation."""
        if self.correcting(t):
            out[:] = self.evaluate(t).pack()
            return out
        out[0:3], out[7:10], out[13:16] = self.translation(t)
        out[3:7] = quaternion_wxyz
        out[10:13] = 0.0
        out[16:19] = 0.0
        return out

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


def make_nominal_plan(tool_position: np.ndarray, tool_rotation: np.ndarray, direction: np.ndarray,
                      descent: float, contact_time: float, profile: str,
                      position_offset=(0.0, 0.0, 0.0), rotation_offset=(0.0, 0.0, 0.0)) -> NominalPlan:
    """The plan that starts at the tool pose at q(0) shifted by the initial error (x(0) - x_d(0))."""
    direction = np.asarray(direction, dtype=float)
    direction = direction / np.linalg.norm(direction)
    return NominalPlan(
        start_position=np.asarray(tool_position, dtype=float) - np.asarray(position_offset, dtype=float),
        rotation=rotation_from_rotation_vector(-np.asarray(rotation_offset, dtype=float)) @ tool_rotation,
        direction=direction, descent=float(descent), contact_time=float(contact_time), profile=profile)
