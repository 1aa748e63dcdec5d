"""The planning room: :func:`plan` (one call for every planner), the planner contract, the registry,
the independent final check, the plan file's checks and the time parameterisation of a path. The
planners themselves live beside it in :mod:`alpha5_planner.planners`.

- :mod:`.core`: :func:`plan` (input checks, the planner by name, the verification of its path);
- :mod:`.result`: :class:`Status`, :class:`PlanResult`, :class:`Verification` / :class:`Verify`,
  :class:`Problem`, :data:`GOAL_TOLERANCE` (the planner contract's types);
- :mod:`.registry`: :data:`PLANNERS`, :func:`get_planner`, :func:`available_methods`, :func:`resolve_options`;
- :mod:`.check`: ``plan()``'s independent dense check on the real arm (``_final_check``);
- :mod:`.inputs`: the input checks (:func:`check_q_hint`, :func:`check_joint_path`, ...);
- :mod:`.plan_file`: :func:`check_plan_file`;
- :mod:`.timing`: :func:`timed_trajectory`.

``from alpha5_planner.planning import plan, PlanResult, Status, ...`` is the public path; every name
of those modules is reachable here as an attribute. A test that patches a name patches the module
where it is looked up: ``planning.check`` for the final check's helpers (``_near_pairs``,
``obstacle_clearance``), ``planning.core`` for what ``plan()`` calls.
"""

from __future__ import annotations

from . import check, core, inputs, plan_file, registry, result, timing
from .core import PLAN_CULL_BEYOND, invalid_result, plan
from .inputs import check_joint_path, check_q_hint
from .plan_file import check_plan_file
from .registry import PLANNERS, available_methods, get_planner, resolve_options
from .result import GOAL_TOLERANCE, PlanResult, Problem, Status, Verification, Verify
from .timing import timed_trajectory

__all__ = ["plan", "PlanResult", "Problem", "Status", "Verification", "Verify", "PLANNERS", "GOAL_TOLERANCE",
           "available_methods", "get_planner", "resolve_options", "invalid_result", "PLAN_CULL_BEYOND", "timed_trajectory",
           "check_joint_path", "check_plan_file", "check_q_hint",
           "core", "result", "registry", "check", "inputs", "plan_file", "timing"]

_MODULES = (core, result, registry, check, inputs, plan_file, timing)


def __getattr__(name: str):
    """Any other name of the room's modules (as ``alpha5_planner.planning.X`` gave it before the split)."""
    if name.startswith("__"):
        raise AttributeError(name)
    for module in _MODULES:
        if hasattr(module, name):
            return getattr(module, name)
    raise AttributeError(f"module 'alpha5_planner.planning' has no attribute {name!r}")
