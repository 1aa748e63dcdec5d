"""``pf``: the thesis's method with its defects removed, on the real link geometry.

What changes against the thesis (and why):

- **Every joint observable, no free-space minima.** The attraction is in joint space,
  ``U = quadratic-conic(|W (q - q_goal)|)``: it pulls every joint, the wrist included (the wrist
  moves no DH origin, so origin attraction cannot drive it), and it is convex, so free space has no
  local minimum. The thesis's 180-degree base error is the other inverse-kinematics branch: origin
  attraction cannot tell ``(theta0, theta1, theta2)`` from its over-arm twin
  ``(theta0 + pi, ...)`` except through frame 1's 20 mm offset, and the descent settles in
  whichever twin's base angle is nearer the start. Workspace attraction of control points is still
  available (``point_gains``), off by default.
- **Real geometry.** Repulsion acts between Coal's nearest points of the real link shapes
  (capsules of radius 20 mm and the jaw boxes) and every obstacle type, and between non-adjacent
  links (self), with gains scaled so that attraction and repulsion balance at about half the
  cutoff instead of repulsion dominating by four orders of magnitude.
- **Steps.** The step comes from a strong-Wolfe line search along the normalised direction, capped
  at ``alpha_max`` so that consecutive configurations stay close; each step's segment is certified
  collision-free (clearance bound, else a dense check).
- **Limits.** The direction is projected on the joint-limit box: no path leaves the limits.
- **Stuck is a status.** A progress monitor (no new best U and no travel over a window) stops the
  descent with ``local minimum``; ``auto`` then escapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fields.potential import pf_field
from ..planning.core import PlanResult, Problem, resolve_options
from ..search.descent import DescentSettings, descend
from ._descent import descent_result


@dataclass(frozen=True)
class PFOptions:
    """Options of the ``pf`` planner. Units in brackets; U is the (unitless) potential.

    Attributes:
        joint_gain: attraction gain in the quadratic region [U / rad^2].
        joint_weights: per-joint weights W of the joint-space error [-] (base, shoulder, elbow, wrist).
        joint_d: quadratic-to-conic switch of the joint attraction [rad].
        point_frames, point_gains: optional workspace attraction of frames [U / m^2]; 0 = off.
        point_d: quadratic-to-conic switch of the workspace attraction [m].
        delta: arm-obstacle repulsive gain [U m^2]; d0: its cutoff [m].
        delta_self: link-link repulsive gain [U m^2]; d0_self: its cutoff [m] (> 0).
        alpha_max: largest step [rad]; alpha0: first trial step of the line search [rad].
        max_iterations: descent iterations.
        tolerance: success when |q - q_goal| < tolerance [rad] (the thesis's 2 deg).
        progress_window: iterations without progress before the descent is declared stuck.
        progress_min_travel: travel over the window below which it is stuck [rad].
        goal_check_every: every this many iterations, check the straight segment to the goal
            (certified, with ``goal_check_margin`` [m]) and, if it is clear, step onto the goal
            along it (0: never, the thesis's descent; ``auto`` checks every 10).
        approach_window, approach_min: the descent is also stuck when its closest approach to the
            goal has improved by no more than ``approach_min`` [rad] over the last
            ``approach_window`` iterations (0: never; ``auto`` uses 20 and 0.03 rad: a descent
            sliding along an obstacle lowers U long after it stopped getting nearer the goal).
    """

    joint_gain: float = 1.0
    joint_weights: tuple = (1.0, 1.0, 1.0, 1.0)
    joint_d: float = 0.5
    point_frames: tuple = ("dh2", "ee", "jaw_tip")
    point_gains: tuple = (0.0, 0.0, 0.0)
    point_d: float = 0.1
    delta: float = 1e-4
    d0: float = 0.05
    delta_self: float = 1e-6
    d0_self: float = 0.01
    alpha_max: float = 0.05
    alpha0: float = 0.05
    c1: float = 1e-4
    c2: float = 0.9
    max_iterations: int = 2000
    tolerance: float = float(np.radians(2.0))
    progress_window: int = 30
    progress_min_travel: float = 0.03
    goal_check_every: int = 0
    goal_check_margin: float = 0.003
    approach_window: int = 0
    approach_min: float = 0.03

    def __post_init__(self):
        checks = {
            "joint_gain": self.joint_gain > 0,
            "joint_d": self.joint_d > 0,
            "delta": self.delta >= 0,
            "d0": self.d0 > 0,
            "delta_self": self.delta_self >= 0,
            "d0_self": self.d0_self > 0,
            "alpha_max": self.alpha_max > 0,
            "alpha0": self.alpha0 > 0,
            "max_iterations": self.max_iterations > 0,
            "tolerance": self.tolerance > 0,
            "goal_check_every": isinstance(self.goal_check_every, int) and self.goal_check_every >= 0,
            "goal_check_margin": self.goal_check_margin >= 0,
            "approach_window": isinstance(self.approach_window, int) and self.approach_window >= 0,
            "approach_min": self.approach_min >= 0,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"PFOptions: {bad[0]} = {getattr(self, bad[0])!r} is out of range (see the PFOptions docstring)")
        if len(self.joint_weights) != 4 or min(self.joint_weights) <= 0:
            raise ValueError(f"PFOptions: joint_weights must be 4 positive numbers, got {self.joint_weights!r}")
        if len(self.point_gains) != len(self.point_frames):
            raise ValueError("PFOptions: point_gains needs one gain per frame in point_frames")


def descent_settings(o: PFOptions) -> DescentSettings:
    return DescentSettings(
        step_rule="wolfe",
        alpha0=o.alpha0,
        alpha_max=o.alpha_max,
        c1=o.c1,
        c2=o.c2,
        max_iterations=o.max_iterations,
        tolerance=o.tolerance,
        limits="project",
        stop_on_minimum=True,
        certify_segments=True,
        finish_at_goal=True,
        progress_window=o.progress_window,
        progress_min_travel=o.progress_min_travel,
        goal_check_every=o.goal_check_every,
        goal_check_margin=o.goal_check_margin,
        approach_window=o.approach_window,
        approach_min=o.approach_min,
    )


def run_pf(problem: Problem, o: PFOptions, rng, q_start=None):
    """The descent itself (``auto`` calls it from intermediate configurations)."""
    # a planning query: static scene; plan()'s own model is reused when it is the one the field needs
    field = pf_field(problem.robot, problem.scene, problem.q_goal, o, cull=True, collision=problem.collision)
    q0 = problem.q_start if q_start is None else q_start
    out = descend(field, q0, problem.q_goal, problem.robot.q_min, problem.robot.q_max, descent_settings(o), rng,
                  segment_checker=field.collision)
    return field, out


def plan_pf(problem: Problem, options, rng) -> PlanResult:
    o = resolve_options(PFOptions, options)
    _, out = run_pf(problem, o, rng)
    return descent_result(out, problem.q_goal, "pf", o.max_iterations)
