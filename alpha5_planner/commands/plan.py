"""``alpha5 plan``: plan a path between two configurations and write it (and a trajectory)."""

from __future__ import annotations

import json
import sys

from ._common import (add_deg_flag, add_q_argument, check_output, fmt_q, positive_float, positive_int, q_from_args,
                      refuse_overwriting_inputs, seed_int)


def add_arguments(parser) -> None:
    add_q_argument(parser, "--start", "start configuration (base shoulder elbow wrist), radians or --deg")
    add_q_argument(parser, "--goal", "goal configuration (base shoulder elbow wrist), radians or --deg")
    add_deg_flag(parser)
    parser.add_argument("--scene", help="scene TOML file of obstacles (default: free space)")
    parser.add_argument("--method", default="auto",
                        help="planner: auto (default), pf, thesis, thesis-walk, thesis-wolfe, ompl-rrtconnect")
    parser.add_argument("--gains", nargs=4, type=float, metavar=("G1", "G2", "G3", "G4"),
                        help="attractive gains: thesis methods, gamma of DH origins 1..4; pf and auto, joint weights")
    parser.add_argument("--max-iterations", type=positive_int, help="descent iteration cap (thesis: 1000, 3000 with obstacles; pf: 2000)")
    parser.add_argument("--seed", type=seed_int, default=0, help="random seed, a whole number >= 0 (same seed, same path; default 0)")
    parser.add_argument("--out", help="write the plan as JSON (status, success, path in radians, iterations, time_s, obstacle and self "
                        "clearance [m] with their pairs); its folder must exist")
    parser.add_argument("--trajectory-out", help="write a timed trajectory CSV (t, joints, velocities; SI) within the rated speeds")
    parser.add_argument("--rate", type=positive_float, default=50.0, help="sample rate of --trajectory-out [Hz] (default 50)")
    parser.add_argument("--plot", help="write the thesis's figures of the path as a PNG")
    parser.add_argument("--time-limit", type=float, default=30.0, metavar="S",
                        help="one overall limit for planning and its checks [s], at most 3600 (default 30): "
                        "then the status is 'time limit'")


def _options(args) -> dict | None:
    opts: dict = {}
    thesis = args.method.startswith("thesis")
    if args.gains is not None:
        if thesis:
            opts["gains"] = tuple(args.gains)
        elif args.method in ("pf", "auto"):
            opts["joint_weights"] = tuple(args.gains)
    if args.max_iterations is not None:
        opts["max_iterations"] = args.max_iterations
    if args.method == "auto" and opts:
        return {"pf": opts}
    return opts or None


def run(args) -> int:
    from ..planning.core import plan, timed_trajectory
    from ..robot import load_robot
    from ..scene import Scene

    # every input checked before any work: joint values, output folders, the scene
    q_start = q_from_args(args.start, args.deg, "--start")
    q_goal = q_from_args(args.goal, args.deg, "--goal")
    outputs = {flag: check_output(value, flag) for flag, value in
               (("--out", args.out), ("--trajectory-out", args.trajectory_out), ("--plot", args.plot))}
    refuse_overwriting_inputs(outputs, {}, args.scene)
    from ..collision.deadline import check_time_limit

    check_time_limit(args.time_limit, "--time-limit")
    robot = load_robot()
    scene = Scene.from_toml(args.scene) if args.scene else Scene()
    result = plan(robot, scene, q_start, q_goal, method=args.method, options=_options(args), seed=args.seed,
                  time_limit=args.time_limit)
    print(f"{result.method}: {result.status.value} - {result.message}")
    print(f"  {len(result.path)} waypoints, {result.iterations} iterations, {result.time_s * 1000:.1f} ms, "
          f"path length {result.path_length():.3f} rad")
    print(f"  {result.clearance_text()} (real arm, densified path)")
    print(f"  end {fmt_q(result.path[-1], args.deg)}; goal {fmt_q(q_goal, args.deg)}")
    if outputs["--out"]:
        from ..execution import scene_fingerprint

        doc = result.to_json()
        doc["scene"] = scene_fingerprint(args.scene)  # replay checks it is given the same scene
        outputs["--out"].write_text(json.dumps(doc, indent=1))
        print(f"  wrote {args.out}")
    if args.trajectory_out:
        if not result.success:
            print("  no trajectory written: the plan did not reach the goal")
        else:
            traj, how = timed_trajectory(robot, scene, result.path, rate_hz=args.rate)
            traj.sample(args.rate).to_csv(args.trajectory_out)
            print(f"  wrote {args.trajectory_out}: {traj.duration:.2f} s at {args.rate:g} Hz ({how})")
    if args.plot:
        from ..plots import plot_plan

        try:
            plot_plan(robot, result, scene, args.plot)
        except (OSError, ValueError, RuntimeError) as e:  # the plan itself is kept (and written above)
            print(f"alpha5 plan: the plan is done, but --plot {args.plot} could not be written: {e}", file=sys.stderr)
            return 1
        print(f"  wrote {args.plot}")
    return 0 if result.success else 1
