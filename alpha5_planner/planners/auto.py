"""``auto``: the default planner. Potential-field descent first; a bridge when it is stuck; smoothing.

0. **Straight first**: if the straight segment start -> goal keeps the margin, it is the answer
   (it is what step 3 would return for it).
1. **Descend** with ``pf`` (joint-space attraction, repulsion on the real geometry, strong-Wolfe
   steps). In free space and around most obstacles this alone reaches the goal, on a short path
   that keeps its distance from obstacles.
2. **Escape** when the descent reports a local minimum: bridge the start to the goal with
   roboplan's C++ RRT-Connect on the project-equivalent model, its path accepted only once the
   project's own check certifies every edge (``margin - resolution / 2`` of clearance, 1 mm by
   default, what OMPL's bridge guarantees); if roboplan is missing, finds nothing or its path fails
   the check, with OMPL's RRT-Connect on this project's collision model (the escape respects
   obstacles, unlike the thesis's random walk). The bridge starts from the start, not from where
   the descent stuck (``escape_from="stuck"``: the thesis's idea, the stuck configuration first
   and the start if that fails): a stuck descent has usually gone round the wrong side of an
   obstacle, and a bridge from there keeps its detour, which smoothing cannot undo. Measured on
   the 210 benchmark queries (interleaved, CPU time of the planner): p95 62 against 77 ms, path
   length p50 2.77 against 2.81 rad, 8 rivals (step 4) instead of 18.
3. **Shorten and smooth** the whole path: greedy vertex reduction, one-joint (partial) shortcuts on
   a bridged path, corner rounding (random shortcuts if asked), every change certified against the
   collision model with a margin.
4. **No detours**: smoothing cannot change which way round an obstacle a path goes. A bridged path
   that ends more than twice the straight distance long gets a rival, bridged from the start again
   with other seeds and smoothed the same way, and the shorter is kept (the thesis's test 4.4
   could otherwise swing the base half a turn round its point obstacle).

Completeness: RRT-Connect is probabilistically complete, so on a feasible query ``auto`` finds a
path given time; a query it cannot solve within ``time_limit`` returns ``no path found`` (or
``time limit``) with a message, never a colliding path (``plan`` checks every path independently).
"""

from __future__ import annotations

import copy
import functools
import time
from dataclasses import dataclass, field

import numpy as np

from ..collision import deadline as overall
from ..exceptions import PlanningError
from ..planning.core import PlanResult, Problem, Status, resolve_options
from ..fields.potential import pf_field
from .pf import PFOptions, run_pf


@dataclass(frozen=True)
class AutoOptions:
    """Options of ``auto``.

    Attributes:
        pf: options of the descent (see :class:`~alpha5_planner.planners.pf.PFOptions`); ``auto``
            declares the descent stuck sooner than ``pf`` alone (8 iterations without progress, or
            15 that bring it no more than 0.03 rad nearer the goal), since it has an escape, steps
            up to 0.1 rad (``pf``: 0.05; smoothing straightens the path anyway), and every 10
            iterations checks whether the goal is in certified straight sight (then it steps onto
            it: what smoothing would make of the rest).
        time_limit: total budget of the escapes [s].
        margin: clearance every bridge and smoothing change keeps [m] (3 mm, as the OMPL peer).
        resolution: arm-point motion between collision checks of bridges and shortcuts [m].
        smooth: shorten and smooth the path.
        shortcut_iterations: random shortcut attempts (0: none; the vertex reduction and three
            rounds of corner rounding leave a path about 3 % longer than 30 random shortcuts do
            and as smooth, for a third of the smoothing time).
        partial_iterations: random one-joint shortcut attempts on a bridged path (see
            :func:`partial_shortcut`).
        corner_rounds: rounds of Chaikin corner rounding (0: none; two make smoother paths for less
            time than more random partial shortcuts).
        straight_first: with ``smooth``, first check the straight segment start -> goal with
            ``margin`` and return it if it is clear (what smoothing would return for it).
        escape: "roboplan" (C++ RRT-Connect, certified by the project's check, OMPL as the
            fallback) or "ompl" (OMPL's RRT-Connect on the project's collision model only).
        escape_from: where the escape's bridge starts: "start" (the query's start; the descent's
            path is dropped) or "stuck" (where the descent stuck, then the start if no bridge is
            found from there; the thesis's escape from the local minimum, which keeps the
            descent's detours: on the benchmark a slower tail and longer paths).
        escape_tries: roboplan runs per escape at most: a bridge that goes the long way round
            (longer than 1.3 times the straight distance + 0.2 rad) is planned again with another
            seed, and the shortest certified one is kept.
        escape_shortcut: run roboplan's own shortcutter on its bridge before the project's smoothing.
        detour_factor: a bridged path that smoothing leaves longer than ``detour_factor`` times the
            straight distance start -> goal (+ 0.5 rad) gets a rival bridged from the start and
            smoothed the same way, and the shorter of the two is kept (None: never).
        rival_tries: roboplan runs for that rival at most, the next only while its bridges go the
            long way round (one run: 13 % off the benchmark's p95 plan time, but test 4.4 then
            swings the base half a turn for seed 3).
    """

    pf: PFOptions = field(default_factory=lambda: PFOptions(progress_window=8, goal_check_every=10, alpha_max=0.1, alpha0=0.1,
                                                            approach_window=15))
    time_limit: float = 10.0
    margin: float = 0.003
    resolution: float = 0.004
    smooth: bool = True
    shortcut_iterations: int = 0
    corner_rounds: int = 3
    partial_iterations: int = 8
    escape: str = "roboplan"
    escape_from: str = "start"
    escape_tries: int = 1
    escape_shortcut: bool = True
    detour_factor: float | None = 2.0
    rival_tries: int = 2
    straight_first: bool = True

    def __post_init__(self):
        if isinstance(self.pf, dict):
            object.__setattr__(self, "pf", PFOptions(**self.pf))
        if not (self.time_limit > 0 and self.margin >= 0 and self.resolution > 0):
            raise ValueError("AutoOptions: time_limit and resolution must be > 0, margin >= 0")
        for name in ("escape_tries", "rival_tries"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"AutoOptions: {name} must be a whole number >= 1, got {v!r}")
        if self.escape not in ("roboplan", "ompl"):
            raise ValueError(f"AutoOptions: escape must be 'roboplan' or 'ompl', got {self.escape!r}")
        if self.escape_from not in ("start", "stuck"):
            raise ValueError(f"AutoOptions: escape_from must be 'start' or 'stuck', got {self.escape_from!r}")


def partial_shortcut(path: np.ndarray, collision, rng, *, iterations: int, margin: float) -> np.ndarray:
    """Straighten one joint at a time (Geraerts and Overmars' partial shortcuts).

    A sampling planner's path wanders in joints that need not move (the wrist, here): a whole-path
    shortcut cannot remove that where the other joints must still bend round an obstacle. Each try
    replaces one joint's values over a stretch of the path by a straight interpolation between the
    stretch's ends (the other joints unchanged) and keeps it if the new path is collision-free
    (``margin`` [m]) and shorter. First every joint over the whole path, then random stretches.
    """
    p = np.array(path, dtype=float)
    if len(p) < 3:
        return p

    def length(x):
        return float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum())

    def attempt(p, j, i1, i2):
        seg = np.linalg.norm(np.diff(p[i1 : i2 + 1], axis=0), axis=1)
        total = seg.sum()
        if total <= 0:
            return p
        s = np.r_[0.0, np.cumsum(seg)] / total
        cand = p.copy()
        cand[i1 : i2 + 1, j] = p[i1, j] + s * (p[i2, j] - p[i1, j])
        if length(cand) < length(p) - 1e-6 and collision.check_path(cand[max(i1 - 1, 0) : i2 + 2], margin=margin).ok:
            return cand
        return p

    for j in range(p.shape[1]):
        p = attempt(p, j, 0, len(p) - 1)
    for _ in range(iterations):
        i1, i2 = sorted(rng.choice(len(p), size=2, replace=False))
        if i2 - i1 >= 2:
            p = attempt(p, int(rng.integers(p.shape[1])), int(i1), int(i2))
    return p


def _roboplan_bridge(collision, q_from, q_goal, budget: float, rng, o: AutoOptions, tries: int):
    """roboplan's certified bridge ``q_from -> q_goal`` (:func:`.roboplan_rrt.bridge`) with ``auto``'s
    margins: planned with ``margin``, certified at ``margin - resolution / 2`` (what OMPL's bridge
    guarantees), at most half the budget and a second; a copy of the generator, so the caller's
    stream (OMPL's seed, smoothing) is the same whether or not roboplan runs. ``(path or None,
    message)``; raises :class:`PlanningError` for a scene roboplan cannot model."""
    from .roboplan_rrt import bridge as rp_bridge

    return rp_bridge(collision, q_from, q_goal, min(budget / 2, 1.0), copy.deepcopy(rng), margin=o.margin,
                     certify_margin=max(o.margin - o.resolution / 2, 0.0), tries=tries, shortcut=o.escape_shortcut)


def _rival_from_start(problem: Problem, o: AutoOptions, rng, collision, budget: float, to_beat: float):
    """A whole path start -> goal bridged by roboplan (``rival_tries`` runs at most, for one that does
    not go the long way round) and smoothed as ``auto`` smooths, or None; also None, unsmoothed, when the
    bridge is so long (over twice ``to_beat`` [rad]) that smoothing would not bring it under the
    path it is to beat (smoothing takes 20-40 % off a bridge, not half)."""
    from .smoothing import shortcut_vertices, smooth

    if budget <= 0:
        return None
    try:
        p, _ = _roboplan_bridge(collision, problem.q_start, problem.q_goal, budget, rng, o, o.rival_tries)
    except PlanningError:
        return None
    if p is None or float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) > 2.0 * to_beat:
        return None
    p = shortcut_vertices(p, collision, resolution=o.resolution, margin=o.margin)
    p = partial_shortcut(p, collision, rng, iterations=o.partial_iterations, margin=o.margin)
    return smooth(p, collision, rng, shortcut_iterations=o.shortcut_iterations, corner_rounds=o.corner_rounds,
                  resolution=o.resolution, margin=o.margin)


@functools.lru_cache(maxsize=1)
def _have_roboplan() -> bool:
    """Whether roboplan is importable (looked up once: a search of sys.path costs milliseconds)."""
    import importlib.util

    return importlib.util.find_spec("roboplan") is not None


_roboplan_imported = False


def import_roboplan() -> float:
    """Import roboplan (``auto``'s bridge), if installed, once per process; the seconds it took.

    Its first import (pinocchio.visualize, trimesh, networkx) took 4.5 s here, inside a plan's
    time limit: a 3 s plan among 300 spheres returned after 5.0 s (3.06 s once imported before).
    :func:`~alpha5_planner.planning.plan` (method ``auto``) and
    :func:`~alpha5_planner.task.pick.pick` call this before their clocks start."""
    global _roboplan_imported
    if _roboplan_imported:
        return 0.0
    t0 = time.perf_counter()
    if _have_roboplan():
        try:
            import roboplan.core  # noqa: F401
            import roboplan.rrt  # noqa: F401
        except ImportError:  # pragma: no cover - a broken install: auto says so when it bridges
            pass
    _roboplan_imported = True
    return time.perf_counter() - t0


def plan_auto(problem: Problem, options, rng) -> PlanResult:
    from .ompl_rrt import connect_result
    from .smoothing import shortcut_vertices, smooth

    o = resolve_options(AutoOptions, options)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    collision = problem.collision
    if o.smooth and o.straight_first:
        # the straight segment is what smoothing would return whenever it is clear (its vertex
        # reduction tries the goal first): check it before descending. A colliding line is usually
        # rejected by the check's coarse midpoint query, so this costs little when it fails.
        line = np.array([problem.q_start, problem.q_goal], dtype=float)
        if collision.check_path(line, margin=o.margin).ok:
            timings["straight"] = time.perf_counter() - t0
            return PlanResult(
                status=Status.SUCCESS,
                path=line,
                iterations=0,
                time_s=time.perf_counter() - t0,
                method="auto",
                potential=None,  # no field was built: the answer is the checked line
                message="the straight segment to the goal is clear (checked with the margin): no descent needed",
                timings=timings,
                extras={"escapes": [], "descent_status": "not run", "raw_length": float(np.linalg.norm(line[1] - line[0]))},
            )
    field_, out = run_pf(problem, o.pf, rng)
    timings["descent"] = time.perf_counter() - t0
    path = out.path
    escapes: list[dict] = []
    bridged_from = ""
    if out.status != "success":
        deadline = t0 + o.time_limit
        t1 = time.perf_counter()
        bridge = None
        origins = (("stuck", path[-1]),) if o.escape_from == "stuck" else ()
        for origin, q_from in origins + (("start", problem.q_start),):
            budget = min(deadline - time.perf_counter(), overall.remaining())  # and plan()'s one time limit
            if budget <= 0:
                break
            if o.escape == "roboplan" and _have_roboplan():
                try:
                    rp_path, rp_msg = _roboplan_bridge(collision, q_from, problem.q_goal, budget, rng, o, o.escape_tries)
                except PlanningError as e:  # a scene roboplan cannot model (e.g. a point cloud): OMPL below
                    rp_path, rp_msg = None, str(e)
                escapes.append({"from": origin, "status": "success" if rp_path is not None else "no path found",
                                "message": rp_msg, "planner": "roboplan"})
                if rp_path is not None:
                    bridge, bridged_from = rp_path, origin
                    path = np.vstack([path, bridge[1:]]) if origin == "stuck" else bridge
                    break
            res = connect_result(collision, q_from, problem.q_goal, budget if origin == "start" else budget / 2, rng,
                                 margin=o.margin, resolution=o.resolution)
            escapes.append({"from": origin, "status": str(res.status), "message": res.message})
            if res.path is not None:
                bridge, bridged_from = res.path, origin
                path = np.vstack([path, bridge[1:]]) if origin == "stuck" else bridge
                break
        timings["escape"] = time.perf_counter() - t1
        if bridge is None:
            status = Status.TIME_LIMIT if time.perf_counter() >= deadline or overall.expired() else Status.NO_PATH
            return PlanResult(
                status=status,
                path=out.path,
                iterations=out.iterations,
                time_s=time.perf_counter() - t0,
                method="auto",
                potential=out.potential,
                message=f"no path to the goal within {o.time_limit:.1f} s: the descent was stuck "
                f"{np.degrees(np.linalg.norm(out.path[-1] - problem.q_goal)):.1f} deg away and RRT-Connect found no bridge "
                "(the goal may be unreachable from the start)",
                timings=timings,
                extras={"escapes": escapes, "descent_status": out.status},
            )
    raw_length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    if o.smooth and len(path) > 2:
        t2 = time.perf_counter()
        if escapes:  # a bridged path: fewer vertices first, then take out the joints that wander
            path = shortcut_vertices(path, collision, resolution=o.resolution, margin=o.margin)
            path = partial_shortcut(path, collision, rng, iterations=o.partial_iterations, margin=o.margin)
        path = smooth(path, collision, rng, shortcut_iterations=o.shortcut_iterations, corner_rounds=o.corner_rounds,
                      resolution=o.resolution, margin=o.margin)
        timings["smoothing"] = time.perf_counter() - t2
        straight = float(np.linalg.norm(problem.q_goal - problem.q_start))
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        if (escapes and o.detour_factor is not None and length > o.detour_factor * straight + 0.5
                and o.escape == "roboplan" and _have_roboplan() and time.perf_counter() < t0 + o.time_limit):
            # smoothing cannot change which way round an obstacle a path goes: a bridged path that
            # ended far longer than the straight distance (the base swung round a point obstacle,
            # say) gets one rival, bridged from the start, smoothed the same way; the shorter is kept
            t3 = time.perf_counter()
            alt = _rival_from_start(problem, o, rng, collision, min(t0 + o.time_limit - t3, overall.remaining()), length)
            if alt is not None:
                alt_len = float(np.linalg.norm(np.diff(alt, axis=0), axis=1).sum())
                escapes.append({"from": "start", "status": "success", "planner": "roboplan", "rival": True,
                                "message": f"rival of a {length:.2f} rad path, certified bridge from the start, smoothed: {alt_len:.2f} rad"
                                + (", kept" if alt_len < length else ", not kept")})
                if alt_len < length:
                    path, bridged_from = alt, "start"
            timings["rival"] = time.perf_counter() - t3
    def potential():  # deferred: PlanResult evaluates it when it is first read
        return np.array([field_.value(q) for q in path])

    return PlanResult(
        status=Status.SUCCESS,
        path=path,
        iterations=out.iterations,
        time_s=time.perf_counter() - t0,
        method="auto",
        potential=potential,
        message=("reached the goal by descent" if not escapes else f"descent stuck after {out.iterations} steps; bridged from the {bridged_from} by RRT-Connect")
        + (f"; smoothed {raw_length:.2f} -> {float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()):.2f} rad" if o.smooth else ""),
        timings=timings,
        extras={"escapes": escapes, "descent_status": out.status, "raw_length": raw_length},
    )
