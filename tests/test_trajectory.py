"""Time parameterisation: limits respected, waypoints passed through, CSV and checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from alpha5_planner import params as P
from alpha5_planner.exceptions import TrajectoryError
from alpha5_planner.trajectory import CSV_COLUMNS, JointLimits, Trajectory, check_limits, time_parameterize

MID = (P.Q_MIN + P.Q_MAX) / 2


def random_path(rng: np.random.Generator, n: int, step: float) -> np.ndarray:
    pts = MID + np.cumsum(rng.normal(0.0, step, (n, P.NQ)), axis=0)
    return np.clip(pts, P.Q_MIN + 0.2, P.Q_MAX - 0.2)


def distance_to_curve(traj: Trajectory, point: np.ndarray) -> float:
    fine = traj.sample(2000.0)
    return float(np.min(np.linalg.norm(fine.q - point, axis=1)))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 30), step=st.sampled_from([0.02, 0.1, 0.3]))
@example(seed=214, n=28, step=0.3)  # found by a random run: the spline left the wrist's limit by 11.9 deg
def test_toppra_stays_within_speed_and_acceleration_and_passes_through_waypoints(seed, n, step):
    path = random_path(np.random.default_rng(seed), n, step)
    traj = time_parameterize(path)
    fine = traj.sample(1000.0)
    check_limits(fine)  # positions (and speeds) of the curve between the samples too
    # speed and acceleration limits hold, up to sampling (0.5 %)
    assert np.all(np.abs(fine.qd) <= P.V_MAX * 1.005)
    assert np.all(np.abs(np.diff(fine.q, axis=0)) / np.diff(fine.t)[:, None] <= P.V_MAX * 1.005)
    assert np.all(np.abs(traj.qdd) <= P.A_MAX * 1.005)
    assert np.all(np.abs(np.diff(traj.qd, axis=0)) / np.diff(traj.t)[:, None] <= P.A_MAX * 1.005)
    # starts and ends at rest, exactly at the path's ends
    np.testing.assert_allclose(traj.q[0], path[0])
    np.testing.assert_allclose(traj.q[-1], path[-1])
    assert np.all(traj.qd[0] == 0) and np.all(traj.qd[-1] == 0)
    # every waypoint lies on the curve
    assert max(distance_to_curve(traj, p) for p in path) < 1e-3
    check_limits(traj)  # and the project's own check agrees


def test_toppra_is_near_time_optimal_on_a_straight_move():
    # One joint, 1 rad at v = 0.5236 rad/s, a = 1.047 rad/s^2: trapezoid time = 1/v + v/a = 2.41 s.
    a, b = MID.copy(), MID.copy()
    b[1] += 1.0
    traj = time_parameterize([a, b])
    ideal = 1.0 / P.V_MAX[1] + P.V_MAX[1] / P.A_MAX[1]
    assert ideal <= traj.duration <= ideal * 1.06  # within the 3 % margin and grid effects
    assert np.max(np.abs(traj.qd[:, 1])) > 0.95 * P.V_MAX[1]


def test_toppra_never_stops_in_the_middle_of_a_smooth_path():
    s = np.linspace(0, 1, 40)[:, None]
    path = MID + np.column_stack([0.8 * s[:, 0], 0.5 * np.sin(3 * s[:, 0]), -0.6 * s[:, 0], 0.3 * s[:, 0]])
    traj = time_parameterize(path)
    speed = np.linalg.norm(traj.qd, axis=1)
    inner = (traj.t > 0.5) & (traj.t < traj.duration - 0.5)
    assert speed[inner].min() > 0.2 * speed.max()


def test_trapezoid_method_limits_and_waypoints():
    path = random_path(np.random.default_rng(3), 5, 0.3)
    traj = time_parameterize(path, method="trapezoid")
    fine = traj.sample(1000.0)
    assert np.all(np.abs(fine.qd) <= P.V_MAX * 1.001)
    assert np.all(np.abs(traj.qdd) <= P.A_MAX * 1.001)
    for p in path:  # exact: the waypoints are sample times
        assert np.min(np.linalg.norm(traj.q - p, axis=1)) < 1e-12
    check_limits(traj)


def test_custom_limits_and_repeated_waypoints():
    path = np.array([MID, MID, MID + 0.3, MID + 0.3, MID + 0.5])
    slow = time_parameterize(path, v_max=P.V_MAX / 2, a_max=P.A_MAX / 2)
    fast = time_parameterize(path)
    assert slow.duration > 1.5 * fast.duration
    assert np.all(np.abs(slow.qd) <= P.V_MAX / 2 * 1.005)
    single = time_parameterize([MID])
    assert single.duration == 0 and single.t.size == 1


def test_bad_input_is_refused_with_what_is_allowed():
    with pytest.raises(TrajectoryError, match=r"shape \(N, 4\)"):
        time_parameterize(np.zeros((3, 3)))
    with pytest.raises(TrajectoryError, match="non-finite"):
        time_parameterize([MID, MID + np.nan])
    with pytest.raises(TrajectoryError, match="known: toppra, trapezoid"):
        time_parameterize([MID, MID + 0.1], method="spline")
    with pytest.raises(TrajectoryError, match="positive"):
        time_parameterize([MID, MID + 0.1], v_max=[1, 1, 0, 1])
    with pytest.raises(TrajectoryError, match="increase strictly"):
        Trajectory(t=[0.0, 0.0], q=np.zeros((2, 4)), qd=np.zeros((2, 4)))


def test_csv_round_trip_and_header(tmp_path):
    traj = time_parameterize([MID, MID + [0.2, -0.1, 0.1, 0.4]])
    f = tmp_path / "traj.csv"
    traj.to_csv(f)
    assert f.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    assert CSV_COLUMNS == ("t", "base", "shoulder", "elbow", "wrist", "v_base", "v_shoulder", "v_elbow", "v_wrist")
    back = Trajectory.from_csv(f)
    np.testing.assert_array_equal(back.t, traj.t)
    np.testing.assert_array_equal(back.q, traj.q)
    np.testing.assert_array_equal(back.qd, traj.qd)
    (tmp_path / "bad.csv").write_text("t,a,b\n0,1,2\n")
    with pytest.raises(TrajectoryError, match="expected t,base"):
        Trajectory.from_csv(tmp_path / "bad.csv")


def test_sample_and_evaluate():
    traj = time_parameterize([MID, MID + 0.5])
    s = traj.sample(50.0)
    assert s.t[0] == 0 and s.t[-1] == pytest.approx(traj.duration)
    assert np.allclose(np.diff(s.t)[:-1], 0.02)
    q, qd = traj.evaluate(traj.duration / 2)
    assert q.shape == (4,) and np.all(qd > 0)
    q_end, qd_end = traj.evaluate(traj.duration + 10.0)  # clamped
    np.testing.assert_allclose(q_end, traj.goal)
    assert np.all(qd_end == 0)
    with pytest.raises(TrajectoryError, match="positive"):
        traj.sample(0)


def _traj(q, t=None):
    q = np.asarray(q, float)
    t = np.arange(len(q)) * 0.1 if t is None else np.asarray(t, float)
    qd = np.gradient(q, t, axis=0)
    return Trajectory(t=t, q=q, qd=qd)


def test_check_limits_names_joint_time_and_excess():
    q = np.tile(MID, (5, 1))
    q[3, 2] = P.Q_MAX[2] + np.radians(5)  # elbow 5 deg past 200 deg at t = 0.3 s
    with pytest.raises(TrajectoryError, match=r"joint 'elbow' position .* at t = 0.300 s is above the maximum .* by .*5.00 deg"):
        check_limits(Trajectory(t=np.arange(5) * 0.1, q=q, qd=np.zeros((5, 4))))
    # a position jump whose qd column says zero: caught by the finite differences
    q = np.tile(MID, (3, 1))
    q[2, 0] += 0.2  # 0.2 rad in 0.1 s = 2 rad/s on the base
    with pytest.raises(TrajectoryError, match="joint 'base' speed between samples"):
        check_limits(Trajectory(t=[0, 0.1, 0.2], q=q, qd=np.zeros((3, 4))))
    fast = _traj(MID + np.outer(np.arange(5) * 0.1, [0, 0, 0, 1.0]))  # 1 rad/s on the wrist
    with pytest.raises(TrajectoryError, match=r"joint 'wrist' speed .* exceeds the limit .*50.00 deg/s\) by 14"):
        check_limits(fast)
    # the same trajectory is fine for limits that allow it; a Robot-like object works too
    lim = JointLimits(P.Q_MIN, P.Q_MAX, np.full(4, 2.0))
    check_limits(fast, lim)

    class RobotLike:
        q_min, q_max, v_max = P.Q_MIN, P.Q_MAX, np.full(4, 2.0)

    check_limits(fast, RobotLike())
    check_limits(_traj(np.tile(MID, (3, 1))), P)
    with pytest.raises(TrajectoryError, match="acceleration"):
        check_limits(time_parameterize([MID, MID + 0.5]), JointLimits(P.Q_MIN, P.Q_MAX, P.V_MAX, P.A_MAX / 2))


def test_the_spline_of_a_path_near_a_limit_stays_inside_it_seed_214():
    # The case the property test found: waypoints 11.5 deg inside the wrist's 330-deg limit, and the
    # not-a-knot spline through them went to 341.9 deg. The timing keeps the position limits.
    path = random_path(np.random.default_rng(214), 28, 0.3)
    assert np.all(path <= P.Q_MAX - 0.2 + 1e-12)
    traj = time_parameterize(path)
    check_limits(traj)
    check_limits(traj.sample(1000.0))
    assert np.all(traj.q <= P.Q_MAX) and np.all(traj.q >= P.Q_MIN)


def test_the_timed_curve_keeps_the_position_limits_by_construction_over_many_seeds():
    # The curve toppra retimes: its exact range on every segment (the cubics' extrema), over 1,000
    # random paths hugging the limits (waypoints 0.01 rad inside): never outside [q_min, q_max].
    # (The retiming only moves along this curve, so the trajectory's positions are its points.)
    from alpha5_planner.trajectory import _limit_safe_curve, _segment_range

    fallbacks = 0
    for seed in range(1000):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(3, 31))
        pts = np.clip(MID + np.cumsum(rng.normal(0.0, 0.4, (n, P.NQ)), axis=0), P.Q_MIN + 0.01, P.Q_MAX - 0.01)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
        pts = pts[keep]
        if pts.shape[0] < 2:
            continue
        ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        curve = _limit_safe_curve(ss, pts, P.Q_MIN, P.Q_MAX)
        lo, hi = _segment_range(curve)
        assert np.all(lo.min(axis=0) >= P.Q_MIN - 1e-12), seed
        assert np.all(hi.max(axis=0) <= P.Q_MAX + 1e-12), seed
        np.testing.assert_allclose(curve(ss), pts, atol=1e-9)  # still through every waypoint
        fallbacks += type(curve).__name__ == "PPoly"  # a CubicSpline where the spline stayed inside
    assert fallbacks > 50  # the plain spline leaves the limits often here: the fallback is exercised


def test_segment_range_is_the_exact_range_of_each_cubic():
    from scipy.interpolate import CubicSpline

    from alpha5_planner.trajectory import _segment_range

    rng = np.random.default_rng(7)
    ss = np.cumsum(rng.uniform(0.1, 1.0, 12))
    sp = CubicSpline(ss, rng.normal(0.0, 1.0, (12, P.NQ)), bc_type="not-a-knot", axis=0)
    lo, hi = _segment_range(sp)
    for i in range(ss.size - 1):
        dense = sp(np.linspace(ss[i], ss[i + 1], 20001))
        np.testing.assert_allclose(lo[i], dense.min(axis=0), atol=1e-7)
        np.testing.assert_allclose(hi[i], dense.max(axis=0), atol=1e-7)
