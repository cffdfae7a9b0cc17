"""The project's own models load offline and match the published iiwa14 parameters."""

import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from drake_afc.plant_builder import (
    ARM_LINKS,
    ARM_SDF,
    MODELS_DIR,
    TIP_RADIUS,
    TOOL_FRAME,
    add_arm_with_tool,
    build_nominal_plant,
)

# From shared/design/iiwa14_parameters.md
LINK_MASSES = [5.00, 5.76, 6.35, 3.50, 3.50, 3.50, 1.80, 1.20]
POSITION_LIMITS = [2.96706, 2.09440, 2.96706, 2.09440, 2.96706, 2.09440, 3.05433]
EFFORT_LIMITS = [320, 320, 176, 176, 110, 40, 40]
VELOCITY_LIMITS = [1.48353, 1.48353, 1.74533, 1.30900, 2.26893, 2.35619, 2.35619]


def test_models_reference_no_network_packages():
    for path in Path(MODELS_DIR).glob("*.sdf"):
        text = path.read_text()
        assert "package://" not in text and "http" not in text, path
    for path in Path(MODELS_DIR).glob("*/*.gltf"):  # each mesh's buffer is a file beside it
        (buffer,) = json.loads(path.read_text())["buffers"]
        assert "/" not in buffer["uri"] and (path.parent / buffer["uri"]).is_file(), path


def test_meshes_ship_with_their_licences():
    folder = Path(MODELS_DIR) / "iiwa14_visual"
    for name in ["LICENSE.TXT", "iiwa_stack.LICENSE.txt", "README.md"]:
        assert (folder / name).is_file(), name


def _illustration_and_collision(link_mass_scale=None):
    from pydrake.geometry import Role, SceneGraph

    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    instances = add_arm_with_tool(plant, link_mass_scale)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    shapes = {}
    for name in ARM_LINKS:
        frame = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName(name, instances.arm).index())
        shapes[name] = {role: [inspector.GetShape(g) for g in inspector.GetGeometries(frame, role)]
                        for role in (Role.kIllustration, Role.kProximity)}
    return shapes


@pytest.mark.parametrize("link_mass_scale", [None, [1.2] * 7], ids=["file", "scaled (parsed from a string)"])
def test_the_arm_is_drawn_with_its_meshes_and_collides_as_before(link_mass_scale):
    """The plant builds offline with the glTF meshes from models/ (no package:// lookup), also when the SDF is
    parsed from a string (scaled link masses); the collision geometry is one capsule per link."""
    from pydrake.geometry import Capsule, Mesh, Role

    shapes = _illustration_and_collision(link_mass_scale)
    counts = [len(shapes[name][Role.kIllustration]) for name in ARM_LINKS]
    assert counts == [1, 1, 2, 3, 2, 3, 2, 1]  # as Drake's iiwa14: grey/orange parts, band and decal
    for name in ARM_LINKS:
        for mesh in shapes[name][Role.kIllustration]:
            assert isinstance(mesh, Mesh)
            path = Path(mesh.source().path())
            assert path.is_file() and path.parent == (Path(MODELS_DIR) / "iiwa14_visual").resolve(), path
        (capsule,) = shapes[name][Role.kProximity]
        assert isinstance(capsule, Capsule)


@pytest.fixture(scope="module")
def nominal():
    plant = build_nominal_plant()
    return plant, plant.CreateDefaultContext()


def test_link_masses_and_inertias(nominal):
    plant, context = nominal
    for i, mass in enumerate(LINK_MASSES):
        body = plant.GetBodyByName(f"iiwa_link_{i}")
        assert body.get_mass(context) == pytest.approx(mass)
    link5 = plant.GetBodyByName("iiwa_link_5").CalcSpatialInertiaInBodyFrame(context)
    np.testing.assert_allclose(link5.get_com(), [0.0001, 0.021, 0.076])
    # Principal inertias about the CoM of link 2.
    link2 = plant.GetBodyByName("iiwa_link_2").CalcSpatialInertiaInBodyFrame(context)
    I_com = link2.Shift(link2.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
    np.testing.assert_allclose(np.diag(I_com), [0.0305, 0.0304, 0.011], atol=1e-12)


def test_joint_limits(nominal):
    plant, _ = nominal
    np.testing.assert_allclose(plant.GetPositionUpperLimits(), POSITION_LIMITS)
    np.testing.assert_allclose(plant.GetPositionLowerLimits(), -np.array(POSITION_LIMITS))
    np.testing.assert_allclose(plant.GetEffortUpperLimits(), EFFORT_LIMITS)
    np.testing.assert_allclose(plant.GetVelocityUpperLimits(), VELOCITY_LIMITS)
    assert plant.num_actuators() == 7


def test_forward_kinematics_at_zero(nominal):
    plant, context = nominal
    plant.SetPositions(context, np.zeros(7))
    world = plant.world_frame()
    heights = {"iiwa_link_2": 0.36, "iiwa_link_4": 0.78, "iiwa_link_6": 1.18, "iiwa_link_7": 1.261,
               "iiwa_flange": 1.306, TOOL_FRAME: 1.356}
    for name, z in heights.items():
        X = plant.GetFrameByName(name).CalcPose(context, world)
        np.testing.assert_allclose(X.translation(), [0, 0, z], atol=1e-12, err_msg=name)
    # Stretched upright: the tool points straight up.
    R = plant.GetFrameByName(TOOL_FRAME).CalcPose(context, world).rotation().matrix()
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-12)


def test_tip_sphere_radius_matches_constant():
    plant = MultibodyPlant(0.0)
    from pydrake.geometry import SceneGraph, Sphere

    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    instances = add_arm_with_tool(plant)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    (tip,) = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("probe", instances.tool))
    shape = inspector.GetShape(tip)
    assert isinstance(shape, Sphere) and shape.radius() == TIP_RADIUS
    p_tip = inspector.GetPoseInFrame(tip).translation()
    p_frame = plant.GetFrameByName(TOOL_FRAME).GetFixedPoseInBodyFrame().translation()
    np.testing.assert_allclose(p_tip, p_frame)


def test_generated_sdf_is_current(tmp_path, monkeypatch):
    """models/iiwa14.sdf is what tools/write_iiwa14_sdf.py writes from the parameter table."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("writer", Path(__file__).parents[1] / "tools" / "write_iiwa14_sdf.py")
    writer = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(writer)
    target = tmp_path / "tools" / "x.py"
    target.parent.mkdir()
    (tmp_path / "models").mkdir()
    monkeypatch.setattr(writer, "__file__", str(target))
    writer.main()
    assert (tmp_path / "models" / "iiwa14.sdf").read_text() == Path(ARM_SDF).read_text()
