"""alpha5_planner: collision-free motion for the Reach Alpha 5 underwater manipulator.

The public face::

    import alpha5_planner as a5
    robot = a5.load_robot()
    scene = a5.Scene.from_toml("scene.toml")
    result = a5.plan(robot, scene, q_start, q_goal)

Names are imported lazily, so ``import alpha5_planner`` stays cheap and the serial bridge, viewer
and benchmark peers load only when used.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "load_robot": "alpha5_planner.robot",
    "Robot": "alpha5_planner.robot",
    "Kinematics": "alpha5_planner.kinematics",
    "datasheet_ik": "alpha5_planner.kinematics",
    "solve_ik": "alpha5_planner.kinematics",
    "Scene": "alpha5_planner.scene",
    "Obstacle": "alpha5_planner.scene",
    "CollisionModel": "alpha5_planner.collision",
    "plan": "alpha5_planner.planning",
    "PlanResult": "alpha5_planner.planning",
    "Status": "alpha5_planner.planning",
    "Trajectory": "alpha5_planner.trajectory",
    "time_parameterize": "alpha5_planner.trajectory",
    "pick": "alpha5_planner.pick",
    "Fish": "alpha5_planner.pick",
    "PositionGoal": "alpha5_planner.goals",
    "resolve_goal": "alpha5_planner.goals",
    "cartesian_path": "alpha5_planner.cartesian",
}

#: Public modules, importable as attributes (``a5.planning.timed_trajectory``), also loaded lazily.
SUBMODULES = (
    "batch", "benchmark", "bridge", "cli", "collision", "exceptions", "fields", "kinematics", "params",
    "planners", "planning", "plots", "queries", "reactive", "robot", "scene", "search", "trajectory", "urdf", "viewer",
)

__all__ = ["__version__", *_EXPORTS, *SUBMODULES]


def __getattr__(name: str):
    if name in SUBMODULES:
        value = importlib.import_module(f"alpha5_planner.{name}")
        globals()[name] = value
        return value
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'alpha5_planner' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
