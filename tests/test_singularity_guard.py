"""The singularity fallback (drake_afc/systems/singularity_guard.py): pure functions, the system, the closed loop from q = 0."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from drake_afc.math.smoothstep import singular_blend
from drake_afc.math.task_state import DesiredTaskState
from drake_afc.plant_builder import TOOL_FRAME, build_nominal_plant
from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate
from drake_afc.systems.projector import TaskNullSpaceProjector
from drake_afc.systems.singularity_guard import (
    SingularityGuard,
    SingularityGuardConfig,
    guarded_torque,
    speed_brake_torque,
    transpose_impedance_torque,
)
from drake_afc.validation import ScenarioError

PAPER_FIG3 = "diagrams/paper_fig3.yaml"
Q_PAPER = np.deg2rad([10, 20, 30, 10, 50, 60, 70])


@pytest.fixture(scope="module")
def projector():
    return TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)


def _desired_at(d, offset=np.zeros(3)) -> DesiredTaskState:
    zero = np.zeros(3)
    return DesiredTaskState(d.position + offset, d.rotation, zero, zero, zero, zero)


def _gains(config=SingularityGuardConfig()):
    return dict(position_stiffness=config.position_stiffness, orientation_stiffness=config.orientation_stiffness,
                position_damping=config.position_damping, orientation_damping=config.orientation_damping,
                joint_damping=config.joint_damping, max_force=config.max_force)


def test_singular_blend_is_one_inside_zero_outside_and_c1():
    assert singular_blend(0.0, 2e-4, 1e-3) == 1.0
    assert singular_blend(2e-4, 2e-4, 1e-3) == 1.0
    assert singular_blend(1e-3, 2e-4, 1e-3) == 0.0
    w = np.linspace(2e-4, 1e-3, 401)
    beta = np.array([singular_blend(x, 2e-4, 1e-3) for x in w])
    assert np.all(np.diff(beta) <= 0.0)
    slope = np.diff(beta) / np.diff(w)
    assert abs(slope[0]) < 0.02 * np.max(np.abs(slope)) and abs(slope[-1]) < 0.02 * np.max(np.abs(slope))


def test_transpose_impedance_is_defined_at_q_zero_and_holds_gravity_at_the_target(projector):
    d = projector.compute(np.zeros(7), np.zeros(7))
    assert d.manipulability < 1e-12
    tau = transpose_impedance_torque(d, _desired_at(d), **_gains())
    np.testing.assert_allclose(tau, d.gravity, atol=1e-12)
    # a target 10 cm below along the lost direction z: J^T has no z row at q = 0, so no pull (a saddle)
    below = transpose_impedance_torque(d, _desired_at(d, np.array([0.0, 0.0, -0.1])), **_gains())
    np.testing.assert_allclose(below, d.gravity, atol=1e-9)


def test_transpose_impedance_caps_the_force_and_its_joint_damping_dissipates(projector):
    d = projector.compute(Q_PAPER, np.zeros(7))
    far = transpose_impedance_torque(d, _desired_at(d, np.array([1.0, 0.0, 0.0])), **_gains())
    force = np.linalg.pinv(d.J[:3].T) @ (far - d.gravity)
    np.testing.assert_allclose(np.linalg.norm(force), SingularityGuardConfig().max_force, rtol=1e-6)
    qdot = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.6])
    moving = projector.compute(Q_PAPER, qdot)
    tau = transpose_impedance_torque(moving, _desired_at(moving), **_gains())
    assert float(qdot @ (tau - moving.gravity)) < 0.0  # power into the arm is negative: damped


def test_speed_brake_acts_only_above_the_fraction_and_opposes_the_excess():
    limits = np.full(7, 2.0)
    M = np.diag(np.arange(1.0, 8.0))
    np.testing.assert_array_equal(speed_brake_torque(np.full(7, 1.7), M, limits, 0.9, 200.0), np.zeros(7))
    qdot = np.array([2.0, -2.5, 0, 0, 0, 0, 0])
    tau = speed_brake_torque(qdot, M, limits, 0.9, 200.0)
    np.testing.assert_allclose(tau, -200.0 * M @ np.array([0.2, -0.7, 0, 0, 0, 0, 0]))


def _rigid_arm(qdot, M=None):
    """A stand-in Decomposition: inertia M (default: a coupled SPD matrix), no bias or gravity."""
    M = np.eye(7) + 0.3 * np.ones((7, 7)) if M is None else M
    return SimpleNamespace(qdot=np.asarray(qdot, dtype=float), M=M, M_inv=np.linalg.inv(M), bias=np.zeros(7),
                           gravity=np.zeros(7))


def test_the_speed_barrier_cuts_only_the_accelerations_that_would_pass_the_bound():
    from drake_afc.systems.singularity_guard import speed_barrier_torque

    limits, fraction, rate = np.full(7, 2.0), 0.95, 1000.0
    d = _rigid_arm([0.5, -1.8, 1.85, 0.0, 0.0, 0.0, 2.5])
    calm = d.M @ np.array([10.0, -10.0, 5.0, 0.0, 0.0, 0.0, -900.0])  # all within their intervals
    assert speed_barrier_torque(d, calm, limits, fraction, rate) is calm
    jolt = d.M @ np.array([10.0, -800.0, 800.0, 3.0, -4.0, 0.0, 0.0])
    qddot = d.M_inv @ speed_barrier_torque(d, jolt, limits, fraction, rate)
    bound = fraction * limits
    np.testing.assert_allclose(qddot[[1, 2]], [-rate * (bound[1] + d.qdot[1]), rate * (bound[2] - d.qdot[2])])
    np.testing.assert_allclose(qddot[[0, 3, 4, 5]], [10.0, 3.0, -4.0, 0.0])  # the others keep their accelerations
    # a joint already past the bound decays toward it at the rate, whatever the torque asks
    assert qddot[6] == pytest.approx(-rate * (d.qdot[6] - bound[6]))


@pytest.mark.parametrize("seed", range(5))
def test_no_joint_passes_the_barrier_over_a_tick_at_the_capped_rate(seed):
    from drake_afc.systems.singularity_guard import speed_barrier_torque

    rng = np.random.default_rng(seed)
    limits, fraction, h = rng.uniform(1.4, 2.4, 7), 0.95, 1e-3
    A = rng.normal(size=(7, 7))
    d = _rigid_arm(rng.uniform(-0.95, 0.95, 7) * limits, A @ A.T + 0.05 * np.eye(7))
    tau = rng.normal(scale=500.0, size=7)  # a torque that asks thousands of rad/s^2
    qdot = d.qdot + h * (d.M_inv @ speed_barrier_torque(d, tau, limits, fraction, 1.0 / h))
    assert np.all(np.abs(qdot) <= fraction * limits * (1 + 1e-12))


def _delayed_loop_peak(delay_ticks_: int, h: float, predicted: bool, seed: int) -> float:
    """The largest |qdot_i| / limit_i of a rigid arm (constant M, no bias) whose commands land ``delay_ticks_``
    ticks late, behind a barrier at the capped rate 1 / h on a law that asks a random jolt each tick; the barrier
    reads the landing speeds of its commands in flight when ``predicted``."""
    from drake_afc.math.delayed_tick import inflight_weights
    from drake_afc.systems.singularity_guard import landing_joint_speed, speed_barrier_torque

    rng = np.random.default_rng(seed)
    limits, fraction = rng.uniform(1.4, 2.4, 7), 0.95
    A = rng.normal(size=(7, 7))
    M = A @ A.T + 0.05 * np.eye(7)
    weights = inflight_weights(delay_ticks_ * h, h)
    qdot, inflight, peak = np.zeros(7), np.zeros((delay_ticks_, 7)), 0.0
    for _ in range(400):
        d = _rigid_arm(qdot, M)
        landing = landing_joint_speed(d, inflight, weights) if predicted else None
        tau = speed_barrier_torque(d, rng.normal(scale=300.0, size=7), limits, fraction, 1.0 / h,
                                   landing_qdot=landing)
        qdot = qdot + h * (d.M_inv @ inflight[-1])  # the oldest command acts over this tick
        inflight = np.vstack([tau, inflight[:-1]])
        peak = max(peak, float(np.max(np.abs(qdot) / limits)))
    return peak


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("delay", [1, 2, 4])
def test_a_delayed_loop_keeps_the_barrier_with_its_landing_speeds(delay, seed):
    """Its commands landing whole ticks late, the barrier about the measured speeds lets joints pass their limits;
    about the speeds its torque lands at (landing_joint_speed) it keeps them within the fraction, as undelayed."""
    assert _delayed_loop_peak(delay, 1e-3, predicted=True, seed=seed) <= 0.95 * (1 + 1e-9)
    assert _delayed_loop_peak(delay, 1e-3, predicted=False, seed=seed) > 1.0


def test_the_landing_speed_adds_the_commands_in_flight_for_their_times():
    from drake_afc.systems.singularity_guard import landing_joint_speed

    rng = np.random.default_rng(3)
    d = _rigid_arm(rng.normal(size=7))
    d.bias = rng.normal(size=7)
    inflight = rng.normal(size=(2, 7))
    weights = np.array([1e-3, 5e-4])
    expected = d.qdot + 1e-3 * d.M_inv @ (inflight[0] - d.bias) + 5e-4 * d.M_inv @ (inflight[1] - d.bias)
    np.testing.assert_allclose(landing_joint_speed(d, inflight, weights), expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(landing_joint_speed(d, np.zeros((0, 7)), np.zeros(0)), d.qdot)


class _TermsRead(Exception):
    pass


def _decomposition_of(plant, context, q, qdot, *, terms=True):
    """A stand-in Decomposition of the nominal plant at (q, qdot); reading bias or gravity raises _TermsRead
    unless ``terms``."""
    plant.SetPositions(context, q)
    plant.SetVelocities(context, qdot)
    M = plant.CalcMassMatrix(context)
    bias, gravity = plant.CalcBiasTerm(context), -plant.CalcGravityGeneralizedForces(context)

    class Arm:
        def __getattr__(self, name):
            if name in ("bias", "gravity"):
                if not terms:
                    raise _TermsRead(name)
                return bias if name == "bias" else gravity
            raise AttributeError(name)

    arm = Arm()
    arm.qdot, arm.M, arm.M_inv = np.asarray(qdot, dtype=float), M, np.linalg.inv(M)
    return arm


@pytest.mark.parametrize("seed", range(3))
def test_the_barriers_pre_check_skips_the_model_terms_only_where_nothing_is_cut(seed):
    """With the free-acceleration bound the barrier returns the same torque, bit for bit, as without; where the
    pre-check passes it reads neither bias nor gravity, and where it reads them the torque may be cut."""
    from drake_afc.dynamics_bounds import free_acceleration_bound
    from drake_afc.systems.singularity_guard import speed_barrier_torque

    plant = build_nominal_plant()
    context, bound = plant.CreateDefaultContext(), free_acceleration_bound(plant)
    limits, rng = plant.GetVelocityUpperLimits(), np.random.default_rng(seed)
    skipped = cut = 0
    for _ in range(200):
        q, qdot = rng.uniform(-np.pi, np.pi, 7), rng.uniform(-1.0, 1.0, 7) * limits * rng.uniform(0.0, 0.9)
        d = _decomposition_of(plant, context, q, qdot)
        asked = rng.normal(scale=rng.choice([1.0, 100.0, 2000.0]), size=7)  # rad/s^2 beyond holding the arm
        tau = d.M @ asked - plant.CalcGravityGeneralizedForces(context)
        full = speed_barrier_torque(d, tau, limits, 0.95, 1000.0)
        try:
            checked = speed_barrier_torque(_decomposition_of(plant, context, q, qdot, terms=False), tau, limits,
                                           0.95, 1000.0, bound)
            skipped += 1
            assert full is tau  # skipped: nothing was to be cut
        except _TermsRead:
            checked = speed_barrier_torque(d, tau, limits, 0.95, 1000.0, bound)
            cut += full is not tau
        np.testing.assert_array_equal(checked, full)
    assert skipped > 20 and cut > 20  # both branches taken


def test_the_barrier_is_on_behind_a_governed_controller_and_capped_at_the_tick():
    from drake_afc.scenario import AdaptiveFuzzy, Oracle, ReferenceImpedance
    from drake_afc.systems.fuzzy_adaptive_controller_config import SpeedGovernor
    from drake_afc.systems.singularity_guard import WORKING_SPEED_BARRIER_RATE, speed_barrier_for, tick_speed_barrier

    auto = SingularityGuardConfig()
    assert auto.speed_barrier_rate is None and auto.speed_brake_gain == 0.0
    ungoverned, above = (AdaptiveFuzzy(speed_governor=SpeedGovernor(fraction=f)) for f in (0.0, 0.96))
    for controller, rate in ((AdaptiveFuzzy(), WORKING_SPEED_BARRIER_RATE), (Oracle(), WORKING_SPEED_BARRIER_RATE),
                             (ungoverned, 0.0),  # ungoverned: it would cut the law
                             (above, 0.0),  # governed above the barrier
                             (ReferenceImpedance(), 0.0), (None, 0.0)):
        assert speed_barrier_for(auto, controller).speed_barrier_rate == rate
    fixed = SingularityGuardConfig(speed_barrier_rate=200.0)
    assert speed_barrier_for(fixed, ReferenceImpedance()).speed_barrier_rate == 200.0
    on = speed_barrier_for(auto, AdaptiveFuzzy())
    assert tick_speed_barrier(on, 1e-3).speed_barrier_rate == 1000.0
    assert tick_speed_barrier(on, 4e-3).speed_barrier_rate == 250.0
    assert tick_speed_barrier(auto, 4e-3) is auto  # unresolved stays unresolved
    assert tick_speed_barrier(on, 4e-3, share=0.4).speed_barrier_rate == pytest.approx(100.0)  # a delayed share
    with pytest.raises(ValueError, match="share"):
        tick_speed_barrier(on, 1e-3, share=0.0)
    # unresolved, guarded_torque leaves it off; resolved, it cuts
    limits, d = np.full(7, 1.0), _rigid_arm(np.full(7, 0.9))
    law = d.M @ np.full(7, 500.0)
    np.testing.assert_array_equal(guarded_torque(auto, limits, d, np.zeros(19), law, 0.0, 0.0), law)
    cut = d.M_inv @ guarded_torque(on, limits, d, np.zeros(19), law, 0.0, 0.0)
    np.testing.assert_allclose(cut, np.full(7, 1000.0 * 0.05))


@pytest.mark.parametrize("override, field", [
    ("singularity_guard.leave_manipulability=0.0001", "singularity_guard.leave_manipulability"),
    ("singularity_guard.joint_damping=0", "singularity_guard.joint_damping"),
    ("singularity_guard.speed_fraction=1.5", "singularity_guard.speed_fraction"),
    ("singularity_guard.speed_brake_gain=-1", "singularity_guard.speed_brake_gain"),
    ("singularity_guard.speed_barrier_rate=-1", "singularity_guard.speed_barrier_rate"),
    ("singularity_guard.speed_barrier_fraction=0", "singularity_guard.speed_barrier_fraction"),
    ("singularity_guard.position_stiffness=-1", "singularity_guard.position_stiffness"),
    ("singularity_guard.enabled=3", "singularity_guard.enabled"),
])
def test_bad_guard_settings_are_rejected_naming_the_field(override, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        load_scenario(PAPER_FIG3, [override])


def _guard_output(guard, d, desired, controller_torque):
    context = guard.CreateDefaultContext()
    guard.GetInputPort("kinematics").FixValue(context, d)
    guard.GetInputPort("desired_task_state").FixValue(context, desired.pack())
    guard.GetInputPort("controller_torque").FixValue(context, controller_torque)
    return (guard.GetOutputPort("generalized_force").Eval(context),
            guard.GetOutputPort("singular_blend").Eval(context)[0])


def test_the_guard_passes_the_controller_through_away_from_singularities_and_replaces_it_at_q_zero(projector):
    config = SingularityGuardConfig(speed_brake_gain=0.0)
    guard = SingularityGuard(config, projector.nominal_plant.GetVelocityUpperLimits())
    law = np.arange(1.0, 8.0)
    d = projector.compute(Q_PAPER, np.full(7, 0.1))
    tau, beta = _guard_output(guard, d, _desired_at(d), law)
    assert beta == 0.0
    np.testing.assert_array_equal(tau, law)
    singular = projector.compute(np.zeros(7), np.full(7, 0.1))
    tau, beta = _guard_output(guard, singular, _desired_at(singular), law)
    assert beta == 1.0
    np.testing.assert_allclose(tau, transpose_impedance_torque(singular, _desired_at(singular), **_gains(config)))
    # in the band: the blend of the two
    q = np.array([0.0, 0.1, 0.0, -0.2, 0.0, 0.1, 0.0])
    for scale in np.linspace(0.3, 1.5, 25):
        mid = projector.compute(scale * q, np.zeros(7))
        if config.enter_manipulability < mid.manipulability < config.leave_manipulability:
            break
    else:
        raise AssertionError("no configuration in the band")
    tau, beta = _guard_output(guard, mid, _desired_at(mid), law)
    assert 0.0 < beta < 1.0
    fallback = transpose_impedance_torque(mid, _desired_at(mid), **_gains(config))
    np.testing.assert_allclose(tau, (1 - beta) * law + beta * fallback)


# 2 s from q = 0, force loop off. Targets: commanded torque within the effort limits after the first 0.1 s, joint
# speed <= 1.5x the limits.
SINGULAR_2S = ["output.record_replay=false", "robot.initial_joint_positions_deg=[0, 0, 0, 0, 0, 0, 0]",
               "simulation_duration=2.0", "force_loop.enabled=false",
               "trajectory.initial_error_correction=step"]  # the paper's error as a step, from the singular arm


def _peak_ratios(overrides):
    result = simulate(load_scenario(PAPER_FIG3, SINGULAR_2S + overrides))
    ts, plant = result.timeseries, result.handles.sim.plant
    tau, t_tau, qdot = ts["commanded_torque"], ts["commanded_torque/t"], ts["state"][:, 7:]
    assert np.all(np.isfinite(tau)) and np.all(np.isfinite(qdot))
    torque_ratio = float(np.max(np.abs(tau[t_tau >= 0.1]) / plant.GetEffortUpperLimits()[:7]))
    return torque_ratio, result.metrics["max_joint_velocity_ratio"], ts


def test_reference_controller_from_q_zero_with_the_paper_error_is_damped_only_with_the_guard():
    torque_ratio, velocity_ratio, ts = _peak_ratios(["controller=!ReferenceImpedance {}"])
    assert torque_ratio <= 1.0 and velocity_ratio <= 2.0  # measured 0.079 / 1.60
    assert ts["singular_blend"][0, 0] == 1.0 and ts["singular_blend"][-1, 0] == 0.0  # it left the region
    error = np.linalg.norm(ts["task_pose"][-1, :3] - ts["desired_task_state"][-1, :3])
    assert error < 5e-3  # and tracks the plan once out (measured 1.2 mm at 2 s)
    _, unguarded, _ = _peak_ratios(["controller=!ReferenceImpedance {}", "singularity_guard.enabled=false"])
    assert unguarded > 3.0  # measured 5.8x the velocity limit
    _, braked, _ = _peak_ratios(["controller=!ReferenceImpedance {}", "singularity_guard.speed_brake_gain=200"])
    assert braked <= 1.5  # measured 1.04


def test_theorem1_law_with_the_exact_model_from_q_zero_stays_within_the_limits():
    torque_ratio, velocity_ratio, _ = _peak_ratios(["controller=!Oracle {}"])
    assert torque_ratio <= 1.0 and velocity_ratio <= 1.5  # measured 0.025 / 1.07


def test_adaptive_controller_from_q_zero_is_damped_and_within_the_limits_with_the_brake():
    """Before the guard, the N2 fix and the governor it diverged (10-18x the velocity limits, torques ~1e6 N m,
    > 400 s of wall time for 2 s). 2.5 s: it leaves the guard's region at 1.50 s. With the weights adapting at full
    gain across the guard's blend (its singular_blend not read) it left at 2.12 s and peaked at 1.04x the limits (1.18x with
    the brake)."""
    torque_ratio, velocity_ratio, ts = _peak_ratios(["simulation_duration=2.5"])
    assert torque_ratio <= 1.0 and velocity_ratio <= 1.0  # measured 0.067 / 0.91
    assert ts["singular_blend"][-1, 0] == 0.0
    torque_ratio, velocity_ratio, _ = _peak_ratios(["singularity_guard.speed_brake_gain=200"])
    assert torque_ratio <= 1.0 and velocity_ratio <= 1.0  # measured 0.059 / 0.91


def test_reference_controller_from_q_zero_without_initial_error_rests_there():
    """The plan's descent lies in a direction J has lost at q = 0: a saddle of the Jacobian-transpose law, so the arm
    rests (before the guard it moved within the limits too: 0.059 / 0.62, a regression guard)."""
    zero_error = ["trajectory.initial_position_offset=[0, 0, 0]", "trajectory.initial_rotation_offset=[0, 0, 0]"]
    torque_ratio, velocity_ratio, ts = _peak_ratios(["controller=!ReferenceImpedance {}"] + zero_error)
    assert torque_ratio <= 1.0 and velocity_ratio <= 1.5
    assert np.all(ts["singular_blend"][:, 0] == 1.0)


def _law_references(projector, config, q, qdot, desired, q_ref):
    from drake_afc.math.control_law import ControlLaw
    from drake_afc.systems.null_space_rates import null_space_rates_for

    law = ControlLaw(config, q_ref, null_space_rates_for(config, projector))
    return law, law.references(projector.compute(q, qdot), desired, 2.0)


def test_reference_speed_governor_bounds_the_joint_reference_only_near_singularities(projector):
    from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, SpeedGovernor

    limits = projector.nominal_plant.GetVelocityUpperLimits()
    q_near = np.array([0.0, 0.02, 0.0, -0.04, 0.0, 0.02, 0.0])  # bent 1-2 deg: w ~ 1e-6
    for q, governed in ((q_near, True), (Q_PAPER, False)):
        d = projector.compute(q, np.zeros(7))
        desired = _desired_at(d, np.array([0.0, 0.0, -0.03]))  # 3 cm behind the plan
        banded = AdaptiveFuzzy(speed_governor=SpeedGovernor(fraction=1.0, band=[2e-3, 6e-3]))
        on_law, (_, _, nu_r, nudot_r, s) = _law_references(projector, banded, q, np.zeros(7), desired, q)
        _, (_, _, raw_nu_r, raw_nudot_r, _) = _law_references(
            projector, AdaptiveFuzzy(speed_governor=SpeedGovernor(fraction=0.0)), q, np.zeros(7), desired, q)
        qdot_r = d.J_bar @ nu_r[:6] + d.Z * nu_r[6]
        raw_qdot_r = d.J_bar @ raw_nu_r[:6] + d.Z * raw_nu_r[6]
        if governed:
            assert d.manipulability < on_law.speed_band[0]
            assert np.max(np.abs(raw_qdot_r) / limits) > 2.0  # what the law asks for without it
            np.testing.assert_allclose(np.max(np.abs(qdot_r) / limits), 1.0, rtol=1e-9)  # scaled onto the limits
            scale = nu_r[2] / raw_nu_r[2]  # the z row (the error is along z)
            np.testing.assert_allclose(nu_r[:6], scale * raw_nu_r[:6], rtol=1e-9)  # the task direction kept
            np.testing.assert_allclose(nudot_r[:6], scale * raw_nudot_r[:6], rtol=1e-9)
            # (the null row is the limit-aware N2's: a self-motion that brings a joint back within its limit)
            np.testing.assert_allclose(s, -nu_r, atol=1e-12)  # s from the governed reference (qdot = 0)
        else:
            assert d.manipulability > on_law.speed_band[1]
            np.testing.assert_array_equal(nu_r[:6], raw_nu_r[:6])  # (the null row is the limit-aware N2's)


def test_a_singular_start_keeps_the_governor_on_throughout():
    from drake_afc.diagram import build_diagram

    banded = "controller.speed_governor.band=[2e-3, 6e-3]"  # the default governs at every manipulability
    for q0, throughout in (("[0, 0, 0, 0, 0, 0, 0]", True), ("[10, 20, 30, 10, 50, 60, 70]", False)):
        scenario = load_scenario(PAPER_FIG3, ["output.record_replay=false", f"robot.initial_joint_positions_deg={q0}",
                                              banded])
        _, handles = build_diagram(scenario)
        assert (handles.controller.law.speed_band == (np.inf, np.inf)) == throughout
        assert handles.singularity_guard is not None


# generalisation_beyond task_09 (tools/generalisation_cases.py --beyond-filters): the wrist starts at q_6 = -0.6 deg and
# the path holds the arm at the guard's entry (w ~ 1e-3, beta ~ 1) from 1.15 s on
WINDUP_TASK = ["robot.initial_joint_positions_deg=[49.611, -9.807, -119.407, -44.009, 3.354, -0.612, -80.747]",
               "surface.stiffness=4908.1", "force_loop.desired_force=6.78", "robot.payload_mass=2.826",
               "robot.link_mass_scale=[0.767, 1.162, 0.712, 0.842, 1.222, 0.91, 1.259]",
               "surface.normal=[-0.259539, 0.115593, -0.95879]", "force_loop.normalized_step=0.5",
               "trajectory.contact_time=2.0", "output.record_replay=false", "simulation_duration=1.5",
               "max_wall_time=120",
               # the hold during the correction, whose path runs into the band (auto takes the speed-weighted
               # correction from here, 1.66 s against 1.68 s held, which keeps w >= 2.2e-3)
               "controller.correction.null_motion=none"]


def test_the_weights_are_held_in_proportion_to_the_guards_share_of_the_torque():
    """While the guard commands the torque, adapting on the errors of its motion winds the weights up: with the
    update laws at full gain in the guard's band the task force grew to 2.5e4 N within 0.1 s at w ~ 1e-3, and on
    leaving the band the arm spun to 54x its velocity limits by 1.5 s (a 3.5 s run exceeded its 900 s budget).
    Scaled by 1 - beta(w), the run stays within the limits and the task force bounded."""
    result = simulate(load_scenario(PAPER_FIG3, WINDUP_TASK))
    assert result.metrics["singular_region_time_s"] > 0.05  # it does sit in the guard's band
    assert result.metrics["max_joint_velocity_ratio"] < 1.0
    assert np.max(np.abs(result.timeseries["task_force"][:, :6])) < 2e3


def test_the_sampled_loop_hands_the_torque_to_the_guard_at_a_singular_start():
    """Sampled (control_period), the guard is part of the loop's tick: at q = 0 its blend is 1 and the held torque
    is the Jacobian-transpose fallback's (the tick's own law torque is not used) through the speed barrier, which at
    the stretched arm cuts what the fallback asks of the coaxial joints 1, 3, 5, 7; the loop logs the blend."""
    from drake_afc.diagram import build_diagram
    from drake_afc.systems.singularity_guard import speed_barrier_torque

    diagram, handles = build_diagram(load_scenario(PAPER_FIG3, SINGULAR_2S + ["control_period=0.001"]))
    loop = handles.controller
    context = loop.GetMyContextFromRoot(diagram.CreateDefaultContext())
    tick = loop.evaluate_tick(context)
    assert tick.blend == 1.0 and loop.GetOutputPort("singular_blend").Eval(context)[0] == 1.0
    config = load_scenario(PAPER_FIG3).singularity_guard
    fallback = transpose_impedance_torque(tick.d, DesiredTaskState.unpack(tick.desired), **_gains(config))
    limits = handles.projector.nominal_plant.GetVelocityUpperLimits()
    expected = speed_barrier_torque(tick.d, fallback, limits, config.speed_barrier_fraction, 1e3)  # 1/h at 1 kHz
    assert not np.allclose(expected, fallback)
    np.testing.assert_allclose(tick.torque, expected, rtol=1e-12, atol=1e-12)
    assert not np.allclose(tick.torque, handles.projector.generalized_force(tick.d, tick.task_force, 0.0))


# A start by the wrist singularity (tests/test_limit_aware_reference.py, WRIST_PASSAGE: q_6 = 7.3 deg, manipulability
# 0.014 at q(0), beyond the generalisation study's filters); its path passes w = 1.3e-3 at 0.55 s.
WRIST_PASSAGE = ["robot.initial_joint_positions_deg=[-151.081, -64.81, 139.992, 33.166, 100.272, 7.301, -144.519]",
                 "robot.payload_mass=2.828", "robot.link_mass_scale=[0.737, 0.728, 0.762, 1.109, 1.236, 0.794, 1.207]",
                 "surface.normal=[-0.127542, -0.135504, -0.982533]", "trajectory.contact_time=2.0",
                 "force_loop.normalized_step=0.5", "output.record_replay=false", "simulation_duration=1.0",
                 "max_wall_time=300"]


@pytest.mark.slow
@pytest.mark.parametrize("tick", [None, 0.001])
def test_the_speed_barrier_holds_the_joint_limits_through_a_wrist_passage(tick):
    """Near q_6 = 0 a small task-space tracking error is a large joint one: without the barrier joint 5 leaves its
    limit at 0.55 s (measured 1.15x, 1.15x at 1 kHz); with it (0.95 of the limits, 1000 1/s, 1/h sampled) every
    joint stays within its limit (measured 0.95x), and the run passes the same manipulability."""
    sampled = [] if tick is None else [f"control_period={tick}"]
    barred = simulate(load_scenario(PAPER_FIG3, WRIST_PASSAGE + sampled)).metrics
    free = simulate(load_scenario(PAPER_FIG3, [*WRIST_PASSAGE, *sampled, "singularity_guard.speed_barrier_rate=0"]))
    free = free.metrics
    assert free["manipulability_min"] < 2e-3 and barred["manipulability_min"] < 2e-3
    assert free["max_joint_velocity_ratio"] > 1.05 and free["first_velocity_limit_violation_joint"] == 5
    assert barred["max_joint_velocity_ratio"] <= 1.0 and barred["first_velocity_limit_violation_s"] is None
    assert barred["max_torque_ratio"] <= 1.0


def test_a_loop_designed_for_a_delay_caps_the_barrier_at_its_damping_share():
    """With control_delay the sampled loop's barrier rate is the law's delayed damping share a* per tick (a*/h), the
    share its own damping is capped at, not the dead-beat 1/h: a dead-beat barrier has no margin for the delay."""
    from drake_afc.diagram import build_diagram
    from drake_afc.scenario import load_scenario

    for delay in (0.0, 0.002):
        scenario = load_scenario("diagrams/paper_fig3_sampled_1khz.yaml",
                                 ["control_period=0.004", f"control_delay={delay}", "output.record_replay=false"])
        _, handles = build_diagram(scenario)
        loop = handles.controller
        config, _ = loop._guard
        share = loop.law.tick_design.damping
        assert (share == 1.0) == (delay == 0.0)
        assert config.speed_barrier_rate == pytest.approx(share / 0.004)
