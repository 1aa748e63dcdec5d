"""``alpha5 pick``: pick a dead fish and drop it off (plan the whole task, optionally replay it).

The fish is given with ``--fish X Y Z`` (its centre, metres, base frame) or by the scene file's
``[[fish]]`` table (``--fish-name`` picks one; default the first), the drop point with ``--drop``
or the scene's ``[drop]``. Output contract: ``--out PICK.json`` (status, success, reason, fish,
drop, grasp {q, jaw_tip, grip_point}, phases [{name, path: [[base, shoulder, elbow, wrist, jaws],
...]}], radians and metres), ``--trajectory-out T.csv``
(``t,base,shoulder,elbow,wrist,jaws,v_base,...,v_jaws``).

The replay (``--emulator`` / ``--port``) goes through the bridge's one execution path
(:class:`alpha5_planner.bridge.session.ExecutionSession`), as ``alpha5 replay`` does: the port held
exclusively (any kind of port), the arm read and its own limits enforced on every phase, the
setpoints checked as streamed, the tracking and feedback guards, SIGINT / SIGTERM / SIGHUP handled
with or without a terminal, hold and standby of every device (the jaws included) on any stop, every
measured sample recorded. With ``--port`` the arm is read BEFORE planning and the task is planned
from where it is (``--start``, if given, must be where the arm is, within 2 deg), inside the arm's
own limits. The arm's own backstop (``--no-backstop`` turns it off): one choice of up to 4 boxes
and 4 cylinders over the whole task, the fish being picked left out (the open jaws straddle it,
then carry it), every other fish covered, installed and read back once before the first phase,
the collision flag stopping the task, the old volumes restored after.

Exit status: 0 the fish was picked and dropped (and, with ``--emulator`` / ``--port``, replayed);
3 it cannot be (the reason says why; for an unreachable fish also a base offset from which it
would be reachable); 2 bad input, or the replay refused before anything was sent; 1 the replay
stopped on a fault, the arm's collision flag included (or the port is in use); 128 + the signal when interrupted (130 SIGINT,
143 SIGTERM, 129 SIGHUP).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from ._common import add_deg_flag, add_q_argument, check_output, fmt_q, q_from_args, refuse_overwriting_inputs


def add_arguments(parser) -> None:
    parser.add_argument("--fish", nargs=3, type=float, metavar=("X", "Y", "Z"),
                        help="the fish's centre [m] in the arm's base frame (default: the scene's first [[fish]])")
    parser.add_argument("--fish-name", action="append", metavar="NAME",
                        help="pick this [[fish]] of the scene file (default the first); repeat it for several, picked in "
                        "the order that takes the least time (the quickest remaining first), each to the drop")
    parser.add_argument("--all-fish", action="store_true", help="pick every [[fish]] of the scene file (see --fish-name)")
    parser.add_argument("--fish-yaw", type=float, default=None, metavar="ANGLE",
                        help="heading of the fish's long axis about the vertical, radians or degrees with --deg "
                        "(default 0, or the scene's)")
    parser.add_argument("--fish-length", type=float, default=None, metavar="M", help="fish length [m] (default 0.12)")
    parser.add_argument("--fish-radius", type=float, default=None, metavar="M",
                        help="half the fish's thickness [m]; the jaws close to twice this (default 0.010; at most "
                        "0.0105: the 22 mm jaws must clear it by 0.5 mm per side)")
    parser.add_argument("--drop", nargs=3, type=float, metavar=("X", "Y", "Z"),
                        help="where the jaws release the fish [m] (default: the scene's [drop])")
    parser.add_argument("--scene", help="scene TOML (obstacles, and optionally [[fish]] and [drop]); default free space")
    add_q_argument(parser, "--start", "start configuration (base shoulder elbow wrist), radians or --deg "
                   "(default the rest pose 5 90 125 0 deg)", required=False)
    add_deg_flag(parser)
    from ._vehicle import add_vehicle_arguments

    add_vehicle_arguments(parser)  # the replay (--emulator / --port) reads the vehicle's pose
    parser.add_argument("--method", default="auto", help="planner of the free moves (default auto)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--approach-distance", type=float, default=0.04, metavar="M",
                        help="pre-grasp this far back along the jaws' axis; the straight approach and retreat, 0.005 to 0.2 m (default 0.04)")
    parser.add_argument("--start-jaws", type=float, default=0.0, metavar="M",
                        help="the jaws' opening at the start [m] (default 0: closed, as after power-up; the task "
                        "then opens them first, and that time is counted)")
    parser.add_argument("--no-base-offset", action="store_true",
                        help="for an unreachable fish, do not search the base offset from which it would be reachable")
    parser.add_argument("--base-offset", nargs=3, type=float, metavar=("DX", "DY", "DZ"),
                        help="plan as if the base were moved by this much [m] (base frame), e.g. the offset a refused "
                        "pick advised: the scene, its fish and drop (and --fish, --drop) are seen from there")
    parser.add_argument("--grasp-margin", type=float, default=0.003, metavar="M",
                        help="each open finger keeps this from the fish at the grasp and on the approach [m], as far as "
                        "the jaws allow (default 0.003; 22 mm jaws round a 20 mm fish allow 0.8 mm)")
    parser.add_argument("--floor-margin", type=float, default=0.005, metavar="M",
                        help="the open jaws keep this from the floor and walls at the grasp and on the approach [m] "
                        "(default 0.005)")
    parser.add_argument("--carry-margin", type=float, default=0.005, metavar="M",
                        help="the arm and the carried fish keep this from the scene on the carry [m] (default 0.005)")
    parser.add_argument("--out", metavar="PICK.json", help="write the task as JSON (the contract in the module docstring)")
    parser.add_argument("--trajectory-out", metavar="T.csv",
                        help="write the whole task as one timed trajectory CSV with a jaw column (SI)")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="sample rate of the trajectory and replay [Hz], 1 to 1000 (default 50)")
    parser.add_argument("--time-limit", type=float, default=120.0, metavar="S",
                        help="one overall limit for planning the whole task [s], at most 3600 (default 120): then the "
                        "status is 'time limit'")
    target = parser.add_mutually_exclusive_group()
    target.add_argument("--emulator", action="store_true", help="replay the task on an in-process emulator")
    target.add_argument("--port", metavar="URL",
                        help="replay the task on the arm at this serial port (or pty, socket://); the arm is read "
                        "first and the task planned from where it is")
    parser.add_argument("--record", metavar="REC.csv", help="recording of the replay (required with --emulator / --port)")
    from ._backstop import add_backstop_arguments

    add_backstop_arguments(parser)  # with --emulator / --port: over the whole task, the picked fish left out


#: Highest ``--rate`` [Hz]: the trajectory is sampled at it (the replay's own range is narrower).
MAX_RATE_HZ = 1000.0


def _fail(msg: str) -> int:
    print(f"alpha5 pick: error: {msg}", file=sys.stderr)
    return 2


def _fish_list(args, scene) -> list:
    """The fish to pick, in the order given: ``--all-fish``, the ``--fish-name``s, ``--fish``, else the scene's first."""
    from ..exceptions import ConfigurationError
    from ..task import scene_fish
    from ..task.pick import Fish

    fishes = scene_fish(scene)
    names = ", ".join(f.name for f in fishes) or "(none)"
    if args.all_fish:
        if not fishes:
            raise ConfigurationError(f"--all-fish: the scene {args.scene} has no [[fish]] table")
        chosen = list(fishes)
    elif args.fish_name:
        chosen = []
        for n in args.fish_name:
            found = [f for f in fishes if f.name == n]
            if not found:
                raise ConfigurationError(f"no [[fish]] named {n!r} in {args.scene}; fish are: {names}")
            chosen.append(found[0])
    elif args.fish is None and fishes:
        chosen = [fishes[0]]
    elif args.fish is None:
        raise ConfigurationError("give the fish with --fish X Y Z, or a scene file with a [[fish]] table")
    else:
        chosen = [None]
    if len(chosen) > 1 and any(v is not None for v in (args.fish, args.fish_yaw, args.fish_length, args.fish_radius)):
        raise ConfigurationError("--fish, --fish-yaw, --fish-length and --fish-radius describe one fish; "
                                 "with several fish give them in the scene file")
    out = []
    for base in chosen:
        kw = {} if base is None else dict(position=base.position, yaw=base.yaw, length=base.length, radius=base.radius,
                                          name=base.name, grasp=base.grasp)
        if args.fish is not None:
            kw["position"], kw["grasp"] = np.asarray(args.fish, dtype=float), None
        if args.fish_yaw is not None:
            kw["yaw"] = math.radians(args.fish_yaw) if args.deg else float(args.fish_yaw)
        if args.fish_length is not None:
            kw["length"] = args.fish_length
        if args.fish_radius is not None:
            kw["radius"] = args.fish_radius
        out.append(Fish(**kw))
    return out


def _without_fish(scene, names):
    """``scene`` whose [[fish]] no longer hold ``names`` (those already in the basket)."""
    from ..scene import Scene

    out = Scene(scene, name=scene.name, fish=tuple(f for f in scene.fish if f["name"] not in names), drop=scene.drop)
    return out


def _print_result(result, fish, drop, scene, args) -> None:
    from ..task.pick import PHASE_SETTLE_S, base_swing_text, grasp_tolerance

    print(f"pick {fish.name!r} at {np.round(fish.position, 3).tolist()} m -> drop {np.round(drop, 3).tolist()} m: "
          f"{result.status.value}")
    print(f"  {result.reason}")
    if not result.success:
        return
    print(f"  grasp at {fmt_q(result.grasp_q, args.deg)}; grip point "
          f"{np.linalg.norm(result.grasp_grip_point - fish.grasp_point) * 1000:.2f} mm from the grasp point")
    tol = grasp_tolerance(result, scene)
    if tol is not None:
        print(f"  the fish may lie {tol['across'] * 1000:.1f} mm off across its axis (the open fingers' clearance) and "
              f"{tol['along'] * 1000:.0f} mm along it before a finger lands on it; the open jaws "
              f"{tol['floor'] * 1000:.1f} mm above the floor" if np.isfinite(tol["floor"]) else
              f"  the fish may lie {tol['across'] * 1000:.1f} mm off across its axis and {tol['along'] * 1000:.0f} mm along it")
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


def _numbered(path, name: str, several: bool) -> Path | None:
    if path is None:
        return None
    path = Path(path)
    return path.with_name(f"{path.stem}-{name}{path.suffix}") if several else path


def run(args) -> int:
    import contextlib

    from ..bridge.session import Interrupted, exit_code

    with contextlib.ExitStack() as stack:
        try:
            return _run(args, stack)
        except Interrupted as e:  # while planning, inside the session: nothing had moved
            print(f"alpha5 pick: interrupted ({e.name}) before anything moved", file=sys.stderr)
            return exit_code(e)


def _open_session(args, stack):
    """``--port``: hold the port, handle signals and read the arm, before planning (nothing sent)."""
    from ..bridge.session import ExecutionSession

    return stack.enter_context(ExecutionSession(args.port, command="pick", rate_hz=args.rate, lead=0.1, say=print))


def _run(args, stack) -> int:
    from ..exceptions import Alpha5Error
    from ..task.pick import PickOptions, pick
    from ..robot import load_robot
    from ..scene import Scene

    if (args.emulator or args.port) and not args.record:
        return _fail("--record REC.csv is required with --emulator or --port")
    if not (math.isfinite(args.rate) and 1.0 <= args.rate <= MAX_RATE_HZ):
        return _fail(f"--rate must be between 1 and {MAX_RATE_HZ:g} Hz, got {args.rate:g}")
    outputs = {flag: check_output(value, flag) for flag, value in
               (("--out", args.out), ("--trajectory-out", args.trajectory_out), ("--record", args.record))}
    refuse_overwriting_inputs(outputs, {}, args.scene)  # before any work: no output overwrites an input
    scene = Scene.from_toml(args.scene) if args.scene else Scene()
    if args.base_offset is not None:
        from ..task.reach import shifted_scene

        if not all(math.isfinite(v) and abs(v) <= 1.0 for v in args.base_offset):
            return _fail(f"--base-offset must be 3 offsets within 1 m, got {args.base_offset}")
        scene = shifted_scene(scene, args.base_offset)  # the base moved: obstacles, fish and drop seen from there
        print(f"the base moved by {np.round(args.base_offset, 3).tolist()} m (base frame): the scene, its fish and "
              "its drop seen from there")
    try:
        from ._vehicle import vehicle_plan

        vehicle = vehicle_plan(args)  # --vehicle: a tank-frame scene with a [vehicle] pose, or refused
        fishes = _fish_list(args, scene)
        options = PickOptions(method=args.method, rate_hz=args.rate, approach_distance=args.approach_distance,
                              retreat_distance=args.approach_distance, start_jaws=args.start_jaws,
                              grasp_margin=args.grasp_margin, floor_margin=args.floor_margin, carry_margin=args.carry_margin,
                              time_limit=args.time_limit)
    except Alpha5Error as e:
        return _fail(str(e))
    for f in fishes:
        if f.radius > options.largest_radius() + 1e-12:
            return _fail(f"fish {f.name!r}: radius {f.radius} m cannot be gripped: the jaws open {0.022 * 1000:.0f} mm, "
                         f"so with {options.min_grasp_margin * 1000:.1f} mm per side the largest radius is "
                         f"{options.largest_radius():.4f} m")
    drop = np.asarray(args.drop, dtype=float) if args.drop is not None else scene.drop
    if drop is None:
        return _fail("give the drop point with --drop X Y Z, or a scene file with a [drop] table")
    if args.base_offset is not None and args.drop is not None:
        drop = drop - np.asarray(args.base_offset, dtype=float)
    from ..task.pick import LINE_RANGE

    if not (LINE_RANGE[0] <= args.approach_distance <= LINE_RANGE[1]):
        return _fail(f"--approach-distance must be between {LINE_RANGE[0]} and {LINE_RANGE[1]} m, got {args.approach_distance:g}")
    if not (math.isfinite(args.start_jaws) and 0.0 <= args.start_jaws <= 0.022):
        return _fail(f"--start-jaws must be an opening from 0 (closed) to 0.022 m (open), got {args.start_jaws}")
    from ..warmup import warm_up

    robot = load_robot()
    q_start = q_from_args(args.start, args.deg)
    session = None
    if args.port:
        from ..bridge.session import PortInUseError

        try:
            session = _open_session(args, stack)
        except PortInUseError as e:
            print(f"alpha5 pick: error: {e}; nothing was sent", file=sys.stderr)
            return 1
        except Alpha5Error as e:
            return _fail(f"the arm at {args.port} was read before planning and refused: {e}; nothing was sent")
        if q_start is not None:
            off = np.abs(session.q - q_start)
            if np.any(off > math.radians(2.0)):
                return _fail(f"the arm is at {fmt_q(session.q, args.deg)}, {np.degrees(off.max()):.2f} deg from --start "
                             f"{fmt_q(q_start, args.deg)} (allowed 2 deg); omit --start to plan from where the arm is, "
                             "or move it there first (alpha5 replay --approach)")
        q_start = session.q
        robot = session.narrowed(robot)  # plan inside the arm's own limits and speeds
        print(f"the arm at {args.port} is at {fmt_q(q_start, args.deg)}: the task starts there")
    print("loading the compiled kernels (compiling them on a fresh install) ...", flush=True)
    print(f"  ready in {warm_up(robot):.1f} s (not counted in the planning time)")
    several = len(fishes) > 1
    results = []
    done: list[str] = []
    remaining = list(fishes)
    jaws = args.start_jaws
    while remaining:
        # every fish still in the tank is an obstacle; of those to pick, the quickest first
        here = _without_fish(scene, done) if done else scene
        tries = []
        for f in remaining:
            o = dataclasses.replace(options, start_jaws=jaws)
            r = pick(robot, here, f, drop, q_start=q_start, options=o, seed=args.seed,
                     find_base_offset=not args.no_base_offset)
            tries.append((r.execution_time_s if r.success else float("inf"), f, r))
            if not several:
                break
        _, f, result = min(tries, key=lambda x: x[0])
        if several and len(remaining) > 1:
            print(f"of {', '.join(repr(x.name) for x in remaining)}, {f.name!r} is the quickest next "
                  f"({', '.join(f'{x.name} {t:.1f} s' for t, x, _ in tries)})")
        _print_result(result, f, drop, here, args)
        results.append((f, result, here))
        remaining = [x for x in remaining if x is not f]
        done.append(f.name)
        if not result.success:
            break
        jaws = 0.022  # the jaws end open over the drop
    if several:
        ok = [r for _, r, _ in results if r.success]
        print(f"{len(ok)} of {len(fishes)} fish picked and dropped, in the order {', '.join(f.name for f, _, _ in results)}; "
              f"the arm takes {sum(r.execution_time_s for r in ok):.2f} s in all")
    from ..execution import scene_fingerprint

    for f, result, here in results:
        out = _numbered(args.out, f.name, several)
        if out:
            doc = result.to_json()
            doc["scene"] = scene_fingerprint(args.scene)  # replay and view check they are given the same scene
            if args.base_offset is not None:
                doc["base_offset_applied"] = [float(v) for v in args.base_offset]
            doc["fish_in_tank"] = [x["name"] for x in here.fish if x["name"] != f.name]  # the obstacles of this pick
            out.write_text(json.dumps(doc, indent=1))
            print(f"  wrote {out}" + (f" (alpha5 view --pick {out}, alpha5 replay {out} take it)" if result.success else ""))
        tout = _numbered(args.trajectory_out, f.name, several)
        if tout:
            if result.success:
                result.trajectory.to_csv(tout)
                print(f"  wrote {tout}: {result.trajectory.duration:.2f} s of motion at {args.rate:g} Hz "
                      "(a phase column names each sample's phase)")
            else:
                print("  no trajectory written: the task cannot be done")
    if not all(r.success for _, r, _ in results) or len(results) < len(fishes):
        return 3
    if args.emulator or args.port:
        from ..task.pick_replay import replay_task
        from ._backstop import backstop_starter, choose_pick

        status = 0
        for f, result, here in results:
            rec = _numbered(args.record, f.name, several)
            try:
                backstop = choose_pick(args, robot, here, result)
            except Alpha5Error as e:
                print(f"alpha5 pick: replay refused, nothing was sent: {e}", file=sys.stderr)
                return 2
            status = replay_task(result, emulator=args.emulator, port=args.port, record=str(rec), rate_hz=args.rate,
                                 deg=args.deg, scene=here, session=session, vehicle=_vehicle_starter(vehicle),
                                 backstop=backstop_starter(backstop, rec))
            status = max(status, tracking_outputs(rec, deg=args.deg, title=f"Pick of {f.name!r}",
                                                  planned_s=result.execution_time_s))
            if status:
                return status
        return status
    return 0


def _vehicle_starter(plan):
    """What the task's replay starts the vehicle's pose stream with (None without ``--vehicle``)."""
    if plan is None:
        return None
    import functools

    from ._vehicle import vehicle_link

    return functools.partial(vehicle_link, plan)


def tracking_outputs(record, *, deg: bool = False, title: str = "Pick", plot=True, planned_s: float | None = None) -> int:
    """After a pick's replay, what ``alpha5 replay`` gives after a plan's: the tracking table of the
    arm phases (measured against commanded, the rows where the arm streams: the jaw phases and the
    jaws' move to their starting opening left out) and the commanded-vs-measured plot beside the
    recording (``REC.png``); the measured duration against the planned one. Returns 0, or 1 when the
    plot could not be written (the run is recorded all the same)."""
    from ..bridge.recording import Recording, format_tracking, plot_tracking, tracking_error
    from ..task.pick_replay import TaskRecording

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
    from ..task.pick import load_pick, pick_scene
    from ..task.pick_replay import replay_task
    from ..scene import Scene

    try:
        from ._vehicle import vehicle_plan

        vehicle = vehicle_plan(args)  # --vehicle: a tank-frame scene with a [vehicle] pose, or refused
        doc = json.loads(Path(args.input).read_text())
        print(check_plan_scene(doc, args.scene, no_scene_check=args.no_scene_check, plan_name=str(args.input)))
        scene = pick_scene(Scene.from_toml(args.scene) if args.scene else Scene(), doc)
        result = load_pick(args.input, scene=scene)
        from ..robot import load_robot
        from ._backstop import backstop_starter, choose_pick

        backstop = choose_pick(args, load_robot(), scene, result)  # the whole task, the picked fish left out
    except Alpha5Error as e:
        print(f"alpha5 replay: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    print(f"pick {result.fish.name!r}: {len(result.phases)} phases, {result.execution_time_s:.2f} s planned "
          f"({result.trajectory.duration:.2f} s of motion), not planned again")
    status = replay_task(result, emulator=args.emulator, port=args.port, record=args.record, rate_hz=args.rate,
                         deg=args.deg, lead=args.lead, scene=scene, vehicle=_vehicle_starter(vehicle),
                         backstop=backstop_starter(backstop, args.record))
    return max(status, tracking_outputs(args.record, deg=args.deg, title=f"Replay of {Path(args.input).name}",
                                        plot=not args.no_plot, planned_s=result.execution_time_s))
