#!/usr/bin/env python3
"""Hardware day: does the arm hold a keep-out volume? Sends one, reads it back, restores. No setpoint.

Usage: python scripts/backstop_check.py --port /dev/ttyUSB0 [--half-duplex]

1. reads the 8 slots the arm holds (KM_BOX_OBSTACLE_02..05, KM_CYLINDER_OBSTACLE_02..05 from the
   base device 0x05) and its collision flag and coordinates, and prints them;
2. installs one box far out of reach (2 m above the base, 10 cm a side: it can stop nothing) with
   ``install_backstop``: written, read back, refused (exit 1, the reason printed) if the arm does
   not hold exactly that;
3. writes the old slots back and reads them again.

Exit status: 0 the arm held the box and has its old slots again; 1 it did not (the message says
what it answered); 2 bad arguments or the port could not be opened.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout without installing

import numpy as np  # noqa: E402

from alpha5_planner.bridge import keepout as K  # noqa: E402
from alpha5_planner.exceptions import BackstopError, BridgeError, BridgeTimeoutError, PacketError  # noqa: E402


def _show(label: str, boxes, cylinders) -> None:
    print(label)
    for pid, b in zip(K.BOX_IDS, boxes):
        print(f"  0x{pid:02X} box      " + ("empty" if b.empty else f"{(b.lo * 1000).round(1).tolist()} .. {(b.hi * 1000).round(1).tolist()} mm"))
    for pid, c in zip(K.CYLINDER_IDS, cylinders):
        print(f"  0x{pid:02X} cylinder " + ("empty" if c.empty else f"{(c.p1 * 1000).round(1).tolist()} - "
                                            f"{(c.p2 * 1000).round(1).tolist()} mm, r {c.radius * 1000:.1f} mm"))


def main(argv=None) -> int:
    from alpha5_planner.bridge.transport import Transport

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", required=True, help="the arm's port: /dev/ttyUSB0, a pty path, socket://HOST:PORT, udp://HOST:PORT")
    ap.add_argument("--half-duplex", action="store_true", help="RS-485 bus: one request at a time")
    args = ap.parse_args(argv)
    try:
        transport = Transport(args.port, half_duplex=args.half_duplex)
    except BridgeError as e:
        print(f"backstop_check: {e}", file=sys.stderr)
        return 2
    with transport:
        try:
            _show("the arm holds:", *K.read_volumes(transport))
            print(f"collision flag: {K.read_collision(transport).describe()}")
        except (BridgeTimeoutError, PacketError) as e:
            print(f"backstop_check: the arm does not report its keep-out volumes or flag: {e}", file=sys.stderr)
            return 1
        far = K.KeepOutBox(np.array([-0.05, -0.05, 2.0]), np.array([0.05, 0.05, 2.1]), "out of reach")
        try:
            with K.install_backstop(transport, [far]):
                _show("installed and read back:", *K.read_volumes(transport))
        except BackstopError as e:
            print(f"backstop_check: refused: {e}", file=sys.stderr)
            return 1
        _show("restored:", *K.read_volumes(transport))
    print("backstop_check: the arm holds what it is sent")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
