"""What the arm executes is what was checked: replays on the emulator over a real pty, judged by
what the emulated arm did.

Every test samples the emulator's joints every 2 ms while the replay runs and checks that motion
densely (2 mm of arm-point motion) with a fresh CollisionModel of the scene: the measured arm, not
the plan. The emulator runs in this process (so it can be sampled); the replay runs in-process
through ``alpha5 replay --port`` or, where it must be stopped or signalled, as its own process.
While a replay runs in its own process, this process's garbage collector is off (see
:func:`arm_not_frozen_by_our_gc`): the emulated arm is the one thing here that must keep time.
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import alpha5_planner
from alpha5_planner import params as P
from alpha5_planner.queries import load_queries, scenes_dir
from alpha5_planner.bridge.emulator import Emulator, Faults
from alpha5_planner.bridge.protocol import Mode, PacketID, encode_floats
from alpha5_planner.cli import main
from alpha5_planner.collision import CollisionModel
from alpha5_planner.execution import checker, scene_fingerprint
from alpha5_planner.planning import plan
from alpha5_planner.scene import Scene
from alpha5_planner.trajectory import Trajectory, time_parameterize

D = np.radians
TANK = scenes_dir() / "tank_corner.toml"
#: Tank queries whose plans, re-timed by toppra directly (not the collision-checked timing) and
#: streamed as before, touch the walls (found over the 70 tank queries, planner auto, seed 0).
TANK_QUERIES = ("tank_corner-021", "tank_corner-022", "tank_corner-043")
Q_HOME = D([270.0, 90.0, 125.0, 90.0])  # clear of the tank corner
Q_SELF = D([177.9, 162.6, 4.0, 47.1])  # the jaws inside the mounting tube


class Sampler:
    """The emulator's joints every ``period`` seconds, from a thread, until stopped."""

    def __init__(self, emu: Emulator, period: float = 0.002) -> None:
        self.emu, self.period = emu, period
        self.t: list[float] = []
        self.q: list[np.ndarray] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.t.append(time.monotonic())
            self.q.append(self.emu.joint_positions())
            time.sleep(self.period)

    def stop(self) -> np.ndarray:
        """The sampled joints (N, 4) [rad]; their sample times stay in ``self.t``."""
        self._stop.set()
        self._thread.join()
        return np.array(self.q)


def largest_measured_speed_ratio(t, q, window: float = 0.25) -> float:
    """Largest joint displacement of the measured arm over any stretch of at least ``window`` s,
    over what the rated speed allows in that stretch plus one 50 Hz tick.

    Measured on the sampler's own clock, over windows rather than single 2 ms samples, so that a
    host that starves the emulator's thread on a loaded machine (the emulator then catches up its
    motion in one step) is not taken for a jump; a setpoint jump of the kind issue 11 found
    (43-49 deg in one tick) is 5x over this bound.
    """
    t, q = np.asarray(t), np.asarray(q)
    worst, j = 0.0, 0
    for i in range(len(t)):
        while j < len(t) and t[j] - t[i] < window:
            j += 1
        if j == len(t):
            break
        worst = max(worst, float((np.abs(q[j] - q[i]) / (P.V_MAX * (t[j] - t[i] + 0.02))).max()))
    return worst


def measured_clearance(robot, scene, q) -> float:
    """Smallest distance over the measured motion, densified to 2 mm, by a fresh collision model."""
    pc = CollisionModel(robot, scene).check_path(np.asarray(q), resolution=0.002, margin=-math.inf, distances=True)
    return pc.min_distance


def write_plan(path: Path, waypoints, scene_file) -> Path:
    path.write_text(json.dumps({"status": "success", "success": True, "method": "hand", "path": np.asarray(waypoints).tolist(),
                                "iterations": 0, "time_s": 0.0, "scene": scene_fingerprint(scene_file)}))
    return path


@pytest.fixture(scope="module")
def tank():
    return Scene.from_toml(TANK)


@pytest.fixture(scope="module")
def tank_plans(robot, tank, tmp_path_factory):
    out = {}
    d = tmp_path_factory.mktemp("plans")
    qs = {q.id: q for q in load_queries(scenes=["tank_corner"])}
    for qid in TANK_QUERIES:
        r = plan(robot, tank, qs[qid].start, qs[qid].goal, method="auto", seed=0)
        assert r.success, (qid, r.message)
        out[qid] = write_plan(d / f"{qid}.json", r.path, TANK)
    return out


LAST_SAMPLE_TIMES = np.zeros(0)


@contextlib.contextmanager
def arm_not_frozen_by_our_gc():
    """This process's automatic garbage collection off while the emulated arm runs in it.

    The emulator runs here and the replay in its own process, so a pause of this process stops the
    arm and nothing else: it takes no setpoint until the pause ends, then the queued ones at once,
    and really trails them. Full (generation-2) collections of this process took 166, 257 and
    187 ms during one replay once the suite had grown its heap (measured with a gc callback over
    test_architecture..test_bridge_execution); with ``--lead 0`` the arm normally sits at the
    trailing edge of its tracking band (the reference one loop lag behind), and from a freeze of
    about 150 ms at the base's 26 deg/s it trails that edge by more than the 3 deg tolerance, which
    the guard rightly stops (see test_an_arm_that_takes_no_setpoint_for_a_while_is_stopped_by_the_guard).
    A real arm is never paused by the host's garbage collector; the replay process keeps its own
    collector (its pauses are host stalls, which the streamer's clock absorbs by design).
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def replay_on_emulator(robot, scene, args, q0, *, faults=None, prepare=None, baud=115200.0):
    """Run ``alpha5 replay ARGS --port PTY`` as its own process against an emulator at ``q0`` in this
    one (so the sampling does not compete with the replay for the interpreter); sample the emulator.

    Returns ``(exit code, sampled joints (N, 4), the emulator's received packets)``; the replay's
    stdout and stderr are printed (pytest's capsys sees them). The sample times of the last call
    are in ``LAST_SAMPLE_TIMES``.
    """
    global LAST_SAMPLE_TIMES
    with Emulator(initial_q=q0, faults=faults, baud=baud) as emu, arm_not_frozen_by_our_gc():
        path = emu.start_pty()
        if prepare is not None:
            prepare(emu)
        s = Sampler(emu)
        proc = replay_process([*args, "--port", path])
        try:
            out, err = proc.communicate(timeout=120)
            time.sleep(0.05)
        finally:
            if proc.poll() is None:
                proc.kill()
            q = s.stop()
            LAST_SAMPLE_TIMES = np.array(s.t)
        received = list(emu.received)
    sys.stdout.write(out)
    sys.stderr.write(err)
    return proc.returncode, q, received


def setpoints(received, device: int) -> tuple[np.ndarray, np.ndarray]:
    pts = [(t, p.floats()[0]) for t, p in received if p.device_id == device and p.packet_id == PacketID.POSITION]
    a = np.array(pts).reshape(-1, 2)
    return a[:, 0], a[:, 1]


def max_setpoint_speed_ratio(received) -> float:
    """Largest |step| between consecutive POSITION setpoints of a joint, over its rated speed x the period."""
    worst = 0.0
    for j, d in enumerate(P.DEVICE_IDS):
        _, x = setpoints(received, d)
        if len(x) > 1:
            worst = max(worst, float(np.abs(np.diff(x)).max() / (P.V_MAX[j] / 50.0)))
    return worst


# -- the tank queries and the hand-edited plans --------------------------------------------------

@pytest.mark.parametrize("qid", TANK_QUERIES)
def test_tank_plans_replayed_in_their_scene_never_touch_it(robot, tank, tank_plans, qid, tmp_path, capsys):
    plan_file = tank_plans[qid]
    q0 = np.array(json.loads(plan_file.read_text())["path"][0])
    rc, q, received = replay_on_emulator(robot, tank, [plan_file, "--scene", TANK, "--record", tmp_path / "r.csv"], q0)
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "setpoints at 50 Hz, lead 0.1 s, in tank_corner: checked" in out.out
    clearance = measured_clearance(robot, tank, q)
    ratio = max_setpoint_speed_ratio(received)
    with capsys.disabled():  # the numbers, seen with -s
        print(f"\n{qid}: measured clearance {clearance * 1000:.1f} mm over {len(q)} samples; largest setpoint "
              f"step {100 * ratio:.0f} % of the rated speed x period")
    assert clearance > 0.0, f"{qid}: the measured arm came {clearance * 1000:.1f} mm"
    assert ratio <= 1.0 + 1e-3


def test_a_plan_is_refused_without_its_scene_or_in_another(robot, tank_plans, tmp_path, capsys):
    plan_file = tank_plans[TANK_QUERIES[0]]
    for extra, why in (([], "give it with --scene"), (["--scene", scenes_dir() / "clutter.toml"], "is not the scene")):
        rc = main(["replay", str(plan_file), "--emulator", "--record", str(tmp_path / "r.csv"), *map(str, extra)])
        err = capsys.readouterr().err
        assert rc == 2 and "refused, nothing was sent" in err and why in err
    assert not (tmp_path / "r.csv").exists()


def test_hand_edited_plan_into_the_wall_is_refused_before_a_byte(robot, tank, tmp_path, capsys):
    bad = write_plan(tmp_path / "wall.json", [Q_HOME, D([180.0, 90.0, 125.0, 90.0])], TANK)
    rc, q, received = replay_on_emulator(robot, tank, [bad, "--scene", TANK, "--record", tmp_path / "r.csv"], Q_HOME)
    err = capsys.readouterr().err
    # refused by the collision-checked timing (planning.timed_trajectory) or by the setpoint check
    assert rc == 2 and re.search(r"the arm would touch obstacle 'wall_\w': jaw_\w+ - wall_\w at -?\d+\.\d mm|"
                                 r"jaw_\w+ touches wall_\w \(obstacle, -?\d+\.\d mm\)", err), err
    assert received == []  # not a packet: refused before the port was opened
    assert np.allclose(q, Q_HOME)


def test_hand_edited_plan_into_the_arm_itself_is_refused(robot, tmp_path, capsys):
    start = Q_SELF + D([0, 0, 40, 0])
    bad = write_plan(tmp_path / "self.json", [start, Q_SELF], None)
    rc, q, received = replay_on_emulator(robot, None, [bad, "--record", tmp_path / "r.csv"], start)
    err = capsys.readouterr().err
    assert rc == 2 and ("the arm would touch the arm itself: mount_tube - jaw_" in err
                        or re.search(r"mount_tube touches jaw_\w+ \(self", err)), err
    assert received == [] and np.allclose(q, start)


def test_record_onto_the_input_is_refused_and_the_plan_kept(tank_plans, tmp_path, capsys):
    plan_file = tmp_path / "p.json"
    plan_file.write_text(tank_plans[TANK_QUERIES[0]].read_text())
    before = plan_file.read_bytes()
    rc = main(["replay", str(plan_file), "--emulator", "--scene", str(TANK), "--record", str(plan_file)])
    assert rc == 2 and "would be overwritten" in capsys.readouterr().err
    assert plan_file.read_bytes() == before


# -- rate and lead ----------------------------------------------------------------------------------

@pytest.mark.parametrize("opt, value, allowed", [("--rate", 1, "[10, 60] Hz"), ("--rate", 0.5, "[10, 60] Hz"),
                                                 ("--rate", 1e-9, "[10, 60] Hz"), ("--rate", 500, "[10, 60] Hz"),
                                                 ("--lead", 1.0, "[0, 0.3] s"), ("--lead", -0.1, "[0, 0.3] s")])
def test_rate_and_lead_out_of_range_are_refused_with_the_range(tank_plans, tmp_path, capsys, opt, value, allowed):
    rc = main(["replay", str(tank_plans[TANK_QUERIES[0]]), "--emulator", "--scene", str(TANK),
               "--record", str(tmp_path / "r.csv"), opt, str(value)])
    err = capsys.readouterr().err
    assert rc == 2 and allowed in err and "nothing was sent" in err


@pytest.mark.parametrize("opt, value", [("--rate", 10), ("--rate", 60), ("--lead", 0.0), ("--lead", 0.3)])
def test_rate_and_lead_extremes_are_refused_by_the_check_or_stay_clear(robot, tank, tank_plans, tmp_path, capsys,
                                                                     opt, value):
    plan_file = tank_plans[TANK_QUERIES[1]]
    q0 = np.array(json.loads(plan_file.read_text())["path"][0])
    rc, q, received = replay_on_emulator(
        robot, tank, [plan_file, "--scene", TANK, "--record", tmp_path / "r.csv", opt, value], q0)
    err = capsys.readouterr().err
    if rc == 2:  # refused by the check of the exact setpoints: before any byte
        assert "refused" in err and received == [], err
    else:  # with no lead too: the arm lags one loop time constant, inside its tracking band
        assert rc == 0, err
        assert measured_clearance(robot, tank, q) > 0.0


# -- trajectory files -------------------------------------------------------------------------------

def test_two_samples_at_one_pose_with_velocities_are_refused(tmp_path, capsys):
    qd = np.zeros((2, 4))
    qd[:, 0] = 0.3
    f = tmp_path / "two.csv"
    Trajectory(t=[0.0, 60.0], q=np.vstack([Q_HOME, Q_HOME]), qd=qd).to_csv(f)
    rc = main(["replay", str(f), "--emulator", "--record", str(tmp_path / "r.csv"), "--no-scene-check"])
    err = capsys.readouterr().err
    assert rc == 2 and "swings" in err and "'base'" in err


def test_a_two_sample_file_through_the_wall_is_refused(robot, tank, tank_plans, tmp_path, capsys):
    # what `alpha5 plan --trajectory-out --rate 1e-9` wrote: the start and the goal, and the
    # streamer's curve between them is the straight joint line (through the wall here)
    f = tmp_path / "coarse.csv"
    q = np.vstack([Q_HOME, D([120.0, 90.0, 125.0, 90.0])])
    Trajectory(t=[0.0, 8.0], q=q, qd=np.zeros((2, 4))).to_csv(f)
    rc, _, received = replay_on_emulator(robot, tank, [f, "--scene", TANK, "--record", tmp_path / "r.csv"], Q_HOME)
    assert rc == 2 and "the arm would touch obstacle" in capsys.readouterr().err
    assert received == []


def test_a_file_starting_at_negative_time_starts_at_its_first_sample(robot, tmp_path, capsys):
    traj = time_parameterize([Q_HOME, Q_HOME + D([20, 0, 0, 0])], v_max=P.V_MAX * 0.8)
    f = tmp_path / "neg.csv"
    Trajectory(t=traj.t - 10.0, q=traj.q, qd=traj.qd).sample(50).to_csv(f)
    rc, q, received = replay_on_emulator(robot, None, [f, "--no-scene-check", "--record", tmp_path / "r.csv"], Q_HOME)
    assert rc == 0, capsys.readouterr().err
    _, base = setpoints(received, P.DEVICE_IDS[0])
    assert abs(base[0] - Q_HOME[0]) < P.V_MAX[0] / 50  # no jump into the file's t = 0
    assert max_setpoint_speed_ratio(received) <= 1.0 + 1e-3
    assert largest_measured_speed_ratio(LAST_SAMPLE_TIMES, q) <= 1.0  # the measured arm: no jump either


# -- host stalls, signals, two hosts ------------------------------------------------------------

def replay_process(args) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(alpha5_planner.__file__).resolve().parent.parent)
    return subprocess.Popen([sys.executable, "-m", "alpha5_planner", "replay", *map(str, args), "--no-plot"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def wait_for_setpoints(emu: Emulator, n: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sum(p.packet_id == PacketID.POSITION for _, p in list(emu.received)) >= n:
            return
        time.sleep(0.01)
    raise AssertionError("the replay did not start streaming")


def test_a_stalled_host_pauses_the_trajectory_instead_of_jumping(robot, tank, tank_plans, tmp_path):
    plan_file = tank_plans[TANK_QUERIES[2]]
    q0 = np.array(json.loads(plan_file.read_text())["path"][0])
    with Emulator(initial_q=q0) as emu, arm_not_frozen_by_our_gc():
        port = emu.start_pty()
        s = Sampler(emu)
        proc = replay_process([plan_file, "--scene", TANK, "--port", port, "--record", tmp_path / "r.csv"])
        try:
            wait_for_setpoints(emu, 4 * 40)  # 0.8 s of streaming
            proc.send_signal(signal.SIGSTOP)  # the host stalls (Ctrl-Z) ...
            time.sleep(1.5)
            proc.send_signal(signal.SIGCONT)  # ... for 1.5 s
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
            q = s.stop()
        received = list(emu.received)
    assert proc.returncode == 0, err
    assert re.search(r"\d+ late ticks paused the trajectory 1\.\d\d s", out), out
    # the largest setpoint step is one period of checked motion, never the missed ticks at once
    assert max_setpoint_speed_ratio(received) <= 1.0 + 1e-3
    clearance = measured_clearance(robot, tank, q)
    print(f"stall: measured clearance {clearance * 1000:.1f} mm; largest setpoint step "
          f"{100 * max_setpoint_speed_ratio(received):.0f} % of the rated speed x period")
    assert clearance > 0.0
    # and the arm held still during the stall (it had reached its last setpoint)
    t_b, base = setpoints(received, P.DEVICE_IDS[0])
    gap = int(np.argmax(np.diff(t_b)))
    assert np.diff(t_b)[gap] > 1.4


def stop_commands(received, after: float):
    hold = {p.device_id for t, p in received if t > after and p.packet_id == PacketID.VELOCITY and p.floats() == (0.0,)}
    standby = {p.device_id for t, p in received if t > after and p.packet_id == PacketID.MODE and p.data == bytes((Mode.STANDBY,))}
    return hold, standby


def long_csv(path: Path) -> Path:
    time_parameterize([Q_HOME, Q_HOME + D([60.0, 10.0, -10.0, 60.0])], v_max=P.V_MAX * 0.8).to_csv(path)
    return path


def test_a_double_sigterm_still_ends_in_standby_and_says_so(tmp_path):
    traj = long_csv(tmp_path / "t.csv")
    with Emulator(initial_q=Q_HOME) as emu:
        port = emu.start_pty()
        proc = replay_process([traj, "--no-scene-check", "--port", port, "--record", tmp_path / "r.csv"])
        try:
            wait_for_setpoints(emu, 4 * 25)
            t_sig = time.monotonic() - emu._t0
            proc.send_signal(signal.SIGTERM)
            time.sleep(0.003)
            proc.send_signal(signal.SIGTERM)  # a second one while the stop goes out
            out, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
        time.sleep(0.1)
        received = list(emu.received)
        modes = {d: emu.state(d).mode for d in P.DEVICE_IDS}
    assert proc.returncode == 143, err  # 128 + SIGTERM
    assert "interrupted (SIGTERM); the arm was commanded to hold still and then standby" in err
    assert "Traceback" not in err
    hold, standby = stop_commands(received, t_sig - 0.05)
    assert hold == standby == {*P.DEVICE_IDS, P.JAW_DEVICE_ID}  # the jaws too (issue 29)
    assert set(modes.values()) == {Mode.STANDBY}


def test_a_second_host_on_the_same_port_is_refused(robot, tmp_path, capsys):
    traj = long_csv(tmp_path / "t.csv")
    with Emulator(initial_q=Q_HOME) as emu:
        port = emu.start_pty()
        proc = replay_process([traj, "--no-scene-check", "--port", port, "--record", tmp_path / "a.csv"])
        try:
            wait_for_setpoints(emu, 4 * 10)
            n_before = len(emu.received)
            rc = main(["replay", str(traj), "--no-scene-check", "--port", port, "--record", str(tmp_path / "b.csv"),
                       "--no-plot", "--approach", "--yes"])
            err = capsys.readouterr().err
            out, err_a = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert rc == 1 and "is in use by another program" in err and "no setpoint had been sent" in err
    assert proc.returncode == 0, err_a  # the first host went on undisturbed
    assert n_before > 0


# -- feedback ------------------------------------------------------------------------------------------

def corrupt_base_after(emu: Emulator, after: float, value):
    """From ``after`` seconds past the first setpoint on, the base answers POSITION ``value(true)``."""
    model = emu.model
    original = model._answer

    def answer(d, rid):
        p = original(d, rid)
        first = emu._first_setpoint
        if (p is not None and rid == PacketID.POSITION and d.device_id == P.DEVICE_IDS[0] and first is not None
                and time.monotonic() - first >= after):
            from alpha5_planner.bridge.protocol import Packet

            return Packet(d.device_id, rid, encode_floats(value(d.position)))
        return p

    model._answer = answer


@pytest.mark.parametrize("what, value", [("nan", lambda x: float("nan")), ("401 deg", lambda x: math.radians(401.0)),
                                         ("138 deg off", lambda x: x + math.radians(138.0) if x < 3 else x - math.radians(138.0))])
def test_implausible_feedback_stops_the_run_in_standby(robot, tmp_path, capsys, what, value):
    traj = long_csv(tmp_path / "t.csv")
    rec = tmp_path / "r.csv"
    rc, q, received = replay_on_emulator(robot, None, [traj, "--no-scene-check", "--record", rec], Q_HOME,
                                         prepare=lambda emu: corrupt_base_after(emu, 0.8, value))
    err = capsys.readouterr().err
    assert rc == 1, err
    assert ("implausible" in err) or ("no position feedback" in err), err
    assert "hold still and then standby" in err
    t_first = min(t for t, p in received if p.packet_id == PacketID.POSITION)
    hold, standby = stop_commands(received, t_first + 0.8)
    assert hold == standby == {*P.DEVICE_IDS, P.JAW_DEVICE_ID}  # the jaws too (issue 29)
    # nothing commanded from the bad readings: the setpoints went on smoothly up to the stop
    assert max_setpoint_speed_ratio(received) <= 1.0 + 1e-3
    assert largest_measured_speed_ratio(LAST_SAMPLE_TIMES, q) <= 1.0  # the measured arm: no jump either
    lines = rec.read_text().splitlines()
    assert len(lines) > 30 and all("nan" not in line for line in lines[1:])  # recording kept, bad readings not in it


def test_stale_feedback_is_refused_before_a_setpoint(robot, tmp_path, capsys):
    # 200 ms reply latency: every answer would be taken for the answer to a request 10 ticks later
    traj = long_csv(tmp_path / "t.csv")
    rc, q, received = replay_on_emulator(robot, None, [traj, "--no-scene-check", "--record", tmp_path / "r.csv"],
                                         Q_HOME, faults=Faults(latency=0.2))
    err = capsys.readouterr().err
    assert rc == 1, err
    assert re.search(r"answers a position request after 2\d\d ms \(at most 80 ms\).*stale", err), err
    assert not [p for _, p in received if p.packet_id in (PacketID.POSITION, PacketID.VELOCITY)]
    assert np.allclose(q, Q_HOME)


def test_the_tracking_guard_stops_an_arm_that_falls_behind(robot, tmp_path):
    from alpha5_planner.bridge.recording import CsvRecorder, load_recording
    from alpha5_planner.bridge.safety import SafetyGuard
    from alpha5_planner.bridge.streamer import StreamConfig, stream
    from alpha5_planner.bridge.transport import Transport
    from alpha5_planner.exceptions import TrackingLostError

    traj = time_parameterize([Q_HOME, Q_HOME + D([0.0, 40.0, 0.0, 0.0])], v_max=P.V_MAX * 0.9)
    with Emulator(initial_q=Q_HOME) as emu:
        port = emu.start_pty()
        emu.model.devices[P.DEVICE_IDS[1]].v_max = 0.15  # the shoulder is slower than the model says
        with Transport(port) as tr, CsvRecorder(tmp_path / "r.csv") as rec:
            guard = SafetyGuard(tr)
            with pytest.raises(TrackingLostError) as e:
                stream(tr, traj, config=StreamConfig(), recorder=rec, guard=guard, check=checker(robot, None))
        time.sleep(0.05)
        modes = {d: emu.state(d).mode for d in P.DEVICE_IDS}
    msg = str(e.value)
    assert "joint 'shoulder'" in msg and "allowed 3.00 deg for 3 ticks" in msg
    err = float(re.search(r"is (\d+\.\d+) deg outside", msg).group(1))
    assert 3.0 < err < 6.0  # stopped soon after the bound was passed
    assert guard.stopped and set(modes.values()) == {Mode.STANDBY}
    assert len(load_recording(tmp_path / "r.csv")) > 5  # the recording is kept


@pytest.mark.parametrize("freeze", [0.0, 0.3])
def test_an_arm_that_takes_no_setpoint_for_a_while_is_stopped_by_the_guard(robot, freeze):
    # --lead 0: the arm sits at the trailing edge of its band (the reference one loop lag behind)
    # and keeps inside it; an arm that takes no setpoint for 0.3 s (the emulator's thread held, as a
    # long garbage collection of its process does) trails that edge by several degrees: stopped
    from alpha5_planner.bridge.safety import SafetyGuard
    from alpha5_planner.bridge.streamer import StreamConfig, stream
    from alpha5_planner.bridge.transport import Transport
    from alpha5_planner.exceptions import TrackingLostError

    traj = time_parameterize([Q_HOME, Q_HOME + D([-60.0, 0.0, 0.0, 0.0])], v_max=P.V_MAX * 0.9)
    cfg = StreamConfig(lead=0.0)
    with Emulator(initial_q=Q_HOME) as emu:
        port = emu.start_pty()

        def hold_the_arm():
            wait_for_setpoints(emu, 4 * 40)  # 0.8 s in: cruising at 27 deg/s
            with emu._lock:  # the emulator's thread takes no byte and answers nothing meanwhile
                time.sleep(freeze)

        holder = threading.Thread(target=hold_the_arm, daemon=True)
        holder.start()
        with Transport(port) as tr:
            guard = SafetyGuard(tr)
            if freeze == 0.0:
                r = stream(tr, traj, config=cfg, guard=guard, check=checker(robot, None))
            else:
                with pytest.raises(TrackingLostError) as e:
                    stream(tr, traj, config=cfg, guard=guard, check=checker(robot, None))
        holder.join()
        time.sleep(0.05)
        modes = {d: emu.state(d).mode for d in P.DEVICE_IDS}
    if freeze == 0.0:
        print(f"largest tracking error {np.degrees(r.max_tracking_error):.2f} deg")
        assert r.settled and r.max_tracking_error < cfg.tracking_tolerance / 2, np.degrees(r.max_tracking_error)
        assert not guard.stopped
    else:
        msg = str(e.value)
        assert "joint 'base'" in msg and "allowed 3.00 deg for 3 ticks" in msg, msg
        t_stop = float(re.search(r"schedule t = (\d+\.\d+) s", msg).group(1))
        assert 0.8 < t_stop < traj.duration - 0.5, msg  # after the freeze began, long before the goal
        assert guard.stopped and set(modes.values()) == {Mode.STANDBY}


# -- the property: random successful plans in every benchmark scene ------------------------------

def _random_plans(robot, n_per_scene: int, seed: int):
    rng = np.random.default_rng(seed)
    for name in ("free", "clutter", "tank_corner"):
        scene_file = scenes_dir() / f"{name}.toml"
        scene = Scene.from_toml(scene_file)
        qs = load_queries(scenes=[name])
        found = 0
        for i in rng.permutation(len(qs)):
            r = plan(robot, scene, qs[i].start, qs[i].goal, method="auto", seed=int(rng.integers(1 << 31)))
            if r.success:
                yield qs[i].id, scene_file, scene, r.path
                found += 1
                if found == n_per_scene:
                    break


def _property(robot, tmp_path, capsys, n_per_scene, seed):
    worst = []
    for qid, scene_file, scene, path in _random_plans(robot, n_per_scene, seed):
        f = write_plan(tmp_path / f"{qid}.json", path, scene_file)
        rc, q, _ = replay_on_emulator(robot, scene, [f, "--scene", scene_file, "--record", tmp_path / f"{qid}.csv"], path[0])
        err = capsys.readouterr().err
        # replayed, or refused by the check before any byte, or stopped by the feedback watchdog (a
        # starved emulator thread on a loaded machine): the measured arm must be clear in every case
        assert rc == 0 or (rc == 2 and "refused" in err) or (rc == 1 and "no position feedback" in err), (qid, err)
        if rc in (0, 1):
            c = measured_clearance(robot, scene, q)
            with capsys.disabled():
                print(f"\n{qid}: measured clearance {c * 1000:.1f} mm")
            worst.append(c)
            assert c > 0.0, f"{qid}: the measured arm came to {c * 1000:.1f} mm"
    assert worst  # at least some were streamed


def test_random_plans_replayed_in_their_scene_keep_the_measured_arm_clear(robot, tmp_path, capsys):
    _property(robot, tmp_path, capsys, n_per_scene=1, seed=11)


@pytest.mark.slow
def test_many_random_plans_replayed_in_their_scene_keep_the_measured_arm_clear(robot, tmp_path, capsys):
    _property(robot, tmp_path, capsys, n_per_scene=8, seed=12)


# --- one read of the arm at connect; its own limits judged by the check of the exact setpoints ----


def configure_over_the_line(url: str, *packets) -> None:
    """Set the arm up as the maker's tools would: packets over the line, then hang up."""
    from alpha5_planner.bridge.transport import Transport

    with Transport(url, timeout=0.1) as tr:
        tr.send(*packets)
        time.sleep(0.1)


def _free_plan(path: Path, *points) -> Path:
    path.write_text(json.dumps({"status": "success", "success": True, "method": "hand", "scene": None,
                                "path": [list(map(float, p)) for p in points]}))
    return path


@pytest.mark.parametrize("what", ["position", "velocity"])
def test_the_arms_own_limits_narrowed_over_the_protocol_refuse_the_replay_with_requests_only(robot, tmp_path, capsys,
                                                                                              what):
    from alpha5_planner.bridge.protocol import PacketReader, limits_packet
    from alpha5_planner.bridge.streamer import StreamConfig, prepare
    from alpha5_planner.commands.replay import load_trajectory

    goal = Q_HOME + D([-30.0, 40.0, 0.0, 0.0])  # base 270 -> 240, shoulder 90 -> 130 deg
    plan_file = _free_plan(tmp_path / "plan.json", Q_HOME, goal)
    rec = tmp_path / "rec.csv"
    if what == "position":  # shoulder (device 0x04) to [0, 115] deg
        packet, joint = limits_packet(0x04, PacketID.POSITION_LIMITS, math.radians(115.0), 0.0), 1
    else:  # base (device 0x05) to 0.1 rad/s
        packet, joint = limits_packet(0x05, PacketID.VELOCITY_LIMITS, 0.1, -0.1), 0
    with Emulator(initial_q=Q_HOME) as emu:
        url = emu.start_pty()
        configure_over_the_line(url, packet)
        n_config = len(emu.raw_received)
        rc = main(["replay", str(plan_file), "--port", url, "--record", str(rec), "--no-plot"])
        time.sleep(0.05)
        raw = bytes(emu.raw_received[n_config:])
        q_end = emu.joint_positions()
    err = capsys.readouterr().err
    assert rc == 2, err
    after = PacketReader().feed(raw)  # decoded independently of the emulator's own reader
    assert after and {p.packet_id for p in after} == {PacketID.REQUEST}, {p.packet_id for p in after}
    assert np.allclose(q_end, Q_HOME, atol=1e-9)
    assert not rec.exists()
    # one read, one refusal path: the check of the exact setpoints, naming joint, limit and first time
    assert err.count("alpha5 replay: refused") == 1 and "no setpoint was sent" in err, err
    # the first breaking tick, from the same schedule built independently of the arm's limits
    traj = load_trajectory(plan_file, robot=robot)
    schedule, _ = prepare(traj, Q_HOME, checker(robot, None), config=StreamConfig())
    if what == "position":
        k = int(np.argmax(schedule.q[:, 1] > math.radians(115.0) + 1e-6))
        assert (f"setpoint of joint 'shoulder' at t = {schedule.t[k]:.3f} s" in err
                and "above the arm's own (POSITION_LIMITS) upper limit 115.00 deg" in err), err
    else:
        steps = np.abs(np.diff(np.vstack([Q_HOME, schedule.q]), axis=0))[:, 0] * 50.0
        k = int(np.argmax(steps > 0.1 * (1 + 1e-3)))
        when = "from the measured start to the first setpoint" if k == 0 else f"at t = {schedule.t[k]:.3f} s"
        assert (f"joint 'base' setpoint step {when} is " in err
                and "over the arm's own (VELOCITY_LIMITS) speed limit 5.7 deg/s" in err), err


def test_a_slow_half_duplex_bus_pauses_the_trajectory_and_reaches_the_goal(robot, tmp_path, capsys):
    # 19200 baud: a tick's 108 bytes (4 setpoints, 4 requests, 4 answers) take 56 ms of a 20 ms period
    goal = Q_HOME + D([-30.0, 20.0, -20.0, 30.0])
    plan_file = _free_plan(tmp_path / "plan.json", Q_HOME, goal)
    rc, q, received = replay_on_emulator(robot, None, [plan_file, "--record", tmp_path / "rec.csv", "--half-duplex"],
                                         Q_HOME, baud=19200)
    out, err = capsys.readouterr()
    assert rc == 0, out + err
    m = re.search(r"(\d+) late ticks paused the trajectory ([\d.]+) s", out)
    assert m and int(m.group(1)) > 10 and float(m.group(2)) > 0.3, out  # the trajectory's clock paused
    # no skipping ahead: every setpoint one period of the schedule from the last, within the rated speed
    assert max_setpoint_speed_ratio(received) <= 1.0
    n = [len(setpoints(received, d)[1]) for d in P.DEVICE_IDS]
    assert min(n) == max(n) and min(n) >= 80  # all of the schedule's ticks, none skipped
    # what the arm did: it ended at the goal, and never moved faster than rated
    assert np.abs(q[-1] - goal).max() <= math.radians(0.1)
    assert np.all(np.abs(np.diff(q, axis=0)) <= P.V_MAX * 0.05 + 1e-9)  # 2 ms samples, allowing sampler jitter


def add_latency_after(emu: Emulator, after: float, latency: float, when: list) -> None:
    """``after`` seconds past the first setpoint, every answer starts leaving ``latency`` late."""
    def run():
        deadline = time.monotonic() + 60.0
        while emu._first_setpoint is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if emu._first_setpoint is None:
            return
        time.sleep(max(0.0, emu._first_setpoint + after - time.monotonic()))
        emu.set_latency(latency)
        when.append(time.monotonic() - emu._t0)  # on the emulator's clock (its received log)

    threading.Thread(target=run, daemon=True).start()


@pytest.mark.parametrize("latency", [0.2, 0.15])
def test_reply_latency_growing_mid_run_is_stale_tick_by_tick_and_stops_the_run(robot, tmp_path, capsys, latency):
    # latency added 0.8 s into the stream. 200 ms = 10 periods: each answer lands in the window of
    # the request 10 ticks later and passes for its answer (the dangerous case): measured tick by
    # tick as stale, the run stops in standby well before the feedback watchdog (0.5 s without a
    # believed answer) would. 150 ms: the answers land between the windows; stale or missing, the
    # run stops either way within the watchdog's time.
    traj = long_csv(tmp_path / "t.csv")
    rec = tmp_path / "r.csv"
    when: list = []
    rc, q, received = replay_on_emulator(robot, None, [traj, "--no-scene-check", "--record", rec], Q_HOME,
                                         prepare=lambda emu: add_latency_after(emu, 0.8, latency, when))
    err = capsys.readouterr().err
    assert rc == 1, err
    assert when, "the latency was never added"
    stale = re.search(r"implausible position answers in a row .*stale: the answer is \d+ ms old, it answers an "
                      r"earlier tick's request \(at most \d+ ms", err)
    if latency == 0.2:
        assert stale, err
    else:
        assert stale or "no position feedback" in err, err
    assert "hold still and then standby" in err
    hold, standby = stop_commands(received, when[0])
    assert hold == standby == {*P.DEVICE_IDS, P.JAW_DEVICE_ID}  # the jaws too (issue 29)
    t_stop = min(t for t, p in received if t > when[0] and p.packet_id == PacketID.MODE)
    assert t_stop - when[0] < (0.5 if latency == 0.2 else 0.5 + 0.1)  # the staleness stopped it, not the watchdog
    assert max_setpoint_speed_ratio(received) <= 1.0 + 1e-3
    lines = rec.read_text().splitlines()
    assert len(lines) > 30  # recording kept


def test_without_added_latency_no_answer_is_stale(robot, tmp_path, capsys):
    # the same run without the latency: complete, nothing stale (the bound is not so tight that a
    # normal stream trips it)
    traj = long_csv(tmp_path / "t.csv")
    rc, q, received = replay_on_emulator(robot, None, [traj, "--no-scene-check", "--record", tmp_path / "r.csv"], Q_HOME)
    out = capsys.readouterr().out
    assert rc == 0, out
    m = re.search(r"streamed (\d+) ticks.*\((\d+) implausible, (\d+) stale; oldest answer (\d+) ms, stale beyond (\d+) ms\)",
                  out)
    # no stop; a host stall under load stamps the answers that came meanwhile late, which can make a
    # few look old (a tick's arrival stamps are upper bounds of the answers' ages): never 5 in a row
    assert m and int(m.group(3)) <= 0.15 * int(m.group(1)), out
