"""The task the arm is in the tank for: pick a dead fish and drop it off.

::

    result = pick(robot, scene, Fish(position=(0.3, 0.05, -0.03), yaw=0.4), drop=(0.0, 0.25, 0.25))

Phases (each a joint path with a jaw column, ``(base, shoulder, elbow, wrist, jaws)``; jaws =
opening in metres, 0 closed .. 0.022 open):

1. ``open``: the jaws open at the start (if they are not);
2. ``to pre-grasp``: planned (``plan``, jaws open, the fish an obstacle) to the pre-grasp, a few
   cm back along the jaws' axis from the grasp;
3. ``approach``: a straight line of the grip point (between the finger tips) to the fish's grasp
   point (:mod:`alpha5_planner.cartesian`);
4. ``close``: the jaws close to the fish's thickness (the arm holds still);
5. ``retreat``: a straight line back along the jaws' axis, carrying the fish;
6. ``carry``: planned to the drop with the fish attached to the jaws as a capsule checked against
   the scene and the arm (:mod:`alpha5_planner.payload`);
7. ``release``: the jaws open over the drop (the fish is released);
8. ``drop retreat``: a straight line back along the jaws' axis;
9. ``return``: planned back to the start.

The grasp: the grip point at the fish's grasp point (its centre unless given), the jaws closing
across the fish (their opening axis perpendicular to the fish's long axis, set by the wrist). The
grasp configurations are a :class:`~alpha5_planner.goals.PositionGoal` resolved with the open
jaws against the scene and the fish (the fingers must straddle it without touching).

One timed trajectory (:class:`TaskTrajectory`) covers the whole task: arm phases are time
parameterised within the rated joint speeds (toppra, or exact trapezoids if the spline would cut
a corner into something), jaw phases move the jaws alone at their rated 3 mm/s.
:func:`check_task` is the independent dense check of that trajectory: every sample and the arm
motion between samples, the arm with the jaws as they are, the fish where it is (an obstacle
before the grasp, carried from the close to the release).
"""

from __future__ import annotations

import csv
import dataclasses
import importlib
import math
import time
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import pinocchio as pin

from .. import params as P
from .cartesian import approach_line, cartesian_path
from ..collision.model import CollisionModel, densify
from ..exceptions import ConfigurationError
from .goals import PositionGoal, grip_point, resolve_goal
from ..kinematics import Kinematics, PointIK
from ..collision.payload import Payload, fish_capsule
from ..robot import Robot
from ..scene import Obstacle, Scene, rpy_matrix
from .jaws import GRASP_LIMIT_MARGIN, RESTING_CONTACT, fish_overlaps, robot_with_jaws, scene_with, scene_without

#: Column names of the task trajectory CSV (``alpha5 pick --trajectory-out``): the phase's name last.
TASK_CSV_COLUMNS: tuple[str, ...] = ("t", *P.JOINT_NAMES, "jaws", *(f"v_{n}" for n in P.JOINT_NAMES), "v_jaws", "phase")
#: The replay waits at the end of every arm phase until the arm has settled (within 0.1 deg of the
#: phase's end) before the next phase starts: measured on the emulator, 0.40-0.63 s per arm phase at
#: 50 Hz with the 0.1 s lead (the pick of examples/pick_pipes.toml). Counted in the task's time [s].
PHASE_SETTLE_S = 0.5
#: What the grasp margin leaves of the jaws' room around the fish, for the grasp's own tolerance [m].
GRASP_SLACK = 0.0002
#: A rest pose clear of the tank example (forearm up, jaws forward) [rad].
REST_Q = np.radians([5.0, 90.0, 125.0, 0.0])


@dataclass(frozen=True)
class Fish:
    """A dead fish: a capsule lying with its long axis horizontal at ``yaw``.

    Attributes:
        position: (3,) centre [m], world (= arm base) frame.
        yaw: heading of the long axis about world z [rad].
        length: overall length [m].
        radius: half its thickness [m] (the jaws close to 2 * radius).
        name: for messages and the scene.
        grasp: (3,) the grasp point [m]; None: the centre.
    """

    position: np.ndarray
    yaw: float = 0.0
    length: float = 0.12
    radius: float = 0.010
    name: str = "fish"
    grasp: np.ndarray | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ConfigurationError(f"fish {self.name!r}: position must be 3 finite coordinates in metres, got {self.position!r}")
        for n in ("length", "radius"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigurationError(f"fish {self.name!r}: {n} must be a positive number of metres, got {v!r}")
        if not math.isfinite(float(self.yaw)):
            raise ConfigurationError(f"fish {self.name!r}: yaw must be a finite angle in radians, got {self.yaw!r}")
        if self.length < 2 * self.radius:
            raise ConfigurationError(f"fish {self.name!r}: length {self.length} m is less than its thickness {2 * self.radius} m")
        object.__setattr__(self, "position", pos)
        if self.grasp is not None:
            g = np.asarray(self.grasp, dtype=float)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise ConfigurationError(f"fish {self.name!r}: grasp must be 3 finite coordinates in metres, got {self.grasp!r}")
            object.__setattr__(self, "grasp", g)

    @property
    def axis(self) -> np.ndarray:
        return np.array([math.cos(self.yaw), math.sin(self.yaw), 0.0])

    @property
    def grasp_point(self) -> np.ndarray:
        return self.position.copy() if self.grasp is None else self.grasp.copy()

    @property
    def thickness(self) -> float:
        return 2.0 * self.radius

    @property
    def rpy(self) -> tuple[float, float, float]:
        return (0.0, math.pi / 2, float(self.yaw))  # the capsule's z along the fish's axis

    def pose(self) -> pin.SE3:
        return pin.SE3(rpy_matrix(self.rpy), self.position)

    def geometry(self):
        return fish_capsule(self.radius, self.length)

    def obstacle(self) -> Obstacle:
        return Obstacle.capsule(self.name, self.position, self.radius, max(self.length - 2 * self.radius, 1e-6), rpy=self.rpy)

    def to_json(self) -> dict:
        return {"name": self.name, "position": self.position.tolist(), "yaw": float(self.yaw), "length": float(self.length),
                "radius": float(self.radius), "grasp": self.grasp_point.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Fish":
        """A fish from a scene's ``[[fish]]`` table: position, yaw (rad), length, radius, grasp, name."""
        from ..exceptions import SceneError

        if not isinstance(d, dict):
            raise SceneError(f"a [[fish]] entry must be a table, got {d!r}")
        allowed = {"name", "position", "yaw", "length", "radius", "grasp"}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise SceneError(f"fish: unknown field {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
        if "position" not in d:
            raise SceneError("fish: missing field 'position' ([x, y, z] in metres)")
        kw = {k: d[k] for k in ("yaw", "length", "radius", "grasp", "name") if k in d}
        try:
            return cls(position=d["position"], **kw)
        except (ConfigurationError, TypeError, ValueError) as e:
            raise SceneError(str(e)) from e


def scene_fish(scene) -> tuple[Fish, ...]:
    """The scene's ``[[fish]]`` tables (:attr:`Scene.tables <alpha5_planner.scene.Scene.tables>`, kept
    as plain data) as :class:`Fish`, in file order; ``()`` for None or a scene without fish. A bad
    table is a :class:`~alpha5_planner.exceptions.SceneError` naming the field. Also
    :func:`alpha5_planner.task.scene_fish`."""
    if scene is None:
        return ()
    return tuple(Fish.from_dict(t) for t in scene.tables.get("fish", ()))


class PickStatus(str, Enum):
    SUCCESS = "picked and dropped"
    INVALID_START = "invalid start"
    FISH_IN_OBSTACLE = "fish inside an obstacle"
    TOO_THICK = "fish too thick for the jaws"
    NO_GRASP = "no collision-free grasp"
    NO_APPROACH = "no straight approach"
    NO_PATH = "no path"
    NO_DROP = "drop unreachable"
    INVALID_TRAJECTORY = "invalid trajectory"
    TIME_LIMIT = "time limit"

    def __str__(self) -> str:
        return self.value


#: Allowed length of the straight approach, retreat and drop retreat [m]: a line shorter than a
#: few millimetres is no line (a 1e-9 m approach broke the timing), a longer one leaves the fish.
LINE_RANGE = (0.005, 0.2)


@dataclass(frozen=True)
class PickOptions:
    """Options of :func:`pick` (lengths in metres)."""

    approach_distance: float = 0.04  # pre-grasp this far back along the jaws' axis
    retreat_distance: float = 0.04
    drop_retreat_distance: float = 0.03
    grasp_tolerance: float = 0.002  # grip point within this of the grasp point
    drop_tolerance: float = 0.01
    method: str = "auto"
    rate_hz: float = 50.0
    lift_clearance: float = 0.0  # the carried fish keeps this from the scene at the drop
    start_jaws: float = P.JAW_MAX
    return_to_start: bool = True
    max_grasps: int = 4  # grasp configurations tried, nearest the start first
    #: each open finger keeps this from the fish at the grasp and along the approach [m], as far as
    #: the jaws allow: at most (22 mm - the fish's thickness) / 2 - 0.2 mm (1 mm for a 20 mm fish)
    grasp_margin: float = 0.003
    #: a fish is refused (too thick) when the open jaws leave it less than this per side [m]
    min_grasp_margin: float = 0.0005
    #: the open jaws keep this from the floor and walls (the scene's half-spaces) at the grasp and
    #: along the approach [m]
    floor_margin: float = 0.005
    #: the arm and the carried fish keep this from the scene on the carry [m] (from where the lift
    #: left them, if that is closer)
    carry_margin: float = 0.005
    time_limit: float = 120.0  # [s] one overall limit for the whole pick, its plans included (0, 3600]

    def __post_init__(self) -> None:
        if not (isinstance(self.time_limit, (int, float)) and not isinstance(self.time_limit, bool)
                and math.isfinite(self.time_limit) and 0.0 < self.time_limit <= 3600.0):
            raise ConfigurationError(f"PickOptions: time_limit must be a number of seconds in (0, 3600], got {self.time_limit!r}")
        for n in ("grasp_margin", "min_grasp_margin", "floor_margin", "carry_margin"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 0.05):
                raise ConfigurationError(f"PickOptions: {n} must be a clearance from 0 to 0.05 m, got {v!r}")

    def grasp_margin_for(self, fish: "Fish") -> float:
        """The grasp margin the jaws allow around ``fish`` [m] (see :attr:`grasp_margin`)."""
        return max(min(self.grasp_margin, (P.JAW_MAX - fish.thickness) / 2 - GRASP_SLACK), 0.0)

    def largest_radius(self) -> float:
        """The largest fish radius the open jaws take with :attr:`min_grasp_margin` per side [m]."""
        return P.JAW_MAX / 2 - self.min_grasp_margin


class FishRole(str, Enum):
    """What the picked fish is to the collision check during a phase: the one place the task says
    it (planning, :func:`check_task` and the replay's :func:`~alpha5_planner.pick_replay.phase_checker`
    all read it from the :class:`Phase`; no rules on phase names)."""

    OBSTACLE = "obstacle"  # lying where it is: an obstacle the open jaws must straddle without touching
    HELD = "held"  # between the closing (or opening) fingers at the grasp: not checked against them
    PAYLOAD = "payload"  # carried in the jaws, checked against the scene and the arm as part of the arm
    IGNORED = "ignored"  # let go at the drop: no longer in the scene

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Phase:
    """One phase of the task: ``path`` (N, 5) = (4 joints [rad], jaws [m]).

    ``fish``: the fish's role while the phase runs (a jaw phase: at its start); ``fish_end``: its
    role at the end of a jaw phase whose jaws change it (``close``: obstacle -> held; ``release``:
    held -> ignored), None when it is ``fish`` throughout.
    """

    name: str
    path: np.ndarray
    kind: str  # "move" (planned) | "line" (straight) | "jaws"
    fish: FishRole
    fish_end: FishRole | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "fish", FishRole(self.fish))
        if self.fish_end is not None:
            object.__setattr__(self, "fish_end", FishRole(self.fish_end))

    @property
    def carrying(self) -> bool:
        """Whether the fish is carried in the jaws (a payload) during the phase."""
        return self.fish is FishRole.PAYLOAD

    @property
    def lifting(self) -> bool:
        """A straight line carrying the fish: the retreat that lifts it off what it rests on (it may
        start in contact, at most :data:`RESTING_CONTACT` deep, and must rise clear)."""
        return self.carrying and self.kind == "line"

    @property
    def role_end(self) -> FishRole:
        return self.fish if self.fish_end is None else self.fish_end

    def to_json(self) -> dict:
        out = {"name": self.name, "kind": self.kind, "carrying": self.carrying, "fish": self.fish.value}
        if self.fish_end is not None:
            out["fish_end"] = self.fish_end.value
        out["path"] = np.asarray(self.path, float).tolist()
        return out


@dataclass(frozen=True)
class TaskTrajectory:
    """The whole task timed: ``t`` (N,), ``q`` (N, 5), ``qd`` (N, 5), ``phase`` (N,) phase index."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    phase: np.ndarray
    phase_names: tuple[str, ...]
    timing: tuple[str, ...] = ()  # per phase: "toppra" | "trapezoid" (arm), "jaws", "still" (no motion)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def to_csv(self, path) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(TASK_CSV_COLUMNS)
            for i in range(len(self.t)):
                w.writerow([repr(float(self.t[i]))] + [repr(float(v)) for v in (*self.q[i], *self.qd[i])]
                           + [self.phase_names[int(self.phase[i])]])

    def phase_seconds(self) -> list[tuple[str, float]]:
        """``(name, seconds)`` of each phase's motion (from the previous phase's end to its own)."""
        out, t_prev = [], float(self.t[0]) if len(self.t) else 0.0
        for k, name in enumerate(self.phase_names):
            tt = self.t[self.phase == k]
            t_end = float(tt[-1]) if len(tt) else t_prev
            out.append((name, t_end - t_prev))
            t_prev = t_end
        return out

    @staticmethod
    def read_csv(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, q (N,5), qd (N,5)) from a task CSV (with its ``phase`` column, or without as before it had one)."""
        rows = list(csv.reader(open(path, newline="")))
        header = [h.strip() for h in rows[0]] if rows else []
        if header not in (list(TASK_CSV_COLUMNS), list(TASK_CSV_COLUMNS[:-1])):
            raise ConfigurationError(f"{path}: not a task trajectory CSV; expected the header {','.join(TASK_CSV_COLUMNS)}")
        data = np.array([[float(c) for c in r[:11]] for r in rows[1:] if r], dtype=float)
        return data[:, 0], data[:, 1:6], data[:, 6:11]


@dataclass(frozen=True)
class PickResult:
    """The outcome of :func:`pick`. ``reason`` says why when it failed."""

    status: PickStatus
    reason: str
    fish: Fish
    drop: np.ndarray
    phases: tuple[Phase, ...] = ()
    grasp_q: np.ndarray | None = None
    grasp_jaw_tip: np.ndarray | None = None
    grasp_grip_point: np.ndarray | None = None
    trajectory: TaskTrajectory | None = None
    planning_time_s: float = 0.0
    detail: str = ""  # the failing step's own status (a GoalStatus, a LineStatus, a plan Status)
    base_offset: np.ndarray | None = None  # [m] for an unreachable fish: a base move that would make it reachable
    extras: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status is PickStatus.SUCCESS

    @property
    def execution_time_s(self) -> float:
        """What the arm takes [s]: the timed trajectory, and the replay's wait for the arm to settle
        at the end of each arm phase (:data:`PHASE_SETTLE_S`); see :meth:`phase_seconds`."""
        return float(sum(s for _, s in self.phase_seconds()))

    def phase_seconds(self) -> list[tuple[str, float]]:
        """``(name, seconds)`` per phase as the replay runs it: its motion, plus :data:`PHASE_SETTLE_S`
        for an arm phase that moves (the streamer waits for the arm to settle before the next phase)."""
        if self.trajectory is None:
            return []
        out = []
        for (name, sec), p in zip(self.trajectory.phase_seconds(), self.phases):
            moves = p.kind != "jaws" and sec > 0
            out.append((name, sec + (PHASE_SETTLE_S if moves else 0.0)))
        return out

    def to_json(self) -> dict:
        """The ``alpha5 pick --out`` format (radians, metres)."""
        out = {
            "status": self.status.value,
            "success": self.success,
            "reason": self.reason,
            "fish": self.fish.to_json(),
            "drop": np.asarray(self.drop, float).tolist(),
            "grasp": None if self.grasp_q is None else {
                "q": np.asarray(self.grasp_q, float).tolist(),
                "jaw_tip": np.asarray(self.grasp_jaw_tip, float).tolist(),
                "grip_point": np.asarray(self.grasp_grip_point, float).tolist(),
            },
            "phases": [{**p.to_json(), **({"seconds": sec} if sec is not None else {}), **({"timing": how} if how else {})}
                       for p, sec, how in zip(self.phases, [s for _, s in self.phase_seconds()] or [None] * len(self.phases),
                                              (self.trajectory.timing if self.trajectory is not None else ())
                                              or [None] * len(self.phases))],
            "rate_hz": float(self.extras.get("rate_hz", 50.0)),
            "planning_time_s": float(self.planning_time_s),
            "execution_time_s": float(self.execution_time_s),
            "motion_time_s": float(self.trajectory.duration) if self.trajectory is not None else 0.0,
        }
        if self.detail:
            out["detail"] = self.detail
        if self.base_offset is not None:
            out["base_offset"] = np.asarray(self.base_offset, float).tolist()
        return out


def _with_jaws(path4: np.ndarray, jaws: float) -> np.ndarray:
    path4 = np.atleast_2d(path4)
    return np.column_stack([path4, np.full(len(path4), jaws)])


def carried_payload(fish: Fish, q_grasp) -> Payload:
    """The fish as carried from the grasp ``q_grasp`` [rad]: attached to the jaw body where the
    closing jaws push it, against the fixed finger (the jaws closed to its thickness)."""
    closed = fish.thickness
    r_closed = robot_with_jaws(closed)
    T_tip = Kinematics(r_closed).update(q_grasp).frame_pose("jaw_tip")
    shift = T_tip.rotation @ (grip_point(closed) - grip_point(P.JAW_MAX))
    fish_pose = pin.SE3(fish.pose().rotation, fish.pose().translation + shift)
    return Payload.grasped(r_closed, q_grasp, fish.name, fish.geometry(), fish_pose)


#: The base-offset search :func:`pick` asks for an unreachable fish (``find_base_offset``), looked up
#: by name as ``plan()`` looks up its planners: it lives beside the pick and uses the pick's own
#: grasp test (:func:`alpha5_planner.task.reach.grasp_reachable`), so the pick does not import it.
BASE_OFFSET_SEARCH = "alpha5_planner.task.reach:nearest_base_offset"


def _base_offset_search():
    module, func = BASE_OFFSET_SEARCH.split(":")
    return getattr(importlib.import_module(module), func)


def pick(robot: Robot, scene: Scene | None, fish: Fish, drop, *, q_start=None, options: PickOptions | dict | None = None,
         seed: int | None = 0, find_base_offset: bool = False) -> PickResult:
    """Plan the whole task (see :func:`_pick`) within ``options.time_limit`` [s] overall: once it
    has passed every loop stops and the result has the status ``TIME_LIMIT``."""
    from ..collision import deadline as overall
    from ..planning.core import resolve_options, warm_up_kernels

    o = resolve_options(PickOptions, options)
    warm_up_kernels()  # compiled before the clock starts: the time limit never counts compiling
    if o.method == "auto":
        from ..planners.auto import import_roboplan

        import_roboplan()  # and roboplan imported (4.5 s the first time in a process)
    t_begin = time.perf_counter()
    limit = overall.check_time_limit(o.time_limit, "time_limit")
    with overall.limit(limit):
        try:
            res = _pick(robot, scene, fish, drop, q_start=q_start, options=o, seed=seed, find_base_offset=find_base_offset)
            if res.success or not overall.expired():
                return res
            phases = res.phases
        except overall.TimeUp:
            phases = ()
    return PickResult(PickStatus.TIME_LIMIT, f"stopped at the time limit of {limit:g} s (PickOptions.time_limit)",
                      fish, np.asarray(drop, dtype=float), tuple(phases), planning_time_s=time.perf_counter() - t_begin,
                      detail="time limit")


def _pick(robot: Robot, scene: Scene | None, fish: Fish, drop, *, q_start=None, options: PickOptions | dict | None = None,
          seed: int | None = 0, find_base_offset: bool = False) -> PickResult:
    """Plan the whole task (see the module docstring). Never raises for an unreachable fish:
    the result's status and reason say why; bad input raises :class:`ConfigurationError`.

    Args:
        robot: the arm (its jaw opening is ignored: each phase uses the jaws as they are).
        scene: the obstacles; an obstacle with the fish's name is the fish and is replaced by it.
        fish: the fish to pick.
        drop: (3,) where the grip point releases the fish [m].
        q_start: (4,) [rad], default :data:`REST_Q`.
        find_base_offset: for an unreachable fish, search the nearest base offset from which it
            would be reachable (:func:`alpha5_planner.reach.nearest_base_offset`).
    """
    from ..planning.core import resolve_options

    o = resolve_options(PickOptions, options)  # the kernels were loaded by pick() before its clock
    t_begin = time.perf_counter()
    for name in ("approach_distance", "retreat_distance", "drop_retreat_distance"):
        v = getattr(o, name)
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and LINE_RANGE[0] <= v <= LINE_RANGE[1]):
            raise ConfigurationError(f"{name} must be between {LINE_RANGE[0]} and {LINE_RANGE[1]} m, got {v!r}")
    if not (isinstance(o.rate_hz, (int, float)) and not isinstance(o.rate_hz, bool) and 1.0 <= o.rate_hz <= 1000.0):
        raise ConfigurationError(f"rate_hz must be between 1 and 1000 Hz, got {o.rate_hz!r}")
    drop = np.asarray(drop, dtype=float)
    if drop.shape != (3,) or not np.all(np.isfinite(drop)):
        raise ConfigurationError(f"the drop point must be 3 finite coordinates in metres, got {drop!r}")
    scene = scene if scene is not None else Scene()
    q_start = robot.check_q(REST_Q if q_start is None else q_start, name="q_start")
    if not (P.JAW_MIN <= o.start_jaws <= P.JAW_MAX):
        raise ConfigurationError(f"start_jaws must be in [{P.JAW_MIN}, {P.JAW_MAX}] m, got {o.start_jaws}")
    scene = task_scene(scene, fish)  # every other fish of the scene an obstacle of this pick
    base = scene_without(scene, fish.name)
    with_fish = scene_with(base, fish.obstacle())
    r_open = robot_with_jaws(P.JAW_MAX)
    closed = fish.thickness
    phases: list[Phase] = []

    def fail(status, reason, detail="", **kw) -> PickResult:
        res = PickResult(status, reason, fish, drop, tuple(phases), planning_time_s=time.perf_counter() - t_begin,
                         detail=str(detail), **kw)
        if find_base_offset and status in (PickStatus.NO_GRASP, PickStatus.NO_APPROACH):
            off = _base_offset_search()(robot, scene, fish, q_start=q_start)
            if off is not None:
                res = dataclasses.replace(res, base_offset=off, reason=reason + (
                    f"; from a base offset of {np.round(off, 3).tolist()} m (base frame) it would be reachable"))
        return res

    refused = _refusal(fish, drop, base, with_fish, o, q_start)
    if refused is not None:
        return fail(*refused)
    # -- the grasp ------------------------------------------------------------------------------
    # the open jaws plan against a fish fatter by the grasp margin and floor and walls nearer by the
    # floor margin: each finger then keeps them from the real ones (check_task checks the real ones)
    cm_open = CollisionModel(r_open, margin_scene(base, fish, o.grasp_margin_for(fish), o.floor_margin))
    res, found, failure = _grasp(fish, base, cm_open, o, q_start)
    if found is None:
        return fail(*failure)
    q_grasp, approach, payload, cm_carry, retreat_path = found
    r_closed = robot_with_jaws(closed)
    q_pre = approach[0]
    grasp_tip = Kinematics(r_open).update(q_grasp).frame_position("jaw_tip")
    grasp_grip = Kinematics(r_open).update(q_grasp).frame_pose("jaw_tip").act(grip_point(P.JAW_MAX))
    # -- the moves --------------------------------------------------------------------------------
    if o.start_jaws != P.JAW_MAX:
        phases.append(Phase("open", _jaw_path(q_start, o.start_jaws, P.JAW_MAX), "jaws", FishRole.OBSTACLE))
    to_pre_path, why, status = _plan_to(r_open, with_fish, q_start, q_pre, CollisionModel(r_open, with_fish),
                                        methods=(o.method,), seed=seed)
    if to_pre_path is None:
        return fail(PickStatus.NO_PATH, f"no path to the pre-grasp: {why}", status)
    phases.append(Phase("to pre-grasp", _with_jaws(to_pre_path, P.JAW_MAX), "move", FishRole.OBSTACLE))
    phases.append(Phase("approach", _with_jaws(approach, P.JAW_MAX), "line", FishRole.OBSTACLE))
    phases.append(Phase("close", _jaw_path(q_grasp, P.JAW_MAX, closed), "jaws", FishRole.OBSTACLE, FishRole.HELD))
    phases.append(Phase("retreat", _with_jaws(retreat_path, closed), "line", FishRole.PAYLOAD))
    q_lift = retreat_path[-1]
    # -- the drop -----------------------------------------------------------------------------------
    drop_goal = PositionGoal(drop, point=grip_point(closed), tolerance=o.drop_tolerance)
    carry_margin = min(o.carry_margin, max(cm_carry.min_distance(q_lift[:4]) - 1e-4, 0.0))  # from where the lift left it
    dres = resolve_goal(r_closed, drop_goal, cm_carry, q_ref=q_lift, margin=max(o.lift_clearance, carry_margin))
    if not dres.success:
        near = obstacles_at(drop, base, within=0.03)
        return fail(PickStatus.NO_DROP, f"the drop point {np.round(drop, 3).tolist()} m: {dres.status}: {dres.message}"
                    + (f" (within 30 mm of {', '.join(near)})" if near else ""), dres.status)
    carry_path = None
    why, status = "the open jaws touch the scene at every drop configuration", ""
    cm_drop_open = CollisionModel(r_open, base)
    for jg in dres.goals[:3]:
        if cm_drop_open.min_distance(jg.q) <= 0:
            continue
        carry_path, why, status = _plan_to(r_closed, base, q_lift, jg.q, cm_carry, methods=(o.method, "ompl-rrtconnect"),
                                           seed=seed, margin=carry_margin)
        if carry_path is not None:
            break
    if carry_path is None:
        return fail(PickStatus.NO_PATH, f"no path carrying the fish to the drop: {why}", status)
    q_drop = carry_path[-1]
    phases.append(Phase("carry", _with_jaws(carry_path, closed), "move", FishRole.PAYLOAD))
    phases.append(Phase("release", _jaw_path(q_drop, closed, P.JAW_MAX), "jaws", FishRole.HELD, FishRole.IGNORED))
    _, back = approach_line(r_open, q_drop, o.drop_retreat_distance)
    dret = cartesian_path(r_open, cm_drop_open, q_drop, back)
    q_after = q_drop
    if dret.success:
        phases.append(Phase("drop retreat", _with_jaws(dret.path, P.JAW_MAX), "line", FishRole.IGNORED))
        q_after = dret.path[-1]
    if o.return_to_start:
        home_path, why, status = _plan_to(r_open, base, q_after, q_start, cm_drop_open, methods=(o.method,), seed=seed)
        if home_path is None:
            return fail(PickStatus.NO_PATH, f"no path back to the start: {why}", status)
        phases.append(Phase("return", _with_jaws(home_path, P.JAW_MAX), "move", FishRole.IGNORED))
    # -- one timed trajectory ----------------------------------------------------------------------
    traj = time_task(phases, fish=fish, scene=base, payload=payload, rate_hz=o.rate_hz)
    result = PickResult(PickStatus.SUCCESS, f"fish {fish.name!r} picked and dropped", fish, drop, tuple(phases), q_grasp,
                        grasp_tip, grasp_grip, traj, time.perf_counter() - t_begin,
                        extras={"payload": payload, "grasp_resolution": res, "drop_resolution": dres, "rate_hz": o.rate_hz})
    chk = check_task(result, scene)
    if not chk.ok:
        return dataclasses.replace(result, status=PickStatus.INVALID_TRAJECTORY,
                                   reason=f"the timed task trajectory failed the dense check: {chk.reason}")
    return dataclasses.replace(result, extras={**result.extras, "check": chk})


def _refusal(fish: Fish, drop, base: Scene, with_fish: Scene, o: PickOptions, q_start) -> tuple | None:
    """The pick's first step: ``(status, reason)`` of a task refused before any planning (a fish the
    jaws cannot take, a drop point inside an obstacle, a fish inside one, a start in collision), or None."""
    closed = fish.thickness
    if fish.radius > o.largest_radius() + 1e-12:
        return (PickStatus.TOO_THICK, f"fish {fish.name!r} is {closed * 1000:.1f} mm thick (radius {fish.radius * 1000:.1f} mm); "
                f"the jaws open {P.JAW_MAX * 1000:.0f} mm, so with {o.min_grasp_margin * 1000:.1f} mm per side the largest "
                f"radius they grip is {o.largest_radius() * 1000:.1f} mm")
    holding = obstacles_at(drop, base)
    if holding:
        return (PickStatus.NO_DROP, f"the drop point {np.round(drop, 3).tolist()} m is inside {', '.join(holding)}: "
                "the jaws release the fish there, so it must be in open water (above the basket, not in its wall)")
    inside = fish_overlaps(fish, base)
    if inside:
        return (PickStatus.FISH_IN_OBSTACLE, f"fish {fish.name!r} lies inside {', '.join(inside)}: check its position")
    cm_start = CollisionModel(robot_with_jaws(o.start_jaws), with_fish)
    if cm_start.min_distance(q_start) <= 0:
        D = cm_start.distances(q_start)
        p = D.closest()
        return (PickStatus.INVALID_START, f"the start configuration is in collision: {p.arm_name} touches {p.other_name}")
    return None


def _grasp(fish: Fish, base: Scene, cm_open: CollisionModel, o: PickOptions, q_start):
    """The pick's second step: the grasp resolution and, of its first ``o.max_grasps`` grasps, the
    first whose closed jaws are clear and whose straight approach and retreat (the fish carried) can
    be followed: ``(resolution, (q_grasp, approach, payload, carry model, retreat), None)``, or
    ``(resolution, None, (status, reason, detail))`` when none can."""
    r_open, closed = robot_with_jaws(P.JAW_MAX), fish.thickness
    goal = PositionGoal(fish.grasp_point, point=grip_point(P.JAW_MAX), tolerance=o.grasp_tolerance, across=fish.axis)
    res = resolve_goal(r_open, goal, cm_open, q_ref=q_start, limit_margin=GRASP_LIMIT_MARGIN)
    if not res.success:
        return res, None, (PickStatus.NO_GRASP, f"fish {fish.name!r}: {res.status}: {res.message}", res.status)
    r_closed = robot_with_jaws(closed)
    last = ("", "")
    for jg in res.goals[: o.max_grasps]:
        q_grasp = jg.q
        if CollisionModel(r_closed, base).min_distance(q_grasp) <= 0:  # the closed fingers, the fish held
            last = (PickStatus.NO_GRASP, "the closed jaws touch the scene at the grasp")
            continue
        approach = _first_line(r_open, cm_open, q_grasp, o.approach_distance, grip_point(P.JAW_MAX), across=fish.axis)
        if isinstance(approach, str):
            last = (PickStatus.NO_APPROACH, f"no straight approach can be followed: {approach}")
            continue
        approach = approach[::-1]
        payload = carried_payload(fish, q_grasp)
        cm_carry = CollisionModel(r_closed, base, payload=payload)
        retreat = _first_line(r_closed, cm_carry, q_grasp, o.retreat_distance, grip_point(closed), lifting=True)
        if isinstance(retreat, str):
            last = (PickStatus.NO_APPROACH, f"no straight retreat with the fish can be followed: {retreat}")
            continue
        return res, (q_grasp, approach, payload, cm_carry, retreat), None
    st, msg, *det = last
    return res, None, (st, f"fish {fish.name!r}: {msg}", det[0] if det else "")


def load_pick(path, *, scene: Scene | None = None) -> PickResult:
    """A planned pick back from its file (``alpha5 pick --out PICK.json``, :meth:`PickResult.to_json`)
    without planning again: the fish, the phases with the fish's role in each, the carried payload
    (from the grasp), and the timed trajectory rebuilt exactly as planned (each phase timed by the
    method the planner used, recorded in the file; ``scene`` is only needed for a file that does not
    record it). Raises :class:`~alpha5_planner.exceptions.TrajectoryError` for a file that is not a
    successful pick."""
    import json
    from pathlib import Path

    from ..exceptions import TrajectoryError

    path = Path(path)
    try:
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise TrajectoryError(f"cannot read the pick file {path}: {e}") from None
    if not is_pick_document(doc):
        raise TrajectoryError(f"{path} is not a pick file (alpha5 pick --out): it needs 'fish', 'drop', 'grasp' and 'phases'")
    if doc.get("success") is not True:
        raise TrajectoryError(f"{path}: the pick did not succeed (status {doc.get('status')!r}); only a planned pick is replayed")
    legacy = {"open": "obstacle", "to pre-grasp": "obstacle", "approach": "obstacle", "close": "obstacle", "release": "held"}
    try:
        fd = dict(doc["fish"])
        fish = Fish(position=fd["position"], yaw=fd.get("yaw", 0.0), length=fd.get("length", 0.12),
                    radius=fd.get("radius", 0.010), name=fd.get("name", "fish"), grasp=fd.get("grasp"))
        phases = []
        for d in doc["phases"]:
            p5 = np.asarray(d["path"], dtype=float)
            if p5.ndim != 2 or p5.shape[1] != 5 or not np.all(np.isfinite(p5)):
                raise TrajectoryError(f"{path}: phase {d.get('name')!r}: a path of (base, shoulder, elbow, wrist, jaws) rows")
            if "fish" in d:
                role, end = d["fish"], d.get("fish_end")
            else:  # a file from before the roles were recorded: the roles its phases had then
                role = "payload" if d.get("carrying") else legacy.get(d["name"], "ignored")
                end = {"close": "held", "release": "ignored"}.get(d["name"])
            phases.append(Phase(d["name"], p5, d["kind"], FishRole(role), None if end is None else FishRole(end)))
        q_grasp = np.asarray(doc["grasp"]["q"], dtype=float)
        drop = np.asarray(doc["drop"], dtype=float)
        rate = float(doc.get("rate_hz", 50.0))
    except (KeyError, TypeError, ValueError) as e:
        raise TrajectoryError(f"{path}: not a readable pick file ({type(e).__name__}: {e})") from None
    payload = carried_payload(fish, q_grasp)
    timing = [d.get("timing") for d in doc["phases"]]
    methods = [m if m in ("toppra", "trapezoid") else None for m in timing] if all(timing) else None
    if methods is None and scene is None:
        scene = Scene()
    traj = time_task(phases, fish=fish, scene=scene if scene is not None else Scene(), payload=payload, rate_hz=rate,
                     methods=methods)
    kin = Kinematics(robot_with_jaws(P.JAW_MAX)).update(q_grasp)
    return PickResult(PickStatus.SUCCESS, str(doc.get("reason", "")), fish, drop, tuple(phases), q_grasp,
                      kin.frame_position("jaw_tip"), kin.frame_pose("jaw_tip").act(grip_point(P.JAW_MAX)), traj,
                      float(doc.get("planning_time_s", 0.0)), extras={"payload": payload, "rate_hz": rate, "file": str(path),
                                                                     "scene": doc.get("scene", "absent")})


def pick_scene(scene: Scene, doc: dict) -> Scene:
    """The scene as a pick file's pick saw it: of its ``[[fish]]``, only those the file lists as still in
    the tank (``fish_in_tank``, written by ``alpha5 pick`` when it picks several: the fish already in
    the basket are no longer obstacles) besides the picked one; the scene as it is for a file without the list."""
    keep = doc.get("fish_in_tank") if isinstance(doc, dict) else None
    if keep is None or not scene_fish(scene):
        return scene
    picked = (doc.get("fish") or {}).get("name")
    return Scene(list(scene), name=scene.name, fish=tuple(f for f in scene_fish(scene) if f.name in keep or f.name == picked),
                 drop=scene.drop)


def is_pick_document(doc) -> bool:
    """Whether a JSON document is a pick file (``alpha5 pick --out``) rather than a plan file."""
    return isinstance(doc, dict) and all(k in doc for k in ("fish", "drop", "phases", "grasp"))


def load_pick_trajectory(path, *, scene: Scene | None = None) -> TaskTrajectory:
    """The timed task of a pick file, jaws included (the ``(N, 5)`` joints and opening with their
    velocities and each sample's phase): what ``alpha5 replay PICK.json`` streams (see :func:`load_pick`)."""
    return load_pick(path, scene=scene).trajectory


def base_swing(result: PickResult, q_min: float = float(P.Q_MIN[0]), q_max: float = float(P.Q_MAX[0])) -> dict | None:
    """How far the base turns out to the fish and back, and what would save it, or None for a failed task.

    The base cannot turn through its stop (``q_min`` .. ``q_max``, 0 .. 350 deg): a fish whose
    bearing is just the other side of the stop from the rest pose costs nearly a whole turn each way.
    Returns ``{"out_deg", "back_deg", "long_way": bool, "rest_base_deg", "rest_travel_deg",
    "heading_deg", "heading_travel_deg"}``: the base travel to the grasp and from the release back
    [deg]; a rest pose's base angle between the grasp's and the drop's and the travel from it; an
    ROV heading change [deg, about the base axis, positive counter-clockwise seen from above] that
    shifts the grasp's and drop's base angles (joint angles the same world point needs turn by minus
    the heading) so the least base travel results, and that travel (the arm's own reach and the scene
    not re-checked: plan again from there).
    """
    if not result.success or result.trajectory is None:
        return None
    q = result.trajectory.q[:, 0]
    names = result.trajectory.phase_names
    k_close, k_release = names.index("close"), names.index("release")
    ph = result.trajectory.phase
    out = float(np.degrees(np.abs(np.diff(q[ph <= k_close])).sum()))
    back = float(np.degrees(np.abs(np.diff(q[ph >= k_release])).sum()))
    b0 = float(np.degrees(q[0]))
    bg = float(np.degrees(q[ph == k_close][0]))
    bd = float(np.degrees(q[ph == k_release][0]))
    lo, hi = math.degrees(q_min), math.degrees(q_max)

    def travel(b0, bg, bd):
        return abs(bg - b0) + abs(bd - bg) + abs(b0 - bd)

    rest = min(max(0.5 * (bg + bd), lo), hi)
    arm_moves = [float(np.degrees(np.abs(np.diff(q[ph == k])).sum())) for k, p in enumerate(result.phases) if p.kind != "jaws"]
    best = (travel(b0, bg, bd), 0.0)
    for h in range(-179, 181):
        g, d = (bg - h) % 360.0, (bd - h) % 360.0
        if lo <= g <= hi and lo <= d <= hi and travel(b0, g, d) < best[0] - 1e-9:
            best = (travel(b0, g, d), float(h))
    return {"out_deg": out, "back_deg": back, "total_deg": float(np.degrees(np.abs(np.diff(q)).sum())),
            "long_way": max(arm_moves, default=0.0) > 180.0, "rest_base_deg": rest,
            "rest_travel_deg": travel(rest, bg, bd), "heading_deg": best[1], "heading_travel_deg": best[0]}


def base_swing_text(result: PickResult) -> str:
    """One line on the base's swing (see :func:`base_swing`): said when it goes the long way round its stop."""
    b = base_swing(result)
    if b is None or not b["long_way"]:
        return ""
    txt = (f"the base swings the long way round its stop: {b['out_deg']:.0f} deg out to the fish, {b['back_deg']:.0f} deg "
           f"back, {b['total_deg']:.0f} deg in all")
    if b["rest_travel_deg"] < b["total_deg"] - 10.0:
        txt += f"; from a rest pose with the base at {b['rest_base_deg']:.0f} deg it would turn about {b['rest_travel_deg']:.0f} deg"
    if b["heading_deg"] != 0.0 and b["heading_travel_deg"] < b["total_deg"] - 10.0:
        turn = "counter-clockwise" if b["heading_deg"] > 0 else "clockwise"
        txt += (f"; with the ROV turned {abs(b['heading_deg']):.0f} deg {turn} (seen from above) about "
                f"{b['heading_travel_deg']:.0f} deg (plan again from there)")
    return txt


def task_scene(scene: Scene, fish: Fish) -> Scene:
    """``scene`` with every other fish of its ``[[fish]]`` tables an obstacle (unless an obstacle of
    that name is there already): the picked fish's neighbours are in the way of its pick. The
    picked fish's own table is left to the task (an obstacle, held, carried, let go: :class:`FishRole`)."""
    others = [f for f in scene_fish(scene) if f.name != fish.name and f.name not in scene]
    if not others:
        return scene
    out = scene.copy()
    for f in others:
        out.add(f.obstacle())
    return out


def margin_scene(scene: Scene, fish: Fish, grasp_margin: float, floor_margin: float) -> Scene:
    """``scene`` without the fish's own obstacle, its half-spaces (floor, walls) moved towards the
    arm by ``floor_margin`` and the fish as a capsule fatter by ``grasp_margin`` [m]: what the open
    jaws are planned against at the grasp and along the approach."""
    out = Scene(name=f"{scene.name} (margins)")
    for o in scene:
        if o.name == fish.name:
            continue
        if o.kind == "halfspace" and floor_margin > 0:
            n = np.asarray(o.spec["normal"], dtype=float)
            n = n / np.linalg.norm(n)
            o = Obstacle.halfspace(o.name, n.tolist(), float(o.spec["offset"]) / float(np.linalg.norm(o.spec["normal"]))
                                   + floor_margin)
        else:
            p, R = scene.pose(o.name)
            o = dataclasses.replace(o, position=p, rotation=R)
        out.add(o)
    out.add(Obstacle.capsule(fish.name, fish.position, fish.radius + grasp_margin, max(fish.length - 2 * fish.radius, 1e-6),
                             rpy=fish.rpy))
    return out


def grasp_tolerance(result: PickResult, scene: Scene) -> dict | None:
    """How far the fish may lie from where it was given before a finger lands on it [m], at the grasp:
    ``across`` the smaller clearance of the two open fingers from the fish (a fish off by more
    across its axis is hit on the way in), ``along`` how far the grip may slide along the fish before
    the fingers (30 mm wide) reach its rounded end, ``floor`` the open jaws' clearance from the
    scene's half-spaces there, and ``fingers`` the two clearances by finger name."""
    if result.grasp_q is None:
        return None
    fish = result.fish
    cm = CollisionModel(robot_with_jaws(P.JAW_MAX), scene_with(scene_without(scene, fish.name), fish.obstacle()))
    D = cm.distances(result.grasp_q)
    fingers, floor = {}, float("inf")
    halfspaces = {o.name for o in scene if o.kind == "halfspace"}
    for k, pr in enumerate(D.pairs):
        if pr.kind != "obstacle":
            continue
        if pr.other_name == fish.name and pr.arm_name.startswith("jaw_"):
            fingers[pr.arm_name] = min(fingers.get(pr.arm_name, float("inf")), float(D.distance[k]))
        elif pr.other_name in halfspaces and pr.arm_name.startswith("jaw"):
            floor = min(floor, float(D.distance[k]))
    grip_along = float(abs((result.grasp_grip_point - fish.position) @ fish.axis))
    along = fish.length / 2 - fish.radius - P.JAW_FINGER_SIZE[1] / 2 - grip_along
    return {"across": min(fingers.values()) if fingers else float("nan"), "along": along, "floor": floor, "fingers": fingers}


def obstacles_at(point, scene: Scene, within: float = 0.0) -> list[str]:
    """The obstacles of ``scene`` that ``point`` [m] is inside (or within ``within`` of), by name."""
    import coal

    ball = coal.Sphere(1e-4)
    T = coal.Transform3s(np.eye(3), np.asarray(point, dtype=float))
    out = []
    for o in scene:
        p, R = scene.pose(o.name)
        d = coal.distance(ball, T, o.geometry, coal.Transform3s(R, p), coal.DistanceRequest(), coal.DistanceResult())
        if d <= within:
            out.append(o.name)
    return out


def _plan_to(robot, scene, q_from, q_to, cm, *, methods, seed, margin: float = 0.0):
    """A planned path from ``q_from`` ending exactly at ``q_to`` (:func:`_end_at`), planned and
    checked against ``cm``, by the first of ``methods`` that finds one.

    Returns ``(path, "", "")``, or ``(None, why, status)`` for the last method's failure: ``why``
    the planner's status and message, or that its path ends short and the last step is blocked
    (``status`` then empty: the planner succeeded).
    """
    from ..planning.core import plan

    why, status = "", ""
    for method in dict.fromkeys(methods):
        options = None
        if margin > 0 and method in ("auto", "ompl-rrtconnect"):  # planned with room for the check's margin
            options = {"margin": margin + 0.003}
        r = plan(robot, scene, q_from, q_to, method=method, options=options, seed=seed, on_invalid="status", collision=cm)
        if not r.success:
            why, status = f"{r.status}: {r.message}", r.status
            continue
        path = _end_at(r.path, q_to, cm)
        if path is None:
            why, status = "the planned path ends short of it and the last step is blocked", ""
            continue
        if margin > 0 and not cm.check_path(path, resolution=0.002, margin=margin).ok:
            why, status = f"the planned path comes closer than the {margin * 1000:.1f} mm margin to the scene", ""
            continue
        return path, "", ""
    return None, why, status


def _end_at(path, q, cm):
    """``path`` ending exactly at ``q`` (a planner stops within its goal tolerance): the last
    straight step appended if it passes the dense check, else None."""
    path = np.atleast_2d(path)
    if np.allclose(path[-1], q, atol=1e-12):
        return path
    if not cm.check_path(np.vstack([path[-1], q]), resolution=0.002, distances=True).ok:
        return None
    return np.vstack([path, q])


def _first_line(robot, cm, q_grasp, distance, point, *, lifting: bool = False, across=None):
    """The first straight line from the grasp that can be followed: back along the jaws' axis,
    straight up, back and up, up and out, up and in (from the base axis); each at the full
    ``distance``, then a half and a quarter of it. Returns the joint path (from
    the grasp), or the last failure's message."""
    ik = PointIK(robot, "jaw_tip", point)
    at = ik.position(q_grasp)
    x = ik.jaw_axes(q_grasp)[0]
    last = ""
    up = np.array([0.0, 0.0, 1.0])
    out = np.r_[at[:2], 0.0] / max(np.linalg.norm(at[:2]), 1e-9)
    directions = (("back along the jaws' axis", -x), ("straight up", up),
                  ("back and up", (up - x) / np.linalg.norm(up - x)), ("up and outward", (up + out) / np.linalg.norm(up + out)),
                  ("up and inward", (up - out) / np.linalg.norm(up - out)))
    # at a joint limit: the direction the point moves when the joints near a limit move away from it
    near = np.radians(5.0)
    away = np.where(q_grasp - robot.q_min < near, 1.0, 0.0) - np.where(robot.q_max - q_grasp < near, 1.0, 0.0)
    away[3] = 0.0
    if np.any(away):
        ik.kin.update(q_grasp, check=False)
        v = ik.kin.point_jacobian(ik.joint, at) @ away
        if np.linalg.norm(v) > 1e-9:
            v = v / np.linalg.norm(v)
            if v[2] < 0:  # never into what the fish lies on: keep the rising part
                v = np.r_[v[:2], 0.0] / max(np.linalg.norm(v[:2]), 1e-9)
            directions = (("away from the joint limits", v), *directions)
    if across is not None:  # keep the fish centred between the fingers: lines across the opening axis only
        y = ik.jaw_axes(q_grasp)[1]
        flat = []
        for label, v in directions:
            v = v - (v @ y) * y
            if np.linalg.norm(v) > 0.2:
                flat.append((label + " (in the jaws' plane)", v / np.linalg.norm(v)))
        directions = tuple(flat)
    for d in (distance, distance / 2, distance / 4):
        for label, direction in directions:
            line = cartesian_path(robot, cm, q_grasp, at + d * direction, point=point, margin=-1.0 if lifting else 0.0,
                                  across=across)
            if line.success and (not lifting or _lifts_clear(cm, line.path)):
                return line.path
            last = f"{d * 1000:.0f} mm {label}: " + (line.message if not line.success else "the fish does not lift clear")
    return last


def _lifts_clear(cm, path, clearance: float = 0.0, resolution: float = 0.002) -> bool:
    """Lifting the fish off what it lies on: every pair keeps ``clearance`` along ``path``, except
    the carried fish against scene obstacles it starts touching (at most :data:`RESTING_CONTACT`
    deep), whose distance must grow until clear and then stay clear."""
    q = densify(np.atleast_2d(path), resolution)
    D = np.array([cm.distance_values(x) for x in q])  # (M, P)
    payload_pairs = np.array([p.arm == getattr(cm, "payload_geom", -1) and p.kind == "obstacle" for p in cm.pairs])
    resting = payload_pairs & (D[0] <= clearance)
    if np.any(D[:, ~resting] <= clearance):
        return False
    for k in np.flatnonzero(resting):
        d = D[:, k]
        if d[0] < -RESTING_CONTACT:
            return False
        clear = d > clearance
        if not clear.any():
            return False
        first = int(np.argmax(clear))
        if not (np.all(clear[first:]) and np.all(np.diff(d[: first + 1]) >= -1e-7)):
            return False
    return True


def _jaw_path(q, a: float, b: float) -> np.ndarray:
    return np.vstack([np.r_[q, a], np.r_[q, b]])


# ---------------------------------------------------------------------------------------------
# timing


def _jaw_profile(a: float, b: float, rate_hz: float, v: float = P.JAW_V_MAX, acc: float = P.JAW_V_MAX / 0.2):
    from ..trajectory import trapezoid_profile

    d = b - a
    if abs(d) < 1e-12:
        return np.zeros(1), np.full(1, a), np.zeros(1)
    vs, as_ = v / abs(d), acc / abs(d)
    _, _, _, T = trapezoid_profile(vs, as_, np.zeros(1))
    ts = np.append(np.arange(0.0, T, 1.0 / rate_hz), T)
    s, sd, _, _ = trapezoid_profile(vs, as_, ts)
    return ts, a + s * d, sd * d


def time_task(phases, *, fish: Fish, scene: Scene, payload: Payload | None, rate_hz: float = 50.0,
              methods=None) -> TaskTrajectory:
    """One trajectory through every phase, within the rated speeds, each arm phase collision-free.

    Arm phases: toppra through the waypoints, checked densely against the phase's collision model
    (the jaws as they are, the fish an obstacle or carried); if the spline cuts into something,
    exact trapezoids along the straight segments. Jaw phases: the jaws alone, trapezoid at
    the rated jaw speed.
    """
    from ..trajectory import time_parameterize

    ts, qs, qds, ph, used = [], [], [], [], []
    t0 = 0.0
    for k, phase in enumerate(phases):
        given = None if methods is None else methods[k]
        path = np.asarray(phase.path, dtype=float)
        if phase.kind == "jaws":
            t, jaw, vj = _jaw_profile(path[0, 4], path[-1, 4], rate_hz)
            q = np.column_stack([np.repeat(path[:1, :4], len(t), axis=0), jaw])
            qd = np.column_stack([np.zeros((len(t), 4)), vj])
        else:
            jaws = float(path[0, 4])
            cm = phase_collision(phase, fish=fish, scene=scene, payload=payload)
            pts = path[:, :4]
            if len(pts) < 2 or np.allclose(pts[0], pts[-1]) and len(pts) == 2:
                t, q4, qd4 = np.zeros(1), pts[:1], np.zeros((1, 4))
            else:
                tr = None
                for method in ("toppra", "trapezoid") if given is None else (given,):
                    cand = time_parameterize(pts, P.V_MAX, P.A_MAX, method=method, rate_hz=rate_hz).sample(rate_hz)
                    if given is not None or method == "trapezoid" or cm.check_path(
                            cand.q, resolution=0.002, distances=True, margin=-1.0 if phase.lifting else 0.0).ok:
                        if given is None and phase.lifting and method == "toppra" and not _lifts_clear(cm, cand.q):
                            continue
                        tr, given = cand, method
                        break
                if np.any(np.abs(tr.qd) > P.V_MAX * (1 + 1e-9)):  # a sample over the rated speed (by 0.1 %
                    # on a trapezoid's corner, seen on a carry): the same method within 0.5 % less
                    tr = time_parameterize(pts, P.V_MAX * 0.995, P.A_MAX * 0.995, method=given, rate_hz=rate_hz).sample(rate_hz)
                t, q4, qd4 = tr.t - tr.t[0], tr.q, tr.qd
            q = np.column_stack([q4, np.full(len(t), jaws)])
            qd = np.column_stack([qd4, np.zeros(len(t))])
        sl = slice(1, None) if ts else slice(None)  # the shared sample once
        ts.append(t0 + t[sl])
        qs.append(q[sl])
        qds.append(qd[sl])
        ph.append(np.full(len(t[sl]), k))
        used.append(given or ("jaws" if phase.kind == "jaws" else "still"))
        t0 += float(t[-1])
    return TaskTrajectory(np.concatenate(ts), np.vstack(qs), np.vstack(qds), np.concatenate(ph), tuple(p.name for p in phases),
                          tuple(used))


def phase_collision(phase: Phase, *, fish: Fish, scene: Scene, payload: Payload | None, end: bool = False) -> CollisionModel:
    """The collision model a phase is checked against: the jaws at the phase's opening (``end``:
    at its last, for a jaw phase's end), the fish as the phase's :class:`FishRole` has it."""
    path = np.asarray(phase.path)
    return role_collision(phase.role_end if end else phase.fish, float(path[-1 if end else 0, 4]), fish=fish,
                          scene=scene, payload=payload)


def role_collision(role: FishRole, jaws: float, *, fish: Fish, scene: Scene, payload: Payload | None) -> CollisionModel:
    """The arm with its jaws at ``jaws`` [m] against ``scene`` and the fish as ``role`` has it: an
    obstacle, the payload in the jaws, or not there (held between the fingers, or let go)."""
    robot = robot_with_jaws(jaws)
    base = scene_without(scene, fish.name)
    if role is FishRole.PAYLOAD:
        if payload is None:
            raise ConfigurationError("the fish is carried in this phase, but the task has no payload to check it with")
        return CollisionModel(robot, base, payload=payload)
    if role is FishRole.OBSTACLE:
        return CollisionModel(robot, scene_with(base, fish.obstacle()))
    return CollisionModel(robot, base)


@dataclass(frozen=True)
class TaskCheck:
    ok: bool
    min_distance: float  # [m] over the whole task (the carried fish's lift-off from its resting contact excepted)
    reason: str
    checked: int


def check_task(result: PickResult, scene: Scene, resolution: float = 0.002) -> TaskCheck:
    """The independent dense check of a task's timed trajectory (see the module docstring).

    Rebuilds every collision model from the task's description (nothing shared with the planning),
    walks the trajectory's samples phase by phase, densified so no arm point moves more than
    ``resolution`` between checks; jaw motions are checked at both openings (the moving finger
    translates by less than its own thickness, so the two boxes cover its sweep). The carried
    fish lying on the floor at the grasp is allowed to start in contact while it lifts off (its
    distance must grow until clear, then stay clear).
    """
    traj = result.trajectory
    payload = result.extras.get("payload")
    scene = task_scene(scene, result.fish)
    worst = float("inf")
    n = 0
    for k, phase in enumerate(result.phases):
        idx = np.flatnonzero(traj.phase == k)
        if k > 0:
            idx = np.r_[idx[0] - 1, idx] if len(idx) else idx
        samples = traj.q[idx]
        if phase.kind == "jaws":
            # each end at its own opening, the fish as the phase has it there: an obstacle while the
            # jaws are open around it, held (not checked against the fingers) once they are closed on it
            for jaws, role in ((samples[0, 4], phase.fish), (samples[-1, 4], phase.role_end)):
                cm = role_collision(role, float(jaws), fish=result.fish, scene=scene, payload=payload)
                d = cm.min_distance(samples[0, :4])
                worst, n = min(worst, d), n + 1
                if d <= 0:
                    return TaskCheck(False, worst, f"{phase.name}: contact at jaws {jaws * 1000:.1f} mm ({d * 1000:.1f} mm)", n)
            continue
        cm = phase_collision(phase, fish=result.fish, scene=scene, payload=payload)
        q = densify(samples[:, :4], resolution)
        d = np.array([cm.min_distance(x) for x in q])
        n += len(d)
        if phase.lifting:
            if not _lifts_clear(cm, samples[:, :4], 0.0, resolution):
                return TaskCheck(False, min(worst, float(d.min())), f"{phase.name}: the carried fish does not lift clear", n)
            d = d[int(np.argmax(d > 0)):]
        if len(d) and d.min() <= 0:
            return TaskCheck(False, min(worst, float(d.min())), f"{phase.name}: contact ({d.min() * 1000:.1f} mm)", n)
        worst = min(worst, float(d.min()) if len(d) else worst)
    return TaskCheck(True, worst, "", n)


__all__ = ["pick", "Fish", "FishRole", "PickOptions", "PickResult", "PickStatus", "Phase", "TaskTrajectory", "TASK_CSV_COLUMNS",
           "check_task", "time_task", "REST_Q", "robot_with_jaws", "PHASE_SETTLE_S", "role_collision",
           "base_swing", "base_swing_text", "load_pick", "load_pick_trajectory", "is_pick_document", "carried_payload",
           "margin_scene", "grasp_tolerance", "GRASP_SLACK", "task_scene", "pick_scene",
           "obstacles_at", "scene_fish"]
