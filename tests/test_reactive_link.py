"""Reactive mode on a real link: ``alpha5 react --port`` to ``alpha5 emulate`` over a pty.

What is checked is what the emulated arm received and did (its log of received packets, the
joints it reported), never the controller's own plan:

- the link watchdog: the arm goes silent, the run stops it (hold, standby) within the
  bridge arm's feedback timeout, and the recording keeps every tick;
- the velocity-command mode: the joints are driven by VELOCITY packets (no POSITION setpoint
  until the final hold at the goal), and the arm reaches the goal without contact;
- the threaded replan: stuck in the thesis's trap, the planner runs in a worker thread while the
  loop keeps ticking, and the arm then follows the new path to the goal.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner import reactive as R
from alpha5_planner.bridge.emulator import EmulatorProcess, read_log
from alpha5_planner.bridge.recording import load_recording
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.cli import main
from alpha5_planner.scene import Scene
from emulator_log import received, stopped_after_silence, wait_for_standby
from independent import run_clearance

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
START_DEG = ("60", "110", "100", "0")
GOAL_DEG = ("130", "110", "100", "0")


def _react(rec, port, scene="crossing_fish.toml", *extra):
    return main(["react", "--start", *START_DEG, "--goal", *GOAL_DEG, "--deg", "--scene", str(EXAMPLES / scene),
                 "--record", str(rec), "--port", port, "--quiet", *extra])


@pytest.mark.parametrize("timeout, extra", [(0.3, ()), (0.7, ("--feedback-timeout", "0.7"))])
def test_reactive_link_watchdog_stops_the_arm_when_it_goes_silent(tmp_path, capsys, timeout, extra):
    """Bounds as for the streamer (tests/test_wire.py): the stop cannot arrive before the feedback
    timeout minus a tick and a pass of the emulator's loop, and must arrive before 1.5 x it: the
    default (the bridge arm's 0.3 s) and ``--feedback-timeout 0.7`` (a stop at 0.3 s is too early
    for it, one at 0.7 s too late for the default)."""
    log, rec = tmp_path / "emu.jsonl", tmp_path / "r.csv"
    with EmulatorProcess(["--pty", "--initial-q", *START_DEG, "--deg", "--stop-answering-after", "0.8",
                          "--log", str(log)]) as emu:
        rc = _react(rec, emu.path, "crossing_fish.toml", *extra)
        events = wait_for_standby(log, timeout=5.0)
    err = capsys.readouterr().err
    assert rc == 1 and "no position feedback" in err and "recording kept" in err, err
    stopped_after_silence(events, timeout, what="hold")
    trailer = R.read_trailer(rec)
    assert trailer["status"] == "fault" and "FeedbackLostError" in trailer["message"]
    r = load_recording(rec)
    assert r.t[-1] >= 0.6 and np.all(np.diff(r.t) > 0)  # every tick up to the fault kept


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_a_feedback_timeout_that_is_not_a_positive_time_is_refused_before_connecting(tmp_path, capsys, value):
    rc = _react(tmp_path / "r.csv", "/dev/nonexistent-port", "crossing_fish.toml", "--feedback-timeout", value)
    err = capsys.readouterr().err
    assert rc == 2 and f"refused, nothing was sent: --feedback-timeout {value} s is outside the allowed range [0.05, 1] s" \
        in err, err
    assert not (tmp_path / "r.csv").exists()


def test_velocity_command_mode_drives_the_joints_by_velocity_and_reaches_the_goal(robot, tmp_path, capsys):
    log, rec = tmp_path / "emu.jsonl", tmp_path / "v.csv"
    with EmulatorProcess(["--pty", "--initial-q", *START_DEG, "--deg", "--log", str(log)]) as emu:
        rc = _react(rec, emu.path, "crossing_fish.toml", "--command", "velocity")
    assert rc == 0, capsys.readouterr().err
    assert R.read_trailer(rec)["status"] == "reached"
    rx = received(read_log(log))
    vel = [e for e in rx if e["packet"] == "VELOCITY"]
    pos = [e for e in rx if e["packet"] == "POSITION"]
    assert len(vel) >= 4 * 50  # at least half a second of velocity commands at 100 Hz
    assert any(abs(e["data"][0]) > 0.05 for e in vel)  # they moved the arm
    # POSITION only for the final hold at the goal, after every velocity command (in the log's order)
    assert len(pos) == len(P.DEVICE_IDS) and min(rx.index(e) for e in pos) > max(rx.index(e) for e in vel)
    for e in vel:  # every velocity command within the rated speed of its joint
        assert abs(e["data"][0]) <= P.V_MAX[P.DEVICE_IDS.index(e["device"])] * 1.0001
    r = load_recording(rec)
    goal = np.radians([float(x) for x in GOAL_DEG])
    assert np.linalg.norm(r.meas[-1] - goal) < math.radians(2.0)
    assert run_clearance(robot, Scene.from_toml(EXAMPLES / "crossing_fish.toml"), r.t, r.meas) > 0.003


def test_threaded_replan_on_a_real_link_keeps_the_loop_ticking(robot, tmp_path):
    """The thesis's trap: stuck, the planner runs in a worker thread (the loop keeps ticking at its
    rate meanwhile), its path is adopted ticks later, and the arm reaches the goal along it."""
    scene = Scene.from_toml(EXAMPLES / "static_trap.toml")
    start, goal = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([5.0, 195.0, 66.0, 0.0])
    rec = tmp_path / "trap.csv"
    with EmulatorProcess(["--pty", "--initial-q", "5", "90", "125", "0", "--deg"]) as emu:
        with Transport(emu.path) as transport:
            res = R.run_bridge(robot, scene, transport, goal, R.ReactiveOptions(), q_start=start, record=rec)
    assert str(res.outcome) == "reached", res.message
    assert res.replans >= 1
    entry = res.replan_log[0]
    assert entry["status"] == "success"
    t, mode = res.log.t, np.array(res.log.mode)
    adopted = t[np.argmax(mode == "path")]
    i0, i1 = np.searchsorted(t, entry["t"]), np.searchsorted(t, adopted)
    assert i1 > i0  # adopted at a later tick: the planner did not run inside the tick that asked
    gaps = np.diff(t[i0:i1 + 1])
    print(f"replan took {adopted - entry['t']:.3f} s over {i1 - i0} ticks, largest gap {gaps.max() * 1000:.0f} ms")
    assert i1 - i0 >= 2 and gaps.max() < 0.5 * (adopted - entry["t"])  # the loop kept ticking while it ran
    r = load_recording(rec)
    assert np.linalg.norm(r.meas[-1] - goal) < math.radians(2.0)
    assert run_clearance(robot, scene, r.t, r.meas) > 0.0
