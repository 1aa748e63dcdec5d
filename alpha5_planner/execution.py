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
from .exceptions import ExecutionError
from .trajectory import Trajectory

#: Setpoint rates the streamer accepts [Hz]. Below 10 Hz the arm would cover more than a few
#: degrees between setpoints (its motion between them stops being a short straight step); above
#: 60 Hz four setpoints, four requests and four answers (about 108 bytes, 9.4 ms at 115200 baud, 10 bits
#: a byte) no longer fit the 60 % of a period the streamer waits for its answers.
RATE_RANGE = (10.0, 60.0)
#: Leads the streamer accepts [s]: 0 (no feed-forward) up to three times the position-loop time
#: constant the emulator models (0.1 s). A lead whose first step is too fast is refused by the check.
LEAD_RANGE = (0.0, 0.3)
#: The position loop's lag the tracking band allows for, whatever the lead [s] (the emulator's
#: time constant, 1 / its position gain of 10 per second).
LOOP_LAG = 0.1
#: Relative tolerance on speed and acceleration limits [-] (rounding of the sampled curve).
REL_TOL = 1e-3
#: How far a trajectory CSV's curve may swing outside the positions of two consecutive samples [rad].
CSV_SWING_TOL = math.radians(0.5)


def check_rate_lead(rate_hz: float, lead: float) -> None:
    """Raise ExecutionError unless the rate and lead are inside :data:`RATE_RANGE`, :data:`LEAD_RANGE`."""
    lo, hi = RATE_RANGE
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and lo <= rate_hz <= hi):
        raise ExecutionError(f"rate {rate_hz!r} Hz is outside the allowed range [{lo:g}, {hi:g}] Hz")
    lo, hi = LEAD_RANGE
    if not (isinstance(lead, (int, float)) and math.isfinite(lead) and lo <= lead <= hi):
        raise ExecutionError(f"lead {lead!r} s is outside the allowed range [{lo:g}, {hi:g}] s")


@dataclass(frozen=True)
class Schedule:
    """The setpoints the streamer sends, tick by tick.

    Attributes:
        t: (N,) schedule time of each tick, ``k / rate_hz`` [s].
        q: (N, 4) POSITION setpoint of each tick [rad]; the last is the goal (held afterwards).
        ref: (N, 4) the reference at each tick's time (where the arm should be with its lag
            cancelled by the lead) [rad].
        q_start: (4,) where the arm was measured before the first tick (or the trajectory's
            start if not measured) [rad].
        rate_hz: [Hz]; lead: [s].
        trajectory: the trajectory the setpoints come from (its clock starts at 0 here).
    """

    t: np.ndarray
    q: np.ndarray
    ref: np.ndarray
    q_start: np.ndarray
    rate_hz: float
    lead: float
    trajectory: Trajectory

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def goal(self) -> np.ndarray:
        return self.q[-1]

    @property
    def duration(self) -> float:
        """Time of the last tick [s] (the goal is held from then on)."""
        return float(self.t[-1])

    def __len__(self) -> int:
        return int(self.t.size)

    def band(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Per joint, the interval the arm is expected in at tick ``k`` [rad]: between the
        reference ``max(lead, LOOP_LAG)`` behind (a position loop lags), the reference, and the
        setpoint (a lead ahead)."""
        k = min(max(int(k), 0), len(self) - 1)
        behind = self.trajectory.evaluate(max(self.t[k] - max(self.lead, LOOP_LAG), 0.0))[0]
        pts = np.vstack([behind, self.ref[k], self.q[k]])
        return pts.min(axis=0), pts.max(axis=0)


def _rebased(traj: Trajectory) -> Trajectory:
    """The trajectory with its clock starting at 0 (a CSV may start anywhere, even at t < 0)."""
    if traj.t[0] == 0.0:
        return traj
    return Trajectory(t=traj.t - traj.t[0], q=traj.q, qd=traj.qd, qdd=traj.qdd)


def build_schedule(traj: Trajectory, rate_hz: float = 50.0, lead: float = 0.1, *, q_start=None) -> Schedule:
    """The exact setpoint sequence for ``traj`` at ``rate_hz`` [Hz] and ``lead`` [s] (module docstring).

    ``q_start``: where the arm is, measured (default: the trajectory's start). Raises
    ExecutionError for a rate or lead outside the allowed ranges.
    """
    check_rate_lead(rate_hz, lead)
    traj = _rebased(traj)
    dt = 1.0 / rate_hz
    T = traj.duration
    # ticks until the reference has ended (the setpoint reached the goal a lead earlier)
    n = int(math.ceil(T / dt - 1e-9)) + 1 if T > 0 else 1
    t = np.arange(n) * dt
    q, _ = traj.evaluate(np.minimum(t + lead, T))
    q = np.atleast_2d(q)
    q[-1] = traj.goal
    ref = np.atleast_2d(traj.evaluate(np.minimum(t, T))[0])
    q0 = traj.start if q_start is None else np.asarray(q_start, dtype=float)
    if q0.shape != (P.NQ,):
        raise ExecutionError(f"the measured start must be {P.NQ} joint angles [rad], got shape {q0.shape}")
    return Schedule(t=_ro(t), q=_ro(q), ref=_ro(ref), q_start=_ro(q0), rate_hz=float(rate_hz), lead=float(lead),
                    trajectory=traj)


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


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
                lo[j], src_lo[j] = alo[j], "the arm's own"
            if ahi[j] < hi[j]:
                hi[j], src_hi[j] = ahi[j], "the arm's own"
    v = np.asarray(robot.v_max, float).copy()
    src_v = ["rated"] * P.NQ
    if arm_velocity_limits is not None:
        av = np.broadcast_to(np.abs(np.asarray(arm_velocity_limits, float)), (P.NQ,))
        for j in range(P.NQ):
            if av[j] < v[j]:
                v[j], src_v[j] = av[j], "the arm's own"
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
        collision: a CollisionModel of ``robot`` and ``scene`` to reuse (default: a fresh one).
    """
    from .collision import REACH_BOUND, CollisionModel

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
    cm = collision if collision is not None else CollisionModel(robot, scene)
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
    for pts, times in polylines:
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


# -- trajectory files ----------------------------------------------------------------------------

def check_csv_curve(traj: Trajectory, tol: float = CSV_SWING_TOL) -> None:
    """Refuse a trajectory file whose curve between samples swings outside them.

    The streamer follows the cubic Hermite curve through the file's positions and velocities; a
    file whose ``v_*`` columns do not match its positions (two samples at the same pose with
    velocities, say) describes a motion between the samples that its positions do not show.
    Raises ExecutionError naming the joint, the samples and the swing.
    """
    if traj.t.size < 2:
        return
    sub = 16
    s = np.linspace(0.0, 1.0, sub + 1)[1:-1]
    t0, t1 = traj.t[:-1], traj.t[1:]
    ts = (t0[:, None] + s[None, :] * (t1 - t0)[:, None]).ravel()
    qs = np.atleast_2d(traj.evaluate(ts)[0]).reshape(t0.size, s.size, P.NQ)
    lo = np.minimum(traj.q[:-1], traj.q[1:])[:, None, :]
    hi = np.maximum(traj.q[:-1], traj.q[1:])[:, None, :]
    swing = np.maximum(lo - qs, qs - hi).max(axis=1)  # (segments, joints)
    if np.any(swing > tol):
        i, j = np.unravel_index(int(np.argmax(swing)), swing.shape)
        raise ExecutionError(
            f"the trajectory's curve between samples {i} (t = {t0[i]:.3f} s) and {i + 1} (t = {t1[i]:.3f} s) "
            f"swings {_deg(float(swing[i, j]))} outside their positions on joint '{P.JOINT_NAMES[j]}' "
            f"(allowed {_deg(tol)}): its velocity columns do not match its positions; resample it densely"
        )


# -- the plan file's scene ------------------------------------------------------------------------

def scene_fingerprint(path) -> dict | None:
    """``{"path": ..., "sha256": ...}`` of a scene file (None: planned in free space)."""
    if path is None:
        return None
    p = Path(path)
    return {"path": str(p.resolve()), "sha256": hashlib.sha256(p.read_bytes()).hexdigest()}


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
    if recorded == "absent":
        raise ExecutionError(
            f"{plan_name} does not record the scene it was planned in (written before plan files did); "
            "re-plan it with alpha5 plan --out, or give --no-scene-check to replay it anyway"
        )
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
    return f"planned in this scene ({given['path']}, sha256 {given['sha256'][:12]}...)"


# -- while streaming ------------------------------------------------------------------------------

#: Feedback outside the travel by more than this is implausible [rad].
TRAVEL_TOL = math.radians(3.0)
#: A reading may move at most this factor of the rated speed since the last one (plus TRAVEL_TOL/3).
SPEED_SLACK = 2.0


def plausible_reply(q, *, q_prev=None, dt: float | None = None, q_min=None, q_max=None, v_max=None,
                    travel_tol: float = TRAVEL_TOL) -> tuple[bool, str]:
    """Whether a joint reading ``q`` [rad] (4,) is believable; returns ``(ok, why_not)``.

    Finite; inside ``[q_min - travel_tol, q_max + travel_tol]``; and, given the previous reading
    ``q_prev`` taken ``dt`` seconds earlier, no joint moved faster than ``SPEED_SLACK`` times its
    rated speed (plus a third of ``travel_tol`` of noise) in between.
    """
    q = np.asarray(q, dtype=float)
    q_min = P.Q_MIN if q_min is None else np.asarray(q_min, float)
    q_max = P.Q_MAX if q_max is None else np.asarray(q_max, float)
    v_max = P.V_MAX if v_max is None else np.asarray(v_max, float)
    if q.shape != (P.NQ,) or not np.all(np.isfinite(q)):
        return False, f"not {P.NQ} finite angles: {q.tolist()}"
    out = (q < q_min - travel_tol) | (q > q_max + travel_tol)
    if out.any():
        j = int(np.argmax(out))
        return False, (f"joint '{P.JOINT_NAMES[j]}' reads {_deg(q[j])}, outside its travel "
                       f"[{math.degrees(q_min[j]):.1f}, {math.degrees(q_max[j]):.1f}] deg by more than {_deg(travel_tol)}")
    if q_prev is not None and dt is not None:
        jump = np.abs(q - np.asarray(q_prev, float))
        allowed = SPEED_SLACK * v_max * max(dt, 0.0) + travel_tol / 3
        if np.any(jump > allowed):
            j = int(np.argmax(jump - allowed))
            return False, (f"joint '{P.JOINT_NAMES[j]}' moved {_deg(jump[j])} in {1000 * dt:.0f} ms since the last "
                           f"reading (at most {_deg(allowed[j])} at {SPEED_SLACK:g}x its rated speed)")
    return True, ""


def tracking_error(schedule: Schedule, k: int, q_meas) -> np.ndarray:
    """(4,) how far each measured joint is outside the band the arm is expected in at tick ``k`` [rad]."""
    lo, hi = schedule.band(k)
    q = np.asarray(q_meas, float)
    return np.maximum(np.maximum(lo - q, q - hi), 0.0)


__all__ = [
    "RATE_RANGE", "LEAD_RANGE", "Schedule", "ExecutionCheck", "build_schedule", "check_execution", "check_rate_lead",
    "check_csv_curve", "scene_fingerprint", "check_plan_scene", "plausible_reply", "tracking_error",
]
