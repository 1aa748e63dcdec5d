"""``alpha5 react``: the reactive potential-field controller around moving obstacles, in closed loop.

``--simulate`` runs against the emulator's arm dynamics in-process on a simulated clock (as fast
as the computer allows, same control logic and rate); ``--emulator`` starts an emulator on a
pseudo-terminal and goes through the serial bridge in real time; ``--port`` talks to the arm (or
an ``alpha5 emulate``) there. The recording (``--record REC.csv``) has the bridge's columns
``t,cmd_*,meas_*`` and ends with ``# status: ...`` lines; ``REC.obstacles.csv`` holds every
obstacle's position per tick and ``REC.ticks.csv`` the controller's per-tick numbers.

With ``--emulator`` or ``--port`` the run goes through the bridge's one execution path
(:class:`alpha5_planner.bridge.session.ExecutionSession`): the port held exclusively (any kind of
port), the arm read first and its own limits enforced, every reading's age checked against the
rate, the tracking guard (biased, frozen or late feedback stops the run), SIGINT / SIGTERM / SIGHUP
handled with or without a terminal, hold and standby of every device (jaws included) on any stop.
The arm's own backstop (``--no-backstop`` turns it off): before the first tick up to 4 boxes and 4
cylinders covering every STATIC obstacle within the arm's reach are sent and read back
(``commands/_backstop.py``, ``choose_reach``; moving obstacles are never covered), the collision
flag is polled every tick and stops the run (exit 1), the old volumes are restored after.
The guards are bounded: ``--rate`` 10 to 100 Hz, ``--feedback-timeout`` 0.05 to 1 s,
``--tracking-tolerance`` up to 10 deg.

Exit status: 0 reached (and no moving obstacle still closing in); 3 held (an obstacle closed in faster
than the arm can retreat, and no safe motion came back within --hold-timeout, or the margin broke
while holding); 4 stopped
by timeout; 1 a fault (feedback lost, stale or frozen, tracking lost, port error or in use); 2 bad
input, refused before anything moved; 128 + the signal when interrupted (130 SIGINT, 143 SIGTERM,
129 SIGHUP). Unless reached, the arm is left holding still in standby.
"""

from __future__ import annotations

import contextlib
import math
import sys
from pathlib import Path

from ._common import add_deg_flag, add_q_argument, fmt_q, q_from_args


def add_arguments(parser) -> None:
    add_q_argument(parser, "--start", "start configuration (the arm must be there; the simulated arm and --emulator start there)")
    add_q_argument(parser, "--goal", "goal configuration (reached when |q - goal| < 2 deg, the norm of the whole "
                   "joint vector: the thesis's tolerance)")
    add_deg_flag(parser)
    parser.add_argument("--scene", metavar="FILE.toml", required=True,
                        help="obstacles (TOML); obstacles with velocity = [vx, vy, vz] m/s (and until = T s) move")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--simulate", action="store_true",
                       help="simulated arm in-process on a simulated clock (fast, deterministic)")
    where.add_argument("--emulator", action="store_true",
                       help="an emulator on a pseudo-terminal started at --start, through the serial bridge in real time")
    where.add_argument("--port", metavar="URL", help="the arm's serial port: /dev/ttyUSB0, a pty path, socket://HOST:PORT")
    parser.add_argument("--record", metavar="REC.csv", required=True,
                        help="recording (t, cmd_*, meas_*; status at the end) plus REC.obstacles.csv and REC.ticks.csv")
    parser.add_argument("--rate", type=float, default=100.0, metavar="HZ",
                        help="control rate [Hz], 10 to 100 (default 100); readings older than a period plus the "
                        "tick's line time are stale")
    parser.add_argument("--margin", type=float, default=0.01, metavar="M",
                        help="clearance to obstacles the safety filter keeps in its predictions [m]; 0.0005 to 0.1 "
                        "(default 0.01)")
    parser.add_argument("--horizon", type=float, default=0.3, metavar="S",
                        help="prediction horizon of the safety filter [s]; 0.05 to 2 (default 0.3)")
    parser.add_argument("--lookahead", type=float, default=3.0, metavar="S",
                        help="anticipation: the filter keeps the arm out of every moving obstacle's path over the "
                        "next S seconds where it can (soft rows; 0 = off, the safety filter still runs; at most 10; default 3)")
    parser.add_argument("--hold-timeout", type=float, default=2.0, metavar="S",
                        help="a hold (no safe motion) that lasts S seconds ends the run held; a shorter one resumes "
                        "(0 to 30; default 2)")
    parser.add_argument("--speed-fraction", type=float, default=0.9, metavar="F",
                        help="fraction of the rated joint speeds the controller may use; 0.05 to 1 (default 0.9)")
    parser.add_argument("--timeout", type=float, default=30.0, metavar="S",
                        help="stop (arm held, exit 4) if the goal is not reached within S seconds; 1 to 600 (default 30)")
    parser.add_argument("--stuck-window", type=float, default=1.0, metavar="S",
                        help="replan when the field makes no progress for S seconds; 0.1 to 10 (default 1)")
    parser.add_argument("--no-replan", action="store_true", help="never ask the complete planner for a path")
    parser.add_argument("--command", choices=("position", "velocity"), default="position",
                        help="setpoints sent: POSITION q + lead * qd (default; the arm stops near its last setpoint "
                        "if the link dies) or VELOCITY qd")
    parser.add_argument("--lead", type=float, default=0.1, metavar="S",
                        help="position setpoints lead the measured joints by S seconds of the commanded velocity "
                        "(1 / the arm's position-loop gain; 0.01 to 0.3; default 0.1)")
    parser.add_argument("--start-tolerance", type=float, default=None, metavar="ANGLE",
                        help="--port: refuse to start if the arm is further than this from --start; 0.1 to 5 deg "
                        "(default 2 deg; radians, or degrees with --deg)")
    parser.add_argument("--feedback-timeout", type=float, default=0.3, metavar="S",
                        help="with --emulator or --port: stop the arm (hold, standby, exit 1) when no believed position "
                             "feedback has come, or the readings froze, for S seconds; 0.05 to 1 (default 0.3)")
    parser.add_argument("--tracking-tolerance", type=float, default=None, metavar="ANGLE",
                        help="with --emulator or --port: stop the arm (hold, standby, exit 1) when a joint's measured "
                        "motion over 0.5 s falls short of a quarter of its commanded motion beyond this, or exceeds it "
                        "by this (biased feedback, a joint not following); up to 10 deg (default 3 deg; radians, or "
                        "degrees with --deg)")
    parser.add_argument("--half-duplex", action="store_true", help="RS-485 bus: one request at a time, own echo discarded")
    parser.add_argument("--seed", type=int, default=0, help="seed of the replanner (default 0)")
    parser.add_argument("--quiet", action="store_true", help="print only the outcome")
    from ._vehicle import add_vehicle_arguments

    add_vehicle_arguments(parser)  # with --emulator / --port: the scene re-expressed each tick from the vehicle's pose
    from ._backstop import add_backstop_arguments

    add_backstop_arguments(parser, reach=True)  # with --emulator / --port


class _Refused(Exception):
    pass


def _within_arm(session, robot, q_start, q_goal):
    """The robot model narrowed to the arm's own position limits and speeds (read by the session
    before any setpoint), so that the controller stays inside what the arm accepts; a start or goal
    outside them is refused."""
    from ..exceptions import Alpha5Error

    try:
        narrowed = session.narrowed(robot)
        narrowed.check_q(q_goal, name="--goal (against the arm's own POSITION_LIMITS)")
        if q_start is not None:
            narrowed.check_q(q_start, name="--start (against the arm's own POSITION_LIMITS)")
    except Alpha5Error as e:
        raise _Refused(str(e)) from e
    return narrowed


def run(args) -> int:
    from .. import reactive as R
    from ..exceptions import Alpha5Error
    from ..robot import load_robot
    from ..scene import Scene

    try:
        robot = load_robot()
        q_start = robot.check_q(q_from_args(args.start, args.deg), name="--start")
        q_goal = robot.check_q(q_from_args(args.goal, args.deg), name="--goal")
        scene = Scene.from_toml(args.scene)
        from ._vehicle import vehicle_plan

        vehicle = vehicle_plan(args, simulate=args.simulate)  # a tank-frame scene with a [vehicle] pose, or refused
        from ._common import check_output, refuse_overwriting_inputs
        check_output(args.record, "--record")
        refuse_overwriting_inputs({"--record": args.record}, {}, args.scene)
        from ..bridge.session import check_bound

        check_bound("react_rate", args.rate, unit=" Hz", option="--rate")
        check_bound("feedback_timeout", args.feedback_timeout, unit=" s", option="--feedback-timeout")
        tracking = math.radians(3.0) if args.tracking_tolerance is None else (
            math.radians(args.tracking_tolerance) if args.deg else args.tracking_tolerance)
        check_bound("tracking_tolerance", tracking, unit=" deg", scale=180 / math.pi, option="--tracking-tolerance")
        tol = args.start_tolerance
        tol = math.radians(2.0) if tol is None else (math.radians(tol) if args.deg else tol)
        check_bound("start_tolerance", tol, unit=" deg", scale=180 / math.pi, option="--start-tolerance")
        for name, flag, unit in (("react_margin", "--margin", " m"), ("horizon", "--horizon", " s"),
                                 ("lookahead", "--lookahead", " s"), ("hold_timeout", "--hold-timeout", " s"),
                                 ("speed_fraction", "--speed-fraction", ""), ("run_timeout", "--timeout", " s"),
                                 ("stuck_window", "--stuck-window", " s"), ("react_lead", "--lead", " s")):
            check_bound(name, getattr(args, flag[2:].replace("-", "_")), unit=unit, option=flag)
        options = R.ReactiveOptions(rate_hz=args.rate, margin=args.margin, horizon=args.horizon,
                                    lookahead=args.lookahead, hold_timeout=args.hold_timeout,
                                    speed_fraction=args.speed_fraction, timeout=args.timeout,
                                    stuck_window=args.stuck_window, replan=not args.no_replan,
                                    command=args.command, lead=args.lead, seed=args.seed)
        from ._backstop import choose_reach

        backstop = None if args.simulate else choose_reach(args, robot, scene, [q_start, q_goal],
                                                           say=(lambda *a: None) if args.quiet else print)
    except Alpha5Error as e:
        print(f"alpha5 react: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    record = Path(args.record)
    if not args.quiet:
        print(f"react: {fmt_q(q_start, args.deg)} -> {fmt_q(q_goal, args.deg)} around {scene.name} "
              f"({len(scene)} obstacles, {sum(o.moving for o in scene)} moving) at {options.rate_hz:g} Hz")
    from ..bridge.session import ExecutionSession, Interrupted, PortInUseError, exit_code, stop_signals

    emu = None
    try:
        if args.simulate:
            with stop_signals():
                result = R.simulate(robot, scene, q_start, q_goal, options, record=record)
        else:
            if args.emulator:
                from ..bridge.emulator import Emulator

                emu = Emulator(initial_q=q_start)
                url = emu.start_pty()
                if not args.quiet:
                    print(f"emulator on {url}")
            else:
                url = args.port
            with contextlib.ExitStack() as stack:
                try:  # the port held, signals handled, the arm read: nothing sent yet
                    session = stack.enter_context(ExecutionSession(url, command="react", rate_hz=options.rate_hz,
                                                                   half_duplex=args.half_duplex,
                                                                   say=None if args.quiet else print))
                except PortInUseError:
                    raise  # exit 1, as replay and pick
                except Alpha5Error as e:
                    raise _Refused(str(e)) from e
                robot = _within_arm(session, robot, q_start, q_goal)  # before a setpoint
                from ..exceptions import BackstopError
                from ._backstop import hold, installed
                from ._vehicle import vehicle_link, vehicle_source

                link = stack.enter_context(vehicle_link(vehicle, say=None if args.quiet else print))
                try:  # the arm's own volumes, read back, before the first tick; restored after
                    watch = stack.enter_context(installed(session.transport, backstop, record, stop=hold(session),
                                                          say=(lambda *a: None) if args.quiet else print))
                except BackstopError as e:
                    raise _Refused(str(e)) from e
                session.mark_moving()
                result = R.run_bridge(robot, scene, session.transport, q_goal, options, q_start=q_start,
                                      start_tolerance=tol, record=record, feedback_timeout=args.feedback_timeout,
                                      tracking_tolerance=tracking, guard=session.guard, watch=watch,
                                      **vehicle_source(link))
    except _Refused as e:
        print(f"alpha5 react: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        what = f"{e.name}" if isinstance(e, Interrupted) else "interrupted"
        print(f"alpha5 react: {what}: stopped; the arm was commanded to hold still and standby (every device, the jaws "
              f"included); recording kept in {record}", file=sys.stderr)
        return exit_code(e)
    except PortInUseError as e:
        print(f"alpha5 react: error: {e}; nothing was sent", file=sys.stderr)
        return 1
    except Alpha5Error as e:
        kept = f"; recording kept in {record}" if record.exists() else ""
        print(f"alpha5 react: error: {e}{kept}", file=sys.stderr)
        return 1 if record.exists() else 2
    finally:
        if emu is not None:
            emu.stop()
    obs, ticks = R.sidecar_paths(record)
    print(f"alpha5 react: {result.outcome}: {result.message}")
    if not args.quiet:
        print(f"{result.ticks} ticks, {result.replans} replans, "
              f"obstacle clearance {result.min_clearance * 1000:.1f} mm (measured, arm-obstacle), "
              f"final {fmt_q(result.final_q, args.deg)}")
        print(f"timing: {result.timing.summary()}")
        print(f"recording: {record} (+ {obs.name}, {ticks.name})")
    return result.exit_code
