"""The vehicle's pose from MAVLink, and a simulated vehicle that speaks it.

:class:`MavlinkPose` reads a MAVLink stream (``pymavlink``, the optional extra ``vehicle``):
``ATTITUDE`` (roll, pitch, yaw) with ``LOCAL_POSITION_NED`` (x, y, z), or ``ODOMETRY`` (position and
attitude in one message), at whatever rate they come. The autopilot's frames are NED (x north, y
east, z down) and FRD; the tank frame here is x north, y west, z up with the vehicle's FLU, so a
pose (x, y, z, roll, pitch, yaw) in NED is (x, -y, -z, roll, -pitch, -yaw) in the tank; ``origin``
places the NED origin in the tank (a :class:`~.tank.VehiclePose`).

Every pose has a *stamp*: the time on the caller's clock when the older of its two parts
(attitude, position) last brought a new autopilot time. An autopilot that freezes (repeats the
same message) or a stream that stops ages its pose; :class:`~.monitor.DriftMonitor` holds the arm
once the age passes its limit.

:class:`SimulatedVehicle` is a MAVLink source on a local UDP socket (127.0.0.1 only) for tests
and demos: the vehicle drifts (a steady current plus a smooth seeded wander) and its reported
pose carries seeded noise; :meth:`~SimulatedVehicle.freeze`, :meth:`~SimulatedVehicle.jump` and
:meth:`~SimulatedVehicle.stop` break the stream. It sends when :meth:`~SimulatedVehicle.tick` is
called with the time (a simulated clock), or from its own thread in real time (:meth:`~SimulatedVehicle.start`).
"""

from __future__ import annotations

import math
import os
import threading
import time

import numpy as np

from ..exceptions import ConfigurationError
from ..scene import rpy_from_matrix, rpy_matrix
from .tank import VehiclePose

os.environ.setdefault("MAVLINK20", "1")  # ODOMETRY is a MAVLink 2 message; pymavlink reads this at import


def _mavutil():
    try:
        from pymavlink import mavutil
    except ModuleNotFoundError as e:  # pragma: no cover - the extra is in dev
        raise ConfigurationError("reading the vehicle's pose needs pymavlink: pip install 'alpha5_planner[vehicle]'") from e
    return mavutil


def ned_to_tank(x, y, z, roll, pitch, yaw, origin: VehiclePose | None = None) -> VehiclePose:
    """A NED/FRD pose as a tank-frame (x north, y west, z up; FLU) :class:`VehiclePose`."""
    p = VehiclePose(x, -y, -z, yaw=-yaw, roll=roll, pitch=-pitch)
    if origin is None:
        return p
    Ro, to = origin.transform()
    R, t = p.transform()
    return VehiclePose.from_transform(Ro @ R, Ro @ t + to)


def tank_to_ned(pose: VehiclePose, origin: VehiclePose | None = None) -> tuple[float, float, float, float, float, float]:
    """(x, y, z, roll, pitch, yaw) in NED/FRD of a tank-frame pose (the inverse of :func:`ned_to_tank`)."""
    if origin is not None:
        Ro, to = origin.transform()
        R, t = pose.transform()
        pose = VehiclePose.from_transform(Ro.T @ R, Ro.T @ (t - to))
    return pose.x, -pose.y, -pose.z, pose.roll, -pose.pitch, -pose.yaw


def _quat_rpy(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a MAVLink quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return tuple(float(v) for v in rpy_from_matrix(R))


class MavlinkPose:
    """The vehicle's latest pose from a MAVLink connection (see the module docstring).

    Args:
        url: a pymavlink connection string, e.g. ``udpin:127.0.0.1:14550`` (listen) or
            ``udpin:0.0.0.0:14550`` for a vehicle on the network.
        clock: the caller's clock (``now()``), default ``time.monotonic``.
        origin: the NED origin's pose in the tank (default: the tank frame is NED turned z up).
    """

    def __init__(self, url: str = "udpin:127.0.0.1:14550", *, clock=None, origin: VehiclePose | None = None):
        self.conn = _mavutil().mavlink_connection(url, source_system=255, source_component=190)
        self._now = clock.now if clock is not None else time.monotonic
        self.origin = origin
        self._att = None  # (autopilot time [s], (roll, pitch, yaw), stamp)
        self._pos = None  # (autopilot time [s], (x, y, z), stamp)
        self.received = 0
        self._lock = threading.Lock()
        self._thread = None
        self._stop = threading.Event()

    @property
    def port(self) -> int:
        """The local UDP port listened on."""
        return int(self.conn.port.getsockname()[1])

    def _take(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "ATTITUDE":
            t = msg.time_boot_ms / 1000.0
            if self._att is None or t > self._att[0]:
                self._att = (t, (msg.roll, msg.pitch, msg.yaw), now)
        elif kind == "LOCAL_POSITION_NED":
            t = msg.time_boot_ms / 1000.0
            if self._pos is None or t > self._pos[0]:
                self._pos = (t, (msg.x, msg.y, msg.z), now)
        elif kind == "ODOMETRY":
            t = msg.time_usec / 1e6
            if self._pos is None or t > self._pos[0]:
                self._pos = (t, (msg.x, msg.y, msg.z), now)
                self._att = (t, _quat_rpy(msg.q), now)
        else:
            return
        self.received += 1

    def poll(self, timeout: float = 0.0) -> int:
        """Read every message waiting (the first waited for up to ``timeout`` [s]); returns how many."""
        n = 0
        deadline = time.monotonic() + timeout
        while True:
            wait = deadline - time.monotonic()
            msg = self.conn.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "ODOMETRY"], blocking=n == 0 and wait > 0,
                                       timeout=max(wait, 0.0) if n == 0 and wait > 0 else None)
            if msg is None:
                return n
            with self._lock:
                self._take(msg, self._now())
            n += 1

    def latest(self) -> tuple[VehiclePose, float] | None:
        """(the pose in the tank, its stamp on the caller's clock), None before both parts came."""
        with self._lock:
            if self._att is None or self._pos is None:
                return None
            (x, y, z), (r, p, w) = self._pos[1], self._att[1]
            stamp = min(self._att[2], self._pos[2])
        return ned_to_tank(x, y, z, r, p, w, self.origin), stamp

    def start(self) -> "MavlinkPose":
        """Read in a background thread until :meth:`close` (for a loop that only calls :meth:`latest`)."""
        def run():
            while not self._stop.is_set():
                self.poll(0.05)

        self._thread = threading.Thread(target=run, name="mavlink-pose", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class SimulatedVehicle:
    """A drifting vehicle sending its pose as MAVLink to ``127.0.0.1:port`` (see the module docstring).

    Args:
        port: the reader's UDP port on 127.0.0.1.
        start: the vehicle's true pose at t = 0 (tank frame).
        current: the steady drift [m/s] in the tank's frame (x, y, z).
        wander: amplitude of the smooth seeded wander about the drift [m] (and a tenth of it in rad of yaw).
        noise: standard deviation of the reported position [m] (and yaw: noise / 0.3 m [rad]).
        rate_hz: messages per second (an ATTITUDE and a LOCAL_POSITION_NED each, or one ODOMETRY).
        odometry: send ODOMETRY instead of the pair.
        origin: the NED origin in the tank (as the reader's).
    """

    def __init__(self, port: int, start: VehiclePose, *, current=(0.0, 0.0, 0.0), wander: float = 0.0, noise: float = 0.0,
                 rate_hz: float = 20.0, seed: int = 0, odometry: bool = False, origin: VehiclePose | None = None,
                 host: str = "127.0.0.1"):
        if host not in ("127.0.0.1", "localhost"):
            raise ConfigurationError(f"the simulated vehicle sends to this machine only (127.0.0.1), not {host!r}")
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1000):
            raise ConfigurationError(f"rate_hz must be in (0, 1000], got {rate_hz}")
        self.conn = _mavutil().mavlink_connection(f"udpout:127.0.0.1:{int(port)}", source_system=1, source_component=1)
        self.start_pose = start
        self.current = np.asarray(current, dtype=float)
        self.wander, self.noise, self.rate_hz, self.odometry, self.origin = float(wander), float(noise), float(rate_hz), odometry, origin
        rng = np.random.default_rng(seed)
        self._phases = rng.uniform(0, 2 * np.pi, size=(4, 3))
        self._freqs = np.array([0.05, 0.11, 0.23])  # [Hz] slow swell
        self._rng = np.random.default_rng(seed + 1)
        self._offset = np.zeros(4)  # a jump: dx, dy, dz, dyaw
        self._frozen = None
        self._stopped = False
        self._next = None
        self.sent = 0
        self._thread = None
        self._halt = threading.Event()

    # -- the truth -------------------------------------------------------------------------
    def true_pose(self, t: float) -> VehiclePose:
        """Where the vehicle really is at time ``t`` [s] (the reported pose without its noise)."""
        w = [self.wander * float(np.sum(np.sin(2 * np.pi * self._freqs * t + self._phases[k])) / 3) for k in range(4)]
        p = self.start_pose.moved(*(self.current * t + np.array(w[:3]) * (1, 1, 0.3)), dyaw=0.1 * w[3])
        return p.moved(*self._offset)

    # -- faults ----------------------------------------------------------------------------
    def freeze(self) -> None:
        """From now on repeat the last message exactly (a frozen autopilot: the same time, the same pose)."""
        self._frozen = self._frozen or "next"

    def jump(self, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, dyaw: float = 0.0) -> None:
        """The vehicle is knocked by (dx, dy, dz [m], dyaw [rad]) now (its true and reported pose)."""
        self._offset = self._offset + np.array([dx, dy, dz, dyaw], dtype=float)

    def stop(self) -> None:
        """Send nothing more."""
        self._stopped = True

    # -- sending ---------------------------------------------------------------------------
    def tick(self, now: float) -> bool:
        """Send the pose at time ``now`` [s] if a message is due; returns whether it sent."""
        if self._stopped:
            return False
        if self._next is not None and now < self._next - 1e-12:
            return False
        self._next = (now if self._next is None else self._next) + 1.0 / self.rate_hz
        if self._frozen is not None and self._frozen != "next":
            t_ms, pose = self._frozen
        else:
            t_ms, pose = int(round(now * 1000)), self._reported(now)
            if self._frozen == "next":
                self._frozen = (t_ms, pose)
        x, y, z, r, p, w = tank_to_ned(pose, self.origin)
        if self.odometry:
            q = _rpy_quat(r, p, w)
            self.conn.mav.odometry_send(t_ms * 1000, 1, 8, x, y, z, q, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                        [float("nan")] * 21, [float("nan")] * 21, 0, 0, 100)
        else:
            self.conn.mav.attitude_send(t_ms, r, p, w, 0.0, 0.0, 0.0)
            self.conn.mav.local_position_ned_send(t_ms, x, y, z, 0.0, 0.0, 0.0)
        self.sent += 1
        return True

    def _reported(self, t: float) -> VehiclePose:
        p = self.true_pose(t)
        if self.noise <= 0:
            return p
        n = self._rng.normal(0.0, self.noise, size=4)
        return p.moved(n[0], n[1], 0.3 * n[2], n[3] / 0.3)

    def start(self, clock=None) -> "SimulatedVehicle":
        """Send in real time from a thread (``clock.now()``, default ``time.monotonic``) until :meth:`close`."""
        now = clock.now if clock is not None else time.monotonic
        t0 = now()

        def run():
            while not self._halt.is_set():
                self.tick(now() - t0)
                self._halt.wait(0.2 / self.rate_hz)

        self._thread = threading.Thread(target=run, name="simulated-vehicle", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _rpy_quat(roll, pitch, yaw) -> list[float]:
    R = rpy_matrix((roll, pitch, yaw))
    w = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    if w > 1e-6:
        return [w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)]
    import pinocchio as pin

    q = pin.Quaternion(R)
    return [q.w, q.x, q.y, q.z]


__all__ = ["MavlinkPose", "SimulatedVehicle", "ned_to_tank", "tank_to_ned"]
