"""Modification of the nominal trajectory along the contact normal.

The method: docs/method.md, "Stiffness estimation and trajectory adaptation".
"""

from __future__ import annotations

import math
import typing

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Context,
    EventStatus,
    LeafSystem,
    State,
    ValueProducer,
)

from drake_afc.math.compiled_force_loop import TICK_STEPPED, TICK_STIFFNESS_INVALID, pack_force_loop_parameters

# (through compiled_law: its import puts the kernels' compiles under their file locks and drops stale caches)
from drake_afc.math import compiled_law
from drake_afc.math.compiled_law import normal_motion_rates
from drake_afc.math.faults import finite_wrench
from drake_afc.math.force_loop import (
    ForceLoopConfig,
    ForceLoopStep,
    adapt_desired_task_state,
    advance_normal_motion,
    approach_speed_bound_at,
    ideal_normal_position,
    impedance_force,
    normal_components,
    ramped_speed_bound,
    penetration,
    reference_filter_derivatives,
    secant_depth_bound,
    target_impedance_derivatives,
    validate_surface,
)
from drake_afc.math.task_state import (
    CONTACT_WRENCH_SIZE,
    DESIRED_TASK_STATE_SIZE,
    normal_force,
)
from drake_afc.validation import validated

FORCE_LOOP_STATE_SIZE = 5
"""``force_loop_state`` layout: [active (0/1), x_hat* (m), x_c (m), E (m), f (N)]."""


class NormalMotion(typing.NamedTuple):
    """The adaptation's values at one state while active (:meth:`TrajectoryAdaptation.normal_motion`)."""

    x_star: float  # x_hat* (m), paper 33
    force: float | None  # the measured normal force f (N), None without a finite measurement
    state: tuple  # (x_c, xdot_c, E, Edot) (m, m/s, m, m/s)
    rates: tuple  # (xdot_c, xddot_c, Edot, Eddot)
    speed_bound: float  # the filter's speed bound (m/s), inf without one
    target: float  # the filter's target (m): x_hat* or, deeper than the measured contact supports, that depth


class _AdapterValues:
    """The continuous adapter's values at one state (its cache entry; buffers made once per context): the outputs
    and the filter state's time derivative (compiled_force_loop.normal_motion_rates)."""

    def __init__(self):
        self.desired, self.loop_state = np.zeros(DESIRED_TASK_STATE_SIZE), np.zeros(FORCE_LOOP_STATE_SIZE)
        self.rates, self.position, self.status = np.zeros(4), np.zeros(3), 0

    def __deepcopy__(self, memo):  # Drake clones the cache value per context: fresh buffers
        return _AdapterValues()


# What an adapter without kinematics passes for them (the kernel reads them only with velocity limits or the
# measured depth)
_NO_KINEMATICS = (np.zeros(3), np.zeros((7, 6)), np.zeros(7))


class TrajectoryAdaptation:
    """The adaptation of the nominal trajectory as a plain object (no Drake context): what
    the kernels of drake_afc.math.compiled_force_loop compute for :class:`TrajectoryAdapter` at its state and for
    the sampled loop (drake_afc.systems.sampled_loop) at each tick (their parameters: :meth:`tick_parameters`).
    Arguments as TrajectoryAdapter's. The activation state is [active (0/1), t_a (s), |xdot_c(t_a)| (m/s)]."""

    def __init__(self, config: ForceLoopConfig, surface_normal, surface_point, activation_time: float,
                 velocity_limits=None, held_joint: int | None = None, min_abs_z: float = 0.1):
        validated(config)
        self.config = config
        self.normal, p_e = validate_surface(surface_normal, surface_point)
        self.x_e = float(np.dot(self.normal, p_e))
        activation_time = float(activation_time)
        if math.isnan(activation_time):
            raise ValueError("activation_time must be a time in s (or inf), got nan")
        self.activation_time = activation_time
        # Periodic event times k*h are not exact in floating point; accept a check that lands
        # a hair before activation_time.
        self._time_tolerance = 1e-9 * max(1.0, abs(activation_time)) if math.isfinite(activation_time) else 0.0
        self.velocity_limits = None
        if velocity_limits is not None and config.approach_speed_fraction is not None:
            self.velocity_limits = np.asarray(velocity_limits, dtype=float)
            if self.velocity_limits.shape != (7,) or not np.all(self.velocity_limits > 0.0):
                raise ValueError(f"velocity_limits must be 7 values > 0 rad/s, got {velocity_limits!r}")
        self.held_joint = held_joint
        self.min_abs_z = float(min_abs_z)
        self.surface_point = p_e
        # the measured depth needs the tool position: an adaptation of a robot (velocity_limits given) has it
        self.measures_depth = velocity_limits is not None and config.measured_depth_margin is not None

    def tick_parameters(self, step: ForceLoopStep | None = None) -> np.ndarray:
        """The parameter record of the compiled kernels (drake_afc.math.compiled_force_loop): what a sampled loop
        runs for :meth:`tick` and the tick's outputs with the exact steps ``step`` of its tick, and the continuous
        adapter for :meth:`normal_motion` and the outputs (``step`` None)."""
        return pack_force_loop_parameters(
            normal=self.normal, surface_point=self.surface_point, x_e=self.x_e, config=self.config,
            activation_time=self.activation_time, time_tolerance=self._time_tolerance,
            velocity_limits=self.velocity_limits, held_joint=self.held_joint, min_abs_z=self.min_abs_z,
            measures_depth=self.measures_depth, step=step)

    @property
    def needs_kinematics(self) -> bool:
        """Whether the adaptation reads the projector's Decomposition (the speed bound, the measured depth)."""
        return self.velocity_limits is not None or self.measures_depth

    @staticmethod
    def initial_activation() -> np.ndarray:
        return np.array([0.0, np.inf, 0.0])

    def force(self, wrench) -> float | None:
        """The measured normal force f (N), or None without a finite measurement (sensor dropout)."""
        wrench = finite_wrench(wrench)
        return None if wrench is None else normal_force(wrench, self.normal)

    def x_star(self, K_hat: float, t: float) -> float:
        """x_hat* (m) for the estimate K_hat (N/m, finite and > 0, else RuntimeError)."""
        K_hat = float(K_hat)
        if not (math.isfinite(K_hat) and K_hat > 0.0):
            raise RuntimeError(f"TrajectoryAdapter: stiffness_estimate must be finite and > 0, got {K_hat} "
                               f"at t = {t} s")
        return ideal_normal_position(self.x_e, self.config.desired_force, K_hat)

    def target(self, x_star: float, f: float | None, d) -> float:
        """The filter's target (m along n): x_hat* (paper 33), or the depth that the measured contact supports
        where x_hat* lies deeper (``measured_depth_margin``, :func:`drake_afc.math.force_loop.secant_depth_bound`
        at the tool position of the Decomposition ``d`` and the measured normal force f, N or None)."""
        cfg = self.config
        if not (self.measures_depth and f is not None and f > cfg.contact_threshold):
            return x_star  # no measurement of the contact (secant_depth_bound would say nothing)
        depth = secant_depth_bound(f, penetration(d.position, self.surface_point, self.normal), cfg.desired_force,
                                   cfg.measured_depth_margin, cfg.contact_threshold)
        return min(x_star, self.x_e + depth)

    def speed_bound(self, d, t: float, t_a: float, initial_speed: float) -> float:
        """The ramped speed bound (m/s) at time t (s) and the Decomposition ``d`` for an activation at t_a (s) at
        ``initial_speed`` (m/s); inf without velocity limits."""
        if self.velocity_limits is None:
            return math.inf
        cfg = self.config
        full = approach_speed_bound_at(d.J_bar, d.Z, self.normal, self.velocity_limits, cfg.approach_speed_fraction,
                                       self.held_joint, self.min_abs_z, cfg.approach_held_joint_speed)
        return ramped_speed_bound(full, initial_speed, t - t_a, cfg.approach_ramp_time)

    def normal_motion(self, filter_state, activation, x_star: float, f: float | None, d, t: float) -> NormalMotion:
        """The values while active at the filter state [x_c, xdot_c, E, Edot] and ``activation``, for x_hat* (m,
        :meth:`x_star`) and the measured normal force f (N, :meth:`force`; None: no measurement)."""
        cfg = self.config
        x_c, xdot_c, E, Edot = filter_state.tolist()
        bound = math.inf
        if self.velocity_limits is not None and activation[0] > 0.5:
            bound = self.speed_bound(d, t, float(activation[1]), float(activation[2]))
        target = self.target(x_star, f, d)
        _, xddot_c = reference_filter_derivatives(x_c, xdot_c, target, cfg.filter_frequency, bound)
        _, Eddot = target_impedance_derivatives(E, Edot, cfg.desired_force, impedance_force(f, cfg.desired_force),
                                                cfg.target_inertia, cfg.target_damping, cfg.target_stiffness)
        return NormalMotion(x_star, f, (x_c, xdot_c, E, Edot), (xdot_c, xddot_c, Edot, Eddot), bound, target)

    def activation_at(self, f: float | None, nominal, t: float) -> tuple[float, float, float] | None:
        """(t, n^T p_d0(t), n^T pdot_d0(t)) if an inactive loop activates at this check (f > f_on, f the measured
        normal force in N or None without a measurement, or t >= activation_time), else None."""
        by_force = f is not None and f > self.config.contact_threshold  # no measurement: no switch
        by_time = t >= self.activation_time - self._time_tolerance
        if not (by_force or by_time):
            return None
        x0, xdot0, _ = normal_components(nominal, self.normal)
        return t, x0, xdot0

    def desired_task_state(self, nominal, motion: NormalMotion | None) -> np.ndarray:
        """The ``desired_task_state`` output: ``nominal`` (inactive: ``motion`` None) or its normal part replaced."""
        if motion is None:
            return np.array(nominal, dtype=float)
        (x_c, xdot_c, E, Edot), (_, xddot_c, _, Eddot) = motion.state, motion.rates
        return adapt_desired_task_state(nominal, self.normal, x_c + E, xdot_c + Edot, xddot_c + Eddot)

    def force_loop_state(self, active: bool, filter_state, nominal, x_star: float, f: float | None) -> np.ndarray:
        """The ``force_loop_state`` output [active, x_hat*, x_c, E, f] (f NaN without a measurement)."""
        f = math.nan if f is None else f  # logged as is: NaN while there is no measurement
        if active:
            return np.array([1.0, x_star, filter_state[0], filter_state[2], f])
        x0, _, _ = normal_components(nominal, self.normal)
        return np.array([0.0, x_star, x0, 0.0, f])

    def tick(self, filter_state, activation, nominal, x_star: float, f: float | None, d, t: float,
             step: ForceLoopStep, motion: NormalMotion | None = None):
        """One tick of the sampled adaptation: (filter state, activation state) after it, or None if nothing
        changes (inactive and not activating). The reference of the compiled tick a sampled loop runs
        (drake_afc.math.compiled_force_loop.force_loop_tick, tests/test_compiled_force_loop.py). ``x_star`` and
        ``f`` as for :meth:`normal_motion`; ``motion``: its result at this tick when active (what the outputs
        computed), else computed here."""
        if activation[0] > 0.5:
            if motion is None:
                motion = self.normal_motion(filter_state, activation, x_star, f, d, t)
            state, bound, target = motion.state, motion.speed_bound, motion.target
            activation_next = activation
        else:
            start = self.activation_at(f, nominal, t)
            if start is None:
                return None
            t_a, x0, xdot0 = start
            state, initial_speed = (x0, xdot0, 0.0, 0.0), abs(xdot0)
            activation_next = np.array([1.0, t_a, initial_speed])
            bound = self.speed_bound(d, t, t_a, initial_speed)
            target = self.target(x_star, f, d)
        cfg = self.config
        return (advance_normal_motion(state, target, impedance_force(f, cfg.desired_force), bound, cfg, step),
                activation_next)


class TrajectoryAdapter(LeafSystem):
    r"""Replaces the normal component of the nominal plan by x_d = x_c + E once the force loop is active.

    .. pydrake_system::

        name: TrajectoryAdapter
        input_ports:
        - nominal_task_state
        - stiffness_estimate
        - contact_wrench
        - kinematics
        output_ports:
        - desired_task_state
        - force_loop_state

    Inputs:

    - ``nominal_task_state`` (19, ``desired_task_state`` layout of :mod:`drake_afc.math.task_state`):
      the nominal plan p_d0, quat_d, pdot_d0, w_d, pddot_d0, wdot_d of E in W;
    - ``stiffness_estimate`` (1): K_hat_e (N/m), e.g. from StiffnessEstimator (must be > 0);
    - ``contact_wrench`` (6): wrench of the environment on the robot at E, W, [force (N); moment (N m)];
      only f = -n^T force is used. A non-finite wrench (sensor dropout) is "no measurement": it never
      triggers the activation, and while active the impedance is driven by f = F_d (no force error,
      :func:`drake_afc.math.force_loop.impedance_force`), so E relaxes and x_d tends to x_hat*.
    - ``kinematics`` (abstract :class:`drake_afc.math.decomposition.Decomposition`, the projector's), declared
      only with ``velocity_limits``: Jbar and Z at the current state, for the speed bound below.

    Continuous state (4): [x_c (m), xdot_c (m/s), E (m), Edot (m/s)], all along n. Once active,

        x_hat* = x_e + F_d / K_hat_e                                  (paper 33), x_e = n^T p_e
        xddot_c = omega_f^2 (x_hat* - x_c) - 2 omega_f xdot_c        (critically damped filter)
                  (its speed command clipped to the approach speed bound, see below)
        M_m Eddot + B_m Edot + K_m E = F_d - f                        (paper 39)

    and before activation all derivatives are zero.

    Approach speed bound (with ``velocity_limits`` and ``config.approach_speed_fraction``): the filter moves x_c
    at most at the speed along n at which no joint asks more than that fraction of its limit, the null task's
    ``held_joint`` kept still (:func:`drake_afc.math.force_loop.approach_speed_bound_at`), evaluated at every state;
    the bound ramps up from the activation speed over ``config.approach_ramp_time``. Without
    ``velocity_limits`` (a standalone adapter that knows no robot) the filter is the linear one.

    Activation (7.5) is checked by a periodic unrestricted update of period ``check_period``
    (first check at t = 0): at the first check where f > f_on or t >= ``activation_time``, it
    latches the discrete state [active, t_a] = [1, t] and initialises the continuous state
    bumplessly, x_c = n^T p_d0(t_a), xdot_c = n^T pdot_d0(t_a), E = Edot = 0. It never
    deactivates. With ``config.enabled == False`` the event is not declared (pass-through).

    A sampled loop (scenario ``control_period``) runs the same adaptation once per tick inside
    drake_afc.systems.sampled_loop, stepped exactly for the inputs held over the tick
    (:meth:`TrajectoryAdaptation.tick`); this system is the continuous one. Both compute with the kernels of
    drake_afc.math.compiled_force_loop (here ``normal_motion_rates``, once per state for the derivatives and both
    outputs), whose reference TrajectoryAdaptation's methods are.

    Outputs:

    - ``desired_task_state`` (19): before activation, the nominal input unchanged; after, the
      nominal with the normal components of p, pdot, pddot replaced (paper 40) by x_d = x_c + E,
      xdot_d = xdot_c + Edot, xddot_d = xddot_c + Eddot. Tangential components and the whole
      rotational part are the nominal ones. Position and velocity are continuous across the
      activation; the acceleration is not (it jumps to the filter's xddot_c + Eddot).
      Direct feedthrough from all three inputs (xddot_c uses K_hat_e, Eddot uses f).
    - ``force_loop_state`` (5): [active, x_hat*, x_c, E, f] for logging (f NaN without a measurement). Before activation
      x_c is reported as n^T p_d0 (the value it would be initialised to) and E as 0.

    Args:
        config: the force-loop parameters (validated here).
        surface_normal: unit normal n pointing INTO the environment (W).
        surface_point: a point p_e (m, W) of the plane on which E lies at first touch.
        activation_time: t_c (s); the loop activates at the latest at the first check at or
            after it. ``math.inf`` means "on contact only".
        check_period: period (s) of the activation check.
        velocity_limits: the robot's joint velocity limits (rad/s, 7); with them the ``kinematics`` input is
            declared and the approach speed is bounded.
        held_joint: the joint index the controller's null task holds still (N2: 1), or None.
        min_abs_z: the controller's N2 threshold on |Z_j| (its damped division below it).
    """

    def __init__(self, config: ForceLoopConfig, surface_normal, surface_point,
                 activation_time: float, check_period: float = 1e-3, velocity_limits=None,
                 held_joint: int | None = None, min_abs_z: float = 0.1):
        super().__init__()
        self._adaptation = TrajectoryAdaptation(config, surface_normal, surface_point, activation_time,
                                                velocity_limits, held_joint, min_abs_z)
        self._config = config
        compiled_law.ensure_adapter_compiled()  # (a no-op after a continuous run's compile_kernels)
        check_period = float(check_period)
        if not (math.isfinite(check_period) and check_period > 0.0):
            raise ValueError(f"check_period must be finite and > 0, got {check_period}")

        self._nominal_port = self.DeclareVectorInputPort("nominal_task_state",
                                                         DESIRED_TASK_STATE_SIZE)
        self._stiffness_port = self.DeclareVectorInputPort("stiffness_estimate", 1)
        self._wrench_port = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        if self._adaptation.needs_kinematics:
            self._kinematics_port = self.DeclareAbstractInputPort("kinematics", AbstractValue.Make(None))

        self.DeclareContinuousState(4)
        self._activation_index = self.DeclareDiscreteState(TrajectoryAdaptation.initial_activation())

        if config.enabled:
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                period_sec=check_period, offset_sec=0.0, update=self._check_activation)
            # Same handler as a forced event, so tests and tools can trigger one check.
            self.DeclareForcedUnrestrictedUpdateEvent(self._check_activation)

        prerequisites = {
            self.input_port_ticket(self._nominal_port.get_index()),
            self.input_port_ticket(self._stiffness_port.get_index()),
            self.input_port_ticket(self._wrench_port.get_index()),
            self.xc_ticket(),
            self.discrete_state_ticket(self._activation_index),
        }
        if self._adaptation.needs_kinematics:
            # the speed bound reads the kinematics, and its ramp the time
            prerequisites |= {self.input_port_ticket(self._kinematics_port.get_index()), self.time_ticket()}
        # The adaptation's values once per state (one compiled call): the derivatives and both outputs read them.
        self._parameters = self._adaptation.tick_parameters()  # (compile_kernels compiles the kernel)
        self._motion_cache = self.DeclareCacheEntry(
            "normal_motion", ValueProducer(allocate=AbstractValue.Make(_AdapterValues()).Clone,
                                           calc=self._calc_normal_motion),
            prerequisites_of_calc=prerequisites)
        self._desired_port = self.DeclareVectorOutputPort(
            "desired_task_state", DESIRED_TASK_STATE_SIZE,
            lambda context, output: output.SetFromVector(self._motion_cache.Eval(context).desired),
            prerequisites_of_calc={self._motion_cache.ticket()})
        self._force_loop_state_port = self.DeclareVectorOutputPort(
            "force_loop_state", FORCE_LOOP_STATE_SIZE,
            lambda context, output: output.SetFromVector(self._motion_cache.Eval(context).loop_state),
            prerequisites_of_calc={self._motion_cache.ticket()})

    @property
    def config(self) -> ForceLoopConfig:
        return self._config

    @property
    def adaptation(self) -> TrajectoryAdaptation:
        """The adaptation as a plain object (what the sampled loop runs)."""
        return self._adaptation

    @property
    def x_e(self) -> float:
        """n^T p_e (m)."""
        return self._adaptation.x_e

    # Context helpers ----------------------------------------------------------------------
    def is_active(self, context: Context) -> bool:
        return bool(context.get_discrete_state(self._activation_index).GetAtIndex(0) > 0.5)

    def get_activation_time(self, context: Context) -> float:
        """t_a (s), inf while inactive."""
        return float(context.get_discrete_state(self._activation_index).GetAtIndex(1))

    def approach_speed_bound(self, context: Context) -> float:
        """The filter's speed bound (m/s) now: inf without velocity limits or before the activation."""
        if not self._adaptation.needs_kinematics or not self.is_active(context):
            return math.inf
        _, t_a, initial_speed = context.get_discrete_state(self._activation_index).CopyToVector()
        return self._adaptation.speed_bound(self._kinematics_port.Eval(context), context.get_time(), t_a,
                                            initial_speed)

    # Internals ----------------------------------------------------------------------------
    def _calc_normal_motion(self, context: Context, value) -> None:
        values = value.get_mutable_value()
        if self._adaptation.needs_kinematics:
            d = self._kinematics_port.Eval(context)
            values.position[:] = d.position  # one argument type for the kernel, whichever the pose's layout
            position, J_bar, Z = values.position, np.ascontiguousarray(d.J_bar), np.ascontiguousarray(d.Z)
        else:
            position, J_bar, Z = _NO_KINEMATICS
        K_hat = self._stiffness_port.Eval(context)[0]
        values.status = normal_motion_rates(
            context.get_time(), context.get_continuous_state_vector().CopyToVector(),
            context.get_discrete_state(self._activation_index).get_value(), K_hat, self._wrench_port.Eval(context),
            self._nominal_port.Eval(context), position, J_bar, Z, self._parameters, values.desired, values.loop_state,
            values.rates)
        if values.status == TICK_STIFFNESS_INVALID:
            self._adaptation.x_star(K_hat, context.get_time())  # raises the RuntimeError naming it

    def _check_activation(self, context: Context, state: State):
        if self.is_active(context):
            return EventStatus.DidNothing()
        activation = self._adaptation.activation_at(self._adaptation.force(self._wrench_port.Eval(context)),
                                                    self._nominal_port.Eval(context), context.get_time())
        if activation is None:
            return EventStatus.DidNothing()
        t, x0, xdot0 = activation
        state.get_mutable_discrete_state(self._activation_index).SetFromVector([1.0, t, abs(xdot0)])
        state.get_mutable_continuous_state().SetFromVector([x0, xdot0, 0.0, 0.0])
        return EventStatus.Succeeded()

    def DoCalcTimeDerivatives(self, context: Context, derivatives) -> None:
        if not self.is_active(context):
            derivatives.get_mutable_vector().SetZero()
            return
        values = self._motion_cache.Eval(context)
        assert values.status == TICK_STEPPED
        derivatives.get_mutable_vector().SetFromVector(values.rates)
