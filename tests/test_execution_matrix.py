"""Issue 29: every command that moves the arm (replay, pick, react) against every fault, on the
real emulator over a real pty or TCP socket, judged on what the emulator received and did.

Faults: the arm's own limits narrowed over the protocol; the port held by another process (pty and
TCP); SIGINT / SIGTERM / SIGHUP to a process started without a terminal (a new session, stdin from
/dev/null, SIGINT inherited ignored as a script's background job has it); feedback biased by
1.9 deg (below the start tolerance); frozen feedback; 200 ms late feedback; obstacle poses that
stop updating (react); the emulator killed mid-run. Each case asserts the exit status, what the
command said, that the arm was held (the last commands every device got, the jaws included, were
hold (VELOCITY 0) then STANDBY, and its joints are still) and that no setpoint reached the arm
but those that were checked (replay, pick: the exact checked schedules; react: inside the arm's
own limits, each a lead of motion from a reading).

The default run keeps one signal per command and the short cases (about a minute); every
combination runs with ``-m slow``.
"""

from __future__ import annotations

import math
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import alpha5_planner
from alpha5_planner import execution
from alpha5_planner import params as P
from alpha5_planner.bridge.emulator import Emulator, Faults
from alpha5_planner.bridge.protocol import Mode, PacketID, limits_packet
from alpha5_planner.bridge.session import ALL_DEVICES, ExecutionSession
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.cli import main
from alpha5_planner.trajectory import time_parameterize

ROOT = Path(alpha5_planner.__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
D = np.radians
Q_REPLAY = D([5.0, 90.0, 125.0, 0.0])
REACT_START = ("60", "110", "100", "0")
REACT_GOAL = ("130", "110", "100", "0")
SHOULDER = 0x04
BIAS = math.radians(1.9)
JAWS_OPEN = 0.022  # the pick task's opening [m]: the emulated jaws start there (no 7 s opening first)


# -- helpers ------------------------------------------------------------------------------------------


def env():
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def start(emu: Emulator, kind: str) -> str:
    return emu.start_pty() if kind == "pty" else emu.start_tcp(0)


def setpoints(emu: Emulator) -> dict[int, np.ndarray]:
    """The POSITION setpoints each device received, in order."""
    got = {d: [] for d in ALL_DEVICES}
    for _, p in list(emu.received):
        if p.packet_id == PacketID.POSITION and p.device_id in got:
            got[p.device_id].append(p.floats()[0])
    return {d: np.array(v) for d, v in got.items()}


def moving_packets(emu: Emulator) -> list:
    return [p for _, p in list(emu.received) if p.packet_id in (PacketID.POSITION, PacketID.VELOCITY, PacketID.MODE)]


def wait_for_setpoints(emu: Emulator, n: int, timeout: float = 40.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sum(p.packet_id == PacketID.POSITION for _, p in list(emu.received)) >= n:
            return
        time.sleep(0.01)
    raise AssertionError("no streaming started")


def assert_held(emu: Emulator) -> None:
    """The arm was held: every device's last control packets were VELOCITY 0 then MODE standby
    (after its last POSITION setpoint), it is in standby, and the joints stand still."""
    last: dict[int, list] = {d: [] for d in ALL_DEVICES}
    for _, p in list(emu.received):
        if p.device_id in last and p.packet_id in (PacketID.POSITION, PacketID.VELOCITY, PacketID.MODE):
            last[p.device_id].append(p)
    for d, ps in last.items():
        assert ps, f"device 0x{d:02X} got no stop command"
        kinds = [(p.packet_id, p.data) for p in ps]
        i_hold = max(i for i, (k, data) in enumerate(kinds) if k == PacketID.VELOCITY and ps[i].floats() == (0.0,))
        assert all(k != PacketID.POSITION for k, _ in kinds[i_hold:]), f"0x{d:02X}: a setpoint after the hold"
        assert kinds[-1] == (PacketID.MODE, bytes((Mode.STANDBY,))), f"0x{d:02X}: last command {kinds[-1]}"
        assert emu.state(d).mode == Mode.STANDBY
    time.sleep(0.3)
    a = np.array([emu.state(d).position for d in ALL_DEVICES])
    time.sleep(0.1)
    b = np.array([emu.state(d).position for d in ALL_DEVICES])
    np.testing.assert_allclose(a, b, atol=1e-9)  # the joints stand still


class CheckedSetpoints:
    """Every schedule ``execution.check_execution`` passed (what the streamer may send), recorded."""

    def __init__(self, monkeypatch) -> None:
        self.rows: list[np.ndarray] = []
        real = execution.check_execution

        def recording(robot, scene, schedule, **kw):
            out = real(robot, scene, schedule, **kw)
            self.rows.append(np.asarray(schedule.q, float))
            return out

        monkeypatch.setattr(execution, "check_execution", recording)

    def assert_only_these_reached(self, emu: Emulator) -> int:
        assert self.rows, "nothing was checked"
        checked = np.concatenate(self.rows)
        got = setpoints(emu)
        n = 0
        for j, d in enumerate(P.DEVICE_IDS):
            for v in got[d]:
                assert np.min(np.abs(checked[:, j] - v)) < 2e-6, f"0x{d:02X} got {v} rad, which no check passed"
                n += 1
        return n


def react_setpoints_within(emu: Emulator, lo, hi) -> None:
    for j, d in enumerate(P.DEVICE_IDS):
        v = setpoints(emu)[d]
        assert np.all((v >= lo[j] - 1e-6) & (v <= hi[j] + 1e-6)), f"0x{d:02X}: a setpoint outside the arm's limits"


def narrow_shoulder(url: str, max_deg: float) -> None:
    """Set the shoulder's upper limit over the protocol (as an earlier tool would have)."""
    with Transport(url) as t:
        lo = P.Q_MIN[P.DEVICE_IDS.index(SHOULDER)]
        t.send(limits_packet(SHOULDER, PacketID.POSITION_LIMITS, math.radians(max_deg), lo))
        time.sleep(0.1)


class Holder:
    """Another process holding the port (as another alpha5 command would)."""

    def __init__(self, url: str) -> None:
        code = ("import sys, time; from alpha5_planner.bridge.session import exclusive_port\n"
                "with exclusive_port(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)\n")
        self.proc = subprocess.Popen([sys.executable, "-c", code, url], stdout=subprocess.PIPE, text=True, env=env())
        assert self.proc.stdout.readline().strip() == "held"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait()
        self.proc.stdout.close()


@pytest.fixture(autouse=True)
def _lock_dir(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ALPHA5_LOCK_DIR", str(tmp_path_factory.getbasetemp() / "locks"))


@pytest.fixture(scope="module")
def short_csv(tmp_path_factory) -> Path:
    """A 1.4 s trajectory from Q_REPLAY (every joint moves)."""
    path = tmp_path_factory.mktemp("matrix") / "short.csv"
    time_parameterize([Q_REPLAY, Q_REPLAY + D([20.0, 12.0, -12.0, 20.0])], v_max=P.V_MAX * 0.8).to_csv(path)
    return path


@pytest.fixture(scope="module")
def task(robot):
    """One pick task (examples/pick_pipes.toml), planned once for the module."""
    from alpha5_planner.pick import PickOptions, pick
    from alpha5_planner.scene import Scene

    scene = Scene.from_toml(EXAMPLES / "pick_pipes.toml")
    from alpha5_planner.task import scene_fish

    res = pick(robot, scene, scene_fish(scene)[0], scene.drop, options=PickOptions(start_jaws=JAWS_OPEN))  # no 7 s opening
    assert res.success, res.reason
    return res, scene


@pytest.fixture(scope="module")
def task_file(task, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("matrix") / "task.pickle"
    path.write_bytes(pickle.dumps(task))
    return path


def replay(csv, url, rec, *extra) -> int:
    return main(["replay", str(csv), "--no-scene-check", "--port", url, "--record", str(rec), "--no-plot", *extra])


def react(url, rec, *extra) -> int:
    return main(["react", "--start", *REACT_START, "--goal", *REACT_GOAL, "--deg", "--scene",
                 str(EXAMPLES / "crossing_fish.toml"), "--port", url, "--record", str(rec), "--quiet", *extra])


def pick_replay(task, url, rec) -> int:
    from alpha5_planner.pick_replay import replay_task

    res, scene = task
    return replay_task(res, port=url, record=str(rec), scene=scene)


def during(emu: Emulator, n: int, action) -> threading.Thread:
    """Run ``action()`` once the emulator has received ``n`` POSITION setpoints (in a thread)."""
    def go():
        try:
            wait_for_setpoints(emu, n)
        except AssertionError:
            return
        action()

    t = threading.Thread(target=go, daemon=True)
    t.start()
    return t


# -- the arm's own limits, narrowed over the protocol --------------------------------------------------


@pytest.mark.parametrize("command", ["replay", "pick", "react"])
def test_the_arm_s_narrowed_limits_refuse_before_anything_moves(command, robot, task, short_csv, tmp_path, capsys):
    """The issue's case: the shoulder's limit set over the protocol (pick never read the arm and
    sent 17 setpoints above it); every command refuses with exit 2 and sends nothing."""
    res, _ = task
    q0 = {"replay": Q_REPLAY, "pick": res.trajectory.q[0, :4], "react": D([float(x) for x in REACT_START])}[command]
    limit = {"replay": 95.0, "pick": 180.0, "react": 105.0}[command]  # below where each goes
    with Emulator(initial_q=q0) as emu:
        url = emu.start_pty()
        narrow_shoulder(url, limit)
        emu.received.clear()
        rec = tmp_path / "r.csv"
        rc = {"replay": lambda: replay(short_csv, url, rec), "pick": lambda: pick_replay(task, url, rec),
              "react": lambda: react(url, rec)}[command]()
        err = capsys.readouterr().err
        assert rc == 2, err
        assert "refused" in err and "shoulder" in err, err
        assert moving_packets(emu) == []  # not a setpoint, not a mode: only requests


# -- the port held by another process --------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["pty", "tcp"])
@pytest.mark.parametrize("command", ["replay", "pick", "react"])
def test_a_port_held_by_another_process_is_refused(command, kind, task, short_csv, tmp_path, capsys):
    res, _ = task
    with Emulator(initial_q=Q_REPLAY) as emu:
        url = start(emu, kind)
        with Holder(url):
            rec = tmp_path / "r.csv"
            rc = {"replay": lambda: replay(short_csv, url, rec), "pick": lambda: pick_replay(task, url, rec),
                  "react": lambda: react(url, rec)}[command]()
        err = capsys.readouterr().err
        assert rc == 1, err
        assert "is in use by another program" in err, err
        assert list(emu.received) == []  # the second host never even asked


# -- signals to a process without a terminal -------------------------------------------------------------


def _process(command: str, url: str, rec: Path, short_csv: Path, task_file: Path) -> subprocess.Popen:
    py = sys.executable
    if command == "replay":
        args = [py, "-m", "alpha5_planner", "replay", str(short_csv), "--no-scene-check", "--port", url,
                "--record", str(rec), "--no-plot"]
    elif command == "react":
        args = [py, "-m", "alpha5_planner", "react", "--start", *REACT_START, "--goal", *REACT_GOAL, "--deg",
                "--scene", str(EXAMPLES / "crossing_fish.toml"), "--port", url, "--record", str(rec), "--quiet"]
    else:  # the pick command's replay of a planned task (planning skipped: the task is planned once)
        code = ("import pickle, sys; from alpha5_planner.pick_replay import replay_task\n"
                "res, scene = pickle.loads(open(sys.argv[1], 'rb').read())\n"
                "sys.exit(replay_task(res, port=sys.argv[2], record=sys.argv[3], scene=scene))\n")
        args = [py, "-c", code, str(task_file), url, str(rec)]

    def no_terminal():  # as a script's background job: SIGINT inherited ignored
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    return subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env(), start_new_session=True, preexec_fn=no_terminal)


SIGNAL_CASES = [(c, s) for c in ("replay", "pick", "react") for s in ("SIGINT", "SIGTERM", "SIGHUP")]
DEFAULT_SIGNALS = {("replay", "SIGHUP"), ("pick", "SIGINT"), ("react", "SIGTERM")}


@pytest.mark.parametrize("command, sig", [
    pytest.param(c, s, marks=() if (c, s) in DEFAULT_SIGNALS else pytest.mark.slow) for c, s in SIGNAL_CASES])
def test_a_signal_to_a_process_without_a_terminal_holds_every_device(command, sig, task, short_csv, task_file, tmp_path):
    res, _ = task
    q0 = {"replay": Q_REPLAY, "pick": res.trajectory.q[0, :4], "react": D([float(x) for x in REACT_START])}[command]
    with Emulator(initial_q=q0) as emu:
        d = emu.model.devices[P.JAW_DEVICE_ID]
        d.position = d.target_position = JAWS_OPEN / P.MM
        url = emu.start_pty()
        rec = tmp_path / "r.csv"
        proc = _process(command, url, rec, short_csv, task_file)
        try:
            wait_for_setpoints(emu, 4 * 15)
            proc.send_signal(getattr(signal, sig))
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        time.sleep(0.1)
        assert proc.returncode == 128 + getattr(signal, sig), err
        assert sig in err and "Traceback" not in err, err
        assert_held(emu)
    assert rec.exists() and len(rec.read_text().splitlines()) > 2  # every measured sample kept


# -- lying, frozen and late feedback; the emulator killed ---------------------------------------------


FEEDBACK = ["bias", "frozen", "late", "killed"]


def _inject(fault: str, emu: Emulator, n_start: int):
    if fault == "frozen":
        return during(emu, n_start, emu.freeze_feedback)
    if fault == "late":
        return during(emu, n_start, lambda: emu.set_latency(0.2))
    if fault == "killed":
        return during(emu, n_start, emu.stop)
    return None


@pytest.mark.parametrize("fault", FEEDBACK)
def test_replay_under_feedback_faults(fault, monkeypatch, short_csv, tmp_path, capsys):
    checked = CheckedSetpoints(monkeypatch)
    faults = Faults(position_bias={SHOULDER: BIAS}) if fault == "bias" else None
    with Emulator(initial_q=Q_REPLAY, faults=faults) as emu:
        url = emu.start_pty()
        _inject(fault, emu, 4 * 20)
        rc = replay(short_csv, url, tmp_path / "r.csv")
        err = capsys.readouterr().err
        if fault == "bias":  # a shoulder read 1.9 deg off: the first setpoint would be a jump, refused before it
            assert rc == 2 and "refused, no setpoint was sent" in err and "'shoulder' setpoint step" in err, err
            assert moving_packets(emu) == []
            return
        else:
            assert rc == 1, err
            why = {"frozen": "tracking", "late": "stale", "killed": "no position feedback"}[fault]
            assert why in err or (fault == "killed" and "error" in err), err
            if fault != "killed":
                assert_held(emu)
        assert checked.assert_only_these_reached(emu) > 0


@pytest.mark.parametrize("fault", ["frozen", "late", "killed", pytest.param("bias", marks=pytest.mark.slow)])
def test_pick_under_feedback_faults(fault, task, monkeypatch, tmp_path, capsys):
    res, _ = task
    checked = CheckedSetpoints(monkeypatch)
    faults = Faults(position_bias={SHOULDER: BIAS}) if fault == "bias" else None
    with Emulator(initial_q=res.trajectory.q[0, :4], faults=faults) as emu:
        d = emu.model.devices[P.JAW_DEVICE_ID]
        d.position = d.target_position = JAWS_OPEN / P.MM
        url = emu.start_pty()
        _inject(fault, emu, 4 * 20)
        rc = pick_replay(task, url, tmp_path / "r.csv")
        err = capsys.readouterr().err
        if fault == "bias":  # the shoulder read 1.9 deg off: the first arm setpoint would be a jump, refused before it
            assert rc == 1 and "'shoulder' setpoint step" in err, err
            assert all(setpoints(emu)[d].size == 0 for d in P.DEVICE_IDS)  # no arm setpoint went out
            assert_held(emu)  # the jaws had been commanded to their opening: every device stopped
            return
        else:
            assert rc == 1, err
            assert "replay stopped" in err and "samples kept" in err, err
            if fault != "killed":
                assert_held(emu)
        assert checked.assert_only_these_reached(emu) > 0


@pytest.mark.parametrize("fault", FEEDBACK)
def test_react_under_feedback_faults(fault, robot, tmp_path, capsys):
    """react had no tracking guard and no age check: a 1.9 deg bias drove the shoulder to 131 deg for
    a 110 deg goal, frozen feedback went unnoticed 14 s, 200 ms of latency went unnoticed."""
    faults = Faults(position_bias={SHOULDER: BIAS}) if fault == "bias" else None
    start_q = D([float(x) for x in REACT_START])
    with Emulator(initial_q=start_q, faults=faults) as emu:
        url = emu.start_pty()
        _inject(fault, emu, 4 * 30)
        t0 = time.monotonic()
        rc = react(url, tmp_path / "r.csv")
        took = time.monotonic() - t0
        err = capsys.readouterr().err
        assert rc == 1, err
        why = {"bias": "tracking", "frozen": "tracking:|frozen feedback", "late": "stale|no believed|no position feedback",
               "killed": "no position feedback|no believed|error"}[fault]
        assert any(w in err for w in why.split("|")), err
        if fault != "killed":
            assert_held(emu)
            shoulder = emu.state(SHOULDER).position
            assert abs(math.degrees(shoulder) - 110.0) < 10.0  # not 131
        react_setpoints_within(emu, robot.q_min, robot.q_max)
    print(f"react {fault}: stopped after {took:.1f} s: {err.strip()[:160]}")


def test_react_stops_on_obstacle_poses_that_stopped_updating(robot):
    """An obstacle's pose stream that stops: the run holds and stands by within the obstacle timeout
    (its poses were used for 10 s before)."""
    from alpha5_planner import reactive as R
    from alpha5_planner.exceptions import FeedbackLostError
    from alpha5_planner.reactive.sources import PoseStream
    from alpha5_planner.scene import Scene

    scene = Scene.from_toml(EXAMPLES / "crossing_fish.toml")
    name = next(o.name for o in scene if o.kind != "halfspace")
    p0 = np.array(scene.pose(name)[0])
    stream = PoseStream()
    stop = threading.Event()

    def perception():  # pushes at 50 Hz for 0.6 s, then goes silent
        t0 = time.monotonic()
        while not stop.is_set() and time.monotonic() - t0 < 0.6:
            stream.push(name, p0)
            time.sleep(0.02)

    start_q = D([float(x) for x in REACT_START])
    with Emulator(initial_q=start_q) as emu:
        url = emu.start_pty()
        stream.push(name, p0)
        th = threading.Thread(target=perception, daemon=True)
        with pytest.raises(FeedbackLostError, match=f"obstacle '{name}': its pose is .* old"):
            with ExecutionSession(url, command="react", rate_hz=100) as s:
                s.mark_moving()
                th.start()
                R.run_bridge(robot, scene, s.transport, D([float(x) for x in REACT_GOAL]), R.ReactiveOptions(),
                             q_start=start_q, source=stream, guard=s.guard, obstacle_timeout=0.2)
        stop.set()
        assert_held(emu)


# -- guards cannot be switched off ------------------------------------------------------------------------


@pytest.mark.parametrize("command, extra, says", [
    ("replay", ["--feedback-timeout", "inf"], "--feedback-timeout inf s is outside the allowed range [0.05, 1] s"),
    ("replay", ["--tracking-tolerance", "1e9"], "--tracking-tolerance"),
    ("replay", ["--rate", "1000"], "rate 1000"),
    ("replay", ["--margin", "0"], "--margin 0 m is outside the allowed range [0.0005, 0.05] m"),
    ("react", ["--rate", "0.5"], "--rate 0.5 Hz is outside the allowed range [10, 100] Hz"),
    ("react", ["--rate", "1000"], "--rate 1000 Hz is outside the allowed range [10, 100] Hz"),
    ("react", ["--feedback-timeout", "inf"], "--feedback-timeout inf s is outside the allowed range [0.05, 1] s"),
    ("react", ["--tracking-tolerance", "1e9"], "--tracking-tolerance"),
    # issue 29's last gaps: every arm-moving option bounded (bridge.session.BOUNDS)
    ("replay", ["--start-tolerance", "1e9"], "--start-tolerance 5.72958e+10 deg is outside the allowed range [0.1, 5] deg"),
    ("replay", ["--start-tolerance", "10", "--deg"], "--start-tolerance 10 deg is outside the allowed range [0.1, 5] deg"),
    ("replay", ["--settle-timeout", "inf"], "--settle-timeout inf s is outside the allowed range [0.5, 30] s"),
    ("replay", ["--speed-fraction", "1e-5"], "--speed-fraction 1e-05 is outside the allowed range [0.05, 1]"),
    ("replay", ["--lead", "5"], "lead 5.0 s is outside the allowed range [0, 0.3] s"),
    ("react", ["--start-tolerance", "90"], "--start-tolerance 90 deg is outside the allowed range [0.1, 5] deg"),
    ("react", ["--hold-timeout", "1e9"], "--hold-timeout 1e+09 s is outside the allowed range [0, 30] s"),
    ("react", ["--timeout", "1e9"], "--timeout 1e+09 s is outside the allowed range [1, 600] s"),
    ("react", ["--lead", "1"], "--lead 1 s is outside the allowed range [0.01, 0.3] s"),
    ("react", ["--horizon", "100"], "--horizon 100 s is outside the allowed range [0.05, 2] s"),
    ("react", ["--lookahead", "1e9"], "--lookahead 1e+09 s is outside the allowed range [0, 10] s"),
    ("react", ["--stuck-window", "1e-9"], "--stuck-window 1e-09 s is outside the allowed range [0.1, 10] s"),
    ("react", ["--margin", "1"], "--margin 1 m is outside the allowed range [0.0005, 0.1] m"),
    ("react", ["--speed-fraction", "1e-5"], "--speed-fraction 1e-05 is outside the allowed range [0.05, 1]"),
])
def test_no_option_turns_a_guard_off(command, extra, says, short_csv, tmp_path, capsys):
    rec = tmp_path / "r.csv"
    rc = replay(short_csv, "/nonexistent", rec, *extra) if command == "replay" else react("/nonexistent", rec, *extra)
    err = capsys.readouterr().err
    assert rc == 2 and says in err, err
    assert not rec.exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_the_pick_command_itself_stops_on_a_signal_without_a_terminal(sig, tmp_path):
    """``alpha5 pick --port`` as a script would start it (its own session, stdin from /dev/null,
    SIGINT inherited ignored): it reads the arm, plans from there, and the signal, while the jaws
    open to the task's opening, stops every device, the jaws included (SIGINT was ignored and the
    whole task ran; SIGTERM left every joint in POSITION; the jaws never got STANDBY)."""
    with Emulator(initial_q=D([5.0, 90.0, 125.0, 0.0])) as emu:
        url = emu.start_pty()
        rec = tmp_path / "r.csv"

        def no_terminal():
            signal.signal(signal.SIGINT, signal.SIG_IGN)

        proc = subprocess.Popen([sys.executable, "-m", "alpha5_planner", "pick", "--scene", str(EXAMPLES / "pick_pipes.toml"),
                                 "--port", url, "--record", str(rec)], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env(), start_new_session=True, preexec_fn=no_terminal)
        try:
            wait_for_setpoints(emu, 10, timeout=120)  # the jaws' POSITION setpoints: the task has begun
            proc.send_signal(getattr(signal, sig))
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        time.sleep(0.1)
        assert proc.returncode == 128 + getattr(signal, sig), err
        assert "the task starts there" in out and sig in err and "Traceback" not in err, err
        assert_held(emu)
    assert rec.exists()
