"""The collision room: the arm's collision model, motion bounds and certified advancement, and the
carried payload.

- :mod:`.model`: :class:`CollisionModel` (distances of the arm against itself and a scene), the
  path checks (``densify``, ``path_clearance``, ``obstacle_clearance``, ``outside_limits``);
- :mod:`.motion_bounds`: how far a shape can move for a joint step (certified advancement);
- :mod:`.dense`: the dense check's sweep, coarse to fine (plan()'s final check, ``smallest_distance``);
- :mod:`.payload`: a shape carried in the jaws (``CollisionModel(robot, scene, payload=Payload(...))``).

``from alpha5_planner.collision import CollisionModel, densify, ...`` is the public path; every
name of :mod:`.model` is also reachable here as an attribute (``collision.PLANE_REFRESH``). Point
clouds are obstacles of the scene (:mod:`alpha5_planner.scene.pointcloud`; ``collision.pointcloud``,
their path before, is that module).
"""

from __future__ import annotations

from . import model
from .model import (COARSE_FRACTIONS, PLANE_REFRESH, REACH_BOUND, SUBSEGMENT, Clearance, CollisionModel, Distances,
                    Pair, PathCheck, densify, obstacle_clearance, outside_limits, path_clearance, smallest_distance)

__all__ = ["CollisionModel", "Pair", "Distances", "PathCheck", "Clearance", "densify", "path_clearance",
           "obstacle_clearance", "smallest_distance", "outside_limits", "REACH_BOUND", "SUBSEGMENT",
           "COARSE_FRACTIONS", "PLANE_REFRESH", "model"]


def __getattr__(name: str):
    """Any other name of :mod:`.model` (as ``alpha5_planner.collision.X`` gave it before the move)."""
    if name.startswith("__"):
        raise AttributeError(name)
    try:
        return getattr(model, name)
    except AttributeError:
        raise AttributeError(f"module 'alpha5_planner.collision' has no attribute {name!r}") from None
