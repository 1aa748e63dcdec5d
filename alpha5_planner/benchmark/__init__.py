"""The benchmark: every planner on the same fixed queries, side by side, and the iteration micro-benchmark.

Rooms::

    queries    the packaged scenes (``scenes/*.toml``) and the fixed feasible queries (``scenes/queries.json``)
    runner     run every method on the queries through ``planning.plan``, summarise, write the report
    iteration  the cost of one potential-field iteration against the bare Pinocchio and Coal calls

It sits on top of the planning core (it imports ``planning``, ``planners``, ``fields``,
``collision``, ``batch``); nothing in the core imports it. ``alpha5 bench`` (``commands/bench.py``)
and the scripts are its callers. Names here load on first use.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "SCENE_NAMES": "queries", "QUERIES_FILE": "queries", "QUICK_PER_SCENE": "queries", "BenchmarkQuery": "queries",
    "scenes_dir": "queries", "scene_path": "queries", "load_scene": "queries", "queries_path": "queries",
    "load_queries": "queries", "query_stats": "queries", "generate_queries": "queries", "write_queries": "queries",
    "DEFAULT_METHODS": "runner", "REFERENCE": "runner", "available_methods": "runner",
    "iteration_microbenchmark": "runner", "summarise": "runner", "run_benchmark": "runner",
    "print_table": "runner", "markdown_table": "runner", "write_json": "runner", "write_plots": "runner",
    "write_docs": "runner",
    "benchmark_iteration": "iteration", "three_obstacle_scene": "iteration",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'alpha5_planner.benchmark' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
