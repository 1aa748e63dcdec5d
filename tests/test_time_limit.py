"""One overall time limit: plan() and pick() stop once it has passed, with the status 'time limit'
(collision.deadline). Bounds only, with wide slack: never a speed assertion."""

from __future__ import annotations

import time

import numpy as np
import pytest

from alpha5_planner.collision import deadline
from alpha5_planner.exceptions import ConfigurationError
from alpha5_planner.planning import Status, plan
from alpha5_planner.scene import Obstacle, Scene

Q0, Q1 = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([150.0, 150.0, 60.0, 40.0])


def test_limits_nest_and_an_inner_one_never_extends_an_outer_one():
    assert deadline.remaining() == float("inf") and not deadline.expired()
    deadline.check()  # no limit: nothing happens
    with deadline.limit(0.05):
        with deadline.limit(100.0):
            assert deadline.remaining() <= 0.05
        time.sleep(0.06)
        assert deadline.expired()
        with pytest.raises(deadline.TimeUp):
            deadline.check()
    assert deadline.remaining() == float("inf")


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), 1e9, True, "10"])
def test_a_time_limit_out_of_range_is_refused(robot, bad):
    with pytest.raises(ConfigurationError, match="time_limit must be a number of seconds in \\(0, 3600\\]"):
        plan(robot, Scene(), Q0, Q1, time_limit=bad)


def test_plan_stops_at_its_time_limit_with_the_status(robot):
    scene = Scene([Obstacle.sphere("s", (-0.2, -0.12, 0.2), 0.03)])
    t = time.perf_counter()
    res = plan(robot, scene, Q0, Q1, seed=0, time_limit=0.01)
    assert res.status is Status.TIME_LIMIT and not res.success
    assert "time limit of 0.01 s" in res.message
    np.testing.assert_array_equal(res.path, [Q0])  # no path beyond the start
    assert time.perf_counter() - t < 30.0  # a bound with wide slack, not a speed claim


def test_pick_stops_at_its_time_limit_with_the_status(robot):
    from alpha5_planner.task.pick import Fish, PickOptions, PickStatus, pick

    res = pick(robot, None, Fish(position=[0.25, 0.05, -0.03]), [0.0, -0.25, 0.0], options=PickOptions(time_limit=0.01))
    assert res.status is PickStatus.TIME_LIMIT and "time limit of 0.01 s" in res.reason


@pytest.mark.slow
def test_a_plan_among_three_hundred_small_spheres_returns_near_its_limit(robot):
    # the dense case of issue 29 (one plan took 283 s, one did not return in 9 minutes): 300 spheres
    # of 8 mm in reach. roboplan's scene alone took over 50 s to build; now refused beyond 100
    # obstacles, and every loop checks the limit
    from alpha5_planner.collision import CollisionModel

    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.45, -0.45, -0.15], [0.45, 0.45, 0.45], (1200, 3))
    cand = Scene([Obstacle.sphere(f"s{i}", p, 0.008) for i, p in enumerate(pts)])
    cm = CollisionModel(robot, cand, self_collision=False)
    ok = np.ones(len(pts), bool)
    for q in (Q0, Q1):
        D = cm.distances(q)
        for d, p in zip(D.distance, D.pairs):
            if d < 0.01:
                ok[int(p.other_name[1:])] = False
    scene = Scene([Obstacle.sphere(f"s{i}", pts[i], 0.008) for i in np.flatnonzero(ok)[:300]])
    t = time.perf_counter()
    res = plan(robot, scene, Q0, Q1, seed=0, time_limit=10.0)
    took = time.perf_counter() - t
    assert res.status in (Status.TIME_LIMIT, Status.SUCCESS, Status.NO_PATH)
    assert took < 10.0 + 30.0, took  # the limit plus set-up (imports, models) with wide slack


def test_time_spent_paused_is_not_counted():
    """deadline.paused: what runs inside (a kernel compiled on its first call) is off the clock of
    every enclosing limit; outside it the limit runs as before."""
    import time as _time

    from alpha5_planner.collision import deadline

    with deadline.limit(1.0):
        with deadline.limit(5.0):
            with deadline.paused():
                _time.sleep(1.2)  # longer than the outer limit
            assert deadline.remaining() > 0.5  # the inner (sooner of the two) limit moved by the pause
            deadline.check()
        assert deadline.remaining() > 0.5
    with deadline.limit(0.2):
        _time.sleep(0.3)
        with pytest.raises(deadline.TimeUp):
            deadline.check()


def _spheres(n: int) -> Scene:
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.45, -0.45, -0.15], [0.45, 0.45, 0.45], (n, 3))
    return Scene([Obstacle.sphere(f"s{i}", p, 0.008) for i, p in enumerate(pts)])


def test_the_collision_models_set_up_checks_the_time_limit(robot):
    # the set-up before the planners' first check (models of 300 spheres: 0.5 s here) was not covered:
    # a 10 s plan among 300 small spheres returned after 16 s
    from alpha5_planner.collision import CollisionModel

    scene = _spheres(300)
    with deadline.limit(1e-9):
        time.sleep(1e-3)
        with pytest.raises(deadline.TimeUp):
            CollisionModel(robot, scene)
    assert len(CollisionModel(robot, scene, self_collision=False).pairs) > 0  # no limit: built as before


def test_plan_imports_roboplan_before_its_clock(robot, monkeypatch):
    # roboplan's first import in a process (pinocchio.visualize, trimesh, networkx) took 4.5 s inside
    # the limit: a 3 s plan among 300 spheres returned after 5 s (3.06 s now, scripts below)
    import sys

    from alpha5_planner.planners import auto

    if not auto._have_roboplan():
        pytest.skip("roboplan is not installed")
    monkeypatch.setattr(auto, "_roboplan_imported", False)
    res = plan(robot, Scene([Obstacle.sphere("s", (-0.2, -0.12, 0.2), 0.03)]), Q0, Q1, seed=0, time_limit=0.01)
    assert res.status is Status.TIME_LIMIT
    assert auto._roboplan_imported and "roboplan.rrt" in sys.modules
    assert auto.import_roboplan() == 0.0  # once per process


def test_the_base_offset_search_checks_the_time_limit(robot):
    from alpha5_planner.task.pick import Fish, PickOptions, PickStatus, pick
    from alpha5_planner.task.reach import nearest_base_offset

    far = Fish(position=[0.62, 0.0, -0.05])  # out of reach: the search would try its whole grid
    with deadline.limit(1e-9):
        time.sleep(1e-3)
        with pytest.raises(deadline.TimeUp):
            nearest_base_offset(robot, Scene(), far)
    res = pick(robot, None, far, [0.0, -0.25, 0.0], options=PickOptions(time_limit=0.05), find_base_offset=True)
    assert res.status is PickStatus.TIME_LIMIT, res.reason
