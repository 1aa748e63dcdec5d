"""Per-tick cost of teleop's safety filter (the rows at the measured joints, the least-distance
solve, the binding constraint and the setpoint check), median and p99, next to the tick period.

Runs the four full-speed straight-at sessions of ``examples/tank.toml`` (reactive.pilot.TANK_RUNS)
and a free-space one on the emulator's arm dynamics (simulated clock) and times every tick's
:meth:`TeleopController.step` and :meth:`TeleopController.check_setpoint` on this machine's wall clock.

    python scripts/bench_teleop.py [--seconds 10] [--rate 100]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from alpha5_planner import params as P
from alpha5_planner.reactive.pilot import TANK_RUNS, ScriptedPilot, constant_session
from alpha5_planner.reactive.teleop import TeleopOptions, simulate_teleop
from alpha5_planner.robot import load_robot
from alpha5_planner.scene import Scene

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per session (default 10)")
    ap.add_argument("--rate", type=float, default=100.0, help="streaming rate [Hz] (default 100)")
    args = ap.parse_args()
    robot = load_robot(jaw_opening=P.JAW_MAX)
    scene = Scene.from_toml(ROOT / "examples" / "tank.toml")
    o = TeleopOptions(rate_hz=args.rate)
    from alpha5_planner.warmup import warm_up

    warm_up(robot)
    sessions = {name: (q0, o.max_tip_speed * np.asarray(u) / np.linalg.norm(u)) for name, (q0, u, _) in TANK_RUNS.items()}
    sessions["free space"] = ((175.0, 120.0, 40.0, 165.0), np.array([0.03, 0.0, 0.0]))
    everything = []
    print(f"{'session':<12} {'ticks':>6} {'median ms':>10} {'p99 ms':>8} {'max ms':>8}  period {1e3 / args.rate:.1f} ms")
    for name, (q0, v) in sessions.items():
        secs = args.seconds if name != "free space" else min(args.seconds, 1.5)
        res = simulate_teleop(robot, scene, np.radians(q0), ScriptedPilot(constant_session(v, secs)), o)
        c = res.log.compute * 1e3
        everything.append(c)
        print(f"{name:<12} {len(c):>6} {np.median(c):>10.2f} {np.percentile(c, 99):>8.2f} {c.max():>8.2f}")
    c = np.concatenate(everything)
    print(f"{'all':<12} {len(c):>6} {np.median(c):>10.2f} {np.percentile(c, 99):>8.2f} {c.max():>8.2f}  "
          f"({np.mean(c > 1e3 / args.rate) * 100:.2f} % of ticks over the period)")


if __name__ == "__main__":
    main()
