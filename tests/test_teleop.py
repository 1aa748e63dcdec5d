"""Teleoperation (``alpha5 teleop``, reactive/teleop.py): the pilot's command through the safety filter.

Every run is on the emulator's arm dynamics (``SimulatedArm``) on the simulated clock, and what is
asserted is what the emulated arm did: its recorded joints, checked by a fresh collision model
(Coal's full distance query at densified samples), its devices' velocities. The full 60-s pilot
sessions are behind ``-m slow``; the default runs are 2-3 s each.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge.arm import SimulatedArm
from alpha5_planner.collision import CollisionModel
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.reactive.loop import SimClock
from alpha5_planner.reactive.pilot import (
    TANK_RUNS,
    ScriptedPilot,
    WaypointPilot,
    constant_session,
    load_script,
    write_script,
)
from alpha5_planner.reactive.teleop import (
    FILTER_BUFFER,
    PilotInput,
    TeleopController,
    TeleopError,
    TeleopOptions,
    dls,
    run_teleop,
    setpoint_lead,
    simulate_teleop,
)
from alpha5_planner.robot import load_robot
from alpha5_planner.scene import Scene

from independent import dense_samples

EXAMPLES = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def open_robot():
    return load_robot(jaw_opening=P.JAW_MAX)


@pytest.fixture(scope="module")
def tank():
    return Scene.from_toml(EXAMPLES / "tank.toml")


def measured_clearance(robot, scene, qs, resolution=0.001):
    """Smallest distance of every pair that can move (not the mounting tube's fixed pairs with the
    scene) along the recorded joints, densified; a fresh model of the scene without its fish."""
    s = scene.copy()
    for f in scene.fish:
        if f.name in s:
            s.remove(f.name)
    cm = CollisionModel(robot, s, self_collision=True)
    movable = np.array([not (p.arm_joint == 0 and p.kind == "obstacle") for p in cm.pairs])
    worst, pair = math.inf, None
    for q in dense_samples(qs, resolution):
        d = np.where(movable, cm.distances(q).distance, np.inf)
        i = int(np.argmin(d))
        if d[i] < worst:
            worst, pair = float(d[i]), cm.pairs[i]
    return worst, pair


def _straight_at(robot, tank, name, seconds):
    q0, u, target = TANK_RUNS[name]
    u = np.asarray(u) / np.linalg.norm(u)
    o = TeleopOptions()
    res = simulate_teleop(robot, tank, np.radians(q0), ScriptedPilot(constant_session(o.max_tip_speed * u, seconds)), o)
    worst, pair = measured_clearance(robot, tank, res.log.q)
    return res, worst, pair, target, o


@pytest.mark.parametrize("name", sorted(TANK_RUNS))
def test_full_speed_at_the_tank_keeps_the_margin_on_the_emulated_arm(open_robot, tank, name):
    # long enough to get there at full speed (the base's run first slides past the mounting tube)
    res, worst, pair, target, o = _straight_at(open_robot, tank, name, 3.0 if name == "base" else 2.0)
    assert worst >= o.margin, f"{name}: {pair.arm_name}-{pair.other_name} came to {worst * 1000:.2f} mm"
    # the arm did drive at it: the filter, on a pair with the target, is what stopped it
    bound = [b for b in res.bindings if "|" in b and target in b.split("|")]
    assert bound, f"{name}: the target {target} never bound the command: {res.bindings}"
    assert min(d for b, d in zip(res.log.binding, res.log.binding_distance) if b in bound) < o.margin + 0.005


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TANK_RUNS))
def test_sixty_seconds_at_full_speed_at_the_tank(open_robot, tank, name):
    res, worst, pair, _, o = _straight_at(open_robot, tank, name, 60.0)
    assert res.duration >= 60.0 - 1e-9
    assert worst >= o.margin, f"{name}: {pair.arm_name}-{pair.other_name} came to {worst * 1000:.2f} mm"


@pytest.mark.parametrize("v", [(0.03, 0.0, 0.0), (0.0, 0.0, 0.03)])
def test_free_space_leaves_the_command_unchanged(open_robot, tank, v):
    """Nothing within the filter's influence: what is sent is the command (1 %), and the emulated
    arm's jaw tip moves at the commanded velocity (1 %) once the acceleration ramp is over."""
    q0 = np.radians((175.0, 120.0, 40.0, 165.0))
    v = np.array(v)
    o = TeleopOptions()
    res = simulate_teleop(open_robot, tank, q0, ScriptedPilot(constant_session(v, 1.5)), o)
    log = res.log
    assert set(res.bindings) <= {"", "acceleration", "no input"}, res.bindings
    free = np.array([b == "" for b in log.binding])
    assert free.sum() > 0.8 * len(free)
    err = np.linalg.norm(log.qd[free] - log.qd_cmd[free], axis=1) / np.linalg.norm(log.qd_cmd[free], axis=1)
    assert err.max() <= 0.01
    assert np.allclose(log.tip_cmd[free], v, atol=1e-12)
    assert np.abs(np.linalg.norm(log.tip_sent[free] - v, axis=1)).max() <= 0.01 * np.linalg.norm(v)
    kin = Kinematics(open_robot)
    tips = np.array([kin.update(q).frame_position("jaw_tip") for q in log.q])
    vel = np.diff(tips, axis=0) / np.diff(log.t)[:, None]
    steady = (log.t[1:] > 0.6) & (log.t[1:] < 1.45)
    rel = np.linalg.norm(vel[steady] - v, axis=1) / np.linalg.norm(v)
    assert rel.max() <= 0.01, f"the arm's tip velocity is {rel.max() * 100:.2f} % off the command"
    # outside the influence distance: margin + buffer + horizon * speed (and a few mm for the links' own speeds)
    assert np.nanmin(log.nearest_distance) > o.margin + FILTER_BUFFER + o.horizon * np.linalg.norm(v) + 0.003


def _run_with(robot, scene, q0, pilot, options=None, progress=None, duration=None):
    clock = SimClock()
    arm = SimulatedArm(q0, clock)
    ctrl = TeleopController(robot, scene, options)
    res = run_teleop(ctrl, arm, clock, pilot, progress=progress, duration=duration)
    return res, arm, clock


def test_releasing_the_deadman_stops_the_arm_within_one_tick(open_robot, tank):
    q0 = np.radians((175.0, 120.0, 80.0, 165.0))
    rows = constant_session([0.04, 0.0, 0.0], 1.0)
    rows += [PilotInput("tip", np.array([0.04, 0.0, 0.0]), 0.0, 0, False, 1.0 + k / 10) for k in range(1, 11)]
    speeds = {}

    def watch(t, tick):
        speeds[round(t, 6)] = max(abs(arm_ref[0].model.devices[d].velocity) for d in P.DEVICE_IDS)

    arm_ref = []
    clock = SimClock()
    arm = SimulatedArm(q0, clock)
    arm_ref.append(arm)
    ctrl = TeleopController(open_robot, tank)
    res = run_teleop(ctrl, arm, clock, ScriptedPilot(rows), progress=watch)
    log = res.log
    k = int(np.searchsorted(log.t, 1.1 - 1e-9))  # the first tick that reads the released deadman
    assert not log.hold[k - 1] and log.hold[k] and log.binding[k] == "deadman"
    assert np.all(log.qd[k:] == 0.0) and np.all(log.hold[k:])
    assert speeds[round(log.t[k - 1], 6)] > 0.05  # it was moving
    # the arm decelerates at its own limit (10 x the rated speed per second): still within 0.1 s
    later = [s for t, s in speeds.items() if t >= log.t[k] + 0.1]
    assert later and max(later) < 1e-6
    moved = np.abs(log.q[-1] - log.q[k]).max()
    assert moved < 0.01


def test_no_input_for_the_timeout_holds_and_fresh_input_resumes(open_robot, tank):
    q0 = np.radians((175.0, 120.0, 80.0, 165.0))
    rows = constant_session([0.03, 0.0, 0.0], 0.5) + constant_session([0.03, 0.0, 0.0], 0.5, t0=1.5)
    res, _, _ = _run_with(open_robot, tank, q0, ScriptedPilot(rows))
    log = res.log
    gap = (log.t > 0.5 + 0.5 + 1e-9) & (log.t < 1.5)
    assert np.all(log.hold[gap]) and {log.binding[i] for i in np.flatnonzero(gap)} == {"input timeout"}
    assert not np.any(log.hold[(log.t > 1.6) & (log.t < 1.9)])


def test_a_host_stall_stops_the_arm_at_its_last_setpoint(open_robot, tank):
    """The Alpha 5 documents no command watchdog: the stop on a host stall is the POSITION setpoint
    q + lead qd, where the arm's own position loop brings it to rest (at most lead |qd| on)."""
    q0 = np.radians((175.0, 120.0, 80.0, 165.0))
    seen = {}

    def stall(t, tick):
        if "q" not in seen and t >= 1.0:
            arm = box[0]
            seen["q"], seen["qd"] = arm.read(), tick.qd.copy()
            box[1].sleep_until(box[1].now() + 2.0)  # the host is frozen for 2 s
            seen["after"] = arm.read()
            seen["v"] = max(abs(arm.model.devices[d].velocity) for d in P.DEVICE_IDS)

    box = []
    clock = SimClock()
    arm = SimulatedArm(q0, clock)
    box += [arm, clock]
    run_teleop(TeleopController(open_robot, tank), arm, clock, ScriptedPilot(constant_session([0.04, 0, 0], 1.5)),
               progress=stall)
    lead = TeleopOptions().lead
    assert np.abs(seen["qd"]).max() > 0.05
    assert seen["v"] < 1e-6
    lead = setpoint_lead(lead, TeleopOptions().period)
    assert np.all(np.abs(seen["after"] - seen["q"]) <= lead * np.abs(seen["qd"]) + 1e-4)


def test_damped_least_squares_is_continuous_through_the_singularity(open_robot):
    """The elbow stretched out (the tip at full reach) is singular for a tip velocity along the
    arm: the joint command stays bounded and changes smoothly across it."""
    kin = Kinematics(open_robot)
    ctrl_v = np.array([0.0, 0.0, 0.1])
    out, lams = [], []
    for elbow in np.radians(np.linspace(60.0, 120.0, 241)):
        q = np.array([math.pi, math.radians(120.0), elbow, 1.0])
        J = kin.update(q).frame_jacobian("jaw_tip")[:3, :3]
        x, lam = dls(J, ctrl_v, 0.02, 0.04)
        out.append(x)
        lams.append(lam)
    out = np.array(out)
    assert max(lams) > 0  # it did pass near the singularity
    assert np.abs(out).max() < 10.0
    assert np.abs(np.diff(out, axis=0)).max() < 0.2


def test_camera_frame_rotates_the_command(open_robot, tank):
    q0 = np.radians((175.0, 120.0, 80.0, 165.0))
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # camera yawed 90 deg
    rows = constant_session([0.0, -0.03, 0.0], 0.5)
    res, _, _ = _run_with(open_robot, tank, q0, ScriptedPilot(rows, frame=R))
    assert np.allclose(res.log.tip_cmd[1:-1], [0.03, 0.0, 0.0])


@pytest.mark.slow
def test_a_pick_by_hand_keeps_the_fish_clear_of_the_scene(open_robot):
    """Approach the fish, close the jaws, lift, carry to the basket, open: the carried fish
    (payload) never touches the scene, measured on the emulated arm's joints."""
    from alpha5_planner.collision.payload import PayloadCollisionModel

    scene = Scene.from_toml(EXAMPLES / "pick_pipes.toml")
    kin = Kinematics(open_robot)
    q_grasp = np.radians([341.4, 194.1, 24.8, 92.1])  # a grasp of the smolt (pick's goal resolution)
    tip_g = kin.update(q_grasp).frame_position("jaw_tip")
    q0 = np.radians((300.0, 160.0, 60.0, 92.1))
    basket = kin.update(q0).frame_position("jaw_tip")
    up = np.array([0.0, 0.0, 0.06])
    legs = [dict(tip=tip_g + up, wrist=q_grasp[3], jaws=1), dict(tip=tip_g, wrist=q_grasp[3]), dict(jaws=-1, dwell=1.0),
            dict(tip=tip_g + 2 * up), dict(tip=basket), dict(jaws=1, dwell=1.0)]
    o = TeleopOptions(margin=0.004, self_margin=0.004, rate_hz=50.0)  # picking off the floor: a 4 mm margin
    clock = SimClock()
    arm = SimulatedArm(q0, clock)
    jaws = arm.model.devices[P.JAW_DEVICE_ID]
    jaws.position = jaws.target_position = P.JAW_MAX / P.MM  # the jaws start open
    ctrl = TeleopController(open_robot, scene, o)
    pilot = WaypointPilot(open_robot, arm.read, legs)
    payloads = []
    grasp = ctrl.grasp

    def spy(name, q):
        grasp(name, q)
        payloads.append(ctrl.payload)

    ctrl.grasp = spy
    res = run_teleop(ctrl, arm, clock, pilot, duration=60.0)
    assert [leg for leg, _, _ in pilot.done] == list(range(len(legs))), pilot.done
    carried = np.flatnonzero([c == "smolt" for c in res.log.carrying])
    assert len(carried) > 100 and len(payloads) == 1
    hazards = scene.copy()
    cm = PayloadCollisionModel(open_robot, hazards, payloads[0], self_collision=True)
    fish_pairs = np.array([p.arm_name == "payload:smolt" for p in cm.pairs])
    worst = min(float(cm.distances(q).distance[fish_pairs].min())
                for q in dense_samples(res.log.q[carried[0]: carried[-1] + 1], 0.001))
    assert worst > 0.0, f"the fish touched the scene ({worst * 1000:.2f} mm)"
    assert np.linalg.norm(kin.update(res.log.q[carried[-1]]).frame_position("jaw_tip") - basket) < 0.005
    # the jaws (3 mm/s) closed for a second (to 19 mm: the emulator has no fish to stop them at 20),
    # held there through the carry, and opened again to let go
    assert arm.model.devices[P.JAW_DEVICE_ID].position * P.MM > P.JAW_MAX - 0.0005


# -- the command file --------------------------------------------------------------------------


def test_command_files_csv_and_json_lines_round_trip(tmp_path):
    rows = constant_session([0.01, 0.02, -0.03], 0.3, wrist=0.2, jaws=-1)
    rows.append(PilotInput("joint", np.array([0.1, 0.0, -0.1, 0.2]), 0.0, 1, False, 0.4))
    back = load_script(write_script(tmp_path / "s.csv", rows))
    assert [(r.mode, r.jaws, r.deadman, r.stamp, r.wrist) for r in back] == \
        [(r.mode, r.jaws, r.deadman, round(r.stamp, 6), r.wrist) for r in rows]
    assert all(np.allclose(a.v, b.v) for a, b in zip(back, rows))
    jl = tmp_path / "s.jsonl"
    jl.write_text("\n".join(json.dumps(d) for d in (
        {"t": 0, "mode": "tip", "v": [0.01, 0, 0], "jaws": "open", "deadman": 1},
        {"t": 0.5, "mode": "joint", "qd": [0, 0.1, 0, 0], "deadman": 0})) + "\n")
    got = load_script(jl)
    assert got[0].jaws == 1 and got[1].mode == "joint" and not got[1].deadman and got[1].v[1] == 0.1


@pytest.mark.parametrize("text, needle", [
    ("t,mode,v1,v2,v3,v4,jaws,deadman\n0,fly,0,0,0,0,-,1\n", "mode 'fly'"),
    ("t,mode,v1,v2,v3,v4,jaws,deadman\n0,tip,0,0,0,0,grab,1\n", "jaws 'grab'"),
    ("t,mode,v1,v2,v3,v4,jaws,deadman\n1,tip,0,0,0,0,-,1\n0.5,tip,0,0,0,0,-,1\n", "go back"),
    ("t,mode,vx,vy\n0,tip,0,0\n", "header must be"),
    ("t,mode,v1,v2,v3,v4,jaws,deadman\n0,tip,x,0,0,0,-,1\n", "must be numbers"),
    ('{"t": 0, "mode": "joint", "qd": [0, 0]}\n', "4 joint rates"),
])
def test_bad_command_files_say_what_and_where(tmp_path, text, needle):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(TeleopError, match=needle):
        load_script(p)


def test_bad_options_are_refused():
    with pytest.raises(TeleopError, match="input_timeout"):
        TeleopOptions(input_timeout=0)
    with pytest.raises(TeleopError, match="tip' or 'joint"):
        PilotInput("cartesian")


# -- alpha5 teleop -----------------------------------------------------------------------------


def _alpha5(capsys, *args):
    """``alpha5 ARGS`` in this process (the subprocess start-up would cost seconds per call):
    ``(exit status, stdout, stderr)``."""
    from alpha5_planner.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_simulated_session_records_every_tick(tmp_path, capsys):
    import csv

    script = write_script(tmp_path / "s.csv", constant_session([0.0, -0.1, 0.0], 1.5))
    rec = tmp_path / "rec.csv"
    q0 = [str(v) for v in TANK_RUNS["wall"][0]]
    code, out, err = _alpha5(capsys, "teleop", "--scene", str(EXAMPLES / "tank.toml"), "--start", *q0, "--deg",
                             "--script", str(script), "--simulate", "--record", str(rec))
    assert code == 0, err
    assert "closest approach" in out and "jaw_fixed|wall_y" in out
    rows = list(csv.DictReader(open(tmp_path / "rec.ticks.csv")))
    assert len(rows) == 151
    assert any(row["binding"] == "jaw_fixed|wall_y" for row in rows)
    held = [row for row in rows if row["hold"] == "1"]
    assert [row["binding"] for row in held] == ["no input"]  # the end of the session
    body = [ln for ln in rec.read_text().splitlines() if not ln.startswith("#")]
    assert len(body) == 152 and "# closest: " in rec.read_text()


@pytest.mark.slow
def test_cli_through_the_emulator_on_a_pty(tmp_path):
    """The serial bridge in real time (a subprocess, as a user runs it): the emulator's arm moved as
    the pilot asked (its recorded joints). Slow: the connect checks and the kernels' warm-up."""
    import csv
    import subprocess
    import sys

    script = write_script(tmp_path / "s.csv", constant_session([0.03, 0.0, 0.0], 1.0))
    rec = tmp_path / "rec.csv"
    r = subprocess.run([sys.executable, "-m", "alpha5_planner", "teleop", "--scene", str(EXAMPLES / "tank.toml"),
                        "--start", "175", "120", "40", "165", "--deg", "--script", str(script), "--emulator",
                        "--record", str(rec)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = [row for row in csv.DictReader(ln for ln in open(rec) if not ln.startswith("#"))]
    q = np.array([[float(row[f"meas_{n}"]) for n in P.JOINT_NAMES] for row in rows])
    kin = Kinematics(load_robot(jaw_opening=P.JAW_MAX))
    moved = kin.update(q[-1]).frame_position("jaw_tip") - kin.update(q[0]).frame_position("jaw_tip")
    # along +x as asked (how far depends on how many ticks this machine fitted into the second:
    # the acceleration box counts one period per tick)
    assert 0.003 < moved[0] < 0.035 and abs(moved[1]) < 0.2 * moved[0] and abs(moved[2]) < 0.2 * moved[0]


@pytest.mark.parametrize("args, needle", [
    (["--start", "0", "0", "0"], "expected 4 joint values"),
    (["--start", "175", "120", "40", "165", "--rate", "0"], "rate_hz"),
    (["--start", "175", "120", "40", "165", "--camera", "0", "0", "nan"], "camera"),
    (["--start", "1", "1", "1", "1"], "in collision"),
])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, needle):
    script = write_script(tmp_path / "s.csv", constant_session([0.03, 0.0, 0.0], 0.2))
    code, _, err = _alpha5(capsys, "teleop", "--scene", str(EXAMPLES / "tank.toml"), "--deg", "--script", str(script),
                           "--simulate", "--record", str(tmp_path / "rec.csv"), *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert not (tmp_path / "rec.csv").exists()


def test_cli_gamepad_without_evdev_says_the_pip_command(tmp_path, capsys):
    import importlib.util

    if importlib.util.find_spec("evdev") is not None:
        pytest.skip("evdev is installed here")
    code, _, err = _alpha5(capsys, "teleop", "--scene", str(EXAMPLES / "tank.toml"), "--start", "175", "120", "40",
                           "165", "--deg", "--gamepad", "--simulate", "--record", str(tmp_path / "rec.csv"))
    assert code == 2 and "pip install evdev" in err


def test_a_setpoint_into_the_margin_is_never_sent(open_robot, tank, tmp_path):
    """The setpoint check is the filter's backstop (exact distances at the setpoint): a controller
    whose filter lets the pilot's command through unchanged drives at the wall until its setpoint
    would enter the margin; that setpoint is refused, the arm stopped, the recording kept.
    (The feed pipe's run: the unfiltered wish at the wall runs into the shoulder's limit first.)"""
    from dataclasses import replace as dc_replace

    from alpha5_planner.exceptions import ExecutionError

    class NoFilter(TeleopController):
        def step(self, t, q, inp):
            tick = super().step(t, q, inp)
            return tick if tick.hold else dc_replace(tick, qd=tick.qd_cmd)

    q0, u, _ = TANK_RUNS["feed_pipe"]
    clock = SimClock()
    arm = SimulatedArm(np.radians(q0), clock)
    rec = tmp_path / "rec.csv"
    with pytest.raises(ExecutionError, match="feed_pipe.*was not sent"):
        run_teleop(NoFilter(open_robot, tank), arm, clock, ScriptedPilot(constant_session(0.1 * np.array(u), 3.0)),
                   record=rec)
    assert max(abs(arm.model.devices[d].target_velocity) for d in P.DEVICE_IDS) == 0.0  # held (VELOCITY 0)
    clock.sleep_until(clock.now() + 1.0)
    worst, pair = measured_clearance(open_robot, tank, [arm.read()])
    assert worst >= TeleopOptions().margin - 0.001, f"{pair.arm_name}-{pair.other_name} {worst * 1000:.2f} mm"
    assert "# message: ExecutionError" in rec.read_text()


def test_a_fixed_pair_inside_the_margin_does_not_stop_the_arm(open_robot):
    """An obstacle 5 mm from the mounting tube (which no joint moves): the pilot still drives."""
    scene = Scene.from_toml(EXAMPLES / "tank.toml")
    from alpha5_planner.scene import Obstacle

    scene.add(Obstacle.sphere("buoy", (-0.075, 0.0, -0.045), 0.02))  # just below the tube's middle
    cm = CollisionModel(open_robot, scene)
    tube = [i for i, p in enumerate(cm.pairs) if p.arm_name == "mount_tube" and p.other_name == "buoy"]
    q0 = np.radians((175.0, 120.0, 40.0, 165.0))
    d = cm.distances(q0).distance[tube][0]
    assert 0.0 < d < 0.01
    res = simulate_teleop(open_robot, scene, q0, ScriptedPilot(constant_session([0.03, 0.0, 0.0], 0.6)))
    assert not res.log.hold[:-1].any() and np.abs(res.log.qd[10:-1]).max() > 0.01


def test_the_viewer_draws_the_nearest_pair_coloured_by_distance(open_robot, tank):
    """Each tick's nearest pair (its witness points) in meshcat, coloured: red at the wall."""
    from alpha5_planner.viewer import Viewer
    from alpha5_planner.viewer.tree import NEAREST

    v = Viewer(open_robot, tank, server=False)
    o = TeleopOptions()
    influence = o.margin + o.horizon * o.max_tip_speed
    colours = []

    def show(t, tick):
        colours.append(v.show_nearest(*tick.nearest_points, tick.nearest_distance, margin=o.margin, influence=influence,
                                      label=tick.nearest))

    q0, u, _ = TANK_RUNS["wall"]
    res = simulate_teleop(open_robot, tank, np.radians(q0), ScriptedPilot(constant_session(0.1 * np.array(u), 2.0)), o,
                          progress=show)
    seg = v.objects[f"{NEAREST}/segment"]
    assert len(seg.params["points"]) == 2
    assert colours[0] != 0xD62728 and colours[-1] == 0xD62728  # clear at the start, at the margin at the end
    assert seg.color == 0xD62728 and seg.params["pair"] == res.log.nearest[-1]
    assert seg.params["distance"] == pytest.approx(res.log.nearest_distance[-1])


def test_the_keyboard_pilot_on_a_pseudo_terminal():
    """Keys typed into a real pty: a held key moves the tip, letting go is the deadman, x ends."""
    import os
    import pty

    from alpha5_planner.reactive.pilot import KEY_HOLD, KeyboardPilot

    master, slave = pty.openpty()
    try:
        with KeyboardPilot(speed=0.05, fd=slave) as kb:
            assert not kb(0.0).deadman
            os.write(master, b"w")
            inp = kb(1.0)
            assert inp.deadman and inp.mode == "tip" and np.allclose(inp.v, [0.05, 0.0, 0.0])
            os.write(master, b"rc")
            inp = kb(1.1)
            assert np.allclose(inp.v, [0.05, 0.0, 0.05]) and inp.jaws == -1
            inp = kb(1.1 + KEY_HOLD + 0.01)  # every key let go
            assert not inp.deadman and np.allclose(inp.v, 0.0) and inp.jaws == 0
            os.write(master, b"x")
            assert kb(3.0).end
    finally:
        os.close(master)
        os.close(slave)


def test_the_keyboard_pilot_needs_a_terminal(tmp_path):
    from alpha5_planner.reactive.pilot import KeyboardPilot

    with open(tmp_path / "f", "w") as f, pytest.raises(TeleopError, match="needs a terminal"):
        KeyboardPilot(fd=f.fileno())


def test_ctrl_c_stops_the_arm_and_keeps_the_recording(open_robot, tank, tmp_path):
    from alpha5_planner.bridge.protocol import Mode

    q0 = np.radians((175.0, 120.0, 40.0, 165.0))
    session = ScriptedPilot(constant_session([0.03, 0.0, 0.0], 2.0))

    def pilot(t):
        if t >= 0.5:
            raise KeyboardInterrupt  # what the command's SIGINT / SIGTERM handler raises
        return session(t)

    clock = SimClock()
    arm = SimulatedArm(q0, clock)
    rec = tmp_path / "rec.csv"
    res = run_teleop(TeleopController(open_robot, tank), arm, clock, pilot, record=rec)
    assert res.interrupted and res.ticks == 50
    assert all(arm.model.devices[d].mode == Mode.STANDBY for d in P.DEVICE_IDS)
    text = rec.read_text()
    assert "# status: interrupted" in text and len([ln for ln in text.splitlines() if not ln.startswith("#")]) == 51


def test_a_per_tick_guard_sees_every_reading_and_setpoint_and_can_stop_the_run(open_robot, tank, tmp_path):
    """The hook of the guarded execution path's per-tick guard: shown each reading and what was
    sent (None: a hold); its exception stops the arm and keeps the recording."""
    from alpha5_planner.bridge.protocol import Mode
    from alpha5_planner.exceptions import TrackingLostError

    class Guard:
        def __init__(self):
            self.readings, self.sent = [], []

        def measured(self, q, *, fresh=True):
            self.readings.append(np.array(q))
            if len(self.readings) == 80:
                raise TrackingLostError("tracking: the guard saw enough")

        def commanded(self, setpoint, q):
            self.sent.append(None if setpoint is None else np.array(setpoint))

    g = Guard()
    q0 = np.radians((175.0, 120.0, 40.0, 165.0))
    clock = SimClock()
    arm = SimulatedArm(q0, clock)
    rows = constant_session([0.03, 0.0, 0.0], 0.5) + [PilotInput("tip", np.zeros(3), 0.0, 0, False, 0.5 + k / 10)
                                                      for k in range(1, 11)]
    rec = tmp_path / "rec.csv"
    with pytest.raises(TrackingLostError):
        run_teleop(TeleopController(open_robot, tank), arm, clock, ScriptedPilot(rows), record=rec, tick_guard=g)
    assert len(g.readings) == 80 and len(g.sent) == 79
    assert all(s is not None for s in g.sent[:60]) and all(s is None for s in g.sent[60:])  # deadman off from 0.6 s
    assert all(arm.model.devices[d].mode == Mode.STANDBY for d in P.DEVICE_IDS)
    assert "# message: TrackingLostError" in rec.read_text()


def test_joint_mode_stops_at_the_joint_limit(open_robot, tank):
    """Joint velocities asked straight at the wrist's lower limit: the filter's limit damper brings
    the emulated wrist to rest inside its travel, and says so."""
    q0 = np.radians((175.0, 120.0, 40.0, 10.0))
    rows = constant_session([0.0, 0.0, 0.0, -0.8], 1.5, mode="joint")
    res = simulate_teleop(open_robot, tank, q0, ScriptedPilot(rows))
    wrist = res.log.q[:, 3]
    assert wrist.min() >= open_robot.q_min[3] and wrist[-1] < math.radians(1.0)
    assert "joint limit" in res.bindings
    assert np.allclose(res.log.q[:, :3], q0[:3], atol=1e-9)  # the other joints were not asked to move


def test_the_filter_s_metric_gives_the_nearest_command_in_that_metric():
    """safety_filter(..., metric=W) against a general solver on seeded random problems: the same
    constrained minimum of (qd - qd_des)^T W (qd - qd_des), and the identity metric is the plain
    filter (for a wish inside the speed box: the plain one is nearest the wish clipped into it)."""
    from scipy.optimize import minimize

    from alpha5_planner.reactive.safety_filter import Constraints, safety_filter

    rng = np.random.default_rng(26)
    active = 0
    for _ in range(20):
        G = rng.normal(size=(3, P.NQ))
        h = rng.uniform(-0.5, 0.2, size=3)
        lo, hi = -np.ones(P.NQ), np.ones(P.NQ)
        c = Constraints(G, h, np.arange(3), np.full(3, 0.1), lo, hi, lo * 10, hi * 10)
        A = rng.normal(size=(3, P.NQ))
        W = A.T @ A + 1e-2 * np.eye(P.NQ)
        want = rng.uniform(-1.5, 1.5, size=P.NQ)
        fr = safety_filter(want, c, metric=W)
        if fr.hold:
            continue
        ref = minimize(lambda x: (x - want) @ W @ (x - want), np.zeros(P.NQ), method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda x: G @ x - h}], bounds=list(zip(lo, hi)),
                       options={"ftol": 1e-12, "maxiter": 500})
        assert ref.success
        cost = lambda x: float((x - want) @ W @ (x - want))  # noqa: E731
        assert np.all(G @ fr.qd - h >= -1e-7) and np.all(np.abs(fr.qd) <= 1 + 1e-9)
        assert cost(fr.qd) <= cost(ref.x) + 1e-6
        active += bool(np.min(G @ fr.qd - h) < 1e-6)
        inside = np.clip(want, lo, hi)  # the plain filter is nearest the wish clipped into the speed box
        np.testing.assert_allclose(safety_filter(inside, c, metric=np.eye(P.NQ)).qd, safety_filter(inside, c).qd,
                                   atol=1e-7)
    assert active >= 15  # most problems have a clearance row binding
