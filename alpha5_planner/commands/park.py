"""``alpha5 park``: where the vehicle should park for each fish, and the order to visit them.

The scene file is read in its own frame as the tank's (z up; its ``[vehicle]`` table gives the
mount, the vehicle's body and, as ``pose``, where the vehicle is now; without one, the vehicle is
where it puts the arm's base at the file's origin). For each fish (``--fish-name``, default all):
vehicle poses resting on the floor or hovering, the vehicle's box clear of the tank, from which the
whole pick is planned and stays clear with the base off by up to ``--drift`` (or the largest
fraction of it that any pose allows: each pose states its drift). Prints them ranked, orders the
fish for the least travel, draws the tank from above (``--out``).

Exit status: 0 every fish has a pose; 3 some fish has none; 2 bad input.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("--scene", required=True, help="scene TOML in the tank's frame (walls, floor, fittings, [[fish]])")
    parser.add_argument("--fish-name", action="append", metavar="NAME", help="park for this [[fish]] (repeatable; default all)")
    parser.add_argument("--drift", nargs=2, type=float, default=(0.03, 5.0), metavar=("M", "DEG"),
                        help="the robustness asked: the base may be off by M metres in x, y and z and DEG degrees of yaw "
                             "(default 0.03 5)")
    parser.add_argument("--drop", nargs=3, type=float, metavar=("X", "Y", "Z"),
                        help="where the jaws drop the fish [m] (default a basket on the vehicle: -0.20 0 0.30 in the arm's base frame)")
    parser.add_argument("--drop-frame", choices=("vehicle", "tank"), default="vehicle",
                        help="the frame of --drop: vehicle (the arm's base frame, moving with it; default) or tank")
    parser.add_argument("--poses", type=int, default=3, metavar="N", help="robust poses wanted per fish (default 3)")
    parser.add_argument("--hover", type=float, nargs="*", default=[0.02], metavar="M",
                        help="hovering heights above resting tried [m] (default 0.02; none: resting only)")
    parser.add_argument("--no-replan", action="store_true",
                        help="do not plan the whole pick again from every corner of the drift box (faster; the planned "
                             "pick is still re-checked at every corner)")
    parser.add_argument("--budget", type=float, default=180.0, metavar="S",
                        help="time per fish for the grasp and pick planning of the candidates that pass the cheap tests [s] (default 180)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the pick planner (default 0)")
    parser.add_argument("--out", metavar="PARK.png", default="park.png", help="the tank from above (default park.png)")
    parser.add_argument("--json", metavar="PARK.json", help="write the poses and the order as JSON (metres, radians)")
    parser.add_argument("--scenes-out", metavar="DIR",
                        help="write, for each fish, the scene with the vehicle at its best pose ([vehicle] pose; the drop "
                             "in the tank's frame) as DIR/<scene>_<fish>.toml, for alpha5 pick --scene")


def _fail(msg: str) -> int:
    print(f"alpha5 park: error: {msg}", file=sys.stderr)
    return 2


def run(args) -> int:
    import numpy as np

    from ..robot import load_robot
    from ..vehicle.park import ParkOptions, park_poses, plot_park, route_length, visit_order
    from ..vehicle.tank import Drift, Tank

    m, deg = args.drift
    if not (math.isfinite(m) and 0 <= m <= 0.2 and math.isfinite(deg) and 0 <= deg <= 30):
        return _fail(f"--drift must be 0-0.2 m and 0-30 deg, got {m} {deg}")
    if args.poses < 1:
        return _fail(f"--poses must be at least 1, got {args.poses}")
    if not all(math.isfinite(h) and 0 < h <= 0.5 for h in args.hover):
        return _fail(f"--hover heights must be in (0, 0.5] m, got {args.hover}")
    if not (math.isfinite(args.budget) and args.budget > 0):
        return _fail(f"--budget must be a positive number of seconds, got {args.budget}")
    tank = Tank.from_toml(args.scene)
    if tank.floor is None:
        return _fail(f"{args.scene} has no floor (a half-space with its normal up); parking needs one")
    from ..task import scene_fish

    fish = list(scene_fish(tank.scene))
    if args.fish_name:
        names = {f.name for f in fish}
        unknown = [n for n in args.fish_name if n not in names]
        if unknown:
            return _fail(f"no [[fish]] named {unknown[0]!r} in {args.scene}; fish are: {', '.join(sorted(names)) or '(none)'}")
        fish = [f for f in fish if f.name in args.fish_name]
    if not fish:
        return _fail(f"{args.scene} has no [[fish]] to park for")
    start = tank.current or tank.pose_of_base(np.eye(3), np.zeros(3))
    options = ParkOptions(drift=Drift(m, m, math.radians(deg)), wanted=args.poses, hover=tuple(args.hover),
                          drop_frame=args.drop_frame, time_budget_s=args.budget, seed=args.seed,
                          replan_corners=not args.no_replan)
    drop = None if args.drop is None else np.asarray(args.drop, float)
    robot = load_robot()
    print(f"tank {tank.scene.name!r}: floor at z = {tank.floor:.3f} m; vehicle {tank.body.tolist()} m, now at {start}")
    plans = []
    for f in fish:
        plan = park_poses(robot, tank, f, drop, options=options, start=start)
        plans.append(plan)
        print(f"fish {f.name!r} at {np.round(f.position, 3).tolist()} m: {len(plan.poses)} pose(s), {plan.tried} tried in "
              f"{plan.time_s:.1f} s (rejected: {', '.join(f'{k} {v}' for k, v in plan.rejected.items() if v) or 'none'})")
        for k, p in enumerate(plan.poses):
            print(f"  {k + 1}. {p.pose} {'resting' if p.resting else 'hovering'}; robust to {p.drift}: clearance "
                  f"{p.clearance * 1000:.1f} mm at the worst corner; body {p.body_clearance * 1000:.0f} mm from the tank "
                  f"({p.body_drift_clearance * 1000:.0f} mm under drift); pick {p.pick.execution_time_s:.1f} s")
    have = [k for k, p in enumerate(plans) if p.best is not None]
    order = [have[i] for i in visit_order([plans[k].best.pose for k in have], start)]
    if len(have) > 1:
        L = route_length([plans[k].best.pose for k in order], list(range(len(order))), start)
        print(f"order for the least travel: {' -> '.join(plans[k].fish.name for k in order)} ({L:.2f} m)")
    plot_park(tank, plans, args.out, order=order, start=start)
    print(f"wrote {args.out}")
    if args.scenes_out:
        from ..scene import Scene
        from ..vehicle.park import VEHICLE_REST_Q

        out = Path(args.scenes_out)
        out.mkdir(parents=True, exist_ok=True)
        start_deg = " ".join(f"{v:g}" for v in np.round(np.degrees(VEHICLE_REST_Q), 3))
        for p in plans:
            if p.best is None:
                continue
            R, t = tank.base_pose(p.best.pose)
            d_base = np.asarray(p.best.pick.drop, float)  # the drop as planned, in the base frame
            scene = Scene(tank.scene.obstacles, name=tank.scene.name, fish=tank.scene.fish, drop=R @ d_base + t,
                          vehicle={**tank.scene.vehicle, "pose": p.best.pose.vector()} if tank.scene.vehicle else
                          {"pose": p.best.pose.vector(), "mount": tank.mount, "body": tank.body})
            path = out / f"{Path(args.scene).stem}_{p.fish.name}.toml"
            scene.to_toml(path)
            print(f"wrote {path}: alpha5 pick --scene {path} --fish-name {p.fish.name} --start {start_deg} --deg")
    if args.json:
        Path(args.json).write_text(json.dumps({"order": [plans[k].fish.name for k in order],
                                               "fish": {p.fish.name: [pp.to_json() for pp in p.poses] for p in plans}}, indent=1))
        print(f"wrote {args.json}")
    return 0 if len(have) == len(plans) else 3
