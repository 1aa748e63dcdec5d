"""The whole pick replayed on the emulator: what the arm and its jaws did, from the recording."""

from __future__ import annotations

import json

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.task import scene_fish
from alpha5_planner.task.pick import pick
from alpha5_planner.task.pick_replay import TaskRecording, replay_task
from alpha5_planner.scene import Scene

#: max |measured - commanded| of a joint during the arm phases [rad] (the emulator with 0.1 s lead)
TRACKING_BOUND = np.radians(1.0)


@pytest.mark.slow
def test_the_task_on_the_emulator(robot, tmp_path):
    scene = Scene.from_toml("examples/pick_pipes.toml")
    res = pick(robot, scene, scene_fish(scene)[0], scene.drop)
    assert res.success, res.reason
    rec_path = tmp_path / "rec.csv"
    assert replay_task(res, emulator=True, record=str(rec_path), jaws_at_start=0.0, scene=scene) == 0
    rec = TaskRecording.read(rec_path)
    phase = lambda name: rec.phase == name  # noqa: E731
    thick = scene_fish(scene)[0].thickness
    # the jaws, as measured: opened before the approach, closed on the fish at the grasp, open at the drop
    assert np.allclose(rec.meas[phase("approach"), 4], P.JAW_MAX, atol=1e-4)
    assert rec.meas[phase("close"), 4][-1] == pytest.approx(thick, abs=1e-4)
    assert np.allclose(rec.meas[phase("carry"), 4], thick, atol=1e-4)
    assert rec.meas[phase("release"), 4][-1] == pytest.approx(P.JAW_MAX, abs=1e-4)
    # ... at their rated speed: opening 22 mm from closed took at least 22 mm / 3 mm/s
    t_open = rec.t[phase("jaws to start")]
    assert t_open[-1] - t_open[0] >= P.JAW_MAX / P.JAW_V_MAX * 0.95
    # the arm held still while the jaws moved, and tracked its setpoints elsewhere
    q_grasp = res.grasp_q
    arm = np.isin(rec.phase, ["to pre-grasp", "approach", "retreat", "carry", "drop retreat", "return"])
    # tracking where the host kept its 50 Hz: a gap of 3 periods between recorded samples is a host
    # stall (a loaded machine), after which the arm needs up to 0.5 s to catch up with the clock
    stall_end = rec.t[1:][np.diff(rec.t) > 3 / 50.0]
    after_stall = np.zeros(len(rec.t), dtype=bool)
    for te in stall_end:
        after_stall |= (rec.t >= te) & (rec.t <= te + 0.5)
    judged = arm & ~after_stall
    assert judged.sum() >= 0.7 * arm.sum(), "the host stalled through most of the run: the test says nothing"
    assert np.abs(rec.meas[judged, :4] - rec.cmd[judged, :4]).max() <= TRACKING_BOUND
    end_of_approach = rec.meas[phase("approach"), :4][-1]
    assert np.abs(end_of_approach - q_grasp).max() <= np.radians(0.2)
    assert np.abs(rec.meas[-1, :4] - res.phases[-1].path[-1, :4]).max() <= np.radians(0.2)


def test_an_arm_away_from_the_start_is_refused_before_anything_moves(robot, tmp_path):
    scene = Scene.from_toml("examples/pick_pipes.toml")
    res = pick(robot, scene, scene_fish(scene)[0], scene.drop)
    assert res.success
    away = res.trajectory.q[0, :4] + np.radians([10.0, 0.0, 0.0, 0.0])
    rec_path = tmp_path / "rec.csv"
    # refused before anything was sent: exit 2 (issue 29: the one execution path's codes)
    assert replay_task(res, emulator=True, record=str(rec_path), emulator_q=away, jaws_at_start=0.0, scene=scene) == 2
    assert not rec_path.exists()  # nothing was commanded, nothing recorded


@pytest.mark.slow
def test_pick_command_on_the_emulator(tmp_path):
    import subprocess
    import sys

    rec = tmp_path / "rec.csv"
    r = subprocess.run([sys.executable, "-m", "alpha5_planner", "pick", "--scene", "examples/pick_pipes.toml", "--emulator",
                        "--record", str(rec), "--out", str(tmp_path / "pick.json")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "jaws measured at the grasp: 20.0" in r.stdout and "jaws measured at the drop: 2" in r.stdout
    got = TaskRecording.read(rec)
    assert got.meas[got.phase == "close", 4][-1] == pytest.approx(0.020, abs=1e-4)
    assert got.meas[got.phase == "release", 4][-1] == pytest.approx(P.JAW_MAX, abs=1e-4)
    # what alpha5 replay gives after a plan: the tracking table and the commanded-vs-measured plot
    assert "tracking error [rad]" in r.stdout and (tmp_path / "rec.png").stat().st_size > 10_000
    measured = float(r.stdout.split("the arm took ")[1].split(" s")[0])
    planned = json.loads((tmp_path / "pick.json").read_text())["execution_time_s"]
    assert abs(measured - planned) <= 0.10 * planned  # the printed time is what the emulated arm took
