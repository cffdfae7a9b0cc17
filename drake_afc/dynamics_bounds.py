"""The constants of drake_afc.math.free_acceleration (a bound of the nominal model's free joint acceleration)
read from a MultibodyPlant's kinematic tree."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import BodyIndex, RevoluteJoint, WeldJoint

from drake_afc.math.free_acceleration import FreeAccelerationBound, bound_from_bodies

__all__ = ["free_acceleration_bound"]


def free_acceleration_bound(plant) -> FreeAccelerationBound:
    """The :class:`FreeAccelerationBound` of a finalised MultibodyPlant whose joints are revolute or welds
    (ValueError for any other), read at its default context (drake_afc.math.free_acceleration)."""
    context = plant.CreateDefaultContext()
    inboard = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if not isinstance(joint, (RevoluteJoint, WeldJoint)):
            raise ValueError(f"free_acceleration_bound: joint {joint.name()} is a {type(joint).__name__}, "
                             "not revolute or weld")
        inboard[joint.child_body().index()] = joint
    world = plant.world_body().index()
    masses, reach, rotational, paths = [], [], [], []
    for b in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(b))
        if body.index() == world:
            continue
        inertia = body.CalcSpatialInertiaInBodyFrame(context)  # about the body's origin, in its frame
        if inertia.get_mass() == 0.0:
            continue
        point = body.EvalPoseInWorld(context).multiply(inertia.get_com())
        path, distance, current = np.zeros(plant.num_velocities()), 0.0, body.index()
        while current != world:
            joint = inboard[current]
            if isinstance(joint, RevoluteJoint):  # its point is fixed in both the child's and the parent's group
                p_k = joint.frame_on_child().CalcPoseInWorld(context).translation()
                distance += float(np.linalg.norm(point - p_k))
                point = p_k
                path[joint.velocity_start()] = 1.0
            current = joint.parent_body().index()
        if not path.any():  # welded to the world: no joint moves it
            continue
        central = inertia.Shift(inertia.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        masses.append(float(inertia.get_mass()))
        reach.append(distance)  # the farthest joint point of the path (the sums grow outward-in)
        rotational.append(float(np.linalg.eigvalsh(central)[-1]))
        paths.append(path)
    return bound_from_bodies(np.array(masses), np.array(reach), np.array(rotational), np.array(paths),
                             float(np.linalg.norm(plant.gravity_field().gravity_vector())))
