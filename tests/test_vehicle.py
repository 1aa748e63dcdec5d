"""The tank's frame and where to park (alpha5_planner.vehicle, Scene.in_base_frame, alpha5 park)."""

from __future__ import annotations

import math
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

from alpha5_planner.exceptions import SceneError
from alpha5_planner.task import scene_fish
from alpha5_planner.scene import DEFAULT_MOUNT, VEHICLE_BODY, Obstacle, Scene, vehicle_base_pose

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _tank_scene() -> Scene:
    """Every obstacle type that has a pose, a half-space, a moving one, a fish and a drop."""
    from alpha5_planner.task.pick import Fish

    s = Scene([
        Obstacle.floor(-0.3),
        Obstacle.halfspace("wall", (-0.6, 0.8, 0.0), -1.5),
        Obstacle.point("p", (0.3, -0.2, 0.1)),
        Obstacle.sphere("ball", (1.0, 0.4, -0.1), 0.05),
        Obstacle.box("crate", (0.7, -0.5, -0.2), (0.2, 0.1, 0.3), rpy=(0.1, -0.2, 0.7)),
        Obstacle.cylinder("pipe", (-0.4, 0.9, 0.2), 0.03, 0.6, rpy=(1.5708, 0.0, 0.3)),
        Obstacle.capsule("drifter", (0.2, 0.6, 0.0), 0.02, 0.1, velocity=(0.05, -0.02, 0.01), until=3.0),
    ], name="t", fish=[Fish(position=(0.9, -0.1, -0.28), yaw=0.4, name="f1", grasp=(0.91, -0.1, -0.28))], drop=(0.1, 0.2, 0.3))
    s.set_time(1.0)
    s.move("ball", (1.1, 0.4, -0.1))  # moved by hand: its current pose, not its t = 0 one, is carried over
    return s


def _pose(s: Scene, name: str):
    p, R = s.pose(name)
    return pin.SE3(R, p)


BASE = pin.SE3(pin.rpy.rpyToMatrix(0.05, -0.08, 1.1), np.array([0.6, -0.3, -0.1]))


def test_every_obstacle_the_fish_and_the_drop_are_where_pinocchio_puts_them_in_the_base_frame():
    tank = _tank_scene()
    base = tank.in_base_frame(BASE)
    for o in tank:
        if o.kind == "halfspace":
            continue
        got, want = _pose(base, o.name), BASE.actInv(_pose(tank, o.name))
        assert np.allclose(got.translation, want.translation, atol=1e-12) and np.allclose(got.rotation, want.rotation, atol=1e-12)
    # a half-space: a point on its boundary stays on it, a point inside stays inside by as much
    for name in ("floor", "wall"):
        n, d = np.asarray(tank.obstacle(name).spec["normal"]), tank.obstacle(name).spec["offset"]
        nb, db = np.asarray(base.obstacle(name).spec["normal"]), base.obstacle(name).spec["offset"]
        for x in (np.array([0.3, 0.2, -0.5]), np.array([-2.0, 1.0, 0.4])):
            assert nb @ BASE.actInv(x) - db == pytest.approx(n @ x - d, abs=1e-12)
    v = base.obstacle("drifter").velocity
    assert np.allclose(v, BASE.rotation.T @ tank.obstacle("drifter").velocity)
    base.set_time(2.0), tank.set_time(2.0)  # it keeps moving the same way in both frames
    assert np.allclose(_pose(base, "drifter").translation, BASE.actInv(_pose(tank, "drifter").translation), atol=1e-12)
    f, fb = scene_fish(tank)[0], scene_fish(base)[0]
    assert np.allclose(fb.position, BASE.actInv(f.position)) and np.allclose(fb.grasp, BASE.actInv(f.grasp))
    axis = BASE.rotation.T @ f.axis
    assert math.atan2(axis[1], axis[0]) == pytest.approx(fb.yaw)
    assert np.allclose(base.drop, BASE.actInv(tank.drop))


def test_distances_between_obstacles_do_not_change():
    tank = _tank_scene()
    base = tank.in_base_frame(BASE)

    def dist(s, a, b):
        pa, Ra = s.pose(a)
        pb, Rb = s.pose(b)
        return coal.distance(s.obstacle(a).geometry, coal.Transform3s(Ra, pa), s.obstacle(b).geometry, coal.Transform3s(Rb, pb),
                             coal.DistanceRequest(), coal.DistanceResult())

    names = [o.name for o in tank]
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:] if not ("floor" in (a, b) and "wall" in (a, b))]
    for a, b in pairs:
        assert dist(base, a, b) == pytest.approx(dist(tank, a, b), abs=1e-9), (a, b)


def test_round_trip_through_the_base_frame_and_through_toml(tmp_path):
    tank = _tank_scene()
    back = tank.in_base_frame(BASE).transformed(BASE.rotation, BASE.translation)
    for o in tank:
        if o.kind == "halfspace":
            assert np.allclose(back.obstacle(o.name).spec["normal"], o.spec["normal"])
            assert back.obstacle(o.name).spec["offset"] == pytest.approx(o.spec["offset"])
        else:
            assert np.allclose(back.pose(o.name)[0], tank.pose(o.name)[0]) and np.allclose(back.pose(o.name)[1], tank.pose(o.name)[1])
    # written in the base frame and read back: the same poses at t = 0
    base = tank.in_base_frame(BASE)
    base.to_toml(tmp_path / "b.toml")
    again = Scene.from_toml(tmp_path / "b.toml")
    base0 = tank.copy()
    base0.set_time(0.0)
    for o in again:
        if o.kind != "halfspace" and o.name != "ball":
            assert np.allclose(again.pose(o.name)[0], base.obstacle(o.name).position, atol=1e-12)
            assert np.allclose(again.pose(o.name)[1], base.obstacle(o.name).rotation, atol=1e-9)


def test_a_scene_file_with_a_vehicle_pose_loads_in_the_arm_base_frame(tmp_path):
    text = (EXAMPLES / "tank.toml").read_text() + "\n[vehicle]\npose = [0.1, -0.05, 0.13, 0.3]\n"
    (tmp_path / "v.toml").write_text(text)
    tank = Scene.from_toml(tmp_path / "v.toml", frame="tank")
    base = Scene.from_toml(tmp_path / "v.toml")
    assert tank.vehicle is not None and np.allclose(tank.vehicle["mount"], DEFAULT_MOUNT)
    assert base.tank is not None and VEHICLE_BODY in base and VEHICLE_BODY not in tank
    R, t = vehicle_base_pose([0.1, -0.05, 0.13, 0.3])
    T = pin.SE3(R, t)
    assert np.allclose(base.pose("feed_pipe")[0], T.actInv(tank.pose("feed_pipe")[0]))
    # the tank-frame scene writes its [vehicle] table back
    tank.to_toml(tmp_path / "w.toml")
    again = Scene.from_toml(tmp_path / "w.toml", frame="tank")
    assert np.allclose(again.vehicle["pose"], [0.1, -0.05, 0.13, 0.3])
    # a scene without a [vehicle] table is read exactly as before
    plain = Scene.from_toml(EXAMPLES / "tank.toml")
    assert plain.vehicle is None and plain.tank is None and VEHICLE_BODY not in plain


@pytest.mark.parametrize("table, what", [
    ("pose = [1, 2]", "pose must be 4 finite numbers"),
    ("pose = [1, 2, 3, 'a']", "pose must be 4 finite numbers"),
    ("body = [0.4, -0.3, 0.2]", "body must be 3 positive sizes"),
    ("speed = 3", "unknown field 'speed'"),
])
def test_a_bad_vehicle_table_is_refused_saying_what_is_allowed(tmp_path, table, what):
    (tmp_path / "v.toml").write_text(f"[vehicle]\n{table}\n")
    with pytest.raises(SceneError, match=what):
        Scene.from_toml(tmp_path / "v.toml")


def test_the_visit_order_is_the_shortest_path_on_a_line():
    from alpha5_planner.vehicle.park import route_length, visit_order
    from alpha5_planner.vehicle.tank import VehiclePose

    xs = [0.9, 0.1, 0.5, 1.3, 0.3, 1.1, 0.7]
    poses = [VehiclePose(x, 0.0, 0.0) for x in xs]
    order = visit_order(poses, VehiclePose(0.0, 0.0, 0.0))
    assert [xs[k] for k in order] == sorted(xs)
    assert route_length(poses, order, VehiclePose(0.0, 0.0, 0.0)) == pytest.approx(1.3)


def test_the_drift_box_corners():
    from alpha5_planner.vehicle.tank import Drift

    d = Drift(0.03, 0.02, math.radians(5))
    assert len(d.corners()) == 16 and len(d.corners(resting=True)) == 8
    assert {c[2] for c in d.corners(resting=True)} == {0.0}
    assert {round(c[3], 6) for c in d.corners()} == {round(math.radians(5), 6), round(-math.radians(5), 6)}


def test_park_refuses_bad_input(capsys):
    from alpha5_planner.cli import main

    assert main(["park", "--scene", str(EXAMPLES / "tank.toml"), "--drift", "-0.01", "5"]) == 2
    assert "--drift" in capsys.readouterr().err
    assert main(["park", "--scene", str(EXAMPLES / "tank.toml"), "--fish-name", "nemo"]) == 2
    assert "no [[fish]] named 'nemo'" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("example", ["tank.toml", "smolt_tank.toml"])
def test_park_finds_a_pose_for_every_fish_of_the_tank_example_from_which_the_pick_succeeds_and_stays_clear(tmp_path, example):
    """alpha5 park's search on every fish of the example; then, independently: the scene written
    with the vehicle at the pose, read back (in the base frame) and picked; and the pick replanned
    from every corner of the pose's drift box with another seed than the search's (each must succeed)."""
    from alpha5_planner.task.pick import pick
    from alpha5_planner.robot import load_robot
    from alpha5_planner.vehicle.park import VEHICLE_DROP, VEHICLE_REST_Q, ParkOptions, drift_check, park_poses
    from alpha5_planner.vehicle.tank import Tank

    robot = load_robot()
    tank = Tank.from_toml(EXAMPLES / example)
    start = tank.current or tank.pose_of_base(np.eye(3), np.zeros(3))
    for fish in scene_fish(tank.scene):
        plan = park_poses(robot, tank, fish, None, start=start, options=ParkOptions(wanted=1))
        best = plan.best
        assert best is not None, plan.rejected
        ok, clearance, why = drift_check(tank, best.pose, best.pick, best.drift, best.resting)
        assert ok and clearance > 0, why
        text = (EXAMPLES / example).read_text().split("[vehicle]")[0] + f"\n[vehicle]\npose = {best.pose.vector().tolist()}\n"
        (tmp_path / "at.toml").write_text(text)
        scene = Scene.from_toml(tmp_path / "at.toml")
        fb = next(f for f in scene_fish(scene) if f.name == fish.name)
        assert pick(robot, scene, fb, VEHICLE_DROP, q_start=VEHICLE_REST_Q).success
        for c in best.drift.corners(best.resting):
            moved = best.pose.moved(*c)
            s = tank.base_scene(moved)
            fm = next(f for f in scene_fish(s) if f.name == fish.name)
            r = pick(robot, s, fm, VEHICLE_DROP, q_start=VEHICLE_REST_Q, seed=1)  # not the search's seed
            assert r.success, (c, r.reason)


def test_the_drift_monitor_holds_on_no_pose_an_old_pose_and_a_base_out_of_its_box():
    from alpha5_planner.vehicle.monitor import DriftMonitor
    from alpha5_planner.vehicle.tank import Drift, VehiclePose

    planned = VehiclePose(1.0, 0.5, 0.13, 0.2)
    m = DriftMonitor(planned, Drift(0.03, 0.03, math.radians(5)), max_age=0.2)
    assert not m.check(0.0).go and "no vehicle pose" in m.check(0.0).reason
    dt = 0.02  # a drifting base, 1 cm/s, and a stream that stops at 1.0 s
    t, last_go = 0.0, None
    while t < 5.0:
        if t <= 1.0:
            m.update(planned.moved(dx=0.01 * t), t)
        v = m.check(t)
        if v.go:
            last_go = t
        t = round(t + dt, 9)
    assert last_go == pytest.approx(1.2)  # held at the first tick past the age limit
    m.update(planned.moved(dx=0.025), 5.0)
    assert m.check(5.0).go
    m.update(planned.moved(dx=0.031), 5.02)  # a jump out of the box: held at once
    v = m.check(5.02)
    assert not v.go and "beyond" in v.reason and v.offset[0] == pytest.approx(0.031)
    m.update(planned.moved(dyaw=math.radians(6)), 5.04)
    assert not m.check(5.04).go
    m.update(planned.moved(dx=0.0), 4.0)  # older than the newest: ignored
    assert not m.check(5.05).go
    from alpha5_planner.exceptions import FeedbackLostError
    from alpha5_planner.vehicle.monitor import BaseMovedError

    with pytest.raises(BaseMovedError, match="beyond") as e:
        m.guard(5.05)
    assert isinstance(e.value, FeedbackLostError)
    m.update(planned, 5.06)
    assert m.guard(5.06).go


# -- a base that moves: the MAVLink pose, the simulated vehicle, the hold ----------------------


def test_ned_and_the_tank_frame_round_trip():
    from alpha5_planner.vehicle.mavlink import ned_to_tank, tank_to_ned
    from alpha5_planner.vehicle.tank import VehiclePose

    origin = VehiclePose(1.0, -2.0, 0.5, 0.4)
    p = VehiclePose(0.3, 0.2, 0.1, 1.2, roll=0.05, pitch=-0.04)
    for o in (None, origin):
        back = ned_to_tank(*tank_to_ned(p, o), origin=o)
        assert np.allclose(back.vector(), p.vector(), atol=1e-12)
    # north-east-down: a vehicle 1 m north, 2 m east, 0.5 m deep, heading east is at (1, -2, -0.5) facing -y
    q = ned_to_tank(1.0, 2.0, 0.5, 0.0, 0.0, math.pi / 2)
    assert np.allclose(q.vector(), [1.0, -2.0, -0.5, 0.0, 0.0, -math.pi / 2])


@pytest.mark.parametrize("odometry", [False, True])
def test_the_reader_gets_the_simulated_vehicles_pose_over_udp(odometry):
    from alpha5_planner.reactive.loop import SimClock
    from alpha5_planner.vehicle.mavlink import MavlinkPose, SimulatedVehicle
    from alpha5_planner.vehicle.tank import VehiclePose

    clock = SimClock()
    with MavlinkPose("udpin:127.0.0.1:0", clock=clock) as reader:
        start = VehiclePose(0.5, -0.3, 0.13, 0.7, roll=0.02, pitch=-0.03)
        with SimulatedVehicle(reader.port, start, current=(0.01, -0.005, 0.0), wander=0.004, rate_hz=10,
                              odometry=odometry, seed=3) as sim:
            assert reader.latest() is None
            for k in range(26):
                clock.sleep_until(k * 0.02)
                reader.poll(0.2 if sim.tick(clock.now()) else 0.0)
            pose, stamp = reader.latest()
            assert stamp == pytest.approx(0.5)  # the last message's (10 Hz) arrival
            assert np.allclose(pose.vector(), sim.true_pose(0.5).vector(), atol=2e-6)  # float32 on the wire
            assert abs(pose.x - start.x - 0.005) < 0.01  # it drifted with the current
    with pytest.raises(Exception, match="127.0.0.1"):
        SimulatedVehicle(5760, start, host="192.168.2.2")


def _free_move():
    """A 3 s joint move in free water (no planning): the trajectory the hold tests replay."""
    from alpha5_planner.trajectory import time_parameterize
    from alpha5_planner.vehicle.park import VEHICLE_REST_Q

    q1 = VEHICLE_REST_Q + np.radians([60.0, -30.0, 40.0, 20.0])
    tr = time_parameterize(np.vstack([VEHICLE_REST_Q, q1]), np.full(4, 0.5), np.full(4, 2.0), method="trapezoid").sample(50.0)
    return tr.t, tr.q


@pytest.mark.parametrize("fault", ["stop", "freeze", "jump"])
def test_a_stream_that_stops_freezes_or_jumps_holds_the_emulated_arm_within_one_tick(fault):
    """The replay at 50 Hz, the vehicle at 20 Hz, the age limit 0.2 s: a stopped or frozen stream
    is held at the first tick past the limit after its last fresh message, a jump out of the box at
    the first tick after the message that shows it; the emulated arm is then still."""
    from alpha5_planner.bridge.arm import SimulatedArm
    from alpha5_planner.reactive.loop import SimClock
    from alpha5_planner.vehicle.mavlink import MavlinkPose, SimulatedVehicle
    from alpha5_planner.vehicle.monitor import DriftMonitor
    from alpha5_planner.vehicle.replay import replay_on_vehicle
    from alpha5_planner.vehicle.tank import Drift, VehiclePose

    t, q = _free_move()
    clock = SimClock()
    arm = SimulatedArm(q[0], clock)
    planned = VehiclePose(0.0, 0.0, 0.13, 0.0)
    max_age, tick = 0.2, 0.02
    with MavlinkPose("udpin:127.0.0.1:0", clock=clock) as reader, \
            SimulatedVehicle(reader.port, planned, current=(0.002, 0.0, 0.0), noise=0.001, rate_hz=20, seed=1) as sim:
        t_fault = 1.0

        def on_tick(now):
            if now >= t_fault - 1e-9 and not getattr(on_tick, "done", False):
                on_tick.done = True
                {"stop": sim.stop, "freeze": sim.freeze, "jump": lambda: sim.jump(dx=0.05)}[fault]()
            return sim.tick(now)

        monitor = DriftMonitor(planned, Drift(), max_age)
        out = replay_on_vehicle(arm, clock, t, q, source=reader, monitor=monitor, rate_hz=50, on_tick=on_tick, hold_s=1.0)
    assert out.held, out.reason
    if fault == "jump":
        assert "beyond" in out.reason
        assert t_fault - 1e-9 <= out.t_hold <= t_fault + tick + 1e-9  # the jump's message goes out at 1.0 s
    else:
        # the last message that brought a new autopilot time: sent at the tick it was due (20 Hz on 50 Hz ticks)
        last_fresh = monitor.stamp
        assert last_fresh == pytest.approx(0.96 if fault == "stop" else 1.0)
        assert "old" in out.reason
        assert last_fresh + max_age < out.t_hold <= last_fresh + max_age + tick + 1e-9
    # the emulated arm: moving before the hold, still at the end of it
    Q, T = np.array(out.q), np.array(out.t)
    before = Q[T <= out.t_hold]
    assert np.linalg.norm(before[-1] - before[-5]) > 1e-3
    tail = Q[T >= out.t_hold + 0.5]
    assert len(tail) > 10 and np.ptp(tail, axis=0).max() < 1e-9


@pytest.mark.slow
def test_a_pick_replayed_from_a_drifting_vehicle_never_touches_the_moved_tank_and_holds_past_its_robustness():
    """The pick of smolt_c planned from the pose alpha5 park recommends for it (robust to 1.5 cm and
    2.5 deg), replayed on the emulated arm while the simulated vehicle drifts 5 cm over the pick's
    duration (a steady current, a seeded wander, noisy MAVLink at 10 Hz): every tick, the emulated
    arm's measured joints are clear of the tank placed where the vehicle truly is (the fish being
    picked aside); the replay holds once the reported drift leaves the box, and the arm is then still."""
    from alpha5_planner.bridge.arm import SimulatedArm
    from alpha5_planner.reactive.loop import SimClock
    from alpha5_planner.robot import load_robot
    from alpha5_planner.task.pick import pick, robot_with_jaws
    from alpha5_planner.collision import CollisionModel
    from alpha5_planner.vehicle.mavlink import MavlinkPose, SimulatedVehicle
    from alpha5_planner.vehicle.monitor import DriftMonitor
    from alpha5_planner.vehicle.park import VEHICLE_DROP, VEHICLE_REST_Q, drift_check, fish_in_base
    from alpha5_planner.vehicle.replay import replay_on_vehicle
    from alpha5_planner.vehicle.tank import Drift, Tank, VehiclePose

    robot = load_robot()
    tank = Tank.from_toml(EXAMPLES / "smolt_tank.toml")
    fish = next(f for f in scene_fish(tank.scene) if f.name == "smolt_c")
    parked = VehiclePose(-0.002, -0.608, 0.13, 0.0)  # alpha5 park's first pose for smolt_c
    drift = Drift(0.015, 0.015, math.radians(2.5))
    res = pick(robot, tank.base_scene(parked), fish_in_base(fish, tank, parked), VEHICLE_DROP, q_start=VEHICLE_REST_Q)
    assert res.success, res.reason
    assert drift_check(tank, parked, res, drift, resting=True)[0]
    traj = res.trajectory
    duration = traj.duration
    direction = np.array([0.8, 0.6, 0.0])
    clock = SimClock()
    arm = SimulatedArm(traj.q[0, :4], clock)
    with MavlinkPose("udpin:127.0.0.1:0", clock=clock) as reader, \
            SimulatedVehicle(reader.port, parked, current=0.05 / duration * direction, wander=0.002, noise=0.001,
                             rate_hz=10, seed=7) as sim:
        monitor = DriftMonitor(parked, drift, max_age=0.3)
        out = replay_on_vehicle(arm, clock, traj.t, traj.q, source=reader, monitor=monitor, rate_hz=50, on_tick=sim.tick,
                                hold_s=1.0)
        truth = [sim.true_pose(t) for t in out.t]
    assert out.held and "beyond" in out.reason, out.reason
    off = truth[out.t.index(out.t_hold)].offset_from(parked)[0]
    assert 0.010 < off < 0.020  # held when the base had drifted about the box's 1.5 cm
    assert out.plan_time < duration
    worst = float("inf")
    for t, q, pose in zip(out.t, out.q, truth):
        s = tank.base_scene(pose)
        s.remove(fish.name) if fish.name in s else None
        jaws = float(np.interp(min(t, out.plan_time), traj.t, traj.q[:, 4]))
        d = CollisionModel(robot_with_jaws(jaws), s).min_distance(q)
        worst = min(worst, d)
    assert worst > 0
    Q, T = np.array(out.q), np.array(out.t)
    assert np.ptp(Q[T >= out.t_hold + 0.5], axis=0).max() < 1e-9


def test_the_vehicle_obstacle_source_puts_the_fittings_where_the_base_sees_them():
    from alpha5_planner.vehicle.monitor import VehicleObstacleSource
    from alpha5_planner.vehicle.tank import Tank, VehiclePose

    tank = Tank.from_toml(EXAMPLES / "smolt_tank.toml")
    pose = VehiclePose(0.3, -0.4, 0.15, 0.6, roll=0.02)

    class Fixed:
        def latest(self):
            return pose, 0.0

    got = VehicleObstacleSource(tank, Fixed())(0.0)
    want = tank.base_scene(pose)
    assert set(got) == {"drain", "oxygen_diffuser"}
    for name, p in got.items():
        assert np.allclose(p, want.pose(name)[0], atol=1e-12)


@pytest.mark.slow
def test_alpha5_pick_succeeds_from_the_scene_alpha5_park_writes_for_the_tank_example(tmp_path, capsys):
    from alpha5_planner.cli import main

    scenes = tmp_path / "scenes"
    assert main(["park", "--scene", str(EXAMPLES / "tank.toml"), "--poses", "1", "--out", str(tmp_path / "park.png"),
                 "--json", str(tmp_path / "park.json"), "--scenes-out", str(scenes)]) == 0
    assert (tmp_path / "park.png").stat().st_size > 10_000
    import json

    report = json.loads((tmp_path / "park.json").read_text())
    assert report["order"] == ["dead_fish"] and report["fish"]["dead_fish"][0]["robust"]
    out = capsys.readouterr().out
    assert "robust to" in out
    assert main(["pick", "--scene", str(scenes / "tank_dead_fish.toml"), "--fish-name", "dead_fish",
                 "--start", "5", "120", "60", "0", "--deg"]) == 0
    assert "picked and dropped" in capsys.readouterr().out


@pytest.mark.slow  # 9 s: the streamer's setpoint check and the emulator in real time
def test_the_bridge_streamer_holds_the_emulated_arm_when_the_vehicle_stream_stops(tmp_path):
    """The one streaming path of the bridge (stream() on the emulator over a pty), with the vehicle
    checked every tick (VehicleGuard as its recorder): the simulated vehicle sends in real time and
    stops 0.6 s in; the streamer stops on BaseMovedError, the emulated arm in standby, the
    recording kept."""
    import threading
    import time

    from alpha5_planner import params as P
    from alpha5_planner.bridge.emulator import Emulator
    from alpha5_planner.bridge.protocol import Mode
    from alpha5_planner.bridge.recording import CsvRecorder, load_recording
    from alpha5_planner.bridge.safety import SafetyGuard
    from alpha5_planner.bridge.streamer import StreamConfig, stream
    from alpha5_planner.bridge.transport import Transport
    from alpha5_planner.execution import checker
    from alpha5_planner.robot import load_robot
    from alpha5_planner.trajectory import time_parameterize
    from alpha5_planner.vehicle.mavlink import MavlinkPose, SimulatedVehicle
    from alpha5_planner.vehicle.monitor import BaseMovedError, DriftMonitor
    from alpha5_planner.vehicle.park import VEHICLE_REST_Q
    from alpha5_planner.vehicle.replay import VehicleGuard
    from alpha5_planner.vehicle.tank import Drift, VehiclePose

    q0 = VEHICLE_REST_Q
    traj = time_parameterize([q0, q0 + np.radians([60.0, 0.0, 0.0, 0.0])], v_max=P.V_MAX * 0.5)
    planned = VehiclePose(0.0, 0.0, 0.13, 0.0)
    with Emulator(initial_q=q0) as emu, MavlinkPose("udpin:127.0.0.1:0") as reader, \
            SimulatedVehicle(reader.port, planned, rate_hz=20) as sim:
        reader.start()
        sim.start()
        threading.Timer(0.6, sim.stop).start()
        port = emu.start_pty()
        with Transport(port) as tr, CsvRecorder(tmp_path / "r.csv") as rec:
            guard = SafetyGuard(tr)
            vg = VehicleGuard(reader, DriftMonitor(planned, Drift(), max_age=0.25), recorder=rec)
            with pytest.raises(BaseMovedError, match="old"):
                stream(tr, traj, config=StreamConfig(), recorder=vg, guard=guard, check=checker(load_robot(), None))
        time.sleep(0.05)
        modes = {d: emu.state(d).mode for d in P.DEVICE_IDS}
    assert guard.stopped and set(modes.values()) == {Mode.STANDBY}
    assert vg.ticks > 10 and len(load_recording(tmp_path / "r.csv")) > 10
