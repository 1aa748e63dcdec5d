"""The planning room: :func:`plan` (one call for every planner), its result and status, the planner
registry, the plan file's checks and the time parameterisation of a path. The planners themselves
live beside it in :mod:`alpha5_planner.planners`.

``from alpha5_planner.planning import plan, PlanResult, Status, ...`` is the public path; the code
is in :mod:`.core`, and every name of it is reachable here as an attribute. A test that patches a
name ``plan()`` looks up patches :mod:`alpha5_planner.planning.core`, where it is looked up.
"""

from __future__ import annotations

from . import core
from .core import (GOAL_TOLERANCE, PLANNERS, PlanResult, Problem, Status, Verification, Verify, available_methods,
                   check_joint_path, check_plan_file, check_q_hint, plan, timed_trajectory)

__all__ = ["plan", "PlanResult", "Problem", "Status", "Verification", "Verify", "PLANNERS", "GOAL_TOLERANCE", "available_methods", "timed_trajectory",
           "check_joint_path", "check_plan_file", "check_q_hint", "core"]


def __getattr__(name: str):
    """Any other name of :mod:`.core` (as ``alpha5_planner.planning.X`` gave it before the move)."""
    if name.startswith("__"):
        raise AttributeError(name)
    try:
        return getattr(core, name)
    except AttributeError:
        raise AttributeError(f"module 'alpha5_planner.planning' has no attribute {name!r}") from None
