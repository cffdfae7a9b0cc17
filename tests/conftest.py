"""Shared fixtures: the paper scenario run once per session with the reference controller."""

import pytest

from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate

PAPER_FIG3 = "diagrams/paper_fig3.yaml"
REFERENCE_OVERRIDES = ["controller=!ReferenceImpedance {}", "force_loop.enabled=false",
                       "output.record_replay=false"]


@pytest.fixture(scope="session")
def reference_paper_run():
    """The 6 s paper scenario with the reference controller pressing by force feed-forward."""
    scenario = load_scenario(PAPER_FIG3, REFERENCE_OVERRIDES)
    return simulate(scenario)
