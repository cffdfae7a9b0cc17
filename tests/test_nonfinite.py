"""The non-finite monitor: a NaN anywhere stops the run naming the time and the system that produced it."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_afc.nonfinite import (
    NonFiniteCheck,
    PortCheck,
    first_non_finite,
    producing_port,
)
from drake_afc.simulation import _Monitor, advance_to

T_BAD = 0.05  # s, when the test source turns to NaN
_CHECKS = []


def test_first_non_finite_names_the_vector_and_the_entry():
    assert first_non_finite([("a", [1.0, 2.0]), ("b", np.zeros(3))]) is None
    assert first_non_finite([("a", [1.0, 2.0]), ("b", [0.0, math.inf, math.nan])]) == ("b", 1, math.inf)
    name, index, value = first_non_finite([("a", [math.nan])])
    assert (name, index) == ("a", 0) and math.isnan(value)
    assert first_non_finite([]) is None


def test_producing_port_is_the_first_non_finite_output_with_finite_inputs_and_state():
    downstream = PortCheck("controller", "u", False, False, True)  # NaN because its input is NaN
    source = PortCheck("sensor", "y", False, True, True)  # NaN from finite inputs and state: the producer
    from_state = PortCheck("plant", "state", False, True, False)  # NaN because its own state is NaN
    fine = PortCheck("logger", "x", True, True, True)
    assert producing_port([fine, downstream, from_state, source]) is source
    assert producing_port([fine, downstream, from_state]) is None
    assert producing_port([]) is None


class _TurnsNaN(LeafSystem):
    """A sampled source (like the force sensor): y = 1, held, sampled every 10 ms; from the sample at T_BAD on it
    holds NaN (a faulty sensor)."""

    def __init__(self):
        super().__init__()
        state = self.DeclareDiscreteState(np.ones(1))
        self.DeclarePeriodicDiscreteUpdateEvent(0.01, 0.0, self._sample)
        self.DeclareStateOutputPort("y", state)

    def _sample(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector([1.0 if context.get_time() < T_BAD - 1e-9 else math.nan])


class _Integrator(LeafSystem):
    """xdot = u, y = x (a stateful consumer, like the plant). Like MultibodyPlant with its actuation input, it
    throws on a NaN input when ``strict``: the error-controlled integrator would otherwise shrink its step on the
    NaN error estimate forever, without returning to the simulator (and its monitor)."""

    def __init__(self, strict: bool):
        super().__init__()
        self._strict = strict
        self.DeclareVectorInputPort("u", 1)
        state = self.DeclareContinuousState(1)
        self.DeclareStateOutputPort("y", state)

    def DoCalcTimeDerivatives(self, context, derivatives):
        u = self.get_input_port(0).Eval(context)
        if self._strict and np.isnan(u).any():
            raise RuntimeError("input port u contains NaN")
        derivatives.get_mutable_vector().SetFromVector(u)


def _tiny_simulator(monitored: bool, error_control: bool):
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("bad_source", _TurnsNaN())
    integrator = builder.AddNamedSystem("integrator", _Integrator(strict=error_control))
    builder.Connect(source.get_output_port(), integrator.get_input_port(0))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    # The project's integrator (error-controlled RK3, 2 ms, 1e-5), or the same in fixed-step mode.
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=2e-3, accuracy=1e-5,
                                         use_error_control=error_control), simulator)
    if monitored:
        check = NonFiniteCheck(diagram, [(integrator, integrator.get_input_port(0))])
        _CHECKS.append(check)
        simulator.set_monitor(_Monitor(diagram, 0.2, None, None, check))
    return simulator


def test_without_the_monitor_drake_integrates_nan_silently():
    # Fixed step: no error. (With error control the same NaN stalls the integrator instead: it shrinks its step
    # on the NaN error estimate without end, so that case cannot be shown in a test.)
    simulator = _tiny_simulator(monitored=False, error_control=False)
    simulator.AdvanceTo(0.2)
    assert simulator.get_context().get_time() == pytest.approx(0.2)
    assert math.isnan(simulator.get_context().get_continuous_state_vector().GetAtIndex(0))


@pytest.mark.parametrize("error_control", [False, True])
def test_the_monitor_stops_at_the_first_nan_naming_the_time_and_the_producer(error_control):
    simulator = _tiny_simulator(monitored=True, error_control=error_control)
    # Fixed step: the monitor sees the NaN state after the step; error-controlled: the integrator's input check
    # throws inside the step and advance_to names the origin from the context it stopped at.
    with pytest.raises(RuntimeError, match=r"non-finite value at t = 0\.05\d* s in bad_source: the discrete state group "
                                           r"0 of bad_source is non-finite \(entry 0 = nan\)") as info:
        advance_to(simulator, 0.2, _CHECKS[-1])
    t = simulator.get_context().get_time()
    assert T_BAD <= t <= T_BAD + 2e-3  # the step that integrated the NaN, not the end of the run
    assert "\n" not in str(info.value).strip()


@pytest.mark.parametrize("sampled", [[], ["control_period=0.001"]], ids=["continuous", "sampled_1khz"])
def test_a_nan_in_the_closed_loop_is_reported_with_its_system(monkeypatch, sampled):
    """The full paper diagram: a force sensor that turns NaN at 10 ms stops the run there, naming it. Sampled, the
    discrete states are checked after the steps that begin at a tick: the sample of 11 ms is seen at 12 ms."""
    from drake_afc.scenario import load_scenario
    from drake_afc.simulation import simulate
    from drake_afc.systems.force_sensor import ForceSensor

    measure = ForceSensor.measure
    monkeypatch.setattr(ForceSensor, "measure", lambda self, context: (
        np.full(6, math.nan) if context.get_time() > 0.01 else measure(self, context)))
    # a bias (of 1 mN) so that the sensor measures before the contact too (without one it skips the empty contacts)
    scenario = load_scenario("diagrams/paper_fig3.yaml", ["controller=!ReferenceImpedance {}",
                                                         "output.record_replay=false", "simulation_duration=0.1",
                                                         "force_sensor.bias=[0.001, 0, 0, 0, 0, 0]", *sampled])
    with pytest.raises(RuntimeError, match=r"non-finite value at t = 0\.01[12] s in force_sensor: the discrete state "
                                           r"group \d of force_sensor is non-finite"):
        simulate(scenario)


@pytest.mark.parametrize("path, producer", [
    ("diagrams/paper_fig3.yaml", r"in projector: output projector\.generalized_force is non-finite while the inputs "
                                 r"and the state of projector are finite"),
    ("diagrams/paper_fig3_sampled_1khz.yaml", r"in controller: the discrete state group 0 of controller is non-finite "
                                              r"\(entry 3 = nan\)")], ids=["continuous", "sampled_1khz"])
def test_a_nan_torque_is_traced_to_the_system_that_computed_it(monkeypatch, path, producer):
    """MultibodyPlant throws on a NaN actuation before it reaches a state; advance_to names the producer: the
    projector's output, or (sampled) the loop whose held torque took the NaN at the tick of 21 ms, the plant
    throwing in the step after it."""
    from drake_afc.scenario import load_scenario
    from drake_afc.simulation import simulate
    from drake_afc.systems.projector import TaskNullSpaceProjector

    generalized_force = TaskNullSpaceProjector.generalized_force

    def nan_after_20_ms(self, d, task_force, t):
        tau = generalized_force(self, d, task_force, t)
        if t > 0.02:
            tau = tau.copy()
            tau[3] = math.nan
        return tau

    monkeypatch.setattr(TaskNullSpaceProjector, "generalized_force", nan_after_20_ms)
    scenario = load_scenario(path, ["output.record_replay=false", "simulation_duration=0.1"])
    with pytest.raises(RuntimeError, match=r"non-finite value at t = 0\.02\d* s " + producer +
                                           r" \(the simulator stopped with: Actuation input port"):
        simulate(scenario)


def test_a_system_allowed_to_hold_nan_is_skipped_but_its_consumers_still_are_checked():
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("dropout_sensor", _TurnsNaN())  # NaN by design (a "nan" sensor dropout)
    integrator = builder.AddNamedSystem("integrator", _Integrator(strict=False))
    builder.Connect(source.get_output_port(), integrator.get_input_port(0))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    source_context = source.GetMyMutableContextFromRoot(context)
    source_context.get_mutable_discrete_state(0).SetFromVector([math.nan])
    assert NonFiniteCheck(diagram)(context) is not None  # without the exception: stopped
    allowed = NonFiniteCheck(diagram, nan_allowed=[source])
    assert allowed(context) is None  # the sensor's NaN alone is a documented value
    integrator.GetMyMutableContextFromRoot(context).SetContinuousState([math.nan])
    system, message = allowed(context)
    assert "integrator" in message and "dropout_sensor" not in message.split(":")[-1]


def test_a_sampled_check_reads_the_discrete_states_after_the_steps_that_begin_at_a_tick():
    """tick = 10 ms: a NaN that a tick put into a discrete state is found after the step that began at that tick;
    after a step that began between ticks only the continuous state is read, and a NaN there is still found."""
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("bad_source", _TurnsNaN())  # ticks every 10 ms
    integrator = builder.AddNamedSystem("integrator", _Integrator(strict=False))
    builder.Connect(source.get_output_port(), integrator.get_input_port(0))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    source_context = source.GetMyMutableContextFromRoot(context)
    check = NonFiniteCheck(diagram, tick=0.01)
    for t in (0.0, 0.004, 0.01):  # the first check, then steps that began at 0 (a tick) and at 4 ms
        context.SetTime(t)
        assert check(context) is None
    source_context.get_mutable_discrete_state(0).SetFromVector([math.nan])  # as the tick at 10 ms would
    context.SetTime(0.013)  # after the step that began at the tick of 10 ms
    system, message = check(context)
    assert system.get_name() == "bad_source" and message.startswith("non-finite value at t = 0.013 s in bad_source")

    source_context.get_mutable_discrete_state(0).SetFromVector([1.0])
    between = NonFiniteCheck(diagram, tick=0.01)
    for t in (0.0, 0.002):
        context.SetTime(t)
        assert between(context) is None
    source_context.get_mutable_discrete_state(0).SetFromVector([math.nan])  # no tick could have done this
    context.SetTime(0.006)
    assert between(context) is None  # the step began at 2 ms: the discrete states are not read
    integrator.GetMyMutableContextFromRoot(context).SetContinuousState([math.nan])
    context.SetTime(0.008)
    assert between(context) is not None  # the continuous state is read after every step
    with pytest.raises(ValueError, match="tick"):
        NonFiniteCheck(diagram, tick=0.0)
