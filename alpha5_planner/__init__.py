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
import importlib.abc
import importlib.machinery
import sys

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
    "pick": "alpha5_planner.task.pick",
    "Fish": "alpha5_planner.task.pick",
    "PositionGoal": "alpha5_planner.task.goals",
    "resolve_goal": "alpha5_planner.task.goals",
    "cartesian_path": "alpha5_planner.task.cartesian",
}

#: Public modules, importable as attributes (``a5.planning.timed_trajectory``), also loaded lazily.
SUBMODULES = (
    "batch", "benchmark", "bridge", "cli", "collision", "exceptions", "fields", "kinematics", "params",
    "planners", "planning", "plots", "queries", "reactive", "robot", "scene", "search", "task", "thesis", "trajectory",
    "urdf", "vehicle", "viewer",
)

#: Old module paths (before the task, collision, planning and thesis rooms) -> their homes. ``import
#: alpha5_planner.pick`` gives the very module object ``alpha5_planner.task.pick``: one module, two
#: names, so a patch through one is seen through the other. Inside the package use the new paths.
ALIASES = {
    "alpha5_planner.goals": "alpha5_planner.task.goals",
    "alpha5_planner.cartesian": "alpha5_planner.task.cartesian",
    "alpha5_planner.reach": "alpha5_planner.task.reach",
    "alpha5_planner.pick": "alpha5_planner.task.pick",
    "alpha5_planner.pick_replay": "alpha5_planner.task.pick_replay",
    "alpha5_planner.pick_batch": "alpha5_planner.task.pick_batch",
    "alpha5_planner.payload": "alpha5_planner.collision.payload",
    "alpha5_planner.pointcloud": "alpha5_planner.scene.pointcloud",
    "alpha5_planner.collision.pointcloud": "alpha5_planner.scene.pointcloud",
    "alpha5_planner.motion_bounds": "alpha5_planner.collision.motion_bounds",
    "alpha5_planner.thesis_drive": "alpha5_planner.thesis.drive",
    "alpha5_planner.thesis_plots": "alpha5_planner.thesis.plots",
}


class _AliasLoader(importlib.abc.Loader):
    """Loads an old path as the module already imported under its new one."""

    def __init__(self, target: str):
        self.target = target
        self.own_spec = None

    def create_module(self, spec):
        module = importlib.import_module(self.target)
        self.own_spec = module.__spec__
        return module

    def exec_module(self, module):
        # the import system has just stamped the alias's spec on the shared module: give it back its own
        module.__spec__ = self.own_spec


class _AliasFinder(importlib.abc.MetaPathFinder):
    """Finds the old paths of :data:`ALIASES` (and nothing else)."""

    def find_spec(self, fullname, path=None, target=None):
        new = ALIASES.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _AliasLoader(new))


if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _AliasFinder())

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
