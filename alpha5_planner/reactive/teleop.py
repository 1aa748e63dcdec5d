"""Teleoperation: the pilot's command (jaw-tip or joint velocities, jaws, deadman) through the safety filter.

:class:`TeleopController` turns one :class:`PilotInput` and the measured joints into one
:class:`TeleopTick` (no I/O): the pilot's wish as a joint velocity (a jaw-tip velocity through
damped least squares, which degrades smoothly near a singularity), the reactive controller's
safety filter (:func:`~.safety_filter.safety_filter` on :meth:`~.controller.ReactiveController.constraints`:
every link, the jaws and a carried fish against the scene and the arm's own links, the joint
limits, the rated speeds and accelerations), and what bound it. :func:`run_teleop` is the
fixed-rate loop against any :class:`~alpha5_planner.bridge.arm.Arm`, with the recordings;
:func:`simulate_teleop` runs it on the simulated clock. The pilot's devices are in :mod:`.pilot`.
"""

from __future__ import annotations

import csv
import math
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import params as P
from ..exceptions import Alpha5Error
from ..robot import Robot
from ..scene import Scene
from .options import ReactiveError, ReactiveOptions
from .safety_filter import safety_filter

#: The filter keeps this much beyond the margin in its predictions [m], so that the arm's lag
#: behind its setpoints (position loop, acceleration) and the rows' linearisation still leave the
#: measured clearance at least the margin.
FILTER_BUFFER = 0.002
#: The setpoint check's threshold: this fraction of the margin (see :meth:`TeleopController.check_setpoint`).
SETPOINT_FRACTION = 0.5
#: The setpoint check lets a pair already inside its margin come this much closer [m] (rounding,
#: the filter's push back out being gentle).
SETPOINT_TOLERANCE = 0.0005
#: Tip mode: the filter's metric is ``J^T J + JOINT_WEIGHT I`` [m^2]: a joint-space departure of
#: 1 rad/s weighs as much as a tip-velocity error of 10 mm/s.
JOINT_WEIGHT = 0.01 ** 2
#: The point the pilot drives (the ``jaw_tip`` frame's origin, on the fixed finger's tips).
TIP_FRAME = "jaw_tip"
#: What a tick's "binding" column may say besides a pair name ``arm_shape|other_shape``.
BINDINGS = ("", "deadman", "input timeout", "no input", "hold", "speed", "acceleration", "joint limit")


class TeleopError(ReactiveError):
    """Teleoperation settings or inputs that cannot be used (the message says what is allowed)."""


@dataclass(frozen=True)
class TeleopOptions:
    """Settings of teleoperation. Units in brackets.

    Attributes:
        rate_hz: streaming rate [Hz] (the filter runs every tick).
        margin: clearance every link, the jaws and a carried fish keep from the scene [m].
        self_margin: clearance between the arm's own non-adjacent links (base and mounting tube
            included) [m].
        horizon: the filter's prediction horizon [s]: the clearance predicted this far ahead
            stays above the margin, so the arm slows down over about ``margin + horizon * speed``.
        max_tip_speed: a full-stick jaw-tip command [m/s].
        speed_fraction: fraction of the rated joint speeds the arm may use [-].
        a_max: joint acceleration limits [rad/s^2] (None: ``params.A_MAX``).
        damping: damped least squares: the largest damping [m] (used at a singularity).
        singular_value: damping starts below this smallest singular value of the tip Jacobian [m].
        input_timeout: no new input for this long and the arm holds still [s].
        limit_horizon: joint-limit damper: ``q + limit_horizon * qd`` stays inside the limits [s].
        lead: POSITION setpoints lead the measured joints by ``lead * qd`` [s] (1 / the arm's
            position-loop gain); on a host stall the arm stops at its last setpoint, at most
            ``lead * qd`` further on.
        grasp_distance: the jaws closing within this of a fish's grasp point take it as payload [m].
    """

    rate_hz: float = 100.0
    margin: float = 0.01
    self_margin: float = 0.01
    horizon: float = 0.3
    max_tip_speed: float = 0.1
    speed_fraction: float = 1.0
    a_max: tuple | None = None
    damping: float = 0.02
    singular_value: float = 0.04
    input_timeout: float = 0.5
    limit_horizon: float = 0.2
    lead: float = 0.1
    grasp_distance: float = 0.015

    def __post_init__(self) -> None:
        checks = [
            ("rate_hz", 0 < self.rate_hz <= 1000, "in (0, 1000] Hz"),
            ("margin", self.margin >= 0, "0 or more metres"),
            ("self_margin", self.self_margin >= 0, "0 or more metres"),
            ("horizon", self.horizon > 0, "positive seconds"),
            ("max_tip_speed", 0 < self.max_tip_speed <= 1.0, "in (0, 1] m/s"),
            ("speed_fraction", 0 < self.speed_fraction <= 1, "in (0, 1]"),
            ("damping", self.damping >= 0, "0 or more metres"),
            ("singular_value", self.singular_value > 0, "positive metres"),
            ("input_timeout", self.input_timeout > 0, "positive seconds"),
            ("limit_horizon", self.limit_horizon > 0, "positive seconds"),
            ("lead", 0 < self.lead <= 1, "in (0, 1] s"),
            ("grasp_distance", self.grasp_distance > 0, "positive metres"),
        ]
        for name, ok, allowed in checks:
            if not (ok and math.isfinite(float(getattr(self, name)))):
                raise TeleopError(f"teleop option {name} = {getattr(self, name)!r} is not allowed; it must be {allowed}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def reactive(self) -> ReactiveOptions:
        """The reactive controller's options for the filter's rows (no field, no replans, no anticipation)."""
        return ReactiveOptions(rate_hz=self.rate_hz, margin=self.margin + FILTER_BUFFER,
                               self_margin=self.self_margin + FILTER_BUFFER, horizon=self.horizon, lookahead=0.0,
                               speed_fraction=self.speed_fraction, a_max=self.a_max, limit_horizon=self.limit_horizon,
                               replan=False, escape=False, lead=self.lead)


@dataclass(frozen=True)
class PilotInput:
    """What the pilot asks for at one instant.

    Attributes:
        mode: "tip" (a jaw-tip velocity) or "joint" (joint velocities).
        v: tip mode: (3,) jaw-tip velocity [m/s] in ``frame``; joint mode: (4,) joint velocities [rad/s].
        wrist: tip mode: the wrist's rate [rad/s] (the tip velocity is made by the other three joints).
        jaws: +1 open, -1 close, 0 leave them.
        deadman: the deadman button is held (False: the arm holds still).
        stamp: when this input was read from the device [s, the loop's clock]; an input older than
            ``input_timeout`` holds the arm.
        frame: (3, 3) rotation of the frame ``v`` is given in, in the base frame (a camera's
            orientation); None: the base frame.
        end: the input has ended (a scripted session is over): the run stops.
    """

    mode: str = "tip"
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wrist: float = 0.0
    jaws: int = 0
    deadman: bool = True
    stamp: float = 0.0
    frame: np.ndarray | None = None
    end: bool = False

    def __post_init__(self) -> None:
        if self.mode not in ("tip", "joint"):
            raise TeleopError(f"pilot input mode {self.mode!r} is not allowed; it must be 'tip' or 'joint'")
        v = np.asarray(self.v, dtype=float).reshape(-1)
        n = 3 if self.mode == "tip" else P.NQ
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise TeleopError(f"pilot input in {self.mode} mode needs {n} finite velocities, got {self.v!r}")
        object.__setattr__(self, "v", v)
        if self.jaws not in (-1, 0, 1):
            raise TeleopError(f"pilot input jaws must be -1 (close), 0 (leave) or 1 (open), got {self.jaws!r}")
        if not math.isfinite(float(self.wrist)):
            raise TeleopError(f"pilot input wrist rate must be finite [rad/s], got {self.wrist!r}")


#: Holding still: no input yet.
NO_INPUT = PilotInput(deadman=False, stamp=-math.inf)


@dataclass(frozen=True)
class TeleopTick:
    """One tick's decision.

    Attributes:
        qd_cmd: the pilot's wish as joint velocities [rad/s] (before the filter).
        qd: what is sent [rad/s] (zeros when holding).
        tip_cmd: the jaw-tip velocity asked for, base frame [m/s] (joint mode: the wish's, J qd_cmd).
        tip_sent: the jaw-tip velocity of ``qd`` (J qd) [m/s].
        hold: the arm holds still this tick; binding says why.
        binding: what changed the command: "" (nothing), a pair ``arm|other``, "speed",
            "acceleration", "joint limit", or a hold's reason ("deadman", "input timeout",
            "no input", "hold": no safe motion).
        binding_distance: the binding pair's distance now [m] (nan: not a pair).
        nearest: the pair nearest now, ``arm|other``; nearest_distance [m]; nearest_points:
            (2, 3) its witness points (arm, other) [m].
        clearance: smallest distance now of any pair the arm can change [m] (not the mounting
            tube's with the scene: fixed).
        predicted_min: the filter's smallest predicted clearance minus its margin [m].
        damping: the damped least squares' damping this tick [m] (0: exact).
        jaws: the jaw setpoint [m] (nan: leave them).
        carrying: the name of the fish held (payload), or "".
    """

    qd_cmd: np.ndarray
    qd: np.ndarray
    tip_cmd: np.ndarray
    tip_sent: np.ndarray
    hold: bool
    binding: str
    binding_distance: float
    nearest: str
    nearest_distance: float
    nearest_points: np.ndarray
    clearance: float
    predicted_min: float
    damping: float = 0.0
    jaws: float = math.nan
    carrying: str = ""


def dls(J: np.ndarray, v: np.ndarray, damping: float, threshold: float) -> tuple[np.ndarray, float]:
    """Damped least squares ``x = J^T (J J^T + lambda^2 I)^-1 v`` with the damping growing smoothly
    from 0 at the smallest singular value ``threshold`` to ``damping`` at a singularity
    (Nakamura's adaptive damping): exact away from singularities, bounded and continuous near
    them. Returns ``(x, lambda)``."""
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    smin = float(s[-1])
    lam2 = 0.0 if smin >= threshold else (1.0 - (smin / threshold) ** 2) * damping ** 2
    x = Vt.T @ ((s / (s * s + lam2)) * (U.T @ v)) if lam2 > 0 else np.linalg.lstsq(J, v, rcond=None)[0]
    return x, math.sqrt(lam2)


class TeleopController:
    """The pilot's command through the safety filter, one :meth:`step` per tick (no I/O).

    Args:
        robot: the arm (load it with the jaws open, ``load_robot(jaw_opening=P.JAW_MAX)``: the
            fingers' widest envelope).
        scene: the obstacles. The scene's fish (``scene.fish``) are the pilot's targets, not
            hazards: they are left out of the filter (the jaws must get round them); a fish the
            jaws close on becomes the payload, kept clear of everything like a link.
        options: :class:`TeleopOptions`.
    """

    def __init__(self, robot: Robot, scene: Scene, options: TeleopOptions | None = None) -> None:
        from .. import task  # noqa: F401  (registers the reader of the scene's [[fish]] tables)
        from .controller import ReactiveController

        self.robot = robot
        self.options = o = options or TeleopOptions()
        self.fish = {f.name: f for f in scene.fish}
        hazards = scene.copy()
        for name in self.fish:
            if name in hazards:
                hazards.remove(name)
        self.scene = hazards
        self.core = ReactiveController(robot, hazards, None, o.reactive())  # no field: the pilot is the wish
        self._plain = self.core.collision
        self.kin = self.core.kin
        self.v_lim = self.core.v_lim
        self.carrying = ""
        self.payload = None
        self._tip_fid = robot.frame_id(TIP_FRAME)
        self._at = None  # (q, the pairs' distances there) of the last step

    # -- payload ---------------------------------------------------------------------------------
    def grasp(self, name: str, q) -> None:
        """Carry fish ``name`` from now on, held where it lies relative to the jaws at ``q``."""
        from ..collision.payload import Payload, PayloadCollisionModel

        fish = self.fish.get(name)
        if fish is None:
            raise TeleopError(f"no fish named {name!r} in the scene; its fish are: {', '.join(self.fish) or 'none'}")
        self.payload = Payload.grasped(self.robot, q, fish.name, fish.geometry(), fish.pose())
        self.core.use_collision_model(PayloadCollisionModel(self.robot, self.scene, self.payload, self_collision=True))
        self.carrying = name

    def release(self) -> None:
        """Let the fish go (it stays in the basket: no longer part of the scene)."""
        if self.carrying:
            self.core.use_collision_model(self._plain)
            self.fish.pop(self.carrying, None)
            self.carrying = ""
            self.payload = None

    def fish_in_jaws(self, q) -> str:
        """The fish whose grasp point is within ``grasp_distance`` of the jaws' grip point, or ""."""
        from ..task.goals import grip_point

        T = self.kin.update(q, check=False).frame_pose(TIP_FRAME)
        grip = T.act(grip_point(P.JAW_MAX))
        best, name = self.options.grasp_distance, ""
        for f in self.fish.values():
            d = float(np.linalg.norm(f.grasp_point - grip))
            if d <= best:
                best, name = d, f.name
        return name

    # -- the pilot's wish --------------------------------------------------------------------------
    def tip_jacobian(self, q) -> np.ndarray:
        """(3, 4) Jacobian of the jaw tip's velocity (base frame) at ``q``."""
        return self.kin.update(q, check=False).frame_jacobian(self._tip_fid)[:3]

    def wish(self, q, inp: PilotInput) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """``(qd_cmd, tip_cmd, damping, scaled)``: the pilot's input as joint velocities, inside the
        rated speeds (scaled uniformly: the direction kept; ``scaled`` says so)."""
        J = self.tip_jacobian(q)
        lam = 0.0
        if inp.mode == "joint":
            qd = inp.v.copy()
        else:
            v = inp.v if inp.frame is None else np.asarray(inp.frame, dtype=float) @ inp.v
            speed = float(np.linalg.norm(v))
            if speed > self.options.max_tip_speed:
                v = v * (self.options.max_tip_speed / speed)
            rhs = v - J[:, 3] * inp.wrist
            x, lam = dls(J[:, :3], rhs, self.options.damping, self.options.singular_value)
            qd = np.array([*x, inp.wrist])
        s = float(np.max(np.abs(qd) / self.v_lim))
        scaled = s > 1.0 + 1e-9
        if scaled:
            qd = qd / s
        tip = J @ qd if inp.mode == "joint" else (inp.v if inp.frame is None else np.asarray(inp.frame) @ inp.v)
        if inp.mode == "tip" and float(np.linalg.norm(tip)) > self.options.max_tip_speed:
            tip = tip * (self.options.max_tip_speed / float(np.linalg.norm(tip)))
        return qd, np.asarray(tip, dtype=float), lam, scaled

    # -- one tick --------------------------------------------------------------------------------
    def step(self, t: float, q_meas, inp: PilotInput) -> TeleopTick:
        """The command for the measured joints ``q_meas`` [rad] at ``t`` [s] and the pilot's ``inp``."""
        o = self.options
        core = self.core
        q = np.asarray(q_meas, dtype=float)
        core.update_obstacles(t)
        c, _ = core.constraints(q)
        # inside the filter's margin (the buffer: second-order creep along a surface; a grasp by
        # the floor, a start close to something): the rows push back out at most at
        # FILTER_BUFFER / horizon (7 mm/s), never with a jump
        pairs = core.collision.pairs
        # the pairs the arm can change (the mounting tube's own pairs with the scene are fixed:
        # their rows are zero, and one inside the margin must not make the filter infeasible)
        movable = np.array([not (p.kind == "obstacle" and p.arm_joint == 0) for p in pairs], dtype=bool)
        c = replace(c, h=np.where(movable, np.minimum(c.h, FILTER_BUFFER), np.minimum(c.h, 0.0)))
        d = c.distance
        self._at = (q.copy(), d.copy())
        k_near = int(np.argmin(np.where(movable, d, np.inf))) if movable.any() else -1
        nearest = f"{pairs[k_near].arm_name}|{pairs[k_near].other_name}" if k_near >= 0 else ""
        pts = self._witness(q, k_near)
        clearance = float(d[movable].min()) if movable.any() else math.inf
        J = self.tip_jacobian(q)
        why = ""
        if inp.end or not math.isfinite(inp.stamp):
            why = "no input"
        elif not inp.deadman:
            why = "deadman"
        elif t - inp.stamp > o.input_timeout:
            why = "input timeout"
        if why:
            core.qd_prev = np.zeros(P.NQ)
            zero = np.zeros(P.NQ)
            return TeleopTick(zero, zero, np.zeros(3), np.zeros(3), True, why, math.nan, nearest,
                              float(d[k_near]) if k_near >= 0 else math.inf, pts, clearance,
                              float(c.predicted(zero).min()) if len(d) else math.inf, 0.0,
                              math.nan, self.carrying)  # the jaws hold still too
        qd_cmd, tip_cmd, lam, scaled = self.wish(q, inp)
        # tip mode: "closest" is the jaw tip's velocity error (plus a little joint-space distance,
        # which picks among the motions that make the same tip velocity); joint mode: joint space
        metric = J.T @ J + JOINT_WEIGHT * np.eye(P.NQ) if inp.mode == "tip" else None
        fr = safety_filter(qd_cmd, c, core.options.soft_weight, metric)
        if fr.hold:
            core.qd_prev = np.zeros(P.NQ)
            k = int(np.argmin(c.predicted(np.zeros(P.NQ)))) if len(d) else -1
            return TeleopTick(qd_cmd, fr.qd, tip_cmd, np.zeros(3), True, "hold", float(d[k]) if k >= 0 else math.nan,
                              nearest, float(d[k_near]) if k_near >= 0 else math.inf, pts, clearance, fr.predicted_min,
                              lam, self._jaw_setpoint(inp), self.carrying)
        core.qd_prev = fr.qd
        binding, bd = self._binding(qd_cmd, fr.qd, c, q, scaled)
        return TeleopTick(qd_cmd, fr.qd, tip_cmd, J @ fr.qd, False, binding, bd, nearest,
                          float(d[k_near]) if k_near >= 0 else math.inf, pts, clearance, fr.predicted_min, lam,
                          self._jaw_setpoint(inp), self.carrying)

    def check_setpoint(self, setpoint, q) -> float:
        """The setpoint about to be sent, checked by exact distances at it (not the filter's
        linearised rows): it must keep :data:`SETPOINT_FRACTION` of ``margin`` from the scene (of
        ``self_margin`` between links) on every pair the arm can change, or, for a pair already
        inside that at ``q``, not get closer than it is (within 0.5 mm). The fraction: the
        setpoint is ``lead' qd`` ahead of the arm (10 mm at full speed), where the filter's rows,
        linear about one witness point per pair, can miss up to about 2 mm of a shape's corner
        turning in (measured: 2.3 mm in the 60-s slide along the feed pipe, while the arm itself
        kept 10 mm); the check is the backstop for a filter that fails, not a second filter.
        Raises ExecutionError (the arm is then stopped) naming the pair; returns the setpoint's
        smallest excess over that [m]."""
        from ..exceptions import ExecutionError

        cm = self.core.collision
        q = np.asarray(q, dtype=float)
        if self._at is not None and np.array_equal(self._at[0], q) and len(self._at[1]) == len(cm.pairs):
            now = self._at[1]  # this tick's step measured them at q
        else:
            now = cm.distances(q).distance.copy()
        D = cm.distances(np.asarray(setpoint, dtype=float))
        pairs = cm.pairs
        margin = SETPOINT_FRACTION * np.array([self.options.self_margin if p.kind == "self" else self.options.margin
                                               for p in pairs])
        movable = np.array([not (p.kind == "obstacle" and p.arm_joint == 0) for p in pairs], dtype=bool)
        need = np.minimum(margin, now - SETPOINT_TOLERANCE)
        bad = movable & (D.distance < need)
        if np.any(bad):
            k = int(np.argmax(np.where(bad, need - D.distance, -np.inf)))
            p = pairs[k]
            raise ExecutionError(
                f"the setpoint {np.degrees(setpoint).round(2).tolist()} deg would bring {p.arm_name} to "
                f"{D.distance[k] * 1000:.1f} mm of {p.other_name} (now {now[k] * 1000:.1f} mm; setpoints keep "
                f"{margin[k] * 1000:.1f} mm, half the margin); it was not sent")
        excess = np.where(movable, D.distance - margin, np.inf)
        return float(excess.min()) if len(excess) else math.inf

    def _binding(self, qd_cmd, qd, c, q, scaled) -> tuple[str, float]:
        """What changed the command most: the active clearance row nearest its margin, else a box."""
        changed = float(np.linalg.norm(qd - qd_cmd)) > 1e-6 * max(1.0, float(np.linalg.norm(qd_cmd)))
        if changed and len(c.h):
            pred = c.predicted(qd)
            active = np.flatnonzero(pred < 1e-6)
            if len(active):
                k = int(active[np.argmin(c.distance[active])])
                p = self.core.collision.pairs[k]
                return f"{p.arm_name}|{p.other_name}", float(c.distance[k])
        if changed:
            o = self.options
            lim_lo = (self.robot.q_min - q) / o.limit_horizon
            lim_hi = (self.robot.q_max - q) / o.limit_horizon
            tol = 1e-9
            if np.any((np.abs(qd - lim_lo) < tol) & (lim_lo > -self.v_lim)) or \
                    np.any((np.abs(qd - lim_hi) < tol) & (lim_hi < self.v_lim)):
                return "joint limit", math.nan
            if np.any(np.abs(qd - c.acc_lo) < tol) or np.any(np.abs(qd - c.acc_hi) < tol):
                return "acceleration", math.nan
            return "speed", math.nan
        return ("speed", math.nan) if scaled else ("", math.nan)

    def _witness(self, q, k: int) -> np.ndarray:
        if k < 0:
            return np.full((2, 3), np.nan)
        D = self.core.last_distances
        return np.array([D.point_arm[k], D.point_other[k]])

    def _jaw_setpoint(self, inp: PilotInput) -> float:
        return {1: P.JAW_MAX, -1: P.JAW_MIN}.get(inp.jaws, math.nan)

    def close(self) -> None:
        self.core.close()


# ---------------------------------------------------------------------------------------------
# The loop

#: Columns of the per-tick side file ``REC.ticks.csv`` of a teleop run.
TELEOP_COLUMNS = ("t", "period", "compute", "hold", "binding", "binding_distance", "nearest", "nearest_distance",
                  "clearance", "predicted_min", "damping", "carrying", "jaws_cmd",
                  "tip_cmd_x", "tip_cmd_y", "tip_cmd_z", "tip_sent_x", "tip_sent_y", "tip_sent_z",
                  *(f"qd_cmd_{n}" for n in P.JOINT_NAMES), *(f"qd_{n}" for n in P.JOINT_NAMES),
                  "near_arm_x", "near_arm_y", "near_arm_z", "near_other_x", "near_other_y", "near_other_z")


@dataclass(frozen=True)
class TeleopLog:
    """Per-tick arrays of a teleop run (N ticks): times [s], angles [rad], speeds [rad/s] and [m/s], distances [m]."""

    t: np.ndarray
    q: np.ndarray
    qd_cmd: np.ndarray
    qd: np.ndarray
    tip_cmd: np.ndarray
    tip_sent: np.ndarray
    hold: np.ndarray
    binding: tuple
    binding_distance: np.ndarray
    nearest: tuple
    nearest_distance: np.ndarray
    clearance: np.ndarray
    carrying: tuple
    compute: np.ndarray
    period: np.ndarray


@dataclass(frozen=True)
class TeleopResult:
    """What a teleop run did.

    Attributes:
        message: why it ended.
        ticks: control ticks; duration: run time [s] (simulated or real).
        log: :class:`TeleopLog`.
        timing: :class:`~.loop.LoopTiming` of the per-tick compute (filter included) and periods.
        interrupted: the KeyboardInterrupt (Ctrl-C, or a stop signal turned into one) that ended
            it, or False (the arm was stopped, the recording kept).
    """

    message: str
    ticks: int
    duration: float
    log: TeleopLog
    timing: object
    interrupted: BaseException | bool = False

    @property
    def bindings(self) -> Counter:
        """Ticks per binding constraint (the "" key: the command went through unchanged)."""
        return Counter(self.log.binding)

    @property
    def closest(self) -> tuple[str, float]:
        """The pair that came closest (the controller's own measure at the measured joints) and how close [m]."""
        if not len(self.log.nearest_distance):
            return "", math.inf
        k = int(np.argmin(self.log.nearest_distance))
        return self.log.nearest[k], float(self.log.nearest_distance[k])

    def summary(self) -> list[str]:
        """The lines printed when a run stops."""
        n = max(1, self.ticks)
        b = self.bindings
        moved = sum(v for k, v in b.items() if k not in ("deadman", "input timeout", "no input", "hold"))
        lines = [f"{self.message}: {self.ticks} ticks, {self.duration:.2f} s",
                 f"command through unchanged on {b.get('', 0)} ticks ({100 * b.get('', 0) / n:.1f} %), changed by the "
                 f"filter on {moved - b.get('', 0)}, held on {n - moved}"]
        for k, v in b.most_common():
            if k:
                lines.append(f"  {k}: {v} ticks ({100 * v / n:.1f} %)")
        pair, d = self.closest
        if pair:
            lines.append(f"closest approach {d * 1000:.1f} mm ({pair.replace('|', ' - ')}), measured joints")
        lines.append(f"timing: {self.timing.summary()}")
        return lines


def setpoint_lead(lead: float, period: float) -> float:
    """How far ahead along ``qd`` the POSITION setpoint goes [s] so that the arm's position loop
    (gain ``1 / lead``) travels ``qd * period`` in one period: ``period / (1 - exp(-period / lead))``
    (about ``lead + period / 2``; ``lead`` alone would leave the arm ``period / (2 lead)`` slow,
    5 % at 100 Hz)."""
    return period / (1.0 - math.exp(-period / lead))


class TeleopSource:
    """One tick of teleoperation as a source of setpoints: ``source(t, q) -> POSITION setpoint [rad] or None``.

    Polls the pilot, takes or lets go of a fish (the jaws closing within ``grasp_distance`` of it,
    opening), runs :meth:`TeleopController.step` and returns the setpoint ``q + lead' qd``
    (:func:`setpoint_lead`; ``q`` when holding), or None once the pilot's input has ended. The
    tick's decision stays in :attr:`tick` (and the input in :attr:`input`, the step's cost in
    :attr:`compute` [s]); :meth:`packets` gives the tick's packets. This is the shape of a
    per-tick source for a guarded execution path (a setpoint checked before it is sent); the
    run loop here is :func:`run_teleop`.
    """

    def __init__(self, ctrl: TeleopController, pilot) -> None:
        self.ctrl, self.pilot = ctrl, pilot
        o = ctrl.options
        self.lead = setpoint_lead(o.lead, o.period)
        self.tick: TeleopTick | None = None
        self.input: PilotInput | None = None
        self.compute = 0.0
        self._jaws_moving = False

    def __call__(self, t: float, q) -> np.ndarray | None:
        ctrl = self.ctrl
        q = np.asarray(q, dtype=float)
        inp = self.pilot(t)
        w0 = time.perf_counter()
        if inp.jaws < 0 and not ctrl.carrying and not inp.end:
            name = ctrl.fish_in_jaws(q)
            if name:
                ctrl.grasp(name, q)
        elif inp.jaws > 0 and ctrl.carrying:
            ctrl.release()
        tick = ctrl.step(t, q, inp)
        self.tick, self.input = tick, inp
        self.compute = time.perf_counter() - w0
        if inp.end:
            return None
        return q.copy() if tick.hold else np.clip(q + self.lead * tick.qd, ctrl.robot.q_min, ctrl.robot.q_max)

    def packets(self, q) -> tuple[list, np.ndarray]:
        """This tick's packets and the joints' setpoint [rad]: POSITION ``q + lead' qd`` (VELOCITY 0
        when holding: the arm stops where it is), and the jaws (POSITION to the end they are driven
        to while open/close is held; VELOCITY 0 once let go)."""
        from ..bridge.protocol import position_packet, velocity_packet

        tick = self.tick
        q = np.asarray(q, dtype=float)
        if tick.hold:
            packets, cmd_pos = [velocity_packet(d, 0.0) for d in P.DEVICE_IDS], q.copy()
        else:
            cmd_pos = np.clip(q + self.lead * tick.qd, self.ctrl.robot.q_min, self.ctrl.robot.q_max)
            packets = [position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, cmd_pos)]
        if math.isfinite(tick.jaws):
            packets.append(position_packet(P.JAW_DEVICE_ID, tick.jaws / P.MM))
        elif self._jaws_moving:
            packets.append(velocity_packet(P.JAW_DEVICE_ID, 0.0))
        self._jaws_moving = math.isfinite(tick.jaws)
        return packets, cmd_pos


class TeleopRecording:
    """What a teleop run keeps, tick by tick: the arrays of :class:`TeleopLog` and, with ``record``,
    REC.csv (the bridge's ``t,cmd_*,meas_*``, ``# key: value`` trailer lines) and REC.ticks.csv
    (:data:`TELEOP_COLUMNS`), flushed every tick (an interrupted run keeps every tick so far)."""

    KEYS = ("t", "q", "qd_cmd", "qd", "tip_cmd", "tip_sent", "hold", "binding", "binding_distance", "nearest",
            "nearest_distance", "clearance", "carrying", "compute", "period")

    def __init__(self, record: str | Path | None = None) -> None:
        from .loop import sidecar_paths

        self.record = record
        self.rec = self._tick_f = None
        if record is not None:
            from ..bridge.recording import CsvRecorder

            self.rec = CsvRecorder(record)
            self._tick_f = open(sidecar_paths(record)[1], "w", newline="")
            self._tick_w = csv.writer(self._tick_f)
            self._tick_w.writerow(TELEOP_COLUMNS)
        self.L: dict[str, list] = {k: [] for k in self.KEYS}

    def add(self, t: float, q, tick: TeleopTick, setpoint, compute: float, period: float) -> None:
        row = dict(t=t, q=q, qd_cmd=tick.qd_cmd, qd=tick.qd, tip_cmd=tick.tip_cmd, tip_sent=tick.tip_sent,
                   hold=tick.hold, binding=tick.binding, binding_distance=tick.binding_distance, nearest=tick.nearest,
                   nearest_distance=tick.nearest_distance, clearance=tick.clearance, carrying=tick.carrying,
                   compute=compute, period=period)
        for key in self.KEYS:
            self.L[key].append(row[key])
        if self.rec is not None:
            self.rec.append(t, setpoint, q)
            self._tick_w.writerow([f"{t:.6f}", f"{period:.6f}", f"{compute:.6f}", int(tick.hold), tick.binding,
                                   f"{tick.binding_distance:.6g}", tick.nearest, f"{tick.nearest_distance:.6g}",
                                   f"{tick.clearance:.6g}", f"{tick.predicted_min:.6g}", f"{tick.damping:.6g}",
                                   tick.carrying, f"{tick.jaws:.6g}",
                                   *(f"{v:.6g}" for v in (*tick.tip_cmd, *tick.tip_sent, *tick.qd_cmd, *tick.qd)),
                                   *(f"{v:.6g}" for v in tick.nearest_points.reshape(-1))])
            self._tick_f.flush()

    def result(self, message: str, period: float, interrupted=False) -> TeleopResult:
        """The run's :class:`TeleopResult` (and the recording closed with its summary)."""
        result = _result(self.L, message, period, interrupted)
        self.close(message, result)
        return result

    def close(self, message: str, result: TeleopResult | None = None) -> None:
        """Close the files; REC.csv ends with the status, the message and (with ``result``) the summary."""
        _finish(self.rec, self._tick_f, self.record, message, result)


def run_teleop(ctrl: TeleopController, arm, clock, pilot, *, record: str | Path | None = None,
               duration: float | None = None, progress=None, tick_guard=None) -> TeleopResult:
    """Stream the pilot's filtered command to ``arm`` at the options' rate on ``clock``.

    ``pilot(t) -> PilotInput`` is polled once a tick (:mod:`.pilot`'s sources). The run ends when
    the pilot's input ends (``end``), after ``duration`` [s], or on Ctrl-C / SIGTERM
    (``KeyboardInterrupt``: the arm is stopped, the recording kept, the result returned with
    ``interrupted``). Every tick (:class:`TeleopSource`): the measured joints, the pilot's input,
    the filter (:meth:`TeleopController.step`), the setpoint checked
    (:meth:`TeleopController.check_setpoint`; a failing one raises ExecutionError, not sent, the
    arm stopped), POSITION ``q + lead' qd`` (VELOCITY 0 when holding: the deadman released, the
    input stale, or no safe motion) and the jaws' setpoint. A fish is taken as payload when the
    jaws close within ``grasp_distance`` of it, let go when they open.

    ``record``: see :class:`TeleopRecording`. The arm is left holding still in standby.
    ``tick_guard``: anything with ``measured(q, fresh=...)`` and ``commanded(setpoint or None, q)``
    that raises to stop the run (the guarded execution path's per-tick guard: tracking, frozen
    and stale feedback), shown every reading and every setpoint sent (None: a hold).
    """
    o = ctrl.options
    period = o.period
    recording = TeleopRecording(record)
    message, interrupted = "stopped", False
    t0 = clock.now()
    last_start = None
    source = TeleopSource(ctrl, pilot)
    k = 0
    try:
        while True:
            clock.sleep_until(t0 + k * period)
            start = clock.now()
            te = start - t0
            q = arm.read()
            if tick_guard is not None:
                tick_guard.measured(q, fresh=getattr(arm, "fresh", True))
            source(te, q)
            tick, inp, compute = source.tick, source.input, source.compute
            packets, cmd_pos = source.packets(q)
            if not tick.hold:
                w0 = time.perf_counter()
                ctrl.check_setpoint(cmd_pos, q)  # raises: not sent, the arm stopped
                compute += time.perf_counter() - w0
            if getattr(arm, "fresh", True) is False and not tick.hold:
                packets = []  # this tick's reading was missing or implausible: command nothing from it
            arm.send(packets)
            if tick_guard is not None and (tick.hold or packets):  # no packet: the last command goes on
                tick_guard.commanded(None if tick.hold else cmd_pos, q)
            per = (start - last_start) if last_start is not None else period
            last_start = start
            recording.add(te, q, tick, cmd_pos, compute, per)
            if progress is not None:
                progress(te, tick)
            if inp.end:
                message = f"the pilot's input ended at t = {te:.2f} s"
                break
            if duration is not None and te >= duration:
                message = f"stopped after {te:.2f} s (duration)"
                break
            nxt = k + 1
            if not clock.simulated and clock.now() - (t0 + nxt * period) > period:  # fell behind: skip ticks
                nxt = int((clock.now() - t0) / period) + 1
            k = nxt
    except KeyboardInterrupt as e:  # Ctrl-C, or a stop signal the command turned into one
        message, interrupted = "interrupted", e
    except BaseException as e:
        arm.stop()
        recording.close(f"{type(e).__name__}: {e}")
        ctrl.close()
        raise
    arm.stop()
    ctrl.close()
    return recording.result(message, period, interrupted)


def _result(L, message, period, interrupted) -> TeleopResult:
    from .loop import LoopTiming

    def arr(key, shape=None):
        a = np.array(L[key], dtype=float)
        return a.reshape(-1, shape) if shape else a

    per = arr("period")
    log = TeleopLog(arr("t"), arr("q", P.NQ), arr("qd_cmd", P.NQ), arr("qd", P.NQ), arr("tip_cmd", 3),
                    arr("tip_sent", 3), arr("hold").astype(bool), tuple(L["binding"]), arr("binding_distance"),
                    tuple(L["nearest"]), arr("nearest_distance"), arr("clearance"), tuple(L["carrying"]),
                    arr("compute"), per)
    timing = LoopTiming.of(log.compute, per[1:] if len(per) > 1 else per, period)
    return TeleopResult(message, len(log.t), float(log.t[-1]) if len(log.t) else 0.0, log, timing, interrupted)


def _finish(rec, tick_f, record, message, result) -> None:
    if tick_f is not None and not tick_f.closed:
        tick_f.close()
    if rec is None:
        return
    rec.close()
    with open(record, "a") as f:
        f.write(f"# status: {'interrupted' if result is not None and result.interrupted else 'stopped'}\n"
                f"# message: {message}\n")
        if result is not None:
            pair, d = result.closest
            f.write(f"# timing: {result.timing.summary()}\n# closest: {pair} {d:.6f}\n")
            for k, v in result.bindings.most_common():
                f.write(f"# binding {k or 'none'}: {v}\n")


def check_start(ctrl: TeleopController, q) -> None:
    """Refuse (TeleopError) a start in collision: the filter cannot make that safe."""
    D = ctrl.core.collision.distances(q)
    if D.min_distance <= 0:
        p = D.closest()
        raise TeleopError(f"the start configuration is in collision: {p.arm_name} touches {p.other_name} "
                          f"({D.min_distance * 1000:.1f} mm)")


def simulate_teleop(robot: Robot, scene: Scene, q_start, pilot, options: TeleopOptions | None = None, *,
                    record=None, duration=None, progress=None, clock=None, arm=None) -> TeleopResult:
    """A teleop run against the in-process simulated arm (the emulator's dynamics) on the simulated clock."""
    from ..bridge.arm import SimulatedArm
    from .loop import SimClock

    q_start = robot.check_q(q_start, name="q_start")
    clock = clock or SimClock()
    arm = arm or SimulatedArm(q_start, clock)
    ctrl = TeleopController(robot, scene, options)
    check_start(ctrl, q_start)
    return run_teleop(ctrl, arm, clock, pilot, record=record, duration=duration, progress=progress)


__all__ = ["BINDINGS", "FILTER_BUFFER", "JOINT_WEIGHT", "NO_INPUT", "PilotInput", "SETPOINT_FRACTION", "TELEOP_COLUMNS", "TeleopController", "TeleopError",
           "TeleopLog", "TeleopOptions", "TeleopRecording", "TeleopResult", "TeleopSource", "TeleopTick", "check_start", "dls", "run_teleop",
           "setpoint_lead", "simulate_teleop"]
