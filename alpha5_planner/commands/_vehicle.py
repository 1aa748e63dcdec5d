"""The vehicle under the arm for the commands that move it (``replay``, ``pick``'s replay, ``react``).

Three calls::

    add_vehicle_arguments(parser)            # --vehicle URL, --drift M DEG, --vehicle-max-age S
    plan = vehicle_plan(args)                # before the port opens: None without --vehicle; refuses
                                             # (ConfigurationError) a scene that is not a tank-frame
                                             # scene with a [vehicle] pose
    with vehicle_link(plan) as link:         # the MAVLink reader running, its rate measured
        session.stream(traj, recorder=link.guard(recorder), ...)     # replay, pick
        run_bridge(..., source=link.source(), obstacle_timeout=link.max_age)  # react

The pose is read in a background thread (:class:`~alpha5_planner.vehicle.mavlink.MavlinkPose`);
its age is checked every tick against ``--vehicle-max-age`` (default three periods of the rate
measured over the first poses, 0.1 to 1 s), and the base's offset from the scene's ``[vehicle]
pose`` against ``--drift``: beyond either, :class:`~alpha5_planner.vehicle.monitor.BaseMovedError`
(a FeedbackLostError) is raised inside the session's guard, which holds the arm and stands it by.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

#: how long to wait for the vehicle's first poses [s], and how many to measure its rate on
FIRST_POSE_TIMEOUT = 3.0
RATE_SAMPLES = 6


def add_vehicle_arguments(parser) -> None:
    g = parser.add_argument_group("the vehicle under the arm (a base that moves)")
    g.add_argument("--vehicle", metavar="URL",
                   help="read the vehicle's pose from MAVLink while the command runs (a pymavlink connection: "
                   "udpin:0.0.0.0:14550 or udp:127.0.0.1:14550 to listen; ATTITUDE + LOCAL_POSITION_NED, or ODOMETRY). "
                   "--scene must then be a tank-frame scene with a [vehicle] pose: the pose the motion was planned "
                   "at. The arm holds (standby, exit 1) when the pose is older than --vehicle-max-age or the base "
                   "is further than --drift from that pose")
    g.add_argument("--drift", nargs=2, type=float, default=None, metavar=("M", "DEG"),
                   help="with --vehicle: the robustness the motion was checked for (alpha5 park --drift): the base "
                   "may be up to M metres off horizontally and in height, and DEG degrees in yaw (default 0.03 5)")
    g.add_argument("--vehicle-max-age", type=float, default=None, metavar="S",
                   help="with --vehicle: the oldest pose the arm moves on [s], 0.05 to 1 (default three periods of "
                   "the stream's rate measured over its first poses, at least 0.1)")


@dataclass
class VehiclePlan:
    url: str
    tank: object  # vehicle.tank.Tank (the scene in the tank's frame)
    planned: object  # VehiclePose: the scene's [vehicle] pose
    drift: object  # vehicle.tank.Drift
    max_age: float | None


def vehicle_plan(args, *, scene_path=None, simulate: bool = False):
    """The vehicle settings checked before anything opens (None without ``--vehicle``)."""
    from ..exceptions import ConfigurationError
    from ..vehicle.tank import Drift, Tank

    url = getattr(args, "vehicle", None)
    if url is None:
        for flag in ("drift", "vehicle_max_age"):
            if getattr(args, flag, None) is not None:
                raise ConfigurationError(f"--{flag.replace('_', '-')} needs --vehicle URL")
        return None
    if simulate:
        raise ConfigurationError("--vehicle reads a real pose stream in real time: use it with --emulator or --port, "
                                 "not --simulate")
    path = scene_path or getattr(args, "scene", None)
    if not path:
        raise ConfigurationError("--vehicle needs --scene: a tank-frame scene with a [vehicle] table (its pose is "
                                 "where the vehicle was when the motion was planned: alpha5 park --scenes-out)")
    tank = Tank.from_toml(path)
    if tank.current is None:
        raise ConfigurationError(f"--vehicle: the scene {path} has no [vehicle] pose: give a tank-frame scene with a "
                                 "[vehicle] table (pose = [x, y, z, yaw]), the pose the motion was planned at")
    m, deg = args.drift if args.drift is not None else (0.03, 5.0)
    if not (math.isfinite(m) and math.isfinite(deg) and 0 < m <= 0.5 and 0 < deg <= 45):
        raise ConfigurationError(f"--drift M DEG must be in (0, 0.5] m and (0, 45] deg, got {m:g} {deg:g}")
    age = args.vehicle_max_age
    if age is not None and not (math.isfinite(age) and 0.05 <= age <= 1.0):
        raise ConfigurationError(f"--vehicle-max-age must be 0.05 to 1 s, got {age:g}")
    if not isinstance(url, str) or ":" not in url:
        raise ConfigurationError(f"--vehicle {url!r}: a MAVLink connection such as udpin:0.0.0.0:14550")
    return VehiclePlan(url, tank, tank.current, Drift(m, m, math.radians(deg)), age)


class VehicleLink:
    """A running reader with its measured rate and the monitor for the plan."""

    def __init__(self, plan: VehiclePlan, reader, rate_hz: float, max_age: float):
        from ..vehicle.monitor import DriftMonitor

        self.plan, self.reader, self.rate_hz, self.max_age = plan, reader, rate_hz, max_age
        self.monitor = DriftMonitor(plan.planned, plan.drift, max_age=max_age)

    def guard(self, recorder):
        """``recorder`` wrapped in a :class:`~alpha5_planner.vehicle.replay.VehicleGuard` (the streamer's recorder)."""
        from ..vehicle.replay import VehicleGuard

        return VehicleGuard(self.reader, self.monitor, recorder=recorder)

    def source(self):
        """The reactive obstacle source: the tank's obstacles where the base sees them each tick, whose
        ``ages()`` also checks the monitor (raising BaseMovedError on hold, in the tick guard)."""
        return _ReactiveVehicleSource(self)


class _ReactiveVehicleSource:
    def __init__(self, link: VehicleLink):
        from ..vehicle.monitor import VehicleObstacleSource

        self.link = link
        self.inner = VehicleObstacleSource(link.plan.tank, link.reader)

    def __call__(self, t: float) -> dict:
        return self.inner(t)

    def ages(self) -> dict:
        latest = self.link.reader.latest()
        if latest is not None:
            self.link.monitor.update(*latest)
        v = self.link.monitor.guard(time.monotonic())  # beyond the drift or too old: BaseMovedError
        return {"vehicle": v.age}


def vehicle_source(link: VehicleLink | None) -> dict:
    """``run_bridge``'s keyword arguments for a reactive run on the vehicle (none without one)."""
    return {} if link is None else {"source": link.source(), "obstacle_timeout": link.max_age}


@contextmanager
def vehicle_link(plan: VehiclePlan | None, *, say=print):
    """The reader started, the first poses read and the rate measured (None without a plan).
    Raises BaseMovedError when no pose comes within :data:`FIRST_POSE_TIMEOUT`."""
    if plan is None:
        yield None
        return
    from ..vehicle.mavlink import MavlinkPose
    from ..vehicle.monitor import BaseMovedError

    reader = MavlinkPose(plan.url).start()
    try:
        stamps = []
        end = time.monotonic() + FIRST_POSE_TIMEOUT
        while len(stamps) < RATE_SAMPLES and time.monotonic() < end:
            latest = reader.latest()
            if latest is not None and (not stamps or latest[1] > stamps[-1]):
                stamps.append(latest[1])
            time.sleep(0.002)
        if len(stamps) < 2:
            raise BaseMovedError(f"vehicle: no pose from {plan.url} within {FIRST_POSE_TIMEOUT:g} s "
                                 f"({len(stamps)} came): nothing was sent")
        rate = 1.0 / max(float(np.median(np.diff(stamps))), 1e-3)  # the median period: one late message does not count
        max_age = plan.max_age if plan.max_age is not None else min(1.0, max(0.1, 3.0 / rate))
        link = VehicleLink(plan, reader, rate, max_age)
        off = reader.latest()[0].offset_from(plan.planned)
        (say or (lambda _m: None))(f"vehicle: {plan.url} at {rate:.1f} Hz, pose age limit {1000 * max_age:.0f} ms; the base "
            f"{100 * off[0]:.1f} cm, {math.degrees(off[2]):+.1f} deg from the planned pose (robust to {plan.drift})")
        yield link
    finally:
        reader.close()


__all__ = ["add_vehicle_arguments", "vehicle_plan", "vehicle_link", "vehicle_source", "VehicleLink", "VehiclePlan"]
