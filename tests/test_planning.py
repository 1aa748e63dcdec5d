"""plan(): input checks, the independent path check, the thesis reproduction and pf."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.planning import core as planning
from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import ConfigurationError, PlanningError
from alpha5_planner.planning import PlanResult, Status, plan
from alpha5_planner.scene import Scene, thesis_scene
from independent import dense_samples

D = np.radians
FREE_44 = (D([5, 90, 125, 0]), D([5, 195, 66, 0]))
PATH_A = (D([60, 100, 60, 0]), D([220, 110, 115, 0]))
PATH_B = (D([150, 90, 80, 0]), D([10, 190, 100, 0]))
OBSTACLE = (0.0, -0.02, 0.293)
OBSTACLE_MOVED = (-0.23, -0.02, 0.293)


def assert_valid_path(robot, scene, result, q_start, q_goal, *, reached=True, margin=0.0):
    """Independent of the planner: a fresh collision model, densified, every configuration."""
    path = result.path
    np.testing.assert_allclose(path[0], q_start, atol=1e-12)
    if reached:
        assert np.linalg.norm(path[-1] - q_goal) < D(2.0)
    assert np.all(path >= robot.q_min - 1e-12) and np.all(path <= robot.q_max + 1e-12)
    cm = CollisionModel(robot, scene)
    dense = dense_samples(path, 0.002)  # tests/independent.py, not the module's densify
    d = np.array([cm.min_distance(q) for q in dense])
    assert d.min() > margin, f"contact at {np.degrees(dense[np.argmin(d)])}"


# -- the thesis's experiments, as the thesis met them --------------------------------------------


def test_thesis_free_path_in_about_215_steps(robot):
    r = plan(robot, None, *FREE_44, method="thesis")
    assert r.success and 200 <= r.iterations <= 230  # thesis: 215 (here 212)
    np.testing.assert_allclose(np.diff(r.path, axis=0).__abs__().sum(axis=1).max() > 0, True)
    steps = np.linalg.norm(np.diff(r.path, axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.01, atol=1e-9)  # constant normalised step alpha = 0.01


def test_thesis_obstacle_avoided_but_stuck(robot):
    r = plan(robot, thesis_scene(OBSTACLE), *FREE_44, method="thesis")
    assert r.status is Status.LOCAL_MINIMUM and r.iterations == 3000
    assert r.extras["path_check_ok"]  # avoided, in the thesis's own model (20 mm tubes)


def test_thesis_moved_obstacle_reached(robot):
    r = plan(robot, thesis_scene(OBSTACLE_MOVED), *FREE_44, method="thesis")
    assert r.success and 640 <= r.iterations <= 720  # thesis: 681 (here 671)


@pytest.mark.parametrize("query", [PATH_A, PATH_B], ids=["path A", "path B"])
def test_thesis_base_settles_180_degrees_off(robot, query):
    r = plan(robot, None, *query, method="thesis")
    assert r.status is Status.LOCAL_MINIMUM
    base_error = np.degrees(abs(r.path[-1][0] - query[1][0]))
    assert base_error == pytest.approx(180.0, abs=3.0)


def test_thesis_wolfe_changes_the_step_and_cuts_iterations(robot):
    const = plan(robot, None, *FREE_44, method="thesis")
    wolfe = plan(robot, None, *FREE_44, method="thesis-wolfe")
    assert wolfe.success and wolfe.iterations * 5 < const.iterations
    alphas = wolfe.extras["alphas"]
    assert len(set(np.round(alphas, 9))) > 2 and wolfe.extras["wolfe_converged"] >= 1


def test_thesis_walk_is_seeded_and_does_not_escape(robot):
    # path B: U oscillates in the minimum, so the thesis's "U rose three times" triggers walks
    a = plan(robot, None, *PATH_B, method="thesis-walk", seed=3)
    b = plan(robot, None, *PATH_B, method="thesis-walk", seed=3)
    c = plan(robot, None, *PATH_B, method="thesis-walk", seed=4)
    assert a.status is Status.LOCAL_MINIMUM  # as in the thesis: the walk does not get it out
    np.testing.assert_array_equal(a.path, b.path)
    assert a.extras["walks"] and (len(a.path) != len(c.path) or not np.array_equal(a.path, c.path))


# -- the project's potential field ---------------------------------------------------------------


@pytest.mark.parametrize(
    "name, scene, query",
    [
        ("4.4 free", None, FREE_44),
        ("4.4 moved obstacle", thesis_scene(OBSTACLE_MOVED), FREE_44),
        ("path A", None, PATH_A),
        ("path B", None, PATH_B),
        ("wrist only", None, (D([100, 120, 90, 10]), D([100, 120, 90, 300]))),
    ],
)
def test_pf_solves_what_the_thesis_could_not(robot, name, scene, query):
    r = plan(robot, scene, *query, method="pf")
    assert r.success, r.message
    assert_valid_path(robot, scene or Scene(), r, *query)
    np.testing.assert_allclose(r.path[-1], query[1], atol=1e-12)  # ends exactly on the goal


def test_pf_gain_sets_of_test_4_1(robot):
    for gains in [(1, 1, 1, 1), (10, 1, 1, 1), (1, 10, 1, 1), (1, 1, 10, 1), (1, 1, 1, 10)]:
        for query in (PATH_A, PATH_B):
            r = plan(robot, None, *query, method="pf", options={"joint_weights": tuple(float(g) for g in gains)})
            assert r.success, (gains, r.message)


def test_pf_reports_a_trap_as_a_local_minimum(robot):
    r = plan(robot, thesis_scene(OBSTACLE), *FREE_44, method="pf")
    assert r.status is Status.LOCAL_MINIMUM and not r.success
    assert_valid_path(robot, thesis_scene(OBSTACLE), r, *FREE_44, reached=False)


def test_pf_same_seed_same_path(robot):
    scene = thesis_scene(OBSTACLE_MOVED)
    a = plan(robot, scene, *FREE_44, method="pf", seed=1)
    b = plan(robot, scene, *FREE_44, method="pf", seed=1)
    np.testing.assert_array_equal(a.path, b.path)


# -- plan(): input and output checks -------------------------------------------------------------


def test_bad_input_raises_clearly(robot):
    with pytest.raises(ConfigurationError, match="q_start must have 4 values"):
        plan(robot, None, [0.1, 0.2], FREE_44[1], method="pf")
    with pytest.raises(ConfigurationError, match="q_goal has non-finite"):
        plan(robot, None, FREE_44[0], [0.1, np.inf, 0.2, 0.0], method="pf")
    with pytest.raises(ConfigurationError, match="q_goal outside the joint limits: elbow"):
        plan(robot, None, FREE_44[0], D([5, 195, 250, 0]), method="pf")
    with pytest.raises(PlanningError, match="unknown method 'rrt'; methods are: thesis"):
        plan(robot, None, *FREE_44, method="rrt")
    with pytest.raises(PlanningError, match="unknown option 'gain' for PFOptions; options are: "):
        plan(robot, None, *FREE_44, method="pf", options={"gain": 2})
    with pytest.raises(ValueError, match="d0_self"):
        plan(robot, None, *FREE_44, method="pf", options={"d0_self": 0.0})


def test_start_or_goal_in_collision(robot):
    folded = np.zeros(4)  # the arm on its mounting tube
    with pytest.raises(PlanningError, match="the start configuration is in collision: .* touches"):
        plan(robot, None, folded, FREE_44[1], method="pf")
    r = plan(robot, None, FREE_44[0], folded, method="pf", on_invalid="status")
    assert r.status is Status.INVALID_GOAL and not r.success


def test_a_colliding_path_is_never_a_success(robot, monkeypatch):
    """A planner that claims success along a straight line through an obstacle is caught."""

    def straight(problem, options, rng):
        path = np.linspace(problem.q_start, problem.q_goal, 20)
        return PlanResult(Status.SUCCESS, path, 20, 0.0, "straight")

    import types, sys

    mod = types.ModuleType("straight_planner")
    mod.plan = straight
    monkeypatch.setitem(sys.modules, "straight_planner", mod)
    monkeypatch.setitem(planning.PLANNERS, "straight", "straight_planner:plan")
    r = plan(robot, thesis_scene(OBSTACLE), *FREE_44, method="straight")
    assert r.status is Status.INVALID_PATH and "dense check" in r.message
    free = plan(robot, None, *FREE_44, method="straight")
    assert free.success  # the same planner in free space passes the check


def test_plan_json(robot):
    r = plan(robot, None, *FREE_44, method="pf")
    j = r.to_json()
    assert j["status"] == "success" and j["success"] is True and j["iterations"] == r.iterations
    assert np.array(j["path"]).shape == r.path.shape and j["time_s"] >= 0


def test_auto_gives_its_potential_trace_when_it_is_read(robot):
    """``auto`` hands PlanResult a function for the potential along its smoothed path, evaluated on
    first access and kept: the values are the descent's field at each path point (a field built
    here with auto's own options), a second read returns the same array, and an array or None
    given to PlanResult stay what they are."""
    from alpha5_planner.fields.potential import pf_field
    from alpha5_planner.planners.auto import AutoOptions
    from alpha5_planner.planning import PlanResult, Status
    from alpha5_planner.scene import thesis_scene

    scene = thesis_scene((0.0, -0.02, 0.293))
    a, b = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([5.0, 195.0, 66.0, 0.0])
    r = plan(robot, scene, a, b, method="auto", seed=0)
    assert callable(r.__dict__["_potential"])  # not evaluated by planning
    assert callable(r.replace(message="copied").__dict__["_potential"])  # nor by a copy
    U = r.potential
    assert U.shape == (len(r.path),) and r.potential is U and not callable(r.__dict__["_potential"])
    field = pf_field(robot, scene, b, AutoOptions().pf)
    np.testing.assert_allclose(U, [field.value(q) for q in r.path], rtol=1e-12, atol=1e-12)
    given = np.arange(3.0)
    assert PlanResult(Status.SUCCESS, r.path[:3], 0, 0.0, "x", potential=given).potential is given
    assert PlanResult(Status.SUCCESS, r.path[:3], 0, 0.0, "x").potential is None
