#!/usr/bin/env python3
"""Draw a scene with the keep-out volumes chosen for a plan: docs/backstop.png.

Usage: python scripts/plot_backstop.py [--out docs/backstop.png] [--near M]

The clutter scene of the benchmark, its first query planned with ``auto`` (seed 0), and the
volumes of :func:`alpha5_planner.collision.backstop.choose_backstop` with ``--near`` (default 0.3 m, so
that every obstacle of the scene is covered and the picture shows the most volumes: at most 4
boxes and 4 cylinders).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from alpha5_planner.collision.backstop import arm_points, choose_backstop
    from alpha5_planner.planning import plan
    from alpha5_planner.queries import load_queries, load_scene
    from alpha5_planner.robot import load_robot

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "backstop.png")
    ap.add_argument("--near", type=float, default=0.3)
    args = ap.parse_args(argv)
    robot, scene = load_robot(), load_scene("clutter")
    q = load_queries(scenes=["clutter"])[0]
    path = plan(robot, scene, q.start, q.goal, method="auto", seed=0).path
    choice = choose_backstop(robot, scene, path, near=args.near)
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    rng = np.random.default_rng(0)
    for ob in scene:  # the obstacles as point clouds of their surface
        c = np.asarray(ob.position)
        if ob.kind == "sphere":
            u = rng.normal(size=(400, 3))
            p = c + ob.spec["radius"] * u / np.linalg.norm(u, axis=1)[:, None]
        elif ob.kind == "box":
            p = c + (rng.uniform(-0.5, 0.5, (600, 3)) * ob.spec["size"]) @ np.asarray(ob.rotation).T
        else:
            a = rng.uniform(0, 2 * np.pi, 600)
            s = rng.uniform(-0.5, 0.5, 600) * ob.spec["length"]
            loc = np.c_[ob.spec["radius"] * np.cos(a), ob.spec["radius"] * np.sin(a), s]
            p = c + loc @ np.asarray(ob.rotation).T
        ax.scatter(*p.T, s=1, color="k", alpha=0.4)
    for v in choice.volumes:
        if v.kind == "box":
            lo, hi = v.lo, v.hi
            for x in (lo[0], hi[0]):
                for y in (lo[1], hi[1]):
                    ax.plot([x, x], [y, y], [lo[2], hi[2]], color="tab:red")
            for z in (lo[2], hi[2]):
                ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], [z] * 5, color="tab:red")
        else:
            u = (v.p2 - v.p1) / np.linalg.norm(v.p2 - v.p1)
            e1 = np.cross(u, [1, 0, 0] if abs(u[0]) < 0.9 else [0, 1, 0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(u, e1)
            a = np.linspace(0, 2 * np.pi, 40)
            for end in (v.p1, v.p2):
                ring = end + v.radius * (np.outer(np.cos(a), e1) + np.outer(np.sin(a), e2))
                ax.plot(*ring.T, color="tab:blue")
            for k in range(0, 40, 10):
                seg = np.array([v.p1, v.p2]) + v.radius * (np.cos(a[k]) * e1 + np.sin(a[k]) * e2)
                ax.plot(*seg.T, color="tab:blue")
    for qq in path[:: max(1, len(path) // 6)]:
        ax.plot(*arm_points(qq).T, color="tab:green", lw=2)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"clutter: {len(choice.boxes)} boxes (red), {len(choice.cylinders)} cylinders (blue) for the\n"
                 f"obstacles within {args.near:g} m of a plan (the arm's skeleton in green)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}: {choice.summary()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
