"""URDF text of the Reach Alpha 5, generated from :mod:`alpha5_planner.params`.

``scripts/generate_urdf.py`` writes ``urdf/alpha5.urdf`` from :func:`urdf_text`; a test regenerates
it and compares, so the committed file never drifts from the table.

Structure (one URDF link per rigid body; each body's frame is the datasheet's link frame in which
the inertial data is given):

``base_link`` (= datasheet frame 0, the world; the mounting tube along -x)
 -> ``base`` (revolute, q0) -> ``turret_link`` (the base-rotate housing)
 -> ``shoulder`` (revolute, q1) -> ``upper_arm_link`` (the L-shaped upper arm)
 -> ``elbow`` (revolute, q2) -> ``elbow_link`` (the elbow housing, start of the forearm)
 -> ``wrist`` (revolute, q3) -> ``wrist_link`` (wrist and jaw housing, the fixed jaw finger)
 -> ``jaws`` (prismatic, metres) -> ``jaw_link`` (the moving jaw finger)

Fixed leaf frames: ``dh1`` .. ``dh4`` (the datasheet frames 1..4: the thesis's control points),
``ee`` (datasheet frame 5, the product of all five DH matrices) and ``jaw_tip``.

Each revolute joint's value is the datasheet theta (the angle the arm reports): the DH offset of a
row is folded into the joint's origin as a rotation about the joint axis.

Collision geometry is cylinders and boxes (URDF has no capsule); the collision model reads every
link cylinder as a capsule of the same radius and length (see :mod:`alpha5_planner.robot`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import escape

import numpy as np

from . import params as P


@dataclass(frozen=True)
class Shape:
    """One collision/visual primitive of a body, placed in that body's frame."""

    name: str
    link: str
    kind: str  # "cylinder" (axis along local z) | "box"
    size: tuple[float, ...]  # cylinder: (radius, length); box: (x, y, z) full extents [m]
    placement: np.ndarray  # 4x4, body frame -> shape frame


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


def _se3(rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def _dh_fixed(row: P.DHRow) -> np.ndarray:
    """The part of a DH row after the joint rotation: ``Trans_z(d) Trans_x(a) Rot_x(alpha)``."""
    return _se3(_rot_x(row.alpha), (row.a, 0.0, row.d))


def _offset(row: P.DHRow) -> np.ndarray:
    return _se3(_rot_z(row.theta_offset))


def matrix_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (``R = Rz(yaw) Ry(pitch) Rx(roll)``) of a rotation matrix."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    return roll, pitch, yaw


def _segment_cylinder(name: str, link: str, p0, p1, radius: float) -> Shape:
    """A cylinder whose axis runs from p0 to p1 (body frame)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length
    # any orthonormal frame with z along the axis
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Shape(name, link, "cylinder", (radius, length), _se3(np.column_stack([x, y, z]), (p0 + p1) / 2))


# Joint origins: parent body frame -> joint frame (child body frame at q = 0).
_T, _D = P.DH_TABLE, _dh_fixed
JOINT_ORIGINS: dict[str, np.ndarray] = {
    "base": _offset(_T[0]),
    "shoulder": _D(_T[0]) @ _offset(_T[1]),
    "elbow": _D(_T[1]) @ _offset(_T[2]),
    "wrist": _D(_T[2]) @ _offset(_T[3]),
}
#: The datasheet frames as fixed frames on the bodies: (name, parent body, placement).
FIXED_FRAMES: tuple[tuple[str, str, np.ndarray], ...] = (
    ("dh1", "turret_link", _D(_T[0])),
    ("dh2", "upper_arm_link", _D(_T[1])),
    ("dh3", "elbow_link", _D(_T[2])),
    ("dh4", "wrist_link", _D(_T[3])),
    ("ee", "wrist_link", _D(_T[3]) @ _offset(_T[4])),
    ("jaw_tip", "wrist_link", _se3(translation=(0.0, 0.0, -P.FOREARM_JAW_TIP)) @ _se3(_rot_x(math.pi / 2)) @ _offset(_T[4])),
)


def link_shapes() -> tuple[Shape, ...]:
    """The arm's collision and visual primitives, following the real arm (not DH chords)."""
    r = P.LINK_RADIUS
    a1 = P.DH_TABLE[1].a
    # Upper arm, in its body frame: the shoulder axis at the origin, x along the chord to the
    # elbow; the long leg runs 145.3 mm from the shoulder to the corner, the short leg 40 mm
    # across to the elbow axis.
    corner = np.array([a1 - P.UPPER_ARM_SHORT * math.cos(P.THETA_A), -P.UPPER_ARM_SHORT * math.sin(P.THETA_A), 0.0])
    elbow = np.array([a1, 0.0, 0.0])
    # Forearm: along the wrist axis, which is -y of the elbow body (through DH frame 3) and -z of
    # the wrist body.
    a2 = P.DH_TABLE[2].a
    a0, d0 = P.DH_TABLE[0].a, P.DH_TABLE[0].d
    fx, fy, fz = P.JAW_FINGER_SIZE
    finger_z = -(P.FOREARM_JAW_TIP - fz / 2)
    return (
        _segment_cylinder("mount_tube", "base_link", (0, 0, 0), (-P.MOUNT_TUBE_LENGTH, 0, 0), r),
        _segment_cylinder("turret", "turret_link", (0, 0, 0), (0, 0, d0), r),
        # the shoulder actuator: a tube across the shoulder axis (DH z1 = -y of the turret body)
        _segment_cylinder("shoulder_housing", "turret_link", (a0, r, d0), (a0, -r, d0), r),
        # the long leg starts one radius past the shoulder axis, where the housing ends
        _segment_cylinder("upper_arm_long", "upper_arm_link", r * corner / np.linalg.norm(corner), corner, r),
        _segment_cylinder("upper_arm_short", "upper_arm_link", corner, elbow, r),
        _segment_cylinder("elbow_housing", "elbow_link", (a2, 0, 0), (a2, -P.FOREARM_ELBOW_HOUSING, 0), r),
        _segment_cylinder("forearm", "wrist_link", (0, 0, -P.FOREARM_ELBOW_HOUSING), (0, 0, -P.FOREARM_JAW_BASE), r),
        Shape("jaw_fixed", "wrist_link", "box", (fx, fy, fz), _se3(translation=(fx / 2, 0.0, finger_z))),
        Shape("jaw_moving", "jaw_link", "box", (fx, fy, fz), _se3(translation=(-fx / 2, 0.0, finger_z))),
    )


def _fmt(x: float) -> str:
    s = f"{x:.12g}"
    return "0" if s in ("-0", "0") else s


def _origin(T: np.ndarray) -> str:
    xyz = " ".join(_fmt(v) for v in T[:3, 3])
    rpy = " ".join(_fmt(v) for v in matrix_to_rpy(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _geometry(shape: Shape) -> str:
    if shape.kind == "cylinder":
        return f'<cylinder radius="{_fmt(shape.size[0])}" length="{_fmt(shape.size[1])}"/>'
    return f'<box size="{" ".join(_fmt(v) for v in shape.size)}"/>'


def _inertial(inertia: P.LinkInertia | None) -> list[str]:
    if inertia is None:  # the jaw finger: its mass is part of the datasheet's link 4
        mass, com, I = 1e-3, (0.0, 0.0, 0.0), (1e-8, 1e-8, 1e-8, 0.0, 0.0, 0.0)
        vol, cob = 0.0, (0.0, 0.0, 0.0)
    else:
        mass, com, I = inertia.mass, inertia.com, inertia.inertia
        vol, cob = inertia.volume, inertia.centre_of_buoyancy
    ixx, iyy, izz, ixy, ixz, iyz = I
    return [
        f"    <!-- buoyancy: volume {_fmt(vol)} m^3, centre {' '.join(_fmt(c) for c in cob)} m -->",
        "    <inertial>",
        f'      <origin xyz="{" ".join(_fmt(c) for c in com)}" rpy="0 0 0"/>',
        f'      <mass value="{_fmt(mass)}"/>',
        f'      <inertia ixx="{_fmt(ixx)}" ixy="{_fmt(ixy)}" ixz="{_fmt(ixz)}" iyy="{_fmt(iyy)}" iyz="{_fmt(iyz)}" izz="{_fmt(izz)}"/>',
        "    </inertial>",
    ]


BODIES: tuple[str, ...] = ("base_link", "turret_link", "upper_arm_link", "elbow_link", "wrist_link", "jaw_link")
_BODY_INERTIA = dict(zip(BODIES[:5], P.LINK_INERTIA))
_COLOURS = {"base_link": "alpha_black", "jaw_link": "alpha_steel"}


def urdf_text() -> str:
    """The whole URDF document (deterministic: same table, same bytes)."""
    shapes = link_shapes()
    out = [
        '<?xml version="1.0"?>',
        "<!-- Reach Alpha 5. GENERATED by scripts/generate_urdf.py from alpha5_planner/params.py:",
        "     do not edit by hand. Joint values are the datasheet thetas (the angles the arm reports);",
        "     base_link is datasheet frame 0. Units: metres, radians, kilograms. -->",
        '<robot name="alpha5">',
        '  <material name="alpha_black"><color rgba="0.15 0.15 0.15 1"/></material>',
        '  <material name="alpha_grey"><color rgba="0.35 0.35 0.38 1"/></material>',
        '  <material name="alpha_steel"><color rgba="0.7 0.7 0.72 1"/></material>',
    ]
    for body in BODIES:
        out.append(f'  <link name="{body}">')
        out += _inertial(_BODY_INERTIA.get(body))
        for s in (s for s in shapes if s.link == body):
            colour = _COLOURS.get(body, "alpha_steel" if s.kind == "box" else "alpha_grey")
            for tag in ("visual", "collision"):
                out.append(f'    <{tag} name="{s.name}">')
                out.append(f"      {_origin(s.placement)}")
                out.append(f"      <geometry>{_geometry(s)}</geometry>")
                if tag == "visual":
                    out.append(f'      <material name="{colour}"/>')
                out.append(f"    </{tag}>")
        out.append("  </link>")
    parents = dict(zip(BODIES[1:], BODIES[:-1]))
    for i, name in enumerate(P.JOINT_NAMES):
        child = BODIES[i + 1]
        out += [
            f'  <joint name="{name}" type="revolute">',
            f'    <parent link="{parents[child]}"/>',
            f'    <child link="{child}"/>',
            f"    {_origin(JOINT_ORIGINS[name])}",
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{_fmt(P.Q_MIN[i])}" upper="{_fmt(P.Q_MAX[i])}" velocity="{_fmt(P.V_MAX[i])}" effort="10"/>',
            "  </joint>",
        ]
    out += [
        '  <joint name="jaws" type="prismatic">',
        '    <parent link="wrist_link"/>',
        '    <child link="jaw_link"/>',
        '    <origin xyz="0 0 0" rpy="0 0 0"/>',
        '    <axis xyz="-1 0 0"/>',
        f'    <limit lower="{_fmt(P.JAW_MIN)}" upper="{_fmt(P.JAW_MAX)}" velocity="{_fmt(P.JAW_V_MAX)}" effort="10"/>',
        "  </joint>",
    ]
    for name, parent, T in FIXED_FRAMES:
        out += [
            f'  <link name="{escape(name)}"/>',
            f'  <joint name="{escape(name)}_joint" type="fixed">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{escape(name)}"/>',
            f"    {_origin(T)}",
            "  </joint>",
        ]
    out.append("</robot>")
    return "\n".join(out) + "\n"


#: Pairs of arm shapes that are never checked against each other: adjacent bodies, plus pairs
#: that the joint limits keep apart (see :data:`NEVER_CLOSE_PAIRS`).
ADJACENT_BODIES = (
    ("base_link", "turret_link"),
    ("turret_link", "upper_arm_link"),
    ("upper_arm_link", "elbow_link"),
    ("elbow_link", "wrist_link"),
    ("wrist_link", "jaw_link"),
)
#: Shape pairs on non-adjacent bodies that are never checked:
#: - always touching: the upper arm's short leg and the forearm tube meet at the elbow housing
#:   (their capsules overlap by 1.4 mm at every configuration);
#: - never close: their distance never falls below 60 mm anywhere inside the joint limits
#:   (sampled, and checked again by tests/test_collision.py), so they can neither touch nor enter
#:   a repulsive field's reach.
ALWAYS_TOUCHING_PAIRS: tuple[tuple[str, str], ...] = (("upper_arm_short", "forearm"),)
NEVER_CLOSE_PAIRS: tuple[tuple[str, str], ...] = (
    ("turret", "elbow_housing"),
    ("shoulder_housing", "elbow_housing"),
    ("elbow_housing", "jaw_moving"),
    ("upper_arm_short", "jaw_fixed"),
    ("upper_arm_short", "jaw_moving"),
)


def srdf_pairs() -> list[tuple[str, str, str, str]]:
    """Every pair of URDF links with its collision status, from the collision model's own lists.

    Returns ``(link_a, link_b, status, why)`` for each link pair, ``status`` one of
    ``"Adjacent"``, ``"Never"``, ``"Always"`` (disabled: every shape pair between the two links is
    left out of :meth:`alpha5_planner.robot.Robot.self_collision_pairs`) or ``"checked"`` (at least
    one shape pair between them is checked; an SRDF cannot disable part of a link pair, so such a
    pair stays enabled, and ``why`` names the shape pairs the project itself leaves out).
    """
    shapes = link_shapes()
    by_link = {b: [s.name for s in shapes if s.link == b] for b in BODIES}
    adjacent = {frozenset(p) for p in ADJACENT_BODIES}
    never = {frozenset(p) for p in NEVER_CLOSE_PAIRS}
    always = {frozenset(p) for p in ALWAYS_TOUCHING_PAIRS}
    out = []
    links = [b for b in BODIES if by_link[b]]
    for i, a in enumerate(links):
        for b in links[i + 1 :]:
            if frozenset((a, b)) in adjacent:
                out.append((a, b, "Adjacent", "joined by a joint"))
                continue
            pairs = [frozenset((x, y)) for x in by_link[a] for y in by_link[b]]
            n_never = sum(p in never for p in pairs)
            n_always = sum(p in always for p in pairs)
            names = lambda sel: ", ".join("-".join(sorted(p)) for p in pairs if p in sel)  # noqa: E731
            if n_never == len(pairs):
                out.append((a, b, "Never", f"never closer than 60 mm inside the joint limits ({names(never)})"))
            elif n_always == len(pairs):
                out.append((a, b, "Always", f"touching at every configuration ({names(always)})"))
            elif n_never + n_always == len(pairs):
                out.append((a, b, "Never", f"never close ({names(never)}) or always touching ({names(always)})"))
            else:
                left_out = ", ".join(filter(None, (names(never), names(always))))
                out.append((a, b, "checked", f"left out by the project at shape level: {left_out}" if left_out else ""))
    return out


def srdf_text() -> str:
    """The SRDF of the shipped URDF: planning groups and the disabled link pairs, with reasons."""
    out = [
        '<?xml version="1.0"?>',
        "<!-- Reach Alpha 5 semantic description. GENERATED by scripts/generate_urdf.py from the pair lists",
        "     the collision model uses (alpha5_planner/robot.py: ADJACENT_BODIES, NEVER_CLOSE_PAIRS,",
        "     ALWAYS_TOUCHING_PAIRS): do not edit by hand. The collision model reads the URDF's cylinders",
        "     as capsules; a planner that keeps them cylinders has a model 20 mm shorter at every link end. -->",
        '<robot name="alpha5">',
        '  <group name="arm">',
        '    <chain base_link="base_link" tip_link="wrist_link"/>',
        "  </group>",
        '  <group name="gripper">',
        '    <joint name="jaws"/>',
        "  </group>",
        '  <end_effector name="jaws" parent_link="wrist_link" group="gripper" parent_group="arm"/>',
    ]
    for a, b, status, why in srdf_pairs():
        if status == "checked":
            if why:
                out.append(f"  <!-- {a} / {b}: checked; {escape(why)} (an SRDF disables whole link pairs only) -->")
            continue
        out.append(f'  <disable_collisions link1="{a}" link2="{b}" reason="{status}"/>  <!-- {escape(why)} -->')
    out.append("</robot>")
    return "\n".join(out) + "\n"
