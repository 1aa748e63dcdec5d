"""Potential fields: attractive and repulsive terms over a shared per-configuration state.

- :mod:`.base`: :class:`FieldState` (kinematics + pair distances once per q) and :class:`FieldTerm`;
- :mod:`.attractive`: control points to their goal positions (thesis eq. 3.1-3.2), joints to the goal;
- :mod:`.repulsive`: links away from obstacles and each other (thesis eq. 3.12-3.13);
- :mod:`.potential`: :class:`PotentialField` and the presets :func:`thesis_field`, :func:`pf_field`.

``kernels`` is the room's compiled kernels (numba, :mod:`._kernels`), public for the warm-up.
"""

from . import _kernels as kernels
from .attractive import JointAttraction, PointAttraction
from .base import FieldState, FieldTerm
from .potential import PotentialField, TermValue, pf_field, thesis_arm_geometry, thesis_field
from .repulsive import Repulsion

__all__ = [
    "FieldState", "FieldTerm", "JointAttraction", "PointAttraction", "PotentialField", "Repulsion",
    "TermValue", "pf_field", "thesis_arm_geometry", "thesis_field", "kernels",
]
