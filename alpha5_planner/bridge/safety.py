"""Keeping the arm safe: refuse bad trajectories up front, stop the arm when anything goes wrong.

The protocol documents no command watchdog: a device in velocity mode keeps moving, one in
position mode keeps driving to its last setpoint, for ever. So the host must stop it.

- :func:`refuse_unsafe` runs before any byte is sent: a trajectory that leaves the joint limits or
  exceeds the rated speeds raises :class:`~alpha5_planner.exceptions.TrajectoryError`.
- :func:`hold_and_standby` commands every joint to hold still where it is (VELOCITY 0, which
  needs no knowledge of where the joint is, unlike a POSITION hold after feedback was lost) and
  then STANDBY, each sent twice, and never raises (the link may be the thing that failed).
- :class:`SafetyGuard` wraps a streaming run: on any exception, Ctrl-C included, it calls
  :func:`hold_and_standby` (with SIGINT, SIGTERM and SIGHUP ignored meanwhile, so a second Ctrl-C or kill
  cannot cut the stop short: it always ends with STANDBY) and lets the exception go on.
- :func:`port_lock` takes an exclusive lock on a port (any kind: serial device, pty, socket://) for
  the whole run, so a second host (another ``alpha5 replay``, ``pick`` or ``react``) on the same port
  is refused instead of commanding the arm too (:mod:`.session` owns it; every command moving the
  arm goes through an :class:`~.session.ExecutionSession`).
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Sequence

from .. import params as P
from ..exceptions import BridgeError
from ..trajectory import Trajectory, check_limits
from .protocol import Mode, mode_packet, velocity_packet

#: Pause between the hold and the standby commands [s]: lets the joints decelerate under control.
HOLD_SETTLE = 0.05


def refuse_unsafe(traj: Trajectory, limits=None) -> None:
    """Raise TrajectoryError (which joint, when, by how much) unless ``traj`` is within limits."""
    check_limits(traj, limits)


def hold_and_standby(transport, device_ids: Sequence[int] = P.DEVICE_IDS, *, repeats: int = 2) -> list[str]:
    """Hold every joint still (VELOCITY 0), then STANDBY. Never raises; returns the problems met."""
    problems: list[str] = []
    for step, make in (("hold", lambda d: velocity_packet(d, 0.0)), ("standby", lambda d: mode_packet(d, Mode.STANDBY))):
        for _ in range(repeats):
            try:
                transport.send(*(make(d) for d in device_ids))
            except Exception as e:  # the link may be what failed; try everything anyway
                if f"{step}: {e}" not in problems:
                    problems.append(f"{step}: {e}")
        time.sleep(HOLD_SETTLE)
    return problems


class SafetyGuard:
    """``with SafetyGuard(transport): stream...`` stops the arm if the block raises anything.

    After an exception, :attr:`stopped` is True and :attr:`problems` lists what went wrong while
    stopping (empty when the stop commands were written).
    """

    def __init__(self, transport, device_ids: Sequence[int] = P.DEVICE_IDS) -> None:
        self.transport = transport
        self.device_ids = tuple(device_ids)
        self.stopped = False
        self.problems: list[str] = []

    def __enter__(self) -> SafetyGuard:
        return self

    def stop(self) -> None:
        """Hold and standby now (also used at the end of a run that should not stay powered)."""
        with uninterruptible():
            self.problems = hold_and_standby(self.transport, self.device_ids)
            self.stopped = True

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            self.stop()
        return False


@contextlib.contextmanager
def uninterruptible():
    """Ignore SIGINT, SIGTERM and SIGHUP inside the block (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def port_lock(url: str):
    """Hold the port ``url`` exclusively for the block: :func:`.session.exclusive_port` (every
    kind of port, ``socket://`` and pty included; BridgeError if another process holds it)."""
    from .session import exclusive_port

    with exclusive_port(url):
        yield
