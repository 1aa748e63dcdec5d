"""Attractive terms: control points pulled to their goal positions, and the joints to the goal.

The thesis's field (eq. 3.1-3.2), per control point ``i`` with ``e = o_i(q) - o_i(q_goal)``::

    U_i = 1/2 gamma_i |e|^2                  if |e| <= d
    U_i = d gamma_i |e| - 1/2 gamma_i d^2    if |e| >  d      (conic: the pull is bounded)

which is C1 at ``|e| = d``. :class:`JointAttraction` is the same shape in joint space,
``e = W (q - q_goal)``: it sees every joint (the wrist moves no DH origin) and has no local
minimum in free space.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import FieldState, FieldTerm


def quadratic_conic(norm: np.ndarray, gain: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Value and ``dU/d|e|`` of the quadratic-within-d, conic-beyond profile (vectorised)."""
    quad = norm <= d
    value = np.where(quad, 0.5 * gain * norm**2, d * gain * norm - 0.5 * gain * d * d)
    slope = np.where(quad, gain * norm, d * gain)
    return value, slope


@dataclass(frozen=True, eq=False)
class PointAttraction(FieldTerm):
    """Control points (frames) pulled towards where they are at the goal configuration.

    Attributes:
        frame_ids: Pinocchio frame ids of the control points.
        joints: the joint carrying each frame.
        targets: (k, 3) their positions at the goal [m].
        gains: (k,) gamma_i [U] / [m^2] in the quadratic region.
        d: the quadratic-to-conic switch distance [m].
    """

    frame_ids: tuple[int, ...]
    joints: np.ndarray
    targets: np.ndarray
    gains: np.ndarray
    d: float
    name: str = "attractive"

    def positions(self, state: FieldState) -> np.ndarray:
        return np.array([state.data.oMf[f].translation for f in self.frame_ids])

    def evaluate(self, state: FieldState, gradient: bool = True) -> float:
        x = self.positions(state)
        e = x - self.targets
        norm = np.sqrt((e * e).sum(axis=1))
        value, slope = quadratic_conic(norm, self.gains, self.d)
        if gradient:
            unit = e / np.where(norm > 0, norm, 1.0)[:, None]
            state.add_point_gradients(self.joints, x, slope[:, None] * unit)
        return float(value.sum())


@dataclass(frozen=True, eq=False)
class JointAttraction(FieldTerm):
    """The joints pulled to the goal: quadratic-conic in ``|W (q - q_goal)|``.

    Attributes:
        q_goal: (4,) [rad].
        weights: (4,) W, per-joint weights [-].
        gain: [U] / [rad^2] in the quadratic region.
        d: the quadratic-to-conic switch [rad].
    """

    q_goal: np.ndarray
    weights: np.ndarray
    gain: float
    d: float
    name: str = "joint_attractive"

    def __post_init__(self):
        object.__setattr__(self, "_w", [float(x) for x in self.weights])
        object.__setattr__(self, "_g", [float(x) for x in self.q_goal])

    def evaluate(self, state: FieldState, gradient: bool = True) -> float:
        # four numbers: plain floats are several times faster than numpy here
        w0, w1, w2, w3 = self._w
        g0, g1, g2, g3 = self._g
        q0, q1, q2, q3 = state.q.tolist()
        e0, e1, e2, e3 = w0 * (q0 - g0), w1 * (q1 - g1), w2 * (q2 - g2), w3 * (q3 - g3)
        norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3)
        gain, d = self.gain, self.d
        if norm <= d:
            value, slope = 0.5 * gain * norm * norm, gain * norm
        else:
            value, slope = d * gain * norm - 0.5 * gain * d * d, d * gain
        if gradient and norm > 0:
            c = slope / norm
            state.add_joint_gradient(np.array((c * w0 * e0, c * w1 * e1, c * w2 * e2, c * w3 * e3)))
        return value
