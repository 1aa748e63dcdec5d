"""What the arm executes: the exact setpoint sequence the streamer sends, and its check.

A planner's path is certified collision-free by :func:`~alpha5_planner.planning.plan`; what
reaches the arm is something else: a sequence of POSITION setpoints, one per tick, at the
streamer's rate and lead. This module makes that sequence (:func:`build_schedule`, a pure
function of the trajectory, the rate, the lead and where the arm was measured) and checks it
(:func:`check_execution`) with the same independent dense check ``plan()`` uses. The streamer
iterates the very :class:`Schedule` that was checked, tick by tick, so the two cannot diverge.

The sequence. With period ``dt = 1 / rate_hz`` and the trajectory's clock ``tau`` starting at its
first sample, tick ``k`` sends

    setpoint[k] = q_ref(min(tau_0 + k dt + lead, tau_end))

the reference ``lead`` seconds *ahead along the trajectory* (velocity feed-forward: a position
loop lags a moving setpoint by its time constant; leading along the curve rather than along its
tangent keeps every setpoint on the checked curve, inside the limits, and the feed-forward
vanishes as the trajectory comes to rest at its goal). Ticks go on until the setpoint is the goal
(``lead`` before the end of the trajectory) and the reference has ended; after that the goal is
held. The clock of the schedule is the tick index, never the wall clock: a late tick sends the
next setpoint of the sequence, never a later one (the trajectory's clock pauses with the host).

The check (before the first byte): every setpoint inside the model's joint limits and the arm's
own (as read from it); every step, the first from the arm's measured position included, within
the joint speeds (the lower of the rated and the arm's own) over one period; the accelerations of
the sequence (second differences) within the acceleration limits; and the motion densely against
the scene and the arm itself (self pairs): the straight joint segments between consecutive
setpoints (the arm moves between them), from the measured start to the first setpoint, and the
reference from the start up to the first setpoint (where the arm's lag puts it), sampled so that
no arm point moves more than ``resolution`` between checks. :class:`ExecutionError` names the
joint or the pair, the limit and the first time it is broken.

While streaming, :func:`plausible_reply` is the per-reading plausibility predicate (finite,
inside the travel plus a tolerance, consistent with the last reading and the rated speed) and
:func:`tracking_error` measures the arm against the band the schedule expects it in.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import params as P
from .bridge.schedule import (  # noqa: F401  (the public names of the sequence live here too)
    CSV_SWING_TOL,
    LEAD_RANGE,
    LOOP_LAG,
    RATE_RANGE,
    REL_TOL,
    TRAVEL_TOL,
    Schedule,
    build_schedule,
    check_csv_curve,
    check_rate_lead,
    plausible_reply,
    tracking_error,
)
from .exceptions import ExecutionError

@dataclass(frozen=True)
class ExecutionCheck:
    """The outcome of :func:`check_execution` (when it passes; a failure raises).

    Attributes:
        ok: True (a failed check raises ExecutionError).
        ticks: setpoints checked.
        configurations: configurations checked for collision.
        min_clearance: smallest distance over the checked motion [m] (inf without pairs).
        closest: "arm shape - other" of that smallest distance.
        max_speed_ratio: largest setpoint speed over its limit [-].
        max_accel_ratio: largest setpoint acceleration over its limit [-] (nan if unchecked).
    """

    ok: bool
    ticks: int
    configurations: int
    min_clearance: float
    closest: str
    max_speed_ratio: float
    max_accel_ratio: float

    def summary(self) -> str:
        acc = "" if math.isnan(self.max_accel_ratio) else f", acceleration {100 * self.max_accel_ratio:.0f} %"
        return (f"checked {self.ticks} setpoints ({self.configurations} configurations): min clearance "
                f"{1000 * self.min_clearance:.1f} mm ({self.closest}); peak speed {100 * self.max_speed_ratio:.0f} % "
                f"of the limit{acc}")


def _deg(x: float) -> str:
    return f"{math.degrees(x):.2f} deg"


def _limits(robot, arm_position_limits, arm_velocity_limits):
    lo = np.asarray(robot.q_min, float).copy()
    hi = np.asarray(robot.q_max, float).copy()
    src_lo = ["the model's"] * P.NQ
    src_hi = ["the model's"] * P.NQ
    if arm_position_limits is not None:
        alo, ahi = (np.broadcast_to(np.asarray(a, float), (P.NQ,)) for a in arm_position_limits)
        for j in range(P.NQ):
            if alo[j] > lo[j]:
                lo[j], src_lo[j] = alo[j], "the arm's own (POSITION_LIMITS)"
            if ahi[j] < hi[j]:
                hi[j], src_hi[j] = ahi[j], "the arm's own (POSITION_LIMITS)"
    v = np.asarray(robot.v_max, float).copy()
    src_v = ["rated"] * P.NQ
    if arm_velocity_limits is not None:
        av = np.broadcast_to(np.abs(np.asarray(arm_velocity_limits, float)), (P.NQ,))
        for j in range(P.NQ):
            if av[j] < v[j]:
                v[j], src_v[j] = av[j], "the arm's own (VELOCITY_LIMITS)"
    return lo, hi, src_lo, src_hi, v, src_v


def check_execution(
    robot,
    scene,
    schedule: Schedule,
    *,
    arm_position_limits=None,
    arm_velocity_limits=None,
    a_max=None,
    margin: float = 0.0,
    resolution: float = 0.002,
    collision=None,
    payload=None,
    resting_contact: float = 0.0,
) -> ExecutionCheck:
    """Check the setpoints ``schedule`` will send, as they will be sent; raise ExecutionError if not safe.

    Args:
        robot: the arm model (its ``q_min``, ``q_max``, ``v_max``, ``a_max``).
        scene: the obstacles (None: free space; the arm's self pairs are checked either way).
        schedule: from :func:`build_schedule`.
        arm_position_limits: ``(lower, upper)`` arrays in q order [rad], as read from the arm
            (narrower than the model's: the arm ignores setpoints outside them).
        arm_velocity_limits: max |qd| per joint [rad/s], as read from the arm.
        a_max: acceleration limits [rad/s^2] (default ``robot.a_max``; False: unchecked).
        margin: clearance every pair must keep [m].
        resolution: no arm point moves more than this between collision checks [m].
        collision: a CollisionModel of ``robot`` and ``scene`` to reuse (default: a fresh one,
            ``CollisionModel(robot, scene, payload=payload)``).
        payload: a :class:`~alpha5_planner.collision.payload.Payload` held in the jaws while these setpoints
            are sent: checked like a part of the arm, against the scene and every arm shape not
            rigid with it (a carried fish).
        resting_contact: how deep [m] the payload may start in an obstacle it rests on at the
            measured start (lifting it off the floor): such a pair's distance must grow until
            clear, then stay clear (default 0: no contact at all).
    """
    from .collision.model import REACH_BOUND, CollisionModel

    names = P.JOINT_NAMES
    q, t, q0, dt = schedule.q, schedule.t, schedule.q_start, schedule.period
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(q0))):
        raise ExecutionError("the setpoints or the measured start are not all finite")
    lo, hi, src_lo, src_hi, v, src_v = _limits(robot, arm_position_limits, arm_velocity_limits)
    # -- positions -------------------------------------------------------------------------------
    tol = 1e-6
    bad = (q < lo - tol) | (q > hi + tol)
    if bad.any():
        k = int(np.argmax(bad.any(axis=1)))
        j = int(np.argmax(bad[k]))
        below = q[k, j] < lo[j]
        raise ExecutionError(
            f"setpoint of joint '{names[j]}' at t = {t[k]:.3f} s is {_deg(q[k, j])}, "
            f"{'below' if below else 'above'} {src_lo[j] if below else src_hi[j]} "
            f"{'lower' if below else 'upper'} limit {_deg(lo[j] if below else hi[j])} "
            f"(allowed [{math.degrees(lo[j]):.2f}, {math.degrees(hi[j]):.2f}] deg)"
        )
    # -- speeds: every step over one period, the first from the measured start -------------------
    steps = np.diff(np.vstack([q0, q]), axis=0)  # step k arrives with tick k
    speed = np.abs(steps) / dt
    ratio = speed / v
    if np.any(ratio > 1 + REL_TOL):
        k = int(np.argmax((ratio > 1 + REL_TOL).any(axis=1)))
        j = int(np.argmax(ratio[k]))
        what = "from the measured start to the first setpoint" if k == 0 else f"at t = {t[k]:.3f} s"
        raise ExecutionError(
            f"joint '{names[j]}' setpoint step {what} is {_deg(abs(steps[k, j]))} in {dt * 1000:.1f} ms, "
            f"{math.degrees(speed[k, j]):.1f} deg/s, over {src_v[j]} speed limit {math.degrees(v[j]):.1f} deg/s "
            f"by {100 * (ratio[k, j] - 1):.1f} %"
        )
    max_speed = float(ratio.max()) if ratio.size else 0.0
    # -- accelerations of the sequence (the first step from the measured start excluded) ----------
    acc_ratio = float("nan")
    amax = robot.a_max if a_max is None else a_max
    if amax is not False and amax is not None and len(q) >= 3:
        amax = np.broadcast_to(np.asarray(amax, float), (P.NQ,))
        acc = np.abs(np.diff(q, n=2, axis=0)) / dt**2
        r = acc / amax
        acc_ratio = float(r.max())
        if acc_ratio > 1 + REL_TOL + 0.02:  # second differences of the sampled curve: 2 % slack
            k = int(np.argmax((r > 1 + REL_TOL + 0.02).any(axis=1)))
            j = int(np.argmax(r[k]))
            raise ExecutionError(
                f"joint '{names[j]}' setpoint acceleration at t = {t[k + 1]:.3f} s is "
                f"{math.degrees(acc[k, j]):.1f} deg/s^2, over the limit {math.degrees(amax[j]):.1f} deg/s^2 "
                f"by {100 * (r[k, j] - 1):.1f} %"
            )
    # -- collision: the motion, densely ------------------------------------------------------------
    cm = collision if collision is not None else CollisionModel(robot, scene, payload=payload)
    if resting_contact < 0 or not math.isfinite(resting_contact):
        raise ExecutionError(f"resting_contact must be a finite depth >= 0 m, got {resting_contact}")
    payload_geom = cm.payload_geom
    lifting = np.array([p.kind == "obstacle" and p.arm == payload_geom for p in cm.pairs], dtype=bool)
    # the reference from its start up to the first setpoint (the arm lags behind the setpoints)
    traj = schedule.trajectory
    n_pre = max(2, int(math.ceil(schedule.lead / dt)) + 1)
    pre_t = np.linspace(0.0, min(schedule.lead, traj.duration), n_pre)
    pre_q = np.atleast_2d(traj.evaluate(pre_t)[0])
    polylines = [
        (np.vstack([q0, q]), np.concatenate([[-dt], t])),  # measured start, then every setpoint
        (np.vstack([q0, pre_q]), np.concatenate([[-dt], pre_t])),  # the reference before the first setpoint
    ]
    worst, closest, checked = float("inf"), "", 0
    margins = cm.pair_margins(margin)
    # the payload's resting contacts at the measured start (each polyline starts there)
    d0 = cm.distance_values(q0) if len(cm.pairs) else np.zeros(0)
    resting0 = lifting & (d0 <= margins) & (d0 >= -resting_contact) if resting_contact > 0 else np.zeros(len(d0), bool)
    for pts, times in polylines:
        resting = resting0.copy()  # still lifting off (distance growing, not yet clear)
        last = d0.copy()
        for i in range(len(pts) - 1):
            a, b = pts[i], pts[i + 1]
            m = max(1, int(math.ceil(np.abs(b - a).sum() * REACH_BOUND / resolution)))
            start = 0 if (i == 0 and pts is polylines[0][0]) else 1
            for s in np.linspace(0.0, 1.0, m + 1)[start:]:
                qs = a + s * (b - a)
                dv = cm.distance_values(qs)
                checked += 1
                if not len(dv):
                    continue
                if resting.any():
                    shrinking = resting & (dv < last - 1e-7)
                    if shrinking.any():
                        p = cm.pairs[int(np.argmax(shrinking))]
                        when = times[i] + s * (times[i + 1] - times[i])
                        raise ExecutionError(
                            f"the carried {p.arm_name} would press into obstacle '{p.other_name}' it rests on: "
                            f"{1000 * float(dv[cm.pairs.index(p)]):.1f} mm at t = {max(when, 0.0):.3f} s, "
                            f"at q = {np.degrees(qs).round(2).tolist()} deg (it must lift clear)")
                    last = dv
                    resting &= dv <= margins  # clear: from now on an ordinary pair
                    dv = np.where(resting, np.inf, dv)
                kmin = int(np.argmin(dv))
                if dv[kmin] < worst:
                    worst = float(dv[kmin])
                    p = cm.pairs[kmin]
                    closest = f"{p.arm_name} - {p.other_name}"
                over = dv <= margins
                if over.any():
                    p = cm.pairs[int(np.argmin(np.where(over, dv - margins, np.inf)))]
                    when = times[i] + s * (times[i + 1] - times[i])
                    what = "the arm itself" if p.kind == "self" else f"obstacle '{p.other_name}'"
                    phase = ("at the measured start" if when <= -dt else "on the way from the measured start") if when < 0 else f"at t = {max(when, 0.0):.3f} s"
                    raise ExecutionError(
                        f"the arm would touch {what}: {p.arm_name} - {p.other_name} at "
                        f"{1000 * float(dv[cm.pairs.index(p)]):.1f} mm (allowed: more than {1000 * margin:.1f} mm) "
                        f"{phase}, at q = {np.degrees(qs).round(2).tolist()} deg"
                    )
    return ExecutionCheck(True, len(schedule), checked, worst, closest, max_speed, acc_ratio)




def checker(robot, scene, *, margin: float = 0.0, resolution: float = 0.002, payload=None,
            resting_contact: float = 0.0):
    """``check(schedule, arm_position_limits=None, arm_velocity_limits=None) -> ExecutionCheck``:
    :func:`check_execution` against ``robot`` and ``scene`` with one collision model, for
    :func:`alpha5_planner.bridge.streamer.stream`'s ``check``; with ``payload`` (a
    :class:`~alpha5_planner.payload.Payload` in the jaws) the payload is checked too, and may start
    up to ``resting_contact`` [m] into what it rests on while lifting off (see :func:`check_execution`)."""
    from .collision.model import CollisionModel

    cm = CollisionModel(robot, scene, payload=payload)

    def check(schedule, arm_position_limits=None, arm_velocity_limits=None):
        return check_execution(robot, scene, schedule, arm_position_limits=arm_position_limits,
                               arm_velocity_limits=arm_velocity_limits, margin=margin, resolution=resolution,
                               collision=cm, resting_contact=resting_contact)

    return check


# -- the plan file's scene ------------------------------------------------------------------------

def scene_files(path) -> list[tuple[str, Path]]:
    """``(obstacle name, file)`` of every file a scene TOML references (meshes, point clouds),
    resolved as the loader resolves them (relative to the scene file). A file that is not valid
    TOML references nothing (loading it fails anyway)."""
    import tomllib

    p = Path(path)
    try:
        data = tomllib.loads(p.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return []
    out = []
    obstacles = data.get("obstacles", []) if isinstance(data, dict) else []
    for o in obstacles if isinstance(obstacles, list) else []:
        if isinstance(o, dict) and isinstance(o.get("file"), str) and o["file"]:
            f = Path(o["file"])
            out.append((str(o.get("name", "")), f if f.is_absolute() else p.parent / f))
    return out


def _sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def scene_fingerprint(path) -> dict | None:
    """``{"path": ..., "sha256": ..., "files": [...]}`` of a scene file (None: planned in free space).

    ``sha256`` is the TOML's; ``files`` holds ``{"obstacle", "path", "sha256"}`` of every file it
    references (:func:`scene_files`), so a point cloud or mesh replaced after planning is seen."""
    if path is None:
        return None
    p = Path(path)
    files = [{"obstacle": name, "path": str(f.resolve()), "sha256": _sha256(f)} for name, f in scene_files(p)]
    return {"path": str(p.resolve()), "sha256": hashlib.sha256(p.read_bytes()).hexdigest(), "files": files}


def check_plan_scene(doc: dict, scene_path, *, no_scene_check: bool = False, plan_name: str = "the plan") -> str:
    """Check that a plan is replayed in the scene it was planned in; returns a one-line account.

    ``doc``: the plan JSON; ``scene_path``: the ``--scene`` given (None: none). Raises
    ExecutionError when no scene is given for a plan that records one, when the content differs,
    or when the plan records no scene at all, unless ``no_scene_check``.
    """
    recorded = doc.get("scene", "absent") if isinstance(doc, dict) else "absent"
    given = scene_fingerprint(scene_path) if scene_path is not None else None
    if no_scene_check:
        return "scene check skipped (--no-scene-check)"
    if recorded not in ("absent", None) and not (
        isinstance(recorded, dict) and isinstance(recorded.get("sha256"), str)
        and isinstance(recorded.get("files", []), list)
        and all(isinstance(f, dict) and isinstance(f.get("obstacle"), str) for f in recorded.get("files", []))
    ) and not (isinstance(recorded, dict) and "sha256" not in recorded and isinstance(recorded.get("obstacles_sha256"), str)):
        raise ExecutionError(
            f"{plan_name}: its 'scene' must be null (free space), the table alpha5 plan --out writes "
            f"({{\"path\", \"sha256\", \"files\"}}) or the one PlanResult.to_json() writes ({{\"obstacles_sha256\"}}), "
            f"got {str(recorded)[:60]!r}; re-plan it, or give --no-scene-check"
        )
    if recorded == "absent":
        if given is None and isinstance(doc, dict):  # a hand-written plan (docs/hardware-day.md step 3)
            return "the plan records no scene: checked and replayed in free space"
        raise ExecutionError(
            f"{plan_name} does not record the scene it was planned in (a hand-written plan), so it is replayed in "
            "free space only; give --no-scene-check to check it against this --scene instead"
        )
    if isinstance(recorded, dict) and "sha256" not in recorded and "obstacles_sha256" in recorded:
        # PlanResult.to_json() from Python: the obstacles it was planned among, not a file
        from .scene import Scene

        want = recorded["obstacles_sha256"]
        if given is None:
            if want == Scene().obstacles_sha256():
                return "planned and replayed in free space"
            raise ExecutionError(f"{plan_name} was planned among obstacles (sha256 {str(want)[:12]}...); "
                                 "give their scene file with --scene, or --no-scene-check to replay without one")
        have = Scene.from_toml(scene_path).obstacles_sha256()
        if have != want:
            raise ExecutionError(
                f"--scene {scene_path} has other obstacles (sha256 {have[:12]}...) than {plan_name} was planned among "
                f"(sha256 {str(want)[:12]}...); re-plan, or give --no-scene-check")
        return f"planned among these obstacles ({given['path']}: the same obstacles, sha256 {have[:12]}...)"
    if recorded is None:
        if given is None:
            return "planned and replayed in free space"
        raise ExecutionError(
            f"{plan_name} was planned in free space, but --scene {scene_path} was given; "
            "re-plan it in that scene, or give --no-scene-check"
        )
    if given is None:
        raise ExecutionError(
            f"{plan_name} was planned in the scene {recorded.get('path')} (sha256 {str(recorded.get('sha256'))[:12]}...); "
            "give it with --scene, or --no-scene-check to replay without one"
        )
    if given["sha256"] != recorded.get("sha256"):
        raise ExecutionError(
            f"--scene {scene_path} (sha256 {given['sha256'][:12]}...) is not the scene {plan_name} was planned in "
            f"({recorded.get('path')}, sha256 {str(recorded.get('sha256'))[:12]}...); re-plan, or give --no-scene-check"
        )
    if given["files"] and "files" not in recorded:
        raise ExecutionError(
            f"--scene {scene_path} references files ({', '.join(f['path'] for f in given['files'])}) that {plan_name} "
            "does not record (written before plan files did), so a replaced file cannot be seen; re-plan, or give --no-scene-check"
        )
    was = {f["obstacle"]: f.get("sha256") for f in recorded.get("files", [])}
    for f in given["files"]:
        if f["obstacle"] not in was or was[f["obstacle"]] != f["sha256"] or f["sha256"] is None:
            raise ExecutionError(
                f"--scene {scene_path}: obstacle {f['obstacle']!r}'s file {f['path']} "
                f"(sha256 {str(f['sha256'])[:12]}...) is not the one {plan_name} was planned with "
                f"(sha256 {str(was.get(f['obstacle']))[:12]}...); re-plan, or give --no-scene-check"
            )
    also = f", and its {len(given['files'])} referenced files" if given["files"] else ""
    return f"planned in this scene ({given['path']}, sha256 {given['sha256'][:12]}...){also}"


__all__ = [
    "RATE_RANGE", "LEAD_RANGE", "Schedule", "ExecutionCheck", "build_schedule", "check_execution", "checker",
    "check_rate_lead", "check_csv_curve", "scene_fingerprint", "scene_files", "check_plan_scene", "plausible_reply", "tracking_error",
]
