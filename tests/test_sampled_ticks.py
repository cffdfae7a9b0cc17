"""Sampled control (scenario ``control_period``): the controller is one system (SampledLoop) whose whole tick is one
discrete update; it and the force sensor compute at the ticks only and hold their results; between ticks the
integrator evaluates the plant and Drake's C++ systems alone."""

import collections
import functools
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from drake_afc.diagram import build_diagram
from drake_afc.math.force_loop import normal_components
from drake_afc.nonfinite import leaf_systems
from drake_afc.scenario import load_scenario
from drake_afc.simulation import prepared_simulator
from drake_afc.systems.force_display import ForceDisplaySystem
from drake_afc.systems.force_sensor import ForceSensor
from drake_afc.systems.sampled_loop import SampledLoop

SAMPLED = "diagrams/paper_fig3_sampled_1khz.yaml"
TICK = 1e-3  # s, the file's control_period
HORIZON = 0.05  # s: 50 ticks
NORMAL = np.array([0.0, 0.0, -1.0])  # the file's surface normal
# Every Python LeafSystem of the sampled loop, with its event handlers (the calc callbacks are its "_calc*")
PYTHON_SYSTEMS = {SampledLoop: ("_advance", "_initialise"), ForceSensor: ("_take_sample",)}


def _count_calls(monkeypatch) -> collections.Counter:
    """Wraps every calc callback ("_calc*": outputs and cache entries) and event handler of the loop's Python
    systems with a counter ("Class.method" -> calls); systems built afterwards bind the wrappers."""
    counts = collections.Counter()

    def counted(key, method):
        @functools.wraps(method)
        def wrapper(*args, **kwargs):
            counts[key] += 1
            return method(*args, **kwargs)
        return wrapper

    for cls, handlers in PYTHON_SYSTEMS.items():
        for klass in cls.__mro__:
            if klass is LeafSystem or not klass.__module__.startswith("drake_afc"):
                continue
            for name, member in vars(klass).items():
                if callable(member) and (name.startswith("_calc") or name in handlers):
                    monkeypatch.setattr(klass, name, counted(f"{klass.__name__}.{name}", member))
    return counts


def _run(overrides) -> tuple:
    """(diagram, simulator) of the 1 kHz file over HORIZON with ``overrides``, initialised as
    drake_afc.simulation does (the hold latched at t = 0), ready to AdvanceTo(HORIZON)."""
    scenario = load_scenario(SAMPLED, ["output.record_replay=false", f"simulation_duration={HORIZON}", *overrides])
    diagram, handles = build_diagram(scenario)
    simulator = prepared_simulator(scenario, diagram, handles)
    simulator.Initialize()
    return diagram, simulator


def _activate_force_loop(diagram, simulator) -> SampledLoop:
    """Activates the loop's trajectory adaptation at t = 0 as its activation check does at a contact (the loop's
    contact phase from the start: the filter then reads the kinematics, the estimate and the wrench at every
    tick)."""
    loop = next(s for s in leaf_systems(diagram) if isinstance(s, SampledLoop))
    context = loop.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    x0, xdot0, _ = normal_components(loop.GetInputPort("nominal_task_state").Eval(context), NORMAL)
    memory = context.get_discrete_state(loop.memory_index).CopyToVector()
    layout = loop.memory_layout
    memory[layout["activation"]] = [1.0, 0.0, abs(xdot0)]  # [active, t_a, |xdot_c(t_a)|]
    memory[layout["filter"]] = [x0, xdot0, 0.0, 0.0]  # the filter, initialised as the activation does
    context.SetDiscreteState(loop.memory_index, memory)
    assert loop.GetOutputPort("force_loop_state").Eval(context)[0] == 1.0
    return loop


def test_only_the_plant_has_a_continuous_state_when_sampled():
    diagram, handles = build_diagram(load_scenario(SAMPLED, ["output.record_replay=false"]))
    assert handles.adapter is None and handles.controller.control_period == TICK
    assert isinstance(handles.controller, SampledLoop)
    stateful = {system.get_name(): system.num_continuous_states() for system in leaf_systems(diagram)
                if system.num_continuous_states()}
    assert stateful == {"plant": 14}


@pytest.fixture
def counts(monkeypatch):
    return _count_calls(monkeypatch)


@pytest.mark.parametrize("in_contact", [False, True], ids=["approach", "force_loop_active"])
def test_every_python_system_computes_once_per_tick_whatever_the_integrator_steps(counts, in_contact):
    """The same 50 ticks integrated with the file's steps (the 1 ms tick limits them) and with 0.2 ms steps, on
    the approach and with the force loop active: the calls of every Python calc callback and event handler are
    the same (they follow the ticks, not the integrator), and at most one per tick: the loggers, published at a
    tick before its updates, and the tick's events read the same computation."""
    runs = []
    for overrides in ([], ["simulator.max_step_size=0.0002"]):
        diagram, simulator = _run(overrides)
        if in_contact:
            _activate_force_loop(diagram, simulator)
        counts.clear()
        simulator.AdvanceTo(HORIZON)
        integrator = simulator.get_integrator()
        runs.append((dict(counts), integrator.get_num_steps_taken(), integrator.get_num_derivative_evaluations()))
    (coarse, _, coarse_evaluations), (fine, fine_steps, fine_evaluations) = runs
    ticks = round(HORIZON / TICK)
    assert fine_steps >= 5 * ticks and fine_evaluations >= 3 * coarse_evaluations  # really more integrator work
    assert coarse == fine
    # every system of the loop computed, and none more than once per tick
    for cls in PYTHON_SYSTEMS:
        assert any(key.startswith(cls.__name__ + ".") for key in coarse), cls.__name__
    # (ticks + 1: the ticks at 1..49 ms, the loggers' publish at 50 ms, and the tick at 0 when the test's own edit
    # of the adapter's state came after the initialisation's computation)
    too_often = {key: calls for key, calls in coarse.items() if calls > ticks + 1}
    assert not too_often, f"more than once per tick over {ticks} ticks: {too_often}"
    assert coarse["SampledLoop._calc_tick"] == ticks
    assert coarse["SampledLoop._advance"] == ticks
    assert coarse["ForceSensor._take_sample"] == ticks


def test_the_sampled_adaptation_steps_once_per_tick_and_never_between(counts):
    """Active from t = 0: the filter advances at each tick (the loop's one discrete update), the tick is computed
    once per tick, and the filter moves toward x_hat*."""
    diagram, simulator = _run([])
    loop = _activate_force_loop(diagram, simulator)
    context = loop.GetMyContextFromRoot(simulator.get_context())
    layout = loop.memory_layout
    x_c0 = context.get_discrete_state(loop.memory_index).get_value()[layout["filter"]][0]
    counts.clear()
    simulator.AdvanceTo(HORIZON)
    ticks = round(HORIZON / TICK)
    assert counts["SampledLoop._advance"] == ticks
    assert counts["SampledLoop._calc_tick"] <= ticks + 1  # and the loggers' publish at 50 ms
    x_c, xdot_c, _, _ = context.get_discrete_state(loop.memory_index).get_value()[layout["filter"]]
    x_star = loop.GetOutputPort("force_loop_state").Eval(context)[1]
    assert abs(x_star - x_c) < abs(x_star - x_c0) and xdot_c * (x_star - x_c) > 0


class _Drawings:
    """A ForceDisplay stand-in: records the times it is drawn at."""

    def __init__(self):
        self.times = []

    def draw(self, force, position, t):
        self.times.append(t)


def test_the_force_display_draws_at_the_first_tick_of_each_frame():
    drawings = _Drawings()
    builder = DiagramBuilder()
    display = builder.AddSystem(ForceDisplaySystem(drawings, 1.0 / 30.0, tick=TICK))
    for port, size in (("contact_wrench", 6), ("task_pose", 7)):
        builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(size))).get_output_port(),
                        display.GetInputPort(port))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.2)
    expected = [0.0, 0.0] + [math.ceil(k / 30.0 / TICK - 1e-9) * TICK for k in range(1, 7)]  # init, t = 0, frames
    np.testing.assert_allclose(drawings.times, expected, atol=1e-12)
