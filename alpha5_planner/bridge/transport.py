"""The byte link to the arm: pyserial's ``serial_for_url``, a reader thread, request/response.

``Transport(url)`` opens ``/dev/ttyUSB0``, a pseudo-terminal path, ``socket://host:port`` or
``loop://`` alike at 115200 baud, 8N1, no flow control; ``udp://host:port`` is the arm's Ethernet
link (UDP datagrams carrying the same COBS frames, as the maker's examples use beside serial). A reader thread feeds a
:class:`~alpha5_planner.bridge.protocol.PacketReader` and hands each packet to the requests
waiting for it (and keeps the latest packet of every kind from every device). Writes go through
one lock, so a set of packets leaves as one uninterrupted burst.

Half duplex (RS-485): one request on the bus at a time (each waits for its answer before the next
goes out), no broadcast requests (answers from several devices would collide), and the echo of
our own frames that many RS-485 adapters return is discarded.

Only plausible feedback is believed: a POSITION or VELOCITY packet from a joint is delivered only
if it is exactly one finite float32 and, for POSITION, inside the joint's travel plus a tolerance
(VELOCITY: within twice the rated speed). A corrupted frame can pass the CRC-8 (about 1 in 256),
so anything else is dropped and counted (:attr:`TransportStats.implausible`). A rotary joint at its
0 stop may report an angle just below 2 pi (the Lite V1.11.2 document gives angles as 0..2 pi):
such a reading, above the travel and within ``WRAP_WINDOW`` of 2 pi, is taken as the small
negative angle it is (counted in ``wrapped``), not as a joint 350 degrees away.

HARDWARE_STATUS packets (0x68, sent unasked by a device at 1 Hz while an error flag is set) are
decoded as they arrive; with ``stop_on_fault`` (default) every later request raises
:class:`~alpha5_planner.exceptions.HardwareFaultError` naming the device and the flags, so a
streaming run stops (its SafetyGuard holds and standbys the arm). Packets nobody asked for
(heartbeats left on by an earlier tool, status packets) are counted per device and id
(:meth:`Transport.unsolicited_rates`).

Everything pyserial raises is re-raised as :class:`~alpha5_planner.exceptions.BridgeError`.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import struct

from .. import params as P
from ..exceptions import BridgeError, BridgeTimeoutError, HardwareFaultError, PacketError
from .protocol import BROADCAST, Packet, PacketID, PacketReader, ReaderStats, hardware_status_flags, request_packet

BAUDRATE = 115200  # [bit/s]
#: How long an echo of our own frame is expected, in half-duplex mode [s].
ECHO_WINDOW = 0.2
#: A POSITION reply may lie this far outside the joint's travel and still be believed [rad] (jaws: mm).
TRAVEL_TOLERANCE = math.radians(5.0)
JAW_TOLERANCE = 2.0  # [mm]
#: A rotary reading within this of 2 pi, above the travel, is the joint just below its 0 stop [rad].
WRAP_WINDOW = math.radians(10.0)


def default_travel() -> dict[int, tuple[float, float, float, float]]:
    """``{device: (min, max, tolerance, max |velocity|)}`` from the model (radians; jaws mm)."""
    out = {d: (float(P.Q_MIN[j]), float(P.Q_MAX[j]), TRAVEL_TOLERANCE, 2.0 * float(P.V_MAX[j]))
           for j, d in enumerate(P.DEVICE_IDS)}
    out[P.JAW_DEVICE_ID] = (P.JAW_MIN / P.MM, P.JAW_MAX / P.MM, JAW_TOLERANCE, 2.0 * P.JAW_V_MAX / P.MM)
    return out


@dataclass(frozen=True)
class HardwareFault:
    """A HARDWARE_STATUS with flags set, as received (time is ``time.monotonic`` [s])."""

    device_id: int
    flags: tuple[str, ...]
    time: float

    def describe(self) -> str:
        names = {P.JAW_DEVICE_ID: "jaws", **dict(zip(P.DEVICE_IDS, P.JOINT_NAMES))}
        return f"device 0x{self.device_id:02X} ({names.get(self.device_id, '?')}) reports {', '.join(self.flags)}"


@dataclass(frozen=True)
class TransportStats:
    """Counts since the transport opened."""

    sent_packets: int
    received: ReaderStats
    echoes_dropped: int
    timeouts: int  # request attempts that timed out
    retries: int
    implausible: int = 0  # POSITION / VELOCITY packets dropped as implausible
    wrapped: int = 0  # rotary readings near 2 pi taken as just below 0
    unsolicited: int = 0  # packets no request was waiting for (heartbeats, status)
    implausible_reasons: tuple[tuple[str, int], ...] = ()


class _Waiter:
    __slots__ = ("device_id", "needed", "got", "event", "done_at")

    def __init__(self, device_id: int, packet_ids: Iterable[int]) -> None:
        self.device_id = device_id
        self.needed = set(int(p) for p in packet_ids)
        self.got: dict[int, Packet] = {}
        self.event = threading.Event()
        self.done_at = math.nan  # time.monotonic() when the last answer arrived


class _UdpPort:
    """``udp://HOST:PORT``: the arm's Ethernet link (the maker's examples talk UDP to the arm beside
    serial), with pyserial's read / write / in_waiting / flush / close. The framing is the same:
    COBS-encoded packets each ending in 0x00; every write goes out as one datagram."""

    def __init__(self, url: str, timeout: float) -> None:
        import socket

        rest = url[len("udp://"):]
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise BridgeError(f"a UDP link is udp://HOST:PORT with a port 1..65535, got {url!r}")
        self._addr = (host, int(port))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.connect(self._addr)  # answers from that address only
        except OSError as e:
            self._sock.close()
            raise BridgeError(f"cannot open UDP link {url!r}: {e}") from e
        self._sock.settimeout(timeout)
        self.in_waiting = 0

    def read(self, n: int = 1) -> bytes:
        import socket

        try:
            return self._sock.recv(65535)
        except (socket.timeout, BlockingIOError):
            return b""
        except ConnectionRefusedError:  # nobody listens there (yet): nothing arrived
            return b""

    def write(self, data: bytes) -> int:
        try:
            return self._sock.send(data)
        except ConnectionRefusedError:
            return 0  # an ICMP "port unreachable" from an earlier datagram: the bytes are lost

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._sock.close()


class Transport:
    """A Reach serial link with a reader thread. Use as a context manager, or call :meth:`close`.

    Args:
        url: anything ``serial.serial_for_url`` opens: a device path, ``socket://host:port``, ``loop://``.
        baudrate: [bit/s], 115200 for the Alpha 5.
        timeout: default time to wait for an answer to a request [s].
        retries: default number of extra attempts after a request times out.
        half_duplex: RS-485 bus (see the module docstring).
        travel: ``{device: (min, max, tolerance, max |velocity|)}`` for the plausibility check
            (default :func:`default_travel`, the model's travel); None entries are not checked.
        stop_on_fault: raise HardwareFaultError from requests once a fault flag has arrived.
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = BAUDRATE,
        timeout: float = 0.05,  # [s]
        retries: int = 2,
        half_duplex: bool = False,
        travel: dict | None = None,
        stop_on_fault: bool = True,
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
            if url.startswith("udp://"):
                self._serial = _UdpPort(url, 0.02)
            else:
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
        #: every packet's arrival, by (device, packet id): (count, the last 256 arrival times)
        self._arrivals: dict[tuple[int, int], list] = {}
        self._echo: collections.deque[tuple[float, Packet]] = collections.deque()
        self._sent = 0
        self._echoes_dropped = 0
        self._timeouts = 0
        self._retries = 0
        self._failure: BaseException | None = None
        self.travel = default_travel() if travel is None else dict(travel)
        self.stop_on_fault = bool(stop_on_fault)
        self._implausible: collections.Counter[str] = collections.Counter()
        self._wrapped = 0
        self._unsolicited: dict[tuple[int, int], collections.deque[float]] = {}
        self._unsolicited_total = 0
        self._faults: list[HardwareFault] = []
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
            return TransportStats(self._sent, self._reader.stats, self._echoes_dropped, self._timeouts, self._retries,
                                  sum(self._implausible.values()), self._wrapped, self._unsolicited_total,
                                  tuple(sorted(self._implausible.items())))

    # --- plausibility, faults, unsolicited packets ----------------------------------------------

    def _plausible(self, p: Packet) -> Packet | None:  # with self._lock held
        """``p`` as it should be believed, or None (dropped and counted)."""
        if p.packet_id not in (PacketID.POSITION, PacketID.VELOCITY):
            return p
        lim = self.travel.get(p.device_id)
        if lim is None:
            return p
        lo, hi, tol, vmax = lim
        kind = PacketID(p.packet_id).name
        if len(p.data) != 4:
            self._implausible[f"{kind} of {len(p.data)} bytes"] += 1
            return None
        (x,) = struct.unpack("<f", p.data)
        if not math.isfinite(x):
            self._implausible[f"{kind} not finite"] += 1
            return None
        if p.packet_id == PacketID.VELOCITY:
            if abs(x) > vmax:
                self._implausible["VELOCITY beyond twice the rated speed"] += 1
                return None
            return p
        rotary = p.device_id != P.JAW_DEVICE_ID
        if rotary and lo == 0.0 and x > hi + tol and 2 * math.pi - WRAP_WINDOW <= x <= 2 * math.pi + tol:
            self._wrapped += 1  # the joint just below its 0 stop, reported as 0..2 pi
            x -= 2 * math.pi
            p = Packet(p.device_id, p.packet_id, struct.pack("<f", x))
        if not lo - tol <= x <= hi + tol:
            self._implausible["POSITION outside the travel"] += 1
            return None
        return p

    def _note_status(self, p: Packet, now: float) -> None:  # with self._lock held
        if p.packet_id == PacketID.HARDWARE_STATUS:
            flags = hardware_status_flags(p.data)
            if flags:
                self._faults.append(HardwareFault(p.device_id, flags, now))

    @property
    def hardware_faults(self) -> list[HardwareFault]:
        """Every HARDWARE_STATUS with a flag set received so far, in order."""
        with self._lock:
            return list(self._faults)

    def check_faults(self) -> None:
        """Raise HardwareFaultError if any device has reported an error flag."""
        with self._lock:
            faults = list(self._faults)
        if faults:
            first = {}
            for f in faults:
                first.setdefault(f.device_id, f)
            raise HardwareFaultError("hardware fault: " + "; ".join(f.describe() for f in first.values())
                                     + " (HARDWARE_STATUS 0x68)")

    def unsolicited_rates(self, window: float = 1.0) -> dict[tuple[int, int], float]:
        """``{(device, packet_id): packets per second}`` of packets nobody asked for, over the last ``window`` s."""
        now = time.monotonic()
        with self._lock:
            out = {}
            for key, times in self._unsolicited.items():
                n = sum(1 for t in times if now - t <= window)
                if n:
                    out[key] = n / window
            return out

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
        self._note_status(p, now)
        p = self._plausible(p)
        if p is None:
            return
        self._latest[(p.device_id, p.packet_id)] = (now, p)
        seen = self._arrivals.setdefault((p.device_id, p.packet_id), [0, collections.deque(maxlen=256)])
        seen[0] += 1
        seen[1].append(now)
        wanted = False
        for w in self._waiters:
            if w.device_id == p.device_id and p.packet_id in w.needed:
                wanted = True
                w.got[p.packet_id] = p
                w.needed.discard(p.packet_id)
                if not w.needed:
                    w.done_at = now
                    w.event.set()
        if not wanted:
            self._unsolicited_total += 1
            self._unsolicited.setdefault((p.device_id, p.packet_id), collections.deque(maxlen=512)).append(now)

    def _wake_all(self) -> None:
        with self._lock:
            for w in self._waiters:
                w.event.set()

    def latest(self, device_id: int, packet_id: int) -> tuple[float, Packet] | None:
        """The last packet of this kind from this device and its arrival time (``time.monotonic``)."""
        with self._lock:
            return self._latest.get((device_id, int(packet_id)))

    def arrivals(self, device_id: int, packet_id: int, since: int = 0) -> tuple[int, list[float]]:
        """How many packets of this kind came from this device so far, and the arrival times
        (``time.monotonic``) of those numbered after ``since`` (the last 256 at most), oldest first."""
        with self._lock:
            count, times = self._arrivals.get((device_id, int(packet_id)), (0, ()))
            new = min(max(count - since, 0), len(times))
            return count, list(times)[len(times) - new:]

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
        self, device_id: int, *packet_ids: int, timeout: float | None = None, retries: int | None = None,
        check_faults: bool = True,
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
            (answer,) = self.request_many([(device_id, missing)], timeout=timeout, check_faults=check_faults)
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
        check_faults: bool = True,
    ):
        """Ask several devices at once and wait up to ``timeout`` [s] for the answers; no retries.

        ``queries`` is ``[(device_id, packet_ids), ...]``; returns one ``{packet_id: Packet}``
        per query, possibly incomplete. ``extra`` packets (setpoints) are written in the same
        burst, before the requests. Full duplex: every request goes out in one burst and the
        answers are awaited together. Half duplex: the extras first, then one device at a time.
        With ``return_times``, returns ``(answers, times)``: for each query the
        ``time.monotonic()`` at which its last answer arrived (NaN if incomplete).
        Raises HardwareFaultError (before writing anything, or after the answers) once a device has
        reported a fault flag, unless ``check_faults`` is False or the transport's
        ``stop_on_fault`` is.
        """
        self._check_alive()
        check_faults = check_faults and self.stop_on_fault
        if check_faults:
            self.check_faults()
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
        if check_faults:
            self.check_faults()
        answers = [dict(w.got) for w in waiters]
        return (answers, [w.done_at for w in waiters]) if return_times else answers
