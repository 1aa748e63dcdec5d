"""``alpha5 info``: the arm's frames and limits, and a configuration's clearances."""

from __future__ import annotations

import numpy as np

from ._common import add_deg_flag, add_q_argument, fmt_q, q_from_args


def add_arguments(parser) -> None:
    add_q_argument(parser, "--q", "a configuration to check (default: the thesis's start 5 90 125 0 deg)", required=False)
    parser.add_argument("--scene", help="a scene TOML file to check the configuration against (default: the thesis's "
                        "test 4.4 obstacle, one point at (0, -0.02, 0.293) m)")
    add_deg_flag(parser)


def run(args) -> int:
    from .. import params as P
    from ..collision.model import CollisionModel
    from ..kinematics import Kinematics
    from ..robot import load_robot
    from ..scene import Scene, thesis_scene

    robot = load_robot()
    print(f"Reach Alpha 5 from {robot.urdf}")
    ds = P.DATASHEET
    print(f"inertial numbers: datasheet revision {ds.name!r}, {ds.title}"
          + (f"; {ds.carried_over}" if ds.carried_over else "")
          + f" (link masses {', '.join(f'{li.mass:g}' for li in ds.links)} kg; known: {', '.join(P.DATASHEET_REVISIONS)})")
    print("joints (base, shoulder, elbow, wrist):")
    for i, name in enumerate(P.JOINT_NAMES):
        print(
            f"  {name:9s} device 0x{P.DEVICE_IDS[i]:02X}  limits [{np.degrees(robot.q_min[i]):5.0f}, "
            f"{np.degrees(robot.q_max[i]):5.0f}] deg  rated {np.degrees(robot.v_max[i]):4.0f} deg/s"
        )
    from ..collision.model import path_clearance
    from ..planning.core import check_q_hint

    q = q_from_args(args.q, args.deg, "--q") if args.q is not None else np.radians([5.0, 90.0, 125.0, 0.0])
    scene = Scene.from_toml(args.scene) if args.scene else thesis_scene()
    q = check_q_hint(robot, q, "--q")
    kin = Kinematics(robot).update(q)
    print(f"frames at q = {fmt_q(q, True)}:")
    for f in ("dh1", "dh2", "dh3", "dh4", "ee", "jaw_tip"):
        print(f"  {f:8s} " + " ".join(f"{v:+.4f}" for v in kin.frame_position(f)) + " m")
    D = CollisionModel(robot, scene).distances(q)
    c = path_clearance(robot, scene, [q])
    print(f"scene {scene.name!r}{'' if args.scene else ' (the default)'}: {len(scene)} obstacle(s), {len(D.pairs)} pairs checked")
    if c.obstacle_pair is None:
        print("  obstacle clearance: no obstacles")
    else:
        print(f"  obstacle clearance {c.obstacle * 1000:.1f} mm: {c.obstacle_pair[0]} - {c.obstacle_pair[1]}")
    print(f"  self clearance {c.self_distance * 1000:.1f} mm: {c.self_pair[0]} - {c.self_pair[1]} (two links of the arm)")
    print("  in collision" if D.min_distance <= 0 else "  collision-free")
    return 0
