"""Many fish: random dead fish on a tank floor within reach, each picked, each outcome checked.

:func:`random_floor_fish` places fish (seeded ``numpy.random.Generator``) lying on the scene's
floor, centred on cells where the jaw tip is reachable at the fish's height (the reach map), with
a random heading. :func:`run_batch` picks each and checks every outcome independently of the
planner:

- a fish that has a collision-free grasp (:func:`alpha5_planner.reach.grasp_reachable`) must be
  picked and dropped;
- a picked fish's whole timed trajectory passes :func:`alpha5_planner.pick.check_task` again
  (arm and carried fish), the grip point is within 5 mm of the grasp point at the grasp, the jaws
  are open on the approach and closed on the carry, and every sample is within the rated speeds;
- a fish that is not picked has a reason.

``scripts/pick_batch.py`` runs 50 fish in each example scene and writes the numbers that
``docs/pick.md`` reports.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import params as P
from .pick import Fish, PickResult, check_task, pick
from .reach import OUT_OF_REACH, REACHABLE, grasp_reachable, reach_map
from ..robot import Robot
from ..scene import Scene

GRASP_BOUND = 0.005  # [m] grip point from the grasp point at the grasp


def floor_height(scene: Scene) -> float:
    """Height of the scene's floor (its highest upward half-space) [m]."""
    floors = [float(o.spec["offset"]) for o in scene if o.kind == "halfspace" and o.spec["normal"][2] > 0.99]
    if not floors:
        from ..exceptions import SceneError

        raise SceneError(f"scene {scene.name!r} has no floor (a half-space with normal [0, 0, 1])")
    return max(floors)


def random_floor_fish(robot: Robot, scene: Scene, n: int, rng: np.random.Generator, *, radius: float = 0.010,
                      length: float = 0.12, step: float = 0.01) -> list[Fish]:
    """``n`` fish lying on the floor (centre ``radius`` + 1 mm above it) where the jaw tip reaches
    (collision-free, inside the limits); if it reaches nowhere at that height, anywhere within the
    arm's reach (inside the limits or not, in collision or not)."""
    z = floor_height(scene) + radius + 0.001
    m = reach_map(robot, scene, at=z, step=step)
    cells = m.points()[m.cls == REACHABLE]
    if not len(cells):  # nothing reachable on this floor: fish anywhere the arm's triangle closes
        cells = m.points()[m.cls != OUT_OF_REACH]
    from .jaws import fish_overlaps

    out = []
    while len(out) < n:  # fish lie on the floor, not through the pipes
        c = cells[rng.integers(len(cells))]
        p = c + np.r_[rng.uniform(-step / 2, step / 2, 2), 0.0]
        f = Fish(position=p, yaw=float(rng.uniform(0, np.pi)), radius=radius, length=length, name=f"fish{len(out)}")
        if not fish_overlaps(f, scene):
            out.append(f)
    return out


@dataclass(frozen=True)
class FishOutcome:
    fish: Fish
    status: str
    reason: str
    graspable: bool
    planning_time_s: float
    execution_time_s: float
    problems: tuple[str, ...] = ()  # what an independent check found wrong (empty: all good)
    min_clearance: float = float("nan")


@dataclass(frozen=True)
class BatchResult:
    scene: str
    outcomes: tuple[FishOutcome, ...]
    extras: dict = field(default_factory=dict)

    @property
    def picked(self) -> int:
        return sum(o.status == "picked and dropped" for o in self.outcomes)

    @property
    def graspable(self) -> int:
        return sum(o.graspable for o in self.outcomes)

    @property
    def problems(self) -> list[str]:
        return [f"{o.fish.name}: {p}" for o in self.outcomes for p in o.problems]

    def median_task_time(self) -> float:
        t = [o.planning_time_s + o.execution_time_s for o in self.outcomes if o.status == "picked and dropped"]
        return float(np.median(t)) if t else float("nan")

    def summary(self) -> dict:
        reasons: dict[str, int] = {}
        why: dict[str, int] = {}
        for o in self.outcomes:
            reasons[o.status] = reasons.get(o.status, 0) + 1
            if o.status != "picked and dropped":
                key = next((w for w in ("out of reach", "outside the limits", "in collision", "inside", "thick")
                            if w in o.reason), o.status)
                why[key] = why.get(key, 0) + 1
        ok = [o for o in self.outcomes if o.status == "picked and dropped"]
        return {
            "scene": self.scene,
            "fish": len(self.outcomes),
            "graspable": self.graspable,
            "picked": self.picked,
            "success_rate_of_graspable": self.picked / self.graspable if self.graspable else float("nan"),
            "median_planning_s": float(np.median([o.planning_time_s for o in ok])) if ok else float("nan"),
            "median_execution_s": float(np.median([o.execution_time_s for o in ok])) if ok else float("nan"),
            "median_task_s": self.median_task_time(),
            "min_clearance_mm": float(np.nanmin([o.min_clearance for o in ok]) * 1000) if ok else float("nan"),
            "outcomes": reasons,
            "reasons": why,
            "problems": self.problems,
        }


def verify(result: PickResult, scene: Scene, graspable: bool) -> tuple[list[str], float]:
    """Independent checks of one outcome (see the module docstring). Returns (problems, min clearance)."""
    problems = []
    if graspable and not result.success:
        problems.append(f"has a collision-free grasp but was not picked: {result.status}: {result.reason}")
    if not result.success:
        if not result.reason:
            problems.append("not picked and no reason given")
        return problems, float("nan")
    chk = check_task(result, scene)
    if not chk.ok:
        problems.append(f"the dense check of the task trajectory found contact: {chk.reason}")
    err = float(np.linalg.norm(result.grasp_grip_point - result.fish.grasp_point))
    if err > GRASP_BOUND:
        problems.append(f"grip point {err * 1000:.1f} mm from the grasp point")
    traj = result.trajectory
    names = traj.phase_names
    for name, want in (("approach", P.JAW_MAX), ("carry", result.fish.thickness), ("retreat", result.fish.thickness)):
        k = names.index(name)
        jaws = traj.q[traj.phase == k, 4]
        if not np.allclose(jaws, want, atol=1e-9):
            problems.append(f"jaws {jaws.min() * 1000:.1f}-{jaws.max() * 1000:.1f} mm on the {name}, expected {want * 1000:.1f}")
    v_max = np.r_[P.V_MAX, P.JAW_V_MAX]
    over = np.abs(traj.qd) > v_max * (1 + 1e-3)
    if over.any():
        problems.append(f"{int(over.sum())} samples above the rated speeds")
    return problems, chk.min_distance


def run_batch(robot: Robot, scene: Scene, fish: list[Fish], drop, *, seed: int = 0, progress: bool = False) -> BatchResult:
    # each random fish stands in for the scene's own [[fish]], one at a time: those are not its obstacles
    scene = Scene(list(scene), name=scene.name, drop=scene.drop)
    it = fish
    if progress:
        from tqdm import tqdm

        it = tqdm(fish, desc=f"pick in {scene.name}", unit="fish")
    outcomes = []
    for f in it:
        graspable = grasp_reachable(robot, scene, f)
        t0 = time.perf_counter()
        res = pick(robot, scene, f, drop, seed=seed)
        wall = time.perf_counter() - t0
        problems, clear = verify(res, scene, graspable)
        outcomes.append(FishOutcome(f, res.status.value, res.reason, graspable, wall, res.execution_time_s,
                                    tuple(problems), clear))
    return BatchResult(scene.name, tuple(outcomes))


__all__ = ["random_floor_fish", "run_batch", "verify", "BatchResult", "FishOutcome", "floor_height", "GRASP_BOUND"]
