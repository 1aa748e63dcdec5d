"""What reaches the arm while it carries the fish is checked as it is sent, with the fish.

The execution check (``execution.check_execution``, run by the streamer before the first byte)
takes a payload: the carried fish's capsule, attached to the jaws, checked between the exact
setpoints against the scene and the arm. ``alpha5 pick --emulator/--port`` checks every arm
phase's setpoints that way before the first byte of the task.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from alpha5_planner.bridge.emulator import Emulator
from alpha5_planner.exceptions import ExecutionError
from alpha5_planner.execution import build_schedule, check_execution, checker
from alpha5_planner.collision.payload import Payload, fish_capsule
from alpha5_planner.task import scene_fish
from alpha5_planner.task.pick import RESTING_CONTACT, scene_without, pick, robot_with_jaws
from alpha5_planner.task.pick_replay import _arm_trajectory, check_task_setpoints, replay_task
from alpha5_planner.scene import Obstacle, Scene
from alpha5_planner.trajectory import time_parameterize

import pinocchio as pin


@pytest.fixture(scope="module")
def pipes():
    return Scene.from_toml("examples/pick_pipes.toml")


@pytest.fixture(scope="module")
def task(robot, pipes):
    res = pick(robot, pipes, scene_fish(pipes)[0], pipes.drop)
    assert res.success, res.reason
    return res


def _phase(res, name):
    k = [p.name for p in res.phases].index(name)
    return k, res.phases[k]


def _arm_only(res, scene):
    """The check the streamer ran before the payload option: each arm phase's setpoints against
    the scene without the fish, the jaws at their opening (raises ExecutionError)."""
    for k, p in enumerate(res.phases):
        if p.kind != "jaws":
            checker(robot_with_jaws(float(p.path[0, 4])), scene_without(scene, res.fish.name))(
                build_schedule(_arm_trajectory(res.trajectory, k), 50.0, 0.1))


def _block_in_the_fish_s_way(res, scene):
    """A 1 cm block where the carried fish's tail passes during the carry, clear of the arm on
    every phase's setpoints (found along the carry; None if no such place)."""
    k, p = _phase(res, "carry")
    tr = _arm_trajectory(res.trajectory, k)
    robot = robot_with_jaws(float(p.path[0, 4]))
    payload = res.extras["payload"]
    for frac in np.linspace(0.95, 0.05, 19):
        pose = payload.world_pose(robot, tr.evaluate(frac * tr.duration)[0])
        for side in (-0.45, 0.45):  # 54 mm along the fish from its centre (its ends are at 60 mm)
            at = pose.translation + side * res.fish.length * pose.rotation[:, 2]
            s = scene.copy()
            s.add(Obstacle.box("new_wall", at, [0.01, 0.01, 0.01]))
            try:
                _arm_only(res, s)
            except ExecutionError:
                continue
            return s
    return None


def test_a_carry_into_a_wall_is_refused_before_the_first_byte(task, pipes, tmp_path, capsys):
    walled = _block_in_the_fish_s_way(task, pipes)
    assert walled is not None, "no place on the carry where only the fish would touch"
    # the arm alone clears it on every phase (checked in _block_in_the_fish_s_way); with the fish:
    with pytest.raises(ExecutionError, match=r"phase 'carry': the arm would touch obstacle 'new_wall': payload:\w+ - new_wall"):
        check_task_setpoints(task, walled)
    rec = tmp_path / "rec.csv"
    with Emulator(initial_q=task.trajectory.q[0, :4]) as emu:
        port = emu.start_pty()
        rc = replay_task(task, port=port, record=str(rec), scene=walled)
        q_after = emu.joint_positions()
        raw, received = bytes(emu.raw_received), list(emu.received)
    assert rc == 2
    assert "replay refused, nothing was sent: phase 'carry'" in capsys.readouterr().err
    assert raw == b"" and received == []  # not a byte: refused before the port was opened
    assert not rec.exists()
    assert np.allclose(q_after, task.trajectory.q[0, :4])


def test_the_good_task_s_setpoints_pass_with_the_fish(task, pipes):
    checks = dict(check_task_setpoints(task, pipes))
    assert set(checks) == {p.name for p in task.phases if p.kind != "jaws"}
    assert {"retreat", "carry"} <= set(checks)
    for name, c in checks.items():
        assert c.ok and c.min_clearance > 0, (name, c.summary())
    # the carry's check includes the fish (its pairs are in the model the check used)
    k, p = _phase(task, "carry")
    sched = build_schedule(_arm_trajectory(task.trajectory, k), 50.0, 0.1)
    with_fish = check_execution(robot_with_jaws(float(p.path[0, 4])), scene_without(pipes, task.fish.name), sched,
                                payload=task.extras["payload"])
    assert with_fish.min_clearance <= checks["carry"].min_clearance + 1e-12


def test_the_lift_off_is_allowed_only_while_the_fish_rises(robot, pipes):
    # the fish lying 0.5 mm into the floor (within RESTING_CONTACT): the retreat lifts it off
    fish = dataclasses.replace(scene_fish(pipes)[0], position=scene_fish(pipes)[0].position + [0.0, 0.0, -0.0025])
    task = pick(robot, pipes, fish, pipes.drop)
    assert task.success, task.reason
    assert dict(check_task_setpoints(task, pipes))["retreat"].ok
    k, p = _phase(task, "retreat")
    robot = robot_with_jaws(float(p.path[0, 4]))
    base = scene_without(pipes, task.fish.name)
    payload = task.extras["payload"]
    tr = _arm_trajectory(task.trajectory, k)
    sched = build_schedule(tr, 50.0, 0.1)
    # the fish starts on the floor: refused without a resting contact, passed with the lift-off rule
    with pytest.raises(ExecutionError, match="payload:"):
        check_execution(robot, base, sched, payload=payload)
    assert check_execution(robot, base, sched, payload=payload, resting_contact=RESTING_CONTACT).ok
    # the same line backwards presses the fish down onto the floor: refused with the rule too
    back = time_parameterize(tr.q[::-1], robot.v_max, robot.a_max, method="trapezoid", rate_hz=50.0).sample(50.0)
    with pytest.raises(ExecutionError, match="payload:"):
        check_execution(robot, base, build_schedule(back, 50.0, 0.1), payload=payload, resting_contact=RESTING_CONTACT,
                        a_max=False)


def test_a_payload_swung_through_a_ball_is_refused_and_the_bare_arm_passes(robot):
    q0 = np.radians([180.0, 90.0, 125.0, 90.0])
    q1 = np.radians([140.0, 90.0, 125.0, 90.0])
    tr = time_parameterize(np.vstack([q0, q1]), robot.v_max, robot.a_max, method="trapezoid", rate_hz=50.0).sample(50.0)
    sched = build_schedule(tr, 50.0, 0.1)
    mid = np.radians([160.0, 90.0, 125.0, 90.0])
    # a 0.3 m rod held in the jaws, sticking out 0.15 m along the jaw frame's y; a ball on its end mid-swing
    from alpha5_planner.kinematics import Kinematics

    tip = Kinematics(robot).update(mid)
    jaw = tip.frame_pose("jaw_tip")
    rod_pose = pin.SE3(jaw.rotation @ pin.utils.rotate("x", np.pi / 2), jaw.translation)
    payload = Payload.grasped(robot, mid, "rod", fish_capsule(0.01, 0.3), rod_pose)
    end = payload.world_pose(robot, mid).act(np.array([0.0, 0.0, 0.14]))
    scene = Scene([Obstacle.sphere("ball", end, 0.02)])
    assert check_execution(robot, scene, sched).ok  # the bare arm is clear of it
    with pytest.raises(ExecutionError, match="payload:rod - ball"):
        check_execution(robot, scene, sched, payload=payload)
    with pytest.raises(ExecutionError, match="resting_contact"):
        check_execution(robot, scene, sched, payload=payload, resting_contact=-1.0)
