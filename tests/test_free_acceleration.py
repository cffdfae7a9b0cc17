"""The bound of the nominal model's free joint acceleration |M^-1 (C qdot + g)| (drake_afc.math.free_acceleration)."""

from __future__ import annotations

import numpy as np
import pytest

from drake_afc.dynamics_bounds import free_acceleration_bound
from drake_afc.math.free_acceleration import free_acceleration_limit
from drake_afc.plant_builder import build_nominal_plant


@pytest.fixture(scope="module")
def plant():
    return build_nominal_plant()


def test_the_model_constants_are_the_moving_bodies(plant):
    bound = free_acceleration_bound(plant)
    # iiwa links 1-7 and the probe (link 0 is welded to the world); each path holds the joints up to the body's own
    assert bound.paths.shape == (8, 7) and bound.gravity_term == pytest.approx(9.81 ** 2 * 25.76)
    np.testing.assert_array_equal(bound.paths.sum(axis=1), [1, 2, 3, 4, 5, 6, 7, 7])
    reach = bound.cross_term / 4.0 / 9.81 / np.array(
        [5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2, 0.15])  # R_j grows outward: each path holds the last one's
    assert np.all(np.diff(reach) > 0.0)


@pytest.mark.parametrize("speed_scale, tightest", [(0.0, 0.5), (0.5, 0.25), (1.0, 0.25), (3.0, 0.05)])
def test_the_bound_holds_at_random_states(plant, speed_scale, tightest):
    """|M^-1 (C qdot + g)|_i <= the bound at any q and qdot (up to ``speed_scale`` x the limits), measured against
    Drake's own terms; and it is not vacuous: the largest ratio over the draws is above ``tightest`` (the
    velocity products' bound, for any direction of qdot, is the looser part)."""
    bound, context = free_acceleration_bound(plant), plant.CreateDefaultContext()
    rng = np.random.default_rng(int(10 * speed_scale))
    limits = plant.GetVelocityUpperLimits()
    worst = 0.0
    for _ in range(300):
        qdot = rng.uniform(-1.0, 1.0, 7) * limits * speed_scale
        plant.SetPositions(context, rng.uniform(-np.pi, np.pi, 7))
        plant.SetVelocities(context, qdot)
        M_inv = np.linalg.inv(plant.CalcMassMatrix(context))
        free = M_inv @ (plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context))
        ratio = np.abs(free) / free_acceleration_limit(bound, M_inv, qdot)
        assert np.all(ratio <= 1.0)
        worst = max(worst, ratio.max())
    assert worst > tightest


def test_the_compiled_pre_check_decides_as_the_bound_does(plant):
    """compiled_law.barrier_leaves_torque (the speed barrier's pre-check) is the numpy formula
    |M^-1 tau| + free_acceleration_limit <= rate (bound - |qdot|) with its 1e-9 margin: the same decision at random
    states, torques and speeds on both sides of the bound (both outcomes drawn)."""
    from drake_afc.math import compiled_law

    bound, context = free_acceleration_bound(plant), plant.CreateDefaultContext()
    rng = np.random.default_rng(7)
    limits = 0.95 * plant.GetVelocityUpperLimits()
    decisions = []
    for _ in range(400):
        qdot = rng.uniform(-1.0, 1.0, 7) * limits * rng.uniform(0.0, 0.6)
        plant.SetPositions(context, rng.uniform(-np.pi, np.pi, 7))
        M_inv = np.linalg.inv(plant.CalcMassMatrix(context))
        tau, rate = rng.normal(0.0, rng.uniform(0.01, 5.0), 7), rng.uniform(100.0, 20000.0)
        expected = bool(np.all((1.0 + 1e-9) * (np.abs(M_inv @ tau) + free_acceleration_limit(bound, M_inv, qdot))
                               <= rate * (limits - np.abs(qdot))))
        assert compiled_law.barrier_leaves_torque(M_inv, tau, qdot, limits, rate, *bound) == expected
        decisions.append(expected)
    assert 0.1 < np.mean(decisions) < 0.9


def test_the_compiled_second_check_keeps_only_what_the_clip_keeps(plant):
    """compiled_law.barrier_keeps_acceleration (the speed barrier's check with the model terms): where it says the
    acceleration is inside, numpy's clip of qddot = M^-1 (tau - C qdot - g) changes nothing; it says so for the
    states well inside, and not for those the clip cuts or that lie within its margin of a bound."""
    from drake_afc.math import compiled_law

    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(11)
    limits = 0.95 * plant.GetVelocityUpperLimits()
    kept, cut_seen = 0, 0
    for _ in range(400):
        q, qdot = rng.uniform(-np.pi, np.pi, 7), rng.uniform(-1.0, 1.0, 7) * limits * rng.uniform(0.0, 0.8)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, qdot)
        M_inv = np.linalg.inv(plant.CalcMassMatrix(context))
        bias, gravity = plant.CalcBiasTerm(context), -plant.CalcGravityGeneralizedForces(context)
        tau, rate = gravity + rng.normal(0.0, rng.uniform(0.01, 20.0), 7), rng.uniform(10.0, 2000.0)
        qddot = M_inv @ (tau - bias - gravity)
        low, high = -rate * (limits + qdot), rate * (limits - qdot)
        clip_keeps = np.array_equal(np.clip(qddot, low, high), qddot)
        decision = compiled_law.barrier_keeps_acceleration(M_inv, tau, bias, gravity, qdot, limits, rate)
        if decision:
            assert clip_keeps
            kept += 1
        else:
            # not inside by its margin: cut by the clip, or within 1e-9 of the terms' size of a bound
            size = np.abs(M_inv * (tau - bias - gravity)).sum(axis=1)
            assert not clip_keeps or np.any(np.minimum(qddot - low, high - qddot) <= 1e-9 * size + 1e-12)
            cut_seen += not clip_keeps
        # at a bound exactly, it leaves the decision to numpy
    edge = np.full(7, 0.5)
    M_inv = np.eye(7)
    assert not compiled_law.barrier_keeps_acceleration(M_inv, edge, np.zeros(7), np.zeros(7), np.zeros(7),
                                                        np.full(7, 0.5), 1.0)
    assert not compiled_law.barrier_keeps_acceleration(M_inv, np.full(7, np.nan), np.zeros(7), np.zeros(7),
                                                        np.zeros(7), np.ones(7), 1.0)
    assert kept > 50 and cut_seen > 50
