#!/usr/bin/env python3
"""Run every experiment of the thesis's chapter 4 with the thesis preset and with pf.

Writes a results table (case, method, outcome, iterations, final error, clearance, time) next to
what the thesis reported, as Markdown, CSV and JSON, and the thesis's figures as PNG (joint values
against the goal, distance of each frame to its target, 3D end-effector trace with the obstacle).

Usage: python scripts/thesis_experiments.py [--out DIR] [--seeds N] [--no-figures] [--quick]

  --out DIR      where the table and figures go (default docs/thesis-reproduction/)
  --seeds N      repeats (seeds 0..N-1) of the random-walk experiments (default 5)
  --no-figures   skip the PNGs
  --quick        one seed, no 10000-step runs (for a smoke test)
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from alpha5_planner.collision import CollisionModel  # noqa: E402
from alpha5_planner.planning import plan  # noqa: E402
from alpha5_planner.robot import load_robot  # noqa: E402
from alpha5_planner.scene import Scene, thesis_scene  # noqa: E402

D = np.radians
PATH_A = ((60, 100, 60, 0), (220, 110, 115, 0))
PATH_B = ((150, 90, 80, 0), (10, 190, 100, 0))
PATH_44 = ((5, 90, 125, 0), (5, 195, 66, 0))
OBSTACLE = (0.0, -0.02, 0.293)
OBSTACLE_MOVED = (-0.23, -0.02, 0.293)
GAIN_SETS = ((1, 1, 1, 1), (10, 1, 1, 1), (1, 10, 1, 1), (1, 1, 10, 1), (1, 1, 1, 10))


@dataclass(frozen=True)
class Case:
    test: str
    name: str
    method: str
    query: tuple
    obstacle: tuple | None
    options: dict | None
    thesis: str  # what the thesis reported
    seed: int = 0


THESIS_METHODS = ("thesis", "thesis-walk", "thesis-wolfe", "thesis-wolfe-as-published")


def _both(case: Case) -> list[Case]:
    """A thesis case with the thesis's own setting (limits none) first, then clipped to the limits."""
    if case.method not in THESIS_METHODS:
        return [case]
    out = []
    for lim in ("none", "clip"):
        opts = dict(case.options or {})
        opts["limits"] = lim
        out.append(Case(case.test, case.name, case.method, case.query, case.obstacle, opts, case.thesis, case.seed))
    return out


def cases(seeds: int, quick: bool) -> list[Case]:
    out: list[Case] = []
    for label, query, reported in (("A", PATH_A, "not reached, stuck before step 400, base 180 deg off"),
                                   ("B", PATH_B, None)):
        for g in GAIN_SETS:
            gs = "".join(str(x) for x in g) if max(g) < 10 else ",".join(str(x) for x in g)
            rep = reported
            if label == "B":
                rep = {(1, 10, 1, 1): "reached in 373 steps", (1, 1, 10, 1): "reached in 411 steps"}.get(g, "not reached (local minimum)")
            out.append(Case("4.1", f"path {label}, gains {gs}", "thesis", query, None, {"gains": tuple(map(float, g))}, rep))
            out.append(Case("4.1", f"path {label}, gains {gs}", "pf", query, None, {"joint_weights": tuple(map(float, g))}, rep))
    walk_seeds = range(1 if quick else seeds)
    for label, query in (("A", PATH_A), ("B", PATH_B)):
        for s in walk_seeds:
            out.append(Case("4.2", f"path {label}, walk 1 deg, seed {s}", "thesis-walk", query, None,
                            {"walk_step": float(D(1.0))}, "not reached (walks move the end effector up to 5 cm)", s))
        if not quick:
            for s in walk_seeds:
                out.append(Case("4.2", f"path {label}, walk 4 deg, 10000 steps, seed {s}", "thesis-walk", query, None,
                                {"walk_step": float(D(4.0)), "max_iterations": 10000},
                                "1 success in 537 steps in several repeats" if label == "B" else "-", s))
        out.append(Case("4.2", f"path {label}", "pf", query, None, None, "(walk not needed)"))
    out.append(Case("4.3", "constant step 0.01", "thesis", PATH_44, None, None, "reached in 215 steps"))
    for a0 in (1.0, 0.1):
        out.append(Case("4.3", f"Wolfe, alpha0 = {a0}", "thesis-wolfe", PATH_44, None, {"alpha0": a0},
                        "broken: alpha never changed from alpha0"))
        out.append(Case("4.3", f"Wolfe as published, alpha0 = {a0}, 100 iterations", "thesis-wolfe-as-published", PATH_44, None,
                        {"alpha0": a0, "max_iterations": 100},
                        "alpha stays at alpha0, loop spins to its 100-cycle cap, large jumps, not reached"))
        out.append(Case("4.3", f"Wolfe as published, alpha0 = {a0}, 100 iterations, alpha not written back", "thesis-wolfe-as-published",
                        PATH_44, None, {"alpha0": a0, "max_iterations": 100, "published_write_back": False},
                        "alpha stays at alpha0, loop spins to its 100-cycle cap, large jumps, not reached"))
    out.append(Case("4.3", "Wolfe (capped)", "pf", PATH_44, None, None, "-"))
    for method in ("thesis", "pf"):
        out.append(Case("4.4", "no obstacle", method, PATH_44, None, None, "reached in 215 steps"))
    for obstacle, where, reported in ((OBSTACLE, "(0, -0.02, 0.293)", "avoided, stuck in a local minimum"),
                                      (OBSTACLE_MOVED, "(-0.23, -0.02, 0.293)", "reached in 681 steps")):
        out.append(Case("4.4", f"obstacle {where}", "thesis", PATH_44, obstacle, None, reported))
        if obstacle == OBSTACLE:
            for s in walk_seeds:
                out.append(Case("4.4", f"obstacle {where}, walk 1 deg, seed {s}", "thesis-walk", PATH_44, obstacle,
                                {"walk_step": float(D(1.0))}, "avoided, stuck (walk did not help)", s))
            # the 4.4 contradiction: the text names the Wolfe path, the printed q_s, q_f are path A's
            out.append(Case("4.4", f"path A, obstacle {where}", "thesis", PATH_A, obstacle, None,
                            "(4.4 prints path A's q_s and q_f, but calls it the Wolfe path)"))
        out.append(Case("4.4", f"obstacle {where}", "pf", PATH_44, obstacle, None, reported))
        out.append(Case("4.4", f"obstacle {where}", "auto", PATH_44, obstacle, None, reported))
    return [c for case in out for c in _both(case)]


def first_rises(potential, rises: int = 3) -> int | None:
    """Iteration at which U had risen ``rises`` times (the thesis's detector), or None."""
    up = np.flatnonzero(np.diff(np.asarray(potential)) > 0)
    return int(up[rises - 1] + 1) if len(up) >= rises else None


def walk_displacements(robot, result, walk_step: float) -> list[float]:
    """End-effector displacement [m] of each random walk (4 steps of +-walk_step on every joint)."""
    from alpha5_planner.plots import frame_traces

    path = np.asarray(result.path)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    is_walk = np.isclose(steps, 2 * walk_step, rtol=1e-6)  # 4 joints +-q_v: |dq| = 2 q_v
    out, i = [], 0
    while i < len(is_walk):
        if is_walk[i]:
            j = i
            while j < len(is_walk) and is_walk[j] and j - i < 4:
                j += 1
            ee = frame_traces(robot, [path[i], path[j]], ("ee",))["ee"]
            out.append(float(np.linalg.norm(ee[1] - ee[0])))
            i = j
        else:
            i += 1
    return out


def run_case(robot, case: Case) -> tuple[dict, object, Scene]:
    scene = thesis_scene(case.obstacle) if case.obstacle else Scene()
    q0, q1 = D(case.query[0]), D(case.query[1])
    r = plan(robot, scene, q0, q1, method=case.method, options=case.options, seed=case.seed)
    real_model = CollisionModel(robot, scene)
    inside = all(robot.within_limits(q) for q in r.path)
    if inside:
        clearance = real_model.check_path(r.path, resolution=0.002, margin=-np.inf).min_distance
    else:  # outside the travel: the distances at the vertices (0.01 rad apart) without the limit check
        clearance = min(real_model.distances(q).min_distance for q in r.path)
    excess = np.maximum(np.maximum(robot.q_min - r.path, r.path - robot.q_max), 0.0).max(axis=0)
    alphas = r.extras.get("alphas")
    limits = (case.options or {}).get("limits", "-")
    end = r.path[-1]
    at_limit = [robot.joint_names[j] for j in range(4)  # joints that moved and end on a limit
                if (abs(end[j] - robot.q_min[j]) < 1e-9 or abs(end[j] - robot.q_max[j]) < 1e-9) and np.ptp(r.path[:, j]) > 1e-9]
    walk = (case.options or {}).get("walk_step")
    disp = walk_displacements(robot, r, walk) if walk else []
    row = {
        "test": case.test,
        "case": case.name,
        "method": case.method,
        "limits": limits,
        "status": r.status.value,
        "success": r.success,
        "iterations": int(r.iterations),
        "final_error_deg": float(np.degrees(np.linalg.norm(r.path[-1] - q1))),
        "base_error_deg": float(np.degrees(abs(r.path[-1][0] - q1[0]))),
        "clearance_real_mm": float(clearance * 1000),
        "outside_limits_deg": float(np.degrees(excess.max())),
        "at_limit": "+".join(at_limit) or "-",
        "first_stuck": r.extras.get("first_minimum"),
        "first_rise3": first_rises(r.potential) if r.potential is not None else None,
        "final_deg": [round(float(x), 3) for x in np.degrees(end)],
        "walk_ee_max_mm": float(max(disp) * 1000) if disp else None,
        "walk_ee_median_mm": float(np.median(disp) * 1000) if disp else None,
        "ls_cycles_mean": float(np.mean(r.extras["cycles"])) if r.extras.get("cycles") is not None else None,
        "walks": len(r.extras.get("walks", []) or []),
        "distinct_steps": int(len(set(np.round(alphas, 6)))) if alphas is not None and len(alphas) else 0,
        "path_length_rad": float(np.linalg.norm(np.diff(r.path, axis=0), axis=1).sum()),
        "time_s": float(r.time_s),
        "thesis": case.thesis,
        "seed": case.seed,
    }
    return row, r, scene


def slug_of(case: Case) -> str:
    lim = (case.options or {}).get("limits")
    slug = f"{case.test}-{case.method}-{case.name}" + (f"-limits_{lim}" if lim else "")
    for a, b in ((" ", "_"), (",", ""), ("(", ""), (")", ""), ("=", ""), (".", "_")):
        slug = slug.replace(a, b)
    return slug


def markdown(rows: list[dict]) -> str:
    head = ("| test | case | method | limits | outcome | iterations | first stuck (monitor / U rose 3x) | final error [deg] | "
            "base error [deg] | ends at limit | outside limits [deg] | path length [rad] | clearance, real arm [mm] | time [ms] | the thesis reported |\n")
    head += "|---|---|---|---|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---|\n"
    lines = []
    for r in rows:
        outcome = r["status"] + (f" ({r['walks']} walks)" if r["walks"] else "")
        stuck = f"{r['first_stuck'] if r['first_stuck'] is not None else '-'} / {r['first_rise3'] if r['first_rise3'] is not None else '-'}"
        lines.append(
            f"| {r['test']} | {r['case']} | {r['method']} | {r['limits']} | {outcome} | {r['iterations']} | {stuck} | {r['final_error_deg']:.1f} | "
            f"{r['base_error_deg']:.1f} | {r['at_limit']} | {r['outside_limits_deg']:.1f} | {r['path_length_rad']:.2f} | "
            f"{r['clearance_real_mm']:.1f} | {r['time_s'] * 1000:.0f} | {r['thesis']} |"
        )
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "thesis-reproduction", help="output folder")
    p.add_argument("--seeds", type=int, default=5, help="repeats of the random-walk experiments (default 5)")
    p.add_argument("--no-figures", action="store_true", help="do not write PNG figures")
    p.add_argument("--quick", action="store_true", help="one seed and no 10000-step runs")
    args = p.parse_args(argv)
    robot = load_robot()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    figures = []
    all_cases = cases(args.seeds, args.quick)
    for case in tqdm(all_cases, desc="thesis experiments", unit="case"):
        row, result, scene = run_case(robot, case)
        row.pop("time_s_raw", None)
        rows.append(row)
        if not args.no_figures and case.seed == 0 and "walk 4" not in case.name:
            from alpha5_planner.plots import plot_plan

            from alpha5_planner.thesis.plots import plot_descent, plot_front_view

            slug = slug_of(case)
            what = f"test {case.test}, {case.name}: {case.method}" + (f", limits {row['limits']}" if row["limits"] != "-" else "")
            png = plot_plan(robot, result, scene, args.out / f"{slug}.png", title=f"{what}, {result.status.value}")
            figures.append(png.name)
            if case.method in THESIS_METHODS and row["limits"] == "none":  # the thesis's own setting
                png = plot_descent(result, args.out / "descent" / f"{slug}.png", title=f"{what}: U, Delta U, alpha",
                                   first_stuck=row["first_stuck"])
                figures.append(png.name)
            if case.test == "4.4" and case.obstacle is not None and case.method in ("thesis", "pf", "auto") and row["limits"] != "clip":
                png = plot_front_view(robot, result, scene, args.out / "front" / f"{slug}.png", title=f"{what} (front view, figure 5.43)")
                figures.append(png.name)
    (args.out / "results.md").write_text(markdown(rows))
    (args.out / "results.json").write_text(json.dumps(rows, indent=1))
    with open(args.out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(markdown(rows))
    print(f"wrote {args.out / 'results.md'}, results.csv, results.json and {len(figures)} figures")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
