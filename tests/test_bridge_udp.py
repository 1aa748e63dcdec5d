"""The UDP link (the arm's Ethernet side): the same frames in datagrams, on a real local socket."""

from __future__ import annotations

import time

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge import keepout as K
from alpha5_planner.bridge.emulator import Emulator, EmulatorProcess
from alpha5_planner.bridge.protocol import PacketID, position_packet
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.cli import main
from alpha5_planner.exceptions import BridgeError

Q0 = np.radians([5.0, 90.0, 125.0, 10.0])


def test_requests_setpoints_and_keep_out_volumes_travel_over_udp():
    with Emulator(initial_q=Q0) as emu:
        url = emu.start_udp(0)
        assert url.startswith("udp://127.0.0.1:")
        with Transport(url) as t:
            got = t.request(0x03, PacketID.POSITION, PacketID.MODE)
            assert got[PacketID.POSITION].floats()[0] == pytest.approx(Q0[2], abs=1e-6)
            t.send(position_packet(0x05, float(Q0[0] + 0.1)))
            time.sleep(0.6)
            assert emu.state(0x05).position == pytest.approx(Q0[0] + 0.1, abs=1e-3)  # the arm moved
            box = K.KeepOutBox([0.3, 0.3, 0.3], [0.4, 0.4, 0.4])
            with K.install_backstop(t, [box]):
                assert np.allclose(K.read_volumes(t)[0][0].hi, box.hi, atol=1e-6)
            assert all(b.empty for b in K.read_volumes(t)[0])  # the old (empty) slots written back


def test_a_udp_url_without_a_port_is_refused():
    with pytest.raises(BridgeError, match="udp://HOST:PORT"):
        Transport("udp://127.0.0.1")


@pytest.mark.slow
def test_alpha5_replay_streams_a_plan_over_udp(tmp_path, capsys):
    import json

    deg = [str(v) for v in np.degrees(Q0)]
    path = [np.degrees(Q0).tolist(), (np.degrees(Q0) + [10, 8, -6, 20]).tolist()]
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"status": "reached", "success": True, "path": np.radians(path).tolist(),
                                "iterations": 2, "time_s": 0.01, "scene": None}))
    with EmulatorProcess(["--udp", "0", "--initial-q", *deg, "--deg"]) as emu:
        assert emu.path.startswith("udp://")
        rc = main(["replay", str(plan), "--port", emu.path, "--record", str(tmp_path / "run.csv"), "--no-plot",
                   "--method", "trapezoid"])
        with Transport(emu.path) as t:
            q = np.array([t.request(d, PacketID.POSITION)[PacketID.POSITION].floats()[0] for d in P.DEVICE_IDS])
    out = capsys.readouterr()
    assert rc == 0, out.out + out.err
    assert np.abs(q - np.radians(path[-1])).max() < np.radians(0.5)
