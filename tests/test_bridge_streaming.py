"""End to end over a real pseudo-terminal: ``alpha5 emulate --pty`` in its own process, and
``alpha5 replay`` streaming a planned path to it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge.emulator import EmulatorProcess, read_log
from alpha5_planner.bridge.recording import COLUMNS, load_recording
from alpha5_planner.cli import main

# A planned path (the shape `alpha5 plan --out` writes): a curve through joint space, ~2 s long.
START_DEG = (5.0, 90.0, 125.0, 10.0)
PATH_DEG = [START_DEG, (10.0, 100.0, 118.0, 30.0), (18.0, 115.0, 110.0, 45.0), (30.0, 130.0, 100.0, 60.0)]


def write_plan(path, points_deg, success=True):
    path.write_text(json.dumps({
        "status": "reached" if success else "stuck", "success": success,
        "path": np.radians(points_deg).tolist(), "iterations": len(points_deg), "time_s": 0.01,
        "scene": None,  # planned in free space
    }))
    return path


def emulator_args(start_deg, *extra):
    return ["--pty", "--initial-q", *map(str, start_deg), "--deg", *extra]


def test_planned_path_replayed_on_the_emulator_reaches_the_goal_smoothly(tmp_path, capsys):
    plan = write_plan(tmp_path / "plan.json", PATH_DEG)
    rec_file = tmp_path / "run.csv"
    log = tmp_path / "emu.jsonl"
    with EmulatorProcess(emulator_args(START_DEG, "--log", str(log))) as emu:
        assert emu.path.startswith("/dev/pts/")
        rc = main(["replay", str(plan), "--port", emu.path, "--record", str(rec_file), "--npz", "--mat", "--deg"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "tracking error [deg]" in out and "final (meas - goal)" in out

    rec = load_recording(rec_file)
    assert rec_file.read_text().splitlines()[0] == ",".join(COLUMNS)
    goal = np.radians(PATH_DEG[-1])
    # ends within 0.5 deg of the goal on every joint
    assert np.all(np.abs(np.degrees(rec.meas[-1] - goal)) < 0.5)
    # measured speeds stay within the rated ones. Speeds are differences over 5 ticks (0.1 s),
    # so that a few milliseconds of scheduling jitter in the time stamps on a shared machine do
    # not pass for speed; 3 % tolerance for what jitter remains.
    dt = np.diff(rec.t)
    assert np.median(dt) == pytest.approx(1 / 50, rel=0.1) and np.all(dt < 0.2)  # fixed rate, no hole
    w = 5
    span = rec.t[w:] - rec.t[:-w]
    speed = np.abs(rec.meas[w:] - rec.meas[:-w]) / span[:, None]
    assert np.all(speed <= P.V_MAX * 1.03), speed.max(axis=0) / P.V_MAX
    # smooth: a fixed-rate stream with no stop-and-go. Wherever the reference moves briskly the arm
    # moves too (never stalls), its speed follows the reference's speed closely (stop-and-go
    # would swing it between zero and full speed), and its position follows within a degree or two.
    ref_speed = np.linalg.norm(rec.cmd[w:] - rec.cmd[:-w], axis=1) / span
    arm_speed = np.linalg.norm(rec.meas[w:] - rec.meas[:-w], axis=1) / span
    peak = ref_speed.max()
    moving = ref_speed > 0.3 * peak
    assert np.all(arm_speed[moving] > 0.5 * ref_speed[moving])
    dev = arm_speed - ref_speed
    print(f"speed deviation rms {np.sqrt(np.mean(dev**2)) / peak:.3f} max {np.max(np.abs(dev)) / peak:.3f} of peak; "
          f"max speed / rated {np.round(speed.max(axis=0) / P.V_MAX, 3)}")
    assert np.sqrt(np.mean(dev**2)) < 0.1 * peak
    assert np.max(np.abs(dev)) < 0.3 * peak
    assert np.max(np.abs(np.degrees(rec.meas - rec.cmd))) < 2.0

    # exports hold the same numbers
    npz = np.load(tmp_path / "run.npz")
    np.testing.assert_array_equal(npz["meas"], rec.meas)
    from scipy.io import loadmat

    mat = loadmat(tmp_path / "run.mat")
    np.testing.assert_allclose(mat["cmd"], rec.cmd)
    assert mat["t"].shape == (len(rec), 1)
    assert (tmp_path / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # what the arm received: setpoints only within the limits, and it was left holding the goal
    events = read_log(log)
    setpoints = [e for e in events if e["packet"] == "POSITION" and e["device"] in P.DEVICE_IDS]
    assert len(setpoints) >= 4 * 0.9 * len(rec)
    for e in setpoints:
        j = P.DEVICE_IDS.index(e["device"])
        assert P.Q_MIN[j] <= e["data"][0] <= P.Q_MAX[j]
    last = {e["device"]: e["data"][0] for e in setpoints}
    np.testing.assert_allclose([last[d] for d in P.DEVICE_IDS], goal, atol=1e-6)
    assert not any(e["packet"] == "MODE" for e in events)


def test_replay_on_the_in_process_emulator_with_a_trajectory_csv_half_duplex(tmp_path, capsys):
    from alpha5_planner.trajectory import time_parameterize

    traj = time_parameterize(np.radians([(100, 100, 100, 100), (110, 95, 105, 120)]), v_max=P.V_MAX * 0.8)
    traj.to_csv(tmp_path / "traj.csv")
    rc = main(["replay", str(tmp_path / "traj.csv"), "--emulator", "--record", str(tmp_path / "r.csv"),
               "--no-plot", "--rate", "40", "--half-duplex", "--no-scene-check"])
    out = capsys.readouterr().out
    assert rc == 0, out
    rec = load_recording(tmp_path / "r.csv")
    assert np.allclose(np.diff(rec.t)[:-1].mean(), 1 / 40, rtol=0.05)
    assert np.all(np.abs(rec.meas[-1] - traj.goal) < math.radians(0.5))
    assert "rad" in out and not (tmp_path / "r.png").exists()


def test_arm_away_from_the_start_is_refused_unless_approach_is_asked(tmp_path, capsys):
    plan = write_plan(tmp_path / "plan.json", PATH_DEG)
    log = tmp_path / "emu.jsonl"
    away = (15.0, 90.0, 125.0, 10.0)  # base 10 deg off
    with EmulatorProcess(emulator_args(away, "--log", str(log))) as emu:
        rc = main(["replay", str(plan), "--port", emu.path, "--record", str(tmp_path / "a.csv"), "--no-plot"])
        err = capsys.readouterr().err
        assert rc == 1
        assert "10.00 deg from the trajectory's start on joint 'base'" in err and "no setpoint had been sent" in err
        assert {e["packet"] for e in read_log(log)} == {"REQUEST"}
        rc = main(["replay", str(plan), "--port", emu.path, "--record", str(tmp_path / "b.csv"), "--no-plot",
                   "--approach", "--yes"])
        assert rc == 0, capsys.readouterr().err
    rec = load_recording(tmp_path / "b.csv")
    assert rec.cmd[0, 0] == pytest.approx(math.radians(15.0), abs=1e-4)  # starts with the approach
    assert np.all(np.abs(rec.meas[-1] - np.radians(PATH_DEG[-1])) < math.radians(0.5))


def test_a_path_from_alpha5_plan_is_replayed_to_its_goal(tmp_path, capsys):
    # The whole chain: `alpha5 plan --out` (the planners), then `alpha5 replay` over a pty.
    start, goal = (5.0, 90.0, 125.0, 0.0), (20.0, 140.0, 100.0, 30.0)
    plan = tmp_path / "plan.json"
    rc = main(["plan", "--start", *map(str, start), "--goal", *map(str, goal), "--deg", "--out", str(plan)])
    assert rc == 0 and json.loads(plan.read_text())["success"], capsys.readouterr()
    with EmulatorProcess(emulator_args(start)) as emu:
        rc = main(["replay", str(plan), "--port", emu.path, "--record", str(tmp_path / "r.csv"), "--no-plot"])
    assert rc == 0, capsys.readouterr().err
    rec = load_recording(tmp_path / "r.csv")
    assert np.all(np.abs(np.degrees(rec.meas[-1]) - goal) < 0.5)
