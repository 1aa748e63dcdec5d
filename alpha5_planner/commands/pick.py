"""``alpha5 pick``: pick a dead fish and drop it off (plan the whole task, optionally replay it).

The fish is given with ``--fish X Y Z`` (its centre, metres, base frame) or by the scene file's
``[[fish]]`` table (``--fish-name`` picks one; default the first), the drop point with ``--drop``
or the scene's ``[drop]``. Output contract: ``--out PICK.json`` (status, success, reason, fish,
drop, grasp {q, jaw_tip, grip_point}, phases [{name, path: [[base, shoulder, elbow, wrist, jaws],
...]}], radians and metres), ``--trajectory-out T.csv``
(``t,base,shoulder,elbow,wrist,jaws,v_base,...,v_jaws``).

Exit status: 0 the fish was picked and dropped (and, with ``--emulator`` / ``--port``, replayed);
3 it cannot be (the reason says why; for an unreachable fish also a base offset from which it
would be reachable); 2 bad input; 1 the replay stopped on a fault.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from ._common import add_deg_flag, add_q_argument, fmt_q, q_from_args


def add_arguments(parser) -> None:
    parser.add_argument("--fish", nargs=3, type=float, metavar=("X", "Y", "Z"),
                        help="the fish's centre [m] in the arm's base frame (default: the scene's first [[fish]])")
    parser.add_argument("--fish-name", help="pick this [[fish]] of the scene file (default the first)")
    parser.add_argument("--fish-yaw", type=float, default=None, metavar="DEG",
                        help="heading of the fish's long axis about the vertical [deg] (default 0, or the scene's)")
    parser.add_argument("--fish-length", type=float, default=None, metavar="M", help="fish length [m] (default 0.12)")
    parser.add_argument("--fish-radius", type=float, default=None, metavar="M",
                        help="half the fish's thickness [m]; the jaws close to twice this (default 0.010; at most 0.011)")
    parser.add_argument("--drop", nargs=3, type=float, metavar=("X", "Y", "Z"),
                        help="where the jaws release the fish [m] (default: the scene's [drop])")
    parser.add_argument("--scene", help="scene TOML (obstacles, and optionally [[fish]] and [drop]); default free space")
    add_q_argument(parser, "--start", "start configuration (base shoulder elbow wrist), radians or --deg "
                   "(default the rest pose 5 90 125 0 deg)", required=False)
    add_deg_flag(parser)
    parser.add_argument("--method", default="auto", help="planner of the free moves (default auto)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--approach-distance", type=float, default=0.04, metavar="M",
                        help="pre-grasp this far back along the jaws' axis; the straight approach and retreat (default 0.04)")
    parser.add_argument("--no-base-offset", action="store_true",
                        help="for an unreachable fish, do not search the base offset from which it would be reachable")
    parser.add_argument("--out", metavar="PICK.json", help="write the task as JSON (the contract in the module docstring)")
    parser.add_argument("--trajectory-out", metavar="T.csv",
                        help="write the whole task as one timed trajectory CSV with a jaw column (SI)")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="sample rate of the trajectory and replay [Hz] (default 50)")
    target = parser.add_mutually_exclusive_group()
    target.add_argument("--emulator", action="store_true", help="replay the task on an in-process emulator")
    target.add_argument("--port", metavar="URL", help="replay the task on the arm at this serial port (or pty, socket://)")
    parser.add_argument("--record", metavar="REC.csv", help="recording of the replay (required with --emulator / --port)")


def _fail(msg: str) -> int:
    print(f"alpha5 pick: error: {msg}", file=sys.stderr)
    return 2


def run(args) -> int:
    from ..exceptions import Alpha5Error
    from ..task.pick import Fish, PickOptions, pick
    from ..robot import load_robot
    from ..scene import Scene
    from ..task import scene_drop, scene_fish

    if (args.emulator or args.port) and not args.record:
        return _fail("--record REC.csv is required with --emulator or --port")
    if not (math.isfinite(args.rate) and args.rate > 0):
        return _fail(f"--rate must be a positive number of Hz, got {args.rate}")
    scene = Scene.from_toml(args.scene) if args.scene else Scene()
    fishes = scene_fish(scene)
    base = None
    if args.fish_name is not None:
        found = [f for f in fishes if f.name == args.fish_name]
        if not found:
            return _fail(f"no [[fish]] named {args.fish_name!r} in {args.scene}; fish are: "
                         f"{', '.join(f.name for f in fishes) or '(none)'}")
        base = found[0]
    elif args.fish is None and fishes:
        base = fishes[0]
    if args.fish is None and base is None:
        return _fail("give the fish with --fish X Y Z, or a scene file with a [[fish]] table")
    kw = {}
    if base is not None:
        kw = dict(position=base.position, yaw=base.yaw, length=base.length, radius=base.radius, name=base.name, grasp=base.grasp)
    if args.fish is not None:
        kw["position"], kw["grasp"] = np.asarray(args.fish, dtype=float), None
    if args.fish_yaw is not None:
        kw["yaw"] = math.radians(args.fish_yaw)
    if args.fish_length is not None:
        kw["length"] = args.fish_length
    if args.fish_radius is not None:
        kw["radius"] = args.fish_radius
    try:
        fish = Fish(**kw)
    except Alpha5Error as e:
        return _fail(str(e))
    drop = np.asarray(args.drop, dtype=float) if args.drop is not None else scene_drop(scene)
    if drop is None:
        return _fail("give the drop point with --drop X Y Z, or a scene file with a [drop] table")
    if not args.approach_distance > 0:
        return _fail(f"--approach-distance must be a positive number of metres, got {args.approach_distance}")
    robot = load_robot()
    q_start = q_from_args(args.start, args.deg)
    options = PickOptions(method=args.method, rate_hz=args.rate, approach_distance=args.approach_distance,
                          retreat_distance=args.approach_distance)
    result = pick(robot, scene, fish, drop, q_start=q_start, options=options, seed=args.seed,
                  find_base_offset=not args.no_base_offset)
    print(f"pick {fish.name!r} at {np.round(fish.position, 3).tolist()} m -> drop {np.round(drop, 3).tolist()} m: "
          f"{result.status.value}")
    print(f"  {result.reason}")
    if result.success:
        print(f"  grasp at {fmt_q(result.grasp_q, args.deg)}; grip point "
              f"{np.linalg.norm(result.grasp_grip_point - fish.grasp_point) * 1000:.2f} mm from the grasp point")
        for p in result.phases:
            print(f"  {p.name:14s} {p.kind:5s} {len(p.path):4d} waypoints, jaws {p.path[0, 4] * 1000:.1f} -> "
                  f"{p.path[-1, 4] * 1000:.1f} mm{'  (carrying)' if p.carrying else ''}")
        chk = result.extras["check"]
        print(f"  planned in {result.planning_time_s:.2f} s; the task takes {result.execution_time_s:.2f} s; "
              f"dense check of the whole trajectory: clear, {chk.min_distance * 1000:.1f} mm at the closest")
    if args.out:
        Path(args.out).write_text(json.dumps(result.to_json(), indent=1))
        print(f"  wrote {args.out}")
    if args.trajectory_out:
        if result.success:
            result.trajectory.to_csv(args.trajectory_out)
            print(f"  wrote {args.trajectory_out}: {result.trajectory.duration:.2f} s at {args.rate:g} Hz")
        else:
            print("  no trajectory written: the task cannot be done")
    if not result.success:
        return 3
    if args.emulator or args.port:
        from ..task.pick_replay import replay_task

        return replay_task(result, emulator=args.emulator, port=args.port, record=args.record, rate_hz=args.rate,
                           deg=args.deg, scene=scene)
    return 0
