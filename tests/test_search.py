"""Wolfe line search, local-minimum detection and the random walk."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.search import ProgressMonitor, RiseCounter, random_walk, wolfe_line_search


def _quartic(a):
    return (a - 2.0) ** 4 + 0.5 * (a - 2.0) ** 2, 4 * (a - 2.0) ** 3 + (a - 2.0)


@pytest.mark.parametrize("alpha0", [0.01, 0.5, 1.0, 10.0])
def test_accepted_steps_satisfy_both_wolfe_inequalities(alpha0):
    f0, g0 = _quartic(0.0)
    r = wolfe_line_search(_quartic, f0, g0, alpha0=alpha0, c1=1e-4, c2=0.9)
    assert r.converged
    f, g = _quartic(r.alpha)
    assert f <= f0 + 1e-4 * r.alpha * g0  # Armijo
    assert abs(g) <= 0.9 * abs(g0)  # strong curvature
    assert g >= 0.9 * g0  # weak curvature


def test_line_search_respects_alpha_max_and_rejects_ascent():
    f0, g0 = _quartic(0.0)
    r = wolfe_line_search(_quartic, f0, g0, alpha0=0.1, alpha_max=0.3)
    assert 0 < r.alpha <= 0.3 and r.armijo
    r = wolfe_line_search(lambda a: (a, 1.0), 0.0, 1.0)  # not a descent direction
    assert r.alpha == 0.0 and not r.converged
    with pytest.raises(ValueError, match="0 < c1 < c2 < 1"):
        wolfe_line_search(_quartic, f0, g0, c1=0.9, c2=0.1)


def test_progress_monitor_fires_on_a_trap_not_on_progress():
    trap = ProgressMonitor(window=20, min_travel=0.02)
    q0 = np.zeros(4)
    fired = [trap.update(1.0 + 0.01 * (-1) ** k, q0 + 0.005 * (-1) ** k) for k in range(60)]
    assert any(fired) and not any(fired[:20])
    steady = ProgressMonitor(window=20, min_travel=0.02)
    assert not any(steady.update(10.0 - 0.01 * k, q0 + 0.01 * k) for k in range(500))
    slow_slide = ProgressMonitor(window=20, min_travel=0.02)  # U flat, but the arm keeps moving
    assert not any(slow_slide.update(1.0, q0 + 0.01 * k) for k in range(200))


def test_rise_counter_is_the_thesis_indicator():
    rc = RiseCounter(3)
    assert [rc.update(u) for u in [5, 4, 4.5, 4, 4.2, 3, 3.5]] == [False] * 6 + [True]
    rc.reset()
    assert not rc.update(10.0)


def test_random_walk_steps_and_limits(rng):
    lo, hi = np.zeros(4), np.full(4, 1.0)
    w = random_walk(np.full(4, 0.5), 0.1, 4, rng, lo, hi)
    assert w.shape == (4, 4)
    steps = np.abs(np.diff(np.vstack([np.full(4, 0.5), w]), axis=0))
    np.testing.assert_allclose(steps, 0.1)
    w = random_walk(np.zeros(4), 0.1, 50, rng, lo, hi)
    assert w.min() >= 0.0 and w.max() <= 1.0
