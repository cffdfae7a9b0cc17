"""The composition API: one function per block that adds it to a ``DiagramBuilder`` and wires it, and
:func:`build_diagram`, which composes a scenario's closed loop with exactly these functions.

A user's own diagram uses the same calls (README "Compose your own diagram", ``examples/compose_tilted_surface.py``):

    sim = add_simulation_plant(builder, plant_config, robot, surface, top_face)      # drake_afc.plant_builder
    projector = add_projector(builder, build_nominal_plant(), sim.plant.get_state_output_port(sim.arm))
    sensor = add_force_sensor(builder, sim)
    source = add_nominal_trajectory(builder, plan)
    estimator, adapter = add_force_loop(builder, force_loop, normal, surface_point, contact_time, ...)
    controller = add_fuzzy_adaptive_controller(builder, config, projector, plan, q0, ...)  # or the others
    add_torque_saturation(builder, sim.plant, sim.arm, projector.GetOutputPort("generalized_force"))

Ports are connected by name; each function returns the systems it added. Units are SI, vectors in the world
frame W unless a docstring says otherwise.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.primitives import LogVectorOutput, Saturation, ZeroOrderHold

from drake_afc.adaptive_config import AdaptiveFuzzy, Oracle
from drake_afc.force_loop import ForceLoopConfig
from drake_afc.force_sensor import ForceSensor
from drake_afc.plant_builder import (ARM_LINKS, TIP_RADIUS, TOOL_FRAME, SimulationPlant, add_simulation_plant,
                                     build_nominal_plant)
from drake_afc.projector import TaskNullSpaceProjector
from drake_afc.reference_controller import ReferenceImpedanceController
from drake_afc.scenario import JointInverseDynamics, ReferenceImpedance, Scenario
from drake_afc.singularity_guard import SingularityGuard
from drake_afc.stiffness_estimator import StiffnessEstimator
from drake_afc.task_view import ForceDisplay, ForceDisplaySystem, TaskView, TaskViewConfig, show_task, task_view
from drake_afc.trajectory import InitialErrorCorrection, NominalPlan, NominalTrajectorySource, make_nominal_plan
from drake_afc.trajectory_adapter import TrajectoryAdapter

__all__ = [
    "DiagramHandles",
    "add_projector",
    "add_force_sensor",
    "add_nominal_trajectory",
    "add_force_loop",
    "add_reference_impedance_controller",
    "add_torque_saturation",
    "add_zero_order_hold",
    "latch_initial_sample",
    "add_signal_loggers",
    "add_meshcat_visualization",
    "scenario_task_view",
    "plan_from_initial_pose",
    "plan_initial_error_correction",
    "build_diagram",
]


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
    saturation: Saturation | None = None
    singularity_guard: SingularityGuard | None = None  # the fallback after a task-space controller
    control_hold: ZeroOrderHold | None = None  # the torque's zero-order hold of a sampled controller
    meshcat: Meshcat | None = None
    visualizer: MeshcatVisualizer | None = None
    loggers: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------------------
# One function per block


def add_projector(builder: DiagramBuilder, nominal_plant, state_port, frame_name: str = TOOL_FRAME, *,
                  null_scaling: str = "mass", singular_threshold: float = 1e-3, max_damping: float = 1e-4,
                  residual_damping: float = 20.0, name: str = "projector") -> TaskNullSpaceProjector:
    """Adds the task/null-space projector for the frame ``frame_name`` of ``nominal_plant`` (the controllers'
    model, e.g. :func:`drake_afc.plant_builder.build_nominal_plant`) and connects ``state_port`` (the arm's
    14-vector [q; qdot], rad and rad/s) to its ``estimated_state``. Raises ValueError if the plant has no such
    frame. Its ``task_force`` input is left for a controller; ``generalized_force`` (N m) is the joint torque.
    """
    projector = builder.AddNamedSystem(name, TaskNullSpaceProjector(
        nominal_plant, frame_name, null_scaling, singular_threshold, max_damping, residual_damping))
    builder.Connect(state_port, projector.GetInputPort("estimated_state"))
    return projector


def add_force_sensor(builder: DiagramBuilder, sim: SimulationPlant, *, noise_std: float = 0.0, bias=None,
                     seed: int = 0, sample_period: float = 1e-3, dropout=None,
                     name: str = "force_sensor") -> ForceSensor:
    """Adds a wrist force/torque sensor measuring the contact wrench on the probe tip of ``sim`` (at the tool
    point E, world frame, N and N m), sampled every ``sample_period`` s with Gaussian noise ``noise_std`` (N)
    and a constant ``bias`` (6); ``dropout`` (a drake_afc.faults.SensorDropout) injects a NaN or frozen window.
    Wired to the plant's contact results and body poses."""
    sensor = builder.AddNamedSystem(name, ForceSensor(
        sim.tip_body.index(), sim.tool_frame.GetFixedPoseInBodyFrame().translation(), noise_std, bias, seed,
        sample_period, dropout))
    builder.Connect(sim.plant.get_contact_results_output_port(), sensor.get_contact_results_input_port())
    builder.Connect(sim.plant.get_body_poses_output_port(), sensor.get_body_poses_input_port())
    return sensor


def add_nominal_trajectory(builder: DiagramBuilder, plan: NominalPlan,
                           name: str = "nominal_trajectory") -> NominalTrajectorySource:
    """Adds the source playing ``plan`` (desired pose, twist and acceleration of E; see
    :func:`plan_from_initial_pose`). Its output is ``desired_task_state``."""
    return builder.AddNamedSystem(name, NominalTrajectorySource(plan))


def _held_joint(controller) -> tuple[int | None, float]:
    """(the joint index the controller's null task holds still, its |Z_j| threshold): N2's joint 2, else None."""
    if isinstance(controller, (AdaptiveFuzzy, Oracle)) and controller.null_reference == "N2":
        return 1, controller.null_joint2_min_abs_z
    return None, 0.1


def add_force_loop(builder: DiagramBuilder, config: ForceLoopConfig, surface_normal, surface_point,
                   contact_time: float, wrench_port, projector: TaskNullSpaceProjector, nominal_task_state_port,
                   controller=None) -> tuple[StiffnessEstimator, TrajectoryAdapter]:
    """Adds the stiffness estimator and the trajectory adapter (the outer force loop, docs/method.md (Stiffness estimation and trajectory adaptation)).

    ``surface_normal`` (unit, into the surface) and ``surface_point`` (m, world; on the plane the tool point
    touches) describe the contact plane; ``wrench_port`` is the measured wrench, ``projector`` gives the tool
    pose and the kinematics, and ``nominal_task_state_port`` is the trajectory to shift. The adapter bounds its
    approach speed by the robot's joint velocity limits (``config.approach_speed_fraction``), keeping still the
    joint that the null task of ``controller`` (its config: AdaptiveFuzzy or Oracle with N2) holds. The
    controller's desired input is then ``adapter.get_desired_task_state_output_port()``. Returns (estimator, adapter).
    """
    config.validate("force_loop")
    held_joint, min_abs_z = _held_joint(controller)
    estimator = builder.AddNamedSystem("stiffness_estimator", StiffnessEstimator(config, surface_normal,
                                                                                 surface_point))
    adapter = builder.AddNamedSystem("trajectory_adapter", TrajectoryAdapter(
        config, surface_normal, surface_point, contact_time,
        velocity_limits=projector.nominal_plant.GetVelocityUpperLimits(), held_joint=held_joint, min_abs_z=min_abs_z))
    if config.approach_speed_fraction is not None:
        builder.Connect(projector.GetOutputPort("kinematics"), adapter.get_kinematics_input_port())
    builder.Connect(wrench_port, estimator.get_contact_wrench_input_port())
    builder.Connect(projector.GetOutputPort("task_pose"), estimator.get_task_pose_input_port())
    builder.Connect(nominal_task_state_port, adapter.get_nominal_task_state_input_port())
    builder.Connect(estimator.get_stiffness_estimate_output_port(), adapter.get_stiffness_estimate_input_port())
    builder.Connect(wrench_port, adapter.get_contact_wrench_input_port())
    return estimator, adapter


def add_reference_impedance_controller(builder: DiagramBuilder, config: ReferenceImpedance,
                                       projector: TaskNullSpaceProjector, q0, desired_port, wrench_port, *,
                                       surface_normal, desired_force: float, contact_time: float,
                                       name: str = "controller") -> ReferenceImpedanceController:
    """Adds the exact-model operational-space impedance controller (the baseline) in a loop with
    ``projector`` (kinematics in, task_force out) pressing with ``desired_force`` (N) along ``surface_normal``
    from ``contact_time`` (s) on; ``q0`` (rad) is its posture reference. Joint torques: the projector's
    ``generalized_force``. Returns the controller."""
    controller = builder.AddNamedSystem(name, ReferenceImpedanceController(
        config, q0, surface_normal, desired_force, contact_time))
    builder.Connect(projector.GetOutputPort("kinematics"), controller.GetInputPort("kinematics"))
    builder.Connect(desired_port, controller.GetInputPort("desired_task_state"))
    builder.Connect(wrench_port, controller.GetInputPort("contact_wrench"))
    builder.Connect(controller.GetOutputPort("task_force"), projector.GetInputPort("task_force"))
    return controller


def add_torque_saturation(builder: DiagramBuilder, plant, model_instance, torque_port,
                          name: str = "torque_saturation") -> Saturation:
    """Adds a Saturation at the effort limits of ``model_instance``'s actuators (N m, from the model file)
    between ``torque_port`` and the plant's actuation input, so the commanded torque reaching the arm never
    exceeds them whatever the plant does with limits. Returns the Saturation."""
    limits = np.array([plant.get_joint_actuator(index).effort_limit()
                       for index in plant.GetJointActuatorIndices(model_instance)])
    if not np.all(np.isfinite(limits)) or np.any(limits <= 0):
        raise ValueError(f"the actuators of {plant.GetModelInstanceName(model_instance)} need finite positive "
                         f"effort limits to saturate at, got {limits}")
    saturation = builder.AddNamedSystem(name, Saturation(-limits, limits))
    builder.Connect(torque_port, saturation.get_input_port())
    builder.Connect(saturation.get_output_port(), plant.get_actuation_input_port(model_instance))
    return saturation


def add_singularity_guard(builder: DiagramBuilder, config, projector, desired_port, torque_port,
                          name: str = "singularity_guard"):
    """Adds a :class:`drake_afc.singularity_guard.SingularityGuard` (``config``: a SingularityGuardConfig) after a
    task-space controller's ``torque_port`` (e.g. ``projector``'s generalized_force): it reads the projector's
    kinematics and ``desired_port`` (the controller's DesiredTaskState). Connect its ``generalized_force`` output
    where ``torque_port`` went. Returns the guard."""
    guard = builder.AddNamedSystem(name, SingularityGuard(config, projector.nominal_plant.GetVelocityUpperLimits()))
    builder.Connect(projector.GetOutputPort("kinematics"), guard.GetInputPort("kinematics"))
    builder.Connect(desired_port, guard.GetInputPort("desired_task_state"))
    builder.Connect(torque_port, guard.GetInputPort("controller_torque"))
    return guard


def add_zero_order_hold(builder: DiagramBuilder, signal_port, period: float,
                        name: str = "control_sampler") -> ZeroOrderHold:
    """Adds a ZeroOrderHold sampling ``signal_port`` every ``period`` s (first sample at t = 0) and holding it:
    a sampled controller's torque between ticks. Connect its output where ``signal_port`` went. Returns it."""
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"the sampling period must be > 0 s, got {period}")
    hold = builder.AddNamedSystem(name, ZeroOrderHold(period, signal_port.size()))
    builder.Connect(signal_port, hold.get_input_port())
    return hold


def latch_initial_sample(hold: ZeroOrderHold, root_context) -> None:
    """Sets ``hold``'s state to its input at ``root_context``: the tick at t = 0, taken before the simulator's
    first publish, so that loggers see the torque the arm gets from t = 0 on (instead of the hold's zeros)."""
    context = hold.GetMyMutableContextFromRoot(root_context)
    hold.SetVectorState(context, hold.get_input_port().Eval(context))


def add_signal_loggers(builder: DiagramBuilder, ports: dict, period: float) -> dict:
    """Adds a VectorLogSink sampling every ``period`` s to each output port of ``ports`` (name -> port).
    Returns name -> logger (read them with ``logger.FindLog(root_context)``)."""
    return {name: LogVectorOutput(port, builder, period) for name, port in ports.items()}


def add_meshcat_visualization(builder: DiagramBuilder, sim: SimulationPlant, meshcat: Meshcat,
                              frames_per_second: float = 30.0, *, view: TaskView | None = None,
                              desired_force: float = 5.0, contact_wrench_port: OutputPort | None = None,
                              task_pose_port: OutputPort | None = None) -> MeshcatVisualizer:
    """Draws ``sim``'s scene (illustration geometry) in ``meshcat`` at ``frames_per_second``. Returns the
    MeshcatVisualizer.

    With a ``view`` (:func:`scenario_task_view`) the camera frames the task and the surface is drawn as a plate;
    with ``contact_wrench_port`` (the force sensor's) and ``task_pose_port`` (the projector's) the measured
    contact force is drawn at the tool point as the replay draws it (task_view.ForceDisplay: an arrow whose
    length is 25 cm at ``desired_force`` N, and its magnitude in N); without them the plant's contact forces
    are drawn by Drake's ContactVisualizer (50 N per metre)."""
    period = 1.0 / frames_per_second
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder, sim.scene_graph, meshcat, MeshcatVisualizerParams(publish_period=period, role=Role.kIllustration))
    if view is not None:
        show_task(meshcat, view)
    if contact_wrench_port is None or task_pose_port is None or view is None:
        ContactVisualizer.AddToBuilder(builder, sim.plant, meshcat, ContactVisualizerParams(
            publish_period=period, newtons_per_meter=50.0, radius=0.004))
        return visualizer
    display = builder.AddNamedSystem("force_display", ForceDisplaySystem(
        ForceDisplay(meshcat, view, desired_force), period))
    builder.Connect(contact_wrench_port, display.GetInputPort("contact_wrench"))
    builder.Connect(task_pose_port, display.GetInputPort("task_pose"))
    return visualizer


def scenario_task_view(scenario: Scenario, nominal_plant, plan: NominalPlan, q0) -> TaskView:
    """The replay's camera and plate for ``scenario``: the contact point (the plan's end projected on the surface),
    the tool's axis and the arm's link origins at ``q0`` (rad, the nominal kinematics), and room for the force
    arrow at 1.5 times the desired force."""
    context = nominal_plant.CreateDefaultContext()
    nominal_plant.SetPositions(context, np.asarray(q0, dtype=float))
    arm_points = [nominal_plant.GetBodyByName(name).EvalPoseInWorld(context).translation() for name in ARM_LINKS]
    tool_axis = nominal_plant.GetFrameByName(TOOL_FRAME).CalcPoseInWorld(context).rotation().col(2)
    outward = -scenario.surface.unit_normal()
    end = np.asarray(plan.end_position, dtype=float)
    contact_point = end - np.dot(end - surface_top_face(scenario, plan), outward) * outward  # on the plane
    return task_view(contact_point, outward, tool_axis, arm_points,
                     arrow_length=1.5 * TaskViewConfig().arrow_length_at_desired_force)


def plan_from_initial_pose(nominal_plant, q0, surface_normal, descent: float, contact_time: float,
                           profile: str = "quintic", position_offset=(0.0, 0.0, 0.0),
                           rotation_offset=(0.0, 0.0, 0.0), frame_name: str = TOOL_FRAME) -> NominalPlan:
    """The plan from the pose of ``frame_name`` at ``q0`` (rad; the nominal kinematics), shifted by the initial
    error (``position_offset`` m, ``rotation_offset`` rad as a rotation vector: x(0) - x_d(0)), moving
    ``descent`` m along ``surface_normal`` to reach the surface at ``contact_time`` s. ``nominal_plant`` may
    also be a TaskNullSpaceProjector (its nominal plant is used)."""
    nominal_plant = getattr(nominal_plant, "nominal_plant", nominal_plant)
    context = nominal_plant.CreateDefaultContext()
    nominal_plant.SetPositions(context, np.asarray(q0, dtype=float))
    X_WE = nominal_plant.CalcRelativeTransform(context, nominal_plant.world_frame(),
                                               nominal_plant.GetFrameByName(frame_name))
    return make_nominal_plan(X_WE.translation(), X_WE.rotation().matrix(), surface_normal, descent, contact_time,
                             profile, position_offset, rotation_offset)


# ---------------------------------------------------------------------------------------------------------
# A scenario's closed loop, composed with the functions above


_log = logging.getLogger(__name__)
LONG_CORRECTION = 5.0  # s: a correction this slow means a near-singular or unreachable path (logged)


def plan_initial_error_correction(projector, plan: NominalPlan, q0, speed_fraction: float = 0.8,
                                  ramp: float = 0.2, steps: int = 50) -> NominalPlan:
    """``plan`` with an InitialErrorCorrection from the tool pose at ``q0`` (rad) to the plan's start, timed so
    that the correction alone asks at most ``speed_fraction`` of the nominal plant's joint velocity limits.

    The duration follows from the motion: the correction's joint path is walked kinematically in ``steps``
    steps (dq = Jbar dx, the projector's inertia-weighted inverse, no null motion). A smooth trapezoid of
    duration T cruises at 1 / (T - ramp), so its joint speeds peak at the path's largest per-joint slope
    max_i(|dq_i / dsigma| / v_i) over T - ramp, and T = ramp + slope / speed_fraction (at least 2 ramp).
    Without an initial error (below 1e-9 m and rad) the plan is returned unchanged.
    """
    q = np.array(q0, dtype=float)
    zero = np.zeros(7)
    d = projector.compute(q, zero)
    position = d.position - plan.start_position
    angle_axis = RotationMatrix(d.rotation @ plan.rotation.T).ToAngleAxis()
    rotation = angle_axis.angle() * angle_axis.axis()
    if np.linalg.norm(position) < 1e-9 and np.linalg.norm(rotation) < 1e-9:
        return plan
    limits = np.asarray(projector.nominal_plant.GetVelocityUpperLimits(), dtype=float)
    rate = -np.concatenate([position, rotation])  # dx / dsigma: from the robot's pose toward the plan
    slope = 0.0
    for _ in range(steps):
        dq = d.J_bar @ rate
        slope = max(slope, float(np.max(np.abs(dq) / limits)))
        q = q + dq / steps
        d = projector.compute(q, zero)
    slope = max(slope, float(np.max(np.abs(d.J_bar @ rate) / limits)))
    duration = max(2.0 * ramp, ramp + slope / float(speed_fraction))
    if duration > LONG_CORRECTION:
        _log.warning("the initial error correction takes %.3g s at %g of the joint velocity limits: the straight "
                     "path from the tool pose at q(0) to the plan's start passes near a singularity or out of the "
                     "arm's reach", duration, speed_fraction)
    return dataclasses.replace(plan, correction=InitialErrorCorrection(position, rotation, duration, ramp))


def nominal_plan_for(scenario: Scenario, nominal_plant, q0: np.ndarray) -> NominalPlan:
    """The scenario's plan, starting from the tool pose at q(0) (nominal kinematics) with the initial error."""
    t = scenario.trajectory
    return plan_from_initial_pose(nominal_plant, q0, scenario.surface.unit_normal(), t.descent, t.contact_time,
                                  t.profile, t.initial_position_offset, t.initial_rotation_offset)


def surface_top_face(scenario: Scenario, plan: NominalPlan) -> np.ndarray:
    """A point (m, world) of the surface's top face: ``surface.position``, or else where the plan's end point
    puts the tip sphere just touching it (the tool point E is a tip radius above the face)."""
    if scenario.surface.position is not None:
        return np.asarray(scenario.surface.position, dtype=float)
    return plan.end_position + TIP_RADIUS * scenario.surface.unit_normal()


def build_diagram(scenario: Scenario, meshcat: Meshcat | None = None):
    """Builds the closed loop of ``scenario``. Returns (diagram, handles).

    With ``meshcat`` the scene and the contact forces are drawn there (and can be recorded).
    """
    scenario.validate()
    builder = DiagramBuilder()
    q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
    n = scenario.surface.unit_normal()

    pc = scenario.projector
    nominal_plant = build_nominal_plant(scenario.robot.model, tool_length=scenario.robot.tool_length)
    # The plan (and so the surface position) comes from the nominal kinematics, before the plant exists.
    plan = nominal_plan_for(scenario, nominal_plant, q0)
    top_face = surface_top_face(scenario, plan)
    surface_point = top_face - TIP_RADIUS * n

    sim = add_simulation_plant(builder, scenario.plant, scenario.robot, scenario.surface, top_face,
                               movable_surface=scenario.faults.surface_retraction is not None)
    plant = sim.plant
    plant.SetDefaultPositions(sim.arm, q0)
    projector = add_projector(builder, nominal_plant, plant.get_state_output_port(sim.arm), TOOL_FRAME,
                              null_scaling=pc.null_scaling, singular_threshold=pc.singular_threshold,
                              max_damping=pc.max_damping)
    fs = scenario.force_sensor
    sensor = add_force_sensor(builder, sim, noise_std=fs.noise_std, bias=fs.bias, seed=fs.seed,
                              sample_period=fs.sample_period, dropout=scenario.faults.sensor_dropout)
    wrench_port = sensor.GetOutputPort("contact_wrench")
    st = scenario.trajectory
    if st.initial_error_correction == "planned":
        plan = plan_initial_error_correction(projector, plan, q0, st.correction_speed_fraction,
                                             st.correction_ramp_time)
    trajectory = add_nominal_trajectory(builder, plan)
    desired_port = trajectory.GetOutputPort("desired_task_state")
    handles = DiagramHandles(sim=sim, projector=projector, sensor=sensor, trajectory=trajectory,
                             controller=None, plan=plan, q0=q0, surface_normal=n, surface_point=surface_point)

    if scenario.force_loop.enabled:
        handles.estimator, handles.adapter = add_force_loop(
            builder, scenario.force_loop, n, surface_point, scenario.trajectory.contact_time, wrench_port,
            projector, desired_port, scenario.controller)
        desired_port = handles.adapter.get_desired_task_state_output_port()

    handles.controller, torque_port, task_force_port = _add_controller(
        builder, scenario, handles, desired_port, wrench_port)
    if scenario.singularity_guard.enabled and not isinstance(scenario.controller, JointInverseDynamics):
        # task-space controllers only: the joint-space one needs no inverse of J
        handles.singularity_guard = add_singularity_guard(builder, scenario.singularity_guard, projector,
                                                          desired_port, torque_port)
        torque_port = handles.singularity_guard.GetOutputPort("generalized_force")
    if scenario.control_period is not None:
        handles.control_hold = add_zero_order_hold(builder, torque_port, scenario.control_period)
        torque_port = handles.control_hold.get_output_port()
    handles.saturation = add_torque_saturation(builder, plant, sim.arm, torque_port)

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
    if handles.singularity_guard is not None:
        loggers["singular_blend"] = handles.singularity_guard.GetOutputPort("singular_blend")
    if task_force_port is not None:
        loggers["task_force"] = task_force_port
    if handles.estimator is not None:
        loggers["stiffness_estimate"] = handles.estimator.get_stiffness_estimate_output_port()
        loggers["stability_bound"] = handles.estimator.get_stability_bound_output_port()
        loggers["estimator_status"] = handles.estimator.get_estimator_status_output_port()
        loggers["measurement_status"] = handles.estimator.get_measurement_status_output_port()
        loggers["force_loop_state"] = handles.adapter.get_force_loop_state_output_port()
    handles.loggers = add_signal_loggers(builder, loggers, scenario.output.log_period)

    if meshcat is not None:
        handles.meshcat = meshcat
        handles.visualizer = add_meshcat_visualization(
            builder, sim, meshcat, scenario.output.replay_frames_per_second,
            view=scenario_task_view(scenario, nominal_plant, plan, q0),
            desired_force=scenario.force_loop.desired_force, contact_wrench_port=wrench_port,
            task_pose_port=projector.GetOutputPort("task_pose"))
    diagram = builder.Build()
    diagram.set_name(scenario.name)
    return diagram, handles


def _add_controller(builder, scenario: Scenario, handles: DiagramHandles, desired_port, wrench_port):
    """Adds the scenario's controller. Returns (controller, joint-torque port, task-force port or None)."""
    config = scenario.controller
    projector = handles.projector
    if isinstance(config, ReferenceImpedance):
        controller = add_reference_impedance_controller(
            builder, config, projector, handles.q0, desired_port, wrench_port, surface_normal=handles.surface_normal,
            desired_force=scenario.force_loop.desired_force, contact_time=scenario.trajectory.contact_time)
        return controller, projector.GetOutputPort("generalized_force"), controller.GetOutputPort("task_force")
    if isinstance(config, (AdaptiveFuzzy, Oracle)):
        from drake_afc.fuzzy_adaptive_controller import add_fuzzy_adaptive_controller

        controller = add_fuzzy_adaptive_controller(
            builder, config, projector, handles.plan, handles.q0, desired_port, wrench_port,
            contact_time=scenario.trajectory.contact_time, duration=scenario.simulation_duration,
            sample_period=scenario.control_period)
        return controller, projector.GetOutputPort("generalized_force"), controller.GetOutputPort("task_force")
    if isinstance(config, JointInverseDynamics):
        from drake_afc.joint_inverse_dynamics import add_joint_inverse_dynamics

        controller = add_joint_inverse_dynamics(builder, config, projector, handles.plan, handles.q0, handles.sim,
                                                duration=scenario.simulation_duration)
        return controller, controller.get_output_port_control(), None
    raise TypeError(f"unknown controller config {type(config).__name__}")
