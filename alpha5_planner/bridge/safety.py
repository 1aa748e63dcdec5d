"""Keeping the arm safe: refuse bad trajectories up front, stop the arm when anything goes wrong.

The protocol documents no command watchdog: a device in velocity mode keeps moving, one in
position mode keeps driving to its last setpoint, for ever. So the host must stop it.

- :func:`refuse_unsafe` runs before any byte is sent: a trajectory that leaves the joint limits or
  exceeds the rated speeds raises :class:`~alpha5_planner.exceptions.TrajectoryError`.
- :func:`hold_and_standby` commands every joint to hold still where it is (VELOCITY 0, which
  needs no knowledge of where the joint is, unlike a POSITION hold after feedback was lost) and
  then STANDBY, each sent twice, and never raises (the link may be the thing that failed).
- :class:`SafetyGuard` wraps a streaming run: on any exception, Ctrl-C included, it calls
  :func:`hold_and_standby` (with SIGINT ignored meanwhile, so a second Ctrl-C cannot cut the stop
  short) and lets the exception go on.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Sequence

from .. import params as P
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
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            self.problems = hold_and_standby(self.transport, self.device_ids)
            self.stopped = True
        finally:
            if main:
                signal.signal(signal.SIGINT, old)

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            self.stop()
        return False
