"""Compiled pair bookkeeping for :class:`~alpha5_planner.fields.base.FieldState` (optional).

With numba installed (``pip install alpha5_planner[fast]``) the two bookkeeping steps of a field
update, choosing the candidate pairs from their lever bounds and settling the bounds after the
Coal call, run as two compiled loops instead of about fifteen small numpy calls. The arithmetic
is the numpy path's (bounds agree to the last bit or two, from summation order; the field values and
gradients are identical, which the tests check). Without numba,
``AVAILABLE`` is False and the numpy path runs.
"""

from __future__ import annotations

try:
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised where numba is absent
    AVAILABLE = False

if AVAILABLE:

    @njit(cache=True, nogil=True)
    def candidates(q, q_bound, lever, lever_max, bound, cutoffs, budget, flags, out_cand, out_toggle):
        """Pairs that may be inside their cutoff now; pairs whose active flag must flip.

        Returns ``(n_candidates, n_toggles)``, or ``(-1, 0)`` when no pair can have come within
        its cutoff (nothing to compute). ``flags`` is updated in place.
        """
        nq = q.shape[0]
        dq0 = 0.0
        for j in range(nq):
            dq0 += lever_max[j] * abs(q[j] - q_bound[j])
        if dq0 < budget:
            return -1, 0
        n = 0
        t = 0
        for k in range(bound.shape[0]):
            shift = 0.0
            for j in range(nq):
                shift += lever[k, j] * abs(q[j] - q_bound[j])
            m = bound[k] - shift <= cutoffs[k]
            if m:
                out_cand[n] = k
                n += 1
            if m != flags[k]:
                flags[k] = m
                out_toggle[t] = k
                t += 1
        return n, t

    @njit(cache=True, nogil=True)
    def settle(q, q_bound, lever, bound, cut0, cutoffs, cand, n, d, out_inside):
        """Shift every bound to ``q``, put in the computed distances, return (budget, n_inside)."""
        nq = q.shape[0]
        for k in range(bound.shape[0]):
            shift = 0.0
            for j in range(nq):
                shift += lever[k, j] * abs(q[j] - q_bound[j])
            bound[k] -= shift
        for i in range(n):
            bound[cand[i]] = d[i]
        for j in range(nq):
            q_bound[j] = q[j]
        budget = 1e300
        for k in range(bound.shape[0]):
            s = bound[k] - cut0[k]
            if s < budget:
                budget = s
        if budget < 0.0:
            budget = 0.0
        m = 0
        for i in range(n):
            if d[i] <= cutoffs[cand[i]]:
                out_inside[m] = i
                m += 1
        return budget, m
