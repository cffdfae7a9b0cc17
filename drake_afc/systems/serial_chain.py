"""A MultibodyPlant as a serial chain of revolute joints: the constants of drake_afc.math.compiled_chain.

The nominal plant of the project's arms (the iiwa14, welded to the world, the probe welded to its flange) is such
a chain; a plant that is not (a branch with a joint off the tool's path, a joint other than revolute or weld, a
floating base) has no SerialChain and its model queries stay with pydrake.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex, RevoluteJoint, WeldJoint

__all__ = ["SerialChain", "serial_chain_of"]


@dataclasses.dataclass(frozen=True)
class SerialChain:
    """The constant arrays of drake_afc.math.compiled_chain's kernels (their meaning there): the
    joints' frames ``frames`` (n, 2, 3, 4), ``axes`` (n, 3), the tool frame ``tool`` (3, 4), the bodies' spatial
    inertias ``inertias`` (n, 6, 6; kg, kg m, kg m^2), the joints' reflected inertias ``reflected`` (n; kg m^2) and
    the plant's gravity ``gravity`` (3, m/s^2, W; chain_bias_and_gravity's)."""

    frames: np.ndarray
    axes: np.ndarray
    tool: np.ndarray
    inertias: np.ndarray
    reflected: np.ndarray
    gravity: np.ndarray

    @property
    def size(self) -> int:
        """The number of joints n (= the plant's positions and velocities)."""
        return self.axes.shape[0]


def _pose(X) -> np.ndarray:
    return np.ascontiguousarray(X.GetAsMatrix34())


def serial_chain_of(plant, frame_name: str, context=None) -> SerialChain | None:
    """The serial chain from the world to the frame ``frame_name`` of the finalised ``plant`` (its parameters at
    ``context``, default: the plant's defaults), or None when the plant is not one: every joint revolute (on the
    path from the world to the frame, one per position and velocity, each with its actuator's reflected inertia)
    or a weld (its child's inertia folded into the body it is welded to)."""
    context = plant.CreateDefaultContext() if context is None else context
    joints = [plant.get_joint(index) for index in plant.GetJointIndices()]
    by_child = {joint.child_body().index(): joint for joint in joints}
    frame = plant.GetFrameByName(frame_name)
    world = plant.world_body().index()

    def mobile_ancestor(body_index):
        """(the chain body a body moves with, X of the body in that chain body), None for the world."""
        X = np.eye(4)
        while body_index != world:
            joint = by_child.get(body_index)
            if joint is None:
                return None  # a free body
            if not isinstance(joint, WeldJoint):
                return body_index, X
            X_PC = (joint.frame_on_parent().CalcPoseInBodyFrame(context) @ joint.X_FM()
                    @ joint.frame_on_child().CalcPoseInBodyFrame(context).inverse())
            X = X_PC.GetAsMatrix4() @ X
            body_index = joint.parent_body().index()
        return world, X

    path = []  # the revolute joints from the tool's body to the world
    body = mobile_ancestor(frame.body().index())
    if body is None:
        return None
    tool_in_body = body[1] @ frame.CalcPoseInBodyFrame(context).GetAsMatrix4()
    while body is not None and body[0] != world:
        joint = by_child[body[0]]
        if not isinstance(joint, RevoluteJoint):
            return None
        path.append(joint)
        body = mobile_ancestor(joint.parent_body().index())
    if body is None:
        return None
    path.reverse()
    n = len(path)
    if n != plant.num_positions() or n != plant.num_velocities() or n == 0:
        return None
    chain_index = {joint.child_body().index(): i for i, joint in enumerate(path)}
    frames, axes = np.empty((n, 2, 3, 4)), np.empty((n, 3))
    for i, joint in enumerate(path):
        parent = mobile_ancestor(joint.parent_body().index())
        X_PF = parent[1] @ joint.frame_on_parent().CalcPoseInBodyFrame(context).GetAsMatrix4()
        frames[i, 0] = X_PF[:3]
        frames[i, 1] = _pose(joint.frame_on_child().CalcPoseInBodyFrame(context).inverse())
        axes[i] = joint.revolute_axis()
    inertias = np.zeros((n, 6, 6))
    for index in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(index))
        owner = mobile_ancestor(body.index())
        if owner is None:
            return None
        if owner[0] == world:
            continue  # welded to the world: never moves
        if owner[0] not in chain_index:
            return None  # a body on a branch off the tool's path
        X_OB = RigidTransform(owner[1])
        M_BBo_B = body.CalcSpatialInertiaInBodyFrame(context)
        M_BOo_O = M_BBo_B.ReExpress(X_OB.rotation()).Shift(-X_OB.translation())
        inertias[chain_index[owner[0]]] += M_BOo_O.CopyToFullMatrix6()
    reflected = np.zeros(n)
    for actuator_index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(actuator_index)
        i = next((k for k, joint in enumerate(path) if joint.index() == actuator.joint().index()), None)
        if i is not None:
            reflected[i] = actuator.calc_reflected_inertia(context)
    return SerialChain(frames=np.ascontiguousarray(frames), axes=np.ascontiguousarray(axes),
                       tool=np.ascontiguousarray(tool_in_body[:3]), inertias=inertias, reflected=reflected,
                       gravity=np.array(plant.gravity_field().gravity_vector(), dtype=float))
