"""The setpoint sequence the streamer sends, and its check (alpha5_planner.execution).

Pure tests, no arm: the schedule is compared with the trajectory it comes from, and the check is
shown to refuse each kind of unsafe sequence with a message naming what, where and when. The
streaming tests (tests/test_bridge_execution.py) look at what the emulated arm did.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.benchmark.queries import scenes_dir
from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import ExecutionError
from alpha5_planner.execution import (
    LEAD_RANGE,
    RATE_RANGE,
    build_schedule,
    check_csv_curve,
    check_execution,
    check_plan_scene,
    plausible_reply,
    scene_fingerprint,
    tracking_error,
)
from alpha5_planner.scene import Scene
from alpha5_planner.trajectory import Trajectory, time_parameterize

D = np.radians

#: A pose with the jaws inside the mounting tube (self-collision, about -30 mm).
Q_SELF = D([177.9, 162.6, 4.0, 47.1])
#: Clear of the tank corner (21 mm).
Q_HOME = D([270.0, 90.0, 125.0, 90.0])


@pytest.fixture(scope="module")
def tank():
    return Scene.from_toml(scenes_dir() / "tank_corner.toml")


def toppra(path, fraction=0.9):
    return time_parameterize(np.asarray(path, float), v_max=P.V_MAX * fraction)


def test_schedule_is_the_trajectory_a_lead_ahead_tick_by_tick():
    traj = toppra([Q_HOME, Q_HOME + D([40, -20, 15, 60])])
    s = build_schedule(traj, 50.0, 0.1)
    assert np.allclose(np.diff(s.t), 0.02)
    assert s.t[-1] >= traj.duration - 1e-9 and s.t[-2] < traj.duration
    expect = traj.evaluate(np.minimum(s.t + 0.1, traj.duration))[0]
    assert np.allclose(s.q, expect)
    assert np.allclose(s.ref, traj.evaluate(s.t)[0])
    assert np.array_equal(s.goal, traj.goal)
    # every step is the trajectory's own motion over one period: within the rated speeds
    assert np.all(np.abs(np.diff(s.q, axis=0)) <= P.V_MAX * 0.02 * 1.001)


def test_schedule_of_a_file_starting_at_negative_time_starts_at_its_first_sample():
    traj = toppra([Q_HOME, Q_HOME + D([60, 0, 0, 0])])
    shifted = Trajectory(t=traj.t - 10.0, q=traj.q, qd=traj.qd)
    s = build_schedule(shifted, 50.0, 0.0)
    assert np.allclose(s.q[0], traj.start)  # not the pose at t = 0 (10 s into the file)
    assert np.allclose(s.q, build_schedule(traj, 50.0, 0.0).q)


@pytest.mark.parametrize("rate, lead", [(1.0, 0.1), (0.5, 0.1), (1e-9, 0.1), (500.0, 0.1), (float("nan"), 0.1),
                                        (50.0, 1.0), (50.0, -0.1), (50.0, float("inf"))])
def test_rate_and_lead_outside_their_ranges_are_refused_with_the_range(rate, lead):
    traj = toppra([Q_HOME, Q_HOME + D([10, 0, 0, 0])])
    with pytest.raises(ExecutionError) as e:
        build_schedule(traj, rate, lead)
    rng = RATE_RANGE if not (RATE_RANGE[0] <= rate <= RATE_RANGE[1]) else LEAD_RANGE
    assert f"[{rng[0]:g}, {rng[1]:g}]" in str(e.value)


def test_a_safe_schedule_passes_and_reports_its_clearance(robot, tank):
    traj = toppra([Q_HOME, Q_HOME + D([20, 0, 0, 40])])
    c = check_execution(robot, tank, build_schedule(traj, 50.0, 0.1))
    assert c.ok and c.min_clearance > 0.0 and 0.5 < c.max_speed_ratio <= 1.0
    # the reported clearance is the minimum over the densified motion (an independent recomputation)
    cm = CollisionModel(robot, tank)
    s = build_schedule(traj, 50.0, 0.1)
    ref = min(cm.min_distance(q) for q in s.q)
    assert c.min_clearance <= ref + 1e-9 and c.min_clearance >= ref - 0.005


def test_a_plan_into_the_wall_is_refused_naming_the_obstacle_and_the_time(robot, tank):
    # hand-edited plan: from home straight down into the tank's floor and wall
    bad = D([180.0, 90.0, 125.0, 90.0])  # hand-edited plan: the base turned to face the wall
    cm = CollisionModel(robot, tank)
    assert cm.min_distance(bad) < 0
    s = build_schedule(toppra([Q_HOME, bad]), 50.0, 0.1)
    with pytest.raises(ExecutionError, match=r"obstacle '(floor|wall_x|wall_y)'.* at t = \d+\.\d{3} s"):
        check_execution(robot, tank, s)


def test_a_plan_into_the_arm_itself_is_refused_naming_the_pair(robot):
    start = Q_SELF + D([0, 0, 40, 0])
    cm = CollisionModel(robot, None)
    assert cm.min_distance(start) > 0 > cm.min_distance(Q_SELF)
    s = build_schedule(toppra([start, Q_SELF]), 50.0, 0.1)
    with pytest.raises(ExecutionError, match=r"the arm itself: mount_tube - jaw_\w+"):
        check_execution(robot, None, s)


def test_the_arms_own_position_limit_refuses_naming_joint_limit_and_time(robot):
    traj = toppra([Q_HOME, Q_HOME + D([0, 40, 0, 0])])  # shoulder to 130 deg
    s = build_schedule(traj, 50.0, 0.1)
    lo, hi = robot.q_min.copy(), robot.q_max.copy()
    hi[1] = D(115.0)
    with pytest.raises(ExecutionError) as e:
        check_execution(robot, None, s, arm_position_limits=(lo, hi))
    msg = str(e.value)
    assert "'shoulder'" in msg and "the arm's own (POSITION_LIMITS) upper limit 115.00 deg" in msg
    k = int(np.argmax(s.q[:, 1] > D(115.0) + 1e-6))
    assert f"t = {s.t[k]:.3f} s" in msg  # the first tick that breaks it
    check_execution(robot, None, s)  # the model's limits alone allow it


def test_the_arms_own_velocity_limit_refuses(robot):
    traj = toppra([Q_HOME, Q_HOME + D([0, 40, 0, 0])])
    s = build_schedule(traj, 50.0, 0.1)
    v = robot.v_max.copy()
    v[1] = 0.15
    with pytest.raises(ExecutionError, match=r"joint 'shoulder' .* over the arm's own \(VELOCITY_LIMITS\) speed limit 8\.6 deg/s"):
        check_execution(robot, None, s, arm_velocity_limits=v)


def test_a_far_measured_start_is_a_first_step_over_the_speed_limit(robot):
    traj = toppra([Q_HOME, Q_HOME + D([10, 0, 0, 0])])
    s = build_schedule(traj, 50.0, 0.1, q_start=Q_HOME + D([0, 0, 5, 0]))
    with pytest.raises(ExecutionError, match=r"'elbow' setpoint step from the measured start"):
        check_execution(robot, None, s)


def test_a_long_lead_makes_a_first_step_too_fast(robot):
    traj = toppra([Q_HOME, Q_HOME + D([60, 0, 0, 0])])
    check_execution(robot, None, build_schedule(traj, 50.0, 0.1))
    with pytest.raises(ExecutionError, match=r"'base' setpoint step from the measured start"):
        check_execution(robot, None, build_schedule(traj, 50.0, 0.3))


def test_setpoints_too_fast_between_ticks_are_refused(robot):
    fast = toppra([Q_HOME, Q_HOME + D([40, 0, 0, 0])], fraction=1.0)
    t = fast.t / 1.5  # the same curve 1.5 times faster: 45 deg/s on the base
    s = build_schedule(Trajectory(t=t, q=fast.q, qd=fast.qd * 1.5), 50.0, 0.0)
    with pytest.raises(ExecutionError, match=r"joint 'base' setpoint step at t = .* over rated speed limit 30\.0 deg/s"):
        check_execution(robot, None, s, a_max=False)


def test_two_samples_with_velocities_at_one_pose_are_refused():
    q = np.vstack([Q_HOME, Q_HOME])
    qd = np.zeros((2, 4))
    qd[:, 0] = 0.3
    traj = Trajectory(t=np.array([0.0, 60.0]), q=q, qd=qd)
    with pytest.raises(ExecutionError, match=r"swings .* on joint 'base'"):
        check_csv_curve(traj)
    check_csv_curve(toppra([Q_HOME, Q_HOME + D([30, 10, 0, 0])]).sample(50))


def test_plan_scene_record_is_checked(tmp_path, tank):
    a = tmp_path / "a.toml"
    b = tmp_path / "b.toml"
    a.write_text((scenes_dir() / "tank_corner.toml").read_text())
    b.write_text((scenes_dir() / "clutter.toml").read_text())
    doc = {"path": [], "scene": scene_fingerprint(a)}
    assert "planned in this scene" in check_plan_scene(doc, a)
    with pytest.raises(ExecutionError, match="give it with --scene"):
        check_plan_scene(doc, None)
    with pytest.raises(ExecutionError, match="is not the scene"):
        check_plan_scene(doc, b)
    with pytest.raises(ExecutionError, match="does not record the scene"):
        check_plan_scene({"path": []}, a)
    with pytest.raises(ExecutionError, match="planned in free space"):
        check_plan_scene({"path": [], "scene": None}, a)
    assert "free space" in check_plan_scene({"path": [], "scene": None}, None)
    assert "skipped" in check_plan_scene(doc, b, no_scene_check=True)
    # edited content, same path: refused
    a.write_text(a.read_text() + "\n# moved\n")
    with pytest.raises(ExecutionError, match="is not the scene"):
        check_plan_scene(doc, a)


def test_plan_out_records_the_scene(tmp_path):
    from alpha5_planner.cli import main

    out = tmp_path / "p.json"
    scene = scenes_dir() / "tank_corner.toml"
    code = main(["plan", "--start", "270", "90", "125", "90", "--goal", "285", "90", "125", "120", "--deg",
                 "--scene", str(scene), "--out", str(out)])
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["scene"] == scene_fingerprint(scene)


def test_plausible_reply():
    q = Q_HOME
    assert plausible_reply(q)[0]
    assert not plausible_reply(np.array([np.nan, *q[1:]]))[0]
    ok, why = plausible_reply(np.array([D(401.0), *q[1:]]))
    assert not ok and "'base' reads 401.00 deg, outside its travel" in why
    # consistent with the last reading and the rated speed
    assert plausible_reply(q + D([0.5, 0, 0, 0]), q_prev=q, dt=0.02)[0]
    ok, why = plausible_reply(q + D([20, 0, 0, 0]), q_prev=q, dt=0.02)
    assert not ok and "'base' moved 20.00 deg in 20 ms" in why


def test_tracking_error_is_zero_inside_the_band_and_grows_outside():
    traj = toppra([Q_HOME, Q_HOME + D([40, 0, 0, 0])])
    s = build_schedule(traj, 50.0, 0.1)
    k = len(s) // 2
    assert np.all(tracking_error(s, k, s.ref[k]) == 0)
    assert np.all(tracking_error(s, k, s.q[k]) == 0)
    e = tracking_error(s, k, s.q[k] + D([5, 0, 0, 0]))
    assert e[0] == pytest.approx(D(5.0)) and np.all(e[1:] == 0)
    assert math.isclose(tracking_error(s, k, s.ref[k] - D([0, 0, 2, 0]))[2], D(2.0))
