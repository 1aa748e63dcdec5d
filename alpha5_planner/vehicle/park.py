"""Where to park: vehicle poses from which a whole pick is feasible, and stays so under drift.

For a fish (tank frame), candidates are vehicle poses with the arm's base on rings around the
fish at the arm's good reach (:func:`_band`: the distances from the base axis at which a fish
at this height has a collision-free grasp, measured on a flat floor at the base's height), at
``bearings`` round the fish and with the fish ``ahead`` of the base at a few angles, the vehicle
resting on the floor and hovering at ``hover`` heights above it. Cheap checks first:

1. the vehicle's box inside the tank, clear of its walls and fittings by :data:`BODY_MARGIN`;
2. the fish inside the good reach and the base joint's range (its distance and bearing from the
   base: arithmetic), then graspable from the base (:func:`alpha5_planner.reach.grasp_reachable`: inside the
   limits, the open jaws round it and the closed jaws clear, against the tank and the vehicle);
3. the fish still inside the good reach, then still graspable, with the base at every corner of
   the drift box (a re-targeted grasp exists from wherever in the box the base is);
4. the whole pick (:func:`alpha5_planner.pick.pick`) planned from the pose;
5. the planned pick re-checked with the base at every corner of the drift box
   (:func:`drift_check`): every arm motion of the trajectory, as planned, densely checked against
   the tank moved by the drift (the fish being picked left out: the jaws close on it where it is);
6. (``replan_corners``, default on) the whole pick planned again from every corner: a grasp that
   exists from a corner may still have no path to it from the start (seen in the smolt tank).

A pose that passes 1-5 is *robust* to the drift; ranked by the smallest clearance under drift, then
the vehicle's travel. :func:`visit_order` orders several fish for the least travel (nearest
neighbour, then 2-opt).

The drop point: by default :data:`VEHICLE_DROP`, in the arm's base frame (a basket on the vehicle,
moving with it); ``drop_frame="tank"`` for a basket fixed in the tank.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..collision import CollisionModel, densify
from ..collision.payload import PayloadCollisionModel
from ..exceptions import ConfigurationError
from ..scene import VEHICLE_BODY, Obstacle, Scene, transform_fish
from ..task.pick import Fish, PickResult, pick, robot_with_jaws
from ..task.reach import grasp_reachable
from .tank import Drift, Tank, VehiclePose

#: The vehicle's box keeps this from the tank's walls and fittings at the parking pose [m] (under
#: drift it may come closer: :attr:`ParkPose.body_drift_clearance` says how close; poses whose box
#: stays clear over the whole drift box rank first).
BODY_MARGIN = 0.01


@dataclass(frozen=True)
class ParkOptions:
    """Options of :func:`park_poses` (metres, radians)."""

    drift: Drift = field(default_factory=Drift)
    bearings: int = 24  # directions round the fish the base is tried from
    #: the fish's bearing from the base's x axis [rad]: off the base joint's dead zone (350-360 deg) and
    #: away from the mounting tube and the vehicle behind the base (180 deg)
    ahead: tuple[float, ...] = tuple(math.radians(a) for a in (45.0, -45.0, 75.0, -75.0, 20.0, -25.0))
    hover: tuple[float, ...] = (0.02,)  # hovering heights above resting [m] (besides resting)
    rings: int = 3  # radii tried per height, round the middle of the good reach
    wanted: int = 3  # robust poses wanted per fish (the search stops there)
    drop_frame: str = "vehicle"  # "vehicle": the drop point is in the arm's base frame (a basket on the vehicle); "tank": fixed in the tank
    replan_corners: bool = True  # also plan the whole pick again from every corner of the drift box
    time_budget_s: float = 180.0  # for the grasp and pick planning of one fish's candidates (after the cheap tests)
    seed: int = 0


@dataclass
class ParkPose:
    """A vehicle pose for one fish and how the pick went from it."""

    fish: str
    pose: VehiclePose
    resting: bool
    robust: bool
    reason: str  # why not robust ("" if it is)
    pick: PickResult | None = None
    clearance: float = float("nan")  # [m] smallest clearance of the planned pick over the drift box's corners
    body_clearance: float = float("nan")  # [m] the vehicle's box to the tank
    travel: float = 0.0  # [m] from the start pose
    body_drift_clearance: float = float("nan")  # [m] the vehicle's box to the tank over the drift box's corners
    drift: Drift | None = None  # the drift the pose is robust to

    def to_json(self) -> dict:
        return {"fish": self.fish, "pose": self.pose.vector().tolist(), "resting": self.resting, "robust": self.robust,
                "reason": self.reason, "clearance_under_drift": self.clearance, "body_clearance": self.body_clearance,
                "body_clearance_under_drift": self.body_drift_clearance,
                "drift": None if self.drift is None else {"xy": self.drift.xy, "z": self.drift.z, "yaw": self.drift.yaw},
                "travel": self.travel, "pick_planning_time_s": None if self.pick is None else self.pick.planning_time_s,
                "pick_execution_time_s": None if self.pick is None else self.pick.execution_time_s}


@dataclass
class ParkPlan:
    """The outcome for one fish: robust poses ranked best first, and what the search rejected."""

    fish: Fish
    poses: list[ParkPose]
    rejected: dict[str, int]
    tried: int
    time_s: float

    @property
    def best(self) -> ParkPose | None:
        return self.poses[0] if self.poses else None


def fish_in_base(fish: Fish, tank: Tank, pose: VehiclePose) -> Fish:
    R, t = tank.base_pose(pose)
    return transform_fish(fish, R.T, -R.T @ t)


def drop_in_base(drop, tank: Tank, pose: VehiclePose, drop_frame: str) -> np.ndarray:
    drop = np.asarray(drop, dtype=float)
    if drop_frame == "vehicle":
        return drop
    R, t = tank.base_pose(pose)
    return R.T @ (drop - t)


def _band(robot, tank: Tank, fish: Fish, base_z: float):
    """The good reach for a fish from a base at height ``base_z`` (tank frame), on the tank's floor."""
    floor = None if tank.floor is None else round(tank.floor - base_z, 4)
    return _band_cached(robot, round(float(fish.position[2] - base_z), 4), float(fish.length), float(fish.radius), floor)


@lru_cache(maxsize=64)
def _band_cached(robot, rel: float, length: float, radius: float, floor: float | None):
    """(smallest, largest) distance from the base axis [m] at which a fish ``rel`` above the base
    (over a floor at ``floor``) has a collision-free grasp lying both along and across the radius."""
    scene = Scene([Obstacle.floor(floor)] if floor is not None else [])

    def good(r: float) -> bool:
        for yaw in (0.0, math.pi / 2):  # at 30 deg off the base's x axis (the base joint's range starts at 0)
            f = Fish(position=(r * math.cos(0.5), r * math.sin(0.5), rel), yaw=0.5 + yaw, length=length, radius=radius)
            if not grasp_reachable(robot, scene, f):
                return False
        return True

    coarse = np.arange(0.04, 0.46, 0.02)  # every 2 cm, then the edges to 1 cm
    ok = np.array([good(r) for r in coarse])
    if not ok.any():
        return None
    lo, hi = float(coarse[ok].min()), float(coarse[ok].max())
    if lo - 0.01 > 0 and good(lo - 0.01):
        lo -= 0.01
    if good(hi + 0.01):
        hi += 0.01
    return lo, hi


def candidates(robot, tank: Tank, fish: Fish, options: ParkOptions, start: VehiclePose | None = None):
    """(pose, resting) candidates for ``fish``, nearest the start first (see the module docstring)."""
    if tank.floor is None:
        raise ConfigurationError("the tank has no floor (a half-space with its normal up): parking needs one")
    Rm_t = np.asarray(tank.mount[:3], float)
    mount_yaw = float(tank.mount[5]) if len(tank.mount) == 6 else float(tank.mount[3])
    out = []
    heights = [(tank.resting_z, True)] + [(tank.resting_z + h, False) for h in options.hover]
    for vz, resting in heights:
        probe = VehiclePose(0.0, 0.0, vz)
        base_z = float(tank.base_pose(probe)[1][2])
        band = _band(robot, tank, fish, base_z)
        if band is None:
            continue
        lo, hi = band
        mid = (lo + hi) / 2
        radii = [mid] if options.rings <= 1 else list(np.linspace(mid - (hi - lo) / 4, mid + (hi - lo) / 4, options.rings))
        for r in radii:
            for k in range(options.bearings):
                theta = 2 * math.pi * k / options.bearings  # direction from the base to the fish
                bxy = fish.position[:2] - r * np.array([math.cos(theta), math.sin(theta)])
                for a in options.ahead:
                    yaw_base = theta - a
                    yaw_v = yaw_base - mount_yaw
                    c, s = math.cos(yaw_v), math.sin(yaw_v)
                    vxy = bxy - np.array([c * Rm_t[0] - s * Rm_t[1], s * Rm_t[0] + c * Rm_t[1]])
                    yaw_v = (yaw_v + math.pi) % (2 * math.pi) - math.pi
                    out.append((VehiclePose(float(vxy[0]), float(vxy[1]), vz, yaw_v), resting))
    if start is not None:
        out.sort(key=lambda c: _travel(start, c[0]))
    return out


def _travel(a: VehiclePose, b: VehiclePose) -> float:
    """Vehicle travel between poses [m]: the straight distance, and 0.1 m per radian turned."""
    dxy, dz, dyaw = b.offset_from(a)
    return math.hypot(dxy, dz) + 0.1 * abs(dyaw)


def drift_check(tank: Tank, pose: VehiclePose, result: PickResult, drift: Drift, resting: bool,
                resolution: float = 0.003) -> tuple[bool, float, str]:
    """The planned pick with the base at every corner of the drift box: every arm motion of its
    trajectory densely checked (``resolution``: the most an arm point moves between checks [m]),
    as planned, against the tank and the vehicle moved by the drift; the carried fish with it while
    carrying to the drop; the fish being picked left out (the jaws close on it where it is).

    Returns (ok, smallest distance [m], what failed)."""
    traj = result.trajectory
    payload = result.extras.get("payload")
    worst = float("inf")
    for corner in drift.corners(resting):
        moved = pose.moved(*corner)
        scene = tank.base_scene(moved)
        if result.fish.name in scene:
            scene.remove(result.fish.name)
        for k, phase in enumerate(result.phases):
            if phase.kind == "jaws":
                continue
            idx = np.flatnonzero(traj.phase == k)
            if not len(idx):
                continue
            jaws = float(phase.path[0, 4])
            robot = robot_with_jaws(jaws)
            if phase.carrying and phase.kind == "move" and payload is not None:
                cm = PayloadCollisionModel(robot, scene, payload)
            else:
                cm = CollisionModel(robot, scene)
            moving = np.array([not (pr.arm_joint == 0 and pr.other_name == VEHICLE_BODY) for pr in cm.pairs], dtype=bool)
            dmin, bad = _path_clearance(cm, traj.q[idx, :4], resolution, moving)
            worst = min(worst, dmin)
            if bad:
                where = f"dx {corner[0] * 100:+.0f} cm, dy {corner[1] * 100:+.0f} cm, dz {corner[2] * 100:+.0f} cm, " \
                        f"dyaw {math.degrees(corner[3]):+.0f} deg"
                return False, worst, f"{phase.name} touches the scene with the base off by {where}"
    return True, worst, ""


#: The cheap reach test lets the fish this far outside the good reach [m]: the band is measured on a
#: bare floor for a fish along and across the radius at one bearing; at other headings the grasp
#: reaches further (a fish 0.069 m out is graspable in examples/tank.toml, whose band starts at 0.08).
#: It only orders and prunes: the grasp test decides.
BAND_SLACK = 0.015
#: The cheap reach test keeps the fish's bearing this far inside the base joint's range [rad] (the
#: grasp's own limit margin, and the base joint's offset of the shoulder from its axis).
BEARING_MARGIN = math.radians(4.0)

#: The arm's start and end of a pick from a vehicle (upper arm back, forearm up): :data:`~alpha5_planner.pick.REST_Q`
#: folds the forearm into the vehicle's box when the base is mounted low under its front.
VEHICLE_REST_Q = np.radians([5.0, 120.0, 60.0, 0.0])

#: Where the jaws drop a fish by default: into a basket on the vehicle's top just behind the arm's
#: base (arm base frame [m], 8 cm above the default body's top).
VEHICLE_DROP = np.array([-0.20, 0.0, 0.30])

#: When no pose is robust to the drift asked for, the search is repeated at these fractions of it
#: and each pose states the drift it is robust to (:attr:`ParkPose.drift`).
DRIFT_LADDER = (1.0, 0.5, 0.25)


def _path_clearance(cm, path, resolution: float, pairs: np.ndarray) -> tuple[float, bool]:
    """(smallest distance over ``pairs`` [m], whether any pair touched) along ``path`` densified so
    that no arm point moves more than ``resolution`` between samples. The pairs left out are the
    mounting tube against the vehicle's box: both fixed to the base, a constant gap, not a clearance."""
    worst, touched = float("inf"), False
    for q in densify(np.atleast_2d(path), resolution):
        d = cm.distance_values(q)
        if len(d) and d.min() <= 0:
            touched = True
        if len(d) and pairs.any():
            worst = min(worst, float(d[pairs].min()))
        if touched:
            break
    return worst, touched


def park_poses(robot, tank: Tank, fish: Fish, drop, *, options: ParkOptions | None = None, start: VehiclePose | None = None,
               q_start=None) -> ParkPlan:
    """Robust vehicle poses for ``fish`` (tank frame), ranked (see the module docstring). If none
    is robust to ``options.drift``, the largest fraction of it in :data:`DRIFT_LADDER` that
    gives one (each pose's ``drift`` says which)."""
    o = options or ParkOptions()
    q_start = VEHICLE_REST_Q if q_start is None else q_start
    if o.drop_frame not in ("vehicle", "tank"):
        raise ConfigurationError(f"drop_frame must be 'vehicle' (a basket on the vehicle, the drop in the arm's base frame) "
                                 f"or 'tank', got {o.drop_frame!r}")
    drop = VEHICLE_DROP if drop is None else drop
    t0 = time.perf_counter()
    rejected = {"body": 0, "grasp": 0, "grasp under drift": 0, "pick": 0, "pick under drift": 0, "replan under drift": 0,
                "time budget": 0}
    found: list[ParkPose] = []
    cands = candidates(robot, tank, fish, o, start)
    tried = 0

    def in_band(pose, at=None) -> bool:
        """The cheap test: the fish inside the good reach (measured at the height of the pose ``at``,
        default ``pose``: a corner's height drift is left to the grasp test) and the base joint's range."""
        fb = fish_in_base(fish, tank, pose)
        band = _band(robot, tank, fish, float(tank.base_pose(pose if at is None else at)[1][2]))
        r = math.hypot(fb.position[0], fb.position[1])
        bearing = math.atan2(fb.position[1], fb.position[0]) % (2 * math.pi)
        return (band is not None and band[0] - BAND_SLACK <= r <= band[1] + BAND_SLACK
                and robot.q_min[0] + BEARING_MARGIN <= bearing <= robot.q_max[0] - BEARING_MARGIN)

    nominal: dict[int, object] = {}  # the pick planned from a pose (it does not depend on the drift)

    def full(pose, resting, d_body, drift) -> str:
        if not all(in_band(pose.moved(*c), pose) for c in drift.corners(resting)):
            rejected["grasp under drift"] += 1
            return "drift"
        if id(pose) not in nominal and not grasp_reachable(robot, tank.base_scene(pose), fish_in_base(fish, tank, pose)):
            rejected["grasp"] += 1
            return "no grasp"
        if not all(grasp_reachable(robot, tank.base_scene(pose.moved(*c)), fish_in_base(fish, tank, pose.moved(*c)))
                   for c in drift.corners(resting)):
            rejected["grasp under drift"] += 1
            return "drift"
        if id(pose) not in nominal:
            nominal[id(pose)] = pick(robot, tank.base_scene(pose), fish_in_base(fish, tank, pose),
                                     drop_in_base(drop, tank, pose, o.drop_frame), q_start=q_start, seed=o.seed)
        res = nominal[id(pose)]
        if not res.success:
            rejected["pick"] += 1
            return "no pick"
        ok, clearance, _why = drift_check(tank, pose, res, drift, resting)
        if not ok:
            rejected["pick under drift"] += 1
            return "drift"
        if o.replan_corners:  # the whole pick planned again from every corner (where the base may really be)
            for c in drift.corners(resting):
                m = pose.moved(*c)
                r = pick(robot, tank.base_scene(m), fish_in_base(fish, tank, m), drop_in_base(drop, tank, m, o.drop_frame),
                         q_start=q_start, seed=o.seed)
                if not r.success:
                    rejected["replan under drift"] += 1
                    return "drift"
        body_drift = min(tank.body_clearance(pose.moved(*c), resting=resting)[0] for c in drift.corners(resting))
        found.append(ParkPose(fish.name, pose, resting, True, "", res, clearance, d_body,
                              _travel(start, pose) if start is not None else 0.0, body_drift, drift))
        return "found"

    # the cheap tests for every candidate: the box clear of the tank, and the largest step of the
    # drift ladder at which the fish stays inside the good reach from every corner
    t0 = time.perf_counter()  # the time budget is the chain's below
    levels: dict[float, list] = {f: [] for f in DRIFT_LADDER}
    for pose, resting in cands:
        tried += 1
        d_body, _ = tank.body_clearance(pose, resting=resting)
        if d_body <= BODY_MARGIN:
            rejected["body"] += 1
            continue
        if not in_band(pose):
            rejected["grasp"] += 1
            continue
        best = next((f for f in DRIFT_LADDER if all(in_band(pose.moved(*c), pose) for c in o.drift.scaled(f).corners(resting))),
                    None)
        if best is None:
            rejected["grasp under drift"] += 1
            continue
        levels[best].append((pose, resting, d_body))
    # then the whole chain, the most robust candidates first (nearest first within a step); a
    # candidate failing only its drift is tried again at the next step down
    dead: set[int] = set()
    carried: list = []
    for f in DRIFT_LADDER:
        if found:
            break
        for pose, resting, d_body in levels[f] + carried:
            if len(found) >= o.wanted:
                break
            if time.perf_counter() - t0 > o.time_budget_s:
                rejected["time budget"] += 1
                break
            if id(pose) in dead:
                continue
            verdict = full(pose, resting, d_body, o.drift.scaled(f))
            if verdict == "no grasp" or verdict == "no pick":
                dead.add(id(pose))
        carried = [c for c in levels[f] + carried if id(c[0]) not in dead]
    found.sort(key=lambda p: (p.body_drift_clearance <= 0, -round(p.clearance, 3), p.travel))
    return ParkPlan(fish, found, rejected, tried, time.perf_counter() - t0)


def visit_order(poses: list[VehiclePose], start: VehiclePose | None = None) -> list[int]:
    """The order to visit ``poses`` for the least travel (:func:`_travel`, an open path from
    ``start`` or from the first pose): nearest neighbour, then 2-opt until no swap shortens it."""
    n = len(poses)
    if n <= 1:
        return list(range(n))
    nodes = ([start] if start is not None else []) + list(poses)
    off = 1 if start is not None else 0
    D = np.array([[_travel(a, b) for b in nodes] for a in nodes])
    first = 0
    route = [first]
    left = set(range(len(nodes))) - {first}
    while left:
        nxt = min(left, key=lambda j: D[route[-1], j])
        route.append(nxt)
        left.remove(nxt)

    def length(r):
        return sum(D[r[i], r[i + 1]] for i in range(len(r) - 1))

    improved = True
    while improved:
        improved = False
        for i in range(1, len(route) - 1):
            for j in range(i + 1, len(route)):
                cand = route[:i] + route[i:j + 1][::-1] + route[j + 1:]
                if length(cand) < length(route) - 1e-12:
                    route, improved = cand, True
    return [k - off for k in route if k >= off]


def route_length(poses: list[VehiclePose], order: list[int], start: VehiclePose | None = None) -> float:
    seq = ([start] if start is not None else []) + [poses[k] for k in order]
    return float(sum(_travel(a, b) for a, b in zip(seq, seq[1:])))


def plot_park(tank: Tank, plans: list[ParkPlan], path, *, order: list[int] | None = None, start: VehiclePose | None = None,
              title: str | None = None) -> None:
    """The tank from above: its walls and fittings, the fish, the recommended vehicle poses (the
    best of each fish filled, the others outlined) and the route between them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    fig, ax = plt.subplots(figsize=(8, 7))
    pts = [p.fish.position[:2] for p in plans] + [pp.pose.vector()[:2] for p in plans for pp in p.poses]
    if start is not None:
        pts.append(start.vector()[:2])
    pts = np.array(pts) if pts else np.zeros((1, 2))
    lo, hi = pts.min(axis=0) - 0.6, pts.max(axis=0) + 0.6
    for o in tank.scene:
        if o.kind == "halfspace":
            n = np.asarray(o.spec["normal"], float)
            d = float(o.spec["offset"])
            if abs(n[2]) > 0.99:
                continue  # the floor (or a ceiling)
            _halfspace_line(ax, n, d, lo, hi)
            continue
        _footprint(ax, tank.scene, o)
    for p in plans:
        f = p.fish
        a = f.axis[:2] * f.length / 2
        ax.plot([f.position[0] - a[0], f.position[0] + a[0]], [f.position[1] - a[1], f.position[1] + a[1]], color="crimson",
                lw=4, solid_capstyle="round")
        ax.annotate(f.name, f.position[:2], textcoords="offset points", xytext=(6, 6), color="crimson", fontsize=8)
        for k, pp in enumerate(p.poses):
            R, t = pp.pose.transform()
            L, W = tank.body[0] / 2, tank.body[1] / 2
            corners = np.array([[L, W, 0], [L, -W, 0], [-L, -W, 0], [-L, W, 0]]) @ R.T + t
            ax.add_patch(Polygon(corners[:, :2], closed=True, fill=k == 0, alpha=0.35 if k == 0 else 0.8,
                                 ec="#1d3557", fc="#457b9d", lw=1.5 if k == 0 else 0.6, ls="-" if k == 0 else "--"))
            Rb, tb = tank.base_pose(pp.pose)
            ax.plot(*tb[:2], "o", color="#1d3557", ms=4)
    if order is not None:
        seq = ([start.vector()[:2]] if start is not None else []) + [plans[k].best.pose.vector()[:2] for k in order if plans[k].best]
        seq = np.array(seq)
        if len(seq) > 1:
            ax.plot(seq[:, 0], seq[:, 1], "-", color="#e76f51", lw=1.2, alpha=0.8, label="route")
            for i, s in enumerate(seq[1:] if start is not None else seq):
                ax.annotate(str(i + 1), s, color="#e76f51", fontsize=9, fontweight="bold", xytext=(-12, -12),
                            textcoords="offset points")
    if start is not None:
        ax.plot(*start.vector()[:2], "s", color="k", ms=7, label="vehicle now")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (tank)")
    ax.set_ylabel("y [m] (tank)")
    ax.set_title(title or f"{tank.scene.name}: where to park (best pose filled, arm base dotted)")
    if order is not None or start is not None:
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _halfspace_line(ax, n, d, lo, hi):
    """The wall n . x = d (solid on the side n . x <= d) across the plot, hatched on its solid side."""
    n2 = n[:2] / np.linalg.norm(n[:2])
    d2 = d / np.linalg.norm(n[:2])
    p0 = n2 * d2
    tdir = np.array([-n2[1], n2[0]])
    span = float(np.linalg.norm(hi - lo)) * 2
    a, b = p0 - span * tdir, p0 + span * tdir
    ax.fill([a[0], b[0], b[0] - span * n2[0], a[0] - span * n2[0]], [a[1], b[1], b[1] - span * n2[1], a[1] - span * n2[1]],
            color="#bdbdbd", alpha=0.6, lw=0)
    ax.plot([a[0], b[0]], [a[1], b[1]], color="k", lw=1.5)


def _footprint(ax, scene: Scene, o):
    """An obstacle's outline seen from above (the convex hull of points on its surface)."""
    import coal

    p, R = scene.pose(o.name)
    g = o.geometry
    if isinstance(g, coal.Box):
        h = np.asarray(g.halfSide)
        local = np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    elif isinstance(g, (coal.Cylinder, coal.Capsule)):
        r, hl = g.radius, g.halfLength + (g.radius if isinstance(g, coal.Capsule) else 0.0)
        a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        ring = np.column_stack([r * np.cos(a), r * np.sin(a)])
        local = np.vstack([np.column_stack([ring, np.full(len(a), z)]) for z in (-hl, hl)])
    elif isinstance(g, coal.Sphere):
        a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        local = np.column_stack([max(g.radius, 0.005) * np.cos(a), max(g.radius, 0.005) * np.sin(a), np.zeros(len(a))])
    else:
        local = np.zeros((1, 3))
    w = local @ R.T + p
    from scipy.spatial import ConvexHull

    try:
        hull = ConvexHull(w[:, :2])
        poly = w[hull.vertices, :2]
    except Exception:
        poly = w[:, :2]
    from matplotlib.patches import Polygon

    ax.add_patch(Polygon(poly, closed=True, fc="#8d99ae", ec="k", alpha=0.7, lw=0.8))
    ax.annotate(o.name, w[:, :2].mean(axis=0), fontsize=7, ha="center", color="#2b2d42")


__all__ = ["ParkOptions", "ParkPose", "ParkPlan", "park_poses", "drift_check", "candidates", "visit_order", "route_length",
           "plot_park", "VEHICLE_DROP", "DRIFT_LADDER", "VEHICLE_REST_Q", "fish_in_base", "drop_in_base", "BODY_MARGIN"]
