"""Tests of FuzzyAdaptiveController / OracleController (docs/method.md (Control law), acceptance: docs/method.md
(Claims)).

Unit tests fix the input ports and the state of a lone controller and compare outputs and time derivatives
with hand-computed values (independent formulas: pydrake quaternions, the literal product-of-Gaussians (paper 15),
central differences of the projector's decomposition). Closed-loop runs longer than ~20 s wall are ``slow``.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import (
    ConstantVectorSource,
    LogVectorOutput,
    ZeroOrderHold,
)

from drake_afc.diagram import build_diagram

from drake_afc.scenario_plan import nominal_plan_for
from drake_afc.math.adaptive_law import AdaptiveStateLayout
from drake_afc.math.fuzzy import ESTIMATOR_SPECS
from drake_afc.math.joint_motion import plan_joint_motion
from drake_afc.math.premises import TimePremise, TrajectoryTubePremise, make_premise
from drake_afc.math.task_space_dynamics import combined_model
from drake_afc.math.task_state import DesiredTaskState
from drake_afc.math.weight_init import initial_adaptive_state, nominal_prior_models
from drake_afc.metrics import paper_errors_at, tracking_errors
from drake_afc.plant_builder import (
    TOOL_FRAME,
    add_simulation_plant,
    build_nominal_plant,
)
from drake_afc.scenario import load_scenario
from drake_afc.systems.fuzzy_adaptive_controller import FuzzyAdaptiveController, FuzzyAdaptiveLaw
from drake_afc.systems.fuzzy_adaptive_controller_config import (
    AdaptiveFuzzy,
    Oracle,
    paper_literal_adaptive_fuzzy,
    with_fields,
)
from drake_afc.systems.nominal_trajectory_source import NominalTrajectorySource
from drake_afc.systems.null_space_rates import NullSpaceRates
from drake_afc.systems.oracle_controller import OracleController, OracleLaw
from drake_afc.systems.projector import TaskNullSpaceProjector

FREE_SPACE = "diagrams/adaptive_free_space.yaml"
PAPER_LITERAL = "diagrams/adaptive_paper_literal.yaml"
FIG3 = "diagrams/adaptive_fig3.yaml"
EFFORT_LIMITS = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])  # iiwa14, N m
MODEL_ERROR = ["robot.payload_mass=2", "robot.link_mass_scale=[1.2,1.2,1.2,1.2,1.2,1.2,1.2]"]
Q0 = np.deg2rad([10.0, 20.0, 30.0, 10.0, 50.0, 60.0, 70.0])


def _zero_start() -> AdaptiveFuzzy:
    """The working set from zero weights."""
    return with_fields(AdaptiveFuzzy(), {"initial_weights.kind": "zero"})


# ---------------------------------------------------------------------------------------------------------
# Fixtures and hand-computed references
# ---------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def projector():
    return TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)


@pytest.fixture(scope="module")
def plan(projector):
    return nominal_plan_for(load_scenario(FREE_SPACE), projector.nominal_plant, Q0)


@pytest.fixture
def rng():
    return np.random.default_rng(11)


def _state(rng):
    q = Q0 + np.array([0.05, 0.3, -0.4, 0.4, 0.05, -0.2, 0.3]) + 0.02 * rng.normal(size=7)
    return q, 0.3 * rng.normal(size=7)


def _desired(plan, t, rng):
    """The plan at t with a nonzero angular velocity and acceleration added (exercises every term)."""
    d = plan.evaluate(t)
    return dataclasses.replace(d, angular_velocity=np.array([0.1, -0.2, 0.15]),
                               angular_acceleration=np.array([0.3, 0.1, -0.2]),
                               linear_acceleration=d.linear_acceleration + 0.1 * rng.normal(size=3))


def _quaternion_error(R, R_d):
    quat = RotationMatrix(R @ R_d.T).ToQuaternion()
    w, v = quat.w(), np.array([quat.x(), quat.y(), quat.z()])
    return (v, w) if w >= 0 else (-v, -w)


def _direct_strengths(rule_base, u):
    """(paper 15) literally: product of Gaussian memberships over their sum."""
    mu = np.exp(-(((np.atleast_1d(u) - rule_base.centres) / rule_base.widths) ** 2))
    prod = np.prod(mu, axis=1)
    return prod / prod.sum()


def _hand_law(projector, d, desired, wrench, config, q_ref, t=np.inf, joint2_reference=None):
    """References, s and the model-free part of the law (docs/method.md (References and sliding vector)) written out independently.
    The null reference: N1 or N2 (from t = 0: no correction)."""
    lam = np.asarray(config.sliding_slope)
    e_p = d.position - desired.position
    e_o, eta = _quaternion_error(d.rotation, desired.rotation)
    R_e = d.rotation @ desired.rotation.T
    pdot, w = d.task_velocity[:3], d.task_velocity[3:]
    w_d = R_e @ desired.angular_velocity
    w_e = w - w_d
    edot_o = 0.5 * (eta * w_e - np.cross(e_o, w_e))
    xdot_r = np.concatenate([desired.linear_velocity - lam[:3] * e_p, w_d - lam[3:] * e_o])
    xddot_r = np.concatenate([desired.linear_acceleration - lam[:3] * (pdot - desired.linear_velocity),
                              np.cross(w, w_d) + R_e @ desired.angular_acceleration - lam[3:] * edot_o])
    # Rates of Zbar, Z, Jbar by a central difference of the projector's full decomposition along qdot.
    h = 1e-6 / np.linalg.norm(d.qdot)
    plus, minus = projector.compute(d.q + h * d.qdot, d.qdot), projector.compute(d.q - h * d.qdot, d.qdot)
    Z_bar_dot = (plus.Z_bar - minus.Z_bar) / (2 * h)
    Z_dot = (plus.Z - minus.Z) / (2 * h)
    J_bar_dot = (plus.J_bar - minus.J_bar) / (2 * h)
    gain = np.asarray(config.null_task.posture_gain)
    v1 = d.Z_bar @ (-gain * (d.q - q_ref))
    vdot1 = Z_bar_dot @ (-gain * (d.q - q_ref)) + d.Z_bar @ (-gain * d.qdot)
    if config.null_task.reference == "N1":
        v_r, vdot_r = v1, vdot1
    else:
        q2_ref = q_ref[1] if joint2_reference is None else joint2_reference
        lam2, z2, z2dot = config.null_task.joint2_gain, d.Z[1], Z_dot[1]
        num = d.J_bar[1] @ xdot_r + lam2 * (d.q[1] - q2_ref)
        numdot = J_bar_dot[1] @ xdot_r + d.J_bar[1] @ xddot_r + lam2 * d.qdot[1]
        if abs(z2) < config.null_task.joint2_min_abs_z:  # damped division: v = -num z2 / z_min^2
            z_min2 = config.null_task.joint2_min_abs_z**2
            v2, vdot2 = -num * z2 / z_min2, -(numdot * z2 + num * z2dot) / z_min2
            inverse = z2 / z_min2
        else:
            v2, vdot2 = -num / z2, -numdot / z2 + num * z2dot / z2**2
            inverse = 1.0 / z2
        v_r, vdot_r = v2, vdot2
        # the hold target moves at qdot_2,r + lambda_2 (q_2 - target) = num + z2 v_r; num's rate loses lambda_2
        # times that
        vdot_r += lam2 * (num + z2 * v_r) * inverse
    nu_r = np.concatenate([xdot_r, [v_r]])
    nudot_r = np.concatenate([xddot_r, [vdot_r]])
    s = np.concatenate([d.task_velocity, [d.null_velocity]]) - nu_r
    return nu_r, nudot_r, s, _hand_damping(config, d)


def _hand_damping(config, d):
    """The law's K (7x7) at the Decomposition d: diag(k_d, k_n), with the task block K_f = diag(k_d) + d_min Lambda_x
    (d_min = config.damping.rate_floor), in series with d_max Lambda_x, (K_f^-1 + (d_max Lambda_x)^-1)^-1, when
    config.damping.rate_limit d_max > 0 (the definition, not the code's formula)."""
    damping = config.damping
    K = np.diag(np.concatenate([damping.task, [damping.null_space]]))
    K[:6, :6] += damping.rate_floor * d.Lambda_x
    if damping.rate_limit > 0:
        K[:6, :6] = np.linalg.inv(np.linalg.inv(K[:6, :6]) + np.linalg.inv(damping.rate_limit * d.Lambda_x))
    return K


def _fixed_context(controller, d, desired, wrench):
    context = controller.CreateDefaultContext()
    controller.GetInputPort("kinematics").FixValue(context, AbstractValue.Make(d))
    controller.GetInputPort("desired_task_state").FixValue(context, desired.pack())
    controller.GetInputPort("contact_wrench").FixValue(context, wrench)
    return context


def _tube_premise(rng, width_scale=1.0):
    q_s = Q0 + np.cumsum(0.08 * rng.normal(size=(9, 7)), axis=0)
    qdot_s = 0.3 * rng.normal(size=(9, 7))
    return TrajectoryTubePremise(q_s, qdot_s, 0.05, 0.1, width_scale)


def _null_rates(projector, scheme="forward"):
    return NullSpaceRates(projector.nominal_plant, TOOL_FRAME, step=1e-6, scheme=scheme)


# ---------------------------------------------------------------------------------------------------------
# Construction, state and ports
# ---------------------------------------------------------------------------------------------------------
def test_ports_and_state_size(projector, rng):
    config = _zero_start()
    controller = FuzzyAdaptiveController(FuzzyAdaptiveLaw(config, _tube_premise(rng), _null_rates(projector), Q0))
    assert [controller.get_input_port(i).get_name() for i in range(controller.num_input_ports())] == [
        "kinematics", "desired_task_state", "contact_wrench", "hold_offset", "singular_blend"]
    assert controller.GetOutputPort("task_force").size() == 7
    assert controller.GetOutputPort("sliding_vector").size() == 7
    assert controller.GetOutputPort("hold_offset_rate").size() == 1
    context = controller.CreateDefaultContext()
    assert context.num_continuous_states() == 945 + 7
    np.testing.assert_array_equal(context.get_continuous_state_vector().CopyToVector(), np.zeros(952))
    small = with_fields(config, {"premise.num_rules": 4, "premise.kind": "time"})
    controller4 = FuzzyAdaptiveController(FuzzyAdaptiveLaw(small, TimePremise(3.0, 4), _null_rates(projector), Q0))
    assert controller4.CreateDefaultContext().num_continuous_states() == 105 * 4 + 7


def test_initial_weights_modes():
    layout = AdaptiveStateLayout(9)
    seed_3, seed_4 = ({"initial_weights.seed": seed} for seed in (3, 4))
    literal = initial_adaptive_state(paper_literal_adaptive_fuzzy(**seed_3), layout)
    thetas, delta = layout.unpack(literal)
    assert all(np.all((t >= 0) & (t < 1)) for t in thetas) and np.all(delta == 0)
    np.testing.assert_array_equal(literal, initial_adaptive_state(paper_literal_adaptive_fuzzy(**seed_3)))
    assert not np.array_equal(literal, initial_adaptive_state(paper_literal_adaptive_fuzzy(**seed_4)))
    scale = [1.0, 2.0, 3.0, 1e-3, 1e-3, 1e-3, 5e-3]
    scaled = initial_adaptive_state(with_fields(AdaptiveFuzzy(), {
        "initial_weights.kind": "scaled_uniform", "initial_weights.row_scale": scale, "robust.initial_gain": 0.5}),
        layout)
    thetas, delta = layout.unpack(scaled)
    np.testing.assert_array_equal(delta, np.full(7, 0.5))
    for spec, theta in zip(ESTIMATOR_SPECS, thetas):
        bound = np.asarray(scale)[list(spec.rows)].reshape(-1, 1, 1)
        assert np.all(theta >= 0) and np.all(theta <= bound)
        assert np.all(theta.max(axis=(1, 2)) > 0.5 * bound[:, 0, 0])


def test_nominal_prior_sets_every_rule_to_the_nominal_model_at_its_centre(projector, plan):
    assert AdaptiveFuzzy().initial_weights.kind == "zero"  # the working set starts without a model
    config = with_fields(AdaptiveFuzzy(), {"initial_weights.kind": "nominal_prior"})
    premise = make_premise(config, projector, plan, Q0, 3.0)
    models = nominal_prior_models(premise, projector, plan, Q0, config)
    layout = AdaptiveStateLayout(9)
    thetas, delta = layout.unpack(initial_adaptive_state(config, layout, models))
    assert np.all(delta == 0)
    for l in (0, 4, 8):
        exact = combined_model(projector, premise.q_samples[l], premise.qdot_samples[l])
        for spec, theta in zip(ESTIMATOR_SPECS, thetas):
            np.testing.assert_array_equal(theta[:, :, l], np.asarray(getattr(exact, spec.name)).reshape(theta.shape[:2]))
    # at q(0), at rest, the estimates are the nominal model there up to the rules' interpolation
    phis = premise.strengths(0.0, Q0, np.zeros(7))
    exact0 = combined_model(projector, Q0, np.zeros(7))
    G = np.concatenate([(thetas[3] @ phis[3])[:, 0], (thetas[4] @ phis[4])[:, 0]])
    np.testing.assert_allclose(G, np.concatenate([exact0.G_x, exact0.G_v]), rtol=0.05, atol=0.5)
    time_config = with_fields(config, {"premise.kind": "time", "null_task.reference": "N1"})
    time_premise = make_premise(time_config, horizon=6.0)
    assert len(nominal_prior_models(time_premise, projector, plan, Q0, time_config)) == 9
    with pytest.raises(ValueError, match="nominal models"):
        initial_adaptive_state(config, layout)
    with pytest.raises(ValueError, match="nominal models"):
        FuzzyAdaptiveController(FuzzyAdaptiveLaw(config, premise, _null_rates(projector), Q0))


def test_null_space_rates_match_the_projector(projector, rng):
    q, qdot = _state(rng)
    d = projector.compute(q, qdot)
    rates = _null_rates(projector, "central")
    Z, Z_bar, J_bar = rates.evaluate(q, with_jbar=True)
    np.testing.assert_allclose(Z, d.Z, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Z_bar, d.Z_bar, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(J_bar, d.J_bar, rtol=1e-10, atol=1e-12)
    h = 1e-6
    plus, minus = projector.compute(q + h * qdot, qdot), projector.compute(q - h * qdot, qdot)
    ref = [(getattr(plus, n) - getattr(minus, n)) / (2 * h) for n in ("Z", "Z_bar", "J_bar")]
    for scheme in ("central", "forward"):
        got = _null_rates(projector, scheme).rates(q, qdot, with_jbar=True, at_q=(d.Z, d.Z_bar, d.J_bar))
        for a, b in zip(got, ref):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 * np.abs(b).max())
    zero = rates.rates(q, np.zeros(7))
    assert all(np.all(z == 0) for z in zero[:2])
    with pytest.raises(ValueError):
        _null_rates(projector, "forward").rates(q, qdot)


def test_trajectory_tube_prepass_follows_the_plan(projector, plan):
    # N2 from t = 0 while the pre-pass absorbs the initial error (the limit-aware clamp keeps its self-motion within
    # the speed bound), with a moving hold target
    config = with_fields(AdaptiveFuzzy(), {"null_task.joint2_gain": 5.0})
    null = config.null_task
    times = np.linspace(0.0, 3.0, 9)
    q_n1, _ = plan_joint_motion(projector, plan, Q0, times, config.sliding_slope, config.premise.ik_step)
    q_s, qdot_s = plan_joint_motion(projector, plan, Q0, times, config.sliding_slope, config.premise.ik_step,
                                    null.posture_gain, "N2", null.joint2_gain, null.joint2_min_abs_z,
                                    null_speed_fraction=config.speed_governor.fraction)
    np.testing.assert_array_equal(q_s[0], Q0)
    for samples in (q_n1, q_s):
        for t, q in zip(times[4:], samples[4:]):  # after the ideal motion has absorbed the initial error
            d = projector.compute(q, np.zeros(7))
            desired = plan.evaluate(t)
            assert np.linalg.norm(d.position - desired.position) < 1e-3
            assert np.linalg.norm(_quaternion_error(d.rotation, desired.rotation)[0]) < 2e-3
    # N2 (the working set) holds joint 2 once the initial error is gone; N1 does not
    assert np.all(np.abs(qdot_s[times >= 1.0, 1]) < 0.01)
    assert np.max(np.abs(q_n1[4:, 1] - q_n1[4, 1])) > 0.02
    premise = make_premise(config, projector, plan, Q0, 3.0)
    assert isinstance(premise, TrajectoryTubePremise)
    np.testing.assert_allclose(premise.q_samples, q_s)
    spread = (q_s.max(0) - q_s.min(0)) / 8
    np.testing.assert_allclose(premise.position_rules.widths, config.premise.width_scale * np.maximum(spread, 0.05))
    phis = premise.strengths(0.0, Q0, np.zeros(7))
    assert len(phis) == 5 and phis[0] is phis[3] and phis[1] is phis[2]
    time_premise = make_premise(with_fields(config, {"premise.kind": "time"}), horizon=6.0)
    np.testing.assert_allclose(time_premise.rule_base.centres[:, 0], np.linspace(0, 6, 9))
    np.testing.assert_allclose(time_premise.rule_base.widths, [config.premise.width_scale * 0.75])


# ---------------------------------------------------------------------------------------------------------
# Output and EvalTimeDerivatives against hand-computed values
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("premise_kind, null_reference, t", [
    ("trajectory_tube", "N1", 0.8), ("time", "N1", 0.8),
    # the working set's N2 (from t = 0) at three times
    ("trajectory_tube", "N2", 0.1), ("trajectory_tube", "N2", 0.4), ("trajectory_tube", "N2", 0.8),
    ("time", "N2", 1.5)])
def test_output_and_time_derivatives_equal_hand_computed_update(projector, plan, rng, premise_kind,
                                                                null_reference, t):
    config = with_fields(AdaptiveFuzzy(), {  # the paper's law (governor: below)
        "premise.kind": premise_kind, "adaptation.sigma_modification": 0.05, "robust.gain_rate": 0.7,
        "robust.dead_zone": 0.05, "robust.boundary_layer": 0.03, "robust.leakage": 0.2,
        "null_task.reference": null_reference, "initial_weights.kind": "zero", "speed_governor.fraction": 0.0})
    premise = _tube_premise(rng, 2.0) if premise_kind == "trajectory_tube" else TimePremise(3.0, 9, 2.0)
    joint2_reference = Q0[1] + 0.05
    controller = FuzzyAdaptiveController(FuzzyAdaptiveLaw(config, premise, _null_rates(projector), Q0,
                                         joint2_reference=joint2_reference))
    q, qdot = _state(rng)
    d = projector.compute(q, qdot)
    desired = _desired(plan, t, rng)
    wrench = rng.normal(size=6)
    context = _fixed_context(controller, d, desired, wrench)
    context.SetTime(t)
    layout = controller.layout
    x = rng.normal(size=layout.size)
    x[layout.robust_slice] = rng.uniform(0.0, 2.0, 7)
    controller.set_adaptive_state(context, x)
    np.testing.assert_allclose(context.get_continuous_state_vector().CopyToVector(), x / config.adaptation.state_scale,
                               rtol=1e-15)

    nu_r, nudot_r, s, K = _hand_law(projector, d, desired, wrench, config, Q0, t, joint2_reference)
    if premise_kind == "time":
        phi = _direct_strengths(premise.rule_base, t)
        phis = [phi] * 5
    else:
        phi_q = _direct_strengths(premise.position_rules, q)
        phi_x = _direct_strengths(premise.state_rules, np.concatenate([q, qdot]))
        phis = [phi_q, phi_x, phi_x, phi_q, phi_q]
    thetas, delta = layout.unpack(x)
    A, Btx, Btv, Gx, Gv = (np.einsum("ijl,l->ij", th, ph) for th, ph in zip(thetas, phis))
    u = A @ nudot_r + Btx @ nu_r[:6] + Btv[:, 0] * nu_r[6] + np.concatenate([Gx[:, 0], Gv[0]]) - K @ s
    u[:6] -= wrench
    u -= delta * np.tanh(s / config.robust.boundary_layer)
    # (the controller's Zbar_dot, Jbar_dot are forward differences, ~1e-6 relative; the hand ones central)
    np.testing.assert_allclose(controller.GetOutputPort("task_force").Eval(context), u, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(controller.GetOutputPort("sliding_vector").Eval(context), s, rtol=1e-9, atol=1e-12)

    adaptation, robust = config.adaptation, config.robust
    rho = np.asarray(adaptation.row_scale)
    gains = [adaptation.gain_A_t, adaptation.gain_B_tx, adaptation.gain_B_tv, adaptation.gain_G_x, adaptation.gain_G_v]
    regressors = [nudot_r, nu_r[:6], nu_r[6:], np.ones(1), np.ones(1)]
    expected = np.empty(layout.size)
    for spec, g, theta, ph, b, sl in zip(ESTIMATOR_SPECS, gains, thetas, phis, regressors, layout.theta_slices):
        rows = list(spec.rows)
        gamma = (g * rho[rows])[:, None, None]
        rate = -gamma * (np.einsum("i,j,l->ijl", s[rows], b, ph) + adaptation.sigma_modification * theta)
        expected[sl] = rate.ravel()
    delta_rate = robust.gain_rate * rho * np.abs(s) * (np.abs(s) > robust.dead_zone) - robust.leakage * delta
    expected[layout.robust_slice] = delta_rate
    # the continuous state is x / adaptation.state_scale: so are its derivatives
    derivatives = adaptation.state_scale * controller.EvalTimeDerivatives(context).CopyToVector()
    # The controller's Zbar_dot is a forward difference (~1e-6 relative), the hand one a central difference.
    np.testing.assert_allclose(derivatives, expected, rtol=1e-5, atol=1e-7 * np.abs(expected).max())


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_output_and_derivatives_share_one_evaluation(projector, plan, rng, backend):
    premise = _tube_premise(rng)
    controller = FuzzyAdaptiveController(FuzzyAdaptiveLaw(_zero_start(), premise,
                                                          _null_rates(projector), Q0, backend=backend))
    calls = []
    # the numpy law evaluates the premise once per evaluation, the compiled one calls its kernels once
    owner, name = (premise, "strengths") if backend == "numpy" else (controller.core.backend, "evaluate")
    original = getattr(owner, name)

    def counting(*args):
        calls.append(1)
        return original(*args)

    setattr(owner, name, counting)
    q, qdot = _state(rng)
    context = _fixed_context(controller, projector.compute(q, qdot), _desired(plan, 0.5, rng), np.zeros(6))
    controller.GetOutputPort("task_force").Eval(context)
    controller.EvalTimeDerivatives(context)
    controller.GetOutputPort("sliding_vector").Eval(context)
    assert len(calls) == 1
    context.SetContinuousState(rng.normal(size=952))
    controller.EvalTimeDerivatives(context)
    controller.GetOutputPort("task_force").Eval(context)
    assert len(calls) == 2


@pytest.mark.parametrize("config_class", [AdaptiveFuzzy, Oracle])
def test_the_null_task_names_the_joint_it_holds(config_class):
    """N2 holds joint 2 (index 1) still, what the force loop's approach bound keeps still too; the other null
    references hold none."""
    assert with_fields(config_class(), {"null_task.reference": "N2"}).held_joint == 1
    for other in ("N0", "N1", "joint_limits"):
        assert with_fields(config_class(), {"null_task.reference": other}).held_joint is None


def test_the_weights_adapt_on_the_share_of_the_torque_the_guard_leaves(projector, plan, rng):
    """The singular_blend input beta (a guard's share of the torque) scales the update laws by 1 - beta; unconnected
    it is 0, and the task force does not read it."""
    controller = FuzzyAdaptiveController(FuzzyAdaptiveLaw(_zero_start(), _tube_premise(rng),
                                                          _null_rates(projector), Q0))
    q, qdot = _state(rng)
    context = _fixed_context(controller, projector.compute(q, qdot), _desired(plan, 0.5, rng), np.zeros(6))
    context.SetContinuousState(rng.normal(size=952))
    free = controller.EvalTimeDerivatives(context).CopyToVector()
    force = controller.GetOutputPort("task_force").Eval(context).copy()
    assert np.any(free != 0)
    for beta in (0.0, 0.25, 1.0):
        controller.GetInputPort("singular_blend").FixValue(context, [beta])
        np.testing.assert_allclose(controller.EvalTimeDerivatives(context).CopyToVector(), free * (1.0 - beta),
                                   rtol=1e-14, atol=0.0)
        np.testing.assert_array_equal(controller.GetOutputPort("task_force").Eval(context), force)


def test_frozen_adaptation_has_zero_derivatives(projector, plan, rng):
    frozen = with_fields(_zero_start(), {"adaptation.enabled": False})
    controller = FuzzyAdaptiveController(FuzzyAdaptiveLaw(frozen, _tube_premise(rng), _null_rates(projector), Q0))
    q, qdot = _state(rng)
    context = _fixed_context(controller, projector.compute(q, qdot), _desired(plan, 0.5, rng), np.zeros(6))
    context.SetContinuousState(rng.normal(size=952))
    np.testing.assert_array_equal(controller.EvalTimeDerivatives(context).CopyToVector(), np.zeros(952))
    assert np.any(controller.GetOutputPort("task_force").Eval(context) != 0)


@pytest.mark.parametrize("null_reference", ["N0", "N1", "N2", "joint_limits"])
def test_oracle_output_is_the_law_with_the_exact_model(projector, plan, rng, null_reference):
    config = with_fields(Oracle(), {"null_task.reference": null_reference,
                                    "speed_governor.fraction": 0.0})  # the paper's law
    controller = OracleController(OracleLaw(config, projector, _null_rates(projector, "central"), Q0))
    q, qdot = _state(rng)
    d = projector.compute(q, qdot)
    desired = _desired(plan, 1.2, rng)
    wrench = rng.normal(size=6)
    context = _fixed_context(controller, d, desired, wrench)
    context.SetTime(1.2)  # after the N2 activation window of the working set
    m = combined_model(projector, q, qdot)
    law = controller.law
    task, null, nu_r, nudot_r, s = law.references(d, desired, 1.2)
    if null_reference == "N1":
        hand_nu_r, hand_nudot_r, hand_s, _ = _hand_law(projector, d, desired, wrench, config, Q0)
        np.testing.assert_allclose(nu_r, hand_nu_r, rtol=1e-9)
        np.testing.assert_allclose(nudot_r, hand_nudot_r, rtol=1e-6, atol=1e-9)
    if null_reference == "N0":
        assert null.v_r == 0 and null.vdot_r == 0
    if null_reference == "N2":  # s = 0 would give qdot_2 = -lambda_2 (q_2 - q_2(0))
        qdot_ideal = d.J_bar @ nu_r[:6] + d.Z * nu_r[6]
        np.testing.assert_allclose(qdot_ideal[1], -config.null_task.joint2_gain * (q[1] - Q0[1]), rtol=1e-9)
    if null_reference == "joint_limits":  # v_r = -(k / Lambda_v) Z grad H; vdot_r its rate along qdot
        plant = projector.nominal_plant
        lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()

        def v_r_at(q_):
            d_ = projector.compute(q_, qdot)
            gradient = (q_ - 0.5 * (lower + upper)) / (7 * (upper - lower) ** 2)
            return -config.null_task.joint_limit_gain / d_.Lambda_v * float(d_.Z @ gradient)

        h = 1e-6 / np.linalg.norm(qdot)
        assert null.v_r == pytest.approx(v_r_at(q), rel=1e-9)
        assert null.vdot_r == pytest.approx((v_r_at(q + h * qdot) - v_r_at(q - h * qdot)) / (2 * h), rel=1e-5)
    u = m.A_t @ nudot_r + m.B_t @ nu_r + m.G - _hand_damping(config, d) @ s
    u[:6] -= wrench
    np.testing.assert_allclose(controller.GetOutputPort("task_force").Eval(context), u, rtol=1e-9, atol=1e-9)
    assert controller.num_continuous_states() == 0


def test_the_oracle_runs_the_adaptive_law_with_the_model_as_its_one_rule(projector, plan, rng):
    """One implementation of the law: the oracle is the adaptive law's compiled evaluation with one rule that fires
    at strength 1 and holds the nominal model (its estimates are the model, no robust term); the numpy reference
    of the same law gives the same force and the same reference velocity."""
    q, qdot = _state(rng)
    d = projector.compute(q, qdot)
    desired, wrench = _desired(plan, 1.2, rng).pack(), rng.normal(size=6)
    values = {}
    for backend in ("compiled", "numpy"):
        law = OracleLaw(Oracle(), projector, _null_rates(projector), Q0, backend=backend)
        assert law.backend.name == backend
        value = AbstractValue.Make(law.new_workspace())
        law.evaluate(value, d, desired, wrench, 1.2)
        cached = value.get_value()
        values[backend] = law.backend.task_force(cached)[0].copy(), law.backend.reference_velocity(cached).copy()
        evaluation = law.law_evaluation(cached, d)
        m = combined_model(projector, q, qdot, d)
        for estimate, exact in zip(evaluation.estimates, (m.A_t, m.B_tx, m.B_tv, m.G_x, m.G_v)):
            np.testing.assert_allclose(estimate.ravel(), np.ravel(exact), rtol=1e-15, atol=1e-15)
        np.testing.assert_array_equal(evaluation.delta_hat, np.zeros(7))
    for compiled, reference in zip(values["compiled"], values["numpy"]):
        np.testing.assert_allclose(compiled, reference, rtol=1e-10, atol=1e-10)


def test_config_validation_names_the_field():
    for config, path, bad in [(AdaptiveFuzzy, "premise.kind", "grid"), (AdaptiveFuzzy, "damping.task", [1.0] * 5),
                              (AdaptiveFuzzy, "initial_weights.kind", "ones"), (Oracle, "null_task.reference", "N3"),
                              (AdaptiveFuzzy, "robust.boundary_layer", 0.0),
                              (AdaptiveFuzzy, "correction.null_motion", "fastest")]:
        with pytest.raises(ValueError, match=rf"controller\.{re.escape(path)} "):
            with_fields(config(), {path: bad}).validate()
    for bad in (0.9, float("nan"), -1.0):
        with pytest.raises(ValueError, match=r"controller\.correction\.hold_slowdown"):
            with_fields(Oracle(), {"correction.hold_slowdown": bad}).validate()
    scenario = load_scenario(FREE_SPACE, ["controller.adaptation.gain_G_x=12", "controller.premise.kind=time"])
    assert scenario.controller.adaptation.gain_G_x == 12 and scenario.controller.premise.kind == "time"
    assert load_scenario(PAPER_LITERAL).controller == paper_literal_adaptive_fuzzy()


@pytest.mark.parametrize("controller_tag", ["AdaptiveFuzzy", "Oracle"])
def test_build_diagram_wires_the_controller(controller_tag):
    scenario = load_scenario(FREE_SPACE, [f"controller=!{controller_tag} {{}}", "simulation_duration=0.01"])
    diagram, handles = build_diagram(scenario)
    assert handles.controller.get_name() == "controller"
    assert isinstance(handles.controller, FuzzyAdaptiveController if controller_tag == "AdaptiveFuzzy"
                      else OracleController)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.AdvanceTo(0.01)
    log = handles.loggers["task_force"].FindLog(simulator.get_context())
    assert log.data().shape[0] == 7 and np.all(np.isfinite(log.data()))


# ---------------------------------------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------------------------------------
def _run(path, overrides=(), duration=None, watch_state=False):
    """Builds and simulates a scenario; returns (scenario, handles, timeseries, max |controller state|)."""
    scenario = load_scenario(path, list(overrides))
    if duration is not None:
        scenario.simulation_duration = duration
    diagram, handles = build_diagram(scenario)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    peak = np.zeros(2)
    if watch_state:
        layout = handles.controller.layout

        def monitor(root):
            x = handles.controller.adaptive_state(handles.controller.GetMyContextFromRoot(root))
            peak[0] = max(peak[0], np.abs(x[:layout.num_consequents]).max())
            peak[1] = max(peak[1], np.abs(x[layout.robust_slice]).max())
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)
    simulator.AdvanceTo(scenario.simulation_duration)
    context = simulator.get_context()
    ts = {}
    for name, logger in handles.loggers.items():
        log = logger.FindLog(context)
        ts[name], ts[name + "/t"] = log.data().T.copy(), log.sample_times().copy()
    return scenario, handles, ts, peak


def _errors(ts):
    position, angle = tracking_errors(ts["task_pose"], ts["desired_task_state"])
    return ts["task_pose/t"], position, angle


def _at(times, values, t):
    return values[min(int(np.searchsorted(times, t - 1e-12)), len(times) - 1)]


def _lyapunov(handles, ts):
    """V = 1/2 s^T A_t s and -s^T K s at every logged sample (nominal model, the controller's own s)."""
    law, projector = handles.controller.law, handles.projector
    V, P = [], []
    offsets = ts["hold_offset"][:, 0] if "hold_offset" in ts else np.zeros(len(ts["state/t"]))
    for t, x, desired, offset in zip(ts["state/t"], ts["state"], ts["desired_task_state"], offsets):
        d = projector.compute(x[:7], x[7:14])
        s = law.references(d, DesiredTaskState.unpack(desired), t, offset)[4]
        V.append(0.5 * (s[:6] @ d.Lambda_x @ s[:6] + d.Lambda_v * s[6] ** 2))
        P.append(-s @ (_hand_damping(handles.controller.config, d) @ s))
    return np.array(V), np.array(P)


@pytest.mark.slow
def test_free_space_working_set_converges_within_one_second():
    """From the initial error, ||e_p|| < 1 mm and ||e_o|| < 0.01 rad by t = 1 s against the plan without its
    correction (F1's yardstick, metrics.paper_errors_at), commanded torques within the iiwa14 effort limits."""
    scenario, handles, ts, _ = _run(FREE_SPACE)
    t, e_p, e_o = _errors(ts)
    e_p0, e_o0 = paper_errors_at(handles.plan, ts["task_pose/t"], ts["task_pose"], 0.0)
    assert e_p0 > 0.01 and e_o0 > 0.3  # the initial error is there
    e_p1, e_o1 = paper_errors_at(handles.plan, ts["task_pose/t"], ts["task_pose"], 1.0)
    assert e_p1 < 1e-3, f"||e_p(1 s)|| = {e_p1} m"
    assert e_o1 < 0.01, f"||e_o(1 s)|| = {e_o1} rad"
    assert np.max(e_p[t >= 1.0]) < 1e-3 and np.max(e_o[t >= 1.0]) < 0.01
    torque_ratio = np.max(np.abs(ts["commanded_torque"]) / EFFORT_LIMITS)
    assert torque_ratio < 1.0, f"max |tau_i| / limit_i = {torque_ratio}"
    assert np.max(ts["contact_wrench"]) == 0.0  # free space


@pytest.mark.slow
def test_model_error_adaptive_beats_the_oracle_by_three():
    """Simulated payload +2 kg and link masses x1.2 (nominal model unchanged): RMS ||e_p|| over the
    last second before contact, adaptive vs oracle (wrong nominal model) vs adaptation frozen."""
    rms = {}
    for name, extra in [("adaptive", []), ("oracle", ["controller=!Oracle {}"]),
                        ("frozen", ["controller.adaptation.enabled=false"])]:
        _, _, ts, _ = _run(FREE_SPACE, MODEL_ERROR + extra)
        t, e_p, _ = _errors(ts)
        last = (t >= 2.0) & (t <= 3.0)
        rms[name] = float(np.sqrt(np.mean(e_p[last] ** 2)))
    print(f"RMS ||e_p|| over [2, 3] s under model error: {rms}")
    assert rms["oracle"] >= 3.0 * rms["adaptive"], rms
    assert rms["frozen"] > rms["adaptive"], rms


@pytest.mark.slow
def test_paper_literal_gain_set_runs_and_does_not_converge_in_orientation():
    """D3: the literal set (k_d,rot = 1e-4, U[0,1] consequents) runs to the contact time; its
    orientation error does not reach the paper's 0.01 rad (measured values in the issue note)."""
    _, _, ts, _ = _run(PAPER_LITERAL)
    t, e_p, e_o = _errors(ts)
    assert t[-1] == pytest.approx(3.0)
    print(f"literal set: e_p(1 s) = {_at(t, e_p, 1.0)} m, e_o(1 s) = {_at(t, e_o, 1.0)} rad, "
          f"e_o(3 s) = {e_o[-1]} rad, max torque ratio {np.max(np.abs(ts['commanded_torque']) / EFFORT_LIMITS)}")
    assert np.all(np.isfinite(ts["state"]))
    assert _at(t, e_o, 1.0) > 0.01 and e_o[-1] > 0.01


def test_d1_oracle_lyapunov_function_decreases_at_the_rate_s_k_s():
    """D1: exact model, no robust term, continuous control (error-controlled RK3): V = 1/2 s^T A_t s is
    non-increasing and dV/dt = -s^T K s within 1 %."""
    overrides = ["controller=!Oracle {}", "controller.sliding_slope=[25,25,45,30,140,40]",
                 "controller.damping.task=[80,80,80,0.05,0.05,0.05]", "controller.damping.null_space=25",
                 "output.log_period=0.001",
                 # the theorem's law alone (the governor's scale and the guard's torques are outside it)
                 "controller.speed_governor.fraction=0", "singularity_guard.enabled=false",
                 "trajectory.initial_error_correction=step",  # s(0) = Lambda e(0): V(0) > 0
                 # N1 (N2 from t = 0 would ask v_r ~ -9 of the step and saturate the torque)
                 "controller.null_task.reference=N1"]
    _, handles, ts, _ = _run(FREE_SPACE, overrides, duration=1.0)
    V, P = _lyapunov(handles, ts)
    t = ts["state/t"]
    # judged while V is above round-off (with the damping rate floor V falls 15 orders of magnitude within 1 s)
    n = int(np.argmax(V < 1e-9 * V[0])) if np.any(V < 1e-9 * V[0]) else len(V)
    assert n > 50
    V, P, t = V[:n], P[:n], t[:n]
    assert np.all(V[1:] <= V[:-1] * (1 + 1e-6))
    dV = (V[2:] - V[:-2]) / (t[2:] - t[:-2])
    np.testing.assert_allclose(dV, P[1:-1], rtol=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("rotational_damping", [0.5, 0.05, 1e-4])
def test_d2_oracle_full_scenario(rotational_damping):
    """D2: oracle with the paper's Lambda, k_d,trans = 80, k_n = 25 over the full scenario (contact, force loop).

    The note's k_d,rot = 0.05 was sized for the LWR's placeholder wrist (rotational task inertia ~0.01-0.05
    kg m^2); the iiwa14's is ~0.1-0.3 kg m^2 along the plan, so it needs ~10x: with 0.5, V falls by more than
    two orders of magnitude and ||e_p(6 s)|| < 0.5 mm, ||e_o(6 s)|| < 0.02 rad (measured: V/500, 0.04 mm,
    0.002 rad). With 0.05 and the literal 1e-4 the orientation error has not converged at 6 s (measured 0.34 and
    0.58 rad). The paper's constant K (no damping rate floor) and its initial error as a step (no planned
    correction), so that V(0) > 0."""
    kr = rotational_damping
    overrides = ["controller=!Oracle {}", "controller.sliding_slope=[25,25,45,30,140,40]",
                 f"controller.damping.task=[80,80,80,{kr},{kr},{kr}]", "controller.damping.null_space=25",
                 "controller.null_task.reference=N1",  # the note's D2 setting (measured numbers above)
                 "trajectory.initial_error_correction=step",  # s(0) = Lambda e(0): V(0) > 0
                 "controller.damping.rate_floor=0"]  # the paper's constant K (no rate floor)
    _, handles, ts, _ = _run(FIG3, overrides)
    t, e_p, e_o = _errors(ts)
    V, _ = _lyapunov(handles, {k: ts[k][[0, -1]] for k in ("state", "state/t", "desired_task_state")})
    print(f"k_d,rot = {kr}: V(0) = {V[0]}, V(6) = {V[1]}, e_p(6) = {e_p[-1]} m, e_o(6) = {e_o[-1]} rad")
    if kr == 0.5:
        assert V[1] < 1e-2 * V[0]
        assert e_p[-1] < 5e-4 and e_o[-1] < 0.02
    else:
        assert e_o[-1] > 0.3 and V[1] > 0.5 * V[0]  # the orientation error not converged, V not decreased


def _zoh_oracle_run(null_scaling, null_damping, duration=0.3):
    """Oracle at a 1 kHz zero-order hold on the nominal arm (free space, plant clamps at the effort limits).

    Returns (max |s_v| overall, max |s_v| over the last 0.1 s) of the null row."""
    scenario = load_scenario(FREE_SPACE, [f"projector.null_scaling={null_scaling}"])
    config = with_fields(Oracle(), {"sliding_slope": [25.0, 25.0, 45.0, 30.0, 140.0, 40.0],
                                    "damping.task": [80.0, 80.0, 80.0, 0.05, 0.05, 0.05],
                                    "damping.null_space": null_damping, "null_task.reference": "N1"})
    builder = DiagramBuilder()
    projector = builder.AddSystem(TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, null_scaling))
    plan = nominal_plan_for(scenario, projector.nominal_plant, Q0)
    sim = add_simulation_plant(builder, scenario.plant, scenario.robot, scenario.surface,
                               np.array([0.25, 0.16, 1.09]))
    sim.plant.SetDefaultPositions(sim.arm, Q0)
    rates = NullSpaceRates(projector.nominal_plant, TOOL_FRAME, null_scaling)
    oracle = builder.AddSystem(OracleController(OracleLaw(config, projector, rates, Q0)))
    source = builder.AddSystem(NominalTrajectorySource(plan))
    hold = builder.AddSystem(ZeroOrderHold(1e-3, 7))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    builder.Connect(sim.plant.get_state_output_port(sim.arm), projector.GetInputPort("estimated_state"))
    builder.Connect(projector.GetOutputPort("kinematics"), oracle.GetInputPort("kinematics"))
    builder.Connect(source.get_output_port(), oracle.GetInputPort("desired_task_state"))
    builder.Connect(zero.get_output_port(), oracle.GetInputPort("contact_wrench"))
    builder.Connect(oracle.GetOutputPort("task_force"), hold.get_input_port())
    builder.Connect(hold.get_output_port(), projector.GetInputPort("task_force"))
    builder.Connect(projector.GetOutputPort("generalized_force"), sim.plant.get_actuation_input_port(sim.arm))
    logger = LogVectorOutput(oracle.GetOutputPort("sliding_vector"), builder, 1e-3)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.AdvanceTo(duration)
    log = logger.FindLog(simulator.get_context())
    s_v, t = np.abs(log.data()[6]), log.sample_times()
    return float(s_v.max()), float(s_v[t >= duration - 0.1].max())


def test_d3_null_row_bandwidth_under_a_1khz_zero_order_hold():
    """D2/D3 of the note: at a 1 kHz zero-order hold the null row's discrete pole is 1 - T k_n / Lambda_v.

    On the iiwa14 the unit-norm Z gives Lambda_v = 0.025 at q(0) (the note's LWR: 0.01), rising to 0.24 along the
    plan, so the note's k_n = 25 (T k_n / Lambda_v = 1 at q(0)) stays inside the bound 2 and is stable. With
    k_n = 2.5 Lambda_v(q0) / T the unit-norm Z null row blows up near q(0) (bounded only by the plant's torque
    clamp and by the arm leaving q(0), where Lambda_v grows), while the mass-normalised Z (Lambda_v = 1,
    T k_n = 0.06) with the same k_n stays quiet."""
    lambda_v_unit = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, "unit").compute(Q0, np.zeros(7)).Lambda_v
    k_unstable = 2.5 * lambda_v_unit / 1e-3
    unit = _zoh_oracle_run("unit", k_unstable)
    mass = _zoh_oracle_run("mass", k_unstable)
    unit_25 = _zoh_oracle_run("unit", 25.0)
    print(f"Lambda_v(q0), unit Z: {lambda_v_unit}; k_n = {k_unstable}: max |s_v| (all, last 0.1 s) unit {unit}, "
          f"mass {mass}; unit Z with k_n = 25: {unit_25}")
    assert unit[0] > 1.0 and unit[0] > 20 * mass[0]
    assert mass[0] < 0.1 and mass[1] < 0.05
    assert unit_25[0] < 0.1


@pytest.mark.slow
def test_d4_adaptive_full_scenario_bounded_within_effort_limits():
    """D4: the adaptive controller (default options) over the full 6 s scenario with contact and force loop:
    Theta, delta_hat and tau stay bounded, max |tau_i| within the iiwa14 effort limits."""
    scenario, handles, ts, peak = _run(FIG3, watch_state=True)
    torque_ratio = np.max(np.abs(ts["commanded_torque"]) / EFFORT_LIMITS)
    t, e_p, e_o = _errors(ts)
    force = -ts["contact_wrench"][:, :3] @ handles.surface_normal
    print(f"max |Theta| = {peak[0]}, max delta_hat = {peak[1]}, torque ratio {torque_ratio}, "
          f"e_p(6) = {e_p[-1]}, e_o(6) = {e_o[-1]}, f(6) = {force[-1]}")
    assert np.isfinite(peak).all() and peak[0] < 1e4 and peak[1] < 1e3
    assert torque_ratio < 1.0
    assert abs(force[-1] - scenario.force_loop.desired_force) < 0.25


@pytest.mark.slow
def test_d5_null_space_references():
    """D5: with N1 (adaptive, default options) |q_2 - q_2(0)| and |qdot_2| are reported; with N2 (oracle;
    |Z_2| >= 0.1 along the path) |qdot_2| < 0.01 rad/s after the transient (t >= 2 s: until s_x has decayed,
    qdot_2 + lambda_2 (q_2 - q_2(0)) = Jbar[2] s_x + Z_2 s_v is not small near the singularity).

    With the initial error as a step, N2 from t = 0 asks for v_r = -Jbar[2] xdot_r / Z_2 = -9.2 at t = 0 (the error's
    xdot_r); the working set removes the error by a planned correction that starts at s = 0 instead, and holds
    joint 2 from t = 0 (tests/test_paper_scenario.py checks F5 with it)."""
    results = {}
    n2_from_start = ["controller.null_task.reference=N2"]
    for name, overrides in [("N1 adaptive", ["controller.null_task.reference=N1"]),
                            ("N2 oracle", ["controller=!Oracle {}"] + n2_from_start)]:
        _, handles, ts, _ = _run(FREE_SPACE, overrides)
        t = ts["state/t"]
        q2, qdot2 = ts["state"][:, 1], ts["state"][:, 8]
        z2 = np.array([handles.projector.compute(x[:7], x[7:14]).Z[1] for x in ts["state"][::25]])
        results[name] = dict(q2_drift=float(np.max(np.abs(q2 - q2[0]))),
                             q2_final_offset=float(q2[-1] - q2[0]),
                             qdot2_max_after_1s=float(np.max(np.abs(qdot2[t >= 1.0]))),
                             qdot2_max_after_2s=float(np.max(np.abs(qdot2[t >= 2.0]))),
                             min_abs_z2=float(np.min(np.abs(z2))),
                             # N2 holds joint 2 at its target q_2(0) + offset, which yields while the planned
                             # correction moves joint 2 (adaptive_law.hold_target_rate)
                             q2_from_target=float(q2[-1] - q2[0] - ts["hold_offset"][-1, 0])
                             if "hold_offset" in ts else None)
    print(results)
    assert np.isfinite(results["N1 adaptive"]["q2_drift"])
    n2 = results["N2 oracle"]
    assert n2["min_abs_z2"] >= 0.1
    assert n2["qdot2_max_after_2s"] < 0.01
    assert abs(n2["q2_from_target"]) < 1e-3


def test_evaluation_cost_is_reported(projector, plan, rng):
    """Median wall time of one output + EvalTimeDerivatives evaluation (cache invalidated each time by
    rewriting the state), default working set with the trajectory tube. Reported, loosely bounded."""
    import time

    controller = FuzzyAdaptiveController(FuzzyAdaptiveLaw(_zero_start(), _tube_premise(rng, 3.0),
                                         _null_rates(projector), Q0))
    q, qdot = _state(rng)
    context = _fixed_context(controller, projector.compute(q, qdot), _desired(plan, 0.5, rng), np.zeros(6))
    x = rng.normal(size=952)
    port = controller.GetOutputPort("task_force")
    samples = []
    for k in range(400):
        x[0] = 1e-3 * k
        context.SetContinuousState(x)
        start = time.perf_counter()
        port.Eval(context)
        controller.EvalTimeDerivatives(context)
        samples.append(time.perf_counter() - start)
    median_us = 1e6 * float(np.median(samples[50:]))
    print(f"FuzzyAdaptiveController output + derivatives: median {median_us:.0f} us per evaluation")
    assert median_us < 2000.0


def _min_joint_limit_distance(null_reference: str) -> tuple[float, float]:
    """(min over the run and the joints of the distance to the nominal plant's limits (deg), final position
    error (m)) on the paper's descent in free space from q(0) with joint 7 at 167 deg, 8 deg from its limit."""
    scenario = load_scenario("diagrams/paper_fig3.yaml", [
        "robot.initial_joint_positions_deg=[10, 20, 30, 10, 50, 60, 167]", "force_loop.enabled=false",
        f"controller=!Oracle {{null_task: {{reference: {null_reference}}}}}", "output.record_replay=false",
        "simulation_duration=1.0"])
    from drake_afc.simulation import simulate

    result = simulate(scenario)
    plant = build_nominal_plant()
    q = result.timeseries["state"][:, :7]
    distance = np.minimum(q - plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits() - q)
    return float(np.rad2deg(distance.min())), result.metrics["position_error_final_m"]


def test_joint_limit_null_task_keeps_a_joint_away_from_its_limit():
    """With N1 (posture hold at q(0)) the task motion drives joint 7 past its +175 deg limit (the simulated arm
    has no limit stops); the joint-limit null reference keeps it inside, with the same task tracking."""
    n1_distance, n1_error = _min_joint_limit_distance("N1")
    limits_distance, limits_error = _min_joint_limit_distance("joint_limits")
    assert n1_distance < 0  # N1 crosses the limit
    assert limits_distance > 3.0 and limits_distance > n1_distance + 10.0
    assert limits_error < 1e-3 and n1_error < 1e-3  # the null task does not disturb the task
