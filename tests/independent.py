"""Independent path checks for the tests: nothing here is the code a planner uses to check itself.

A planner's own check (``CollisionModel.check_path`` by conservative advancement, ``in_collision``,
``min_clearance``) is what is under test, so the reference is written out here: a *fresh*
collision model on a copy of the scene, the path sampled so densely that no point of the arm
moves more than ``resolution`` between samples (with this file's own bound on the arm's reach),
and every pair's signed distance computed at every sample (Coal's full distance query, not the
boolean collision query or the smallest-distance shortcut).
"""

from __future__ import annotations

import math

import numpy as np

from alpha5_planner.collision import CollisionModel

#: An upper bound on the distance of any point of the arm from any of its joint axes [m]: the arm
#: from the base axis to the jaw tip is about 0.42 m, so 0.5 m is safe. A joint step dq moves no
#: point of the arm more than sum|dq| * REACH.
REACH = 0.5


def dense_samples(path, resolution: float = 0.001) -> np.ndarray:
    """Configurations along the piecewise-linear joint path, no arm point moving > resolution."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, math.ceil(float(np.abs(b - a).sum()) * REACH / resolution))
        out.extend(a + (k / n) * (b - a) for k in range(1, n + 1))
    return np.array(out)


def path_clearance(robot, scene, path, resolution: float = 0.001) -> float:
    """Smallest signed distance of any pair along the path [m] (negative: penetration)."""
    cm = CollisionModel(robot, scene.copy() if scene is not None else None)
    worst = math.inf
    for q in dense_samples(path, resolution):
        worst = min(worst, float(cm.distances(q).distance.min()))
    return worst


def within_limits(robot, path) -> bool:
    path = np.atleast_2d(np.asarray(path, dtype=float))
    return bool(np.all(path >= robot.q_min - 1e-12) and np.all(path <= robot.q_max + 1e-12))


def path_is_free(robot, scene, path, resolution: float = 0.001, margin: float = 0.0) -> bool:
    """Inside the joint limits and every pair farther than ``margin`` [m] at every dense sample."""
    return within_limits(robot, path) and path_clearance(robot, scene, path, resolution) > margin


def run_clearance(robot, scene, t, q, resolution: float = 0.002) -> float:
    """Smallest signed distance along a *recorded* run [m]: the measured joints ``q`` at times ``t``
    densified, each sample checked with the scene's moving obstacles where they were then."""
    scene = scene.copy()
    cm = CollisionModel(robot, scene)
    worst = math.inf
    for i in range(1, len(t)):
        n = max(1, math.ceil(float(np.abs(q[i] - q[i - 1]).sum()) * REACH / resolution))
        for k in range(0 if i == 1 else 1, n + 1):
            f = k / n
            scene.set_time(t[i - 1] + f * (t[i] - t[i - 1]))
            worst = min(worst, float(cm.distances(q[i - 1] + f * (q[i] - q[i - 1])).distance.min()))
    return worst
