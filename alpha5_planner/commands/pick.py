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
    parser.add_argument("--start-jaws", type=float, default=0.0, metavar="M",
                        help="the jaws' opening at the start [m] (default 0: closed, as after power-up; the task "
                        "then opens them first, and that time is counted)")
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
    from ..pick import PHASE_SETTLE_S, Fish, PickOptions, base_swing_text, pick
    from ..robot import load_robot
    from ..scene import Scene

    if (args.emulator or args.port) and not args.record:
        return _fail("--record REC.csv is required with --emulator or --port")
    if not (math.isfinite(args.rate) and args.rate > 0):
        return _fail(f"--rate must be a positive number of Hz, got {args.rate}")
    scene = Scene.from_toml(args.scene) if args.scene else Scene()
    base = None
    if args.fish_name is not None:
        found = [f for f in scene.fish if f.name == args.fish_name]
        if not found:
            return _fail(f"no [[fish]] named {args.fish_name!r} in {args.scene}; fish are: "
                         f"{', '.join(f.name for f in scene.fish) or '(none)'}")
        base = found[0]
    elif args.fish is None and scene.fish:
        base = scene.fish[0]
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
    drop = np.asarray(args.drop, dtype=float) if args.drop is not None else scene.drop
    if drop is None:
        return _fail("give the drop point with --drop X Y Z, or a scene file with a [drop] table")
    if not args.approach_distance > 0:
        return _fail(f"--approach-distance must be a positive number of metres, got {args.approach_distance}")
    if not (math.isfinite(args.start_jaws) and 0.0 <= args.start_jaws <= 0.022):
        return _fail(f"--start-jaws must be an opening from 0 (closed) to 0.022 m (open), got {args.start_jaws}")
    from ..warmup import warm_up

    robot = load_robot()
    q_start = q_from_args(args.start, args.deg)
    print("loading the compiled kernels (compiling them on a fresh install) ...", flush=True)
    print(f"  ready in {warm_up(robot):.1f} s (not counted in the planning time)")
    options = PickOptions(method=args.method, rate_hz=args.rate, approach_distance=args.approach_distance,
                          retreat_distance=args.approach_distance, start_jaws=args.start_jaws)
    result = pick(robot, scene, fish, drop, q_start=q_start, options=options, seed=args.seed,
                  find_base_offset=not args.no_base_offset)
    print(f"pick {fish.name!r} at {np.round(fish.position, 3).tolist()} m -> drop {np.round(drop, 3).tolist()} m: "
          f"{result.status.value}")
    print(f"  {result.reason}")
    if result.success:
        print(f"  grasp at {fmt_q(result.grasp_q, args.deg)}; grip point "
              f"{np.linalg.norm(result.grasp_grip_point - fish.grasp_point) * 1000:.2f} mm from the grasp point")
        for p, (_, sec) in zip(result.phases, result.phase_seconds()):
            print(f"  {p.name:14s} {p.kind:5s} {sec:6.2f} s {len(p.path):4d} waypoints, jaws {p.path[0, 4] * 1000:.1f} -> "
                  f"{p.path[-1, 4] * 1000:.1f} mm, the fish {p.fish}" + (f" -> {p.fish_end}" if p.fish_end else ""))
        chk = result.extras["check"]
        n_arm = sum(1 for p, (_, sec) in zip(result.phases, result.phase_seconds()) if p.kind != "jaws" and sec > 0)
        print(f"  planned in {result.planning_time_s:.2f} s (planning; compiling excluded); the arm takes "
              f"{result.execution_time_s:.2f} s: {result.trajectory.duration:.2f} s of motion and {n_arm} x "
              f"{PHASE_SETTLE_S:.1f} s settling at the end of each arm phase, as the replay waits for it")
        print(f"  dense check of the whole trajectory: clear, {chk.min_distance * 1000:.1f} mm at the closest")
        swing = base_swing_text(result)
        if swing:
            print(f"  note: {swing}")
    if args.out:
        from ..execution import scene_fingerprint

        doc = result.to_json()
        doc["scene"] = scene_fingerprint(args.scene)  # replay and view check they are given the same scene
        Path(args.out).write_text(json.dumps(doc, indent=1))
        print(f"  wrote {args.out}" + (f" (alpha5 view --pick {args.out}, alpha5 replay {args.out} take it)" if result.success else ""))
    if args.trajectory_out:
        if result.success:
            result.trajectory.to_csv(args.trajectory_out)
            print(f"  wrote {args.trajectory_out}: {result.trajectory.duration:.2f} s of motion at {args.rate:g} Hz "
                  "(a phase column names each sample's phase)")
        else:
            print("  no trajectory written: the task cannot be done")
    if not result.success:
        return 3
    if args.emulator or args.port:
        from ..pick_replay import replay_task

        status = replay_task(result, emulator=args.emulator, port=args.port, record=args.record, rate_hz=args.rate,
                             deg=args.deg, scene=scene)
        return max(status, tracking_outputs(args.record, deg=args.deg, title=f"Pick of {fish.name!r}",
                                            planned_s=result.execution_time_s))
    return 0


def tracking_outputs(record, *, deg: bool = False, title: str = "Pick", plot=True, planned_s: float | None = None) -> int:
    """After a pick's replay, what ``alpha5 replay`` gives after a plan's: the tracking table of the
    arm phases (measured against commanded, the rows where the arm streams: the jaw phases and the
    jaws' move to their starting opening left out) and the commanded-vs-measured plot beside the
    recording (``REC.png``); the measured duration against the planned one. Returns 0, or 1 when the
    plot could not be written (the run is recorded all the same)."""
    from ..bridge.recording import Recording, format_tracking, plot_tracking, tracking_error
    from ..pick_replay import TaskRecording

    record = Path(record)
    if not record.is_file():
        return 0
    try:
        rec = TaskRecording.read(record)
    except Exception as e:  # noqa: BLE001 - a recording cut short is still kept; say why there is no table
        print(f"alpha5 pick: no tracking table: the recording {record} cannot be read back ({e})", file=sys.stderr)
        return 1
    arm = (np.all(np.isfinite(rec.cmd[:, :4]), axis=1) & np.all(np.isfinite(rec.meas[:, :4]), axis=1)
           & ~np.isin(rec.phase, ["open", "close", "release", "jaws to start"]))
    if len(rec.t) and planned_s is not None:
        measured = float(rec.t[-1] - rec.t[0])
        print(f"  the arm took {measured:.1f} s on the recording's clock; planned {planned_s:.1f} s "
              f"({100 * (measured - planned_s) / planned_s:+.0f} %)")
    if not arm.any():
        return 0
    r = Recording(t=rec.t[arm], cmd=rec.cmd[arm, :4], meas=rec.meas[arm, :4])
    print(format_tracking(tracking_error(r), deg=deg))
    if plot:
        out = record.with_suffix(".png")
        try:
            plot_tracking(r, out, title=title)
        except (OSError, ValueError, RuntimeError) as e:
            print(f"alpha5 pick: the run is recorded in {record}, but the plot {out} could not be written: {e}", file=sys.stderr)
            return 1
        print(f"plot: {out}")
    return 0


def replay_pick_file(args) -> int:
    """``alpha5 replay PICK.json``: stream a planned pick without planning it again (the file's
    phases timed as planned, :func:`alpha5_planner.pick.load_pick`), through the pick's replay
    (every phase's setpoints checked with the fish as that phase has it, jaws included), then the
    tracking table and the plot. The file's recorded scene must be the one given (``--scene``) unless
    ``--no-scene-check``."""
    from ..exceptions import Alpha5Error
    from ..execution import check_plan_scene
    from ..pick import load_pick
    from ..pick_replay import replay_task
    from ..scene import Scene

    try:
        doc = json.loads(Path(args.input).read_text())
        print(check_plan_scene(doc, args.scene, no_scene_check=args.no_scene_check, plan_name=str(args.input)))
        scene = Scene.from_toml(args.scene) if args.scene else Scene()
        result = load_pick(args.input, scene=scene)
    except Alpha5Error as e:
        print(f"alpha5 replay: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    print(f"pick {result.fish.name!r}: {len(result.phases)} phases, {result.execution_time_s:.2f} s planned "
          f"({result.trajectory.duration:.2f} s of motion), not planned again")
    status = replay_task(result, emulator=args.emulator, port=args.port, record=args.record, rate_hz=args.rate,
                         deg=args.deg, lead=args.lead, scene=scene)
    return max(status, tracking_outputs(args.record, deg=args.deg, title=f"Replay of {Path(args.input).name}",
                                        plot=not args.no_plot, planned_s=result.execution_time_s))
