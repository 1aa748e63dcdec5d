"""The Arm the host talks to (bridge/arm.py): the simulated arm and the bridge arm over a real pty.

What each test looks at is what the arm did: the emulator's own joint state (its ``ArmModel``),
not what was sent.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge.arm import Arm, BridgeArm, SimulatedArm
from alpha5_planner.bridge.emulator import Emulator
from alpha5_planner.bridge.protocol import Mode, position_packet
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.exceptions import FeedbackLostError
from alpha5_planner.reactive import SimClock

Q0 = np.radians([20.0, 90.0, 120.0, 10.0])
Q1 = Q0 + np.radians([6.0, -5.0, 4.0, -8.0])
PERIOD = 0.02


def _emulated_joints(emu: Emulator) -> np.ndarray:
    return np.array([emu.model.devices[d].position for d in P.DEVICE_IDS])


@pytest.fixture
def link():
    emu = Emulator(initial_q=Q0)
    url = emu.start_pty()
    try:
        with Transport(url) as transport:
            yield emu, transport
    finally:
        emu.stop()


def test_bridge_arm_drives_the_emulator_to_its_setpoints(link):
    emu, transport = link
    arm = BridgeArm(transport, reply_timeout=0.012)
    assert isinstance(arm, Arm)
    np.testing.assert_allclose(arm.last, Q0, atol=1e-6)  # read on construction
    setpoints = [position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, Q1)]
    stamps = []
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        q, stamp = arm.exchange(setpoints)
        if q is not None:
            assert stamp <= time.monotonic()
            stamps.append(stamp)
        time.sleep(PERIOD)
    assert len(stamps) > 20 and np.all(np.diff(stamps) > 0)
    # the emulator's own joints went there, and the arm reads them back
    np.testing.assert_allclose(_emulated_joints(emu), Q1, atol=math.radians(0.2))
    np.testing.assert_allclose(arm.read(), _emulated_joints(emu), atol=math.radians(0.2))


def test_bridge_arm_stop_leaves_the_emulator_still_in_standby(link):
    emu, transport = link
    arm = BridgeArm(transport)
    arm.send([position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, Q1)])
    time.sleep(0.1)
    arm.stop()
    assert arm.guard.stopped
    time.sleep(0.1)
    for d in P.DEVICE_IDS:
        assert emu.model.devices[d].mode == Mode.STANDBY
    held = _emulated_joints(emu)
    time.sleep(0.3)
    np.testing.assert_allclose(_emulated_joints(emu), held, atol=1e-9)  # nothing moves any more


def test_bridge_arm_read_reuses_the_last_joints_then_raises_when_feedback_stops(link):
    emu, transport = link
    # 30 ms: a read's bytes take about 6 ms on the 115200-baud line, and a loaded machine adds to it
    arm = BridgeArm(transport, reply_timeout=0.03, feedback_timeout=0.2)
    q = arm.read()
    emu.muted = True
    np.testing.assert_allclose(arm.read(), q)  # one silent tick: the last positions
    assert arm.missed == 1 and arm.quiet == P.DEVICE_IDS
    assert arm.exchange()[0] is None
    time.sleep(0.25)
    with pytest.raises(FeedbackLostError, match="no position feedback from device"):
        arm.read()


def test_a_host_that_did_not_ask_for_a_while_is_not_an_arm_gone_silent(link):
    """The host pauses longer than the feedback timeout between two reads (a long controller tick,
    a garbage collection) while the arm keeps answering; the arm then goes quiet. The watchdog
    counts the silence from the first unanswered request: no fault at the first silent read, the
    fault once the arm has not answered for the timeout, after about the timeout of reads."""
    emu, transport = link
    arm = BridgeArm(transport, reply_timeout=0.03, feedback_timeout=0.2)
    q = arm.read()
    time.sleep(0.3)  # the host away, longer than the timeout; the arm was not asked
    emu.muted = True
    t0 = time.monotonic()
    np.testing.assert_allclose(arm.read(), q)  # silent, but not for 0.2 s yet: the last joints
    with pytest.raises(FeedbackLostError, match="no position feedback from device") as e:
        while time.monotonic() - t0 < 2.0:
            arm.read()
            time.sleep(0.01)
    waited = time.monotonic() - t0
    assert 0.2 <= waited < 0.2 + 0.15
    silent = float(e.value.args[0].split(" for ")[1].split(" s ")[0])
    assert 0.2 < silent < 0.2 + 0.1


def test_simulated_arm_moves_like_the_emulator_on_its_clock():
    clock = SimClock()
    arm = SimulatedArm(Q0, clock)
    assert isinstance(arm, Arm)
    np.testing.assert_allclose(arm.read(), Q0, atol=1e-12)
    setpoints = [position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, Q1)]
    traj = []
    for k in range(100):
        clock.sleep_until(k * PERIOD)
        q, stamp = arm.exchange(setpoints)
        assert stamp == pytest.approx(k * PERIOD)
        traj.append(q)
    traj = np.array(traj)
    # it moves towards the setpoint within the rated speeds and gets there
    speed = np.abs(np.diff(traj, axis=0)) / PERIOD
    assert np.all(speed <= P.V_MAX * (1 + 1e-6))
    np.testing.assert_allclose(traj[-1], Q1, atol=math.radians(0.2))
    arm.stop()
    clock.sleep_until(3.0)
    np.testing.assert_allclose(arm.read(), traj[-1], atol=math.radians(0.5))
