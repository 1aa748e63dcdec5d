#!/usr/bin/env python3
"""A gains-by-obstacle sweep on the thesis's test 4.4, as a resumable batch, with a heat map.

The thesis's experiments are parameter sweeps; this one plans the query of test 4.4
(5 90 125 0 deg -> 5 195 66 0 deg) around its point obstacle at (x, -0.02, 0.293) m for every
pair (value of one planner option, obstacle x), ``--repeats`` times each (each repetition a task
of its own, with its own content-derived seed), and draws the success rate as a heat map
annotated with the median iterations of the successes.

    python scripts/sweep.py                                       # thesis gains x obstacle x
    python scripts/sweep.py --method pf --param joint_gain --values '[0.5, 1, 2]'
    python scripts/sweep.py --method ompl-rrtconnect --param time_limit --values '[0.05, 1]'
    python scripts/sweep.py --dask tcp://scheduler:8786 --out out/sweep.jsonl

Results are appended to ``--out`` (JSON lines) as tasks finish; rerunning with the same file
skips the tasks already done, so an interrupted sweep loses nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

#: The thesis's five gain sets of test 4.1 (gamma at DH origins 1..4).
THESIS_GAIN_SETS = [[1, 1, 1, 1], [10, 1, 1, 1], [1, 10, 1, 1], [1, 1, 10, 1], [1, 1, 1, 10]]
START_DEG = [5.0, 90.0, 125.0, 0.0]
GOAL_DEG = [5.0, 195.0, 66.0, 0.0]


def build_tasks(method: str, param: str | None, values: list, obstacle_x: list[float], repeats: int,
                base_options: dict | None = None):
    from alpha5_planner.batch import Task, scene_spec
    from alpha5_planner.scene import thesis_scene

    q0, q1 = np.radians(START_DEG), np.radians(GOAL_DEG)
    tasks = []
    for vi, v in enumerate(values if param else [None]):
        for xi, x in enumerate(obstacle_x):
            scene = scene_spec(thesis_scene((float(x), -0.02, 0.293)))
            opts = dict(base_options or {})
            if param:
                opts[param] = v
            for r in range(repeats):
                tasks.append(Task.make(q0, q1, scene, method, opts, repeat=r,
                                       tags={"value_index": vi, "value": v, "obstacle_x": float(x)}))
    return tasks


def heat_map(records, values, obstacle_x, path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rate = np.full((len(values), len(obstacle_x)), np.nan)
    iters = np.full_like(rate, np.nan)
    for vi in range(len(values)):
        for xi, x in enumerate(obstacle_x):
            cell = [r for r in records if r["task"]["tags"]["value_index"] == vi and abs(r["task"]["tags"]["obstacle_x"] - x) < 1e-12]
            if cell:
                rate[vi, xi] = np.mean([r["success"] for r in cell])
                ok = [r["iterations"] for r in cell if r["success"]]
                iters[vi, xi] = np.median(ok) if ok else np.nan
    fig, ax = plt.subplots(figsize=(1.2 + 0.9 * len(obstacle_x), 1.2 + 0.55 * len(values)))
    im = ax.imshow(rate, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(obstacle_x)), [f"{x:+.2f}" for x in obstacle_x])
    ax.set_yticks(range(len(values)), [json.dumps(v) for v in values])
    ax.set_xlabel("obstacle x [m] (y = -0.02, z = 0.293)")
    for vi in range(len(values)):
        for xi in range(len(obstacle_x)):
            if not np.isnan(iters[vi, xi]):
                ax.text(xi, vi, f"{iters[vi, xi]:.0f}", ha="center", va="center", fontsize=7,
                        color="black" if rate[vi, xi] > 0.5 else "white")
    fig.colorbar(im, ax=ax, label="success rate")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Sweep one planner option against the position of the thesis's point obstacle (test 4.4), "
        "as a resumable batch on a process pool or a Dask cluster, and draw a heat map of the success rate "
        "(numbers: median iterations of the successes).",
    )
    ap.add_argument("--method", default="thesis", help="planner method name (default thesis)")
    ap.add_argument("--param", default="gains",
                    help="the option swept on the vertical axis (default gains; 'none' for no option sweep)")
    ap.add_argument("--values", default=None,
                    help="JSON list of that option's values (default: the thesis's five gain sets)")
    ap.add_argument("--options", default="{}", help="JSON object of further fixed options for every task")
    ap.add_argument("--obstacle-x", default="-0.25,-0.2,-0.15,-0.1,-0.05,0.0",
                    help="comma-separated obstacle x positions [m] (default -0.25..0 in 5 cm steps)")
    ap.add_argument("--repeats", type=int, default=1, help="tasks per cell, each with its own seed (default 1)")
    ap.add_argument("--out", default="out/sweep.jsonl", help="result file, JSON lines, resumable (default out/sweep.jsonl)")
    ap.add_argument("--plot", default=None, help="heat-map PNG (default: --out with .png)")
    ap.add_argument("--dask", metavar="ADDRESS", default=None, help="run on the Dask scheduler at ADDRESS (e.g. tcp://host:8786)")
    ap.add_argument("--workers", type=int, default=None,
                    help="local worker processes (default: all cores; 1 runs in this process)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)

    from alpha5_planner.batch import SerialExecutor, dask_executor, run_batch
    from alpha5_planner.exceptions import PlanningError

    param = None if args.param.lower() == "none" else args.param
    try:
        values = json.loads(args.values) if args.values else (THESIS_GAIN_SETS if param == "gains" else None)
        base = json.loads(args.options)
        xs = [float(v) for v in args.obstacle_x.split(",") if v.strip()]
    except (json.JSONDecodeError, ValueError) as e:
        ap.error(f"bad --values/--options/--obstacle-x: {e}")
    if param and not isinstance(values, list):
        ap.error(f"--values must be a JSON list of values for --param {param}")
    if args.repeats < 1 or not xs:
        ap.error("--repeats must be >= 1 and --obstacle-x must name at least one position")
    values = values if param else [None]
    tasks = build_tasks(args.method, param, values, xs, args.repeats, base)
    client = None
    if args.dask:
        executor, client = dask_executor(args.dask)
    elif args.workers == 1:
        executor = SerialExecutor()
    else:
        executor = None
    try:
        records = run_batch(tasks, args.out, executor, progress=not args.no_progress, workers=args.workers, desc="sweep")
    except PlanningError as e:
        print(f"sweep: error: {e}", file=sys.stderr)
        return 2
    finally:
        if client is not None:
            client.close()
    plot = Path(args.plot) if args.plot else Path(args.out).with_suffix(".png")
    title = f"{args.method}: success over {args.param} x obstacle x ({args.repeats} run(s) per cell)"
    heat_map(records, values, xs, plot, title)
    n_ok = sum(r["success"] for r in records)
    print(f"{n_ok}/{len(records)} tasks succeeded; results in {args.out}; heat map in {plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
