"""The exact setpoint sequence the streamer sends, and what the streamer believes while sending it.

Pure functions of a :class:`~alpha5_planner.trajectory.Trajectory` (numbers only: no model, no
collision), so the bridge can build the very :class:`Schedule` that
:func:`alpha5_planner.execution.check_execution` checked and iterate it tick by tick. See
:mod:`alpha5_planner.execution` (the public place for all of this) for the sequence and its check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import params as P
from ..exceptions import ExecutionError
from ..trajectory import Trajectory

#: Setpoint rates the streamer accepts [Hz]. Below 10 Hz the arm would cover more than a few
#: degrees between setpoints (its motion between them stops being a short straight step); above
#: 60 Hz four setpoints, four requests and four answers (about 108 bytes, 9.4 ms at 115200 baud, 10 bits
#: a byte) leave too little of the 80 % of a period the streamer waits for its answers.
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


def _deg(x: float) -> str:
    return f"{math.degrees(x):.2f} deg"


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


# -- while streaming ------------------------------------------------------------------------------

#: Feedback outside the travel by more than this is implausible [rad].
TRAVEL_TOL = math.radians(5.0)  # as the transport's own filter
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
    "RATE_RANGE", "LEAD_RANGE", "LOOP_LAG", "Schedule", "build_schedule", "check_rate_lead", "check_csv_curve",
    "plausible_reply", "tracking_error",
]
