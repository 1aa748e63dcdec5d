"""Local-minimum detection for descent planners.

- :class:`RiseCounter`: the thesis's indicator (section 3.5): a minimum is assumed once U has
  risen three times (a fixed-step descent oscillates around a minimum).
- :class:`ProgressMonitor`: this project's: stuck when the best U seen has not improved by a
  relative ``tolerance`` within the last ``window`` iterations, *and* the configuration has not
  travelled further than ``min_travel`` from where it was ``window`` iterations ago. Steady
  progress (U falling) never fires it; neither does a long slow slide that keeps improving U.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class RiseCounter:
    """Fires when U has increased ``rises`` times since the last reset (thesis: 3)."""

    def __init__(self, rises: int = 3):
        self.rises = rises
        self.count = 0
        self._last = None

    def reset(self) -> None:
        self.count = 0
        self._last = None

    def update(self, U: float, q: np.ndarray | None = None) -> bool:
        if self._last is not None and U > self._last:
            self.count += 1
        self._last = U
        return self.count >= self.rises


class ProgressMonitor:
    """Fires when neither U nor the configuration has made progress over a window."""

    def __init__(self, window: int = 40, tolerance: float = 1e-4, min_travel: float = 0.02):
        self.window = window
        self.tolerance = tolerance  # relative improvement of the best U [-]
        self.min_travel = min_travel  # [rad], norm of the displacement over the window
        self.reset()

    def reset(self) -> None:
        self._best = np.inf
        self._since_best = 0
        self._qs: deque = deque(maxlen=self.window + 1)

    def update(self, U: float, q: np.ndarray) -> bool:
        if U < self._best - self.tolerance * max(abs(self._best), 1e-12) or not np.isfinite(self._best):
            self._best = U
            self._since_best = 0
        else:
            self._since_best += 1
        self._qs.append(np.array(q, dtype=float))
        if self._since_best < self.window or len(self._qs) <= self.window:
            return False
        return float(np.linalg.norm(self._qs[-1] - self._qs[0])) < self.min_travel
