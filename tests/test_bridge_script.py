"""scripts/replay.py, the hardware-session script: --probe asks only, and the replay options pass through."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from alpha5_planner.bridge.emulator import Emulator

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "replay.py"


def test_probe_lists_every_device_and_sends_no_setpoint():
    with Emulator(initial_q=np.radians([10, 20, 30, 40])) as emu:
        path = emu.start_pty()
        out = subprocess.run([sys.executable, str(SCRIPT), "--probe", "--port", path],
                             capture_output=True, text=True, timeout=30)
        assert out.returncode == 0, out.stderr
        lines = [ln for ln in out.stdout.splitlines() if ln.startswith("0x")]
        assert [ln[:4] for ln in lines] == ["0x01", "0x02", "0x03", "0x04", "0x05"]
        assert "elbow" in lines[2] and "pos    30.00 deg" in lines[2] and "limits [   0.00,  200.00] deg" in lines[2]
        assert "the arm's limits agree with the model's" in out.stdout
        assert {p.packet_id for _, p in emu.received} == {0x60}  # REQUEST only


def test_script_help_is_the_replay_help():
    out = subprocess.run([sys.executable, str(SCRIPT), "--help"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "--record FILE.csv" in out.stdout and "--feedback-timeout" in out.stdout
