"""The repulsive term: every active pair pushes its arm point away (thesis eq. 3.12-3.13).

For a pair at distance ``rho`` (Coal's signed distance between a link shape and an obstacle, or
between two links) with cutoff ``d0``::

    U = 1/2 delta (1/rho - 1/d0)^2    if rho <= d0,   0 beyond

The repelled point is Coal's nearest point on the link (the thesis's "floating point",
generalised to the real link shapes and every obstacle type), and
``d rho / d q = n . (J_v(p_arm) - J_v(p_other))`` with ``n`` the unit vector from the other
shape's nearest point to the arm's. ``U`` is C1 at ``d0``. At contact (``rho <= rho_min``) the
value is capped at that of ``rho_min`` and the gradient keeps pushing out, so a descent that is
handed a touching configuration can leave it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..collision.model import CollisionModel
from . import _kernels
from .base import FieldState, FieldTerm


@dataclass(frozen=True, eq=False)
class Repulsion(FieldTerm):
    """Repulsion of every pair of a collision model.

    Attributes:
        delta_obstacle: gain of arm-obstacle pairs [U m^2].
        d0_obstacle: cutoff of arm-obstacle pairs [m].
        delta_self: gain of self pairs [U m^2].
        d0_self: cutoff of self pairs [m] (0 disables self repulsion).
        rho_min: distance below which the value is capped [m].
    """

    delta_obstacle: float = 1.0
    d0_obstacle: float = 0.08
    delta_self: float = 1.0
    d0_self: float = 0.0
    rho_min: float = 1e-4
    name: str = "repulsive"

    def cutoff_for_pairs(self, collision: CollisionModel) -> np.ndarray:
        return np.array([self.d0_self if p.kind == "self" else self.d0_obstacle for p in collision.pairs])

    def evaluate(self, state: FieldState, gradient: bool = True) -> float:
        k = state.active
        if len(k) == 0:
            return 0.0
        if state.compiled:
            dist = state.distance
            normals = state._no_normals(len(k))
            if gradient and float(dist.min()) <= 1e-9:  # touching: Coal's normal, not the witness points
                normals = np.zeros((len(k), 3))
                for i in np.flatnonzero(dist <= 1e-9).tolist():
                    normals[i] = _normal(state, int(k[i]))
            value = _kernels.repulse(dist, state.point_arm, state.point_other, state._arm_joint[k], state._other_joint[k],
                                     state._is_self[k], normals, self.d0_obstacle, self.d0_self, self.delta_obstacle,
                                     self.delta_self, self.rho_min, gradient, state._wrench)
            if gradient:
                state._has_wrench = True
            return float(value)
        other = state._other_joint[k]
        is_self = state._is_self[k]
        any_self = bool(is_self.any())
        if any_self:
            d0 = np.where(is_self, self.d0_self, self.d0_obstacle)
            delta = np.where(is_self, self.delta_self, self.delta_obstacle)
        else:
            d0, delta = self.d0_obstacle, self.delta_obstacle
        dist = state.distance
        rho = np.maximum(dist, self.rho_min)
        inv = 1.0 / rho - 1.0 / d0
        value = float((0.5 * delta * inv * inv).sum())
        if gradient:
            diff = state.point_arm - state.point_other
            norm = np.sqrt((diff * diff).sum(axis=1))
            n = diff / np.where(norm > 0, norm, 1.0)[:, None]
            # touching or penetrating: the witness points say nothing; use Coal's normal
            contact = dist <= 1e-9
            if contact.any():
                n[contact] = [_normal(state, int(i)) for i in k[contact]]
            coef = -delta * inv / (rho * rho)  # dU / d rho
            g = coef[:, None] * n
            state.add_point_gradients(state._arm_joint[k], state.point_arm, g)
            if any_self:
                state.add_point_gradients(other[is_self], state.point_other[is_self], -g[is_self])
        return value


def _normal(state: FieldState, pair: int) -> np.ndarray:
    """Coal's contact normal of a pair, oriented from the other shape to the arm."""
    n = np.asarray(state._results[pair].normal, dtype=float)
    if not (np.all(np.isfinite(n)) and np.linalg.norm(n) > 0.5):  # Coal's NaN normal: a defined one
        from ..collision.model import defined_witness

        cp = state.geom_model.collisionPairs[pair]
        n = defined_witness(state.geom_model, state.geom_data, cp.first, cp.second)[3]
    return -n
