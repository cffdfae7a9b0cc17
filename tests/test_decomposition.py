"""Task/null-space decomposition and the combined task + null-space dynamics on the iiwa14 nominal model:
docs/method.md (Claims), A2, A4 and B1-B6 (tolerances as stated there), the damped inverse near and at the
singularity, the two scalings of Z, and the SRS property Z_4 = 0.

Configurations: 20 seeded random regular ones (inside 90 % of the joint limits, manipulability >= 1e-3)
plus the paper's q(0) = [10 20 30 10 50 60 70] deg, each with a random joint velocity.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant

from drake_afc.math import task_space_dynamics as tsd
from drake_afc.math.decomposition import (
    Decomposition,
    cofactor_null_vector,
    damping_for_manipulability,
    decompose,
    permute_drake_jacobian,
)
from drake_afc.plant_builder import TOOL_FRAME, add_arm_with_tool, build_nominal_plant
from drake_afc.systems.projector import TaskNullSpaceProjector

Q0 = np.deg2rad([10, 20, 30, 10, 50, 60, 70])
N_RANDOM = 20
MIN_MANIPULABILITY = 1e-3
FD = tsd.DEFAULT_FD_STEP


def extended_jacobian(J: np.ndarray, Zbar: np.ndarray) -> np.ndarray:
    """J_E = [J; Zbar] (7x7): [xdot; v] = J_E qdot."""
    return np.vstack([J, Zbar])


def task_forces(model, nu_dot: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """[F_x; F_n] + [F_ext; 0] = A_t nu_dot + B_t nu + G of a CombinedModel, nu = [xdot; v], nu_dot = [xddot; vdot]."""
    return model.A_t @ nu_dot + model.B_t @ nu + model.G


@functools.lru_cache(maxsize=None)
def _projector(null_scaling: str = "mass") -> TaskNullSpaceProjector:
    return TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, null_scaling=null_scaling)


@functools.lru_cache(maxsize=None)
def _states() -> tuple:
    """((q, qdot), ...): the paper's q(0) first, then N_RANDOM random regular configurations."""
    projector = _projector()
    plant = projector.nominal_plant
    lower, upper = 0.9 * plant.GetPositionLowerLimits(), 0.9 * plant.GetPositionUpperLimits()
    rng = np.random.default_rng(20190)
    states = [(Q0, rng.uniform(-1.0, 1.0, 7))]
    while len(states) < N_RANDOM + 1:
        q = rng.uniform(lower, upper)
        qdot = rng.uniform(-1.0, 1.0, 7)
        if projector.compute(q, qdot).manipulability >= MIN_MANIPULABILITY:
            states.append((q, qdot))
    return tuple(states)


CASES = list(range(N_RANDOM + 1))  # case 0 is the paper's q(0)


def _case(i: int, null_scaling: str = "mass"):
    q, qdot = _states()[i]
    projector = _projector(null_scaling)
    return projector, q, qdot, projector.compute(q, qdot)


def _rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / max(np.linalg.norm(b), 1e-300))


def test_configurations_are_regular_and_inside_limits():
    plant = _projector().nominal_plant
    for q, _ in _states():
        assert np.all(q > plant.GetPositionLowerLimits()) and np.all(q < plant.GetPositionUpperLimits())
        d = _projector().compute(q, np.zeros(7))
        assert d.manipulability >= MIN_MANIPULABILITY and not d.is_damped
    assert len(_states()) == N_RANDOM + 1
    assert 5e-3 < _projector().compute(Q0, np.zeros(7)).manipulability < 2e-2  # near-stretched, still regular


# ---------------------------------------------------------------------------------------------- A. kinematics

@pytest.mark.parametrize("i", CASES)
def test_A1_null_basis(i):
    _, _, _, d = _case(i)
    assert np.max(np.abs(d.J @ d.Z)) < 1e-10
    assert np.max(np.abs(d.J @ d.z)) < 1e-10
    det = np.linalg.det(d.J @ d.J.T)
    assert abs(d.z @ d.z - det) < 1e-9 * det
    assert abs(d.manipulability - np.sqrt(det)) < 1e-9 * np.sqrt(det)
    assert abs(d.Z[3]) < 1e-9 * np.linalg.norm(d.Z)  # SRS arm: self-motion keeps the elbow angle
    assert np.linalg.norm(d.z[[0, 1, 2, 4, 5, 6]]) > 0.5 * np.linalg.norm(d.z)


def test_A1_cofactor_vector_is_the_generalised_cross_product():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(6, 7))
    z = cofactor_null_vector(J)
    for i in range(7):  # z_i = (-1)^i det(J without column i), 0-based
        assert z[i] == pytest.approx((-1) ** i * np.linalg.det(np.delete(J, i, axis=1)), rel=1e-12)
    # det([w^T; J]) = w . z for any w (Laplace expansion along the first row)
    w = rng.normal(size=7)
    assert np.linalg.det(np.vstack([w, J])) == pytest.approx(w @ z, rel=1e-10)


def test_permutation_of_drake_rows():
    J_drake = np.arange(42.0).reshape(6, 7)  # rows [w; v]
    J = permute_drake_jacobian(J_drake)
    np.testing.assert_array_equal(J[:3], J_drake[3:])
    np.testing.assert_array_equal(J[3:], J_drake[:3])
    np.testing.assert_array_equal(permute_drake_jacobian(np.arange(6.0)), [3, 4, 5, 0, 1, 2])


@pytest.mark.parametrize("i", CASES)
def test_A2_extended_jacobian_and_projectors(i):
    _, _, _, d = _case(i)
    J_E = extended_jacobian(d.J, d.Z_bar)
    T = tsd.extended_inverse(d)  # [Jbar  Z^T]
    assert np.linalg.norm(J_E @ T - np.eye(7)) < 1e-10
    N = np.eye(7) - d.J_bar @ d.J
    assert np.linalg.norm(N - np.outer(d.Z, d.Z_bar)) < 1e-10
    assert np.linalg.norm(N @ N - N) < 1e-10
    assert np.linalg.norm(d.J @ N) < 1e-10
    assert np.linalg.norm(d.J @ d.M_inv @ N.T) < 1e-10
    assert abs(d.Z_bar @ d.Z - 1.0) < 1e-10
    assert np.linalg.norm(d.Z_bar @ d.J_bar) < 1e-10
    # velocities: [xdot; v] = J_E qdot and qdot = Jbar xdot + Z^T v
    nu = np.concatenate([d.task_velocity, [d.null_velocity]])
    np.testing.assert_allclose(J_E @ d.qdot, nu, rtol=0, atol=1e-12)
    np.testing.assert_allclose(T @ nu, d.qdot, rtol=0, atol=1e-10)
    # kinetic energy splits
    ke = 0.5 * d.qdot @ d.M @ d.qdot
    assert 0.5 * d.task_velocity @ d.Lambda_x @ d.task_velocity + 0.5 * d.Lambda_v * d.null_velocity ** 2 == \
        pytest.approx(ke, rel=1e-9)


@pytest.mark.parametrize("null_scaling", ["mass", "unit"])
@pytest.mark.parametrize("i", CASES)
def test_A4_total_inertia_block_diagonal(i, null_scaling):
    projector, q, qdot, d = _case(i, null_scaling)
    T = tsd.extended_inverse(d)
    A_generic = tsd.inertia_generic(T, d.M)
    assert np.linalg.norm(A_generic - A_generic.T) < 1e-12 * np.linalg.norm(A_generic)
    assert np.all(np.linalg.eigvalsh(0.5 * (A_generic + A_generic.T)) > 0)
    assert np.linalg.norm(A_generic[:6, 6]) < 1e-10 * np.linalg.norm(A_generic)
    assert np.linalg.norm(A_generic[6, :6]) < 1e-10 * np.linalg.norm(A_generic)
    model = tsd.combined_model(projector, q, qdot, d)
    assert _rel(model.A_t, A_generic) < 1e-9
    if null_scaling == "mass":
        assert abs(d.Lambda_v - 1.0) < 1e-12
        assert abs(model.A_t[6, 6] - 1.0) < 1e-12


# -------------------------------------------------------------------------------------------------- B. dynamics

@pytest.mark.parametrize("i", CASES)
def test_B1_polarised_christoffel(i):
    projector, q, qdot, d = _case(i)
    C = tsd.christoffel_matrix(projector, q, qdot)
    assert np.linalg.norm(C @ qdot - d.bias) < 1e-10
    M_dot = tsd.directional_derivative(lambda x: projector.jacobian_and_mass(x)[1], q, qdot)
    assert np.linalg.norm(M_dot - (C + C.T)) < 1e-6 * np.linalg.norm(M_dot)
    # M-dot - 2C is skew
    S = M_dot - 2 * C
    assert np.linalg.norm(S + S.T) < 1e-6 * np.linalg.norm(S)


def test_B1_christoffel_from_bias_on_a_known_quadratic_form():
    rng = np.random.default_rng(5)
    Gamma = rng.normal(size=(4, 4, 4))
    Gamma = 0.5 * (Gamma + Gamma.transpose(1, 0, 2))  # c_k(w) = sum_ij Gamma_ijk w_i w_j, symmetric in i, j
    bias = lambda W: np.einsum("ijk,ni,nj->nk", Gamma, W, W)  # noqa: E731
    qdot = rng.normal(size=4)
    C = tsd.christoffel_from_bias(bias, qdot)
    np.testing.assert_allclose(C, np.einsum("ijk,i->kj", Gamma, qdot), atol=1e-12)


@pytest.mark.parametrize("i", CASES)
def test_B2_jacobian_derivative_matches_drake_bias_acceleration(i):
    projector, q, qdot, d = _case(i)
    J_dot, _ = tsd.jacobian_and_null_basis_derivatives(projector, q, qdot)
    assert np.linalg.norm(J_dot @ qdot - d.Jdot_qdot) < 1e-8 * max(1.0, np.linalg.norm(d.Jdot_qdot))
    # and J Zdot^T = -Jdot Z^T (from J Z^T = 0)
    _, Z_dot = tsd.jacobian_and_null_basis_derivatives(projector, q, qdot)
    assert np.linalg.norm(d.J @ Z_dot + J_dot @ d.Z) < 1e-7 * max(1.0, np.linalg.norm(J_dot @ d.Z))


def _A_t_of(projector, qdot):
    def f(x):
        e = projector.compute(x, qdot)
        return tsd.total_inertia(e.Lambda_x, e.Lambda_v)
    return f


@pytest.mark.parametrize("null_scaling", ["mass", "unit"])
@pytest.mark.parametrize("i", CASES)
def test_B3_skew_symmetry_and_closed_forms(i, null_scaling):
    projector, q, qdot, d = _case(i, null_scaling)
    model = tsd.combined_model(projector, q, qdot, d)
    generic = tsd.generic_combined_model(projector, q, qdot)
    A_dot = tsd.directional_derivative(_A_t_of(projector, qdot), q, qdot)
    S = A_dot - 2 * model.B_t
    assert np.linalg.norm(S + S.T) < 1e-5 * np.linalg.norm(S)
    S_generic = A_dot - 2 * generic.B_t
    assert np.linalg.norm(S_generic + S_generic.T) < 1e-5 * np.linalg.norm(S_generic)
    # mu_vx = -mu_xv^T, checked on the generic B_t (the closed form has it by construction)
    assert np.linalg.norm(generic.B_tx[6] + generic.B_tv[:6, 0]) < 1e-6 * np.linalg.norm(generic.B_t)
    # the closed forms match the generic B_t = J_E^-T (C J_E^-1 + M d/dt J_E^-1) and G = J_E^-T g
    assert _rel(model.B_t, generic.B_t) < 1e-6
    assert _rel(model.G, generic.G) < 1e-12
    # mu_v = Lambda_v-dot / 2 (zero with the mass-normalised Z)
    assert model.B_tv[6, 0] == pytest.approx(0.5 * A_dot[6, 6], abs=1e-6 * np.linalg.norm(model.B_t))
    if null_scaling == "mass":
        assert abs(model.B_tv[6, 0]) < 1e-8


def test_combined_model_shapes_and_state_check():
    projector, q, qdot, d = _case(0)
    model = tsd.combined_model(projector, q, qdot)
    assert model.A_t.shape == (7, 7) and model.B_tx.shape == (7, 6) and model.B_tv.shape == (7, 1)
    assert model.G_x.shape == (6,) and model.G_v.shape == (1,)
    assert model.B_t.shape == (7, 7) and model.G.shape == (7,)
    np.testing.assert_allclose(model.G_x, d.J_bar.T @ d.gravity)
    np.testing.assert_allclose(model.G_v, [d.Z @ d.gravity])
    with pytest.raises(ValueError, match="another state"):
        tsd.combined_model(projector, q, qdot + 0.1, d)
    # at rest the coupling vanishes
    rest = tsd.combined_model(projector, q, np.zeros(7))
    assert np.all(rest.B_t == 0.0)


def _forward_dynamics(plant, context, q, qdot, tau, F_ext_task):
    """qddot from Drake's forward dynamics with actuation tau and the wrench F_ext = [f; m] (world, at E)
    applied to the tool. The plant's joint damping (-D qdot) is included; the caller accounts for it. Drake clamps the
    actuation to the SDF's effort limits (40 N m on joints 6, 7), so tau must stay inside them."""
    assert np.all(np.abs(tau) < plant.GetEffortUpperLimits()), "actuation would be clamped"
    plant.SetPositionsAndVelocities(context, np.concatenate([q, qdot]))
    plant.get_actuation_input_port().FixValue(context, tau)
    frame = plant.GetFrameByName(TOOL_FRAME)
    force = ExternallyAppliedSpatialForce()
    force.body_index = frame.body().index()
    force.p_BoBq_B = frame.GetFixedPoseInBodyFrame().translation()
    force.F_Bq_W = SpatialForce(tau=F_ext_task[3:], f=F_ext_task[:3])
    plant.get_applied_spatial_force_input_port().FixValue(context, [force])
    return plant.EvalTimeDerivatives(context).CopyToVector()[7:]


DYNAMICS_DAMPING = np.array([0.5, 0.5, 0.5, 0.5, 0.2, 0.05, 0.05])  # N m s/rad


@functools.lru_cache(maxsize=None)
def _dynamics_plant():
    """The nominal model with joint viscous damping added, which (paper 1) does not contain: forward dynamics must
    then match (paper 1) and (paper 13) with tau - D qdot (exercises tsd.joint_damping)."""
    plant = MultibodyPlant(time_step=0.0)
    add_arm_with_tool(plant)
    for k, damping in enumerate(DYNAMICS_DAMPING):
        plant.GetMutableJointByName(f"iiwa_joint_{k + 1}").set_default_damping(damping)
    plant.Finalize()
    np.testing.assert_array_equal(tsd.joint_damping(plant), DYNAMICS_DAMPING)
    context = plant.CreateDefaultContext()
    np.testing.assert_array_equal(tsd.joint_damping(plant, context), DYNAMICS_DAMPING)
    return plant, context


def _nu_dot(projector, d, qddot):
    """[xddot; vdot] = [J qddot + Jdot qdot; Zbar qddot + Zbar-dot qdot]."""
    Zbar_dot = tsd.directional_derivative(lambda x: projector.compute(x, d.qdot).Z_bar, d.q, d.qdot)
    return np.concatenate([d.J @ qddot + d.Jdot_qdot, [d.Z_bar @ qddot + Zbar_dot @ d.qdot]])


@pytest.mark.parametrize("i", CASES)
def test_B4_P13_against_forward_dynamics(i):
    projector, q, qdot, d = _case(i)
    plant, context = _dynamics_plant()
    rng = np.random.default_rng(100 + i)
    tau = rng.normal(scale=5.0, size=7)
    F_ext = rng.normal(scale=[10, 10, 10, 1, 1, 1])
    qddot = _forward_dynamics(plant, context, q, qdot, tau, F_ext)
    tau_net = tau - tsd.joint_damping(plant) * qdot  # joint damping is not part of (paper 1)
    # (paper 1) itself
    np.testing.assert_allclose(d.M @ qddot + d.bias + d.gravity, tau_net + d.J.T @ F_ext, rtol=0, atol=1e-8)
    # (paper 13)
    model = tsd.combined_model(projector, q, qdot, d)
    nu = np.concatenate([d.task_velocity, [d.null_velocity]])
    lhs = task_forces(model, _nu_dot(projector, d, qddot), nu)
    T = tsd.extended_inverse(d)
    rhs = T.T @ tau_net + np.concatenate([F_ext, [0.0]])
    scale = max(np.linalg.norm(rhs), np.linalg.norm(model.A_t @ _nu_dot(projector, d, qddot)), 1.0)
    assert np.linalg.norm(lhs - rhs) < 1e-6 * scale


@pytest.mark.parametrize("i", CASES)
def test_B5_null_torque_does_not_accelerate_the_task(i):
    projector, q, qdot, d = _case(i)
    plant, context = _dynamics_plant()
    rng = np.random.default_rng(200 + i)
    tau = rng.normal(scale=5.0, size=7)
    base = _forward_dynamics(plant, context, q, qdot, tau, np.zeros(6))
    F_n = rng.uniform(-2.0, 2.0)
    with_null = _forward_dynamics(plant, context, q, qdot, tau + d.torque(np.r_[np.zeros(6), F_n]), np.zeros(6))
    assert np.linalg.norm(d.J @ (with_null - base)) < 1e-9 * max(1.0, abs(F_n))
    assert d.Z_bar @ (with_null - base) == pytest.approx(F_n / d.Lambda_v, rel=1e-8)
    # a task force changes vdot only through the coupling terms (velocities), never instantaneously
    F_x = rng.normal(scale=[10, 10, 10, 1, 1, 1])
    with_task = _forward_dynamics(plant, context, q, qdot, tau + d.torque(np.r_[F_x, 0.0]), np.zeros(6))
    assert abs(d.Z_bar @ (with_task - base)) < 1e-9 * max(1.0, np.linalg.norm(F_x))
    np.testing.assert_allclose(d.J @ (with_task - base), np.linalg.solve(d.Lambda_x, F_x), rtol=1e-7,
                               atol=1e-9 * np.linalg.norm(np.linalg.solve(d.Lambda_x, F_x)))


@pytest.mark.parametrize("i", CASES)
def test_B6_external_wrench_enters_only_the_task_rows(i):
    _, _, _, d = _case(i)
    F_ext = np.random.default_rng(300 + i).normal(scale=[10, 10, 10, 1, 1, 1])
    tau_ext = d.J.T @ F_ext
    assert abs(d.Z @ tau_ext) < 1e-10 * np.linalg.norm(F_ext)
    assert np.linalg.norm(d.J_bar.T @ tau_ext - F_ext) < 1e-9 * np.linalg.norm(F_ext)


# ------------------------------------------------------------------------------ torque map, scalings, damping

def test_torque_map_is_power_dual():
    _, _, qdot, d = _case(3)
    F = np.random.default_rng(4).normal(size=7)
    tau = d.torque(F)
    np.testing.assert_allclose(tau, d.J.T @ F[:6] + d.Z_bar * F[6], atol=1e-12)
    assert tau @ qdot == pytest.approx(F[:6] @ d.task_velocity + F[6] * d.null_velocity, rel=1e-9)
    # and back: F_x = Jbar^T tau, F_n = Z tau
    np.testing.assert_allclose(np.r_[d.J_bar.T @ tau, d.Z @ tau], F, atol=1e-8)


@pytest.mark.parametrize("i", [0, 5, 11])
def test_unit_and_mass_scaling(i):
    _, q, qdot, mass = _case(i, "mass")
    _, _, _, unit = _case(i, "unit")
    assert np.linalg.norm(unit.Z) == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(unit.Z, mass.Z / np.linalg.norm(mass.Z), atol=1e-12)  # same direction and sign
    assert mass.Lambda_v == pytest.approx(1.0, rel=1e-12)
    assert unit.Lambda_v == pytest.approx(1.0 / (mass.Z @ mass.Z), rel=1e-10)
    assert unit.Lambda_v == pytest.approx(unit.Z @ unit.M @ unit.Z, rel=1e-12)
    # the scale changes Zbar and v by 1/kappa, never the null-space projector, the task quantities or the
    # kinetic energy of the null motion
    kappa = np.linalg.norm(mass.Z)
    np.testing.assert_allclose(unit.Z_bar, mass.Z_bar * kappa, rtol=1e-10, atol=1e-12)
    assert unit.null_velocity == pytest.approx(mass.null_velocity * kappa, rel=1e-10)
    np.testing.assert_allclose(np.outer(unit.Z, unit.Z_bar), np.outer(mass.Z, mass.Z_bar), atol=1e-10)
    assert unit.Lambda_v * unit.null_velocity ** 2 == pytest.approx(mass.Lambda_v * mass.null_velocity ** 2, rel=1e-9)
    np.testing.assert_array_equal(unit.Lambda_x, mass.Lambda_x)
    with pytest.raises(ValueError, match="null_scaling"):
        decompose(q, qdot, mass.position, mass.rotation, mass.J, mass.M, mass.model_terms, null_scaling="svd")


def test_damping_schedule():
    threshold, max_damping = 1e-3, 1e-4
    assert damping_for_manipulability(2e-3, threshold, max_damping) == 0.0
    assert damping_for_manipulability(threshold, threshold, max_damping) == 0.0
    assert damping_for_manipulability(0.0, threshold, max_damping) == max_damping
    # the documented schedule lambda^2 = lambda_max^2 (1 - (w / w_0)^2)
    assert damping_for_manipulability(0.5 * threshold, threshold, max_damping) == pytest.approx(0.75 * max_damping)
    w = np.linspace(0.0, threshold, 50)
    values = [damping_for_manipulability(x, threshold, max_damping) for x in w]
    assert np.all(np.diff(values) < 0) and values[-1] == 0.0  # decreasing, continuous at the threshold
    assert damping_for_manipulability(0.5, 0.0, max_damping) == 0.0  # threshold 0: never damped


def _assert_finite(d):
    for name in ("position", "rotation", "J", "Jdot_qdot", "M", "M_inv", "bias", "gravity", "Lambda_x", "J_bar",
                 "z", "Z", "Z_bar", "task_velocity"):
        assert np.all(np.isfinite(getattr(d, name))), name
    assert np.isfinite(d.Lambda_v) and np.isfinite(d.null_velocity) and np.isfinite(d.manipulability)


def test_damped_inverse_at_the_stretched_singularity():
    projector = _projector()
    qdot = np.full(7, 0.3)
    d = projector.compute(np.zeros(7), qdot)
    _assert_finite(d)
    assert d.manipulability < 1e-12
    assert d.is_damped and d.damping == pytest.approx(1e-4)
    # Lambda_x is bounded by 1 / damping, and Z is still a unit-consistent null vector of J
    assert np.max(np.linalg.eigvalsh(d.Lambda_x)) <= 1.0 / d.damping * (1 + 1e-9)
    assert np.linalg.norm(d.J @ d.Z) < 1e-10 * np.linalg.norm(d.Z)
    assert d.Z_bar @ d.Z == pytest.approx(1.0) and d.Lambda_v == pytest.approx(1.0)
    assert np.all(np.isfinite(d.torque(np.ones(7))))
    model = tsd.combined_model(projector, np.zeros(7), qdot, d)
    for field in (model.A_t, model.B_tx, model.B_tv, model.G_x, model.G_v):
        assert np.all(np.isfinite(field))


def test_damped_inverse_near_the_singularity_is_continuous():
    projector = _projector()
    q = Q0.copy()
    manipulability, damping, lambda_max = [], [], []
    for q4 in np.deg2rad(np.linspace(0.0, 5.0, 101)):
        q[3] = q4
        d = projector.compute(q, np.zeros(7))
        _assert_finite(d)
        manipulability.append(d.manipulability)
        damping.append(d.damping)
        lambda_max.append(np.max(np.linalg.eigvalsh(d.Lambda_x)))
    manipulability, damping, lambda_max = map(np.array, (manipulability, damping, lambda_max))
    damped = manipulability < 1e-3
    assert damped.any() and (~damped).any()
    assert np.all(damping[damped] > 0) and np.all(damping[~damped] == 0)
    assert np.all(lambda_max[damped] <= (1.0 / damping[damped]) * (1 + 1e-9))  # (A + l^2 I)^-1 <= 1 / l^2
    assert np.max(lambda_max) < 1e5  # bounded along the whole approach (peak ~2e4 kg at the threshold)
    # no jump across the threshold: neighbouring steps change the largest task inertia by a bounded ratio
    assert np.max(np.abs(np.diff(np.log(lambda_max)))) < 0.5


def test_assemble_is_the_dataclass_without_its_per_field_setattr():
    import dataclasses

    values = {field.name: float(i) for i, field in enumerate(dataclasses.fields(Decomposition))}
    assembled, built = Decomposition.assemble(**values), Decomposition(**values)
    assert all(getattr(assembled, name) == getattr(built, name) for name in values)
    with pytest.raises(dataclasses.FrozenInstanceError):
        assembled.q = 1.0
    with pytest.raises(ValueError, match="differ"):
        Decomposition.assemble(**{name: v for name, v in values.items() if name != "Z"})
    with pytest.raises(ValueError, match="differ"):
        Decomposition.assemble(**values, extra=1.0)
