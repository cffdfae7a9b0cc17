"""The -F_ext feed-forward's wrench filter (drake_afc.math.wrench_filter, drake_afc.systems.wrench_filter): the
exact first-order response per sample, a dropout passed on without poisoning the memory, and its place in the
diagram. The step counts with noise are benchmarks/bench_noise_steps.py's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_afc.diagram import build_diagram
from drake_afc.math.wrench_filter import filter_gain, filtered_sample
from drake_afc.scenario import load_scenario
from drake_afc.systems.wrench_filter import WrenchFilter

T, TAU = 1e-3, 0.05


def test_the_gain_is_the_exact_discretisation():
    assert filter_gain(T, TAU) == pytest.approx(1.0 - math.exp(-T / TAU), rel=1e-15)
    assert filter_gain(T, 0.0) == 1.0
    for period, tau in ((0.0, TAU), (-1e-3, TAU), (math.nan, TAU), (T, -0.01), (T, math.inf)):
        with pytest.raises(ValueError):
            filter_gain(period, tau)


def test_a_non_finite_sample_is_passed_on_and_leaves_the_memory():
    memory = np.arange(6.0)
    sample = np.full(6, 2.0)
    sample[3] = math.nan
    out = filtered_sample(memory, sample, 0.5)
    assert np.all(np.isnan(out[3])) and np.array_equal(out[[0, 1, 2, 4, 5]], sample[[0, 1, 2, 4, 5]])
    np.testing.assert_array_equal(filtered_sample(memory, np.full(6, 2.0), 0.5), 0.5 * memory + 1.0)


def _filter_after(inputs):
    """The filter's output after each (duration s, input) of ``inputs`` in turn, from a start at input 0."""
    system = WrenchFilter(T, TAU)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    port = system.GetInputPort("contact_wrench")
    port.FixValue(context, np.zeros(6))
    simulator.Initialize()
    outputs = []
    for duration, value in inputs:
        port.FixValue(context, value)
        simulator.AdvanceTo(context.get_time() + duration)
        outputs.append(system.GetOutputPort("filtered_wrench").Eval(context).copy())
    return outputs, system.alpha


def test_a_step_is_followed_sample_by_sample():
    u = np.array([1.0, -2.0, 3.0, 0.1, 0.2, 0.3])
    # the step arrives at t = 0; the memory advances at the 11 samples 0, T, ..., 10 T, and the output is one
    # sample further (the current input's)
    (output,), alpha = _filter_after([(10.5 * T, u)])
    np.testing.assert_allclose(output, u * (1.0 - (1.0 - alpha) ** 12), rtol=1e-12)
    assert output[0] == pytest.approx(1.0 - math.exp(-12 * T / TAU), rel=1e-9)  # the continuous filter, 12 T


def test_a_dropout_yields_nan_and_the_filter_resumes_where_it_was():
    u = np.full(6, 4.0)
    (before, during, after), alpha = _filter_after([(5.5 * T, u), (3.0 * T, np.full(6, math.nan)), (T, u)])
    assert np.all(np.isnan(during))
    # samples 0..5 finite (the output one further), 6..8 NaN (no update), 9 finite again
    np.testing.assert_allclose(before, u * (1.0 - (1.0 - alpha) ** 7), rtol=1e-12)
    np.testing.assert_allclose(after, u * (1.0 - (1.0 - alpha) ** 8), rtol=1e-12)


def test_the_default_controller_reads_the_filtered_wrench_and_the_paper_literal_one_the_raw():
    default = load_scenario("diagrams/paper_fig3.yaml").controller
    literal = load_scenario("diagrams/paper_fig3_literal.yaml").controller
    assert default.contact_wrench.filter_time_constant == TAU
    assert literal.contact_wrench.filter_time_constant == 0.0
    diagram, _ = build_diagram(load_scenario("diagrams/paper_fig3.yaml", ["output.record_replay=false"]))
    names = [system.get_name() for system in diagram.GetSystems()]
    assert "controller_wrench_filter" in names
    diagram, _ = build_diagram(load_scenario("diagrams/paper_fig3.yaml", [
        "output.record_replay=false", "controller.contact_wrench.filter_time_constant=0"]))
    assert "controller_wrench_filter" not in [system.get_name() for system in diagram.GetSystems()]


def test_config_rejects_a_negative_time_constant():
    with pytest.raises(ValueError, match=r"controller\.contact_wrench\.filter_time_constant"):
        load_scenario("diagrams/paper_fig3.yaml", ["controller.contact_wrench.filter_time_constant=-0.01"])


def test_in_the_continuous_loop_the_filter_computes_once_per_sample_not_per_derivative(monkeypatch):
    """Its output is cached on the sensor's sample and its memory: over 50 samples the integrator evaluates the
    loop's derivatives far more often than the filter computes."""
    calls = []
    original = WrenchFilter._calc_output
    monkeypatch.setattr(WrenchFilter, "_calc_output", lambda self, context, output: (
        calls.append(context.get_time()), original(self, context, output)))
    scenario = load_scenario("diagrams/paper_fig3.yaml", ["output.record_replay=false", "simulation_duration=0.05"])
    diagram, _ = build_diagram(scenario)
    simulator = Simulator(diagram)
    simulator.Initialize()
    calls.clear()
    simulator.AdvanceTo(0.05)
    evaluations = simulator.get_integrator().get_num_derivative_evaluations()
    assert len(calls) <= 52  # 50 samples, the initial one and the last publish
    assert evaluations >= 2 * len(calls)


def test_all_finite_is_numpys_answer():
    from drake_afc.math.finite import all_finite

    rng = np.random.default_rng(2)
    for _ in range(200):
        v = rng.normal(size=int(rng.integers(0, 15)))
        if v.size and rng.random() < 0.5:
            v[rng.integers(v.size)] = rng.choice([np.nan, np.inf, -np.inf])
        assert all_finite(v) == bool(np.isfinite(v).all())
