"""SingularityGuard: a singularity-robust fallback blended in for the task-space controllers near singularities.

Theorem 1 (and Khatib's operational-space law) needs J of full rank: near a singularity the task inertia
Lambda_x and the inverse Jbar grow like 1/sigma, and the projector's damped inverse only bounds them. From the
stretched-up arm q = 0 (J of rank 3) with the paper's initial error, the task-space laws spun joints past their
velocity limits (reference 5.8x, Oracle 10x) and the adaptive one diverged, once the damping faded out.

In the singular region the guard replaces the controller's torque by a Jacobian-transpose impedance with
joint damping and gravity compensation of the nominal model (no inverse of J, so it is defined at any q):

    tau_guard = g(q) + J^T F - k_q M qdot,   F = -K_p [p - p_d; 2 e_o] - K_d (J qdot - xdot_d),  |F_lin| <= F_max,

and blends the two with a C1 weight of the manipulability w = sqrt(det J J^T):

    tau = (1 - beta) tau_controller + beta tau_guard,   beta = 1 for w <= w_enter, 0 for w >= w_leave.

With the target at rest, V = 1/2 qdot^T M qdot + 1/2 e^T K_p e does not increase under tau_guard (the joint damping
and K_d dissipate), so the motion in the region is damped; it moves the arm along the task directions J still
has, and the joint damping brakes the rest. The task along the lost directions is not tracked until w rises
past w_leave. The adaptive controller reads beta (``singular_blend``: its input of that name, or the sampled loop's
tick) and scales its update laws by 1 - beta, so its weights do not wind up on the errors of the guard's motion,
and its reference speed governor bounds the catch-up after (drake_afc.systems.fuzzy_adaptive_controller).
"""

# No `from __future__ import annotations`: yaml_load_typed reads SingularityGuardConfig's field types at run time.
import dataclasses
import typing
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_afc.math import compiled_law
from drake_afc.math.decomposition import Decomposition
from drake_afc.math.free_acceleration import FreeAccelerationBound
from drake_afc.math.pose_error import orientation_error
from drake_afc.math.smoothstep import singular_blend
from drake_afc.math.task_state import DESIRED_TASK_STATE_SIZE, DesiredTaskState
from drake_afc.systems.fuzzy_adaptive_controller_config import TaskNullLawConfig
from drake_afc.validation import require_bool, require_non_negative, require_positive, require_range, validated

__all__ = ["JointSpeedLimits", "SingularityGuardConfig", "guard_blend", "guarded_torque", "landing_joint_speed",
           "speed_barrier_for", "speed_barrier_torque", "tick_speed_barrier", "transpose_impedance_torque",
           "SingularityGuard"]


@dataclass
class SingularityGuardConfig:
    """The scenario's ``singularity_guard``: where the fallback takes over and its gains (module docstring)."""

    enabled: bool = True
    # The controller is blended back in only where the projector's inverse is exact (w >= its singular_threshold,
    # 1e-3): blending in 5 % of the adaptive law's torque at w = 3e-4 spun joint 6 to 2x its limit.
    enter_manipulability: float = 1e-3  # w_enter >= 0: beta = 1 at or below
    leave_manipulability: float = 2e-3  # w_leave > w_enter: beta = 0 at or above (the paper run stays >= 8.9e-3)
    position_stiffness: float = 200.0  # K_p translational (N/m), >= 0
    orientation_stiffness: float = 20.0  # K_p rotational (N m/rad), >= 0
    position_damping: float = 40.0  # K_d translational (N s/m), >= 0
    orientation_damping: float = 2.0  # K_d rotational (N m s/rad), >= 0
    joint_damping: float = 10.0  # k_q (1/s), > 0: the joint damping k_q M qdot
    max_force: float = 20.0  # |F_lin| cap (N), > 0
    # Joint speed barrier: the torque is changed where, on the nominal model, it would accelerate a joint faster
    # than -speed_barrier_rate (qdot_i -+ speed_barrier_fraction x its limit) allows (speed_barrier_torque), so no
    # joint's speed passes the fraction of its limit, and one past it decays at that rate. null: on
    # (WORKING_SPEED_BARRIER_RATE) behind a controller whose joint reference is governed below the fraction
    # (speed_governor.fraction in (0, speed_barrier_fraction): the adaptive law and the oracle, 0.8), off behind any
    # other (speed_barrier_for); a number: that rate behind any controller (0: off). Why the premise: the reference
    # never asks a joint for more than the governor's fraction, so the barrier cuts only accelerations the law's
    # tracking error asks beyond it (by a wrist singularity a jolt of the law's torque took joint 7, braked, from
    # 0.53 to 1.22x its limit within 4 ms), not what the law's reference asks; behind an ungoverned controller it
    # would cut the reference itself (the reference impedance's paper run peaks at 1.5x). A sampled loop caps the
    # rate at 1/h (tick_speed_barrier).
    speed_barrier_fraction: float = 0.95  # in (0, 1]
    speed_barrier_rate: typing.Optional[float] = None  # 1/s, >= 0, or null (see above)
    # Joint speed brake (opt-in): above speed_fraction x the velocity limit the excess x is braked,
    # -speed_brake_gain M x (speed_brake_torque). 0 gain: off, the default: the barrier above bounds the speeds.
    speed_fraction: float = 0.9  # in (0, 1]
    speed_brake_gain: float = 0.0  # 1/s, >= 0

    def validate(self, path: str = "singularity_guard") -> None:
        require_bool(self.enabled, f"{path}.enabled")
        enter = require_non_negative(self.enter_manipulability, f"{path}.enter_manipulability")
        require_range(self.leave_manipulability, f"{path}.leave_manipulability", enter, open_low=True)
        for name, unit in (("position_stiffness", "N/m"), ("orientation_stiffness", "N m/rad"),
                           ("position_damping", "N s/m"), ("orientation_damping", "N m s/rad"),
                           ("speed_brake_gain", "1/s")):
            require_non_negative(getattr(self, name), f"{path}.{name}", unit)
        require_positive(self.joint_damping, f"{path}.joint_damping", "1/s")
        require_positive(self.max_force, f"{path}.max_force", "N")
        for name in ("speed_fraction", "speed_barrier_fraction"):
            require_range(getattr(self, name), f"{path}.{name}", 0.0, 1.0, open_low=True)
        if self.speed_barrier_rate is not None:  # (null: resolved by speed_barrier_for)
            require_non_negative(self.speed_barrier_rate, f"{path}.speed_barrier_rate", "1/s")


def transpose_impedance_torque(d: Decomposition, desired: DesiredTaskState, *, position_stiffness: float,
                               orientation_stiffness: float, position_damping: float, orientation_damping: float,
                               joint_damping: float, max_force: float) -> np.ndarray:
    """tau_guard (N m) of the module docstring at the Decomposition ``d`` (nominal model) and the desired state.

    Stiffness in N/m and N m/rad, damping in N s/m and N m s/rad, ``joint_damping`` k_q in 1/s (times M: every
    joint's damping mode has the same rate, so the light wrist gets no fast mode), ``max_force`` (N) caps the
    translational force so a large pose error gives a bounded pull."""
    e_p = d.position - desired.position
    e_o, _, R_e = orientation_error(d.rotation, desired.rotation)
    v, w = d.task_velocity[:3], d.task_velocity[3:]
    force = -position_stiffness * e_p - position_damping * (v - desired.linear_velocity)
    size = float(np.linalg.norm(force))
    if size > max_force:
        force *= max_force / size
    moment = -orientation_stiffness * 2.0 * e_o - orientation_damping * (w - R_e @ desired.angular_velocity)
    return d.gravity + d.J[:3].T @ force + d.J[3:].T @ moment - joint_damping * (d.M @ d.qdot)


def speed_brake_torque(qdot: np.ndarray, M: np.ndarray, speed_limits: np.ndarray, fraction: float,
                       gain: float) -> np.ndarray:
    """-gain M x (N m), x_i = (|qdot_i| - fraction v_max,i)^+ sign(qdot_i): zero while every joint is below ``fraction``
    of its limit ``speed_limits`` (rad/s); above it a viscous brake on the excess x that decelerates it at the rate
    ``gain`` (1/s) whatever the joint's inertia (M x, not diag(M) x: the arm's coupled inertia)."""
    excess = np.abs(qdot) - fraction * speed_limits
    if not np.any(excess > 0.0):
        return np.zeros_like(qdot)
    return -gain * (M @ np.where(excess > 0.0, excess * np.sign(qdot), 0.0))


class JointSpeedLimits(typing.NamedTuple):
    """The joint velocity limits (rad/s) with the nominal model's free-acceleration bound
    (drake_afc.dynamics_bounds.free_acceleration_bound), which lets the speed barrier skip the model terms where
    no joint can reach its bound (:func:`speed_barrier_torque`)."""

    limits: np.ndarray
    free_acceleration: FreeAccelerationBound


def speed_barrier_torque(d: Decomposition, tau: np.ndarray, speed_limits: np.ndarray, fraction: float,
                         rate: float, free_acceleration: FreeAccelerationBound | None = None,
                         landing_qdot: np.ndarray | None = None) -> np.ndarray:
    """``tau`` (N m) changed so that, on the nominal model of the Decomposition ``d``, no joint's speed passes
    ``fraction`` of its limit ``speed_limits`` (rad/s): the joint acceleration tau asks, qddot = M^-1 (tau - C qdot
    - g) (without the contact force), is cut per joint into [-rate (L_i + qdot_i), rate (L_i - qdot_i)] with
    L_i = fraction x the limit, and tau gets M (cut - qddot) added (the joints within their interval keep their
    accelerations). Then d|qdot_i|/dt <= rate (L_i - |qdot_i|): the interval |qdot_i| <= L_i is invariant, and a joint
    past it decays toward it at ``rate`` (1/s). ``tau`` itself (the same array) where nothing is cut, and where
    the acceleration is not finite (a non-finite torque stays where it arose, for drake_afc.nonfinite to trace).

    With the model's ``free_acceleration`` bound B (|M^-1 (C qdot + g)|_i <= B_i), first the pre-check
    |M^-1 tau|_i + B_i <= rate (L_i - |qdot_i|) for every joint: then every qddot_i lies in its interval, nothing is
    cut, and ``tau`` is returned without reading ``d.bias`` and ``d.gravity`` (the same result, bit for bit).

    ``landing_qdot`` (rad/s, a loop with a delay: :func:`landing_joint_speed`): the joint speeds when ``tau`` starts
    to act, predicted on the nominal model from the commands still in flight; the intervals are taken about them
    instead of ``d.qdot`` (qddot itself is the model's at the measured state). Without it, a delayed loop's barrier
    acts on speeds that the commands in flight have already moved: a 4 ms tick with a 4 ms delay took joints 3 and
    5 from 0.89 to 1.07x their limits at the start of paper_fig3 while the barrier held them at 0.95x."""
    bound = fraction * speed_limits
    qdot = d.qdot if landing_qdot is None else landing_qdot
    # the pre-check, compiled (compiled_law.barrier_leaves_torque; free_acceleration_limit's bound): its margin
    # 1e-9 covers the round-off of qddot below; its bound reads the measured speeds, so not with a landing speed
    if (free_acceleration is not None and landing_qdot is None
            and compiled_law.barrier_leaves_torque(d.M_inv, tau, d.qdot, bound, rate, *free_acceleration)):
        return tau
    bias, gravity = d.bias, d.gravity
    if compiled_law.barrier_keeps_acceleration(d.M_inv, tau, bias, gravity, qdot, bound, rate):
        return tau  # the same decision as the clip below, compiled (its margin covers the product's round-off)
    qddot = d.M_inv @ (tau - bias - gravity)
    if not np.isfinite(qddot).all():  # left to the loop's non-finite stop, which names the entry and its source
        return tau
    cut = np.clip(qddot, -rate * (bound + qdot), rate * (bound - qdot))
    if np.array_equal(cut, qddot):
        return tau
    return tau + d.M @ (cut - qddot)


def landing_joint_speed(d: Decomposition, inflight: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The joint speeds (rad/s) at which a delayed loop's next command starts to act, on the nominal model of the
    Decomposition ``d``: qdot + M^-1 (sum_i w_i u_i - (sum_i w_i) C qdot), with the commands still in flight
    ``inflight`` as rows u_i = tau_i - g (N m, beyond the nominal gravity torque, as a torque-only driver that adds
    gravity gets them; the last tick's first), each acting for its ``weights`` w_i (s;
    drake_afc.math.delayed_tick.inflight_weights). The contact force and the model's change over the delay are
    left out (the barrier's fraction of the limit is the margin for them)."""
    weights = np.asarray(weights, dtype=float)
    return d.qdot + d.M_inv @ (weights @ inflight - weights.sum() * d.bias)


# The barrier's rate where it is on by default: the adaptive law's damping rate limit (damping.rate_limit, 1000 1/s),
# its fastest damping mode, so the barrier adds no faster mode than the law's own.
WORKING_SPEED_BARRIER_RATE = 1000.0


def speed_barrier_for(config: SingularityGuardConfig, controller) -> SingularityGuardConfig:
    """``config`` with its speed barrier resolved for ``controller`` (a scenario's controller config): a null
    speed_barrier_rate becomes WORKING_SPEED_BARRIER_RATE behind a controller whose speed_governor.fraction lies
    in (0, speed_barrier_fraction), else 0 (off); a number is kept."""
    if config.speed_barrier_rate is not None:
        return config
    fraction = controller.speed_governor.fraction if isinstance(controller, TaskNullLawConfig) else 0.0
    governed = 0.0 < fraction < config.speed_barrier_fraction
    return dataclasses.replace(config, speed_barrier_rate=WORKING_SPEED_BARRIER_RATE if governed else 0.0)


def tick_speed_barrier(config: SingularityGuardConfig, period: float, share: float = 1.0) -> SingularityGuardConfig:
    """``config`` for a loop sampled at ``period`` h (s): the speed barrier's rate capped at ``share`` / h. Over one
    tick qdot_i then moves by at most h rate (L_i - qdot_i) <= L_i - qdot_i toward the bound: it cannot pass it (the
    sampled law's damping is capped alike, drake_afc.math.adaptive_law.tick_damping). With a loop delay the cap is
    the law's delayed damping share a* (``share`` < 1, drake_afc.math.delayed_tick.design): the barrier on a joint's
    excess is a damping mode of that joint, and the dead-beat cap 1/h has no margin for a delay (against the
    simulated robot in real time a 4 ms tick designed for a 2 ms delay left the limits 60-fold within 0.03 s)."""
    if not 0.0 < share <= 1.0:
        raise ValueError(f"share must be in (0, 1], got {share}")
    cap = share / float(period)
    if config.speed_barrier_rate is None or config.speed_barrier_rate <= cap:
        return config
    return dataclasses.replace(config, speed_barrier_rate=cap)


def guard_blend(config: SingularityGuardConfig, manipulability: float) -> float:
    """beta in [0, 1] of the configured band at the (dimensionless) ``manipulability``."""
    return singular_blend(manipulability, config.enter_manipulability, config.leave_manipulability)


def guarded_torque(config: SingularityGuardConfig, speed_limits: np.ndarray | JointSpeedLimits, d: Decomposition,
                   desired, law_torque, t: float, beta: float, landing_qdot: np.ndarray | None = None) -> np.ndarray:
    """(1 - beta) tau_controller + beta tau_guard (N m; the module docstring) at the Decomposition ``d``, the desired
    19-vector, the controller's torque (a 7-vector, or a function returning it: evaluated only while beta < 1) and
    the blend ``beta`` (:func:`guard_blend`) at time t (s), plus the opt-in speed brake and the speed barrier
    (:func:`speed_barrier_torque`; a null rate, not resolved by :func:`speed_barrier_for`: off). ``speed_limits``:
    the joint velocity limits (rad/s), or a :class:`JointSpeedLimits` (the barrier's pre-check on).
    ``landing_qdot``: the barrier's speeds of a delayed loop (:func:`landing_joint_speed`). ValueError for a
    non-finite controller torque blended in."""
    free_acceleration = None
    if isinstance(speed_limits, JointSpeedLimits):
        speed_limits, free_acceleration = speed_limits
    if beta == 0.0:
        tau = law_torque() if callable(law_torque) else law_torque
    else:
        tau = transpose_impedance_torque(
            d, DesiredTaskState.unpack(desired), position_stiffness=config.position_stiffness,
            orientation_stiffness=config.orientation_stiffness, position_damping=config.position_damping,
            orientation_damping=config.orientation_damping, joint_damping=config.joint_damping,
            max_force=config.max_force)
        if beta < 1.0:
            law = law_torque() if callable(law_torque) else law_torque
            if not np.isfinite(law).all():
                raise ValueError(f"SingularityGuard: non-finite controller_torque {law} at t={t}")
            tau = (1.0 - beta) * law + beta * tau
    if config.speed_brake_gain > 0.0 and np.any(np.abs(d.qdot) > config.speed_fraction * speed_limits):
        tau = tau + speed_brake_torque(d.qdot, d.M, speed_limits, config.speed_fraction, config.speed_brake_gain)
    if config.speed_barrier_rate:
        tau = speed_barrier_torque(d, tau, speed_limits, config.speed_barrier_fraction, config.speed_barrier_rate,
                                   free_acceleration, landing_qdot)
    return tau


class SingularityGuard(LeafSystem):
    """Blends a controller's joint torque with the Jacobian-transpose fallback near singularities.

    .. pydrake_system::

        name: SingularityGuard
        input_ports:
        - kinematics
        - desired_task_state
        - controller_torque
        output_ports:
        - generalized_force
        - singular_blend

    * ``kinematics`` (abstract): the projector's Decomposition (nominal model at the measured state).
    * ``desired_task_state`` (19): pose, twist and acceleration of E in W (layout in drake_afc.math.task_state).
    * ``controller_torque`` (7): the controller's joint torque (N m), e.g. the projector's generalized_force.
    * ``generalized_force`` (7): (1 - beta) controller_torque + beta tau_guard (N m); exactly controller_torque
      while beta = 0 (the controller's own inputs only are evaluated then).
    * ``singular_blend`` (1): beta (0 away from singularities, 1 inside the region).

    ``config``: a drake_afc.scenario.SingularityGuardConfig (band and gains).
    """

    def __init__(self, config, speed_limits: np.ndarray | JointSpeedLimits):
        super().__init__()
        validated(config)
        if isinstance(speed_limits, JointSpeedLimits):
            self._speed_limits = speed_limits._replace(limits=np.asarray(speed_limits.limits, dtype=float))
        else:
            self._speed_limits = np.asarray(speed_limits, dtype=float)
        self._config = config
        self._kinematics = self.DeclareAbstractInputPort("kinematics", AbstractValue.Make(None))
        self._desired = self.DeclareVectorInputPort("desired_task_state", DESIRED_TASK_STATE_SIZE)
        self._torque = self.DeclareVectorInputPort("controller_torque", 7)
        self.DeclareVectorOutputPort("generalized_force", BasicVector(7), self._calc_generalized_force)
        self.DeclareVectorOutputPort("singular_blend", BasicVector(1), self._calc_blend,
                                     prerequisites_of_calc={self._kinematics.ticket()})

    @property
    def config(self):
        return self._config

    def blend(self, d: Decomposition) -> float:
        return guard_blend(self._config, d.manipulability)

    def _calc_blend(self, context, output):
        output.SetAtIndex(0, self.blend(self._kinematics.Eval(context)))

    def _calc_generalized_force(self, context, output):
        d = self._kinematics.Eval(context)
        output.SetFromVector(guarded_torque(self._config, self._speed_limits, d, self._desired.Eval(context),
                                            lambda: self._torque.Eval(context), context.get_time(), self.blend(d)))
