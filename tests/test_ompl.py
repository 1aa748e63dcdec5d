"""OMPL RRT-Connect on the project's collision model: valid paths, determinism, honest failures."""

from __future__ import annotations

import numpy as np
import pytest

import ompl  # noqa: E402,F401  (the dev extra installs it: a missing OMPL fails, never skips)

from alpha5_planner.benchmark.queries import load_queries, load_scene  # noqa: E402
from alpha5_planner.collision import CollisionModel  # noqa: E402
from alpha5_planner.exceptions import PlanningError  # noqa: E402
from alpha5_planner.kinematics import Kinematics  # noqa: E402
from alpha5_planner.planners.ompl_rrt import (  # noqa: E402
    OmplOptions, connect, connect_result, validity_fraction,
)
from alpha5_planner.planning import Status, plan  # noqa: E402
from alpha5_planner.scene import thesis_scene  # noqa: E402
from independent import path_clearance, path_is_free  # noqa: E402

START = np.radians([5.0, 90.0, 125.0, 0.0])
GOAL = np.radians([5.0, 195.0, 66.0, 0.0])


def _independent_check(robot, scene, path, resolution=0.001):
    """A fresh collision model, a finer resolution than plan()'s and OMPL's, every pair's distance
    at every sample (tests/independent.py), margin 0."""
    return path_is_free(robot, scene, path, resolution)


def test_thesis_obstacle_case_is_solved_with_a_valid_path(robot):
    scene = thesis_scene()
    res = plan(robot, scene, START, GOAL, method="ompl-rrtconnect", seed=3)
    assert res.success, res.message
    assert np.array_equal(res.path[0], START) and np.array_equal(res.path[-1], GOAL)
    assert _independent_check(robot, scene, res.path)
    assert path_clearance(robot, scene, res.path) > 0.0
    assert res.extras["raw_length"] >= res.path_length() - 1e-9  # simplification never lengthens


def test_benchmark_query_in_clutter_is_valid(robot):
    q = next(q for q in load_queries(scenes=["clutter"]) if q.straight_line_collides)
    scene = load_scene("clutter")
    res = plan(robot, scene, q.start, q.goal, method="ompl-rrtconnect", seed=0)
    assert res.success, res.message
    assert _independent_check(robot, scene, res.path)


def test_same_seed_same_path_other_seed_other_path(robot):
    scene = thesis_scene()
    a = plan(robot, scene, START, GOAL, method="ompl-rrtconnect", seed=11, options={"simplify": False})
    b = plan(robot, scene, START, GOAL, method="ompl-rrtconnect", seed=11, options={"simplify": False})
    c = plan(robot, scene, START, GOAL, method="ompl-rrtconnect", seed=12, options={"simplify": False})
    assert a.success and b.success and c.success
    assert np.array_equal(a.path, b.path)
    assert a.path.shape != c.path.shape or not np.array_equal(a.path, c.path)


def test_time_budget_exhausted_is_a_failure_with_a_reason(robot):
    q = next(q for q in load_queries(scenes=["clutter"]) if q.straight_line_collides)
    res = plan(robot, load_scene("clutter"), q.start, q.goal, method="ompl-rrtconnect", seed=0,
               options={"time_limit": 1e-6}, on_invalid="status")
    assert not res.success
    assert res.status in (Status.TIME_LIMIT, Status.NO_PATH)
    assert "RRT-Connect" in res.message
    assert np.array_equal(res.path, q.start[None, :])  # never a colliding path


def test_connect_bridges_and_refuses_a_colliding_endpoint(robot, rng):
    cm = CollisionModel(robot, thesis_scene())
    path = connect(cm, START, GOAL, 5.0, rng)
    assert path is not None
    assert np.array_equal(path[0], START) and np.array_equal(path[-1], GOAL)
    assert path_is_free(robot, thesis_scene(), path)
    # a goal in collision: the point obstacle sits inside the arm at this configuration
    bad = next(q for q in robot.random_q(np.random.default_rng(1), 500) if cm.in_collision(q))
    res = connect_result(cm, START, bad, 1.0, rng)
    assert res.path is None and res.status is Status.NO_PATH and "collision" in res.message


def test_validity_resolution_bounds_arm_point_motion(robot):
    """States f * extent apart (Euclidean) move no arm frame more than the resolution."""
    extent = float(np.linalg.norm(robot.q_max - robot.q_min))
    res = 0.004
    step = validity_fraction(res, extent) * extent
    g = np.random.default_rng(0)
    k1, k2 = Kinematics(robot), Kinematics(robot)
    worst = 0.0
    for _ in range(300):
        q = robot.random_q(g)
        u = g.normal(size=4)
        q2 = q + step * u / np.linalg.norm(u)
        k1.update(q, check=False)
        k2.update(q2, check=False)
        for f in ("dh2", "ee", "jaw_tip"):
            worst = max(worst, float(np.linalg.norm(k1.frame_position(f) - k2.frame_position(f))))
    assert 0.0 < worst <= res
    assert res < 0.020  # finer than the link radius


def test_bad_options_raise(robot):
    with pytest.raises(PlanningError, match="resolution"):
        OmplOptions(resolution=0.03)
    with pytest.raises(PlanningError, match="time_limit"):
        OmplOptions(time_limit=0.0)
    with pytest.raises(PlanningError, match="unknown option"):
        plan(robot, None, START, GOAL, method="ompl-rrtconnect", options={"budget": 1.0})
