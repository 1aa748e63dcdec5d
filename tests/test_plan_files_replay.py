"""The plan files the docs write by hand or from Python replay (issue 24).

``alpha5 replay`` refused the README's own ``result.to_json()`` file and docs/hardware-day.md's
step 3 file ("written before plan files did"): neither records a scene file. A plan made in
Python now records the obstacles it was planned among (``Scene.obstacles_sha256``), compared with
the ``--scene`` file replay is given; a hand-written plan that records no scene replays in free
space. Both are streamed to the real emulator through the CLI and the emulated arm is looked at.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

import alpha5_planner as a5
from alpha5_planner.cli import main
from alpha5_planner.exceptions import ExecutionError
from alpha5_planner.execution import check_plan_scene
from alpha5_planner.scene import Obstacle, Scene


def _last_measured(record):
    rows = list(csv.DictReader(open(record)))
    return np.array([float(rows[-1][f"meas_{n}"]) for n in ("base", "shoulder", "elbow", "wrist")])


def test_the_readme_snippets_plan_file_replays_in_its_scene_on_the_emulator(tmp_path, capsys):
    robot = a5.load_robot()
    scene = Scene([Obstacle.sphere("fish", (-0.2, -0.12, 0.2), 0.03), Obstacle.floor(-0.05)], name="tank")
    scene.to_toml(tmp_path / "tank.toml")
    goal = np.radians([35, 110, 100, 40])
    result = a5.plan(robot, scene, np.radians([5, 90, 125, 0]), goal, seed=0)
    with open(tmp_path / "plan.json", "w") as f:
        json.dump(result.to_json(), f)
    doc = a5.planning.check_plan_file(tmp_path / "plan.json")
    assert "planned among these obstacles" in check_plan_scene(doc, tmp_path / "tank.toml")
    rec = tmp_path / "run.csv"
    code = main(["replay", str(tmp_path / "plan.json"), "--emulator", "--scene", str(tmp_path / "tank.toml"),
                 "--record", str(rec), "--no-plot"])
    assert code == 0, capsys.readouterr()
    assert np.degrees(np.abs(_last_measured(rec) - goal)).max() < 0.5  # the emulated arm reached the plan's goal


def test_a_python_plan_file_is_refused_in_another_scene_and_without_one(tmp_path):
    robot = a5.load_robot()
    scene = Scene([Obstacle.sphere("fish", (-0.2, -0.12, 0.2), 0.03)], name="tank")
    doc = a5.plan(robot, scene, np.radians([5, 90, 125, 0]), np.radians([35, 110, 100, 40]), seed=0).to_json()
    other = Scene([Obstacle.sphere("fish", (-0.2, -0.12, 0.25), 0.03)], name="tank")
    other.to_toml(tmp_path / "other.toml")
    with pytest.raises(ExecutionError, match="has other obstacles"):
        check_plan_scene(doc, tmp_path / "other.toml")
    with pytest.raises(ExecutionError, match="give their scene file with --scene"):
        check_plan_scene(doc, None)
    free = a5.plan(robot, Scene(), np.radians([5, 90, 125, 0]), np.radians([35, 110, 100, 40]), seed=0).to_json()
    assert check_plan_scene(free, None) == "planned and replayed in free space"


def test_the_hardware_days_hand_written_wrist_plan_replays_on_the_emulator(tmp_path, capsys):
    # docs/hardware-day.md step 3, at full speed (the checklist's 20 % takes 7 s)
    q0 = [100.0, 100.0, 100.0, 100.0]
    q1 = q0[:3] + [q0[3] + 30.0]
    (tmp_path / "wrist.json").write_text(json.dumps({"status": "reached", "success": True,
                                                     "path": [[math.radians(x) for x in q] for q in (q0, q1)]}))
    rec = tmp_path / "wrist.csv"
    code = main(["replay", str(tmp_path / "wrist.json"), "--emulator", "--record", str(rec), "--no-plot"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert abs(math.degrees(_last_measured(rec)[3]) - 130.0) < 0.5


@pytest.mark.parametrize("method", ["toppra", "trapezoid"])
def test_speed_fraction_scales_the_accelerations_too(tmp_path, method):
    from alpha5_planner import params as P
    from alpha5_planner.commands.replay import load_trajectory

    (tmp_path / "p.json").write_text(json.dumps({"success": True, "status": "success", "scene": None,
                                                 "path": np.radians([[5, 90, 125, 0], [65, 120, 100, 60]]).tolist()}))
    for f in (1.0, 0.2):
        tr = load_trajectory(tmp_path / "p.json", speed_fraction=f, method=method, no_scene_check=False)
        ts = np.linspace(tr.t[0], tr.t[-1], 2001)
        _, qd = tr.evaluate(ts)
        acc = np.abs(np.diff(qd, axis=0) / np.diff(ts)[:, None]).max(axis=0)
        assert np.all(acc <= f * P.A_MAX * 1.15 + 1e-6), (f, acc, P.A_MAX)  # toppra samples overshoot by <8 %
        assert np.all(np.abs(qd).max(axis=0) <= f * P.V_MAX * 1.01 + 1e-9)
