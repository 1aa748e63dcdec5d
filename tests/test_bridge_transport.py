"""The transport over pyserial's ``loop://`` (every byte written comes back): no hardware."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from alpha5_planner.bridge.protocol import PacketID, mode_packet, position_packet, request_packet
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.exceptions import BridgeError, BridgeTimeoutError, PacketError


def wait_for(predicate, timeout=1.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def test_packets_written_come_back_through_the_reader_thread():
    with Transport("loop://") as tr:
        tr.send(position_packet(0x05, 1.25), mode_packet(0x04, 2))
        assert wait_for(lambda: tr.latest(0x04, PacketID.MODE) is not None)
        _, p = tr.latest(0x05, PacketID.POSITION)
        assert p.floats()[0] == pytest.approx(1.25)
        assert tr.latest(0x04, PacketID.MODE)[1].data == b"\x02"
        s = tr.stats
        assert s.sent_packets == 2 and s.received.packets == 2 and s.received.rejected == 0


def test_request_times_out_after_its_retries_with_a_clear_message():
    # On a loopback only our own REQUEST comes back, never an answer.
    with Transport("loop://", timeout=0.02, retries=2) as tr:
        t0 = time.monotonic()
        with pytest.raises(BridgeTimeoutError, match=r"device 0x05 did not answer packet id\(s\) 0x03 .*3 attempts"):
            tr.request(0x05, PacketID.POSITION)
        assert time.monotonic() - t0 >= 3 * 0.02
        assert tr.stats.retries == 2 and tr.stats.timeouts == 3
        assert tr.latest(0x05, PacketID.REQUEST)[1] == request_packet(0x05, PacketID.POSITION)


def test_request_many_matches_answers_by_device_and_packet_id():
    # The setpoint sent as an extra loops back as a POSITION from device 5: that is the answer
    # the device-5 query waits for; device 4 gets none.
    with Transport("loop://") as tr:
        answers = tr.request_many([(0x05, [PacketID.POSITION]), (0x04, [PacketID.POSITION])],
                                  timeout=0.05, extra=[position_packet(0x05, 0.5)])
        assert answers[0][PacketID.POSITION].floats()[0] == pytest.approx(0.5)
        assert answers[1] == {}


def test_half_duplex_discards_its_own_echo():
    with Transport("loop://", half_duplex=True) as tr:
        tr.send(position_packet(0x05, 1.0), position_packet(0x04, 2.0))
        assert wait_for(lambda: tr.stats.echoes_dropped == 2)
        assert tr.latest(0x05, PacketID.POSITION) is None
        with pytest.raises(PacketError, match="broadcast"):
            tr.request(0xFF, PacketID.POSITION)


def test_bad_port_and_closed_port_raise_bridge_errors():
    with pytest.raises(BridgeError, match="cannot open serial port '/dev/does-not-exist'"):
        Transport("/dev/does-not-exist")
    tr = Transport("loop://")
    tr.close()
    tr.close()  # idempotent
    with pytest.raises(BridgeError, match="closed"):
        tr.send(position_packet(0x05, 1.0))


def test_the_planning_core_never_imports_the_bridge():
    code = (
        "import importlib, sys\n"
        "for m in ('alpha5_planner.params', 'alpha5_planner.trajectory', 'alpha5_planner.planning'):\n"
        "    importlib.import_module(m)  # each must exist: a missing one fails, not passes\n"
        "print(sorted(m for m in sys.modules if m.startswith(('serial', 'cobs', 'crcmod', 'alpha5_planner.bridge'))))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
