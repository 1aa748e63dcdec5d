"""Random dynamic episodes and their independent clearance evaluation (the batch script and the tests).

:func:`random_episode` draws a query and spheres that cross the arm's straight joint path, by
rules that keep it dodgeable; :func:`recording_clearance` / :func:`episode_clearance` check a
recorded run with their own collision model, densified, not with the controller's numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import params as P
from ..collision.model import CollisionModel
from ..kinematics import Kinematics
from ..robot import Robot
from ..scene import Obstacle, Scene
from .loop import ReactiveResult
from .options import ReactiveError


@dataclass(frozen=True)
class Episode:
    """A random dynamic episode: a query and spheres that cross the arm's straight joint path."""

    scene: Scene
    q_start: np.ndarray
    q_goal: np.ndarray
    seed: int

    @property
    def end(self) -> float:
        """When the last sphere stops [s]: the episode is over once the arm has stopped too."""
        return motion_end(self.scene)


#: Episode rule: a sphere closes on the arm (along the contact normal) no faster than this fraction
#: of the speed at which the arm can retreat along that normal [-].
DODGE_RATIO = 0.8

#: Episode rule: a joint closer to its stop than it travels in this long at 0.9 of its rated speed
#: adds to the retreat only in proportion to the room it has (a joint at its stop adds nothing) [s].
RETREAT_TIME = 0.25

#: Episode rule: the retreat is checked every this long while the sphere is within ``clearance``
#: of the arm on its straight path (timed at 0.9 of the rated speeds) [s].
RETREAT_STEP = 0.05


@dataclass(frozen=True)
class Retreat:
    """The worst moment of the "dodgeable" rule for one sphere (see :func:`retreat_check`).

    Attributes:
        ok: the sphere's closing speed is at most DODGE_RATIO x the retreat speed at every checked moment.
        t: the worst moment [s] (nan: the sphere never comes within the clearance).
        q: the arm on its straight path then [rad].
        arm_shape: the arm shape nearest the sphere then.
        distance: sphere - arm distance then [m].
        closing: the sphere's speed towards the arm point along the normal [m/s].
        retreat: the arm point's best speed away along the normal, joint stops respected [m/s].
        unconstrained: the same ignoring the joint stops [m/s].
        blocked: joints whose retreat direction is cut by their stop (within RETREAT_TIME of travel).
        normal_row: d(distance)/dq of the arm point along the normal [m/rad].
    """

    ok: bool
    t: float
    q: np.ndarray
    arm_shape: str
    distance: float
    closing: float
    retreat: float
    unconstrained: float
    blocked: tuple[str, ...]
    normal_row: np.ndarray

    def __str__(self) -> str:
        if math.isnan(self.t):
            return "the sphere never comes within the clearance of the arm's straight path"
        stops = f"; blocked by their stops: {', '.join(self.blocked)}" if self.blocked else ""
        return (f"at t = {self.t:.2f} s the sphere closes on {self.arm_shape} at {100 * self.closing:.1f} cm/s along the "
                f"normal, the arm retreats at most {100 * self.retreat:.1f} cm/s ({100 * self.unconstrained:.1f} cm/s "
                f"ignoring the stops{stops}); normal row {np.round(self.normal_row, 3).tolist()} m/rad; "
                f"{'dodgeable' if self.ok else 'not dodgeable'} (ratio {DODGE_RATIO})")


def retreat_check(robot: Robot, qs, qg, sphere: Obstacle, *, clearance: float = 0.03, probe=None) -> Retreat:
    """The "dodgeable" episode rule for one moving sphere against the arm's straight path.

    The arm moves from ``qs`` to ``qg`` on the straight joint path at 0.9 of its rated speeds
    (the timing the spheres are aimed with); the sphere moves on its straight track until it
    stops. Every :data:`RETREAT_STEP` while it is within ``clearance`` of the arm there (and
    moving), with ``n`` the unit normal from the nearest arm point to the sphere's centre and ``J``
    that point's Jacobian: the sphere closes at ``c = -n . v``; the arm retreats at most
    ``sum_j |g_j| 0.9 v_max_j a_j`` with ``g = -n^T J``, where ``a_j`` in [0, 1] is the room joint
    ``j`` has towards its stop in the retreating direction over what it travels in
    :data:`RETREAT_TIME` (0 at its stop). The rule: ``c <= DODGE_RATIO x retreat`` at every such
    moment. Returns the worst moment (by ``c - DODGE_RATIO x retreat``).
    """
    qs, qg = np.asarray(qs, float), np.asarray(qg, float)
    kin = Kinematics(robot)
    if probe is None:
        probe = CollisionModel(robot, Scene([Obstacle.sphere("probe", np.zeros(3), 0.01)]), self_collision=False)
    probe_scene = probe.scene
    fixed = np.array([p.arm_name in FIXED_SHAPES for p in probe.pairs], dtype=bool)
    r = float(sphere.spec["radius"])
    vmax = np.asarray(robot.v_max, float) * 0.9
    T = float(np.max(np.abs(qg - qs) / vmax))
    end = float(sphere.until) if sphere.until is not None else T + 10.0
    worst = None
    for t in np.arange(0.0, end, RETREAT_STEP):
        q = qs + min(t / T, 1.0) * (qg - qs) if T > 0 else qs
        c_pos = sphere.position_at(float(t))
        probe_scene.move("probe", c_pos)
        D = probe.distances(q)
        dist = np.where(fixed, np.inf, D.distance + 0.01 - r)
        k = int(np.argmin(dist))
        if dist[k] > clearance:
            continue
        pair = D.pairs[k]
        if not pair.arm_joint:
            continue
        pt = D.point_arm[k]
        n = c_pos - pt
        n = n / max(np.linalg.norm(n), 1e-9)
        closing = float(-n @ sphere.velocity_at(float(t)))
        kin.update(q)
        row = n @ kin.point_jacobian(pair.arm_joint, pt)  # d(distance)/dq: the arm point moving towards the sphere
        g = -row  # retreat: the point moving away
        direction = np.sign(g)
        room = np.where(direction > 0, robot.q_max - q, q - robot.q_min)
        a = np.clip(room / (vmax * RETREAT_TIME), 0.0, 1.0)
        unconstrained = float(np.sum(np.abs(g) * vmax))
        retreat = float(np.sum(np.abs(g) * vmax * a))
        blocked = tuple(P.JOINT_NAMES[j] for j in range(P.NQ) if a[j] < 1.0 and abs(g[j]) * vmax[j] > 0.005)
        excess = closing - DODGE_RATIO * retreat
        if worst is None or excess > worst[0]:
            worst = (excess, Retreat(excess <= 0.0, float(t), q.copy(), pair.arm_name, float(dist[k]), closing, retreat,
                                     unconstrained, blocked, row.copy()))
    if worst is None:
        return Retreat(True, math.nan, qs.copy(), "", math.inf, 0.0, 0.0, 0.0, (), np.zeros(P.NQ))
    return worst[1]

#: Episode rule: the arm, left standing at its start, is not reached (within the start clearance)
#: by any sphere in this long [s]: it starts at rest and needs time to get going.
REACTION_TIME = 1.0

#: Arm shapes the arm cannot move out of a sphere's way: the mounting tube (fixed) and the turret
#: and shoulder housing (on the base axis; the base joint only spins them).
FIXED_SHAPES = ("mount_tube", "turret", "shoulder_housing")


def random_episode(robot: Robot, seed: int, *, n_spheres: tuple[int, int] = (1, 2),
                   speed: tuple[float, float] = (0.02, 0.08), radius: tuple[float, float] = (0.02, 0.05),
                   clearance: float = 0.03, base_clearance: float = 0.04, travel: float = 0.3,
                   dodge: str = "retreat") -> Episode:
    """A seeded random episode (a fixed rule of the seed; nothing is selected by how a run goes).

    Start and goal are uniform in the joint limits (links 5 mm apart at least, at least 0.5 rad
    apart). Each sphere (radius in ``radius`` [m], speed in ``speed`` [m/s], uniform random
    direction) is timed to pass through an arm point (jaw tip, wrist or elbow, at random) where the
    straight joint path would put it when the arm gets there at 0.9 of its rated speed, and stops
    ``travel`` [m] further on. Rules, all geometric: the sphere leaves the start clear by
    ``clearance`` [m] for the first :data:`REACTION_TIME` (1 s: the arm standing at its start is
    not reached within a second) and the goal (where it stops) clear by ``clearance``, and its whole track keeps ``base_clearance``
    [m] from the shapes the arm cannot move away (:data:`FIXED_SHAPES`, at the start's and the
    goal's base angle): a sphere driven into the mounting tube hits it whatever the arm does.
    And the sphere is dodgeable (``dodge="retreat"``, :func:`retreat_check`): whenever it is
    within ``clearance`` of the arm on its straight path (timed at 0.9 of the rated speeds), it
    closes along the contact normal no faster than :data:`DODGE_RATIO` (0.8) of the speed at which
    the arm point there can retreat along that normal, with only the joint directions their stops
    allow. (``dodge="sideways"``: the earlier rule, kept to reproduce old episodes: the speed
    perpendicular to the sphere's direction the point deepest in the straight path gets from the
    16 corners of 0.9 of the rated speeds, stops ignored; it admitted seeds 910 and 1005, which no
    controller could dodge.) A sphere breaking a rule is drawn again (up to 50 times), then the
    whole query.

    The default speeds (2-8 cm/s) are ones the arm can get away from: at 0.9 of the rated joint
    speeds (30 deg/s) the elbow, the slowest aimed point, moves at a median 6-8 cm/s in its two
    mobile directions and the jaw tip at 9-19 cm/s (median singular values of the point Jacobians
    over random configurations, see docs/reactive.md).
    """

    if dodge not in ("retreat", "sideways"):
        raise ReactiveError(f"dodge rule {dodge!r} is not one of 'retreat', 'sideways'")
    rng = np.random.default_rng(seed)
    empty = CollisionModel(robot, Scene())
    kin = Kinematics(robot)
    probe_scene = Scene([Obstacle.sphere("probe", np.zeros(3), 0.01)])
    probe = CollisionModel(robot, probe_scene, self_collision=False)
    fixed = np.array([p.arm_name in FIXED_SHAPES for p in probe.pairs], dtype=bool)

    def free(q, cm):
        return cm.min_distance(q) > clearance

    def self_free(q):
        return empty.min_distance(q) > 0.005

    def track_clear_of_base(a, b, r, qs, qg):
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / 0.005)) + 1)
        for q in (qs, qg):
            for f in np.linspace(0.0, 1.0, n):
                probe_scene.move("probe", a + f * (b - a))
                if probe.distance_values(q)[fixed].min() + 0.01 - r <= base_clearance:  # probe radius 10 mm
                    return False
        return True

    corners = np.array(list(np.ndindex(*(2,) * P.NQ)), dtype=float) * 2.0 - 1.0
    corners = corners * (robot.v_max * 0.9)

    def dodgeable(a, b, speed, u, qs, qg):
        # where the track passes closest to the arm's straight path (deepest), the arm point there
        # must be able to move sideways to the track at least speed / DODGE_RATIO at 0.9 of the rated speeds
        best = (math.inf, None, None, None)
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / 0.01)) + 1)
        for s_ in np.linspace(0.0, 1.0, 11):
            q = qs + s_ * (qg - qs)
            for f in np.linspace(0.0, 1.0, n):
                probe_scene.move("probe", a + f * (b - a))
                D = probe.distances(q)
                k = int(np.argmin(D.distance))
                if D.distance[k] < best[0]:
                    best = (D.distance[k], q, D.pairs[k], D.point_arm[k])
        _, q, pair, pt = best
        if not pair.arm_joint:
            return False
        kin.update(q)
        J = kin.point_jacobian(pair.arm_joint, pt)
        side = (np.eye(3) - np.outer(u, u)) @ J
        escape = float(np.max(np.linalg.norm(corners @ side.T, axis=1)))
        return speed <= DODGE_RATIO * escape

    for _ in range(1000):
        qs, qg = robot.random_q(rng), robot.random_q(rng)
        if np.linalg.norm(qg - qs) < 0.5 or not (self_free(qs) and self_free(qg)):
            continue
        T = float(np.max(np.abs(qg - qs) / (robot.v_max * 0.9)))
        spheres = []
        k = int(rng.integers(n_spheres[0], n_spheres[1] + 1))
        for i in range(k):
            for _try in range(50):
                s = float(rng.uniform(0.25, 0.75))
                kin.update(qs + s * (qg - qs))
                p = kin.frame_position(str(rng.choice(["jaw_tip", "dh4", "dh3"])))
                u = rng.normal(size=3)
                u /= np.linalg.norm(u)
                v = float(rng.uniform(*speed))
                r = float(rng.uniform(*radius))
                tc = s * T
                start, stop = p - u * v * tc, p + u * travel
                if not track_clear_of_base(start, stop, r, qs, qg):
                    continue
                sphere = Obstacle.sphere(f"sphere{i}", start, r, velocity=(u * v).tolist(), until=tc + travel / v)
                if dodge == "sideways":
                    ok = dodgeable(start, stop, v, u, qs, qg)
                else:
                    ok = retreat_check(robot, qs, qg, sphere, clearance=clearance, probe=probe).ok
                if ok:
                    spheres.append(sphere)
                    break
        if len(spheres) < k:
            continue
        scene = Scene(spheres, name=f"episode-{seed}")
        cm = CollisionModel(robot, scene, self_collision=False)
        ok = True
        for tt in np.arange(0.0, REACTION_TIME + 1e-9, 0.05):  # the arm at rest at its start: untouched for a while
            scene.set_time(float(tt))
            ok = ok and free(qs, cm)
        scene.set_time(1e9)
        ok = ok and free(qg, cm) and free(qs, cm)
        scene.set_time(0.0)
        if ok:
            return Episode(scene, qs, qg, seed)
    raise ReactiveError(f"no valid random episode found for seed {seed}")  # pragma: no cover


def recording_clearance(robot: Robot, scene: Scene, t, q, obstacle_log: tuple | None = None,
                        resolution: float = 0.002) -> float:
    """Smallest distance [m] (negative: contact) of the arm to anything along a recorded run.

    Between consecutive samples (times ``t`` (N,), joints ``q`` (N, 4)) the joints are interpolated
    so that no arm point moves more than ``resolution`` [m], and every obstacle is placed where it
    was at that instant: by the scene's straight-line motion, or from ``obstacle_log``
    (``(t, {name: (N, 3)})``, as :func:`load_obstacle_log` returns) for obstacles moved otherwise.
    """
    from ..collision.model import REACH_BOUND

    scene = scene.copy()
    cm = CollisionModel(robot, scene)
    worst = math.inf
    for i in range(len(t)):
        if i == 0:
            steps = [(t[0], q[0])]
        else:
            n = max(1, int(math.ceil(np.abs(q[i] - q[i - 1]).sum() * REACH_BOUND / resolution)))
            steps = [(t[i - 1] + f * (t[i] - t[i - 1]), q[i - 1] + f * (q[i] - q[i - 1])) for f in np.arange(1, n + 1) / n]
        for tt, qq in steps:
            scene.set_time(tt)
            if obstacle_log is not None:
                lt, pos = obstacle_log
                for name, P3 in pos.items():
                    scene.move(name, [np.interp(tt, lt, P3[:, j]) for j in range(3)])
            worst = min(worst, cm.min_distance(qq))
    return worst


def motion_end(scene: Scene) -> float:
    """When the last of the scene's moving obstacles stops [s] (0: none moves; inf: one never stops)."""
    ends = [math.inf if ob.until is None else float(ob.until) for ob in scene if ob.moving]
    return max(ends, default=0.0)


def episode_clearance(robot: Robot, scene: Scene, result: ReactiveResult, end: float | None = None,
                      resolution: float = 0.002) -> float:
    """Smallest distance [m] (negative: contact) over a whole episode, not only while the controller ran.

    The recorded run (:func:`recording_clearance`), then the arm standing where the run left it
    while the obstacles go on along their straight lines, until ``end`` [s] (default: when the
    last one stops, :func:`motion_end`), sampled every control tick of the run.
    """
    end = motion_end(scene) if end is None else float(end)
    if not math.isfinite(end):
        raise ReactiveError("the episode has an obstacle that never stops (no `until`); give end = the episode's duration [s]")
    t, q = result.log.t, result.log.q
    if len(t) == 0:
        raise ReactiveError("the run recorded no tick; there is nothing to check")
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
    if end > t[-1]:
        tail = np.arange(t[-1] + dt, end + dt, dt)
        t = np.concatenate([t, tail])
        q = np.vstack([q, np.repeat(q[-1:], len(tail), axis=0)])
    return recording_clearance(robot, scene, t, q, resolution=resolution)
