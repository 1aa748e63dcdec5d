"""The arm's own backstop for the commands that move it (``replay`` now; ``pick`` and ``react`` next).

Three calls, in this order::

    add_backstop_arguments(parser)                       # --no-backstop, --backstop-scene, ...
    choice = choose(args, robot, scene, path, say=print) # before the port opens; None: off or nothing to send
    with installed(transport, choice, record, say=print) as watch:   # sends, reads back, refuses
        stream(..., watch=watch)                         # the arm's collision flag stops the stream

``choose`` raises :class:`~alpha5_planner.exceptions.BackstopError` (the command refuses, exit 2)
when obstacles the motion comes near cannot be covered by 4 boxes and 4 cylinders, unless
``--backstop-partial``. ``installed`` raises BackstopError when the arm does not hold what was sent
and writes the volumes and the arm's last collision report beside the recording
(``REC.backstop.json``), whatever happens.
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path

import numpy as np


def add_backstop_arguments(parser) -> None:
    g = parser.add_argument_group("the arm's own backstop (its keep-out volumes)")
    g.add_argument("--no-backstop", action="store_true",
                   help="do not send the arm its keep-out volumes (by default up to 4 boxes and 4 cylinders covering "
                   "every obstacle of the scene the motion comes near are sent, read back, and the arm's collision "
                   "flag stops the run; the run says when this is off)")
    g.add_argument("--backstop-scene", metavar="FILE.toml",
                   help="the obstacles the arm's own controller keeps out of (default: --scene)")
    g.add_argument("--backstop-near", type=float, default=0.05, metavar="M",
                   help="cover every obstacle the motion comes within M metres of (default 0.05)")
    g.add_argument("--backstop-partial", action="store_true",
                   help="move even when some of those obstacles cannot be covered with 4 boxes and 4 cylinders "
                   "(they are listed)")


def choose(args, robot, scene, path, *, say=print, scene_path=None):
    """The volumes for this motion (a :class:`~alpha5_planner.collision.backstop.BackstopChoice`), or None when off/empty.

    ``scene``: the scene the motion was checked in (``--backstop-scene`` replaces it); ``scene_path``:
    read that file instead (when the caller holds only the path).
    """
    from ..collision.backstop import choose_backstop
    from ..exceptions import BackstopError
    from ..scene import Scene

    if args.no_backstop:
        say("backstop: OFF (--no-backstop): the arm's own keep-out volumes are not sent; only the host keeps it clear")
        return None
    if args.backstop_scene or scene_path:
        scene = Scene.from_toml(args.backstop_scene or scene_path)
    if scene is None:
        say("backstop: no scene, so no keep-out volumes to send (give --scene or --backstop-scene)")
        return None
    choice = choose_backstop(robot, scene, np.asarray(path), near=args.backstop_near)
    say(f"backstop: {choice.summary()}")
    for v in choice.volumes:
        say(f"  {v.describe()}")
    if choice.uncovered and not args.backstop_partial:
        raise BackstopError("the arm's backstop cannot cover " + ", ".join(choice.uncovered)
                            + " with 4 boxes and 4 cylinders; --backstop-partial moves anyway")
    if not choice.volumes:
        return None
    return choice


def keepout_volumes(choice):
    """The bridge's boxes and cylinders of a choice."""
    from ..bridge.keepout import KeepOutBox, KeepOutCylinder

    boxes = [KeepOutBox(v.lo, v.hi, ",".join(v.covers)) for v in choice.boxes]
    cylinders = [KeepOutCylinder(v.p1, v.p2, v.radius, ",".join(v.covers)) for v in choice.cylinders]
    return boxes, cylinders


def report_path(record) -> Path:
    stem = Path(record).with_suffix("")
    return stem.with_name(f"{stem.name}.backstop.json")


@contextmanager
def installed(transport, choice, record=None, *, say=print):
    """Install ``choice`` on the arm (None: nothing) and yield the watch for ``stream(watch=...)``."""
    from ..bridge.keepout import install_backstop

    if choice is None:
        yield None
        return
    boxes, cylinders = keepout_volumes(choice)
    backstop = None
    try:
        with install_backstop(transport, boxes, cylinders) as backstop:
            say(f"backstop: {len(boxes)} box(es) and {len(cylinders)} cylinder(s) sent and read back from the arm")
            yield backstop.watch
    finally:
        if record is not None and backstop is not None:
            doc = {"volumes": [{"kind": v.kind, "covers": list(v.covers), "margin_m": v.margin,
                                **({"lo_m": v.lo.tolist(), "hi_m": v.hi.tolist()} if v.kind == "box" else
                                   {"p1_m": v.p1.tolist(), "p2_m": v.p2.tolist(), "radius_m": v.radius})}
                               for v in choice.volumes],
                   "arm_report": None if backstop.report is None else backstop.report.to_dict()}
            try:
                report_path(record).write_text(json.dumps(doc, indent=1) + "\n")
            except OSError as e:
                say(f"backstop: the report {report_path(record)} could not be written: {e}")
