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

The rooms: :mod:`.options` (settings, constants, outcomes, the tick's command), :mod:`.sources`
(obstacle sources), :mod:`.safety_filter` (the least-distance filter), :mod:`.escape` (the escape
check), :mod:`.controller` (the
tick), :mod:`.loop` (the run loop, clocks, recordings and their readers), :mod:`.episodes` (random
episodes and their independent clearance evaluation). The arms live with the bridge
(:mod:`alpha5_planner.bridge.arm`) and are re-exported here.

Commands to the arm: ``command="position"`` (default) sends POSITION ``q + lead * qd`` (the
arm's position loop of gain ``1/lead`` turns it into the velocity ``qd``; if the link dies the arm
stops at most ``lead * qd`` further on), ``command="velocity"`` sends VELOCITY ``qd``.
"""

from __future__ import annotations

from ..bridge.arm import Arm, BridgeArm, SimulatedArm
from .options import (
    CLOSING_SPEED,
    ESCAPE_BUFFER,
    ESCAPE_RANGE,
    ESCAPE_TIMES,
    EXIT_CODES,
    PLAN_EXTRA_MARGIN,
    SOFT_RANGE,
    Command,
    Outcome,
    ReactiveError,
    ReactiveOptions,
)
from .sources import (
    ObstacleSource,
    PoseStream,
    ScriptedSource,
)
from .safety_filter import (
    Constraints,
    FilterResult,
    escape_candidates,
    least_distance,
    safety_filter,
)
from .controller import (
    ReactiveController,
)
from .loop import (
    TICK_COLUMNS,
    LoopTiming,
    RealClock,
    ReactiveResult,
    SimClock,
    TickLog,
    load_obstacle_log,
    read_trailer,
    run,
    run_bridge,
    sidecar_paths,
    simulate,
)
from .episodes import (
    DODGE_RATIO,
    FIXED_SHAPES,
    REACTION_TIME,
    RETREAT_TIME,
    Episode,
    Retreat,
    episode_clearance,
    motion_end,
    random_episode,
    recording_clearance,
    retreat_check,
)

__all__ = [
    "Arm",
    "BridgeArm",
    "CLOSING_SPEED",
    "Command",
    "Constraints",
    "DODGE_RATIO",
    "ESCAPE_BUFFER",
    "ESCAPE_RANGE",
    "ESCAPE_TIMES",
    "EXIT_CODES",
    "Episode",
    "FIXED_SHAPES",
    "FilterResult",
    "LoopTiming",
    "ObstacleSource",
    "Outcome",
    "PLAN_EXTRA_MARGIN",
    "PoseStream",
    "REACTION_TIME",
    "ReactiveController",
    "ReactiveError",
    "ReactiveOptions",
    "ReactiveResult",
    "RealClock",
    "SOFT_RANGE",
    "ScriptedSource",
    "SimClock",
    "SimulatedArm",
    "TICK_COLUMNS",
    "TickLog",
    "episode_clearance",
    "escape_candidates",
    "least_distance",
    "load_obstacle_log",
    "motion_end",
    "random_episode",
    "retreat_check",
    "Retreat",
    "RETREAT_TIME",
    "read_trailer",
    "recording_clearance",
    "run",
    "run_bridge",
    "safety_filter",
    "sidecar_paths",
    "simulate",
]
