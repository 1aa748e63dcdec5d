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


#: pair kinds of the second-order (grazing) bound, :func:`_graze_py`; -1: none (meshes,
#: octrees, shapes of unknown extent): the first-order bound alone. ``GRAZE_SELF``: a self pair,
#: bounded in the frame of the lower of its two bodies, where the shape on it stands still
GRAZE_NONE, GRAZE_SPHERE, GRAZE_BOX, GRAZE_CAPSULE, GRAZE_CYLINDER, GRAZE_HALFSPACE, GRAZE_SELF = -1, 0, 1, 2, 3, 4, 5
#: columns of a row of the grazing table (one row per pair): 0 kind; 1-3 the obstacle's centre
#: (a half-space: its world normal; a self pair: column 1 the sign that turns Coal's normal into
#: lower-to-higher); 4-12 its rotation (row-major; a self pair: column 4 the lower shape's
#: radius); 13-15 its sizes (a sphere's radius; a box's half sides; a capsule's or cylinder's
#: radius and half length; a half-space's offset; a self pair: the lower shape's first and last
#: extreme point and its body); 16-19 the moving shape's first and last extreme point
#: (``LeverModel`` order), its body and its radius
GRAZE_COLUMNS = 20


def _graze_py(q, dq, rate, nrm, margin, row, kin, pts, tau_end, plane, refresh):
    """The second-order bound of one pair along one straight piece of a path, from ``q``.

    For any unit vector ``n`` and convex shapes ``A`` (moving) and ``B``, their distance is at
    least ``min over A's extreme points e of (n . e - radius_A) - h_B(n)``, ``h_B`` B's support
    function (exact, from its primitive): A's distance from the half-space ``n . y <= h_B(n)``
    that holds ``B``. For an obstacle everything is in the world; for a self pair in the frame of
    the lower body, where its shape ``B`` stands still and only the joints after it move ``A``.
    ``n`` is Coal's contact normal (``nrm``, turned to point from B to A), so the bound is tight
    where Coal computed it; kept in ``plane[:3]`` (in the lower body's frame), the same plane is a
    valid bound anywhere (``refresh``: from ``plane``, with no Coal query), only looser as the arm
    moves on. Its validity does not depend on Coal's accuracy. Along the piece each extreme
    point's height ``g(t)`` above the plane, less the margin, is at least
    ``g(0) + g'(0) t - a t^2``: ``g'(0) = n . v`` (the point's velocity from forward kinematics,
    the joints after the lower body) and ``a = (sum_j |dq_j|) * rate`` over the same joints (a
    point's acceleration along a straight joint segment is at most
    ``2 (sum_j |dq_j|) (sum_j |dq_j| R_j)``, ``R_j`` its distance from axis ``j``; ``rate`` bounds
    the second sum). A pair sliding past at a constant clearance is so certified for
    ``sqrt(g / a)`` of the piece instead of the first order's ``g / rate``.

    Returns ``(t, end, g)``: certified for ``t`` more of the piece parameter, a lower bound of the
    pair's slack at the piece's end (``tau_end`` ahead; ``-inf`` if not certified that far), and
    the plane's slack here (the smallest ``g(0)``; ``plane[3]`` keeps it when Coal's normal is
    taken). ``(0, -inf, -inf)`` when the bound gives nothing (no kind, a point already within the
    margin of the plane, no motion)."""
    kind = int(row[0])
    first, last, body = int(row[16]), int(row[17]), int(row[18])
    lo = int(row[15]) if kind == 5 else 0
    if kind < 0 or last <= first or rate <= 0.0 or body <= lo:
        return 0.0, -np.inf, -np.inf
    adq1 = 0.0
    for j in range(lo, dq.shape[0]):
        adq1 += abs(dq[j])
    if adq1 <= 0.0:
        return 0.0, -np.inf, -np.inf
    # forward kinematics up to the moving shape's body (every joint revolute about its z, serial)
    R = np.zeros((body + 1, 3, 3))
    p = np.zeros((body + 1, 3))
    for r in range(3):
        R[0, r, r] = 1.0
    for i in range(1, body + 1):
        c, sn = np.cos(q[i - 1]), np.sin(q[i - 1])
        for r in range(3):
            x = R[i - 1, r, 0] * kin[i, 0] + R[i - 1, r, 1] * kin[i, 3] + R[i - 1, r, 2] * kin[i, 6]
            y = R[i - 1, r, 0] * kin[i, 1] + R[i - 1, r, 1] * kin[i, 4] + R[i - 1, r, 2] * kin[i, 7]
            R[i, r, 2] = R[i - 1, r, 0] * kin[i, 2] + R[i - 1, r, 1] * kin[i, 5] + R[i - 1, r, 2] * kin[i, 8]
            R[i, r, 0] = c * x + sn * y
            R[i, r, 1] = -sn * x + c * y
            p[i, r] = R[i - 1, r, 0] * kin[i, 9] + R[i - 1, r, 1] * kin[i, 10] + R[i - 1, r, 2] * kin[i, 11] + p[i - 1, r]
    # the unit direction (B to A), in the world
    if kind == 4:
        n0, n1, n2 = row[1], row[2], row[3]
    elif refresh:
        n0 = R[lo, 0, 0] * plane[0] + R[lo, 0, 1] * plane[1] + R[lo, 0, 2] * plane[2]
        n1 = R[lo, 1, 0] * plane[0] + R[lo, 1, 1] * plane[1] + R[lo, 1, 2] * plane[2]
        n2 = R[lo, 2, 0] * plane[0] + R[lo, 2, 1] * plane[1] + R[lo, 2, 2] * plane[2]
    else:
        sg = row[1] if kind == 5 else -1.0
        n0, n1, n2 = sg * nrm[0], sg * nrm[1], sg * nrm[2]
        nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if nn < 0.5:
            plane[3] = 0.0
            return 0.0, -np.inf, -np.inf
        n0, n1, n2 = n0 / nn, n1 / nn, n2 / nn
        for r in range(3):  # kept in the lower body's frame: R[lo]^T n
            plane[r] = R[lo, 0, r] * n0 + R[lo, 1, r] * n1 + R[lo, 2, r] * n2
    # B's support along n
    if kind == 4:
        hb = row[13]
    elif kind == 5:  # the lower shape's extreme points, placed by the same kinematics
        hb = -np.inf
        for k in range(int(row[13]), int(row[14])):
            h = 0.0
            for r in range(3):
                w = R[lo, r, 0] * pts[k, 0] + R[lo, r, 1] * pts[k, 1] + R[lo, r, 2] * pts[k, 2] + p[lo, r]
                h += (n0 if r == 0 else (n1 if r == 1 else n2)) * w
            if h > hb:
                hb = h
        if not hb > -np.inf:  # no extreme point of the lower shape: no plane to bound by
            return 0.0, -np.inf, -np.inf
        hb += row[4]
    else:
        hb = n0 * row[1] + n1 * row[2] + n2 * row[3]
        if kind == 0:
            hb += row[13]
        elif kind == 1:
            for i in range(3):
                c = n0 * row[4 + i] + n1 * row[7 + i] + n2 * row[10 + i]  # n . column i of R
                hb += row[13 + i] * abs(c)
        else:
            c = n0 * row[6] + n1 * row[9] + n2 * row[12]  # n . the axis (column 2 of R)
            hb += row[14] * abs(c)
            if kind == 2:
                hb += row[13]
            else:
                hb += row[13] * np.sqrt(max(0.0, 1.0 - c * c))
    a = adq1 * rate
    t = np.inf
    end = np.inf
    gmin = np.inf
    for k in range(first, last):
        w0 = R[body, 0, 0] * pts[k, 0] + R[body, 0, 1] * pts[k, 1] + R[body, 0, 2] * pts[k, 2] + p[body, 0]
        w1 = R[body, 1, 0] * pts[k, 0] + R[body, 1, 1] * pts[k, 1] + R[body, 1, 2] * pts[k, 2] + p[body, 1]
        w2 = R[body, 2, 0] * pts[k, 0] + R[body, 2, 1] * pts[k, 1] + R[body, 2, 2] * pts[k, 2] + p[body, 2]
        g0 = n0 * w0 + n1 * w1 + n2 * w2 - row[19] - hb - margin - 1e-9
        if g0 < gmin:
            gmin = g0
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
        for j in range(lo + 1, body + 1):  # dq_j z_j x (w - o_j), the joints after the lower body
            e0, e1, e2 = w0 - p[j, 0], w1 - p[j, 1], w2 - p[j, 2]
            z0, z1, z2 = R[j, 0, 2], R[j, 1, 2], R[j, 2, 2]
            v0 += dq[j - 1] * (z1 * e2 - z2 * e1)
            v1 += dq[j - 1] * (z2 * e0 - z0 * e2)
            v2 += dq[j - 1] * (z0 * e1 - z1 * e0)
        g1 = n0 * v0 + n1 * v1 + n2 * v2
        disc = g1 * g1 + 4.0 * a * g0
        tk = (g1 + np.sqrt(disc)) / (2.0 * a) if (g0 > 0.0 and disc > 0.0) else 0.0
        if tk < t:
            t = tk
        ek = g0 + g1 * tau_end - a * tau_end * tau_end
        if ek < end:
            end = ek
    if not refresh:
        plane[3] = gmin if gmin > 0.0 else 0.0
    if gmin <= 0.0:
        return 0.0, -np.inf, gmin
    if t < tau_end or end <= 0.0:
        end = -np.inf
    return t, end, gmin


try:
    from numba import njit

    _axis_profile = njit(cache=True, nogil=True)(_axis_profile_py)
    _pair_rates = njit(cache=True, nogil=True)(_pair_rates_py)
    _graze = njit(cache=True, nogil=True)(_graze_py)
except ImportError:  # pragma: no cover - exercised where numba is absent
    _axis_profile = _axis_profile_py
    _pair_rates = _pair_rates_py
    _graze = _graze_py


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


def _obstacle_columns(geom, M) -> np.ndarray:
    """Columns 0-15 of an obstacle's grazing rows (see :data:`GRAZE_COLUMNS`): kind -1 for a
    shape the bound does not know (meshes, octrees, ...)."""
    row = np.zeros(16)
    row[0] = GRAZE_NONE
    R, c = np.asarray(M.rotation, dtype=float), np.asarray(M.translation, dtype=float)
    row[1:4], row[4:13] = c, R.reshape(9)
    if isinstance(geom, coal.Sphere):
        row[0], row[13] = GRAZE_SPHERE, geom.radius
    elif isinstance(geom, coal.Box):
        row[0], row[13:16] = GRAZE_BOX, np.asarray(geom.halfSide, dtype=float)
    elif isinstance(geom, (coal.Capsule, coal.Cylinder)):
        row[0] = GRAZE_CAPSULE if isinstance(geom, coal.Capsule) else GRAZE_CYLINDER
        row[13], row[14] = geom.radius, geom.halfLength
    elif isinstance(geom, coal.Halfspace):
        nl = np.asarray(geom.n, dtype=float)
        nl = nl / np.linalg.norm(nl)
        nw = R @ nl
        row[0], row[1:4], row[13] = GRAZE_HALFSPACE, nw, float(geom.d) + float(nw @ c)
    return row


_LEVER_CACHE: dict = {}  # LeverModel.cached: key -> (the Pinocchio model, LeverModel)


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
        objs = geom_model.geometryObjects
        for g in range(n_shapes):
            obj = objs[g]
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
        self._all_known = bool(known.all())
        self.constant = self._constant(model)
        #: joint placements as rows (rotation row-major, translation) for :func:`_graze_py`
        self.kin = np.hstack([self._jR.reshape(nj, 9), self._jp])
        first = np.searchsorted(self._pt_shape, np.arange(n_shapes), side="left")
        last = np.searchsorted(self._pt_shape, np.arange(n_shapes), side="right")
        self._pt_range = np.stack([first, last], axis=1).astype(float)  # shapes' points are contiguous

    @classmethod
    def cached(cls, model: pin.Model, geom_model: pin.GeometryModel, n_shapes: int, n_arm: int | None = None) -> "LeverModel":
        """The lever model of these shapes, shared by every collision model with the same shapes
        (the same bodies, placements and primitives): building one costs 0.3-0.5 ms, and a
        planning query builds a collision model each time. Shapes from ``n_arm`` on that are fixed
        in the world (obstacles, never in a self pair) count by their place only: no bound reads
        their shape or pose (their levers are 0, their profile 0), so scenes with as many obstacles
        share one model."""
        key = [id(model), n_shapes, n_arm]
        objs = geom_model.geometryObjects
        for g in range(n_shapes):
            obj = objs[g]
            b = int(obj.parentJoint)
            if b == 0 and n_arm is not None and g >= n_arm:
                key.append(g)
                continue
            local = _extreme_points(obj.geometry)
            key += [g, b, type(obj.geometry).__name__, np.asarray(obj.placement.homogeneous).tobytes(),
                    None if local is None else (local[0].tobytes(), local[1])]
        key = tuple(key)
        hit = _LEVER_CACHE.get(key)
        if hit is not None and hit[0] is model:
            return hit[1]
        lm = cls(model, geom_model, n_shapes)
        _LEVER_CACHE[key] = (model, lm)
        while len(_LEVER_CACHE) > 16:
            _LEVER_CACHE.pop(next(iter(_LEVER_CACHE)))
        return lm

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
        out = np.empty((len(path), self.n_shapes, self.nq))
        if not self.exact:
            out[:] = self.constant
            return out
        _axis_profile(path, self._jR, self._jp, self._parents, self._pts, self._pt_body, self._pt_shape,
                      self._radius, self._body, out)  # sets every entry
        if not self._all_known:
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

    def graze_rows(self, shapes, others) -> np.ndarray:
        """(P, GRAZE_COLUMNS) the grazing table of the pairs of arm shape ``shapes[k]`` and
        ``others[k]``: an obstacle (its Coal shape and world ``pin.SE3``, optionally a third item
        naming it, so that its columns are worked out once), another arm shape (an int: a self
        pair; Coal's normal points from ``shapes[k]``, the pair's first, to it), or None (no
        second-order bound for that pair). Only on an exact serial chain; other shapes or chains
        get kind -1."""
        out = np.zeros((len(shapes), GRAZE_COLUMNS))
        out[:, 0] = GRAZE_NONE
        if not (self.exact and self.serial) or not len(shapes):
            return out
        shapes = np.asarray(shapes, dtype=np.int64).reshape(-1)
        columns: dict = {}  # an obstacle's columns 0-15, once per obstacle
        ob_rows, ob_keys, self_rows, self_other = [], [], [], []
        for k, ob in enumerate(others):
            if ob is None:
                continue
            if isinstance(ob, (int, np.integer)):
                self_rows.append(k)
                self_other.append(int(ob))
                continue
            key = ob[2] if len(ob) > 2 else k
            if key not in columns:
                columns[key] = _obstacle_columns(ob[0], ob[1])
            ob_rows.append(k)
            ob_keys.append(key)
        known, body, radius, rng = self._known, self._body, self._radius, self._pt_range
        if ob_rows:
            k = np.array(ob_rows)
            g = shapes[k]
            cols = np.array([columns[key] for key in ob_keys])
            ok = (cols[:, 0] >= 0) & known[g] & (body[g] > 0)
            k, g, cols = k[ok], g[ok], cols[ok]
            out[k, :16] = cols
            out[k, 16:18] = rng[g]
            out[k, 18], out[k, 19] = body[g], radius[g]
        if self_rows:
            k = np.array(self_rows)
            g, h = shapes[k], np.array(self_other)
            ok = known[g] & known[h] & (body[g] != body[h])
            k, g, h = k[ok], g[ok], h[ok]
            up = body[g] > body[h]
            mov, low = np.where(up, g, h), np.where(up, h, g)
            out[k, 0] = GRAZE_SELF
            out[k, 1] = np.where(g == low, 1.0, -1.0)  # Coal's normal from the pair's first shape, g
            out[k, 4] = radius[low]
            out[k, 13:15] = rng[low]
            out[k, 15] = body[low]
            out[k, 16:18] = rng[mov]
            out[k, 18], out[k, 19] = body[mov], radius[mov]
        return out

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
