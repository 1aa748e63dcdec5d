"""The fixed-rate loop around an arm: clocks, :func:`run` and its three recordings, and their readers.

:func:`run` drives a :class:`~.controller.ReactiveController` against any
:class:`~alpha5_planner.bridge.arm.Arm` (:func:`simulate`: the simulated arm on a :class:`SimClock`;
:func:`run_bridge`: the bridge arm on a :class:`RealClock`). It records the bridge's CSV
(``t,cmd_*,meas_*``) plus two side files (:func:`sidecar_paths`: the obstacle log and the tick
log), times every tick, and leaves the arm safe.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import params as P
from ..bridge.arm import BridgeArm, SimulatedArm
from ..bridge.recording import load_obstacle_log, side_file  # noqa: F401  (load_obstacle_log: re-exported)
from ..exceptions import BridgeError, ConfigurationError
from ..robot import Robot
from ..scene import Scene
from .controller import ReactiveController
from .options import EXIT_CODES, Command, Outcome, ReactiveOptions


class RealClock:
    """Wall time (``time.monotonic``); ``sleep_until`` sleeps."""

    simulated = False

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)


class SimClock:
    """Simulated time: ``sleep_until`` jumps there. Runs as fast as the computer allows."""

    simulated = True

    def __init__(self, t0: float = 0.0) -> None:
        self._t = float(t0)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        self._t = max(self._t, float(t))


@dataclass(frozen=True)
class LoopTiming:
    """Per-tick timing of a run [s]: compute (field + filter) and the actual period, vs the budget."""

    budget: float
    compute_p50: float
    compute_p99: float
    compute_max: float
    period_p50: float
    period_p99: float
    period_max: float
    overruns: int  # ticks whose compute exceeded the budget

    @classmethod
    def of(cls, compute: np.ndarray, period: np.ndarray, budget: float) -> "LoopTiming":
        def pct(a, p):
            return float(np.percentile(a, p)) if len(a) else math.nan

        return cls(budget, pct(compute, 50), pct(compute, 99), float(compute.max()) if len(compute) else math.nan,
                   pct(period, 50), pct(period, 99), float(period.max()) if len(period) else math.nan,
                   int(np.sum(compute > budget)))

    def summary(self) -> str:
        ms = 1e3
        return (f"compute p50 {self.compute_p50 * ms:.2f} / p99 {self.compute_p99 * ms:.2f} / max {self.compute_max * ms:.2f} ms; "
                f"period p50 {self.period_p50 * ms:.2f} / p99 {self.period_p99 * ms:.2f} / max {self.period_max * ms:.2f} ms; "
                f"budget {self.budget * ms:.1f} ms ({self.overruns} overruns)")


#: Columns of the per-tick side file ``REC.ticks.csv``.
TICK_COLUMNS = ("t", "period", "compute", "mode", "clearance", "predicted_min", "limited", "relaxed",
                *(f"qd_des_{n}" for n in P.JOINT_NAMES), *(f"qd_{n}" for n in P.JOINT_NAMES))


@dataclass(frozen=True)
class TickLog:
    """Per-tick arrays of a run (N ticks). Angles [rad], speeds [rad/s], distances [m], times [s]."""

    t: np.ndarray
    q: np.ndarray  # measured
    qd: np.ndarray  # commanded
    qd_des: np.ndarray
    clearance: np.ndarray
    predicted_min: np.ndarray
    hold: np.ndarray
    limited: np.ndarray
    mode: tuple
    compute: np.ndarray
    period: np.ndarray
    obstacles: dict  # name -> (N, 3) positions [m]


@dataclass(frozen=True)
class ReactiveResult:
    """What a reactive run did.

    Attributes:
        outcome: :class:`Outcome`.
        message: one line saying why it ended.
        duration: run time [s] (simulated or real).
        ticks: control ticks.
        replans: replans asked for; replan_log: each one's time, q and planner status.
        min_clearance: smallest arm-obstacle distance the controller measured [m].
        final_q: last measured joints [rad].
        timing: :class:`LoopTiming`.
        log: :class:`TickLog`.
        holds: ``(start, end)`` of every hold [s]; all but a final one were resumed.
    """

    outcome: Outcome
    message: str
    duration: float
    ticks: int
    replans: int
    replan_log: tuple
    min_clearance: float
    final_q: np.ndarray
    timing: LoopTiming
    log: TickLog
    holds: tuple = ()

    @property
    def resumed(self) -> int:
        """Holds the run came out of (a safe motion existed again)."""
        return len(self.holds) - (1 if self.outcome is Outcome.HELD and self.holds else 0)

    @property
    def reached(self) -> bool:
        return self.outcome is Outcome.REACHED

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.outcome]


def sidecar_paths(record: str | Path) -> tuple[Path, Path]:
    """``(REC.obstacles.csv, REC.ticks.csv)`` beside a recording ``REC.csv``.

    ``REC.obstacles.csv``: ``t,<name>_x,<name>_y,<name>_z,...`` for every obstacle that has a
    position (half-spaces have none), one row per tick, world frame [m], same ``t`` as REC.csv
    (read by :func:`~alpha5_planner.bridge.recording.load_obstacle_log`, re-exported here).
    ``REC.ticks.csv``: :data:`TICK_COLUMNS`.
    """
    return side_file(record, "obstacles"), side_file(record, "ticks")


def read_trailer(path: str | Path) -> dict[str, str]:
    """The ``# key: value`` lines at the end of a reactive recording (status, message, timing)."""
    out = {}
    for line in Path(path).read_text().splitlines():
        if line.startswith("# ") and ": " in line:
            k, v = line[2:].split(": ", 1)
            out[k] = v
    return out


# ---------------------------------------------------------------------------------------------
# The loop


def _packets(options: ReactiveOptions, q: np.ndarray, qd: np.ndarray, robot: Robot):
    from ..bridge.protocol import position_packet, velocity_packet

    if options.command == "velocity":
        return [velocity_packet(d, float(v)) for d, v in zip(P.DEVICE_IDS, qd)], q + options.lead * qd
    sp = np.clip(q + options.lead * qd, robot.q_min, robot.q_max)
    return [position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, sp)], sp


def run(controller: ReactiveController, arm, clock, *, record: str | Path | None = None,
        progress: Callable[[float, Command], None] | None = None, tick_guard=None) -> ReactiveResult:
    """Run the controller against ``arm`` at its rate on ``clock`` until reached, held or timed out.

    ``record``: write REC.csv (the bridge's columns, a ``# status`` trailer) and its side files
    (:func:`sidecar_paths`), flushed tick by tick. Leaves the arm holding the goal if reached, else
    holding still and in standby; on an exception (Ctrl-C included) the arm is stopped first, the
    recording keeps every tick so far, and the exception goes on (``KeyboardInterrupt`` too).
    ``tick_guard``: a :class:`~alpha5_planner.bridge.session.TickGuard` that sees every reading,
    every setpoint and the obstacle poses' ages (tracking, frozen and stale data; it raises).
    """
    from ..bridge.protocol import position_packet

    o = controller.options
    robot = controller.robot
    period = o.period
    names = [ob.name for ob in controller.scene if ob.kind != "halfspace"]
    rec = obs_f = tick_f = None
    if record is not None:
        from ..bridge.recording import CsvRecorder

        rec = CsvRecorder(record)
        obs_path, tick_path = sidecar_paths(record)
        obs_f, tick_f = open(obs_path, "w", newline=""), open(tick_path, "w", newline="")
        obs_w, tick_w = csv.writer(obs_f), csv.writer(tick_f)
        obs_w.writerow(["t", *(f"{n}_{a}" for n in names for a in "xyz")])
        tick_w.writerow(TICK_COLUMNS)
    L: dict[str, list] = {k: [] for k in ("t", "q", "qd", "qd_des", "clearance", "pred", "hold", "limited", "mode",
                                          "compute", "period")}
    obs_log: dict[str, list] = {n: [] for n in names}
    outcome, message = Outcome.FAULT, "did not start"
    q = None
    hold_until = None  # set once the run ends "held": keep recording until then
    hold_start = None  # start of the current hold [s] (None: moving)
    hold_message = ""
    holds: list[list[float]] = []  # [start, end] of every hold [s]
    t0 = clock.now()
    last_start = None
    k = 0
    try:
        while True:
            clock.sleep_until(t0 + k * period)
            start = clock.now()
            te = start - t0
            q = arm.read()
            if tick_guard is not None:
                tick_guard.measured(q, fresh=getattr(arm, "fresh", True))
                ages = getattr(controller.source, "ages", None)
                if ages is not None and not clock.simulated:
                    tick_guard.obstacles(ages())
            w0 = time.perf_counter()
            if hold_until is None:
                cmd = controller.step(te, q)
            else:  # the run ended held: keep watching and recording, command nothing
                controller.update_obstacles(te)
                c, clr = controller.constraints(q)
                pz = c.predicted(np.zeros(P.NQ))
                cmd = Command(np.zeros(P.NQ), np.zeros(P.NQ), True, False, "hold", clr,
                              float(pz.min()) if len(pz) else math.inf, True, True, closing=controller._closing)
            packets, cmd_pos = _packets(o, q, cmd.qd, robot)
            if cmd.hold:
                from ..bridge.protocol import velocity_packet

                packets = [velocity_packet(d, 0.0) for d in P.DEVICE_IDS]
                cmd_pos = q
            compute = time.perf_counter() - w0
            if getattr(arm, "fresh", True) is False and not cmd.hold:
                packets = []  # this tick's reading was missing or implausible: command nothing from it
            arm.send(packets)
            if tick_guard is not None and (cmd.hold or packets):  # no packet: the last command goes on
                tick_guard.commanded(None if cmd.hold else cmd_pos, q)
            per = (start - last_start) if last_start is not None else period
            last_start = start
            for key, v in (("t", te), ("q", q), ("qd", cmd.qd), ("qd_des", cmd.qd_des), ("clearance", cmd.clearance),
                           ("pred", cmd.predicted_min), ("hold", cmd.hold), ("limited", cmd.limited), ("mode", cmd.mode),
                           ("compute", compute), ("period", per)):
                L[key].append(v)
            poses = [controller.scene.pose(n)[0] for n in names]
            for n, p in zip(names, poses):
                obs_log[n].append(p)
            if rec is not None:
                rec.append(te, cmd_pos, q)
                obs_w.writerow([f"{te:.6f}", *(f"{v:.6g}" for p in poses for v in p)])
                tick_w.writerow([f"{te:.6f}", f"{per:.6f}", f"{compute:.6f}", cmd.mode, f"{cmd.clearance:.6g}",
                                 f"{cmd.predicted_min:.6g}", int(cmd.limited), int(cmd.relaxed),
                                 *(f"{v:.6g}" for v in cmd.qd_des), *(f"{v:.6g}" for v in cmd.qd)])
                obs_f.flush()
                tick_f.flush()
            if progress is not None:
                progress(te, cmd)
            if not cmd.hold and hold_until is None:
                hold_start = None  # a safe motion exists again: resumed
            if hold_until is not None:
                if te >= hold_until:
                    break
            elif cmd.hold:
                if hold_start is None:  # a new hold: say why
                    hold_start = te
                    holds.append([te, te])
                    worst = int(np.argmin(controller.constraints(q)[0].predicted(np.zeros(P.NQ))))
                    pair = controller.collision.pairs[worst]
                    hold_message = (f"held at t = {te:.2f} s: {pair.other_name} closes in on {pair.arm_name} faster than "
                                    f"the arm can retreat (clearance {cmd.clearance * 1000:.1f} mm, margin "
                                    f"{o.margin * 1000:.0f} mm)")
                holds[-1][1] = te
                broken = cmd.clearance < o.margin
                if broken or te - hold_start >= o.hold_timeout or te >= o.timeout:
                    outcome = Outcome.HELD
                    why = (f"the margin was broken while holding ({cmd.clearance * 1000:.1f} mm at t = {te:.2f} s)"
                           if broken else f"no safe motion for {te - hold_start:.2f} s")
                    message = f"{hold_message}; {why}"
                    hold_until = te + o.hold_linger
                    if o.hold_linger <= 0:
                        break
            elif cmd.reached and not (o.wait_clear and cmd.closing):
                outcome, message = Outcome.REACHED, f"reached the goal at t = {te:.2f} s"
                if holds:
                    message += f" (after {len(holds)} hold(s), {sum(b - a for a, b in holds):.2f} s held, resumed)"
                break
            elif te >= o.timeout:
                outcome = Outcome.TIMEOUT
                message = (f"stopped by timeout after {te:.2f} s, {np.degrees(np.linalg.norm(q - controller.q_goal)):.1f} "
                           f"deg from the goal ({controller.replans} replans)")
                break
            nxt = k + 1
            if not clock.simulated and clock.now() - (t0 + nxt * period) > period:  # fell behind: skip ticks
                nxt = int((clock.now() - t0) / period) + 1
            k = nxt
        if outcome is Outcome.REACHED:
            arm.send([position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, robot.clip(controller.q_goal))])
        else:
            arm.stop()
    except BaseException as e:
        arm.stop()
        outcome = Outcome.INTERRUPTED if isinstance(e, KeyboardInterrupt) else Outcome.FAULT
        message = "interrupted" if isinstance(e, KeyboardInterrupt) else f"{type(e).__name__}: {e}"
        _close(rec, obs_f, tick_f, record, outcome, message, None)
        controller.close()
        raise
    finally:
        controller.close()
    arr = {k2: np.array(v, dtype=float) for k2, v in L.items() if k2 != "mode"}
    timing = LoopTiming.of(arr["compute"], arr["period"][1:] if len(arr["period"]) > 1 else arr["period"], period)
    log = TickLog(arr["t"], arr["q"].reshape(-1, P.NQ), arr["qd"].reshape(-1, P.NQ), arr["qd_des"].reshape(-1, P.NQ),
                  arr["clearance"], arr["pred"], arr["hold"].astype(bool), arr["limited"].astype(bool), tuple(L["mode"]),
                  arr["compute"], arr["period"], {n: np.array(v).reshape(-1, 3) for n, v in obs_log.items()})
    result = ReactiveResult(outcome, message, float(arr["t"][-1]) if len(arr["t"]) else 0.0, len(arr["t"]),
                            controller.replans, tuple(controller.replan_log),
                            float(arr["clearance"].min()) if len(arr["clearance"]) else math.inf,
                            q if q is not None else np.full(P.NQ, np.nan), timing, log,
                            tuple((a, b) for a, b in holds))
    _close(rec, obs_f, tick_f, record, outcome, message, result)
    return result


def _close(rec, obs_f, tick_f, record, outcome, message, result) -> None:
    for f in (obs_f, tick_f):
        if f is not None and not f.closed:
            f.close()
    if rec is None:
        return
    rec.close()
    with open(record, "a") as f:
        f.write(f"# status: {outcome}\n# message: {message}\n")
        if result is not None:
            f.write(f"# timing: {result.timing.summary()}\n# replans: {result.replans}\n"
                    f"# min_clearance: {result.min_clearance:.6f}\n")


def simulate(robot: Robot, scene: Scene, q_start, q_goal, options: ReactiveOptions | None = None, *,
             source=None, record=None, progress=None) -> ReactiveResult:
    """A reactive run against the in-process simulated arm on the simulated clock."""
    q_start = robot.check_q(q_start, name="q_start")
    clock = SimClock()
    arm = SimulatedArm(q_start, clock)
    ctrl = ReactiveController(robot, scene, q_goal, options, source=source, blocking_replan=True)
    _check_start(ctrl, q_start)
    return run(ctrl, arm, clock, record=record, progress=progress)


def run_bridge(robot: Robot, scene: Scene, transport, q_goal, options: ReactiveOptions | None = None, *,
               q_start=None, start_tolerance: float = math.radians(2.0), source=None, record=None,
               progress=None, feedback_timeout: float = 0.3, tracking_tolerance: float = math.radians(3.0),
               obstacle_timeout: float | None = None, guard=None, watch=None) -> ReactiveResult:
    """A reactive run through the serial bridge (emulator or arm) in real time.

    Run it inside an :class:`~alpha5_planner.bridge.session.ExecutionSession` (as ``alpha5 react``
    does: the port held, the arm read, signals, hold and standby of every device on any exit);
    ``guard`` is the session's. Every tick goes through the session's
    :class:`~alpha5_planner.bridge.session.TickGuard` (``feedback_timeout``, ``tracking_tolerance``
    [rad], ``obstacle_timeout`` [s] for a source with ``ages()``, a :class:`~.sources.PoseStream`
    (default: derived from the rate and the source's ``rate_hz``,
    :func:`~alpha5_planner.bridge.session.obstacle_timeout`); bounded: :data:`~alpha5_planner.bridge.session.BOUNDS`), and every reading is judged for its
    age against the rate (a reply later than a period plus the tick's line time is stale).

    Refuses (BridgeError, nothing sent) if the arm is further than ``start_tolerance`` [rad] from
    ``q_start`` on any joint, or if its measured start is in collision. The run stops the arm
    (hold, standby; :class:`~alpha5_planner.exceptions.FeedbackLostError`) once no believed
    position answer has come for ``feedback_timeout`` [s]. The compiled kernels are loaded first
    (:func:`~alpha5_planner.warmup.warm_up`, before the arm is read): their first call mid-run
    would be a tick of up to seconds without a setpoint. ``watch()``: called every tick by the
    TickGuard, raises to stop the run (the arm's collision flag: :meth:`~.bridge.keepout.Backstop.watch`).
    """
    from ..warmup import warm_up

    from ..bridge.session import TickGuard, TickLimits

    o = options or ReactiveOptions()
    limits = TickLimits(rate_hz=o.rate_hz, feedback_timeout=feedback_timeout, tracking_tolerance=tracking_tolerance,
                        obstacle_timeout=obstacle_timeout, lead=min(max(o.lead, 0.01), 0.3),
                        pose_rate_hz=getattr(source, "rate_hz", None))
    warm_up(robot)
    arm = BridgeArm(transport, feedback_timeout=feedback_timeout, guard=guard, period=o.period)
    q_now = arm.last
    if q_start is not None:
        q_start = robot.check_q(q_start, name="q_start")
        off = np.abs(q_now - q_start)
        if np.any(off > start_tolerance):
            raise BridgeError(f"the arm is at {np.degrees(q_now).round(2).tolist()} deg, {np.degrees(off.max()):.2f} deg "
                              f"from --start (allowed {np.degrees(start_tolerance):.2f} deg); nothing was sent")
    ctrl = ReactiveController(robot, scene, q_goal, options, source=source, blocking_replan=False)
    _check_start(ctrl, q_now)
    return run(ctrl, arm, RealClock(), record=record, progress=progress, tick_guard=TickGuard(limits, q_now, watch=watch))


def _check_start(ctrl: ReactiveController, q) -> None:
    ctrl.update_obstacles(0.0)
    D = ctrl.collision.distances(q)
    if D.min_distance <= 0:
        p = D.closest()
        raise ConfigurationError(f"the start configuration is in collision: {p.arm_name} touches {p.other_name} "
                                 f"({D.min_distance * 1000:.1f} mm)")
