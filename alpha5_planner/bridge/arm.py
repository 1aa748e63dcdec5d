"""The arm the host talks to: read the measured joints, send setpoints, stop.

:class:`Arm` is the one notion of it, shared by ``alpha5 react`` (:mod:`alpha5_planner.reactive`)
and the replay streaming (:func:`~.streamer.stream`). Its implementations:

- :class:`SimulatedArm`: the emulator's arm dynamics (:class:`~.emulator.ArmModel`) in-process on a
  clock passed in (simulated runs, deterministic);
- :class:`BridgeArm`: the serial bridge over a :class:`~.transport.Transport`, which is the emulator on a
  pty (``alpha5 emulate``, ``--emulator``) or the real arm on its port alike.
"""

from __future__ import annotations

import collections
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
    unbelieved answer, and once the arm has left ``feedback_timeout`` [s] of requests without a
    believed answer (counted from the first unanswered request: the host's own pauses between
    requests are not the arm's silence) raises :class:`FeedbackLostError`. ``stop()`` is the bridge's hold and standby (:attr:`guard`, a
    :class:`~.safety.SafetyGuard`, also usable as a context manager around a run).
    """

    def __init__(self, transport, *, device_ids: Sequence[int] = P.DEVICE_IDS, reply_timeout: float | None = None,
                 feedback_timeout: float = 0.3, guard=None, max_reply_age: float | None = 0.08,
                 max_implausible: int = 5, period: float | None = None) -> None:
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
        self._unanswered_since: float | None = None  # when the first request since the last believed answer went out
        #: the slowest answer to a lone request at connect [s]
        self.reply_age = self._measure_reply_age() if max_reply_age is not None else math.nan
        if getattr(transport, "half_duplex", False) and math.isfinite(self.reply_age):
            # one request at a time: each answer is awaited before the next request goes out (an
            # earlier answer still coming would be taken for the next one's, stale), the first
            # behind the tick's setpoints on the line, at the line speed measured at connect
            from .arm_info import exchange_line_time

            slowdown = max(1.0, self.reply_age / exchange_line_time(1))
            self.reply_timeout = max(self.reply_timeout,
                                     2.0 * self.reply_age + exchange_line_time(0, len(self.device_ids)) * slowdown)
        self.missed = 0
        self.implausible = 0
        #: answers older than :attr:`stale_age` (counted in :attr:`implausible` too), and unanswered
        #: requests given up as lost after :attr:`expire` [s]
        self.stale = 0
        self.lost = 0
        #: the age of the last believed reading and the oldest one seen [s] (nan before a tick)
        self.last_age = math.nan
        self.worst_age = math.nan
        self.stale_age, self.expire = self._stale_bound(period)
        self._outstanding = {d: collections.deque() for d in self.device_ids}
        self._given_up: dict[int, float | None] = {d: None for d in self.device_ids}
        self.period = period
        #: exchanges whose ages were not judged because the host itself was away
        self.host_away = 0
        self._last_done = time.monotonic()
        self._seen = {d: self.transport.arrivals(d, PacketID.POSITION)[0] if self.stale_age is not None else 0
                      for d in self.device_ids}
        self._implausible_run = 0
        self.last_problem = ""
        self.fresh = True
        self.quiet: tuple[int, ...] = ()

    def _stale_bound(self, period):
        """The per-tick staleness bound and the time after which an unanswered request is lost [s].

        An answer to this tick's request is never stale. One attributed to an earlier tick's
        request (:meth:`_ages`) is stale when older than a period plus the tick's line time: an
        answer lost on the line shifts the attribution by one request, one period (not stale);
        a reply latency beyond the bound makes every answer stale. The tick's line time is the bytes of one exchange (the
        setpoints, the requests, the answers: :func:`~.arm_info.exchange_line_time`) at the line
        speed measured at connect (the slowest lone request's answer over that request's and
        answer's bytes, at least the arm's 115200 baud). A request unanswered after twice the bound
        plus a period is given up as lost (an answer to it would have been stale anyway).
        None without a ``period`` or without the connect measurement (per-tick staleness off).
        """
        if period is None or not math.isfinite(self.reply_age) or not hasattr(self.transport, "arrivals"):
            return None, None
        from .arm_info import exchange_line_time

        n = len(self.device_ids)
        slowdown = max(1.0, self.reply_age / exchange_line_time(1))
        bound = period + exchange_line_time(n, n) * slowdown
        return bound, 2.0 * bound + period

    def _ages(self, sent: float, arrived) -> tuple[np.ndarray, np.ndarray]:
        """Each device's answer in this exchange: its age [s] and whether it answers an earlier
        tick's request. Requests are answered in order and the protocol has no sequence numbers, so
        an answer is attributed to the oldest request of that device still unanswered; its age is
        its arrival less that request's send time (an answer to this exchange's own request is as
        old as the exchange, however long a slow bus or a busy host make it)."""
        ages = np.zeros(len(self.device_ids))
        earlier = np.zeros(len(self.device_ids), dtype=bool)
        oldest = 0.0  # the oldest answer to an earlier tick's request that came since the last exchange
        for i, d in enumerate(self.device_ids):
            pending = self._outstanding[d]
            pending.append(sent)
            count, times = self.transport.arrivals(d, PacketID.POSITION, since=self._seen[d])
            self._seen[d] = count
            for a in times:
                while pending and a - pending[0] > self.expire:
                    self._given_up[d] = pending.popleft()
                    self.lost += 1
                if not pending or pending[0] > a:  # no request of this device out when it came
                    if self._given_up[d] is not None:  # the answer to a request given up as lost: older still
                        oldest = max(oldest, a - self._given_up[d])
                    continue  # else nobody asked: a heartbeat
                asked = pending.popleft()
                if asked < sent:
                    oldest = max(oldest, a - asked)
                if a == arrived[i]:
                    ages[i], earlier[i] = a - asked, asked < sent
        return ages, earlier, oldest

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
        ages = self._ages(sent, arrived) if self.stale_age is not None else None  # every request counts, answered or not
        done = time.monotonic()
        # a host that was away (between exchanges, or during this one) stamps what came meanwhile
        # late: its ages are not the line's, and are not judged this tick
        away = (sent - self._last_done > 2.0 * self.period + self.reply_timeout if self.period else False) or \
            done - sent > 2.0 * self.reply_timeout + (self.period or 0.0)
        self._last_done = done
        if away:
            self.host_away += 1
            ages = None
        if any(g is None for g in got):
            self.missed += 1
            self.quiet = tuple(d for d, g in zip(self.device_ids, got) if g is None)
            self.fresh = False
            self._note_unanswered(sent)
            return None, math.nan
        self.quiet = ()
        q = np.array([g.floats()[0] for g in got])
        when = float(np.max(arrived))
        if ages is not None:
            age = float(ages[0].max())
            self.worst_age = age if math.isnan(self.worst_age) else max(self.worst_age, age)
            if np.any(ages[1] & (ages[0] > self.stale_age)):  # the reading used answers an earlier tick's request
                old = float(ages[0][ages[1]].max())
                self.stale += 1
                return self._unbelieved(f"stale: the answer is {1000 * old:.0f} ms old, it answers an earlier "
                                        f"tick's request (at most {1000 * self.stale_age:.0f} ms: a period plus "
                                        "the tick's line time)", sent)
            self.last_age = age
        # the last believed reading was measured no earlier than its request went out, this one no
        # later than it arrived: the joints moved for at most that long (a stalled host, whose
        # stamps come late, never makes a real motion look too fast)
        ok, why = plausible_reply(q, q_prev=self.last, dt=when - self._last_sent)
        if not ok:
            return self._unbelieved(why, sent)
        self._implausible_run = 0
        self.fresh = True
        self.last = q
        self._last_time = when
        self._last_sent = sent
        self._unanswered_since = None
        return self.last.copy(), float(np.mean(arrived))

    def _note_unanswered(self, sent: float) -> None:
        """The first request since the last believed answer that got none (or none believable):
        the arm has been silent at least since it was sent. The time before it, when the host did
        not ask (a long tick, a pause of the process), is not the arm's silence."""
        if self._unanswered_since is None:
            self._unanswered_since = sent

    def _unbelieved(self, why: str, sent: float | None = None):
        from ..exceptions import ImplausibleFeedbackError

        if sent is not None:
            self._note_unanswered(sent)
        self.implausible += 1
        self._implausible_run += 1
        self.last_problem = why
        self.fresh = False
        if self._implausible_run >= self.max_implausible:
            raise ImplausibleFeedbackError(
                f"{self._implausible_run} implausible position answers in a row ({self.implausible} in all): {why}")
        return None, math.nan

    def read(self) -> np.ndarray:
        if self.exchange()[0] is None:
            # silent since the first unanswered request (not since the last answer: a host that did
            # not ask for a while, a long controller tick, say, is not an arm that went quiet)
            since = self._unanswered_since if self._unanswered_since is not None else self._last_time
            silent = time.monotonic() - since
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
