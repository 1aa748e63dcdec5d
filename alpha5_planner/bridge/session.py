"""The one way to move the arm: :class:`ExecutionSession` owns the whole life of a run.

Every command that moves the arm (``alpha5 replay``, ``alpha5 pick`` with ``--port`` /
``--emulator``, ``alpha5 react``, and teleoperation) goes through a session; a command supplies
only where its setpoints come from. For the whole ``with`` block the session

- holds the port exclusively (:func:`exclusive_port`): a lock file keyed by the normalised URL in
  :func:`lock_dir`, with ``flock``, for every kind of port (a serial device, a pty, ``socket://``),
  plus ``flock`` on a device node itself, so two processes never drive the same arm or emulator;
- installs handlers for SIGINT, SIGTERM and SIGHUP (explicitly: a process started from a script
  may inherit SIGINT ignored): the first one raises :class:`Interrupted`, further ones are ignored
  until the arm is stopped;
- reads the arm before any setpoint (:func:`~.arm_info.check_at_connect`: its own position and
  velocity limits, mode, hardware status, heartbeats) and refuses what it forbids; its limits go
  into every check (:attr:`arm_limits`, :meth:`narrowed`);
- on any exception (a fault, a stale reading, lost tracking, a signal) commands hold (VELOCITY 0)
  and STANDBY to EVERY device, the jaws (0x01) included (:data:`ALL_DEVICES`), before the
  exception goes on; recordings are the command's and are flushed sample by sample.

Where the setpoints come from, two ways:

- a trajectory: :meth:`ExecutionSession.stream` (the streamer, :func:`~.streamer.stream`: the exact
  setpoints checked from the arm's measured position, then sent tick by tick with plausibility,
  staleness, feedback-timeout and tracking guards); :meth:`move_jaws` for the jaws;
- a per-tick source: :meth:`ExecutionSession.run_ticks` (teleoperation): ``source(t, q) ->
  setpoint or None`` each tick, each setpoint checked by ``check(setpoint, q)`` and against the
  arm's limits and a one-tick step bound before it is sent, with the same guards (:class:`TickGuard`).

``alpha5 react`` runs its controller loop (:mod:`alpha5_planner.reactive.loop`) inside a session
with the same :class:`TickGuard`. The guards are bounded (:data:`BOUNDS`): no option turns one off.

Exit codes of the commands (:func:`exit_code`): 0 done; 1 stopped by a fault; 2 refused before
anything was sent; 128 + the signal for an interruption (130 SIGINT, 143 SIGTERM, 129 SIGHUP).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import params as P
from ..exceptions import BridgeError, ConfigurationError, FeedbackLostError, TrackingLostError
from .safety import PortInUseError, exclusive_port, lock_dir, normalise_port  # noqa: F401  (the session's API)

#: Every device of the arm: the four joints and the jaws. Hold and standby go to all of them.
ALL_DEVICES = (*P.DEVICE_IDS, P.JAW_DEVICE_ID)
#: The signals a session stops the arm on.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

EXIT_DONE, EXIT_FAULT, EXIT_REFUSED = 0, 1, 2

#: The guards' allowed settings. Why these numbers (docs/bridge.md, "Guards and their bounds"):
#:
#: - rate: below 10 Hz a tick moves a joint at its rated speed (about 30 deg/s) by 3 deg or more,
#:   the tracking tolerance, so the guards react too late; above 60 Hz (streamed schedules) the
#:   line (115200 baud) cannot carry a tick's setpoints, requests and answers with room for
#:   jitter; react's exchange is shorter (no lead schedule) and runs up to 100 Hz.
#: - feedback timeout: at least 0.05 s (a few periods: one lost answer is not a dead arm), at most
#:   1 s (in 1 s a joint at its rated speed travels about 30 deg with nobody watching).
#: - tracking tolerance: above 0 and at most 10 deg (beyond that a joint can be a link-length's
#:   centimetres off its checked path: the scene margins are millimetres).
#: - obstacle timeout: 0.05 to 1 s (a pose 1 s old of an obstacle moving at 0.1 m/s is 10 cm off);
#:   by default derived from the rates (:func:`obstacle_timeout`).
#: - start tolerance: 0.1 to 5 deg (the step from where the arm is to the first setpoint is not
#:   checked against the scene; further away, use --approach, whose move is checked).
#: - settle timeout: 0.5 to 30 s (a few of the position loop's time constants, at most half a minute
#:   of waiting on a goal that is not reached).
#: - speed fraction: 0.05 to 1 (below 5 % of the rated speeds the joints' friction, not the
#:   schedule, sets the motion; above 1 the limits are exceeded).
#: - react's hold timeout 0 to 30 s, run timeout 1 to 600 s, stuck window 0.1 to 10 s, horizon
#:   0.05 to 2 s, lookahead 0 (no anticipation; the safety filter still runs) to 10 s, margin
#:   0.5 to 100 mm, lead 0.01 to 0.3 s (the streamer's lead range; 0.3 s ~ 3 of the arm's position
#:   loop time constants).
#: - teleop: the same horizon, margin, lead and start tolerance; self margin 2 to 50 mm, input
#:   timeout 0.05 to 2 s (no new input for longer holds the arm), jaw-tip speed 1 mm/s to
#:   0.25 m/s (about the joints' rated speeds at the arm's reach).
#: - replay margin: at least 0.5 mm (the checker's resolution is 2 mm of motion; 0 would let a
#:   plan graze), 2 mm by default; the planner's own plans keep 3 mm.
BOUNDS = {
    "rate": (10.0, 60.0),
    "react_rate": (10.0, 100.0),
    "feedback_timeout": (0.05, 1.0),
    "tracking_tolerance": (math.radians(0.2), math.radians(10.0)),
    "obstacle_timeout": (0.05, 1.0),
    "margin": (0.0005, 0.05),
    "start_tolerance": (math.radians(0.1), math.radians(5.0)),
    "settle_timeout": (0.5, 30.0),
    "speed_fraction": (0.05, 1.0),
    "hold_timeout": (0.0, 30.0),
    "run_timeout": (1.0, 600.0),
    "stuck_window": (0.1, 10.0),
    "horizon": (0.05, 2.0),
    "lookahead": (0.0, 10.0),
    "react_margin": (0.0005, 0.1),
    "react_lead": (0.01, 0.3),
    "self_margin": (0.002, 0.05),
    "input_timeout": (0.05, 2.0),
    "max_tip_speed": (0.001, 0.25),
}
#: The obstacle timeout's rule (:func:`obstacle_timeout`): a pose may miss this many of its source's
#: updates in a row (the third one missed stops the run) ...
POSE_UPDATES = 3
#: ... plus this many control ticks (the age is checked once a tick) ...
POSE_TICKS = 2
#: ... with this source rate [Hz] when the source does not say its own (``rate_hz``).
ASSUMED_POSE_RATE = 10.0
#: The default clearance a replayed plan's setpoints keep from the scene and the arm itself [m].
REPLAY_MARGIN = 0.002


def check_bound(name: str, value: float, *, unit: str = "", scale: float = 1.0, option: str | None = None) -> float:
    """``value`` if inside :data:`BOUNDS` ``[name]``, else ConfigurationError saying the range.

    ``scale`` converts to the unit shown (e.g. degrees for an angle in radians)."""
    lo, hi = BOUNDS[name]
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and lo <= v <= hi):
        shown = f"{v * scale:g}" if math.isfinite(v) else repr(value)
        raise ConfigurationError(f"{option or name} {shown}{unit} is outside the allowed range "
                                 f"[{lo * scale:g}, {hi * scale:g}]{unit}: no setting turns this guard off")
    return v


def obstacle_timeout(rate_hz: float, source_rate_hz: float | None = None) -> float:
    """The age an obstacle pose may reach before the run stops [s]: :data:`POSE_UPDATES` periods of
    the pose source (its ``rate_hz``, else :data:`ASSUMED_POSE_RATE`) plus :data:`POSE_TICKS`
    control periods, at least the bound's 0.05 s. ConfigurationError when that exceeds the bound's
    1 s: a source that slow is refused, never waited for longer (100 Hz control, unknown source:
    0.32 s; a 50 Hz source: 0.08 s; a 30 Hz camera: 0.12 s; a source below 3 Hz is refused)."""
    rate = check_bound("react_rate", rate_hz, unit=" Hz", option="rate")
    src = ASSUMED_POSE_RATE if source_rate_hz is None else source_rate_hz
    try:
        src = float(src)
    except (TypeError, ValueError):
        src = math.nan
    if not (math.isfinite(src) and src > 0):
        raise ConfigurationError(f"pose source rate {source_rate_hz!r} Hz must be a positive number of Hz")
    lo, hi = BOUNDS["obstacle_timeout"]
    age = max(lo, POSE_UPDATES / src + POSE_TICKS / rate)
    if age > hi:
        raise ConfigurationError(f"a pose source at {src:g} Hz is too slow for the obstacle timeout: {POSE_UPDATES} "
                                 f"of its periods plus {POSE_TICKS} ticks are {age:.2f} s, the allowed range is "
                                 f"[{lo:g}, {hi:g}] s (the source needs {POSE_UPDATES / (hi - POSE_TICKS / rate):.1f} Hz "
                                 f"or more)")
    return age


def exit_code(exc: BaseException | None) -> int:
    """The command's exit status for how a run ended (see the module docstring)."""
    if exc is None:
        return EXIT_DONE
    if isinstance(exc, Interrupted):
        return 128 + exc.signum
    if isinstance(exc, KeyboardInterrupt):
        return 128 + signal.SIGINT
    return EXIT_FAULT


class Interrupted(KeyboardInterrupt):
    """A stop signal (SIGINT, SIGTERM, SIGHUP) arrived during a session."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


# --- signals -------------------------------------------------------------------------------------


def _on_signal(signum, frame):
    for s in STOP_SIGNALS:  # the first signal stops the run; further ones wait until the arm is stopped
        signal.signal(s, signal.SIG_IGN)
    raise Interrupted(signum)


@contextlib.contextmanager
def stop_signals():
    """SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` inside the block (installed
    explicitly, whatever the process inherited; main thread only, elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _on_signal) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


# --- the per-tick guards -------------------------------------------------------------------------


@dataclass(frozen=True)
class TickLimits:
    """The per-tick guards' settings (all bounded by :data:`BOUNDS`).

    Attributes:
        rate_hz: tick rate [Hz].
        feedback_timeout: no believed reading for this long stops the run [s].
        tracking_tolerance: the measured joints may drift this far from where the commands put
            them (:class:`TickGuard`) [rad] ...
        tracking_ticks: ... for this many ticks in a row.
        obstacle_timeout: an obstacle pose older than this stops the run [s]; ``None`` (default):
            :func:`obstacle_timeout` of the rate and ``pose_rate_hz``.
        pose_rate_hz: the obstacle pose source's update rate, if known [Hz].
        lead: the position setpoints' lead [s] (a setpoint ``q + lead * v`` commands speed ``v``).
    """

    rate_hz: float = 100.0
    feedback_timeout: float = 0.3
    tracking_tolerance: float = math.radians(3.0)
    tracking_ticks: int = 3
    obstacle_timeout: float | None = None
    lead: float = 0.1
    rate_bound: str = "react_rate"
    pose_rate_hz: float | None = None

    def __post_init__(self) -> None:
        check_bound(self.rate_bound, self.rate_hz, unit=" Hz", option="rate")
        check_bound("feedback_timeout", self.feedback_timeout, unit=" s", option="feedback timeout")
        check_bound("tracking_tolerance", self.tracking_tolerance, unit=" deg", scale=180 / math.pi,
                    option="tracking tolerance")
        if self.obstacle_timeout is None:
            object.__setattr__(self, "obstacle_timeout", obstacle_timeout(min(self.rate_hz, BOUNDS["react_rate"][1]),
                                                                          self.pose_rate_hz))
        check_bound("obstacle_timeout", self.obstacle_timeout, unit=" s", option="obstacle timeout")
        if not (isinstance(self.tracking_ticks, int) and 1 <= self.tracking_ticks <= 10):
            raise ConfigurationError(f"tracking ticks {self.tracking_ticks!r} must be a whole number 1..10")
        if not (math.isfinite(self.lead) and 0.01 <= self.lead <= 0.3):
            raise ConfigurationError(f"lead {self.lead!r} s is outside the allowed range [0.01, 0.3] s")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


#: The tracking window [s]: over the last this-long, the joints must have moved with their commands.
TRACK_WINDOW = 0.5
#: ... at least this share of the commanded motion (a position loop whose gain is half of 1 / lead
#: still moves half of it) [-].
TRACK_SHARE = 0.25
#: A joint commanded at least this far from its reading [rad] ...
FROZEN_GAP = math.radians(0.2)


class TickGuard:
    """The per-tick checks of a run whose setpoints are made tick by tick (react, teleop).

    Each tick the loop calls :meth:`measured` with the reading (its age is the
    :class:`~.arm.BridgeArm`'s: stale answers are not believed) and then :meth:`commanded` with the
    position setpoint sent. A position setpoint ``q + d`` commands the speed ``d / lead``. Raises,
    and the session then holds and stands the arm by:

    - :class:`~alpha5_planner.exceptions.TrackingLostError` when, over the last
      :data:`TRACK_WINDOW`, a joint was commanded to move more than ``tracking_tolerance`` but
      moved less than :data:`TRACK_SHARE` of it that way (biased feedback: the arm sits at its
      setpoint, the reading says it is not there and the commands push on; a joint that does not
      follow), or moved more than ``tracking_tolerance`` beyond the commanded motion (a runaway),
      for ``tracking_ticks`` ticks in a row;
    - FeedbackLostError when the readings stay bit-identical for ``feedback_timeout`` while a
      joint is commanded at least :data:`FROZEN_GAP` away (frozen feedback); no believed reading
      for ``feedback_timeout`` is the :class:`~.arm.BridgeArm`'s to stop (it counts the arm's
      silence, not the host's own pauses);
    - FeedbackLostError when an obstacle pose is older than ``obstacle_timeout``
      (:meth:`obstacles`);
    - whatever ``watch()`` raises, called at every reading: the arm's own collision flag
      (:meth:`~.keepout.Backstop.watch`, ArmCollisionError).
    """

    def __init__(self, limits: TickLimits, q0, *, clock=time.monotonic, watch=None) -> None:
        import collections

        self.watch = watch
        self.limits = limits
        self.clock = clock
        self.last_q = np.array(q0, dtype=float)
        self.same_since: float | None = None
        self.over = np.zeros(P.NQ, dtype=int)
        self.v = np.zeros(P.NQ)
        self.gap = np.zeros(P.NQ)
        self.t_prev: float | None = None
        self.cmd = np.zeros(P.NQ)  # the commanded motion integrated since the start [rad]
        self.history: collections.deque = collections.deque()  # (t, reading, integrated command)
        self.worst = 0.0

    def measured(self, q, *, fresh: bool = True) -> None:
        lim = self.limits
        now = self.clock()
        q = np.asarray(q, dtype=float)
        if self.watch is not None:
            self.watch()
        if not fresh:  # no believed reading: the bridge arm's own feedback timeout counts that silence
            return
        if self.t_prev is not None:
            self.cmd = self.cmd + self.v * min(now - self.t_prev, 2.0 * lim.period)
        self.t_prev = now
        h = self.history
        h.append((now, q, self.cmd))
        while len(h) > 1 and now - h[1][0] >= TRACK_WINDOW:
            h.popleft()
        if now - h[0][0] >= 0.8 * TRACK_WINDOW:
            c = self.cmd - h[0][2]  # commanded motion over the window
            m = q - h[0][1]  # measured motion over it
            along = m * np.sign(c)
            short = np.where(np.abs(c) > lim.tracking_tolerance, np.maximum(0.0, TRACK_SHARE * np.abs(c) - along), 0.0)
            beyond = np.maximum(0.0, np.abs(m - c) - np.abs(c) - lim.tracking_tolerance)
            err = np.maximum(short, beyond)
            self.worst = max(self.worst, float(err.max()))
            self.over = np.where(err > 0, self.over + 1, 0)
            if np.any(self.over >= lim.tracking_ticks):
                j = int(np.argmax(np.where(self.over >= lim.tracking_ticks, err, -1.0)))
                how = ("moved only" if short[j] > 0 else "moved")
                raise TrackingLostError(
                    f"tracking: joint '{P.JOINT_NAMES[j]}' (measured {math.degrees(q[j]):.2f} deg) was commanded "
                    f"{math.degrees(c[j]):+.2f} deg over the last {now - h[0][0]:.2f} s and {how} {math.degrees(m[j]):+.2f} deg, "
                    f"for {int(self.over[j])} ticks (allowed: at least {TRACK_SHARE:.0%} of a command beyond "
                    f"{math.degrees(lim.tracking_tolerance):.2f} deg, at most {math.degrees(lim.tracking_tolerance):.2f} deg "
                    "beyond it): the feedback is biased or the joint does not follow")
        moving = bool(np.any(self.gap >= FROZEN_GAP))
        if np.array_equal(q, self.last_q) and moving:
            if self.same_since is None:
                self.same_since = now
            elif now - self.same_since > lim.feedback_timeout:
                raise FeedbackLostError(
                    f"frozen feedback: the readings have not changed by a bit for {now - self.same_since:.2f} s while "
                    f"joint '{P.JOINT_NAMES[int(np.argmax(self.gap))]}' is commanded "
                    f"{math.degrees(float(self.gap.max())):.2f} deg away (allowed {lim.feedback_timeout:.2f} s)")
        else:
            self.same_since = None
        self.last_q = q

    def commanded(self, setpoint, q) -> None:
        """The position setpoint sent this tick from reading ``q`` (``None``: a hold, speed 0)."""
        if setpoint is None:
            self.v = np.zeros(P.NQ)
            self.gap = np.zeros(P.NQ)
            return
        d = np.asarray(setpoint, dtype=float) - np.asarray(q, dtype=float)
        self.v = d / self.limits.lead
        self.gap = np.abs(d)

    def obstacles(self, ages: dict) -> None:
        """Raise when an obstacle pose is older than the obstacle timeout (``{name: age [s]}``)."""
        if not ages:
            return
        name = max(ages, key=ages.get)
        if ages[name] > self.limits.obstacle_timeout:
            raise FeedbackLostError(f"obstacle '{name}': its pose is {ages[name]:.2f} s old (updates stopped; allowed "
                                    f"{self.limits.obstacle_timeout:.2f} s): the arm does not move on old obstacle data")


# --- the session -------------------------------------------------------------------------------


@dataclass(frozen=True)
class TickResult:
    """What :meth:`ExecutionSession.run_ticks` did: ticks, setpoints sent, the last reading [rad],
    the largest tracking error [rad], and whether the source ended it (``False``: a guard did)."""

    ticks: int
    sent: int
    final_q: np.ndarray
    max_tracking_error: float
    finished: bool


class ExecutionSession:
    """``with ExecutionSession(url, command="replay") as s: s.stream(traj, check=...)``.

    Args:
        url: the port (device path, pty path, ``socket://HOST:PORT``).
        command: the command's name, for messages.
        rate_hz: the planned tick rate (the bus budget is checked for it) [Hz].
        lead: the schedule's lead [s].
        half_duplex: RS-485: one request at a time.
        say: where to print what the arm's read found (``print``, or None).

    On entering: signal handlers, the port lock, the transport, the arm read and refused if it
    forbids running (BridgeError / TrajectoryError; nothing was sent). Attributes then:
    :attr:`transport`, :attr:`report` (:class:`~.arm_info.ArmReport`), :attr:`q` (measured joints
    [rad]), :attr:`arm_limits`, :attr:`guard` (:class:`~.safety.SafetyGuard` of every device, jaws
    included). On leaving with an exception the arm is held and stood by (once) and the exception
    goes on: :func:`exit_code` maps it (a session that never moved sends nothing: a refusal
    stays a refusal).
    """

    def __init__(self, url: str, *, command: str = "alpha5", rate_hz: float = 50.0, lead: float = 0.0,
                 half_duplex: bool = False, say: Callable[[str], None] | None = None, read_arm: bool = True) -> None:
        self.url = url
        self.command = command
        self.rate_hz = rate_hz
        self.lead = lead
        self.half_duplex = half_duplex
        self.say = say
        self._read_arm = read_arm
        self._stack: contextlib.ExitStack | None = None
        self.transport = None
        self.report = None
        self.guard = None
        self.q: np.ndarray | None = None
        #: whether setpoints may have gone out (then an exception holds and stands the arm by)
        self.moved = False

    def __enter__(self) -> ExecutionSession:
        from .arm import read_positions
        from .arm_info import check_at_connect
        from .safety import SafetyGuard
        from .transport import Transport

        stack = contextlib.ExitStack()
        try:
            stack.enter_context(stop_signals())
            stack.enter_context(exclusive_port(self.url))
            self.transport = stack.enter_context(Transport(self.url, half_duplex=self.half_duplex))
            self.guard = SafetyGuard(self.transport, ALL_DEVICES)
            if self._read_arm:
                self.report = check_at_connect(self.transport, None, rate_hz=self.rate_hz, lead=self.lead,
                                               half_duplex=self.half_duplex, say=self.say)
                self.q = self.report.measured_q()
            else:
                self.q = read_positions(self.transport)
        except BaseException:
            stack.close()
            raise
        self._stack = stack
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if exc_type is not None and self.guard is not None and self.moved and not self.guard.stopped:
                self.guard.stop()
        finally:
            stack, self._stack = self._stack, None
            if stack is not None:
                stack.close()
        return False

    def mark_moving(self) -> None:
        """Say that setpoints are about to go out (a command driving the transport itself, as react
        does): from now on an exception stops the arm on leaving the session."""
        self.moved = True

    # -- the arm's own limits -------------------------------------------------------------------
    @property
    def arm_limits(self) -> dict:
        """``dict(arm_position_limits=(lo, hi), arm_velocity_limits=v)`` as read [rad, rad/s], for
        :func:`~alpha5_planner.execution.check_execution` and :meth:`stream` (empty if unread)."""
        if self.report is None:
            return {}
        return dict(arm_position_limits=self.report.position_limits(), arm_velocity_limits=self.report.velocity_limits())

    def narrowed(self, robot):
        """``robot`` with its joint limits and speeds narrowed to the arm's own."""
        import dataclasses

        if self.report is None:
            return robot
        lo, hi = self.report.position_limits()
        return dataclasses.replace(robot, q_min=np.maximum(robot.q_min, lo), q_max=np.minimum(robot.q_max, hi),
                                   v_max=np.minimum(robot.v_max, self.report.velocity_limits()))

    # -- where setpoints come from --------------------------------------------------------------
    def stream(self, traj, *, check, config=None, recorder=None, approach: bool = False, on_check=None, watch=None):
        """Stream ``traj`` (:func:`~.streamer.stream`) with this session's guard and the arm's limits.

        ``watch()``: called after every tick, may raise to stop the run (the arm's own collision flag:
        :meth:`~.keepout.Backstop.watch`)."""
        from .streamer import stream

        def checked(result):  # the setpoints passed: from here on a stop goes out on any exception
            self.moved = True
            if on_check is not None:
                on_check(result)

        return stream(self.transport, traj, config=config, recorder=recorder, approach=approach, guard=self.guard,
                      check=check, on_check=checked, watch=watch, **self.arm_limits)

    def prepare(self, traj, *, check, config=None, approach: bool = False):
        """The checked schedule from where the session's read found the arm (:attr:`q`;
        :func:`~.streamer.prepare`), nothing sent: a refusal before a recording is opened."""
        from .streamer import prepare

        return prepare(traj, self.q, check, config=config, approach=approach, **self.arm_limits)

    def move_jaws(self, opening: float, **kw) -> float:
        """The jaws to ``opening`` [m] and wait there (:func:`~.streamer.move_jaws`)."""
        from .streamer import move_jaws

        if self.report is not None:  # the jaws' own limits, as read [mm on the wire]
            lim = self.report.device(P.JAW_DEVICE_ID).position_limits
            if lim is not None and not (lim[0] - 1e-6 <= opening / P.MM <= lim[1] + 1e-6):
                raise BridgeError(f"jaw opening {opening * 1000:.2f} mm is outside the jaws' own limits "
                                  f"[{lim[0]:g}, {lim[1]:g}] mm")
        self.moved = True
        return move_jaws(self.transport, opening, **kw)

    def read_jaws(self) -> float:
        from .protocol import PacketID

        (mm,) = self.transport.request(P.JAW_DEVICE_ID, PacketID.POSITION, timeout=0.1, retries=3)[PacketID.POSITION].floats()
        return mm * P.MM

    def run_ticks(self, source: Callable[[float, np.ndarray], object], *, check: Callable | None = None,
                  limits: TickLimits | None = None, robot=None, recorder=None, max_step: float | None = None) -> TickResult:
        """Run a per-tick source of position setpoints until it returns None (teleoperation).

        Each tick: the joints are read (plausible, not stale: :class:`~.arm.BridgeArm`), checked by
        :class:`TickGuard`, then ``source(t, q)`` gives the next setpoint [rad] (None: done) which
        is refused (TrajectoryError, the arm then held and stood by) unless it is inside the arm's
        own limits (and ``robot``'s), at most ``max_step`` from the reading (default: a lead of
        motion at the rated speeds) and passes ``check(setpoint, q)`` (e.g. a clearance check; it
        raises to refuse). ``recorder.append(t, setpoint, q)`` sees every tick. At the end the
        arm holds the last setpoint in position mode.
        """
        from ..exceptions import TrajectoryError
        from .arm import BridgeArm
        from .protocol import position_packet

        from .arm import REPLY_MARGIN
        from .arm_info import exchange_line_time

        lim = limits or TickLimits()
        n = len(P.DEVICE_IDS)  # a tick's answers may queue behind the last tick's setpoints on the line
        reply = min(0.8 * lim.period, exchange_line_time(n, n) + 2 * REPLY_MARGIN)
        arm = BridgeArm(self.transport, feedback_timeout=lim.feedback_timeout, guard=self.guard, period=lim.period,
                        reply_timeout=reply)
        lo, hi = (np.full(P.NQ, -np.inf), np.full(P.NQ, np.inf)) if self.report is None else self.report.position_limits()
        if robot is not None:
            lo, hi = np.maximum(lo, robot.q_min), np.minimum(hi, robot.q_max)
        step = np.asarray(P.V_MAX, float) * lim.lead if max_step is None else np.full(P.NQ, float(max_step))
        tg = TickGuard(lim, arm.last)
        self.moved = True
        t0 = time.monotonic()
        ticks = sent = 0
        q = arm.last
        finished = False
        with arm.guard:
            k = 0
            while True:
                wait = t0 + k * lim.period - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                q = arm.read()  # FeedbackLostError after the feedback timeout of the arm's silence
                got = q if arm.fresh else None
                ticks += 1
                tg.measured(q, fresh=got is not None)
                t = time.monotonic() - t0
                sp = source(t, q.copy()) if got is not None else None
                if got is not None and sp is None:
                    finished = True
                    break
                if sp is not None:
                    sp = np.asarray(sp, dtype=float)
                    if sp.shape != (P.NQ,) or not np.all(np.isfinite(sp)):
                        raise TrajectoryError(f"setpoint {sp!r}: 4 finite joint values [rad] expected")
                    bad = (sp < lo) | (sp > hi)
                    if np.any(bad):
                        j = int(np.argmax(bad))
                        raise TrajectoryError(f"setpoint of joint '{P.JOINT_NAMES[j]}' {math.degrees(sp[j]):.2f} deg is "
                                              f"outside [{math.degrees(lo[j]):.2f}, {math.degrees(hi[j]):.2f}] deg "
                                              "(the arm's own limits and the model's); nothing of it was sent")
                    far = np.abs(sp - q) > step + 1e-12
                    if np.any(far):
                        j = int(np.argmax(far))
                        raise TrajectoryError(f"setpoint of joint '{P.JOINT_NAMES[j]}' is {math.degrees(abs(sp[j] - q[j])):.2f} "
                                              f"deg from its reading (at most {math.degrees(step[j]):.2f} deg a tick)")
                    if check is not None:
                        check(sp, q)
                    arm.send([position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, sp)])
                    sent += 1
                    if recorder is not None:
                        recorder.append(t, sp, q)
                if got is not None:  # a tick without a reading sends nothing: the last command goes on
                    tg.commanded(sp, q)
                k += 1
        return TickResult(ticks, sent, q, tg.worst, finished)


__all__ = ["ExecutionSession", "TickGuard", "TickLimits", "TickResult", "Interrupted", "PortInUseError", "exclusive_port", "normalise_port",
           "lock_dir", "stop_signals", "check_bound", "exit_code", "BOUNDS", "REPLAY_MARGIN", "ALL_DEVICES",
           "STOP_SIGNALS"]
