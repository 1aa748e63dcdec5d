"""The arm's own backstop: keep-out volumes on the wire, in the emulated arm, chosen from a scene,
and the replay that installs them (end to end over a pseudo-terminal, the replay killed with SIGKILL)."""

from __future__ import annotations

import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge import keepout as K
from alpha5_planner.bridge.emulator import Emulator, EmulatorProcess, read_log
from alpha5_planner.bridge.protocol import PacketID, decode_packet, position_packet, velocity_packet
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.exceptions import ArmCollisionError, BackstopError, PacketError

Q0 = np.radians([5.0, 90.0, 125.0, 0.0])
#: The motion of these tests: the base turning 40 deg, the jaw tip sweeping sideways.
Q1 = Q0 + np.radians([40.0, 0.0, 0.0, 0.0])


def _tip(q):
    return K.arm_points(q)[-1]


def _box_on_the_way(frac=0.5, half=0.02):
    c = _tip(Q0 + frac * (Q1 - Q0))
    return K.KeepOutBox(c - half, c + half, "on the way")


# --- the codec -----------------------------------------------------------------------------------


def test_a_box_is_six_float32_millimetres_two_corners_and_round_trips_on_the_wire():
    box = K.KeepOutBox([0.3, -0.1, 0.2], [0.1, 0.1, -0.05])  # any two opposite corners
    data = K.encode_box(box)
    assert data == struct.pack("<6f", 100.0, -100.0, -50.0, 300.0, 100.0, 200.0)
    frame = K.volume_packets([box])[0].encode()
    p = decode_packet(frame)
    assert (p.packet_id, p.device_id) == (0xA5, 0x05)
    back = K.decode_box(p.data)
    assert np.allclose(back.lo, box.lo, atol=1e-7) and np.allclose(back.hi, box.hi, atol=1e-7)


def test_a_cylinder_is_seven_float32_millimetres_end_centres_and_radius():
    cyl = K.KeepOutCylinder([0.1, 0.0, 0.0], [0.1, 0.0, 0.25], 0.03)
    assert K.encode_cylinder(cyl) == struct.pack("<7f", 100.0, 0.0, 0.0, 100.0, 0.0, 250.0, 30.0)
    back = K.decode_cylinder(K.encode_cylinder(cyl))
    assert np.allclose(back.p2, cyl.p2) and back.radius == pytest.approx(0.03)
    assert back.contains([[0.1, 0.02, 0.1]]).all() and not back.contains([[0.1, 0.04, 0.1], [0.1, 0, 0.26]]).any()


def test_the_slots_are_the_documented_ids_and_bad_payloads_are_refused():
    ps = K.volume_packets([K.KeepOutBox([0, 0, 0], [1, 1, 1])], [])
    assert [p.packet_id for p in ps] == [0xA5, 0xA6, 0xA7, 0xA8, 0xAB, 0xAC, 0xAD, 0xAE]
    assert all(p.data == bytes(len(p.data)) for p in ps[1:])  # empty slots: all zeros
    with pytest.raises(PacketError, match="at most 4 boxes"):
        K.volume_packets([K.EMPTY_BOX] * 5)
    with pytest.raises(PacketError, match="6 float32"):
        K.decode_box(bytes(20))
    with pytest.raises(PacketError, match="non-finite"):
        K.decode_cylinder(struct.pack("<7f", *([math.nan] * 7)))


def test_the_bridge_and_the_backstop_check_the_same_points_of_the_arm():
    from alpha5_planner.collision.backstop import arm_points

    for q in (Q0, Q1, np.radians([100, 30, 170, 200])):
        assert np.allclose(arm_points(q), K.arm_points(q), rtol=0, atol=1e-12)


# --- the emulated arm ----------------------------------------------------------------------------


def test_the_emulator_reads_back_what_was_written_and_install_restores_the_old_volumes():
    box = _box_on_the_way()
    cyl = K.KeepOutCylinder([0.0, 0.3, 0.0], [0.0, 0.3, 0.1], 0.02)
    with Emulator(initial_q=Q0, line_rate=False) as emu, Transport(emu.start_pty()) as t:
        with K.install_backstop(t, [box], [cyl]):
            boxes, cyls = K.read_volumes(t)
            assert np.allclose(boxes[0].lo, box.lo, atol=1e-6) and boxes[1].empty
            assert cyls[0].radius == pytest.approx(0.02) and cyls[3].empty
        boxes, cyls = K.read_volumes(t)
        assert all(b.empty for b in boxes) and all(c.empty for c in cyls)  # restored: none


@pytest.mark.parametrize("how", ["position", pytest.param("velocity", marks=pytest.mark.slow)])
def test_the_emulated_arm_does_not_enter_a_volume_and_raises_its_flag(how):
    box = _box_on_the_way()
    with Emulator(initial_q=Q0, line_rate=False) as emu, Transport(emu.start_pty()) as t:
        with K.install_backstop(t, [box]) as bs:
            box = K.read_volumes(t)[0][0]  # as the arm holds it: float32 millimetres
            if how == "position":
                t.send(*[position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, Q1)])
            else:
                t.send(velocity_packet(P.DEVICE_IDS[0], 0.4))
            inside = []
            for _ in range(60):  # 1.8 s: the box is 20 deg away, 0.9 s at 0.4 rad/s
                inside.append(box.contains(K.arm_points(emu.joint_positions())).any())
                time.sleep(0.03)
            rep = bs.check_now()
            q = emu.joint_positions()
    assert not any(inside)
    assert emu.model.blocked_steps > 0
    assert np.degrees(q[0] - Q0[0]) > 5  # it moved, then held at the box
    pts = K.arm_points(q)
    assert np.linalg.norm(pts - np.clip(pts, box.lo, box.hi), axis=1).min() < 0.003  # held at the boundary
    # the report: the point that would have entered, just inside the boundary
    assert rep.flag == K.FLAG_VOLUME and box.contains(rep.point[None]).all()
    assert min(np.min(rep.point - box.lo), np.min(box.hi - rep.point)) < 0.003


def test_a_raised_flag_stops_the_watch_and_the_host_clears_it():
    box = _box_on_the_way()
    with Emulator(initial_q=Q0, line_rate=False) as emu, Transport(emu.start_pty()) as t:
        with K.install_backstop(t, [box]) as bs:
            t.send(*[position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, Q1)])
            with pytest.raises(ArmCollisionError, match="keep-out volume"):
                for _ in range(200):
                    bs.watch()
                    time.sleep(0.02)
            assert bs.report.raised
        t.send(K.clear_flag_packet())
        assert K.read_collision(t).flag == K.FLAG_CLEAR


@pytest.mark.parametrize("keepout", ["absent", "ignores"])
def test_install_refuses_an_arm_that_does_not_hold_what_was_sent(keepout):
    with Emulator(initial_q=Q0, line_rate=False, keepout=keepout) as emu, Transport(emu.start_pty()) as t:
        with pytest.raises(BackstopError, match="did not report|does not hold"):
            with K.install_backstop(t, [_box_on_the_way()]):
                pytest.fail("installed on an arm that does not hold it")


# --- end to end: alpha5 replay against alpha5 emulate ------------------------------------------


def _scene_and_trajectory(tmp_path):
    """A scene with one box on the jaw tip's way, and a trajectory that goes through it (tampered)."""
    from alpha5_planner.trajectory import time_parameterize

    c = _tip(Q0 + 0.5 * (Q1 - Q0))
    scene = tmp_path / "scene.toml"
    scene.write_text(f'name = "one box"\n[[obstacles]]\nname = "crate"\ntype = "box"\n'
                     f"position = [{c[0]}, {c[1]}, {c[2]}]\nsize = [0.04, 0.04, 0.04]\n")
    traj = time_parameterize([Q0, Q1], v_max=P.V_MAX * 0.5, a_max=P.A_MAX * 0.5, method="trapezoid")
    csv = tmp_path / "tampered.csv"
    traj.to_csv(csv)
    return scene, csv


def _replay_cmd(csv, port, record, scene, *extra):
    return [sys.executable, "-m", "alpha5_planner", "replay", str(csv), "--port", port, "--record", str(record),
            "--no-scene-check", "--backstop-scene", str(scene),
            "--tracking-tolerance", "0.1745",  # 10 deg, the loosest the tracking guard allows
            "--no-plot", *extra]


def _volume_sent(log):
    boxes = [e for e in read_log(log) if e.get("packet") == "KM_BOX_OBSTACLE_02" and any(e["data"])]
    d = np.array(boxes[0]["data"]) * P.MM
    return K.KeepOutBox(d[:3], d[3:])


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1])
    return env


def test_a_tampered_plan_streamed_unchecked_is_stopped_by_the_emulated_arm_at_the_volume(tmp_path):
    scene, csv = _scene_and_trajectory(tmp_path)
    log = tmp_path / "emu.jsonl"
    record = tmp_path / "run.csv"
    deg = [str(v) for v in np.degrees(Q0)]
    with EmulatorProcess(["--pty", "--initial-q", *deg, "--deg", "--log", str(log)]) as emu:
        r = subprocess.run(_replay_cmd(csv, emu.path, record, scene), capture_output=True, text=True, env=_env(),
                           timeout=120)
        with Transport(emu.path) as t:
            q = np.array([t.request(d, PacketID.POSITION)[PacketID.POSITION].floats()[0] for d in P.DEVICE_IDS])
    assert r.returncode == 1, r.stdout + r.stderr
    assert "backstop: 1 box(es) and 0 cylinder(s) sent and read back from the arm" in r.stdout
    assert "collision flag" in r.stderr and "keep-out volume" in r.stderr
    box = _volume_sent(log)
    assert not box.contains(K.arm_points(q)).any()
    assert np.degrees(q[0] - Q0[0]) > 5 and np.degrees(Q1[0] - q[0]) > 5  # stopped on the way, at the box
    rep = json.loads((tmp_path / "run.backstop.json").read_text())
    assert rep["arm_report"]["flag"] == K.FLAG_VOLUME and rep["volumes"][0]["covers"] == ["crate"]


def test_the_replay_killed_between_two_setpoints_into_an_obstacle_leaves_the_arm_outside_the_volume(tmp_path):
    scene, csv = _scene_and_trajectory(tmp_path)
    log = tmp_path / "emu.jsonl"
    record = tmp_path / "run.csv"
    deg = [str(v) for v in np.degrees(Q0)]
    with EmulatorProcess(["--pty", "--initial-q", *deg, "--deg", "--log", str(log)]) as emu:
        proc = subprocess.Popen(_replay_cmd(csv, emu.path, record, scene), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=_env())
        box = None
        last = None
        setpoint = {}
        deadline = time.monotonic() + 60
        while not log.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        with open(log) as f:  # followed as it grows: every received packet, in order
            buf = ""
            while time.monotonic() < deadline and proc.poll() is None:
                buf += f.read()
                *lines, buf = buf.split("\n")
                for line in lines:
                    e = json.loads(line)
                    if e.get("packet") == "KM_BOX_OBSTACLE_02" and any(e["data"]):
                        d = np.array(e["data"]) * P.MM
                        box = K.KeepOutBox(d[:3], d[3:])
                    elif e.get("packet") == "POSITION":
                        setpoint[e["device"]] = e["data"][0]
                if box is not None and len(setpoint) == 4:
                    q = np.array([setpoint[d] for d in P.DEVICE_IDS])
                    if box.contains(K.arm_points(q)).any():  # the last setpoint is aimed into the obstacle
                        os.kill(proc.pid, signal.SIGKILL)
                        last = q
                        break
                time.sleep(0.002)
        proc.wait(10)
        said = proc.stdout.read() + proc.stderr.read()
        proc.stdout.close()
        proc.stderr.close()
        assert last is not None, f"the replay never aimed into the obstacle: {said}"
        assert proc.returncode == -signal.SIGKILL
        # the arm runs on its last setpoints, alone: watch it for 2 s
        seen = []
        with Transport(emu.path) as t:
            for _ in range(40):
                q = np.array([t.request(d, PacketID.POSITION)[PacketID.POSITION].floats()[0] for d in P.DEVICE_IDS])
                seen.append(box.contains(K.arm_points(q)).any())
                time.sleep(0.05)
            flag = K.read_collision(t)
    assert not any(seen)
    assert flag.flag == K.FLAG_VOLUME
    assert box.contains(K.arm_points(last)).any()  # its last command was inside, and it held short of it
    assert np.abs(q - last).max() > 1e-3


# --- the chosen volumes cover what the motion comes near (checked with Coal) -----------------------


def _plans(scene_name, n):
    from alpha5_planner.planning import plan
    from alpha5_planner.queries import load_queries, load_scene
    from alpha5_planner.robot import load_robot

    robot, scene = load_robot(), load_scene(scene_name)
    out = []
    for qq in load_queries(scenes=[scene_name])[:n]:
        r = plan(robot, scene, qq.start, qq.goal, method="auto", seed=0, on_invalid="status")
        if r.success:
            out.append(r.path)
    return robot, scene, out


def _samples_inside(ob, rng, n=4000, reach=0.7):
    """Points densely inside the obstacle (Coal: a point's signed distance to the shape <= 0)."""
    import coal

    if ob.kind == "halfspace":
        lo, hi = np.full(3, -reach), np.full(3, reach)
    else:
        g = ob.geometry
        g.computeLocalAABB()
        c = np.array([[x, y, z] for x in (g.aabb_local.min_[0], g.aabb_local.max_[0])
                      for y in (g.aabb_local.min_[1], g.aabb_local.max_[1]) for z in (g.aabb_local.min_[2], g.aabb_local.max_[2])])
        w = c @ np.asarray(ob.rotation).T + ob.position
        lo, hi = w.min(0), w.max(0)
    pts = rng.uniform(lo, hi, size=(n, 3))
    tf = coal.Transform3s(np.asarray(ob.rotation), np.asarray(ob.position, float)) if ob.kind != "halfspace" else coal.Transform3s()
    probe = coal.Sphere(1e-6)
    keep = []
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for p in pts:
        res.clear()
        d = coal.distance(ob.geometry, tf, probe, coal.Transform3s(np.eye(3), p), req, res)
        if d <= 0:
            keep.append(p)
    return np.array(keep)


def _check_cover(robot, scene, path):
    from alpha5_planner.collision.backstop import choose_backstop

    choice = choose_backstop(robot, scene, path)
    assert not choice.uncovered, choice.summary()
    rng = np.random.default_rng(7)
    for name in choice.near:
        pts = _samples_inside(scene.obstacle(name), rng)
        assert len(pts) > 100
        inside = np.zeros(len(pts), bool)
        for v in choice.volumes:
            inside |= v.contains(pts)
        assert inside.all(), f"{name}: {np.count_nonzero(~inside)} of {len(pts)} samples outside every volume"
    return choice


@pytest.mark.parametrize("scene_name", ["tank_corner", pytest.param("clutter", marks=pytest.mark.slow)])
def test_the_chosen_volumes_cover_every_obstacle_the_plans_come_near(scene_name):
    robot, scene, paths = _plans(scene_name, 1)
    assert paths
    for path in paths:
        _check_cover(robot, scene, path)


@pytest.mark.slow
@pytest.mark.parametrize("scene_name", ["tank_corner", "clutter"])
def test_the_chosen_volumes_cover_every_obstacle_of_every_benchmark_plan(scene_name):
    robot, scene, paths = _plans(scene_name, 1000)
    conflicts = 0
    for path in paths:
        conflicts += bool(_check_cover(robot, scene, path).conflicts)
    assert len(paths) >= 60
    print(f"{scene_name}: {len(paths)} plans, {conflicts} with a volume the plan itself enters")


def test_both_datasheet_revisions_are_carried_and_the_newest_is_in_use(robot):
    assert [li.mass for li in P.datasheet("2019").links] == [0.341, 0.194, 0.429, 0.115, 0.333]
    v007 = P.datasheet("mk2-v007")
    assert [li.mass for li in v007.links] == [0.234, 0.161, 0.38, 0.142, 0.355]
    assert "carried over" not in v007.title and "2019" in v007.carried_over  # COM and inertia carried over, said so
    assert P.datasheet() is v007 and P.LINK_INERTIA == v007.links
    full = robot.full_model
    joint = full.frames[full.getFrameId("upper_arm_link")].parentJoint
    assert full.inertias[joint].mass == pytest.approx(0.38)  # the packaged URDF is the newest revision
    with pytest.raises(Exception, match="unknown datasheet revision"):
        P.datasheet("v001")


@pytest.mark.slow
def test_without_the_backstop_the_same_tampered_plan_goes_through_the_obstacle_and_the_run_says_so(tmp_path):
    """The control of the test above: with --no-backstop nothing on either side stops the arm."""
    scene, csv = _scene_and_trajectory(tmp_path)
    deg = [str(v) for v in np.degrees(Q0)]
    with EmulatorProcess(["--pty", "--initial-q", *deg, "--deg", "--instant-line"]) as emu:
        r = subprocess.run(_replay_cmd(csv, emu.path, tmp_path / "run.csv", scene, "--no-backstop"),
                           capture_output=True, text=True, env=_env(), timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "backstop: OFF (--no-backstop)" in r.stdout
    assert not (tmp_path / "run.backstop.json").exists()


@pytest.mark.slow
def test_replay_refuses_to_move_an_arm_that_does_not_hold_its_backstop(tmp_path):
    scene, csv = _scene_and_trajectory(tmp_path)
    log = tmp_path / "emu.jsonl"
    deg = [str(v) for v in np.degrees(Q0)]
    with EmulatorProcess(["--pty", "--initial-q", *deg, "--deg", "--keepout", "ignores", "--log", str(log)]) as emu:
        r = subprocess.run(_replay_cmd(csv, emu.path, tmp_path / "run.csv", scene), capture_output=True, text=True,
                           env=_env(), timeout=120)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "does not hold the keep-out volumes sent" in r.stderr and "no setpoint was sent" in r.stderr
    assert not [e for e in read_log(log) if e.get("packet") in ("POSITION", "VELOCITY")]


def test_position_velocity_setpoints_carry_the_schedules_velocity_and_reach_the_goal(tmp_path):
    from alpha5_planner.bridge.streamer import StreamConfig, stream
    from alpha5_planner.execution import checker
    from alpha5_planner.robot import load_robot
    from alpha5_planner.trajectory import time_parameterize

    goal = Q0 + np.radians([15.0, 10.0, -8.0, 20.0])
    traj = time_parameterize([Q0, goal], v_max=P.V_MAX * 0.5, a_max=P.A_MAX * 0.5, method="trapezoid")
    with Emulator(initial_q=Q0) as emu, Transport(emu.start_pty()) as t:
        res = stream(t, traj, config=StreamConfig(setpoint="position_velocity"), check=checker(load_robot(), None))
        got = [p for _, p in emu.received if p.packet_id == PacketID.POSITION_VELOCITY]
    assert res.settled and np.abs(res.final_error).max() < np.radians(0.1)
    assert not [p for _, p in emu.received if p.packet_id == PacketID.POSITION]  # every setpoint carries its velocity
    base = np.array([p.floats() for p in got if p.device_id == 0x05])
    assert base[:, 1].max() == pytest.approx(np.diff(base[:, 0]).max() * 50, rel=0.05)  # the velocity of the setpoints
    assert base[-1, 1] == 0.0 and base[:, 1].max() <= P.V_MAX[0] * 0.5 * 1.01


def test_the_configurations_obstacles_switch_turns_the_volumes_off_and_no_change_leaves_fields():
    box = _box_on_the_way()
    with Emulator(initial_q=Q0, line_rate=False) as emu, Transport(emu.start_pty()) as t:
        with K.install_backstop(t, [box]):
            t.send(K.configuration_packet(obstacles=K.OBSTACLES_OFF))
            got = t.request(K.KINEMATICS_DEVICE, PacketID.KM_CONFIGURATION)[PacketID.KM_CONFIGURATION].data
            assert got == bytes((0, K.OBSTACLES_OFF, 0, 0))  # the other fields left as they were (0xFF)
            t.send(*[position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, Q1)])
            time.sleep(1.8)
            assert emu.joint_positions()[0] == pytest.approx(Q1[0], abs=1e-3)  # through the box: switched off
            assert emu.model.blocked_steps == 0
    with pytest.raises(PacketError, match="bytes 0..255"):
        K.configuration_packet(obstacles=256)


def test_more_obstacles_than_slots_merge_into_boxes_and_what_cannot_be_covered_is_said(robot):
    from alpha5_planner.collision.backstop import choose_backstop
    from alpha5_planner.scene import Obstacle, Scene

    path = np.array([Q0, Q1])
    tips = [_tip(Q0 + f * (Q1 - Q0)) for f in np.linspace(0.0, 1.0, 10)]
    # ten balls 6 cm above the jaw tip's sweep (within 5 cm of the arm, clear of it)
    obs = [Obstacle.sphere(f"ball_{i}", p + [0.0, 0.0, 0.075], 0.02) for i, p in enumerate(tips)]
    choice = choose_backstop(robot, Scene(obs), path)
    assert len(choice.cylinders) <= 4 and len(choice.boxes) <= 4
    covered = {n for v in choice.volumes for n in v.covers}
    assert covered | set(choice.uncovered) == set(choice.near) and len(choice.near) >= 8
    for v in choice.volumes:
        assert not v.contains(np.concatenate([K.arm_points(q) for q in path])).any()
    for name in covered:  # every covered ball inside the union: its centre and 6 points on its surface
        c = np.asarray(Scene(obs).obstacle(name).position)
        pts = c + 0.02 * np.vstack([np.eye(3), -np.eye(3)]) * 0.999
        assert np.any([v.contains(np.vstack([c, pts])).all() for v in choice.volumes])
    tilted = choose_backstop(robot, Scene([Obstacle.halfspace("slope", (0.3, 0.0, 1.0), -0.02)]), path)
    assert "not aligned" in tilted.uncovered.get("slope", "") and not tilted.volumes


@pytest.mark.parametrize("keepout, status", [("on", 0), ("ignores", 1), ("absent", 1)])
def test_the_hardware_day_check_says_whether_the_arm_holds_a_volume(keepout, status, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("backstop_check", Path(__file__).resolve().parents[1] / "scripts" / "backstop_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with Emulator(initial_q=Q0, line_rate=False, keepout=keepout) as emu:
        rc = mod.main(["--port", emu.start_pty()])
        moved = [p for _, p in emu.received if p.packet_id in (PacketID.POSITION, PacketID.VELOCITY)]
    out = capsys.readouterr()
    assert rc == status, out.out + out.err
    assert not moved
    if status == 0:
        assert "installed and read back:" in out.out and "2000.0" in out.out and "the arm holds what it is sent" in out.out
    else:
        assert "refused" in out.err or "does not report" in out.err
