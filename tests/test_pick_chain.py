"""From a tank file to a fish in the basket, each output feeding the next (issue 24): ``alpha5 pick
--out PICK.json --trajectory-out T.csv`` -> ``alpha5 view --pick PICK.json`` (and the task CSV) ->
``alpha5 replay PICK.json --emulator``, the pick streamed without planning again, and the time the
pick printed borne out by the emulated arm."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.cli import main
from alpha5_planner.pick import load_pick, load_pick_trajectory

ROOT = Path(__file__).resolve().parents[1]

#: A fish near the rest pose (the base turns 37 deg out), the jaws already open: a short task.
TANK = """
name = "chain"

[[obstacles]]
name = "floor"
type = "halfspace"
normal = [0.0, 0.0, 1.0]
offset = -0.05

[[fish]]
name = "smolt"
position = [0.12, 0.06, -0.038]
yaw = 1.2

[drop]
position = [0.05, 0.2, 0.15]
"""


def test_pick_out_is_viewed_and_loaded_back_as_planned(tmp_path, capsys):
    (tmp_path / "tank.toml").write_text(TANK)
    pick_file, csv_file = tmp_path / "pick.json", tmp_path / "task.csv"
    assert main(["pick", "--scene", str(tmp_path / "tank.toml"), "--start-jaws", "0.022", "--out", str(pick_file),
                 "--trajectory-out", str(csv_file)]) == 0
    out = capsys.readouterr().out
    doc = json.loads(pick_file.read_text())
    printed = float(re.search(r"the arm takes ([\d.]+) s", out).group(1))
    assert printed == pytest.approx(doc["execution_time_s"], abs=0.01)
    for p in doc["phases"]:  # seconds per phase in the output and the file
        assert re.search(rf"{re.escape(p['name'])}\s+\w+\s+{p['seconds']:.2f} s", out), p["name"]
    # the file loads back to the very trajectory that was written, jaws and phases included
    traj = load_pick_trajectory(pick_file)
    with open(csv_file) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(traj.t)
    assert np.allclose([float(r["jaws"]) for r in rows], traj.q[:, 4])
    assert [r["phase"] for r in rows] == [traj.phase_names[k] for k in traj.phase]
    assert main(["view", "--pick", str(pick_file), "--scene", str(tmp_path / "tank.toml"), "--html",
                 str(tmp_path / "pick.html")]) == 0
    out = capsys.readouterr().out
    assert "was planned in" not in out and f"an animation of {traj.duration:.1f} s" in out
    assert main(["view", "--trajectory", str(csv_file), "--html", str(tmp_path / "task.html")]) == 0
    # shown in another scene: said so
    (tmp_path / "other.toml").write_text(TANK.replace("-0.05", "-0.06"))
    assert main(["view", "--pick", str(pick_file), "--scene", str(tmp_path / "other.toml"), "--html",
                 str(tmp_path / "pick.html")]) == 0
    assert "was planned in" in capsys.readouterr().out


def _alpha5(*args, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "alpha5_planner", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


@pytest.mark.slow
def test_tank_file_to_basket_on_the_emulator_as_cli_subprocesses(tmp_path):
    (tmp_path / "tank.toml").write_text(TANK)
    r = _alpha5("pick", "--scene", "tank.toml", "--out", "pick.json", cwd=tmp_path)  # the jaws start closed
    assert r.returncode == 0, r.stdout + r.stderr
    printed = float(re.search(r"the arm takes ([\d.]+) s", r.stdout).group(1))
    r = _alpha5("view", "--pick", "pick.json", "--scene", "tank.toml", "--html", "pick.html", cwd=tmp_path)
    assert r.returncode == 0 and (tmp_path / "pick.html").stat().st_size > 10_000, r.stdout + r.stderr
    r = _alpha5("replay", "pick.json", "--emulator", "--scene", "tank.toml", "--record", "rec.csv", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "not planned again" in r.stdout and (tmp_path / "rec.png").is_file()
    assert "tracking error" in r.stdout
    with open(tmp_path / "rec.csv") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(x["t"]) for x in rows])
    # every number the pick printed is borne out: the time the emulated arm took, within 10 %
    assert abs((t[-1] - t[0]) - printed) <= 0.10 * printed, (t[-1] - t[0], printed)
    doc = json.loads((tmp_path / "pick.json").read_text())
    task = load_pick(tmp_path / "pick.json")
    # the emulated jaws closed on the fish and opened over the drop; the arm ended where the task does
    jaws = {x["phase"]: float(x["meas_jaws"]) for x in rows}
    assert jaws["close"] == pytest.approx(2 * doc["fish"]["radius"], abs=5e-4)
    assert jaws["release"] == pytest.approx(P.JAW_MAX, abs=5e-4)
    last = np.array([float(rows[-1][f"meas_{n}"]) for n in P.JOINT_NAMES])
    assert np.degrees(np.abs(last - task.trajectory.q[-1, :4])).max() < 0.5
