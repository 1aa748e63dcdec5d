"""The benchmark: every planner on the same fixed queries, side by side, and the iteration micro-benchmark.

Rooms::

    queries    the packaged scenes (``scenes/*.toml``) and the fixed feasible queries (``scenes/queries.json``)
    runner     run every method on the queries through ``planning.plan``, summarise, write the report
    iteration  the cost of one potential-field iteration against the bare Pinocchio and Coal calls

It sits on top of the planning core (it imports ``planning``, ``planners``, ``fields``,
``collision``, ``batch``); nothing in the core imports it. ``alpha5 bench`` (``commands/bench.py``)
and the scripts are its callers. ``iteration`` (it imports Pinocchio) loads only when imported itself.
"""

from __future__ import annotations

from .queries import (
    QUERIES_FILE,
    QUICK_PER_SCENE,
    SCENE_NAMES,
    BenchmarkQuery,
    generate_queries,
    load_queries,
    load_scene,
    queries_path,
    query_stats,
    scene_path,
    scenes_dir,
    write_queries,
)
from .runner import (
    DEFAULT_METHODS,
    REFERENCE,
    available_methods,
    iteration_microbenchmark,
    markdown_table,
    print_table,
    run_benchmark,
    summarise,
    write_docs,
    write_json,
    write_plots,
)

__all__ = [
    "QUERIES_FILE", "QUICK_PER_SCENE", "SCENE_NAMES", "BenchmarkQuery", "generate_queries", "load_queries",
    "load_scene", "queries_path", "query_stats", "scene_path", "scenes_dir", "write_queries",
    "DEFAULT_METHODS", "REFERENCE", "available_methods", "iteration_microbenchmark", "markdown_table",
    "print_table", "run_benchmark", "summarise", "write_docs", "write_json", "write_plots",
]
