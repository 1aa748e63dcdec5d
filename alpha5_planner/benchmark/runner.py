"""The benchmark: every planner on the same fixed queries, side by side.

:func:`run_benchmark` plans each query of :mod:`.queries` with each method
through :func:`alpha5_planner.planning.plan` (``on_invalid="status"``, so the same independent
dense check judges every planner) and summarises, per method:

- ``success_rate`` (a path that fails the dense check is a failure, whatever the planner says),
- ``plan_time_ms_p50`` / ``plan_time_ms_p95`` over all queries (a failure counts at the time it
  took to give up), the planner's own wall time without ``plan()``'s check,
- ``path_length_p50`` [rad, joint space], ``min_clearance_p50`` and ``min_clearance_min`` [m, dense
  2 mm check], ``smoothness_p50`` (bending energy, [1/rad], see
  :func:`alpha5_planner.planners.smoothing.smoothness`), over the successful queries,
- and paired ratios against ``ompl-rrtconnect`` on the queries both solved.

At the top of the report: ``pf_iteration_us_p50`` and ``floor_iteration_us_p50``, from
:func:`.iteration.benchmark_iteration`, measured in the same run.

Methods that are not importable here (not written yet, or an optional dependency missing) are
skipped with a printed note. :func:`write_docs` turns a report into ``benchmark.md`` with a
Markdown table and PNG plots.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..batch import SerialExecutor, Task, run_batch
from ..exceptions import PlanningError
from .queries import SCENE_NAMES, BenchmarkQuery, load_queries, query_stats

#: Methods in the order the report lists them.
DEFAULT_METHODS: tuple[str, ...] = ("thesis", "thesis-walk", "pf", "auto", "ompl-rrtconnect", "roboplan", "roboplan-as-is",
                                     "mplib", "mplib-as-is")
#: The peer every other method is compared with.
REFERENCE = "ompl-rrtconnect"


def available_methods(methods: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """(methods that can run here, {method: why not} for the others)."""
    from ..planning.core import PLANNERS, get_planner

    ok, skipped = [], {}
    for m in methods:
        if m not in PLANNERS:
            raise PlanningError(f"unknown method {m!r}; methods are: {', '.join(PLANNERS)}")
        try:
            get_planner(m)
        except (PlanningError, ImportError, AttributeError) as e:
            skipped[m] = str(e)
        else:
            why = None
            if m.startswith("mplib"):  # a worker in its own venv: skipped, saying how to enable it, when there is none
                from .mplib_peer import unavailable

                why = unavailable()
            if why:
                skipped[m] = why
            else:
                ok.append(m)
    return ok, skipped


def iteration_microbenchmark() -> tuple[dict, str]:
    """``pf_iteration_us_p50`` and ``floor_iteration_us_p50`` from :func:`.iteration.benchmark_iteration`,
    measured now (its other numbers under ``iteration_details``), and an empty note."""
    from .iteration import benchmark_iteration

    keys = ("pf_iteration_us_p50", "floor_iteration_us_p50")
    out = benchmark_iteration()
    extra = {k: v for k, v in out.items() if k not in keys}
    return {**{k: (None if out[k] is None else float(out[k])) for k in keys}, **({"iteration_details": extra} if extra else {})}, ""


def _pct(values, q) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.percentile(v, q)) if v else None


def summarise(records: list[dict]) -> dict:
    """The per-method metrics of a list of result records of one method."""
    ok = [r for r in records if r["success"]]
    statuses: dict[str, int] = {}
    for r in records:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    times = [1000.0 * r["timing"]["plan_s"] for r in records]
    return {
        "n": len(records),
        "n_success": len(ok),
        "success_rate": len(ok) / len(records) if records else None,
        "plan_time_ms_p50": _pct(times, 50),
        "plan_time_ms_p95": _pct(times, 95),
        "plan_time_ms_p50_success": _pct([1000.0 * r["timing"]["plan_s"] for r in ok], 50),
        # what a caller of plan() waits: input checks, collision models, planner, final check
        "wait_time_ms_p50": _pct([1000.0 * r["timing"]["wait_s"] for r in records if "wait_s" in r["timing"]], 50),
        "wait_time_ms_p95": _pct([1000.0 * r["timing"]["wait_s"] for r in records if "wait_s" in r["timing"]], 95),
        "path_length_p50": _pct([r["path_length"] for r in ok], 50),
        "path_length_mean": float(np.mean([r["path_length"] for r in ok])) if ok else None,
        "min_clearance_p50": _pct([r["min_clearance"] for r in ok], 50),
        "min_clearance_min": min((r["min_clearance"] for r in ok if r["min_clearance"] is not None), default=None),
        "smoothness_p50": _pct([r["smoothness"] for r in ok], 50),
        "statuses": statuses,
        # returned as a success by the planner, rejected by plan()'s independent dense check
        "rejected_by_check": statuses.get("invalid path", 0),
    }


def _paired(by_method: dict[str, dict[str, dict]], method: str, ref: str) -> dict | None:
    a, b = by_method.get(method), by_method.get(ref)
    if a is None or b is None or method == ref:
        return None
    both = [q for q in a if a[q]["success"] and q in b and b[q]["success"]]
    if not both:
        return {"n_both_solved": 0}
    lr = [a[q]["path_length"] / b[q]["path_length"] for q in both if b[q]["path_length"] > 0]
    tr = [a[q]["timing"]["plan_s"] / b[q]["timing"]["plan_s"] for q in both if b[q]["timing"]["plan_s"] > 0]
    ta = np.median([1000.0 * r["timing"]["plan_s"] for r in a.values()])
    tb = np.median([1000.0 * r["timing"]["plan_s"] for r in b.values()])
    return {
        "n_both_solved": len(both),
        "path_length_ratio_p50": _pct(lr, 50),
        "path_length_ratio_max": float(max(lr)) if lr else None,
        "not_longer_fraction": float(np.mean([x <= 1.0 + 1e-9 for x in lr])) if lr else None,
        "plan_time_ratio_p50": _pct(tr, 50),
        "plan_time_p50_ratio": float(ta / tb) if tb > 0 else None,
    }


def run_benchmark(
    queries: Sequence[BenchmarkQuery] | None = None,
    methods: Sequence[str] = DEFAULT_METHODS,
    *,
    quick: bool = False,
    workers: int = 1,
    executor=None,
    records_path=None,
    options: dict[str, dict] | None = None,
    progress: bool = True,
    micro: bool = True,
    log: Callable[[str], None] = print,
) -> tuple[dict, list[dict]]:
    """Run the benchmark; returns (report, records).

    Args:
        queries: default the shipped set (``quick``: its first 10 per scene).
        methods: method names; unavailable ones are skipped with a note through ``log``.
        workers: 1 runs in this process (cleanest timings); more uses a process pool (timings
            then share the machine's cores). ``executor`` overrides both.
        records_path: per-task JSON lines (resumable, see :func:`alpha5_planner.batch.run_batch`).
        options: per-method option overrides, ``{method: {option: value}}``.
        micro: run the PF iteration micro-benchmark.
    """
    queries = list(queries if queries is not None else load_queries(quick=quick))
    if not queries:
        raise PlanningError("the benchmark needs at least one query")
    run, skipped = available_methods(methods)
    for m, why in skipped.items():
        log(f"bench: skipping {m}: {why}")
    if not run:
        raise PlanningError(f"none of the methods {list(methods)} can run here")
    options = options or {}
    tasks = [
        Task.make(q.start, q.goal, q.scene, m, options.get(m), tags={"query": q.id})
        for q in queries for m in run  # interleaved: every method on a query before the next query (same machine load)
    ]
    if executor is None:
        executor = SerialExecutor() if workers <= 1 else None
    t0 = time.perf_counter()
    records = run_batch(tasks, records_path, executor, progress=progress, workers=workers, desc="bench")
    wall = time.perf_counter() - t0
    by_method: dict[str, dict[str, dict]] = {m: {} for m in run}
    for t, r in zip(tasks, records):
        by_method[t.method][t.tags_dict["query"]] = r
    report: dict = {}
    micro_out, micro_note = iteration_microbenchmark() if micro else ({"pf_iteration_us_p50": None, "floor_iteration_us_p50": None}, "not run")
    if micro_note:
        log(f"bench: PF iteration micro-benchmark: {micro_note}")
    report.update(micro_out)
    report.update({
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()},
        "quick": bool(quick),
        "workers": int(workers),
        "wall_time_s": wall,
        "queries": query_stats(queries),
        "methods": run,
        "skipped": skipped,
        "micro_note": micro_note or None,
    })
    for m in run:
        recs = list(by_method[m].values())
        s = summarise(recs)
        s["per_scene"] = {
            sc: summarise([by_method[m][q.id] for q in queries if q.scene == sc])
            for sc in SCENE_NAMES if any(q.scene == sc for q in queries)
        }
        s["vs_" + REFERENCE] = _paired(by_method, m, REFERENCE)
        report[m] = s
    return report, records


def print_table(report: dict, log: Callable[[str], None] = print) -> None:
    log(markdown_table(report))


def _f(v, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def markdown_table(report: dict) -> str:
    rows = [
        "| method | success (rejected by the check) | plan time p50 [ms] | p95 [ms] | caller waits p50 / p95 [ms] | path length p50 [rad] | min clearance p50 / min [mm] | smoothness p50 [1/rad] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in report["methods"]:
        s = report[m]
        mc = "-" if s["min_clearance_p50"] is None else f"{s['min_clearance_p50'] * 1000:.1f} / {s['min_clearance_min'] * 1000:.1f}"
        rows.append(
            f"| {m} | {s['n_success']}/{s['n']} ({100 * s['success_rate']:.0f} %; {s.get('rejected_by_check', 0)}) | {_f(s['plan_time_ms_p50'], '.1f')} | "
            f"{_f(s['plan_time_ms_p95'], '.1f')} | {_f(s.get('wait_time_ms_p50'), '.1f')} / {_f(s.get('wait_time_ms_p95'), '.1f')} | "
            f"{_f(s['path_length_p50'], '.2f')} | {mc} | {_f(s['smoothness_p50'], '.1f')} |"
        )
    return "\n".join(rows)


def write_json(report: dict, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1, allow_nan=False, default=lambda o: None) + "\n")
    return path


def write_plots(report: dict, records: list[dict], out_dir) -> list[Path]:
    """PNG plots: plan time and path length per method (box plots), success per scene."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    methods = report["methods"]
    by_m = {m: [r for r in records if r["task"]["method"] == m] for m in methods}
    paths = []

    def box(values, name, ylabel, title, log=False):
        """One box per method (quartiles, whiskers at the 5th and 95th percentiles), saved as ``name``."""
        fig, ax = plt.subplots(figsize=(7, 3.6))
        ax.boxplot(values, whis=(5, 95))
        ax.set_xticks(np.arange(1, len(methods) + 1), methods)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.tick_params(axis="x", rotation=20)
        fig.tight_layout()
        p = out_dir / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    box([[1000 * r["timing"]["plan_s"] for r in by_m[m]] for m in methods], "benchmark_plan_time.png",
        "plan time [ms] (all queries)", "Plan time per method (box: quartiles, whiskers: 5th-95th percentile)", log=True)
    box([[r["path_length"] for r in by_m[m] if r["success"]] or [np.nan] for m in methods], "benchmark_path_length.png",
        "path length [rad] (successes)", "Joint-space path length per method")

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for m in methods:
        ok = [r for r in by_m[m] if r["success"]]
        if ok:
            ax.scatter([r["path_length"] for r in ok], [1000 * r["timing"]["plan_s"] for r in ok], s=7, alpha=0.55, label=m)
    ax.set_yscale("log")
    ax.set_xlabel("path length [rad] (successes)")
    ax.set_ylabel("plan time [ms]")
    ax.set_title("Plan time against path length, one point per solved query")
    ax.legend(fontsize=7, ncol=2, markerscale=2)
    fig.tight_layout()
    p = out_dir / "benchmark_time_vs_length.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    scenes = [s for s in SCENE_NAMES if s in report["queries"]["per_scene"]]
    fig, ax = plt.subplots(figsize=(7, 3.4))
    w = 0.8 / max(1, len(methods))
    for i, m in enumerate(methods):
        vals = [100 * (report[m]["per_scene"].get(s, {}).get("success_rate") or 0.0) for s in scenes]
        ax.bar(np.arange(len(scenes)) + i * w - 0.4 + w / 2, vals, w, label=m)
    ax.set_xticks(np.arange(len(scenes)), scenes)
    ax.set_ylabel("success [%]")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, ncol=3, loc="lower right")
    ax.set_title("Success per scene")
    fig.tight_layout()
    p = out_dir / "benchmark_success.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def write_docs(report: dict, records: list[dict], docs_dir, command: str = "alpha5 bench") -> Path:
    """``benchmark.md`` (table, targets, plots) and the PNGs into ``docs_dir``."""
    docs_dir = Path(docs_dir)
    plots = write_plots(report, records, docs_dir)
    q = report["queries"]
    lines = [
        "# Benchmark",
        "",
        f"Written by `{command}` on {report['created']} ({report['machine']['platform']}, "
        f"{report['machine']['cpus']} CPUs, Python {report['machine']['python']}; {report['workers']} worker(s)).",
        "",
        f"{q['n']} fixed feasible queries (`alpha5_planner/benchmark/scenes/queries.json`, made by "
        "`scripts/make_benchmark_queries.py`) over the scenes "
        + ", ".join(f"`{s}` ({v['n']})" for s, v in q["per_scene"].items())
        + f"; the straight joint-space line from start to goal collides for {100 * q['straight_line_collides']:.0f} % of them. "
        "Every path is judged by the same independent dense collision check in `plan()` (2 mm of arm-point motion); "
        "plan time is the planner's own wall time, 'caller waits' the whole `plan()` call (input checks, collision models, the planner and the independent final check); path length, clearance and smoothness are over successful queries.",
        "",
        markdown_table(report),
        "",
    ]
    if report.get("skipped"):
        lines += ["Not run here: " + "; ".join(f"`{m}` ({why})" for m, why in report["skipped"].items()), ""]
    ref = report.get(REFERENCE)
    lines += ["## Targets", ""]
    pf, fl = report.get("pf_iteration_us_p50"), report.get("floor_iteration_us_p50")
    lines.append(
        f"- One PF iteration: {_f(pf, '.1f')} us p50 against a floor of {_f(fl, '.1f')} us "
        f"(targets: at most 3x the floor, and no slower than the code issue 17 was written on, measured side by side by "
        f"`scripts/bench_iteration.py --against 8c4269c`; the 15 us of an earlier round was a machine's number)" + (f"; {report['micro_note']}" if report.get("micro_note") else "") + "."
    )
    if "auto" in report and ref is not None:
        a, pr = report["auto"], report["auto"].get("vs_" + REFERENCE) or {}
        lines += [
            f"- `auto` success: {100 * a['success_rate']:.1f} % (target 100 %).",
            f"- `auto` p50 plan time / OMPL's: {_f(pr.get('plan_time_p50_ratio'), '.2f')} (target at most 1.5).",
            f"- `auto` path length / OMPL's simplified, paired p50: {_f(pr.get('path_length_ratio_p50'), '.2f')}, "
            f"not longer on {_f(None if pr.get('not_longer_fraction') is None else 100 * pr['not_longer_fraction'], '.0f')} % (target: no longer).",
        ]
    else:
        lines.append("- `auto` was not run here, so its targets are not reported.")
    if "auto" in report and "roboplan" in report:
        a, rp = report["auto"], report["roboplan"]
        lines.append(
            f"- `auto` plan time p50 {_f(a['plan_time_ms_p50'], '.1f')} ms against roboplan's {_f(rp['plan_time_ms_p50'], '.1f')} ms "
            f"in the same run (target: at most roboplan's), p95 {_f(a['plan_time_ms_p95'], '.1f')} ms (target at most 60 ms); "
            f"the caller of `plan()` waits p50 {_f(a.get('wait_time_ms_p50'), '.1f')} ms, p95 {_f(a.get('wait_time_ms_p95'), '.1f')} ms."
        )
    lines += ["", "## Per scene", "", "| method | scene | success (rejected by the check) | plan time p50 [ms] | path length p50 [rad] |", "|---|---|---|---|---|"]
    for m in report["methods"]:
        for sc, v in report[m]["per_scene"].items():
            lines.append(f"| {m} | {sc} | {v['n_success']}/{v['n']} ({v.get('rejected_by_check', 0)}) | "
                         f"{_f(v['plan_time_ms_p50'], '.1f')} | {_f(v['path_length_p50'], '.2f')} |")
    far = docs_dir / "far-clutter-benchmark.json"
    if far.exists():
        fc = json.loads(far.read_text())
        lines += ["", "## Far clutter", "",
                  f"N spheres of 2 cm, {fc['r_min']} to {fc['r_max']} m from the base (out of the arm's reach), "
                  f"{fc['rows'][0]['queries']} random free queries each (each planned {fc['rows'][0].get('repeats', 1)} times"
                  + (f" in each of {fc['rows'][0]['rounds']} rounds that visit every N in turn" if fc['rows'][0].get('rounds') else "")
                  + f", its median kept), written by `scripts/bench_far_clutter.py` on {fc['date']} "
                  f"(load average {', '.join(f'{x:.1f}' for x in fc['load_avg'])} on {fc['cpus']} CPUs). Pairs left after exact culling "
                  "(`CollisionModel(cull_beyond=...)`), one distance query with culling (as `plan()` builds the model) and without, "
                  "`auto`'s plan time and the caller's wait:", "",
                  "| N | pairs kept | min_distance [us] (x N = 0) | unculled [us] | auto p50 [ms] (x N = 0) | caller waits p50 [ms] (x N = 0) | success |",
                  "|---|---|---|---|---|---|---|"]
        b0 = fc["rows"][0]
        for r in fc["rows"]:
            lines.append(f"| {r['n']} | {r['pairs']} | {r['min_distance_us_p50']:.1f} ({r['min_distance_us_p50'] / b0['min_distance_us_p50']:.2f}) | "
                         f"{_f(r.get('min_distance_unculled_us_p50'), '.1f')} | {r['auto_ms_p50']:.2f} ({r['auto_ms_p50'] / b0['auto_ms_p50']:.2f}) | "
                         f"{r['auto_wait_ms_p50']:.1f} ({r['auto_wait_ms_p50'] / b0['auto_wait_ms_p50']:.2f}) | {r['auto_success']}/{r['queries']} |")
    lines += ["", "## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    lines += [
        "## How the peers are set up",
        "",
        "- `ompl-rrtconnect`: OMPL 2 RRT-Connect on `RealVectorStateSpace(4)` with the joint limits, the project's "
        "collision model as validity checker (margin 3 mm), motion checks every 4 mm of arm-point motion "
        "(`setStateValidityCheckingResolution` = 4 mm / (2 x 0.46 m x 9.74 rad)), then `PathSimplifier.simplifyMax`; "
        "5 s budget. See `alpha5_planner/planners/ompl_rrt.py`.",
        "- `roboplan`: roboplan 0.7 (`pip install roboplan`; C++ RRT-Connect on the same Pinocchio 4.1 and Coal 3.0) with its "
        "defaults (`RRTOptions(rrt_connect=True)`, 0.05 rad edge step with bisection, then `PathShortcutter`), on the "
        "project-equivalent model the package writes (`alpha5_planner.planners.roboplan_rrt.equivalent_urdf` / `equivalent_srdf`: "
        "every shape on its own link, capsules as a cylinder plus two spheres, the 3 mm margin split between arm and obstacles, "
        "the project's self pairs only, obstacle-obstacle pairs off, half-spaces as 20 m boxes). Plan time excludes building "
        "roboplan's scene (in `timings['setup']`).",
        "- `roboplan-as-is`: the same planner on the shipped `urdf/alpha5.urdf` (URDF cylinders, no capsule caps) and "
        "`urdf/alpha5.srdf`, obstacles as they are: what a user gets out of the box.",
        "- `mplib`: mplib 0.2.1 (C++ OMPL RRT-Connect + FCL; it bundles its own OMPL, FCL and Pinocchio and needs numpy < 2, "
        "so it runs in a worker process in its own venv: `alpha5 bench --setup-mplib` creates it from PyPI, "
        "`ALPHA5_MPLIB_PYTHON` points at another; without one the bench skips mplib and says so). Given the same "
        "project-equivalent URDF and SRDF as `roboplan` and the obstacles grown by half the margin; its RRT-Connect with "
        "its defaults (`rrt_range` 0.1 rad) and its path simplification, i.e. `Planner.plan_qpos` without the time "
        "parametrisation. Plan time is that call, measured in the worker (the JSON round trip and the obstacle set-up are "
        "not counted). See `alpha5_planner/benchmark/mplib_peer.py`.",
        "- `mplib-as-is`: the same on the shipped `urdf/alpha5.urdf` and `urdf/alpha5.srdf`, obstacles as they are.",
        "- Seeds: every task's seed is derived from its content (`alpha5_planner.batch.Task.seed`), so reruns plan the same paths.",
        "",
    ]
    path = docs_dir / "benchmark.md"
    path.write_text("\n".join(lines))
    return path
