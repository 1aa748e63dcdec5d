"""Faults: the arm stops answering, Ctrl-C, and trajectories that must not be sent at all.

The emulator runs as its own process on a real pseudo-terminal and logs every packet it receives,
so the tests see what the bridge sent after the fault.
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import alpha5_planner
from alpha5_planner import params as P
from alpha5_planner.bridge.emulator import EmulatorProcess, read_log
from alpha5_planner.bridge.recording import load_recording
from alpha5_planner.cli import main
from alpha5_planner.trajectory import Trajectory, time_parameterize

START = np.radians([100.0, 100.0, 100.0, 100.0])
RATE = 50.0


def long_trajectory_csv(path: Path) -> Path:
    # about 4 s: 90 deg on the base at 0.8 of 30 deg/s, a little on the others
    goal = START + np.radians([90.0, 20.0, -20.0, 60.0])
    time_parameterize([START, goal], v_max=P.V_MAX * 0.8).to_csv(path)
    return path


def emulator_args(*extra):
    return ["--pty", "--initial-q", *map(str, START), *extra]


def stop_commands_after(events, t_from):
    """Times at which every joint had received VELOCITY 0 and then MODE STANDBY, after t_from."""
    later = [e for e in events if e.get("event") == "rx" and e["t"] >= t_from]
    hold = {e["device"]: e["t"] for e in later if e["packet"] == "VELOCITY" and e["data"] == [0.0]}
    standby = {e["device"]: e["t"] for e in later if e["packet"] == "MODE" and e["data"] == [0]}
    return hold, standby


def wait_for_standby(log, timeout=10.0):
    """The emulator's log once every joint has been put in standby (or after the timeout)."""
    deadline = time.monotonic() + timeout
    while True:
        events = read_log(log)
        standby = {e["device"] for e in events if e.get("packet") == "MODE" and e["data"] == [0]}
        if standby >= set(P.DEVICE_IDS) or time.monotonic() > deadline:
            time.sleep(0.1)  # the repeat of the stop commands
            return read_log(log)
        time.sleep(0.05)


def ticks_on_the_wire(events, t_until=None):
    """Setpoint ticks the emulator received (each tick is one REQUEST per joint, after start-up)."""
    # a tick asks each joint for POSITION alone; the connect-time read of the arm's limits
    # (bridge.arm_info.read_arm) asks for several ids at once and is not a tick
    requests = [e for e in events if e.get("event") == "rx" and e["packet"] == "REQUEST"
                and e["data"] == [0x03] and (t_until is None or e["t"] < t_until)]
    return len(requests) // len(P.DEVICE_IDS) - 1  # minus the start-up position reads


def assert_recording_intact(rec_file, rec, samples_reported):
    """Every sample the bridge measured is in the file, whole; one every tick, no long gap."""
    lines = rec_file.read_text().splitlines()
    assert len(lines) == len(rec) + 1 and all(len(line.split(",")) == 9 for line in lines)
    assert len(rec) == samples_reported
    dt = np.diff(rec.t)
    assert np.all(dt > 0) and np.all(dt < 0.2)  # a missed tick under load, never a hole
    assert np.median(dt) == pytest.approx(1 / RATE, rel=0.1)


def test_emulator_stops_answering_mid_stream(tmp_path, capsys):
    traj = long_trajectory_csv(tmp_path / "traj.csv")
    log = tmp_path / "emu.jsonl"
    rec_file = tmp_path / "rec.csv"
    timeout = 0.3
    with EmulatorProcess(emulator_args("--stop-answering-after", "1.0", "--log", str(log))) as emu:
        t0 = time.monotonic()
        rc = main(["replay", str(traj), "--port", emu.path, "--record", str(rec_file),
                   "--feedback-timeout", str(timeout), "--no-scene-check"])
        elapsed = time.monotonic() - t0
        events = wait_for_standby(log)  # the emulator may lag on a busy machine: let it read all
    err = capsys.readouterr().err
    assert rc == 1
    assert "no position feedback" in err and "timeout 0.30 s" in err
    assert "the arm was commanded to hold still and then standby, and the port closed" in err
    assert elapsed < 1.0 + timeout + 1.5 + 2.0  # start-up (the checks, the reply-time probe) included

    (muted,) = [e["t"] for e in events if e.get("event") == "muted"]
    hold, standby = stop_commands_after(events, muted)
    assert set(hold) == set(standby) == {*P.DEVICE_IDS, P.JAW_DEVICE_ID}  # the jaws too (issue 29)
    # within the feedback timeout (plus a tick and scheduling slack on a shared machine)
    assert max(standby.values()) - muted <= timeout + 0.4
    assert all(standby[d] >= hold[d] for d in P.DEVICE_IDS)
    first_setpoint = min(e["t"] for e in events if e.get("event") == "rx" and e["packet"] == "POSITION")
    assert max(standby.values()) - first_setpoint < 1.0 + timeout + 1.5  # well before the 4 s trajectory's end
    # never left mid-command: nothing but the stop after the last STANDBY
    last_standby = max(standby.values())
    assert not [e for e in events if e.get("event") == "rx" and e["t"] > last_standby and e["packet"] == "POSITION"]

    rec = load_recording(rec_file)
    samples = int(re.search(r"(\d+) samples kept in", err).group(1))
    ticks, missed = map(int, re.search(r"(\d+) ticks sent, (\d+) without a complete answer", err).groups())
    assert_recording_intact(rec_file, rec, samples)
    assert ticks == ticks_on_the_wire(events)  # the bridge's count is what went over the line
    assert samples == ticks - missed  # every answered tick recorded
    before = ticks_on_the_wire(events, t_until=muted)
    assert 0.8 * before <= samples <= before  # answered up to the fault (a late tick under load is missed)
    assert rec.t[-1] == pytest.approx(1.0, abs=0.15)  # samples right up to the fault


def test_sigint_during_a_replay_holds_and_stands_by(tmp_path):
    traj = long_trajectory_csv(tmp_path / "traj.csv")
    log = tmp_path / "emu.jsonl"
    rec_file = tmp_path / "rec.csv"
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(alpha5_planner.__file__).resolve().parent.parent)
    with EmulatorProcess(emulator_args("--log", str(log))) as emu:
        proc = subprocess.Popen(
            [sys.executable, "-m", "alpha5_planner", "replay", str(traj), "--port", emu.path,
             "--record", str(rec_file), "--no-plot", "--no-scene-check"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )
        try:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:  # wait for half a second of streaming
                if rec_file.exists() and len(rec_file.read_text().splitlines()) > 26:
                    break
                time.sleep(0.02)
            t_sig = time.monotonic()
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=10)
            t_exit = time.monotonic()
        finally:
            if proc.poll() is None:
                proc.kill()
        events = wait_for_standby(log)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "hold still and then standby" in err
    assert t_exit - t_sig < 2.0

    last_setpoint = max(e["t"] for e in events if e["packet"] == "POSITION")
    hold, standby = stop_commands_after(events, last_setpoint)
    assert set(hold) == set(standby) == {*P.DEVICE_IDS, P.JAW_DEVICE_ID}  # the jaws too (issue 29)
    rec = load_recording(rec_file)
    samples = int(re.search(r"(\d+) samples kept in", err).group(1))
    assert samples > 25
    assert_recording_intact(rec_file, rec, samples)
    assert 0.8 * ticks_on_the_wire(events) <= samples <= ticks_on_the_wire(events)


def test_trajectory_outside_the_limits_is_refused_before_a_byte_is_sent(tmp_path, capsys):
    master, slave = os.openpty()
    try:
        port = os.ttyname(slave)
        # elbow beyond 200 deg
        q = np.tile(START, (3, 1))
        q[1:, 2] = np.radians(203.0)
        bad = tmp_path / "bad.csv"
        Trajectory(t=[0.0, 5.0, 6.0], q=q, qd=np.zeros((3, 4))).to_csv(bad)
        # too fast: the wrist at 70 deg/s
        fast = tmp_path / "fast.csv"
        t = np.linspace(0, 1, 11)
        qf = START + np.outer(t, np.radians([0, 0, 0, 70.0]))
        Trajectory(t=t, q=qf, qd=np.tile(np.radians([0, 0, 0, 70.0]), (11, 1))).to_csv(fast)
        failed = tmp_path / "failed.json"
        failed.write_text(json.dumps({"status": "stuck", "success": False, "path": [START.tolist()] * 2}))
        outside = tmp_path / "outside.json"
        outside.write_text(json.dumps({"status": "reached", "success": True,
                                       "path": [START.tolist(), (START + [0, 0, 0, 5.0]).tolist()]}))
        cases = [(bad, "joint 'elbow' position"), (fast, "joint 'wrist' speed"),
                 (failed, "the plan did not succeed"), (outside, "wrist")]  # named by check_plan_file or check_limits
        for f, why in cases:
            rc = main(["replay", str(f), "--port", port, "--record", str(tmp_path / "r.csv"), "--no-scene-check"])
            err = capsys.readouterr().err
            assert rc == 2, err
            assert "refused, nothing was sent" in err and why in err
        assert not (tmp_path / "r.csv").exists()  # not even the recording was started
        r, _, _ = select.select([master], [], [], 0.3)
        assert r == []  # not a byte on the line
    finally:
        os.close(master)
        os.close(slave)


def test_the_link_vanishing_mid_stream_is_reported_and_the_recording_kept(tmp_path, capsys):
    import threading

    traj = long_trajectory_csv(tmp_path / "traj.csv")
    rec_file = tmp_path / "rec.csv"
    with EmulatorProcess(emulator_args()) as emu:
        threading.Timer(1.5, emu.proc.kill).start()  # the cable is pulled (after the connect checks and probe)
        rc = main(["replay", str(traj), "--port", emu.path, "--record", str(rec_file), "--no-plot", "--no-scene-check"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "failed" in err and "the hold and standby commands could not all be sent" in err
    rec = load_recording(rec_file)
    samples = int(re.search(r"(\d+) samples kept in", err).group(1))
    assert samples > 20
    assert_recording_intact(rec_file, rec, samples)
