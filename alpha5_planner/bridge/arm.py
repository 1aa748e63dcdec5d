"""The arm the host talks to: read the measured joints, send setpoints, stop.

:class:`Arm` is the one notion of it, shared by ``alpha5 react`` (:mod:`alpha5_planner.reactive`)
and the replay streaming (:func:`~.streamer.stream`). Its implementations:

- :class:`SimulatedArm`: the emulator's arm dynamics (:class:`~.emulator.ArmModel`) in-process on a
  clock passed in (simulated runs, deterministic);
- :class:`BridgeArm`: the serial bridge over a :class:`~.transport.Transport`, which is the emulator on a
  pty (``alpha5 emulate``, ``--emulator``) or the real arm on its port alike.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from .. import params as P
from ..exceptions import FeedbackLostError
from .protocol import PacketID


@runtime_checkable
class Arm(Protocol):
    """An arm the host talks to (simulated, the emulator or the real one): joints in, setpoints out, stop.

    Packets are the Reach protocol's (:mod:`.protocol`): POSITION or VELOCITY setpoints per device.
    """

    def read(self) -> np.ndarray:
        """The measured joints now, ``(base, shoulder, elbow, wrist)`` [rad]."""
        ...

    def send(self, packets) -> None:
        """Send setpoint packets to the joints."""
        ...

    def exchange(self, packets=()) -> tuple[np.ndarray | None, float]:
        """Send setpoints and read the joints in the same burst.

        Returns ``(joints [rad] or None if the answer was incomplete, when they were measured [s],
        on the arm's clock; NaN with None)``.
        """
        ...

    def stop(self) -> None:
        """Hold still and go to standby (also after a fault; never raises for a dead link)."""
        ...


#: Time a read waits beyond its bytes' line time for the answers [s].
REPLY_MARGIN = 0.004


def read_positions(transport, device_ids=P.DEVICE_IDS, *, timeout: float = 0.1, retries: int = 3) -> np.ndarray:
    """The joints' positions now [rad], asking each device (with retries)."""
    out = []
    for d in device_ids:
        (x,) = transport.request(d, PacketID.POSITION, timeout=timeout, retries=retries)[PacketID.POSITION].floats()
        out.append(x)
    return np.array(out, dtype=float)


class SimulatedArm:
    """The emulator's arm dynamics (:class:`~alpha5_planner.bridge.emulator.ArmModel`) in-process.

    Same speed/acceleration limits, position loop and velocity mode as the emulator on a pty, with
    the clock passed in. ``read()`` returns the joints now [rad]; ``send(packets)`` applies packets.
    """

    def __init__(self, q0, clock, *, position_gain: float = 10.0) -> None:
        from .emulator import ArmModel, default_devices

        self.clock = clock
        self.model = ArmModel(default_devices(q0, position_gain=position_gain), position_gain=position_gain,
                              now=clock.now())

    def read(self) -> np.ndarray:
        self.model.advance(self.clock.now())
        return np.array([self.model.devices[d].position for d in P.DEVICE_IDS])

    def send(self, packets) -> None:
        now = self.clock.now()
        for p in packets:
            self.model.handle(p, now)

    def stop(self) -> None:
        from .protocol import Mode, mode_packet, velocity_packet

        self.send([velocity_packet(d, 0.0) for d in P.DEVICE_IDS])
        self.send([mode_packet(d, Mode.STANDBY) for d in P.DEVICE_IDS])

    def exchange(self, packets=()) -> tuple[np.ndarray, float]:
        self.send(packets)
        return self.read(), self.clock.now()


class BridgeArm:
    """The arm (or the emulator) through the serial bridge's :class:`~alpha5_planner.bridge.transport.Transport`.

    On construction asks every joint for its POSITION (with retries; :attr:`last`). ``exchange()``
    writes the setpoints and asks every joint for its POSITION in one burst, waiting up to
    ``reply_timeout`` [s]; an incomplete answer counts in :attr:`missed` and names the silent
    devices in :attr:`quiet`. At connect the reply time is measured (:meth:`_measure_reply_age`):
    an arm that answers later than ``max_reply_age`` [s] is refused, as its streamed positions
    would be stale (None: not measured). A complete answer is believed only if it is plausible
    (:func:`~.schedule.plausible_reply`: finite, inside the travel, consistent with
    the last believed reading and the rated speed). An implausible answer is returned as None, counted in :attr:`implausible` (the
    reason in :attr:`last_problem`), and ``max_implausible`` of them in a row raise
    :class:`ImplausibleFeedbackError`. :attr:`fresh` tells whether the last exchange was believed.
    ``read()`` is an exchange without setpoints that reuses the last positions on an incomplete or
    unbelieved answer, and after ``feedback_timeout`` [s] without a believed one raises
    :class:`FeedbackLostError`. ``stop()`` is the bridge's hold and standby (:attr:`guard`, a
    :class:`~.safety.SafetyGuard`, also usable as a context manager around a run).
    """

    def __init__(self, transport, *, device_ids: Sequence[int] = P.DEVICE_IDS, reply_timeout: float | None = None,
                 feedback_timeout: float = 0.3, guard=None, max_reply_age: float | None = 0.08,
                 max_implausible: int = 5) -> None:
        from ..exceptions import ImplausibleFeedbackError
        from .schedule import plausible_reply
        from .safety import SafetyGuard

        self.transport = transport
        self.device_ids = tuple(device_ids)
        self.guard = guard or SafetyGuard(transport, self.device_ids)
        if reply_timeout is None:
            # the bytes of a read take their time at 115200 baud (4 REQUESTs out, 4 answers back:
            # 5.9 ms); a fixed 6 ms left no room for jitter and missed most answers on the line
            from .arm_info import exchange_line_time

            reply_timeout = exchange_line_time(len(self.device_ids)) + REPLY_MARGIN
        self.reply_timeout = reply_timeout
        self.feedback_timeout = feedback_timeout
        self.max_reply_age = max_reply_age
        self.max_implausible = max_implausible
        self._queries = [(d, (PacketID.POSITION,)) for d in self.device_ids]
        self.last = read_positions(transport, self.device_ids)
        ok, why = plausible_reply(self.last)
        if not ok:
            raise ImplausibleFeedbackError(f"the arm's first position reading is implausible: {why}; nothing was sent")
        self._last_time = time.monotonic()
        self._last_sent = self._last_time - 1.0  # the start-up reads: retried, up to a second ago
        #: the slowest answer to a lone request at connect [s]
        self.reply_age = self._measure_reply_age() if max_reply_age is not None else math.nan
        self.missed = 0
        self.implausible = 0
        self._implausible_run = 0
        self.last_problem = ""
        self.fresh = True
        self.quiet: tuple[int, ...] = ()

    def _measure_reply_age(self, probes: int = 3, quiet: float = 0.25) -> float:
        """Time a device takes to answer a lone request [s]; raise if over ``max_reply_age``.

        The Reach protocol has no sequence numbers: a late answer passes for the answer to a later
        request, and the positions streamed would be that old. So the reply time is measured where
        no earlier request can still be answered: after the line has been quiet for ``quiet``
        seconds, one request at a time, each awaited up to a second.
        """
        from ..exceptions import ImplausibleFeedbackError

        def last_arrival():
            times = [lt[0] for d in self.device_ids if (lt := self.transport.latest(d, PacketID.POSITION))]
            return max(times, default=-math.inf)

        deadline = time.monotonic() + 2.0
        while time.monotonic() - last_arrival() < quiet and time.monotonic() < deadline:
            time.sleep(0.02)  # late answers of the start-up reads still coming
        worst = 0.0
        for k in range(probes):
            d = self.device_ids[k % len(self.device_ids)]
            sent = time.monotonic()
            (answer,), (arrived,) = self.transport.request_many([(d, (PacketID.POSITION,))], timeout=1.0,
                                                                 return_times=True)
            if PacketID.POSITION not in answer:
                raise FeedbackLostError(f"device 0x{d:02X} did not answer a position request within 1 s")
            worst = max(worst, arrived - sent)
        if worst > self.max_reply_age:
            raise ImplausibleFeedbackError(
                f"the arm answers a position request after {1000 * worst:.0f} ms (at most "
                f"{1000 * self.max_reply_age:.0f} ms): streamed positions would be that old (stale); nothing was sent")
        return worst

    def exchange(self, packets=()) -> tuple[np.ndarray | None, float]:
        from ..exceptions import ImplausibleFeedbackError
        from .schedule import plausible_reply

        sent = time.monotonic()
        answers, arrived = self.transport.request_many(self._queries, timeout=self.reply_timeout,
                                                       extra=list(packets), return_times=True)
        got = [a.get(PacketID.POSITION) for a in answers]
        if any(g is None for g in got):
            self.missed += 1
            self.quiet = tuple(d for d, g in zip(self.device_ids, got) if g is None)
            self.fresh = False
            return None, math.nan
        self.quiet = ()
        q = np.array([g.floats()[0] for g in got])
        when = float(np.max(arrived))
        # the last believed reading was measured no earlier than its request went out, this one no
        # later than it arrived: the joints moved for at most that long (a stalled host, whose
        # stamps come late, never makes a real motion look too fast)
        ok, why = plausible_reply(q, q_prev=self.last, dt=when - self._last_sent)
        if not ok:
            self.implausible += 1
            self._implausible_run += 1
            self.last_problem = why
            self.fresh = False
            if self._implausible_run >= self.max_implausible:
                raise ImplausibleFeedbackError(
                    f"{self._implausible_run} implausible position answers in a row ({self.implausible} in all): {why}")
            return None, math.nan
        self._implausible_run = 0
        self.fresh = True
        self.last = q
        self._last_time = when
        self._last_sent = sent
        return self.last.copy(), float(np.mean(arrived))

    def read(self) -> np.ndarray:
        if self.exchange()[0] is None:
            silent = time.monotonic() - self._last_time
            if silent > self.feedback_timeout:
                quiet = [f"0x{d:02X}" for d in self.quiet]
                why = f"; last implausible answer: {self.last_problem}" if self.last_problem else ""
                raise FeedbackLostError(f"no position feedback{' from device(s) ' + ', '.join(quiet) if quiet else ''} "
                                        f"for {silent:.2f} s (none plausible; timeout {self.feedback_timeout:.2f} s){why}")
        return self.last.copy()

    def send(self, packets) -> None:
        self.transport.send(*packets)

    def stop(self) -> None:
        self.guard.stop()
