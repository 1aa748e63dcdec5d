"""bridge/safety.py, each function on its own, fast enough to be the mutation-test selection of
``scripts/mutate.py safety`` (a second or two in all).

What the stop did is read from the arm's side: the emulator (in this process, on a real
pseudo-terminal) keeps every packet it received with its arrival time on its own clock, and its
devices' modes. Signals are real signals sent to this process.
"""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge import safety
from alpha5_planner.bridge.emulator import Emulator
from alpha5_planner.bridge.protocol import Mode, PacketID, position_packet
from alpha5_planner.bridge.safety import SafetyGuard, hold_and_standby, port_lock, refuse_unsafe, uninterruptible
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.exceptions import BridgeError, TrajectoryError
from alpha5_planner.trajectory import JointLimits, Trajectory, time_parameterize

START = np.radians([100.0, 100.0, 100.0, 100.0])


@pytest.fixture
def link():
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            yield emu, tr


def _received(emu, since=0):
    """(time on the emulator's clock, device, packet name, data) of every packet it received."""
    out = []
    for t, p in list(emu.received)[since:]:
        data = p.floats() if p.packet_id in (PacketID.VELOCITY, PacketID.POSITION) else tuple(p.data)
        out.append((t, p.device_id, PacketID(p.packet_id).name, data))
    return out


def _wait_for(emu, count, timeout=3.0):
    """The emulator's received packets once it has ``count`` of them (it reads on its own thread)."""
    import time

    deadline = time.monotonic() + timeout
    while len(emu.received) < count and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)  # anything more that was on the way
    return _received(emu)


# -- refuse_unsafe ------------------------------------------------------------------------------

def test_refuse_unsafe_refuses_a_trajectory_beyond_the_default_or_the_given_limits():
    goal = START + np.radians([20.0, 0.0, 0.0, 0.0])
    traj = time_parameterize([START, goal], v_max=P.V_MAX * 0.5)
    refuse_unsafe(traj)  # within the manual's travel and speeds: no error
    over = Trajectory(t=traj.t, q=np.where(np.arange(4) == 2, np.radians(203.0), traj.q), qd=traj.qd)
    with pytest.raises(TrajectoryError, match="joint 'elbow' position"):
        refuse_unsafe(over)
    # the limits given are the ones used: a base travel narrowed below the goal refuses it
    narrow = JointLimits.of(None)
    narrow = JointLimits(q_min=narrow.q_min, q_max=np.where(np.arange(4) == 0, START[0] + np.radians(10.0), narrow.q_max),
                         v_max=narrow.v_max)
    with pytest.raises(TrajectoryError, match="joint 'base' position"):
        refuse_unsafe(traj, narrow)


# -- hold_and_standby ---------------------------------------------------------------------------

def test_hold_and_standby_sends_velocity_zero_then_standby_to_every_joint_twice(link):
    emu, tr = link
    tr.send(*(position_packet(d, float(q)) for d, q in zip(P.DEVICE_IDS, START + 0.05)))  # the arm is moving
    n0 = len(_wait_for(emu, 4))
    problems = hold_and_standby(tr)
    assert problems == []
    got = _wait_for(emu, n0 + 16)[n0:]
    assert [(d, name, data) for _, d, name, data in got] == (
        [(d, "VELOCITY", (0.0,)) for d in P.DEVICE_IDS] * 2 + [(d, "MODE", (int(Mode.STANDBY),)) for d in P.DEVICE_IDS] * 2)
    # the joints were told to hold before standby, with a pause between (on the emulator's clock):
    # at least most of HOLD_SETTLE (the emulator reads the line every few ms) and far less than a second
    last_hold = max(t for t, _, name, _ in got if name == "VELOCITY")
    first_standby = min(t for t, _, name, _ in got if name == "MODE")
    assert 0.5 * safety.HOLD_SETTLE <= first_standby - last_hold < 0.5
    assert all(emu.state(d).mode == Mode.STANDBY for d in P.DEVICE_IDS)


def test_hold_and_standby_goes_to_the_devices_given_as_often_as_asked(link):
    emu, tr = link
    assert hold_and_standby(tr, (0x02, 0x04), repeats=3) == []
    got = _wait_for(emu, 12)
    assert [(d, name) for _, d, name, _ in got] == [(0x02, "VELOCITY"), (0x04, "VELOCITY")] * 3 + \
        [(0x02, "MODE"), (0x04, "MODE")] * 3
    assert hold_and_standby(tr, repeats=1) == []
    got = _wait_for(emu, 20)[12:]
    assert [(d, name) for _, d, name, _ in got] == [(d, "VELOCITY") for d in P.DEVICE_IDS] + [(d, "MODE") for d in P.DEVICE_IDS]


def test_hold_and_standby_on_a_dead_link_never_raises_and_names_each_problem_once():
    with Emulator(initial_q=START) as emu:
        tr = Transport(emu.start_pty(), timeout=0.1)
        tr.close()
        problems = hold_and_standby(tr)
    msg = f"serial port {tr.url!r} is closed"
    assert problems == [f"hold: {msg}", f"standby: {msg}"]  # each step tried twice, each problem told once


# -- SafetyGuard --------------------------------------------------------------------------------

def test_safety_guard_stops_the_arm_on_an_exception_and_lets_it_go_on(link):
    emu, tr = link
    guard = SafetyGuard(tr)
    assert guard.device_ids == tuple(P.DEVICE_IDS) and guard.stopped is False and guard.problems == []  # a bool
    with pytest.raises(ZeroDivisionError):
        with guard as g:
            assert g is guard
            tr.send(*(position_packet(d, float(q)) for d, q in zip(P.DEVICE_IDS, START + 0.05)))
            1 / 0
    assert guard.stopped and guard.problems == []
    got = _wait_for(emu, 4 + 16)
    assert [name for _, _, name, _ in got] == ["POSITION"] * 4 + ["VELOCITY"] * 8 + ["MODE"] * 8
    assert {d for _, d, name, _ in got if name == "MODE"} == set(P.DEVICE_IDS)
    assert all(emu.state(d).mode == Mode.STANDBY for d in P.DEVICE_IDS)


def test_safety_guard_sends_nothing_when_the_block_ends_normally(link):
    emu, tr = link
    with SafetyGuard(tr) as guard:
        tr.send(position_packet(0x05, float(START[0])))
    assert guard.stopped is False
    got = _wait_for(emu, 2, timeout=0.3)
    assert [name for _, _, name, _ in got] == ["POSITION"]


def test_safety_guard_stops_only_its_devices_and_reports_a_failed_stop():
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            with pytest.raises(KeyError):
                with SafetyGuard(tr, device_ids=[0x03]) as guard:
                    raise KeyError("x")
            got = _wait_for(emu, 4)
        assert [(d, name) for _, d, name, _ in got] == [(0x03, "VELOCITY")] * 2 + [(0x03, "MODE")] * 2
        # the link is gone: the original exception still goes on, the problems are kept
        with pytest.raises(RuntimeError, match="the run's own error"):
            with SafetyGuard(tr) as dead:
                raise RuntimeError("the run's own error")
    assert dead.stopped and len(dead.problems) == 2 and dead.problems[0].startswith("hold: ")


def test_a_ctrl_c_during_the_stop_does_not_cut_it_short(link):
    emu, tr = link
    guard = SafetyGuard(tr)
    seen = []
    old = signal.signal(signal.SIGINT, lambda *a: seen.append("SIGINT"))
    # a real SIGINT to this process while the stop pauses between hold and standby
    timer = threading.Timer(safety.HOLD_SETTLE / 2, os.kill, (os.getpid(), signal.SIGINT))
    try:
        timer.start()
        guard.stop()
        timer.join()
        assert signal.getsignal(signal.SIGINT) is not signal.SIG_IGN  # restored afterwards
    finally:
        timer.join()  # never a stray SIGINT after this test, whatever happened in it
        signal.signal(signal.SIGINT, old)
    assert seen == []  # ignored while stopping
    got = _wait_for(emu, 16)
    assert [name for _, _, name, _ in got] == ["VELOCITY"] * 8 + ["MODE"] * 8


# -- uninterruptible ----------------------------------------------------------------------------

def test_uninterruptible_ignores_sigint_and_sigterm_and_restores_the_handlers():
    seen = []
    handler = lambda s, f: seen.append(s)  # noqa: E731
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with uninterruptible():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGTERM)
        assert seen == []
        assert signal.getsignal(signal.SIGINT) is handler and signal.getsignal(signal.SIGTERM) is handler
        os.kill(os.getpid(), signal.SIGTERM)  # delivered again after the block
        with pytest.raises(ValueError):
            with uninterruptible():
                raise ValueError  # restored on an exception too
        assert signal.getsignal(signal.SIGINT) is handler
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    assert seen == [signal.SIGTERM]


def test_uninterruptible_off_the_main_thread_runs_the_block_and_changes_nothing():
    ran, errors = [], []

    def worker():
        try:
            with uninterruptible():
                ran.append(signal.getsignal(signal.SIGINT))
        except Exception as e:  # signal.signal off the main thread raises ValueError
            errors.append(e)

    handler = lambda s, f: None  # noqa: E731  (not SIG_IGN: a background shell may start us with SIGINT ignored)
    old = signal.signal(signal.SIGINT, handler)
    try:
        t = threading.Thread(target=worker)
        t.start()
        t.join()
    finally:
        signal.signal(signal.SIGINT, old)
    assert errors == [] and ran == [handler]


# -- port_lock ----------------------------------------------------------------------------------

def _open_fds():
    return len(os.listdir("/proc/self/fd"))


def test_port_lock_refuses_a_second_host_on_the_same_serial_device_until_the_first_lets_go():
    master, slave = os.openpty()
    try:
        port = os.ttyname(slave)
        n = _open_fds()
        with port_lock(port):
            with pytest.raises(BridgeError, match=f"serial port {port} is in use by another program"):
                with port_lock(port):
                    pass
        assert _open_fds() == n  # closed, released
        with port_lock(port):  # free again
            pass
        with pytest.raises(ZeroDivisionError):
            with port_lock(port):
                1 / 0
        with port_lock(port):  # released on an exception too
            pass
        assert _open_fds() == n
    finally:
        os.close(master)
        os.close(slave)


def test_port_lock_holds_socket_urls_too_and_names_a_port_it_cannot_open(tmp_path, monkeypatch):
    """Issue 29: the lock was a no-op for socket:// (two hosts drove one emulator over TCP)."""
    monkeypatch.setenv("ALPHA5_LOCK_DIR", str(tmp_path / "locks"))
    with port_lock("socket://127.0.0.1:1"):
        for same in ("socket://127.0.0.1:1", "socket://LOCALHOST:1", "socket://localhost:1/"):
            with pytest.raises(BridgeError, match="port socket://.* is in use by another program"):
                with port_lock(same):
                    pass
        with port_lock("socket://127.0.0.1:2"):  # another port: free
            pass
    with port_lock("socket://127.0.0.1:1"):  # released
        pass
    missing = str(tmp_path / "ttyUSB9")
    with port_lock(missing):  # the transport reports a missing port
        pass
    with pytest.raises(BridgeError, match=f"cannot open serial port {str(tmp_path)!r}"):
        with port_lock(str(tmp_path)):  # exists, but not a device that opens read-write
            pass
