"""The paper's scenario end to end (docs/method.md (Claims)): `drake-afc run diagrams/paper_fig3.yaml`,
read back from metrics.json (the defaults: a model-free start), plus the eta sweep of Figure 4 and a start from
another posture. Slow: CI runs this file with `-m slow`."""

import json

import numpy as np
import pytest

from drake_afc.cli import main
from drake_afc.metrics import overshoot_allowance, within_overshoot
from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate
from drake_afc.sweep import load_sweep, run_sweep
from drake_afc.task_view import FORCE_ARROW_PATH, FORCE_LABEL_PATH

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def paper_metrics(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_fig3")
    assert main(["run", "diagrams/paper_fig3.yaml", "--out", str(out), "--quiet"]) == 0
    return json.loads((out / "metrics.json").read_text()), out


def test_f1_initial_errors_converge_within_one_second(paper_metrics):
    m, _ = paper_metrics
    assert m["position_error_at_1s_m"] < 1e-3
    assert m["orientation_error_at_1s_rad"] < 0.01


def test_f2_f3_f4_contact_force_and_stiffness(paper_metrics):
    m, _ = paper_metrics
    assert m["first_contact_time_s"] == pytest.approx(3.0, abs=0.1)  # F2
    # F3: |f - F_d| < 0.25 N by t = 3.5 s (and it stays there: the settling time is to a 5 % = 0.25 N band)
    assert m["first_contact_time_s"] + m["force_settling_time_s"] <= 3.5
    assert abs(m["stiffness_estimate_final_n_per_m"] - 300.0) < 3.0  # F4
    assert m["max_torque_ratio"] <= 1.0  # D4: torques within the effort limits
    assert within_overshoot(m["force_overshoot_n"], m["desired_force_n"])  # F7 (measured 0.00 N)


def test_f5_joint_two_held_after_one_second(paper_metrics):
    m, _ = paper_metrics
    assert m["joint2_velocity_max_after_1s_rad_per_s"] < 0.02


def test_f6_joint_velocities_within_limits(paper_metrics):
    m, _ = paper_metrics
    assert m["max_joint_velocity_ratio"] <= 1.0


def test_replay_of_the_paper_run_holds_the_recorded_motion_and_contact(paper_metrics):
    from test_cli import recording_commands

    _, out = paper_metrics
    html = (out / "replay.html").read_text()
    assert "<script src=" not in html
    commands = recording_commands(html)
    animation = [blob for blob in commands.split(b"set_animation")[1:]]
    assert animation, "no animation in the replay"
    # the measured force as drake_afc.task_view draws it (the arrow and its label), and the arm's meshes
    assert FORCE_ARROW_PATH.encode() in commands and FORCE_LABEL_PATH.encode() in commands
    assert b"iiwa_link_7" in commands


def test_fig4_sweep_trend_and_the_above_bound_case(tmp_path):
    """docs/method.md (Claims): K_e-estimate settling time decreases over the first three eta; the above-bound case diverges."""
    sweep = load_sweep("diagrams/paper_fig4_eta_sweep.yaml")
    sweep.overrides.append("simulation_duration=4.5")
    rows = {row["case"]: row for row in run_sweep(sweep, tmp_path, workers=2, quiet=True)}
    assert all(row["status"] == "ok" for row in rows.values())
    settle = [rows[name].get("stiffness_settling_time_s") for name in ("eta_0.02", "eta_0.1", "eta_0.5")]
    settle = [float("inf") if s is None else s for s in settle]
    assert settle[0] > settle[1] > settle[2]
    assert rows["eta_2.5_above_bound"]["stiffness_settling_time_s"] is None
    assert rows["eta_2.5_above_bound"]["theorem2_bound_violations"] > 0
    # Why no force overshoot below the bound (docs/paper.md): K_hat approaches K_e = 300 N/m from above and never
    # dips below it (measured: min 299.99 N/m at every eta below the bound), so x_hat* never lies too deep.
    for name in ("eta_0.1", "eta_0.5", "eta_1.5"):
        assert float(rows[name]["stiffness_estimate_min_n_per_m"]) > 299.5
        assert float(rows[name]["force_overshoot_n"]) < 0.01
    assert (tmp_path / "figures" / "fig4_a_stiffness_estimate.png").is_file()


def test_strict_policy_stops_the_above_bound_case_with_the_bound_error():
    scenario = load_scenario("diagrams/paper_fig3.yaml", ["force_loop.eta=9000", "force_loop.bound_policy=strict",
                                                          "output.record_replay=false", "simulation_duration=3.6"])
    with pytest.raises(RuntimeError, match=r"eta = 9000 m\^-2 >= 2/Delta\^2"):
        simulate(scenario)


def _assert_f1_to_f6(m: dict) -> None:
    """The claims F1-F7 of docs/method.md ("Claims") on a paper_fig3-like run's metrics (contact at 3 s, K_e 300)."""
    assert m["position_error_at_1s_m"] < 1e-3 and m["orientation_error_at_1s_rad"] < 0.01  # F1
    assert m["first_contact_time_s"] == pytest.approx(3.0, abs=0.1)  # F2
    assert m["first_contact_time_s"] + m["force_settling_time_s"] <= 3.5  # F3
    assert abs(m["stiffness_estimate_final_n_per_m"] - 300.0) < 3.0  # F4
    assert m["joint2_velocity_max_after_1s_rad_per_s"] < 0.02  # F5
    assert m["max_joint_velocity_ratio"] <= 1.0 and m["max_torque_ratio"] <= 1.0  # F6
    assert within_overshoot(m["force_overshoot_n"], m["desired_force_n"])  # F7


def test_the_1khz_sampled_scenario_meets_f1_to_f6():
    """diagrams/paper_fig3_sampled_1khz.yaml: the same model-free defaults as a 1 kHz loop (torque held between
    ticks, the weights advanced once per tick by the normalised step) meet the same claims as the continuous law."""
    m = simulate(load_scenario("diagrams/paper_fig3_sampled_1khz.yaml", ["output.record_replay=false"])).metrics
    _assert_f1_to_f6(m)


@pytest.mark.parametrize("period", [0.0005, 0.002, 0.003])
def test_the_model_free_defaults_meet_f1_to_f6_at_other_ticks(period):
    """The sampled law is the tick's, not tuned to 1 ms: 2 kHz, 500 Hz and 333 Hz meet the claims too (the damping
    rates capped at 1 / h, the robust term's slope bounded by the tick: docs/method.md, "Sampled law")."""
    m = simulate(load_scenario("diagrams/paper_fig3.yaml", [f"control_period={period}", f"output.log_period={period}",
                                                            "output.record_replay=false"])).metrics
    _assert_f1_to_f6(m)


@pytest.mark.parametrize("period", [0.004, 0.005])
def test_longer_ticks_meet_f2_to_f6_and_track_slower(period):
    """250 and 200 Hz: with the damping rates capped at 1 / h the tracking is slower, so F1's orientation error at
    1 s is missed (0.0125 and 0.018 rad against 0.01), but nothing diverges and every other claim holds."""
    m = simulate(load_scenario("diagrams/paper_fig3.yaml", [f"control_period={period}", f"output.log_period={period}",
                                                            "output.record_replay=false"])).metrics
    assert m["position_error_at_1s_m"] < 1e-3 and m["orientation_error_at_1s_rad"] < 0.025
    assert abs(m["first_contact_time_s"] - 3.0) < 0.1  # F2
    assert m["first_contact_time_s"] + m["force_settling_time_s"] <= 3.5  # F3
    assert abs(m["stiffness_estimate_final_n_per_m"] - 300.0) < 3.0  # F4
    assert m["joint2_velocity_max_after_1s_rad_per_s"] < 0.02  # F5
    assert m["max_joint_velocity_ratio"] <= 1.0 and m["max_torque_ratio"] <= 1.0  # F6


# A start posture of the generalisation sample (task_03 of tools/generalisation_cases.py, manipulability 0.060),
# with the paper's task: the same plan shape, initial error, surface and force.
OTHER_POSTURE = "robot.initial_joint_positions_deg=[90.675, -58.181, -137.081, -20.617, -92.255, -88.398, 25.305]"


def test_the_model_free_default_meets_f1_to_f6_from_another_start_posture():
    """The defaults start without a model (zero weights); from another posture they meet the claims as on
    paper_fig3."""
    m = simulate(load_scenario("diagrams/paper_fig3.yaml", ["output.record_replay=false", OTHER_POSTURE])).metrics
    _assert_f1_to_f6(m)


# A soft surface pressed hard (task_16 of the generalisation sample: K_e = 205 N/m, F_d = 14.8 N, so x_hat* lies
# 72 mm inside it; payload 2.5 kg and link-mass errors unknown to the controller).
SOFT_SURFACE = ["robot.initial_joint_positions_deg=[59.888, -65.776, 144.382, 36.969, 9.552, 73.694, -4.246]",
                "surface.stiffness=205.2", "force_loop.desired_force=14.81", "robot.payload_mass=2.532",
                "robot.link_mass_scale=[1.107, 0.921, 1.045, 1.038, 1.262, 0.933, 0.799]",
                "surface.normal=[-0.008594, 0.165149, -0.986231]", "force_loop.normalized_step=0.5",
                "trajectory.contact_time=2.0", "simulation_duration=3.5", "output.record_replay=false"]


def test_the_force_loop_dives_into_a_soft_surface_within_the_joint_limits():
    """The approach speed bound: the filter moved x_d at 0.67 m/s into the surface without it (joints at 0.97 of
    their limits, joint 2 at 0.40 rad/s); bounded, joint 2 stays below 0.05 rad/s after contact, the joints below
    0.9 of their limits, and the force settles within 0.5 s."""
    result = simulate(load_scenario("diagrams/paper_fig3.yaml", SOFT_SURFACE))
    m, ts = result.metrics, result.timeseries
    after_contact = ts["state/t"] >= m["first_contact_time_s"]
    assert np.max(np.abs(ts["state"][after_contact, 8])) < 0.05  # joint 2
    assert m["max_joint_velocity_ratio"] <= 0.9 and m["max_torque_ratio"] <= 1.0
    assert m["force_settling_time_s"] <= 0.5 and abs(m["contact_force_final_n"] - 14.81) < 0.05


# A start posture where the model-free null-space estimate learns slowly (task_09 of the generalisation sample:
# link-mass errors unknown to the controller, a stiff tilted surface).
SLOW_NULL_LEARNING = ["robot.initial_joint_positions_deg=[-34.252, -94.415, 69.12, -89.042, -32.102, 80.681, -8.725]",
                      "surface.stiffness=6770.9", "force_loop.desired_force=4.29", "robot.payload_mass=0.221",
                      "robot.link_mass_scale=[0.742, 1.221, 1.08, 0.998, 0.798, 1.104, 0.891]",
                      "surface.normal=[0.031271, -0.311639, -0.949686]", "force_loop.normalized_step=0.5",
                      "trajectory.contact_time=2.0", "simulation_duration=3.5", "output.record_replay=false"]


def test_the_yielding_hold_target_keeps_joint_2_still_while_the_null_estimate_learns():
    """N2's position term (lambda_2 > 0, the target yielding to what the limits force): without it
    (null_task.joint2_gain = 0, a velocity hold) joint 2 drifts during the descent while the model-free estimate of
    the null-space dynamics learns (measured 0.019 rad/s after 1 s); with it the drift becomes a small position
    offset (0.007 rad/s)."""
    m = simulate(load_scenario("diagrams/paper_fig3.yaml", SLOW_NULL_LEARNING)).metrics
    assert m["joint2_velocity_max_after_1s_rad_per_s"] < 0.01
    assert m["max_joint_velocity_ratio"] <= 1.0 and m["max_torque_ratio"] <= 1.0
    velocity_hold = simulate(load_scenario("diagrams/paper_fig3.yaml",
                                           [*SLOW_NULL_LEARNING, "controller.null_task.joint2_gain=0"])).metrics
    assert velocity_hold["joint2_velocity_max_after_1s_rad_per_s"] > 2.0 * m["joint2_velocity_max_after_1s_rad_per_s"]


def test_a_stiff_surface_is_pressed_without_overshoot_from_an_estimate_below_it():
    """K_hat(0) = 500 N/m below K_e = 6771 N/m (task_09 of the generalisation sample): x_hat* lies 8.6 mm deep where
    0.63 mm give F_d. The filter's target is bounded by the depth the measured contact supports
    (force_loop.measured_depth_margin), so the force stays within F7's allowance and settles in the band; without
    the bound it peaks 57 % over F_d (measured 2.47 N over 4.29 N)."""
    m = simulate(load_scenario("diagrams/paper_fig3.yaml", SLOW_NULL_LEARNING)).metrics
    assert m["stiffness_estimate_min_n_per_m"] == 500.0  # from below: K_hat rises to K_e
    assert within_overshoot(m["force_overshoot_n"], 4.29) and m["force_settling_time_s"] <= 0.5
    unbounded = simulate(load_scenario("diagrams/paper_fig3.yaml",
                                       [*SLOW_NULL_LEARNING, "force_loop.measured_depth_margin=null"])).metrics
    assert unbounded["force_overshoot_n"] > 2.0 * overshoot_allowance(4.29)


# A passage through the wrist's q6 = 0 (task_05 of the generalisation sample: joints 5 and 7 counter-rotate, a
# light mode that J hardly sees; link-mass errors unknown to the controller, a tilted surface).
WRIST_PASSAGE = ["robot.initial_joint_positions_deg=[-26.654, 68.714, 38.711, 99.161, -39.962, 11.364, 29.586]",
                 "surface.stiffness=650.2", "force_loop.desired_force=18.38", "robot.payload_mass=0.129",
                 "robot.link_mass_scale=[1.194, 0.949, 1.198, 0.706, 0.919, 0.747, 1.092]",
                 "surface.normal=[0.17816, 0.231099, -0.956479]", "force_loop.normalized_step=0.5",
                 "trajectory.contact_time=2.0", "simulation_duration=3.5", "output.record_replay=false",
                 # the hold during the correction, which passes q6 = 0 (auto corrects with the speed-weighted
                 # self-motion from here, which keeps the wrist away from it)
                 "controller.correction.null_motion=none"]


def test_the_damping_rate_floor_keeps_a_wrist_singular_passage_within_the_velocity_limits():
    """The task rows' damping floor d_min Lambda_x (adaptive_law.bounded_rate_task_damping): without it
    (damping.rate_floor = 0) the model-free start spins joints 5 and 7 past twice their limits where q6 passes 0
    (the guard's speed barrier off: it holds that run at 0.95x the limits); with it every joint stays within its limit
    and the force settles within 0.5 s."""
    m = simulate(load_scenario("diagrams/paper_fig3.yaml", WRIST_PASSAGE)).metrics
    assert m["max_joint_velocity_ratio"] <= 1.0 and m["max_torque_ratio"] <= 1.0
    assert m["force_settling_time_s"] <= 0.5
    unfloored = simulate(load_scenario("diagrams/paper_fig3.yaml",
                                       [*WRIST_PASSAGE, "controller.damping.rate_floor=0",
                                        "singularity_guard.speed_barrier_rate=0"])).metrics
    assert unfloored["max_joint_velocity_ratio"] > 2.0


# A start posture from which Jbar's motion corrects the initial error slowly (task_12 of the generalisation
# sample: 1.45 s with joint 2 held, 0.64 s with the speed-weighted self-motion, the limits allow 0.31 s).
SLOW_HELD_CORRECTION = ["robot.initial_joint_positions_deg=[44.69, 24.049, -130.443, -54.776, 22.76, -22.856, 154.988]",
                        "surface.stiffness=1513.3", "force_loop.desired_force=14.53", "robot.payload_mass=0.41",
                        "robot.link_mass_scale=[0.888, 1.13, 1.241, 0.905, 0.843, 1.193, 1.051]",
                        "surface.normal=[0.183014, 0.258698, -0.948463]", "force_loop.normalized_step=0.5",
                        "trajectory.contact_time=2.0", "simulation_duration=3.5", "output.record_replay=false"]


def test_auto_corrects_a_slow_held_correction_within_one_second_and_then_holds_joint_2():
    """correction.null_motion: auto (the default) gives up the hold during a correction that holding makes slow:
    the model-free start then meets F1 at 1 s and stays within the velocity and torque limits; with the hold
    throughout ("none") e_o(1 s) misses F1. After 1 s joint 2 moves only as fast as the task motion makes
    unavoidable, the measured one and the plan's (F5: the plan's own approach to the surface counted as the plan's,
    drake_afc.metrics.planned_task_velocity)."""
    m = simulate(load_scenario("diagrams/paper_fig3.yaml", SLOW_HELD_CORRECTION)).metrics
    assert m["initial_error_correction_null_motion"] == "speed_weighted"
    assert m["position_error_at_1s_m"] < 1e-3 and m["orientation_error_at_1s_rad"] < 0.01  # measured 0.05 mm, 0.0012
    assert m["joint2_velocity_excess_max_after_1s_rad_per_s"] < 0.02  # measured 0.008
    assert m["joint2_velocity_excess_over_plan_max_after_1s_rad_per_s"] < 0.02  # measured 0.0197: F5 met
    assert m["max_joint_velocity_ratio"] <= 1.0 and m["max_torque_ratio"] <= 1.0  # measured 0.89, 0.23
    assert m["force_settling_time_s"] <= 0.5
    held = simulate(load_scenario("diagrams/paper_fig3.yaml",
                                  [*SLOW_HELD_CORRECTION, "controller.correction.null_motion=none"])).metrics
    assert held["initial_error_correction_null_motion"] == "none"
    assert held["orientation_error_at_1s_rad"] > 0.01  # measured 0.087: the correction still runs at 1 s
