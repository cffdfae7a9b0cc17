"""The simulated iiwa over LCM: the project's plant and wrist sensor (drake_afc.station's pieces) behind
drake-iiwa-driver's torque-only behaviour, speaking what the real arm's driver speaks.

Every ``period`` (the FRI step) it publishes ``lcmt_iiwa_status`` (q, qdot; the commanded and measured joint
torques with KUKA's sign, i.e. the negative of Drake's; the external joint torques J^T F with Drake's) and, with
``publish_force_torque``, the sensor's wrench as ``lcmt_force_torque`` (world frame, moments about E). It applies

    actuation = saturate(driver torque + g_KUKA(q))

to the arm: the driver torque is the latest ``lcmt_iiwa_command``'s (or its position hold,
drake_afc.torque_only_driver), g_KUKA the robot's own gravity compensation from the nominal arm and probe (KUKA's
model with the load data). What a real arm has and the nominal model lacks is optional (SimIiwaConfig): joint
friction (viscous and Coulomb, as an applied generalized force), the gears' reflected inertia (the actuators'
rotor inertia), noise on the measured and external joint torques, and a command delay.

The scene (surface, stiffness, q(0), the sensor's config) comes from the scenario the controller runs, so the
surface is where its plan expects it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from drake import lcmt_iiwa_status
from pydrake.manipulation import IiwaStatusSender
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmPublisherSystem
from pydrake.systems.primitives import (
    Adder,
    Demultiplexer,
    DiscreteTimeDelay,
    Gain,
    MatrixGain,
    Saturation,
    ZeroOrderHold,
)

from drake_afc.lcm_command_latch import LcmCommandLatch
from drake_afc.lcm_vectors import IIWA_COMMAND_SIZE, force_torque_serializer, vector_value
from drake_afc.plant_builder import SimulationPlant, add_simulation_plant, build_nominal_plant
from drake_afc.robot_wrench import ForceTorqueMessageEncoder
from drake_afc.scenario import Scenario
from drake_afc.sim_iiwa_lcm_config import DRIVER_HOLD_KD, DRIVER_HOLD_KP, SimIiwaConfig
from drake_afc.station import add_force_sensor, add_torque_saturation
from drake_afc.torque_only_driver import TorqueOnlyDriver, stable_hold_gains
from drake_afc.validation import validated

__all__ = ["SimIiwa", "build_sim_iiwa", "friction_torque", "JointTorqueNoise"]

NUM_JOINTS = 7


def friction_torque(qdot: np.ndarray, viscous: np.ndarray, coulomb: np.ndarray, coulomb_velocity: float) -> np.ndarray:
    """The joint friction torque (N m, opposing the motion): -viscous qdot - coulomb sat(qdot / coulomb_velocity)."""
    return -viscous * qdot - coulomb * np.clip(qdot / coulomb_velocity, -1.0, 1.0)


def torque_noise_sample(seed: int, index: int, std: float) -> np.ndarray:
    """The status's joint-torque noise of FRI step ``index`` (14: measured, external; N m): a pure function of
    (seed, index), as the force sensor's (drake_afc.systems.force_sensor.sensor_noise_sample)."""
    return np.random.default_rng([int(seed), int(index)]).standard_normal(2 * NUM_JOINTS) * std


class JointTorqueNoise(LeafSystem):
    """``noise`` (14, N m: on the measured, then the external joint torques), drawn every ``period`` s."""

    def __init__(self, period: float, std: float, seed: int = 0):
        super().__init__()
        self._std, self._seed = float(std), int(seed)
        self._xd = self.DeclareDiscreteState(np.concatenate([[0.0], torque_noise_sample(seed, 0, std)]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._draw)
        self.DeclareVectorOutputPort("noise", BasicVector(2 * NUM_JOINTS),
                                     lambda context, output: output.SetFromVector(
                                         context.get_discrete_state(self._xd).get_value()[1:]),
                                     prerequisites_of_calc={self.xd_ticket()})

    def _draw(self, context, discrete_state):
        index = context.get_discrete_state(self._xd).get_value()[0] + 1.0
        discrete_state.get_mutable_vector(self._xd).SetFromVector(
            np.concatenate([[index], torque_noise_sample(self._seed, int(index), self._std)]))


@dataclass
class SimIiwa:
    """The simulated robot's diagram and, for setting up and inspecting it, its parts."""

    diagram: object
    sim: SimulationPlant
    sensor: object
    driver: TorqueOnlyDriver
    status_publisher: object
    command_latch: LcmCommandLatch
    config: SimIiwaConfig
    kuka_model: object  # the plant g_KUKA comes from (kept alive: InverseDynamics holds a pointer to it)


def _state_rows(rows: str) -> np.ndarray:
    """The 7 x 14 matrix picking q ("q") or qdot ("v") out of [q; qdot]."""
    select = np.zeros((NUM_JOINTS, 2 * NUM_JOINTS))
    select[:, (0 if rows == "q" else NUM_JOINTS) + np.arange(NUM_JOINTS)] = np.eye(NUM_JOINTS)
    return select


def _add_friction(builder: DiagramBuilder, sim: SimulationPlant, config: SimIiwaConfig):
    """friction_torque as Drake's C++ systems on the arm's state into the plant's applied generalized force.
    Returns the friction's output port (7, N m)."""
    plant, state = sim.plant, sim.plant.get_state_output_port(sim.arm)
    if plant.num_velocities() != NUM_JOINTS:
        raise ValueError("joint friction needs a plant whose only velocities are the arm's (no movable surface)")
    viscous = builder.AddNamedSystem("viscous_friction", MatrixGain(
        -np.diag(config.viscous_friction) @ _state_rows("v")))
    builder.Connect(state, viscous.get_input_port())
    speed = builder.AddNamedSystem("coulomb_speed", MatrixGain(_state_rows("v") / config.coulomb_velocity))
    builder.Connect(state, speed.get_input_port())
    unit = builder.AddNamedSystem("coulomb_sign", Saturation(-np.ones(NUM_JOINTS), np.ones(NUM_JOINTS)))
    builder.Connect(speed.get_output_port(), unit.get_input_port())
    coulomb = builder.AddNamedSystem("coulomb_friction", MatrixGain(-np.diag(config.coulomb_friction)))
    builder.Connect(unit.get_output_port(), coulomb.get_input_port())
    total = builder.AddNamedSystem("friction", Adder(2, NUM_JOINTS))
    builder.Connect(viscous.get_output_port(), total.get_input_port(0))
    builder.Connect(coulomb.get_output_port(), total.get_input_port(1))
    builder.Connect(total.get_output_port(), plant.get_applied_generalized_force_input_port())
    return total.get_output_port()


def _joint_inertia(sim: SimulationPlant) -> np.ndarray:
    """The diagonal of the arm's mass matrix (kg m^2, reflected inertia included) at its default q."""
    context = sim.plant.CreateDefaultContext()
    return np.diag(sim.plant.CalcMassMatrix(context))[:NUM_JOINTS].copy()


def _plus(builder: DiagramBuilder, name: str, a, b):
    adder = builder.AddNamedSystem(name, Adder(2, a.size()))
    builder.Connect(a, adder.get_input_port(0))
    builder.Connect(b, adder.get_input_port(1))
    return adder.get_output_port()


def _negated(builder: DiagramBuilder, name: str, port):
    gain = builder.AddNamedSystem(name, Gain(-1.0, port.size()))
    builder.Connect(port, gain.get_input_port())
    return gain.get_output_port()


def build_sim_iiwa(scenario: Scenario, config: SimIiwaConfig, lcm, top_face) -> SimIiwa:
    """The simulated robot for ``scenario`` (its robot, surface at ``top_face`` (m, world: where its plan puts
    the surface, drake_afc.scenario_plan.surface_top_face), plant and force_sensor sections) on the LCM bus ``lcm``."""
    validated(config)
    if scenario.faults.surface_retraction is not None or scenario.faults.sensor_dropout is not None \
            or scenario.surface.stiffness_step_time is not None:
        raise ValueError("the LCM robot does not replay a scenario's faults or surface steps (its clock is not the "
                         "controller's): remove faults.* and surface.stiffness_step_time")
    builder = DiagramBuilder()
    sim = add_simulation_plant(builder, scenario.plant, scenario.robot, scenario.surface, top_face)
    sim.plant.SetDefaultPositions(sim.arm, np.deg2rad(scenario.robot.initial_joint_positions_deg))
    for index, inertia in zip(sim.plant.GetJointActuatorIndices(sim.arm), config.reflected_inertia):
        actuator = sim.plant.get_joint_actuator(index)
        actuator.set_default_gear_ratio(1.0)
        actuator.set_default_rotor_inertia(float(inertia))
    sensor = add_force_sensor(builder, sim, scenario.force_sensor)
    state = sim.plant.get_state_output_port(sim.arm)

    # the newest command, taken from the bus at each FRI step (drake_afc.lcm_command_latch: no extra steps)
    command_latch = builder.AddNamedSystem("command_latch", LcmCommandLatch(lcm, config.command_channel,
                                                                            config.period))
    command = command_latch.get_output_port()
    if config.command_delay_steps == 1:
        # sampled at each step (before a command arriving in that step), held over it: one step late
        delay = builder.AddNamedSystem("command_delay", ZeroOrderHold(config.period, vector_value(IIWA_COMMAND_SIZE)))
    elif config.command_delay_steps > 1:
        # its samples (taken the same way) come out delay - 1 updates later
        delay = builder.AddNamedSystem("command_delay", DiscreteTimeDelay(
            config.period, config.command_delay_steps - 1, vector_value(IIWA_COMMAND_SIZE)))
    if config.command_delay_steps > 0:
        builder.Connect(command, delay.get_input_port())
        command = delay.get_output_port()
    external = sim.plant.get_generalized_contact_forces_output_port(sim.arm)
    noise = None
    if config.torque_noise_std > 0:
        noise = builder.AddNamedSystem("torque_noise", JointTorqueNoise(config.period, config.torque_noise_std,
                                                                        config.noise_seed))
        split = builder.AddNamedSystem("torque_noise_split", Demultiplexer(2 * NUM_JOINTS, NUM_JOINTS))
        builder.Connect(noise.get_output_port(), split.get_input_port())
        external = _plus(builder, "external_torque_noise", external, split.get_output_port(1))
    kp, kd = stable_hold_gains(np.asarray(DRIVER_HOLD_KP), np.asarray(DRIVER_HOLD_KD), _joint_inertia(sim),
                               config.period)
    driver = builder.AddNamedSystem("driver", TorqueOnlyDriver(
        config.period, config.command_expire, config.start_command_guard, config.external_torque_limits, kp, kd))
    builder.Connect(command, driver.GetInputPort("lcmt_iiwa_command"))
    builder.Connect(state, driver.GetInputPort("state"))
    builder.Connect(external, driver.GetInputPort("torque_external"))

    kuka_model = build_nominal_plant(scenario.robot.model, tool_length=scenario.robot.tool_length)
    gravity = builder.AddNamedSystem("kuka_gravity_compensation", InverseDynamics(
        kuka_model, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    builder.Connect(state, gravity.GetInputPort("estimated_state"))
    gravity_torque = gravity.GetOutputPort("generalized_force")
    if config.gravity_compensation_period is not None:
        hold = builder.AddNamedSystem("gravity_hold", ZeroOrderHold(config.gravity_compensation_period, NUM_JOINTS))
        builder.Connect(gravity_torque, hold.get_input_port())
        gravity_torque = hold.get_output_port()
    total = _plus(builder, "torque_plus_gravity", driver.GetOutputPort("torque"), gravity_torque)
    saturation = add_torque_saturation(builder, sim.plant, sim.arm, total)

    measured = sim.plant.get_net_actuation_output_port(sim.arm)
    if config.has_friction():
        measured = _plus(builder, "measured_torque", measured, _add_friction(builder, sim, config))
    if noise is not None:
        measured = _plus(builder, "measured_torque_noise", measured, split.get_output_port(0))
    status = builder.AddNamedSystem("status_sender", IiwaStatusSender(NUM_JOINTS))
    demux = builder.AddNamedSystem("state_split", Demultiplexer(2 * NUM_JOINTS, NUM_JOINTS))
    builder.Connect(state, demux.get_input_port())
    builder.Connect(demux.get_output_port(0), status.GetInputPort("position_commanded"))
    builder.Connect(demux.get_output_port(0), status.GetInputPort("position_measured"))
    builder.Connect(demux.get_output_port(1), status.GetInputPort("velocity_estimated"))
    # KUKA reports commanded and measured torques with the opposite sign of Drake's (build_iiwa_control.cc).
    builder.Connect(_negated(builder, "kuka_sign_commanded", saturation.get_output_port()),
                    status.GetInputPort("torque_commanded"))
    builder.Connect(_negated(builder, "kuka_sign_measured", measured), status.GetInputPort("torque_measured"))
    builder.Connect(external, status.GetInputPort("torque_external"))
    status_publisher = builder.AddNamedSystem("status_publisher", LcmPublisherSystem.Make(
        config.status_channel, lcmt_iiwa_status, lcm, publish_period=config.period, use_cpp_serializer=True))
    builder.Connect(status.get_output_port(), status_publisher.get_input_port())
    if config.publish_force_torque:
        encoder = builder.AddNamedSystem("force_torque_encoder", ForceTorqueMessageEncoder())
        builder.Connect(sensor.GetOutputPort("contact_wrench"), encoder.get_input_port())
        publisher = builder.AddNamedSystem("force_torque_publisher", LcmPublisherSystem(
            config.force_torque_channel, force_torque_serializer(), lcm, publish_period=config.period))
        builder.Connect(encoder.get_output_port(), publisher.get_input_port())
    diagram = builder.Build()
    diagram.set_name("sim_iiwa_lcm")
    return SimIiwa(diagram=diagram, sim=sim, sensor=sensor, driver=driver, status_publisher=status_publisher,
                   command_latch=command_latch, config=config, kuka_model=kuka_model)
