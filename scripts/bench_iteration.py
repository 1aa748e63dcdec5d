#!/usr/bin/env python3
"""Benchmark one potential-field iteration against the bare Pinocchio/Coal calls it needs.

Prints the medians and writes them as JSON (default docs/iteration-benchmark.json). Both are
measured in the same run on the same configurations, so the ratio is meaningful on a shared,
noisy machine even when the absolute numbers are not.

Usage: python scripts/bench_iteration.py [--queries N] [--repeats N] [--seed N] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from alpha5_planner.benchmark.iteration import benchmark_iteration


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--queries", type=int, default=8, help="pf descents whose configurations are replayed (default 8)")
    p.add_argument("--repeats", type=int, default=5, help="replays of each descent (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random queries (default 0)")
    p.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "iteration-benchmark.json"),
                   help="JSON file to write (default docs/iteration-benchmark.json)")
    args = p.parse_args(argv)
    r = benchmark_iteration(queries=args.queries, repeats=args.repeats, seed=args.seed)
    r["machine"] = platform.processor() or platform.machine()
    r["date"] = time.strftime("%Y-%m-%d")
    print(f"one pf iteration       p50 {r['pf_iteration_us_p50']:7.2f} us   (p95 {r['pf_iteration_us_p95']:.1f} us)")
    print(f"floor, all {r['pairs']} pairs     p50 {r['floor_iteration_us_p50']:7.2f} us")
    print(f"floor, computed pairs  p50 {r['floor_active_us_p50']:7.2f} us")
    print(f"ratio pf / floor       {r['ratio_to_floor']:.2f}   (target <= 3; absolute target <= 15 us)")
    print(f"pairs computed per iteration {r['computed_pairs_mean']:.2f} of {r['pairs']}, inside a cutoff {r['active_pairs_mean']:.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(r, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
