"""Slips an independent mutation run found the suite did not catch (issue 29): each test here fails
with its slip applied and passes without (docs/testing.md lists them with the slip)."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.scene import Obstacle, Scene

Q0 = np.radians([5.0, 90.0, 125.0, 0.0])
Q1 = np.radians([5.0, 195.0, 66.0, 0.0])


# -- collision.model._graze_table: the second-order table follows moved obstacles -----------------
@pytest.mark.parametrize("kind", ["sphere", "box", "capsule"])
def test_a_path_through_a_moved_obstacle_fails_after_the_move(robot, scan, kind):
    # the grazing table holds each obstacle's pose; after scene.move a check must use the new one
    mid = Kinematics(robot).update((Q0 + Q1) / 2).frame_position("ee")
    far = mid + [0.0, 0.0, 2.0]
    make = {"sphere": lambda p: Obstacle.sphere("o", p, 0.02), "box": lambda p: Obstacle.box("o", p, [0.04, 0.04, 0.04]),
            "capsule": lambda p: Obstacle.capsule("o", p, 0.015, 0.05)}[kind]
    scene = Scene([make(far)])
    cm = CollisionModel(robot, scene)
    assert cm.check_path([Q0, Q1]).ok  # the table is built with the obstacle far away
    scene.move("o", mid)
    assert not cm.check_path([Q0, Q1]).ok  # the path now goes through it
    assert not CollisionModel(robot, scene).check_path([Q0, Q1]).ok  # as a fresh model says
    scene.move("o", far)
    assert cm.check_path([Q0, Q1]).ok


def test_a_sphere_moved_a_few_millimetres_into_the_path_is_seen(robot, scan):
    # the case a stale table passed: the sphere 10 mm clear of the path when the table is built,
    # then moved 12 mm towards it (0.16 mm into the arm on the path)
    before, after = [0.0994396307983217, 0.003598053263494933, 0.38152951675364455], \
        [0.09095434942408313, 0.003598053263494933, 0.373044235379406]
    scene = Scene([Obstacle.sphere("o", before, 0.02)])
    cm = CollisionModel(robot, scene)
    assert cm.check_path([Q0, Q1]).ok
    scene.move("o", after)
    assert CollisionModel(robot, scene).check_path([Q0, Q1], distances=True).min_distance < 0
    assert not cm.check_path([Q0, Q1]).ok


# -- task.pick.phase_collision and task.pick_replay.phase_checker: the fish is an obstacle while the
#    jaws approach it. The rule once lived in two places keyed on phase names; now each Phase carries
#    the fish's role (task.pick.FishRole, tests/test_pick_operator.py pins each phase's role) and both
#    readers are tested on their own: either may be the one the other relies on --
Q_FISH = np.radians([30.0, 120.0, 100.0, 0.0])


def _fish_on_the_forearm(robot):
    from alpha5_planner.task.pick import Fish

    cm = CollisionModel(robot, Scene())
    cm.update(Q_FISH)
    k = [g.name for g in cm.geom_model.geometryObjects].index("forearm")
    return Fish(position=np.asarray(cm.geom_data.oMg[k].translation), name="cod")


@pytest.mark.parametrize("name", ["open", "to pre-grasp", "approach", "close"])
def test_pick_phase_collision_has_the_fish_as_an_obstacle_before_the_grasp(robot, name):
    from alpha5_planner import params as P
    from alpha5_planner.task.pick import FishRole, Phase, phase_collision

    fish = _fish_on_the_forearm(robot)
    phase = Phase(name, np.array([[*Q_FISH, P.JAW_MAX], [*Q_FISH, P.JAW_MAX]]), "line", FishRole.OBSTACLE)
    cm = phase_collision(phase, fish=fish, scene=Scene(), payload=None)
    assert "cod" in cm.scene and cm.in_collision(Q_FISH)
    after = phase_collision(Phase("to drop", phase.path, "move", FishRole.IGNORED), fish=fish, scene=Scene(), payload=None)
    assert "cod" not in after.scene and not after.in_collision(Q_FISH)  # gone after the release


@pytest.mark.parametrize("name", ["open", "to pre-grasp", "approach", "close"])
def test_pick_replay_phase_checker_refuses_setpoints_through_the_fish_before_the_grasp(robot, name):
    from types import SimpleNamespace

    from alpha5_planner import params as P
    from alpha5_planner.exceptions import ExecutionError
    from alpha5_planner.execution import build_schedule
    from alpha5_planner.task.pick import FishRole, Phase
    from alpha5_planner.task.pick_replay import phase_checker
    from alpha5_planner.trajectory import Trajectory

    fish = _fish_on_the_forearm(robot)
    result = SimpleNamespace(fish=fish, extras={})
    phase = Phase(name, np.array([[*Q_FISH, P.JAW_MAX], [*Q_FISH, P.JAW_MAX]]), "line", FishRole.OBSTACLE)
    hold = Trajectory(t=[0.0, 0.5], q=[Q_FISH, Q_FISH], qd=np.zeros((2, 4)))
    schedule = build_schedule(hold, 50.0, 0.1)
    with pytest.raises(ExecutionError, match="cod"):
        phase_checker(phase, result, Scene())(schedule)
    phase_checker(Phase("to drop", phase.path, "move", FishRole.IGNORED), result, Scene())(schedule)  # no fish after the drop


# -- task.pick.RESTING_CONTACT: a fish may rest on the floor, not lie in it -----------------------
@pytest.mark.parametrize("depth,inside", [(0.0, False), (0.0005, False), (0.003, True), (0.005, True), (0.009, True)])
def test_a_fish_more_than_a_millimetre_into_the_floor_is_inside_it(depth, inside):
    from alpha5_planner.task.pick import Fish, fish_overlaps

    fish = Fish(position=[0.25, 0.0, -0.10 + 0.010 - depth], radius=0.010)  # its underside `depth` below the floor
    assert (fish_overlaps(fish, Scene([Obstacle.floor(-0.10)])) == ["floor"]) is inside


# -- reactive.controller: a self pair's constraint moves both links (the other one's Jacobian taken
#    off); the reactive tests elsewhere check clearance with self_collision=False ----------------
@pytest.mark.parametrize("goal_deg", [[216.0, 194.0, 17.0, 212.0], [202.0, 195.0, 33.0, 178.0]])
def test_a_folding_reactive_run_keeps_the_links_apart(robot, goal_deg):
    # the straight joint move from the rest pose to these goals runs the links into each other (4 mm
    # and more); the filter's self rows must keep them apart on the way
    from alpha5_planner import reactive as R

    start, goal = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians(goal_deg)
    arm = CollisionModel(robot, Scene())  # the arm alone: its self pairs
    assert min(arm.min_distance(start + f * (goal - start)) for f in np.linspace(0, 1, 60)) < -0.004
    res = R.simulate(robot, Scene(), start, goal, R.ReactiveOptions(timeout=15.0))
    worst = min(arm.min_distance(q) for q in np.asarray(res.log.q))
    assert worst > 0.003, worst  # with the slip: -0.13 and -0.07 mm (the links touch)
    assert res.outcome is R.Outcome.REACHED, res.message


# -- bridge.arm_info.refuse_for_arm: either limit unread is a refusal (not both) --------------------
@pytest.mark.parametrize("unread", ["position_limits", "velocity_limits"])
def test_a_joint_that_did_not_answer_one_of_its_limits_is_refused(unread):
    import dataclasses

    from alpha5_planner.bridge.arm_info import read_arm, refuse_for_arm
    from alpha5_planner.bridge.emulator import Emulator
    from alpha5_planner.bridge.transport import Transport
    from alpha5_planner.exceptions import BridgeError

    with Emulator(initial_q=Q0) as emu:
        url = emu.start_pty()
        with Transport(url, timeout=0.1) as tr:
            report = read_arm(tr)  # the real arm's (the emulator's) answers
    refuse_for_arm(report)  # all answered: no refusal
    devices = tuple(dataclasses.replace(d, **{unread: None}) if d.device_id == 0x02 else d for d in report.devices)
    with pytest.raises(BridgeError, match=r"0x02 did not answer POSITION_LIMITS / VELOCITY_LIMITS"):
        refuse_for_arm(dataclasses.replace(report, devices=devices))


# -- bridge.emulator: the emulated arm clamps a VELOCITY demand to its limits (nothing in the
#    project sends an over-limit VELOCITY, so only a test that does can see it) ------------------
def test_the_emulated_arm_clamps_an_over_limit_velocity_demand():
    import math
    import time

    from alpha5_planner import params as P
    from alpha5_planner.bridge import protocol as pr
    from alpha5_planner.bridge.emulator import Emulator
    from alpha5_planner.bridge.protocol import PacketID
    from alpha5_planner.bridge.transport import Transport

    dev, j = 0x04, 1  # the shoulder, rated 30 deg/s
    with Emulator(initial_q=Q0) as emu:
        url = emu.start_pty()
        with Transport(url, timeout=0.1) as tr:
            tr.send(pr.velocity_packet(dev, 3.0 * P.V_MAX[j]))  # three times its rated speed
            t0 = time.monotonic()
            speeds, qs = [], []
            while time.monotonic() - t0 < 0.6:
                got = tr.request(dev, PacketID.POSITION, PacketID.VELOCITY)
                qs.append((time.monotonic(), got[PacketID.POSITION].floats()[0]))
                speeds.append(got[PacketID.VELOCITY].floats()[0])
                time.sleep(0.02)
            tr.send(pr.velocity_packet(dev, 0.0))
        moved = emu.joint_positions()[j] - Q0[j]
    assert max(speeds) <= P.V_MAX[j] * (1 + 1e-6)  # what it reports
    (ta, qa), (tb, qb) = qs[0], qs[-1]
    assert (qb - qa) / (tb - ta) <= P.V_MAX[j] * 1.05  # and what its joint did
    assert moved > math.radians(3.0)  # it did move


def test_the_emulated_arm_slows_to_velocity_limits_lowered_while_it_moves():
    # the limits in force cap the joint's speed at every step, not only when the demand arrives
    import time

    from alpha5_planner import params as P
    from alpha5_planner.bridge import protocol as pr
    from alpha5_planner.bridge.emulator import Emulator
    from alpha5_planner.bridge.protocol import PacketID
    from alpha5_planner.bridge.transport import Transport

    dev, j = 0x04, 1
    with Emulator(initial_q=Q0) as emu:
        url = emu.start_pty()
        with Transport(url, timeout=0.1) as tr:
            tr.send(pr.velocity_packet(dev, 0.8 * P.V_MAX[j]))
            time.sleep(0.3)
            tr.send(pr.limits_packet(dev, PacketID.VELOCITY_LIMITS, 0.2 * P.V_MAX[j], -0.2 * P.V_MAX[j]))
            time.sleep(0.4)  # it has slowed by now (the rated acceleration: well within 0.1 s)
            samples = []
            for _ in range(10):
                got = tr.request(dev, PacketID.POSITION, PacketID.VELOCITY)
                samples.append((time.monotonic(), got[PacketID.POSITION].floats()[0], got[PacketID.VELOCITY].floats()[0]))
                time.sleep(0.03)
            tr.send(pr.velocity_packet(dev, 0.0))
    t, q, v = map(np.array, zip(*samples))
    assert np.all(v <= 0.2 * P.V_MAX[j] * (1 + 1e-6)) and v.min() > 0.15 * P.V_MAX[j], v
    assert (q[-1] - q[0]) / (t[-1] - t[0]) <= 0.2 * P.V_MAX[j] * 1.1


# -- the numba cache trap: collision.model._scan inlines motion_bounds._graze; an edit of the
#    inlined kernel must reach the compiled _scan, though numba rebuilds a cached function only when
#    its own file changes -------------------------------------------------------------------------
_SCAN_PROBE = """
import numpy as np
from alpha5_planner.collision import CollisionModel, model
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.robot import load_robot
from alpha5_planner.scene import Obstacle, Scene
assert hasattr(model._scan, "py_func")  # the compiled one
r = load_robot()
q0, q1 = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([5.0, 195.0, 66.0, 0.0])
at = Kinematics(r).update(q0 + 0.4 * (q1 - q0)).frame_position("ee")  # not at a coarse fraction
print("ok" if CollisionModel(r, Scene([Obstacle.sphere("o", at, 0.01)])).check_path([q0, q1]).ok else "collision")
"""


@pytest.mark.slow
def test_an_edit_of_an_inlined_kernel_reaches_the_cached_compiled_scan(tmp_path):
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import alpha5_planner

    src = Path(alpha5_planner.__file__).parent
    shutil.copytree(src, tmp_path / "alpha5_planner", ignore=shutil.ignore_patterns("__pycache__"))
    if (src.parent / "urdf").is_dir():  # a checkout: the generated URDF beside the package
        shutil.copytree(src.parent / "urdf", tmp_path / "urdf")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    env.pop("NUMBA_CACHE_DIR", None)

    def probe() -> str:
        r = subprocess.run([sys.executable, "-c", _SCAN_PROBE], cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        return r.stdout.strip().splitlines()[-1]

    assert probe() == "collision"  # compiled and cached
    assert list((tmp_path / "alpha5_planner").rglob("*_scan*.nbi"))  # a cache was written
    assert probe() == "collision"  # and read back
    # the inlined kernel edited (a bound that certifies everything: the path then passes)
    mb = tmp_path / "alpha5_planner" / "collision" / "motion_bounds.py"
    text = mb.read_text()
    head = '    kind = int(row[0])\n'
    assert text.count(head) == 1
    mb.write_text(text.replace(head, '    return 1e9, 1e9, 1e9\n' + head))
    assert probe() == "ok"  # the compiled _scan runs the edited _graze, not the cached old one
