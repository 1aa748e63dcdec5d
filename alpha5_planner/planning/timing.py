"""A planned path timed within the rated speeds, and checked again as timed: :func:`timed_trajectory`
(toppra, then toppra through a densified path, then trapezoids: the first whose samples are
collision-free).
"""

from __future__ import annotations

import numpy as np

from ..collision.model import CollisionModel
from ..exceptions import PlanningError, TrajectoryError
from ..robot import Robot
from ..scene import Scene
from .inputs import _check_resolution, _check_scene, check_joint_path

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
