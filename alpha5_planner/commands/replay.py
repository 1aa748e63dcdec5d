"""``alpha5 replay``: move the arm (or the emulator) through a plan or trajectory and record it.

Input: the JSON that ``alpha5 plan --out`` writes (a geometric path, re-timed here at
``--speed-fraction`` of the rated speeds through the collision-checked
``planning.timed_trajectory``) or a trajectory CSV (``t,base,shoulder,elbow,wrist,v_base,...``).
A plan records the scene it was planned in (path and sha256); it is replayed only with that scene
(``--scene``), unless ``--no-scene-check``; a CSV records none, so it needs ``--scene`` or
``--no-scene-check`` too (then it is checked against the arm itself only).
With the port open, before any setpoint, the arm is read (its own POSITION_LIMITS,
VELOCITY_LIMITS, MODE, HARDWARE_STATUS, heartbeats: :mod:`alpha5_planner.bridge.arm_info`) and a
trajectory it would not follow, a fault or a line saturated by heartbeats is refused too.

What is sent is what is checked (:mod:`alpha5_planner.execution`): the exact setpoints the
streamer will send at ``--rate`` and ``--lead`` are checked against the joint limits (the model's
and, once read from it, the arm's own), the speeds and accelerations, the scene and the arm
itself, densely, first from the trajectory's start before the port is opened and again from the
arm's measured position before the first setpoint. Then the setpoints are streamed (never
skipping one: a stalled host pauses the trajectory), recorded to ``--record`` as they go, and the
tracking error and a plot of commanded against measured joints are written.

The arm's own backstop: before the first setpoint, up to 4 boxes and 4 cylinders covering every
obstacle of the scene (``--scene``, or ``--backstop-scene``) the motion comes within
``--backstop-near`` of are sent to the arm's kinematics controller and read back
(:mod:`alpha5_planner.bridge.keepout`, :func:`alpha5_planner.collision.backstop.choose_backstop`);
an arm that does not hold them is refused (exit 2). The arm's collision flag, polled every 5
ticks, stops the run like the tracking guard (exit 1); the volumes and the arm's last report go to
``REC.backstop.json``; the old volumes are written back at the end. ``--no-backstop`` turns it
off, and the run says so.

The run goes through the bridge's one execution path,
:class:`alpha5_planner.bridge.session.ExecutionSession` (the port held exclusively, any kind of
port; SIGINT, SIGTERM and SIGHUP handled with or without a terminal; hold and standby of every
device, the jaws included, on any stop). The guards are bounded: ``--rate`` 10 to 60 Hz,
``--feedback-timeout`` 0.05 to 1 s, ``--tracking-tolerance`` up to 10 deg, ``--margin`` at least
0.5 mm (default 2 mm).

Exit status: 0 done and settled at the goal; 1 stopped by a fault (feedback lost, stale or
implausible, tracking lost, the arm's collision flag, port error or in use) or not settled; 2 refused before anything was
sent; 128 + the signal when interrupted (130 SIGINT, 143 SIGTERM, 129 SIGHUP; further signals are
ignored until the arm is stopped). On a fault or an interruption the arm is commanded to hold still
and standby, and the port is closed.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from ._backstop import add_backstop_arguments
from ._common import add_deg_flag, fmt_q
from ._vehicle import add_vehicle_arguments, vehicle_link, vehicle_plan


def add_arguments(parser) -> None:
    parser.add_argument("input", metavar="PLAN_OR_TRAJECTORY",
                        help="a plan JSON (alpha5 plan --out), a trajectory CSV (t,base,...,v_wrist), or a planned pick "
                        "(alpha5 pick --out PICK.json: streamed as planned, jaws included, not planned again)")
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--port", metavar="URL",
                        help="the arm's serial port: /dev/ttyUSB0, a pty path, socket://HOST:PORT, udp://HOST:PORT (Ethernet), loop://")
    target.add_argument("--emulator", action="store_true",
                        help="replay on an in-process emulator started at the trajectory's start")
    parser.add_argument("--record", metavar="FILE.csv", required=True,
                        help="recording CSV (t, cmd_*, meas_*), written and flushed sample by sample")
    parser.add_argument("--scene", metavar="FILE.toml",
                        help="the obstacles the setpoints are checked against; a plan JSON must be replayed in the scene "
                        "it was planned in (its path and sha256 are in the plan)")
    parser.add_argument("--no-scene-check", action="store_true",
                        help="replay a plan without its recorded scene, or in another one (the setpoints are still checked "
                        "against --scene if given, and against the arm itself)")
    parser.add_argument("--margin", type=float, default=None, metavar="M",
                        help="clearance the checked setpoints keep from the scene and the arm itself [m]; a plan closer "
                        "than this is refused (default 0.002; at least 0.0005, at most 0.05)")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                        help="setpoint and polling rate [Hz], 10 to 60 (default 50); readings older than a period plus "
                        "the tick's line time are stale")
    parser.add_argument("--plot", metavar="FILE.png", help="figure of commanded vs measured joints (default: the recording's name with .png)")
    parser.add_argument("--no-plot", action="store_true", help="do not write the figure")
    parser.add_argument("--npz", nargs="?", const="", metavar="FILE.npz",
                        help="also export the recording as NumPy .npz (default name: the recording's with .npz)")
    parser.add_argument("--mat", nargs="?", const="", metavar="FILE.mat",
                        help="also export the recording as a MATLAB .mat file (default name: the recording's with .mat)")
    parser.add_argument("--speed-fraction", type=float, default=0.9, metavar="F",
                        help="plan input only: time-parameterise at this fraction of the rated speeds and "
                        "accelerations, leaving "
                        "the arm's position loop headroom to catch up; 0.05 to 1 (default 0.9)")
    parser.add_argument("--method", choices=("toppra", "trapezoid"), default="toppra",
                        help="plan input only: time parameterisation (default toppra: smooth and time-optimal)")
    parser.add_argument("--lead", type=float, default=0.1, metavar="S",
                        help="velocity feed-forward: setpoints lead the reference by S seconds along its velocity "
                        "(about the arm's position-loop time constant; 0 to 0.3, 0 turns it off; default 0.1)")
    parser.add_argument("--tracking-tolerance", type=float, default=None, metavar="ANGLE",
                        help="stop the arm (hold, standby, exit 1) when a joint stays this far outside where its "
                        "setpoints put it for 3 ticks; above 0, at most 10 deg (default 3 deg; radians, or degrees "
                        "with --deg)")
    parser.add_argument("--feedback-timeout", type=float, default=0.5, metavar="S",
                        help="stop the arm (hold, standby, exit 1) when position feedback stops for S seconds; 0.05 "
                        "to 1 (default 0.5)")
    parser.add_argument("--settle-timeout", type=float, default=3.0, metavar="S",
                        help="after the trajectory, wait up to S seconds for the arm to reach the goal; 0.5 to 30 "
                        "(default 3)")
    parser.add_argument("--start-tolerance", type=float, default=None, metavar="ANGLE",
                        help="refuse to start if the arm is further than this from the trajectory's start "
                        "(the step to the first setpoint is not checked: use --approach beyond it); 0.1 to 5 deg "
                        "(default 2 deg; radians, or degrees with --deg)")
    parser.add_argument("--approach", action="store_true",
                        help="if the arm is away from the start, first move there in a straight joint-space line at "
                        "half the rated speeds, checked like the rest; the move (start, end, duration, clearance) "
                        "is shown and must be confirmed on the terminal (or --yes)")
    parser.add_argument("--yes", action="store_true",
                        help="with --approach: go without asking (for scripts; without a terminal and without --yes "
                        "an approach move is refused)")
    parser.add_argument("--half-duplex", action="store_true",
                        help="RS-485 bus: one request at a time, no broadcasts, own echo discarded")
    parser.add_argument("--standby-at-end", action="store_true",
                        help="put the joints in standby after a completed run (default: leave them holding the goal)")
    parser.add_argument("--setpoint", choices=("position", "position_velocity"), default="position",
                        help="what each tick sends: POSITION (default), or POSITION_VELOCITY (0x0C: the setpoint with "
                        "its velocity; its payload layout is unconfirmed, see docs/bridge.md)")
    add_backstop_arguments(parser)
    add_vehicle_arguments(parser)
    add_deg_flag(parser)


def _check_bounds(args) -> None:
    """ConfigurationError unless every arm-moving option is inside its bound (``BOUNDS``)."""
    from ..bridge.session import check_bound

    check_bound("start_tolerance", _angle(args.start_tolerance, args.deg, 2.0), unit=" deg", scale=180 / math.pi,
                option="--start-tolerance")
    check_bound("settle_timeout", args.settle_timeout, unit=" s", option="--settle-timeout")
    check_bound("speed_fraction", args.speed_fraction, option="--speed-fraction")


def load_trajectory(path: str | Path, *, speed_fraction: float = 0.9, method: str = "toppra", scene_path=None,
                    no_scene_check: bool = True, robot=None, scene=None):
    """A Trajectory from a plan JSON (re-timed through ``planning.timed_trajectory``) or a trajectory CSV.

    A plan's recorded scene is checked against ``scene_path`` (see
    :func:`alpha5_planner.execution.check_plan_scene`) unless ``no_scene_check``; a CSV must not
    swing between its samples (:func:`alpha5_planner.execution.check_csv_curve`).
    """
    import dataclasses

    from ..exceptions import ExecutionError, TrajectoryError
    from ..execution import check_csv_curve, check_plan_scene
    from ..planning.core import timed_trajectory
    from ..robot import load_robot
    from ..trajectory import Trajectory, time_parameterize

    path = Path(path)
    if not path.exists():
        raise TrajectoryError(f"no such file: {path}")
    if path.suffix.lower() == ".csv":
        traj = Trajectory.from_csv(path)
        if scene_path is None and not no_scene_check:
            raise ExecutionError(f"{path}: a trajectory CSV does not record the scene it was made for; give --scene, "
                                 "or --no-scene-check to check it against the arm itself only")
        check_csv_curve(traj)
        return traj
    from ..planning.core import check_plan_file
    check_plan_file(path)  # UTF-8 JSON, an (N, 4) finite path, and "success": true (a missing or "false" one is refused)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise TrajectoryError(f"{path} is neither a trajectory CSV nor a plan JSON: {e}") from e
    if not isinstance(doc, dict) or "path" not in doc:
        raise TrajectoryError(f"{path}: a plan JSON has a 'path' list of [base, shoulder, elbow, wrist] joint vectors")
    if doc.get("success") is False:
        raise TrajectoryError(f"{path}: the plan did not succeed (status {doc.get('status')!r}); refusing to replay it")
    if not 0 < speed_fraction <= 1:
        raise TrajectoryError(f"--speed-fraction must be in (0, 1], got {speed_fraction}")
    check_plan_scene(doc, scene_path, no_scene_check=no_scene_check, plan_name=str(path))
    robot = robot if robot is not None else load_robot()
    # the accelerations too: at 0.2 the arm must not still start and stop at its full rate
    slow = dataclasses.replace(robot, v_max=robot.v_max * speed_fraction, a_max=robot.a_max * speed_fraction)
    if method == "trapezoid":
        return time_parameterize(doc["path"], v_max=slow.v_max, a_max=slow.a_max, method="trapezoid")
    traj, _how = timed_trajectory(slow, scene, doc["path"])
    return traj


def _is_pick_file(path, is_pick_document) -> bool:
    try:
        return is_pick_document(json.loads(Path(path).read_text()))
    except (OSError, UnicodeDecodeError, ValueError):
        return False  # load_trajectory says what is wrong with it


def _default(arg: str | None, record: Path, suffix: str) -> Path | None:
    if arg is None:
        return None
    return Path(arg) if arg else record.with_suffix(suffix)


def _angle(value, deg: bool, default_deg: float) -> float:
    return math.radians(default_deg) if value is None else (math.radians(value) if deg else value)


def _outputs(args, record: Path) -> list[Path]:
    outs = [record]
    if not args.no_plot:
        outs.append(Path(args.plot) if args.plot else record.with_suffix(".png"))
    for arg, suffix in ((args.npz, ".npz"), (args.mat, ".mat")):
        out = _default(arg, record, suffix)
        if out is not None:
            outs.append(out)
    return outs


def _refuse_overwriting_inputs(args, record: Path) -> None:
    from ..exceptions import BridgeError

    inputs = [Path(args.input)] + ([Path(args.scene)] if args.scene else [])
    for out in _outputs(args, record):
        for inp in inputs:
            if out.resolve() == inp.resolve():
                raise BridgeError(f"the output {out} is the input {inp}; it would be overwritten: choose another name")


def run(args) -> int:
    from ..bridge.streamer import StreamConfig, prepare
    from ..exceptions import Alpha5Error
    from ..execution import checker
    from ..robot import load_robot
    from ..scene import Scene

    from ._common import check_output, refuse_overwriting_inputs

    for flag, value in (("--record", args.record), ("--plot", args.plot), ("--npz", args.npz), ("--mat", args.mat)):
        check_output(value, flag)  # a missing folder is refused before anything is sent
    record = Path(args.record)
    from .pick import replay_pick_file
    from ..task.pick import is_pick_document

    try:  # the bounded guards (bridge.session.BOUNDS), also for a planned pick's replay
        _check_bounds(args)
    except Alpha5Error as e:
        print(f"alpha5 replay: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    if Path(args.input).suffix.lower() == ".json" and _is_pick_file(args.input, is_pick_document):
        return replay_pick_file(args)  # a planned pick (alpha5 pick --out): streamed as planned, jaws included
    try:
        args.vehicle_plan = vehicle_plan(args)  # --vehicle: a tank-frame scene with a [vehicle] pose, or refused
        _refuse_overwriting_inputs(args, record)
        refuse_overwriting_inputs([("an output", o) for o in _outputs(args, record)], {"the input": args.input}, args.scene)
        from ..bridge.session import REPLAY_MARGIN, check_bound

        tracking = _angle(args.tracking_tolerance, args.deg, 3.0)
        check_bound("feedback_timeout", args.feedback_timeout, unit=" s", option="--feedback-timeout")
        check_bound("tracking_tolerance", tracking, unit=" deg", scale=180 / math.pi, option="--tracking-tolerance")
        margin = check_bound("margin", REPLAY_MARGIN if args.margin is None else args.margin, unit=" m", option="--margin")
        config = StreamConfig(rate_hz=args.rate, lead=args.lead, feedback_timeout=args.feedback_timeout,
                              settle_timeout=args.settle_timeout, start_tolerance=_angle(args.start_tolerance, args.deg, 2.0),
                              tracking_tolerance=tracking, margin=margin,
                              setpoint=args.setpoint)
        robot = load_robot()
        scene = Scene.from_toml(args.scene) if args.scene else None
        traj = load_trajectory(args.input, speed_fraction=args.speed_fraction, method=args.method,
                               scene_path=args.scene, no_scene_check=args.no_scene_check, robot=robot, scene=scene)
        # before the port is opened: the setpoints from the trajectory's start (again from the
        # arm's measured position once it is read)
        check = checker(robot, scene, margin=config.margin)
        _, checked = prepare(traj, traj.start, check, config=config)
        from ._backstop import choose

        backstop = choose(args, robot, scene, traj.q)
    except Alpha5Error as e:
        print(f"alpha5 replay: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    print(f"trajectory: {traj.t.size} samples over {traj.duration:.2f} s, "
          f"from {fmt_q(traj.start, args.deg)} to {fmt_q(traj.goal, args.deg)}")
    print(f"setpoints at {config.rate_hz:g} Hz, lead {config.lead:g} s, in {scene.name if scene else 'free space'}: "
          f"{checked.summary()}")

    emu = None
    try:
        if args.emulator:
            from ..bridge.emulator import Emulator

            emu = Emulator(initial_q=traj.start)
            url = emu.start_pty()
            print(f"emulator on {url}")
        else:
            url = args.port
        return _stream(args, url, traj, config, record, check, backstop)
    finally:
        if emu is not None:
            emu.stop()


def _stream(args, url, traj, config, record: Path, check, backstop=None) -> int:
    from ..bridge.recording import CsvRecorder, format_tracking, load_recording, plot_tracking, save_mat, save_npz, tracking_error
    from ..bridge.session import ExecutionSession, PortInUseError, exit_code
    from ..exceptions import Alpha5Error, BackstopError, TrajectoryError

    from ._backstop import installed

    session = None
    recorder = None
    status = 0
    try:
        with ExecutionSession(url, command="replay", rate_hz=config.rate_hz, lead=config.lead,
                              half_duplex=args.half_duplex, say=print) as session:
            # the exact setpoints from where the read found the arm, against its own limits, before
            # a recording is opened (stream() checks them again from its own first reading)
            schedule, checked = session.prepare(traj, check=check, config=config, approach=args.approach)
            away = bool(np.any(np.abs(session.q - traj.start) > config.start_tolerance))
            if args.approach and away and not _confirm_approach(args, session, traj, config, check):
                return 2
            backstop = _with_approach(args, backstop, traj, session.q, config)
            with installed(session.transport, backstop, record) as watch, CsvRecorder(record) as recorder, \
                    vehicle_link(getattr(args, "vehicle_plan", None)) as vehicle:
                result = session.stream(traj, config=config, recorder=vehicle.guard(recorder) if vehicle else recorder,
                                        approach=args.approach, check=check,
                                        watch=watch)
                if args.standby_at_end:
                    session.guard.stop()
    except KeyboardInterrupt as e:
        print(f"alpha5 replay: interrupted ({_signal_name(e)}); {_aftermath(session, recorder, record)}", file=sys.stderr)
        return exit_code(e)
    except PortInUseError as e:
        print(f"alpha5 replay: error: {e}; {_aftermath(session, recorder, record)}", file=sys.stderr)
        return 1
    except BackstopError as e:  # the arm does not hold its keep-out volumes: refused before any setpoint
        print(f"alpha5 replay: refused, no setpoint was sent: {e}", file=sys.stderr)
        return 2
    except TrajectoryError as e:  # the check from the measured start: refused before any setpoint
        print(f"alpha5 replay: refused, no setpoint was sent: {e}", file=sys.stderr)
        return 2
    except Alpha5Error as e:
        if session is None:  # the arm's read refused it (a fault, a mode, unknown limits, the bus)
            print(f"alpha5 replay: refused, nothing was sent: {e}", file=sys.stderr)
            return 2
        print(f"alpha5 replay: error: {e}; {_aftermath(session, recorder, record)}", file=sys.stderr)
        return 1

    paused = f"; {result.late} late ticks paused the trajectory {result.paused:.2f} s" if result.late else ""
    print(f"streamed {result.ticks} ticks at {config.rate_hz:g} Hz in {result.duration:.2f} s, "
          f"{result.missed} without a plausible answer ({result.implausible} implausible, {result.stale} stale; "
          f"oldest answer {1000 * result.worst_reply_age:.0f} ms, stale beyond {1000 * result.stale_age:.0f} ms){paused}; "
          f"{result.samples} samples in {record}; at most {np.degrees(result.max_tracking_error):.2f} deg outside the "
          "band the tracking guard expects the arm in (between the reference and the lead-ahead setpoint)")
    rec = load_recording(record)
    err = tracking_error(rec, traj.goal)
    print(format_tracking(err, deg=args.deg))
    if not result.settled:
        print(f"alpha5 replay: the arm did not settle within {np.degrees(config.settle_tolerance):.2f} deg of the "
              f"goal in {config.settle_timeout:g} s (final error {fmt_q(result.final_error, True)})", file=sys.stderr)
        status = 1
    if not args.no_plot:
        plot = Path(args.plot) if args.plot else record.with_suffix(".png")
        try:
            plot_tracking(rec, plot, title=f"Replay of {Path(args.input).name}")
            print(f"plot: {plot}")
        except (OSError, ValueError, RuntimeError) as e:  # the run is done and recorded: keep it, say what failed
            print(f"alpha5 replay: the run is recorded in {record}, but the plot {plot} could not be written: {e}", file=sys.stderr)
            status = 1
    for arg, suffix, save in ((args.npz, ".npz", save_npz), (args.mat, ".mat", save_mat)):
        out = _default(arg, record, suffix)
        if out is not None:
            try:
                save(rec, out)
                print(f"export: {out}")
            except (OSError, ValueError, RuntimeError) as e:
                print(f"alpha5 replay: the run is recorded in {record}, but the export {out} failed: {e}", file=sys.stderr)
                status = 1
    return status


def _with_approach(args, backstop, traj, q_now, config):
    """The backstop chosen again with the approach move in it, when the arm is away from the start."""
    scene_path = args.backstop_scene or args.scene
    if args.no_backstop or scene_path is None or not args.approach or not np.any(np.abs(q_now - traj.start) > config.start_tolerance):
        return backstop
    from ..robot import load_robot
    from ._backstop import choose

    print("backstop: chosen again for the approach move from where the arm is")
    return choose(args, load_robot(), None, np.vstack([q_now, traj.q]), scene_path=scene_path)


def _signal_name(e) -> str:
    return getattr(e, "name", "SIGINT")


def _confirm_approach(args, session, traj, config, check) -> bool:
    """Say what the approach move is (start, end, duration, clearance) and ask, on a terminal, to
    go; ``--yes`` answers for scripts; no terminal and no ``--yes``: refused (False)."""
    from ..bridge.schedule import build_schedule
    from ..bridge.streamer import with_approach
    from ..trajectory import Trajectory

    q_now = session.q
    full = with_approach(traj, q_now, config.approach_speed)
    n = int(np.searchsorted(full.t, full.t[-1] - traj.duration - 1e-9)) + 1
    move = Trajectory(t=full.t[:n], q=full.q[:n], qd=full.qd[:n])
    moved = check(build_schedule(move, config.rate_hz, config.lead, q_start=q_now), **session.arm_limits)
    print(f"approach move: from {fmt_q(q_now, args.deg)} to {fmt_q(traj.start, args.deg)} in {move.duration:.2f} s "
          f"(a straight joint-space line at {config.approach_speed:g} of the rated speeds); clearance "
          f"{1000 * moved.min_clearance:.1f} mm (margin {1000 * config.margin:.1f} mm)")
    if args.yes:
        return True
    if not sys.stdin.isatty():
        print("alpha5 replay: refused, nothing was sent: the approach move needs a confirmation; no terminal to ask "
              "on: add --yes to go without asking", file=sys.stderr)
        return False
    answer = input("move the arm along it? [y/N] ").strip().lower()
    if answer not in ("y", "yes"):
        print("alpha5 replay: refused, nothing was sent: the approach move was not confirmed", file=sys.stderr)
        return False
    return True


def _aftermath(session, recorder, record: Path) -> str:
    guard = session.guard if session is not None and session.moved else None
    if guard is not None and guard.stopped and not guard.problems:
        arm = "the arm was commanded to hold still and then standby, and the port closed (every device, the jaws too)"
    elif guard is not None and guard.stopped:
        arm = "the hold and standby commands could not all be sent (" + "; ".join(guard.problems) + ")"
    else:
        arm = "no setpoint had been sent"
    kept = f"{recorder.samples} samples kept in {record}" if recorder is not None else "nothing recorded"
    return f"{arm}; {kept}"
