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
