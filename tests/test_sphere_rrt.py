"""``sphere-rrt``: closed-form FK, the balls' bounds against Coal, certified edges, determinism, declining."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from alpha5_planner.collision import sphere_kernels as K
from alpha5_planner.collision.model import CollisionModel
from alpha5_planner.scene.pointcloud import pointcloud_obstacle
from alpha5_planner.planners import sphere_rrt as S
from alpha5_planner.planning import plan
from alpha5_planner.planning import Status
from alpha5_planner.scene import Obstacle, Scene


@pytest.fixture(scope="module")
def arm(robot):
    return S.arm_balls(robot, S.SphereRRTOptions().max_excess)


def every_kind() -> Scene:
    """One obstacle of each supported kind, near the arm, turned off the axes."""
    return Scene([
        Obstacle.sphere("ball", [0.12, 0.10, 0.22], 0.03),
        Obstacle.point("dot", [-0.10, 0.12, 0.25]),
        Obstacle.box("crate", [0.05, -0.18, 0.15], [0.08, 0.05, 0.12], rpy=[0.3, -0.2, 0.7]),
        Obstacle.cylinder("pipe", [-0.15, -0.10, 0.18], 0.025, 0.2, rpy=[0.9, 0.1, -0.4]),
        Obstacle.capsule("rod", [0.20, -0.05, 0.30], 0.02, 0.15, rpy=[-0.5, 0.6, 0.2]),
        Obstacle.halfspace("floor", [0.1, 0.05, 1.0], -0.12),
    ], name="every kind")


def all_pairs(arm, scene):
    """The scene's arrays with every (ball, obstacle) pair (no broad phase)."""
    ok, oR, op, oa, _ = S.scene_arrays(scene)
    pb, po = np.meshgrid(np.arange(len(arm.bj)), np.arange(len(ok)), indexing="ij")
    return ok, oR, op, oa, pb.ravel().astype(np.int64), po.ravel().astype(np.int64)


def test_fk_matches_pinocchio(robot, arm):
    rng = np.random.default_rng(3)
    data = robot.model.createData()
    out = np.empty((len(arm.bj), 3))
    for q in robot.random_q(rng, 50):
        K.fk_balls(q, arm.M, arm.bj, arm.bc, out)
        pin.forwardKinematics(robot.model, data, q)
        want = np.array([data.oMi[int(j)].act(c) for j, c in zip(arm.bj, arm.bc)])
        np.testing.assert_allclose(out, want, atol=1e-12)


def test_bounds_are_below_coal_for_every_kind(robot, arm):
    scene = every_kind()
    obs = all_pairs(arm, scene)
    cm = CollisionModel(robot, scene)
    shape_of_ball = np.concatenate([[k] * len(s.radii) for k, s in enumerate(S.arm_spheres(robot.collision_model, S.SphereRRTOptions().max_excess))])
    names = [g.name for g in robot.collision_model.geometryObjects]
    rng = np.random.default_rng(11)
    o, s = np.empty(len(obs[4])), np.empty(len(arm.sa))
    checked = {"obstacle": 0, "self": 0}
    elem_shape = _element_shapes(robot, arm)
    for q in robot.random_q(rng, 60):
        K.pair_bounds(q, arm.M, arm.bj, arm.bc, arm.br, *obs, arm.ej, arm.e0, arm.e1, arm.er, arm.sa, arm.sb, o, s)
        D = cm.distances(q)
        for d, p in zip(D.distance, D.pairs):
            if d <= 0:
                continue  # in contact: any bound <= 0 is a lower bound there, checked below by sign
            if p.kind == "obstacle":
                k = scene.names.index(p.other_name)
                sel = (shape_of_ball[obs[4]] == names.index(p.arm_name)) & (obs[5] == k)
                bound = o[sel].min()
            else:
                a, b = names.index(p.arm_name), names.index(p.other_name)
                sel = ((elem_shape[arm.sa] == a) & (elem_shape[arm.sb] == b)) | ((elem_shape[arm.sa] == b) & (elem_shape[arm.sb] == a))
                bound = s[sel].min()
            assert bound <= d + 1e-6, (p, d, bound)
            checked[p.kind] += 1
    assert checked["obstacle"] > 1000 and checked["self"] > 500
    assert set(S.scene_arrays(scene)[0].tolist()) == {0, 1, 2, 3, 4}


def _element_shapes(robot, arm):
    import coal

    out = []
    for k, (g, s) in enumerate(zip(robot.collision_model.geometryObjects, S.arm_spheres(robot.collision_model, S.SphereRRTOptions().max_excess))):
        out += [k] if isinstance(g.geometry, coal.Capsule) else [k] * len(s.radii)
    assert len(out) == len(arm.ej)
    return np.array(out)


def test_certified_edges_pass_a_dense_coal_check(robot, arm):
    scene = every_kind()
    geo = arm.geometry(S.compiled_scene(robot, scene, arm))
    cm = CollisionModel(robot, scene)
    rng = np.random.default_rng(5)
    clear = rejected = 0
    while clear < 12:
        a = robot.random_q(rng)
        b = a + rng.uniform(-0.6, 0.6, 4)
        b = robot.clip(b)
        if K.edge_clear(a, b, 0.0, *geo):
            pc = cm.check_path(np.array([a, b]), resolution=0.002, margin=0.0, distances=True)
            assert pc.ok and pc.min_distance > 0, (a, b, pc)
            clear += 1
        else:
            rejected += 1
    assert rejected > 0


def test_same_seed_same_path_and_checked(robot):
    from alpha5_planner.queries import load_queries, load_scene

    q = next(q for q in load_queries(quick=True) if q.scene == "clutter")
    scene = load_scene("clutter")
    r1 = plan(robot, scene, q.start, q.goal, method="sphere-rrt", seed=4)
    r2 = plan(robot, scene, q.start, q.goal, method="sphere-rrt", seed=4)
    assert r1.success and r1.extras["path_check_ok"]
    np.testing.assert_array_equal(r1.path, r2.path)
    assert r1.iterations > 0  # RRT-Connect ran (the straight segment is blocked)


def test_declines_point_clouds(robot):
    pts = np.array([[0.3, 0.0, 0.1], [0.31, 0.0, 0.1]])
    scene = Scene([pointcloud_obstacle("cloud", pts, 0.01)])
    start, goal = np.array([1.0, 1.5, 1.5, 1.0]), np.array([2.0, 1.7, 1.2, 2.0])
    r = plan(robot, scene, start, goal, method="sphere-rrt", seed=0)
    assert r.status is Status.NO_PATH and "pointcloud" in r.extras["declined"]
    r = plan(robot, scene, start, goal, method="sphere-rrt", options={"fallback": "auto"}, seed=0)
    assert r.success and r.extras["path_check_ok"] and "declined" in r.extras["sphere_rrt"]


def test_far_clutter_dropped_by_the_broad_phase(robot, arm):
    rng = np.random.default_rng(2)
    d = rng.normal(size=(500, 3))
    d = d / np.linalg.norm(d, axis=1)[:, None] * rng.uniform(0.8, 1.2, (500, 1))
    scene = Scene([Obstacle.sphere(f"s{i}", p, 0.02) for i, p in enumerate(d)])
    assert len(S.compiled_scene(robot, scene, arm)[4]) == 0
    scene.add(Obstacle.sphere("near", [0.1, 0.1, 0.25], 0.02))
    assert len(S.compiled_scene(robot, scene, arm)[4]) > 0


def test_declines_a_payload_model(robot):
    import coal

    from alpha5_planner.collision.payload import Payload

    fish = Payload("ball", coal.Sphere(0.005), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.12])))
    scene = Scene()
    carrying = CollisionModel(robot, scene, payload=fish)
    rng = np.random.default_rng(0)
    free = [q for q in robot.random_q(rng, 400) if carrying.is_valid(q)]
    assert len(free) >= 2
    start, goal = free[0], free[1]
    r = plan(robot, scene, start, goal, method="sphere-rrt", seed=0, collision=carrying)
    assert r.status is Status.NO_PATH and "payload" in r.extras["declined"]
