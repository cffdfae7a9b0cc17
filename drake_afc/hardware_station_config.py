"""The hardware station's config (drake_afc.hardware_station): the LCM bus, the channels, the wrench source and the
guards of the controller side of a robot that speaks Drake's iiwa LCM messages (drake-iiwa-driver's torque-only
app, or the simulated robot of drake_afc.sim_iiwa_lcm)."""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.
import typing
from dataclasses import dataclass

from drake_afc.realtime_scheduling import require_realtime_priority
from drake_afc.validation import (
    require,
    require_choice,
    require_finite_vector,
    require_non_negative,
    require_positive,
    require_range,
)

# The default LCM URL: UDP multicast with ttl=0, so that no packet leaves the machine (Drake's default group is
# 239.255.76.67:7667; another group keeps these runs off a lab's default bus).
DEFAULT_LCM_URL = "udpm://239.241.129.92:20185?ttl=0"
WRENCH_SOURCES = ("force_torque_sensor", "external_torques")
FORCE_TORQUE_FRAMES = ("world", "tool")


def require_lcm_bus(config, path: str, channels=("status_channel", "command_channel", "force_torque_channel")):
    """Checks ``config.lcm_url`` (a udpm:// or memq:// URL) and its ``channels`` (non-empty names)."""
    url = config.lcm_url
    require(isinstance(url, str) and "://" in url and url.split("://")[0] in ("udpm", "memq"), f"{path}.lcm_url",
            f"must be a udpm:// or memq:// URL, got {url!r}")
    for name in channels:
        value = getattr(config, name)
        require(isinstance(value, str) and value.strip() == value and value != "", f"{path}.{name}",
                f"must be a non-empty channel name, got {value!r}")


@dataclass
class HardwareStationConfig:
    """The controller side of an LCM robot. Times are wall-clock seconds in a real-time run and simulated seconds
    in a lockstep one (drake_afc.robot_loop)."""

    # The LCM bus: "udpm://...?ttl=0" between processes on one machine, "memq://" within one process.
    lcm_url: str = DEFAULT_LCM_URL
    status_channel: str = "IIWA_STATUS"
    command_channel: str = "IIWA_COMMAND"
    # The command of the tick at t_k is published at t_k + command_publish_offset (s, in (0, control period)):
    # right after the tick's update, so that a command goes out as soon as it is computed.
    command_publish_offset: float = 1e-5
    # Where contact_wrench comes from: "force_torque_sensor" (lcmt_force_torque messages on
    # force_torque_channel, expressed in force_torque_frame, moments about the tool point E) or
    # "external_torques" (F = pinv(J^T) tau_ext from the status's external joint torques, J of E in the world).
    wrench_source: str = "force_torque_sensor"
    force_torque_channel: str = "FORCE_TORQUE"
    # "world": the message's [force; torque] are world-frame; "tool": along the axes of the tool frame E.
    force_torque_frame: str = "world"
    # Damping (m or N m / N, >= 0) of the external-torque estimate's least squares: (J J^T + damping^2 I)^-1 J tau;
    # 0: the pseudoinverse.
    external_torque_damping: float = 0.0
    # A first-order low-pass filter (time constant, s, >= 0; 0: none) on the external joint torques before the
    # estimate, discrete at the control period (Drake's SimIiwaDriver filters them too): the estimate's noise is
    # the torques' amplified by pinv(J^T).
    external_torque_filter_time_constant: float = 0.0
    # The torque command (gravity already subtracted) is saturated at these (N m, 7 positive numbers); None: the
    # model's effort limits.
    torque_limits: typing.Optional[typing.List[float]] = None
    # Wall seconds to wait for the first status before giving up (a clear error names the channel and the URL).
    startup_timeout: float = 10.0
    # Wall seconds between the first status and the first command: drake-iiwa-driver aborts on a command within
    # its start_command_guard (0.25 s) of its first status.
    start_command_guard: float = 0.3
    # The run stops (and stops commanding) when no new status came for this long (s): the driver itself holds
    # after 50 ms without a command.
    status_timeout: float = 0.05
    # A real-time run stops (and stops commanding) when a tick's command leaves more than this after the tick was
    # due (s): a controller that far behind the wall clock would command from states the arm has long left, and
    # catching up tick by tick does not shorten that delay. A single late tick (a page fault, the OS) is in the
    # deadline counts; a lag this long is no real-time control.
    max_lateness: float = 0.05
    # The robot driver's step (s; drake-iiwa-driver: FRI at 1 ms). drake-afc robot run designs the sampled law for
    # a loop delay of at least two of them and a tick (loop_delay; the scenario's control_delay, raised to it:
    # drake_afc.robot_loop.designed_for_loop_delay).
    robot_period: float = 0.001
    # A real-time run's scheduling: None, the OS default; 1..99, SCHED_FIFO at that priority while it runs (the
    # privilege needed; drake_afc.realtime_scheduling: under the default scheduler a waking loop can wait several
    # milliseconds for a busy core).
    realtime_priority: typing.Optional[int] = None

    def loop_delay(self, control_period: float) -> float:
        """The least loop delay (s) a real-time run at ``control_period`` (s) is designed for: from the state a tick
        reads to the driver's step that applies its command, at least two robot steps and at least one tick. The
        controller's ticks run on its own clock, so the status it reads is up to one step old (ticks slower than
        the robot's steps poll the bus just before each tick, drake_afc.hardware_station's status_poll; at a tick of
        one robot step the status can be up to that tick older), and its command acts at the first step after it
        arrives: up to one more. A tick's command leaves after its latency, which grows with the tick (the status
        messages a tick handles): against the simulated robot in real time a 4 ms tick designed for the two steps
        (2 ms) left the velocity limits within 0.03 s where its median latency was 1.8 ms, and held designed for
        the tick (docs/hardware.md, "Real time, measured")."""
        return max(2.0 * self.robot_period, float(control_period))

    def validate(self, path: str = "hardware") -> "HardwareStationConfig":
        require_lcm_bus(self, path)
        require_range(self.command_publish_offset, f"{path}.command_publish_offset", 0.0, 0.1, open_low=True,
                      unit="s")
        require_choice(self.wrench_source, WRENCH_SOURCES, f"{path}.wrench_source")
        require_choice(self.force_torque_frame, FORCE_TORQUE_FRAMES, f"{path}.force_torque_frame")
        require_non_negative(self.external_torque_damping, f"{path}.external_torque_damping")
        require_range(self.external_torque_filter_time_constant, f"{path}.external_torque_filter_time_constant",
                      0.0, 10.0, unit="s")
        if self.torque_limits is not None:
            limits = require_finite_vector(self.torque_limits, 7, f"{path}.torque_limits", unit="N m")
            require(bool(all(limits > 0)), f"{path}.torque_limits", f"must be positive, got {self.torque_limits}")
        require_positive(self.startup_timeout, f"{path}.startup_timeout", "s")
        require_non_negative(self.start_command_guard, f"{path}.start_command_guard", "s")
        require_positive(self.status_timeout, f"{path}.status_timeout", "s")
        require_positive(self.max_lateness, f"{path}.max_lateness", "s")
        require_range(self.robot_period, f"{path}.robot_period", 0.0, 0.1, open_low=True, unit="s")
        require_realtime_priority(self.realtime_priority, f"{path}.realtime_priority")
        return self
