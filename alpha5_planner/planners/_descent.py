"""The one place a descent's outcome becomes a :class:`PlanResult` (shared by thesis and pf)."""

from __future__ import annotations

import numpy as np

from ..planning.core import PlanResult, Status, Verification
from ..search.descent import DescentOutcome

STATUS = {
    "success": Status.SUCCESS,
    "local minimum": Status.LOCAL_MINIMUM,
    "iteration limit": Status.ITERATION_LIMIT,
    "blocked": Status.LOCAL_MINIMUM,  # no step could be certified collision-free: stuck against an obstacle
}


def descent_result(out: DescentOutcome, q_goal: np.ndarray, method: str, max_iterations: int, *,
                   verification: Verification = Verification(), **extras) -> PlanResult:
    status = STATUS[out.status]
    err = np.degrees(np.linalg.norm(out.path[-1] - q_goal))
    msg = {
        Status.SUCCESS: f"reached the goal in {out.iterations} steps",
        Status.LOCAL_MINIMUM: f"stuck in a local minimum {err:.1f} deg from the goal after {out.iterations} steps"
        + (f" (first stuck at step {out.first_minimum})" if out.first_minimum and out.first_minimum < out.iterations else ""),
        Status.ITERATION_LIMIT: f"iteration limit ({max_iterations}) reached {err:.1f} deg from the goal",
    }[status]
    return PlanResult(
        status=status,
        path=out.path,
        iterations=out.iterations,
        time_s=out.time_s,
        method=method,
        potential=out.potential,
        message=msg,
        timings={"descent": out.time_s},
        verification=verification,
        extras={
            "alphas": out.alphas,
            "first_minimum": out.first_minimum,
            "walks": out.walks,
            "wolfe_converged": out.wolfe_converged,
            "evaluations": out.evaluations,
            **extras,
        },
    )
