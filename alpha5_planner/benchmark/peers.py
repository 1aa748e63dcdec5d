"""The benchmark's outside peers, registered in ``planning.PLANNERS``: ``roboplan``
(project-equivalent model) and ``roboplan-as-is`` (shipped URDF and SRDF), whose code and
equivalent model live in :mod:`alpha5_planner.planners.roboplan_rrt` (``auto`` uses its scene for
the escape), and ``mplib`` / ``mplib-as-is``, a worker process in mplib's own venv
(:mod:`.mplib_peer`, ``alpha5 bench --setup-mplib``). This module names them for the benchmark."""

from __future__ import annotations

from ..planners.roboplan_rrt import (  # noqa: F401
    RoboplanOptions,
    equivalent_srdf,
    equivalent_urdf,
    plan_roboplan,
    plan_roboplan_as_is,
    roboplan_scene,
)
from .mplib_peer import MplibOptions, plan_mplib, plan_mplib_as_is, setup_venv  # noqa: F401,E402
