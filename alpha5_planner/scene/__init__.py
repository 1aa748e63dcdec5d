"""The scene room, the lowest that knows obstacles: :class:`Obstacle` and :class:`Scene` (TOML in and
out, moving obstacles) in :mod:`.core`; point clouds in :mod:`.octree` (files, the Coal octree, the
arm's own points removed) and :mod:`.pointcloud` (:func:`~.pointcloud.pointcloud_obstacle`).

``from alpha5_planner.scene import Scene, Obstacle, ...`` is the public path; every name of
:mod:`.core` is also reachable here as an attribute (``scene.MAX_MESH_BYTES``). A test that patches
a name the scene looks up patches :mod:`alpha5_planner.scene.core`, where it is looked up.
"""

from __future__ import annotations

from . import core
from .core import (KIND_OPTIONAL_FIELDS, MAX_MESH_BYTES, OBSTACLE_TYPES, OPTIONAL_FIELDS, REQUIRED_FIELDS, TASK_TABLES,
                   Obstacle, Scene, rpy_matrix, thesis_scene)

__all__ = ["Obstacle", "Scene", "rpy_matrix", "thesis_scene", "OBSTACLE_TYPES", "REQUIRED_FIELDS", "OPTIONAL_FIELDS",
           "KIND_OPTIONAL_FIELDS", "MAX_MESH_BYTES", "TASK_TABLES", "core"]


def __getattr__(name: str):
    """Any other name of :mod:`.core` (as ``alpha5_planner.scene.X`` gave it before the move)."""
    if name.startswith("__"):
        raise AttributeError(name)
    try:
        return getattr(core, name)
    except AttributeError:
        raise AttributeError(f"module 'alpha5_planner.scene' has no attribute {name!r}") from None
