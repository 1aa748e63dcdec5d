"""Shortcutting and smoothing: never longer, endpoints kept, collision-free under a dense check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from alpha5_planner.benchmark.queries import load_queries, load_scene
from alpha5_planner.collision import CollisionModel, densify
from alpha5_planner.exceptions import PlanningError
from alpha5_planner.planners import smoothing as S
from independent import path_is_free

import ompl  # noqa: E402,F401  (the dev extra installs it: a missing OMPL fails, never skips)
from alpha5_planner.planners.ompl_rrt import connect  # noqa: E402


@pytest.fixture(scope="module")
def clutter_case(robot):
    """A raw (unsimplified) RRT-Connect path through the clutter scene, collision-free."""
    scene = load_scene("clutter")
    cm = CollisionModel(robot, scene)
    qs = [q for q in load_queries(scenes=["clutter"]) if q.straight_line_collides][:2]
    paths = [connect(cm, q.start, q.goal, 5.0, np.random.default_rng(k), simplify=False) for k, q in enumerate(qs)]
    assert all(p is not None for p in paths)
    return scene, paths


def _dense_ok(robot, scene, path) -> bool:
    return path_is_free(robot, scene, path)  # tests/independent.py: not the code under test


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shortcut_never_lengthens_keeps_endpoints_and_stays_free(robot, clutter_case, seed):
    scene, paths = clutter_case
    cm = CollisionModel(robot, scene)
    for p in paths:
        out = S.shortcut(p, cm, np.random.default_rng(seed), iterations=40)
        assert np.array_equal(out[0], p[0]) and np.array_equal(out[-1], p[-1])
        assert S.path_length(out) <= S.path_length(p) + 1e-12
        assert S.path_length(out) < S.path_length(p)  # raw RRT paths always have slack
        assert _dense_ok(robot, scene, out)


def test_smooth_is_shorter_smoother_and_free(robot, clutter_case):
    scene, paths = clutter_case
    cm = CollisionModel(robot, scene)
    for p in paths:
        out = S.smooth(p, cm, np.random.default_rng(0), shortcut_iterations=40)
        assert np.array_equal(out[0], p[0]) and np.array_equal(out[-1], p[-1])
        assert S.path_length(out) <= S.path_length(p)
        assert S.smoothness(out) < S.smoothness(p)
        assert _dense_ok(robot, scene, out)
        assert S.min_clearance(out, cm) > 0.0


def test_shortcut_is_seeded(robot, clutter_case):
    scene, paths = clutter_case
    cm = CollisionModel(robot, scene)
    a = S.shortcut(paths[0], cm, np.random.default_rng(5), iterations=30)
    b = S.shortcut(paths[0], cm, np.random.default_rng(5), iterations=30)
    assert np.array_equal(a, b)


def test_round_corners_in_free_space_never_lengthens(robot):
    cm = CollisionModel(robot, None)
    zig = np.radians([[100, 100, 100, 0], [140, 120, 90, 40], [180, 100, 110, 0], [220, 120, 90, 40]])
    assert cm.check_path(zig).ok
    out = S.round_corners(zig, cm, rounds=3)
    assert np.array_equal(out[0], zig[0]) and np.array_equal(out[-1], zig[-1])
    assert S.path_length(out) < S.path_length(zig)
    assert S.smoothness(out) < S.smoothness(zig)
    assert path_is_free(robot, None, out)


def test_shortcut_rejects_a_cut_through_an_obstacle(robot):
    """Around the thesis's point obstacle the straight line collides: every cut must be refused
    that crosses it, so the shortened path stays free."""
    from alpha5_planner.scene import thesis_scene

    scene = thesis_scene()
    cm = CollisionModel(robot, scene)
    a, b = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([5.0, 195.0, 66.0, 0.0])
    assert not cm.check_path(np.array([a, b])).ok
    p = connect(cm, a, b, 5.0, np.random.default_rng(0), simplify=False)
    out = S.smooth(p, cm, np.random.default_rng(1))
    assert len(out) > 2  # it cannot collapse to the colliding straight line
    assert _dense_ok(robot, scene, out)


def test_metrics():
    p = np.array([[0.0, 0, 0, 0], [1.0, 0, 0, 0], [1.0, 1.0, 0, 0]])
    assert S.path_length(p) == pytest.approx(2.0)
    assert S.smoothness(np.array([[0.0, 0, 0, 0], [2.0, 0, 0, 0]])) == 0.0
    # one right-angle corner costs (pi/2)^2 / step
    assert S.smoothness(p, step=0.1) == pytest.approx((math.pi / 2) ** 2 / 0.1, rel=1e-6)
    # collinear vertices change nothing
    p2 = np.array([[0.0, 0, 0, 0], [0.5, 0, 0, 0], [1.0, 0, 0, 0], [1.0, 1.0, 0, 0]])
    assert S.smoothness(p2, step=0.1) == pytest.approx(S.smoothness(p, step=0.1))
    assert len(S.drop_collinear(p2)) == 3


def test_min_clearance_is_the_dense_minimum(robot):
    from alpha5_planner.scene import thesis_scene

    cm = CollisionModel(robot, thesis_scene())
    p = np.radians([[5.0, 90.0, 125.0, 0.0], [5.0, 120.0, 110.0, 0.0]])
    expected = min(cm.min_distance(q) for q in densify(p, 0.002))
    assert S.min_clearance(p, cm) == pytest.approx(expected)


def test_bad_paths_raise(robot):
    cm = CollisionModel(robot, None)
    with pytest.raises(PlanningError, match=r"\(N, 4\)"):
        S.shortcut(np.zeros((3, 3)), cm, np.random.default_rng(0))
    with pytest.raises(PlanningError, match="cut"):
        S.round_corners(np.zeros((3, 4)), cm, cut=0.7)


def test_vertex_reduction_certifies_the_jump_its_cheap_look_chose(robot, monkeypatch):
    """shortcut_vertices searches with cheap boolean looks along each candidate segment and
    certifies only the jump it settles on. Whatever the look says (here forced to "clear" and to
    "blocked" everywhere), the path it returns keeps the margin: a wrong "clear" on a segment
    through an obstacle is caught by the certified check and the detour is kept."""
    from alpha5_planner.scene import thesis_scene

    scene = thesis_scene()
    cm = CollisionModel(robot, scene)
    a, b = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([5.0, 195.0, 66.0, 0.0])  # test 4.4
    assert not cm.check_path(np.array([a, b]), margin=0.003).ok
    from alpha5_planner.planning import plan

    path = S.resample(plan(robot, scene, a, b, method="auto", seed=2).path, 0.05)  # certified at 3 mm, dense
    assert cm.check_path(path, margin=0.003).ok
    honest = S.shortcut_vertices(path, cm, margin=0.003)
    for look in (True, False):
        monkeypatch.setattr(S, "_probably_ok", lambda *args, look=look: look)
        out = S.shortcut_vertices(path, cm, margin=0.003)
        assert len(out) >= 3  # never the straight line through the obstacle
        assert path_is_free(robot, scene, out, margin=0.003)
        np.testing.assert_array_equal(out[0], a)
        np.testing.assert_array_equal(out[-1], b)
    monkeypatch.undo()
    assert S.path_length(honest) <= S.path_length(path) + 1e-9 and path_is_free(robot, scene, honest, margin=0.003)


def test_the_cheap_look_queries_midpoints_first_with_the_same_answer(robot, clutter_case):
    """``_probably_ok`` asks the same points as a walk along the segment (every i/n, 0 < i < n),
    midpoints first: on 200 random clutter segments its answer is the walk's, and over the
    segments that touch it needs fewer queries in all than the walk would."""
    scene, _ = clutter_case
    cm = CollisionModel(robot, scene)
    for n in (2, 3, 7, 32):
        t = S._coarse_to_fine(n)
        assert sorted(np.rint(t * n).astype(int).tolist()) == list(range(1, n))
        assert n < 3 or t[0] == (n // 2) / n
    rng = np.random.default_rng(5)
    calls = {"look": 0, "walk": 0}
    real = cm.in_collision

    def counting(key):
        def f(q, margin=0.0):
            calls[key] += 1
            return real(q, margin)
        return f

    touching = 0
    for _ in range(200):
        a, b = robot.random_q(rng, 2)
        cm.in_collision = counting("look")
        before = calls["look"]
        look = S._probably_ok(cm, a, b, 0.003)
        used = calls["look"] - before
        n = min(32, max(2, int(math.ceil(float(np.abs(b - a).sum()) * S.REACH_BOUND / 0.08))))
        walk, steps = True, 0
        for t in np.linspace(0.0, 1.0, n + 1)[1:-1]:
            steps += 1
            if real(a + t * (b - a), 0.003):
                walk = False
                break
        cm.in_collision = real
        assert look == walk
        if not walk:
            touching += 1
            calls["walk"] += steps
            calls["look_touching"] = calls.get("look_touching", 0) + used
    assert touching > 50
    assert calls["look_touching"] < calls["walk"]
