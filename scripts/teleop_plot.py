"""The plot of docs/teleop.md: the filter's intervention, commanded vs sent jaw-tip speed against distance.

The jaws driven straight at the tank wall at full speed (reactive.pilot.TANK_RUNS["wall"]) on the
emulator's arm dynamics: the pilot's speed towards the wall, what the filter sent, and what the
emulated arm did (its recorded joints), against the jaws' distance to the wall.

    python scripts/teleop_plot.py [--out docs/teleop_intervention.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from alpha5_planner import params as P
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.reactive.pilot import TANK_RUNS, ScriptedPilot, constant_session
from alpha5_planner.reactive.teleop import FILTER_BUFFER, TeleopOptions, simulate_teleop
from alpha5_planner.robot import load_robot
from alpha5_planner.scene import Scene

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "teleop_intervention.png"))
    args = ap.parse_args()
    robot = load_robot(jaw_opening=P.JAW_MAX)
    scene = Scene.from_toml(ROOT / "examples" / "tank.toml")
    o = TeleopOptions()
    q0, u, target = TANK_RUNS["wall"]
    u = np.asarray(u) / np.linalg.norm(u)
    res = simulate_teleop(robot, scene, np.radians(q0), ScriptedPilot(constant_session(o.max_tip_speed * u, 4.0)), o)
    L = res.log
    from alpha5_planner.collision import CollisionModel

    s = scene.copy()
    s.remove("dead_fish")
    cm = CollisionModel(robot, s, self_collision=True)
    jaw = [i for i, p in enumerate(cm.pairs) if p.other_name == target and p.arm_name.startswith("jaw")]
    d = np.array([cm.distances(q).distance[jaw].min() for q in L.q])
    kin = Kinematics(robot)
    tips = np.array([kin.update(q).frame_position("jaw_tip") for q in L.q])
    arm_v = np.diff(tips, axis=0) / np.diff(L.t)[:, None]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(d * 1e3, (L.tip_cmd @ u) * 1e3, label="pilot's command", color="0.5", lw=2)
    ax.plot(d * 1e3, (L.tip_sent @ u) * 1e3, label="sent by the filter", color="C0")
    ax.plot(d[:-1] * 1e3, (arm_v @ u) * 1e3, "--", label="the emulated arm (measured)", color="C3")
    ax.axvline(o.margin * 1e3, color="k", lw=1, ls=":")
    ax.text(o.margin * 1e3, ax.get_ylim()[1] * 0.9, " margin", fontsize=8)
    ax.axvline((o.margin + FILTER_BUFFER + o.horizon * o.max_tip_speed) * 1e3, color="0.6", lw=1, ls=":")
    ax.text((o.margin + FILTER_BUFFER + o.horizon * o.max_tip_speed) * 1e3, ax.get_ylim()[1] * 0.8,
            " influence at full speed", fontsize=8)
    ax.set_xlabel("jaws to the tank wall [mm]")
    ax.set_ylabel("jaw-tip speed towards the wall [mm/s]")
    ax.set_xlim(left=0)
    ax.invert_xaxis()
    ax.legend(loc="center left", fontsize=8)
    ax.set_title("Teleop: full speed at the wall; the filter slows the jaws to the margin")
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}; closest {d.min() * 1e3:.2f} mm (margin {o.margin * 1e3:.0f} mm)")


if __name__ == "__main__":
    main()
