"""Figures of the thesis reproduction that the plan figures (:mod:`alpha5_planner.plots`) do not draw.

- :func:`plot_descent`: U, Delta U and alpha against iterations (the thesis's figures 3.3-3.7,
  5.37, 5.40), with the iteration at which the run was first stuck marked.
- :func:`plot_front_view`: the end-effector trace seen from the front, in the y-z plane, with the
  obstacle (the thesis's figure 5.43).
- :func:`plot_basin`: U over the base angle and the shoulder (elbow and wrist fixed), with the
  runs' paths on it (the 180-degree base error's basin).
- :func:`plot_arm_run`: measured joints against the reference sent and the joint speed, for the
  runs on the emulated arm (the thesis's figures 3.2, 5.49, 5.51).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plots import draw_scene, frame_traces, pyplot, save_figure


def plot_descent(result, out, title: str = "", first_stuck: int | None = None) -> Path:
    """U, Delta U = U_i - U_(i-1) and the step alpha against iterations, in one PNG."""
    plt = pyplot()
    U = np.asarray(result.potential, dtype=float)
    alphas = np.asarray(result.extras.get("alphas", []), dtype=float)
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    axes[0].plot(U)
    axes[0].set_yscale("log" if np.all(U > 0) else "linear")
    axes[0].set_ylabel("U")
    dU = np.diff(U)
    axes[1].plot(np.arange(1, len(U)), dU, lw=0.8)
    axes[1].axhline(0, color="0.5", lw=0.6)
    axes[1].set_yscale("symlog", linthresh=max(1e-9, float(np.nanpercentile(np.abs(dU), 10))) if len(dU) else 1e-9)
    axes[1].set_ylabel("Delta U")
    axes[2].plot(np.arange(1, len(alphas) + 1), alphas, ".-", ms=3, lw=0.8)
    axes[2].set_ylabel("alpha [rad]")
    for ax in axes:
        ax.set_xlabel("iteration")
        if first_stuck:
            ax.axvline(first_stuck, color="tab:red", ls="--", lw=0.8, label=f"first stuck ({first_stuck})")
    if first_stuck:
        axes[0].legend(fontsize=8)
    fig.suptitle(title or f"{result.method}: {result.status.value}")
    return save_figure(plt, fig, out)


def plot_front_view(robot, result, scene, out, title: str = "") -> Path:
    """End-effector trace and the start and end arm seen from the front (looking along -x: y-z plane)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 5.5))
    path = np.asarray(result.path)
    tr = frame_traces(robot, path, ("dh1", "dh2", "dh3", "dh4", "ee"))
    ax.plot(tr["ee"][:, 1], tr["ee"][:, 2], color="tab:blue", label="end-effector trace")
    for q_i, col, lab in ((0, "0.6", "start"), (-1, "0.2", "end")):
        pts = np.vstack([np.zeros(3), *[tr[f][q_i] for f in tr]])
        ax.plot(pts[:, 1], pts[:, 2], "-o", color=col, ms=3, label=lab)
    if scene is not None:
        for o in scene:
            if o.kind == "halfspace":
                continue
            p, _ = scene.pose(o.name)
            ax.scatter(p[1], p[2], color="tab:red", s=40, label=f"{o.kind} obstacle")
            ax.add_patch(plt.Circle((p[1], p[2]), 0.08, fill=False, ls=":", color="tab:red", label="d0 = 8 cm"))
    ax.set_xlabel("y [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title(title or "front view", fontsize=8)
    return save_figure(plt, fig, out)


def plot_basin(base_deg, shoulder_deg, U, out, paths: dict | None = None, marks: dict | None = None,
               title: str = "", limits=None) -> Path:
    """U on a grid (rows: shoulder, columns: base), log colour, with paths (deg) and marked points."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 6))
    Z = np.log10(np.maximum(U, 1e-12))
    cs = ax.contourf(base_deg, shoulder_deg, Z, levels=30, cmap="viridis")
    fig.colorbar(cs, ax=ax, label="log10 U")
    for name, p in (paths or {}).items():
        p = np.asarray(p)
        ax.plot(p[:, 0], p[:, 1], lw=1.5, label=name)
    for name, (x, y, style) in (marks or {}).items():
        ax.plot(x, y, style, ms=9, label=name)
    if limits is not None:
        (b0, b1), (s0, s1) = limits
        ax.plot([b0, b1, b1, b0, b0], [s0, s0, s1, s1, s0], "w--", lw=1, label="joint limits")
    ax.set_xlabel("base [deg]")
    ax.set_ylabel("shoulder [deg]")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(title)
    return save_figure(plt, fig, out)


def plot_arm_run(runs: dict, out, goal=None, joint_names=("base", "shoulder", "elbow", "wrist"), title: str = "") -> Path:
    """For each run (name -> dict with t, q_meas, q_ref arrays): joints against the reference, and speed."""
    plt = pyplot()
    n = len(runs)
    fig, axes = plt.subplots(2, n, figsize=(6 * n, 7), squeeze=False)
    for k, (name, r) in enumerate(runs.items()):
        t, qm, qr = np.asarray(r["t"]), np.degrees(np.asarray(r["q_meas"])), np.degrees(np.asarray(r["q_ref"]))
        ax = axes[0, k]
        for j, jn in enumerate(joint_names):
            line, = ax.plot(t, qm[:, j], label=f"{jn} measured")
            ax.plot(t, qr[:, j], ":", color=line.get_color(), lw=0.8)
            if goal is not None:
                ax.axhline(np.degrees(goal[j]), color=line.get_color(), ls="--", lw=0.6)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("joint [deg]")
        ax.legend(fontsize=7)
        ax = axes[1, k]
        if r.get("probe_t") is not None and len(r["probe_t"]) > 1:  # the emulator's joints sampled at 200 Hz
            pt, pq = np.asarray(r["probe_t"]), np.degrees(np.asarray(r["probe_q"]))
            pv = np.linalg.norm(np.diff(pq, axis=0), axis=1) / np.maximum(np.diff(pt), 1e-6)
            ax.plot(pt[1:], pv, lw=0.5, color="0.6", label="joints at 200 Hz")
        if len(t) > 1:
            v = np.linalg.norm(np.diff(qm, axis=0), axis=1) / np.maximum(np.diff(t), 1e-6)
            ax.plot(t[1:], v, lw=0.8, label="driver's samples")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|qdot| measured [deg/s]")
        stops = f"{r.get('stops', '?')}" + (f" / {r['stops_probe']} at 200 Hz" if "stops_probe" in r else "")
        ax.set_title(f"{name}: joint speed ({stops} stop-and-go)", fontsize=9)
        if "probe_t" in r:
            ax.legend(fontsize=7)
    fig.suptitle((title + "\n" if title else "") + "joints measured (solid), reference in force (dotted), goal (dashed)", fontsize=10)
    return save_figure(plt, fig, out)
