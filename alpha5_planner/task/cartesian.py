"""Straight-line motion of a point of the arm (the jaw tip by default): approach and retreat.

:func:`cartesian_path` follows the segment from where the point is at ``q_start`` to a world
``target`` by inverse kinematics at small steps along the line (damped least squares from the
previous configuration, the wrist held, so the joint path is continuous and stays on one branch).
Between waypoints the arm moves in a straight joint segment; the point's distance from the line
is measured along the whole joint path, densely, and must stay within ``line_tolerance`` (2 mm
by default). The joint path then passes the collision model's independent dense check, like
every path of the planner. A line that cannot be followed gets a status saying why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from ..collision.model import CollisionModel, densify
from ..exceptions import ConfigurationError
from ..kinematics import PointIK
from ..robot import Robot


class LineStatus(str, Enum):
    SUCCESS = "success"
    UNREACHABLE = "line leaves the reachable set"  # the IK cannot keep the point on the line
    OFF_LINE = "point leaves the line"  # between waypoints the point strays beyond the tolerance
    LIMITS = "joint limits"  # the line needs a joint beyond its limits
    COLLISION = "collision"  # the joint path touches the scene or the arm itself

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class CartesianResult:
    """Outcome of :func:`cartesian_path`.

    Attributes:
        status: :class:`LineStatus`.
        path: (N, 4) joint path [rad] from ``q_start``; on failure, as far as it was followed.
        points: (N, 3) the point's world position at each waypoint [m].
        max_deviation: largest distance of the point from the line over the dense joint path [m].
        min_clearance: smallest distance in the dense collision check [m] (nan if not reached).
        message: what happened.
    """

    status: LineStatus
    path: np.ndarray
    points: np.ndarray
    max_deviation: float
    min_clearance: float
    message: str
    extras: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status is LineStatus.SUCCESS


def _line_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points ``p`` (M, 3) from the segment a-b."""
    d = b - a
    L2 = float(d @ d)
    s = np.clip(((p - a) @ d) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(p))
    return np.linalg.norm(p - (a + s[:, None] * d), axis=1)


def cartesian_path(
    robot: Robot,
    collision: CollisionModel | None,
    q_start,
    target,
    *,
    frame: str = "jaw_tip",
    point=(0.0, 0.0, 0.0),
    step: float = 0.002,  # [m] spacing of the IK waypoints along the line
    line_tolerance: float = 0.002,  # [m]
    margin: float = 0.0,  # [m] clearance the path must keep
    resolution: float = 0.002,  # [m] of arm-point motion in the dense checks
    across=None,
) -> CartesianResult:
    """A joint path moving ``point`` (fixed in ``frame``) in a straight line to ``target`` [m].

    ``across``: a world direction kept across the jaws all along the line (the wrist turns so the
    jaws' opening axis stays perpendicular to it, e.g. around a fish's body); else the wrist is held.
    """
    q_start = robot.check_q(q_start, name="q_start")
    target = np.asarray(target, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise ConfigurationError(f"the line's target must be 3 finite coordinates in metres, got {target!r}")
    if not (step > 0 and line_tolerance > 0):
        raise ConfigurationError("step and line_tolerance must be positive numbers of metres")
    ik = PointIK(robot, frame, point)
    a = ik.position(q_start)
    length = float(np.linalg.norm(target - a))
    n = max(1, int(np.ceil(length / step)))
    path = [q_start]
    pts = [a]
    q = q_start
    turn = None
    if across is not None:
        from .goals import direction_fn, PositionGoal

        turn = direction_fn(PositionGoal(target, across=across))
    for k in range(1, n + 1):
        goal = a + (target - a) * (k / n)
        q_new, err = ik.solve(goal, q, hold_wrist=True, tol=1e-6)
        for _ in range(3 if turn is not None else 0):
            ws = ik.wrist_for(q_new, turn)
            if not ws:
                break
            w = min(ws, key=lambda v: abs((v - q_new[3] + np.pi) % (2 * np.pi) - np.pi))
            q_new, err = ik.solve(goal, np.r_[q_new[:3], w], hold_wrist=True, tol=1e-6)
        if err > line_tolerance / 4:
            status = LineStatus.LIMITS if np.any(np.isclose(q_new, robot.q_min) | np.isclose(q_new, robot.q_max)) else LineStatus.UNREACHABLE
            return _fail(status, path, pts, f"the {frame} cannot follow the line past {k - 1} of {n} steps "
                         f"({err * 1000:.1f} mm off at {np.round(goal, 4).tolist()} m; {status})")
        path.append(q_new)
        pts.append(ik.position(q_new))
        q = q_new
    path = np.array(path)
    # the point between waypoints: sampled along the joint segments
    dense = densify(path, resolution / 4)
    dev = float(_line_distance(np.array([ik.position(qq) for qq in dense]), a, target).max())
    if dev > line_tolerance:
        return _fail(LineStatus.OFF_LINE, list(path), pts, f"the {frame} strays {dev * 1000:.2f} mm from the line "
                     f"(tolerance {line_tolerance * 1000:.1f} mm)", dev)
    collision = collision if collision is not None else CollisionModel(robot)
    pc = collision.check_path(path, resolution=resolution, margin=margin, distances=True)
    if not pc.ok:
        return CartesianResult(LineStatus.COLLISION, path, np.array(pts), dev, pc.min_distance,
                               f"the straight line touches something ({pc.reason} at q = "
                               f"{np.round(pc.first_invalid, 4).tolist()})")
    return CartesianResult(LineStatus.SUCCESS, path, np.array(pts), dev, pc.min_distance,
                           f"{length * 1000:.1f} mm in {n} steps, {dev * 1000:.2f} mm from the line at most, "
                           f"clearance {pc.min_distance * 1000:.1f} mm")


def _fail(status, path, pts, message, dev=float("nan")) -> CartesianResult:
    return CartesianResult(status, np.array(path), np.array(pts), dev, float("nan"), message)


def approach_line(robot: Robot, q, distance: float, *, frame: str = "jaw_tip", point=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """The point at ``q`` and the point ``distance`` [m] back along the jaws' axis (x of ``jaw_tip``).

    Returns ``(at, back)``: the approach runs back -> at, the retreat at -> back.
    """
    ik = PointIK(robot, frame, point)
    at = ik.position(q)
    x, _y, _w = ik.jaw_axes(q)
    return at, at - distance * x


__all__ = ["cartesian_path", "CartesianResult", "LineStatus", "approach_line"]
