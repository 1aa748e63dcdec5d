"""Issue 25: ``alpha5 pick`` (its replay), ``alpha5 react`` and ``alpha5 teleop`` send the arm its
keep-out volumes before the first setpoint, read them back, restore the old ones after, stop on
the arm's collision flag, and say when ``--no-backstop`` turns it off. Every case runs on the real
emulator over a real pty and looks at what the emulated arm received and did."""

from __future__ import annotations

import types

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge import keepout as K
from alpha5_planner.bridge.emulator import Emulator
from alpha5_planner.bridge.protocol import PacketID
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.cli import main
from alpha5_planner.collision.backstop import choose_backstop
from alpha5_planner.reactive.pilot import constant_session, write_script
from alpha5_planner.scene import Scene

from test_execution_matrix import EXAMPLES, REACT_GOAL, REACT_START

D = np.radians
SETPOINTS = (PacketID.POSITION, PacketID.VELOCITY, PacketID.POSITION_VELOCITY)
#: A volume the arm held before the run (far below the floor, out of every motion): restored after.
SENTINEL = K.KeepOutBox([-0.02, -0.02, -0.62], [0.02, 0.02, -0.58], "before")
TELEOP_START = ("175", "120", "40", "165")


def _preload(url):
    with Transport(url) as t:
        K.write_volumes(t, [SENTINEL])


def _boxes_and_cylinders(packets):
    """The (boxes, cylinders) of one full write of the 8 slots, as the arm decodes them (non-empty)."""
    vols = [K.decode_volume(p.packet_id, p.data) for p in packets]
    return [v for v in vols if isinstance(v, K.KeepOutBox) and not v.empty], \
           [v for v in vols if isinstance(v, K.KeepOutCylinder) and not v.empty]


def _assert_installed_then_restored(emu, url, choice):
    """The choice was written and read back before the first setpoint; the old volumes are back after."""
    rx = [p for _, p in list(emu.received)]
    first = next(i for i, p in enumerate(rx) if p.packet_id in SETPOINTS)
    writes = [i for i, p in enumerate(rx) if p.packet_id in K.VOLUME_IDS]
    before = [i for i in writes if i < first][8:]  # after the test's own preload of the 8 slots
    assert len(before) == 8, "the 8 slots are written before the first setpoint"
    # the volumes are asked back before the first setpoint (install_backstop compares them and refuses
    # otherwise: tests/test_backstop.py; the command then says "sent and read back")
    assert [p for p in rx[8:first] if p.packet_id == PacketID.REQUEST and set(p.data) >= set(K.VOLUME_IDS)]
    boxes, cyls = _boxes_and_cylinders([rx[i] for i in before])
    assert len(boxes) == len(choice.boxes) and len(cyls) == len(choice.cylinders) and boxes + cyls
    for got, want in zip(sorted(boxes, key=lambda b: tuple(b.lo)), sorted(choice.boxes, key=lambda b: tuple(b.lo))):
        assert np.allclose(got.lo, want.lo, atol=1e-6) and np.allclose(got.hi, want.hi, atol=1e-6)
    for got, want in zip(sorted(cyls, key=lambda c: tuple(c.p1)), sorted(choice.cylinders, key=lambda c: tuple(c.p1))):
        assert np.allclose(got.p1, want.p1, atol=1e-6) and got.radius == pytest.approx(want.radius, abs=1e-6)
    assert [i for i in writes if i > first], "the old volumes are written back after"
    with Transport(url) as t:
        boxes, cyls = K.read_volumes(t)
    assert np.allclose(boxes[0].lo, SENTINEL.lo, atol=1e-6) and all(b.empty for b in boxes[1:])
    assert all(c.empty for c in cyls)


def _no_volumes_sent(emu):
    assert not [p for _, p in list(emu.received) if p.packet_id in K.VOLUME_IDS]
    assert [p for _, p in list(emu.received) if p.packet_id in SETPOINTS]  # and it moved


def _scene_file(path, scene_text, *boxes):
    text = scene_text + "".join(f'\n[[obstacles]]\nname = "{name}"\ntype = "box"\nposition = [{c[0]}, {c[1]}, {c[2]}]\n'
                                f"size = [{2 * h}, {2 * h}, {2 * h}]\n" for name, c, h in boxes)
    path.write_text(text)
    return path


def _tip(q):
    return K.arm_points(q)[-1]


# -- react ------------------------------------------------------------------------------------------

REACT_Q0, REACT_Q1 = D([float(v) for v in REACT_START]), D([float(v) for v in REACT_GOAL])


def _react(url, scene, rec, *extra):
    return main(["react", "--start", *REACT_START, "--goal", *REACT_GOAL, "--deg", "--scene", str(scene),
                 "--port", url, "--record", str(rec), "--tracking-tolerance", "10", *extra])


def _react_scene(tmp_path):
    """crossing_fish (a moving fish) with a static rock beside the way (the rock is covered, the fish not)."""
    rock = _tip(REACT_Q0 + D([-40.0, 0, 0, 0]))
    return _scene_file(tmp_path / "react.toml", (EXAMPLES / "crossing_fish.toml").read_text(), ("rock", rock, 0.02))


@pytest.mark.slow  # the default run's collision case below checks the install and the restore too
def test_react_installs_the_static_obstacles_before_the_first_tick_and_restores_after(robot, tmp_path, capsys):
    scene = _react_scene(tmp_path)
    with Emulator(initial_q=REACT_Q0) as emu:
        url = emu.start_pty()
        _preload(url)
        rc = _react(url, scene, tmp_path / "r.csv")
        out, err = capsys.readouterr()
        assert rc == 0, out + err
        static = Scene([o for o in Scene.from_toml(scene) if not o.moving])
        choice = choose_backstop(robot, static, [REACT_Q0, REACT_Q1], near=0.55)
        assert [v.covers for v in choice.volumes] == [("rock",)]
        _assert_installed_then_restored(emu, url, choice)
    assert "the moving obstacle(s) fish are NOT covered" in out
    assert "sent and read back from the arm" in out
    assert (tmp_path / "r.backstop.json").is_file()


def test_react_into_a_volume_its_filter_does_not_know_is_stopped_by_the_arm_and_says_the_flag(robot, tmp_path, capsys):
    scene = _react_scene(tmp_path)
    crate = _tip(REACT_Q0 + 0.5 * (REACT_Q1 - REACT_Q0))  # on the way; only the arm's controller is told
    arm_scene = _scene_file(tmp_path / "arm.toml", scene.read_text(), ("crate", crate, 0.03))
    with Emulator(initial_q=REACT_Q0) as emu:
        url = emu.start_pty()
        _preload(url)
        rc = _react(url, scene, tmp_path / "r.csv", "--backstop-scene", str(arm_scene))
        out, err = capsys.readouterr()
        q = emu.joint_positions()
        assert rc == 1, out + err
        assert "collision flag" in err and "the moving obstacle(s) fish are NOT covered" in out
        assert emu.model.blocked_steps > 0
        assert 5 < np.degrees(q[0] - REACT_Q0[0]) < np.degrees(REACT_Q1[0] - REACT_Q0[0]) - 5  # held on the way
        static = Scene([o for o in Scene.from_toml(arm_scene) if not o.moving])
        _assert_installed_then_restored(emu, url, choose_backstop(robot, static, [REACT_Q0, REACT_Q1], near=0.55))


@pytest.mark.slow
def test_react_without_the_backstop_says_so_and_sends_no_volume(tmp_path, capsys):
    with Emulator(initial_q=REACT_Q0) as emu:
        url = emu.start_pty()
        rc = _react(url, _react_scene(tmp_path), tmp_path / "r.csv", "--no-backstop")
        out, err = capsys.readouterr()
        assert rc == 0, out + err
        _no_volumes_sent(emu)
    assert "backstop: OFF (--no-backstop)" in out


# -- teleop -----------------------------------------------------------------------------------------

TELEOP_Q0 = D([float(v) for v in TELEOP_START])


def _teleop(url, scene, script, rec, *extra):
    return main(["teleop", "--scene", str(scene), "--start", *TELEOP_START, "--deg", "--script", str(script),
                 "--port", url, "--record", str(rec), "--tracking-tolerance", "10", *extra])


def test_teleop_driven_into_a_volume_its_filter_does_not_know_is_stopped_by_the_arm(robot, tmp_path, capsys):
    pts = K.arm_points(TELEOP_Q0)
    u = (pts[-1] - pts[-2]) / np.linalg.norm(pts[-1] - pts[-2])  # along the forearm, out of the jaws
    script = write_script(tmp_path / "pilot.csv", constant_session(0.03 * u, 2.0))
    arm_scene = _scene_file(tmp_path / "arm.toml", (EXAMPLES / "tank.toml").read_text(),
                            ("crate", pts[-1] + 0.04 * u, 0.01))  # 10 mm ahead of the tip with its 20 mm margin
    with Emulator(initial_q=TELEOP_Q0) as emu:
        url = emu.start_pty()
        _preload(url)
        rc = _teleop(url, EXAMPLES / "tank.toml", script, tmp_path / "r.csv", "--backstop-scene", str(arm_scene))
        err = capsys.readouterr().err
        assert rc == 1, err
        assert "collision flag" in err
        assert emu.model.blocked_steps > 0
        hazards = Scene([o for o in Scene.from_toml(arm_scene) if o.name != "dead_fish"])  # a [[fish]]: a target
        choice = choose_backstop(robot, hazards, [TELEOP_Q0], near=0.55)
        assert any("crate" in v.covers for v in choice.volumes)
        _assert_installed_then_restored(emu, url, choice)
        crate = next(v for v in choice.volumes if "crate" in v.covers)
        assert not crate.contains(K.arm_points(emu.joint_positions())).any()


def test_teleop_without_the_backstop_says_so_and_sends_no_volume(tmp_path, capsys):
    script = write_script(tmp_path / "pilot.csv", constant_session([0.01, 0.0, 0.0], 0.5))
    with Emulator(initial_q=TELEOP_Q0) as emu:
        url = emu.start_pty()
        rc = _teleop(url, EXAMPLES / "tank.toml", script, tmp_path / "r.csv", "--no-backstop")
        out, err = capsys.readouterr()
        assert rc == 0, out + err
        _no_volumes_sent(emu)
    assert "backstop: OFF (--no-backstop)" in out


def test_teleop_leaves_the_fish_it_may_close_on_uncovered(robot, capsys):
    import types as _t

    from alpha5_planner.commands._backstop import choose_reach

    args = _t.SimpleNamespace(no_backstop=False, backstop_scene=None, backstop_near=0.05, backstop_partial=False)
    choice = choose_reach(args, robot, Scene.from_toml(EXAMPLES / "tank.toml"), [TELEOP_Q0], targets=True)
    assert "dead_fish" not in {n for v in choice.volumes for n in v.covers} and "dead_fish" not in choice.near
    assert "dead_fish are targets the jaws may close on: NOT covered" in capsys.readouterr().out


# -- pick -------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pick_task(robot):
    from alpha5_planner.task import scene_fish
    from alpha5_planner.task.pick import PickOptions, pick

    scene = Scene.from_toml(EXAMPLES / "pick_pipes.toml")
    res = pick(robot, scene, scene_fish(scene)[0], scene.drop, options=PickOptions(start_jaws=0.022))
    assert res.success
    return res, scene


def _backstop_args(**kw):
    return types.SimpleNamespace(**{"no_backstop": False, "backstop_scene": None, "backstop_near": 0.05,
                                    "backstop_partial": False, **kw})


def _pick_emulator(res):
    emu = Emulator(initial_q=res.trajectory.q[0, :4])
    d = emu.model.devices[P.JAW_DEVICE_ID]
    d.position = d.target_position = 0.022 / P.MM
    return emu


def test_the_pick_task_leaves_the_picked_fish_out_and_covers_the_others(robot, pick_task):
    from alpha5_planner.commands._backstop import choose_pick
    from alpha5_planner.task.pick import Fish

    res, scene = pick_task
    neighbour = Fish(position=res.fish.position + np.array([0.0, 0.0, 0.07]), name="neighbour")  # above the picked one
    crowded = Scene(list(scene), name=scene.name, fish=(*scene.fish, {"name": "neighbour",
                    "position": neighbour.position.tolist(), "yaw": 0.0, "length": 0.12, "radius": 0.01}), drop=scene.drop)
    choice = choose_pick(_backstop_args(backstop_partial=True), robot, crowded, res, say=lambda *a: None)
    covered = {n for v in choice.volumes for n in v.covers}
    assert res.fish.name not in covered and res.fish.name not in choice.near
    assert "neighbour" in choice.near and ("neighbour" in covered or "neighbour" in choice.uncovered)
    assert {"floor", "feed_pipe"} <= covered


def test_the_pick_replay_is_stopped_by_the_arm_at_a_volume_on_its_way(robot, pick_task, tmp_path, capsys):
    from alpha5_planner.commands._backstop import backstop_starter, choose_pick
    from alpha5_planner.task.pick_replay import replay_task

    res, scene = pick_task
    first = next(k for k, p in enumerate(res.phases) if p.kind != "jaws")
    q_way = res.phases[first].path[:, :4]
    crate = _tip(q_way[0] + 0.3 * (q_way[-1] - q_way[0]))  # told only to the arm's controller
    arm_scene = _scene_file(tmp_path / "arm.toml", (EXAMPLES / "pick_pipes.toml").read_text(), ("crate", crate, 0.02))
    choice = choose_pick(_backstop_args(backstop_scene=str(arm_scene), backstop_partial=True), robot, scene, res,
                         say=print)
    assert any("crate" in v.covers for v in choice.volumes) and "smolt" not in choice.near
    with _pick_emulator(res) as emu:
        url = emu.start_pty()
        _preload(url)
        rc = replay_task(res, port=url, record=str(tmp_path / "p.csv"), scene=scene,
                         backstop=backstop_starter(choice, tmp_path / "p.csv"))
        err = capsys.readouterr().err
        assert rc == 1, err
        assert "collision flag" in err
        assert emu.model.blocked_steps > 0
        _assert_installed_then_restored(emu, url, choice)
    rec = (tmp_path / "p.csv").read_text().splitlines()
    assert len(rec) > 5  # every measured sample kept


@pytest.mark.slow
def test_pick_without_the_backstop_says_so_and_sends_no_volume(tmp_path, capsys):
    with Emulator(initial_q=D([5.0, 90.0, 125.0, 0.0])) as emu:
        d = emu.model.devices[P.JAW_DEVICE_ID]
        d.position = d.target_position = 0.022 / P.MM
        url = emu.start_pty()
        rc = main(["pick", "--scene", str(EXAMPLES / "pick_pipes.toml"), "--port", url, "--record", str(tmp_path / "p.csv"),
                   "--start-jaws", "0.022", "--no-backstop"])
        out, err = capsys.readouterr()
        assert rc == 0, out + err
        _no_volumes_sent(emu)
    assert "backstop: OFF (--no-backstop)" in out


@pytest.mark.slow
def test_pick_command_installs_its_choice_before_the_first_setpoint_and_restores_after(tmp_path, capsys):
    with Emulator(initial_q=D([5.0, 90.0, 125.0, 0.0])) as emu:
        d = emu.model.devices[P.JAW_DEVICE_ID]
        d.position = d.target_position = 0.022 / P.MM
        url = emu.start_pty()
        _preload(url)
        rc = main(["pick", "--scene", str(EXAMPLES / "pick_pipes.toml"), "--port", url, "--record", str(tmp_path / "p.csv"),
                   "--start-jaws", "0.022"])
        out, err = capsys.readouterr()
        assert rc == 0, out + err
        rx = [p for _, p in list(emu.received)]
        first = next(i for i, p in enumerate(rx) if p.packet_id in SETPOINTS)
        boxes, cyls = _boxes_and_cylinders([p for p in rx[:first] if p.packet_id in K.VOLUME_IDS][8:])  # after the preload
        assert len(boxes) + len(cyls) == 3  # floor, feed pipe, overflow pipe: the smolt left out
    assert "the fish 'smolt' being picked left out" in out and "sent and read back from the arm" in out
