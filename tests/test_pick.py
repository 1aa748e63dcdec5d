"""The pick task: a fish picked and dropped, checked independently; unreachable fish get their
reason; the command's contract (JSON, CSV, exit codes); scene files with [[fish]] and [drop]."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import coal
import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import ConfigurationError, SceneError
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.task import scene_fish
from alpha5_planner.task.pick import TASK_CSV_COLUMNS, Fish, PickStatus, TaskTrajectory, check_task, pick, robot_with_jaws
from alpha5_planner.task.pick_batch import random_floor_fish, run_batch
from alpha5_planner.task.reach import REACHABLE, grasp_reachable, reach_map, shifted_scene
from alpha5_planner.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
PIPES = ROOT / "examples" / "pick_pipes.toml"
TANK = ROOT / "examples" / "tank.toml"


def alpha5(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "alpha5_planner", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def pipes():
    return Scene.from_toml(PIPES)


@pytest.fixture(scope="module")
def picked(robot, pipes):
    res = pick(robot, pipes, scene_fish(pipes)[0], pipes.drop, seed=0)
    assert res.success, res.reason
    return res


def _coal_distance(g1, T1, g2, T2) -> float:
    return coal.distance(g1, coal.Transform3s(T1.rotation, T1.translation), g2, coal.Transform3s(T2.rotation, T2.translation),
                         coal.DistanceRequest(), coal.DistanceResult())


def test_the_example_fish_is_picked_and_dropped(picked, pipes):
    fish = scene_fish(pipes)[0]
    names = [p.name for p in picked.phases]
    assert names == ["to pre-grasp", "approach", "close", "retreat", "carry", "release", "drop retreat", "return"]
    assert np.linalg.norm(picked.grasp_grip_point - fish.grasp_point) <= 0.005
    # independently: the grip point by forward kinematics at the end of the approach
    T = Kinematics(robot_with_jaws(P.JAW_MAX)).update(picked.phases[1].path[-1, :4]).frame_pose("jaw_tip")
    assert np.linalg.norm(T.act(np.array([0.0, -P.JAW_MAX / 2, 0.0])) - fish.grasp_point) <= 0.005
    traj = picked.trajectory
    by = {n: traj.q[traj.phase == k] for k, n in enumerate(traj.phase_names)}
    assert np.allclose(by["approach"][:, 4], P.JAW_MAX) and np.allclose(by["to pre-grasp"][:, 4], P.JAW_MAX)
    assert np.allclose(by["carry"][:, 4], fish.thickness) and np.allclose(by["retreat"][:, 4], fish.thickness)
    assert by["close"][-1, 4] == pytest.approx(fish.thickness) and by["release"][-1, 4] == pytest.approx(P.JAW_MAX)
    # one trajectory, continuous, within the rated speeds (jaws at 3 mm/s)
    assert np.all(np.diff(traj.t) > 0)
    step = np.abs(np.diff(traj.q, axis=0)).max(axis=0)
    assert np.all(step <= np.r_[P.V_MAX, P.JAW_V_MAX] / 50.0 * 1.05 + 1e-9)
    assert np.all(np.abs(traj.qd) <= np.r_[P.V_MAX, P.JAW_V_MAX] * (1 + 1e-3))
    t_close = traj.t[traj.phase == names.index("close")]
    assert t_close[-1] - t_close[0] >= (P.JAW_MAX - fish.thickness) / P.JAW_V_MAX * 0.95


def test_the_whole_task_passes_an_independent_dense_check(picked, pipes):
    chk = check_task(picked, pipes)
    assert chk.ok, chk.reason
    assert chk.min_distance > 0
    # and by hand, with Coal directly, for the carried fish: where the jaws hold it, against every
    # obstacle, at every sample from the end of the lift-off to the release
    traj = picked.trajectory
    payload = picked.extras["payload"]
    r_closed = robot_with_jaws(scene_fish(pipes)[0].thickness)
    carry = traj.q[traj.phase == traj.phase_names.index("carry")]
    for q in carry[::5]:
        T = payload.world_pose(r_closed, q[:4])
        for o in pipes:
            p, R = pipes.pose(o.name)
            import pinocchio as pin

            assert _coal_distance(payload.geometry, T, o.geometry, pin.SE3(R, p)) > 0, o.name


def test_a_handful_of_random_fish(robot, pipes):
    rng = np.random.default_rng(3)
    fish = random_floor_fish(robot, pipes, 3, rng)
    b = run_batch(robot, pipes, fish, pipes.drop)
    assert b.problems == []
    assert b.picked == b.graspable >= 1


def test_tank_fish_get_their_reasons(robot):
    tank = Scene.from_toml(TANK)
    fish = random_floor_fish(robot, tank, 4, np.random.default_rng(5))
    b = run_batch(robot, tank, fish, tank.drop)
    assert b.problems == []
    for o in b.outcomes:  # at 0.12 m above the floor nothing is graspable (docs/pick.md)
        assert o.status == "no collision-free grasp" and not o.graspable
        assert any(w in o.reason for w in ("in collision", "outside the limits", "out of reach"))


def test_unreachable_fish_gets_a_base_offset_that_works(robot):
    tank = Scene.from_toml(TANK)
    fish = scene_fish(tank)[0]
    res = pick(robot, tank, fish, tank.drop, find_base_offset=True)
    assert res.status is PickStatus.NO_GRASP and "outside the limits" in res.reason
    off = res.base_offset
    assert off is not None and "base offset" in res.reason
    # from there, the fish has a grasp (the offset is in the base frame: the world moves by -off)
    import dataclasses

    moved = dataclasses.replace(fish, position=fish.position - off)
    assert grasp_reachable(robot, shifted_scene(tank, off), moved)
    assert not grasp_reachable(robot, tank, fish)


def test_bad_fish_and_impossible_fish(robot, pipes):
    with pytest.raises(ConfigurationError):
        Fish(position=[0.1, 0.0])
    with pytest.raises(ConfigurationError):
        Fish(position=[0.1, 0.0, 0.0], radius=-0.01)
    thick = pick(robot, pipes, Fish(position=[0.1, 0.0, -0.03], radius=0.015), pipes.drop)
    assert thick.status is PickStatus.TOO_THICK and "thick" in thick.reason
    through = pick(robot, pipes, Fish(position=[0.18, 0.05, -0.03]), pipes.drop)  # through the feed pipe
    assert through.status is PickStatus.FISH_IN_OBSTACLE and "feed_pipe" in through.reason
    far = pick(robot, Scene(), Fish(position=[0.0, 0.6, -0.03]), pipes.drop)
    assert far.status is PickStatus.NO_GRASP and "out of reach" in far.reason
    cm = CollisionModel(robot_with_jaws(P.JAW_MAX), pipes)
    q_bad = next(q for q in robot.random_q(np.random.default_rng(0), 200) if cm.min_distance(q) < 0)
    start = pick(robot, pipes, scene_fish(pipes)[0], pipes.drop, q_start=q_bad)
    assert start.status is PickStatus.INVALID_START and "in collision" in start.reason


def test_scene_files_carry_the_task(tmp_path, pipes):
    assert scene_fish(pipes)[0].name == "smolt" and scene_fish(pipes)[0].yaw == pytest.approx(1.2)
    assert np.allclose(pipes.drop, [-0.05, 0.22, 0.15])
    out = tmp_path / "s.toml"
    pipes.to_toml(out)
    back = Scene.from_toml(out)
    assert np.allclose(scene_fish(back)[0].position, scene_fish(pipes)[0].position) and np.allclose(back.drop, pipes.drop)
    bad = tmp_path / "bad.toml"
    bad.write_text("[[fish]]\nposition = [0.1, 0.0, 0.0]\nweight = 3\n")
    with pytest.raises(SceneError, match="weight"):  # the task room reads the fish tables the scene keeps
        scene_fish(Scene.from_toml(bad))
    bad.write_text("[drop]\nat = [0.1, 0.0, 0.0]\n")
    with pytest.raises(SceneError, match="drop"):
        Scene.from_toml(bad)


def test_pick_command_contract(tmp_path):
    out, traj = tmp_path / "pick.json", tmp_path / "t.csv"
    r = alpha5("pick", "--scene", str(PIPES), "--out", str(out), "--trajectory-out", str(traj), "--rate", "25")
    assert r.returncode == 0, r.stdout + r.stderr
    j = json.loads(out.read_text())
    assert j["status"] == "picked and dropped" and j["success"] is True and j["reason"]
    assert set(j) >= {"status", "success", "reason", "fish", "drop", "grasp", "phases"}
    assert len(j["grasp"]["q"]) == 4 and len(j["grasp"]["jaw_tip"]) == 3 and len(j["drop"]) == 3
    for ph in j["phases"]:
        p = np.array(ph["path"])
        assert p.shape[1] == 5 and np.all((p[:, 4] >= 0) & (p[:, 4] <= 0.022))
    with open(traj) as f:
        header = next(csv.reader(f))
    assert tuple(header) == TASK_CSV_COLUMNS == ("t", "base", "shoulder", "elbow", "wrist", "jaws", "v_base",
                                                 "v_shoulder", "v_elbow", "v_wrist", "v_jaws", "phase")
    t, q, qd = TaskTrajectory.read_csv(traj)
    assert np.allclose(np.diff(t), 1 / 25, atol=1e-6 + 1e-9) or np.all(np.diff(t) > 0)
    # the jaws start closed (as after power-up) and open first: that time is the task's too
    assert j["phases"][0]["name"] == "open" and q[0, 4] == pytest.approx(0.0)
    assert q[len(t) // 3, 4] == pytest.approx(0.022) and q[:, 4].min() == pytest.approx(0.0)
    with open(traj) as f:
        phases = [r["phase"] for r in csv.DictReader(f)]
    assert list(dict.fromkeys(phases)) == [p["name"] for p in j["phases"]]
    assert sum(p["seconds"] for p in j["phases"]) == pytest.approx(j["execution_time_s"])
    assert j["execution_time_s"] > j["motion_time_s"] == pytest.approx(t[-1] - t[0], abs=1e-6)


def test_pick_command_exit_codes(tmp_path):
    r = alpha5("pick", "--scene", str(TANK), "--no-base-offset", "--out", str(tmp_path / "p.json"))
    assert r.returncode == 3, r.stdout + r.stderr
    j = json.loads((tmp_path / "p.json").read_text())
    assert j["success"] is False and "outside the limits" in j["reason"]
    assert alpha5("pick", "--drop", "0", "0", "0.2").returncode == 2  # no fish
    r = alpha5("pick", "--fish", "0.1", "0", "-0.03", "--drop", "0", "0", "0.2", "--fish-radius", "-1")
    assert r.returncode == 2 and "radius" in r.stderr
    assert alpha5("pick", "--fish", "0.1", "0", "-0.03").returncode == 2  # no drop


def test_reach_map_finds_the_tank_ring(robot, tmp_path):
    tank = Scene.from_toml(TANK)
    m = reach_map(robot, tank, at=-0.105, step=0.02)
    lo, hi = m.radial_range()
    assert 0.33 <= lo and hi <= 0.38  # the ring the issue describes: 1.5 cm above the floor
    p = m.points()[m.cls == REACHABLE]
    cm = CollisionModel(robot, tank)
    from alpha5_planner.task.goals import PositionGoal, resolve_goal

    for x in p[:5]:  # every reachable cell really has a collision-free jaw-tip configuration
        assert resolve_goal(robot, PositionGoal(x, tolerance=0.001), cm).success
    r = alpha5("reach", "--scene", str(TANK), "--step", "0.03", "--out", str(tmp_path / "m.png"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "m.png").stat().st_size > 10000 and "reachable from" in r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("path", [PIPES, TANK], ids=["pipes", "tank"])
def test_fifty_random_fish(robot, path):
    scene = Scene.from_toml(path)
    fish = random_floor_fish(robot, scene, 50, np.random.default_rng(2026))
    b = run_batch(robot, scene, fish, scene.drop)
    assert b.problems == []
    assert b.picked == b.graspable


def test_the_viewer_carries_the_fish(picked, pipes, robot):
    from alpha5_planner.viewer import Viewer
    from alpha5_planner.viewer.pick import animate_pick, fish_poses

    v = Viewer(robot, pipes, server=False)
    rec = animate_pick(v, picked, fps=5)
    path = "alpha5/obstacles/" + scene_fish(pipes)[0].name
    assert path in rec.tracks and v.objects[path].shape == "capsule"
    traj = picked.trajectory
    names = traj.phase_names
    t = traj.t
    before = t[traj.phase == names.index("approach")]
    during = t[traj.phase == names.index("carry")]
    Tb = fish_poses(picked, before)
    assert np.allclose(Tb, scene_fish(pipes)[0].pose().homogeneous)  # lying still until the jaws close
    Td = fish_poses(picked, during[::10])
    r_closed = robot_with_jaws(scene_fish(pipes)[0].thickness)
    qs = traj.q[traj.phase == names.index("carry")][::10, :4]
    rel = [np.linalg.inv(Kinematics(r_closed).update(q).frame_pose("jaw_tip").homogeneous) @ T for q, T in zip(qs, Td)]
    assert np.allclose(rel, rel[0], atol=1e-9)  # carried rigidly in the jaws
    assert np.linalg.norm(Td[-1][:3, 3] - Td[0][:3, 3]) > 0.1  # and it went somewhere


def test_the_viewer_draws_a_point_cloud(robot):
    from alpha5_planner.scene.pointcloud import pointcloud_obstacle
    from alpha5_planner.viewer import Viewer

    pts = np.random.default_rng(0).uniform([0.1, 0.1, 0.0], [0.2, 0.2, 0.1], (500, 3))
    v = Viewer(robot, Scene([pointcloud_obstacle("scan", pts, 0.02)]), server=False)
    drawn = v.objects["alpha5/obstacles/scan"]
    assert drawn.shape == "points" and 0 < drawn.params["n_points"] <= 500


def test_the_viewer_moves_the_finger_with_the_jaw_column(picked, pipes, robot):
    from alpha5_planner.viewer import Viewer
    from alpha5_planner.viewer.pick import animate_pick

    v = Viewer(robot, pipes, server=False)
    rec = animate_pick(v, picked, fps=5)
    path = "alpha5/arm/jaw_moving"
    assert path in rec.tracks and path in rec.poses
    T = rec.poses[path]
    traj = picked.trajectory
    t = rec.times + traj.t[0]
    jaws = np.interp(t, traj.t, traj.q[:, 4])
    q4 = np.column_stack([np.interp(t, traj.t, traj.q[:, j]) for j in range(4)])
    assert jaws.max() - jaws.min() >= 0.0019  # the clip shows the jaws open and closed on the fish
    assert np.any((jaws > jaws.min() + 1e-4) & (jaws < jaws.max() - 1e-4))  # and closing in between
    # in the fixed jaw's frame (jaw_tip, rigid with it) the finger slides along one axis by the opening
    rel = np.array([np.linalg.inv(Kinematics(robot).update(q).frame_pose("jaw_tip").homogeneous) @ Tk for q, Tk in zip(q4, T)])
    assert np.allclose(rel[:, :3, :3], rel[0, :3, :3], atol=1e-9)
    k_open, k_closed = int(np.argmax(jaws)), int(np.argmin(jaws))
    axis = rel[k_open, :3, 3] - rel[k_closed, :3, 3]
    axis /= np.linalg.norm(axis)
    expected = rel[k_closed, :3, 3] + np.outer(jaws - jaws[k_closed], axis)
    assert np.allclose(rel[:, :3, 3], expected, atol=1e-9)
    # and where a viewer of the arm with its jaws locked at that opening draws it
    for k in np.linspace(0, len(t) - 1, 7).astype(int):
        w = Viewer(robot_with_jaws(float(jaws[k])), pipes, server=False).set_configuration(q4[k])
        assert np.allclose(w.objects[path].transform, T[k], atol=1e-6), k


def test_each_planned_move_ends_exactly_at_its_goal_or_says_why(robot):
    # the one helper behind the moves to the pre-grasp, to the drop and back to the start
    from alpha5_planner.task.pick import REST_Q, _plan_to
    from alpha5_planner.planning import Status
    from alpha5_planner.scene import Obstacle

    r_open = robot_with_jaws(P.JAW_MAX)
    q_to = np.radians([60.0, 70.0, 100.0, 30.0])
    free = Scene()
    cm = CollisionModel(r_open, free)
    path, why, status = _plan_to(r_open, free, REST_Q, q_to, cm, methods=("auto",), seed=0)
    assert (why, status) == ("", "")
    assert np.array_equal(path[0], REST_Q) and np.array_equal(path[-1], q_to)  # exactly, not within a tolerance
    assert CollisionModel(r_open, free).check_path(path, resolution=0.002).ok  # an independent model
    # a goal inside an obstacle: every method tried, the last one's status and message given
    tip = Kinematics(r_open).update(q_to).frame_position("jaw_tip")
    blocked = Scene([Obstacle.sphere("rock", tip, 0.03)])
    path, why, status = _plan_to(r_open, blocked, REST_Q, q_to, CollisionModel(r_open, blocked),
                                 methods=("auto", "ompl-rrtconnect", "auto"), seed=0)
    assert path is None and status == Status.INVALID_GOAL and why.startswith("invalid goal: "), why
