"""collision.py's path checks against an independent dense sampling: ``check_path`` (both modes),
``segment_clear`` (per-pair conservative advancement), ``densify``.

Pure and fast (no pty): part of the mutation-testing selection ``collision_paths`` in
scripts/mutate.py. Every verdict is compared with the distances of a fresh CollisionModel sampled
along the path at 0.5 mm of arm-point motion, not with the module's own bookkeeping.
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import REACH_BOUND, CollisionModel, densify
from alpha5_planner.exceptions import ConfigurationError
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.scene import Obstacle, Scene

D = np.radians
A, B = D([150, 150, 60, 0]), D([250, 150, 60, 0])
Q_FOLDED = D([5, 90, 125, 0])  # upper arm over the mounting tube: about 6.3 mm self clearance


def own_dense(path, step=0.0005):
    """Independent densification (own code): straight joint segments, <= step of arm-point motion."""
    out = [np.asarray(path[0], float)]
    for a, b in zip(path[:-1], path[1:]):
        n = int(np.ceil(np.abs(b - a).sum() * 0.5 / step)) + 1  # 0.5 m: a bound on any arm point's lever
        out += [a + s * (b - a) for s in np.linspace(0, 1, n + 1)[1:]]
    return out


def dense_min(robot, scene, path):
    fresh = CollisionModel(robot, scene)
    return min(fresh.min_distance(q) for q in own_dense(np.asarray(path, float)))


@pytest.fixture(scope="module")
def ball_scene(robot):
    ball = Kinematics(robot).update((A + B) / 2).frame_position("jaw_tip")  # in the way, half-way
    return Scene([Obstacle.sphere("ball", ball, 0.01)])


def test_densify_spacing_is_exactly_the_resolution_bound(robot):
    path = np.array([A, B, B, A])
    r = 0.002
    dense = densify(path, r)
    n1 = int(np.ceil(np.abs(B - A).sum() * REACH_BOUND / r))
    assert len(dense) == 1 + n1 + 1 + n1  # a zero-length segment adds its end once
    assert np.array_equal(dense[0], A) and np.allclose(dense[n1], B) and np.allclose(dense[-1], A)
    steps = np.abs(np.diff(dense, axis=0)).sum(axis=1) * REACH_BOUND
    assert steps.max() <= r + 1e-12 and steps[:n1].min() > r * (n1 - 1) / n1 - 1e-12
    assert np.array_equal(densify(A, r), A[None])  # one waypoint: itself
    assert len(densify(path, 0.004)) == 1 + 2 * int(np.ceil(np.abs(B - A).sum() * REACH_BOUND / 0.004)) + 1


def test_dense_check_reports_the_dense_minimum_and_stops_at_the_first_violation(robot, ball_scene):
    cm = CollisionModel(robot, ball_scene)
    near = A + 0.39 * (B - A)  # short of the ball (about 9 mm)
    res = cm.check_path([A, near], distances=True)
    assert res.ok and res.first_invalid is None and res.reason == ""
    ref = dense_min(robot, ball_scene, [A, near])
    assert ref - 0.0005 <= res.min_distance <= min(cm.min_distance(A), cm.min_distance(near)) + 1e-12
    assert abs(res.min_distance - ref) < 0.0005
    assert res.checked == len(densify(np.array([A, near]), 0.002))
    bad = cm.check_path([A, B], distances=True)
    assert not bad.ok and bad.reason == "collision"
    assert cm.min_distance(bad.first_invalid) <= 0.0 and bad.min_distance <= 0.0
    dense = densify(np.array([A, B]), 0.002)
    first = next(i for i, q in enumerate(dense) if cm.min_distance(q) <= 0.0)
    assert bad.checked == first + 1 and np.array_equal(bad.first_invalid, dense[first])
    # margin = -inf means "measure, never refuse": the dense mode
    m = cm.check_path([A, near], margin=-np.inf)
    assert m.ok and m.min_distance == res.min_distance and m.checked == res.checked
    # a coarser resolution checks fewer configurations
    assert cm.check_path([A, near], resolution=0.01, distances=True).checked == len(densify(np.array([A, near]), 0.01))


def test_dense_check_with_a_margin_refuses_where_the_distance_is_within_it(robot, ball_scene):
    cm = CollisionModel(robot, ball_scene)
    near = A + 0.39 * (B - A)
    d = dense_min(robot, ball_scene, [A, near])
    assert d > 0.004
    assert cm.check_path([A, near], margin=d - 0.002, distances=True).ok
    res = cm.check_path([A, near], margin=d + 0.002, distances=True)
    assert not res.ok and cm.min_distance(res.first_invalid) <= d + 0.002
    assert cm.check_path([A, near], margin=d - 0.002).ok  # the advancement agrees
    assert not cm.check_path([A, near], margin=d + 0.002).ok


def test_dense_check_with_a_self_margin_cap_holds_self_pairs_to_the_cap_only(robot):
    capped = CollisionModel(robot, Scene(), self_margin_cap=0.002)
    plain = CollisionModel(robot, Scene())
    d_self = plain.min_distance(Q_FOLDED)
    assert 0.004 < d_self < 0.01
    path = [Q_FOLDED, Q_FOLDED + D([10, 0, 0, 0])]
    r = capped.check_path(path, margin=0.01, distances=True)  # margin above the cap: per-pair margins
    assert r.ok and r.min_distance == pytest.approx(dense_min(robot, None, path), abs=0.0005)
    assert not plain.check_path(path, margin=0.01, distances=True).ok
    assert not capped.check_path(path, margin=0.0, distances=True).ok is False
    assert not capped.check_path(path, margin=d_self + 0.001, distances=True).ok is False
    # an obstacle keeps the full margin under the cap
    kin = Kinematics(robot)
    fish = Scene([Obstacle.point("fish", kin.update(Q_FOLDED).frame_position("jaw_tip") + [0, 0, 0.008])])
    cf = CollisionModel(robot, fish, self_margin_cap=0.002)
    d_fish = min(cf.distances(Q_FOLDED).distance[[i for i, p in enumerate(cf.pairs) if p.kind == "obstacle"]])
    assert 0.002 < d_fish < 0.01
    bad = cf.check_path([Q_FOLDED, Q_FOLDED], margin=0.01, distances=True)
    assert not bad.ok and bad.checked == 1
    assert not cf.check_path([Q_FOLDED, Q_FOLDED], margin=0.01).ok


def test_check_path_outside_the_limits_says_so_without_checking(robot):
    cm = CollisionModel(robot, Scene())
    out = np.array(A)
    out[3] = robot.q_max[3] + 0.01
    for distances in (False, True):
        r = cm.check_path([A, out], distances=distances)
        assert not r.ok and r.reason == "outside joint limits" and r.checked == 0
        assert np.array_equal(r.first_invalid, out) and np.isnan(r.min_distance)


@pytest.mark.parametrize("bad", [np.zeros((3, 3)), np.zeros((2, 4, 1)), [[0, 0, 0, np.nan]], [[0, 0, 0, np.inf]], "abc"])
def test_check_path_refuses_a_malformed_path(robot, bad):
    cm = CollisionModel(robot, Scene())
    with pytest.raises(ConfigurationError, match="path|q must"):
        cm.check_path(bad)


def test_one_waypoint_path_is_one_boolean_query(robot, ball_scene):
    cm = CollisionModel(robot, ball_scene)
    r = cm.check_path([A])
    assert r.ok and r.checked == 1 and r.first_invalid is None and r.reason == "" and np.isnan(r.min_distance)
    mid = (A + B) / 2
    assert cm.in_collision(mid)
    r = cm.check_path(mid)
    assert not r.ok and r.reason == "collision" and np.array_equal(r.first_invalid, mid) and r.checked == 1
    d = cm.min_distance(A)
    assert cm.check_path([A], margin=d - 1e-4).ok and not cm.check_path([A], margin=d + 1e-4).ok


def test_advancement_verdict_counts_segments_and_names_a_violating_configuration(robot, ball_scene):
    cm = CollisionModel(robot, ball_scene)
    near = A + 0.39 * (B - A)
    r = cm.check_path([A, near, A, near])
    assert r.ok and r.checked == 3 and r.first_invalid is None and r.reason == "" and np.isnan(r.min_distance)
    r = cm.check_path([A, near, B])
    assert not r.ok and r.checked == 2 and r.reason == "collision" and cm.min_distance(r.first_invalid) <= 0.0


def test_segment_clear_agrees_with_the_dense_minimum_either_side_of_the_margin(robot, ball_scene):
    cm = CollisionModel(robot, ball_scene)
    for frac in (0.2, 0.35, 0.39):
        b = A + frac * (B - A)
        d = dense_min(robot, ball_scene, [A, b])
        assert d > 0.002
        ok, bad = cm.segment_clear(A, b, margin=d - 0.001)
        assert ok and bad is None
        ok, bad = cm.segment_clear(A, b, margin=d + 0.001)
        assert not ok and cm.min_distance(bad) <= d + 0.001 + 1e-12
        # the violating configuration lies on the segment
        s = np.dot(bad - A, b - A) / np.dot(b - A, b - A)
        assert -1e-9 <= s <= 1 + 1e-9 and np.allclose(bad, A + s * (b - A), atol=1e-9)


def test_segment_clear_from_a_start_inside_the_margin_returns_the_start(robot, ball_scene):
    cm = CollisionModel(robot, ball_scene)
    d = cm.min_distance(A)
    short = A + D([0.25, 0, 0, 0])  # too short for the midpoint query: the advancement starts at A
    ok, bad = cm.segment_clear(A, short, margin=d + 1e-4)
    assert not ok and np.array_equal(bad, A)
    ok, bad = cm.segment_clear(A, A + D([5, 0, 0, 0]), margin=d + 1e-4)  # long: its midpoint is tried first
    assert not ok and np.allclose(bad, A + D([2.5, 0, 0, 0]))
    ok, bad = cm.segment_clear(A, A, margin=d - 1e-4)  # zero length, clear
    assert ok and bad is None
    ok, bad = cm.segment_clear(A, A, margin=d + 1e-4)
    assert not ok and np.array_equal(bad, A)


def test_a_thin_obstacle_between_samples_of_a_short_segment_is_found(robot):
    """A segment short enough to skip the midpoint query: the advancement alone must find a thin
    obstacle the jaws sweep through (a 1 mm sphere at the middle of the sweep)."""
    kin = Kinematics(robot)
    b = A + D([0.25, 0, 0, 0])  # about 1.6 mm of arm-point travel, < 8 * min_step * ... bound
    assert np.abs(b - A).sum() * REACH_BOUND <= 8 * 5e-4
    mid = kin.update((A + b) / 2).frame_position("jaw_tip")
    scene = Scene([Obstacle.sphere("pin", mid, 0.0004)])
    cm = CollisionModel(robot, scene)
    assert dense_min(robot, scene, [A, b]) <= 0.0
    ok, bad = cm.segment_clear(A, b)
    assert not ok and cm.min_distance(bad) <= 0.0
    assert not cm.check_path([A, b]).ok


def test_slack_is_carried_over_vertices_without_missing_a_contact(robot, ball_scene):
    """Many short segments into the ball: the verdict and the first violation match the dense check."""
    cm = CollisionModel(robot, ball_scene)
    path = A + np.linspace(0, 1, 41)[:, None] * (B - A)
    r = cm.check_path(path)
    assert not r.ok and cm.min_distance(r.first_invalid) <= 0.0
    d = CollisionModel(robot, ball_scene).check_path(path, distances=True)
    assert not d.ok
    # the first violation found is the midpoint of the first segment whose midpoint collides (the
    # coarse pass), no later than half a segment after the dense check's first contact
    s_adv = np.dot(r.first_invalid - A, B - A) / np.dot(B - A, B - A)
    s_dense = np.dot(d.first_invalid - A, B - A) / np.dot(B - A, B - A)
    assert s_adv <= s_dense + 0.5 / 40 + 1e-9
    clear = path[:16]
    assert dense_min(robot, ball_scene, clear) > 0.001
    assert cm.check_path(clear, margin=0.0).ok
