"""The meshcat viewer: the scene tree it builds, the static page, animations, the CLI, a browser.

Most tests draw with ``server=False`` (the viewer records the scene; no server, no browser).
One test starts a real meshcat server and stops it; the browser test renders the static page in
headless Chromium and looks at the pixels.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from alpha5_planner.cli import main as cli_main
from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import Alpha5Error, ConfigurationError, FrameNotFoundError
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.scene import OBSTACLE_TYPES, Obstacle, Scene
from alpha5_planner.viewer import (
    ARM,
    OBSTACLES,
    TRACE,
    Viewer,
    ViewerError,
    capsule_mesh,
    decode_static_commands,
    path_timing,
)

Q_START = np.radians([5.0, 90.0, 125.0, 0.0])
Q_GOAL = np.radians([60.0, 60.0, 90.0, 30.0])

# a tetrahedron, 0.1 m
STL = """solid tet
facet normal 0 0 -1
outer loop
vertex 0 0 0
vertex 0.1 0 0
vertex 0 0.1 0
endloop
endfacet
facet normal 0 -1 0
outer loop
vertex 0 0 0
vertex 0.1 0 0
vertex 0 0 0.1
endloop
endfacet
facet normal -1 0 0
outer loop
vertex 0 0 0
vertex 0 0.1 0
vertex 0 0 0.1
endloop
endfacet
facet normal 1 1 1
outer loop
vertex 0.1 0 0
vertex 0 0.1 0
vertex 0 0 0.1
endloop
endfacet
endsolid tet
"""


@pytest.fixture
def every_kind_scene(tmp_path):
    from alpha5_planner.scene.pointcloud import pointcloud_obstacle

    (tmp_path / "tet.stl").write_text(STL)
    scene = Scene(
        [
            Obstacle.point("p", (0.0, -0.02, 0.293)),
            Obstacle.sphere("s", (0.25, 0.1, 0.1), 0.04),
            Obstacle.box("b", (0.2, -0.2, 0.05), (0.1, 0.05, 0.12), rpy=(0.0, 0.0, 0.5)),
            Obstacle.cylinder("c", (-0.1, 0.2, 0.1), 0.03, 0.2, rpy=(0.3, 0.0, 0.0)),
            Obstacle.capsule("k", (0.1, 0.25, 0.2), 0.03, 0.15, rpy=(1.0, 0.0, 0.0)),
            Obstacle.floor(-0.1),
            Obstacle.from_dict({"name": "tank/wall", "type": "mesh", "file": "tet.stl", "position": [0.3, 0.0, 0.0]}, tmp_path),
            pointcloud_obstacle("scan", np.random.default_rng(0).uniform([-0.3, -0.3, 0.3], [-0.2, -0.2, 0.35], (200, 3)), 0.02),
        ],
        name="every-kind",
    )
    assert {o.kind for o in scene} == set(OBSTACLE_TYPES)  # the fixture covers every type
    return scene


@pytest.fixture
def viewer(robot, every_kind_scene):
    return Viewer(robot, every_kind_scene, server=False)


# -- the scene tree -------------------------------------------------------------------------------


def test_tree_has_every_arm_shape_with_its_urdf_size(robot, viewer):
    arm = {p: o for p, o in viewer.objects.items() if p.startswith(ARM + "/")}
    assert sorted(p.rsplit("/", 1)[1] for p in arm) == sorted(g.name for g in robot.full_visual_model.geometryObjects)
    for g in robot.full_visual_model.geometryObjects:
        o = arm[f"{ARM}/{g.name}"]
        if o.shape == "cylinder":
            assert o.params["radius"] == pytest.approx(g.geometry.radius)
            assert o.params["length"] == pytest.approx(2 * g.geometry.halfLength)
            assert o.params["radius"] == pytest.approx(0.020)  # every link is a 40 mm tube
        else:
            assert o.shape == "box"
            assert o.params["size"] == pytest.approx(tuple(2 * np.asarray(g.geometry.halfSide)))
    assert arm[f"{ARM}/upper_arm_long"].params["link"] == "upper_arm_link"


def test_tree_has_every_obstacle_type_at_its_pose(viewer, every_kind_scene):
    obs = {o.params["name"]: o for p, o in viewer.objects.items() if p.startswith(OBSTACLES + "/")}
    assert set(obs) == set(every_kind_scene.names)
    expected_shape = {"point": "sphere", "sphere": "sphere", "box": "box", "cylinder": "cylinder",
                      "capsule": "capsule", "halfspace": "box", "mesh": "mesh", "pointcloud": "points"}
    for o in every_kind_scene:
        d = obs[o.name]
        assert d.params["kind"] == o.kind
        assert d.shape == expected_shape[o.kind]
        if o.kind != "halfspace":
            p, R = every_kind_scene.pose(o.name)
            np.testing.assert_allclose(d.transform[:3, 3], p)
            np.testing.assert_allclose(d.transform[:3, :3], R, atol=1e-12)
    assert obs["s"].params["radius"] == pytest.approx(0.04)
    assert obs["b"].params["size"] == pytest.approx((0.1, 0.05, 0.12))
    assert obs["c"].params["radius"] == pytest.approx(0.03) and obs["c"].params["length"] == pytest.approx(0.2)
    assert obs["p"].params["marker"] and obs["p"].params["radius"] == pytest.approx(viewer.point_radius)
    assert obs["tank/wall"].params["n_faces"] == 4 and obs["tank/wall"].path == f"{OBSTACLES}/tank_wall"
    # the half-space is a thin slab whose top face lies on the plane z = -0.1, solid below
    floor = obs["floor"]
    top = floor.transform[:3, 3] + floor.transform[:3, 2] * floor.params["size"][2] / 2
    assert top[2] == pytest.approx(-0.1)
    np.testing.assert_allclose(floor.transform[:3, 2], [0.0, 0.0, 1.0])


def test_capsule_mesh_is_a_capsule():
    v, f = capsule_mesh(0.03, 0.15)
    radial = np.hypot(v[:, 0], v[:, 1])
    assert v[:, 2].max() == pytest.approx(0.075 + 0.03) and v[:, 2].min() == pytest.approx(-0.105)
    # every vertex is at distance r from the axis segment
    z = np.clip(v[:, 2], -0.075, 0.075)
    np.testing.assert_allclose(np.hypot(radial, v[:, 2] - z), 0.03, atol=1e-12)
    assert f.max() < len(v)


def test_set_configuration_places_the_arm_by_its_kinematics(robot, viewer, rng):
    for q in robot.random_q(rng, 3):
        viewer.set_configuration(q)
        T = viewer.objects[f"{ARM}/forearm"].transform
        ee = Kinematics(robot).update(q).frame_position("ee")
        axis = T[:3, 2]
        d = ee - T[:3, 3]
        # the datasheet end point lies on the forearm tube's axis, 97.125 mm beyond its centre
        assert np.linalg.norm(d - np.dot(d, axis) * axis) < 1e-9
        assert abs(np.dot(d, axis)) == pytest.approx(0.097125, abs=1e-6)
    before = viewer.objects[f"{ARM}/jaw_fixed"].transform.copy()
    viewer.set_configuration(Q_GOAL)
    assert not np.allclose(before, viewer.objects[f"{ARM}/jaw_fixed"].transform)
    with pytest.raises(ConfigurationError, match="4 values"):
        viewer.set_configuration([0.1, 0.2])


# -- the static page --------------------------------------------------------------------------------


def test_static_page_contains_the_arm_and_every_obstacle(viewer, every_kind_scene):
    html = viewer.static_html()
    assert "MeshCat.Viewer" in html and html.count("<script>") >= 2
    cmds = decode_static_commands(html)
    objects = {c["path"]: c for c in cmds if c["type"] == "set_object"}
    for path in viewer.objects:
        assert f"/meshcat/{path}" in objects, path
    three = {"box": "BoxGeometry", "sphere": "SphereGeometry", "cylinder": "CylinderGeometry",
             "capsule": "BufferGeometry", "mesh": "BufferGeometry", "points": "BufferGeometry"}
    for path, o in viewer.objects.items():
        if o.shape in ("line", "segments"):  # the tank panels' outlines
            continue
        geom = objects[f"/meshcat/{path}"]["object"]["geometries"][0]
        assert geom["type"] == three[o.shape], path
        color = objects[f"/meshcat/{path}"]["object"]["materials"][0]["color"]
        assert color == o.color
    # the page places each shape where the Python side says (cylinders turned from y onto z)
    transforms = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in cmds if c["type"] == "set_transform"}
    p, _ = every_kind_scene.pose("s")
    np.testing.assert_allclose(transforms[f"/meshcat/{OBSTACLES}/s"][:3, 3], p)
    T = viewer.objects[f"{ARM}/forearm"].transform
    np.testing.assert_allclose(transforms[f"/meshcat/{ARM}/forearm"][:3, 1], T[:3, 2], atol=1e-12)
    # the camera looks at the arm, not from meshcat's default far away
    cam = [c for c in cmds if c["type"] == "set_property" and c["path"].startswith("/Cameras/default")]
    assert cam and np.linalg.norm(cam[0]["value"]) < 1.5


def test_save_html_writes_a_standalone_page(viewer, tmp_path):
    out = viewer.save_html(tmp_path / "sub" / "page.html")
    text = out.read_text()
    assert "http://" not in text.split("<script>")[0]  # nothing fetched from a server
    assert len(decode_static_commands(text)) == len(decode_static_commands(viewer.static_html()))
    html = viewer.render_static(height=300)
    assert "srcdoc=" in html.data and "300px" in html.data
    assert viewer.jupyter_cell().data.count("srcdoc=") == 1  # without a server: the static page


def test_deleted_paths_leave_the_page(viewer):
    viewer.delete(OBSTACLES)
    paths = {c["path"] for c in decode_static_commands(viewer.static_html()) if c["type"] == "set_object"}
    assert not any(p.startswith(f"/meshcat/{OBSTACLES}") for p in paths)
    assert not any(p.startswith(OBSTACLES) for p in viewer.objects)
    assert f"/meshcat/{ARM}/forearm" in paths


# -- fields: witness points and targets ----------------------------------------------------------


def test_witness_points_are_the_collision_models_nearest_points(robot, viewer, every_kind_scene):
    cm = CollisionModel(robot, every_kind_scene)
    D = cm.distances(Q_START)
    drawn = viewer.show_distances(D, max_distance=0.15)
    assert drawn is D
    rows = [k for k, p in enumerate(D.pairs) if p.kind == "obstacle" and D.distance[k] <= 0.15]
    assert 0 < len(rows) < len(D.pairs)
    arm_points = {o.params["pair"]: o for p, o in viewer.objects.items() if p.endswith("/arm_point")}
    other_points = {o.params["pair"]: o for p, o in viewer.objects.items() if p.endswith("/other_point")}
    assert len(arm_points) == len(other_points) == len(rows)
    for k in rows:
        pair = (D.pairs[k].arm_name, D.pairs[k].other_name)
        np.testing.assert_allclose(arm_points[pair].transform[:3, 3], D.point_arm[k])
        np.testing.assert_allclose(other_points[pair].transform[:3, 3], D.point_other[k])
        assert arm_points[pair].params["distance"] == pytest.approx(D.distance[k])
    seg = viewer.objects["alpha5/distances/segments"].params["points"]
    assert seg.shape == (2 * len(rows), 3)
    # a positive distance is the length of its segment
    lengths = np.linalg.norm(seg[0::2] - seg[1::2], axis=1)
    np.testing.assert_allclose(lengths, np.maximum(D.distance[rows], 0.0), atol=1e-6)
    # computed from q by the viewer itself: the same points
    again = viewer.show_distances(Q_START, max_distance=0.15)
    np.testing.assert_allclose(again.point_arm, D.point_arm)
    with pytest.raises(ViewerError, match="kinds are"):
        viewer.show_distances(D, kinds=("obstacles",))


def test_goal_targets_are_the_goal_frame_origins(robot, viewer):
    viewer.show_goal(Q_GOAL)
    kin = Kinematics(robot).update(Q_GOAL)
    for f in ("dh1", "dh2", "dh3", "ee"):
        np.testing.assert_allclose(viewer.objects[f"alpha5/targets/{f}"].transform[:3, 3], kin.frame_position(f))
    ghost = viewer.objects["alpha5/goal/forearm"]
    assert ghost.opacity < 1.0
    d = kin.frame_position("ee") - ghost.transform[:3, 3]
    assert np.linalg.norm(np.cross(d, ghost.transform[:3, 2])) < 1e-9
    viewer.show_targets(np.zeros((2, 3)))
    assert sorted(p for p in viewer.objects if p.startswith("alpha5/targets/")) == ["alpha5/targets/target_0", "alpha5/targets/target_1"]
    with pytest.raises(ViewerError, match="one name each"):
        viewer.show_targets(np.zeros((2, 3)), names=["a"])


# -- animation ------------------------------------------------------------------------------------------


def test_animate_a_path_at_the_rated_speeds(robot, tmp_path):
    scene = Scene([Obstacle.sphere("fish", (0.2, 0.1, 0.25), 0.03, velocity=[0.0, -0.05, 0.0], until=1.0)])
    v = Viewer(robot, scene, server=False)
    path = np.linspace(Q_START, Q_GOAL, 5)
    rec = v.animate(path, fps=20)
    T = path_timing(path, robot.v_max)
    # the base moves 55 deg at 30 deg/s, the slowest joint of each segment sets its time
    assert T[-1] == pytest.approx(np.max(np.abs(Q_GOAL - Q_START) / robot.v_max))
    assert rec.duration == pytest.approx(T[-1], abs=1 / 20)
    np.testing.assert_allclose(rec.q[0], Q_START)
    np.testing.assert_allclose(rec.q[-1], Q_GOAL)
    assert np.all(np.diff(rec.times) > 0)
    kin = Kinematics(robot)
    np.testing.assert_allclose(rec.trace[0], kin.update(Q_START).frame_position("ee"))
    np.testing.assert_allclose(rec.trace[-1], kin.update(Q_GOAL).frame_position("ee"))
    np.testing.assert_allclose(v.objects[TRACE].params["points"], rec.trace)
    # the fish swims 5 cm in -y until t = 1 s, then stays
    fish = rec.obstacle_positions["fish"]
    np.testing.assert_allclose(fish[0], [0.2, 0.1, 0.25])
    np.testing.assert_allclose(fish[-1], [0.2, 0.05, 0.25], atol=1e-12)
    assert f"{OBSTACLES}/fish" in rec.tracks and f"{ARM}/forearm" in rec.tracks
    # the page carries the clip: one track pair (position, quaternion) per moving node, F keys each
    anim = [c for c in decode_static_commands(v.static_html()) if c["type"] == "set_animation"]
    assert len(anim) == 1
    clips = {a["path"]: a["clip"] for a in anim[0]["animations"]}
    assert set(clips) == {f"/meshcat/{p}" for p in rec.tracks}
    keys = clips[f"/meshcat/{ARM}/forearm"]["tracks"][0]["keys"]
    assert len(keys) == len(rec.times) and clips[f"/meshcat/{ARM}/forearm"]["fps"] == 20
    # the arm is shown at the start; duration stretches the clip
    np.testing.assert_allclose(v.q, Q_START)
    assert v.animate(path, duration=2.0, trace=None).duration == pytest.approx(2.0)
    assert TRACE not in v.objects


def test_animate_a_plan_result_and_a_trajectory(robot):
    from alpha5_planner.planning import PlanResult, Status
    from alpha5_planner.trajectory import time_parameterize

    path = np.linspace(Q_START, Q_GOAL, 4)
    v = Viewer(robot, server=False)
    res = PlanResult(status=Status.SUCCESS, path=path, iterations=3, time_s=0.0, method="test")
    np.testing.assert_allclose(v.animate(res).q[-1], Q_GOAL)
    traj = time_parameterize(path, method="trapezoid")
    rec = v.animate(traj, fps=25)
    assert rec.duration == pytest.approx(traj.duration, abs=1 / 25)
    np.testing.assert_allclose(rec.q[10], traj.evaluate(traj.t[0] + rec.times[10])[0], atol=1e-12)
    with pytest.raises(ViewerError, match="own times"):
        v.animate(traj, times=[0.0, 1.0])


def test_animate_rejects_bad_input(robot, viewer):
    with pytest.raises(ConfigurationError, match="shape"):
        viewer.animate(np.zeros((3, 5)))
    with pytest.raises(ViewerError, match="fps"):
        viewer.animate(np.zeros((3, 4)), fps=0)
    with pytest.raises(ViewerError, match="non-decreasing"):
        viewer.animate(np.zeros((3, 4)), times=[0.0, 2.0, 1.0])
    with pytest.raises(FrameNotFoundError, match="frames are"):
        viewer.animate(np.zeros((3, 4)), trace="hand")
    with pytest.raises(ViewerError, match="0xRRGGBB"):
        Viewer(robot, server=False, arm_color="red")
    with pytest.raises(ViewerError, match="server must be"):
        Viewer(robot, server=1)
    assert issubclass(ViewerError, Alpha5Error)


def _write_recording(path, n=31, moving_cmd=True):
    t = np.linspace(0.0, 1.5, n)
    q = Q_START + np.outer(t / 1.5, Q_GOAL - Q_START)
    meas = q - 0.02 * np.sin(np.pi * t / 1.5)[:, None]  # the arm lags a little
    cols = ["t", *(f"cmd_{j}" for j in ("base", "shoulder", "elbow", "wrist")),
            *(f"meas_{j}" for j in ("base", "shoulder", "elbow", "wrist")), "note_ignored"]
    rows = [",".join(cols)] + [",".join(f"{x:.9f}" for x in (t[i], *q[i], *meas[i], 0.0)) for i in range(n)]
    path.write_text("\n".join(rows) + "\n")
    return t, q, meas


def test_animate_a_recorded_run_with_moving_obstacles(robot, tmp_path):
    t, q, meas = _write_recording(tmp_path / "run.csv")
    scene = Scene([Obstacle.sphere("fish", (0.2, 0.1, 0.25), 0.03, velocity=[0.1, 0.0, 0.0])])
    v = Viewer(robot, server=False)
    rec = v.animate_recording(tmp_path / "run.csv", scene, fps=20)
    np.testing.assert_allclose(rec.q[0], meas[0], atol=1e-8)
    np.testing.assert_allclose(rec.q[-1], meas[-1], atol=1e-8)
    assert rec.duration == pytest.approx(1.5)
    np.testing.assert_allclose(rec.obstacle_positions["fish"][-1], [0.35, 0.1, 0.25], atol=1e-9)
    assert "alpha5/commanded/forearm" in rec.tracks and v.objects["alpha5/commanded/forearm"].opacity < 1
    assert f"{OBSTACLES}/fish" in v.objects  # the recording's scene is drawn


def test_a_recorded_run_replays_obstacles_from_its_obstacle_log(robot, tmp_path):
    """Obstacles moved by a callback during a reactive run follow REC.obstacles.csv, not a velocity."""
    t, q, meas = _write_recording(tmp_path / "run.csv")
    track = np.column_stack([0.2 + 0.0 * t, 0.1 + 0.2 * t, 0.25 + 0.05 * np.sin(t)])  # not a straight line
    lines = ["t,fish_x,fish_y,fish_z"] + [",".join(f"{x:.9f}" for x in (t[i], *track[i])) for i in range(len(t))]
    (tmp_path / "run.obstacles.csv").write_text("\n".join(lines) + "\n")
    scene = Scene([Obstacle.sphere("fish", (0.2, 0.1, 0.25), 0.03)])  # static in the scene file
    v = Viewer(robot, server=False)
    rec = v.animate_recording(tmp_path / "run.csv", scene, fps=20)
    assert f"{OBSTACLES}/fish" in rec.tracks
    for k in (0, len(rec.times) // 2, -1):
        expected = [np.interp(rec.times[k], t, track[:, j]) for j in range(3)]
        np.testing.assert_allclose(rec.obstacle_positions["fish"][k], expected, atol=1e-9)
    # the reader is the bridge's (a reactive run's own): the same numbers, comment lines skipped
    from alpha5_planner.bridge.recording import load_obstacle_log
    from alpha5_planner.viewer import read_obstacle_log

    with open(tmp_path / "run.obstacles.csv", "a") as f:
        f.write("# a comment\n1.6,0.2\n")
    lt, pos = load_obstacle_log(tmp_path / "run.obstacles.csv")
    assert np.allclose(lt, t, atol=1e-9) and np.allclose(pos["fish"], track, atol=1e-9)
    ((vt, vpos),) = read_obstacle_log(tmp_path / "run.obstacles.csv").values()
    assert np.array_equal(vt, lt) and np.array_equal(vpos, pos["fish"])
    for header in ("time,fish", "t,fish_x,fish_y", "t,a_x,b_y,c_z"):
        (tmp_path / "run.obstacles.csv").write_text(f"{header}\n0,1,2,3\n")
        with pytest.raises(ViewerError, match="not an obstacle log"):
            v.animate_recording(tmp_path / "run.csv", scene, fps=20)


def test_bad_recording_says_which_columns_it_needs(robot, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,base,shoulder\n0,1,2\n")
    v = Viewer(robot, server=False)
    with pytest.raises(ViewerError, match="meas_base"):
        v.animate_recording(bad)
    with pytest.raises(ViewerError, match="cannot read"):
        v.animate_recording(tmp_path / "missing.csv")


def test_every_recording_is_read_by_the_bridges_one_reader(robot, tmp_path):
    # the viewer reads recordings with bridge.recording.load_recording: the bridge's CSV, a reactive
    # run's (its '# status' trailer and a last line cut short skipped), a task replay's (by name)
    from alpha5_planner.bridge.recording import CsvRecorder, load_recording
    from alpha5_planner.exceptions import BridgeError
    from alpha5_planner.task.pick_replay import TaskRecorder
    from alpha5_planner.viewer import read_recording

    t = np.linspace(0.0, 1.0, 11)
    cmd = Q_START + np.outer(t, Q_GOAL - Q_START)
    meas = cmd - 0.01
    with CsvRecorder(tmp_path / "react.csv") as rec:
        for i in range(t.size):
            rec.append(t[i], cmd[i], meas[i])
    with open(tmp_path / "react.csv", "a") as f:
        f.write("# status: reached\n# message: at the goal, 0.3 mm, held\n1.1,0.5,0.5\n")
    task = TaskRecorder(tmp_path / "task.csv")
    for i in range(t.size):
        task.phase = "carry"
        task.arm(0.0).append(t[i], cmd[i], meas[i])
    task.close()
    for f in ("react.csv", "task.csv"):
        r = load_recording(tmp_path / f)
        np.testing.assert_allclose(r.t, t, atol=1e-6)
        np.testing.assert_allclose(r.cmd, cmd, atol=1e-8)
        np.testing.assert_allclose(r.meas, meas, atol=1e-8)
        vt, vmeas, vcmd = read_recording(tmp_path / f)
        assert np.array_equal(vt, r.t) and np.array_equal(vmeas, r.meas) and np.array_equal(vcmd, r.cmd)
    anim = Viewer(robot, server=False).animate_recording(tmp_path / "react.csv", fps=20)
    np.testing.assert_allclose(anim.q[-1], meas[-1], atol=1e-8)
    # measured only: the viewer shows it without a commanded arm; the bridge needs the commands
    lines = (tmp_path / "react.csv").read_text().splitlines()
    only = [",".join([c[0], *c[5:9]]) for c in (line.split(",") for line in lines[: t.size + 1])]
    (tmp_path / "meas.csv").write_text("\n".join(only) + "\n")
    vt, vmeas, vcmd = read_recording(tmp_path / "meas.csv")
    assert vcmd is None and np.allclose(vmeas, meas)
    with pytest.raises(BridgeError, match="lacks the column.s. cmd_base, cmd_shoulder"):
        load_recording(tmp_path / "meas.csv")


# -- a live server ------------------------------------------------------------------------------------


def test_live_server_starts_serves_and_stops(robot, capsys):
    with Viewer(robot, Scene([Obstacle.sphere("s", (0.2, 0.0, 0.2), 0.03)])) as v:
        assert v.live and v.url().startswith("http://")
        assert v.url() in capsys.readouterr().out  # a script sees where to look
        v.set_configuration(Q_GOAL)
        v.animate(np.array([Q_START, Q_GOAL]), duration=0.5)
        assert v.url() in v.jupyter_cell().data
        proc = v._window.server_proc
        assert proc.poll() is None
        assert len(decode_static_commands(v.static_html())) > 20
    assert proc.poll() is not None and not v.live
    v.close()  # twice is fine


# -- the command ---------------------------------------------------------------------------------------


def test_view_command_writes_the_page(tmp_path, capsys):
    (tmp_path / "scene.toml").write_text(textwrap.dedent("""
        [[obstacles]]
        name = "fish"
        type = "sphere"
        position = [0.2, 0.1, 0.25]
        radius = 0.03
        [[obstacles]]
        name = "floor"
        type = "halfspace"
        normal = [0, 0, 1]
        offset = -0.1
    """))
    import json

    (tmp_path / "plan.json").write_text(json.dumps({"status": "success", "success": True, "method": "x",
                                                     "path": [Q_START.tolist(), Q_GOAL.tolist()], "iterations": 1, "time_s": 0.0}))
    out = tmp_path / "out.html"
    rc = cli_main(["view", "--scene", str(tmp_path / "scene.toml"), "--path", str(tmp_path / "plan.json"),
                   "--html", str(out), "--distances", "--max-distance", "0.3"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "wrote" in printed and "2 obstacle(s)" in printed and "closest obstacle pair" in printed
    cmds = decode_static_commands(out.read_text())
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert {f"/meshcat/{OBSTACLES}/fish", f"/meshcat/{OBSTACLES}/floor", f"/meshcat/{ARM}/forearm", f"/meshcat/{TRACE}"} <= paths
    assert any(p.endswith("/arm_point") for p in paths)
    assert any(c["type"] == "set_animation" for c in cmds)
    # a configuration in degrees
    rc = cli_main(["view", "--q", "30", "90", "100", "0", "--deg", "--html", str(out)])
    assert rc == 0


def test_view_command_errors(tmp_path, capsys):
    (tmp_path / "plan.json").write_text('{"path": [[1, 2, 3]]}')
    assert cli_main(["view", "--path", str(tmp_path / "plan.json"), "--html", str(tmp_path / "o.html")]) == 2
    assert "4 values" in capsys.readouterr().err
    (tmp_path / "broken.json").write_text("{")
    assert cli_main(["view", "--path", str(tmp_path / "broken.json"), "--html", str(tmp_path / "o.html")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert cli_main(["view", "--q", "400", "0", "0", "0", "--deg", "--html", str(tmp_path / "o.html")]) == 2
    assert "joint limits" in capsys.readouterr().err
    assert not (tmp_path / "o.html").exists()


def test_a_plan_file_is_read_by_the_planners_one_reader(tmp_path):
    # viewer.load_plan_path is planning.check_plan_file without the success requirement: a failed
    # plan is shown, anything that is not a plan file is a ViewerError with the reader's message
    from alpha5_planner.exceptions import TrajectoryError
    from alpha5_planner.planning import check_plan_file
    from alpha5_planner.viewer import load_plan_path

    (tmp_path / "failed.json").write_text('{"success": false, "status": "local minimum", "path": [[0, 1, 2, 0.5]]}')
    assert np.array_equal(load_plan_path(tmp_path / "failed.json"), [[0.0, 1.0, 2.0, 0.5]])
    for bad, text in (("nan.json", '{"path": [[0, 1, 2, NaN]]}'), ("list.json", "[1, 2]"), ("folder", None)):
        if text is None:
            (tmp_path / bad).mkdir()
        else:
            (tmp_path / bad).write_text(text)
        with pytest.raises(TrajectoryError) as expected:
            check_plan_file(tmp_path / bad, require_success=False)
        with pytest.raises(ViewerError) as e:
            load_plan_path(tmp_path / bad)
        assert str(e.value) == str(expected.value)


def test_view_help_explains_every_option():
    from alpha5_planner.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["view"]
    for action in sub._actions:
        assert action.help, action.option_strings
    text = sub.format_help()
    for flag in ("--scene", "--path", "--html", "--trajectory", "--recording", "--deg", "--distances", "--hold"):
        assert flag in text


def test_planning_code_never_imports_the_viewer():
    code = textwrap.dedent("""
        import sys
        import alpha5_planner, alpha5_planner.planning, alpha5_planner.collision, alpha5_planner.trajectory
        import alpha5_planner.viewer  # importing the module does not import meshcat either
        bad = [m for m in ("meshcat", "zmq", "tornado") if m in sys.modules]
        print(bad)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    code = "import sys, alpha5_planner, alpha5_planner.planning; print('alpha5_planner.viewer' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"


# -- the browser -------------------------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _screenshot(html_path, png_path, size=(800, 600)):
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--enable-unsafe-swiftshader", "--hide-scrollbars", f"--window-size={size[0]},{size[1]}",
           "--virtual-time-budget=3000", f"--screenshot={png_path}", html_path.as_uri()]
    subprocess.run(cmd, capture_output=True, timeout=120, env={**os.environ, "HOME": str(png_path.parent)})
    from PIL import Image

    assert png_path.is_file(), "chromium wrote no screenshot"
    return np.asarray(Image.open(png_path).convert("RGB"), dtype=int)


def test_halfspaces_are_bounded_tank_panels_and_the_camera_frames_the_arm(robot):
    from alpha5_planner.viewer.tree import CAMERA_TARGET, TANK, WORKSPACE

    scene = Scene.from_toml(Path(__file__).resolve().parents[1] / "examples" / "tank.toml")
    v = Viewer(robot, scene, server=False)
    lo, hi = v.workspace()
    np.testing.assert_allclose(lo, [WORKSPACE[0][0], -0.30, -0.12])  # cut by wall_y and the floor
    np.testing.assert_allclose(hi, [0.35, WORKSPACE[1][1], WORKSPACE[2][1]])  # and by wall_x
    floor, wall = v.objects[f"{OBSTACLES}/floor"], v.objects[f"{OBSTACLES}/wall_x"]
    # the floor panel covers exactly the tank's floor, translucent, its top face on z = -0.12
    assert sorted(floor.params["size"][:2]) == pytest.approx(sorted([hi[0] - lo[0], hi[1] - lo[1]]))
    assert floor.opacity < 0.5 and wall.opacity < 0.5 and floor.params["panel"]
    top = floor.transform[:3, 3] + floor.transform[:3, 2] * floor.params["size"][2] / 2
    assert top[2] == pytest.approx(-0.12) and top[:2] == pytest.approx((lo[:2] + hi[:2]) / 2)
    # the wall stands on the floor and reaches the top of the workspace, at x = 0.35
    corners = v.objects[f"{TANK}/wall_x"].params["points"]
    np.testing.assert_allclose(corners[:, 0], 0.35)
    assert corners[:, 2].min() == pytest.approx(-0.12) and corners[:, 2].max() == pytest.approx(hi[2])
    # the camera is on the open side (away from both walls), looking at the arm from about a metre
    assert v.camera_position[0] < 0 and v.camera_position[1] > 0
    np.testing.assert_allclose(v.camera_target, CAMERA_TARGET)
    assert 0.6 < np.linalg.norm(v.camera_position - v.camera_target) < 1.2
    # every obstacle is named in the page's legend, with its drawn colour
    html = v.static_html()
    assert [n for n, _, _ in v.legend()] == list(scene.names)
    for name, kind, color in v.legend():
        assert f"{name} <i>({kind})</i>" in html and f"#{color:06x}" in html
    assert len({c for _, k, c in v.legend() if k != "halfspace"}) == 2  # the fish and the pipe differ


@pytest.mark.browser
@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt-get update && apt-get install -y chromium)")
@pytest.mark.parametrize("tank", [False, True], ids=["floor", "tank_corner"])
def test_headless_chromium_shows_the_arm(robot, tmp_path, tank):
    """The static page, rendered by a real browser, shows the arm: the pixels that change when
    the arm is removed are many, and they have the arm's dark low-saturation greys. In the tank
    corner too: its floor and two walls are translucent panels that do not hide the arm."""
    scene = Scene([Obstacle.sphere("fish", (0.25, 0.15, 0.1), 0.04), Obstacle.floor(-0.1)])
    if tank:
        scene = Scene.from_toml(Path(__file__).resolve().parents[1] / "examples" / "tank.toml")
    v = Viewer(robot, scene, server=False)
    with_arm = _screenshot(v.save_html(tmp_path / "arm.html"), tmp_path / "arm.png")
    v.delete(ARM)
    without = _screenshot(v.save_html(tmp_path / "no_arm.html"), tmp_path / "no_arm.png")
    assert with_arm.shape == (600, 800, 3)
    assert with_arm.std() > 10, "the page rendered as a blank canvas"
    changed = np.abs(with_arm - without).max(axis=2) > 40
    assert changed.sum() > 0.005 * changed.size, f"only {changed.sum()} pixels show the arm"
    # the arm is grey-black-steel (URDF materials): low saturation where it is drawn
    px = with_arm[changed]
    saturation = (px.max(axis=1) - px.min(axis=1)) / np.maximum(px.max(axis=1), 1)
    assert np.median(saturation) < 0.25
    # and darker than what it hides (the floor and the blue background are lighter)
    assert np.median(px.mean(axis=1)) < np.median(without[changed].mean(axis=1)) - 20
    # the arm stands in the middle of the picture, not at an edge
    rows, cols = np.nonzero(changed)
    assert 100 < rows.mean() < 500 and 150 < cols.mean() < 650


def test_frames_are_drawn_at_their_kinematic_poses(robot, viewer):
    viewer.set_configuration(Q_GOAL)
    viewer.show_frames(("dh2", "ee"))
    kin = Kinematics(robot).update(Q_GOAL)
    np.testing.assert_allclose(viewer.objects["alpha5/frames/ee"].transform, kin.frame_pose("ee").homogeneous)
    assert viewer.objects["alpha5/frames/dh2"].shape == "triad"
    cmds = {c["path"]: c for c in decode_static_commands(viewer.static_html()) if c["type"] == "set_object"}
    assert cmds["/meshcat/alpha5/frames/ee"]["object"]["object"]["type"] == "LineSegments"
    with pytest.raises(FrameNotFoundError, match="frames are"):
        viewer.show_frames(("elbow_tip",))


def test_show_trace_follows_the_frame_along_the_path(robot, viewer):
    path = np.array([Q_START, Q_GOAL])
    pts = viewer.show_trace(path, "straight")
    kin = Kinematics(robot)
    np.testing.assert_allclose(pts[0], kin.update(Q_START).frame_position("ee"))
    np.testing.assert_allclose(pts[-1], kin.update(Q_GOAL).frame_position("ee"))
    assert len(pts) == int(np.ceil(np.abs(Q_GOAL - Q_START).max() / 0.02)) + 1
    mid = kin.update((Q_START + Q_GOAL) / 2).frame_position("ee")
    assert np.min(np.linalg.norm(pts - mid, axis=1)) < 0.01  # it passes the joint-space midpoint
    other = viewer.show_trace(path[::-1], "back", frame="jaw_tip")
    a, b = viewer.objects["alpha5/traces/straight"], viewer.objects["alpha5/traces/back"]
    assert a.color != b.color and b.params["frame"] == "jaw_tip" and len(other) == len(pts)
