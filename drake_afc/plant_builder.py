"""The simulated plant (arm + probe + payload + compliant surface) and the controllers' nominal plant.

Both load the project's own models from ``models/`` (no ``package://drake_models``, no network). The
simulated plant may carry mass errors and a payload; the nominal plant never does, and it never holds the
surface: no controller can read K_e.
"""

from __future__ import annotations

import functools
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    CollisionFilterDeclaration,
    ProximityProperties,
    RoleAssign,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    LinearBushingRollPitchYaw,
    PrismaticJoint,
    SpatialInertia,
    UnitInertia,
)

MODELS_DIR = Path(os.environ.get("DRAKE_AFC_MODELS", Path(__file__).resolve().parents[1] / "models"))
ARM_SDF = MODELS_DIR / "iiwa14.sdf"
TOOL_SDF = MODELS_DIR / "probe_tool.sdf"
SURFACE_SDF = MODELS_DIR / "surface.sdf"
# robot.model -> the arm's SDF file in MODELS_DIR (the scenario's allowed set).
ROBOT_MODELS = {"iiwa14": "iiwa14.sdf"}

ARM_LINKS = [f"iiwa_link_{i}" for i in range(8)]
FLANGE_FRAME = "iiwa_flange"
TOOL_BODY = "probe"
TOOL_FRAME = "tool_tip"  # the tool point E: the centre of the tip sphere
TIP_RADIUS = 0.005  # m, radius of the tip sphere in probe_tool.sdf
PROBE_LENGTH = 0.05  # m, flange face to the tip-sphere centre in probe_tool.sdf
_PROBE_MOUNT = 0.01  # m, thickness of the mount disc; the rod spans [mount, length]
_DRAKE_XMLNS = "http://drake.mit.edu"
TIP_POINT_STIFFNESS = 1e7  # N/m: stiff, so the surface's stiffness is the effective one (series springs)
# A movable surface (faults.surface_retraction) hangs on a spring this stiff along its normal: in series with
# K_e = 300 N/m the effective stiffness is 0.3 % lower, and with the surface's 10 kg the mount's natural
# frequency is 100 rad/s (critically damped), so a moved rest position is reached in ~50 ms.
SURFACE_MOUNT_STIFFNESS = 1e5  # N/m


def arm_sdf(model: str = "iiwa14") -> Path:
    """The arm SDF of ``model`` (a key of ROBOT_MODELS), in MODELS_DIR (read at call time)."""
    if model not in ROBOT_MODELS:
        raise ValueError(f"unknown robot model {model!r} (known: {', '.join(ROBOT_MODELS)})")
    return MODELS_DIR / ROBOT_MODELS[model]


@functools.lru_cache(maxsize=None)
def joint_position_limits_deg(model: str = "iiwa14") -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint position limits (deg) of the arm ``model``, from its SDF (read once per model)."""
    plant = build_nominal_plant(model)
    return np.rad2deg(plant.GetPositionLowerLimits()), np.rad2deg(plant.GetPositionUpperLimits())


def model_files(model: str = "iiwa14") -> list[Path]:
    """Every model file a run with robot ``model`` reads: the arm, the probe and the surface."""
    return [arm_sdf(model), MODELS_DIR / TOOL_SDF.name, MODELS_DIR / SURFACE_SDF.name]


def absolute_mesh_uris(root: ET.Element, base_dir: Path) -> None:
    """Rewrites the relative mesh URIs under ``root`` (an SDF tree read from ``base_dir``) as absolute
    ``file://`` URIs, so the text still finds its meshes when parsed from a string (Drake rejects relative URIs
    there)."""
    for uri in root.iter("uri"):
        if "://" not in uri.text and not Path(uri.text).is_absolute():
            uri.text = (Path(base_dir) / uri.text).resolve().as_uri()


def scaled_arm_sdf(link_mass_scale, model: str = "iiwa14") -> str:
    """The arm SDF text with the mass and rotational inertia of iiwa_link_1..7 scaled by the factors."""
    scale = np.asarray(link_mass_scale, dtype=float)
    if scale.shape != (7,) or np.any(scale <= 0) or not np.all(np.isfinite(scale)):
        raise ValueError(f"link_mass_scale must be 7 positive factors, got {link_mass_scale}")
    path = arm_sdf(model)
    tree = ET.parse(path)
    absolute_mesh_uris(tree.getroot(), path.parent)
    for link in tree.getroot().iter("link"):
        name = link.get("name")
        if name == "iiwa_link_0":
            continue
        factor = scale[int(name.rsplit("_", 1)[1]) - 1]
        inertial = link.find("inertial")
        mass = inertial.find("mass")
        mass.text = repr(float(mass.text) * float(factor))
        for element in inertial.find("inertia"):
            element.text = repr(float(element.text) * float(factor))
    return ET.tostring(tree.getroot(), encoding="unicode")


def probe_sdf(length: float = PROBE_LENGTH) -> str:
    """The probe model text with the tip sphere (and the ``tool_tip`` frame) ``length`` m from the flange face.

    The rod between the mount disc and the tip is stretched to fit; its mass (and the inertial pose) scale with
    the rod length, a 50 mm probe is probe_tool.sdf unchanged.
    """
    length = float(length)
    if not (math.isfinite(length) and 2 * _PROBE_MOUNT <= length <= 1.0):
        raise ValueError(f"tool length must be in [{2 * _PROBE_MOUNT}, 1.0] m, got {length}")
    if length == PROBE_LENGTH:
        return (MODELS_DIR / TOOL_SDF.name).read_text()
    # The file uses the drake: prefix without declaring it (Drake's parser accepts that; ElementTree does not).
    ET.register_namespace("drake", _DRAKE_XMLNS)
    root = ET.fromstring((MODELS_DIR / TOOL_SDF.name).read_text().replace("<sdf ", f'<sdf xmlns:drake="{_DRAKE_XMLNS}" ', 1))
    tree = ET.ElementTree(root)
    link = tree.getroot().find("model/link")
    stretch = (length - _PROBE_MOUNT) / (PROBE_LENGTH - _PROBE_MOUNT)

    def set_z(element, z):
        pose = element.find("pose")
        values = pose.text.split()
        values[2] = repr(z)
        pose.text = " ".join(values)

    for name in ("tip_visual", "tip_collision"):
        set_z(link.find(f"*[@name='{name}']"), length)
    rod = link.find("visual[@name='rod_visual']")
    set_z(rod, 0.5 * (_PROBE_MOUNT + length))
    rod.find("geometry/cylinder/length").text = repr(length - _PROBE_MOUNT)
    inertial = link.find("inertial")
    set_z(inertial, 0.4 * length)
    inertial.find("mass").text = repr(float(inertial.find("mass").text) * stretch)
    # As a solid cylinder of fixed radius: izz = m r^2 / 2 scales with the mass, ixx = iyy = m (3 r^2 + L^2) / 12
    # has a part izz / 2 that does too and one in m L^2 (stretch^3), so izz <= ixx + iyy at any length.
    radial = 0.5 * float(inertial.find("inertia/izz").text)
    for element in inertial.find("inertia"):
        value = float(element.text)
        element.text = repr(radial * stretch + (value - radial) * stretch ** 3 if element.tag in ("ixx", "iyy")
                            else value * stretch)
    set_z(tree.getroot().find("model/frame[@name='tool_tip']"), length)
    return ET.tostring(tree.getroot(), encoding="unicode")


@dataclass(frozen=True)
class ArmInstances:
    arm: object  # ModelInstanceIndex
    tool: object


def add_arm_with_tool(plant: MultibodyPlant, link_mass_scale=None, model: str = "iiwa14",
                      tool_length: float = PROBE_LENGTH) -> ArmInstances:
    """Adds the arm ``model`` (the iiwa14) welded to the world at its base and the probe (tip ``tool_length``
    m from the flange face) welded to its flange."""
    parser = Parser(plant)
    if link_mass_scale is None or np.allclose(link_mass_scale, 1.0):
        (arm,) = parser.AddModels(str(arm_sdf(model)))
    else:
        (arm,) = parser.AddModelsFromString(scaled_arm_sdf(link_mass_scale, model), "sdf")
    if tool_length == PROBE_LENGTH:
        (tool,) = parser.AddModels(str(MODELS_DIR / TOOL_SDF.name))
    else:
        (tool,) = parser.AddModelsFromString(probe_sdf(tool_length), "sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", arm))
    plant.WeldFrames(plant.GetFrameByName(FLANGE_FRAME, arm), plant.GetBodyByName(TOOL_BODY, tool).body_frame())
    return ArmInstances(arm=arm, tool=tool)


def build_nominal_plant(model: str = "iiwa14", tool_length: float = PROBE_LENGTH) -> MultibodyPlant:
    """The controllers' model: the arm ``model`` and the probe (tip ``tool_length`` m from the flange) as the
    SDF describes them, finalised, no geometry roles used, no surface, no payload, no mass errors."""
    plant = MultibodyPlant(time_step=0.0)
    add_arm_with_tool(plant, model=model, tool_length=tool_length)
    plant.Finalize()
    return plant


def surface_pose(position, normal) -> RigidTransform:
    """Pose of the surface frame: origin on the top face at ``position``, +z the outward normal (-normal)."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    return RigidTransform(RotationMatrix.MakeFromOneVector(-n, 2), np.asarray(position, dtype=float))


@dataclass
class SimulationPlant:
    plant: MultibodyPlant
    scene_graph: object
    arm: object
    tool: object
    tool_frame: object
    tip_body: object
    surface_body: object
    # Movable surface only (else None): the world-fixed frame holding the mount spring's rest pose (a context
    # parameter, see set_surface_offset) and that rest pose at the start.
    surface_anchor: object = None
    surface_rest_pose: object = None
    model: str = "iiwa14"  # robot.model


def _contact_properties(stiffness: float, dissipation: float, mu_static: float, mu_dynamic: float,
                        ) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(dissipation=dissipation, point_stiffness=stiffness,
                       friction=CoulombFriction(mu_static, mu_dynamic), properties=props)
    return props


def set_surface_stiffness(sim: "SimulationPlant", root_context, surface, stiffness: float) -> None:
    """Replaces the surface's point stiffness in a running simulation's SceneGraph context (a second material).

    The plant reads contact properties from the SceneGraph context, so the change acts from the next step on.
    """
    scene_graph_context = sim.scene_graph.GetMyMutableContextFromRoot(root_context)
    for geometry_id in sim.plant.GetCollisionGeometriesForBody(sim.surface_body):
        sim.scene_graph.AssignRole(scene_graph_context, sim.plant.get_source_id(), geometry_id, _contact_properties(
            stiffness, surface.hunt_crossley_dissipation, surface.static_friction, surface.dynamic_friction),
            RoleAssign.kReplace)


def set_surface_offset(sim: "SimulationPlant", root_context, offset: float) -> None:
    """Moves the rest position of a movable surface ``offset`` metres along surface.normal (into the
    environment, away from the tool) from where it started; the surface follows on its spring mount (a real
    motion, not a jump)."""
    if sim.surface_anchor is None:
        raise ValueError("the surface is welded; build the plant with movable_surface=True to move it")
    plant_context = sim.plant.GetMyMutableContextFromRoot(root_context)
    sim.surface_anchor.SetPoseInParentFrame(
        plant_context, sim.surface_rest_pose @ RigidTransform([0.0, 0.0, -float(offset)]))  # S's +z is -normal


def _add_surface_mount(plant: MultibodyPlant, surface_instance, surface_body, X_WS: RigidTransform):
    """A prismatic joint along the surface's normal and a stiff, critically damped spring (a bushing) to a
    world-fixed anchor frame whose pose is a context parameter. Returns the anchor frame."""
    plant.set_gravity_enabled(surface_instance, False)  # else the mount would sag by m g / k
    rail = plant.AddFrame(FixedOffsetFrame("surface_rail", plant.world_frame(), X_WS))
    anchor = plant.AddFrame(FixedOffsetFrame("surface_anchor", plant.world_frame(), X_WS))
    plant.AddJoint(PrismaticJoint("surface_slide", rail, surface_body.body_frame(), [0.0, 0.0, 1.0]))
    damping = 2.0 * np.sqrt(SURFACE_MOUNT_STIFFNESS * surface_body.default_mass())
    plant.AddForceElement(LinearBushingRollPitchYaw(
        anchor, surface_body.body_frame(), np.zeros(3), np.zeros(3),
        np.full(3, SURFACE_MOUNT_STIFFNESS), np.full(3, damping)))
    return anchor


def add_simulation_plant(builder, plant_config: MultibodyPlantConfig, robot, surface, surface_position,
                         movable_surface: bool = False) -> SimulationPlant:
    """Adds the simulated plant to ``builder``: the arm ``robot.model`` (with the robot's mass errors), the probe
    (tip ``robot.tool_length`` m from the flange), optional payload at the tool point, and the surface (a
    half-space bounded by the plane through ``surface_position`` (m, world) with unit normal -surface.normal
    pointing out of it) with point stiffness K_e. ``robot`` is a RobotConfig, ``surface`` a SurfaceConfig.

    The surface is welded to the world, or with ``movable_surface`` it slides along its normal on a stiff
    spring mount (2 more states) so that :func:`set_surface_offset` can move it during a run."""
    # The controllers' states are continuous and K_e is a point-contact stiffness: MultibodyPlantConfig's own
    # defaults (a 1 ms discrete plant, hydroelastic-with-fallback) would silently change the problem.
    if plant_config.time_step != 0.0:
        raise ValueError(f"plant_config.time_step must be 0 (a continuous plant), got {plant_config.time_step}")
    if plant_config.contact_model != "point":
        raise ValueError(f"plant_config.contact_model must be 'point', got {plant_config.contact_model!r}")
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    instances = add_arm_with_tool(plant, robot.link_mass_scale, robot.model, robot.tool_length)
    tip_body = plant.GetBodyByName(TOOL_BODY, instances.tool)
    tool_frame = plant.GetFrameByName(TOOL_FRAME, instances.tool)
    if robot.payload_mass > 0:
        payload = plant.AddRigidBody(
            "payload", instances.tool,
            SpatialInertia(robot.payload_mass, np.zeros(3), UnitInertia.SolidSphere(0.01)))
        plant.WeldFrames(tool_frame, payload.body_frame())
    (surface_instance,) = Parser(plant).AddModels(str(MODELS_DIR / SURFACE_SDF.name))
    surface_body = plant.GetBodyByName("surface", surface_instance)
    X_WS = surface_pose(surface_position, surface.normal)
    anchor = None
    if movable_surface:
        anchor = _add_surface_mount(plant, surface_instance, surface_body, X_WS)
    else:
        plant.WeldFrames(plant.world_frame(), surface_body.body_frame(), X_WS)

    source_id = plant.get_source_id()
    for geometry_id in plant.GetCollisionGeometriesForBody(surface_body):
        scene_graph.AssignRole(source_id, geometry_id, _contact_properties(
            surface.stiffness, surface.hunt_crossley_dissipation, surface.static_friction,
            surface.dynamic_friction), RoleAssign.kReplace)
    for geometry_id in plant.GetCollisionGeometriesForBody(tip_body):
        # The same friction on both sides, so the combined coefficient is the scenario's.
        scene_graph.AssignRole(source_id, geometry_id, _contact_properties(
            TIP_POINT_STIFFNESS, 0.0, surface.static_friction, surface.dynamic_friction), RoleAssign.kReplace)

    # Only the probe tip touches the environment, and the robot does not collide with itself: the paper's
    # environment is a spring acting on the tool point. (At the paper's q(0) the iiwa's probe points 58 deg
    # above the horizontal, so its wrist lies below the contact plane.)
    arm_bodies = [plant.GetBodyByName(name, instances.arm) for name in ARM_LINKS]
    manager = scene_graph.collision_filter_manager()
    manager.Apply(CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(arm_bodies + [tip_body])))
    manager.Apply(CollisionFilterDeclaration().ExcludeBetween(
        plant.CollectRegisteredGeometries(arm_bodies), plant.CollectRegisteredGeometries([surface_body])))
    plant.Finalize()
    return SimulationPlant(plant=plant, scene_graph=scene_graph, arm=instances.arm, tool=instances.tool,
                           tool_frame=tool_frame, tip_body=tip_body, surface_body=surface_body,
                           surface_anchor=anchor, surface_rest_pose=X_WS if movable_surface else None,
                           model=robot.model)
