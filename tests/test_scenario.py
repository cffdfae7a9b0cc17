"""The scenario schema: files, overrides, and clear errors naming the field."""

import logging
import re
from pathlib import Path

import pytest

from drake_afc.scenario import JointInverseDynamics, Scenario, _move_fields, load_scenario
from drake_afc.sweep import load_sweep
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, Oracle
from drake_afc.systems.reference_controller_config import ReferenceImpedance
from drake_afc.validation import ScenarioError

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


SCENARIO_FILES = sorted(p for p in Path("diagrams").glob("*.yaml") if "base:" not in p.read_text())
SWEEP_FILES = sorted(p for p in Path("diagrams").glob("*.yaml") if "base:" in p.read_text())


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.name)
def test_every_shipped_scenario_loads(path):
    load_scenario(path).validate()


@pytest.mark.parametrize("path", SWEEP_FILES, ids=lambda p: p.name)
def test_every_case_of_every_shipped_sweep_loads(path):
    assert load_sweep(path).cases  # load_sweep loads (and validates) every case's scenario


@pytest.mark.parametrize("override, message", [
    # wrong types: the field and what it takes
    ("surface.stiffness='300'", r"surface\.stiffness must be a number, got '300'"),
    ("robot=null", r"robot must be a mapping of fields, got None"),
    ("robot.link_mass_scale=[1, 1, a, 1, 1, 1, 1]", r"robot\.link_mass_scale\[2\] must be a number, got 'a'"),
    ("name=5", r"name must be a string, got 5"),
    ("output.record_replay=1", r"output\.record_replay must be true or false, got 1"),
    ("controller=!AdaptiveFuzzy {premise: {num_rules: 2.5}}",
     r"controller\.premise\.num_rules must be an integer, got 2\.5"),
    ("force_sensor.seed=1.0", r"force_sensor\.seed must be an integer"),
    ("robot=!Foo {}", r"robot takes no !Foo tag"),
    # non-finite and out-of-range values: the field and its range
    ("surface.static_friction=.inf", r"surface\.static_friction must be >= 0\.05"),
    ("output.replay_frames_per_second=.inf", r"output\.replay_frames_per_second must be in \(0, 1000\], got inf"),
    ("surface.stiffness=-300", r"surface\.stiffness must be > 0 N/m, got -300"),
    ("robot.payload_mass=-1", r"robot\.payload_mass must be in \[0, 100\] kg, got -1"),
    ("robot.payload_mass=.nan", r"robot\.payload_mass must be in \[0, 100\] kg, got nan"),
    ("force_loop.eta=0", r"force_loop\.eta must be > 0, got 0"),
    ("force_loop.desired_force=-5", r"force_loop\.desired_force must be >= 0, got -5"),
    ("force_loop.estimate_stiffness=1", r"force_loop\.estimate_stiffness must be true or false"),
    ("controller=!AdaptiveFuzzy {premise: {num_rules: 1}}",
     r"controller\.premise\.num_rules must be an integer in \[2, 400\], got 1"),
    ("controller=!AdaptiveFuzzy {premise: {num_rules: 100000}}",
     r"controller\.premise\.num_rules must be an integer in \[2, 400\]"),
    ("robot.initial_joint_positions_deg=[10, 20, 30, 10, 50, 200, 70]",
     r"robot\.initial_joint_positions_deg must lie within the joint limits of iiwa14: joint 6 in \[-120\.0, 120\.0\] "
     r"deg, got 200"),
    ("robot.tool_length=0.001", r"robot\.tool_length must be in \[0\.02, 1\] m, got 0\.001"),
    ("control_period=0", r"control_period must be in \[1e-05, 0\.01\] s or null, got 0"),
    ("controller=!AdaptiveFuzzy {null_task: {joint_limit_gain: 0}}",
     r"controller\.null_task\.joint_limit_gain must be > 0, got 0"),
    ("surface.normal=[0, 0, 0]", r"surface\.normal must have a nonzero length, got \[0\.0, 0\.0, 0\.0\]"),
    ("surface.normal=[0, 0]", r"surface\.normal must be 3 finite numbers"),
    ("force_sensor.seed=-1", r"force_sensor\.seed must be an integer >= 0, got -1"),
    ("plant.penetration_allowance=0", r"plant\.penetration_allowance must be > 0 m"),
    ("plant.discrete_contact_approximation=foo", r"plant\.discrete_contact_approximation must be one of"),
    ("simulator.integration_scheme=rk99", r"simulator\.integration_scheme must be one of .*'runge_kutta3'"),
    ("simulator.accuracy=2", r"simulator\.accuracy must be in \(0, 1\], got 2"),
    ("simulator.start_time=1", r"simulator\.start_time must be 0 s"),
    ("simulator.max_step_size=.inf", r"simulator\.max_step_size must be in \[1e-06, 1\] s, got inf"),
    # unknown names
    ("controller=!NoSuchController {}", r"controller has unknown type !NoSuchController \(choose one of: "
                                        r"!ReferenceImpedance, !JointInverseDynamics, !AdaptiveFuzzy, !Oracle\)"),
    ("robot.model=ur5", r"robot\.model must be one of 'iiwa14', got 'ur5'"),
])
def test_each_bad_field_gets_a_one_line_message_with_its_range(override, message):
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(PAPER, [override])
    assert "\n" not in str(info.value)


def test_a_missing_model_file_is_named(monkeypatch, tmp_path):
    import drake_afc.plant_builder as plant_builder

    load_scenario(PAPER)  # the shipped files are there
    monkeypatch.setattr(plant_builder, "MODELS_DIR", tmp_path)
    with pytest.raises(ScenarioError, match=r"robot\.model 'iiwa14': model file .*iiwa14\.sdf does not exist"):
        load_scenario(PAPER)


def test_integers_nulls_and_tags_keep_loading():
    assert load_scenario(PAPER, ["max_wall_time=1e-4"]).max_wall_time == 1e-4  # YAML 1.2 float, no dot
    assert load_scenario(PAPER, ["surface.stiffness=3E2"]).surface.stiffness == 300.0
    scenario = load_scenario(PAPER, ["surface.stiffness=1000", "surface.position=null", "max_wall_time=null",
                                     "controller=!Oracle {damping: {null_space: 3}}", "robot.model=iiwa14"])
    assert scenario.surface.stiffness == 1000.0 and isinstance(scenario.surface.stiffness, float)
    assert scenario.surface.position is None and scenario.max_wall_time is None
    assert isinstance(scenario.controller, Oracle) and scenario.controller.damping.null_space == 3.0


def test_a_malformed_yaml_message_is_one_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("surface:\n  stiffness: [1,\n  normal: {\n")
    with pytest.raises(ScenarioError, match="not valid YAML") as info:
        load_scenario(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text", ["!0", "!AdaptiveFuzzy {}", "!Tag [1, 2]"])
def test_a_tagged_document_is_a_scenario_error(text):
    """A top-level tag names no variant: a ScenarioError, not PyYAML's ConstructorError (found by hypothesis)."""
    with pytest.raises(ScenarioError, match="untagged YAML mapping"):
        load_scenario(text=text)


def test_the_press_and_slide_scenario_is_the_paper_scenario_with_a_slide():
    import dataclasses

    from pydrake.common.yaml import yaml_dump_typed

    paper, slide = load_scenario(PAPER), load_scenario("diagrams/press_and_slide.yaml")
    assert slide.trajectory.slide == [0.0, 0.1, 0.0] and slide.simulation_duration == 7.0
    same = dataclasses.replace(slide, name=paper.name, simulation_duration=paper.simulation_duration,
                               trajectory=dataclasses.replace(slide.trajectory, slide=[0.0, 0.0, 0.0]))
    assert yaml_dump_typed(same) == yaml_dump_typed(paper)


def test_a_retired_controller_field_at_its_former_value_loads_with_a_warning(tmp_path, caplog):
    """An older scenario file that still sets a removed knob at the one value it ran at gives the scenario without it
    (and says so); any other value is an error naming the field and what the controller does now."""
    import dataclasses

    from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy

    retired = AdaptiveFuzzy.RETIRED_FIELDS
    assert not set(retired) & {f.name for f in dataclasses.fields(AdaptiveFuzzy)}
    old = tmp_path / "old.yaml"
    old.write_text("controller: !AdaptiveFuzzy\n  null_task: {reference: N1}\n" + "".join(
        f"  {name}: {'null' if value is None else value}\n" for name, (value, _) in retired.items()))
    with caplog.at_level("WARNING", logger="drake_afc.scenario"):
        scenario = load_scenario(old)
    n1 = load_scenario(text="controller: !AdaptiveFuzzy {null_task: {reference: N1}}")
    assert scenario.controller == n1.controller
    assert all(f"controller.{name} was removed" in caplog.text for name in retired)
    with pytest.raises(ScenarioError, match=r"controller\.adaptation_ramp was removed \(the weights .*got \[0\.2, 1\]"):
        load_scenario(old, overrides=["controller.adaptation_ramp=[0.2, 1]"])
    with pytest.raises(ScenarioError, match=r"controller\.null_joint2_reference was removed"):
        load_scenario(overrides=["controller=!Oracle {null_joint2_reference: ideal_at_activation}"])


def test_a_partial_group_keeps_the_other_fields_of_the_group():
    """A controller group given in part, in a file or by a dotted override, keeps its other fields (and the other
    groups) at their defaults; a second override into the same group keeps the first."""
    from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, Damping

    defaults = AdaptiveFuzzy()
    scenario = load_scenario(text="controller: !AdaptiveFuzzy {damping: {rate_limit: 0}}")
    assert scenario.controller.damping == Damping(rate_limit=0.0)
    assert scenario.controller.damping.task == defaults.damping.task
    assert scenario.controller.null_task == defaults.null_task
    overridden = load_scenario(PAPER, ["controller.damping.rate_limit=0", "controller.damping.rate_floor=5"])
    assert overridden.controller.damping == Damping(rate_limit=0.0, rate_floor=5.0)
    assert overridden.controller.adaptation == defaults.adaptation
    oracle = load_scenario(PAPER, ["controller=!Oracle {}", "controller.null_task.reference=N1"])
    assert isinstance(oracle.controller, Oracle) and oracle.controller.null_task.reference == "N1"
    assert oracle.controller.null_task.joint2_gain == defaults.null_task.joint2_gain


def _moved_cases():
    from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, TaskNullLawConfig

    shared = TaskNullLawConfig.MOVED_FIELDS
    return ([("AdaptiveFuzzy", old, new) for old, new in AdaptiveFuzzy.MOVED_FIELDS.items()]
            + [("Oracle", old, new) for old, new in shared.items()])


def _at(config, dotted: str):
    for part in dotted.split("."):
        config = getattr(config, part)
    return config


@pytest.mark.parametrize("tag, old, new", _moved_cases())
def test_a_moved_controller_field_loads_at_its_new_place_with_a_warning(tag, old, new, caplog):
    """The flat fields of before the grouping, in a file or in an override, are read at their new place (an older
    scenario file or run folder loads as it ran) and the warning names it."""
    import yaml

    value = _at(AdaptiveFuzzy() if tag == "AdaptiveFuzzy" else Oracle(), new)
    text = yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()
    with caplog.at_level(logging.WARNING, logger="drake_afc.scenario"):
        scenario = load_scenario(text=f"controller: !{tag} {{{old}: {text}}}")
    assert _at(scenario.controller, new) == value
    assert f"controller.{old} moved to controller.{new}" in caplog.text
    assert _at(load_scenario(PAPER, [f"controller=!{tag} {{}}", f"controller.{old}={text}"]).controller, new) == value
    # where it lands, with a value no default has (the load above reads the default, which alone cannot tell)
    document = {"controller": {"_tag": tag, old: "sentinel"}}
    assert _move_fields(Scenario, document, "")
    node = document["controller"]
    for part in new.split("."):
        node = node[part]
    assert node == "sentinel"
    assert old not in document["controller"] or old == new.split(".")[0]  # (premise: the old name is a group's)


def test_an_older_controller_section_loads_as_the_grouped_one():
    """A controller section written with the flat names gives the same config as the grouped one; a value given at
    both places is an error."""
    old = load_scenario(text="controller: !AdaptiveFuzzy {premise: time, num_rules: 5, task_damping: [1, 2, 3, 4, 5, "
                             "6], null_damping: 30, adapt: false, damping_rate_limit: 0, weight_init: nominal_prior}")
    new = load_scenario(text="controller: !AdaptiveFuzzy {premise: {kind: time, num_rules: 5}, adaptation: {enabled: "
                             "false}, damping: {task: [1, 2, 3, 4, 5, 6], null_space: 30, rate_limit: 0}, "
                             "initial_weights: {kind: nominal_prior}}")
    assert old.controller == new.controller
    assert old.controller != AdaptiveFuzzy()
    with pytest.raises(ScenarioError, match=r"controller\.task_damping moved to controller\.damping\.task, which is "
                                            r"set too"):
        load_scenario(text="controller: !AdaptiveFuzzy {task_damping: [1, 2, 3, 4, 5, 6], damping: {task: [1, 1, 1, "
                           "1, 1, 1]}}")


def test_moved_fields_name_fields_that_exist():
    """Every MOVED_FIELDS entry leads to a field of its class, and no old name is a field still (but "premise",
    the kind's string before, a group now)."""
    import dataclasses

    from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, Oracle, TaskNullLawConfig

    assert TaskNullLawConfig.MOVED_FIELDS.items() <= AdaptiveFuzzy.MOVED_FIELDS.items()
    assert Oracle.MOVED_FIELDS == TaskNullLawConfig.MOVED_FIELDS
    for schema in (AdaptiveFuzzy, Oracle):
        config = schema()
        assert not (set(schema.MOVED_FIELDS) & {f.name for f in dataclasses.fields(schema)}) - {"premise"}
        assert not set(schema.MOVED_FIELDS) & set(schema.RETIRED_FIELDS)
        for new in schema.MOVED_FIELDS.values():
            *groups, name = new.split(".")
            group = config
            for part in groups:
                group = getattr(group, part)
            assert dataclasses.is_dataclass(group) and name in {f.name for f in dataclasses.fields(group)}, new
    assert load_scenario(PAPER, ["controller.premise=time"]).controller.premise.kind == "time"  # moved, read there
    assert load_scenario(PAPER, ["controller.premise.kind=time"]).controller.premise.kind == "time"
    with pytest.raises(ScenarioError, match=r"controller\.num_rules is not a known field"):  # never an Oracle's
        load_scenario(text="controller: !Oracle {num_rules: 9}")
