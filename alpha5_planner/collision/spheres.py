"""Sphere sets that contain the arm's collision shapes, conservative by construction.

A sphere model of the arm (every shape replaced by a few balls fixed in its joint's frame) is what
a compiled collision check works on: ball-ball and ball-primitive distances are a few flops, and
the distance between two unions of balls is a lower bound on the distance between the shapes they
contain. That bound is only safe if every point of the real shape is inside the union; here that
holds by the construction below (and ``tests/test_spheres.py`` checks it for every link by sampling
each shape's surface densely and by the shapes' geometry):

- **capsule** (half-length ``h`` along its z, radius ``r``): ``n >= 2`` centres evenly on the
  segment, both ends included, spacing ``s = 2h / (n - 1)``, radius ``R = sqrt(r^2 + (s/2)^2)``.
  A point of the capsule is within ``r`` of its nearest point ``c`` on the segment; if ``c`` is an
  end it is a centre (``r <= R``); else the offset is perpendicular to the segment and some centre
  is within ``s/2`` of ``c`` along it, so the point is within ``sqrt(r^2 + (s/2)^2) = R`` of it.
  ``R - r`` is the excess: ``n`` is the least that keeps it at most ``max_excess``.
- **box** (half sides ``a``): cut into ``n_x n_y n_z`` equal cells, a ball on each cell's centre
  with the cell's half-diagonal ``d`` as radius: every point of the box is in a cell, and every
  point of a cell is within its half-diagonal of the cell's centre. A cell's centre is at least
  the cell's smallest half side ``m`` inside the box, so no point of its ball is farther than
  ``d - m`` from the box: the excess. The longest cell side is cut until the excess is at most
  ``max_excess``.
- **sphere**: itself.

Other shapes (meshes, octrees) have no sphere set: :func:`shape_spheres` raises ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

#: Default largest distance a sphere set may reach beyond its shape [m] (capsules of the arm: 4 to
#: 7 balls each; the jaws' thin boxes: 24 each).
MAX_EXCESS = 0.005


@dataclass(frozen=True)
class SphereSet:
    """Balls fixed in one joint's frame that together contain one collision shape.

    Attributes:
        name: the shape's name (the geometry object's).
        joint: the Pinocchio joint that carries it (0: the world / the base).
        centres: (K, 3) in the joint's frame [m].
        radii: (K,) [m].
        excess: how far the union can reach beyond the shape, at most [m].
    """

    name: str
    joint: int
    centres: np.ndarray
    radii: np.ndarray
    excess: float


def capsule_spheres(half_length: float, radius: float, max_excess: float = MAX_EXCESS) -> tuple[np.ndarray, np.ndarray, float]:
    """``(centres (n, 3), radii (n,), excess)`` of a capsule along its own z (see the module)."""
    if not (half_length >= 0 and radius > 0 and max_excess > 0):
        raise ValueError(f"a capsule needs half_length >= 0, radius > 0 and max_excess > 0, got {half_length}, {radius}, {max_excess}")
    # R = sqrt(r^2 + (s/2)^2) <= r + e  <=>  s/2 <= sqrt((r + e)^2 - r^2)
    half_gap = math.sqrt((radius + max_excess) ** 2 - radius**2)
    n = max(2, int(math.ceil(half_length / half_gap)) + 1) if half_length > 0 else 1
    z = np.linspace(-half_length, half_length, n) if n > 1 else np.zeros(1)
    s = 2.0 * half_length / (n - 1) if n > 1 else 0.0
    R = math.sqrt(radius**2 + (s / 2.0) ** 2)
    centres = np.zeros((n, 3))
    centres[:, 2] = z
    return centres, np.full(n, R), R - radius


def box_spheres(half_sides, max_excess: float = MAX_EXCESS) -> tuple[np.ndarray, np.ndarray, float]:
    """``(centres (K, 3), radii (K,), excess)`` of a box centred on its origin (see the module)."""
    a = np.asarray(half_sides, dtype=float)
    if a.shape != (3,) or not np.all(a > 0) or not max_excess > 0:
        raise ValueError(f"a box needs three half sides > 0 and max_excess > 0, got {half_sides}, {max_excess}")
    n = np.ones(3, dtype=int)
    while True:
        half_cell = a / n
        diag = float(np.linalg.norm(half_cell))
        if diag - float(half_cell.min()) <= max_excess:
            break
        n[int(np.argmax(half_cell))] += 1  # cut the longest cell side
    axes = [(-a[i] + (2 * np.arange(n[i]) + 1) * half_cell[i]) for i in range(3)]
    centres = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    excess = diag - float(half_cell.min())  # see the module
    return centres, np.full(len(centres), diag), excess


def shape_spheres(shape, max_excess: float = MAX_EXCESS) -> tuple[np.ndarray, np.ndarray, float]:
    """The sphere set of a Coal shape in its own frame: capsule, box or sphere."""
    if isinstance(shape, coal.Capsule):
        return capsule_spheres(float(shape.halfLength), float(shape.radius), max_excess)
    if isinstance(shape, coal.Box):
        return box_spheres(np.asarray(shape.halfSide, dtype=float), max_excess)
    if isinstance(shape, coal.Sphere):
        return np.zeros((1, 3)), np.array([float(shape.radius)]), 0.0
    raise ValueError(f"no sphere set for a {type(shape).__name__} (capsules, boxes and spheres have one)")


def arm_spheres(geom_model: pin.GeometryModel, max_excess: float = MAX_EXCESS) -> list[SphereSet]:
    """One :class:`SphereSet` per geometry object of ``geom_model`` (e.g. ``robot.collision_model``),
    in its joint's frame (the object's placement applied)."""
    out = []
    for g in geom_model.geometryObjects:
        c, r, e = shape_spheres(g.geometry, max_excess)
        M = g.placement
        out.append(SphereSet(g.name, int(g.parentJoint), c @ np.asarray(M.rotation).T + np.asarray(M.translation), r, e))
    return out
