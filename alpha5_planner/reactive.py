"""Reactive mode: the potential field as a real-time controller around moving obstacles.

Every tick (100 Hz by default) :class:`ReactiveController` reads the arm's measured joints and the
obstacles' current poses and returns a joint-velocity command:

1. **Obstacles now.** Obstacles with a ``velocity`` in the scene are put where their straight-line
   motion has taken them (:meth:`Scene.set_time`); an :class:`ObstacleSource` (a callable
   ``(t) -> {name: position}``: :class:`ScriptedSource` for scripted motion, :class:`PoseStream`
   for poses pushed by a perception thread) moves the others with :meth:`Scene.move`. Each
   obstacle's velocity comes from the scene, from the source (``velocities(t)``) or, failing
   both, from the difference of its last two positions.
2. **The field's wish.** ``qd_des = -gain * grad U(q)`` of the ``pf`` field (joint attraction to
   the goal + repulsion on the real link shapes), scaled uniformly into the rated speeds.
   While following a replanned path the joint attraction is replaced by a pull towards a carrot
   point ``carrot_lead`` rad ahead along the path; the repulsion stays.
3. **The safety filter.** For every pair (link-obstacle and link-link) at distance ``d`` with unit
   normal ``n`` (from the other shape's nearest point to the arm's), the arm point's Jacobian
   ``J_p`` (minus the other link point's, for a self pair) and the obstacle's velocity ``v_o``,
   the clearance predicted a ``horizon`` ahead must stay above the margin::

       d + horizon * (n . J_p qd  -  n . v_o)  >=  margin

   These are linear in ``qd`` (the *hard* rows); together with the speed box (rated speeds), the
   acceleration box (``a_max`` over one period) and a joint-limit damper they bound ``qd``.
   **Anticipation** adds *soft* rows: each moving obstacle's swept volume over ``lookahead``
   seconds (a capsule of its bounding radius from where it is to where it will be, stopping at its
   ``until``) must be left, ``d_s + tau n_s . J_p qd >= margin``, with ``n_s`` pointing sideways
   out of the path and ``tau`` the obstacle's time to get there; so the arm steps out of an
   obstacle's path seconds ahead, while that is still feasible, instead of braking when it arrives.
   Each soft row has a slack, weighted by ``soft_weight``. **Escape check** (``escape``): while a
   moving obstacle is near, the filtered command and a fixed set of candidate velocities are rolled
   forward (acceleration-limited ramp, then held; obstacles on their straight lines) over
   :data:`ESCAPE_TIMES`; if the command's rollout comes within ``margin + ESCAPE_BUFFER``, the
   candidate with the best rollout clearance is filtered (hard rows) instead: the side the arm can
   actually get out on, not the one the soft rows' linearisation asks for. The command is the ``qd`` nearest to
   ``qd_des`` inside them (a least-distance problem solved exactly through non-negative least
   squares, Lawson & Hanson's LDP). If that is infeasible the acceleration box is dropped and the
   command is the one nearest the present velocity (the arm brakes or swerves as hard as it can);
   if even that cannot keep every hard prediction above the margin (an obstacle closes in faster
   than the arm can retreat, or drives into the fixed base), the command is **zero velocity: the arm
   holds**. Holding is not terminal: every tick the filter is tried again and the arm resumes as
   soon as a safe motion exists (the obstacle has passed); the run ends **"held"** only if the
   hold lasts ``hold_timeout``, or the measured clearance drops below the margin while holding.
   Every non-zero command satisfies the hard prediction check; a hold adds no motion of its own.
   At the goal the controller keeps guarding (``wait_clear``) until no moving obstacle closes in on
   the arm any more (per convex link shape and straight-line obstacle motion, a distance that has
   stopped decreasing never decreases again), then ends "reached".
4. **Stuck -> replan.** A :class:`~alpha5_planner.search.minima.ProgressMonitor` over
   ``stuck_window`` seconds of ticks (reset whenever the safety filter is what slows the arm, so
   yielding to a passing obstacle is not "stuck") fires when the field has stopped making progress.
   The complete planner (``plan(..., method="auto")``) is then asked for a path from the measured
   ``q`` with the obstacles frozen where they are; the arm follows it (carrot) while the repulsion
   and the filter keep watching the obstacles as they move. On a real-time clock the planner runs
   in a worker thread and the loop keeps going meanwhile; on the simulated clock it runs inline
   and costs no simulated time (so simulated runs are deterministic).

:func:`run` is the fixed-rate loop around an *arm* (:class:`SimulatedArm`: the emulator's
:class:`~alpha5_planner.bridge.emulator.ArmModel` in-process on a :class:`SimClock`;
:class:`BridgeArm`: the serial bridge to the emulator or the arm on a :class:`RealClock`). It
records the bridge's CSV (``t,cmd_*,meas_*``) plus two side files (see :func:`sidecar_paths`),
times every tick, and leaves the arm safe: holding the goal when reached, otherwise VELOCITY 0
then STANDBY (also on Ctrl-C or any error), with the recording kept.

Commands to the arm: ``command="position"`` (default) sends POSITION ``q + lead * qd`` (the
arm's position loop of gain ``1/lead`` turns it into the velocity ``qd``; if the link dies the arm
stops at most ``lead * qd`` further on), ``command="velocity"`` sends VELOCITY ``qd``.
"""

from __future__ import annotations

import concurrent.futures
import csv
import enum
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from . import params as P
from .collision import CollisionModel
from .exceptions import Alpha5Error, BridgeError, ConfigurationError, FeedbackLostError, SceneError
from .kinematics import Kinematics
from .planners.pf import PFOptions
from .robot import Robot
from .scene import Obstacle, Scene
from .search.minima import ProgressMonitor


#: Replanned paths keep this much more than the filter's margin [m], so the filter never blocks them.
PLAN_EXTRA_MARGIN = 0.015
#: Swept volumes further than this beyond the margin give no soft row [m].
SOFT_RANGE = 0.15
#: A pair's obstacle approaching faster than this counts as closing in [m/s].
CLOSING_SPEED = 1e-4
#: Where the swept volumes of obstacles that do not move are parked (far from everything) [m].
_PARKED = 1e3
#: Escape check: look-ahead instants of the candidate rollouts [s].
ESCAPE_TIMES = (0.1, 0.2, 0.35, 0.5, 0.7, 0.9, 1.2, 1.5, 1.9, 2.4, 3.0)
#: Escape check: a rollout keeping this much beyond the margin is safe enough [m].
ESCAPE_BUFFER = 0.015
#: Escape check: only while a moving obstacle is this close to the arm [m].
ESCAPE_RANGE = 0.3


def _bounding_radius(ob) -> float:
    """Radius of a sphere about the obstacle's origin that holds its shape [m] (its swept capsule's radius)."""
    g = ob.geometry
    if ob.kind == "sphere":
        return float(g.radius)
    if ob.kind == "point":
        return 1e-3
    g.computeLocalAABB()
    return float(g.aabb_radius)


def _point_jacobians(kin, joints: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(m, 3, 4) linear-velocity Jacobians of world points fixed on the bodies of ``joints``."""
    import pinocchio as pin

    out = np.empty((len(joints), 3, P.NQ))
    for j in np.unique(joints):
        J = pin.getJointJacobian(kin.model, kin.data, int(j), pin.LOCAL_WORLD_ALIGNED)
        sel = joints == j
        r = points[sel] - kin.data.oMi[int(j)].translation
        # v_p = v_o + w x r, column by column: J_v - r x J_w
        out[sel] = J[None, :3, :] - np.cross(r[:, None, :], J[3:].T[None, :, :]).transpose(0, 2, 1)
    return out


class ReactiveError(Alpha5Error, ValueError):
    """Reactive-mode settings or inputs that cannot be used (the message says what is allowed)."""


class Outcome(str, enum.Enum):
    """How a reactive run ended."""

    REACHED = "reached"
    HELD = "held"
    TIMEOUT = "stopped by timeout"
    INTERRUPTED = "interrupted"
    FAULT = "fault"

    def __str__(self) -> str:
        return self.value


#: Exit status of ``alpha5 react`` per outcome (2 is bad input, refused before anything moved).
EXIT_CODES = {Outcome.REACHED: 0, Outcome.FAULT: 1, Outcome.HELD: 3, Outcome.TIMEOUT: 4, Outcome.INTERRUPTED: 130}


@dataclass(frozen=True)
class ReactiveOptions:
    """Settings of the reactive controller. Units in brackets.

    Attributes:
        rate_hz: control rate [Hz]; the loop's budget is one period.
        gain: field gain, ``qd_des = -gain * grad U`` [1/s] (U is unitless per rad of joint error).
        speed_fraction: fraction of the rated speeds the command may use [-].
        a_max: joint acceleration limits [rad/s^2] (None: ``params.A_MAX``).
        margin: clearance to every obstacle the predictions must keep [m].
        self_margin: clearance between non-adjacent links the predictions must keep [m].
        horizon: prediction horizon of the clearance constraints [s] (the hard rows).
        lookahead: anticipation: each moving obstacle's swept volume over this far ahead [s] (a
            capsule from where it is to where it will be) gives the filter soft rows, so the arm
            leaves the obstacle's path sideways while that is still feasible; 0: off.
        soft_weight: cost of violating the soft rows against departing from the field's wish
            [(rad/s)^2 / m^2]; large: anticipation first.
        limit_horizon: joint-limit damper: ``q + limit_horizon * qd`` stays inside the limits [s].
        goal_tolerance: reached when ``|q - q_goal| <`` this [rad] (the thesis's 2 deg).
        stuck_window: time without progress of the field before it counts as stuck [s].
        stuck_travel: ... "without progress" = moved less than this over the window [rad].
        replan: ask the complete planner for a path when stuck.
        max_replans: at most this many replans in a run.
        replan_time_limit: budget of each replan [s].
        carrot_lead: how far ahead along a replanned path the carrot is [rad].
        path_repulsion: weight of the repulsion while following a replanned path [-] (the path is
            already clear of the obstacles it was planned around; the filter still guards every tick).
            Its component against the carrot's direction is dropped: it can push the arm off the
            path sideways, never stall it on a path that passes close to an obstacle.
        goal_fade: within this distance of the goal the repulsion fades linearly to zero [rad], so
            a goal near an obstacle is reached exactly (the filter keeps the margin); 0: no fade.
        timeout: the run stops (arm held, status "stopped by timeout") after this long [s].
        hold_timeout: a hold that lasts this long ends the run "held" [s]; a shorter one resumes as
            soon as a safe motion exists again (the filter is feasible).
        wait_clear: at the goal, keep guarding (field + filter) until no moving obstacle closes in
            on the arm any more before ending "reached".
        hold_linger: after a final hold, keep recording (commanding zero) this long before standby [s].
        escape: escape check: while a moving obstacle is near, roll the filtered command and a
            fixed set of candidate velocities (stay, each joint at its rated speed either way, the
            16 corners, the field's wish) forward over ``ESCAPE_TIMES`` with the arm's
            acceleration limits and the obstacles' straight-line motion; if the command's rollout
            comes within ``margin + ESCAPE_BUFFER`` of an obstacle, the candidate with the best
            rollout clearance becomes the wish (soft rows set aside; the hard rows still filter it).
        command: "position" (POSITION q + lead qd) or "velocity" (VELOCITY qd).
        lead: position command: setpoint lead along qd [s] (1 / the arm's position-loop gain).
        pf: the field's options (see :class:`~alpha5_planner.planners.pf.PFOptions`).
        seed: seed of the replanner's generator.
    """

    rate_hz: float = 100.0
    gain: float = 2.0
    speed_fraction: float = 0.9
    a_max: tuple | None = None
    margin: float = 0.01
    self_margin: float = 0.002
    horizon: float = 0.3
    lookahead: float = 3.0
    soft_weight: float = 1e6
    limit_horizon: float = 0.2
    goal_tolerance: float = math.radians(2.0)
    stuck_window: float = 1.0
    stuck_travel: float = 0.02
    replan: bool = True
    max_replans: int = 3
    replan_time_limit: float = 5.0
    carrot_lead: float = 0.3
    path_repulsion: float = 0.1
    goal_fade: float = 0.2
    timeout: float = 30.0
    hold_timeout: float = 2.0
    wait_clear: bool = True
    hold_linger: float = 0.5
    escape: bool = True
    command: str = "position"
    lead: float = 0.1
    pf: PFOptions = field(default_factory=PFOptions)
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.pf, dict):
            object.__setattr__(self, "pf", PFOptions(**self.pf))
        checks = [
            ("rate_hz", 0 < self.rate_hz <= 1000, "in (0, 1000] Hz"),
            ("gain", self.gain > 0, "positive [1/s]"),
            ("speed_fraction", 0 < self.speed_fraction <= 1, "in (0, 1]"),
            ("margin", self.margin >= 0, "0 or more metres"),
            ("self_margin", self.self_margin >= 0, "0 or more metres"),
            ("horizon", self.horizon > 0, "positive seconds"),
            ("lookahead", self.lookahead == 0 or self.lookahead > self.horizon, "0 (off) or more than horizon [s]"),
            ("soft_weight", self.soft_weight > 0, "positive [(rad/s)^2 / m^2]"),
            ("limit_horizon", self.limit_horizon > 0, "positive seconds"),
            ("goal_tolerance", self.goal_tolerance > 0, "positive radians"),
            ("stuck_window", self.stuck_window > 0, "positive seconds"),
            ("stuck_travel", self.stuck_travel > 0, "positive radians"),
            ("max_replans", self.max_replans >= 0, "0 or more"),
            ("replan_time_limit", self.replan_time_limit > 0, "positive seconds"),
            ("carrot_lead", self.carrot_lead > 0, "positive radians"),
            ("path_repulsion", self.path_repulsion >= 0, "0 or more"),
            ("goal_fade", self.goal_fade >= 0, "0 or more radians"),
            ("timeout", self.timeout > 0, "positive seconds"),
            ("hold_timeout", self.hold_timeout >= 0, "0 or more seconds"),
            ("hold_linger", self.hold_linger >= 0, "0 or more seconds"),
            ("command", self.command in ("position", "velocity"), "'position' or 'velocity'"),
            ("lead", 0 < self.lead <= 1, "in (0, 1] s"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ReactiveError(f"reactive option {name} = {getattr(self, name)!r} is not allowed; it must be {allowed}")
        if self.a_max is not None:
            a = np.asarray(self.a_max, dtype=float)
            if a.shape != (P.NQ,) or not np.all(a > 0):
                raise ReactiveError(f"reactive option a_max must be 4 positive accelerations [rad/s^2], got {self.a_max!r}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


# ---------------------------------------------------------------------------------------------
# Obstacle sources: callbacks and pose streams


@runtime_checkable
class ObstacleSource(Protocol):
    """Anything called once per tick with the run's time [s] that returns ``{name: position [m]}``.

    The named obstacles are moved there (:meth:`Scene.move`) before the field and the filter look
    at them. A source may also have ``velocities(t) -> {name: velocity [m/s]}``; otherwise the
    controller differentiates the positions it is given.
    """

    def __call__(self, t: float) -> Mapping[str, object]: ...


class ScriptedSource:
    """Obstacles moved along scripted piecewise-linear tracks (for tests and demos).

    Args:
        tracks: ``{name: (times [s], positions (k, 3) [m])}``; before the first time an obstacle is
            at its first position, after the last at its last.
    """

    def __init__(self, tracks: Mapping[str, tuple]) -> None:
        self.tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name, (times, positions) in tracks.items():
            t = np.asarray(times, dtype=float)
            p = np.asarray(positions, dtype=float)
            if t.ndim != 1 or p.shape != (t.size, 3) or t.size == 0 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(p)):
                raise SceneError(f"scripted track {name!r}: needs increasing times (k,) [s] and finite positions (k, 3) [m], "
                                 f"got shapes {t.shape} and {p.shape}")
            self.tracks[name] = (t, p)

    def __call__(self, t: float) -> dict[str, np.ndarray]:
        return {n: np.array([np.interp(t, ts, ps[:, i]) for i in range(3)]) for n, (ts, ps) in self.tracks.items()}

    def velocities(self, t: float) -> dict[str, np.ndarray]:
        out = {}
        for n, (ts, ps) in self.tracks.items():
            k = int(np.searchsorted(ts, t, side="right"))
            if k == 0 or k >= ts.size:
                out[n] = np.zeros(3)
            else:
                out[n] = (ps[k] - ps[k - 1]) / (ts[k] - ts[k - 1])
        return out


class PoseStream:
    """The latest obstacle poses pushed from another thread (a perception system, a ROS bridge).

    ``push(name, position, stamp)`` stores a measurement; the controller calls the stream each tick
    and gets the latest position of every obstacle pushed so far. Velocities are estimated from
    each obstacle's last two stamped measurements [m/s].
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last: dict[str, tuple[float, np.ndarray]] = {}
        self._velocity: dict[str, np.ndarray] = {}

    def push(self, name: str, position, stamp: float | None = None) -> None:
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SceneError(f"pose stream: obstacle {name!r} needs a finite position (3,) [m], got {position!r}")
        stamp = time.monotonic() if stamp is None else float(stamp)
        with self._lock:
            prev = self._last.get(name)
            if prev is not None and stamp > prev[0]:
                self._velocity[name] = (p - prev[1]) / (stamp - prev[0])
            self._last[name] = (stamp, p)

    def __call__(self, t: float) -> dict[str, np.ndarray]:
        with self._lock:
            return {n: p.copy() for n, (_, p) in self._last.items()}

    def velocities(self, t: float) -> dict[str, np.ndarray]:
        with self._lock:
            return {n: self._velocity.get(n, np.zeros(3)).copy() for n in self._last}


# ---------------------------------------------------------------------------------------------
# The safety filter


@dataclass(frozen=True)
class Constraints:
    """The linear constraints of one tick: ``G qd >= h`` (hard clearance rows), the soft rows and the boxes.

    Attributes:
        G: (m, 4) hard clearance rows, ``horizon * n . J_p`` [m s/rad].
        h: (m,) right-hand sides, ``margin - d + horizon * n . v_o`` [m].
        pairs: (m,) index of each row's pair in the collision model.
        distance: (m,) the pairs' distances [m].
        lo, hi: (4,) the speed/limit box [rad/s]; acc_lo, acc_hi: (4,) the acceleration box [rad/s].
        G_soft: (s, 4) anticipation rows, ``tau * n_s . J_p`` for an obstacle's swept volume
            (its path over the lookahead), ``tau`` = when it gets there [m s/rad].
        h_soft: (s,) their right-hand sides, ``margin - d_s`` [m] (``d_s``: distance to the sweep).
        tau_soft: (s,) each soft row's time to arrival [s].
    """

    G: np.ndarray
    h: np.ndarray
    pairs: np.ndarray
    distance: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    acc_lo: np.ndarray
    acc_hi: np.ndarray
    G_soft: np.ndarray = field(default_factory=lambda: np.zeros((0, P.NQ)))
    h_soft: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tau_soft: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def predicted(self, qd) -> np.ndarray:
        """Predicted clearance minus the margin per hard row [m] (>= 0: the row holds)."""
        return self.G @ np.asarray(qd, dtype=float) - self.h

    def predicted_soft(self, qd) -> np.ndarray:
        """Predicted clearance to the swept volumes minus the margin per soft row [m]."""
        return self.G_soft @ np.asarray(qd, dtype=float) - self.h_soft


def least_distance(qd_des: np.ndarray, G: np.ndarray, h: np.ndarray, tol: float = 1e-9) -> np.ndarray | None:
    """The point nearest ``qd_des`` with ``G qd >= h``, or None if there is none.

    Lawson & Hanson's least-distance programming through NNLS: exact, no iterations to tune.
    """
    from scipy.optimize import nnls

    rhs = h - G @ qd_des  # constraints on z = qd - qd_des: G z >= rhs
    norms = np.linalg.norm(G, axis=1)
    zero = norms < 1e-12
    if np.any(rhs[zero] > tol):
        return None
    G, rhs, norms = G[~zero], rhs[~zero], norms[~zero]
    if not len(rhs) or np.all(rhs <= 0):
        return qd_des.copy()
    G, rhs = G / norms[:, None], rhs / norms
    n = G.shape[1]
    E = np.vstack([G.T, rhs[None, :]])
    f = np.zeros(n + 1)
    f[n] = 1.0
    u, _ = nnls(E, f, maxiter=50 * E.shape[1])
    r = E @ u - f
    if np.linalg.norm(r) < 1e-10 or r[n] > -1e-12:
        return None
    z = -r[:n] / r[n]
    if np.any(G @ z < rhs - 1e-7):
        return None
    return qd_des + z


@dataclass(frozen=True)
class FilterResult:
    """The safety filter's decision.

    Attributes:
        qd: the command [rad/s] (zeros when holding).
        hold: no feasible command keeps every hard prediction above the margin.
        relaxed: feasible only without the acceleration box.
        limited: a clearance row (hard or soft) is active (the filter, not the field, set the command).
        predicted_min: smallest hard predicted clearance minus margin under ``qd`` [m] (inf: no rows).
        soft_violation: how far the soft rows (anticipation) are violated under ``qd`` [m] (0: all hold).
    """

    qd: np.ndarray
    hold: bool
    relaxed: bool
    limited: bool
    predicted_min: float
    soft_violation: float = 0.0


def safety_filter(qd_des: np.ndarray, c: Constraints, soft_weight: float = 1e6) -> FilterResult:
    """Nearest command to ``qd_des`` inside the constraints; hold if there is none (module docstring).

    Each soft row has its own slack ``s_i >= 0`` [m] (``G_soft qd + s >= h_soft``) and the objective
    is ``|qd - qd_des|^2 + soft_weight |s|^2``: still one least-distance problem (in
    ``(qd, sqrt(w) s)``), always feasible when the hard rows are, so anticipation never causes a
    hold, and a row the arm cannot satisfy (a point it cannot move sideways) does not release the
    others.
    """
    n = P.NQ
    ns = len(c.h_soft)
    dim = n + ns
    eye = np.eye(n, dim)
    rw = 1.0 / math.sqrt(soft_weight)
    hard = np.hstack([c.G, np.zeros((len(c.h), ns))])
    rows = [hard]
    rhs = [c.h]
    if ns:
        rows += [np.hstack([c.G_soft, rw * np.eye(ns)]), np.hstack([np.zeros((ns, n)), np.eye(ns)])]
        rhs += [c.h_soft, np.zeros(ns)]
    for relaxed, (lo, hi) in ((False, (np.maximum(c.lo, c.acc_lo), np.minimum(c.hi, c.acc_hi))), (True, (c.lo, c.hi))):
        if np.any(lo > hi + 1e-12):
            continue
        G = np.vstack([*rows, eye, -eye])
        h = np.concatenate([*rhs, lo, -hi])
        # relaxed: the arm cannot follow the field's wish inside its acceleration any more; the
        # command nearest to its present velocity (the middle of the acceleration box) changes least
        target = (c.acc_lo + c.acc_hi) / 2 if relaxed else qd_des
        x0 = np.concatenate([np.clip(target, lo, hi), np.zeros(dim - n)])
        x = least_distance(x0, G, h)
        if x is not None:
            qd = np.clip(x[:n], lo, hi)
            pred = c.predicted(qd)
            soft = c.predicted_soft(qd)
            viol = float(max(0.0, -soft.min())) if ns else 0.0
            active = (len(pred) and pred.min() < 1e-6) or (ns and soft.min() < 1e-6)
            limited = bool(active and np.linalg.norm(qd - np.clip(qd_des, lo, hi)) > 1e-6)
            return FilterResult(qd, False, relaxed, limited, float(pred.min()) if len(pred) else math.inf, viol)
    pred = c.predicted(np.zeros(n))
    return FilterResult(np.zeros(n), True, True, True, float(pred.min()) if len(pred) else math.inf)


# ---------------------------------------------------------------------------------------------
# The controller


@dataclass(frozen=True)
class Command:
    """One tick's output.

    Attributes:
        qd: joint velocity command [rad/s].
        qd_des: what the field asked for [rad/s].
        hold: the filter holds the arm (zero velocity; the run resumes when a safe motion exists
            again, and ends "held" after ``hold_timeout``).
        reached: within the goal tolerance.
        mode: "field", "path" (following a replanned path) or "hold".
        clearance: smallest arm-obstacle distance at the measured q [m] (inf: no obstacles).
        predicted_min: see :class:`FilterResult` [m].
        limited, relaxed: see :class:`FilterResult`.
        replanned: a new path was adopted at this tick.
        closing: some moving obstacle is closing in on the arm (a pair's distance decreases).
        soft_violation: see :class:`FilterResult` [m].
    """

    qd: np.ndarray
    qd_des: np.ndarray
    hold: bool
    reached: bool
    mode: str
    clearance: float
    predicted_min: float
    limited: bool
    relaxed: bool
    replanned: bool = False
    closing: bool = False
    soft_violation: float = 0.0


class ReactiveController:
    """The field as a controller with its safety filter; one :meth:`step` per tick (no I/O).

    Args:
        robot: the arm.
        scene: the obstacles; moved in place each tick (give the controller its own scene).
        q_goal: (4,) [rad].
        options: :class:`ReactiveOptions` (None: defaults).
        source: an :class:`ObstacleSource` for obstacles moved by a callback or a pose stream.
        blocking_replan: run the planner inline (simulated clock) instead of in a worker thread.
    """

    def __init__(self, robot: Robot, scene: Scene, q_goal, options: ReactiveOptions | None = None, *,
                 source: ObstacleSource | Callable | None = None, blocking_replan: bool = True) -> None:
        import scipy.optimize  # noqa: F401  (the filter's NNLS; imported here, not in the first tick)

        from .fields.potential import pf_field

        self.robot = robot
        self.scene = scene
        self.options = o = options or ReactiveOptions()
        self.q_goal = robot.check_q(q_goal, name="q_goal")
        if source is not None and not callable(source):
            raise ReactiveError(f"an obstacle source must be callable as source(t) -> {{name: position}}, got {source!r}")
        if source is not None:
            for name in getattr(source, "tracks", {}):
                scene.obstacle(name)  # raises ObstacleNotFoundError naming the obstacles there are
        self.source = source
        self.blocking_replan = blocking_replan
        self.field = pf_field(robot, scene, self.q_goal, o.pf)
        self.collision = CollisionModel(robot, scene, self_collision=True)
        self.kin = Kinematics(robot)
        self.v_lim = robot.v_max * o.speed_fraction
        self.a_lim = np.asarray(o.a_max, dtype=float) if o.a_max is not None else robot.a_max.copy()
        pairs = self.collision.pairs
        self._is_self = np.array([p.kind == "self" for p in pairs], dtype=bool)
        self._arm_joint = np.array([p.arm_joint for p in pairs], dtype=int)
        self._other_joint = np.array([p.other_joint for p in pairs], dtype=int)
        self._other_name = [p.other_name for p in pairs]
        self._margins = np.where(self._is_self, o.self_margin, o.margin)
        self.monitor = ProgressMonitor(window=max(2, int(round(o.stuck_window * o.rate_hz))), tolerance=1e-3,
                                       min_travel=o.stuck_travel)
        self.monitor_long = ProgressMonitor(window=max(2, int(round(3 * o.stuck_window * o.rate_hz))), tolerance=1e-3,
                                            min_travel=o.stuck_travel)
        self.qd_prev = np.zeros(P.NQ)
        self.path: np.ndarray | None = None
        self._s = 0.0
        self.replans = 0
        self.replan_log: list[dict] = []
        self._future: concurrent.futures.Future | None = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self._prev_pos: dict[str, tuple[float, np.ndarray]] = {}
        self.velocities: dict[str, np.ndarray] = {}
        self.held = False
        self._closing = False
        # anticipation: each obstacle's swept volume over the lookahead, a capsule of its bounding radius
        solid = [ob for ob in scene if ob.kind != "halfspace"] if o.lookahead > 0 else []
        self.sweep_scene = Scene([Obstacle.capsule(f"{ob.name}@sweep", np.full(3, _PARKED), _bounding_radius(ob), 1e-3)
                                  for ob in solid], name=f"{scene.name}-sweeps")
        self._sweeps = {ob.name: self.sweep_scene.obstacle(f"{ob.name}@sweep").geometry for ob in solid}
        self._sweep_line: dict[str, tuple] = {}  # name -> (p [m], unit direction, speed [m/s], length [m])
        self.sweep_collision = CollisionModel(robot, self.sweep_scene, self_collision=False) if solid else None
        # escape check: the obstacles at future instants, in their own scene
        movers = [ob.name for ob in scene if ob.kind != "halfspace"]
        self._pred_names = movers
        self._pred_scene = scene.copy() if (o.escape and movers) else None
        self._pred_cm = CollisionModel(robot, self._pred_scene, self_collision=False) if self._pred_scene is not None else None
        self._escape: np.ndarray | None = None
        self.escapes = 0
        v = self.v_lim
        base = [np.zeros(P.NQ)]
        for j in range(P.NQ):
            for sgn in (1.0, -1.0):
                e = np.zeros(P.NQ)
                e[j] = sgn * v[j]
                base.append(e)
        for corner in np.ndindex(*(2,) * P.NQ):
            base.append((2 * np.array(corner) - 1.0) * v)
        self._escape_base = np.array(base)
        if self.sweep_collision is not None:
            self._sweep_pair_joint = np.array([p.arm_joint for p in self.sweep_collision.pairs], dtype=int)
            self._sweep_pair_of = [p.other_name.rsplit("@", 1)[0] for p in self.sweep_collision.pairs]

    # -- obstacles -------------------------------------------------------------------------------
    def update_obstacles(self, t: float) -> None:
        """Put every obstacle where it is at ``t`` [s] and work out its velocity [m/s]."""
        scene = self.scene
        if scene.has_moving:
            scene.set_time(t)
        vel = {o.name: o.velocity_at(t) for o in scene if o.kind != "halfspace"}
        if self.source is not None:
            given = getattr(self.source, "velocities", None)
            given = given(t) if given is not None else {}
            for name, p in self.source(t).items():
                p = np.asarray(p, dtype=float)
                scene.move(name, p)
                if name in given:
                    vel[name] = np.asarray(given[name], dtype=float)
                else:
                    prev = self._prev_pos.get(name)
                    vel[name] = (p - prev[1]) / (t - prev[0]) if prev is not None and t > prev[0] else np.zeros(3)
                self._prev_pos[name] = (t, p)
        self.velocities = vel
        from_source = set(self._prev_pos)
        self._sweep_line = {}
        for name, geom in self._sweeps.items():
            v = vel.get(name)
            p = scene.pose(name)[0]
            ob = scene.obstacle(name)
            if v is None or not np.any(v != 0.0):
                end = p
            elif ob.moving and name not in from_source:
                end = ob.position_at(t + self.options.lookahead)  # the scene's own motion: stops at `until`
            else:
                end = p + self.options.lookahead * v
            seg = end - p
            length = float(np.linalg.norm(seg))
            if length < 1e-4:  # not moving: nothing to anticipate (the hard rows see it)
                self.sweep_scene.move(f"{name}@sweep", np.full(3, _PARKED))
                continue
            u = seg / length
            geom.halfLength = length / 2
            self.sweep_scene.move(f"{name}@sweep", (p + end) / 2,
                                  (0.0, math.acos(max(-1.0, min(1.0, u[2]))), math.atan2(u[1], u[0])))
            self._sweep_line[name] = (p, u, float(np.linalg.norm(v)), length)

    # -- constraints -----------------------------------------------------------------------------
    def constraints(self, q: np.ndarray) -> tuple[Constraints, float]:
        """The filter's constraints at the measured ``q`` (obstacles as updated), and the clearance."""
        o = self.options
        D = self.collision.distances(q)
        kin = self.kin.update(q, check=False)
        d = D.distance
        diff = D.point_arm - D.point_other
        norm = np.linalg.norm(diff, axis=1)
        n = diff / np.where(norm > 1e-9, norm, 1.0)[:, None]
        results = self.collision._results
        for k in np.flatnonzero(norm <= 1e-9):  # touching: the witness points give no direction
            n[k] = -np.asarray(results[k].normal, dtype=float)
        G = np.zeros((len(d), P.NQ))
        h = np.empty(len(d))
        closing = False
        for k in range(len(d)):
            J = kin.point_jacobian(int(self._arm_joint[k]), D.point_arm[k]) if self._arm_joint[k] else np.zeros((3, P.NQ))
            vo = 0.0
            if self._is_self[k]:
                J = J - kin.point_jacobian(int(self._other_joint[k]), D.point_other[k])
            else:
                v = self.velocities.get(self._other_name[k])
                vo = float(n[k] @ v) if v is not None else 0.0
                closing = closing or vo > CLOSING_SPEED
            G[k] = o.horizon * (n[k] @ J)
            h[k] = self._margins[k] - d[k] + o.horizon * vo
        self._closing = closing
        Gs, hs, ts = self._soft_rows(q, kin)
        lo = np.maximum(-self.v_lim, (self.robot.q_min - q) / o.limit_horizon)
        hi = np.minimum(self.v_lim, (self.robot.q_max - q) / o.limit_horizon)
        lo = np.minimum(lo, hi)
        da = self.a_lim * o.period
        c = Constraints(G, h, np.arange(len(d)), d, lo, hi, self.qd_prev - da, self.qd_prev + da, Gs, hs, ts)
        d_obs = d[~self._is_self]
        return c, float(d_obs.min()) if len(d_obs) else math.inf

    def _soft_rows(self, q: np.ndarray, kin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Anticipation rows: ``d_s + tau n_s . J_p qd >= margin`` for every swept volume near enough.

        ``d_s``, ``n_s``: distance and normal to the obstacle's swept capsule (its path over the
        lookahead): outside the path the normal points sideways, away from the axis, so the rows
        ask the arm to leave the path, not to run ahead of the obstacle. ``tau``: when the obstacle
        gets to the capsule's nearest point (in [horizon, lookahead]): the arm point, moved on at
        ``qd`` until then, keeps the margin. Pairs further than ``SOFT_RANGE`` give no row.
        """
        empty = np.zeros((0, P.NQ)), np.zeros(0), np.zeros(0)
        if self.sweep_collision is None or not self._sweep_line:
            return empty
        o = self.options
        D = self.sweep_collision.distances(q)
        live = np.array([n in self._sweep_line for n in self._sweep_pair_of], dtype=bool)
        keep = np.flatnonzero(live & (D.distance < o.margin + SOFT_RANGE) & (self._sweep_pair_joint > 0))
        if not len(keep):
            return empty
        diff = D.point_arm[keep] - D.point_other[keep]
        norm = np.linalg.norm(diff, axis=1)
        n = diff / np.where(norm > 1e-9, norm, 1.0)[:, None]
        results = self.sweep_collision._results
        for i in np.flatnonzero(norm <= 1e-9):
            n[i] = -np.asarray(results[keep[i]].normal, dtype=float)
        tau = np.empty(len(keep))
        d = D.distance[keep].copy()
        for i, k in enumerate(keep):
            name = self._sweep_pair_of[k]
            p0, u, speed, length = self._sweep_line[name]
            rel = D.point_arm[k] - p0
            along = float(rel @ u)
            radial = rel - along * u
            rho = float(np.linalg.norm(radial))
            if 0.0 < along < length and rho > 1e-6:
                # beside the path: the way out is sideways (Coal's normal of a penetrating point may
                # point out of the end cap, which moves on with the obstacle: no way out)
                n[i] = radial / rho
                d[i] = min(d[i], rho - float(self._sweeps[name].radius))
            tau[i] = min(o.lookahead, max(o.horizon, max(0.0, min(along, length)) / speed))
        J = _point_jacobians(kin, self._sweep_pair_joint[keep], D.point_arm[keep])
        G = tau[:, None] * np.einsum("mi,mij->mj", n, J)
        return G, o.margin - d, tau

    # -- escape check ----------------------------------------------------------------------------
    def rollout_clearance(self, t: float, q: np.ndarray, cands: np.ndarray) -> np.ndarray:
        """Smallest obstacle clearance [m] of each candidate velocity (C, 4) held from now on.

        The arm ramps from its present command to the candidate at its acceleration limits, then
        holds it (joints clipped at their limits); every obstacle follows its straight line (a
        scene's motion stops at its ``until``). Sampled at :data:`ESCAPE_TIMES`.
        """
        cm, sc = self._pred_cm, self._pred_scene
        v0 = self.qd_prev
        dv = cands - v0
        a = self.a_lim
        tr = np.abs(dv) / a
        from_source = set(self._prev_pos)
        now = {n: self.scene.pose(n)[0] for n in self._pred_names}
        worst = np.full(len(cands), math.inf)
        for tau in ESCAPE_TIMES:
            for n in self._pred_names:
                ob = self.scene.obstacle(n)
                v = self.velocities.get(n)
                if ob.moving and n not in from_source:
                    p = ob.position_at(t + tau)
                elif v is not None:
                    p = now[n] + tau * v
                else:
                    p = now[n]
                sc.move(n, p)
            tt = np.minimum(tau, tr)
            Q = np.clip(q + cands * tau - dv * tt + 0.5 * np.sign(dv) * a * tt * tt, self.robot.q_min, self.robot.q_max)
            for i in range(len(cands)):
                worst[i] = min(worst[i], cm.min_distance(Q[i]))
        return worst

    def _escape_step(self, t: float, q: np.ndarray, qd_des: np.ndarray, c: Constraints, fr: FilterResult,
                     clearance: float) -> FilterResult:
        """The escape check (see :class:`ReactiveOptions` ``escape``): the filter's result or a better escape."""
        o = self.options
        if self._pred_cm is None or not self._sweep_line or clearance > ESCAPE_RANGE:
            self._escape = None
            return fr
        target = o.margin + ESCAPE_BUFFER
        extra = [fr.qd, np.clip(qd_des, -self.v_lim, self.v_lim)]
        if self._escape is not None:
            extra.append(self._escape)
        cands = np.vstack([np.array(extra), self._escape_base])
        w = self.rollout_clearance(t, q, cands)
        if w[0] >= target:
            self._escape = None
            return fr
        score = np.minimum(w, target)
        if self._escape is not None:
            score[2] += 0.002  # keep to an escape once chosen (no chattering between near-equal ones)
        best = int(np.argmax(score))
        ok = np.flatnonzero(score >= target)
        if len(ok):  # several are safe enough: the one nearest the field's wish
            best = int(ok[np.argmin(np.linalg.norm(cands[ok] - qd_des, axis=1))])
        if best == 0 or score[best] <= score[0] + 1e-3:
            self._escape = None
            return fr
        hard = replace(c, G_soft=np.zeros((0, P.NQ)), h_soft=np.zeros(0), tau_soft=np.zeros(0))
        fr2 = safety_filter(cands[best], hard, o.soft_weight)
        if fr2.hold:
            self._escape = None
            return fr
        self._escape = cands[best].copy()
        self.escapes += 1
        return replace(fr2, limited=True)

    # -- the field's wish ------------------------------------------------------------------------
    def desired(self, q: np.ndarray) -> tuple[np.ndarray, float]:
        """``qd_des`` [rad/s] and U: the field (or the carrot of a replanned path, plus repulsion)."""
        o = self.options
        terms = self.field.term_values(q)
        U = sum(t.value for t in terms.values())
        grad = sum(t.gradient for t in terms.values())
        attr = terms["joint_attractive"].gradient
        rep = grad - attr
        fade = min(1.0, float(np.linalg.norm(q - self.q_goal)) / o.goal_fade) if o.goal_fade > 0 else 1.0
        if self.path is not None:
            pull = self._carrot(q) - q
            push = -rep
            L = float(np.linalg.norm(pull))
            if L > 1e-9:  # the path is clear: repulsion may push the arm off it sideways, never hold it back
                back = float(push @ pull) / L
                if back < 0:
                    push = push - back * pull / L
            qd = o.gain * pull + o.gain * o.path_repulsion * fade * push
        else:
            qd = -o.gain * (attr + fade * rep)
        s = float(np.max(np.abs(qd) / self.v_lim))
        return (qd / s if s > 1 else qd), U

    def _carrot(self, q: np.ndarray) -> np.ndarray:
        path, cum = self.path, self._cum
        # nearest point of the path to q, searched from the last progress on (never far back)
        best, best_s = math.inf, self._s
        for i in range(len(path) - 1):
            if cum[i + 1] < self._s - 0.05 or cum[i] > self._s + 0.5:
                continue
            a, b = path[i], path[i + 1]
            ab = b - a
            L2 = float(ab @ ab)
            u = 0.0 if L2 == 0 else min(1.0, max(0.0, float((q - a) @ ab) / L2))
            dist = float(np.linalg.norm(a + u * ab - q))
            if dist < best:
                best, best_s = dist, cum[i] + u * (cum[i + 1] - cum[i])
        self._s = max(self._s, best_s)
        s = min(self._s + self.options.carrot_lead, cum[-1])
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(path) - 2)
        seg = cum[i + 1] - cum[i]
        u = 0.0 if seg == 0 else (s - cum[i]) / seg
        return path[i] + u * (path[i + 1] - path[i])

    # -- replanning ------------------------------------------------------------------------------
    def _plan(self, q: np.ndarray, frozen: Scene):
        from .planners.auto import AutoOptions
        from .planning import plan

        o = self.options
        q = self.robot.clip(q)
        return plan(self.robot, frozen, q, self.q_goal, method="auto",
                    options=AutoOptions(pf=o.pf, time_limit=o.replan_time_limit, margin=o.margin + PLAN_EXTRA_MARGIN),
                    seed=o.seed + self.replans, on_invalid="status")

    def _start_replan(self, t: float, q: np.ndarray) -> bool:
        self.replans += 1
        frozen = self.scene.copy()
        for ob in list(frozen):  # frozen where they are now: no further motion while planning
            if ob.moving:
                p, _ = frozen.pose(ob.name)
                frozen.remove(ob.name)
                frozen.add(replace(ob, position=p, velocity=np.zeros(3), until=None))
        entry = {"t": t, "q": q.tolist()}
        self.replan_log.append(entry)
        if self.blocking_replan:
            return self._adopt(self._plan(q, frozen), entry)
        else:
            if self._executor is None:
                self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="alpha5-replan")
            self._future = self._executor.submit(self._plan, q.copy(), frozen)
            self._future_entry = entry
        return False

    def _adopt(self, res, entry: dict) -> bool:
        entry.update(status=str(res.status), message=res.message)
        if not res.success or len(res.path) < 2:
            return False
        self.path = np.asarray(res.path, dtype=float)
        self._cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.path, axis=0), axis=1))])
        self._s = 0.0
        self.monitor.reset()
        self.monitor_long.reset()
        return True

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    # -- one tick --------------------------------------------------------------------------------
    def step(self, t: float, q_meas) -> Command:
        """The command for the measured joints ``q_meas`` [rad] at time ``t`` [s]."""
        o = self.options
        q = np.asarray(q_meas, dtype=float)
        self.update_obstacles(t)
        replanned = False
        if self._future is not None and self._future.done():
            try:
                replanned = self._adopt(self._future.result(), self._future_entry)
            except Alpha5Error as e:
                self._future_entry.update(status="error", message=str(e))
            self._future = None
        c, clearance = self.constraints(q)
        qd_des, U = self.desired(q)
        fr = safety_filter(qd_des, c, o.soft_weight)
        if o.escape and not fr.hold:
            fr = self._escape_step(t, q, qd_des, c, fr, clearance)
        reached = bool(np.linalg.norm(q - self.q_goal) < o.goal_tolerance)
        if fr.hold:
            self.held = True
            self.qd_prev = np.zeros(P.NQ)
            return Command(fr.qd, qd_des, True, reached, "hold", clearance, fr.predicted_min, True, True,
                           closing=self._closing)
        self.held = False
        self.qd_prev = fr.qd
        # stuck detection: the field's own lack of progress over stuck_window; while the filter is
        # what slows the arm (yielding to an obstacle), only a lack of progress over 3 windows
        progress = U if self.path is None else -self._s
        if self._future is not None:
            self.monitor.reset()
            self.monitor_long.reset()
        else:
            long_stuck = self.monitor_long.update(progress, q)
            if fr.limited:
                self.monitor.reset()
                stuck = long_stuck
            else:
                stuck = self.monitor.update(progress, q) or long_stuck
            if stuck and not reached:
                if o.replan and self.replans < o.max_replans:
                    replanned = self._start_replan(t, q) or replanned
                self.monitor.reset()
                self.monitor_long.reset()
        return Command(fr.qd, qd_des, False, reached, "path" if self.path is not None else "field", clearance,
                       fr.predicted_min, fr.limited, fr.relaxed, replanned, self._closing, fr.soft_violation)


# ---------------------------------------------------------------------------------------------
# Clocks and arms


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


class SimulatedArm:
    """The emulator's arm dynamics (:class:`~alpha5_planner.bridge.emulator.ArmModel`) in-process.

    Same speed/acceleration limits, position loop and velocity mode as the emulator on a pty, with
    the clock passed in. ``read()`` returns the joints now [rad]; ``send(packets)`` applies packets.
    """

    def __init__(self, q0, clock, *, position_gain: float = 10.0) -> None:
        from .bridge.emulator import ArmModel, default_devices

        self.clock = clock
        self.model = ArmModel(default_devices(q0, position_gain=position_gain), position_gain=position_gain,
                              now=clock.now())

    def read(self) -> np.ndarray:
        self.model.advance(self.clock.now())
        return np.array([self.model.devices[d].position for d in P.DEVICE_IDS])

    def send(self, packets) -> None:
        now = self.clock.now()
        for p in packets:
            self.model.handle(p, now)

    def stop(self) -> None:
        from .bridge.protocol import Mode, mode_packet, velocity_packet

        self.send([velocity_packet(d, 0.0) for d in P.DEVICE_IDS])
        self.send([mode_packet(d, Mode.STANDBY) for d in P.DEVICE_IDS])


class BridgeArm:
    """The arm (or the emulator) through the serial bridge's :class:`~alpha5_planner.bridge.transport.Transport`.

    ``read()`` asks every joint for its POSITION (one burst, up to ``reply_timeout`` [s]); a tick
    without a complete answer reuses the last positions, and after ``feedback_timeout`` [s] without
    one it raises :class:`FeedbackLostError`. ``stop()`` is the bridge's hold and standby.
    """

    def __init__(self, transport, *, reply_timeout: float = 0.006, feedback_timeout: float = 0.3) -> None:
        from .bridge.protocol import PacketID
        from .bridge.safety import SafetyGuard
        from .bridge.streamer import read_positions

        self.transport = transport
        self.guard = SafetyGuard(transport)
        self.reply_timeout = reply_timeout
        self.feedback_timeout = feedback_timeout
        self._pid = PacketID.POSITION
        self._queries = [(d, (PacketID.POSITION,)) for d in P.DEVICE_IDS]
        self.last = read_positions(transport)
        self._last_time = time.monotonic()
        self.missed = 0

    def read(self) -> np.ndarray:
        answers = self.transport.request_many(self._queries, timeout=self.reply_timeout)
        got = [a.get(self._pid) for a in answers]
        now = time.monotonic()
        if all(g is not None for g in got):
            self.last = np.array([g.floats()[0] for g in got])
            self._last_time = now
        else:
            self.missed += 1
            if now - self._last_time > self.feedback_timeout:
                quiet = [f"0x{d:02X}" for d, g in zip(P.DEVICE_IDS, got) if g is None]
                raise FeedbackLostError(f"no position feedback from device(s) {', '.join(quiet)} for "
                                        f"{now - self._last_time:.2f} s (timeout {self.feedback_timeout:.2f} s)")
        return self.last.copy()

    def send(self, packets) -> None:
        self.transport.send(*packets)

    def stop(self) -> None:
        self.guard.stop()


# ---------------------------------------------------------------------------------------------
# Results and recording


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
    position (half-spaces have none), one row per tick, world frame [m], same ``t`` as REC.csv.
    ``REC.ticks.csv``: :data:`TICK_COLUMNS`.
    """
    record = Path(record)
    stem = record.with_suffix("")
    return stem.with_name(stem.name + ".obstacles.csv"), stem.with_name(stem.name + ".ticks.csv")


def load_obstacle_log(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read ``REC.obstacles.csv``: ``(t (N,), {name: (N, 3)})``."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][0] != "t":
        raise BridgeError(f"{path} is not an obstacle log: its header must start with t,<name>_x,...")
    names = [c[:-2] for c in rows[0][1::3]]
    data = np.array([[float(v) for v in r] for r in rows[1:] if len(r) == len(rows[0])], dtype=float).reshape(-1, len(rows[0]))
    return data[:, 0], {n: data[:, 1 + 3 * i: 4 + 3 * i] for i, n in enumerate(names)}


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
    from .bridge.protocol import position_packet, velocity_packet

    if options.command == "velocity":
        return [velocity_packet(d, float(v)) for d, v in zip(P.DEVICE_IDS, qd)], q + options.lead * qd
    sp = np.clip(q + options.lead * qd, robot.q_min, robot.q_max)
    return [position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, sp)], sp


def run(controller: ReactiveController, arm, clock, *, record: str | Path | None = None,
        progress: Callable[[float, Command], None] | None = None) -> ReactiveResult:
    """Run the controller against ``arm`` at its rate on ``clock`` until reached, held or timed out.

    ``record``: write REC.csv (the bridge's columns, a ``# status`` trailer) and its side files
    (:func:`sidecar_paths`), flushed tick by tick. Leaves the arm holding the goal if reached, else
    holding still and in standby; on an exception (Ctrl-C included) the arm is stopped first, the
    recording keeps every tick so far, and the exception goes on (``KeyboardInterrupt`` too).
    """
    from .bridge.protocol import position_packet

    o = controller.options
    robot = controller.robot
    period = o.period
    names = [ob.name for ob in controller.scene if ob.kind != "halfspace"]
    rec = obs_f = tick_f = None
    if record is not None:
        from .bridge.recording import CsvRecorder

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
                from .bridge.protocol import velocity_packet

                packets = [velocity_packet(d, 0.0) for d in P.DEVICE_IDS]
                cmd_pos = q
            compute = time.perf_counter() - w0
            arm.send(packets)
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
               progress=None) -> ReactiveResult:
    """A reactive run through the serial bridge (emulator or arm) in real time.

    Refuses (BridgeError, nothing sent) if the arm is further than ``start_tolerance`` [rad] from
    ``q_start`` on any joint, or if its measured start is in collision.
    """
    arm = BridgeArm(transport)
    q_now = arm.last
    if q_start is not None:
        q_start = robot.check_q(q_start, name="q_start")
        off = np.abs(q_now - q_start)
        if np.any(off > start_tolerance):
            raise BridgeError(f"the arm is at {np.degrees(q_now).round(2).tolist()} deg, {np.degrees(off.max()):.2f} deg "
                              f"from --start (allowed {np.degrees(start_tolerance):.2f} deg); nothing was sent")
    ctrl = ReactiveController(robot, scene, q_goal, options, source=source, blocking_replan=False)
    _check_start(ctrl, q_now)
    return run(ctrl, arm, RealClock(), record=record, progress=progress)


def _check_start(ctrl: ReactiveController, q) -> None:
    ctrl.update_obstacles(0.0)
    D = ctrl.collision.distances(q)
    if D.min_distance <= 0:
        p = D.closest()
        raise ConfigurationError(f"the start configuration is in collision: {p.arm_name} touches {p.other_name} "
                                 f"({D.min_distance * 1000:.1f} mm)")


# ---------------------------------------------------------------------------------------------
# Random dynamic episodes (the batch script and the tests)


@dataclass(frozen=True)
class Episode:
    """A random dynamic episode: a query and spheres that cross the arm's straight joint path."""

    scene: Scene
    q_start: np.ndarray
    q_goal: np.ndarray
    seed: int

    @property
    def end(self) -> float:
        """When the last sphere stops [s]: the episode is over once the arm has stopped too."""
        return motion_end(self.scene)


#: Episode rule: a sphere is no faster than this fraction of the sideways speed the arm can give
#: the point its track passes closest to (deepest into the arm's straight path) [-].
DODGE_RATIO = 0.8

#: Episode rule: the arm, left standing at its start, is not reached (within the start clearance)
#: by any sphere in this long [s]: it starts at rest and needs time to get going.
REACTION_TIME = 1.0

#: Arm shapes the arm cannot move out of a sphere's way: the mounting tube (fixed) and the turret
#: and shoulder housing (on the base axis; the base joint only spins them).
FIXED_SHAPES = ("mount_tube", "turret", "shoulder_housing")


def random_episode(robot: Robot, seed: int, *, n_spheres: tuple[int, int] = (1, 2),
                   speed: tuple[float, float] = (0.02, 0.08), radius: tuple[float, float] = (0.02, 0.05),
                   clearance: float = 0.03, base_clearance: float = 0.04, travel: float = 0.3) -> Episode:
    """A seeded random episode (a fixed rule of the seed; nothing is selected by how a run goes).

    Start and goal are uniform in the joint limits (links 5 mm apart at least, at least 0.5 rad
    apart). Each sphere (radius in ``radius`` [m], speed in ``speed`` [m/s], uniform random
    direction) is timed to pass through an arm point (jaw tip, wrist or elbow, at random) where the
    straight joint path would put it when the arm gets there at 0.9 of its rated speed, and stops
    ``travel`` [m] further on. Rules, all geometric: the sphere leaves the start clear by
    ``clearance`` [m] for the first :data:`REACTION_TIME` (1 s: the arm standing at its start is
    not reached within a second) and the goal (where it stops) clear by ``clearance``, and its whole track keeps ``base_clearance``
    [m] from the shapes the arm cannot move away (:data:`FIXED_SHAPES`, at the start's and the
    goal's base angle): a sphere driven into the mounting tube hits it whatever the arm does.
    And a sphere is no faster than :data:`DODGE_RATIO` (0.8) of the arm's achievable escape
    speed where its track passes closest to the straight path (deepest penetration over 11
    configurations of the path and the track at 1 cm): the largest speed, perpendicular to the
    sphere's direction, that the arm point there gets from the 16 corners of 0.9 of the rated
    joint speeds. A sphere breaking a rule is drawn again (up to 50 times), then the whole query.

    The default speeds (2-8 cm/s) are ones the arm can get away from: at 0.9 of the rated joint
    speeds (30 deg/s) the elbow, the slowest aimed point, moves at a median 6-8 cm/s in its two
    mobile directions and the jaw tip at 9-19 cm/s (median singular values of the point Jacobians
    over random configurations, see docs/reactive.md).
    """

    rng = np.random.default_rng(seed)
    empty = CollisionModel(robot, Scene())
    kin = Kinematics(robot)
    probe_scene = Scene([Obstacle.sphere("probe", np.zeros(3), 0.01)])
    probe = CollisionModel(robot, probe_scene, self_collision=False)
    fixed = np.array([p.arm_name in FIXED_SHAPES for p in probe.pairs], dtype=bool)

    def free(q, cm):
        return cm.min_distance(q) > clearance

    def self_free(q):
        return empty.min_distance(q) > 0.005

    def track_clear_of_base(a, b, r, qs, qg):
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / 0.005)) + 1)
        for q in (qs, qg):
            for f in np.linspace(0.0, 1.0, n):
                probe_scene.move("probe", a + f * (b - a))
                if probe.distance_values(q)[fixed].min() + 0.01 - r <= base_clearance:  # probe radius 10 mm
                    return False
        return True

    corners = np.array(list(np.ndindex(*(2,) * P.NQ)), dtype=float) * 2.0 - 1.0
    corners = corners * (robot.v_max * 0.9)

    def dodgeable(a, b, speed, u, qs, qg):
        # where the track passes closest to the arm's straight path (deepest), the arm point there
        # must be able to move sideways to the track at least speed / DODGE_RATIO at 0.9 of the rated speeds
        best = (math.inf, None, None, None)
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / 0.01)) + 1)
        for s_ in np.linspace(0.0, 1.0, 11):
            q = qs + s_ * (qg - qs)
            for f in np.linspace(0.0, 1.0, n):
                probe_scene.move("probe", a + f * (b - a))
                D = probe.distances(q)
                k = int(np.argmin(D.distance))
                if D.distance[k] < best[0]:
                    best = (D.distance[k], q, D.pairs[k], D.point_arm[k])
        _, q, pair, pt = best
        if not pair.arm_joint:
            return False
        kin.update(q)
        J = kin.point_jacobian(pair.arm_joint, pt)
        side = (np.eye(3) - np.outer(u, u)) @ J
        escape = float(np.max(np.linalg.norm(corners @ side.T, axis=1)))
        return speed <= DODGE_RATIO * escape

    for _ in range(1000):
        qs, qg = robot.random_q(rng), robot.random_q(rng)
        if np.linalg.norm(qg - qs) < 0.5 or not (self_free(qs) and self_free(qg)):
            continue
        T = float(np.max(np.abs(qg - qs) / (robot.v_max * 0.9)))
        spheres = []
        k = int(rng.integers(n_spheres[0], n_spheres[1] + 1))
        for i in range(k):
            for _try in range(50):
                s = float(rng.uniform(0.25, 0.75))
                kin.update(qs + s * (qg - qs))
                p = kin.frame_position(str(rng.choice(["jaw_tip", "dh4", "dh3"])))
                u = rng.normal(size=3)
                u /= np.linalg.norm(u)
                v = float(rng.uniform(*speed))
                r = float(rng.uniform(*radius))
                tc = s * T
                start, stop = p - u * v * tc, p + u * travel
                if track_clear_of_base(start, stop, r, qs, qg) and dodgeable(start, stop, v, u, qs, qg):
                    spheres.append(Obstacle.sphere(f"sphere{i}", start, r, velocity=(u * v).tolist(), until=tc + travel / v))
                    break
        if len(spheres) < k:
            continue
        scene = Scene(spheres, name=f"episode-{seed}")
        cm = CollisionModel(robot, scene, self_collision=False)
        ok = True
        for tt in np.arange(0.0, REACTION_TIME + 1e-9, 0.05):  # the arm at rest at its start: untouched for a while
            scene.set_time(float(tt))
            ok = ok and free(qs, cm)
        scene.set_time(1e9)
        ok = ok and free(qg, cm) and free(qs, cm)
        scene.set_time(0.0)
        if ok:
            return Episode(scene, qs, qg, seed)
    raise ReactiveError(f"no valid random episode found for seed {seed}")  # pragma: no cover


def recording_clearance(robot: Robot, scene: Scene, t, q, obstacle_log: tuple | None = None,
                        resolution: float = 0.002) -> float:
    """Smallest distance [m] (negative: contact) of the arm to anything along a recorded run.

    Between consecutive samples (times ``t`` (N,), joints ``q`` (N, 4)) the joints are interpolated
    so that no arm point moves more than ``resolution`` [m], and every obstacle is placed where it
    was at that instant: by the scene's straight-line motion, or from ``obstacle_log``
    (``(t, {name: (N, 3)})``, as :func:`load_obstacle_log` returns) for obstacles moved otherwise.
    """
    from .collision import REACH_BOUND

    scene = scene.copy()
    cm = CollisionModel(robot, scene)
    worst = math.inf
    for i in range(len(t)):
        if i == 0:
            steps = [(t[0], q[0])]
        else:
            n = max(1, int(math.ceil(np.abs(q[i] - q[i - 1]).sum() * REACH_BOUND / resolution)))
            steps = [(t[i - 1] + f * (t[i] - t[i - 1]), q[i - 1] + f * (q[i] - q[i - 1])) for f in np.arange(1, n + 1) / n]
        for tt, qq in steps:
            scene.set_time(tt)
            if obstacle_log is not None:
                lt, pos = obstacle_log
                for name, P3 in pos.items():
                    scene.move(name, [np.interp(tt, lt, P3[:, j]) for j in range(3)])
            worst = min(worst, cm.min_distance(qq))
    return worst


def motion_end(scene: Scene) -> float:
    """When the last of the scene's moving obstacles stops [s] (0: none moves; inf: one never stops)."""
    ends = [math.inf if ob.until is None else float(ob.until) for ob in scene if ob.moving]
    return max(ends, default=0.0)


def episode_clearance(robot: Robot, scene: Scene, result: ReactiveResult, end: float | None = None,
                      resolution: float = 0.002) -> float:
    """Smallest distance [m] (negative: contact) over a whole episode, not only while the controller ran.

    The recorded run (:func:`recording_clearance`), then the arm standing where the run left it
    while the obstacles go on along their straight lines, until ``end`` [s] (default: when the
    last one stops, :func:`motion_end`), sampled every control tick of the run.
    """
    end = motion_end(scene) if end is None else float(end)
    if not math.isfinite(end):
        raise ReactiveError("the episode has an obstacle that never stops (no `until`); give end = the episode's duration [s]")
    t, q = result.log.t, result.log.q
    if len(t) == 0:
        raise ReactiveError("the run recorded no tick; there is nothing to check")
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
    if end > t[-1]:
        tail = np.arange(t[-1] + dt, end + dt, dt)
        t = np.concatenate([t, tail])
        q = np.vstack([q, np.repeat(q[-1:], len(tail), axis=0)])
    return recording_clearance(robot, scene, t, q, resolution=resolution)

