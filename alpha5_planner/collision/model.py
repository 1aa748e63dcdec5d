"""Collision queries of the arm against itself and a scene, on Coal through Pinocchio.

A :class:`CollisionModel` owns a copy of the arm's Pinocchio ``GeometryModel`` with the scene's
obstacles added on the world (joint 0), the active pairs, and its own ``GeometryData``: one per
user, nothing shared. Pairs are:

- every arm shape against every obstacle;
- the self pairs of :meth:`Robot.self_collision_pairs` (non-adjacent bodies that can meet);
- with a carried ``payload`` (a shape attached to a frame, :class:`~alpha5_planner.collision.payload.Payload`):
  the payload against every obstacle, and against every arm shape not rigid with it (not on its
  frame's joint: the fingers hold it).

The arm shape is always the *first* of a pair, so ``point_arm`` is on the arm and ``point_other``
on the obstacle (or on the other link, for a self pair).

Signed distances: Coal returns a negative distance for shapes in contact (penetration depth),
with the witness points of that contact.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from . import dense
from . import deadline as overall
from .motion_bounds import GRAZE_COLUMNS, LeverModel
# the advancement's per-step bookkeeping, numpy and compiled twins (collision/scan.py); looked up
# here by CollisionModel._advance, so a test puts the numpy twin in its place as model._scan
from .scan import PLANE_REFRESH, _scan, _scan_py
from ..robot import Robot
from ..scene import Scene


#: [m] how far :func:`defined_witness` nudges the other shape to get defined witness points
WITNESS_NUDGE = 1e-7


def defined_witness(geom_model, geom_data, arm: int, other: int, swap: bool = False):
    """``(distance, point on the arm shape, point on the other, normal from the arm shape to the
    other)`` of geometry objects ``arm`` and ``other`` as placed in ``geom_data``, all finite.

    Coal gives a finite distance but NaN witness points and normal when a sphere's centre lies
    exactly on a box face (the jaws are boxes): here the other shape is nudged by
    :data:`WITNESS_NUDGE` along each axis in turn and its first finite answer shifted back; if none
    is finite, the two shapes' origins (and +z). A non-finite distance reads as a contact (-1 mm).
    ``swap``: Coal answers with the other shape's point first (an octree)."""
    objs, placements = geom_model.geometryObjects, geom_data.oMg
    ga, go = objs[arm].geometry, objs[other].geometry
    Ma, Mo = placements[arm], placements[other]
    ta = coal.Transform3s(Ma.rotation, Ma.translation)
    for step in np.vstack([np.eye(3), -np.eye(3)]) * WITNESS_NUDGE:
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.enable_signed_distance = True
        dist = coal.distance(ga, ta, go, coal.Transform3s(Mo.rotation, Mo.translation + step), req, res)
        a, o, n = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2()), np.array(res.normal, dtype=float)
        if swap:
            a, o, n = o, a, -n
        if all(np.all(np.isfinite(x)) for x in (dist, a, o, n)) and np.linalg.norm(n) > 0.5:
            return float(dist), a, o - step, n / np.linalg.norm(n)
    return -1e-3, np.array(Ma.translation), np.array(Mo.translation), np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Pair:
    """One active pair. ``arm`` and ``other`` index the collision model's geometry objects."""

    arm: int
    other: int
    kind: str  # "obstacle" | "self"
    arm_name: str
    other_name: str  # the obstacle's name, or the other arm shape's name
    arm_joint: int  # Pinocchio joint carrying the arm shape
    other_joint: int  # 0 for an obstacle


@dataclass(frozen=True)
class Distances:
    """Distances of every active pair at one configuration.

    Attributes:
        distance: (P,) signed distance [m], negative in contact.
        point_arm: (P, 3) nearest point on the arm shape, world [m].
        point_other: (P, 3) nearest point on the obstacle or other link, world [m].
        pairs: the :class:`Pair` of each row.
    """

    distance: np.ndarray
    point_arm: np.ndarray
    point_other: np.ndarray
    pairs: tuple[Pair, ...]

    @property
    def min_distance(self) -> float:
        return float(self.distance.min()) if len(self.distance) else float("inf")

    def closest(self) -> Pair | None:
        return self.pairs[int(np.argmin(self.distance))] if len(self.distance) else None


class CollisionModel:
    """The arm (optionally a custom arm geometry) against itself and a :class:`Scene`.

    Args:
        robot: the loaded robot.
        scene: the obstacles; moved obstacles are picked up at the next query.
        self_collision: include the self pairs.
        self_margin_cap: if given, the margin asked of self pairs is at most this [m] (a margin
            is a clearance kept from obstacles; the links' clearance to each other is fixed by the
            arm's shape, e.g. 6 mm between the upper arm and the mounting tube when folded).
        arm_geometry: replace the arm's shapes (e.g. the thesis's segments between DH origins);
            no self pairs are built for a custom arm geometry.
        obstacle_kinds: if given, only obstacles of these kinds take part.
        cull_beyond: if given [m], leave out every arm-obstacle pair that provably stays farther
            apart than this over the whole joint range (exact culling, see :meth:`reach_balls`):
            an obstacle no arm shape can come within ``cull_beyond`` of costs nothing per query.
            Distances above ``cull_beyond`` may then be reported larger than they are (the pair
            that has them is not computed); a margin above it is refused. If a left-out obstacle
            is moved to where the bound no longer holds, the next query raises ``RuntimeError``
            (build without culling for scenes whose obstacles move around).
        second_order: certify arm-obstacle pairs along a path also with the second-order
            (grazing) bound of :func:`~alpha5_planner.motion_bounds._graze_py`, which lets a pair
            that slides past an obstacle at a small clearance be computed far less often; False:
            the first-order bound alone (the same verdicts, more distance queries).
        payload: a shape carried by the arm (``name``, ``geometry``, ``placement`` in the joint of
            ``frame``: a :class:`~alpha5_planner.collision.payload.Payload`), added as one more
            geometry (:attr:`payload_geom`, after the obstacles) with its pairs after the self pairs
            (named ``payload:<name>``; its pairs with the arm are built with or without
            ``self_collision``). Every query, bound and path check then covers it: its pairs are
            in :attr:`pairs` before anything is built from them. Not with ``cull_beyond`` (the
            culling bounds the arm's shapes only).
    """

    def __init__(
        self,
        robot: Robot,
        scene: Scene | None = None,
        *,
        self_collision: bool = True,
        arm_geometry: pin.GeometryModel | None = None,
        self_margin_cap: float | None = None,
        cull_beyond: float | None = None,
        second_order: bool = True,
        payload=None,
    ):
        self.robot = robot
        self.model = robot.model
        self.scene = scene if scene is not None else Scene()
        custom = arm_geometry is not None
        gm = (arm_geometry if custom else robot.collision_model).copy()
        self.geom_model_arm = arm_geometry if custom else robot.collision_model
        self.n_arm = gm.ngeoms
        if cull_beyond is not None and not (np.isfinite(cull_beyond) and cull_beyond >= 0):
            raise ValueError(f"cull_beyond must be None or a finite distance >= 0 m, got {cull_beyond!r}")
        if payload is not None and cull_beyond is not None:
            raise ValueError("cull_beyond bounds the arm's own shapes only: give a payload or cull_beyond, not both")
        self.cull_beyond = cull_beyond
        self.self_collision = bool(self_collision) and not custom
        self._obstacle_geom: dict[str, int] = {}
        self._culled: tuple[str, ...] = ()
        self._partial: dict[str, np.ndarray] = {}
        keep: dict[str, list[int]] = {}
        if cull_beyond is None:
            keep = {o.name: list(range(self.n_arm)) for o in self.scene}
        else:
            self._balls = self.reach_balls(robot, gm, self.n_arm)
            lower = self._obstacle_lower_bounds(self.scene.names)  # (n_obstacles, n_arm)
            near = lower <= cull_beyond
            names = self.scene.names
            any_near, all_near = near.any(axis=1), near.all(axis=1)
            keep = {names[k]: np.flatnonzero(near[k]).tolist() for k in np.flatnonzero(any_near).tolist()}
            self._culled = tuple(names[k] for k in np.flatnonzero(~any_near).tolist())
            self._partial = {names[k]: np.flatnonzero(~near[k]) for k in np.flatnonzero(any_near & ~all_near).tolist()}
        for k, name in enumerate(keep):  # the set-up of a dense scene (300 spheres: 0.5 s) checks the time limit
            if k % 32 == 0:
                overall.check()
            p, R = self.scene.pose(name)
            go = pin.GeometryObject(f"obstacle:{name}", 0, 0, pin.SE3(R, p), self.scene.obstacle(name).geometry)
            self._obstacle_geom[name] = gm.addGeometryObject(go)
        #: the carried shape (see ``payload``) and its geometry's index, or None
        self.payload = payload
        self.payload_geom: int | None = None
        if payload is not None:
            frame = robot.frame_id(payload.frame)
            joint = robot.model.frames[frame].parentJoint
            go = pin.GeometryObject(f"payload:{payload.name}", joint, frame, payload.placement, payload.geometry)
            self.payload_geom = gm.addGeometryObject(go)
        pairs: list[Pair] = []
        objs = gm.geometryObjects
        for i in range(self.n_arm):
            for name, j in self._obstacle_geom.items():
                if i in keep[name]:
                    pairs.append(Pair(i, j, "obstacle", objs[i].name, name, objs[i].parentJoint, 0))
        if self_collision and not custom:
            for i, j in robot.self_collision_pairs():
                pairs.append(Pair(i, j, "self", objs[i].name, objs[j].name, objs[i].parentJoint, objs[j].parentJoint))
        if payload is not None:
            k, joint = self.payload_geom, objs[self.payload_geom].parentJoint
            for name, j in self._obstacle_geom.items():
                pairs.append(Pair(k, j, "obstacle", objs[k].name, name, joint, 0))
            for i in range(self.n_arm):
                if objs[i].parentJoint != joint:
                    pairs.append(Pair(k, i, "self", objs[k].name, objs[i].name, joint, objs[i].parentJoint))
        for p in pairs:
            gm.addCollisionPair(pin.CollisionPair(p.arm, p.other))
        overall.check()
        self.geom_model = gm
        self.pairs: tuple[Pair, ...] = tuple(pairs)
        self.data = self.model.createData()
        self.geom_data = pin.GeometryData(gm)
        overall.check()
        for req in self.geom_data.distanceRequests:
            req.enable_signed_distance = True
        self._results = list(self.geom_data.distanceResults)
        self._margin = None
        self.self_margin_cap = self_margin_cap
        #: pairs whose Coal result has its nearest points the other way round (an octree second)
        self._swap = np.array([isinstance(objs[p.other].geometry, coal.OcTree) for p in pairs], dtype=bool)
        self._lever_model = None
        self._graze = None
        self.second_order = bool(second_order)
        self._pair_idx = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        self._is_self = np.array([p.kind == "self" for p in pairs], dtype=bool)
        self._scene_version = self.scene.version
        self._scene_names = self.scene.names
        self.obstacle_pairs = np.array([p.kind == "obstacle" for p in pairs], dtype=bool)
        self._margins_cache: dict[float, np.ndarray] = {}
        self._compute_pair = pin.computeDistance

    def fresh(self) -> "CollisionModel":
        """A model that answers as this one did when it was built: the same geometry, pairs and
        culling (shared, not copied), with its own Pinocchio data and Coal requests and results.
        Coal's GJK starts from each pair's last answer, so a model that has been asked before can
        differ from a new one by its tolerance (~1e-6 m); a fresh one does not, and costs a
        fraction of building (``plan()`` keeps one model per scene version and hands out fresh ones)."""
        c = copy.copy(self)
        c.data = self.model.createData()
        c.geom_data = pin.GeometryData(self.geom_model)
        for req in c.geom_data.distanceRequests:
            req.enable_signed_distance = True
        c._results = list(c.geom_data.distanceResults)
        c._margin = None
        c._margins_cache = {}
        return c

    # -- exact culling -----------------------------------------------------------------------
    @staticmethod
    def reach_balls(robot: Robot, geom_model: pin.GeometryModel, n_arm: int) -> tuple[np.ndarray, np.ndarray]:
        """(centres (n_arm, 3) [m], radii (n_arm,) [m]): a ball that holds each arm shape at every
        configuration of the joint range.

        A shape on the base (joint 0) does not move: its ball is around its own origin. A shape on
        body b >= 1 stays within ``sum(|o_{i+1} - o_i|, i < b) + extent`` of the first joint's
        origin ``o_1``, which does not move either (triangle inequality along the chain of joint
        origins, as in :meth:`lever_bounds`). A shape of unknown extent gets an infinite ball.
        """
        model = robot.model
        data = model.createData()
        pin.forwardKinematics(model, data, (robot.q_min + robot.q_max) / 2)
        hop = [0.0] * (model.njoints + 1)
        for i in range(1, model.njoints - 1):
            hop[i] = float(np.linalg.norm(data.oMi[i + 1].translation - data.oMi[i].translation))
        centres = np.zeros((n_arm, 3))
        radii = np.zeros(n_arm)
        for k in range(n_arm):
            g = geom_model.geometryObjects[k]
            ext = _extent(g.geometry)
            b = g.parentJoint
            if b == 0:
                centres[k] = (data.oMi[0] * g.placement).translation
                radii[k] = ext
            else:
                centres[k] = data.oMi[1].translation
                radii[k] = sum(hop[1:b]) + float(np.linalg.norm(g.placement.translation)) + ext
        return centres, radii

    def _obstacle_lower_bounds(self, names) -> np.ndarray:
        """(len(names), n_arm) lower bounds on the distance of each obstacle from each arm shape
        over the whole joint range [m]: ``dist(centre, obstacle) - radius`` of the shape's ball."""
        centres, radii = self._balls
        out = np.empty((len(names), self.n_arm))
        uniq, inverse = np.unique(centres, axis=0, return_inverse=True)
        inverse = np.asarray(inverse).reshape(-1)
        point = coal.Sphere(1e-9)
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.enable_signed_distance = True
        sphere_rows, sphere_pos, sphere_r = [], [], []
        poses, obstacles = self.scene._poses, self.scene._obstacles  # read only, no copies
        for k, name in enumerate(names):
            p, R = poses[name]
            geom = obstacles[name].geometry
            if isinstance(geom, coal.Sphere):
                sphere_rows.append(k)
                sphere_pos.append(p)
                sphere_r.append(geom.radius)
                continue
            tf = coal.Transform3s(np.asarray(R, dtype=float), np.asarray(p, dtype=float))
            for u, c in enumerate(uniq):
                res.clear()
                d = coal.distance(point, coal.Transform3s(np.eye(3), c), geom, tf, req, res) - 1e-9
                out[k, inverse == u] = d - radii[inverse == u]
        if sphere_rows:
            P = np.array(sphere_pos)
            d = np.linalg.norm(P[:, None, :] - centres[None, :, :], axis=2) - np.array(sphere_r)[:, None] - radii[None, :]
            out[sphere_rows] = d
        return out

    # -- motion bounds -----------------------------------------------------------------------
    def lever_model(self) -> LeverModel:
        """The lever bounds of every shape of this model (:class:`~alpha5_planner.motion_bounds.LeverModel`;
        obstacles are on the world and get none), and the pair index arrays, built on first use."""
        gm = self.geom_model
        if self._lever_model is None or self._lever_model.n_shapes != gm.ngeoms or self._pair_idx[0].shape[0] != len(self.pairs):
            self._lever_model = LeverModel.cached(self.model, gm, gm.ngeoms, self.n_arm)
            self._pair_idx = (np.array([p.arm for p in self.pairs], dtype=np.int64).reshape(-1),
                              np.array([p.other for p in self.pairs], dtype=np.int64).reshape(-1))
        return self._lever_model

    def _graze_table(self) -> tuple[np.ndarray, list]:
        """The second-order bound's table of this model's pairs (``LeverModel.graze_rows``: every
        arm-obstacle pair with a convex primitive obstacle, and every self pair; octrees and
        meshes get none), and which pairs have one, rebuilt when the obstacles move."""
        self.sync()
        key = self._scene_version
        if self._graze is None or self._graze[0] != key:
            objs = self.geom_model.geometryObjects
            placed: dict = {}  # each obstacle's shape and pose, read from Pinocchio once
            others = []
            for k, p in enumerate(self.pairs):
                if self._swap[k] or not self.second_order:
                    others.append(None)
                elif p.kind == "self":
                    others.append(p.other)
                else:
                    if p.other not in placed:
                        placed[p.other] = (objs[p.other].geometry, objs[p.other].placement, p.other)
                    others.append(placed[p.other])
            rows = self.lever_model().graze_rows([p.arm for p in self.pairs], others).reshape(len(self.pairs), GRAZE_COLUMNS)
            self._graze = (key, rows, (rows[:, 0] >= 0).tolist())
        return self._graze[1], self._graze[2]

    def lever_bounds(self) -> np.ndarray:
        """(P, nq) Lipschitz constants of the pair distances over the whole joint range [m/rad].

        ``|d_k(q') - d_k(q)| <= sum_j L[k, j] |q'_j - q_j|``: a joint-j rotation moves a point at
        the speed of its distance from joint j's axis, which :class:`~alpha5_planner.motion_bounds.LeverModel`
        bounds per shape (exactly for the shape's own joint, along the chain of joint origins for
        the joints before it). A self pair's distance changes only with the joints between its
        two bodies (:meth:`~alpha5_planner.motion_bounds.LeverModel.pair_constant`: the later
        shape's bounds at those joints, 0 at the joints before). Along a given segment
        :meth:`segment_clear` uses tighter, configuration-dependent bounds.
        """
        lm = self.lever_model()
        return lm.pair_constant(*self._pair_idx).reshape(len(self.pairs), self.model.nq)

    # -- scene sync ------------------------------------------------------------------------
    def sync(self) -> None:
        """Push the scene's current obstacle poses into the geometry (cheap if nothing moved)."""
        if self.scene.version == self._scene_version:
            return
        if self.scene.names != self._scene_names:
            raise RuntimeError(
                "obstacles were added to or removed from the scene after this CollisionModel was built; "
                "build a new CollisionModel (moving obstacles needs no rebuild)"
            )
        objs = self.geom_model.geometryObjects
        for name, j in self._obstacle_geom.items():
            p, R = self.scene._poses[name]
            objs[j].placement = pin.SE3(R, p)
        if self.cull_beyond is not None:
            names = self._culled + tuple(self._partial)
            if names:
                lower = self._obstacle_lower_bounds(names)
                for k, name in enumerate(names):
                    cols = slice(None) if k < len(self._culled) else self._partial[name]
                    if np.any(lower[k, cols] <= self.cull_beyond):
                        raise RuntimeError(
                            f"obstacle {name!r} moved to within {self.cull_beyond * 1000:.0f} mm of the arm's reach, but this "
                            "CollisionModel left it out (cull_beyond); build it with cull_beyond=None for obstacles that move"
                        )
        self._scene_version = self.scene.version

    # -- queries ---------------------------------------------------------------------------
    def _at(self, query, q, *args):
        """``query(model, data, geom_model, geom_data, q, *args)`` on the scene as it is now; a
        configuration of the wrong size or not numbers is refused in this package's terms."""
        self.sync()
        try:
            return query(self.model, self.data, self.geom_model, self.geom_data, np.asarray(q, dtype=float), *args)
        except (TypeError, ValueError):  # Pinocchio's size error, or not numbers: say it in our terms
            raise _bad_q(q, self.model.nq) from None

    def update(self, q) -> None:
        """Place every shape at configuration ``q`` (forward kinematics included)."""
        self._at(pin.updateGeometryPlacements, q)

    def distances(self, q) -> Distances:
        """Signed distance and nearest points of every active pair at ``q``."""
        self._at(pin.computeDistances, q)
        n = len(self.pairs)
        d = np.empty(n)
        p1 = np.empty((n, 3))
        p2 = np.empty((n, 3))
        for k, r in enumerate(self._results):
            d[k] = r.min_distance
            p1[k] = r.getNearestPoint1()
            p2[k] = r.getNearestPoint2()
        swap = self._swap
        if swap.any():  # Coal gives an octree's nearest point first
            p1[swap], p2[swap] = p2[swap].copy(), p1[swap].copy()
        bad = ~(np.isfinite(d) & np.isfinite(p1).all(axis=1) & np.isfinite(p2).all(axis=1))
        if bad.any():  # NaN from the geometry library never leaves this class
            self._defined_witnesses(np.flatnonzero(bad), d, p1, p2)
        return Distances(d, p1, p2, self.pairs)

    def _defined_witnesses(self, rows, d, p1, p2) -> None:
        """Replace non-finite witness points (and distances) of ``rows`` by :func:`defined_witness`'s, in place."""
        for k in rows:
            dist, a, o, _ = defined_witness(self.geom_model, self.geom_data, self.pairs[k].arm, self.pairs[k].other,
                                            bool(self._swap[k]))
            if not np.isfinite(d[k]):
                d[k] = dist
            p1[k], p2[k] = a, o

    def contact_normal(self, k: int) -> np.ndarray:
        """Coal's contact normal of pair ``k`` at the last query (from the arm shape to the other),
        or, where Coal's is not finite, :func:`defined_witness`'s."""
        n = np.asarray(self._results[k].normal, dtype=float)
        if np.all(np.isfinite(n)) and np.linalg.norm(n) > 0.5:
            return n
        return defined_witness(self.geom_model, self.geom_data, self.pairs[k].arm, self.pairs[k].other, bool(self._swap[k]))[3]

    def distance_values(self, q) -> np.ndarray:
        """Signed distances only (no nearest points copied out): the cheap query."""
        self._at(pin.computeDistances, q)
        return np.fromiter((r.min_distance for r in self._results), float, len(self._results))

    def min_distance(self, q) -> float:
        """Smallest signed distance over every active pair [m] (inf with no pairs)."""
        if not len(self.pairs):
            return float("inf")
        k = self._at(pin.computeDistances, q)  # the index of the pair with the smallest distance
        return float(self._results[k].min_distance)

    def in_collision(self, q, margin: float = 0.0) -> bool:
        """True if any active pair is closer than ``margin`` [m] (0: touching or penetrating).

        A boolean Coal query with ``security_margin = margin`` that stops at the first contact:
        about 3x cheaper than :meth:`min_distance` (same verdict, checked by the tests).
        """
        if not len(self.pairs):
            return False
        if margin != self._margin:
            margins = self.pair_margins(margin)
            for req, m in zip(self.geom_data.collisionRequests, margins.tolist()):
                req.security_margin = m
            self._margin = margin
        return bool(self._at(pin.computeCollisions, q, True))

    def pair_margins(self, margin: float) -> np.ndarray:
        """(P,) the margin each pair must keep: ``margin``, capped for self pairs if asked."""
        cached = self._margins_cache.get(margin)
        if cached is not None:
            return cached
        if self.cull_beyond is not None and margin > self.cull_beyond:
            raise ValueError(
                f"margin {margin} m exceeds this CollisionModel's cull_beyond ({self.cull_beyond} m): pairs farther apart "
                "than that were left out; build it with a larger cull_beyond"
            )
        m = np.full(len(self.pairs), float(margin))
        if self.self_margin_cap is not None:
            m[self._is_self] = np.minimum(m[self._is_self], self.self_margin_cap)
        m.flags.writeable = False
        if len(self._margins_cache) < 16:
            self._margins_cache[margin] = m
        return m

    def is_valid(self, q, margin: float = 0.0) -> bool:
        """Inside the joint limits and collision-free with ``margin``."""
        try:
            inside = np.shape(q) == (self.model.nq,) and self.robot.within_limits(q)
        except (TypeError, ValueError):
            inside = False
        if np.shape(q) != (self.model.nq,) or not inside and not np.all(np.isfinite(np.asarray(q, dtype=float))):
            raise _bad_q(q, self.model.nq)
        return inside and not self.in_collision(q, margin)

    # -- paths -----------------------------------------------------------------------------
    def segment_clear(self, q_a, q_b, margin: float = 0.0, min_step: float = 5e-4) -> tuple[bool, np.ndarray | None]:
        """Whether the straight joint segment q_a -> q_b keeps every pair farther than its margin.

        Conservative advancement, per pair: a pair's distance can shrink by at most
        ``L_k . |dq|`` per unit of the segment parameter (its lever bounds along this segment,
        :meth:`~alpha5_planner.motion_bounds.LeverModel.pair_rates`: each shape's distance from
        each joint axis, from forward kinematics at the segment's ends),
        so after an evaluation at ``s`` with slack ``d_k - margin_k`` the pair is certified up to
        ``s + slack / (L_k . |dq|)`` and is not computed again before that. The segment advances to
        the first place where some pair *could* reach its margin and computes only the pairs due
        there (usually one or two): between evaluations the clearance is certified, not sampled.
        ``min_step`` [m] of arm-point motion is the smallest advance (where a pair is within a hair
        of its margin the check degrades to sampling at that step).

        Coarse first: before the certified pass, the segment's midpoint (and, on a long segment,
        its quarters) gets a boolean query with the same margins (a colliding shortcut is usually
        rejected there, at the cost of a query or three: :data:`COARSE_FRACTIONS`).
        Returns ``(ok, bad)``: ``bad`` is a configuration on the segment that violates a margin
        (the first one met by the advancement, or the midpoint), None if ``ok``.
        """
        return self._advance(np.array([q_a, q_b], dtype=float), margin, min_step)

    def _advance(self, path: np.ndarray, margin: float, min_step: float = 5e-4) -> tuple[bool, np.ndarray | None]:
        """Per-pair conservative advancement along a polyline (see :meth:`segment_clear`).

        Each pair's certified slack is carried from one segment to the next (at a vertex the
        pair's distance is at least ``margin_k + rate_k * (due_k - 1)``), so a path of many short
        segments costs about as much as one segment of the same length."""
        overall.check()  # the caller's one time limit (plan(), pick()), if any
        P = len(self.pairs)
        if not P:
            return True, None
        levers = self.lever_model()
        margins = self.pair_margins(margin)
        model, data, gm, gd = self.model, self.data, self.geom_model, self.geom_data
        compute, results = self._compute_pair, self._results
        update = pin.updateGeometryPlacements
        idx = np.empty(P, dtype=np.int64)
        scan = _scan
        # coarse first: boolean queries at the midpoints of the long segments, then at their
        # quarters for the longer ones (a colliding shortcut usually fails at one of them, for a
        # query that costs about one step of the certified pass)
        for fractions in COARSE_FRACTIONS:
            for q_a, q_b in zip(path[:-1], path[1:]):
                travel = float(np.abs(q_b - q_a).sum()) * REACH_BOUND
                if travel > fractions[0] * min_step:
                    for f in fractions[1]:
                        q_mid = q_a + f * (q_b - q_a)
                        if self.in_collision(q_mid, margin):
                            return False, q_mid
        d0 = self.distance_values(path[0])
        lb = d0 - margins  # certified slack of every pair at the current vertex
        least = float(lb.min())
        if least <= 0.0:
            return False, path[0].copy()
        # no point of any shape moves further than sum_j |dq_j| C_j (the constant levers, payloads
        # included); a pair's distance changes by at most twice that (a self pair: both move)
        reach = float((levers.constant @ np.abs(np.diff(path, axis=0)).sum(axis=0)).max())
        if 2.0 * reach < least:
            return True, None  # no pair can close its smallest slack: certified as it stands
        # long segments in pieces of at most SUBSEGMENT rad (sum over the joints): the rate bounds
        # come from forward kinematics at the pieces' ends, so they follow the arm as it folds
        # and stretches along the segment instead of holding its worst for the whole of it
        path = _subdivide(path, SUBSEGMENT)
        # every segment's rate bounds at once; the bookkeeping between evaluations is one compiled
        # loop (_scan) that returns only where a pair is due
        dqs = np.diff(path, axis=0)
        absdq = np.abs(dqs)
        rates = levers.pair_rates(path, *self._pair_idx)  # (S, P) [m] per unit of s, configuration-dependent
        travel = absdq.sum(axis=1) * REACH_BOUND
        with np.errstate(divide="ignore"):
            ds_min = np.where(travel > 0, min_step / np.where(travel > 0, travel, 1.0), np.inf)
        due_at = np.empty(P)
        dist = np.empty(P)
        carry = np.empty(P)
        nrm = np.zeros((P, 3))
        plane = np.zeros((P, 4))  # each pair's separating plane (lower body's frame) and its slack then
        graze, grazed = self._graze_table()
        kin, pts = levers.kin, levers._pts
        # the first piece's certificates from the start's distances (computed above): first order
        # for every pair, and every pair with a grazing row handed to the scan as just computed,
        # with Coal's normal, so that the second-order bound certifies it from the start and its
        # separating plane is kept for the pieces after (a pair the arm only passes is then often
        # never computed again: 73 -> 19 Coal calls a query among 1,000 far spheres, 20-30 % fewer
        # on the benchmark queries)
        r0 = rates[0]
        with np.errstate(divide="ignore"):
            due_at[:] = np.where(r0 > 0, lb / np.where(r0 > 0, r0, 1.0), np.inf)
        carry[:] = np.where(r0 > 0, lb - r0, lb)
        near = np.flatnonzero(grazed)
        n = len(near)
        idx[:n] = near
        dist[:n] = d0[near]
        for i, k in enumerate(near.tolist()):
            nrm[i] = results[k].normal
        q = path[0].copy()
        seg, s, fresh = 0, 0.0, False
        while True:
            seg, s, n = scan(lb, due_at, rates, ds_min, seg, s, fresh, idx, n, dist, margins, path, dqs, q,
                             carry, nrm, graze, kin, pts, plane)
            if n <= 0:
                break
            fresh = False
            update(model, data, gm, gd, q)
            for i, k in enumerate(idx[:n].tolist()):
                res = compute(gm, gd, k)
                dist[i] = res.min_distance
                if grazed[k]:  # the contact normal, for the second-order bound
                    nrm[i] = res.normal
        if n < 0:
            return False, q.copy()
        return True, None

    def check_path(self, path, resolution: float = 0.002, margin: float = 0.0, distances: bool = False) -> "PathCheck":
        """Check a piecewise-linear joint path: limits, and every pair farther than ``margin`` [m].

        By default each segment is checked by conservative advancement (:meth:`segment_clear`):
        certified between its evaluations, and cheap where the arm is clear. With
        ``distances=True`` (implied by ``margin = -inf``) each segment is instead sampled densely so
        that no point of the arm moves more than ``resolution`` [m] between samples, and the
        smallest distance found is reported: an independent check of a planner's own bookkeeping.
        """
        try:
            path = np.atleast_2d(np.asarray(path, dtype=float))
        except (TypeError, ValueError):
            raise _bad_q(path, self.model.nq) from None
        if path.ndim != 2 or path.shape[1] != self.model.nq or not np.all(np.isfinite(path)):
            from ..exceptions import ConfigurationError

            raise ConfigurationError(f"a path must be finite joint vectors of shape (N, {self.model.nq}) [rad], got shape {path.shape}")
        distances = distances or not np.isfinite(margin)
        outside = outside_limits(self.robot, path)
        if outside is not None:
            return outside
        overall.check()  # the caller's one time limit (plan(), pick()), if any
        if not distances:
            checked = 0
            if len(path) == 1:
                ok = not self.in_collision(path[0], margin)
                return PathCheck(ok, float("nan"), None if ok else path[0], 1, "" if ok else "collision")
            ok, bad = self._advance(path, margin)
            checked = len(path) - 1
            return PathCheck(ok, float("nan"), bad, checked, "" if ok else "collision")
        worst = float("inf")
        checked = 0
        uniform = self.self_margin_cap is None or margin <= self.self_margin_cap
        for q in densify(path, resolution):
            checked += 1
            if not checked & 255:
                overall.check()
            if uniform:  # one margin for every pair: the smallest distance decides
                d = self.min_distance(q)
                worst = min(worst, d)
                bad = d <= margin
            else:
                dv = self.distance_values(q)
                worst = min(worst, float(dv.min()) if len(dv) else worst)
                bad = bool(len(dv)) and bool(np.any(dv <= self.pair_margins(margin)))
            if bad:
                return PathCheck(False, worst, q, checked, "collision")
        return PathCheck(True, worst, None, checked, "")


def outside_limits(robot: Robot, path: np.ndarray) -> "PathCheck | None":
    """The failed :class:`PathCheck` of a polyline with a vertex outside the joint limits (the
    first such vertex), or None: the box is convex, so vertices inside keep segments inside
    (``Robot.within_limits``' 1e-9 rad of tolerance, all vertices at once)."""
    inside = np.all(path >= robot.q_min - 1e-9, axis=1) & np.all(path <= robot.q_max + 1e-9, axis=1)
    if inside.all():
        return None
    return PathCheck(False, float("nan"), path[int(np.argmin(inside))], 0, "outside joint limits")


def _extent(shape) -> float:
    """Radius of a ball around the shape's own origin that holds the shape [m] (inf if unknown)."""
    if isinstance(shape, coal.Capsule):
        return float(shape.halfLength + shape.radius)
    if isinstance(shape, coal.Box):
        return float(np.linalg.norm(shape.halfSide))
    if isinstance(shape, coal.Sphere):
        return float(shape.radius)
    if isinstance(shape, coal.Cylinder):
        return float(np.hypot(shape.halfLength, shape.radius))
    return float("inf")


def _bad_q(q, nq: int):
    from ..exceptions import ConfigurationError

    try:
        shape = np.shape(np.asarray(q, dtype=float))
    except (TypeError, ValueError):
        return ConfigurationError(f"q must be {nq} numbers (base, shoulder, elbow, wrist) in radians, got {q!r}")
    return ConfigurationError(f"q must have {nq} values (base, shoulder, elbow, wrist) in radians, got shape {shape}")


#: The coarse pass of :meth:`CollisionModel.segment_clear`: (segments whose arm-point travel
#: exceeds this many minimum steps, the fractions of them queried), in the order they are tried.
COARSE_FRACTIONS = ((8.0, (0.5,)), (40.0, (0.25, 0.75)))

#: The longest piece [rad, sum over the joints] the certified pass bounds the rates over at once.
SUBSEGMENT = 0.5


def _subdivide(path: np.ndarray, longest: float) -> np.ndarray:
    """The polyline with every segment longer than ``longest`` (sum of |dq|) cut into equal pieces."""
    steps = np.abs(np.diff(path, axis=0)).sum(axis=1)
    n = np.maximum(1, np.ceil(steps / longest)).astype(int)
    if int(n.max()) == 1:
        return path
    out = [path[:1]]
    for a, b, k in zip(path[:-1], path[1:], n.tolist()):
        t = np.arange(1, k + 1)[:, None] / k
        out.append(a + t * (b - a))
    res = np.vstack(out)
    res[-1] = path[-1]
    return res


#: An upper bound on the distance of any point of the arm from any joint axis [m]: a joint step
#: of dq moves no point of the arm more than sum(|dq|) * REACH_BOUND.
REACH_BOUND = 0.46


#: Most configurations :func:`densify` makes (about 130 MB): a path swinging each joint over its
#: whole range a hundred times at 2 mm needs a few hundred thousand.
MAX_DENSE_SAMPLES = 4_000_000


def densify(path: np.ndarray, resolution: float = 0.002) -> np.ndarray:
    """Configurations along a piecewise-linear path, spaced so no arm point moves > resolution."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    if len(path) < 2:
        return path.copy()
    from ..exceptions import ConfigurationError

    d = np.diff(path, axis=0)
    if not (np.all(np.isfinite(d)) and np.isfinite(resolution) and resolution > 0):
        raise ConfigurationError(f"densify: the path must be finite and the resolution positive, got {resolution!r} m")
    need = float(np.sum(np.maximum(1.0, np.ceil(np.abs(d).sum(axis=1) * REACH_BOUND / resolution))))
    if need > MAX_DENSE_SAMPLES:
        raise ConfigurationError(f"densify: the path needs {need:.3g} samples at {resolution:g} m; at most "
                                 f"{MAX_DENSE_SAMPLES:,} are made (collision.model.MAX_DENSE_SAMPLES): a path "
                                 f"that long is not a path of the arm (check its units and its joints)")
    n = np.maximum(1, np.ceil(np.abs(d).sum(axis=1) * REACH_BOUND / resolution)).astype(np.int64)
    # all segments at once, the same numbers as a + linspace(0, 1, n + 1)[1:] * (b - a) per segment
    ends = np.cumsum(n)
    k = np.arange(1.0, ends[-1] + 1.0) - np.repeat((ends - n).astype(float), n)
    s = k * np.repeat(1.0 / n, n)
    s[ends - 1] = 1.0
    out = np.empty((ends[-1] + 1, path.shape[1]))
    out[0] = path[0]
    np.multiply(s[:, None], np.repeat(d, n, axis=0), out=out[1:])
    out[1:] += np.repeat(path[:-1], n, axis=0)
    return out


@dataclass(frozen=True)
class PathCheck:
    """Outcome of :meth:`CollisionModel.check_path`."""

    ok: bool
    min_distance: float  # [m] smallest distance seen (up to the first failure); nan unless asked
    first_invalid: np.ndarray | None
    checked: int  # configurations checked
    reason: str


@dataclass(frozen=True)
class Clearance:
    """The smallest distances along a path (or at one configuration), obstacles and self apart.

    Always measured on the real arm's collision shapes (:attr:`Robot.collision_model`).

    Attributes:
        obstacle: smallest arm-obstacle distance [m] (inf without obstacles; negative in contact).
        obstacle_pair: (arm shape, obstacle name) of that distance, or None without obstacles.
        self_distance: smallest distance between two links of the arm [m] (inf without self pairs).
        self_pair: (arm shape, arm shape) of that distance, or None.
        obstacle_q, self_q: (4,) the configurations [rad] where each minimum was found (or None).
    """

    obstacle: float
    obstacle_pair: tuple[str, str] | None
    self_distance: float
    self_pair: tuple[str, str] | None
    obstacle_q: np.ndarray | None = None
    self_q: np.ndarray | None = None

    @property
    def min_distance(self) -> float:
        """The smaller of the two [m]."""
        return min(self.obstacle, self.self_distance)

    def describe(self) -> str:
        """``obstacle clearance 32.6 mm (jaw_fixed - obstacle), self clearance 6.3 mm (...)``."""
        def one(what, d, pair):
            if pair is None:
                return f"{what} clearance - (no {what} pairs)"
            return f"{what} clearance {d * 1000:.1f} mm ({pair[0]} - {pair[1]})"
        return one("obstacle", self.obstacle, self.obstacle_pair) + ", " + one("self", self.self_distance, self.self_pair)

    def to_json(self) -> dict:
        """JSON fields of a plan file: ``obstacle_clearance_m``, ``obstacle_clearance_pair``, ..."""
        fin = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {
            "obstacle_clearance_m": fin(self.obstacle),
            "obstacle_clearance_pair": list(self.obstacle_pair) if self.obstacle_pair else None,
            "self_clearance_m": fin(self.self_distance),
            "self_clearance_pair": list(self.self_pair) if self.self_pair else None,
        }


def path_clearance(robot: Robot, scene: Scene | None, path, resolution: float = 0.002) -> Clearance:
    """Obstacle and self clearance of the real arm along a piecewise-linear joint ``path``.

    The path is densified so that no arm point moves more than ``resolution`` [m] between samples
    (as :meth:`CollisionModel.check_path` does); each sample is measured on two models of the real
    arm, one with only the obstacle pairs and one with only the self pairs, and the smallest
    distance of each, with its pair, is kept. A single configuration is a path of one waypoint.
    """
    path = np.atleast_2d(np.asarray(path, dtype=float))
    if path.ndim != 2 or path.shape[1] != robot.model.nq or not np.all(np.isfinite(path)):
        from ..exceptions import ConfigurationError

        raise ConfigurationError(f"a path must be finite joint vectors of shape (N, {robot.model.nq}), got shape {path.shape}")
    if not (np.isfinite(resolution) and resolution > 0):
        from ..exceptions import ConfigurationError

        raise ConfigurationError(f"resolution must be a positive number of metres, got {resolution!r}")
    qs = densify(path, resolution)
    do, po, qo = obstacle_clearance(robot, scene, qs)
    ds, ps, qself = smallest_distance(CollisionModel(robot, Scene(), self_collision=True), qs)
    return Clearance(do, po, ds, ps, qo, qself)


def smallest_distance(cm: "CollisionModel", qs) -> tuple[float, tuple[str, str] | None, np.ndarray | None]:
    """The smallest distance of ``cm``'s pairs over the configurations ``qs`` [m], its pair's
    names and where it was found (inf, None, None without pairs)."""
    if not len(cm.pairs):
        return float("inf"), None, None
    cm.sync()
    qs = np.asarray(qs, dtype=float)
    # every sample's distances where they can be the minimum, coarse to fine (collision.dense)
    D, _ = dense.sweep_distances(cm.model, cm.data, cm.geom_model, cm.geom_data, np.atleast_2d(qs), -np.inf)
    i, k = divmod(int(np.argmin(D.T)), D.shape[0])  # the first sample with the minimum, as a loop in order finds it
    p = cm.pairs[k]
    return float(D[k, i]), (p.arm_name, p.other_name), qs[i].copy()


def obstacle_clearance(robot: Robot, scene: Scene | None, qs, reached: float | None = None) -> tuple[float, tuple[str, str] | None, np.ndarray | None]:
    """The real arm's smallest distance to the obstacles over the configurations ``qs`` [m], its
    pair and where, exactly, without computing the pairs that cannot matter: pairs culled at c
    are farther than c everywhere, so a minimum <= c over the kept pairs is the minimum; if it is
    above c, cull again at that minimum (then it is exact); if nothing is kept, widen c.
    ``reached``: a distance some obstacle pair is known to reach at one of ``qs`` (the minimum
    is at most that): one pass culled just above it. The culled models are built from only the
    obstacles that can be kept (:func:`_culled_model`: every obstacle's bound is computed once per
    scene version), so 10,000 far obstacles cost what the few near them cost; the models of the
    widening steps (0.05 m, 0.2 m, ...) are built once per scene version."""
    scene = scene if scene is not None else Scene()
    if not len(scene):
        return float("inf"), None, None
    if reached is not None and np.isfinite(reached) and reached >= 0.0:
        found = smallest_distance(_culled_model(robot, scene, reached * (1 + 1e-9) + 1e-12), qs)
        if found[0] <= reached * (1 + 1e-9) + 1e-12:
            return found
    c = 0.05
    while True:
        rung = dense.cached(robot, scene, ("obstacle clearance", c), lambda: _culled_model(robot, scene, c))
        found = smallest_distance(rung.fresh(), qs)
        if found[0] <= c:
            return found
        if np.isfinite(found[0]):
            return smallest_distance(_culled_model(robot, scene, found[0]), qs)
        if c > 100.0:  # pragma: no cover - obstacles farther than 100 m
            return smallest_distance(CollisionModel(robot, scene, self_collision=False), qs)
        c *= 4.0


def _culled_model(robot: Robot, scene: Scene, cull_beyond: float) -> CollisionModel:
    """``CollisionModel(robot, scene, self_collision=False, cull_beyond=cull_beyond)``, the same
    pairs in the same order, built on a scene of only the obstacles some arm shape's bound keeps
    (the bounds of every obstacle computed once per scene version, ``collision.dense.cached``)."""
    def bounds():
        cm = CollisionModel(robot, Scene(), self_collision=False, cull_beyond=0.0)
        cm.scene = scene  # read only: the bounds of the scene's obstacles from the arm's reach balls
        return scene.names, cm._obstacle_lower_bounds(scene.names).min(axis=1)

    names, lower = dense.cached(robot, scene, "obstacle lower bounds", bounds)
    near = np.flatnonzero(lower <= cull_beyond)
    if len(near) == len(names):
        return CollisionModel(robot, scene, self_collision=False, cull_beyond=cull_beyond)
    sub = Scene([scene.obstacle(names[k]) for k in near.tolist()], name=scene.name)
    sub.time = scene.time
    sub._poses = {names[k]: scene.pose(names[k]) for k in near.tolist()}  # where they are now
    return CollisionModel(robot, sub, self_collision=False, cull_beyond=cull_beyond)
    while True:
        culled = dense.cached(robot, scene, ("obstacle clearance", c),
                              lambda: CollisionModel(robot, scene, self_collision=False, cull_beyond=c))
        found = smallest_distance(culled.fresh(), qs)
        if found[0] <= c:
            return found
        if c > 100.0:  # pragma: no cover - obstacles farther than 100 m
            return smallest_distance(CollisionModel(robot, scene, self_collision=False), qs)
        c *= 4.0
