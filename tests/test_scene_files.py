"""A scene is its TOML and every file it references: the plan's scene fingerprint covers them all
(a point cloud replaced after planning fails the scene check), and no output of any command may
overwrite an input (the plan, the scene, a file the scene references)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from alpha5_planner.cli import main
from alpha5_planner.exceptions import ConfigurationError, ExecutionError
from alpha5_planner.execution import check_plan_scene, scene_files, scene_fingerprint

CLOUD = np.array([[0.3, 0.0, 0.1], [0.32, 0.0, 0.1], [0.34, 0.0, 0.1]])


def _scene(tmp_path):
    np.save(tmp_path / "scan.npy", CLOUD)
    (tmp_path / "s.toml").write_text(
        '[[obstacles]]\nname = "sonar"\ntype = "pointcloud"\nfile = "scan.npy"\nresolution = 0.01\n'
        '[[obstacles]]\nname = "ball"\ntype = "sphere"\nposition = [0.2, 0.2, 0.1]\nradius = 0.02\n'
    )
    return tmp_path / "s.toml"


def test_the_fingerprint_records_every_referenced_file(tmp_path):
    s = _scene(tmp_path)
    assert scene_files(s) == [("sonar", tmp_path / "scan.npy")]
    fp = scene_fingerprint(s)
    assert [f["obstacle"] for f in fp["files"]] == ["sonar"] and len(fp["files"][0]["sha256"]) == 64
    assert "referenced files" in check_plan_scene({"scene": fp}, s)


def test_a_point_cloud_replaced_after_planning_fails_the_scene_check(tmp_path):
    s = _scene(tmp_path)
    doc = {"scene": scene_fingerprint(s)}
    np.save(tmp_path / "scan.npy", CLOUD + [0.0, 0.3, 0.0])  # moved 30 cm; the TOML is unchanged
    with pytest.raises(ExecutionError, match="obstacle 'sonar'.s file .* is not the one the plan was planned with"):
        check_plan_scene(doc, s)
    assert check_plan_scene(doc, s, no_scene_check=True).startswith("scene check skipped")


def test_a_plan_that_records_only_the_toml_is_refused_for_a_scene_with_files(tmp_path):
    s = _scene(tmp_path)
    fp = scene_fingerprint(s)
    del fp["files"]  # a plan written before plan files recorded them
    with pytest.raises(ExecutionError, match="references files .* does not record"):
        check_plan_scene({"scene": fp}, s)


@pytest.mark.parametrize("recorded", ["tank.toml", 3, ["a"], {"path": "x"}, {"sha256": 5}, {"sha256": "ab", "files": "x"},
                                      {"sha256": "ab", "files": [3]}])
def test_a_malformed_recorded_scene_is_refused_not_an_attribute_error(tmp_path, recorded):
    s = _scene(tmp_path)
    with pytest.raises(ExecutionError, match="its 'scene' must be null"):
        check_plan_scene({"scene": recorded}, s)


def _plan_file(tmp_path, s):
    good = [[0.0873, 1.5708, 2.1817, 0.0], [0.2618, 1.7453, 2.0944, 0.1745]]
    (tmp_path / "p.json").write_text(json.dumps({"path": good, "success": True, "status": "success",
                                                 "scene": scene_fingerprint(s)}))
    return tmp_path / "p.json"


Q = ["0.0873", "1.5708", "2.1817", "0"]
G = ["0.2618", "1.7453", "2.0944", "0.1745"]


@pytest.mark.parametrize("argv", [
    ["plan", "--scene", "s.toml", "--start", *Q, "--goal", *G, "--out", "scan.npy"],
    ["plan", "--scene", "s.toml", "--start", *Q, "--goal", *G, "--trajectory-out", "s.toml"],
    ["plan", "--scene", "s.toml", "--start", *Q, "--goal", *G, "--out", "o.json", "--plot", "./o.json"],
    ["pick", "--scene", "s.toml", "--fish", "0.25", "0", "-0.05", "--drop", "0", "-0.25", "0", "--out", "scan.npy"],
    ["pick", "--scene", "s.toml", "--fish", "0.25", "0", "-0.05", "--drop", "0", "-0.25", "0", "--emulator",
     "--record", "s.toml"],
    ["view", "--scene", "s.toml", "--html", "scan.npy"],
    ["view", "--scene", "s.toml", "--path", "p.json", "--html", "p.json"],
    ["replay", "p.json", "--scene", "s.toml", "--emulator", "--record", "scan.npy"],
    ["replay", "p.json", "--scene", "s.toml", "--emulator", "--record", "r.csv", "--plot", "scan.npy"],
    ["react", "--scene", "s.toml", "--start", *Q, "--goal", *G, "--simulate", "--record", "scan.npy"],
], ids=lambda a: " ".join(a[:1] + a[-2:]))
def test_no_output_overwrites_an_input(argv, tmp_path, monkeypatch, capsys):
    s = _scene(tmp_path)
    _plan_file(tmp_path, s)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and ("input" in err or "overwrite" in err), err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # nothing written, nothing changed


def test_the_helper_sees_the_same_file_by_another_name(tmp_path):
    from alpha5_planner.commands._common import refuse_overwriting_inputs

    s = _scene(tmp_path)
    (tmp_path / "sub").mkdir()
    with pytest.raises(ConfigurationError, match="obstacle 'sonar' file"):
        refuse_overwriting_inputs({"--out": tmp_path / "sub" / ".." / "scan.npy"}, {}, s)
    (tmp_path / "link.npy").hardlink_to(tmp_path / "scan.npy")
    with pytest.raises(ConfigurationError, match="never overwrites an input"):
        refuse_overwriting_inputs({"--out": tmp_path / "link.npy"}, {}, s)
    refuse_overwriting_inputs({"--out": tmp_path / "new.json", "--plot": None}, {"the plan": tmp_path / "p.json"}, s)
