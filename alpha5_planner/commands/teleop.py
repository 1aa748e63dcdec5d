"""``alpha5 teleop``: the pilot drives the jaws (gamepad, keyboard or a command file) through the safety filter.

The pilot commands a jaw-tip velocity (base frame, or a camera's frame with ``--camera``) or joint
velocities, and the jaws; every tick the safety filter (the reactive controller's) sends the
closest motion that keeps every link, the jaws and a carried fish ``--margin`` clear of the scene
and of the arm itself, inside the joint limits, rated speeds and accelerations. Releasing the
deadman, or no input for ``--input-timeout``, holds the arm still. ``--simulate`` runs on the
emulator's arm dynamics in-process (a command file runs faster than real time); ``--emulator``
starts an emulator on a pseudo-terminal and goes through the serial bridge in real time;
``--port`` talks to the arm there. The recording (``--record REC.csv``) has the bridge's columns
and ``REC.ticks.csv`` every tick's command, what was sent and the binding constraint (pair and
distance); a summary is printed on stop.

``--emulator`` and ``--port`` go through the one guarded execution path
(:class:`alpha5_planner.bridge.session.ExecutionSession`): the port held exclusively, SIGINT,
SIGTERM and SIGHUP stopping the arm, the arm read before any setpoint and the filter kept inside
its own limits and speeds, every reading and setpoint shown to the session's
:class:`~alpha5_planner.bridge.session.TickGuard` (tracking, frozen and stale feedback), hold and
standby of every device, the jaws included, however the run ends. The arm's own backstop
(``--no-backstop`` turns it off): up to 4 boxes and 4 cylinders covering every STATIC obstacle
within the arm's reach (moving obstacles and the [[fish]], which the jaws may close on, are never
covered) are sent and read back before the first tick, the collision flag polled every tick stops
the run (exit 1), the old volumes are restored after.

Exit status: 0 the session ended (input over, --duration, or x on the keyboard); 1 a fault
(feedback lost, tracking lost, a setpoint refused, port in use); 2 bad input, refused before
anything moved; 128 + the signal when stopped by one (130 SIGINT, 143 SIGTERM, 129 SIGHUP). The
arm is always left holding still in standby.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ._common import add_deg_flag, add_q_argument, fmt_q, q_from_args


def add_arguments(parser) -> None:
    add_q_argument(parser, "--start", "start configuration (the simulated arm and --emulator start there; with --port "
                   "the arm must be there)")
    add_deg_flag(parser)
    parser.add_argument("--scene", metavar="FILE.toml", required=True,
                        help="obstacles (TOML); its [[fish]] are targets the jaws may close on (then carried as payload)")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--script", metavar="FILE", help="a command file: CSV (t,mode,v1,v2,v3,v4,jaws,deadman) or JSON lines; "
                     "see docs/teleop.md")
    src.add_argument("--keyboard", action="store_true", help="drive from this terminal (w/s a/d r/f q/e, o/c jaws, space stop, x quit)")
    src.add_argument("--gamepad", action="store_true", help="a game controller (needs: pip install evdev); LB is the deadman")
    parser.add_argument("--gamepad-device", metavar="PATH", help="the gamepad's /dev/input/eventN (default: the first found)")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--simulate", action="store_true", help="the emulator's arm dynamics in-process (a --script runs "
                       "faster than real time)")
    where.add_argument("--emulator", action="store_true", help="an emulator on a pseudo-terminal, through the serial bridge in real time")
    where.add_argument("--port", metavar="URL", help="the arm's serial port: /dev/ttyUSB0, a pty path, socket://HOST:PORT")
    parser.add_argument("--record", metavar="REC.csv", required=True,
                        help="recording (t, cmd_*, meas_*; a summary at the end) plus REC.ticks.csv (per tick: command, "
                        "sent, binding constraint, nearest pair)")
    parser.add_argument("--camera", nargs=3, type=float, metavar=("ROLL", "PITCH", "YAW"),
                        help="tip velocities are given in a camera's frame of this orientation in the base frame "
                        "(radians, or degrees with --deg; a velocity needs only the pose's orientation; default: the "
                        "base frame)")
    parser.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="streaming rate [Hz] (default 100)")
    parser.add_argument("--margin", type=float, default=0.01, metavar="M",
                        help="clearance every link, the jaws and a carried fish keep from the scene [m]; 0.0005 to 0.1 (default 0.01)")
    parser.add_argument("--self-margin", type=float, default=0.01, metavar="M",
                        help="clearance between the arm's own links, the base and mounting tube included [m]; 0.002 to 0.05 (default 0.01)")
    parser.add_argument("--horizon", type=float, default=0.3, metavar="S",
                        help="the filter's prediction horizon [s]: it starts slowing the arm at about margin + "
                        "horizon * speed; 0.05 to 2 (default 0.3)")
    parser.add_argument("--max-speed", type=float, default=0.1, metavar="M/S",
                        help="jaw-tip speed of a full-stick command [m/s]; 0.001 to 0.25 (default 0.1)")
    parser.add_argument("--input-timeout", type=float, default=0.5, metavar="S",
                        help="no new input for S seconds holds the arm; 0.05 to 2 (default 0.5)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (default: when "
                        "the input ends; keyboard: x)")
    parser.add_argument("--lead", type=float, default=0.1, metavar="S",
                        help="POSITION setpoints lead the measured joints along the command (1 / the arm's "
                        "position-loop gain; a host stall stops the arm at its last setpoint; 0.01 to 0.3; default 0.1)")
    parser.add_argument("--start-tolerance", type=float, default=None, metavar="ANGLE",
                        help="--port: refuse if the arm is further than this from --start; 0.1 to 5 deg (default 2 deg; radians, or degrees with --deg)")
    parser.add_argument("--feedback-timeout", type=float, default=0.3, metavar="S",
                        help="--emulator/--port: stop the arm when no believed position feedback has come for S seconds "
                        "(default 0.3; 0.05 to 1)")
    parser.add_argument("--tracking-tolerance", type=float, default=None, metavar="ANGLE",
                        help="--emulator/--port: stop the arm when a joint does not follow its commands by more than "
                        "this (default 3 deg; radians, or degrees with --deg; at most 10 deg)")
    parser.add_argument("--half-duplex", action="store_true", help="RS-485 bus: one request at a time, own echo discarded")
    parser.add_argument("--view", action="store_true", help="show the arm and the nearest pair (coloured by distance) in meshcat")
    parser.add_argument("--quiet", action="store_true", help="print only the summary")
    from ._backstop import add_backstop_arguments

    add_backstop_arguments(parser, reach=True)  # with --emulator / --port


def run(args) -> int:
    import contextlib

    import numpy as np

    from .. import params as P
    from ..exceptions import Alpha5Error, ConfigurationError
    from ..reactive import pilot as PL
    from ..reactive import teleop as T
    from ..robot import load_robot
    from ..scene import Scene
    from ._common import check_output

    try:
        robot = load_robot(jaw_opening=P.JAW_MAX)  # the fingers' widest envelope
        q_start = robot.check_q(q_from_args(args.start, args.deg, "--start"), name="--start")
        scene = Scene.from_toml(args.scene)
        check_output(args.record, "--record")
        from ..bridge.session import check_bound

        tol = args.start_tolerance
        tol = math.radians(2.0) if tol is None else (math.radians(tol) if args.deg else tol)
        check_bound("start_tolerance", tol, unit=" deg", scale=180 / math.pi, option="--start-tolerance")
        for name, flag, unit in (("react_margin", "--margin", " m"), ("self_margin", "--self-margin", " m"),
                                 ("horizon", "--horizon", " s"), ("react_lead", "--lead", " s"),
                                 ("input_timeout", "--input-timeout", " s"), ("max_tip_speed", "--max-speed", " m/s")):
            check_bound(name, getattr(args, flag[2:].replace("-", "_")), unit=unit, option=flag)
        options = T.TeleopOptions(rate_hz=args.rate, margin=args.margin, self_margin=args.self_margin,
                                  horizon=args.horizon, max_tip_speed=args.max_speed, input_timeout=args.input_timeout,
                                  lead=args.lead)
        if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
            raise ConfigurationError(f"--duration must be a positive number of seconds, got {args.duration!r}")
        from ..bridge.session import check_bound

        if not args.simulate:  # the guarded path's bounds: no setting turns a guard off
            check_bound("react_rate", args.rate, unit=" Hz", option="--rate")
            check_bound("feedback_timeout", args.feedback_timeout, unit=" s", option="--feedback-timeout")
        tracking = math.radians(3.0) if args.tracking_tolerance is None else (
            math.radians(args.tracking_tolerance) if args.deg else args.tracking_tolerance)
        check_bound("tracking_tolerance", tracking, unit=" deg", scale=180 / math.pi, option="--tracking-tolerance")
        frame = None
        if args.camera is not None:
            frame = PL.camera_rotation(np.radians(args.camera) if args.deg else np.asarray(args.camera))
        if args.script:
            pilot_cm = contextlib.nullcontext(PL.ScriptedPilot(args.script, frame=frame))
        elif args.gamepad:
            pilot_cm = contextlib.nullcontext(PL.GamepadPilot(args.gamepad_device, max_tip_speed=args.max_speed, frame=frame))
        else:
            pilot_cm = PL.KeyboardPilot(speed=args.max_speed / 2, frame=frame)
        ctrl = T.TeleopController(robot, scene, options)
        T.check_start(ctrl, q_start)
        from ._backstop import choose_reach

        backstop = None if args.simulate else choose_reach(args, robot, scene, [q_start], targets=True,
                                                           say=(lambda *a: None) if args.quiet else print)
    except Alpha5Error as e:
        print(f"alpha5 teleop: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    record = Path(args.record)
    progress = _viewer_progress(robot, scene, options, ctrl) if args.view else None
    if not args.quiet:
        how = "a command file" if args.script else ("the gamepad" if args.gamepad else "the keyboard")
        print(f"teleop from {fmt_q(q_start, args.deg)} in {scene.name} ({len(scene)} obstacles) by {how} at "
              f"{options.rate_hz:g} Hz, margin {options.margin * 1000:.0f} mm")
        if args.keyboard:
            print(PL.KEY_HELP)
    from ..bridge.session import PortInUseError, exit_code, stop_signals

    try:
        with stop_signals(), pilot_cm as pilot:
            if args.simulate:
                from ..bridge.arm import SimulatedArm
                from ..reactive.loop import RealClock, SimClock

                clock = SimClock() if args.script else RealClock()
                result = T.run_teleop(ctrl, SimulatedArm(q_start, clock), clock, pilot, record=record,
                                      duration=args.duration, progress=progress)
            else:
                result = _through_session(args, robot, scene, options, q_start, pilot, record, progress, tracking,
                                          backstop)
                if isinstance(result, int):
                    return result
    except KeyboardInterrupt as e:
        print(f"alpha5 teleop: {getattr(e, 'name', 'interrupted')}: stopped; the arm was commanded to hold still and "
              f"standby (every device, the jaws included); recording kept in {record}", file=sys.stderr)
        return exit_code(e)
    except PortInUseError as e:
        print(f"alpha5 teleop: error: {e}; nothing was sent", file=sys.stderr)
        return 1
    except Alpha5Error as e:
        kept = f"; recording kept in {record}" if record.exists() else ""
        print(f"alpha5 teleop: error: {e}{kept}", file=sys.stderr)
        return 1 if record.exists() else 2
    lines = result.summary()
    print(f"alpha5 teleop: {lines[0]}")
    for line in lines[1:]:
        print(line)
    if not args.quiet:
        from ..reactive.loop import sidecar_paths

        print(f"recording: {record} (+ {sidecar_paths(record)[1].name})")
    if result.interrupted:
        print(f"alpha5 teleop: {getattr(result.interrupted, 'name', 'interrupted')}: the arm was commanded to hold still "
              "and standby", file=sys.stderr)
        return exit_code(result.interrupted)
    return 0


def _through_session(args, robot, scene, options, q_start, pilot, record, progress, tracking, backstop=None):
    """The one guarded execution path (:class:`~alpha5_planner.bridge.session.ExecutionSession`):
    the port held, the signals, the arm read first and the filter narrowed to its own limits and
    speeds, the start tolerance, the kernels loaded first, then :func:`run_teleop` with the
    session's guard (hold and standby of every device) and its :class:`TickGuard`."""
    import contextlib

    import numpy as np

    from ..bridge.arm import BridgeArm
    from ..bridge.session import ExecutionSession, PortInUseError, TickGuard, TickLimits
    from ..exceptions import Alpha5Error, BridgeError
    from ..reactive import teleop as T
    from ..reactive.loop import RealClock
    from ..warmup import warm_up

    emu = None
    if args.emulator:
        from ..bridge.emulator import Emulator

        emu = Emulator(initial_q=q_start)
        url = emu.start_pty()
        if not args.quiet:
            print(f"emulator on {url}")
    else:
        url = args.port
    tol = args.start_tolerance
    tol = math.radians(2.0) if tol is None else (math.radians(tol) if args.deg else tol)
    try:
        with contextlib.ExitStack() as stack:
            try:  # the port held, signals handled, the arm read: nothing sent yet
                session = stack.enter_context(ExecutionSession(url, command="teleop", rate_hz=options.rate_hz,
                                                               half_duplex=args.half_duplex,
                                                               say=None if args.quiet else print))
                narrowed = session.narrowed(robot)
                narrowed.check_q(q_start, name="--start (against the arm's own POSITION_LIMITS)")
            except PortInUseError:
                raise
            except Alpha5Error as e:
                print(f"alpha5 teleop: refused, nothing was sent: {e}", file=sys.stderr)
                return 2
            ctrl = T.TeleopController(narrowed, scene, options)
            warm_up(narrowed)
            arm = BridgeArm(session.transport, feedback_timeout=args.feedback_timeout, guard=session.guard,
                            period=options.period)
            off = np.abs(arm.last - q_start)
            if np.any(off > tol):
                raise BridgeError(f"the arm is at {np.degrees(arm.last).round(2).tolist()} deg, {np.degrees(off.max()):.2f} "
                                  f"deg from --start (allowed {np.degrees(tol):.2f} deg); nothing was sent")
            T.check_start(ctrl, arm.last)
            limits = TickLimits(rate_hz=options.rate_hz, feedback_timeout=args.feedback_timeout,
                                tracking_tolerance=tracking, lead=T.setpoint_lead(options.lead, options.period))
            from ..exceptions import BackstopError
            from ._backstop import hold, installed

            try:  # the arm's own volumes, read back, before the first tick; restored after
                watch = stack.enter_context(installed(session.transport, backstop, record, stop=hold(session),
                                                      say=(lambda *a: None) if args.quiet else print))
            except BackstopError as e:
                print(f"alpha5 teleop: refused, nothing was sent: {e}", file=sys.stderr)
                return 2
            session.mark_moving()
            return T.run_teleop(ctrl, arm, RealClock(), pilot, record=record, duration=args.duration,
                                progress=progress, tick_guard=TickGuard(limits, arm.last, watch=watch))
    finally:
        if emu is not None:
            emu.stop()


def _viewer_progress(robot, scene, options, ctrl):
    """A tick callback drawing the arm and the nearest pair in meshcat at about 10 Hz."""
    from ..viewer import Viewer

    viewer = Viewer(robot, scene)
    print(f"viewer: {viewer.url()}" if hasattr(viewer, "url") else "viewer started")
    state = {"next": 0.0}
    influence = options.margin + options.horizon * options.max_tip_speed

    def show(t, tick):
        if t < state["next"]:
            return
        state["next"] = t + 0.1
        if ctrl.kin.q is not None:
            viewer.set_configuration(ctrl.kin.q)
        if tick.nearest_points is not None:
            a, b = tick.nearest_points
            viewer.show_nearest(a, b, tick.nearest_distance, margin=options.margin, influence=influence,
                                label=tick.nearest)

    def progress(t, tick):
        show(t, tick)

    progress.viewer = viewer
    return progress
