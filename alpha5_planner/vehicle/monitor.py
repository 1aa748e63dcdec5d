"""The base's drift against a plan's robustness: whether the arm may go on, checked every tick.

A plan parked for with :mod:`.park` is clear while the base stays inside its drift box round the
pose it was planned at. :class:`DriftMonitor` takes each vehicle pose as it comes (with the time
it was measured) and, every tick, says go or hold: hold when no pose has come yet, when the
newest is older than ``max_age``, or when the base is outside the drift box. A stream that stops
is caught at the first tick after ``max_age``; a jump out of the box at the first tick that sees it.

The replay and reactive commands call :meth:`DriftMonitor.update` with each pose from the vehicle
and :meth:`DriftMonitor.check` before each setpoint: on hold they hold the arm where it is (and
resume or replan from there once the base is back inside the box, or replan from the new pose).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..exceptions import ConfigurationError, FeedbackLostError
from .tank import Drift, VehiclePose


class BaseMovedError(FeedbackLostError):
    """The vehicle's pose is missing, too old, or the base is outside the plan's drift box: the arm
    must hold. A :class:`~alpha5_planner.exceptions.FeedbackLostError`, so an execution loop that
    holds and stands the arm by on lost feedback does the same here."""


@dataclass(frozen=True)
class Verdict:
    go: bool
    reason: str  # why hold ("" to go)
    offset: tuple[float, float, float] | None = None  # (horizontal [m], height [m], yaw [rad]) from the planned pose
    age: float | None = None  # [s] of the newest pose


class DriftMonitor:
    """Go or hold for a plan made with the vehicle at ``planned`` and robust to ``drift``."""

    def __init__(self, planned: VehiclePose, drift: Drift, max_age: float = 0.5):
        if not (isinstance(max_age, (int, float)) and math.isfinite(max_age) and max_age > 0):
            raise ConfigurationError(f"max_age must be a positive number of seconds, got {max_age!r}")
        self.planned, self.drift, self.max_age = planned, drift, float(max_age)
        self.pose: VehiclePose | None = None
        self.stamp: float | None = None

    def update(self, pose: VehiclePose, stamp: float) -> None:
        """A pose measured at ``stamp`` [s] (the same clock as :meth:`check`'s ``now``); an older
        one than the newest is ignored."""
        if self.stamp is None or stamp >= self.stamp:
            self.pose, self.stamp = pose, float(stamp)

    def check(self, now: float) -> Verdict:
        if self.pose is None:
            return Verdict(False, "no vehicle pose yet")
        age = now - self.stamp
        if age > self.max_age:
            return Verdict(False, f"the vehicle pose is {age:.3f} s old (limit {self.max_age:g} s)", age=age)
        off = self.pose.offset_from(self.planned)
        if not self.drift.contains(*off):
            return Verdict(False, f"the base is {off[0] * 100:.1f} cm, {off[1] * 100:+.1f} cm in z, "
                                  f"{math.degrees(off[2]):+.1f} deg from the planned pose: beyond {self.drift}", off, age)
        return Verdict(True, "", off, age)

    def guard(self, now: float) -> Verdict:
        """:meth:`check`, raising :class:`BaseMovedError` on hold (for a loop whose guards raise)."""
        v = self.check(now)
        if not v.go:
            raise BaseMovedError(f"vehicle: {v.reason}: the arm holds")
        return v


class VehicleObstacleSource:
    """An obstacle source for the reactive mode (``(t) -> {name: position}``, see
    :mod:`alpha5_planner.reactive.sources`): the tank's obstacles where the arm's base sees them
    at the vehicle's latest pose (``source.latest()``), every tick.

    The reactive sources carry positions only: an obstacle's turn with the vehicle's yaw and the
    half-spaces (floor, walls), which :meth:`Scene.move <alpha5_planner.scene.Scene.move>` cannot
    move, are not passed on; for those the scene must be rebuilt with
    :meth:`Tank.base_scene <alpha5_planner.vehicle.tank.Tank.base_scene>` (the monitor holds the arm
    when the base has moved beyond the drift the scene was built for).
    """

    def __init__(self, tank, source, names=None):
        self.tank, self.source = tank, source
        self.names = tuple(o.name for o in tank.scene if o.kind != "halfspace") if names is None else tuple(names)

    def __call__(self, t: float) -> dict:
        latest = self.source.latest()
        if latest is None:
            return {}
        R, p = self.tank.base_pose(latest[0])
        out = {}
        for name in self.names:
            x, _ = self.tank.scene.pose(name)
            out[name] = R.T @ (x - p)
        return out


__all__ = ["DriftMonitor", "Verdict", "BaseMovedError", "VehicleObstacleSource"]
