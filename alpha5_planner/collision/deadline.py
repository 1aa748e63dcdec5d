"""One overall time limit for a call: :func:`plan` and :func:`~alpha5_planner.pick.pick` run
their work under :func:`limit`, and every loop that can run long (the descent, the escapes, the
smoothing, the collision checks, the final check) calls :func:`check`, which raises
:class:`TimeUp` once the limit has passed; the call catches it and returns with the status
``time limit``. Limits nest: an inner limit never extends an outer one (a pick's plans share the
pick's). Per thread: a reactive replan in a worker thread has its own.
"""

from __future__ import annotations

import math
import threading
import time
from contextlib import contextmanager

from ..exceptions import ConfigurationError

#: Longest overall time limit accepted [s].
MAX_TIME_LIMIT = 3600.0

_local = threading.local()


class TimeUp(Exception):
    """The current time limit has passed (caught by the call that set it; never seen by a user)."""


def check_time_limit(value, name: str = "time_limit") -> float:
    """``value`` as a float in (0, MAX_TIME_LIMIT] seconds, or ConfigurationError naming ``name``."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and 0 < value <= MAX_TIME_LIMIT):
        raise ConfigurationError(f"{name} must be a number of seconds in (0, {MAX_TIME_LIMIT:g}], got {value!r}")
    return float(value)


def _stack() -> list[float]:
    s = getattr(_local, "stack", None)
    if s is None:
        s = _local.stack = []
    return s


@contextmanager
def limit(seconds: float):
    """Run the block under a time limit of ``seconds`` [s] from now (or the enclosing one, if sooner)."""
    stack = _stack()
    end = time.perf_counter() + float(seconds)
    stack.append(min(end, stack[-1]) if stack else end)
    try:
        yield
    finally:
        stack.pop()


@contextmanager
def paused():
    """Run the block off the clock: the time it takes is added to every enclosing limit of this
    thread. For compiling a kernel on its first call (a fresh install compiles for a minute): no
    time limit counts compiling."""
    stack = _stack()
    t0 = time.perf_counter()
    try:
        yield
    finally:
        dt = time.perf_counter() - t0
        stack[:] = [end + dt for end in stack]


def remaining() -> float:
    """Seconds left under the current limit (inf without one; <= 0 once passed)."""
    stack = _stack()
    return stack[-1] - time.perf_counter() if stack else math.inf


def expired() -> bool:
    stack = _stack()
    return bool(stack) and time.perf_counter() >= stack[-1]


def check() -> None:
    """Raise :class:`TimeUp` if the current limit has passed."""
    stack = getattr(_local, "stack", None)
    if stack and time.perf_counter() >= stack[-1]:
        raise TimeUp()
