#!/usr/bin/env python3
"""Generate the benchmark's fixed query set (alpha5_planner/benchmark/scenes/queries.json).

Each query's start and goal are collision-free with a clearance of at least 5 mm, at least 1 rad
apart, and connected by OMPL RRT-Connect within a generous budget (so every query is feasible);
for most queries the straight joint-space line between them collides. Run it again only to
change the benchmark on purpose: the file is committed so every benchmark run plans the same
queries.

    python scripts/make_benchmark_queries.py [--per-scene 70] [--seed 2024] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys

from alpha5_planner.benchmark.queries import SCENE_NAMES, generate_queries, queries_path, write_queries


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-scene", type=int, default=70, help="queries per scene (default 70; three scenes)")
    ap.add_argument("--seed", type=int, default=2024, help="seed of the query generator (default 2024)")
    ap.add_argument("--colliding-fraction", type=float, default=0.85,
                    help="share of queries whose goal is redrawn until the straight line collides (default 0.85)")
    ap.add_argument("--time-limit", type=float, default=20.0, help="OMPL budget of the feasibility check per query [s] (default 20)")
    ap.add_argument("--scenes", nargs="+", default=list(SCENE_NAMES), choices=SCENE_NAMES, help="scenes (default all three)")
    ap.add_argument("--out", default=None, help=f"output file (default {queries_path()})")
    args = ap.parse_args(argv)
    queries, summary = generate_queries(
        args.per_scene, args.seed, scenes=tuple(args.scenes), colliding_fraction=args.colliding_fraction,
        time_limit=args.time_limit,
    )
    path = write_queries(queries, summary, args.out)
    print(json.dumps({k: summary[k] for k in ("n", "straight_line_collides", "per_scene", "rejected_infeasible", "no_colliding_pair_found")}, indent=1))
    print(f"wrote {len(queries)} queries to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
