"""An emulator of the Alpha 5 on the serial protocol, over a pseudo-terminal, TCP or UDP.

Nobody on the project has an arm, so the bridge is built against this. It behaves as the
protocol documents say the arm does (the manufacturer's SDK, Reach-Robotics/reach_robotics_sdk:
"Reach System - Communication Protocol" V1.12.5 and Lite V1.11.2, ``bplprotocol/packetID.py``
and the example clients in ``bplprotocol/examples``):

- five devices, 0x01 (jaws, mm) and 0x02..0x05 (wrist, elbow, shoulder, base; radians), each
  answering REQUEST (to itself or to the broadcast id 0xFF) with one packet per id asked for:
  POSITION, VELOCITY, CURRENT, MODE, POSITION/VELOCITY/CURRENT_LIMITS ([max, min]),
  SERIAL_NUMBER, MODEL_NUMBER, DEVICE_ID, SOFTWARE_VERSION, HARDWARE_STATUS,
  INTERNAL_TEMPERATURE, VOLTAGE, HEARTBEAT_SET and HEARTBEAT_FREQUENCY;
- POSITION and VELOCITY setpoints switch the device into that mode and are followed with
  speed-limited dynamics: in position mode a proportional loop (``position_gain`` [1/s]) whose
  speed is capped at the rated speed and whose acceleration is capped at ``position_gain`` times
  the rated speed (full speed in one time constant, the least that never overshoots); in velocity
  mode the demand is clamped to the rated speed and the joint stops at its travel limits; that
  ideal loop is the default, and ``controller=MotorController()`` replaces it on the four rotary
  joints with a motor-like one (deadband with hysteresis, stiction; see :class:`MotorController`);
- an out-of-limit POSITION setpoint is ignored (the mode does not change either);
- MODE: STANDBY and DISABLE stop the joint (it decelerates and holds); POSITION holds where it
  is; VELOCITY starts at zero demand. In DISABLE every control packet is ignored until a MODE;
- HEARTBEAT_SET / HEARTBEAT_FREQUENCY: the device sends the named packets unasked at that rate;
- POSITION_LIMITS / VELOCITY_LIMITS with two floats set new [max, min] custom limits, which
  narrow the factory limits and never widen them (a value beyond the factory limit is cut to it);
  both ends of VELOCITY_LIMITS are honoured (max caps positive speeds, min negative ones);
- DISABLE and PASSIVE (0x26) ignore POSITION / VELOCITY / CURRENT packets; a MODE the device does
  not know is refused (the mode does not change);
- REQUEST is answered for its first 10 ids at most (the protocol's REQUEST holds 1 to 10);
- HEARTBEAT_SET reads back as 10 bytes (unused slots 0, as ``examples/set_heartbeat.py`` writes
  it); once a heartbeat runs it cannot be stopped (HEARTBEAT_FREQUENCY 0 or an empty
  HEARTBEAT_SET is ignored until power-up, i.e. a new emulator): the issue reports this as the
  manufacturer's statement, ``heartbeat_stoppable=True`` turns it off;
- DEVICE_TYPE (0x67) is answered (one byte, the emulator's own code: 1 linear, 2 rotary);
  SOFTWARE_VERSION reports a firmware version (3 bytes); SERIAL_NUMBER / MODEL_NUMBER (0x61,
  0x62), which the current protocol dropped, go unanswered with ``legacy_ids=False``;
- HARDWARE_STATUS (0x68, 4 bytes of fault flags) is sent unasked at 1 Hz while any flag is set
  (``Faults.hardware``);
- the base device's kinematics controller keeps out of its keep-out volumes (:mod:`.keepout`):
  KM_BOX_OBSTACLE_02..05 and KM_CYLINDER_OBSTACLE_02..05 are stored and read back as written; a
  step of the joints that would put a checked point of the arm (:func:`.keepout.arm_points`, its
  skeleton from the shoulder to the jaw tip) inside a volume is not taken: the rotary joints hold
  where they are (velocity 0), whatever the setpoint (position or velocity) and whether or not
  the host still talks. The flag KM_COLLISION_FLAG (1: a volume) and KM_COLLISION_COORDS (the
  point, mm) are answered to REQUEST, sent unasked once when the flag rises, and latched until
  the host writes KM_COLLISION_FLAG 0. A configuration already inside a volume when it is
  written may move (out, or further in: the emulator does not judge depth). KM_CONFIGURATION's
  ``obstacles`` byte 0 turns the volumes off (stored, read back). Self-collision is not emulated;
- POSITION_VELOCITY (0x0C, [position, velocity]) is a position setpoint whose velocity is fed
  forward in the position loop (``v = velocity + gain * error``, capped at the rated speed);
- the line has a real rate: 115200 baud, 10 bits a byte (start, 8 data, stop), so every byte takes
  86.8 us in each direction (full duplex); a packet is acted on when its last byte has arrived,
  and an answer reaches the host when its last byte has left. Heartbeats plus answers beyond the
  line rate queue up (and are dropped beyond 1 s of backlog), as on the arm.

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
from ..exceptions import PacketError
from . import keepout as K
from .protocol import (
    BROADCAST,
    IGNORING_MODES,
    MAX_REQUEST_IDS,
    Mode,
    Packet,
    PacketID,
    PacketReader,
    decode_floats,
    encode_floats,
    hardware_status_bytes,
)

_KNOWN_MODES = frozenset(int(m) for m in Mode)

#: No point of the arm is further than this from any joint axis [m] (the jaw tip is about 0.42 m
#: from the base axis): a joint step dq moves no point more than |dq| times this.
_REACH = 0.5
#: Largest integration step of the emulated dynamics [s].
MAX_STEP = 0.002
SOFTWARE_VERSION = (1, 12, 5)
MODEL_NUMBER = 5.0
SUPPLY_VOLTAGE = 24.0  # [V]
TEMPERATURE = 25.0  # [degC]
#: DEVICE_TYPE (0x67) answers: the emulator's own codes (the document's table is not readable here).
DEVICE_TYPE_LINEAR = 1
DEVICE_TYPE_ROTARY = 2
#: HARDWARE_STATUS is sent unasked at 1 Hz while any flag is set [s].
STATUS_PERIOD = 1.0
#: 115200 baud, 10 bits a byte (start, 8 data, stop) [bytes/s].
LINE_BYTES_PER_S = 115200 / 10
#: Answers waiting longer than this for the line are dropped (a device's transmit buffer) [s].
MAX_TX_BACKLOG = 1.0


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
        hardware: fault flags set at power-up, ``{device_id: ("encoder", ...)}`` (names in
            :data:`~.protocol.HARDWARE_STATUS_FLAGS`); 0xFF sets them on every device.
        position_reply: how POSITION answers are formed: "ok"; "long" (40 bytes: the position
            and nine more floats, a corruption the CRC-8 can miss); "nan"; "far" (10 rad beyond
            the travel).
        position_bias: ``{device_id: bias}`` [rad]: POSITION answers report the position plus
            ``bias`` while the device obeys setpoints in its true frame (feedback that lies).
        angle_offset: ``{device_id: offset}`` [rad]: the device's zero stop sits ``offset`` from
            the model's (its limits and power-up position shift by it). Rotary angles are reported
            as the older documents give them, 0..2 pi, so a joint just below 0 reads near 2 pi.
    """

    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    latency: float = 0.0
    stop_answering_after: float | None = None
    seed: int = 0
    hardware: dict | None = None
    position_reply: str = "ok"
    angle_offset: dict | None = None
    position_bias: dict | None = None

    def __post_init__(self) -> None:
        for name in ("drop_rate", "corrupt_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise BridgeError(f"fault {name} must be a probability in [0, 1], got {v!r}")
        if self.latency < 0:
            raise BridgeError(f"fault latency must be 0 or more seconds, got {self.latency!r}")
        if self.stop_answering_after is not None and self.stop_answering_after < 0:
            raise BridgeError(f"stop_answering_after must be 0 or more seconds, got {self.stop_answering_after!r}")
        if self.position_reply not in POSITION_REPLIES:
            raise BridgeError(f"position_reply must be one of {', '.join(POSITION_REPLIES)}, got {self.position_reply!r}")
        for dev, names in (self.hardware or {}).items():
            if dev not in (*P.DEVICE_IDS, P.JAW_DEVICE_ID, BROADCAST):
                raise BridgeError(f"hardware fault on device 0x{dev:02X}: the arm has devices 0x01..0x05 (0xFF: all)")
            try:
                hardware_status_bytes(*((names,) if isinstance(names, str) else names))
            except PacketError as e:
                raise BridgeError(str(e)) from e


POSITION_REPLIES = ("ok", "long", "nan", "far")


@dataclass(frozen=True)
class MotorController:
    """A position loop closer to a geared DC motor's than the ideal one (rotary joints only).

    The arm's firmware loop is not documented (the SDK gives only the POSITION / VELOCITY_LIMITS
    packets), so the values are assumptions, chosen as plausible for a small geared servo; the
    thesis's account of its arm ("the motors perpetually activate and deactivate" on small steps
    of reference, chapter 6) is what the deadband and the stiction stand for. In POSITION mode:

    - the speed command is ``gain * error``, capped at the joint's velocity limits in force and
      at ``sqrt(2 * accel * |error|)`` (the speed it can still stop from before the target), and
      the speed changes at most ``accel`` per second;
    - deadband with hysteresis: once ``|error| < deadband`` the motor switches off (the joint
      stops and holds); it switches on again only when ``|error| > restart``;
    - stiction: a command slower than ``stiction_speed`` does not move the joint, and a moving
      joint slower than that stops (friction); so the joint either stands or moves at that speed
      or faster.

    Attributes:
        gain: proportional gain of the position loop [1/s].
        accel: acceleration limit [rad/s^2].
        deadband: the motor switches off within this error [rad].
        restart: the motor switches on again beyond this error [rad] (>= deadband).
        stiction_speed: the slowest speed at which a joint moves [rad/s].
    """

    gain: float = 30.0
    accel: float = 10.0
    deadband: float = math.radians(0.2)
    restart: float = math.radians(0.5)
    stiction_speed: float = math.radians(2.0)

    def __post_init__(self) -> None:
        for name in ("gain", "accel"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise BridgeError(f"motor controller {name} must be a positive number, got {v!r}")
        for name in ("deadband", "restart", "stiction_speed"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise BridgeError(f"motor controller {name} must be 0 or more, got {v!r}")
        if self.restart < self.deadband:
            raise BridgeError(f"motor controller restart ({self.restart!r} rad) must be at least the deadband "
                              f"({self.deadband!r} rad): the motor switches on again beyond restart")


#: ``controller=`` names: "ideal" (the default proportional loop) or "motor" (:class:`MotorController()`).
CONTROLLERS = ("ideal", "motor")


def as_controller(controller) -> MotorController | None:
    """``None`` / "ideal" -> None (the ideal loop); "motor" -> MotorController(); a MotorController as is."""
    if controller is None or controller == "ideal":
        return None
    if controller == "motor":
        return MotorController()
    if isinstance(controller, MotorController):
        return controller
    raise BridgeError(f"controller must be one of {', '.join(CONTROLLERS)} or a MotorController, got {controller!r}")


@dataclass
class DeviceState:
    """One emulated device (mutable: it is the emulator's internal state). SI (jaws: mm)."""

    device_id: int
    position: float  # [rad] or [mm]
    pos_min: float  # the limits in force (custom, within the factory ones)
    pos_max: float
    v_max: float  # upper velocity limit in force [rad/s] or [mm/s] (rated speed at power-up)
    accel: float  # [rad/s^2] or [mm/s^2]
    mode: int = Mode.STANDBY
    target_position: float = 0.0
    target_velocity: float = 0.0
    velocity: float = 0.0
    heartbeat_ids: tuple[int, ...] = ()
    heartbeat_hz: int = 0
    next_heartbeat: float = math.inf
    v_min: float = math.nan  # lower velocity limit in force (negative); NaN: -v_max at power-up
    factory_pos_min: float = math.nan  # NaN: the power-up pos_min
    factory_pos_max: float = math.nan
    factory_v: float = math.nan  # the rated speed; NaN: the power-up v_max
    hardware_status: bytes = bytes(4)
    next_status: float = math.inf
    motor_off: bool = True  # MotorController: the motor switched off (at rest, or inside the deadband)
    feed_forward: float = 0.0  # POSITION_VELOCITY: the velocity fed forward in the position loop

    def __post_init__(self) -> None:
        if math.isnan(self.v_min):
            self.v_min = -self.v_max
        if math.isnan(self.factory_pos_min):
            self.factory_pos_min = self.pos_min
        if math.isnan(self.factory_pos_max):
            self.factory_pos_max = self.pos_max
        if math.isnan(self.factory_v):
            self.factory_v = self.v_max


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
    the unasked packets that are due. ``position_gain`` [1/s] is the position loop's gain;
    ``controller`` a :class:`MotorController` for the rotary joints (None: the ideal loop).
    """

    def __init__(
        self,
        devices: dict[int, DeviceState],
        *,
        position_gain: float = 10.0,
        now: float = 0.0,
        software_version: tuple[int, int, int] = SOFTWARE_VERSION,
        legacy_ids: bool = True,
        heartbeat_stoppable: bool = False,
        controller: MotorController | None = None,
    ) -> None:
        self.devices = devices
        self.position_gain = float(position_gain)
        #: The rotary joints' position loop: None the ideal one, else a :class:`MotorController`.
        self.controller = as_controller(controller)
        self._t = now
        self.software_version = tuple(int(x) for x in software_version)
        self.legacy_ids = bool(legacy_ids)
        self.heartbeat_stoppable = bool(heartbeat_stoppable)
        #: Packets ignored since power-up, by reason (for tests and the log).
        self.ignored: collections.Counter[str] = collections.Counter()
        #: How POSITION answers are formed (see :class:`Faults`).
        self.position_reply = "ok"
        # the kinematics controller (base device): its keep-out volumes, flag and configuration
        self.keepout: dict[int, object] = {pid: (K.EMPTY_BOX if pid in K.BOX_IDS else K.EMPTY_CYLINDER)
                                           for pid in K.VOLUME_IDS}
        self.keepout_raw: dict[int, bytes] = {pid: bytes(4 * (K.BOX_FLOATS if pid in K.BOX_IDS else K.CYLINDER_FLOATS))
                                              for pid in K.VOLUME_IDS}
        self.km_configuration = bytes((0, K.OBSTACLES_ON, 0, 0))
        #: "on"; "absent" (no kinematics controller: the packets go unanswered); "ignores" (answers,
        #: but never stores a volume: what an install must refuse).
        self.keepout_mode = "on"
        self.collision_flag = K.FLAG_CLEAR
        self.collision_point = np.zeros(3)
        #: Steps refused because they entered a volume (since power-up).
        self.blocked_steps = 0
        self._active = K.VolumeSet(())
        self._inside_now = False
        self._slack = self._moved = 0.0
        self._reports: list[Packet] = []
        self.position_bias: dict = {}  # fault injection: {device: rad} added to POSITION answers
        self.frozen: dict = {}  # fault injection: {device: position} POSITION answers repeat

    def set_hardware_status(self, device_id: int, data: bytes, now: float) -> None:
        """Set a device's HARDWARE_STATUS flags; while any is set it is sent unasked at 1 Hz."""
        d = self.devices[device_id]
        d.hardware_status = bytes(data)
        d.next_status = now if any(d.hardware_status) else math.inf

    def advance(self, now: float) -> None:
        """Integrate the dynamics up to ``now`` [s]."""
        dt_total = now - self._t
        if dt_total <= 0:
            return
        n = max(1, int(math.ceil(dt_total / MAX_STEP)))
        dt = dt_total / n
        if not self._active:
            for d in self.devices.values():
                for _ in range(n):
                    self._step(d, dt)
        else:
            rotary = [self.devices[dev] for dev in P.DEVICE_IDS]
            for _ in range(n):
                before = [(d.position, d.velocity) for d in rotary]
                for d in self.devices.values():
                    self._step(d, dt)
                if any(d.position != b[0] for d, b in zip(rotary, before)):
                    self._keep_out(rotary, before)
        self._t = now

    def _q(self) -> np.ndarray:
        return np.array([self.devices[dev].position for dev in P.DEVICE_IDS])

    def _keep_out(self, rotary, before) -> None:
        """Undo a step of the rotary joints that put the arm's skeleton inside a keep-out volume.

        Cheap while the arm is far: no point of the arm moves more than ``REACH`` times the joints'
        summed steps, so nothing is tested until those steps add up to the clearance last measured.
        """
        self._moved += sum(abs(d.position - b[0]) for d, b in zip(rotary, before)) * _REACH
        if self._moved < self._slack:
            return
        pts = K.arm_points(self._q())
        point = self._active.first_inside(pts)
        if point is None:
            self._inside_now = False
            self._slack, self._moved = self._active.clearance(pts), 0.0
            return
        if self._inside_now:  # already inside when the volumes came: not judged (see the docstring)
            return
        for d, (x, _v) in zip(rotary, before):
            d.position, d.velocity = x, 0.0
            d.motor_off = True
        self.blocked_steps += 1
        if self.collision_flag == K.FLAG_CLEAR:
            self.collision_flag = K.FLAG_VOLUME
            self.collision_point = point.copy()
            base = K.KINEMATICS_DEVICE
            self._reports += [Packet(base, PacketID.KM_COLLISION_FLAG, bytes((self.collision_flag,))),
                              Packet(base, PacketID.KM_COLLISION_COORDS, K.encode_collision_coords(self.collision_point))]

    def _update_keepout(self) -> None:
        on = self.km_configuration[1] != K.OBSTACLES_OFF
        self._active = K.VolumeSet(self.keepout.values() if on else ())
        self._slack, self._moved = 0.0, 0.0
        self._inside_now = bool(self._active) and self._active.first_inside(K.arm_points(self._q())) is not None

    def _step(self, d: DeviceState, dt: float) -> None:
        if self.controller is not None and d.device_id in P.DEVICE_IDS:
            if d.mode in (Mode.POSITION, Mode.POSITION_HOLD):
                self._motor_step(d, dt, self.controller)
                return
            d.motor_off = True  # out of position mode: the loop starts again from rest
        if d.mode in (Mode.POSITION, Mode.POSITION_HOLD):
            err = d.target_position - d.position
            # with accel >= gain * rated speed the proportional part's deceleration (gain * v) is
            # always feasible, so the joint never overshoots; the velocity limits in force cap it
            v_des = max(min(d.v_min, 0.0), min(max(d.v_max, 0.0), d.feed_forward + self.position_gain * err))
        elif d.mode in (Mode.VELOCITY, Mode.ZERO_VELOCITY):
            v_des = max(d.v_min, min(d.v_max, d.target_velocity))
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
        if d.position < d.factory_pos_min or d.position > d.factory_pos_max:  # the hard stop
            d.position = min(max(d.position, d.factory_pos_min), d.factory_pos_max)
            d.velocity = 0.0

    @staticmethod
    def _motor_step(d: DeviceState, dt: float, c: MotorController) -> None:
        """One step of :class:`MotorController`'s position loop (see there)."""
        err = d.target_position - d.position
        if d.motor_off and abs(err) > c.restart:
            d.motor_off = False
        elif not d.motor_off and abs(err) < c.deadband:
            d.motor_off = True
        if d.motor_off:
            v_des = 0.0
        else:
            v_des = math.copysign(min(c.gain * abs(err), math.sqrt(2 * c.accel * abs(err))), err)
            v_des = max(min(d.v_min, 0.0), min(max(d.v_max, 0.0), v_des))
            if abs(v_des) < c.stiction_speed:
                v_des = 0.0
        d.velocity += max(-c.accel * dt, min(c.accel * dt, v_des - d.velocity))
        if abs(d.velocity) < c.stiction_speed and abs(v_des) < c.stiction_speed:
            d.velocity = 0.0  # friction holds it: too slow to move
        d.position += d.velocity * dt
        if d.position < d.factory_pos_min or d.position > d.factory_pos_max:  # the hard stop
            d.position = min(max(d.position, d.factory_pos_min), d.factory_pos_max)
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
            if len(data) > MAX_REQUEST_IDS:
                self.ignored["request ids beyond 10"] += len(data) - MAX_REQUEST_IDS
            return [a for rid in data[:MAX_REQUEST_IDS] if (a := self._answer(d, rid)) is not None]
        control = pid in (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT, PacketID.RELATIVE_POSITION)
        if control and d.mode in IGNORING_MODES:
            self.ignored[f"control packet in {Mode(d.mode).name}"] += 1
        elif pid == PacketID.MODE and len(data) == 1:
            self._set_mode(d, data[0])
        elif pid == PacketID.POSITION and len(data) == 4:
            (x,) = decode_floats(data)
            if math.isfinite(x) and d.pos_min <= x <= d.pos_max:  # out-of-limit setpoints are ignored
                d.mode, d.target_position, d.feed_forward = Mode.POSITION, x, 0.0
            else:
                self.ignored["position setpoint outside the limits"] += 1
        elif pid == PacketID.VELOCITY and len(data) == 4:
            (v,) = decode_floats(data)
            if math.isfinite(v):
                d.mode, d.target_velocity = Mode.VELOCITY, max(d.v_min, min(d.v_max, v))  # clamped
        elif pid == PacketID.POSITION_VELOCITY and len(data) == 8:
            x, v = decode_floats(data)
            if math.isfinite(x) and math.isfinite(v) and d.pos_min <= x <= d.pos_max:
                d.mode, d.target_position = Mode.POSITION, x
                d.feed_forward = max(d.v_min, min(d.v_max, v))
            else:
                self.ignored["position-velocity setpoint outside the limits"] += 1
        elif d.device_id == K.KINEMATICS_DEVICE and pid in K.VOLUME_IDS and self.keepout_mode != "absent":
            if self.keepout_mode == "ignores":
                self.ignored["keep-out volume not stored"] += 1
                return []
            try:
                vol = K.decode_volume(pid, data)
            except PacketError:
                self.ignored["keep-out volume malformed"] += 1
            else:
                self.keepout[pid], self.keepout_raw[pid] = vol, bytes(data)
                self._update_keepout()
        elif d.device_id == K.KINEMATICS_DEVICE and pid == PacketID.KM_COLLISION_FLAG and len(data) == 1:
            if data[0] == K.FLAG_CLEAR:
                self.collision_flag = K.FLAG_CLEAR
        elif d.device_id == K.KINEMATICS_DEVICE and pid == PacketID.KM_CONFIGURATION and len(data) == 4:
            self.km_configuration = bytes(new if new != K.NO_CHANGE else old
                                          for new, old in zip(data, self.km_configuration))
            self._update_keepout()
        elif pid == PacketID.POSITION_LIMITS and len(data) == 8:
            hi, lo = decode_floats(data)
            # custom limits narrow the factory limits, never widen them
            hi, lo = min(hi, d.factory_pos_max), max(lo, d.factory_pos_min)
            if math.isfinite(hi) and math.isfinite(lo) and lo < hi:
                d.pos_max, d.pos_min = hi, lo
            else:
                self.ignored["position limits not a range"] += 1
        elif pid == PacketID.VELOCITY_LIMITS and len(data) == 8:
            hi, lo = decode_floats(data)
            hi, lo = min(hi, d.factory_v), max(lo, -d.factory_v)
            if math.isfinite(hi) and math.isfinite(lo) and lo < hi:
                d.v_max, d.v_min = hi, lo
            else:
                self.ignored["velocity limits not a range"] += 1
        elif pid == PacketID.HEARTBEAT_SET and len(data) <= MAX_REQUEST_IDS:
            ids = tuple(b for b in data if b)  # 0 marks an unused slot
            if not ids and self._heartbeat_running(d) and not self.heartbeat_stoppable:
                self.ignored["heartbeat stop"] += 1
            else:
                d.heartbeat_ids = ids
        elif pid == PacketID.HEARTBEAT_FREQUENCY and len(data) == 1:
            if data[0] == 0 and self._heartbeat_running(d) and not self.heartbeat_stoppable:
                self.ignored["heartbeat stop"] += 1
            else:
                d.heartbeat_hz = data[0]
                d.next_heartbeat = now + 1.0 / d.heartbeat_hz if d.heartbeat_hz else math.inf
        return []

    @staticmethod
    def _heartbeat_running(d: DeviceState) -> bool:
        return bool(d.heartbeat_hz and d.heartbeat_ids)

    def _set_mode(self, d: DeviceState, mode: int) -> None:
        if mode not in _KNOWN_MODES:  # refused: the device stays in its mode
            self.ignored["unknown mode"] += 1
            return
        d.feed_forward = 0.0
        if mode in (Mode.POSITION, Mode.POSITION_HOLD):
            d.target_position = d.position
        elif mode in (Mode.VELOCITY, Mode.ZERO_VELOCITY):
            d.target_velocity = 0.0
        d.mode = mode

    def _answer(self, d: DeviceState, rid: int) -> Packet | None:
        dev = d.device_id
        floats = {
            PacketID.POSITION: (d.position,),
            PacketID.VELOCITY: (d.velocity,),
            PacketID.CURRENT: (150.0 + 1500.0 * abs(d.velocity) / d.factory_v,),
            PacketID.POSITION_LIMITS: (d.pos_max, d.pos_min),
            PacketID.VELOCITY_LIMITS: (d.v_max, d.v_min),
            PacketID.CURRENT_LIMITS: (2000.0, -2000.0),
            PacketID.INTERNAL_TEMPERATURE: (TEMPERATURE,),
            PacketID.VOLTAGE: (SUPPLY_VOLTAGE,),
        }
        if self.legacy_ids:  # dropped from the current protocol document
            floats[PacketID.SERIAL_NUMBER] = (float(1000 + dev),)
            floats[PacketID.MODEL_NUMBER] = (MODEL_NUMBER,)
        if rid == PacketID.POSITION and self.position_reply != "ok":
            x = d.position
            bad = {"long": (x, *([0.0] * 9)), "nan": (math.nan,), "far": (d.factory_pos_max + 10.0,)}
            return Packet(dev, rid, encode_floats(*bad[self.position_reply]))
        if rid == PacketID.POSITION:  # fault injection: feedback that lies (biased) or stops changing (frozen)
            x = self.frozen.get(dev, d.position + self.position_bias.get(dev, 0.0))
            floats[rid] = (x,)
        if rid == PacketID.POSITION and dev != P.JAW_DEVICE_ID and floats[rid][0] < 0:
            floats[rid] = (floats[rid][0] + 2 * math.pi,)  # rotary angles are reported as 0..2 pi
        if rid in floats:
            return Packet(dev, rid, encode_floats(*floats[rid]))
        raw = {
            PacketID.MODE: bytes((int(d.mode),)),
            PacketID.DEVICE_ID: bytes((dev,)),
            PacketID.DEVICE_TYPE: bytes((DEVICE_TYPE_LINEAR if dev == P.JAW_DEVICE_ID else DEVICE_TYPE_ROTARY,)),
            PacketID.SOFTWARE_VERSION: bytes(self.software_version),
            PacketID.HARDWARE_STATUS: d.hardware_status,
            PacketID.HEARTBEAT_SET: bytes(d.heartbeat_ids) + bytes(MAX_REQUEST_IDS - len(d.heartbeat_ids)),
            PacketID.HEARTBEAT_FREQUENCY: bytes((d.heartbeat_hz,)),
        }
        if dev == K.KINEMATICS_DEVICE and self.keepout_mode != "absent":
            raw.update(self.keepout_raw)
            raw[PacketID.KM_COLLISION_FLAG] = bytes((self.collision_flag,))
            raw[PacketID.KM_COLLISION_COORDS] = K.encode_collision_coords(self.collision_point)
            raw[PacketID.KM_CONFIGURATION] = self.km_configuration
        if rid in raw:
            return Packet(dev, rid, raw[rid])
        return None  # an id the device does not know: no answer

    def next_heartbeat(self) -> float:
        if self._reports:
            return self._t
        return min((min(d.next_heartbeat, d.next_status) for d in self.devices.values()), default=math.inf)

    def heartbeats(self, now: float) -> list[Packet]:
        """The unasked packets due by ``now``: heartbeats, and HARDWARE_STATUS at 1 Hz while a flag is set."""
        out: list[Packet] = []
        if self._reports:
            out += self._reports
            self._reports = []
        for d in self.devices.values():
            if d.heartbeat_hz and d.heartbeat_ids and now >= d.next_heartbeat:
                self.advance(now)
                out.extend(a for rid in d.heartbeat_ids if (a := self._answer(d, rid)) is not None)
                d.next_heartbeat = max(d.next_heartbeat + 1.0 / d.heartbeat_hz, now)
            if any(d.hardware_status) and now >= d.next_status:
                out.append(Packet(d.device_id, PacketID.HARDWARE_STATUS, d.hardware_status))
                d.next_status = max(d.next_status + STATUS_PERIOD, now)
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


class _UdpLink:
    """A UDP socket (``udp://host:port``, the maker's Ethernet link): each datagram carries whole
    frames (COBS + 0x00, as on serial); answers go to whoever sent the last datagram."""

    def __init__(self, host: str, port: int) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self.host, self.port = self._sock.getsockname()[:2]
        self.path = f"udp://{self.host}:{self.port}"
        self._peer = None

    def read(self, timeout: float) -> bytes:
        r, _, _ = select.select([self._sock], [], [], max(0.0, timeout))
        if not r:
            return b""
        try:
            data, self._peer = self._sock.recvfrom(65535)
        except (BlockingIOError, OSError):
            return b""
        return data

    def write(self, data: bytes) -> None:
        if self._peer is not None:
            try:
                self._sock.sendto(data, self._peer)
            except OSError:
                pass  # lost, as a datagram may be

    def close(self) -> None:
        self._sock.close()


# --- the emulator -----------------------------------------------------------------------------


@dataclass
class _Outgoing:
    due: float  # when its last byte has left [s]
    packet: Packet
    duration: float  # its time on the line [s]


class Emulator:
    """The arm on a pseudo-terminal, a TCP or a UDP port, served by a thread.

    ::

        with Emulator(initial_q=q0) as emu:
            path = emu.start_pty()          # or start_tcp(0) -> "socket://127.0.0.1:PORT", start_udp(0) -> "udp://..."
            ...                             # Transport(path) talks to it

    Args:
        initial_q: joint angles at power-up [rad] (default mid-travel).
        faults: what to inject (:class:`Faults`).
        log_path: if given, every received packet is appended there as a JSON line
            ``{"t": s, "event": "rx", "device": id, "packet": name, "data": [...]}``, plus
            ``{"event": "muted"}`` when it stops answering; flushed line by line.
        position_gain: the emulated position loop's gain [1/s].
        position_limits: custom position limits at power-up, ``{device_id: (min, max)}`` [rad]
            (jaws: mm), applied as a POSITION_LIMITS packet would be (narrowing only).
        velocity_limits: custom velocity limits at power-up, ``{device_id: (min, max)}`` [rad/s].
        heartbeats: heartbeats running at power-up (left on by an earlier tool),
            ``{device_id: (hz, (packet_id, ...))}``.
        line_rate: bytes take their time on the line (``baud``, 10 bits a byte); False: instant.
        baud: the line's rate [bit/s] (the arm's 115200 by default; lower for a slow bus, e.g. a
            half-duplex RS-485 adapter at 19200 baud).
        legacy_ids: answer SERIAL_NUMBER and MODEL_NUMBER (dropped by the current protocol).
        software_version: the firmware version SOFTWARE_VERSION reports.
        heartbeat_stoppable: let HEARTBEAT_FREQUENCY 0 stop a running heartbeat.
        controller: the rotary joints' position loop: "ideal" or None (the proportional loop of
            ``position_gain``, the default), "motor" or a :class:`MotorController` (deadband with
            hysteresis, stiction; ``position_gain`` then applies to the jaws only).
        keepout: the kinematics controller's keep-out volumes: "on" (honoured), "absent" (not
            answered, as an arm without the controller), "ignores" (answered, never stored).
    """

    def __init__(
        self,
        initial_q=None,
        *,
        faults: Faults | None = None,
        log_path: str | Path | None = None,
        position_gain: float = 10.0,
        position_limits: dict | None = None,
        velocity_limits: dict | None = None,
        heartbeats: dict | None = None,
        line_rate: bool = True,
        baud: float = 115200.0,
        legacy_ids: bool = True,
        software_version: tuple[int, int, int] = SOFTWARE_VERSION,
        heartbeat_stoppable: bool = False,
        controller: MotorController | str | None = None,
        keepout: str = "on",
    ) -> None:
        if keepout not in ("on", "absent", "ignores"):
            raise BridgeError(f"keepout must be 'on', 'absent' or 'ignores', got {keepout!r}")
        self.faults = faults or Faults()
        self._t0 = time.monotonic()
        if not (math.isfinite(position_gain) and position_gain > 0):
            raise BridgeError(f"position_gain must be a positive number [1/s], got {position_gain!r}")
        if len(software_version) != 3 or not all(0 <= int(x) <= 255 for x in software_version):
            raise BridgeError(f"software_version is 3 numbers 0..255, got {software_version!r}")
        self.model = ArmModel(default_devices(initial_q, position_gain=position_gain),
                              position_gain=position_gain, now=self._t0, software_version=software_version,
                              legacy_ids=legacy_ids, heartbeat_stoppable=heartbeat_stoppable,
                              controller=as_controller(controller))
        self.model.position_reply = self.faults.position_reply
        self.model.keepout_mode = keepout
        self.model.position_bias = {int(k): float(v) for k, v in (self.faults.position_bias or {}).items()}
        self.line_rate = bool(line_rate)
        if not (math.isfinite(baud) and baud > 0):
            raise BridgeError(f"baud must be a positive number of bits per second, got {baud!r}")
        self.baud = float(baud)
        self._byte_time = 10.0 / self.baud if line_rate else 0.0
        self._rx_free = self._tx_free = self._t0  # when the line in each direction is next idle
        #: Answers dropped because the line was saturated for longer than MAX_TX_BACKLOG.
        self.tx_dropped = 0
        self._configure(position_limits, velocity_limits, heartbeats)
        self._rng = np.random.default_rng(self.faults.seed)
        self._reader = PacketReader()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._link = None
        self._queue: list[_Outgoing] = []
        self._pending: collections.deque[tuple[float, Packet]] = collections.deque()  # control packets on the line
        self._first_setpoint: float | None = None
        self.muted = False
        #: Every byte received from the host, as it came off the line (the last 1 MB).
        self.raw_received = bytearray()
        #: The last 100000 received packets: (time since start [s], packet).
        self.received: collections.deque[tuple[float, Packet]] = collections.deque(maxlen=100_000)
        self._log = open(log_path, "a", buffering=1) if log_path else None

    def _configure(self, position_limits, velocity_limits, heartbeats) -> None:
        """Power-up settings, applied through the same packet handling as on the line."""
        from .protocol import heartbeat_frequency_packet, heartbeat_set_packet, limits_packet

        devs = self.model.devices
        for what, table, pid in (("position_limits", position_limits, PacketID.POSITION_LIMITS),
                                 ("velocity_limits", velocity_limits, PacketID.VELOCITY_LIMITS)):
            for dev, pair in (table or {}).items():
                if dev not in devs:
                    raise BridgeError(f"{what} for device 0x{dev:02X}: the arm has devices 0x01..0x05")
                lo, hi = (float(x) for x in pair)
                if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                    raise BridgeError(f"{what} for device 0x{dev:02X} must be (min, max) with min < max, got {pair!r}")
                self.model.handle(limits_packet(dev, pid, hi, lo), self._t0)
        for dev, (hz, ids) in (heartbeats or {}).items():
            if dev not in devs:
                raise BridgeError(f"heartbeat for device 0x{dev:02X}: the arm has devices 0x01..0x05")
            try:
                self.model.handle(heartbeat_set_packet(dev, *ids), self._t0)
                self.model.handle(heartbeat_frequency_packet(dev, int(hz)), self._t0)
            except PacketError as e:
                raise BridgeError(f"heartbeat for device 0x{dev:02X}: {e}") from e
        for dev, off in (self.faults.angle_offset or {}).items():
            if dev not in P.DEVICE_IDS or not math.isfinite(off):
                raise BridgeError(f"angle_offset for device 0x{dev:02X}: a finite offset [rad] on a rotary joint 0x02..0x05")
            d = devs[dev]
            for f in ("position", "target_position", "pos_min", "pos_max", "factory_pos_min", "factory_pos_max"):
                setattr(d, f, getattr(d, f) + off)
        for dev, names in (self.faults.hardware or {}).items():
            names = (names,) if isinstance(names, str) else tuple(names)
            for d in (devs if dev == BROADCAST else (dev,)):
                self.model.set_hardware_status(d, hardware_status_bytes(*names), self._t0)

    def set_latency(self, latency: float) -> None:
        """From now on every answer leaves ``latency`` [s] late (a reply latency that grows mid-run)."""
        import dataclasses

        with self._lock:
            self.faults = dataclasses.replace(self.faults, latency=float(latency))  # validated by Faults

    def freeze_feedback(self, frozen: bool = True) -> None:
        """From now on every POSITION answer repeats the position of this moment (frozen feedback;
        the devices still obey what they receive); ``False`` unfreezes."""
        with self._lock:
            now = time.monotonic()
            self.model.advance(now)
            self.model.frozen = {d: dev.position for d, dev in self.model.devices.items()} if frozen else {}

    def set_fault(self, device_id: int, *names: str) -> None:
        """Set (or with no names, clear) a device's HARDWARE_STATUS flags now."""
        with self._lock:
            self.model.set_hardware_status(device_id, hardware_status_bytes(*names), time.monotonic())

    # --- life cycle ----------------------------------------------------------------------------

    def start_pty(self) -> str:
        """Serve on a new pseudo-terminal; returns the path a client opens."""
        return self._start(_PtyLink())

    def start_tcp(self, port: int = 0, host: str = "127.0.0.1") -> str:
        """Serve on a TCP port (0: any free one); returns the ``socket://host:port`` URL."""
        link = _TcpLink(host, port)
        link.on_disconnect = self._reader.reset
        return self._start(link)

    def start_udp(self, port: int = 0, host: str = "127.0.0.1") -> str:
        """Serve on a UDP port (0: any free one); returns the ``udp://host:port`` URL for Transport."""
        return self._start(_UdpLink(host, port))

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
        return self.timed_state(device_id)[1]

    def timed_state(self, device_id: int) -> tuple[float, DeviceState]:
        """``(t, state)``: a copy of one device's state and the ``time.monotonic()`` it holds at.

        A speed measured from two of these is exact however late the caller's thread runs; one
        measured from :meth:`state` and the caller's own clock is not (the thread may be descheduled
        between the two).
        """
        with self._lock:
            now = time.monotonic()
            self.model.advance(now)
            d = self.model.devices[device_id]
            return now, DeviceState(**{f: getattr(d, f) for f in d.__dataclass_fields__})

    def joint_positions(self) -> np.ndarray:
        """The four planning joints' positions now [rad]."""
        return np.array([self.state(d).position for d in P.DEVICE_IDS])

    # --- serving -----------------------------------------------------------------------------------

    def _serve(self) -> None:
        link = self._link
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                due = min([o.due for o in self._queue] + [self.model.next_heartbeat(), now + 0.05]
                          + ([self._pending[0][0]] if self._pending else []))
            chunk = link.read(min(0.05, max(0.0, due - now)))
            now = time.monotonic()
            with self._lock:
                if chunk:
                    self._arrive(chunk, now)
                while self._pending and self._pending[0][0] <= now:
                    t_arrive, p = self._pending.popleft()
                    self._receive(p, t_arrive, t_arrive)
                self._check_mute(now)
                if self.model._active:  # keep the volumes' watch going while nobody talks to the arm
                    self.model.advance(now)
                for a in self.model.heartbeats(now):
                    self._enqueue(a, now)
                ready = [o for o in self._queue if o.due <= now]
                self._queue = [o for o in self._queue if o.due > now]
                wire = [self._transmit(o, now) for o in ready]
            for data in wire:
                if data:
                    link.write(data)

    def _arrive(self, chunk: bytes, now: float) -> None:  # lock held
        """Bytes written by the host: each takes its time on the line; a frame counts when its 0x00 has.

        A control packet acts at the time its last byte comes off the line. A REQUEST is answered
        in the line's time slots after that moment, and each answer's contents are taken as its
        first byte leaves (see :meth:`_transmit`): the emulator's own wake-up delays on a busy
        machine then shift an answer's contents and its arrival together, as on the arm.
        """
        start = max(now, self._rx_free)
        i = 0
        while i < len(chunk):
            j = chunk.find(b"\x00", i)
            j = len(chunk) - 1 if j < 0 else j
            t_done = start + (j + 1) * self._byte_time
            for p in self._reader.feed(chunk[i:j + 1]):
                if p.packet_id == PacketID.REQUEST or t_done <= now or not self.line_rate:
                    self._receive(p, t_done, min(t_done, now))
                else:
                    self._pending.append((t_done, p))
            i = j + 1
        self._rx_free = start + len(chunk) * self._byte_time
        self.raw_received += chunk
        if len(self.raw_received) > 1 << 20:
            del self.raw_received[: len(self.raw_received) - (1 << 20)]

    def _receive(self, p: Packet, now: float, handle_at: float | None = None) -> None:  # lock held
        """``p`` arrived at ``now`` (its last byte off the line); the model takes it at ``handle_at``."""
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
        for a in self.model.handle(p, now if handle_at is None else handle_at):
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
        f = self.faults
        start = max(now + f.latency, self._tx_free)
        if start - now > MAX_TX_BACKLOG:  # the line has been saturated for a second: dropped
            self.tx_dropped += 1
            return
        duration = len(p.encode()) * self._byte_time  # COBS: the length does not depend on the values
        self._tx_free = start + duration
        self._queue.append(_Outgoing(self._tx_free, p, duration))

    def _transmit(self, o: _Outgoing, now: float) -> bytes:  # lock held
        """The bytes of an answer as it goes out: its contents as of when its first byte left."""
        if self.muted:
            return b""
        p = o.packet
        if p.device_id in self.model.devices:
            self.model.advance(now - o.duration)
            p = self.model._answer(self.model.devices[p.device_id], p.packet_id) or p
        data = bytearray(p.encode())
        f = self.faults
        if f.corrupt_rate > 0:
            hit = self._rng.random(len(data)) < f.corrupt_rate
            for i in np.flatnonzero(hit):
                data[i] ^= int(self._rng.integers(1, 256))
        if f.drop_rate > 0:
            keep = self._rng.random(len(data)) >= f.drop_rate
            data = bytearray(b for b, k in zip(data, keep) if k)
        return bytes(data)


_FLOAT_PACKETS = {
    PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT, PacketID.RELATIVE_POSITION, PacketID.POSITION_LIMITS,
    PacketID.VELOCITY_LIMITS, PacketID.CURRENT_LIMITS, PacketID.SERIAL_NUMBER, PacketID.MODEL_NUMBER,
    PacketID.INTERNAL_TEMPERATURE, PacketID.VOLTAGE, PacketID.KM_END_POS, PacketID.POSITION_VELOCITY,
    PacketID.KM_COLLISION_COORDS, *K.VOLUME_IDS,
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
