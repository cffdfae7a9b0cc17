"""The scenario schema: files, overrides, and clear errors naming the field."""

import pytest

from drake_afc.scenario import (JointInverseDynamics, ReferenceImpedance, Scenario, ScenarioError,
                                load_scenario)

PAPER = "diagrams/paper_fig3.yaml"


def test_paper_file_loads():
    scenario = load_scenario(PAPER)
    assert scenario.name == "paper_fig3"
    assert scenario.surface.stiffness == 300.0
    assert scenario.simulator.integration_scheme == "runge_kutta3"
    assert scenario.simulator.use_error_control
    assert scenario.plant.time_step == 0.0 and scenario.plant.contact_model == "point"


def test_overrides_reach_nested_fields_and_keep_the_rest():
    scenario = load_scenario(PAPER, ["surface.stiffness=1000", "robot.payload_mass=2",
                                     "robot.link_mass_scale=[1.2, 1.2, 1.2, 1.2, 1.2, 1.2, 1.2]",
                                     "simulator.max_step_size=0.01", "simulation_duration=0.3"])
    assert scenario.surface.stiffness == 1000.0
    assert scenario.surface.normal == [0.0, 0.0, -1.0]  # untouched sibling
    assert scenario.robot.payload_mass == 2.0 and scenario.robot.link_mass_scale == [1.2] * 7
    assert scenario.simulator.max_step_size == 0.01
    assert scenario.simulator.integration_scheme == "runge_kutta3"
    assert scenario.simulation_duration == 0.3


def test_override_inside_variant_keeps_its_type_and_other_fields():
    base = load_scenario(PAPER, ["controller=!ReferenceImpedance {position_stiffness: 50}"])
    assert isinstance(base.controller, ReferenceImpedance)
    scenario = load_scenario(PAPER, ["controller=!ReferenceImpedance {position_stiffness: 50}",
                                     "controller.null_damping=3"])
    assert isinstance(scenario.controller, ReferenceImpedance)
    assert scenario.controller.null_damping == 3.0
    assert scenario.controller.position_stiffness == base.controller.position_stiffness


def test_variant_can_be_switched_by_tag():
    scenario = load_scenario(PAPER, ["controller=!JointInverseDynamics {kp: 100}"])
    assert isinstance(scenario.controller, JointInverseDynamics) and scenario.controller.kp == 100.0


@pytest.mark.parametrize("override, field", [
    ("surface.stiffness=-1", "surface.stiffness"),
    ("robot.link_mass_scale=[0, 1, 1, 1, 1, 1, 1]", "robot.link_mass_scale"),
    ("robot.link_mass_scale=[1, 1]", "robot.link_mass_scale"),
    ("simulation_duration=0", "simulation_duration"),
    ("simulation_duration=-2", "simulation_duration"),
    ("robot.payload_mass=-0.5", "robot.payload_mass"),
    ("force_loop.eta=-1", "force_loop.eta"),
    ("trajectory.contact_time=0", "trajectory.contact_time"),
    ("surface.normal=[0, 0, 0]", "surface.normal"),
    ("plant.time_step=0.001", "plant.time_step"),
    ("controller.damping_ratio=0", "controller.damping_ratio"),
    ("surface.foo=1", "surface.foo"),
    ("nonsense=1", "nonsense"),
    ("controller=!NoSuchController {}", "controller"),
    ("surface.stiffness=abc", "surface.stiffness"),
    ("surface.stiffness=.nan", "surface.stiffness"),
])
def test_bad_values_are_rejected_naming_the_field(override, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        load_scenario(PAPER, [override])


def test_unknown_key_in_a_file_names_its_full_path(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("surface:\n  stifness: 300\n")
    with pytest.raises(ScenarioError, match=r"surface\.stifness is not a known field"):
        load_scenario(path)


def test_wrong_type_and_malformed_yaml(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("robot:\n  initial_joint_positions_deg: 3\n")
    with pytest.raises(ScenarioError):
        load_scenario(path)
    path.write_text("surface: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="key.path=value"):
        load_scenario(PAPER, ["surface.stiffness"])


def test_defaults_are_valid():
    Scenario().validate()


def test_wall_time_budget_stops_a_run_with_an_error_naming_the_budget():
    from drake_afc.simulation import simulate

    with pytest.raises(ScenarioError, match="max_wall_time"):
        load_scenario(PAPER, ["max_wall_time=-1"]).validate()
    scenario = load_scenario(PAPER, ["controller=!ReferenceImpedance {}", "output.record_replay=false",
                                     "max_wall_time=0.3"])
    with pytest.raises(RuntimeError, match=r"wall-time budget max_wall_time = 0.3 s exceeded at t = "):
        simulate(scenario)


def test_contact_threshold_must_clear_sensor_noise_and_bias():
    with pytest.raises(ScenarioError, match=r"force_loop\.contact_threshold must exceed .* = 0\.5 N"):
        load_scenario(PAPER, ["force_sensor.noise_std=0.1"]).validate()
    with pytest.raises(ScenarioError, match=r"force_loop\.contact_threshold"):
        load_scenario(PAPER, ["force_sensor.bias=[0, 0, 0.2, 0, 0, 0]"]).validate()
    load_scenario(PAPER, ["force_sensor.noise_std=0.1", "force_loop.contact_threshold=0.55"]).validate()
    load_scenario(PAPER, ["force_sensor.noise_std=0.1", "force_loop.enabled=false"]).validate()
