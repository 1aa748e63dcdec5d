#!/usr/bin/env python3
"""The hardware session: replay a plan on the Reach Alpha 5 and record it.

Same options as ``alpha5 replay`` (``--help`` lists them), plus ``--probe``, which only asks every
device who it is and where it stands, and sends no setpoint::

    python scripts/replay.py --probe --port /dev/ttyUSB0
    python scripts/replay.py plan.json --scene tank.toml --port /dev/ttyUSB0 --record out/arm-run.csv --mat

Checklist for the day the bridge meets the arm:

1. Arm powered, in the water or clamped, nothing within reach of it. Someone holds the power switch.
2. ``--probe``: five devices answer (0x01 jaws .. 0x05 base), positions look right, voltage sane.
3. The plan's start is where the arm is (the replay refuses to start more than 2 degrees off;
   ``--approach`` moves there in a straight joint-space line at half speed, checked with the rest).
   Give the scene the plan was made in (``--scene``): the exact setpoints are checked against it,
   the limits, the speeds and the arm itself before the first byte (docs/bridge.md).
4. First run slowly: ``--speed-fraction 0.3``. RS-485 adapters: ``--half-duplex``.
5. Ctrl-C at any time: the arm is told to hold still and standby, the recording keeps every sample.
6. Look at the tracking-error table and the plot; tune ``--lead`` (about the arm's position-loop
   time constant) if the measured curve lags or leads the commanded one.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout without installing


def probe(port: str, half_duplex: bool = False) -> int:
    """Print what every device says about itself; sends requests only, no setpoint."""
    from alpha5_planner import params as P
    from alpha5_planner.bridge.protocol import Mode, PacketID
    from alpha5_planner.bridge.transport import Transport
    from alpha5_planner.exceptions import BridgeError

    names = {P.JAW_DEVICE_ID: "jaws", **dict(zip(P.DEVICE_IDS, P.JOINT_NAMES))}
    ids = (PacketID.POSITION, PacketID.MODE, PacketID.POSITION_LIMITS, PacketID.SERIAL_NUMBER,
           PacketID.MODEL_NUMBER, PacketID.SOFTWARE_VERSION, PacketID.VOLTAGE, PacketID.INTERNAL_TEMPERATURE)
    status = 0
    with Transport(port, half_duplex=half_duplex, timeout=0.1, retries=2) as tr:
        for dev in sorted(names):
            try:
                got = tr.request(dev, *ids)
            except BridgeError as e:
                print(f"0x{dev:02X} {names[dev]:9s} no answer: {e}")
                status = 1
                continue
            (pos,) = got[PacketID.POSITION].floats()
            hi, lo = got[PacketID.POSITION_LIMITS].floats()
            unit, conv = ("mm", 1.0) if dev == P.JAW_DEVICE_ID else ("deg", 57.29577951308232)
            try:
                mode = Mode(got[PacketID.MODE].data[0]).name
            except ValueError:
                mode = f"0x{got[PacketID.MODE].data[0]:02X}"
            print(f"0x{dev:02X} {names[dev]:9s} pos {pos * conv:8.2f} {unit}  limits [{lo * conv:.1f}, {hi * conv:.1f}]  "
                  f"mode {mode:8s} serial {got[PacketID.SERIAL_NUMBER].floats()[0]:.0f}  "
                  f"model {got[PacketID.MODEL_NUMBER].floats()[0]:g}  "
                  f"sw {'.'.join(map(str, got[PacketID.SOFTWARE_VERSION].data))}  "
                  f"{got[PacketID.VOLTAGE].floats()[0]:.1f} V  {got[PacketID.INTERNAL_TEMPERATURE].floats()[0]:.1f} degC")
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
