"""The certified advancement's bookkeeping along a polyline, twice: :func:`_scan_py` (numpy, what
runs without numba and what mutation testing mutates) and :func:`_scan` (the same loop compiled
with numba when the ``fast`` extra is installed; otherwise ``_scan`` is ``_scan_py``). Both take
the same arguments and give the same result; :meth:`CollisionModel._advance
<alpha5_planner.collision.model.CollisionModel._advance>` calls ``model._scan`` between its Coal
queries (see there for what the arrays are).
"""

from __future__ import annotations

import numpy as np

from .motion_bounds import _graze_py

#: a pair whose kept separating plane still holds at least this fraction of the slack it had when
#: Coal gave it is certified on from that plane (no Coal query); below, Coal is asked again
PLANE_REFRESH = 0.5


def _scan_py(lb, due_at, rates, ds_min, seg, s, fresh, idx, n, dist, margins, path, dqs, q,
             carry, nrm, graze, kin, pts, plane):
    """One stop of the advancement along a polyline: ``(seg, s, n)``.

    First the ``n`` pairs just computed at ``(seg, s)`` (indices ``idx[:n]``, signed distances
    ``dist[:n]``) are settled: one within its margin ends the walk (``n = -1``, the configuration
    still in ``q``); each other is certified up to ``s + slack / rate`` (first order), or further
    where the second-order bound of the pair reaches further
    (:func:`~alpha5_planner.motion_bounds._graze_py`, from Coal's contact normal ``nrm[:n]`` and
    the pair's row of the grazing table ``graze``; the separating plane is kept in ``plane``).
    Then the walk goes on to the next configuration where some pair is due; a due pair whose kept
    plane still holds (:data:`PLANE_REFRESH`) is certified on from it here, without Coal; the
    others are written into ``idx[:n]`` and the configuration into ``q``; ``n = 0`` once the last
    segment is certified. ``lb`` (P,) is each pair's certified slack at the start of segment
    ``seg`` (updated in place as segments are passed, from ``carry`` (P,): each pair's certified
    slack at the current segment's end), ``due_at`` (P,) where each pair is certified to on the
    current segment, ``rates`` (S, P) each pair's rate bound per segment, ``ds_min`` (S,) the
    smallest advance per segment (inf: a segment that does not move), ``margins`` (P,) what each
    pair must keep, ``path`` (S + 1, nq) and ``dqs`` (S, nq) the polyline and its steps, ``kin``
    and ``pts`` the lever model's joint placements and extreme points. ``fresh``: ``seg`` starts
    now."""
    if n:
        k = idx[:n]
        sl = dist[:n] - margins[k]
        if np.any(sl <= 0.0):
            return seg, s, -1
        r = rates[seg, k]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(r > 0, sl / np.where(r > 0, r, 1.0), np.inf)
        end = np.where(r > 0, sl - r * (1.0 - s), sl)
        for i in np.flatnonzero((graze[k, 0] >= 0) & (r > 0)).tolist():
            t2, e2, _ = _graze_py(q, dqs[seg], r[i], nrm[i], margins[k[i]], graze[k[i]], kin, pts, 1.0 - s, plane[k[i]], False)
            t[i] = max(t[i], t2)
            end[i] = max(end[i], e2)
        due_at[k] = s + t
        carry[k] = end
    S = rates.shape[0]
    while seg < S:
        if fresh:
            if not np.isfinite(ds_min[seg]):
                seg += 1
                continue
            r = rates[seg]
            with np.errstate(divide="ignore"):
                due_at[:] = np.where(r > 0, lb / np.where(r > 0, r, 1.0), np.inf)
            carry[:] = np.where(r > 0, lb - r, lb)
            s = 0.0
            fresh = False
        nxt = float(due_at.min())
        if nxt > 1.0:
            lb[:] = carry
            seg += 1
            fresh = True
            continue
        s = min(1.0, max(nxt, s + ds_min[seg]))
        q[:] = path[seg] + s * dqs[seg]
        m = 0
        for k in np.flatnonzero(due_at <= s).tolist():
            r = rates[seg, k]
            if plane[k, 3] > 0.0 and r > 0.0:
                t2, e2, g = _graze_py(q, dqs[seg], r, nrm[0], margins[k], graze[k], kin, pts, 1.0 - s, plane[k], True)
                if t2 > 0.0 and g >= PLANE_REFRESH * plane[k, 3]:
                    due_at[k] = s + t2
                    carry[k] = max(e2, g - r * (1.0 - s))
                    continue
            idx[m] = k
            m += 1
        if m:
            return seg, s, m
    return seg, s, 0


def _inlined_cache_dir() -> str | None:
    """Where numba caches :func:`_scan`: a folder named by a hash of the sources it is compiled
    from (this file and ``motion_bounds.py``, whose ``_graze`` it inlines). Numba rebuilds a cached
    function only when its own file changes, so an edit of ``motion_bounds.py`` alone would leave
    the old bound compiled in ``_scan``; with the hash in the folder's name it is compiled afresh.
    Under ``NUMBA_CACHE_DIR`` if set, else this package's ``__pycache__``; None (numba's own
    choice) where neither can be written."""
    import hashlib
    import os

    here = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    for name in ("scan.py", "motion_bounds.py"):
        with open(os.path.join(here, name), "rb") as f:
            h.update(f.read())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(here, "__pycache__")
    try:
        os.makedirs(base, exist_ok=True)
    except OSError:
        return None
    return os.path.join(base, f"scan-{h.hexdigest()[:16]}") if os.access(base, os.W_OK) else None


try:  # the advancement's per-step bookkeeping as one compiled loop (numba, optional: ``[fast]``)
    from numba import config as _numba_config
    from numba import njit

    from .motion_bounds import _graze

    _saved_cache_dir, _numba_config.CACHE_DIR = _numba_config.CACHE_DIR, (_inlined_cache_dir() or _numba_config.CACHE_DIR)

    @njit(cache=True, nogil=True)
    def _scan(lb, due_at, rates, ds_min, seg, s, fresh, idx, n, dist, margins, path, dqs, q,
              carry, nrm, graze, kin, pts, plane):  # pragma: no cover - compiled
        """Compiled :func:`_scan_py` (same arguments, same result)."""
        S, P = rates.shape
        for i in range(n):
            sl = dist[i] - margins[idx[i]]
            if sl <= 0.0:
                return seg, s, -1
        for i in range(n):
            k = idx[i]
            r = rates[seg, k]
            sl = dist[i] - margins[k]
            if r > 0:
                t = sl / r
                end = sl - r * (1.0 - s)
                if graze[k, 0] >= 0:
                    t2, e2, _ = _graze(q, dqs[seg], r, nrm[i], margins[k], graze[k], kin, pts, 1.0 - s, plane[k], False)
                    if t2 > t:
                        t = t2
                    if e2 > end:
                        end = e2
                due_at[k] = s + t
                carry[k] = end
            else:
                due_at[k] = np.inf
                carry[k] = sl
        while seg < S:
            if fresh:
                if not np.isfinite(ds_min[seg]):
                    seg += 1
                    continue
                for k in range(P):
                    r = rates[seg, k]
                    if r > 0:
                        due_at[k] = lb[k] / r
                        carry[k] = lb[k] - r
                    else:
                        due_at[k] = np.inf
                        carry[k] = lb[k]
                s = 0.0
                fresh = False
            nxt = np.inf
            for k in range(P):
                if due_at[k] < nxt:
                    nxt = due_at[k]
            if nxt > 1.0:
                for k in range(P):
                    lb[k] = carry[k]
                seg += 1
                fresh = True
                continue
            s = min(1.0, max(nxt, s + ds_min[seg]))
            for j in range(q.shape[0]):
                q[j] = path[seg, j] + s * dqs[seg, j]
            m = 0
            for k in range(P):
                if due_at[k] <= s:
                    r = rates[seg, k]
                    if plane[k, 3] > 0.0 and r > 0.0:
                        t2, e2, g = _graze(q, dqs[seg], r, nrm[0], margins[k], graze[k], kin, pts, 1.0 - s, plane[k], True)
                        if t2 > 0.0 and g >= PLANE_REFRESH * plane[k, 3]:
                            due_at[k] = s + t2
                            e1 = g - r * (1.0 - s)
                            carry[k] = e2 if e2 > e1 else e1
                            continue
                    idx[m] = k
                    m += 1
            if m:
                return seg, s, m
        return seg, s, 0
    _numba_config.CACHE_DIR = _saved_cache_dir  # only _scan is cached by its sources' hash
except ImportError:  # pragma: no cover - exercised where numba is absent
    _scan = _scan_py
