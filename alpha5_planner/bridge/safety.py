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
import os
import re
import signal
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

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
    """Hold the port ``url`` exclusively for the block: :func:`exclusive_port` (every kind of
    port, ``socket://`` and pty included; BridgeError if another process holds it)."""
    with exclusive_port(url):
        yield


class PortInUseError(BridgeError):
    """Another process holds the port (:func:`exclusive_port`)."""


def lock_dir() -> Path:
    """Where the port locks live: ``$ALPHA5_LOCK_DIR``, else ``<tmp>/alpha5-locks`` (shared by
    every user of the machine: a lock is a promise to the arm, not to a user)."""
    d = Path(os.environ.get("ALPHA5_LOCK_DIR") or Path(tempfile.gettempdir()) / "alpha5-locks")
    d.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(OSError):
        os.chmod(d, 0o1777)
    return d


def normalise_port(url: str) -> str:
    """One name per port: a device or pty path resolved (symlinks such as /dev/serial/by-id),
    ``socket://HOST:PORT`` with the host lower-cased and ``localhost`` as 127.0.0.1."""
    m = re.fullmatch(r"socket://\[?([^\]/]*?)\]?:(\d+)/?", url.strip(), flags=re.IGNORECASE)
    if m:
        host = m.group(1).lower() or "127.0.0.1"
        host = "127.0.0.1" if host in ("localhost", "::1", "0.0.0.0") else host
        return f"socket://{host}:{int(m.group(2))}"
    if "://" in url:
        return url.strip().lower()
    return os.path.realpath(url)


@contextlib.contextmanager
def exclusive_port(url: str):
    """Hold the port ``url`` for the block; BridgeError if another process holds it.

    The lock is ``flock`` on ``lock_dir()/<normalised url>.lock`` (any kind of port), and on the
    device node too for a path (so tools that lock the device, as pyserial's ``exclusive=True``
    does, are refused as well). Released when the block ends or the process dies. ``loop://``
    (pyserial's in-process loopback, each one separate) is not locked.
    """
    import fcntl

    name = normalise_port(url)
    if name.startswith("loop://"):  # pyserial's in-process loopback: each one is its own, nothing to share
        yield name
        return
    key = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "port"
    lock_path = lock_dir() / f"{key}.lock"
    fds: list[int] = []

    def busy(what):
        kind = "port" if "://" in url else "serial port"
        raise PortInUseError(f"{kind} {url} is in use by another program ({what}); one host at a time may command the "
                             "arm: stop the other alpha5 replay / pick / react / teleop first")

    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666)
        fds.append(fd)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            busy(f"lock {lock_path}")
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {name}\n".encode())
        if "://" not in url and os.path.exists(url):
            try:
                dev = os.open(url, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            except OSError as e:
                raise BridgeError(f"cannot open serial port {url!r}: {e}") from e
            fds.append(dev)
            try:
                fcntl.flock(dev, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                busy("the device is locked")
        yield name
    finally:
        for fd in reversed(fds):
            os.close(fd)


