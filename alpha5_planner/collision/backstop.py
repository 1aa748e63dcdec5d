"""The scene's firmware backstop: at most 4 boxes and 4 cylinders that cover what the motion comes near.

The arm's own kinematics controller keeps out of up to four axis-aligned boxes and four cylinders
(``bridge/keepout.py``, docs/bridge.md). :func:`choose_backstop` picks them for one motion:

1. every obstacle the arm comes within ``near`` (default 5 cm) of anywhere along the path (the
   project's collision model, every pair's distance at configurations no more than
   ``STEP`` [rad] apart on any joint) must be covered;
2. each is covered by its tightest volume grown by ``margin`` (default 20 mm, the radius of the
   arm's tubes: the controller watches the arm's skeleton, not its surface): a sphere, cylinder
   or capsule by a cylinder, a box by a box (an axis-aligned one exactly, a turned one by its
   axis-aligned bounding box), a point by a small box, a mesh or point cloud by its bounding
   box, and an axis-aligned half-space (floor, wall) by a large box: its part within ``reach``
   of the base on every axis;
3. a volume must not hold any point of the arm's skeleton along the planned motion (the arm
   would stop itself on a valid plan): its margin is halved until it does not, down to
   ``min_margin`` (1 mm); a volume still entered is a *conflict* (reported, and sent: the motion
   does enter the obstacle's neighbourhood);
4. more than 4 cylinders: those that cost least as boxes become boxes; more than 4 boxes: the
   two whose merged bounding box adds the least volume and holds no point of the motion are
   merged, again and again; what still does not fit is *uncovered*, the farthest from the
   motion first, and reported: the caller chooses whether to proceed.

Every real obstacle that is covered lies inside the union of the volumes, grown by at least
``min_margin`` (each volume's own margin is in :attr:`BackstopVolume.margin`). Coordinates are
the arm's base frame (the project's world frame) in metres; the codec converts to the
firmware's millimetres. Moving obstacles are covered where they are at t = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import params as P
from ..exceptions import ConfigurationError

MAX_BOXES = 4
MAX_CYLINDERS = 4
DEFAULT_NEAR = 0.05  # [m]
DEFAULT_MARGIN = P.LINK_RADIUS  # [m]
MIN_MARGIN = 0.001  # [m]
#: Half-spaces are covered within this distance of the base on every axis [m] (the arm reaches
#: about 0.42 m from its base axis and its mounting tube 0.15 m behind it).
REACH = 0.7
#: Largest joint step between the configurations the distances are taken at [rad].
STEP = 0.02
#: Spacing of the arm's skeleton points (as the emulated controller checks them) [m].
POINT_SPACING = 0.010


@dataclass(frozen=True)
class BackstopVolume:
    """One volume to send. ``kind`` "box": ``lo``, ``hi`` corners; "cylinder": ``p1``, ``p2``, ``radius``.

    ``covers``: the obstacles it covers; ``margin``: how far it reaches beyond them at least [m].
    """

    kind: str
    covers: tuple[str, ...]
    margin: float
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    p1: np.ndarray | None = None
    p2: np.ndarray | None = None
    radius: float = 0.0

    def contains(self, points) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if self.kind == "box":
            return np.all((p > self.lo) & (p < self.hi), axis=1)
        axis = self.p2 - self.p1
        length = float(np.linalg.norm(axis))
        u = axis / length
        s = (p - self.p1) @ u
        radial = np.linalg.norm((p - self.p1) - np.outer(s, u), axis=1)
        return (s > 0) & (s < length) & (radial < self.radius)

    def volume(self) -> float:
        if self.kind == "box":
            return float(np.prod(self.hi - self.lo))
        return math.pi * self.radius ** 2 * float(np.linalg.norm(self.p2 - self.p1))

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        if self.kind == "box":
            return self.lo, self.hi
        u = (self.p2 - self.p1) / np.linalg.norm(self.p2 - self.p1)
        ext = self.radius * np.sqrt(np.clip(1.0 - u ** 2, 0.0, 1.0))
        return np.minimum(self.p1, self.p2) - ext, np.maximum(self.p1, self.p2) + ext

    def as_box(self) -> "BackstopVolume":
        lo, hi = self.aabb()
        return BackstopVolume("box", self.covers, self.margin, lo=lo, hi=hi)

    def describe(self) -> str:
        mm = lambda v: "(" + ", ".join(f"{1000 * x:.0f}" for x in v) + ")"  # noqa: E731
        what = (f"box {mm(self.lo)}..{mm(self.hi)} mm" if self.kind == "box"
                else f"cylinder {mm(self.p1)}-{mm(self.p2)} mm, radius {1000 * self.radius:.0f} mm")
        return f"{what} covering {', '.join(self.covers)} (margin {1000 * self.margin:.0f} mm)"


@dataclass(frozen=True)
class BackstopChoice:
    """What :func:`choose_backstop` chose.

    Attributes:
        boxes, cylinders: the volumes (at most 4 each).
        near: ``{obstacle: smallest distance to the arm along the motion}`` of the obstacles to cover [m].
        uncovered: ``{obstacle: why}`` of obstacles within ``near`` that no volume covers.
        conflicts: descriptions of volumes the planned motion itself enters (the arm would stop there).
        near_distance: the ``near`` asked for [m].
    """

    boxes: tuple[BackstopVolume, ...]
    cylinders: tuple[BackstopVolume, ...]
    near: dict
    uncovered: dict = field(default_factory=dict)
    conflicts: tuple[str, ...] = ()
    near_distance: float = DEFAULT_NEAR

    @property
    def volumes(self) -> tuple[BackstopVolume, ...]:
        return (*self.boxes, *self.cylinders)

    @property
    def complete(self) -> bool:
        return not self.uncovered

    def summary(self) -> str:
        s = (f"{len(self.boxes)} box(es) and {len(self.cylinders)} cylinder(s) cover {len(self.near) - len(self.uncovered)} "
             f"of the {len(self.near)} obstacle(s) the arm comes within {1000 * self.near_distance:.0f} mm of")
        if self.uncovered:
            s += "; NOT covered: " + "; ".join(f"{k} ({v})" for k, v in self.uncovered.items())
        if self.conflicts:
            s += "; the planned motion itself enters: " + "; ".join(self.conflicts)
        return s


def arm_points(q, spacing: float = POINT_SPACING) -> np.ndarray:
    """The arm's skeleton at ``q`` [m] (N, 3): the points the emulated controller checks.

    The same points as ``bridge.keepout.arm_points`` (the bridge cannot import this module, nor
    this one the bridge; a test holds the two equal): frames 1, 2, 3 of the DH chain, then the
    forearm to the jaw tip, every ``spacing``.
    """
    f = P.dh_frames(q)
    o1, o2, o3, o5 = (f[i][:3, 3] for i in (1, 2, 3, 5))
    tip = o3 + (o5 - o3) * (P.FOREARM_JAW_TIP / P.FOREARM_END_POINT)
    pts = []
    for a, b in ((o1, o2), (o2, o3), (o3, tip)):
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / spacing - 1e-9)))
        pts.append(a + np.linspace(0.0, 1.0, n + 1)[:-1, None] * (b - a))
    pts.append(tip[None])
    return np.concatenate(pts)


def _dense(path, step: float = STEP) -> np.ndarray:
    path = np.atleast_2d(np.asarray(path, dtype=float))
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, math.ceil(float(np.abs(b - a).max()) / step))
        out.extend(a + (k / n) * (b - a) for k in range(1, n + 1))
    return np.array(out)


def _axis_aligned(R: np.ndarray) -> np.ndarray | None:
    """The permutation of a rotation that only swaps/flips axes (None otherwise): world axis i = local perm[i]."""
    A = np.abs(R)
    if not np.allclose(np.sort(A, axis=1)[:, :2], 0.0, atol=1e-9):
        return None
    return np.argmax(A, axis=1)


def _candidates(ob, m: float, reach: float, axis=(0.0, 0.0, 1.0)):
    """(preferred volume, alternative box or None) for one obstacle grown by ``m``; None if impossible.

    ``axis``: the direction of a sphere's covering cylinder (any: the sphere is inside each).
    """
    kind, c, R, spec = ob.kind, np.asarray(ob.position, float), np.asarray(ob.rotation, float), ob.spec
    name = (ob.name,)
    if kind in ("sphere", "point"):
        r = float(spec.get("radius", 0.0)) + m
        box = BackstopVolume("box", name, m, lo=c - r, hi=c + r)
        if kind == "point":
            return box, None
        z = r * np.asarray(axis, float) / np.linalg.norm(axis)
        return BackstopVolume("cylinder", name, m, p1=c - z, p2=c + z, radius=r), box
    if kind == "box":
        half = np.asarray(spec["size"], float) / 2
        perm = _axis_aligned(R)
        ext = half[perm] if perm is not None else np.abs(R) @ half
        return BackstopVolume("box", name, m, lo=c - ext - m, hi=c + ext + m), None
    if kind in ("cylinder", "capsule"):
        r = float(spec["radius"])
        half_len = float(spec["length"]) / 2 + (r if kind == "capsule" else 0.0)
        u = R[:, 2]
        cyl = BackstopVolume("cylinder", name, m, p1=c - (half_len + m) * u, p2=c + (half_len + m) * u, radius=r + m)
        return cyl, cyl.as_box()
    if kind == "halfspace":
        n = np.asarray(spec["normal"], float)
        off = float(spec["offset"]) / np.linalg.norm(n)  # the solid: u . x <= off, u the unit normal
        n = n / np.linalg.norm(n)
        k = int(np.argmax(np.abs(n)))
        if not np.isclose(abs(n[k]), 1.0, atol=1e-9):
            return None
        lo, hi = np.full(3, -reach), np.full(3, reach)
        if n[k] > 0:  # x_k <= off
            hi[k] = off + m
        else:  # -x_k <= off: x_k >= -off
            lo[k] = -off - m
        if hi[k] <= lo[k]:
            return None
        return BackstopVolume("box", name, m, lo=lo, hi=hi), None
    # mesh, point cloud: the bounding box of the geometry
    try:
        g = ob.geometry
        g.computeLocalAABB()
        bmin, bmax = np.asarray(g.aabb_local.min_), np.asarray(g.aabb_local.max_)
    except Exception:  # noqa: BLE001 - a shape without a bounding box
        return None
    corners = np.array([[x, y, z] for x in (bmin[0], bmax[0]) for y in (bmin[1], bmax[1]) for z in (bmin[2], bmax[2])])
    world = corners @ R.T + (0.0 if kind == "pointcloud" else c)
    return BackstopVolume("box", name, m, lo=world.min(axis=0) - m, hi=world.max(axis=0) + m), None


def choose_backstop(robot, scene, path, *, near: float = DEFAULT_NEAR, margin: float = DEFAULT_MARGIN,
                    min_margin: float = MIN_MARGIN, reach: float = REACH) -> BackstopChoice:
    """At most 4 boxes and 4 cylinders covering every obstacle the motion comes within ``near`` of.

    ``path``: (N, 4) joint configurations [rad] (a plan's path or a trajectory's samples, in
    order; the motion between them is taken as straight in joint space). See the module docstring.
    """
    from .model import CollisionModel

    for what, v in (("near", near), ("margin", margin), ("min_margin", min_margin), ("reach", reach)):
        if not (math.isfinite(v) and v >= 0):
            raise ConfigurationError(f"backstop {what} must be 0 or more metres, got {v!r}")
    if min_margin > margin:
        raise ConfigurationError(f"backstop min_margin {min_margin} m is above margin {margin} m")
    qs = _dense(path)
    if scene is None or len(scene) == 0:
        return BackstopChoice((), (), {}, near_distance=near)
    cm = CollisionModel(robot, scene, self_collision=False)
    best: dict[str, float] = {}
    for q in qs:
        D = cm.distances(q)
        for d, pair in zip(D.distance, D.pairs):
            if d < best.get(pair.other_name, math.inf):
                best[pair.other_name] = float(d)
    close = {k: v for k, v in best.items() if v <= near}
    motion = np.concatenate([arm_points(q) for q in qs])

    def clear(v: BackstopVolume) -> bool:
        return not v.contains(motion).any()

    uncovered: dict[str, str] = {}
    conflicts: list[str] = []
    chosen: list[tuple[BackstopVolume, BackstopVolume | None]] = []
    for name in sorted(close, key=close.get):
        ob = scene.obstacle(name)
        m = margin
        axes = [(0.0, 0.0, 1.0)]
        if ob.kind == "sphere":  # the cylinder's side faces the motion: tight where the arm passes
            c = np.asarray(ob.position, float)
            d = motion[np.argmin(np.linalg.norm(motion - c, axis=1))] - c
            d = d / (np.linalg.norm(d) or 1.0)
            side = np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.cross(d, [1.0, 0.0, 0.0])
            axes += [side, np.cross(d, side), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]
        while True:
            cand = _candidates(ob, m, reach)
            for ax in axes[1:]:
                if cand is None or clear(cand[0]):
                    break
                cand = _candidates(ob, m, reach, ax)
            if cand is None:
                uncovered[name] = (f"a {ob.kind} not aligned with the base frame's axes"
                                   if ob.kind == "halfspace" else f"no bounding volume for a {ob.kind}")
                break
            vol, alt = cand
            if clear(vol) or m <= min_margin:
                if not clear(vol):
                    if alt is not None and clear(alt):
                        vol, alt = alt, None
                    else:
                        conflicts.append(vol.describe())
                chosen.append((vol, alt if alt is not None and clear(alt) else None))
                break
            m = max(min_margin, m / 2)
    # too many cylinders: the cheapest as boxes become boxes
    cyl = [c for c in chosen if c[0].kind == "cylinder"]
    while len(cyl) > MAX_CYLINDERS:
        costs = [((alt.volume() if alt is not None else vol.as_box().volume()) - vol.volume(), i)
                 for i, (vol, alt) in enumerate(cyl)]
        _, i = min(costs)
        vol, alt = cyl.pop(i)
        box = alt if alt is not None else vol.as_box()
        chosen = [c for c in chosen if c[0] is not vol] + [(box, None)]
    cylinders = [c[0] for c in chosen if c[0].kind == "cylinder"]
    boxes = [c[0] for c in chosen if c[0].kind == "box"]
    while len(boxes) > MAX_BOXES:
        merges = []
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                lo, hi = np.minimum(boxes[i].lo, boxes[j].lo), np.maximum(boxes[i].hi, boxes[j].hi)
                mb = BackstopVolume("box", boxes[i].covers + boxes[j].covers, min(boxes[i].margin, boxes[j].margin),
                                    lo=lo, hi=hi)
                if clear(mb):
                    merges.append((mb.volume() - boxes[i].volume() - boxes[j].volume(), i, j, mb))
        if merges:
            _, i, j, mb = min(merges, key=lambda x: x[0])
            boxes = [b for k, b in enumerate(boxes) if k not in (i, j)] + [mb]
            continue
        # nothing merges without stopping the motion: leave out the box farthest from it
        far = max(range(len(boxes)), key=lambda k: min(close[n] for n in boxes[k].covers))
        for n in boxes[far].covers:
            uncovered[n] = "more than 4 boxes needed and no two merge without holding the motion"
        boxes.pop(far)
    return BackstopChoice(tuple(boxes), tuple(cylinders), close, uncovered, tuple(conflicts), near)
