"""The tests' reading of an emulator's packet log (``alpha5 emulate --log``, JSON lines): what the
emulated arm received, and the check that a silent arm was stopped in time."""

from __future__ import annotations

import time

from alpha5_planner import params as P
from alpha5_planner.bridge.emulator import read_log


def received(events) -> list[dict]:
    """The log's received packets (``"event": "rx"``), in order."""
    return [e for e in events if e.get("event") == "rx"]


def wait_for_standby(log, timeout: float = 10.0) -> list[dict]:
    """The log once every joint got MODE standby (or ``timeout`` [s] passed), and the repeat of the
    stop commands after it."""
    deadline = time.monotonic() + timeout
    while True:
        events = read_log(log)
        standby = {e["device"] for e in received(events) if e["packet"] == "MODE" and e["data"] == [0]}
        if standby >= set(P.DEVICE_IDS) or time.monotonic() > deadline:
            time.sleep(0.15)  # the repeat of the stop commands
            return read_log(log)
        time.sleep(0.05)


def stopped_after_silence(events, timeout: float, what: str = "stop") -> tuple[float, float, list[dict]]:
    """Check that the arm, silent from the log's ``muted`` event on, got hold (VELOCITY 0) then
    standby on every joint, the first hold between ``timeout - 0.1 s`` and ``1.5 x timeout`` after
    the silence (see tests/test_wire.py for the bounds), and no POSITION setpoint after that hold.

    Returns ``(muted, first hold, the packets received from muted on)`` (emulator clock [s]).
    """
    (muted,) = [e["t"] for e in events if e.get("event") == "muted"]
    after = [e for e in received(events) if e["t"] >= muted]
    hold = {e["device"]: e["t"] for e in after if e["packet"] == "VELOCITY" and e["data"] == [0.0]}
    standby = {e["device"]: e["t"] for e in after if e["packet"] == "MODE" and e["data"] == [0]}
    assert set(hold) == set(standby) == {*P.DEVICE_IDS, P.JAW_DEVICE_ID}  # the jaws too (issue 29)
    first_hold = min(hold.values())
    print(f"{what} {first_hold - muted:.3f} s after the arm went silent (timeout {timeout} s)")
    assert timeout - 0.1 <= first_hold - muted <= 1.5 * timeout
    assert all(standby[d] >= hold[d] for d in P.DEVICE_IDS)  # standby after hold on every joint
    assert not [e for e in after if e["t"] > first_hold and e["packet"] == "POSITION"]  # nothing moves it after
    return muted, first_hold, after
