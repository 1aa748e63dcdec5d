"""OMPL's RRT-Connect on this project's own collision model.

Two entry points:

- :func:`plan_ompl_rrtconnect`, registered as method ``"ompl-rrtconnect"`` of
  :func:`alpha5_planner.planning.plan` (the sampling-planner peer of the benchmark);
- :func:`connect`, a reusable bridge ``q_a -> q_b`` for other planners (the ``auto`` planner calls
  it to cross a stretch where potential-field descent is stuck).

The state space is ``RealVectorStateSpace(4)`` with the joint limits as bounds; a state is valid
when every active pair of :class:`~alpha5_planner.collision.CollisionModel` is farther apart than
``margin`` (``CollisionModel.in_collision(q, margin)``, a boolean Coal query).

**Motion-check resolution.** OMPL checks a motion at states spaced ``f * E`` apart in the
Euclidean joint norm, where ``E`` is the space's maximum extent (the diagonal of the joint box,
9.74 rad here) and ``f`` is ``setStateValidityCheckingResolution``. A joint step ``dq`` moves no
point of the arm more than ``REACH_BOUND * |dq|_1 <= REACH_BOUND * 2 * |dq|_2``
(``REACH_BOUND = 0.46 m``, Cauchy-Schwarz over 4 joints), so

    f = resolution / (2 * REACH_BOUND * E)

guarantees that no arm point moves more than ``resolution`` [m] between two checked states. The
default ``resolution = 4 mm`` gives ``f = 4.5e-4`` (OMPL's default of 1 % would let the arm move up
to 90 mm between checks, more than four link radii). Because a distance changes no faster than
the points move, checked states with clearance above ``margin`` certify a clearance of at least
``margin - resolution / 2`` everywhere along the motion: with the defaults (3 mm, 4 mm) at least
1 mm, so the returned path also passes :func:`plan`'s independent 2 mm dense check.

If the start or goal is closer than ``margin`` to an obstacle (but free), the margin is lowered
to half that clearance and the resolution to 1.8 times the lowered margin (never below 1 mm), so
the endpoints stay valid and the certificate still holds; ``extras`` record what was used.

**Simplification** (``simplify=True``): OMPL's ``PathSimplifier.simplifyMax`` on the same
``SpaceInformation`` (so with the same validity checker and resolution): vertex reduction,
partial shortcuts, close-vertex collapse, repeated until no improvement, then a B-spline smoothing
pass whose every change is re-checked. It runs to convergence rather than to a time budget, so it
is deterministic; the result is not longer than the raw RRT-Connect path.

**Determinism.** OMPL draws the seed of every random generator it creates from one process-wide
seed generator. ``ompl.util.RNG.setSeed`` resets that generator; OMPL 2.0.1 complains ("Random
number generation already started ...") when it is called a second time in a process, but does
reset it (checked: calling it again before building a fresh planner gives the same sequence, in
the same process and across processes). Every call here seeds it from the caller's ``rng`` and
then builds a fresh space, planner and simplifier, so the same seed gives the same path as long
as the planner succeeds before its time limit (a time-limited failure depends on the machine's
speed). The complaint is silenced by lowering OMPL's log level for the call. The seed generator
is global, so two threads planning with OMPL at once in one process are not deterministic; use
processes (as :mod:`alpha5_planner.batch` does).
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ..collision import deadline as overall
from ..collision.model import REACH_BOUND, CollisionModel
from ..exceptions import PlanningError
from ..planning.core import PlanResult, Problem, Status, resolve_options

#: Smallest arm-point motion between motion checks we accept when the margin must be lowered [m].
MIN_RESOLUTION = 0.001


def _ompl():
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise PlanningError(
            "OMPL is not installed; install it with `pip install ompl` (or `pip install 'alpha5_planner[ompl]'`)"
        ) from e
    return ob, og, ou


@dataclass(frozen=True)
class OmplOptions:
    """Options of the ``ompl-rrtconnect`` planner.

    Attributes:
        time_limit: RRT-Connect's planning budget [s] (simplification not included).
        simplify: run OMPL's ``PathSimplifier.simplifyMax`` on the solution.
        margin: a state is valid when every pair is farther apart than this [m].
        range: RRT-Connect's maximum extension step [rad, Euclidean in joint space]; 0 lets OMPL
            choose (20 % of the space's extent).
        resolution: largest motion of any arm point between two checked states of a motion [m];
            must be finer than the link radius (20 mm).
    """

    time_limit: float = 5.0  # [s]
    simplify: bool = True
    margin: float = 0.003  # [m]
    range: float = 0.0  # [rad]
    resolution: float = 0.004  # [m]

    def __post_init__(self):
        if not (math.isfinite(self.time_limit) and self.time_limit > 0):
            raise PlanningError(f"time_limit must be a positive number of seconds, got {self.time_limit!r}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise PlanningError(f"margin must be >= 0 m, got {self.margin!r}")
        if not (math.isfinite(self.range) and self.range >= 0):
            raise PlanningError(f"range must be >= 0 rad (0: OMPL's default), got {self.range!r}")
        if not (math.isfinite(self.resolution) and 0 < self.resolution < 0.02):
            raise PlanningError(
                f"resolution must be in (0, 0.02) m (finer than the 20 mm link radius), got {self.resolution!r}"
            )


@dataclass(frozen=True)
class ConnectResult:
    """What one RRT-Connect query found.

    Attributes:
        path: (N, 4) joint path [rad] from q_a to q_b, or None.
        status: SUCCESS, TIME_LIMIT or NO_PATH.
        message: why.
        raw_length: length of the unsimplified RRT-Connect path [rad] (nan without one).
        margin: the margin actually used [m]; resolution: the motion resolution used [m].
        checks: validity-checker calls; plan_s, simplify_s: wall times [s]; seed: OMPL's seed.
    """

    path: np.ndarray | None
    status: Status
    message: str
    raw_length: float
    margin: float
    resolution: float
    checks: int
    plan_s: float
    simplify_s: float
    seed: int


def validity_fraction(resolution: float, extent: float) -> float:
    """OMPL's ``setStateValidityCheckingResolution`` for an arm-point motion of ``resolution`` [m]."""
    return resolution / (2.0 * REACH_BOUND * extent)


@contextmanager
def _quiet(ou, level):
    old = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(old)


def _solve(
    collision: CollisionModel,
    q_a: np.ndarray,
    q_b: np.ndarray,
    rng: np.random.Generator,
    *,
    time_limit: float,
    margin: float,
    resolution: float,
    range_: float = 0.0,
    simplify: bool = True,
) -> ConnectResult:
    ob, og, ou = _ompl()
    robot = collision.robot
    q_a = np.asarray(q_a, dtype=float)
    q_b = np.asarray(q_b, dtype=float)
    seed = int(rng.integers(1, 2**31 - 1))  # OMPL rejects seed 0
    # endpoints closer than the margin: lower margin and resolution together (module docstring)
    end_clear = min(collision.min_distance(q_a), collision.min_distance(q_b))
    if end_clear <= 0.0:
        which = "q_a" if collision.min_distance(q_a) <= 0 else "q_b"
        return ConnectResult(None, Status.NO_PATH, f"{which} is in collision", math.nan, margin, resolution, 2, 0.0, 0.0, seed)
    if end_clear <= margin:
        margin = 0.5 * end_clear
        resolution = max(MIN_RESOLUTION, min(resolution, 1.8 * margin))
    with _quiet(ou, ou.LOG_WARN):
        with _quiet(ou, ou.LOG_NONE):
            ou.RNG.setSeed(seed)
        space = ob.RealVectorStateSpace(4)
        bounds = ob.RealVectorBounds(4)
        for i in range(4):
            bounds.setLow(i, float(robot.q_min[i]))
            bounds.setHigh(i, float(robot.q_max[i]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        calls = [0]
        errors: list[BaseException] = []
        q = np.empty(4)
        in_collision = collision.in_collision  # boolean Coal query with security margin

        def is_valid(state) -> bool:
            calls[0] += 1
            try:
                q[0], q[1], q[2], q[3] = state[0], state[1], state[2], state[3]
                return not in_collision(q, margin)
            except BaseException as e:  # an exception must not cross into C++
                errors.append(e)
                return False

        si.setStateValidityChecker(is_valid)
        si.setStateValidityCheckingResolution(validity_fraction(resolution, space.getMaximumExtent()))
        si.setup()
        start, goal = si.allocState(), si.allocState()
        for i in range(4):
            start[i], goal[i] = float(q_a[i]), float(q_b[i])
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(start, goal)
        planner = og.RRTConnect(si)
        if range_ > 0:
            planner.setRange(float(range_))
        planner.setProblemDefinition(pdef)
        planner.setup()
        t0 = time.perf_counter()
        time_limit = min(float(time_limit), max(overall.remaining(), 1e-3))  # within plan()'s one time limit
        status = planner.solve(float(time_limit))
        plan_s = time.perf_counter() - t0
        if errors:
            raise PlanningError(f"the validity checker failed inside OMPL: {errors[0]!r}") from errors[0]
        kind = status.getStatus() if hasattr(status, "getStatus") else status
        if kind != ob.PlannerStatus.EXACT_SOLUTION:
            text = status.asString() if hasattr(status, "asString") else str(status)
            st = Status.TIME_LIMIT if kind == ob.PlannerStatus.TIMEOUT else Status.NO_PATH
            msg = (
                f"RRT-Connect found no path within {time_limit:g} s ({calls[0]} validity checks, margin {margin * 1000:.1f} mm)"
                if st is Status.TIME_LIMIT
                else f"RRT-Connect: {text}"
            )
            return ConnectResult(None, st, msg, math.nan, margin, resolution, calls[0], plan_s, 0.0, seed)
        path = pdef.getSolutionPath()
        raw_length = float(path.length())
        t1 = time.perf_counter()
        if simplify:
            left = overall.remaining()  # simplifyMax is simplify(path, never terminate): the same until the limit
            og.PathSimplifier(si).simplifyMax(path) if math.isinf(left) else og.PathSimplifier(si).simplify(path, max(left, 0.0), False)
        simplify_s = time.perf_counter() - t1
        out = np.array([[path.getState(k)[i] for i in range(4)] for k in range(path.getStateCount())], dtype=float)
    out[0], out[-1] = q_a, q_b  # OMPL copies them exactly; make it explicit
    return ConnectResult(
        out, Status.SUCCESS,
        f"RRT-Connect: {len(out)} states, {calls[0]} validity checks" + (", simplified" if simplify else ""),
        raw_length, margin, resolution, calls[0], plan_s, simplify_s, seed,
    )


def connect(
    collision_model: CollisionModel,
    q_a,
    q_b,
    time_limit: float,
    rng: np.random.Generator,
    *,
    margin: float = 0.003,  # [m]
    resolution: float = 0.004,  # [m] arm-point motion between motion checks
    range: float = 0.0,  # [rad] 0: OMPL's default
    simplify: bool = True,
    verify: bool = True,
    verify_resolution: float = 0.002,  # [m]
) -> np.ndarray | None:
    """A collision-free joint path from ``q_a`` to ``q_b`` [rad], or None if none was found.

    RRT-Connect on ``collision_model`` within ``time_limit`` [s], seeded from ``rng``. With
    ``verify`` the path is also checked densely (``CollisionModel.check_path`` at
    ``verify_resolution``) before it is returned, and None is returned if it fails. For the
    reason of a failure use :func:`connect_result`.
    """
    res = connect_result(
        collision_model, q_a, q_b, time_limit, rng, margin=margin, resolution=resolution, range=range,
        simplify=simplify, verify=verify, verify_resolution=verify_resolution,
    )
    return res.path


def connect_result(
    collision_model: CollisionModel,
    q_a,
    q_b,
    time_limit: float,
    rng: np.random.Generator,
    *,
    margin: float = 0.003,
    resolution: float = 0.004,
    range: float = 0.0,
    simplify: bool = True,
    verify: bool = True,
    verify_resolution: float = 0.002,
) -> ConnectResult:
    """:func:`connect` with the whole :class:`ConnectResult` (status, message, counts)."""
    import dataclasses

    opts = OmplOptions(time_limit=time_limit, simplify=simplify, margin=margin, range=range, resolution=resolution)
    robot = collision_model.robot
    q_a = robot.check_q(q_a, name="q_a")
    q_b = robot.check_q(q_b, name="q_b")
    res = _solve(
        collision_model, q_a, q_b, rng, time_limit=opts.time_limit, margin=opts.margin,
        resolution=opts.resolution, range_=opts.range, simplify=opts.simplify,
    )
    if verify and res.path is not None:
        pc = collision_model.check_path(res.path, resolution=verify_resolution)
        if not pc.ok:  # pragma: no cover - the certificate in the module docstring rules it out
            return dataclasses.replace(
                res, path=None, status=Status.NO_PATH,
                message=f"RRT-Connect's path failed the dense check ({pc.reason})",
            )
    return res


def plan_ompl_rrtconnect(problem: Problem, options, rng: np.random.Generator) -> PlanResult:
    """Method ``"ompl-rrtconnect"``: :class:`OmplOptions` (dict overrides accepted)."""
    opts = resolve_options(OmplOptions, options)
    res = _solve(
        problem.collision, problem.q_start, problem.q_goal, rng, time_limit=opts.time_limit,
        margin=opts.margin, resolution=opts.resolution, range_=opts.range, simplify=opts.simplify,
    )
    extras = {
        "raw_length": res.raw_length, "margin": res.margin, "resolution": res.resolution,
        "ompl_seed": res.seed, "validity_checks": res.checks,
    }
    timings = {"rrtconnect": res.plan_s, "simplify": res.simplify_s}
    path = res.path if res.path is not None else problem.q_start[None, :].copy()
    return PlanResult(
        status=res.status, path=path, iterations=res.checks, time_s=res.plan_s + res.simplify_s,
        method="ompl-rrtconnect", message=res.message, timings=timings, extras=extras,
    )
