"""The sampled law under a loop delay (drake_afc.math.delayed_tick, docs/method.md "A loop delay"): the delayed
row's characteristic polynomial against the tick written out, its gain margins against the closed forms, the
design's shares, and where the law and the robot path take them. The lockstep runs that check the design on
paper_fig3 are slow (CI's second step)."""

import math

import numpy as np
import pytest

from drake_afc.math import delayed_tick as dt
from drake_afc.math.adaptive_law import (
    N2_TICK_MARGIN,
    ROBUST_TICK_MARGIN,
    TICK_GAIN_MARGIN,
    normalisation_period,
    tick_damping,
    tick_normalisation,
)
from drake_afc.math.control_law import ControlLaw
from drake_afc.scenario import Scenario, load_scenario
from drake_afc.systems.fuzzy_adaptive_controller_config import AdaptiveFuzzy, with_fields
from drake_afc.validation import ScenarioError

SLOPE = [12.0, 12.0, 12.0, 8.0, 8.0, 8.0]  # the AdaptiveFuzzy default sliding slope (1/s)
H = 1e-3


def _tick_matrix(ticks, a, c, g, r):
    """One tick of the row written out (delayed_tick's module docstring): state [xi, w, E, U_(k-1), ...,
    U_(k-m-1)]; U_k = E - (a + r) sigma, sigma = w + g xi; the arm gets U_(k-m) for (1 - f) of the tick and
    U_(k-m-1) for f of it."""
    m = int(math.floor(ticks))
    f = ticks - m
    size = 3 + m + 1
    u_now = np.zeros(size)
    u_now[2], u_now[1], u_now[0] = 1.0, -(a + r), -(a + r) * g

    def past(j):  # U_(k-j) as a row of the state (j = 0: computed now)
        if j == 0:
            return u_now
        row = np.zeros(size)
        row[3 + j - 1] = 1.0
        return row

    acting, before = past(m), past(m + 1)
    A = np.zeros((size, size))
    A[0, 0], A[0, 1] = 1.0, 1.0
    A[0] += 0.5 * (1 - f) ** 2 * acting + (f - 0.5 * f * f) * before
    A[1, 1] = 1.0
    A[1] += (1 - f) * acting + f * before
    A[2, 2] = 1.0
    A[2, 1] -= a * c
    A[2, 0] -= a * c * g
    A[3] = u_now
    for j in range(1, m + 1):
        A[3 + j, 3 + j - 1] = 1.0
    return A


@pytest.mark.parametrize("ticks", [0.0, 0.3, 1.0, 1.5, 2.0, 3.75, 4.0])
def test_the_polynomial_is_the_tick_written_out(ticks):
    """The roots of the characteristic polynomial are the eigenvalues of the tick's state-transition matrix
    (zeros aside: a whole delay adds a root at z = 0), for whole and fractional delays."""
    rng = np.random.default_rng(int(10 * ticks))
    for _ in range(5):
        a, c, g, r = rng.uniform(0.05, 1.0), rng.uniform(0.01, 0.6), rng.uniform(0.01, 0.5), rng.uniform(0.0, 0.3)
        roots = np.roots(dt.characteristic(ticks, a, c, g, r))
        eigenvalues = np.linalg.eigvals(_tick_matrix(ticks, a, c, g, r))
        nonzero = lambda v: np.sort_complex(v[np.abs(v) > 1e-7])  # noqa: E731
        np.testing.assert_allclose(nonzero(roots), nonzero(eigenvalues), atol=1e-7)
        assert dt.spectral_radius(ticks, a, c, g, r) == pytest.approx(np.max(np.abs(eigenvalues)), abs=1e-9)


@pytest.mark.parametrize("ticks", range(7))
def test_the_damping_mode_alone_has_the_closed_form_bound(ticks):
    """s' = s - a s_(k-n): stable exactly for a < 2 sin(pi / (2 (2 n + 1))) (2, 1, 0.618, 0.445, 0.347, ...)."""
    bound = dt.pure_damping_bound(ticks)
    low, high = dt.gain_margins(ticks, 0.1)
    assert low == 0.0 and 0.1 * high == pytest.approx(bound, rel=1e-9)
    assert dt.spectral_radius(ticks, 0.999 * bound) < 1.0 < dt.spectral_radius(ticks, 1.001 * bound)


def test_without_a_delay_the_margins_are_the_undelayed_rules():
    """tau = 0: the [s; e] tick's bound a < 2 / (1 - beta / 2) (adaptive_law.tick_normalisation) and N2's
    h G < 2 for any a < 2 (adaptive_law.tick_joint2_min_abs_z); the undelayed cap a = 1 keeps a margin of 2."""
    for beta in (0.1, 0.5, 0.9):
        assert dt.gain_margins(0.0, 1.0, beta)[1] == pytest.approx(2.0 / (1.0 - beta / 2.0), rel=1e-9)
    for a in (0.3, 1.0, 1.9):
        assert dt.spectral_radius(0.0, a, 0.0, 1.99) < 1.0 < dt.spectral_radius(0.0, a, 0.0, 2.01)
    assert dt.gain_margins(0.0, 1.0) == (0.0, pytest.approx(2.0))
    assert dt.design(0.0, H, SLOPE) == dt.UNDELAYED
    assert dt.UNDELAYED == (0.0, 1.0, TICK_GAIN_MARGIN, ROBUST_TICK_MARGIN, N2_TICK_MARGIN) == (0.0, 1.0, 0.5, 0.25, 1.0)


def test_the_undelayed_adaptation_share_has_no_delay_margin():
    """As a -> 0 the roots next to z = 1 stay inside only for (n + 1) c < 1: with the undelayed beta = 1/2 and one
    tick of delay or more no damping share makes the row stable (with the sliding slope's share, clearly not)."""
    for n, c in ((1, 0.49), (2, 0.32), (4, 0.19)):
        assert dt.spectral_radius(n, 0.01, c) < 1.0 < dt.spectral_radius(n, 0.01, c + 0.02)
    for n in (1, 2, 4):
        assert all(dt.spectral_radius(n, a, 0.5, H * max(SLOPE)) > 1.0 for a in np.geomspace(1e-3, 2.0, 40))


def test_n2_and_the_adaptation_at_their_caps_together():
    """The undelayed shares are argued one loop at a time: N2's h G <= 1 and the adaptation's beta = 1/2 each keep
    their row stable, but on the null row (k_n = 600 1/s at 1 kHz: a = 0.6), where both act on s_v, the two at
    their caps together are not (the null row's polynomial without a delay)."""
    assert dt.spectral_radius(0.0, 0.6, 0.5, 0.0) < 1.0 and dt.spectral_radius(0.0, 0.6, 0.0, 1.0) < 1.0
    assert dt.spectral_radius(0.0, 0.6, 0.5, 1.0) > 1.1


def test_an_integral_and_a_position_need_a_least_gain():
    """With the adaptation's integral and a kinematic share the row is a PID-like loop: below some plant gain it
    is unstable too (continuous time: k K > c G / (c + G)), so the margin has a lower end."""
    low, high = dt.gain_margins(1.0, 0.45, 0.22, 0.012)
    assert 0.0 < low < 0.5 and high >= 2.0
    assert dt.spectral_radius(1.0, 0.9 * low * 0.45, 0.22, 0.012) > 1.0
    assert dt.spectral_radius(1.0, 1.1 * low * 0.45, 0.22, 0.012) < 1.0
    assert dt.gain_margins(1.0, 1.0, 0.5) == (1.0, 1.0)  # unstable at the design gains: no margin


@pytest.mark.parametrize("ticks", [0.5, 1.0, 1.5, 2.0, 4.0])
def test_the_design_keeps_the_margin_over_its_ranges(ticks):
    """The designed damping share keeps the gain margin of 2 (stable for plant gain factors in [1/2, 2]) for every
    adaptation share in [0, a*/2] and kinematic share in [0, h max(Lambda)], not only at the corners the design
    checks; and it is the largest such share (5 % more loses the margin)."""
    design = dt.design(ticks * H, H, SLOPE)
    assert design.delay_ticks == ticks
    a, kinematic = design.damping, H * max(SLOPE)
    assert design.adaptation == pytest.approx(a / 2) and design.robust == pytest.approx(a / 4)
    for c in np.linspace(0.0, design.adaptation, 6):
        for g in np.linspace(0.0, kinematic, 4):
            low, high = dt.gain_margins(ticks, a, c, g)
            assert low <= 0.5 + 1e-6 and high >= 2.0 - 1e-6, (c, g, low, high)
    low, high = dt.gain_margins(ticks, 1.05 * a, 1.05 * design.adaptation, kinematic)
    assert not (low <= 0.5 and high >= 2.0)


def test_the_shares_fall_with_the_delay():
    """a* at 1 kHz for 0.5 to 8 ms of delay: falling, below half the damping mode's own bound at whole delays; and
    N2's share (half of its row's own bound) below the undelayed 1."""
    ticks = [0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 8.0]
    designs = [dt.design(t * H, H, SLOPE) for t in ticks]
    shares = [d.damping for d in designs]
    assert all(b < a for a, b in zip(shares, shares[1:]))
    for t, d in zip(ticks, designs):
        if t == int(t):
            assert d.damping <= 0.5 * dt.pure_damping_bound(int(t)) + 1e-9
        assert 0.0 < d.joint2 < 1.0
    assert shares[1] == pytest.approx(0.4514, abs=1e-4) and shares[3] == pytest.approx(0.2631, abs=1e-4)


def test_the_design_for_one_tick_does_not_hold_two():
    """The model's delay margin: the 1-tick design loses stability (at its adaptation's cap) before 2 ticks, the
    2-tick design holds 3 (tools/delay_margin_study.py measures both on paper_fig3)."""
    kinematic = H * max(SLOPE)
    one, two = dt.design(H, H, SLOPE), dt.design(2 * H, H, SLOPE)
    assert dt.spectral_radius(2.0, one.damping, one.adaptation, kinematic) > 1.0
    assert dt.spectral_radius(3.0, two.damping, two.adaptation, kinematic) < 1.0
    assert dt.spectral_radius(3.0, two.damping, 0.0, kinematic) < 1.0


def test_delay_ticks_and_the_limits():
    assert dt.delay_ticks(0.003, 0.001) == 3.0 and dt.delay_ticks(0.0015, 0.001) == 1.5
    assert dt.delay_ticks(0.001, 0.004) == 0.25 and dt.delay_ticks(0.0, 0.001) == 0.0
    for bad in (-1e-3, math.nan, math.inf):
        with pytest.raises(ValueError, match="delay"):
            dt.delay_ticks(bad, 0.001)
    with pytest.raises(ValueError, match="ticks"):
        dt.characteristic(dt.MAX_DELAY_TICKS + 1, 0.1)
    with pytest.raises(ValueError, match="adaptation"):
        dt.characteristic(1.0, 0.1, -0.1)
    with pytest.raises(ValueError, match="gain"):
        dt.gain_margins(1.0, 0.0)


def test_the_tick_damping_share_and_the_normalisation_period():
    """tick_damping caps at share / h (share 1: the undelayed 1 / h, the same numbers); normalisation_period makes
    a backend's normalisation (period / TICK_GAIN_MARGIN) the one with margin beta."""
    assert tick_damping(1000.0, 600.0, H) == (1000.0, 600.0)
    assert tick_damping(1000.0, 600.0, H, 0.4514) == (pytest.approx(451.4), pytest.approx(451.4))
    assert tick_damping(0.0, 600.0, H, 0.5) == (0.0, pytest.approx(500.0))
    assert normalisation_period(H, TICK_GAIN_MARGIN) == H
    rng = np.random.default_rng(3)
    gains = rng.uniform(0.0, 5e5, 7)
    K = np.diag(rng.uniform(50.0, 5000.0, 7))
    beta = 0.2257
    np.testing.assert_allclose(tick_normalisation(gains, K, normalisation_period(H, beta)),
                               tick_normalisation(gains, K, H, margin=beta), rtol=1e-12)


def test_the_control_law_takes_the_design():
    """ControlLaw with a loop delay: damping rates capped at a* / h, the weight step's margin a* / 2; without one
    the undelayed law, the same numbers as before."""
    config = with_fields(AdaptiveFuzzy(), {"null_task.reference": "N0", "speed_governor.fraction": 0.0})
    q = np.zeros(7)
    undelayed = ControlLaw(config, q, None, control_period=H)
    assert (undelayed.damping_rate_limit, undelayed.damping[6]) == (1000.0, 600.0)
    assert undelayed.adaptation_tick_margin == TICK_GAIN_MARGIN and undelayed.tick_design == dt.UNDELAYED
    delayed = ControlLaw(config, q, None, control_period=H, control_delay=2 * H)
    design = dt.design(2 * H, H, config.sliding_slope)
    assert delayed.tick_design == design
    assert delayed.damping_rate_limit == pytest.approx(design.damping / H)
    assert delayed.damping[6] == pytest.approx(design.damping / H)
    assert delayed.adaptation_tick_margin == design.adaptation
    with pytest.raises(ValueError, match="control_period"):
        ControlLaw(config, q, None, control_delay=H)


@pytest.mark.parametrize("delay, weights", [(0.0, []), (1e-3, [1e-3]), (2e-3, [1e-3, 1e-3]),
                                             (1.5e-3, [1e-3, 5e-4]), (2.5e-4, [2.5e-4])])
def test_the_commands_in_flight_act_for_the_rest_of_the_delay(delay, weights):
    """At a tick, command k - i lands at t_k - i h + tau and acts until the tick's own lands at t_k + tau."""
    np.testing.assert_allclose(dt.inflight_weights(delay, H), weights, rtol=1e-12, atol=1e-18)
    assert dt.inflight_weights(delay, H).sum() == pytest.approx(delay, rel=1e-12, abs=1e-18)


def test_the_scenario_field():
    base = load_scenario("diagrams/paper_fig3_sampled_1khz.yaml")
    assert base.control_delay == 0.0 and Scenario().control_delay == 0.0
    assert load_scenario("diagrams/paper_fig3_sampled_1khz.yaml", ["control_delay=0.002"]).control_delay == 0.002
    cases = [
        (["control_period=null", "control_delay=0.001"], "set control_period"),
        (["control_delay=0.001", "controller=!ReferenceImpedance {}"], "no delay design"),
        (["control_delay=0.001", "controller=!AdaptiveFuzzy {damping: {rate_limit: 0}}"], r"damping\.rate_limit"),
        (["control_delay=0.2"], "at most 100 control periods"),
        (["control_delay=-0.001"], "control_delay must be in"),
    ]
    for overrides, message in cases:
        with pytest.raises(ScenarioError, match=message):
            load_scenario("diagrams/paper_fig3_sampled_1khz.yaml", overrides)


def test_the_robot_path_designs_for_its_delay():
    """designed_for_loop_delay raises control_delay to the robot's delay (a larger one is kept) for the Theorem-1
    laws, and leaves a controller without a delay design as it is."""
    from drake_afc.hardware_station_config import HardwareStationConfig
    from drake_afc.robot_loop import designed_for_loop_delay

    scenario = load_scenario("diagrams/paper_fig3_sampled_1khz.yaml")
    config = HardwareStationConfig()
    assert config.robot_period == 0.001 and config.loop_delay(0.001) == 0.002  # a status a step old, the next step
    assert config.loop_delay(0.002) == 0.002 and config.loop_delay(0.004) == 0.004  # and at least a tick
    robot_delay = config.loop_delay(0.001)
    assert designed_for_loop_delay(scenario, robot_delay).control_delay == robot_delay
    longer = load_scenario("diagrams/paper_fig3_sampled_1khz.yaml", ["control_delay=0.003"])
    assert designed_for_loop_delay(longer, robot_delay) is longer
    reference = load_scenario("diagrams/paper_fig3_sampled_1khz.yaml", ["controller=!ReferenceImpedance {}"])
    assert designed_for_loop_delay(reference, robot_delay).control_delay == 0.0


def _lockstep(delay_steps: int, designed: bool):
    from drake_afc.robot_loop import run_lockstep
    from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig

    scenario = load_scenario("diagrams/paper_fig3_sampled_1khz.yaml", ["output.record_replay=false"])
    try:
        controller, _ = run_lockstep(scenario, SimIiwaConfig(command_delay_steps=delay_steps),
                                     design_for_robot_delay=designed)
    except RuntimeError as error:  # the simulated driver's external-torque stop: the flailing tool hit the surface
        return None, str(error)
    return controller.result().metrics, None


@pytest.mark.slow
@pytest.mark.parametrize("delay_steps", [1, 2])
def test_the_delay_aware_1khz_loop_tracks_paper_fig3(delay_steps):
    """paper_fig3 at 1 kHz in lockstep over LCM with the command 1 or 2 FRI steps late: designed for the delay, F1's
    position error at 1 s, the force within 5 % of F_d by 0.5 s after contact and every joint within its velocity
    limit; the undelayed design at the same delay leaves the velocity limits (or trips the driver's stop)."""
    metrics, error = _lockstep(delay_steps, designed=True)
    assert error is None, error
    assert metrics["robot_loop"]["control_delay_s"] == pytest.approx(delay_steps * 1e-3)
    assert metrics["position_error_at_1s_m"] < 1e-3
    assert metrics["force_settling_time_s"] is not None and metrics["force_settling_time_s"] <= 0.5
    assert abs(metrics["contact_force_final_n"] - 5.0) < 0.25
    assert metrics["max_joint_velocity_ratio"] <= 1.0
    undelayed, error = _lockstep(delay_steps, designed=False)
    assert error is not None or undelayed["max_joint_velocity_ratio"] > 1.0


def test_a_4ms_tick_with_its_delay_starts_within_the_velocity_limits():
    """paper_fig3's start at a 4 ms tick whose command lands a tick late (lockstep over LCM): the speed barrier
    predicts the speeds its torque lands at, so joints 3 and 5 stay within their limits (1.07x without)."""
    from drake_afc.robot_loop import run_lockstep
    from drake_afc.sim_iiwa_lcm_config import SimIiwaConfig

    scenario = load_scenario("diagrams/paper_fig3_sampled_1khz.yaml", [
        "output.record_replay=false", "control_period=0.004", "output.log_period=0.004", "simulation_duration=0.2"])
    controller, _ = run_lockstep(scenario, SimIiwaConfig(command_delay_steps=1))
    metrics = controller.result().metrics
    assert metrics["robot_loop"]["control_delay_s"] == pytest.approx(0.004)
    assert metrics["max_joint_velocity_ratio"] <= 1.0
