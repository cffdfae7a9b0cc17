"""The tip force sensor: contact-result summation, static press against K_e * depth, noise and bias."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_afc.math.task_state import normal_force
from drake_afc.plant_builder import TIP_RADIUS, add_simulation_plant
from drake_afc.scenario import _default_plant_config
from drake_afc.station_config import RobotConfig, SurfaceConfig
from drake_afc.systems.force_sensor import (
    ForceSensor,
    sensor_noise_sample,
    tip_wrench_from_contacts,
)

TIP, OTHER = 7, 3


def test_wrench_sums_forces_on_the_tip_with_the_pair_sign():
    p_E = np.array([0.0, 0.0, 1.0])
    contacts = [
        (OTHER, TIP, [0.0, 0.0, 4.0], [0.0, 0.0, 0.995]),  # force on B = the tip
        (TIP, OTHER, [0.0, -1.0, 0.0], [0.005, 0.0, 1.0]),  # force on B = other: the tip feels +1 y
        (OTHER, 9, [100.0, 0.0, 0.0], [0.0, 0.0, 0.0]),  # not the tip
    ]
    wrench = tip_wrench_from_contacts(contacts, TIP, p_E)
    np.testing.assert_allclose(wrench[:3], [0.0, 1.0, 4.0])
    np.testing.assert_allclose(wrench[3:], np.cross([0.005, 0.0, 0.0], [0.0, 1.0, 0.0]))


def test_the_wrench_has_the_bits_of_the_array_sums():
    """The Python-float sums give the bits of the array form they replaced: zeros plus each force and each
    (point - p_E) x force, the cross product written out as np.cross computes it."""
    rng = np.random.default_rng(5)
    p_E = rng.normal(size=3)
    contacts = [(OTHER, TIP, rng.normal(size=3), rng.normal(size=3)), (TIP, OTHER, rng.normal(size=3),
                                                                       rng.normal(size=3))]
    expected = np.zeros(6)
    for body_a, _, force, point in contacts:
        f = -force if body_a == TIP else force
        d = point - p_E
        expected[:3] += f
        expected[3:] += np.array([d[1] * f[2] - d[2] * f[1], d[2] * f[0] - d[0] * f[2], d[0] * f[1] - d[1] * f[0]])
    np.testing.assert_array_equal(tip_wrench_from_contacts(contacts, TIP, p_E), expected)


def test_noise_is_deterministic_per_seed_and_sample():
    a = sensor_noise_sample(3, 10, 0.5)
    np.testing.assert_array_equal(a, sensor_noise_sample(3, 10, 0.5))
    assert not np.allclose(a, sensor_noise_sample(4, 10, 0.5))
    assert not np.allclose(a, sensor_noise_sample(3, 11, 0.5))
    draws = np.array([sensor_noise_sample(1, k, 0.5)[:3] for k in range(4000)])
    assert np.std(draws) == pytest.approx(0.5, rel=0.05)
    assert abs(np.mean(draws)) < 0.03


def _pressed_plant(depth: float, stiffness: float, noise_std=0.0, bias=None):
    """The arm at q(0) at rest with the surface plane `depth` metres above the tip's lowest point."""
    builder = DiagramBuilder()
    q0 = np.deg2rad([10, 20, 30, 10, 50, 60, 70])
    # Locate the tip first on a throwaway plant.
    probe_builder = DiagramBuilder()
    probe = add_simulation_plant(probe_builder, _default_plant_config(), RobotConfig(), SurfaceConfig(), [0, 0, -5])
    ctx = probe.plant.CreateDefaultContext()
    probe.plant.SetPositions(ctx, probe.arm, q0)
    p_E = probe.tool_frame.CalcPoseInWorld(ctx).translation()
    top = p_E - np.array([0, 0, TIP_RADIUS - depth])
    sim = add_simulation_plant(builder, _default_plant_config(), RobotConfig(),
                               SurfaceConfig(stiffness=stiffness, hunt_crossley_dissipation=0.0), top)
    sensor = builder.AddSystem(ForceSensor(sim.tip_body.index(), sim.tool_frame.GetFixedPoseInBodyFrame().translation(),
                                           noise_std=noise_std, bias=bias, seed=7, sample_period=1e-3))
    builder.Connect(sim.plant.get_contact_results_output_port(), sensor.GetInputPort("contact_results"))
    builder.Connect(sim.plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sim.plant.SetPositions(sim.plant.GetMyMutableContextFromRoot(context), sim.arm, q0)
    return diagram, context, sim, sensor


@pytest.mark.parametrize("stiffness, depth", [(300.0, 0.0167), (1000.0, 0.005), (100.0, 0.05)])
def test_static_press_force_is_stiffness_times_depth(stiffness, depth):
    diagram, context, sim, sensor = _pressed_plant(depth, stiffness)
    diagram.ForcedPublish(context)
    sensor_context = sensor.GetMyContextFromRoot(context)
    wrench = sensor.measure(sensor_context)
    f = normal_force(wrench, np.array([0.0, 0.0, -1.0]))
    assert abs(f - stiffness * depth) < 0.01 * f
    np.testing.assert_allclose(wrench[:2], 0.0, atol=1e-9)  # at rest: no friction force


def test_sensor_output_is_sampled_with_bias_and_noise():
    bias = [0.1, -0.2, 0.3, 0.0, 0.0, 0.01]
    diagram, context, sim, sensor = _pressed_plant(0.01, 300.0, noise_std=0.2, bias=bias)
    simulator = Simulator(diagram, context)
    simulator.Initialize()  # the initialisation event takes sample 0
    out0 = sensor.GetOutputPort("contact_wrench").Eval(sensor.GetMyContextFromRoot(context))
    clean = sensor.measure(sensor.GetMyContextFromRoot(context))
    np.testing.assert_allclose(out0, clean + bias + sensor_noise_sample(7, 0, 0.2))
    simulator.AdvanceTo(0.0015)  # one periodic sample at t = 1 ms: sample 1
    out1 = sensor.GetOutputPort("contact_wrench").Eval(sensor.GetMyContextFromRoot(context))
    assert not np.allclose(out1, out0)


def test_sensor_rejects_bad_parameters():
    with pytest.raises(ValueError):
        ForceSensor(1, np.zeros(3), noise_std=-1.0)
    with pytest.raises(ValueError):
        ForceSensor(1, np.zeros(3), sample_period=0.0)


def test_the_paper_diagram_takes_no_sliver_steps():
    """Every periodic event of the diagram lies on one grid (offset 0): the sensor at offset = period fell an ulp off
    the trajectory adapter's 1 kHz checks in 1770 of 6000 ticks, each an extra RK3 step of ~1e-18 s."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
    from pydrake.systems.framework import EventStatus

    from drake_afc.diagram import build_diagram
    from drake_afc.scenario import load_scenario

    scenario = load_scenario("diagrams/paper_fig3.yaml", ["output.record_replay=false", "simulation_duration=0.3"])
    diagram, _ = build_diagram(scenario)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    times = []
    simulator.set_monitor(lambda context: (times.append(context.get_time()), EventStatus.Succeeded())[1])
    simulator.AdvanceTo(scenario.simulation_duration)
    steps = np.diff(times)
    assert len(steps) > 300 and steps.min() > 1e-9, f"{int(np.sum(steps <= 1e-9))} steps shorter than 1 ns"
