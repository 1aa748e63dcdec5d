"""The reactive controller: one tick from measured joints to a joint-velocity command (no I/O).

:meth:`ReactiveController.step` reads top to bottom: obstacles now, a finished replan adopted, the
constraints at ``q``, the field's wish, the safety filter (and the escape check), hold or move,
then stuck detection (which may start a replan). The pieces: :mod:`.safety_filter` (the numerics),
:mod:`.sources` (obstacles moved by a callback), :mod:`.options` (settings, constants).
"""

from __future__ import annotations

import concurrent.futures
import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from .. import params as P
from ..collision.model import CollisionModel
from ..exceptions import Alpha5Error
from ..kinematics import Kinematics
from ..robot import Robot
from ..scene import Obstacle, Scene
from ..search.minima import ProgressMonitor
from .options import (
    _PARKED,
    CLOSING_SPEED,
    PLAN_EXTRA_MARGIN,
    REPLAN_PARTIAL_SHORTCUTS,
    SOFT_RANGE,
    Command,
    ReactiveError,
    ReactiveOptions,
)
from .escape import EscapeCheck
from .safety_filter import (
    Constraints,
    bounding_radius,
    escape_candidates,
    point_jacobians,
    safety_filter,
)
from .sources import ObstacleSource

#: Obstacles that never move: no swept volume, no prediction (a point cloud is sensed where it is).
_STATIC_KINDS = ("halfspace", "pointcloud")


class ReactiveController(EscapeCheck):
    """The field as a controller with its safety filter; one :meth:`step` per tick (no I/O).

    Args:
        robot: the arm.
        scene: the obstacles; moved in place each tick (give the controller its own scene).
        q_goal: (4,) [rad]; None: no field (the constraints and the safety filter only, as
            teleoperation uses them: :mod:`.teleop`); :meth:`step` then refuses.
        options: :class:`ReactiveOptions` (None: defaults).
        source: an :class:`ObstacleSource` for obstacles moved by a callback or a pose stream.
        blocking_replan: run the planner inline (simulated clock) instead of in a worker thread.
    """

    def __init__(self, robot: Robot, scene: Scene, q_goal, options: ReactiveOptions | None = None, *,
                 source: ObstacleSource | Callable | None = None, blocking_replan: bool = True) -> None:
        import scipy.optimize  # noqa: F401  (the filter's NNLS; imported here, not in the first tick)

        from ..fields.potential import pf_field

        self.robot = robot
        self.scene = scene
        self.options = o = options or ReactiveOptions()
        self.q_goal = robot.check_q(q_goal, name="q_goal") if q_goal is not None else None
        if source is not None and not callable(source):
            raise ReactiveError(f"an obstacle source must be callable as source(t) -> {{name: position}}, got {source!r}")
        if source is not None:
            for name in getattr(source, "tracks", {}):
                scene.obstacle(name)  # raises ObstacleNotFoundError naming the obstacles there are
        self.source = source
        self.blocking_replan = blocking_replan
        self.field = pf_field(robot, scene, self.q_goal, o.pf) if q_goal is not None else None
        self.collision = CollisionModel(robot, scene, self_collision=True)
        self.kin = Kinematics(robot)
        self.v_lim = robot.v_max * o.speed_fraction
        self.a_lim = np.asarray(o.a_max, dtype=float) if o.a_max is not None else robot.a_max.copy()
        self.use_collision_model(self.collision)
        self.monitor = ProgressMonitor(window=max(2, int(round(o.stuck_window * o.rate_hz))), tolerance=1e-3,
                                       min_travel=o.stuck_travel)
        self.monitor_long = ProgressMonitor(window=max(2, int(round(3 * o.stuck_window * o.rate_hz))), tolerance=1e-3,
                                            min_travel=o.stuck_travel)
        self.qd_prev = np.zeros(P.NQ)
        self.path: np.ndarray | None = None
        self._s = 0.0
        self.replans = 0
        self.replan_log: list[dict] = []
        self._future: concurrent.futures.Future | None = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self._prev_pos: dict[str, tuple[float, np.ndarray]] = {}
        self.velocities: dict[str, np.ndarray] = {}
        self.held = False
        self._closing = False
        # anticipation: each obstacle's swept volume over the lookahead, a capsule of its bounding radius
        solid = [ob for ob in scene if ob.kind not in _STATIC_KINDS] if o.lookahead > 0 else []
        self.sweep_scene = Scene([Obstacle.capsule(f"{ob.name}@sweep", np.full(3, _PARKED), bounding_radius(ob), 1e-3)
                                  for ob in solid], name=f"{scene.name}-sweeps")
        self._sweeps = {ob.name: self.sweep_scene.obstacle(f"{ob.name}@sweep").geometry for ob in solid}
        self._sweep_line: dict[str, tuple] = {}  # name -> (p [m], unit direction, speed [m/s], length [m])
        self.sweep_collision = CollisionModel(robot, self.sweep_scene, self_collision=False) if solid else None
        # escape check: the obstacles at future instants, in their own scene
        movers = [ob.name for ob in scene if ob.kind not in _STATIC_KINDS]
        self._pred_names = movers
        self._pred_scene = scene.copy() if (o.escape and movers) else None
        self._pred_cm = CollisionModel(robot, self._pred_scene, self_collision=False) if self._pred_scene is not None else None
        self._escape: np.ndarray | None = None
        self.escapes = 0
        self._escape_base = escape_candidates(self.v_lim)
        if self.sweep_collision is not None:
            self._sweep_pair_joint = np.array([p.arm_joint for p in self.sweep_collision.pairs], dtype=int)
            self._sweep_pair_of = [p.other_name.rsplit("@", 1)[0] for p in self.sweep_collision.pairs]

    def use_collision_model(self, collision: CollisionModel) -> None:
        """Build the hard rows from ``collision`` from now on (e.g. a
        :class:`~alpha5_planner.collision.payload.PayloadCollisionModel` once the jaws hold a fish: the fish
        gets rows like every link). Its scene is the one the controller moves."""
        o = self.options
        self.collision = collision
        pairs = collision.pairs
        self._is_self = np.array([p.kind == "self" for p in pairs], dtype=bool)
        self._arm_joint = np.array([p.arm_joint for p in pairs], dtype=int)
        self._other_joint = np.array([p.other_joint for p in pairs], dtype=int)
        self._other_name = [p.other_name for p in pairs]
        self._margins = np.where(self._is_self, o.self_margin, o.margin)

    # -- obstacles -------------------------------------------------------------------------------
    def update_obstacles(self, t: float) -> None:
        """Put every obstacle where it is at ``t`` [s] and work out its velocity [m/s]."""
        scene = self.scene
        if scene.has_moving:
            scene.set_time(t)
        vel = {o.name: o.velocity_at(t) for o in scene if o.kind not in _STATIC_KINDS}
        if self.source is not None:
            given = getattr(self.source, "velocities", None)
            given = given(t) if given is not None else {}
            for name, p in self.source(t).items():
                p = np.asarray(p, dtype=float)
                scene.move(name, p)
                if name in given:
                    vel[name] = np.asarray(given[name], dtype=float)
                else:
                    prev = self._prev_pos.get(name)
                    vel[name] = (p - prev[1]) / (t - prev[0]) if prev is not None and t > prev[0] else np.zeros(3)
                self._prev_pos[name] = (t, p)
        self.velocities = vel
        from_source = set(self._prev_pos)
        self._sweep_line = {}
        for name, geom in self._sweeps.items():
            v = vel.get(name)
            p = scene.pose(name)[0]
            ob = scene.obstacle(name)
            if v is None or not np.any(v != 0.0):
                end = p
            elif ob.moving and name not in from_source:
                end = ob.position_at(t + self.options.lookahead)  # the scene's own motion: stops at `until`
            else:
                end = p + self.options.lookahead * v
            seg = end - p
            length = float(np.linalg.norm(seg))
            if length < 1e-4:  # not moving: nothing to anticipate (the hard rows see it)
                self.sweep_scene.move(f"{name}@sweep", np.full(3, _PARKED))
                continue
            u = seg / length
            geom.halfLength = length / 2
            self.sweep_scene.move(f"{name}@sweep", (p + end) / 2,
                                  (0.0, math.acos(max(-1.0, min(1.0, u[2]))), math.atan2(u[1], u[0])))
            self._sweep_line[name] = (p, u, float(np.linalg.norm(v)), length)

    # -- constraints -----------------------------------------------------------------------------
    def constraints(self, q: np.ndarray) -> tuple[Constraints, float]:
        """The filter's constraints at the measured ``q`` (obstacles as updated), and the clearance."""
        o = self.options
        D = self.collision.distances(q)
        self.last_distances = D  # the pairs' distances and witness points at q (for a caller's display)
        kin = self.kin.update(q, check=False)
        d = D.distance
        diff = D.point_arm - D.point_other
        norm = np.linalg.norm(diff, axis=1)
        n = diff / np.where(norm > 1e-9, norm, 1.0)[:, None]
        for k in np.flatnonzero(norm <= 1e-9):  # touching: the witness points give no direction
            n[k] = -self.collision.contact_normal(k)  # Coal's, or a defined one where Coal's is NaN
        G = np.zeros((len(d), P.NQ))
        h = np.empty(len(d))
        closing = False
        for k in range(len(d)):
            J = kin.point_jacobian(int(self._arm_joint[k]), D.point_arm[k]) if self._arm_joint[k] else np.zeros((3, P.NQ))
            vo = 0.0
            if self._is_self[k]:
                J = J - kin.point_jacobian(int(self._other_joint[k]), D.point_other[k])
            else:
                v = self.velocities.get(self._other_name[k])
                vo = float(n[k] @ v) if v is not None else 0.0
                closing = closing or vo > CLOSING_SPEED
            G[k] = o.horizon * (n[k] @ J)
            h[k] = self._margins[k] - d[k] + o.horizon * vo
        self._closing = closing
        Gs, hs, ts = self._soft_rows(q, kin)
        lo = np.maximum(-self.v_lim, (self.robot.q_min - q) / o.limit_horizon)
        hi = np.minimum(self.v_lim, (self.robot.q_max - q) / o.limit_horizon)
        lo = np.minimum(lo, hi)
        da = self.a_lim * o.period
        c = Constraints(G, h, np.arange(len(d)), d, lo, hi, self.qd_prev - da, self.qd_prev + da, Gs, hs, ts)
        d_obs = d[~self._is_self]
        return c, float(d_obs.min()) if len(d_obs) else math.inf

    def _soft_rows(self, q: np.ndarray, kin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Anticipation rows: ``d_s + tau n_s . J_p qd >= margin`` for every swept volume near enough.

        ``d_s``, ``n_s``: distance and normal to the obstacle's swept capsule (its path over the
        lookahead): outside the path the normal points sideways, away from the axis, so the rows
        ask the arm to leave the path, not to run ahead of the obstacle. ``tau``: when the obstacle
        gets to the capsule's nearest point (in [horizon, lookahead]): the arm point, moved on at
        ``qd`` until then, keeps the margin. Pairs further than ``SOFT_RANGE`` give no row.
        """
        empty = np.zeros((0, P.NQ)), np.zeros(0), np.zeros(0)
        if self.sweep_collision is None or not self._sweep_line:
            return empty
        o = self.options
        D = self.sweep_collision.distances(q)
        live = np.array([n in self._sweep_line for n in self._sweep_pair_of], dtype=bool)
        keep = np.flatnonzero(live & (D.distance < o.margin + SOFT_RANGE) & (self._sweep_pair_joint > 0))
        if not len(keep):
            return empty
        diff = D.point_arm[keep] - D.point_other[keep]
        norm = np.linalg.norm(diff, axis=1)
        n = diff / np.where(norm > 1e-9, norm, 1.0)[:, None]
        results = self.sweep_collision._results
        for i in np.flatnonzero(norm <= 1e-9):
            n[i] = -np.asarray(results[keep[i]].normal, dtype=float)
        tau = np.empty(len(keep))
        d = D.distance[keep].copy()
        for i, k in enumerate(keep):
            name = self._sweep_pair_of[k]
            p0, u, speed, length = self._sweep_line[name]
            rel = D.point_arm[k] - p0
            along = float(rel @ u)
            radial = rel - along * u
            rho = float(np.linalg.norm(radial))
            if 0.0 < along < length and rho > 1e-6:
                # beside the path: the way out is sideways (Coal's normal of a penetrating point may
                # point out of the end cap, which moves on with the obstacle: no way out)
                n[i] = radial / rho
                d[i] = min(d[i], rho - float(self._sweeps[name].radius))
            tau[i] = min(o.lookahead, max(o.horizon, max(0.0, min(along, length)) / speed))
        J = point_jacobians(kin, self._sweep_pair_joint[keep], D.point_arm[keep])
        G = tau[:, None] * np.einsum("mi,mij->mj", n, J)
        return G, o.margin - d, tau

    # -- the field's wish ------------------------------------------------------------------------
    def desired(self, q: np.ndarray) -> tuple[np.ndarray, float]:
        """``qd_des`` [rad/s] and U: the field (or the carrot of a replanned path, plus repulsion)."""
        o = self.options
        terms = self.field.term_values(q)
        U = sum(t.value for t in terms.values())
        grad = sum(t.gradient for t in terms.values())
        attr = terms["joint_attractive"].gradient
        rep = grad - attr
        fade = min(1.0, float(np.linalg.norm(q - self.q_goal)) / o.goal_fade) if o.goal_fade > 0 else 1.0
        if self.path is not None:
            pull = self._carrot(q) - q
            push = -rep
            L = float(np.linalg.norm(pull))
            if L > 1e-9:  # the path is clear: repulsion may push the arm off it sideways, never hold it back
                back = float(push @ pull) / L
                if back < 0:
                    push = push - back * pull / L
            qd = o.gain * pull + o.gain * o.path_repulsion * fade * push
        else:
            qd = -o.gain * (attr + fade * rep)
        s = float(np.max(np.abs(qd) / self.v_lim))
        return (qd / s if s > 1 else qd), U

    def _carrot(self, q: np.ndarray) -> np.ndarray:
        path, cum = self.path, self._cum
        # nearest point of the path to q, searched from the last progress on (never far back)
        best, best_s = math.inf, self._s
        for i in range(len(path) - 1):
            if cum[i + 1] < self._s - 0.05 or cum[i] > self._s + 0.5:
                continue
            a, b = path[i], path[i + 1]
            ab = b - a
            L2 = float(ab @ ab)
            u = 0.0 if L2 == 0 else min(1.0, max(0.0, float((q - a) @ ab) / L2))
            dist = float(np.linalg.norm(a + u * ab - q))
            if dist < best:
                best, best_s = dist, cum[i] + u * (cum[i + 1] - cum[i])
        self._s = max(self._s, best_s)
        s = min(self._s + self.options.carrot_lead, cum[-1])
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(path) - 2)
        seg = cum[i + 1] - cum[i]
        u = 0.0 if seg == 0 else (s - cum[i]) / seg
        return path[i] + u * (path[i + 1] - path[i])

    # -- replanning ------------------------------------------------------------------------------
    def _plan(self, q: np.ndarray, frozen: Scene):
        from ..planners.auto import AutoOptions
        from ..planning.core import plan

        o = self.options
        q = self.robot.clip(q)
        # A replanned path is followed by the field controller, where a joint left wandering by too
        # few one-joint shortcuts becomes a detour it can get stuck on (the point-cloud test found
        # one with auto's faster default of 8); replans run in their own thread, so spend 20.
        return plan(self.robot, frozen, q, self.q_goal, method="auto",
                    options=AutoOptions(pf=o.pf, time_limit=o.replan_time_limit, margin=o.margin + PLAN_EXTRA_MARGIN,
                                        partial_iterations=REPLAN_PARTIAL_SHORTCUTS),
                    seed=o.seed + self.replans, on_invalid="status")

    def _start_replan(self, t: float, q: np.ndarray) -> bool:
        self.replans += 1
        frozen = self.scene.copy()
        for ob in list(frozen):  # frozen where they are now: no further motion while planning
            if ob.moving:
                p, _ = frozen.pose(ob.name)
                frozen.remove(ob.name)
                frozen.add(replace(ob, position=p, velocity=np.zeros(3), until=None))
        entry = {"t": t, "q": q.tolist()}
        self.replan_log.append(entry)
        if self.blocking_replan:
            return self._adopt(self._plan(q, frozen), entry)
        else:
            if self._executor is None:
                self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="alpha5-replan")
            self._future = self._executor.submit(self._plan, q.copy(), frozen)
            self._future_entry = entry
        return False

    def _adopt(self, res, entry: dict) -> bool:
        entry.update(status=str(res.status), message=res.message)
        if not res.success or len(res.path) < 2:
            return False
        self.path = np.asarray(res.path, dtype=float)
        self._cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.path, axis=0), axis=1))])
        self._s = 0.0
        self.monitor.reset()
        self.monitor_long.reset()
        return True

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    # -- one tick --------------------------------------------------------------------------------
    def step(self, t: float, q_meas) -> Command:
        """The command for the measured joints ``q_meas`` [rad] at time ``t`` [s]."""
        o = self.options
        if self.field is None:
            raise ReactiveError("this controller has no goal (q_goal=None: the safety filter's constraints only); "
                                "give it a q_goal to step the field")
        q = np.asarray(q_meas, dtype=float)
        self.update_obstacles(t)
        replanned = self._collect_replan()
        c, clearance = self.constraints(q)
        qd_des, U = self.desired(q)
        fr = safety_filter(qd_des, c, o.soft_weight)
        if o.escape and not fr.hold:
            fr = self._escape_step(t, q, qd_des, c, fr, clearance)
        reached = bool(np.linalg.norm(q - self.q_goal) < o.goal_tolerance)
        if fr.hold:
            self.held = True
            self.qd_prev = np.zeros(P.NQ)
            return Command(fr.qd, qd_des, True, reached, "hold", clearance, fr.predicted_min, True, True,
                           closing=self._closing)
        self.held = False
        self.qd_prev = fr.qd
        replanned = self._watch_progress(t, q, U, fr.limited, reached) or replanned
        return Command(fr.qd, qd_des, False, reached, "path" if self.path is not None else "field", clearance,
                       fr.predicted_min, fr.limited, fr.relaxed, replanned, self._closing, fr.soft_violation)

    def _collect_replan(self) -> bool:
        """Adopt the worker's path if it has finished (True: a new path was adopted this tick)."""
        if self._future is None or not self._future.done():
            return False
        try:
            return self._adopt(self._future.result(), self._future_entry)
        except Alpha5Error as e:
            self._future_entry.update(status="error", message=str(e))
            return False
        finally:
            self._future = None

    def _watch_progress(self, t: float, q: np.ndarray, U: float, limited: bool, reached: bool) -> bool:
        """Stuck detection; starts a replan when stuck (True: an inline replan was adopted).

        The field's own lack of progress over ``stuck_window``; while the filter is what slows the
        arm (``limited``: yielding to an obstacle), only a lack of progress over 3 windows.
        """
        o = self.options
        progress = U if self.path is None else -self._s
        if self._future is not None:
            self.monitor.reset()
            self.monitor_long.reset()
            return False
        long_stuck = self.monitor_long.update(progress, q)
        if limited:
            self.monitor.reset()
            stuck = long_stuck
        else:
            stuck = self.monitor.update(progress, q) or long_stuck
        if not stuck or reached:
            return False
        replanned = False
        if o.replan and self.replans < o.max_replans:
            replanned = self._start_replan(t, q)
        self.monitor.reset()
        self.monitor_long.reset()
        return replanned
