"""How fast a joint motion can move the arm's shapes: the lever bounds of conservative advancement.

A rotation of joint ``j`` at unit rate moves a point at the speed of its distance from joint
``j``'s **axis**. So over a joint step ``dq`` no point of a shape moves more than
``sum_j |dq_j| R_j``, with ``R_j`` a bound on the shape's distance from axis ``j`` while the step is
taken. Two bounds are kept (all in metres, per shape and joint):

- :attr:`LeverModel.constant` (``n_shapes, nq``): over the whole joint range. For the shape's own
  joint it is exact (the shape is rigid in that joint's frame: the farthest of its extreme points
  from the axis, plus its radius); for an earlier joint ``j`` it is the distance of joint
  ``j + 1``'s origin from axis ``j`` (fixed in joint ``j``'s frame) plus a bound on the shape's
  distance from that origin (the chain of joint origins, triangle inequality). The wrist, which
  rolls about the forearm, is the case this matters for: its lever is the jaws' 2 cm from the
  roll axis, not their 23 cm from the wrist origin.
- :meth:`LeverModel.segment_levers`, along a straight joint segment ``q_a -> q_b``: the exact
  distance at both ends (forward kinematics) grown by how far the joints after ``j`` can move the
  shape in joint ``j``'s frame, ``G_j = sum_{i > j} |dq_i| constant_i``:
  ``min(constant_j, A + G_j, B + G_j, (A + B + G_j) / 2)`` (the last: the point of the segment
  farthest from both ends). A base rotation of the folded arm then costs what its 15 cm of reach
  costs, not the 40 cm of the stretched arm.

Extreme points: a capsule's two end centres (radius added), a sphere's centre (radius added), a
box's eight corners; the distance from a line is convex, so a convex shape is farthest from an
axis at one of them. A shape of any other kind keeps the chain bound of the whole arm
(:data:`FALLBACK_LEVER`) for every joint up to its own.

The per-vertex forward kinematics and distances are one compiled loop when numba is installed
(``[fast]``), the same loop in Python otherwise.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

#: lever of a shape whose extent is unknown [m]: the arm's whole reach and then some
FALLBACK_LEVER = 0.46


def _axis_profile_py(path, jR, jp, parents, pts, pt_body, pt_shape, radius, shape_body, out):
    """Each shape's distance from each joint axis at each vertex: ``out[v, g, j - 1]`` [m] for the
    joints ``j <= body(g)`` (0 for later joints and for shapes on the base). Joint frames are
    ``oMi[j] = oMi[parent] * placement_j * Rz(q_j)`` (every joint revolute about its z)."""
    V = path.shape[0]
    nj = jR.shape[0]
    R = np.zeros((nj, 3, 3))
    p = np.zeros((nj, 3))
    out[:] = 0.0
    for r in range(3):
        R[0, r, r] = 1.0
    for v in range(V):
        for i in range(1, nj):
            c, s = np.cos(path[v, i - 1]), np.sin(path[v, i - 1])
            par = parents[i]
            for r in range(3):
                x = R[par, r, 0] * jR[i, 0, 0] + R[par, r, 1] * jR[i, 1, 0] + R[par, r, 2] * jR[i, 2, 0]
                y = R[par, r, 0] * jR[i, 0, 1] + R[par, r, 1] * jR[i, 1, 1] + R[par, r, 2] * jR[i, 2, 1]
                R[i, r, 2] = R[par, r, 0] * jR[i, 0, 2] + R[par, r, 1] * jR[i, 1, 2] + R[par, r, 2] * jR[i, 2, 2]
                R[i, r, 0] = c * x + s * y
                R[i, r, 1] = -s * x + c * y
                p[i, r] = R[par, r, 0] * jp[i, 0] + R[par, r, 1] * jp[i, 1] + R[par, r, 2] * jp[i, 2] + p[par, r]
        for k in range(pts.shape[0]):
            b = pt_body[k]
            if b == 0:
                continue
            g = pt_shape[k]
            w0 = R[b, 0, 0] * pts[k, 0] + R[b, 0, 1] * pts[k, 1] + R[b, 0, 2] * pts[k, 2] + p[b, 0]
            w1 = R[b, 1, 0] * pts[k, 0] + R[b, 1, 1] * pts[k, 1] + R[b, 1, 2] * pts[k, 2] + p[b, 1]
            w2 = R[b, 2, 0] * pts[k, 0] + R[b, 2, 1] * pts[k, 1] + R[b, 2, 2] * pts[k, 2] + p[b, 2]
            for j in range(1, b + 1):
                d0, d1, d2 = w0 - p[j, 0], w1 - p[j, 1], w2 - p[j, 2]
                a = d0 * R[j, 0, 2] + d1 * R[j, 1, 2] + d2 * R[j, 2, 2]
                e0, e1, e2 = d0 - a * R[j, 0, 2], d1 - a * R[j, 1, 2], d2 - a * R[j, 2, 2]  # off the axis
                dist = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + radius[g]
                if dist > out[v, g, j - 1]:
                    out[v, g, j - 1] = dist
    return out


def _pair_rates_py(D, path, C, body, serial, pair_a, pair_b, rates):
    """``rates[s, k]`` [m per unit of the segment parameter]: how fast pair ``k``'s distance can
    change along segment ``s`` of ``path``, from the per-vertex axis distances ``D`` (V, G, nq), the
    constant levers ``C`` (G, nq) and each shape's body ``body`` (G,) (0: the base or the world).

    On a serial chain (``serial``) the distance of two shapes depends only on the joints between
    their bodies: the joints up to the lower body move both rigidly. The pair's rate is then the
    levers of the shape on the higher body summed over the joints after the lower body (for an
    obstacle, on body 0, every joint of the arm shape; for two shapes on one body, nothing).
    Otherwise the two shapes' levers over all joints are added."""
    S = path.shape[0] - 1
    nq = path.shape[1]
    G = C.shape[0]
    lev = np.zeros((G, nq))
    dq = np.zeros((nq,))
    for s in range(S):
        for i in range(nq):
            dq[i] = abs(path[s + 1, i] - path[s, i])
        for g in range(G):
            grow = 0.0  # sum over i > j of dq_i C[g, i], built from the last joint down
            for j in range(nq - 1, -1, -1):
                a, b = D[s, g, j], D[s + 1, g, j]
                r = C[g, j]
                m = (a if a < b else b) + grow
                if m < r:
                    r = m
                m = (a + b + grow) / 2.0
                if m < r:
                    r = m
                lev[g, j] = dq[j] * r
                grow += dq[j] * C[g, j]
        for k in range(pair_a.shape[0]):
            a, b = pair_a[k], pair_b[k]
            v = 0.0
            if serial:
                hi, lo = (a, body[b]) if body[a] >= body[b] else (b, body[a])
                for j in range(lo, nq):  # joint j + 1 > lo: the joints after the lower body
                    v += lev[hi, j]
            else:
                for j in range(nq):
                    v += lev[a, j] + lev[b, j]
            rates[s, k] = v
    return rates


try:
    from numba import njit

    _axis_profile = njit(cache=True, nogil=True)(_axis_profile_py)
    _pair_rates = njit(cache=True, nogil=True)(_pair_rates_py)
except ImportError:  # pragma: no cover - exercised where numba is absent
    _axis_profile = _axis_profile_py
    _pair_rates = _pair_rates_py


def _extreme_points(shape):
    """(points (n, 3) in the shape's frame, radius) whose balls hold the convex ``shape``, or None
    for a shape of another kind."""
    if isinstance(shape, coal.Capsule):
        h = float(shape.halfLength)
        return np.array([[0.0, 0.0, -h], [0.0, 0.0, h]]), float(shape.radius)
    if isinstance(shape, coal.Cylinder):  # each end disc lies in the ball of its centre
        h = float(shape.halfLength)
        return np.array([[0.0, 0.0, -h], [0.0, 0.0, h]]), float(shape.radius)
    if isinstance(shape, coal.Sphere):
        return np.zeros((1, 3)), float(shape.radius)
    if isinstance(shape, coal.Box):
        h = np.asarray(shape.halfSide, dtype=float)
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h, 0.0
    return None


class LeverModel:
    """Lever bounds of the first ``n_shapes`` shapes of ``geom_model`` on ``model`` (see the module).

    Shapes are the arm's (the obstacles are fixed in the world and move with no joint).
    """

    def __init__(self, model: pin.Model, geom_model: pin.GeometryModel, n_shapes: int):
        self.nq = model.nq
        self.n_shapes = n_shapes
        nj = model.njoints
        self.exact = all(model.joints[i].shortname() == "JointModelRZ" for i in range(1, nj)) and model.nq == nj - 1
        self._jR = np.array([np.asarray(model.jointPlacements[i].rotation) for i in range(nj)])
        self._jp = np.array([np.asarray(model.jointPlacements[i].translation) for i in range(nj)])
        self._parents = np.array([max(int(model.parents[i]), 0) for i in range(nj)], dtype=np.int64)
        #: every joint's parent is the joint before it (the arm: base, shoulder, elbow, wrist), so
        #: a body's joints are the ones numbered up to it
        self.serial = all(int(model.parents[i]) == i - 1 for i in range(1, nj)) and model.nq == nj - 1
        pts, pt_body, pt_shape = [], [], []
        self._radius = np.zeros(n_shapes)
        self._body = np.zeros(n_shapes, dtype=np.int64)
        known = np.ones(n_shapes, dtype=bool)
        for g in range(n_shapes):
            obj = geom_model.geometryObjects[g]
            b = int(obj.parentJoint)
            self._body[g] = b
            local = _extreme_points(obj.geometry)
            if local is None:
                known[g] = False
                continue
            P, r = local
            self._radius[g] = r
            for x in P:
                pts.append(obj.placement.rotation @ x + obj.placement.translation)
                pt_body.append(b)
                pt_shape.append(g)
        self._pts = np.array(pts, dtype=float).reshape(-1, 3)
        self._pt_body = np.array(pt_body, dtype=np.int64)
        self._pt_shape = np.array(pt_shape, dtype=np.int64)
        self._known = known
        self.constant = self._constant(model)

    def _constant(self, model: pin.Model) -> np.ndarray:
        """(n_shapes, nq) bounds over the whole joint range [m] (see the module)."""
        nq, nj = self.nq, model.njoints
        out = np.zeros((self.n_shapes, nq))
        # rigid offsets along the chain: |o_{i+1} - o_i| and o_{i+1}'s distance from axis i
        hop = np.zeros(nj + 1)
        perp = np.zeros(nj + 1)
        for i in range(1, nj - 1):
            t = self._jp[i + 1]
            hop[i] = float(np.linalg.norm(t))
            perp[i] = float(np.hypot(t[0], t[1])) if self.exact else hop[i]
        for g in range(self.n_shapes):
            b = int(self._body[g])
            if b == 0:
                continue
            if not self._known[g]:
                out[g, :b] = FALLBACK_LEVER
                continue
            mine = self._pt_shape == g
            P = self._pts[mine]
            r = self._radius[g]
            reach = float(np.linalg.norm(P, axis=1).max()) + r  # from its body's origin
            for j in range(1, b + 1):
                if j == b:  # rigid in joint j's frame: exact
                    out[g, j - 1] = (float(np.hypot(P[:, 0], P[:, 1]).max()) + r) if self.exact else reach
                else:
                    out[g, j - 1] = perp[j] + float(hop[j + 1 : b].sum()) + reach
        return out

    def profile(self, path) -> np.ndarray:
        """(V, n_shapes, nq) each shape's exact distance from each joint's axis at each vertex [m]."""
        path = np.ascontiguousarray(path, dtype=float)
        out = np.zeros((len(path), self.n_shapes, self.nq))
        if not self.exact:
            out[:] = self.constant
            return out
        _axis_profile(path, self._jR, self._jp, self._parents, self._pts, self._pt_body, self._pt_shape,
                      self._radius, self._body, out)
        out[:, ~self._known, :] = self.constant[~self._known]
        return out

    def segment_levers(self, path) -> np.ndarray:
        """(S, n_shapes, nq) bounds on each shape's distance from each joint axis along each segment
        of the polyline ``path`` (S = V - 1) [m], never above :attr:`constant`."""
        path = np.asarray(path, dtype=float)
        D = self.profile(path)
        absdq = np.abs(np.diff(path, axis=0))  # (S, nq)
        C = self.constant[None, :, :]
        contrib = absdq[:, None, :] * C  # how far joint i can move the shape, per segment
        # G[..., j] = sum over i > j of contrib[..., i]
        G = np.cumsum(contrib[:, :, ::-1], axis=2)[:, :, ::-1] - contrib
        A, B = D[:-1], D[1:]
        return np.minimum(np.minimum(C, np.minimum(A, B) + G), (A + B + G) / 2)

    def pair_rates(self, path, pair_a: np.ndarray, pair_b: np.ndarray) -> np.ndarray:
        """(S, P) for each segment of ``path`` and each pair of shapes (``pair_a[k]``, ``pair_b[k]``;
        an obstacle is a shape on body 0 with no levers): a bound on how fast the pair's distance
        changes per unit of the segment parameter [m]. On a serial chain, ``sum_j |dq_j| R_j(h)``
        over the joints ``j`` after the lower body of the two, ``h`` the shape on the higher body
        (the joints before move both shapes rigidly); otherwise ``sum_j |dq_j| (R_j(a) + R_j(b))``;
        ``R_j`` the bounds of :meth:`segment_levers`."""
        path = np.ascontiguousarray(path, dtype=float)
        D = self.profile(path)
        rates = np.empty((max(len(path) - 1, 0), len(pair_a)))
        _pair_rates(D, path, self.constant, self._body, self.serial, np.asarray(pair_a, dtype=np.int64),
                    np.asarray(pair_b, dtype=np.int64), rates)
        return rates

    def pair_constant(self, pair_a: np.ndarray, pair_b: np.ndarray) -> np.ndarray:
        """(P, nq) the pairs' lever bounds over the whole joint range [m/rad], per joint: the
        constant levers of the shape on the higher body at the joints after the lower body on a
        serial chain (as :meth:`pair_rates`), both shapes' levers added otherwise."""
        a = np.asarray(pair_a, dtype=np.int64).reshape(-1)
        b = np.asarray(pair_b, dtype=np.int64).reshape(-1)
        C = self.constant
        if not self.serial:
            return C[a] + C[b]
        ba, bb = self._body[a], self._body[b]
        hi = np.where(ba >= bb, a, b)
        lo = np.minimum(ba, bb)
        return np.where(np.arange(self.nq)[None, :] >= lo[:, None], C[hi], 0.0)
