"""``alpha5 replay``: move the arm (or the emulator) through a plan or trajectory and record it.

Input: the JSON that ``alpha5 plan --out`` writes (a geometric path, time-parameterised here at
``--speed-fraction`` of the rated speeds) or a trajectory CSV
(``t,base,shoulder,elbow,wrist,v_base,...``). A trajectory that leaves the joint limits or exceeds
the rated speeds is refused before the port is even opened; with the port open, before any
setpoint, the arm is read (its own POSITION_LIMITS, VELOCITY_LIMITS, MODE, HARDWARE_STATUS,
heartbeats: :mod:`alpha5_planner.bridge.arm_info`) and a trajectory it would not follow, a fault
or a line saturated by heartbeats is refused too. Then the trajectory is streamed at
``--rate`` Hz, recorded to ``--record`` as it goes, and the tracking error and a plot of
commanded against measured joints are written.

Exit status: 0 done and settled at the goal; 1 stopped by a fault (feedback lost, port error)
or not settled; 2 refused before anything was sent; 130 interrupted (Ctrl-C or SIGTERM). On a
fault or an interruption the arm is commanded to hold still and standby, and the port is closed.
"""

from __future__ import annotations

import json
import math
import signal
import sys
from pathlib import Path

import numpy as np

from ._common import add_deg_flag, fmt_q


def add_arguments(parser) -> None:
    parser.add_argument("input", metavar="PLAN_OR_TRAJECTORY",
                        help="a plan JSON (alpha5 plan --out) or a trajectory CSV (t,base,...,v_wrist)")
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--port", metavar="URL",
                        help="the arm's serial port: /dev/ttyUSB0, a pty path, socket://HOST:PORT, loop://")
    target.add_argument("--emulator", action="store_true",
                        help="replay on an in-process emulator started at the trajectory's start")
    parser.add_argument("--record", metavar="FILE.csv", required=True,
                        help="recording CSV (t, cmd_*, meas_*), written and flushed sample by sample")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="setpoint and polling rate [Hz] (default 50)")
    parser.add_argument("--plot", metavar="FILE.png", help="figure of commanded vs measured joints (default: the recording's name with .png)")
    parser.add_argument("--no-plot", action="store_true", help="do not write the figure")
    parser.add_argument("--npz", nargs="?", const="", metavar="FILE.npz",
                        help="also export the recording as NumPy .npz (default name: the recording's with .npz)")
    parser.add_argument("--mat", nargs="?", const="", metavar="FILE.mat",
                        help="also export the recording as a MATLAB .mat file (default name: the recording's with .mat)")
    parser.add_argument("--speed-fraction", type=float, default=0.9, metavar="F",
                        help="plan input only: time-parameterise at this fraction of the rated speeds, leaving "
                        "the arm's position loop headroom to catch up (default 0.9)")
    parser.add_argument("--method", choices=("toppra", "trapezoid"), default="toppra",
                        help="plan input only: time parameterisation (default toppra: smooth and time-optimal)")
    parser.add_argument("--lead", type=float, default=0.1, metavar="S",
                        help="velocity feed-forward: setpoints lead the reference by S seconds along its velocity "
                        "(about the arm's position-loop time constant; 0 turns it off; default 0.1)")
    parser.add_argument("--feedback-timeout", type=float, default=0.5, metavar="S",
                        help="stop the arm (hold, standby) when position feedback stops for S seconds (default 0.5)")
    parser.add_argument("--settle-timeout", type=float, default=3.0, metavar="S",
                        help="after the trajectory, wait up to S seconds for the arm to reach the goal (default 3)")
    parser.add_argument("--start-tolerance", type=float, default=None, metavar="ANGLE",
                        help="refuse to start if the arm is further than this from the trajectory's start "
                        "(default 2 deg; radians, or degrees with --deg)")
    parser.add_argument("--approach", action="store_true",
                        help="if the arm is away from the start, first move there in a straight joint-space line at "
                        "half the rated speeds (make sure that line is collision-free)")
    parser.add_argument("--half-duplex", action="store_true",
                        help="RS-485 bus: one request at a time, no broadcasts, own echo discarded")
    parser.add_argument("--standby-at-end", action="store_true",
                        help="put the joints in standby after a completed run (default: leave them holding the goal)")
    add_deg_flag(parser)


def load_trajectory(path: str | Path, *, speed_fraction: float = 0.9, method: str = "toppra"):
    """A Trajectory from a plan JSON (time-parameterised here) or a trajectory CSV."""
    from .. import params as P
    from ..exceptions import TrajectoryError
    from ..trajectory import Trajectory, time_parameterize

    path = Path(path)
    if not path.exists():
        raise TrajectoryError(f"no such file: {path}")
    if path.suffix.lower() == ".csv":
        return Trajectory.from_csv(path)
    from ..planning import check_plan_file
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
    return time_parameterize(doc["path"], v_max=P.V_MAX * speed_fraction, method=method)


def _default(arg: str | None, record: Path, suffix: str) -> Path | None:
    if arg is None:
        return None
    return Path(arg) if arg else record.with_suffix(suffix)


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def run(args) -> int:
    from ..bridge.safety import refuse_unsafe
    from ..bridge.streamer import StreamConfig
    from ..exceptions import BridgeError, TrajectoryError

    from ._common import check_output

    for flag, value in (("--record", args.record), ("--plot", args.plot), ("--npz", args.npz), ("--mat", args.mat)):
        check_output(value, flag)  # a missing folder is refused before anything is sent
    record = Path(args.record)
    tol = args.start_tolerance
    tol = math.radians(2.0) if tol is None else (math.radians(tol) if args.deg else tol)
    try:
        config = StreamConfig(rate_hz=args.rate, lead=args.lead, feedback_timeout=args.feedback_timeout,
                              settle_timeout=args.settle_timeout, start_tolerance=tol)
        traj = load_trajectory(args.input, speed_fraction=args.speed_fraction, method=args.method)
        refuse_unsafe(traj)  # before the port is opened: not a byte goes out
    except (TrajectoryError, BridgeError) as e:
        print(f"alpha5 replay: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    print(f"trajectory: {traj.t.size} samples over {traj.duration:.2f} s, "
          f"from {fmt_q(traj.start, args.deg)} to {fmt_q(traj.goal, args.deg)}")

    emu = None
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        if args.emulator:
            from ..bridge.emulator import Emulator

            emu = Emulator(initial_q=traj.start)
            url = emu.start_pty()
            print(f"emulator on {url}")
        else:
            url = args.port
        return _stream(args, url, traj, config, record)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if emu is not None:
            emu.stop()


def _stream(args, url, traj, config, record: Path) -> int:
    from ..bridge.recording import CsvRecorder, format_tracking, load_recording, plot_tracking, save_mat, save_npz, tracking_error
    from ..bridge.safety import SafetyGuard
    from ..bridge.streamer import stream
    from ..bridge.transport import Transport
    from ..exceptions import Alpha5Error

    guard = None
    recorder = None
    status = 0
    try:
        with Transport(url, half_duplex=args.half_duplex) as transport:
            refused = _refuse_for_arm(args, transport, traj, config)  # the arm's own limits, before a setpoint
            if refused:
                return refused
            with CsvRecorder(record) as recorder:
                guard = SafetyGuard(transport)
                result = stream(transport, traj, config=config, recorder=recorder, approach=args.approach, guard=guard)
                if args.standby_at_end:
                    guard.stop()
    except KeyboardInterrupt:
        print(f"alpha5 replay: interrupted; {_aftermath(guard, recorder, record)}", file=sys.stderr)
        return 130
    except Alpha5Error as e:
        print(f"alpha5 replay: error: {e}; {_aftermath(guard, recorder, record)}", file=sys.stderr)
        return 1

    print(f"streamed {result.ticks} ticks at {config.rate_hz:g} Hz in {result.duration:.2f} s, "
          f"{result.missed} without an answer; {result.samples} samples in {record}")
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


def _refuse_for_arm(args, transport, traj, config) -> int:
    """Read the arm (REQUESTs only) and refuse what it forbids: its own position limits and speeds,
    a hardware fault, a line saturated by heartbeats (issue 12). Returns 2 when refused, else 0."""
    from .. import params as P
    from ..bridge.arm_info import check_at_connect
    from ..exceptions import BridgeError, TrajectoryError

    try:
        report = check_at_connect(transport, traj, rate_hz=config.rate_hz, lead=config.lead,
                                  half_duplex=args.half_duplex, say=print)
        if args.approach and np.any(config.approach_speed * P.V_MAX > report.velocity_limits() * (1 + 1e-3)):
            raise TrajectoryError(
                f"the approach move runs at {config.approach_speed:g} of the rated speeds, faster than the arm's own "
                f"VELOCITY_LIMITS {np.degrees(report.velocity_limits()).round(2).tolist()} deg/s allow")
    except (TrajectoryError, BridgeError) as e:
        print(f"alpha5 replay: refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    return 0


def _aftermath(guard, recorder, record: Path) -> str:
    if guard is not None and guard.stopped and not guard.problems:
        arm = "the arm was commanded to hold still and then standby, and the port closed"
    elif guard is not None and guard.stopped:
        arm = "the hold and standby commands could not all be sent (" + "; ".join(guard.problems) + ")"
    else:
        arm = "no setpoint had been sent"
    kept = f"{recorder.samples} samples kept in {record}" if recorder is not None else "nothing recorded"
    return f"{arm}; {kept}"
