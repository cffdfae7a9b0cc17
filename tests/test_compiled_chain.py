"""The compiled serial chain (drake_afc.math.compiled_chain, its constants from drake_afc.systems.serial_chain)
against MultibodyPlant: J, M and the displaced null spaces to round-off."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, RotationalInertia, SpatialInertia, UnitInertia

from drake_afc.math import compiled_law
from drake_afc.plant_builder import add_arm_with_tool, build_nominal_plant
from drake_afc.systems.serial_chain import serial_chain_of

TOOL_FRAME = "tool_tip"
ROUND_OFF = 1e-13  # relative to the largest entry


def _drake_jacobian_and_mass(plant, context, q, with_pose=False):
    plant.SetPositions(context, q)
    frame, world = plant.GetFrameByName(TOOL_FRAME), plant.world_frame()
    J_and_M = (plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world),
               plant.CalcMassMatrix(context))
    return (*J_and_M, plant.CalcRelativeTransform(context, world, frame).GetAsMatrix34()) if with_pose else J_and_M


def _chain_jacobian_and_mass(chain, q):
    J, M, X_WE = np.empty((6, 7), order="F"), np.empty((7, 7), order="F"), np.empty((3, 4), order="F")
    compiled_law.chain_jacobian_and_mass(q, chain.frames, chain.axes, chain.tool, chain.inertias, chain.reflected,
                                         J, M, X_WE)
    return J, M, X_WE


def _assert_close(value, reference):
    scale = np.max(np.abs(reference))
    assert np.max(np.abs(value - reference)) <= ROUND_OFF * scale


def _plant_with_payload():
    """The nominal arm with a 1.3 kg offset mass welded to the tool and a box welded to link 3 (bodies welded to
    chain bodies, their inertia folded in), a rotor inertia and gear ratio on every actuator."""
    plant = MultibodyPlant(time_step=0.0)
    instances = add_arm_with_tool(plant)
    payload = plant.AddRigidBody("payload", instances.tool, SpatialInertia.MakeFromCentralInertia(
        1.3, np.array([0.01, -0.02, 0.03]), RotationalInertia(2e-3, 3e-3, 4e-3, 1e-4, -2e-4, 3e-4)))
    plant.WeldFrames(plant.GetFrameByName(TOOL_FRAME), payload.body_frame(),
                     RigidTransform(np.array([0.02, 0.0, 0.05])))
    box = plant.AddRigidBody("box", instances.arm, SpatialInertia.MakeFromCentralInertia(
        0.7, np.array([0.0, 0.04, 0.0]), RotationalInertia(5e-3, 5e-3, 2e-3)))
    plant.WeldFrames(plant.GetFrameByName("iiwa_link_3"), box.body_frame(), RigidTransform(np.array([0.1, 0, 0.2])))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    for i, index in enumerate(plant.GetJointActuatorIndices()):
        actuator = plant.get_joint_actuator(index)
        actuator.SetRotorInertia(context, 1e-4 * (i + 1))
        actuator.SetGearRatio(context, 100.0 + 10 * i)
    return plant, context


def _plant_and_context(which):
    if which == "nominal":
        plant = build_nominal_plant()
        return plant, plant.CreateDefaultContext()
    return _plant_with_payload()


@pytest.mark.parametrize("which", ["nominal", "payload_and_rotors"])
def test_the_chain_computes_drakes_jacobian_and_mass_matrix(which):
    plant, context = _plant_and_context(which)
    chain = serial_chain_of(plant, TOOL_FRAME, context)
    assert chain is not None and chain.size == 7
    assert (which == "nominal") == (not chain.reflected.any())
    rng = np.random.default_rng(7)
    for q in [np.zeros(7), *rng.uniform(-2.9, 2.9, (30, 7))]:
        J, M, X_WE = _chain_jacobian_and_mass(chain, q)
        J_ref, M_ref, X_WE_ref = _drake_jacobian_and_mass(plant, context, q, with_pose=True)
        _assert_close(J, J_ref)
        _assert_close(M, M_ref)
        _assert_close(X_WE, X_WE_ref)


def test_a_plant_that_is_not_a_serial_chain_has_none():
    free = MultibodyPlant(time_step=0.0)
    add_arm_with_tool(free)
    free.AddRigidBody("floating", free.AddModelInstance("loose"),
                      SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1)))
    free.Finalize()
    assert serial_chain_of(free, TOOL_FRAME) is None  # a free body: 7 more velocities than the chain's joints
    assert serial_chain_of(build_nominal_plant(), "iiwa_link_3") is None  # joints beyond the frame's body


@pytest.mark.parametrize("central", [True, False])
@pytest.mark.parametrize("with_jbar", [True, False])
def test_the_displaced_null_spaces_are_null_space_values_at_the_displaced_configurations(central, with_jbar):
    plant = build_nominal_plant()
    context = plant.CreateDefaultContext()
    chain = serial_chain_of(plant, TOOL_FRAME, context)
    q = np.array([0.2, 0.6, -0.3, -1.4, 0.4, 0.9, -0.2])
    direction, h = np.array([0.3, -0.2, 0.1, 0.5, -0.4, 0.2, 0.7]), 2e-6
    hi = np.full(7, np.nan), np.full(7, np.nan), np.full((7, 6), np.nan)
    lo = np.full(7, np.nan), np.full(7, np.nan), np.full((7, 6), np.nan)
    w_hi, w_lo = compiled_law.displaced_null_spaces(q, direction, h, central, chain.frames, chain.axes, chain.tool,
                                                    chain.inertias, chain.reflected, False, 1e-3, 1e-4, with_jbar,
                                                    *hi, *lo)
    for sign, values, w in ((1.0, hi, w_hi), (-1.0, lo, w_lo)):
        if sign < 0 and not central:
            assert w == 0.0 and all(np.isnan(v).all() for v in values)  # untouched
            continue
        J_drake, M = _drake_jacobian_and_mass(plant, context, q + sign * h * direction)
        reference = np.zeros(7), np.zeros(7), np.zeros((7, 6))
        w_ref = compiled_law.null_space_values(J_drake, M, False, 1e-3, 1e-4, with_jbar, *reference)
        assert w == pytest.approx(w_ref, rel=1e-12)
        for value, expected in zip(values[:3] if with_jbar else values[:2], reference):
            _assert_close(value, expected)


@pytest.mark.parametrize("which", ["nominal", "payload_and_rotors"])
def test_the_chain_computes_drakes_bias_and_gravity_terms(which):
    plant, context = _plant_and_context(which)
    chain = serial_chain_of(plant, TOOL_FRAME, context)
    np.testing.assert_array_equal(chain.gravity, plant.gravity_field().gravity_vector())
    rng = np.random.default_rng(11)
    bias, gravity = np.empty(7), np.empty(7)
    for q, qdot in zip(rng.uniform(-2.9, 2.9, (30, 7)), rng.uniform(-2.0, 2.0, (30, 7))):
        compiled_law.chain_bias_and_gravity(q, qdot, chain.frames, chain.axes, chain.tool, chain.inertias,
                                            chain.gravity, bias, gravity)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, qdot)
        _assert_close(bias, plant.CalcBiasTerm(context))
        _assert_close(gravity, -plant.CalcGravityGeneralizedForces(context))  # Drake's is the generalized force
