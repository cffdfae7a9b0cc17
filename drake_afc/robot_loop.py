"""Running a scenario's controller against an LCM robot, and running the simulated robot.

* :class:`ControllerRun`: the scenario's closed loop with the hardware station (drake_afc.hardware_station) in
  place of the simulated one: it waits for the robot's first status (and the driver's start guard), starts the
  controller from the measured state, stops with a clear error when the status goes stale, and counts missed
  deadlines (a real-time run); :meth:`ControllerRun.result` gives the run's metrics and timeseries from what it
  measured, written by drake_afc.simulation's run-folder code (:func:`run_on_robot`).
* :class:`SimIiwaRun`: the simulated iiwa (drake_afc.sim_iiwa_lcm), real-time paced (:func:`run_sim_iiwa`) or
  advanced by the caller.
* :func:`run_lockstep`: both on one ``memq://`` bus in one process, advanced one control period at a time: the
  LCM loop, deterministic, as fast as the machine computes it (the tests' and the studies' way).
* :func:`designed_for_loop_delay`: the scenario with its sampled law designed for the robot interface's loop delay
  (Scenario.control_delay raised to it): what a real-time :class:`ControllerRun` (two robot steps at least) and
  :func:`run_lockstep` (the simulated robot's command delay) run.

Deadlines (real time): tick k is due at t_k = k h on the controller's clock (wall seconds since its start); its
command is published at t_k + command_publish_offset. Its latency is the wall time from t_k until that publish;
it misses its deadline when the command leaves after the next tick was due (latency > h). Drake's Simulator
paces by sleeping only when ahead, so after an overrun it runs back to back until it has caught up: each tick
meanwhile is counted.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus
from threadpoolctl import threadpool_limits

from drake_afc.diagram import build_diagram, latch_initial_sample
from drake_afc.hardware_station import hardware_station_builder
from drake_afc.hardware_station_config import HardwareStationConfig
from drake_afc.metrics import compute_metrics, json_ready
from drake_afc.plant_builder import build_nominal_plant
from drake_afc.realtime_scheduling import realtime_scheduling
from drake_afc.run_folder import run_folder
from drake_afc.scenario import Scenario
from drake_afc.scenario_plan import nominal_plan_for, surface_top_face
from drake_afc.signal_logs import reserve_logs
from drake_afc.sim_iiwa_lcm import build_sim_iiwa
from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig
from drake_afc.simulation import Result, collect_timeseries, frozen_heap, write_outputs
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, Oracle
from drake_afc.validation import validated

__all__ = ["BehindRealTime", "ControllerRun", "DeadlineStats", "SimIiwaRun", "designed_for_loop_delay", "run_lockstep",
           "run_on_robot", "run_sim_iiwa", "wait_for_messages"]

_log = logging.getLogger(__name__)


def designed_for_loop_delay(scenario: Scenario, delay: float) -> Scenario:
    """``scenario`` with its sampled law designed for a loop delay of at least ``delay`` (s): control_delay raised to
    it (a larger one, the user's measured delay, is kept). A controller without a delay design (ReferenceImpedance,
    JointInverseDynamics, damping.rate_limit 0) is left as it is, with a warning: it runs undesigned for the delay."""
    if delay <= scenario.control_delay:
        return scenario
    controller = scenario.controller
    if not (isinstance(controller, (AdaptiveFuzzy, Oracle)) and controller.damping.rate_limit > 0.0):
        _log.warning("%s: the robot loop has a delay of %g s, which %s (damping.rate_limit %s) has no design for",
                     scenario.name, delay, type(controller).__name__,
                     controller.damping.rate_limit if isinstance(controller, (AdaptiveFuzzy, Oracle)) else "-")
        return scenario
    return validated(dataclasses.replace(scenario, control_delay=float(delay)))


class RobotLost(RuntimeError):
    """The robot stopped answering (no status), or never answered."""


class BehindRealTime(RuntimeError):
    """A real-time controller fell further behind the wall clock than HardwareStationConfig.max_lateness."""


@dataclass
class DeadlineStats:
    """Per-tick latencies (s) of a real-time loop with period ``period`` (s) and what they make of deadlines."""

    period: float
    latencies: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def summary(self) -> dict:
        late = self.latencies[self.latencies > self.period]
        n = len(self.latencies)
        return {
            "period_s": self.period,
            "ticks": int(n),
            "deadline_misses": int(len(late)),
            "worst_miss_s": float(np.max(late) - self.period) if len(late) else 0.0,
            "latency_median_s": float(np.median(self.latencies)) if n else None,
            "latency_p99_s": float(np.percentile(self.latencies, 99)) if n else None,
            "latency_max_s": float(np.max(self.latencies)) if n else None,
            # the largest latency in each second of the run (when the misses happen: the contact, a stall)
            "latency_max_per_second_s": [float(np.max(chunk)) for chunk in np.array_split(
                self.latencies, max(1, int(np.ceil(n * self.period))))] if n else [],
        }


class _TickClock:
    """Records, at each simulator step that ends ``offset`` s after a tick of period ``period``, the wall time
    since ``start()`` minus the tick's time: the tick's latency. Preallocated for ``duration``."""

    def __init__(self, period: float, offset: float, duration: float):
        self.period, self.offset = period, offset
        self._latencies = np.zeros(int(np.ceil(duration / period)) + 2)
        self._count = 0
        self._next = 0
        self._wall0 = None

    def start(self):
        self._wall0 = time.perf_counter()

    def record(self, t: float) -> tuple[float, float] | None:
        """At a step ending at sim time t (s): (the tick's time, its latency) (s) if the step ends a tick, else
        None."""
        tick_time = self._next * self.period
        if t + 1e-12 < tick_time + self.offset or self._wall0 is None:
            return None
        # the steps between ticks (messages arriving) end elsewhere; a skipped tick cannot happen (events stop)
        latency = time.perf_counter() - self._wall0 - tick_time
        if self._count < len(self._latencies):
            self._latencies[self._count] = latency
            self._count += 1
        self._next = int(np.floor((t - self.offset) / self.period + 1e-9)) + 1
        return tick_time, latency

    def stats(self) -> DeadlineStats:
        return DeadlineStats(self.period, self._latencies[:self._count].copy())


def wait_for_messages(lcm, channel: str, timeout: float, what: str, then_wait: float = 0.0) -> int:
    """Handles ``lcm``'s subscriptions until a message arrives on ``channel`` (raising RobotLost after ``timeout``
    wall seconds without one), then for ``then_wait`` more seconds. Returns how many arrived."""
    count = [0]
    subscription = lcm.Subscribe(channel, lambda data: count.__setitem__(0, count[0] + 1))
    try:
        start = time.perf_counter()
        while count[0] == 0:
            if time.perf_counter() - start > timeout:
                raise RobotLost(f"no {channel} message on {lcm.get_lcm_url()} within {timeout:g} s: is {what} "
                                f"running on this LCM bus?")
            lcm.HandleSubscriptions(5)
        end = time.perf_counter() + then_wait
        while time.perf_counter() < end:
            lcm.HandleSubscriptions(1)
        return count[0]
    finally:
        with contextlib.suppress(Exception):
            subscription.unsubscribe()


class ControllerRun:
    """The scenario's controller against the LCM robot on ``lcm`` (a DrakeLcm; None: ``config.lcm_url``).
    ``realtime``: paced by the wall clock (and deadlines counted), the sampled law designed for a loop delay of at
    least two robot steps and a tick (``config.loop_delay``: a status up to a step old, a command acting at the
    driver's next step, the tick's latency; :func:`designed_for_loop_delay`); else advanced as fast as it computes,
    by the caller (lockstep with a simulated robot on the same memq bus, :func:`run_lockstep`), the law designed
    for the scenario's control_delay."""

    def __init__(self, scenario: Scenario, config: HardwareStationConfig, lcm=None, *, realtime: bool = True,
                 stream=None):
        validated(scenario)
        validated(config)
        if scenario.control_period is None:
            raise ValueError("a robot is driven at a control period: set the scenario's control_period")
        if realtime:
            scenario = designed_for_loop_delay(scenario, config.loop_delay(scenario.control_period))
        self.scenario, self.config, self.realtime, self._stream = scenario, config, realtime, stream
        self.lcm = DrakeLcm(config.lcm_url) if lcm is None else lcm
        self.diagram, self.handles = build_diagram(scenario, station_builder=hardware_station_builder(config,
                                                                                                      self.lcm))
        self.station = self.handles.station
        self.simulator = None
        self._clock = _TickClock(scenario.control_period, config.command_publish_offset,
                                 scenario.simulation_duration)
        self._wall_time = None

    def wait_for_robot(self, what: str = "the robot (drake-afc robot sim, or drake-iiwa-driver)") -> None:
        """Waits (wall clock) for the first status, then the start guard: config.startup_timeout,
        config.start_command_guard."""
        wait_for_messages(self.lcm, self.config.status_channel, self.config.startup_timeout, what,
                          self.config.start_command_guard)

    def initialize(self) -> None:
        """The Simulator, its context started from the latest status (and wrench), the control hold latched at
        t = 0 from them; initialised: its first command goes out at t = command_publish_offset."""
        simulator = Simulator(self.diagram)
        ApplySimulatorConfig(self.scenario.simulator, simulator)
        simulator.set_target_realtime_rate(1.0 if self.realtime else 0.0)
        root = simulator.get_mutable_context()
        for subscriber in (self.station.status_subscriber, self.station.wrench_subscriber):
            if subscriber is not None:  # copy the messages already received into the context
                subscriber.ExecuteInitializationEvents(subscriber.GetMyMutableContextFromRoot(root))
        if self.handles.control_hold is not None:
            latch_initial_sample(self.handles.control_hold, root)
        reserve_logs(self.diagram, root, self.scenario.simulation_duration, self.scenario.output.log_period)
        status_port = self.station.GetOutputPort("status_time")
        station_context = self.station.GetMyContextFromRoot(root)
        simulator.set_monitor(self._monitor(status_port, station_context))
        self.simulator = simulator
        self._wall_start = time.perf_counter()
        simulator.Initialize()
        # The Simulator paces against the wall clock from its statistics' reset: the ticks' due times from here on.
        simulator.ResetStatistics()
        self._clock.start()

    def _monitor(self, status_port, station_context):
        timeout, channel, diagram = self.config.status_timeout, self.config.status_channel, self.diagram
        max_lateness = self.config.max_lateness
        last = {"status": status_port.Eval(station_context)[0], "at": 0.0, "shown": time.perf_counter()}
        clock, stream, duration = self._clock, self._stream, self.scenario.simulation_duration
        realtime = self.realtime

        def monitor(context):
            t = context.get_time()
            status = status_port.Eval(station_context)[0]
            if status != last["status"]:
                last["status"], last["at"] = status, t
            elif t - last["at"] > timeout:
                silence = 1e3 * (t - last["at"])
                return EventStatus.Failed(diagram, f"robot lost: no new {channel} status for {silence:.0f} ms "
                                                   f"(status_timeout {1e3 * timeout:g} ms) at t = {t:.3f} s; "
                                                   "stopped commanding")
            if realtime:
                tick = clock.record(t)
                if tick is not None and tick[1] > max_lateness:
                    return EventStatus.Failed(diagram, f"behind real time: the command of the tick at t = "
                                                       f"{tick[0]:.3f} s left {1e3 * tick[1]:.1f} ms after it was "
                                                       f"due (max_lateness {1e3 * max_lateness:g} ms); stopped "
                                                       "commanding")
            if stream is not None:
                now = time.perf_counter()
                if now - last["shown"] >= 1.0:
                    last["shown"] = now
                    stream.write(f"\r  t = {t:6.3f} / {duration:.3f} s")
                    stream.flush()
            return EventStatus.Succeeded()

        return monitor

    def advance_to(self, t: float) -> None:
        try:
            self.simulator.AdvanceTo(t)
        except RuntimeError as error:
            message = " ".join(str(error).split())
            if "robot lost" in message:
                raise RobotLost(message[message.index("robot lost"):]) from None
            if "behind real time" in message:
                raise BehindRealTime(message[message.index("behind real time"):]) from None
            raise

    def run(self) -> None:
        """Real time: advances to the scenario's end (the robot's clock drives nothing here)."""
        try:
            with frozen_heap(), realtime_scheduling(self.config.realtime_priority, "drake-afc robot run"):
                self.advance_to(self.scenario.simulation_duration)
        finally:
            self._wall_time = time.perf_counter() - self._wall_start
            if self._stream is not None:
                self._stream.write("\n")

    def deadline_stats(self) -> DeadlineStats:
        return self._clock.stats()

    def result(self) -> Result:
        """The run's Result: the scenario's metrics and timeseries from what the station measured, and
        ``metrics["robot_loop"]``: the bus, the wrench source and (real time) the deadlines."""
        if self._wall_time is None:
            self._wall_time = time.perf_counter() - self._wall_start
        timeseries = collect_timeseries(self.handles, self.simulator.get_context())
        metrics = compute_metrics(self.scenario, self.handles, timeseries)
        metrics["wall_time_s"] = self._wall_time
        metrics["realtime_factor"] = self.simulator.get_context().get_time() / self._wall_time
        loop = {"lcm_url": self.lcm.get_lcm_url(), "wrench_source": self.config.wrench_source,
                "realtime": self.realtime, "control_period_s": self.scenario.control_period,
                "control_delay_s": self.scenario.control_delay}
        if self.realtime:
            loop.update(self.deadline_stats().summary())
        metrics["robot_loop"] = loop
        return Result(scenario=self.scenario, metrics=json_ready(metrics), timeseries=timeseries,
                      handles=self.handles, diagram=self.diagram)


class SimIiwaRun:
    """The simulated iiwa for ``scenario`` (the surface where its plan expects it) on ``lcm`` (None:
    ``config.lcm_url``). ``realtime``: paced by the wall clock, status deadlines counted."""

    def __init__(self, scenario: Scenario, config: SimIiwaConfig, lcm=None, *, realtime: bool = True,
                 stream=None):
        validated(scenario)
        validated(config)
        self.scenario, self.config, self.realtime, self._stream = scenario, config, realtime, stream
        self.lcm = DrakeLcm(config.lcm_url) if lcm is None else lcm
        nominal = build_nominal_plant(scenario.robot.model, tool_length=scenario.robot.tool_length)
        q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
        top_face = surface_top_face(scenario, nominal_plan_for(scenario, nominal, q0))
        self.robot = build_sim_iiwa(scenario, config, self.lcm, top_face)
        self.simulator = None
        horizon = config.duration if config.duration is not None else 3600.0
        self._clock = _TickClock(config.period, 0.0, min(horizon, 3600.0))

    def initialize(self) -> None:
        """The Simulator, initialised at t = 0: the first status is published."""
        simulator = Simulator(self.robot.diagram)
        ApplySimulatorConfig(self.scenario.simulator, simulator)
        simulator.set_target_realtime_rate(1.0 if self.realtime else 0.0)
        if self.realtime:
            clock, stream, last = self._clock, self._stream, {"shown": time.perf_counter()}

            def monitor(context):
                clock.record(context.get_time())
                if stream is not None and time.perf_counter() - last["shown"] >= 1.0:
                    last["shown"] = time.perf_counter()
                    stream.write(f"\r  robot t = {context.get_time():8.3f} s")
                    stream.flush()
                return EventStatus.Succeeded()

            simulator.set_monitor(monitor)
        self.simulator = simulator
        simulator.Initialize()
        # The Simulator paces against the wall clock from its statistics' reset: the ticks' due times from here on.
        simulator.ResetStatistics()
        self._clock.start()

    def advance_to(self, t: float) -> None:
        self.simulator.AdvanceTo(t)

    def deadline_stats(self) -> DeadlineStats:
        return self._clock.stats()


def run_on_robot(scenario: Scenario, config: HardwareStationConfig, out_dir=None, *, lcm=None, quiet: bool = True,
                 inputs=()) -> Result:
    """Runs ``scenario``'s controller against the LCM robot in real time (:class:`ControllerRun`) and, with
    ``out_dir``, writes what ``drake-afc run`` writes (metrics.json with ``robot_loop``, timeseries.npz, figures,
    scenario.yaml, the diagram, complete.json last) atomically: a run that fails (the robot lost, Ctrl-C) leaves
    nothing new. The sampled law is designed for a loop delay of at least ``config.loop_delay(control_period)``
    (:class:`ControllerRun`): set the scenario's control_delay for a longer one."""
    stream = None if quiet else sys.stderr
    with threadpool_limits(limits=1, user_api="blas"):
        if out_dir is None:
            return _run_controller(scenario, config, lcm, stream)
        with run_folder(out_dir, inputs) as partial:
            result = _run_controller(scenario, config, lcm, stream)
            files = write_outputs(result, partial)
    result.out_dir = Path(out_dir).resolve()
    result.files = {key: result.out_dir / path.relative_to(partial) for key, path in files.items()}
    return result


def _run_controller(scenario, config, lcm, stream) -> Result:
    run = ControllerRun(scenario, config, lcm, realtime=True, stream=stream)
    run.wait_for_robot()
    run.initialize()
    run.run()
    return run.result()


def run_sim_iiwa(scenario: Scenario, config: SimIiwaConfig, *, lcm=None, quiet: bool = True,
                 stats_path=None) -> DeadlineStats:
    """Runs the simulated robot in real time for ``config.duration`` s (None: until Ctrl-C or SIGTERM, which end
    it as a KeyboardInterrupt). Returns its status deadlines (a status is late when it leaves more than a period
    after its time); with ``stats_path`` they are also written there as JSON, however the run ends."""
    run = SimIiwaRun(scenario, config, lcm, realtime=True, stream=None if quiet else sys.stderr)
    try:
        with threadpool_limits(limits=1, user_api="blas"), frozen_heap(), realtime_scheduling(
                config.realtime_priority, "drake-afc robot sim"):
            run.initialize()
            end = np.inf if config.duration is None else config.duration
            t = 0.0
            while t < end:
                t = min(end, t + 0.1)
                run.advance_to(t)
    finally:
        if stats_path is not None:
            write_json_atomically(Path(stats_path), run.deadline_stats().summary())
    return run.deadline_stats()


def write_json_atomically(path: Path, data: dict) -> None:
    """``data`` as JSON at ``path``, written beside it and renamed into place (SIGINT and SIGTERM wait)."""
    import json

    from drake_afc.simulation import signals_deferred

    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    with signals_deferred():
        partial.write_text(json.dumps(json_ready(data), indent=2, sort_keys=True) + "\n")
        os.replace(partial, path)


def run_lockstep(scenario: Scenario, robot_config: SimIiwaConfig | None = None,
                 station_config: HardwareStationConfig | None = None, *, duration: float | None = None,
                 robot_stops_at: float | None = None, design_for_robot_delay: bool = True):
    """The LCM loop in one process: the simulated robot and the controller on one ``memq://`` bus, advanced one
    control period at a time (robot to t_k, then the controller to t_k + command_publish_offset), so that the
    command of tick k acts on the arm from t_k + the robot's command delay (command_delay_steps periods; 0: from
    t_k, as in the direct sampled run). The start guards are off. ``design_for_robot_delay``: the sampled law is
    designed for that delay (:func:`designed_for_loop_delay`); False: for the scenario's control_delay as it is (a
    design that does not know the robot's delay). ``robot_stops_at`` (s): the robot is no longer advanced from then
    on (a killed robot). Returns (ControllerRun, SimIiwaRun); the controller's ``result()`` has the metrics."""
    lcm = DrakeLcm("memq://")
    period = scenario.control_period
    robot_config = SimIiwaConfig() if robot_config is None else robot_config
    if design_for_robot_delay and robot_config.command_delay_steps and period is not None:
        scenario = designed_for_loop_delay(scenario, robot_config.command_delay_steps * period)
    robot_config = dataclasses.replace(robot_config, lcm_url="memq://", period=period, start_command_guard=0.0)
    station_config = HardwareStationConfig() if station_config is None else station_config
    station_config = dataclasses.replace(station_config, lcm_url="memq://", start_command_guard=0.0)
    with threadpool_limits(limits=1, user_api="blas"):
        robot = SimIiwaRun(scenario, robot_config, lcm, realtime=False)
        controller = ControllerRun(scenario, station_config, lcm, realtime=False)
        robot.initialize()
        controller.wait_for_robot("the simulated robot")
        controller.initialize()
        offset = station_config.command_publish_offset
        end = scenario.simulation_duration if duration is None else duration
        steps = int(round(end / period))
        controller.advance_to(offset)
        for k in range(1, steps + 1):
            t = k * period
            if robot_stops_at is None or t <= robot_stops_at:
                robot.advance_to(t)
            controller.advance_to(min(t + offset, end) if k == steps else t + offset)
    return controller, robot


