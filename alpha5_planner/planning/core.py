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
same sweep, :mod:`.check`); a caller that plans on another model (``plan(collision=...)``: the arm carrying a
payload) has the path checked on that model. A path that fails is never reported as a success
(status ``INVALID_PATH``).

**How a path is verified** is part of the planner contract, and typed: a planner's
:class:`PlanResult` carries a :class:`Verification`, by default :attr:`Verify.INDEPENDENT` (the
final check above, on fresh models of the real arm). A planner that plans on a world model of
its own (the thesis presets: segments between DH origins, point obstacles) declares it,
``Verification.own_model(model, margin, why)``: ``plan()`` then checks the path densely on that
declared model, with that margin, and still measures the clearance on the real arm's shapes
(``obstacle_clearance`` / ``self_clearance``; ``extras["real_arm_clear"]`` says whether the real
arm clears the path). Nothing else can replace the check: the old untyped
``extras["_checker"]`` / ``extras["_check_margin"]`` are refused with a :class:`PlanningError`, as
is a ``verification`` that is not a :class:`Verification`. Before a path moves the arm,
``execution.check_execution`` checks the exact setpoints on the real arm whatever planned them.
"""

from __future__ import annotations

import importlib
import time

import numpy as np

from ..collision import deadline as overall
from ..collision import dense
from ..collision.model import CollisionModel, path_clearance
from ..exceptions import PlanningError
from ..robot import Robot
from ..scene import Scene
from .check import _final_check
from .inputs import _check_resolution, _check_scene, _check_seed, check_q_hint
from .registry import get_planner
from .result import GOAL_TOLERANCE, PlanResult, Problem, Status, Verification, Verify

# the other names planning.core held before the room was split (``planning.core.X`` keeps working)
from .inputs import check_joint_path  # noqa: E402,F401
from .plan_file import check_plan_file  # noqa: E402,F401
from .registry import PLANNERS, available_methods, resolve_options  # noqa: E402,F401
from .timing import timed_trajectory  # noqa: E402,F401

#: Arm-obstacle pairs that provably stay farther apart than this over the whole joint range are
#: left out of the planners' collision model (exact culling, ``CollisionModel(cull_beyond=...)``) [m].
PLAN_CULL_BEYOND = 0.05

#: :func:`plan`'s overall time limit by default [s]: the whole call, whatever the planner's own budget.
DEFAULT_TIME_LIMIT = 30.0

#: What loads the planners' compiled kernels before :func:`plan` starts any clock, looked up by
#: name as :data:`PLANNERS` are (the warm-up plans a short query itself, through the planners: it
#: lives above them, in :mod:`alpha5_planner.warmup`). On an empty compile cache the first compile
#: took longer than ``auto``'s 10 s limit and failed the demo; 0 s once done in a process.
WARM_UP = "alpha5_planner.warmup:warm_up"


#: Whether the compiled kernels are loaded in this process: set by :func:`mark_kernels_loaded`
#: (:func:`alpha5_planner.warmup.warm_up` calls it at its end). Once set, :func:`plan` does not
#: call up to the warm-up at all (a command that warmed up first plans without that climb).
_kernels_loaded = False


def mark_kernels_loaded() -> None:
    """Record that every compiled kernel is loaded in this process (called by the warm-up)."""
    global _kernels_loaded
    _kernels_loaded = True


def warm_up_kernels() -> float:
    """Load the compiled kernels (:data:`WARM_UP`) and return the seconds it took: 0 without a
    call once :func:`mark_kernels_loaded` has been called in this process."""
    if _kernels_loaded:
        return 0.0
    module, func = WARM_UP.split(":")
    return float(getattr(importlib.import_module(module), func)())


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
            (:mod:`alpha5_planner.collision.deadline`). A planner's own budget (``auto``'s ``time_limit``
            of its escapes) is within it. Inside a caller's limit (a pick), the sooner one holds.
            Compiling the kernels on a fresh install is done before the clock starts.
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
    verification = _verification(result, method)
    if verification.kind is Verify.OWN_MODEL:
        checker, margin = verification.model, verification.margin
    else:
        checker, margin = given_collision, 0.0  # None: the check's own models of the real arm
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
        if verification.kind is Verify.OWN_MODEL:
            extras["real_arm_clear"] = bool(c.min_distance > 0)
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


def _verification(result: PlanResult, method: str) -> Verification:
    """The planner's declared :class:`Verification`; the old untyped extras that replaced the check are refused."""
    legacy = sorted(k for k in ("_checker", "_check_margin") if k in result.extras)
    if legacy:
        raise PlanningError(
            f"planner {method!r} put {', '.join(legacy)} in its extras to replace plan()'s check; a planner "
            "declares how its path is verified with PlanResult(verification=Verification.own_model(model, margin))"
        )
    v = result.verification
    if not isinstance(v, Verification):
        raise PlanningError(f"planner {method!r} returned verification={v!r}; it must be a planning.Verification")
    return v


__all__ = ["plan", "PlanResult", "Problem", "Status", "Verification", "Verify", "PLANNERS", "GOAL_TOLERANCE",
           "available_methods", "timed_trajectory", "check_joint_path", "check_plan_file", "check_q_hint", "invalid_result",
           "resolve_options", "PLAN_CULL_BEYOND", "DEFAULT_TIME_LIMIT", "warm_up_kernels", "mark_kernels_loaded"]
