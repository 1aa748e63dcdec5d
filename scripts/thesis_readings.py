#!/usr/bin/env python3
"""Search the plausible readings of the thesis for its three successes this reproduction misses.

The thesis reports path B (q_s = 150, 90, 80, 0 deg; q_f = 10, 190, 100, 0 deg) reached with
gains 1,10,1,1 in 373 steps and with 1,1,10,1 in 411, and one success of the 4-degree random walk
(10000 steps) in 537. Its text leaves open: which frames carry the attraction and in what order
the gains apply to them (its "joint i" may be DH frame i, or i-1, or the end point), the
quadratic-to-conic distance d, and whether and how the step meets the joint limits. This script
runs every combination of

- frames:  dh1-dh4 (the reproduction) | dh2-dh4 + ee | base-dh3 (frame i-1) | dh1-dh3 + ee | dh2-dh4 + jaw tip
- gains:   in frame order | reversed
- d:       0.02, 0.05, 0.1, 0.2, 1 m
- limits:  none (the thesis) | step then clip | clip the direction then step (projected)

with the thesis's descent (normalised gradient, alpha = 0.01 rad, success at |q - q_f| < 2 deg,
1000 steps), and the 4-degree walk (limits none and clip, --walk-seeds seeds, 10000 steps) on the
reproduction's reading. It prints and writes docs/thesis-reproduction/readings.{md,json}: every
reading tried, and which reproduce a success (and with how many steps).

Usage: python scripts/thesis_readings.py [--out DIR] [--walk-seeds N] [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from alpha5_planner.collision import CollisionModel  # noqa: E402
from alpha5_planner.fields.potential import PotentialField, point_attraction, thesis_arm_geometry  # noqa: E402
from alpha5_planner.planning import plan  # noqa: E402
from alpha5_planner.robot import load_robot  # noqa: E402
from alpha5_planner.scene import Scene  # noqa: E402
from alpha5_planner.search.descent import DescentSettings, descend  # noqa: E402

D = np.radians
PATH_B = (D([150, 90, 80, 0]), D([10, 190, 100, 0]))
FRAMES = {
    "dh1-dh4": ("dh1", "dh2", "dh3", "dh4"),
    "dh2-dh4+ee": ("dh2", "dh3", "dh4", "ee"),
    "base-dh3": ("base_link", "dh1", "dh2", "dh3"),
    "dh1-dh3+ee": ("dh1", "dh2", "dh3", "ee"),
    "dh2-dh4+jaw_tip": ("dh2", "dh3", "dh4", "jaw_tip"),
}
GAINS = {"1,10,1,1": ((1, 10, 1, 1), 373), "1,1,10,1": ((1, 1, 10, 1), 411)}
DS = (0.02, 0.05, 0.1, 0.2, 1.0)
LIMITS = {"none": "none", "step then clip": "clip", "projected direction": "project"}


def run(robot, frames, gains, d, limits):
    q0, q1 = PATH_B
    collision = CollisionModel(robot, Scene(), self_collision=False, arm_geometry=thesis_arm_geometry(robot))
    field = PotentialField(collision, [point_attraction(robot, frames, gains, q1, d)])
    out = descend(field, q0, q1, robot.q_min, robot.q_max, DescentSettings(limits=limits, max_iterations=1000),
                  np.random.default_rng(0))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "thesis-reproduction", help="output folder")
    ap.add_argument("--walk-seeds", type=int, default=20, help="seeds of the 4-degree walk (default 20)")
    ap.add_argument("--quick", action="store_true", help="d = 1 m only, 2 walk seeds")
    args = ap.parse_args(argv)
    robot = load_robot()
    ds = (1.0,) if args.quick else DS
    rows = []
    combos = list(itertools.product(FRAMES, ("frame order", "reversed"), ds, LIMITS, GAINS))
    for fname, order, d, lname, gname in tqdm(combos, desc="readings", unit="run"):
        g, reported = GAINS[gname]
        gains = tuple(map(float, g if order == "frame order" else g[::-1]))
        o = run(robot, FRAMES[fname], gains, d, LIMITS[lname])
        end = o.path[-1]
        rows.append({"frames": fname, "gain order": order, "d": d, "limits": lname, "gains": gname, "thesis_steps": reported,
                     "status": o.status, "iterations": o.iterations,
                     "final_error_deg": float(np.degrees(np.linalg.norm(end - PATH_B[1]))),
                     "base_error_deg": float(np.degrees(abs(end[0] - PATH_B[1][0])))})
    walk_seeds = 2 if args.quick else args.walk_seeds
    walks = []
    for lim in ("none", "clip"):
        for s in tqdm(range(walk_seeds), desc=f"4-degree walk, limits {lim}", unit="seed"):
            r = plan(robot, None, *PATH_B, method="thesis-walk",
                     options={"walk_step": float(D(4.0)), "max_iterations": 10000, "limits": lim}, seed=s)
            walks.append({"limits": lim, "seed": s, "status": r.status.value, "iterations": r.iterations,
                          "walks": len(r.extras["walks"]),
                          "final_error_deg": float(np.degrees(np.linalg.norm(r.path[-1] - PATH_B[1])))})
    hits = [r for r in rows if r["status"] == "success"]
    lines = [f"{len(rows)} readings of the thesis's descent tried on path B ({len(FRAMES)} frame sets x 2 gain orders x "
             f"{len(ds)} d x {len(LIMITS)} limit handlings x {len(GAINS)} gain sets); {len(hits)} reach the goal.", ""]
    if hits:
        lines += ["| frames | gain order | d [m] | limits | gains | steps (thesis) | base error [deg] |", "|---|---|---:|---|---|---:|---:|"]
        lines += [f"| {r['frames']} | {r['gain order']} | {r['d']} | {r['limits']} | {r['gains']} | {r['iterations']} ({r['thesis_steps']}) | {r['base_error_deg']:.1f} |"
                  for r in hits]
        lines.append("")
    base180 = sum(abs(r["base_error_deg"] - 180) < 5 for r in rows)
    lines.append(f"{base180} of {len(rows)} readings end with the base within 5 deg of the goal's + 180 deg.")
    lines.append("")
    wins = [w for w in walks if w["status"] == "success"]
    lines.append(f"4-degree walk, 10000 steps: {len(wins)} successes in {len(walks)} runs "
                 f"({walk_seeds} seeds x limits none, clip)" + (": " + ", ".join(f"limits {w['limits']} seed {w['seed']} in {w['iterations']} steps" for w in wins) if wins else "."))
    lines += ["", "Every reading tried:", "", "| frames | gain order | d [m] | limits | gains | outcome | steps | final error [deg] | base error [deg] |",
              "|---|---|---:|---|---|---|---:|---:|---:|"]
    lines += [f"| {r['frames']} | {r['gain order']} | {r['d']} | {r['limits']} | {r['gains']} | {r['status']} | {r['iterations']} | {r['final_error_deg']:.1f} | {r['base_error_deg']:.1f} |"
              for r in rows]
    md = "\n".join(lines) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "readings.md").write_text(md)
    (args.out / "readings.json").write_text(json.dumps({"readings": rows, "walks": walks}, indent=1))
    print("\n".join(lines[:12 + len(hits)]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
