"""``plan()``: one call for every planner, by method name.

::

    result = plan(robot, scene, q_start, q_goal, method="auto", options=None, seed=None)

Methods are looked up in :data:`PLANNERS` (name -> ``"module:function"``), imported on first use,
so adding a planner touches its own module and one line here. A planner function takes a
:class:`Problem`, its options and a ``numpy.random.Generator`` and returns a :class:`PlanResult`.

``plan`` checks the input before any planner runs (wrong shape, non-finite, outside the limits,
start or goal in collision: :class:`PlanningError` with the reason, or a result with status
``INVALID_START`` / ``INVALID_GOAL`` when ``on_invalid="status"``), and checks the planner's
output after: the path must start at the start, stay inside the limits, and pass a dense
collision check that is independent of the planner's own bookkeeping: every arm point moves at
most ``check_resolution`` between samples, and at each sample fresh models of the real arm (its
self pairs, and its pairs with the obstacles it can reach, by a crude bound of the check's own)
give their smallest distance (:func:`_final_check`, which measures the path's clearance in the
same sweep); a planner that plans on another model (the arm carrying a payload) is checked on
that model. A path that fails is never reported as a success (status ``INVALID_PATH``).
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Callable

import numpy as np

import pinocchio as pin

from ..collision import dense
from ..collision import deadline as overall
from ..collision.model import Clearance, CollisionModel, PathCheck, densify, obstacle_clearance, outside_limits, path_clearance
from ..exceptions import ConfigurationError, PlanningError, SceneError, TrajectoryError
from ..robot import Robot
from ..scene import Scene

#: Arm-obstacle pairs that provably stay farther apart than this over the whole joint range are
#: left out of the planners' collision model (exact culling, ``CollisionModel(cull_beyond=...)``) [m].
PLAN_CULL_BEYOND = 0.05

#: :func:`plan`'s overall time limit by default [s]: the whole call, whatever the planner's own budget.
DEFAULT_TIME_LIMIT = 30.0

#: Success threshold of the thesis: |q - q_goal| < 2 deg (norm of the whole joint vector).
GOAL_TOLERANCE = float(np.radians(2.0))  # [rad]


class Status(str, Enum):
    """Why a planner stopped."""

    SUCCESS = "success"
    LOCAL_MINIMUM = "local minimum"
    ITERATION_LIMIT = "iteration limit"
    TIME_LIMIT = "time limit"
    NO_PATH = "no path found"
    INVALID_START = "invalid start"
    INVALID_GOAL = "invalid goal"
    INVALID_PATH = "invalid path"  # the planner returned a path that failed the independent check

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class PlanResult:
    """The outcome of :func:`plan`.

    Attributes:
        status: why the planner stopped (:class:`Status`).
        path: (N, 4) joint path [rad], from the start; on failure, as far as the planner got.
        iterations: planner iterations (descent steps, tree extensions, ...).
        potential: (N,) the potential U along the path, for field planners (else None; ``auto``: None
            when it answers with the straight segment, which it checks without building a field).
            A planner may give a function instead, evaluated on first access (``auto`` does: one
            field evaluation per point of the smoothed path, 1-2 ms a plan, paid only by a caller
            who reads it).
        time_s: wall time of the planner [s] (without plan()'s own checks).
        method: the method name.
        message: a human-readable account of the outcome.
        min_clearance: the smaller of ``obstacle_clearance`` and ``self_clearance`` [m] (nan if
            not checked). Kept for old readers; prefer the two below, which say what was close.
        obstacle_clearance: smallest arm-obstacle distance along the densified path [m], on the
            real arm's shapes whatever the planner's own model (inf without obstacles).
        obstacle_pair: (arm shape, obstacle name) of ``obstacle_clearance``, or None.
        self_clearance: smallest distance between two links of the real arm along the path [m]
            (e.g. the mounting tube and the upper arm when folded; not an obstacle).
        self_pair: (arm shape, arm shape) of ``self_clearance``, or None.
        timings: named durations [s] (e.g. "descent", "escape", "smoothing", "check").
        wait_s: wall time a caller of :func:`plan` waits [s]: input checks, collision models,
            the planner and the independent final check (nan outside :func:`plan`).
        extras: planner-specific details (step sizes, escapes, ...).
    """

    status: Status
    path: np.ndarray
    iterations: int
    time_s: float
    method: str
    potential: np.ndarray | None = None
    message: str = ""
    min_clearance: float = float("nan")
    obstacle_clearance: float = float("nan")
    obstacle_pair: tuple | None = None
    self_clearance: float = float("nan")
    self_pair: tuple | None = None
    timings: dict = field(default_factory=dict)
    extras: dict = field(default_factory=dict)
    wait_s: float = float("nan")

    @property
    def success(self) -> bool:
        return self.status is Status.SUCCESS

    @property
    def final_error(self) -> float:
        """|q_end - q_goal| [rad] (nan without a goal in extras)."""
        goal = self.extras.get("q_goal")
        return float(np.linalg.norm(self.path[-1] - goal)) if goal is not None and len(self.path) else float("nan")

    def replace(self, **changes) -> "PlanResult":
        """A copy with ``changes`` (``dataclasses.replace``), a deferred potential left deferred."""
        changes.setdefault("potential", self.__dict__.get("_potential"))
        return dataclasses.replace(self, **changes)

    def path_length(self) -> float:
        """Length of the path in joint space [rad] (sum of segment norms)."""
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum()) if len(self.path) > 1 else 0.0

    def clearance_text(self) -> str:
        """``obstacle clearance 32.6 mm (jaw_moving - obstacle), self clearance 6.3 mm (mount_tube - upper_arm_long)``."""
        if np.isnan(self.obstacle_clearance) and np.isnan(self.self_clearance):
            return "clearance not checked"
        return self._clearance().describe()

    def _clearance(self):
        from ..collision.model import Clearance

        return Clearance(self.obstacle_clearance, self.obstacle_pair, self.self_clearance, self.self_pair)

    def to_json(self) -> dict:
        """The plan file format of ``alpha5 plan --out``.

        ``min_clearance_m`` (the smaller of the two) is kept for old readers;
        ``obstacle_clearance_m`` / ``self_clearance_m`` [m] and their ``*_pair`` name what was close.
        """
        clear = self._clearance().to_json() if not np.isnan(self.obstacle_clearance) else {
            "obstacle_clearance_m": None, "obstacle_clearance_pair": None, "self_clearance_m": None, "self_clearance_pair": None}
        return {
            "status": self.status.value,
            "success": self.success,
            "method": self.method,
            "path": np.asarray(self.path, dtype=float).tolist(),
            "iterations": int(self.iterations),
            "time_s": float(self.time_s),
            "min_clearance_m": None if not np.isfinite(self.min_clearance) else float(self.min_clearance),
            **clear,
            "message": self.message,
            # the obstacles it was planned among (Scene.obstacles_sha256): alpha5 replay --scene
            # compares them with the scene file it is given; alpha5 plan --out adds the file's own hash
            **({"scene": {"obstacles_sha256": self.extras["scene_obstacles_sha256"]}}
               if "scene_obstacles_sha256" in self.extras else {}),
        }


def _potential_get(self: PlanResult):
    v = self.__dict__.get("_potential")
    if callable(v):  # a planner's deferred trace (see the docstring): evaluated once, kept
        v = np.asarray(v(), dtype=float)
        self.__dict__["_potential"] = v
    return v


def _potential_set(self: PlanResult, value) -> None:
    self.__dict__["_potential"] = value


PlanResult.potential = property(_potential_get, _potential_set, doc="(N,) the potential U along the path, or None (see the class).")


@dataclass(frozen=True)
class Problem:
    """A validated query, with the collision model the planner must respect.

    Attributes:
        robot, scene: the arm and its obstacles.
        q_start, q_goal: (4,) [rad], inside the limits.
        collision: collision model of the real arm against ``scene`` (self pairs included).
        seed: the query's seed (for planners that spawn their own generators).
    """

    robot: Robot
    scene: Scene
    q_start: np.ndarray
    q_goal: np.ndarray
    collision: CollisionModel
    seed: int | None = None


#: method name -> "module:function". Planner modules are imported on first use.
PLANNERS: dict[str, str] = {
    "thesis": "alpha5_planner.planners.thesis:plan_thesis",
    "thesis-walk": "alpha5_planner.planners.thesis:plan_thesis_walk",
    "thesis-wolfe": "alpha5_planner.planners.thesis:plan_thesis_wolfe",
    "thesis-wolfe-as-published": "alpha5_planner.planners.thesis:plan_thesis_wolfe_as_published",
    "pf": "alpha5_planner.planners.pf:plan_pf",
    "auto": "alpha5_planner.planners.auto:plan_auto",
    "ompl-rrtconnect": "alpha5_planner.planners.ompl_rrt:plan_ompl_rrtconnect",
    "roboplan": "alpha5_planner.planners.roboplan_rrt:plan_roboplan",
    "roboplan-as-is": "alpha5_planner.planners.roboplan_rrt:plan_roboplan_as_is",
    "mplib": "alpha5_planner.benchmark.mplib_peer:plan_mplib",  # a worker in mplib's own venv (alpha5 bench --setup-mplib)
    "mplib-as-is": "alpha5_planner.benchmark.mplib_peer:plan_mplib_as_is",
}
# pyroboplan's RRT-Connect is not a peer here: pyroboplan 1.3.1 pins pin==4.0.0, matplotlib==3.10.9
# and toppra==0.6.3 (it would downgrade this project's Pinocchio) and pulls in drake and Mosek.


def available_methods() -> list[str]:
    out = []
    for name, target in PLANNERS.items():
        module = target.split(":")[0]
        if importlib.util.find_spec(module) is not None:
            out.append(name)
    return out


#: What loads the planners' compiled kernels before :func:`plan` starts any clock, looked up by
#: name as :data:`PLANNERS` are (the warm-up plans a short query itself, through the planners: it
#: lives above them, in :mod:`alpha5_planner.warmup`). On an empty compile cache the first compile
#: took longer than ``auto``'s 10 s limit and failed the demo; 0 s once done in a process.
WARM_UP = "alpha5_planner.warmup:warm_up"


def warm_up_kernels() -> float:
    """Load the compiled kernels (:data:`WARM_UP`) and return the seconds it took (0 once loaded)."""
    module, func = WARM_UP.split(":")
    return float(getattr(importlib.import_module(module), func)())


def get_planner(method: str) -> Callable:
    if method not in PLANNERS:
        raise PlanningError(f"unknown method {method!r}; methods are: {', '.join(PLANNERS)}")
    module, func = PLANNERS[method].split(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        hint = {"ompl": "pip install ompl", "pyroboplan": "pip install pyroboplan", "roboplan": "pip install roboplan"}.get(e.name or "", "")
        raise PlanningError(f"method {method!r} is not available here: {e}" + (f" ({hint})" if hint else "")) from e
    return getattr(mod, func)


def resolve_options(options_type: type, options: Any):
    """``options`` as an instance of the planner's frozen options dataclass.

    Accepts None (defaults), an instance, or a dict of field overrides; an unknown field raises
    :class:`PlanningError` naming the fields there are.
    """
    if options is None:
        return options_type()
    if isinstance(options, options_type):
        return options
    if isinstance(options, dict):
        names = {f.name for f in dataclasses.fields(options_type)}
        unknown = sorted(set(options) - names)
        if unknown:
            raise PlanningError(
                f"unknown option {unknown[0]!r} for {options_type.__name__}; options are: {', '.join(sorted(names))}"
            )
        return options_type(**options)
    if dataclasses.is_dataclass(options):
        return dataclasses.replace(options_type(), **{f.name: getattr(options, f.name) for f in dataclasses.fields(options) if hasattr(options_type(), f.name)})
    raise PlanningError(f"options must be None, a dict or a {options_type.__name__}, got {type(options).__name__}")


def invalid_result(method: str, status: Status, q: np.ndarray, message: str, on_invalid: str) -> PlanResult:
    if on_invalid == "raise":
        err = PlanningError(message)
        err.status = status
        raise err
    return PlanResult(status=status, path=q[None, :].copy(), iterations=0, time_s=0.0, method=method, message=message)


def plan(
    robot: Robot,
    scene: Scene | None,
    q_start,
    q_goal,
    method: str = "auto",
    options=None,
    seed: int | None = None,
    *,
    on_invalid: str = "raise",
    check_resolution: float = 0.002,  # [m] no arm point moves more than this between checks
    collision: CollisionModel | None = None,
    time_limit: float = DEFAULT_TIME_LIMIT,  # [s] the whole call, the final check included
) -> PlanResult:
    """Plan a path from ``q_start`` to ``q_goal`` [rad] around ``scene``.

    Args:
        method: a name in :data:`PLANNERS`.
        options: None, a dict of overrides, or the planner's options dataclass.
        seed: seeds the planner's ``numpy.random.Generator`` (same seed, same path).
        on_invalid: "raise" (default) raises :class:`PlanningError` for a start or goal in
            collision; "status" returns a result with ``INVALID_START`` / ``INVALID_GOAL``.
        q_goal: a joint vector, or a :class:`~alpha5_planner.goals.PositionGoal` (a point of the
            arm at a world position): resolved into joint goals (IK branches, wrist), each checked
            for limits and collision, and planned to the best valid one; an unreachable goal gives
            ``INVALID_GOAL`` with the reason (``extras["goal_status"]``).
        collision: plan and check against this collision model instead of the arm against
            ``scene`` (e.g. the arm carrying a payload, :mod:`alpha5_planner.payload`).
        time_limit: one overall limit for the call [s] (default :data:`DEFAULT_TIME_LIMIT`), in
            (0, 3600]: every loop of the planners, the smoothing and the final check stops once it
            has passed, and the result has the status ``TIME_LIMIT`` and no path beyond the start
            (:mod:`alpha5_planner.deadline`). A planner's own budget (``auto``'s ``time_limit``
            of its escapes) is within it. Inside a caller's limit (a pick), the sooner one holds.
    Raises:
        ConfigurationError: a joint vector of the wrong shape, non-finite or outside the limits.
        PlanningError: unknown method or option, start/goal in collision (``on_invalid="raise"``).
    """
    # the compiled kernels loaded (compiled on an empty cache) before any clock starts: no time
    # limit, time_s or wait_s counts compiling (0 s once done in this process)
    warm_s = warm_up_kernels()
    if method == "auto":  # roboplan's first import (4.5 s) before the clock too
        warm_s += importlib.import_module("alpha5_planner.planners.auto").import_roboplan()
    t_call = time.perf_counter()
    if on_invalid not in ("raise", "status"):
        raise PlanningError(f"on_invalid must be 'raise' or 'status', got {on_invalid!r}")
    time_limit = overall.check_time_limit(time_limit, "time_limit")
    try:
        with overall.limit(time_limit):
            return _plan(robot, scene, q_start, q_goal, method, options, seed, on_invalid, check_resolution, collision,
                         time_limit, t_call, warm_s)
    except overall.TimeUp:
        q0 = np.asarray(q_start, dtype=float) if not hasattr(q_start, "position") else np.zeros(4)
        return PlanResult(
            status=Status.TIME_LIMIT, path=np.atleast_2d(q0), iterations=0, potential=None,
            time_s=time.perf_counter() - t_call, method=method,
            message=f"stopped at the time limit of {time_limit:g} s (plan(time_limit=...)); no path is returned",
            wait_s=time.perf_counter() - t_call,
        )


def _plan(robot, scene, q_start, q_goal, method, options, seed, on_invalid, check_resolution, collision, time_limit,
          t_call, warm_s) -> PlanResult:
    planner = get_planner(method)
    scene = _check_scene(scene)
    _check_seed(seed)
    _check_resolution(check_resolution, "check_resolution")
    plan_with = getattr(q_goal, "plan_with", None)  # a workspace goal (task.goals.PositionGoal) plans itself
    if callable(plan_with):
        return plan_with(robot, scene, q_start, plan_fn=plan, method=method, options=options, seed=seed,
                         on_invalid=on_invalid, check_resolution=check_resolution, collision=collision,
                         time_limit=time_limit)
    q_start = check_q_hint(robot, q_start, "q_start")
    q_goal = check_q_hint(robot, q_goal, "q_goal")
    given_collision = collision
    collision = collision if collision is not None else _plan_model(robot, scene)
    for q, what, status in ((q_start, "start", Status.INVALID_START), (q_goal, "goal", Status.INVALID_GOAL)):
        D = collision.distances(q)
        if D.min_distance <= 0.0:
            p = D.closest()
            return invalid_result(
                method, status, q,
                f"the {what} configuration is in collision: {p.arm_name} touches {p.other_name} "
                f"({D.min_distance * 1000:.1f} mm)",
                on_invalid,
            )
    problem = Problem(robot, scene, q_start, q_goal, collision, seed)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    result: PlanResult = planner(problem, options, rng)
    elapsed = time.perf_counter() - t0
    # -- the independent check ----------------------------------------------------------------
    t1 = time.perf_counter()
    extras_in = dict(result.extras)
    checker = extras_in.pop("_checker", None) or given_collision  # None: the check's own models
    margin = float(extras_in.pop("_check_margin", 0.0))
    path = np.atleast_2d(np.asarray(result.path, dtype=float))
    status, message = result.status, result.message
    clearance = None
    if path.shape[1:] != (4,) or len(path) == 0 or not np.allclose(path[0], q_start, atol=1e-9):
        status, message = Status.INVALID_PATH, "the planner's path does not start at q_start"
        check_ok, min_clear = False, float("nan")
    else:
        if checker is None:
            pc, clearance = _final_check(robot, scene, path, check_resolution, margin)
        else:
            pc = checker.check_path(path, resolution=check_resolution, margin=margin, distances=True)
        check_ok, min_clear = pc.ok, pc.min_distance
        if not pc.ok and status is Status.SUCCESS:
            status = Status.INVALID_PATH
            message = f"the planner's path failed the dense check ({pc.reason} at q = {np.round(pc.first_invalid, 4).tolist()})"
    if status is Status.SUCCESS and np.linalg.norm(path[-1] - q_goal) >= GOAL_TOLERANCE + 1e-12:
        status = Status.INVALID_PATH
        message = f"the planner reported success but ends {np.degrees(np.linalg.norm(path[-1] - q_goal)):.2f} deg from the goal"
    extras = extras_in
    extras.setdefault("q_goal", q_goal)
    extras["scene_obstacles_sha256"] = scene.obstacles_sha256()  # to_json records it: replay compares
    extras["path_check_ok"] = check_ok
    if warm_s > 0:
        extras["warm_up_s"] = warm_s  # this call loaded the kernels first, before its clocks started
    clear_fields = {}
    if path.shape[1:] == (4,) and len(path) and np.all(np.isfinite(path)):
        # on the real arm, obstacles and self apart, whatever model the planner checked on
        c = clearance if clearance is not None else path_clearance(robot, scene, path, check_resolution)
        min_clear = c.min_distance
        clear_fields = dict(obstacle_clearance=c.obstacle, obstacle_pair=c.obstacle_pair,
                            self_clearance=c.self_distance, self_pair=c.self_pair)
    timings = dict(result.timings)
    timings["check"] = time.perf_counter() - t1
    return result.replace(
        status=status, message=message, path=path, time_s=elapsed, min_clearance=min_clear,
        timings=timings, extras=extras, method=method, wait_s=time.perf_counter() - t_call, **clear_fields,
    )


def _plan_model(robot: Robot, scene: Scene) -> CollisionModel:
    """The planners' model of ``robot`` against ``scene`` (culled at :data:`PLAN_CULL_BEYOND`), built
    once per scene version (:func:`collision.dense.cached`) and handed out fresh
    (:meth:`CollisionModel.fresh`: answers as a new one, so a plan does not depend on the plans before)."""
    built = dense.cached(robot, scene, "plan model", lambda: CollisionModel(robot, scene, cull_beyond=PLAN_CULL_BEYOND))
    return built.fresh()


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
    overall.check()  # plan()'s one time limit (collision.dense checks it as it goes)
    # every sample's smallest distance of each sweep, as a loop over the samples would see it,
    # computed coarse to fine only where it can decide the verdict or the minimum (collision.dense)
    # (with Pinocchio data and Coal results of their own, so the answer does not depend on the checks before)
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


# -- input checks shared by plan() and timed_trajectory() --------------------------------------
def _check_scene(scene) -> Scene:
    if scene is None:
        return Scene()
    if not isinstance(scene, Scene):
        raise SceneError(f"scene must be an alpha5_planner.Scene or None, got {type(scene).__name__}")
    return scene


def _check_seed(seed) -> None:
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PlanningError(f"seed must be None or an integer >= 0, got {seed!r}")


def _check_resolution(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v > 0):
        raise PlanningError(f"{name} must be a positive number of metres (e.g. 0.002), got {value!r}")
    return v


def _degrees_hint(values) -> str:
    try:
        big = np.nanmax(np.abs(np.asarray(values, dtype=float))) > 2 * np.pi
    except (TypeError, ValueError):
        return ""
    return " (values above 2 pi look like degrees: joint values are radians, use numpy.radians(...))" if big else ""


def check_q_hint(robot: Robot, q, name: str = "q") -> np.ndarray:
    """``robot.check_q(q)``, whose error suggests radians when the values look like degrees."""
    try:
        return robot.check_q(q, name=name)
    except ConfigurationError as e:
        hint = _degrees_hint(q) if "limits" in str(e) else ""
        if not hint:
            raise
        raise ConfigurationError(f"{e}{hint}") from None


def check_joint_path(robot: Robot, path, name: str = "path") -> np.ndarray:
    """``path`` as an (N, 4) float array of finite joint vectors inside the limits [rad].

    Raises :class:`ConfigurationError` saying what is wrong (a path in degrees is told to use
    radians).
    """
    try:
        arr = np.asarray(path, dtype=float)
    except (TypeError, ValueError) as e:
        raise ConfigurationError(f"{name} must be a list of joint vectors of 4 numbers (base, shoulder, elbow, wrist) in radians") from e
    if arr.ndim != 2 or arr.shape[1] != 4 or len(arr) == 0:
        raise ConfigurationError(f"{name} must have shape (N, 4) with N >= 1 (base, shoulder, elbow, wrist) in radians, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name} has non-finite values (NaN or inf) at waypoint {int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])}")
    for i, q in enumerate(arr):
        if not robot.within_limits(q):
            try:
                check_q_hint(robot, q, name=f"{name}[{i}]")
            except ConfigurationError as e:
                raise ConfigurationError(f"{e}{_degrees_hint(arr) if 'look like degrees' not in str(e) else ''}") from None
    return arr


def check_plan_file(path, *, require_success: bool = True) -> dict:
    """Read and check a plan file (``alpha5 plan --out``, :meth:`PlanResult.to_json`).

    Returns the document, with ``path`` as a list. Raises :class:`TrajectoryError` for a file that
    is missing, not UTF-8, not JSON, without a (N, 4) finite ``path``, or (``require_success``)
    whose ``success`` is anything but ``true``: a plan that did not succeed, or that does not say
    so, is never replayed.
    """
    import json
    from pathlib import Path

    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except IsADirectoryError:
        raise TrajectoryError(f"{path} is a folder, not a plan file") from None
    except OSError as e:
        raise TrajectoryError(f"cannot read plan file {path}: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise TrajectoryError(f"plan file {path} is not UTF-8 text (byte {e.start}); a plan file is JSON") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise TrajectoryError(f"plan file {path} is not valid JSON: {e}") from None
    if not isinstance(doc, dict) or "path" not in doc:
        raise TrajectoryError(f"plan file {path}: a plan JSON has a 'path' list of [base, shoulder, elbow, wrist] joint vectors")
    raw = doc["path"]
    if not isinstance(raw, list) or not all(isinstance(w, list) for w in raw):
        raise TrajectoryError(f"plan file {path}: 'path' must be a list of waypoints, each a list of 4 numbers (radians)")
    for i, w in enumerate(raw):  # JSON numbers only: "1.5" and true are not joint values
        for j, v in enumerate(w):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TrajectoryError(
                    f"plan file {path}: 'path' waypoint {i} value {j} is {json.dumps(v)}; joint values are JSON numbers (radians)"
                )
    try:
        q = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f"plan file {path}: 'path' must be a list of 4 numbers per waypoint (radians)") from None
    if q.ndim != 2 or q.shape[1] != 4 or len(q) == 0 or not np.all(np.isfinite(q)):
        raise TrajectoryError(f"plan file {path}: 'path' must be N >= 1 finite waypoints of 4 values (radians), got shape {q.shape}")
    if require_success and doc.get("success") is False:
        raise TrajectoryError(f"plan file {path}: the plan did not succeed (status {doc.get('status')!r}); refusing to replay it")
    if require_success and doc.get("success") is not True:
        got = "missing" if "success" not in doc else repr(doc["success"])
        raise TrajectoryError(
            f"plan file {path}: 'success' is {got} (status {doc.get('status')!r}); only a plan with \"success\": true is replayed"
        )
    failed = {st.value for st in Status if st is not Status.SUCCESS}  # a planner's own word for failing
    if require_success and "status" in doc and (not isinstance(doc["status"], str) or doc["status"] in failed):
        raise TrajectoryError(
            f"plan file {path}: 'status' is {json.dumps(doc['status'])} but 'success' is true; a plan that succeeded has "
            f"\"status\": \"{Status.SUCCESS.value}\" (or none), never one of {', '.join(sorted(failed))}: "
            "refusing a file that contradicts itself"
        )
    return doc


__all__ = ["plan", "PlanResult", "Problem", "Status", "PLANNERS", "GOAL_TOLERANCE", "available_methods", "timed_trajectory",
           "check_joint_path", "check_plan_file", "check_q_hint"]


def timed_trajectory(robot: Robot, scene: Scene | None, path, *, rate_hz: float = 50.0, margin: float = 0.0,
                     resolution: float = 0.002):
    """A timed trajectory through ``path`` within the rated speeds, that is collision-free itself.

    ``path`` (N x 4 [rad]) is checked first, like :func:`plan`'s input: shape, finite, inside the
    limits (a path in degrees is refused, with a hint), and collision-free itself as straight
    joint segments (certified, with ``margin`` [m]); a path that is not raises, naming the pair
    that touches and where, so a colliding trajectory is never returned.

    toppra's spline passes through the waypoints but may cut corners between them. The sampled
    trajectory is checked densely (``resolution`` [m] of arm-point motion, ``margin`` [m]); if it
    touches anything, the path is first densified (0.05 rad between waypoints, so the spline hugs
    it) and parameterised again, and as a last resort the exact straight segments are timed with
    trapezoidal profiles (stopping at each waypoint). Returns ``(trajectory, method_used)``.

    Raises:
        ConfigurationError: a malformed path, non-finite, or outside the joint limits.
        PlanningError: a bad ``resolution`` or ``margin``.
        TrajectoryError: the path is not collision-free, or no timing of it is (never silently).
    """
    from ..trajectory import time_parameterize

    path = check_joint_path(robot, path, "path")
    scene = _check_scene(scene)
    resolution = _check_resolution(resolution, "resolution")
    try:
        margin = float(margin)
    except (TypeError, ValueError):
        margin = float("nan")
    if not (np.isfinite(margin) and margin >= 0):
        raise PlanningError(f"margin must be a number of metres >= 0, got {margin!r}")
    collision = CollisionModel(robot, scene)
    pc = collision.check_path(path, resolution=resolution, margin=margin)
    if not pc.ok:
        raise TrajectoryError("the path is not collision-free, refusing to time it: " + _contact(collision, pc.first_invalid, margin)
                              + "; plan it with plan() first")

    def densified(p, step=0.05):
        out = [p[:1]]
        for a, b in zip(p[:-1], p[1:]):
            n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
            out.append(a + np.linspace(0, 1, n + 1)[1:, None] * (b - a))
        return np.vstack(out)

    for label, pts, method in (("toppra", path, "toppra"), ("toppra-dense", densified(path), "toppra"), ("trapezoid", path, "trapezoid")):
        traj = time_parameterize(pts, robot.v_max, robot.a_max, method=method, rate_hz=rate_hz)
        check = collision.check_path(traj.q, resolution=resolution, margin=margin)
        if len(traj.t) < 2 or check.ok:
            return traj, label
    raise TrajectoryError("no timing of the path stays collision-free (toppra, densified toppra and trapezoid all touch): "
                          + _contact(collision, check.first_invalid, margin))


def _contact(collision: CollisionModel, q, margin: float) -> str:
    if q is None:
        return "collision"
    if not collision.robot.within_limits(q):
        return f"outside the joint limits at q = {np.round(q, 4).tolist()} rad"
    D = collision.distances(q)
    p = D.closest()
    what = "touches" if D.min_distance <= 0 else f"comes within {margin * 1000:.1f} mm of"
    return f"{p.arm_name} {what} {p.other_name} ({p.kind}, {D.min_distance * 1000:.1f} mm) at q = {np.round(q, 4).tolist()} rad"
