"""Figures: the thesis's plots of a planned path (matplotlib, imported lazily by callers).

- :func:`plot_plan`: joint values against the goal, distance of each DH frame to its target, and
  the 3D end-effector trace with the obstacles (the thesis's figures 5.1-5.3, 5.41-5.47).
- :func:`plot_traces`: several planners' end-effector traces in one 3D view.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .kinematics import Kinematics
from .robot import Robot
from .scene import Scene


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def frame_traces(robot: Robot, path, frames=("dh1", "dh2", "dh3", "dh4", "ee")) -> dict[str, np.ndarray]:
    kin = Kinematics(robot)
    out = {f: np.empty((len(path), 3)) for f in frames}
    for i, q in enumerate(path):
        kin.update(q, check=False)
        for f in frames:
            out[f][i] = kin.frame_position(f)
    return out


def _draw_scene(ax, scene: Scene | None) -> None:
    if scene is None:
        return
    for o in scene:
        if o.kind == "halfspace":
            continue
        p, _ = scene.pose(o.name)
        size = 30 if o.kind == "point" else 200
        generic = o.name.lower() in ("obstacle", o.kind) or o.name.lower().startswith("obstacle")
        ax.scatter(*p, color="tab:red", s=size, marker="o", label=f"{o.kind} obstacle" + ("" if generic else f" {o.name!r}"))


def _save(plt, fig, out) -> Path:
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _label_3d(ax) -> None:
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def _draw_arm(ax, robot: Robot, q, **kw) -> None:
    traces = frame_traces(robot, [q], ("dh1", "dh2", "dh3", "dh4", "jaw_tip"))
    pts = np.vstack([np.zeros(3), *[traces[f][0] for f in traces]])
    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "-o", ms=3, **kw)


def plot_plan(robot: Robot, result, scene: Scene | None, out: str | Path, title: str = "") -> Path:
    """The thesis's three figures of one planned path, in one PNG."""
    plt = _mpl()
    path = np.asarray(result.path)
    goal = np.asarray(result.extras.get("q_goal", path[-1]))
    fig = plt.figure(figsize=(15, 4.6))
    ax = fig.add_subplot(1, 3, 1)
    for j, name in enumerate(robot.joint_names):
        line, = ax.plot(np.degrees(path[:, j]), label=name)
        ax.axhline(np.degrees(goal[j]), color=line.get_color(), ls="--", lw=0.8)
    ax.set_xlabel("iteration / waypoint")
    ax.set_ylabel("joint [deg]")
    ax.set_title("joints against the goal (dashed)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 3, 2)
    traces = frame_traces(robot, path)
    targets = frame_traces(robot, [goal])
    for f in traces:
        ax.plot(np.linalg.norm(traces[f] - targets[f][0], axis=1) * 1000, label=f)
    ax.set_xlabel("iteration / waypoint")
    ax.set_ylabel("distance to target [mm]")
    ax.set_title("each frame's distance to its target")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    ee = traces["ee"]
    ax.plot(ee[:, 0], ee[:, 1], ee[:, 2], color="tab:blue", label="end-effector trace")
    _draw_arm(ax, robot, path[0], color="0.6", label="start")
    _draw_arm(ax, robot, path[-1], color="0.2", label="end")
    _draw_scene(ax, scene)
    _label_3d(ax)
    ax.set_title("3D trace")
    ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title or f"{result.method}: {result.status.value} ({result.iterations} iterations)")
    return _save(plt, fig, out)


def plot_traces(robot: Robot, results: dict, scene: Scene | None, out: str | Path, title: str = "") -> Path:
    """End-effector traces of several planners around the same scene."""
    plt = _mpl()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for name, r in results.items():
        ee = frame_traces(robot, r.path, ("ee",))["ee"]
        ax.plot(ee[:, 0], ee[:, 1], ee[:, 2], label=f"{name}: {r.status.value}")
    first = next(iter(results.values()))
    _draw_arm(ax, robot, first.path[0], color="0.6")
    _draw_arm(ax, robot, first.extras.get("q_goal", first.path[-1]), color="0.2")
    _draw_scene(ax, scene)
    _label_3d(ax)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(plt, fig, out)
