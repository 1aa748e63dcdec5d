"""The alpha5 command: plan, info and demo, run as a user runs them (a subprocess)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np

from alpha5_planner.cli import COMMANDS, _available
from alpha5_planner.planning import plan, timed_trajectory
from alpha5_planner.scene import thesis_scene
from independent import path_is_free


def alpha5(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "alpha5_planner", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


#: The commands the project ships: a command that disappears must fail this test, not shrink it.
EXPECTED_COMMANDS = {"info", "demo", "plan", "bench", "emulate", "replay", "view", "react", "teleop"}


def test_help_lists_and_explains_every_command():
    assert EXPECTED_COMMANDS <= set(COMMANDS)
    assert set(_available()) == set(COMMANDS)  # every registered command's module is there
    r = alpha5("--help")
    assert r.returncode == 0
    for name in sorted(COMMANDS):
        assert name in r.stdout
        sub = alpha5(name, "--help")
        assert sub.returncode == 0 and "usage: alpha5 " + name in sub.stdout
        assert COMMANDS[name][1].split()[0] in sub.stdout


def test_plan_writes_json_and_trajectory(tmp_path, robot):
    out, traj = tmp_path / "plan.json", tmp_path / "traj.csv"
    r = alpha5("plan", "--start", "5", "90", "125", "0", "--goal", "5", "195", "66", "0", "--deg",
               "--out", str(out), "--trajectory-out", str(traj), "--rate", "50")
    assert r.returncode == 0, r.stderr
    assert "auto: success" in r.stdout
    j = json.loads(out.read_text())
    assert j["status"] == "success" and j["success"] and j["iterations"] >= 0 and j["time_s"] > 0  # a clear straight line: 0 descent steps
    path = np.array(j["path"])
    np.testing.assert_allclose(path[0], np.radians([5, 90, 125, 0]), atol=1e-12)  # radians in the file
    np.testing.assert_allclose(path[-1], np.radians([5, 195, 66, 0]), atol=1e-9)
    rows = list(csv.DictReader(traj.open()))
    assert list(rows[0]) == ["t", "base", "shoulder", "elbow", "wrist", "v_base", "v_shoulder", "v_elbow", "v_wrist"]
    t = np.array([float(r["t"]) for r in rows])
    np.testing.assert_allclose(np.diff(t)[:-1], 0.02, atol=1e-9)  # 50 Hz, the last sample at the end time
    assert 0 < np.diff(t)[-1] <= 0.02 + 1e-9
    v = np.array([[float(r[f"v_{j}"]) for j in robot.joint_names] for r in rows])
    assert np.all(np.abs(v) <= robot.v_max * 1.001)


def test_plan_reports_a_stuck_planner_with_exit_1():
    r = alpha5("plan", "--start", "60", "100", "60", "0", "--goal", "220", "110", "115", "0", "--deg", "--method", "thesis")
    assert r.returncode == 1 and "local minimum" in r.stdout


def test_plan_bad_input_exits_2_with_a_clear_message(tmp_path):
    r = alpha5("plan", "--start", "0", "4", "0", "0", "--goal", "1", "1", "1", "0")
    assert r.returncode == 2 and "q_start outside the joint limits: shoulder" in r.stderr
    r = alpha5("plan", "--start", "0", "0", "0", "0", "--goal", "1", "1", "1", "0")
    assert r.returncode == 2 and "the start configuration is in collision" in r.stderr
    r = alpha5("plan", "--start", "5", "90", "125", "0", "--goal", "5", "195", "66", "0", "--deg", "--method", "nope")
    assert r.returncode == 2 and "unknown method 'nope'" in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('[[obstacles]]\nname = "fish"\ntype = "sphere"\nposition = [0, 0, 0.3]\n')
    r = alpha5("plan", "--start", "5", "90", "125", "0", "--goal", "5", "195", "66", "0", "--deg", "--scene", str(bad))
    assert r.returncode == 2 and "obstacle 'fish' (sphere): missing field 'radius'" in r.stderr


def test_info_in_degrees():
    r = alpha5("info", "--q", "60", "100", "60", "0", "--deg")
    assert r.returncode == 0 and "(60.00, 100.00, 60.00, 0.00) deg" in r.stdout and "collision-free" in r.stdout


def test_demo_plans_the_thesis_obstacle_case(tmp_path):
    r = alpha5("demo", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "auto    success" in r.stdout and "thesis  local minimum" in r.stdout
    for name in ("demo.png", "demo_auto.png", "plan.json", "trajectory.csv"):
        assert (tmp_path / name).stat().st_size > 0
    assert (tmp_path / "demo.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_timed_trajectory_is_collision_free_and_within_limits(robot):
    scene = thesis_scene((0.0, -0.02, 0.293))
    r = plan(robot, scene, np.radians([5, 90, 125, 0]), np.radians([5, 195, 66, 0]), method="auto", seed=0)
    traj, how = timed_trajectory(robot, scene, r.path, rate_hz=50.0)
    assert how in ("toppra", "toppra-dense", "trapezoid")
    assert path_is_free(robot, scene, traj.q, resolution=0.002)  # tests/independent.py
    assert np.all(np.abs(traj.qd) <= robot.v_max * 1.001)
    np.testing.assert_allclose(traj.q[0], r.path[0], atol=1e-9)
    np.testing.assert_allclose(traj.q[-1], r.path[-1], atol=1e-6)
