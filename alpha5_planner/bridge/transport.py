"""The byte link to the arm: pyserial's ``serial_for_url``, a reader thread, request/response.

``Transport(url)`` opens ``/dev/ttyUSB0``, a pseudo-terminal path, ``socket://host:port`` or
``loop://`` alike at 115200 baud, 8N1, no flow control. A reader thread feeds a
:class:`~alpha5_planner.bridge.protocol.PacketReader` and hands each packet to the requests
waiting for it (and keeps the latest packet of every kind from every device). Writes go through
one lock, so a set of packets leaves as one uninterrupted burst.

Half duplex (RS-485): one request on the bus at a time (each waits for its answer before the next
goes out), no broadcast requests (answers from several devices would collide), and the echo of
our own frames that many RS-485 adapters return is discarded.

Everything pyserial raises is re-raised as :class:`~alpha5_planner.exceptions.BridgeError`.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ..exceptions import BridgeError, BridgeTimeoutError, PacketError
from .protocol import BROADCAST, Packet, PacketReader, ReaderStats, request_packet

BAUDRATE = 115200  # [bit/s]
#: How long an echo of our own frame is expected, in half-duplex mode [s].
ECHO_WINDOW = 0.2


@dataclass(frozen=True)
class TransportStats:
    """Counts since the transport opened."""

    sent_packets: int
    received: ReaderStats
    echoes_dropped: int
    timeouts: int  # request attempts that timed out
    retries: int


class _Waiter:
    __slots__ = ("device_id", "needed", "got", "event", "done_at")

    def __init__(self, device_id: int, packet_ids: Iterable[int]) -> None:
        self.device_id = device_id
        self.needed = set(int(p) for p in packet_ids)
        self.got: dict[int, Packet] = {}
        self.event = threading.Event()
        self.done_at = math.nan  # time.monotonic() when the last answer arrived


class Transport:
    """A Reach serial link with a reader thread. Use as a context manager, or call :meth:`close`.

    Args:
        url: anything ``serial.serial_for_url`` opens: a device path, ``socket://host:port``, ``loop://``.
        baudrate: [bit/s], 115200 for the Alpha 5.
        timeout: default time to wait for an answer to a request [s].
        retries: default number of extra attempts after a request times out.
        half_duplex: RS-485 bus (see the module docstring).
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = BAUDRATE,
        timeout: float = 0.05,  # [s]
        retries: int = 2,
        half_duplex: bool = False,
    ) -> None:
        if timeout <= 0:
            raise BridgeError(f"request timeout must be positive seconds, got {timeout!r}")
        if retries < 0:
            raise BridgeError(f"retries must be 0 or more, got {retries!r}")
        try:
            import serial
        except ImportError as e:  # pragma: no cover - pyserial is a dependency
            raise BridgeError("the serial bridge needs pyserial: pip install 'pyserial>=3.5'") from e
        self.url = url
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.half_duplex = bool(half_duplex)
        try:
            self._serial = serial.serial_for_url(
                url,
                baudrate=baudrate,
                bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE,
                xonxoff=False,
                rtscts=False,
                timeout=0.02,  # the reader thread's poll period [s]
                write_timeout=1.0,
            )
        except (serial.SerialException, ValueError, OSError) as e:
            raise BridgeError(f"cannot open serial port {url!r}: {e}") from e
        self._serial_exc = serial.SerialException
        self._reader = PacketReader()
        self._write_lock = threading.Lock()
        self._bus_lock = threading.Lock()  # half duplex: one transaction at a time
        self._lock = threading.Lock()  # waiters, latest, echo queue, counters
        self._waiters: list[_Waiter] = []
        self._latest: dict[tuple[int, int], tuple[float, Packet]] = {}
        self._echo: collections.deque[tuple[float, Packet]] = collections.deque()
        self._sent = 0
        self._echoes_dropped = 0
        self._timeouts = 0
        self._retries = 0
        self._failure: BaseException | None = None
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._read_loop, name=f"alpha5-reader {url}", daemon=True)
        self._thread.start()

    # --- life cycle ---------------------------------------------------------------------------

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return not self._closing.is_set() and self._failure is None

    def close(self) -> None:
        """Stop the reader thread and close the port (idempotent)."""
        if self._closing.is_set():
            return
        self._closing.set()
        self._thread.join(timeout=1.0)
        try:
            self._serial.close()
        except Exception:  # closing a vanished device may fail; it is closed either way
            pass

    @property
    def stats(self) -> TransportStats:
        with self._lock:
            return TransportStats(self._sent, self._reader.stats, self._echoes_dropped, self._timeouts, self._retries)

    # --- reading ------------------------------------------------------------------------------

    def _read_loop(self) -> None:
        ser = self._serial
        while not self._closing.is_set():
            try:
                chunk = ser.read(ser.in_waiting or 1)
            except Exception as e:  # the device went away, or the port was closed under us
                if not self._closing.is_set():
                    self._failure = e
                self._wake_all()
                return
            if not chunk:
                continue
            now = time.monotonic()
            with self._lock:
                packets = self._reader.feed(chunk)
                for p in packets:
                    self._dispatch(p, now)

    def _dispatch(self, p: Packet, now: float) -> None:  # with self._lock held
        if self.half_duplex:
            while self._echo and now - self._echo[0][0] > ECHO_WINDOW:
                self._echo.popleft()
            if self._echo and self._echo[0][1] == p:
                self._echo.popleft()
                self._echoes_dropped += 1
                return
        self._latest[(p.device_id, p.packet_id)] = (now, p)
        for w in self._waiters:
            if w.device_id == p.device_id and p.packet_id in w.needed:
                w.got[p.packet_id] = p
                w.needed.discard(p.packet_id)
                if not w.needed:
                    w.done_at = now
                    w.event.set()

    def _wake_all(self) -> None:
        with self._lock:
            for w in self._waiters:
                w.event.set()

    def latest(self, device_id: int, packet_id: int) -> tuple[float, Packet] | None:
        """The last packet of this kind from this device and its arrival time (``time.monotonic``)."""
        with self._lock:
            return self._latest.get((device_id, int(packet_id)))

    def _check_alive(self) -> None:
        if self._failure is not None:
            raise BridgeError(f"serial port {self.url!r} failed: {self._failure}") from self._failure
        if self._closing.is_set():
            raise BridgeError(f"serial port {self.url!r} is closed")

    # --- writing ------------------------------------------------------------------------------

    def send(self, *packets: Packet) -> None:
        """Write the packets in one burst (tried even if reading failed: a stop may still get out)."""
        if self._closing.is_set():
            raise BridgeError(f"serial port {self.url!r} is closed")
        if not packets:
            return
        wire = b"".join(p.encode() for p in packets)
        now = time.monotonic()
        with self._write_lock:
            if self.half_duplex:
                with self._lock:
                    self._echo.extend((now, p) for p in packets)
            try:
                self._serial.write(wire)
                if self.half_duplex:
                    self._serial.flush()  # on the wire before the bus turns round
            except Exception as e:
                raise BridgeError(f"cannot write to serial port {self.url!r}: {e}") from e
        with self._lock:
            self._sent += len(packets)

    # --- request / response -------------------------------------------------------------------

    def request(
        self, device_id: int, *packet_ids: int, timeout: float | None = None, retries: int | None = None
    ) -> dict[int, Packet]:
        """Ask one device for packets; returns ``{packet_id: Packet}`` with every id asked for.

        Retries the missing ids after each ``timeout`` [s]; raises BridgeTimeoutError if some are
        still missing after ``retries`` extra attempts.
        """
        if device_id == BROADCAST:
            raise PacketError("request() asks one device; a broadcast REQUEST gets one answer per device, so ask each")
        if not packet_ids:
            raise PacketError("request() needs at least one packet id")
        timeout = self.timeout if timeout is None else timeout
        retries = self.retries if retries is None else retries
        got: dict[int, Packet] = {}
        missing = [int(p) for p in packet_ids]
        for attempt in range(retries + 1):
            if attempt:
                with self._lock:
                    self._retries += 1
            (answer,) = self.request_many([(device_id, missing)], timeout=timeout)
            got.update(answer)
            missing = [p for p in missing if p not in got]
            if not missing:
                return got
        names = ", ".join(f"0x{p:02X}" for p in missing)
        raise BridgeTimeoutError(
            f"device 0x{device_id:02X} did not answer packet id(s) {names} within {timeout:.3f} s "
            f"({retries + 1} attempts) on {self.url}"
        )

    def request_many(
        self,
        queries: Sequence[tuple[int, Sequence[int]]],
        *,
        timeout: float | None = None,
        extra: Sequence[Packet] = (),
        return_times: bool = False,
    ):
        """Ask several devices at once and wait up to ``timeout`` [s] for the answers; no retries.

        ``queries`` is ``[(device_id, packet_ids), ...]``; returns one ``{packet_id: Packet}``
        per query, possibly incomplete. ``extra`` packets (setpoints) are written in the same
        burst, before the requests. Full duplex: every request goes out in one burst and the
        answers are awaited together. Half duplex: the extras first, then one device at a time.
        With ``return_times``, returns ``(answers, times)``: for each query the
        ``time.monotonic()`` at which its last answer arrived (NaN if incomplete).
        """
        self._check_alive()
        timeout = self.timeout if timeout is None else timeout
        waiters = [_Waiter(d, ids) for d, ids in queries]
        requests = [request_packet(d, *ids) for d, ids in queries]
        with self._lock:
            self._waiters.extend(waiters)
        try:
            if self.half_duplex:
                with self._bus_lock:
                    if extra:
                        self.send(*extra)
                    for w, r in zip(waiters, requests):
                        self.send(r)
                        if not w.event.wait(timeout):
                            with self._lock:
                                self._timeouts += 1
                        self._check_alive()
            else:
                self.send(*extra, *requests)
                deadline = time.monotonic() + timeout
                for w in waiters:
                    if not w.event.wait(max(0.0, deadline - time.monotonic())):
                        with self._lock:
                            self._timeouts += 1
                self._check_alive()
        finally:
            with self._lock:
                for w in waiters:
                    self._waiters.remove(w)
        answers = [dict(w.got) for w in waiters]
        return (answers, [w.done_at for w in waiters]) if return_times else answers
