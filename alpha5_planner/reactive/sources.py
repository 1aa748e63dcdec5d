"""Obstacle sources: callables ``(t) -> {name: position}`` that move a scene's obstacles each tick.

:class:`ScriptedSource` plays scripted tracks; :class:`PoseStream` holds the latest poses a
perception thread pushes. Both may give ``velocities(t)``; otherwise the controller differences
positions.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np

from ..exceptions import SceneError


@runtime_checkable
class ObstacleSource(Protocol):
    """Anything called once per tick with the run's time [s] that returns ``{name: position [m]}``.

    The named obstacles are moved there (:meth:`Scene.move`) before the field and the filter look
    at them. A source may also have ``velocities(t) -> {name: velocity [m/s]}``; otherwise the
    controller differentiates the positions it is given.
    """

    def __call__(self, t: float) -> Mapping[str, object]: ...


class ScriptedSource:
    """Obstacles moved along scripted piecewise-linear tracks (for tests and demos).

    Args:
        tracks: ``{name: (times [s], positions (k, 3) [m])}``; before the first time an obstacle is
            at its first position, after the last at its last.
    """

    def __init__(self, tracks: Mapping[str, tuple]) -> None:
        self.tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name, (times, positions) in tracks.items():
            t = np.asarray(times, dtype=float)
            p = np.asarray(positions, dtype=float)
            if t.ndim != 1 or p.shape != (t.size, 3) or t.size == 0 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(p)):
                raise SceneError(f"scripted track {name!r}: needs increasing times (k,) [s] and finite positions (k, 3) [m], "
                                 f"got shapes {t.shape} and {p.shape}")
            self.tracks[name] = (t, p)

    def __call__(self, t: float) -> dict[str, np.ndarray]:
        return {n: np.array([np.interp(t, ts, ps[:, i]) for i in range(3)]) for n, (ts, ps) in self.tracks.items()}

    def velocities(self, t: float) -> dict[str, np.ndarray]:
        out = {}
        for n, (ts, ps) in self.tracks.items():
            k = int(np.searchsorted(ts, t, side="right"))
            if k == 0 or k >= ts.size:
                out[n] = np.zeros(3)
            else:
                out[n] = (ps[k] - ps[k - 1]) / (ts[k] - ts[k - 1])
        return out


class PoseStream:
    """The latest obstacle poses pushed from another thread (a perception system, a ROS bridge).

    ``push(name, position, stamp)`` stores a measurement; the controller calls the stream each tick
    and gets the latest position of every obstacle pushed so far. Velocities are estimated from
    each obstacle's last two stamped measurements [m/s]. ``rate_hz``: how often the source pushes
    [Hz], if known; the run's obstacle timeout is derived from it
    (:func:`~alpha5_planner.bridge.session.obstacle_timeout`).
    """

    def __init__(self, rate_hz: float | None = None) -> None:
        if rate_hz is not None and not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise SceneError(f"pose stream: rate_hz {rate_hz!r} must be a positive number of Hz (or None: unknown)")
        self.rate_hz = None if rate_hz is None else float(rate_hz)
        self._lock = threading.Lock()
        self._last: dict[str, tuple[float, np.ndarray]] = {}
        self._velocity: dict[str, np.ndarray] = {}

    def push(self, name: str, position, stamp: float | None = None) -> None:
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SceneError(f"pose stream: obstacle {name!r} needs a finite position (3,) [m], got {position!r}")
        stamp = time.monotonic() if stamp is None else float(stamp)
        with self._lock:
            prev = self._last.get(name)
            if prev is not None and stamp > prev[0]:
                self._velocity[name] = (p - prev[1]) / (stamp - prev[0])
            self._last[name] = (stamp, p)

    def __call__(self, t: float) -> dict[str, np.ndarray]:
        with self._lock:
            return {n: p.copy() for n, (_, p) in self._last.items()}

    def velocities(self, t: float) -> dict[str, np.ndarray]:
        with self._lock:
            return {n: self._velocity.get(n, np.zeros(3)).copy() for n in self._last}

    def ages(self, now: float | None = None) -> dict[str, float]:
        """How old each obstacle's latest pose is [s] (stamps on ``time.monotonic``): the bridge's
        loop stops the arm when one is older than its obstacle timeout (updates stopped)."""
        now = time.monotonic() if now is None else float(now)
        with self._lock:
            return {n: now - stamp for n, (stamp, _) in self._last.items()}
