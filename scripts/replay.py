#!/usr/bin/env python3
"""The hardware session: replay a plan on the Reach Alpha 5 and record it.

Same options as ``alpha5 replay`` (``--help`` lists them), plus ``--probe``, which only asks every
device who it is and where it stands, and sends no setpoint::

    python scripts/replay.py --probe --port /dev/ttyUSB0
    python scripts/replay.py plan.json --scene tank.toml --port /dev/ttyUSB0 --record out/arm-run.csv --mat

Checklist for the day the bridge meets the arm:

1. Arm powered, in the water or clamped, nothing within reach of it. Someone holds the power switch.
2. ``--probe``: five devices answer (0x01 jaws .. 0x05 base), positions look right, voltage sane,
   the arm's own limits next to the model's (``docs/hardware-day.md`` is the whole checklist).
3. The plan's start is where the arm is (the replay refuses to start more than 2 degrees off;
   ``--approach`` moves there in a straight joint-space line at half speed, checked with the rest,
   shown and confirmed on the terminal; ``--yes`` for a script).
   Give the scene the plan was made in (``--scene``): the exact setpoints are checked against it,
   the limits, the speeds and the arm itself before the first byte (docs/bridge.md).
4. First run slowly: ``--speed-fraction 0.3``. RS-485 adapters: ``--half-duplex``.
5. Ctrl-C (or SIGTERM, SIGHUP) at any time: every device, the jaws included, is told to hold still
   and standby, the recording keeps every sample.
6. Look at the tracking-error table and the plot; tune ``--lead`` (about the arm's position-loop
   time constant) if the measured curve lags or leads the commanded one.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout without installing


def probe(port: str, half_duplex: bool = False) -> int:
    """Print what every device says about itself, the arm's limits next to the model's and where
    they differ; sends REQUESTs only, no setpoint. Works on current firmware, which no longer
    answers SERIAL_NUMBER (0x61) and MODEL_NUMBER (0x62): those are optional.

    Exit status: 0 every device answered its limits and reports no fault; 1 otherwise.
    """
    from alpha5_planner.bridge.arm_info import bus_budget, read_arm
    from alpha5_planner.bridge.transport import Transport
    from alpha5_planner.exceptions import BridgeError

    try:
        with Transport(port, half_duplex=half_duplex, timeout=0.1, retries=2, stop_on_fault=False) as tr:
            report = read_arm(tr, device_ids=(0x01, 0x02, 0x03, 0x04, 0x05))
            stats = tr.stats
    except BridgeError as e:
        print(f"replay.py --probe: error: {e}", file=sys.stderr)
        return 1
    print(report.format())
    budget = bus_budget(50.0, report=report, half_duplex=half_duplex)
    hb = report.heartbeats()
    if hb:
        print("heartbeats left on: " + "; ".join(f"0x{d:02X} {hz} Hz" for d, (hz, _) in hb.items())
              + f" ({report.heartbeat_bytes_per_s():.0f} bytes/s; they cannot be stopped, power-cycle the arm to clear)")
    print(f"bus at 50 Hz streaming: {budget.load:.0%} of the line" + (f" -- {budget.warning}" if budget.warning else ""))
    if stats.implausible:
        print(f"implausible answers dropped: {stats.implausible} ({dict(stats.implausible_reasons)})")
    status = 0
    for f in report.faults():
        print(f"FAULT {f}")
        status = 1
    for d in report.devices:
        if d.position_limits is None or d.velocity_limits is None:
            status = 1
    return status


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--probe" in argv:
        import argparse

        p = argparse.ArgumentParser(prog="replay.py --probe", description="ask every device who it is; no setpoints")
        p.add_argument("--probe", action="store_true")
        p.add_argument("--port", required=True, metavar="URL", help="/dev/ttyUSB0, a pty path, socket://HOST:PORT")
        p.add_argument("--half-duplex", action="store_true", help="RS-485 bus")
        a = p.parse_args(argv)
        return probe(a.port, a.half_duplex)
    from alpha5_planner.cli import main as cli_main

    return cli_main(["replay", *argv])


if __name__ == "__main__":
    raise SystemExit(main())
