"""The thesis's Wolfe step loop exactly as chapter 3.4 prints it (bounded so it terminates).

The thesis (section 3.4, eq. 3.14-3.15 and the pseudocode "Gradient descent algorithm w/Wolfe")
substitutes the torque vector ``tau = -grad U`` for the directional derivative and writes

    Armijo    (3.14):  U(alpha_k) <= U(alpha_{k-1}) + c1 * alpha_k * tau
    curvature (3.15):  tau_k >= c2 * tau_{k-1}

inside the loop::

    while alpha is unsuitable:
        q_new = q + alpha * tau / |tau|
        if NOT Armijo:        alpha = alpha / 2
        else if NOT curvature: alpha = alpha * 1.5

with ``c1 = 10e-4`` (printed; that is 1e-3, where Nocedal and Wright recommend 1e-4), ``c2 = 0.9``,
``alpha0 = 1``, and a cap of 100 cycles after which "the latest value" of alpha is returned.

Both right-hand sides are 4-vectors. Read literally (as MATLAB does: a comparison of a scalar with
a vector is a vector of booleans, and ``if``/``while`` on a vector is true only when *every*
element is true), the loop has three outcomes per cycle:

- every component of (3.14) holds and every component of (3.15) holds: alpha is "suitable", exit;
- every component of (3.14) fails: halve alpha;
- (3.14) holds everywhere and every component of (3.15) fails: grow alpha by 1.5;
- anything mixed (some components hold, some fail): neither branch fires, alpha is left as it
  is, the next cycle evaluates the same point, and the loop spins until the cycle cap.

What each inequality should have been (with ``p = tau / |tau|`` and ``phi(a) = U(q + a p)``):
Armijo ``U(q + a p) <= U(q) - c1 a |tau|`` (the directional derivative ``grad U . p = -|tau|`` is a
negative *scalar*; the printed form adds ``+ c1 a tau_j``, which for a positive component lets U
rise), and curvature ``grad U(q + a p) . p >= c2 grad U(q) . p``, i.e. ``tau_new . p <= c2 |tau|``
(the printed form compares the torque vectors component by component, and since ``grad U = -tau``
its inequality points the wrong way).

``vector`` selects how a vector inequality becomes one truth value: ``"all"`` (MATLAB's ``if``
on a vector, the default) or ``"any"``.

``write_back=False`` is a reading beyond the printed text: the loop's updates of alpha never reach
the step that is taken (alpha^i is used, a copy is halved or grown), so every step is alpha0 and
the loop spins to its cap whenever the first trial is "unsuitable". That is what the thesis's
figures 5.37 and 5.40 show (alpha constant at alpha0 for the whole run).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class PublishedStep:
    """One call of the as-published loop.

    Attributes:
        alpha: the step returned [rad] (the last value of alpha, suitable or not).
        cycles: loop cycles run (``max_cycles`` when the cap ended it).
        suitable: whether the loop exited because both printed conditions held.
        halvings, growths, idle: cycles in which alpha was halved / grown / left unchanged.
        armijo_correct, curvature_correct: the correct (scalar) Wolfe conditions at the step returned.
    """

    alpha: float
    cycles: int
    suitable: bool
    halvings: int
    growths: int
    idle: int
    armijo_correct: bool
    curvature_correct: bool


def printed_conditions(U0: float, tau0: np.ndarray, U1: float, tau1: np.ndarray, alpha: float, c1: float, c2: float):
    """The two printed inequalities (3.14), (3.15) as component-wise boolean vectors."""
    armijo = U1 <= U0 + c1 * alpha * np.asarray(tau0)
    curvature = np.asarray(tau1) >= c2 * np.asarray(tau0)
    return np.atleast_1d(armijo), np.atleast_1d(curvature)


def correct_conditions(U0: float, tau0: np.ndarray, U1: float, tau1: np.ndarray, alpha: float, c1: float, c2: float):
    """The (weak) Wolfe conditions along ``p = tau0/|tau0|``, as scalars (Nocedal and Wright 3.6)."""
    tau0 = np.asarray(tau0, dtype=float)
    p = tau0 / np.linalg.norm(tau0)
    dphi0 = -float(tau0 @ p)  # grad U . p
    dphi1 = -float(np.asarray(tau1) @ p)
    return U1 <= U0 + c1 * alpha * dphi0, dphi1 >= c2 * dphi0


def published_line_search(
    evaluate: Callable[[np.ndarray], tuple[float, np.ndarray]],
    q: np.ndarray,
    U0: float,
    grad0: np.ndarray,
    alpha: float = 1.0,
    c1: float = 10e-4,
    c2: float = 0.9,
    max_cycles: int = 100,
    vector: str = "all",
    step: Callable[[np.ndarray], np.ndarray] | None = None,
    write_back: bool = True,
) -> PublishedStep:
    """Run the printed loop from ``alpha`` at ``q`` (``evaluate(q) -> (U, grad U)``).

    ``step`` maps a trial configuration to the one evaluated (e.g. clipping to joint limits);
    identity by default.
    """
    if vector not in ("all", "any"):
        raise ValueError(f"vector must be 'all' or 'any', got {vector!r}")
    if max_cycles < 1:
        raise ValueError(f"max_cycles must be >= 1, got {max_cycles}")
    red = np.all if vector == "all" else np.any
    tau0 = -np.asarray(grad0, dtype=float)
    n = float(np.linalg.norm(tau0))
    if n == 0.0:
        return PublishedStep(0.0, 0, True, 0, 0, 0, True, True)
    p = tau0 / n
    halvings = growths = idle = 0
    suitable = False
    cycles = 0
    U1, tau1 = U0, tau0
    alpha_in = float(alpha)
    while cycles < max_cycles:
        cycles += 1
        qn = q + (alpha if write_back else alpha_in) * p
        if step is not None:
            qn = step(qn)
        U1, g1 = evaluate(qn)
        tau1 = -np.asarray(g1, dtype=float)
        arm, cur = printed_conditions(U0, tau0, U1, tau1, alpha, c1, c2)
        if red(arm) and red(cur):  # "while alpha is unsuitable": the exit test
            suitable = True
            break
        if red(~arm):  # "if NOT Armijo"
            alpha = alpha / 2
            halvings += 1
        elif red(~cur):  # "else if NOT curvature"
            alpha = alpha * 1.5
            growths += 1
        else:  # mixed components: no branch fires, alpha unchanged
            idle += 1
    if not write_back:
        alpha = alpha_in
    a_ok, c_ok = correct_conditions(U0, tau0, U1, tau1, alpha, c1, c2)
    return PublishedStep(float(alpha), cycles, suitable, halvings, growths, idle, bool(a_ok), bool(c_ok))
