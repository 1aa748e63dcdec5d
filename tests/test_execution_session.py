"""The bridge's one execution path (:mod:`alpha5_planner.bridge.session`) piece by piece: the port
lock's names, the guards' bounds, the tick guard on synthetic readings, the per-tick source API
(what teleoperation uses) on the emulator, and the CLI's refusals (approach without a terminal,
the margin, pick --start away from the arm)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import alpha5_planner
from alpha5_planner import params as P
from alpha5_planner.bridge.emulator import Emulator
from alpha5_planner.bridge.protocol import Mode, PacketID
from alpha5_planner.bridge.session import (ALL_DEVICES, BOUNDS, ExecutionSession, TickGuard, TickLimits, check_bound,
                                           exclusive_port, normalise_port)
from alpha5_planner.cli import main
from alpha5_planner.exceptions import (BridgeError, ConfigurationError, FeedbackLostError, TrackingLostError,
                                       TrajectoryError)
from alpha5_planner.trajectory import time_parameterize

ROOT = Path(alpha5_planner.__file__).resolve().parent.parent
D = np.radians
Q0 = D([5.0, 90.0, 125.0, 0.0])


@pytest.fixture(autouse=True)
def _lock_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("ALPHA5_LOCK_DIR", str(tmp_path / "locks"))


def test_one_name_per_port(tmp_path):
    assert normalise_port("socket://LocalHost:4000") == normalise_port("socket://127.0.0.1:4000/") == "socket://127.0.0.1:4000"
    assert normalise_port("socket://10.0.0.2:4000") != normalise_port("socket://10.0.0.2:4001")
    dev = tmp_path / "ttyX"
    dev.write_text("")
    link = tmp_path / "by-id"
    link.symlink_to(dev)
    assert normalise_port(str(link)) == normalise_port(str(dev))  # /dev/serial/by-id/... and /dev/ttyUSB0: one port
    with exclusive_port(str(link)):
        with pytest.raises(BridgeError, match="is in use by another program"):
            with exclusive_port(str(dev)):
                pass


def test_a_pty_is_locked_against_another_process():
    master, slave = os.openpty()
    try:
        port = os.ttyname(slave)
        code = ("import sys; from alpha5_planner.bridge.session import exclusive_port\n"
                "try:\n    exclusive_port(sys.argv[1]).__enter__()\nexcept Exception as e:\n    print(e); sys.exit(7)\n")
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        with exclusive_port(port):
            r = subprocess.run([sys.executable, "-c", code, port], capture_output=True, text=True, env=env, timeout=30)
        assert r.returncode == 7 and "is in use by another program" in r.stdout
        r = subprocess.run([sys.executable, "-c", code, port], capture_output=True, text=True, env=env, timeout=30)
        assert r.returncode == 0, r.stdout  # released
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize("name, value, ok", [
    ("feedback_timeout", 0.05, True), ("feedback_timeout", 1.0, True), ("feedback_timeout", math.inf, False),
    ("feedback_timeout", 0.0, False), ("feedback_timeout", math.nan, False), ("feedback_timeout", 2.0, False),
    ("tracking_tolerance", math.radians(10.0), True), ("tracking_tolerance", 1e9, False),
    ("tracking_tolerance", 0.0, False), ("rate", 0.5, False), ("rate", 1000.0, False), ("rate", 50.0, True),
    ("react_rate", 100.0, True), ("react_rate", 101.0, False), ("margin", 0.0, False), ("margin", 0.002, True),
])
def test_the_guards_bounds(name, value, ok):
    if ok:
        assert check_bound(name, value) == value
    else:
        lo, hi = BOUNDS[name]
        with pytest.raises(ConfigurationError, match=f"outside the allowed range \\[{lo:g}, {hi:g}\\].*no setting turns"):
            check_bound(name, value)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _run_guard(readings, setpoint_of, limits=TickLimits(rate_hz=100.0)):
    """Feed the guard ``readings(k)`` and the setpoints ``setpoint_of(k, q)`` at 100 Hz for 2 s."""
    clock = Clock()
    q = readings(0)
    g = TickGuard(limits, q, clock=clock)
    for k in range(200):
        clock.t = k * limits.period
        q = readings(k)
        g.measured(q)
        g.commanded(setpoint_of(k, q), q)
    return g


def test_the_tick_guard_passes_an_arm_that_follows_even_at_half_the_loop_gain():
    v = D([20.0, 0.0, 0.0, 0.0])  # commanded 20 deg/s on the base
    for share in (1.0, 0.5):  # the arm moves at the commanded speed, or at half of it (a slower loop)
        g = _run_guard(lambda k: Q0 + share * v * k * 0.01, lambda k, q: q + 0.1 * v)
        assert g.worst == 0.0


def test_the_tick_guard_stops_biased_frozen_and_runaway_feedback():
    v = D([0.0, -19.0, 0.0, 0.0])
    # biased: the arm sits at its setpoint, the reading says it is 1.9 deg off, the commands push on
    with pytest.raises(TrackingLostError, match="joint 'shoulder'.*moved only"):
        _run_guard(lambda k: Q0 + 1e-7 * (k % 2), lambda k, q: q + 0.1 * v)  # (encoder noise: not frozen)
    # frozen: bit-identical readings while commanded 0.5 deg away
    with pytest.raises(FeedbackLostError, match="frozen feedback"):
        _run_guard(lambda k: Q0.copy(), lambda k, q: q + D([0.0, 0.0, 0.0, 0.5]))
    # a runaway: commanded still, measured moving 20 deg/s
    with pytest.raises(TrackingLostError, match="joint 'elbow'.*moved \\+"):
        _run_guard(lambda k: Q0 + D([0.0, 0.0, 20.0, 0.0]) * k * 0.01, lambda k, q: q)


def test_the_tick_guard_stops_on_old_obstacle_poses():
    g = TickGuard(TickLimits(obstacle_timeout=0.2), Q0)
    g.obstacles({"fish": 0.1})
    with pytest.raises(FeedbackLostError, match="obstacle 'fish': its pose is 0.25 s old"):
        g.obstacles({"fish": 0.25, "ball": 0.0})


def test_the_obstacle_timeout_is_derived_from_the_rates_and_bounded():
    from alpha5_planner.bridge.session import obstacle_timeout
    from alpha5_planner.reactive.sources import PoseStream

    # three of the source's periods plus two ticks: unknown source (10 Hz assumed) at 100 Hz
    assert obstacle_timeout(100.0) == pytest.approx(0.32)
    assert obstacle_timeout(100.0, 50.0) == pytest.approx(0.08)
    assert obstacle_timeout(10.0, 30.0) == pytest.approx(0.3)
    assert obstacle_timeout(100.0, 1000.0) == pytest.approx(0.05)  # never below the bound's 0.05 s
    # the default limits follow the rate (it was a fixed 0.3 s at any rate and any source)
    assert TickLimits(rate_hz=100.0).obstacle_timeout == pytest.approx(0.32)
    assert TickLimits(rate_hz=20.0, pose_rate_hz=50.0).obstacle_timeout == pytest.approx(0.16)
    assert TickLimits(rate_hz=100.0, pose_rate_hz=PoseStream(rate_hz=50).rate_hz).obstacle_timeout == pytest.approx(0.08)
    # a source too slow for the bound is refused, never waited for longer
    with pytest.raises(ConfigurationError, match="a pose source at 2 Hz is too slow .* 1.52 s, .*the source needs 3.1 Hz or more"):
        TickLimits(rate_hz=100.0, pose_rate_hz=2.0)
    for bad in (0.0, -5.0, float("nan"), "fast"):
        with pytest.raises(ConfigurationError, match="pose source rate"):
            obstacle_timeout(100.0, bad)
    with pytest.raises(ConfigurationError, match="obstacle timeout 5 s is outside the allowed range \\[0.05, 1\\] s"):
        TickLimits(obstacle_timeout=5.0)
    g = TickGuard(TickLimits(rate_hz=100.0, pose_rate_hz=50.0), Q0)
    g.obstacles({"fish": 0.07})
    with pytest.raises(FeedbackLostError, match="its pose is 0.09 s old .*allowed 0.08 s"):
        g.obstacles({"fish": 0.09})


def _assert_held(emu):
    last = {}
    for _, p in list(emu.received):
        if p.packet_id in (PacketID.POSITION, PacketID.VELOCITY, PacketID.MODE):
            last[p.device_id] = p
    assert set(last) == set(ALL_DEVICES)
    assert all(p.packet_id == PacketID.MODE and p.data == bytes((Mode.STANDBY,)) for p in last.values())


def test_a_per_tick_source_moves_the_arm_and_a_bad_setpoint_stops_it(robot):
    """The teleoperation API: ``run_ticks(source)``; every setpoint checked before it is sent."""
    with Emulator(initial_q=Q0) as emu:
        url = emu.start_tcp(0)
        target = Q0 + D([0.0, 0.0, 0.0, 6.0])

        def source(t, q):  # the wrist to +6 deg at 20 deg/s, then done
            if np.abs(q - target).max() < D(0.2):
                return None
            return q + np.clip(target - q, -D(20.0) * 0.1, D(20.0) * 0.1)

        seen = []
        with ExecutionSession(url, command="teleop", rate_hz=50) as s:
            res = s.run_ticks(source, limits=TickLimits(rate_hz=50), robot=robot, check=lambda sp, q: seen.append(sp))
        assert res.finished and res.sent == len(seen) > 10
        assert abs(emu.state(0x02).position - target[3]) < D(0.3)
        sent = [p.floats()[0] for _, p in list(emu.received) if p.packet_id == PacketID.POSITION and p.device_id == 0x02]
        np.testing.assert_allclose(sent, [sp[3] for sp in seen], atol=1e-6)  # what was checked is what went out

        calls = []

        def bad(t, q):  # the fourth setpoint leaves the travel
            calls.append(t)
            return q + (D([0.0, 0.0, 0.0, 400.0]) if len(calls) > 3 else 0.0)

        with pytest.raises(TrajectoryError, match="joint 'wrist'.*outside"):
            with ExecutionSession(url, command="teleop", rate_hz=50) as s:
                s.run_ticks(bad, limits=TickLimits(rate_hz=50))
        time.sleep(0.1)
        _assert_held(emu)
        assert max(p.floats()[0] for _, p in list(emu.received)
                   if p.packet_id == PacketID.POSITION and p.device_id == 0x02) < D(10.0)  # the bad one never went out


def short_csv(path: Path) -> Path:
    time_parameterize([Q0, Q0 + D([10.0, 5.0, -5.0, 10.0])], v_max=P.V_MAX * 0.8).to_csv(path)
    return path


def test_an_approach_move_needs_a_terminal_or_yes(tmp_path, capsys):
    csv = short_csv(tmp_path / "t.csv")
    with Emulator(initial_q=Q0 + D([8.0, 0.0, 0.0, 0.0])) as emu:
        url = emu.start_pty()
        rc = main(["replay", str(csv), "--no-scene-check", "--port", url, "--record", str(tmp_path / "a.csv"),
                   "--no-plot", "--approach"])
        cap = capsys.readouterr()
        assert rc == 2 and "no terminal to ask on: add --yes" in cap.err, cap.err
        assert "approach move: from (0.2269, 1.5708, 2.1817, 0.0000) rad to (0.0873, 1.5708, 2.1817, 0.0000) rad in" in cap.out
        assert "clearance" in cap.out and "(margin 2.0 mm)" in cap.out
        assert not [p for _, p in list(emu.received) if p.packet_id != PacketID.REQUEST]  # nothing but requests


def test_the_checklists_approach_line_is_the_one_replay_prints(tmp_path, capsys):
    """docs/hardware-day.md step 4 quotes what ``--approach`` shows (an emulator 10 deg away on every
    joint but the shoulder's 10 and the elbow's -5): the quote is the line replay prints, to the letter."""
    import json

    doc = (ROOT / "docs" / "hardware-day.md").read_text()
    quoted = [ln for ln in doc.splitlines() if ln.startswith("approach move: from")]
    assert len(quoted) == 1, quoted
    plan = tmp_path / "free.json"  # the checklist's plan starts at the thesis's start (5, 90, 125, 0) deg
    plan.write_text(json.dumps({"path": np.vstack([Q0, Q0 + D([0.0, 2.0, 0.0, 0.0])]).tolist(), "success": True}))
    with Emulator(initial_q=D([15.0, 100.0, 120.0, 10.0])) as emu:
        url = emu.start_pty()
        rc = main(["replay", str(plan), "--port", url, "--record", str(tmp_path / "a.csv"), "--no-plot",
                   "--approach", "--deg"])
        cap = capsys.readouterr()
    assert rc == 2 and "no terminal to ask on: add --yes" in cap.err, cap.err
    assert quoted[0] in cap.out.splitlines(), (quoted[0], cap.out)


def test_a_plan_closer_than_the_margin_is_refused_saying_both(tmp_path, capsys):
    csv = short_csv(tmp_path / "t.csv")
    rc = main(["replay", str(csv), "--no-scene-check", "--emulator", "--record", str(tmp_path / "r.csv"), "--no-plot",
               "--margin", "0.05"])
    err = capsys.readouterr().err
    assert rc == 2 and "refused, nothing was sent" in err and "(allowed: more than 50.0 mm)" in err, err
    assert " mm " in err.split("(allowed")[0][-40:]  # the measured clearance, then the margin
    assert not (tmp_path / "r.csv").exists()


def test_pick_on_a_port_reads_the_arm_before_planning(tmp_path, capsys):
    """``pick --port``: the arm is read first; a --start it is not at is refused (nothing planned, nothing sent)."""
    with Emulator(initial_q=Q0 + D([20.0, 0.0, 0.0, 0.0])) as emu:
        url = emu.start_pty()
        t0 = time.monotonic()
        rc = main(["pick", "--scene", str(ROOT / "examples" / "pick_pipes.toml"), "--start", "5", "90", "125", "0",
                   "--deg", "--port", url, "--record", str(tmp_path / "r.csv")])
        cap = capsys.readouterr()
        assert rc == 2 and "the arm is at (25.00, 90.00, 125.00, 0.00) deg, 20.00 deg from --start" in cap.err, cap.err
        assert "omit --start to plan from where the arm is" in cap.err
        assert "pick 'smolt'" not in cap.out and time.monotonic() - t0 < 10  # refused before planning
        assert not [p for _, p in list(emu.received) if p.packet_id != PacketID.REQUEST]


@pytest.mark.slow
def test_pick_on_a_port_plans_from_where_the_arm_is(tmp_path, capsys):
    from alpha5_planner.task.pick_replay import TaskRecording

    here = Q0 + D([10.0, 0.0, 0.0, 0.0])
    with Emulator(initial_q=here) as emu:  # the jaws closed, as the command's --start-jaws 0 says
        url = emu.start_pty()
        rc = main(["pick", "--scene", str(ROOT / "examples" / "pick_pipes.toml"), "--port", url,
                   "--record", str(tmp_path / "r.csv")])
        cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "the task starts there" in cap.out
    rec = TaskRecording.read(tmp_path / "r.csv")
    arm = np.isfinite(rec.cmd[:, 0])
    np.testing.assert_allclose(rec.cmd[arm][0, :4], here, atol=D(0.5))


@pytest.mark.slow
def test_an_approach_move_is_confirmed_on_a_terminal_or_by_yes(tmp_path):
    csv = short_csv(tmp_path / "t.csv")
    with Emulator(initial_q=Q0 + D([8.0, 0.0, 0.0, 0.0])) as emu:
        url = emu.start_pty()
        for answer, rc_want in (("n\n", 2), ("y\n", 0)):
            master, slave = os.openpty()
            proc = subprocess.Popen([sys.executable, "-m", "alpha5_planner", "replay", str(csv), "--no-scene-check",
                                     "--port", url, "--record", str(tmp_path / f"{rc_want}.csv"), "--no-plot",
                                     "--approach"], stdin=slave, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
            os.write(master, answer.encode())
            out, err = proc.communicate(timeout=60)
            os.close(master)
            os.close(slave)
            assert proc.returncode == rc_want, err
            assert "move the arm along it? [y/N]" in out
        rc = main(["replay", str(csv), "--no-scene-check", "--port", url, "--record", str(tmp_path / "b.csv"),
                   "--no-plot", "--approach", "--yes"])  # a script: --yes
        assert rc == 0
        np.testing.assert_allclose(emu.joint_positions(), Q0 + D([10.0, 5.0, -5.0, 10.0]), atol=D(0.2))
