"""``alpha5 emulate``: an emulator of the arm on a pseudo-terminal, a TCP or a UDP port.

Prints ``alpha5 emulate: listening on PATH`` (a pty path, ``socket://HOST:PORT`` or ``udp://HOST:PORT``) on the first
line of standard output, then serves until Ctrl-C or SIGTERM (or ``--duration``). Point
``alpha5 replay --port PATH`` (or any Reach client) at it.

The arm can be set up at power-up as an earlier tool might have left it: custom limits
(``--position-limits``, ``--velocity-limits``: they narrow the factory limits, never widen them),
heartbeats left on (``--heartbeat``), a hardware fault (``--fault encoder@4``: HARDWARE_STATUS sent
unasked at 1 Hz), current firmware that no longer answers SERIAL_NUMBER / MODEL_NUMBER
(``--no-legacy-ids``). The line runs at 115200 baud (``--instant-line`` turns that off).
``--controller motor`` replaces the ideal position loop of the rotary joints with a motor-like one
(deadband with hysteresis, stiction: ``bridge.emulator.MotorController``).
"""

from __future__ import annotations

import signal
import sys
import threading

from ..bridge.protocol import FAULT_NAMES
from ._common import add_deg_flag, add_q_argument, q_from_args, tcp_port


def add_arguments(parser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal (the default); its path is printed")
    where.add_argument("--tcp", type=tcp_port, metavar="PORT", help="serve on this TCP port instead (0: any free port); "
                       "clients open socket://HOST:PORT")
    where.add_argument("--udp", type=tcp_port, metavar="PORT", help="serve on this UDP port instead (0: any free port), "
                       "the arm's Ethernet link; clients open udp://HOST:PORT")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on with --tcp or --udp (default 127.0.0.1)")
    add_q_argument(parser, "--initial-q", "joint angles at power-up (default mid-travel)", required=False)
    add_deg_flag(parser)
    parser.add_argument("--position-gain", type=float, default=10.0, metavar="PER_S",
                        help="gain of the emulated position loop [1/s] (default 10)")
    motor = parser.add_argument_group("position loop of the rotary joints")
    motor.add_argument("--controller", choices=("ideal", "motor"), default="ideal",
                       help="ideal: the proportional loop of --position-gain (default); motor: a motor-like loop "
                       "with deadband (hysteresis) and stiction, set by the --motor-* options")
    motor.add_argument("--motor-gain", type=float, default=30.0, metavar="PER_S",
                       help="motor: position loop gain [1/s] (default 30)")
    motor.add_argument("--motor-accel", type=float, default=None, metavar="A",
                       help="motor: acceleration limit [rad/s^2; deg/s^2 with --deg] (default 10 rad/s^2)")
    motor.add_argument("--motor-deadband", type=float, default=None, metavar="E",
                       help="motor: the motor switches off within this error [rad; deg with --deg] (default 0.2 deg)")
    motor.add_argument("--motor-restart", type=float, default=None, metavar="E",
                       help="motor: ... and on again beyond this error [rad; deg with --deg] (default 0.5 deg)")
    motor.add_argument("--motor-stiction", type=float, default=None, metavar="V",
                       help="motor: slowest speed a joint moves at [rad/s; deg/s with --deg] (default 2 deg/s)")
    faults = parser.add_argument_group("fault injection (for tests)")
    faults.add_argument("--drop-rate", type=float, default=0.0, metavar="P",
                        help="probability that each transmitted byte is lost (default 0)")
    faults.add_argument("--corrupt-rate", type=float, default=0.0, metavar="P",
                        help="probability that each transmitted byte is altered (default 0)")
    faults.add_argument("--latency", type=float, default=0.0, metavar="S", help="delay every answer by S seconds (default 0)")
    faults.add_argument("--stop-answering-after", type=float, default=None, metavar="S",
                        help="go silent S seconds after the first POSITION or VELOCITY setpoint "
                        "(received packets are still obeyed and logged)")
    faults.add_argument("--seed", type=int, default=0, help="seed of the fault injection's random generator (default 0)")
    faults.add_argument("--fault", action="append", default=[], metavar="NAME[@DEV]",
                        help="a HARDWARE_STATUS fault flag set at power-up, on device DEV (1..5; default all), "
                        f"sent unasked at 1 Hz; NAME is one of {', '.join(sorted(FAULT_NAMES))}; repeatable")
    faults.add_argument("--position-reply", choices=("ok", "long", "nan", "far"), default="ok",
                        help="how POSITION answers are formed: ok; long (40 bytes); nan; far (beyond the travel)")
    arm = parser.add_argument_group("the arm as an earlier tool left it")
    arm.add_argument("--position-limits", nargs=3, action="append", default=[], metavar=("DEV", "MIN", "MAX"),
                     help="custom position limits of device DEV (1..5) [rad, mm for the jaws; degrees with --deg]; "
                     "narrow the factory limits only; repeatable")
    arm.add_argument("--velocity-limits", nargs=3, action="append", default=[], metavar=("DEV", "MIN", "MAX"),
                     help="custom velocity limits of device DEV [rad/s, mm/s for the jaws; deg/s with --deg]; repeatable")
    arm.add_argument("--heartbeat", nargs="+", action="append", default=[], metavar="DEV HZ ID",
                     help="a heartbeat running at power-up: DEV HZ then 1..10 packet ids (e.g. 5 50 0x03 0x02); repeatable")
    arm.add_argument("--no-legacy-ids", action="store_true",
                     help="current firmware: do not answer SERIAL_NUMBER (0x61) and MODEL_NUMBER (0x62)")
    arm.add_argument("--software-version", default="1.12.5", metavar="X.Y.Z", help="firmware version SOFTWARE_VERSION reports")
    arm.add_argument("--heartbeat-stoppable", action="store_true",
                     help="let HEARTBEAT_FREQUENCY 0 stop a running heartbeat (the arm, as documented, does not)")
    arm.add_argument("--keepout", choices=("on", "absent", "ignores"), default="on",
                     help="the kinematics controller's keep-out volumes: on (stored, read back, honoured; the default), "
                     "absent (no controller: the packets go unanswered), ignores (answered, never stored: what an "
                     "install of the backstop must refuse)")
    parser.add_argument("--instant-line", action="store_true",
                        help="bytes take no time (default: 115200 baud, 10 bits a byte, both directions)")
    parser.add_argument("--log", metavar="FILE", help="append every received packet to FILE as JSON lines")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="exit after S seconds (default: run until stopped)")


def _int(text: str, what: str) -> int:
    from ..exceptions import BridgeError

    try:
        return int(text, 0)
    except ValueError:
        raise BridgeError(f"{what} must be an integer (0x.. for hex), got {text!r}") from None


def _settings(args):
    import math

    from ..exceptions import BridgeError

    k = math.radians(1) if args.deg else 1.0
    limits = {}
    for name in ("position_limits", "velocity_limits"):
        table = {}
        for dev, lo, hi in getattr(args, name):
            d = _int(dev, "DEV")
            jaw = d == 0x01
            try:
                table[d] = (float(lo) * (1.0 if jaw else k), float(hi) * (1.0 if jaw else k))
            except ValueError:
                raise BridgeError(f"--{name.replace('_', '-')} MIN MAX must be numbers") from None
        limits[name] = table
    heartbeats = {}
    for hb in args.heartbeat:
        if len(hb) < 3:
            raise BridgeError("--heartbeat takes DEV HZ and 1 to 10 packet ids")
        heartbeats[_int(hb[0], "DEV")] = (_int(hb[1], "HZ"), tuple(_int(x, "a packet id") for x in hb[2:]))
    hardware = {}
    for f in args.fault:
        name, _, dev = f.partition("@")
        if name not in FAULT_NAMES:
            raise BridgeError(f"unknown --fault {name!r}; known: {', '.join(sorted(FAULT_NAMES))}")
        d = _int(dev, "DEV") if dev else 0xFF
        hardware.setdefault(d, []).append(name)
    try:
        version = tuple(int(x) for x in args.software_version.split("."))
    except ValueError:
        version = ()
    if len(version) != 3:
        raise BridgeError(f"--software-version is X.Y.Z, got {args.software_version!r}")
    return limits, heartbeats, hardware, version


def _controller(args):
    """The --controller and --motor-* options as None (ideal) or a MotorController."""
    import math

    from ..bridge.emulator import MotorController

    if args.controller == "ideal":
        return None
    k = math.radians(1) if args.deg else 1.0
    base = MotorController()
    pick = lambda v, default: default if v is None else v * k  # noqa: E731
    return MotorController(gain=args.motor_gain, accel=pick(args.motor_accel, base.accel), deadband=pick(args.motor_deadband, base.deadband),
                           restart=pick(args.motor_restart, base.restart),
                           stiction_speed=pick(args.motor_stiction, base.stiction_speed))


def run(args) -> int:
    from ..bridge.emulator import Emulator, Faults
    from ..exceptions import BridgeError

    try:
        limits, heartbeats, hardware, version = _settings(args)
        faults = Faults(drop_rate=args.drop_rate, corrupt_rate=args.corrupt_rate, latency=args.latency,
                        stop_answering_after=args.stop_answering_after, seed=args.seed,
                        hardware={d: tuple(n) for d, n in hardware.items()} or None,
                        position_reply=args.position_reply)
        emu = Emulator(q_from_args(args.initial_q, args.deg), faults=faults, log_path=args.log,
                       position_gain=args.position_gain, position_limits=limits["position_limits"],
                       velocity_limits=limits["velocity_limits"], heartbeats=heartbeats,
                       line_rate=not args.instant_line, legacy_ids=not args.no_legacy_ids,
                       software_version=version, heartbeat_stoppable=args.heartbeat_stoppable,
                       controller=_controller(args), keepout=args.keepout)
    except BridgeError as e:
        print(f"alpha5 emulate: error: {e}", file=sys.stderr)
        return 2
    if args.tcp is not None:
        path = emu.start_tcp(args.tcp, args.host)
    elif args.udp is not None:
        path = emu.start_udp(args.udp, args.host)
    else:
        path = emu.start_pty()
    print(f"alpha5 emulate: listening on {path}", flush=True)

    done = threading.Event()

    def _stop(signum, frame):
        done.set()

    previous = signal.signal(signal.SIGTERM, _stop)
    try:
        done.wait(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        emu.stop()
    print("alpha5 emulate: stopped", file=sys.stderr)
    return 0
