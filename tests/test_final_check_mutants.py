"""plan()'s own final check of a planner's path (issue 16, key ``final_check``): ``_final_check``,
``_near_pairs``, ``_reach_split``, ``_shape_reach`` in ``alpha5_planner/planning/core.py``.

The references are written out here: the verdict, the first failing sample, the samples checked
and the smallest distance of a fresh unculled :class:`CollisionModel` sampled with
``check_path(distances=True)``; the clearances of each kind as the minimum over the same samples
of fresh unculled models of the obstacles alone and of the arm alone; the crude reach bound of
the docstrings recomputed from the model (each arm shape's ball about the world origin: the
norms of its joint's placement and of those before it, its own placement offset, and its Coal
bounding box's centre and radius) and the pairs it keeps from the balls' distances to spheres
placed 0.1 mm either side of the bound. Each test takes well under a second.
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.planning import check as planning
from alpha5_planner.collision import CollisionModel, densify
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.planning import REACH_KEEP, _final_check, _near_pairs, _reach_split, _shape_reach
from alpha5_planner.scene import Obstacle, Scene

Q0 = np.radians([5.0, 90.0, 125.0, 0.0])
RES = 0.004  # [m] the check's resolution in these tests


def _ball_radii(robot) -> np.ndarray:
    """Each arm shape's reach from the world origin, as the docstring of ``_near_pairs`` says: its
    joint chain (:func:`_chains`), its placement offset and its bounding box."""
    out = []
    for g in robot.collision_model.geometryObjects:
        g.geometry.computeLocalAABB()
        box = float(np.linalg.norm(g.geometry.aabb_center)) + float(g.geometry.aabb_radius)
        out.append(float(np.linalg.norm(g.placement.translation)) + box)
    return _chains(robot) + np.array(out)


def _arm_radius(robot) -> float:
    """The whole arm's ball (``_reach_split``): every joint placement's norm plus the largest reach."""
    model = robot.model
    chain = sum(float(np.linalg.norm(model.jointPlacements[i].translation)) for i in range(1, model.njoints))
    return chain + max(_ball_radii(robot) - _chains(robot))


def _chains(robot) -> np.ndarray:
    model = robot.model
    out = []
    for g in robot.collision_model.geometryObjects:
        j, chain = int(g.parentJoint), 0.0
        while j != 0:
            chain += float(np.linalg.norm(model.jointPlacements[j].translation))
            j = int(model.parents[j])
        out.append(chain)
    return np.array(out)


def _reference(robot, scene, path, margin):
    """(verdict of a fresh unculled model's dense check, obstacle min, pair, q, self min, pair, q)."""
    pc = CollisionModel(robot, scene).check_path(path, resolution=RES, margin=margin, distances=True)
    qs = densify(np.asarray(path, float), RES)
    out = [pc]
    for cm in (CollisionModel(robot, scene, self_collision=False), CollisionModel(robot, Scene())):
        if not len(cm.pairs):
            out += [np.inf, None, None]
            continue
        d = np.array([cm.distance_values(q) for q in qs])
        i, k = np.unravel_index(int(np.argmin(d)), d.shape)
        out += [float(d[i, k]), (cm.pairs[k].arm_name, cm.pairs[k].other_name), qs[i]]
    return out


def _scene(robot) -> Scene:
    """Near the jaws on the way from Q0 (a small sphere, kept), one beyond the whole arm's reach
    (dropped whole) and one that only the long shapes can reach (dropped for the short ones)."""
    tip = Kinematics(robot).update(Q0 + np.array([0.3, 0.0, 0.0, 0.0])).frame_position("jaw_tip")
    return Scene([Obstacle.sphere("near", tip + np.array([0.0, 0.0, 0.03]), 0.01),
                  Obstacle.sphere("far", [1.5, 0.3, 0.2], 0.05),
                  Obstacle.box("mid", [0.0, 0.38, 0.1], [0.02, 0.02, 0.02])], name="final-check")


def test_shape_reach_is_the_placement_offset_plus_the_bounding_box_reach(robot):
    """Each arm shape's points stay within its placement offset plus its Coal bounding box's centre
    distance and radius of its joint's origin: the bound, and it holds for the box's corners."""
    for g in robot.collision_model.geometryObjects:
        g.geometry.computeLocalAABB()
        want = np.linalg.norm(g.placement.translation) + np.linalg.norm(g.geometry.aabb_center) + g.geometry.aabb_radius
        assert _shape_reach(g) == pytest.approx(want, rel=1e-12)
        lo, hi = np.asarray(g.geometry.aabb_local.min_), np.asarray(g.geometry.aabb_local.max_)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        world = corners @ np.asarray(g.placement.rotation).T + np.asarray(g.placement.translation)
        assert np.linalg.norm(world, axis=1).max() <= _shape_reach(g) + 1e-12


@pytest.mark.parametrize("keep", [REACH_KEEP, 0.03])
def test_near_pairs_keeps_exactly_the_pairs_whose_ball_comes_within_the_bound(robot, keep):
    """For each arm shape a sphere 0.1 mm inside the bound of its ball (kept for it and every shape
    with a larger ball) and one 0.1 mm outside (dropped for it): the pairs kept are exactly those
    the balls say, arm shape first in ``CollisionModel``'s order, on obstacles placed where the
    scene has them; the least ball distance of a left-out pair is reported."""
    radii = _ball_radii(robot)
    rng = np.random.default_rng(4)
    obs, want_d = [], {}
    for i, r in enumerate(radii):
        for side, delta in (("in", -1e-4), ("out", 1e-4)):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            name = f"{side}{i}"
            obs.append(Obstacle.sphere(name, (r + 0.01 + keep + delta) * u, 0.01))
            want_d[name] = r + keep + delta  # its centre's distance less its radius
    scene = Scene(obs)
    (model, data, gm, gd, names), dropped_lb = _near_pairs(robot, scene, keep)
    arm_names = [g.name for g in robot.collision_model.geometryObjects]
    ball = {}
    for o in obs:  # each shape's ball's distance to each sphere
        c = np.linalg.norm(o.position)
        for i, r in enumerate(radii):
            ball[(arm_names[i], o.name)] = c - r - 0.01
    arm_r = _arm_radius(robot)
    whole = {o.name: np.linalg.norm(o.position) - arm_r - 0.01 for o in obs}
    kept_obs = [o.name for o in obs if whole[o.name] <= keep]
    want = [(a, o) for a in arm_names for o in kept_obs if ball[(a, o)] <= keep]
    assert names == want and len(want) > len(radii)
    left = [ball[(a, o)] for a in arm_names for o in kept_obs if ball[(a, o)] > keep] + [whole[o] for o in whole if whole[o] > keep]
    assert dropped_lb == pytest.approx(min(left), abs=1e-9)
    # the obstacles are in its own geometry model where the scene has them: Coal's distances there
    # are those of a model of the whole scene
    full = CollisionModel(robot, scene, self_collision=False)
    index = {(p.arm_name, p.other_name): k for k, p in enumerate(full.pairs)}
    q = robot.random_q(rng)
    import pinocchio as pin

    pin.computeDistances(model, data, gm, gd, q)
    got = np.array([r.min_distance for r in gd.distanceResults])
    np.testing.assert_allclose(got, full.distance_values(q)[[index[n] for n in names]], atol=1e-9)


def test_near_pairs_of_an_empty_scene_has_no_pairs(robot):
    (model, data, gm, gd, names), dropped_lb = _near_pairs(robot, Scene(), REACH_KEEP)
    assert names == [] and dropped_lb == np.inf and gm.ngeoms == robot.collision_model.ngeoms


def test_reach_split_drops_only_what_the_whole_arm_ball_cannot_reach(robot):
    """The whole arm's ball (every joint placement's norm plus the largest shape reach) against
    spheres 0.1 mm either side of the bound: the scene without the outer ones, its name, its time and
    where its obstacles are at that time (a moving one included), and the least distance of what it
    dropped; a scene it drops nothing from is returned as it is."""
    R = _arm_radius(robot)
    obs = [Obstacle.sphere("in", [R + 0.01 + REACH_KEEP - 1e-4, 0.0, 0.0], 0.01),
           Obstacle.sphere("out", [0.0, R + 0.01 + REACH_KEEP + 1e-4, 0.0], 0.01),
           Obstacle.sphere("farther", [0.0, 0.0, -(R + 0.05 + 0.2)], 0.05),
           Obstacle.sphere("moving", [0.1, 0.1, 0.1], 0.01, velocity=[0.01, 0.0, 0.0])]
    scene = Scene(obs, name="split")
    scene.set_time(2.0)
    sub, lb = _reach_split(robot, scene, REACH_KEEP)
    assert sub is not scene and sub.names == ("in", "moving") and sub.name == "split" and sub.time == 2.0
    for n in sub.names:
        for a, b in zip(sub.pose(n), scene.pose(n)):
            np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(sub.pose("moving")[0], [0.12, 0.1, 0.1], atol=1e-12)
    assert lb == pytest.approx(REACH_KEEP + 1e-4, abs=1e-9)
    inside = Scene(obs[:1] + obs[3:])
    assert _reach_split(robot, inside, REACH_KEEP) == (inside, np.inf)
    assert _reach_split(robot, Scene(), REACH_KEEP)[1] == np.inf
    only_far = Scene(obs[2:3])
    sub, lb = _reach_split(robot, only_far, REACH_KEEP)
    assert len(sub) == 0 and lb == pytest.approx(0.2, abs=1e-9)


@pytest.mark.parametrize("margin", [0.0, 0.004])
def test_final_check_gives_the_reference_verdict_and_clearances(robot, margin):
    """A free path and one through the near sphere: the verdict, the samples checked, the first
    failing sample and the smallest distance of a fresh unculled model's dense check; for the free
    path the obstacle and self clearances, their pairs and where each was found."""
    scene = _scene(robot)
    free = np.array([Q0, Q0 + np.array([0.3, 0.0, 0.0, 0.0]), Q0 + np.array([0.3, -0.1, 0.05, 0.2])])
    tip = Kinematics(robot).update(Q0 + np.array([0.3, 0.0, 0.0, 0.0])).frame_position("jaw_tip")
    assert CollisionModel(robot, scene).min_distance(free[1]) > 0.005
    hit = Scene([Obstacle.sphere("near", tip, 0.01), *[scene.obstacle(n) for n in ("far", "mid")]], name="hit")
    for sc, path, ok in ((scene, free, True), (hit, free, False)):
        pc, clear = _final_check(robot, sc, path, RES, margin)
        ref, do, po, qo, ds, ps, qs_ = _reference(robot, sc, path, margin)
        assert pc.ok is ok and ref.ok is ok and pc.checked == ref.checked and pc.reason == ref.reason
        assert pc.min_distance == pytest.approx(ref.min_distance, abs=1e-7)
        if not ok:
            np.testing.assert_array_equal(pc.first_invalid, ref.first_invalid)
            assert clear is None
            continue
        assert pc.first_invalid is None and pc.checked == len(densify(path, RES))
        assert clear.obstacle == pytest.approx(do, abs=1e-7) and clear.obstacle_pair == po
        assert clear.self_distance == pytest.approx(ds, abs=1e-7) and clear.self_pair == ps
        np.testing.assert_array_equal(clear.obstacle_q, qo)
        np.testing.assert_array_equal(clear.self_q, qs_)
        assert pc.min_distance == pytest.approx(min(do, ds), abs=1e-7)


def test_a_sample_exactly_at_the_margin_fails_for_either_kind_of_pair(robot):
    """Keeping a margin means distance > margin: a one-sample path whose self distance, or whose
    obstacle distance, equals the margin exactly fails there (the sample counted, the distance
    reported); the next float below the margin passes."""
    q = Q0.copy()
    d_self = CollisionModel(robot, Scene()).min_distance(q)
    tip = Kinematics(robot).update(q).frame_position("jaw_tip")
    scene = Scene([Obstacle.sphere("ball", tip + np.array([0.0, 0.0, 0.004]), 0.001)])
    d_obs = CollisionModel(robot, scene, self_collision=False).min_distance(q)
    assert d_obs < d_self
    for sc, d in ((Scene(), d_self), (scene, d_obs)):
        pc, clear = _final_check(robot, sc, np.array([q]), RES, d)
        assert not pc.ok and pc.checked == 1 and pc.reason == "collision" and clear is None
        assert pc.min_distance == d and np.array_equal(pc.first_invalid, q)
        pc, clear = _final_check(robot, sc, np.array([q]), RES, float(np.nextafter(d, -np.inf)))
        assert pc.ok and pc.checked == 1 and pc.min_distance == min(d_self, d_obs if len(sc) else np.inf)


def test_a_path_outside_the_limits_is_refused_without_a_clearance(robot):
    out = Q0.copy()
    out[1] = robot.q_max[1] + 0.01
    pc, clear = _final_check(robot, _scene(robot), np.array([Q0, out]), RES, 0.0)
    assert not pc.ok and pc.reason == "outside joint limits" and np.array_equal(pc.first_invalid, out) and clear is None


def test_the_obstacle_clearance_is_measured_again_only_when_something_nearer_was_left_out(robot, monkeypatch):
    """The kept pairs' minimum is the obstacle clearance when no left-out pair's ball comes nearer;
    otherwise (every obstacle beyond the arm's reach, or the kept ones farther than a dropped one) it
    is measured again over every obstacle, exactly, and equals the reference."""
    calls = []
    real = planning.obstacle_clearance
    monkeypatch.setattr(planning, "obstacle_clearance", lambda *a, **k: (calls.append(k.get("reached")), real(*a, **k))[1])
    path = np.array([Q0, Q0 + np.array([0.3, 0.0, 0.0, 0.0])])
    R = _arm_radius(robot)
    far = Scene([Obstacle.sphere("far", [0.0, R + 0.5, 0.0], 0.05)])
    # the near sphere's kept pairs reach 3 mm; the far one is 0.5 m beyond the arm's ball
    near = Scene([_scene(robot).obstacle("near"), far.obstacle("far")])
    # kept for the jaws only, and farther from them than the mount tube's ball is from a dropped pair
    radii = _ball_radii(robot)
    u = np.array([0.0, -1.0, 0.0])
    rim = Scene([Obstacle.sphere("rim", u * (radii.max() + 0.01 + 0.005), 0.01)])
    for sc, again in ((near, False), (far, True), (rim, True)):
        calls.clear()
        pc, clear = _final_check(robot, sc, path, RES, 0.0)
        ref, do, po, qo, *_ = _reference(robot, sc, path, 0.0)
        assert pc.ok and clear.obstacle == pytest.approx(do, abs=1e-7) and clear.obstacle_pair == po
        np.testing.assert_array_equal(clear.obstacle_q, qo)
        assert bool(calls) == again, (sc.names, calls)
        if again:  # told what the kept pairs reached (inf: nothing kept), no less than the clearance
            assert calls[0] >= clear.obstacle - 1e-7


def test_a_margin_above_the_reach_bound_widens_it_by_a_millimetre(robot, monkeypatch):
    """The pairs are kept within max(REACH_KEEP, margin + 1 mm) of the balls: a pair that could come
    within the margin is never left out."""
    asked = []
    real = planning._near_pairs
    monkeypatch.setattr(planning, "_near_pairs", lambda robot, scene, keep: (asked.append(keep), real(robot, scene, keep))[1])
    for margin in (0.0, 0.005, 0.009, 0.02):
        _final_check(robot, _scene(robot), np.array([Q0]), RES, margin)
    assert asked == [REACH_KEEP, REACH_KEEP, REACH_KEEP, pytest.approx(0.021, abs=1e-15)]


def test_a_rotated_obstacle_is_measured_where_it_lies(robot):
    """A beam 0.8 m long, 0.8 m from the base: along x it stays beyond the arm's reach ball and
    every shape's ball, turned a quarter about z it points at the base and comes within them. The
    reach split and the near pairs must both use its rotation: turned, it is kept and paired with
    some arm shapes; along x, it is left out (with the bound it was left out at)."""
    along = Scene([Obstacle.box("beam", (0.0, 0.8, 0.1), (0.8, 0.02, 0.02))])
    turned = Scene([Obstacle.box("beam", (0.0, 0.8, 0.1), (0.8, 0.02, 0.02), rpy=(0.0, 0.0, np.pi / 2))])
    kept, dropped = _reach_split(robot, along, REACH_KEEP)
    assert [o.name for o in kept] == [] and 0.3 < dropped < 0.4
    kept, dropped = _reach_split(robot, turned, REACH_KEEP)
    assert [o.name for o in kept] == ["beam"] and dropped == float("inf")
    (_, _, _, _, names), _ = _near_pairs(robot, along, REACH_KEEP)
    assert names == []
    (_, _, _, _, names), _ = _near_pairs(robot, turned, REACH_KEEP)
    assert names and {n[1] for n in names} == {"beam"}
