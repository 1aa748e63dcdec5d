#!/usr/bin/env python3
"""The thesis's 180-degree base error, computed: where each run ends, which limit holds it, the
field's gradient there, and U over the base angle and the shoulder.

For paths A and B (gains 1,1,1,1) with the thesis's setting (limits none) and clipped to the
limits, it prints and writes (docs/thesis-reproduction/base-error.{md,json} and basin-*.png):

- the end configuration, the joints on a limit, U and |grad U| there; with clipping the gradient
  projected on the feasible box (zero at a constrained stationary point), without clipping the
  gradient at the centre of the last 100 iterates (the fixed-step descent oscillates around it);
- each DH frame's distance to its target at the end, and at the goal's over-arm IK twin;
- U over (base, shoulder) with the elbow and wrist fixed where the run ends, with the run's path.

Usage: python scripts/thesis_base_error.py [--out DIR] [--no-figures]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from alpha5_planner.fields.potential import THESIS_FRAMES, thesis_field  # noqa: E402
from alpha5_planner.kinematics import Kinematics, datasheet_ik  # noqa: E402
from alpha5_planner.planning import plan  # noqa: E402
from alpha5_planner.robot import load_robot  # noqa: E402

D = np.radians
PATHS = {"A": ((60, 100, 60, 0), (220, 110, 115, 0)), "B": ((150, 90, 80, 0), (10, 190, 100, 0))}


def frame_errors(robot, q, q_goal) -> dict[str, float]:
    kin = Kinematics(robot)
    kin.update(q_goal, check=False)
    tgt = {f: kin.frame_position(f).copy() for f in (*THESIS_FRAMES, "ee")}
    kin.update(q, check=False)
    return {f: float(np.linalg.norm(kin.frame_position(f) - tgt[f]) * 1000) for f in tgt}


def projected_gradient(g, q, lo, hi) -> np.ndarray:
    """The gradient with the components that push into an active bound removed."""
    g = g.copy()
    g[(q <= lo + 1e-9) & (g > 0)] = 0.0  # descent direction -g points below the lower bound
    g[(q >= hi - 1e-9) & (g < 0)] = 0.0
    return g


def analyse(robot, label, limits):
    qs, qg = D(PATHS[label][0]), D(PATHS[label][1])
    r = plan(robot, None, qs, qg, method="thesis", options={"limits": limits})
    field = thesis_field(robot, None, qg)
    end = r.path[-1]
    U_end, g_end = field.evaluate(end)
    if limits == "clip":
        centre = end
        g_c = projected_gradient(g_end, end, robot.q_min, robot.q_max)
    else:
        centre = r.path[-100:].mean(axis=0)
        g_c = field.gradient(centre)
    active = [robot.joint_names[j] + (" (max)" if abs(end[j] - robot.q_max[j]) < 1e-9 else " (min)")
              for j in range(3) if abs(end[j] - robot.q_min[j]) < 1e-9 or abs(end[j] - robot.q_max[j]) < 1e-9]
    outside = [f"{robot.joint_names[j]} {np.degrees(end[j]):.1f} deg (travel {np.degrees(robot.q_min[j]):.0f}..{np.degrees(robot.q_max[j]):.0f})"
               for j in range(3) if end[j] < robot.q_min[j] - 1e-9 or end[j] > robot.q_max[j] + 1e-9]
    base_turn = float(np.degrees(end[0] - qs[0]))
    return r, {
        "path": label, "limits": limits, "status": r.status.value, "iterations": r.iterations,
        "end_deg": np.degrees(end).round(2).tolist(), "centre_deg": np.degrees(centre).round(2).tolist(),
        "base_error_deg": float(np.degrees(abs(end[0] - qg[0]))), "base_travel_deg": base_turn,
        "on_limit": active, "outside_travel": outside,
        "U_end": float(U_end), "U_goal": float(field.value(qg)),
        "grad_norm_end": float(np.linalg.norm(g_end)), "grad_norm_stationary_test": float(np.linalg.norm(g_c)),
        "grad_stationary_test": g_c.round(6).tolist(),
        "frame_error_mm": frame_errors(robot, end, qg),
    }


def twin(robot, label):
    """The goal's other datasheet-IK branch for the same end point, and its frame errors."""
    qg = D(PATHS[label][1])
    kin = Kinematics(robot).update(qg, check=False)
    sols = datasheet_ik(kin.frame_position("ee"), wrist=qg[3], robot=robot, all_solutions=True)
    out = []
    for s in sols:
        q = np.asarray(s.q, dtype=float)
        if abs(q[0] - qg[0]) < 1e-6 and np.allclose(q, qg, atol=1e-6):
            continue
        f = thesis_field(robot, None, qg)
        out.append({"q_deg": np.degrees(q).round(1).tolist(), "frame_error_mm": frame_errors(robot, q, qg),
                    "U": float(f.value(q)), "grad_norm": float(np.linalg.norm(f.gradient(q)))})
    return out


def basin(robot, label, result, limits, out: Path):
    from alpha5_planner.thesis.plots import plot_basin

    qs, qg = D(PATHS[label][0]), D(PATHS[label][1])
    field = thesis_field(robot, None, qg)
    end = result.path[-1]
    b = np.linspace(-30, 390, 85)
    s = np.linspace(-20, 280, 61)
    U = np.empty((len(s), len(b)))
    for i, sh in enumerate(s):
        for j, ba in enumerate(b):
            U[i, j] = field.value(np.array([D(ba), D(sh), end[2], end[3]]))
    p = np.degrees(result.path[:, :2])
    marks = {"start": (np.degrees(qs[0]), np.degrees(qs[1]), "w^"), "goal": (np.degrees(qg[0]), np.degrees(qg[1]), "r*"),
             "end": (p[-1, 0], p[-1, 1], "kx")}
    lim = ((np.degrees(robot.q_min[0]), np.degrees(robot.q_max[0])), (np.degrees(robot.q_min[1]), np.degrees(robot.q_max[1])))
    return plot_basin(b, s, U, out, paths={f"path {label} (limits {limits})": p}, marks=marks, limits=lim,
                      title=f"path {label}, limits {limits}: U over base and shoulder, elbow {np.degrees(end[2]):.1f} deg (its end value)")


def walk_reach(robot, label, limits="none", q_v_deg=1.0, steps=4, seed=0):
    """End-effector displacement of the thesis's random walk on path ``label``: measured per walk in
    the run, the spread of the trace once walking, and over every outcome of one walk at the run's
    first walk configuration (net +-2k q_v per joint, binomial probabilities)."""
    import itertools
    from math import comb

    from alpha5_planner.plots import frame_traces

    qs, qg = D(PATHS[label][0]), D(PATHS[label][1])
    q_v = D(q_v_deg)
    r = plan(robot, None, qs, qg, method="thesis-walk", options={"limits": limits, "walk_step": float(q_v)}, seed=seed)
    path = r.path
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)
    walk_idx = np.flatnonzero(np.isclose(step, 2 * q_v, rtol=1e-6))
    if len(walk_idx) == 0:
        return {"path": label, "limits": limits, "walks": 0}
    starts = [i for i in walk_idx if i - 1 not in walk_idx]
    ee = frame_traces(robot, path, ("ee",))["ee"]
    per_walk = [float(np.linalg.norm(ee[i + steps] - ee[i])) for i in starts if i + steps < len(ee)]
    cloud = ee[starts[0]:]
    spread = float(max(np.linalg.norm(cloud - c, axis=1).max() for c in cloud[:: max(1, len(cloud) // 400)]))
    q0 = path[starts[0]]
    e0 = frame_traces(robot, [q0], ("ee",))["ee"][0]
    nets = range(-steps, steps + 1, 2)
    prob = {n: comb(steps, (n + steps) // 2) / 2 ** steps for n in nets}
    disp, w = [], []
    for combo in itertools.product(nets, repeat=3):  # the wrist does not move the end point
        q = q0 + np.array([*combo, 0]) * q_v
        disp.append(np.linalg.norm(frame_traces(robot, [q], ("ee",))["ee"][0] - e0))
        w.append(np.prod([prob[n] for n in combo]))
    disp, w = np.array(disp), np.array(w)
    order = np.argsort(disp)
    cdf = np.cumsum(w[order])
    return {"path": label, "limits": limits, "q_v_deg": q_v_deg, "walks": len(starts),
            "per_walk_mm": {"median": 1000 * float(np.median(per_walk)), "max": 1000 * float(np.max(per_walk))},
            "trace_spread_mm": 1000 * spread,
            "one_walk_mm": {"mean": 1000 * float(disp @ w), "p95": 1000 * float(disp[order][np.searchsorted(cdf, 0.95)]),
                            "max": 1000 * float(disp.max())}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "thesis-reproduction", help="output folder")
    ap.add_argument("--no-figures", action="store_true", help="do not write the basin PNGs")
    args = ap.parse_args(argv)
    robot = load_robot()
    rows, twins = [], {}
    for label in PATHS:
        twins[label] = twin(robot, label)
        for limits in ("none", "clip"):
            r, row = analyse(robot, label, limits)
            rows.append(row)
            if not args.no_figures:
                basin(robot, label, r, limits, args.out / f"basin-path_{label}-limits_{limits}.png")
    lines = ["| path | limits | ends at (base, shoulder, elbow) [deg] | base travel [deg] | on a limit | outside travel | U end / U goal | |grad U| (stationarity test) | frame errors dh1..dh4, ee [mm] |",
             "|---|---|---|---:|---|---|---|---:|---|"]
    for w in rows:
        fe = ", ".join(f"{v:.0f}" for v in w["frame_error_mm"].values())
        lines.append(f"| {w['path']} | {w['limits']} | {', '.join(f'{x:.1f}' for x in w['end_deg'][:3])} | {w['base_travel_deg']:.1f} | "
                     f"{', '.join(w['on_limit']) or '-'} | {', '.join(w['outside_travel']) or '-'} | {w['U_end']:.4f} / {w['U_goal']:.0f} | "
                     f"{w['grad_norm_stationary_test']:.2e} | {fe} |")
    lines.append("")
    lines.append("The goal's other IK branch (same end point, datasheet IK):")
    lines.append("")
    for label, ts in twins.items():
        for t in ts:
            fe = ", ".join(f"{k} {v:.0f}" for k, v in t["frame_error_mm"].items())
            lines.append(f"- path {label}: twin at {t['q_deg'][:3]} deg: frame errors {fe} mm; U = {t['U']:.4f}, |grad U| = {t['grad_norm']:.3f}")
    lines += ["", "The random walk's end-effector displacement (q_v = 1 deg, s = 4, limits none, seed 0):", ""]
    walks = [walk_reach(robot, label) for label in PATHS]
    for w in walks:
        if not w["walks"]:
            continue
        lines.append(f"- path {w['path']}: {w['walks']} walks; per walk median {w['per_walk_mm']['median']:.1f} mm, max "
                     f"{w['per_walk_mm']['max']:.1f} mm; over all 5^3 outcomes of one walk: mean {w['one_walk_mm']['mean']:.1f} mm, "
                     f"95 % below {w['one_walk_mm']['p95']:.1f} mm, at most {w['one_walk_mm']['max']:.1f} mm; the whole trace once "
                     f"walking spans {w['trace_spread_mm']:.1f} mm")
    md = "\n".join(lines) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "base-error.md").write_text(md)
    (args.out / "base-error.json").write_text(json.dumps({"runs": rows, "twins": twins, "walks": walks}, indent=1))
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
