"""``alpha5 demo``: the main job. The thesis's obstacle case (test 4.4), planned three ways.

The point obstacle at (0, -0.02, 0.293) m between 5,90,125,0 and 5,195,66,0 deg: the thesis's
planner avoided it and got stuck; ``pf`` (real link volume) gets stuck too; ``auto`` solves it.
Writes ``out/demo.png`` (the three end-effector traces), ``out/demo_auto.png`` (the thesis's
figures of the auto plan), ``out/plan.json`` and ``out/trajectory.csv`` (50 Hz, rated speeds).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ._common import seed_int

def add_arguments(parser) -> None:
    parser.add_argument("--out", default="out", help="folder for the demo's outputs (default: out/)")
    parser.add_argument("--seed", type=seed_int, default=0, help="random seed, a whole number >= 0 (default 0)")


def run(args) -> int:
    from ..planning.core import plan, timed_trajectory
    from ..plots import plot_plan, plot_traces
    from ..robot import load_robot
    from ..scene import thesis_scene

    from ..exceptions import ConfigurationError

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigurationError(f"--out {str(out)!r} is a file; the demo writes into a folder")
    out.mkdir(parents=True, exist_ok=True)
    from ..warmup import warm_up

    robot = load_robot()
    # compiled before any planner's clock starts: on an empty cache the compile alone (10-30 s
    # under load) used to count against auto's 10 s limit and fail the demo
    print("loading the compiled kernels (compiling them on a fresh install) before any clock starts ...", flush=True)
    print(f"  kernels ready in {warm_up(robot):.1f} s (not counted in any planning time below)")
    scene = thesis_scene((0.0, -0.02, 0.293))
    q_start, q_goal = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([5.0, 195.0, 66.0, 0.0])
    print("The thesis's test 4.4: point obstacle at (0, -0.02, 0.293) m, 5,90,125,0 -> 5,195,66,0 deg")
    results = {}
    for method in ("thesis", "pf", "auto"):
        r = plan(robot, scene, q_start, q_goal, method=method, seed=args.seed)
        results[method] = r
        print(f"  {method:7s} {r.status.value:15s} {r.iterations:5d} it {r.time_s * 1000:8.1f} ms planning  {r.message}")
        print(f"          {r.clearance_text()}")
    print("  (ms planning: the planner's own time, compiling excluded; clearances on the real arm along each densified\n"
          "   path; self = between two links of the arm)")
    auto = results["auto"]
    print(f"wrote {plot_traces(robot, results, scene, out / 'demo.png', 'test 4.4: end-effector traces')}")
    print(f"wrote {plot_plan(robot, auto, scene, out / 'demo_auto.png')}")
    (out / "plan.json").write_text(json.dumps(auto.to_json(), indent=1))
    print(f"wrote {out / 'plan.json'}")
    if auto.success:
        traj, how = timed_trajectory(robot, scene, auto.path, rate_hz=50.0)
        traj.sample(50.0).to_csv(out / "trajectory.csv")
        print(f"wrote {out / 'trajectory.csv'}: {traj.duration:.2f} s at 50 Hz within the rated speeds ({how})")
    return 0 if auto.success else 1
