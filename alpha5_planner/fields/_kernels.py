"""Compiled pair bookkeeping for :class:`~alpha5_planner.fields.base.FieldState` (optional).

With numba installed (``pip install alpha5_planner[fast]``) the two bookkeeping steps of a field
update, choosing the candidate pairs from their lever bounds and settling the bounds after the
Coal call, run as two compiled loops instead of about fifteen small numpy calls; so do the
repulsion's value and wrenches (:func:`repulse`) and the gradient's assembly from the wrenches
(:func:`joint_gradient`). The arithmetic
is the numpy path's (bounds agree to the last bit or two, from summation order; the field values and
gradients are identical, which the tests check). Without numba,
``AVAILABLE`` is False and the numpy path runs.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised where numba is absent
    AVAILABLE = False


def _candidates_py(q, q_bound, lever, lever_max, bound, cutoffs, budget, flags, out_cand, out_toggle):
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

def _settle_py(q, q_bound, lever, bound, cut0, cutoffs, cand, n, d, out_inside):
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

def _repulse_py(dist, pa, po, aj, oj, is_self, normals, d0_o, d0_s, dl_o, dl_s, rho_min, gradient, wrench):
    """The repulsion of the active pairs (see :class:`~alpha5_planner.fields.repulsive.Repulsion`):
    returns U and, with ``gradient``, adds each pair's wrench ``(g, p x g)`` at its arm point to
    ``wrench[aj]`` (and the opposite at the other point of a self pair to ``wrench[oj]``).
    ``normals[i]`` is used for a pair in contact (distance <= 1e-9), where the witness points
    say nothing."""
    value = 0.0
    for i in range(dist.shape[0]):
        if is_self[i]:
            d0, dl = d0_s, dl_s
        else:
            d0, dl = d0_o, dl_o
        rho = dist[i] if dist[i] > rho_min else rho_min
        inv = 1.0 / rho - 1.0 / d0
        value += 0.5 * dl * inv * inv
        if not gradient:
            continue
        if dist[i] <= 1e-9:
            nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        else:
            nx, ny, nz = pa[i, 0] - po[i, 0], pa[i, 1] - po[i, 1], pa[i, 2] - po[i, 2]
            norm = np.sqrt(nx * nx + ny * ny + nz * nz)
            if norm > 0:
                nx, ny, nz = nx / norm, ny / norm, nz / norm
        coef = -dl * inv / (rho * rho)
        gx, gy, gz = coef * nx, coef * ny, coef * nz
        for side in range(2 if is_self[i] else 1):
            if side == 0:
                j, px, py, pz, sg = aj[i], pa[i, 0], pa[i, 1], pa[i, 2], 1.0
            else:
                j, px, py, pz, sg = oj[i], po[i, 0], po[i, 1], po[i, 2], -1.0
            hx, hy, hz = sg * gx, sg * gy, sg * gz
            wrench[j, 0] += hx
            wrench[j, 1] += hy
            wrench[j, 2] += hz
            wrench[j, 3] += py * hz - pz * hy
            wrench[j, 4] += pz * hx - px * hz
            wrench[j, 5] += px * hy - py * hx
    return value

def _joint_gradient_py(wrench, J, grad_q, out):
    """``out = grad_q + sum_j>=i+1 J[:, i] . wrench[j]`` (column i of the world Jacobian moves
    every body from joint i + 1 on)."""
    nq = out.shape[0]
    acc = np.zeros(6)
    for i in range(wrench.shape[0] - 1, 0, -1):
        for r in range(6):
            acc[r] += wrench[i, r]
        if i - 1 < nq:
            v = grad_q[i - 1]
            for r in range(6):
                v += J[r, i - 1] * acc[r]
            out[i - 1] = v
    return out

def _shifted_bounds_py(bound, lever, q, q_bound, out):
    """``out = bound - lever @ |q - q_bound|``: every pair's distance bound moved to ``q``."""
    nq = q.shape[0]
    for k in range(bound.shape[0]):
        shift = 0.0
        for j in range(nq):
            shift += lever[k, j] * abs(q[j] - q_bound[j])
        out[k] = bound[k] - shift
    return out

def _segment_certified_py(bounds_a, bounds_b, lever, q_a, q_b):
    """Whether every pair keeps ``bounds_a + bounds_b > lever @ |q_b - q_a|`` with both bounds positive."""
    nq = q_a.shape[0]
    for k in range(bounds_a.shape[0]):
        if not (bounds_a[k] > 0.0 and bounds_b[k] > 0.0):
            return False
        need = 0.0
        for j in range(nq):
            need += lever[k, j] * abs(q_b[j] - q_a[j])
        if not (bounds_a[k] + bounds_b[k] > need):
            return False
    return True


# compiled from the plain functions above (which mutation testing and the tests can also run as
# Python, with NUMBA_DISABLE_JIT=1); without numba the callers use their numpy path instead
if AVAILABLE:
    candidates = njit(cache=True, nogil=True)(_candidates_py)
    settle = njit(cache=True, nogil=True)(_settle_py)
    repulse = njit(cache=True, nogil=True)(_repulse_py)
    joint_gradient = njit(cache=True, nogil=True)(_joint_gradient_py)
    shifted_bounds = njit(cache=True, nogil=True)(_shifted_bounds_py)
    segment_certified = njit(cache=True, nogil=True)(_segment_certified_py)
