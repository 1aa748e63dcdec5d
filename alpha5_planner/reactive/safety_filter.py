"""The least-distance safety filter: linear constraints on the joint velocity and the command nearest the wish.

Pure numerics (no scene, no I/O): :class:`Constraints` (hard rows ``G qd <= h``, soft rows with
slack, the boxes), :func:`least_distance` (Lawson & Hanson's LDP through NNLS) and
:func:`safety_filter` (wish -> :class:`FilterResult`: the command, or a hold). The controller
(:mod:`.controller`) builds the rows from distances and point Jacobians (:func:`point_jacobians`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import params as P


def bounding_radius(ob) -> float:
    """Radius of a sphere about the obstacle's origin that holds its shape [m] (its swept capsule's radius)."""
    g = ob.geometry
    if ob.kind == "sphere":
        return float(g.radius)
    if ob.kind == "point":
        return 1e-3
    g.computeLocalAABB()
    return float(g.aabb_radius)


def point_jacobians(kin, joints: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(m, 3, 4) linear-velocity Jacobians of world points fixed on the bodies of ``joints``."""
    import pinocchio as pin

    out = np.empty((len(joints), 3, P.NQ))
    for j in np.unique(joints):
        J = pin.getJointJacobian(kin.model, kin.data, int(j), pin.LOCAL_WORLD_ALIGNED)
        sel = joints == j
        r = points[sel] - kin.data.oMi[int(j)].translation
        # v_p = v_o + w x r, column by column: J_v - r x J_w
        out[sel] = J[None, :3, :] - np.cross(r[:, None, :], J[3:].T[None, :, :]).transpose(0, 2, 1)
    return out


def escape_candidates(v_lim: np.ndarray) -> np.ndarray:
    """The escape check's fixed candidate velocities [rad/s]: rest, each joint alone at +-``v_lim``, every corner."""
    base = [np.zeros(P.NQ)]
    for j in range(P.NQ):
        for sgn in (1.0, -1.0):
            e = np.zeros(P.NQ)
            e[j] = sgn * v_lim[j]
            base.append(e)
    for corner in np.ndindex(*(2,) * P.NQ):
        base.append((2 * np.array(corner) - 1.0) * v_lim)
    return np.array(base)


@dataclass(frozen=True)
class Constraints:
    """The linear constraints of one tick: ``G qd >= h`` (hard clearance rows), the soft rows and the boxes.

    Attributes:
        G: (m, 4) hard clearance rows, ``horizon * n . J_p`` [m s/rad].
        h: (m,) right-hand sides, ``margin - d + horizon * n . v_o`` [m].
        pairs: (m,) index of each row's pair in the collision model.
        distance: (m,) the pairs' distances [m].
        lo, hi: (4,) the speed/limit box [rad/s]; acc_lo, acc_hi: (4,) the acceleration box [rad/s].
        G_soft: (s, 4) anticipation rows, ``tau * n_s . J_p`` for an obstacle's swept volume
            (its path over the lookahead), ``tau`` = when it gets there [m s/rad].
        h_soft: (s,) their right-hand sides, ``margin - d_s`` [m] (``d_s``: distance to the sweep).
        tau_soft: (s,) each soft row's time to arrival [s].
    """

    G: np.ndarray
    h: np.ndarray
    pairs: np.ndarray
    distance: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    acc_lo: np.ndarray
    acc_hi: np.ndarray
    G_soft: np.ndarray = field(default_factory=lambda: np.zeros((0, P.NQ)))
    h_soft: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tau_soft: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def predicted(self, qd) -> np.ndarray:
        """Predicted clearance minus the margin per hard row [m] (>= 0: the row holds)."""
        return self.G @ np.asarray(qd, dtype=float) - self.h

    def predicted_soft(self, qd) -> np.ndarray:
        """Predicted clearance to the swept volumes minus the margin per soft row [m]."""
        return self.G_soft @ np.asarray(qd, dtype=float) - self.h_soft


def least_distance(qd_des: np.ndarray, G: np.ndarray, h: np.ndarray, tol: float = 1e-9) -> np.ndarray | None:
    """The point nearest ``qd_des`` with ``G qd >= h``, or None if there is none.

    Lawson & Hanson's least-distance programming through NNLS: exact, no iterations to tune.
    """
    from scipy.optimize import nnls

    rhs = h - G @ qd_des  # constraints on z = qd - qd_des: G z >= rhs
    norms = np.linalg.norm(G, axis=1)
    zero = norms < 1e-12
    if np.any(rhs[zero] > tol):
        return None
    G, rhs, norms = G[~zero], rhs[~zero], norms[~zero]
    if not len(rhs) or np.all(rhs <= 0):
        return qd_des.copy()
    G, rhs = G / norms[:, None], rhs / norms
    n = G.shape[1]
    E = np.vstack([G.T, rhs[None, :]])
    f = np.zeros(n + 1)
    f[n] = 1.0
    u, _ = nnls(E, f, maxiter=50 * E.shape[1])
    r = E @ u - f
    if np.linalg.norm(r) < 1e-10 or r[n] > -1e-12:
        return None
    z = -r[:n] / r[n]
    if np.any(G @ z < rhs - 1e-7):
        return None
    return qd_des + z


@dataclass(frozen=True)
class FilterResult:
    """The safety filter's decision.

    Attributes:
        qd: the command [rad/s] (zeros when holding).
        hold: no feasible command keeps every hard prediction above the margin.
        relaxed: feasible only without the acceleration box.
        limited: a clearance row (hard or soft) is active (the filter, not the field, set the command).
        predicted_min: smallest hard predicted clearance minus margin under ``qd`` [m] (inf: no rows).
        soft_violation: how far the soft rows (anticipation) are violated under ``qd`` [m] (0: all hold).
    """

    qd: np.ndarray
    hold: bool
    relaxed: bool
    limited: bool
    predicted_min: float
    soft_violation: float = 0.0


def safety_filter(qd_des: np.ndarray, c: Constraints, soft_weight: float = 1e6, metric: np.ndarray | None = None) -> FilterResult:
    """Nearest command to ``qd_des`` inside the constraints; hold if there is none (module docstring).

    ``metric``: (4, 4) symmetric positive definite ``W``: "nearest" is then in
    ``(qd - qd_des)^T W (qd - qd_des)`` instead of the joint-space distance (teleoperation: ``W =
    J^T J + mu I``, the jaw tip's velocity error first); the problem is solved as the same
    least-distance problem in ``y = L qd`` (``W = L^T L``).

    Each soft row has its own slack ``s_i >= 0`` [m] (``G_soft qd + s >= h_soft``) and the objective
    is ``|qd - qd_des|^2 + soft_weight |s|^2``: still one least-distance problem (in
    ``(qd, sqrt(w) s)``), always feasible when the hard rows are, so anticipation never causes a
    hold, and a row the arm cannot satisfy (a point it cannot move sideways) does not release the
    others.
    """
    n = P.NQ
    ns = len(c.h_soft)
    dim = n + ns
    eye = np.eye(n, dim)
    rw = 1.0 / math.sqrt(soft_weight)
    hard = np.hstack([c.G, np.zeros((len(c.h), ns))])
    rows = [hard]
    rhs = [c.h]
    if ns:
        rows += [np.hstack([c.G_soft, rw * np.eye(ns)]), np.hstack([np.zeros((ns, n)), np.eye(ns)])]
        rhs += [c.h_soft, np.zeros(ns)]
    if metric is not None:
        L = np.linalg.cholesky(np.asarray(metric, dtype=float)).T  # W = L^T L
        L_inv = np.linalg.inv(L)
    for relaxed, (lo, hi) in ((False, (np.maximum(c.lo, c.acc_lo), np.minimum(c.hi, c.acc_hi))), (True, (c.lo, c.hi))):
        if np.any(lo > hi + 1e-12):
            continue
        G = np.vstack([*rows, eye, -eye])
        h = np.concatenate([*rhs, lo, -hi])
        # relaxed: the arm cannot follow the field's wish inside its acceleration any more; the
        # command nearest to its present velocity (the middle of the acceleration box) changes least
        target = (c.acc_lo + c.acc_hi) / 2 if relaxed else qd_des
        x0 = np.concatenate([np.clip(target, lo, hi), np.zeros(dim - n)])
        if metric is None:
            x = least_distance(x0, G, h)
        else:  # the same problem in y = L qd (the slacks unchanged)
            x0[:n] = L @ (target if not relaxed else x0[:n])
            G = G.copy()
            G[:, :n] = G[:, :n] @ L_inv
            x = least_distance(x0, G, h)
            if x is not None:
                x[:n] = L_inv @ x[:n]
        if x is not None:
            qd = np.clip(x[:n], lo, hi)
            pred = c.predicted(qd)
            soft = c.predicted_soft(qd)
            viol = float(max(0.0, -soft.min())) if ns else 0.0
            active = (len(pred) and pred.min() < 1e-6) or (ns and soft.min() < 1e-6)
            limited = bool(active and np.linalg.norm(qd - np.clip(qd_des, lo, hi)) > 1e-6)
            return FilterResult(qd, False, relaxed, limited, float(pred.min()) if len(pred) else math.inf, viol)
    pred = c.predicted(np.zeros(n))
    return FilterResult(np.zeros(n), True, True, True, float(pred.min()) if len(pred) else math.inf)
