"""What the arm says about itself: its own limits, mode, status, firmware and heartbeats.

The model in :mod:`alpha5_planner.params` is the ideal arm of the manual. A real arm may have been
given narrower custom limits (POSITION_LIMITS 0x10, VELOCITY_LIMITS 0x11: two floats, [max, min],
"Reach System - Communication Protocol" V1.12.5 and Lite V1.11.2; ``bplprotocol/packetID.py`` of
the manufacturer's SDK) by an earlier tool, and then it ignores setpoints outside them and clamps
speeds to them. So before any setpoint is written the bridge asks every device
(:func:`read_arm`), and refuses a trajectory that leaves what the arm itself allows
(:func:`check_against_arm`): the message names the joint, the limit and the first time it is broken.

::

    report = read_arm(transport)              # REQUESTs only, nothing moves
    lo, hi = report.position_limits()         # [rad], q order (base, shoulder, elbow, wrist)
    v = report.velocity_limits()              # max |qd| per joint [rad/s]
    for d in report.differences(): print(d)   # where the arm and the model disagree
    check_against_arm(traj, report, rate_hz=50, lead=0.1)   # raises TrajectoryError

Asked of every device: POSITION, POSITION_LIMITS, VELOCITY_LIMITS, MODE and HARDWARE_STATUS (0x68)
are required; DEVICE_TYPE (0x67), SOFTWARE_VERSION (0x6C), HEARTBEAT_SET / HEARTBEAT_FREQUENCY
(0x91 / 0x92), VOLTAGE and INTERNAL_TEMPERATURE are shown when answered; SERIAL_NUMBER (0x61) and
MODEL_NUMBER (0x62), which the current protocol document no longer lists, are optional. Each group
is one REQUEST (at most 10 ids, the protocol's limit).

Heartbeats left on by an earlier tool (the arm keeps sending them; the issue reports the
manufacturer saying they cannot be stopped once set) are read back from HEARTBEAT_SET /
HEARTBEAT_FREQUENCY and measured as unsolicited traffic; :func:`bus_budget` adds them to the
planned stream and compares the total with the line (115200 baud, 10 bits a byte: 11,520 bytes/s).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import params as P
from ..exceptions import BridgeError, TrajectoryError
from .protocol import FOOTER_SIZE, IGNORING_MODES, Mode, PacketID, hardware_status_flags

#: The line: 115200 baud, 10 bits a byte (start, 8 data, stop) [bytes/s].
LINE_BYTES_PER_S = 115200 / 10
#: Above this share of the line the bridge warns (answers start to queue under jitter).
BUS_WARN_LOAD = 0.8

REQUIRED_IDS = (PacketID.POSITION, PacketID.POSITION_LIMITS, PacketID.VELOCITY_LIMITS, PacketID.MODE,
                PacketID.HARDWARE_STATUS)
OPTIONAL_IDS = (PacketID.DEVICE_TYPE, PacketID.SOFTWARE_VERSION, PacketID.HEARTBEAT_SET,
                PacketID.HEARTBEAT_FREQUENCY, PacketID.VOLTAGE, PacketID.INTERNAL_TEMPERATURE,
                PacketID.SERIAL_NUMBER, PacketID.MODEL_NUMBER)
ARM_DEVICE_IDS = (*P.DEVICE_IDS, P.JAW_DEVICE_ID)
DEVICE_NAMES = {P.JAW_DEVICE_ID: "jaws", **dict(zip(P.DEVICE_IDS, P.JOINT_NAMES))}

#: Payload sizes of the packets a heartbeat may carry [bytes] (floats are 4 bytes each).
PAYLOAD_BYTES = {
    PacketID.MODE: 1, PacketID.VELOCITY: 4, PacketID.POSITION: 4, PacketID.CURRENT: 4,
    PacketID.RELATIVE_POSITION: 4, PacketID.POSITION_LIMITS: 8, PacketID.VELOCITY_LIMITS: 8,
    PacketID.CURRENT_LIMITS: 8, PacketID.SERIAL_NUMBER: 4, PacketID.MODEL_NUMBER: 4, PacketID.DEVICE_ID: 1,
    PacketID.INTERNAL_TEMPERATURE: 4, PacketID.DEVICE_TYPE: 1, PacketID.HARDWARE_STATUS: 4,
    PacketID.SOFTWARE_VERSION: 3, PacketID.VOLTAGE: 4, PacketID.HEARTBEAT_SET: 10,
    PacketID.HEARTBEAT_FREQUENCY: 1, PacketID.KM_END_POS: 24,
}


def frame_bytes(payload: int) -> int:
    """Bytes on the wire of a packet with ``payload`` data bytes: footer, COBS overhead, terminator."""
    return payload + FOOTER_SIZE + 1 + 1


def exchange_line_time(n_devices: int, n_setpoints: int = 0, capacity: float = LINE_BYTES_PER_S) -> float:
    """Seconds the bytes of one exchange take on the line: ``n_setpoints`` float setpoints and
    ``n_devices`` REQUESTs of POSITION out, their answers back (an upper bound: in full duplex the
    directions overlap) [s]."""
    return (n_setpoints * frame_bytes(4) + n_devices * (frame_bytes(1) + frame_bytes(4))) / capacity


@dataclass(frozen=True)
class DeviceInfo:
    """What one device answered. Angles in radians (jaws: mm); None: not answered.

    Attributes:
        device_id: 0x01 (jaws) .. 0x05 (base).
        position: [rad] or [mm].
        position_limits: (min, max) in force [rad] or [mm] (the packet carries [max, min]).
        velocity_limits: (min, max) in force [rad/s] or [mm/s].
        mode: the MODE byte.
        hardware_status: the flags set (``()``: none) of HARDWARE_STATUS.
        device_type, software_version, serial_number, model_number, heartbeat_ids,
        heartbeat_hz, voltage [V], temperature [degC]: as answered.
        missing: names of the packets asked for and not answered.
    """

    device_id: int
    position: float | None = None
    position_limits: tuple[float, float] | None = None
    velocity_limits: tuple[float, float] | None = None
    mode: int | None = None
    hardware_status: tuple[str, ...] | None = None
    device_type: int | None = None
    software_version: tuple[int, ...] | None = None
    serial_number: float | None = None
    model_number: float | None = None
    heartbeat_ids: tuple[int, ...] | None = None
    heartbeat_hz: int | None = None
    voltage: float | None = None
    temperature: float | None = None
    missing: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return DEVICE_NAMES.get(self.device_id, f"0x{self.device_id:02X}")

    @property
    def answered(self) -> bool:
        return self.position_limits is not None or self.position is not None

    @property
    def mode_name(self) -> str:
        if self.mode is None:
            return "?"
        try:
            return Mode(self.mode).name
        except ValueError:
            return f"0x{self.mode:02X}"

    @property
    def heartbeat_running(self) -> bool:
        return bool(self.heartbeat_hz) and bool(self.heartbeat_ids)


@dataclass(frozen=True)
class LimitDifference:
    """One place where the arm's own limit differs from the model's (SI units).

    ``kind`` is "position min", "position max" or "speed"; ``narrower`` tells whether the arm's
    is the stricter (the bridge then keeps to the arm's).
    """

    joint: str
    device_id: int
    kind: str
    arm: float
    model: float

    @property
    def narrower(self) -> bool:
        if self.kind == "position min":
            return self.arm > self.model
        return self.arm < self.model

    def __str__(self) -> str:
        unit, k = ("deg/s", math.degrees(1)) if self.kind == "speed" else ("deg", math.degrees(1))
        how = "narrower" if self.narrower else "wider"
        return (f"{self.joint} (0x{self.device_id:02X}) {self.kind}: arm {self.arm * k:.2f} {unit}, "
                f"model {self.model * k:.2f} {unit} (the arm's is {how})")


@dataclass(frozen=True)
class ArmReport:
    """Everything :func:`read_arm` learnt, per device, plus the unsolicited traffic it saw.

    Attributes:
        devices: one :class:`DeviceInfo` per device asked, in the order asked.
        joint_ids: the planning joints' device ids in q order (base, shoulder, elbow, wrist).
        unsolicited: ``((device, packet_id), packets per second)`` nobody asked for while reading.
        read_at: ``time.monotonic()`` when the report was complete [s].
    """

    devices: tuple[DeviceInfo, ...]
    joint_ids: tuple[int, ...] = P.DEVICE_IDS
    unsolicited: tuple[tuple[tuple[int, int], float], ...] = ()
    read_at: float = field(default=math.nan)

    def device(self, device_id: int) -> DeviceInfo:
        for d in self.devices:
            if d.device_id == device_id:
                return d
        raise BridgeError(f"device 0x{device_id:02X} was not asked; asked: "
                          + ", ".join(f"0x{d.device_id:02X}" for d in self.devices))

    def _joint(self, dev: int, what: str):
        d = self.device(dev)
        value = getattr(d, what)
        if value is None:
            raise BridgeError(f"device 0x{dev:02X} ({d.name}) did not answer {what.upper()}; "
                              "its own limits are unknown, so nothing can be checked against them")
        return value

    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The arm's own (lower, upper) position limits in q order [rad]."""
        pairs = [self._joint(dev, "position_limits") for dev in self.joint_ids]
        return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])

    def velocity_limits(self) -> np.ndarray:
        """The arm's own max |qd| per joint in q order [rad/s]: min(max, -min) of VELOCITY_LIMITS."""
        pairs = [self._joint(dev, "velocity_limits") for dev in self.joint_ids]
        return np.array([max(0.0, min(hi, -lo)) for lo, hi in pairs])

    def velocity_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The arm's own (min, max) velocities in q order [rad/s], both ends as the arm reports them."""
        pairs = [self._joint(dev, "velocity_limits") for dev in self.joint_ids]
        return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])

    def measured_q(self) -> np.ndarray:
        """The joints' positions when read [rad], q order."""
        return np.array([self._joint(dev, "position") for dev in self.joint_ids], dtype=float)

    def faults(self) -> list[str]:
        """``"device 0x04 (shoulder): encoder"`` for every device with a HARDWARE_STATUS flag set."""
        return [f"device 0x{d.device_id:02X} ({d.name}): {', '.join(d.hardware_status)}"
                for d in self.devices if d.hardware_status]

    def heartbeats(self) -> dict[int, tuple[int, tuple[int, ...]]]:
        """``{device: (hz, packet_ids)}`` of the heartbeats running (read back from the devices)."""
        return {d.device_id: (int(d.heartbeat_hz), tuple(d.heartbeat_ids)) for d in self.devices if d.heartbeat_running}

    def heartbeat_bytes_per_s(self) -> float:
        """Arm-to-host bytes per second the running heartbeats take (read back, or measured if larger)."""
        told = sum(hz * sum(frame_bytes(PAYLOAD_BYTES.get(pid, 4)) for pid in ids)
                   for hz, ids in self.heartbeats().values())
        seen = sum(rate * frame_bytes(PAYLOAD_BYTES.get(pid, 4)) for (_, pid), rate in self.unsolicited)
        return float(max(told, seen))

    def position_heartbeat_hz(self) -> np.ndarray:
        """Per joint (q order), the rate at which POSITION arrives unasked [Hz] (0: none)."""
        hb = self.heartbeats()
        return np.array([hb[d][0] if d in hb and PacketID.POSITION in hb[d][1] else 0.0 for d in self.joint_ids])

    def differences(self, limits=None) -> list[LimitDifference]:
        """Where the arm's own position and speed limits differ from the model's (``params`` by default).

        ``limits`` is anything :meth:`~alpha5_planner.trajectory.JointLimits.of` takes. Limits are
        compared at float32 precision (the protocol's): a difference below 1e-5 rad is none.
        """
        from ..trajectory import JointLimits

        lim = JointLimits.of(limits)
        lo, hi = self.position_limits()
        v = self.velocity_limits()
        out = []
        for j, dev in enumerate(self.joint_ids):
            name = P.JOINT_NAMES[j]
            for kind, arm, model in (("position min", lo[j], lim.q_min[j]), ("position max", hi[j], lim.q_max[j]),
                                     ("speed", v[j], lim.v_max[j])):
                if abs(arm - model) > 1e-5:
                    out.append(LimitDifference(name, dev, kind, float(arm), float(model)))
        return out

    def format(self, limits=None) -> str:
        """A table: every device's answers, the arm's limits next to the model's, and the differences."""
        from ..trajectory import JointLimits

        lim = JointLimits.of(limits)
        rows = []
        for d in self.devices:
            if not d.answered:
                rows.append(f"0x{d.device_id:02X} {d.name:9s} no answer")
                continue
            jaw = d.device_id == P.JAW_DEVICE_ID
            k, unit = (1.0, "mm") if jaw else (math.degrees(1), "deg")
            pos = "?" if d.position is None else f"{d.position * k:8.2f}"
            plim = "?" if d.position_limits is None else f"[{d.position_limits[0] * k:7.2f}, {d.position_limits[1] * k:7.2f}]"
            vlim = "?" if d.velocity_limits is None else f"[{d.velocity_limits[0] * k:6.2f}, {d.velocity_limits[1] * k:6.2f}]"
            model = ""
            if d.device_id in self.joint_ids:
                j = self.joint_ids.index(d.device_id)
                model = f"  model [{lim.q_min[j] * k:7.2f}, {lim.q_max[j] * k:7.2f}] {unit}, {lim.v_max[j] * k:.2f} {unit}/s"
            elif jaw:
                model = f"  model [{P.JAW_MIN / P.MM:.1f}, {P.JAW_MAX / P.MM:.1f}] mm, {P.JAW_V_MAX / P.MM:.1f} mm/s"
            extra = []
            if d.device_type is not None:
                extra.append(f"type {d.device_type}")
            if d.software_version is not None:
                extra.append("sw " + ".".join(map(str, d.software_version)))
            if d.serial_number is not None:
                extra.append(f"serial {d.serial_number:.0f}")
            if d.model_number is not None:
                extra.append(f"model no. {d.model_number:g}")
            if d.voltage is not None:
                extra.append(f"{d.voltage:.1f} V")
            if d.temperature is not None:
                extra.append(f"{d.temperature:.1f} degC")
            if d.heartbeat_running:
                extra.append(f"heartbeat {d.heartbeat_hz} Hz of " + ",".join(f"0x{p:02X}" for p in d.heartbeat_ids))
            status = "ok" if not d.hardware_status else "FAULT " + ",".join(d.hardware_status)
            if d.hardware_status is None:
                status = "?"
            rows.append(f"0x{d.device_id:02X} {d.name:9s} pos {pos} {unit}  limits {plim} {unit}  speed {vlim} {unit}/s"
                        f"  mode {d.mode_name}  status {status}{model}"
                        + ("\n     " + "  ".join(extra) if extra else "")
                        + _missing_line(d.missing))
        try:
            diffs = self.differences(limits)
        except BridgeError as e:
            rows.append(f"limits not compared: {e}")
        else:
            rows.append("the arm's limits agree with the model's" if not diffs else
                        "where the arm differs from the model:\n" + "\n".join(f"  {x}" for x in diffs))
        return "\n".join(rows)


def _missing_line(missing: Sequence[str]) -> str:
    required = {PacketID(p).name for p in REQUIRED_IDS}
    req = [m for m in missing if m in required]
    opt = [m for m in missing if m not in required]
    out = ""
    if req:
        out += f"\n     NOT ANSWERED: {', '.join(req)}"
    if opt:
        out += f"\n     not answered (optional): {', '.join(opt)}"
    return out


def _decode(dev: int, got: dict, asked: Sequence[int]) -> DeviceInfo:
    def one_float(pid):
        p = got.get(pid)
        if p is None or len(p.data) != 4:
            return None
        (x,) = p.floats()
        return float(x) if math.isfinite(x) else None

    def pair(pid):
        p = got.get(pid)
        if p is None or len(p.data) != 8:
            return None
        hi, lo = p.floats()  # the packet carries [max, min]
        return (float(lo), float(hi)) if math.isfinite(hi) and math.isfinite(lo) else None

    def raw(pid):
        p = got.get(pid)
        return None if p is None else p.data

    mode = raw(PacketID.MODE)
    status = raw(PacketID.HARDWARE_STATUS)
    dtype = raw(PacketID.DEVICE_TYPE)
    hb_set = raw(PacketID.HEARTBEAT_SET)
    hb_hz = raw(PacketID.HEARTBEAT_FREQUENCY)
    sw = raw(PacketID.SOFTWARE_VERSION)
    missing = tuple(PacketID(p).name for p in asked if p not in got)
    return DeviceInfo(
        device_id=dev,
        position=one_float(PacketID.POSITION),
        position_limits=pair(PacketID.POSITION_LIMITS),
        velocity_limits=pair(PacketID.VELOCITY_LIMITS),
        mode=mode[0] if mode else None,
        hardware_status=None if status is None else hardware_status_flags(status),
        device_type=dtype[0] if dtype else None,
        software_version=tuple(sw) if sw else None,
        serial_number=one_float(PacketID.SERIAL_NUMBER),
        model_number=one_float(PacketID.MODEL_NUMBER),
        heartbeat_ids=None if hb_set is None else tuple(b for b in hb_set if b),
        heartbeat_hz=hb_hz[0] if hb_hz else None,
        voltage=one_float(PacketID.VOLTAGE),
        temperature=one_float(PacketID.INTERNAL_TEMPERATURE),
        missing=missing,
    )


def read_arm(
    transport,
    device_ids: Sequence[int] = ARM_DEVICE_IDS,
    *,
    timeout: float = 0.1,
    retries: int = 2,
    optional_timeout: float = 0.05,
) -> ArmReport:
    """Ask every device for its limits, mode, status and identity; sends REQUESTs only.

    Required ids are retried ``retries`` times (``timeout`` [s] each); optional ones (which
    current firmware may not answer) are asked once with ``optional_timeout`` [s]. Never raises
    for a missing answer: the report says what is missing, and :meth:`ArmReport.position_limits`
    raises if a joint's limits are unknown. A fault flag does not raise here either (the report
    shows it; the caller refuses).
    """
    devices = []
    t_start = time.monotonic()
    for dev in device_ids:
        got: dict = {}
        for _ in range(retries + 1):
            need = [p for p in REQUIRED_IDS if p not in got]
            if not need:
                break
            (a,) = transport.request_many([(dev, need)], timeout=timeout, check_faults=False)
            got.update(a)
        if got:  # a device that answers nothing is not asked for the rest
            (a,) = transport.request_many([(dev, OPTIONAL_IDS)], timeout=optional_timeout, check_faults=False)
            got.update(a)
        devices.append(_decode(dev, got, (*REQUIRED_IDS, *OPTIONAL_IDS)))
    window = max(time.monotonic() - t_start, 0.2)
    rates = getattr(transport, "unsolicited_rates", lambda w: {})(window)
    return ArmReport(devices=tuple(devices), joint_ids=P.DEVICE_IDS,
                     unsolicited=tuple(sorted(rates.items())), read_at=time.monotonic())


# --- the refusal ----------------------------------------------------------------------------


def _first(mask: np.ndarray):
    idx = np.argwhere(mask)
    if idx.size == 0:
        return None
    k = int(idx[:, 0].min())
    j = int(idx[idx[:, 0] == k][0, 1])
    return k, j


def check_against_arm(
    traj,
    report: ArmReport | None = None,
    *,
    arm_position_limits: tuple | None = None,
    arm_velocity_limits=None,
    rate_hz: float = 50.0,
    lead: float = 0.0,
    pos_tol: float = 1e-5,
    rel_tol: float = 1e-3,
) -> None:
    """Raise TrajectoryError unless ``traj`` stays inside the arm's own limits and speeds.

    Checked: the trajectory's samples and the stream's tick times (every ``1/rate_hz`` s), the
    position setpoints ``q + lead * qd`` the streamer sends at those times (an arm ignores a
    POSITION outside its POSITION_LIMITS, protocol document "POSITION") and the reference speeds
    ``qd`` (an arm clamps to its VELOCITY_LIMITS, so a faster reference is one it cannot follow),
    both against the arm's (min, max) as read. ``pos_tol`` [rad] covers float32 rounding.
    The message names the joint, the arm's limit and the first time it is broken.
    """
    if report is not None:
        lo, hi = report.position_limits()
        vlo, vhi = report.velocity_bounds()
    else:
        if arm_position_limits is None or arm_velocity_limits is None:
            raise BridgeError("check_against_arm needs an ArmReport or both arm_position_limits and arm_velocity_limits")
        lo, hi = (np.asarray(x, float) for x in arm_position_limits)
        vhi = np.asarray(arm_velocity_limits, float)
        vlo = -vhi
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise BridgeError(f"rate_hz must be a positive number of Hz, got {rate_hz!r}")
    n_ticks = int(math.floor(traj.duration * rate_hz)) + 1
    times = np.unique(np.concatenate([np.asarray(traj.t, float) - traj.t[0], np.arange(n_ticks) / rate_hz]))
    q, qd = traj.evaluate(times + traj.t[0])
    q, qd = np.atleast_2d(q), np.atleast_2d(qd)
    setpoint = q + lead * qd
    vtol_hi = np.abs(vhi) * rel_tol + 1e-9
    vtol_lo = np.abs(vlo) * rel_tol + 1e-9
    checks = (
        ("position setpoint", setpoint, setpoint < lo - pos_tol, lo, "below the arm's POSITION_LIMITS minimum"),
        ("position setpoint", setpoint, setpoint > hi + pos_tol, hi, "above the arm's POSITION_LIMITS maximum"),
        ("speed", qd, qd > vhi + vtol_hi, vhi, "above the arm's VELOCITY_LIMITS maximum"),
        ("speed", qd, qd < vlo - vtol_lo, vlo, "below the arm's VELOCITY_LIMITS minimum"),
    )
    worst = None
    for what, values, mask, limit, how in checks:
        hit = _first(mask)
        if hit is not None and (worst is None or hit[0] < worst[0][0]):
            worst = (hit, what, values, limit, how)
    if worst is None:
        return
    (k, j), what, values, limit, how = worst
    dev = report.joint_ids[j] if report is not None else P.DEVICE_IDS[j]
    unit = "deg/s" if what == "speed" else "deg"
    hint = " (plan inside the arm's limits, or restore them with the manufacturer's tools)"
    if what == "speed":
        with np.errstate(divide="ignore", invalid="ignore"):
            fit = np.nanmin(np.where(qd > 0, vhi / qd, np.where(qd < 0, vlo / qd, np.inf)))
        hint = (f" (it would fit at {fit:.2f} of its speed: re-time slower, e.g. a --speed-fraction that much "
                "lower, or restore the arm's limits)")
    raise TrajectoryError(
        f"refused by the arm's own limits: joint '{P.JOINT_NAMES[j]}' (device 0x{dev:02X}) {what} "
        f"{math.degrees(values[k, j]):.2f} {unit} at t = {times[k]:.3f} s is {how} "
        f"{math.degrees(limit[j]):.2f} {unit}{hint}"
    )


# --- the bus budget ---------------------------------------------------------------------------


@dataclass(frozen=True)
class BusBudget:
    """The planned traffic against the line, per direction [bytes/s].

    Attributes:
        host_to_arm: setpoints and requests.
        arm_to_host: answers plus heartbeats (and status packets).
        heartbeats: the heartbeats' share of ``arm_to_host``.
        capacity: the line, 11,520 bytes/s at 115200 baud.
        half_duplex: RS-485: both directions share one line.
        tick_bytes: bytes per tick of the planned stream (both directions).
    """

    host_to_arm: float
    arm_to_host: float
    heartbeats: float
    capacity: float
    half_duplex: bool
    tick_bytes: int

    @property
    def load(self) -> float:
        """The busiest direction's share of the line (half duplex: both together) [-]."""
        if self.half_duplex:
            return (self.host_to_arm + self.arm_to_host) / self.capacity
        return max(self.host_to_arm, self.arm_to_host) / self.capacity

    @property
    def saturated(self) -> bool:
        return self.load > 1.0

    @property
    def warning(self) -> str | None:
        """A sentence for the user when the load is above :data:`BUS_WARN_LOAD`, else None."""
        if self.load <= BUS_WARN_LOAD:
            return None
        word = "exceeds" if self.saturated else "is close to"
        return (f"the planned traffic {word} the line: {self.load:.0%} of {self.capacity:.0f} bytes/s "
                f"(host to arm {self.host_to_arm:.0f}, arm to host {self.arm_to_host:.0f} of which heartbeats "
                f"{self.heartbeats:.0f}; {'half' if self.half_duplex else 'full'} duplex)")


def bus_budget(
    rate_hz: float,
    *,
    n_joints: int = P.NQ,
    report: ArmReport | None = None,
    heartbeat_bytes_per_s: float | None = None,
    half_duplex: bool = False,
    capacity: float = LINE_BYTES_PER_S,
) -> BusBudget:
    """The planned stream's traffic plus the heartbeats, against the line.

    The stream, every tick and for each joint: one POSITION setpoint (4 data bytes: 10 on the wire)
    and one REQUEST of POSITION (1 byte: 7 on the wire); back, one POSITION answer (10). Heartbeats
    from ``report`` (read back from the devices, or measured) or ``heartbeat_bytes_per_s``.
    """
    out_tick = n_joints * (frame_bytes(4) + frame_bytes(1))
    back_tick = n_joints * frame_bytes(4)
    hb = heartbeat_bytes_per_s if heartbeat_bytes_per_s is not None else (
        report.heartbeat_bytes_per_s() if report is not None else 0.0)
    return BusBudget(host_to_arm=out_tick * rate_hz, arm_to_host=back_tick * rate_hz + hb, heartbeats=float(hb),
                     capacity=float(capacity), half_duplex=bool(half_duplex), tick_bytes=out_tick + back_tick)


def refuse_for_arm(report: ArmReport, traj=None, *, rate_hz: float = 50.0, lead: float = 0.0,
                   half_duplex: bool = False) -> BusBudget:
    """Everything the arm's own answers forbid, before a setpoint: raises or returns the bus budget.

    Raises BridgeError when a device reports a fault flag, is in a mode that ignores setpoints
    (DISABLE, PASSIVE) or did not answer its limits, or when
    the planned traffic plus heartbeats exceed the line; TrajectoryError (via
    :func:`check_against_arm`) when ``traj`` leaves the arm's limits or speeds.
    """
    faults = report.faults()
    if faults:
        raise BridgeError("the arm reports a hardware fault (HARDWARE_STATUS 0x68): " + "; ".join(faults))
    ignoring = [f"device 0x{dev:02X} ({report.device(dev).name}) is in {report.device(dev).mode_name}"
                for dev in report.joint_ids if report.device(dev).mode in IGNORING_MODES]
    if ignoring:
        raise BridgeError("; ".join(ignoring) + ": in that mode a device ignores every setpoint (protocol document, "
                          "MODE) and the arm would not follow; put it in STANDBY or POSITION first")
    missing = [f"0x{dev:02X}" for dev in report.joint_ids
               if report.device(dev).position_limits is None or report.device(dev).velocity_limits is None]
    if missing:
        raise BridgeError(f"device(s) {', '.join(missing)} did not answer POSITION_LIMITS / VELOCITY_LIMITS; "
                          "the arm's own limits are unknown")
    if traj is not None:
        check_against_arm(traj, report, rate_hz=rate_hz, lead=lead)
    budget = bus_budget(rate_hz, report=report, half_duplex=half_duplex)
    if budget.saturated:
        raise BridgeError(budget.warning + "; lower --rate, or power-cycle the arm to clear heartbeats left on")
    return budget


def check_at_connect(transport, traj=None, *, rate_hz: float = 50.0, lead: float = 0.0, half_duplex: bool = False,
                     say=None) -> ArmReport:
    """Read the arm and refuse what it forbids, before any setpoint (what replay and react do).

    Prints (through ``say``, e.g. ``print``) where the arm's limits differ from the model's and
    the bus-budget warning, if any. Raises like :func:`refuse_for_arm`; returns the report.
    """
    report = read_arm(transport)
    budget = refuse_for_arm(report, traj, rate_hz=rate_hz, lead=lead, half_duplex=half_duplex)
    if say is not None:
        diffs = report.differences()
        if diffs:
            say("the arm's own limits differ from the model's (the stricter is kept): "
                + "; ".join(str(d) for d in diffs))
        if report.heartbeats():
            say(f"heartbeats left on by an earlier tool: {report.heartbeat_bytes_per_s():.0f} bytes/s "
                "(counted in the bus budget; power-cycle the arm to clear them)")
        if budget.warning:
            say("warning: " + budget.warning)
    return report
