"""The garbage collector during a run (drake_afc.simulation.frozen_heap): off, with the heap frozen, and the
project's loops make no reference cycles, so that nothing is left for it."""

import gc
import logging
import weakref

import pytest

from drake_afc.diagram import build_diagram
from drake_afc.scenario import load_scenario
from drake_afc.simulation import frozen_heap, prepared_simulator


class _Node:
    pass


def test_the_collector_is_off_inside_and_back_after(caplog):
    assert gc.isenabled()
    with caplog.at_level(logging.INFO, logger="drake_afc.simulation"), frozen_heap():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        node = _Node()
        node.self = node  # a cycle made during the run
        alive = weakref.ref(node)
        del node
        assert alive() is not None  # nothing collects it while the collector is off
    assert alive() is None  # collected on exit
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert "objects in reference cycles" in caplog.text


def test_a_disabled_collector_stays_disabled():
    gc.disable()
    try:
        with frozen_heap():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


@pytest.mark.parametrize("scenario, duration", [("diagrams/paper_fig3_sampled_1khz.yaml", 3.3),
                                                ("diagrams/paper_fig3.yaml", 0.3)])
def test_a_run_makes_no_reference_cycles(scenario, duration):
    """The sampled loop through the approach, N2's activation, the contact and the estimator's first updates
    (contact at 3 s), and the continuous diagram: no object the run makes is in a reference cycle (with the
    collector off during runs, a cycle per tick would grow a long run's memory)."""
    config = load_scenario(scenario, ["output.record_replay=false", f"simulation_duration={duration}"])
    diagram, handles = build_diagram(config)
    simulator = prepared_simulator(config, diagram, handles)
    with frozen_heap():
        simulator.Initialize()
        simulator.AdvanceTo(duration)
        assert gc.collect() == 0
