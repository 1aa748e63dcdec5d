"""An emulator of the Alpha 5 on the serial protocol, over a pseudo-terminal or TCP.

Nobody on the project has an arm, so the bridge is built against this. It behaves as the
protocol documents say the arm does:

- five devices, 0x01 (jaws, mm) and 0x02..0x05 (wrist, elbow, shoulder, base; radians), each
  answering REQUEST (to itself or to the broadcast id 0xFF) with one packet per id asked for:
  POSITION, VELOCITY, CURRENT, MODE, POSITION/VELOCITY/CURRENT_LIMITS ([max, min]),
  SERIAL_NUMBER, MODEL_NUMBER, DEVICE_ID, SOFTWARE_VERSION, HARDWARE_STATUS,
  INTERNAL_TEMPERATURE, VOLTAGE, HEARTBEAT_SET and HEARTBEAT_FREQUENCY;
- POSITION and VELOCITY setpoints switch the device into that mode and are followed with
  speed-limited dynamics: in position mode a proportional loop (``position_gain`` [1/s]) whose
  speed is capped at the rated speed and whose acceleration is capped at ``position_gain`` times
  the rated speed (full speed in one time constant, the least that never overshoots); in velocity
  mode the demand is clamped to the rated speed and the joint stops at its travel limits;
- an out-of-limit POSITION setpoint is ignored (the mode does not change either);
- MODE: STANDBY and DISABLE stop the joint (it decelerates and holds); POSITION holds where it
  is; VELOCITY starts at zero demand. In DISABLE every control packet is ignored until a MODE;
- HEARTBEAT_SET / HEARTBEAT_FREQUENCY: the device sends the named packets unasked at that rate;
- POSITION_LIMITS / VELOCITY_LIMITS with two floats set new [max, min] limits.

Fault injection (:class:`Faults`, for tests): drop or corrupt transmitted bytes at random, add
latency to every answer, or stop answering altogether a given time after the first setpoint (the
devices keep obeying what they receive, so a test can check what the host sent afterwards).

Values the protocol does not pin down are the emulator's own: serial numbers ``1000 + id``,
model number 5.0, software version 1.12.5, 24 V, 25 degC, current = 150 mA + 1500 mA x
|velocity| / rated speed.

Time is real (``time.monotonic``); the dynamics are integrated in steps of at most 2 ms each time a
packet arrives or an answer is due. A log of every received packet (JSON lines) can be kept.
"""

from __future__ import annotations

import collections
import json
import math
import os
import select
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import params as P
from ..exceptions import BridgeError
from .protocol import (
    BROADCAST,
    Mode,
    Packet,
    PacketID,
    PacketReader,
    decode_floats,
    encode_floats,
)

#: Largest integration step of the emulated dynamics [s].
MAX_STEP = 0.002
SOFTWARE_VERSION = (1, 12, 5)
MODEL_NUMBER = 5.0
SUPPLY_VOLTAGE = 24.0  # [V]
TEMPERATURE = 25.0  # [degC]


@dataclass(frozen=True)
class Faults:
    """Faults the emulator injects (all off by default).

    Attributes:
        drop_rate: probability that each transmitted byte is lost [-].
        corrupt_rate: probability that each transmitted byte is altered [-].
        latency: delay before every answer leaves [s].
        stop_answering_after: go silent this long after the first POSITION or VELOCITY setpoint
            [s] (None: never); received packets are still obeyed and logged.
        seed: seed of the emulator's own random generator.
    """

    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    latency: float = 0.0
    stop_answering_after: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop_rate", "corrupt_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise BridgeError(f"fault {name} must be a probability in [0, 1], got {v!r}")
        if self.latency < 0:
            raise BridgeError(f"fault latency must be 0 or more seconds, got {self.latency!r}")
        if self.stop_answering_after is not None and self.stop_answering_after < 0:
            raise BridgeError(f"stop_answering_after must be 0 or more seconds, got {self.stop_answering_after!r}")


@dataclass
class DeviceState:
    """One emulated device (mutable: it is the emulator's internal state). SI (jaws: mm)."""

    device_id: int
    position: float  # [rad] or [mm]
    pos_min: float
    pos_max: float
    v_max: float  # rated speed [rad/s] or [mm/s]
    accel: float  # [rad/s^2] or [mm/s^2]
    mode: int = Mode.STANDBY
    target_position: float = 0.0
    target_velocity: float = 0.0
    velocity: float = 0.0
    heartbeat_ids: tuple[int, ...] = ()
    heartbeat_hz: int = 0
    next_heartbeat: float = math.inf


def default_devices(initial_q=None, jaw_mm: float = 0.0, position_gain: float = 10.0) -> dict[int, DeviceState]:
    """The five devices at ``initial_q`` [rad] (default mid-travel) and the jaws at ``jaw_mm``.

    Each device's acceleration limit is ``position_gain * v_max`` (see the module docstring).
    """
    q = (P.Q_MIN + P.Q_MAX) / 2 if initial_q is None else np.asarray(initial_q, dtype=float)
    if q.shape != (P.NQ,) or not np.all(np.isfinite(q)):
        raise BridgeError(f"the emulator's initial q must be {P.NQ} finite joint angles [rad], got {q!r}")
    if np.any(q < P.Q_MIN - 1e-9) or np.any(q > P.Q_MAX + 1e-9):
        raise BridgeError(
            f"the emulator's initial q {np.degrees(q).round(2).tolist()} deg is outside the travel "
            f"{np.degrees(P.Q_MIN).tolist()} .. {np.degrees(P.Q_MAX).tolist()} deg"
        )
    devs = {}
    for j, dev in enumerate(P.DEVICE_IDS):
        devs[dev] = DeviceState(dev, float(q[j]), float(P.Q_MIN[j]), float(P.Q_MAX[j]), float(P.V_MAX[j]),
                                float(position_gain * P.V_MAX[j]), target_position=float(q[j]))
    jv = P.JAW_V_MAX / P.MM
    devs[P.JAW_DEVICE_ID] = DeviceState(P.JAW_DEVICE_ID, float(jaw_mm), P.JAW_MIN / P.MM, P.JAW_MAX / P.MM, jv,
                                        position_gain * jv, target_position=float(jaw_mm))
    return dict(sorted(devs.items()))


class ArmModel:
    """The devices and their dynamics, with time passed in (no I/O, no threads).

    ``handle(packet, now)`` applies a received packet and returns the answers; ``heartbeats(now)``
    the unasked packets that are due. ``position_gain`` [1/s] is the position loop's gain.
    """

    def __init__(self, devices: dict[int, DeviceState], *, position_gain: float = 10.0, now: float = 0.0) -> None:
        self.devices = devices
        self.position_gain = float(position_gain)
        self._t = now

    def advance(self, now: float) -> None:
        """Integrate the dynamics up to ``now`` [s]."""
        dt_total = now - self._t
        if dt_total <= 0:
            return
        n = max(1, int(math.ceil(dt_total / MAX_STEP)))
        dt = dt_total / n
        for d in self.devices.values():
            for _ in range(n):
                self._step(d, dt)
        self._t = now

    def _step(self, d: DeviceState, dt: float) -> None:
        if d.mode == Mode.POSITION:
            err = d.target_position - d.position
            # with accel >= gain * v_max the proportional part's deceleration (gain * v) is always
            # feasible, so the joint never overshoots
            v_des = math.copysign(min(self.position_gain * abs(err), d.v_max), err)
        elif d.mode == Mode.VELOCITY:
            v_des = max(-d.v_max, min(d.v_max, d.target_velocity))
            if (d.position <= d.pos_min and v_des < 0) or (d.position >= d.pos_max and v_des > 0):
                v_des = 0.0
            # brake so as to stop at the travel limit, not beyond
            room = (d.pos_max - d.position) if v_des > 0 else (d.position - d.pos_min)
            v_des = math.copysign(min(abs(v_des), math.sqrt(2 * d.accel * max(room, 0.0))), v_des)
        else:  # STANDBY, DISABLE, CURRENT (not emulated): stop and hold
            v_des = 0.0
        dv = max(-d.accel * dt, min(d.accel * dt, v_des - d.velocity))
        d.velocity += dv
        d.position += d.velocity * dt
        if d.position < d.pos_min or d.position > d.pos_max:  # the hard stop
            d.position = min(max(d.position, d.pos_min), d.pos_max)
            d.velocity = 0.0

    # --- packets -------------------------------------------------------------------------------

    def handle(self, packet: Packet, now: float) -> list[Packet]:
        self.advance(now)
        if packet.device_id == BROADCAST:
            targets = list(self.devices.values())
        elif packet.device_id in self.devices:
            targets = [self.devices[packet.device_id]]
        else:
            return []
        out: list[Packet] = []
        for d in targets:
            out.extend(self._handle_one(d, packet, now))
        return out

    def _handle_one(self, d: DeviceState, p: Packet, now: float) -> list[Packet]:
        pid, data = p.packet_id, p.data
        if pid == PacketID.REQUEST:
            return [a for rid in data if (a := self._answer(d, rid)) is not None]
        if pid == PacketID.MODE and len(data) == 1:
            self._set_mode(d, data[0])
        elif pid == PacketID.POSITION and len(data) == 4 and d.mode != Mode.DISABLE:
            (x,) = decode_floats(data)
            if math.isfinite(x) and d.pos_min <= x <= d.pos_max:  # out-of-limit setpoints are ignored
                d.mode, d.target_position = Mode.POSITION, x
        elif pid == PacketID.VELOCITY and len(data) == 4 and d.mode != Mode.DISABLE:
            (v,) = decode_floats(data)
            if math.isfinite(v):
                d.mode, d.target_velocity = Mode.VELOCITY, max(-d.v_max, min(d.v_max, v))  # clamped
        elif pid == PacketID.POSITION_LIMITS and len(data) == 8:
            hi, lo = decode_floats(data)
            if math.isfinite(hi) and math.isfinite(lo) and lo < hi:
                d.pos_max, d.pos_min = hi, lo
        elif pid == PacketID.VELOCITY_LIMITS and len(data) == 8:
            hi, lo = decode_floats(data)
            if math.isfinite(hi) and hi > 0:
                d.v_max = hi
        elif pid == PacketID.HEARTBEAT_SET and len(data) <= 10:
            d.heartbeat_ids = tuple(data)
        elif pid == PacketID.HEARTBEAT_FREQUENCY and len(data) == 1:
            d.heartbeat_hz = data[0]
            d.next_heartbeat = now + 1.0 / d.heartbeat_hz if d.heartbeat_hz else math.inf
        return []

    def _set_mode(self, d: DeviceState, mode: int) -> None:
        if mode == Mode.POSITION:
            d.target_position = d.position
        elif mode == Mode.VELOCITY:
            d.target_velocity = 0.0
        d.mode = mode

    def _answer(self, d: DeviceState, rid: int) -> Packet | None:
        dev = d.device_id
        floats = {
            PacketID.POSITION: (d.position,),
            PacketID.VELOCITY: (d.velocity,),
            PacketID.CURRENT: (150.0 + 1500.0 * abs(d.velocity) / d.v_max,),
            PacketID.POSITION_LIMITS: (d.pos_max, d.pos_min),
            PacketID.VELOCITY_LIMITS: (d.v_max, -d.v_max),
            PacketID.CURRENT_LIMITS: (2000.0, -2000.0),
            PacketID.SERIAL_NUMBER: (float(1000 + dev),),
            PacketID.MODEL_NUMBER: (MODEL_NUMBER,),
            PacketID.INTERNAL_TEMPERATURE: (TEMPERATURE,),
            PacketID.VOLTAGE: (SUPPLY_VOLTAGE,),
        }
        if rid in floats:
            return Packet(dev, rid, encode_floats(*floats[rid]))
        raw = {
            PacketID.MODE: bytes((int(d.mode),)),
            PacketID.DEVICE_ID: bytes((dev,)),
            PacketID.SOFTWARE_VERSION: bytes(SOFTWARE_VERSION),
            PacketID.HARDWARE_STATUS: bytes(4),
            PacketID.HEARTBEAT_SET: bytes(d.heartbeat_ids),
            PacketID.HEARTBEAT_FREQUENCY: bytes((d.heartbeat_hz,)),
        }
        if rid in raw:
            return Packet(dev, rid, raw[rid])
        return None  # an id the device does not know: no answer

    def next_heartbeat(self) -> float:
        return min((d.next_heartbeat for d in self.devices.values()), default=math.inf)

    def heartbeats(self, now: float) -> list[Packet]:
        out: list[Packet] = []
        for d in self.devices.values():
            if d.heartbeat_hz and d.heartbeat_ids and now >= d.next_heartbeat:
                self.advance(now)
                out.extend(a for rid in d.heartbeat_ids if (a := self._answer(d, rid)) is not None)
                d.next_heartbeat = max(d.next_heartbeat + 1.0 / d.heartbeat_hz, now)
        return out


# --- byte links ------------------------------------------------------------------------------


class _PtyLink:
    """The master side of a fresh pseudo-terminal; clients open :attr:`path`."""

    def __init__(self) -> None:
        import tty

        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing, 8 bits through
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)  # kept open: no EIO on the master when a client leaves

    def read(self, timeout: float) -> bytes:
        r, _, _ = select.select([self.master], [], [], max(0.0, timeout))
        if not r:
            return b""
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: no client
            time.sleep(min(timeout, 0.01))
            return b""

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        deadline = time.monotonic() + 0.5
        while view and time.monotonic() < deadline:
            try:
                n = os.write(self.master, view)
                view = view[n:]
            except BlockingIOError:
                select.select([], [self.master], [], 0.01)
            except OSError:
                return  # nobody is listening; the bytes are lost as on a cut cable

    def close(self) -> None:
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class _TcpLink:
    """A TCP server that serves one client at a time (``socket://host:port`` in pyserial)."""

    def __init__(self, host: str, port: int) -> None:
        self._server = socket.create_server((host, port), reuse_port=False)
        self._server.setblocking(False)
        self.host, self.port = self._server.getsockname()[:2]
        self.path = f"socket://{self.host}:{self.port}"
        self._client: socket.socket | None = None
        self.on_disconnect = None

    def read(self, timeout: float) -> bytes:
        sock = self._client or self._server
        r, _, _ = select.select([sock], [], [], max(0.0, timeout))
        if not r:
            return b""
        if self._client is None:
            try:
                self._client, _ = self._server.accept()
                self._client.setblocking(True)
                self._client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except BlockingIOError:
                pass
            return b""
        try:
            data = self._client.recv(4096)
        except OSError:
            data = b""
        if not data:
            self._client.close()
            self._client = None
            if self.on_disconnect:
                self.on_disconnect()
        return data

    def write(self, data: bytes) -> None:
        if self._client is not None:
            try:
                self._client.sendall(data)
            except OSError:
                pass

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        self._server.close()


# --- the emulator -----------------------------------------------------------------------------


@dataclass
class _Outgoing:
    due: float
    data: bytes


class Emulator:
    """The arm on a pseudo-terminal or a TCP port, served by a thread.

    ::

        with Emulator(initial_q=q0) as emu:
            path = emu.start_pty()          # or emu.start_tcp(0) -> "socket://127.0.0.1:PORT"
            ...                             # Transport(path) talks to it

    Args:
        initial_q: joint angles at power-up [rad] (default mid-travel).
        faults: what to inject (:class:`Faults`).
        log_path: if given, every received packet is appended there as a JSON line
            ``{"t": s, "event": "rx", "device": id, "packet": name, "data": [...]}``, plus
            ``{"event": "muted"}`` when it stops answering; flushed line by line.
        position_gain: the emulated position loop's gain [1/s].
    """

    def __init__(
        self,
        initial_q=None,
        *,
        faults: Faults | None = None,
        log_path: str | Path | None = None,
        position_gain: float = 10.0,
    ) -> None:
        self.faults = faults or Faults()
        self._t0 = time.monotonic()
        if not (math.isfinite(position_gain) and position_gain > 0):
            raise BridgeError(f"position_gain must be a positive number [1/s], got {position_gain!r}")
        self.model = ArmModel(default_devices(initial_q, position_gain=position_gain),
                              position_gain=position_gain, now=self._t0)
        self._rng = np.random.default_rng(self.faults.seed)
        self._reader = PacketReader()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._link = None
        self._queue: list[_Outgoing] = []
        self._first_setpoint: float | None = None
        self.muted = False
        #: The last 100000 received packets: (time since start [s], packet).
        self.received: collections.deque[tuple[float, Packet]] = collections.deque(maxlen=100_000)
        self._log = open(log_path, "a", buffering=1) if log_path else None

    # --- life cycle ----------------------------------------------------------------------------

    def start_pty(self) -> str:
        """Serve on a new pseudo-terminal; returns the path a client opens."""
        return self._start(_PtyLink())

    def start_tcp(self, port: int = 0, host: str = "127.0.0.1") -> str:
        """Serve on a TCP port (0: any free one); returns the ``socket://host:port`` URL."""
        link = _TcpLink(host, port)
        link.on_disconnect = self._reader.reset
        return self._start(link)

    def _start(self, link) -> str:
        if self._thread is not None:
            raise BridgeError("this emulator is already serving; make another Emulator")
        self._link = link
        self._thread = threading.Thread(target=self._serve, name="alpha5-emulator", daemon=True)
        self._thread.start()
        return link.path

    @property
    def path(self) -> str | None:
        return None if self._link is None else self._link.path

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._link is not None:
            self._link.close()
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def wait(self) -> None:
        """Block until :meth:`stop` (from another thread or a signal handler)."""
        while not self._stop.wait(0.2):
            pass

    # --- state for tests ---------------------------------------------------------------------------

    def state(self, device_id: int) -> DeviceState:
        """A copy of one device's state, integrated up to now."""
        with self._lock:
            self.model.advance(time.monotonic())
            d = self.model.devices[device_id]
            return DeviceState(**{f: getattr(d, f) for f in d.__dataclass_fields__})

    def joint_positions(self) -> np.ndarray:
        """The four planning joints' positions now [rad]."""
        return np.array([self.state(d).position for d in P.DEVICE_IDS])

    # --- serving -----------------------------------------------------------------------------------

    def _serve(self) -> None:
        link = self._link
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                due = min([o.due for o in self._queue] + [self.model.next_heartbeat(), now + 0.05])
            chunk = link.read(min(0.05, max(0.0, due - now)))
            now = time.monotonic()
            with self._lock:
                if chunk:
                    for p in self._reader.feed(chunk):
                        self._receive(p, now)
                self._check_mute(now)
                for a in self.model.heartbeats(now):
                    self._enqueue(a, now)
                ready = [o for o in self._queue if o.due <= now]
                self._queue = [o for o in self._queue if o.due > now]
            for o in ready:
                link.write(o.data)

    def _receive(self, p: Packet, now: float) -> None:  # lock held
        t = now - self._t0
        self.received.append((t, p))
        if self._log is not None:
            try:
                name = PacketID(p.packet_id).name
            except ValueError:
                name = f"0x{p.packet_id:02X}"
            data = list(decode_floats(p.data)) if p.packet_id in _FLOAT_PACKETS and len(p.data) % 4 == 0 else list(p.data)
            self._log.write(json.dumps({"t": round(t, 6), "event": "rx", "device": p.device_id, "packet": name,
                                        "data": data}) + "\n")
        if p.packet_id in (PacketID.POSITION, PacketID.VELOCITY) and self._first_setpoint is None:
            self._first_setpoint = now
        for a in self.model.handle(p, now):
            self._enqueue(a, now)

    def _check_mute(self, now: float) -> None:
        f = self.faults
        if (not self.muted and f.stop_answering_after is not None and self._first_setpoint is not None
                and now - self._first_setpoint >= f.stop_answering_after):
            self.muted = True
            self._queue.clear()
            if self._log is not None:
                self._log.write(json.dumps({"t": round(now - self._t0, 6), "event": "muted"}) + "\n")

    def _enqueue(self, p: Packet, now: float) -> None:  # lock held
        if self.muted:
            return
        data = bytearray(p.encode())
        f = self.faults
        if f.corrupt_rate > 0:
            hit = self._rng.random(len(data)) < f.corrupt_rate
            for i in np.flatnonzero(hit):
                data[i] ^= int(self._rng.integers(1, 256))
        if f.drop_rate > 0:
            keep = self._rng.random(len(data)) >= f.drop_rate
            data = bytearray(b for b, k in zip(data, keep) if k)
        self._queue.append(_Outgoing(now + f.latency, bytes(data)))


_FLOAT_PACKETS = {
    PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT, PacketID.RELATIVE_POSITION, PacketID.POSITION_LIMITS,
    PacketID.VELOCITY_LIMITS, PacketID.CURRENT_LIMITS, PacketID.SERIAL_NUMBER, PacketID.MODEL_NUMBER,
    PacketID.INTERNAL_TEMPERATURE, PacketID.VOLTAGE, PacketID.KM_END_POS,
}


def read_log(path: str | Path) -> list[dict]:
    """The emulator's JSON-lines log as a list of dicts (a truncated last line is skipped)."""
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


class EmulatorProcess:
    """``alpha5 emulate`` as a separate process (what the end-to-end tests and scripts use).

    ::

        with EmulatorProcess(["--pty", "--initial-q", "5", "90", "125", "0", "--deg"]) as emu:
            emu.path   # the pty path (or socket:// URL) it printed

    The process runs this interpreter with the package importable; leaving the block stops it.
    """

    def __init__(self, args=("--pty",), *, startup_timeout: float = 20.0) -> None:
        import subprocess
        import sys

        import alpha5_planner

        env = dict(os.environ)
        root = str(Path(alpha5_planner.__file__).resolve().parent.parent)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "alpha5_planner", "emulate", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )
        r, _, _ = select.select([self.proc.stdout], [], [], startup_timeout)
        line = self.proc.stdout.readline() if r else ""
        prefix = "alpha5 emulate: listening on "
        if not line.startswith(prefix):
            self.stop()
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise BridgeError(f"the emulator process did not start (said {line!r}; stderr {err.strip()!r})")
        self.path = line[len(prefix):].strip()

    def stop(self) -> int:
        """Stop the process (SIGTERM, then SIGKILL) and return its exit status."""
        import subprocess

        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
        for f in (self.proc.stdout, self.proc.stderr):
            if f:
                f.close()
