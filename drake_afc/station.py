"""The station: everything that stands for the real robot cell, as one sub-diagram (Drake's MakeHardwareStation).

The simulated ``MultibodyPlant`` (arm, probe, surface; its SceneGraph), the wrist force sensor with its faults
(a sensor dropout), and the torque saturation at the actuators' effort limits are built into one ``Diagram``;
a controller sees only its exported ports, so "no controller holds the simulated plant" holds by structure.
The ports (:class:`Station`):

* ``actuation`` (7): the commanded joint torque (N m); saturated at the effort limits before the plant.
* ``state`` (14): the arm's [q (rad); qdot (rad/s)] (a robot's joint encoders).
* ``contact_wrench`` (6): the force sensor's sampled wrench at the tool point E, world frame, [N; N m].
* ``applied_torque`` (7): the torque the arm's actuators apply (the saturated command; a robot's torque sensors).
* ``query_object``, ``contact_results``: for visualisers (MeshcatVisualizer, ContactVisualizer), never for a
  controller: they are the simulation's ground truth.

The surface faults that act on the plant (the stiffness step and the surface retraction) are context edits of
the running simulation (drake_afc.plant_builder.set_surface_stiffness / set_surface_offset on ``Station.sim``).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Saturation

from drake_afc.math.faults import FaultsConfig, SensorDropout
from drake_afc.plant_builder import SimulationPlant, add_simulation_plant
from drake_afc.station_config import RobotConfig, SurfaceConfig
from drake_afc.systems.force_sensor import ForceSensor
from drake_afc.systems.force_sensor_config import ForceSensorConfig

__all__ = ["Station", "add_force_sensor", "add_station", "add_torque_saturation"]


class Station(Diagram):
    """The station's Diagram and, for setting up and inspecting a run (never for a controller), its parts:
    ``sim`` (the SimulationPlant), ``sensor`` and ``saturation``. Its ports (the module docstring says what
    each carries):

    .. pydrake_system::

        name: Station
        input_ports:
        - actuation
        output_ports:
        - state
        - contact_wrench
        - applied_torque
        - query_object
        - contact_results
    """

    def __init__(self, sim: SimulationPlant, sensor: ForceSensor, saturation: Saturation):
        super().__init__()
        self._sim, self._sensor, self._saturation = sim, sensor, saturation

    @property
    def sim(self) -> SimulationPlant:
        return self._sim

    @property
    def sensor(self) -> ForceSensor:
        return self._sensor

    @property
    def saturation(self) -> Saturation:
        return self._saturation


def add_force_sensor(builder: DiagramBuilder, sim: SimulationPlant, config: ForceSensorConfig | None = None, *,
                     dropout: SensorDropout | None = None, name: str = "force_sensor") -> ForceSensor:
    """Adds a wrist force/torque sensor measuring the contact wrench on the probe tip of ``sim`` (at the tool
    point E, world frame, N and N m) as ``config`` says (a ForceSensorConfig: sample period, Gaussian noise,
    constant bias; the default: noise-free at 1 kHz); ``dropout`` (a drake_afc.math.faults.SensorDropout)
    injects a NaN or frozen window. Wired to the plant's contact results and body poses."""
    config = ForceSensorConfig() if config is None else config
    sensor = builder.AddNamedSystem(name, ForceSensor(
        sim.tip_body.index(), sim.tool_frame.GetFixedPoseInBodyFrame().translation(), config.noise_std,
        config.bias, config.seed, config.sample_period, dropout))
    builder.Connect(sim.plant.get_contact_results_output_port(), sensor.GetInputPort("contact_results"))
    builder.Connect(sim.plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    return sensor


def add_torque_saturation(builder: DiagramBuilder, plant, model_instance, torque_port=None,
                          name: str = "torque_saturation") -> Saturation:
    """Adds a Saturation at the effort limits of ``model_instance``'s actuators (N m, from the model file)
    before the plant's actuation input, so the commanded torque reaching the arm never exceeds them whatever
    the plant does with limits; ``torque_port`` (if given) is connected to its input. Returns the Saturation."""
    limits = np.array([plant.get_joint_actuator(index).effort_limit()
                       for index in plant.GetJointActuatorIndices(model_instance)])
    if not np.all(np.isfinite(limits)) or np.any(limits <= 0):
        raise ValueError(f"the actuators of {plant.GetModelInstanceName(model_instance)} need finite positive "
                         f"effort limits to saturate at, got {limits}")
    saturation = builder.AddNamedSystem(name, Saturation(-limits, limits))
    if torque_port is not None:
        builder.Connect(torque_port, saturation.get_input_port())
    builder.Connect(saturation.get_output_port(), plant.get_actuation_input_port(model_instance))
    return saturation


def add_station(builder: DiagramBuilder, plant_config: MultibodyPlantConfig, robot: RobotConfig,
                surface: SurfaceConfig, surface_position, force_sensor: ForceSensorConfig | None = None,
                faults: FaultsConfig | None = None, name: str = "station") -> Station:
    """Builds the station (see the module docstring) and adds it to ``builder`` as ``name``.

    ``plant_config`` (continuous, point contact), ``robot`` (the arm model, its mass errors, the payload, the
    probe length and q(0), ``robot.initial_joint_positions_deg``) and ``surface`` (the half-space through
    ``surface_position``, m, world, with its stiffness K_e) describe the plant (drake_afc.plant_builder
    .add_simulation_plant); ``force_sensor`` the sensor; ``faults`` the sensor dropout and whether the surface
    is movable (a surface retraction). Returns the Station; connect a controller's torque to its
    ``actuation`` input and read ``state`` and ``contact_wrench``."""
    faults = FaultsConfig() if faults is None else faults
    inner = DiagramBuilder()
    sim = add_simulation_plant(inner, plant_config, robot, surface, surface_position,
                               movable_surface=faults.surface_retraction is not None)
    sim.plant.SetDefaultPositions(sim.arm, np.deg2rad(robot.initial_joint_positions_deg))
    sensor = add_force_sensor(inner, sim, force_sensor, dropout=faults.sensor_dropout)
    saturation = add_torque_saturation(inner, sim.plant, sim.arm)
    inner.ExportInput(saturation.get_input_port(), "actuation")
    inner.ExportOutput(sim.plant.get_state_output_port(sim.arm), "state")
    inner.ExportOutput(sensor.GetOutputPort("contact_wrench"), "contact_wrench")
    inner.ExportOutput(sim.plant.get_net_actuation_output_port(sim.arm), "applied_torque")
    inner.ExportOutput(sim.scene_graph.get_query_output_port(), "query_object")
    inner.ExportOutput(sim.plant.get_contact_results_output_port(), "contact_results")
    station = Station(sim, sensor, saturation)
    inner.BuildInto(station)
    station.set_name(name)
    return builder.AddSystem(station)
