"""The task room: workspace goals (:mod:`.goals`), Cartesian lines (:mod:`.cartesian`), the reach map
(:mod:`.reach`), the pick task (:mod:`.pick`), its replay on the arm (:mod:`.pick_replay`) and batch
picks (:mod:`.pick_batch`). Modules load on first use: ``alpha5_planner.task.pick``.

The old paths (``alpha5_planner.pick``, ``alpha5_planner.goals``, ...) are the same module objects
(see ``alpha5_planner.ALIASES``).
"""

from __future__ import annotations
