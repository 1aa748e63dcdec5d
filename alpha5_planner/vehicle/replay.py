"""A plan replayed from a vehicle that moves: held when the base leaves the plan's drift box.

:func:`replay_on_vehicle` streams a timed joint trajectory to an :class:`~alpha5_planner.bridge.arm.Arm`
at a fixed rate, and every tick first reads the vehicle's pose (a :class:`~.mavlink.MavlinkPose`,
or anything with ``poll(timeout)`` and ``latest()``) into a :class:`~.monitor.DriftMonitor`: on
hold (no pose, a pose too old, the base outside the drift box the plan was checked for) it stops
the arm (``arm.stop()``: hold still, standby) and returns, having kept reading the arm for
``hold_s`` so the record shows it still. Nothing is lost: every tick's measured joints, the plan's
time, the vehicle's reported pose and the verdict are in the result.

The four arm joints are streamed (a task trajectory's jaw column is not: its jaw phases hold the
arm still here). This is the standalone form of the vehicle guard: the replay and reactive commands call
``monitor.update`` / ``monitor.check`` the same way before each setpoint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import params as P
from ..exceptions import ConfigurationError
from .monitor import DriftMonitor


@dataclass
class VehicleReplay:
    """What happened: ``status`` "done" (the plan ran to its end) or "held" (``reason`` says why)."""

    status: str
    reason: str
    t_hold: float | None  # [s] clock time of the hold
    plan_time: float  # [s] how far into the plan the arm was sent
    t: list = field(default_factory=list)  # [s] clock time of each tick
    q: list = field(default_factory=list)  # the measured joints at each tick [rad]
    plan_t: list = field(default_factory=list)  # the plan time commanded at each tick [s] (nan after the hold)
    pose: list = field(default_factory=list)  # the vehicle's reported pose at each tick (or None)
    go: list = field(default_factory=list)  # the monitor's verdict at each tick

    @property
    def held(self) -> bool:
        return self.status == "held"


def _at(t: np.ndarray, q: np.ndarray, s: float) -> np.ndarray:
    return np.array([np.interp(s, t, q[:, j]) for j in range(q.shape[1])])


def replay_on_vehicle(arm, clock, t, q, *, source, monitor: DriftMonitor, rate_hz: float = 50.0, hold_s: float = 0.5,
                      on_tick=None, poll_timeout: float = 0.05) -> VehicleReplay:
    """Stream ``q`` (N, 4 or more: the first four columns are the joints) at times ``t`` [s] (see
    the module docstring). ``clock``: ``now()`` and ``sleep_until(t)`` (simulated or real);
    ``on_tick(now)``: called first every tick (e.g. a simulated vehicle's ``tick``), returning
    whether a message is on its way (the poll then waits up to ``poll_timeout`` for it)."""
    from ..bridge.protocol import position_packet

    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or q.ndim != 2 or len(t) != len(q) or len(t) < 1 or q.shape[1] < 4 or np.any(np.diff(t) < 0):
        raise ConfigurationError(f"a trajectory is times (N,) rising and joints (N, >= 4), got {t.shape} and {q.shape}")
    if not (np.isfinite(rate_hz) and 1 <= rate_hz <= 1000):
        raise ConfigurationError(f"rate_hz must be in [1, 1000] Hz, got {rate_hz}")
    q = q[:, :4]
    period = 1.0 / rate_hz
    out = VehicleReplay("done", "", None, 0.0)
    t_start = clock.now()
    s = float(t[0])
    k = 0
    while True:
        now = clock.now()
        expect = bool(on_tick(now)) if on_tick is not None else False
        source.poll(poll_timeout if expect else 0.0)
        latest = source.latest()
        if latest is not None:
            monitor.update(*latest)
        verdict = monitor.check(now)
        out.t.append(now)
        out.q.append(np.asarray(arm.read(), dtype=float))
        out.pose.append(None if latest is None else latest[0])
        out.go.append(verdict.go)
        if not verdict.go:
            arm.stop()
            out.status, out.reason, out.t_hold, out.plan_time = "held", verdict.reason, now, s
            out.plan_t.append(float("nan"))
            end = now + hold_s
            while clock.now() < end - 1e-12:  # keep recording: the arm holds still
                k += 1
                clock.sleep_until(t_start + k * period)
                if on_tick is not None:
                    on_tick(clock.now())
                out.t.append(clock.now())
                out.q.append(np.asarray(arm.read(), dtype=float))
                out.plan_t.append(float("nan"))
                out.pose.append(None)
                out.go.append(False)
            return out
        out.plan_t.append(s)
        if s >= t[-1]:
            out.plan_time = s
            return out
        s = min(s + period, float(t[-1]))
        arm.send([position_packet(d, float(v)) for d, v in zip(P.DEVICE_IDS, _at(t, q, s))])
        k += 1
        clock.sleep_until(t_start + k * period)


class VehicleGuard:
    """The vehicle checked every tick of the bridge's streamer: pass it as
    :func:`~alpha5_planner.bridge.streamer.stream`'s ``recorder`` (it forwards to ``recorder``).

    The streamer calls ``append`` every tick with fresh feedback; this reads the vehicle's latest
    pose (a :class:`~.mavlink.MavlinkPose` reading in its own thread: ``start()``), updates the
    monitor and raises :class:`~.monitor.BaseMovedError` (a FeedbackLostError) on hold, inside the
    streamer's safety guard, which then holds the arm and stands it by. Ticks without fresh
    feedback are the streamer's own feedback guard's.
    """

    def __init__(self, source, monitor: DriftMonitor, *, recorder=None, clock=None):
        import time

        self.source, self.monitor, self.recorder = source, monitor, recorder
        self.clock = clock.now if clock is not None else time.monotonic
        self.ticks = 0
        self.last = None

    def append(self, t, cmd, meas) -> None:
        if self.recorder is not None:
            self.recorder.append(t, cmd, meas)
        latest = self.source.latest()
        if latest is not None:
            self.monitor.update(*latest)
        self.ticks += 1
        self.last = self.monitor.guard(self.clock())


__all__ = ["replay_on_vehicle", "VehicleReplay", "VehicleGuard"]
