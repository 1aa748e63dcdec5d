"""What reaches the arm, read from the emulator's own log of received packets (a real pty).

- the stream watchdog: when the arm goes silent, the stop (VELOCITY 0, then STANDBY) arrives
  after the feedback timeout and well before twice it;
- ``--half-duplex``: one request on the bus at a time, each sent only after the previous answer;
- ``--standby-at-end``: a completed run ends with hold and standby on every joint;
- "did not settle": exit 1, the arm left holding the goal setpoint in position mode.

No bound here is on the test's own wall clock: every time is the emulator's, from its log.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge.emulator import EmulatorProcess, read_log
from alpha5_planner.bridge.recording import load_recording
from alpha5_planner.cli import main
from alpha5_planner.trajectory import time_parameterize
from emulator_log import received, stopped_after_silence, wait_for_standby

START = np.radians([100.0, 100.0, 100.0, 100.0])


def _trajectory_csv(path, delta_deg=(90.0, 20.0, -20.0, 60.0), speed=0.8):
    time_parameterize([START, START + np.radians(delta_deg)], v_max=P.V_MAX * speed).to_csv(path)
    return path


def _emulator(*extra):
    return ["--pty", "--initial-q", *map(str, START), *extra]


def test_the_watchdog_stops_the_arm_between_one_and_one_and_a_half_feedback_timeouts(tmp_path, capsys):
    """The emulator goes silent at ``muted`` (its own clock) and keeps logging what it receives.

    Lower bound: the bridge's clock starts at its last complete answer, which left the emulator
    at most a tick (20 ms) plus one pass of its serve loop (< 50 ms) before ``muted``; so the first
    hold cannot arrive before ``timeout - 0.1 s`` unless the watchdog fires early. Upper bound:
    the bridge notices on the first unanswered tick after ``timeout`` (one period, 20 ms, plus the
    60 % reply wait), then writes the hold at once: ``timeout + ~35 ms``. The bound ``1.5 x
    timeout`` (0.75 s for 0.5 s) leaves 0.2 s for a loaded machine and still fails a watchdog
    at twice its timeout, whose first hold cannot arrive before ``2 x timeout - 0.1 s`` = 0.9 s.
    """
    timeout, rate = 0.5, 50.0
    log = tmp_path / "emu.jsonl"
    with EmulatorProcess(_emulator("--stop-answering-after", "1.0", "--log", str(log))) as emu:
        rc = main(["replay", str(_trajectory_csv(tmp_path / "t.csv")), "--no-scene-check", "--port", emu.path, "--record",
                   str(tmp_path / "r.csv"), "--no-plot", "--feedback-timeout", str(timeout), "--rate", str(rate)])
        events = wait_for_standby(log)
    err = capsys.readouterr().err
    assert rc == 1 and "no position feedback" in err, err
    # hold and standby on every joint in [timeout - 0.1, 1.5 timeout], and nothing after them
    muted, first_hold, after = stopped_after_silence(events, timeout)
    # the same on the wire in ticks: setpoint bursts received between the silence and the stop
    ticks = sum(1 for e in after if e["t"] < first_hold and e["packet"] == "REQUEST") / len(P.DEVICE_IDS)
    assert ticks <= timeout * rate + 3


def _ticks(events):
    """Each streaming tick as the times of the REQUESTs that followed one burst of setpoints."""
    ticks, current, in_stream = [], None, False
    for e in received(events):
        if e["packet"] == "POSITION":
            if current:
                ticks.append(current)
            current, in_stream = [], True
        elif e["packet"] == "REQUEST" and in_stream and current is not None:
            current.append(e["t"])
    if current:
        ticks.append(current)
    return [t for t in ticks if len(t) == len(P.DEVICE_IDS)]


def _gaps_within_ticks(tmp_path, name, *flags, latency=0.004):
    log = tmp_path / f"{name}.jsonl"
    csv = _trajectory_csv(tmp_path / f"{name}.csv", delta_deg=(10.0, 5.0, -5.0, 10.0))
    with EmulatorProcess(_emulator("--latency", str(latency), "--log", str(log))) as emu:
        rc = main(["replay", str(csv), "--no-scene-check", "--port", emu.path, "--record", str(tmp_path / f"{name}.rec.csv"),
                   "--no-plot", "--rate", "20", *flags])
    assert rc == 0
    ticks = _ticks(read_log(log))
    assert len(ticks) >= 10
    return np.concatenate([np.diff(t) for t in ticks]), load_recording(tmp_path / f"{name}.rec.csv")


def test_half_duplex_puts_one_request_on_the_bus_at_a_time(tmp_path):
    """With every answer 4 ms late, a half-duplex tick's requests reach the arm >= 4 ms apart (each
    waits for the previous answer); full duplex sends all four in one burst."""
    latency = 0.004
    half, rec = _gaps_within_ticks(tmp_path, "half", "--half-duplex", latency=latency)
    assert half.min() >= latency - 2e-6, half.min()  # the log's times are rounded to 1 us
    full, _ = _gaps_within_ticks(tmp_path, "full", latency=latency)
    assert np.median(full) < latency / 4, np.median(full)  # the measurement tells the two apart
    assert np.all(np.abs(rec.meas[-1] - (START + np.radians([10.0, 5.0, -5.0, 10.0]))) < np.radians(0.5))


def test_standby_at_end_holds_and_stands_every_joint_by_after_the_goal(tmp_path, capsys):
    log = tmp_path / "emu.jsonl"
    goal = START + np.radians([10.0, 5.0, -5.0, 10.0])
    csv = _trajectory_csv(tmp_path / "t.csv", delta_deg=(10.0, 5.0, -5.0, 10.0))
    with EmulatorProcess(_emulator("--log", str(log))) as emu:
        rc = main(["replay", str(csv), "--no-scene-check", "--port", emu.path, "--record", str(tmp_path / "r.csv"), "--no-plot",
                   "--standby-at-end"])
        events = wait_for_standby(log)
    assert rc == 0, capsys.readouterr().err
    rx = received(events)
    last_setpoint = max(e["t"] for e in rx if e["packet"] == "POSITION")
    after = [e for e in rx if e["t"] >= last_setpoint]
    hold = {e["device"]: e["t"] for e in after if e["packet"] == "VELOCITY" and e["data"] == [0.0]}
    standby = {e["device"]: e["t"] for e in after if e["packet"] == "MODE" and e["data"] == [0]}
    assert set(hold) == set(standby) == {*P.DEVICE_IDS, P.JAW_DEVICE_ID}  # the jaws too (issue 29)
    assert all(standby[d] >= hold[d] for d in P.DEVICE_IDS)
    last = {e["device"]: e["data"][0] for e in rx if e["packet"] == "POSITION"}
    np.testing.assert_allclose([last[d] for d in P.DEVICE_IDS], goal, atol=1e-6)  # it reached the goal first
    rec = load_recording(tmp_path / "r.csv")
    assert np.all(np.abs(rec.meas[-1] - goal) < np.radians(0.5))


def test_an_arm_that_cannot_follow_does_not_settle_exit_1_and_is_left_holding_the_goal(tmp_path, capsys):
    """A sluggish arm (position loop 0.3 /s instead of 10 /s) and a 0.5 s settle timeout (the least
    allowed): it is
    still far from the goal when the wait ends; exit 1 and a message; no stop commands (it keeps
    driving to the goal setpoint, in position mode)."""
    log = tmp_path / "emu.jsonl"
    goal = START + np.radians([10.0, 5.0, -5.0, 10.0])
    csv = _trajectory_csv(tmp_path / "t.csv", delta_deg=(10.0, 5.0, -5.0, 10.0))
    with EmulatorProcess(_emulator("--log", str(log), "--position-gain", "0.3")) as emu:
        rc = main(["replay", str(csv), "--no-scene-check", "--port", emu.path, "--record", str(tmp_path / "r.csv"), "--no-plot",
                   "--settle-timeout", "0.5", "--tracking-tolerance", "0.1745"])  # 10 deg, the most allowed: out of this 10 deg move's way
    cap = capsys.readouterr()
    assert rc == 1, cap.err
    assert "did not settle" in cap.err
    m = re.search(r"did not settle within ([\d.]+) deg of the goal in ([\d.]+) s", cap.err)
    assert m and float(m.group(2)) == pytest.approx(0.5)
    rec = load_recording(tmp_path / "r.csv")
    far = np.abs(np.degrees(rec.meas[-1] - goal))
    assert far.max() > float(m.group(1))  # what the arm reported: really not at the goal
    rx = received(read_log(log))
    assert not [e for e in rx if e["packet"] in ("MODE", "VELOCITY")]  # left holding, not stopped
    last = {e["device"]: e["data"][0] for e in rx if e["packet"] == "POSITION"}
    np.testing.assert_allclose([last[d] for d in P.DEVICE_IDS], goal, atol=1e-6)
