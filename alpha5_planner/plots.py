"""Figures: the thesis's plots of a planned path (matplotlib, imported lazily by callers).

- :func:`plot_plan`: joint values against the goal, distance of each DH frame to its target, the
  obstacle and self clearance along the path, and the 3D end-effector and jaw-tip traces with the
  start and goal arms and the obstacles (the thesis's figures 5.1-5.3, 5.41-5.47).
- :func:`plot_traces`: several planners' end-effector traces in one 3D view.

The traces are forward kinematics of the *densified* path (no arm point moves more than 5 mm
between samples), so a 2-waypoint plan is drawn as the arc the end effector really sweeps, not a
straight line between waypoints. Obstacles are drawn with their real shape and size (spheres,
boxes, cylinders, capsules, meshes; half-spaces as translucent panels bounded by the view), and the
3D axes are equal in every direction, around the arm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .collision.model import densify
from .kinematics import Kinematics
from .robot import Robot
from .scene import Scene

#: Arm-point motion between the samples of a drawn trace [m].
TRACE_RESOLUTION = 0.005
#: Colours of the obstacles, in scene order.
OBSTACLE_COLORS = ("tab:red", "tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:purple", "tab:cyan")
HALFSPACE_COLOR = "lightsteelblue"


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def frame_traces(robot: Robot, path, frames=("dh1", "dh2", "dh3", "dh4", "ee")) -> dict[str, np.ndarray]:
    """World positions [m] of ``frames`` at each configuration of ``path`` (no densifying)."""
    kin = Kinematics(robot)
    out = {f: np.empty((len(path), 3)) for f in frames}
    for i, q in enumerate(path):
        kin.update(q, check=False)
        for f in frames:
            out[f][i] = kin.frame_position(f)
    return out


def dense_traces(robot: Robot, path, frames=("ee", "jaw_tip"), resolution: float = TRACE_RESOLUTION) -> dict[str, np.ndarray]:
    """Frame positions along the densified path: what the frames really sweep between waypoints."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    return frame_traces(robot, densify(path, resolution) if len(path) > 1 else path, frames)


# -- obstacles ------------------------------------------------------------------------------------
def _sphere_mesh(r: float, n: int = 16):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    return r * np.cos(u) * np.sin(v), r * np.sin(u) * np.sin(v), r * np.cos(v)


def _capsule_or_cylinder(r: float, half: float, capsule: bool, n: int = 16):
    """(x, y, z) grids of a cylinder along local z (with hemispherical caps for a capsule)."""
    u = np.linspace(0, 2 * np.pi, n)
    if capsule:
        phi = np.concatenate([np.linspace(-np.pi / 2, 0, n // 4 + 1), np.linspace(0, np.pi / 2, n // 4 + 1)])
        zc = np.concatenate([np.full(n // 4 + 1, -half), np.full(n // 4 + 1, half)])
        rr = r * np.cos(phi)
        z = zc + r * np.sin(phi)
    else:
        rr = np.array([0.0, r, r, 0.0])
        z = np.array([-half, -half, half, half])
    U, _ = np.meshgrid(u, rr)
    R = np.repeat(rr[:, None], n, axis=1)
    Z = np.repeat(z[:, None], n, axis=1)
    return R * np.cos(U), R * np.sin(U), Z


def _transform(X, Y, Z, p, R):
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()])
    w = R @ pts + np.asarray(p)[:, None]
    return w[0].reshape(X.shape), w[1].reshape(X.shape), w[2].reshape(X.shape)


def _box_faces(size, p, R):
    hx, hy, hz = np.asarray(size) / 2
    c = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    w = c @ R.T + p
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [w[list(f)] for f in idx]


def _mesh_triangles(geometry, p, R, max_triangles: int = 3000):
    try:
        V = np.array([geometry.vertex(i) for i in range(geometry.num_vertices)])
        T = np.array([[t[0], t[1], t[2]] for t in (geometry.tri_indices(i) for i in range(geometry.num_tris))], dtype=int)
    except Exception:  # noqa: BLE001 - a shape without triangles: drawn as its position only
        return None
    if not len(T):
        return None
    T = T[:: max(1, len(T) // max_triangles)]
    W = V @ R.T + p
    return W[T]


def _halfspace_panel(normal, offset, lim):
    """A grid of the plane ``normal . x = offset`` inside the cube ``lim`` (NaN outside)."""
    n = np.asarray(normal, dtype=float)
    k = int(np.argmax(np.abs(n)))
    a, b = [i for i in range(3) if i != k]
    A, B = np.meshgrid(np.linspace(lim[a][0], lim[a][1], 12), np.linspace(lim[b][0], lim[b][1], 12))
    C = (offset - n[a] * A - n[b] * B) / n[k]
    C = np.where((C >= lim[k][0] - 1e-9) & (C <= lim[k][1] + 1e-9), C, np.nan)
    out = [None, None, None]
    out[a], out[b], out[k] = A, B, C
    return out


def draw_scene(ax, scene: Scene | None, lim) -> list:
    """Draw every obstacle; returns legend handles (one per obstacle, naming it)."""
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    handles = []
    if scene is None:
        return handles
    for i, o in enumerate(scene):
        color = HALFSPACE_COLOR if o.kind == "halfspace" else OBSTACLE_COLORS[i % len(OBSTACLE_COLORS)]
        generic = o.name.lower() in ("obstacle", o.kind) or o.name.lower().startswith("obstacle")
        label = f"{o.kind} obstacle" if generic else f"{o.kind} {o.name!r}"  # the thesis's point: named once
        g = o.geometry
        if o.kind == "halfspace":
            X, Y, Z = _halfspace_panel(o.spec["normal"], o.spec["offset"], lim)
            ax.plot_surface(X, Y, Z, color=color, alpha=0.25, linewidth=0, shade=False)
            handles.append(Patch(facecolor=color, alpha=0.5, label=label + " (solid beyond)"))
            continue
        p, R = scene.pose(o.name)
        if o.kind == "point":
            ax.scatter(*p, color=color, s=25, marker="x", depthshade=False)
            handles.append(ax.scatter([], [], [], color=color, marker="x", label=label))
            continue
        if o.kind == "sphere":
            ax.plot_surface(*_transform(*_sphere_mesh(g.radius), p, R), color=color, alpha=0.45, linewidth=0)
        elif o.kind in ("cylinder", "capsule"):
            X, Y, Z = _capsule_or_cylinder(g.radius, g.halfLength, o.kind == "capsule")
            ax.plot_surface(*_transform(X, Y, Z, p, R), color=color, alpha=0.45, linewidth=0)
        elif o.kind == "box":
            ax.add_collection3d(Poly3DCollection(_box_faces(2 * np.asarray(g.halfSide), p, R), facecolor=color,
                                                 edgecolor="k", linewidths=0.3, alpha=0.35))
        else:  # mesh, or any other shape with triangles; else its position
            tris = _mesh_triangles(g, p, R)
            if tris is not None:
                ax.add_collection3d(Poly3DCollection(tris, facecolor=color, edgecolor="none", alpha=0.35))
            else:
                ax.scatter(*p, color=color, s=40, marker="s", depthshade=False)
        handles.append(Patch(facecolor=color, alpha=0.6, label=label))
    return handles


# -- axes -----------------------------------------------------------------------------------------
def _limits(points: np.ndarray, scene: Scene | None, pad: float = 0.06):
    """Equal-range axis limits [m] around the drawn arm and traces and the finite obstacles."""
    pts = [points, np.zeros((1, 3))]
    if scene is not None:
        for o in scene:
            if o.kind != "halfspace":
                pts.append(scene.pose(o.name)[0][None, :])
            elif abs(o.spec["offset"]) < 0.6:  # a floor or wall within reach: its foot point, so its panel shows
                pts.append(np.asarray(o.spec["normal"], dtype=float)[None, :] * o.spec["offset"])
    P = np.vstack(pts)
    lo, hi = P.min(axis=0) - pad, P.max(axis=0) + pad
    centre, half = (lo + hi) / 2, float(np.max(hi - lo)) / 2
    half = min(max(half, 0.15), 0.6)
    return [(c - half, c + half) for c in centre]


def _label_3d(ax, lim) -> None:
    ax.set_xlim(*lim[0])
    ax.set_ylim(*lim[1])
    ax.set_zlim(*lim[2])
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def _arm_points(robot: Robot, q) -> np.ndarray:
    traces = frame_traces(robot, [q], ("dh1", "dh2", "dh3", "dh4", "jaw_tip"))
    return np.vstack([np.zeros(3), *[traces[f][0] for f in traces]])


def _draw_arm(ax, pts: np.ndarray, **kw):
    kw = {"ls": "-", "marker": "o", "ms": 3, "lw": 2.5, **kw}
    return ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], **kw)[0]


def _draw_3d(ax, robot: Robot, traces: dict, scene, arms: dict):
    """Traces {label: (points, colour, style)}, arms {label: (q, plot kwargs)}, the scene; equal axes."""
    arm_pts = {label: (_arm_points(robot, q), kw) for label, (q, kw) in arms.items()}
    pts = np.vstack([*[t for t, _, _ in traces.values()], *[a for a, _ in arm_pts.values()]])
    lim = _limits(pts, scene)
    handles = []
    for label, (arm, kw) in arm_pts.items():
        handles.append(_draw_arm(ax, arm, label=label, **kw))
    for label, (trace, color, style) in traces.items():
        handles.append(ax.plot(trace[:, 0], trace[:, 1], trace[:, 2], style, color=color, lw=1.5, label=label)[0])
    handles += draw_scene(ax, scene, lim)
    _label_3d(ax, lim)
    return handles


def save_figure(plt, fig, out) -> Path:
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def clearance_profile(robot: Robot, scene: Scene | None, path, resolution: float = TRACE_RESOLUTION):
    """(s, obstacle [m], self [m]) along the densified path, s the fraction of samples travelled."""
    from .collision.model import CollisionModel

    qs = densify(np.atleast_2d(np.asarray(path, dtype=float)), resolution)
    obs = CollisionModel(robot, scene, self_collision=False)
    slf = CollisionModel(robot, Scene(), self_collision=True)
    d_obs = np.array([obs.min_distance(q) for q in qs]) if scene is not None and len(scene) else np.full(len(qs), np.nan)
    d_self = np.array([slf.min_distance(q) for q in qs])
    return np.linspace(0, 1, len(qs)), d_obs, d_self


def plot_plan(robot: Robot, result, scene: Scene | None, out: str | Path, title: str = "") -> Path:
    """The thesis's figures of one planned path, the clearances and the 3D view, in one PNG."""
    plt = pyplot()
    path = np.asarray(result.path)
    goal = np.asarray(result.extras.get("q_goal", path[-1]))
    fig = plt.figure(figsize=(20, 6), layout="constrained")
    grid = fig.add_gridspec(1, 4, width_ratios=(1, 1, 1, 1.7))
    ax = fig.add_subplot(grid[0])
    for j, name in enumerate(robot.joint_names):
        line, = ax.plot(np.degrees(path[:, j]), label=name)
        ax.axhline(np.degrees(goal[j]), color=line.get_color(), ls="--", lw=0.8)
    ax.set_xlabel("iteration / waypoint")
    ax.set_ylabel("joint [deg]")
    ax.set_title("joints against the goal (dashed)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(grid[1])
    traces = frame_traces(robot, path)
    targets = frame_traces(robot, [goal])
    for f in traces:
        ax.plot(np.linalg.norm(traces[f] - targets[f][0], axis=1) * 1000, label=f)
    ax.set_xlabel("iteration / waypoint")
    ax.set_ylabel("distance to target [mm]")
    ax.set_title("each frame's distance to its target")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(grid[2])
    s, d_obs, d_self = clearance_profile(robot, scene, path)
    pair = getattr(result, "obstacle_pair", None)
    spair = getattr(result, "self_pair", None)
    if np.any(np.isfinite(d_obs)):
        ax.plot(s, d_obs * 1000, color="tab:red", label="obstacle" + (f" (min: {pair[0]} - {pair[1]})" if pair else ""))
    ax.plot(s, d_self * 1000, color="tab:gray", label="self" + (f" (min: {spair[0]} - {spair[1]})" if spair else ""))
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("fraction of the densified path")
    ax.set_ylabel("clearance [mm]")
    ax.set_title("clearance on the real arm")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(grid[3], projection="3d")
    dense = dense_traces(robot, path)
    reached = bool(getattr(result, "success", False))
    arms = {"start arm": (path[0], {"color": "0.65"})}
    if reached:
        arms["goal arm"] = (goal, {"color": "0.15"})
    else:
        arms["end arm (not the goal)"] = (path[-1], {"color": "0.15"})
        arms["goal arm"] = (goal, {"color": "0.15", "alpha": 0.35, "ls": "--"})
    handles = _draw_3d(ax, robot, {"end-effector trace": (dense["ee"], "tab:blue", "-"),
                                   "jaw-tip trace": (dense["jaw_tip"], "tab:green", ":")}, scene, arms)
    ax.set_title("3D: traces by forward kinematics")
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(-0.32, 1.0))
    fig.suptitle(title or f"{result.method}: {result.status.value} ({result.iterations} iterations)")
    return save_figure(plt, fig, out)


def plot_traces(robot: Robot, results: dict, scene: Scene | None, out: str | Path, title: str = "") -> Path:
    """End-effector traces of several planners around the same scene (by FK of the densified paths)."""
    plt = pyplot()
    fig = plt.figure(figsize=(8.5, 7), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    colors = ("tab:blue", "tab:green", "tab:purple", "tab:olive", "tab:cyan")
    traces = {f"{name}: {r.status.value}": (dense_traces(robot, r.path, ("ee",))["ee"], colors[i % len(colors)], "-")
              for i, (name, r) in enumerate(results.items())}
    first = next(iter(results.values()))
    handles = _draw_3d(ax, robot, traces, scene, {"start arm": (first.path[0], {"color": "0.65"}),
                                                  "goal arm": (first.extras.get("q_goal", first.path[-1]), {"color": "0.15"})})
    ax.legend(handles=handles, fontsize=8, loc="upper left")
    ax.set_title(title)
    return save_figure(plt, fig, out)
