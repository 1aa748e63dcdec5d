"""How a planner's path is verified is typed (planning.Verification) and no planner can skip the check.

The planners here are registered in ``PLANNERS`` for the test; each returns the straight line
through the thesis's obstacle (which collides on the real arm) and claims success.
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import PlanningError
from alpha5_planner.params import LINK_RADIUS
from alpha5_planner.planning import PlanResult, Status, Verification, Verify, plan
from alpha5_planner.planning import core as planning
from alpha5_planner.scene import Scene, thesis_scene
from independent import path_clearance

START = np.radians([5.0, 90.0, 125.0, 0.0])
GOAL = np.radians([5.0, 195.0, 66.0, 0.0])


def _line(problem, **kw):
    return PlanResult(status=Status.SUCCESS, path=np.array([problem.q_start, problem.q_goal]), iterations=1, time_s=0.0,
                      method="x", **kw)


def planner_default(problem, options, rng):
    return _line(problem)


def planner_old_checker(problem, options, rng):
    # the untyped way that used to replace the final check: a model without the obstacle
    return _line(problem, extras={"_checker": CollisionModel(problem.robot, Scene()), "_check_margin": 0.0})


def planner_own_empty_model(problem, options, rng):
    # a declared model of its own is checked: here one without obstacles, so the path passes on it
    return _line(problem, verification=Verification.own_model(CollisionModel(problem.robot, Scene()), 0.0, "no obstacles"))


def planner_own_real_model(problem, options, rng):
    return _line(problem, verification=Verification.own_model(CollisionModel(problem.robot, problem.scene), 0.0))


def planner_untyped(problem, options, rng):
    return _line(problem, verification="independent")


def _run(robot, monkeypatch, name):
    monkeypatch.setitem(planning.PLANNERS, "x", f"{__name__}:{name}")
    return plan(robot, thesis_scene(), START, GOAL, method="x")


def test_the_default_is_the_independent_check_on_the_real_arm(robot, monkeypatch):
    assert path_clearance(robot, thesis_scene(), [START, GOAL]) < 0  # the line does collide
    r = _run(robot, monkeypatch, "planner_default")
    assert r.verification == Verification() and r.verification.kind is Verify.INDEPENDENT
    assert r.status is Status.INVALID_PATH and "failed the dense check" in r.message
    assert "real_arm_clear" not in r.extras


def test_a_planner_cannot_replace_the_check_through_its_extras(robot, monkeypatch):
    with pytest.raises(PlanningError, match="_check_margin, _checker.*Verification.own_model"):
        _run(robot, monkeypatch, "planner_old_checker")
    with pytest.raises(PlanningError, match="must be a planning.Verification"):
        _run(robot, monkeypatch, "planner_untyped")


def test_a_declared_own_model_is_checked_and_the_real_arm_is_still_measured(robot, monkeypatch):
    r = _run(robot, monkeypatch, "planner_own_real_model")
    assert r.verification.kind is Verify.OWN_MODEL and r.status is Status.INVALID_PATH
    r = _run(robot, monkeypatch, "planner_own_empty_model")
    # passes on the model it declared, visibly: the result says which model and that the real arm does not clear it
    assert r.status is Status.SUCCESS and r.verification.why == "no obstacles"
    assert r.extras["real_arm_clear"] is False and r.obstacle_clearance < 0


def test_a_verification_is_well_formed():
    cm = CollisionModel.__new__(CollisionModel)  # a model's check_path is all the check needs
    with pytest.raises(ValueError, match="needs the planner's world model"):
        Verification(Verify.OWN_MODEL)
    with pytest.raises(ValueError, match="takes no model"):
        Verification(Verify.INDEPENDENT, cm)
    with pytest.raises(ValueError, match="must be a Verify"):
        Verification("own model", cm)
    with pytest.raises(ValueError, match="margin"):
        Verification.own_model(cm, float("nan"))


def test_the_thesis_declares_its_own_world_model(robot):
    r = plan(robot, thesis_scene(), START, GOAL, method="thesis")
    v = r.verification
    assert v.kind is Verify.OWN_MODEL and v.margin == LINK_RADIUS and "thesis" in v.why
    assert v.model.geom_model_arm is not robot.collision_model and not v.model.self_collision  # segments, no self pairs
    assert isinstance(r.extras["real_arm_clear"], bool)
