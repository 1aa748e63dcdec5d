"""The planner registry: :data:`PLANNERS` (method name -> ``"module:function"``, imported on first
use, so adding a planner touches its own module and one line here), :func:`get_planner`,
:func:`available_methods`, and :func:`resolve_options` (a planner's options from None, a dict or
its dataclass).
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
from typing import Any, Callable

from ..exceptions import PlanningError

#: method name -> "module:function". Planner modules are imported on first use.
PLANNERS: dict[str, str] = {
    "thesis": "alpha5_planner.planners.thesis:plan_thesis",
    "thesis-walk": "alpha5_planner.planners.thesis:plan_thesis_walk",
    "thesis-wolfe": "alpha5_planner.planners.thesis:plan_thesis_wolfe",
    "thesis-wolfe-as-published": "alpha5_planner.planners.thesis:plan_thesis_wolfe_as_published",
    "pf": "alpha5_planner.planners.pf:plan_pf",
    "auto": "alpha5_planner.planners.auto:plan_auto",
    "sphere-rrt": "alpha5_planner.planners.sphere_rrt:plan_sphere_rrt",
    "ompl-rrtconnect": "alpha5_planner.planners.ompl_rrt:plan_ompl_rrtconnect",
    "roboplan": "alpha5_planner.planners.roboplan_rrt:plan_roboplan",
    "roboplan-as-is": "alpha5_planner.planners.roboplan_rrt:plan_roboplan_as_is",
    "mplib": "alpha5_planner.benchmark.mplib_peer:plan_mplib",  # a worker in mplib's own venv (alpha5 bench --setup-mplib)
    "mplib-as-is": "alpha5_planner.benchmark.mplib_peer:plan_mplib_as_is",
}
# pyroboplan's RRT-Connect is not a peer here: pyroboplan 1.3.1 pins pin==4.0.0, matplotlib==3.10.9
# and toppra==0.6.3 (it would downgrade this project's Pinocchio) and pulls in drake and Mosek.


def available_methods() -> list[str]:
    out = []
    for name, target in PLANNERS.items():
        module = target.split(":")[0]
        if importlib.util.find_spec(module) is not None:
            out.append(name)
    return out


def get_planner(method: str) -> Callable:
    if method not in PLANNERS:
        raise PlanningError(f"unknown method {method!r}; methods are: {', '.join(PLANNERS)}")
    module, func = PLANNERS[method].split(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        hint = {"ompl": "pip install ompl", "pyroboplan": "pip install pyroboplan", "roboplan": "pip install roboplan"}.get(e.name or "", "")
        raise PlanningError(f"method {method!r} is not available here: {e}" + (f" ({hint})" if hint else "")) from e
    return getattr(mod, func)


def resolve_options(options_type: type, options: Any):
    """``options`` as an instance of the planner's frozen options dataclass.

    Accepts None (defaults), an instance, or a dict of field overrides; an unknown field raises
    :class:`PlanningError` naming the fields there are.
    """
    if options is None:
        return options_type()
    if isinstance(options, options_type):
        return options
    if isinstance(options, dict):
        names = {f.name for f in dataclasses.fields(options_type)}
        unknown = sorted(set(options) - names)
        if unknown:
            raise PlanningError(
                f"unknown option {unknown[0]!r} for {options_type.__name__}; options are: {', '.join(sorted(names))}"
            )
        return options_type(**options)
    if dataclasses.is_dataclass(options):
        return dataclasses.replace(options_type(), **{f.name: getattr(options, f.name) for f in dataclasses.fields(options) if hasattr(options_type(), f.name)})
    raise PlanningError(f"options must be None, a dict or a {options_type.__name__}, got {type(options).__name__}")
