"""Straight-line motion (the tip within 2 mm of the line, dense collision check, a status when it
cannot be followed) and a payload carried in the jaws (checked against the scene and the arm)."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from alpha5_planner.task.cartesian import LineStatus, _line_distance, approach_line, cartesian_path
from alpha5_planner.collision import CollisionModel, densify
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.collision.payload import Payload, PayloadCollisionModel, fish_capsule
from alpha5_planner.scene import Obstacle, Scene

Q = np.radians([120.0, 60.0, 80.0, 40.0])


def test_approach_line_is_followed_within_2mm(robot):
    cm = CollisionModel(robot)
    kin = Kinematics(robot)
    for q in (Q, np.radians([30.0, 100.0, 120.0, 200.0])):
        at, back = approach_line(robot, q, 0.05)
        x = kin.update(q).frame_pose("jaw_tip").rotation[:, 0]
        assert np.allclose(at - back, 0.05 * x)  # back along the jaws' own axis
        res = cartesian_path(robot, cm, q, back)
        assert res.success, res.message
        # independently: the tip along the whole joint path, finely
        tips = np.array([kin.update(p).frame_position("jaw_tip") for p in densify(res.path, 0.0005)])
        assert _line_distance(tips, at, back).max() <= 0.002
        assert np.linalg.norm(tips[-1] - back) < 1e-4
        assert CollisionModel(robot).check_path(res.path, distances=True).ok


def test_line_out_of_reach_gets_a_status(robot):
    res = cartesian_path(robot, None, Q, [0.7, 0.0, 0.0])
    assert not res.success and res.status in (LineStatus.UNREACHABLE, LineStatus.LIMITS)
    assert len(res.path) >= 1 and np.allclose(res.path[0], Q)


def test_line_into_an_obstacle_is_refused(robot):
    at, back = approach_line(robot, Q, -0.06)  # forward 6 cm
    mid = (at + back) / 2
    scene = Scene([Obstacle.sphere("blocker", mid + np.array([0.0, 0.0, 0.0]), 0.01)])
    res = cartesian_path(robot, CollisionModel(robot, scene), Q, back)
    assert res.status is LineStatus.COLLISION
    free = cartesian_path(robot, CollisionModel(robot), Q, back)
    assert free.success


def _fish_payload(robot, q, offset=(0.0, 0.0, 0.0)):
    kin = Kinematics(robot).update(q)
    T = kin.frame_pose("jaw_tip")
    pose = pin.SE3(T.rotation @ pin.utils.rotate("x", np.pi / 2), T.translation + T.rotation @ np.asarray(offset))
    return Payload.grasped(robot, q, "fish", fish_capsule(0.01, 0.12), pose), pose


def test_payload_moves_with_the_jaws_and_is_measured_like_an_obstacle(robot, rng):
    payload, _ = _fish_payload(robot, Q)
    sphere = Obstacle.sphere("ball", [0.2, 0.1, 0.1], 0.03)
    cm = PayloadCollisionModel(robot, Scene([sphere]), payload)
    rows = [k for k, p in enumerate(cm.pairs) if p.arm_name == "payload:fish" and p.other_name == "ball"]
    assert len(rows) == 1
    for q in robot.random_q(rng, 5):
        D = cm.distances(q)
        # independently: the capsule where the jaws hold it, against the ball, by Coal directly
        T = payload.world_pose(robot, q)
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        d = coal.distance(payload.geometry, coal.Transform3s(T.rotation, T.translation), coal.Sphere(0.03),
                          coal.Transform3s(np.eye(3), np.array([0.2, 0.1, 0.1])), req, res)
        assert abs(D.distance[rows[0]] - d) < 1e-6
        # the payload keeps its pose relative to the jaw tip frame
        rel = Kinematics(robot).update(q).frame_pose("jaw_tip").actInv(T)
        rel0 = Kinematics(robot).update(Q).frame_pose("jaw_tip").actInv(payload.world_pose(robot, Q))
        assert np.allclose(rel.homogeneous, rel0.homogeneous, atol=1e-9)


def test_payload_pairs_with_the_arm_except_the_jaws(robot):
    payload, _ = _fish_payload(robot, Q)
    cm = PayloadCollisionModel(robot, Scene([Obstacle.floor(-0.2)]), payload)
    names = {p.other_name for p in cm.pairs if p.arm_name == "payload:fish"}
    assert "floor" in names and {"mount_tube", "turret", "upper_arm_long", "elbow_housing"} <= names
    assert not names & {"jaw_fixed", "jaw_moving", "forearm"}  # held by / rigid with the jaws


def test_a_payload_through_the_arm_is_a_collision(robot):
    # a long capsule along the forearm, back through the elbow housing
    kin = Kinematics(robot).update(Q)
    T = kin.frame_pose("jaw_tip")
    pose = pin.SE3(T.rotation @ pin.utils.rotate("y", np.pi / 2), T.translation - 0.15 * T.rotation[:, 0])
    payload = Payload.grasped(robot, Q, "rod", coal.Capsule(0.01, 0.25), pose)
    cm = PayloadCollisionModel(robot, Scene(), payload)
    D = cm.distances(Q)
    k = int(np.argmin(D.distance))
    assert D.distance[k] < 0 and D.pairs[k].arm_name == "payload:rod"
    assert CollisionModel(robot).min_distance(Q) > 0  # the arm alone is clear


# -- the payload is an argument of the collision model ------------------------------------------

def _per_pair(cm, n):
    """The model's attributes with one entry per pair of a model of ``n`` pairs (arrays, lists, tuples)."""
    return {k for k, v in vars(cm).items() if isinstance(v, (np.ndarray, list, tuple)) and len(v) == n}


def test_the_payload_is_an_argument_and_every_per_pair_state_covers_its_pairs(robot):
    """``payload=`` adds its pairs before anything is built from the pairs, so no per-pair state
    (present, or one the model gains later: every attribute with one entry per pair of the
    model without the payload is looked at) can be left at the arm's own pairs."""
    payload, _ = _fish_payload(robot, Q)
    scene = Scene([Obstacle.floor(-0.2), Obstacle.sphere("ball", [0.2, 0.1, 0.1], 0.03)])
    bare, cm = CollisionModel(robot, scene), CollisionModel(robot, scene, payload=payload)
    old = PayloadCollisionModel(robot, scene, payload)
    assert type(cm) is CollisionModel and type(old) is CollisionModel  # the factory is no subclass
    n0, n = len(bare.pairs), len(cm.pairs)
    assert n == n0 + 2 + 6 and cm.pairs[:n0] == bare.pairs  # ball, floor; the six shapes off the jaws' joint
    assert cm.payload is payload and cm.geom_model.geometryObjects[cm.payload_geom].name == "payload:fish"
    assert bare.payload is None and bare.payload_geom is None
    for model in (cm, old):
        model.distances(Q), model.lever_bounds(), model.pair_margins(0.01)  # the lazily built state too
        model.check_path(np.array([Q, Q + 0.05]))
        stale = {k for k in _per_pair(bare, n0) if len(getattr(model, k)) != n}
        assert not stale, f"per-pair state left at the arm's pairs: {sorted(stale)}"
        assert len(model.geom_data.distanceResults) == len(model.geom_model.collisionPairs) == n
    for q in robot.random_q(np.random.default_rng(3), 4):
        np.testing.assert_array_equal(cm.distances(q).distance, old.distances(q).distance)
        np.testing.assert_allclose(cm.distances(q).distance[:n0], bare.distances(q).distance, rtol=0, atol=1e-6)  # GJK warm starts differ


def test_a_payload_on_another_frame_pairs_with_the_jaws_and_culling_is_refused_with_it(robot):
    kin = Kinematics(robot).update(Q)
    payload = Payload.grasped(robot, Q, "tag", coal.Sphere(0.01), kin.frame_pose("elbow"), frame="elbow")
    cm = CollisionModel(robot, Scene(), payload=payload)
    names = {p.other_name for p in cm.pairs if p.arm_name == "payload:tag"}
    assert {"jaw_fixed", "jaw_moving", "forearm"} <= names and "elbow_housing" not in names
    assert np.allclose(payload.world_pose(robot, Q).translation, kin.frame_pose("elbow").translation)
    import pytest

    with pytest.raises(ValueError, match="payload or cull_beyond"):
        CollisionModel(robot, Scene(), payload=payload, cull_beyond=0.1)
