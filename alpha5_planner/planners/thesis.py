"""The thesis's planner, reproduced faithfully (chapters 2.3 and 3 of the thesis).

Model: control points at the origins of DH frames 1-4, links as segments between those origins,
point obstacles, the floating repelled point, all gains 1, ``d0 = 0.08 m``. Search: normalised
gradient descent with constant ``alpha = 0.01 rad``, success at ``|q - q_goal| < 2 deg``, 1000
iterations (3000 with obstacles). The faithful runs go to the iteration cap, as the thesis's did;
a run that ends stuck reports ``local minimum`` (the iteration at which this project's progress
monitor first saw it stuck is in ``extras["first_minimum"]``).

- ``thesis``: the baseline.
- ``thesis-walk``: the random walk of s = 4 steps of +-q_v per joint when U has risen three times
  (ignores obstacles, as the thesis's did).
- ``thesis-wolfe``: step sizes from a line search that satisfies the strong Wolfe conditions,
  done correctly (Nocedal and Wright, algorithms 3.5-3.6), from alpha0 = 1.
- ``thesis-wolfe-as-published``: the step loop of the thesis's section 3.4 as printed (halve /
  x1.5 on its inequalities 3.14-3.15, c1 = 10e-4 as printed, a 100-cycle cap), see
  :mod:`alpha5_planner.search.published`.

Joint limits (``ThesisOptions.limits``): ``"clip"`` (default) clips every step to the joint
limits, so no path leaves them; ``"none"`` is what the thesis did (it never checked them): the
descent runs unconstrained and a path may leave the arm's travel (``plan`` then reports a
success outside the limits as ``invalid path``; the real arm would refuse such setpoints).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..collision.model import CollisionModel
from ..fields.potential import thesis_field
from ..params import LINK_RADIUS
from ..planning.core import PlanResult, Problem, Verification, resolve_options
from ..search.descent import DescentSettings, descend
from ._descent import descent_result


@dataclass(frozen=True)
class ThesisOptions:
    """Options of the thesis presets (defaults are the thesis's values).

    Attributes:
        gains: gamma_i of the control points at DH origins 1..4 [U]/[m^2].
        d: switch from quadratic to conic attraction [m]. The thesis does not state it; 1 m (beyond
            any control point's travel, so the field is quadratic throughout) reproduces its step
            counts: 212 steps for the free path (thesis 215), 671 around the moved obstacle (681).
        delta: repulsive gain [U m^2].
        d0: repulsive cutoff [m].
        alpha: constant step [rad].
        max_iterations: None = 1000, or 3000 when the scene has obstacles.
        walk_step: q_v of the random walk [rad] (thesis-walk), s = walk_steps steps.
        alpha0: first Wolfe trial step [rad] (thesis-wolfe); c1, c2: the Wolfe constants (c1 None:
            1e-4 for thesis-wolfe, the printed 10e-4 = 1e-3 for thesis-wolfe-as-published).
        tolerance: success threshold on |q - q_goal| [rad].
        limits: "clip" (every step clipped to the joint limits) or "none" (the thesis: unchecked).
        published_cycles: cycle cap of the as-published Wolfe loop (thesis-wolfe-as-published).
        published_vector: "all" (MATLAB's if on a vector, default) or "any": how that loop turns its
            vector inequalities into one truth value.
        published_write_back: False = the loop's alpha updates never reach the step taken (a
            reading beyond the printed text that gives the thesis's figures 5.37/5.40 exactly).
    """

    gains: tuple = (1.0, 1.0, 1.0, 1.0)
    d: float = 1.0
    delta: float = 1.0
    d0: float = 0.08
    alpha: float = 0.01
    max_iterations: int | None = None
    walk_step: float = float(np.radians(1.0))
    walk_steps: int = 4
    alpha0: float = 1.0
    c1: float | None = None
    c2: float = 0.9
    tolerance: float = float(np.radians(2.0))
    limits: str = "clip"
    published_cycles: int = 100
    published_vector: str = "all"
    published_write_back: bool = True

    def __post_init__(self):
        if self.limits not in ("clip", "none"):
            raise ValueError(f"limits must be 'clip' or 'none' (the thesis's own setting), got {self.limits!r}")
        if self.published_vector not in ("all", "any"):
            raise ValueError(f"published_vector must be 'all' or 'any', got {self.published_vector!r}")
        if self.published_cycles < 1:
            raise ValueError(f"published_cycles must be >= 1, got {self.published_cycles}")
        if len(self.gains) != 4 or any(not np.isfinite(g) or g < 0 for g in self.gains):
            raise ValueError(f"gains must be 4 non-negative numbers (DH origins 1..4), got {self.gains!r}")
        if not (self.alpha > 0 and self.d > 0 and self.d0 > 0 and self.delta >= 0):
            raise ValueError("alpha, d and d0 must be > 0 and delta >= 0")


def _run(problem: Problem, options, rng, variant: str) -> PlanResult:
    o = resolve_options(ThesisOptions, options)
    field = thesis_field(problem.robot, problem.scene, problem.q_goal, o.gains, o.d, o.delta, o.d0)
    max_it = o.max_iterations or (3000 if len(problem.scene) else 1000)
    settings = DescentSettings(
        step_rule={"wolfe": "wolfe", "published": "wolfe-published"}.get(variant, "constant"),
        alpha=o.alpha,
        alpha0=o.alpha0,
        c1=o.c1 if o.c1 is not None else (10e-4 if variant == "published" else 1e-4),
        c2=o.c2,
        max_iterations=max_it,
        tolerance=o.tolerance,
        limits=o.limits,
        published_cycles=o.published_cycles,
        published_vector=o.published_vector,
        published_write_back=o.published_write_back,
        walk_step=o.walk_step if variant == "walk" else None,
        walk_steps=o.walk_steps,
        walk_trigger="rises",
    )
    out = descend(field, problem.q_start, problem.q_goal, problem.robot.q_min, problem.robot.q_max, settings, rng)
    return descent_result(
        out, problem.q_goal, "thesis", max_it,
        # the thesis's own world model (segments and points) is what its paths are checked on,
        # with its links' 20 mm tube radius as the margin (a zero-radius segment never touches)
        verification=Verification.own_model(
            CollisionModel(problem.robot, problem.scene, self_collision=False, arm_geometry=field.collision.geom_model_arm),
            LINK_RADIUS, "the thesis's world model: segments between DH origins 1-4 and point obstacles, its links' tube radius as margin"),
        limits=o.limits,
        **({"cycles": out.cycles} if out.cycles is not None else {}),
    )


def plan_thesis(problem: Problem, options, rng) -> PlanResult:
    return _run(problem, options, rng, "baseline")


def plan_thesis_walk(problem: Problem, options, rng) -> PlanResult:
    return _run(problem, options, rng, "walk")


def plan_thesis_wolfe(problem: Problem, options, rng) -> PlanResult:
    return _run(problem, options, rng, "wolfe")


def plan_thesis_wolfe_as_published(problem: Problem, options, rng) -> PlanResult:
    return _run(problem, options, rng, "published")
