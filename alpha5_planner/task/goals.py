"""Goals in the workspace: a position for a point of the arm, resolved into joint goals.

A :class:`PositionGoal` asks for a point fixed on a frame of the arm (by default the origin of
``jaw_tip``) at a world position, within a tolerance, optionally with a wrist angle, a direction
the jaws close along (``jaw_axis``) or a direction that must lie across the jaws (``across``, e.g.
a fish's long axis). The arm has four joints: the position fixes base, shoulder and elbow up to
the datasheet's two IK branches (under-arm and over-arm), and the approach direction of the jaws
(the forearm axis) with them; the wrist only turns the jaws about that axis.

:func:`resolve_goal` turns the goal into joint goals: each branch's analytic solution (the
datasheet IK with the forearm length of the asked point) is refined by damped least squares on
the exact point (which may lie off the forearm axis), for each wrist candidate (the asked angle,
the angle that turns the jaws to the asked axis, or a grid over the wrist range), then checked
for the joint limits and for collision. The result has a :class:`GoalStatus` saying why, when no
joint goal is valid: out of reach, outside the limits on every branch, every solution in
collision.

Jaw frame (``jaw_tip``): x points out of the jaws along the forearm (the approach direction), y
is the direction the jaws open along; the fixed finger's inner face is the plane y = 0 and the
moving finger's inner face is at y = -opening. The point between the finger tips is
``(0, -opening / 2, 0)`` in this frame (:func:`grip_point`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from .. import params as P
from ..collision.model import CollisionModel
from ..exceptions import ConfigurationError
from ..kinematics import JAW_FRAME, Kinematics, PointIK, axis_ik
from ..robot import Robot



class GoalStatus(str, Enum):
    """Whether a position goal has a valid joint goal, and if not, why."""

    REACHABLE = "reachable"
    OUT_OF_REACH = "out of reach"
    OUTSIDE_LIMITS = "outside the limits on every branch"
    IN_COLLISION = "every solution in collision"

    def __str__(self) -> str:
        return self.value


def _unit(v, name: str) -> np.ndarray | None:
    if v is None:
        return None
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
        raise ConfigurationError(f"{name} must be a non-zero direction of 3 finite numbers, got {v!r}")
    return a / np.linalg.norm(a)


@dataclass(frozen=True)
class PositionGoal:
    """A point of the arm at a world position.

    Attributes:
        position: (3,) world target [m].
        frame: the arm frame carrying the point (default ``jaw_tip``).
        tolerance: largest accepted distance of the point from ``position`` [m].
        point: (3,) the point in ``frame`` [m] (default its origin).
        wrist: the wrist angle [rad], or None to choose it.
        jaw_axis: a world direction the jaws should open and close along (projected on the
            plane across the forearm), or None.
        across: a world direction that should lie across the jaws (the jaws close
            perpendicular to it, e.g. a fish's long axis), or None.
        wrist_samples: wrist angles tried over the wrist range when none of the above is given.
    """

    position: np.ndarray
    frame: str = "jaw_tip"
    tolerance: float = 0.002
    point: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wrist: float | None = None
    jaw_axis: np.ndarray | None = None
    across: np.ndarray | None = None
    wrist_samples: int = 8

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ConfigurationError(f"a position goal needs 3 finite coordinates in metres, got {self.position!r}")
        pt = np.asarray(self.point, dtype=float)
        if pt.shape != (3,) or not np.all(np.isfinite(pt)):
            raise ConfigurationError(f"the goal's point must be 3 finite coordinates in metres, got {self.point!r}")
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ConfigurationError(f"the goal's tolerance must be a positive number of metres, got {self.tolerance!r}")
        given = [n for n in ("wrist", "jaw_axis", "across") if getattr(self, n) is not None]
        if len(given) > 1:
            raise ConfigurationError(f"give at most one of wrist, jaw_axis, across; got {', '.join(given)}")
        if self.wrist is not None and not math.isfinite(float(self.wrist)):
            raise ConfigurationError(f"the goal's wrist angle must be finite, got {self.wrist!r}")
        if self.wrist_samples < 1:
            raise ConfigurationError(f"wrist_samples must be at least 1, got {self.wrist_samples}")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "point", pt)
        object.__setattr__(self, "jaw_axis", _unit(self.jaw_axis, "jaw_axis"))
        object.__setattr__(self, "across", _unit(self.across, "across"))

    def plan_with(self, robot: Robot, scene, q_start, *, plan_fn, **kw):
        """``plan()``'s hook for a goal that is not a joint vector: resolve this goal and plan to it
        (:func:`plan_to_position`). ``plan()`` calls it on any goal that has it, so planning never
        imports the task layer."""
        return plan_to_position(robot, scene, q_start, self, plan_fn=plan_fn, **kw)


@dataclass(frozen=True)
class JointGoal:
    """One joint-space solution of a position goal.

    Attributes:
        q: (4,) [rad].
        branch: "under-arm" | "over-arm" (the analytic seed it was refined from).
        error: distance of the goal's point from the target [m].
        within_limits: inside the joint limits.
        clearance: smallest signed distance of the arm to the scene and itself [m] (nan if not
            inside the limits or not within tolerance).
        valid: within tolerance, inside the limits and clearance above the margin.
    """

    q: np.ndarray
    branch: str
    error: float
    within_limits: bool
    clearance: float
    valid: bool


@dataclass(frozen=True)
class GoalResolution:
    """The outcome of :func:`resolve_goal`: ``goals`` are the valid joint goals, best first."""

    status: GoalStatus
    goal: PositionGoal
    goals: tuple[JointGoal, ...]
    candidates: tuple[JointGoal, ...]
    message: str
    best_error: float  # [m] smallest point error over every candidate, limits and collisions ignored

    @property
    def success(self) -> bool:
        return self.status is GoalStatus.REACHABLE

    @property
    def best(self) -> JointGoal | None:
        return self.goals[0] if self.goals else None


# ---------------------------------------------------------------------------------------------
# numerical refinement (kinematics.PointIK)


def direction_fn(goal: PositionGoal):
    if goal.jaw_axis is not None:
        a = goal.jaw_axis

        def fn(x):
            t = a - np.dot(a, x) * x
            n = np.linalg.norm(t)
            return t / n if n > 1e-9 else None

        return fn
    if goal.across is not None:
        f = goal.across

        def fn(x):
            t = np.cross(x, f)
            n = np.linalg.norm(t)
            return t / n if n > 1e-9 else None

        return fn
    return None


def resolve_goal(
    robot: Robot,
    goal: PositionGoal,
    collision: CollisionModel | None = None,
    *,
    q_ref=None,
    margin: float = 0.0,
    limit_margin: float = 0.0,
) -> GoalResolution:
    """The joint goals of ``goal``: every branch and wrist candidate, checked.

    Args:
        collision: the arm against the scene (None: free space, self collisions still checked).
        q_ref: (4,) [rad] if given, valid goals are sorted by their joint distance from it
            (the nearest first); otherwise by clearance (the largest first).
        margin: a valid goal keeps a clearance above this [m].
        limit_margin: a valid goal keeps this far inside the limits of base, shoulder and elbow
            [rad] (room for a straight approach from it).
    """
    collision = collision if collision is not None else CollisionModel(robot)
    ik = PointIK(robot, goal.frame, goal.point)
    target = goal.position
    # the point's distance along the forearm axis from DH frame 3 (its off-axis part is refined)
    kin0 = Kinematics(robot).update((robot.q_min + robot.q_max) / 2)
    dh3 = kin0.frame_pose("dh3")
    p_world = kin0.data.oMf[ik.fid].act(goal.point)
    axis = kin0.frame_pose(JAW_FRAME).rotation[:, 0]
    length = float(np.dot(p_world - dh3.translation, axis))
    seeds = axis_ik(target, length, robot)
    if not seeds:  # outside the torus: seeds from the nearest point of the reachable set's direction
        seeds = [(b, q, ins) for b, q, ins in axis_ik(_pull_in(target, length), length, robot)]
    q_lo, q_hi = float(robot.q_min[3]), float(robot.q_max[3])
    direction = direction_fn(goal)
    candidates: list[JointGoal] = []
    for branch, q_seed, _inside in seeds:
        if goal.wrist is not None:
            wrists = [float(goal.wrist)]
        elif direction is not None:
            wrists = ik.wrist_for(np.r_[robot.clip(q_seed)[:3], 0.5 * (q_lo + q_hi)], direction)
        else:
            n = goal.wrist_samples
            wrists = list(np.linspace(q_lo, q_hi, n)) if n > 1 else [0.5 * (q_lo + q_hi)]
        for w in wrists:
            q0 = np.r_[q_seed[:3], w]
            q, err = ik.solve(target, q0, hold_wrist=True)
            if direction is not None:  # the approach axis moved with the refinement: turn again
                for _ in range(3):
                    ws = ik.wrist_for(q, direction)
                    if not ws:
                        break
                    w_new = min(ws, key=lambda a: abs((a - q[3] + math.pi) % (2 * math.pi) - math.pi))
                    q, err = ik.solve(target, np.r_[q[:3], w_new], hold_wrist=True)
            inside = robot.within_limits(q) and (w >= q_lo - 1e-9 and w <= q_hi + 1e-9)
            if limit_margin > 0 and inside:
                inside = bool(np.all(q[:3] >= robot.q_min[:3] + limit_margin) and np.all(q[:3] <= robot.q_max[:3] - limit_margin))
            ok_pos = err <= goal.tolerance
            clear = float("nan")
            valid = False
            if ok_pos and inside:
                clear = collision.min_distance(q)
                valid = clear > margin
            candidates.append(JointGoal(q=q, branch=branch, error=float(err), within_limits=inside, clearance=clear, valid=valid))
    # the closest the arm gets, limits ignored by nothing (the DLS stays inside the limits): for
    # the out-of-reach message, also try a few starts spread over the joint space
    best_error = min((c.error for c in candidates), default=float("inf"))
    if best_error > goal.tolerance:
        rng = np.random.default_rng(0)
        for q0 in robot.random_q(rng, 12):
            q, err = ik.solve(target, q0, hold_wrist=goal.wrist is not None, iterations=100)
            best_error = min(best_error, err)
            if err <= goal.tolerance:
                clear = collision.min_distance(q)
                candidates.append(JointGoal(q=q, branch="numerical", error=float(err), within_limits=True,
                                            clearance=clear, valid=clear > margin))
                break
    valid = [c for c in candidates if c.valid]
    if q_ref is not None:
        q_ref = np.asarray(q_ref, dtype=float)
        valid.sort(key=lambda c: float(np.linalg.norm(c.q - q_ref)))
    else:
        valid.sort(key=lambda c: -c.clearance)
    where = f"{goal.frame} point {np.round(goal.point, 4).tolist()} at {np.round(target, 4).tolist()} m"
    if valid:
        status = GoalStatus.REACHABLE
        message = f"{len(valid)} of {len(candidates)} joint goals valid for the {where}"
    else:
        in_tol = [c for c in candidates if c.error <= goal.tolerance]
        if any(c.within_limits for c in in_tol):
            status = GoalStatus.IN_COLLISION
            worst = max(c.clearance for c in in_tol if c.within_limits)
            message = (f"every solution for the {where} is in collision (best clearance {worst * 1000:.1f} mm "
                       f"over {sum(c.within_limits for c in in_tol)} solutions)")
        elif axis_ik(target, length, robot):  # the branch triangles close: the limits are in the way
            status = GoalStatus.OUTSIDE_LIMITS
            message = (f"the {where} is inside the arm's reach but outside the joint limits on every branch "
                       f"(the closest inside the limits is {best_error * 1000:.1f} mm away)")
        else:
            status = GoalStatus.OUT_OF_REACH
            message = (f"the {where} is out of reach: the best inverse kinematics leaves the point "
                       f"{best_error * 1000:.1f} mm from it (tolerance {goal.tolerance * 1000:.1f} mm)")
    return GoalResolution(status, goal, tuple(valid), tuple(candidates), message, float(best_error))


def _pull_in(target: np.ndarray, length: float) -> np.ndarray:
    """A point toward the shoulder from ``target`` that the analytic IK can solve (a seed only)."""
    shoulder = np.array([0.0, 0.0, P.DH_TABLE[0].d])
    reach = P.DH_TABLE[1].a + math.hypot(P.DH_TABLE[2].a, length)
    d = target - shoulder
    n = np.linalg.norm(d)
    return shoulder + d / n * min(n, 0.98 * reach) if n > 0 else target + np.array([0.2, 0.0, 0.0])


def grip_point(opening: float) -> np.ndarray:
    """The point between the jaw finger tips in the ``jaw_tip`` frame, at jaw ``opening`` [m]."""
    if not (P.JAW_MIN - 1e-12 <= opening <= P.JAW_MAX + 1e-12):
        raise ConfigurationError(f"jaw opening must be in [{P.JAW_MIN}, {P.JAW_MAX}] m, got {opening!r}")
    return np.array([0.0, -opening / 2.0, 0.0])


def plan_to_position(robot: Robot, scene, q_start, goal: PositionGoal, *, plan_fn, max_goals: int = 3, **kw):
    """``plan()`` for a position goal: resolve it, then plan to the best valid joint goals in turn.

    Returns the first successful plan (its ``extras["goal"]`` holds the :class:`GoalResolution`),
    else the last failure; an unreachable goal gives ``INVALID_GOAL`` with the reason.
    """
    from ..planning.core import Status, invalid_result

    collision = kw.get("collision") or CollisionModel(robot, scene)
    q_start = robot.check_q(q_start, name="q_start")
    res = resolve_goal(robot, goal, collision, q_ref=q_start)
    if not res.success:
        out = invalid_result(kw.get("method", "auto"), Status.INVALID_GOAL, q_start, f"{res.status}: {res.message}",
                       kw.get("on_invalid", "raise"))
        return out.replace(extras={"goal": res, "goal_status": res.status})
    result = None
    for jg in res.goals[:max_goals]:
        result = plan_fn(robot, scene, q_start, jg.q, **kw)
        if result.success:
            break
    extras = dict(result.extras)
    extras["goal"], extras["goal_status"] = res, res.status
    return result.replace(extras=extras)


__all__ = ["PositionGoal", "JointGoal", "GoalResolution", "GoalStatus", "resolve_goal", "axis_ik", "grip_point",
           "plan_to_position", "JAW_FRAME"]
