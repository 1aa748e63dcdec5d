"""``sphere-rrt``: the whole plan in compiled code, on balls that contain the arm.

- **The arm** is the sphere sets of :mod:`alpha5_planner.collision.spheres` (every shape contained
  by construction), carried by closed-form forward kinematics of the 4 joints (each turns about its
  own z after the fixed placement of the Pinocchio model built from the DH table).
- **The obstacles** the method supports (points, spheres, boxes, cylinders, capsules, half-spaces)
  become arrays; a ball's distance to one is the exact distance of its centre to the solid minus its
  radius, a lower bound of the shape's distance. A scene with any other kind (mesh, point cloud), or
  a collision model other than the arm's own (a payload), is **declined**: the result says so
  (``NO_PATH``, ``extras["declined"]``) or, with ``fallback``, that planner answers; never a guess.
- **Broad phase**, once per scene version: a (ball, obstacle) pair is kept only if the obstacle
  comes within :data:`CULL` of the ball's reach (its distance from the first joint's origin over the
  whole range plus its radius), so far clutter costs nothing per query.
- **Self pairs** are the robot's (:meth:`Robot.self_collision_pairs`, the never-checked pairs left
  out the same way), between elements: a capsule exactly (segment-segment distance minus the
  radii), a box as its balls.
- **Edges are proven clear**, not sampled: per-pair conservative advancement with lever bounds (a
  point moves at most ``sum_j r_j |dq_j|``, ``r_j`` a bound of its distance from joint ``j``'s axis:
  the smaller of a bound over the whole range (the chain of joint offsets) and its distance at the
  edge's start plus what the later joints can add along the edge; a self pair only through the
  joints between its two shapes); a pair evaluated with slack ``d`` at ``s`` is proven clear up
  to ``s + d / rate`` and not evaluated before that
  (:func:`~alpha5_planner.collision.sphere_kernels.edge_clear`; the midpoint and quarters first).
- **Margins**: ``margin`` between balls / elements; where the start or goal is nearer than that
  on the balls (which reach up to ``max_excess`` beyond the shapes), the query's margin is cut to
  half of their least slack, and a start or goal whose balls touch is declined.
- **The planner**: the straight segment if certified, else RRT-Connect (seeded, deterministic),
  greedy vertex reduction, one-joint shortcuts, random shortcuts, corner rounding: all compiled
  (:func:`~alpha5_planner.collision.sphere_kernels.plan_kernel`), one call from Python.

``plan()`` checks the result independently with Coal on the real shapes, as for every method.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import coal
import numpy as np

from ..collision import dense
from ..collision import sphere_kernels as K
from ..collision.spheres import arm_spheres
from ..planning.registry import get_planner, resolve_options
from ..planning.result import PlanResult, Problem, Status

#: The broad phase keeps a (ball, obstacle) pair that can come within this [m]; a margin above it is refused.
CULL = 0.01


@dataclass(frozen=True)
class SphereRRTOptions:
    """Options of ``sphere-rrt``.

    Attributes:
        margin: clearance every edge keeps, between the balls and the obstacles / each other [m]
            (the balls reach up to ``max_excess`` beyond the shapes, so the real clearance is more).
        max_excess: how far a ball set may reach beyond its shape [m] (smaller: more balls); the
            self pairs take the capsules exactly and the boxes as their balls.
        step: RRT-Connect's extension [rad] (Euclidean in joint space).
        max_nodes: nodes per tree at most; max_iterations: RRT-Connect iterations at most.
        shortcut_iterations: random shortcuts after the vertex reduction.
        corner_rounds: rounds of corner cutting (5: on the benchmark as smooth as ``auto`` at the median; 3: less).
        detour_factor, rival_tries: a smoothed path longer than ``detour_factor`` times the straight
            distance (+ 0.5 rad) gets up to ``rival_tries`` rivals planned with the next seeds; the
            shortest is kept (as ``auto``'s rivals).
        fallback: a method that answers when this one declines the scene or finds nothing (None:
            the result says so).
    """

    margin: float = 0.003
    max_excess: float = 0.005
    step: float = 0.3
    max_nodes: int = 20000
    max_iterations: int = 20000
    shortcut_iterations: int = 40
    corner_rounds: int = 5
    detour_factor: float = 2.0
    rival_tries: int = 2
    fallback: str | None = None

    def __post_init__(self):
        if not (0 <= self.margin <= CULL and self.max_excess > 0 and self.step > 0):
            raise ValueError(f"SphereRRTOptions: need 0 <= margin <= {CULL} m, max_excess > 0, step > 0")
        for name in ("max_nodes", "max_iterations", "shortcut_iterations", "corner_rounds", "rival_tries"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ValueError(f"SphereRRTOptions: {name} must be a whole number >= 0, got {v!r}")


@dataclass(frozen=True)
class ArmBalls:
    """The arm's compiled model: joint placements, balls (for the obstacles), elements (for the
    self pairs: each capsule exactly, each box as its balls), lever bounds, self element pairs."""

    M: np.ndarray  # (4, 4, 4)
    bj: np.ndarray  # (B,) int64
    bc: np.ndarray  # (B, 3)
    br: np.ndarray  # (B,)
    brate: np.ndarray  # (B, 4)
    reach: np.ndarray  # (B,) distance of the centre from the first joint's origin, at most [m]
    ej: np.ndarray  # (E,) int64
    e0: np.ndarray  # (E, 3)
    e1: np.ndarray  # (E, 3)
    er: np.ndarray  # (E,)
    erate: np.ndarray  # (E, 4) lever bounds of the elements' points
    sa: np.ndarray
    sb: np.ndarray
    srate: np.ndarray  # (S, 4)

    def geometry(self, obstacles) -> tuple:
        """The kernels' geometry arguments with a scene's :func:`compiled_scene`."""
        return (self.M, self.bj, self.bc, self.br, self.brate, *obstacles, self.ej, self.e0, self.e1, self.er, self.erate,
                self.sa, self.sb, self.srate)


def _levers(t: np.ndarray, J: int, ends: np.ndarray) -> np.ndarray:
    """(4,) bounds of the distance of any point of the segment ``ends`` (in joint J's frame) from
    joint j's axis, j = 1..4: from its own axis the ends' (a distance from a line is convex along a
    segment), from an earlier one at most the distance from that joint's origin, at most the chain
    of placements after it plus the farther end's distance from joint J's origin."""
    r = np.zeros(4)
    local = float(np.linalg.norm(ends, axis=1).max())
    for j in range(1, J + 1):
        r[j - 1] = float(t[j:J].sum()) + local if j < J else float(np.hypot(ends[:, 0], ends[:, 1]).max())
    return r


def arm_balls(robot, max_excess: float) -> ArmBalls:
    """:class:`ArmBalls` of ``robot`` (its collision model's sphere sets and capsules)."""
    model = robot.model
    if model.nq != 4 or any(model.joints[j].shortname() != "JointModelRZ" for j in range(1, 5)):
        raise ValueError("sphere-rrt needs 4 revolute joints about their own z")
    M = np.array([model.jointPlacements[j].homogeneous for j in range(1, 5)])
    t = np.linalg.norm(M[:, :3, 3], axis=1)  # |t_k| of joints 1..4
    sets = arm_spheres(robot.collision_model, max_excess)
    bj, bc, br = [], [], []
    ej, e0, e1, er, eshape = [], [], [], [], []
    for k, (s, g) in enumerate(zip(sets, robot.collision_model.geometryObjects)):
        bj += [s.joint] * len(s.radii)
        bc.append(s.centres)
        br.append(s.radii)
        if isinstance(g.geometry, coal.Capsule):
            h = float(g.geometry.halfLength)
            P = g.placement
            ends = [np.asarray(P.act(np.array([0.0, 0.0, z]))) for z in (-h, h)]
            ej.append(s.joint), e0.append(ends[0]), e1.append(ends[1]), er.append(float(g.geometry.radius)), eshape.append(k)
        else:  # its balls, as zero-length elements
            for c, r in zip(s.centres, s.radii):
                ej.append(s.joint), e0.append(c), e1.append(c), er.append(float(r)), eshape.append(k)
    bj = np.array(bj, dtype=np.int64)
    bc = np.vstack(bc)
    br = np.concatenate(br)
    brate = np.array([_levers(t, int(bj[b]), bc[b][None, :]) for b in range(len(bj))])
    reach = np.array([float(t[1:J].sum()) + float(np.linalg.norm(c)) if J >= 1 else 0.0 for J, c in zip(bj.tolist(), bc)])
    ej = np.array(ej, dtype=np.int64)
    e0, e1, er, eshape = np.array(e0), np.array(e1), np.array(er), np.array(eshape)
    erate = np.array([_levers(t, int(ej[e]), np.array([e0[e], e1[e]])) for e in range(len(ej))])
    sa, sb, srate = [], [], []
    for i, j in robot.self_collision_pairs():
        for a in np.flatnonzero(eshape == i):
            for b in np.flatnonzero(eshape == j):
                lo, hi = (a, b) if ej[a] <= ej[b] else (b, a)
                r = np.zeros(4)
                r[ej[lo]: ej[hi]] = erate[hi, ej[lo]: ej[hi]]  # only the joints between them move one against the other
                sa.append(lo)
                sb.append(hi)
                srate.append(r)
    return ArmBalls(M, bj, bc, br, brate, reach, ej, e0, e1, er, erate, np.array(sa, dtype=np.int64), np.array(sb, dtype=np.int64),
                    np.array(srate).reshape(-1, 4))


class Declined(Exception):
    """The scene or model has something the method cannot represent."""


def scene_arrays(scene, collision=None):
    """``(kind, R, p, a, names)`` of the scene's obstacles; raises :class:`Declined` for an
    obstacle kind without a representation."""
    n = len(scene)
    ok = np.zeros(n, dtype=np.int64)
    oR = np.tile(np.eye(3), (n, 1, 1))
    op = np.zeros((n, 3))
    oa = np.zeros((n, 3))
    names = scene.names
    for k, name in enumerate(names):
        g = scene.obstacle(name).geometry
        p, R = scene.pose(name)
        op[k], oR[k] = p, R
        if isinstance(g, coal.Sphere):
            ok[k], oa[k, 0] = K.KIND_SPHERE, float(g.radius)
        elif isinstance(g, coal.Box):
            ok[k], oa[k] = K.KIND_BOX, np.asarray(g.halfSide, dtype=float)
        elif isinstance(g, coal.Cylinder):
            ok[k], oa[k, :2] = K.KIND_CYLINDER, (float(g.radius), float(g.halfLength))
        elif isinstance(g, coal.Capsule):
            ok[k], oa[k, :2] = K.KIND_CAPSULE, (float(g.radius), float(g.halfLength))
        elif isinstance(g, coal.Halfspace):
            nl = np.asarray(g.n, dtype=float)
            norm = float(np.linalg.norm(nl))
            nw = np.asarray(R) @ (nl / norm)
            ok[k], oa[k] = K.KIND_HALFSPACE, nw
            op[k] = (float(g.d) / norm + float(nw @ np.asarray(p)), 0.0, 0.0)
        else:
            raise Declined(f"obstacle {name!r} is a {scene.obstacle(name).kind} ({type(g).__name__}): sphere-rrt has no bound for it")
    return ok, oR, op, oa, names


def compiled_scene(robot, scene, arm: ArmBalls):
    """The broad phase, once per scene version: ``(ok, oR, op, oa, pb, po, pd, pstart, bref)``:
    the obstacles' arrays, the pairs kept (ball ``pb``, obstacle ``po``, sorted by ball and then by
    ``pd``, the obstacle's distance from the ball's reference point ``bref``: the first joint's
    origin, or its own centre for a ball on the base), each ball's range of pairs ``pstart``."""
    ok, oR, op, oa, _ = scene_arrays(scene)
    origin = arm.M[0, :3, 3]
    bref = np.where((arm.bj >= 1)[:, None], origin[None, :], arm.bc)  # the base's frame is the world's
    B = len(arm.bj)
    if not len(ok):
        e = np.zeros(0, dtype=np.int64)
        return ok, oR, op, oa, e, e.copy(), np.zeros(0), np.zeros(B + 1, dtype=np.int64), bref
    pts, inv = np.unique(bref, axis=0, return_inverse=True)
    d = K.points_distances(pts, ok, oR, op, oa)[np.asarray(inv).reshape(-1)]  # (B, O)
    lb = d - arm.reach[:, None] - arm.br[:, None]
    pb, po = np.nonzero(lb <= CULL)
    pd = d[pb, po]
    order = np.lexsort((pd, pb))
    pb, po, pd = pb[order].astype(np.int64), po[order].astype(np.int64), pd[order].astype(float)
    pstart = np.searchsorted(pb, np.arange(B + 1)).astype(np.int64)
    return ok, oR, op, oa, pb, po, pd, pstart, bref


def _decline_reason(problem: Problem) -> str | None:
    c = problem.collision
    if getattr(c, "geom_model_arm", None) is not problem.robot.collision_model or not getattr(c, "self_collision", False):
        return "the collision model is not the arm's own (a payload or custom geometry): sphere-rrt has no balls for it"
    if getattr(c, "payload", None) is not None or getattr(c, "n_arm", None) != problem.robot.collision_model.ngeoms:
        return "the collision model carries a payload: sphere-rrt has no balls for it"
    if getattr(c, "self_margin_cap", None) is not None:
        return "a self-margin cap: sphere-rrt keeps one margin for every pair"
    if c.scene is not problem.scene:
        return "the collision model's scene is not the problem's"
    return None


def plan_sphere_rrt(problem: Problem, options, rng) -> PlanResult:
    o = resolve_options(SphereRRTOptions, options)
    t0 = time.perf_counter()
    robot, scene = problem.robot, problem.scene
    reason = _decline_reason(problem)
    arrays = None
    if reason is None:
        arm = dense.cached(robot, None, ("sphere-rrt arm", o.max_excess), lambda: arm_balls(robot, o.max_excess))
        try:
            arrays = dense.cached(robot, scene, ("sphere-rrt scene", o.max_excess), lambda: compiled_scene(robot, scene, arm))
        except Declined as e:
            reason = str(e)
    timings = {"compile_scene": time.perf_counter() - t0}
    if reason is not None:
        return _fallback(problem, options, rng, o, t0, reason, timings)
    pb = arrays[4]
    geo = arm.geometry(arrays)
    qs, qg = problem.q_start.astype(float), problem.q_goal.astype(float)
    # the balls reach beyond the shapes: where the start or the goal is nearer than the margin on
    # them, the margin is cut to half their least slack (every edge is still proven clear of the
    # balls); where they touch, the method declines
    c, w = np.empty((len(arm.bj), 3)), np.empty((len(arm.ej), 3))
    least = min(K._slack_step(q, np.zeros(4), 0.0, *geo, c, w, w.copy())[0] for q in (qs, qg))
    margin = min(o.margin, 0.5 * least)
    if margin <= 2 * K.MIN_SLACK:
        return _fallback(problem, options, rng, o, t0, f"the start or the goal touches an obstacle or the arm on the balls "
                         f"(which reach up to {o.max_excess * 1000:.0f} mm beyond the shapes)", timings)
    seed = int(rng.integers(0, 2**31 - 1))
    t1 = time.perf_counter()
    path, iters, raw_len = K.plan_kernel(qs, qg, robot.q_min.astype(float), robot.q_max.astype(float), o.step, o.max_nodes,
                                         o.max_iterations, seed, margin, o.shortcut_iterations, o.corner_rounds,
                                         float(o.detour_factor), o.rival_tries, *geo)
    timings["compiled"] = time.perf_counter() - t1
    if len(path) == 0:
        return _fallback(problem, options, rng, o, t0, f"RRT-Connect found no path in {iters} iterations", timings, declined=False)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return PlanResult(
        status=Status.SUCCESS, path=path, iterations=int(iters), time_s=time.perf_counter() - t0, method="sphere-rrt",
        message=("the straight segment is certified clear" if iters == 0 else
                 f"RRT-Connect in {iters} iterations, every edge certified on the balls; smoothed {raw_len:.2f} -> {length:.2f} rad"),
        timings=timings,
        extras={"raw_length": float(raw_len), "obstacle_pairs": int(len(pb)), "self_pairs": int(len(arm.sa)), "balls": int(len(arm.bj)), "margin": margin},
    )


def _fallback(problem, options, rng, o, t0, reason, timings, declined=True):
    if o.fallback is not None:
        res = get_planner(o.fallback)(problem, None, rng)
        return res.replace(extras={**res.extras, "sphere_rrt": ("declined: " if declined else "") + reason},
                           timings={**timings, **res.timings})
    return PlanResult(status=Status.NO_PATH, path=problem.q_start[None, :].copy(), iterations=0, time_s=time.perf_counter() - t0,
                      method="sphere-rrt", message=("declined: " if declined else "") + reason, timings=timings,
                      extras={"declined": reason} if declined else {})
