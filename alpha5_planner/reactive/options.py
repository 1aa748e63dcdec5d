"""Reactive mode's data: settings, tuning constants, outcomes and the tick's :class:`Command` (no behaviour)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from .. import params as P
from ..exceptions import Alpha5Error
from ..planners.pf import PFOptions



#: Replanned paths keep this much more than the filter's margin [m], so the filter never blocks them.
PLAN_EXTRA_MARGIN = 0.015
#: One-joint shortcut attempts of a replan (``AutoOptions.partial_iterations``; auto's default is 8).
REPLAN_PARTIAL_SHORTCUTS = 20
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
