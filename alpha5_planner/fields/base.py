"""The field's view of one configuration, and the base class of field terms.

:class:`FieldState` owns freshness (the pink habit): :meth:`FieldState.update` runs forward
kinematics, the joint Jacobians, the geometry placements and the distances of every pair that can
be inside a repulsive cutoff, once per ``q``. Terms read from it.

Gradients are assembled as *wrenches on bodies*. A force ``f`` applied at world point ``p`` of the
body of joint ``j`` is the wrench ``[f; p x f]`` (moments about the world origin); the generalised
force is ``J_world^T w`` with the columns of the joints that move that body. Terms only add
wrenches (and joint-space gradients); :meth:`FieldState.joint_gradient` does one small product at
the end. This is exact: ``d/dq (g . x(q)) = J_v(x)^T g`` and ``J_v(p) = J_v(O) - [p]_x J_w`` in the
WORLD convention, so ``J_v(p)^T g = J^T [g; p x g]``.

Pair pruning: a pair whose last computed distance was ``d`` cannot be closer than
``d - L * sum|q - q_last|`` now (``L`` = :data:`~alpha5_planner.collision.REACH_BOUND`, twice that
for self pairs, whose two points both move). Pairs that cannot be inside their cutoff are not
recomputed: the field is the same as if they had been, to the last bit, because their term is zero.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..collision import REACH_BOUND, CollisionModel


class FieldState:
    """Kinematics and pair distances of one configuration, shared by all terms of a field.

    Args:
        collision: the collision model (its Pinocchio ``data`` is used for kinematics too).
        cutoffs: (P,) per-pair distance within which the pair must be known exactly [m]
            (the repulsive cutoff of the pair; ``-inf`` for pairs no term uses).
        exact: recompute every pair at every update (no pruning).
    """

    def __init__(self, collision: CollisionModel, cutoffs: np.ndarray, exact: bool = False):
        self.collision = collision
        self.model = collision.model
        self.data = collision.data
        self.geom_model = collision.geom_model
        self.geom_data = collision.geom_data
        self.nq = self.model.nq
        pairs = collision.pairs
        self.n_pairs = len(pairs)
        self.cutoffs = np.asarray(cutoffs, dtype=float)
        self.exact = exact
        self._lipschitz = np.array([REACH_BOUND * (2.0 if p.kind == "self" else 1.0) for p in pairs])
        self._arm_joint = np.array([p.arm_joint for p in pairs], dtype=int)
        self._other_joint = np.array([p.other_joint for p in pairs], dtype=int)
        self._results = collision._results
        self._compute = pin.computeDistance
        self._bound = np.full(self.n_pairs, -np.inf)  # lower bounds on the distances
        self._q_bound = None
        self._scene_version = None
        self.q = None
        # per-update outputs
        self.active = np.zeros(0, dtype=int)  # pairs inside their cutoff
        self.distance = np.zeros(0)
        self.point_arm = np.zeros((0, 3))
        self.point_other = np.zeros((0, 3))
        self.computed = 0  # pairs computed at the last update
        # wrench accumulator: one row per joint (row 0 = the world)
        self._wrench = np.zeros((self.model.njoints, 6))
        self._grad_q = np.zeros(self.nq)

    # -- update --------------------------------------------------------------------------------
    def update(self, q: np.ndarray) -> "FieldState":
        q = np.asarray(q, dtype=float)
        model, data = self.model, self.data
        col = self.collision
        col.sync()
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        if self.n_pairs:
            pin.updateGeometryPlacements(model, data, self.geom_model, self.geom_data)
            if self.exact or self._q_bound is None or self._scene_version != col._scene_version:
                candidates = np.arange(self.n_pairs)
            else:
                travel = float(np.abs(q - self._q_bound).sum())
                candidates = np.flatnonzero(self._bound - self._lipschitz * travel <= self.cutoffs)
            n = len(candidates)
            d = np.empty(n)
            p1 = np.empty((n, 3))
            p2 = np.empty((n, 3))
            compute, gm, gd, results = self._compute, self.geom_model, self.geom_data, self._results
            for i, k in enumerate(candidates):
                compute(gm, gd, int(k))
                r = results[k]
                d[i] = r.min_distance
                p1[i] = r.getNearestPoint1()
                p2[i] = r.getNearestPoint2()
            if n == self.n_pairs or self._q_bound is None or self._scene_version != col._scene_version:
                # fresh bounds for every pair
                self._bound = np.full(self.n_pairs, np.inf)
                self._bound[candidates] = d
                self._q_bound = q.copy()
                self._scene_version = col._scene_version
            else:
                # shift the bounds of the pairs not recomputed to the new reference configuration
                travel = float(np.abs(q - self._q_bound).sum())
                self._bound -= self._lipschitz * travel
                self._bound[candidates] = d
                self._q_bound = q.copy()
            inside = d <= self.cutoffs[candidates]
            self.active = candidates[inside]
            self.distance = d[inside]
            self.point_arm = p1[inside]
            self.point_other = p2[inside]
            self.computed = n
            self._all_d = (candidates, d)
        self.q = q.copy()
        return self

    @property
    def min_distance_lower_bound(self) -> float:
        """A lower bound on the smallest distance of every pair at ``q`` (exact where computed)."""
        return float(self._bound.min()) if self.n_pairs else float("inf")

    def min_distance(self) -> float:
        """The smallest distance over the pairs computed at the last update (others are farther)."""
        if not self.n_pairs:
            return float("inf")
        return float(self._bound.min())

    # -- accessors --------------------------------------------------------------------------
    def frame_position(self, frame_id: int) -> np.ndarray:
        return self.data.oMf[frame_id].translation

    def frame_joint(self, frame_id: int) -> int:
        return self.model.frames[frame_id].parentJoint

    # -- gradient assembly -----------------------------------------------------------------
    def reset_gradient(self) -> None:
        self._wrench[:] = 0.0
        self._grad_q[:] = 0.0

    def add_point_gradients(self, joints: np.ndarray, points: np.ndarray, grads: np.ndarray) -> None:
        """Add ``dU/dx`` (rows of ``grads``) at world ``points`` fixed on the bodies of ``joints``."""
        if len(joints) == 0:
            return
        moments = np.cross(points, grads)
        np.add.at(self._wrench, joints, np.hstack([grads, moments]))

    def add_joint_gradient(self, g: np.ndarray) -> None:
        self._grad_q += g

    def joint_gradient(self) -> np.ndarray:
        """The assembled ``dU/dq`` (4,)."""
        # column i of J moves every body from joint i+1 on: sum the wrenches of those bodies
        S = np.cumsum(self._wrench[::-1], axis=0)[::-1]  # S[j] = sum of wrenches of joints >= j
        J = self.data.J  # 6 x nv, WORLD convention
        return self._grad_q + np.einsum("ri,ir->i", J, S[1 : self.nq + 1])


class FieldTerm:
    """A term of a potential field. Subclasses implement :meth:`evaluate`.

    ``evaluate(state, gradient=True)`` returns the term's value and, when asked, adds its gradient
    into ``state`` (wrenches or joint-space) — it never returns a gradient of its own, so terms
    compose without allocating.
    """

    name: str = "term"

    def cutoff_for_pairs(self, collision: CollisionModel) -> np.ndarray | None:
        """Per-pair distances this term needs computed exactly (None: it uses no pairs)."""
        return None

    def evaluate(self, state: FieldState, gradient: bool = True) -> float:  # pragma: no cover - abstract
        raise NotImplementedError
