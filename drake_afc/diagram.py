"""Composes the closed-loop diagram of a scenario: plant, sensor, projector, plan, force loop, controller."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_afc.force_sensor import ForceSensor
from drake_afc.plant_builder import (TIP_RADIUS, TOOL_FRAME, SimulationPlant, add_simulation_plant,
                                     build_nominal_plant)
from drake_afc.projector import TaskNullSpaceProjector
from drake_afc.reference_controller import ReferenceImpedanceController
from drake_afc.adaptive_config import AdaptiveFuzzy, Oracle
from drake_afc.scenario import JointInverseDynamics, ReferenceImpedance, Scenario
from drake_afc.stiffness_estimator import StiffnessEstimator
from drake_afc.trajectory import NominalPlan, NominalTrajectorySource, make_nominal_plan
from drake_afc.trajectory_adapter import TrajectoryAdapter


@dataclass
class DiagramHandles:
    """What a caller needs to run, inspect and log the diagram. No controller holds ``sim``."""

    sim: SimulationPlant
    projector: TaskNullSpaceProjector
    sensor: ForceSensor
    trajectory: NominalTrajectorySource
    controller: object
    plan: NominalPlan
    q0: np.ndarray
    surface_normal: np.ndarray  # unit, into the environment
    surface_point: np.ndarray  # a point of the plane the tool point E touches (top face offset by the tip radius)
    estimator: StiffnessEstimator | None = None
    adapter: TrajectoryAdapter | None = None
    meshcat: Meshcat | None = None
    visualizer: MeshcatVisualizer | None = None
    loggers: dict = field(default_factory=dict)


def nominal_plan_for(scenario: Scenario, nominal_projector: TaskNullSpaceProjector, q0: np.ndarray) -> NominalPlan:
    """The scenario's plan, starting from the tool pose at q(0) (nominal kinematics) with the initial error."""
    start = nominal_projector.compute(q0, np.zeros(7))
    t = scenario.trajectory
    return make_nominal_plan(start.position, start.rotation, scenario.surface.unit_normal(), t.descent,
                             t.contact_time, t.profile, t.initial_position_offset, t.initial_rotation_offset)


def build_diagram(scenario: Scenario, meshcat: Meshcat | None = None):
    """Builds the closed loop of ``scenario``. Returns (diagram, handles).

    With ``meshcat`` the scene and the contact forces are drawn there (and can be recorded).
    """
    scenario.validate()
    builder = DiagramBuilder()
    q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
    n = scenario.surface.unit_normal()

    nominal_plant = build_nominal_plant(scenario.robot.model)
    pc = scenario.projector
    projector = builder.AddNamedSystem("projector", TaskNullSpaceProjector(
        nominal_plant, TOOL_FRAME, pc.null_scaling, pc.singular_threshold, pc.max_damping))
    plan = nominal_plan_for(scenario, projector, q0)
    top_face = (np.asarray(scenario.surface.position, dtype=float) if scenario.surface.position is not None
                else plan.end_position + TIP_RADIUS * n)
    surface_point = top_face - TIP_RADIUS * n

    sim = add_simulation_plant(builder, scenario.plant, scenario.robot, scenario.surface, top_face)
    plant = sim.plant
    plant.SetDefaultPositions(sim.arm, q0)
    builder.Connect(plant.get_state_output_port(sim.arm), projector.GetInputPort("estimated_state"))

    fs = scenario.force_sensor
    sensor = builder.AddNamedSystem("force_sensor", ForceSensor(
        sim.tip_body.index(), sim.tool_frame.GetFixedPoseInBodyFrame().translation(), fs.noise_std, fs.bias,
        fs.seed, fs.sample_period))
    builder.Connect(plant.get_contact_results_output_port(), sensor.get_contact_results_input_port())
    builder.Connect(plant.get_body_poses_output_port(), sensor.get_body_poses_input_port())
    wrench_port = sensor.GetOutputPort("contact_wrench")

    trajectory = builder.AddNamedSystem("nominal_trajectory", NominalTrajectorySource(plan))
    desired_port = trajectory.GetOutputPort("desired_task_state")
    handles = DiagramHandles(sim=sim, projector=projector, sensor=sensor, trajectory=trajectory,
                             controller=None, plan=plan, q0=q0, surface_normal=n, surface_point=surface_point)

    force_loop = scenario.force_loop
    if force_loop.enabled:
        estimator = builder.AddNamedSystem("stiffness_estimator", StiffnessEstimator(force_loop, n, surface_point))
        adapter = builder.AddNamedSystem("trajectory_adapter", TrajectoryAdapter(
            force_loop, n, surface_point, scenario.trajectory.contact_time))
        builder.Connect(wrench_port, estimator.get_contact_wrench_input_port())
        builder.Connect(projector.GetOutputPort("task_pose"), estimator.get_task_pose_input_port())
        builder.Connect(desired_port, adapter.get_nominal_task_state_input_port())
        builder.Connect(estimator.get_stiffness_estimate_output_port(), adapter.get_stiffness_estimate_input_port())
        builder.Connect(wrench_port, adapter.get_contact_wrench_input_port())
        desired_port = adapter.get_desired_task_state_output_port()
        handles.estimator, handles.adapter = estimator, adapter

    handles.controller, torque_port, task_force_port = _add_controller(
        builder, scenario, handles, desired_port, wrench_port)
    builder.Connect(torque_port, plant.get_actuation_input_port(sim.arm))

    log = scenario.output.log_period
    loggers = {
        "state": plant.get_state_output_port(sim.arm),
        "commanded_torque": torque_port,
        "applied_torque": plant.get_net_actuation_output_port(sim.arm),
        "contact_wrench": wrench_port,
        "desired_task_state": desired_port,
        "nominal_task_state": trajectory.GetOutputPort("desired_task_state"),
        "task_pose": projector.GetOutputPort("task_pose"),
        "task_velocity": projector.GetOutputPort("task_velocity"),
        "null_velocity": projector.GetOutputPort("null_velocity"),
        "manipulability": projector.GetOutputPort("manipulability"),
    }
    if task_force_port is not None:
        loggers["task_force"] = task_force_port
    if handles.estimator is not None:
        loggers["stiffness_estimate"] = handles.estimator.get_stiffness_estimate_output_port()
        loggers["stability_bound"] = handles.estimator.get_stability_bound_output_port()
        loggers["estimator_status"] = handles.estimator.get_estimator_status_output_port()
        loggers["force_loop_state"] = handles.adapter.get_force_loop_state_output_port()
    for name, port in loggers.items():
        handles.loggers[name] = LogVectorOutput(port, builder, log)

    if meshcat is not None:
        period = 1.0 / scenario.output.replay_frames_per_second
        handles.meshcat = meshcat
        handles.visualizer = MeshcatVisualizer.AddToBuilder(
            builder, sim.scene_graph, meshcat, MeshcatVisualizerParams(publish_period=period, role=Role.kIllustration))
        ContactVisualizer.AddToBuilder(builder, plant, meshcat, ContactVisualizerParams(
            publish_period=period, newtons_per_meter=50.0, radius=0.004))
    diagram = builder.Build()
    diagram.set_name(scenario.name)
    return diagram, handles


def _add_controller(builder, scenario: Scenario, handles: DiagramHandles, desired_port, wrench_port):
    """Adds the scenario's controller. Returns (controller, joint-torque port, task-force port or None)."""
    config = scenario.controller
    if isinstance(config, ReferenceImpedance):
        controller = builder.AddNamedSystem("controller", ReferenceImpedanceController(
            config, handles.q0, handles.surface_normal, scenario.force_loop.desired_force,
            scenario.trajectory.contact_time))
        builder.Connect(handles.projector.GetOutputPort("kinematics"), controller.GetInputPort("kinematics"))
        builder.Connect(desired_port, controller.GetInputPort("desired_task_state"))
        builder.Connect(wrench_port, controller.GetInputPort("contact_wrench"))
        builder.Connect(controller.GetOutputPort("task_force"), handles.projector.GetInputPort("task_force"))
        return controller, handles.projector.GetOutputPort("generalized_force"), controller.GetOutputPort("task_force")
    if isinstance(config, (AdaptiveFuzzy, Oracle)):
        from drake_afc.fuzzy_adaptive_controller import add_fuzzy_adaptive_controller
        return add_fuzzy_adaptive_controller(builder, scenario, handles, desired_port, wrench_port)
    if isinstance(config, JointInverseDynamics):
        from drake_afc.joint_inverse_dynamics import add_joint_inverse_dynamics
        return add_joint_inverse_dynamics(builder, config, scenario.simulation_duration, handles.projector,
                                          handles.plan, handles.q0, handles.sim)
    raise TypeError(f"unknown controller config {type(config).__name__}")
