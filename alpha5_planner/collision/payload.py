"""An object carried in the jaws, checked for collision like a part of the arm.

A :class:`Payload` is a Coal shape attached to a frame (by default the jaw body, ``jaw_tip``:
the wrist joint carries the jaws in the planning model) with its placement in that frame's
joint. It is an argument of the collision model: ``CollisionModel(robot, scene,
payload=Payload(...))`` adds it as one more shape, paired with every scene obstacle and with
every arm shape that is not on its joint (the fingers hold it; the shapes rigid with it cannot
move relative to it). Everything else (queries, dense path checks, lever bounds for conservative
advancement) is the collision model's own, built once from all its pairs.
:func:`PayloadCollisionModel` is that call under its name from before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import coal
import pinocchio as pin

from .model import CollisionModel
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
        placement: the shape's pose in the frame of the joint that carries ``frame`` (a ``pin.SE3``).
        frame: the robot frame the shape is attached to (its parent joint carries it).
    """

    name: str
    geometry: Any
    placement: pin.SE3
    frame: str = JAW_BODY_FRAME

    @classmethod
    def grasped(cls, robot: Robot, q, name: str, geometry, world_pose: pin.SE3, frame: str = JAW_BODY_FRAME) -> "Payload":
        """The payload that is at ``world_pose`` when the arm is at ``q`` (it is held from there)."""
        kin = Kinematics(robot).update(q)
        joint = robot.model.frames[robot.frame_id(frame)].parentJoint
        return cls(name, geometry, kin.joint_placement(joint).actInv(world_pose), frame)

    def world_pose(self, robot: Robot, q) -> pin.SE3:
        kin = Kinematics(robot).update(q)
        joint = robot.model.frames[robot.frame_id(self.frame)].parentJoint
        return kin.joint_placement(joint) * self.placement


def PayloadCollisionModel(robot: Robot, scene: Scene | None, payload: Payload, **kw) -> CollisionModel:
    """The arm carrying ``payload``, against itself and ``scene``: ``CollisionModel(robot, scene,
    payload=payload, **kw)`` (kept for the callers from before ``payload=``; it is no subclass)."""
    return CollisionModel(robot, scene, payload=payload, **kw)


def fish_capsule(radius: float, length: float) -> coal.Capsule:
    """A fish as a capsule: ``length`` [m] overall (cylinder part ``length - 2 radius``)."""
    return coal.Capsule(radius, max(length - 2.0 * radius, 1e-6))


__all__ = ["Payload", "PayloadCollisionModel", "fish_capsule"]
