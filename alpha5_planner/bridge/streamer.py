"""Streaming a timed trajectory to the arm at a fixed rate, with recording and safety.

The thesis sent the next position reference whenever the arm came close to the current one; the
arm stuttered and never reached its goal. Here the reference moves on with the clock: every tick
(50 Hz by default) each joint gets the POSITION setpoint

    q_ref(t) + lead * qd_ref(t)

(velocity feed-forward: the position loop of a joint lags a moving setpoint by its time
constant; leading the setpoint by ``lead`` seconds along the velocity cancels that lag, and the
feed-forward vanishes as the trajectory comes to rest at its goal, clamped to the joint limits),
and is asked for its POSITION in the same burst. Position mode rather than velocity mode on
purpose: if the link dies, a joint in position mode stops at its last setpoint, at most one tick
ahead, whereas one in velocity mode would run on.

Each tick whose answers all arrive is recorded (see :mod:`.recording`), stamped with the mean
arrival time of its answers and paired with the reference at that time. When no complete answer
has come for ``feedback_timeout`` seconds, the run stops with FeedbackLostError; on that, on
Ctrl-C or on any exception the :class:`~.safety.SafetyGuard` commands hold and standby. After
the trajectory the goal setpoint stays on until every joint is within ``settle_tolerance`` of
it (or ``settle_timeout`` passes); the arm is then left holding the goal in position mode.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .. import params as P
from ..exceptions import BridgeError, FeedbackLostError
from ..trajectory import Trajectory, time_parameterize
from .arm import BridgeArm, read_positions  # noqa: F401  (read_positions: kept importable here)
from .protocol import position_packet
from .safety import SafetyGuard, refuse_unsafe


@dataclass(frozen=True)
class StreamConfig:
    """How to stream.

    Attributes:
        rate_hz: setpoint and polling rate [Hz].
        lead: velocity feed-forward time, see the module docstring [s]; 0 turns it off.
        reply_timeout: how long a tick waits for the positions [s] (None: 80 % of a period; at 50 Hz
            and 115200 baud a tick's bytes alone take about 7.6 ms of the 16 ms).
        feedback_timeout: stop the arm when no complete feedback came for this long [s].
        settle_tolerance: after the trajectory, wait until every joint is this close to the goal [rad].
        settle_timeout: ... but no longer than this [s].
        start_tolerance: refuse to start if the arm is further than this from the trajectory's
            start on any joint [rad] (unless an approach move is asked for).
        approach_speed: fraction of the rated speeds for an approach move [-].
    """

    rate_hz: float = 50.0
    lead: float = 0.1
    reply_timeout: float | None = None
    feedback_timeout: float = 0.5
    settle_tolerance: float = math.radians(0.1)
    settle_timeout: float = 3.0
    start_tolerance: float = math.radians(2.0)
    approach_speed: float = 0.5

    def __post_init__(self) -> None:
        checks = [
            ("rate_hz", self.rate_hz > 0 and math.isfinite(self.rate_hz), "a positive number of Hz"),
            ("lead", 0 <= self.lead <= 1.0, "in [0, 1] s"),
            ("feedback_timeout", self.feedback_timeout > 0, "positive seconds"),
            ("settle_tolerance", self.settle_tolerance > 0, "positive radians"),
            ("settle_timeout", self.settle_timeout >= 0, "0 or more seconds"),
            ("start_tolerance", self.start_tolerance > 0, "positive radians"),
            ("approach_speed", 0 < self.approach_speed <= 1, "in (0, 1]"),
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
        missed: ticks without a complete answer.
        duration: wall time from the first setpoint to the end [s].
        settled: whether every joint came within the settle tolerance of the goal.
        final_measured: the last measured joints [rad].
        final_error: final_measured - goal [rad].
    """

    samples: int
    ticks: int
    missed: int
    duration: float
    settled: bool
    final_measured: np.ndarray
    final_error: np.ndarray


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
) -> StreamResult:
    """Move the arm along ``traj`` and record it; see the module docstring.

    ``recorder``: anything with ``append(t, cmd, meas)`` (a :class:`~.recording.CsvRecorder`).
    Raises TrajectoryError before sending anything if ``traj`` is outside ``limits``; BridgeError
    if the arm is not at the start (and ``approach`` is False); FeedbackLostError when feedback
    stops. On any exception the arm is commanded to hold and standby first, by ``guard`` if
    given (its ``stopped`` then tells the caller that the stop commands went out).
    """
    cfg = config or StreamConfig()
    refuse_unsafe(traj, limits)
    from ..trajectory import JointLimits

    lim = JointLimits.of(limits)
    arm = BridgeArm(transport, device_ids=device_ids, reply_timeout=cfg.reply_timeout or 0.8 * cfg.period,
                    feedback_timeout=cfg.feedback_timeout, guard=guard)
    q_now = arm.last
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

    period = cfg.period
    goal = traj.goal
    ticks = missed = 0
    meas = q_now
    settled = False
    with arm.guard:
        t0 = time.monotonic()
        last_feedback = t0
        k = 0
        while True:
            deadline = t0 + k * period
            now = time.monotonic()
            if now < deadline:
                time.sleep(deadline - now)
                now = time.monotonic()
            elif now - deadline > period:  # fell behind (a stalled host): skip the missed ticks
                k = int((now - t0) / period)
            te = now - t0
            q_ref, qd_ref = traj.evaluate(te)
            setpoint = np.clip(q_ref + cfg.lead * qd_ref, lim.q_min, lim.q_max)
            got, arrived = arm.exchange([position_packet(d, float(x)) for d, x in zip(device_ids, setpoint)])
            ticks += 1
            if got is not None:
                meas = got
                last_feedback = time.monotonic()
                if recorder is not None:
                    # stamped when the answers came (the measurement), with the reference then
                    tm = max(arrived - t0, te)  # the transport stamps with time.monotonic
                    recorder.append(tm, traj.evaluate(tm)[0], meas)
                if te >= traj.duration and np.all(np.abs(meas - goal) <= cfg.settle_tolerance):
                    settled = True
                    break
            else:
                missed += 1
                silent = time.monotonic() - last_feedback
                if silent > cfg.feedback_timeout:
                    quiet = [f"0x{d:02X}" for d in arm.quiet]
                    raise FeedbackLostError(
                        f"no position feedback from device(s) {', '.join(quiet)} for {silent:.2f} s "
                        f"(timeout {cfg.feedback_timeout:.2f} s) at t = {te:.2f} s of {traj.duration:.2f} s; "
                        f"{ticks} ticks sent, {missed} without a complete answer"
                    )
            if te >= traj.duration + cfg.settle_timeout:
                break
            k += 1
    return StreamResult(
        samples=getattr(recorder, "samples", 0),
        ticks=ticks,
        missed=missed,
        duration=time.monotonic() - t0,
        settled=settled,
        final_measured=meas,
        final_error=meas - goal,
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
