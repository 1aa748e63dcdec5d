"""Point-cloud obstacles: :func:`pointcloud_obstacle` builds a scene :class:`~alpha5_planner.scene.Obstacle`
from world points; the files, the octree and the removal of the arm's own points are
:mod:`.octree`'s, whose names are re-exported here (``alpha5_planner.pointcloud`` and
``alpha5_planner.collision.pointcloud``, the paths before the scene room, are this module).

It sits above :mod:`.core` (it builds an ``Obstacle``), :mod:`.octree` below it (``Obstacle.from_dict``
reads a ``type = "pointcloud"`` table with it): neither imports the other in a circle.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import SceneError
from .core import Obstacle
from .octree import (DEFAULT_SELF_MARGIN, arm_distance, make_octree, pointcloud_geometry, read_points,
                     remove_arm_points)


def pointcloud_obstacle(name: str, points, resolution: float, *, robot=None, q=None, margin: float = DEFAULT_SELF_MARGIN):
    """An :class:`~alpha5_planner.scene.Obstacle` from world points [m]; with ``robot`` and ``q``
    the points on the arm (within its shapes plus ``margin``) are removed first."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    removed = 0
    if q is not None:
        if robot is None:
            from ..robot import load_robot

            robot = load_robot()
        pts, removed = remove_arm_points(robot, q, pts, margin)
    if len(pts) == 0:
        raise SceneError(f"obstacle {name!r}: no points left after removing the arm's own")
    spec = {"name": name, "type": "pointcloud", "resolution": float(resolution), "_points": int(len(pts)),
            "_points_removed": removed}
    return Obstacle(name, "pointcloud", make_octree(pts, resolution), np.zeros(3), spec=spec)


__all__ = ["read_points", "make_octree", "arm_distance", "remove_arm_points", "pointcloud_obstacle", "pointcloud_geometry",
           "DEFAULT_SELF_MARGIN"]
