#!/usr/bin/env python3
"""Several `alpha5 bench` runs side by side: each method's figures as ranges over the runs.

The benchmark interleaves its methods query by query, so within one run every method met the same
machine load; across runs the load differs. This table gives, per method, the range (min-max)
over the runs of the plan-time median and 95th percentile, the caller's wait, and the ratio of
``auto``'s median to each method's *in the same run* (the number to read on a shared machine),
with success and path figures (identical from run to run: seeds come from the tasks' content).

Usage: python scripts/bench_runs.py out/bench-r1.json out/bench-r2.json out/bench-r3.json
"""

from __future__ import annotations

import argparse
import json
import sys


def _rng(values, fmt=".1f") -> str:
    v = [x for x in values if x is not None]
    if not v:
        return "-"
    lo, hi = min(v), max(v)
    return f"{lo:{fmt}}" if f"{lo:{fmt}}" == f"{hi:{fmt}}" else f"{lo:{fmt}}-{hi:{fmt}}"


def table(reports: list[dict]) -> str:
    methods = [m for m in reports[0]["methods"] if all(m in r for r in reports)]
    out = [
        f"{len(reports)} runs ({', '.join(r['created'] for r in reports)}); ranges are min-max over the runs.",
        "",
        "| method | success (rejected) | plan p50 [ms] | plan p95 [ms] | caller waits p50 [ms] | auto p50 / its p50, same run | path length p50 [rad] | smoothness p50 [1/rad] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        rs = [r[m] for r in reports]
        ratio = [r["auto"]["plan_time_ms_p50"] / r[m]["plan_time_ms_p50"] if "auto" in r and r[m]["plan_time_ms_p50"] else None
                 for r in reports]
        out.append(
            f"| {m} | {_rng([x['n_success'] for x in rs], 'd')}/{rs[0]['n']} ({_rng([x.get('rejected_by_check', 0) for x in rs], 'd')}) "
            f"| {_rng([x['plan_time_ms_p50'] for x in rs])} | {_rng([x['plan_time_ms_p95'] for x in rs])} "
            f"| {_rng([x.get('wait_time_ms_p50') for x in rs])} | {_rng(ratio, '.2f')} "
            f"| {_rng([x['path_length_p50'] for x in rs], '.2f')} | {_rng([x['smoothness_p50'] for x in rs], '.1f')} |"
        )
    pf = [r.get("pf_iteration_us_p50") for r in reports]
    fl = [r.get("floor_iteration_us_p50") for r in reports]
    out += ["", f"One PF iteration: {_rng(pf)} us p50 (floor {_rng(fl)} us)."]
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("reports", nargs="+", help="JSON reports written by `alpha5 bench --out FILE.json`")
    args = p.parse_args(argv)
    try:
        reports = [json.loads(open(f).read()) for f in args.reports]
    except (OSError, json.JSONDecodeError) as e:
        print(f"bench_runs: cannot read a report: {e}", file=sys.stderr)
        return 2
    print(table(reports))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
