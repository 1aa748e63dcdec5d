"""Normalised gradient descent on a potential field, as in the thesis (section 2.3.1.4)::

    q_{k+1} = q_k + alpha_k tau_k / |tau_k|,     tau = -grad U

with a constant ``alpha`` (the thesis's baseline), ``alpha_k`` from a strong-Wolfe line search, or
from the thesis's Wolfe loop as printed (:mod:`.published`); optional random walks when a detector
says the descent is stuck; joint limits clipped, the direction projected onto the feasible box,
or (``limits="none"``, the thesis's own setting) not looked at; optional certification that every
step's segment is collision-free.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..collision import deadline as overall
from ..collision.model import CollisionModel
from ..fields.potential import PotentialField
from .linesearch import wolfe_line_search
from .minima import ProgressMonitor, RiseCounter
from .published import published_line_search
from .walk import random_walk


@dataclass(frozen=True)
class DescentSettings:
    """How the descent steps. Units: radians in joint space."""

    step_rule: str = "constant"  # "constant" | "wolfe" | "wolfe-published" (the thesis's loop as printed)
    alpha: float = 0.01  # [rad] constant step
    alpha0: float = 1.0  # [rad] first trial step of the line search
    alpha_max: float = np.inf  # [rad] largest step of the line search
    c1: float = 1e-4
    c2: float = 0.9
    max_iterations: int = 1000
    tolerance: float = float(np.radians(2.0))  # [rad] success when |q - q_goal| < tolerance
    limits: str = "clip"  # "clip" | "project" (the direction is projected on the box) | "none" (the thesis: unchecked)
    published_cycles: int = 100  # cycle cap of the as-published Wolfe loop (the thesis's 100)
    published_vector: str = "all"  # how the as-published loop reduces a vector inequality ("all" | "any")
    published_write_back: bool = True  # False: the loop's alpha updates never reach the step (see search.published)
    walk_step: float | None = None  # [rad] q_v of the thesis's random walk (None: no walk)
    walk_steps: int = 4  # s
    walk_trigger: str = "rises"  # "rises" (the thesis's U rose 3 times) | "progress"
    stop_on_minimum: bool = False  # stop (status local minimum) when the progress monitor fires
    certify_segments: bool = False  # check each step's segment against the collision model
    finish_at_goal: bool = False  # once within tolerance, step exactly onto the goal if free
    progress_window: int = 40
    progress_min_travel: float = 0.02  # [rad]
    # every this many iterations, if the straight segment to the goal keeps ``goal_check_margin``
    # [m] (the segment checker's certified check), step onto the goal along it (0: never)
    goal_check_every: int = 0
    goal_check_margin: float = 0.003
    # stuck also when the closest approach to the goal [rad] has improved by no more than
    # ``approach_min`` over the last ``approach_window`` iterations (0: never; a descent that slides
    # along an obstacle keeps lowering U long after it stopped getting nearer the goal)
    approach_window: int = 0
    approach_min: float = 0.03


@dataclass
class DescentOutcome:
    path: np.ndarray
    potential: np.ndarray
    alphas: np.ndarray
    status: str  # "success" | "local minimum" | "iteration limit" | "blocked"
    iterations: int
    first_minimum: int | None  # iteration at which the progress monitor first fired
    walks: list = field(default_factory=list)  # iterations at which a walk was taken
    wolfe_converged: int = 0
    evaluations: int = 0
    time_s: float = 0.0
    cycles: np.ndarray | None = None  # as-published Wolfe loop: cycles per iteration


def _max_step_in_box(q, p, lo, hi) -> float:
    """The longest step ``t >= 0`` along ``p`` from ``q`` that stays inside ``[lo, hi]``."""
    t = math.inf
    for qi, pi, li, hi_ in zip(q.tolist(), p.tolist(), lo.tolist(), hi.tolist()):
        if pi > 0.0:
            t = min(t, (hi_ - qi) / pi)
        elif pi < 0.0:
            t = min(t, (li - qi) / pi)
    return max(0.0, t)


def descend(
    field: PotentialField,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    settings: DescentSettings,
    rng: np.random.Generator,
    segment_checker: CollisionModel | None = None,
) -> DescentOutcome:
    t0 = time.perf_counter()
    s = settings
    if s.limits not in ("clip", "project", "none"):
        raise ValueError(f"limits must be 'clip', 'project' or 'none', got {s.limits!r}")
    if s.limits == "none":  # the thesis never looked at the joint limits
        q_min = np.full(len(q_start), -np.inf)
        q_max = np.full(len(q_start), np.inf)
    q = np.array(q_start, dtype=float)
    U, g = field.evaluate(q)
    path, pot, alphas = [q.copy()], [U], []
    monitor = ProgressMonitor(window=s.progress_window, min_travel=s.progress_min_travel)
    rises = RiseCounter(3)
    first_minimum = None
    walks: list[int] = []
    wolfe_ok = 0
    cycles: list[int] = []
    status = "iteration limit"
    it = 0
    bounds = field.pair_bounds()
    closest = [math.inf]  # the closest approach to the goal after each iteration [rad]
    for it in range(1, s.max_iterations + 1):
        overall.check()  # plan()'s one time limit
        e = q - q_goal
        gap = math.sqrt(float(e @ e))
        if gap < s.tolerance:
            status = "success"
            it -= 1
            break
        if s.approach_window:
            closest.append(min(closest[-1], gap))
            if len(closest) > s.approach_window + 1 and closest[-1 - s.approach_window] - closest[-1] <= s.approach_min:
                status = "local minimum"  # no nearer the goal for a window: sliding, not descending
                first_minimum = first_minimum or it
                it -= 1
                break
        d = -g
        if s.limits == "project" or s.step_rule == "wolfe":  # a line search needs a feasible direction
            d = np.where(((q <= q_min + 1e-12) & (d < 0)) | ((q >= q_max - 1e-12) & (d > 0)), 0.0, d)
        norm = math.sqrt(float(d @ d))
        if norm == 0.0:
            status = "local minimum"
            first_minimum = first_minimum or it
            break
        p = d / norm
        if s.step_rule == "constant":
            a = s.alpha
            q_new = np.minimum(np.maximum(q + a * p, q_min), q_max)
            U_new, g_new = field.evaluate(q_new)
        elif s.step_rule == "wolfe-published":
            a0 = s.alpha0  # "said loop will initialize with an initial value for alpha0" (3.4)
            clip = (lambda x: np.minimum(np.maximum(x, q_min), q_max))
            ls = published_line_search(field.evaluate, q, U, g, alpha=a0, c1=s.c1, c2=s.c2,
                                       max_cycles=s.published_cycles, vector=s.published_vector, step=clip,
                                       write_back=s.published_write_back)
            cycles.append(ls.cycles)
            wolfe_ok += ls.suitable
            a = ls.alpha
            q_new = clip(q + a * p)
            U_new, g_new = field.evaluate(q_new)
        else:
            a_cap = min(s.alpha_max, _max_step_in_box(q, p, q_min, q_max))
            if a_cap <= 1e-12:
                status = "local minimum"
                first_minimum = first_minimum or it
                break

            last: list = [None]  # the line search's last evaluation: (a, U, grad), the field's state is there

            def phi(a, q=q, p=p, last=last):
                u, gr = field.evaluate(np.minimum(np.maximum(q + a * p, q_min), q_max))
                last[0] = (a, u, gr)
                return u, float(gr @ p)

            ls = wolfe_line_search(phi, U, float(g @ p), alpha0=min(s.alpha0, a_cap), alpha_max=a_cap, c1=s.c1, c2=s.c2)
            wolfe_ok += ls.converged
            a = ls.alpha
            if a <= 0.0:
                status = "local minimum"
                first_minimum = first_minimum or it
                break
            q_new = np.minimum(np.maximum(q + a * p, q_min), q_max)
            if last[0] is not None and last[0][0] == a:  # usually the accepted step was evaluated last: reuse it
                U_new, g_new = last[0][1], last[0][2]
            else:
                U_new, g_new = field.evaluate(q_new)
        if segment_checker is not None and s.certify_segments:
            new_bounds = field.pair_bounds()
            if not field.state.segment_certified(bounds, q, new_bounds, q_new):
                # not certified by the distance bounds: check densely, shrink the step if needed
                for _ in range(6):
                    if segment_checker.check_path(np.array([q, q_new])).ok:
                        break
                    a *= 0.5
                    q_new = np.minimum(np.maximum(q + a * p, q_min), q_max)
                else:
                    status = "blocked"
                    break
                U_new, g_new = field.evaluate(q_new)
                new_bounds = field.pair_bounds()
            bounds = new_bounds
        q, U, g = q_new, U_new, g_new
        path.append(q.copy())
        pot.append(U)
        alphas.append(a)
        if (s.goal_check_every and segment_checker is not None and it % s.goal_check_every == 0
                and segment_checker.check_path(np.array([q, q_goal]), margin=s.goal_check_margin).ok):
            # the goal is in certified straight sight: the rest of the descent would only curve towards it
            gap = float(np.linalg.norm(q_goal - q))
            q = np.array(q_goal, dtype=float)
            U, g = field.evaluate(q)
            path.append(q.copy())
            pot.append(U)
            alphas.append(gap)
            status = "success"
            break
        stuck = monitor.update(U, q)
        if stuck and first_minimum is None:
            first_minimum = it
        if s.walk_step is not None:
            fire = rises.update(U) if s.walk_trigger == "rises" else stuck
            if fire:
                finite = s.limits != "none"
                for qw in random_walk(q, s.walk_step, s.walk_steps, rng, q_min if finite else None, q_max if finite else None):
                    path.append(qw)
                    U, g = field.evaluate(qw)
                    pot.append(U)
                    alphas.append(float(np.linalg.norm(qw - path[-2])))
                q = path[-1].copy()
                walks.append(it)
                rises.reset()
                monitor.reset()
                bounds = field.pair_bounds()
        elif stuck and s.stop_on_minimum:
            status = "local minimum"
            break
    else:
        if np.linalg.norm(q - q_goal) < s.tolerance:
            status = "success"
        elif first_minimum is not None:
            status = "local minimum"
    if status == "success" and s.finish_at_goal and np.any(q != q_goal):
        if segment_checker is None or segment_checker.check_path(np.array([q, q_goal])).ok:
            path.append(np.array(q_goal, dtype=float))
            pot.append(field.value(q_goal))
            alphas.append(float(np.linalg.norm(q_goal - q)))
    return DescentOutcome(
        path=np.array(path),
        potential=np.array(pot),
        alphas=np.array(alphas),
        status=status,
        iterations=it,
        first_minimum=first_minimum,
        walks=walks,
        wolfe_converged=wolfe_ok,
        evaluations=field.evaluations,
        time_s=time.perf_counter() - t0,
        cycles=np.array(cycles, dtype=int) if cycles else None,
    )
