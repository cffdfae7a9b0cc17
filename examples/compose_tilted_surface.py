"""Compose your own diagram: the adaptive fuzzy force controller pressing F_d = 5 N on a surface tilted 15 deg,
with a 15 cm probe, built block by block in Python (no scenario file). Writes tilted_surface_force.png.

    .venv/bin/python examples/compose_tilted_surface.py
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.all import (  # noqa: E402
    ApplySimulatorConfig,
    DiagramBuilder,
    LogVectorOutput,
    MultibodyPlantConfig,
    Simulator,
    SimulatorConfig,
)

from drake_afc.diagram import (  # noqa: E402
    add_force_loop,
    add_fuzzy_adaptive_controller,
    add_nominal_trajectory,
    add_projector,
)
from drake_afc.math.force_loop import ForceLoopConfig  # noqa: E402
from drake_afc.plant_builder import TIP_RADIUS, build_nominal_plant  # noqa: E402
from drake_afc.scenario_plan import plan_from_initial_pose  # noqa: E402
from drake_afc.station import add_station  # noqa: E402
from drake_afc.station_config import RobotConfig, SurfaceConfig  # noqa: E402
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy  # noqa: E402


def run(duration=4.0, contact_time=2.0, tilt_deg=15.0, tool_length=0.15, stiffness=300.0):
    """Simulates the composed diagram for ``duration`` s. Returns (times s, normal contact force N)."""
    tilt = np.deg2rad(tilt_deg)
    normal = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])  # into the surface: "down", tilted about y
    robot = RobotConfig(tool_length=tool_length, initial_joint_positions_deg=[10, 20, 30, 10, 50, 60, 70])
    q0 = np.deg2rad(robot.initial_joint_positions_deg)
    nominal = build_nominal_plant(tool_length=tool_length)  # the controllers' model: kinematics and nominal dynamics
    plan = plan_from_initial_pose(nominal, q0, normal, descent=0.06, contact_time=contact_time)

    builder = DiagramBuilder()
    plant_config = MultibodyPlantConfig(time_step=0.0, contact_model="point", stiction_tolerance=1e-2)
    surface = SurfaceConfig(normal=list(normal), stiffness=stiffness)  # K_e: unknown to the controller
    top_face = plan.end_position + TIP_RADIUS * normal  # the tip touches it where the plan ends
    station = add_station(builder, plant_config, robot, surface, top_face)  # plant, force sensor, torque limits
    projector = add_projector(builder, nominal, station.GetOutputPort("state"))
    wrench = station.GetOutputPort("contact_wrench")
    source = add_nominal_trajectory(builder, plan)
    controller_config = AdaptiveFuzzy()
    _, adapter = add_force_loop(builder, ForceLoopConfig(desired_force=5.0, eta=1800.0), normal, plan.end_position,
                                contact_time, wrench, projector, source.GetOutputPort("desired_task_state"),
                                controller_config)
    add_fuzzy_adaptive_controller(builder, controller_config, projector, plan, q0,
                                  adapter.GetOutputPort("desired_task_state"), wrench,
                                  contact_time=contact_time, duration=duration)
    builder.Connect(projector.GetOutputPort("generalized_force"), station.GetInputPort("actuation"))
    force_log = LogVectorOutput(wrench, builder, 1e-3)

    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=2e-3, accuracy=1e-5),
                         simulator)
    simulator.AdvanceTo(duration)
    log = force_log.FindLog(simulator.get_context())
    return log.sample_times(), -log.data()[:3].T @ normal  # the surface pushes back along -normal


if __name__ == "__main__":
    t, force = run()
    plt.plot(t, force, label="normal contact force")
    plt.axhline(5.0, color="k", linestyle="--", label="F_d")
    plt.xlabel("t (s)"), plt.ylabel("force (N)"), plt.legend()
    plt.savefig("tilted_surface_force.png", dpi=120)
    print(f"final force {force[-1]:.3f} N (F_d = 5 N); figure: tilted_surface_force.png")
