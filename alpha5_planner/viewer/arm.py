"""The arm in the viewer: its visual shapes from the URDF, placed by the kinematics at ``q``, and ghost
copies (the goal, the commanded arm of a recording).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import params as P
from .tree import ARM, _rgb_int, _safe


class ArmView:
    """The arm's shapes, placed at a configuration (mixed into :class:`~.core.Viewer`)."""

    def _arm_color(self, g, override: int | None) -> tuple[int, float]:
        if override is not None:
            return override, 1.0
        if self.arm_color is not None:
            return self.arm_color, 1.0
        rgba = np.asarray(g.meshColor, dtype=float)
        return _rgb_int(rgba[:3]), float(rgba[3])

    def _arm_placements(self, q) -> list[np.ndarray]:
        qf = self.robot.full_q(q)
        pin.updateGeometryPlacements(self.robot.full_model, self._full_data, self._visual, self._visual_data, qf)
        return [self._visual_data.oMg[i].homogeneous.copy() for i in range(self._visual.ngeoms)]

    def _arm_paths(self, prefix: str) -> list[str]:
        return [f"{prefix}/{_safe(g.name)}" for g in self._visual.geometryObjects]

    def _draw_arm(self, prefix: str, color: int | None = None, opacity: float | None = None, q=None) -> None:
        Ts = self._arm_placements(self.robot.check_q(q) if q is not None else pin.neutral(self.robot.model))
        for g, path, T in zip(self._visual.geometryObjects, self._arm_paths(prefix), Ts):
            c, a = self._arm_color(g, color)
            self._draw_shape(path, g.geometry, T, c, a if opacity is None else opacity, {"link": self.robot.full_model.frames[g.parentFrame].name})

    def set_configuration(self, q) -> "Viewer":
        """Show the arm at ``q`` [rad] (4 values, or 5 with the jaw opening [m])."""
        q = np.asarray(q, dtype=float)
        if q.shape == (P.NQ + 1,):
            qf, q = q, q[: P.NQ]
        else:
            qf = None
        q = self.robot.check_q(q, within_limits=False)
        Ts = self._arm_placements(q) if qf is None else self._full_placements(qf)
        for path, T in zip(self._arm_paths(ARM), Ts):
            self._place(path, T)
        self.q = q
        return self

    def _full_placements(self, qf) -> list[np.ndarray]:
        pin.updateGeometryPlacements(self.robot.full_model, self._full_data, self._visual, self._visual_data, np.asarray(qf, dtype=float))
        return [self._visual_data.oMg[i].homogeneous.copy() for i in range(self._visual.ngeoms)]
