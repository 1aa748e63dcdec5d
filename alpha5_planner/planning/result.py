"""The planner contract's types: :class:`Status` (why a planner stopped), :class:`PlanResult` (its
outcome, the plan file's format), :class:`Verification` (how ``plan()`` checks the path: see
:mod:`.core`), :class:`Problem` (the validated query a planner gets) and :data:`GOAL_TOLERANCE`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from ..collision.model import CollisionModel
from ..robot import Robot
from ..scene import Scene

#: Success threshold of the thesis: |q - q_goal| < 2 deg (norm of the whole joint vector).
GOAL_TOLERANCE = float(np.radians(2.0))  # [rad]


class Status(str, Enum):
    """Why a planner stopped."""

    SUCCESS = "success"
    LOCAL_MINIMUM = "local minimum"
    ITERATION_LIMIT = "iteration limit"
    TIME_LIMIT = "time limit"
    NO_PATH = "no path found"
    INVALID_START = "invalid start"
    INVALID_GOAL = "invalid goal"
    INVALID_PATH = "invalid path"  # the planner returned a path that failed the independent check

    def __str__(self) -> str:
        return self.value


class Verify(str, Enum):
    """Which model ``plan()`` checks a planner's path on (see the module docstring)."""

    INDEPENDENT = "independent"  # plan()'s own final check: fresh models of the real arm
    OWN_MODEL = "own model"  # the world model the planner declares (Verification.model), densely

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Verification:
    """How ``plan()`` verifies a planner's path before it can be a success (on :attr:`PlanResult.verification`).

    Attributes:
        kind: :attr:`Verify.INDEPENDENT` (default) or :attr:`Verify.OWN_MODEL`.
        model: the planner's own world model (a :class:`CollisionModel`), for ``OWN_MODEL`` only.
        margin: clearance the path must keep on that model [m] (e.g. a link radius the model's
            segments leave out).
        why: what the model is, for readers of the result.
    """

    kind: Verify = Verify.INDEPENDENT
    model: Any = None
    margin: float = 0.0
    why: str = ""

    def __post_init__(self):
        if not isinstance(self.kind, Verify):
            raise ValueError(f"Verification.kind must be a Verify ({', '.join(v.name for v in Verify)}), got {self.kind!r}")
        if self.kind is Verify.OWN_MODEL and not callable(getattr(self.model, "check_path", None)):
            raise ValueError("Verification.own_model needs the planner's world model (a CollisionModel with check_path)")
        if self.kind is Verify.INDEPENDENT and (self.model is not None or self.margin != 0.0):
            raise ValueError("an independent verification takes no model and no margin (plan()'s own check uses the real arm)")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"Verification.margin must be a finite clearance >= 0 m, got {self.margin!r}")

    @classmethod
    def own_model(cls, model, margin: float = 0.0, why: str = "") -> "Verification":
        """The planner's paths are checked on ``model`` (its own world model) with ``margin`` [m]."""
        return cls(Verify.OWN_MODEL, model, float(margin), why)


@dataclass(frozen=True)
class PlanResult:
    """The outcome of :func:`plan`.

    Attributes:
        status: why the planner stopped (:class:`Status`).
        path: (N, 4) joint path [rad], from the start; on failure, as far as the planner got.
        iterations: planner iterations (descent steps, tree extensions, ...).
        potential: (N,) the potential U along the path, for field planners (else None; ``auto``: None
            when it answers with the straight segment, which it checks without building a field).
            A planner may give a function instead, evaluated on first access (``auto`` does: one
            field evaluation per point of the smoothed path, 1-2 ms a plan, paid only by a caller
            who reads it).
        time_s: wall time of the planner [s] (without plan()'s own checks).
        method: the method name.
        message: a human-readable account of the outcome.
        min_clearance: the smaller of ``obstacle_clearance`` and ``self_clearance`` [m] (nan if
            not checked). Kept for old readers; prefer the two below, which say what was close.
        obstacle_clearance: smallest arm-obstacle distance along the densified path [m], on the
            real arm's shapes whatever the planner's own model (inf without obstacles).
        obstacle_pair: (arm shape, obstacle name) of ``obstacle_clearance``, or None.
        self_clearance: smallest distance between two links of the real arm along the path [m]
            (e.g. the mounting tube and the upper arm when folded; not an obstacle).
        self_pair: (arm shape, arm shape) of ``self_clearance``, or None.
        timings: named durations [s] (e.g. "descent", "escape", "smoothing", "check").
        wait_s: wall time a caller of :func:`plan` waits [s]: input checks, collision models,
            the planner and the independent final check (nan outside :func:`plan`).
        extras: planner-specific details (step sizes, escapes, ...).
        verification: how ``plan()`` checked the path (:class:`Verification`; the planner declares
            it, default independent).
    """

    status: Status
    path: np.ndarray
    iterations: int
    time_s: float
    method: str
    potential: np.ndarray | None = None
    message: str = ""
    min_clearance: float = float("nan")
    obstacle_clearance: float = float("nan")
    obstacle_pair: tuple | None = None
    self_clearance: float = float("nan")
    self_pair: tuple | None = None
    timings: dict = field(default_factory=dict)
    extras: dict = field(default_factory=dict)
    wait_s: float = float("nan")
    verification: Verification = Verification()

    @property
    def success(self) -> bool:
        return self.status is Status.SUCCESS

    @property
    def final_error(self) -> float:
        """|q_end - q_goal| [rad] (nan without a goal in extras)."""
        goal = self.extras.get("q_goal")
        return float(np.linalg.norm(self.path[-1] - goal)) if goal is not None and len(self.path) else float("nan")

    def replace(self, **changes) -> "PlanResult":
        """A copy with ``changes`` (``dataclasses.replace``), a deferred potential left deferred."""
        changes.setdefault("potential", self.__dict__.get("_potential"))
        return dataclasses.replace(self, **changes)

    def path_length(self) -> float:
        """Length of the path in joint space [rad] (sum of segment norms)."""
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum()) if len(self.path) > 1 else 0.0

    def clearance_text(self) -> str:
        """``obstacle clearance 32.6 mm (jaw_moving - obstacle), self clearance 6.3 mm (mount_tube - upper_arm_long)``."""
        if np.isnan(self.obstacle_clearance) and np.isnan(self.self_clearance):
            return "clearance not checked"
        return self._clearance().describe()

    def _clearance(self):
        from ..collision.model import Clearance

        return Clearance(self.obstacle_clearance, self.obstacle_pair, self.self_clearance, self.self_pair)

    def to_json(self) -> dict:
        """The plan file format of ``alpha5 plan --out``.

        ``min_clearance_m`` (the smaller of the two) is kept for old readers;
        ``obstacle_clearance_m`` / ``self_clearance_m`` [m] and their ``*_pair`` name what was close.
        """
        clear = self._clearance().to_json() if not np.isnan(self.obstacle_clearance) else {
            "obstacle_clearance_m": None, "obstacle_clearance_pair": None, "self_clearance_m": None, "self_clearance_pair": None}
        return {
            "status": self.status.value,
            "success": self.success,
            "method": self.method,
            "path": np.asarray(self.path, dtype=float).tolist(),
            "iterations": int(self.iterations),
            "time_s": float(self.time_s),
            "min_clearance_m": None if not np.isfinite(self.min_clearance) else float(self.min_clearance),
            **clear,
            "message": self.message,
            # the obstacles it was planned among (Scene.obstacles_sha256): alpha5 replay --scene
            # compares them with the scene file it is given; alpha5 plan --out adds the file's own hash
            **({"scene": {"obstacles_sha256": self.extras["scene_obstacles_sha256"]}}
               if "scene_obstacles_sha256" in self.extras else {}),
        }


def _potential_get(self: PlanResult):
    v = self.__dict__.get("_potential")
    if callable(v):  # a planner's deferred trace (see the docstring): evaluated once, kept
        v = np.asarray(v(), dtype=float)
        self.__dict__["_potential"] = v
    return v


def _potential_set(self: PlanResult, value) -> None:
    self.__dict__["_potential"] = value


PlanResult.potential = property(_potential_get, _potential_set, doc="(N,) the potential U along the path, or None (see the class).")


@dataclass(frozen=True)
class Problem:
    """A validated query, with the collision model the planner must respect.

    Attributes:
        robot, scene: the arm and its obstacles.
        q_start, q_goal: (4,) [rad], inside the limits.
        collision: collision model of the real arm against ``scene`` (self pairs included).
        seed: the query's seed (for planners that spawn their own generators).
    """

    robot: Robot
    scene: Scene
    q_start: np.ndarray
    q_goal: np.ndarray
    collision: CollisionModel
    seed: int | None = None
