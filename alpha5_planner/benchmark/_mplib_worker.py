"""The mplib worker: runs in mplib's own venv (mplib 0.2.1 bundles its own OMPL, FCL and Pinocchio,
and needs numpy < 2), started by :mod:`alpha5_planner.benchmark.mplib_peer`.

Standard library, numpy and mplib only (this file is run by path, not imported from the package).
One JSON request per line on stdin, one JSON answer per line on stdout:

- ``{"op": "plan", "urdf": path, "srdf": path, "obstacles": [{"name", "type", "size", "T"}],
  "start": [4], "goal": [4], "time_limit": s, "range": rad, "seed": int, "simplify": bool}``
  -> ``{"ok": true, "status": str, "path": [[4], ...] | null, "time_s": s, "setup_s": s}``;
  ``time_s`` is mplib's OMPL RRT-Connect call with its simplification (the call
  ``Planner.plan_qpos`` makes before its time parametrisation, which is left out);
- ``{"op": "collides", "urdf", "srdf", "obstacles", "qs": [[4], ...]}`` -> ``{"ok": true,
  "collides": [bool, ...]}``: mplib's collision verdict (self and world) at each configuration;
- ``{"op": "ping"}`` -> ``{"ok": true, "mplib": version}``.

A failure answers ``{"ok": false, "error": str}``.
"""

import json
import sys
import time
import traceback

import numpy as np

_planners = {}


def _planner(urdf, srdf):
    import mplib

    key = (urdf, srdf)
    if key not in _planners:
        _planners[key] = mplib.Planner(urdf=urdf, srdf=srdf, move_group="wrist_link")
    return _planners[key]


def _obstacle(spec):
    from mplib import Pose
    from mplib.collision_detection import fcl

    t, s = spec["type"], spec["size"]
    if t == "sphere":
        g = fcl.Sphere(float(s[0]))
    elif t == "box":
        g = fcl.Box(np.array(s, dtype=float))
    elif t == "cylinder":
        g = fcl.Cylinder(float(s[0]), float(s[1]))
    else:
        raise ValueError(f"unknown obstacle type {t!r}")
    T = np.array(spec["T"], dtype=float)
    return fcl.FCLObject(spec["name"], Pose(T), [fcl.CollisionObject(g)], [Pose()])


def _world(req):
    p = _planner(req["urdf"], req["srdf"])
    world = p.planning_world
    for name in list(world.get_object_names()):
        world.remove_object(name)
    for spec in req["obstacles"]:
        world.add_object(_obstacle(spec))
    return p, world


def _collides(req):
    p, world = _world(req)
    out = []
    for q in req["qs"]:
        p.robot.set_qpos(p.pad_move_group_qpos(np.array(q, dtype=float)), True)
        out.append(len(world.check_collision()) > 0)
    return {"ok": True, "collides": out}


def _plan(req):
    import mplib

    t0 = time.perf_counter()
    p, world = _world(req)
    mplib.set_global_seed(int(req["seed"]))
    start = p.pad_move_group_qpos(np.array(req["start"], dtype=float))
    p.robot.set_qpos(start, True)
    t1 = time.perf_counter()
    status, path = p.planner.plan(start[p.move_group_joint_indices], [np.array(req["goal"], dtype=float)],
                                  time=float(req["time_limit"]), range=float(req["range"]),
                                  simplify=bool(req["simplify"]))
    t2 = time.perf_counter()
    ok = status == "Exact solution"
    return {"ok": True, "status": str(status), "path": np.asarray(path).tolist() if ok else None,
            "time_s": t2 - t1, "setup_s": t1 - t0}


def main():
    import os

    # the answers go to the original stdout; anything the C++ libraries print goes to stderr
    proto = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            req = json.loads(line)
            if req["op"] == "ping":
                import mplib

                out = {"ok": True, "mplib": getattr(mplib, "__version__", "?")}
            elif req["op"] == "plan":
                out = _plan(req)
            elif req["op"] == "collides":
                out = _collides(req)
            else:
                out = {"ok": False, "error": f"unknown op {req['op']!r}"}
        except Exception as e:  # noqa: BLE001 - every failure goes back to the caller as text
            out = {"ok": False, "error": f"{type(e).__name__}: {e}", "trace": traceback.format_exc()}
        proto.write(json.dumps(out) + "\n")
        proto.flush()


if __name__ == "__main__":
    main()
