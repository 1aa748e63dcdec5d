"""Exact culling of far obstacles, per-pair conservative advancement, and the final check's own
reach filter: each against the unculled model on random configurations."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel, densify
from alpha5_planner.planning import PLAN_CULL_BEYOND, REACH_KEEP, _reach_split, plan
from alpha5_planner.scene import Obstacle, Scene


def _shell_scene(rng, n=150, r_min=0.3, r_max=0.9):
    obs = []
    for k in range(n):
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        kind = k % 3
        p = v * rng.uniform(r_min, r_max)
        if kind == 0:
            obs.append(Obstacle.sphere(f"s{k}", p, 0.02))
        elif kind == 1:
            obs.append(Obstacle.box(f"b{k}", p, [0.03, 0.05, 0.02], rpy=rng.uniform(-1, 1, 3)))
        else:
            obs.append(Obstacle.cylinder(f"c{k}", p, 0.015, 0.06, rpy=rng.uniform(-1, 1, 3)))
    obs.append(Obstacle.floor(-0.6))
    return Scene(obs)


def test_culled_pairs_never_come_within_the_cutoff(robot, rng):
    """Every left-out pair is farther than cull_beyond at every sampled configuration, and every
    kept pair has exactly the distance of the unculled model."""
    scene = _shell_scene(rng)
    full = CollisionModel(robot, scene)
    cut = CollisionModel(robot, scene, cull_beyond=0.05)
    assert 0 < len(cut.pairs) < len(full.pairs)  # something culled, something kept
    index = {(p.arm, p.other_name): k for k, p in enumerate(full.pairs)}
    kept = np.array([index[(p.arm, p.other_name)] for p in cut.pairs])
    dropped = np.setdiff1d(np.arange(len(full.pairs)), kept)
    worst_dropped = np.inf
    for _ in range(300):
        q = robot.random_q(rng)
        d_full = full.distance_values(q)
        np.testing.assert_allclose(cut.distance_values(q), d_full[kept], atol=1e-5)  # GJK tolerance on far pairs
        worst_dropped = min(worst_dropped, d_full[dropped].min())
        if d_full.min() <= 0.05:
            assert cut.min_distance(q) == pytest.approx(d_full.min(), abs=1e-5)
    assert worst_dropped > 0.05


def test_moving_a_culled_obstacle_into_reach_raises(robot):
    scene = Scene([Obstacle.sphere("far", [1.5, 0, 0], 0.02), Obstacle.sphere("near", [0.2, 0.2, 0.1], 0.02)])
    cm = CollisionModel(robot, scene, cull_beyond=0.05)
    assert {p.other_name for p in cm.pairs if p.kind == "obstacle"} == {"near"}
    q = np.zeros(4)
    scene.move("far", [1.4, 0, 0])  # still out of reach: fine
    cm.min_distance(q)
    scene.move("far", [0.25, 0.0, 0.1])
    with pytest.raises(RuntimeError, match="cull_beyond"):
        cm.min_distance(q)


def test_margin_beyond_the_culling_distance_is_refused(robot):
    cm = CollisionModel(robot, Scene([Obstacle.sphere("s", [0.2, 0.2, 0.1], 0.02)]), cull_beyond=0.01)
    with pytest.raises(ValueError, match="cull_beyond"):
        cm.in_collision(np.zeros(4), margin=0.02)


def test_segment_clear_against_a_dense_check(robot, rng, clutter_scene=None):
    """Per-pair advancement: an accepted segment keeps every pair above its margin at 0.5 mm
    sampling; a rejected one names a configuration that violates it."""
    from alpha5_planner.benchmark import load_scene

    cm = CollisionModel(robot, load_scene("clutter"))
    margin = 0.003
    accepted = rejected = 0
    for _ in range(60):
        a, b = robot.random_q(rng), robot.random_q(rng)
        if cm.min_distance(a) <= margin:
            continue
        b = a + rng.uniform(0.1, 0.6) * (b - a)
        ok, bad = cm.segment_clear(a, b, margin)
        if ok:
            accepted += 1
            assert min(cm.min_distance(q) for q in densify(np.array([a, b]), 0.0005)) > margin - 1e-9
        else:
            rejected += 1
            assert cm.min_distance(bad) <= margin + 1e-12
    assert accepted >= 5 and rejected >= 5


def test_final_check_reach_filter_keeps_everything_the_arm_can_touch(robot, rng):
    """_reach_split (the final check's own whole-arm bound) drops only obstacles the arm never gets within 1 cm of."""
    scene = _shell_scene(rng)
    scene.move("s0", [0.21, 0.0, 0.05])  # moved: the filtered scene must keep the current pose
    sub = _reach_split(robot, scene, REACH_KEEP)[0]
    assert "s0" in sub and np.allclose(sub.pose("s0")[0], [0.21, 0.0, 0.05])
    gone = [o.name for o in scene if o.name not in sub]
    assert gone  # the bound does drop far obstacles
    only_gone = CollisionModel(robot, Scene([scene.obstacle(n) for n in gone]), self_collision=False)
    assert min(only_gone.min_distance(robot.random_q(rng)) for _ in range(300)) > 0.01


def test_plan_in_far_clutter_is_checked_and_succeeds(robot, rng):
    """With 300 far spheres, auto succeeds and the caller's wait covers the planner's time."""
    obs = []
    for k in range(300):
        v = rng.normal(size=3)
        obs.append(Obstacle.sphere(f"f{k}", v / np.linalg.norm(v) * rng.uniform(0.5, 1.2), 0.02))
    scene = Scene(obs)
    from alpha5_planner.benchmark import load_queries

    q = load_queries(scenes=["free"])[3]
    a, b = q.start, q.goal
    r = plan(robot, scene, a, b, method="auto", seed=1)
    assert r.success and r.extras["path_check_ok"]
    assert r.wait_s >= r.time_s + r.timings["check"]
    assert PLAN_CULL_BEYOND > 0.003  # above every planner margin


def test_check_path_carries_slack_across_vertices(robot, rng):
    """A many-vertex path: check_path's verdict (slack carried from segment to segment) matches a
    0.5 mm dense sampling whenever the sampling is clear of the margin by more than its step."""
    from alpha5_planner.benchmark import load_scene

    cm = CollisionModel(robot, load_scene("clutter"))
    margin, agree, tested = 0.003, 0, 0
    for _ in range(25):
        a = robot.random_q(rng)
        if cm.min_distance(a) <= margin:
            continue
        path = np.cumsum(np.vstack([a, rng.normal(scale=0.04, size=(30, 4))]), axis=0)
        path = np.clip(path, robot.q_min, robot.q_max)
        res = cm.check_path(path, margin=margin)
        tested += 1
        dense = min(cm.min_distance(q) for q in densify(path, 0.0005))
        if res.ok:
            assert dense > margin - 1e-9
            agree += 1
        else:
            assert cm.min_distance(res.first_invalid) <= margin + 1e-12
            agree += dense <= margin + 0.0005
    assert tested >= 8 and agree == tested


def test_scan_compiled_matches_numpy(rng):
    """The advancement's compiled polyline bookkeeping and its numpy twin walk the same way: the
    same stops (segment, s, due pairs, the configuration written to q), the same slack carried
    across segments, also over segments that do not move (skipped) and pairs that do not move
    (rate 0), and the same verdict when a computed pair is within its margin."""
    from alpha5_planner.collision import _scan, _scan_py
    from alpha5_planner.collision.motion_bounds import GRAZE_COLUMNS

    for trial in range(40):
        S, P = int(rng.integers(1, 8)), int(rng.integers(1, 30))
        rates = rng.uniform(0.0, 0.02, size=(S, P)) * (rng.uniform(size=(S, P)) > 0.2)
        ds_min = rng.uniform(0.01, 0.3, size=S)
        ds_min[rng.uniform(size=S) < 0.2] = np.inf
        path = rng.uniform(-1, 1, size=(S + 1, 4))
        dqs = np.diff(path, axis=0)
        margins = rng.uniform(0.0, 0.004, size=P)
        lbs = [rng.uniform(0.001, 0.05, size=P)]
        lbs.append(lbs[0].copy())
        dues, idxs = [np.empty(P), np.empty(P)], [np.empty(P, np.int64), np.empty(P, np.int64)]
        qs = [np.empty(4), np.empty(4)]
        state = [(0, 0.0, True, 0), (0, 0.0, True, 0)]
        dist = np.empty(P)
        carries = [np.empty(P), np.empty(P)]
        # no second-order bound here (every pair's grazing kind -1): the first-order walk
        nograze = (np.zeros((P, 3)), np.full((P, GRAZE_COLUMNS), -1.0), np.zeros((5, 12)), np.zeros((0, 3)), np.zeros((P, 4)))
        for step in range(200):
            out = []
            for j, f in enumerate((_scan, _scan_py)):
                seg, s, fresh, n = state[j]
                out.append(f(lbs[j], dues[j], rates, ds_min, seg, s, fresh, idxs[j], n, dist, margins, path, dqs, qs[j], carries[j], *nograze))
            (g1, s1, n1), (g2, s2, n2) = out
            assert (g1, n1) == (g2, n2) and s1 == pytest.approx(s2, abs=1e-12)
            np.testing.assert_allclose(lbs[0], lbs[1], rtol=1e-12, atol=1e-15)
            if n1 <= 0:
                assert n1 == -1 or g1 == S
                break
            assert np.array_equal(np.sort(idxs[0][:n1]), np.sort(idxs[1][:n2]))
            np.testing.assert_allclose(qs[0], path[g1] + s1 * dqs[g1], atol=1e-12)
            np.testing.assert_allclose(qs[1], qs[0], atol=1e-12)
            idxs[1][:n1] = idxs[0][:n1]
            # the pairs' distances at the stop: their margin plus a random slack, now and then
            # one within its margin (the walk must end there, n = -1)
            dist[:n1] = margins[idxs[0][:n1]] + rng.uniform(0.0005, 0.01, size=n1)
            if trial % 5 == 0 and step == 3:
                dist[0] = margins[idxs[0][0]] - 1e-4
            assert np.all(dues[0][idxs[0][:n1]] <= s1)
            state = [(g1, s1, False, n1), (g2, s2, False, n2)]


def test_path_clearance_with_culling_equals_the_unculled_minimum(robot, rng):
    """path_clearance culls exactly: its obstacle clearance is the unculled model's minimum over
    the same densified path, also when every obstacle is far (nothing within the first cutoff)."""
    from alpha5_planner.collision import path_clearance

    for scene in (_shell_scene(rng, n=60), _shell_scene(rng, n=40, r_min=0.7, r_max=1.0)):
        path = np.array([robot.random_q(rng) for _ in range(3)])
        full = CollisionModel(robot, scene, self_collision=False)
        want = min(full.min_distance(q) for q in densify(path, 0.004))
        got = path_clearance(robot, scene, path, 0.004)
        assert got.obstacle == pytest.approx(want, abs=1e-5)


def _reference_check(robot, scene, path, resolution, margin):
    """The final check as it was, on unculled models: every pair of the arm against every obstacle
    and itself at every sample, and the clearances of each kind."""
    full = CollisionModel(robot, scene)
    pc = full.check_path(path, resolution=resolution, margin=margin, distances=True)
    qs = densify(path, resolution)
    obstacles = CollisionModel(robot, scene, self_collision=False)
    self_only = CollisionModel(robot, Scene())
    do = min(obstacles.min_distance(q) for q in qs) if len(scene) else np.inf
    ds = min(self_only.min_distance(q) for q in qs)
    return pc, do, ds


@pytest.mark.parametrize("margin", [0.0, 0.003, 0.02])
def test_final_check_gives_the_unculled_verdict_and_clearances(robot, rng, margin):
    """plan()'s final check (two fresh models, the arm's pairs with the obstacles kept by its own
    crude per-shape bound, and its self pairs) against one unculled model of everything: the same
    verdict at the same first sample, the same smallest distance, and, for a free path, the same
    obstacle and self clearance (to Coal's tolerance: its GJK, 1e-6 tolerance, starts from each
    pair's last answer, and the final check asks a pair only at the samples that can matter, so
    the same pair at the same sample can differ by a few 1e-6 m); in a shell of clutter (obstacles near and far, paths that collide
    and paths that do not) and in a scene where every obstacle is far (clearance measured again)."""
    from alpha5_planner.planning import _final_check

    near, far = _shell_scene(rng, n=90), _shell_scene(rng, n=40, r_min=0.7, r_max=1.0)
    outcomes = set()
    for scene in (near, far, Scene()):
        full = CollisionModel(robot, scene)
        for k in range(8):
            if k % 2:  # across the joint space
                path = np.array([robot.random_q(rng) for _ in range(3)])
            else:  # short steps from a free start
                a = robot.random_q(rng)
                while full.min_distance(a) <= margin + 0.01:
                    a = robot.random_q(rng)
                path = np.clip(a + np.cumsum(rng.normal(0.0, 0.15, (3, 4)), axis=0) * [[0], [1], [1]], robot.q_min, robot.q_max)
            pc, clear = _final_check(robot, scene, path, 0.004, margin)
            want, do, ds = _reference_check(robot, scene, path, 0.004, margin)
            assert pc.ok == want.ok and pc.checked == want.checked
            assert pc.min_distance == pytest.approx(want.min_distance, abs=1e-5)
            outcomes.add((scene is near, pc.ok))
            if not pc.ok:
                np.testing.assert_allclose(pc.first_invalid, want.first_invalid, atol=1e-12)
                assert clear is None
                continue
            assert clear.obstacle == pytest.approx(do, abs=1e-5) and clear.self_distance == pytest.approx(ds, abs=1e-5)
            if len(scene):
                arm, other = clear.obstacle_pair
                assert other in scene
                qo = clear.obstacle_q
                one = CollisionModel(robot, Scene([scene.obstacle(other)]), self_collision=False)
                got = {p.arm_name: d for p, d in zip(one.pairs, one.distance_values(qo))}
                assert got[arm] == pytest.approx(do, abs=1e-5)  # the pair named has that distance there
            else:
                assert clear.obstacle == np.inf and clear.obstacle_pair is None
    assert {(True, True), (True, False)} <= outcomes  # both verdicts among the cluttered paths


def test_final_check_leaves_out_only_pairs_that_stay_beyond_its_bound(robot, rng):
    """The final check's own obstacle model keeps, per arm shape, every obstacle the shape can come
    within the bound of: over random configurations, every pair it leaves out stays farther than
    the bound and than the least ball distance it reports; and it does leave pairs out."""
    from alpha5_planner.planning import _near_pairs

    scene = _shell_scene(rng, n=120)
    (_, _, gm, _, names), dropped_lb = _near_pairs(robot, scene, 0.01)
    kept = set(names)
    full = CollisionModel(robot, scene, self_collision=False)
    out = [k for k, p in enumerate(full.pairs) if (p.arm_name, p.other_name) not in kept]
    assert out and len(kept) + len(out) == len(full.pairs)
    assert gm.ngeoms > robot.collision_model.ngeoms  # obstacles of its own, in its own geometry model
    least = min(float(full.distance_values(robot.random_q(rng))[out].min()) for _ in range(300))
    assert least > dropped_lb > 0.01


def test_final_check_keeps_every_pair_that_could_break_a_margin_above_its_bound(robot, rng, monkeypatch):
    """A margin larger than the final check's reach bound widens the bound past the margin: no pair
    that could come within the margin is left out (its own bound is 1 cm)."""
    from alpha5_planner.planning import check as planning

    asked = []
    real = planning._near_pairs
    monkeypatch.setattr(planning, "_near_pairs", lambda robot, scene, keep: (asked.append(keep), real(robot, scene, keep))[1])
    scene = _shell_scene(rng, n=30)
    path = np.array([robot.random_q(rng) for _ in range(2)])
    for margin in (0.0, 0.003, 0.02, 0.04):
        planning._final_check(robot, scene, path, 0.004, margin)
    assert asked[:2] == [planning.REACH_KEEP] * 2
    assert asked[2] > 0.02 and asked[3] > 0.04
