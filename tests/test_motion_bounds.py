"""The lever bounds of conservative advancement (alpha5_planner.collision.motion_bounds), against the arm itself.

Every bound is compared with what the real Pinocchio model and Coal distances do: the exact axis
distances with forward kinematics written out here, the segment bounds with the largest axis
distance found by sampling the segment finely, and the pair rates with the largest change of a
pair's Coal distance between two close configurations of the segment.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.collision.motion_bounds import LeverModel, _axis_profile_py, _pair_rates_py
from alpha5_planner.robot import load_robot
from alpha5_planner.benchmark.queries import load_scene
from alpha5_planner.scene import Obstacle, Scene


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture
def model(robot):
    # built in each test (not once per module): the lever model is built inside the test that
    # uses it, so a mutation tool that maps code to the tests running it sees every test
    return CollisionModel(robot)


def _extreme_world_points(model, g, data, gdata):
    """The shape's points the bound is about, placed by Pinocchio (not by the module under test)."""
    obj = model.geom_model.geometryObjects[g]
    M = gdata.oMg[g]
    s = obj.geometry
    if isinstance(s, coal.Capsule):
        return [M.act(np.array([0, 0, z])) for z in (-s.halfLength, s.halfLength)], s.radius
    if isinstance(s, coal.Box):
        h = np.asarray(s.halfSide)
        return [M.act(h * np.array([a, b, c])) for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], 0.0
    raise AssertionError(type(s))


def _axis_distance(model, q, g, j):
    """Shape g's largest distance from joint j's axis at q [m], by Pinocchio's forward kinematics."""
    data = model.model.createData()
    gdata = pin.GeometryData(model.geom_model)
    pin.updateGeometryPlacements(model.model, data, model.geom_model, gdata, q)
    o, z = data.oMi[j].translation, data.oMi[j].rotation[:, 2]
    pts, r = _extreme_world_points(model, g, data, gdata)
    return max(np.linalg.norm(np.cross(p - o, z)) for p in pts) + r


def test_profile_is_the_exact_axis_distance(robot, model):
    lm = model.lever_model()
    rng = np.random.default_rng(3)
    Q = rng.uniform(robot.q_min, robot.q_max, size=(12, 4))
    D = lm.profile(Q)
    for v, q in enumerate(Q):
        for g in range(model.n_arm):
            b = model.geom_model.geometryObjects[g].parentJoint
            for j in range(1, 5):
                expect = _axis_distance(model, q, g, j) if 1 <= j <= b else 0.0
                assert D[v, g, j - 1] == pytest.approx(expect, abs=1e-9), (g, j)


def test_the_python_twin_gives_the_compiled_answer(robot, model):
    lm = model.lever_model()
    rng = np.random.default_rng(4)
    path = rng.uniform(robot.q_min, robot.q_max, size=(7, 4))
    out = np.zeros((7, lm.n_shapes, 4))
    _axis_profile_py(path, lm._jR, lm._jp, lm._parents, lm._pts, lm._pt_body, lm._pt_shape, lm._radius, lm._body, out)
    np.testing.assert_allclose(out, lm.profile(path), atol=1e-12)
    a, b = model._pair_idx
    rates = np.zeros((6, len(a)))
    _pair_rates_py(out, path, lm.constant, lm._body, lm.serial, a, b, rates)
    np.testing.assert_allclose(rates, lm.pair_rates(path, a, b), atol=1e-12)


def test_constant_levers_hold_over_the_joint_range_and_are_exact_for_the_own_joint(robot, model):
    lm = model.lever_model()
    rng = np.random.default_rng(5)
    D = lm.profile(rng.uniform(robot.q_min, robot.q_max, size=(3000, 4)))
    assert np.all(D <= lm.constant[None] + 1e-12)
    # the wrist rolls the forearm and jaws about their own axis: their wrist lever is their
    # distance from it, a few centimetres, and every configuration attains it
    objs = model.geom_model.geometryObjects
    for g in range(model.n_arm):
        if objs[g].parentJoint == 4:
            assert lm.constant[g, 3] < 0.03
            np.testing.assert_allclose(D[:, g, 3], lm.constant[g, 3], atol=1e-9)
    # never looser than the chain bound from the joint origins it replaced
    old = np.zeros_like(lm.constant)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, (robot.q_min + robot.q_max) / 2)
    hop = [0.0] + [np.linalg.norm(data.oMi[i + 1].translation - data.oMi[i].translation) for i in range(1, 4)] + [0.0]
    for g in range(model.n_arm):
        b = objs[g].parentJoint
        sh = objs[g].geometry
        ext = np.linalg.norm(objs[g].placement.translation) + (sh.halfLength + sh.radius if isinstance(sh, coal.Capsule) else np.linalg.norm(sh.halfSide))
        for j in range(1, b + 1):
            old[g, j - 1] = sum(hop[j:b]) + ext
    assert np.all(lm.constant <= old + 1e-12)
    assert lm.constant[6:, 3].max() < 0.2 * old[6:, 3].min()  # the wrist: ten times tighter


def test_segment_levers_bound_the_axis_distance_everywhere_on_the_segment(robot, model):
    lm = model.lever_model()
    rng = np.random.default_rng(6)
    for _ in range(25):
        a = rng.uniform(robot.q_min, robot.q_max)
        b = np.clip(a + rng.normal(0.0, 0.6, 4), robot.q_min, robot.q_max)
        bound = lm.segment_levers(np.array([a, b]))[0]
        s = np.linspace(0.0, 1.0, 201)
        D = lm.profile(a + s[:, None] * (b - a))
        assert np.all(D.max(axis=0) <= bound + 1e-12)
        assert np.all(bound <= lm.constant + 1e-15)


def test_pair_rates_bound_how_fast_every_coal_distance_changes(robot):
    scene = load_scene("clutter")
    cm = CollisionModel(robot, scene)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(30):
        a = rng.uniform(robot.q_min, robot.q_max)
        b = np.clip(a + rng.normal(0.0, 0.5, 4), robot.q_min, robot.q_max)
        rate = cm.lever_model().pair_rates(np.array([a, b]), *cm._pair_idx)[0]  # [m per unit s]
        s = np.linspace(0.0, 1.0, 101)
        d = np.array([cm.distance_values(a + t * (b - a)) for t in s])
        step = np.abs(np.diff(d, axis=0)).max(axis=0)  # [m] between neighbouring samples
        # Coal's GJK answers to about a micrometre: a fixed pair (the mounting tube and an
        # obstacle) wobbles by that much from one configuration to the next
        assert np.all(step <= rate * (s[1] - s[0]) + 2e-6)
        observed = step / (s[1] - s[0])
        worst = max(worst, float((observed / np.maximum(rate, 1e-12)).max()))
    assert worst > 0.2  # a bound that is not absurdly loose either


def test_segment_clear_still_finds_a_thin_obstacle_between_two_evaluations(robot):
    """With the tighter levers the advancement takes longer steps: a 2 mm sphere placed on the
    swept path of the jaws, found by a dense check, must still be found."""
    a, b = np.radians([20.0, 120.0, 60.0, 0.0]), np.radians([120.0, 120.0, 60.0, 90.0])
    # a point the jaw tip passes at mid-way
    mid = 0.5 * (a + b)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, mid)
    p = data.oMf[robot.frame_id("jaw_tip")].translation.copy()
    scene = Scene()
    scene.add(Obstacle.sphere("thin", tuple(p), 0.002))
    cm = CollisionModel(robot, scene)
    dense = cm.check_path(np.array([a, b]), resolution=0.0005, distances=True)
    assert not dense.ok
    ok, bad = cm.segment_clear(a, b)
    assert not ok and bad is not None


def test_subdivide_cuts_long_segments_into_equal_pieces_and_keeps_the_vertices(rng):
    from alpha5_planner.collision import _subdivide

    path = np.cumsum(rng.normal(0.0, 0.4, size=(6, 4)), axis=0)
    out = _subdivide(path, 0.5)
    steps = np.abs(np.diff(out, axis=0)).sum(axis=1)
    assert steps.max() <= 0.5 + 1e-12
    for v in path:  # every vertex is kept, in order
        assert np.min(np.abs(out - v).sum(axis=1)) < 1e-12
    np.testing.assert_array_equal(out[0], path[0])
    np.testing.assert_array_equal(out[-1], path[-1])
    # the pieces lie on the original segments: the same polyline, so the same length
    L = lambda p: np.linalg.norm(np.diff(p, axis=0), axis=1).sum()  # noqa: E731
    assert L(out) == pytest.approx(L(path), rel=1e-12)
    short = path[:2] * 0 + np.array([[0, 0, 0, 0], [0.1, 0, 0, 0]])
    assert _subdivide(short, 0.5) is short


def test_short_moves_near_contact_are_never_passed_when_a_dense_check_fails(robot, rng):
    """The advancement's cheapest answers (a move shorter than half the smallest slack is clear at
    once; a move too short for the coarse pass goes straight to the certified steps) on moves of a
    few millimetres that start within 1.5 mm of the margin to an obstacle or another link: every
    move a dense check (0.25 mm of arm motion) finds closing on the margin is refused, and every
    move passed is clear. Both kinds are met."""
    from alpha5_planner.collision import REACH_BOUND, CollisionModel

    cm = CollisionModel(robot, load_scene("clutter"))
    fresh = CollisionModel(robot, load_scene("clutter"))
    closing = clear = 0
    for _ in range(40000):
        q = robot.random_q(rng)
        if not (0.003 < cm.min_distance(q) < 0.0045):
            continue
        dq = rng.normal(size=4)
        dq *= rng.uniform(0.001, 0.0035) / (np.abs(dq).sum() * REACH_BOUND)  # under the coarse pass's 4 mm
        b = np.clip(q + dq, robot.q_min, robot.q_max)
        ok = cm.check_path(np.array([q, b]), margin=0.003).ok
        dense = fresh.check_path(np.array([q, b]), resolution=0.00025, margin=0.003, distances=True)
        assert ok == dense.ok or (ok is False and dense.min_distance < 0.0031), (q, b, dense.min_distance)
        closing += not dense.ok
        clear += dense.ok
        if closing >= 25 and clear >= 25:
            break
    assert closing >= 25 and clear >= 25


def test_pair_rates_are_the_segment_levers_summed_over_the_joints_and_never_above_the_constant_bound(robot, model, rng):
    """The compiled pair rates (``pair_rates``) are ``sum_j |dq_j| R_j(h)`` over the joints after
    the lower of the pair's two bodies, ``h`` the shape on the higher body (an obstacle is on the
    world: every joint of the arm shape), with the bounds of ``segment_levers`` (numpy, written
    separately; the bodies read from Pinocchio's geometry objects), and never above the constant
    levers' ``|dq| . (C(a) + C(b))``: along polylines of random and of one-joint moves."""
    lm = model.lever_model()
    a_idx, b_idx = model._pair_idx
    for trial in range(20):
        if trial < 4:  # one joint at a time (the wrist's lever is its own, a few centimetres)
            path = np.repeat(robot.random_q(rng)[None, :], 4, axis=0)
            path[1:, trial] += np.cumsum(rng.uniform(0.1, 0.6, 3))
            path = np.clip(path, robot.q_min, robot.q_max)
        else:
            path = np.clip(np.cumsum(rng.normal(0.0, 0.3, size=(5, 4)), axis=0) + robot.random_q(rng), robot.q_min, robot.q_max)
        rates = lm.pair_rates(path, a_idx, b_idx)
        L = lm.segment_levers(path)
        adq = np.abs(np.diff(path, axis=0))
        lev = L * adq[:, None, :]  # (S, shapes, joints)
        objs = model.geom_model.geometryObjects
        expect = np.zeros_like(rates)
        for k, (a, b) in enumerate(zip(a_idx.tolist(), b_idx.tolist())):
            ba, bb = objs[a].parentJoint, objs[b].parentJoint
            hi, lo = (a, bb) if ba >= bb else (b, ba)
            expect[:, k] = lev[:, hi, lo:].sum(axis=1)  # joint j + 1 > lo
        np.testing.assert_allclose(rates, expect, rtol=1e-12, atol=1e-15)
        C = lm.constant
        assert np.all(rates <= adq @ (C[a_idx] + C[b_idx]).T + 1e-12)


def test_a_self_pair_moves_only_with_the_joints_between_its_bodies(robot, rng):
    """The joints up to a self pair's lower body move both of its shapes rigidly: moving only them
    leaves the pair's Coal distance unchanged (to GJK's micrometre), and its segment rate and its
    whole-range lever bounds at those joints are 0; the joints between the bodies are not."""
    cm = CollisionModel(robot)
    objs = cm.geom_model.geometryObjects
    lm = cm.lever_model()
    L = cm.lever_bounds()
    checked = 0
    for k, p in enumerate(cm.pairs):
        lo = min(objs[p.arm].parentJoint, objs[p.other].parentJoint)
        hi = max(objs[p.arm].parentJoint, objs[p.other].parentJoint)
        assert np.all(L[k, :lo] == 0.0) and np.all(L[k, lo:hi] > 0.0)
        if lo == 0:
            continue
        for _ in range(5):
            a = robot.random_q(rng)
            b = robot.random_q(rng)
            b[lo:] = a[lo:]  # only joints 1..lo move
            rate = lm.pair_rates(np.array([a, b]), *cm._pair_idx)[0, k]
            d = [cm.distance_values(a + t * (b - a))[k] for t in np.linspace(0.0, 1.0, 21)]
            assert rate == 0.0
            assert np.ptp(d) < 5e-6
            checked += 1
    assert checked >= 10


@pytest.mark.parametrize("joint", [0, 1, 2, 3])
def test_pair_rates_bound_a_one_joint_move(robot, joint, rng):
    """A move of one joint alone (the wrist rolling the jaws, say): the rate bound still holds for
    every pair's Coal distance, and it is not zero for the shapes that joint moves."""
    cm = CollisionModel(robot, load_scene("clutter"))
    lm = cm.lever_model()
    moved = 0
    for _ in range(12):
        a = robot.random_q(rng)
        b = a.copy()
        b[joint] = np.clip(a[joint] + rng.uniform(0.2, 1.0) * rng.choice([-1, 1]), robot.q_min[joint], robot.q_max[joint])
        rate = lm.pair_rates(np.array([a, b]), *cm._pair_idx)[0]
        s = np.linspace(0.0, 1.0, 81)
        d = np.array([cm.distance_values(a + t * (b - a)) for t in s])
        step = np.abs(np.diff(d, axis=0)).max(axis=0)
        assert np.all(step <= rate * (s[1] - s[0]) + 2e-6)
        moved += int((step > 1e-5).sum())
        assert np.all(rate[step > 1e-5] > 0)
    assert moved > 0


def test_cylinders_and_shapes_of_unknown_extent_get_sound_levers(robot, rng):
    """Shapes the arm itself does not have but a payload or a custom geometry may: a cylinder's
    bound is its end discs' centres plus its radius (never below the farthest rim point measured
    here), and a shape of unknown extent (a convex mesh) gets the whole arm's reach for every joint
    up to its own, in the constant and in the profile."""
    from alpha5_planner.collision.motion_bounds import FALLBACK_LEVER

    gm = robot.collision_model.copy()
    wrist = robot.model.getJointId("wrist")
    verts = rng.normal(0.0, 0.02, size=(20, 3))
    mesh = coal.BVHModelOBBRSS()
    mesh.beginModel(0, len(verts))
    mesh.addVertices(verts)
    mesh.endModel()
    mesh.buildConvexHull(True, "Qt")
    k_unk = gm.addGeometryObject(pin.GeometryObject("blob", wrist, wrist, pin.SE3.Identity(), mesh.convex))
    # the cylinder after the shape of unknown extent: its bounds must not depend on what came before
    cyl = coal.Cylinder(0.015, 0.12)
    M = pin.SE3(pin.rpy.rpyToMatrix(0.3, 1.1, -0.4), np.array([0.02, 0.03, 0.05]))
    k_cyl = gm.addGeometryObject(pin.GeometryObject("cyl", wrist, wrist, M, cyl))
    lm = LeverModel(robot.model, gm, gm.ngeoms)
    assert np.all(lm.constant[k_unk] == FALLBACK_LEVER)
    Q = rng.uniform(robot.q_min, robot.q_max, size=(40, 4))
    D = lm.profile(Q)
    assert np.all(D[:, k_unk, :] == FALLBACK_LEVER)
    data = robot.model.createData()
    # rim points of the cylinder, by angle around its axis, at both ends
    ang = np.linspace(0.0, 2 * np.pi, 73)[:-1]
    rim = np.array([[cyl.radius * np.cos(a), cyl.radius * np.sin(a), z] for a in ang for z in (-cyl.halfLength, cyl.halfLength)])
    for v, q in enumerate(Q):
        pin.forwardKinematics(robot.model, data, q)
        Mw = data.oMi[wrist] * M
        W = rim @ Mw.rotation.T + Mw.translation
        for j in range(1, 5):
            o, z = data.oMi[j].translation, data.oMi[j].rotation[:, 2]
            farthest = max(np.linalg.norm(np.cross(w - o, z)) for w in W)
            assert farthest <= D[v, k_cyl, j - 1] + 1e-9
            assert D[v, k_cyl, j - 1] <= lm.constant[k_cyl, j - 1] + 1e-12
            # and not looser than the disc centres' own distance plus the radius
            c = [Mw.rotation @ np.array([0.0, 0.0, s * cyl.halfLength]) + Mw.translation for s in (-1, 1)]
            assert D[v, k_cyl, j - 1] == pytest.approx(max(np.linalg.norm(np.cross(x - o, z)) for x in c) + cyl.radius, abs=1e-9)


def test_a_chain_with_other_joint_axes_falls_back_to_the_origin_bounds(rng):
    """The exact axis distances assume every joint turns about its z axis (the Alpha 5's). A chain
    with an x-axis joint is refused that shortcut: its profile is the constant bound, which still
    holds (the farthest capsule point from each joint's real axis, sampled, never exceeds it)."""
    from alpha5_planner.collision.motion_bounds import LeverModel

    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "a")
    j2 = model.addJoint(j1, pin.JointModelRX(), pin.SE3(np.eye(3), np.array([0.1, 0.0, 0.05])), "b")
    gm = pin.GeometryModel()
    cap = coal.Capsule(0.02, 0.2)
    place = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.12]))
    gm.addGeometryObject(pin.GeometryObject("cap", j2, j2, place, cap))
    lm = LeverModel(model, gm, 1)
    assert not lm.exact
    Q = rng.uniform(-np.pi, np.pi, size=(200, 2))
    np.testing.assert_array_equal(lm.profile(Q), np.broadcast_to(lm.constant, (200, 1, 2)))
    data = model.createData()
    pts = [place.act(np.array([0.0, 0.0, z])) for z in np.linspace(-0.1, 0.1, 11)]
    axes = {1: np.array([0.0, 0.0, 1.0]), 2: np.array([1.0, 0.0, 0.0])}
    for q in Q:
        pin.forwardKinematics(model, data, q)
        for j in (1, 2):
            o, z = data.oMi[j].translation, data.oMi[j].rotation @ axes[j]
            far = max(np.linalg.norm(np.cross(data.oMi[j2].act(p) - o, z)) for p in pts) + cap.radius
            assert far <= lm.constant[0, j - 1] + 1e-12


# -- the second-order (grazing) bound ---------------------------------------------------------


def _grazing_model(robot):
    """The arm (with its self pairs) in the clutter scene plus the tank's floor and walls and a
    capsule: every kind of the grazing table (sphere, box, cylinder, capsule, half-space, self)."""
    from alpha5_planner.collision.motion_bounds import GRAZE_CAPSULE, GRAZE_HALFSPACE, GRAZE_SELF

    obs = list(load_scene("clutter")) + list(load_scene("tank_corner"))
    obs.append(Obstacle.capsule("bar", [0.15, -0.25, 0.1], 0.02, 0.3, rpy=[0.3, 1.2, 0.0]))
    cm = CollisionModel(robot, Scene(obs))
    rows, grazed = cm._graze_table()
    kinds = set(rows[:, 0].astype(int).tolist())
    assert {0, 1, GRAZE_CAPSULE, 3, GRAZE_HALFSPACE, GRAZE_SELF} <= kinds
    objs = cm.geom_model.geometryObjects
    moving = [p.kind == "self" or objs[p.arm].parentJoint > 0 for p in cm.pairs]
    assert grazed == moving  # none only for a shape fixed to the base against an obstacle (both still)
    return cm, rows


def _normal(cm, q, k):
    pin.computeDistances(cm.model, cm.data, cm.geom_model, cm.geom_data, q)
    r = cm.geom_data.distanceResults[k]
    return float(r.min_distance), np.array(r.normal)


def test_the_grazing_bound_never_promises_more_than_coal_measures(robot):
    """For every kind of pair, from random configurations along random straight pieces: where the
    second-order bound says a pair keeps its margin (``t`` of the piece), Coal's distance keeps it
    at every one of 60 samples; its slack at the piece's end is at least the bound's ``end``; the
    plane's slack ``g`` is no more than Coal's; and the same holds for the kept plane reused from
    a later configuration (``refresh``), with no new normal."""
    from alpha5_planner.collision.motion_bounds import _graze_py

    cm, rows = _grazing_model(robot)
    lm = cm.lever_model()
    a_idx, b_idx = cm._pair_idx
    margin = 0.003
    rng = np.random.default_rng(11)
    used = {int(k): 0 for k in set(rows[:, 0].astype(int).tolist()) - {-1}}
    tested = 0
    while tested < 400:
        q = robot.random_q(rng)
        dq = rng.normal(0.0, 0.25, 4)
        q1 = np.clip(q + dq, robot.q_min, robot.q_max)
        dq = q1 - q
        d_all = cm.distance_values(q)
        rates = lm.pair_rates(np.array([q, q1]), a_idx, b_idx)[0]
        for k in np.flatnonzero((d_all > margin) & (d_all < margin + 0.06)).tolist():
            d, nrm = _normal(cm, q, k)
            plane = np.zeros(4)
            t, end, g = _graze_py(q, dq, rates[k], nrm, margin, rows[k], lm.kin, lm._pts, 1.0, plane, False)
            assert g <= d - margin + 1e-6
            if t <= 0:
                continue
            s = np.linspace(0.0, min(t, 1.0), 60)
            slack = np.array([cm.distance_values(q + x * dq)[k] for x in s]) - margin
            assert slack.min() > -2e-6, (rows[k, 0], k, t)
            if np.isfinite(end):
                assert slack[-1] >= end - 2e-6 and t >= 1.0
            # the kept plane, reused half way along (no new normal)
            x = min(t, 1.0) / 2
            q2 = q + x * dq
            t2, end2, g2 = _graze_py(q2, dq, rates[k], np.zeros(3), margin, rows[k], lm.kin, lm._pts, 1.0 - x, plane, True)
            assert g2 <= cm.distance_values(q2)[k] - margin + 1e-6
            if t2 > 0:
                s2 = np.linspace(0.0, min(t2, 1.0 - x), 30)
                slack2 = np.array([cm.distance_values(q2 + y * dq)[k] for y in s2]) - margin
                assert slack2.min() > -2e-6
            used[int(rows[k, 0])] += 1
            tested += 1
    assert min(used.values()) >= 5, used  # every kind was tried


def test_the_grazing_bound_reaches_far_where_the_first_order_bound_does_not(robot, scan):
    """The arm swinging its base round at a constant height, 5 mm above the floor past its
    margin: the first-order bound certifies ``slack / rate`` of the piece; the second order, whose
    plane is the floor itself (the height does not change), certifies ``sqrt(slack / a)``, over five
    times further here, and the whole swing is certified from the start's distances alone (with the
    compiled bookkeeping and with its numpy twin, ``scan``)."""
    from alpha5_planner.collision.motion_bounds import _graze_py

    def nearest_moving(cm, q):
        objs = cm.geom_model.geometryObjects
        moving = np.array([p.kind == "obstacle" and objs[p.arm].parentJoint > 0 for p in cm.pairs])
        d = cm.distance_values(q)
        return d, int(np.argmin(np.where(moving, d, np.inf)))

    # a configuration whose nearest shape to the floor is far from the base axis (>= 0.15 m)
    rng = np.random.default_rng(2)
    cm0 = CollisionModel(robot, Scene([Obstacle.halfspace("floor", [0, 0, 1], -1.0)]))
    for _ in range(500):
        q = robot.random_q(rng)
        d, k = nearest_moving(cm0, q)
        dq = np.array([0.5, 0.0, 0.0, 0.0])
        if cm0.lever_model().pair_rates(np.array([q, q + dq]), *cm0._pair_idx)[0, k] > 0.5 * 0.15:
            break
    d, k = nearest_moving(CollisionModel(robot, Scene([Obstacle.halfspace("floor", [0, 0, 1], 0.0)])), q)
    # the floor 5 mm + the margin below the nearest moving shape
    cm = CollisionModel(robot, Scene([Obstacle.halfspace("floor", [0, 0, 1], -(0.008 - d[k]))]))
    lm = cm.lever_model()
    rows, _ = cm._graze_table()
    d, k = nearest_moving(cm, q)
    assert d[k] == pytest.approx(0.008, abs=1e-6)
    q1 = q + np.array([0.5, 0.0, 0.0, 0.0])
    rate = lm.pair_rates(np.array([q, q1]), *cm._pair_idx)[0, k]
    t, end, g = _graze_py(q, q1 - q, rate, _normal(cm, q, k)[1], 0.003, rows[k], lm.kin, lm._pts, 1.0, np.zeros(4), False)
    first = (d[k] - 0.003) / rate
    assert t > 5 * first and first < 0.2  # sqrt(rate / (slack |dq|_1)) = 8.7 times here
    calls = []
    real = cm._compute_pair
    cm._compute_pair = lambda gm, gd, j: (calls.append(j), real(gm, gd, j))[1]
    assert cm.segment_clear(q, q1, margin=0.003)[0]
    # the start's distances carry Coal's normals into the scan: the whole swing is certified from
    # them, no pair computed again (8 Coal calls, one of the floor pair, when the scan began from
    # the first-order bound alone)
    assert calls == []


def test_the_compiled_grazing_bound_is_its_python_twin(robot):
    from alpha5_planner.collision.motion_bounds import _graze, _graze_py

    assert hasattr(_graze, "py_func")
    cm, rows = _grazing_model(robot)
    lm = cm.lever_model()
    rng = np.random.default_rng(3)
    for _ in range(200):
        k = int(rng.integers(len(cm.pairs)))
        q = robot.random_q(rng)
        dq = rng.normal(0.0, 0.3, 4)
        nrm = rng.normal(size=3)
        args = (q, dq, float(rng.uniform(0.01, 0.5)), nrm, 0.003, rows[k], lm.kin, lm._pts, float(rng.uniform(0, 1)))
        p1, p2 = rng.normal(size=4), None
        p1[3] = abs(p1[3])
        p2 = p1.copy()
        for refresh in (False, True):
            a = _graze(*args, p1, refresh)
            b = _graze_py(*args, p2, refresh)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(p1, p2, rtol=1e-12, atol=1e-15)


def test_second_order_certificates_give_the_first_order_verdicts_with_fewer_queries(robot, scan):
    """The same 150 random edges in clutter and against the tank walls, checked with and without
    the second-order bound: the same verdicts (and, where a first-order check finds a violation,
    the second-order one finds one too), with fewer Coal queries in all; with the compiled
    bookkeeping and with its numpy twin (``scan``). Each verdict is also checked independently: a
    refused edge's configuration is within the margin for a fresh model, and the first 8 edges
    passed keep the margin at every sample of the dense check of ``tests/independent.py``."""
    from independent import path_clearance

    cm2, _ = _grazing_model(robot)
    obs = list(cm2.scene)
    cm1 = CollisionModel(robot, Scene(obs), second_order=False)
    counts = [0, 0]
    for j, cm in enumerate((cm1, cm2)):
        real = cm._compute_pair

        def counted(gm, gd, k, real=real, j=j):
            counts[j] += 1
            return real(gm, gd, k)

        cm._compute_pair = counted
    rng = np.random.default_rng(5)
    n = ok = 0
    edges = 150 if scan == "compiled" else 60  # the numpy twin is slower: the first 60 edges
    while n < edges:
        a = robot.random_q(rng)
        b = np.clip(a + rng.normal(0.0, 0.5, 4), robot.q_min, robot.q_max)
        if not (cm1.is_valid(a, 0.003) and cm1.is_valid(b, 0.003)):
            continue
        (v1, _), (v2, bad) = cm1.segment_clear(a, b, 0.003), cm2.segment_clear(a, b, 0.003)
        assert v1 == v2
        if not v2:
            assert CollisionModel(robot, Scene(obs)).min_distance(bad) <= 0.003
        elif ok < 8:
            assert path_clearance(robot, Scene(obs), [a, b], 0.002) > 0.003
        n += 1
        ok += v1
    assert 0.13 * edges <= ok <= 0.93 * edges, ok
    assert counts[1] < 0.8 * counts[0], counts


def test_lever_models_are_shared_only_between_the_same_shapes(robot):
    """Collision models of the same arm and obstacles share one lever model (building it costs
    more than the rest of a short query); another obstacle, or the arm carrying a payload, gets its
    own, with its own bounds."""
    from alpha5_planner.collision.payload import Payload, PayloadCollisionModel, fish_capsule

    a = CollisionModel(robot, load_scene("clutter")).lever_model()
    b = CollisionModel(robot, load_scene("clutter")).lever_model()
    assert a is b
    moved = Scene([Obstacle.sphere("fish_a", [0.3, 0.1, 0.1], 0.03)])
    c = CollisionModel(robot, moved).lever_model()
    assert c is not a
    fish = Payload("fish", fish_capsule(0.02, 0.15), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.05])))
    d = PayloadCollisionModel(robot, load_scene("clutter"), fish).lever_model()
    assert d is not a and d.n_shapes == a.n_shapes + 1
    assert np.all(d.constant[-1, :4] > 0)  # the payload, on the jaws, moves with every joint


def test_scenes_with_as_many_obstacles_share_a_lever_model_with_the_bounds_of_their_own(robot, rng):
    """Obstacles are fixed in the world: no lever bound reads their shape or pose, so a scene of
    other obstacles, as many, shares the lever model, and its pairs' rate bounds are the ones of a
    lever model built for it alone."""
    from alpha5_planner.collision.motion_bounds import LeverModel

    def scene(seed):
        r = np.random.default_rng(seed)
        return Scene([Obstacle.sphere(f"s{i}", r.uniform(-0.4, 0.4, 3), 0.03) for i in range(4)]
                     + [Obstacle.box("b", [0.3, 0.0, 0.1], [0.05, 0.05, 0.05])])

    a, b = CollisionModel(robot, scene(1)), CollisionModel(robot, scene(2))
    assert b.lever_model() is a.lever_model()
    own = LeverModel(b.model, b.geom_model, b.geom_model.ngeoms)
    for _ in range(20):
        path = np.array([robot.random_q(rng) for _ in range(3)])
        np.testing.assert_array_equal(b.lever_model().pair_rates(path, *b._pair_idx), own.pair_rates(path, *b._pair_idx))
        np.testing.assert_array_equal(b.lever_model().profile(path), own.profile(path))
    np.testing.assert_array_equal(b.lever_bounds(), own.pair_constant(*b._pair_idx).reshape(len(b.pairs), 4))
    rows_b, _ = b._graze_table()
    assert not np.array_equal(rows_b, a._graze_table()[0])  # the grazing rows are each scene's own


def test_a_self_pair_whose_lower_shape_has_no_extreme_points_gets_no_grazing_bound(robot):
    """The lower shape's support is the largest height of its extreme points: with none (an empty
    range in the row), the bound gives nothing rather than an infinite clearance."""
    from alpha5_planner.collision.motion_bounds import GRAZE_SELF, _graze_py

    cm = CollisionModel(robot)
    lm = cm.lever_model()
    rows, _ = cm._graze_table()
    k = int(np.flatnonzero(rows[:, 0] == GRAZE_SELF)[0])
    row = rows[k].copy()
    row[14] = row[13]  # no points
    q = robot.random_q(np.random.default_rng(0))
    out = _graze_py(q, np.full(4, 0.1), 0.1, np.array([0.0, 0.0, 1.0]), 0.003, row, lm.kin, lm._pts, 1.0, np.zeros(4), False)
    assert out[0] == 0.0 and out[1] == -np.inf



def test_the_grazing_bound_holds_for_the_point_of_the_jaws_that_curves_most(robot):
    """The second-order term ``a = sum|dq| * rate`` against the worst case found by optimising
    (Nelder-Mead over the configuration, the piece's direction and the extreme point): a corner of
    the fixed jaw near the base axis whose height above a plane (the normal: where it curves away
    from its tangent) falls to second order by 0.725 of ``a``. One extreme point alone (its own
    row), the plane 1 m below it: the bound's slack at the piece's end must be at most the exact
    slack there (the bound's own ``g`` at the end configuration). ``a`` halved promises 1.45x less
    than this point's curvature, and fails (the random pieces of the test above never come close)."""
    from alpha5_planner.collision.motion_bounds import _graze_py

    cm, rows = _grazing_model(robot)
    lm = cm.lever_model()
    a_idx, b_idx = cm._pair_idx
    k = next(i for i, p in enumerate(cm.pairs) if (p.arm_name, p.other_name) == ("jaw_fixed", "fish_c"))
    row = rows[k].copy()
    pt = int(row[16]) + 2
    row[16], row[17] = pt, pt + 1  # this extreme point alone
    q = np.array([1.984724970484253, 3.1105559322812564, 3.1109484469144704, 1.5715106336976215])
    dq = np.array([-0.14348994543801002, -0.015721967921322813, 5.013464560207293e-05, 0.004241871143307655])
    dq *= 0.05 / np.linalg.norm(dq)
    q1 = q + dq
    body = int(row[18])

    def point(x):
        cm.update(q + x * dq)
        return cm.data.oMi[body].act(lm._pts[pt])

    w0, w1 = point(0.0), point(1.0)
    resid = w1 - w0 - (point(1e-6) - w0) / 1e-6
    plane = np.r_[-resid / np.linalg.norm(resid), 1.0]
    rate = lm.pair_rates(np.array([q, q1]), a_idx, b_idx)[0][k]
    a = np.abs(dq).sum() * rate
    assert np.linalg.norm(resid) > 0.7 * a  # the point curves by more than half what the bound allows
    _, _, here = _graze_py(q, dq, rate, np.zeros(3), -10.0, row, lm.kin, lm._pts, 1.0, plane, True)
    margin = here - 11.0  # the plane 1 m below the point: g(0) = 1 m
    t, end, g0 = _graze_py(q, dq, rate, np.zeros(3), margin, row, lm.kin, lm._pts, 1.0, plane, True)
    _, _, g_end = _graze_py(q1, dq, rate, np.zeros(3), margin, row, lm.kin, lm._pts, 1.0, plane, True)
    assert g0 == pytest.approx(1.0, abs=1e-9) and t >= 1.0 and np.isfinite(end)
    assert end <= g_end + 1e-12, (end - g_end) / a
