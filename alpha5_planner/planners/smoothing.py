"""Shortening and smoothing of joint paths, every change checked for collisions; path metrics.

- :func:`shortcut`: random shortcuts between two points anywhere on the path (not only vertices),
  each accepted only if the straight segment passes a dense check
  (:meth:`CollisionModel.check_path` at ``resolution`` with ``margin``) and is shorter. A straight
  segment is never longer than the stretch it replaces, so the path never grows.
- :func:`round_corners`: Chaikin corner cutting, one corner at a time, each cut accepted only if
  its new segment passes the same check. It shortens the path again and spreads every turn over
  more, smaller turns.
- :func:`smooth`: shortcut, then round corners, then drop collinear vertices.

Every function keeps the endpoints exactly and uses only the caller's ``numpy.random.Generator``.
Safety of a check: with ``margin = m`` and ``resolution = s`` (no arm point moves more than ``s``
between two checked configurations), each accepted segment has clearance at least ``m - s / 2``
everywhere; the defaults (m = 2.5 mm, s = 4 mm) give 0.5 mm.

Metrics used by the benchmark: :func:`path_length` [rad], :func:`smoothness` (bending energy,
[1/rad]), :func:`min_clearance` [m].
"""

from __future__ import annotations

import collections
import functools
import math

import numpy as np

from ..collision import deadline as overall
from ..collision.model import REACH_BOUND, CollisionModel
from ..exceptions import PlanningError

DEFAULT_MARGIN = 0.0025  # [m]
DEFAULT_RESOLUTION = 0.004  # [m]


def _as_path(path) -> np.ndarray:
    p = np.atleast_2d(np.asarray(path, dtype=float))
    if p.ndim != 2 or p.shape[1] != 4 or len(p) == 0 or not np.all(np.isfinite(p)):
        raise PlanningError(f"a path must be an (N, 4) array of finite joint values [rad], got shape {np.shape(path)}")
    return p


def _dedupe(path: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    keep = np.r_[True, np.linalg.norm(np.diff(path, axis=0), axis=1) > tol]
    out = path[keep]
    if not np.array_equal(out[-1], path[-1]):  # the last point is the goal: keep it exactly
        out = np.vstack([out[:-1], path[-1]]) if len(out) > 1 else np.vstack([out, path[-1]])
    return out


def _segment_ok(collision: CollisionModel, a: np.ndarray, b: np.ndarray, resolution: float, margin: float) -> bool:
    return collision.check_path(np.array([a, b]), resolution=resolution, margin=margin).ok


def path_length(path) -> float:
    """Length of a piecewise-linear joint path [rad] (sum of Euclidean segment lengths)."""
    p = _as_path(path)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def resample(path, step: float) -> np.ndarray:
    """Points at equal arc length ``step`` [rad] along the path (the last point included)."""
    p = _as_path(path)
    if len(p) < 2:
        return p.copy()
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] == 0.0:
        return p[:1].copy()
    n = max(1, int(math.ceil(s[-1] / step)))
    t = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(t, s, p[:, j]) for j in range(4)])


def smoothness(path, step: float = 0.02) -> float:
    """Bending energy of the path: sum of squared turning angles / ``step`` on a resampling at
    equal arc length ``step`` [rad]; approximates the integral of curvature squared [1/rad].

    0 for a straight line; lower is smoother. A sharp corner of angle theta costs theta^2/step,
    an arc of radius R and length L costs L/R^2, whatever the planner's vertex count.
    """
    r = resample(path, step)
    if len(r) < 3:
        return 0.0
    d = np.diff(r, axis=0)
    n = np.linalg.norm(d, axis=1)
    ok = n > 1e-12
    d = d[ok] / n[ok, None]
    cos = np.clip((d[:-1] * d[1:]).sum(axis=1), -1.0, 1.0)
    return float((np.arccos(cos) ** 2).sum() / step)


def min_clearance(path, collision: CollisionModel, resolution: float = 0.002) -> float:
    """Smallest signed distance over a dense check of the whole path [m] (negative in contact)."""
    return float(collision.check_path(_as_path(path), resolution=resolution, margin=-math.inf).min_distance)


def shortcut(
    path,
    collision: CollisionModel,
    rng: np.random.Generator,
    *,
    iterations: int = 100,
    resolution: float = DEFAULT_RESOLUTION,  # [m]
    margin: float = DEFAULT_MARGIN,  # [m]
    min_gain: float = 1e-4,  # [rad] a shortcut must save at least this much
) -> np.ndarray:
    """Random shortcuts, each checked densely; the result is never longer than ``path``.

    Each iteration draws two arc-length positions along the current path and replaces the stretch
    between them by a straight segment if that segment is collision-free (``margin`` [m], checked
    every ``resolution`` [m] of arm-point motion) and saves at least ``min_gain`` [rad].
    """
    p = _dedupe(_as_path(path))
    if iterations < 0:
        raise PlanningError(f"iterations must be >= 0, got {iterations}")
    seg = s = None
    for _ in range(iterations):
        overall.check()  # plan()'s one time limit
        if len(p) < 3:
            break
        if seg is None:  # the arc lengths change only when a shortcut is taken
            seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
            s = np.r_[0.0, np.cumsum(seg)]
        t1, t2 = np.sort(rng.uniform(0.0, s[-1], size=2))
        i1 = min(int(np.searchsorted(s, t1, side="right")) - 1, len(seg) - 1)
        i2 = min(int(np.searchsorted(s, t2, side="right")) - 1, len(seg) - 1)
        if i1 == i2:
            continue  # both on one segment: nothing to cut
        a = p[i1] + (t1 - s[i1]) / seg[i1] * (p[i1 + 1] - p[i1]) if seg[i1] > 0 else p[i1]
        b = p[i2] + (t2 - s[i2]) / seg[i2] * (p[i2 + 1] - p[i2]) if seg[i2] > 0 else p[i2]
        if (t2 - t1) - np.linalg.norm(b - a) < min_gain:
            continue
        if not _segment_ok(collision, a, b, resolution, margin):
            continue
        p = _dedupe(np.vstack([p[: i1 + 1], a, b, p[i2 + 1 :]]))
        seg = None
    out = p
    out[0], out[-1] = _as_path(path)[0], _as_path(path)[-1]
    return out


@functools.lru_cache(maxsize=None)
def _coarse_to_fine(n: int) -> np.ndarray:
    """The interior points ``i / n`` (0 < i < n) of the unit interval, midpoints first: the middle,
    then the middles of the two halves, and so on (breadth first). Every point exactly once."""
    order, queue = [], collections.deque([(0, n)])
    while queue:
        lo, hi = queue.popleft()
        if hi - lo > 1:
            mid = (lo + hi) // 2
            order.append(mid)
            queue += [(lo, mid), (mid, hi)]
    return np.array(order, dtype=float) / n


def _probably_ok(collision: CollisionModel, a: np.ndarray, b: np.ndarray, margin: float, spacing: float = 0.08) -> bool:
    """A cheap look at the segment ``a -> b``: boolean queries with ``margin`` every ``spacing`` [m]
    of arm-point travel (at most 32). False means it surely touches; True is only likely (the jump
    chosen is certified; measured on the benchmark queries, 8 cm finds the same paths as 2 cm for
    7 % less planning time). The points are queried midpoints first (:func:`_coarse_to_fine`):
    the answer is the same as in order along the segment, and a segment that touches is usually
    found out at its first or second query (an obstacle blocks a stretch of it, rarely its start)."""
    travel = float(np.abs(b - a).sum()) * REACH_BOUND
    n = min(32, max(2, int(math.ceil(travel / spacing))))
    d = b - a
    return not any(collision.in_collision(a + t * d, margin) for t in _coarse_to_fine(n).tolist())


def shortcut_vertices(
    path,
    collision: CollisionModel,
    *,
    resolution: float = DEFAULT_RESOLUTION,
    margin: float = DEFAULT_MARGIN,
) -> np.ndarray:
    """Greedy vertex reduction: from each kept vertex, jump to the farthest vertex in straight sight.

    Deterministic; O(N log N) segment checks with a binary search per jump. The search itself
    looks with cheap boolean queries along each candidate segment (:func:`_probably_ok`); only the
    jump it settles on is certified (:meth:`CollisionModel.check_path`), and if that fails the
    search goes on below it with certified checks. Visibility need not be monotone: every jump
    taken is certified.
    """
    p = _dedupe(_as_path(path))
    out = [p[0]]
    i = 0
    n = len(p)
    while i < n - 1:
        j = n - 1
        # try the goal first, then bisect down to the farthest vertex that probably is in sight
        if not (_probably_ok(collision, p[i], p[j], margin) and _segment_ok(collision, p[i], p[j], resolution, margin)):
            lo, hi = i + 1, n - 1
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if _probably_ok(collision, p[i], p[mid], margin):
                    lo = mid
                else:
                    hi = mid
            # certify the jump; where the look was wrong, bisect again below it, certified
            if lo > i + 1 and not _segment_ok(collision, p[i], p[lo], resolution, margin):
                hi = lo
                lo = i + 1
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    if _segment_ok(collision, p[i], p[mid], resolution, margin):
                        lo = mid
                    else:
                        hi = mid
            j = lo
        out.append(p[j])
        i = j
    return np.array(out)


def round_corners(
    path,
    collision: CollisionModel,
    *,
    rounds: int = 3,
    cut: float = 0.25,
    resolution: float = DEFAULT_RESOLUTION,
    margin: float = DEFAULT_MARGIN,
    min_angle: float = 0.02,  # [rad] corners flatter than this are left alone
) -> np.ndarray:
    """Chaikin corner cutting with a collision check per cut; endpoints kept, length never grows.

    Each round visits every interior vertex ``v`` (turning more than ``min_angle``) between ``u``
    and ``w`` and replaces it by ``v + cut (u - v)`` and ``v + cut (w - v)`` if the new segment
    between those two points is collision-free (the rest of the two old segments is unchanged).
    """
    if not (0.0 < cut < 0.5):
        raise PlanningError(f"cut must be in (0, 0.5), got {cut}")
    p = _dedupe(_as_path(path))
    for _ in range(rounds):
        overall.check()
        if len(p) < 3:
            break
        out = [p[0]]
        changed = False
        for k in range(1, len(p) - 1):
            u, v, w = out[-1], p[k], p[k + 1]
            d1, d2 = v - u, w - v
            n1, n2 = np.linalg.norm(d1), np.linalg.norm(d2)
            if n1 < 1e-9 or n2 < 1e-9:
                out.append(v)
                continue
            ang = math.acos(float(np.clip(d1 @ d2 / (n1 * n2), -1.0, 1.0)))
            if ang < min_angle:
                out.append(v)
                continue
            # cut at a fixed distance from v on both sides (the shorter side sets it), so the
            # new points never pass the previous cut
            c = cut * min(n1, n2)
            a = v - c * d1 / n1
            b = v + c * d2 / n2
            if _segment_ok(collision, a, b, resolution, margin):
                out += [a, b]
                changed = True
            else:
                out.append(v)
        out.append(p[-1])
        p = _dedupe(np.array(out))
        if not changed:
            break
    return p


def drop_collinear(path, tol: float = 1e-9) -> np.ndarray:
    """Remove vertices that lie on the straight line through their neighbours (within ``tol`` rad)."""
    p = _dedupe(_as_path(path))
    if len(p) < 3:
        return p
    out = [p[0]]
    for k in range(1, len(p) - 1):
        a, v, b = out[-1], p[k], p[k + 1]
        ab = b - a
        L = np.linalg.norm(ab)
        if L > 0:
            t = np.clip((v - a) @ ab / L**2, 0.0, 1.0)
            if np.linalg.norm(a + t * ab - v) <= tol:
                continue
        out.append(v)
    out.append(p[-1])
    return np.array(out)


def smooth(
    path,
    collision: CollisionModel,
    rng: np.random.Generator,
    *,
    shortcut_iterations: int = 100,
    corner_rounds: int = 3,
    resolution: float = DEFAULT_RESOLUTION,  # [m]
    margin: float = DEFAULT_MARGIN,  # [m]
) -> np.ndarray:
    """Shorten, then smooth: greedy vertex reduction, random shortcuts, Chaikin corner rounding.

    Every change is checked densely for collisions, so a collision-free input (under the same
    check) gives a collision-free output, with the same endpoints and a length that is not
    greater.
    """
    p = _as_path(path)
    q0, q1 = p[0].copy(), p[-1].copy()
    p = shortcut_vertices(p, collision, resolution=resolution, margin=margin)
    p = shortcut(p, collision, rng, iterations=shortcut_iterations, resolution=resolution, margin=margin)
    p = round_corners(p, collision, rounds=corner_rounds, resolution=resolution, margin=margin)
    p = drop_collinear(p)
    p[0], p[-1] = q0, q1
    return p
