"""roboplan (C++ RRT-Connect on Pinocchio 4.1 + Coal 3.0, like us): the benchmark peers and the escape of ``auto``.

Two models of the arm are given to the peer, and the benchmark runs both:

- ``roboplan``: the **project-equivalent** model, written here (:func:`equivalent_urdf`,
  :func:`equivalent_srdf`): every collision shape of the project on a link of its own (fixed to
  its body), each capsule as a cylinder plus two end spheres, every arm shape inflated by half the
  margin and every obstacle by the other half (so "not touching" is "farther than the margin"),
  half-spaces as 20 m boxes, and the SRDF enabling exactly the self pairs of
  :meth:`~alpha5_planner.robot.Robot.self_collision_pairs`;
- ``roboplan-as-is``: the shipped ``urdf/alpha5.urdf`` (URDF cylinders, no caps) with the shipped
  ``urdf/alpha5.srdf``, obstacles as they are: what a user gets out of the box.

Both are planned with ``RRTOptions(rrt_connect=True)`` and roboplan's defaults (0.05 rad edge
step, bisection), then ``PathShortcutter``. Their paths are judged by ``plan()``'s independent
dense check like every other method: a path roboplan returned as a success that the check rejects
gets status ``invalid path``, which the benchmark counts per method.
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..collision import deadline as overall
from ..exceptions import PlanningError
from ..planning.core import PlanResult, Problem, Status, resolve_options

JOINTS = ("base", "shoulder", "elbow", "wrist")
_HALF_SPACE_BOX = 20.0  # [m] edge of the box standing in for a half-space


def _roboplan():
    try:
        import roboplan.core as rc
        import roboplan.rrt as rr
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise PlanningError("roboplan is not installed; install it with `pip install roboplan`") from e
    return rc, rr


@dataclass(frozen=True)
class RoboplanOptions:
    """Options of the roboplan peers.

    Attributes:
        time_limit: RRT-Connect's budget [s].
        step: roboplan's edge collision-check step [rad] (its default 0.05).
        margin: clearance asked of the equivalent model [m], split between arm and obstacles.
        shortcut: run roboplan's ``PathShortcutter`` on the result.
        max_nodes: RRT tree size limit.
    """

    time_limit: float = 5.0
    step: float = 0.05
    margin: float = 0.003
    shortcut: bool = True
    max_nodes: int = 100000

    def __post_init__(self):
        if not (self.time_limit > 0 and self.step > 0 and self.margin >= 0 and self.max_nodes > 0):
            raise PlanningError("RoboplanOptions: time_limit, step and max_nodes must be > 0, margin >= 0")


def _f(x: float) -> str:
    return f"{x:.9g}"


def _origin(T) -> str:
    from ..urdf import matrix_to_rpy

    r = matrix_to_rpy(T[:3, :3])
    return f'<origin xyz="{" ".join(_f(v) for v in T[:3, 3])}" rpy="{" ".join(_f(v) for v in r)}"/>'


def equivalent_urdf(margin: float = 0.003) -> str:
    """The project's collision model as a URDF a peer can load: one shape per link, capsules as a
    cylinder and two spheres, each inflated by ``margin / 2`` [m]."""
    from ..urdf import urdf_text

    text = urdf_text()
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    h = margin / 2
    extra = []
    for link in root.findall("link"):
        for col in link.findall("collision"):
            name = col.get("name")
            geo = col.find("geometry")
            org = col.find("origin")
            shape = geo[0]
            parts = []
            if shape.tag == "cylinder":  # read as a capsule by the project
                r, L = float(shape.get("radius")) + h, float(shape.get("length"))
                parts.append(f'<collision>{ET.tostring(org, encoding="unicode").strip()}<geometry><cylinder radius="{_f(r)}" length="{_f(L)}"/></geometry></collision>')
                xyz = np.array([float(v) for v in org.get("xyz").split()])
                rpy = np.array([float(v) for v in org.get("rpy").split()])
                from ..scene import rpy_matrix

                axis = rpy_matrix(rpy)[:, 2]
                for sgn in (-1, 1):
                    c = xyz + sgn * axis * L / 2
                    parts.append(f'<collision><origin xyz="{" ".join(_f(v) for v in c)}" rpy="0 0 0"/><geometry><sphere radius="{_f(r)}"/></geometry></collision>')
            elif shape.tag == "box":
                size = [float(v) + 2 * h for v in shape.get("size").split()]
                parts.append(f'<collision>{ET.tostring(org, encoding="unicode").strip()}<geometry><box size="{" ".join(_f(v) for v in size)}"/></geometry></collision>')
            else:  # pragma: no cover - the generator writes only cylinders and boxes
                raise PlanningError(f"unexpected collision shape {shape.tag!r} in the URDF")
            link.remove(col)
            extra.append((link.get("name"), name, parts))
    body = ET.tostring(root, encoding="unicode")
    add = []
    for parent, name, parts in extra:
        add.append(f'  <link name="shape_{name}">' + "".join(parts) + "</link>")
        add.append(f'  <joint name="fix_{name}" type="fixed"><parent link="{parent}"/><child link="shape_{name}"/>'
                   '<origin xyz="0 0 0" rpy="0 0 0"/></joint>')
    return body.replace("</robot>", "\n".join(add) + "\n</robot>")


def equivalent_srdf(robot) -> str:
    """SRDF of :func:`equivalent_urdf`: every shape-link pair disabled except the project's self pairs."""
    objs = robot.collision_model.geometryObjects
    names = [g.name for g in objs]
    checked = {frozenset((names[i], names[j])) for i, j in robot.self_collision_pairs()}
    out = ['<?xml version="1.0"?>', '<robot name="alpha5">', '  <group name="arm"><chain base_link="base_link" tip_link="wrist_link"/></group>']
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if frozenset((a, b)) not in checked:
                out.append(f'  <disable_collisions link1="shape_{a}" link2="shape_{b}" reason="Never"/>')
    out.append("</robot>")
    return "\n".join(out) + "\n"


@lru_cache(maxsize=4)
def _base_scene(kind: str, margin: float):
    rc, _ = _roboplan()
    from ..robot import load_robot, urdf_path

    if kind == "equivalent":
        robot = load_robot()
        desc = rc.loadUrdfSceneDescriptionFromXml(equivalent_urdf(margin))
        srdf = equivalent_srdf(robot)
    else:
        path = urdf_path()
        desc = rc.loadUrdfSceneDescriptionFromXml(path.read_text())
        srdf = (path.parent / "alpha5.srdf").read_text()
    return desc, srdf


def obstacle_specs(scene, inflate: float, only=None) -> list[dict]:
    """The scene's obstacles (only those named in ``only``, if given) as the primitives the peers
    take, each grown by ``inflate`` [m]: capsules as a cylinder and two spheres, half-spaces as
    20 m boxes. Each is ``{"name", "type": sphere | box | cylinder, "size", "T" (4 x 4)}``; the
    roboplan scene and the mplib worker are both built from these."""
    import coal

    out = []
    for o in scene if only is None else (scene.obstacle(n) for n in only):
        p, R = scene.pose(o.name)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        g, h, nm = o.geometry, inflate, f"obstacle_{o.name}"
        if isinstance(g, coal.Sphere):
            out.append({"name": nm, "type": "sphere", "size": [g.radius + h], "T": T.tolist()})
        elif isinstance(g, coal.Box):
            out.append({"name": nm, "type": "box", "size": (2 * np.asarray(g.halfSide) + 2 * h).tolist(), "T": T.tolist()})
        elif isinstance(g, coal.Cylinder):
            out.append({"name": nm, "type": "cylinder", "size": [g.radius + h, 2 * g.halfLength + 2 * h], "T": T.tolist()})
        elif isinstance(g, coal.Capsule):
            out.append({"name": nm, "type": "cylinder", "size": [g.radius + h, 2 * g.halfLength], "T": T.tolist()})
            for k, sgn in enumerate((-1, 1)):
                Ts = T.copy()
                Ts[:3, 3] = p + sgn * R[:, 2] * g.halfLength
                out.append({"name": f"{nm}_cap{k}", "type": "sphere", "size": [g.radius + h], "T": Ts.tolist()})
        elif isinstance(g, coal.Halfspace):
            import pinocchio as pin

            n = np.asarray(g.n, dtype=float)
            n = n / np.linalg.norm(n)
            z = np.array([0.0, 0.0, 1.0])
            axis = np.cross(z, n)
            if np.linalg.norm(axis) < 1e-9:
                Rb = np.eye(3) if n[2] > 0 else np.diag([1.0, -1.0, -1.0])
            else:
                Rb = pin.exp3(axis / np.linalg.norm(axis) * math.acos(float(np.clip(z @ n, -1, 1))))
            Tb = np.eye(4)
            Tb[:3, :3] = R @ Rb
            Tb[:3, 3] = R @ (n * (g.d + h - _HALF_SPACE_BOX / 2)) + p
            out.append({"name": nm, "type": "box", "size": [_HALF_SPACE_BOX] * 3, "T": Tb.tolist()})
        else:
            raise PlanningError(f"obstacle {o.name!r}: the peer planners support spheres, boxes, cylinders, capsules and half-spaces, not {type(g).__name__}")
    return out



#: Most obstacles :func:`roboplan_scene` builds a scene of (more: PlanningError; ``auto`` then escapes with OMPL).
MAX_OBSTACLES = 100


def roboplan_scene(scene, kind: str = "equivalent", margin: float = 0.003, only=None):
    """A roboplan ``Scene`` of the arm (``kind``: "equivalent" or "as-is") and ``scene``'s obstacles
    (only those named in ``only``, if given), as :func:`obstacle_specs` describes them."""
    rc, _ = _roboplan()
    desc, srdf = _base_scene(kind, margin if kind == "equivalent" else 0.0)
    rs = rc.Scene("alpha5", desc)
    rs.importSrdf(srdf)
    colour = np.array([0.8, 0.2, 0.2, 1.0])
    specs = obstacle_specs(scene, margin / 2 if kind == "equivalent" else 0.0, only)
    if len(specs) > MAX_OBSTACLES:
        raise PlanningError(
            f"{len(specs)} obstacles: roboplan's scene is built one obstacle at a time at a cost that grows with the "
            f"number already there (300 small spheres took over 50 s); at most {MAX_OBSTACLES} are given to it"
        )
    for s in specs:
        overall.check()  # plan()'s one time limit
        T = np.asfortranarray(np.asarray(s["T"], dtype=float))
        if s["type"] == "sphere":
            rs.addSphereGeometry(s["name"], "universe", rc.Sphere(*s["size"]), T, colour)
        elif s["type"] == "box":
            rs.addBoxGeometry(s["name"], "universe", rc.Box(*s["size"]), T, colour)
        else:  # cylinder
            rs.addCylinderGeometry(s["name"], "universe", rc.Cylinder(*s["size"]), T, colour)
    names = [s["name"] for s in specs]
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    if pairs:
        rs.setCollisions(pairs, False)  # obstacle-obstacle pairs off
    return rs


def _plan(problem: Problem, options, rng, kind: str, method: str) -> PlanResult:
    rc, rr = _roboplan()
    o = resolve_options(RoboplanOptions, options)
    t0 = time.perf_counter()
    rs = roboplan_scene(problem.scene, kind, o.margin)
    seed = int(rng.integers(1, 2**31 - 1))
    rs.setRngSeed(seed)
    opts = rr.RRTOptions(group_name="arm", rrt_connect=True, max_planning_time=float(o.time_limit),
                         collision_check_step_size=float(o.step), max_nodes=int(o.max_nodes))
    planner = rr.RRT(rs, opts)
    planner.setRngSeed(seed)
    t1 = time.perf_counter()
    try:
        jp = planner.plan(rc.JointConfiguration(list(JOINTS), problem.q_start), rc.JointConfiguration(list(JOINTS), problem.q_goal))
        path = np.array(jp.positions, dtype=float)
    except Exception as e:  # roboplan raises when it finds no path
        return PlanResult(status=Status.NO_PATH, path=problem.q_start[None, :].copy(), iterations=0,
                          time_s=time.perf_counter() - t0, method=method, message=f"roboplan: {e}",
                          timings={"setup": t1 - t0, "rrtconnect": time.perf_counter() - t1})
    t2 = time.perf_counter()
    if o.shortcut and len(path) > 2:
        sc = rc.PathShortcutter(rs, rc.PathShortcuttingOptions(group_name="arm", max_step_size=float(o.step), seed=seed))
        path = np.array(sc.shortcut(jp).positions, dtype=float)
    t3 = time.perf_counter()
    ok = path.ndim == 2 and len(path) >= 1  # time_s: planning and shortcutting; building the scene is in timings["setup"]
    return PlanResult(
        status=Status.SUCCESS if ok else Status.NO_PATH, path=path if ok else problem.q_start[None, :].copy(),
        iterations=len(path), time_s=t3 - t1, method=method,
        message=f"roboplan RRT-Connect ({kind} model): {len(path)} states",
        timings={"setup": t1 - t0, "rrtconnect": t2 - t1, "shortcut": t3 - t2}, extras={"roboplan_seed": seed},
    )


def plan_roboplan(problem: Problem, options, rng) -> PlanResult:
    """Method ``"roboplan"``: roboplan on the project-equivalent model (:class:`RoboplanOptions`)."""
    return _plan(problem, options, rng, "equivalent", "roboplan")


def plan_roboplan_as_is(problem: Problem, options, rng) -> PlanResult:
    """Method ``"roboplan-as-is"``: roboplan on the shipped URDF and SRDF (:class:`RoboplanOptions`)."""
    return _plan(problem, options, rng, "as-is", "roboplan-as-is")


_SCENES: "collections.OrderedDict[str, object]" = collections.OrderedDict()


def _cached_scene(scene, margin: float, only: tuple):
    """:func:`roboplan_scene` (equivalent model) of ``scene``'s obstacles ``only`` as they are now,
    built once per content: the key is the primitives the roboplan scene is made of
    (:func:`obstacle_specs`: names, shapes, sizes, poses) and the margin, so the same obstacles
    where they were reuse it (building one costs 1-4 ms) and a moved one builds a new one."""
    specs = obstacle_specs(scene, margin / 2, only)
    key = repr((float(margin), [(s["name"], s["type"], s["size"], s["T"]) for s in specs]))
    rs = _SCENES.get(key)
    if rs is not None:
        _SCENES.move_to_end(key)
        return rs
    rs = roboplan_scene(scene, "equivalent", margin, only=only)
    _SCENES[key] = rs
    while len(_SCENES) > 8:
        _SCENES.popitem(last=False)
    return rs


def bridge(collision, q_a, q_b, time_limit: float, rng, *, margin: float = 0.003, certify_margin: float = 0.001,
           step: float = 0.05, shortcut: bool = True, tries: int = 1, good_enough: float = 1.3,
           connection: float = 1.0, shortcut_iterations: int = 30):
    """A path ``q_a -> q_b`` from roboplan's C++ RRT-Connect on the project-equivalent model of
    ``collision.scene`` (margin ``margin`` [m]), **certified by the project's own check** before it
    is returned: :meth:`CollisionModel.check_path` (conservative advancement, every pair farther
    than ``certify_margin`` [m] along every edge). Returns ``(path or None, message)``; None when
    roboplan finds nothing within ``time_limit`` [s] or its path fails the certification (the
    caller then falls back to OMPL on the project's model).

    RRT-Connect's first path can go the long way round (the base has almost a whole turn of
    travel): up to ``tries`` runs, each with its own seed from ``rng``, stop at the first certified
    path no longer than ``good_enough`` times the straight distance ``|q_b - q_a|`` (+ 0.2 rad) and
    otherwise return the shortest certified one. ``connection``: RRT-Connect's longest extension
    [rad] (roboplan's default 3 rad makes wide detours: measured on the benchmark's stuck
    configurations, the 90th percentile of length / straight distance is 8.3 with it, 4.4 with
    1 rad, for the same median time); ``shortcut_iterations``: of roboplan's ``PathShortcutter``
    (its default 100; 30 cut the slowest escapes' time by a third)."""
    rc, rr = _roboplan()
    if tries < 1:
        raise PlanningError(f"tries must be >= 1, got {tries}")
    t_end = time.perf_counter() + min(time_limit, overall.remaining())  # within plan()'s one time limit
    # only the obstacles the collision model kept: the others provably never come within its
    # culling distance (> margin) of the arm, and the path is certified by the project's check anyway
    rs = _cached_scene(collision.scene, margin, tuple(collision._obstacle_geom))
    q_a, q_b = np.asarray(q_a, float), np.asarray(q_b, float)
    enough = good_enough * float(np.linalg.norm(q_b - q_a)) + 0.2
    best, best_len, why = None, math.inf, ""
    for k in range(tries):
        left = t_end - time.perf_counter()
        if left <= 0:
            why = why or "roboplan RRT-Connect: no time left"
            break
        seed = int(rng.integers(1, 2**31 - 1))
        rs.setRngSeed(seed)
        opts = rr.RRTOptions(group_name="arm", rrt_connect=True, max_planning_time=float(left),
                             collision_check_step_size=float(step), max_nodes=100000,
                             max_connection_distance=float(connection))
        planner = rr.RRT(rs, opts)
        planner.setRngSeed(seed)
        try:
            jp = planner.plan(rc.JointConfiguration(list(JOINTS), q_a), rc.JointConfiguration(list(JOINTS), q_b))
        except Exception as e:  # roboplan raises when it finds no path
            why = f"roboplan RRT-Connect: {e}"
            continue
        if shortcut:
            jp = rc.PathShortcutter(rs, rc.PathShortcuttingOptions(group_name="arm", max_step_size=float(step), seed=seed,
                                                                   max_iters=int(shortcut_iterations))).shortcut(jp)
        path = np.array(jp.positions, dtype=float)
        path[0], path[-1] = q_a, q_b
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        if length >= best_len:
            continue
        pc = collision.check_path(path, margin=certify_margin)
        if not pc.ok:
            why = f"roboplan's path failed the project's check ({pc.reason})"
            continue
        best, best_len = path, length
        if length <= enough:
            break
    if best is None:
        return None, why
    return best, f"roboplan RRT-Connect: {len(best)} states, {best_len:.2f} rad, certified at {certify_margin * 1000:.1f} mm"
