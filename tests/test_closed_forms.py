"""Fields and the line search against closed forms, not against themselves.

The gradient tests of ``test_fields.py`` compare a field with finite differences of the *same*
field: they catch an inconsistent gradient, never a wrong field. Here every expected number comes
from a formula written out in the test:

- the repulsive term on a one-sphere arm (a sphere of radius r fixed on the wrist body) against a
  point obstacle: the distance is ``|c(q) - o| - r`` from forward kinematics alone, its gradient
  ``n . dc/dq`` (any point of the sphere on the line through its centre moves, along n, as the
  centre does), the value ``1/2 delta (1/rho - 1/d0)^2`` inside d0, zero beyond, continuous at d0;
- at contact (penetrating), the gradient still points out: a descent step increases the distance;
- the attractive profiles against the quadratic-conic formula and its continuity at d;
- the Wolfe line search on a cubic whose first trial step satisfies the curvature condition but
  not Armijo (an ascent step): it must not be accepted.
"""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alpha5_planner.collision import CollisionModel
from alpha5_planner.fields import JointAttraction, PotentialField, Repulsion, thesis_field
from alpha5_planner.fields.attractive import quadratic_conic
from alpha5_planner.fields.potential import point_attraction
from alpha5_planner.scene import Obstacle, Scene
from alpha5_planner.search import wolfe_line_search

WRIST = 4  # Pinocchio joint id of the wrist (joints are base 1, shoulder 2, elbow 3, wrist 4)
R_BALL = 0.02  # [m]
OFFSET = np.array([0.01, 0.0, 0.05])  # the ball's centre in the wrist joint's frame [m]
Q = np.radians([120.0, 100.0, 110.0, 40.0])


def _ball_arm(robot) -> pin.GeometryModel:
    gm = pin.GeometryModel()
    gm.addGeometryObject(pin.GeometryObject("ball", WRIST, WRIST, pin.SE3(np.eye(3), OFFSET), coal.Sphere(R_BALL)))
    return gm


def _centre(robot, q) -> np.ndarray:
    """The ball's centre in the world, from forward kinematics only."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, np.asarray(q, float))
    return data.oMi[WRIST].act(OFFSET)


def _centre_jacobian(robot, q, eps=1e-6) -> np.ndarray:
    """(3, 4) d c / d q by central differences of the kinematics (smooth: accurate to ~1e-10)."""
    return np.column_stack([(_centre(robot, q + eps * e) - _centre(robot, q - eps * e)) / (2 * eps) for e in np.eye(4)])


def _ball_field(robot, obstacle_at, delta=1e-3, d0=0.05, rho_min=1e-4):
    scene = Scene([Obstacle.point("o", obstacle_at)])
    cm = CollisionModel(robot, scene, arm_geometry=_ball_arm(robot))
    rep = Repulsion(delta_obstacle=delta, d0_obstacle=d0, rho_min=rho_min)
    return PotentialField(cm, [rep], exact=True), scene


def _expected(robot, q, o, delta, d0, rho_min=1e-4):
    """Closed-form value and gradient of the repulsion of the ball from a point at o."""
    c = _centre(robot, q)
    dist = float(np.linalg.norm(c - o))
    rho_true = dist - R_BALL
    if rho_true > d0:
        return rho_true, 0.0, np.zeros(4)
    rho = max(rho_true, rho_min)
    inv = 1 / rho - 1 / d0
    n = (c - o) / dist  # from the obstacle to the arm
    drho_dq = n @ _centre_jacobian(robot, q)
    return rho_true, 0.5 * delta * inv**2, -delta * inv / rho**2 * drho_dq


def _obstacle_at_distance(robot, q, rho, direction=(0.3, -0.5, 0.8)):
    """A point ``rho`` [m] from the ball's surface, along a fixed direction from its centre."""
    u = np.asarray(direction, float)
    u /= np.linalg.norm(u)
    return _centre(robot, q) + (R_BALL + rho) * u


@pytest.mark.parametrize("rho", [0.004, 0.01, 0.025, 0.045, 0.0499])
def test_repulsion_value_and_gradient_equal_the_closed_form_inside_the_cutoff(robot, rho):
    delta, d0 = 1e-3, 0.05
    o = _obstacle_at_distance(robot, Q, rho)
    field, _ = _ball_field(robot, o, delta, d0)
    U, g = field.evaluate(Q)
    rho_true, U_exp, g_exp = _expected(robot, Q, o, delta, d0)
    assert rho_true == pytest.approx(rho, abs=1e-12)
    assert U_exp > 0 and U == pytest.approx(U_exp, rel=1e-9)
    np.testing.assert_allclose(g, g_exp, rtol=1e-6, atol=1e-9 * np.abs(g_exp).max())
    state = field.state.update(Q)  # the term on its own adds its gradient by default
    state.reset_gradient()
    assert field.terms[0].evaluate(state) == pytest.approx(U)
    np.testing.assert_allclose(state.joint_gradient(), g, rtol=1e-12)
    # the descent direction moves the ball away from the obstacle
    assert float(-g @ (_expected(robot, Q, o, delta, d0)[2] / np.linalg.norm(g_exp))) < 0  # same line as g_exp
    n = _centre(robot, Q) - o
    assert float(n @ (_centre_jacobian(robot, Q) @ -g)) > 0


@pytest.mark.parametrize("rho", [0.0501, 0.06, 0.2])
def test_repulsion_is_zero_beyond_the_cutoff(robot, rho):
    o = _obstacle_at_distance(robot, Q, rho)
    field, _ = _ball_field(robot, o, 1e-3, 0.05)
    U, g = field.evaluate(Q)
    assert U == 0.0 and np.all(g == 0.0)


def test_repulsion_is_continuous_at_the_cutoff_and_its_slope_vanishes_there(robot):
    """U(d0 - h) = 1/2 delta (h / d0^2)^2 + O(h^3) -> 0, and dU/drho -> 0: C1 at d0."""
    delta, d0 = 1e-3, 0.05
    for h in (1e-3, 1e-4, 1e-5):
        o = _obstacle_at_distance(robot, Q, d0 - h)
        field, _ = _ball_field(robot, o, delta, d0)
        U, g = field.evaluate(Q)
        rho = d0 - h
        assert U == pytest.approx(0.5 * delta * (1 / rho - 1 / d0) ** 2, rel=1e-8)
        assert U < 0.6 * delta * (h / d0**2) ** 2  # small like h^2: no jump at the cutoff
        slope = delta * (1 / rho - 1 / d0) / rho**2
        assert np.linalg.norm(g) <= slope * np.linalg.norm(_centre_jacobian(robot, Q), 2) * (1 + 1e-6)
    # and just beyond: exactly zero
    o = _obstacle_at_distance(robot, Q, d0 + 1e-5)
    assert _ball_field(robot, o, delta, d0)[0].evaluate(Q)[0] == 0.0


def test_repulsion_moving_obstacle_sweeps_through_the_cutoff_continuously(robot):
    """The obstacle moved along a line through the cutoff: U follows the closed form at every step."""
    delta, d0 = 1e-3, 0.05
    field, scene = _ball_field(robot, _obstacle_at_distance(robot, Q, 0.1), delta, d0)
    values = []
    for rho in np.linspace(0.08, 0.01, 141):
        o = _obstacle_at_distance(robot, Q, rho)
        scene.move("o", o)
        U, _ = field.evaluate(Q)
        exp = 0.5 * delta * (1 / rho - 1 / d0) ** 2 if rho <= d0 else 0.0
        assert U == pytest.approx(exp, rel=1e-8, abs=1e-15), rho
        values.append(U)
    assert np.all(np.diff(values) >= 0)  # monotone as the obstacle approaches


def test_repulsion_at_contact_pushes_out(robot):
    """Penetrating (the witness points coincide or cross): Coal's normal, oriented to push the ball out."""
    delta, d0, rho_min = 1e-3, 0.05, 1e-4
    for depth in (0.002, 0.01):
        o = _obstacle_at_distance(robot, Q, -depth)
        field, _ = _ball_field(robot, o, delta, d0, rho_min)
        U, g = field.evaluate(Q)
        rho_true, U_exp, g_exp = _expected(robot, Q, o, delta, d0, rho_min)
        assert rho_true == pytest.approx(-depth, abs=1e-12)
        assert field.state.distance.min() < 0  # the field saw the contact
        assert U == pytest.approx(U_exp, rel=1e-9)  # capped at rho_min
        np.testing.assert_allclose(g, g_exp, rtol=1e-5, atol=1e-9 * np.abs(g_exp).max())
        # a small descent step takes the ball's centre away from the obstacle
        step = -1e-4 * g / np.linalg.norm(g)
        assert np.linalg.norm(_centre(robot, Q + step) - o) > np.linalg.norm(_centre(robot, Q) - o)


def test_repulsion_at_contact_of_the_real_arm_pushes_the_link_out(robot, rng):
    """The real link shapes against a sphere they penetrate: a descent step reduces the penetration
    (measured by an independent collision model)."""
    from alpha5_planner.kinematics import Kinematics

    kin = Kinematics(robot)
    checked = 0
    for q in robot.random_q(rng, 100):
        tip = kin.update(q).frame_position("jaw_tip")
        for lift in np.arange(0.0, 0.04, 0.002):  # raise a small sphere off the tip until it just penetrates
            scene = Scene([Obstacle.sphere("s", tip + np.array([0.0, 0.0, lift]), 0.01)])
            probe = CollisionModel(robot, scene, self_collision=False)
            d = probe.distance_values(q)
            if -0.006 < d.min() < -0.001:
                break
        else:
            continue
        k = int(np.argmin(d))
        field = PotentialField(CollisionModel(robot, scene, self_collision=False), [Repulsion(1e-3, 0.05)], exact=True)
        U, g = field.evaluate(q)
        assert U > 0 and np.linalg.norm(g) > 0
        d_after = probe.distance_values(q - 1e-3 * g / np.linalg.norm(g)).min()
        assert d_after > d[k] + 1e-4, (np.degrees(q), d[k], d_after)  # the deepest contact eases
        checked += 1
        if checked == 5:
            break
    assert checked == 5


def test_repulsion_defaults_are_the_documented_thesis_cutoff(robot):
    """The thesis's d0 = 0.08 m (docs/thesis-reproduction.md): zero at 0.0801 m, nonzero at 0.0799 m."""
    assert Repulsion().d0_obstacle == 0.08
    field = thesis_field(robot, Scene([Obstacle.point("o", (0.0, 0.0, 0.0))]), Q, exact=True)
    rep = [t for t in field.terms if isinstance(t, Repulsion)]
    assert len(rep) == 1 and rep[0].d0_obstacle == 0.08


# -- attraction ------------------------------------------------------------------------------


def test_quadratic_conic_profile_is_the_formula_and_c1_at_d():
    d, gain = 0.3, np.array([2.0])
    for x in (0.0, 0.1, 0.29, 0.3, 0.31, 2.0):
        v, s = quadratic_conic(np.array([x]), gain, d)
        exp_v = 0.5 * 2.0 * x * x if x <= d else d * 2.0 * x - 0.5 * 2.0 * d * d
        exp_s = 2.0 * x if x <= d else d * 2.0
        assert v[0] == pytest.approx(exp_v, rel=1e-12, abs=1e-15) and s[0] == pytest.approx(exp_s, rel=1e-12)
    h = 1e-9
    lo, s_lo = quadratic_conic(np.array([d - h]), gain, d)
    hi, s_hi = quadratic_conic(np.array([d + h]), gain, d)
    assert abs(hi[0] - lo[0]) < 1e-8 and abs(s_hi[0] - s_lo[0]) < 1e-8


@pytest.mark.parametrize("d", [10.0, 0.05])
def test_joint_attraction_equals_the_closed_form(robot, d):
    q_goal = np.radians([200.0, 150.0, 60.0, 30.0])
    w = np.array([1.7, 2.0, 0.5, 0.3])  # no weight of 1: a weight divided instead of multiplied shows
    term = JointAttraction(q_goal=q_goal, weights=w, gain=1.5, d=d)
    field = PotentialField(CollisionModel(robot, Scene(), self_collision=False), [term], exact=True)
    for q in (Q, q_goal + np.radians([1.0, -2.0, 0.5, 3.0])):
        e = w * (q - q_goal)
        n = np.linalg.norm(e)
        exp_U = 0.5 * 1.5 * n * n if n <= d else d * 1.5 * n - 0.5 * 1.5 * d * d
        exp_g = (1.5 * n if n <= d else 1.5 * d) * w * e / n
        U, g = field.evaluate(q)
        assert U == pytest.approx(exp_U, rel=1e-12)
        np.testing.assert_allclose(g, exp_g, rtol=1e-10)
    U, g = field.evaluate(q_goal)
    assert U == 0.0 and np.all(g == 0.0)
    # a term evaluated on its own adds its gradient by default (the FieldTerm contract)
    U_ref, g_ref = field.evaluate(Q)
    state = field.state.update(Q)
    state.reset_gradient()
    assert term.evaluate(state) == pytest.approx(U_ref)
    np.testing.assert_allclose(state.joint_gradient(), g_ref, rtol=1e-12)


@pytest.mark.parametrize("d", [10.0, 0.02])
def test_point_attraction_equals_the_closed_form(robot, d):
    """One control point, the jaw tip: U from its distance to the goal, dU/dq = slope * u . dx/dq."""
    from alpha5_planner.kinematics import Kinematics

    q_goal = np.radians([200.0, 150.0, 60.0, 30.0])
    term = point_attraction(robot, ("jaw_tip",), (2.0,), q_goal, d)
    field = PotentialField(CollisionModel(robot, Scene(), self_collision=False), [term], exact=True)
    kin = Kinematics(robot)
    target = kin.update(q_goal).frame_position("jaw_tip").copy()

    def x(q):
        return Kinematics(robot).update(q).frame_position("jaw_tip").copy()

    eps = 1e-6
    J = np.column_stack([(x(Q + eps * e) - x(Q - eps * e)) / (2 * eps) for e in np.eye(4)])
    e = x(Q) - target
    n = np.linalg.norm(e)
    exp_U = 0.5 * 2.0 * n * n if n <= d else d * 2.0 * n - 0.5 * 2.0 * d * d
    slope = 2.0 * n if n <= d else 2.0 * d
    U, g = field.evaluate(Q)
    assert U == pytest.approx(exp_U, rel=1e-10)
    np.testing.assert_allclose(g, slope * (e / n) @ J, rtol=1e-6, atol=1e-9)
    state = field.state.update(Q)  # on its own, the term adds its gradient by default
    state.reset_gradient()
    assert term.evaluate(state) == pytest.approx(U)
    np.testing.assert_allclose(state.joint_gradient(), g, rtol=1e-12)
    U0, g0 = field.evaluate(q_goal)  # at the goal: zero, and finite (no 0/0)
    assert U0 == pytest.approx(0.0, abs=1e-20) and np.all(np.isfinite(g0)) and np.abs(g0).max() < 1e-9


# -- line search -----------------------------------------------------------------------------

EPS = 1e-6


def _cubic(a):
    """phi(0) = 1, phi'(0) = -1; phi(1) = 1 + 1e-6 (an ascent step) with phi'(1) = 0 (a local max).

    ``phi(a) = 1 - a + (2 + 3e) a^2 - (1 + 2e) a^3``: its minimum is near a = 1/3.
    """
    return (1 - a + (2 + 3 * EPS) * a * a - (1 + 2 * EPS) * a**3,
            -1 + 2 * (2 + 3 * EPS) * a - 3 * (1 + 2 * EPS) * a * a)


def test_an_ascent_step_that_meets_the_curvature_condition_is_not_accepted():
    f1, g1 = _cubic(1.0)
    assert f1 == pytest.approx(1.0 + EPS, rel=1e-12) and abs(g1) < 1e-9  # the trap: curvature holds at 1
    r = wolfe_line_search(_cubic, 1.0, -1.0, alpha0=1.0, c1=1e-4, c2=0.9)
    assert r.alpha != 1.0
    assert r.phi < 1.0  # a decrease
    f, g = _cubic(r.alpha)
    assert r.phi == f and r.dphi == g
    assert f <= 1.0 + 1e-4 * r.alpha * -1.0  # Armijo, checked here
    assert abs(g) <= 0.9  # strong curvature
    assert r.converged and r.armijo and r.curvature


@pytest.mark.parametrize("c1", [1e-4, 0.3, 0.45])
def test_every_accepted_step_satisfies_armijo_where_it_binds(c1):
    """Quadratics whose exact minimiser a* = 1/(2k) sits where Armijo with c1 cuts: phi(a) <= 1 - c1 a
    holds only for a <= (1 - c1) / k. Every step the search returns obeys it, and its flags are true."""
    for k in (0.3, 0.6, 1.0, 3.0, 10.0):
        phi = lambda a, k=k: (1 - a + k * a * a, -1 + 2 * k * a)  # noqa: E731
        for alpha0 in (0.05, 1.0, 4.0):
            r = wolfe_line_search(phi, 1.0, -1.0, alpha0=alpha0, c1=c1, c2=0.9)
            f, g = phi(r.alpha)
            arm = f <= 1.0 - c1 * r.alpha
            cur = abs(g) <= 0.9
            assert r.alpha > 0 and arm and r.alpha <= (1 - c1) / k + 1e-12, (k, alpha0, r)
            assert (r.armijo, r.curvature, r.converged) == (arm, cur, arm and cur)


def test_exhausted_budget_returns_the_best_armijo_step_flagged_honestly():
    """phi decreases but its slope never flattens (linear): no step meets the curvature condition."""
    r = wolfe_line_search(lambda a: (1 - a, -1.0), 1.0, -1.0, alpha0=0.1, max_evaluations=5)
    assert r.alpha == pytest.approx(0.1 * 2**4) and r.phi == pytest.approx(1 - 1.6)
    assert r.armijo and not r.curvature and not r.converged and r.evaluations == 5
    # a step limited by alpha_max is taken there, Armijo true, curvature false
    r = wolfe_line_search(lambda a: (1 - a, -1.0), 1.0, -1.0, alpha0=0.1, alpha_max=0.3)
    assert r.alpha == 0.3 and r.armijo and not r.converged
    assert (r.phi, r.dphi, r.phi0, r.dphi0, r.evaluations) == (0.7, -1.0, 1.0, -1.0, 3)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    A=st.floats(-3.0, 3.0), B=st.floats(-3.0, 3.0), C=st.floats(0.05, 3.0), scale=st.sampled_from([0.5, 1.0, 3.0]),
    c1=st.floats(1e-4, 0.45), c2_over=st.floats(0.05, 0.5), alpha0=st.floats(0.01, 10.0), grow=st.floats(1.5, 6.0),
)
def test_line_search_steps_obey_armijo_and_report_their_flags_truly(A, B, C, scale, c1, c2_over, alpha0, grow):
    """Random quartics with phi(0) = s, phi'(0) = -s (bounded below): whatever step comes back, it
    decreases phi by the Armijo amount (or is 0), its flags say what holds there, and its count of
    evaluations is the number of calls."""
    c2 = min(c1 + c2_over, 0.95)
    calls = []

    def phi(a):
        calls.append(a)
        return (scale * (1 - a + a * a * (A + B * a + C * a * a)),
                scale * (-1 + 2 * A * a + 3 * B * a * a + 4 * C * a**3))

    r = wolfe_line_search(phi, scale, -scale, alpha0=alpha0, c1=c1, c2=c2, grow=grow)
    assert r.evaluations == len(calls) <= 30
    assert (r.phi0, r.dphi0) == (scale, -scale)
    f, g = phi(r.alpha) if r.alpha > 0 else (scale, -scale)
    arm = f <= scale - c1 * r.alpha * scale
    cur = abs(g) <= c2 * scale
    assert r.alpha >= 0
    if r.alpha > 0:
        assert arm, r
        assert (r.phi, r.dphi) == (f, g)
        assert (r.armijo, r.curvature, r.converged) == (arm, cur, arm and cur)
    else:
        assert (r.phi, r.dphi, r.armijo, r.curvature, r.converged) == (scale, -scale, False, False, False)


# -- the line search's exact behaviour: interpolation, bracketing, fallbacks -------------------


def _cubic_poly(c3, c2, c1, c0):
    return (lambda x: ((c3 * x + c2) * x + c1) * x + c0), (lambda x: (3 * c3 * x + 2 * c2) * x + c1)


@pytest.mark.parametrize("coef", [(1.0, -3.0, 0.0, 2.0), (0.5, 1.0, -4.0, 0.0), (-1.0, 2.0, 1.0, 0.0), (0.0, 2.0, -1.0, 1.0)])
@pytest.mark.parametrize("ends", [(-0.5, 3.0), (3.0, -0.5), (0.1, 2.5)])
def test_cubic_interpolation_is_exact_on_a_cubic(coef, ends):
    """N&W eq. 3.59 interpolates f and f' at both ends by a cubic: on a cubic it *is* the function,
    so its minimiser is the cubic's local minimum (where f' = 0 and f'' > 0), from either end."""
    from alpha5_planner.search.linesearch import _cubic_min

    f, g = _cubic_poly(*coef)
    c3, c2, c1, _ = coef
    if c3 == 0:
        x_min = -c1 / (2 * c2)
    else:
        roots = np.roots([3 * c3, 2 * c2, c1]).real
        x_min = float([x for x in roots if 6 * c3 * x + 2 * c2 > 0][0])
    a, b = ends
    x = _cubic_min(a, f(a), g(a), b, f(b), g(b))
    assert x == pytest.approx(x_min, abs=1e-9)


def test_cubic_interpolation_without_a_minimum_gives_none_and_a_double_root_its_point():
    from alpha5_planner.search.linesearch import _cubic_min

    f, g = _cubic_poly(1.0, 0.0, 1.0, 0.0)  # f' = 3x^2 + 1 > 0: no stationary point
    assert _cubic_min(-1.0, f(-1.0), g(-1.0), 2.0, f(2.0), g(2.0)) is None
    f, g = _cubic_poly(1.0, 0.0, 0.0, 0.0)  # x^3: one double root of f' at 0 (discriminant 0)
    assert _cubic_min(-1.0, f(-1.0), g(-1.0), 2.0, f(2.0), g(2.0)) == pytest.approx(0.0, abs=1e-12)


def _quadratic(k, s=1.0):
    calls = []

    def phi(a):
        calls.append(a)
        return s * (1 - a + k * a * a), s * (-1 + 2 * k * a)

    return phi, calls


@pytest.mark.parametrize("k, alpha0, s, evals, trials", [
    (1.0, 1.0, 1.0, 2, [1.0, 0.5]),  # Armijo fails at 1: one exact interpolation
    (1.0, 16.0, 2.0, 4, [16.0, 8.0, 4.0, 0.5]),  # interpolation too close to an end: bisect, bisect, then exact
    (1.0, 0.97, 1.0, 2, [0.97, 0.5]),  # Armijo holds, slope positive and too steep: zoom back
    (1.0, 0.01, 3.0, 4, [0.01, 0.02, 0.04, 0.08]),  # growing by 2 until the slope is flat enough
    (4.0, 0.1, 0.5, 3, [0.1, 0.2, 0.125]),  # short (slope -0.2, c2 = 0.1), doubled past the minimum, zoom back
])
def test_line_search_takes_exactly_the_textbook_trial_steps_on_a_quadratic(k, alpha0, s, evals, trials):
    phi, calls = _quadratic(k, s)
    c2 = 0.9 if k != 4.0 else 0.1
    r = wolfe_line_search(phi, s, -s, alpha0=alpha0, c2=c2)
    np.testing.assert_allclose(calls, trials, rtol=1e-12)
    assert r.evaluations == evals and r.alpha == pytest.approx(trials[-1], rel=1e-12)
    assert r.converged and r.phi0 == s and r.dphi0 == -s


def test_line_search_defaults_are_nocedal_and_wrights():
    import inspect

    p = inspect.signature(wolfe_line_search).parameters
    assert (p["alpha0"].default, p["c1"].default, p["c2"].default, p["max_evaluations"].default, p["grow"].default) == (
        1.0, 1e-4, 0.9, 30, 2.0)
    calls = []
    r = wolfe_line_search(lambda a: (calls.append(a), (1 - a, -1.0))[1], 1.0, -1.0)  # never flat: the budget runs out
    assert len(calls) == r.evaluations == 30 and calls[:3] == [1.0, 2.0, 4.0] and r.alpha == 2.0**29


@pytest.mark.parametrize("c1, c2", [(0.0, 0.5), (0.5, 0.5), (0.1, 1.0), (0.1, 1.5), (-0.1, 0.5)])
def test_wolfe_constants_outside_0_c1_c2_1_are_refused(c1, c2):
    with pytest.raises(ValueError, match="0 < c1 < c2 < 1"):
        wolfe_line_search(lambda a: (1 - a, -1.0), 1.0, -1.0, c1=c1, c2=c2)


def _exact_zero(r, phi0, dphi0, evals):
    assert r.alpha == 0.0 and r.phi == phi0 and r.dphi == dphi0 and r.phi0 == phi0 and r.dphi0 == dphi0
    assert r.evaluations == evals
    assert r.converged is False and r.armijo is False and r.curvature is False


def test_line_search_fallbacks_return_the_start_exactly():
    # not a descent direction: nothing evaluated
    _exact_zero(wolfe_line_search(lambda a: (a, 1.0), 2.0, 0.5), 2.0, 0.5, 0)
    _exact_zero(wolfe_line_search(lambda a: (a, 1.0), 2.0, 0.0), 2.0, 0.0, 0)
    # no budget at all
    _exact_zero(wolfe_line_search(lambda a: (1 - a, -1.0), 1.0, -1.0, max_evaluations=0), 1.0, -1.0, 0)
    # phi'(0) < 0 claimed, but phi rises at once (a kink): no step decreases it; the bracket
    # shrinks to nothing before the budget ends, and the start comes back
    calls = []
    r = wolfe_line_search(lambda a: (calls.append(a), (2.0 + a, 1.0))[1], 2.0, -0.5, max_evaluations=200)
    _exact_zero(r, 2.0, -0.5, len(calls))
    assert len(calls) < 200 and max(calls[1:]) < calls[0]
    # the same within the default budget
    calls = []
    r = wolfe_line_search(lambda a: (calls.append(a), (2.0 + a, 1.0))[1], 2.0, -0.5)
    _exact_zero(r, 2.0, -0.5, 30)


def test_repulsion_with_self_and_obstacle_pairs_sums_the_closed_form_per_pair(robot, rng):
    """Different cutoffs and gains for self pairs and obstacle pairs: U is the sum, over the pairs
    inside *their own* cutoff, of 1/2 delta (1/rho - 1/d0)^2, with rho from an independent model."""
    scene = Scene([Obstacle.sphere("s", (0.2, 0.0, 0.25), 0.04), Obstacle.floor(-0.1)])
    rep = Repulsion(delta_obstacle=2e-3, d0_obstacle=0.09, delta_self=5e-4, d0_self=0.03)
    field = PotentialField(CollisionModel(robot, scene), [rep], exact=True)
    probe = CollisionModel(robot, scene)
    kinds = np.array([p.kind for p in probe.pairs])
    seen = {"self_between": 0, "obstacle_inside": 0}
    for q in robot.random_q(rng, 200):
        d = probe.distance_values(q)
        if d.min() < 0.002:
            continue
        d0 = np.where(kinds == "self", 0.03, 0.09)
        delta = np.where(kinds == "self", 5e-4, 2e-3)
        inside = d <= d0
        expected = float((0.5 * delta[inside] * (1 / d[inside] - 1 / d0[inside]) ** 2).sum())
        U, _ = field.evaluate(q)
        assert U == pytest.approx(expected, rel=1e-6, abs=1e-15)
        seen["self_between"] += int(np.any((kinds == "self") & (d > 0.03) & (d <= 0.09)))
        seen["obstacle_inside"] += int(np.any((kinds == "obstacle") & inside))
    assert seen["self_between"] >= 5 and seen["obstacle_inside"] >= 5  # both situations were met


def test_zoom_collapses_on_a_kink_and_returns_the_best_armijo_step():
    """phi falls with slope -1 up to a = 0.5, then rises with slope 10: no point meets the curvature
    condition (|phi'| is 1 or 10), the bracket closes on the kink, and the best step found (just
    below 0.5, a decrease) comes back flagged as not converged, well inside the budget."""
    calls = []

    def phi(a):
        calls.append(a)
        return (1 - a, -1.0) if a <= 0.5 else (0.5 + 10 * (a - 0.5), 10.0)

    r = wolfe_line_search(phi, 1.0, -1.0, alpha0=0.4, max_evaluations=200)
    assert len(calls) == r.evaluations < 200
    assert r.alpha == pytest.approx(0.5, abs=1e-9) and r.alpha <= 0.5
    assert r.phi == pytest.approx(0.5, abs=1e-9) and r.dphi == -1.0
    assert r.armijo and not r.curvature and not r.converged


def test_exhausted_growth_returns_a_best_step_below_one():
    r = wolfe_line_search(lambda a: (1 - a, -1.0), 1.0, -1.0, alpha0=0.01, max_evaluations=3)
    assert r.alpha == pytest.approx(0.04) and r.armijo and not r.converged and r.evaluations == 3


def test_armijo_scales_with_the_slope_at_zero():
    """phi = 3 (1 - a + a^2), c1 = 0.3: at a = 0.75 phi = 2.4375 > 3 - 3 * 0.3 * 0.75 = 2.325, so the
    step fails Armijo (which a test with slope -1 could not tell from 3 - 0.3 * 0.75 / 3)."""
    phi, calls = _quadratic(1.0, 3.0)
    r = wolfe_line_search(phi, 3.0, -3.0, alpha0=0.75, c1=0.3, c2=0.9)
    np.testing.assert_allclose(calls, [0.75, 0.5], rtol=1e-12)
    assert r.alpha == pytest.approx(0.5) and r.converged


def test_zoom_accepts_the_first_interpolated_step_that_meets_the_scaled_curvature_condition():
    """phi = 3 (1 - a + a^4): the first zoom point (the cubic through both ends) is not the exact
    minimiser; its slope is within 0.9 * 3 but not within 0.9 / 3, so it is accepted at once."""
    from alpha5_planner.search.linesearch import _cubic_min

    s = 3.0
    calls = []

    def phi(a):
        calls.append(a)
        return s * (1 - a + a**4), s * (-1 + 4 * a**3)

    f1, g1 = s * (1 - 1.5 + 1.5**4), s * (-1 + 4 * 1.5**3)
    a1 = _cubic_min(0.0, s, -s, 1.5, f1, g1)
    g_a1 = s * (-1 + 4 * a1**3)
    assert 0.9 / s < abs(g_a1) <= 0.9 * s and 0.15 <= a1 <= 1.35  # the case this test is about
    r = wolfe_line_search(phi, s, -s, alpha0=1.5, c2=0.9)
    assert calls == [1.5, a1] and r.alpha == a1 and r.converged


def test_a_rise_between_two_armijo_steps_brackets_them():
    """phi = 1 - a + 0.15 (1 - cos 30 a): both 0.16 and 0.32 meet Armijo and slope down, but
    phi(0.32) >= phi(0.16), so a minimum lies between them: N&W 3.5 zooms into [0.16, 0.32] rather
    than growing the step again."""
    calls = []

    def phi(a):
        calls.append(a)
        return 1 - a + 0.15 * (1 - math.cos(30 * a)), -1 + 4.5 * math.sin(30 * a)

    f1, g1 = phi(0.16)
    f2, g2 = phi(0.32)
    assert f2 >= f1 and g1 < 0 and g2 < 0 and f2 <= 1 - 1e-4 * 0.32  # the case this test is about
    calls.clear()
    r = wolfe_line_search(phi, 1.0, -1.0, alpha0=0.16, c2=0.1)
    assert calls[:2] == [0.16, 0.32]
    assert all(0.16 <= a <= 0.32 for a in calls[2:]) and len(calls) > 2
    assert 0.16 < r.alpha < 0.32 and r.converged
