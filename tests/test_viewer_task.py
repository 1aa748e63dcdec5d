"""The viewer takes every output of the pick task (issue 24): a task CSV with its jaw column, a
pick's recording (its first rows have no arm values: the jaws move to their opening before the
arm is read), the scene's [[fish]] and [drop] tables, and it says when a plan is shown in another
scene than it was planned in. What is drawn is read back from ``Viewer.objects`` and the recorded
animation's poses (no browser)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.cli import main
from alpha5_planner.scene import Obstacle, Scene
from alpha5_planner.viewer import Viewer
from alpha5_planner.viewer.pick import finger_paths

Q0 = np.radians([60.0, 110.0, 100.0, 0.0])
Q1 = np.radians([90.0, 110.0, 100.0, 20.0])


def _task_csv(path, n=41):
    """A task CSV as ``alpha5 pick --trajectory-out`` writes it: the arm moves, then the jaws close."""
    t = np.linspace(0.0, 4.0, n)
    s = np.clip(t / 2.0, 0.0, 1.0)
    q = Q0 + s[:, None] * (Q1 - Q0)
    jaws = np.where(t <= 2.0, P.JAW_MAX, P.JAW_MAX - (t - 2.0) / 2.0 * 0.01)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", *P.JOINT_NAMES, "jaws", *(f"v_{n}" for n in P.JOINT_NAMES), "v_jaws"])
        for k in range(n):
            w.writerow([t[k], *q[k], jaws[k], *([0.0] * 5)])
    return t, q, jaws


def _finger_gap(viewer, poses_a, poses_b, path):
    return float(np.linalg.norm(poses_a[path][:3, 3] - poses_b[path][:3, 3]))


def test_a_task_csv_with_its_jaw_column_is_animated_with_the_jaws(tmp_path, capsys):
    _task_csv(tmp_path / "task.csv")
    assert main(["view", "--trajectory", str(tmp_path / "task.csv"), "--html", str(tmp_path / "t.html")]) == 0
    assert "an animation of 4.0 s" in capsys.readouterr().out
    v = Viewer(server=False)
    anim = v.animate_task_csv(tmp_path / "task.csv", fps=10)
    finger = finger_paths(v)[0]
    assert finger in anim.poses
    # the arm still (t >= 2 s), the moving finger travels the 10 mm the jaws close by
    a, b = anim.poses[finger][20], anim.poses[finger][-1]
    assert np.linalg.norm(a[:3, 3] - b[:3, 3]) == pytest.approx(0.010, abs=5e-4)


def _pick_recording(path, n=30):
    cols = ["t", "phase", *(f"cmd_{n}" for n in (*P.JOINT_NAMES, "jaws")), *(f"meas_{n}" for n in (*P.JOINT_NAMES, "jaws"))]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(5):  # the jaws to their starting opening: the arm not read yet
            j = 0.004 * k
            w.writerow([0.1 * k, "jaws to start", *["nan"] * 4, P.JAW_MAX, *["nan"] * 4, j])
        for k in range(n):
            q = Q0 + (k / (n - 1)) * (Q1 - Q0)
            w.writerow([0.5 + 0.1 * k, "to pre-grasp", *q, P.JAW_MAX, *q, P.JAW_MAX if k else 0.016])


def test_a_pick_recording_whose_first_rows_have_no_arm_values_opens_and_moves_the_jaws(tmp_path, capsys):
    _pick_recording(tmp_path / "rec.csv")
    assert main(["view", "--recording", str(tmp_path / "rec.csv"), "--html", str(tmp_path / "r.html")]) == 0
    v = Viewer(server=False)
    anim = v.animate_recording(tmp_path / "rec.csv", fps=10)
    assert anim.duration == pytest.approx(2.9)  # from the first arm sample (0.5 s) to the last
    finger = finger_paths(v)[0]
    # the finger is placed at the measured opening: 16 mm at the first arm sample, then 22 mm
    assert np.linalg.norm(anim.poses[finger][0][:3, 3] - anim.poses[finger][-1][:3, 3]) > 0.003


def test_the_scenes_fish_and_drop_are_drawn_and_named_in_the_legend(tmp_path, capsys):
    scene_file = tmp_path / "tank.toml"
    scene_file.write_text("""
[[obstacles]]
name = "floor"
type = "halfspace"
normal = [0.0, 0.0, 1.0]
offset = -0.05

[[fish]]
name = "smolt"
position = [0.12, -0.04, -0.038]
yaw = 1.2

[[fish]]
name = "second"
position = [0.15, 0.0, -0.038]

[drop]
position = [-0.05, 0.22, 0.15]
""")
    v = Viewer(scene=Scene.from_toml(scene_file), server=False)
    fish = v.objects["alpha5/task/fish/smolt"]
    assert fish.shape == "capsule" and fish.params["radius"] == pytest.approx(0.010)
    assert np.allclose(fish.transform[:3, 3], [0.12, -0.04, -0.038])
    assert "alpha5/task/fish/second" in v.objects
    assert np.allclose(v.objects["alpha5/task/drop"].transform[:3, 3], [-0.05, 0.22, 0.15])
    assert [(n, k) for n, k, _ in v.legend()] == [("floor", "halfspace")]
    assert [(n, k) for n, k, _ in v.task_legend()] == [("smolt", "fish"), ("second", "fish"), ("drop", "drop")]
    assert "smolt <i>(fish)</i>" in v.static_html()
    assert main(["view", "--scene", str(scene_file), "--html", str(tmp_path / "s.html")]) == 0
    assert "2 fish and the drop point" in capsys.readouterr().out


def test_a_plan_shown_in_another_scene_than_its_own_is_said_so(tmp_path, capsys):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    Scene([Obstacle.sphere("ball", (0.3, 0.3, 0.3), 0.02)]).to_toml(a)
    Scene([Obstacle.sphere("ball", (0.3, 0.3, 0.35), 0.02)]).to_toml(b)
    assert main(["plan", "--start", "5", "90", "125", "0", "--goal", "35", "110", "100", "40", "--deg", "--scene", str(a),
                 "--out", str(tmp_path / "p.json")]) == 0
    capsys.readouterr()
    for shown, said in ((a, False), (b, True), (None, True)):
        args = ["view", "--path", str(tmp_path / "p.json"), "--html", str(tmp_path / "v.html")]
        assert main(args + (["--scene", str(shown)] if shown else [])) == 0
        out = capsys.readouterr().out
        assert ("was planned in" in out) is said, (shown, out)
    # a PlanResult.to_json() file records its obstacles: the same obstacles from another file agree
    doc = json.loads((tmp_path / "p.json").read_text())
    doc["scene"] = {"obstacles_sha256": Scene.from_toml(a).obstacles_sha256()}
    (tmp_path / "q.json").write_text(json.dumps(doc))
    (tmp_path / "a2.toml").write_text(a.read_text() + "\n# a comment\n")
    assert main(["view", "--path", str(tmp_path / "q.json"), "--scene", str(tmp_path / "a2.toml"), "--html",
                 str(tmp_path / "v.html")]) == 0
    assert "was planned in" not in capsys.readouterr().out
