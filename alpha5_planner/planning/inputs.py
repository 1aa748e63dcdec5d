"""The input checks shared by ``plan()``, ``timed_trajectory()`` and the commands: a scene, a seed, a
resolution, a joint vector or a joint path (with a hint when the values look like degrees).
"""

from __future__ import annotations

import numpy as np

from ..exceptions import ConfigurationError, PlanningError, SceneError
from ..robot import Robot
from ..scene import Scene

def _check_scene(scene) -> Scene:
    if scene is None:
        return Scene()
    if not isinstance(scene, Scene):
        raise SceneError(f"scene must be an alpha5_planner.Scene or None, got {type(scene).__name__}")
    return scene


def _check_seed(seed) -> None:
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PlanningError(f"seed must be None or an integer >= 0, got {seed!r}")


def _check_resolution(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v > 0):
        raise PlanningError(f"{name} must be a positive number of metres (e.g. 0.002), got {value!r}")
    return v


def _degrees_hint(values) -> str:
    try:
        big = np.nanmax(np.abs(np.asarray(values, dtype=float))) > 2 * np.pi
    except (TypeError, ValueError):
        return ""
    return " (values above 2 pi look like degrees: joint values are radians, use numpy.radians(...))" if big else ""


def check_q_hint(robot: Robot, q, name: str = "q") -> np.ndarray:
    """``robot.check_q(q)``, whose error suggests radians when the values look like degrees."""
    try:
        return robot.check_q(q, name=name)
    except ConfigurationError as e:
        hint = _degrees_hint(q) if "limits" in str(e) else ""
        if not hint:
            raise
        raise ConfigurationError(f"{e}{hint}") from None


def check_joint_path(robot: Robot, path, name: str = "path") -> np.ndarray:
    """``path`` as an (N, 4) float array of finite joint vectors inside the limits [rad].

    Raises :class:`ConfigurationError` saying what is wrong (a path in degrees is told to use
    radians).
    """
    try:
        arr = np.asarray(path, dtype=float)
    except (TypeError, ValueError) as e:
        raise ConfigurationError(f"{name} must be a list of joint vectors of 4 numbers (base, shoulder, elbow, wrist) in radians") from e
    if arr.ndim != 2 or arr.shape[1] != 4 or len(arr) == 0:
        raise ConfigurationError(f"{name} must have shape (N, 4) with N >= 1 (base, shoulder, elbow, wrist) in radians, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name} has non-finite values (NaN or inf) at waypoint {int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])}")
    for i, q in enumerate(arr):
        if not robot.within_limits(q):
            try:
                check_q_hint(robot, q, name=f"{name}[{i}]")
            except ConfigurationError as e:
                raise ConfigurationError(f"{e}{_degrees_hint(arr) if 'look like degrees' not in str(e) else ''}") from None
    return arr
