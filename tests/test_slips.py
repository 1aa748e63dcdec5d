"""Slips an independent mutation run found the suite did not catch (issue 29): each test here fails
with its slip applied and passes without (docs/testing.md lists them with the slip)."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.scene import Obstacle, Scene

Q0 = np.radians([5.0, 90.0, 125.0, 0.0])
Q1 = np.radians([5.0, 195.0, 66.0, 0.0])


# -- collision.model._graze_table: the second-order table follows moved obstacles -----------------
@pytest.mark.parametrize("kind", ["sphere", "box", "capsule"])
def test_a_path_through_a_moved_obstacle_fails_after_the_move(robot, scan, kind):
    # the grazing table holds each obstacle's pose; after scene.move a check must use the new one
    mid = Kinematics(robot).update((Q0 + Q1) / 2).frame_position("ee")
    far = mid + [0.0, 0.0, 2.0]
    make = {"sphere": lambda p: Obstacle.sphere("o", p, 0.02), "box": lambda p: Obstacle.box("o", p, [0.04, 0.04, 0.04]),
            "capsule": lambda p: Obstacle.capsule("o", p, 0.015, 0.05)}[kind]
    scene = Scene([make(far)])
    cm = CollisionModel(robot, scene)
    assert cm.check_path([Q0, Q1]).ok  # the table is built with the obstacle far away
    scene.move("o", mid)
    assert not cm.check_path([Q0, Q1]).ok  # the path now goes through it
    assert not CollisionModel(robot, scene).check_path([Q0, Q1]).ok  # as a fresh model says
    scene.move("o", far)
    assert cm.check_path([Q0, Q1]).ok


def test_a_sphere_moved_a_few_millimetres_into_the_path_is_seen(robot, scan):
    # the case a stale table passed: the sphere 10 mm clear of the path when the table is built,
    # then moved 12 mm towards it (0.16 mm into the arm on the path)
    before, after = [0.0994396307983217, 0.003598053263494933, 0.38152951675364455], \
        [0.09095434942408313, 0.003598053263494933, 0.373044235379406]
    scene = Scene([Obstacle.sphere("o", before, 0.02)])
    cm = CollisionModel(robot, scene)
    assert cm.check_path([Q0, Q1]).ok
    scene.move("o", after)
    assert CollisionModel(robot, scene).check_path([Q0, Q1], distances=True).min_distance < 0
    assert not cm.check_path([Q0, Q1]).ok
