"""Bad input, generated, through every command and the public API: never a traceback, never a
foreign exception. A command answers with a one-line error and exit 2, before any work; the API
raises the project's own exceptions (``alpha5_planner.exceptions.Alpha5Error``)."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

import alpha5_planner as a5
from alpha5_planner.cli import main
from alpha5_planner.exceptions import Alpha5Error, ConfigurationError, SceneError, TrajectoryError
from alpha5_planner.scene import OPTIONAL_FIELDS, REQUIRED_FIELDS, Obstacle, Scene

GOOD = {
    "point": {"position": [0.0, -0.02, 0.293]},
    "sphere": {"position": [0.2, 0.0, 0.1], "radius": 0.03},
    "box": {"position": [0.2, 0.0, 0.1], "size": [0.1, 0.1, 0.1]},
    "cylinder": {"position": [0.2, 0.0, 0.1], "radius": 0.02, "length": 0.2},
    "capsule": {"position": [0.2, 0.0, 0.1], "radius": 0.02, "length": 0.2},
    "halfspace": {"normal": [0, 0, 1], "offset": -0.3},
}
#: bad values for any field; each must be refused for every numeric field it lands in
BAD_VALUES = ["abc", float("nan"), float("inf"), -1.0, True, [1.0, 2.0], [float("nan")] * 3, {"x": 1}]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if math.isinf(v) else repr(v))
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return str(v)


def _obstacle_corpus():
    """(obstacle table) for every type x every field x every bad value that is not allowed."""
    for kind, good in GOOD.items():
        fields = [f for f in ("position", *REQUIRED_FIELDS[kind], "rpy", "velocity", "until") if not (kind == "halfspace" and f in ("position", "rpy", "velocity", "until"))]
        for f, bad in itertools.product(fields, BAD_VALUES):
            if f in ("until",) and bad == [1.0, 2.0]:
                pass
            if f == "offset" and isinstance(bad, float) and math.isfinite(bad):
                continue  # a negative offset is a valid half-space
            d = {"name": "o", "type": kind, **good, f: bad}
            yield pytest.param(d, id=f"{kind}-{f}-{bad!r}"[:60])
    yield pytest.param({"name": "m", "type": "mesh", "position": [0, 0, 0], "file": "x.stl", "scale": "0.001"}, id="mesh-scale-str")
    yield pytest.param({"name": "m", "type": "mesh", "position": [0, 0, 0], "file": 3}, id="mesh-file-int")
    yield pytest.param({"name": "o", "type": "sphere", "position": [0, 0, 0], "radius": 0.1, "until": "4"}, id="until-str")
    yield pytest.param({"name": "o", "type": "sphere", "position": [0, 0, 0]}, id="missing-radius")
    yield pytest.param({"name": "o", "type": "blob", "position": [0, 0, 0]}, id="unknown-type")
    yield pytest.param({"name": "", "type": "point", "position": [0, 0, 0]}, id="empty-name")
    yield pytest.param({"name": "o", "type": "point", "position": [0, 0, 0], "colour": "red"}, id="unknown-field")


@pytest.mark.parametrize("table", list(_obstacle_corpus()))
def test_every_bad_obstacle_field_is_a_scene_error(table, tmp_path):
    (tmp_path / "x.stl").write_text("solid x\nendsolid x\n")
    with pytest.raises(SceneError):
        Obstacle.from_dict(table, base_dir=tmp_path)
    # the same table as a TOML file, through the loader
    if "nan" not in repr(table) or True:
        body = "\n".join(f"{k} = {_toml_value(v)}" for k, v in table.items())
        f = tmp_path / "s.toml"
        f.write_text("[[obstacles]]\n" + body + "\n")
        with pytest.raises(SceneError):
            Scene.from_toml(f)


def test_nan_offset_is_refused_and_no_longer_hides_a_collision(robot, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[[obstacles]]\nname = "floor"\ntype = "halfspace"\nnormal = [0, 0, 1]\noffset = nan\n')
    with pytest.raises(SceneError, match="offset"):
        Scene.from_toml(f)


def test_mesh_size_limit_and_scale(tmp_path, monkeypatch):
    from alpha5_planner.scene import core as S

    stl = tmp_path / "big.stl"
    stl.write_bytes(b"solid x\n" + b" " * 2048 + b"endsolid x\n")
    monkeypatch.setattr(S, "MAX_MESH_BYTES", 1024)
    with pytest.raises(SceneError, match="MAX_MESH_BYTES"):
        Obstacle.from_dict({"name": "m", "type": "mesh", "position": [0, 0, 0], "file": str(stl)})
    for scale in ("0.001", -1.0, 0.0, float("nan"), [1, 2]):
        with pytest.raises(SceneError, match="scale"):
            Obstacle.from_dict({"name": "m", "type": "mesh", "position": [0, 0, 0], "file": str(stl), "scale": scale})


# -- the command line -----------------------------------------------------------------------------
def _files(tmp_path):
    (tmp_path / "latin1.toml").write_bytes(b'name = "caf\xe9"\n')
    (tmp_path / "latin1.json").write_bytes(b'{"path": [[0.1, 1.6, 2.2, 0]], "success": true, "x": "\xe9"}')
    (tmp_path / "latin1.csv").write_bytes(b"t,base,shoulder,elbow,wrist,v_base,v_shoulder,v_elbow,v_wrist\n0,\xe9\n")
    (tmp_path / "bad.toml").write_text("[[obstacles]\nname=")
    (tmp_path / "nan.toml").write_text('[[obstacles]]\nname = "w"\ntype = "halfspace"\nnormal = [0, 0, 1]\noffset = nan\n')
    (tmp_path / "until.toml").write_text('[[obstacles]]\nname = "f"\ntype = "sphere"\nposition = [0.2, 0, 0.1]\nradius = 0.02\n'
                                         'velocity = [0, 0.1, 0]\nuntil = "4"\n')
    (tmp_path / "scale.toml").write_text('[[obstacles]]\nname = "m"\ntype = "mesh"\nposition = [0, 0, 0]\nfile = "x.stl"\nscale = "mm"\n')
    (tmp_path / "x.stl").write_text("solid x\nendsolid x\n")
    (tmp_path / "folder").mkdir()
    good = [[0.0873, 1.5708, 2.1817, 0.0], [0.2618, 1.7453, 2.0944, 0.1745]]
    (tmp_path / "nosuccess.json").write_text(json.dumps({"path": good}))
    (tmp_path / "false.json").write_text(json.dumps({"path": good, "success": "false"}))
    (tmp_path / "failed.json").write_text(json.dumps({"path": good, "success": False, "status": "local minimum"}))
    (tmp_path / "nanpath.json").write_text('{"path": [[NaN, 1, 1, 1]], "success": true}')
    (tmp_path / "shape.json").write_text(json.dumps({"path": [[1, 2, 3]], "success": True}))
    (tmp_path / "list.json").write_text("[1, 2]")


Q_OK = ["0.0873", "1.5708", "2.1817", "0"]
Q_BAD = [["1", "2", "3"], ["1", "2", "3", "4", "5"], ["5", "90", "125", "0"], ["nan", "1", "1", "1"], ["a", "b", "c", "d"], ["1", "1", "inf", "1"]]
SCENE_BAD = ["missing.toml", "folder", "latin1.toml", "bad.toml", "nan.toml", "until.toml", "scale.toml"]
PLAN_BAD = ["missing.json", "folder", "latin1.json", "nosuccess.json", "false.json", "failed.json", "nanpath.json", "shape.json",
            "list.json", "latin1.csv"]


def _cli_corpus():
    plan = ["plan", "--start", *Q_OK, "--goal", "0.2618", "1.7453", "2.0944", "0.1745"]
    for flag, bad in itertools.product(("--start", "--goal"), Q_BAD):
        argv = list(plan)
        i = argv.index(flag)
        yield ["plan", *argv[1:i], flag, *bad, *argv[i + 5:]]
    for flag, bad in itertools.product(("--q",), Q_BAD):
        yield ["info", flag, *bad]
        yield ["view", flag, *bad, "--html", "o.html"]
    for s in SCENE_BAD:
        yield [*plan, "--scene", s]
        yield ["info", "--scene", s]
        yield ["view", "--scene", s, "--html", "o.html"]
        yield ["react", "--start", *Q_OK, "--goal", "0.2618", "1.7453", "2.0944", "0.1745", "--scene", s, "--simulate",
               "--record", "r.csv"]
    for p in PLAN_BAD:
        yield ["replay", p, "--emulator", "--record", "r.csv"]
    for p in ("missing.json", "folder", "latin1.json", "nanpath.json", "shape.json", "list.json"):
        yield ["view", "--path", p, "--html", "o.html"]
    yield ["view", "--trajectory", "latin1.csv", "--html", "o.html"]
    yield ["view", "--recording", "latin1.csv", "--html", "o.html"]
    yield ["view", "--html", "nowhere/o.html"]
    yield ["replay", "latin1.csv", "--emulator", "--record", "r.csv"]
    yield ["bench", "--out", "nowhere/b.json", "--quick"]
    yield ["bench", "--workers", "0", "--quick"]
    yield ["bench", "--limit", "-1", "--quick"]
    for opt in (["--seed", "-1"], ["--seed", "x"], ["--max-iterations", "0"], ["--max-iterations", "-5"], ["--rate", "0"],
                ["--rate", "nan"], ["--method", "nope"], ["--out", "nowhere/p.json"], ["--out", "folder"],
                ["--plot", "nowhere/p.png"], ["--trajectory-out", "nowhere/t.csv"], ["--gains", "1", "2"]):
        yield [*plan, *opt]
    yield ["plan", "--start", *Q_OK, "--goal", *Q_OK, "--deg", "--start", "400", "0", "0", "0"]
    for port in ("99999", "-1", "http"):
        yield ["emulate", "--tcp", port]
    yield ["emulate", "--initial-q", "1", "2"]
    yield ["replay", "missing.json", "--emulator", "--record", "nowhere/r.csv"]
    yield ["demo", "--seed", "-1"]
    yield ["nosuchcommand"]


@pytest.mark.parametrize("argv", list(_cli_corpus()), ids=lambda a: " ".join(a)[:80])
def test_bad_command_line_is_a_one_line_error_with_exit_2(argv, tmp_path, monkeypatch, capsys):
    _files(tmp_path)
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as e:  # argparse: usage, then one "alpha5 ...: error: ..." line
        code = e.code
    out, err = capsys.readouterr()
    assert code == 2, (code, out, err)
    assert "Traceback" not in err + out
    last = err.strip().splitlines()[-1]
    assert last.startswith("alpha5") and ("error" in last or "refused" in last), err
    assert not (tmp_path / "r.csv").exists() and not (tmp_path / "o.html").exists()  # checked before any work


# -- the public API -------------------------------------------------------------------------------
def _api_corpus(robot):
    scene = Scene([Obstacle.sphere("fish", (-0.2, -0.12, 0.2), 0.03)])
    cm = a5.CollisionModel(robot, scene)
    q0, q1 = np.radians([5, 90, 125, 0]), np.radians([35, 110, 100, 40])
    bad_q = [[1, 2], [1, 2, 3, 4, 5], "abcd", None, [np.nan, 1, 1, 1], [[1, 2, 3, 4]], {"a": 1}]
    for q in bad_q:
        # a NaN joint is not checked on the hot path: Coal then reports a collision (conservative)
        yield f"in_collision({q!r})", lambda q=q: cm.in_collision(q) if np.shape(q) != (4,) else robot.check_q(q)
        yield f"min_distance({q!r})", lambda q=q: cm.min_distance(q) if np.shape(q) != (4,) else robot.check_q(q)
        yield f"distances({q!r})", lambda q=q: cm.distances(q) if np.shape(q) != (4,) else robot.check_q(q)
        yield f"is_valid({q!r})", lambda q=q: cm.is_valid(q) if np.shape(q) != (4,) else robot.check_q(q)
        yield f"plan start {q!r}", lambda q=q: a5.plan(robot, scene, q, q1)
        yield f"plan goal {q!r}", lambda q=q: a5.plan(robot, scene, q0, q)
        yield f"Kinematics.update({q!r})", lambda q=q: a5.Kinematics(robot).update(q)
    yield "plan degrees", lambda: a5.plan(robot, scene, [5, 90, 125, 0], [35, 110, 100, 40])
    yield "plan seed -1", lambda: a5.plan(robot, scene, q0, q1, seed=-1)
    yield "plan seed str", lambda: a5.plan(robot, scene, q0, q1, seed="1")
    yield "plan check_resolution -1", lambda: a5.plan(robot, scene, q0, q1, check_resolution=-1)
    yield "plan check_resolution 0", lambda: a5.plan(robot, scene, q0, q1, check_resolution=0)
    yield "plan check_resolution nan", lambda: a5.plan(robot, scene, q0, q1, check_resolution=float("nan"))
    yield "plan method", lambda: a5.plan(robot, scene, q0, q1, method="rrt*")
    yield "plan option", lambda: a5.plan(robot, scene, q0, q1, options={"nope": 1})
    yield "plan options type", lambda: a5.plan(robot, scene, q0, q1, options=3)
    yield "plan scene type", lambda: a5.plan(robot, "tank.toml", q0, q1)
    yield "plan on_invalid", lambda: a5.plan(robot, scene, q0, q1, on_invalid="ignore")
    tt = a5.planning.timed_trajectory
    yield "timed degrees", lambda: tt(robot, scene, [[5, 90, 125, 0], [35, 110, 100, 40]])
    yield "timed shape", lambda: tt(robot, scene, [[1, 2, 3]])
    yield "timed empty", lambda: tt(robot, scene, [])
    yield "timed nan", lambda: tt(robot, scene, [q0, [np.nan] * 4])
    yield "timed str", lambda: tt(robot, scene, "path")
    yield "timed resolution", lambda: tt(robot, scene, [q0, q1], resolution=-1)
    yield "timed margin", lambda: tt(robot, scene, [q0, q1], margin=float("nan"))
    yield "timed rate", lambda: tt(robot, scene, [q0, q1], rate_hz=0)
    yield "time_parameterize shape", lambda: a5.time_parameterize([[1, 2]])
    yield "time_parameterize method", lambda: a5.time_parameterize([q0, q1], method="magic")
    yield "check_path shape", lambda: cm.check_path([[1, 2]])
    yield "check_path nan", lambda: cm.check_path([q0, [np.nan] * 4])
    yield "Scene.from_dict list", lambda: Scene.from_dict([1, 2])
    yield "Scene.from_dict key", lambda: Scene.from_dict({"obstacle": []})
    yield "Scene.from_toml missing", lambda: Scene.from_toml("/nonexistent.toml")
    yield "Scene.from_toml folder", lambda: Scene.from_toml("/tmp")
    yield "Scene.obstacle", lambda: scene.obstacle("nope")
    yield "Scene.move nan", lambda: scene.move("fish", [np.nan, 0, 0])
    yield "Scene.add duplicate", lambda: Scene([Obstacle.point("a", (0, 0, 0)), Obstacle.point("a", (0, 0, 0))])
    yield "sphere radius str", lambda: Obstacle.sphere("s", (0, 0, 0), "0.1")
    yield "box size", lambda: Obstacle.box("b", (0, 0, 0), (0.1, -0.1, 0.1))
    yield "halfspace zero normal", lambda: Obstacle.halfspace("h", (0, 0, 0), 0.0)
    yield "halfspace nan offset", lambda: Obstacle.halfspace("h", (0, 0, 1), float("nan"))
    yield "frame", lambda: a5.Kinematics(robot).update(q0).frame_position("nope")
    yield "check_plan_file", lambda: a5.planning.check_plan_file("/nonexistent.json")
    yield "datasheet_ik shape", lambda: a5.datasheet_ik([1, 2])


def test_bad_api_calls_raise_the_projects_exceptions(robot):
    foreign = []
    for label, call in _api_corpus(robot):
        try:
            call()
        except Alpha5Error:
            continue
        except Exception as e:  # noqa: BLE001 - the point of the test
            foreign.append(f"{label}: {type(e).__name__}: {str(e)[:100]}")
            continue
        foreign.append(f"{label}: no error")
    assert not foreign, "\n".join(foreign)


def test_a_nan_joint_reads_as_a_collision_never_as_free(robot):
    cm = a5.CollisionModel(robot, Scene([Obstacle.sphere("fish", (-0.2, -0.12, 0.2), 0.03)]))
    assert cm.in_collision([np.nan, 1.0, 1.0, 1.0]) and cm.min_distance([np.nan, 1.0, 1.0, 1.0]) <= 0.0
    with pytest.raises(ConfigurationError):
        cm.is_valid([np.nan, 1.0, 1.0, 1.0])


def test_timed_trajectory_refuses_a_path_through_a_sphere(robot):
    q0, q1 = np.radians([5, 90, 125, 0]), np.radians([5, 195, 66, 0])
    mid = a5.Kinematics(robot).update((q0 + q1) / 2).frame_position("ee")
    scene = Scene([Obstacle.sphere("fish", mid, 0.03)])
    cm = a5.CollisionModel(robot, scene)
    assert not cm.in_collision(q0) and not cm.in_collision(q1)
    assert not cm.check_path([q0, q1]).ok  # the straight path goes through the fish
    with pytest.raises(TrajectoryError, match="fish"):
        a5.planning.timed_trajectory(robot, scene, [q0, q1])
    traj, how = a5.planning.timed_trajectory(robot, None, [q0, q1])  # without the fish it is timed
    assert how in ("toppra", "toppra-dense", "trapezoid") and traj.duration > 0


def test_timed_trajectory_refuses_degrees_and_suggests_radians(robot):
    with pytest.raises(ConfigurationError, match="radians"):
        a5.planning.timed_trajectory(robot, None, [[5, 90, 125, 0], [5, 195, 66, 0]])


def test_plan_file_success_must_be_true(tmp_path):
    good = [[0.0873, 1.5708, 2.1817, 0.0]]
    for doc in ({"path": good}, {"path": good, "success": "false"}, {"path": good, "success": "true"}, {"path": good, "success": 1}):
        f = tmp_path / "p.json"
        f.write_text(json.dumps(doc))
        with pytest.raises(TrajectoryError, match="success"):
            a5.planning.check_plan_file(f)
    f.write_text(json.dumps({"path": good, "success": True}))
    assert a5.planning.check_plan_file(f)["path"] == good


@pytest.mark.parametrize("argv,message", [
    (["plan", "--start", "5", "90", "125", "0", "1", "--goal", "5", "195", "66", "0", "--deg"], "expected 4 joint values"),
    (["plan", "--start", "5", "90", "125", "0", "--goal", "5", "195", "66", "0"], "add --deg"),
    (["info", "--q", "5", "90", "125", "0"], "add --deg"),
    (["info", "--scene", "folder"], "is a folder"),
    (["plan", "--start", *Q_OK, "--goal", *Q_OK, "--out", "nowhere/p.json"], "does not exist (create it first)"),
    (["replay", "nosuccess.json", "--emulator", "--record", "r.csv"], "'success' is missing"),
    (["replay", "false.json", "--emulator", "--record", "r.csv"], "'success' is 'false'"),
    (["info", "--scene", "latin1.toml"], "not UTF-8"),
    (["info", "--scene", "nan.toml"], "'offset' must be a finite number"),
    (["emulate", "--tcp", "99999"], "0..65535"),
])
def test_the_error_says_what_was_wrong(argv, message, tmp_path, monkeypatch, capsys):
    _files(tmp_path)
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and message in err.strip().splitlines()[-1], err


def test_a_failing_plot_after_a_completed_replay_keeps_the_recording(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    good = [[0.0873, 1.5708, 2.1817, 0.0], [0.1, 1.58, 2.17, 0.01]]
    (tmp_path / "p.json").write_text(json.dumps({"path": good, "success": True, "status": "success", "scene": None}))
    code = main(["replay", "p.json", "--emulator", "--record", "r.csv", "--plot", "r.unknown-format", "--npz"])
    err = capsys.readouterr().err
    assert code == 1 and "the run is recorded in r.csv, but the plot r.unknown-format could not be written" in err
    from alpha5_planner.bridge.recording import load_recording

    assert len(load_recording(tmp_path / "r.csv")) > 5 and (tmp_path / "r.npz").is_file()  # kept, and the export done


# -- issue 29: inputs that were silently accepted, crashed or exhausted memory --------------------
def _sphere(**extra):
    return {"name": "o", "type": "sphere", "position": [0.2, 0.0, 0.1], "radius": 0.03, **extra}


@pytest.mark.parametrize("table,field", [
    ({"name": "h", "type": "halfspace", "normal": [0, 0, 1], "offset": -0.3, "velocity": [0, 0, 0.1]}, "velocity"),
    ({"name": "h", "type": "halfspace", "normal": [0, 0, 1], "offset": -0.3, "position": [0, 0, 1]}, "position"),
    ({"name": "h", "type": "halfspace", "normal": [0, 0, 1], "offset": -0.3, "until": 3.0}, "until"),
    ({"name": "h", "type": "halfspace", "normal": [0, 0, 1], "offset": -0.3, "rpy": [0.1, 0, 0]}, "rpy"),
    (_sphere(until=4.0), "until"),
    (_sphere(radius=1e300), "radius"),
    (_sphere(radius=101.0), "radius"),
    ({"name": "b", "type": "box", "position": [0, 0, 0], "size": [0.1, 1e300, 0.1]}, "size"),
    ({"name": "c", "type": "capsule", "position": [0, 0, 0], "radius": 0.02, "length": 1e300}, "length"),
    (_sphere(position=[1e300, 0, 0]), "position"),
    (_sphere(velocity=[1e300, 0, 0]), "velocity"),
    ({"name": "h", "type": "halfspace", "normal": [0, 0, 1], "offset": -1e300}, "offset"),
], ids=lambda v: v if isinstance(v, str) else f"{v['type']}-{sorted(set(v) - {'name', 'type'})}")
def test_silently_accepted_obstacle_fields_are_refused_naming_the_field(table, field):
    with pytest.raises(SceneError, match=f"'{field}'") as e:
        Obstacle.from_dict(table)
    assert "must" in str(e.value) or "not allowed" in str(e.value) or "needs" in str(e.value)


def test_sizes_up_to_the_documented_bound_are_accepted():
    from alpha5_planner.scene import MAX_EXTENT

    assert Obstacle.from_dict(_sphere(radius=MAX_EXTENT)).geometry.radius == MAX_EXTENT
    assert Obstacle.from_dict(_sphere(velocity=[0, 0.1, 0], until=4.0)).until == 4.0


def test_duplicate_fish_names_are_refused(tmp_path):
    f = tmp_path / "s.toml"
    fish = '[[fish]]\nname = "cod"\nposition = [0.25, 0.0, -0.05]\n'
    f.write_text("obstacles = []\n" + fish + fish)
    with pytest.raises(SceneError, match="two \\[\\[fish\\]\\] are named 'cod'"):
        Scene.from_toml(f)


def _cloud_table(tmp_path, pts=None, **extra):
    np.save(tmp_path / "c.npy", np.array([[0.3, 0.0, 0.1], [0.32, 0.0, 0.1]]) if pts is None else pts)
    return {"name": "sonar", "type": "pointcloud", "file": "c.npy", "resolution": 0.01, **extra}


@pytest.mark.parametrize("scale", [0, 0.0, -1, -1.0, "2", True, [1, 0, 1], float("nan")])
def test_a_cloud_scale_must_be_positive(tmp_path, scale):
    with pytest.raises(SceneError, match="'scale'"):
        Obstacle.from_dict(_cloud_table(tmp_path, scale=scale), base_dir=tmp_path)


def test_a_cloud_scale_of_three_numbers_is_accepted_as_the_docs_say(tmp_path):
    o = Obstacle.from_dict(_cloud_table(tmp_path, scale=[1, 1, 1]), base_dir=tmp_path)
    o2 = Obstacle.from_dict(_cloud_table(tmp_path, scale=[2, 1, 1]), base_dir=tmp_path)
    assert o.spec["_points"] == 2 and o2.spec["_points"] == 2
    # the scale is applied per axis: x doubled puts the voxels 0.6 m out
    assert np.max(np.array(o2.geometry.toBoxes())[:, 0]) > 0.55 > np.max(np.array(o.geometry.toBoxes())[:, 0])


def test_a_truncated_pcd_is_refused(tmp_path):
    head = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n"
    (tmp_path / "short.pcd").write_text(head + "0.3 0 0.1\n0.31 0 0.1\n")  # the third point is missing
    (tmp_path / "cut.pcd").write_text(head + "0.3 0 0.1\n0.31 0 0.1\n0.32 0\n")  # the third is cut short
    for name in ("short.pcd", "cut.pcd"):
        with pytest.raises(SceneError, match="truncated PCD"):
            Obstacle.from_dict({"name": "s", "type": "pointcloud", "file": name, "resolution": 0.01}, base_dir=tmp_path)
    (tmp_path / "ok.pcd").write_text(head + "0.3 0 0.1\n0.31 0 0.1\n0.32 0 0.1\n")
    assert Obstacle.from_dict({"name": "s", "type": "pointcloud", "file": "ok.pcd", "resolution": 0.01},
                              base_dir=tmp_path).spec["_points"] == 3


_FAR_CLOUD = """
import sys, numpy as np
from alpha5_planner.exceptions import SceneError
from alpha5_planner.robot import load_robot
from alpha5_planner.collision import CollisionModel
from alpha5_planner.scene import Scene
try:
    scene = Scene.from_toml(sys.argv[1])
except SceneError as e:
    print("refused:", e)
    sys.exit(3)
print(CollisionModel(load_robot(), scene).min_distance(np.array([0.0, 1.5, 1.5, 0.0])))
"""


@pytest.mark.parametrize("voxels,refused", [(33000, True), pytest.param(1e6, True, marks=pytest.mark.slow),
                                            pytest.param(-40000, True, marks=pytest.mark.slow),
                                            pytest.param(31000, False, marks=pytest.mark.slow)])
def test_a_cloud_the_octree_cannot_hold_is_refused_at_load_not_a_segfault(tmp_path, voxels, refused):
    # Coal's octree keys are 16 bits: a cloud whose points lie beyond 32,768 voxels of its origin
    # killed the process with SIGSEGV at the first distance query (rc -11). In a subprocess, so a
    # segfault cannot take pytest down.
    import subprocess
    import sys

    np.save(tmp_path / "far.npy", np.array([[voxels * 0.01, 0.0, 0.0]]))
    (tmp_path / "s.toml").write_text('[[obstacles]]\nname = "sonar"\ntype = "pointcloud"\nfile = "far.npy"\nresolution = 0.01\n')
    r = subprocess.run([sys.executable, "-c", _FAR_CLOUD, str(tmp_path / "s.toml")], capture_output=True, text=True, timeout=120)
    if refused:
        assert r.returncode == 3, (r.returncode, r.stderr[-500:])
        assert "sonar" in r.stdout and "32000 voxels" in r.stdout and "resolution" in r.stdout
    else:
        assert r.returncode == 0, (r.returncode, r.stderr[-500:])


def test_memory_is_bounded_trajectories_longer_than_the_limit_are_refused(tmp_path):
    from alpha5_planner.trajectory import MAX_DURATION, MAX_SAMPLES, Trajectory, time_parameterize

    q0, q1 = np.radians([5, 90, 125, 0]), np.radians([35, 110, 100, 40])
    # a speed fraction of 1e-5 (replay's slow trapezoid, toppra alike): refused before allocating
    for method in ("trapezoid", "toppra"):
        with pytest.raises(TrajectoryError, match="MAX_DURATION"):
            time_parameterize([q0, q1], v_max=np.full(4, 1e-5), method=method)
    with pytest.raises(TrajectoryError, match="MAX_SAMPLES"):  # a rate of 1 MHz
        time_parameterize([q0, q1], rate_hz=1e6)
    traj = time_parameterize([q0, q1])
    with pytest.raises(TrajectoryError, match="MAX_SAMPLES"):
        traj.sample(1e6)
    # a CSV with t = 1e6 s
    f = tmp_path / "long.csv"
    f.write_text(",".join(a5.trajectory.CSV_COLUMNS) + "\n0,0.1,1.6,2.2,0,0,0,0,0\n1e6,0.1,1.6,2.2,0,0,0,0,0\n")
    with pytest.raises(TrajectoryError, match="MAX_DURATION"):
        Trajectory.from_csv(f)
    assert MAX_DURATION * 100 <= MAX_SAMPLES  # an hour at 100 Hz fits


@pytest.mark.parametrize("argv,message", [
    (["pick", "--fish", "0.25", "0", "-0.05", "--drop", "0", "-0.25", "0", "--rate", "1e6"], "--rate"),
    (["pick", "--fish", "0.25", "0", "-0.05", "--drop", "0", "-0.25", "0", "--rate", "0"], "--rate"),
])
def test_pick_rate_is_bounded(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize("distance", ["1e-9", "0", "-0.04", "5", "nan"])
def test_pick_approach_distance_is_bounded_not_an_index_error(distance, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["pick", "--fish", "0.25", "0", "-0.05", "--drop", "0", "-0.25", "0", f"--approach-distance={distance}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--approach-distance must be between 0.005 and 0.2 m" in err and "Traceback" not in err


def test_pick_options_are_bounded_in_the_api(robot):
    from alpha5_planner.task.pick import Fish, PickOptions, pick

    fish = Fish(position=[0.25, 0.0, -0.05])
    for bad in ({"approach_distance": 1e-9}, {"retreat_distance": 0.0}, {"drop_retreat_distance": 10.0},
                {"approach_distance": True}, {"rate_hz": 1e6}, {"rate_hz": 0.0}):
        with pytest.raises(ConfigurationError, match=next(iter(bad))):
            pick(robot, None, fish, [0.0, -0.25, 0.0], options=PickOptions(**bad))


@pytest.mark.parametrize("doc,message", [
    ({"path": [["1.5", 1.6, 2.2, 0.0]], "success": True}, 'value 0 is "1.5"'),
    ({"path": [[0.1, True, 2.2, 0.0]], "success": True}, "value 1 is true"),
    ({"path": [[0.1, 1.6, None, 0.0]], "success": True}, "value 2 is null"),
    ({"path": "[[0.1, 1.6, 2.2, 0]]", "success": True}, "'path' must be a list of waypoints"),
    ({"path": [[0.1, 1.6, 2.2, 0.0]], "success": True, "status": "local minimum"}, '\'status\' is "local minimum"'),
])
def test_a_plan_file_that_lies_or_is_not_numbers_is_refused(doc, message, tmp_path):
    f = tmp_path / "p.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(TrajectoryError, match=message):
        a5.planning.check_plan_file(f)
    doc.pop("status", None)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for w in doc["path"] if isinstance(w, list) for v in w) \
            and isinstance(doc["path"], list):
        f.write_text(json.dumps({**doc, "status": "success"}))
        assert a5.planning.check_plan_file(f)["success"] is True


def _issue29_files(tmp_path):
    good = [[0.0873, 1.5708, 2.1817, 0.0], [0.2618, 1.7453, 2.0944, 0.1745]]
    (tmp_path / "p.json").write_text(json.dumps({"path": good, "success": True, "status": "success", "scene": None}))
    (tmp_path / "str.json").write_text(json.dumps({"path": good, "success": True, "status": "success", "scene": "tank.toml"}))
    (tmp_path / "lie.json").write_text(json.dumps({"path": good, "success": True, "status": "local minimum", "scene": None}))
    (tmp_path / "text.json").write_text(json.dumps({"path": [["1.5", 1.6, 2.2, 0.0]], "success": True, "scene": None}))
    (tmp_path / "long.csv").write_text(",".join(a5.trajectory.CSV_COLUMNS) + "\n0,0.0873,1.5708,2.1817,0,0,0,0,0\n"
                                       "1e6,0.0873,1.5708,2.1817,0,0,0,0,0\n")
    (tmp_path / "s.toml").write_text('[[obstacles]]\nname = "h"\ntype = "halfspace"\nnormal = [0, 0, 1]\noffset = -0.3\n'
                                     'velocity = [0, 0, 0.1]\n')


ISSUE29_CLI = [
    (["replay", "p.json", "--emulator", "--record", "r.csv", "--speed-fraction", "1e-5"],
     "--speed-fraction 1e-05 is outside the allowed range [0.05, 1]"),
    (["replay", "long.csv", "--emulator", "--record", "r.csv"], "MAX_DURATION"),
    (["replay", "str.json", "--emulator", "--record", "r.csv"], "'scene' must be null"),
    (["replay", "lie.json", "--emulator", "--record", "r.csv"], "'status' is \"local minimum\""),
    (["replay", "text.json", "--emulator", "--record", "r.csv"], 'is "1.5"'),
    (["pick", "--fish", "0.25", "0", "-0.05", "--drop", "0", "-0.25", "0", "--rate", "1e6"], "--rate"),
    (["pick", "--fish", "0.25", "0", "-0.05", "--drop", "0", "-0.25", "0", "--approach-distance", "1e-9"], "--approach-distance"),
    (["info", "--scene", "s.toml"], "'velocity' is not allowed"),
    (["plan", "--start", *Q_OK, "--goal", *Q_OK, "--time-limit", "0"], "--time-limit"),
]


@pytest.mark.parametrize("argv,message", ISSUE29_CLI, ids=lambda a: " ".join(a)[:60] if isinstance(a, list) else None)
def test_issue29_inputs_are_one_line_errors_with_exit_2(argv, message, tmp_path, monkeypatch, capsys):
    _issue29_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err and "Traceback" not in err, err
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.slow
@pytest.mark.parametrize("argv,message", ISSUE29_CLI, ids=lambda a: " ".join(a)[:60] if isinstance(a, list) else None)
def test_issue29_inputs_in_a_subprocess_end_neither_in_a_crash_nor_a_hang(argv, message, tmp_path):
    import subprocess
    import sys

    _issue29_files(tmp_path)
    r = subprocess.run([sys.executable, "-m", "alpha5_planner", *argv], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr[-800:])
    assert message in r.stderr and "Traceback" not in r.stderr


# -- issue 29's last gaps: sizes checked before anything is allocated -------------------------------


def _huge_clouds(tmp_path):
    """Point cloud files whose headers declare more points than scene.octree.MAX_POINTS
    (a few bytes each: the count is refused before a point is read or allocated)."""
    (tmp_path / "huge.pcd").write_text("VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                                       "WIDTH 1000000000\nHEIGHT 1\nPOINTS 1000000000\nDATA ascii\n0.3 0 0.1\n")
    (tmp_path / "huge.ply").write_text("ply\nformat ascii 1.0\nelement vertex 1000000000\nproperty float x\n"
                                       "property float y\nproperty float z\nend_header\n0.3 0 0.1\n")
    with open(tmp_path / "huge.npy", "wb") as f:  # a header of 10^9 x 3 doubles (24 GB), no data
        np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": (10**9, 3)})
    for ext in ("pcd", "ply", "npy"):
        (tmp_path / f"huge_{ext}.toml").write_text(
            f'[[obstacles]]\nname = "sonar"\ntype = "pointcloud"\nfile = "huge.{ext}"\nresolution = 0.01\n')


@pytest.mark.parametrize("ext", ["pcd", "ply", "npy"])
def test_a_cloud_declaring_more_points_than_the_maximum_is_refused_before_reading(tmp_path, ext):
    from alpha5_planner.scene.octree import MAX_POINTS

    _huge_clouds(tmp_path)
    with pytest.raises(SceneError, match=f"declares 1000000000 points; at most {MAX_POINTS:,} are read"):
        Obstacle.from_dict({"name": "s", "type": "pointcloud", "file": f"huge.{ext}", "resolution": 0.01},
                           base_dir=tmp_path)


def test_a_cloud_file_larger_than_the_maximum_is_refused(tmp_path, monkeypatch):
    from alpha5_planner.scene import octree as pointcloud

    monkeypatch.setattr(pointcloud, "MAX_FILE_BYTES", 64)
    np.save(tmp_path / "c.npy", np.zeros((10, 3)) + [0.3, 0.0, 0.1])  # 128 header bytes + 240
    with pytest.raises(SceneError, match="is 368 bytes; at most 64 are read"):
        pointcloud.read_points(tmp_path / "c.npy")


def test_densify_refuses_more_samples_than_its_maximum():
    from alpha5_planner.collision.model import MAX_DENSE_SAMPLES, densify

    path = np.array([[0.0, 0.0, 0.0, 0.0], [1e6, 0.0, 0.0, 0.0]])  # 1e6 rad: ~2e11 samples at 2 mm (1.6 TB)
    with pytest.raises(ConfigurationError, match=f"at most {MAX_DENSE_SAMPLES:,} are made"):
        densify(path)
    for res in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigurationError, match="resolution positive"):
            densify(path[:, :] * 0, res)
    assert len(densify(np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]))) > 2  # a real path as before


TAIL_CLI = [
    *[(["info", "--scene", f"huge_{ext}.toml"], "declares 1000000000 points") for ext in ("pcd", "ply", "npy")],
    (["replay", "p.json", "--emulator", "--record", "r.csv", "--start-tolerance", "90", "--deg"], "--start-tolerance"),
    (["replay", "p.json", "--emulator", "--record", "r.csv", "--settle-timeout", "1e9"], "--settle-timeout"),
    *[(["react", "--start", "60", "110", "100", "0", "--goal", "130", "110", "100", "0", "--deg", "--scene", "s2.toml",
        "--simulate", "--record", "r.csv", flag, value], flag)
      for flag, value in (("--hold-timeout", "inf"), ("--timeout", "1e9"), ("--lead", "5"), ("--horizon", "0"),
                          ("--lookahead", "1e9"), ("--stuck-window", "0"), ("--margin", "1"), ("--speed-fraction", "2"),
                          ("--start-tolerance", "90"))],
    *[(["teleop", "--scene", "s2.toml", "--script", "cmd.csv", "--simulate", "--start", "60", "110", "100", "0", "--deg",
        "--record", "r.csv", flag, value], flag)
      for flag, value in (("--horizon", "100"), ("--margin", "1"), ("--self-margin", "0"), ("--lead", "0.5"),
                          ("--input-timeout", "1e9"), ("--max-speed", "0.5"), ("--start-tolerance", "90"))],
]


def _tail_files(tmp_path):
    _issue29_files(tmp_path)
    _huge_clouds(tmp_path)
    (tmp_path / "s2.toml").write_text("obstacles = []\n")
    (tmp_path / "cmd.csv").write_text("t,mode,v1,v2,v3,v4,jaws,deadman\n0,joint,0,0,0,0,0,1\n")


def _one_line_exit_2(code, err):
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("argv,message", TAIL_CLI, ids=lambda a: " ".join(a)[:60] if isinstance(a, list) else None)
def test_issue29_tail_inputs_are_one_line_errors_with_exit_2(argv, message, tmp_path, monkeypatch, capsys):
    _tail_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    _one_line_exit_2(code, err)
    assert message in err, err
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.slow
@pytest.mark.parametrize("argv,message", TAIL_CLI, ids=lambda a: " ".join(a)[:60] if isinstance(a, list) else None)
def test_issue29_tail_inputs_in_a_subprocess_are_one_line_and_exit_2(argv, message, tmp_path):
    import subprocess
    import sys

    _tail_files(tmp_path)
    r = subprocess.run([sys.executable, "-m", "alpha5_planner", *argv], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    _one_line_exit_2(r.returncode, r.stderr)
    assert message in r.stderr, r.stderr
