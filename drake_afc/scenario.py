"""The scenario schema: everything a run can vary, as dataclasses read by ``yaml_load_typed``.

A scenario file (``diagrams/*.yaml``), a ``--set key=value`` override and Python code all reach the same
fields. Drake's own ``SimulatorConfig`` and ``MultibodyPlantConfig`` are embedded. The controller is a tagged
choice (``controller: !ReferenceImpedance {...}``).

Units are SI (m, s, N, kg, rad) unless a field name says otherwise (``_deg``).
"""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.
import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig

from drake_afc.adaptive_config import AdaptiveFuzzy, Oracle
from drake_afc.faults import FaultsConfig
from drake_afc.force_loop import ForceLoopConfig

PAPER_INITIAL_JOINT_POSITIONS_DEG = [10.0, 20.0, 30.0, 10.0, 50.0, 60.0, 70.0]


class ScenarioError(ValueError):
    """A scenario file or override is malformed or out of range; the message names the field."""


def _require(condition: bool, path: str, message: str) -> None:
    if not condition:
        raise ScenarioError(f"{path} {message}")


def _require_finite_vector(values, size: int, path: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    _require(array.shape == (size,), path, f"must have {size} entries, got {len(values)}")
    _require(bool(np.all(np.isfinite(array))), path, f"must be finite, got {list(values)}")
    return array


@dataclass
class RobotConfig:
    """The simulated arm. Mass errors and the payload apply to the simulated plant only, never to the
    nominal model the controllers know."""

    initial_joint_positions_deg: list[float] = field(
        default_factory=lambda: list(PAPER_INITIAL_JOINT_POSITIONS_DEG))
    # Factors on the mass and rotational inertia of iiwa_link_1 .. iiwa_link_7.
    link_mass_scale: list[float] = field(default_factory=lambda: [1.0] * 7)
    # An extra point-like mass (kg) rigidly attached at the tool point.
    payload_mass: float = 0.0
    # Flange face to the probe's tip centre (m), in [0.02, 1.0]; known to the controllers (their kinematics).
    tool_length: float = 0.05

    def validate(self, path: str = "robot") -> None:
        _require_finite_vector(self.initial_joint_positions_deg, 7, f"{path}.initial_joint_positions_deg")
        scale = _require_finite_vector(self.link_mass_scale, 7, f"{path}.link_mass_scale")
        _require(bool(np.all(scale > 0)), f"{path}.link_mass_scale", f"entries must be > 0, got {self.link_mass_scale}")
        _require(math.isfinite(self.payload_mass) and self.payload_mass >= 0, f"{path}.payload_mass",
                 f"must be >= 0 kg, got {self.payload_mass}")
        _require(math.isfinite(self.tool_length) and 0.02 <= self.tool_length <= 1.0, f"{path}.tool_length",
                 f"must be in [0.02, 1.0] m, got {self.tool_length}")


@dataclass
class SurfaceConfig:
    """The flat compliant environment and its contact parameters (unknown to the controllers except the
    geometry)."""

    # Unit normal pointing into the environment (the direction the robot presses), world frame.
    normal: list[float] = field(default_factory=lambda: [0.0, 0.0, -1.0])
    # A point of the top face, world frame (m). None: placed where the nominal plan ends, so that the tool
    # tip touches it exactly at trajectory.contact_time.
    position: typing.Optional[list[float]] = None
    # Point-contact stiffness K_e (N/m): the environment stiffness the force loop estimates.
    stiffness: float = 300.0
    # Hunt-Crossley dissipation d (s/m): force = K_e * depth * (1 + d * depth_rate). Small, to damp impacts.
    hunt_crossley_dissipation: float = 0.1
    # Coulomb friction of the tip-surface pair. Near zero, as in the paper's frictionless model.
    static_friction: float = 0.05
    dynamic_friction: float = 0.05
    # A step change of the material during the run (a second surface material): from
    # ``stiffness_step_time`` (s) on, the point stiffness is ``stiffness_after_step`` (N/m). None: no step.
    stiffness_step_time: typing.Optional[float] = None
    stiffness_after_step: typing.Optional[float] = None

    def validate(self, path: str = "surface") -> None:
        n = _require_finite_vector(self.normal, 3, f"{path}.normal")
        _require(np.linalg.norm(n) > 1e-9, f"{path}.normal", "must be nonzero")
        if self.position is not None:
            _require_finite_vector(self.position, 3, f"{path}.position")
        _require(math.isfinite(self.stiffness) and self.stiffness > 0, f"{path}.stiffness",
                 f"must be > 0 N/m, got {self.stiffness}")
        _require(math.isfinite(self.hunt_crossley_dissipation) and self.hunt_crossley_dissipation >= 0,
                 f"{path}.hunt_crossley_dissipation", f"must be >= 0 s/m, got {self.hunt_crossley_dissipation}")
        _require(self.dynamic_friction >= 0, f"{path}.dynamic_friction", f"must be >= 0, got {self.dynamic_friction}")
        _require(self.static_friction >= self.dynamic_friction, f"{path}.static_friction",
                 f"must be >= dynamic_friction ({self.dynamic_friction}), got {self.static_friction}")
        _require((self.stiffness_step_time is None) == (self.stiffness_after_step is None), f"{path}.stiffness_step_time",
                 "and stiffness_after_step must be given together")
        if self.stiffness_step_time is not None:
            _require(math.isfinite(self.stiffness_step_time) and self.stiffness_step_time > 0,
                     f"{path}.stiffness_step_time", f"must be > 0 s, got {self.stiffness_step_time}")
            _require(math.isfinite(self.stiffness_after_step) and self.stiffness_after_step > 0,
                     f"{path}.stiffness_after_step", f"must be > 0 N/m, got {self.stiffness_after_step}")

    def unit_normal(self) -> np.ndarray:
        n = np.asarray(self.normal, dtype=float)
        return n / np.linalg.norm(n)


@dataclass
class TrajectoryConfig:
    """The nominal task-space plan (equations.md §4.3, §8.2): a rest-to-rest descent along the surface
    normal that reaches the surface at ``contact_time``, shifted by the paper's initial error."""

    contact_time: float = 3.0  # t_c (s)
    descent: float = 0.10  # h (m), travelled along surface.normal
    profile: str = "quintic"  # "quintic" (C2) or "cubic" (the paper's literal spline)
    # The initial error x(0) - x_d(0): position (m) and a world-frame rotation vector (rad). The defaults are
    # the paper's difference with the opposite sign: read as in equations.md §8.2 it rotates the iiwa's tool
    # toward the stretched-elbow singularity (every controller then drives q4 through 0 within 0.1 s,
    # reaching 25 rad/s and 6x the torque limits); the same magnitudes (1.4 cm, 0.31 rad) with this sign
    # keep the arm away from it.
    initial_position_offset: list[float] = field(default_factory=lambda: [-0.0024, -0.0113, -0.0072])
    initial_rotation_offset: list[float] = field(default_factory=lambda: [-0.2363, -0.0105, 0.2043])

    def validate(self, path: str = "trajectory") -> None:
        _require(math.isfinite(self.contact_time) and self.contact_time > 0, f"{path}.contact_time",
                 f"must be > 0 s, got {self.contact_time}")
        _require(math.isfinite(self.descent) and self.descent >= 0, f"{path}.descent",
                 f"must be >= 0 m, got {self.descent}")
        _require(self.profile in ("quintic", "cubic"), f"{path}.profile",
                 f"must be 'quintic' or 'cubic', got {self.profile!r}")
        _require_finite_vector(self.initial_position_offset, 3, f"{path}.initial_position_offset")
        rot = _require_finite_vector(self.initial_rotation_offset, 3, f"{path}.initial_rotation_offset")
        _require(np.linalg.norm(rot) < math.pi, f"{path}.initial_rotation_offset", "must be shorter than pi rad")


@dataclass
class ForceSensorConfig:
    """The wrench sensor at the tool tip: contact results plus optional seeded Gaussian noise and bias."""

    noise_std: float = 0.0  # standard deviation of each force component (N); moments get noise_std * 0.01 m
    bias: list[float] = field(default_factory=lambda: [0.0] * 6)  # constant [force (N); moment (N m)]
    seed: int = 0
    sample_period: float = 1e-3  # the noise is redrawn every sample_period (s), held in between

    def validate(self, path: str = "force_sensor") -> None:
        _require(math.isfinite(self.noise_std) and self.noise_std >= 0, f"{path}.noise_std",
                 f"must be >= 0 N, got {self.noise_std}")
        _require_finite_vector(self.bias, 6, f"{path}.bias")
        _require(math.isfinite(self.sample_period) and self.sample_period > 0, f"{path}.sample_period",
                 f"must be > 0 s, got {self.sample_period}")


@dataclass
class ReferenceImpedance:
    """Operational-space impedance control with the exact nominal model (Khatib 1987): the baseline.

    Gains are accelerations per unit error (the task inertia Lambda_x multiplies them), so they are the
    squared natural frequencies of the decoupled channels. In ``force_mode: feedforward`` the normal
    direction is switched, smoothly over ``blend_time`` from the contact time on, to a pure force
    feed-forward F_d along the normal plus damping (hybrid force/motion control). In ``force_mode: track``
    the controller tracks the whole desired task state (e.g. the force loop's) and cancels the measured
    contact wrench.
    """

    position_stiffness: float = 100.0  # 1/s^2
    orientation_stiffness: float = 100.0  # 1/s^2
    damping_ratio: float = 1.0
    null_stiffness: float = 20.0  # 1/s^2, joint posture toward the initial configuration, null space only
    null_damping: float = 10.0  # 1/s
    force_mode: str = "feedforward"  # "feedforward" or "track"
    contact_normal_damping: float = 20.0  # 1/s, along the normal while pressing in feedforward mode
    blend_time: float = 0.1  # s

    def validate(self, path: str = "controller") -> None:
        for name in ("position_stiffness", "orientation_stiffness", "damping_ratio"):
            value = getattr(self, name)
            _require(math.isfinite(value) and value > 0, f"{path}.{name}", f"must be > 0, got {value}")
        for name in ("null_stiffness", "null_damping", "contact_normal_damping", "blend_time"):
            value = getattr(self, name)
            _require(math.isfinite(value) and value >= 0, f"{path}.{name}", f"must be >= 0, got {value}")
        _require(self.force_mode in ("feedforward", "track"), f"{path}.force_mode",
                 f"must be 'feedforward' or 'track', got {self.force_mode!r}")


@dataclass
class JointInverseDynamics:
    """Drake's C++ ``InverseDynamicsController`` (joint PID + inverse dynamics of the nominal model) tracking
    the nominal plan resolved to joints by closed-loop inverse kinematics. It has no force loop: after the
    contact time the resolved plan continues along the normal to ``press_depth`` below the surface."""

    kp: float = 400.0  # 1/s^2
    kd: float = 40.0  # 1/s
    ki: float = 0.0  # 1/s^3
    press_depth: float = 0.01  # m beyond the surface plane after contact time (a stiffness guess: F_d/K_guess)
    ik_gain: float = 20.0  # 1/s, closed-loop IK pre-pass
    ik_step: float = 1e-3  # s

    def validate(self, path: str = "controller") -> None:
        for name in ("kp", "kd", "ik_gain", "ik_step"):
            value = getattr(self, name)
            _require(math.isfinite(value) and value > 0, f"{path}.{name}", f"must be > 0, got {value}")
        for name in ("ki", "press_depth"):
            value = getattr(self, name)
            _require(math.isfinite(value) and value >= 0, f"{path}.{name}", f"must be >= 0, got {value}")


ControllerConfig = typing.Union[ReferenceImpedance, JointInverseDynamics, AdaptiveFuzzy, Oracle]


@dataclass
class ProjectorConfig:
    """The task/null-space decomposition shared by the controllers (drake_afc.decomposition)."""

    null_scaling: str = "mass"  # "mass" (Lambda_v = 1, equations.md D2) or "unit" (|Z| = 1)
    singular_threshold: float = 1e-3  # manipulability below which the task inverse is damped
    max_damping: float = 1e-4  # lambda^2 at zero manipulability

    def validate(self, path: str = "projector") -> None:
        _require(self.null_scaling in ("mass", "unit"), f"{path}.null_scaling",
                 f"must be 'mass' or 'unit', got {self.null_scaling!r}")
        _require(math.isfinite(self.singular_threshold) and self.singular_threshold >= 0, f"{path}.singular_threshold",
                 f"must be >= 0, got {self.singular_threshold}")
        _require(math.isfinite(self.max_damping) and self.max_damping >= 0, f"{path}.max_damping",
                 f"must be >= 0, got {self.max_damping}")


def _default_plant_config() -> MultibodyPlantConfig:
    # Continuous plant, explicit point contact. A stiction tolerance of 1e-2 m/s (Drake's default is 1e-4)
    # keeps the regularised friction from forcing tiny steps on an error-controlled integrator (~50x fewer
    # steps measured on a 6 s contact run); with friction near zero the extra slip is negligible.
    return MultibodyPlantConfig(time_step=0.0, contact_model="point", stiction_tolerance=1e-2,
                                discrete_contact_approximation="")


def _default_simulator_config() -> SimulatorConfig:
    return SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=2e-3, accuracy=1e-5,
                           use_error_control=True, target_realtime_rate=0.0, publish_every_time_step=False)


@dataclass
class OutputConfig:
    """What a run records."""

    log_period: float = 2e-3  # s, sampling of timeseries.npz
    record_replay: bool = True  # a Meshcat recording saved as replay.html
    replay_frames_per_second: float = 30.0

    def validate(self, path: str = "output") -> None:
        _require(math.isfinite(self.log_period) and self.log_period > 0, f"{path}.log_period",
                 f"must be > 0 s, got {self.log_period}")
        _require(self.replay_frames_per_second > 0, f"{path}.replay_frames_per_second",
                 f"must be > 0, got {self.replay_frames_per_second}")


@dataclass
class Scenario:
    """One closed-loop run."""

    name: str = "unnamed"
    simulation_duration: float = 6.0  # s
    # Wall-clock budget of one run (s): a run still going after this long stops with an error naming the
    # simulated time it reached (a sweep records it as a failed case and goes on). None: no limit.
    max_wall_time: typing.Optional[float] = None
    # Sampled control (s), e.g. 0.001 for a robot's 1 kHz loop: the joint torque is computed at each tick and
    # held (zero-order hold), and the adaptive weights are discrete state advanced by forward Euler at the
    # ticks. None: continuous-time control (the controller is evaluated at every integrator stage).
    control_period: typing.Optional[float] = None
    robot: RobotConfig = field(default_factory=RobotConfig)
    surface: SurfaceConfig = field(default_factory=SurfaceConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    force_sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    force_loop: ForceLoopConfig = field(default_factory=ForceLoopConfig)
    controller: ControllerConfig = field(default_factory=ReferenceImpedance)
    projector: ProjectorConfig = field(default_factory=ProjectorConfig)
    plant: MultibodyPlantConfig = field(default_factory=_default_plant_config)
    simulator: SimulatorConfig = field(default_factory=_default_simulator_config)
    output: OutputConfig = field(default_factory=OutputConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)

    def validate(self) -> "Scenario":
        _require(math.isfinite(self.simulation_duration) and self.simulation_duration > 0,
                 "simulation_duration", f"must be > 0 s, got {self.simulation_duration}")
        _require(self.max_wall_time is None or (isinstance(self.max_wall_time, (int, float))
                                                 and math.isfinite(self.max_wall_time) and self.max_wall_time > 0),
                 "max_wall_time", f"must be > 0 s or null, got {self.max_wall_time}")
        _require(self.control_period is None or (isinstance(self.control_period, (int, float))
                                                  and math.isfinite(self.control_period)
                                                  and 0 < self.control_period <= 0.01),
                 "control_period", f"must be in (0, 0.01] s or null, got {self.control_period}")
        self.robot.validate()
        self.surface.validate()
        self.trajectory.validate()
        self.force_sensor.validate()
        try:
            self.force_loop.validate("force_loop")
        except ValueError as error:
            raise ScenarioError(str(error)) from None
        try:
            self.controller.validate()
        except ValueError as error:
            raise ScenarioError(str(error)) from None
        self.projector.validate()
        self.output.validate()
        try:
            self.faults.validate("faults")
        except ValueError as error:
            raise ScenarioError(str(error)) from None
        if self.force_loop.enabled:
            # Contact is detected by f > f_on: a threshold inside the sensor's noise (or below its bias) "detects"
            # contact in free space, switching the force loop on at t = 0. 5 sigma: ~3e-7 false triggers/sample.
            sensor = self.force_sensor
            floor = float(np.linalg.norm(sensor.bias[:3])) + 5.0 * sensor.noise_std
            ideal_sensor = sensor.noise_std == 0.0 and not any(sensor.bias[:3])
            _require(ideal_sensor or self.force_loop.contact_threshold > floor,
                     "force_loop.contact_threshold",
                     f"must exceed |force_sensor.bias force| + 5 force_sensor.noise_std = {floor:.4g} N (else noise or "
                     f"bias trigger the contact detection in free space), got {self.force_loop.contact_threshold}")
        _require(self.plant.time_step == 0.0, "plant.time_step",
                 f"must be 0 (a continuous plant; the controllers' states are continuous), got {self.plant.time_step}")
        _require(self.plant.contact_model == "point", "plant.contact_model",
                 f"must be 'point' (K_e is a point-contact stiffness), got {self.plant.contact_model!r}")
        _require(self.plant.stiction_tolerance > 0, "plant.stiction_tolerance",
                 f"must be > 0 m/s, got {self.plant.stiction_tolerance}")
        _require(self.simulator.max_step_size > 0, "simulator.max_step_size",
                 f"must be > 0 s, got {self.simulator.max_step_size}")
        _require(self.simulator.accuracy > 0, "simulator.accuracy", f"must be > 0, got {self.simulator.accuracy}")
        return self


# ---------------------------------------------------------------------------------------------------------
# Loading


class _TagTolerantLoader(yaml.SafeLoader):
    """Reads Drake's ``!Tag`` variant syntax into {"_tag": name, ...} so keys can be checked by path."""


def _construct_tagged(loader, tag_suffix, node):
    data = loader.construct_mapping(node, deep=True) if isinstance(node, yaml.MappingNode) else {}
    return {"_tag": tag_suffix, **data}


_TagTolerantLoader.add_multi_constructor("!", _construct_tagged)


def _dataclass_for(annotation, tag: typing.Optional[str]):
    """The dataclass a field annotation (a dataclass, Optional or Union of dataclasses) holds for ``tag``."""
    if dataclasses.is_dataclass(annotation):
        return annotation
    options = [a for a in typing.get_args(annotation) if dataclasses.is_dataclass(a)]
    if tag is not None:
        for option in options:
            if option.__name__ == tag:
                return option
        return None
    return options[0] if len(options) == 1 else None


def _check_keys(schema, data, path: str) -> None:
    """Rejects unknown keys and unknown variant tags with the full dotted path of the offending field."""
    if not isinstance(data, dict):
        return
    hints = typing.get_type_hints(schema)
    for key, value in data.items():
        if key == "_tag":
            continue
        where = f"{path}.{key}" if path else key
        if key not in hints:
            known = ", ".join(f.name for f in dataclasses.fields(schema))
            raise ScenarioError(f"{where} is not a known field (known fields here: {known})")
        annotation = hints[key]
        if isinstance(value, dict):
            tag = value.get("_tag")
            sub = _dataclass_for(annotation, tag)
            if sub is None and tag is not None:
                names = [a.__name__ for a in typing.get_args(annotation) if dataclasses.is_dataclass(a)]
                raise ScenarioError(f"{where} has unknown type !{tag} (choose one of: {', '.join('!' + n for n in names)})")
            if sub is not None:
                _check_keys(sub, value, where)


def _parse_yaml_text(text: str, origin: str) -> dict:
    try:
        data = yaml.load(text, Loader=_TagTolerantLoader)
    except yaml.YAMLError as error:
        raise ScenarioError(f"{origin}: not valid YAML: {error}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{origin}: a scenario must be a YAML mapping, got {type(data).__name__}")
    return data


def _load_typed(text: str, origin: str, defaults: Scenario) -> Scenario:
    _check_keys(Scenario, _parse_yaml_text(text, origin), "")
    try:
        return yaml_load_typed(schema=Scenario, data=text, defaults=defaults)
    except (RuntimeError, ValueError, TypeError) as error:
        raise ScenarioError(f"{origin}: {error}") from None


def _override_to_yaml(override: str, scenario: Scenario) -> str:
    """``a.b.c=value`` -> nested YAML, keeping the current variant tag of any variant on the path."""
    if "=" not in override:
        raise ScenarioError(f"override {override!r} must look like key.path=value")
    key, value = override.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ScenarioError(f"override {override!r} has an empty key")
    node: object = scenario
    chain = []
    for part in parts[:-1]:
        if not dataclasses.is_dataclass(node) or part not in {f.name for f in dataclasses.fields(node)}:
            raise ScenarioError(f"override {key}: {part} is not a known field")
        hint = typing.get_type_hints(type(node))[part]
        node = getattr(node, part)
        is_variant = typing.get_origin(hint) is typing.Union and dataclasses.is_dataclass(node)
        chain.append((part, f"!{type(node).__name__} " if is_variant else ""))
    text = f"{parts[-1]}: {value}"
    for part, tag in reversed(chain):
        text = f"{part}: {tag}{{{text}}}"
    return text


def load_scenario(path: typing.Union[str, Path, None] = None, overrides: typing.Sequence[str] = (),
                  text: typing.Optional[str] = None) -> Scenario:
    """Reads a scenario file (or ``text``), applies ``key.path=value`` overrides, and validates it.

    Raises ScenarioError naming the field for unknown keys, wrong types and out-of-range values.
    """
    scenario = Scenario()
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ScenarioError(f"scenario file {path} does not exist")
        scenario = _load_typed(path.read_text(), str(path), scenario)
    if text is not None:
        scenario = _load_typed(text, "<text>", scenario)
    for override in overrides:
        scenario = _load_typed(_override_to_yaml(override, scenario), f"override {override!r}", scenario)
    return scenario.validate()
