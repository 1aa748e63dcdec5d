"""Position goals: random reachable positions resolve to joint goals within tolerance; unreachable
ones get the right reason; plan() accepts them."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import ConfigurationError
from alpha5_planner.task.goals import GoalStatus, PositionGoal, axis_ik, grip_point, resolve_goal
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.planning import Status, plan
from alpha5_planner.scene import Obstacle, Scene

FLOOR = Scene([Obstacle.floor(-0.12)], name="floor")


def test_axis_ik_is_exact_for_the_jaw_tip(robot, rng):
    kin = Kinematics(robot)
    for q in robot.random_q(rng, 30):
        p = kin.update(q).frame_position("jaw_tip")
        sols = axis_ik(p, P.FOREARM_JAW_TIP, robot)
        errs = [np.linalg.norm(kin.update(s).frame_position("jaw_tip") - p) for _b, s, _in in sols]
        assert min(errs) < 1e-5  # the URDF agrees with the datasheet to microns here


def test_random_reachable_positions_resolve_within_tolerance(robot, rng):
    kin = Kinematics(robot)
    cm = CollisionModel(robot, FLOOR)
    check = CollisionModel(robot, FLOOR)  # a second model: the verdict is not the resolver's bookkeeping
    resolved = 0
    for q in robot.random_q(rng, 40):
        if check.min_distance(q) <= 0:
            continue
        p = kin.update(q).frame_position("jaw_tip")
        res = resolve_goal(robot, PositionGoal(p, tolerance=0.002), cm)
        assert res.status is GoalStatus.REACHABLE, res.message  # q itself is a valid solution
        for g in res.goals:
            assert np.linalg.norm(kin.update(g.q).frame_position("jaw_tip") - p) <= 0.002
            assert robot.within_limits(g.q)
            assert check.min_distance(g.q) > 0
        resolved += 1
    assert resolved >= 15


def test_off_axis_point_and_wrist(robot, rng):
    kin = Kinematics(robot)
    q = np.radians([120.0, 60.0, 80.0, 40.0])
    pt = grip_point(P.JAW_MAX)
    p = kin.update(q).frame_pose("jaw_tip").act(pt)
    res = resolve_goal(robot, PositionGoal(p, point=pt, wrist=1.0))
    assert res.success
    for g in res.goals:
        assert g.q[3] == pytest.approx(1.0)
        assert np.linalg.norm(kin.update(g.q).frame_pose("jaw_tip").act(pt) - p) < 0.002


def test_jaw_axis_and_across_turn_the_jaws(robot):
    kin = Kinematics(robot)
    p = kin.update(np.radians([120.0, 60.0, 80.0, 40.0])).frame_position("jaw_tip")
    want = np.array([0.0, 0.0, 1.0])
    res = resolve_goal(robot, PositionGoal(p, jaw_axis=want))
    assert res.success
    for g in res.goals:
        R = kin.update(g.q).frame_pose("jaw_tip").rotation
        x, y = R[:, 0], R[:, 1]
        t = want - want @ x * x
        assert abs(abs(y @ t / np.linalg.norm(t)) - 1.0) < 1e-4  # the opening axis is the projected direction
    f = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    res = resolve_goal(robot, PositionGoal(p, across=f))
    for g in res.goals:
        y = kin.update(g.q).frame_pose("jaw_tip").rotation[:, 1]
        assert abs(y @ f) < 1e-4  # the jaws close across the direction


def test_out_of_reach_reason(robot):
    res = resolve_goal(robot, PositionGoal([0.7, 0.0, 0.0]))
    assert res.status is GoalStatus.OUT_OF_REACH and not res.goals
    assert res.best_error > 0.2  # the arm reaches about 0.42 m from the shoulder
    assert "out of reach" in res.message


def test_outside_limits_reason(robot, rng):
    # points whose branch triangles close but every analytic solution is outside the limits
    hits = 0
    for _ in range(400):
        p = rng.uniform([-0.4, -0.4, -0.3], [0.4, 0.4, 0.45])
        sols = axis_ik(p, P.FOREARM_JAW_TIP, robot)
        if not sols or any(ins for _b, _q, ins in sols):
            continue
        res = resolve_goal(robot, PositionGoal(p, tolerance=0.001), CollisionModel(robot))
        if res.success:  # the numerical search found a solution the analytic branches missed: it must be right
            g = res.best
            assert np.linalg.norm(Kinematics(robot).update(g.q).frame_position("jaw_tip") - p) <= 0.001
            continue
        assert res.status is GoalStatus.OUTSIDE_LIMITS, res.message
        hits += 1
        if hits >= 3:
            break
    assert hits >= 3


def test_in_collision_reason(robot):
    # 5 mm above the tank floor, where the jaw tip is inside the arm's reach: the fingers are in the floor
    p = np.array([0.0, 0.36, -0.115])
    res = resolve_goal(robot, PositionGoal(p, tolerance=0.001), CollisionModel(robot, FLOOR))
    assert res.status is GoalStatus.IN_COLLISION, res.message
    free = resolve_goal(robot, PositionGoal(p, tolerance=0.001), CollisionModel(robot))  # no floor: reachable
    assert free.success
    check = CollisionModel(robot, FLOOR)
    assert all(check.min_distance(g.q) <= 0 for g in free.goals)


def test_bad_goals_raise(robot):
    with pytest.raises(ConfigurationError):
        PositionGoal([0.1, 0.2])
    with pytest.raises(ConfigurationError):
        PositionGoal([0.1, 0.2, 0.3], tolerance=-1)
    with pytest.raises(ConfigurationError):
        PositionGoal([0.1, 0.2, 0.3], wrist=0.1, across=[1, 0, 0])


def test_plan_to_a_position_goal(robot):
    scene = Scene.from_toml("examples/tank.toml")
    q0 = np.radians([5.0, 90.0, 125.0, 0.0])
    target = Kinematics(robot).update(np.radians([60.0, 120.0, 90.0, 10.0])).frame_position("jaw_tip")
    r = plan(robot, scene, q0, PositionGoal(target), seed=0)
    assert r.success, r.message
    assert np.linalg.norm(Kinematics(robot).update(r.path[-1]).frame_position("jaw_tip") - target) < 0.002 + 1e-3
    assert r.extras["goal_status"] is GoalStatus.REACHABLE
    bad = plan(robot, scene, q0, PositionGoal([0.8, 0.0, 0.0]), on_invalid="status")
    assert bad.status is Status.INVALID_GOAL and bad.extras["goal_status"] is GoalStatus.OUT_OF_REACH
