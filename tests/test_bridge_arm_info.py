"""The bridge reads the arm before it moves it: its own limits, status, firmware and heartbeats.

Every arm here is an emulator on a real pseudo-terminal, set up the way the manufacturer's tools
would set up an arm: by sending it POSITION_LIMITS / VELOCITY_LIMITS / HEARTBEAT packets over the
line. What the bridge then sent is read back from the emulator's raw received bytes.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge import protocol as pr
from alpha5_planner.bridge.arm_info import (
    LINE_BYTES_PER_S,
    bus_budget,
    check_against_arm,
    read_arm,
    refuse_for_arm,
)
from alpha5_planner.bridge.emulator import Emulator, EmulatorProcess, Faults
from alpha5_planner.bridge.protocol import Packet, PacketID, PacketReader
from alpha5_planner.bridge.streamer import StreamConfig, stream
from alpha5_planner.execution import checker
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.exceptions import BridgeError, BridgeTimeoutError, HardwareFaultError, TrajectoryError
from alpha5_planner.trajectory import time_parameterize


def CHECK():
    """The check of the exact setpoints (issue 11) against the arm itself, free space."""
    from alpha5_planner.robot import load_robot

    return checker(load_robot(), None)

ROOT = Path(__file__).resolve().parent.parent
START = np.radians([5.0, 90.0, 125.0, 10.0])
GOAL = np.radians([5.0, 130.0, 100.0, 10.0])  # the shoulder to 130 deg
SHOULDER = 0x04


def configure(url: str, *packets: Packet) -> None:
    """Set the arm up as the maker's tools would: packets over the line, then hang up."""
    with Transport(url, timeout=0.1) as tr:
        tr.send(*packets)
        time.sleep(0.1)


def packets_received(emu: Emulator) -> list[Packet]:
    """Decode the emulator's raw received bytes independently of its own reader."""
    return PacketReader().feed(bytes(emu.raw_received))


def test_read_arm_reports_the_limits_set_over_the_protocol_and_where_they_differ():
    with Emulator(initial_q=START) as emu:
        url = emu.start_pty()
        configure(url, pr.limits_packet(SHOULDER, PacketID.POSITION_LIMITS, math.radians(115), 0.0),
                  pr.limits_packet(0x02, PacketID.VELOCITY_LIMITS, 0.3, -0.2))
        with Transport(url, timeout=0.1) as tr:
            report = read_arm(tr)
    lo, hi = report.position_limits()
    assert lo == pytest.approx(P.Q_MIN, abs=1e-6)
    assert hi == pytest.approx([P.Q_MAX[0], math.radians(115), P.Q_MAX[2], P.Q_MAX[3]], abs=1e-6)
    assert report.velocity_limits() == pytest.approx([P.V_MAX[0], P.V_MAX[1], P.V_MAX[2], 0.2], abs=1e-6)
    assert report.measured_q() == pytest.approx(START, abs=1e-6)
    diffs = {(d.joint, d.kind): d for d in report.differences()}
    assert set(diffs) == {("shoulder", "position max"), ("wrist", "speed")}
    assert diffs[("shoulder", "position max")].narrower and diffs[("wrist", "speed")].narrower
    assert "shoulder (0x04) position max: arm 115.00 deg, model 200.00 deg" in report.format()
    assert report.device(0x01).position_limits == pytest.approx((0.0, 22.0))  # the jaws, mm
    assert report.faults() == [] and report.heartbeats() == {}
    # only requests went out
    assert {p.packet_id for p in packets_received(emu)[2:]} == {PacketID.REQUEST}


def test_narrowed_position_limit_is_refused_before_any_setpoint_is_written():
    traj = time_parameterize([START, GOAL], v_max=P.V_MAX * 0.9)
    with Emulator(initial_q=START) as emu:
        url = emu.start_pty()
        configure(url, pr.limits_packet(SHOULDER, PacketID.POSITION_LIMITS, math.radians(115), 0.0))
        n_config = len(packets_received(emu))
        with Transport(url, timeout=0.1) as tr:
            report = read_arm(tr)
            with pytest.raises(TrajectoryError) as e:
                refuse_for_arm(report, traj, rate_hz=50.0, lead=0.1)
        after = packets_received(emu)[n_config:]
    msg = str(e.value)
    assert "'shoulder'" in msg and "POSITION_LIMITS maximum 115.00 deg" in msg and "at t = " in msg
    # the first time named is when the setpoint q + lead qd first passes 115 deg
    t_first = float(msg.split("at t = ")[1].split(" s")[0])
    times = np.arange(0, traj.duration, 1e-3)
    q, qd = traj.evaluate(times)
    assert t_first == pytest.approx(times[np.argmax(q[:, 1] + 0.1 * qd[:, 1] > math.radians(115))], abs=0.021)
    assert after and {p.packet_id for p in after} == {PacketID.REQUEST}  # on the raw bytes: requests only
    assert np.all(emu.joint_positions() == START)


def test_narrowed_velocity_limit_is_refused_and_a_trajectory_within_it_is_tracked():
    slow = 0.15  # rad/s on the shoulder
    fast = time_parameterize([START, GOAL], v_max=P.V_MAX * 0.9)
    with Emulator(initial_q=START) as emu:
        url = emu.start_pty()
        configure(url, pr.limits_packet(SHOULDER, PacketID.VELOCITY_LIMITS, slow, -slow))
        with Transport(url, timeout=0.1) as tr:
            report = read_arm(tr)
            with pytest.raises(TrajectoryError, match=r"'shoulder' \(device 0x04\) speed .* VELOCITY_LIMITS maximum 8.59 deg/s") as e:
                refuse_for_arm(report, fast, rate_hz=50.0)
            fit = float(str(e.value).split("it would fit at ")[1].split(" ")[0])
            assert fit == pytest.approx(slow / np.abs(fast.qd[:, 1]).max(), abs=0.01)
            assert not any(p.packet_id == PacketID.POSITION for p in packets_received(emu))
            # re-timed within the arm's own speeds, it is accepted and the arm follows it
            v = np.minimum(P.V_MAX, report.velocity_limits()) * 0.9
            retimed = time_parameterize([START, GOAL], v_max=v)
            refuse_for_arm(report, retimed, rate_hz=50.0, lead=0.1)
            recorded = []

            class Rec:
                samples = 0

                def append(self, t, cmd, meas):
                    recorded.append((t, cmd, meas))
                    self.samples += 1

            result = stream(tr, retimed, config=StreamConfig(settle_timeout=2.0), recorder=Rec(), check=CHECK())
    assert result.settled
    err = np.array([m - c for _, c, m in recorded])
    assert np.degrees(np.abs(err).max()) < 1.5  # tracked: never the 24 deg lag of an unchecked run


def test_hardware_status_fault_stops_the_run_with_its_name():
    traj = time_parameterize([START, np.radians([60.0, 120.0, 100.0, 90.0])], v_max=P.V_MAX * 0.8)
    assert traj.duration > 2.5
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            report = read_arm(tr)
            refuse_for_arm(report, traj)

            def inject():
                time.sleep(0.8)
                emu.set_fault(0x03, "overcurrent")

            threading.Thread(target=inject, daemon=True).start()
            t0 = time.monotonic()
            with pytest.raises(HardwareFaultError, match=r"device 0x03 \(elbow\) reports overcurrent"):
                stream(tr, traj, check=CHECK())
            stopped_after = time.monotonic() - t0
            time.sleep(0.2)
    assert stopped_after < 1.5  # within a tick or two of the status packet, not at the end (> 2.5 s)
    last = packets_received(emu)[-8:]
    assert any(p.packet_id == PacketID.MODE and p.data == bytes([pr.Mode.STANDBY]) for p in last)


def test_a_fault_present_at_connect_is_refused():
    with Emulator(initial_q=START, faults=Faults(hardware={0x02: ("encoder",)})) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            report = read_arm(tr)
    assert report.faults() == ["device 0x02 (wrist): encoder"]
    with pytest.raises(BridgeError, match="hardware fault .* encoder"):
        refuse_for_arm(report)


@pytest.mark.parametrize("reply, reason", [("long", "POSITION of 40 bytes"), ("nan", "POSITION not finite"),
                                           ("far", "POSITION outside the travel")])
def test_implausible_position_replies_are_dropped_and_counted(reply, reason):
    with Emulator(initial_q=START, faults=Faults(position_reply=reply)) as emu:
        with Transport(emu.start_pty(), timeout=0.05, retries=1) as tr:
            with pytest.raises(BridgeTimeoutError):
                tr.request(0x04, PacketID.POSITION)
            assert tr.latest(0x04, PacketID.POSITION) is None
            st = tr.stats
    assert st.implausible == 2 and dict(st.implausible_reasons) == {reason: 2}
    # the frames themselves were fine: the CRC-8 passed, only the contents were wrong
    assert st.received.rejected == 0


def test_rotary_angle_near_two_pi_at_the_zero_stop_is_a_small_negative_angle():
    # loop:// hands back what is written: the bytes of a base at -0.4 deg reported as 359.6 deg
    with Transport("loop://", timeout=0.05, retries=0) as tr:
        tr.send(pr.position_packet(0x05, 2 * math.pi - math.radians(0.4)))
        time.sleep(0.1)
        (x,) = tr.latest(0x05, PacketID.POSITION)[1].floats()
        assert math.degrees(x) == pytest.approx(-0.4, abs=1e-3)
        # the shoulder at 359.6 deg is also just below its 0 stop; 300 deg on it is implausible
        tr.send(pr.position_packet(0x04, math.radians(359.6)), pr.position_packet(0x04, math.radians(300.0)))
        time.sleep(0.1)
        (x,) = tr.latest(0x04, PacketID.POSITION)[1].floats()
        assert math.degrees(x) == pytest.approx(-0.4, abs=1e-3)
        # the base at 340 deg is inside its 350 deg travel: left alone
        tr.send(pr.position_packet(0x05, math.radians(340.0)))
        time.sleep(0.1)
        (x,) = tr.latest(0x05, PacketID.POSITION)[1].floats()
        assert math.degrees(x) == pytest.approx(340.0, abs=1e-3)
        st = tr.stats
    assert st.wrapped == 2 and st.implausible == 1


def test_a_joint_at_its_zero_stop_reported_near_two_pi_starts_without_a_false_start_error():
    # the emulator's base sits at 0 and reports its angle as the arm's older documents say,
    # 0..2 pi: just below 0 reads as 359.7 deg. The start check must see 0, not 360.
    traj = time_parameterize([np.radians([0.0, 90.0, 125.0, 10.0]), np.radians([20.0, 90.0, 125.0, 10.0])],
                             v_max=P.V_MAX * 0.9)
    with Emulator(initial_q=traj.start, faults=Faults(angle_offset={0x05: -math.radians(0.3)})) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            (x,) = tr.request(0x05, PacketID.POSITION)[PacketID.POSITION].floats()
            assert math.degrees(x) == pytest.approx(-0.3, abs=1e-3)
            result = stream(tr, traj, check=CHECK())
            assert tr.stats.wrapped >= 2 and tr.stats.implausible == 0
    assert result.settled


def test_bus_budget_counts_the_stream_and_the_heartbeats():
    b = bus_budget(50.0)
    assert b.host_to_arm == 4 * (10 + 7) * 50  # POSITION setpoint (10 bytes) + REQUEST (7) per joint
    assert b.arm_to_host == 4 * 10 * 50 and b.warning is None and not b.saturated
    assert len(pr.position_packet(5, 1.0).encode()) == 10 and len(pr.request_packet(5, 3).encode()) == 7
    # heartbeats: 5 devices x (POSITION, VELOCITY, CURRENT) at 100 Hz = 15,000 bytes/s > the line
    b = bus_budget(50.0, heartbeat_bytes_per_s=5 * 3 * 10 * 100)
    assert b.saturated and "exceeds the line" in b.warning and b.load == pytest.approx(17000 / LINE_BYTES_PER_S)
    assert bus_budget(50.0, half_duplex=True).load == pytest.approx((3400 + 2000) / LINE_BYTES_PER_S)


def test_heartbeats_left_on_are_detected_and_a_saturated_line_is_refused():
    traj = time_parameterize([START, GOAL], v_max=P.V_MAX * 0.5)
    ids = (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT)
    with Emulator(initial_q=START) as emu:
        url = emu.start_pty()
        configure(url, *(p for d in (1, 2, 3, 4, 5) for p in (pr.heartbeat_set_packet(d, *ids),
                                                               pr.heartbeat_frequency_packet(d, 100))))
        with Transport(url, timeout=0.1) as tr:
            report = read_arm(tr)
            n_before = len(packets_received(emu))
            with pytest.raises(BridgeError, match="exceeds the line"):
                refuse_for_arm(report, traj)
            assert len(packets_received(emu)) == n_before
    # on a saturated line the read-back may be lost in the queue; the traffic measured is the line itself
    assert report.heartbeat_bytes_per_s() > 0.8 * LINE_BYTES_PER_S
    # heartbeats the line can carry: read back from the devices, and only counted
    with Emulator(initial_q=START, heartbeats={5: (100, ids), 2: (10, (PacketID.POSITION,))}) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            report = read_arm(tr)
    assert report.heartbeats() == {5: (100, ids), 2: (10, (PacketID.POSITION,))}
    assert report.position_heartbeat_hz() == pytest.approx([100, 0, 0, 10])
    budget = refuse_for_arm(report, traj)
    assert budget.heartbeats == pytest.approx(3 * 10 * 100 + 10 * 10, rel=0.05) and budget.warning is None


def test_check_against_arm_takes_plain_limits_and_names_the_first_breach():
    traj = time_parameterize([START, GOAL], v_max=P.V_MAX * 0.9)
    lo, hi = P.Q_MIN.copy(), P.Q_MAX.copy()
    check_against_arm(traj, arm_position_limits=(lo, hi), arm_velocity_limits=P.V_MAX)
    hi[2] = math.radians(120)  # the elbow starts at 125 deg: broken at t = 0
    with pytest.raises(TrajectoryError, match=r"'elbow' .* at t = 0.000 s"):
        check_against_arm(traj, arm_position_limits=(lo, hi), arm_velocity_limits=P.V_MAX)


def test_probe_works_on_current_firmware_without_serial_and_model_numbers():
    args = ["--pty", "--no-legacy-ids", "--initial-q", "5", "90", "125", "10", "--deg",
            "--position-limits", "4", "0", "115", "--heartbeat", "5", "20", "0x03"]
    with EmulatorProcess(args) as emu:
        r = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay.py"), "--probe", "--port", emu.path],
                           capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert out.count("sw 1.12.5") == 5 and out.count("not answered (optional): SERIAL_NUMBER, MODEL_NUMBER") == 5
    assert "shoulder (0x04) position max: arm 115.00 deg, model 200.00 deg (the arm's is narrower)" in out
    assert "heartbeats left on: 0x05 20 Hz" in out
    assert "FAULT" not in out and "NOT ANSWERED" not in out


# --- the commands: alpha5 replay and alpha5 react read the arm and refuse ---------------------------


def write_plan(path: Path, *points) -> Path:
    import json

    path.write_text(json.dumps({"status": "reached", "success": True, "scene": None, "path": [list(map(float, p)) for p in points]}))
    return path


@pytest.mark.parametrize("setup, expect", [
    ((pr.limits_packet(SHOULDER, PacketID.POSITION_LIMITS, math.radians(115), 0.0),),
     "no setpoint was sent: setpoint of joint 'shoulder' at t = "),
    ((pr.limits_packet(SHOULDER, PacketID.VELOCITY_LIMITS, 0.15, -0.15),),
     "no setpoint was sent: joint 'shoulder' setpoint step "),
    (tuple(p for d in (1, 2, 3, 4, 5) for p in (pr.heartbeat_set_packet(d, PacketID.POSITION, PacketID.VELOCITY,
                                                                          PacketID.CURRENT),
                                                 pr.heartbeat_frequency_packet(d, 100))),
     "the planned traffic exceeds the line"),
])
def test_alpha5_replay_refuses_what_the_arm_forbids_before_any_setpoint(tmp_path, capsys, setup, expect):
    from alpha5_planner.cli import main

    plan = write_plan(tmp_path / "plan.json", START, GOAL)
    rec = tmp_path / "rec.csv"
    with Emulator(initial_q=START) as emu:
        url = emu.start_pty()
        configure(url, *setup)
        n_config = len(packets_received(emu))
        rc = main(["replay", str(plan), "--port", url, "--record", str(rec)])
        after = packets_received(emu)[n_config:]
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "alpha5 replay: refused, n" in err and expect in err  # limits: by the check of the exact setpoints
    assert after and {p.packet_id for p in after} == {PacketID.REQUEST}  # the raw bytes: requests only
    assert not rec.exists()


def test_alpha5_replay_refuses_an_arm_with_a_fault_and_runs_a_good_one(tmp_path, capsys):
    from alpha5_planner.cli import main

    plan = write_plan(tmp_path / "plan.json", START, START + np.radians([0, 0, 0, 20]))
    with Emulator(initial_q=START, faults=Faults(hardware={0x02: ("encoder",)})) as emu:
        rc = main(["replay", str(plan), "--port", emu.start_pty(), "--record", str(tmp_path / "a.csv"), "--no-plot"])
    assert rc == 2 and "device 0x02 (wrist): encoder" in capsys.readouterr().err
    with Emulator(initial_q=START, position_limits={SHOULDER: (0.0, math.radians(115))}) as emu:
        rc = main(["replay", str(plan), "--port", emu.start_pty(), "--record", str(tmp_path / "b.csv"), "--no-plot"])
        q = emu.joint_positions()
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "the arm's own limits differ from the model's" in out and "shoulder (0x04) position max" in out
    assert math.degrees(q[3] - START[3]) == pytest.approx(20.0, abs=0.2)


def test_alpha5_react_refuses_a_goal_beyond_the_arms_limit_and_keeps_to_its_speeds(tmp_path, capsys):
    from alpha5_planner.cli import main

    scene = ROOT / "examples" / "crossing_fish.toml"
    args = ["react", "--start", "60", "110", "100", "0", "--goal", "130", "110", "100", "0", "--deg",
            "--scene", str(scene), "--quiet"]
    start = np.radians([60.0, 110.0, 100.0, 0.0])
    with Emulator(initial_q=start) as emu:
        url = emu.start_pty()
        configure(url, pr.limits_packet(0x05, PacketID.POSITION_LIMITS, math.radians(120), 0.0))
        n_config = len(packets_received(emu))
        rc = main([*args, "--record", str(tmp_path / "a.csv"), "--port", url])
        after = packets_received(emu)[n_config:]
    err = capsys.readouterr().err
    assert rc == 2 and "refused, nothing was sent" in err and "--goal (against the arm's own POSITION_LIMITS)" in err
    assert {p.packet_id for p in after} == {PacketID.REQUEST}
    slow = 0.25  # rad/s on the base, below the controller's own 0.9 x 30 deg/s
    with Emulator(initial_q=start, velocity_limits={0x05: (-slow, slow)}) as emu:
        samples, done = [], threading.Event()

        def sample():  # what the arm did: the emulator's base, position and time taken together
            while not done.wait(0.02):  # (under its lock: exact however late this thread runs)
                t_s, s = emu.timed_state(0x05)
                samples.append((t_s, s.position))

        threading.Thread(target=sample, daemon=True).start()
        # the emulator shares this process (and its interpreter lock) with the controller: a loaded
        # host starved its answers for the default 0.3 s once; this test is not about the watchdog
        rc = main([*args, "--record", str(tmp_path / "b.csv"), "--port", emu.start_pty(), "--feedback-timeout", "1.0"])
        done.set()
    assert rc == 0, capsys.readouterr()
    t, x = np.array([s[0] for s in samples]), np.array([s[1] for s in samples])
    assert math.degrees(x[-1]) == pytest.approx(130.0, abs=2.0)
    k = 10  # 0.2 s windows: the emulator integrates up to a packet's arrival, a few ms ahead at most
    speed = np.abs(x[k:] - x[:-k]) / (t[k:] - t[:-k])
    # kept to the arm's own speed, and used it: the controller commands 0.9 of it; a 0.2 s window
    # on a loaded host (late ticks) measured 0.80 at worst, a controller at half the limit 0.5
    assert speed.max() <= slow * 1.02 and speed.max() > 0.7 * slow
    # the controller itself kept within it (the emulator would clamp any faster demand, so look at
    # what was commanded): without the arm's limits it commands the base at up to 0.32 rad/s here
    from alpha5_planner.bridge.recording import load_recording

    r = load_recording(tmp_path / "b.csv")
    w = 20
    cmd_speed = np.abs(r.cmd[w:, 0] - r.cmd[:-w, 0]) / (r.t[w:] - r.t[:-w])
    assert cmd_speed.max() <= slow * 1.05


def test_alpha5_emulate_sets_a_fault_at_start_and_refuses_bad_options(capsys):
    from alpha5_planner.cli import main

    with EmulatorProcess(["--pty", "--fault", "overcurrent@3", "--velocity-limits", "2", "-0.2", "0.3"]) as emu:
        r = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay.py"), "--probe", "--port", emu.path],
                           capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert "FAULT device 0x03 (elbow): overcurrent" in r.stdout
    assert "wrist (0x02) speed: arm 11.46 deg/s, model 50.00 deg/s (the arm's is narrower)" in r.stdout  # min(0.3, 0.2)
    for bad, why in ((["--fault", "bogus"], "unknown --fault 'bogus'"),
                     (["--position-limits", "9", "0", "1"], "device 0x09"),
                     (["--heartbeat", "5", "10"], "--heartbeat takes DEV HZ and 1 to 10 packet ids"),
                     (["--software-version", "1.2"], "X.Y.Z")):
        assert main(["emulate", "--pty", "--duration", "0.1", *bad]) == 2
        assert why in capsys.readouterr().err


@pytest.mark.parametrize("mode", [pr.Mode.DISABLE, pr.Mode.PASSIVE])
def test_a_joint_in_a_mode_that_ignores_setpoints_is_refused(mode):
    traj = time_parameterize([START, GOAL], v_max=P.V_MAX * 0.5)
    with Emulator(initial_q=START) as emu:
        url = emu.start_pty()
        configure(url, pr.mode_packet(0x03, mode))
        with Transport(url, timeout=0.1) as tr:
            report = read_arm(tr)
    assert report.device(0x03).mode == mode
    with pytest.raises(BridgeError, match=f"device 0x03 \\(elbow\\) is in {mode.name}: in that mode a device ignores"):
        refuse_for_arm(report, traj)


def test_alpha5_react_stops_on_a_hardware_fault_with_its_name(tmp_path, capsys):
    from alpha5_planner.cli import main

    start = np.radians([60.0, 110.0, 100.0, 0.0])
    with Emulator(initial_q=start) as emu:
        url = emu.start_pty()
        threading.Timer(1.0, emu.set_fault, args=(0x04, "encoder")).start()
        t0 = time.monotonic()
        rc = main(["react", "--start", "60", "110", "100", "0", "--goal", "130", "110", "100", "0", "--deg",
                   "--scene", str(ROOT / "examples" / "crossing_fish.toml"), "--quiet",
                   "--record", str(tmp_path / "r.csv"), "--port", url])
        elapsed = time.monotonic() - t0
        time.sleep(0.1)
        last = packets_received(emu)[-8:]
    err = capsys.readouterr().err
    assert rc == 1 and "device 0x04 (shoulder) reports encoder" in err and "recording kept" in err
    assert elapsed < 2.5  # stopped at the fault, not at the goal (about 4 s away)
    assert any(p.packet_id == PacketID.MODE and p.data == bytes([pr.Mode.STANDBY]) for p in last)
