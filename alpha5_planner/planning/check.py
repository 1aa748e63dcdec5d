"""``plan()``'s independent final check (:func:`_final_check`): the path densely sampled, models of
the real arm of the check's own at every sample (its self pairs; its pairs with the obstacles it
can reach, by a crude bound of the check's own, :func:`_near_pairs`), and the path's clearance
from the same sweep. Nothing of a planner's own bookkeeping is used (see :mod:`.core`).
"""

from __future__ import annotations

import numpy as np

import pinocchio as pin

from ..collision import deadline as overall
from ..collision import dense
from ..collision.model import Clearance, CollisionModel, PathCheck, densify, obstacle_clearance, outside_limits
from ..robot import Robot
from ..scene import Scene

#: The final check leaves out the obstacles no point of the arm can come within this of [m].
REACH_KEEP = 0.01


def _final_check(robot: Robot, scene: Scene, path: np.ndarray, resolution: float, margin: float) -> tuple[PathCheck, Clearance | None]:
    """``plan()``'s dense check of a planner's path, and the path's clearance, from one sweep.

    The path is sampled as ``check_path(distances=True)`` samples it (no arm point moves more
    than ``resolution`` [m] between samples); at each sample two models of the real arm, the
    check's own (built once per scene version, :func:`collision.dense.cached`), give their
    smallest distance: its self pairs (a :class:`CollisionModel` of the arm alone) and
    its pairs with the obstacles, built here with a deliberately crude bound of its own instead
    of the planners' culling (:func:`_near_pairs`: a pair is left out only if the arm shape's
    ball about the world origin stays farther than :data:`REACH_KEEP`, and the margin, from
    the obstacle). The path fails at the first sample where either is within ``margin``. The self
    minimum is the self clearance; the obstacle minimum is the obstacle clearance where nothing
    nearer was left out (it is no larger than the least ball distance of a left-out pair),
    otherwise it is measured again over every obstacle (exact culling, on the same samples).
    Outside the limits or in collision: the verdict and no clearance (``plan()`` then measures it
    over the whole path). The samples' distances are computed coarse to fine, only the (sample,
    pair) whose crude motion bound lets them decide the verdict or a minimum
    (:func:`collision.dense.sweep_minima`): the same answers as every pair at every sample."""
    keep = max(REACH_KEEP, margin + 1e-3)
    outside = outside_limits(robot, path)
    if outside is not None:
        return outside, None
    qs = densify(path, resolution)
    sweeps = [dense.cached(robot, None, "final check: self pairs", lambda: _self_sweep(robot))]
    obstacles, dropped_lb = _near_pairs(robot, scene, keep)
    sweeps.append(obstacles)
    # every sample's smallest distance of each sweep, as a loop over the samples would see it,
    # computed coarse to fine only where it can decide the verdict or the minimum (collision.dense)
    # (with Pinocchio data and Coal results of their own, so the answer does not depend on the checks before)
    overall.check()  # plan()'s one time limit (collision.dense checks it as it goes)
    fail, best = dense.sweep_minima([(m, m.createData(), gm, pin.GeometryData(gm)) for m, _, gm, _, _ in sweeps], qs, margin)
    if fail is not None:
        i, least = fail
        return PathCheck(False, least, qs[i].copy(), i + 1, "collision"), None

    def found(j):
        d, k, i = best[j]
        if not np.isfinite(d):
            return float("inf"), None, None
        return float(d), sweeps[j][4][k], qs[i].copy()

    (ds, ps, qself), (do, po, qo) = found(0), found(1)
    if len(scene) and not do <= dropped_lb:
        do, po, qo = obstacle_clearance(robot, scene, qs, reached=do)
    return PathCheck(True, min(ds, do), None, len(qs), ""), Clearance(do, po, ds, ps, qo, qself)


def _self_sweep(robot: Robot):
    """The final check's model of the arm's self pairs: a :class:`CollisionModel` of the arm alone."""
    arm = CollisionModel(robot, Scene())
    arm.sync()
    return (arm.model, arm.data, arm.geom_model, arm.geom_data, [(p.arm_name, p.other_name) for p in arm.pairs])


def _near_pairs(robot: Robot, scene: Scene, keep_within: float):
    """:func:`_build_near_pairs`, built once per scene version and margin (:func:`collision.dense.cached`)."""
    return dense.cached(robot, scene, ("final check: near pairs", float(keep_within)), lambda: _build_near_pairs(robot, scene, keep_within))


def _build_near_pairs(robot: Robot, scene: Scene, keep_within: float):
    """The final check's model of the real arm against the obstacles, built without the planners'
    culling: ``((model, data, geometry model, geometry data, [(arm shape, obstacle)] of each pair),
    the least ball distance of a left-out pair [m], inf if none)``. Each arm shape's points stay
    within ``sum |joint placement offsets| (its joint and those before) + its placement offset +
    the reach of its Coal bounding box`` of the world origin; a pair is kept if the obstacle comes
    within ``keep_within`` of that ball (:func:`_reach_split`'s ball of the whole arm first)."""
    import coal

    model = robot.model
    base = robot.collision_model
    gm = base.copy()
    names: list[tuple[str, str]] = []
    if not len(scene):
        return (model, model.createData(), gm, pin.GeometryData(gm), names), float("inf")
    kept, dropped_lb = _reach_split(robot, scene, keep_within)
    radii = []
    for g in base.geometryObjects:
        j, chain = int(g.parentJoint), 0.0
        while j > 0:
            chain += float(np.linalg.norm(model.jointPlacements[j].translation))
            j = int(model.parents[j])
        radii.append(chain + _shape_reach(g))
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    rows = []
    for o in kept:
        p, R = kept.pose(o.name)
        M = coal.Transform3s(R, p)  # Scene.pose: float copies
        near = []
        for i, r in enumerate(radii):
            res.clear()
            d = float(coal.distance(coal.Sphere(r), coal.Transform3s(), o.geometry, M, req, res))
            if d <= keep_within:
                near.append(i)
            else:
                dropped_lb = min(dropped_lb, d)
        if near:
            idx = gm.addGeometryObject(pin.GeometryObject(f"obstacle:{o.name}", 0, 0, pin.SE3(R, p), o.geometry))
            rows.append((o.name, idx, near))
    objs = gm.geometryObjects
    for i in range(base.ngeoms):  # arm shape first, then the obstacles, as CollisionModel orders its pairs
        for name, idx, near in rows:
            if i in near:
                gm.addCollisionPair(pin.CollisionPair(i, idx))
                names.append((objs[i].name, name))
    return (model, model.createData(), gm, pin.GeometryData(gm), names), dropped_lb


def _shape_reach(g: pin.GeometryObject) -> float:
    """How far from its joint's origin a point of the arm shape ``g`` can be [m]: its placement
    offset plus the reach of its Coal bounding box (the final check's crude bounds)."""
    g.geometry.computeLocalAABB()
    return float(np.linalg.norm(g.placement.translation) + np.linalg.norm(g.geometry.aabb_center) + g.geometry.aabb_radius)


def _reach_split(robot: Robot, scene: Scene, keep_within: float) -> tuple[Scene, float]:
    """``(the scene without the obstacles no point of the arm can come within keep_within [m] of,
    the least distance from the arm's reach ball to an obstacle it left out [m], inf if none)``,
    by a deliberately crude bound of its own (not the planners' culling): every arm point stays
    within ``sum |joint placement offsets| + max shape reach`` (:func:`_shape_reach`) of the world
    origin, so no point of the arm comes nearer than that least distance to a left-out obstacle."""
    import coal

    if not len(scene):
        return scene, float("inf")
    radius = float(sum(np.linalg.norm(robot.model.jointPlacements[i].translation) for i in range(1, robot.model.njoints)))
    reach = max((_shape_reach(g) for g in robot.collision_model.geometryObjects), default=0.0)
    ball = coal.Sphere(radius + reach)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    kept, dropped_lb = [], float("inf")
    for o in scene:
        p, R = scene.pose(o.name)
        res.clear()
        d = coal.distance(ball, coal.Transform3s(), o.geometry, coal.Transform3s(R, p), req, res)
        if d <= keep_within:
            kept.append(o)
        else:
            dropped_lb = min(dropped_lb, float(d))
    if len(kept) == len(scene):
        return scene, dropped_lb
    sub = Scene(kept, name=scene.name)
    sub.time = scene.time
    sub._poses = {o.name: scene.pose(o.name) for o in kept}  # where they are now
    return sub, dropped_lb
