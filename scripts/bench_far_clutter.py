#!/usr/bin/env python3
"""Cost against obstacles the arm cannot touch: N far 2 cm spheres, N = 0, 10, 100, 1,000, 10,000.

The spheres are placed uniformly at random in the shell between ``--r-min`` (0.45 m) and
``--r-max`` (1.2 m) from the base, where no configuration of the arm reaches them. For each N the
script times one distance query (``CollisionModel.min_distance`` and ``distance_values``) at random
configurations and ``plan(method="auto")`` on 8 random free queries (the same queries for every N,
so the curve shows only the obstacles' cost; each query planned ``--repeats`` times, its median
kept), and prints and records (JSON) the p50 of each
against the empty scene. Time is wall time on a possibly shared machine: the ratio to N = 0,
measured in the same run, is what to read; the measurements run in ``--rounds`` rounds that each
visit every N in turn (all scenes are built first), so that a change of load lands on every row.

The caller's wait is also taken in CPU time of this process (``time.process_time``), which another
engineer's load on the machine moves less. ``plan()`` builds its models once per scene version, so
the first plan on a scene pays the builds (the ``build`` column) and the repeats do not.
``--plot FILE.png`` draws the caller's wait (wall and CPU) and the planner's time against N.

Usage: python scripts/bench_far_clutter.py [--counts 0,10,100,1000,10000] [--queries 8] [--repeats 5] [--rounds 3] [--seed 0]
       [--out docs/far-clutter-benchmark.json] [--plot docs/far-clutter.png]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np


def far_scene(n: int, rng: np.random.Generator, r_min: float, r_max: float, radius: float = 0.02):
    from alpha5_planner.scene import Obstacle, Scene

    obs = []
    for k in range(n):
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        r = (r_min**3 + rng.uniform() * (r_max**3 - r_min**3)) ** (1 / 3)  # uniform in the shell's volume
        obs.append(Obstacle.sphere(f"far{k}", v * r, radius))
    return Scene(obs, name=f"far-{n}")


def random_queries(robot, collision, n: int, rng: np.random.Generator, clearance: float = 0.005):
    out = []
    while len(out) < n:
        a, b = (rng.uniform(robot.q_min, robot.q_max) for _ in range(2))
        if collision.min_distance(a) > clearance and collision.min_distance(b) > clearance and np.linalg.norm(a - b) > 1.0:
            out.append((a, b))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--counts", default="0,10,100,1000,10000", help="obstacle counts N, comma-separated (default 0,10,100,1000,10000)")
    p.add_argument("--queries", type=int, default=8, help="random auto queries per N (default 8)")
    p.add_argument("--repeats", type=int, default=5, help="plans of each query, its time the median (default 5: a plan here takes 1-2 ms, one is noise)")
    p.add_argument("--rounds", type=int, default=3,
                   help="rounds of measurements, each visiting every N in turn (default 3; medians over all rounds)")
    p.add_argument("--configs", type=int, default=200, help="random configurations for the distance query timing (default 200)")
    p.add_argument("--r-min", type=float, default=0.45, help="inner radius of the clutter shell around the base [m] (default 0.45)")
    p.add_argument("--r-max", type=float, default=1.2, help="outer radius of the clutter shell [m] (default 1.2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenes and queries (default 0)")
    p.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "far-clutter-benchmark.json"),
                   help="JSON file to write (default docs/far-clutter-benchmark.json)")
    p.add_argument("--plot", metavar="FILE.png", default=None, help="also draw the caller's wait against N into this PNG")
    p.add_argument("--compare", metavar="FILE.json", default=None,
                   help="with --plot: also draw the CPU wait of another run of this script (e.g. an older checkout), as 'before'")
    p.add_argument("--replot", metavar="FILE.json", default=None,
                   help="measure nothing: draw --plot from this JSON of an earlier run (with --compare)")
    args = p.parse_args(argv)
    if args.replot:
        if not args.plot:
            p.error("--replot needs --plot FILE.png")
        compare = json.loads(Path(args.compare).read_text())["rows"] if args.compare else None
        plot(json.loads(Path(args.replot).read_text())["rows"], args.plot, compare)
        print(f"wrote {args.plot}")
        return 0
    for name in ("queries", "repeats", "rounds", "configs"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    from alpha5_planner.collision import CollisionModel
    from alpha5_planner.planning import PLAN_CULL_BEYOND, plan
    from alpha5_planner.robot import load_robot
    from alpha5_planner.scene import Scene

    counts = [int(c) for c in args.counts.split(",")]
    robot = load_robot()
    rng = np.random.default_rng(args.seed)
    empty = CollisionModel(robot, Scene())
    queries = random_queries(robot, empty, args.queries, rng)
    configs = rng.uniform(robot.q_min, robot.q_max, size=(args.configs, 4))
    plan(robot, Scene(), *queries[0], method="auto", seed=0)  # warm up (compiled kernels, imports)
    # every scene and model first, then the measurements in rounds that visit every N in turn: a
    # load change on a shared machine then lands on all the N alike, not on one row's ratio
    setups = []
    for n in counts:
        scene = far_scene(n, np.random.default_rng(args.seed + 1 + n), args.r_min, args.r_max)
        t = time.perf_counter()
        col = CollisionModel(robot, scene, cull_beyond=PLAN_CULL_BEYOND)  # as plan() builds it
        build_ms = (time.perf_counter() - t) * 1e3
        col.min_distance(configs[0])
        # the same query without culling, for reference (skipped above 1,000 obstacles: slow to build)
        col_full = CollisionModel(robot, scene) if n <= 1000 else None
        setups.append((n, scene, col, col_full, build_ms))
    md = {n: [] for n in counts}
    dv = {n: [] for n in counts}
    full = {n: [] for n in counts}
    plans = {n: [[] for _ in queries] for n in counts}
    waits = {n: [[] for _ in queries] for n in counts}
    cpu = {n: [[] for _ in queries] for n in counts}
    ok = {n: [True] * len(queries) for n in counts}
    for _ in range(args.rounds):
        for n, scene, col, col_full, _build in setups:
            for q in configs:
                t = time.perf_counter()
                col.min_distance(q)
                md[n].append(time.perf_counter() - t)
                t = time.perf_counter()
                col.distance_values(q)
                dv[n].append(time.perf_counter() - t)
            if col_full is not None:
                for q in configs[:50]:
                    t = time.perf_counter()
                    col_full.min_distance(q)
                    full[n].append(time.perf_counter() - t)
            for k, (a, b) in enumerate(queries):  # each query's median of its plans (the same seed, the same path)
                for _ in range(args.repeats):
                    t, c = time.perf_counter(), time.process_time()
                    r = plan(robot, scene, a, b, method="auto", seed=k, on_invalid="status")
                    waits[n][k].append(time.perf_counter() - t)
                    cpu[n][k].append(time.process_time() - c)
                    plans[n][k].append(r.time_s)
                    ok[n][k] = ok[n][k] and r.success
    rows = []
    for n, scene, col, col_full, build_ms in setups:
        times = [float(np.median(x)) for x in plans[n]]
        wait = [float(np.median(x)) for x in waits[n]]
        wait_cpu = [float(np.median(x)) for x in cpu[n]]
        row = {
            "n": n, "pairs": len(col.pairs), "build_ms": build_ms,
            "min_distance_us_p50": float(np.median(md[n]) * 1e6), "distance_values_us_p50": float(np.median(dv[n]) * 1e6),
            "min_distance_unculled_us_p50": float(np.median(full[n]) * 1e6) if full[n] else None,
            "auto_ms_p50": float(np.median(times) * 1e3), "auto_wait_ms_p50": float(np.median(wait) * 1e3),
            "auto_wait_cpu_ms_p50": float(np.median(wait_cpu) * 1e3),
            "auto_success": int(sum(ok[n])), "queries": len(queries), "repeats": args.repeats, "rounds": args.rounds,
        }
        rows.append(row)
        base = rows[0]
        print(f"N = {n:6d}  pairs {row['pairs']:6d} (of {n * col.n_arm + len(empty.pairs)})  build {build_ms:8.1f} ms  min_distance {row['min_distance_us_p50']:8.1f} us "
              f"({row['min_distance_us_p50'] / base['min_distance_us_p50']:.2f}x)  auto p50 {row['auto_ms_p50']:7.1f} ms "
              f"({row['auto_ms_p50'] / base['auto_ms_p50']:.2f}x), caller waits {row['auto_wait_ms_p50']:7.1f} ms "
              f"(CPU {row['auto_wait_cpu_ms_p50']:6.1f} ms, {row['auto_wait_cpu_ms_p50'] / base['auto_wait_cpu_ms_p50']:.2f}x)  "
              f"success {row['auto_success']}/{len(queries)}", flush=True)
    out = {"rows": rows, "seed": args.seed, "r_min": args.r_min, "r_max": args.r_max, "sphere_radius": 0.02,
           "machine": platform.machine(), "cpus": os.cpu_count(), "load_avg": os.getloadavg(), "date": time.strftime("%Y-%m-%dT%H:%M:%S")}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")
    if args.plot:
        plot(rows, args.plot, json.loads(Path(args.compare).read_text())["rows"] if args.compare else None)
        print(f"wrote {args.plot}")
    return 0


def plot(rows, path, compare=None) -> None:
    """The caller's wait (wall and CPU time) and auto's own time against the number of far obstacles;
    ``compare``: another run's rows, its CPU wait drawn as 'before'."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([max(r["n"], 1) for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(n, [r["auto_wait_ms_p50"] for r in rows], "o-", label="caller of plan() waits (wall)")
    ax.plot(n, [r["auto_wait_cpu_ms_p50"] for r in rows], "s-", label="caller of plan() waits (CPU)")
    ax.plot(n, [r["auto_ms_p50"] for r in rows], "^--", label="auto's own plan time (wall)")
    if compare:
        ax.plot([max(r["n"], 1) for r in compare], [r["auto_wait_cpu_ms_p50"] for r in compare], "s:", color="grey",
                label="caller waits (CPU), before")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("far obstacles N (2 cm spheres out of reach; N = 0 drawn at 1)")
    ax.set_ylabel("p50 [ms]")
    ax.set_title("Far clutter: what a plan costs against N")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
