"""The roboplan peers: the project-equivalent model agrees with the collision model, and every
peer path is judged by plan()'s own dense check."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("roboplan")

from alpha5_planner.benchmark import load_queries, load_scene  # noqa: E402
from alpha5_planner.benchmark.peers import roboplan_scene  # noqa: E402
from alpha5_planner.collision import CollisionModel  # noqa: E402
from alpha5_planner.planning import Status, plan  # noqa: E402


@pytest.mark.parametrize("name", ["free", "tank_corner", "clutter"])
def test_equivalent_model_agrees_with_the_collision_model(robot, rng, name):
    """At random configurations roboplan's verdict on the equivalent model (margin 3 mm split
    between arm and obstacles) is the project's ``min_distance <= 3 mm``, except within a hair of
    the margin (the box corners the inflation leaves sharp)."""
    scene = load_scene(name)
    cm = CollisionModel(robot, scene)
    rs = roboplan_scene(scene, "equivalent", 0.003)
    disagree = 0
    n = 400
    for _ in range(n):
        q = robot.random_q(rng)
        d = cm.min_distance(q)
        theirs = rs.hasCollisions(np.r_[q, 0.0])
        if theirs != (d <= 0.003):
            disagree += 1
            assert abs(d - 0.003) < 0.002, (q, d, theirs)
    assert disagree <= n // 100


def test_peer_paths_go_through_the_dense_check(robot):
    qs = [q for q in load_queries() if q.scene == "tank_corner"][:3]
    scene = load_scene("tank_corner")
    for method in ("roboplan", "roboplan-as-is"):
        for q in qs:
            r = plan(robot, scene, q.start, q.goal, method=method, seed=0, on_invalid="status")
            assert r.status in (Status.SUCCESS, Status.INVALID_PATH, Status.NO_PATH)
            assert np.allclose(r.path[0], q.start)
            assert r.extras["path_check_ok"] == (r.status is not Status.INVALID_PATH) or r.status is Status.NO_PATH
            if r.status is Status.SUCCESS:
                assert np.allclose(r.path[-1], q.goal, atol=1e-6) and r.extras["path_check_ok"]


def test_auto_escape_by_roboplan_is_certified_by_the_project_check(robot):
    """On queries where the descent gets stuck, auto bridges with roboplan; the bridge passed the
    project's check, and the whole path passes plan()'s independent dense check."""
    scene = load_scene("clutter")
    escaped = 0
    for q in [q for q in load_queries() if q.scene == "clutter"][:6]:
        r = plan(robot, scene, q.start, q.goal, method="auto", seed=0)
        assert r.success and r.extras["path_check_ok"] and r.min_clearance > 0.0
        for e in r.extras["escapes"]:
            if e.get("planner") == "roboplan" and e["status"] == "success":
                escaped += 1
                assert "certified" in e["message"]
    assert escaped >= 1


def test_roboplan_bridge_refused_when_the_project_check_fails(robot, rng):
    """bridge() returns None when roboplan's path does not pass the project's check (here asked
    for an impossible 5 cm clearance), so auto falls back to OMPL."""
    from alpha5_planner.planners.roboplan_rrt import bridge

    q = [q for q in load_queries() if q.scene == "clutter"][0]
    cm = CollisionModel(robot, load_scene("clutter"))
    path, msg = bridge(cm, q.start, q.goal, 1.0, rng, certify_margin=0.05)
    assert path is None and "failed the project's check" in msg
    path, msg = bridge(cm, q.start, q.goal, 1.0, rng)
    assert path is not None and cm.check_path(path, margin=0.001).ok
    assert np.array_equal(path[0], q.start) and np.array_equal(path[-1], q.goal)


# -- mplib (a worker in its own venv: alpha5 bench --setup-mplib) ------------------------------

def _mplib_or_skip():
    from alpha5_planner.benchmark import mplib_peer

    why = mplib_peer.unavailable()
    if why:
        pytest.skip(why)
    return mplib_peer


@pytest.mark.parametrize("name", ["free", "tank_corner", "clutter"])
def test_mplib_equivalent_model_agrees_with_the_collision_model(robot, rng, name):
    """mplib's verdict on the equivalent model is the project's ``min_distance <= 3 mm`` at random
    configurations, except within a hair of the margin (sharp inflated box corners)."""
    mp = _mplib_or_skip()
    scene = load_scene(name)
    cm = CollisionModel(robot, scene)
    qs = [robot.random_q(rng) for _ in range(300)]
    theirs = mp.collides(scene, qs, "equivalent", 0.003)
    disagree = 0
    for q, t in zip(qs, theirs):
        d = cm.min_distance(q)
        if t != (d <= 0.003):
            disagree += 1
            assert abs(d - 0.003) < 0.002, (q, d, t)
    assert disagree <= 3


def test_mplib_paths_go_through_the_dense_check(robot):
    """Both mplib peers plan through plan(); a path the dense check rejects is INVALID_PATH, and on
    the shipped URDF that happens (the jaws against the mounting tube: the reason for the
    equivalent model)."""
    _mplib_or_skip()
    scene = load_scene("free")
    rejected = {"mplib": 0, "mplib-as-is": 0}
    for q in [q for q in load_queries() if q.scene == "free"][:8]:
        for method in rejected:
            r = plan(robot, scene, q.start, q.goal, method=method, seed=0, on_invalid="status")
            assert r.status in (Status.SUCCESS, Status.INVALID_PATH, Status.NO_PATH)
            assert np.allclose(r.path[0], q.start)
            if r.status is Status.SUCCESS:
                assert r.extras["path_check_ok"] and np.allclose(r.path[-1], q.goal, atol=1e-6)
            rejected[method] += r.status is Status.INVALID_PATH
    assert rejected["mplib"] == 0
    assert rejected["mplib-as-is"] >= 1


def test_bench_skips_mplib_without_its_venv_saying_how(monkeypatch, tmp_path):
    from alpha5_planner.benchmark.runner import available_methods

    monkeypatch.setenv("ALPHA5_MPLIB_PYTHON", str(tmp_path / "no-such-python"))
    ok, skipped = available_methods(["pf", "mplib", "mplib-as-is"])
    assert ok == ["pf"]
    assert set(skipped) == {"mplib", "mplib-as-is"}
    assert all("--setup-mplib" in why and "ALPHA5_MPLIB_PYTHON" in why for why in skipped.values())


def test_roboplan_bridge_with_more_tries_is_never_longer_and_stays_certified(robot):
    """bridge(tries=k) runs the first try with the same seed as tries=1 and keeps the shortest
    certified path: never longer; and a try it keeps passes the project's check."""
    from alpha5_planner.planners.roboplan_rrt import bridge

    scene = load_scene("clutter")
    cm = CollisionModel(robot, scene)
    for q in [q for q in load_queries() if q.scene == "clutter"][:4]:
        one, _ = bridge(cm, q.start, q.goal, 1.0, np.random.default_rng(5), tries=1)
        three, msg = bridge(cm, q.start, q.goal, 1.0, np.random.default_rng(5), tries=3, good_enough=0.0)
        assert one is not None and three is not None, msg
        L = lambda p: float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())  # noqa: E731
        assert L(three) <= L(one) + 1e-12
        assert cm.check_path(three, margin=0.001).ok and f"{L(three):.2f} rad" in msg


def test_the_roboplan_scene_is_reused_only_while_the_scene_is_unchanged(robot):
    """A second escape among the same obstacles reuses their roboplan scene; a moved obstacle or
    another margin builds a new one, and the escape then avoids the obstacle where it is."""
    from alpha5_planner.planners.roboplan_rrt import _cached_scene, bridge

    scene = load_scene("clutter")
    only = tuple(CollisionModel(robot, scene, cull_beyond=0.05)._obstacle_geom)
    a = _cached_scene(scene, 0.003, only)
    assert _cached_scene(scene, 0.003, only) is a
    assert _cached_scene(scene, 0.004, only) is not a
    assert _cached_scene(load_scene("clutter"), 0.003, only) is a  # an equal scene (another object, same content)
    name = only[0]
    p, _ = scene.pose(name)
    scene.move(name, np.asarray(p) + [0.0, 0.0, 0.01])
    b = _cached_scene(scene, 0.003, only)
    assert b is not a
    cm = CollisionModel(robot, scene, cull_beyond=0.05)
    q = [q for q in load_queries() if q.scene == "clutter"][1]
    if cm.is_valid(q.start, 0.003) and cm.is_valid(q.goal, 0.003):
        path, msg = bridge(cm, q.start, q.goal, 1.0, np.random.default_rng(2))
        assert path is not None, msg
        assert CollisionModel(robot, scene).check_path(path, resolution=0.002, distances=True).ok
