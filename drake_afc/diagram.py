"""The composition API: one function per block that adds it to a ``DiagramBuilder`` and wires it, and
:func:`build_diagram`, which composes a scenario's closed loop with exactly these functions.

A user's own diagram uses the same calls (README "Compose your own diagram", ``examples/compose_tilted_surface.py``):

    station = add_station(builder, plant_config, robot, surface, top_face)        # drake_afc.station
    projector = add_projector(builder, build_nominal_plant(), station.GetOutputPort("state"))
    wrench = station.GetOutputPort("contact_wrench")
    source = add_nominal_trajectory(builder, plan)
    estimator, adapter = add_force_loop(builder, force_loop, normal, surface_point, contact_time, ...)
    controller = add_fuzzy_adaptive_controller(builder, config, projector, plan, q0, ...)  # or the others
    builder.Connect(projector.GetOutputPort("generalized_force"), station.GetInputPort("actuation"))

The station (plant, force sensor, faults, torque saturation) is one sub-diagram: controllers connect to its
ports and never hold the plant. Ports are connected by name; each function returns the systems it added. Units are SI, vectors in the world
frame W unless a docstring says otherwise.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.primitives import (
    Integrator,
    Saturation,
    TrajectorySource,
    ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial

from drake_afc.math import compiled_law
from drake_afc.math.adaptive_law import AdaptiveStateLayout
from drake_afc.math.control_law import governs_throughout
from drake_afc.math.force_loop import ForceLoopConfig
from drake_afc.math.joint_motion import plan_joint_motion
from drake_afc.math.premises import make_premise
from drake_afc.math.trajectory import NominalPlan, correction_timing
from drake_afc.math.weight_init import initial_adaptive_state, nominal_prior_models
from drake_afc.plant_builder import (
    TIP_RADIUS,
    TOOL_FRAME,
    SimulationPlant,
    build_nominal_plant,
)
from drake_afc.dynamics_bounds import free_acceleration_bound
from drake_afc.correction import (
    correction_null_motion,
    plan_initial_error_correction,
    resolve_correction_null_motion,
)
from drake_afc.scenario import JointInverseDynamics, Scenario
from drake_afc.scenario_plan import nominal_plan_for, scenario_task_view, surface_top_face, warn_of_a_plan_out_of_reach
from drake_afc.signal_logs import add_signal_loggers
from drake_afc.station import Station, add_station
from drake_afc.systems.force_display import ForceDisplaySystem
from drake_afc.systems.force_sensor import ForceSensor
from drake_afc.systems.fuzzy_adaptive_controller import FuzzyAdaptiveController, FuzzyAdaptiveLaw
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, Oracle, TaskNullLawConfig
from drake_afc.systems.nominal_trajectory_source import NominalTrajectorySource
from drake_afc.systems.null_space_rates import null_space_rates_for
from drake_afc.systems.oracle_controller import OracleController, OracleLaw
from drake_afc.systems.projector import TaskNullSpaceProjector
from drake_afc.systems.projector_config import ProjectorConfig
from drake_afc.systems.reference_controller import ReferenceImpedanceController, ReferenceImpedanceLaw
from drake_afc.systems.reference_controller_config import ReferenceImpedance
from drake_afc.systems.sampled_loop import SampledLoop
from drake_afc.systems.singularity_guard import (
    JointSpeedLimits,
    SingularityGuard,
    SingularityGuardConfig,
    speed_barrier_for,
    tick_speed_barrier,
)
from drake_afc.systems.stiffness_estimator import StiffnessEstimation, StiffnessEstimator
from drake_afc.systems.trajectory_adapter import TrajectoryAdaptation, TrajectoryAdapter
from drake_afc.systems.wrench_filter import WrenchFilter
from drake_afc.task_view import (
    ForceDisplay,
    TaskView,
    show_task,
)
from drake_afc.validation import validated

__all__ = [
    "DiagramHandles",
    "add_force_loop",
    "add_fuzzy_adaptive_controller",
    "add_joint_inverse_dynamics",
    "add_meshcat_visualization",
    "add_nominal_trajectory",
    "add_projector",
    "add_reference_impedance_controller",
    "add_signal_loggers",
    "add_singularity_guard",
    "add_zero_order_hold",
    "build_diagram",
    "latch_initial_sample",
]


_log = logging.getLogger(__name__)


@dataclass
class DiagramHandles:
    """What a caller needs to run, inspect and log the diagram. No controller holds ``sim``: it is inside the
    ``station`` sub-diagram (as are ``sensor`` and ``saturation``), which the controllers see through its ports."""

    station: Station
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


def add_projector(builder: DiagramBuilder, nominal_plant, state_port, frame_name: str = TOOL_FRAME,
                  config: ProjectorConfig | None = None, *, name: str = "projector") -> TaskNullSpaceProjector:
    """Adds the task/null-space projector for the frame ``frame_name`` of ``nominal_plant`` (the controllers'
    model, e.g. :func:`drake_afc.plant_builder.build_nominal_plant`) as ``config`` says (a ProjectorConfig: the
    null-space scaling and the damped inverse; the default: ProjectorConfig()) and connects ``state_port`` (the
    arm's 14-vector [q; qdot], rad and rad/s) to its ``estimated_state``. Raises ValueError if the plant has no
    such frame. Its ``task_force`` input is left for a controller; ``generalized_force`` (N m) is the joint torque.
    """
    projector = builder.AddNamedSystem(name, make_projector(nominal_plant, frame_name, config))
    builder.Connect(state_port, projector.GetInputPort("estimated_state"))
    return projector


def make_projector(nominal_plant, frame_name: str = TOOL_FRAME,
                   config: ProjectorConfig | None = None) -> TaskNullSpaceProjector:
    """The projector of :func:`add_projector`, not added to any diagram (a sampled loop's decomposition,
    pre-passes)."""
    config = ProjectorConfig() if config is None else config
    return TaskNullSpaceProjector(nominal_plant, frame_name, config.null_scaling, config.singular_threshold,
                                  config.max_damping)


def add_nominal_trajectory(builder: DiagramBuilder, plan: NominalPlan,
                           name: str = "nominal_trajectory") -> NominalTrajectorySource:
    """Adds the source playing ``plan`` (desired pose, twist and acceleration of E; see
    :func:`plan_from_initial_pose`). Its output is ``desired_task_state``."""
    return builder.AddNamedSystem(name, NominalTrajectorySource(plan))


def _held_joint(controller) -> dict:
    """The trajectory adaptation's ``held_joint`` and ``min_abs_z`` for ``controller`` (its config): the joint its
    null task holds still (TaskNullLawConfig.held_joint) with its |Z_j| threshold; none for any other (empty)."""
    if isinstance(controller, TaskNullLawConfig) and controller.held_joint is not None:
        return {"held_joint": controller.held_joint, "min_abs_z": controller.null_task.joint2_min_abs_z}
    return {}


def add_force_loop(builder: DiagramBuilder, config: ForceLoopConfig, surface_normal, surface_point,
                   contact_time: float, wrench_port, projector: TaskNullSpaceProjector, nominal_task_state_port,
                   controller=None) -> tuple[StiffnessEstimator, TrajectoryAdapter]:
    """Adds the stiffness estimator and the trajectory adapter (the outer force loop, docs/method.md (Stiffness estimation and trajectory adaptation)).

    ``surface_normal`` (unit, into the surface) and ``surface_point`` (m, world; on the plane the tool point
    touches) describe the contact plane; ``wrench_port`` is the measured wrench, ``projector`` gives the tool
    pose and the kinematics, and ``nominal_task_state_port`` is the trajectory to shift. The adapter bounds its
    approach speed by the robot's joint velocity limits (``config.approach_speed_fraction``), keeping still the
    joint that the null task of ``controller`` (its config: AdaptiveFuzzy or Oracle with N2) holds. The
    controller's desired input is then ``adapter.GetOutputPort("desired_task_state")``. Continuous (a sampled
    controller's force loop is part of :func:`add_sampled_loop`). Returns (estimator, adapter).
    """
    # (the estimator and the adapter validate config, naming its fields force_loop.*)
    estimator = builder.AddNamedSystem("stiffness_estimator", StiffnessEstimator(config, surface_normal,
                                                                                 surface_point))
    adapter = builder.AddNamedSystem("trajectory_adapter", TrajectoryAdapter(
        config, surface_normal, surface_point, contact_time,
        velocity_limits=projector.nominal_plant.GetVelocityUpperLimits(),
        **_held_joint(controller)))
    if adapter.adaptation.needs_kinematics:
        builder.Connect(projector.GetOutputPort("kinematics"), adapter.GetInputPort("kinematics"))
    builder.Connect(wrench_port, estimator.GetInputPort("contact_wrench"))
    builder.Connect(projector.GetOutputPort("task_pose"), estimator.GetInputPort("task_pose"))
    builder.Connect(nominal_task_state_port, adapter.GetInputPort("nominal_task_state"))
    builder.Connect(estimator.GetOutputPort("stiffness_estimate"), adapter.GetInputPort("stiffness_estimate"))
    builder.Connect(wrench_port, adapter.GetInputPort("contact_wrench"))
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


def theorem1_law(config, projector, plan, q0, *, contact_time: float, duration: float,
                 control_period: float | None = None, name: str = "controller", control_delay: float = 0.0):
    """The Theorem-1 law of an ``AdaptiveFuzzy`` config (a FuzzyAdaptiveLaw) or an ``Oracle`` config (an
    OracleLaw) for ``projector``'s nominal model, after the pre-pass that places the rule centres and the nominal
    prior: ``plan`` (a NominalPlan) and ``q0`` (rad); the trajectory-tube premise covers the plan until
    ``contact_time`` (s) or its end (a slide), ``duration`` (s) is the time premise's default horizon.
    ``control_period`` (s): the sampled law of that tick (what :class:`drake_afc.systems.sampled_loop.SampledLoop`
    runs); None: continuous. ``control_delay`` (s): the loop delay the sampled law is designed for (ControlLaw's
    tick_design; docs/method.md, "A loop delay"). ``name`` labels the log lines."""
    if not isinstance(config, (AdaptiveFuzzy, Oracle)):
        raise TypeError(f"not an AdaptiveFuzzy/Oracle config: {type(config).__name__}")
    null_rates = null_space_rates_for(config, projector)
    correction = correction_timing(plan)
    if config.correction.null_motion == "auto":
        # the self-motion the plan's correction was timed for (build_diagram resolves "auto" when it plans it)
        config = dataclasses.replace(config, correction=dataclasses.replace(
            config.correction, null_motion=plan.correction.null_motion if correction is not None else "none"))
    start = projector.compute(np.asarray(q0, dtype=float), np.zeros(7))
    throughout = governs_throughout(config, start.manipulability)
    if throughout:
        _log.info("%s: singular start (manipulability %.3g): reference speed governor on throughout", name,
                  start.manipulability)
    if isinstance(config, Oracle):
        return OracleLaw(config, projector, null_rates, q0,
                         govern_throughout=throughout, correction=correction, control_period=control_period,
                         control_delay=control_delay)
    # the tube's rules cover the plan until it comes to rest (a slide after the contact too)
    premise = make_premise(config, projector, plan, q0, max(contact_time, plan.end_time), duration)
    initial_state = None
    if config.initial_weights.kind == "nominal_prior":
        models = nominal_prior_models(premise, projector, plan, q0, config)
        initial_state = initial_adaptive_state(config, AdaptiveStateLayout(config.premise.num_rules), models)
    law = FuzzyAdaptiveLaw(config, premise, null_rates, q0, initial_state, control_period=control_period,
                           govern_throughout=throughout, correction=correction, control_delay=control_delay)
    _log.debug("adaptive fuzzy law: %s premise, R = %d, %d states, adapt = %s", premise.kind,
               config.premise.num_rules, law.layout.size, config.adaptation.enabled)
    return law


def add_fuzzy_adaptive_controller(builder, config, projector, plan, q0, desired_port, wrench_port, *,
                                  contact_time: float, duration: float, name: str = "controller",
                                  wrench_sample_period: float = 1e-3):
    """Adds the paper's controller (an ``AdaptiveFuzzy`` config) or its exact-model variant (an ``Oracle``
    config), continuous, to ``builder`` as ``name`` and wires it in a loop with ``projector``:

    projector.kinematics -> controller.kinematics, ``desired_port`` (a DesiredTaskState vector, e.g. the
    nominal trajectory or the force loop's adapter) -> desired_task_state, ``wrench_port`` (the measured
    contact wrench) -> contact_wrench, controller.task_force -> projector.task_force. With
    ``config.contact_wrench.filter_time_constant`` > 0 the wrench passes a WrenchFilter (``name``_wrench_filter)
    at ``wrench_sample_period`` (s, the sensor's) first. The law and its pre-pass: :func:`theorem1_law`
    (``plan``, ``q0``, ``contact_time``, ``duration``). Behind a singularity guard, connect its ``singular_blend``
    to the controller's (the weights then adapt only on the share of the torque the law commands). The joint torques
    are the projector's
    ``generalized_force`` output: connect it to the plant (or through :func:`add_torque_saturation`). A sampled
    controller is :func:`add_sampled_loop`. Returns the controller.
    """
    core = theorem1_law(config, projector, plan, q0, contact_time=contact_time, duration=duration,
                        name=name)
    controller = (FuzzyAdaptiveController(core) if isinstance(core, FuzzyAdaptiveLaw) else OracleController(core))
    builder.AddNamedSystem(name, controller)
    builder.Connect(projector.GetOutputPort("kinematics"), controller.GetInputPort("kinematics"))
    builder.Connect(desired_port, controller.GetInputPort("desired_task_state"))
    if core.config.contact_wrench.filter_time_constant > 0.0:
        wrench_filter = builder.AddNamedSystem(f"{name}_wrench_filter", WrenchFilter(
            wrench_sample_period, core.config.contact_wrench.filter_time_constant))
        builder.Connect(wrench_port, wrench_filter.GetInputPort("contact_wrench"))
        wrench_port = wrench_filter.GetOutputPort("filtered_wrench")
    builder.Connect(wrench_port, controller.GetInputPort("contact_wrench"))
    builder.Connect(controller.GetOutputPort("task_force"), projector.GetInputPort("task_force"))
    if controller.law.yields_hold:
        # N2's hold target: joint2_reference + the integral of hold_offset_rate (adaptive_law.hold_target_rate)
        hold = builder.AddNamedSystem(f"{name}_hold_target", Integrator(1))
        builder.Connect(controller.GetOutputPort("hold_offset_rate"), hold.get_input_port())
        builder.Connect(hold.get_output_port(), controller.GetInputPort("hold_offset"))
    return controller


def add_sampled_loop(builder: DiagramBuilder, law, projector, control_period: float, state_port, wrench_port,
                     nominal_task_state_port, *, force_loop: ForceLoopConfig | None = None, surface_normal=None,
                     surface_point=None, contact_time: float = math.inf, guard: SingularityGuardConfig | None = None,
                     name: str = "controller") -> SampledLoop:
    """Adds a sampled task-space controller as one system (:class:`drake_afc.systems.sampled_loop.SampledLoop`, its
    whole tick one discrete update every ``control_period`` s) and connects its inputs: ``state_port`` (the arm's
    [q; qdot], e.g. the station's ``state``), ``wrench_port`` (the sensor's ``contact_wrench``) and
    ``nominal_task_state_port`` (the plan, :func:`add_nominal_trajectory`). Connect its ``actuation`` output to
    the station's ``actuation``.

    ``law``: :func:`theorem1_law` with the same ``control_period``, or a ReferenceImpedanceLaw. ``projector``: the
    nominal model's TaskNullSpaceProjector (it need not be in the diagram). ``force_loop`` (enabled) with
    ``surface_normal`` (unit, into the surface), ``surface_point`` (m, world, on the plane the tool point touches)
    and ``contact_time`` (s): the stiffness estimator and the trajectory adaptation, whose approach speed is
    bounded by the joint velocity limits keeping still the joint the law's null task holds; ``guard`` (enabled):
    the singularity guard after the law. Returns the system.
    """
    adaptation = estimation = None
    limits = projector.nominal_plant.GetVelocityUpperLimits()
    if force_loop is not None and force_loop.enabled:
        estimation = StiffnessEstimation(force_loop, surface_normal, surface_point)  # (it validates force_loop)
        adaptation = TrajectoryAdaptation(force_loop, surface_normal, surface_point, contact_time,
                                          velocity_limits=limits, **_held_joint(law.config))
    if guard is not None:  # the barrier's rate at the law's (delayed) damping share of the tick
        share = law.law.tick_design.damping if getattr(law, "law", None) is not None else 1.0
        guard = tick_speed_barrier(speed_barrier_for(guard, law.config), control_period, share)
    filter_time_constant = (law.config.contact_wrench.filter_time_constant
                            if isinstance(law.config, TaskNullLawConfig) else 0.0)
    loop = builder.AddNamedSystem(name, SampledLoop(
        control_period, projector, law, wrench_filter_time_constant=filter_time_constant, adaptation=adaptation,
        estimation=estimation,
        guard=(guard, JointSpeedLimits(limits, free_acceleration_bound(projector.nominal_plant)))
        if guard is not None and guard.enabled else None))
    builder.Connect(state_port, loop.GetInputPort("state"))
    builder.Connect(wrench_port, loop.GetInputPort("contact_wrench"))
    builder.Connect(nominal_task_state_port, loop.GetInputPort("nominal_task_state"))
    return loop


def add_joint_inverse_dynamics(builder, config: JointInverseDynamics, projector, plan: NominalPlan, q0: np.ndarray,
                               state_port, *, duration: float, name: str = "controller"):
    """Adds the resolved joint trajectory (``duration`` s) and Drake's InverseDynamicsController reading
    ``state_port`` (the arm's [q; qdot], e.g. the station's ``state``). Its ``get_output_port_control()`` is the
    joint torque (N m).

    ``projector`` is used only here, at construction, for the IK pre-pass; it need not be in the diagram,
    so plant + trajectory sources + controller form a C++-only closed loop. Returns the controller."""
    # The plan resolved to joints by the closed-loop IK pre-pass, sampled every IK step: K_ik = ik_gain on
    # position and twice that on orientation (e = [p_d - p; -2 e_o]), rising over the first second, posture
    # hold with the same gain in the null space, and the pressing depth past the contact time.
    times = np.arange(0.0, duration + 0.5 * config.ik_step, config.ik_step)
    gain = config.ik_gain * np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
    samples, _ = plan_joint_motion(projector, plan, q0, times, gain, config.ik_step, posture_gain=config.ik_gain,
                                   null_reference="N1", limit_velocity=False, press_depth=config.press_depth,
                                   gain_ramp_time=1.0)
    zero = np.zeros((7, 1))
    spline = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, samples.T, zero, zero)
    state_source = builder.AddNamedSystem("joint_plan", TrajectorySource(spline, output_derivative_order=1))
    acceleration_source = builder.AddNamedSystem("joint_plan_acceleration", TrajectorySource(spline.derivative(2)))
    gains = [np.full(7, value) for value in (config.kp, config.ki, config.kd)]
    controller = builder.AddNamedSystem(name, InverseDynamicsController(
        projector.nominal_plant, *gains, has_reference_acceleration=True))
    builder.Connect(state_port, controller.get_input_port_estimated_state())
    builder.Connect(state_source.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(acceleration_source.get_output_port(), controller.get_input_port_desired_acceleration())
    return controller


def add_singularity_guard(builder: DiagramBuilder, config, projector, desired_port, torque_port,
                          name: str = "singularity_guard", controller=None):
    """Adds a :class:`drake_afc.systems.singularity_guard.SingularityGuard` (``config``: a SingularityGuardConfig) after a
    task-space controller's ``torque_port`` (e.g. ``projector``'s generalized_force): it reads the projector's
    kinematics and ``desired_port`` (the controller's DesiredTaskState). Its speed barrier is resolved for
    ``controller`` (that controller's config; singularity_guard.speed_barrier_for). Connect its ``generalized_force``
    output where ``torque_port`` went. Returns the guard."""
    config = speed_barrier_for(config, controller)
    plant = projector.nominal_plant
    guard = builder.AddNamedSystem(name, SingularityGuard(config, JointSpeedLimits(
        plant.GetVelocityUpperLimits(), free_acceleration_bound(plant))))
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


def add_meshcat_visualization(builder: DiagramBuilder, station: Station, meshcat: Meshcat,
                              frames_per_second: float = 30.0, *, view: TaskView | None = None,
                              desired_force: float = 5.0, contact_wrench_port: OutputPort | None = None,
                              task_pose_port: OutputPort | None = None,
                              tick: float | None = None) -> MeshcatVisualizer:
    """Draws the ``station``'s scene (illustration geometry, its ``query_object``) in ``meshcat`` at
    ``frames_per_second``. Returns the MeshcatVisualizer.

    With a ``view`` (:func:`scenario_task_view`) the camera frames the task and the surface is drawn as a plate;
    with ``contact_wrench_port`` (the force sensor's) and ``task_pose_port`` (the projector's) the measured
    contact force is drawn at the tool point as the replay draws it (task_view.ForceDisplay: an arrow whose
    length is 25 cm at ``desired_force`` N, and its magnitude in N); without them the plant's contact forces
    are drawn by Drake's ContactVisualizer (50 N per metre, from the station's ``contact_results``). ``tick`` (s):
    a sampled loop's period; the force is then drawn at ticks only (ForceDisplaySystem)."""
    period = 1.0 / frames_per_second
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder, station.GetOutputPort("query_object"), meshcat,
        MeshcatVisualizerParams(publish_period=period, role=Role.kIllustration))
    if view is not None:
        show_task(meshcat, view)
    if contact_wrench_port is None or task_pose_port is None or view is None:
        ContactVisualizer.AddToBuilder(
            builder, station.GetOutputPort("contact_results"), station.GetOutputPort("query_object"), meshcat,
            ContactVisualizerParams(publish_period=period, newtons_per_meter=50.0, radius=0.004))
        return visualizer
    display = builder.AddNamedSystem("force_display", ForceDisplaySystem(
        ForceDisplay(meshcat, view, desired_force), period, tick))
    builder.Connect(contact_wrench_port, display.GetInputPort("contact_wrench"))
    builder.Connect(task_pose_port, display.GetInputPort("task_pose"))
    return visualizer


# ---------------------------------------------------------------------------------------------------------
# A scenario's closed loop, composed with the functions above


def build_diagram(scenario: Scenario, meshcat: Meshcat | None = None, *, station_builder=None):
    """Builds the closed loop of ``scenario``. Returns (diagram, handles).

    With ``meshcat`` the scene and the contact forces are drawn there (and can be recorded).
    ``station_builder(builder, scenario, top_face)`` (optional) adds the station instead of the simulated one
    (:func:`drake_afc.station.add_station`): any system with the same ``actuation`` input and ``state``,
    ``contact_wrench`` and ``applied_torque`` outputs, e.g. a hardware station talking to a robot; ``top_face``
    (m, world) is a point of the surface's top face the plan was made for. ``handles.sim`` is then the
    returned system's ``sim`` attribute, if it has one (None: no simulated plant, no surface faults).
    """
    validated(scenario)
    builder = DiagramBuilder()
    q0 = np.deg2rad(scenario.robot.initial_joint_positions_deg)
    n = scenario.surface.unit_normal()

    nominal_plant = build_nominal_plant(scenario.robot.model, tool_length=scenario.robot.tool_length)
    # The plan (and so the surface position) comes from the nominal kinematics, before the plant exists.
    plan = nominal_plan_for(scenario, nominal_plant, q0)
    warn_of_a_plan_out_of_reach(nominal_plant, plan, q0)
    top_face = surface_top_face(scenario, plan)
    surface_point = top_face - TIP_RADIUS * n

    if station_builder is None:
        station = add_station(builder, scenario.plant, scenario.robot, scenario.surface, top_face,
                              scenario.force_sensor, scenario.faults)
    else:
        station = station_builder(builder, scenario, top_face)
    # A sampled task-space controller is one system (add_sampled_loop); its projector is not in the diagram.
    sampled = scenario.control_period is not None and not isinstance(scenario.controller, JointInverseDynamics)
    if sampled and isinstance(scenario.controller, AdaptiveFuzzy):
        # the sampled law's kernels with the projector's: on a cold cache, while the helper compiles law_step
        compiled_law.ensure_compiled(ticks=True)
    if sampled:
        projector = make_projector(nominal_plant, TOOL_FRAME, scenario.projector)
    else:
        projector = add_projector(builder, nominal_plant, station.GetOutputPort("state"), TOOL_FRAME,
                                  scenario.projector)
    wrench_port = station.GetOutputPort("contact_wrench")
    st = scenario.trajectory
    if st.initial_error_correction == "planned":
        motion, reason = correction_null_motion(scenario), ""
        if motion == "auto":
            controller = scenario.controller
            motion, reason = resolve_correction_null_motion(
                projector, plan, q0, controller.correction.hold_slowdown, st.correction_speed_fraction,
                st.correction_ramp_time, controller.correction.deadline)
            _log.info("correction.null_motion auto: %s (%s)", motion, reason)
        plan = plan_initial_error_correction(projector, plan, q0, st.correction_speed_fraction,
                                             st.correction_ramp_time, null_motion=motion, reason=reason)
    trajectory = add_nominal_trajectory(builder, plan)
    nominal_port = trajectory.GetOutputPort("desired_task_state")
    handles = DiagramHandles(station=station, sim=getattr(station, "sim", None), projector=projector,
                             sensor=getattr(station, "sensor", None),
                             trajectory=trajectory,
                             controller=None, plan=plan, q0=q0, surface_normal=n, surface_point=surface_point)
    if sampled:
        torque_port, signals = _add_sampled_controller(builder, scenario, handles, nominal_port)
    else:
        torque_port, signals = _add_continuous_controller(builder, scenario, handles, nominal_port)
    builder.Connect(torque_port, station.GetInputPort("actuation"))
    handles.saturation = getattr(station, "saturation", None)

    loggers = {
        "state": station.GetOutputPort("state"),
        "commanded_torque": torque_port,
        "applied_torque": station.GetOutputPort("applied_torque"),
        "contact_wrench": wrench_port,
        "nominal_task_state": nominal_port,
    }
    record = None
    if sampled:  # the loop's signals in one logged vector (one Python call per log instant, not 13)
        record = (handles.controller.GetOutputPort("record"), handles.controller.record_layout)
    else:
        loggers.update(signals)
    if scenario.control_period is not None:
        # At a tick the simulator publishes the loggers before it applies the tick's updates: they read what the
        # tick's events compute (the same cache). Between ticks they would evaluate the Python systems again.
        ticks = scenario.output.log_period / scenario.control_period
        if abs(ticks - round(ticks)) > 1e-9 * ticks:
            _log.warning("output.log_period = %g s is not a whole number of control periods (%g s): the loggers "
                         "evaluate the Python systems between ticks", scenario.output.log_period,
                         scenario.control_period)
        law = getattr(handles.controller, "law", None)
        config = scenario.controller
        if law is not None and law.control_delay > 0.0:
            # A loop delay: the shares of the tick that keep the delayed row's gain margin (math.delayed_tick)
            design = law.tick_design
            _log.info("control_period = %g s, control_delay = %g s (%.3g ticks): the sampled law is designed for "
                      "the delay: damping rates capped at %.4g / h = %.4g 1/s (damping.rate_limit %g -> %.4g, "
                      "damping.null_space %g -> %.4g), weight-step margin %.4g", scenario.control_period,
                      scenario.control_delay, design.delay_ticks, design.damping,
                      design.damping / scenario.control_period, config.damping.rate_limit, law.damping_rate_limit,
                      config.damping.null_space, law.damping[6], law.adaptation_tick_margin)
        elif law is not None and (law.damping_rate_limit, law.damping[6]) != (config.damping.rate_limit,
                                                                              config.damping.null_space):
            # One tick of a damping mode at rate d multiplies it by 1 - h d: the sampled law caps d at 1 / h
            # (adaptive_law.tick_damping), which slows the tracking at long ticks.
            _log.info("control_period = %g s: the sampled law caps the damping rates at 1 / h = %g 1/s "
                      "(damping.rate_limit %g -> %g, damping.null_space %g -> %g)", scenario.control_period,
                      1.0 / scenario.control_period, config.damping.rate_limit, law.damping_rate_limit,
                      config.damping.null_space, law.damping[6])
    handles.loggers = add_signal_loggers(builder, loggers, scenario.output.log_period, record)

    if meshcat is not None:
        handles.meshcat = meshcat
        handles.visualizer = add_meshcat_visualization(
            builder, station, meshcat, scenario.output.replay_frames_per_second,
            view=scenario_task_view(scenario, nominal_plant, plan, q0),
            desired_force=scenario.force_loop.desired_force, contact_wrench_port=wrench_port,
            task_pose_port=signals["task_pose"], tick=scenario.control_period)
    diagram = builder.Build()
    diagram.set_name(scenario.name)
    return diagram, handles


# The signals a run logs besides the station's and the plan: name -> the port that gives them.
_LOOP_SIGNALS = ("desired_task_state", "task_pose", "task_velocity", "null_velocity", "manipulability",
                 "singular_blend", "task_force", "hold_offset", "stiffness_estimate", "stability_bound",
                 "estimator_status", "measurement_status", "force_loop_state")


def _add_sampled_controller(builder, scenario: Scenario, handles: DiagramHandles, nominal_port):
    """The sampled task-space controller (add_sampled_loop) of ``scenario``. Returns (torque port, signals)."""
    config, h = scenario.controller, scenario.control_period
    guard = scenario.singularity_guard
    if isinstance(config, ReferenceImpedance):
        law = ReferenceImpedanceLaw(config, handles.q0, handles.surface_normal, scenario.force_loop.desired_force,
                                    scenario.trajectory.contact_time)
    else:
        law = theorem1_law(config, handles.projector, handles.plan, handles.q0,
                           contact_time=scenario.trajectory.contact_time, duration=scenario.simulation_duration,
                           control_period=h, control_delay=scenario.control_delay)
    loop = add_sampled_loop(builder, law, handles.projector, h, handles.station.GetOutputPort("state"),
                            handles.station.GetOutputPort("contact_wrench"), nominal_port,
                            force_loop=scenario.force_loop, surface_normal=handles.surface_normal,
                            surface_point=handles.surface_point, contact_time=scenario.trajectory.contact_time,
                            guard=guard)
    handles.controller = loop
    signals = {name: loop.GetOutputPort(name) for name in _LOOP_SIGNALS if loop.HasOutputPort(name)}
    return loop.GetOutputPort("actuation"), signals


def _add_continuous_controller(builder, scenario: Scenario, handles: DiagramHandles, nominal_port):
    """The separate systems of ``scenario``'s loop (projector, force loop, controller, guard; a zero-order hold on
    the torque of a sampled JointInverseDynamics). Returns (torque port, signals)."""
    projector, wrench_port, desired_port = handles.projector, handles.station.GetOutputPort("contact_wrench"), nominal_port
    signals = {}
    if scenario.force_loop.enabled:
        handles.estimator, handles.adapter = add_force_loop(
            builder, scenario.force_loop, handles.surface_normal, handles.surface_point,
            scenario.trajectory.contact_time, wrench_port, projector, nominal_port, scenario.controller)
        desired_port = handles.adapter.GetOutputPort("desired_task_state")
    handles.controller, torque_port, task_force_port = _add_controller(
        builder, scenario, handles, desired_port, wrench_port)
    signals["desired_task_state"] = desired_port
    for name in ("task_pose", "task_velocity", "null_velocity", "manipulability"):
        signals[name] = projector.GetOutputPort(name)
    if scenario.singularity_guard.enabled and not isinstance(scenario.controller, JointInverseDynamics):
        # task-space controllers only: the joint-space one needs no inverse of J
        handles.singularity_guard = add_singularity_guard(builder, scenario.singularity_guard, projector,
                                                          desired_port, torque_port, controller=scenario.controller)
        torque_port = handles.singularity_guard.GetOutputPort("generalized_force")
        signals["singular_blend"] = handles.singularity_guard.GetOutputPort("singular_blend")
        if isinstance(handles.controller, FuzzyAdaptiveController):  # its weights adapt on the law's share only
            builder.Connect(signals["singular_blend"], handles.controller.GetInputPort("singular_blend"))
    if task_force_port is not None:
        signals["task_force"] = task_force_port
    if getattr(handles.controller, "law", None) is not None and handles.controller.law.yields_hold:
        signals["hold_offset"] = builder.GetSubsystemByName("controller_hold_target").get_output_port()
    if handles.estimator is not None:
        for name in ("stiffness_estimate", "stability_bound", "estimator_status", "measurement_status"):
            signals[name] = handles.estimator.GetOutputPort(name)
        signals["force_loop_state"] = handles.adapter.GetOutputPort("force_loop_state")
    if scenario.control_period is not None:
        handles.control_hold = add_zero_order_hold(builder, torque_port, scenario.control_period)
        torque_port = handles.control_hold.get_output_port()
    return torque_port, signals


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
        controller = add_fuzzy_adaptive_controller(
            builder, config, projector, handles.plan, handles.q0, desired_port, wrench_port,
            contact_time=scenario.trajectory.contact_time, duration=scenario.simulation_duration,
            wrench_sample_period=scenario.force_sensor.sample_period)
        return controller, projector.GetOutputPort("generalized_force"), controller.GetOutputPort("task_force")
    if isinstance(config, JointInverseDynamics):
        controller = add_joint_inverse_dynamics(builder, config, projector, handles.plan, handles.q0,
                                                handles.station.GetOutputPort("state"),
                                                duration=scenario.simulation_duration)
        return controller, controller.get_output_port_control(), None
    raise TypeError(f"unknown controller config {type(config).__name__}")
