"""Sampled control (scenario ``control_period``): the torque is held between ticks and the adaptive weights are
discrete state advanced by one forward-Euler step of the same update laws per tick, normalised for the tick."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.primitives import ZeroOrderHold

from drake_afc.diagram import build_diagram
from drake_afc.math import compiled_law
from drake_afc.scenario import load_scenario
from drake_afc.simulation import simulate
from drake_afc.validation import ScenarioError

PAPER = "diagrams/paper_fig3.yaml"
SAMPLED_1KHZ = "diagrams/paper_fig3_sampled_1khz.yaml"


def test_the_sampled_weights_take_one_euler_step_of_the_continuous_update_law():
    h = 2e-4
    continuous, c_handles = build_diagram(load_scenario(PAPER))
    sampled, s_handles = build_diagram(load_scenario(PAPER, [f"control_period={h}"]))
    assert not any(isinstance(system, ZeroOrderHold) for system in sampled.GetSystems())  # the loop holds it
    c_root, s_root = continuous.CreateDefaultContext(), sampled.CreateDefaultContext()
    controller_c, loop = c_handles.controller, s_handles.controller
    assert loop.control_period == h
    assert loop.CreateDefaultContext().num_continuous_states() == 0
    assert loop.CreateDefaultContext().num_discrete_state_groups() == 2  # the held torque, the packed memory
    # The same state at t = 1.5 s (adaptation fully on): the Euler step is h times the continuous rates.
    for root in (c_root, s_root):
        root.SetTime(1.5)
    x0 = controller_c.initial_state()
    c_context = controller_c.GetMyContextFromRoot(c_root)
    s_context = loop.GetMyMutableContextFromRoot(s_root)
    # the continuous state is x / state_scale (its rates too); the discrete state is x
    assert controller_c.state_scale == 10.0
    rates = controller_c.state_scale * controller_c.EvalTimeDerivatives(c_context).CopyToVector()
    assert np.max(np.abs(rates)) > 0
    # the step is normalised for the tick (adaptive_law.tick_normalisation): the rows of every consequent's rate
    # mixed by P, which at this tick shortens the light rotational rows' step
    tick = loop.evaluate_tick(s_context)
    P = loop.core.tick_normalisation(tick.law.get_value(), tick.d)
    assert np.all(np.diag(P)[:3] > 0.5) and np.min(np.diag(P)[3:6]) < 0.9
    memory = loop.EvalUniquePeriodicDiscreteUpdate(s_context).get_vector(loop.memory_index).CopyToVector()
    normalised = loop.core.update_law.normalise(P, rates.copy())
    np.testing.assert_allclose(memory[loop.memory_layout["weights"]], x0 + h * normalised, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(loop.adaptive_state(s_context), x0)


def test_a_fast_sampled_loop_follows_the_continuous_one():
    overrides = ["simulation_duration=0.4", "output.record_replay=false"]
    continuous = simulate(load_scenario(PAPER, overrides))
    sampled = simulate(load_scenario(PAPER, overrides + ["control_period=0.0002"]))
    q_c, q_s = continuous.timeseries["state"][:, :7], sampled.timeseries["state"][:, :7]
    assert q_c.shape == q_s.shape
    # 0.2 ms of hold and Euler adaptation against the continuous law: the same motion to below 1e-3 rad (the
    # working set's damping, d Lambda_x with d = 1000 1/s in most rows, is 0.2 per 0.2 ms tick; measured 6.6e-4).
    assert np.max(np.abs(q_c - q_s)) < 1e-3
    assert np.max(np.abs(q_c - q_s)) > 0  # really a different (sampled) loop
    # The log at t = 0 holds the first tick's torque (the hold is latched before the first publish), so the
    # torque metrics see the torque of an initial error that enters as a step, at t = 0, as the continuous run does.
    step = ["simulation_duration=0.01", "output.record_replay=false", "trajectory.initial_error_correction=step"]
    continuous = simulate(load_scenario(PAPER, step))
    sampled = simulate(load_scenario(PAPER, step + ["control_period=0.0002"]))
    tau_c, tau_s = continuous.timeseries["commanded_torque"], sampled.timeseries["commanded_torque"]
    np.testing.assert_allclose(tau_s[0], tau_c[0], rtol=1e-9)
    limits = sampled.handles.sim.plant.GetEffortUpperLimits()
    first = float(np.max(np.abs(tau_c[0]) / limits))
    assert first > 0.1 and sampled.metrics["max_torque_ratio"] >= first * (1 - 1e-9)


@pytest.mark.parametrize("value", ["0", "-0.001", "0.5", ".nan"])
def test_an_out_of_range_control_period_is_rejected(value):
    with pytest.raises(ScenarioError, match="control_period"):
        load_scenario(PAPER, [f"control_period={value}"]).validate()


def test_the_1khz_scenario_is_paper_fig3_at_a_1ms_tick():
    """One gain set for both loops: the 1 kHz file is paper_fig3 with control_period = 1 ms, nothing else."""
    paper, sampled = load_scenario(PAPER), load_scenario(SAMPLED_1KHZ)
    assert paper.control_period is None and sampled.control_period == 1e-3
    assert yaml_dump_typed(dataclasses.replace(sampled, name=paper.name, control_period=None)) == yaml_dump_typed(paper)


def test_the_model_free_defaults_converge_at_1khz_and_diverge_without_the_damping_rate_limit():
    """Sampled at 1 kHz the model-free defaults converge as F1 and F5 ask (the tick normalisation keeps the
    rotational rows' adaptation stable: tests/test_tick_normalisation.py); without the damping rate limit the
    light wrist's damping mode (~4000 1/s) is faster than the tick, and the loop diverges (the guard's speed barrier
    off: it holds that run to 6.7x the limits)."""
    overrides = ["simulation_duration=1.2", "output.record_replay=false"]
    sampled = simulate(load_scenario(SAMPLED_1KHZ, overrides)).metrics
    assert sampled["max_joint_velocity_ratio"] < 1.0 and sampled["position_error_at_1s_m"] < 1e-3
    assert sampled["orientation_error_at_1s_rad"] < 0.01 and sampled["joint2_velocity_max_after_1s_rad_per_s"] < 0.02
    unlimited = simulate(load_scenario(SAMPLED_1KHZ, overrides + ["simulation_duration=0.8",
                                                                 "controller.damping.rate_limit=0",
                                                                 "singularity_guard.speed_barrier_rate=0",
                                                                 "max_wall_time=120"]))
    assert unlimited.metrics["max_joint_velocity_ratio"] > 10.0


def test_a_4ms_tick_holds_and_diverges_without_the_robust_slope_bound(monkeypatch):
    """At 4 ms the defaults hold over 2 s (the damping capped at 250 1/s, the boundary layer widened per row where
    delta_hat / phi would exceed the tick's share); with the layer left at phi the robust term's slope grows with
    delta_hat until the wrist rows pass the tick's bound and the loop diverges (at 1.7 s on paper_fig3; the guard's
    speed barrier off, which holds that run at 0.95x the limits)."""
    overrides = ["control_period=0.004", "output.log_period=0.004", "simulation_duration=2.0",
                 "output.record_replay=false", "max_wall_time=120"]
    held = simulate(load_scenario(PAPER, overrides)).metrics
    assert held["max_joint_velocity_ratio"] < 1.0
    monkeypatch.setattr(compiled_law, "set_layer_weights", lambda *args: None)  # the weights stay 0: phi
    unbounded = simulate(load_scenario(PAPER, overrides + ["singularity_guard.speed_barrier_rate=0"])).metrics
    assert unbounded["max_joint_velocity_ratio"] > 3.0


# A task of the generalisation sample (tools/generalisation_cases.py --seed 23, task_07): a 17 cm dive into a soft
# surface (K_e = 113 N/m, F_d = 19.7 N) from a posture where the self-motion hardly moves joint 2 (Z_2 ~ -1e-4)
# while the dive drives joint 2 at ~1 rad/s.
SOFT_DIVE = ["output.record_replay=false", "force_loop.normalized_step=0.5", "trajectory.contact_time=2.0",
             "robot.initial_joint_positions_deg=[-103.196, -26.435, 16.46, 102.072, -69.337, 77.549, 89.951]",
             "surface.stiffness=113.1", "force_loop.desired_force=19.66", "robot.payload_mass=1.478",
             "robot.link_mass_scale=[0.792, 1.176, 1.223, 1.142, 1.29, 0.866, 1.032]",
             "surface.normal=[-0.113607, -0.05858, -0.991797]", "max_wall_time=120",
             # the dive as fast as the joint limits allow (the approach bound of the hold alone): capped at 0.2 rad/s
             # of joint 2 (force_loop.approach_held_joint_speed) it no longer drives N2's division past the tick
             "force_loop.approach_held_joint_speed=null"]


def test_a_2ms_dive_past_z2_zero_holds_and_diverges_with_the_continuous_n2_damping(monkeypatch, caplog):
    """N2's v_r = -n / Z_2 (damped below z = 0.03) is a stiffness along the self-motion of sensitivity up to
    |n| |dZ_2/dxi| / z^2 ~ 2000 1/s on that dive: past the tick's bound h G < 2 at 2 ms. The sampled law widens z per
    tick (adaptive_law.tick_joint2_min_abs_z) and the run stays within the limits; with the continuous z the null
    row and the wrist diverge 0.2 s after contact (the guard's speed barrier off, which holds that run to 1.4x the
    limits)."""
    overrides = SOFT_DIVE + ["control_period=0.002", "output.log_period=0.002", "simulation_duration=2.6"]
    held = simulate(load_scenario(PAPER, overrides)).metrics
    assert held["max_joint_velocity_ratio"] < 1.0 and held["first_velocity_limit_violation_s"] is None
    monkeypatch.setattr(compiled_law, "set_joint2_slope", lambda *args: None)  # the slope stays 0: z = 0.03
    with caplog.at_level("WARNING", logger="drake_afc.simulation"):
        unbounded = simulate(load_scenario(PAPER, overrides + ["singularity_guard.speed_barrier_rate=0"])).metrics
    assert unbounded["max_joint_velocity_ratio"] > 3.0
    # the run says where a robot that stops at its first violation would have stopped
    when, joint = unbounded["first_velocity_limit_violation_s"], unbounded["first_velocity_limit_violation_joint"]
    assert 2.0 < when < 2.6 and joint in range(1, 8)
    assert f"joint {joint} exceeded its velocity limit at t = {when:.3f} s" in caplog.text


def test_the_sampled_law_caps_the_damping_rates_at_one_over_the_tick(caplog):
    """h d > 2 would grow a damping mode at rate d by 1 - h d per tick: the sampled law caps d_max and k_n at 1 / h
    (adaptive_law.tick_damping) and says so; at 1 kHz the defaults (1000 and 600 1/s) are left as they are."""
    with caplog.at_level("INFO", logger="drake_afc.diagram"):
        _, handles = build_diagram(load_scenario(PAPER, ["control_period=0.001"]))
    law = handles.controller.law
    assert (law.damping_rate_limit, law.damping[6]) == (1000.0, 600.0) and "caps the damping" not in caplog.text
    with caplog.at_level("INFO", logger="drake_afc.diagram"):
        _, handles = build_diagram(load_scenario(PAPER, ["control_period=0.004", "output.log_period=0.004"]))
    law = handles.controller.law
    assert (law.damping_rate_limit, law.damping[6]) == (250.0, 250.0)
    assert "caps the damping rates at 1 / h = 250 1/s (damping.rate_limit 1000 -> 250" in caplog.text
    _, handles = build_diagram(load_scenario(PAPER, ["control_period=0.004", "output.log_period=0.004",
                                                     "controller=!Oracle {}"]))
    assert handles.controller.law.damping_rate_limit == 250.0  # the same law without the estimates