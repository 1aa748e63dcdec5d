"""Seeded batch of random dynamic episodes for the reactive controller (simulated arm and clock).

Each episode (``alpha5_planner.reactive.random_episode``): a random start and goal inside the
joint limits, 1-2 spheres (radius 2-5 cm, 2-8 cm/s) timed to cross the arm's straight joint
path where the arm would be, under the episode rules stated in ``random_episode`` and
docs/reactive.md (geometric clearances, no faster than 0.8 x the arm's sideways escape speed where
the track passes closest, the arm at its start not reached within 1 s). The run is checked independently afterwards over the WHOLE episode
(``reactive.episode_clearance``): the recorded joints densified to 2 mm of arm-point motion with
every sphere where it was at that instant, then the arm standing where the run left it (at the goal,
or held) while the spheres go on until the last one stops. Prints a table for docs/reactive.md and
optionally writes one JSON line per episode.

    python scripts/reactive_batch.py --episodes 100 --seed 0 --out out/reactive_batch.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--episodes", type=int, default=100, help="number of episodes (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first episode; episode k uses seed + k (default 0)")
    ap.add_argument("--timeout", type=float, default=20.0, help="per-episode timeout, simulated seconds (default 20)")
    ap.add_argument("--out", metavar="FILE.jsonl", help="also write one JSON line per episode here")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be at least 1")

    from alpha5_planner import reactive as R
    from alpha5_planner.robot import load_robot

    robot = load_robot()
    rows = []
    out = open(args.out, "w") if args.out else None
    t_start = time.perf_counter()
    for k in range(args.episodes):
        seed = args.seed + k
        ep = R.random_episode(robot, seed)
        t0 = time.perf_counter()
        res = R.simulate(robot, ep.scene, ep.q_start, ep.q_goal, R.ReactiveOptions(timeout=args.timeout))
        wall = time.perf_counter() - t0
        clr = R.episode_clearance(robot, ep.scene, res)  # the whole episode: until every sphere has stopped
        row = {"seed": seed, "outcome": str(res.outcome), "duration": res.duration, "episode_end": max(res.duration, ep.end),
               "replans": res.replans, "holds": len(res.holds), "resumed": res.resumed,
               "held_s": sum(b - a for a, b in res.holds), "clearance": clr, "contact": bool(clr <= 0), "wall_s": wall,
               "compute_p50": res.timing.compute_p50, "compute_p99": res.timing.compute_p99,
               "compute_max": res.timing.compute_max, "message": res.message}
        rows.append(row)
        if out:
            out.write(json.dumps(row) + "\n")
            out.flush()
        if not args.no_progress:
            done = k + 1
            bar = "#" * int(30 * done / args.episodes)
            eta = (time.perf_counter() - t_start) / done * (args.episodes - done)
            sys.stderr.write(f"\r[{bar:<30}] {done}/{args.episodes} {row['outcome']:<18} eta {eta:5.0f} s")
            sys.stderr.flush()
    if not args.no_progress:
        sys.stderr.write("\n")
    if out:
        out.close()

    N = len(rows)
    outcomes = [r["outcome"] for r in rows]
    contacts = sum(r["contact"] for r in rows)
    comp = np.array([[r["compute_p50"], r["compute_p99"], r["compute_max"]] for r in rows]) * 1e3
    with_holds = [r for r in rows if r["holds"]]
    print("| episodes | contacts (whole episode) | reached | held (final) | stopped by timeout | runs with a hold "
          "(resumed) | replans | min clearance |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {N} (seeds {args.seed}..{args.seed + N - 1}) | {contacts} | {outcomes.count('reached') / N:.0%} "
          f"| {outcomes.count('held') / N:.0%} | {outcomes.count('stopped by timeout') / N:.0%} "
          f"| {len(with_holds)} ({sum(r['resumed'] > 0 for r in with_holds)} resumed, {sum(r['resumed'] for r in rows)} "
          f"resumes) | {sum(r['replans'] for r in rows)} in {sum(r['replans'] > 0 for r in rows)} episodes "
          f"| {min(r['clearance'] for r in rows) * 1000:.1f} mm |")
    if contacts:
        print("contacts in seeds: " + ", ".join(f"{r['seed']} ({r['outcome']}, {r['clearance'] * 1000:.1f} mm)"
                                                for r in rows if r["contact"]))
    print(f"per-episode compute [ms]: median p50 {np.median(comp[:, 0]):.2f}, median p99 {np.median(comp[:, 1]):.2f}, "
          f"worst max {comp[:, 2].max():.2f} (budget 10.0 ms at 100 Hz)")
    print(f"wall time {time.perf_counter() - t_start:.0f} s")
    return 1 if contacts else 0


if __name__ == "__main__":
    raise SystemExit(main())
