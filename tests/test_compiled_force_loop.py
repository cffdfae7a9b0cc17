"""The force loop's compiled kernels (drake_afc.math.compiled_force_loop: the sampled loop's force_loop_tick, the
continuous adapter's normal_motion_rates) against their reference, TrajectoryAdaptation's methods, over the
adaptation's options and branches and over the config's fields."""

from __future__ import annotations

import dataclasses
import itertools
import math
import types
import zlib

import numpy as np
import pytest

from drake_afc.math.compiled_force_loop import (
    FORCE_LOOP_PARAMETERS,
    TICK_INACTIVE,
    TICK_STEPPED,
    TICK_STIFFNESS_INVALID,
    force_loop_tick,
    normal_motion_rates,
)
from drake_afc.math.force_loop import ForceLoopConfig, force_loop_step
from drake_afc.math.task_state import DesiredTaskState
from drake_afc.systems.trajectory_adapter import TrajectoryAdaptation

H = 1e-3  # s
LIMITS = np.array([1.48, 1.48, 1.75, 1.31, 2.27, 2.36, 2.36])  # rad/s
NORMAL = np.array([0.0, 0.6, -0.8])
SURFACE_POINT = np.array([0.5, 0.1, 0.3])
# The ForceLoopConfig fields the tick reads (the others are the estimator's): each must change some case's result
TICK_FIELDS = ("desired_force", "contact_threshold", "filter_frequency", "target_inertia", "target_damping",
               "target_stiffness", "approach_speed_fraction", "approach_ramp_time", "approach_held_joint_speed",
               "measured_depth_margin")


def _reference(adaptation, step, filter_state, activation, K_hat, wrench, nominal, d, t):
    """What the sampled loop computed per tick before the kernel: (status, desired, force_loop_state, filter
    after, activation after)."""
    x_star = adaptation.x_star(K_hat, t)
    f = adaptation.force(wrench)
    active = activation[0] > 0.5
    motion = adaptation.normal_motion(filter_state, activation, x_star, f, d, t) if active else None
    desired = adaptation.desired_task_state(nominal, motion)
    loop_state = adaptation.force_loop_state(active, filter_state, nominal, x_star, f)
    stepped = adaptation.tick(filter_state, activation, nominal, x_star, f, d, t, step, motion)
    if stepped is None:
        return TICK_INACTIVE, desired, loop_state, filter_state, activation
    return TICK_STEPPED, desired, loop_state, np.asarray(stepped[0]), np.asarray(stepped[1])


def _compiled(adaptation, step, filter_state, activation, K_hat, wrench, nominal, d, t):
    desired, loop_state = np.zeros(19), np.zeros(5)
    filter_next, activation_next = filter_state.copy(), activation.copy()
    status = force_loop_tick(t, filter_state, activation, K_hat, wrench, nominal, d.position.copy(), d.J_bar, d.Z,
                             adaptation.tick_parameters(step), desired, loop_state, filter_next, activation_next)
    return status, desired, loop_state, filter_next, activation_next


def _reference_rates(adaptation, filter_state, activation, K_hat, wrench, nominal, d, t):
    """What the continuous TrajectoryAdapter computed at a state before the kernel: (status, desired,
    force_loop_state, the filter state's derivative or None while inactive)."""
    x_star, f = adaptation.x_star(K_hat, t), adaptation.force(wrench)
    active = activation[0] > 0.5
    motion = adaptation.normal_motion(filter_state, activation, x_star, f, d, t) if active else None
    return (TICK_STEPPED if active else TICK_INACTIVE, adaptation.desired_task_state(nominal, motion),
            adaptation.force_loop_state(active, filter_state, nominal, x_star, f),
            np.asarray(motion.rates) if active else None)


def _compiled_rates(adaptation, filter_state, activation, K_hat, wrench, nominal, d, t):
    desired, loop_state, rates = np.zeros(19), np.zeros(5), np.full(4, np.nan)
    status = normal_motion_rates(t, filter_state, activation, K_hat, wrench, nominal, d.position.copy(), d.J_bar, d.Z,
                                 adaptation.tick_parameters(), desired, loop_state, rates)
    return status, desired, loop_state, rates if status == TICK_STEPPED else None


def _case(rng, *, active: bool, force: str, clipped: bool, elapsed: float, held_z: float):
    """A random tick: the filter state near the surface, a plan, the kinematics and a wrench of the kind asked."""
    nominal = DesiredTaskState(position=SURFACE_POINT + rng.normal(0.0, 0.02, 3),
                               rotation=np.diag([1.0, -1.0, -1.0]),
                               linear_velocity=rng.normal(0.0, 0.05, 3), angular_velocity=rng.normal(0.0, 0.1, 3),
                               linear_acceleration=rng.normal(0.0, 0.3, 3),
                               angular_acceleration=rng.normal(0.0, 0.3, 3)).pack()
    x_e = float(NORMAL @ SURFACE_POINT)
    gap = 0.2 if clipped else 1e-4  # far from the target: the filter's speed command is clipped
    filter_state = np.array([x_e - gap + rng.normal(0.0, 1e-4), rng.normal(0.0, 0.02), rng.normal(0.0, 1e-4),
                             rng.normal(0.0, 1e-3)])
    t = 2.0 + rng.uniform(0.0, 1.0)
    activation = np.array([1.0, t - elapsed, abs(rng.normal(0.0, 0.02))]) if active else np.array([0.0, np.inf, 0.0])
    Z = rng.normal(0.0, 0.3, 7)
    Z[1] = held_z
    d = types.SimpleNamespace(J_bar=rng.normal(0.0, 0.5, (7, 6)), Z=Z,
                              position=SURFACE_POINT + NORMAL * rng.uniform(-1e-3, 4e-3) + rng.normal(0.0, 0.01, 3))
    f = {"none": 0.0, "contact": rng.uniform(1.0, 8.0), "nan": math.nan}[force]
    wrench = np.concatenate([-f * NORMAL + rng.normal(0.0, 0.01, 3), rng.normal(0.0, 0.01, 3)])
    if force == "nan":
        wrench[:] = math.nan
    return filter_state, activation, rng.uniform(100.0, 5000.0), wrench, nominal, d, t


def _adaptation(config=None, *, limits=True, held_joint=1, activation_time=3.0):
    return TrajectoryAdaptation(config or ForceLoopConfig(), NORMAL, SURFACE_POINT, activation_time,
                                velocity_limits=LIMITS if limits else None, held_joint=held_joint, min_abs_z=0.1)


def _assert_same(reference, compiled):
    status, *values = reference
    assert compiled[0] == status
    for expected, got in zip(values, compiled[1:]):
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("limits, held_joint, measured_depth", [
    (True, 1, 0.05), (True, None, 0.05), (True, 1, None), (False, None, None)])
@pytest.mark.parametrize("active, force, clipped, elapsed, held_z", [
    (True, "contact", False, 0.5, 0.4),  # active, linear filter, the ramp done
    (True, "contact", True, 0.05, 0.4),  # clipped filter during the ramp
    (True, "contact", True, 0.5, 0.03),  # N2's damped division (|Z_2| < min_abs_z)
    (True, "contact", True, 0.5, 0.0),  # no self-motion moves joint 2: the cap on its speed bounds the dive
    (True, "contact", True, 0.5, 2.0),  # a cheap hold: its bound, or moving joint 2 where that is faster
    (True, "nan", False, 0.5, 0.4),  # a dropout: the impedance driven by F_d
    (True, "none", True, 0.2, -0.5),
    (False, "none", False, 0.0, 0.4),  # inactive, no contact: nothing changes (before the activation time)
    (False, "contact", True, 0.0, 0.4),  # activation by force
    (False, "nan", False, 0.0, 0.4),
])
def test_the_compiled_tick_computes_what_the_adaptation_computes(limits, held_joint, measured_depth, active, force,
                                                                 clipped, elapsed, held_z):
    config = dataclasses.replace(ForceLoopConfig(), measured_depth_margin=measured_depth)
    adaptation, step = _adaptation(config, limits=limits, held_joint=held_joint), force_loop_step(config, H)
    rng = np.random.default_rng(zlib.crc32(repr((limits, held_joint, measured_depth, active, force, clipped)).encode()))
    for _ in range(20):
        case = _case(rng, active=active, force=force, clipped=clipped, elapsed=elapsed, held_z=held_z)
        _assert_same(_reference(adaptation, step, *case), _compiled(adaptation, step, *case))


@pytest.mark.parametrize("limits, held_joint, measured_depth", [
    (True, 1, 0.05), (True, None, None), (False, None, None)])
@pytest.mark.parametrize("active, force, clipped, elapsed, held_z", [
    (True, "contact", False, 0.5, 0.4), (True, "contact", True, 0.05, 0.03), (True, "contact", True, 0.5, 0.0),
    (True, "nan", True, 0.5, 0.4),
    (False, "contact", False, 0.0, 0.4), (False, "nan", False, 0.0, 0.4)])
def test_the_continuous_kernel_computes_what_the_adapter_computes(limits, held_joint, measured_depth, active, force,
                                                                  clipped, elapsed, held_z):
    config = dataclasses.replace(ForceLoopConfig(), measured_depth_margin=measured_depth)
    adaptation = _adaptation(config, limits=limits, held_joint=held_joint)
    rng = np.random.default_rng(zlib.crc32(repr((limits, held_joint, active, force, clipped, held_z)).encode()))
    for _ in range(20):
        case = _case(rng, active=active, force=force, clipped=clipped, elapsed=elapsed, held_z=held_z)
        reference, compiled = _reference_rates(adaptation, *case), _compiled_rates(adaptation, *case)
        assert compiled[0] == reference[0]
        for expected, got in zip(reference[1:], compiled[1:]):
            if expected is None:
                assert got is None
            else:
                np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


def test_the_activation_by_time_and_its_tolerance():
    adaptation, step = _adaptation(activation_time=2.5), force_loop_step(ForceLoopConfig(), H)
    rng = np.random.default_rng(7)
    case = list(_case(rng, active=False, force="none", clipped=False, elapsed=0.0, held_z=0.4))
    for t, status in ((2.4, TICK_INACTIVE), (2.5 - 1e-12, TICK_STEPPED), (2.6, TICK_STEPPED)):
        case[-1] = t
        reference = _reference(adaptation, step, *case)
        assert reference[0] == status
        _assert_same(reference, _compiled(adaptation, step, *case))


def test_an_invalid_estimate_is_reported_not_used():
    adaptation, step = _adaptation(), force_loop_step(ForceLoopConfig(), H)
    case = list(_case(np.random.default_rng(3), active=True, force="contact", clipped=False, elapsed=0.5, held_z=0.4))
    for K_hat in (0.0, -1.0, math.nan, math.inf):
        case[2] = K_hat
        with pytest.raises(RuntimeError, match="stiffness_estimate"):
            adaptation.x_star(K_hat, 1.0)
        assert _compiled(adaptation, step, *case)[0] == TICK_STIFFNESS_INVALID
        assert _compiled_rates(adaptation, *case)[0] == TICK_STIFFNESS_INVALID


@pytest.mark.parametrize("field", TICK_FIELDS)
def test_each_field_the_tick_reads_has_a_case(field):
    """Changing the field changes the tick's result on these cases, and both kernels follow the reference."""
    base = ForceLoopConfig()
    # a threshold within the cases' contact forces (1-8 N), a fraction within (0, 1], the others 1.7 times theirs
    value = {"contact_threshold": 4.0, "approach_speed_fraction": 0.4}.get(field, getattr(base, field) * 1.7)
    changed = dataclasses.replace(base, **{field: value})
    rng = np.random.default_rng(11)
    held_z = 0.0 if field == "approach_held_joint_speed" else 0.4  # (the cap binds where Z_2 cannot hold joint 2)
    cases = [_case(rng, active=active, force="contact", clipped=clipped, elapsed=elapsed, held_z=held_z)
             for active, clipped, elapsed in itertools.product((True, False), (True, False), (0.02, 0.5))]
    moved = False
    for case in cases:
        results = []
        for config in (base, changed):
            adaptation, step = _adaptation(config), force_loop_step(config, H)
            reference, compiled = _reference(adaptation, step, *case), _compiled(adaptation, step, *case)
            _assert_same(reference, compiled)
            continuous, compiled_rates = _reference_rates(adaptation, *case), _compiled_rates(adaptation, *case)
            if continuous[0] == TICK_STEPPED:  # the continuous kernel's rates too
                np.testing.assert_allclose(compiled_rates[3], continuous[3], rtol=1e-12, atol=1e-15)
            results.append(np.concatenate([np.ravel(value) for value in compiled[1:]]))
        moved |= not np.array_equal(*results)
    assert moved, f"no case depends on force_loop.{field}"


def test_the_record_holds_the_adaptations_values():
    adaptation = _adaptation(held_joint=None)
    step = force_loop_step(adaptation.config, H)
    record = adaptation.tick_parameters(step)[0]
    assert record.dtype == FORCE_LOOP_PARAMETERS and record["held_joint"] == -1
    np.testing.assert_array_equal(record["normal"], NORMAL)
    np.testing.assert_array_equal(record["velocity_limits"], LIMITS)
    np.testing.assert_array_equal(record["impedance"][:, :2], step.impedance[0])
    np.testing.assert_array_equal(record["filter_clipped"][:, 2], step.filter_clipped[1][:, 0])
    assert record["x_e"] == adaptation.x_e and record["measures_depth"] == adaptation.measures_depth



def test_a_failed_compile_names_the_kernel_and_offers_no_other_implementation():
    from drake_afc.math import compiled_law

    for name in ("force_loop_tick", "law_step"):
        with pytest.raises(RuntimeError, match=f"{name} failed .*no other implementation"):
            with compiled_law._naming_failures(name):
                raise TypeError("a typing error")
