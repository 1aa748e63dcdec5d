"""The final check's coarse-to-fine sweep (collision.dense): its motion bound holds on the real arm,
it computes every (sample, pair) that can decide a verdict or a minimum, and its cached models
follow the scene."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from alpha5_planner.collision import CollisionModel, densify, dense
from alpha5_planner.scene import Obstacle, Scene


def _clutter(rng, n=40):
    obs = []
    for k in range(n):
        v = rng.normal(size=3)
        p = v / np.linalg.norm(v) * rng.uniform(0.1, 0.5)
        if k % 2:
            obs.append(Obstacle.sphere(f"s{k}", p, 0.02))
        else:
            obs.append(Obstacle.box(f"b{k}", p, [0.03, 0.05, 0.02], rpy=rng.uniform(-1, 1, 3)))
    return Scene(obs)


def _every_sample(cm, qs):
    out = np.empty((len(cm.pairs), len(qs)))
    for i, q in enumerate(qs):
        pin.computeDistances(cm.model, cm.data, cm.geom_model, cm.geom_data, q)
        out[:, i] = [r.min_distance for r in cm.geom_data.distanceResults]
    return out


def test_pair_rates_bound_every_step_of_the_real_arm(robot, rng):
    """Along dense random paths, no pair's Coal distance (self pairs and obstacles) changes between
    two samples by more than the pair's rates times the joint step; and the bound is not vacuous
    (some step uses more than a tenth of it)."""
    cm = CollisionModel(robot, _clutter(rng, n=16))
    rates = dense.pair_rates(cm.model, cm.geom_model)
    assert rates.shape == (len(cm.pairs), 4) and np.all(rates >= 0)
    used = 0.0
    for _ in range(2):
        qs = densify(np.array([robot.random_q(rng) for _ in range(3)]), 0.004)
        D = _every_sample(cm, qs)
        bound = np.abs(np.diff(qs, axis=0)) @ rates.T  # (N - 1, P)
        change = np.abs(np.diff(D, axis=1)).T
        assert np.all(change <= bound + 5e-6)
        used = max(used, float(np.max(change / np.maximum(bound, 1e-12))))
    assert used > 0.1
    # a self pair on one body, or an obstacle against the base's tube: nothing moves it
    tube = [k for k, p in enumerate(cm.pairs) if p.arm_name == "mount_tube" and p.kind == "obstacle"]
    assert tube and np.all(rates[tube] == 0.0)


@pytest.mark.parametrize("margin", [0.0, pytest.param(-np.inf, marks=pytest.mark.slow), pytest.param(0.01, marks=pytest.mark.slow)])
def test_sweep_knows_everything_at_or_below_its_threshold(robot, rng, margin):
    """Against every pair at every sample: every (sample, pair) at or below ``max(margin, the
    smallest distance)`` is computed, with Coal's value (to its tolerance), the smallest distance
    is the same, and most (sample, pair) are not computed at all."""
    scene = _clutter(rng, n=20)
    cm = CollisionModel(robot, scene)
    skipped = []
    for _ in range(2):
        qs = densify(np.array([robot.random_q(rng) for _ in range(3)]), 0.004)
        full = _every_sample(cm, qs)
        D, known = dense.sweep_distances(cm.model, cm.data, cm.geom_model, cm.geom_data, qs, margin)
        thresh = max(margin, float(full.min()))
        assert np.all(known[full <= thresh - 1e-5])
        np.testing.assert_allclose(D[known], full[known], atol=1e-5)
        assert float(D.min()) == pytest.approx(float(full.min()), abs=1e-5)
        skipped.append(1.0 - known.mean())
    assert np.mean(skipped) > 0.5


def test_compiled_marking_equals_the_numpy_one(rng):
    """The compiled bound pass and its numpy fallback mark the same (sample, pair)."""
    for _ in range(20):
        P, N = int(rng.integers(1, 6)), int(rng.integers(2, 200))
        known = rng.uniform(size=(P, N)) < 0.2
        known[:, 0] = known[:, -1] = True
        D = np.where(known, rng.uniform(0.0, 0.1, (P, N)), np.inf)
        ck = np.cumsum(rng.uniform(0.0, 0.004, (P, N)), axis=1)
        thresh = float(rng.uniform(0.0, 0.05))
        for m in (1, 4, 16):
            a, b = np.zeros((P, N), bool), np.zeros((P, N), bool)
            na = dense._mark(known, D, ck, thresh, m, a)
            nb = dense._mark_py(known, D, ck, thresh, m, b)
            assert na == nb and np.array_equal(a, b)


def test_final_check_models_follow_the_scene(robot):
    """The final check's models are built once per scene version: the same scene asks again
    without building; an obstacle moved onto the path's arm is seen at once (the path fails)."""
    from alpha5_planner.planning import check as core  # the final check and its model builders

    q = np.array([np.pi, 1.5, 1.5, np.pi])
    path = np.array([q, q + [0.3, 0, 0, 0]])
    scene = Scene([Obstacle.sphere("ball", [0.0, 0.0, 1.5], 0.02)])
    built = []
    real = core._build_near_pairs

    def counting(*a):
        built.append(1)
        return real(*a)

    core._build_near_pairs = counting
    try:
        ok, _ = core._final_check(robot, scene, path, 0.004, 0.0)
        again, _ = core._final_check(robot, scene, path, 0.004, 0.0)
        assert ok.ok and again.ok and len(built) == 1
        cm = CollisionModel(robot, Scene())
        cm.sync()
        pin.framesForwardKinematics(cm.model, cm.data, q)
        pin.updateGeometryPlacements(cm.model, cm.data, cm.geom_model, cm.geom_data)
        k = [g.name for g in cm.geom_model.geometryObjects].index("forearm")
        scene.move("ball", cm.geom_data.oMg[k].translation)
        moved, _ = core._final_check(robot, scene, path, 0.004, 0.0)
        assert not moved.ok and len(built) == 2
    finally:
        core._build_near_pairs = real


def test_a_fresh_model_answers_as_a_new_one(robot, rng):
    """CollisionModel.fresh(): after the model it comes from has been asked elsewhere, it gives
    exactly a newly built model's distances (Coal's GJK warm start is per data, not shared)."""
    scene = _clutter(rng)
    built = CollisionModel(robot, scene, cull_beyond=0.05)
    for _ in range(20):
        built.distance_values(robot.random_q(rng))
    qs = [robot.random_q(rng) for _ in range(30)]
    new, fresh = CollisionModel(robot, scene, cull_beyond=0.05), built.fresh()
    assert fresh.pairs == new.pairs and fresh.geom_model is built.geom_model
    for q in qs:
        np.testing.assert_array_equal(fresh.distance_values(q), new.distance_values(q))


def test_plan_is_the_same_whatever_was_planned_before(robot):
    """plan() keeps its models per scene version; a query gives the same path and clearances as
    in a fresh process would, also after other queries on the same scene (boxes: GJK)."""
    from alpha5_planner.planning import plan
    from alpha5_planner.queries import load_queries, load_scene

    scene = load_scene("clutter")
    qs = [q for q in load_queries(quick=True) if q.scene == "clutter"][:3]
    first = plan(robot, scene, qs[0].start, qs[0].goal, seed=0)
    for q in qs[1:]:
        plan(robot, scene, q.start, q.goal, seed=0)
    again = plan(robot, scene, qs[0].start, qs[0].goal, seed=0)
    np.testing.assert_array_equal(first.path, again.path)
    assert (first.obstacle_clearance, first.self_clearance, first.obstacle_pair) == (again.obstacle_clearance, again.self_clearance, again.obstacle_pair)


def test_clearance_models_keep_the_pairs_of_the_whole_scene(robot, rng):
    """obstacle_clearance's culled models, built on only the obstacles their bound can keep, have
    the pairs (same names, same order) of a model of the whole scene culled the same way."""
    from alpha5_planner.collision.model import _culled_model

    scene = _clutter(rng, n=30)
    for k in range(30):
        v = rng.normal(size=3)
        scene.add(Obstacle.sphere(f"far{k}", v / np.linalg.norm(v) * rng.uniform(0.6, 1.5), 0.02))
    for c in (0.0, 0.05, 0.2, 0.8):
        got = _culled_model(robot, scene, c)
        want = CollisionModel(robot, scene, self_collision=False, cull_beyond=c)
        assert [(p.arm_name, p.other_name) for p in got.pairs] == [(p.arm_name, p.other_name) for p in want.pairs]
    assert len(_culled_model(robot, scene, 0.05).scene) < len(scene)


def test_densify_gives_the_per_segment_samples_bit_for_bit(rng):
    """densify (all segments at once) gives exactly a + linspace(0, 1, n + 1)[1:] (b - a) per
    segment, n = ceil(|b - a|_1 REACH_BOUND / resolution) (at least 1), zero-length segments too."""
    from alpha5_planner.collision import REACH_BOUND

    def per_segment(path, resolution):
        out = [path[:1]]
        for a, b in zip(path[:-1], path[1:]):
            n = max(1, int(np.ceil(np.abs(b - a).sum() * REACH_BOUND / resolution)))
            out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
        return np.vstack(out)

    for t in range(300):
        path = rng.uniform(-3, 3, (int(rng.integers(1, 10)), 4))
        if t % 5 == 0:
            path[1:] = path[:1]
        res = float(rng.choice([0.0005, 0.002, 0.004, 0.5]))
        got = densify(path, res)
        assert got.shape == per_segment(path, res).shape and np.array_equal(got, per_segment(path, res))
