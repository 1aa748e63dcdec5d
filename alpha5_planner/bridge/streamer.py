"""Streaming a timed trajectory to the arm at a fixed rate, with recording and safety.

The thesis sent the next position reference whenever the arm came close to the current one; the
arm stuttered and never reached its goal. Here the reference moves on tick by tick: every tick
(50 Hz by default) each joint gets the next POSITION setpoint of the
:class:`~.schedule.Schedule` (the trajectory ``lead`` seconds ahead along its curve:
velocity feed-forward that cancels the position loop's lag and vanishes at the goal), and is asked
for its POSITION in the same burst. Position mode rather than velocity mode on purpose: if the
link dies, a joint in position mode stops at its last setpoint, at most a lead ahead, whereas one
in velocity mode would run on.

What is sent is what was checked. Before the first setpoint, the arm's position is read, the
schedule is built from there (with an approach move if asked), and
:func:`~alpha5_planner.execution.check_execution` checks it against the model's and the arm's own
limits and speeds, the scene and the arm itself. The streamer then sends exactly those setpoints,
in order: **no tick is ever skipped**. When the host falls behind (a stalled process, a slow
half-duplex bus), the schedule's clock pauses and the next setpoint is the next one of the
sequence, one period of motion away from the last.

While streaming, every reading goes through the bridge's plausibility filter
(:class:`~.arm.BridgeArm`: finite, inside the travel, consistent with the last reading and the
rated speed, not stale); a tick without a plausible answer is counted, and persistent implausible
feedback stops the run (ImplausibleFeedbackError). The tracking guard stops it
(:class:`~alpha5_planner.exceptions.TrackingLostError`) when a measured joint stays more than
``tracking_tolerance`` outside the band the schedule expects it in (between the reference a lead
behind and the setpoint) for ``tracking_ticks`` consecutive ticks. When no plausible answer has come
for ``feedback_timeout`` seconds, the run stops with FeedbackLostError. On any of these, on Ctrl-C
or on any exception, the :class:`~.safety.SafetyGuard` commands hold and standby.

Each tick with a plausible answer is recorded (see :mod:`.recording`), stamped with the wall time
of its answers since the first tick, with the reference of that tick. After the schedule the goal
setpoint stays on until every joint is within ``settle_tolerance`` of it (or ``settle_timeout``
passes); the arm is then left holding the goal in position mode.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .. import params as P
from ..exceptions import BridgeError, FeedbackLostError, TrackingLostError
from ..trajectory import Trajectory, time_parameterize
from .arm import BridgeArm, read_positions  # noqa: F401  (read_positions: kept importable here)
from .protocol import position_packet, position_velocity_packet
from .safety import SafetyGuard, refuse_unsafe


@dataclass(frozen=True)
class StreamConfig:
    """How to stream.

    Attributes:
        rate_hz: setpoint and polling rate [Hz], within ``execution.RATE_RANGE``.
        lead: feed-forward time, see the module docstring [s], within ``execution.LEAD_RANGE``.
        reply_timeout: how long a tick waits for the positions [s] (None: 80 % of a period; at 50 Hz
            and 115200 baud a tick's bytes alone take about 7.6 ms of the 16 ms).
        feedback_timeout: stop the arm when no plausible feedback came for this long [s].
        settle_tolerance: after the trajectory, wait until every joint is this close to the goal [rad].
        settle_timeout: ... but no longer than this [s].
        start_tolerance: refuse to start if the arm is further than this from the trajectory's
            start on any joint [rad] (unless an approach move is asked for).
        approach_speed: fraction of the rated speeds for an approach move [-].
        tracking_tolerance: the tracking guard's bound [rad] (see the module docstring).
        tracking_ticks: consecutive ticks beyond it that stop the run.
        max_reply_age: an answer older than this (it may answer an earlier request) is stale [s].
        max_implausible: consecutive implausible or stale answers that stop the run.
        margin: clearance the checked motion keeps from the scene and the arm itself [m].
        setpoint: "position" (POSITION packets, the default) or "position_velocity"
            (POSITION_VELOCITY 0x0C: each setpoint with the schedule's velocity there; the
            payload layout is unconfirmed, see docs/bridge.md).
    """

    rate_hz: float = 50.0
    lead: float = 0.1
    reply_timeout: float | None = None
    feedback_timeout: float = 0.5
    settle_tolerance: float = math.radians(0.1)
    settle_timeout: float = 3.0
    start_tolerance: float = math.radians(2.0)
    approach_speed: float = 0.5
    tracking_tolerance: float = math.radians(3.0)
    tracking_ticks: int = 3
    max_reply_age: float = 0.08
    max_implausible: int = 5
    margin: float = 0.0
    setpoint: str = "position"

    def __post_init__(self) -> None:
        from ..exceptions import ExecutionError
        from .schedule import check_rate_lead

        try:
            check_rate_lead(self.rate_hz, self.lead)
        except ExecutionError as e:
            raise BridgeError(f"stream setting: {e}") from None
        checks = [
            ("feedback_timeout", self.feedback_timeout > 0, "positive seconds"),
            ("settle_tolerance", self.settle_tolerance > 0, "positive radians"),
            ("settle_timeout", self.settle_timeout >= 0, "0 or more seconds"),
            ("start_tolerance", self.start_tolerance > 0, "positive radians"),
            ("approach_speed", 0 < self.approach_speed <= 1, "in (0, 1]"),
            ("tracking_tolerance", self.tracking_tolerance > 0, "positive radians"),
            ("tracking_ticks", self.tracking_ticks >= 1, "1 or more"),
            ("max_reply_age", self.max_reply_age > 0, "positive seconds"),
            ("max_implausible", self.max_implausible >= 1, "1 or more"),
            ("margin", self.margin >= 0, "0 or more metres"),
            ("setpoint", self.setpoint in ("position", "position_velocity"), '"position" or "position_velocity"'),
        ]
        if self.reply_timeout is not None:
            checks.append(("reply_timeout", 0 < self.reply_timeout < 1 / self.rate_hz, "positive, below one period"))
        for name, ok, allowed in checks:
            if not ok:
                raise BridgeError(f"stream setting {name} = {getattr(self, name)!r} is not allowed; it must be {allowed}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class StreamResult:
    """What a completed run did.

    Attributes:
        samples: recorded samples.
        ticks: setpoint ticks sent.
        missed: ticks without a plausible answer.
        duration: wall time from the first setpoint to the end [s].
        settled: whether every joint came within the settle tolerance of the goal.
        final_measured: the last measured joints [rad].
        final_error: final_measured - goal [rad].
        late: ticks sent more than a period late (the schedule's clock paused).
        paused: total time the schedule's clock paused [s].
        max_tracking_error: largest tracking error measured (see the module docstring) [rad].
        implausible: answers dropped as implausible or stale.
        check: the pre-flight :class:`~alpha5_planner.execution.ExecutionCheck`.
        stale: answers dropped as stale (older than ``stale_age``; counted in ``implausible`` too).
        worst_reply_age: the oldest answer measured, tick by tick [s].
        stale_age: the staleness bound: a period plus the tick's line time at the measured line speed [s].
    """

    samples: int
    ticks: int
    missed: int
    duration: float
    settled: bool
    final_measured: np.ndarray
    final_error: np.ndarray
    late: int = 0
    paused: float = 0.0
    max_tracking_error: float = 0.0
    implausible: int = 0
    check: object = None
    stale: int = 0
    worst_reply_age: float = math.nan
    stale_age: float = math.nan


def with_approach(traj: Trajectory, q_now, speed_fraction: float = 0.5) -> Trajectory:
    """``traj`` preceded by a straight joint-space move from ``q_now`` to its start, at rest."""
    move = time_parameterize([np.asarray(q_now, float), traj.start], v_max=P.V_MAX * speed_fraction,
                             a_max=P.A_MAX * speed_fraction, method="trapezoid")
    if move.t.size == 1:
        return traj
    t = np.concatenate([move.t, move.t[-1] + (traj.t[1:] - traj.t[0])])
    q = np.concatenate([move.q, traj.q[1:]])
    qd = np.concatenate([move.qd, traj.qd[1:]])
    return Trajectory(t=t, q=q, qd=qd)


def prepare(
    traj: Trajectory,
    q_now,
    check,
    *,
    config: StreamConfig | None = None,
    approach: bool = False,
    limits=None,
    arm_position_limits=None,
    arm_velocity_limits=None,
):
    """The checked schedule for ``traj`` from the arm's measured ``q_now``: ``(schedule, check result)``.

    ``check(schedule, arm_position_limits=..., arm_velocity_limits=...)`` is the check of the exact
    setpoints (``alpha5_planner.execution.checker(robot, scene)``: limits, speeds, accelerations,
    the scene and the arm itself); it raises to refuse. Raises BridgeError if the arm is away from
    the start (and no ``approach``), TrajectoryError / ExecutionError if the setpoints are unsafe.
    """
    from .schedule import build_schedule

    if check is None:
        raise BridgeError("streaming needs a check of its setpoints against the scene and the arm itself: "
                          "pass check=alpha5_planner.execution.checker(robot, scene)")
    cfg = config or StreamConfig()
    refuse_unsafe(traj, limits)
    q_now = np.asarray(q_now, dtype=float)
    off = np.abs(q_now - traj.start)
    if np.any(off > cfg.start_tolerance):
        if not approach:
            j = int(np.argmax(off))
            raise BridgeError(
                f"the arm is at {np.degrees(q_now).round(2).tolist()} deg, {np.degrees(off[j]):.2f} deg from the "
                f"trajectory's start on joint '{P.JOINT_NAMES[j]}' (allowed {np.degrees(cfg.start_tolerance):.2f} deg); "
                "move it to the start first, or ask for an approach move"
            )
        traj = with_approach(traj, q_now, cfg.approach_speed)
        refuse_unsafe(traj, limits)
    schedule = build_schedule(traj, cfg.rate_hz, cfg.lead, q_start=q_now)
    result = check(schedule, arm_position_limits=arm_position_limits, arm_velocity_limits=arm_velocity_limits)
    return schedule, result


def stream(
    transport,
    traj: Trajectory,
    *,
    config: StreamConfig | None = None,
    recorder=None,
    limits=None,
    device_ids=P.DEVICE_IDS,
    approach: bool = False,
    guard: SafetyGuard | None = None,
    check=None,
    arm_position_limits=None,
    arm_velocity_limits=None,
    on_check=None,
    watch=None,
) -> StreamResult:
    """Move the arm along ``traj`` and record it; see the module docstring.

    ``recorder``: anything with ``append(t, cmd, meas)`` (a :class:`~.recording.CsvRecorder`).
    ``check``: the check of the exact setpoints (required; ``alpha5_planner.execution.checker(robot,
    scene)``), run from the arm's measured position with ``arm_position_limits`` ``(lower, upper)``
    [rad] and ``arm_velocity_limits`` [rad/s], in q order, as read from the arm. ``on_check(result)``
    is called with the passed check before the first setpoint. ``watch()``, if given, is called
    after every tick's exchange and may raise to stop the run like the tracking guard (the arm's
    own collision flag: :meth:`~.keepout.Backstop.watch`). Raises, before sending any setpoint,
    TrajectoryError / ExecutionError if the setpoints are unsafe, BridgeError if the arm is not at
    the start (and ``approach`` is False); then FeedbackLostError (ImplausibleFeedbackError)
    when plausible feedback stops, TrackingLostError when the arm leaves its band. On any exception
    the arm is commanded to hold and standby first, by ``guard`` if given (its ``stopped`` then
    tells the caller that the stop commands went out).
    """
    cfg = config or StreamConfig()
    period = cfg.period
    arm = BridgeArm(transport, device_ids=device_ids, reply_timeout=cfg.reply_timeout or 0.8 * period,
                    feedback_timeout=cfg.feedback_timeout, guard=guard, max_reply_age=cfg.max_reply_age,
                    max_implausible=cfg.max_implausible, period=period)
    q_now = arm.last
    schedule, checked = prepare(traj, q_now, check, config=cfg, approach=approach, limits=limits,
                                arm_position_limits=arm_position_limits, arm_velocity_limits=arm_velocity_limits)
    if on_check is not None:
        on_check(checked)

    from .schedule import tracking_error

    n = len(schedule)
    goal = schedule.goal
    if cfg.setpoint == "position_velocity":  # the setpoints' own velocity, held at 0 at the goal
        velocities = np.gradient(schedule.q, schedule.period, axis=0) if n > 1 else np.zeros_like(schedule.q)
        velocities[-1] = 0.0
    ticks = missed = late = 0
    paused = 0.0
    worst_tracking = 0.0
    over = np.zeros(P.NQ, dtype=int)
    meas = q_now
    settled = False
    # The watchdog counts the arm's silence, not the host's: time the host spent away (stopped,
    # stalled) between two exchanges, or inside one beyond the longest the exchange itself waits
    # for answers, is taken off. The exchange's own waiting is the arm's: a half-duplex exchange
    # waits for each device in turn, up to one reply timeout each, and may take several periods.
    half_duplex = bool(getattr(transport, "half_duplex", False))
    exchange_allowed = period + len(arm.device_ids) * arm.reply_timeout if half_duplex else period
    with arm.guard:
        t0 = time.monotonic()
        t_next = t0
        last_feedback = t0
        t_done = t0  # when the last exchange returned
        k = 0
        while True:
            now = time.monotonic()
            slept = 0.0
            if now < t_next:
                time.sleep(t_next - now)
                slept = t_next - now
                now = time.monotonic()
            elif now - t_next > period:  # fell behind: the schedule's clock pauses, nothing is skipped
                late += 1
                paused += now - t_next
                t_next = now
            away = now - t_done - slept  # the host's own time since the last exchange returned
            if away > period:
                last_feedback += away - period  # the host was away, not the arm's answers
            i = min(k, n - 1)
            setpoint = schedule.q[i]
            if cfg.setpoint == "position_velocity":
                v = velocities[i]
                packets = [position_velocity_packet(d, float(x), float(w)) for d, x, w in zip(device_ids, setpoint, v)]
            else:
                packets = [position_packet(d, float(x)) for d, x in zip(device_ids, setpoint)]
            got, arrived = arm.exchange(packets)
            ticks += 1
            if watch is not None:
                watch()
            t_done = time.monotonic()
            spent = t_done - now
            if spent > exchange_allowed:  # the host was stopped inside the exchange
                last_feedback += spent - exchange_allowed  # that time is the host's, not the arm's silence
            if got is not None:
                meas = got
                last_feedback = time.monotonic()
                if recorder is not None:
                    recorder.append(max(arrived, now) - t0, schedule.ref[i], meas)
                err = tracking_error(schedule, i, meas)
                worst_tracking = max(worst_tracking, float(err.max()))
                over = np.where(err > cfg.tracking_tolerance, over + 1, 0)
                if np.any(over >= cfg.tracking_ticks):
                    j = int(np.argmax(np.where(over >= cfg.tracking_ticks, err, -1.0)))
                    raise TrackingLostError(
                        f"tracking: joint '{P.JOINT_NAMES[j]}' measured {math.degrees(meas[j]):.2f} deg is "
                        f"{math.degrees(err[j]):.2f} deg outside where the setpoints put it "
                        f"([{math.degrees(schedule.band(i)[0][j]):.2f}, {math.degrees(schedule.band(i)[1][j]):.2f}] deg) "
                        f"for {int(over[j])} ticks, at t = {now - t0:.2f} s (schedule t = {schedule.t[i]:.2f} s of "
                        f"{schedule.duration:.2f} s); allowed {math.degrees(cfg.tracking_tolerance):.2f} deg for "
                        f"{cfg.tracking_ticks} ticks"
                    )
                if i == n - 1 and np.all(np.abs(meas - goal) <= cfg.settle_tolerance):
                    settled = True
                    break
            else:
                missed += 1
                silent = time.monotonic() - last_feedback
                if silent > cfg.feedback_timeout:
                    why = f"; last implausible answer: {arm.last_problem}" if arm.last_problem else ""
                    quiet = f" from device(s) {', '.join(f'0x{d:02X}' for d in arm.quiet)}" if arm.quiet else ""
                    raise FeedbackLostError(
                        f"no position feedback{quiet} for {silent:.2f} s (none plausible: {arm.implausible} dropped) "
                        f"(timeout {cfg.feedback_timeout:.2f} s) at schedule t = {schedule.t[i]:.2f} s of "
                        f"{schedule.duration:.2f} s; {ticks} ticks sent, {missed} without a complete answer{why}"
                    )
            if k >= n - 1 and (k - (n - 1)) * period >= cfg.settle_timeout:
                break
            k += 1
            t_next += period
    return StreamResult(
        samples=getattr(recorder, "samples", 0),
        ticks=ticks,
        missed=missed,
        duration=time.monotonic() - t0,
        settled=settled,
        final_measured=meas,
        final_error=meas - goal,
        late=late,
        paused=paused,
        max_tracking_error=worst_tracking,
        implausible=arm.implausible,
        check=checked,
        stale=arm.stale,
        worst_reply_age=arm.worst_age,
        stale_age=arm.stale_age if arm.stale_age is not None else math.nan,
    )


def move_jaws(transport, opening: float, *, tolerance: float = 0.1e-3, timeout: float | None = None,
              poll_hz: float = 20.0, on_sample=None) -> float:
    """Command the jaws (device 0x01, millimetres on the wire) to ``opening`` [m] and wait there.

    The bridge waits for the jaws: it repeats the POSITION setpoint and polls the jaws' POSITION at
    ``poll_hz`` until they are within ``tolerance`` [m] of it, so the arm never moves on with the
    jaws still travelling. ``timeout`` [s] defaults to the travel at the rated 3 mm/s, times 1.5,
    plus 2 s. ``on_sample(t, commanded [m], measured [m])`` sees every poll (t from the start [s]).
    Returns the measured opening [m]; raises BridgeTimeoutError if the jaws do not get there.
    """
    from ..exceptions import BridgeTimeoutError
    from .protocol import PacketID

    if not (P.JAW_MIN <= opening <= P.JAW_MAX):
        raise BridgeError(f"jaw opening {opening * 1000:.2f} mm is outside [{P.JAW_MIN * 1000:g}, {P.JAW_MAX * 1000:g}] mm")

    def measure() -> float:
        (mm,) = transport.request(P.JAW_DEVICE_ID, PacketID.POSITION, timeout=0.1, retries=3)[PacketID.POSITION].floats()
        return mm * P.MM

    t0 = time.monotonic()
    now_m = measure()
    if timeout is None:
        timeout = abs(opening - now_m) / P.JAW_V_MAX * 1.5 + 2.0
    while True:
        transport.send(position_packet(P.JAW_DEVICE_ID, opening / P.MM))
        now_m = measure()
        t = time.monotonic() - t0
        if on_sample is not None:
            on_sample(t, opening, now_m)
        if abs(now_m - opening) <= tolerance:
            return now_m
        if t > timeout:
            raise BridgeTimeoutError(f"the jaws are at {now_m * 1000:.2f} mm, not {opening * 1000:.2f} mm, after {t:.1f} s "
                                     f"(allowed {timeout:.1f} s at the rated {P.JAW_V_MAX * 1000:g} mm/s)")
        time.sleep(1.0 / poll_hz)
