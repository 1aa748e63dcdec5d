"""``alpha5 bench``: the planners side by side on the same fixed queries.

    alpha5 bench --quick                       # ~30 queries, about a minute, prints the table
    alpha5 bench --out out/bench.json          # all queries; also writes docs/benchmark.md + PNGs
    alpha5 bench --methods pf auto ompl-rrtconnect --workers 2
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..benchmark.runner import DEFAULT_METHODS  # light: no planner is imported here

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "The JSON holds, per method, success_rate, plan_time_ms_p50, plan_time_ms_p95, path_length_p50 [rad], "
        "min_clearance_p50/min [m], smoothness_p50 [1/rad] and per-scene figures, and at the top "
        "pf_iteration_us_p50 and floor_iteration_us_p50 (null until the fields package provides them). "
        "Methods that cannot run here are skipped with a note."
    )
    parser.add_argument("--quick", action="store_true",
                        help="the quick subset (first 10 queries of each scene, about a minute) instead of all queries")
    parser.add_argument("--out", metavar="FILE.json", help="write the report as JSON to this file")
    parser.add_argument("--methods", nargs="+", metavar="METHOD", default=list(DEFAULT_METHODS),
                        help=f"methods to run (default: {' '.join(DEFAULT_METHODS)})")
    parser.add_argument("--workers", type=int, default=1,
                        help="parallel worker processes (default 1: timings are cleanest with one; more share the CPU)")
    parser.add_argument("--docs", metavar="DIR", default=None,
                        help="write benchmark.md and its PNG plots into DIR (a full run writes to docs/ by default)")
    parser.add_argument("--no-docs", action="store_true", help="do not write the docs, even on a full run")
    parser.add_argument("--records", metavar="FILE.jsonl",
                        help="per-task result lines; a rerun with the same file resumes where it stopped")
    parser.add_argument("--scenes", nargs="+", metavar="SCENE", default=None,
                        help="only these scenes (free, tank_corner, clutter)")
    parser.add_argument("--limit", type=int, default=None, metavar="N", help="only the first N queries (after --quick/--scenes)")
    parser.add_argument("--ompl-time-limit", type=float, default=None, metavar="S",
                        help="planning budget of ompl-rrtconnect per query [s] (default its option's 5 s)")
    parser.add_argument("--no-micro", action="store_true", help="skip the PF iteration micro-benchmark")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--setup-mplib", action="store_true",
                        help="create the venv the mplib peers run in (mplib 0.2.1 and numpy<2 from PyPI, in "
                        "$XDG_CACHE_HOME/alpha5_planner/mplib-0.2.1, or ~/.cache/...) and exit; without it the bench "
                        "runs mplib only if that venv exists or ALPHA5_MPLIB_PYTHON names a Python with mplib")


def run(args) -> int:
    from ..benchmark.runner import print_table, run_benchmark, write_docs, write_json
    from ..benchmark.queries import load_queries
    from ..exceptions import PlanningError

    from ._common import check_output

    if args.setup_mplib:
        from ..benchmark.mplib_peer import setup_venv

        setup_venv()
        return 0
    if args.workers < 1:
        raise PlanningError(f"--workers must be >= 1, got {args.workers}")
    check_output(args.out, "--out")  # before a minute of planning, not after
    check_output(args.records, "--records")
    queries = load_queries(quick=args.quick, scenes=args.scenes)
    if args.limit is not None:
        if args.limit < 1:
            raise PlanningError(f"--limit must be >= 1, got {args.limit}")
        queries = queries[: args.limit]
    options = {}
    if args.ompl_time_limit is not None:
        options["ompl-rrtconnect"] = {"time_limit": args.ompl_time_limit}
    print(f"bench: {len(queries)} queries, methods: {' '.join(args.methods)}")
    report, records = run_benchmark(
        queries, args.methods, quick=args.quick, workers=args.workers, records_path=args.records,
        options=options, progress=not args.no_progress, micro=not args.no_micro,
    )
    print_table(report)
    if report.get("pf_iteration_us_p50") is not None:
        print(f"PF iteration p50 {report['pf_iteration_us_p50']:.1f} us, floor {report['floor_iteration_us_p50']:.1f} us")
    if args.out:
        print(f"wrote {write_json(report, args.out)}")
    docs = args.docs if args.docs is not None else (None if args.quick else "docs")
    if docs is not None and not args.no_docs:
        cmd = "alpha5 bench" + (" --quick" if args.quick else "") + (f" --workers {args.workers}" if args.workers > 1 else "")
        print(f"wrote {write_docs(report, records, docs, command=cmd)}")
    return 0
