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

from ..collision.model import CollisionModel
from . import _kernels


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
        # an own GeometryData: this state switches pairs on and off, the collision model never sees it
        self.geom_data = pin.GeometryData(collision.geom_model)
        for req in self.geom_data.distanceRequests:
            req.enable_signed_distance = True
        self.nq = self.model.nq
        pairs = collision.pairs
        self.n_pairs = len(pairs)
        self.cutoffs = np.asarray(cutoffs, dtype=float)
        self.exact = exact
        self._lever = collision.lever_bounds()  # (P, nq) [m/rad]
        self._lever_max = self._lever.max(axis=0) if self.n_pairs else np.zeros(self.nq)
        self._arm_joint = np.array([p.arm_joint for p in pairs], dtype=int)
        self._other_joint = np.array([p.other_joint for p in pairs], dtype=int)
        self._is_self = np.array([p.kind == "self" for p in pairs], dtype=bool)
        self._normals0 = np.zeros((self.n_pairs, 3))
        self._results = list(self.geom_data.distanceResults)
        self._bound = np.full(self.n_pairs, -np.inf)  # lower bounds on the distances (none known yet)
        self._q_bound = None
        self._scene_version = None
        self._budget = 0.0
        self._n_active = 0
        self._all_true = np.ones(self.n_pairs, dtype=bool)
        self.compiled = _kernels.AVAILABLE and not exact
        self._cand_buf = np.zeros(self.n_pairs, dtype=np.int64)
        self._toggle_buf = np.zeros(self.n_pairs, dtype=np.int64)
        self._inside_buf = np.zeros(self.n_pairs, dtype=np.int64)
        self._flags = np.ones(self.n_pairs, dtype=bool)  # GeometryData starts with every pair active
        self._cut0 = np.maximum(self.cutoffs, 0.0)
        self._empty_i = np.zeros(0, dtype=int)
        self._empty_f = np.zeros(0)
        self._empty_p = np.zeros((0, 3))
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
        self._has_wrench = False

    # -- update --------------------------------------------------------------------------------
    needs_frames = True  # set False by a field whose terms read no frame placements

    def update(self, q: np.ndarray) -> "FieldState":
        q = np.asarray(q, dtype=float)
        model, data = self.model, self.data
        col = self.collision
        if col.scene.version != col._scene_version:
            col.sync()
        pin.computeJointJacobians(model, data, q)
        if self.needs_frames:
            pin.updateFramePlacements(model, data)
        self.q = q
        if not self.n_pairs:
            return self
        fresh = self.exact or self._q_bound is None or self._scene_version != col._scene_version
        if self.compiled and not fresh:
            return self._update_compiled(q)
        if fresh:
            mask = self._all_true
        else:
            dq = np.abs(q - self._q_bound)
            if float(self._lever_max @ dq) < self._budget:
                # no pair can have come within its cutoff since the bounds were set: nothing to
                # compute (and none was inside one: a budget is positive only when none is)
                self.computed = 0
                return self
            shift = self._lever @ dq
            mask = self._bound - shift <= self.cutoffs
        # only the candidate pairs are active in this state's own GeometryData
        gd = self.geom_data
        changed = np.flatnonzero(mask != self._flags).tolist()
        if changed:
            on, off = gd.activateCollisionPair, gd.deactivateCollisionPair
            for k in changed:
                (on if mask[k] else off)(k)
            self._flags = mask.copy()  # the compiled path flips flags in place
        pin.updateGeometryPlacements(model, data, self.geom_model, gd)
        pin.computeDistances(self.geom_model, gd)
        candidates = np.flatnonzero(mask)
        results = self._results
        cl = candidates.tolist()
        d = np.array([results[k].min_distance for k in cl])
        if fresh:
            self._bound = np.full(self.n_pairs, np.inf)
            self._scene_version = col._scene_version
        else:  # shift the bounds of the pairs not recomputed to the new reference configuration
            self._bound = self._bound - shift
        self._bound[candidates] = d
        self._q_bound = q.copy()
        # margin left before any pair could come within its cutoff (or touch, if it has none)
        slack = float((self._bound - self._cut0).min())
        self._budget = slack if slack > 0.0 else 0.0
        inside = d <= self.cutoffs[candidates]
        active = candidates[inside]
        self.active = active
        self.distance = d[inside]
        if len(active):
            al = active.tolist()
            self.point_arm = np.array([results[k].getNearestPoint1() for k in al])
            self.point_other = np.array([results[k].getNearestPoint2() for k in al])
            if not (np.isfinite(self.point_arm).all() and np.isfinite(self.point_other).all()):
                self._define_points()  # NaN from the geometry library never reaches a field
        else:
            self.point_arm = self.point_other = self._empty_p
        self._n_active = len(active)
        self.computed = len(cl)
        return self

    def _update_compiled(self, q: np.ndarray) -> "FieldState":
        """The same update as the numpy path, its bookkeeping in two compiled loops."""
        n, t = _kernels.candidates(q, self._q_bound, self._lever, self._lever_max, self._bound, self.cutoffs,
                                   self._budget, self._flags, self._cand_buf, self._toggle_buf)
        if n < 0:  # within the budget: nothing to compute, none inside a cutoff
            self.computed = 0
            return self
        gd, results = self.geom_data, self._results
        if t:
            flags = self._flags
            for k in self._toggle_buf[:t].tolist():
                if flags[k]:
                    gd.activateCollisionPair(k)
                else:
                    gd.deactivateCollisionPair(k)
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, gd)
        pin.computeDistances(self.geom_model, gd)
        cl = self._cand_buf[:n].tolist()
        d = np.array([results[k].min_distance for k in cl])
        budget, m = _kernels.settle(q, self._q_bound, self._lever, self._bound, self._cut0, self.cutoffs,
                                    self._cand_buf, n, d, self._inside_buf)
        self._budget = budget
        if m:
            inside = self._inside_buf[:m]
            active = self._cand_buf[:n][inside]
            self.active = active
            self.distance = d[inside]
            al = active.tolist()
            self.point_arm = np.array([results[k].getNearestPoint1() for k in al])
            self.point_other = np.array([results[k].getNearestPoint2() for k in al])
            if not (np.isfinite(self.point_arm).all() and np.isfinite(self.point_other).all()):
                self._define_points()  # NaN from the geometry library never reaches a field
        elif self._n_active:
            self._clear_active()
        self._n_active = m
        self.computed = n
        return self

    def _define_points(self) -> None:
        """Coal's NaN witness points of the active pairs replaced by defined ones
        (:func:`alpha5_planner.collision.defined_witness`)."""
        from ..collision.model import defined_witness

        pairs = self.geom_model.collisionPairs
        for i, k in enumerate(self.active.tolist()):
            if not (np.isfinite(self.point_arm[i]).all() and np.isfinite(self.point_other[i]).all()):
                cp = pairs[k]
                _, self.point_arm[i], self.point_other[i], _ = defined_witness(self.geom_model, self.geom_data, cp.first, cp.second)

    def _clear_active(self) -> None:
        self.active = self._empty_i
        self.distance = self._empty_f
        self.point_arm = self._empty_p
        self.point_other = self._empty_p
        self._n_active = 0

    def bounds(self) -> np.ndarray:
        """(P,) lower bounds on every pair's distance at the last updated q (exact where computed; -inf before any update)."""
        if self._q_bound is None:
            return self._bound.copy()  # -inf: nothing known yet
        if self.compiled:
            return _kernels.shifted_bounds(self._bound, self._lever, self.q, self._q_bound, np.empty(self.n_pairs))
        return self._bound - self._lever @ np.abs(self.q - self._q_bound)

    def min_distance(self) -> float:
        """A lower bound on the smallest pair distance at the last updated q [m]."""
        return float(self.bounds().min()) if self.n_pairs else float("inf")

    def segment_certified(self, bounds_a: np.ndarray, q_a: np.ndarray, bounds_b: np.ndarray, q_b: np.ndarray) -> bool:
        """Whether the straight segment q_a -> q_b is collision-free, from pair bounds at its ends.

        A point at fraction s of the segment has pair distance >= bounds_a - s L|dq| and
        >= bounds_b - (1 - s) L|dq|; both positive for every s iff bounds_a + bounds_b > L|dq|.
        """
        if not self.n_pairs:
            return True
        q_a, q_b = np.asarray(q_a, dtype=float), np.asarray(q_b, dtype=float)
        if self.compiled:
            if _kernels.segment_certified(bounds_a, bounds_b, self._lever, q_a, q_b):
                return True
        else:
            need = self._lever @ np.abs(q_b - q_a)
            if np.all((bounds_a > 0) & (bounds_b > 0) & (bounds_a + bounds_b > need)):
                return True
        if not (np.all(bounds_a > 0) and np.all(bounds_b > 0)):
            return False
        # the whole-range levers did not certify it: the segment's own lever bounds (the rates the
        # certified advancement walks by, from the arm's configuration along this segment) are
        # tighter, and the same argument holds with them; about 20 us against a check's 400
        col = self.collision
        lm = col.lever_model()  # (its pairs are this state's: a collision model's pairs never change)
        rate = lm.pair_rates(np.array([q_a, q_b]), *col._pair_idx)[0]
        return bool(np.all(bounds_a + bounds_b > rate))

    # -- gradient assembly -----------------------------------------------------------------
    def reset_gradient(self) -> None:
        if self._has_wrench:
            self._wrench[:] = 0.0
            self._has_wrench = False
        self._grad_q = None

    def add_point_gradients(self, joints: np.ndarray, points: np.ndarray, grads: np.ndarray) -> None:
        """Add ``dU/dx`` (rows of ``grads``) at world ``points`` fixed on the bodies of ``joints``."""
        if len(joints) == 0:
            return
        px, py, pz = points[:, 0], points[:, 1], points[:, 2]
        gx, gy, gz = grads[:, 0], grads[:, 1], grads[:, 2]
        w = np.column_stack((gx, gy, gz, py * gz - pz * gy, pz * gx - px * gz, px * gy - py * gx))
        if len(joints) == 1:
            self._wrench[joints[0]] += w[0]
        else:
            np.add.at(self._wrench, joints, w)
        self._has_wrench = True

    def add_joint_gradient(self, g: np.ndarray) -> None:
        self._grad_q = g if self._grad_q is None else self._grad_q + g

    def _no_normals(self, m: int) -> np.ndarray:
        """(m, 3) zeros: the contact normals of pairs none of which is in contact."""
        return self._normals0[:m]

    def joint_gradient(self) -> np.ndarray:
        """The assembled ``dU/dq`` (4,)."""
        grad_q = self._grad_q if self._grad_q is not None else np.zeros(self.nq)
        if not self._has_wrench:
            return grad_q
        if self.compiled:
            return _kernels.joint_gradient(self._wrench, self.data.J, np.asarray(grad_q, dtype=float), np.empty(self.nq))
        # column i of J moves every body from joint i+1 on: sum the wrenches of those bodies
        S = np.cumsum(self._wrench[::-1], axis=0)[::-1]  # S[j] = sum of wrenches of joints >= j
        J = self.data.J  # 6 x nv, WORLD convention
        return grad_q + np.einsum("ri,ir->i", J, S[1 : self.nq + 1])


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

    def evaluate(self, state: FieldState, gradient: bool = True) -> float:
        raise NotImplementedError
