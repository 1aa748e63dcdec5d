"""The thesis's reproduction helpers: :mod:`.drive` (the thesis's position-mode drive of the arm)
and :mod:`.plots` (its figures). The old paths ``alpha5_planner.thesis_drive`` and
``alpha5_planner.thesis_plots`` are the same module objects (see ``alpha5_planner.ALIASES``).
"""

from __future__ import annotations
