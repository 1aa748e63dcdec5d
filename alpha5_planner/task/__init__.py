"""The task room: workspace goals (:mod:`.goals`), Cartesian lines (:mod:`.cartesian`), the reach map
(:mod:`.reach`), the pick task (:mod:`.pick`), its replay on the arm (:mod:`.pick_replay`) and batch
picks (:mod:`.pick_batch`). Modules load on first use: ``alpha5_planner.task.pick``.

The old paths (``alpha5_planner.pick``, ``alpha5_planner.goals``, ...) are the same module objects
(see ``alpha5_planner.ALIASES``).

Importing any module of this room registers the reader of the scene file's ``[[fish]]`` tables
(:data:`alpha5_planner.scene.TABLE_READERS`): a scene read before that keeps its fish as plain
tables until :attr:`Scene.fish <alpha5_planner.scene.Scene.fish>` is first read after it.
"""

from __future__ import annotations

from ..scene import register_table


def read_fish(table: dict):
    """A scene file's ``[[fish]]`` table as a :class:`~alpha5_planner.task.pick.Fish` (the scene keeps
    the table as read; this layer gives it its meaning)."""
    from .pick import Fish

    return Fish.from_dict(table)


register_table("fish", read_fish)
