"""The single table of the Reach Alpha 5's numbers.

Everything the toolkit knows about the arm's geometry, limits and inertia comes from here: the
generated URDF (``urdf/alpha5.urdf``, written by ``scripts/generate_urdf.py``), the kinematics
tests and the trajectory limits. Sources: the manufacturer's datasheet ("Reach System 1 Kinematic
and Dynamic Properties", 2019, reproduced in the thesis appendix), the integration manual's travel
and speed figures, and the manufacturer's joint layout and collision shapes (the chain of joint offsets and the 20 mm link cylinders).

Units are SI: metres, radians, kilograms, seconds. The datasheet gives millimetres and kg.mm^2;
the conversion happens once, here.

The joint vector is always ``q = (base, shoulder, elbow, wrist)`` = devices (0x05, 0x04, 0x03,
0x02) = datasheet (theta0 .. theta3): the angles the arm reports, with no offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MM = 1e-3  # [m] / [mm]
KG_MM2 = 1e-6  # [kg m^2] / [kg mm^2]

#: Names of the planning joints, in the order of ``q``.
JOINT_NAMES: tuple[str, ...] = ("base", "shoulder", "elbow", "wrist")
#: Reach device ids of the planning joints, in the order of ``q``.
DEVICE_IDS: tuple[int, ...] = (0x05, 0x04, 0x03, 0x02)
#: Reach device id of the jaws (not a planning joint).
JAW_DEVICE_ID = 0x01
NQ = 4

#: theta_a = atan(145.3 / 40): the angle of the L-shaped upper arm's chord [rad].
THETA_A = math.atan(145.3 / 40.0)


@dataclass(frozen=True)
class DHRow:
    """One row of the standard DH table: ``A = Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha)``.

    ``theta = q[joint] + theta_offset`` for a joint row, ``theta_offset`` alone for a fixed row.
    """

    d: float  # [m]
    theta_offset: float  # [rad]
    a: float  # [m]
    alpha: float  # [rad]
    joint: int | None  # index into q, or None for a fixed row


#: The datasheet's standard DH table (Table 1), converted to metres.
DH_TABLE: tuple[DHRow, ...] = (
    DHRow(d=46.2 * MM, theta_offset=math.pi, a=20.0 * MM, alpha=math.pi / 2, joint=0),
    DHRow(d=0.0, theta_offset=-THETA_A, a=150.71 * MM, alpha=math.pi, joint=1),
    DHRow(d=0.0, theta_offset=-THETA_A, a=20.0 * MM, alpha=-math.pi / 2, joint=2),
    DHRow(d=-180.0 * MM, theta_offset=math.pi / 2, a=0.0, alpha=math.pi / 2, joint=3),
    DHRow(d=0.0, theta_offset=-math.pi / 2, a=0.0, alpha=0.0, joint=None),
)

#: Joint position limits from the manual's travel figures [rad], in the order of q.
#: (The manufacturer's URDF allows more: E [0, 6.3], D [0, 3.8], C [0, 3.5], B [0, 6.2].)
Q_MIN = np.radians([0.0, 0.0, 0.0, 0.0])
Q_MAX = np.radians([350.0, 200.0, 200.0, 330.0])
#: Rated joint speeds from the manual [rad/s]: 30 deg/s base, shoulder, elbow; 50 deg/s wrist.
V_MAX = np.radians([30.0, 30.0, 30.0, 50.0])
#: Default joint acceleration limit used for time parameterisation [rad/s^2]. Not in the
#: datasheet: a conservative value (full rated speed in 0.5 s) that the arm's PID loops follow.
A_MAX = V_MAX / 0.5

#: Jaws: linear travel [m] and rated speed [m/s]. The manufacturer's URDF says 15 mm.
JAW_MIN = 0.0
JAW_MAX = 22.0 * MM
JAW_V_MAX = 3.0 * MM

#: Every link of the arm is a 40 mm diameter tube.
LINK_RADIUS = 20.0 * MM  # [m]
#: The mounting tube runs from the base along -x.
MOUNT_TUBE_LENGTH = 150.0 * MM  # [m]
#: Long leg of the L-shaped upper arm, along the link, then the short leg across to the elbow.
UPPER_ARM_LONG = 145.3 * MM  # [m]
UPPER_ARM_SHORT = 40.0 * MM  # [m]
#: Distances along the forearm (wrist axis) from DH frame 3 [m]: the wrist joint housing ends,
#: the jaw base, the datasheet end point (-d3), and the jaw tip (570 mm mounting base to tip).
FOREARM_ELBOW_HOUSING = 33.0 * MM
FOREARM_JAW_BASE = (33.0 + 99.75) * MM
FOREARM_END_POINT = 180.0 * MM
FOREARM_JAW_TIP = 225.0 * MM
#: Jaw finger boxes (thickness across the jaw opening, width, length) [m].
JAW_FINGER_SIZE = (12.0 * MM, 30.0 * MM, 90.0 * MM)


@dataclass(frozen=True)
class LinkInertia:
    """Datasheet inertial and buoyancy data of one DH link, in that link's DH frame (SI)."""

    mass: float  # [kg]
    com: tuple[float, float, float]  # [m]
    inertia: tuple[float, float, float, float, float, float]  # ixx iyy izz ixy ixz iyz [kg m^2]
    volume: float  # [m^3]
    centre_of_buoyancy: tuple[float, float, float]  # [m]


def _inertia(mass, com_mm, i_kgmm2, vol_l, cob_mm) -> LinkInertia:
    return LinkInertia(
        mass=mass,
        com=tuple(c * MM for c in com_mm),
        inertia=tuple(i * KG_MM2 for i in i_kgmm2),
        volume=vol_l * 1e-3,
        centre_of_buoyancy=tuple(c * MM for c in cob_mm),
    )


#: The older datasheet ("Reach System 1 Kinematic and Dynamic Properties", 2019): Table 2 (mass,
#: COM, inertia) and Table 5 (buoyancy), per DH link 0..4.
_LINKS_2019: tuple[LinkInertia, ...] = (
    _inertia(0.341, (-75, -6, -3), (99, 2920, 2934, 139, 115, 3), 0.202, (-75, -6, -3)),
    _inertia(0.194, (5, -1, 16), (189, 213, 67, 5, 54, 3), 0.018, (-1, -3, 32)),
    _inertia(0.429, (73, 0, 0), (87, 3190, 3213, -76, -10, 0), 0.203, (73, 0, -2)),
    _inertia(0.115, (17, -26, -2), (120, 62, 156, -61, -1, 0), 0.025, (3, 1, -17)),
    _inertia(0.333, (0, 3, -98), (3709, 3734, 79, 2, -4, 0), 0.155, (0, 3, -98)),
)
#: The MK2 datasheet V007 (Aug 2022) gives the link masses only (0.234, 0.161, 0.38, 0.142,
#: 0.355 kg); its COM, inertia and buoyancy figures are not known to the project, so those are
#: carried over from the 2019 datasheet (the links' shapes did not change).
_MASSES_V007 = (0.234, 0.161, 0.38, 0.142, 0.355)


@dataclass(frozen=True)
class DatasheetRevision:
    """One datasheet's inertial numbers: ``name`` (to choose it), ``title``, the five links, what was carried over."""

    name: str
    title: str
    links: tuple[LinkInertia, ...]
    carried_over: str = ""


DATASHEET_REVISIONS: dict[str, DatasheetRevision] = {
    "2019": DatasheetRevision("2019", "Reach System 1 Kinematic and Dynamic Properties (2019)", _LINKS_2019),
    "mk2-v007": DatasheetRevision(
        "mk2-v007", "Reach Alpha 5 MK2 datasheet V007 (Aug 2022)",
        tuple(LinkInertia(m, li.com, li.inertia, li.volume, li.centre_of_buoyancy) for m, li in zip(_MASSES_V007, _LINKS_2019)),
        "COM, inertia and buoyancy from the 2019 datasheet (V007 gives the masses only)"),
}
#: The newest revision: the one in use (the generated URDF carries it).
DEFAULT_DATASHEET = "mk2-v007"


def datasheet(name: str | None = None) -> DatasheetRevision:
    """The revision called ``name`` (None: the newest, :data:`DEFAULT_DATASHEET`)."""
    from .exceptions import ConfigurationError

    name = name or DEFAULT_DATASHEET
    if name not in DATASHEET_REVISIONS:
        raise ConfigurationError(f"unknown datasheet revision {name!r}; known: {', '.join(DATASHEET_REVISIONS)}")
    return DATASHEET_REVISIONS[name]


#: The inertial numbers in use (the chosen revision's, see :func:`datasheet`), per DH link 0..4.
DATASHEET: DatasheetRevision = datasheet()
LINK_INERTIA: tuple[LinkInertia, ...] = DATASHEET.links

#: Quadratic drag coefficient of the tubes (datasheet section 3.2).
DRAG_COEFFICIENT = 0.5
#: Actuator torque model of the high-torque joints: torque = 90.6 * (current +- 43.0), [N mm] / [mA].
TORQUE_PER_MA = 90.6
TORQUE_CURRENT_OFFSET = 43.0


def dh_matrix(row: DHRow, theta: float) -> np.ndarray:
    """The 4x4 standard DH transform ``Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha)``."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(row.alpha), math.sin(row.alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, row.a * ct],
            [st, ct * ca, -ct * sa, row.a * st],
            [0.0, sa, ca, row.d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_frames(q) -> list[np.ndarray]:
    """Datasheet frames 0..5 at ``q`` as 4x4 matrices (frame 5 = end-effector), numpy only.

    Independent of Pinocchio: the tests compare the URDF model against this.
    """
    q = np.asarray(q, dtype=float)
    frames = [np.eye(4)]
    for row in DH_TABLE:
        theta = row.theta_offset + (q[row.joint] if row.joint is not None else 0.0)
        frames.append(frames[-1] @ dh_matrix(row, theta))
    return frames
