"""The hardware station: the simulated station's ports (drake_afc.station) on a robot that speaks Drake's iiwa LCM
messages in torque-only mode (drake-iiwa-driver's torque-only app on an LBR iiwa, or drake_afc.sim_iiwa_lcm),
as one sub-diagram, after Drake's examples/hardware_sim: a controller built by drake_afc.diagram.build_diagram
composes against it unchanged (``station_builder``, :func:`hardware_station_builder`).

Ports (:class:`HardwareStation`), as the simulated station's:

* ``actuation`` (7, N m, Drake's sign): the joint torque the controller wants the arm to get, gravity included.
  The robot's own controller adds its gravity compensation to what it is sent, so the nominal model's g(q) at the
  measured q is subtracted here (gravity is not counted twice); the rest is saturated at the torque limits and
  published as a torque-only ``lcmt_iiwa_command`` every control period, ``command_publish_offset`` after the
  tick.
* ``state`` (14): [q (rad); qdot (rad/s)] from the latest ``lcmt_iiwa_status`` (position_measured,
  velocity_estimated).
* ``contact_wrench`` (6): world frame at the tool point E, [N; N m], from an F/T sensor's ``lcmt_force_torque``
  messages or estimated from the status's external joint torques (HardwareStationConfig.wrench_source).
* ``applied_torque`` (7, N m, Drake's sign): the robot's measured joint torques (the status carries them with
  KUKA's opposite sign; they are negated back here).

and the robot's diagnostics: ``torque_command`` (7, N m: what is sent, gravity subtracted, saturated),
``status_time`` (1, s: the robot's time stamp of the latest status, 0 before the first).

Everything per tick is Drake's C++ systems (LCM, IiwaStatusReceiver, IiwaCommandSender, InverseDynamics in
gravity mode, Adder, Gain, Saturation) except the wrench: one small LeafSystem (drake_afc.robot_wrench).
What the station does not do inside the diagram -- wait for the first status, wait out the driver's start guard,
stop when the status goes stale, count missed deadlines -- the run does (drake_afc.robot_loop).
"""

from __future__ import annotations

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.manipulation import IiwaCommandSender, IiwaControlMode, IiwaStatusReceiver
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    Gain,
    LinearSystem,
    Multiplexer,
    Saturation,
    ZeroOrderHold,
)

from drake_afc.hardware_station_config import HardwareStationConfig
from drake_afc.lcm_vectors import force_torque_serializer
from drake_afc.plant_builder import TOOL_FRAME, build_nominal_plant
from drake_afc.robot_wrench import ExternalTorqueWrench, ForceTorqueMessageWrench
from drake_afc.validation import validated

__all__ = ["HardwareStation", "add_hardware_station", "hardware_station_builder", "effort_limits", "low_pass_pole"]

NUM_JOINTS = 7
# How long before each tick the station polls the bus when its ticks are slower than the robot's steps (s;
# add_hardware_station's status_poll).
STATUS_POLL_LEAD = 2e-4


def low_pass_pole(time_constant: float, period: float) -> float:
    """The pole a of the discrete first-order low-pass y_{k+1} = a y_k + (1 - a) u_k sampled every ``period`` s
    that matches a continuous one of ``time_constant`` s: exp(-period / time_constant)."""
    return float(np.exp(-period / time_constant))


def effort_limits(plant) -> np.ndarray:
    """The effort limits (N m) of ``plant``'s actuators, in actuator order."""
    return np.array([plant.get_joint_actuator(index).effort_limit() for index in plant.GetJointActuatorIndices()])


class HardwareStation(Diagram):
    """The hardware station's Diagram (the module docstring says what each port carries) and, for the run that
    drives it (never for a controller), its LCM parts: ``status_subscriber``, ``command_publisher`` and the
    ``config``.

    .. pydrake_system::

        name: HardwareStation
        input_ports:
        - actuation
        output_ports:
        - state
        - contact_wrench
        - applied_torque
        - torque_command
        - status_time
    """

    def __init__(self, config: HardwareStationConfig, status_subscriber, command_publisher, wrench_subscriber,
                 control_period: float):
        super().__init__()
        self.config = config
        self.status_subscriber = status_subscriber
        self.command_publisher = command_publisher
        self.wrench_subscriber = wrench_subscriber  # None with wrench_source "external_torques"
        self.control_period = control_period


def add_hardware_station(builder: DiagramBuilder, config: HardwareStationConfig, lcm, control_period: float,
                         nominal_plant=None, *, frame_name: str = TOOL_FRAME,
                         name: str = "station") -> HardwareStation:
    """Builds the hardware station (see the module docstring) on the LCM bus ``lcm`` (a DrakeLcm, shared by
    everything on one memq bus) and adds it to ``builder`` as ``name``. ``control_period`` (s): the command's
    publish period; ``nominal_plant``: the controllers' model (drake_afc.plant_builder.build_nominal_plant,
    whose g(q) is subtracted and whose frame ``frame_name`` is E); None: the iiwa14 with the 5 cm probe."""
    validated(config)
    if not (np.isfinite(control_period) and control_period > 0):
        raise ValueError(f"the control period must be > 0 s, got {control_period}")
    if config.command_publish_offset >= control_period:
        raise ValueError(f"hardware.command_publish_offset = {config.command_publish_offset} s must be shorter than "
                         f"the control period {control_period} s")
    nominal_plant = build_nominal_plant() if nominal_plant is None else nominal_plant
    limits = effort_limits(nominal_plant) if config.torque_limits is None else np.asarray(config.torque_limits)
    inner = DiagramBuilder()
    # First, so that within one event-time query the bus is drained before the subscribers look for news.
    bus = inner.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    # With ticks slower than the robot, a step boundary shortly before each tick (a C++ no-op hold): the LCM
    # interface polls the bus at each of the simulator's steps, and the Simulator's real-time pacing sleeps between
    # steps, so without it a tick reads only what had arrived by the previous tick's end: a status up to h + a robot
    # step old (a 4 ms tick, designed for the 2-step loop delay, diverged within 0.1 s). With it, at most
    # STATUS_POLL_LEAD + a robot step. At a tick of one robot step the previous tick's end is that poll already.
    if control_period > config.robot_period:
        lead = min(STATUS_POLL_LEAD, 0.5 * control_period)
        poll = inner.AddNamedSystem("status_poll", ZeroOrderHold(control_period, 1, control_period - lead))
        inner.Connect(inner.AddNamedSystem("status_poll_input", ConstantVectorSource([0.0])).get_output_port(),
                      poll.get_input_port())
    status_subscriber = inner.AddNamedSystem("status_subscriber", LcmSubscriberSystem.Make(
        config.status_channel, lcmt_iiwa_status, bus, use_cpp_serializer=True))
    receiver = inner.AddNamedSystem("status_receiver", IiwaStatusReceiver(NUM_JOINTS))
    inner.Connect(status_subscriber.get_output_port(), receiver.get_input_port())
    state = inner.AddNamedSystem("state", Multiplexer([NUM_JOINTS, NUM_JOINTS]))
    inner.Connect(receiver.GetOutputPort("position_measured"), state.get_input_port(0))
    inner.Connect(receiver.GetOutputPort("velocity_estimated"), state.get_input_port(1))

    # command = saturate(actuation - g(q)): the robot adds its own g(q) back.
    gravity = inner.AddNamedSystem("gravity", InverseDynamics(
        nominal_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    inner.Connect(state.get_output_port(), gravity.GetInputPort("estimated_state"))
    minus_gravity = inner.AddNamedSystem("minus_gravity", Gain(-1.0, NUM_JOINTS))
    inner.Connect(gravity.GetOutputPort("generalized_force"), minus_gravity.get_input_port())
    command = inner.AddNamedSystem("command", Adder(2, NUM_JOINTS))
    inner.Connect(minus_gravity.get_output_port(), command.get_input_port(1))
    saturation = inner.AddNamedSystem("torque_limits", Saturation(-limits, limits))
    inner.Connect(command.get_output_port(), saturation.get_input_port())
    sender = inner.AddNamedSystem("command_sender", IiwaCommandSender(NUM_JOINTS, IiwaControlMode.kTorqueOnly))
    inner.Connect(saturation.get_output_port(), sender.GetInputPort("torque"))
    command_publisher = inner.AddNamedSystem("command_publisher", LcmPublisherSystem.Make(
        config.command_channel, lcmt_iiwa_command, bus, publish_period=control_period,
        publish_offset=config.command_publish_offset, use_cpp_serializer=True))
    inner.Connect(sender.get_output_port(), command_publisher.get_input_port())

    wrench_subscriber = None
    if config.wrench_source == "external_torques":
        wrench = inner.AddNamedSystem("wrench_estimate", ExternalTorqueWrench(
            nominal_plant, frame_name, config.external_torque_damping))
        external = receiver.GetOutputPort("torque_external")
        if config.external_torque_filter_time_constant > 0:
            a = low_pass_pole(config.external_torque_filter_time_constant, control_period)
            low_pass = inner.AddNamedSystem("external_torque_filter", LinearSystem(
                a * np.eye(NUM_JOINTS), (1 - a) * np.eye(NUM_JOINTS), np.eye(NUM_JOINTS),
                np.zeros((NUM_JOINTS, NUM_JOINTS)), control_period))
            inner.Connect(external, low_pass.get_input_port())
            external = low_pass.get_output_port()
        inner.Connect(external, wrench.GetInputPort("torque_external"))
    else:
        wrench_subscriber = inner.AddNamedSystem("force_torque_subscriber", LcmSubscriberSystem(
            config.force_torque_channel, force_torque_serializer(), bus))
        wrench = inner.AddNamedSystem("force_torque", ForceTorqueMessageWrench(
            nominal_plant, frame_name, config.force_torque_frame))
        inner.Connect(wrench_subscriber.get_output_port(), wrench.GetInputPort("lcmt_force_torque"))
    inner.Connect(state.get_output_port(), wrench.GetInputPort("state"))
    # KUKA's measured torque has the opposite sign of Drake's (drake/manipulation/kuka_iiwa/build_iiwa_control.cc).
    measured = inner.AddNamedSystem("measured_torque", Gain(-1.0, NUM_JOINTS))
    inner.Connect(receiver.GetOutputPort("torque_measured"), measured.get_input_port())

    inner.ExportInput(command.get_input_port(0), "actuation")
    inner.ExportOutput(state.get_output_port(), "state")
    inner.ExportOutput(wrench.GetOutputPort("contact_wrench"), "contact_wrench")
    inner.ExportOutput(measured.get_output_port(), "applied_torque")
    inner.ExportOutput(saturation.get_output_port(), "torque_command")
    inner.ExportOutput(receiver.GetOutputPort("time_measured"), "status_time")
    station = HardwareStation(config, status_subscriber, command_publisher, wrench_subscriber, control_period)
    station.nominal_plant = nominal_plant  # InverseDynamics holds a pointer to it
    inner.BuildInto(station)
    station.set_name(name)
    return builder.AddSystem(station)


def hardware_station_builder(config: HardwareStationConfig, lcm):
    """A ``station_builder`` for drake_afc.diagram.build_diagram: the scenario's controller against the LCM robot
    on ``lcm``, commanding at the scenario's control_period with its arm model and tool length."""

    def build(builder, scenario, top_face):
        if scenario.control_period is None:
            raise ValueError("a robot is driven at a control period: set the scenario's control_period "
                             "(e.g. 0.001 for the 1 kHz FRI loop)")
        nominal = build_nominal_plant(scenario.robot.model, tool_length=scenario.robot.tool_length)
        return add_hardware_station(builder, config, lcm, scenario.control_period, nominal)

    return build
