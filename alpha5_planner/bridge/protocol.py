"""The Reach serial protocol (version 1): packets to bytes and back, with no I/O.

A packet before byte stuffing is ``DATA... | PACKET_ID | DEVICE_ID | LENGTH | CRC8`` where
``LENGTH = len(DATA) + 4`` and the CRC-8 (polynomial 0x4D, reflected, init 0, final XOR 0xFF;
``crcmod.mkCrcFun(0x14D, initCrc=0xFF, xorOut=0xFF)``) covers DATA..LENGTH. The whole packet is
COBS-encoded (the ``cobs`` library) and followed by one 0x00 terminator. At most 64 bytes
before stuffing, so at most 60 bytes of DATA. Floats are IEEE-754 float32, little-endian.

Published example (the Reach serial protocol document's worked example): POSITION 4.123 to device 0x01 is
``09 9E EF 83 40 03 01 08 B8 00``; the tests check it and the REQUEST example byte for byte.

:func:`encode_packet` and :func:`decode_packet` work on one frame and raise the project's
:class:`~alpha5_planner.exceptions.ProtocolError` family; :class:`PacketReader` takes bytes as
they arrive, in any split, and never raises: it skips garbage and corrupted frames and counts them.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

import crcmod
from cobs import cobs

from ..exceptions import CobsError, CrcError, LengthError, PacketError

TERMINATOR = b"\x00"
#: Footer bytes after DATA: packet id, device id, length, CRC.
FOOTER_SIZE = 4
#: Largest packet before byte stuffing, footer included [bytes].
MAX_PACKET_SIZE = 64
MAX_DATA_SIZE = MAX_PACKET_SIZE - FOOTER_SIZE
#: Largest COBS-encoded packet (one overhead byte per 254), terminator excluded [bytes].
MAX_FRAME_SIZE = MAX_PACKET_SIZE + 1
#: Bit 7 of LENGTH marks a version-2 packet (16-bit ids), which this codec does not speak.
VERSION2_FLAG = 0x80
#: The broadcast device id: every device acts on the packet.
BROADCAST = 0xFF
#: A REQUEST asks for 1 to 10 packet ids.
MAX_REQUEST_IDS = 10

_crc8 = crcmod.mkCrcFun(0x14D, initCrc=0xFF, xorOut=0xFF)  # reflected by default


def crc8(data: bytes) -> int:
    """The Reach CRC-8 of ``data`` (check value of b"123456789" is 0x7B)."""
    return _crc8(bytes(data))


class PacketID(enum.IntEnum):
    """Packet ids used by this project (version 1)."""

    MODE = 0x01
    VELOCITY = 0x02
    POSITION = 0x03
    CURRENT = 0x05
    RELATIVE_POSITION = 0x0E
    POSITION_LIMITS = 0x10
    VELOCITY_LIMITS = 0x11
    CURRENT_LIMITS = 0x12
    REQUEST = 0x60
    SERIAL_NUMBER = 0x61
    MODEL_NUMBER = 0x62
    DEVICE_ID = 0x64
    INTERNAL_TEMPERATURE = 0x66
    DEVICE_TYPE = 0x67
    HARDWARE_STATUS = 0x68
    SOFTWARE_VERSION = 0x6C
    VOLTAGE = 0x90
    HEARTBEAT_SET = 0x91
    HEARTBEAT_FREQUENCY = 0x92
    KM_END_POS = 0xA1
    #: [position, velocity] setpoint (2 floats; the layout is this project's reading, see keepout.py).
    POSITION_VELOCITY = 0x0C
    #: The base device's kinematics controller (see :mod:`.keepout`): configuration, keep-out
    #: volumes, the collision flag and where the collision was.
    KM_CONFIGURATION = 0xA0
    KM_BOX_OBSTACLE_02 = 0xA5
    KM_BOX_OBSTACLE_03 = 0xA6
    KM_BOX_OBSTACLE_04 = 0xA7
    KM_BOX_OBSTACLE_05 = 0xA8
    KM_CYLINDER_OBSTACLE_02 = 0xAB
    KM_CYLINDER_OBSTACLE_03 = 0xAC
    KM_CYLINDER_OBSTACLE_04 = 0xAD
    KM_CYLINDER_OBSTACLE_05 = 0xAE
    KM_COLLISION_FLAG = 0xAF
    KM_FLOAT_PARAMETERS = 0xB0
    KM_COLLISION_COORDS = 0xB1


class Mode(enum.IntEnum):
    """Device modes (the MODE packet's byte).

    0x00..0x04 are in every protocol document (Lite V1.11.2 and V1.12.5, "MODE"); the newer
    document adds ZERO_VELOCITY 0x15, POSITION_HOLD 0x1D and PASSIVE 0x26 (in PASSIVE, as in
    DISABLE, the device ignores control packets).
    """

    STANDBY = 0x00
    DISABLE = 0x01
    POSITION = 0x02
    VELOCITY = 0x03
    CURRENT = 0x04
    ZERO_VELOCITY = 0x15
    POSITION_HOLD = 0x1D
    PASSIVE = 0x26


#: Modes in which a device ignores POSITION / VELOCITY / CURRENT packets.
IGNORING_MODES = frozenset({Mode.DISABLE, Mode.PASSIVE})

#: HARDWARE_STATUS (0x68) is 4 bytes of fault flags, sent unasked at 1 Hz while any is set.
#: The bit assignment below is this project's: the SDK's documents that define it are PDFs this
#: project could not read as text, so the names are the project's and ``docs/hardware-day.md``
#: lists confirming them as an open point. Any set bit, named or not, counts as a fault.
HARDWARE_STATUS_FLAGS: dict[tuple[int, int], str] = {
    (0, 0): "encoder",          # encoder position error / not detected
    (0, 1): "overcurrent",      # motor over current
    (0, 2): "overtemperature",  # internal over temperature
    (0, 3): "motor_driver",     # motor driver fault
    (0, 4): "undervoltage",
    (0, 5): "overvoltage",
    (0, 6): "humidity",         # water ingress
    (0, 7): "comms",            # serial / CRC errors seen by the device
    (1, 0): "motor_not_connected",
    (1, 1): "device_id_conflict",
    (1, 2): "flash",            # settings could not be read
}
FAULT_NAMES: dict[str, tuple[int, int]] = {v: k for k, v in HARDWARE_STATUS_FLAGS.items()}


def hardware_status_flags(data: bytes) -> tuple[str, ...]:
    """The names of the flags set in a HARDWARE_STATUS payload (unnamed bits as ``byteN.bitM``).

    A payload that is not 4 bytes is itself reported as ``malformed(N bytes)``.
    """
    data = bytes(data)
    out = [] if len(data) == 4 else [f"malformed({len(data)} bytes)"]
    for i, byte in enumerate(data[:4]):
        for b in range(8):
            if byte >> b & 1:
                out.append(HARDWARE_STATUS_FLAGS.get((i, b), f"byte{i}.bit{b}"))
    return tuple(out)


def hardware_status_bytes(*names: str) -> bytes:
    """The 4-byte HARDWARE_STATUS payload with the named flags set (see HARDWARE_STATUS_FLAGS)."""
    data = bytearray(4)
    for n in names:
        if n not in FAULT_NAMES:
            raise PacketError(f"unknown hardware fault {n!r}; known: {', '.join(sorted(FAULT_NAMES))}")
        i, b = FAULT_NAMES[n]
        data[i] |= 1 << b
    return bytes(data)


def _name(packet_id: int) -> str:
    try:
        return PacketID(packet_id).name
    except ValueError:
        return f"0x{packet_id:02X}"


@dataclass(frozen=True)
class Packet:
    """One decoded packet.

    Attributes:
        device_id: the device it is for (or from), 0..255 (0xFF = broadcast).
        packet_id: what it carries, 0..255 (see :class:`PacketID`).
        data: the payload, 0..60 bytes.
    """

    device_id: int
    packet_id: int
    data: bytes = b""

    def __post_init__(self) -> None:
        _check_ids(self.device_id, self.packet_id)
        object.__setattr__(self, "data", bytes(self.data))
        if len(self.data) > MAX_DATA_SIZE:
            raise PacketError(f"payload of {len(self.data)} bytes is too long; at most {MAX_DATA_SIZE} allowed")

    def encode(self) -> bytes:
        """The wire bytes, terminator included."""
        return encode_packet(self.device_id, self.packet_id, self.data)

    def floats(self) -> tuple[float, ...]:
        """The payload read as little-endian float32 values."""
        return decode_floats(self.data)

    def __repr__(self) -> str:
        return f"Packet(device=0x{self.device_id:02X}, {_name(self.packet_id)}, data={self.data.hex(' ')!r})"


def _check_ids(device_id: int, packet_id: int) -> None:
    for name, v in (("device id", device_id), ("packet id", packet_id)):
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= 0xFF:
            raise PacketError(f"{name} must be an integer 0..255 (version-1 packets), got {v!r}")


def encode_packet(device_id: int, packet_id: int, data: bytes = b"") -> bytes:
    """The wire bytes of one packet: COBS(DATA, PACKET_ID, DEVICE_ID, LENGTH, CRC8) + 0x00."""
    _check_ids(device_id, packet_id)
    data = bytes(data)
    if len(data) > MAX_DATA_SIZE:
        raise PacketError(f"payload of {len(data)} bytes is too long; at most {MAX_DATA_SIZE} allowed")
    body = data + bytes((packet_id, device_id, len(data) + FOOTER_SIZE))
    return cobs.encode(body + bytes((crc8(body),))) + TERMINATOR


def decode_packet(frame: bytes) -> Packet:
    """Decode one frame (with or without its 0x00 terminator).

    Raises CobsError (bad byte stuffing, or a 0x00 inside the frame), LengthError (LENGTH does
    not match, the packet is shorter than its footer or longer than 64 bytes, or it is a
    version-2 packet) or CrcError.
    """
    frame = bytes(frame)
    if frame.endswith(TERMINATOR):
        frame = frame[:-1]
    if not frame:
        raise LengthError("empty frame; a packet has at least the 4 footer bytes")
    if len(frame) > MAX_FRAME_SIZE:
        raise LengthError(f"frame of {len(frame)} bytes is too long; at most {MAX_FRAME_SIZE} allowed")
    try:
        raw = cobs.decode(frame)
    except cobs.DecodeError as e:
        raise CobsError(f"invalid COBS frame {frame.hex(' ')}: {e}") from e
    if len(raw) < FOOTER_SIZE:
        raise LengthError(f"packet of {len(raw)} bytes is shorter than its {FOOTER_SIZE}-byte footer")
    if len(raw) > MAX_PACKET_SIZE:
        raise LengthError(f"packet of {len(raw)} bytes is too long; at most {MAX_PACKET_SIZE} allowed")
    length = raw[-2]
    if length & VERSION2_FLAG:
        raise LengthError(f"LENGTH 0x{length:02X} flags a version-2 packet; only version 1 is supported")
    if length != len(raw):
        raise LengthError(f"LENGTH byte says {length} but the packet has {len(raw)} bytes")
    expected = crc8(raw[:-1])
    if raw[-1] != expected:
        raise CrcError(f"CRC 0x{raw[-1]:02X} does not match the contents (expected 0x{expected:02X})")
    return Packet(device_id=raw[-3], packet_id=raw[-4], data=raw[:-4])


@dataclass(frozen=True)
class ReaderStats:
    """What a :class:`PacketReader` has seen so far (counts)."""

    packets: int = 0
    cobs_errors: int = 0
    length_errors: int = 0
    crc_errors: int = 0
    overflows: int = 0  # runs of more than MAX_FRAME_SIZE bytes with no terminator

    @property
    def rejected(self) -> int:
        """Frames skipped for any reason."""
        return self.cobs_errors + self.length_errors + self.crc_errors + self.overflows


class PacketReader:
    """Packets from a byte stream that arrives in arbitrary pieces.

    ``feed(chunk)`` returns the packets completed by ``chunk``. Bytes before the first terminator
    (joining mid-stream), corrupted frames and over-long runs without a terminator are skipped and
    counted in :attr:`stats`; ``feed`` never raises on bad input. Holds at most one frame's bytes.
    Not thread-safe: one reader per stream.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self._counts = {"packets": 0, "cobs_errors": 0, "length_errors": 0, "crc_errors": 0, "overflows": 0}

    @property
    def stats(self) -> ReaderStats:
        return ReaderStats(**self._counts)

    def reset(self) -> None:
        """Forget any partial frame (the counts are kept)."""
        self._buf.clear()
        self._discarding = False

    def feed(self, chunk: bytes) -> list[Packet]:
        out: list[Packet] = []
        chunk = bytes(chunk)
        start = 0
        while True:
            end = chunk.find(TERMINATOR, start)
            if end < 0:
                break
            if self._discarding:
                self._discarding = False
            else:
                self._buf += chunk[start:end]
                if self._buf:
                    self._take(bytes(self._buf), out)
            self._buf.clear()
            start = end + 1
        if not self._discarding:
            self._buf += chunk[start:]
            if len(self._buf) > MAX_FRAME_SIZE:
                self._buf.clear()
                self._discarding = True
                self._counts["overflows"] += 1
        return out

    def _take(self, frame: bytes, out: list[Packet]) -> None:
        try:
            out.append(decode_packet(frame))
        except CobsError:
            self._counts["cobs_errors"] += 1
        except LengthError:
            self._counts["length_errors"] += 1
        except CrcError:
            self._counts["crc_errors"] += 1
        else:
            self._counts["packets"] += 1


# --- payload helpers -----------------------------------------------------------------------------


def encode_floats(*values: float) -> bytes:
    """Little-endian float32 values, concatenated."""
    try:
        return struct.pack(f"<{len(values)}f", *values)
    except (struct.error, OverflowError) as e:
        raise PacketError(f"cannot encode {values!r} as float32: {e}") from e


def decode_floats(data: bytes) -> tuple[float, ...]:
    """The float32 values in ``data``; its length must be a multiple of 4."""
    if len(data) % 4:
        raise PacketError(f"a float payload has a multiple of 4 bytes; got {len(data)}")
    return struct.unpack(f"<{len(data) // 4}f", bytes(data))


def position_packet(device_id: int, position: float) -> Packet:
    """POSITION setpoint [rad] (jaws: mm); the device switches to position mode."""
    return Packet(device_id, PacketID.POSITION, encode_floats(position))


def velocity_packet(device_id: int, velocity: float) -> Packet:
    """VELOCITY setpoint [rad/s] (jaws: mm/s); the device switches to velocity mode."""
    return Packet(device_id, PacketID.VELOCITY, encode_floats(velocity))


def mode_packet(device_id: int, mode: Mode | int) -> Packet:
    """MODE packet (STANDBY, DISABLE, POSITION, VELOCITY, ...)."""
    mode = int(mode)
    if not 0 <= mode <= 0xFF:
        raise PacketError(f"a mode is one byte, 0..255; got {mode}")
    return Packet(device_id, PacketID.MODE, bytes((mode,)))


def request_packet(device_id: int, *packet_ids: int) -> Packet:
    """REQUEST of 1 to 10 packet ids; the device answers one packet per id."""
    if not 1 <= len(packet_ids) <= MAX_REQUEST_IDS:
        raise PacketError(f"a REQUEST asks for 1 to {MAX_REQUEST_IDS} packet ids; got {len(packet_ids)}")
    for p in packet_ids:
        _check_ids(0, p)
    return Packet(device_id, PacketID.REQUEST, bytes(int(p) for p in packet_ids))


def heartbeat_set_packet(device_id: int, *packet_ids: int) -> Packet:
    """HEARTBEAT_SET: the packets the device sends unasked at the heartbeat frequency (up to 10).

    Written as the SDK's ``examples/set_heartbeat.py`` does: always 10 bytes, the unused slots 0.
    """
    if len(packet_ids) > MAX_REQUEST_IDS:
        raise PacketError(f"a HEARTBEAT_SET names at most {MAX_REQUEST_IDS} packet ids; got {len(packet_ids)}")
    for p in packet_ids:
        _check_ids(0, p)
    ids = [int(p) for p in packet_ids] + [0] * (MAX_REQUEST_IDS - len(packet_ids))
    return Packet(device_id, PacketID.HEARTBEAT_SET, bytes(ids))


def position_velocity_packet(device_id: int, position: float, velocity: float) -> Packet:
    """POSITION_VELOCITY (0x0C): a position setpoint [rad] with the velocity to pass it at [rad/s].

    The id is in the SDK's packet table (``POSITION_VELOCITY_DEMAND``); the payload [position,
    velocity] as two float32 is this project's reading and unconfirmed (docs/bridge.md).
    """
    return Packet(device_id, PacketID.POSITION_VELOCITY, encode_floats(float(position), float(velocity)))


def limits_packet(device_id: int, packet_id: int, maximum: float, minimum: float) -> Packet:
    """POSITION_LIMITS / VELOCITY_LIMITS / CURRENT_LIMITS: two floats, [max, min] (in that order)."""
    if packet_id not in (PacketID.POSITION_LIMITS, PacketID.VELOCITY_LIMITS, PacketID.CURRENT_LIMITS):
        raise PacketError(f"limits_packet makes POSITION/VELOCITY/CURRENT_LIMITS, not {_name(packet_id)}")
    return Packet(device_id, packet_id, encode_floats(maximum, minimum))


def heartbeat_frequency_packet(device_id: int, hz: int) -> Packet:
    """HEARTBEAT_FREQUENCY in Hz (0 = off), one byte."""
    if not 0 <= int(hz) <= 0xFF:
        raise PacketError(f"a heartbeat frequency is 0..255 Hz; got {hz}")
    return Packet(device_id, PacketID.HEARTBEAT_FREQUENCY, bytes((int(hz),)))
