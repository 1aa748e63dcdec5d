"""Loop timing of the reactive controller against its budget (one period at the control rate).

Runs the crossing-fish episode (examples/crossing_fish.toml) twice: on the simulated arm and clock
(compute time of the field + safety filter per tick), and in real time through the serial bridge to
an emulator on a pseudo-terminal (compute time and the actual period, I/O included). Prints
p50 / p99 / max of both against the budget and writes them as JSON. Numbers depend on the machine
and its load: this script records them, no test asserts on them.

    python scripts/bench_reactive.py --out out/bench_reactive.json
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
START, GOAL = np.radians([60.0, 110.0, 100.0, 0.0]), np.radians([130.0, 110.0, 100.0, 0.0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=100.0, help="control rate [Hz] (default 100)")
    ap.add_argument("--scene", default=str(ROOT / "examples" / "crossing_fish.toml"), help="scene TOML (default: crossing fish)")
    ap.add_argument("--no-emulator", action="store_true", help="only the simulated run")
    ap.add_argument("--out", metavar="FILE.json", help="write the numbers here")
    args = ap.parse_args(argv)

    from alpha5_planner import reactive as R
    from alpha5_planner.bridge.emulator import Emulator
    from alpha5_planner.bridge.transport import Transport
    from alpha5_planner.robot import load_robot
    from alpha5_planner.scene import Scene

    robot = load_robot()
    opts = R.ReactiveOptions(rate_hz=args.rate)
    runs = {}
    print(f"budget {1e3 / args.rate:.1f} ms per tick at {args.rate:g} Hz; {platform.processor() or platform.machine()}")
    res = R.simulate(robot, Scene.from_toml(args.scene), START, GOAL, opts)
    runs["simulated"] = res
    if not args.no_emulator:
        with Emulator(initial_q=START) as emu, Transport(emu.start_pty()) as tr:
            runs["emulator (pty, real time)"] = R.run_bridge(robot, Scene.from_toml(args.scene), tr, GOAL, opts, q_start=START)
    doc = {"rate_hz": args.rate, "budget_ms": 1e3 / args.rate, "machine": platform.platform(), "runs": {}}
    for name, r in runs.items():
        tm = r.timing
        print(f"{name:<28} {r.outcome}: {r.ticks} ticks; {tm.summary()}")
        doc["runs"][name] = {"outcome": str(r.outcome), "ticks": r.ticks,
                             **{k: getattr(tm, k) * 1e3 for k in ("compute_p50", "compute_p99", "compute_max",
                                                                  "period_p50", "period_p99", "period_max")},
                             "overruns": tm.overruns}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=2))
        print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
