#!/usr/bin/env python3
"""Benchmark one potential-field iteration against the bare Pinocchio/Coal calls it needs.

Prints the medians and writes them as JSON (default docs/iteration-benchmark.json). Both are
measured in the same run on the same configurations, so the ratio is meaningful on a shared,
noisy machine even when the absolute numbers are not.

With ``--against REF`` it measures the same iteration of another version of the package too (a
git commit, tag or branch of this repository, unpacked with ``git archive`` into a temporary
directory), each version in its own process, both alive at once and taking turns replay by
replay, and prints this tree's median over the other's *per round*: the number to read when the machine's speed is not known
(issue 17's "the same per-iteration cost or better" is this ratio against the code the issue was
written on, ``8c4269c``).

Usage: python scripts/bench_iteration.py [--queries N] [--repeats N] [--seed N] [--out FILE.json]
       python scripts/bench_iteration.py --against 8c4269c [--rounds 3] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# One version's side of --against: a process with PYTHONPATH at that version's tree prepares the
# descents and their fields, says "ready", then replays every descent once per "go" it reads and
# answers with the iterations' times (the loop of benchmark_iteration, the same text for both
# versions, calling each version's own field). Older versions kept the benchmark in
# alpha5_planner.fields.benchmark.
_CHILD = """
import json, math, sys, time
import numpy as np
import pinocchio as pin
try:
    from alpha5_planner.benchmark import iteration as it
except ImportError:
    from alpha5_planner.fields import benchmark as it
from alpha5_planner.fields.potential import pf_field
from alpha5_planner.planners.pf import PFOptions
from alpha5_planner.robot import load_robot

queries, seed = int(sys.argv[1]), int(sys.argv[2])
robot = load_robot()
scene = it.three_obstacle_scene()
runs = it._trajectory_configurations(robot, scene, np.random.default_rng(seed), queries)
o = PFOptions()
fields = [pf_field(robot, scene, path[-1], o) for path in runs]
lo, hi = robot.q_min, robot.q_max
print("ready", flush=True)
for line in sys.stdin:
    if line.strip() != "go":
        break
    times, floor, computed = [], [], []
    for field, path in zip(fields, runs):
        cm = field.collision
        model, data, gm, gd = cm.model, cm.model.createData(), cm.geom_model, pin.GeometryData(cm.geom_model)
        field.state._q_bound = None  # each replay starts cold, as a descent does
        for q in path:
            t0 = time.perf_counter_ns()
            U, g = field.evaluate(q)
            n = math.sqrt(float(g @ g))
            q_next = np.minimum(np.maximum(q - (0.01 / n) * g, lo), hi) if n > 0 else q
            t1 = time.perf_counter_ns()
            times.append(t1 - t0)
            computed.append(field.state.computed)
            t2 = time.perf_counter_ns()
            pin.computeJointJacobians(model, data, q)
            pin.updateGeometryPlacements(model, data, gm, gd)
            pin.computeDistances(gm, gd)
            floor.append(time.perf_counter_ns() - t2)
    print(json.dumps({"times": times, "floor": floor, "computed": computed}), flush=True)
"""


def _unpack(ref: str, into: Path) -> None:
    """``git archive REF`` of this repository into ``into``; a clear error if that is not possible."""
    if not (ROOT / ".git").exists():
        raise SystemExit(f"--against needs a git checkout of the project; {ROOT} is not one")
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", ref], capture_output=True)
    if arch.returncode != 0:
        raise SystemExit(f"--against {ref!r}: not a commit, tag or branch of {ROOT}: {arch.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(into)], input=arch.stdout, check=True)


class _Side:
    """One version's process (see ``_CHILD``)."""

    def __init__(self, tree: Path, args):
        self.tree = tree
        env = dict(os.environ, PYTHONPATH=str(tree))
        self.proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(args.queries), str(args.seed)], cwd=tree, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if self.proc.stdout.readline().strip() != "ready":
            self._fail()

    def _fail(self):
        self.proc.kill()
        raise SystemExit(f"the iteration benchmark failed in {self.tree}:\n{self.proc.stderr.read()[-2000:]}")

    def replay(self) -> dict:
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            self._fail()
        return json.loads(line)

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(timeout=30)


def against(args) -> int:
    """This tree's iteration and ``args.against``'s: both processes alive at once, taking turns.

    Each round replays every descent ``--repeats`` times per version, alternating replay by replay
    (ABBA order, so neither version always goes first); a round's ratio is this tree's median over
    the other's in that round. The floors (bare Pinocchio + Coal calls, the same in both versions)
    show that both met the same machine.
    """
    p50 = lambda x: float(np.median(x)) / 1000.0  # noqa: E731
    rounds = []
    with tempfile.TemporaryDirectory(prefix="a5-iter-") as tmp:
        _unpack(args.against, Path(tmp))
        other, this = _Side(Path(tmp), args), _Side(ROOT, args)
        try:
            for i in range(args.rounds):
                got = {"this": {"times": [], "floor": [], "computed": []}, "other": {"times": [], "floor": [], "computed": []}}
                for k in range(args.repeats):
                    order = (("other", other), ("this", this)) if k % 2 == 0 else (("this", this), ("other", other))
                    for name, side in order:
                        rep = side.replay()
                        for key in got[name]:
                            got[name][key] += rep[key]
                row = {name: {"pf_iteration_us_p50": p50(g["times"]), "pf_iteration_us_p95": float(np.percentile(g["times"], 95)) / 1000.0,
                              "floor_iteration_us_p50": p50(g["floor"]), "computed_pairs_mean": float(np.mean(g["computed"])),
                              "iterations": len(g["times"])} for name, g in got.items()}
                row["ratio_p50"] = row["this"]["pf_iteration_us_p50"] / row["other"]["pf_iteration_us_p50"]
                rounds.append(row)
                o, t = row["other"], row["this"]
                print(f"round {i + 1}: {args.against} {o['pf_iteration_us_p50']:6.1f} us, this tree {t['pf_iteration_us_p50']:6.1f} us p50 "
                      f"({row['ratio_p50']:.2f}x; floors {o['floor_iteration_us_p50']:.1f} and {t['floor_iteration_us_p50']:.1f} us; "
                      f"pairs computed {o['computed_pairs_mean']:.2f} and {t['computed_pairs_mean']:.2f}; "
                      f"p95 {o['pf_iteration_us_p95']:.0f} and {t['pf_iteration_us_p95']:.0f} us)")
        finally:
            other.close()
            this.close()
    ratios = [r["ratio_p50"] for r in rounds]
    print(f"this tree / {args.against}, one iteration p50, per round: {min(ratios):.2f}-{max(ratios):.2f}"
          f" ({'the same or better in every round' if max(ratios) <= 1.0 else 'slower in some round'})")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"against": args.against, "date": time.strftime("%Y-%m-%d"),
                                              "machine": platform.processor() or platform.machine(),
                                              "queries": args.queries, "repeats": args.repeats, "seed": args.seed,
                                              "rounds": rounds, "ratio_p50": ratios}, indent=1))
        print(f"wrote {args.out}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--queries", type=int, default=8, help="pf descents whose configurations are replayed (default 8)")
    p.add_argument("--repeats", type=int, default=5, help="replays of each descent (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random queries (default 0)")
    p.add_argument("--out", default=None,
                   help="JSON file to write (default docs/iteration-benchmark.json; with --against, none unless given)")
    p.add_argument("--against", metavar="REF", default=None,
                   help="also measure this git commit/tag/branch of the project, interleaved, and print the ratio per round")
    p.add_argument("--rounds", type=int, default=3, help="with --against: rounds, each runs both versions once (default 3)")
    args = p.parse_args(argv)
    for name in ("queries", "repeats", "rounds"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    if args.against:
        return against(args)
    args.out = args.out or str(ROOT / "docs" / "iteration-benchmark.json")
    from alpha5_planner.benchmark.iteration import benchmark_iteration

    r = benchmark_iteration(queries=args.queries, repeats=args.repeats, seed=args.seed)
    r["machine"] = platform.processor() or platform.machine()
    r["date"] = time.strftime("%Y-%m-%d")
    print(f"one pf iteration       p50 {r['pf_iteration_us_p50']:7.2f} us   (p95 {r['pf_iteration_us_p95']:.1f} us)")
    print(f"floor, all {r['pairs']} pairs     p50 {r['floor_iteration_us_p50']:7.2f} us")
    print(f"floor, computed pairs  p50 {r['floor_active_us_p50']:7.2f} us")
    print(f"ratio pf / floor       {r['ratio_to_floor']:.2f}   (target <= 3; against an older version: --against REF)")
    print(f"pairs computed per iteration {r['computed_pairs_mean']:.2f} of {r['pairs']}, inside a cutoff {r['active_pairs_mean']:.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(r, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
