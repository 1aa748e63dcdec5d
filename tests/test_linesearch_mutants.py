"""The line search's bracket cases one by one, each on a function built to reach it (issue 16).

``test_closed_forms.py`` checks that every returned step obeys the Wolfe conditions; a mutant that
only changes *which* trial steps are taken (the zoom's Armijo test, the bracket's orientation, the
safeguard region of the interpolation, the cubic's zero denominator) returns a good step just the
same. Here the trial steps themselves are asserted, each worked out in the test from the function's
closed form (quadratics, whose cubic interpolation is exact, and a quartic whose interpolating
cubic is solved here with numpy, not with the module's ``_cubic_min``).
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.search import wolfe_line_search
from alpha5_planner.search.linesearch import _cubic_min


def _quadratic(a_star: float, s: float):
    """phi(a) = s (1 - a + a^2 / (2 a*)): phi(0) = s, phi'(0) = -s, minimum at a*."""
    k = 1.0 / (2.0 * a_star)
    calls: list[float] = []

    def phi(a):
        calls.append(float(a))
        return s * (1 - a + k * a * a), s * (-1 + 2 * k * a)

    return phi, calls


def _hermite_minimiser(a, fa, ga, b, fb, gb) -> float:
    """The local minimiser of the cubic with values and slopes (fa, ga) at a and (fb, gb) at b."""
    h = b - a
    c2, c3 = np.linalg.solve([[h**2, h**3], [2 * h, 3 * h**2]], [fb - fa - ga * h, gb - ga])
    roots = np.roots([3 * c3, 2 * c2, ga]).real
    (x,) = [x for x in roots if 6 * c3 * x + 2 * c2 > 0]
    return float(a + x)


def test_zoom_refuses_a_decrease_short_of_armijo_scaled_by_the_slope():
    """phi = 3 (1 - a + a^2), c1 = 0.6: Armijo holds only for a <= 0.4. The first step (1.0) fails
    it; the zoom's exact interpolation gives the minimiser 0.5, a decrease (2.25 < 3) but short of
    Armijo's 3 - 3 * 0.6 * 0.5 = 2.1, though its slope is 0: it becomes the bracket's high end, and
    the bisection 0.25 (phi 2.4375 <= 2.55, slope -1.5) is accepted. A test scaled by 1/phi'(0)
    instead of phi'(0) (3 - 0.1) would take 0.5."""
    phi, calls = _quadratic(0.5, 3.0)
    r = wolfe_line_search(phi, 3.0, -3.0, alpha0=1.0, c1=0.6, c2=0.9)
    assert calls[0] == 1.0 and calls[1] == pytest.approx(0.5, abs=1e-12) and calls[2] == 0.25
    assert len(calls) == 3 == r.evaluations
    assert r.alpha == 0.25 and r.phi == 3 * (1 - 0.25 + 0.25**2) and r.dphi == -1.5
    assert r.armijo and r.curvature and r.converged


def test_zoom_keeps_the_side_of_the_bracket_where_the_slope_changes_sign():
    """phi = 1 - a + a^4 (minimum at 4^(-1/3) = 0.63), c2 = 0.1, first step 0.9: Armijo holds, the
    slope there is +1.916 (too steep), so the zoom starts with lo = 0.9 > hi = 0. Its first point,
    the interpolating cubic's minimiser 0.6057, is lower than phi(0.9) and still slopes down
    (-0.111, too steep): the minimum lies between it and 0.9, so the bracket becomes [0.6057, 0.9]
    and every later trial lies in it (a bracket update that lost its orientation keeps [0, 0.6057],
    where phi only rises away from the minimum)."""
    calls: list[float] = []

    def phi(a):
        calls.append(float(a))
        return 1 - a + a**4, -1 + 4 * a**3

    a0 = 0.9
    f0, g0 = 1 - a0 + a0**4, -1 + 4 * a0**3
    a1 = _hermite_minimiser(a0, f0, g0, 0.0, 1.0, -1.0)
    g1 = -1 + 4 * a1**3
    assert 0.1 * a0 <= a1 <= 0.9 * a0 and 1 - a1 + a1**4 < f0 and -1.0 < g1 < -0.1 and g0 > 0.1  # the case
    r = wolfe_line_search(phi, 1.0, -1.0, alpha0=a0, c2=0.1)
    assert calls[0] == a0 and calls[1] == pytest.approx(a1, abs=1e-9)
    assert len(calls) > 2 and all(a1 - 1e-12 <= a <= a0 for a in calls[2:]), calls
    assert calls[2] == pytest.approx(0.5 * (a1 + a0), abs=1e-12)  # the new cubic's minimiser is < 0.1 of the way in: bisection
    assert a1 < r.alpha < a0 and abs(-1 + 4 * r.alpha**3) <= 0.1 and r.converged


@pytest.mark.parametrize("a_star_over_alpha0, c2, trials_over_alpha0", [
    # the bracket [0, alpha0] (lo = alpha0, Armijo held, the slope is too steep upwards): the
    # minimiser at 0.952 alpha0 is within 0.1 of the bracket's right end, so bisect; 0.5 alpha0 is
    # higher than alpha0 (the new hi), and a* is still within 0.1 of [0.5, 1]'s right end (0.95):
    # bisect again; 0.75 is higher too, and in [0.75, 1] a* is 0.81 of the way in: taken
    (1 / 1.05, 0.01, [1.0, 0.5, 0.75, 1 / 1.05]),
    # alpha0 and 2 alpha0 both meet Armijo but phi(2 alpha0) >= phi(alpha0): the bracket
    # [alpha0, 2 alpha0]; the minimiser 1.2 alpha0 is 0.2 of the way in: taken (slope 0)
    (1.2, 0.1, [1.0, 2.0, 1.2]),
    # 2 alpha0 is past the minimiser (slope up, too steep for c2) and lower than alpha0: the
    # bracket [alpha0, 2 alpha0] from the other side; the minimiser 1.8 alpha0 is 0.8 of the way in
    (1.8, 0.1, [1.0, 2.0, 1.8]),
    # the minimiser 1.04 alpha0: 0.04 of the way into [alpha0, 2 alpha0], bisect; 0.08 of the way
    # into [1, 1.5], bisect; 0.16 of the way into [1, 1.25]: taken
    (1.04, 0.01, [1.0, 2.0, 1.5, 1.25, 1.04]),
])
def test_the_zoom_interpolates_only_inside_the_middle_eight_tenths_of_the_bracket(a_star_over_alpha0, c2, trials_over_alpha0):
    """The quadratic's cubic interpolation is exact (its minimiser a*), so where a* falls in the
    bracket decides between interpolation and bisection, with the safeguard at 0.1 of the bracket's
    width from either end (N&W's "safeguarded" interpolation)."""
    alpha0 = 0.3
    a_star = a_star_over_alpha0 * alpha0
    phi, calls = _quadratic(a_star, 2.0)
    r = wolfe_line_search(phi, 2.0, -2.0, alpha0=alpha0, c2=c2)
    want = [t * alpha0 for t in trials_over_alpha0]
    np.testing.assert_allclose(calls, want, rtol=1e-12)
    assert r.alpha == pytest.approx(want[-1], rel=1e-12) and r.converged
    assert abs(-1 + r.alpha / a_star) <= c2  # the accepted step's slope, from the closed form


def test_cubic_step_with_a_unit_denominator_is_the_minimiser():
    """f = x^2 / 8 on [-1, 1]: d1 = 0, d2 = sqrt(-ga gb) = 1/4, the denominator gb - ga + 2 d2 is
    exactly 1 and the minimiser 0 (a denominator of 1 is not the degenerate case)."""
    assert _cubic_min(-1.0, 0.125, -0.25, 1.0, 0.125, 0.25) == 0.0
    assert _cubic_min(1.0, 0.125, 0.25, -1.0, 0.125, -0.25) == 0.0


def test_cubic_step_with_a_zero_denominator_is_refused():
    """f(0) = f(1) = 0 with f'(0) = 1 and f'(1) = -1: the interpolating cubic -x^2 + x has a maximum,
    no minimum; the denominator gb - ga + 2 sign(b - a) sqrt(d1^2 - ga gb) is -2 + 2 = 0: None."""
    assert _cubic_min(0.0, 0.0, 1.0, 1.0, 0.0, -1.0) is None
