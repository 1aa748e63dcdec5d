"""Guards that no planner in the suite trips: plan()'s checks of a planner's result, and the
descent's step halving when a step's segment is not certified free.

The planners here are deliberately wrong (registered in ``PLANNERS`` for the test): each returns
a path that one of plan()'s checks must refuse.
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner import planning
from alpha5_planner.collision import CollisionModel
from alpha5_planner.fields import JointAttraction, PotentialField, Repulsion
from alpha5_planner.planning import PlanResult, Status, plan
from alpha5_planner.scene import thesis_scene
from alpha5_planner.search.descent import DescentSettings, descend
from independent import path_clearance, path_is_free

START = np.radians([5.0, 90.0, 125.0, 0.0])
GOAL = np.radians([5.0, 195.0, 66.0, 0.0])


def _result(path, status=Status.SUCCESS):
    return PlanResult(status=status, path=np.asarray(path, float), iterations=1, time_s=0.0, method="broken")


def planner_wrong_start(problem, options, rng):
    return _result([problem.q_start + 0.1, problem.q_goal])


def planner_short_of_goal(problem, options, rng):
    return _result([problem.q_start, problem.q_start + np.array([0.05, 0.0, 0.0, 0.0])])  # free, but not there


def planner_through_the_obstacle(problem, options, rng):
    return _result([problem.q_start, problem.q_goal])  # the straight line hits the thesis's obstacle


def planner_honest_failure(problem, options, rng):
    return _result([problem.q_start, problem.q_goal], status=Status.LOCAL_MINIMUM)


@pytest.mark.parametrize("name, status, why", [
    ("planner_wrong_start", Status.INVALID_PATH, "does not start at q_start"),
    ("planner_short_of_goal", Status.INVALID_PATH, "reported success but ends"),
    ("planner_through_the_obstacle", Status.INVALID_PATH, "failed the dense check"),
])
def test_plan_refuses_a_planners_bad_result(robot, monkeypatch, name, status, why):
    monkeypatch.setitem(planning.PLANNERS, "broken", f"{__name__}:{name}")
    scene = thesis_scene()
    assert path_clearance(robot, scene, [START, GOAL]) < 0  # the straight line does collide
    r = plan(robot, scene, START, GOAL, method="broken")
    assert r.status is status and not r.success
    assert why in r.message, r.message
    if name == "planner_short_of_goal":
        assert r.extras["path_check_ok"] is True and path_is_free(robot, scene, r.path)  # free, yet refused
    else:
        assert r.extras["path_check_ok"] is False


def test_plan_keeps_an_honest_failure_and_still_checks_its_path(robot, monkeypatch):
    monkeypatch.setitem(planning.PLANNERS, "broken", f"{__name__}:planner_honest_failure")
    r = plan(robot, thesis_scene(), START, GOAL, method="broken")
    assert r.status is Status.LOCAL_MINIMUM  # not relabelled: it did not claim success
    assert r.extras["path_check_ok"] is False and r.min_clearance < 0


def test_descent_halves_a_step_whose_segment_is_not_free(robot):
    """A pull straight to the goal in joint space (no repulsion to speak of) with 0.4 rad steps,
    through the thesis's obstacle: steps whose segment collides are halved until free, then the
    descent is blocked. Every step it took is collision-free (checked independently)."""
    scene = thesis_scene()
    cm = CollisionModel(robot, scene)
    field = PotentialField(CollisionModel(robot, scene), [
        JointAttraction(q_goal=GOAL, weights=np.ones(4), gain=1.0, d=100.0),
        Repulsion(delta_obstacle=1e-12, d0_obstacle=1e-3),  # gives the descent pair bounds, no push
    ], exact=True)
    settings = DescentSettings(step_rule="constant", alpha=0.4, certify_segments=True, max_iterations=50)
    out = descend(field, START, GOAL, robot.q_min, robot.q_max, settings, np.random.default_rng(0), segment_checker=cm)
    halved = out.alphas[out.alphas < 0.4]
    assert len(halved) >= 1, out.alphas
    k = np.log2(0.4 / halved)
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)  # 0.4 / 2^k, k in 1..6
    assert np.all((np.round(k) >= 1) & (np.round(k) <= 6))
    assert out.status == "blocked"
    assert path_is_free(robot, scene, out.path)
