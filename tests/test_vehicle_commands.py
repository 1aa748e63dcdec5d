"""``--vehicle`` on the commands that move the arm (issue 27): replay and react on the emulator over a
pty, the simulated vehicle sending MAVLink on a real local UDP socket.

What is looked at is what the emulated arm did (its joints, the packets it received) and, for the
reactive run, an independent Coal check of the recorded joints against the scene moved by where
the simulated vehicle truly was.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from alpha5_planner import params as P  # noqa: E402
from alpha5_planner.bridge.emulator import Emulator  # noqa: E402
from alpha5_planner.bridge.protocol import Mode, PacketID  # noqa: E402
from alpha5_planner.cli import main  # noqa: E402
from alpha5_planner.vehicle.mavlink import SimulatedVehicle  # noqa: E402
from alpha5_planner.vehicle.park import VEHICLE_REST_Q  # noqa: E402
from alpha5_planner.vehicle.tank import VehiclePose  # noqa: E402

PLANNED = VehiclePose(0.0, 0.0, 0.13, 0.0)
TANK = f"""name = "vtank"
[[obstacles]]
name = "floor"
type = "halfspace"
normal = [0.0, 0.0, 1.0]
offset = 0.0

[[obstacles]]
name = "post"
type = "cylinder"
position = [0.62, 0.25, 0.25]
radius = 0.03
length = 0.5

[vehicle]
pose = [{PLANNED.x}, {PLANNED.y}, {PLANNED.z}, {PLANNED.yaw}]
"""


class _Vehicle(SimulatedVehicle):
    """The simulated vehicle, remembering when (time.monotonic) it sent each message; its steady
    ``drift`` [m/s] starts ``drift_from`` seconds in (once the command is moving the arm)."""

    def __init__(self, *a, drift=(0.0, 0.0, 0.0), drift_from: float = 0.0, drift_for: float = float("inf"), **kw):
        super().__init__(*a, **kw)
        self.drift, self.drift_from, self.drift_for = np.asarray(drift, dtype=float), drift_from, drift_for
        self.sent_at: list[float] = []
        self.knocked_at: list[float] = []  # the messages that surely carry a jump

    def start(self, clock=None):
        self.t0 = time.monotonic()
        return super().start(clock)

    def drift_once_moving(self, emu) -> None:
        """Start the drift when the emulated arm receives its first setpoint (from a thread)."""
        import threading

        self.drift_from = float("inf")

        def watch():
            end = time.monotonic() + 60
            while time.monotonic() < end and not any(p.packet_id == PacketID.POSITION for _, p in list(emu.received)):
                time.sleep(0.005)
            self.drift_from = time.monotonic() - self.t0

        threading.Thread(target=watch, daemon=True).start()

    def true_pose(self, t: float) -> VehiclePose:
        return super().true_pose(t).moved(*(self.drift * min(max(0.0, t - self.drift_from), self.drift_for)))

    def tick(self, now: float) -> bool:
        knocked = bool(np.any(self._offset))
        sent = super().tick(now)
        if sent:
            self.sent_at.append(time.monotonic())
            if knocked:
                self.knocked_at.append(self.sent_at[-1])
        return sent


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def tank(tmp_path):
    p = tmp_path / "tank.toml"
    p.write_text(TANK)
    return p


@pytest.fixture
def sweep_csv(tmp_path):
    """3 s turning the base joint 50 deg from the vehicle's rest pose (clear of the tank and the vehicle)."""
    from alpha5_planner.trajectory import time_parameterize

    q0 = VEHICLE_REST_Q
    traj = time_parameterize([q0, q0 + np.radians([50.0, 0.0, 0.0, 0.0])], v_max=P.V_MAX * 0.25, a_max=P.A_MAX * 0.5)
    path = tmp_path / "sweep.csv"
    traj.to_csv(path)
    return path


def _replay(tmp_path, tank, csv, port, *extra):
    return ["replay", str(csv), "--port", port, "--record", str(tmp_path / "rec.csv"), "--scene", str(tank),
            "--no-plot", "--no-backstop", *extra]


def _hold_times(emu) -> tuple[float | None, set]:
    """(monotonic time of the first VELOCITY 0 hold, the devices' modes now)."""
    holds = [t for t, p in list(emu.received) if p.packet_id == PacketID.VELOCITY and p.floats()[0] == 0.0]
    modes = {emu.state(d).mode for d in P.DEVICE_IDS}
    return (emu._t0 + holds[0] if holds else None), modes


def _still(emu) -> float:
    a = np.array([emu.state(d).position for d in P.DEVICE_IDS[:4]])
    time.sleep(0.3)
    b = np.array([emu.state(d).position for d in P.DEVICE_IDS[:4]])
    return float(np.abs(b - a).max())


def test_the_vehicle_needs_a_tank_scene_with_a_vehicle_pose(tmp_path, sweep_csv, capsys):
    plain = tmp_path / "plain.toml"
    plain.write_text(TANK.split("[vehicle]")[0])
    argv = _replay(tmp_path, plain, sweep_csv, "loop://", "--vehicle", "udpin:127.0.0.1:0")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "refused" in err and "[vehicle]" in err
    assert main(["replay", str(sweep_csv), "--port", "loop://", "--record", str(tmp_path / "r.csv"), "--scene", str(tank_file(tmp_path)),
                 "--drift", "0.03", "5"]) == 2
    assert "--drift needs --vehicle" in capsys.readouterr().err


def tank_file(tmp_path):
    p = tmp_path / "t2.toml"
    p.write_text(TANK)
    return p


def test_replay_stops_when_the_vehicle_drifts_past_the_robustness(tmp_path, tank, sweep_csv, capsys):
    """4 cm/s of current against a 2 cm drift box: the replay is held half a second in, the emulated
    arm holds still in standby, exit 1 saying how far the base moved."""
    port = _free_udp_port()
    with Emulator(initial_q=VEHICLE_REST_Q) as emu, \
            _Vehicle(port, PLANNED, drift=(0.04, 0.0, 0.0), rate_hz=20) as sim:
        sim.start().drift_once_moving(emu)
        code = main(_replay(tmp_path, tank, sweep_csv, emu.start_pty(), "--vehicle", f"udpin:127.0.0.1:{port}",
                            "--drift", "0.02", "5"))
        t_hold, modes = _hold_times(emu)
        moved = _still(emu)
        sent = [p for _, p in list(emu.received) if p.packet_id == PacketID.POSITION]
    out, err = capsys.readouterr()
    assert code == 1, err
    assert "vehicle:" in out and "pose age limit" in out
    assert "beyond +-2 cm" in err and "hold still and then standby" in err, err
    assert t_hold is not None and modes == {Mode.STANDBY}
    assert moved < 1e-6
    assert len(sent) > 10  # it did move before the hold
    base = [p.floats()[0] for p in sent if p.device_id == P.DEVICE_IDS[0]]
    assert max(base) < VEHICLE_REST_Q[0] + np.radians(45)  # stopped well before the plan's end


@pytest.mark.parametrize("fault", ["stop", pytest.param("jump", marks=pytest.mark.slow)])  # 2.5 s each
def test_a_vehicle_stream_that_stops_or_jumps_holds_the_arm_within_a_tick_of_the_age_limit(tmp_path, tank, sweep_csv,
                                                                                          capsys, fault):
    """The age limit comes from the stream's rate (3 periods at 20 Hz: 150 ms): a stream that stops
    holds the arm between the limit and one tick (20 ms at 50 Hz) past it; a 5 cm knock holds it
    within a tick of the message that shows it."""
    import threading

    port = _free_udp_port()
    with Emulator(initial_q=VEHICLE_REST_Q) as emu, _Vehicle(port, PLANNED, rate_hz=20) as sim:
        sim.start()
        when = {}

        def fault_now():
            when["t"] = time.monotonic()
            sim.stop() if fault == "stop" else sim.jump(dx=0.05)

        timer = threading.Timer(2.0, fault_now)
        timer.start()
        try:
            code = main(_replay(tmp_path, tank, sweep_csv, emu.start_pty(), "--vehicle", f"udpin:127.0.0.1:{port}"))
        finally:
            timer.cancel()
        t_hold, modes = _hold_times(emu)
        moved = _still(emu)
        sent_at, knocked_at = list(sim.sent_at), list(sim.knocked_at)
    out, err = capsys.readouterr()
    assert code == 1, err
    limit = float(out.split("pose age limit ")[1].split(" ms")[0]) / 1000  # 3 periods of the measured rate
    assert 0.13 < limit < 0.17, out
    assert t_hold is not None and modes == {Mode.STANDBY} and moved < 1e-6
    tick = 1 / 50
    if fault == "stop":
        assert "old" in err, err
        last = max(t for t in sent_at if t < when["t"] + 0.01)
        assert limit - 0.005 < t_hold - last <= limit + tick + 0.015, (t_hold - last, limit)
    else:
        assert "beyond" in err, err
        first = knocked_at[0]
        assert 0 <= t_hold - first <= tick + 0.015, t_hold - first


@pytest.mark.slow  # a real-time run against a drifting vehicle: how near it gets depends on the host's load
def test_react_keeps_the_emulated_arm_clear_of_the_post_moved_by_the_vehicle(tmp_path, capsys):
    """The goal's forearm passes 15 mm from a post at the planned pose; the vehicle drifts 2.5 cm
    toward it once the arm moves, so the goal is in the post where the vehicle truly is. The
    reactive run re-expresses the post from each reported pose: every measured configuration is
    clear of the post (and the rest of the tank) where the vehicle truly was at that tick (an
    independent Coal check); a run that ignored the vehicle would have ended inside it."""
    from alpha5_planner.bridge.recording import load_recording
    from alpha5_planner.collision.model import CollisionModel
    from alpha5_planner.robot import load_robot
    from alpha5_planner.vehicle.tank import Tank
    from alpha5_planner.warmup import warm_up

    robot = load_robot()
    warm_up(robot)  # the kernels' first compilation is not the vehicle's business
    scene = tmp_path / "post.toml"
    scene.write_text(TANK.replace("position = [0.62, 0.25, 0.25]", "position = [0.678, 0.085, 0.25]"))
    tank = Tank.from_toml(scene)
    start, goal = np.radians([150.0, 90.0, 100.0, 0.0]), np.radians([185.0, 70.0, 100.0, 0.0])
    truly_at_end = tank.base_scene(PLANNED.moved(dy=0.025))
    assert CollisionModel(robot, truly_at_end).min_distance(goal) < -0.005  # the goal is in the moved post
    assert CollisionModel(robot, tank.base_scene(PLANNED)).min_distance(goal) > 0.005
    port = _free_udp_port()
    record = tmp_path / "react.csv"
    with Emulator(initial_q=start) as emu, \
            _Vehicle(port, PLANNED, drift=(0.0, 0.0125, 0.0), drift_for=2.0, rate_hz=20) as sim:
        sim.start().drift_once_moving(emu)
        code = main(["react", "--start", *map(str, np.degrees(start)), "--goal", *map(str, np.degrees(goal)),
                     "--deg", "--scene", str(scene), "--port", emu.start_pty(), "--record", str(record),
                     "--vehicle", f"udpin:127.0.0.1:{port}", "--timeout", "3", "--quiet"])
        first = min(t for t, p in list(emu.received) if p.packet_id == PacketID.POSITION) + emu._t0
        t0_sim = sim.t0
        truth = sim.true_pose
    err = capsys.readouterr().err
    # held or timed out short of the goal in the moved post; on a loaded host the tracking guard may
    # stop the run first (ticks late, the arm behind its setpoints): a stop on the safe side, never
    # another fault, and the clearance below must hold either way
    assert code in (3, 4) or (code == 1 and "tracking" in err), (code, err)
    rec = load_recording(record)
    assert len(rec) > 30  # ticks at up to 100 Hz for 3 s (fewer on a loaded machine)
    worst, post = float("inf"), float("inf")
    for t, q in zip(rec.t, rec.meas):
        d = CollisionModel(robot, tank.base_scene(truth(first + t - t0_sim))).distances(q)
        worst = min(worst, float(d.distance.min()))
        post = min(post, min(float(x) for x, p in zip(d.distance, d.pairs) if p.other_name == "post"))
    moved = truth(first + rec.t[-1] - t0_sim).offset_from(PLANNED)[0]
    if code in (3, 4):
        assert moved > 0.024  # the vehicle did drift the 2.5 cm during the run
    assert worst > 0.0 and 0.0 < post < 0.04, (worst, post)  # clear of the true post, and near it (26 mm measured)


@pytest.mark.slow  # the pick is planned first (~10-30 s)
def test_the_pick_replay_holds_every_device_when_the_vehicle_drifts_out(tmp_path, robot, capsys):
    """The pick's replay (task.pick_replay.replay_task, as alpha5 pick --emulator and alpha5 replay
    PICK.json call it) with a VehiclePlan: the vehicle drifts out of a 1 cm box once the arm moves;
    the replay stops (exit 1), every device in standby, the recording kept."""
    import functools

    from alpha5_planner.commands._vehicle import VehiclePlan, vehicle_link
    from alpha5_planner.scene import Scene
    from alpha5_planner.task import scene_fish
    from alpha5_planner.task.pick import pick
    from alpha5_planner.task.pick_replay import TaskRecording, replay_task
    from alpha5_planner.vehicle.tank import Drift, Tank

    scene = Scene.from_toml("examples/pick_pipes.toml")
    res = pick(robot, scene, scene_fish(scene)[0], scene.drop)
    assert res.success, res.reason
    port = _free_udp_port()
    plan = VehiclePlan(f"udpin:127.0.0.1:{port}", Tank(scene), PLANNED, Drift(0.01, 0.01, np.radians(2.0)), None)
    rec = tmp_path / "pick.csv"
    with _Vehicle(port, PLANNED, drift=(0.03, 0.0, 0.0), rate_hz=20) as sim:
        sim.start()
        sim.drift_from = 1.5
        status = replay_task(res, emulator=True, record=str(rec), jaws_at_start=0.0, scene=scene,
                             vehicle=functools.partial(vehicle_link, plan))
    assert status == 1
    err = capsys.readouterr().err
    assert "replay stopped: vehicle: the base is" in err and "beyond +-1 cm" in err and "standby" in err, err
    got = TaskRecording.read(rec)
    assert len(got.t) > 10 and got.t[-1] < res.trajectory.duration
