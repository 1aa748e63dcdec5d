"""An object carried in the jaws, checked for collision like a part of the arm.

A :class:`Payload` is a Coal shape with its placement on the jaw body (the wrist joint, which
carries the jaws in the planning model). :class:`PayloadCollisionModel` is a
:class:`~alpha5_planner.collision.CollisionModel` with the payload added as one more arm shape:
pairs with every scene obstacle, and with every arm shape that is not on the jaw body (the
fingers hold it; the shapes rigid with it cannot move relative to it). Everything else (queries,
dense path checks, lever bounds for conservative advancement) is the collision model's own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from .model import CollisionModel, Pair
from ..kinematics import Kinematics
from ..robot import Robot
from ..scene import Scene

#: The body that holds the payload.
JAW_BODY_FRAME = "jaw_tip"


@dataclass(frozen=True)
class Payload:
    """A shape held in the jaws.

    Attributes:
        name: shown in pair names as ``payload:<name>``.
        geometry: the Coal shape (e.g. ``coal.Capsule(radius, length)``).
        placement: the shape's pose in the wrist joint's frame (a ``pin.SE3``).
    """

    name: str
    geometry: Any
    placement: pin.SE3

    @classmethod
    def grasped(cls, robot: Robot, q, name: str, geometry, world_pose: pin.SE3) -> "Payload":
        """The payload that is at ``world_pose`` when the arm is at ``q`` (it is held from there)."""
        kin = Kinematics(robot).update(q)
        joint = robot.model.frames[robot.frame_id(JAW_BODY_FRAME)].parentJoint
        return cls(name, geometry, kin.joint_placement(joint).actInv(world_pose))

    def world_pose(self, robot: Robot, q) -> pin.SE3:
        kin = Kinematics(robot).update(q)
        joint = robot.model.frames[robot.frame_id(JAW_BODY_FRAME)].parentJoint
        return kin.joint_placement(joint) * self.placement


class PayloadCollisionModel(CollisionModel):
    """The arm carrying ``payload``, against itself and ``scene`` (see the module docstring)."""

    def __init__(self, robot: Robot, scene: Scene | None, payload: Payload, **kw):
        super().__init__(robot, scene, **kw)
        self.payload = payload
        joint = robot.model.frames[robot.frame_id(JAW_BODY_FRAME)].parentJoint
        gm = self.geom_model
        go = pin.GeometryObject(f"payload:{payload.name}", joint, robot.frame_id(JAW_BODY_FRAME), payload.placement,
                                payload.geometry)
        k = gm.addGeometryObject(go)
        objs = gm.geometryObjects
        pairs = list(self.pairs)
        new = []
        for name, j in self._obstacle_geom.items():
            new.append(Pair(k, j, "obstacle", go.name, name, joint, 0))
        for i in range(self.n_arm):
            if objs[i].parentJoint != joint:
                new.append(Pair(k, i, "self", go.name, objs[i].name, joint, objs[i].parentJoint))
        for p in new:
            gm.addCollisionPair(pin.CollisionPair(p.arm, p.other))
        pairs += new
        self.payload_geom = k
        self.pairs = tuple(pairs)
        self.geom_data = pin.GeometryData(gm)
        for req in self.geom_data.distanceRequests:
            req.enable_signed_distance = True
        self._results = list(self.geom_data.distanceResults)
        self._margin = None
        self._is_self = np.array([p.kind == "self" for p in pairs], dtype=bool)
        self._swap = np.array([isinstance(objs[p.other].geometry, coal.OcTree) for p in pairs], dtype=bool)
        self.obstacle_pairs = np.array([p.kind == "obstacle" for p in pairs], dtype=bool)


def fish_capsule(radius: float, length: float) -> coal.Capsule:
    """A fish as a capsule: ``length`` [m] overall (cylinder part ``length - 2 radius``)."""
    return coal.Capsule(radius, max(length - 2.0 * radius, 1e-6))


__all__ = ["Payload", "PayloadCollisionModel", "fish_capsule"]
