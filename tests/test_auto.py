"""auto, the default planner: every chapter-4 case and a seeded sample of the benchmark, each path
checked densely by a fresh collision model (not the planner's own bookkeeping)."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner import benchmark
from alpha5_planner.collision import CollisionModel, densify
from alpha5_planner.planning import Status, plan
from alpha5_planner.scene import Scene, thesis_scene

D = np.radians
PATH_44 = (D([5, 90, 125, 0]), D([5, 195, 66, 0]))
CHAPTER_4 = [
    ("4.1/4.2 path A", None, (D([60, 100, 60, 0]), D([220, 110, 115, 0]))),
    ("4.1/4.2 path B", None, (D([150, 90, 80, 0]), D([10, 190, 100, 0]))),
    ("4.3/4.4 free", None, PATH_44),
    ("4.4 obstacle (0, -0.02, 0.293)", (0.0, -0.02, 0.293), PATH_44),
    ("4.4 obstacle (-0.23, -0.02, 0.293)", (-0.23, -0.02, 0.293), PATH_44),
    ("path A with the 4.4 obstacle", (0.0, -0.02, 0.293), (D([60, 100, 60, 0]), D([220, 110, 115, 0]))),
]


def independent_check(robot, scene, path, q_start, q_goal):
    """A fresh collision model, every configuration 1 mm of arm motion apart."""
    np.testing.assert_allclose(path[0], q_start, atol=1e-12)
    np.testing.assert_allclose(path[-1], q_goal, atol=1e-9)
    assert np.all(path >= robot.q_min - 1e-12) and np.all(path <= robot.q_max + 1e-12)
    cm = CollisionModel(robot, scene)
    d = np.array([cm.min_distance(q) for q in densify(path, 0.001)])
    assert d.min() > 0.0
    return d.min()


@pytest.mark.parametrize("name, obstacle, query", CHAPTER_4, ids=[c[0] for c in CHAPTER_4])
def test_auto_solves_every_chapter_4_case(robot, name, obstacle, query):
    scene = thesis_scene(obstacle) if obstacle else Scene()
    r = plan(robot, scene, *query, method="auto", seed=0)
    assert r.success, r.message
    independent_check(robot, scene, r.path, *query)


def test_auto_on_a_seeded_sample_of_the_benchmark(robot):
    queries = benchmark.load_queries()
    rng = np.random.default_rng(2024)
    sample = [queries[i] for i in sorted(rng.choice(len(queries), size=15, replace=False))]
    assert {q.scene for q in sample} == {"free", "tank_corner", "clutter"}
    scenes = {}
    colliding_lines = 0
    for i, q in enumerate(sample):
        scene = scenes.setdefault(q.scene, benchmark.load_scene(q.scene))
        r = plan(robot, scene, q.start, q.goal, method="auto", seed=i)
        assert r.success, (q.scene, r.message)
        independent_check(robot, scene, r.path, q.start, q.goal)
        colliding_lines += not CollisionModel(robot, scene).check_path([q.start, q.goal], distances=True).ok
    assert colliding_lines >= 10  # most straight lines collide: the planner had work to do


def test_auto_keeps_its_margin_and_beats_the_straight_descent(robot):
    scene = thesis_scene((0.0, -0.02, 0.293))
    pf = plan(robot, scene, *PATH_44, method="pf")
    auto = plan(robot, scene, *PATH_44, method="auto", seed=0)
    assert pf.status is Status.LOCAL_MINIMUM and auto.success
    assert auto.extras["escapes"] and auto.extras["escapes"][-1]["status"] == "success"
    cm = CollisionModel(robot, scene)
    obstacle_pairs = [i for i, p in enumerate(cm.pairs) if p.kind == "obstacle"]
    d_obstacle = min(cm.distances(q).distance[obstacle_pairs].min() for q in densify(auto.path, 0.002))
    assert d_obstacle >= 0.003 - 1e-4  # 3 mm from the obstacle (GJK tolerance)


def test_an_exhausted_budget_is_a_status_with_a_reason(robot):
    scene = thesis_scene((0.0, -0.02, 0.293))
    r = plan(robot, scene, *PATH_44, method="auto", options={"time_limit": 1e-3}, seed=0)
    assert not r.success and r.status in (Status.TIME_LIMIT, Status.NO_PATH)
    assert "no path to the goal within" in r.message
    assert CollisionModel(robot, scene).check_path(r.path, distances=True).ok  # what it returns is still free


def test_auto_same_seed_same_path(robot):
    scene = thesis_scene((0.0, -0.02, 0.293))
    a = plan(robot, scene, *PATH_44, method="auto", seed=5)
    b = plan(robot, scene, *PATH_44, method="auto", seed=5)
    np.testing.assert_array_equal(a.path, b.path)


def test_partial_shortcut_removes_a_wandering_joint_and_never_collides(robot, rng):
    from alpha5_planner.planners.auto import partial_shortcut

    cm = CollisionModel(robot, Scene())
    # the free 4.4 path with a wrist detour to 150 deg and back, the other joints unchanged
    wander = np.linspace(*PATH_44, 25)
    wander[:, 3] = np.radians(150.0) * np.sin(np.linspace(0, np.pi, len(wander)))
    assert cm.check_path(wander, margin=0.003).ok
    out = partial_shortcut(wander, cm, rng, iterations=20, margin=0.003)
    np.testing.assert_allclose(out[[0, -1]], wander[[0, -1]])
    assert np.abs(out[:, 3]).max() < 1e-9  # the wrist no longer moves
    assert np.linalg.norm(np.diff(out, axis=0), axis=1).sum() < np.linalg.norm(np.diff(wander, axis=0), axis=1).sum()
    assert cm.check_path(out, margin=0.003, distances=True).ok
    # around the 4.4 obstacle, what it returns is still collision-free
    scene = thesis_scene((0.0, -0.02, 0.293))
    r = plan(robot, scene, *PATH_44, method="auto", seed=0)
    cm = CollisionModel(robot, scene)
    assert cm.check_path(partial_shortcut(r.path, cm, rng, iterations=20, margin=0.003), margin=0.003, distances=True).ok


@pytest.mark.parametrize("escape_from", ["start", "stuck"])
def test_the_thesis_obstacle_case_takes_the_short_way_for_every_seed(robot, escape_from):
    """Test 4.4 (the demo): the descent sticks at the point obstacle and a bridge can swing the
    base half a turn round it (5.8 rad, 2.8 times the straight 2.1 rad; from the stuck point seeds
    0, 1 and 4 did). Smoothing cannot undo that; the rival bridged from the start can, and the
    shorter path is kept. With either origin of the escape no seed swings the base, and no path is
    longer than 1.4 times the straight distance (the longest, seed 4 from the start, is 1.31)."""
    scene = thesis_scene((0.0, -0.02, 0.293))
    straight = float(np.linalg.norm(PATH_44[1] - PATH_44[0]))
    for seed in range(6):
        r = plan(robot, scene, *PATH_44, method="auto", seed=seed, options={"escape_from": escape_from})
        assert r.success and r.extras["escapes"][0]["from"] == escape_from
        independent_check(robot, scene, r.path, *PATH_44)
        assert r.path_length() < 1.4 * straight, (seed, r.path_length(), r.extras["escapes"])
        base_travel = float(np.abs(np.diff(r.path[:, 0])).sum())
        assert base_travel < np.radians(20.0), seed


def test_a_stuck_descent_is_bridged_from_the_start_unless_asked_otherwise(robot):
    """Unsmoothed, the path shows where the bridge began: from the start (the default) it is
    roboplan's bridge alone, the descent's 41 steps dropped; with ``escape_from="stuck"`` it is the
    descent's path up to where it stuck, then the bridge from there. Both end at the goal and pass
    a fresh model's dense check; another origin is refused with the two allowed."""
    from alpha5_planner.planners.auto import AutoOptions

    scene = thesis_scene((0.0, -0.02, 0.293))
    start = plan(robot, scene, *PATH_44, method="auto", seed=0, options={"smooth": False})
    stuck = plan(robot, scene, *PATH_44, method="auto", seed=0, options={"smooth": False, "escape_from": "stuck"})
    assert start.extras["descent_status"] == stuck.extras["descent_status"] == "local minimum"
    assert start.iterations == stuck.iterations > 10
    assert [e["from"] for e in start.extras["escapes"]] == ["start"]
    assert [e["from"] for e in stuck.extras["escapes"]] == ["stuck"]
    assert len(start.path) < start.iterations  # a few roboplan states, no descent steps
    assert len(stuck.path) > stuck.iterations  # every descent step, then the bridge
    # the descent's steps are at most its alpha_max (0.1 rad); roboplan's edges are longer
    assert np.linalg.norm(np.diff(stuck.path[: stuck.iterations + 1], axis=0), axis=1).max() <= 0.1 + 1e-9
    assert np.linalg.norm(np.diff(start.path, axis=0), axis=1).max() > 0.1
    for r in (start, stuck):
        independent_check(robot, scene, r.path, *PATH_44)
    with pytest.raises(ValueError, match="escape_from must be 'start' or 'stuck', got 'goal'"):
        AutoOptions(escape_from="goal")


def test_a_detour_gets_a_rival_and_the_shorter_path_is_kept(robot):
    """Seed 1 of test 4.4 bridges the long way round: without the rival (detour_factor None) the
    path is more than twice the straight distance; with it, the rival is recorded and kept."""
    scene = thesis_scene((0.0, -0.02, 0.293))
    straight = float(np.linalg.norm(PATH_44[1] - PATH_44[0]))
    without = plan(robot, scene, *PATH_44, method="auto", seed=1, options={"detour_factor": None})
    assert without.success and without.path_length() > 2.0 * straight
    assert not any(e.get("rival") for e in without.extras["escapes"])
    with_ = plan(robot, scene, *PATH_44, method="auto", seed=1)
    rivals = [e for e in with_.extras["escapes"] if e.get("rival")]
    assert len(rivals) == 1 and rivals[0]["message"].endswith(", kept")
    assert with_.path_length() < without.path_length() and with_.extras["path_check_ok"]
    with pytest.raises(Exception, match="escape_tries"):
        plan(robot, scene, *PATH_44, method="auto", seed=1, options={"escape_tries": 0})


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_escape_and_rival_tries_must_be_whole_numbers_of_at_least_one(bad):
    from alpha5_planner.planners.auto import AutoOptions

    for name in ("escape_tries", "rival_tries"):
        with pytest.raises(ValueError, match=f"AutoOptions: {name} must be a whole number >= 1, got {bad!r}"):
            AutoOptions(**{name: bad})
    assert AutoOptions(rival_tries=3).rival_tries == 3
