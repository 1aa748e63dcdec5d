"""Time parameterisation: from a geometric path to a timed trajectory, and back to samples.

A planner returns a *path*: joint vectors ``q = (base, shoulder, elbow, wrist)`` [rad] with no
timing. The arm needs a *trajectory*: positions and velocities as functions of time that respect
the joint limits, the rated speeds and an acceleration limit. This module makes one, holds it
(:class:`Trajectory`), samples it at a rate, checks it against the limits
(:func:`check_limits`) and reads and writes the project's trajectory CSV::

    t,base,shoulder,elbow,wrist,v_base,v_shoulder,v_elbow,v_wrist      (seconds, radians, rad/s)

Methods of :func:`time_parameterize`:

``"toppra"`` (the default)
    A cubic spline (``not-a-knot``) through every waypoint, parameterised by chord length, so the
    curve passes through the path exactly; then toppra's time-optimal path parameterisation
    (reachability analysis) under joint velocity and acceleration box constraints, with zero path
    speed at both ends. The motion never stops in between: this is what streaming needs (the
    thesis's stop-and-go came from switching between position references). toppra enforces its
    constraints at grid points only; to keep the curve between grid points inside the real limits
    the constraints are tightened by ``margin`` (3 % by default), so a sampled trajectory stays
    within ``v_max`` and ``a_max``.

``"trapezoid"``
    A straight joint-space segment between consecutive waypoints, each a synchronised trapezoidal
    speed profile that starts and ends at rest. Exact, dependency-free and predictable, but it
    stops at every waypoint: fit for a point-to-point move or a sparse path (an approach move),
    not for a dense planner path. (ruckig was considered; its free edition has no intermediate
    waypoints, which is the case that matters here.)

The position limits hold by construction whenever the waypoints are inside them: the spline
through the waypoints may bulge beyond the polygon of the path, so ``"toppra"`` computes the
spline's exact range on every segment (the extrema of each cubic) and, for every joint whose
spline leaves ``[q_min, q_max]``, uses the shape-preserving piecewise cubic (PCHIP) through the
same waypoints instead, which never leaves the range of the two waypoints it joins. toppra only
retimes that curve, so the trajectory's positions are points of it. (Found by the property test:
a random 28-waypoint path 11.5 deg inside the wrist's 330-deg limit gave 341.9 deg.)

Units are SI throughout: seconds, radians, rad/s, rad/s^2.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import params as P
from .exceptions import TrajectoryError

#: Column names of the trajectory CSV, in order.
CSV_COLUMNS: tuple[str, ...] = (
    "t",
    *P.JOINT_NAMES,
    *(f"v_{n}" for n in P.JOINT_NAMES),
)

METHODS = ("toppra", "trapezoid")
#: toppra grid spacing along the path's chord length [rad]: fine enough that the constraints,
#: enforced at grid points only, hold between them to within the margin.
GRID_STEP = 0.003


#: Longest trajectory this module makes, reads or samples [s] (an hour: the longest task, a slow
#: replay, is minutes), and most samples it makes in one array: memory is bounded for any input
#: (a CSV with t = 1e6 s, a speed fraction of 1e-5, a rate of 1 MHz are refused before allocating).
MAX_DURATION = 3600.0
MAX_SAMPLES = 1_000_000


def _check_size(duration: float, rate_hz: float, what: str) -> None:
    if not duration <= MAX_DURATION:
        raise TrajectoryError(
            f"{what} would last {duration:.6g} s, more than the {MAX_DURATION:g} s allowed "
            "(alpha5_planner.trajectory.MAX_DURATION): check the times, speeds and speed fraction"
        )
    if not duration * rate_hz <= MAX_SAMPLES:
        raise TrajectoryError(
            f"{what} of {duration:.6g} s at {rate_hz:g} Hz would be {duration * rate_hz:.3g} samples, more than the "
            f"{MAX_SAMPLES:,} allowed (alpha5_planner.trajectory.MAX_SAMPLES): use a rate up to "
            f"{MAX_SAMPLES / max(duration, 1e-9):.0f} Hz"
        )


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)  # a copy: the trajectory owns its data
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Trajectory:
    """Joint positions and velocities at increasing times.

    Attributes:
        t: sample times, shape (N,), strictly increasing, starting anywhere (usually 0) [s].
        q: joint positions at ``t``, shape (N, 4) [rad].
        qd: joint velocities at ``t``, shape (N, 4) [rad/s].
        qdd: joint accelerations at ``t``, shape (N, 4) [rad/s^2], or None if unknown.

    Between samples the trajectory is the cubic Hermite curve through ``(q, qd)``; that is what
    :meth:`evaluate` and :meth:`sample` return.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray | None = None

    def __post_init__(self) -> None:
        t, q, qd = _readonly(self.t), _readonly(self.q), _readonly(self.qd)
        if t.ndim != 1 or t.size < 1:
            raise TrajectoryError(f"trajectory times must be a non-empty 1-D array, got shape {t.shape}")
        n = t.size
        for name, a in (("q", q), ("qd", qd)):
            if a.shape != (n, P.NQ):
                raise TrajectoryError(f"trajectory {name} must have shape ({n}, {P.NQ}) to match t, got {a.shape}")
        qdd = None
        if self.qdd is not None:
            qdd = _readonly(self.qdd)
            if qdd.shape != (n, P.NQ):
                raise TrajectoryError(f"trajectory qdd must have shape ({n}, {P.NQ}) to match t, got {qdd.shape}")
        for name, a in (("t", t), ("q", q), ("qd", qd), ("qdd", qdd)):
            if a is not None and not np.all(np.isfinite(a)):
                raise TrajectoryError(f"trajectory {name} has non-finite values (NaN or inf); all must be finite")
        if n > MAX_SAMPLES:
            raise TrajectoryError(f"a trajectory has {n:,} samples, more than the {MAX_SAMPLES:,} allowed (MAX_SAMPLES)")
        if t[-1] - t[0] > MAX_DURATION:
            raise TrajectoryError(
                f"a trajectory lasts {t[-1] - t[0]:.6g} s (t = {t[0]:.6g} to {t[-1]:.6g} s), more than the {MAX_DURATION:g} s "
                "allowed (alpha5_planner.trajectory.MAX_DURATION)"
            )
        if n > 1 and np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise TrajectoryError(
                f"trajectory times must increase strictly; t[{i}] = {t[i]:.6f} s, t[{i + 1}] = {t[i + 1]:.6f} s"
            )
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "qd", qd)
        object.__setattr__(self, "qdd", qdd)

    @property
    def duration(self) -> float:
        """Time from the first sample to the last [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def start(self) -> np.ndarray:
        """The first joint vector [rad]."""
        return self.q[0]

    @property
    def goal(self) -> np.ndarray:
        """The last joint vector [rad]."""
        return self.q[-1]

    def evaluate(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Positions [rad] and velocities [rad/s] at ``times`` [s] (clamped to the trajectory).

        A scalar time gives arrays of shape (4,), an array of M times gives (M, 4).
        """
        scalar = np.ndim(times) == 0
        ts = np.clip(np.atleast_1d(np.asarray(times, dtype=float)), self.t[0], self.t[-1])
        q, qd, _ = _hermite(self.t, self.q, self.qd, ts)
        return (q[0], qd[0]) if scalar else (q, qd)

    def sample(self, rate_hz: float) -> Trajectory:
        """The trajectory at a fixed rate: times ``t0, t0 + 1/rate, ...`` and the last time [Hz]."""
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise TrajectoryError(f"sample rate must be a positive number of Hz, got {rate_hz!r}")
        _check_size(self.duration, rate_hz, "sampling the trajectory")
        dt = 1.0 / rate_hz
        ts = self.t[0] + np.arange(0.0, self.duration, dt)
        if ts.size == 0 or ts[-1] < self.t[-1] - 1e-9:
            ts = np.append(ts, self.t[-1])
        q, qd, qdd = _hermite(self.t, self.q, self.qd, ts)
        if self.qdd is not None:
            qdd = np.column_stack([np.interp(ts, self.t, self.qdd[:, j]) for j in range(P.NQ)])
        return Trajectory(t=ts, q=q, qd=qd, qdd=qdd)

    def to_csv(self, path: str | Path) -> None:
        """Write the project's trajectory CSV (see the module docstring)."""
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(CSV_COLUMNS)
            for i in range(self.t.size):
                w.writerow([repr(float(self.t[i]))] + [repr(float(v)) for v in (*self.q[i], *self.qd[i])])

    @classmethod
    def from_csv(cls, path: str | Path) -> Trajectory:
        """Read the project's trajectory CSV; raises TrajectoryError on a malformed file."""
        path = Path(path)
        try:
            with open(path, newline="") as f:
                rows = list(csv.reader(f))
        except OSError as e:
            raise TrajectoryError(f"cannot read trajectory CSV {path}: {e}") from e
        except UnicodeDecodeError as e:
            raise TrajectoryError(f"trajectory CSV {path} is not UTF-8 text (byte {e.start})") from None
        if not rows:
            raise TrajectoryError(f"trajectory CSV {path} is empty; expected the header {','.join(CSV_COLUMNS)}")
        header = [h.strip() for h in rows[0]]
        if header != list(CSV_COLUMNS):
            raise TrajectoryError(
                f"trajectory CSV {path} has the header {','.join(header)}; expected {','.join(CSV_COLUMNS)}"
            )
        body = [r for r in rows[1:] if r and any(c.strip() for c in r)]
        if not body:
            raise TrajectoryError(f"trajectory CSV {path} has a header but no samples")
        try:
            data = np.array([[float(c) for c in r] for r in body], dtype=float)
        except ValueError as e:
            raise TrajectoryError(f"trajectory CSV {path} has a non-numeric value: {e}") from e
        if data.shape[1] != len(CSV_COLUMNS):
            raise TrajectoryError(f"trajectory CSV {path} rows must have {len(CSV_COLUMNS)} values")
        return cls(t=data[:, 0], q=data[:, 1:5], qd=data[:, 5:9])


def _hermite(t: np.ndarray, q: np.ndarray, qd: np.ndarray, ts: np.ndarray):
    """Cubic Hermite interpolation of (q, qd) at ``ts``: positions, velocities, accelerations."""
    if t.size == 1:
        z = np.zeros((ts.size, q.shape[1]))
        return np.repeat(q[:1], ts.size, axis=0), z, z.copy()
    i = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.size - 2)
    h = (t[i + 1] - t[i])[:, None]
    s = ((ts - t[i])[:, None]) / h
    p0, p1, m0, m1 = q[i], q[i + 1], qd[i] * h, qd[i + 1] * h
    s2, s3 = s * s, s * s * s
    pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1
    vel = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 + (3 * s2 - 2 * s) * m1) / h
    acc = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (-12 * s + 6) * p1 + (6 * s - 2) * m1) / (h * h)
    return pos, vel, acc


def _check_path(path) -> np.ndarray:
    try:
        pts = np.asarray(path, dtype=float)
    except (TypeError, ValueError) as e:
        raise TrajectoryError(f"a path must be a sequence of joint vectors of {P.NQ} numbers: {e}") from e
    if pts.ndim != 2 or pts.shape[1] != P.NQ:
        raise TrajectoryError(f"a path must have shape (N, {P.NQ}) (base, shoulder, elbow, wrist), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise TrajectoryError("a path has non-finite values (NaN or inf); all must be finite")
    if pts.shape[0] < 1:
        raise TrajectoryError("a path needs at least one waypoint")
    # Drop repeated waypoints: they carry no geometry and break the chord-length parameter.
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    return pts[keep]


def _check_rates(v_max, a_max) -> tuple[np.ndarray, np.ndarray]:
    v = np.broadcast_to(np.asarray(P.V_MAX if v_max is None else v_max, dtype=float), (P.NQ,)).copy()
    a = np.broadcast_to(np.asarray(P.A_MAX if a_max is None else a_max, dtype=float), (P.NQ,)).copy()
    for name, x, unit in (("v_max", v, "rad/s"), ("a_max", a, "rad/s^2")):
        if not np.all(np.isfinite(x) & (x > 0)):
            raise TrajectoryError(f"{name} must be {P.NQ} positive finite numbers [{unit}], got {x.tolist()}")
    return v, a


def time_parameterize(
    path,
    v_max=None,
    a_max=None,
    method: str = "toppra",
    *,
    rate_hz: float = 100.0,  # [Hz] density of the returned samples
    margin: float = 0.03,  # [-] toppra only: constraints tightened by this fraction
    q_min=None,  # [rad] position limits the curve keeps, default params.Q_MIN
    q_max=None,  # [rad] default params.Q_MAX
) -> Trajectory:
    """A timed trajectory through ``path`` (N x 4 joint vectors [rad]) within the given limits.

    Args:
        path: waypoints (base, shoulder, elbow, wrist) [rad]; repeated waypoints are dropped.
        v_max: joint speed limits [rad/s], default the rated speeds ``params.V_MAX``.
        a_max: joint acceleration limits [rad/s^2], default ``params.A_MAX``.
        method: ``"toppra"`` (time-optimal, smooth, never stops) or ``"trapezoid"`` (straight
            segments, stops at each waypoint); see the module docstring.
        rate_hz: the returned trajectory is sampled at this rate [Hz] (plus the waypoint times
            for ``"trapezoid"``); :meth:`Trajectory.evaluate` interpolates in between.
        margin: toppra's constraints are ``(1 - margin)`` times the limits, which keeps the
            curve between its grid points inside the limits.
        q_min, q_max: joint position limits [rad] (default ``params.Q_MIN`` / ``Q_MAX``): where
            the waypoints are inside them, so is every point of the trajectory (see the module
            docstring); waypoints outside them are left to :func:`check_limits` to report.

    Starts and ends at rest. A path of a single configuration gives a trajectory of one sample.
    Raises TrajectoryError on a malformed path or limits, an unknown method, or when toppra fails.
    """
    pts = _check_path(path)
    v, a = _check_rates(v_max, a_max)
    if method not in METHODS:
        raise TrajectoryError(f"unknown time parameterisation method {method!r}; known: {', '.join(METHODS)}")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise TrajectoryError(f"rate_hz must be a positive number of Hz, got {rate_hz!r}")
    if pts.shape[0] == 1:
        z = np.zeros((1, P.NQ))
        return Trajectory(t=np.zeros(1), q=pts, qd=z, qdd=z)
    if method == "trapezoid":
        return _trapezoid(pts, v, a, rate_hz)
    if not (0.0 <= margin < 0.5):
        raise TrajectoryError(f"margin must be in [0, 0.5), got {margin!r}")
    lo = np.broadcast_to(np.asarray(P.Q_MIN if q_min is None else q_min, dtype=float), (P.NQ,))
    hi = np.broadcast_to(np.asarray(P.Q_MAX if q_max is None else q_max, dtype=float), (P.NQ,))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
        raise TrajectoryError(f"q_min must be below q_max, both {P.NQ} finite numbers [rad]; got {lo.tolist()}, {hi.tolist()}")
    return _toppra(pts, v, a, margin, rate_hz, lo, hi)


def _segment_range(pp) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimum and maximum of a piecewise cubic on each segment, per joint: shape (S, 4).

    ``pp`` is a scipy PPoly (CubicSpline, PchipInterpolator) with coefficients ``c[k, i, j]`` of
    ``(x - x_i)^(3-k)`` on segment i; its extrema are at the segment's ends and at the roots of
    the derivative inside it."""
    c = np.asarray(pp.c, dtype=float)
    h = np.diff(pp.x)[:, None] * np.ones((1, c.shape[2]))
    c3, c2, c1, c0 = c[0], c[1], c[2], c[3]
    cands = [np.zeros_like(h), h]
    qa, qb, qc = 3.0 * c3, 2.0 * c2, c1  # p'(x) = qa x^2 + qb x + qc
    disc = qb * qb - 4.0 * qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = np.abs(qa) > 1e-300
        r1 = np.where(quad, (-qb + root) / (2.0 * qa), np.where(np.abs(qb) > 1e-300, -qc / qb, 0.0))
        r2 = np.where(quad, (-qb - root) / (2.0 * qa), r1)
    for r in (r1, r2):
        ok = np.isfinite(r) & (disc >= 0) & (r > 0) & (r < h)
        cands.append(np.where(ok, r, 0.0))
    vals = np.stack([((c3 * x + c2) * x + c1) * x + c0 for x in cands])
    return vals.min(axis=0), vals.max(axis=0)


def _limit_safe_curve(ss: np.ndarray, pts: np.ndarray, q_min: np.ndarray, q_max: np.ndarray):
    """The not-a-knot cubic spline through ``pts``, with every joint whose spline leaves
    ``[q_min, q_max]`` anywhere replaced by its PCHIP (which stays within each segment's two
    waypoints): a scipy PPoly of the same breakpoints."""
    from scipy.interpolate import CubicSpline, PchipInterpolator, PPoly

    spline = CubicSpline(ss, pts, bc_type="not-a-knot", axis=0)
    lo, hi = _segment_range(spline)
    bad = (lo.min(axis=0) < q_min) | (hi.max(axis=0) > q_max)
    if not bad.any():
        return spline
    c = np.array(spline.c)
    c[:, :, bad] = np.asarray(PchipInterpolator(ss, pts, axis=0).c)[:, :, bad]
    return PPoly(c, spline.x)


def _curve_path(pp):
    """``pp`` (a PPoly over the chord length, values of shape (4,)) as toppra's geometric path."""
    from toppra.interpolator import AbstractGeometricPath

    d1 = pp.derivative()
    d2 = d1.derivative()

    class _Curve(AbstractGeometricPath):
        def __call__(self, path_positions, order=0):
            return (pp, d1, d2)[order](path_positions)

        @property
        def dof(self):
            return P.NQ

        @property
        def path_interval(self):
            return np.array([pp.x[0], pp.x[-1]])

    return _Curve()


def _toppra(pts: np.ndarray, v: np.ndarray, a: np.ndarray, margin: float, rate_hz: float,
            q_min: np.ndarray, q_max: np.ndarray) -> Trajectory:
    try:
        import toppra  # noqa: F401  (the package, before its submodules)
        import toppra.algorithm as algo
        import toppra.constraint as constraint
    except ImportError as e:  # pragma: no cover - toppra is a dependency
        raise TrajectoryError("method 'toppra' needs toppra: pip install 'toppra>=0.6'") from e

    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    spline = _curve_path(_limit_safe_curve(ss, pts, q_min, q_max))
    n_grid = int(np.clip(ss[-1] / GRID_STEP, 200, 8000))
    grid = np.linspace(0.0, ss[-1], n_grid + 1)
    v_lim, a_lim = v * (1.0 - margin), a * (1.0 - margin)
    for _attempt in range(4):
        instance = algo.TOPPRA(
            [
                constraint.JointVelocityConstraint(np.column_stack([-v_lim, v_lim])),
                constraint.JointAccelerationConstraint(np.column_stack([-a_lim, a_lim])),
            ],
            spline,
            gridpoints=grid,
            parametrizer="ParametrizeConstAccel",
        )
        try:
            jtraj = instance.compute_trajectory(0.0, 0.0)
        except Exception as e:  # toppra raises assorted errors on degenerate input
            raise TrajectoryError(f"toppra could not parameterise the path: {e}") from e
        if jtraj is None:
            raise TrajectoryError(
                "toppra could not parameterise the path (no feasible speed profile); "
                "try method='trapezoid' or a smoother path"
            )
        duration = float(jtraj.duration)
        _check_size(duration, rate_hz, "the timed path")
        ts = np.arange(0.0, duration, 1.0 / rate_hz)
        if ts[-1] < duration - 1e-9:
            ts = np.append(ts, duration)
        # Constraints hold at grid points only: where the curve between them goes beyond a limit
        # (tight curvature), tighten that joint's constraint by the excess and solve again.
        dense = np.linspace(0.0, duration, max(4 * ts.size, 2 * n_grid))
        v_ratio = np.abs(jtraj(dense, 1)).max(axis=0) / v
        a_ratio = np.abs(jtraj(dense, 2)).max(axis=0) / a
        if v_ratio.max() <= 1.0 and a_ratio.max() <= 1.0:
            break
        v_lim = v_lim / np.maximum(v_ratio, 1.0) * 0.99
        a_lim = a_lim / np.maximum(a_ratio, 1.0) * 0.99
    q, qd, qdd = jtraj(ts), jtraj(ts, 1), jtraj(ts, 2)
    q[0], q[-1] = pts[0], pts[-1]  # exact ends (toppra's are within rounding)
    # Points of the curve; only rounding could put one a hair past a limit the waypoints keep.
    q = np.clip(q, np.minimum(q_min, pts.min(axis=0)), np.maximum(q_max, pts.max(axis=0)))
    qd[0] = qd[-1] = 0.0
    return Trajectory(t=ts, q=q, qd=qd, qdd=qdd)


def trapezoid_profile(vs: float, as_: float, ts: np.ndarray):
    """s(t), s'(t), s''(t) of a rest-to-rest trapezoid over s in [0, 1] with speed vs, accel as_."""
    if vs * vs / as_ >= 1.0:  # triangular: never reaches vs
        tb = np.sqrt(1.0 / as_)
        vs = as_ * tb
        tc = 0.0
    else:
        tb = vs / as_
        tc = 1.0 / vs - tb
    T = 2 * tb + tc
    s = np.empty_like(ts)
    sd = np.empty_like(ts)
    sdd = np.empty_like(ts)
    acc = ts < tb
    cru = (ts >= tb) & (ts < tb + tc)
    dec = ts >= tb + tc
    s[acc], sd[acc], sdd[acc] = 0.5 * as_ * ts[acc] ** 2, as_ * ts[acc], as_
    s[cru], sd[cru], sdd[cru] = 0.5 * as_ * tb**2 + vs * (ts[cru] - tb), vs, 0.0
    r = np.clip(T - ts[dec], 0.0, None)
    s[dec], sd[dec], sdd[dec] = 1.0 - 0.5 * as_ * r**2, as_ * r, -as_
    return s, sd, sdd, T


def _trapezoid(pts: np.ndarray, v: np.ndarray, a: np.ndarray, rate_hz: float) -> Trajectory:
    t_all, q_all, qd_all, qdd_all = [], [], [], []
    t0 = 0.0
    segments = []
    for k in range(pts.shape[0] - 1):
        d = pts[k + 1] - pts[k]
        ad = np.abs(d)
        moving = ad > 0
        vs = float(np.min(v[moving] / ad[moving]))  # [1/s] path speed that keeps every joint within v
        as_ = float(np.min(a[moving] / ad[moving]))
        segments.append((d, vs, as_, trapezoid_profile(vs, as_, np.zeros(1))[3]))
    _check_size(sum(T for *_, T in segments) + pts.shape[0] / rate_hz, rate_hz, "the timed path")  # before allocating
    for k, (d, vs, as_, T) in enumerate(segments):
        ts = np.arange(0.0, T, 1.0 / rate_hz)
        ts = np.append(ts, T)
        s, sd, sdd, _ = trapezoid_profile(vs, as_, ts)
        sl = slice(0 if k == 0 else 1, None)  # the shared waypoint once
        t_all.append(t0 + ts[sl])
        q_all.append(pts[k] + s[sl, None] * d)
        qd_all.append(sd[sl, None] * d)
        qdd_all.append(sdd[sl, None] * d)
        t0 += T
    q = np.concatenate(q_all)
    q[-1] = pts[-1]
    return Trajectory(t=np.concatenate(t_all), q=q, qd=np.concatenate(qd_all), qdd=np.concatenate(qdd_all))


@dataclass(frozen=True)
class JointLimits:
    """Limits a trajectory must respect.

    Attributes:
        q_min, q_max: joint position limits, shape (4,) [rad].
        v_max: joint speed limits, shape (4,) [rad/s].
        a_max: joint acceleration limits, shape (4,) [rad/s^2], or None to leave them unchecked.
    """

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray | None = None

    @classmethod
    def from_params(cls, with_acceleration: bool = False) -> JointLimits:
        """The manual's travel and rated speeds (and ``params.A_MAX`` if asked)."""
        return cls(P.Q_MIN.copy(), P.Q_MAX.copy(), P.V_MAX.copy(), P.A_MAX.copy() if with_acceleration else None)

    @classmethod
    def of(cls, source: Any = None) -> JointLimits:
        """Limits from None (the params), a JointLimits, a Robot (``q_min``, ``q_max``, ``v_max``)
        or the params module (``Q_MIN``, ``Q_MAX``, ``V_MAX``)."""
        if source is None:
            return cls.from_params()
        if isinstance(source, JointLimits):
            return source
        if all(hasattr(source, n) for n in ("q_min", "q_max", "v_max")):
            return cls(np.asarray(source.q_min, float), np.asarray(source.q_max, float),
                       np.asarray(source.v_max, float), getattr(source, "a_max", None))
        if all(hasattr(source, n) for n in ("Q_MIN", "Q_MAX", "V_MAX")):
            return cls(np.asarray(source.Q_MIN, float), np.asarray(source.Q_MAX, float),
                       np.asarray(source.V_MAX, float), None)
        raise TrajectoryError(
            f"cannot read joint limits from {type(source).__name__}; give a JointLimits, a Robot or alpha5_planner.params"
        )


def _fmt(value: float, unit: str, deg_unit: str) -> str:
    return f"{value:.4f} {unit} ({np.degrees(value):.2f} {deg_unit})"


def check_limits(traj: Trajectory, limits: Any = None, *, rel_tol: float = 1e-3, pos_tol: float = 1e-6) -> None:
    """Raise TrajectoryError if ``traj`` leaves the joint limits or exceeds the speed limits.

    Checks positions against ``[q_min - pos_tol, q_max + pos_tol]`` [rad]; speeds, both the
    recorded ``qd`` and the finite differences of ``q`` between samples (so a file whose ``qd``
    column does not match its positions cannot sneak past), against ``v_max * (1 + rel_tol)``;
    and accelerations ``qdd``, when the trajectory has them and ``limits.a_max`` is set. The
    message names the joint, the time, the value, the limit and by how much it is exceeded.
    ``limits``: see :meth:`JointLimits.of` (default: the manual's travel and rated speeds).
    """
    lim = JointLimits.of(limits)
    names = P.JOINT_NAMES
    q, qd, t = traj.q, traj.qd, traj.t
    lo = q < lim.q_min - pos_tol
    hi = q > lim.q_max + pos_tol
    if lo.any() or hi.any():
        over = np.where(lo, lim.q_min - q, 0.0) + np.where(hi, q - lim.q_max, 0.0)
        i, j = np.unravel_index(int(np.argmax(over)), over.shape)
        side = "below the minimum" if lo[i, j] else "above the maximum"
        bound = lim.q_min[j] if lo[i, j] else lim.q_max[j]
        raise TrajectoryError(
            f"joint '{names[j]}' position {_fmt(q[i, j], 'rad', 'deg')} at t = {t[i]:.3f} s is {side} "
            f"{_fmt(bound, 'rad', 'deg')} by {_fmt(over[i, j], 'rad', 'deg')}; allowed "
            f"[{np.degrees(lim.q_min[j]):.1f}, {np.degrees(lim.q_max[j]):.1f}] deg"
        )
    vlim = lim.v_max * (1.0 + rel_tol)
    speeds = [("speed", np.abs(qd), t)]
    if t.size > 1:
        speeds.append(("speed between samples", np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None], t[:-1]))
    for what, s, ts in speeds:
        over = s - vlim
        if np.any(over > 0):
            i, j = np.unravel_index(int(np.argmax(over / lim.v_max)), over.shape)
            raise TrajectoryError(
                f"joint '{names[j]}' {what} {_fmt(s[i, j], 'rad/s', 'deg/s')} at t = {ts[i]:.3f} s exceeds the "
                f"limit {_fmt(lim.v_max[j], 'rad/s', 'deg/s')} by {100 * (s[i, j] / lim.v_max[j] - 1):.1f} %"
            )
    if lim.a_max is not None and traj.qdd is not None:
        amax = np.asarray(lim.a_max, float)
        over = np.abs(traj.qdd) - amax * (1.0 + rel_tol)
        if np.any(over > 0):
            i, j = np.unravel_index(int(np.argmax(over / amax)), over.shape)
            raise TrajectoryError(
                f"joint '{names[j]}' acceleration {_fmt(abs(traj.qdd[i, j]), 'rad/s^2', 'deg/s^2')} at "
                f"t = {t[i]:.3f} s exceeds the limit {_fmt(amax[j], 'rad/s^2', 'deg/s^2')} by "
                f"{100 * (abs(traj.qdd[i, j]) / amax[j] - 1):.1f} %"
            )
