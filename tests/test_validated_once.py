"""A config is checked once per set of values (drake_afc.validation.validated), whichever entry points it passes."""

import collections
import dataclasses
from pathlib import Path

import pytest

from drake_afc.diagram import build_diagram
from drake_afc.math.faults import FaultsConfig
from drake_afc.math.force_loop import ForceLoopConfig
from drake_afc.scenario import Scenario, load_scenario
from drake_afc.station_config import RobotConfig, SurfaceConfig
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, TaskNullLawConfig
from drake_afc.systems.singularity_guard import SingularityGuardConfig
from drake_afc.validation import ScenarioError, validated

ROOT = Path(__file__).resolve().parents[1]
CHECKED = (Scenario, RobotConfig, SurfaceConfig, ForceLoopConfig, AdaptiveFuzzy, TaskNullLawConfig,
           SingularityGuardConfig, FaultsConfig)


@pytest.fixture
def checks(monkeypatch):
    """(config class, the config's values) -> how often its own validate ran."""
    counts = collections.Counter()
    for cls in CHECKED:
        original = cls.__dict__["validate"]

        def counting(self, *args, _cls=cls, _original=original):
            counts[(_cls.__name__, repr(self))] += 1
            return _original(self, *args)

        monkeypatch.setattr(cls, "validate", counting)
    return counts


@pytest.mark.parametrize("name", ["paper_fig3", "paper_fig3_sampled_1khz"])
def test_a_run_checks_each_config_once(checks, name):
    """The scenario and its configs reach load_scenario, simulate's and build_diagram's checks and the systems that
    take them (the law, the adapter, the estimator, the guard): each set of values is checked once. (The controller
    the diagram builds with its correction's self-motion resolved is another set of values, checked once too.)"""
    scenario = load_scenario(ROOT / "diagrams" / f"{name}.yaml", ["simulation_duration=0.5"])
    validated(scenario)  # simulate's own check, before it builds the diagram
    build_diagram(scenario)
    assert checks, "no config was checked"
    assert checks[("Scenario", repr(scenario))] == 1
    assert checks[("AdaptiveFuzzy", repr(scenario.controller))] == 1
    assert checks[("ForceLoopConfig", repr(scenario.force_loop))] == 1
    twice = {key[0]: count for key, count in checks.items() if count > 1}
    assert not twice, f"checked more than once: {twice}"


def test_a_value_changed_after_its_check_is_checked_again():
    """The memory of a passed check is the values themselves: a field changed in place afterwards (a list entry of
    a nested config) fails the next entry point's check, and a new config made by dataclasses.replace is checked."""
    scenario = load_scenario(ROOT / "diagrams" / "paper_fig3.yaml")
    scenario.controller.sliding_slope[0] = -1.0
    with pytest.raises(ScenarioError, match=r"controller\.sliding_slope"):
        validated(scenario)
    with pytest.raises(ScenarioError, match=r"controller\.sliding_slope"):
        build_diagram(scenario)
    scenario.controller.sliding_slope[0] = 12.0
    assert validated(scenario) is scenario
    with pytest.raises(ScenarioError, match=r"force_loop\.eta"):
        validated(dataclasses.replace(scenario, force_loop=dataclasses.replace(scenario.force_loop, eta=-1.0)))
