"""The scenario schema: everything a run can vary, as dataclasses read by ``yaml_load_typed``.

A scenario file (``diagrams/*.yaml``), a ``--set key=value`` override and Python code all reach the same
fields. Drake's own ``SimulatorConfig`` and ``MultibodyPlantConfig`` are embedded. The controller is a tagged
choice (``controller: !ReferenceImpedance {...}``).

Units are SI (m, s, N, kg, rad) unless a field name says otherwise (``_deg``).
"""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.
import dataclasses
import logging
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from drake_afc.math.delayed_tick import MAX_DELAY_TICKS
from drake_afc.math.faults import FaultsConfig
from drake_afc.math.force_loop import ForceLoopConfig
from drake_afc.math.trajectory import tangential_slide
from drake_afc.station_config import RobotConfig, SurfaceConfig
from drake_afc.systems.force_sensor_config import ForceSensorConfig
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, Oracle
from drake_afc.systems.projector_config import ProjectorConfig
from drake_afc.systems.reference_controller_config import ReferenceImpedance
from drake_afc.systems.singularity_guard import SingularityGuardConfig
from drake_afc.validation import (
    MAX_GAIN,
    MAX_SHOWN_VALUE,
    MIN_IK_STEP,
    ScenarioError,
    require,
    require_choice,
    require_finite_vector,
    require_non_negative,
    require_positive,
    require_range,
    shown,
    validated,
)

# The most steps JointInverseDynamics' IK pre-pass takes (simulation_duration / ik_step; ~50 us a step here).
MAX_IK_STEPS = 1e6
# A scenario or sweep file is read whole: larger ones are refused.
MAX_INPUT_FILE_BYTES = 1 << 20

_log = logging.getLogger(__name__)


@dataclass
class TrajectoryConfig:
    """The nominal task-space plan (docs/method.md (Initial error and its correction)): a rest-to-rest descent along the surface
    normal that reaches the surface at ``contact_time``, shifted by the paper's initial error."""

    contact_time: float = 3.0  # t_c (s), in [0.001, 10000]
    descent: float = 0.10  # h (m, in [0, 2]), travelled along surface.normal
    profile: str = "quintic"  # "quintic" (C2) or "cubic" (the paper's literal spline)
    # The initial error x(0) - x_d(0): position (m, 3 numbers in [-1, 1]) and a world-frame rotation vector (rad,
    # 3 finite numbers, length < pi). The defaults are
    # the paper's difference with the opposite sign: read as in docs/method.md (Initial error and its correction) it rotates the iiwa's tool
    # toward the stretched-elbow singularity (every controller then drives q4 through 0 within 0.1 s,
    # reaching 25 rad/s and 6x the torque limits); the same magnitudes (1.4 cm, 0.31 rad) with this sign
    # keep the arm away from it.
    initial_position_offset: list[float] = field(default_factory=lambda: [-0.0024, -0.0113, -0.0072])
    initial_rotation_offset: list[float] = field(default_factory=lambda: [-0.2363, -0.0105, 0.2043])
    # How the initial error is removed: "planned" (the desired pose starts at the robot's pose and reaches the
    # plan along a smooth trapezoid, drake_afc.math.trajectory.InitialErrorCorrection, whose duration follows from
    # the joint motion the correction needs: it cruises at correction_speed_fraction of the velocity limits of
    # the joint that needs most, with speed ramps of correction_ramp_time) or "step" (the paper's law: e(0) != 0,
    # s(0) = Lambda e(0)).
    initial_error_correction: str = "planned"
    correction_speed_fraction: float = 0.8  # in (0, 1]
    correction_ramp_time: float = 0.2  # s, > 0
    # A slide along the surface after the contact (a pressing task that also moves, e.g. polishing): E moves by
    # ``slide`` (m, world, 3 numbers in [-1, 1], in the surface plane: a component along surface.normal of up to 1 %
    # of its length is removed, more is an error) on a quintic rest-to-rest profile, starting ``slide_delay`` s
    # after contact_time and lasting ``slide_duration`` s, while the force loop keeps pressing. All zero: none.
    slide: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    slide_delay: float = 0.5  # s, >= 0
    slide_duration: float = 2.0  # s, > 0

    def validate(self, path: str = "trajectory") -> None:
        # Bounded so that the plan's polynomial coefficients (~ descent / contact_time^5) stay finite.
        require_range(self.contact_time, f"{path}.contact_time", 1e-3, 1e4, unit="s")
        require_range(self.descent, f"{path}.descent", 0.0, 2.0, unit="m")
        require_choice(self.profile, ("quintic", "cubic"), f"{path}.profile")
        require_finite_vector(self.initial_position_offset, 3, f"{path}.initial_position_offset", 1.0, "m")
        rot = require_finite_vector(self.initial_rotation_offset, 3, f"{path}.initial_rotation_offset")
        require(np.linalg.norm(rot) < math.pi, f"{path}.initial_rotation_offset",
                f"must be shorter than pi rad, got {self.initial_rotation_offset}")
        require_choice(self.initial_error_correction, ("planned", "step"), f"{path}.initial_error_correction")
        require_range(self.correction_speed_fraction, f"{path}.correction_speed_fraction", 0.0, 1.0, open_low=True)
        require_positive(self.correction_ramp_time, f"{path}.correction_ramp_time", "s")
        require_finite_vector(self.slide, 3, f"{path}.slide", 1.0, "m")
        require_range(self.slide_delay, f"{path}.slide_delay", 0.0, 1e4, unit="s")
        require_range(self.slide_duration, f"{path}.slide_duration", 1e-3, 1e4, unit="s")



@dataclass
class JointInverseDynamics:
    """Drake's C++ ``InverseDynamicsController`` (joint PID + inverse dynamics of the nominal model) tracking
    the nominal plan resolved to joints by closed-loop inverse kinematics. It has no force loop: after the
    contact time the resolved plan continues along the normal to ``press_depth`` below the surface."""

    kp: float = 400.0  # 1/s^2, in (0, MAX_GAIN]
    kd: float = 40.0  # 1/s, in (0, MAX_GAIN]
    ki: float = 0.0  # 1/s^3, in [0, MAX_GAIN]
    # m (in [0, 1]) beyond the surface plane after contact time (a stiffness guess: F_d/K_guess)
    press_depth: float = 0.01
    ik_gain: float = 20.0  # 1/s (in (0, MAX_GAIN]), closed-loop IK pre-pass
    ik_step: float = 1e-3  # s, in [MIN_IK_STEP, 0.1] (the pre-pass takes duration / ik_step steps)

    def validate(self, path: str = "controller") -> None:
        for name in ("kp", "kd", "ik_gain"):
            require_range(getattr(self, name), f"{path}.{name}", 0.0, MAX_GAIN, open_low=True)
        require_range(self.ki, f"{path}.ki", 0.0, MAX_GAIN)
        require_range(self.press_depth, f"{path}.press_depth", 0.0, 1.0, unit="m")
        require_range(self.ik_step, f"{path}.ik_step", MIN_IK_STEP, 0.1, unit="s")


ControllerConfig = typing.Union[ReferenceImpedance, JointInverseDynamics, AdaptiveFuzzy, Oracle]


# Allowed values of the embedded Drake configs' string fields (checked here so that a typo fails at load time).
DISCRETE_CONTACT_APPROXIMATIONS = ("", "tamsi", "sap", "similar", "lagged")
CONTACT_SURFACE_REPRESENTATIONS = ("triangle", "polygon")


def _default_plant_config() -> MultibodyPlantConfig:
    # Continuous plant, explicit point contact. A stiction tolerance of 1e-2 m/s (Drake's default is 1e-4)
    # keeps the regularised friction from forcing tiny steps on an error-controlled integrator (~50x fewer
    # steps measured on a 6 s contact run); with friction near zero the extra slip is negligible.
    return MultibodyPlantConfig(time_step=0.0, contact_model="point", stiction_tolerance=1e-2,
                                discrete_contact_approximation="")


def _default_simulator_config() -> SimulatorConfig:
    return SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=2e-3, accuracy=1e-5,
                           use_error_control=True, target_realtime_rate=0.0, publish_every_time_step=False)


def _validate_plant_config(plant: MultibodyPlantConfig, path: str = "plant") -> None:
    """Ranges: time_step = 0, contact_model "point", stiction_tolerance > 0 m/s, penetration_allowance > 0 m,
    sap_near_rigid_threshold >= 0, the string fields from the tuples above."""
    require(plant.time_step == 0.0, f"{path}.time_step",
            f"must be 0 (a continuous plant; the controllers' states are continuous), got {plant.time_step}")
    require(plant.contact_model == "point", f"{path}.contact_model",
            f"must be 'point' (K_e is a point-contact stiffness), got {plant.contact_model!r}")
    require_positive(plant.stiction_tolerance, f"{path}.stiction_tolerance", "m/s")
    require_positive(plant.penetration_allowance, f"{path}.penetration_allowance", "m")
    require_non_negative(plant.sap_near_rigid_threshold, f"{path}.sap_near_rigid_threshold")
    require_choice(plant.discrete_contact_approximation, DISCRETE_CONTACT_APPROXIMATIONS,
                   f"{path}.discrete_contact_approximation")
    require_choice(plant.contact_surface_representation, CONTACT_SURFACE_REPRESENTATIONS,
                   f"{path}.contact_surface_representation")


# The longest Drake's pacing (simulator.target_realtime_rate) may sleep before one step (s): Ctrl-C, SIGTERM and
# max_wall_time take effect between steps, so they wait this long at most.
MAX_PACED_STEP_SLEEP = 1.0


def _validate_simulator_config(simulator: SimulatorConfig, path: str = "simulator") -> None:
    """Ranges: integration_scheme one of Drake's GetIntegrationSchemes(), max_step_size in [1e-6, 1] s, accuracy in
    (0, 1], start_time = 0 (the scenario's times count from 0), target_realtime_rate 0 (as fast as possible) or
    at least max_step_size / MAX_PACED_STEP_SLEEP (a paced step sleeps up to max_step_size / rate)."""
    require_choice(simulator.integration_scheme, tuple(GetIntegrationSchemes()), f"{path}.integration_scheme")
    require_range(simulator.max_step_size, f"{path}.max_step_size", 1e-6, 1.0, unit="s")
    require_range(simulator.accuracy, f"{path}.accuracy", 0.0, 1.0, open_low=True)
    require(simulator.start_time == 0.0, f"{path}.start_time",
            f"must be 0 s (the scenario's times count from 0), got {simulator.start_time}")
    rate = require_non_negative(simulator.target_realtime_rate, f"{path}.target_realtime_rate")
    slowest = simulator.max_step_size / MAX_PACED_STEP_SLEEP
    require(rate == 0.0 or rate >= slowest, f"{path}.target_realtime_rate",
            f"must be 0 (as fast as possible) or at least {path}.max_step_size / {MAX_PACED_STEP_SLEEP:g} s = "
            f"{slowest:.3g} (slower, one step's pacing sleep would hold off Ctrl-C and max_wall_time), got {rate:g}")


@dataclass
class OutputConfig:
    """What a run records."""

    log_period: float = 2e-3  # s (in [1e-5, 10]), sampling of timeseries.npz
    record_replay: bool = True  # a Meshcat recording saved as replay.html
    replay_frames_per_second: float = 30.0  # in (0, 1000]

    def validate(self, path: str = "output") -> None:
        require_range(self.log_period, f"{path}.log_period", 1e-5, 10.0, unit="s")
        require_range(self.replay_frames_per_second, f"{path}.replay_frames_per_second", 0.0, 1e3, open_low=True)


MAX_NAME_LENGTH = 100


@dataclass
class Scenario:
    """One closed-loop run."""

    name: str = "unnamed"  # 1 to MAX_NAME_LENGTH printable characters (figure titles, metrics.json)
    simulation_duration: float = 6.0  # s, in (0, 10000]
    # Wall-clock budget of one run (s, > 0): a run still going after this long stops with an error naming the
    # simulated time it reached (a sweep records it as a failed case and goes on). None: no limit.
    max_wall_time: typing.Optional[float] = None
    # Sampled control (s), e.g. 0.001 for a robot's 1 kHz loop: the joint torque is computed at each tick and
    # held (zero-order hold), and the adaptive weights are discrete state advanced by a normalised forward-Euler
    # step at the ticks (adaptive_law.tick_normalisation), in [1e-5, 0.01] s; above 2 / damping.rate_limit the
    # diagram warns (the damping modes are unstable at such a tick). None: continuous-time control (the controller is evaluated at every integrator
    # stage).
    control_period: typing.Optional[float] = None
    # The loop delay (s, >= 0) the sampled law is designed for: the torque computed from the state at t_k acts on
    # the arm from t_k + control_delay (on a robot: up to two FRI steps, plus the tick's latency; drake-afc robot run
    # designs for at least two steps and a tick, HardwareStationConfig.loop_delay). With a delay the law caps
    # its damping rates and its weight step at the shares that keep the delayed tick's gain margin of 2
    # (drake_afc.math.delayed_tick; docs/method.md, "A loop delay"). It designs the law, it does not delay this
    # simulation's loop. Needs control_period and an AdaptiveFuzzy or Oracle controller with damping.rate_limit > 0;
    # at most 100 control periods. 0: the undelayed law.
    control_delay: float = 0.0
    robot: RobotConfig = field(default_factory=RobotConfig)
    surface: SurfaceConfig = field(default_factory=SurfaceConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    force_sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    force_loop: ForceLoopConfig = field(default_factory=ForceLoopConfig)
    controller: ControllerConfig = field(default_factory=ReferenceImpedance)
    projector: ProjectorConfig = field(default_factory=ProjectorConfig)
    # The Jacobian-transpose fallback blended in near singularities (drake_afc.systems.singularity_guard); it acts on
    # the task-space controllers (AdaptiveFuzzy, Oracle, ReferenceImpedance), not on JointInverseDynamics.
    singularity_guard: SingularityGuardConfig = field(default_factory=SingularityGuardConfig)
    plant: MultibodyPlantConfig = field(default_factory=_default_plant_config)
    simulator: SimulatorConfig = field(default_factory=_default_simulator_config)
    output: OutputConfig = field(default_factory=OutputConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)

    def validate(self) -> "Scenario":
        """Checks every field's range; raises ScenarioError "<dotted.field> must be <range>, got <value>"."""
        require(isinstance(self.name, str) and 0 < len(self.name) <= MAX_NAME_LENGTH and self.name.isprintable(),
                "name", f"must be 1 to {MAX_NAME_LENGTH} printable characters, got {shown(self.name)}")
        # scenario.yaml writes "1e5" unquoted (a string in YAML 1.1), which EXPONENT_FLOAT reads back as a number
        require(EXPONENT_FLOAT.match(self.name) is None, "name",
                f"must not be a number in exponent form (scenario.yaml would read it back as a number), got "
                f"{shown(self.name)}")
        require_range(self.simulation_duration, "simulation_duration", 0.0, 1e4, open_low=True, unit="s")
        if self.max_wall_time is not None:
            require_range(self.max_wall_time, "max_wall_time", 0.0, open_low=True, unit="s or null")
        if self.control_period is not None:
            require_range(self.control_period, "control_period", 1e-5, 0.01, unit="s or null")
        require_range(self.control_delay, "control_delay", 0.0, 1.0, unit="s")
        validated(self.robot)
        validated(self.surface)
        validated(self.trajectory)
        validated(self.force_sensor)
        validated(self.force_loop, "force_loop")
        require(isinstance(self.controller, typing.get_args(ControllerConfig)), "controller",
                f"must be one of {', '.join('!' + c.__name__ for c in typing.get_args(ControllerConfig))}, "
                f"got {type(self.controller).__name__}")
        validated(self.controller)
        if self.control_delay > 0.0:
            require(self.control_period is not None, "control_delay",
                    f"is designed for by the sampled law: set control_period, got {self.control_delay:g} s with a "
                    "continuous controller")
            require(isinstance(self.controller, (AdaptiveFuzzy, Oracle)), "control_delay",
                    f"is designed for by the Theorem-1 law (AdaptiveFuzzy, Oracle); {type(self.controller).__name__} "
                    f"has no delay design, got {self.control_delay:g} s")
            require(self.controller.damping.rate_limit > 0.0, "control_delay",
                    "is designed for through the damping rate limit: controller.damping.rate_limit must be > 0, got "
                    f"{self.controller.damping.rate_limit:g}")
            require(self.control_delay <= MAX_DELAY_TICKS * self.control_period, "control_delay",
                    f"must be at most {MAX_DELAY_TICKS:g} control periods "
                    f"({MAX_DELAY_TICKS * self.control_period:g} s), got {self.control_delay:g} s")
        if isinstance(self.controller, JointInverseDynamics):  # its pre-pass resolves the whole run, step by step
            steps = self.simulation_duration / self.controller.ik_step
            require(steps <= MAX_IK_STEPS, "controller.ik_step",
                    f"gives {steps:.3g} pre-pass steps over simulation_duration = {self.simulation_duration:g} s, more "
                    f"than {MAX_IK_STEPS:g} (about a minute before the run starts): a larger ik_step or a shorter run")
        validated(self.projector)
        validated(self.output)
        validated(self.singularity_guard, "singularity_guard")
        validated(self.faults, "faults")
        if self.force_loop.enabled:
            # Contact is detected by f > f_on: a threshold inside the sensor's noise (or below its bias) "detects"
            # contact in free space, switching the force loop on at t = 0. 5 sigma: ~3e-7 false triggers/sample.
            sensor = self.force_sensor
            floor = float(np.linalg.norm(sensor.bias[:3])) + 5.0 * sensor.noise_std
            ideal_sensor = sensor.noise_std == 0.0 and not any(sensor.bias[:3])
            require(ideal_sensor or self.force_loop.contact_threshold > floor,
                    "force_loop.contact_threshold",
                    f"must exceed |force_sensor.bias force| + 5 force_sensor.noise_std = {floor:.4g} N (else noise or "
                    f"bias trigger the contact detection in free space), got {self.force_loop.contact_threshold}")
        try:
            tangential_slide(self.trajectory.slide, self.surface.unit_normal())
        except ValueError as error:
            raise ScenarioError(str(error)) from None
        _validate_plant_config(self.plant)
        _validate_simulator_config(self.simulator)
        return self


# ---------------------------------------------------------------------------------------------------------
# Loading


class StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader without the YAML 1.1 surprises, which it reports as errors: a mapping that repeats a
    key (PyYAML keeps the last value silently) and a number that is not plain decimal: base 60 (``1:30``, read as
    90), a leading zero (``010``, octal: 8), ``0x10`` (16), ``0b11`` (3) and underscores (``1_000``). A number in
    exponent form without a dot (``1e-4``), a string in YAML 1.1, is read as the number (as YAML 1.2 and Drake's
    C++ parser do)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                if key_node.value in seen:
                    raise yaml.constructor.ConstructorError(None, None, f"duplicate key {shown(key_node.value)}",
                                                            key_node.start_mark)
                seen.add(key_node.value)
        return super().construct_mapping(node, deep)

    def construct_yaml_int(self, node):
        self._refuse_not_decimal(node)
        return super().construct_yaml_int(node)

    def construct_yaml_float(self, node):
        self._refuse_not_decimal(node)
        return super().construct_yaml_float(node)

    @staticmethod
    def _refuse_not_decimal(node):
        text = node.value.lstrip("+-")
        if ":" in text:
            kind = "base-60 number"
        elif "_" in text:
            kind = "number with underscores"
        elif re.match(r"0[0-9bBxXoO]", text):
            kind = {"b": "binary", "x": "hexadecimal"}.get(text[1].lower(), "octal") + " number"
        else:
            return
        raise yaml.constructor.ConstructorError(
            None, None, f"{shown(node.value)} is a YAML 1.1 {kind}, which is not accepted (write the value in plain "
            "decimal, without leading zeros)", node.start_mark)


StrictLoader.add_constructor("tag:yaml.org,2002:int", StrictLoader.construct_yaml_int)
StrictLoader.add_constructor("tag:yaml.org,2002:float", StrictLoader.construct_yaml_float)
# YAML 1.2 floats without a dot (1e-4, 2E5), which PyYAML's YAML 1.1 reads as strings but Drake's parser as numbers:
# read them as numbers in scenario and sweep files alike, so the type check below agrees with yaml_load_typed.
EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")
StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", EXPONENT_FLOAT, list("-+0123456789"))


def read_input_file(path, what: str) -> str:
    """The text of the input file ``path`` (``what``: "scenario file", "sweep file"). Raises ScenarioError naming
    it when it does not exist, is a folder, is larger than MAX_INPUT_FILE_BYTES or is not UTF-8 text."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"{what} {path} is a folder, not a file")
    if not path.exists():
        raise ScenarioError(f"{what} {path} does not exist")
    if not path.is_file():  # not opened: a FIFO would block the read until someone writes into it
        raise ScenarioError(f"{what} {path} is not a regular file (a FIFO, a socket or a device): write it to a file")
    if path.stat().st_size > MAX_INPUT_FILE_BYTES:
        raise ScenarioError(f"{what} {path} is larger than {MAX_INPUT_FILE_BYTES} bytes")
    data = path.read_bytes()
    try:
        if b"\0" in data:
            raise UnicodeError
        return data.decode("utf-8")
    except UnicodeError:
        raise ScenarioError(f"{what} {path} is not a text file (UTF-8 YAML)") from None


class _TagTolerantLoader(StrictLoader):
    """Reads Drake's ``!Tag`` variant syntax into {"_tag": name, ...} so keys can be checked by path."""


def _construct_tagged(loader, tag_suffix, node):
    data = loader.construct_mapping(node, deep=True) if isinstance(node, yaml.MappingNode) else {}
    return {"_tag": tag_suffix, **data}


_TagTolerantLoader.add_multi_constructor("!", _construct_tagged)


def _schema_fields(annotation) -> typing.Optional[dict]:
    """Field name -> type of a scenario dataclass or of an embedded Drake config (pybind ``__fields__``); None for
    anything else."""
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        return typing.get_type_hints(annotation)
    fields = getattr(annotation, "__fields__", None) if isinstance(annotation, type) else None
    if fields and all(hasattr(f, "name") and hasattr(f, "type") for f in fields):
        return {f.name: f.type for f in fields}
    return None


def _type_name(annotation) -> str:
    if annotation is float:
        return "a number"
    if annotation is int:
        return "an integer"
    if annotation is bool:
        return "true or false"
    if annotation is str:
        return "a string"
    if typing.get_origin(annotation) is list:
        return f"a list of {_type_name(typing.get_args(annotation)[0]).split(' ', 1)[1]}s"
    return "a mapping of fields"


def _check_value(annotation, value, where: str) -> None:
    """Checks a parsed YAML value against a field annotation before ``yaml_load_typed`` sees it, so that a wrong
    type is reported with the field's dotted path and the expected type (Drake's own errors name neither)."""
    if typing.get_origin(annotation) is typing.Union:
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        if value is None and len(options) < len(typing.get_args(annotation)):
            return  # Optional: null is allowed
        variants = [a for a in options if _schema_fields(a) is not None]
        if len(variants) > 1:
            _check_variant(variants, value, where)
            return
        annotation = options[0]  # e.g. Optional[SensorDropout]: one type, which takes no tag (as Drake reads it)
    fields = _schema_fields(annotation)
    if fields is not None:
        if isinstance(value, dict) and "_tag" in value:  # a tag chooses a variant; this field has none
            raise ScenarioError(f"{where} takes no !{str(value['_tag'])[:MAX_SHOWN_VALUE]} tag (it is a "
                                f"{annotation.__name__}, not a choice of types)")
        _check_variant([annotation], value, where)
        return
    if typing.get_origin(annotation) is list:
        require(isinstance(value, list), where, f"must be {_type_name(annotation)}, got {shown(value)}")
        (item,) = typing.get_args(annotation)
        for i, entry in enumerate(value):
            _check_value(item, entry, f"{where}[{i}]")
        return
    ok = {float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
          int: lambda v: isinstance(v, int) and not isinstance(v, bool),
          bool: lambda v: isinstance(v, bool),
          str: lambda v: isinstance(v, str)}.get(annotation)
    if ok is not None:
        require(ok(value), where, f"must be {_type_name(annotation)}, got {shown(value)}")


def _check_variant(schemas: list, value, where: str) -> None:
    """A mapping for one of ``schemas``: chosen by its ``!Tag``, or untagged the first one (Drake's rule)."""
    names = [s.__name__ for s in schemas]
    require(isinstance(value, dict), where, f"must be a mapping of fields{' (!' + ', !'.join(names) + ')' if len(names) > 1 else ''}, got {shown(value)}")
    schema, tag = _chosen_variant(schemas, value), value.get("_tag")
    if schema is None and len(schemas) > 1:
        raise ScenarioError(f"{where} has unknown type !{tag} (choose one of: {', '.join('!' + n for n in names)})")
    if schema is None:
        raise ScenarioError(f"{where} takes no !{tag} tag (it is a {names[0]})")
    _check_document(schema, value, where)


def _chosen_variant(schemas: list, value: dict):
    """The one of ``schemas`` a parsed mapping is read as: the one its ``!Tag`` names, untagged the first (Drake's
    rule); None for a tag that names none."""
    tag = value.get("_tag")
    return schemas[0] if tag is None else next((s for s in schemas if s.__name__ == tag), None)


def _check_document(schema, data: dict, path: str) -> None:
    """Rejects unknown keys, unknown variant tags and wrong types with the full dotted path of the field. A retired
    field (the schema's ``RETIRED_FIELDS``) at the one value it ran at is ignored with a warning (yaml_load_typed is
    told to skip keys without a field: only those reach it); at any other value it is an error saying why. (A
    moved field is at its new place by now: :func:`_move_fields`.)"""
    hints = _schema_fields(schema)
    retired = getattr(schema, "RETIRED_FIELDS", {})
    for key, value in data.items():
        if key == "_tag":
            continue
        where = f"{path}.{key}" if path else str(key)
        where = where if len(where) <= MAX_SHOWN_VALUE else shown(where)
        if key in retired and key not in hints:
            only, now = retired[key]
            if value != only:
                raise ScenarioError(f"{where} was removed ({now}); only its former value {only!r} is still accepted, "
                                    f"got {shown(value)}")
            _log.warning("%s was removed (%s): its value %r is what the controller does, remove the line", where, now,
                         only)
            continue
        if key not in hints:
            raise ScenarioError(f"{where} is not a known field (known fields here: {', '.join(hints)})")
        _check_value(hints[key], value, where)


def _variant_schema(annotation, value):
    """The config schema a parsed mapping ``value`` of a field typed ``annotation`` is read as (its ``!Tag``'s
    variant, untagged the first: Drake's rule), or None where the field is no config or the tag names none."""
    candidates = typing.get_args(annotation) if typing.get_origin(annotation) is typing.Union else (annotation,)
    options = [a for a in candidates if _schema_fields(a) is not None]
    return _chosen_variant(options, value) if options and isinstance(value, dict) else None


def _move_fields(schema, data: dict, path: str) -> bool:
    """Moves, in place, each key of ``data`` that the schema's ``MOVED_FIELDS`` (old name -> dotted path now) names
    to its place, with a warning naming it, and the same in every field that is a config; returns whether a key
    moved. An older file (or run folder) thus loads as it ran; a value given at both places is an error."""
    moved_any = False
    moved = getattr(schema, "MOVED_FIELDS", {})
    hints = _schema_fields(schema) or {}
    # the old keys first, all of them: an old name may be a group's now (premise: time -> premise: {kind: time})
    old = {key: data.pop(key) for key in list(data) if key in moved and not (key in hints
                                                                              and isinstance(data[key], dict))}
    for key, value in old.items():
        *groups, name = moved[key].split(".")
        node = data
        for group in groups:
            node = node.setdefault(group, {})
            require(isinstance(node, dict), f"{path}.{group}" if path else group,
                    f"must be a mapping of fields (the group {key} moved into), got {shown(node)}")
        where, now = (f"{path}.{key}", f"{path}.{moved[key]}") if path else (key, moved[key])
        require(name not in node, where, f"moved to {now}, which is set too: keep one")
        node[name] = value
        _log.warning("%s moved to %s: read there (write it there to silence this)", where, now)
        moved_any = True
    for key, value in data.items():
        if key != "_tag" and key in hints:
            inner = _variant_schema(hints[key], value)
            if inner is not None:
                moved_any |= _move_fields(inner, value, f"{path}.{key}" if path else str(key))
    return moved_any


class _TaggedDumper(yaml.SafeDumper):
    """Writes the ``{"_tag": name, ...}`` mappings of _TagTolerantLoader back in Drake's ``!Tag`` variant syntax."""


_TaggedDumper.add_representer(dict, lambda dumper, data: dumper.represent_mapping(
    f"!{data['_tag']}" if "_tag" in data else "tag:yaml.org,2002:map",
    {key: value for key, value in data.items() if key != "_tag"}))


def _parse_yaml_text(text: str, origin: str) -> dict:
    try:
        data = yaml.load(text, Loader=_TagTolerantLoader)
    except yaml.YAMLError as error:
        raise ScenarioError(f"{origin}: not valid YAML: {error}") from None
    if data is None:
        raise ScenarioError(f"{origin} is empty (a scenario is a YAML mapping of fields; {{}} keeps every default)")
    if not isinstance(data, dict):
        raise ScenarioError(f"{origin}: a scenario must be a YAML mapping, got {type(data).__name__}")
    if "_tag" in data:  # a tagged document ("!Tag ..."): the tag names no variant at the top level
        raise ScenarioError(f"{origin}: a scenario must be an untagged YAML mapping, got the tag !{data['_tag']}")
    return data


def _load_typed(text: str, origin: str, defaults: Scenario) -> Scenario:
    try:
        data = _parse_yaml_text(text, origin)
        if _move_fields(Scenario, data, ""):  # the document as it reads now
            text = yaml.dump(data, Dumper=_TaggedDumper)
        _check_document(Scenario, data, "")
        # (a key without a field is a retired one at its former value: _check_document rejects every other)
        return yaml_load_typed(schema=Scenario, data=text, defaults=defaults, allow_yaml_with_no_schema=True)
    except RecursionError:  # PyYAML recurses once per nesting level (5000 "[" exhaust the stack)
        raise ScenarioError(f"{origin}: not valid YAML: nested too deeply") from None
    except ScenarioError:
        raise
    except (RuntimeError, ValueError, TypeError, yaml.YAMLError) as error:
        raise ScenarioError(f"{origin}: {' '.join(str(error).split())}") from None


def _override_to_yaml(override: str, scenario: Scenario) -> str:
    """``a.b.c=value`` -> nested YAML, keeping the current variant tag of any variant on the path."""
    if "=" not in override:
        raise ScenarioError(f"override {shown(override)} must look like key.path=value")
    key, value = override.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ScenarioError(f"override {shown(override)} has an empty key")
    node: object = scenario
    chain = []
    for part in parts[:-1]:
        if not dataclasses.is_dataclass(node) or part not in {f.name for f in dataclasses.fields(node)}:
            raise ScenarioError(f"override {shown(key)}: {shown(part)} is not a known field")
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
        scenario = _load_typed(read_input_file(path, "scenario file"), str(path), scenario)
    if text is not None:
        scenario = _load_typed(text, "<text>", scenario)
    for override in overrides:
        scenario = _load_typed(_override_to_yaml(override, scenario), f"override {shown(override)}", scenario)
    return validated(scenario)
