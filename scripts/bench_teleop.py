"""Per-tick cost of teleop's safety filter (the rows at the measured joints, the least-distance
solve, the binding constraint and the setpoint check), median and p99, next to the tick period.

Runs the four full-speed straight-at sessions of ``examples/tank.toml`` (reactive.pilot.TANK_RUNS)
and a free-space one on the emulator's arm dynamics (simulated clock) and times every tick's
:meth:`TeleopController.step` and :meth:`TeleopController.check_setpoint` on this machine's wall clock.

    python scripts/bench_teleop.py [--seconds 10] [--rate 100]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from alpha5_planner import params as P
from alpha5_planner.reactive.pilot import TANK_RUNS, ScriptedPilot, constant_session
from alpha5_planner.bridge.arm import SimulatedArm
from alpha5_planner.reactive.loop import SimClock
from alpha5_planner.reactive.teleop import TeleopController, TeleopOptions, run_teleop
from alpha5_planner.robot import load_robot
from alpha5_planner.scene import Scene

ROOT = Path(__file__).resolve().parents[1]


class Timed(TeleopController):
    """The controller with each tick's CPU time (this thread's: what the tick costs, whatever else
    the machine runs) added up over step and the setpoint check."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.cpu: list[float] = []

    def step(self, t, q, inp):
        c0 = time.thread_time()
        tick = super().step(t, q, inp)
        self.cpu.append(time.thread_time() - c0)
        return tick

    def check_setpoint(self, setpoint, q):
        c0 = time.thread_time()
        out = super().check_setpoint(setpoint, q)
        self.cpu[-1] += time.thread_time() - c0
        return out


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
    wall, cpu = [], []
    print(f"per tick [ms], period {1e3 / args.rate:.1f} ms; wall clock (what the loop waits) and this thread's CPU time "
          "(what the tick costs, whatever else runs)")
    print(f"{'session':<12} {'ticks':>6} {'wall p50':>9} {'wall p99':>9} {'cpu p50':>8} {'cpu p99':>8}")
    for name, (q0, v) in sessions.items():
        secs = args.seconds if name != "free space" else min(args.seconds, 1.5)
        clock = SimClock()
        ctrl = Timed(robot, scene, o)
        res = run_teleop(ctrl, SimulatedArm(np.radians(q0), clock), clock, ScriptedPilot(constant_session(v, secs)))
        w, c = res.log.compute * 1e3, np.array(ctrl.cpu) * 1e3
        wall.append(w)
        cpu.append(c)
        print(f"{name:<12} {len(w):>6} {np.median(w):>9.2f} {np.percentile(w, 99):>9.2f} {np.median(c):>8.2f} "
              f"{np.percentile(c, 99):>8.2f}")
    w, c = np.concatenate(wall), np.concatenate(cpu)
    print(f"{'all':<12} {len(w):>6} {np.median(w):>9.2f} {np.percentile(w, 99):>9.2f} {np.median(c):>8.2f} "
          f"{np.percentile(c, 99):>8.2f}   ticks over the period: {np.mean(w > 1e3 / args.rate) * 100:.2f} % "
          f"(wall), {np.mean(c > 1e3 / args.rate) * 100:.2f} % (cpu)")


if __name__ == "__main__":
    main()
