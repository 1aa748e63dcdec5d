"""``alpha5 react``: the reactive potential-field controller around moving obstacles, in closed loop.

``--simulate`` runs against the emulator's arm dynamics in-process on a simulated clock (as fast
as the computer allows, same control logic and rate); ``--emulator`` starts an emulator on a
pseudo-terminal and goes through the serial bridge in real time; ``--port`` talks to the arm (or
an ``alpha5 emulate``) there. The recording (``--record REC.csv``) has the bridge's columns
``t,cmd_*,meas_*`` and ends with ``# status: ...`` lines; ``REC.obstacles.csv`` holds every
obstacle's position per tick and ``REC.ticks.csv`` the controller's per-tick numbers.

Exit status: 0 reached (and no moving obstacle still closing in); 3 held (an obstacle closed in faster
than the arm can retreat, and no safe motion came back within --hold-timeout, or the margin broke
while holding); 4 stopped
by timeout; 1 a fault (feedback lost, port error); 2 bad input, refused before anything moved;
130 interrupted (Ctrl-C or SIGTERM). Unless reached, the arm is left holding still in standby.
"""

from __future__ import annotations

import math
import signal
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
    parser.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="control rate [Hz] (default 100)")
    parser.add_argument("--margin", type=float, default=0.01, metavar="M",
                        help="clearance to obstacles the safety filter keeps in its predictions [m] (default 0.01)")
    parser.add_argument("--horizon", type=float, default=0.3, metavar="S",
                        help="prediction horizon of the safety filter [s] (default 0.3)")
    parser.add_argument("--lookahead", type=float, default=3.0, metavar="S",
                        help="anticipation: the filter keeps the arm out of every moving obstacle's path over the "
                        "next S seconds where it can (soft rows; 0 = off; default 3)")
    parser.add_argument("--hold-timeout", type=float, default=2.0, metavar="S",
                        help="a hold (no safe motion) that lasts S seconds ends the run held; a shorter one resumes "
                        "(default 2)")
    parser.add_argument("--speed-fraction", type=float, default=0.9, metavar="F",
                        help="fraction of the rated joint speeds the controller may use (default 0.9)")
    parser.add_argument("--timeout", type=float, default=30.0, metavar="S",
                        help="stop (arm held, exit 4) if the goal is not reached within S seconds (default 30)")
    parser.add_argument("--stuck-window", type=float, default=1.0, metavar="S",
                        help="replan when the field makes no progress for S seconds (default 1)")
    parser.add_argument("--no-replan", action="store_true", help="never ask the complete planner for a path")
    parser.add_argument("--command", choices=("position", "velocity"), default="position",
                        help="setpoints sent: POSITION q + lead * qd (default; the arm stops near its last setpoint "
                        "if the link dies) or VELOCITY qd")
    parser.add_argument("--lead", type=float, default=0.1, metavar="S",
                        help="position setpoints lead the measured joints by S seconds of the commanded velocity "
                        "(1 / the arm's position-loop gain; default 0.1)")
    parser.add_argument("--start-tolerance", type=float, default=None, metavar="ANGLE",
                        help="--port: refuse to start if the arm is further than this from --start "
                        "(default 2 deg; radians, or degrees with --deg)")
    parser.add_argument("--feedback-timeout", type=float, default=0.3, metavar="S",
                        help="with --emulator or --port: stop the arm (hold, standby) when no believed position "
                             "feedback has come for S seconds (default 0.3)")
    parser.add_argument("--half-duplex", action="store_true", help="RS-485 bus: one request at a time, own echo discarded")
    parser.add_argument("--seed", type=int, default=0, help="seed of the replanner (default 0)")
    parser.add_argument("--quiet", action="store_true", help="print only the outcome")


def _sigterm(signum, frame):
    # the first Ctrl-C or SIGTERM stops the run; any further one is ignored until the arm is stopped
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt


class _Refused(Exception):
    pass


def _within_arm(robot, transport, q_start, q_goal, options, args):
    """Read the arm (REQUESTs only; issue 12) and return the robot model narrowed to the arm's own
    position limits and speeds, so that the controller stays inside what the arm accepts. Refuses
    a hardware fault, unknown limits, a line saturated by heartbeats, and a start or goal outside
    the arm's limits."""
    import dataclasses

    import numpy as np

    from ..bridge.arm_info import check_at_connect
    from ..exceptions import Alpha5Error

    try:
        report = check_at_connect(transport, None, rate_hz=options.rate_hz, half_duplex=args.half_duplex,
                                  say=None if args.quiet else print)
        lo, hi = report.position_limits()
        narrowed = dataclasses.replace(robot, q_min=np.maximum(robot.q_min, lo), q_max=np.minimum(robot.q_max, hi),
                                       v_max=np.minimum(robot.v_max, report.velocity_limits()))
        narrowed.check_q(q_goal, name="--goal (against the arm's own POSITION_LIMITS)")
        if q_start is not None:
            narrowed.check_q(q_start, name="--start (against the arm's own POSITION_LIMITS)")
    except Alpha5Error as e:
        raise _Refused(str(e)) from e
    return narrowed


def run(args) -> int:
    from .. import reactive as R
    from ..exceptions import Alpha5Error, ConfigurationError
    from ..robot import load_robot
    from ..scene import Scene

    try:
        robot = load_robot()
        q_start = robot.check_q(q_from_args(args.start, args.deg), name="--start")
        q_goal = robot.check_q(q_from_args(args.goal, args.deg), name="--goal")
        scene = Scene.from_toml(args.scene)
        from ._common import check_output, refuse_overwriting_inputs
        check_output(args.record, "--record")
        refuse_overwriting_inputs({"--record": args.record}, {}, args.scene)
        if not (math.isfinite(args.feedback_timeout) and args.feedback_timeout > 0):
            raise ConfigurationError(f"--feedback-timeout must be a positive number of seconds, got {args.feedback_timeout!r}")
        options = R.ReactiveOptions(rate_hz=args.rate, margin=args.margin, horizon=args.horizon,
                                    lookahead=args.lookahead, hold_timeout=args.hold_timeout,
                                    speed_fraction=args.speed_fraction, timeout=args.timeout,
                                    stuck_window=args.stuck_window, replan=not args.no_replan,
                                    command=args.command, lead=args.lead, seed=args.seed)
    except Alpha5Error as e:
        print(f"alpha5 react: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    record = Path(args.record)
    if not args.quiet:
        print(f"react: {fmt_q(q_start, args.deg)} -> {fmt_q(q_goal, args.deg)} around {scene.name} "
              f"({len(scene)} obstacles, {sum(o.moving for o in scene)} moving) at {options.rate_hz:g} Hz")
    previous = {s: signal.signal(s, _sigterm) for s in (signal.SIGINT, signal.SIGTERM)}
    emu = None
    try:
        if args.simulate:
            result = R.simulate(robot, scene, q_start, q_goal, options, record=record)
        else:
            from ..bridge.transport import Transport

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
            from ..bridge.safety import port_lock

            with port_lock(url), Transport(url, half_duplex=args.half_duplex) as transport:  # one host per port
                robot = _within_arm(robot, transport, q_start, q_goal, options, args)  # before a setpoint
                result = R.run_bridge(robot, scene, transport, q_goal, options, q_start=q_start,
                                      start_tolerance=tol, record=record, feedback_timeout=args.feedback_timeout)
    except _Refused as e:
        print(f"alpha5 react: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"alpha5 react: interrupted; the arm was commanded to hold still and standby; recording kept in {record}",
              file=sys.stderr)
        return 130
    except Alpha5Error as e:
        kept = f"; recording kept in {record}" if record.exists() else ""
        print(f"alpha5 react: error: {e}{kept}", file=sys.stderr)
        return 1 if record.exists() else 2
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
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
