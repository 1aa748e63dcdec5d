"""How long plan() takes among 300 small spheres near the arm under a time limit (issue 29).

    PYTHONPATH=. python scripts/bench_time_limit.py --limit 3 [--profile]

Prints the status and the seconds the call took (the kernels warmed first, as plan() does before
its clock, outside the timing). Measured on the shared 2-core machine: a 3 s limit returned after
5.0 s before roboplan was imported before the clock (its first import, 4.5 s, ran inside the
limit); after: 3.06-3.27 s ('time limit'), a 1 s limit 1.02 s; with 10 s the plan succeeded in 4.3 s.
The outcome within a limit varies with the machine's load (a 3 s run also succeeded once).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numpy as np

from alpha5_planner.collision import CollisionModel
from alpha5_planner.planning import plan
from alpha5_planner.robot import load_robot
from alpha5_planner.scene import Obstacle, Scene

Q0, Q1 = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([150.0, 150.0, 60.0, 40.0])


def dense_scene(robot, n: int = 300) -> Scene:
    """``n`` spheres of 8 mm in reach, none within 1 cm of the arm at the start or the goal."""
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.45, -0.45, -0.15], [0.45, 0.45, 0.45], (4 * n, 3))
    cand = Scene([Obstacle.sphere(f"s{i}", p, 0.008) for i, p in enumerate(pts)])
    cm = CollisionModel(robot, cand, self_collision=False)
    ok = np.ones(len(pts), bool)
    for q in (Q0, Q1):
        D = cm.distances(q)
        for d, p in zip(D.distance, D.pairs):
            if d < 0.01:
                ok[int(p.other_name[1:])] = False
    return Scene([Obstacle.sphere(f"s{i}", pts[i], 0.008) for i in np.flatnonzero(ok)[:n]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--limit", type=float, default=3.0, help="plan()'s time limit [s] (default 3)")
    ap.add_argument("--profile", action="store_true", help="print cProfile's 30 costliest calls")
    args = ap.parse_args()
    robot = load_robot()
    scene = dense_scene(robot)
    from alpha5_planner.planners.auto import import_roboplan
    from alpha5_planner.planning.core import warm_up_kernels

    warm = warm_up_kernels() + import_roboplan()  # what plan() does before its clock, here outside the timing
    prof = cProfile.Profile() if args.profile else None
    if prof:
        prof.enable()
    t = time.perf_counter()
    res = plan(robot, scene, Q0, Q1, seed=0, time_limit=args.limit)
    took = time.perf_counter() - t
    if prof:
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(30)
    print(f"{len(scene)} spheres, limit {args.limit:g} s: status {res.status.value!r} after {took:.2f} s "
          f"(plan's own clock {res.time_s:.2f} s; warm-up and roboplan's import before it {warm:.2f} s)")


if __name__ == "__main__":
    main()
