"""The emulator: protocol answers, dynamics, modes, heartbeat and fault injection.

In-process emulator (a thread) on a real pseudo-terminal, talked to through the real Transport.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge import protocol as pr
from alpha5_planner.bridge.emulator import ArmModel, Emulator, EmulatorProcess, Faults, default_devices
from alpha5_planner.bridge.protocol import Mode, Packet, PacketID
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.exceptions import BridgeError, BridgeTimeoutError

Q0 = np.radians([100.0, 100.0, 100.0, 100.0])
ALL_IDS = (
    PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT, PacketID.MODE, PacketID.POSITION_LIMITS,
    PacketID.VELOCITY_LIMITS, PacketID.CURRENT_LIMITS, PacketID.SERIAL_NUMBER, PacketID.MODEL_NUMBER,
    PacketID.INTERNAL_TEMPERATURE,
)


@pytest.fixture
def link():
    with Emulator(initial_q=Q0) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            yield emu, tr


def test_every_device_answers_every_request(link):
    emu, tr = link
    for dev in (0x01, 0x02, 0x03, 0x04, 0x05):
        got = tr.request(dev, *ALL_IDS)
        assert set(got) == set(ALL_IDS)
        more = tr.request(dev, PacketID.VOLTAGE, PacketID.SOFTWARE_VERSION, PacketID.DEVICE_ID)
        assert more[PacketID.VOLTAGE].floats()[0] == pytest.approx(24.0)
        assert more[PacketID.DEVICE_ID].data == bytes([dev])
        assert len(more[PacketID.SOFTWARE_VERSION].data) == 3
        assert got[PacketID.MODE].data == bytes([Mode.STANDBY])
        assert got[PacketID.SERIAL_NUMBER].floats()[0] == 1000 + dev
    for j, dev in enumerate(P.DEVICE_IDS):
        got = tr.request(dev, PacketID.POSITION, PacketID.POSITION_LIMITS, PacketID.VELOCITY_LIMITS)
        assert got[PacketID.POSITION].floats()[0] == pytest.approx(Q0[j], abs=1e-6)
        assert got[PacketID.POSITION_LIMITS].floats() == pytest.approx((P.Q_MAX[j], P.Q_MIN[j]), abs=1e-6)  # [max, min]
        assert got[PacketID.VELOCITY_LIMITS].floats() == pytest.approx((P.V_MAX[j], -P.V_MAX[j]), abs=1e-6)
    jaws = tr.request(0x01, PacketID.POSITION_LIMITS)[PacketID.POSITION_LIMITS].floats()
    assert jaws == pytest.approx((22.0, 0.0))  # mm


def test_broadcast_request_gets_one_answer_per_device(link):
    emu, tr = link
    tr.send(pr.request_packet(pr.BROADCAST, PacketID.MODEL_NUMBER))
    time.sleep(0.1)
    assert all(tr.latest(d, PacketID.MODEL_NUMBER) is not None for d in (1, 2, 3, 4, 5))


def test_position_setpoint_is_followed_at_the_rated_speed_and_reached(link):
    emu, tr = link
    dev, j = 0x04, 1  # shoulder, 30 deg/s
    target = Q0[j] + math.radians(12.0)
    tr.send(pr.position_packet(dev, target))
    t0 = time.monotonic()
    samples = []
    while time.monotonic() - t0 < 1.3:
        got = tr.request(dev, PacketID.POSITION, PacketID.VELOCITY, PacketID.MODE)
        samples.append((time.monotonic(), got[PacketID.POSITION].floats()[0], got[PacketID.VELOCITY].floats()[0]))
        time.sleep(0.02)
    assert got[PacketID.MODE].data == bytes([Mode.POSITION])
    t, q, v = map(np.array, zip(*samples))
    assert np.all(np.abs(v) <= P.V_MAX[j] * (1 + 1e-6))
    assert np.max(np.abs(v)) > 0.95 * P.V_MAX[j]  # it does run at the rated speed
    assert np.all(np.diff(q) >= -1e-6)  # monotonic: no overshoot and back
    assert q[-1] == pytest.approx(target, abs=math.radians(0.05))  # 12 deg at 30 deg/s: 0.4 s, ramps, settling
    # the other joints did not move
    assert emu.state(0x05).position == pytest.approx(Q0[0])


def test_out_of_limit_position_is_ignored(link):
    emu, tr = link
    tr.send(pr.position_packet(0x03, P.Q_MAX[2] + 0.1))
    time.sleep(0.2)
    s = emu.state(0x03)
    assert s.mode == Mode.STANDBY and s.position == pytest.approx(Q0[2])


def test_velocity_is_clamped_and_modes_are_honoured(link):
    emu, tr = link
    tr.send(pr.velocity_packet(0x02, 10.0))  # far above the wrist's 50 deg/s
    time.sleep(0.5)
    s = emu.state(0x02)
    assert s.mode == Mode.VELOCITY and s.velocity == pytest.approx(P.V_MAX[3])
    tr.send(pr.mode_packet(0x02, Mode.STANDBY))
    time.sleep(0.5)  # decelerates at 10 * V_MAX: stopped within 0.1 s
    stopped_at = emu.state(0x02).position
    assert emu.state(0x02).velocity == 0.0
    time.sleep(0.1)
    assert emu.state(0x02).position == stopped_at
    # DISABLE: setpoints are ignored until a MODE comes
    tr.send(pr.mode_packet(0x05, Mode.DISABLE), pr.position_packet(0x05, Q0[0] + 0.2))
    time.sleep(0.2)
    assert emu.state(0x05).position == pytest.approx(Q0[0]) and emu.state(0x05).mode == Mode.DISABLE
    tr.send(pr.mode_packet(0x05, Mode.POSITION))  # holds where it is
    time.sleep(0.1)
    s = emu.state(0x05)
    assert s.mode == Mode.POSITION and s.target_position == pytest.approx(Q0[0])
    assert tr.request(0x05, PacketID.MODE)[PacketID.MODE].data == bytes([Mode.POSITION])


def test_heartbeat_sends_unasked(link):
    emu, tr = link
    tr.send(pr.heartbeat_set_packet(0x03, PacketID.POSITION, PacketID.VELOCITY), pr.heartbeat_frequency_packet(0x03, 20))
    time.sleep(0.15)
    first = tr.latest(0x03, PacketID.VELOCITY)
    time.sleep(0.5)
    last = tr.latest(0x03, PacketID.POSITION)
    assert first is not None and last is not None and last[0] > first[0]
    got = tr.request(0x03, PacketID.HEARTBEAT_FREQUENCY, PacketID.HEARTBEAT_SET)
    assert got[PacketID.HEARTBEAT_FREQUENCY].data == bytes([20])
    n0 = tr.stats.received.packets
    time.sleep(0.5)
    assert 12 <= tr.stats.received.packets - n0 <= 30  # 2 packets at 20 Hz for 0.5 s = 20
    assert got[PacketID.HEARTBEAT_SET].data == bytes([PacketID.POSITION, PacketID.VELOCITY] + [0] * 8)  # 10 bytes
    # once set, a heartbeat cannot be stopped (the manufacturer's statement, see the emulator docstring)
    tr.send(pr.heartbeat_frequency_packet(0x03, 0), pr.heartbeat_set_packet(0x03))
    time.sleep(0.1)
    n0 = tr.stats.received.packets
    time.sleep(0.3)
    assert tr.stats.received.packets - n0 >= 6
    assert emu.model.ignored["heartbeat stop"] == 2


def test_heartbeat_stoppable_when_asked():
    with Emulator(initial_q=Q0, heartbeat_stoppable=True, heartbeats={0x03: (20, (PacketID.POSITION,))}) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            time.sleep(0.2)
            assert tr.latest(0x03, PacketID.POSITION) is not None
            tr.send(pr.heartbeat_frequency_packet(0x03, 0))
            time.sleep(0.1)
            n0 = tr.stats.received.packets
            time.sleep(0.3)
            assert tr.stats.received.packets == n0


def test_corrupted_bytes_are_rejected_and_counted_not_delivered():
    # Seeded corruption of about 1 byte in 5 frames; the CRC-8 catches them (a corrupted frame
    # could pass it with odds of 1 in 256, so the seed is fixed and the run is short).
    with Emulator(initial_q=Q0, faults=Faults(corrupt_rate=0.02, seed=1)) as emu:
        with Transport(emu.start_pty(), timeout=0.03, retries=0) as tr:
            answers = []
            for _ in range(40):
                answers += tr.request_many([(d, [PacketID.POSITION]) for d in P.DEVICE_IDS], timeout=0.05)
            delivered = [a[PacketID.POSITION] for a in answers if PacketID.POSITION in a]
            assert tr.stats.received.rejected > 0  # corruption happened and was caught
            assert len(delivered) > 0.6 * len(answers)
            true = dict(zip(P.DEVICE_IDS, Q0))
            assert all(abs(p.floats()[0] - true[p.device_id]) < 1e-6 for p in delivered)


def test_dropped_bytes_and_latency():
    with Emulator(initial_q=Q0, faults=Faults(latency=0.08)) as emu:
        with Transport(emu.start_pty()) as tr:
            with pytest.raises(BridgeTimeoutError):
                tr.request(0x05, PacketID.POSITION, timeout=0.03, retries=0)
            time.sleep(0.1)  # let the late answer arrive, so it cannot answer the next request
            t0 = time.monotonic()
            tr.request(0x05, PacketID.POSITION, timeout=0.3, retries=0)
            assert time.monotonic() - t0 >= 0.08
    with Emulator(initial_q=Q0, faults=Faults(drop_rate=1.0)) as emu:
        with Transport(emu.start_pty()) as tr:
            with pytest.raises(BridgeTimeoutError):
                tr.request(0x05, PacketID.POSITION, timeout=0.05, retries=1)
            tr.send(pr.position_packet(0x05, Q0[0] + 0.05))  # still obeys
            time.sleep(0.5)
            assert emu.state(0x05).position == pytest.approx(Q0[0] + 0.05, abs=1e-3)


def test_stop_answering_after_the_first_setpoint():
    with Emulator(initial_q=Q0, faults=Faults(stop_answering_after=0.2)) as emu:
        with Transport(emu.start_pty(), timeout=0.05, retries=0) as tr:
            tr.request(0x05, PacketID.POSITION)  # answers before any setpoint, however long
            time.sleep(0.3)
            tr.request(0x05, PacketID.POSITION)
            tr.send(pr.position_packet(0x05, Q0[0]))
            tr.request(0x05, PacketID.POSITION)
            time.sleep(0.25)
            with pytest.raises(BridgeTimeoutError):
                tr.request(0x05, PacketID.POSITION)
            assert emu.muted
            tr.send(pr.mode_packet(0x05, Mode.DISABLE))  # still obeyed and logged
            time.sleep(0.1)
            assert emu.state(0x05).mode == Mode.DISABLE
            assert emu.received[-1][1] == pr.mode_packet(0x05, Mode.DISABLE)


def test_arm_model_dynamics_are_speed_and_acceleration_limited():
    devs = default_devices(Q0)
    model = ArmModel(devs, now=0.0)
    d = devs[0x05]
    model.handle(pr.position_packet(0x05, float(Q0[0] + 1.0)), 0.0)
    prev_v, t = 0.0, 0.0
    for _ in range(400):  # 4 s at 10 ms
        t += 0.01
        model.advance(t)
        assert abs(d.velocity) <= d.v_max + 1e-12
        assert abs(d.velocity - prev_v) <= d.accel * 0.01 + 1e-9
        assert d.position <= Q0[0] + 1.0 + 1e-6  # no overshoot
        prev_v = d.velocity
    assert d.position == pytest.approx(Q0[0] + 1.0, abs=1e-4)
    assert model.handle(Packet(0x07, PacketID.REQUEST, bytes([PacketID.POSITION])), t) == []  # no such device
    with pytest.raises(BridgeError, match="outside the travel"):
        default_devices(np.radians([400, 0, 0, 0]))
    with pytest.raises(BridgeError, match="probability"):
        Faults(drop_rate=1.5)


def test_emulate_command_over_tcp_as_a_separate_process():
    with EmulatorProcess(["--tcp", "0", "--initial-q", "10", "20", "30", "40", "--deg"]) as emu:
        assert emu.path.startswith("socket://127.0.0.1:")
        with Transport(emu.path, timeout=0.2) as tr:
            (x,) = tr.request(0x03, PacketID.POSITION)[PacketID.POSITION].floats()
            assert x == pytest.approx(math.radians(30), abs=1e-6)


# --- the behaviours the protocol documents give the arm ------------------------------------------


def _read_limits(tr, dev, pid):
    hi, lo = tr.request(dev, pid)[pid].floats()  # [max, min]
    return lo, hi


def test_custom_position_limits_narrow_the_factory_limits_never_widen(link):
    emu, tr = link
    sh = 0x04
    tr.send(pr.limits_packet(sh, PacketID.POSITION_LIMITS, math.radians(250), math.radians(-10)))  # wider both ways
    time.sleep(0.05)
    assert _read_limits(tr, sh, PacketID.POSITION_LIMITS) == pytest.approx((0.0, math.radians(200)), abs=1e-6)
    tr.send(pr.limits_packet(sh, PacketID.POSITION_LIMITS, math.radians(115), math.radians(10)))
    time.sleep(0.05)
    assert _read_limits(tr, sh, PacketID.POSITION_LIMITS) == pytest.approx((math.radians(10), math.radians(115)), abs=1e-6)
    # a setpoint beyond the custom limit is ignored, one inside is followed
    tr.send(pr.position_packet(sh, math.radians(130)))
    time.sleep(0.3)
    assert emu.state(sh).position == pytest.approx(Q0[1], abs=1e-9) and emu.state(sh).mode == Mode.STANDBY
    assert emu.model.ignored["position setpoint outside the limits"] == 1
    tr.send(pr.position_packet(sh, math.radians(105)))
    time.sleep(0.6)
    assert math.degrees(emu.state(sh).position) == pytest.approx(105.0, abs=0.05)
    # an inverted pair is not a range: ignored
    tr.send(pr.limits_packet(sh, PacketID.POSITION_LIMITS, math.radians(20), math.radians(90)))
    time.sleep(0.05)
    assert _read_limits(tr, sh, PacketID.POSITION_LIMITS) == pytest.approx((math.radians(10), math.radians(115)), abs=1e-6)


def _speed(emu, dev, over):
    """The device's mean speed over the next ``over`` seconds, timed by the emulator's own clock."""
    t0, s0 = emu.timed_state(dev)
    time.sleep(over)
    t1, s1 = emu.timed_state(dev)
    return (s1.position - s0.position) / (t1 - t0)


def test_both_ends_of_velocity_limits_are_honoured_and_never_widened(link):
    emu, tr = link
    base = 0x05
    tr.send(pr.limits_packet(base, PacketID.VELOCITY_LIMITS, 5.0, -0.1))  # max beyond rated: cut to 30 deg/s
    time.sleep(0.05)
    assert _read_limits(tr, base, PacketID.VELOCITY_LIMITS) == pytest.approx((-0.1, P.V_MAX[0]), abs=1e-6)
    tr.send(pr.velocity_packet(base, -1.0))  # clamped to the minimum, -0.1 rad/s
    time.sleep(0.3)
    assert _speed(emu, base, 0.4) == pytest.approx(-0.1, rel=0.05)
    # position mode: down at most 0.1 rad/s, up at the rated speed
    tr.send(pr.position_packet(base, Q0[0] + 1.0))
    time.sleep(0.5)
    assert _speed(emu, base, 0.4) == pytest.approx(P.V_MAX[0], rel=0.05)
    tr.send(pr.position_packet(base, Q0[0] - 1.0))
    time.sleep(0.5)
    assert _speed(emu, base, 0.4) == pytest.approx(-0.1, rel=0.05)


@pytest.mark.parametrize("mode", [Mode.DISABLE, Mode.PASSIVE])
def test_disable_and_passive_ignore_control_packets(link, mode):
    emu, tr = link
    tr.send(pr.mode_packet(0x03, mode))
    time.sleep(0.05)
    tr.send(pr.position_packet(0x03, Q0[2] + 0.3), pr.velocity_packet(0x03, 0.2))
    time.sleep(0.3)
    s = emu.state(0x03)
    assert s.mode == mode and s.position == pytest.approx(Q0[2], abs=1e-9)
    assert emu.model.ignored[f"control packet in {mode.name}"] == 2
    assert tr.request(0x03, PacketID.MODE)[PacketID.MODE].data == bytes([mode])


def test_unknown_mode_is_refused(link):
    emu, tr = link
    tr.send(pr.mode_packet(0x02, Mode.POSITION))
    tr.send(pr.mode_packet(0x02, 0x7E))
    time.sleep(0.1)
    assert emu.state(0x02).mode == Mode.POSITION and emu.model.ignored["unknown mode"] == 1


def test_request_is_answered_for_at_most_ten_ids(link):
    emu, tr = link
    ids = [PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT, PacketID.MODE, PacketID.POSITION_LIMITS,
           PacketID.VELOCITY_LIMITS, PacketID.CURRENT_LIMITS, PacketID.INTERNAL_TEMPERATURE, PacketID.VOLTAGE,
           PacketID.DEVICE_ID, PacketID.SOFTWARE_VERSION, PacketID.DEVICE_TYPE]
    n0 = tr.stats.received.packets
    tr.send(Packet(0x02, PacketID.REQUEST, bytes(ids)))  # 12 ids: more than the protocol allows
    time.sleep(0.2)
    assert tr.stats.received.packets - n0 == 10
    assert tr.latest(0x02, PacketID.DEVICE_ID) is not None and tr.latest(0x02, PacketID.SOFTWARE_VERSION) is None


def test_device_type_and_firmware_version_are_answered():
    with Emulator(initial_q=Q0, software_version=(2, 0, 7), legacy_ids=False) as emu:
        with Transport(emu.start_pty(), timeout=0.1, retries=0) as tr:
            for dev in (0x01, 0x02, 0x05):
                got = tr.request(dev, PacketID.DEVICE_TYPE, PacketID.SOFTWARE_VERSION)
                assert len(got[PacketID.DEVICE_TYPE].data) == 1
                assert got[PacketID.SOFTWARE_VERSION].data == bytes([2, 0, 7])
            assert tr.request(0x01, PacketID.DEVICE_TYPE)[PacketID.DEVICE_TYPE].data != \
                tr.request(0x02, PacketID.DEVICE_TYPE)[PacketID.DEVICE_TYPE].data  # linear jaws, rotary joint
            with pytest.raises(BridgeTimeoutError):  # current firmware: dropped ids go unanswered
                tr.request(0x03, PacketID.SERIAL_NUMBER)
            with pytest.raises(BridgeTimeoutError):
                tr.request(0x03, PacketID.MODEL_NUMBER)


def test_hardware_status_is_sent_unasked_at_1_hz_while_a_fault_is_set():
    with Emulator(initial_q=Q0, faults=Faults(hardware={0x04: ("encoder",)})) as emu:
        with Transport(emu.start_pty(), timeout=0.1, stop_on_fault=False) as tr:
            time.sleep(2.5)
            faults = tr.hardware_faults
            assert [f.device_id for f in faults] == [0x04] * len(faults) and 2 <= len(faults) <= 4
            assert faults[0].flags == ("encoder",)
            gaps = np.diff([f.time for f in faults])
            assert np.all(np.abs(gaps - 1.0) < 0.15)
            status = tr.request(0x04, PacketID.HARDWARE_STATUS)[PacketID.HARDWARE_STATUS]
            assert pr.hardware_status_flags(status.data) == ("encoder",)
            assert pr.hardware_status_flags(tr.request(0x03, PacketID.HARDWARE_STATUS)[PacketID.HARDWARE_STATUS].data) == ()
            emu.set_fault(0x04)  # cleared: no more unasked status
            time.sleep(0.2)
            n = len(tr.hardware_faults)
            time.sleep(1.3)
            assert len(tr.hardware_faults) == n


def _request_time(tr, dev, ids) -> float:
    t = time.monotonic()
    tr.request(dev, *ids)
    return time.monotonic() - t


def test_the_line_has_a_real_rate():
    ids = [PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT, PacketID.POSITION_LIMITS, PacketID.VELOCITY_LIMITS,
           PacketID.CURRENT_LIMITS, PacketID.INTERNAL_TEMPERATURE, PacketID.VOLTAGE, PacketID.MODE, PacketID.DEVICE_ID]
    wire = pr.request_packet(0x02, *ids).encode()
    answers = sum(len(p.encode()) for p in ArmModel(default_devices(Q0)).handle(Packet(0x02, PacketID.REQUEST, bytes(ids)), 0.0))
    floor = (len(wire) + answers) / 11520.0  # bytes at 115200 baud, 10 bits a byte
    assert floor > 0.009
    with Emulator(initial_q=Q0) as emu:
        with Transport(emu.start_pty(), timeout=0.5) as tr:
            times = [_request_time(tr, 0x02, ids) for _ in range(5)]
            assert min(times) >= 0.95 * floor
    with Emulator(initial_q=Q0, line_rate=False) as emu:
        with Transport(emu.start_pty(), timeout=0.5) as tr:
            times = [_request_time(tr, 0x02, ids) for _ in range(5)]
            assert min(times) < 0.6 * floor


def test_heartbeats_beyond_the_line_saturate_it():
    # every device sending 10 packets at 40 Hz: 5 x 10 x ~11 bytes x 40 = 22,000 bytes/s, twice the line
    ids = (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT, PacketID.POSITION_LIMITS, PacketID.VELOCITY_LIMITS,
           PacketID.CURRENT_LIMITS, PacketID.INTERNAL_TEMPERATURE, PacketID.VOLTAGE, PacketID.MODE, PacketID.DEVICE_ID)
    with Emulator(initial_q=Q0, heartbeats={d: (40, ids) for d in (1, 2, 3, 4, 5)}) as emu:
        with Transport(emu.start_pty(), timeout=0.05, retries=0) as tr:
            time.sleep(1.5)
            t0 = time.monotonic()
            n0 = tr.stats.received.packets
            time.sleep(1.0)
            rate = (tr.stats.received.packets - n0) / (time.monotonic() - t0)
            assert rate < 0.65 * 2000  # 2000 packets/s asked for; the line carries about half
            assert emu.tx_dropped > 0
            with pytest.raises(BridgeTimeoutError):  # an answer waits behind a second of backlog
                tr.request(0x02, PacketID.SOFTWARE_VERSION)


def test_jaws_move_at_their_rated_speed_in_position_mode(link):
    emu, tr = link
    assert emu.state(0x01).position == 0.0
    tr.send(pr.position_packet(0x01, 10.0))  # mm
    time.sleep(0.8)
    assert _speed(emu, 0x01, 1.0) == pytest.approx(3.0, rel=0.03)  # mm/s, the manual's rated speed
    assert emu.state(0x01).mode == Mode.POSITION
    time.sleep(2.5)
    assert emu.state(0x01).position == pytest.approx(10.0, abs=0.01)
    tr.send(pr.position_packet(0x01, 30.0))  # beyond the 22 mm travel: ignored
    time.sleep(0.2)
    assert emu.state(0x01).target_position == pytest.approx(10.0)
