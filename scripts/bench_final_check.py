#!/usr/bin/env python3
"""What the caller of ``plan()`` waits, with plan()'s final check as it is (coarse to fine,
collision.dense, its models built once per scene version) against the previous final check
(every pair at every sample, fresh models each call), interleaved query by query in one process.

Both checks give the same verdicts and clearances (tests/test_culling.py, tests/test_dense_check.py);
the script also counts any difference it sees. Times are CPU time of this process
(``time.process_time``; the planner's own time is plan()'s wall-time ``time_s``), so another engineer's load on the machine counts less than in wall time.

Usage: python scripts/bench_final_check.py [--quick] [--method auto] [--rounds 1] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pinocchio as pin


def previous_final_check(robot, scene, path, resolution, margin):
    """plan()'s final check before collision.dense: two fresh models, every pair at every sample."""
    from alpha5_planner.collision import Clearance, CollisionModel, PathCheck, densify, obstacle_clearance, outside_limits
    from alpha5_planner.collision import model as cmodel
    from alpha5_planner.planning import core
    from alpha5_planner.scene import Scene

    keep = max(core.REACH_KEEP, margin + 1e-3)
    outside = outside_limits(robot, path)
    if outside is not None:
        return outside, None
    qs = densify(path, resolution)
    arm = CollisionModel(robot, Scene())
    arm.sync()
    sweeps = [(arm.model, arm.data, arm.geom_model, arm.geom_data, [(p.arm_name, p.other_name) for p in arm.pairs])]
    obstacles, dropped_lb = core._build_near_pairs(robot, scene, keep)
    sweeps.append(obstacles)
    best = [(float("inf"), 0, 0), (float("inf"), 0, 0)]
    for i, q in enumerate(qs):
        for j, (model, data, gm, gd, names) in enumerate(sweeps):
            if not names:
                continue
            k = pin.computeDistances(model, data, gm, gd, q)
            d = gd.distanceResults[k].min_distance
            if d < best[j][0]:
                best[j] = (d, k, i)
            if d <= margin:
                return PathCheck(False, min(b[0] for b in best), q.copy(), i + 1, "collision"), None

    def found(j):
        d, k, i = best[j]
        if not np.isfinite(d):
            return float("inf"), None, None
        return float(d), sweeps[j][4][k], qs[i].copy()

    (ds, ps, qself), (do, po, qo) = found(0), found(1)
    if len(scene) and not do <= dropped_lb:
        saved = cmodel.smallest_distance
        cmodel.smallest_distance = _previous_smallest
        try:
            do, po, qo = obstacle_clearance(robot, scene, qs, reached=do)
        finally:
            cmodel.smallest_distance = saved
    return PathCheck(True, min(ds, do), None, len(qs), ""), Clearance(do, po, ds, ps, qo, qself)


def _previous_smallest(cm, qs):
    if not len(cm.pairs):
        return float("inf"), None, None
    best, best_k, best_i = float("inf"), 0, 0
    for i, q in enumerate(qs):
        cm.sync()
        k = pin.computeDistances(cm.model, cm.data, cm.geom_model, cm.geom_data, q)
        d = cm._results[k].min_distance
        if d < best:
            best, best_k, best_i = d, k, i
    p = cm.pairs[best_k]
    return float(best), (p.arm_name, p.other_name), qs[best_i].copy()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the first 10 queries of each scene (default: all 210)")
    p.add_argument("--method", default="auto", help="planner (default auto)")
    p.add_argument("--rounds", type=int, default=1, help="passes over the queries (default 1)")
    p.add_argument("--out", metavar="FILE.json", help="write the numbers as JSON")
    args = p.parse_args(argv)

    from alpha5_planner.planning import core, plan
    from alpha5_planner.queries import load_queries, load_scene
    from alpha5_planner.robot import load_robot

    robot = load_robot()
    queries = load_queries(quick=args.quick)
    scenes = {}
    current = core._final_check
    spent = [0.0]

    def timed(f):
        def run(*a, **k):
            t = time.process_time()
            try:
                return f(*a, **k)
            finally:
                spent[0] += time.process_time() - t
        return run

    variants = {"previous check": timed(previous_final_check), "coarse-to-fine check": timed(current)}
    out = {v: {"wait": [], "planner": [], "check": []} for v in variants}
    differ = 0
    for q in queries[:3]:  # warm-up: imports, compiled kernels
        for f in variants.values():
            core._final_check = f
            plan(robot, scenes.setdefault(q.scene, load_scene(q.scene)), q.start, q.goal, method=args.method, seed=0)
    try:
        for r in range(args.rounds):
            for n, q in enumerate(queries):
                scene = scenes.setdefault(q.scene, load_scene(q.scene))
                order = list(variants) if (n + r) % 2 == 0 else list(variants)[::-1]
                got = {}
                for v in order:
                    core._final_check = variants[v]
                    spent[0] = 0.0
                    t0 = time.process_time()
                    res = plan(robot, scene, q.start, q.goal, method=args.method, seed=0)
                    out[v]["wait"].append(time.process_time() - t0)
                    out[v]["planner"].append(res.time_s)
                    out[v]["check"].append(spent[0])
                    got[v] = res
                a, b = got.values()
                if a.status != b.status or abs(a.obstacle_clearance - b.obstacle_clearance) > 1e-5 and np.isfinite(a.obstacle_clearance) \
                        or abs(a.self_clearance - b.self_clearance) > 1e-5:
                    differ += 1
    finally:
        core._final_check = current
    report = {"queries": len(queries), "rounds": args.rounds, "method": args.method, "differences": differ}
    print(f"{len(queries)} queries x {args.rounds} rounds, method {args.method}, CPU time [ms] of plan() and of its final check; planner: its wall time")
    print(f"{'':24s} {'wait p50':>9s} {'wait p95':>9s} {'check p50':>10s} {'check p95':>10s} {'planner p50':>12s}")
    for v, d in out.items():
        w, c, pl = (np.array(d[k]) * 1e3 for k in ("wait", "check", "planner"))
        row = {"wait_p50_ms": float(np.percentile(w, 50)), "wait_p95_ms": float(np.percentile(w, 95)),
               "check_p50_ms": float(np.percentile(c, 50)), "check_p95_ms": float(np.percentile(c, 95)),
               "planner_p50_ms": float(np.percentile(pl, 50))}
        report[v] = row
        print(f"{v:24s} {row['wait_p50_ms']:9.2f} {row['wait_p95_ms']:9.2f} {row['check_p50_ms']:10.2f} {row['check_p95_ms']:10.2f} {row['planner_p50_ms']:12.2f}")
    print(f"results that differ (status, or a clearance by more than 1e-5 m): {differ}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
