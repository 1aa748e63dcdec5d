"""The thesis's way of driving the arm (its sections 3.1, 4.5 and 5.5), over the serial protocol.

The thesis sent each planned set point as a POSITION reference to the arm's own controllers and
switched to the next one once the arm was "sufficiently close" to the current one (the threshold
is not given). :func:`threshold_drive` does exactly that on any :class:`~.bridge.transport.Transport`
(the emulator over a pseudo-terminal, or the arm): every tick it sends the current reference and
asks for the positions in the same burst; when the measured joints are within ``threshold`` (norm
over the four joints, like the thesis's success test) of the reference, the reference moves on
past every set point already within the threshold. The run ends when the last set point is within
the threshold (where the thesis's recording ended), optionally after holding it for ``hold`` s.

:func:`joint_reference_test` is the thesis's section 3.1 test: from ``pi/2`` on every joint, one
joint at a time is sent to ``pi`` and the next reference is pushed once the arm has reached it.

:func:`stop_and_go` counts the stop-and-go cycles of a measured motion (the thesis's jagged motion,
figure 5.51): the times the measured joint speed falls below ``low`` times its typical moving
speed and rises above ``high`` times it again (hysteresis), not counting the final stop.

:class:`JointProbe` samples an emulator's joints directly (its state, not over the line) at a
fixed rate in a thread, so that stops shorter than the driver's own sampling period are seen:
with the emulator's motor-like position loop (``bridge.emulator.MotorController``) the arm can
reach each reference and stand still before the driver's next tick, which the driver's own
samples, one a tick, never show.

This is not the project's way: :func:`alpha5_planner.bridge.streamer.stream` streams a timed
trajectory at a fixed rate with velocity feed-forward. It is here to reproduce the thesis.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .. import params as P
from ..bridge.protocol import PacketID, position_packet
from ..exceptions import BridgeError, FeedbackLostError


@dataclass(frozen=True)
class DriveResult:
    """A recorded run: sample times [s], measured joints and the reference in force [rad], and the index
    of the set point in force, per sample; ``reached_end`` whether the last set point came within
    the threshold; ``t_end`` when it did [s] (NaN if never); ``error_at_end`` the measured joints
    minus the last set point then [rad]; ``final_error`` the same at the last sample (after ``hold``)."""

    t: np.ndarray
    q_meas: np.ndarray
    q_ref: np.ndarray
    index: np.ndarray
    reached_end: bool
    t_end: float
    error_at_end: np.ndarray
    final_error: np.ndarray
    ticks: int
    missed: int


def _positions(answers) -> np.ndarray | None:
    got = [a.get(PacketID.POSITION) for a in answers]
    if any(g is None for g in got):
        return None
    return np.array([g.floats()[0] for g in got], dtype=float)


def threshold_drive(
    transport,
    path,
    threshold: float,
    *,
    rate_hz: float = 50.0,
    timeout: float = 120.0,
    hold: float = 0.0,
    feedback_timeout: float = 0.5,
    device_ids=P.DEVICE_IDS,
) -> DriveResult:
    """Drive the arm through ``path`` [rad], switching references at ``threshold`` [rad]; see the module.

    Raises BridgeError for a path outside the joint travel (nothing is sent), FeedbackLostError
    when no complete answer comes for ``feedback_timeout`` s (the arm is then told to hold where it
    is measured). ``timeout`` [s] bounds the whole run.
    """
    path = np.atleast_2d(np.asarray(path, dtype=float))
    if path.ndim != 2 or path.shape[1] != P.NQ or len(path) == 0 or not np.all(np.isfinite(path)):
        raise BridgeError(f"the path must be N x {P.NQ} finite joint angles [rad], got shape {path.shape}")
    if np.any(path < P.Q_MIN - 1e-9) or np.any(path > P.Q_MAX + 1e-9):
        raise BridgeError("the path leaves the joint travel; the arm would ignore those references (nothing sent)")
    if not (threshold > 0 and math.isfinite(threshold)):
        raise BridgeError(f"threshold must be a positive number of radians, got {threshold!r}")
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise BridgeError(f"rate_hz must be a positive number of Hz, got {rate_hz!r}")
    period = 1.0 / rate_hz
    queries = [(d, (PacketID.POSITION,)) for d in device_ids]
    ts, qs, refs, idx = [], [], [], []
    k = 0
    ticks = missed = 0
    reached, t_end, err_end = False, float("nan"), np.full(P.NQ, np.nan)
    t0 = time.monotonic()
    last_fb = t0
    meas = None
    n = 0
    while True:
        deadline = t0 + n * period
        now = time.monotonic()
        if now < deadline:
            time.sleep(deadline - now)
        ref = path[k]
        answers = transport.request_many(queries, timeout=0.6 * period,
                                         extra=[position_packet(d, float(x)) for d, x in zip(device_ids, ref)])
        ticks += 1
        n += 1
        m = _positions(answers)
        te = time.monotonic() - t0
        if m is None:
            missed += 1
            if time.monotonic() - last_fb > feedback_timeout:
                if meas is not None:  # hold where it was last measured
                    transport.send(*[position_packet(d, float(x)) for d, x in zip(device_ids, meas)])
                raise FeedbackLostError(f"no position feedback for {time.monotonic() - last_fb:.2f} s during the threshold drive")
        else:
            meas = m
            last_fb = time.monotonic()
            ts.append(te)
            qs.append(m)
            refs.append(ref.copy())
            idx.append(k)
            while k < len(path) - 1 and np.linalg.norm(m - path[k]) < threshold:
                k += 1
            if not reached and k == len(path) - 1 and np.linalg.norm(m - path[k]) < threshold:
                reached, t_end, err_end = True, te, m - path[-1]
            if reached and te >= t_end + hold:
                break
        if te > timeout:
            break
    final = (qs[-1] - path[-1]) if qs else np.full(P.NQ, np.nan)
    return DriveResult(np.array(ts), np.array(qs), np.array(refs), np.array(idx), reached, t_end, err_end, final,
                       ticks, missed)


def joint_reference_test(transport, *, tolerance: float = math.radians(0.5), rate_hz: float = 50.0,
                         timeout: float = 60.0, device_ids=P.DEVICE_IDS) -> DriveResult:
    """The thesis's section 3.1 test: from pi/2 on every joint, each joint in turn to pi.

    The arm must be at pi/2 on every joint first (the thesis's q_s; the jaws are left alone). The
    references are the five configurations (pi/2, ...) -> (pi, pi/2, ...) -> ... -> (pi, pi, pi, pi),
    each pushed when the arm is within ``tolerance`` [rad] (norm) of the previous one.
    """
    refs = [np.full(P.NQ, math.pi / 2)]
    for j in range(P.NQ):
        q = refs[-1].copy()
        q[j] = math.pi
        refs.append(q)
    return threshold_drive(transport, np.array(refs), tolerance, rate_hz=rate_hz, timeout=timeout, hold=0.5,
                           device_ids=device_ids)


class JointProbe:
    """Samples ``emulator.joint_positions()`` every ``1 / rate_hz`` s in a thread, as a context manager.

    ``t`` [s] (``time.monotonic()`` minus ``t0``, default the probe's start) and ``q`` [rad], N x 4.
    """

    def __init__(self, emulator, rate_hz: float = 200.0, t0: float | None = None) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise BridgeError(f"the probe's rate_hz must be a positive number of Hz, got {rate_hz!r}")
        import threading

        self._emu, self._period = emulator, 1.0 / rate_hz
        self.t0 = time.monotonic() if t0 is None else t0
        self._ts: list[float] = []
        self._qs: list[np.ndarray] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="joint-probe", daemon=True)

    def _run(self) -> None:
        n = 0
        start = time.monotonic()
        while not self._stop.is_set():
            q = self._emu.joint_positions()
            self._ts.append(time.monotonic() - self.t0)
            self._qs.append(q)
            n += 1
            self._stop.wait(max(0.0, start + n * self._period - time.monotonic()))

    def __enter__(self) -> JointProbe:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    @property
    def t(self) -> np.ndarray:
        return np.array(self._ts)

    @property
    def q(self) -> np.ndarray:
        return np.array(self._qs).reshape(-1, P.NQ)


def joint_speed(t, q) -> tuple[np.ndarray, np.ndarray]:
    """Times (midpoints) and the norm of the measured joint velocity [rad/s] between samples."""
    t, q = np.asarray(t, dtype=float), np.asarray(q, dtype=float)
    if len(t) < 2:
        return np.zeros(0), np.zeros(0)
    dt = np.maximum(np.diff(t), 1e-6)
    return (t[1:] + t[:-1]) / 2, np.linalg.norm(np.diff(q, axis=0), axis=1) / dt


def stop_and_go(t, q, *, low: float = 0.3, high: float = 0.6, stopped: float | None = None) -> int:
    """Stop-and-go cycles: the speed falls below ``low`` x its moving median and rises above ``high`` x again.

    With ``stopped`` [rad/s] a stop is the speed falling below that instead (an arm standing
    still, not a deep ripple of a moving one)."""
    _, v = joint_speed(t, q)
    if len(v) < 3:
        return 0
    # smooth over 3 samples: a single late answer is not a stop
    v = np.convolve(v, np.ones(3) / 3, mode="same")
    moving = v[v > 0.05 * v.max()] if v.max() > 0 else v
    if len(moving) == 0:
        return 0
    ref = float(np.median(moving))
    floor = low * ref if stopped is None else float(stopped)
    count, state = 0, "moving" if v[0] > high * ref else "start"
    for x in v:
        if state in ("start",) and x > high * ref:
            state = "moving"
        elif state == "moving" and x < floor:
            state = "stopped"
        elif state == "stopped" and x > high * ref:
            state = "moving"
            count += 1
    return count
