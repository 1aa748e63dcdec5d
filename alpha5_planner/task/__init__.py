"""The task room: workspace goals (:mod:`.goals`), Cartesian lines (:mod:`.cartesian`), the reach map
(:mod:`.reach`), the jaws (:mod:`.jaws`), the pick task (:mod:`.pick`), its replay on the arm
(:mod:`.pick_replay`) and batch picks (:mod:`.pick_batch`). Modules load on first use:
``alpha5_planner.task.pick``.

The old paths (``alpha5_planner.pick``, ``alpha5_planner.goals``, ...) are the same module objects
(see ``alpha5_planner.ALIASES``).

The scene keeps the task's tables of a scene file as plain data (:attr:`Scene.tables
<alpha5_planner.scene.Scene.tables>`: ``[[fish]]``, ``[drop]``), whatever is imported; this room
gives them their meaning: :func:`scene_fish` and :func:`scene_drop`.
"""

from __future__ import annotations


def scene_fish(scene) -> tuple:
    """The scene's ``[[fish]]`` tables as :class:`~alpha5_planner.task.pick.Fish` (in file order;
    a table without a name is ``fishK``); ``()`` for None or a scene without fish. A bad table is a
    :class:`~alpha5_planner.exceptions.SceneError` naming the field (:func:`.pick.scene_fish`)."""
    from .pick import scene_fish as read

    return read(scene)


def scene_drop(scene):
    """The scene's ``[drop]`` position [m] (a float array of 3), or None."""
    return None if scene is None else scene.drop


__all__ = ["scene_fish", "scene_drop"]
