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

import numpy as np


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
    parser.add_argument("--margin", type=float, default=0.005, metavar="M",
                        help="a cell is reachable only with more clearance than this [m] (default 0.005, the pick's "
                        "floor margin)")
    parser.add_argument("--no-base-offset", action="store_true",
                        help="for a fish without a grasp, do not search the base offset from which it would have one "
                        "(the search takes seconds per fish)")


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
    if not (math.isfinite(args.margin) and 0 <= args.margin <= 0.05):
        print(f"alpha5 reach: error: --margin must be a clearance from 0 to 0.05 m, got {args.margin}", file=sys.stderr)
        return 2
    extent = args.extent
    if args.plane == "xy":  # the map reaches every fish and the drop, with room round them
        marks = [f.position[:2] for f in scene_fish(scene)] + ([scene.drop[:2]] if scene.drop is not None else [])
        if marks:
            extent = max(extent, float(np.abs(np.array(marks)).max()) + 0.05)
    m = reach_map(robot, scene, plane=args.plane, at=at, extent=extent, step=args.step, progress=True, margin=args.margin)
    graspable = {f.name: grasp_reachable(robot, scene, f) for f in scene_fish(scene)}
    plot_reach_map(m, args.out, scene=scene, graspable=graspable)
    counts = m.counts()
    total = sum(counts.values())
    fixed = {"xy": "z", "xz": "y", "yz": "x"}[args.plane]
    print(f"{args.plane} plane at {fixed} = {at:.3f} m, {total} points at {args.step * 100:g} cm "
          f"(reachable: more than {args.margin * 1000:g} mm of clearance):")
    for name, n in counts.items():
        print(f"  {name:28s} {n:6d} ({100 * n / total:.1f} %)")
    rr = m.radial_range()
    if rr is not None:
        print(f"  reachable from {rr[0]:.3f} to {rr[1]:.3f} m from the base axis")
    if args.margin > 0:  # what the margin takes away: the cells reachable with less clearance than it
        from ..task.reach import REACHABLE

        m0 = reach_map(robot, scene, plane=args.plane, at=at, extent=extent, step=args.step, margin=0.0)
        extra = int((m0.cls == REACHABLE).sum() - (m.cls == REACHABLE).sum())
        r0 = m0.radial_range()
        if extra > 0 and r0 is not None:
            c = m0.clearance[(m0.cls == REACHABLE) & (m.cls != REACHABLE)] * 1000
            print(f"  without the margin {extra} more would be reachable from {r0[0]:.3f} to {r0[1]:.3f} m from the base "
                  f"axis, with {c.min():.2f}-{c.max():.2f} mm of clearance (--margin 0 maps them)")
    for f in scene_fish(scene):
        if graspable[f.name]:
            print(f"  fish {f.name!r}: has a collision-free grasp")
        elif args.no_base_offset:
            print(f"  fish {f.name!r}: no collision-free grasp from here (base offsets not searched: --no-base-offset)")
        else:
            off = nearest_base_offset(robot, scene, f, progress=True)
            print(f"  fish {f.name!r}: no collision-free grasp from here; "
                  + (f"move the base by {fmt_offset(off)} (alpha5 pick --base-offset {off[0]:g} {off[1]:g} {off[2]:g} plans "
                     "from there)" if off is not None else "no base offset within 0.16 m helps"))
    print(f"wrote {args.out}")
    return 0
