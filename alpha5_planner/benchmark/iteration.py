"""The cost of one potential-field iteration, against the bare Pinocchio and Coal calls it needs.

One iteration = kinematics and Jacobians, distances of the pairs that can be inside a cutoff,
the field's value and gradient, and the normalised step (the thesis's constant-step descent).
The floor, measured in the same run on the same configurations, is the bare calls an iteration
needs without this project's pruning: ``computeJointJacobians`` + ``updateGeometryPlacements`` +
``computeDistances`` over every pair. A second floor counts only the pairs the iteration actually
computed (``floor_active``). Configurations come from real descents around three obstacles
(sphere, box, cylinder), replayed in order so that pair pruning sees the travel it would see.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin

from ..robot import Robot, load_robot
from ..scene import Obstacle, Scene


def three_obstacle_scene() -> Scene:
    return Scene(
        [
            Obstacle.sphere("fish", (0.22, -0.05, 0.25), 0.04),
            Obstacle.box("crate", (0.05, 0.25, 0.12), (0.08, 0.08, 0.08)),
            Obstacle.cylinder("pipe", (-0.05, -0.25, 0.15), 0.02, 0.3),
        ],
        name="three-obstacles",
    )


def _trajectory_configurations(robot: Robot, scene: Scene, rng, queries: int) -> list[np.ndarray]:
    from ..collision.model import CollisionModel
    from ..planning.core import plan

    cm = CollisionModel(robot, scene)
    runs = []
    while len(runs) < queries:
        a, b = robot.random_q(rng, 2)
        if cm.in_collision(a, 0.005) or cm.in_collision(b, 0.005):
            continue
        r = plan(robot, scene, a, b, method="pf", seed=0)
        if len(r.path) > 10:
            runs.append(r.path)
    return runs


def benchmark_iteration(robot: Robot | None = None, *, queries: int = 8, repeats: int = 5, seed: int = 0) -> dict:
    """Median cost of one pf iteration and of the floor [us], measured side by side.

    Returns ``pf_iteration_us_p50``, ``floor_iteration_us_p50`` (all pairs),
    ``floor_active_us_p50`` (only the pairs the iteration computed), ``pairs``,
    ``computed_pairs_mean``, ``active_pairs_mean``, ``ratio_to_floor`` and ``iterations``.
    """
    from ..planners.pf import PFOptions
    from ..fields.potential import pf_field

    robot = robot or load_robot()
    scene = three_obstacle_scene()
    rng = np.random.default_rng(seed)
    runs = _trajectory_configurations(robot, scene, rng, queries)
    o = PFOptions()
    it_times, floor_times, active_times = [], [], []
    computed, active = [], []
    for path in runs:
        goal = path[-1]
        field = pf_field(robot, scene, goal, o)
        cm = field.collision
        model, data, gm, gd = cm.model, cm.model.createData(), cm.geom_model, pin.GeometryData(cm.geom_model)
        q_min, q_max = robot.q_min, robot.q_max
        for _ in range(repeats):
            field.state._q_bound = None  # each repeat starts cold, as a descent does
            for q in path:
                t0 = time.perf_counter_ns()
                U, g = field.evaluate(q)
                n = math.sqrt(float(g @ g))
                q_next = np.minimum(np.maximum(q - (0.01 / n) * g, q_min), q_max) if n > 0 else q
                t1 = time.perf_counter_ns()
                it_times.append(t1 - t0)
                computed.append(field.state.computed)
                active.append(len(field.state.active))
                ks = field.state.active.tolist()
                t2 = time.perf_counter_ns()
                pin.computeJointJacobians(model, data, q)
                pin.updateGeometryPlacements(model, data, gm, gd)
                pin.computeDistances(gm, gd)
                t3 = time.perf_counter_ns()
                floor_times.append(t3 - t2)
                t4 = time.perf_counter_ns()
                pin.computeJointJacobians(model, data, q)
                pin.updateGeometryPlacements(model, data, gm, gd)
                for k in ks:
                    pin.computeDistance(gm, gd, k)
                t5 = time.perf_counter_ns()
                active_times.append(t5 - t4)
                del q_next
    p50 = lambda x: float(np.median(x)) / 1000.0  # noqa: E731
    out = {
        "pf_iteration_us_p50": p50(it_times),
        "floor_iteration_us_p50": p50(floor_times),
        "floor_active_us_p50": p50(active_times),
        "pf_iteration_us_p95": float(np.percentile(it_times, 95)) / 1000.0,
        "pairs": len(field.collision.pairs),
        "computed_pairs_mean": float(np.mean(computed)),
        "active_pairs_mean": float(np.mean(active)),
        "iterations": len(it_times),
    }
    out["ratio_to_floor"] = out["pf_iteration_us_p50"] / out["floor_iteration_us_p50"]
    return out
