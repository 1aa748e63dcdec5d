"""Compiled kernels of the ``sphere-rrt`` planner: the arm as balls, certified edges, RRT-Connect.

Everything here calls only what is in this file (numba's on-disk cache does not follow a kernel
into another module's cached kernel: keep kernels that call each other together).

Conventions (built by :mod:`alpha5_planner.planners.sphere_rrt`):

- ``M`` (4, 4, 4): the fixed placement of joints 1..4 in their parent's frame (homogeneous); every
  joint turns about its own z. World pose of joint ``j``: ``T_j = T_{j-1} M_j Rz(q_j)``, ``T_0 = I``.
- balls: ``bj`` (B,) the joint that carries each ball (0: the base), ``bc`` (B, 3) its centre in
  that joint's frame, ``br`` (B,) its radius, ``brate`` (B, 4) lever bounds: ball ``b``'s centre
  moves at most ``sum_j brate[b, j] |dq_j|`` (world frame) for a joint step ``dq``.
- obstacles: ``ok`` (O,) kind (0 sphere/point, 1 box, 2 cylinder, 3 capsule, 4 half-space),
  ``oR`` (O, 3, 3) local -> world, ``op`` (O, 3) position, ``oa`` (O, 3) the kind's sizes (sphere:
  radius; box: half sides; cylinder / capsule: radius, half length; half-space: unit normal (world)
  with ``oa`` and the offset in ``op[:, 0]``).
- pairs: obstacle pairs ``pb, po`` (ball, obstacle) kept by the broad phase. Self pairs are
  between *elements*: segments with a radius (``ej`` joint, ``e0``, ``e1`` ends in its frame, ``er``
  radius): a capsule is exactly one, a box is its balls (zero-length segments); ``sa, sb`` index
  the elements, ``srate`` (S, 4) bounds how fast their distance can shrink per |dq_j|.
"""

from __future__ import annotations

import numpy as np
from numba import njit

KIND_SPHERE, KIND_BOX, KIND_CYLINDER, KIND_CAPSULE, KIND_HALFSPACE = 0, 1, 2, 3, 4


@njit(cache=True)
def fk_frames(q, M):
    """(5, 4, 4) world poses of the base and joints 1..4 at ``q`` (closed form: ``T_j = T_{j-1} M_j Rz(q_j)``)."""
    T = np.zeros((5, 4, 4))
    for i in range(4):
        T[0, i, i] = 1.0
    for j in range(4):
        c, s = np.cos(q[j]), np.sin(q[j])
        for r in range(3):
            a0 = T[j, r, 0] * M[j, 0, 0] + T[j, r, 1] * M[j, 1, 0] + T[j, r, 2] * M[j, 2, 0]
            a1 = T[j, r, 0] * M[j, 0, 1] + T[j, r, 1] * M[j, 1, 1] + T[j, r, 2] * M[j, 2, 1]
            a2 = T[j, r, 0] * M[j, 0, 2] + T[j, r, 1] * M[j, 1, 2] + T[j, r, 2] * M[j, 2, 2]
            a3 = T[j, r, 0] * M[j, 0, 3] + T[j, r, 1] * M[j, 1, 3] + T[j, r, 2] * M[j, 2, 3] + T[j, r, 3]
            T[j + 1, r, 0] = a0 * c + a1 * s
            T[j + 1, r, 1] = -a0 * s + a1 * c
            T[j + 1, r, 2] = a2
            T[j + 1, r, 3] = a3
        T[j + 1, 3, 3] = 1.0
    return T


@njit(cache=True)
def _place(T, jnt, local, out):
    for b in range(jnt.shape[0]):
        Tj = T[jnt[b]]
        for r in range(3):
            out[b, r] = Tj[r, 0] * local[b, 0] + Tj[r, 1] * local[b, 1] + Tj[r, 2] * local[b, 2] + Tj[r, 3]


@njit(cache=True, inline="always")
def _place_one(T, j, local, i, out, k):
    for r in range(3):
        out[k, r] = T[j, r, 0] * local[i, 0] + T[j, r, 1] * local[i, 1] + T[j, r, 2] * local[i, 2] + T[j, r, 3]


@njit(cache=True)
def fk_balls(q, M, bj, bc, out):
    """World centres (B, 3) of the balls at ``q`` into ``out``."""
    _place(fk_frames(q, M), bj, bc, out)


@njit(cache=True, inline="always")
def segment_distance(w0, w1, a, b):
    """Distance between the segments ``w0[a]-w1[a]`` and ``w0[b]-w1[b]`` (either may be a point;
    Ericson, Real-Time Collision Detection, 5.1.9), in scalars (no temporaries)."""
    d1x, d1y, d1z = w1[a, 0] - w0[a, 0], w1[a, 1] - w0[a, 1], w1[a, 2] - w0[a, 2]
    d2x, d2y, d2z = w1[b, 0] - w0[b, 0], w1[b, 1] - w0[b, 1], w1[b, 2] - w0[b, 2]
    rx, ry, rz = w0[a, 0] - w0[b, 0], w0[a, 1] - w0[b, 1], w0[a, 2] - w0[b, 2]
    A = d1x * d1x + d1y * d1y + d1z * d1z
    E = d2x * d2x + d2y * d2y + d2z * d2z
    F = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-18
    s = 0.0
    t = 0.0
    if A <= eps and E <= eps:
        pass
    elif A <= eps:
        t = min(max(F / E, 0.0), 1.0)
    else:
        C = d1x * rx + d1y * ry + d1z * rz
        if E <= eps:
            s = min(max(-C / A, 0.0), 1.0)
        else:
            Bv = d1x * d2x + d1y * d2y + d1z * d2z
            den = A * E - Bv * Bv
            s = min(max((Bv * F - C * E) / den, 0.0), 1.0) if den > eps else 0.0
            t = (Bv * s + F) / E
            if t < 0.0:
                t = 0.0
                s = min(max(-C / A, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((Bv - C) / A, 0.0), 1.0)
    wx = rx + d1x * s - d2x * t
    wy = ry + d1y * s - d2y * t
    wz = rz + d1z * s - d2z * t
    return np.sqrt(wx * wx + wy * wy + wz * wz)


@njit(cache=True, inline="always")
def point_distance(x, y, z, o, ok, oR, op, oa):
    """Signed distance [m] from the point (x, y, z) to obstacle ``o``'s solid (exact for each kind)."""
    kind = ok[o]
    R = oR[o]
    p = op[o]
    a = oa[o]
    if kind == KIND_HALFSPACE:
        return a[0] * x + a[1] * y + a[2] * z - p[0]
    dx, dy, dz = x - p[0], y - p[1], z - p[2]
    if kind == KIND_SPHERE:
        return np.sqrt(dx * dx + dy * dy + dz * dz) - a[0]
    # local coordinates: R^T (x - p)
    lx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    ly = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    lz = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
    if kind == KIND_BOX:
        ex, ey, ez = abs(lx) - a[0], abs(ly) - a[1], abs(lz) - a[2]
        if ex <= 0 and ey <= 0 and ez <= 0:
            return max(ex, max(ey, ez))
        ex, ey, ez = max(ex, 0.0), max(ey, 0.0), max(ez, 0.0)
        return np.sqrt(ex * ex + ey * ey + ez * ez)
    if kind == KIND_CYLINDER:
        dr = np.sqrt(lx * lx + ly * ly) - a[0]
        dh = abs(lz) - a[1]
        if dr <= 0 and dh <= 0:
            return max(dr, dh)
        dr, dh = max(dr, 0.0), max(dh, 0.0)
        return np.sqrt(dr * dr + dh * dh)
    # capsule
    t = min(max(lz, -a[1]), a[1])
    return np.sqrt(lx * lx + ly * ly + (lz - t) * (lz - t)) - a[0]


@njit(cache=True)
def points_distances(pts, ok, oR, op, oa):
    """(N, O) signed distances of points to obstacles (the broad phase's, and the tests')."""
    out = np.empty((pts.shape[0], ok.shape[0]))
    for i in range(pts.shape[0]):
        for k in range(ok.shape[0]):
            out[i, k] = point_distance(pts[i, 0], pts[i, 1], pts[i, 2], k, ok, oR, op, oa)
    return out


@njit(cache=True)
def pair_bounds(q, M, bj, bc, br, ok, oR, op, oa, pb, po, ej, e0, e1, er, sa, sb, out_obs, out_self):
    """Lower bounds [m] of every kept pair's distance at ``q`` (ball-obstacle, element-element)."""
    T = fk_frames(q, M)
    c = np.empty((bj.shape[0], 3))
    w0 = np.empty((ej.shape[0], 3))
    w1 = np.empty((ej.shape[0], 3))
    _place(T, bj, bc, c)
    _place(T, ej, e0, w0)
    _place(T, ej, e1, w1)
    for k in range(pb.shape[0]):
        b, o = pb[k], po[k]
        out_obs[k] = point_distance(c[b, 0], c[b, 1], c[b, 2], o, ok, oR, op, oa) - br[b]
    for k in range(sa.shape[0]):
        a, b = sa[k], sb[k]
        out_self[k] = segment_distance(w0, w1, a, b) - er[a] - er[b]


@njit(cache=True)
def _slack_step(q, adq, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate, c, w0, w1):
    """(least slack [m], certified advance in joint-rate units) at ``q`` for a motion ``adq = |dq|``:
    every pair keeps its margin for ``min_k slack_k / rate_k`` more of the segment parameter."""
    T = fk_frames(q, M)
    _place(T, bj, bc, c)
    least = np.inf
    step = np.inf
    for k in range(pb.shape[0]):
        b, o = pb[k], po[k]
        d = point_distance(c[b, 0], c[b, 1], c[b, 2], o, ok, oR, op, oa) - br[b] - margin
        if d < least:
            least = d
        rate = brate[b, 0] * adq[0] + brate[b, 1] * adq[1] + brate[b, 2] * adq[2] + brate[b, 3] * adq[3]
        if rate > 0:
            s = d / rate
            if s < step:
                step = s
    if sa.shape[0]:
        _place(T, ej, e0, w0)
        _place(T, ej, e1, w1)
    for k in range(sa.shape[0]):
        a, b = sa[k], sb[k]
        d = segment_distance(w0, w1, a, b) - er[a] - er[b] - margin
        if d < least:
            least = d
        rate = srate[k, 0] * adq[0] + srate[k, 1] * adq[1] + srate[k, 2] * adq[2] + srate[k, 3] * adq[3]
        if rate > 0:
            s = d / rate
            if s < step:
                step = s
    return least, step


@njit(cache=True)
def _edge_levers(T, jnt, x0, x1, lever, lever_same, adq):
    """(N, 4): for the segments ``x0[i]-x1[i]`` (world, at the edge's start) carried by joint
    ``jnt[i]``, a bound of any of their points' distance from joint j's axis all along an edge of
    motion ``adq``: the larger end's distance now plus ``sum_{k > j} lever[i, k] adq[k]``, and at
    most ``lever[i, j]`` (the constant bound)."""
    n = jnt.shape[0]
    out = np.zeros((n, 4))
    for i in range(n):
        J = jnt[i]
        for j in range(J):  # joint j + 1 (index j)
            ox, oy, oz = T[j + 1, 0, 3], T[j + 1, 1, 3], T[j + 1, 2, 3]
            zx, zy, zz = T[j + 1, 0, 2], T[j + 1, 1, 2], T[j + 1, 2, 2]
            d = 0.0
            for x in (x0, x1):
                vx, vy, vz = x[i, 0] - ox, x[i, 1] - oy, x[i, 2] - oz
                cx, cy, cz = vy * zz - vz * zy, vz * zx - vx * zz, vx * zy - vy * zx
                d = max(d, np.sqrt(cx * cx + cy * cy + cz * cz))
            for k in range(j + 1, J):
                d += lever[i, k] * adq[k]
            out[i, j] = min(d, lever_same[i, j])
    return out


@njit(cache=True)
def _pair_slack(T, k, P, margin, bj, bc, br, ok, oR, op, oa, pb, po, ej, e0, e1, er, sa, sb, c, w0, w1):
    """Pair ``k``'s bound minus the margin at the frames ``T`` (obstacle pairs first, then self)."""
    if k < P:
        b, o = pb[k], po[k]
        _place_one(T, bj[b], bc, b, c, b)
        return point_distance(c[b, 0], c[b, 1], c[b, 2], o, ok, oR, op, oa) - br[b] - margin
    a, b = sa[k - P], sb[k - P]
    _place_one(T, ej[a], e0, a, w0, a)
    _place_one(T, ej[a], e1, a, w1, a)
    _place_one(T, ej[b], e0, b, w0, b)
    _place_one(T, ej[b], e1, b, w1, b)
    return segment_distance(w0, w1, a, b) - er[a] - er[b] - margin


#: A pair closer to its margin than this [m] fails the edge (the advancement's steps would vanish).
MIN_SLACK = 1e-4
#: The coarse samples of an edge before its certified pass go down to this spacing [rad, summed over the joints].
COARSE_SPACING = 0.2
#: ... and at most this many halvings (1: the midpoint, 2: and the quarters).
COARSE_LEVELS = 2


@njit(cache=True)
def edge_clear(qa, qb, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    """Whether every pair keeps ``margin`` all along ``qa -> qb``, by conservative advancement per
    pair: a pair evaluated at ``s`` with slack ``d`` and rate bound ``r`` is proven clear on
    ``[s, s + d / r]`` and not evaluated again before that; the edge advances to the first place
    where some pair's certificate ends and evaluates only the pairs due there. Obstacle pairs whose
    obstacle stays out of the ball's reach over the whole edge are left out; the midpoint and
    quarters first (a colliding edge usually fails there)."""
    dq = qb - qa
    adq = np.abs(dq)
    c = np.empty((bj.shape[0], 3))
    w0 = np.empty((ej.shape[0], 3))
    w1 = np.empty((ej.shape[0], 3))
    q = np.empty(4)
    # coarse first: the midpoint, then the quarters (COARSE_LEVELS), down to COARSE_SPACING
    # [rad] (sum over the joints) between samples; a colliding edge usually fails at one of them,
    # for far fewer evaluations than the advancement takes to run into the obstacle
    P, S = pb.shape[0], sa.shape[0]
    # lever bounds along this edge: a point's distance from joint j's axis is at most its distance
    # at qa plus how far the joints after j can move it (their constant levers), and at most the
    # constant lever of j itself
    T = fk_frames(qa, M)
    _place(T, bj, bc, c)
    bl = _edge_levers(T, bj, c, c, brate, brate, adq)
    # broad phase of this edge: ball b stays within |c_b(qa) - bref_b| + its rate of its reference
    # point (the first joint's origin; its own centre on the base), and the pair's obstacle is
    # pd (sorted within each ball's range of pairs) from that point: the pairs beyond that plus the
    # radius and the margin are clear all along the edge and are left out
    act = np.empty(P + S, np.int64)
    rate = np.empty(P + S)
    n = 0
    for b in range(bj.shape[0]):
        if pstart[b + 1] == pstart[b]:
            continue
        rb = bl[b, 0] * adq[0] + bl[b, 1] * adq[1] + bl[b, 2] * adq[2] + bl[b, 3] * adq[3]
        dx, dy, dz = c[b, 0] - bref[b, 0], c[b, 1] - bref[b, 1], c[b, 2] - bref[b, 2]
        reach = np.sqrt(dx * dx + dy * dy + dz * dz) + rb + br[b] + margin + MIN_SLACK
        for k in range(pstart[b], pstart[b + 1]):
            if pd[k] > reach:
                break
            act[n] = k
            rate[n] = rb
            n += 1
    if S:
        _place(T, ej, e0, w0)
        _place(T, ej, e1, w1)
        el = _edge_levers(T, ej, w0, w1, erate, erate, adq)
        for k in range(S):
            a, b = sa[k], sb[k]
            r = 0.0
            for j in range(ej[a], ej[b]):  # only the joints between them move one against the other
                r += min(el[b, j], srate[k, j]) * adq[j]
            act[n] = P + k
            rate[n] = r
            n += 1
    # coarse first: the midpoint, then the quarters (COARSE_LEVELS), down to COARSE_SPACING
    # [rad] (sum over the joints) between samples; a colliding edge usually fails at one of them,
    # for far fewer evaluations than the advancement takes to run into the obstacle
    levels = 0
    travel = adq.sum()
    while levels < COARSE_LEVELS and travel / 2 ** levels > COARSE_SPACING:
        levels += 1
    for lev in range(1, levels + 1):
        m2 = 2 ** lev
        for i in range(1, m2, 2):
            f = i / m2
            for j in range(4):
                q[j] = qa[j] + f * dq[j]
            T = fk_frames(q, M)
            for ii in range(n):
                k = act[ii]
                if k < P:
                    b, o = pb[k], po[k]
                    jb = bj[b]
                    x = T[jb, 0, 0] * bc[b, 0] + T[jb, 0, 1] * bc[b, 1] + T[jb, 0, 2] * bc[b, 2] + T[jb, 0, 3]
                    y = T[jb, 1, 0] * bc[b, 0] + T[jb, 1, 1] * bc[b, 1] + T[jb, 1, 2] * bc[b, 2] + T[jb, 1, 3]
                    z = T[jb, 2, 0] * bc[b, 0] + T[jb, 2, 1] * bc[b, 1] + T[jb, 2, 2] * bc[b, 2] + T[jb, 2, 3]
                    d = point_distance(x, y, z, o, ok, oR, op, oa) - br[b] - margin
                else:
                    a, b = sa[k - P], sb[k - P]
                    _place_one(T, ej[a], e0, a, w0, a)
                    _place_one(T, ej[a], e1, a, w1, a)
                    _place_one(T, ej[b], e0, b, w0, b)
                    _place_one(T, ej[b], e1, b, w1, b)
                    d = segment_distance(w0, w1, a, b) - er[a] - er[b] - margin
                if d <= MIN_SLACK:
                    return False
    due = np.zeros(n)
    s = 0.0
    for _ in range(1000000):
        for j in range(4):
            q[j] = qa[j] + s * dq[j]
        T = fk_frames(q, M)
        nxt = np.inf
        for ii in range(n):
            if due[ii] <= s:  # only the pairs due here are placed and computed
                k = act[ii]
                if k < P:
                    b, o = pb[k], po[k]
                    jb = bj[b]
                    x = T[jb, 0, 0] * bc[b, 0] + T[jb, 0, 1] * bc[b, 1] + T[jb, 0, 2] * bc[b, 2] + T[jb, 0, 3]
                    y = T[jb, 1, 0] * bc[b, 0] + T[jb, 1, 1] * bc[b, 1] + T[jb, 1, 2] * bc[b, 2] + T[jb, 1, 3]
                    z = T[jb, 2, 0] * bc[b, 0] + T[jb, 2, 1] * bc[b, 1] + T[jb, 2, 2] * bc[b, 2] + T[jb, 2, 3]
                    d = point_distance(x, y, z, o, ok, oR, op, oa) - br[b] - margin
                else:
                    a, b = sa[k - P], sb[k - P]
                    _place_one(T, ej[a], e0, a, w0, a)
                    _place_one(T, ej[a], e1, a, w1, a)
                    _place_one(T, ej[b], e0, b, w0, b)
                    _place_one(T, ej[b], e1, b, w1, b)
                    d = segment_distance(w0, w1, a, b) - er[a] - er[b] - margin
                if d <= MIN_SLACK:
                    return False
                due[ii] = s + d / rate[ii] if rate[ii] > 0 else np.inf
            if due[ii] < nxt:
                nxt = due[ii]
        if nxt >= 1.0:
            return True
        s = nxt
    return False


@njit(cache=True)
def _path_ok(path, n, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    for i in range(n - 1):
        if not edge_clear(path[i], path[i + 1], margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
            return False
    return True


@njit(cache=True)
def _nearest(tree, n, q):
    best, bi = np.inf, 0
    for i in range(n):
        d = 0.0
        for j in range(4):
            e = tree[i, j] - q[j]
            d += e * e
        if d < best:
            best, bi = d, i
    return bi


@njit(cache=True)
def _extend(tree, parent, n, q_to, step, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    """One RRT step of ``tree`` (``n`` nodes) toward ``q_to``: (status 0 trapped / 1 advanced /
    2 reached, new node count)."""
    if n >= tree.shape[0]:
        return 0, n
    i = _nearest(tree, n, q_to)
    d = q_to - tree[i]
    dist = np.sqrt((d * d).sum())
    reached = dist <= step
    q_new = q_to.copy() if reached else tree[i] + d * (step / dist)
    if not edge_clear(tree[i], q_new, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
        return 0, n
    tree[n] = q_new
    parent[n] = i
    return (2 if reached else 1), n + 1


@njit(cache=True)
def _trace(tree, parent, i):
    k, m = i, 1
    while parent[k] >= 0:
        k = parent[k]
        m += 1
    out = np.empty((m, 4))
    k = i
    for r in range(m):
        out[r] = tree[k]
        k = parent[k]
    return out  # from node i back to the root


@njit(cache=True)
def rrt_connect(q_start, q_goal, q_min, q_max, step, max_nodes, max_iter, seed, margin,
                M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    """Kuffner and LaValle's RRT-Connect from both ends, every edge certified; seeded (numba's own
    generator), so the same seed gives the same path. (path (N, 4), iterations); (0, 4) if none."""
    np.random.seed(seed)
    ta = np.empty((max_nodes, 4))
    tb = np.empty((max_nodes, 4))
    pa = np.full(max_nodes, -1, np.int64)
    pbp = np.full(max_nodes, -1, np.int64)
    ta[0] = q_start
    tb[0] = q_goal
    na, nb = 1, 1
    a_is_start = True
    q_rand = np.empty(4)
    for it in range(max_iter):
        for j in range(4):
            q_rand[j] = q_min[j] + np.random.random() * (q_max[j] - q_min[j])
        st, na = _extend(ta, pa, na, q_rand, step, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)
        if st != 0:
            q_new = ta[na - 1].copy()
            while True:  # connect: tb toward q_new until it gets there or is stopped
                st2, nb = _extend(tb, pbp, nb, q_new, step, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)
                if st2 != 1:
                    break
            if st2 == 2:
                ha = _trace(ta, pa, na - 1)  # q_new -> root of ta
                hb = _trace(tb, pbp, nb - 1)  # q_new (again) -> root of tb
                m = ha.shape[0] + hb.shape[0] - 1
                out = np.empty((m, 4))
                for r in range(ha.shape[0]):
                    out[r] = ha[ha.shape[0] - 1 - r]
                for r in range(1, hb.shape[0]):
                    out[ha.shape[0] - 1 + r] = hb[r]
                if not a_is_start:
                    out = out[::-1].copy()
                return out, it + 1
        ta, tb = tb, ta
        pa, pbp = pbp, pa
        na, nb = nb, na
        a_is_start = not a_is_start
        if na >= max_nodes and nb >= max_nodes:
            break
    return np.empty((0, 4)), max_iter


@njit(cache=True)
def _length(path):
    t = 0.0
    for i in range(path.shape[0] - 1):
        t += np.sqrt(((path[i + 1] - path[i]) ** 2).sum())
    return t


@njit(cache=True)
def shortcut_vertices(path, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    """Greedy vertex reduction: from each kept vertex, straight to the farthest later one whose
    edge is certified."""
    n = path.shape[0]
    out = np.empty((n, 4))
    out[0] = path[0]
    m, i = 1, 0
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not edge_clear(path[i], path[j], margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
            j -= 1
        out[m] = path[j]
        m += 1
        i = j
    return out[:m].copy()


@njit(cache=True)
def _point_at(path, cum, t):
    """The point at arc length ``t`` and the index of its segment."""
    n = path.shape[0]
    i = 0
    while i < n - 2 and cum[i + 1] < t:
        i += 1
    seg = cum[i + 1] - cum[i]
    f = 0.0 if seg <= 0 else (t - cum[i]) / seg
    f = min(max(f, 0.0), 1.0)
    return path[i] + f * (path[i + 1] - path[i]), i


@njit(cache=True)
def random_shortcuts(path, iterations, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    """Random shortcuts between two points of the path (any two, not only vertices), each kept
    only if its edge is certified (numba's generator, seeded by :func:`rrt_connect`'s caller)."""
    p = path.copy()
    for _ in range(iterations):
        n = p.shape[0]
        if n < 3:
            break
        cum = np.zeros(n)
        for i in range(n - 1):
            cum[i + 1] = cum[i] + np.sqrt(((p[i + 1] - p[i]) ** 2).sum())
        if cum[n - 1] <= 0:
            break
        t1 = np.random.random() * cum[n - 1]
        t2 = np.random.random() * cum[n - 1]
        if t1 > t2:
            t1, t2 = t2, t1
        a, i = _point_at(p, cum, t1)
        b, k = _point_at(p, cum, t2)
        if k <= i:  # on one segment: nothing to gain
            continue
        if not edge_clear(a, b, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
            continue
        out = np.empty((i + 1 + 2 + (n - k - 1), 4))
        out[: i + 1] = p[: i + 1]
        out[i + 1] = a
        out[i + 2] = b
        out[i + 3:] = p[k + 1:]
        p = out
    return p


@njit(cache=True)
def partial_shortcuts(path, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    """One joint at a time over the whole path: its values replaced by a straight interpolation
    in arc length (the others unchanged), kept if every edge is certified and the path shorter."""
    p = path.copy()
    n = p.shape[0]
    if n < 3:
        return p
    for j in range(4):
        cum = np.zeros(n)
        for i in range(n - 1):
            cum[i + 1] = cum[i] + np.sqrt(((p[i + 1] - p[i]) ** 2).sum())
        if cum[n - 1] <= 0:
            break
        cand = p.copy()
        for i in range(n):
            cand[i, j] = p[0, j] + cum[i] / cum[n - 1] * (p[n - 1, j] - p[0, j])
        if _length(cand) < _length(p) - 1e-6 and _path_ok(cand, n, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
            p = cand
    return p


@njit(cache=True)
def round_corners(path, rounds, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    """Chaikin corner cutting: each corner replaced by the points a quarter (else an eighth) of the
    way along its two edges, kept only if the new cut edge is certified (the rest of the path is
    on edges already certified)."""
    p = path.copy()
    for _ in range(rounds):
        n = p.shape[0]
        if n < 3:
            break
        out = np.empty((2 * n, 4))
        out[0] = p[0]
        m = 1
        for i in range(1, n - 1):
            done = False
            for f in (0.25, 0.125):
                a = p[i] + f * (p[i - 1] - p[i])
                b = p[i] + f * (p[i + 1] - p[i])
                if edge_clear(a, b, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
                    out[m] = a
                    out[m + 1] = b
                    m += 2
                    done = True
                    break
            if not done:
                out[m] = p[i]
                m += 1
        out[m] = p[n - 1]
        m += 1
        p = out[:m].copy()
    return p


@njit(cache=True)
def _smoothed(raw, margin, shortcut_iterations, corner_rounds, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    p = shortcut_vertices(raw, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)
    p = partial_shortcuts(p, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)
    p = random_shortcuts(p, shortcut_iterations, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)
    p = shortcut_vertices(p, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)
    return round_corners(p, corner_rounds, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)


@njit(cache=True)
def plan_kernel(q_start, q_goal, q_min, q_max, step, max_nodes, max_iter, seed, margin, shortcut_iterations, corner_rounds,
                detour_factor, rival_tries, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
    """The whole plan: the straight segment if certified, else RRT-Connect, vertex reduction,
    one-joint and random shortcuts, corner rounding; a smoothed path longer than ``detour_factor``
    times the straight distance (+ 0.5 rad) gets up to ``rival_tries`` rivals (RRT-Connect with the
    next seeds, smoothed the same way), the shortest kept (smoothing cannot change which way round
    an obstacle a path goes). (path, iterations, raw length); (0, 4) if none."""
    line = np.empty((2, 4))
    line[0] = q_start
    line[1] = q_goal
    if edge_clear(q_start, q_goal, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate):
        return line, 0, _length(line)
    straight = _length(line)
    best = np.empty((0, 4))
    best_len, raw_len, total = np.inf, 0.0, 0
    for t in range(1 + rival_tries):
        raw, iters = rrt_connect(q_start, q_goal, q_min, q_max, step, max_nodes, max_iter, seed + t, margin, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)
        total += iters
        if raw.shape[0] == 0:
            if t == 0:
                return raw, iters, 0.0
            continue
        p = _smoothed(raw, margin, shortcut_iterations, corner_rounds, M, bj, bc, br, brate, ok, oR, op, oa, pb, po, pd, pstart, bref, ej, e0, e1, er, erate, sa, sb, srate)
        L = _length(p)
        if L < best_len:
            best, best_len, raw_len = p, L, _length(raw)
        if best_len <= detour_factor * straight + 0.5:
            break
    best[0] = q_start
    best[best.shape[0] - 1] = q_goal
    return best, total, raw_len
