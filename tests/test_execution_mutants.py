"""The execution check's motion, phase by phase, against obstacles placed where only one phase
reaches (alpha5_planner.execution.check_execution): the step from the measured start, the measured
start itself, the reference before the first setpoint (where the arm's lag puts it), the last
setpoint, a payload lifting off what it rests on; and the exact numbers of its messages.

Every scene is the real arm (Pinocchio + Coal) with a 1 mm ball set against the corner of the
moving jaw at a pose ``M``; the premises (which configurations touch the ball and which do not)
are checked with the independent dense check of ``tests/independent.py`` before the check under
test is asked. Pure and fast (no pty): part of the mutation-testing selection of
``scripts/mutate.py`` keys ``execution`` and ``schedule``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pinocchio as pin
import pytest

from alpha5_planner import params as P
from alpha5_planner.collision import REACH_BOUND, CollisionModel
from alpha5_planner.exceptions import ExecutionError
from alpha5_planner.execution import REL_TOL, ExecutionCheck, build_schedule, check_execution, checker
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.collision.payload import Payload, PayloadCollisionModel, fish_capsule
from alpha5_planner.scene import Obstacle, Scene
from alpha5_planner.trajectory import Trajectory

from independent import path_clearance

D = np.radians
#: The pose at which the ball touches the jaws (not round degrees: the message's q is checked to 0.01 deg).
M = D([270.1234, 90.4321, 124.6789, 90.0])
#: One period's travel at 10 Hz, just under the rated 30 deg/s on base, shoulder and elbow; moves
#: the jaw corner about 33 mm sideways (shoulder and elbow turn the jaws the same way).
DQ = D([2.9, 2.9, -2.9, 0.0])
RATE = 10.0
COARSE = 100.0  # a resolution so coarse that only the vertices of the motion are checked [m]


def _ball_scene(robot, q=M, depth=0.0005, radius=0.001):
    """A ball ``depth`` [m] into the corner of the moving jaw at ``q`` (the corner's position and
    outward normal in the jaw_tip frame: a box corner of the model's jaw_moving)."""
    tip = Kinematics(robot).update(q).frame_pose("jaw_tip")
    corner = np.array([0.0, -0.012, -0.015])
    normal = np.array([0.444286, -0.075769, -0.892675])
    normal /= np.linalg.norm(normal)
    centre = tip.act(corner + (radius - depth) * normal)
    return Scene([Obstacle.sphere("ball", centre, radius)])


@pytest.fixture(scope="module")
def ball(robot):
    return _ball_scene(robot)


def _ball_distance(robot, scene, q) -> float:
    """The jaws' distance to the ball at q, by a fresh model (not the check's)."""
    d = CollisionModel(robot, scene.copy()).distances(q)
    return float(min(x for x, p in zip(d.distance, d.pairs) if p.kind == "obstacle"))


def _traj(t, q):
    """A trajectory through ``q`` at times ``t``, at rest at every sample (a file's samples)."""
    q = np.asarray(q, float)
    return Trajectory(t=np.asarray(t, float), q=q, qd=np.zeros_like(q))


def _msg_q(msg) -> np.ndarray:
    return np.radians(np.array(json.loads(re.search(r"at q = (\[[^\]]*\]) deg", msg).group(1))))


def test_the_premises_the_ball_touches_the_jaws_only_near_m(robot, ball):
    assert _ball_distance(robot, ball, M) == pytest.approx(-0.0005, abs=1e-6)
    for lam in (-2.0, -1.0, -0.5, -0.125, 0.125, 0.5, 1.0, 5.5):
        assert _ball_distance(robot, ball, M + lam * DQ) > 0.001, lam
    # nothing else touches anything along the whole line the tests use
    assert path_clearance(robot, None, [M - 7 * DQ, M + 6 * DQ]) > 0.015


# -- the step from the measured start -----------------------------------------------------------

def test_a_step_from_the_measured_start_through_the_ball_is_refused_on_the_way(robot, ball):
    q0 = M - DQ / 2
    s = build_schedule(_traj([0.0, 2.0], [M + DQ / 2, M + 5.5 * DQ]), RATE, 0.0, q_start=q0)
    # only the step from the measured start touches: the setpoints and the reference are clear
    assert path_clearance(robot, ball, s.q) > 0.002
    assert path_clearance(robot, ball, s.trajectory.evaluate(np.linspace(0, s.trajectory.duration, 400))[0]) > 0.002
    assert path_clearance(robot, ball, [q0, s.q[0]]) < 0
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, ball, s)
    msg = str(e.value)
    assert msg.startswith("the arm would touch obstacle 'ball': jaw_moving - ball at -")
    assert "(allowed: more than 0.0 mm) on the way from the measured start, at q = [" in msg
    assert "at t =" not in msg and "at the measured start" not in msg
    q = _msg_q(msg)
    f = float(np.dot(q - q0, DQ) / np.dot(DQ, DQ))
    assert 0.3 < f < 0.7 and np.allclose(q, q0 + f * DQ, atol=D(0.006))  # on the step, near M
    shown = float(re.search(r"jaw_moving - ball at (-?\d+\.\d) mm", msg).group(1))
    assert shown == pytest.approx(1000 * _ball_distance(robot, ball, q), abs=0.35)  # q is rounded to 0.01 deg


def test_the_measured_start_in_the_ball_is_refused_at_the_measured_start(robot, ball):
    s = build_schedule(_traj([0.0, 2.0], [M + DQ / 2, M + 5.5 * DQ]), RATE, 0.0, q_start=M)
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, ball, s)
    msg = str(e.value)
    assert msg == ("the arm would touch obstacle 'ball': jaw_moving - ball at -0.5 mm (allowed: more than 0.0 mm) "
                   f"at the measured start, at q = {np.degrees(M).round(2).tolist()} deg")
    assert np.degrees(M).round(2).tolist() != np.degrees(M).round(3).tolist()  # the q shown is to 0.01 deg


def test_the_way_from_the_measured_start_to_the_references_start_is_checked(robot, ball):
    # the arm is measured at q0, where the first setpoint (a lead ahead) also is; the reference
    # starts on the other side of the ball: the arm lagging behind the setpoints may be anywhere
    # between, and the way from q0 to the reference's start touches
    q0 = M - DQ / 2
    s = build_schedule(_traj([0.0, 0.3, 2.3], [M + DQ / 2, q0, q0 - 5 * DQ]), RATE, 0.3, q_start=q0)
    assert np.allclose(s.q[0], q0)
    assert path_clearance(robot, ball, np.vstack([q0, s.q])) > 0.005  # the setpoints never go there
    with pytest.raises(ExecutionError, match=r"jaw_moving - ball at -\d\.\d mm \(allowed: more than 0\.0 mm\) "
                                             r"on the way from the measured start, at q = "):
        check_execution(robot, ball, s)


def test_a_setpoint_touching_at_the_first_tick_is_named_at_t_zero(robot, ball):
    # vertices only: the measured start (clear) and then the first setpoint, in the ball
    q0 = M - DQ / 2
    s = build_schedule(_traj([0.0, 2.0], [M, M + 5 * DQ]), RATE, 0.0, q_start=q0)
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, ball, s, resolution=COARSE)
    assert str(e.value).endswith(f"(allowed: more than 0.0 mm) at t = 0.000 s, at q = {np.degrees(M).round(2).tolist()} deg")


# -- the reference before the first setpoint (the arm lags behind the setpoints) ----------------

def _swing_out(lead=0.3):
    """A file whose first 0.3 s swing the jaws into the ball and back (at t = 0.2 s); then it moves
    away. Its setpoints, ``lead`` ahead, start where the swing has ended."""
    a = M - 2 * DQ
    return build_schedule(_traj([0.0, 0.1, 0.2, 0.3, 2.3], [a, a, M, a, a - 5 * DQ]), RATE, lead)


def test_a_reference_that_touches_before_the_first_setpoint_is_refused_with_its_time(robot, ball):
    s = _swing_out()
    fine = s.trajectory.evaluate(np.linspace(0.0, 0.3, 301))[0]
    assert path_clearance(robot, ball, fine) < 0  # the lagging reference touches
    assert path_clearance(robot, ball, np.vstack([s.q_start, s.q])) > 0.01  # the setpoints never do
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, ball, s)
    msg = str(e.value)
    assert msg.startswith("the arm would touch obstacle 'ball': jaw_moving - ball at")
    when = float(re.search(r"at t = (\d+\.\d{3}) s", msg).group(1))
    assert 0.15 < when <= 0.2  # on the way out to the ball, before its deepest point at 0.2 s
    q = _msg_q(msg)
    assert _ball_distance(robot, ball, q) < 0.0003


def test_the_reference_is_checked_at_every_tick_before_the_first_setpoint(robot, ball):
    # vertices only: the reference's ticks 0, 0.1, 0.2 (in the ball), 0.3 s
    s = _swing_out()
    for t in (0.075, 0.15, 0.225, 0.3):  # where other spacings would put the vertices: all clear
        assert _ball_distance(robot, ball, s.trajectory.evaluate(t)[0]) > 0.001
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, ball, s, resolution=COARSE)
    assert str(e.value).endswith(f"at t = 0.200 s, at q = {np.degrees(M).round(2).tolist()} deg")


# -- the last setpoint ---------------------------------------------------------------------------

def test_a_last_step_into_the_ball_is_refused_and_one_stopping_short_passes(robot, ball):
    q0 = M - DQ / 2
    into = build_schedule(_traj([0.0, 0.3, 0.4], [q0, q0, M]), RATE, 0.0)
    assert np.allclose(into.q[:-1], q0) and np.allclose(into.q[-1], M)
    with pytest.raises(ExecutionError, match=r"jaw_moving - ball .* at t = 0\.3\d\d s"):
        check_execution(robot, ball, into, a_max=False)
    short = build_schedule(_traj([0.0, 0.3, 0.4], [q0, q0, M - DQ / 8]), RATE, 0.0)
    ref = path_clearance(robot, ball, np.vstack([q0, short.q]))
    assert 0.001 < ref < 0.003
    c = check_execution(robot, ball, short, a_max=False)
    assert c.ok and c.closest == "jaw_moving - ball"
    assert ref - 1e-4 <= c.min_clearance <= ref + 0.002  # the last setpoint is the closest checked


# -- what the check visits -----------------------------------------------------------------------

def _visits(s, resolution) -> int:
    """The configurations the module docstring says are checked: the measured start once; every
    straight joint segment (the measured start to every setpoint in turn; the measured start to
    the reference's vertices one period apart up to the lead, at least its start and its end)
    sampled with the fewest steps that keep every arm point within ``resolution`` [m] per step
    (REACH_BOUND [m/rad] bounds how far an arm point moves per radian), each step's end checked."""
    dt = s.period
    n_ref = max(2, math.ceil(s.lead / dt) + 1)
    ref = np.atleast_2d(s.trajectory.evaluate(np.linspace(0.0, min(s.lead, s.trajectory.duration), n_ref))[0])
    total = 1
    for pts in (np.vstack([s.q_start, s.q]), np.vstack([s.q_start, ref])):
        for a, b in zip(pts[:-1], pts[1:]):
            total += max(1, math.ceil(float(np.abs(b - a).sum()) * REACH_BOUND / resolution))
    return total


@pytest.mark.parametrize("lead", [0.0, 0.05, 0.1, 0.3])
@pytest.mark.parametrize("resolution", [0.002, 0.01, COARSE])
def test_the_check_visits_every_setpoint_and_reference_tick_once_at_the_resolution(robot, lead, resolution):
    far = M - 2 * DQ
    s = build_schedule(_traj([0.0, 1.5], [far, far - 4 * DQ]), RATE, lead, q_start=far + D([0, 0, 1.0, 2.0]))
    c = check_execution(robot, None, s, resolution=resolution)
    assert c.configurations == _visits(s, resolution)
    if resolution == COARSE:  # vertices only: the start, every setpoint, every reference tick
        assert c.configurations == 1 + len(s) + max(2, math.ceil(lead * RATE) + 1)
    # no pairs at all: the same configurations visited, nothing measured
    none = check_execution(robot, None, s, resolution=resolution, collision=CollisionModel(robot, None, self_collision=False))
    assert none.configurations == c.configurations
    assert none.min_clearance == math.inf and none.closest == "" and none.ok
    rest = check_execution(robot, None, s, resolution=resolution, resting_contact=0.001,
                           collision=CollisionModel(robot, None, self_collision=False))
    assert rest.ok and rest.configurations == c.configurations  # nothing can rest on anything


# -- margins -------------------------------------------------------------------------------------

def test_the_pair_named_is_the_one_deepest_inside_its_own_margin(robot, ball):
    q = M - 1.9 * DQ
    d = _ball_distance(robot, ball, q)
    assert 0.040 < d < 0.050  # 45.6 mm: shown to 0.1 mm (a 0.1 % scale error would show as 45.7)
    hold = build_schedule(_traj([0.0, 0.3], [q, q]), RATE, 0.0)
    cm = CollisionModel(robot, ball, self_margin_cap=0.025)
    self_d = min(x for x, p in zip(cm.distances(q).distance, cm.pairs) if p.kind == "self")
    assert self_d < 0.025 and 0.025 - self_d < 0.060 - d  # both inside their margins; the ball deeper
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, ball, hold, margin=0.06, collision=cm)
    assert str(e.value) == (f"the arm would touch obstacle 'ball': jaw_fixed - ball at {1000 * d:.1f} mm "
                            f"(allowed: more than 60.0 mm) at the measured start, at q = {np.degrees(q).round(2).tolist()} deg")
    # with a 10 mm cap the self pairs are clear and the ball is still refused; without the ball, passed
    with pytest.raises(ExecutionError, match=r"obstacle 'ball'"):
        check_execution(robot, ball, hold, margin=0.06, collision=CollisionModel(robot, ball, self_margin_cap=0.01))
    assert check_execution(robot, None, hold, margin=0.06, collision=CollisionModel(robot, None, self_margin_cap=0.01)).ok


def test_checker_uses_its_scene(robot, ball):
    s = build_schedule(_traj([0.0, 2.0], [M + DQ / 2, M + 5.5 * DQ]), RATE, 0.0, q_start=M - DQ / 2)
    with pytest.raises(ExecutionError, match=r"jaw_moving - ball .* on the way from the measured start"):
        checker(robot, ball)(s)
    assert checker(robot, None)(s).ok


# -- speeds and accelerations: the numbers in the message ----------------------------------------

def _hold(q, n=4, rate=RATE):
    return build_schedule(_traj([0.0, (n - 1) / rate], [q, q]), rate, 0.0)


def test_a_first_step_over_the_speed_limit_says_how_far_how_fast_and_by_how_much(robot):
    q = M - 2 * DQ
    s = _hold(q)
    s = dataclasses.replace(s, q_start=q - D([3.3, 0, 0, 0]))
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, None, s)
    assert str(e.value) == ("joint 'base' setpoint step from the measured start to the first setpoint is 3.30 deg in "
                            "100.0 ms, 33.0 deg/s, over rated speed limit 30.0 deg/s by 10.0 %")


def test_steps_within_the_relative_tolerance_pass_and_the_first_step_beyond_it_is_named(robot):
    q = M - 2 * DQ
    v, dt = P.V_MAX[0], 1.0 / RATE
    for ratio in (1.0 - 5e-4, 1.0, 1.0 + 5e-4):
        rows = q + np.outer(np.arange(5), [ratio * v * dt, 0, 0, 0])
        check_execution(robot, None, dataclasses.replace(_hold(q, 5), q=rows, q_start=q - [ratio * v * dt, 0, 0, 0]),
                        a_max=False)
    # steps at 99.95 % of the limit, then one at 110 %: that one is named, at its tick
    steps = np.array([0.9995, 0.9995, 1.1, 0.9995]) * v * dt
    rows = q + np.vstack([np.zeros(4), np.outer(np.cumsum(steps), [1, 0, 0, 0])])
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, None, dataclasses.replace(_hold(q, 5), q=rows, q_start=q), a_max=False)
    assert str(e.value).startswith("joint 'base' setpoint step at t = 0.300 s is 3.30 deg in 100.0 ms") \
        and str(e.value).endswith("by 10.0 %")
    rows = q + np.outer(np.arange(5), [1.0015 * v * dt, 0, 0, 0])
    with pytest.raises(ExecutionError, match="by 0.1 %"):
        check_execution(robot, None, dataclasses.replace(_hold(q, 5), q=rows, q_start=q - rows[1] + q), a_max=False)


def test_a_step_exactly_at_the_speed_tolerance_passes_and_the_next_float_beyond_is_refused(robot):
    # the base from its lower limit, 0 rad: each step is exactly the float given
    q = M.copy()
    q[0] = 0.0
    dt = 1.0 / RATE
    x = (1 + REL_TOL) * robot.v_max[0] * dt
    assert (x / dt) / robot.v_max[0] == 1 + REL_TOL  # exactly at the tolerance
    hold = _hold(q, 4)
    rows = np.tile(q, (4, 1))
    rows[:, 0] = x
    check_execution(robot, None, dataclasses.replace(hold, q=rows, q_start=q), a_max=False)
    beyond = x
    while (beyond / dt) / robot.v_max[0] <= 1 + REL_TOL:  # the first float whose speed is over the tolerance
        beyond = np.nextafter(beyond, 1.0)
    assert beyond - x < 1e-15
    rows[:, 0] = beyond
    with pytest.raises(ExecutionError, match="from the measured start to the first setpoint"):
        check_execution(robot, None, dataclasses.replace(hold, q=rows, q_start=q), a_max=False)
    # a step exactly at the tolerance, then one over: the one over is named
    rows[:, 0] = x
    rows[1:, 0] = x + 1.1 * robot.v_max[0] * dt
    with pytest.raises(ExecutionError, match=r"^joint 'base' setpoint step at t = 0\.100 s .* by 10\.0 %$"):
        check_execution(robot, None, dataclasses.replace(hold, q=rows, q_start=q), a_max=False)


def test_an_acceleration_exactly_at_its_tolerance_passes_and_the_next_float_beyond_is_refused(robot):
    q = M.copy()
    q[0] = 0.0
    dt = 1.0 / 50.0
    lim = 1 + REL_TOL + 0.02  # the check's 2 % slack for second differences of a sampled curve
    y = lim * robot.a_max[0] * dt**2
    hold = _hold(q, 3, rate=50.0)
    rows = np.tile(q, (3, 1))
    rows[2, 0] = y
    assert check_execution(robot, None, dataclasses.replace(hold, q=rows)).max_accel_ratio == lim
    rows[2, 0] = np.nextafter(y, 1.0)
    with pytest.raises(ExecutionError, match=r"acceleration at t = 0\.020 s"):
        check_execution(robot, None, dataclasses.replace(hold, q=rows))
    # exactly at the tolerance, then over it: the tick over it is named
    hold = _hold(q, 4, rate=50.0)
    rows = np.tile(q, (4, 1))
    rows[2, 0] = y
    rows[3, 0] = 2 * y + 1.5 * robot.a_max[0] * dt**2
    with pytest.raises(ExecutionError, match=r"^joint 'base' setpoint acceleration at t = 0\.040 s"):
        check_execution(robot, None, dataclasses.replace(hold, q=rows))


def _accel_rows(q, ratios, rate=50.0, joint=0):
    """Setpoints moving one joint, whose second differences are ``ratios`` times its acceleration limit."""
    a = P.A_MAX[joint] / rate**2
    x = [0.0, 0.0]
    for r in ratios:
        x.append(2 * x[-1] - x[-2] + r * a)
    return q + np.outer(x, np.eye(4)[joint])


def test_an_acceleration_over_the_limit_in_three_ticks_is_refused_with_its_numbers(robot):
    q = M - 2 * DQ
    s = _hold(q, 3, rate=50.0)
    s = dataclasses.replace(s, q=_accel_rows(q, [1.5], joint=1))
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, None, s)
    lim = math.degrees(P.A_MAX[1])
    assert str(e.value) == (f"joint 'shoulder' setpoint acceleration at t = 0.020 s is {1.5 * lim:.1f} deg/s^2, over the "
                            f"limit {lim:.1f} deg/s^2 by 50.0 %")
    assert np.isnan(check_execution(robot, None, s, a_max=False).max_accel_ratio)


def test_accelerations_within_two_percent_pass_and_the_first_tick_beyond_is_named(robot):
    q = M - 2 * DQ
    s = _hold(q, 4, rate=50.0)
    c = check_execution(robot, None, dataclasses.replace(s, q=_accel_rows(q, [1.02, -1.02])))
    assert c.max_accel_ratio == pytest.approx(1.02, rel=1e-6)
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, None, dataclasses.replace(s, q=_accel_rows(q, [1.02, 1.5])))
    assert str(e.value).startswith("joint 'base' setpoint acceleration at t = 0.040 s") and str(e.value).endswith("by 50.0 %")
    with pytest.raises(ExecutionError, match=r"at t = 0\.040 s .* by 150\.0 %"):
        check_execution(robot, None, dataclasses.replace(s, q=_accel_rows(q, [0.5, 2.5])))


def test_unchecked_accelerations_and_schedules_too_short_for_one_pass(robot):
    q = M - 2 * DQ
    s = _hold(q, 6, rate=50.0)
    # every joint accelerating at every tick, far over the limit: refused, and passed with a_max=False
    k = np.arange(6)[:, None]
    rows = q + 4e-4 * k**2 * np.array([1.0, 1.1, 1.2, 1.3])
    fast = dataclasses.replace(s, q=rows)
    with pytest.raises(ExecutionError, match="setpoint acceleration"):
        check_execution(robot, None, fast)
    c = check_execution(robot, None, fast, a_max=False)
    assert c.ok and math.isnan(c.max_accel_ratio) and "acceleration" not in c.summary()
    # one or two setpoints have no second difference: checked, with no acceleration
    for n in (1, 2):
        short = dataclasses.replace(s, t=s.t[:n], q=s.q[:n], ref=s.ref[:n])
        for a_max in (None, P.A_MAX):
            c = check_execution(robot, None, short, a_max=a_max)
            assert c.ok and c.ticks == n and math.isnan(c.max_accel_ratio)


def test_the_summary_shows_the_clearance_in_millimetres_to_a_tenth():
    c = ExecutionCheck(True, 3, 10, 0.04494, "jaw_fixed - ball", 0.5, float("nan"))
    assert c.summary() == ("checked 3 setpoints (10 configurations): min clearance 44.9 mm (jaw_fixed - ball); "
                           "peak speed 50 % of the limit")
    c = ExecutionCheck(True, 3, 10, 0.04494, "x - y", 0.5, 0.255)
    assert c.summary().endswith("of the limit, acceleration 26 %")


def test_a_setpoint_exactly_a_micro_radian_beyond_a_limit_passes(robot):
    for j, edge, sign in ((0, robot.q_max, 1.0), (0, robot.q_min, -1.0), (3, robot.q_max, 1.0), (3, robot.q_min, -1.0)):
        q = M.copy()
        q[j] = edge[j] + sign * 1e-6
        check_execution(robot, None, dataclasses.replace(_hold(M), q=np.tile(q, (4, 1)), q_start=q))


# -- a payload lifting off what it rests on ------------------------------------------------------

Q_LIFT = D([270.0, 90.0, 125.0, 90.0])
SHOULDER = D([0.0, 1.0, 0.0, 0.0])  # +1 deg raises the fish about 5.6 mm


@pytest.fixture(scope="module")
def fish(robot):
    """A fish 60 mm beyond the jaw tip, lying 1 mm into a shelf (only the fish touches it)."""
    tip = Kinematics(robot).update(Q_LIFT).frame_pose("jaw_tip")
    c = tip.translation + 0.06 * tip.rotation[:, 0]
    payload = Payload.grasped(robot, Q_LIFT, "fish", fish_capsule(0.01, 0.08), pin.SE3(pin.utils.rotate("y", np.pi / 2), c))
    top = c[2] - 0.01 + 0.001
    shelf = Obstacle.box("shelf", [c[0], c[1] + 0.01, top - 0.005], [0.1, 0.04, 0.01])
    return payload, Scene([shelf]), c


def _fish_shelf(robot, scene, payload, q):
    d = PayloadCollisionModel(robot, scene.copy(), payload).distances(q)
    return {f"{p.arm_name} - {p.other_name}": x for p, x in zip(d.pairs, d.distance)}


def test_the_fish_premises(robot, fish):
    payload, shelf, _ = fish
    d = _fish_shelf(robot, shelf, payload, Q_LIFT)
    assert d["payload:fish - shelf"] == pytest.approx(-0.001, abs=2e-5)
    assert min(v for k, v in d.items() if k != "payload:fish - shelf") > 0.015  # the arm is clear of the shelf
    assert _fish_shelf(robot, shelf, payload, Q_LIFT + SHOULDER)["payload:fish - shelf"] > 0.004
    assert _fish_shelf(robot, shelf, payload, Q_LIFT - SHOULDER)["payload:fish - shelf"] < -0.006


def _move(a, b, rate=50.0, lead=0.1, q_start=None):
    return build_schedule(_traj([0.0, 1.0], [a, b]), rate, lead, q_start=q_start)


def test_a_fish_lifted_off_its_shelf_passes_only_with_a_resting_contact(robot, fish):
    payload, shelf, _ = fish
    lift = _move(Q_LIFT, Q_LIFT + 3 * SHOULDER)
    with pytest.raises(ExecutionError, match=r"^the arm would touch obstacle 'shelf': payload:fish - shelf at -1\.0 mm "
                                             r"\(allowed: more than 0\.0 mm\) at the measured start"):
        check_execution(robot, shelf, lift, payload=payload)
    with pytest.raises(ExecutionError, match=r"payload:fish - shelf at -1\.0 mm .* at the measured start"):
        check_execution(robot, shelf, lift, payload=payload, resting_contact=0.0009)  # not as deep as it lies
    c = check_execution(robot, shelf, lift, payload=payload, resting_contact=0.002)
    # the resting pair is not counted while it lifts off; once clear it is an ordinary pair
    assert c.ok and c.closest == "payload:fish - shelf" and 0.0 < c.min_clearance < 0.001
    # the checker: the same, with its payload and resting contact
    with pytest.raises(ExecutionError, match=r"payload:fish - shelf"):
        checker(robot, shelf, payload=payload)(lift)
    assert checker(robot, shelf, payload=payload, resting_contact=0.002)(lift).ok
    assert checker(robot, shelf)(lift).ok and check_execution(robot, shelf, lift).ok  # the bare arm is clear
    for bad in (-1e-3, math.nan, math.inf):
        with pytest.raises(ExecutionError, match=r"^resting_contact must be a finite depth >= 0 m, got "):
            check_execution(robot, shelf, lift, payload=payload, resting_contact=bad)


def test_a_fish_pressed_into_its_shelf_is_refused_with_the_depth_and_time(robot, fish):
    payload, shelf, _ = fish
    with pytest.raises(ExecutionError, match=r"^the carried payload:fish would press into obstacle 'shelf' it rests on: "):
        check_execution(robot, shelf, _move(Q_LIFT, Q_LIFT - 3 * SHOULDER), payload=payload, resting_contact=0.002)
    # up 0.1 deg (still in contact), then down 0.15 deg: refused at the tick that presses, vertices only
    rows = [Q_LIFT, Q_LIFT, Q_LIFT + 0.1 * SHOULDER, Q_LIFT - 0.0537 * SHOULDER, Q_LIFT - 0.0537 * SHOULDER]
    s = build_schedule(_traj(np.arange(5) / RATE, rows), RATE, 0.0)
    assert np.allclose(s.q, rows)
    q = rows[3]
    d = _fish_shelf(robot, shelf, payload, q)["payload:fish - shelf"]
    assert -0.0015 < d < -0.001
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, shelf, s, payload=payload, resting_contact=0.002, resolution=COARSE, a_max=False)
    assert str(e.value) == (f"the carried payload:fish would press into obstacle 'shelf' it rests on: {1000 * d:.1f} mm "
                            f"at t = 0.300 s, at q = {np.degrees(q).round(2).tolist()} deg (it must lift clear)")
    assert np.degrees(q).round(2).tolist() != np.degrees(q).round(3).tolist()  # the q shown is to 0.01 deg


def _fish_on_shelf_depth(robot, payload, shelf, q) -> float:
    """The fish's signed distance to the shelf's top face at ``q`` [m], in closed form: the fish is
    a capsule lying over the middle of the top face (its segment's lowest end, less its radius,
    against the face's height); the fish's pose from Pinocchio's joint placement, not the model's
    collision objects."""
    from alpha5_planner.collision.payload import JAW_BODY_FRAME

    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, np.asarray(q, float))
    joint = robot.model.frames[robot.frame_id(JAW_BODY_FRAME)].parentJoint
    pose = data.oMi[joint] * payload.placement
    h, r = payload.geometry.halfLength, payload.geometry.radius
    lowest = min(pose.act(np.array([0.0, 0.0, s * h]))[2] for s in (-1.0, 1.0))
    (box,) = shelf.obstacles
    top = box.position[2] + box.spec["size"][2] / 2
    return float(lowest - r - top)


def test_the_press_in_depth_shown_is_the_fish_depth_rounded_not_scaled(robot, fish):
    """The depth in the message is the distance, in millimetres, rounded to 0.1 mm. A depth a few
    tenths of a micrometre short of a rounding edge (1.2494 mm: 1.25 mm would round the other way)
    shows a scale error of 0.1 % in the message; it is found by bisection on the closed-form depth,
    and the model's own distance there agrees with it to 0.1 um."""
    payload, shelf, _ = fish
    up = Q_LIFT + 0.1 * SHOULDER
    lo, hi = 0.0, 0.1  # how far down the shoulder goes, in degrees: 1.0 mm and 1.57 mm deep
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _fish_on_shelf_depth(robot, payload, shelf, Q_LIFT - mid * SHOULDER) > -1.2494e-3 else (lo, mid)
    rows = [Q_LIFT, Q_LIFT, up, Q_LIFT - lo * SHOULDER, Q_LIFT - lo * SHOULDER]
    s = build_schedule(_traj(np.arange(5) / RATE, rows), RATE, 0.0)
    q = s.q[3]  # the tick that presses in (vertices only)
    depth = _fish_on_shelf_depth(robot, payload, shelf, q)
    assert depth == pytest.approx(-1.2494e-3, abs=1e-9)
    model = _fish_shelf(robot, shelf, payload, q)["payload:fish - shelf"]
    assert model == pytest.approx(depth, abs=1e-7)
    assert (f"{1000 * depth:.1f}", f"{1001 * depth:.1f}") == ("-1.2", "-1.3")  # a depth 0.1 % off would show
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, shelf, s, payload=payload, resting_contact=0.002, resolution=COARSE, a_max=False)
    assert str(e.value) == ("the carried payload:fish would press into obstacle 'shelf' it rests on: -1.2 mm "
                            f"at t = 0.300 s, at q = {np.degrees(q).round(2).tolist()} deg (it must lift clear)")


def test_a_fish_lifted_clear_is_an_ordinary_pair_again(robot, fish):
    payload, shelf, _ = fish
    # up clear of the shelf and back down onto it: touching again is refused as a touch
    s = build_schedule(_traj([0.0, 1.0, 2.0], [Q_LIFT, Q_LIFT + 3 * SHOULDER, Q_LIFT]), 50.0, 0.1)
    with pytest.raises(ExecutionError, match=r"^the arm would touch obstacle 'shelf': payload:fish - shelf at .* at t = 1\.\d{3} s"):
        check_execution(robot, shelf, s, payload=payload, resting_contact=0.002)


def test_lifting_off_into_another_obstacle_is_refused_as_a_touch(robot, fish):
    payload, shelf, c = fish
    lid = Obstacle.box("lid", [c[0], c[1], c[2] + 0.01 + 0.008 + 0.005], [0.1, 0.04, 0.01])  # 8 mm above the fish
    scene = Scene([*shelf.obstacles, lid])
    with pytest.raises(ExecutionError, match=r"^the arm would touch obstacle 'lid': payload:fish - lid at"):
        check_execution(robot, scene, _move(Q_LIFT, Q_LIFT + 3 * SHOULDER), payload=payload, resting_contact=0.002)


def test_a_resting_contact_excuses_only_the_payload_not_the_arm(robot, fish):
    payload, shelf, _ = fish
    # the jaw corner 0.5 mm into a ball at the start, and the fish on the shelf
    scene = Scene([*shelf.obstacles, *_ball_scene(robot, Q_LIFT).obstacles])
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, scene, _move(Q_LIFT, Q_LIFT + 3 * SHOULDER), payload=payload, resting_contact=0.002)
    assert str(e.value).startswith("the arm would touch obstacle 'ball': jaw_moving - ball at -0.5 mm")
    assert "at the measured start" in str(e.value)


def test_a_payload_within_the_margin_at_the_start_is_not_resting_without_a_resting_contact(robot, fish):
    payload, shelf, _ = fish
    q = Q_LIFT + 0.5 * SHOULDER
    d = _fish_shelf(robot, shelf, payload, q)["payload:fish - shelf"]
    assert 0.001 < d < 0.003
    with pytest.raises(ExecutionError, match=r"payload:fish - shelf at \d\.\d mm \(allowed: more than 5\.0 mm\) at the measured start"):
        check_execution(robot, shelf, _move(q, Q_LIFT + 3 * SHOULDER), payload=payload, margin=0.005)



# -- the schedule (alpha5_planner.bridge.schedule) -----------------------------------------------

def test_a_file_starting_at_one_second_is_rebased_like_any_other():
    from alpha5_planner.execution import build_schedule as build

    base = _traj([0.0, 1.0, 2.0], [M, M + DQ, M + 2 * DQ])
    for t0 in (1.0, 0.5, 3.0):
        shifted = _traj(base.t + t0, base.q)
        s = build(shifted, RATE, 0.1)
        assert s.trajectory.t[0] == 0.0 and np.array_equal(s.q, build(base, RATE, 0.1).q), t0


def test_a_sampled_monotone_motion_is_no_swing_however_coarse_its_samples():
    # a smooth motion sampled at 10 Hz: each segment is well inside its two samples' positions
    from alpha5_planner.execution import check_csv_curve

    q = np.vstack([M - 2 * DQ, M + 2 * DQ])
    fine = build_schedule(_traj([0.0, 1.0], q), 50.0, 0.0).trajectory
    samples = Trajectory(t=np.linspace(0, 1, 11), q=fine.evaluate(np.linspace(0, 1, 11))[0],
                         qd=fine.evaluate(np.linspace(0, 1, 11))[1])
    assert np.abs(np.diff(samples.q, axis=0)).max() > D(1.0)  # a degree and more between samples
    check_csv_curve(samples, tol=D(0.01))


@pytest.mark.parametrize("where", ["start", "end"])
def test_a_swing_just_after_a_sample_or_just_before_the_next_is_found(where):
    # 90 deg on the base in 3 s with the velocity column's sign wrong at one end: the curve first
    # dips below the start (or overshoots the end) by about 0.85 deg, within the first (last)
    # sixteenth of the segment, then is inside the samples' positions
    from alpha5_planner.execution import check_csv_curve

    q = np.vstack([M, M + D([90.0, 0, 0, 0])])
    qd = np.zeros((2, 4))
    qd[0 if where == "start" else 1, 0] = -0.375 * D(90.0) / 3.0
    traj = Trajectory(t=np.array([0.0, 3.0]), q=q, qd=qd)
    s = np.linspace(0.0, 1.0, 4001)
    fine = traj.evaluate(3.0 * s)[0][:, 0]
    swing = np.maximum(q[0, 0] - fine, fine - q[1, 0])
    peak = s[int(np.argmax(swing))]
    assert (peak < 1 / 8) if where == "start" else (peak > 7 / 8)
    assert D(0.7) < swing.max() < D(1.0) and swing[(s > 1 / 8) & (s < 7 / 8)].max() <= 0.0
    with pytest.raises(ExecutionError) as e:
        check_csv_curve(traj)
    msg = str(e.value)
    assert "between samples 0 (t = 0.000 s) and 1 (t = 3.000 s)" in msg and "joint 'base'" in msg
    shown = float(msg.split(" swings ")[1].split(" deg")[0])
    assert 0.9 * math.degrees(swing.max()) <= shown <= math.degrees(swing.max()) + 0.005


def test_a_swing_above_a_held_sample_after_a_higher_first_sample_is_found_and_named():
    # the mirror of test_execution_edges' dip: down 10 deg, held, and the held segment bulges up
    from alpha5_planner.execution import check_csv_curve

    q = np.vstack([M + D([10, 0, 0, 0]), M, M])
    qd = np.zeros((3, 4))
    qd[2, 0] = -D(3.0) / 0.148  # arrives at the last sample moving down: bulges about 3 deg above sample 1
    traj = Trajectory(t=np.array([0.0, 1.0, 2.0]), q=q, qd=qd)
    fine = traj.evaluate(np.linspace(1.0, 2.0, 2001))[0][:, 0]
    true_swing = fine.max() - q[1, 0]
    assert D(2.5) < true_swing < D(3.5) and fine.max() < q[0, 0]  # below the first sample
    with pytest.raises(ExecutionError) as e:
        check_csv_curve(traj)
    msg = str(e.value)
    assert "between samples 1 (t = 1.000 s) and 2 (t = 2.000 s)" in msg and "joint 'base'" in msg
    shown = float(msg.split(" swings ")[1].split(" deg")[0])
    assert abs(D(shown) - true_swing) < 0.02 * true_swing
