"""FieldState's contracts, each asserted where a field's comparisons cannot see it (issue 16, key ``field_state``).

The field tests compare the compiled bookkeeping with the numpy path and the pruned field with the
exact one: a bug both paths share, or one in what the state reports between evaluations, passes
them. These tests pin those down, on both paths (``path``: the compiled bookkeeping, or the numpy
path every state without numba runs): what is known before any update and without pairs, that a
step from or to a contact is never certified, that a scene change is seen at the same
configuration, that an exact state computes every pair, that pairs left behind are no longer
active, the shapes of the per-update outputs, signed distances in contact, and the joint-space
gradients of several terms adding up.
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.fields import JointAttraction, PotentialField, pf_field
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.planners.pf import PFOptions
from alpha5_planner.scene import Obstacle, Scene

Q0 = np.array([1.0, 1.9, 2.0, 0.5])  # the jaws in front of the arm, every joint well inside its limits
Q_FAR = Q0 + np.array([2.0, 0.0, 0.0, 0.0])  # the base turned away: the jaws 0.3 m and more from the ball
GOAL = np.radians([200.0, 150.0, 60.0, 30.0])


@pytest.fixture(params=["compiled", "numpy"])
def path(request):
    return request.param


def _field(robot, scene, path, **kw):
    f = pf_field(robot, scene, GOAL, PFOptions(), **kw)
    if path == "numpy":
        f.state.compiled = False
    else:
        assert f.state.compiled  # numba is in the dev extra
    return f


def _tip(robot, q) -> np.ndarray:
    return Kinematics(robot).update(q).frame_position("jaw_tip")


def _ball_near(robot, gap: float) -> Obstacle:
    """A 1 cm ball ``gap`` [m] above the jaw tip at Q0 (negative: the tip inside it)."""
    return Obstacle.sphere("ball", _tip(robot, Q0) + np.array([0.0, 0.0, 0.01 + gap]), 0.01)


def _pair(field, name: str) -> int:
    return next(i for i, p in enumerate(field.collision.pairs) if p.other_name == name and p.arm_name.startswith("jaw"))


def test_before_any_update_nothing_is_known(robot, path):
    f = _field(robot, Scene([_ball_near(robot, 0.02)]), path)
    b = f.pair_bounds()
    assert b.dtype == float and b.shape == (len(f.collision.pairs),) and np.all(b == -np.inf)
    assert f.clearance() == -np.inf
    _empty_outputs(f.state)
    assert f.state.q is None and f.state.computed == 0


def _empty_outputs(st) -> None:
    """No pair active: the per-update outputs empty, with their shapes and types."""
    assert st.active.shape == (0,) and st.active.dtype.kind == "i"
    assert st.distance.shape == (0,) and st.distance.dtype == float
    assert st.point_arm.shape == (0, 3) and st.point_other.shape == (0, 3)


def test_a_state_without_pairs_is_clear_everywhere(robot, path):
    cm = CollisionModel(robot, None, self_collision=False)
    f = PotentialField(cm, [JointAttraction(q_goal=GOAL, weights=np.ones(4), gain=1.0, d=1.0)])
    if path == "numpy":
        f.state.compiled = False
    assert f.state.n_pairs == 0
    f.evaluate(Q0)
    assert f.clearance() == np.inf and f.pair_bounds().shape == (0,)
    assert f.state.segment_certified(np.zeros(0), Q0, np.zeros(0), Q_FAR)  # nothing to hit


def test_a_step_from_or_to_a_contact_is_never_certified(robot, path):
    """Bounds far (10 cm) on every pair but one, which is 0 (touching) or below at one end: a
    step of 1e-4 rad is certified with every pair far, and never with the touching one, whichever
    end it is at (both certificates, the whole-range levers' and the step's own rates)."""
    f = _field(robot, Scene([_ball_near(robot, 0.02)]), path)
    st = f.state
    f.evaluate(Q0)
    P = st.n_pairs
    a, b = Q0, Q0 + 1e-4
    far = np.full(P, 0.1)
    assert st.segment_certified(far, a, far.copy(), b)
    for k in (0, P // 2, P - 1):
        for touch in (0.0, -0.002):
            bad = far.copy()
            bad[k] = touch
            assert not st.segment_certified(bad, a, far, b), (k, touch)
            assert not st.segment_certified(far, a, bad, b), (k, touch)


def test_a_scene_change_is_seen_at_the_same_configuration(robot, path):
    """The ball moved next to the jaws while the arm stands still: the next update computes it
    (the field equals a new exact field's), and the walk goes on from there with the pairs'
    bookkeeping as before (a few small steps, each equal to the exact field's)."""
    scene = Scene([Obstacle.sphere("ball", _tip(robot, Q0) + np.array([0.0, 0.0, 0.3]), 0.01)])
    f = _field(robot, scene, path)
    rng = np.random.default_rng(3)
    for dq in rng.normal(0.0, 0.02, (6, 4)):  # pairs pruned and switched off on the way
        f.evaluate(Q0 + dq)
    f.evaluate(Q0)
    k = _pair(f, "ball")
    assert k not in f.state.active.tolist()
    scene.move("ball", _tip(robot, Q0) + np.array([0.0, 0.0, 0.03]))
    ref = pf_field(robot, scene, GOAL, PFOptions(), exact=True)  # built after the move; exact: every pair, every time
    for q in [Q0, *(Q0 + dq for dq in rng.normal(0.0, 0.005, (5, 4)))]:
        U, g = f.evaluate(q)
        U_ref, g_ref = ref.evaluate(q)
        assert U == pytest.approx(U_ref, rel=1e-9) and np.allclose(g, g_ref, rtol=1e-7, atol=1e-9)
        assert k in f.state.active.tolist()


def test_a_state_is_lazy_unless_asked_to_be_exact(robot):
    from alpha5_planner.fields.base import FieldState

    cm = CollisionModel(robot, Scene([_ball_near(robot, 0.02)]))
    st = FieldState(cm, np.full(len(cm.pairs), 0.08))
    assert st.exact is False and st.compiled  # numba is in the dev extra
    st.update(Q0)
    st.update(Q0 + 1e-7)
    assert st.computed < st.n_pairs  # pairs far beyond their cutoff not computed again


def test_an_exact_state_computes_every_pair_at_every_update(robot):
    f = pf_field(robot, Scene([_ball_near(robot, 0.02)]), GOAL, PFOptions(), exact=True)
    assert not f.state.compiled
    for dq in (0.0, 1e-6, 1e-3):
        f.evaluate(Q0 + dq)
        assert f.state.computed == f.state.n_pairs  # a lazy state computes none of them on such steps


def test_pairs_left_behind_are_no_longer_active(robot, path):
    """Near the ball, then turned away from it: no pair is active any more, the repulsion is 0,
    and the outputs are empty with their shapes."""
    f = _field(robot, Scene([_ball_near(robot, 0.02)]), path)
    near = f.term_values(Q0)  # the first update (every pair computed), then straight to Q_FAR
    assert _pair(f, "ball") in f.state.active.tolist() and near["repulsive"].value > 0
    for q, computed in ((Q_FAR, None), (Q_FAR + 1e-7, 0)):  # the second within the first's budget
        terms = f.term_values(q)
        st = f.state
        assert terms["repulsive"].value == 0.0 and not np.any(terms["repulsive"].gradient)
        _empty_outputs(st)
        if computed is not None:
            assert st.computed == computed  # no pair can have come within its cutoff: none computed


def test_the_outputs_are_empty_with_their_shapes_when_no_pair_was_ever_near(robot, path):
    f = _field(robot, Scene([_ball_near(robot, 0.02)]), path)
    f.evaluate(Q_FAR)  # the first update: every pair computed, none within its cutoff
    st = f.state
    assert st.computed == st.n_pairs
    _empty_outputs(st)


@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_a_penetrating_pair_has_its_signed_distance(robot, path, shape):
    """The jaw tip 4 mm inside a ball, or 1 cm inside a 3 cm cube: the state's distance of that
    pair is negative, Coal's signed distance (as the collision model measures it), not 0 (what
    Coal's GJK gives a box when its request does not ask for the penetration depth)."""
    if shape == "sphere":
        ob = _ball_near(robot, -0.004)
    else:
        ob = Obstacle.box("ball", _tip(robot, Q0) + np.array([0.0, 0.0, 0.006]), (0.03, 0.03, 0.03))
    scene = Scene([ob])
    f = _field(robot, scene, path)
    f.evaluate(Q0)
    k = _pair(f, "ball")
    st = f.state
    i = st.active.tolist().index(k)
    d_ref = CollisionModel(robot, scene).distances(Q0)
    ref = [d for p, d in zip(d_ref.pairs, d_ref.distance) if p.other_name == "ball" and p.arm_name == f.collision.pairs[k].arm_name]
    assert st.distance[i] < -0.001 and st.distance[i] == pytest.approx(ref[0], abs=1e-9)


def test_joint_space_gradients_of_several_terms_add_up(robot, path):
    """Two joint attractions (quadratic, gains 1 and 3, goals apart): the field's gradient is the
    sum of the two closed forms ``gain * W^2 (q - goal)``."""
    g1, g2 = np.array([0.5, 1.5, 1.5, 0.0]), np.array([2.0, 2.5, 1.0, 1.0])
    w = np.array([1.0, 2.0, 0.5, 1.0])
    cm = CollisionModel(robot, Scene([_ball_near(robot, 0.02)]))
    f = PotentialField(cm, [JointAttraction(q_goal=g1, weights=w, gain=1.0, d=100.0, name="a"),
                            JointAttraction(q_goal=g2, weights=w, gain=3.0, d=100.0, name="b")])
    if path == "numpy":
        f.state.compiled = False
    for q in (Q0, Q_FAR):
        U, g = f.evaluate(q)
        expect = 1.0 * w**2 * (q - g1) + 3.0 * w**2 * (q - g2)
        np.testing.assert_allclose(g, expect, rtol=1e-12, atol=1e-12)
        assert U == pytest.approx(0.5 * np.sum((w * (q - g1)) ** 2) + 1.5 * np.sum((w * (q - g2)) ** 2), rel=1e-12)


def test_a_term_must_say_how_it_evaluates():
    from alpha5_planner.fields.base import FieldTerm

    class Incomplete(FieldTerm):
        pass

    assert Incomplete().cutoff_for_pairs(None) is None  # a term that uses no pairs by default
    with pytest.raises(NotImplementedError):
        Incomplete().evaluate(None)


def test_the_state_keeps_its_configuration_and_cutoffs_as_floats(robot, path):
    """A configuration or cutoffs given as integers (lists, say) are held as floats: the terms and
    a user reading ``state.q`` or ``state.cutoffs`` get the numbers the arm reports, not integers
    that floor whatever is written into them."""
    from alpha5_planner.fields.base import FieldState

    cm = CollisionModel(robot, Scene([_ball_near(robot, 0.02)]))
    st = FieldState(cm, [0] * len(cm.pairs))
    assert st.cutoffs.dtype == float
    f = _field(robot, Scene([_ball_near(robot, 0.02)]), path)
    q_int = [1, 2, 2, 0]
    U_i, g_i = f.evaluate(q_int)
    assert f.state.q.dtype == float
    U_f, g_f = _field(robot, Scene([_ball_near(robot, 0.02)]), path).evaluate(np.array(q_int, dtype=float))
    assert U_i == U_f and np.array_equal(g_i, g_f)
