"""Faults during a run (drake_afc/math/faults.py): sensor dropout, loss of contact, a singular start.

Unit tests of the pure functions and of the systems, then short closed-loop runs of paper_fig3 with the
contact moved to t_c = 1 s (a 3 cm descent) so that a fault can happen in contact within ~2 s.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_afc.diagram import build_diagram

from drake_afc.scenario_plan import nominal_plan_for
from drake_afc.math.adaptive_law import control_force
from drake_afc.math.decomposition import residual_velocity, singularity_damping_torque
from drake_afc.math.faults import (
    FaultsConfig,
    SensorDropout,
    SurfaceRetraction,
    dropout_sample,
    finite_wrench,
    in_window,
)
from drake_afc.math.force_loop import (
    ForceLoopConfig,
    impedance_force,
    rollback_length,
    supervise_contact,
)
from drake_afc.math.joint_motion import (
    plan_joint_motion,
    pre_pass_options,
    velocity_limit_scale,
)
from drake_afc.math.task_state import DesiredTaskState, normal_force, pack_task_pose
from drake_afc.plant_builder import (
    TIP_RADIUS,
    TOOL_FRAME,
    add_simulation_plant,
    build_nominal_plant,
    set_surface_offset,
)
from drake_afc.scenario import _default_plant_config, load_scenario
from drake_afc.simulation import simulate, timed_context_edits
from drake_afc.station_config import RobotConfig, SurfaceConfig
from drake_afc.systems.force_sensor import ForceSensor
from drake_afc.systems.projector import TaskNullSpaceProjector
from drake_afc.systems.reference_controller import operational_space_task_force
from drake_afc.systems.stiffness_estimator import StiffnessEstimator
from drake_afc.systems.trajectory_adapter import TrajectoryAdapter
from drake_afc.validation import ScenarioError

PAPER_FIG3 = "diagrams/paper_fig3.yaml"
N_DOWN = np.array([0.0, 0.0, -1.0])
P_E = np.array([0.4, 0.1, 0.3])
Q_PAPER = np.deg2rad([10, 20, 30, 10, 50, 60, 70])
# paper_fig3 with the contact at 1 s after a 3 cm descent (the initial error is corrected by then).
EARLY_CONTACT = ["output.record_replay=false", "trajectory.contact_time=1.0", "trajectory.descent=0.03"]


def wrench_for_force(f: float, n=N_DOWN) -> np.ndarray:
    return np.concatenate([-f * np.asarray(n), [0.01, -0.02, 0.03]])


def pose_at_penetration(delta: float, n=N_DOWN) -> np.ndarray:
    return pack_task_pose(P_E + delta * np.asarray(n), np.eye(3))


# =========================================================================================================
# Configuration


def test_defaults_have_no_fault_and_load_from_yaml():
    assert FaultsConfig() == FaultsConfig(None, None)
    assert load_scenario(PAPER_FIG3).faults == FaultsConfig()
    config = yaml_load_typed(schema=FaultsConfig, data=(
        "sensor_dropout: {start_time: 1.5, duration: 0.2, mode: freeze}\n"
        "surface_retraction: {start_time: 1.6, distance: 0.03, duration: 0.4}\n"))
    assert config.sensor_dropout == SensorDropout(1.5, 0.2, "freeze")
    assert config.surface_retraction == SurfaceRetraction(start_time=1.6, distance=0.03, duration=0.4)
    assert config.surface_retraction.return_time() == pytest.approx(2.0)
    scenario = load_scenario(PAPER_FIG3, ["faults.sensor_dropout={start_time: 2.0, duration: 0.1}"])
    assert scenario.faults.sensor_dropout == SensorDropout(2.0, 0.1, "nan")


@pytest.mark.parametrize("override, message", [
    ("faults.sensor_dropout={start_time: 0.0}", "faults.sensor_dropout.start_time must be > 0 s, got 0.0"),
    ("faults.sensor_dropout={duration: -1.0}", "faults.sensor_dropout.duration must be > 0 s, got -1.0"),
    ("faults.sensor_dropout={mode: zero}", "faults.sensor_dropout.mode must be one of 'nan', 'freeze', got 'zero'"),
    ("faults.surface_retraction={distance: 0.0}", "faults.surface_retraction.distance must be in (0, 1] m, got 0.0"),
    ("faults.surface_retraction={distance: 2.0}", "faults.surface_retraction.distance must be in (0, 1] m, got 2.0"),
    ("faults.surface_retraction={duration: 0.0}", "faults.surface_retraction.duration must be > 0 s, got 0.0"),
    ("faults.surface_retraction={start_time: .nan}", "faults.surface_retraction.start_time must be > 0 s, got nan"),
])
def test_invalid_fault_fields_are_named(override, message):
    with pytest.raises(ScenarioError) as error:
        load_scenario(PAPER_FIG3, [override]).validate()
    assert message in str(error.value)


@pytest.mark.parametrize("field, value", [("contact_loss_rollback", -0.01), ("recontact_delay", -1.0)])
def test_contact_supervision_fields_are_validated(field, value):
    with pytest.raises(ValueError, match=rf"force_loop\.{field} must be >= 0 s, got {value}"):
        ForceLoopConfig(**{field: value}).validate()


# =========================================================================================================
# Pure functions


def test_dropout_sample_inside_and_outside_the_window():
    measured, previous = np.arange(6.0), -np.arange(6.0)
    nan = SensorDropout(start_time=1.0, duration=0.5, mode="nan")
    freeze = SensorDropout(start_time=1.0, duration=0.5, mode="freeze")
    for t in (0.999, 1.5, 2.0):  # the window is [1.0, 1.5)
        np.testing.assert_array_equal(dropout_sample(measured, previous, t, nan), measured)
        np.testing.assert_array_equal(dropout_sample(measured, previous, t, freeze), measured)
    for t in (1.0, 1.25, 1.4999):
        assert np.all(np.isnan(dropout_sample(measured, previous, t, nan)))
        np.testing.assert_array_equal(dropout_sample(measured, previous, t, freeze), previous)
    np.testing.assert_array_equal(dropout_sample(measured, previous, 1.2, None), measured)
    assert in_window(1.0, 1.0, 0.5) and not in_window(1.5, 1.0, 0.5)


def test_finite_wrench_and_impedance_force():
    w = np.arange(6.0)
    np.testing.assert_array_equal(finite_wrench(w), w)
    for bad in (np.nan, np.inf, -np.inf):
        assert finite_wrench(np.where(np.arange(6) == 3, bad, w)) is None
    assert impedance_force(None, 5.0) == 5.0  # no measurement: no force error
    assert impedance_force(3.2, 5.0) == 3.2


def test_supervise_contact_first_contact_loss_and_recontact():
    f_on, delay = 0.05, 0.1
    # first contact of the run: update at once
    s = supervise_contact(1.0, 1.0, f_on, False, False, math.inf, delay)
    assert s.in_contact and s.update and not s.lost and not s.rollback and s.contact_since == 1.0
    s = supervise_contact(5.0, 1.5, f_on, True, False, 1.0, delay)
    assert s.update and s.contact_since == 1.0
    # loss: roll back once, then hold
    s = supervise_contact(0.01, 1.6, f_on, True, False, 1.0, delay)
    assert s.rollback and s.lost and not s.update and not s.in_contact
    s = supervise_contact(0.0, 1.7, f_on, False, True, math.inf, delay)
    assert not s.rollback and s.lost and not s.update
    # re-contact: no update until f > f_on has held for the delay
    s = supervise_contact(2.0, 2.0, f_on, False, True, math.inf, delay)
    assert s.in_contact and s.lost and not s.update and s.contact_since == 2.0
    s = supervise_contact(4.0, 2.05, f_on, True, True, 2.0, delay)
    assert s.lost and not s.update
    s = supervise_contact(5.0, 2.1, f_on, True, True, 2.0, delay)
    assert s.update and not s.lost
    assert rollback_length(ForceLoopConfig(contact_loss_rollback=0.05, update_period=0.01)) == 5
    assert rollback_length(ForceLoopConfig(contact_loss_rollback=0.0)) == 0


def test_controllers_drop_a_non_finite_wrench():
    ff, s, k = np.arange(7.0), np.full(7, 0.1), np.full(7, 2.0)
    nan_wrench = np.full(6, np.nan)
    np.testing.assert_array_equal(control_force(ff, s, k, nan_wrench), control_force(ff, s, k, None))
    assert not np.allclose(control_force(ff, s, k, np.ones(6)), control_force(ff, s, k, None))

    projector = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)
    d = projector.compute(Q_PAPER, np.zeros(7))
    desired = DesiredTaskState(position=d.position + 0.01, rotation=d.rotation, linear_velocity=np.zeros(3),
                               angular_velocity=np.zeros(3), linear_acceleration=np.zeros(3),
                               angular_acceleration=np.zeros(3))
    gains = dict(kp_position=100.0, kp_orientation=100.0, kd_position=20.0, kd_orientation=20.0, q_ref=Q_PAPER,
                 null_stiffness=10.0, null_damping=5.0, normal=N_DOWN, press_weight=0.0, press_force=5.0,
                 normal_damping=10.0)
    with_nan = operational_space_task_force(d, desired, contact_wrench=nan_wrench, **gains)
    assert np.all(np.isfinite(with_nan))
    np.testing.assert_array_equal(with_nan, operational_space_task_force(d, desired, contact_wrench=None, **gains))


# =========================================================================================================
# Systems


def _pressed_sensor(dropout):
    """The arm at q(0), the plane 1 cm above the tip, a noisy sensor (every sample differs) with ``dropout``."""
    probe_builder = DiagramBuilder()
    probe = add_simulation_plant(probe_builder, _default_plant_config(), RobotConfig(), SurfaceConfig(), [0, 0, -5])
    ctx = probe.plant.CreateDefaultContext()
    probe.plant.SetPositions(ctx, probe.arm, Q_PAPER)
    top = probe.tool_frame.CalcPoseInWorld(ctx).translation() - np.array([0, 0, TIP_RADIUS - 0.01])
    builder = DiagramBuilder()
    sim = add_simulation_plant(builder, _default_plant_config(), RobotConfig(), SurfaceConfig(), top)
    sensor = builder.AddSystem(ForceSensor(sim.tip_body.index(), sim.tool_frame.GetFixedPoseInBodyFrame().translation(),
                                           noise_std=0.2, seed=3, sample_period=1e-3, dropout=dropout))
    builder.Connect(sim.plant.get_contact_results_output_port(), sensor.GetInputPort("contact_results"))
    builder.Connect(sim.plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sim.plant.SetPositions(sim.plant.GetMyMutableContextFromRoot(context), sim.arm, Q_PAPER)
    return diagram, context, sensor


@pytest.mark.parametrize("mode", ["nan", "freeze"])
def test_sensor_dropout_window(mode):
    diagram, context, sensor = _pressed_sensor(SensorDropout(start_time=0.0035, duration=0.003, mode=mode))
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    port = sensor.GetOutputPort("contact_wrench")
    samples = {}
    for k in range(1, 9):  # samples at 1..8 ms; the window [3.5, 6.5) ms holds the samples at 4, 5, 6 ms
        simulator.AdvanceTo(k * 1e-3 + 2e-4)
        samples[k] = port.Eval(sensor.GetMyContextFromRoot(context)).copy()
    assert all(np.all(np.isfinite(samples[k])) for k in (1, 2, 3, 7, 8))
    assert normal_force(samples[3], N_DOWN) > 1.0  # in contact
    assert not np.array_equal(samples[7], samples[3]) and not np.array_equal(samples[8], samples[7])
    for k in (4, 5, 6):
        if mode == "nan":
            assert np.all(np.isnan(samples[k]))
        else:
            np.testing.assert_array_equal(samples[k], samples[3])


def _estimator_step(system, context, t, f, delta):
    """One update of the estimator at time t with the normal force f and penetration delta; K_hat after it."""
    context.SetTime(t)
    system.GetInputPort("contact_wrench").FixValue(context, wrench_for_force(f) if f is not None
                                                    else np.full(6, np.nan))
    system.GetInputPort("task_pose").FixValue(context, pose_at_penetration(delta))
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
    return system.GetOutputPort("stiffness_estimate").Eval(context)[0]


def test_estimator_holds_the_estimate_over_a_nan_window_and_reports_it():
    system = StiffnessEstimator(ForceLoopConfig(eta=1800.0), N_DOWN, P_E)
    context = system.CreateDefaultContext()
    delta = 1.0 / 60.0
    estimates = [_estimator_step(system, context, 0.01 * k, 300.0 * delta, delta) for k in range(5)]
    assert estimates[-1] < estimates[0] < 500.0  # learning
    status = system.GetOutputPort("measurement_status")
    assert list(status.Eval(context)) == [0.0, 0.0]
    held = [_estimator_step(system, context, 0.05 + 0.01 * k, None, delta) for k in range(4)]
    assert held == [estimates[-1]] * 4
    assert list(status.Eval(context)) == [1.0, 4.0]
    assert system.GetOutputPort("estimator_status").Eval(context)[0] == 5  # no update counted
    after = _estimator_step(system, context, 0.09, 300.0 * delta, delta)
    assert after < estimates[-1] and list(status.Eval(context)) == [0.0, 4.0]


def test_estimator_rolls_back_on_contact_loss_and_waits_after_recontact():
    config = ForceLoopConfig(eta=1800.0, contact_loss_rollback=0.03, recontact_delay=0.05)
    system = StiffnessEstimator(config, N_DOWN, P_E)
    context = system.CreateDefaultContext()
    delta, t = 1.0 / 60.0, 0.0
    for _ in range(30):  # converge on K_e = 300
        K_steady = _estimator_step(system, context, t, 300.0 * delta, delta)
        t += 0.01
    assert K_steady == pytest.approx(300.0, abs=1e-3)
    for f in (3.0, 1.0, 0.2):  # the surface moves away: the force collapses at the same penetration
        K_falling = _estimator_step(system, context, t, f, delta)
        t += 0.01
    assert K_falling < 0.5 * K_steady  # what the gradient step makes of it
    K_lost = _estimator_step(system, context, t, 0.0, delta)  # the loss: rolled back 3 updates
    t += 0.01
    assert K_lost == pytest.approx(K_steady, abs=1e-9)
    assert _estimator_step(system, context, t, 0.0, delta) == K_lost  # held out of contact
    t += 0.01
    # Re-contact with an inconsistent penetration (the surface is still coming back): no update for 50 ms.
    for k in range(5):
        assert _estimator_step(system, context, t, 1.0, delta) == K_lost
        t += 0.01
    assert _estimator_step(system, context, t, 1.0, delta) != K_lost  # updates resume


def test_adapter_does_not_switch_on_nan_and_stays_finite():
    config = ForceLoopConfig()
    adapter = TrajectoryAdapter(config, N_DOWN, P_E, activation_time=3.0)
    context = adapter.CreateDefaultContext()
    nominal = DesiredTaskState(position=P_E - 0.01 * N_DOWN, rotation=np.eye(3), linear_velocity=np.zeros(3),
                               angular_velocity=np.zeros(3), linear_acceleration=np.zeros(3),
                               angular_acceleration=np.zeros(3)).pack()
    adapter.GetInputPort("nominal_task_state").FixValue(context, nominal)
    adapter.GetInputPort("stiffness_estimate").FixValue(context, [300.0])
    adapter.GetInputPort("contact_wrench").FixValue(context, np.full(6, np.nan))
    context.SetTime(1.0)
    scratch = context.Clone()
    adapter.CalcForcedUnrestrictedUpdate(context, scratch.get_mutable_state())  # the activation check
    context.SetTimeStateAndParametersFrom(scratch)
    assert not adapter.is_active(context)
    np.testing.assert_array_equal(adapter.GetOutputPort("desired_task_state").Eval(context), nominal)
    loop = adapter.GetOutputPort("force_loop_state").Eval(context)
    assert loop[0] == 0.0 and math.isnan(loop[4])

    # Active, no measurement: the impedance sees no force error (f = F_d), so it relaxes; never a NaN.
    context.get_mutable_discrete_state(0).SetFromVector([1.0, 1.0, 0.0])
    context.SetContinuousState([-0.29, 0.0, 2e-5, 0.0])
    derivatives = adapter.EvalTimeDerivatives(context).CopyToVector()
    assert np.all(np.isfinite(derivatives))
    assert np.all(np.isfinite(adapter.GetOutputPort("desired_task_state").Eval(context)))
    adapter.GetInputPort("contact_wrench").FixValue(context, wrench_for_force(config.desired_force))
    np.testing.assert_allclose(adapter.EvalTimeDerivatives(context).CopyToVector(), derivatives)


# =========================================================================================================
# The movable surface


def test_default_diagram_keeps_the_surface_welded():
    scenario = load_scenario(PAPER_FIG3, ["output.record_replay=false"])
    _, handles = build_diagram(scenario)
    assert handles.sim.plant.num_positions() == 7 and handles.sim.surface_anchor is None
    assert timed_context_edits(scenario, handles) == []
    with pytest.raises(ValueError, match="the surface is welded"):
        set_surface_offset(handles.sim, None, 0.01)

    moving = load_scenario(PAPER_FIG3, ["output.record_replay=false", "surface.stiffness_step_time=4.0",
                                        "surface.stiffness_after_step=600",
                                        "faults.surface_retraction={start_time: 1.0, duration: 0.5}"])
    _, handles = build_diagram(moving)
    assert handles.sim.plant.num_positions() == 8
    assert [t for t, _ in timed_context_edits(moving, handles)] == [1.0, 1.5, 4.0]


def test_surface_follows_its_moved_rest_position():
    builder = DiagramBuilder()
    sim = add_simulation_plant(builder, _default_plant_config(), RobotConfig(), SurfaceConfig(), [0.0, 0.0, -5.0],
                               movable_surface=True)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    slide = sim.plant.GetJointByName("surface_slide")
    plant_context = sim.plant.GetMyContextFromRoot(context)
    top = lambda: sim.surface_body.EvalPoseInWorld(plant_context).translation()  # noqa: E731
    np.testing.assert_allclose(top(), [0.0, 0.0, -5.0], atol=1e-12)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.1)
    np.testing.assert_allclose(top(), [0.0, 0.0, -5.0], atol=1e-9)  # no sag: its gravity is off
    set_surface_offset(sim, context, 0.04)  # 4 cm along the normal (down), away from the tool
    simulator.AdvanceTo(0.12)
    moving = top()[2]
    assert -5.04 < moving < -5.0  # on its way, not a jump
    simulator.AdvanceTo(0.2)
    assert top()[2] == pytest.approx(-5.04, abs=2e-4) and slide.get_translation(plant_context) < 0
    set_surface_offset(sim, context, 0.0)
    simulator.AdvanceTo(0.3)
    assert top()[2] == pytest.approx(-5.0, abs=2e-4)


# =========================================================================================================
# Closed loop (paper_fig3, AdaptiveFuzzy, contact at 1 s)


def _normal_force_series(ts):
    """(sample times (s), normal force f = -n^T force (N)) of a run's logged contact wrench."""
    return ts["contact_wrench/t"], -ts["contact_wrench"][:, :3] @ N_DOWN


def _early_contact_run(duration: float, fault: str):
    """The early-contact paper scenario for ``duration`` s with one ``faults.`` override; returns its timeseries."""
    return simulate(load_scenario(PAPER_FIG3, EARLY_CONTACT + [f"simulation_duration={duration}", fault])).timeseries


def test_nan_dropout_in_contact_holds_the_estimate_and_the_loop_stays_stable():
    ts = _early_contact_run(2.0, "faults.sensor_dropout={start_time: 1.5, duration: 0.2, mode: nan}")
    t, f = _normal_force_series(ts)
    window = (t >= 1.502) & (t < 1.698)
    assert np.all(np.isnan(f[window])) and np.all(np.isfinite(f[(t < 1.499) | (t > 1.701)]))
    assert np.all(np.isfinite(ts["commanded_torque"]))
    tk, k_hat = ts["stiffness_estimate/t"], ts["stiffness_estimate"][:, 0]
    # The update at 1.50 s still reads the sample taken at 1.499 s; from 1.51 s on there is no measurement.
    during = k_hat[(tk >= 1.505) & (tk < 1.705)]
    assert np.all(during == during[0])
    assert abs(during[0] - 300.0) < 3.0 and abs(k_hat[-1] - during[0]) < 0.5
    status = ts["measurement_status"]
    assert status[-1, 1] == pytest.approx(20, abs=1) and status[-1, 0] == 0.0
    assert np.max(status[(ts["measurement_status/t"] > 1.52) & (ts["measurement_status/t"] < 1.69), 0]) == 1.0
    after = (t >= 1.8)
    assert np.max(np.abs(f[after] - 5.0)) < 0.05
    assert np.max(np.abs(ts["state"][:, 7:])) < 3.0


def test_frozen_sensor_in_contact_keeps_the_loop_stable():
    # A stuck sensor repeats a finite value: nothing can tell it from a steady contact, so the estimator keeps
    # updating on stale forces; held for 0.2 s in steady contact this must stay harmless.
    ts = _early_contact_run(2.0, "faults.sensor_dropout={start_time: 1.5, duration: 0.2, mode: freeze}")
    t, f = _normal_force_series(ts)
    frozen = ts["contact_wrench"][(t >= 1.502) & (t < 1.698)]
    assert np.all(frozen == frozen[0]) and abs(normal_force(frozen[0], N_DOWN) - 5.0) < 0.05
    tk, k_hat = ts["stiffness_estimate/t"], ts["stiffness_estimate"][:, 0]
    assert np.max(np.abs(k_hat[tk >= 1.5] - 300.0)) < 3.0
    assert np.max(np.abs(f[t >= 1.8] - 5.0)) < 0.05
    assert np.max(np.abs(ts["state"][:, 7:])) < 3.0


def test_contact_loss_deactivates_the_estimate_and_reengages_on_recontact():
    scenario = load_scenario(PAPER_FIG3, EARLY_CONTACT + [
        "simulation_duration=2.5", "faults.surface_retraction={start_time: 1.6, distance: 0.03, duration: 0.4}"])
    result = simulate(scenario)
    ts = result.timeseries
    t, f = _normal_force_series(ts)
    assert np.all(f[(t > 1.7) & (t < 2.0)] < scenario.force_loop.contact_threshold)  # really out of contact
    tk, k_hat = ts["stiffness_estimate/t"], ts["stiffness_estimate"][:, 0]
    before = k_hat[np.searchsorted(tk, 1.59)]
    out = k_hat[(tk > 1.7) & (tk < 2.0)]
    assert np.all(out == out[0])  # no drift while out of contact
    assert abs(out[0] - before) < 0.5  # and none from the transient of the loss
    # Re-contact (~2.02 s): no update until the surface is back, so no dip of K_hat and no force overshoot
    # (without the re-contact delay: K_hat down to 185 N/m, a 5.8 N peak).
    assert np.max(np.abs(k_hat[tk >= 2.0] - before)) < 0.5
    assert np.max(f[t >= 2.0]) < 1.02 * scenario.force_loop.desired_force
    final = t >= 2.3
    assert np.max(np.abs(f[final] - 5.0)) < 0.05  # re-engaged at F_d
    assert np.all(ts["force_loop_state"][ts["force_loop_state/t"] >= 1.1, 0] == 1.0)
    assert np.max(np.abs(ts["commanded_torque"])) < 200.0
    assert np.max(np.abs(ts["state"][:, 7:])) < 3.0


# =========================================================================================================
# Singular start (q = 0: the arm stretched straight up, J of rank 3)


def test_residual_velocity_vanishes_away_from_singularities_and_is_damped_near_them():
    projector = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME)
    qdot = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.6])
    exact = projector.compute(Q_PAPER, qdot)
    assert not exact.is_damped
    np.testing.assert_allclose(residual_velocity(exact), 0.0, atol=1e-9)
    np.testing.assert_array_equal(singularity_damping_torque(exact, 20.0), np.zeros(7))
    singular = projector.compute(np.zeros(7), qdot)
    assert singular.is_damped
    r = residual_velocity(singular)
    assert np.linalg.norm(r) > 0.1 * np.linalg.norm(qdot)  # the motion the decomposition cannot see
    tau = singularity_damping_torque(singular, 20.0)
    np.testing.assert_allclose(tau, -20.0 * singular.M @ r)
    assert float(tau @ r) < 0.0  # it brakes that motion


def test_velocity_limit_scale_keeps_the_direction():
    limits = np.array([1.0, 2.0])
    assert velocity_limit_scale(np.array([0.5, -1.0]), limits) == 1.0
    qdot = np.array([3.0, -2.0])
    scaled = qdot * velocity_limit_scale(qdot, limits)
    np.testing.assert_allclose(scaled, [1.0, -2.0 / 3.0])


def test_pre_pass_at_the_singular_start_stays_within_the_velocity_limits():
    # N1's posture hold: a null motion that asks much of the damped inverse at the stretched arm
    posture_hold = ["controller.null_task.reference=N1"]
    scenario = load_scenario(PAPER_FIG3, ["output.record_replay=false"] + SINGULAR_START + posture_hold)
    projector = TaskNullSpaceProjector(build_nominal_plant(), TOOL_FRAME, **_projector_options(scenario))
    plan = nominal_plan_for(scenario, projector, np.zeros(7))
    limits = projector.nominal_plant.GetVelocityUpperLimits()
    times = np.linspace(0.0, 1.0, 11)
    options = pre_pass_options(scenario.controller)
    _, qdot = plan_joint_motion(projector, plan, np.zeros(7), times, **options)
    assert np.all(np.abs(qdot) <= limits * (1 + 1e-9))
    options["null_speed_fraction"] = 0.0  # without the limit-aware N2 either
    _, unlimited = plan_joint_motion(projector, plan, np.zeros(7), times, limit_velocity=False, **options)
    # what the damped inverse alone asks for: measured 2.28x
    assert np.max(np.abs(unlimited) / limits) > 2.0


def _projector_options(scenario):
    pc = scenario.projector
    return dict(null_scaling=pc.null_scaling, singular_threshold=pc.singular_threshold, max_damping=pc.max_damping)


# The arm at rest at q = 0 with no initial error, so the start is singular and nothing else: the plan descends
# along z, a direction the stretched arm has lost.
SINGULAR_START = ["robot.initial_joint_positions_deg=[0, 0, 0, 0, 0, 0, 0]", "trajectory.initial_position_offset=[0, 0, 0]",
                  "trajectory.initial_rotation_offset=[0, 0, 0]", "simulation_duration=0.5"]


@pytest.mark.parametrize("controller", ["!AdaptiveFuzzy {}", "!ReferenceImpedance {}"])
def test_singular_start_gives_finite_torques_and_damped_motion(controller):
    scenario = load_scenario(PAPER_FIG3, ["output.record_replay=false", f"controller={controller}"] + SINGULAR_START)
    result = simulate(scenario)
    ts = result.timeseries
    assert ts["manipulability"][0, 0] < 1e-12 < scenario.projector.singular_threshold  # the damped inverse is on
    plant = result.handles.sim.plant
    tau, qdot = ts["commanded_torque"], ts["state"][:, 7:]
    assert np.all(np.isfinite(tau)) and np.all(np.isfinite(qdot))
    assert np.all(np.max(np.abs(tau), axis=0) < plant.GetEffortUpperLimits()[:7])
    assert np.all(np.max(np.abs(qdot), axis=0) < plant.GetVelocityUpperLimits()[:7])


def test_metrics_skip_the_nan_samples_of_a_dropout_in_the_final_window():
    scenario = load_scenario(PAPER_FIG3, ["controller=!ReferenceImpedance {}", "simulation_duration=0.3",
                                          "output.record_replay=false",
                                          "faults.sensor_dropout={start_time: 0.15, duration: 0.2}"])
    metrics = simulate(scenario).metrics
    assert metrics["force_samples_missing"] > 0
    assert metrics["contact_force_final_n"] is None  # every sample of the last 0.1 s is missing
    assert metrics["force_max_abs_error_last_second_n"] == pytest.approx(5.0)  # free space before 0.15 s
    json.dumps(metrics, allow_nan=False)  # valid JSON: no NaN in the file
