"""``alpha5 emulate``: an emulator of the arm on a pseudo-terminal or a TCP port.

Prints ``alpha5 emulate: listening on PATH`` (a pty path, or ``socket://HOST:PORT``) on the first
line of standard output, then serves until Ctrl-C or SIGTERM (or ``--duration``). Point
``alpha5 replay --port PATH`` (or any Reach client) at it.
"""

from __future__ import annotations

import signal
import sys
import threading

from ._common import add_deg_flag, add_q_argument, q_from_args, tcp_port


def add_arguments(parser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal (the default); its path is printed")
    where.add_argument("--tcp", type=tcp_port, metavar="PORT", help="serve on this TCP port instead (0: any free port); "
                       "clients open socket://HOST:PORT")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on with --tcp (default 127.0.0.1)")
    add_q_argument(parser, "--initial-q", "joint angles at power-up (default mid-travel)", required=False)
    add_deg_flag(parser)
    parser.add_argument("--position-gain", type=float, default=10.0, metavar="PER_S",
                        help="gain of the emulated position loop [1/s] (default 10)")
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
    parser.add_argument("--log", metavar="FILE", help="append every received packet to FILE as JSON lines")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="exit after S seconds (default: run until stopped)")


def run(args) -> int:
    from ..bridge.emulator import Emulator, Faults

    faults = Faults(drop_rate=args.drop_rate, corrupt_rate=args.corrupt_rate, latency=args.latency,
                    stop_answering_after=args.stop_answering_after, seed=args.seed)
    emu = Emulator(q_from_args(args.initial_q, args.deg), faults=faults, log_path=args.log,
                   position_gain=args.position_gain)
    path = emu.start_tcp(args.tcp, args.host) if args.tcp is not None else emu.start_pty()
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
