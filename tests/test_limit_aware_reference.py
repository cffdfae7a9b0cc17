"""The limit-aware reference: the planned initial-error correction (trajectory.InitialErrorCorrection, timed by
correction.plan_initial_error_correction) and the limit-aware N2 (null_clamp.limit_null_reference and its numba
twin). Never above the limits where they can act, exact where the limits are not active."""

import numpy as np
import pytest

from drake_afc.correction import fastest_correction_time, plan_initial_error_correction
from drake_afc.scenario_plan import plan_from_initial_pose
from drake_afc.math import compiled_law, compiled_law_step
from drake_afc.math.adaptive_law import NullReference
from drake_afc.math.null_clamp import (
    LIMIT_MARGIN,
    _clamped,
    excess_speed_bound,
    least_peak_ratio,
    limit_null_reference,
)
from drake_afc.math.joint_motion import least_peak_speed_ratio
from drake_afc.math.pose_error import orientation_error
from drake_afc.math.task_state import DesiredTaskState
from drake_afc.math.trajectory import smooth_trapezoid_profile
from drake_afc.plant_builder import TOOL_FRAME, build_nominal_plant
from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate
from drake_afc.systems.nominal_trajectory_source import NominalTrajectorySource
from drake_afc.systems.projector import TaskNullSpaceProjector

Q0 = np.deg2rad([10, 20, 30, 10, 50, 60, 70])
OFFSETS = dict(position_offset=[-0.0024, -0.0113, -0.0072], rotation_offset=[-0.2363, -0.0105, 0.2043])


@pytest.fixture(scope="module")
def projector():
    return TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)


@pytest.mark.parametrize("duration, ramp", [(1.0, 0.2), (0.4, 0.2), (3.0, 0.05)])
def test_smooth_trapezoid_is_rest_to_rest_and_cruises_at_its_bound(duration, ramp):
    t = np.linspace(-0.1, duration + 0.1, 20001)
    sigma, rate, acceleration = np.array([smooth_trapezoid_profile(x, duration, ramp) for x in t]).T
    assert sigma[0] == 0.0 and sigma[-1] == 1.0 and rate[0] == rate[-1] == 0.0
    cruise = 1.0 / (duration - ramp)
    assert rate.max() == pytest.approx(cruise, rel=1e-12) and np.all(rate >= 0.0)
    assert np.all(rate <= cruise * (1 + 1e-12))
    np.testing.assert_allclose(np.gradient(sigma, t), rate, atol=1e-3 * cruise)  # the rates are the derivatives
    np.testing.assert_allclose(np.gradient(rate, t), acceleration, atol=2e-3 * cruise / ramp)
    jerk = 6.0 * cruise / ramp**2  # the smoothstep's largest second derivative is 5.77 / ramp^2
    assert np.all(np.abs(np.diff(acceleration)) <= jerk * (t[1] - t[0]))  # no jumps: C2


def _plans(projector, fraction=0.8, ramp=0.2):
    plan = plan_from_initial_pose(projector, Q0, [0, 0, -1], 0.1, 3.0, **OFFSETS)
    return plan, plan_initial_error_correction(projector, plan, Q0, fraction, ramp)


def test_the_correction_starts_at_the_robot_and_ends_on_the_plan(projector):
    plan, corrected = _plans(projector)
    d = projector.compute(Q0, np.zeros(7))
    start = corrected.evaluate(0.0)
    np.testing.assert_allclose(start.position, d.position, atol=1e-12)
    assert np.linalg.norm(orientation_error(d.rotation, start.rotation)[0]) < 1e-12  # e(0) = 0
    assert np.all(start.twist == 0.0)
    T = corrected.correction.duration
    for t in (T, T + 0.5, 2.9):
        a, b = corrected.evaluate(t), plan.evaluate(t)
        np.testing.assert_allclose(a.position, b.position, atol=1e-12)
        np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)
    # the desired twist is the derivative of the desired pose
    h, t = 1e-5, 0.3 * T
    lo, hi, mid = corrected.evaluate(t - h), corrected.evaluate(t + h), corrected.evaluate(t)
    np.testing.assert_allclose((hi.position - lo.position) / (2 * h), mid.linear_velocity, rtol=1e-6, atol=1e-9)
    R_dot = (hi.rotation - lo.rotation) / (2 * h)
    w = R_dot @ mid.rotation.T
    np.testing.assert_allclose([w[2, 1], w[0, 2], w[1, 0]], mid.angular_velocity, rtol=1e-5, atol=1e-8)
    # and the trajectory source plays it (to round-off)
    source = NominalTrajectorySource(corrected)
    context = source.CreateDefaultContext()
    context.SetTime(t)
    played = DesiredTaskState.unpack(source.GetOutputPort("desired_task_state").Eval(context))
    np.testing.assert_allclose(played.position, mid.position, rtol=0, atol=1e-14)
    np.testing.assert_allclose(played.rotation, mid.rotation, rtol=0, atol=1e-10)
    np.testing.assert_allclose(played.twist, mid.twist, rtol=0, atol=1e-12)


@pytest.mark.parametrize("fraction", [0.5, 0.8, 1.0])
def test_the_correction_asks_at_most_its_fraction_of_the_speed_limits(projector, fraction):
    """Walked with the kinematics (qdot = Jbar xdot_d, the minimum-inertia motion) the correction's joint speeds
    stay within the fraction of the limits, and use most of it (the sizing takes the path's steepest point, which
    the cruise need not cross: measured 0.67-0.78 of the fraction here)."""
    plan = plan_from_initial_pose(projector, Q0, [0, 0, -1], 0.0, 3.0, **OFFSETS)  # no descent: the correction alone
    corrected = plan_initial_error_correction(projector, plan, Q0, fraction, 0.2)
    limits = projector.nominal_plant.GetVelocityUpperLimits()
    q, h, peak = Q0.copy(), 1e-3, 0.0
    for t in np.arange(0.0, corrected.correction.duration, h):
        d = projector.compute(q, np.zeros(7))
        qdot = d.J_bar @ corrected.evaluate(t + 0.5 * h).twist
        peak = max(peak, float(np.max(np.abs(qdot) / limits)))
        q = q + h * qdot
    assert peak <= fraction * (1 + 0.02)
    assert peak >= fraction * 0.6
    # twice the speed, (about) half the time
    slower = plan_initial_error_correction(projector, plan, Q0, fraction / 2, 0.2)
    assert slower.correction.duration - 0.2 == pytest.approx(2 * (corrected.correction.duration - 0.2), rel=1e-9)


def test_no_initial_error_no_correction(projector):
    plan = plan_from_initial_pose(projector, Q0, [0, 0, -1], 0.1, 3.0)
    assert plan_initial_error_correction(projector, plan, Q0) is plan


def _random_case(rng):
    return (rng.normal(size=7), rng.normal(size=7), rng.normal(size=7), rng.normal(size=7),
            rng.uniform(0.5, 2.5, 7))


def _within_rule(null, a, Z, limits):
    """v_r clamped into the joints' intervals |a_i + Z_i v| <= B_i (the rule beyond r_min = 1 + margin): B_i = L_i
    for a joint whose task part is within its limit, 2 |a_i| - L_i for one beyond (no faster than its excess)."""
    keep = np.abs(Z) >= 1e-9
    bound = np.where(np.abs(a) <= limits, limits, 2.0 * np.abs(a) - limits)[keep]
    ends = np.sort(np.stack([(-bound - a[keep]) / Z[keep], (bound - a[keep]) / Z[keep]]), axis=0)
    return float(np.clip(null.v_r, np.max(ends[0], initial=-np.inf), np.min(ends[1], initial=np.inf)))


def test_the_clamped_null_reference_keeps_every_joint_within_the_limits_where_a_self_motion_can():
    rng = np.random.default_rng(3)
    clamped = beyond = blended = 0
    for _ in range(3000):
        a, a_dot, Z, Z_dot, limits = _random_case(rng)
        a *= rng.uniform(0.3, 1.5)  # task parts within and beyond the limits
        null = NullReference(float(rng.normal(scale=3.0)), float(rng.normal()))
        out = limit_null_reference(null, a, a_dot, Z, Z_dot, limits)
        qdot = a + Z * out.v_r
        least = least_peak_speed_ratio(a, Z, limits)[0]
        if least <= 1.0:
            assert np.all(np.abs(qdot) <= limits * (1 + 1e-12))  # every joint, also one whose task part exceeds
            if np.all(np.abs(a + Z * null.v_r) <= limits):
                assert out[:2] == null and not out.bounded  # exact where no bound is active
            else:
                clamped += 1
                assert out.bounded
                # on the bound of the joint that binds: |qdot_i| = L_i, and vdot_r is that bound's rate
                binding = np.argmin(limits - np.abs(qdot))
                assert abs(qdot[binding]) == pytest.approx(limits[binding], rel=1e-9)
                rate = -(a_dot[binding] + out.v_r * Z_dot[binding]) / Z[binding]
                assert out.vdot_r == pytest.approx(rate, rel=1e-9, abs=1e-12)
        elif least >= 1.0 + LIMIT_MARGIN:
            # no self-motion helps enough: the joints within their limit stay there, those beyond are left no
            # faster than their excess (the governor scales the rest)
            beyond += 1
            assert out.v_r == pytest.approx(_within_rule(null, a, Z, limits), rel=1e-12, abs=1e-12)
            within = np.abs(a) <= limits
            assert np.all(np.abs(qdot[within]) <= limits[within] * (1 + 1e-12))
            excess = ~within
            assert np.all(np.abs(qdot[excess]) <= (2.0 * np.abs(a) - limits)[excess] * (1 + 1e-12))
        else:  # between the two: from the every-joint clamp (opened to 2 r_min - 1) to the governor's rule
            blended += 1
            every = _clamped(null, a, a_dot, Z, Z_dot, limits, 2.0 * least - 1.0, 0.0, every_joint=True).v_r
            within = _within_rule(null, a, Z, limits)
            assert min(every, within) - 1e-12 <= out.v_r <= max(every, within) + 1e-12
    assert clamped > 300 and beyond > 300 and blended > 10


def test_in_the_blend_band_a_reference_no_bound_reaches_is_not_marked_clamped():
    """The flag, not the result's identity or value, says whether a bound is active: inside the blend band (1 < r_min
    < 1 + margin) a v_r that lies within both rules' intervals comes back with its value and ``bounded`` False (the
    law then adds N2's moving-target term, as the compiled law does), one beyond them with ``bounded`` True."""
    rng = np.random.default_rng(11)
    free = held = 0
    for _ in range(4000):
        a, a_dot, Z, Z_dot, limits = _random_case(rng)
        least = least_peak_speed_ratio(a, Z, limits)[0]
        a *= rng.uniform(1.0, 1.0 + LIMIT_MARGIN) / least  # into the band: r_min scales with a
        least = least_peak_speed_ratio(a, Z, limits)[0]
        if not 1.0 < least < 1.0 + LIMIT_MARGIN:
            continue
        null = NullReference(float(rng.normal(scale=0.5)), float(rng.normal()))
        out = limit_null_reference(null, a, a_dot, Z, Z_dot, limits)
        every = _clamped(null, a, a_dot, Z, Z_dot, limits, 2.0 * least - 1.0, 0.0, every_joint=True)
        within = _clamped(null, a, a_dot, Z, Z_dot, limits, 1.0, 0.0, every_joint=False)
        if not (every.bounded or within.bounded):
            free += 1
            assert not out.bounded and out.v_r == null.v_r and out.vdot_r == null.vdot_r
        else:
            held += 1
            assert out.bounded
        J_bar = np.zeros((7, 6))
        J_bar[:, 0] = a  # a = Jbar xdot_r with xdot_r = e_1; a_dot = 0 (the flag does not depend on it)
        _, _, bounded = compiled_law_step._limit_null_reference(null.v_r, null.vdot_r, Z, Z_dot, J_bar, J_bar, J_bar, 0.0,
                                                           limits, LIMIT_MARGIN, _clamp_buffer())
        assert bounded == out.bounded
    assert free > 100 and held > 100


def _clamp_buffer() -> np.ndarray:
    """law_step's buffer as _limit_null_reference reads it, with xdot_r = e_1 and xddot_r = 0."""
    out = np.zeros(compiled_law.OUT_SIZE)
    out[compiled_law.OUT_NU_R] = 1.0
    return out


def test_the_excess_bound_holds_the_task_part_meets_the_limit_and_its_rate_is_its_derivative():
    rng = np.random.default_rng(7)
    for _ in range(200):
        bound, bound_dot = rng.uniform(0.5, 2.5), rng.normal()
        a, a_dot = rng.normal(scale=3.0), rng.normal()
        B, B_dot = excess_speed_bound(a, a_dot, bound, bound_dot)
        assert B >= max(bound, abs(a))  # the limit, or the task part itself (v = 0 allowed)
        assert B == (bound if abs(a) <= bound else 2.0 * abs(a) - bound)
        h = 1e-7
        numeric = (excess_speed_bound(a + h * a_dot, a_dot, bound + h * bound_dot, bound_dot)[0]
                   - excess_speed_bound(a - h * a_dot, a_dot, bound - h * bound_dot, bound_dot)[0]) / (2 * h)
        if abs(abs(a) - bound) > 1e-5:  # away from the kink at |a| = bound
            assert B_dot == pytest.approx(numeric, rel=1e-6, abs=1e-6)
        for side in (-1.0, 1.0):  # continuous across |a| = bound
            edge = excess_speed_bound(side * bound * (1 + 1e-12), 0.0, bound, 0.0)[0]
            assert edge == pytest.approx(bound, rel=1e-9)


def test_the_least_peak_ratio_is_the_minimum_over_every_self_motion():
    rng = np.random.default_rng(4)
    infeasible = 0
    for _ in range(2000):
        a, _, Z, _, limits = _random_case(rng)
        a *= 1.5
        least, v = least_peak_speed_ratio(a, Z, limits)
        # brute force: the least ratio over a fine grid of self-motions around the optimum
        grid = v + np.linspace(-1.0, 1.0, 4001)
        brute = np.min(np.max(np.abs(a[None, :] + Z[None, :] * grid[:, None]) / limits, axis=1))
        assert least <= brute + 1e-9 and least >= brute - 1e-3 * max(1.0, brute)
        assert np.max(np.abs(a + Z * v) / limits) == pytest.approx(least, rel=1e-9)
        infeasible += least > 1.0
    assert infeasible > 300


def test_the_clamp_is_continuous_and_its_rate_is_its_derivative():
    """Along smooth paths of (a, Z) whose r_min peaks within 1 + LIMIT_MARGIN or well past it, also across r_min =
    1 (where the clamp begins to blend into the rule for joints beyond their limit), where a joint's task part
    crosses its limit under that rule (the bound 2 |a_i| - L_i meets L_i there; a dropped bound made v_r jump,
    and a loop near the wrist singularity chattered on it) and where a Z_i passes through 0, v_r has no jumps,
    and vdot_r (with r_min's rate and the blend's) is the derivative of v_r wherever the binding pair does not
    switch."""
    rng = np.random.default_rng(11)
    checked = opened = crossings = 0
    for case in range(180):
        a0, a1, Z0, Z1, limits = _random_case(rng)
        # r_min is proportional to a: scale the path so that its largest r_min lies in (1, 1 + LIMIT_MARGIN)
        largest = max(least_peak_ratio(a0 + t * a1, a1, Z0 + t * Z1, Z1, limits)[0] for t in np.linspace(0, 1, 201))
        # (every third path peaks at 1.5-3: the rule beyond the blend, with task parts crossing their limits)
        peak = (rng.uniform(1.0 + 0.1 * LIMIT_MARGIN, 1.0 + 0.9 * LIMIT_MARGIN) if case % 3 != 2
                else rng.uniform(1.5, 3.0))
        a0, a1 = peak / largest * a0, peak / largest * a1
        ts = np.linspace(0, 1, 201)
        beyond = np.array([np.abs(a0 + t * a1) > limits for t in ts])
        opens = np.array([least_peak_ratio(a0 + t * a1, a1, Z0 + t * Z1, Z1, limits)[0] > 1.0 for t in ts])
        crossings += bool(np.any((beyond[1:] != beyond[:-1]).any(axis=1) & (opens[1:] | opens[:-1])))
        null = NullReference(float(rng.normal(scale=3.0)), 0.0)

        def at(t):
            return limit_null_reference(null, a0 + t * a1, a1, Z0 + t * Z1, Z1, limits)

        for t in np.linspace(0.0, 1.0, 11):
            h = 1e-7
            lo, mid, hi = at(t - h), at(t), at(t + h)
            if abs((hi.v_r - mid.v_r) - (mid.v_r - lo.v_r)) > 1e-6 * max(1.0, abs(mid.v_r)):
                continue  # a switch of the binding joint or pair between the samples
            checked += 1
            opened += least_peak_ratio(a0 + t * a1, a1, Z0 + t * Z1, Z1, limits)[0] > 1.0
            assert mid.vdot_r == pytest.approx((hi.v_r - lo.v_r) / (2 * h), rel=1e-4, abs=1e-5)
        # no jump: refined around the largest step between samples, down to 100^-6 of the path, it vanishes (a
        # jump would stay; where a Z_i passes near 0 beyond its limit, v_r is steep but continuous)
        t_lo, t_hi = 0.0, 1.0
        for _ in range(6):
            ts = np.linspace(t_lo, t_hi, 101)
            step = np.abs(np.diff([at(t).v_r for t in ts]))
            k = int(np.argmax(step))
            t_lo, t_hi = ts[k], ts[k + 1]
        assert step[k] < 1e-6
    assert checked > 1500 and opened > 600 and crossings > 40


def test_the_compiled_clamp_equals_the_numpy_reference():
    rng = np.random.default_rng(5)
    for _ in range(300):
        J_bar, J_bar_hi = rng.normal(size=(7, 6)), rng.normal(size=(7, 6))
        J_bar_lo = J_bar_hi - rng.normal(scale=1e-6, size=(7, 6))
        Z, Z_dot, limits = rng.normal(size=7), rng.normal(size=7), rng.uniform(0.5, 2.5, 7)
        out = np.zeros(compiled_law.OUT_SIZE)
        xdot_r, xddot_r = rng.normal(scale=rng.uniform(0.1, 0.8), size=6), rng.normal(size=6)
        out[compiled_law.OUT_NU_R:compiled_law.OUT_NU_R + 6] = xdot_r
        out[compiled_law.OUT_NUDOT_R:compiled_law.OUT_NUDOT_R + 6] = xddot_r
        scale = 1e6
        v_r, vdot_r = float(rng.normal(scale=3.0)), float(rng.normal())
        got = compiled_law_step._limit_null_reference(v_r, vdot_r, Z, Z_dot, J_bar, J_bar_hi, J_bar_lo, scale, limits,
                                                 LIMIT_MARGIN, out)
        a_dot = (J_bar_hi - J_bar_lo) * scale @ xdot_r + J_bar @ xddot_r
        want = limit_null_reference(NullReference(v_r, vdot_r), J_bar @ xdot_r, a_dot, Z, Z_dot, limits)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_the_held_correction_is_timed_for_the_self_motion_that_leaves_the_joints_slowest(projector):
    """With the limit-aware hold (null_motion = "hold") the correction takes ramp + (the fastest straight
    correction at the full limits) / fraction: the clamp's fallback makes that self-motion where the limits bind.
    From this start (generalisation task_12's) Jbar alone needs more than twice as long."""
    q0 = np.deg2rad([44.69, 24.049, -130.443, -54.776, 22.76, -22.856, 154.988])
    plan = plan_from_initial_pose(projector, q0, [0, 0, -1], 0.1, 3.0, **OFFSETS)
    held = plan_initial_error_correction(projector, plan, q0, 0.8, 0.2, null_motion="hold")
    jbar = plan_initial_error_correction(projector, plan, q0, 0.8, 0.2, null_motion="none")
    fastest = fastest_correction_time(projector, plan, q0)
    assert held.correction.duration == pytest.approx(max(0.4, 0.2 + fastest / 0.8), rel=1e-12)
    assert held.correction.duration < 0.5 * jbar.correction.duration


# A task beyond the generalisation study's filters (tools/generalisation_cases.py: manipulability 0.014 < 0.02 and
# an initial error the limits cannot correct within 1 s): the correction drives the wrist toward q_6 = 0, joints 5
# and 7 ask 11x and 9x their limits and joint 2's task part sits at its limit. With the bound of a joint beyond its
# limit dropped there, v_r jumped as a_2 crossed L_2, the loop slid along that switch and RK3 took > 100 000 steps
# in 0.1 s (a sweep case stopped by its 900 s budget at t = 0.67 s); continuous, 0.7 s take ~2 100 steps.
WRIST_PASSAGE = ["robot.initial_joint_positions_deg=[-151.081, -64.81, 139.992, 33.166, 100.272, 7.301, -144.519]",
                 "robot.payload_mass=2.828", "robot.link_mass_scale=[0.737, 0.728, 0.762, 1.109, 1.236, 0.794, 1.207]",
                 "surface.normal=[-0.127542, -0.135504, -0.982533]", "trajectory.contact_time=2.0",
                 "output.record_replay=false", "simulation_duration=0.7", "max_wall_time=120"]


def test_a_pass_by_the_wrist_singularity_integrates_at_ordinary_steps():
    metrics = simulate(load_scenario("diagrams/paper_fig3.yaml", WRIST_PASSAGE)).metrics
    assert metrics["manipulability_min"] < 2e-3  # it does pass through the guard's region
    assert metrics["integrator"]["steps"] < 5000
