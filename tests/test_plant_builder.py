"""The simulated plant carries the scenario's errors; the nominal plant never does."""

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.systems.framework import DiagramBuilder

from drake_afc.plant_builder import (
    add_simulation_plant,
    build_nominal_plant,
    scaled_arm_sdf,
)
from drake_afc.scenario import _default_plant_config
from drake_afc.station_config import RobotConfig, SurfaceConfig

ARM_MASS = 25.61  # links 1..7
TOOL_MASS = 0.15


def _build(robot=RobotConfig(), surface=SurfaceConfig()):
    builder = DiagramBuilder()
    sim = add_simulation_plant(builder, _default_plant_config(), robot, surface, [0.3, 0.0, 1.0])
    return sim, sim.plant.CreateDefaultContext()


def _moving_mass(plant, context):
    return plant.CalcTotalMass(context) - 5.0 - plant.GetBodyByName("surface").get_mass(context)


def test_mass_errors_and_payload_change_only_the_simulated_plant():
    sim, ctx = _build(RobotConfig(link_mass_scale=[1.2] * 7, payload_mass=2.0))
    assert _moving_mass(sim.plant, ctx) == pytest.approx(1.2 * ARM_MASS + TOOL_MASS + 2.0)
    link3 = sim.plant.GetBodyByName("iiwa_link_3")
    I = link3.CalcSpatialInertiaInBodyFrame(ctx).Shift(link3.CalcCenterOfMassInBodyFrame(ctx))
    np.testing.assert_allclose(np.diag(I.CalcRotationalInertia().CopyToFullMatrix3()),
                               1.2 * np.array([0.025, 0.0238, 0.0076]))
    nominal = build_nominal_plant()
    nctx = nominal.CreateDefaultContext()
    assert nominal.CalcTotalMass(nctx) - 5.0 == pytest.approx(ARM_MASS + TOOL_MASS)
    assert not nominal.HasBodyNamed("surface") and not nominal.HasBodyNamed("payload")


def test_scaled_sdf_rejects_bad_factors():
    with pytest.raises(ValueError):
        scaled_arm_sdf([1.0] * 6)
    with pytest.raises(ValueError):
        scaled_arm_sdf([1, 1, 1, 0, 1, 1, 1])


def test_contact_properties_come_from_the_scenario():
    sim, _ = _build(surface=SurfaceConfig(stiffness=1234.0, hunt_crossley_dissipation=0.3,
                                          static_friction=0.2, dynamic_friction=0.1))
    inspector = sim.scene_graph.model_inspector()
    (surface_geometry,) = sim.plant.GetCollisionGeometriesForBody(sim.surface_body)
    props = inspector.GetProximityProperties(surface_geometry)
    assert props.GetProperty("material", "point_contact_stiffness") == 1234.0
    assert props.GetProperty("material", "hunt_crossley_dissipation") == 0.3
    friction = props.GetProperty("material", "coulomb_friction")
    assert (friction.static_friction(), friction.dynamic_friction()) == (0.2, 0.1)
    (tip,) = sim.plant.GetCollisionGeometriesForBody(sim.tip_body)
    assert inspector.GetProximityProperties(tip).GetProperty("material", "point_contact_stiffness") >= 1e7


def test_only_the_tip_can_touch_the_surface():
    sim, ctx = _build()
    inspector = sim.scene_graph.model_inspector()
    (surface_geometry,) = sim.plant.GetCollisionGeometriesForBody(sim.surface_body)
    (tip,) = sim.plant.GetCollisionGeometriesForBody(sim.tip_body)
    assert not inspector.CollisionFiltered(surface_geometry, tip)
    for i in range(8):
        for geometry in sim.plant.GetCollisionGeometriesForBody(sim.plant.GetBodyByName(f"iiwa_link_{i}")):
            assert inspector.CollisionFiltered(surface_geometry, geometry)
            assert inspector.CollisionFiltered(tip, geometry)
    assert sim.plant.time_step() == 0.0
    assert inspector.NumGeometriesWithRole(Role.kProximity) >= 9
