"""Edges of the execution check and the setpoint schedule (alpha5_planner.execution,
alpha5_planner.bridge.schedule): exact boundaries, which limit wins, what each message says.

Pure and fast (no pty, no arm): the mutation-testing selection of both modules
(scripts/mutate.py keys ``execution`` and ``schedule``) together with tests/test_execution.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.exceptions import ExecutionError
from alpha5_planner.execution import LEAD_RANGE, RATE_RANGE, build_schedule, check_rate_lead
from alpha5_planner.trajectory import Trajectory, time_parameterize

D = np.radians
Q_HOME = D([270.0, 90.0, 125.0, 90.0])


def toppra(path, fraction=0.9):
    return time_parameterize(np.asarray(path, float), v_max=P.V_MAX * fraction)


@pytest.mark.parametrize("rate", [RATE_RANGE[0], RATE_RANGE[1], 10, 60])
@pytest.mark.parametrize("lead", [LEAD_RANGE[0], LEAD_RANGE[1], 0])
def test_rate_and_lead_at_the_ends_of_their_ranges_are_accepted(rate, lead):
    assert RATE_RANGE == (10.0, 60.0) and LEAD_RANGE == (0.0, 0.3)
    check_rate_lead(rate, lead)
    s = build_schedule(toppra([Q_HOME, Q_HOME + D([10, 0, 0, 0])]), rate, lead)
    assert s.rate_hz == float(rate) and s.lead == float(lead) and s.period == pytest.approx(1.0 / rate)


@pytest.mark.parametrize("rate, lead, what", [(math.nextafter(10.0, 0), 0.1, "rate"), (math.nextafter(60.0, 99), 0.1, "rate"),
                                              (50.0, math.nextafter(0.3, 1), "lead"), (50.0, -1e-12, "lead"),
                                              ("50", 0.1, "rate"), (50.0, "0.1", "lead"), (None, 0.1, "rate")])
def test_rate_and_lead_just_outside_their_ranges_are_refused_naming_which(rate, lead, what):
    with pytest.raises(ExecutionError) as e:
        check_rate_lead(rate, lead)
    msg = str(e.value)
    assert msg.startswith(f"{what} {rate if what == 'rate' else lead!r}")
    assert ("[10, 60] Hz" if what == "rate" else "[0, 0.3] s") in msg


# -- the schedule ------------------------------------------------------------------------------

def test_default_rate_and_lead_are_50_hz_and_a_tenth_of_a_second():
    traj = toppra([Q_HOME, Q_HOME + D([20, 0, 0, 0])])
    s = build_schedule(traj)
    assert s.rate_hz == 50.0 and s.lead == 0.1
    assert np.array_equal(s.q, build_schedule(traj, 50.0, 0.1).q)


def test_a_trajectory_of_whole_periods_ends_on_a_tick_and_not_one_later():
    q = np.vstack([Q_HOME, Q_HOME + D([10, 0, 0, 0])])
    traj = Trajectory(t=np.array([0.0, 1.0]), q=q, qd=np.zeros((2, 4)))
    s = build_schedule(traj, 50.0, 0.0)
    assert len(s) == 51 and s.t[-1] == pytest.approx(1.0) and s.duration == pytest.approx(1.0)
    s = build_schedule(traj, 40.0, 0.0)
    assert len(s) == 41


def test_without_lead_every_setpoint_is_the_reference_and_the_last_is_the_goal():
    traj = toppra([Q_HOME, Q_HOME + D([30, -20, 10, 40])])
    s = build_schedule(traj, 50.0, 0.0)
    assert np.array_equal(s.q[:-1], traj.evaluate(np.minimum(s.t, traj.duration))[0][:-1])
    assert np.array_equal(s.q[-1], traj.goal) and np.array_equal(s.goal, traj.goal)
    assert not np.allclose(s.q[-2], traj.goal, atol=1e-9)  # the tick before the goal is still moving


def test_a_single_sample_trajectory_is_one_tick_at_the_goal():
    traj = Trajectory(t=np.array([0.0]), q=Q_HOME[None], qd=np.zeros((1, 4)))
    s = build_schedule(traj, 50.0, 0.1)
    assert len(s) == 1 and np.array_equal(s.q[0], Q_HOME) and s.duration == 0.0


def test_the_schedule_cannot_be_changed_after_it_was_checked():
    s = build_schedule(toppra([Q_HOME, Q_HOME + D([10, 0, 0, 0])]), 50.0, 0.1, q_start=[4, 1, 2, 1])
    for a in (s.t, s.q, s.ref, s.q_start):
        assert not a.flags.writeable
        with pytest.raises(ValueError):
            a[0] = 0.0
    assert s.q_start.dtype == float


def test_a_measured_start_of_the_wrong_shape_is_refused():
    traj = toppra([Q_HOME, Q_HOME + D([10, 0, 0, 0])])
    with pytest.raises(ExecutionError, match=r"the measured start must be 4 joint angles \[rad\], got shape \(3,\)"):
        build_schedule(traj, 50.0, 0.1, q_start=[0.0, 1.0, 2.0])


def test_a_shifted_trajectory_keeps_its_accelerations():
    traj = toppra([Q_HOME, Q_HOME + D([40, 0, 0, 0])])
    assert traj.qdd is not None
    shifted = Trajectory(t=traj.t + 3.0, q=traj.q, qd=traj.qd, qdd=traj.qdd)
    s = build_schedule(shifted, 50.0, 0.1)
    assert s.trajectory.t[0] == 0.0 and np.allclose(s.trajectory.t, traj.t)
    assert np.array_equal(s.trajectory.qdd, traj.qdd)


def test_band_is_between_the_lagging_reference_the_reference_and_the_setpoint():
    traj = toppra([Q_HOME, Q_HOME + D([60, -30, 0, 0])])
    for lead in (0.0, 0.1, 0.25):
        s = build_schedule(traj, 50.0, lead)
        lag = max(lead, 0.1)
        for k in (0, 1, len(s) // 3, len(s) // 2, len(s) - 2, len(s) - 1):
            lo, hi = s.band(k)
            pts = np.vstack([traj.evaluate(max(s.t[k] - lag, 0.0))[0], s.ref[k], s.q[k]])
            assert np.allclose(lo, pts.min(axis=0)) and np.allclose(hi, pts.max(axis=0))
            assert lo.shape == hi.shape == (4,)
        # moving: the band has a width on the moving joints
        lo, hi = s.band(len(s) // 2)
        assert hi[0] - lo[0] > D(1.0) and hi[1] - lo[1] > D(0.5)
    s = build_schedule(traj, 50.0, 0.1)
    # tick indices outside the schedule are clamped to its first and last tick
    for a, b in ((-5, 0), (-1, 0), (len(s), len(s) - 1), (len(s) + 7, len(s) - 1)):
        assert all(np.array_equal(x, y) for x, y in zip(s.band(a), s.band(b)))
    lo, hi = s.band(len(s) - 1)
    assert not np.allclose(lo, hi)  # the reference a lag before the end is still behind the goal
    lo0, hi0 = s.band(0)
    assert np.allclose(lo0, np.minimum(traj.start, s.q[0])) and np.allclose(hi0, np.maximum(traj.start, s.q[0]))


# -- trajectory files --------------------------------------------------------------------------

def test_a_swing_inside_the_second_segment_is_found_and_named():
    from alpha5_planner.execution import check_csv_curve

    q = np.vstack([Q_HOME, Q_HOME + D([10, 0, 0, 0]), Q_HOME + D([10, 0, 0, 0])])
    qd = np.zeros((3, 4))
    qd[2, 0] = D(3.0) / 0.148  # arrives at the last sample moving: dips about 3 deg below sample 1
    traj = Trajectory(t=np.array([0.0, 1.0, 2.0]), q=q, qd=qd)
    fine = traj.evaluate(np.linspace(1.0, 2.0, 2001))[0][:, 0]
    true_swing = q[1, 0] - fine.min()
    assert D(2.5) < true_swing < D(3.5)
    with pytest.raises(ExecutionError) as e:
        check_csv_curve(traj)
    msg = str(e.value)
    assert "between samples 1 (t = 1.000 s) and 2 (t = 2.000 s)" in msg and "joint 'base'" in msg
    shown = float(msg.split(" swings ")[1].split(" deg")[0])
    assert abs(D(shown) - true_swing) < 0.02 * true_swing  # the sampled swing is the curve's to 2 %
    check_csv_curve(traj, tol=true_swing + D(0.1))


def test_a_joint_held_still_is_no_swing_even_at_zero_tolerance():
    from alpha5_planner.execution import check_csv_curve

    traj = Trajectory(t=np.array([0.0, 1.0, 2.0]), q=np.vstack([Q_HOME] * 3), qd=np.zeros((3, 4)))
    check_csv_curve(traj, tol=0.0)
    check_csv_curve(Trajectory(t=np.array([0.0]), q=Q_HOME[None], qd=np.zeros((1, 4))), tol=0.0)


# -- plausibility of readings ------------------------------------------------------------------

def test_plausible_reply_travel_bounds_are_inclusive_and_per_joint():
    from alpha5_planner.execution import TRAVEL_TOL, plausible_reply

    assert plausible_reply(Q_HOME) == (True, "")
    for j in range(4):
        for edge, sign in ((P.Q_MIN, -1), (P.Q_MAX, +1)):
            q = Q_HOME.copy()
            q[j] = edge[j]
            assert plausible_reply(q) == (True, "")
            q[j] = edge[j] + sign * TRAVEL_TOL if sign > 0 else edge[j] - TRAVEL_TOL
            assert plausible_reply(q) == (True, ""), (j, sign)
            q[j] = (edge[j] + TRAVEL_TOL + 1e-9) if sign > 0 else (edge[j] - TRAVEL_TOL - 1e-9)
            ok, why = plausible_reply(q)
            assert not ok and why.startswith(f"joint '{P.JOINT_NAMES[j]}' reads") and "outside its travel" in why


def test_plausible_reply_uses_the_limits_it_is_given():
    from alpha5_planner.execution import plausible_reply

    q_max = P.Q_MAX - D(20.0)
    q = Q_HOME.copy()
    q[1] = P.Q_MAX[1] - D(10.0)
    assert plausible_reply(q)[0]
    ok, why = plausible_reply(q, q_max=list(q_max))
    assert not ok and "'shoulder'" in why and f"{np.degrees(q_max[1]):.1f}] deg" in why
    q_min = P.Q_MIN + D(30.0)
    q = Q_HOME.copy()
    q[2] = D(15.0)
    assert plausible_reply(q)[0]
    ok, why = plausible_reply(q, q_min=q_min)
    assert not ok and "'elbow' reads 15.00 deg" in why and "[30.0," in why
    v = P.V_MAX / 10
    prev = Q_HOME.copy()
    q = prev + D([0, 0, 0, 3.0])
    assert plausible_reply(q, q_prev=prev, dt=0.1)[0]
    ok, why = plausible_reply(q, q_prev=prev, dt=0.1, v_max=v)
    assert not ok and "'wrist' moved 3.00 deg in 100 ms" in why


def test_plausible_reply_speed_bound_is_exactly_twice_the_rated_speed_plus_a_third_of_the_tolerance():
    from alpha5_planner.bridge.schedule import SPEED_SLACK
    from alpha5_planner.execution import TRAVEL_TOL, plausible_reply

    assert SPEED_SLACK == 2.0 and TRAVEL_TOL == D(5.0)
    prev = np.full(4, 0.0) + D(100.0)
    for dt in (0.02, 0.1, 1.0):
        allowed = SPEED_SLACK * P.V_MAX * dt + TRAVEL_TOL / 3
        for j in range(4):
            step = np.zeros(4)
            step[j] = allowed[j]
            assert plausible_reply(prev + step, q_prev=prev, dt=dt)[0] or np.abs((prev + step) - prev)[j] > allowed[j]
            step[j] = allowed[j] * (1 + 1e-6)
            ok, why = plausible_reply(prev + step, q_prev=prev, dt=dt)
            assert not ok and why.startswith(f"joint '{P.JOINT_NAMES[j]}' moved")
            assert f"in {1000 * dt:.0f} ms" in why and f"at most {np.degrees(allowed[j]):.2f} deg at 2x its rated speed" in why
            step[j] = -allowed[j] * (1 + 1e-6)
            assert not plausible_reply(prev + step, q_prev=prev, dt=dt)[0]
    # exactly at the bound (a zero previous reading makes the jump exact): plausible
    zero = np.zeros(4)
    allowed = SPEED_SLACK * P.V_MAX * 0.02 + TRAVEL_TOL / 3
    assert plausible_reply(allowed.copy(), q_prev=zero, dt=0.02) == (True, "")
    # a previous reading without its age (or an age without a reading) checks no speed
    assert plausible_reply(prev + D([50, 0, 0, 0]), q_prev=prev) == (True, "")
    assert plausible_reply(prev + D([50, 0, 0, 0]), dt=0.02) == (True, "")


def test_plausible_reply_names_the_joint_furthest_over_its_own_bound():
    from alpha5_planner.execution import plausible_reply

    prev = Q_HOME.copy()
    q = prev + D([0, 0, 3.0, 3.5])  # elbow 0.13 deg over its 2.87 deg, wrist 0.17 deg under its 3.67 deg
    ok, why = plausible_reply(q, q_prev=prev, dt=0.02)
    assert not ok and why.startswith("joint 'elbow' moved 3.00 deg in 20 ms")
    ok, why = plausible_reply(prev - D([100, 0, 0, 0]), q_prev=prev, dt=1.0)
    assert not ok and "in 1000 ms" in why


# -- the check ---------------------------------------------------------------------------------

import dataclasses  # noqa: E402

from alpha5_planner.execution import ExecutionCheck, check_execution, check_plan_scene, checker, scene_fingerprint  # noqa: E402


def _hold(q, n=5, rate=50.0):
    """A schedule that holds ``q`` for n ticks (the check sees only its numbers)."""
    traj = Trajectory(t=np.array([0.0, (n - 1) / rate]), q=np.vstack([q, q]), qd=np.zeros((2, 4)))
    return build_schedule(traj, rate, 0.0)


def _shifted(s, dq):
    return dataclasses.replace(s, q=s.q + dq, q_start=s.q_start + dq)


def test_a_setpoint_exactly_at_a_limit_or_within_a_micro_radian_passes_and_beyond_is_refused(robot):
    q = Q_HOME.copy()
    q[0] = robot.q_max[0]
    s = _hold(q)
    check_execution(robot, None, s)
    check_execution(robot, None, _shifted(s, np.array([1e-6 * 0.99, 0, 0, 0])))
    with pytest.raises(ExecutionError, match=r"joint 'base' .* above the model's upper limit 350\.00 deg \(allowed \[0\.00, 350\.00\] deg\)"):
        check_execution(robot, None, _shifted(s, np.array([2e-6, 0, 0, 0])))
    q = Q_HOME.copy()
    q[0] = robot.q_min[0]
    s = _hold(q)
    check_execution(robot, None, s)
    check_execution(robot, None, _shifted(s, np.array([-1e-6 * 0.99, 0, 0, 0])))
    with pytest.raises(ExecutionError, match=r"setpoint of joint 'base' at t = 0\.000 s is -0\.00 deg, below the model's lower limit 0\.00 deg"):
        check_execution(robot, None, _shifted(s, np.array([-2e-6, 0, 0, 0])))


def test_limits_name_their_source_the_arm_only_where_it_is_narrower(robot):
    q = Q_HOME.copy()
    q[0] = D(5.0)
    s = _hold(q)
    lo, hi = robot.q_min.copy(), robot.q_max.copy()
    lo[0] = D(10.0)
    with pytest.raises(ExecutionError, match=r"'base' .* below the arm's own \(POSITION_LIMITS\) lower limit 10\.00 deg"):
        check_execution(robot, None, s, arm_position_limits=(lo, hi))
    # the arm reporting exactly the model's limits: the model's are named
    q[0] = D(-1.0)
    with pytest.raises(ExecutionError, match=r"below the model's lower limit 0\.00 deg"):
        check_execution(robot, None, _hold(q), arm_position_limits=(robot.q_min.copy(), robot.q_max.copy()))
    q = Q_HOME.copy()
    q[2] = D(201.0)
    with pytest.raises(ExecutionError, match=r"'elbow' .* above the model's upper limit 200\.00 deg"):
        check_execution(robot, None, _hold(q), arm_position_limits=(robot.q_min.copy(), robot.q_max.copy()))
    # wider arm limits never widen the model's
    with pytest.raises(ExecutionError, match=r"above the model's upper limit 200\.00 deg"):
        check_execution(robot, None, _hold(q), arm_position_limits=(robot.q_min - 1, robot.q_max + 1))
    # speeds: the arm's own only where lower than the rated
    traj = toppra([Q_HOME, Q_HOME + D([0, 40, 0, 0])], fraction=1.0)
    s = build_schedule(traj, 50.0, 0.0)
    fast = dataclasses.replace(s, rate_hz=100.0)  # the same steps in half the time: twice the rated speed
    with pytest.raises(ExecutionError, match=r"over rated speed limit 30\.0 deg/s"):
        check_execution(robot, None, fast, a_max=False, arm_velocity_limits=robot.v_max.copy())
    with pytest.raises(ExecutionError, match=r"over rated speed limit 30\.0 deg/s"):
        check_execution(robot, None, fast, a_max=False, arm_velocity_limits=-2 * robot.v_max)
    with pytest.raises(ExecutionError, match=r"over the arm's own \(VELOCITY_LIMITS\) speed limit 17\.2 deg/s"):
        check_execution(robot, None, s, a_max=False, arm_velocity_limits=-0.3 * np.ones(4))


def test_a_non_finite_measured_start_or_setpoint_is_refused_first(robot):
    s = _hold(Q_HOME)
    for bad in (dataclasses.replace(s, q_start=np.array([np.nan, *Q_HOME[1:]])),
                dataclasses.replace(s, q=np.where(np.arange(4) == 2, np.inf, s.q))):
        with pytest.raises(ExecutionError, match=r"^the setpoints or the measured start are not all finite$"):
            check_execution(robot, None, bad)


def test_the_check_reports_what_it_checked(robot):
    traj = toppra([Q_HOME, Q_HOME + D([20, 0, 0, 0])])
    s = build_schedule(traj, 50.0, 0.1)
    c = check_execution(robot, None, s)
    assert isinstance(c, ExecutionCheck) and c.ok and c.ticks == len(s)
    assert c.configurations > len(s)  # densified between setpoints
    assert not np.isnan(c.max_accel_ratio) and 0 < c.max_accel_ratio <= 1.0 + 1e-3 + 0.02
    assert c.min_clearance > 0 and " - " in c.closest
    text = c.summary()
    assert text.startswith(f"checked {len(s)} setpoints ({c.configurations} configurations): min clearance ")
    assert f"{1000 * c.min_clearance:.1f} mm ({c.closest}); peak speed {100 * c.max_speed_ratio:.0f} % of the limit, " \
           f"acceleration {100 * c.max_accel_ratio:.0f} %" in text
    c2 = check_execution(robot, None, s, a_max=False)
    assert np.isnan(c2.max_accel_ratio) and "acceleration" not in c2.summary() and c2.summary().endswith("of the limit")
    # the default resolution is 2 mm: a coarser one checks fewer configurations, a finer one more
    assert check_execution(robot, None, s, resolution=0.002).configurations == c.configurations
    assert check_execution(robot, None, s, resolution=0.02).configurations < c.configurations
    assert check_execution(robot, None, s, resolution=0.001).configurations > c.configurations


def test_checker_checks_against_its_scene_with_its_margin(robot):
    from alpha5_planner.benchmark.queries import scenes_dir
    from alpha5_planner.scene import Scene

    tank = Scene.from_toml(scenes_dir() / "tank_corner.toml")
    traj = toppra([Q_HOME, Q_HOME + D([20, 0, 0, 40])])
    s = build_schedule(traj, 50.0, 0.1)
    ref = check_execution(robot, tank, s)
    c = checker(robot, tank)(s)
    assert c.min_clearance == ref.min_clearance and c.configurations == ref.configurations and c.closest == ref.closest
    assert checker(robot, tank, resolution=0.02)(s).configurations < ref.configurations
    with pytest.raises(ExecutionError, match=r"allowed: more than "):
        checker(robot, tank, margin=ref.min_clearance + 0.001)(s)
    checker(robot, tank, margin=ref.min_clearance - 0.001)(s)
    lo, hi = robot.q_min.copy(), robot.q_max.copy()
    hi[3] = Q_HOME[3] + D(10.0)
    with pytest.raises(ExecutionError, match=r"'wrist' .* the arm's own \(POSITION_LIMITS\) upper limit"):
        checker(robot, tank)(s, arm_position_limits=(lo, hi))
    with pytest.raises(ExecutionError, match=r"the arm's own \(VELOCITY_LIMITS\) speed limit"):
        checker(robot, tank)(s, arm_velocity_limits=np.full(4, 0.05))
    assert checker(robot, None)(s).min_clearance >= ref.min_clearance  # free space: only the arm itself


# -- the plan file's scene ---------------------------------------------------------------------

def test_plan_scene_messages_say_what_was_recorded_and_what_to_do(tmp_path):
    from alpha5_planner.benchmark.queries import scenes_dir

    a = tmp_path / "a.toml"
    b = tmp_path / "b.toml"
    a.write_text((scenes_dir() / "tank_corner.toml").read_text())
    b.write_text((scenes_dir() / "clutter.toml").read_text())
    fa, fb = scene_fingerprint(a), scene_fingerprint(b)
    assert scene_fingerprint(None) is None and fa["path"] == str(a.resolve()) and len(fa["sha256"]) == 64
    doc = {"scene": fa}
    assert check_plan_scene(doc, a) == f"planned in this scene ({fa['path']}, sha256 {fa['sha256'][:12]}...)"
    with pytest.raises(ExecutionError) as e:
        check_plan_scene(doc, None)
    assert str(e.value) == (f"the plan was planned in the scene {fa['path']} (sha256 {fa['sha256'][:12]}...); "
                            "give it with --scene, or --no-scene-check to replay without one")
    with pytest.raises(ExecutionError) as e:
        check_plan_scene(doc, b, plan_name="p.json")
    assert str(e.value) == (f"--scene {b} (sha256 {fb['sha256'][:12]}...) is not the scene p.json was planned in "
                            f"({fa['path']}, sha256 {fa['sha256'][:12]}...); re-plan, or give --no-scene-check")
    for bad_doc in ({}, [], "x", None):
        with pytest.raises(ExecutionError) as e:
            check_plan_scene(bad_doc, a)
        assert str(e.value) == ("the plan does not record the scene it was planned in (a hand-written plan), so it is "
                                "replayed in free space only; give --no-scene-check to check it against this --scene instead")
    assert check_plan_scene({}, a, no_scene_check=True) == "scene check skipped (--no-scene-check)"
    assert check_plan_scene({"scene": None}, None) == "planned and replayed in free space"
    with pytest.raises(ExecutionError) as e:
        check_plan_scene({"scene": None}, a)
    assert str(e.value) == (f"the plan was planned in free space, but --scene {a} was given; "
                            "re-plan it in that scene, or give --no-scene-check")
