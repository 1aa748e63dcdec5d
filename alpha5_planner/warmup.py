"""The compiled kernels loaded before a real-time loop: :func:`warm_up`.

With numba installed (the ``fast`` extra), the field's pair bookkeeping, the certified
advancement's step and its lever bounds are compiled on their first call in a process: about 10 s
after an install, 0.3-0.5 s when numba loads them from its cache. A planning query pays that once
and never notices. A control loop does notice: the reactive controller first calls the repulsive
kernel when an obstacle first comes within its cutoff, and its replanner first calls the
advancement when it first gets stuck, both mid-run, and the tick that does it sends nothing to the
arm for as long (measured: 0.3-0.5 s with a warm cache, the watchdog then stopping a healthy run).
:func:`warm_up` calls every kernel through the code that calls it in a loop, once per process,
with the argument types it will be called with: a field with the jaws within the repulsive cutoff
of a ball, evaluated with its gradient (self pairs go through the same kernels with the same
types), and a short plan past the ball (the descent's step certificates, the advancement, its
second-order bound, plan()'s final check).
:func:`~alpha5_planner.reactive.run_bridge` calls it before it connects to the arm, and
:func:`~alpha5_planner.planning.plan` before it starts any clock: no planner's time limit counts
the compiling (on an empty cache, the first compile alone took longer than ``auto``'s 10 s).
"""

from __future__ import annotations

import threading
import time

import numpy as np

_lock = threading.RLock()
_warm = False
_busy = False  # the warm-up's own plan() calls warm_up() again: it must not recurse


def kernels() -> dict[str, object]:
    """The package's compiled kernels called from Python, by name (numba dispatchers; empty without
    numba). The second-order bound ``motion_bounds._graze`` is called only from inside
    ``collision._scan`` and is compiled into it."""
    from .collision import model as collision, motion_bounds
    from .fields import kernels as _kernels

    out = {}
    for mod, label, names in ((_kernels, "_kernels", ("candidates", "settle", "repulse", "joint_gradient", "shifted_bounds",
                                                      "segment_certified")),
                              (motion_bounds, "motion_bounds", ("_axis_profile", "_pair_rates")),  # _graze: compiled into _scan
                              (collision, "collision", ("_scan",))):
        for n in names:
            f = getattr(mod, n, None)
            if f is not None and hasattr(f, "signatures"):  # a numba dispatcher, not a numpy fallback
                out[f"{label}.{n}"] = f
    return out


def warm_up(robot=None) -> float:
    """Load (or compile) every compiled kernel in this process; the seconds it took (0 once done).

    Thread-safe; a no-op after its first call, and without numba. ``robot``: the arm to warm up
    with (default: :func:`~alpha5_planner.robot.load_robot`).
    """
    global _warm, _busy
    with _lock:
        if _warm or _busy:
            return 0.0
        t0 = time.perf_counter()
        _busy = True
        try:
            if kernels():
                _exercise(robot)
        finally:
            _busy = False
        _warm = True
        from .planning.core import mark_kernels_loaded

        mark_kernels_loaded()  # plan() need not call up here again in this process
        return time.perf_counter() - t0


def is_warm() -> bool:
    """Whether :func:`warm_up` has run to its end in this process."""
    return _warm


def _exercise(robot) -> None:
    from .fields.potential import pf_field
    from .kinematics import Kinematics
    from .planners.pf import PFOptions
    from .planning.core import plan
    from .robot import load_robot
    from .scene import Obstacle, Scene

    robot = robot or load_robot()
    q = np.array([1.0, 1.9, 2.0, 0.5])  # the jaws in front, well inside every limit
    goal = q + np.array([0.8, 0.0, 0.0, 0.0])  # a base swing...
    kin = Kinematics(robot)
    # ... whose straight line takes the jaws through a ball: the plan descends the field round it
    ball = kin.update((q + goal) / 2).frame_position("jaw_tip")
    scene = Scene([Obstacle.sphere("warm_up", ball, 0.02)], name="warm-up")
    near = q + np.array([0.12, 0.0, 0.0, 0.0])  # the jaws 1.5 cm from the ball: within the repulsive cutoff
    field = pf_field(robot, scene, goal, PFOptions())
    field.term_values(near)  # what the reactive controller asks every tick: values and gradients
    plan(robot, scene, q, goal, method="auto", seed=0, on_invalid="status")
