"""SampledLoop: a sampled task-space controller's whole tick as one LeafSystem (scenario ``control_period``).

A real robot's controller runs once per period h: it reads the joint encoders and the force sensor, computes one
torque and holds it until the next tick. This system is that controller, for the task-space controllers of the
project (AdaptiveFuzzy, Oracle, ReferenceImpedance) with the force loop and the singularity guard:

    station.state ──────────┐
    station.contact_wrench ─┼─► SampledLoop ──actuation (held)──► station.actuation
    nominal_task_state ─────┘

Everything a tick computes happens in one periodic discrete update (period h, offset 0), read from one cache
entry ("tick"): the decomposition of the nominal model at the measured state (the projector's
:meth:`~drake_afc.systems.projector.TaskNullSpaceProjector.compute_at`; the law's null-space rates query the model
at two displaced configurations too), the wrench filter (stepped at the tick,
drake_afc.math.wrench_filter), the trajectory adaptation (:class:`~drake_afc.systems.trajectory_adapter.
TrajectoryAdaptation`'s tick, compiled: drake_afc.math.compiled_force_loop), the law
(:class:`~drake_afc.systems.fuzzy_adaptive_controller.FuzzyAdaptiveLaw`,
:class:`~drake_afc.systems.oracle_controller.OracleLaw` or :class:`~drake_afc.systems.reference_controller.
ReferenceImpedanceLaw`), the projection to joint torques, the guard (drake_afc.systems.singularity_guard.
guarded_torque), then the next states: the weights' normalised step, N2's hold target, the adaptation's exact
step and the stiffness estimate (:class:`~drake_afc.systems.stiffness_estimator.StiffnessEstimation`, at the first
tick of each update period T_u). These are the same objects the continuous diagram's separate LeafSystems wrap,
so the sampled loop computes what they compute, held over each tick.

Timing (as a real controller's): the torque commanded over [t_k, t_k + h) is computed from the state at t_k and
the sensor's sample it holds then; it is the ``actuation`` output, a state of this system (so the plant's
integrator never calls into Python between ticks). The diagnostic outputs are computed from the same cache: a
logger published at a tick (before the tick's update) reads the tick's own computation.

Ports:

* ``state`` (14): [q (rad); qdot (rad/s)] of the arm; ``contact_wrench`` (6): the sensor's wrench on the robot at
  the tool point E, W, [N; N m] (NaN during a dropout); ``nominal_task_state`` (19): the plan
  (drake_afc.math.task_state layout).
* ``actuation`` (7, N m): the held joint torque. ``desired_task_state`` (19), ``task_pose`` (7), ``task_velocity``
  (6), ``null_velocity`` (1), ``manipulability`` (1), ``task_force`` (7) and, with their parts, ``singular_blend``
  (1), ``hold_offset`` (1, rad), ``force_loop_state`` (5), ``stiffness_estimate`` (1, N/m), ``stability_bound``
  (1, m^-2), ``estimator_status`` (3), ``measurement_status`` (2): as the continuous diagram's systems of the same
  names; ``record``: all of them in one vector, for one logger (:attr:`SampledLoop.record_layout`).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem, ValueProducer

from drake_afc.math import compiled_law
from drake_afc.math.compiled_force_loop import TICK_STEPPED, TICK_STIFFNESS_INVALID, force_loop_tick
from drake_afc.math.delayed_tick import inflight_weights
from drake_afc.math.finite import all_finite
from drake_afc.math.force_loop import force_loop_step
from drake_afc.math.task_state import (
    CONTACT_WRENCH_SIZE,
    DESIRED_TASK_STATE_SIZE,
    TASK_POSE_SIZE,
    quaternion_wxyz_from_rotation,
)
from drake_afc.math.wrench_filter import filter_gain, filtered_sample
from drake_afc.systems.fuzzy_adaptive_controller import FuzzyAdaptiveLaw, LawValue
from drake_afc.systems.oracle_controller import OracleLaw
from drake_afc.systems.reference_controller import ReferenceImpedanceLaw
from drake_afc.systems.singularity_guard import guard_blend, guarded_torque, landing_joint_speed
from drake_afc.systems.stiffness_estimator import ESTIMATOR_GROUPS, StiffnessEstimation
from drake_afc.systems.trajectory_adapter import FORCE_LOOP_STATE_SIZE, TrajectoryAdaptation

__all__ = ["SampledLoop"]

_UPDATE_TOLERANCE = 1e-9  # of an update period: a tick an ulp before k T_u is the tick at k T_u


class _Tick:
    """The cache value: what one tick computes at a context (buffers made once per context). The signals the
    ``record`` output carries are views of one vector, so that the tick writes them where the record reads them."""

    def __init__(self, law_workspace, record_layout: dict, record_size: int, weights_size: int):
        self._layout, self._size, self._weights_size = record_layout, record_size, weights_size
        self.law = LawValue(law_workspace)  # the Theorem-1 law's workspace (drake_afc.systems.law_backends)
        # [Theta; delta_hat] of the tick, copied from the memory state: Drake's view of a state is read-only, and a
        # read-only array is another argument type to numba, whose kernels are compiled for writable ones (a second
        # version of law_step would be compiled on the first run, ~3 s)
        self.weights = np.zeros(weights_size)
        self.d = None  # the Decomposition
        self.measured_wrench = None  # the sensor's sample the tick read (read only)
        self.record = np.zeros(record_size)
        view = {name: self.record[part] for name, part in record_layout.items()}
        self.desired = view["desired_task_state"]
        self.task_force = view["task_force"]
        self.force_loop_state = view.get("force_loop_state", np.zeros(FORCE_LOOP_STATE_SIZE))
        self._pose = view["task_pose"]
        self.wrench = np.zeros(CONTACT_WRENCH_SIZE)  # what the law's -F_ext feed-forward reads (filtered)
        self.hold_rate = 0.0  # rad/s
        self.torque = np.zeros(7)
        self.blend = 0.0
        # the force loop's next states, written by the tick (force_loop_tick) when ``stepped``, and its tool position
        self.filter_next, self.activation_next, self.stepped = np.zeros(4), np.zeros(3), False
        self.position = np.zeros(3)
        self.pose_ready = False

    def pose(self) -> np.ndarray:
        """[p (m); quaternion wxyz] of the tool at the tick, computed when first asked for (the loggers), not at
        every tick."""
        if not self.pose_ready:
            self._pose[:3] = self.d.position
            self._pose[3:] = quaternion_wxyz_from_rotation(self.d.rotation)
            self.pose_ready = True
        return self._pose

    def __deepcopy__(self, memo):  # Drake clones the cache value per context: fresh buffers
        workspace = self.law.get_value()
        return _Tick(workspace.__deepcopy__(memo) if hasattr(workspace, "__deepcopy__") else None, self._layout,
                     self._size, self._weights_size)


class SampledLoop(LeafSystem):
    """The sampled controller's tick (module docstring).

    .. pydrake_system::

        name: SampledLoop
        input_ports:
        - state
        - contact_wrench
        - nominal_task_state
        output_ports:
        - actuation
        - desired_task_state
        - task_pose
        - task_velocity
        - null_velocity
        - manipulability
        - task_force
        - singular_blend
        - hold_offset
        - force_loop_state
        - stiffness_estimate
        - stability_bound
        - estimator_status
        - measurement_status
        - record

    ``singular_blend`` exists with a guard, ``hold_offset`` with N2's moving hold target, ``force_loop_state`` and
    the estimator's four with the force loop; ``record`` carries every diagnostic output's signal in one vector
    (:attr:`record_layout`).

    Args:
        control_period: the tick h (s, > 0).
        projector: the TaskNullSpaceProjector of the nominal model (used for its decomposition; it need not be in
            any diagram).
        law: a FuzzyAdaptiveLaw or OracleLaw built with the same ``control_period``, or a ReferenceImpedanceLaw.
        wrench_filter_time_constant: tau (s) of the low-pass filter on the wrench the Theorem-1 laws' -F_ext
            feed-forward reads, stepped once per tick (0: the sample itself).
        adaptation: the force loop's TrajectoryAdaptation, or None (no force loop: the plan is the reference).
        estimation: the force loop's StiffnessEstimation (with ``adaptation``), or None.
        guard: (SingularityGuardConfig, joint velocity limits in rad/s) of the fallback, or None.
    """

    def __init__(self, control_period: float, projector, law, *, wrench_filter_time_constant: float = 0.0,
                 adaptation: TrajectoryAdaptation | None = None, estimation: StiffnessEstimation | None = None,
                 guard=None):
        super().__init__()
        period = float(control_period)
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"SampledLoop: the control period must be a finite number > 0 s, got {control_period!r}")
        if isinstance(law, (FuzzyAdaptiveLaw, OracleLaw)) and law.control_period != period:
            raise ValueError(f"SampledLoop: the law was built for a tick of {law.control_period} s, not {period} s")
        if not isinstance(law, (FuzzyAdaptiveLaw, OracleLaw, ReferenceImpedanceLaw)):
            raise TypeError(f"SampledLoop: not a task-space law: {type(law).__name__}")
        if (adaptation is None) != (estimation is None):
            raise ValueError("SampledLoop: the force loop needs both its adaptation and its estimation")
        self._period = period
        self._projector = projector
        self._law = law
        self._adaptive = isinstance(law, FuzzyAdaptiveLaw)
        self._theorem1 = isinstance(law, (FuzzyAdaptiveLaw, OracleLaw))
        self._alpha = None  # the wrench filter's gain, None: no filter
        if self._theorem1 and wrench_filter_time_constant > 0.0:
            self._alpha = filter_gain(period, wrench_filter_time_constant)
        self._adaptation, self._estimation = adaptation, estimation
        self._guard = guard
        self._force_loop = None  # the parameter record of the force loop's tick (compiled_force_loop)
        if adaptation is not None:
            self._force_loop = adaptation.tick_parameters(force_loop_step(adaptation.config, period))
            compiled_law.ensure_force_loop_compiled()

        self._state_port = self.DeclareVectorInputPort("state", 14)
        self._wrench_port = self.DeclareVectorInputPort("contact_wrench", CONTACT_WRENCH_SIZE)
        self._nominal_port = self.DeclareVectorInputPort("nominal_task_state", DESIRED_TASK_STATE_SIZE)

        # Discrete state: the held torque (read by the plant between ticks: a state output, no Python), and one
        # packed vector of everything else a controller keeps from one tick to the next (one read and one write per
        # tick; its parts are the slices of self._slots).
        self._torque = self.DeclareDiscreteState(7)
        parts = [("hold", np.zeros(1))]
        if self._adaptive:
            parts.append(("weights", law.x0))
        if self._alpha is not None:
            parts.append(("wrench_memory", np.zeros(CONTACT_WRENCH_SIZE)))
        if adaptation is not None:
            parts += [("filter", np.zeros(4)), ("activation", TrajectoryAdaptation.initial_activation())]
            parts += list(zip(ESTIMATOR_GROUPS, estimation.initial_groups()))
        # A loop delay the law is designed for: the commands still in flight beyond the nominal gravity torque (the
        # last tick's first; zero before the first: a robot's driver holds the arm against gravity), from which the
        # speed barrier predicts the joint speeds its torque lands at (singularity_guard.landing_joint_speed)
        self._inflight_weights = None
        if guard is not None and guard[0].speed_barrier_rate and self._theorem1 and law.law.control_delay > 0.0:
            self._inflight_weights = inflight_weights(law.law.control_delay, period)
            parts.append(("inflight", np.zeros(7 * self._inflight_weights.size)))
        self._slots, start = {}, 0
        for name, value in parts:
            self._slots[name] = slice(start, start + value.size)
            start += value.size
        self._memory = self.DeclareDiscreteState(np.concatenate([value for _, value in parts]))
        self._estimator_slots = [self._slots[name] for name in ESTIMATOR_GROUPS] if adaptation is not None else []
        slot = self._slots.get  # the parts the tick reads, named once
        self._weights_slot, self._wrench_slot = slot("weights"), slot("wrench_memory")
        self._filter_slot, self._activation_slot = slot("filter"), slot("activation")
        self._inflight_slot = slot("inflight")
        self._estimate_row = self._slots["stiffness_estimate"].start if adaptation is not None else None

        self.DeclareInitializationDiscreteUpdateEvent(self._initialise)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._advance)

        # The diagnostic outputs, each a part of the "record" output (one vector for one logger): the tick's own
        # signals, then those held in the memory state.
        signals = [("desired_task_state", DESIRED_TASK_STATE_SIZE), ("task_pose", TASK_POSE_SIZE),
                   ("task_velocity", 6), ("null_velocity", 1), ("manipulability", 1), ("task_force", 7)]
        if guard is not None:
            signals.append(("singular_blend", 1))
        if adaptation is not None:
            signals.append(("force_loop_state", FORCE_LOOP_STATE_SIZE))
        held = (["hold_offset"] if self.yields_hold else []) + (list(ESTIMATOR_GROUPS[:4]) if adaptation else [])
        memory_slot = {name: self._slots["hold" if name == "hold_offset" else name] for name in held}
        signals += [(name, memory_slot[name].stop - memory_slot[name].start) for name in held]
        self._record_layout, size = {}, 0
        for name, width in signals:
            self._record_layout[name] = slice(size, size + width)
            size += width
        self._memory_reads = [(self._record_layout[name], memory_slot[name]) for name in held]
        layout = self._record_layout
        self._task_velocity_rows = layout["task_velocity"]
        self._null_velocity_row, self._manipulability_row = layout["null_velocity"].start, layout["manipulability"].start
        self._blend_row = layout["singular_blend"].start if guard is not None else None

        workspace = law.new_workspace() if self._theorem1 else None
        self._cache = self.DeclareCacheEntry(
            "tick", ValueProducer(allocate=AbstractValue.Make(_Tick(
                workspace, layout, size, law.x0.size if self._adaptive else 0)).Clone,
                                  calc=self._calc_tick),
            prerequisites_of_calc={self.all_sources_ticket()})
        ticket = {self._cache.ticket()}
        memory_ticket = {self.discrete_state_ticket(self._memory)}

        self.DeclareStateOutputPort("actuation", self._torque)
        port_order = ["desired_task_state", "task_pose", "task_velocity", "null_velocity", "manipulability",
                      "task_force", "singular_blend", "hold_offset", "force_loop_state", *ESTIMATOR_GROUPS[:4]]
        for name in (name for name in port_order if name in layout):
            if name in memory_slot:
                part = memory_slot[name]
                self.DeclareVectorOutputPort(
                    name, BasicVector(part.stop - part.start),
                    lambda context, out, part=part: out.SetFromVector(
                        context.get_discrete_state(self._memory).get_value()[part]),
                    prerequisites_of_calc=memory_ticket)
            else:
                part = layout[name]
                self.DeclareVectorOutputPort(
                    name, BasicVector(part.stop - part.start),
                    lambda context, out, part=part: out.SetFromVector(self._record_of(context)[part]),
                    prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("record", BasicVector(size),
                                     lambda context, out: out.SetFromVector(self._record_of(context)),
                                     prerequisites_of_calc=ticket | memory_ticket)

    def _record_of(self, context) -> np.ndarray:
        """The record vector at ``context``: the tick's signals (written by the tick where they are views of it, the
        rest here) and the memory's."""
        tick = self._cache.Eval(context)
        record, d = tick.record, tick.d
        tick.pose()
        record[self._task_velocity_rows] = d.task_velocity
        record[self._null_velocity_row] = d.null_velocity
        record[self._manipulability_row] = d.manipulability
        if self._blend_row is not None:
            record[self._blend_row] = tick.blend
        if self._memory_reads:
            memory = context.get_discrete_state(self._memory).get_value()
            for part, slot in self._memory_reads:
                record[part] = memory[slot]
        return record

    # --- accessors ---------------------------------------------------------------------------------------
    @property
    def control_period(self) -> float:
        """The tick h (s)."""
        return self._period

    @property
    def core(self):
        """The law the tick runs (FuzzyAdaptiveLaw, OracleLaw or ReferenceImpedanceLaw)."""
        return self._law

    @property
    def law(self):
        """The Theorem-1 laws' ControlLaw (references, damping, null reference); None for ReferenceImpedance."""
        return self._law.law if self._theorem1 else None

    @property
    def config(self):
        """The controller's config."""
        return self._law.config

    @property
    def premise(self):
        """The adaptive law's premise (None for the others)."""
        return getattr(self._law, "premise", None)

    @property
    def yields_hold(self) -> bool:
        """Whether N2's hold target moves (ControlLaw.yields_hold): then ``hold_offset`` is an output."""
        return self._theorem1 and self._law.law.yields_hold

    @property
    def memory_layout(self) -> dict:
        """name -> slice of the packed memory state (the discrete state group ``memory_index``): "hold" (N2's hold
        offset, rad), "weights" ([Theta; delta_hat]), "wrench_memory", "filter" ([x_c, xdot_c, E, Edot]),
        "activation" ([active, t_a, |xdot_c(t_a)|]), the estimator's groups (StiffnessEstimation) and, with a loop
        delay and the speed barrier, "inflight" (the commands still in flight beyond the gravity torque, N m, 7 per
        command, the last tick's first), as present."""
        return dict(self._slots)

    @property
    def record_layout(self) -> dict:
        """name -> slice of the ``record`` output: the signals of the named diagnostic outputs (every one but
        ``actuation``), in one vector so that a logger reads them with one call per log instant."""
        return dict(self._record_layout)

    @property
    def memory_index(self):
        """The discrete state group of the packed memory (``torque_index`` is the held torque's)."""
        return self._memory

    @property
    def torque_index(self):
        return self._torque

    def evaluate_tick(self, context):
        """What the tick computes at this system's ``context`` (the cache value: the Decomposition ``d``, ``desired``,
        ``task_force``, ``torque``, the law's evaluation ``law.get_value()``, ...)."""
        return self._cache.Eval(context)

    def adaptive_state(self, context) -> np.ndarray:
        """[Theta; delta_hat] in this system's ``context`` (the adaptive law's weights)."""
        if not self._adaptive:
            raise ValueError(f"SampledLoop: a {type(self._law).__name__} has no adaptive state")
        return context.get_discrete_state(self._memory).get_value()[self._slots["weights"]].copy()

    # --- the tick ----------------------------------------------------------------------------------------
    def _calc_tick(self, context, value) -> None:
        tick = value.get_mutable_value()
        t = context.get_time()
        memory = context.get_discrete_state(self._memory).get_value()
        d = tick.d = self._projector.compute_at(self._state_port.Eval(context))
        tick.pose_ready = False
        wrench = tick.measured_wrench = self._wrench_port.Eval(context)
        nominal = self._nominal_port.Eval(context)
        if self._adaptation is None:
            tick.desired[:] = nominal
        else:  # the adaptation's outputs at the tick and its states after it (TrajectoryAdaptation, compiled)
            tick.position[:] = d.position
            status = force_loop_tick(t, memory[self._filter_slot], memory[self._activation_slot],
                                     memory[self._estimate_row], wrench, nominal, tick.position, d.J_bar, d.Z,
                                     self._force_loop, tick.desired, tick.force_loop_state, tick.filter_next,
                                     tick.activation_next)
            if status == TICK_STIFFNESS_INVALID:
                self._adaptation.x_star(memory[self._estimate_row], t)  # raises the RuntimeError naming it
            tick.stepped = status == TICK_STEPPED
        if self._alpha is not None:
            tick.wrench[:] = filtered_sample(memory[self._wrench_slot], wrench, self._alpha)
        else:
            tick.wrench[:] = wrench
        tick.task_force[:] = self._task_force(tick, memory, t)
        tau = self._projector.generalized_force(d, tick.task_force, t)
        if self._guard is not None:
            config, speed_limits = self._guard
            tick.blend = guard_blend(config, d.manipulability)
            landing = None
            if self._inflight_slot is not None:
                landing = landing_joint_speed(d, memory[self._inflight_slot].reshape(-1, 7), self._inflight_weights)
            tau = guarded_torque(config, speed_limits, d, tick.desired, tau, t, tick.blend, landing)
        tick.torque[:] = tau

    def _task_force(self, tick: _Tick, memory: np.ndarray, t: float) -> np.ndarray:
        """[F_x; F_n] of the law at the tick (and N2's hold-target rate into ``tick.hold_rate``)."""
        law, d = self._law, tick.d
        if isinstance(law, ReferenceImpedanceLaw):
            return law.task_force(d, tick.desired, tick.wrench, t)
        hold = memory[0]
        if self._adaptive:
            weights = tick.weights
            weights[:] = memory[self._weights_slot]
            law.evaluate(tick.law, d, tick.desired, tick.wrench, t, weights, hold)
        else:
            law.evaluate(tick.law, d, tick.desired, tick.wrench, t, hold)
        cached = tick.law.get_value()
        u, finite = law.backend.task_force(cached)
        nu_r = law.backend.reference_velocity(cached)
        if not finite:
            raise RuntimeError(f"SampledLoop: non-finite task_force {u} at t={t}")
        tick.hold_rate = law.law.hold_offset_rate(d, nu_r, hold)
        return u

    def _initialise(self, context, discrete_state):
        """At t = 0 (before the first tick's update): the torque of the initial state, held from the start, and the
        wrench filter's memory at the first sample (zero where it is not finite)."""
        tick = self._cache.Eval(context)
        discrete_state.get_mutable_vector(self._torque).SetFromVector(tick.torque)
        if self._alpha is not None:
            sample = tick.measured_wrench
            discrete_state.get_mutable_vector(self._memory).get_mutable_value()[self._slots["wrench_memory"]] = (
                sample if np.all(np.isfinite(sample)) else np.zeros(CONTACT_WRENCH_SIZE))

    def _advance(self, context, discrete_state):
        """The tick's update: the held torque, and every state one tick on."""
        tick = self._cache.Eval(context)
        t = context.get_time()
        memory = context.get_discrete_state(self._memory).get_value()
        after = discrete_state.get_mutable_value(self._memory)  # starts as a copy of memory
        discrete_state.set_value(self._torque, tick.torque)
        after[0] = memory[0] + self._period * tick.hold_rate
        if self._adaptive:
            # the guard's blend is the share of the torque it commands: the weights adapt on the rest
            self._law.advance(tick.law.get_value(), tick.d, tick.weights, after[self._weights_slot], tick.blend)
        if self._alpha is not None and all_finite(tick.wrench):
            after[self._wrench_slot] = tick.wrench
        if self._inflight_slot is not None:  # this tick's command, beyond the gravity hold, joins those in flight
            inflight = after[self._inflight_slot]
            inflight[7:] = memory[self._inflight_slot][:-7]
            inflight[:7] = tick.torque - tick.d.gravity
        if self._adaptation is not None:
            self._advance_force_loop(memory, after, tick, t)
        return EventStatus.Succeeded()

    def _advance_force_loop(self, memory: np.ndarray, after: np.ndarray, tick: _Tick, t: float) -> None:
        """The adaptation's step and, at the first tick of an update period T_u, the estimator's update (both
        from the state before this tick, as the continuous diagram's simultaneous events)."""
        if tick.stepped:
            after[self._filter_slot], after[self._activation_slot] = tick.filter_next, tick.activation_next
        if self._estimation.updates and self._starts_update_period(t):
            # in place on the next state's views (they start as the state before the update)
            self._estimation.update_in_place([after[part] for part in self._estimator_slots], tick.measured_wrench,
                                             tick.d.position, t)

    def _starts_update_period(self, t: float) -> bool:
        """Whether the tick at t (s) is the first at or after a multiple of the estimator's update period."""
        k = math.floor(t / self._estimation.config.update_period + _UPDATE_TOLERANCE)
        before = math.floor((t - self._period) / self._estimation.config.update_period + _UPDATE_TOLERANCE)
        return t <= 0.0 or k > before

