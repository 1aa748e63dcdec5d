"""The jaws and what they close on, for the pick (:mod:`.pick`), its replay (:mod:`.pick_replay`), the
grasp check of the reach map (:mod:`.reach`) and random fish (:mod:`.pick_batch`): the robot with its
jaws locked at an opening, the grasp's margin inside the joint limits, a fish's overlaps with the
scene, the scene with or without the fish. It imports no other task module, so ``pick`` and
``reach`` both use it without importing each other in a circle (``pick`` calls ``reach`` for a base
offset; ``reach``'s grasp check needs only these).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..robot import Robot, load_robot
from ..scene import Obstacle, Scene

#: A grasp keeps this far inside the limits of base, shoulder and elbow [rad]: room for the
#: straight approach and retreat (a grasp at a limit has only half the directions to leave by).
GRASP_LIMIT_MARGIN = float(np.radians(2.0))


@lru_cache(maxsize=16)
def robot_with_jaws(opening: float) -> Robot:
    """The robot with its jaws locked at ``opening`` [m] (cached: robots are never mutated)."""
    return load_robot(jaw_opening=float(round(opening, 9)))


def scene_without(scene: Scene, name: str) -> Scene:
    s = scene.copy()
    if name in s:
        s.remove(name)
    return s


def scene_with(scene: Scene, obstacle: Obstacle) -> Scene:
    s = scene.copy()
    if obstacle.name in s:
        s.remove(obstacle.name)
    s.add(obstacle)
    return s


#: A carried fish may start this far into what it rests on (the floor under it) [m].
RESTING_CONTACT = 0.001


def fish_overlaps(fish, scene: Scene) -> list[str]:
    """Obstacles the capsule of ``fish`` (a :class:`~alpha5_planner.task.pick.Fish`: its pose and geometry)
    goes into deeper than :data:`RESTING_CONTACT` (resting on is fine)."""
    import coal

    T = fish.pose()
    out = []
    for o in scene:
        p, R = scene.pose(o.name)
        d = coal.distance(fish.geometry(), coal.Transform3s(T.rotation, T.translation), o.geometry,
                          coal.Transform3s(R, p), coal.DistanceRequest(), coal.DistanceResult())
        if d < -RESTING_CONTACT:
            out.append(o.name)
    return out


__all__ = ["GRASP_LIMIT_MARGIN", "RESTING_CONTACT", "robot_with_jaws", "scene_with", "scene_without", "fish_overlaps"]
