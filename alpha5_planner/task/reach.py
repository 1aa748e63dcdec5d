"""Where the arm can reach: the reachable jaw-tip set on a plane, and where the base should go.

:func:`reach_map` samples a plane (by default horizontal at a height ``z``) on a grid and
classifies each point: reachable (some IK branch and wrist angle puts the ``jaw_tip`` there inside
the joint limits and collision-free), in collision (solutions exist inside the limits but all
touch the scene or the arm), outside the limits, or out of reach. The jaw tip lies on the forearm
axis, so the datasheet's analytic two-branch IK (with the jaw tip's forearm length) is exact
there and the map is cheap: a boolean Coal query per branch and wrist angle.

:func:`nearest_base_offset` answers an unreachable fish: the smallest move of the arm's base (in
the base frame, metres) after which the fish has a collision-free grasp, searched over a grid of
offsets nearest first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import params as P
from ..collision.model import CollisionModel
from .goals import axis_ik
from ..robot import Robot
from ..scene import Obstacle, Scene

#: Classes of a reach map's cells.
REACHABLE, IN_COLLISION, OUTSIDE_LIMITS, OUT_OF_REACH = 0, 1, 2, 3
CLASS_NAMES = ("reachable", "every solution in collision", "outside the limits", "out of reach")


@dataclass(frozen=True)
class ReachMap:
    """A classified grid on a plane.

    Attributes:
        plane: "xy" | "xz" | "yz"; ``at``: the plane's fixed coordinate [m].
        u, v: grid coordinates along the plane's two axes [m].
        cls: (len(v), len(u)) class of each cell (:data:`REACHABLE` ...).
        clearance: (len(v), len(u)) best clearance of a reachable cell [m] (nan elsewhere).
    """

    plane: str
    at: float
    u: np.ndarray
    v: np.ndarray
    cls: np.ndarray
    clearance: np.ndarray

    def points(self) -> np.ndarray:
        """(len(v), len(u), 3) world coordinates of the cells."""
        U, V = np.meshgrid(self.u, self.v)
        W = np.full_like(U, self.at)
        order = {"xy": (U, V, W), "xz": (U, W, V), "yz": (W, U, V)}[self.plane]
        return np.stack(order, axis=-1)

    def counts(self) -> dict[str, int]:
        return {name: int(np.sum(self.cls == k)) for k, name in enumerate(CLASS_NAMES)}

    def radial_range(self) -> tuple[float, float] | None:
        """Smallest and largest distance of a reachable cell from the base axis [m]."""
        p = self.points()[self.cls == REACHABLE]
        if not len(p):
            return None
        r = np.hypot(p[:, 0], p[:, 1])
        return float(r.min()), float(r.max())


def classify_point(robot: Robot, collision: CollisionModel, p, wrists, margin: float = 0.0) -> tuple[int, float]:
    """The class of the jaw tip at ``p`` and the best clearance there: reachable only when some
    configuration keeps more than ``margin`` [m] from the scene and the arm itself."""
    sols = axis_ik(p, P.FOREARM_JAW_TIP, robot)
    if not sols:
        return OUT_OF_REACH, float("nan")
    inside = [q for _b, q, ins in sols if ins]
    if not inside:
        return OUTSIDE_LIMITS, float("nan")
    best = -float("inf")
    for q in inside:
        for w in wrists:
            qq = np.r_[q[:3], w]
            if not collision.in_collision(qq):
                best = max(best, collision.min_distance(qq))
                if best > margin:
                    break
    return (REACHABLE, best) if best > margin else (IN_COLLISION, float("nan"))


def reach_map(robot: Robot, scene: Scene | None = None, *, plane: str = "xy", at: float = -0.10,
              extent: float = 0.45, step: float = 0.01, wrist_samples: int = 4, progress: bool = False,
              margin: float = 0.0) -> ReachMap:
    """The reachable jaw-tip set on a plane (see the module docstring).

    Args:
        plane: "xy" (horizontal, at height ``at``), "xz" or "yz" (vertical, at y or x = ``at``).
        extent: half-size of the square sampled [m]; ``step``: grid spacing [m].
        wrist_samples: wrist angles tried per branch (the wrist turns the fingers).
        margin: a cell is reachable only with more than this clearance [m] (cells closer count as
            "every solution in collision"; ``alpha5 reach`` asks 5 mm, the pick's floor margin).
    """
    if plane not in ("xy", "xz", "yz"):
        from ..exceptions import ConfigurationError

        raise ConfigurationError(f"plane must be xy, xz or yz, got {plane!r}")
    collision = CollisionModel(robot, scene if scene is not None else Scene())
    u = np.arange(-extent, extent + 1e-9, step)
    v = u.copy()
    wrists = np.linspace(robot.q_min[3], robot.q_max[3], wrist_samples)
    m = ReachMap(plane, float(at), u, v, np.zeros((len(v), len(u)), dtype=int), np.full((len(v), len(u)), np.nan))
    pts = m.points()
    it = range(len(v))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="reach map", unit="row")
    for i in it:
        for j in range(len(u)):
            m.cls[i, j], m.clearance[i, j] = classify_point(robot, collision, pts[i, j], wrists, margin)
    return m


def plot_reach_map(m: ReachMap, path, *, scene: Scene | None = None, title: str | None = None,
                   graspable: dict | None = None) -> None:
    """The map as an image for the operator: reachable cells coloured by clearance, the others by why;
    on a horizontal map the scene's obstacles cut by the plane (outlines, walls as lines), its fish
    (green: it has a collision-free grasp, per ``graspable`` {name: bool}; red: not; grey: not asked)
    and its drop point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    ext = (m.u[0], m.u[-1], m.v[0], m.v[-1])
    why = np.where(m.cls == REACHABLE, np.nan, m.cls.astype(float))
    ax.imshow(why, origin="lower", extent=ext, cmap=ListedColormap(["#ffffff", "#f4a261", "#bdbdbd", "#f7f7f7"]),
              vmin=0, vmax=3, interpolation="nearest")
    clr = np.where(m.cls == REACHABLE, m.clearance * 1000, np.nan)
    im = ax.imshow(clr, origin="lower", extent=ext, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=ax, label="clearance of the best configuration [mm]")
    labels = {"xy": ("x [m]", "y [m]"), "xz": ("x [m]", "z [m]"), "yz": ("y [m]", "z [m]")}[m.plane]
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    fixed = {"xy": "z", "xz": "y", "yz": "x"}[m.plane]
    ax.set_title(title or f"Reachable jaw tip, {m.plane} plane at {fixed} = {m.at:.3f} m")
    if m.plane == "xy":
        ax.plot([0, -P.MOUNT_TUBE_LENGTH], [0, 0], color="k", lw=6, solid_capstyle="round", label="base and mounting tube")
        _draw_obstacles(ax, scene, m)
        from .pick import scene_fish

        for f in scene_fish(scene):
            ok = (graspable or {}).get(f.name)
            c = "#555555" if ok is None else ("#2ca02c" if ok else "crimson")
            a = np.asarray(f.axis[:2]) * (f.length / 2)
            ax.plot([f.position[0] - a[0], f.position[0] + a[0]], [f.position[1] - a[1], f.position[1] + a[1]],
                    color=c, lw=4, solid_capstyle="round", alpha=0.8)
            ax.plot(*f.position[:2], marker="x", color=c, ms=10, mew=2)
            ax.annotate(f.name + ("" if ok is None else (": graspable" if ok else ": no grasp")), f.position[:2],
                        textcoords="offset points", xytext=(6, 6), color=c)
        if scene is not None and scene.drop is not None:
            ax.plot(*np.asarray(scene.drop)[:2], marker="v", color="magenta", ms=10)
            ax.annotate("drop", np.asarray(scene.drop)[:2], textcoords="offset points", xytext=(6, -12), color="magenta")
    from matplotlib.patches import Patch

    handles = [Patch(color=c, label=n) for c, n in zip(("#2a9d8f", "#f4a261", "#bdbdbd", "#f7f7f7"), CLASS_NAMES)]
    ax.legend(handles=handles, loc="lower left", fontsize=8, framealpha=0.9)
    ax.set_xlim(m.u[0], m.u[-1])  # the sampled square: obstacles drawn beyond it are cut
    ax.set_ylim(m.v[0], m.v[-1])
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_obstacles(ax, scene, m: ReachMap) -> None:
    """The scene's obstacles on a horizontal map: a half-space that is not the floor as the line
    where it cuts the plane, each other obstacle as an outline of its size at its position."""
    from matplotlib.patches import Circle, Rectangle

    if scene is None:
        return
    for o in scene:
        if o.kind == "halfspace":
            n = np.asarray(o.spec["normal"], dtype=float)
            n = n / np.linalg.norm(n)
            d = float(o.spec["offset"]) / float(np.linalg.norm(o.spec["normal"]))
            if np.hypot(n[0], n[1]) < 1e-6:
                continue  # the floor (or a ceiling): the map's plane itself is above or below it
            rhs = d - n[2] * m.at  # n_x x + n_y y = rhs on the plane
            t = np.linspace(m.u[0], m.u[-1], 2)
            if abs(n[1]) > abs(n[0]):
                ax.plot(t, (rhs - n[0] * t) / n[1], color="#4a6272", lw=2)
            else:
                ax.plot((rhs - n[1] * t) / n[0], t, color="#4a6272", lw=2)
            continue
        p, _R = scene.pose(o.name)
        size = {"sphere": o.spec.get("radius", 0.01), "cylinder": o.spec.get("radius", 0.01),
                "capsule": o.spec.get("radius", 0.01)}.get(o.kind)
        if o.kind == "box":
            sx, sy = (float(v) for v in o.spec["size"][:2])
            ax.add_patch(Rectangle((p[0] - sx / 2, p[1] - sy / 2), sx, sy, fill=False, ec="#333333", lw=1.2))
        elif o.kind in ("cylinder", "capsule"):
            axis = _R[:, 2]
            half = float(o.spec.get("length", 0.0)) / 2
            a, b = p - axis * half, p + axis * half
            ax.plot([a[0], b[0]], [a[1], b[1]], color="#333333", lw=max(1.0, 2 * float(size) * 200), alpha=0.35,
                    solid_capstyle="round")
        elif size is not None:
            ax.add_patch(Circle((p[0], p[1]), float(size), fill=False, ec="#333333", lw=1.2))
        else:
            ax.plot(p[0], p[1], marker="+", color="#333333", ms=8)
        ax.annotate(o.name, (p[0], p[1]), fontsize=7, color="#333333", textcoords="offset points", xytext=(4, -10))


# ---------------------------------------------------------------------------------------------
# where the base should go


def shifted_scene(scene: Scene, offset) -> Scene:
    """The scene seen from a base moved by ``offset`` [m] (base frame): every obstacle, every fish
    (its centre and grasp point) and the drop point moved by -offset."""
    import dataclasses

    o = np.asarray(offset, dtype=float)

    def shifted_fish(f):
        if isinstance(f, dict):  # a [[fish]] table as read
            return {**f, **{k: (np.asarray(f[k], dtype=float) - o).tolist() for k in ("position", "grasp") if k in f}}
        return dataclasses.replace(f, position=f.position - o, grasp=None if f.grasp is None else f.grasp - o)

    out = Scene(name=scene.name, fish=tuple(shifted_fish(f) for f in scene.fish),
                drop=None if scene.drop is None else np.asarray(scene.drop, dtype=float) - o)
    for ob in scene:
        p, _R = scene.pose(ob.name)
        if ob.kind == "halfspace":
            n = np.asarray(ob.spec["normal"], dtype=float)
            out.add(Obstacle.halfspace(ob.name, n, float(ob.spec["offset"]) - float(n @ o)))
        else:
            out.add(dataclasses.replace(ob, position=p - o))
    return out


def grasp_reachable(robot: Robot, scene: Scene, fish, options=None) -> bool:
    """Whether ``fish`` has a collision-free grasp: open jaws around it keeping the pick's grasp and
    floor margins (``options``: a :class:`~alpha5_planner.task.pick.PickOptions`, default its
    defaults), closed jaws clear, inside the joint limits by
    :data:`~alpha5_planner.task.jaws.GRASP_LIMIT_MARGIN`, the scene's other fish obstacles (the same
    test as :func:`~alpha5_planner.task.pick.pick`)."""
    from .goals import PositionGoal, grip_point, resolve_goal
    from .jaws import GRASP_LIMIT_MARGIN, fish_overlaps, robot_with_jaws, scene_without
    from .pick import PickOptions, margin_scene, task_scene

    o = options if options is not None else PickOptions()
    scene = task_scene(scene, fish)
    base = scene_without(scene, fish.name)
    if fish.radius > o.largest_radius() + 1e-12 or fish_overlaps(fish, base):
        return False
    r_open = robot_with_jaws(P.JAW_MAX)
    goal = PositionGoal(fish.grasp_point, point=grip_point(P.JAW_MAX), tolerance=o.grasp_tolerance, across=fish.axis)
    res = resolve_goal(r_open, goal, CollisionModel(r_open, margin_scene(base, fish, o.grasp_margin_for(fish), o.floor_margin)),
                       limit_margin=GRASP_LIMIT_MARGIN)
    if not res.success:
        return False
    closed = CollisionModel(robot_with_jaws(fish.thickness), base)
    return any(closed.min_distance(g.q) > 0 for g in res.goals)


def nearest_base_offset(robot: Robot, scene: Scene, fish, *, q_start=None, step: float = 0.02,
                        horizontal: float = 0.16, down: float = 0.10, up: float = 0.06, max_candidates: int = 600,
                        progress: bool = False):
    """The smallest base offset [m] (base frame) from which ``fish`` has a collision-free grasp.

    Candidates on a grid (``step``), within ``horizontal`` in x and y and ``down`` / ``up`` in z,
    are tried nearest first (those whose jaw-tip triangle cannot close are skipped cheaply).
    Returns None if none within the grid works. Under a time limit (:mod:`~alpha5_planner.collision.deadline`,
    e.g. :func:`~alpha5_planner.task.pick.pick`'s) each candidate checks it first: the search stops
    with :class:`~alpha5_planner.collision.deadline.TimeUp` once it has passed.
    """
    import dataclasses

    from ..collision import deadline

    h = np.arange(-horizontal, horizontal + 1e-9, step)
    zz = np.arange(-down, up + 1e-9, step)
    grid = np.array(np.meshgrid(h, h, zz, indexing="ij")).reshape(3, -1).T
    grid = grid[np.argsort(np.linalg.norm(grid, axis=1), kind="stable")]
    tried = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(grid) - 1, desc=f"base offsets for {fish.name!r}", unit="offset", leave=False)
    for off in grid[1:]:
        if bar is not None:
            bar.update(1)
        if deadline.expired():
            if bar is not None:
                bar.close()
            deadline.check()
        f = dataclasses.replace(fish, position=fish.position - off,
                                grasp=None if fish.grasp is None else fish.grasp - off)
        if not any(ins for _b, _q, ins in axis_ik(f.grasp_point, P.FOREARM_JAW_TIP, robot)):
            continue
        tried += 1
        if tried > max_candidates:
            return None
        if grasp_reachable(robot, shifted_scene(scene, off), f):
            if bar is not None:
                bar.close()
            return np.round(off, 6)
    if bar is not None:
        bar.close()
    return None


def fmt_offset(off) -> str:
    x, y, z = (float(v) for v in off)
    return f"({x:+.2f}, {y:+.2f}, {z:+.2f}) m, {math.hypot(x, y, z):.2f} m away"


__all__ = ["ReachMap", "reach_map", "plot_reach_map", "nearest_base_offset", "shifted_scene", "grasp_reachable",
           "CLASS_NAMES", "REACHABLE", "IN_COLLISION", "OUTSIDE_LIMITS", "OUT_OF_REACH"]
