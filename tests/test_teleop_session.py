"""``alpha5 teleop`` through the one guarded execution path (bridge.session), on the real emulator
over a real pty: a stop signal to a process without a terminal, and lying, frozen, late or dead
feedback. Each case asserts the exit status, what the command said, and that the arm was held
(every device's last commands, the jaws included, hold then STANDBY; the joints still): the
helpers of tests/test_execution_matrix.py, which runs the same cases for replay, pick and react.
The default run keeps the SIGTERM case (about 7 s); the rest run with ``-m slow``.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge.emulator import Emulator, Faults
from alpha5_planner.cli import main
from alpha5_planner.reactive.pilot import constant_session, write_script

from test_execution_matrix import BIAS, EXAMPLES, SHOULDER, assert_held, during, env, wait_for_setpoints

START = ("175", "120", "40", "165")
Q0 = np.radians([float(v) for v in START])


@pytest.fixture()
def long_script(tmp_path):
    """A pilot slowly driving the tip along +x for 20 s (the run is stopped long before)."""
    return write_script(tmp_path / "pilot.csv", constant_session([0.01, 0.0, 0.0], 20.0))


def teleop(url, script, rec, *extra) -> int:
    return main(["teleop", "--scene", str(EXAMPLES / "tank.toml"), "--start", *START, "--deg", "--script", str(script),
                 "--port", url, "--record", str(rec), "--quiet", *extra])


@pytest.mark.parametrize("sig", ["SIGTERM", pytest.param("SIGINT", marks=pytest.mark.slow),
                                 pytest.param("SIGHUP", marks=pytest.mark.slow)])
def test_a_signal_to_teleop_without_a_terminal_holds_every_device(sig, long_script, tmp_path):
    with Emulator(initial_q=Q0) as emu:
        url = emu.start_pty()
        rec = tmp_path / "r.csv"

        def no_terminal():  # as a script's background job: SIGINT inherited ignored
            signal.signal(signal.SIGINT, signal.SIG_IGN)

        proc = subprocess.Popen([sys.executable, "-m", "alpha5_planner", "teleop", "--scene", str(EXAMPLES / "tank.toml"),
                                 "--start", *START, "--deg", "--script", str(long_script), "--port", url, "--record",
                                 str(rec), "--quiet"], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env(), start_new_session=True,
                                preexec_fn=no_terminal)
        try:
            wait_for_setpoints(emu, 4 * 30)
            proc.send_signal(getattr(signal, sig))
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode == 128 + getattr(signal, sig), err
        assert sig in err and "Traceback" not in err, err
        assert_held(emu)
    text = rec.read_text()
    assert "# status: interrupted" in text and len(text.splitlines()) > 30  # every measured tick kept


@pytest.mark.parametrize("fault", [pytest.param("bias", marks=pytest.mark.slow), pytest.param("frozen", marks=pytest.mark.slow),
                                   pytest.param("late", marks=pytest.mark.slow),
                                   pytest.param("killed", marks=pytest.mark.slow)])
def test_teleop_under_feedback_faults(fault, long_script, tmp_path, capsys):
    faults = Faults(position_bias={SHOULDER: BIAS}) if fault == "bias" else None
    with Emulator(initial_q=Q0, faults=faults) as emu:
        url = emu.start_pty()
        action = {"frozen": emu.freeze_feedback, "late": lambda: emu.set_latency(0.2), "killed": emu.stop}.get(fault)
        if action is not None:
            during(emu, 4 * 30, action)
        rc = teleop(url, long_script, tmp_path / "r.csv")
        err = capsys.readouterr().err
        assert rc == 1, err
        why = {"bias": "tracking", "frozen": "tracking:|frozen feedback", "late": "stale|no believed|no position feedback",
               "killed": "no position feedback|no believed|error"}[fault]
        assert any(w in err for w in why.split("|")), err
        if fault != "killed":
            assert_held(emu)
