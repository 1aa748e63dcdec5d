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
collision check on the planner's collision model that is independent of the planner's own
bookkeeping. A path that fails is never reported as a success (status ``INVALID_PATH``).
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

from .collision import CollisionModel
from .exceptions import PlanningError
from .robot import Robot
from .scene import Scene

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
        potential: (N,) the potential U along the path, for field planners (else None).
        time_s: wall time of the planner [s] (without plan()'s own checks).
        method: the method name.
        message: a human-readable account of the outcome.
        min_clearance: smallest distance over the dense check of the path [m] (on the planner's
            collision model), or nan if not checked.
        timings: named durations [s] (e.g. "descent", "escape", "smoothing", "check").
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
    timings: dict = field(default_factory=dict)
    extras: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status is Status.SUCCESS

    @property
    def final_error(self) -> float:
        """|q_end - q_goal| [rad] (nan without a goal in extras)."""
        goal = self.extras.get("q_goal")
        return float(np.linalg.norm(self.path[-1] - goal)) if goal is not None and len(self.path) else float("nan")

    def path_length(self) -> float:
        """Length of the path in joint space [rad] (sum of segment norms)."""
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum()) if len(self.path) > 1 else 0.0

    def to_json(self) -> dict:
        """The plan file format of ``alpha5 plan --out``."""
        return {
            "status": self.status.value,
            "success": self.success,
            "method": self.method,
            "path": np.asarray(self.path, dtype=float).tolist(),
            "iterations": int(self.iterations),
            "time_s": float(self.time_s),
            "min_clearance_m": None if np.isnan(self.min_clearance) else float(self.min_clearance),
            "message": self.message,
        }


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
    "pf": "alpha5_planner.planners.pf:plan_pf",
    "auto": "alpha5_planner.planners.auto:plan_auto",
    "ompl-rrtconnect": "alpha5_planner.planners.ompl_rrt:plan_ompl_rrtconnect",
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


def get_planner(method: str) -> Callable:
    if method not in PLANNERS:
        raise PlanningError(f"unknown method {method!r}; methods are: {', '.join(PLANNERS)}")
    module, func = PLANNERS[method].split(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        hint = {"ompl": "pip install ompl", "pyroboplan": "pip install pyroboplan"}.get(e.name or "", "")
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


def _invalid(method: str, status: Status, q: np.ndarray, message: str, on_invalid: str) -> PlanResult:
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
    Raises:
        ConfigurationError: a joint vector of the wrong shape, non-finite or outside the limits.
        PlanningError: unknown method or option, start/goal in collision (``on_invalid="raise"``).
    """
    if on_invalid not in ("raise", "status"):
        raise PlanningError(f"on_invalid must be 'raise' or 'status', got {on_invalid!r}")
    planner = get_planner(method)
    scene = scene if scene is not None else Scene()
    from .goals import PositionGoal, plan_to_position

    if isinstance(q_goal, PositionGoal):
        return plan_to_position(robot, scene, q_start, q_goal, plan_fn=plan, method=method, options=options, seed=seed,
                                on_invalid=on_invalid, check_resolution=check_resolution, collision=collision)
    q_start = robot.check_q(q_start, name="q_start")
    q_goal = robot.check_q(q_goal, name="q_goal")
    given_collision = collision
    collision = collision if collision is not None else CollisionModel(robot, scene)
    for q, what, status in ((q_start, "start", Status.INVALID_START), (q_goal, "goal", Status.INVALID_GOAL)):
        D = collision.distances(q)
        if D.min_distance <= 0.0:
            p = D.closest()
            return _invalid(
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
    checker = extras_in.pop("_checker", None) or given_collision or CollisionModel(robot, scene)
    margin = float(extras_in.pop("_check_margin", 0.0))
    path = np.atleast_2d(np.asarray(result.path, dtype=float))
    status, message = result.status, result.message
    if path.shape[1:] != (4,) or len(path) == 0 or not np.allclose(path[0], q_start, atol=1e-9):
        status, message = Status.INVALID_PATH, "the planner's path does not start at q_start"
        check_ok, min_clear = False, float("nan")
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
    extras["path_check_ok"] = check_ok
    timings = dict(result.timings)
    timings["check"] = time.perf_counter() - t1
    return dataclasses.replace(
        result, status=status, message=message, path=path, time_s=elapsed, min_clearance=min_clear,
        timings=timings, extras=extras, method=method,
    )


__all__ = ["plan", "PlanResult", "Problem", "Status", "PLANNERS", "GOAL_TOLERANCE", "available_methods", "timed_trajectory"]


def timed_trajectory(robot: Robot, scene: Scene | None, path, *, rate_hz: float = 50.0, margin: float = 0.0,
                     resolution: float = 0.002):
    """A timed trajectory through ``path`` within the rated speeds, that is collision-free itself.

    toppra's spline passes through the waypoints but may cut corners between them. The sampled
    trajectory is checked densely (``resolution`` [m] of arm-point motion, ``margin`` [m]); if it
    touches anything, the path is first densified (0.05 rad between waypoints, so the spline hugs
    it) and parameterised again, and as a last resort the exact straight segments are timed with
    trapezoidal profiles (stopping at each waypoint). Returns ``(trajectory, method_used)``.
    """
    from .trajectory import time_parameterize

    collision = CollisionModel(robot, scene if scene is not None else Scene())
    path = np.atleast_2d(np.asarray(path, dtype=float))

    def densified(p, step=0.05):
        out = [p[:1]]
        for a, b in zip(p[:-1], p[1:]):
            n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
            out.append(a + np.linspace(0, 1, n + 1)[1:, None] * (b - a))
        return np.vstack(out)

    for label, pts, method in (("toppra", path, "toppra"), ("toppra-dense", densified(path), "toppra"), ("trapezoid", path, "trapezoid")):
        traj = time_parameterize(pts, robot.v_max, robot.a_max, method=method, rate_hz=rate_hz)
        if len(traj.t) < 2 or collision.check_path(traj.q, resolution=resolution, margin=margin).ok:
            return traj, label
    return traj, "trapezoid"
