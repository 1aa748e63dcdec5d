"""The packaged scenes and the fixed set of feasible queries: a room of their own, used by
:mod:`~alpha5_planner.batch` (a task's scene by name) and :mod:`~alpha5_planner.benchmark` (the
queries it plans); ``alpha5_planner.benchmark.queries`` re-exports it.

Three scenes ship with the package (``alpha5_planner/benchmark/scenes/*.toml``):

- ``free``: no obstacles; only the arm's own links constrain it (self-collision);
- ``tank_corner``: the floor and two walls of a tank corner as half-spaces;
- ``clutter``: spheres, boxes and cylinders inside the arm's reach.

The queries (``alpha5_planner/benchmark/scenes/queries.json``) are generated once by
``scripts/make_benchmark_queries.py`` (:func:`generate_queries`) and shipped, so every run of the
benchmark plans the same queries. Each query's start and goal have a clearance of at least
``clearance`` (5 mm), are at least ``min_separation`` apart in joint space, and were connected by
OMPL RRT-Connect with a generous budget when generated (so every query is feasible); for most of
them the straight joint-space line between start and goal collides. :func:`query_stats` reports
the fraction.
"""

from __future__ import annotations

import importlib.resources
import json
import math
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from .exceptions import PlanningError, SceneError
from .scene import Scene

SCENE_NAMES: tuple[str, ...] = ("free", "tank_corner", "clutter")
QUERIES_FILE = "queries.json"
#: Queries per scene in the ``--quick`` subset (the first ones of each scene).
QUICK_PER_SCENE = 10


def scenes_dir() -> Path:
    """The package folder holding the scene TOML files and the query set."""
    # the files stay in the benchmark's folder; found from the top package, without importing the benchmark
    return Path(str(importlib.resources.files("alpha5_planner") / "benchmark" / "scenes"))


def scene_path(name: str) -> Path:
    """Path of a packaged scene, or :class:`SceneError` naming the scenes there are."""
    if name not in SCENE_NAMES:
        raise SceneError(f"no packaged scene {name!r}; scenes are: {', '.join(SCENE_NAMES)}")
    return scenes_dir() / f"{name}.toml"


def load_scene(name: str) -> Scene:
    """A packaged benchmark scene by name (a fresh :class:`Scene` on every call)."""
    return Scene.from_toml(scene_path(name))


@dataclass(frozen=True)
class BenchmarkQuery:
    """One benchmark query.

    Attributes:
        id: unique name, ``<scene>-<k>``.
        scene: a name in :data:`SCENE_NAMES`.
        q_start, q_goal: joint vectors [rad] (tuples of 4 floats).
        straight_line_collides: whether the straight joint-space segment leaves free space.
        clearance_start, clearance_goal: their smallest distance to anything [m].
    """

    id: str
    scene: str
    q_start: tuple[float, ...]
    q_goal: tuple[float, ...]
    straight_line_collides: bool
    clearance_start: float = math.nan
    clearance_goal: float = math.nan

    @property
    def start(self) -> np.ndarray:
        return np.array(self.q_start, dtype=float)

    @property
    def goal(self) -> np.ndarray:
        return np.array(self.q_goal, dtype=float)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["q_start"], d["q_goal"] = list(self.q_start), list(self.q_goal)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "BenchmarkQuery":
        try:
            return cls(
                id=str(d["id"]), scene=str(d["scene"]), q_start=tuple(float(v) for v in d["q_start"]),
                q_goal=tuple(float(v) for v in d["q_goal"]), straight_line_collides=bool(d["straight_line_collides"]),
                clearance_start=float(d.get("clearance_start", math.nan)), clearance_goal=float(d.get("clearance_goal", math.nan)),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise PlanningError(f"a benchmark query needs id, scene, q_start, q_goal, straight_line_collides; got {d!r}") from e


def queries_path() -> Path:
    return scenes_dir() / QUERIES_FILE


@lru_cache(maxsize=4)
def _load_file(path: str) -> tuple[dict, tuple[BenchmarkQuery, ...]]:
    p = Path(path)
    if not p.is_file():
        raise PlanningError(f"the benchmark query set {path!r} is missing; run scripts/make_benchmark_queries.py")
    data = json.loads(p.read_text())
    return data.get("generator", {}), tuple(BenchmarkQuery.from_dict(d) for d in data["queries"])


def load_queries(quick: bool = False, path=None, scenes=None) -> list[BenchmarkQuery]:
    """The shipped query set (or the file at ``path``); ``quick``: the first
    :data:`QUICK_PER_SCENE` queries of each scene. ``scenes`` restricts to those scene names."""
    _, qs = _load_file(str(path or queries_path()))
    out = list(qs)
    if scenes is not None:
        unknown = sorted(set(scenes) - set(SCENE_NAMES))
        if unknown:
            raise SceneError(f"no packaged scene {unknown[0]!r}; scenes are: {', '.join(SCENE_NAMES)}")
        out = [q for q in out if q.scene in scenes]
    if quick:
        seen: dict[str, int] = {}
        kept = []
        for q in out:
            seen[q.scene] = seen.get(q.scene, 0) + 1
            if seen[q.scene] <= QUICK_PER_SCENE:
                kept.append(q)
        out = kept
    return out


def query_stats(queries) -> dict:
    """Counts per scene and the fraction whose straight line collides."""
    queries = list(queries)
    per = {}
    for s in SCENE_NAMES:
        qs = [q for q in queries if q.scene == s]
        if qs:
            per[s] = {"n": len(qs), "straight_line_collides": float(np.mean([q.straight_line_collides for q in qs]))}
    return {
        "n": len(queries),
        "straight_line_collides": float(np.mean([q.straight_line_collides for q in queries])) if queries else math.nan,
        "per_scene": per,
    }


def _sample_free(collision, rng: np.random.Generator, clearance: float, tries: int = 10000) -> tuple[np.ndarray, float]:
    robot = collision.robot
    for _ in range(tries):
        q = robot.random_q(rng)
        d = collision.min_distance(q)
        if d >= clearance:
            return q, d
    raise PlanningError(f"no configuration with clearance >= {clearance} m in {tries} samples")


def _colliding_pair(collision, rng, clearance, min_separation, line_resolution, tries: int = 2000):
    """A free start and a free goal beyond a collision on the straight line from it.

    Casts a ray from a free start along a random joint direction (steps of 0.02 rad) and takes
    the goal among the free configurations (clearance >= ``clearance``) found after the ray has
    crossed a collision, at least ``min_separation`` from the start.
    """
    robot = collision.robot
    for _ in range(tries):
        qa, da = _sample_free(collision, rng, clearance)
        u = rng.normal(size=4)
        u /= np.linalg.norm(u)
        crossed, beyond = False, []
        for t in np.arange(0.02, 7.0, 0.02):
            q = qa + t * u
            if not robot.within_limits(q):
                break
            d = collision.min_distance(q)
            if d <= 0.0:
                crossed = True
            elif crossed and d >= clearance and t >= min_separation:
                beyond.append((q, d))
        if not beyond:
            continue
        qb, db = beyond[int(rng.integers(len(beyond)))]
        if not collision.check_path(np.array([qa, qb]), resolution=line_resolution).ok:
            return qa, float(da), qb, float(db)
    return None


def generate_queries(
    n_per_scene: int = 70,
    seed: int = 2024,
    *,
    scenes=SCENE_NAMES,
    colliding_fraction: float = 0.85,
    clearance: float = 0.005,  # [m]
    min_separation: float = 1.0,  # [rad] between start and goal
    time_limit: float = 20.0,  # [s] the OMPL feasibility check's budget
    line_resolution: float = 0.002,  # [m]
    progress: bool = True,
) -> tuple[list[BenchmarkQuery], dict]:
    """Draw feasible queries, ``n_per_scene`` per scene, seeded by ``(seed, scene index)``.

    For a share ``colliding_fraction`` of the queries the goal is found by casting a ray from a
    free start until it has crossed a collision (:func:`_colliding_pair`; in free space two random
    free configurations almost never collide on the line, so drawing goals until one does would
    not end); the others are two independent free configurations. A query is
    kept only if OMPL RRT-Connect (margin 3 mm) connects it within ``time_limit`` [s]. Returns the
    queries and a summary (queries rejected as infeasible, draws that found no colliding pair in
    2000 tries, the colliding fraction).
    """
    from tqdm import tqdm

    from .collision.model import CollisionModel
    from .planners.ompl_rrt import connect_result
    from .robot import load_robot

    robot = load_robot()
    out: list[BenchmarkQuery] = []
    rejected, no_pairs = {}, {}
    bar = tqdm(total=n_per_scene * len(scenes), desc="queries", disable=not progress, unit="query")
    for si, name in enumerate(scenes):
        cm = CollisionModel(robot, load_scene(name))
        rng = np.random.default_rng([seed, si])
        k, rej, no_pair = 0, 0, 0
        while k < n_per_scene:
            if rng.uniform() < colliding_fraction:
                pair = None
                for _ in range(5):  # keep to the drawn kind: re-rolling would bias to easy lines
                    pair = _colliding_pair(cm, rng, clearance, min_separation, line_resolution)
                    if pair is not None:
                        break
                    no_pair += 1
                if pair is None:
                    raise PlanningError(f"scene {name!r}: no start/goal pair with a colliding straight line found")
                qa, da, qb, db = pair
                collides = True
            else:
                qa, da = _sample_free(cm, rng, clearance)
                qb, db = _sample_free(cm, rng, clearance)
                if np.linalg.norm(qb - qa) < min_separation:
                    continue
                collides = not cm.check_path(np.array([qa, qb]), resolution=line_resolution).ok
            res = connect_result(cm, qa, qb, time_limit, rng, margin=0.003, simplify=False)
            if res.path is None:
                rej += 1
                continue
            out.append(BenchmarkQuery(f"{name}-{k:03d}", name, tuple(map(float, qa)), tuple(map(float, qb)), bool(collides), float(da), float(db)))
            k += 1
            bar.update(1)
        rejected[name] = rej
        no_pairs[name] = no_pair
    bar.close()
    summary = {
        "seed": seed, "n_per_scene": n_per_scene, "colliding_fraction_target": colliding_fraction,
        "clearance_m": clearance, "min_separation_rad": min_separation, "ompl_time_limit_s": time_limit,
        "line_resolution_m": line_resolution, "rejected_infeasible": rejected,
        "no_colliding_pair_found": no_pairs, **query_stats(out),
    }
    return out, summary


def write_queries(queries, summary: dict, path=None) -> Path:
    path = Path(path or queries_path())
    data = {"version": 1, "generator": summary, "queries": [q.to_dict() for q in queries]}
    path.write_text(json.dumps(data, indent=1) + "\n")
    _load_file.cache_clear()
    return path


__all__ = [
    "QUERIES_FILE", "QUICK_PER_SCENE", "SCENE_NAMES", "BenchmarkQuery", "generate_queries", "load_queries",
    "load_scene", "queries_path", "query_stats", "scene_path", "scenes_dir", "write_queries",
]
