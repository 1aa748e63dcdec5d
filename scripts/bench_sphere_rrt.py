#!/usr/bin/env python3
"""``sphere-rrt`` against ``auto`` and roboplan on the benchmark queries, interleaved per query.

For each query every method's ``plan()`` once (seed 0), in turn: success (with ``plan()``'s
independent Coal check), the caller's wait in CPU time (``time.process_time``), the planner's own
wall time, the path's length [rad] and smoothness (bending energy, ``planners.smoothing.smoothness``).
The first three queries are planned once per method before the timing (imports, compiled kernels).
Prints p50 / p95 per method and the paired length / smoothness ratios against ``auto``.

Usage: python scripts/bench_sphere_rrt.py [--quick] [--methods sphere-rrt,auto,roboplan] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the first 10 queries of each scene (default: all 210)")
    p.add_argument("--methods", default="sphere-rrt,auto,roboplan", help="comma-separated planners (default sphere-rrt,auto,roboplan)")
    p.add_argument("--out", metavar="FILE.json", help="write the per-query numbers as JSON")
    args = p.parse_args(argv)

    from alpha5_planner.planners.smoothing import smoothness
    from alpha5_planner.planning import plan
    from alpha5_planner.queries import load_queries, load_scene
    from alpha5_planner.robot import load_robot

    robot = load_robot()
    methods = args.methods.split(",")
    queries = load_queries(quick=args.quick)
    scenes = {}
    for m in methods:
        for q in queries[:3]:
            plan(robot, scenes.setdefault(q.scene, load_scene(q.scene)), q.start, q.goal, method=m, seed=0)
    rows = {m: [] for m in methods}
    for q in queries:
        scene = scenes.setdefault(q.scene, load_scene(q.scene))
        for m in methods:
            t = time.process_time()
            r = plan(robot, scene, q.start, q.goal, method=m, seed=0)
            wait = time.process_time() - t
            ok = bool(r.success and r.extras.get("path_check_ok", False))
            rows[m].append({"query": q.id, "success": ok, "wait_cpu_s": wait, "planner_s": r.time_s,
                            "length": float(np.linalg.norm(np.diff(r.path, axis=0), axis=1).sum()) if ok else None,
                            "smoothness": smoothness(r.path) if ok else None, "message": r.message})
    for m in methods:
        w = np.array([x["wait_cpu_s"] for x in rows[m]]) * 1e3
        o = np.array([x["planner_s"] for x in rows[m]]) * 1e3
        okr = [x for x in rows[m] if x["success"]]
        L = [x["length"] for x in okr]
        sm = [x["smoothness"] for x in okr]
        print(f"{m}: {len(okr)}/{len(queries)} succeeded (checked); caller waits (CPU) p50 {np.percentile(w, 50):.2f} / p95 "
              f"{np.percentile(w, 95):.2f} ms; planner (wall) p50 {np.percentile(o, 50):.2f} / p95 {np.percentile(o, 95):.2f} ms; "
              f"length p50 {np.median(L):.2f} rad, smoothness p50 {np.median(sm):.2f} /rad")
    if "auto" in rows:
        for m in methods:
            if m == "auto":
                continue
            both = [(a, b) for a, b in zip(rows[m], rows["auto"]) if a["success"] and b["success"]]
            lr = [a["length"] / b["length"] for a, b in both if b["length"] > 0]
            longer = sum(a["length"] > b["length"] + 1e-9 for a, b in both)
            rougher = sum(a["smoothness"] > b["smoothness"] + 1e-9 for a, b in both)
            print(f"  {m} / auto, paired over {len(both)}: length ratio p50 {np.median(lr):.3f}, max {max(lr):.3f}; "
                  f"longer on {longer}, less smooth on {rougher}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
