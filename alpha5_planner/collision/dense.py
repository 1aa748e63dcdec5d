"""The independent dense check's sweep, coarse to fine: the exact smallest distance at every sample
of a path, computed only where it can matter.

``plan()``'s final check samples a path so that no arm point moves more than ``check_resolution``
between samples and asks, at every sample, for the smallest distance of the real arm's pairs
(Coal through Pinocchio). :func:`sweep_minima` gives the same answers (the first sample where a
pair is within the margin, the smallest distance of every sweep with its pair and sample) while
computing only the pairs and samples that can decide them:

1. every pair at the first and the last sample;
2. from the distances known, a lower bound on every pair at every sample: a pair's distance
   changes along a straight joint step by at most ``sum_j rate[j] |dq_j|``
   (:func:`pair_rates`: the check's own crude lever bound, independent of the planners' motion
   bounds), so ``d(i) >= d(a) - (travel from a to i)`` from the nearest known sample ``a`` on
   either side;
3. at every ``LEVELS[0]``-th sample, then at every ``LEVELS[1]``-th and so on, only the (sample, pair) whose bound is at most the threshold
   ``max(margin, smallest distance known)`` are computed; down to every sample (``LEVELS[-1] = 1``).

A (sample, pair) left out has a distance above its bound, so above the threshold: it is neither
within the margin nor below a distance computed, so it is never the smallest. The result is the
dense check's, exactly (to Coal's own tolerance), with a fraction of the Coal calls: on the 210
benchmark paths about 200 of 1,040 samples (p50) have any pair computed.

The bound computation is one compiled loop (numba, ``cache=True``, in this file only: no kernel
from another file is inlined into it) with a numpy fallback.
"""

from __future__ import annotations

import collections
import threading
import weakref

import numpy as np
import pinocchio as pin

from . import deadline as overall

#: Sample strides of the passes, coarse to fine (the last must be 1: every sample).
LEVELS = (64, 16, 4, 1)

#: A sample where more than this fraction of the pairs is due has all its pairs computed in one
#: Pinocchio call (about 0.3 us a pair in C++, against about 1 us for one call from Python each).
WHOLE_SAMPLE = 0.3

#: Slack of the skip test [m]: a (sample, pair) is computed when its bound is within this of the
#: threshold (rounding of the accumulated travel).
EPS = 1e-9


def shape_levers(model: pin.Model, gm: pin.GeometryModel) -> np.ndarray:
    """``(ngeoms, nq)``: ``L[g, j - 1]`` bounds the distance of every point of shape ``g`` from the
    axis of joint ``j`` (``j <= body(g)``; 0 for later joints and for shapes on the world).

    A point of ``g`` is no farther from joint ``j``'s axis than from joint ``j``'s origin, which is
    at most the chain of joint offsets from ``j`` to the shape's body plus the shape's reach from
    its body's origin (its placement offset plus the reach of Coal's bounding box): the triangle
    inequality, over the whole joint range."""
    out = np.zeros((gm.ngeoms, model.nq))
    hop = np.array([float(np.linalg.norm(model.jointPlacements[i].translation)) for i in range(model.njoints)])
    for g, obj in enumerate(gm.geometryObjects):
        b = int(obj.parentJoint)
        if b == 0:
            continue
        obj.geometry.computeLocalAABB()
        reach = float(np.linalg.norm(obj.placement.translation) + np.linalg.norm(obj.geometry.aabb_center)
                      + obj.geometry.aabb_radius)
        for j in range(1, b + 1):
            out[g, model.idx_qs[j]] = float(hop[j + 1:b + 1].sum()) + reach
    return out


def pair_rates(model: pin.Model, gm: pin.GeometryModel) -> np.ndarray:
    """``(P, nq)`` for the collision pairs of ``gm``: along a straight joint step ``dq`` the pair's
    distance changes by at most ``rates[k] @ |dq|`` [m].

    A joint rotation moves a point at the speed of its distance from the joint's axis
    (:func:`shape_levers`). On a serial chain the joints up to the lower of the pair's two bodies
    move both shapes rigidly (their distance does not change), so only the joints after it count,
    with the levers of the shape on the higher body (an obstacle is on the world: every joint of
    the arm shape). Otherwise both shapes' levers over every joint."""
    if model.nq != model.njoints - 1 or any(model.nqs[j] != 1 for j in range(1, model.njoints)):
        raise ValueError("pair_rates: the dense check's bound is for revolute joints of one degree of freedom each")
    L = shape_levers(model, gm)
    serial = all(int(model.parents[i]) == i - 1 for i in range(1, model.njoints))
    objs = gm.geometryObjects
    rates = np.zeros((len(gm.collisionPairs), model.nq))
    for k, cp in enumerate(gm.collisionPairs):
        a, b = int(cp.first), int(cp.second)
        ba, bb = int(objs[a].parentJoint), int(objs[b].parentJoint)
        if serial:
            hi, lo = (a, bb) if ba >= bb else (b, ba)
            rates[k, lo:] = L[hi, lo:]  # joints lo + 1 ... (column j - 1 for joint j)
        else:  # pragma: no cover - the Alpha 5 is a serial chain
            rates[k] = L[a] + L[b]
    return rates


def _mark_py(known, D, ck, thresh, m, cand):
    """``cand[k, i]``: sample ``i`` (a multiple of ``m``) of pair ``k`` is not known and its lower
    bound is at most ``thresh`` (+ :data:`EPS`). ``known``, ``D`` (P, N): which distances are known
    and their values; ``ck`` (P, N): each pair's accumulated travel bound along the samples; the
    first and last samples are known for every pair. Returns how many are marked."""
    P, N = D.shape
    ar = np.arange(N)[None, :]
    left = np.maximum.accumulate(np.where(known, ar, 0), axis=1)
    right = np.minimum.accumulate(np.where(known, ar, N - 1)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(P)[:, None]
    lb = np.maximum(D[rows, left] - (ck - ck[rows, left]), D[rows, right] - (ck[rows, right] - ck))
    cand[:] = (lb <= thresh + EPS) & ~known
    if m > 1:
        cand[:, ar[0] % m != 0] = False
    return int(cand.sum())


try:  # the bound computation as one compiled loop (numba, optional: ``[fast]``)
    from numba import njit

    @njit(cache=True, nogil=True)
    def _mark(known, D, ck, thresh, m, cand):  # pragma: no cover - compiled
        """Compiled :func:`_mark_py` (same arguments, same result)."""
        P, N = D.shape
        lbl = np.empty(N)
        count = 0
        for k in range(P):
            last = 0
            for i in range(N):
                if known[k, i]:
                    last = i
                lbl[i] = D[k, last] - (ck[k, i] - ck[k, last])
            nxt = N - 1
            for i in range(N - 1, -1, -1):
                if known[k, i]:
                    nxt = i
                    cand[k, i] = False
                    continue
                lb = D[k, nxt] - (ck[k, nxt] - ck[k, i])
                if lbl[i] > lb:
                    lb = lbl[i]
                c = lb <= thresh + EPS and (m == 1 or i % m == 0)
                cand[k, i] = c
                if c:
                    count += 1
        return count
except ImportError:  # pragma: no cover - exercised where numba is absent
    _mark = _mark_py


def sweep_distances(model, data, gm, gd, qs: np.ndarray, margin: float, rates: np.ndarray | None = None,
                    levels=LEVELS) -> tuple[np.ndarray, np.ndarray]:
    """Coarse to fine (see the module): ``(D, known)``, both ``(P, N)``: the distance of pair ``k``
    at sample ``i`` [m] where ``known[k, i]``. Every (sample, pair) whose distance is at most
    ``max(margin, the smallest distance of the sweep)`` is known (so the first sample within the
    margin and the smallest distance with its pair and sample are read off exactly). ``gm``'s
    collision pairs are the sweep's pairs; ``rates`` defaults to :func:`rates_of` (:func:`pair_rates`)."""
    if levels[-1] != 1 or any(a < b for a, b in zip(levels, levels[1:])):
        raise ValueError(f"levels must decrease to 1, got {levels!r}")
    qs = np.ascontiguousarray(qs, dtype=float)
    N = len(qs)
    P = len(gm.collisionPairs)
    D = np.full((P, N), np.inf)
    known = np.zeros((P, N), dtype=bool)
    if not P or not N:
        return D, known
    rates = rates_of(model, gm) if rates is None else rates
    cq = np.zeros((N, qs.shape[1]))
    np.cumsum(np.abs(np.diff(qs, axis=0)), axis=0, out=cq[1:])
    ck = np.ascontiguousarray((cq @ rates.T).T)  # (P, N) each pair's travel bound from the start
    res = gd.distanceResults
    coarse = np.unique(np.r_[0, N - 1])
    for i in coarse.tolist():
        pin.computeDistances(model, data, gm, gd, qs[i])
        D[:, i] = [r.min_distance for r in res]
    known[:, coarse] = True
    cand = np.zeros((P, N), dtype=bool)
    compute = pin.computeDistance
    for m in levels:
        overall.check()  # plan()'s one time limit (collision.deadline)
        thresh = max(margin, float(D[known].min()))
        if not _mark(known, D, ck, thresh, m, cand):
            continue
        ii, kk = np.nonzero(cand.T)  # by sample, then pair
        per = np.bincount(ii, minlength=N)
        many = per > WHOLE_SAMPLE * P  # there all pairs in one Pinocchio call (C++) beat one call each
        if many.any():
            for i in np.flatnonzero(many).tolist():
                pin.computeDistances(model, data, gm, gd, qs[i])
                D[:, i] = [r.min_distance for r in res]
            known[:, many] = True
            few = ~many[ii]
            ii, kk = ii[few], kk[few]
        cur = -1
        got = []
        for i, k in zip(ii.tolist(), kk.tolist()):
            if i != cur:
                if not i & 63:
                    overall.check()
                pin.updateGeometryPlacements(model, data, gm, gd, qs[i])
                cur = i
            got.append(compute(gm, gd, k).min_distance)
        D[kk, ii] = got
        known[kk, ii] = True
    return D, known


def sweep_minima(sweeps, qs: np.ndarray, margin: float):
    """The dense check of ``qs`` on ``sweeps`` (``[(model, data, geometry model, geometry data)]``,
    each sweep's pairs its geometry model's collision pairs), as a loop over the samples in order
    that asks each sweep in turn for its smallest distance would see it.

    Returns ``(fail, bests)``: ``fail`` is None when no pair is ever within ``margin``, else
    ``(sample index, smallest distance up to it)`` of the first sample (and sweep) within the
    margin; ``bests`` is each sweep's ``(distance, pair index, sample index)`` of its smallest
    distance (inf, -1, -1 without pairs)."""
    results = []
    for model, data, gm, gd in sweeps:
        results.append(sweep_distances(model, data, gm, gd, qs, margin))
    first = []
    for D, known in results:
        bad = known & (D <= margin)
        cols = np.flatnonzero(bad.any(axis=0))
        first.append(int(cols[0]) if len(cols) else len(qs))
    fail_i = min(first, default=len(qs))
    if fail_i < len(qs):
        j_fail = first.index(fail_i)  # the sweeps are asked in order at each sample
        least = float("inf")
        for j, (D, _) in enumerate(results):
            upto = fail_i + 1 if j <= j_fail else fail_i
            if D.shape[0] and upto:
                least = min(least, float(D[:, :upto].min()))
        return (fail_i, least), None
    bests = []
    for D, _ in results:
        if not D.size:
            bests.append((float("inf"), -1, -1))
            continue
        flat = int(np.argmin(D.T))  # the first sample with the minimum, as a loop in order finds it
        i, k = divmod(flat, D.shape[0])
        bests.append((float(D[k, i]), k, i))
    return None, bests


# -- the check's own models, built once per scene version -----------------------------------
_MODELS: "collections.OrderedDict[tuple, tuple]" = collections.OrderedDict()

#: How many built models :func:`cached` keeps (the least recently used go first).
CACHE_SIZE = 32


def cached(robot, scene, what, build):
    """``build()``, kept for ``robot`` and ``scene`` as it is now (its ``version``), per thread:
    the final check's models of a scene are built once and reused by every plan on it until an
    obstacle is added, removed or moved (a new version) or the scene is gone. ``what`` names the
    model (hashable). ``scene`` None: the arm alone."""
    key = (id(robot), id(scene), getattr(scene, "version", None), what, threading.get_ident())
    hit = _MODELS.get(key)
    if hit is not None and hit[0]() is robot and (scene is None or hit[1]() is scene):
        _MODELS.move_to_end(key)
        return hit[2]
    value = build()
    _MODELS[key] = (weakref.ref(robot), None if scene is None else weakref.ref(scene), value)
    while len(_MODELS) > CACHE_SIZE:
        _MODELS.popitem(last=False)
    return value


_RATES: "collections.OrderedDict[int, tuple]" = collections.OrderedDict()


def rates_of(model: pin.Model, gm: pin.GeometryModel) -> np.ndarray:
    """:func:`pair_rates` of ``gm``, computed once per geometry model and its pairs (kept with a
    reference to the model, so an id is never reused for another one while it is kept)."""
    key = (id(model), id(gm), len(gm.collisionPairs), gm.ngeoms)
    hit = _RATES.get(key)
    if hit is not None and hit[0] is gm and hit[1] is model:
        _RATES.move_to_end(key)
        return hit[2]
    rates = pair_rates(model, gm)
    _RATES[key] = (gm, model, rates)
    while len(_RATES) > CACHE_SIZE:
        _RATES.popitem(last=False)
    return rates
