"""Modification of the nominal trajectory along the contact normal.

The method: docs/method.md, "Stiffness estimation and trajectory adaptation".
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Context,
    EventStatus,
    LeafSystem,
    State,
    ValueProducer,
)

from drake_afc.math.faults import finite_wrench
from drake_afc.math.force_loop import (
    ForceLoopConfig,
    adapt_desired_task_state,
    advance_normal_motion,
    approach_speed_bound,
    force_loop_step,
    ideal_normal_position,
    impedance_force,
    joint_rates_along_normal,
    normal_components,
    ramped_speed_bound,
    reference_filter_derivatives,
    target_impedance_derivatives,
    validate_surface,
)
from drake_afc.math.task_state import (
    CONTACT_WRENCH_SIZE,
    DESIRED_TASK_STATE_SIZE,
    normal_force,
)

FORCE_LOOP_STATE_SIZE = 5
"""``force_loop_state`` layout: [active (0/1), x_hat* (m), x_c (m), E (m), f (N)]."""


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

    Continuous state (4): [x_c (m), xdot_c (m/s), E (m), Edot (m/s)], all along n (discrete with
    ``sample_period``, see below). Once active,

        x_hat* = x_e + F_d / K_hat_e                                  (paper 33), x_e = n^T p_e
        xddot_c = omega_f^2 (x_hat* - x_c) - 2 omega_f xdot_c        (critically damped filter)
                  (its speed command clipped to the approach speed bound, see below)
        M_m Eddot + B_m Edot + K_m E = F_d - f                        (paper 39)

    and before activation all derivatives are zero.

    Approach speed bound (with ``velocity_limits`` and ``config.approach_speed_fraction``): the filter moves x_c
    at most at the speed along n at which no joint asks more than that fraction of its limit, the null task's
    ``held_joint`` kept still (:func:`drake_afc.force_loop.approach_speed_bound`), evaluated at every state;
    the bound ramps up from the activation speed over ``config.approach_ramp_time``. Without
    ``velocity_limits`` (a standalone adapter that knows no robot) the filter is the linear one.

    Activation (7.5) is checked by a periodic unrestricted update of period ``check_period``
    (first check at t = 0): at the first check where f > f_on or t >= ``activation_time``, it
    latches the discrete state [active, t_a] = [1, t] and initialises the continuous state
    bumplessly, x_c = n^T p_d0(t_a), xdot_c = n^T pdot_d0(t_a), E = Edot = 0. It never
    deactivates. With ``config.enabled == False`` the event is not declared (pass-through).

    Sampled (``sample_period`` h, s, a sampled controller's tick): the four filter values are a discrete state
    instead, advanced once per tick (offset 0, like every tick of the loop) by a periodic discrete update that also
    checks the activation (``check_period`` is then h): x_hat*, f and the speed bound are held over the tick and
    the filter and the impedance are stepped exactly for that held input
    (:func:`drake_afc.math.force_loop.advance_normal_motion`); at the activating tick the state is initialised as
    above and stepped once. The outputs are the same functions of that state, so between ticks the adapter is
    never evaluated (no continuous state, no time derivatives).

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
        sample_period: the tick (s, > 0) of a sampled force loop (discrete state, see above), or None: continuous.
    """

    def __init__(self, config: ForceLoopConfig, surface_normal, surface_point,
                 activation_time: float, check_period: float = 1e-3, velocity_limits=None,
                 held_joint: int | None = None, min_abs_z: float = 0.1, sample_period: float | None = None):
        super().__init__()
        config.validate()
        self._config = config
        self._n, p_e = validate_surface(surface_normal, surface_point)
        self._x_e = float(np.dot(self._n, p_e))
        activation_time = float(activation_time)
        if math.isnan(activation_time):
            raise ValueError("activation_time must be a time in s (or inf), got nan")
        if sample_period is not None:
            sample_period = float(sample_period)
            if not (math.isfinite(sample_period) and sample_period > 0.0):
                raise ValueError(f"sample_period must be finite and > 0 s or None, got {sample_period}")
            check_period = sample_period  # one tick: the activation check is part of it
        self._sample_period = sample_period
        check_period = float(check_period)
        if not (math.isfinite(check_period) and check_period > 0.0):
            raise ValueError(f"check_period must be finite and > 0, got {check_period}")
        self._activation_time = activation_time
        # Periodic event times k*h are not exact in floating point; accept a check that lands
        # a hair before activation_time.
        self._time_tolerance = 1e-9 * max(1.0, abs(activation_time)) if math.isfinite(
            activation_time) else 0.0

        self._nominal_port = self.DeclareVectorInputPort("nominal_task_state",
                                                         DESIRED_TASK_STATE_SIZE)
        self._stiffness_port = self.DeclareVectorInputPort("stiffness_estimate", 1)
        self._wrench_port = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)

        self._velocity_limits = None
        if velocity_limits is not None and config.approach_speed_fraction is not None:
            self._velocity_limits = np.asarray(velocity_limits, dtype=float)
            if self._velocity_limits.shape != (7,) or not np.all(self._velocity_limits > 0.0):
                raise ValueError(f"velocity_limits must be 7 values > 0 rad/s, got {velocity_limits!r}")
            self._kinematics_port = self.DeclareAbstractInputPort("kinematics", AbstractValue.Make(None))
        self._held_joint = held_joint
        self._min_abs_z = float(min_abs_z)

        if sample_period is None:
            self.DeclareContinuousState(4)
            filter_ticket = self.xc_ticket()
        else:
            self._filter_index = self.DeclareDiscreteState(4)
            self._step = force_loop_step(config, sample_period)
            filter_ticket = self.discrete_state_ticket(self._filter_index)
        # [active (0/1), t_a (s), |xdot_c(t_a)| (m/s): where the speed bound's ramp starts]
        self._activation_index = self.DeclareDiscreteState(np.array([0.0, np.inf, 0.0]))

        if config.enabled and sample_period is not None:
            # A discrete update, so that the controller's tick at the same time reads the state before it
            # (an unrestricted update would be applied first).
            self.DeclarePeriodicDiscreteUpdateEvent(period_sec=sample_period, offset_sec=0.0, update=self._tick)
        elif config.enabled:
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                period_sec=check_period, offset_sec=0.0, update=self._check_activation)
        if config.enabled:
            # Same handler as a forced event, so tests and tools can trigger one check.
            self.DeclareForcedUnrestrictedUpdateEvent(self._check_activation)

        prerequisites = {
            self.input_port_ticket(self._nominal_port.get_index()),
            self.input_port_ticket(self._stiffness_port.get_index()),
            self.input_port_ticket(self._wrench_port.get_index()),
            filter_ticket,
            self.discrete_state_ticket(self._activation_index),
        }
        if self._velocity_limits is not None:
            # the speed bound reads the kinematics, and its ramp the time
            prerequisites |= {self.input_port_ticket(self._kinematics_port.get_index()), self.time_ticket()}
        # The normal motion once per state: the derivatives and the desired_task_state output both need it.
        self._motion_cache = self.DeclareCacheEntry(
            "normal_motion", ValueProducer(allocate=AbstractValue.Make(None).Clone, calc=self._calc_normal_motion),
            prerequisites_of_calc=prerequisites)
        self._desired_port = self.DeclareVectorOutputPort(
            "desired_task_state", DESIRED_TASK_STATE_SIZE, self._calc_desired_task_state,
            prerequisites_of_calc=prerequisites)
        self._force_loop_state_port = self.DeclareVectorOutputPort(
            "force_loop_state", FORCE_LOOP_STATE_SIZE, self._calc_force_loop_state,
            prerequisites_of_calc=prerequisites)

    @property
    def config(self) -> ForceLoopConfig:
        return self._config

    @property
    def sample_period(self) -> float | None:
        """The tick (s) of a sampled adapter (discrete filter state), or None (continuous)."""
        return self._sample_period

    @property
    def x_e(self) -> float:
        """n^T p_e (m)."""
        return self._x_e

    # Context helpers ----------------------------------------------------------------------
    def is_active(self, context: Context) -> bool:
        return bool(context.get_discrete_state(self._activation_index).GetAtIndex(0) > 0.5)

    def get_activation_time(self, context: Context) -> float:
        """t_a (s), inf while inactive."""
        return float(context.get_discrete_state(self._activation_index).GetAtIndex(1))

    # Internals ----------------------------------------------------------------------------
    def _force(self, context: Context) -> float | None:
        """The measured normal force f (N), or None without a finite measurement (sensor dropout)."""
        wrench = finite_wrench(self._wrench_port.Eval(context))
        return None if wrench is None else normal_force(wrench, self._n)

    def _x_star(self, context: Context) -> float:
        K_hat = float(self._stiffness_port.Eval(context)[0])
        if not (math.isfinite(K_hat) and K_hat > 0.0):
            raise RuntimeError(
                f"TrajectoryAdapter: stiffness_estimate must be finite and > 0, got {K_hat} "
                f"at t = {context.get_time()} s")
        return ideal_normal_position(self._x_e, self._config.desired_force, K_hat)

    def approach_speed_bound(self, context: Context) -> float:
        """The filter's speed bound (m/s) now: inf without velocity limits or before the activation."""
        if self._velocity_limits is None or not self.is_active(context):
            return math.inf
        _, t_a, initial_speed = context.get_discrete_state(self._activation_index).CopyToVector()
        return self._speed_bound(context, t_a, initial_speed)

    def _speed_bound(self, context: Context, t_a: float, initial_speed: float) -> float:
        """The ramped speed bound (m/s) at ``context`` for an activation at t_a (s) at ``initial_speed`` (m/s)."""
        d = self._kinematics_port.Eval(context)
        rates = joint_rates_along_normal(d.J_bar, d.Z, self._n, self._held_joint, self._min_abs_z)
        full = approach_speed_bound(rates, self._velocity_limits, self._config.approach_speed_fraction)
        return ramped_speed_bound(full, initial_speed, context.get_time() - t_a, self._config.approach_ramp_time)

    def _filter_state(self, context: Context) -> np.ndarray:
        """[x_c, xdot_c, E, Edot] (continuous state, or discrete when sampled)."""
        if self._sample_period is None:
            return context.get_continuous_state_vector().CopyToVector()
        return context.get_discrete_state(self._filter_index).CopyToVector()

    def _normal_motion(self, context: Context):
        """(x_star, f, [x_c, xdot_c, E, Edot], [xdot_c, xddot_c, Edot, Eddot], speed bound) while active
        (cached)."""
        return self._motion_cache.Eval(context)

    def _calc_normal_motion(self, context: Context, value) -> None:
        cfg = self._config
        x_c, xdot_c, E, Edot = self._filter_state(context)
        x_star = self._x_star(context)
        f = self._force(context)
        bound = self.approach_speed_bound(context)
        _, xddot_c = reference_filter_derivatives(x_c, xdot_c, x_star, cfg.filter_frequency, bound)
        _, Eddot = target_impedance_derivatives(E, Edot, cfg.desired_force,
                                                impedance_force(f, cfg.desired_force), cfg.target_inertia,
                                                cfg.target_damping, cfg.target_stiffness)
        value.set_value((x_star, f, (x_c, xdot_c, E, Edot), (xdot_c, xddot_c, Edot, Eddot), bound))

    def _activation(self, context: Context) -> tuple[float, float, float] | None:
        """(t, n^T p_d0(t), n^T pdot_d0(t)) if the loop activates at this check (inactive, and f > f_on or
        t >= activation_time), else None."""
        if self.is_active(context):
            return None
        t = context.get_time()
        f = self._force(context)
        by_force = f is not None and f > self._config.contact_threshold  # no measurement: no switch
        by_time = t >= self._activation_time - self._time_tolerance
        if not (by_force or by_time):
            return None
        x0, xdot0, _ = normal_components(self._nominal_port.Eval(context), self._n)
        return t, x0, xdot0

    def _check_activation(self, context: Context, state: State):
        activation = self._activation(context)
        if activation is None:
            return EventStatus.DidNothing()
        t, x0, xdot0 = activation
        state.get_mutable_discrete_state(self._activation_index).SetFromVector([1.0, t, abs(xdot0)])
        if self._sample_period is None:
            state.get_mutable_continuous_state().SetFromVector([x0, xdot0, 0.0, 0.0])
        else:
            state.get_mutable_discrete_state(self._filter_index).SetFromVector([x0, xdot0, 0.0, 0.0])
        return EventStatus.Succeeded()

    def _tick(self, context: Context, discrete_state) -> EventStatus:
        """The sampled loop's tick: the activation check, then (active) one step of the filter and the impedance."""
        if self.is_active(context):
            # what the outputs computed at this tick (the same context): no second evaluation
            x_star, f, state, _, bound = self._normal_motion(context)
        else:
            activation = self._activation(context)
            if activation is None:
                return EventStatus.DidNothing()
            t_a, x0, xdot0 = activation
            state, initial_speed = (x0, xdot0, 0.0, 0.0), abs(xdot0)
            discrete_state.get_mutable_vector(self._activation_index).SetFromVector([1.0, t_a, initial_speed])
            x_star, f = self._x_star(context), self._force(context)
            bound = math.inf if self._velocity_limits is None else self._speed_bound(context, t_a, initial_speed)
        cfg = self._config
        discrete_state.get_mutable_vector(self._filter_index).SetFromVector(advance_normal_motion(
            state, x_star, impedance_force(f, cfg.desired_force), bound, cfg, self._step))
        return EventStatus.Succeeded()

    def DoCalcTimeDerivatives(self, context: Context, derivatives) -> None:
        if self._sample_period is not None:
            return  # no continuous state
        if not self.is_active(context):
            derivatives.get_mutable_vector().SetZero()
            return
        derivatives.get_mutable_vector().SetFromVector(self._normal_motion(context)[3])

    def _calc_desired_task_state(self, context: Context, output) -> None:
        nominal = self._nominal_port.Eval(context)
        if not self.is_active(context):
            output.SetFromVector(nominal)
            return
        _, _, (x_c, xdot_c, E, Edot), (_, xddot_c, _, Eddot), _ = self._normal_motion(context)
        output.SetFromVector(adapt_desired_task_state(
            nominal, self._n, x_c + E, xdot_c + Edot, xddot_c + Eddot))

    def _calc_force_loop_state(self, context: Context, output) -> None:
        x_star = self._x_star(context)
        f = self._force(context)
        f = math.nan if f is None else f  # logged as is: NaN while there is no measurement
        if self.is_active(context):
            x_c, _, E, _ = self._filter_state(context)
            output.SetFromVector([1.0, x_star, x_c, E, f])
        else:
            x0, _, _ = normal_components(self._nominal_port.Eval(context), self._n)
            output.SetFromVector([0.0, x_star, x0, 0.0, f])
