"""bridge/streamer.py, piece by piece, fast enough to be the mutation-test selection of
``scripts/mutate.py streamer`` (seconds, not the minutes of the pty tests against an emulator
process).

The arm is the emulator in this process, served on a real pseudo-terminal (the same code as
``alpha5 emulate --pty``, on a thread): what the bridge sent is read from the emulator's own list of
received packets, what the arm did from its joints; times are the emulator's clock. The setpoints
expected are the schedule built independently here from the same trajectory (``build_schedule``,
``bridge/schedule.py``, not the module under test). The check of the setpoints is the real one
(``execution.checker`` on the real model, free space).
"""

from __future__ import annotations

import math
import re
import signal
import time

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.bridge.emulator import Emulator, Faults, read_log
from alpha5_planner.bridge.protocol import PacketID
from alpha5_planner.bridge.safety import SafetyGuard
from alpha5_planner.bridge.schedule import build_schedule, tracking_error
from alpha5_planner.bridge.streamer import StreamConfig, StreamResult, move_jaws, prepare, stream, with_approach
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.exceptions import (
    BridgeError,
    BridgeTimeoutError,
    ExecutionError,
    FeedbackLostError,
    ImplausibleFeedbackError,
    TrackingLostError,
    TrajectoryError,
)
from alpha5_planner.execution import ExecutionCheck, checker
from alpha5_planner.trajectory import JointLimits, Trajectory, time_parameterize

START = np.radians([100.0, 100.0, 100.0, 100.0])
#: a short move (about 0.45 s at 0.8 of the rated speeds); the shoulder stays where it is
DELTA = np.radians([3.0, 0.0, -2.0, 3.0])
RATE = 50.0
PERIOD = 1 / RATE


class Hung(Exception):
    """A test ran far longer than it can (every test here takes a few seconds)."""


@pytest.fixture(autouse=True)
def _no_test_hangs():
    """A stream that never ends (under mutation testing, a sleep of hours) fails its test after 30 s
    of wall time instead of hanging the run (mutmut's own limit is on CPU time, which a sleep never
    uses)."""
    def hung(signum, frame):
        raise Hung("the test ran 30 s: the stream never ended")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(30)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def check():
    from alpha5_planner.robot import load_robot

    return checker(load_robot(), None)


def _traj(delta=DELTA, speed=0.8, start=START):
    return time_parameterize([start, start + delta], v_max=P.V_MAX * speed)


def _schedule(traj, cfg=StreamConfig()):
    return build_schedule(traj, cfg.rate_hz, cfg.lead)


class Recorder:
    """A recording (what ``CsvRecorder`` gets): ``append(t, cmd, meas)``; ``then`` runs after sample ``at``."""

    def __init__(self, at=None, then=None):
        self.rows: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.at, self.then = at, then

    @property
    def samples(self) -> int:
        return len(self.rows)

    def append(self, t, cmd, meas):
        self.rows.append((t, np.array(cmd), np.array(meas)))
        if self.then is not None and len(self.rows) == self.at:
            self.then()


def _packets(emu, name):
    return [(t, p) for t, p in list(emu.received) if PacketID(p.packet_id).name == name]


def _setpoints(emu):
    """(ticks, 4) the POSITION setpoints the arm received, tick by tick, in q order, and their times."""
    per = {d: [(t, p.floats()[0]) for t, p in _packets(emu, "POSITION") if p.device_id == d] for d in P.DEVICE_IDS}
    n = min(len(v) for v in per.values())
    assert all(len(v) == n for v in per.values()), {d: len(v) for d, v in per.items()}
    q = np.array([[per[d][k][1] for d in P.DEVICE_IDS] for k in range(n)]).reshape(n, P.NQ)
    t = np.array([per[P.DEVICE_IDS[0]][k][0] for k in range(n)])
    return q, t


def _stops(emu, after=-math.inf):
    hold = {p.device_id: t for t, p in _packets(emu, "VELOCITY") if t >= after and p.floats() == (0.0,)}
    standby = {p.device_id: t for t, p in _packets(emu, "MODE") if t >= after and tuple(p.data) == (0,)}
    return hold, standby


def _counts(msg):
    """(ticks sent, ticks without a complete answer) from a FeedbackLostError's message."""
    m = re.search(r"; (\d+) ticks sent, (\d+) without a complete answer", msg)
    assert m, msg
    return int(m.group(1)), int(m.group(2))


def _expected(schedule, ticks):
    """The setpoint of each tick: the schedule in order, then the goal held."""
    return schedule.q[np.minimum(np.arange(ticks), len(schedule) - 1)]


# -- StreamConfig -------------------------------------------------------------------------------

BAD = [
    ("feedback_timeout", 0.0, "positive seconds"),
    ("settle_tolerance", 0.0, "positive radians"),
    ("settle_timeout", -0.1, "0 or more seconds"),
    ("start_tolerance", 0.0, "positive radians"),
    ("approach_speed", 0.0, "in (0, 1]"),
    ("approach_speed", 1.01, "in (0, 1]"),
    ("tracking_tolerance", 0.0, "positive radians"),
    ("tracking_ticks", 0, "1 or more"),
    ("max_reply_age", 0.0, "positive seconds"),
    ("max_implausible", 0, "1 or more"),
    ("margin", -1e-3, "0 or more metres"),
    ("reply_timeout", 0.0, "positive, below one period"),
    ("reply_timeout", 0.02, "positive, below one period"),
]


@pytest.mark.parametrize("name, value, allowed", BAD)
def test_a_bad_stream_setting_is_refused_naming_it_and_what_is_allowed(name, value, allowed):
    with pytest.raises(BridgeError) as e:
        StreamConfig(**{name: value})
    assert str(e.value) == f"stream setting {name} = {value!r} is not allowed; it must be {allowed}"


def test_the_edges_of_the_allowed_stream_settings_are_accepted():
    cfg = StreamConfig(settle_timeout=0.0, approach_speed=1.0, tracking_ticks=1, max_implausible=1, margin=0.0,
                       reply_timeout=0.0199, rate_hz=50.0)
    assert cfg.period == pytest.approx(0.02)
    assert StreamConfig(rate_hz=40.0).period == pytest.approx(0.025)
    with pytest.raises(BridgeError, match=r"^stream setting: rate 5.0 Hz is outside the allowed range \[10, 60\] Hz$"):
        StreamConfig(rate_hz=5.0)
    with pytest.raises(BridgeError, match=r"^stream setting: lead 0.5 s is outside"):
        StreamConfig(lead=0.5)


def test_the_default_stream_settings_are_the_documented_ones():
    cfg = StreamConfig()
    assert (cfg.rate_hz, cfg.lead, cfg.reply_timeout, cfg.feedback_timeout) == (50.0, 0.1, None, 0.5)
    assert cfg.settle_tolerance == pytest.approx(math.radians(0.1)) and cfg.settle_timeout == 3.0
    assert cfg.start_tolerance == pytest.approx(math.radians(2.0)) and cfg.approach_speed == 0.5
    assert cfg.tracking_tolerance == pytest.approx(math.radians(3.0)) and cfg.tracking_ticks == 3
    assert (cfg.max_reply_age, cfg.max_implausible, cfg.margin) == (0.08, 5, 0.0)
    r = StreamResult(samples=1, ticks=1, missed=0, duration=0.0, settled=True, final_measured=START,
                     final_error=np.zeros(4))
    assert (r.late, r.paused, r.max_tracking_error, r.implausible, r.check, r.stale) == (0, 0.0, 0.0, 0, None, 0)
    assert math.isnan(r.worst_reply_age) and math.isnan(r.stale_age)


# -- with_approach and prepare (pure: no arm) ---------------------------------------------------

def test_with_approach_is_a_rest_to_rest_move_to_the_start_then_the_trajectory_unchanged():
    # a trajectory whose clock starts at 5 s (a CSV may start anywhere), and an approach long
    # enough to reach its speed limit
    t = _traj()
    traj = Trajectory(t=t.t + 5.0, q=t.q, qd=t.qd)
    here = START + np.radians([-40.0, 20.0, 0.0, 10.0])
    for fraction in (0.5, 1.0):
        out = with_approach(traj, here, fraction)
        k = int(np.argmin(np.abs(out.t - (out.t[-1] - traj.duration))))  # where the trajectory begins
        np.testing.assert_allclose(out.q[0], here)
        np.testing.assert_allclose(out.q[k], traj.start)
        np.testing.assert_allclose(out.qd[0], 0.0, atol=1e-12)
        np.testing.assert_allclose(out.qd[k], 0.0, atol=1e-12)
        np.testing.assert_allclose(out.t[k:] - out.t[k], traj.t - traj.t[0], atol=1e-12)
        np.testing.assert_allclose(out.q[k:], traj.q)
        np.testing.assert_allclose(out.qd[k + 1:], traj.qd[1:])
        # the approach keeps to the fraction of the rated speeds (and uses it: a trapezoid)
        tt = np.linspace(0.0, out.t[k], 400)
        _, qd = out.evaluate(tt)
        peak = np.abs(qd).max(axis=0) / P.V_MAX
        assert peak.max() == pytest.approx(fraction, rel=1e-3)
        accel = np.abs(np.diff(out.qd[:k + 1], axis=0) / np.diff(out.t[:k + 1])[:, None]).max(axis=0) / P.A_MAX
        assert accel.max() <= fraction * 1.01 and accel.max() >= 0.5 * fraction
        assert np.all(np.diff(out.t) > 0)
    assert with_approach(traj, traj.start) is traj  # already there: nothing added
    # at half the rated speeds unless told otherwise
    out = with_approach(traj, here)
    _, qd = out.evaluate(np.linspace(0.0, out.t[-1] - traj.duration, 400))
    assert (np.abs(qd).max(axis=0) / P.V_MAX).max() == pytest.approx(0.5, rel=1e-3)


def test_prepare_builds_the_schedule_from_the_measured_arm_at_the_configured_rate_and_lead(check):
    traj = _traj()
    q_now = START + np.radians([0.5, -0.5, 0.3, 0.0])  # within the 2 deg start tolerance
    cfg = StreamConfig(rate_hz=40.0, lead=0.05)
    schedule, result = prepare(traj, q_now, check, config=cfg)
    want = build_schedule(traj, 40.0, 0.05, q_start=q_now)
    assert schedule.rate_hz == 40.0 and schedule.lead == 0.05
    np.testing.assert_array_equal(schedule.q, want.q)
    np.testing.assert_array_equal(schedule.q_start, q_now)
    assert isinstance(result, ExecutionCheck) and result.ok and result.ticks == len(want)
    with pytest.raises(BridgeError) as e:
        prepare(traj, q_now, None)
    assert str(e.value) == ("streaming needs a check of its setpoints against the scene and the arm itself: "
                            "pass check=alpha5_planner.execution.checker(robot, scene)")


def test_prepare_refuses_an_arm_away_from_the_start_naming_the_furthest_joint(check):
    traj = _traj()
    away = START + np.radians([3.1234, 0.0, -5.0, 1.0])
    with pytest.raises(BridgeError) as e:
        prepare(traj, away, check)
    msg = str(e.value)
    assert msg == (f"the arm is at {np.degrees(away).round(2).tolist()} deg, 5.00 deg from the trajectory's start on "
                   "joint 'elbow' (allowed 2.00 deg); move it to the start first, or ask for an approach move")
    # a wider start tolerance lets it past the start check, to the check of the setpoints (which
    # refuses the 5 deg step from the measured start); an approach move starts from where the arm is
    with pytest.raises(ExecutionError, match="from the measured start to the first setpoint"):
        prepare(traj, away, check, config=StreamConfig(start_tolerance=math.radians(5.1)))
    schedule, _ = prepare(traj, away, check, approach=True)
    np.testing.assert_allclose(schedule.ref[0], away, atol=1e-12)
    np.testing.assert_allclose(schedule.goal, traj.goal)
    assert schedule.duration > traj.duration + 0.2  # the approach came first
    # at the configured approach speed: slower approach, longer schedule
    slow, _ = prepare(traj, away, check, approach=True, config=StreamConfig(approach_speed=0.25))
    assert slow.duration - traj.duration > 1.3 * (schedule.duration - traj.duration)  # d / v + v / a, v and a halved


def test_prepare_checks_the_trajectory_and_the_approach_against_the_limits_given(check):
    traj = _traj()
    lim = JointLimits.of(None)
    narrow = JointLimits(q_min=lim.q_min, q_max=np.where(np.arange(4) == 0, START[0] + np.radians(1.0), lim.q_max),
                         v_max=lim.v_max)
    with pytest.raises(TrajectoryError, match="joint 'base' position"):
        prepare(traj, START, check, limits=narrow)
    # the trajectory keeps the base at START[0]; the arm is 5 deg beyond the narrowed base limit, so
    # only the approach move from there leaves the limits
    flat = _traj(delta=np.radians([0.0, 3.0, -2.0, 3.0]))
    beyond = START + np.radians([6.0, 0.0, 0.0, 0.0])
    prepare(flat, START, check, limits=narrow)
    with pytest.raises(TrajectoryError, match="joint 'base' position"):
        prepare(flat, beyond, check, limits=narrow, approach=True)
    # the arm's own limits, as read from it, reach the check of the setpoints
    lo, hi = P.Q_MIN.copy(), P.Q_MAX.copy()
    hi[3] = START[3] + np.radians(1.0)
    with pytest.raises(ExecutionError, match="wrist"):
        prepare(traj, START, check, arm_position_limits=(lo, hi))
    with pytest.raises(ExecutionError, match="wrist"):
        prepare(traj, START, check, arm_velocity_limits=np.where(np.arange(4) == 3, 0.05, P.V_MAX))


# -- stream, against the emulator on a pty ------------------------------------------------------

def test_a_stream_sends_every_setpoint_in_order_and_reports_what_the_arm_did(check):
    traj = _traj()
    cfg = StreamConfig()
    schedule = _schedule(traj, cfg)
    n = len(schedule)
    seen = []
    rec = Recorder()
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            t_call = time.monotonic()
            r = stream(tr, traj, config=cfg, recorder=rec, check=check, on_check=seen.append)
            t_call = time.monotonic() - t_call
            time.sleep(0.05)
            sent, _ = _setpoints(emu)
            arm = emu.joint_positions()
    # what went over the line: exactly the schedule, in order, nothing skipped, then the goal held
    assert r.ticks == len(sent) >= n
    np.testing.assert_allclose(sent, _expected(schedule, r.ticks), atol=2e-6)  # float32 on the wire
    assert r.ticks <= n + 25  # it settled within half a second of the schedule's end
    assert not _packets(emu, "MODE") and not _packets(emu, "VELOCITY")  # left holding the goal, in position mode
    # it settled: every joint within the tolerance, as reported and as the arm is
    assert r.settled
    assert np.all(np.abs(r.final_error) <= cfg.settle_tolerance)
    np.testing.assert_allclose(r.final_error, r.final_measured - schedule.goal, atol=1e-12)
    assert np.all(np.abs(arm - schedule.goal) <= cfg.settle_tolerance + 1e-4)
    # the recording: every answered tick, with its reference, stamped from the first tick
    assert r.samples == rec.samples and r.samples + r.missed == r.ticks
    t = np.array([row[0] for row in rec.rows])
    assert np.all(np.diff(t) > 0) and t[-1] <= r.duration
    # stamped when the answers came, not when the tick began: the first tick's setpoints, a request
    # and an answer take this long on the emulated 115200-baud line
    from alpha5_planner.bridge.arm_info import exchange_line_time

    assert t[0] >= 0.9 * exchange_line_time(1, 4)
    idx = [int(np.argmin(np.abs(schedule.ref - cmd).max(axis=1))) for _, cmd, _ in rec.rows]
    for i, (_, cmd, _) in zip(idx, rec.rows):
        np.testing.assert_array_equal(cmd, schedule.ref[i])
    assert np.all(np.diff(idx) >= 0) and idx[-1] == n - 1
    np.testing.assert_array_equal(rec.rows[-1][2], r.final_measured)
    worst = max(float(tracking_error(schedule, i, meas).max()) for i, (_, _, meas) in zip(idx, rec.rows))
    assert r.max_tracking_error == pytest.approx(worst, abs=1e-12) and worst < cfg.tracking_tolerance
    # the clock: the run took at least its ticks' periods plus its pauses, and no longer than the call
    assert (r.ticks - 1) * PERIOD + r.paused <= r.duration <= t_call
    assert r.paused >= r.late * PERIOD and (r.late == 0) == (r.paused == 0.0) and r.late <= r.ticks
    # the rest of the report
    assert seen == [r.check] and isinstance(r.check, ExecutionCheck) and r.check.ticks == n
    # (on a loaded machine an answer may come stale, or implausibly late: each is a missed tick)
    assert 0 <= r.stale <= r.implausible <= r.missed
    assert 0 < r.worst_reply_age and r.stale_age >= PERIOD  # measured, tick by tick
    assert r.worst_reply_age <= r.stale_age or r.stale > 0


def test_an_arm_that_cannot_follow_is_given_exactly_the_settle_timeout_and_left_holding(check):
    traj = _traj()
    schedule = _schedule(traj)
    n = len(schedule)
    for settle_timeout, extra in ((0.2, 10), (0.0, 0)):  # 10 periods of 0.02 s are 0.2 s exactly in floats
        cfg = StreamConfig(settle_timeout=settle_timeout, tracking_tolerance=3.0)  # 3 rad: no tracking guard
        with Emulator(initial_q=START, position_gain=0.3) as emu:
            with Transport(emu.start_pty(), timeout=0.1) as tr:
                r = stream(tr, traj, config=cfg, check=check)
                time.sleep(0.05)
                sent, _ = _setpoints(emu)
        assert r.settled is False and np.abs(r.final_error).max() > cfg.settle_tolerance
        assert r.ticks == len(sent) == n + extra and r.samples == 0  # no recorder, no samples
        np.testing.assert_allclose(sent, _expected(schedule, r.ticks), atol=2e-6)
        assert not _packets(emu, "MODE") and not _packets(emu, "VELOCITY")


def test_the_tracking_guard_stops_after_exactly_its_ticks_beyond_the_band_and_names_the_joint(check):
    traj = _traj(delta=np.radians([3.0, 2.0, -2.0, 8.0]))
    cfg = StreamConfig(tracking_tolerance=math.radians(1.0), tracking_ticks=3)
    schedule = _schedule(traj, cfg)
    rec = Recorder()
    # the arm's wrist is set (over the protocol's VELOCITY_LIMITS, unknown to the check) to crawl
    with Emulator(initial_q=START, velocity_limits={0x02: (-0.02, 0.02)}) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            guard = SafetyGuard(tr)
            with pytest.raises(TrackingLostError) as e:
                stream(tr, traj, config=cfg, recorder=rec, check=check, guard=guard)
            time.sleep(0.15)
            _, times = _setpoints(emu)
            hold, standby = _stops(emu, after=times[-1])
    msg = str(e.value)
    assert msg.startswith("tracking: joint 'wrist' measured ") and "for 3 ticks" in msg
    assert msg.endswith("allowed 1.00 deg for 3 ticks")
    # what the arm reported: the wrist out of its band on the last 3 recorded ticks, not on the one before
    idx = [int(np.argmin(np.abs(schedule.ref - cmd).max(axis=1))) for _, cmd, _ in rec.rows]
    err = np.array([tracking_error(schedule, i, meas) for i, (_, _, meas) in zip(idx, rec.rows)])
    assert np.all(err[-3:, 3] > cfg.tracking_tolerance) and err[-4, 3] <= cfg.tracking_tolerance
    assert np.all(err[:, :3] <= cfg.tracking_tolerance)
    # the numbers in the message are those of the last recorded tick
    m = re.fullmatch(r"tracking: joint 'wrist' measured (\S+) deg is (\S+) deg outside where the setpoints put it "
                     r"\[(\S+), (\S+)\] deg\) for 3 ticks, at t = (\S+) s \(schedule t = (\S+) s of (\S+) s\); "
                     r"allowed 1.00 deg for 3 ticks", msg.replace("([", "["))
    assert m, msg
    meas_deg, err_deg, lo_deg, hi_deg, t_run, t_sched, duration = (float(x) for x in m.groups())
    i = idx[-1]
    lo, hi = schedule.band(i)
    assert meas_deg == pytest.approx(math.degrees(rec.rows[-1][2][3]), abs=0.006)
    assert err_deg == pytest.approx(math.degrees(err[-1, 3]), abs=0.006)
    assert (lo_deg, hi_deg) == (pytest.approx(math.degrees(lo[3]), abs=0.006), pytest.approx(math.degrees(hi[3]), abs=0.006))
    assert t_sched == pytest.approx(schedule.t[i], abs=0.006) and duration == pytest.approx(schedule.duration, abs=0.006)
    assert rec.rows[-1][0] - 2 * PERIOD - 0.006 <= t_run <= rec.rows[-1][0] + 0.006  # the tick began before its answers
    # and it was stopped: hold, then standby, on every joint after the last setpoint
    assert guard.stopped and set(hold) == set(standby) == set(P.DEVICE_IDS)
    assert all(standby[d] >= hold[d] for d in P.DEVICE_IDS)


def test_the_watchdog_stops_a_silent_arm_after_its_timeout_ticking_at_the_rate(check, tmp_path):
    """The emulator goes silent at ``muted`` (its clock). The stop arrives between ``timeout - 0.1 s``
    and ``1.5 x timeout`` after (docs/testing.md, "The watchdog bound"); one at twice its timeout
    cannot arrive before ``2 x timeout - 0.1 s``. The silent ticks keep the rate: a tick waits 80 %
    of a period for its answers, then the next one is due."""
    timeout = 0.4
    traj = _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0]))  # ~1.2 s
    log = tmp_path / "emu.jsonl"
    rec = Recorder()
    with Emulator(initial_q=START, faults=Faults(stop_answering_after=0.3), log_path=log) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            with pytest.raises(FeedbackLostError) as e:
                stream(tr, traj, config=StreamConfig(feedback_timeout=timeout), recorder=rec, check=check)
            time.sleep(0.15)
            sent, times = _setpoints(emu)
            (muted,) = [ev["t"] for ev in read_log(log) if ev.get("event") == "muted"]
            hold, standby = _stops(emu, after=muted)
    msg = str(e.value)
    assert msg.startswith("no position feedback from device(s) 0x05, 0x04, 0x03, 0x02 for ")
    assert "(timeout 0.40 s)" in msg and "none plausible: 0 dropped" in msg
    assert msg.endswith(" without a complete answer")  # no implausible answer to tell of
    ticks, missed = _counts(msg)
    assert ticks == len(sent) and missed == ticks - rec.samples and missed >= 1
    # how long it was silent, and where in the schedule (the last tick's)
    m = re.search(r" for (\S+) s \(none plausible.* at schedule t = (\S+) s of (\S+) s;", msg)
    schedule = _schedule(traj)
    silent = float(m.group(1))
    assert timeout <= silent + 0.005 and silent < timeout + 0.3
    assert float(m.group(2)) == pytest.approx(schedule.t[min(ticks - 1, len(schedule) - 1)], abs=0.006)
    assert float(m.group(3)) == pytest.approx(schedule.duration, abs=0.006)
    assert set(hold) == set(standby) == set(P.DEVICE_IDS)
    first_hold = min(hold.values())
    assert timeout - 0.1 <= first_hold - muted <= 1.5 * timeout
    silent = times[times > muted]
    assert np.median(np.diff(silent)) < 1.4 * PERIOD  # a silent tick does not wait longer than its period


def test_the_watchdog_stops_a_silent_arm_on_a_half_duplex_bus_too(check, tmp_path):
    """Half duplex, a silent tick waits for each device in turn (a reply timeout each): several
    periods. That wait is the arm's silence, not a stalled host's; the watchdog stops the arm
    within the same bound as in full duplex (the streamer once took it all off as the host's time,
    and a half-duplex run whose arm went silent streamed on to its end, never stopped)."""
    timeout = 0.4
    traj = _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0]))  # ~1.2 s
    log = tmp_path / "emu.jsonl"
    with Emulator(initial_q=START, faults=Faults(stop_answering_after=0.3), log_path=log) as emu:
        with Transport(emu.start_pty(), timeout=0.1, half_duplex=True) as tr:
            with pytest.raises(FeedbackLostError, match=r"\(timeout 0.40 s\)"):
                stream(tr, traj, config=StreamConfig(feedback_timeout=timeout), check=check)
            time.sleep(0.15)
            (muted,) = [ev["t"] for ev in read_log(log) if ev.get("event") == "muted"]
            hold, standby = _stops(emu, after=muted)
            _, times = _setpoints(emu)
    assert set(hold) == set(standby) == set(P.DEVICE_IDS)
    # the watchdog notices on the first tick that ends after the timeout: a silent tick here lasts
    # as long as its four reply waits (the longest gap between the silent ticks, on the arm's clock)
    tick = np.diff(np.append(times[times > muted], min(hold.values()))).max()
    print(f"half duplex: stop {min(hold.values()) - muted:.3f} s after the silence; silent ticks {tick:.3f} s")
    assert timeout - 0.1 <= min(hold.values()) - muted <= timeout + 2 * tick + 0.1


def test_a_reply_wait_too_short_for_the_line_misses_every_answer(check):
    """2 ms: the arm answers 5 ms after a request (its latency here), and the four answers take
    3 ms more on the line at 115200 baud. Every tick is silent (short exchanges, the rest of each
    period asleep: all of it the arm's silence), so the watchdog stops the arm after its timeout's
    worth of ticks; with a timeout longer than the run, the run ends without an answer and reports
    the arm where it was read at the start. (Without the latency a host thread descheduled for
    1 ms between its request and its wait would see a complete answer: a loaded machine did.)"""
    cfg = StreamConfig(reply_timeout=0.002, feedback_timeout=0.1)
    with Emulator(initial_q=START, faults=Faults(latency=0.005)) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            rec = Recorder()
            with pytest.raises(FeedbackLostError, match=r"without a complete answer") as e:
                stream(tr, _traj(), config=cfg, recorder=rec, check=check)
            ticks, missed = _counts(str(e.value))
            assert rec.samples == 0 and missed == ticks <= 0.1 * RATE + 3
            time.sleep(0.1)
            before = emu.joint_positions()  # standing still (the first run ended in hold and standby)
            r = stream(tr, _traj(), config=StreamConfig(reply_timeout=0.002, feedback_timeout=5.0, settle_timeout=0.0),
                       recorder=rec, check=check)
    assert rec.samples == 0 and r.samples == 0 and r.missed == r.ticks and not r.settled
    np.testing.assert_allclose(r.final_measured, before, atol=1e-6)  # the start-up reading (float32)


def test_implausible_answers_without_a_complete_stop_end_in_the_watchdog_naming_the_last_problem(check):
    """The base is knocked 57 deg off (within its travel) and drives back at its rated speed: its
    readings stay implausible (a jump faster than twice the rated speed) for longer than the
    0.3 s feedback timeout; with a high ``max_implausible`` the watchdog stops the run."""
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            def knock():
                with emu._lock:
                    emu.model.devices[0x05].position += 1.0

            with pytest.raises(FeedbackLostError) as e:
                stream(tr, _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0])), recorder=Recorder(at=5, then=knock),
                       config=StreamConfig(feedback_timeout=0.3, max_implausible=1000), check=check)
    msg = str(e.value)
    assert not isinstance(e.value, ImplausibleFeedbackError)
    # every device answered the last tick (none is named), unless a loaded machine lost an answer
    assert msg.startswith("no position feedback for ") or msg.startswith("no position feedback from device(s) 0x")
    dropped = int(re.search(r"\(none plausible: (\d+) dropped\)", msg).group(1))
    _, missed = _counts(msg)
    assert 3 <= dropped <= missed
    assert "; last implausible answer: joint 'base' moved " in msg


def test_a_stalled_host_pauses_the_schedule_and_skips_nothing(check):
    traj = _traj()
    schedule = _schedule(traj)
    stall = 0.3
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            rec = Recorder(at=8, then=lambda: time.sleep(stall))  # the host stalls after its 8th sample
            r = stream(tr, traj, recorder=rec, check=check)
            time.sleep(0.05)
            sent, times = _setpoints(emu)
    assert r.late >= 1 and stall - PERIOD <= r.paused and (r.ticks - 1) * PERIOD + r.paused <= r.duration
    assert r.paused >= r.late * PERIOD
    assert np.diff(times).max() >= stall  # the arm saw the pause ...
    np.testing.assert_allclose(sent, _expected(schedule, r.ticks), atol=2e-6)  # ... and every setpoint
    assert r.settled and r.ticks == len(sent)


def test_time_the_host_was_stalled_is_not_counted_as_the_arms_silence(check):
    """The arm goes silent while the host is stalled (0.5 s, longer than the 0.3 s feedback
    timeout): the watchdog counts the silence from when the host came back, so it stops the arm
    after a timeout's worth of unanswered ticks, not at the first one."""
    timeout = 0.3
    traj = _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0]))
    with Emulator(initial_q=START, faults=Faults(stop_answering_after=0.3)) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            rec = Recorder(at=5, then=lambda: time.sleep(0.5))
            with pytest.raises(FeedbackLostError) as e:
                stream(tr, traj, config=StreamConfig(feedback_timeout=timeout), recorder=rec, check=check)
    _, missed = _counts(str(e.value))
    assert missed >= 5, str(e.value)  # ~15 unanswered ticks of 20 ms (a watchdog counting the stall: 1)


def test_implausible_answers_stop_the_run_after_the_configured_count(check):
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            def go_far():
                with emu._lock:  # the base is knocked 17 deg off (within its travel): its reading jumps
                    emu.model.devices[0x05].position += 0.3

            rec = Recorder(at=5, then=go_far)
            guard = SafetyGuard(tr)
            with pytest.raises(ImplausibleFeedbackError, match=r"^2 implausible position answers in a row \((\d+) in all\)") as e:
                stream(tr, _traj(), config=StreamConfig(max_implausible=2), recorder=rec, check=check, guard=guard)
    # the two after the knock; a heavily loaded host can add one isolated earlier (two answers
    # read in one burst look too fast), never more here
    assert 2 <= int(re.search(r"\((\d+) in all\)", str(e.value)).group(1)) <= 3, str(e.value)
    assert rec.samples == 5 and guard.stopped


def test_a_run_reports_the_stale_answers_it_dropped(check):
    """For a tenth of a second every answer leaves 0.2 s late (ten periods): those answers pass for
    the answers to later requests, and are dropped as stale tick by tick; the run goes on (a high
    ``max_implausible``, the 0.5 s feedback timeout not reached) and reports them."""
    import threading

    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            def late_answers():
                emu.set_latency(0.2)
                threading.Timer(0.1, emu.set_latency, (0.0,)).start()

            r = stream(tr, _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0])), recorder=Recorder(at=10, then=late_answers),
                       config=StreamConfig(max_implausible=1000, tracking_tolerance=1.0), check=check)
    assert r.stale >= 1 and r.implausible >= r.stale and r.missed >= r.implausible
    assert r.worst_reply_age > r.stale_age  # the stale ones were measured too


def test_an_arm_answering_later_than_max_reply_age_is_refused_before_a_setpoint(check):
    with Emulator(initial_q=START, faults=Faults(latency=0.03)) as emu:
        with Transport(emu.start_pty(), timeout=0.2) as tr:
            with pytest.raises(ImplausibleFeedbackError, match="at most 20 ms"):
                stream(tr, _traj(), config=StreamConfig(max_reply_age=0.02), check=check)
            assert not _packets(emu, "POSITION")


def test_stream_passes_the_limits_the_start_check_and_the_approach_on(check):
    traj = _traj()
    away = START + np.radians([4.0, 0.0, 0.0, 0.0])
    lo, hi = P.Q_MIN.copy(), P.Q_MAX.copy()
    hi[3] = START[3] + np.radians(1.0)
    lim = JointLimits.of(None)
    narrow = JointLimits(q_min=lim.q_min, q_max=np.where(np.arange(4) == 0, START[0] + np.radians(1.0), lim.q_max),
                         v_max=lim.v_max)
    with Emulator(initial_q=away) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            with pytest.raises(BridgeError, match="4.00 deg from the trajectory's start on joint 'base'"):
                stream(tr, traj, check=check)
            # with the approach move from where the arm is: the limits given, the arm's own limits
            with pytest.raises(TrajectoryError, match="joint 'base' position"):
                stream(tr, traj, check=check, limits=narrow, approach=True)
            with pytest.raises(ExecutionError, match="wrist"):
                stream(tr, traj, check=check, arm_position_limits=(lo, hi), approach=True)
            with pytest.raises(ExecutionError, match="wrist"):
                stream(tr, traj, check=check, approach=True, arm_velocity_limits=np.where(np.arange(4) == 3, 0.05, P.V_MAX))
            assert not _packets(emu, "POSITION")  # nothing sent for any of these
            cfg = StreamConfig(rate_hz=40.0, lead=0.05)
            q_read = emu.joint_positions().astype(np.float32).astype(float)  # what the arm will report
            r = stream(tr, traj, check=check, approach=True, config=cfg)
            time.sleep(0.05)
            sent, times = _setpoints(emu)
            arm = emu.joint_positions()
    assert r.settled and np.all(np.abs(arm - traj.goal) < math.radians(0.2))
    # the approach from where the arm was, then the trajectory, at the configured rate and lead
    want, _ = prepare(traj, q_read, check, config=cfg, approach=True)
    assert want.rate_hz == 40.0 and want.lead == 0.05
    np.testing.assert_allclose(sent, _expected(want, r.ticks), atol=2e-6)
    assert np.median(np.diff(times)) == pytest.approx(1 / 40, rel=0.2)


# -- move_jaws ----------------------------------------------------------------------------------

def test_move_jaws_drives_the_jaws_there_polling_at_its_rate():
    samples = []
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            got = move_jaws(tr, 0.4e-3, poll_hz=25.0, on_sample=lambda *s: samples.append(s))
            jaws = emu.state(P.JAW_DEVICE_ID).position  # [mm]
            commanded = {p.floats()[0] for t, p in _packets(emu, "POSITION") if p.device_id == P.JAW_DEVICE_ID}
    assert abs(got - 0.4e-3) <= 0.1e-3 and abs(jaws - 0.4) <= 0.1 + 0.05
    assert commanded and all(abs(c - 0.4) < 1e-6 for c in commanded)  # millimetres on the wire
    t = np.array([s[0] for s in samples])
    assert all(s[1] == 0.4e-3 for s in samples) and samples[-1][2] == got
    assert len(samples) >= 3 and np.all(np.diff(t) >= 1 / 25.0) and np.median(np.diff(t)) < 1.6 / 25.0
    measured = np.array([s[2] for s in samples])
    assert measured[0] < 0.3e-3 and np.all(np.diff(measured) >= -1e-9)  # it moved there


def test_move_jaws_tolerance_and_timeouts():
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            with pytest.raises(BridgeError, match=r"^jaw opening 23.00 mm is outside \[0, 22\] mm$"):
                move_jaws(tr, 23e-3)
            with pytest.raises(BridgeError, match="outside"):
                move_jaws(tr, -0.1e-3)
            assert not _packets(emu, "POSITION")
            # the ends of the travel are allowed (a tolerance that wide is met at the first reading)
            assert move_jaws(tr, 0.0, tolerance=1e-3) == pytest.approx(0.0, abs=1e-9)
            assert move_jaws(tr, 22e-3, tolerance=22e-3) < 1e-3
            # a wide tolerance returns as soon as the jaws are that close
            got = move_jaws(tr, 2.0e-3, tolerance=1.5e-3)
            assert 0.5e-3 - 0.05e-3 <= got < 2.0e-3 - 0.3e-3
            with pytest.raises(BridgeTimeoutError) as e:
                move_jaws(tr, 10e-3, timeout=0.2)
            jaws = emu.state(P.JAW_DEVICE_ID).position  # [mm]
    msg = str(e.value)
    assert msg.startswith("the jaws are at ") and ", not 10.00 mm, after 0.2 s (allowed 0.2 s at the rated 3 mm/s)" in msg
    at = float(msg.split("the jaws are at ")[1].split(" mm")[0])
    assert 0.3 < at <= jaws + 0.01  # where they were at the last reading, in mm


def test_move_jaws_waits_up_to_four_tenths_of_a_second_for_each_reading():
    # answers 0.25 s late: four tries of 0.1 s wait that long; the transport's own 50 ms would not
    with Emulator(initial_q=START, faults=Faults(latency=0.25)) as emu:
        with Transport(emu.start_pty(), timeout=0.05, retries=0) as tr:
            assert move_jaws(tr, 0.2e-3) == pytest.approx(0.2e-3, abs=0.1e-3)


def test_move_jaws_default_timeout_is_the_travel_at_the_rated_speed_times_1_5_plus_2_s():
    from alpha5_planner.bridge.protocol import limits_packet

    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            move_jaws(tr, 0.3e-3, tolerance=0.005e-3)
            # then the jaws are set (over the protocol, as the maker's tools would) to crawl at
            # 0.01 mm/s: the 0.6 mm move on to 0.9 mm cannot finish in its time
            tr.send(limits_packet(P.JAW_DEVICE_ID, PacketID.VELOCITY_LIMITS, 0.01, -0.01))
            with pytest.raises(BridgeTimeoutError) as e:
                move_jaws(tr, 0.9e-3, tolerance=0.01e-3)
    assert "(allowed 2.3 s at the rated 3 mm/s)" in str(e.value)  # 0.6 / 3 * 1.5 + 2 = 2.3


# -- a host that stops: what the watchdog forgives, what it counts -------------------------------

class StallingTransport(Transport):
    """The real pty transport on a host that stops right after writing a tick's setpoints (and, full
    duplex, its requests), before their answers are read: it sleeps ``stall`` [s] there whenever
    ``stall_now()`` says so. Each stall is recorded as ``(start, end)`` on ``time.monotonic``."""

    def __init__(self, url, *, stall, stall_now=lambda: True, **kw):
        super().__init__(url, **kw)
        self.stall, self.stall_now = stall, stall_now
        self.stalls: list[tuple[float, float]] = []

    def send(self, *packets):
        super().send(*packets)
        if any(p.packet_id == PacketID.POSITION for p in packets) and self.stall_now():
            t = time.monotonic()
            time.sleep(self.stall)
            self.stalls.append((t, time.monotonic()))


class OversleepingClock:
    """``time`` as the streamer sees it: the real clock, and a ``sleep`` that really sleeps, then
    ``extra`` [s] longer whenever ``when()`` says so (a host descheduled while it waited for its next
    tick). Each oversleep is recorded as ``(start, end)`` on ``time.monotonic``."""

    monotonic = staticmethod(time.monotonic)

    def __init__(self, extra, when):
        self.extra, self.when = extra, when
        self.oversleeps: list[tuple[float, float]] = []

    def sleep(self, seconds):
        time.sleep(seconds)
        if self.when():
            t = time.monotonic()
            time.sleep(self.extra)
            self.oversleeps.append((t, time.monotonic()))


def _last_answered_tick(schedule, rec):
    """The index of the last tick with a plausible answer (its recorded reference is that tick's)."""
    (i,) = np.flatnonzero(np.all(schedule.ref == rec.rows[-1][1], axis=1))[:1]
    assert i < len(schedule) - 1  # still moving: the tick index is the schedule's
    return int(i)


@pytest.mark.parametrize("where", ["exchange", "exchange, half duplex", "sleep"])
def test_a_host_stopped_once_is_not_taken_for_the_arms_silence(check, tmp_path, monkeypatch, where):
    """The arm goes silent; at the next tick the host stops for twice the feedback timeout: inside
    the exchange (between writing the setpoints and reading their answers), in full or half duplex,
    or in the sleep before the tick. Not counting the stop, the watchdog stops the arm within the
    usual bound after the silence began (``timeout - 0.1 s`` to ``1.5 x timeout``; half duplex, the
    silent ticks are longer: up to two of them more), several ticks after the host came back;
    never at the tick the host stopped in."""
    import alpha5_planner.bridge.streamer as streamer

    timeout, stall = 0.4, 0.8
    traj = _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0]))  # ~1.2 s
    log = tmp_path / "emu.jsonl"
    with Emulator(initial_q=START, faults=Faults(stop_answering_after=0.2), log_path=log) as emu:
        url = emu.start_pty()
        if where == "sleep":
            clock = OversleepingClock(stall, when=lambda: emu.muted and not clock.oversleeps)
            monkeypatch.setattr(streamer, "time", clock)
            tr = Transport(url, timeout=0.1)
        else:
            tr = StallingTransport(url, timeout=0.1, half_duplex=where.endswith("half duplex"), stall=stall,
                                   stall_now=lambda: emu.muted and not tr.stalls)
        with tr:
            # (asleep: a reply wait of half a period, so that the host sleeps before every silent tick)
            cfg = StreamConfig(feedback_timeout=timeout, reply_timeout=0.5 * PERIOD if where == "sleep" else None)
            with pytest.raises(FeedbackLostError, match=r"\(timeout 0.40 s\)"):
                stream(tr, traj, config=cfg, check=check)
            monkeypatch.undo()
            time.sleep(0.15)
            (muted,) = [ev["t"] for ev in read_log(log) if ev.get("event") == "muted"]
            hold, standby = _stops(emu, after=muted)
            _, times = _setpoints(emu)
            (start, end), = clock.oversleeps if where == "sleep" else tr.stalls
    assert end - start >= stall
    assert set(hold) == set(standby) == set(P.DEVICE_IDS)
    stop = min(hold.values())
    back = end - emu._t0  # when the host came back, on the arm's clock
    after = times[times > back]
    assert len(after) >= 2, f"stopped {len(after)} ticks after the host came back"
    gaps = np.diff(np.append(after, stop))
    longest = 1.5 * timeout if where != "exchange, half duplex" else timeout + 2 * gaps.max() + 0.1
    print(f"{where}: stall {end - start:.3f} s; stop {stop - muted - (end - start):.3f} s after the silence, "
          f"not counting it; {len(after)} ticks after the host came back, each {gaps.max():.3f} s at most")
    assert timeout - 0.1 <= stop - muted - (end - start) <= longest


def test_a_host_too_slow_for_the_rate_still_stops_a_silent_arm_after_its_timeout(check):
    """Every exchange of this host takes 0.1 s (five periods) longer than it waits for answers: it
    stops after writing each tick's setpoints and requests. That time is the host's; of each silent
    tick the watchdog counts what the exchange itself may wait (full duplex: one period) and the
    host's time between exchanges up to a period, so a silent arm is stopped after between
    ``timeout / (2 x period)`` and ``timeout / period + 1`` silent ticks, 0.12 s each, whatever
    the stops add up to. (Counting the whole exchange would stop it after 3; counting none of it,
    never.)"""
    timeout = 0.3
    cfg = StreamConfig(feedback_timeout=timeout, settle_timeout=0.4)
    traj = _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0]))
    schedule = _schedule(traj, cfg)
    rec = Recorder()
    with Emulator(initial_q=START, faults=Faults(stop_answering_after=0.15)) as emu:
        with StallingTransport(emu.start_pty(), timeout=0.1, stall=0.1) as tr:
            t_call = time.monotonic()
            with pytest.raises(FeedbackLostError) as e:
                stream(tr, traj, config=cfg, recorder=rec, check=check)
            t_call = time.monotonic() - t_call
    msg = str(e.value)
    ticks, missed = _counts(msg)
    assert rec.samples >= 1 and len(tr.stalls) == ticks
    silent_ticks = ticks - 1 - _last_answered_tick(schedule, rec)
    print(f"slow host: {silent_ticks} silent ticks, {t_call:.2f} s")
    assert timeout / (2 * PERIOD) - 1 <= silent_ticks <= timeout / PERIOD + 1
    silent = float(re.search(r" for (\S+) s \(none plausible", msg).group(1))
    assert timeout < silent + 0.005 and silent <= timeout + 2 * PERIOD + 0.01
    assert t_call >= silent_ticks * 0.1  # the host's stops were not counted


def test_a_host_that_oversleeps_every_tick_forgives_only_what_is_beyond_a_period(check, monkeypatch):
    """Once the arm is silent, every sleep of the host before a tick lasts 30 ms longer (1.5
    periods). Of such a tick the watchdog still counts a period of the host's time away, and of
    every silent tick at least its reply wait (60 % of a period here): before the tick that stops the arm,
    ``(ticks - 1) x reply wait + (oversleeps - 1) x period`` cannot exceed the timeout (taking off
    more than the oversleep beyond a period, the watchdog would never fire: the schedule keeps its
    pace)."""
    import alpha5_planner.bridge.streamer as streamer

    timeout = 0.3
    reply_wait = 0.6 * PERIOD  # short enough that the host sleeps before every silent tick, even on a busy machine
    cfg = StreamConfig(feedback_timeout=timeout, settle_timeout=1.0, reply_timeout=reply_wait)
    traj = _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0]))
    schedule = _schedule(traj, cfg)
    rec = Recorder()
    with Emulator(initial_q=START, faults=Faults(stop_answering_after=0.2)) as emu:
        clock = OversleepingClock(0.03, when=lambda: emu.muted)
        monkeypatch.setattr(streamer, "time", clock)
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            with pytest.raises(FeedbackLostError) as e:
                stream(tr, traj, config=cfg, recorder=rec, check=check)
        monkeypatch.undo()
    ticks, _ = _counts(str(e.value))
    silent_ticks = ticks - 1 - _last_answered_tick(schedule, rec)
    k = len(clock.oversleeps)  # every one before a silent tick (the arm was muted when it began)
    print(f"oversleeping host: {silent_ticks} silent ticks, {k} oversleeps")
    assert k >= 1 and silent_ticks >= k
    assert (silent_ticks - 1) * reply_wait + (k - 1) * PERIOD <= timeout + 1e-3


def test_late_ticks_and_the_paused_time_count_every_stall(check):
    """Five times the host stalls between two answered ticks (20 Hz), each time for just over two
    periods: the next tick is then more than a period late (``stall - period`` at least), so it
    counts as late and its lateness is added to the paused time. Each lateness is under two periods
    (the stall and a reply, less a period), so ``paused >= late x period`` also fails for a count
    of late ticks that adds two per stall, or for a paused time that keeps only the last one."""
    cfg = StreamConfig(rate_hz=20.0, max_implausible=1000)
    period = cfg.period
    traj = _traj(delta=np.radians([20.0, 10.0, -10.0, 20.0]))
    schedule = _schedule(traj, cfg)
    stall = 2 * period + 0.0005
    stalls: list[float] = []

    class Stalling(Recorder):
        def append(self, t, cmd, meas):
            super().append(t, cmd, meas)
            if self.samples in (3, 6, 9, 12, 15):
                t0 = time.monotonic()
                time.sleep(stall)
                stalls.append(time.monotonic() - t0)

    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            r = stream(tr, traj, recorder=Stalling(), config=cfg, check=check)
            time.sleep(0.05)
            sent, _ = _setpoints(emu)
    print(f"late {r.late}, paused {r.paused:.4f} s after stalls of {sum(stalls):.4f} s")
    assert len(stalls) == 5
    assert r.late >= 5 and r.paused >= sum(s - period for s in stalls)
    assert r.paused >= r.late * period and (r.ticks - 1) * period + r.paused <= r.duration
    np.testing.assert_allclose(sent, _expected(schedule, r.ticks), atol=2e-6)  # every setpoint, in order
    assert r.settled and r.ticks == len(sent)


def test_move_jaws_polls_at_20_hz_unless_told():
    """Each poll's answer is followed by a sleep of ``1 / poll_hz`` before the next setpoint is
    written: on the arm's clock the next setpoint comes off the line at least that long after the
    answer was seen (plus its own bytes' line time)."""
    from alpha5_planner.bridge.protocol import position_packet
    from alpha5_planner.bridge.transport import BAUDRATE

    seen = []
    with Emulator(initial_q=START) as emu:
        with Transport(emu.start_pty(), timeout=0.1) as tr:
            with pytest.raises(BridgeTimeoutError):
                move_jaws(tr, 10e-3, timeout=1.0, on_sample=lambda *s: seen.append(time.monotonic()))
            time.sleep(0.05)
            sent = np.array([emu._t0 + t for t, p in _packets(emu, "POSITION") if p.device_id == P.JAW_DEVICE_ID])
    line = len(position_packet(P.JAW_DEVICE_ID, 10.0).encode()) * 10 / BAUDRATE
    gaps = np.array([sent[sent > s].min() - s for s in seen[:-1]])
    print(f"jaw polls: {len(gaps)}, gaps {gaps.min():.4f} .. {np.median(gaps):.4f} s (median)")
    assert len(gaps) >= 10
    assert gaps.min() >= 1 / 20 + line - 1e-4
    assert np.median(gaps) < 2 / 20  # and it does poll, at about that rate
