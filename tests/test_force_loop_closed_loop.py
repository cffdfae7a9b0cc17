"""The force loop (Theorem 2) closed with the reference controller on the simulated iiwa14
(docs/method.md (Claims))."""

import dataclasses
import functools

import numpy as np
import pytest

from drake_afc.metrics import slide_metrics
from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate, warn_of_singular_passage

PAPER = "diagrams/paper_fig3.yaml"
# The paper's approach (10 cm in 3 s) halved: 5 cm in T_C = 1.5 s, the same speed profile, reached once the 1.1 s
# initial-error correction is over (contact at 1.52 s instead of 3.02 s). The checks below are on the contact; the
# runs end a given time after it.
T_C = 1.5
APPROACH = [f"trajectory.contact_time={T_C}", "trajectory.descent=0.05"]


@functools.lru_cache(maxsize=None)
def run(stiffness: float, desired_force: float, eta_delta2: float, duration: float = 6.0, policy: str = "warn"):
    """The paper scenario (approach shortened: APPROACH) with the force loop on and the reference controller
    tracking its trajectory; eta is set from eta * Delta*^2 with Delta* = F_d / K_e."""
    delta_star = desired_force / stiffness
    scenario = load_scenario(PAPER, [
        "controller=!ReferenceImpedance {force_mode: track}", "force_loop.enabled=true",
        f"surface.stiffness={stiffness}", f"force_loop.desired_force={desired_force}",
        f"force_loop.eta={eta_delta2 / delta_star**2}", f"force_loop.bound_policy={policy}",
        f"simulation_duration={duration}", "output.record_replay=false", *APPROACH])
    return simulate(scenario)


@pytest.mark.parametrize("stiffness, desired_force", [(300.0, 5.0), (1000.0, 8.0)])
def test_force_and_stiffness_converge(stiffness, desired_force):
    """K_e(0) = 500 N/m, eta Delta*^2 = 1.5: |f - F_d| < 5 % F_d within 0.5 s of first contact,
    |K_hat - K_e| < 1 % K_e at the end (1 s after contact)."""
    m = run(stiffness, desired_force, 1.5, T_C + 1.0).metrics
    assert m["first_contact_time_s"] == pytest.approx(T_C, abs=0.1)
    assert m["force_settling_time_s"] is not None and m["force_settling_time_s"] < 0.5
    assert abs(m["stiffness_estimate_final_n_per_m"] - stiffness) < 0.01 * stiffness
    assert m["theorem2_bound_violations"] == 0


def test_e2_stiffness_within_one_percent_within_one_second_of_contact():
    for eta_delta2 in (0.1, 1.5):
        m = run(300.0, 5.0, eta_delta2, T_C + 1.0).metrics
        assert m["stiffness_settling_time_s"] is not None and m["stiffness_settling_time_s"] < 1.0, eta_delta2


def test_e3_settling_time_decreases_with_eta_and_diverges_above_the_bound():
    # The runs end 1 s after contact, 0.5 s for eta Delta*^2 = 0.5 (settled 0.25 s after contact, as in a 1.5 s
    # run); 0.02 has not settled by the end (inf; nor 1.5 s after contact).
    horizons = {0.02: T_C + 1.0, 0.1: T_C + 1.0, 0.5: T_C + 0.5}
    times = [run(300.0, 5.0, x, horizon).metrics["stiffness_settling_time_s"] for x, horizon in horizons.items()]
    times = [np.inf if t is None else t for t in times]
    assert times[0] > times[1] > times[2]
    unstable = run(300.0, 5.0, 2.5, T_C + 1.0).metrics
    assert unstable["stiffness_settling_time_s"] is None  # never settles: oscillates / hits the clamp
    assert unstable["theorem2_bound_violations"] > 0


def test_e3_strict_policy_stops_the_run_above_the_bound():
    with pytest.raises(RuntimeError, match="2/"):
        run(300.0, 5.0, 2.5, T_C + 1.0, "strict")


def test_e4_steady_state_penetration_and_impedance_deviation():
    result = run(300.0, 5.0, 1.5, T_C + 1.0)
    ts, handles = result.timeseries, result.handles
    depth = (ts["task_pose"][-1, :3] - handles.surface_point) @ handles.surface_normal
    assert depth == pytest.approx(5.0 / 300.0, rel=1e-3)
    active, x_star, x_c, E, f = ts["force_loop_state"][-1]
    assert active == 1.0 and abs(E) < 1e-6
    assert x_star == pytest.approx(handles.surface_normal @ handles.surface_point + 5.0 / 300.0, rel=1e-4)


def _scenario_run(*overrides):
    return simulate(load_scenario(PAPER, [
        "controller=!ReferenceImpedance {force_mode: track}", "force_loop.enabled=true",
        "force_loop.eta=5400", "output.record_replay=false", *APPROACH, *overrides]))


def test_a_second_material_is_re_estimated():
    """A step of K_e from 300 to 1000 N/m during contact (1 s after it, K_hat settled): the loop re-converges to
    the new stiffness within 1 s."""
    result = _scenario_run(f"surface.stiffness_step_time={T_C + 1.0}", "surface.stiffness_after_step=1000",
                           "force_loop.eta=5400", f"simulation_duration={T_C + 2.0}")
    ts = result.timeseries
    k_hat = ts["stiffness_estimate"][:, 0]
    t = ts["stiffness_estimate/t"]
    assert abs(k_hat[np.searchsorted(t, T_C + 0.95)] - 300.0) < 3.0
    assert abs(k_hat[-1] - 1000.0) < 10.0
    assert abs(result.metrics["contact_force_final_n"] - 5.0) < 0.05


def test_a_fixed_stiffness_guess_misses_the_force_by_the_stiffness_ratio():
    """No estimation, K_e guessed 500 N/m against a true 300 N/m: the steady force is F_d * 300 / 500."""
    m = _scenario_run("force_loop.estimate_stiffness=false", f"simulation_duration={T_C + 1.0}").metrics
    assert m["stiffness_estimate_final_n_per_m"] == 500.0 and m["stiffness_updates"] == 0
    assert m["contact_force_final_n"] == pytest.approx(5.0 * 300.0 / 500.0, rel=0.01)


def test_force_control_along_a_tilted_surface_normal():
    """A surface tilted 15 deg from horizontal: the plan descends along its normal and the loop holds F_d."""
    tilt = np.deg2rad(15.0)
    m = _scenario_run(f"surface.normal=[0, {np.sin(tilt)}, {-np.cos(tilt)}]",
                      f"simulation_duration={T_C + 1.0}").metrics
    assert m["first_contact_time_s"] == pytest.approx(T_C, abs=0.1)
    assert abs(m["contact_force_final_n"] - 5.0) < 0.05
    assert abs(m["stiffness_estimate_final_n_per_m"] - 300.0) < 3.0


def test_normalized_update_converges_on_a_soft_surface_where_the_fixed_eta_breaks_the_bound():
    """K_e = 100 N/m: Delta* = 5 cm, so eta = 5400 m^-2 gives eta Delta*^2 = 13.5 > 2; the normalised step holds."""
    # violated from 0.2 s after contact on
    fixed = _scenario_run("surface.stiffness=100", f"simulation_duration={T_C + 0.3}").metrics
    assert fixed["theorem2_bound_violations"] > 0
    normalized = _scenario_run("surface.stiffness=100", "force_loop.normalized_step=0.5",
                               f"simulation_duration={T_C + 0.7}").metrics
    assert normalized["theorem2_bound_violations"] == 0
    assert abs(normalized["stiffness_estimate_final_n_per_m"] - 100.0) < 1.0
    assert abs(normalized["contact_force_final_n"] - 5.0) < 0.05


def test_a_surface_stiffer_than_the_estimators_old_clamp():
    """K_e = 2 10^4 N/m, F_d = 10 N (Delta* = 0.5 mm) with the normalised step: inside the default range the
    estimate and the force converge and no update is clamped; with the clamp at 10^4 N/m (the former default)
    the estimate stops there and the run reports the clamped updates. The paper's estimator alone
    (measured_depth_margin null) then presses ~1.9x F_d: the steady state of x_d = x_e + F_d / K_hat + E with the
    target impedance's E = (F_d - f) / K_m; the default bounds the target by the depth the measured contact
    supports, x_e + (1 + m) F_d Delta / f, whose steady state lies 4 % over F_d."""
    stiff = ["surface.stiffness=20000", "force_loop.desired_force=10", "force_loop.normalized_step=0.5",
             f"simulation_duration={T_C + 1.0}"]
    m = _scenario_run(*stiff).metrics
    assert m["stiffness_clamped_updates"] == 0
    assert abs(m["stiffness_estimate_final_n_per_m"] - 2e4) < 0.01 * 2e4
    assert abs(m["contact_force_final_n"] - 10.0) < 0.05 * 10.0
    clamped = _scenario_run(*stiff, "force_loop.stiffness_max=1e4", "force_loop.measured_depth_margin=null").metrics
    assert clamped["stiffness_clamped_updates"] > 0 and clamped["stiffness_estimate_final_n_per_m"] == 1e4
    K_e, K_m, F_d = 2e4, 1.5e5, 10.0  # K_m: ForceLoopConfig.target_stiffness
    steady = K_e * (F_d / 1e4 + F_d / K_m) / (1.0 + K_e / K_m)  # 18.8 N
    assert clamped["contact_force_final_n"] == pytest.approx(steady, rel=0.03)
    bounded = _scenario_run(*stiff, "force_loop.stiffness_max=1e4").metrics
    m = 0.05  # ForceLoopConfig.measured_depth_margin
    steady = F_d * (1.0 + m + K_e / K_m) / (1.0 + K_e / K_m)  # 10.4 N
    assert bounded["stiffness_estimate_final_n_per_m"] == 1e4
    assert bounded["contact_force_final_n"] == pytest.approx(steady, rel=0.03)  # measured 10.34 N


def test_a_passage_through_the_singular_region_is_reported(caplog):
    """The run's metrics give the smallest manipulability and the time in the singularity guard's region; a run
    with time there logs a warning naming it and, when the force did not settle, the force it ended at (from the
    paper's start posture a plan along +x stretches the elbow: 0.33 N of 5 N at 6 s, measured)."""
    m = _scenario_run(f"simulation_duration={T_C + 0.5}").metrics
    assert m["manipulability_min"] > 2e-3 and m["singular_region_time_s"] == 0.0
    scenario = load_scenario(PAPER, [])
    assert not warn_of_singular_passage(scenario, m)
    stuck = dict(m, singular_region_time_s=2.9, manipulability_min=6e-4, force_settling_time_s=None,
                 contact_force_final_n=0.33)
    with caplog.at_level("WARNING", logger="drake_afc.simulation"):
        assert warn_of_singular_passage(scenario, stuck)
    assert "2.9 s in the singular region (manipulability down to 0.0006" in caplog.text
    assert "the force did not settle at F_d (final 0.33 N)" in caplog.text


def test_the_adaptive_loop_slides_along_a_tilted_surface_while_pressing():
    """A slide of 8 cm down a surface tilted 15 deg, from the default 0.5 s after the contact over 1 s: the
    AdaptiveFuzzy defaults at 1 kHz hold F_d within 1 % and the tool within 1 mm of the plan in the surface plane
    while it slides (measured: 0.027 N, 0.04 mm); the trajectory tube's rules are placed along the slide too (its
    last centre is the slide's end posture)."""
    tilt = np.deg2rad(15.0)
    slide = 0.08 * np.array([0.0, np.cos(tilt), np.sin(tilt)])  # in the plane of the normal below
    overrides = ["control_period=0.001", "output.record_replay=false", "force_loop.normalized_step=0.5",
                 f"surface.normal=[0, {np.sin(tilt)}, {-np.cos(tilt)}]", f"trajectory.slide={slide.tolist()}",
                 "trajectory.slide_duration=1.0", f"simulation_duration={T_C + 1.8}",
                 *APPROACH]
    result = simulate(load_scenario(PAPER, overrides))
    m = result.metrics
    assert m["first_contact_time_s"] == pytest.approx(T_C, abs=0.1)
    assert m["slide_force_error_max_n"] < 0.05 and m["slide_tangential_error_max_m"] < 1e-3
    assert m["max_joint_velocity_ratio"] < 1.0 and abs(m["contact_force_final_n"] - 5.0) < 0.01
    plan, projector = result.handles.plan, result.handles.projector
    np.testing.assert_allclose(plan.evaluate(plan.end_time).position, plan.end_position + slide, atol=1e-12)
    last_centre = result.handles.controller.premise.position_rules.centres[-1]
    reached = projector.compute(last_centre, np.zeros(7)).position
    assert np.linalg.norm(reached - plan.end_position) > 0.07  # the tube reaches along the slide
    ts = result.timeseries
    still = slide_metrics(dataclasses.replace(plan, slide=None), result.handles.surface_normal, ts["task_pose/t"],
                          ts["task_pose"], ts["desired_task_state"], ts["contact_wrench/t"],
                          -ts["contact_wrench"][:, :3] @ result.handles.surface_normal, 5.0)
    assert still == {"slide_tangential_error_max_m": None, "slide_force_error_max_n": None}  # no slide, no metric
