"""The meshcat viewer: the arm, the obstacles, planned motion and what the fields see.

::

    from alpha5_planner.viewer import Viewer

    viewer = Viewer(robot, scene)           # starts a meshcat server and prints its URL
    viewer.set_configuration(q)             # [rad], (base, shoulder, elbow, wrist)
    viewer.show_distances(q)                # witness points and nearest-point segments
    viewer.animate(result)                  # a PlanResult, an (N, 4) path or a Trajectory
    viewer.jupyter_cell()                   # in a notebook: the live viewer in the cell
    viewer.save_html("plan.html")           # a standalone page (no server needed to open it)
    viewer.close()                          # stops the server (also: ``with Viewer(...) as v``)

``Viewer(..., server=False)`` draws without any server: nothing is sent anywhere, but the scene
is recorded, so :meth:`Viewer.static_html`, :meth:`Viewer.render_static` and
:meth:`Viewer.save_html` work exactly as with a server (this is what ``alpha5 view --html`` and
the tests use). Everything drawn is also kept on the Python side in :attr:`Viewer.objects`
(scene-tree path -> :class:`DrawnObject`: shape, sizes, colour, pose), so what the viewer shows
can be checked without a browser.

Scene tree (paths under meshcat's root)::

    alpha5/arm/<shape>            the arm's visual shapes (the URDF's cylinders and boxes)
    alpha5/obstacles/<name>       one node per obstacle (a point is drawn as a small sphere,
                                  a half-space as a translucent tank panel on its plane, bounded
                                  by the workspace cut by the floor and walls)
    alpha5/tank/<name>            the outline of a half-space's panel
    alpha5/trace                  the end-effector trace of the last animation (a line)
    alpha5/traces/<name>          end-effector traces of other motions (:meth:`Viewer.show_trace`)
    alpha5/distances/...          witness points on the arm and on the other shape, and segments
    alpha5/targets/<name>         attractive targets (markers)
    alpha5/frames/<frame>         frame axes (x red, y green, z blue)
    alpha5/goal/<shape>           a translucent "ghost" arm at the goal configuration
    alpha5/commanded/<shape>      the commanded arm of a recorded run (translucent)

The package's rooms: :mod:`.tree` (the scene tree, shapes, obstacles), :mod:`.arm` (the arm),
:mod:`.overlays` (witness points, targets, frames, traces), :mod:`.animation` (paths,
trajectories, recordings), :mod:`.page` (the static page); :mod:`.core` composes them into
:class:`Viewer`.

This package is a leaf: it imports the model, scene and collision modules, never the other way
round (only ``commands/`` imports it), and it imports meshcat only when a :class:`Viewer` is built. Units are SI (metres,
radians, seconds).
"""

from __future__ import annotations

from .animation import (
    RECORDING_COMMANDED,
    RECORDING_MEASURED,
    AnimationRecord,
    load_plan_path,
    path_timing,
    read_obstacle_log,
    read_recording,
)
from .core import Viewer
from .page import decode_static_commands
from .tree import (
    ARM,
    COLORS,
    COMMANDED,
    DISTANCES,
    FRAMES,
    GOAL,
    OBSTACLES,
    ROOT,
    TARGETS,
    TRACE,
    TRACE_PALETTE,
    TRACES,
    DrawnObject,
    ViewerError,
    capsule_mesh,
)

__all__ = [
    "Viewer",
    "DrawnObject",
    "AnimationRecord",
    "ViewerError",
    "path_timing",
    "read_recording",
    "load_plan_path",
    "capsule_mesh",
    "decode_static_commands",
]
