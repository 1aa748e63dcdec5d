"""Point-cloud obstacles: a box sampled as a cloud gives the same clearances as the box (within
the resolution); the arm's own points are removed; the files are read."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import SceneError
from alpha5_planner.planning import plan
from alpha5_planner.scene.pointcloud import arm_distance, pointcloud_obstacle, read_points
from alpha5_planner.scene import Obstacle, Scene

RES = 0.01
CENTRE, SIZE = np.array([0.05, -0.2, 0.2]), np.array([0.08, 0.08, 0.16])
Q0 = np.radians([5.0, 90.0, 125.0, 0.0])
Q1 = np.radians([120.0, 150.0, 80.0, 0.0])


def box_surface(n_per_face=2500, rng=None):
    rng = rng or np.random.default_rng(0)
    h = SIZE / 2
    pts = []
    for axis in range(3):
        for sign in (-1, 1):
            p = rng.uniform(-h, h, (n_per_face, 3))
            p[:, axis] = sign * h[axis]
            pts.append(p)
    return np.vstack(pts) + CENTRE


def _scenes():
    box = Scene([Obstacle.box("box", CENTRE, SIZE)], name="box")
    cloud = Scene([pointcloud_obstacle("box", box_surface(), RES)], name="cloud")
    return box, cloud


def _clearance(robot, scene, path):
    return CollisionModel(robot, scene).check_path(path, resolution=0.002, distances=True).min_distance


def test_box_as_a_cloud_gives_the_box_clearances(robot):
    box, cloud = _scenes()
    cm_b, cm_c = CollisionModel(robot, box), CollisionModel(robot, cloud)
    rng = np.random.default_rng(1)
    for q in robot.random_q(rng, 40):  # distances agree within one voxel (diagonal)
        db, dc = cm_b.distances(q), cm_c.distances(q)
        ob = db.distance[[p.kind == "obstacle" for p in db.pairs]].min()
        oc = dc.distance[[p.kind == "obstacle" for p in dc.pairs]].min()
        if ob > 0:
            assert ob - np.sqrt(3) * RES - 1e-9 <= oc <= ob + 1e-9
    for scene in (box, cloud):  # a plan around either: its clearance to the other agrees within the resolution
        r = plan(robot, scene, Q0, Q1, seed=0)
        assert r.success, r.message
        cb, cc = _clearance(robot, box, r.path), _clearance(robot, cloud, r.path)
        assert cc <= cb + 1e-9 and cb - cc <= np.sqrt(3) * RES + 1e-9


def test_the_arms_own_points_are_removed(robot, tmp_path):
    rng = np.random.default_rng(2)
    # points on the arm's surface at Q0 (sampled around the arm, kept where the distance is ~0)
    cand = rng.uniform([-0.2, -0.1, -0.05], [0.15, 0.1, 0.45], (60000, 3))
    on_arm = cand[np.abs(arm_distance(robot, Q0, cand)) < 0.003]
    assert len(on_arm) > 200
    pts = np.vstack([box_surface(), on_arm])
    dirty = Scene([pointcloud_obstacle("scan", pts, RES)])
    assert CollisionModel(robot, dirty).min_distance(Q0) <= 0  # the arm's own points make the start "in collision"
    clean = Scene([pointcloud_obstacle("scan", pts, RES, robot=robot, q=Q0)])
    assert CollisionModel(robot, clean).min_distance(Q0) > 0
    assert clean.obstacle("scan").spec["_points_removed"] >= len(on_arm)
    # the box is still there: the same clearance at a configuration near it
    box = Scene([Obstacle.box("box", CENTRE, SIZE)])
    assert abs(CollisionModel(robot, clean).min_distance(Q1) - CollisionModel(robot, box).min_distance(Q1)) <= np.sqrt(3) * RES
    # from a scene file, with the configuration the scan was taken at
    np.save(tmp_path / "scan.npy", pts)
    (tmp_path / "s.toml").write_text(
        '[[obstacles]]\nname = "scan"\ntype = "pointcloud"\nfile = "scan.npy"\nresolution = 0.01\n'
        f"q = {Q0.tolist()}\n")
    s = Scene.from_toml(tmp_path / "s.toml")
    assert CollisionModel(robot, s).min_distance(Q0) > 0
    r = plan(robot, s, Q0, Q1, seed=0)
    assert r.success


def test_cloud_files(tmp_path):
    pts = np.random.default_rng(3).uniform(-1, 1, (50, 3))
    ply = tmp_path / "c.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 50\nproperty float x\nproperty float y\nproperty float z\n"
                   "property uchar red\nend_header\n" + "\n".join(f"{a} {b} {c} 7" for a, b, c in pts) + "\n")
    assert np.allclose(read_points(ply), pts)
    pcd = tmp_path / "c.pcd"
    pcd.write_text("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 50\nHEIGHT 1\n"
                   "POINTS 50\nDATA ascii\n" + "\n".join(f"{a} {b} {c}" for a, b, c in pts) + "\n")
    assert np.allclose(read_points(pcd), pts)
    bad = tmp_path / "b.ply"
    bad.write_text("ply\nformat binary_little_endian 1.0\nelement vertex 1\nend_header\n")
    with pytest.raises(SceneError, match="ASCII"):
        read_points(bad)
    with pytest.raises(SceneError, match="does not exist"):
        read_points(tmp_path / "nope.npy")
    np.save(tmp_path / "flat.npy", np.zeros((4, 2)))
    with pytest.raises(SceneError, match="N x 3"):
        read_points(tmp_path / "flat.npy")
    (tmp_path / "r.toml").write_text('[[obstacles]]\nname = "s"\ntype = "pointcloud"\nfile = "flat.npy"\n')
    with pytest.raises(SceneError, match="resolution"):
        Scene.from_toml(tmp_path / "r.toml")


def test_octree_witness_points_are_on_the_arm(robot):
    """Coal gives an octree's nearest point first; the collision model puts the arm's first."""
    _box, cloud = _scenes()
    cm = CollisionModel(robot, cloud)
    rng = np.random.default_rng(4)
    seen = 0
    for q in robot.random_q(rng, 60):
        D = cm.distances(q)
        for k, p in enumerate(D.pairs):
            if p.kind == "obstacle" and 0.006 < D.distance[k] < 0.1:
                # the arm's witness point is on the arm's surface, the other one a voxel's distance away
                # (Coal's octree witness points are only within a few mm of the surfaces: the test is
                # which one is the arm's)
                on_arm = arm_distance(robot, q, np.array([D.point_arm[k], D.point_other[k]]), shapes={p.arm_name})
                assert on_arm[0] < on_arm[1] - 0.002 and abs(on_arm[1] - D.distance[k]) < 0.01
                seen += 1
    assert seen > 20


def test_reactive_mode_around_a_cloud(tmp_path):
    import subprocess
    import sys

    np.save(tmp_path / "box.npy", box_surface())
    (tmp_path / "cloud.toml").write_text('[[obstacles]]\nname = "scan"\ntype = "pointcloud"\nfile = "box.npy"\n'
                                         f"resolution = 0.01\nq = {Q0.tolist()}\n")
    r = subprocess.run([sys.executable, "-m", "alpha5_planner", "react", "--start", *map(str, Q0), "--goal", *map(str, Q1),
                        "--scene", str(tmp_path / "cloud.toml"), "--simulate", "--record", str(tmp_path / "rec.csv"), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "reached" in r.stdout + r.stderr
