"""The arm's own keep-out volumes: encode, decode, write, read back; its collision flag.

The base device's kinematics controller (device 0x05 on the Alpha 5) holds up to four boxes and
four cylinders that the arm "will not enter" (the maker's protocol document, "Reach System -
Communication Protocol" V1.12.5, section "Workspace restrictions"; the packet tables of the SDK,
``bplprotocol/packetID.py``, ``rs_protocol/packetID.py``, and ``libreach``'s ``packet_id.hpp``):

========================== ========= ===============================================================
packet                     id        payload (float32, little-endian, **millimetres**)
========================== ========= ===============================================================
KM_BOX_OBSTACLE_02..05     0xA5-0xA8 6 floats ``x1, y1, z1, x2, y2, z2``: two opposite corners of an
                                     axis-aligned box ("rectangular prism")
KM_CYLINDER_OBSTACLE_02..05 0xAB-0xAE 7 floats ``x1, y1, z1, x2, y2, z2, r``: the centres of the two
                                     end faces ("2 opposite centers") and the radius
KM_COLLISION_FLAG          0xAF      the controller's report that it met a volume (or itself)
KM_COLLISION_COORDS        0xB1      where
KM_CONFIGURATION           0xA0      bytes ``enable, obstacles, orientation, frame``
KM_FLOAT_PARAMETERS        0xB0      floats ``m_zero, lambda_translate, lambda_rotate,
                                     collision_fwd_time_steps, self_collision_radius,
                                     end_eff_collision_tolerance``
========================== ========= ===============================================================

Confirmed (the SDK's tables and the docstrings of ``bplprotocol/packetID.py`` quote the document):
the ids, the box's six floats as two opposite corners and the cylinder's seven floats, in mm.
One public ``packet_id.hpp`` revision numbers the boxes 01..04 for the same ids 0xA5..0xA8 (and
another gives all four boxes 0xA5, a copy-paste slip); the ids are what goes on the wire, and the
newer tables agree on 0xA5..0xA8 / 0xAB..0xAE.

**Not confirmed** (the document is a PDF this project could not read as text; only the tables'
names are public as text), so this module's own reading, which ``docs/bridge.md`` lists as open
points for hardware day:

- the frame: the kinematics controller's base frame, taken to be the datasheet's DH frame 0 (the
  project's world frame; the controller is configured with the same DH table, KM_DH_PARAMETERS);
- an unused slot: all floats 0 (a box or cylinder of no volume), which the emulator ignores;
- KM_COLLISION_FLAG: one byte, 0 = no collision, 1 = a keep-out volume, 2 = the arm itself;
  the emulator latches it until the host writes 0;
- KM_COLLISION_COORDS: three floats, the point of the arm that would have entered [mm];
- KM_CONFIGURATION's ``obstacles`` byte as the switch of the volumes and self-collision
  detection: 0 off, 1 volumes, 2 volumes and self-collision; 0xFF leaves a field unchanged.
  The project never writes KM_CONFIGURATION to an arm by default (:func:`install_backstop`
  leaves it alone): on the real controller a wrong byte there could switch its mode;
- which points of the arm the controller checks: the SDK names ``end_eff_collision_tolerance``
  and ``self_collision_radius`` only. The emulator checks the arm's skeleton (points every 10 mm
  along the DH chain from the shoulder to the jaw tip, :func:`arm_points`), not the tubes' surface.

Everything here is SI (metres) in the API; millimetres only in the payloads (:func:`encode_box`).
"""

from __future__ import annotations

import functools
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from .. import params as P
from ..exceptions import ArmCollisionError, BackstopError, BridgeError, BridgeTimeoutError, PacketError
from .protocol import Packet, PacketID, decode_floats, encode_floats, request_packet

#: The device whose kinematics controller holds the volumes (the base, 0x05 on the Alpha 5).
KINEMATICS_DEVICE = P.DEVICE_IDS[0]
BOX_IDS: tuple[int, ...] = (0xA5, 0xA6, 0xA7, 0xA8)
CYLINDER_IDS: tuple[int, ...] = (0xAB, 0xAC, 0xAD, 0xAE)
VOLUME_IDS: tuple[int, ...] = BOX_IDS + CYLINDER_IDS
BOX_FLOATS = 6
CYLINDER_FLOATS = 7
#: KM_COLLISION_FLAG values (this project's reading, see the module docstring).
FLAG_CLEAR = 0
FLAG_VOLUME = 1
FLAG_SELF = 2
#: KM_CONFIGURATION: a field left unchanged; the ``obstacles`` field's values.
NO_CHANGE = 0xFF
OBSTACLES_OFF = 0
OBSTACLES_ON = 1
OBSTACLES_AND_SELF = 2
#: A float read back may differ from the float32 sent by this much [mm] (none, exactly stored).
READBACK_TOLERANCE_MM = 1e-3
#: Spacing of the checked points along the arm's skeleton [m].
POINT_SPACING = 0.010
MM = P.MM


def _vec3(name: str, v) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise PacketError(f"{name} must be 3 finite coordinates [m], got {v!r}")
    return a


@dataclass(frozen=True)
class KeepOutBox:
    """An axis-aligned box in the arm's base frame [m], given by two opposite corners."""

    lo: np.ndarray
    hi: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        a, b = _vec3("box corner", self.lo), _vec3("box corner", self.hi)
        object.__setattr__(self, "lo", np.minimum(a, b))
        object.__setattr__(self, "hi", np.maximum(a, b))

    kind = "box"

    @property
    def empty(self) -> bool:
        return bool(np.any(self.hi - self.lo <= 0))

    def contains(self, points) -> np.ndarray:
        """Which of the (N, 3) points are inside (boundary excluded) [bool (N,)]."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if self.empty:
            return np.zeros(len(p), dtype=bool)
        return np.all((p > self.lo) & (p < self.hi), axis=1)

    def floats_mm(self) -> tuple[float, ...]:
        return tuple(float(x) for x in np.concatenate([self.lo, self.hi]) / MM)

    def volume(self) -> float:
        return 0.0 if self.empty else float(np.prod(self.hi - self.lo))


@dataclass(frozen=True)
class KeepOutCylinder:
    """A cylinder in the arm's base frame [m]: the centres of its end faces and its radius."""

    p1: np.ndarray
    p2: np.ndarray
    radius: float
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "p1", _vec3("cylinder end", self.p1))
        object.__setattr__(self, "p2", _vec3("cylinder end", self.p2))
        r = float(self.radius)
        if not (math.isfinite(r) and r >= 0):
            raise PacketError(f"cylinder radius must be 0 or more metres, got {self.radius!r}")
        object.__setattr__(self, "radius", r)

    kind = "cylinder"

    @property
    def empty(self) -> bool:
        return self.radius <= 0 or float(np.linalg.norm(self.p2 - self.p1)) <= 0

    def contains(self, points) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if self.empty:
            return np.zeros(len(p), dtype=bool)
        axis = self.p2 - self.p1
        length = float(np.linalg.norm(axis))
        u = axis / length
        s = (p - self.p1) @ u
        radial = np.linalg.norm((p - self.p1) - np.outer(s, u), axis=1)
        return (s > 0) & (s < length) & (radial < self.radius)

    def floats_mm(self) -> tuple[float, ...]:
        return tuple(float(x) for x in np.concatenate([self.p1, self.p2, [self.radius]]) / MM)

    def volume(self) -> float:
        return 0.0 if self.empty else math.pi * self.radius ** 2 * float(np.linalg.norm(self.p2 - self.p1))

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        u = (self.p2 - self.p1) / np.linalg.norm(self.p2 - self.p1)
        ext = self.radius * np.sqrt(np.clip(1.0 - u ** 2, 0.0, 1.0))
        return np.minimum(self.p1, self.p2) - ext, np.maximum(self.p1, self.p2) + ext


Volume = KeepOutBox | KeepOutCylinder
EMPTY_BOX = KeepOutBox(np.zeros(3), np.zeros(3))
EMPTY_CYLINDER = KeepOutCylinder(np.zeros(3), np.zeros(3), 0.0)


# --- payloads ------------------------------------------------------------------------------------


def encode_box(box: KeepOutBox) -> bytes:
    """KM_BOX_OBSTACLE payload: 6 float32 ``x1 y1 z1 x2 y2 z2`` [mm] (the lower and upper corner)."""
    return encode_floats(*box.floats_mm())


def decode_box(data: bytes, name: str = "") -> KeepOutBox:
    f = _floats(data, BOX_FLOATS, "KM_BOX_OBSTACLE")
    return KeepOutBox(np.array(f[:3]) * MM, np.array(f[3:]) * MM, name)


def encode_cylinder(cyl: KeepOutCylinder) -> bytes:
    """KM_CYLINDER_OBSTACLE payload: 7 float32 ``x1 y1 z1 x2 y2 z2 r`` [mm]."""
    return encode_floats(*cyl.floats_mm())


def decode_cylinder(data: bytes, name: str = "") -> KeepOutCylinder:
    f = _floats(data, CYLINDER_FLOATS, "KM_CYLINDER_OBSTACLE")
    return KeepOutCylinder(np.array(f[:3]) * MM, np.array(f[3:6]) * MM, f[6] * MM, name)


def _floats(data: bytes, n: int, what: str) -> tuple[float, ...]:
    if len(data) != 4 * n:
        raise PacketError(f"{what} carries {n} float32 ({4 * n} bytes), got {len(data)} bytes")
    f = decode_floats(data)
    if not all(math.isfinite(x) for x in f):
        raise PacketError(f"{what} holds a non-finite value: {f!r}")
    return f


def volume_packets(boxes=(), cylinders=(), device_id: int = KINEMATICS_DEVICE) -> list[Packet]:
    """The 8 packets that set every slot: ``boxes`` in 0xA5.., ``cylinders`` in 0xAB.., the rest empty."""
    boxes, cylinders = list(boxes), list(cylinders)
    if len(boxes) > len(BOX_IDS) or len(cylinders) > len(CYLINDER_IDS):
        raise PacketError(f"the arm holds at most {len(BOX_IDS)} boxes and {len(CYLINDER_IDS)} cylinders, "
                          f"got {len(boxes)} and {len(cylinders)}")
    boxes += [EMPTY_BOX] * (len(BOX_IDS) - len(boxes))
    cylinders += [EMPTY_CYLINDER] * (len(CYLINDER_IDS) - len(cylinders))
    return ([Packet(device_id, pid, encode_box(b)) for pid, b in zip(BOX_IDS, boxes)]
            + [Packet(device_id, pid, encode_cylinder(c)) for pid, c in zip(CYLINDER_IDS, cylinders)])


def decode_volume(packet_id: int, data: bytes) -> Volume:
    if packet_id in BOX_IDS:
        return decode_box(data)
    if packet_id in CYLINDER_IDS:
        return decode_cylinder(data)
    raise PacketError(f"0x{packet_id:02X} is not a keep-out volume packet (boxes 0xA5-0xA8, cylinders 0xAB-0xAE)")


@dataclass(frozen=True)
class CollisionReport:
    """What the arm reported: its KM_COLLISION_FLAG and KM_COLLISION_COORDS (base frame [m])."""

    flag: int
    point: np.ndarray | None = None
    time: float = math.nan  # time.monotonic() of the flag's arrival

    @property
    def raised(self) -> bool:
        return self.flag != FLAG_CLEAR

    def describe(self) -> str:
        what = {FLAG_VOLUME: "a keep-out volume", FLAG_SELF: "the arm itself"}.get(self.flag, f"flag {self.flag}")
        where = "" if self.point is None else " at (" + ", ".join(f"{1000 * v:.1f}" for v in self.point) + ") mm"
        return f"the arm's own controller met {what}{where}"

    def to_dict(self) -> dict:
        return {"flag": int(self.flag), "point_m": None if self.point is None else [float(v) for v in self.point]}


def decode_collision_flag(data: bytes) -> int:
    if len(data) != 1:
        raise PacketError(f"KM_COLLISION_FLAG is 1 byte (this project's reading), got {len(data)}")
    return data[0]


def decode_collision_coords(data: bytes) -> np.ndarray:
    return np.array(_floats(data, 3, "KM_COLLISION_COORDS")) * MM


def encode_collision_coords(point) -> bytes:
    return encode_floats(*(_vec3("collision point", point) / MM))


def clear_flag_packet(device_id: int = KINEMATICS_DEVICE) -> Packet:
    return Packet(device_id, PacketID.KM_COLLISION_FLAG, bytes((FLAG_CLEAR,)))


def configuration_packet(enable: int = NO_CHANGE, obstacles: int = NO_CHANGE, orientation: int = NO_CHANGE,
                         frame: int = NO_CHANGE, device_id: int = KINEMATICS_DEVICE) -> Packet:
    """KM_CONFIGURATION (0xA0): 4 bytes; NO_CHANGE (0xFF, unconfirmed) leaves a field as it is."""
    fields = (enable, obstacles, orientation, frame)
    if not all(isinstance(v, int) and 0 <= v <= 0xFF for v in fields):
        raise PacketError(f"KM_CONFIGURATION fields are bytes 0..255, got {fields!r}")
    return Packet(device_id, PacketID.KM_CONFIGURATION, bytes(fields))


# --- the arm's checked points (numpy, from params) ----------------------------------------------


def arm_points(q, spacing: float = POINT_SPACING) -> np.ndarray:
    """The points of the arm the emulated controller checks at ``q`` [m], (N, 3).

    The DH chain's frame origins from the shoulder on (frames 1, 2, 3), then along the forearm to
    the jaw tip (``FOREARM_JAW_TIP`` from frame 3, in the direction of the datasheet end point),
    sampled every ``spacing``: the skeleton of the arm, not the surface of its 40 mm tubes.
    """
    f = P.dh_frames(q)
    o3, o5 = f[3][:3, 3], f[5][:3, 3]
    tip = o3 + (o5 - o3) * (P.FOREARM_JAW_TIP / P.FOREARM_END_POINT)
    return _weights(spacing) @ np.stack([f[1][:3, 3], f[2][:3, 3], o3, tip])


@functools.lru_cache(maxsize=8)
def _weights(spacing: float) -> np.ndarray:
    """(N, 4): each checked point as a mix of the chain's points o1, o2, o3 and the tip (the links are
    rigid, so how many points each gets is the same at every q)."""
    f = P.dh_frames(np.zeros(P.NQ))
    o3, o5 = f[3][:3, 3], f[5][:3, 3]
    ends = [f[1][:3, 3], f[2][:3, 3], o3, o3 + (o5 - o3) * (P.FOREARM_JAW_TIP / P.FOREARM_END_POINT)]
    rows = []
    for k in range(3):
        n = max(1, int(math.ceil(float(np.linalg.norm(ends[k + 1] - ends[k])) / spacing - 1e-9)))
        for t in np.linspace(0.0, 1.0, n + 1)[:-1]:
            w = np.zeros(4)
            w[k], w[k + 1] = 1.0 - t, t
            rows.append(w)
    rows.append(np.eye(4)[3])
    w = np.array(rows)
    w.flags.writeable = False
    return w


class VolumeSet:
    """Several volumes tested together (vectorised: the emulator tests every step of the joints)."""

    def __init__(self, volumes) -> None:
        self.volumes = [v for v in volumes if not v.empty]
        boxes = [v for v in self.volumes if isinstance(v, KeepOutBox)]
        cyls = [v for v in self.volumes if isinstance(v, KeepOutCylinder)]
        self._blo = np.array([b.lo for b in boxes]).reshape(-1, 3)
        self._bhi = np.array([b.hi for b in boxes]).reshape(-1, 3)
        self._c1 = np.array([c.p1 for c in cyls]).reshape(-1, 3)
        axes = np.array([c.p2 - c.p1 for c in cyls]).reshape(-1, 3)
        self._len = np.linalg.norm(axes, axis=1)
        self._u = axes / np.where(self._len > 0, self._len, 1.0)[:, None]
        self._r = np.array([c.radius for c in cyls])
        lo_hi = [v.aabb() if isinstance(v, KeepOutCylinder) else (v.lo, v.hi) for v in self.volumes]
        self._alo = np.array([a for a, _ in lo_hi]).reshape(-1, 3)
        self._ahi = np.array([b for _, b in lo_hi]).reshape(-1, 3)

    def __bool__(self) -> bool:
        return bool(self.volumes)

    def first_inside(self, points) -> np.ndarray | None:
        """The first of the (N, 3) points inside any volume, or None."""
        p = np.asarray(points, dtype=float)
        hit = np.zeros(len(p), dtype=bool)
        if len(self._blo):
            hit |= np.any(np.all((p[:, None] > self._blo) & (p[:, None] < self._bhi), axis=2), axis=1)
        if len(self._c1):
            d = p[:, None] - self._c1  # (N, C, 3)
            s = np.einsum("ncj,cj->nc", d, self._u)
            radial = np.linalg.norm(d - s[..., None] * self._u, axis=2)
            hit |= np.any((s > 0) & (s < self._len) & (radial < self._r), axis=1)
        return p[int(np.argmax(hit))] if hit.any() else None

    def clearance(self, points) -> float:
        """A lower bound of the distance of the points from every volume [m] (to their bounding boxes)."""
        p = np.asarray(points, dtype=float)[:, None]
        gap = np.maximum(np.maximum(self._alo - p, p - self._ahi), 0.0)
        return float(np.linalg.norm(gap, axis=2).min()) if len(self._alo) else math.inf


# --- on the link ---------------------------------------------------------------------------------


def read_volumes(transport, device_id: int = KINEMATICS_DEVICE, *, timeout: float = 0.2,
                 retries: int = 2) -> tuple[list[KeepOutBox], list[KeepOutCylinder]]:
    """The 4 boxes and 4 cylinders the arm holds (empty slots included), read back with one REQUEST."""
    got = transport.request(device_id, *VOLUME_IDS, timeout=timeout, retries=retries, check_faults=False)
    boxes = [decode_box(got[i].data) for i in BOX_IDS]
    cylinders = [decode_cylinder(got[i].data) for i in CYLINDER_IDS]
    return boxes, cylinders


def write_volumes(transport, boxes=(), cylinders=(), device_id: int = KINEMATICS_DEVICE) -> list[Packet]:
    """Write every slot (the given volumes, the rest empty); returns the packets sent."""
    packets = volume_packets(boxes, cylinders, device_id)
    transport.send(*packets)
    return packets


def _same(sent: Packet, data: bytes) -> bool:
    a, b = decode_floats(sent.data), decode_floats(data) if len(data) == len(sent.data) else None
    return b is not None and all(abs(x - y) <= READBACK_TOLERANCE_MM for x, y in zip(a, b))


def read_collision(transport, device_id: int = KINEMATICS_DEVICE, *, timeout: float = 0.2) -> CollisionReport:
    """Ask the arm for its collision flag and coordinates."""
    got = transport.request(device_id, PacketID.KM_COLLISION_FLAG, PacketID.KM_COLLISION_COORDS, timeout=timeout,
                            check_faults=False)
    return CollisionReport(decode_collision_flag(got[PacketID.KM_COLLISION_FLAG].data),
                           decode_collision_coords(got[PacketID.KM_COLLISION_COORDS].data), time.monotonic())


@dataclass
class Backstop:
    """The volumes installed on the arm, and the watch on its collision flag (see :func:`install_backstop`).

    ``watch()`` is meant to be called once per streaming tick: every ``poll_every`` calls it asks the
    arm for its flag and coordinates (without waiting: the answers land in the transport's latest
    packets; not on a half-duplex bus, where only a flag the arm sends unasked is seen), and it raises :class:`~alpha5_planner.exceptions.ArmCollisionError` as soon as a
    raised flag has arrived since the install. ``report`` keeps the arm's last report.
    """

    transport: object
    boxes: list
    cylinders: list
    device_id: int = KINEMATICS_DEVICE
    poll_every: int = 5
    installed_at: float = field(default_factory=time.monotonic)
    report: CollisionReport | None = None
    _calls: int = 0

    @property
    def volumes(self) -> list:
        return [*self.boxes, *self.cylinders]

    def latest_report(self) -> CollisionReport | None:
        """The last flag the arm sent since the install (with its coordinates if they came), or None."""
        got = self.transport.latest(self.device_id, PacketID.KM_COLLISION_FLAG)
        if got is None or got[0] < self.installed_at:
            return None
        t, p = got
        try:
            flag = decode_collision_flag(p.data)
        except PacketError:
            return None
        coords = self.transport.latest(self.device_id, PacketID.KM_COLLISION_COORDS)
        point = None
        if coords is not None and coords[0] >= self.installed_at:
            try:
                point = decode_collision_coords(coords[1].data)
            except PacketError:
                point = None
        return CollisionReport(flag, point, t)

    def watch(self) -> None:
        """Poll (every ``poll_every`` calls) and raise ArmCollisionError once the arm reports a collision."""
        rep = self.latest_report()
        if rep is not None:
            self.report = rep
            if rep.raised:
                raise ArmCollisionError(f"{rep.describe()} and held there; "
                                        "the stream was stopped (collision flag raised)")
        # half duplex (RS-485): a request outside the bus's turn would collide with the next tick's
        # answers, so only what the arm sends unasked is seen there
        if self._calls % self.poll_every == 0 and not getattr(self.transport, "half_duplex", False):
            self.transport.send(request_packet(self.device_id, PacketID.KM_COLLISION_FLAG,
                                               PacketID.KM_COLLISION_COORDS))
        self._calls += 1

    def check_now(self, timeout: float = 0.2) -> CollisionReport:
        """Ask the arm and wait: its report now (kept in ``report``)."""
        self.report = read_collision(self.transport, self.device_id, timeout=timeout)
        return self.report


@contextmanager
def install_backstop(transport, boxes=(), cylinders=(), *, device_id: int = KINEMATICS_DEVICE, restore: bool = True,
                     timeout: float = 0.2, poll_every: int = 5):
    """Send the volumes, read them back, refuse if the arm does not hold them; restore on exit.

    ::

        with install_backstop(transport, choice.boxes, choice.cylinders) as backstop:
            stream(transport, traj, ..., watch=backstop.watch)

    Before writing, the slots the arm holds are read (``restore``: written back on exit, whatever
    happened inside; an arm killed with the host keeps the new ones). The flag is cleared (written
    0). Raises :class:`~alpha5_planner.exceptions.BackstopError` (nothing else is sent) when the
    arm does not answer the read-back or answers something else than was sent.
    """
    boxes, cylinders = list(boxes), list(cylinders)
    try:
        previous = read_volumes(transport, device_id, timeout=timeout) if restore else None
    except (BridgeTimeoutError, PacketError) as e:
        raise BackstopError(f"the arm did not report its keep-out volumes before the backstop was sent ({e}); "
                            "nothing was sent: the arm's kinematics controller may not support them "
                            "(use --no-backstop to run without)") from e
    sent = write_volumes(transport, boxes, cylinders, device_id)
    try:
        got = transport.request(device_id, *VOLUME_IDS, timeout=timeout, retries=2, check_faults=False)
    except BridgeTimeoutError as e:
        raise BackstopError(f"the arm did not read back the keep-out volumes just sent: {e}") from e
    wrong = [f"0x{p.packet_id:02X}" for p in sent if not _same(p, got[p.packet_id].data)]
    if wrong:
        if previous is not None:
            write_volumes(transport, *previous, device_id)
        raise BackstopError(f"the arm does not hold the keep-out volumes sent: slot(s) {', '.join(wrong)} read back "
                            "differently; refusing to move")
    transport.send(clear_flag_packet(device_id))
    backstop = Backstop(transport, boxes, cylinders, device_id, poll_every=poll_every)
    try:
        yield backstop
    finally:
        if previous is not None:
            try:
                write_volumes(transport, *previous, device_id)
            except BridgeError:
                pass  # the port is gone: the arm keeps the volumes sent, which is the safe side
