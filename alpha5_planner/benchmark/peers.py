"""The benchmark's outside peers (roboplan), registered in ``planning.PLANNERS`` as ``roboplan``
(project-equivalent model) and ``roboplan-as-is`` (shipped URDF and SRDF). The planner code and
the equivalent model live in :mod:`alpha5_planner.planners.roboplan_rrt` (``auto`` uses its
scene for the escape); this module names them for the benchmark."""

from __future__ import annotations

from ..planners.roboplan_rrt import (  # noqa: F401
    RoboplanOptions,
    equivalent_srdf,
    equivalent_urdf,
    plan_roboplan,
    plan_roboplan_as_is,
    roboplan_scene,
)
