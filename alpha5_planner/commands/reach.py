"""``alpha5 reach``: where the arm can put its jaw tip, as a map for the operator.

Samples a plane (horizontal at ``--z``, or ``--plane xz|yz --at VALUE``) and classifies each grid
point: reachable (inside the joint limits, collision-free with the scene and the arm itself; the
colour is the best clearance), every solution in collision, outside the limits, out of reach.
With a scene that has ``[[fish]]``, the fish are marked and each is said to be graspable or not
(and if not, the nearest base offset from which it would be).
"""

from __future__ import annotations

import math
import sys


def add_arguments(parser) -> None:
    parser.add_argument("--scene", help="scene TOML (default free space); its [[fish]] are marked on the map")
    parser.add_argument("--z", type=float, default=None, metavar="Z",
                        help="height of the horizontal plane [m] (default: 1.5 cm above the scene's floor, else -0.10)")
    parser.add_argument("--plane", choices=("xy", "xz", "yz"), default="xy",
                        help="the plane sampled: xy (horizontal, at --z), xz (at y = --at), yz (at x = --at)")
    parser.add_argument("--at", type=float, default=0.0, metavar="M", help="the fixed coordinate of an xz or yz plane [m]")
    parser.add_argument("--extent", type=float, default=0.45, metavar="M", help="half-size of the square sampled [m] (default 0.45)")
    parser.add_argument("--step", type=float, default=0.01, metavar="M", help="grid spacing [m] (default 0.01)")
    parser.add_argument("--out", metavar="MAP.png", default="reach.png", help="the map image (default reach.png)")


def run(args) -> int:
    from ..task.reach import fmt_offset, grasp_reachable, nearest_base_offset, plot_reach_map, reach_map
    from ..robot import load_robot
    from ..scene import Scene
    from ..task import scene_fish

    if not (math.isfinite(args.step) and 0.002 <= args.step <= 0.1):
        print(f"alpha5 reach: error: --step must be between 0.002 and 0.1 m, got {args.step}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.extent) and 0 < args.extent <= 1.0):
        print(f"alpha5 reach: error: --extent must be in (0, 1] m, got {args.extent}", file=sys.stderr)
        return 2
    scene = Scene.from_toml(args.scene) if args.scene else Scene()
    robot = load_robot()
    if args.plane == "xy":
        at = args.z
        if at is None:
            floors = [o for o in scene if o.kind == "halfspace" and o.spec["normal"][2] > 0.99]
            at = (max(float(o.spec["offset"]) for o in floors) + 0.015) if floors else -0.10
    else:
        at = args.at
    m = reach_map(robot, scene, plane=args.plane, at=at, extent=args.extent, step=args.step, progress=True)
    plot_reach_map(m, args.out, scene=scene)
    counts = m.counts()
    total = sum(counts.values())
    fixed = {"xy": "z", "xz": "y", "yz": "x"}[args.plane]
    print(f"{args.plane} plane at {fixed} = {at:.3f} m, {total} points at {args.step * 100:g} cm:")
    for name, n in counts.items():
        print(f"  {name:28s} {n:6d} ({100 * n / total:.1f} %)")
    rr = m.radial_range()
    if rr is not None:
        print(f"  reachable from {rr[0]:.3f} to {rr[1]:.3f} m from the base axis")
    for f in scene_fish(scene):
        if grasp_reachable(robot, scene, f):
            print(f"  fish {f.name!r}: has a collision-free grasp")
        else:
            off = nearest_base_offset(robot, scene, f)
            print(f"  fish {f.name!r}: no collision-free grasp from here; "
                  + (f"move the base by {fmt_offset(off)}" if off is not None else "no base offset within 0.16 m helps"))
    print(f"wrote {args.out}")
    return 0
