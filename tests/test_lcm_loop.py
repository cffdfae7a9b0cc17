"""The controller over LCM: the lockstep loop (one process, memq) reproduces the direct sampled run of paper_fig3,
and the two-process run on this machine (udpm, ttl=0) works and ends as designed when the robot is killed or the
controller interrupted."""

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm

from drake_afc import robot_loop
from drake_afc.hardware_station_config import HardwareStationConfig
from drake_afc.robot_loop import ControllerRun, RobotLost, run_lockstep, run_on_robot
from drake_afc.scenario import load_scenario
from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig
from drake_afc.simulation import simulate
from test_realtime_scheduling import fifo_allowed

SAMPLED = "diagrams/paper_fig3_sampled_1khz.yaml"
GROUP = "239.241.129.92"
# The two-process runs start without the paper's initial error and with the surface 0.3 m below the ground plane:
# in real time (a loop delay of a tick or more) the paper-default gains make the loop unstable (docs/hardware.md,
# "Loop delay"), and a flailing tool that hits the surface trips the driver's external-torque stop; these tests are
# about the processes and the bus, not that.
CALM = ["trajectory.initial_position_offset=[0, 0, 0]", "trajectory.initial_rotation_offset=[0, 0, 0]",
        "surface.position=[0.5, 0.0, -0.3]"]
# The machine running the tests is shared: the real-time runs here allow the controller a second behind the wall
# clock before its lateness stop (HardwareStationConfig.max_lateness, 50 ms by default; that stop is tested in
# test_hardware_station.py), so that a loaded moment does not end a test about something else.
LOADED_MACHINE_LATENESS = 1.0
# Metrics that measure the run, not what it did (wall time; the LCM loop's own record).
NOT_COMPARED = {"wall_time_s", "realtime_factor", "integrator", "robot_loop"}


def _compare(direct, lockstep, *, pose_atol, wrench_atol, metric_rtol, metric_atol):
    np.testing.assert_allclose(lockstep.timeseries["task_pose"], direct.timeseries["task_pose"], rtol=0,
                               atol=pose_atol)
    np.testing.assert_allclose(lockstep.timeseries["contact_wrench"], direct.timeseries["contact_wrench"], rtol=0,
                               atol=wrench_atol)
    np.testing.assert_array_equal(lockstep.timeseries["task_pose/t"], direct.timeseries["task_pose/t"])
    compared = 0
    for key, value in direct.metrics.items():
        if key in NOT_COMPARED or not isinstance(value, (int, float)) or isinstance(value, bool):
            continue
        assert lockstep.metrics[key] == pytest.approx(value, rel=metric_rtol, abs=metric_atol), key
        compared += 1
    assert compared > 20


def _lockstep_against_direct(duration: float, held_gravity: bool):
    scenario = load_scenario(SAMPLED, [f"simulation_duration={duration}", "output.record_replay=false"])
    direct = simulate(scenario)
    robot = SimIiwaConfig(gravity_compensation_period=scenario.control_period if held_gravity else None)
    controller, _ = run_lockstep(scenario, robot)
    return direct, controller.result()


def test_the_lcm_loop_reproduces_the_direct_sampled_run():
    """0.5 s of paper_fig3 at 1 kHz, the controller behind the hardware station and the robot behind the torque-only
    driver on one memq bus. With the robot's gravity compensation held over the tick (as the direct loop's torque
    is) the two runs agree to rounding (the station's g(q) and the robot's cancel exactly); with KUKA's continuous
    compensation the arm gets g(q(t)) - g(q_k) more within a tick: 1e-7 m of pose (6 s: 2e-7 m, 3e-6 N)."""
    direct, held = _lockstep_against_direct(0.5, held_gravity=True)
    _compare(direct, held, pose_atol=1e-10, wrench_atol=1e-10, metric_rtol=1e-7, metric_atol=1e-12)
    np.testing.assert_allclose(held.timeseries["state"], direct.timeseries["state"], rtol=0, atol=1e-9)
    assert held.metrics["robot_loop"]["lcm_url"] == "memq://"
    scenario = load_scenario(SAMPLED, ["simulation_duration=0.5", "output.record_replay=false"])
    controller, _ = run_lockstep(scenario)
    continuous = controller.result()
    _compare(direct, continuous, pose_atol=1e-6, wrench_atol=1e-4, metric_rtol=1e-3, metric_atol=1e-6)
    assert np.max(np.abs(continuous.timeseries["task_pose"] - direct.timeseries["task_pose"])) > 1e-12  # it differs


def test_the_robot_integrates_one_step_per_fri_step():
    """In lockstep the simulated robot's integrator takes one step per FRI step, each of three plant evaluations
    (RK3): the command is taken from the bus at the driver's step (drake_afc.lcm_command_latch). Drake's
    LcmSubscriberSystem schedules an update at each message's arrival instead, which the Simulator took as a second
    step of zero length, with three more evaluations: 2 steps and 6 evaluations per millisecond."""
    scenario = load_scenario(SAMPLED, ["simulation_duration=0.2", "output.record_replay=false"])
    controller, robot = run_lockstep(scenario)
    integrator = robot.simulator.get_integrator()
    assert robot.simulator.get_context().get_time() == pytest.approx(0.2)
    assert integrator.get_num_steps_taken() <= 202
    assert integrator.get_num_derivative_evaluations() <= 3 * 202
    assert controller.result().metrics["robot_loop"]["lcm_url"] == "memq://"


@pytest.mark.slow
def test_the_lcm_loop_reproduces_the_whole_paper_run():
    """The 6 s paper run (contact at 3 s, the force loop): pose within 1e-6 m, wrench 1e-4 N, every metric 1e-3
    relative (measured: 2e-7 m, 3e-6 N, 6e-5)."""
    direct, held = _lockstep_against_direct(6.0, held_gravity=True)
    _compare(direct, held, pose_atol=1e-9, wrench_atol=1e-9, metric_rtol=1e-6, metric_atol=1e-12)
    scenario = load_scenario(SAMPLED, ["output.record_replay=false"])
    controller, _ = run_lockstep(scenario)
    _compare(direct, controller.result(), pose_atol=1e-6, wrench_atol=1e-4, metric_rtol=1e-3, metric_atol=1e-6)
    assert direct.metrics["contact_force_final_n"] == pytest.approx(5.0, abs=0.05)


# ---------------------------------------------------------------------------------------------------------
# Two processes on this machine


def _url() -> str:
    """A udpm URL with ttl=0 on a port of its own (xdist workers and other runs on the machine keep apart)."""
    return f"udpm://{GROUP}:{20200 + (os.getpid() % 5000)}?ttl=0"


def _multicast_or_skip(url: str) -> None:
    lcm = DrakeLcm(url)
    received = []
    lcm.Subscribe("PROBE", received.append)
    lcm.Publish("PROBE", b"x")
    lcm.HandleSubscriptions(200)
    if not received:
        pytest.skip(f"this machine refuses UDP multicast on {url} (a message published there did not arrive)")


def _sigint_as_in_a_terminal() -> None:
    """In the child before it starts: SIGINT's default action, as a terminal's foreground job has it (a suite run
    as a background job of a non-interactive shell passes SIGINT on ignored, and Python then keeps it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_robot(url: str, duration: float = 30.0, priority: int | None = None) -> subprocess.Popen:
    """The simulated robot for SAMPLED with the CALM scene, in its own process (its loop under SCHED_FIFO at
    ``priority``, or the default scheduler)."""
    return subprocess.Popen([sys.executable, "-m", "drake_afc.cli", "robot", "sim", SAMPLED, "--quiet",
                             "--lcm-url", url, "--duration", str(duration),
                             *(["--robot", f"realtime_priority={priority}"] if priority else []),
                             *[arg for override in CALM for arg in ("--set", override)]],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_sigint_as_in_a_terminal)


def _after_first_command(url: str, delay: float, action) -> threading.Thread:
    """Calls ``action()`` ``delay`` s after the first IIWA_COMMAND on ``url`` (a thread with its own bus)."""

    def watch():
        lcm = DrakeLcm(url)
        seen = []
        lcm.Subscribe("IIWA_COMMAND", seen.append)
        end = time.perf_counter() + 60
        while not seen and time.perf_counter() < end:
            lcm.HandleSubscriptions(10)
        time.sleep(delay)
        action()

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_two_processes_on_udpm(monkeypatch):
    """The simulated robot in its own process, the controller here, real time at a 4 ms tick for 0.6 s: status
    messages arrive (the run starts from them and ticks), the arm tracks; SIGINT ends the robot with one line and
    130. Where this process may take SCHED_FIFO, the controller's loop runs under it (realtime_priority) while it
    runs (the robot's: test_the_simulated_robot_runs_under_its_realtime_priority)."""
    url = _url()
    _multicast_or_skip(url)
    priority = 5 if fifo_allowed() else None
    policies = []  # the controller's scheduling policy inside its run's block
    entered = robot_loop.realtime_scheduling

    @contextlib.contextmanager
    def observed(level, what):
        with entered(level, what):
            policies.append((level, os.sched_getscheduler(0)))
            yield

    monkeypatch.setattr(robot_loop, "realtime_scheduling", observed)
    robot = _start_robot(url)
    try:
        scenario = load_scenario(SAMPLED, ["simulation_duration=0.6", "control_period=0.004",
                                           "output.log_period=0.004", "output.record_replay=false", *CALM])
        # real time on a shared machine: a late status is not what this test is about (test_hardware_station.py: test_stale_status_stops_the_controller)
        config = HardwareStationConfig(lcm_url=url, status_timeout=0.5, max_lateness=LOADED_MACHINE_LATENESS,
                                       realtime_priority=priority)
        run = ControllerRun(scenario, config)
        run.wait_for_robot()
        run.initialize()
        run.run()
        result = run.result()
        assert policies == [(priority, os.SCHED_FIFO if priority else os.sched_getscheduler(0))]
        assert os.sched_getscheduler(0) != os.SCHED_FIFO  # restored
    finally:
        robot.send_signal(signal.SIGINT)
        _, stderr = robot.communicate(timeout=20)
    loop = result.metrics["robot_loop"]
    assert loop["lcm_url"] == url and loop["ticks"] >= 140
    status_times = result.timeseries["state/t"]
    assert len(status_times) == 151
    # the state came from the robot: it starts at the scenario's q(0) and moves
    q = result.timeseries["state"][:, :7]
    np.testing.assert_allclose(q[0], np.deg2rad([10, 20, 30, 10, 50, 60, 70]), atol=1e-3)
    assert np.max(np.abs(q[-1] - q[0])) > 1e-3
    assert robot.returncode == 130 and stderr.strip().splitlines()[-1] == "drake-afc: interrupted"


def test_the_simulated_robot_runs_under_its_realtime_priority():
    """``drake-afc robot sim --robot realtime_priority=5``: its loop (the process's main thread) is under SCHED_FIFO
    while it runs, and it ends as usual (its duration reached: 0)."""
    if not fifo_allowed():
        pytest.skip("this process may not take SCHED_FIFO")
    robot = _start_robot(_url(), duration=1.5, priority=5)
    policies = set()
    try:
        end = time.perf_counter() + 60
        while robot.poll() is None and time.perf_counter() < end and os.SCHED_FIFO not in policies:
            with contextlib.suppress(ProcessLookupError):  # it may have ended since the poll
                policies.add(os.sched_getscheduler(robot.pid))
            time.sleep(0.01)
        _, stderr = robot.communicate(timeout=60)
    finally:
        robot.kill()
    assert os.SCHED_FIFO in policies, (policies, stderr[-2000:])
    assert robot.returncode == 0, stderr[-2000:]


def test_a_killed_robot_ends_the_run_cleanly(tmp_path):
    """The robot process is killed (SIGKILL) 0.4 s into the run: the controller stops commanding within its
    status_timeout with RobotLost naming the channel, and writes nothing (no folder, no partial folder)."""
    url = _url()
    _multicast_or_skip(url)
    robot = _start_robot(url)
    _after_first_command(url, 0.4, robot.kill)
    scenario = load_scenario(SAMPLED, ["simulation_duration=5", "control_period=0.004", "output.log_period=0.004",
                                       "output.record_replay=false", *CALM])
    out = tmp_path / "run"
    start = time.perf_counter()
    try:
        with pytest.raises(RobotLost, match="robot lost: no new IIWA_STATUS status for"):
            run_on_robot(scenario, HardwareStationConfig(lcm_url=url, status_timeout=0.1,
                                                         max_lateness=LOADED_MACHINE_LATENESS), out)
    finally:
        robot.kill()
        robot.wait(timeout=20)
    assert time.perf_counter() - start < 15
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_controller_ends_cleanly(tmp_path, signum, status):
    """``drake-afc robot run`` against the simulated robot, interrupted 0.5 s into the run: one line, 130 or 143,
    no output folder; the robot goes on (it holds after 50 ms without a command)."""
    url = _url()
    _multicast_or_skip(url)
    robot = _start_robot(url)
    out = tmp_path / "run"
    try:
        controller = subprocess.Popen(
            [sys.executable, "-m", "drake_afc.cli", "robot", "run", SAMPLED, "--out", str(out), "--quiet",
             "--lcm-url", url, "--hardware", "status_timeout=0.5", "--hardware", f"max_lateness={LOADED_MACHINE_LATENESS}",
             "--set", "control_period=0.004",
             "--set", "output.log_period=0.004",
             "--set", "output.record_replay=false", *[arg for o in CALM for arg in ("--set", o)]],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_sigint_as_in_a_terminal)
        _after_first_command(url, 0.5, lambda: controller.send_signal(signum))
        _, stderr = controller.communicate(timeout=60)
        time.sleep(0.3)
        assert robot.poll() is None  # the robot outlives its controller (it holds)
    finally:
        robot.kill()
        robot.wait(timeout=20)
    assert controller.returncode == status
    assert stderr.strip().splitlines()[-1] == ("drake-afc: interrupted" if signum == signal.SIGINT
                                               else "drake-afc: terminated (SIGTERM)")
    assert "Traceback" not in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []
