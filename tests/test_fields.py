"""Every field term's gradient against central finite differences, at random configurations."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.fields import JointAttraction, PotentialField, Repulsion, pf_field, thesis_field
from alpha5_planner.fields.potential import point_attraction
from alpha5_planner.planners.pf import PFOptions
from alpha5_planner.scene import Obstacle, Scene

Q_GOAL = np.radians([200.0, 150.0, 60.0, 30.0])


def _tight(field: PotentialField) -> PotentialField:
    for gd in (field.collision.geom_data, field.state.geom_data):  # GJK to 1e-12 so finite differences mean something
        for req in gd.distanceRequests:
            req.gjk_tolerance = 1e-12
            req.epa_tolerance = 1e-12
    return field


def _check(field: PotentialField, q, eps=1e-6, rtol=1e-4, atol=1e-7):
    """Central differences; ``atol`` is relative to the largest gradient component."""
    U, g = field.evaluate(q)
    fd = np.array([(field.value(q + eps * e) - field.value(q - eps * e)) / (2 * eps) for e in np.eye(4)])
    scale = max(1.0, float(np.abs(fd).max()))
    np.testing.assert_allclose(g, fd, rtol=rtol, atol=atol * scale)
    return U, g


@pytest.mark.parametrize("d, regime", [(10.0, "quadratic"), (0.01, "conic")])
def test_point_attraction_gradient(robot, rng, d, regime):
    term = point_attraction(robot, ("dh1", "dh2", "dh3", "dh4", "jaw_tip"), (1.0, 2.0, 0.5, 1.5, 3.0), Q_GOAL, d)
    field = PotentialField(CollisionModel(robot, Scene(), self_collision=False), [term], exact=True)
    for q in robot.random_q(rng, 10):
        field.evaluate(q)
        e = np.linalg.norm(term.positions(field.state) - term.targets, axis=1)
        assert np.all(e <= d) if regime == "quadratic" else np.sum(e > d) >= 3
        _check(field, q)


@pytest.mark.parametrize("d", [100.0, 0.05])
def test_joint_attraction_gradient(robot, rng, d):
    term = JointAttraction(q_goal=Q_GOAL, weights=np.array([1.0, 2.0, 0.5, 0.3]), gain=1.5, d=d)
    field = PotentialField(CollisionModel(robot, Scene(), self_collision=False), [term], exact=True)
    for q in robot.random_q(rng, 10):
        _check(field, q)


OBSTACLES = {
    "point": lambda c: Obstacle.point("o", c),
    "sphere": lambda c: Obstacle.sphere("o", c, 0.03),
    "box": lambda c: Obstacle.box("o", c, (0.06, 0.04, 0.08), rpy=(0.3, -0.2, 0.5)),
    "cylinder": lambda c: Obstacle.cylinder("o", c, 0.02, 0.12, rpy=(0.5, 0.1, 0.0)),
    "capsule": lambda c: Obstacle.capsule("o", c, 0.02, 0.1, rpy=(0.0, 0.7, 0.2)),
}


def _near_configurations(robot, rng, scene_for, d0, n=6):
    """Configurations with at least one arm-obstacle pair inside d0 and none in contact."""
    from alpha5_planner.kinematics import Kinematics

    kin = Kinematics(robot)
    out = []
    while len(out) < n:
        q = robot.random_q(rng)
        tip = kin.update(q).frame_position("jaw_tip")
        centre = tip + rng.normal(size=3) * 0.01 + np.array([0.0, 0.0, 0.06])
        scene = scene_for(centre)
        cm = CollisionModel(robot, scene, self_collision=False)
        d = cm.distances(q).distance
        if 0.005 < d.min() < d0 * 0.8:
            out.append((q, scene))
    return out


@pytest.mark.parametrize("kind", list(OBSTACLES))
def test_repulsive_gradient_every_obstacle_type(robot, rng, kind):
    for q, scene in _near_configurations(robot, rng, lambda c: Scene([OBSTACLES[kind](c)]), 0.08):
        field = _tight(PotentialField(CollisionModel(robot, scene, self_collision=False), [Repulsion(1e-4, 0.08)], exact=True))
        # GJK/EPA shapes (box, cylinder) give witness points to ~1e-5 of the gradient's scale
        U, g = _check(field, q, eps=1e-7, rtol=2e-3, atol=1e-4)
        assert U > 0 and np.abs(g).max() > 0


def test_repulsive_gradient_floor_and_walls(robot, rng):
    scene = Scene([Obstacle.floor(-0.05), Obstacle.halfspace("wall", (-1.0, -0.3, 0.0), -0.25)])
    checked = 0
    for q in robot.random_q(rng, 200):
        field = _tight(PotentialField(CollisionModel(robot, scene, self_collision=False), [Repulsion(1e-4, 0.1)], exact=True))
        field.evaluate(q)
        d = field.state.distance
        if len(d) and d.min() > 0.005:
            _check(field, q, rtol=1e-4)
            checked += 1
        if checked == 6:
            break
    assert checked == 6


def test_repulsive_gradient_self_pairs(robot, rng):
    checked = 0
    for q in robot.random_q(rng, 400):
        cm = CollisionModel(robot, Scene())
        field = _tight(PotentialField(cm, [Repulsion(delta_self=1e-4, d0_self=0.06)], exact=True))
        field.evaluate(q)
        if len(field.state.distance) and field.state.distance.min() > 0.004:
            assert all(cm.pairs[k].kind == "self" for k in field.state.active)
            _check(field, q, eps=1e-7, rtol=2e-3)
            checked += 1
        if checked == 6:
            break
    assert checked == 6


def test_whole_fields_gradients(robot, rng):
    scene = Scene([Obstacle.sphere("s", (0.2, 0.0, 0.25), 0.04), Obstacle.floor(-0.1)])
    opts = PFOptions(point_gains=(0.5, 1.0, 1.0), d0=0.1, d0_self=0.03)
    n = 0
    for q in robot.random_q(rng, 60):
        if CollisionModel(robot, scene).min_distance(q) < 0.004:
            continue
        _check(_tight(pf_field(robot, scene, Q_GOAL, opts, exact=True)), q, eps=1e-7, rtol=2e-3)
        _check(_tight(thesis_field(robot, scene, Q_GOAL, exact=True)), q, eps=1e-7, rtol=2e-3)
        n += 1
        if n == 5:
            break
    assert n == 5


def side_by_side(reference, other, a, b, n, *, rel_u, rel_g, abs_g=lambda g: 1e-12):
    """Both fields evaluated at ``n`` evenly spaced points of the straight joint segment ``a`` -> ``b``
    (the reference first): the same value (to ``rel_u``, 1e-12 absolute) and gradient (to ``rel_g``,
    ``abs_g(reference gradient)`` absolute) at each; yields each q after its check."""
    for s in np.linspace(0.0, 1.0, n):
        q = a + s * (b - a)
        U_ref, g_ref = reference.evaluate(q)
        U, g = other.evaluate(q)
        assert U == pytest.approx(U_ref, rel=rel_u, abs=1e-12)
        np.testing.assert_allclose(g, g_ref, rtol=rel_g, atol=abs_g(g_ref))
        yield q


def test_pruned_field_equals_exact_field(robot, rng):
    """Skipping pairs by the distance bound changes nothing: same value and gradient along a path."""
    scene = Scene([Obstacle.sphere("s", (0.2, 0.0, 0.25), 0.04), Obstacle.box("b", (-0.1, 0.2, 0.1), (0.1, 0.1, 0.1))])
    exact = pf_field(robot, scene, Q_GOAL, PFOptions(), exact=True)
    pruned = pf_field(robot, scene, Q_GOAL, PFOptions())
    a, b = robot.random_q(rng, 2)
    skipped = 0
    for q in side_by_side(exact, pruned, a, b, 300, rel_u=1e-9, rel_g=1e-9):
        skipped += pruned.state.computed < len(pruned.collision.pairs)
        assert pruned.clearance() <= exact.collision.min_distance(q) + 1e-9  # a true lower bound
    assert skipped > 100


def test_term_values_add_up(robot):
    scene = Scene([Obstacle.sphere("s", (0.2, 0.0, 0.25), 0.04)])
    field = pf_field(robot, scene, Q_GOAL, PFOptions(point_gains=(1.0, 1.0, 1.0)), exact=True)
    q = np.radians([190, 140, 70, 20])
    terms = field.term_values(q)
    assert set(terms) == {"joint_attractive", "attractive", "repulsive"}
    U, g = field.evaluate(q)
    assert sum(t.value for t in terms.values()) == pytest.approx(U)
    np.testing.assert_allclose(sum(t.gradient for t in terms.values()), g, atol=1e-12)


def test_compiled_bookkeeping_equals_the_numpy_path(robot, rng):
    """With numba present the pair bookkeeping is compiled; both paths give the same field."""
    from alpha5_planner.fields import _kernels

    # numba is in the dev extra: without it this test fails rather than skip, so losing the
    # compiled path cannot pass unnoticed (a user without [fast] runs the numpy path)
    assert _kernels.AVAILABLE, "numba is not installed (pip install alpha5_planner[fast] or [dev])"
    scene = Scene([Obstacle.sphere("s", (0.2, 0.0, 0.25), 0.04), Obstacle.box("b", (-0.1, 0.2, 0.1), (0.1, 0.1, 0.1))])
    compiled = pf_field(robot, scene, Q_GOAL, PFOptions())
    plain = pf_field(robot, scene, Q_GOAL, PFOptions())
    plain.state.compiled = False
    assert compiled.state.compiled
    a, b = robot.random_q(rng, 2)
    for s in np.linspace(0, 1, 400):
        q = a + s * (b - a)
        Uc, gc = compiled.evaluate(q)
        Up, gp = plain.evaluate(q)
        assert Uc == Up and np.array_equal(gc, gp)
        assert compiled.state.computed == plain.state.computed
        np.testing.assert_allclose(compiled.pair_bounds(), plain.pair_bounds(), rtol=0, atol=1e-15)  # summation order


def _active_configurations(robot, field, rng, n_each=30):
    """Configurations along random segments where the field has active obstacle and self pairs."""
    out, seen = [], {"obstacle": 0, "self": 0}
    for _ in range(2000):
        a, b = robot.random_q(rng, 2)
        for s in np.linspace(0, 1, 40):
            q = a + s * (b - a)
            field.evaluate(q)
            kinds = {field.collision.pairs[k].kind for k in field.state.active.tolist()}
            for k in kinds:
                seen[k] += 1
            if kinds:
                out.append(q)
        if min(seen.values()) >= n_each:
            break
    return out


def test_compiled_repulsion_and_gradient_equal_the_numpy_path_where_pairs_are_active(robot, rng):
    """The repulsion and the gradient assembly run compiled (``_kernels.repulse``,
    ``_kernels.joint_gradient``) when numba is there: at configurations with active obstacle and
    self pairs, and at penetration (Coal's normal), they equal the numpy path to rounding."""
    import pinocchio as pin

    from alpha5_planner.queries import load_scene
    from alpha5_planner.fields import _kernels

    assert _kernels.AVAILABLE
    scene = load_scene("clutter")
    q_touch = np.radians([40.0, 120.0, 70.0, 30.0])
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q_touch)
    scene.add(Obstacle.sphere("touch", tuple(data.oMf[robot.frame_id("jaw_tip")].translation), 0.01))
    opts = PFOptions(d0_self=0.03, delta_self=1e-5)
    field = pf_field(robot, scene, Q_GOAL, opts)
    st = field.state
    assert st.compiled
    qs = [q_touch] + _active_configurations(robot, field, rng)
    kinds = set()
    touching = 0

    def terms(compiled, gradient=True):
        # the same state (the same Coal answers): only the terms and the assembly differ
        st.compiled = compiled
        st.reset_gradient()
        U = sum(t.evaluate(st, gradient) for t in field.terms)
        g = st.joint_gradient().copy() if gradient else None
        st.compiled = True
        return U, g

    for q in qs:
        st.update(q)
        kinds |= {field.collision.pairs[k].kind for k in st.active.tolist()}
        touching += bool(len(st.distance)) and float(st.distance.min()) <= 1e-9
        (Uc, gc), (Up, gp) = terms(True), terms(False)
        assert Uc == pytest.approx(Up, rel=1e-13, abs=1e-15)
        np.testing.assert_allclose(gc, gp, rtol=1e-11, atol=1e-13 * max(1.0, float(np.abs(gp).max())))
        assert terms(True, gradient=False)[0] == pytest.approx(Up, rel=1e-13, abs=1e-15)  # the value-only path
    assert kinds == {"obstacle", "self"}
    assert touching >= 1, "no configuration in contact was met: the contact normal branch went unchecked"


def _two_obstacles() -> Scene:
    return Scene([Obstacle.sphere("s", (0.2, 0.0, 0.25), 0.04), Obstacle.box("b", (-0.1, 0.2, 0.1), (0.1, 0.1, 0.1))])


def _bounded_steps(robot, rng, field, n: int, lo: float, hi: float):
    """``n`` random steps ``a -> b`` of 10**U(lo, hi) rad per joint (clipped to the limits), each
    with the field's pair bounds at both ends: ``(a, bounds at a, b, bounds at b)``."""
    for _ in range(n):
        a = robot.random_q(rng)
        b = np.clip(a + rng.normal(0.0, 10 ** rng.uniform(lo, hi), 4), robot.q_min, robot.q_max)
        field.evaluate(a)
        ba = field.pair_bounds()
        field.evaluate(b)
        yield a, ba, b, field.pair_bounds()


def test_compiled_segment_certificate_equals_the_numpy_one(robot, rng):
    """The descent's certificate of a step from the pair bounds at its ends (compiled with numba)
    gives the numpy path's verdict, both ways, on steps of every size near obstacles."""
    field = pf_field(robot, _two_obstacles(), Q_GOAL, PFOptions())
    st = field.state
    verdicts = set()
    for a, ba, b, bb in _bounded_steps(robot, rng, field, 300, -3, -0.5):
        st.compiled = False
        plain_bb = field.pair_bounds()
        plain = st.segment_certified(ba, a, bb, b)
        st.compiled = True
        np.testing.assert_allclose(bb, plain_bb, rtol=0, atol=1e-15)
        assert st.segment_certified(ba, a, bb, b) == plain
        verdicts.add(plain)
    assert verdicts == {True, False}


def test_a_step_certified_by_its_own_lever_bounds_is_free(robot, rng):
    """When the whole-range levers cannot certify a descent step from the pair bounds at its ends,
    the step's own lever bounds (the advancement's configuration-dependent rates) may: every step
    so certified, among 600 of every size near two obstacles, is free under an independent dense
    check (tests/independent.py), and that second certificate certifies steps the first does not."""
    from alpha5_planner.fields import _kernels
    from independent import path_is_free

    scene = _two_obstacles()
    field = pf_field(robot, scene, Q_GOAL, PFOptions())
    st = field.state
    by_rates = refused = 0
    for a, ba, b, bb in _bounded_steps(robot, rng, field, 600, -2.5, -0.7):
        whole_range = bool(_kernels.segment_certified(ba, bb, st._lever, a, b))
        ok = st.segment_certified(ba, a, bb, b)
        assert ok or not whole_range  # the second certificate only adds
        if ok:
            assert path_is_free(robot, scene, np.array([a, b]), resolution=0.0005)
            by_rates += not whole_range
        else:
            refused += 1
    assert by_rates >= 5 and refused >= 20, (by_rates, refused)  # 9 and 257 with the seeded generator


def test_compiled_step_certificate_equals_the_numpy_one_on_bounds_of_every_sign(robot, rng):
    """The step certificate is a function of two bound vectors and two configurations: on
    synthetic bounds (negative, exactly zero, positive) the compiled and numpy verdicts agree."""
    from alpha5_planner.queries import load_scene

    field = pf_field(robot, load_scene("clutter"), Q_GOAL, PFOptions())
    st = field.state
    P = st.n_pairs
    verdicts = set()
    for _ in range(400):
        ba = rng.choice([-0.01, 0.0, 0.001, 0.02, 0.05], size=P) * (rng.uniform(size=P) < 0.9) + rng.uniform(0, 0.05, P) * (rng.uniform(size=P) < 0.5)
        bb = rng.choice([-0.01, 0.0, 0.001, 0.02, 0.05], size=P) + rng.uniform(0, 0.05, P) * (rng.uniform(size=P) < 0.5)
        if rng.uniform() < 0.3:
            ba[rng.integers(P)] = 0.0
        if rng.uniform() < 0.3:
            bb[rng.integers(P)] = 0.0
        if rng.uniform() < 0.5:
            ba, bb = np.abs(ba) + 1e-3, np.abs(bb) + 1e-3
        if rng.uniform() < 0.4:  # every pair far, but one: not positive at one end (zero or below)
            ba, bb = rng.uniform(0.08, 0.1, P), rng.uniform(0.08, 0.1, P)
            (ba if rng.uniform() < 0.5 else bb)[rng.integers(P)] = rng.choice([0.0, -0.002])
        a = robot.random_q(rng)
        b = a + rng.normal(0.0, 10 ** rng.uniform(-3, -1), 4)
        st.compiled = False
        plain = st.segment_certified(ba, a, bb, b)
        st.compiled = True
        assert st.segment_certified(ba, a, bb, b) == plain
        verdicts.add(plain)
    assert verdicts == {True, False}


def test_compiled_field_follows_a_walk_in_and_out_of_the_cutoffs_as_the_numpy_one(robot, rng):
    """Two fields on the clutter scene walked along the same small steps, one with the compiled
    bookkeeping and one with the numpy path: the same values and gradients at every step (to
    Coal's tolerance: each keeps its own warm-started queries) while pairs come inside their
    cutoffs and leave them, and the same pairs active."""
    from alpha5_planner.queries import load_scene

    scene = load_scene("clutter")
    compiled = pf_field(robot, scene, Q_GOAL, PFOptions())
    plain = pf_field(robot, scene, Q_GOAL, PFOptions())
    plain.state.compiled = False
    entered = left = 0
    for _ in range(30):
        a, b = robot.random_q(rng, 2)
        before = 0
        for _q in side_by_side(plain, compiled, a, b, 120, rel_u=1e-6, rel_g=1e-5,
                               abs_g=lambda g: 1e-9 * max(1.0, float(np.abs(g).max()))):
            assert sorted(compiled.state.active.tolist()) == sorted(plain.state.active.tolist())
            now = len(compiled.state.active)
            entered += now > before
            left += now < before
            before = now
        if entered >= 10 and left >= 10:
            break
    assert entered >= 10 and left >= 10
