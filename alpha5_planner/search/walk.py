"""The thesis's random walk (section 2.3.1.6, eq. 2.30): ``s`` steps of +-q_v on every joint.

Faithful to the thesis it ignores obstacles; the configurations stay inside the joint limits
(clipped), which the thesis did not check either.
"""

from __future__ import annotations

import numpy as np


def random_walk(q, step: float, steps: int, rng: np.random.Generator, q_min=None, q_max=None) -> np.ndarray:
    """``steps`` configurations, each the previous plus +-``step`` [rad] on every joint (p = 1/2)."""
    q = np.array(q, dtype=float)
    out = np.empty((steps, q.size))
    for i in range(steps):
        q = q + step * rng.choice((-1.0, 1.0), size=q.size)
        if q_min is not None:
            q = np.clip(q, q_min, q_max)
        out[i] = q
    return out
