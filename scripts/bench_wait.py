#!/usr/bin/env python3
"""What the caller of ``plan()`` waits, in CPU time of this process, on the benchmark queries.

For each query: ``plan()`` once, its CPU time (``time.process_time``: the load of other processes
on a shared machine moves it far less than wall time) and the planner's own wall time
(``time_s``). Meant for comparing two checkouts in the same session: run it from each in turn
(e.g. ``for r in 1 2; do for d in OLD NEW; do (cd $d && PYTHONPATH=$d python scripts/bench_wait.py
--out /tmp/wait-$(basename $d)-$r.json); done; done``) and compare the p50/p95 of the runs.
The first three queries are planned once before the timing (imports, compiled kernels).

Usage: python scripts/bench_wait.py [--quick] [--method auto] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the first 10 queries of each scene (default: all 210)")
    p.add_argument("--method", default="auto", help="planner (default auto)")
    p.add_argument("--out", metavar="FILE.json", help="write the per-query times as JSON")
    args = p.parse_args(argv)

    from alpha5_planner.planning import plan
    from alpha5_planner.queries import load_queries, load_scene
    from alpha5_planner.robot import load_robot

    robot = load_robot()
    queries = load_queries(quick=args.quick)
    scenes = {}
    for q in queries[:3]:
        plan(robot, scenes.setdefault(q.scene, load_scene(q.scene)), q.start, q.goal, method=args.method, seed=0)
    wait, own, ok = [], [], 0
    for q in queries:
        scene = scenes.setdefault(q.scene, load_scene(q.scene))
        t = time.process_time()
        r = plan(robot, scene, q.start, q.goal, method=args.method, seed=0)
        wait.append(time.process_time() - t)
        own.append(r.time_s)
        ok += r.success
    w, o = np.array(wait) * 1e3, np.array(own) * 1e3
    print(f"{args.method}: {ok}/{len(queries)} succeeded; caller waits (CPU) p50 {np.percentile(w, 50):.2f} ms, "
          f"p95 {np.percentile(w, 95):.2f} ms, mean {w.mean():.2f} ms; planner (wall) p50 {np.percentile(o, 50):.2f} ms")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"method": args.method, "queries": [q.id for q in queries], "wait_cpu_s": wait, "planner_s": own,
                       "success": ok}, f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
