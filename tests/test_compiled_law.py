"""The compiled hot path (drake_afc.math.compiled_law) against the numpy reference (drake_afc.math.adaptive_law & co).

Two controllers with the same config, premise and inputs, one per backend, on random states and weights.
The null references N1, N2 and joint_limits use finite-difference rates of Z, Zbar, Jbar along qdot over a
step h |qdot| = 1e-6 rad: the compiled and the numpy values at the displaced configuration agree to ~1e-13
(relative), and the difference quotient amplifies that by 1/(h |qdot|) = 1e6, i.e. to the reference's own
rounding noise in those rates. So the law is compared on the same finite-difference ends (the numpy law is
given the kernel's null-space values, :class:`_KernelNullRates`): every option at rtol 1e-10; the null-space
values themselves are compared separately, and the two complete paths at the finite-difference noise.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.value import AbstractValue

from drake_afc.math import compiled_law
from drake_afc.math.adaptive_law import (
    JOINT2,
    AdaptiveStateLayout,
    n2_numerator,
    robust_layer_weights,
    tick_boundary_layer,
    tick_joint2_min_abs_z,
)
from drake_afc.math.premises import TimePremise, TrajectoryTubePremise
from drake_afc.math.task_state import DesiredTaskState, rotation_from_quaternion_wxyz
from drake_afc.plant_builder import TOOL_FRAME, build_nominal_plant
from drake_afc.systems.fuzzy_adaptive_controller import FuzzyAdaptiveController, FuzzyAdaptiveLaw, LawValue
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, with_fields
from drake_afc.systems.null_space_rates import NullSpaceRates
from drake_afc.systems.projector import TaskNullSpaceProjector

Q0 = np.deg2rad([10.0, 20.0, 30.0, 10.0, 50.0, 60.0, 70.0])
RTOL = 1e-10


class _KernelNullRates(NullSpaceRates):
    """NullSpaceRates whose values come from compiled_law.null_space_values: the numpy law on the same
    finite-difference ends as the compiled one, so the two paths differ only by the law's own rounding."""

    def evaluate(self, q, with_jbar=False):
        J_drake, M = self.drake_jacobian_and_mass(q)
        Z, Z_bar, J_bar = np.zeros(7), np.zeros(7), np.zeros((7, 6))
        w = compiled_law.null_space_values(J_drake, M, self.null_scaling == "unit", self.singular_threshold,
                                           self.max_damping, with_jbar, Z, Z_bar, J_bar)
        assert w >= 1e-12
        return Z, Z_bar, (J_bar if with_jbar else None)


@pytest.fixture(scope="module")
def projector():
    return TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)


@pytest.fixture(scope="module")
def unit_projector():
    return TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, null_scaling="unit")


def _premise(kind, rng):
    if kind == "time":
        return TimePremise(3.0, 9, 2.0)
    q_s = Q0 + np.cumsum(0.08 * rng.normal(size=(9, 7)), axis=0)
    return TrajectoryTubePremise(q_s, 0.3 * rng.normal(size=(9, 7)), 0.05, 0.1, 2.0)


HOLD_OFFSET = 0.03  # rad: the N2 hold target's offset at every evaluation (unused where lambda_2 = 0)


def _desired(d, rng) -> np.ndarray:
    """A desired state near the measured pose, with every velocity and acceleration term nonzero."""
    quat = np.array([1.0, *(0.1 * rng.normal(size=3))])
    return DesiredTaskState(d.position + 0.02 * rng.normal(size=3), rotation_from_quaternion_wxyz(quat) @ d.rotation,
                            0.1 * rng.normal(size=3), 0.2 * rng.normal(size=3), 0.3 * rng.normal(size=3),
                            0.3 * rng.normal(size=3)).pack()


def _evaluate_sampled(law, d, desired, wrench, x, t):
    """(task_force, sliding_vector, the tick's update, evaluation, hold_offset_rate) of a sampled FuzzyAdaptiveLaw
    at the given inputs, as the sampled loop evaluates it."""
    value = LawValue(law.new_workspace())
    law.evaluate(value, d, desired, wrench, t, x, HOLD_OFFSET)
    cached = value.get_value()
    u, _ = law.backend.task_force(cached)
    nu_r = law.backend.reference_velocity(cached)
    return (u.copy(), law.backend.sliding_vector(cached).copy(), law.advance(cached, d, x, np.empty(x.size)),
            law.backend.law_evaluation(cached, x), np.array([law.law.hold_offset_rate(d, nu_r, HOLD_OFFSET)]))


def _evaluate(controller, d, desired, wrench, x, t, guard_share=0.0):
    """(task_force, sliding_vector, derivatives or the sampled update) of ``controller`` (a continuous
    FuzzyAdaptiveController, or a sampled FuzzyAdaptiveLaw) at the given inputs."""
    if isinstance(controller, FuzzyAdaptiveLaw):
        return _evaluate_sampled(controller, d, desired, wrench, x, t)
    context = controller.CreateDefaultContext()
    context.SetTime(t)
    controller.GetInputPort("kinematics").FixValue(context, AbstractValue.Make(d))
    controller.GetInputPort("desired_task_state").FixValue(context, desired)
    controller.GetInputPort("contact_wrench").FixValue(context, wrench)
    controller.GetInputPort("hold_offset").FixValue(context, [HOLD_OFFSET])
    if guard_share:  # the guard's blend: the share of the torque it commands (the weights adapt on the rest)
        controller.GetInputPort("singular_blend").FixValue(context, [guard_share])
    context.SetContinuousState(x)
    rates = controller.EvalTimeDerivatives(context).CopyToVector()
    return (controller.GetOutputPort("task_force").Eval(context).copy(),
            controller.GetOutputPort("sliding_vector").Eval(context).copy(), rates, controller.evaluate_law(context),
            controller.GetOutputPort("hold_offset_rate").Eval(context).copy())


def _pair(config, premise, projector, scheme="forward", kernel_rates=True, control_period=None, correction=None,
          control_delay=0.0):
    """(numpy controller, compiled controller) with the same config and premise (and planned correction
    timing (T_c, ramp), for correction.null_motion)."""
    rates_type = _KernelNullRates if kernel_rates else NullSpaceRates
    make = dict(null_scaling=projector.null_scaling, step=config.null_task.rate_step, scheme=scheme)
    numpy_law = FuzzyAdaptiveLaw(
        config, premise, rates_type(projector.nominal_plant, TOOL_FRAME, **make), Q0,
        joint2_reference=Q0[1] + 0.05, control_period=control_period, backend="numpy", correction=correction,
        control_delay=control_delay)
    compiled_law = FuzzyAdaptiveLaw(
        config, premise, NullSpaceRates(projector.nominal_plant, TOOL_FRAME, **make), Q0,
        joint2_reference=Q0[1] + 0.05, control_period=control_period, correction=correction,
        control_delay=control_delay)
    assert numpy_law.backend.name == "numpy" and compiled_law.backend.name == "compiled"
    if control_period is not None:  # the sampled law runs in the sampled loop: compare the laws themselves
        return numpy_law, compiled_law
    return FuzzyAdaptiveController(numpy_law), FuzzyAdaptiveController(compiled_law)


def _random_inputs(projector, rng, layout, q=None, wrench=None):
    """(decomposition, desired 19-vector, wrench, adaptive state); a random q is away from singularities."""
    while True:
        d = projector.compute(Q0 + 0.3 * rng.normal(size=7) if q is None else q, 0.5 * rng.normal(size=7))
        if q is not None or not d.is_damped:
            break
    x = rng.normal(size=layout.size)
    x[layout.robust_slice] = rng.uniform(0.0, 2.0, 7)
    return d, _desired(d, rng), rng.normal(size=6) if wrench is None else wrench, x


def _assert_same(reference, compiled, rtol=RTOL):
    np.testing.assert_allclose(compiled[4], reference[4], rtol=rtol, atol=1e-15, err_msg="hold_offset_rate")
    for name, a, b in zip(("task_force", "sliding_vector", "rates"), reference[:3], compiled[:3]):
        np.testing.assert_allclose(b, a, rtol=rtol, atol=rtol * np.max(np.abs(a)), err_msg=name)


# Every option of the controller that changes the law's arithmetic: (config overrides, premise, scheme, t)
CASES = {
    "working_set_tube": ({}, "trajectory_tube", "forward", 0.4),
    "working_set_tube_late": ({}, "trajectory_tube", "forward", 1.5),
    "working_set_tube_early": ({}, "trajectory_tube", "forward", 0.1),
    "N2_central": ({}, "trajectory_tube", "central", 0.3),
    "N2_damped_Z2_division": ({"null_task.joint2_min_abs_z": 5.0}, "time", "forward", 1.5),
    # the moving hold target (lambda_2 > 0): in the blend, clamped by the speed limits, and damped
    "N2_moving_target_blend": ({"null_task.joint2_gain": 5.0, "correction.null_motion": "speed_weighted",
                                "correction": (0.2, 0.2)}, "trajectory_tube", "forward", 0.3),
    "N2_moving_target_limited": ({"null_task.joint2_gain": 5.0, "speed_governor.fraction": 0.05}, "trajectory_tube",
                                 "central", 1.5),
    "N2_moving_target_damped": ({"null_task.joint2_gain": 5.0, "null_task.joint2_min_abs_z": 5.0}, "time",
                                "forward", 1.5),
    # the speed-weighted self-motion of a planned correction (T_c = 0.6 s, ramp 0.2 s: N2 over [0.6, 0.8] s):
    # alone, clamped by the limits, and blended into N2
    "speed_weighted_correction": ({"correction.null_motion": "speed_weighted", "correction": (0.6, 0.2)},
                                  "trajectory_tube", "forward", 0.3),
    "speed_weighted_clamped": ({"correction.null_motion": "speed_weighted", "correction": (0.6, 0.2),
                                "speed_governor.fraction": 0.05}, "time", "central", 0.3),
    "speed_weighted_blend": ({"correction.null_motion": "speed_weighted", "correction": (0.6, 0.2)},
                             "trajectory_tube", "central", 0.7),
    "N1_time_premise": ({"null_task.reference": "N1"}, "time", "forward", 0.8),
    # the reference speed governor: fully on (every random state has w < 1), and blended (0 < w < 0.05)
    "speed_governor_on": ({"speed_governor.fraction": 0.05, "speed_governor.band": [1.0, 2.0]}, "trajectory_tube",
                          "forward", 1.5),
    "speed_governor_blend": ({"speed_governor.fraction": 0.05, "speed_governor.band": [0.0, 0.05]}, "time",
                             "forward", 0.8),
    "N1_central": ({"null_task.reference": "N1"}, "trajectory_tube", "central", 0.8),
    "N1_static_posture": ({"null_task.reference": "N1", "null_task.posture_gain": [0.0] * 7}, "trajectory_tube",
                          "forward", 0.8),
    "N0": ({"null_task.reference": "N0"}, "time", "forward", 0.8),
    "joint_limits": ({"null_task.reference": "joint_limits"}, "trajectory_tube", "forward", 0.8),
    "joint_limits_central": ({"null_task.reference": "joint_limits"}, "time", "central", 0.8),
    "sigma_modification_leakage": ({"adaptation.sigma_modification": 0.05, "robust.leakage": 0.2}, "trajectory_tube",
                                   "forward", 1.5),
    "dead_zone_wide": ({"robust.dead_zone": 0.5, "robust.gain_rate": 0.7}, "trajectory_tube", "forward", 1.5),
    "robust_sat": ({"robust.shape": "sat", "robust.boundary_layer": 0.3, "robust.initial_gain": 1.0}, "time",
                   "forward", 1.5),
    "robust_sign": ({"robust.shape": "sign"}, "trajectory_tube", "forward", 1.5),
    # the guard commands 40 % of the torque: the weights adapt at 60 % of their rates
    "guard_share_partial": ({"guard_share": 0.4}, "trajectory_tube", "forward", 0.5),
    "adaptation_off": ({"adaptation.enabled": False}, "trajectory_tube", "forward", 1.5),
    "no_wrench_feedforward": ({"contact_wrench.compensate": False}, "trajectory_tube", "forward", 1.5),
    # the damping rate limit: off (constant K), and binding on most task rows (50 1/s)
    "damping_rate_limit_off": ({"damping.rate_limit": 0.0}, "trajectory_tube", "forward", 1.5),
    "damping_rate_limit_binding": ({"damping.rate_limit": 50.0}, "time", "forward", 0.8),
    # the damping rate floor on its own and with the limit
    "damping_rate_floor": ({"damping.rate_floor": 150.0}, "trajectory_tube", "forward", 1.5),
    "damping_rate_floor_without_limit": ({"damping.rate_floor": 40.0, "damping.rate_limit": 0.0}, "time", "forward",
                                         0.8),
    "weight_state_scale_one": ({"adaptation.state_scale": 1.0}, "trajectory_tube", "forward", 1.5),
    "paper_literal_gains": ({"sliding_slope": [25.0, 25.0, 45.0, 30.0, 140.0, 40.0], "adaptation.gain_G_x": 1000.0,
                             "premise.width_scale": 1.0, "robust.boundary_layer": 0.01}, "trajectory_tube", "forward",
                            0.8),
    # the remaining gains of the law and its update laws, each away from its default
    "other_gains": ({"damping.task": [30.0, 40.0, 50.0, 20.0, 25.0, 35.0], "damping.null_space": 45.0,
                     "adaptation.gain_A_t": 3.0, "adaptation.gain_B_tx": 0.5, "adaptation.gain_B_tv": 2.0,
                     "adaptation.gain_G_v": 300.0, "null_task.rate_step": 3e-6,
                     "adaptation.row_scale": [300.0, 500.0, 900.0, 80.0, 40.0, 60.0, 10.0]},
                    "trajectory_tube", "forward", 1.5),
    "joint_limit_gain": ({"null_task.reference": "joint_limits", "null_task.joint_limit_gain": 40.0}, "time",
                         "forward", 0.8),
}

# The fields of AdaptiveFuzzy that do not enter the law's arithmetic (what they build is an input of both laws),
# or are varied by every case, with why: test_every_field_of_the_law_has_a_case.
NOT_IN_THE_CASES = {
    "premise.kind": "every case names its premise ('time' or 'trajectory_tube')",
    "null_task.rate_scheme": "every case names its scheme",
    "premise.num_rules": "test_unit_null_scaling_and_a_more_rules (R = 25)",
    "correction.hold_slowdown": "chooses the planned correction (drake_afc.correction), whose timing the law gets",
    "correction.deadline": "chooses the planned correction (drake_afc.correction), whose timing the law gets",
    "contact_wrench.filter_time_constant": "the wrench filter ahead of the law (drake_afc.math.wrench_filter)",
    "premise.ik_gain": "the tube's IK pre-pass (the rule centres, an input of the law)",
    "premise.ik_step": "the tube's IK pre-pass (the rule centres, an input of the law)",
    "initial_weights.kind": "the initial adaptive state, an input of the law",
    "initial_weights.seed": "the initial adaptive state",
    "initial_weights.row_scale": "the initial adaptive state",
}


def _field_paths(config, prefix: str = "") -> set:
    """The dotted paths of every field of ``config`` inside its groups (``damping.rate_limit``, ``sliding_slope``)."""
    paths = set()
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        paths |= _field_paths(value, f"{prefix}{f.name}.") if dataclasses.is_dataclass(value) else {prefix + f.name}
    return paths


def _config(overrides=None, premise_kind: str = "trajectory_tube", scheme: str = "forward") -> AdaptiveFuzzy:
    """The working set from zero weights with ``overrides`` (dotted paths), ``premise_kind`` and ``scheme``."""
    return with_fields(AdaptiveFuzzy(), {"initial_weights.kind": "zero", "premise.kind": premise_kind,
                                         "null_task.rate_scheme": scheme, **(overrides or {})})


def test_every_field_of_the_law_has_a_case():
    """A field added to AdaptiveFuzzy fails here until a case of CASES varies it (or NOT_IN_THE_CASES says why
    none can): the numpy reference and the compiled law are then compared where it acts."""
    fields = _field_paths(AdaptiveFuzzy())
    varied = set().union(*(overrides for overrides, *_ in CASES.values()))
    missing = fields - varied - set(NOT_IN_THE_CASES)
    assert not missing, f"no case varies {sorted(missing)}"
    assert set(NOT_IN_THE_CASES) <= fields, f"stale entries: {sorted(set(NOT_IN_THE_CASES) - fields)}"


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_law_equals_the_numpy_reference(projector, case):
    overrides, premise_kind, scheme, t = CASES[case]
    rng = np.random.default_rng(sorted(CASES).index(case))
    overrides = dict(overrides)
    correction = overrides.pop("correction", None)
    guard_share = overrides.pop("guard_share", 0.0)
    config = _config(overrides, premise_kind, scheme)
    numpy_controller, compiled_controller = _pair(config, _premise(premise_kind, rng), projector, scheme,
                                                  correction=correction)
    if correction is not None:  # N2 takes over once the correction is at rest
        assert numpy_controller.law.joint2_activation == (correction[0], pytest.approx(sum(correction)))
    for _ in range(4):
        d, desired, wrench, x = _random_inputs(projector, rng, numpy_controller.layout)
        reference = _evaluate(numpy_controller, d, desired, wrench, x, t, guard_share)
        compiled = _evaluate(compiled_controller, d, desired, wrench, x, t, guard_share)
        _assert_same(reference, compiled)
        if config.adaptation.enabled:
            assert np.any(compiled[2] != 0.0)
        if guard_share:  # the rates scale with 1 - the guard's share
            alone = _evaluate(compiled_controller, d, desired, wrench, x, t)
            np.testing.assert_allclose(compiled[2], (1.0 - guard_share) * alone[2], rtol=1e-12, atol=1e-300)
        if case.startswith("N2_moving_target"):  # the target moves where the hold is blended, clamped or damped
            assert abs(compiled[4][0]) > 1e-6
        if case == "speed_governor_on":  # it acted: the joint reference sits on 0.05 of the limits
            nu_r = compiled[3].nu_r
            ratio = np.abs(d.J_bar @ nu_r[:6] + d.Z * nu_r[6]) / projector.nominal_plant.GetVelocityUpperLimits()
            np.testing.assert_allclose(np.max(ratio), 0.05, rtol=1e-9)


def test_unit_null_scaling_and_a_more_rules(unit_projector):
    rng = np.random.default_rng(5)
    config = _config({"premise.num_rules": 25}, "time")
    numpy_controller, compiled_controller = _pair(config, TimePremise(3.0, 25, 1.0), unit_projector)
    d, desired, wrench, x = _random_inputs(unit_projector, rng, numpy_controller.layout)
    _assert_same(_evaluate(numpy_controller, d, desired, wrench, x, 1.5),
                 _evaluate(compiled_controller, d, desired, wrench, x, 1.5))


def test_a_dropped_wrench_sample_drops_the_feedforward_in_both(projector):
    rng = np.random.default_rng(6)
    config = _config()
    numpy_controller, compiled_controller = _pair(config, _premise("trajectory_tube", rng), projector)
    d, desired, _, x = _random_inputs(projector, rng, numpy_controller.layout)
    wrench = np.full(6, np.nan)
    compiled = _evaluate(compiled_controller, d, desired, wrench, x, 1.5)
    _assert_same(_evaluate(numpy_controller, d, desired, wrench, x, 1.5), compiled)
    zero = _evaluate(compiled_controller, d, desired, np.zeros(6), x, 1.5)
    np.testing.assert_array_equal(compiled[0], zero[0])


def test_damped_inverse_holds_the_weights_in_both(projector):
    rng = np.random.default_rng(7)
    config = _config()
    numpy_controller, compiled_controller = _pair(config, _premise("trajectory_tube", rng), projector)
    q = np.array([0.3, 0.1, 0.2, 0.1, 0.3, 0.1, 0.0])  # manipulability 1.4e-4 < 1e-3: the inverse is damped
    d, desired, wrench, x = _random_inputs(projector, rng, numpy_controller.layout, q=q)
    assert d.is_damped
    reference = _evaluate(numpy_controller, d, desired, wrench, x, 1.5)
    compiled = _evaluate(compiled_controller, d, desired, wrench, x, 1.5)
    _assert_same(reference, compiled)
    np.testing.assert_array_equal(compiled[2], 0.0)


@pytest.mark.parametrize("period, delay", [(1e-3, 0.0), (4e-3, 0.0), (1e-3, 2e-3)])
def test_sampled_update_equals_the_numpy_reference(projector, period, delay):
    """The sampled law in both backends: the tick's damping caps and the per-row boundary layer (with robust gains
    up to 2, the layer is widened on some rows: the kernel's weights path is exercised), also designed for a loop
    delay (its margins on both sides)."""
    rng = np.random.default_rng(8)
    config = _config()
    numpy_controller, compiled_controller = _pair(config, _premise("trajectory_tube", rng), projector,
                                                  control_period=period, control_delay=delay)
    d, desired, wrench, x = _random_inputs(projector, rng, numpy_controller.layout)
    layer = tick_boundary_layer(config.robust.boundary_layer, x[numpy_controller.layout.robust_slice],
                                robust_layer_weights(d.J, d.M_inv, d.damping, d.Lambda_v, period,
                                                     numpy_controller.law.tick_design.robust))
    assert np.any(layer > config.robust.boundary_layer)
    reference = _evaluate(numpy_controller, d, desired, wrench, x, 1.5)
    compiled = _evaluate(compiled_controller, d, desired, wrench, x, 1.5)
    _assert_same(reference, compiled)
    assert np.any(compiled[2] != x)


def _where_z2_is(projector, target: float) -> np.ndarray:
    """A configuration near Q0 where the self-motion moves joint 2 at Z_2 = ``target`` (to 1e-9), by bisection along
    joint 3 (Z_2 changes sign there)."""
    def z2(angle):
        q = Q0.copy()
        q[2] = angle
        return float(projector.compute(q, np.zeros(7)).Z[JOINT2]) - target, q

    angles = np.linspace(-np.pi, np.pi, 37)
    values = [z2(a)[0] for a in angles]
    i = next(i for i in range(len(angles) - 1) if values[i] * values[i + 1] < 0.0)
    lo, hi = angles[i], angles[i + 1]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if (z2(mid)[0] < 0.0) == (values[i] < 0.0):
            lo = mid
        else:
            hi = mid
    value, q = z2(0.5 * (lo + hi))
    assert abs(value) < 1e-9
    return q


@pytest.mark.parametrize("scheme", ["forward", "central"])
def test_the_sampled_n2_damping_equals_the_numpy_reference(projector, scheme):
    """Where Z_2 is small while the task moves joint 2 (Z_2 passes zero on a start posture of the generalisation
    sample), the sampled law damps N2's division by Z_2 more than the continuous law's z
    (adaptive_law.tick_joint2_min_abs_z); both backends compute the same law."""
    rng = np.random.default_rng(11)
    config = _config({"speed_governor.fraction": 0.0}, scheme=scheme)  # no speed clamp on v_r
    period = 4e-3
    numpy_controller, compiled_controller = _pair(config, _premise("trajectory_tube", rng), projector, scheme,
                                                  control_period=period)
    d, desired, wrench, x = _random_inputs(projector, rng, numpy_controller.layout, q=_where_z2_is(projector, 0.01))
    # on the plan, the tool moving the way that drives joint 2 at 0.5 rad/s (Jbar row 2: dq_2 per [v; w])
    row = d.J_bar[JOINT2, :3]
    desired = DesiredTaskState(d.position, d.rotation, -0.5 * row / (row @ row), np.zeros(3), np.zeros(3),
                               np.zeros(3)).pack()
    reference = _evaluate(numpy_controller, d, desired, wrench, x, 1.5)
    law = numpy_controller.law
    numerator = n2_numerator(d.J_bar[JOINT2], reference[3].nu_r[:6], float(d.q[JOINT2]),
                             law.joint2_reference + HOLD_OFFSET, law.joint2_gain)
    z = tick_joint2_min_abs_z(config.null_task.joint2_min_abs_z, numerator, law.joint2_slope_along_self_motion(d),
                              period)
    assert z > 1.5 * config.null_task.joint2_min_abs_z  # the tick's bound binds here
    compiled = _evaluate(compiled_controller, d, desired, wrench, x, 1.5)
    _assert_same(reference, compiled)
    continuous = _evaluate(FuzzyAdaptiveController(FuzzyAdaptiveLaw(config, numpy_controller.premise, law.null_rates, Q0,
                                                   joint2_reference=Q0[1] + 0.05, backend="numpy")),
                           d, desired, wrench, x, 1.5)
    assert abs(continuous[3].nu_r[6] - reference[3].nu_r[6]) > 1e-3 * abs(continuous[3].nu_r[6])


def test_law_evaluation_diagnostics_agree(projector):
    rng = np.random.default_rng(9)
    numpy_controller, compiled_controller = _pair(_config(), _premise("trajectory_tube", rng), projector)
    d, desired, wrench, x = _random_inputs(projector, rng, numpy_controller.layout)
    a = _evaluate(numpy_controller, d, desired, wrench, x, 1.5)[3]
    b = _evaluate(compiled_controller, d, desired, wrench, x, 1.5)[3]
    for name in ("nu_r", "nudot_r", "s", "task_force", "state", "delta_hat"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=RTOL, atol=1e-12, err_msg=name)
    for field in ("e", "e_dot", "R_e", "xdot_r", "xddot_r", "s_x"):
        np.testing.assert_allclose(getattr(b.task, field), getattr(a.task, field), rtol=RTOL, atol=1e-14)
    assert b.task.eta == pytest.approx(a.task.eta, rel=RTOL)
    assert b.null.v_r == pytest.approx(a.null.v_r, rel=RTOL) and b.null.vdot_r == pytest.approx(a.null.vdot_r,
                                                                                               rel=RTOL)
    for phi_a, phi_b in zip(a.phis, b.phis):
        np.testing.assert_allclose(phi_b, phi_a, rtol=RTOL, atol=1e-300)
    for est_a, est_b in zip(a.estimates, b.estimates):
        np.testing.assert_allclose(est_b, est_a, rtol=RTOL, atol=1e-12)


@pytest.mark.parametrize("case", ["working_set_tube", "N1_central", "joint_limits"])
def test_the_two_complete_paths_agree_to_the_finite_difference_noise(projector, case):
    """With Drake's null-space values on both sides: equal to the rounding noise of the finite-difference
    rates (see the module docstring), far below their truncation error (~1e-6 relative)."""
    overrides, premise_kind, scheme, t = CASES[case]
    rng = np.random.default_rng(10)
    config = _config(overrides, premise_kind, scheme)
    numpy_controller, compiled_controller = _pair(config, _premise(premise_kind, rng), projector, scheme,
                                                  kernel_rates=False)
    for _ in range(4):
        d, desired, wrench, x = _random_inputs(projector, rng, numpy_controller.layout)
        reference = _evaluate(numpy_controller, d, desired, wrench, x, t)
        compiled = _evaluate(compiled_controller, d, desired, wrench, x, t)
        for a, b in zip(reference[:3], compiled[:3]):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-6 * np.max(np.abs(a)))


@pytest.mark.parametrize("null_scaling", ["mass", "unit"])
@pytest.mark.parametrize("q", [Q0, Q0 + 0.4, np.array([0.3, 0.1, 0.2, 0.1, 0.3, 0.1, 0.0])],
                         ids=["q0", "offset", "damped"])
def test_null_space_values_match_the_reference(q, null_scaling):
    rates = NullSpaceRates(build_nominal_plant(), TOOL_FRAME, null_scaling)
    Z_ref, Z_bar_ref, J_bar_ref = rates.evaluate(q, with_jbar=True)
    Z, Z_bar, J_bar = np.zeros(7), np.zeros(7), np.zeros((7, 6))
    J_drake, M = rates.drake_jacobian_and_mass(q)
    w = compiled_law.null_space_values(J_drake, M, null_scaling == "unit", 1e-3, 1e-4, True, Z, Z_bar, J_bar)
    assert w > 1e-12
    for a, b in ((Z_ref, Z), (Z_bar_ref, Z_bar), (J_bar_ref, J_bar)):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-11 * np.max(np.abs(a)))


def test_singular_configuration_uses_the_reference_svd_vector(projector):
    """At the stretched arm q = 0 the cofactor vector vanishes: the kernel says so and the controller takes the
    reference's SVD null vector (NullSpaceRates.evaluate)."""
    rates = NullSpaceRates(projector.nominal_plant, TOOL_FRAME)
    J_drake, M = rates.drake_jacobian_and_mass(np.zeros(7))
    buffers = np.zeros(7), np.zeros(7), np.zeros((7, 6))
    assert compiled_law.null_space_values(J_drake, M, False, 1e-3, 1e-4, True, *buffers) < 1e-12
    rng = np.random.default_rng(12)
    config = _config({"null_task.reference": "N1"})
    numpy_controller, compiled_controller = _pair(config, _premise("time", rng), projector, kernel_rates=False)
    # q + h qdot lands within ~1e-6 rad of q = 0: the cofactor vector there is ~1e-36
    d, desired, wrench, x = _random_inputs(projector, rng, numpy_controller.layout, q=np.full(7, 1e-12))
    _assert_same(_evaluate(numpy_controller, d, desired, wrench, x, 1.5),
                 _evaluate(compiled_controller, d, desired, wrench, x, 1.5), rtol=1e-8)


def test_non_finite_inputs_raise_as_the_reference_does(projector):
    rng = np.random.default_rng(13)
    config = _config({"null_task.reference": "N0"})
    numpy_controller, compiled_controller = _pair(config, _premise("trajectory_tube", rng), projector)
    d, desired, wrench, x = _random_inputs(projector, rng, numpy_controller.layout)
    bad_q = dataclasses.replace(d, q=np.full(7, np.nan))
    for controller in (numpy_controller, compiled_controller):
        with pytest.raises(ValueError, match="premise input u contains NaN"):
            _evaluate(controller, bad_q, desired, wrench, x, 1.5)
    x_inf = x.copy()
    x_inf[0] = np.inf
    for controller in (numpy_controller, compiled_controller):
        with pytest.raises(RuntimeError, match="non-finite task_force"):
            _evaluate(controller, d, desired, wrench, x_inf, 1.5)


def test_a_premise_the_kernels_do_not_cover_is_an_error_not_the_reference(projector):
    """One law runs: a premise other than the built-in ones is refused, not run on the numpy reference (which only
    ``backend="numpy"``, the tests' oracle, builds)."""
    class ShiftedTime(TimePremise):
        def strengths(self, t, q, qdot):
            return super().strengths(t + 0.1, q, qdot)

    config = _config(premise_kind="time")
    rates = NullSpaceRates(projector.nominal_plant, TOOL_FRAME)
    with pytest.raises(TypeError, match="kernels cover a TimePremise or a TrajectoryTubePremise.*not a ShiftedTime"):
        FuzzyAdaptiveLaw(config, ShiftedTime(3.0), rates, Q0)
    assert FuzzyAdaptiveLaw(config, ShiftedTime(3.0), rates, Q0, backend="numpy").backend.name == "numpy"
    with pytest.raises(ValueError, match="backend"):
        FuzzyAdaptiveController(FuzzyAdaptiveLaw(_config(), ShiftedTime(3.0), None, Q0, backend="fast"))


def test_a_compile_failure_is_an_error_naming_the_way_out(monkeypatch):
    def broken(*args):
        raise TypeError("no matching definition")

    monkeypatch.setattr(compiled_law, "law_step", broken)
    with pytest.raises(RuntimeError, match="compiling the controller kernel law_step failed.*no other implementation"):
        compiled_law.compile_kernels()


def test_a_failing_compile_ends_the_compile_helper(monkeypatch):
    """The helper process of a cold compile does not outlive a compile that fails (or a Ctrl-C) in this one."""
    helper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])

    def broken(*args):
        raise TypeError("no matching definition")

    monkeypatch.setattr(compiled_law, "_is_cached", lambda dispatcher: False)
    monkeypatch.setattr(compiled_law, "_start_compile_helper", lambda names: helper)
    monkeypatch.setattr(compiled_law, "_compile_law_step_callees", lambda: None)
    monkeypatch.setattr(compiled_law, "weight_rates", broken)
    try:
        with pytest.raises(RuntimeError, match="kernel weight_rates failed"):
            compiled_law.compile_kernels()
        assert helper.poll() is not None  # ended, not left running
    finally:
        helper.kill()
        helper.wait()


@pytest.mark.parametrize("helper_running, ticks", [(True, True), (False, True), (True, False)])
def test_a_cold_compile_takes_the_sampled_kernels_while_the_helper_works(monkeypatch, helper_running, ticks):
    """On a cold cache, asked for them (``ticks``: a sampled adaptive law will run), this process compiles the
    sampled law's kernels in the time it would wait for the helper (and only then: a helper already done, or a
    continuous run, leaves them to ensure_compiled_for_ticks)."""
    code = "import time; time.sleep(60)" if helper_running else "pass"
    helper = subprocess.Popen([sys.executable, "-c", code])
    if not helper_running:
        helper.wait()
    compiled = []
    compile_named = compiled_law._compile_named
    monkeypatch.setattr(compiled_law, "_is_cached", lambda dispatcher: False)
    monkeypatch.setattr(compiled_law, "_start_compile_helper", lambda names: helper)
    monkeypatch.setattr(compiled_law, "_tick_kernels_ready", False)
    monkeypatch.setattr(compiled_law, "_adapter_ready", False)
    monkeypatch.setattr(compiled_law, "_compile_named", lambda names: (compiled.extend(names), compile_named(names)))
    try:
        compiled_law.compile_kernels(ticks=ticks)
    finally:
        helper.kill()
        helper.wait()
    expected = helper_running and ticks
    assert compiled_law._tick_kernels_ready is expected
    assert set(compiled_law._TICK_KERNEL_CALLS) <= set(compiled) if expected else not (
        set(compiled_law._TICK_KERNEL_CALLS) & set(compiled))
    # the continuous force loop's kernel only for a continuous run (a sampled one never calls it)
    assert ("normal_motion_rates" in compiled) is (not ticks)
    assert compiled[-1] == "law_step"  # the helper's kernels last


def test_start_compiling_hands_its_helper_to_compile_kernels(monkeypatch):
    """On a cold cache start_compiling starts the helper at once (drake-afc run, before its imports); compile_kernels
    takes that helper over instead of starting a second one, and ends it."""
    helper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    started = []
    monkeypatch.setattr(compiled_law, "_is_cached", lambda dispatcher: False)
    monkeypatch.setattr(compiled_law, "_start_compile_helper", lambda names: started.append(names) or helper)
    monkeypatch.setattr(compiled_law, "_compile_seconds", None)
    monkeypatch.setattr(compiled_law, "_early_helper", None)
    try:
        compiled_law.start_compiling()
        compiled_law.start_compiling()  # once
        assert started == [compiled_law._HELPER_KERNELS] and helper.poll() is None
        compiled_law.compile_kernels()
        assert len(started) == 1 and helper.poll() is not None and compiled_law._early_helper is None
    finally:
        helper.kill()
        helper.wait()


def test_start_compiling_does_nothing_on_a_warm_cache(monkeypatch):
    monkeypatch.setattr(compiled_law, "_is_cached", lambda dispatcher: True)
    monkeypatch.setattr(compiled_law, "_early_helper", None)
    monkeypatch.setattr(compiled_law, "_compile_seconds", None)
    monkeypatch.setattr(compiled_law, "_start_compile_helper", lambda names: pytest.fail("no helper on a warm cache"))
    compiled_law.start_compiling()
    assert compiled_law._early_helper is None


def test_a_process_that_never_compiles_ends_the_early_helper():
    """A run that stops before compile_kernels (a bad scenario, Ctrl-C) leaves no helper compiling behind it."""
    code = (
        "import subprocess, sys\n"
        "from drake_afc.math import compiled_law\n"
        "helper = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
        "compiled_law._is_cached = lambda dispatcher: False\n"
        "compiled_law._start_compile_helper = lambda names: helper\n"
        "compiled_law.start_compiling()\n"
        "print(helper.pid)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    pid = int(done.stdout.split()[-1])
    with pytest.raises(ProcessLookupError):  # terminated and reaped at the exit
        os.kill(pid, 0)


_COLD_COMPILE = """
import json, sys
from drake_afc.math import compiled_law
compiled_law.compile_kernels()
indexed = {name: len(compiled_law._kernel(name)._cache._cache_file._load_index())
           for name in (*compiled_law._law_step_callee_signatures(), *compiled_law._KERNEL_CALLS)}
stats = compiled_law.law_step.stats
json.dump({"indexed": indexed, "law_step_loaded": sum(stats.cache_hits.values()),
           "law_step_compiled_here": sum(stats.cache_misses.values())}, sys.stdout)
"""


def test_a_cold_compile_splits_over_two_processes_and_compiles_each_kernel_once(tmp_path):
    """From an empty numba cache (the first run after an install) the helper process compiles law_step while this
    one compiles the rest, law_step's last callees with them; this process then loads law_step from the cache.
    Each kernel's cache holds one version: the callee types compile_kernels names are the ones law_step passes
    (a mismatch would add a second version, compiled by the helper)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    done = subprocess.run([sys.executable, "-c", _COLD_COMPILE], env=env, capture_output=True, text=True,
                          timeout=600, check=True)
    report = json.loads(done.stdout)
    assert report["law_step_loaded"] == 1 and report["law_step_compiled_here"] == 0, report
    assert all(count == 1 for count in report["indexed"].values()), report


_RUNS_ON_THE_COMPILED_VERSIONS = """
import json, sys
from drake_afc.math import compiled_law
from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate
compiled_law.compile_kernels()
kernels = {name: compiled_law._kernel(name) for name in compiled_law._KERNEL_CALLS + compiled_law._ADAPTER_KERNEL_CALLS}
before = {name: len(k.signatures) for name, k in kernels.items()}
for path in sys.argv[1:]:
    simulate(load_scenario(path, ["simulation_duration=0.02", "output.record_replay=false"]))
json.dump({"before": before, "after": {name: len(k.signatures) for name, k in kernels.items()}}, sys.stdout)
"""


def test_the_runs_call_the_kernels_with_the_types_compile_kernels_compiled():
    """A continuous and a 1 kHz run call every kernel with the argument types compile_kernels compiled them for: a
    new type (a read-only array where the kernel was compiled for a writable one) compiles a second version in the
    run, seconds on the first run after an install (law_step: ~3 s)."""
    done = subprocess.run([sys.executable, "-c", _RUNS_ON_THE_COMPILED_VERSIONS, "diagrams/paper_fig3.yaml", "diagrams/paper_fig3_sampled_1khz.yaml"],
                          cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["after"] == report["before"], report


@pytest.mark.parametrize("null_scaling", ["mass", "unit"])
def test_compiled_projector_equals_the_numpy_decomposition(null_scaling):
    """The projector's kernel (compiled_law.decomposition_values) against decompose(): every field, on random states,
    near the q = 0 singularity (damped inverse) and at it (|z| = 0: the kernel hands over to decompose)."""
    from drake_afc.systems.projector import TaskNullSpaceProjector

    plant = build_nominal_plant()
    compiled = TaskNullSpaceProjector(plant, TOOL_FRAME, null_scaling)
    reference = TaskNullSpaceProjector(plant, TOOL_FRAME, null_scaling, backend="numpy")
    assert compiled.backend == "compiled" and reference.backend == "numpy"
    rng = np.random.default_rng(11)
    states = [(Q0 + 0.3 * rng.normal(size=7), 0.5 * rng.normal(size=7)) for _ in range(20)]
    near = np.array([0.0, 0.05, 0.0, -0.1, 0.0, 0.05, 0.0])
    states += [(near, np.ones(7)), (np.zeros(7), np.ones(7))]
    fields = ("J", "M_inv", "Lambda_x", "J_bar", "z", "Z", "Z_bar", "task_velocity", "position", "rotation", "M",
              "bias", "gravity", "Jdot_qdot")
    for q, qdot in states:
        a, b = compiled.compute(q, qdot), reference.compute(q, qdot)
        # near the singularity Lambda_x has a condition number ~1e6: rounding grows with it
        rtol = 1e-9 if b.manipulability > 1e-3 else 1e-6
        for name in fields:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=rtol,
                                       atol=rtol * np.max(np.abs(getattr(b, name))), err_msg=name)
        for name in ("Lambda_v", "null_velocity", "manipulability", "damping"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=rtol, atol=1e-15, err_msg=name)
    assert reference.compute(near, np.ones(7)).is_damped


def test_projector_rejects_an_unknown_null_scaling_or_backend():
    from drake_afc.systems.projector import TaskNullSpaceProjector

    with pytest.raises(ValueError, match="null_scaling"):
        TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, "scaled")
    with pytest.raises(ValueError, match="backend"):
        TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, backend="cuda")


def test_the_speed_weighted_correction_changes_the_null_reference_only_before_the_hold(projector):
    """Before N2 takes over the reference is the speed-weighted self-motion (not N1), after it the same N2."""
    rng = np.random.default_rng(11)
    premise = _premise("trajectory_tube", rng)
    d, desired, wrench, x = _random_inputs(projector, rng, AdaptiveStateLayout(9))
    values = {}
    for motion in ("speed_weighted", "none"):
        config = _config({"correction.null_motion": motion, "speed_governor.fraction": 0.0})
        _, compiled = _pair(config, premise, projector, correction=(0.6, 0.2))
        values[motion] = [_evaluate(compiled, d, desired, wrench, x, t)[3].nu_r[6] for t in (0.3, 1.0)]
    a = d.J_bar @ _evaluate(compiled, d, desired, wrench, x, 0.3)[3].nu_r[:6]
    weights = 1.0 / projector.nominal_plant.GetVelocityUpperLimits() ** 2
    expected = -np.sum(weights * a * d.Z) / np.sum(weights * d.Z ** 2)
    assert values["speed_weighted"][0] == pytest.approx(expected, rel=1e-9)
    assert values["none"][0] != pytest.approx(expected, rel=1e-3)  # N2 there
    assert values["speed_weighted"][1] == pytest.approx(values["none"][1], rel=1e-12)  # N2 in both


def test_the_kernel_sources_cover_every_module_the_kernels_import():
    """A kernel's cached machine code is dropped when a file in compiled_layout.KERNEL_SOURCES changes: the list must
    name every drake_afc.math module a kernel module imports (a constant read from another is frozen into it)."""
    import ast
    from pathlib import Path

    from drake_afc.math import compiled_layout

    math_dir = Path(compiled_layout.__file__).parent
    sources = set(compiled_layout.KERNEL_SOURCES)
    for name in ("compiled_layout", "compiled_linalg", "compiled_chain", "compiled_law_step", "compiled_update",
                 "compiled_force_loop"):
        assert name in sources
        for node in ast.walk(ast.parse((math_dir / f"{name}.py").read_text())):
            if isinstance(node, ast.ImportFrom) and node.module.startswith("drake_afc.math."):
                assert node.module.split(".")[2] in sources, f"{name} imports {node.module}"


def test_stale_kernel_caches_are_dropped_when_a_source_changes(tmp_path):
    from types import SimpleNamespace

    from drake_afc.kernel_cache import drop_stale_caches

    source = tmp_path / "kernels.py"
    source.write_text("A = 1\n")
    cache = tmp_path / "cache"
    cache.mkdir()
    dispatcher = SimpleNamespace(_cache=SimpleNamespace(cache_path=str(cache)))
    files = ["compiled_x.f-1.py311.nbi", "compiled_x.f-1.py311.1.nbc", "other.g-2.py311.nbi"]
    for name in files:
        (cache / name).write_text("")
    assert drop_stale_caches(dispatcher, [source], "compiled_")  # no stamp yet: dropped
    assert sorted(p.name for p in cache.iterdir() if not p.name.endswith(".lock")) == ["compiled_.sources",
                                                                                          "other.g-2.py311.nbi"]
    (cache / files[0]).write_text("")
    assert not drop_stale_caches(dispatcher, [source], "compiled_")  # the same sources: kept
    assert (cache / files[0]).exists()
    source.write_text("A = 2\n")
    assert drop_stale_caches(dispatcher, [source], "compiled_")  # a changed source: dropped
    assert not (cache / files[0]).exists()
