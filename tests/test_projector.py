"""TaskNullSpaceProjector (LeafSystem): outputs against Drake and decompose(), one cache evaluation per
state, the torque map, input checks, the singular configuration, and two closed loops: a pure null-space
force leaves the tool point still, and Z keeps its sign along simulated trajectories (docs/method.md (Claims)).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import (
    ApplySimulatorConfig,
    ResetIntegratorFromFlags,
    Simulator,
)
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import Adder

from drake_afc.diagram import build_diagram
from drake_afc.math.decomposition import (
    Decomposition,
    ModelTerms,
    decompose,
    permute_drake_jacobian,
)
from drake_afc.math.task_space_dynamics import joint_damping
from drake_afc.math.task_state import pack_task_pose
from drake_afc.plant_builder import TOOL_FRAME, add_arm_with_tool, build_nominal_plant
from drake_afc.scenario import load_scenario
from drake_afc.systems.projector import TaskNullSpaceProjector

Q0 = np.deg2rad([10, 20, 30, 10, 50, 60, 70])
QDOT = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.6, -0.7])
FORCE = np.array([3.0, -2.0, 5.0, 0.2, -0.1, 0.3, 1.5])  # [F_x; F_n]
OUTPUTS = ["task_pose", "task_velocity", "null_velocity", "kinematics", "manipulability", "singularity_damping",
           "generalized_force"]


@pytest.fixture(scope="module")
def projector():
    return TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)


def _context(projector, q, qdot, force=FORCE):
    context = projector.CreateDefaultContext()
    projector.GetInputPort("estimated_state").FixValue(context, np.concatenate([q, qdot]))
    projector.GetInputPort("task_force").FixValue(context, force)
    return context


def _eval(projector, context, name):
    return projector.GetOutputPort(name).Eval(context)


def _reference(q, qdot):
    """The same quantities computed independently with another plant and context."""
    plant = build_nominal_plant()
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, np.concatenate([q, qdot]))
    frame, world = plant.GetFrameByName(TOOL_FRAME), plant.world_frame()
    X_WE = frame.CalcPoseInWorld(ctx)
    J = permute_drake_jacobian(plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frame, np.zeros(3),
                                                                 world, world))
    V_WE = frame.CalcSpatialVelocityInWorld(ctx)
    A = plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, frame, np.zeros(3), world, world)
    terms = ModelTerms(Jdot_qdot=np.concatenate([A.translational(), A.rotational()]), bias=plant.CalcBiasTerm(ctx),
                       gravity=-plant.CalcGravityGeneralizedForces(ctx))
    d = decompose(q, qdot, X_WE.translation(), X_WE.rotation().matrix(), J, plant.CalcMassMatrix(ctx), terms)
    return d, X_WE, np.concatenate([V_WE.translational(), V_WE.rotational()])


def test_ports(projector):
    assert [projector.get_input_port(i).get_name() for i in range(projector.num_input_ports())] == \
        ["estimated_state", "task_force"]
    assert [projector.get_output_port(i).get_name() for i in range(projector.num_output_ports())] == OUTPUTS
    state, force = projector.GetInputPort("estimated_state"), projector.GetInputPort("task_force")
    for name in OUTPUTS:
        out = projector.GetOutputPort(name).get_index()
        assert projector.HasDirectFeedthrough(state.get_index(), out)
        # only the torque map reads task_force: no algebraic loop through a controller
        assert projector.HasDirectFeedthrough(force.get_index(), out) == (name == "generalized_force")


def test_outputs_match_drake_and_decompose(projector):
    context = _context(projector, Q0, QDOT)
    ref, X_WE, twist = _reference(Q0, QDOT)
    pose = _eval(projector, context, "task_pose")
    np.testing.assert_allclose(pose, pack_task_pose(X_WE.translation(), X_WE.rotation().matrix()), atol=1e-14)
    quat = X_WE.rotation().ToQuaternion().wxyz()
    np.testing.assert_allclose(pose[3:] * np.sign(pose[3:] @ quat), quat, atol=1e-12)
    np.testing.assert_allclose(_eval(projector, context, "task_velocity"), twist, atol=1e-12)
    np.testing.assert_allclose(_eval(projector, context, "null_velocity"), [ref.Z_bar @ QDOT], atol=1e-12)
    det = np.linalg.det(ref.J @ ref.J.T)
    np.testing.assert_allclose(_eval(projector, context, "manipulability"), [np.sqrt(det)], rtol=1e-9)
    np.testing.assert_array_equal(_eval(projector, context, "singularity_damping"), [0.0])
    d = _eval(projector, context, "kinematics")
    assert isinstance(d, Decomposition)
    for name in ("position", "rotation", "J", "Jdot_qdot", "M", "M_inv", "bias", "gravity", "Lambda_x", "J_bar",
                 "z", "Z", "Z_bar", "task_velocity"):
        np.testing.assert_allclose(getattr(d, name), getattr(ref, name), rtol=1e-12, atol=1e-12, err_msg=name)
    for name in ("Lambda_v", "null_velocity", "manipulability", "damping"):
        assert getattr(d, name) == pytest.approx(getattr(ref, name), rel=1e-12, abs=1e-15), name
    # gravity is g(q): it holds the arm, so it has the sign of the torque that supports the links
    assert np.linalg.norm(d.gravity) > 1.0 and d.gravity @ ref.gravity > 0


def test_model_terms_are_computed_when_read_and_belong_to_their_state(projector):
    """Jdot qdot, C qdot and g of a Decomposition are the ones of its own state, read before or after the projector
    has moved on to other states (its context, or the terms' own), and computed once."""
    ref, _, _ = _reference(Q0, QDOT)
    x0, x1 = np.concatenate([Q0, QDOT]), np.concatenate([Q0 + 0.1, -QDOT])
    read_at_once = projector.compute_at(x0)
    read_at_once.gravity  # noqa: B018 -- read on the projector's context, still at x0
    read_later = projector.compute_at(x0)
    projector.compute_at(x1)
    projector.bias_terms(Q0 - 0.2, np.ones((1, 7)))  # read on the terms' own context
    for d in (read_at_once, read_later):
        for name in ("Jdot_qdot", "bias", "gravity"):
            np.testing.assert_allclose(getattr(d, name), getattr(ref, name), rtol=1e-12, atol=1e-12, err_msg=name)
        assert d.bias is d.bias  # computed once
    assert not np.allclose(projector.compute_at(x1).bias, ref.bias)


def test_generalized_force_is_the_torque_map(projector):
    context = _context(projector, Q0, QDOT)
    d = _eval(projector, context, "kinematics")
    tau = _eval(projector, context, "generalized_force")
    np.testing.assert_allclose(tau, d.J.T @ FORCE[:6] + d.Z_bar * FORCE[6], atol=1e-12)
    # power duality tau^T qdot = F_x^T xdot + F_n v
    assert tau @ QDOT == pytest.approx(FORCE[:6] @ d.task_velocity + FORCE[6] * d.null_velocity, rel=1e-10)
    # a new task force gives a new torque (the cached decomposition is reused)
    projector.GetInputPort("task_force").FixValue(context, np.r_[np.zeros(6), 1.0])
    np.testing.assert_allclose(_eval(projector, context, "generalized_force"), d.Z_bar, atol=1e-12)


def test_one_decomposition_per_state(projector, monkeypatch):
    calls = []

    compute_at = projector.compute_at

    def counting_compute(x):  # the whole decomposition, whichever backend computes its matrices
        calls.append(np.array(x, dtype=float))
        return compute_at(x)

    monkeypatch.setattr(projector, "compute_at", counting_compute)
    context = _context(projector, Q0, QDOT)
    for name in OUTPUTS:
        _eval(projector, context, name)
    for name in OUTPUTS:  # evaluating again is free
        _eval(projector, context, name)
    assert len(calls) == 1
    # a new task force: only the torque map is recomputed, not the decomposition
    projector.GetInputPort("task_force").FixValue(context, 2.0 * FORCE)
    _eval(projector, context, "generalized_force")
    assert len(calls) == 1
    # a new state: exactly one more
    q = Q0 + 0.01
    projector.GetInputPort("estimated_state").FixValue(context, np.concatenate([q, QDOT]))
    for name in OUTPUTS:
        _eval(projector, context, name)
    assert len(calls) == 2
    np.testing.assert_array_equal(calls[-1], np.concatenate([q, QDOT]))
    np.testing.assert_allclose(_eval(projector, context, "kinematics").q, q)


def test_non_finite_inputs_raise(projector):
    bad_state = np.concatenate([Q0, QDOT])
    bad_state[9] = np.nan
    context = _context(projector, Q0, QDOT)
    projector.GetInputPort("estimated_state").FixValue(context, bad_state)
    with pytest.raises(ValueError, match="non-finite estimated_state"):
        _eval(projector, context, "task_velocity")
    context = _context(projector, Q0, QDOT, np.r_[FORCE[:6], np.inf])
    with pytest.raises(ValueError, match="non-finite task_force"):
        _eval(projector, context, "generalized_force")
    assert np.all(np.isfinite(_eval(projector, context, "task_velocity")))  # the state is fine
    with pytest.raises(ValueError, match="non-finite"):
        projector.compute(np.full(7, np.nan), np.zeros(7))


def test_stretched_arm_gives_finite_outputs_and_reports_damping(projector):
    context = _context(projector, np.zeros(7), np.full(7, 0.2))
    for name in OUTPUTS:
        value = _eval(projector, context, name)
        if name != "kinematics":
            assert np.all(np.isfinite(value)), name
    d = _eval(projector, context, "kinematics")
    assert d.is_damped
    assert _eval(projector, context, "singularity_damping")[0] > 0
    assert _eval(projector, context, "manipulability")[0] < 1e-12
    assert np.all(np.isfinite(d.Lambda_x)) and np.all(np.isfinite(d.Z_bar))


def test_threshold_is_configurable():
    q = Q0.copy()
    q[3] = np.deg2rad(0.5)  # manipulability ~5e-4
    strict = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, singular_threshold=1e-3, max_damping=1e-4)
    off = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, singular_threshold=0.0)
    assert strict.compute(q, np.zeros(7)).damping > 0
    assert off.compute(q, np.zeros(7)).damping == 0.0
    unit = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, null_scaling="unit")
    assert unit.null_scaling == "unit"
    assert np.linalg.norm(unit.compute(Q0, QDOT).Z) == pytest.approx(1.0)


def test_public_helpers_match_compute(projector):
    d = projector.compute(Q0, QDOT)
    J, M = projector.jacobian_and_mass(Q0)
    np.testing.assert_array_equal(J, d.J)
    np.testing.assert_array_equal(M, d.M)
    c = projector.bias_terms(Q0, np.vstack([QDOT, 2 * QDOT]))
    np.testing.assert_allclose(c[0], d.bias, atol=1e-14)
    np.testing.assert_allclose(c[1], 4 * d.bias, rtol=1e-12, atol=1e-13)  # quadratic in qdot


# ------------------------------------------------------------------------------------------------- closed loops

class _NullSpaceDrive(LeafSystem):
    """From the projector's kinematics: ``task_force`` = [F_x; F_n(t)] and ``compensation`` = g + C qdot + D qdot
    (gravity, Coriolis and the plant's joint damping, if its model has any). With ``task_bias`` F_x = -Lambda_x Jdot qdot, which cancels
    the task-space velocity terms (mu_x xdot + mu_xv v - Jbar^T C qdot of (paper 13)), else F_x = 0."""

    def __init__(self, damping: np.ndarray, null_force, task_bias: bool):
        super().__init__()
        self._damping = damping
        self._null_force = null_force
        self._task_bias = task_bias
        self._kinematics = self.DeclareAbstractInputPort("kinematics", AbstractValue.Make(None))
        self.DeclareVectorOutputPort("task_force", 7, self._calc_task_force)
        self.DeclareVectorOutputPort("compensation", 7, self._calc_compensation)

    def _calc_task_force(self, context, output):
        d = self._kinematics.Eval(context)
        F_x = -d.Lambda_x @ d.Jdot_qdot if self._task_bias else np.zeros(6)
        output.SetFromVector(np.r_[F_x, self._null_force(context.get_time())])

    def _calc_compensation(self, context, output):
        d = self._kinematics.Eval(context)
        output.SetFromVector(d.gravity + d.bias + self._damping * d.qdot)


def _null_force(t: float) -> float:
    return 1.0 * np.cos(3.0 * t)  # arbitrary, time-varying (mass-normalised units)


def _run_null_space_loop(task_bias: bool, duration: float = 0.5) -> dict:
    """Simulates the iiwa (continuous plant, no surface) from q(0) at rest under
    tau = g + C qdot + D qdot + J^T F_x + Zbar^T F_n(t), with error-controlled RK3 (accuracy 1e-8).
    Returns per-step records of t, |pdot|, |w|, v, z, qdot."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(time_step=0.0))
    add_arm_with_tool(plant)
    plant.Finalize()
    projector = builder.AddSystem(TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME))
    drive = builder.AddSystem(_NullSpaceDrive(joint_damping(plant), _null_force, task_bias))
    adder = builder.AddSystem(Adder(2, 7))
    builder.Connect(plant.get_state_output_port(), projector.GetInputPort("estimated_state"))
    builder.Connect(projector.GetOutputPort("kinematics"), drive.GetInputPort("kinematics"))
    builder.Connect(drive.GetOutputPort("task_force"), projector.GetInputPort("task_force"))
    builder.Connect(drive.GetOutputPort("compensation"), adder.get_input_port(0))
    builder.Connect(projector.GetOutputPort("generalized_force"), adder.get_input_port(1))
    builder.Connect(adder.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()

    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(root), Q0)
    ResetIntegratorFromFlags(simulator, "runge_kutta3", 1e-3)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    projector_context = projector.GetMyContextFromRoot(root)
    records = {"t": [], "task_speed": [], "task_angular_speed": [], "null_velocity": [], "z": [], "qdot": []}

    def monitor(context):
        d = projector.GetOutputPort("kinematics").Eval(projector_context)
        records["t"].append(context.get_time())
        records["task_speed"].append(np.linalg.norm(d.task_velocity[:3]))
        records["task_angular_speed"].append(np.linalg.norm(d.task_velocity[3:]))
        records["null_velocity"].append(d.null_velocity)
        records["z"].append(d.z.copy())
        records["qdot"].append(d.qdot.copy())
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    return {k: np.array(v) for k, v in records.items()}


@functools.lru_cache(maxsize=None)
def _null_space_run(task_bias: bool = True) -> dict:
    return _run_null_space_loop(task_bias)


def test_null_space_force_leaves_the_tool_point_still():
    run = _null_space_run(True)
    assert run["t"][-1] == pytest.approx(0.5)
    assert len(run["t"]) > 100
    assert np.max(run["task_speed"]) < 1e-6  # m/s, the acceptance
    assert np.max(run["task_angular_speed"]) < 1e-6  # rad/s: the tool's orientation is still too
    assert np.max(np.abs(run["null_velocity"])) > 0.1  # the arm clearly moves in its null space
    assert np.max(np.abs(run["qdot"])) > 0.5  # rad/s


def test_joint_space_coriolis_compensation_alone_lets_the_tool_drift():
    """Documents why the loop above needs F_x = -Lambda_x Jdot qdot: with tau = g + C qdot + Zbar^T F_n the task
    acceleration is Jdot qdot, nonzero once the arm moves in its null space (second order in v)."""
    run = _run_null_space_loop(False, duration=0.25)
    assert np.max(run["task_speed"]) > 1e-3


def _assert_sign_continuous(z: np.ndarray):
    assert len(z) > 100
    products = np.einsum("ki,ki->k", z[1:], z[:-1])
    assert np.all(products > 0), f"z flips sign at steps {np.flatnonzero(products <= 0) + 1}"


def test_A3_sign_continuity_along_the_null_space_motion():
    run = _null_space_run(True)
    _assert_sign_continuous(run["z"])
    # the null-space direction really turns along this motion (about 3 deg; the check is not vacuous)
    z0, z1 = run["z"][0], run["z"][-1]
    assert z0 @ z1 / (np.linalg.norm(z0) * np.linalg.norm(z1)) < np.cos(np.deg2rad(1.0))


def test_A3_sign_continuity_along_the_paper_scenario():
    scenario = load_scenario("diagrams/paper_fig3.yaml", ["simulation_duration=0.5", "output.record_replay=false"])
    diagram, handles = build_diagram(scenario)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    projector_context = handles.projector.GetMyContextFromRoot(simulator.get_context())
    z = []

    def monitor(context):
        z.append(handles.projector.GetOutputPort("kinematics").Eval(projector_context).z.copy())
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.simulation_duration)
    _assert_sign_continuous(np.array(z))
