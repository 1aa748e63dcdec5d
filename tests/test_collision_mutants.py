"""The certified advancement step by step, and the path checks' edges (issue 16, key ``collision_paths``).

Most tests use a one-ball arm: a small sphere on the base joint at ``C`` from its axis, whose lever
bound ``C + R_BALL`` is within 0.1 % of how fast its distance to a point can really shrink, so the
advancement's certificate is tight. Against balls on the ball's circle the distance along the path
is a closed form, and the configurations where the advancement evaluates a pair are fixed by its
rule (advance to where some pair could first reach its margin, at least ``min_step`` of arm travel,
carry each pair's slack across vertices): they are recomputed here from the closed form
(``_expected_walk``) and compared with the ones the model evaluates, read off the geometry at each
pair computation. A walk that steps further than a certificate skips a thin obstacle; one that
steps shorter, or floors its step at another ``min_step``, evaluates elsewhere. The real arm's
tests check the verdict against the independent dense check of ``tests/independent.py``.

Every advancement test runs twice: with the compiled bookkeeping (``_scan``, numba) and with its
numpy twin forced into ``_advance`` (``_scan_py``, what runs without numba): the ``scan`` fixture
of ``conftest.py``.
"""

from __future__ import annotations

import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest

import alpha5_planner.collision.model as collision
from alpha5_planner.collision import REACH_BOUND, SUBSEGMENT, CollisionModel, densify
from alpha5_planner.exceptions import ConfigurationError
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.benchmark.queries import load_scene
from alpha5_planner.scene import Obstacle, Scene
from independent import path_clearance

C = 0.3  # the ball's centre from the base axis [m]
R_BALL = 0.00025  # its radius [m]
LEVER = C + R_BALL  # its lever bound for the base joint [m/rad]
MIN_STEP = 5e-4  # the advancement's default smallest advance [m of arm travel]
Q_REST = np.array([0.0, 1.5, 1.5, 1.0])  # the other joints (the ball's arm ignores them) [rad]


def _ball_arm(robot) -> pin.GeometryModel:
    gm = pin.GeometryModel()
    gm.addGeometryObject(pin.GeometryObject("ball", 1, robot.model.getFrameId("turret_link"),
                                            pin.SE3(np.eye(3), np.array([C, 0.0, 0.0])), coal.Sphere(R_BALL)))
    return gm


def centre(theta: float) -> np.ndarray:
    """The ball's centre at base angle theta (the base frame is the world turned by pi about z)."""
    return -C * np.array([np.cos(theta), np.sin(theta), 0.0])


def q_at(theta: float) -> np.ndarray:
    q = Q_REST.copy()
    q[0] = theta
    return q


def _ball_model(robot, pins):
    """The one-ball arm against balls ``pins = [(base angle or position, radius), ...]``."""
    obs = []
    for i, (where, r) in enumerate(pins):
        pos = centre(where) if np.isscalar(where) else np.asarray(where, float)
        obs.append(Obstacle.sphere(f"pin{i}", pos, r))
    cm = CollisionModel(robot, Scene(obs), arm_geometry=_ball_arm(robot), second_order=False)  # the first-order walk
    assert len(cm.pairs) == len(pins)
    np.testing.assert_allclose(cm.lever_bounds(), [[LEVER, 0, 0, 0]] * len(pins), rtol=1e-12)  # the setup
    return cm, [(np.asarray(o.position, float), o.geometry.radius) for o in obs]


def _slacks(theta, balls, margin):
    """Each pair's closed-form slack at base angle theta: |centre - ball| - r_ball - r - margin."""
    c = centre(theta)
    return np.array([np.linalg.norm(c - p) - R_BALL - r - margin for p, r in balls])


def _pieces(thetas):
    """The base-only path with every segment longer than SUBSEGMENT rad cut into equal pieces (the
    certified pass bounds its rates per piece; a piece's vertex is no evaluation)."""
    out = [float(thetas[0])]
    for a, b in zip(thetas[:-1], thetas[1:]):
        k = max(1, int(np.ceil(abs(b - a) / SUBSEGMENT)))
        out += [a + (i / k) * (b - a) for i in range(1, k)] + [float(b)]
    return out


def _expected_walk(thetas, balls, margin, min_step=MIN_STEP):
    """Where the certified advancement evaluates which pairs along the base-only path ``thetas``,
    from the closed-form slacks: ``(ok, bad angle, [(angle, pair), ...])``."""
    lb = _slacks(thetas[0], balls, margin)
    if lb.min() <= 0:
        return False, thetas[0], []
    if 2 * LEVER * np.abs(np.diff(thetas)).sum() < lb.min():
        return True, None, []  # no point moves half the smallest slack: certified at once
    walk = []
    pieces = _pieces(thetas)
    for t0, t1 in zip(pieces[:-1], pieces[1:]):
        D = abs(t1 - t0)
        if D == 0:
            continue  # a segment that does not move: every slack carried unchanged
        rate, ds = LEVER * D, min_step / (D * REACH_BOUND)  # slack lost per unit s; the floor in s
        due, s = lb / rate, 0.0  # where each pair's certificate ends on this segment
        while due.min() <= 1.0:
            s = min(1.0, max(due.min(), s + ds))
            th = t0 + s * (t1 - t0)
            sl = _slacks(th, balls, margin)
            now = np.flatnonzero(due <= s)  # every pair due here is computed, then settled
            walk += [(th, int(k)) for k in now]
            if np.any(sl[now] <= 0):
                return False, th, walk
            due[now] = s + sl[now] / rate
        lb = rate * (due - 1.0)  # slack at the vertex, certified
    return True, None, walk


def _recording(cm):
    """Record (base angle, pair) at every single-pair computation of the advancement."""
    seen = []
    real = cm._compute_pair

    def compute(gm, gd, k):
        x, y, _ = gd.oMg[cm.pairs[k].arm].translation
        seen.append((float(np.arctan2(-y, -x)) % (2 * np.pi), int(k)))
        return real(gm, gd, k)

    cm._compute_pair = compute
    return seen


def _assert_walk(seen, walk):
    assert [k for _, k in seen] == [k for _, k in walk]
    np.testing.assert_allclose([t for t, _ in seen], [t for t, _ in walk], rtol=0, atol=1e-9)


def _dense_min(thetas, balls, margin, step=1e-5):
    """The closed form sampled every 1e-5 rad (3 um of the ball's travel): the independent verdict."""
    out = np.inf
    for t0, t1 in zip(thetas[:-1], thetas[1:]):
        th = np.linspace(t0, t1, max(1, int(np.ceil(abs(t1 - t0) / step))) + 1)
        c = -C * np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=1)
        for p, r in balls:
            out = min(out, float((np.linalg.norm(c - p, axis=1) - R_BALL - r - margin).min()))
    return out


def test_the_ball_arm_is_where_its_closed_form_says(robot):
    cm, _ = _ball_model(robot, [(np.array([1.0, 1.0, 1.0]), 0.01)])
    kin = Kinematics(robot)
    for th in (0.0, 1.0, 2.5, 5.0):
        M = kin.update(q_at(th)).joint_placement(1)
        np.testing.assert_allclose(M.act(np.array([C, 0, 0])), centre(th), atol=1e-12)
        d = np.linalg.norm(centre(th) - np.ones(3)) - R_BALL - 0.01
        assert cm.min_distance(q_at(th)) == pytest.approx(d, abs=1e-12)


@pytest.mark.parametrize("t0, t1", [(0.5, 5.5), (2.0, 3.0), (5.5, 0.5)])
def test_a_thin_pin_met_only_between_evaluations_is_found_where_the_walk_says(robot, scan, t0, t1):
    """A 0.25 mm pin on the ball's circle 30 % of the way along a 5 rad (or 1 rad) sweep: the
    contact lasts 1 mm of the ball's 1.5 m (0.3 m) travel, far from the midpoint query. A step past
    a certificate, or a floor coarser than 0.5 mm of arm travel (the ball moves 0.33 mm per floor
    step), jumps over it."""
    th_pin = t0 + 0.3 * (t1 - t0)
    cm, balls = _ball_model(robot, [(th_pin, 0.00025)])
    thetas = [t0, t1]
    assert _dense_min(thetas, balls, 0.0) < -0.0004  # the pin is met ...
    assert _slacks((t0 + t1) / 2, balls, 0.0).min() > 0.05  # ... not at the midpoint
    ok_want, th_bad, walk = _expected_walk(thetas, balls, 0.0)
    assert not ok_want and len(walk) >= 3 and abs(th_bad - th_pin) < 0.5e-3 / C
    seen = _recording(cm)
    ok, bad = cm.segment_clear(q_at(t0), q_at(t1))
    assert not ok and bad[0] == pytest.approx(th_bad, abs=1e-9) and np.array_equal(bad[1:], Q_REST[1:])
    _assert_walk(seen, walk)
    assert cm.min_distance(bad) <= 0.0
    seen.clear()
    r = cm.check_path([q_at(t0), q_at(t1)])
    assert not r.ok and r.reason == "collision" and np.array_equal(r.first_invalid, bad)
    _assert_walk(seen, walk)


@pytest.mark.parametrize("t0, t1", [(0.5, 5.5), (2.0, 3.0)])
def test_a_pin_just_off_the_circle_is_certified_clear_with_the_floor_step(robot, scan, t0, t1):
    """The same pin 0.1 mm outside the ball's reach: clear (closed form) and certified clear; where
    the certificate gets shorter than the floor the walk samples at 0.5 mm of arm travel."""
    th_pin = t0 + 0.3 * (t1 - t0)
    where = centre(th_pin) * (C + R_BALL + 0.00025 + 0.0001) / C
    cm, balls = _ball_model(robot, [(where, 0.00025)])
    thetas = [t0, t1]
    assert 0.0000999 < _dense_min(thetas, balls, 0.0) < 0.00011
    ok_want, _, walk = _expected_walk(thetas, balls, 0.0)
    floor = MIN_STEP / REACH_BOUND
    gaps = np.diff([t0] + [t for t, _ in walk]) * np.sign(t1 - t0)
    assert ok_want and np.sum(np.isclose(gaps, floor, rtol=1e-9)) >= 3  # the floor binds near the pin
    seen = _recording(cm)
    assert cm.segment_clear(q_at(t0), q_at(t1)) == (True, None)
    _assert_walk(seen, walk)
    seen.clear()
    assert cm.check_path([q_at(t0), q_at(t1)]).ok
    _assert_walk(seen, walk)


@pytest.mark.parametrize("thetas", [(2.3, 2.7), (2.0, 3.0), (1.0, 4.0)])
def test_the_walk_restarts_at_every_piece_of_a_long_segment(robot, scan, thetas):
    """The certified pass cuts a segment into pieces of at most SUBSEGMENT rad (0.5) and bounds the
    rates per piece: a pin 0.05 mm off the ball's reach at 2.5, where the walk samples at the floor
    step, is passed with an evaluation at the vertex of two pieces when there is one (2.0 -> 3.0:
    two pieces; 1.0 -> 4.0: six), none on a segment of one piece (2.3 -> 2.7)."""
    cm, balls = _ball_model(robot, [(centre(2.5) * (C + 0.00055) / C, 0.00025)])
    ok_want, _, walk = _expected_walk(list(thetas), balls, 0.0)
    at_vertex = any(abs(t - 2.5) < 1e-12 for t, _ in walk)
    assert ok_want and at_vertex == (thetas != (2.3, 2.7))
    seen = _recording(cm)
    assert cm.segment_clear(q_at(thetas[0]), q_at(thetas[1])) == (True, None)
    _assert_walk(seen, walk)


@pytest.mark.parametrize("thetas, th_pin", [((0.2, 3.0, 2.7), 2.9), ((0.2, 3.0, 3.4), 3.37)])
def test_a_path_cut_into_pieces_is_the_same_path(robot, scan, thetas, th_pin):
    """A long segment (cut into six pieces) and a short one after it: the pieces end where the
    path does and its last vertex stays in its place (a thin pin only the path's own vertices
    reach, 2.9 before turning back to 2.7, 3.37 after going on to 3.4, is found where the walk says)."""
    cm, balls = _ball_model(robot, [(th_pin, 0.00025)])
    assert _dense_min(list(thetas), balls, 0.0) < -0.0004
    ok_want, th_bad, walk = _expected_walk(list(thetas), balls, 0.0)
    assert not ok_want and abs(th_bad - th_pin) < 0.5e-3 / C
    seen = _recording(cm)
    r = cm.check_path([q_at(t) for t in thetas])
    assert not r.ok and r.first_invalid[0] == pytest.approx(th_bad, abs=1e-9)
    _assert_walk(seen, walk)


@pytest.mark.parametrize("ratio", [1.25, 0.4])
def test_a_move_shorter_than_half_the_smallest_slack_is_certified_without_a_walk(robot, scan, ratio):
    """No point of the ball moves more than LEVER * |dtheta|, and a pair's distance changes by at
    most twice its shapes' travel: a move with 2 LEVER |dtheta| = least slack / 1.25 is certified
    with no pair computed; one with 2 LEVER |dtheta| = 2.5 x the least slack is walked (its
    certificate ends at 0.8 of the way: one evaluation)."""
    cm, balls = _ball_model(robot, [(2.0, 0.00025)])
    least = _slacks(3.0, balls, 0.0).min()
    thetas = [3.0, 3.0 + least / (2 * LEVER * ratio)]  # away from the pin
    ok_want, _, walk = _expected_walk(thetas, balls, 0.0)
    assert ok_want and len(walk) == (0 if ratio > 1 else 1)
    seen = _recording(cm)
    assert cm.segment_clear(q_at(thetas[0]), q_at(thetas[1])) == (True, None)
    _assert_walk(seen, walk)


@pytest.mark.parametrize("min_step", [2e-4, 2e-3])
def test_segment_clear_floors_its_steps_at_the_min_step_it_is_given(robot, scan, min_step):
    """``min_step`` reaches the walk: near a pin 0.05 mm off the ball's reach the steps are that long."""
    cm, balls = _ball_model(robot, [(centre(2.0) * (C + 0.00055) / C, 0.00025)])
    thetas = [1.0, 4.0]
    ok_want, _, walk = _expected_walk(thetas, balls, 0.0, min_step)
    gaps = np.diff([1.0] + [t for t, _ in walk])
    assert ok_want and np.sum(np.isclose(gaps, min_step / REACH_BOUND, rtol=1e-9)) >= 2
    seen = _recording(cm)
    assert cm.segment_clear(q_at(1.0), q_at(4.0), min_step=min_step) == (True, None)
    _assert_walk(seen, walk)


def test_slack_carried_across_vertices_keeps_the_walk_of_one_segment(robot, scan):
    """A sweep cut into segments of different lengths, one of them standing still, and a turn back:
    each pair's certificate continues across a vertex (its slack there is rate * (due - 1)), no pair
    is evaluated at a vertex it is certified past, and the pins are found or passed as the closed
    form says; three pins make three pairs, evaluated each when its own certificate ends."""
    pins = [(1.3, 0.00025), (3.9, 0.00025), (centre(2.6) * 1.2, 0.01)]  # the last one 6 cm off the circle
    cm, balls = _ball_model(robot, pins)
    clear = [0.2, 0.9, 1.25, 1.25, 0.4, 1.0]  # up to 1.25, short of pin0 (at 1.3), and back
    ok_want, _, walk = _expected_walk(clear, balls, 0.0)
    assert ok_want and _dense_min(clear, balls, 0.0) > 0.01
    assert {k for _, k in walk} >= {0, 1}
    seen = _recording(cm)
    assert cm.check_path([q_at(t) for t in clear]).ok
    _assert_walk(seen, walk)
    through = [0.2, 0.9, 1.25, 1.25, 1.6, 2.0, 3.0, 3.5, 4.5]  # through pin0 (between vertices 1.25 and 1.6)
    ok_want, th_bad, walk = _expected_walk(through, balls, 0.0)
    assert not ok_want and abs(th_bad - 1.3) < 0.5e-3 / C
    seen.clear()
    r = cm.check_path([q_at(t) for t in through])
    assert not r.ok and r.first_invalid[0] == pytest.approx(th_bad, abs=1e-9)
    _assert_walk(seen, walk)


def test_the_margin_moves_the_certificate_ends(robot, scan):
    """With a margin of 2 cm every slack is 2 cm smaller: the walk ends where the closed form says,
    at the pin's 2 cm shell (the contact is not reached)."""
    cm, balls = _ball_model(robot, [(3.0, 0.00025)])
    thetas = [1.0, 4.5]
    ok_want, th_bad, walk = _expected_walk(thetas, balls, 0.02)
    assert not ok_want and _slacks(th_bad, balls, 0.0).min() > 0.019
    seen = _recording(cm)
    ok, bad = cm.segment_clear(q_at(1.0), q_at(4.5), margin=0.02)
    assert not ok and bad[0] == pytest.approx(th_bad, abs=1e-9)
    _assert_walk(seen, walk)


def test_segment_clear_defaults_to_margin_zero(robot, scan):
    cm, balls = _ball_model(robot, [(3.0, 0.00025)])
    assert _dense_min([1.0, 2.9], balls, 0.0) > 0.025
    assert cm.segment_clear(q_at(1.0), q_at(2.9)) == (True, None)


def test_a_configuration_exactly_at_the_margin_is_refused_in_every_mode(robot, scan):
    """Keeping a margin means distance > margin: a start exactly at it, the advancement's first
    (floor) evaluation exactly at it, and a dense sample exactly at it are each the violation."""
    cm, _ = _ball_model(robot, [(2.0, 0.00025)])
    a, b = q_at(1.9), q_at(1.9 + 0.005)  # towards the pin; 2.3 mm of arm travel: no midpoint query
    assert np.abs(b - a).sum() * REACH_BOUND <= 8 * MIN_STEP
    m = cm.min_distance(a)
    ok, bad = cm.segment_clear(a, b, margin=m)
    assert not ok and np.array_equal(bad, a)
    dq = b - a
    s1 = MIN_STEP / (np.abs(dq).sum() * REACH_BOUND)  # the first evaluation: the floor (the slack is tiny)
    q1 = a + s1 * dq
    m1 = cm.min_distance(q1)
    assert m1 < m and (m - m1) / (LEVER * abs(dq[0])) < s1  # the start's certificate ends before the floor
    ok, bad = cm.segment_clear(a, b, margin=m1)
    assert not ok and np.array_equal(bad, q1)
    r = cm.check_path([a, b], margin=m, distances=True)  # the dense mode: the first sample is the start
    assert not r.ok and r.checked == 1 and np.array_equal(r.first_invalid, a)


def test_a_dense_sample_exactly_at_the_margin_is_refused_under_a_self_margin_cap(robot):
    """The per-pair branch of the dense check (margin above the self cap) treats equality the same."""
    kin = Kinematics(robot)
    q = np.radians([5, 90, 125, 0])
    fish = Scene([Obstacle.point("fish", kin.update(q).frame_position("jaw_tip") + [0, 0, 0.008])])
    cm = CollisionModel(robot, fish, self_margin_cap=0.002)
    obst = [i for i, p in enumerate(cm.pairs) if p.kind == "obstacle"]
    m = float(cm.distance_values(q)[obst].min())
    assert m > 0.002
    away = q + np.radians([0, -3, 0, 0])
    assert cm.distance_values(away)[obst].min() > m
    r = cm.check_path([q, away], margin=m, distances=True)
    assert not r.ok and r.checked == 1 and np.array_equal(r.first_invalid, q)


def test_models_without_pairs_pass_every_path(robot, scan):
    """No pairs (no obstacles, no self pairs): nothing can collide, in either mode, with or without a
    self cap."""
    for cm in (CollisionModel(robot, Scene(), self_collision=False),
               CollisionModel(robot, Scene(), self_collision=False, self_margin_cap=0.001)):
        assert len(cm.pairs) == 0
        a, b = q_at(0.5), q_at(3.0)
        assert cm.segment_clear(a, b, margin=0.01) == (True, None)
        assert cm.check_path([a, b], margin=0.01).ok
        r = cm.check_path([a, b], margin=0.01, distances=True)
        assert r.ok and r.min_distance == np.inf and r.checked == len(densify(np.array([a, b])))


def test_the_coarse_pass_reports_the_first_colliding_midpoint(robot, scan):
    """Before the certified pass, every long segment's midpoint is queried, in order: a path whose
    first segment is clear and whose second has its midpoint on the pin is refused at that midpoint
    (not at the first contact of the walk)."""
    cm, balls = _ball_model(robot, [(3.0, 0.005)])
    path = [q_at(t) for t in (1.0, 2.0, 4.0)]  # the second segment's midpoint is the pin
    r = cm.check_path(path)
    assert not r.ok and np.array_equal(r.first_invalid, 0.5 * (path[1] + path[2]))
    assert _slacks(1.5, balls, 0.0).min() > 0.1  # the first segment's midpoint is clear


def test_the_coarse_pass_queries_the_quarters_of_long_segments_after_every_midpoint(robot, scan):
    """Segments longer than 40 min_steps of arm travel also get their quarters queried, after the
    midpoints of every segment: a pin at the second segment's 3/4 point is found there, one at the
    first segment's 1/4 point there even with a pin on a later vertex, and of pins at two
    segments' midpoints the first one."""
    for pins, path, want in [
        ([(3.5, 0.005)], (1.0, 2.0, 4.0), (2.0, 4.0, 0.75)),
        ([(1.5, 0.005), (3.0, 0.005)], (1.0, 3.0, 4.0), (1.0, 3.0, 0.25)),
        ([(3.5, 0.005), (1.5, 0.005)], (1.0, 2.0, 3.0, 4.0), (1.0, 2.0, 0.5)),
    ]:
        cm, _ = _ball_model(robot, pins)
        q_a, q_b = q_at(want[0]), q_at(want[1])
        r = cm.check_path([q_at(t) for t in path])
        assert not r.ok and np.array_equal(r.first_invalid, q_a + want[2] * (q_b - q_a)), (pins, path)


@pytest.mark.parametrize("travel_in_min_steps, at_quarter", [(40.5, True), (39.5, False)])
def test_segments_longer_than_forty_min_steps_get_the_quarter_queries(robot, scan, travel_in_min_steps, at_quarter):
    """A pin at the quarter point of a short sweep, clear of its midpoint: a segment longer than 40
    min_steps of arm travel is refused at the quarter (queried), a shorter one where the walk first
    meets the pin (before the quarter)."""
    a = q_at(2.0)
    b = q_at(2.0 + travel_in_min_steps * MIN_STEP / REACH_BOUND)
    quarter = a + 0.25 * (b - a)
    cm, balls = _ball_model(robot, [(quarter[0], 0.00025)])
    assert _slacks(0.5 * (a[0] + b[0]), balls, 0.0).min() > 0.002 and cm.in_collision(quarter)
    ok, bad = cm.segment_clear(a, b)
    assert not ok and cm.min_distance(bad) <= 0.0
    if at_quarter:
        assert np.array_equal(bad, quarter)
    else:
        assert bad[0] < quarter[0]


@pytest.mark.parametrize("travel_in_min_steps, at_midpoint", [(8.5, True), (7.5, False)])
def test_segments_longer_than_eight_min_steps_get_the_midpoint_query(robot, scan, travel_in_min_steps, at_midpoint):
    """A start inside the margin on a segment towards the pin: a segment longer than 8 min_steps of
    arm travel is refused at its midpoint (queried first), a shorter one at its start."""
    cm, _ = _ball_model(robot, [(2.0, 0.00025)])
    a = q_at(1.9)
    b = q_at(1.9 + travel_in_min_steps * MIN_STEP / REACH_BOUND)
    m = cm.min_distance(a) + 1e-6
    assert cm.in_collision(0.5 * (a + b), m)
    ok, bad = cm.segment_clear(a, b, margin=m)
    assert not ok and np.array_equal(bad, 0.5 * (a + b) if at_midpoint else a)


def test_real_arm_thin_pin_met_between_evaluations_agrees_with_the_independent_check(robot, scan):
    """The real arm swept 4.5 rad about its base: a 0.5 mm pin where the jaw tip passes 30 % of the
    way (far from the midpoint); and the same pin 3 cm farther out, clear. Verdicts against the
    independent dense check (a fresh model, every pair at 1 mm of arm travel or less)."""
    kin = Kinematics(robot)
    a = np.array([0.8, 1.2, 1.6, 1.0])
    b = a + np.array([4.5, 0, 0, 0])
    tip = kin.update(a + 0.3 * (b - a)).frame_position("jaw_tip")
    hit = Scene([Obstacle.sphere("pin", tip, 0.0005)])
    assert path_clearance(robot, hit, [a, b], 0.0005) < -0.0002
    cm = CollisionModel(robot, hit)
    ok, bad = cm.segment_clear(a, b)
    assert not ok and CollisionModel(robot, hit).min_distance(bad) <= 0.0
    s = (bad[0] - a[0]) / 4.5
    assert abs(s - 0.3) < 0.05 and np.allclose(bad, a + s * (b - a), atol=1e-12)
    radial = tip * np.array([1, 1, 0]) / np.linalg.norm(tip[:2])
    miss = Scene([Obstacle.sphere("pin", tip + radial * 0.03, 0.0005)])
    want = path_clearance(robot, miss, [a, b], 0.0005)
    assert 0.001 < want
    assert CollisionModel(robot, miss).segment_clear(a, b) == (True, None)


# -- the numpy twin of the bookkeeping, on exact cases ------------------------------------------


def test_the_twins_settle_and_walk_the_exact_cases_alike():
    """Both twins of the bookkeeping, step by step on a one-joint polyline 0 -> 1 -> 3 with two
    pairs, one of which does not move (rate 0), with no floating-point warnings:

    - a pair certified to exactly the segment's end (due == 1.0) is computed there (the bound
      allows the margin itself at 1, and distance == margin is a violation);
    - settled with slack 0.005 at a rate of 0.01 it is certified to s = 1.5: past the vertex, where
      its slack 0.01 * 0.5 is carried to the next segment (rate 0.02: due at 0.25, q = 1.5);
    - a floor step past the segment's end stops at 1.0 and computes every pair due by then;
    - a computed pair exactly at its margin ends the walk (n = -1)."""
    from alpha5_planner.collision import _scan, _scan_py
    from alpha5_planner.collision.motion_bounds import GRAZE_COLUMNS

    path = np.array([[0.0], [1.0], [3.0]])
    dqs = np.diff(path, axis=0)
    rates = np.array([[0.01, 0.0], [0.02, 0.0]])
    ds_min = np.array([0.1, 0.1])
    margins = np.array([0.002, 0.002])
    # no second-order bound (grazing kind -1): the first-order walk
    extra = (np.zeros((2, 3)), np.full((2, GRAZE_COLUMNS), -1.0), np.zeros((2, 12)), np.zeros((0, 3)), np.zeros((2, 4)))
    for f in (_scan, _scan_py):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            lb, due, idx, dist, q = np.array([0.01, 0.05]), np.empty(2), np.empty(2, np.int64), np.empty(2), np.empty(1)
            carry = np.empty(2)
            assert f(lb, due, rates, ds_min, 0, 0.0, True, idx, 0, dist, margins, path, dqs, q, carry, *extra) == (0, 1.0, 1)
            assert idx[0] == 0 and due[0] == 1.0 and due[1] == np.inf and q[0] == 1.0
            dist[0] = 0.002 + 0.005
            assert f(lb, due, rates, ds_min, 0, 1.0, False, idx, 1, dist, margins, path, dqs, q, carry, *extra) == (1, 0.25, 1)
            assert due[0] == 0.25 and lb[0] == pytest.approx(0.005, rel=1e-12) and lb[1] == 0.05 and q[0] == 1.5
            due[:] = [0.97, 0.99]
            assert f(lb, due, rates, ds_min, 0, 0.95, False, idx, 0, dist, margins, path, dqs, q, carry, *extra) == (0, 1.0, 2)
            assert sorted(idx[:2]) == [0, 1] and q[0] == 1.0
            dist[:2] = [0.01, 0.002]
            assert f(lb, due, rates, ds_min, 0, 1.0, False, idx, 2, dist, margins, path, dqs, q, carry, *extra)[2] == -1


# -- inputs -------------------------------------------------------------------------------------


def test_integer_paths_are_checked_as_radians_and_answered_as_floats(robot):
    """A path of integers is a path of radians; the violating configuration comes back as floats."""
    kin = Kinematics(robot)
    q = [3, 1, 1, 1]
    scene = Scene([Obstacle.sphere("s", kin.update(np.array(q, float)).frame_position("jaw_tip"), 0.02)])
    cm = CollisionModel(robot, scene)
    r = cm.check_path([q, q])  # a standing path (no midpoint query): the start is the violation
    assert not r.ok and r.first_invalid.dtype == np.float64 and np.array_equal(r.first_invalid, q)
    ok, bad = cm.segment_clear(q, q)
    assert not ok and bad.dtype == np.float64 and np.array_equal(bad, q)
    assert densify(np.array(q)).dtype == np.float64 and densify([q, [3, 1, 1, 2]]).dtype == np.float64


def test_densify_defaults_to_two_millimetres(robot):
    path = np.array([[0.5, 1.0, 1.0, 1.0], [2.0, 1.5, 1.0, 0.5]])
    n = int(np.ceil(np.abs(path[1] - path[0]).sum() * REACH_BOUND / 0.002))
    assert len(densify(path)) == n + 1 == len(densify(path, 0.002))


def test_check_path_says_what_was_wrong_with_a_path_that_is_not_numbers(robot):
    cm = CollisionModel(robot, Scene())
    with pytest.raises(ConfigurationError, match=r"q must be 4 numbers \(base, shoulder, elbow, wrist\) in radians, got 'abc'"):
        cm.check_path("abc")
    with pytest.raises(ConfigurationError, match=r"q must be 4 numbers .* got \[\[1, 2, 'x', 4\]\]"):
        cm.check_path([[1, 2, "x", 4]])


def test_a_path_outside_the_limits_is_refused_with_ok_false(robot):
    cm = CollisionModel(robot, Scene())
    out = np.array([0.5, 1.0, 1.0, robot.q_max[3] + 0.01])
    for distances in (False, True):
        r = cm.check_path([q_at(0.5), out], distances=distances)
        assert r.ok is False and r.reason == "outside joint limits"


def test_a_vertex_below_a_lower_limit_is_the_one_named(robot):
    """The lower limits are checked as the upper ones are: a later vertex 0.01 rad below the
    shoulder's lower limit is refused and named (not the first vertex); up to 1e-9 rad beyond a
    limit (a rounding's worth) is inside, both ends included."""
    cm = CollisionModel(robot, Scene())
    below = np.array([0.5, robot.q_min[1] - 0.01, 1.5, 1.0])
    for distances in (False, True):
        r = cm.check_path([q_at(0.5), q_at(1.0), below], distances=distances)
        assert r.ok is False and r.reason == "outside joint limits" and np.array_equal(r.first_invalid, below)
    edge = np.array([0.5, robot.q_min[1] - 1e-10, 1.5, 1.0])
    assert cm.check_path([edge, q_at(0.5)]).reason != "outside joint limits"
    low, high = q_at(0.5), q_at(0.5)
    low[1] = robot.q_min[1] - 1e-9  # the same float the check computes
    high[2] = robot.q_max[2] + 1e-9
    for q in (low, high):
        assert cm.check_path([q_at(0.5), q], distances=True).reason != "outside joint limits"
    low[1] = np.nextafter(low[1], -np.inf)
    assert cm.check_path([q_at(0.5), low]).reason == "outside joint limits"


def _shape_centre(cm: CollisionModel, q, name: str) -> np.ndarray:
    """World position of an arm shape's frame origin at ``q`` (from Pinocchio's placements)."""
    k = cm.geom_model.getGeometryId(name)
    cm.update(q)
    return np.array(cm.geom_data.oMg[k].translation)


# a configuration with the upper arm out from the base axis, and the two moves of the tests below
Q_UA = np.array([0.3, 1.9, 2.0, 0.5])
WRIST = np.array([0.0, 0.0, 0.0, 0.4])  # moves the forearm and the jaws, nothing before them
BASE = np.array([3.0, 0.0, 0.0, 0.0])  # swings everything round the base axis


@pytest.mark.parametrize("second_order", [False, True])
def test_a_pair_that_does_not_move_on_a_piece_is_not_computed_on_it(robot, scan, second_order):
    """A move of the wrist alone: the pairs of the shapes before it (upper arm, elbow) with the
    obstacles have rate 0 there (their distance cannot change), so they are certified for the whole
    piece from the start's distance and never computed on it, however near (slack under 1 m: a
    first-order due of slack / 1 would fall inside the piece); the jaws' pair, 6 mm from its
    sphere, is walked (with the second order it is certified from the start). With the second order
    the start hands every pair, the still ones included, to the bookkeeping as just computed: they
    are settled there with their rate 0."""
    probe = CollisionModel(robot)
    ua = _shape_centre(probe, Q_UA, "upper_arm_long")
    jaw = _shape_centre(probe, Q_UA + WRIST / 2, "jaw_fixed")
    out = np.array([jaw[0], jaw[1], 0.0]) / np.hypot(jaw[0], jaw[1])
    scene = Scene([Obstacle.sphere("by_upper_arm", ua + np.array([0.0, 0.0, 0.08]), 0.01),
                   Obstacle.sphere("by_jaws", jaw + 0.04 * out, 0.01)])
    cm = CollisionModel(robot, scene, second_order=second_order)
    rates = cm.lever_model().pair_rates(np.array([Q_UA, Q_UA + WRIST]), *cm._pair_idx)[0]
    still = {k for k, p in enumerate(cm.pairs) if p.kind == "obstacle" and rates[k] == 0.0}
    assert {"upper_arm_long", "elbow_housing"} <= {cm.pairs[k].arm_name for k in still}
    slack = cm.distance_values(Q_UA) - 0.003
    assert all(0.0 < slack[k] < 1.0 for k in still)
    calls = []
    real = cm._compute_pair
    cm._compute_pair = lambda gm, gd, k: (calls.append(k), real(gm, gd, k))[1]
    ok, _ = cm.segment_clear(Q_UA, Q_UA + WRIST, margin=0.003)
    assert ok and path_clearance(robot, scene, [Q_UA, Q_UA + WRIST], 0.0005) > 0.003
    assert not still & set(calls), [cm.pairs[k].arm_name for k in calls]
    if second_order:  # the still pairs are settled at the start with the others (rate 0 there)
        on_arm = {k for k in still if cm.pairs[k].arm_name in ("upper_arm_long", "elbow_housing")}
        assert on_arm and on_arm <= set(np.flatnonzero(cm._graze_table()[1]).tolist())
    else:
        assert calls


@pytest.mark.parametrize("second_order", [False, True])
def test_a_pair_still_on_the_first_piece_is_watched_on_the_next(robot, scan, second_order):
    """The wrist moves first (the upper arm's pairs stand still: rate 0, slack carried unchanged),
    then the base swings the upper arm through a small sphere at 0.87 of the swing (within the
    margin from 0.78 to 0.96: between the coarse pass's quarter points, and only for the upper
    arm). The slack carried from the first piece must start the second: the walk finds the sphere,
    as the independent dense check does. With the second order the still pairs are settled at the
    start (rate 0: their slack carried unchanged, whatever the second-order bound)."""
    q1 = Q_UA + WRIST
    probe = CollisionModel(robot)
    scene = Scene([Obstacle.sphere("on_the_arc", _shape_centre(probe, q1 + 0.87 * BASE, "upper_arm_long"), 0.003)])
    path = np.array([Q_UA, q1, q1 + BASE])
    assert path_clearance(robot, scene, path, 0.0005) < 0.0
    cm = CollisionModel(robot, scene, second_order=second_order)
    for q in (Q_UA, q1, *(q1 + f * BASE for f in (0.25, 0.5, 0.75, 1.0))):  # what the coarse pass sees
        assert not cm.in_collision(q, 0.003), q
    ok, bad = cm._advance(path, 0.003)
    assert not ok
    s = float((bad - q1)[0]) / BASE[0]  # where on the swing
    assert 0.75 < s < 0.97 and cm.min_distance(bad) <= 0.003 + 1e-9


@pytest.mark.parametrize("at", [0.38, 0.62])
def test_the_second_order_start_is_taken_where_the_path_starts(robot, scan, at):
    """A base swing whose jaws pass through a small sphere at 0.38 or 0.62 of the swing, both ends
    well clear: the certificates handed to the walk from the start's distances (second order
    included) must be those of the start configuration; evaluated anywhere else (the end, say,
    where the jaws move away from the sphere) they would certify past it. The walk finds it, as the
    independent dense check does."""
    probe = CollisionModel(robot)
    swing = np.array([2.0, 0.0, 0.0, 0.0])
    q0 = Q_UA
    scene = Scene([Obstacle.sphere("on_the_arc", _shape_centre(probe, q0 + at * swing, "jaw_fixed"), 0.003)])
    path = np.array([q0, q0 + swing])
    assert path_clearance(robot, scene, path, 0.0005) < 0.0
    cm = CollisionModel(robot, scene)
    for f in (0.0, 0.25, 0.5, 0.75, 1.0):  # the ends and what the coarse pass sees
        assert not cm.in_collision(q0 + f * swing, 0.003), f
    ok, bad = cm.segment_clear(q0, q0 + swing, margin=0.003)
    assert not ok and abs(float(bad[0] - q0[0]) / swing[0] - at) < 0.1


# -- the second-order certificate on the one-ball arm -------------------------------------------


def _ball_second_order(robot, obstacles):
    """The one-ball arm with the second-order (grazing) bound, against ``obstacles``."""
    cm = CollisionModel(robot, Scene(list(obstacles)), arm_geometry=_ball_arm(robot))
    rows, grazed = cm._graze_table()
    assert all(grazed)  # the ball moves with the base joint: every pair has a grazing row
    return cm


def _core(gap: float) -> Obstacle:
    """A sphere on the base axis at the ball's height, ``gap`` inside the ball's circle: the ball
    stays exactly ``gap`` from it at every base angle."""
    return Obstacle.sphere("core", [0.0, 0.0, centre(0.0)[2]], C - R_BALL - gap)


@pytest.mark.parametrize("gap", [0.001, 0.002])
def test_a_ball_sliding_round_a_sphere_is_certified_by_the_second_order_from_every_computation(robot, scan, gap):
    """The ball swung 3 rad (six pieces) round a sphere it stays ``gap`` from: its height above
    the tangent plane at the last computed point falls as ``gap - a t^2`` (no first-order term:
    the ball moves along the plane), so each Coal computation, and the start's distance with its
    normal, certifies at least ``sqrt(gap / LEVER)`` rad of the swing (0.058 rad for 1 mm) where
    the first-order bound certifies ``gap / LEVER`` (0.0033 rad): every computation, the first
    included, is that far from the last, and the swing costs about 3 / 0.058 computations, not
    the 900 of the first-order walk. A start whose pairs lose their normal, or a pair computed on
    the way that loses its own, is walked at the first-order pace."""
    t0, t1 = 0.2, 3.2
    cm = _ball_second_order(robot, [_core(gap)])
    cm1 = CollisionModel(robot, Scene([_core(gap)]), arm_geometry=_ball_arm(robot), second_order=False)
    for th in (t0, 1.0, t1):
        assert cm.distance_values(q_at(th))[0] == pytest.approx(gap, abs=1e-9)  # the closed form
    seen, seen1 = _recording(cm), _recording(cm1)
    assert cm.check_path([q_at(t0), q_at(t1)]).ok and cm1.check_path([q_at(t0), q_at(t1)]).ok
    reach = np.sqrt((gap - 1e-9) / LEVER)  # the second-order certificate of one computation [rad]
    steps = np.diff([t0] + [t for t, _ in seen])
    assert steps.min() >= 0.99 * reach, steps.min()
    assert len(seen) <= (t1 - t0) / reach + 1
    assert len(seen1) >= 0.95 * (t1 - t0) / (gap / LEVER) and len(seen1) > 15 * len(seen)


@pytest.mark.parametrize("t0, D, at", [(1.0, 0.5, 0.15), (1.0, -0.5, 0.15), (2.0, 0.4, 0.13)])
def test_the_second_order_start_is_that_of_the_start_configuration(robot, scan, t0, D, at):
    """A wall (half-space) the ball's circle dips 0.2 mm into just after the start (deepest at 13 or
    15 % of a one-piece swing, in it from about 4 % to 22 %: clear of the coarse pass's quarter
    points), the ball 0.3-0.6 mm from it at the start and moving towards it, and far from it,
    moving away, at the swing's end. The
    start's second-order certificate is that of the start: the walk meets the wall within one
    floor step of where the closed form enters it. (Taken at the swing's end, with the start's
    distance and the end's motion, it would certify the whole swing.)"""
    mu = t0 + at * D  # the ball is deepest in the wall here
    delta = 0.0002
    m = np.array([np.cos(mu), np.sin(mu), 0.0])  # m . centre(theta) = -C cos(theta - mu)
    cm = _ball_second_order(robot, [Obstacle.halfspace("wall", m, -C - R_BALL + delta)])
    th = np.linspace(t0, t0 + D, 40001)
    dist = C * (1.0 - np.cos(th - mu)) - delta  # the closed form
    for x in (t0, mu, t0 + D):
        assert cm.distance_values(q_at(x))[0] == pytest.approx(C * (1.0 - np.cos(x - mu)) - delta, abs=1e-9)
    entry = th[np.argmax(dist <= 0.0)]
    inside = (th[dist <= 0.0] - t0) / D
    assert dist[0] > 0.0001 and 0.02 < inside.min() and inside.max() < 0.23
    ok, bad = cm.segment_clear(q_at(t0), q_at(t0 + D))
    assert not ok and C * (1.0 - np.cos(bad[0] - mu)) - delta <= 0.0
    assert 0.0 <= (bad[0] - entry) * np.sign(D) <= MIN_STEP / REACH_BOUND + 1e-4


# -- the numpy twin walks the second-order paths as the compiled bookkeeping --------------------


def _scan_record(cm, path, margin, f):
    """Run ``cm._advance(path, margin)`` with the bookkeeping ``f`` and record, after each of its
    calls, what it returned and every array it updates in place (the certificates, the slack
    carried, the separating planes, the due pairs and the configuration)."""
    calls = []

    def recorded(lb, due_at, rates, ds_min, seg, s, fresh, idx, n, dist, margins, path, dqs, q,
                 carry, nrm, graze, kin, pts, plane):
        out = f(lb, due_at, rates, ds_min, seg, s, fresh, idx, n, dist, margins, path, dqs, q,
                carry, nrm, graze, kin, pts, plane)
        m = max(out[2], 0)
        calls.append((out[0], float(out[1]), out[2], np.sort(idx[:m]).tolist(),
                      *(np.array(a, dtype=float) for a in (lb, due_at, carry, plane, q))))
        return out

    with pytest.MonkeyPatch.context() as mp:  # as the scan fixture puts its bookkeeping in place
        mp.setattr(collision, "_scan", recorded)
        verdict = cm._advance(np.asarray(path, dtype=float), margin)
    return verdict, calls


def _second_order_walks(robot):
    """(model factory, path, margin): second-order walks of every kind the advancement meets."""
    probe = CollisionModel(robot)
    ua = _shape_centre(probe, Q_UA, "upper_arm_long")
    jaw = _shape_centre(probe, Q_UA + WRIST / 2, "jaw_fixed")
    out = np.array([jaw[0], jaw[1], 0.0]) / np.hypot(jaw[0], jaw[1])
    near = Scene([Obstacle.sphere("by_upper_arm", ua + np.array([0.0, 0.0, 0.08]), 0.01),
                  Obstacle.sphere("by_jaws", jaw + 0.04 * out, 0.01),
                  Obstacle.sphere("on_the_arc", _shape_centre(probe, Q_UA + WRIST + 0.87 * BASE, "upper_arm_long"), 0.003)])
    mu = 1.15
    wall = Obstacle.halfspace("wall", [np.cos(mu), np.sin(mu), 0.0], -C - R_BALL + 0.0002)
    walks = [
        (lambda: _ball_second_order(robot, [_core(0.001)]), [q_at(0.2), q_at(3.2)], 0.0),
        (lambda: _ball_second_order(robot, [_core(0.002), Obstacle.sphere("pin", centre(2.9), 0.00025)]), [q_at(0.2), q_at(1.4), q_at(3.4)], 0.0),
        (lambda: _ball_second_order(robot, [wall]), [q_at(1.0), q_at(1.5)], 0.0),
        # the wrist alone first (the upper arm's pairs stand still, rate 0), then the base
        (lambda: CollisionModel(robot, near), [Q_UA, Q_UA + WRIST, Q_UA + WRIST + BASE], 0.003),
    ]
    rng = np.random.default_rng(7)
    clutter = Scene(list(load_scene("clutter")) + list(load_scene("tank_corner")))
    cm = CollisionModel(robot, clutter)
    while len(walks) < 16:  # edges in clutter and against the tank's walls, valid at both ends
        a = robot.random_q(rng)
        b = np.clip(a + rng.normal(0.0, 0.5, 4), robot.q_min, robot.q_max)
        if cm.is_valid(a, 0.003) and cm.is_valid(b, 0.003):
            walks.append((lambda: CollisionModel(robot, clutter), [a, b], 0.003))
    return walks


def test_the_numpy_twin_walks_the_second_order_paths_as_the_compiled_bookkeeping(robot):
    """``_scan_py`` is ``_scan`` without numba: on second-order walks (the ball round a sphere and
    past a pin, the ball dipping into a wall, the real arm's wrist then base move past spheres,
    edges in clutter and against the tank's walls) the two stop at the same places, compute the
    same pairs, and leave the same certificates, carried slack and separating planes after every
    stop, with the same verdicts; the walks use the second order (pairs certified from kept planes
    or the second-order bound) and meet both verdicts."""
    assert hasattr(collision._scan, "py_func")
    verdicts = []
    for make, path, margin in _second_order_walks(robot):
        (ok_c, bad_c), rec_c = _scan_record(make(), path, margin, collision._scan)
        (ok_p, bad_p), rec_p = _scan_record(make(), path, margin, collision._scan_py)
        assert ok_c == ok_p and (bad_c is None) == (bad_p is None)
        if bad_c is not None:
            np.testing.assert_allclose(bad_p, bad_c, rtol=0, atol=1e-12)
        assert len(rec_c) == len(rec_p)
        for c, p in zip(rec_c, rec_p):
            assert c[:4] == p[:4] or (c[0], c[2], c[3]) == (p[0], p[2], p[3]) and c[1] == pytest.approx(p[1], abs=1e-12)
            for x, y in zip(c[4:], p[4:]):
                np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-15)
        verdicts.append(ok_c)
    assert True in verdicts and False in verdicts


def _refreshes(make, path, margin):
    """Walk ``path`` with the numpy twin and return, for each of its calls, its inputs (copies) and
    the pairs refreshed from their kept planes in it: ``(seg, s, k)`` of every refresh that held."""
    import alpha5_planner.collision.scan as scans  # where the numpy twin looks its bound up

    cm, calls, cur = make(), [], {}
    real_graze = scans._graze_py

    def graze(q, dq, r, nrm, mg, row, kin, pts, rest, plane_k, refresh):
        out = real_graze(q, dq, r, nrm, mg, row, kin, pts, rest, plane_k, refresh)
        if refresh and out[0] > 0.0 and out[2] >= collision.PLANE_REFRESH * plane_k[3]:
            plane, seg = cur["plane"], cur["seg"]
            k = (plane_k.__array_interface__["data"][0] - plane.__array_interface__["data"][0]) // plane.strides[0]
            calls[-1][1].append((seg, 1.0 - rest, int(k)))
        return out

    def recorded(*args):
        calls.append(([a.copy() if isinstance(a, np.ndarray) else a for a in args], []))
        cur["plane"], cur["seg"] = args[19], args[4]
        return collision._scan_py(*args)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scans, "_graze_py", graze)
        mp.setattr(collision, "_scan", recorded)
        cm._advance(np.asarray(path, dtype=float), margin)
    return calls


def test_a_pair_due_where_another_is_refreshed_from_its_plane_is_computed_there(robot):
    """At a stop where a pair is certified on from its kept separating plane (no Coal call), every
    other pair due there is still looked at there: one without a plane is computed at that stop,
    not a floor step later. The stops are those of real walks (the wrist-then-base move past three
    spheres, and edges in clutter) where a refresh held; a later pair without a kept plane is given
    the refreshed pair's certificate (shortened to end where that one ends: still a valid
    certificate, and the walk stops where it stopped), and the bookkeeping, compiled and numpy twin,
    must stop there and return that pair among those to compute, with the same state after. (No
    walk of the tests meets this by itself.)"""
    assert hasattr(collision._scan, "py_func")
    walks = _second_order_walks(robot)
    cases = 0
    for make, path, margin in [walks[3], *walks[5:12]]:
        for args, refreshed in _refreshes(make, path, margin):
            seg0, fresh, n = args[4], args[6], args[8]
            if fresh:  # a segment set up in the call resets every certificate: no shortening survives
                continue
            rates, plane, idx = args[2], args[19], args[7]
            computed, seen = idx[:n].tolist(), set()
            for seg, s, k in refreshed:
                if seg != seg0:
                    break
                again = k in seen
                seen.add(k)
                if again or k in computed:  # k's certificate at its stop is not the one it came in with
                    continue
                later = [j for j in range(k + 1, len(rates[seg])) if plane[j, 3] <= 0.0 and rates[seg, j] > 0.0
                         and j not in computed and args[1][j] > args[1][k]]
                if not later:
                    continue
                j = later[-1]
                outs = []
                for f in (collision._scan, collision._scan_py):
                    a = [x.copy() if isinstance(x, np.ndarray) else x for x in args]
                    a[1][j] = a[1][k]  # due where k is due: the same stops, and both due at k's refresh
                    out = f(*a)
                    outs.append((out, a))
                for (seg_r, s_r, m), a in outs:
                    assert (seg_r, m > 0) == (seg, True) and s_r == pytest.approx(s, abs=1e-9), (seg_r, s_r, m, s)
                    assert j in a[7][:m].tolist() and k not in a[7][:m].tolist()
                (oc, ac), (op, ap) = outs
                assert (oc[0], oc[2]) == (op[0], op[2]) and oc[1] == pytest.approx(op[1], abs=1e-12)
                assert sorted(ac[7][:oc[2]].tolist()) == sorted(ap[7][:op[2]].tolist())
                for x, y in zip((ac[0], ac[1], ac[14], ac[19], ac[13]), (ap[0], ap[1], ap[14], ap[19], ap[13])):
                    np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-15)
                cases += 1
                break  # one case a call
    assert cases >= 5, cases
