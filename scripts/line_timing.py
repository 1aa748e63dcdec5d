#!/usr/bin/env python3
"""How long one streaming tick takes on the line: the emulator at 115200 baud against an instant line.

A tick of the replay streamer writes, in one burst, a POSITION setpoint and a REQUEST of POSITION
for each of the four joints (68 bytes) and waits for the four answers (40 bytes). At 115200 baud
and 10 bits a byte the last answer can arrive at the earliest about 7.6 ms after the burst; the
streamer waits 80 % of a period (16 ms at 50 Hz; it waited 60 %, 12 ms, before). This prints the
measured time from the burst to the last answer (percentiles over ``--ticks`` ticks) on an in-process emulator over a real pty,
with the line rate and without, side by side, and the bus budget of the stream::

    nice -n 10 python scripts/line_timing.py --ticks 200
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402


def measure(line_rate: bool, ticks: int, period: float) -> np.ndarray:
    from alpha5_planner import params as P
    from alpha5_planner.bridge.emulator import Emulator
    from alpha5_planner.bridge.protocol import PacketID, position_packet
    from alpha5_planner.bridge.transport import Transport

    q0 = (P.Q_MIN + P.Q_MAX) / 2
    out = []
    with Emulator(initial_q=q0, line_rate=line_rate) as emu, Transport(emu.start_pty(), timeout=0.1) as tr:
        queries = [(d, (PacketID.POSITION,)) for d in P.DEVICE_IDS]
        for _ in range(ticks):
            t = time.monotonic()
            answers, arrived = tr.request_many(queries, timeout=period, return_times=True,
                                               extra=[position_packet(d, float(x)) for d, x in zip(P.DEVICE_IDS, q0)])
            out.append(max(arrived) - t if all(a for a in answers) else np.nan)
            time.sleep(max(0.0, period - (time.monotonic() - t)))
    return np.array(out)


def main() -> int:
    from alpha5_planner.bridge.arm_info import bus_budget, exchange_line_time

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ticks", type=int, default=200, help="ticks to time (default 200)")
    p.add_argument("--rate", type=float, default=50.0, help="tick rate [Hz] (default 50)")
    a = p.parse_args()
    period = 1.0 / a.rate
    print(f"bytes of a tick on the line (upper bound): {exchange_line_time(4, 4) * 1e3:.2f} ms; "
          f"the streamer waits {0.8 * period * 1e3:.1f} ms; bus load {bus_budget(a.rate).load:.0%}")
    with open("/proc/loadavg") as f:
        print(f"load average: {f.read().split()[0]}")
    print(f"{'line':>10} {'p50 ms':>8} {'p90 ms':>8} {'p99 ms':>8} {'max ms':>8} {f'> {0.8 * period * 1e3:.0f} ms':>10}")
    for line_rate in (True, False):
        t = measure(line_rate, a.ticks, period) * 1e3
        late = np.mean(~(t <= 0.8 * period * 1e3))
        print(f"{'115200' if line_rate else 'instant':>10} " + " ".join(f"{x:8.2f}" for x in np.nanpercentile(t, [50, 90, 99, 100]))
              + f" {late:10.1%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
