"""Non-finite values (NaN, inf) in a running diagram: a cheap per-step check, and the subsystem that produced them.

Drake's integrators do not reject NaN derivatives as such: a fixed-step integrator integrates them and the NaN
silently fills every state to the end of the run; an error-controlled one shrinks its step on the NaN error
estimate until it stops with "Error control wants to select step smaller than minimum allowed", naming neither
the time's cause nor the system (and a NaN that a system produces only past some time or state makes the steps
creep toward that point instead). :class:`NonFiniteCheck` is called by the simulator monitor after every step:
one ``CopyToVector`` of the diagram's continuous state and of each discrete state group, tested with
``np.isfinite``/``np.isnan`` (~10 us per step on the paper diagram; optional watched input ports are evaluated
too, but evaluating the plant's actuation there recomputes the controller every step, ~470 us: measured in
benchmarks/bench_monitor.py). A NaN torque never reaches the plant's state: MultibodyPlant throws on a NaN
actuation input, and :func:`drake_afc.simulation.advance_to` then runs the same diagnosis on the context the
simulator stopped at. The continuous
state and the watched inputs must be finite; discrete states must not be NaN (+-inf is a legitimate "not yet"
sentinel there: the force loop's stability bound before the first update, its activation time while inactive).
Only when the check fails does :func:`diagnose` walk the subsystems to find the origin:

1. the first vector output port (or a system's time derivatives, as the pseudo-port ``derivatives``) that is
   non-finite while its system's connected vector inputs and own state are finite: that system produced the
   value (``system.port``);
2. the same at the last finite state (at the new time): a NaN that appeared inside the integration step has
   already spread to every state downstream of it, so the producer is looked for where it first acted;
3. otherwise the first subsystem whose own state is non-finite (continuous) or NaN (discrete).

A system with a +-inf sentinel in its state is never named in step 1 or 2 (its state is not finite).

A diverging state can also overflow inside an integration step, where a system's arithmetic raises (e.g.
ZeroDivisionError) before any state is non-finite: :meth:`NonFiniteCheck.explain_arithmetic_error` names the
system that raised it, so that this too is the non-finite stop.

The pure selection logic is :func:`first_non_finite` and :func:`producing_port`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydrake.systems.framework import Diagram, LeafSystem, PortDataType


class PortCheck(NamedTuple):
    """One vector output port at one context: is its value finite, are its system's inputs and state finite."""

    system: str
    port: str
    output_finite: bool
    inputs_finite: bool
    state_finite: bool


def first_non_finite(named_vectors) -> tuple[str, int, float] | None:
    """(name, index, value) of the first non-finite entry in ``named_vectors`` ((name, array) pairs), or None."""
    for name, values in named_vectors:
        values = np.asarray(values, dtype=float).reshape(-1)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            return name, int(bad[0]), float(values[bad[0]])
    return None


def producing_port(checks) -> PortCheck | None:
    """The first non-finite output whose system's inputs and state are finite (the system produced it), or None."""
    for check in checks:
        if not check.output_finite and check.inputs_finite and check.state_finite:
            return check
    return None


def leaf_systems(diagram) -> list:
    """Every leaf system of ``diagram``, depth first in the order of GetSystems()."""
    systems = []
    for system in diagram.GetSystems():
        systems.extend(leaf_systems(system) if isinstance(system, Diagram) else [system])
    return systems


def _state_vectors(context) -> list[tuple[str, np.ndarray]]:
    vectors = [("continuous state", context.get_continuous_state_vector().CopyToVector())]
    discrete = context.get_discrete_state()
    vectors += [(f"discrete state group {i}", discrete.get_vector(i).CopyToVector())
                for i in range(discrete.num_groups())]
    return vectors


def _vector_value(port, context) -> np.ndarray | None:
    """The port's value, or None when it has none or cannot be computed (a failure downstream of the NaN, e.g.
    SceneGraph refusing a non-finite pose, says nothing about where the NaN came from)."""
    try:
        if hasattr(port, "HasValue") and not port.HasValue(context):  # an unconnected input port
            return None
        return np.asarray(port.Eval(context), dtype=float)
    except Exception:  # noqa: BLE001 -- diagnosis only: a port that cannot be evaluated is skipped
        return None


def port_checks(diagram, root_context) -> list[PortCheck]:
    """A PortCheck for every vector output port of every leaf system of ``diagram`` at ``root_context``."""
    checks = []
    for system in leaf_systems(diagram):
        context = system.GetMyContextFromRoot(root_context)
        state_finite = first_non_finite(_state_vectors(context)) is None
        inputs_finite = True
        for i in range(system.num_input_ports()):
            port = system.get_input_port(i)
            if port.get_data_type() == PortDataType.kVectorValued:
                value = _vector_value(port, context)
                inputs_finite &= value is None or bool(np.isfinite(value).all())
        for i in range(system.num_output_ports()):
            port = system.get_output_port(i)
            if port.get_data_type() != PortDataType.kVectorValued:
                continue
            value = _vector_value(port, context)
            if value is not None:
                checks.append(PortCheck(system.get_name(), port.get_name(), bool(np.isfinite(value).all()),
                                        inputs_finite, state_finite))
        if context.num_continuous_states():
            try:
                derivatives = system.EvalTimeDerivatives(context).CopyToVector()
            except Exception:  # noqa: BLE001 -- diagnosis only, as in _vector_value
                continue
            checks.append(PortCheck(system.get_name(), "derivatives", bool(np.isfinite(derivatives).all()),
                                    inputs_finite, state_finite))
    return checks


def _state_is_bad(context) -> tuple[str, int, float] | None:
    """The first non-finite continuous or NaN discrete state entry of one system's context (the check's rule)."""
    bad = first_non_finite(_state_vectors(context)[:1])
    if bad is not None:
        return bad
    for name, values in _state_vectors(context)[1:]:
        nan = np.flatnonzero(np.isnan(values))
        if nan.size:
            return name, int(nan[0]), float(values[nan[0]])
    return None


def diagnose(diagram, root_context, last_finite_state: np.ndarray | None = None, nan_allowed=()):
    """(system, description) of where a non-finite value came from (see the module docstring), or None when no
    output, derivative or state of any subsystem is non-finite. Systems in ``nan_allowed`` are never named for
    their own state (see NonFiniteCheck)."""
    by_name = {system.get_name(): system for system in leaf_systems(diagram)}
    allowed = {system.get_name() for system in nan_allowed}
    producer = producing_port(port_checks(diagram, root_context))
    if producer is None and last_finite_state is not None:
        scratch = root_context.Clone()
        scratch.SetContinuousState(last_finite_state)
        producer = producing_port(port_checks(diagram, scratch))
    if producer is not None:
        return by_name[producer.system], (f"output {producer.system}.{producer.port} is non-finite while the inputs "
                                          f"and the state of {producer.system} are finite")
    for name, system in by_name.items():
        if name in allowed:
            continue
        bad = _state_is_bad(system.GetMyContextFromRoot(root_context))
        if bad is not None:
            return system, f"the {bad[0]} of {name} is non-finite (entry {bad[1]} = {bad[2]})"
    return None


class NonFiniteCheck:
    """The per-step check: ``check(root_context)`` returns None while everything is finite, else
    (system, message) naming the time and the subsystem (:func:`diagnose`).

    ``watched_inputs`` are (system, input port) pairs also evaluated at every step (costly when the port depends
    on the state: it is recomputed each time). ``nan_allowed``: leaf systems whose discrete state may hold NaN by
    design (the force sensor during a "nan" sensor dropout: a NaN wrench means "no measurement" to every
    consumer, drake_afc.math.faults); their discrete state is not checked, their continuous state still is.

    ``tick`` (s): the period of a sampled loop (scenario ``control_period``), whose Python systems compute only at
    its ticks and hold their results in discrete states (the torque's hold among them). The continuous state (the
    plant's) is checked after every step; the discrete states and ``watched_inputs`` only after a step that began
    at a tick, where the loop's discrete states change (one that another period updates, e.g. a force sensor
    sampling between the ticks, is seen at the next tick), so the check evaluates no Python system between ticks.
    None: everything after every step."""

    def __init__(self, diagram, watched_inputs=(), nan_allowed=(), tick: float | None = None):
        self._diagram = diagram
        self._watched = list(watched_inputs)
        self._nan_allowed = list(nan_allowed)
        if tick is not None and not (np.isfinite(tick) and tick > 0):
            raise ValueError(f"tick must be > 0 s or None, got {tick}")
        self._tick = tick
        self._step_start = None  # the time of the previous check: where the step just taken began
        allowed = {system.get_name() for system in self._nan_allowed}
        # With exclusions the discrete state is checked per subsystem (the others only); else one pass on the root.
        self._discrete_systems = None if not allowed else [
            system for system in leaf_systems(diagram)
            if system.get_name() not in allowed and system.num_discrete_state_groups() > 0]
        self._last_finite = None
        self.failure = None  # (system, message) once the check has failed

    def _began_at_tick(self, t: float) -> bool:
        """Whether the step ending at ``t`` (s) began at a tick (or is the first checked): only such a step can
        have changed a sampled loop's discrete states (its events are at k * tick, offset 0)."""
        start, self._step_start = self._step_start, t
        if start is None:
            return True
        return abs(start - round(start / self._tick) * self._tick) <= 1e-9 * max(self._tick, abs(start))

    def _finite(self, root_context) -> bool:
        x = root_context.get_continuous_state_vector().CopyToVector()
        if not np.isfinite(x).all():
            return False
        if self._tick is not None and not self._began_at_tick(root_context.get_time()):
            self._last_finite = x
            return True
        if self._discrete_systems is None:
            contexts = [root_context]
        else:
            contexts = [system.GetMyContextFromRoot(root_context) for system in self._discrete_systems]
        for context in contexts:
            discrete = context.get_discrete_state()
            for i in range(discrete.num_groups()):
                if np.isnan(discrete.get_vector(i).get_value()).any():
                    return False
        for system, port in self._watched:
            if not np.isfinite(port.Eval(system.GetMyContextFromRoot(root_context))).all():
                return False
        self._last_finite = x
        return True

    def __call__(self, root_context):
        if self._finite(root_context):
            return None
        return self.explain(root_context) or self._fail(root_context, self._diagram, "a watched input is non-finite")

    def explain(self, root_context):
        """(system, message) of the non-finite value at ``root_context`` (:func:`diagnose`), or None."""
        found = diagnose(self._diagram, root_context, self._last_finite, self._nan_allowed)
        return None if found is None else self._fail(root_context, *found)

    def explain_arithmetic_error(self, root_context, error: BaseException):
        """(system, message) for an ArithmeticError (ZeroDivisionError, OverflowError, FloatingPointError) that a
        leaf system's calculation raised at ``root_context`` (found in the traceback): a diverging state overflows
        inside an integration step, before the per-step check sees it (e.g. |qdot| = inf makes a finite-difference
        step 0). None for any other error, or when no leaf system raised it."""
        if not isinstance(error, ArithmeticError):
            return None
        system = None
        frame = error.__traceback__
        while frame is not None:  # the innermost system wins
            owner = frame.tb_frame.f_locals.get("self")
            system = owner if isinstance(owner, LeafSystem) else system
            frame = frame.tb_next
        if system is None:
            return None
        x = np.abs(root_context.get_continuous_state_vector().CopyToVector())
        return self._fail(root_context, system, f"{system.get_name()} raised {type(error).__name__}: {error} (the "
                                                f"largest state entry was {np.max(x, initial=0.0):.3g} at the step's "
                                                "start: the run diverged)")

    def _fail(self, root_context, system, what: str):
        self.failure = (system, f"non-finite value at t = {root_context.get_time():.6g} s in {system.get_name()}: "
                                f"{what}")
        return self.failure
