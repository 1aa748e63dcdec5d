"""Guards that no planner in the suite trips: plan()'s checks of a planner's result, and the
descent's step halving when a step's segment is not certified free.

The planners here are deliberately wrong (registered in ``PLANNERS`` for the test): each returns
a path that one of plan()'s checks must refuse.
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.planning import core as planning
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


def test_the_descent_steps_onto_the_goal_once_it_is_in_certified_sight(robot):
    """With ``goal_check_every = k`` the descent checks the straight segment to the goal every k
    iterations and, when it keeps the margin, ends along it: fewer iterations than the plain
    descent, the goal reached exactly, the last segment independently at least the margin clear.
    Off (0, pf's and the thesis's default) the descent walks all the way."""
    from alpha5_planner.planners.pf import PFOptions, descent_settings
    from alpha5_planner.fields.potential import pf_field
    from alpha5_planner.benchmark.queries import load_queries, load_scene

    q = {q.id: q for q in load_queries()}["tank_corner-058"]  # the descent reaches it (3.8 rad of walking)
    scene, a, b = load_scene(q.scene), q.start, q.goal
    cm = CollisionModel(robot, scene)
    runs = {}
    for every in (0, 10):
        o = PFOptions(goal_check_every=every)
        field = pf_field(robot, scene, b, o)
        runs[every] = descend(field, a, b, robot.q_min, robot.q_max, descent_settings(o), np.random.default_rng(0),
                              segment_checker=cm)
        assert runs[every].status == "success"
        assert path_is_free(robot, scene, runs[every].path)
    plain, jump = runs[0], runs[10]
    assert jump.iterations < plain.iterations and jump.iterations % 10 == 0
    np.testing.assert_array_equal(jump.path[-1], b)
    assert path_clearance(robot, scene, jump.path[-2:]) >= 0.003
    assert not CollisionModel(robot, scene).check_path(np.array([plain.path[jump.iterations - 10], b]), margin=0.003).ok \
        or jump.iterations == 10  # it jumped at the first check that could see the goal
    with pytest.raises(ValueError, match="goal_check_every"):
        PFOptions(goal_check_every=-1)


def test_a_descent_that_stops_getting_nearer_the_goal_is_stuck_sooner(robot):
    """A clutter query whose descent slides along the obstacles (U still falling, the goal no
    nearer) without reaching the goal: with ``approach_window = 15`` it is declared stuck at the
    first iteration where its closest approach improved by no more than 0.03 rad over the last 15
    (recomputed here from its path), on the same path as the plain descent up to there; a query the
    descent reaches ends the same with the monitor as without it. Bad settings are refused."""
    from alpha5_planner.planners.pf import PFOptions, descent_settings
    from alpha5_planner.fields.potential import pf_field
    from alpha5_planner.benchmark.queries import load_queries, load_scene

    queries = {q.id: q for q in load_queries()}
    for qid, reaches in (("clutter-000", False), ("free-049", True)):
        q = queries[qid]
        scene = load_scene(q.scene)
        cm = CollisionModel(robot, scene)
        runs = {}
        for window in (0, 15):
            o = PFOptions(approach_window=window, alpha_max=0.1, alpha0=0.1)
            field = pf_field(robot, scene, q.goal, o)
            runs[window] = descend(field, q.start, q.goal, robot.q_min, robot.q_max, descent_settings(o),
                                   np.random.default_rng(0), segment_checker=cm)
        plain, watched = runs[0], runs[15]
        if reaches:
            assert plain.status == watched.status == "success"
            np.testing.assert_array_equal(plain.path, watched.path)
            continue
        assert watched.status == "local minimum" and watched.iterations < plain.iterations
        n = len(watched.path)
        np.testing.assert_allclose(watched.path, plain.path[:n], atol=1e-12)
        closest = np.minimum.accumulate(np.linalg.norm(plain.path - q.goal, axis=1))
        stop = next(i for i in range(15, len(closest)) if closest[i - 15] - closest[i] <= 0.03)
        assert n - 1 == stop
    with pytest.raises(ValueError, match="approach_window"):
        PFOptions(approach_window=-1)
