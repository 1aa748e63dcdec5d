"""50 random dead fish on the floor of each example scene: pick each, check each outcome.

    python scripts/pick_batch.py [--n 50] [--seed 2026] [--out docs/pick-batch.json]

Fish lie on the floor (centre 1 mm above radius) where the jaw tip reaches (the reach map at the
fish's height; in examples/tank.toml it reaches nowhere that low, so there they lie anywhere
within the arm's reach). Every outcome is checked independently (alpha5_planner.task.pick_batch):
a fish with a collision-free grasp must be picked and dropped, with the whole timed trajectory
passing the dense check (arm and carried fish), the grip point within 5 mm of the grasp point,
the jaws open on the approach and closed on the carry; every other fish has its reason. Prints
and records the success rate and the median task time (planning + execution).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from alpha5_planner.task.pick_batch import random_floor_fish, run_batch
from alpha5_planner.robot import load_robot
from alpha5_planner.scene import Scene

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="fish per scene (default 50)")
    ap.add_argument("--seed", type=int, default=2026, help="seed of the fish placement (default 2026)")
    ap.add_argument("--scenes", nargs="+", default=["examples/pick_pipes.toml", "examples/tank.toml"])
    ap.add_argument("--out", default=None, help="write the summary JSON here (e.g. docs/pick-batch.json)")
    args = ap.parse_args(argv)
    robot = load_robot()
    report = {"n": args.n, "seed": args.seed, "machine": platform.processor() or platform.machine(), "scenes": []}
    bad = 0
    for name in args.scenes:
        scene = Scene.from_toml(ROOT / name)
        fish = random_floor_fish(robot, scene, args.n, np.random.default_rng(args.seed))
        t0 = time.perf_counter()
        b = run_batch(robot, scene, fish, scene.drop, progress=True)
        s = b.summary()
        s["file"], s["wall_s"] = name, time.perf_counter() - t0
        report["scenes"].append(s)
        bad += len(s["problems"])
        print(f"{name}: {s['picked']} of {s['fish']} picked; {s['graspable']} had a collision-free grasp; "
              f"success rate {s['success_rate_of_graspable']:.0%} of those; median task "
              f"{s['median_task_s']:.1f} s (planning {s['median_planning_s']:.2f} s + execution "
              f"{s['median_execution_s']:.1f} s); outcomes {s['outcomes']}; problems {len(s['problems'])}")
        for p in s["problems"]:
            print("  PROBLEM", p)
    if args.out:
        def clean(v):  # NaN (nothing picked) as null: strict JSON
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, list):
                return [clean(x) for x in v]
            return None if isinstance(v, float) and v != v else v

        Path(args.out).write_text(json.dumps(clean(report), indent=1, default=float))
        print(f"wrote {args.out}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
