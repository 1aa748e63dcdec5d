"""A line search satisfying the strong Wolfe conditions (Nocedal and Wright, algorithms 3.5 and 3.6).

On ``phi(a) = U(q + a p)`` with ``phi'(a) = grad U(q + a p) . p``, a step ``a`` is accepted when

- Armijo (sufficient decrease): ``phi(a) <= phi(0) + c1 a phi'(0)``, and
- curvature (strong form):      ``|phi'(a)| <= c2 |phi'(0)|``

(which implies the weak curvature condition ``phi'(a) >= c2 phi'(0)``). Algorithm 3.5 brackets an
interval that contains such steps, growing the trial step; algorithm 3.6 ("zoom") shrinks the
bracket by interpolation. What the thesis got wrong (its section 3.4): it used the torque *vector*
in place of the directional derivative ``phi'(0) = grad U . p`` and compared successive torques,
so neither inequality tested what the conditions state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class LineSearchResult:
    """Accepted step ``alpha`` [rad] along the search direction, and the values there."""

    alpha: float
    phi: float  # phi(alpha) = U at the new point
    dphi: float  # phi'(alpha)
    phi0: float
    dphi0: float
    evaluations: int
    converged: bool  # both Wolfe conditions hold at alpha
    armijo: bool
    curvature: bool


def _cubic_min(a, fa, ga, b, fb, gb) -> float | None:
    """Minimiser of the cubic interpolating f and f' at a and b (N&W eq. 3.59), or None."""
    d1 = ga + gb - 3 * (fa - fb) / (a - b)
    disc = d1 * d1 - ga * gb
    if disc < 0:
        return None
    d2 = np.sign(b - a) * np.sqrt(disc)
    denom = gb - ga + 2 * d2
    if denom == 0:
        return None
    return b - (b - a) * (gb + d2 - d1) / denom


def wolfe_line_search(
    phi: Callable[[float], tuple[float, float]],
    phi0: float,
    dphi0: float,
    alpha0: float = 1.0,
    alpha_max: float = np.inf,
    c1: float = 1e-4,
    c2: float = 0.9,
    max_evaluations: int = 30,
    grow: float = 2.0,
) -> LineSearchResult:
    """Find a step satisfying the strong Wolfe conditions along a descent direction.

    Args:
        phi: ``a -> (phi(a), phi'(a))``.
        phi0, dphi0: ``phi(0)`` and ``phi'(0)`` (must be < 0: a descent direction).
        alpha0: first trial step; alpha_max: largest step allowed (e.g. to stay inside limits).
        c1, c2: ``0 < c1 < c2 < 1``.
    Returns the accepted step; if the budget runs out, the best Armijo step found
    (``converged=False``), or 0 if there is none.
    """
    if not (0 < c1 < c2 < 1):
        raise ValueError(f"Wolfe constants need 0 < c1 < c2 < 1, got c1={c1}, c2={c2}")
    if not dphi0 < 0:
        return LineSearchResult(0.0, phi0, dphi0, phi0, dphi0, 0, False, False, False)
    evals = 0
    best = (0.0, phi0, dphi0)

    def accept(a, fa, ga) -> LineSearchResult:
        arm = fa <= phi0 + c1 * a * dphi0
        cur = abs(ga) <= c2 * abs(dphi0)
        return LineSearchResult(a, fa, ga, phi0, dphi0, evals, arm and cur, arm, cur)

    def zoom(lo, flo, glo, hi, fhi, ghi) -> LineSearchResult:
        nonlocal evals, best
        while evals < max_evaluations:
            a = _cubic_min(lo, flo, glo, hi, fhi, ghi)
            left, right = min(lo, hi), max(lo, hi)
            if a is None or not (left + 0.1 * (right - left) <= a <= right - 0.1 * (right - left)):
                a = 0.5 * (lo + hi)  # bisection when interpolation is unsafe
            fa, ga = phi(a)
            evals += 1
            if fa > phi0 + c1 * a * dphi0 or fa >= flo:
                hi, fhi, ghi = a, fa, ga
            else:
                if fa < best[1]:
                    best = (a, fa, ga)
                if abs(ga) <= c2 * abs(dphi0):
                    return accept(a, fa, ga)
                if ga * (hi - lo) >= 0:
                    hi, fhi, ghi = lo, flo, glo
                lo, flo, glo = a, fa, ga
            if abs(hi - lo) < 1e-12:
                break
        return accept(*best) if best[0] > 0 else LineSearchResult(0.0, phi0, dphi0, phi0, dphi0, evals, False, False, False)

    a_prev, f_prev, g_prev = 0.0, phi0, dphi0
    a = min(alpha0, alpha_max)
    first = True
    while evals < max_evaluations:
        fa, ga = phi(a)
        evals += 1
        if fa > phi0 + c1 * a * dphi0 or (not first and fa >= f_prev):
            return zoom(a_prev, f_prev, g_prev, a, fa, ga)
        if fa < best[1]:
            best = (a, fa, ga)
        if abs(ga) <= c2 * abs(dphi0):
            return accept(a, fa, ga)
        if ga >= 0:
            return zoom(a, fa, ga, a_prev, f_prev, g_prev)
        if a >= alpha_max:  # cannot grow further: take the largest allowed step (Armijo holds)
            return accept(a, fa, ga)
        a_prev, f_prev, g_prev = a, fa, ga
        a = min(grow * a, alpha_max)
        first = False
    return accept(*best) if best[0] > 0 else LineSearchResult(0.0, phi0, dphi0, phi0, dphi0, evals, False, False, False)
