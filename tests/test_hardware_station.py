"""The hardware station and the simulated LCM iiwa, each piece alone and the two on one memq bus in lockstep:
the wrench conversions, the configs' validation, gravity counted once, the torque limits, the start-up wait, the
driver's guards, and the wrench estimated from the external joint torques against the simulated sensor."""

import contextlib
import dataclasses

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_afc.hardware_station import add_hardware_station, effort_limits, low_pass_pole
from drake_afc.hardware_station_config import HardwareStationConfig
from drake_afc.lcm_vectors import (
    force_torque_from_vector,
    force_torque_vector,
    iiwa_command_vector,
)
from drake_afc.plant_builder import build_nominal_plant
from drake_afc.robot_loop import BehindRealTime, ControllerRun, RobotLost, SimIiwaRun, run_lockstep, wait_for_messages
from drake_afc.robot_wrench import (
    KinematicsAtE,
    estimated_force_noise_std,
    force_first_jacobian,
    tool_to_world_wrench,
    wrench_from_external_torques,
)
from drake_afc.scenario import load_scenario
from drake_afc.sim_iiwa_lcm import friction_torque, torque_noise_sample
from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig, realistic_arm
from drake_afc.torque_only_driver import external_torque_violation, hold_torque, is_new_command, stable_hold_gains
from drake_afc.validation import ScenarioError

SAMPLED = "diagrams/paper_fig3_sampled_1khz.yaml"
Q0 = np.deg2rad([10, 20, 30, 10, 50, 60, 70])
# A short press: no initial error, 2 cm of descent reaching the surface at 0.3 s, then the force loop.
SHORT_PRESS = ["simulation_duration=0.8", "trajectory.contact_time=0.3", "trajectory.descent=0.02",
               "trajectory.initial_position_offset=[0, 0, 0]", "trajectory.initial_rotation_offset=[0, 0, 0]",
               "output.record_replay=false"]


# ---------------------------------------------------------------------------------------------------------
# The pure functions


def test_the_wrench_from_external_torques_inverts_jacobian_transpose():
    rng = np.random.default_rng(3)
    J = rng.standard_normal((6, 7))
    wrench = rng.standard_normal(6)
    np.testing.assert_allclose(wrench_from_external_torques(J, J.T @ wrench), wrench, rtol=1e-10, atol=1e-12)
    damped = wrench_from_external_torques(J, J.T @ wrench, damping=10.0)
    assert np.linalg.norm(damped) < np.linalg.norm(wrench)  # damping shrinks it


def test_the_estimates_noise_is_what_the_torque_noise_makes_of_it():
    rng = np.random.default_rng(4)
    J = rng.standard_normal((6, 7))
    normal = np.array([0.0, 0.0, -1.0])
    samples = [normal @ wrench_from_external_torques(J, 0.1 * rng.standard_normal(7))[:3] for _ in range(4000)]
    assert estimated_force_noise_std(J, 0.1, normal) == pytest.approx(np.std(samples), rel=0.05)


def test_the_low_pass_pole_matches_the_time_constant():
    assert low_pass_pole(0.02, 0.001) == pytest.approx(np.exp(-0.05))
    a = low_pass_pole(0.01, 0.001)
    y = 0.0
    for _ in range(10):  # ten steps of a unit step: 1 - exp(-1)
        y = a * y + (1 - a)
    assert y == pytest.approx(1 - np.exp(-1.0))


def test_the_jacobian_is_reordered_force_first():
    J = np.arange(42.0).reshape(6, 7)
    np.testing.assert_array_equal(force_first_jacobian(J)[:3], J[3:])
    np.testing.assert_array_equal(force_first_jacobian(J)[3:], J[:3])


def test_a_tool_frame_wrench_is_rotated_into_the_world():
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z
    np.testing.assert_allclose(tool_to_world_wrench(R, [1, 0, 0, 0, 2, 0]), [0, 1, 0, -2, 0, 0], atol=1e-15)


def test_a_force_torque_message_round_trips():
    message = force_torque_from_vector([1234.0, 1, 2, 3, 4, 5, 6])
    assert message.timestamp == 1234
    np.testing.assert_array_equal(force_torque_vector(type(message).decode(message.encode())),
                                  [1234, 1, 2, 3, 4, 5, 6])


def test_friction_opposes_the_motion_and_saturates():
    viscous, coulomb = np.full(7, 0.5), np.full(7, 1.0)
    qdot = np.array([-1.0, -0.01, 0.0, 0.01, 0.02, 1.0, 2.0])
    tau = friction_torque(qdot, viscous, coulomb, 0.02)
    assert np.all(tau * qdot <= 0)
    np.testing.assert_allclose(tau[[0, 5, 6]], [1.5, -1.5, -2.0])
    np.testing.assert_allclose(tau[[1, 2, 3]], [0.505, 0.0, -0.505])


def test_the_torque_noise_is_a_function_of_seed_and_step():
    np.testing.assert_array_equal(torque_noise_sample(1, 5, 0.1), torque_noise_sample(1, 5, 0.1))
    assert not np.allclose(torque_noise_sample(1, 5, 0.1), torque_noise_sample(1, 6, 0.1))
    assert np.std(np.concatenate([torque_noise_sample(0, i, 0.1) for i in range(300)])) == pytest.approx(0.1, 0.1)


def test_the_drivers_pieces():
    kp, kd = stable_hold_gains(np.full(7, 1000.0), np.full(7, 50.0), np.array([10, 10, 1, 1, 0.01, 0.01, 0.01]),
                               1e-3)
    np.testing.assert_allclose(kd, [50, 50, 50, 50, 5, 5, 5])
    np.testing.assert_allclose(kp, [62.5, 62.5, 625, 625, 625, 625, 625])
    np.testing.assert_allclose(hold_torque(np.ones(7), np.ones(7), np.zeros(7), kp, kd), -(kp + kd))
    from drake import lcmt_iiwa_command

    command = lcmt_iiwa_command()
    assert not is_new_command(iiwa_command_vector(command), -1.0)  # no torques
    command.utime, command.num_torques, command.joint_torque = 7, 7, [0.5] * 7
    assert is_new_command(iiwa_command_vector(command), -1.0) and not is_new_command(iiwa_command_vector(command), 7.0)
    np.testing.assert_array_equal(iiwa_command_vector(command), [7, 7] + [0.5] * 7)

    assert external_torque_violation(np.array([0, 0, 0, 0, 0, 0, 5.9]), np.array([60, 60, 60, 30, 12, 12, 6])) is None
    assert "joint 7" in external_torque_violation(np.array([0, 0, 0, 0, 0, 0, -6.1]),
                                                  np.array([60, 60, 60, 30, 12, 12, 6]))


def test_the_command_latch_holds_the_newest_command_of_each_step():
    """LcmCommandLatch: zero before any message; at each step (1 ms here) the newest command received since the
    last one, held until the next step; a step without a message keeps the last command."""
    from drake import lcmt_iiwa_command
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from drake_afc.lcm_command_latch import LcmCommandLatch

    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    latch = builder.AddSystem(LcmCommandLatch(lcm, "COMMAND", 1e-3))
    simulator = Simulator(builder.Build())
    root = simulator.get_mutable_context()

    def held():
        return latch.get_output_port().Eval(latch.GetMyContextFromRoot(root)).get_value().copy()

    def publish(utime):
        command = lcmt_iiwa_command()
        command.utime, command.num_torques, command.joint_torque = utime, 7, [0.1 * utime] * 7
        lcm.Publish("COMMAND", command.encode())

    simulator.Initialize()
    np.testing.assert_array_equal(held(), np.zeros(9))
    publish(1)
    publish(2)
    simulator.AdvanceTo(0.0005)  # the step at t = 0 takes the newest
    np.testing.assert_array_equal(held(), [2, 7] + [0.2] * 7)
    publish(3)
    simulator.AdvanceTo(0.0009)  # no step in between: held
    assert held()[0] == 2
    simulator.AdvanceTo(0.0015)
    assert held()[0] == 3
    simulator.AdvanceTo(0.0025)  # a step without a message keeps it
    np.testing.assert_array_equal(held(), [3, 7] + [0.1 * 3] * 7)
    with pytest.raises(ValueError, match="period must be > 0"):
        LcmCommandLatch(lcm, "COMMAND", 0.0)


def test_the_configs_name_the_bad_field():
    with pytest.raises(ScenarioError, match="hardware.wrench_source"):
        HardwareStationConfig(wrench_source="magic").validate()
    with pytest.raises(ScenarioError, match="hardware.torque_limits"):
        HardwareStationConfig(torque_limits=[1, 2, 3]).validate()
    with pytest.raises(ScenarioError, match="hardware.lcm_url"):
        HardwareStationConfig(lcm_url="tcp://x").validate()
    with pytest.raises(ScenarioError, match="robot_sim.coulomb_friction"):
        SimIiwaConfig(coulomb_friction=[-1.0] * 7).validate()
    with pytest.raises(ScenarioError, match="robot_sim.command_delay_steps"):
        SimIiwaConfig(command_delay_steps=1.5).validate()
    realistic_arm(SimIiwaConfig()).validate()
    HardwareStationConfig().validate()


# ---------------------------------------------------------------------------------------------------------
# The station against the simulated robot, with a stand-in controller


def _station_loop(actuation: str, duration: float = 0.2, period: float = 1e-3, robot_config=None):
    """The simulated robot and a hardware station whose actuation input is the nominal g(q) ("gravity"), zero
    ("zero") or 1e4 N m ("huge"), in lockstep on memq. Returns (q0, q(duration), station outputs at the end)."""
    scenario = load_scenario(SAMPLED, ["output.record_replay=false"])
    lcm = DrakeLcm("memq://")
    robot_config = SimIiwaConfig() if robot_config is None else robot_config
    robot = SimIiwaRun(scenario, dataclasses.replace(robot_config, lcm_url="memq://", period=period,
                                                     start_command_guard=0.0), lcm, realtime=False)
    builder = DiagramBuilder()
    nominal = build_nominal_plant()
    station = add_hardware_station(builder, HardwareStationConfig(lcm_url="memq://"), lcm, period, nominal)
    if actuation == "gravity":
        source = builder.AddSystem(InverseDynamics(nominal, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        builder.Connect(station.GetOutputPort("state"), source.GetInputPort("estimated_state"))
        builder.Connect(source.get_output_port(), station.GetInputPort("actuation"))
    else:
        value = np.zeros(7) if actuation == "zero" else np.full(7, 1e4)
        builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(),
                        station.GetInputPort("actuation"))
    diagram = builder.Build()
    robot.initialize()
    wait_for_messages(lcm, "IIWA_STATUS", 1.0, "the simulated robot")
    simulator = Simulator(diagram)
    station.status_subscriber.ExecuteInitializationEvents(
        station.status_subscriber.GetMyMutableContextFromRoot(simulator.get_mutable_context()))
    simulator.Initialize()
    simulator.AdvanceTo(1e-5)
    for k in range(1, int(round(duration / period)) + 1):
        robot.advance_to(k * period)
        simulator.AdvanceTo(k * period + 1e-5)
    station_context = station.GetMyContextFromRoot(simulator.get_context())
    outputs = {name: station.GetOutputPort(name).Eval(station_context).copy()
               for name in ("state", "applied_torque", "torque_command", "contact_wrench")}
    q_end = robot.simulator.get_context().get_continuous_state_vector().CopyToVector()[:7]
    return q_end, outputs, nominal


def test_gravity_is_counted_once():
    """A controller commanding exactly the nominal g(q) holds the arm still (the station subtracts it, the robot
    adds it back): counted twice, the arm would be pushed up by g(q); not subtracted, it would too."""
    q_end, outputs, nominal = _station_loop("gravity")
    np.testing.assert_allclose(q_end, Q0, atol=1e-9)
    np.testing.assert_allclose(outputs["torque_command"], 0.0, atol=1e-9)  # nothing left to send
    context = nominal.CreateDefaultContext()
    nominal.SetPositions(context, Q0)
    gravity = -nominal.CalcGravityGeneralizedForces(context)
    # the measured joint torque, back in Drake's sign, is the arm's gravity torque
    np.testing.assert_allclose(outputs["applied_torque"], gravity, atol=1e-6)
    assert np.linalg.norm(gravity) > 10.0
    # A zero command is -g(q) on the robot's gravity compensation: the arm falls.
    q_fall, _, _ = _station_loop("zero", duration=0.05)
    assert np.max(np.abs(q_fall - Q0)) > 1e-3


def test_the_command_never_exceeds_the_torque_limits():
    _, outputs, nominal = _station_loop("huge", duration=0.003)
    np.testing.assert_array_equal(outputs["torque_command"], effort_limits(nominal))


def test_the_start_up_wait_ends_with_a_clear_error_without_a_robot():
    scenario = load_scenario(SAMPLED, ["simulation_duration=0.1", "output.record_replay=false"])
    run = ControllerRun(scenario, HardwareStationConfig(lcm_url="memq://", startup_timeout=0.2), DrakeLcm("memq://"))
    with pytest.raises(RobotLost, match=r"no IIWA_STATUS message on memq://.* within 0.2 s"):
        run.wait_for_robot()


def test_stale_status_stops_the_controller():
    """The robot stops answering at 0.1 s: the controller stops within its status_timeout (50 ms) plus a tick,
    naming the channel."""
    scenario = load_scenario(SAMPLED, ["simulation_duration=0.3", "output.record_replay=false"])
    with pytest.raises(RobotLost, match=r"robot lost: no new IIWA_STATUS status for 5\d ms .* at t = 0.15\d s"):
        run_lockstep(scenario, robot_stops_at=0.1)


def test_the_driver_aborts_a_command_within_its_start_guard():
    scenario = load_scenario(SAMPLED, ["simulation_duration=0.1", "output.record_replay=false"])
    lcm = DrakeLcm("memq://")
    robot = SimIiwaRun(scenario, SimIiwaConfig(lcm_url="memq://", start_command_guard=0.25), lcm, realtime=False)
    controller = ControllerRun(scenario, HardwareStationConfig(lcm_url="memq://", start_command_guard=0.0), lcm,
                               realtime=False)
    robot.initialize()
    controller.wait_for_robot()
    controller.initialize()
    controller.advance_to(1e-5)
    with pytest.raises(RuntimeError, match="first command received within the driver's start guard"):
        robot.advance_to(0.002)


def test_a_stale_command_makes_the_robot_hold():
    """Commands stop at 0.05 s: 50 ms later the driver holds where the arm is (no exception), and the arm comes
    to rest there."""
    scenario = load_scenario(SAMPLED, ["simulation_duration=0.05", "output.record_replay=false"])
    controller, robot = run_lockstep(scenario)
    robot.advance_to(0.4)
    v = robot.simulator.get_context().get_continuous_state_vector().CopyToVector()[7:14]
    assert np.max(np.abs(v)) < 1e-3


def test_the_wrench_estimated_from_joint_torques_matches_the_sensor():
    """Pressing on the surface (short press, F/T sensor in the loop): at each 20 ms the station's wrench (the
    sensor's, sampled a tick earlier) against pinv(J^T) tau_ext from the same status (the plant's generalized
    contact forces): within 2 % of |F| + 0.02 N."""
    scenario = load_scenario(SAMPLED, SHORT_PRESS)
    controller, robot = run_lockstep(scenario, duration=0.3)
    station = controller.station
    receiver = station.GetSubsystemByName("status_receiver")
    kinematics = KinematicsAtE(build_nominal_plant(), "tool_tip")
    compared = 0
    for k in range(301, 801):
        robot.advance_to(k * 1e-3)
        controller.advance_to(k * 1e-3 + 1e-5)
        if k % 20:
            continue
        root = controller.simulator.get_context()
        context = station.GetMyContextFromRoot(root)
        sensor = station.GetOutputPort("contact_wrench").Eval(context)
        q = station.GetOutputPort("state").Eval(context)[:7]
        tau = receiver.GetOutputPort("torque_external").Eval(receiver.GetMyContextFromRoot(root))
        estimate = wrench_from_external_torques(kinematics.jacobian(q), tau)
        if np.linalg.norm(sensor[:3]) > 1.0:
            compared += 1
            np.testing.assert_allclose(estimate[:3], sensor[:3], atol=0.02 * np.linalg.norm(sensor[:3]) + 0.02)
    assert compared >= 5


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_the_command_delay_is_what_it_says(delay):
    """Commands published one per FRI step (torque k at step k, the controller's side of the lockstep): with
    command_delay_steps n the arm gets, over step k, the command of step k - n (0 before the first one: the hold
    at rest)."""
    from drake import lcmt_iiwa_command

    scenario = load_scenario(SAMPLED, ["output.record_replay=false"])
    lcm = DrakeLcm("memq://")
    robot = SimIiwaRun(scenario, SimIiwaConfig(lcm_url="memq://", start_command_guard=0.0,
                                               command_delay_steps=delay), lcm, realtime=False)
    robot.initialize()
    driver = robot.robot.driver
    applied = []
    for k in range(8):
        command = lcmt_iiwa_command()
        command.utime, command.num_joints, command.num_torques = k + 1, 0, 7
        command.joint_torque = [0.01 * k] * 7
        lcm.Publish("IIWA_COMMAND", command.encode())
        robot.advance_to((k + 1) * 1e-3)
        context = driver.GetMyContextFromRoot(robot.simulator.get_context())
        applied.append(driver.GetOutputPort("torque").Eval(context)[0])
    expected = [0.01 * (k - delay) if k >= delay else 0.0 for k in range(8)]
    np.testing.assert_allclose(applied, expected, atol=1e-12)


@contextlib.contextmanager
def _status_stream(lcm, robot_period: float = 1e-3, q=None):
    """A thread publishing IIWA_STATUS on ``lcm`` every ``robot_period`` (s) at rest at ``q`` (rad; default 0),
    its utime the wall clock (perf_counter, µs): a robot stand-in for real-time tests."""
    import threading
    import time

    from drake import lcmt_iiwa_status

    stop = threading.Event()
    message = lcmt_iiwa_status()
    message.num_joints = 7
    for name in ("joint_position_measured", "joint_velocity_estimated", "joint_position_commanded",
                 "joint_position_ipo", "joint_torque_measured", "joint_torque_commanded", "joint_torque_external"):
        setattr(message, name, [0.0] * 7)
    if q is not None:
        message.joint_position_measured = [float(v) for v in q]

    def robot():
        next_step = time.perf_counter()
        while not stop.is_set():
            message.utime = int(1e6 * time.perf_counter())
            lcm.Publish("IIWA_STATUS", message.encode())
            next_step += robot_period
            time.sleep(max(0.0, next_step - time.perf_counter()))

    thread = threading.Thread(target=robot, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def _status_ages_at_the_ticks(control_period: float, robot_period: float = 1e-3, duration: float = 0.3) -> np.ndarray:
    """Real time, one process: a thread publishes IIWA_STATUS every ``robot_period`` while a Simulator paced at real
    time runs a hardware station at ``control_period``; a zero-order hold samples the station's status time at each
    tick, as the controller's tick reads the state. Returns each tick's status age (s): the wall time of the tick
    minus the sampled status's time."""
    import time

    from pydrake.systems.framework import EventStatus
    from pydrake.systems.primitives import ZeroOrderHold

    lcm = DrakeLcm("memq://")
    with _status_stream(lcm, robot_period):
        builder = DiagramBuilder()
        config = HardwareStationConfig(lcm_url="memq://", robot_period=robot_period)
        station = add_hardware_station(builder, config, lcm, control_period)
        builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(7))).get_output_port(),
                        station.GetInputPort("actuation"))
        tick = builder.AddSystem(ZeroOrderHold(control_period, 1))
        builder.Connect(station.GetOutputPort("status_time"), tick.get_input_port())
        diagram = builder.Build()
        wait_for_messages(lcm, "IIWA_STATUS", 1.0, "the status thread")
        simulator = Simulator(diagram)
        simulator.set_target_realtime_rate(1.0)
        context = simulator.get_mutable_context()
        tick_context = tick.GetMyContextFromRoot(context)
        samples = []

        def monitor(root):  # at the step that ends at t_k + command_publish_offset: the tick's sample and the wall time
            t = root.get_time()
            k = round((t - config.command_publish_offset) / control_period)
            if k >= 1 and abs(t - (k * control_period + config.command_publish_offset)) < 1e-9:
                samples.append((time.perf_counter(), tick_context.get_discrete_state(0).GetAtIndex(0)))
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)
        simulator.Initialize()
        simulator.AdvanceTo(duration)
    # the sample's wall time is taken a publish offset after the tick (negligible: 10 µs)
    return np.array([wall - status for wall, status in samples[5:]])


def test_a_tick_slower_than_the_robot_reads_a_status_at_most_about_a_robot_step_old():
    """The Simulator's real-time pacing sleeps between its steps, and the LCM interface polls the bus only at them:
    a tick 10 robot steps after the previous one would read a status up to those 10 ms old (median ~5 ms), which
    the loop's delay design does not cover. The station polls just before each tick (status_poll): the median
    status a tick reads is well under two robot steps old."""
    ages = _status_ages_at_the_ticks(control_period=0.01)
    assert ages.size > 20
    assert np.median(ages) < 2e-3, np.round(1e3 * ages, 2)


def test_a_controller_behind_real_time_stops_commanding(monkeypatch):
    """A controller that falls more than max_lateness behind the wall clock (here: stalled 150 ms at t = 0.05 s)
    stops with a clear error instead of catching up on ticks whose states the arm has left."""
    import time

    scenario = load_scenario(SAMPLED, ["simulation_duration=0.5", "output.record_replay=false"])
    lcm = DrakeLcm("memq://")
    config = HardwareStationConfig(lcm_url="memq://", start_command_guard=0.0, max_lateness=0.05)
    monitor_of = ControllerRun._monitor
    stalled = []

    def stalling_monitor(self, *args):
        monitor = monitor_of(self, *args)

        def stall_once(context):
            if context.get_time() >= 0.05 and not stalled:
                stalled.append(context.get_time())
                time.sleep(0.15)
            return monitor(context)

        return stall_once

    monkeypatch.setattr(ControllerRun, "_monitor", stalling_monitor)
    with _status_stream(lcm, q=np.deg2rad(scenario.robot.initial_joint_positions_deg)):
        run = ControllerRun(scenario, config, lcm)
        run.wait_for_robot("the status thread")
        run.initialize()
        with pytest.raises(BehindRealTime, match=r"behind real time: the command of the tick at t = 0\.\d+ s left "
                                                 r"\d+\.\d ms after it was due \(max_lateness 50 ms\); stopped"):
            run.run()  # (on a machine so loaded that a tick before the stall is 50 ms late, the stop comes earlier)
