"""Coal distances through the collision model, against closed forms; pairs; moving obstacles."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from alpha5_planner.collision import CollisionModel, densify, REACH_BOUND
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.robot import ALWAYS_TOUCHING_PAIRS, NEVER_CLOSE_PAIRS
from alpha5_planner.scene import Obstacle, Scene

Q = np.radians([60.0, 100.0, 60.0, 20.0])


def _one_shape_arm(robot, shape, joint=4, placement=None):
    gm = pin.GeometryModel()
    frame = robot.model.getFrameId("wrist_link")
    gm.addGeometryObject(pin.GeometryObject("probe", joint, frame, placement or pin.SE3.Identity(), shape))
    return gm


def _segment_point_distance(a, b, p):
    t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(a + t * (b - a) - p)


def test_sphere_capsule_closed_form(robot, rng):
    """A capsule on the wrist body against a sphere: |centre - segment| - r1 - r2."""
    r_cap, half = 0.02, 0.05
    arm = _one_shape_arm(robot, coal.Capsule(r_cap, 2 * half), placement=pin.SE3(np.eye(3), np.array([0, 0, -0.08])))
    kin = Kinematics(robot)
    for _ in range(20):
        q = robot.random_q(rng)
        centre = rng.uniform(-0.3, 0.3, 3)
        scene = Scene([Obstacle.sphere("s", centre, 0.03)])
        D = CollisionModel(robot, scene, arm_geometry=arm).distances(q)
        M = kin.update(q).joint_placement(4)
        a, b = M.act(np.array([0, 0, -0.08 - half])), M.act(np.array([0, 0, -0.08 + half]))
        expected = _segment_point_distance(a, b, centre) - r_cap - 0.03
        assert D.distance[0] == pytest.approx(expected, abs=1e-6)
        if expected > 0:  # witness points on both surfaces, along the common normal
            assert np.linalg.norm(D.point_other[0] - centre) == pytest.approx(0.03, abs=1e-6)
            assert np.linalg.norm(D.point_arm[0] - D.point_other[0]) == pytest.approx(expected, abs=1e-6)


def test_box_point_closed_form(robot, rng):
    """A point fixed on the arm (zero-radius sphere) against a rotated box."""
    arm = _one_shape_arm(robot, coal.Sphere(0.0), placement=pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.2])))
    kin = Kinematics(robot)
    for _ in range(20):
        q = robot.random_q(rng)
        centre, size, rpy = rng.uniform(-0.3, 0.3, 3), rng.uniform(0.02, 0.2, 3), rng.uniform(-np.pi, np.pi, 3)
        box = Obstacle.box("b", centre, size, rpy=rpy)
        D = CollisionModel(robot, Scene([box]), arm_geometry=arm).distances(q)
        p = kin.update(q).joint_placement(4).act(np.array([0.0, 0.0, -0.2]))
        local = box.rotation.T @ (p - centre)
        outside = np.maximum(np.abs(local) - size / 2, 0.0)
        expected = np.linalg.norm(outside) if outside.any() else -np.min(size / 2 - np.abs(local))
        assert D.distance[0] == pytest.approx(expected, abs=1e-6)


def test_halfspace_floor_closed_form(robot, rng):
    """The real arm against a floor: the lowest capsule point (or box corner) minus the floor height."""
    cm = CollisionModel(robot, Scene([Obstacle.floor(-0.12)]), self_collision=False)
    for _ in range(20):
        q = robot.random_q(rng)
        D = cm.distances(q)
        lows = []
        for g, M in zip(cm.geom_model.geometryObjects[: cm.n_arm], cm.geom_data.oMg[: cm.n_arm]):
            shape = g.geometry
            if isinstance(shape, coal.Capsule):
                ends = [M.act(np.array([0, 0, s * shape.halfLength])) for s in (-1, 1)]
                lows.append(min(e[2] for e in ends) - shape.radius)
            else:
                corners = [M.act(shape.halfSide * np.array(s)) for s in np.ndindex(2, 2, 2)]
                corners = [M.act(shape.halfSide * (2 * np.array(s) - 1)) for s in np.ndindex(2, 2, 2)]
                lows.append(min(c[2] for c in corners))
        np.testing.assert_allclose(D.distance, np.array(lows) + 0.12, atol=1e-6)


def test_moving_an_obstacle_needs_no_rebuild(robot):
    scene = Scene([Obstacle.sphere("fish", (0.3, 0.0, 0.3), 0.03)])
    cm = CollisionModel(robot, scene)
    before = cm.distances(Q)
    geom_model = cm.geom_model
    scene.move("fish", (0.4, 0.1, 0.3))
    after = cm.distances(Q)
    assert cm.geom_model is geom_model
    k = [i for i, p in enumerate(cm.pairs) if p.kind == "obstacle"]
    assert np.all(after.distance[k] != before.distance[k])
    np.testing.assert_allclose(CollisionModel(robot, scene).distances(Q).distance, after.distance, atol=1e-6)  # GJK tolerance


def test_moving_obstacles_follow_their_velocity(robot):
    scene = Scene([Obstacle.sphere("fish", (0.3, 0.0, 0.3), 0.03, velocity=[-0.1, 0.0, 0.0], until=2.0)])
    scene.set_time(1.0)
    np.testing.assert_allclose(scene.pose("fish")[0], [0.2, 0.0, 0.3])
    scene.set_time(5.0)
    np.testing.assert_allclose(scene.pose("fish")[0], [0.1, 0.0, 0.3])


def test_pairs_arm_first_and_no_adjacent_self_pairs(robot):
    cm = CollisionModel(robot, Scene([Obstacle.point("p", (0.3, 0, 0.3))]))
    names = {g.name for g in robot.collision_model.geometryObjects}
    for p in cm.pairs:
        assert p.arm < cm.n_arm and p.arm_name in names
        if p.kind == "self":
            assert p.arm_joint != p.other_joint and abs(p.arm_joint - p.other_joint) >= 2 or {p.arm_name, p.other_name} & {"mount_tube"}
    pairs = {frozenset((p.arm_name, p.other_name)) for p in cm.pairs if p.kind == "self"}
    assert frozenset(("mount_tube", "upper_arm_long")) in pairs
    assert frozenset(("turret", "upper_arm_long")) not in pairs  # adjacent bodies


def test_left_out_self_pairs_really_never_matter(robot, rng):
    """Pairs left out as 'never close' stay > 60 mm apart; the 'always touching' pair always touches."""
    objs = {g.name: i for i, g in enumerate(robot.collision_model.geometryObjects)}
    gm = robot.collision_model.copy()
    for a, b in NEVER_CLOSE_PAIRS + ALWAYS_TOUCHING_PAIRS:
        gm.addCollisionPair(pin.CollisionPair(objs[a], objs[b]))
    gd = pin.GeometryData(gm)
    data = robot.model.createData()
    n_never = len(NEVER_CLOSE_PAIRS)
    for q in robot.random_q(rng, 3000):
        pin.computeDistances(robot.model, data, gm, gd, q)
        d = np.array([r.min_distance for r in gd.distanceResults])
        assert d[:n_never].min() > 0.06
        assert d[n_never:].max() < 0.0


def test_thesis_configurations_are_collision_free(robot):
    cm = CollisionModel(robot)
    for q in [(5, 90, 125, 0), (5, 195, 66, 0), (60, 100, 60, 0), (220, 110, 115, 0), (150, 90, 80, 0), (10, 190, 100, 0)]:
        assert not cm.in_collision(np.radians(q)), q
    assert cm.in_collision(np.zeros(4))  # folded onto the mounting tube


def test_densify_bounds_point_motion(robot, rng):
    kin = Kinematics(robot)
    path = robot.random_q(rng, 3)
    dense = densify(path, 0.002)
    assert np.allclose(dense[0], path[0]) and np.allclose(dense[-1], path[-1])
    assert np.abs(np.diff(dense, axis=0)).sum(axis=1).max() * REACH_BOUND <= 0.002 + 1e-12
    tip = np.array([kin.update(q).frame_position("jaw_tip") for q in dense[::7]])
    assert np.linalg.norm(np.diff(tip, axis=0), axis=1).max() <= 7 * 0.002 + 1e-9


def test_check_path_finds_a_collision(robot):
    a, b = np.radians([150, 150, 60, 0]), np.radians([250, 150, 60, 0])
    ball = Kinematics(robot).update((a + b) / 2).frame_position("jaw_tip")  # in the way, half-way
    cm = CollisionModel(robot, Scene([Obstacle.sphere("ball", ball, 0.01)]))
    assert not cm.in_collision(a) and not cm.in_collision(b)
    assert cm.check_path([a, a]).ok
    res = cm.check_path([a, b])
    assert not res.ok and res.reason == "collision" and cm.in_collision(res.first_invalid)
    assert not cm.check_path([a, np.radians([150, 150, 60, 340])]).ok  # leaves the wrist limit


def test_boolean_collision_query_agrees_with_distances(robot, rng):
    scene = Scene([Obstacle.sphere("s", (0.25, 0, 0.25), 0.03), Obstacle.box("b", (0.1, 0.25, 0.1), (0.05, 0.05, 0.05))])
    cm = CollisionModel(robot, scene)
    for margin in (0.0, 0.004):
        for q in robot.random_q(rng, 400):
            assert cm.in_collision(q, margin) == (cm.min_distance(q) <= margin)


def test_self_margin_cap_applies_to_self_pairs_only(robot):
    q = np.radians([5, 90, 125, 0])  # upper arm folded over the mounting tube: 6.3 mm self clearance
    plain = CollisionModel(robot, Scene())
    capped = CollisionModel(robot, Scene(), self_margin_cap=0.002)
    assert plain.in_collision(q, 0.01) and not capped.in_collision(q, 0.01)
    assert not capped.check_path([q, q], margin=0.01).ok is False
    fish = Scene([Obstacle.point("fish", Kinematics(robot).update(q).frame_position("jaw_tip") + [0, 0, 0.03])])
    capped = CollisionModel(robot, fish, self_margin_cap=0.002)
    D = capped.distances(q)
    d_fish = D.distance[[i for i, p in enumerate(D.pairs) if p.kind == "obstacle"]].min()
    assert 0.007 < d_fish < 0.05
    # obstacles keep the full margin; the 6.3 mm self clearance is held to the 2 mm cap only
    assert capped.in_collision(q, d_fish + 0.001) and not capped.in_collision(q, d_fish - 0.001)
    for margin in (0.0, d_fish - 0.001, d_fish + 0.001):
        assert capped.check_path([q, q], margin=margin, distances=True).ok == (not capped.in_collision(q, margin))
