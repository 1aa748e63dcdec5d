"""The arm's own backstop for the commands that move it (``replay``, ``pick``, ``react``, ``teleop``).

Three calls, in this order::

    add_backstop_arguments(parser)                       # --no-backstop, --backstop-scene, ...
    choice = choose(args, robot, scene, path, say=print) # before the port opens; None: off or nothing to send
    with installed(transport, choice, record, say=print) as watch:   # sends, reads back, refuses
        stream(..., watch=watch)                         # the arm's collision flag stops the stream

``pick`` chooses over its whole task with :func:`choose_pick` (the picked fish left out); ``react``
and ``teleop``, whose motion is not known in advance, with :func:`choose_reach` (every static
obstacle within the arm's reach; moving ones are never covered) and poll the flag through the
tick loop's :class:`~alpha5_planner.bridge.session.TickGuard` (``watch=``).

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


#: ``choose_reach``: obstacles within this of the arm at its start [m] are within its reach (it
#: reaches about 0.42 m from its base axis, and its base is part of the arm), plus ``--backstop-near``.
REACH_NEAR = 0.5


def add_backstop_arguments(parser, *, reach: bool = False) -> None:
    """``reach``: the command's motion is not known in advance (react, teleop): see :func:`choose_reach`."""
    g = parser.add_argument_group("the arm's own backstop (its keep-out volumes)")
    what = ("every static obstacle of the scene within the arm's reach (moving obstacles are never covered: the "
            "volumes stay where they are sent)" if reach else "every obstacle of the scene the motion comes near")
    g.add_argument("--no-backstop", action="store_true",
                   help=f"do not send the arm its keep-out volumes (by default up to 4 boxes and 4 cylinders covering "
                   f"{what} are sent, read back, and the arm's collision flag stops the run; the run says when this is off)")
    g.add_argument("--backstop-scene", metavar="FILE.toml",
                   help="the obstacles the arm's own controller keeps out of (default: --scene)")
    g.add_argument("--backstop-near", type=float, default=0.05, metavar="M",
                   help=(f"cover every static obstacle within {REACH_NEAR:g} + M metres of the arm at its start "
                         "(default 0.05)" if reach else
                         "cover every obstacle the motion comes within M metres of (default 0.05)"))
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
    if _with_vehicle(args, say):  # replay --vehicle too, as pick and react
        return None
    if args.backstop_scene or scene_path:
        scene = Scene.from_toml(args.backstop_scene or scene_path)
    if scene is None:
        say("backstop: no scene, so no keep-out volumes to send (give --scene or --backstop-scene)")
        return None
    return _chosen(args, robot, scene, path, say=say, near=args.backstop_near)


def _chosen(args, robot, scene, path, *, say, near):
    from ..collision.backstop import choose_backstop
    from ..exceptions import BackstopError

    choice = choose_backstop(robot, scene, np.asarray(path), near=near)
    say(f"backstop: {choice.summary()}")
    for v in choice.volumes:
        say(f"  {v.describe()}")
    if choice.uncovered and not args.backstop_partial:
        raise BackstopError("the arm's backstop cannot cover " + ", ".join(choice.uncovered)
                            + " with 4 boxes and 4 cylinders; --backstop-partial moves anyway")
    if not choice.volumes:
        return None
    return choice


def _with_vehicle(args, say) -> bool:
    """``--vehicle``: the volumes are fixed in the arm's base frame where they are sent, and the
    vehicle moves that frame through the tank: none are sent (the run says so)."""
    if getattr(args, "vehicle", None) is None or args.no_backstop:
        return False
    say("backstop: not sent with --vehicle: the arm's keep-out volumes stay fixed in its base frame while the vehicle "
        "moves it through the tank; the host's guards (the vehicle's pose, the drift box) keep it clear")
    return True


def choose_pick(args, robot, scene, result, *, say=print):
    """The volumes for a whole pick task (``result``: a successful PickResult): one choice over every
    arm phase, the fish being picked left out (the open jaws straddle it, then carry it: a volume
    round it would stop the grasp), every other fish of the scene an obstacle covered like the rest."""
    from ..scene import Scene
    from ..task.jaws import scene_without
    from ..task.pick import task_scene

    if args.no_backstop:
        return choose(args, robot, None, None, say=say)
    if _with_vehicle(args, say):
        return None
    base = Scene.from_toml(args.backstop_scene) if args.backstop_scene else (scene if scene is not None else Scene())
    say(f"backstop: over the whole task ({len(result.phases)} phases), the fish {result.fish.name!r} being picked "
        "left out, every other fish covered")
    return _chosen(args, robot, scene_without(task_scene(base, result.fish), result.fish.name),
                   np.asarray(result.trajectory.q)[:, :4], say=say, near=args.backstop_near)


def choose_reach(args, robot, scene, qs, *, say=print, targets: bool = False):
    """The volumes for a motion not known in advance (react, teleop): every STATIC obstacle within
    :data:`REACH_NEAR` + ``--backstop-near`` of the arm at ``qs`` (its start, and the goal of react:
    the volumes are kept clear of the straight joint-space line between them). Moving obstacles are
    never covered (a volume stays where it was sent); the host's filter keeps the arm clear of them.
    ``targets``: the scene's [[fish]] are targets the jaws close on (teleop): not covered either."""
    from ..scene import Scene

    if args.no_backstop:
        return choose(args, robot, None, None, say=say)
    if _with_vehicle(args, say):
        return None
    if args.backstop_scene:
        scene = Scene.from_toml(args.backstop_scene)
    moving = [o.name for o in scene if o.moving]
    if moving:
        say(f"backstop: the moving obstacle(s) {', '.join(moving)} are NOT covered (the arm's volumes are fixed; "
            "only the host's filter keeps the arm clear of them)")
    fish = set()
    if targets:
        from ..task import scene_fish

        fish = {f.name for f in scene_fish(scene)} & {o.name for o in scene}
        if fish:
            say(f"backstop: the fish {', '.join(sorted(fish))} are targets the jaws may close on: NOT covered")
    static = Scene([o for o in scene if not o.moving and o.name not in fish], name=scene.name)
    say(f"backstop: no path is known in advance: every static obstacle within {REACH_NEAR + args.backstop_near:g} m "
        "of the arm at its start (its reach) is covered")
    return _chosen(args, robot, static, np.atleast_2d(np.asarray(qs, dtype=float)), say=say,
                   near=REACH_NEAR + args.backstop_near)


def backstop_starter(choice, record=None, *, say=print):
    """For ``task.pick_replay.replay_task(backstop=...)`` (which imports nothing above it): a
    function ``(transport, stop)`` giving :func:`installed`'s context manager, or None for no choice."""
    if choice is None:
        return None
    return lambda transport, stop: installed(transport, choice, record, say=say, stop=stop)


def hold(session):
    """A stop for :func:`installed`: hold and standby once, if the session moved the arm."""
    def stop():
        if session is not None and session.moved and session.guard is not None and not session.guard.stopped:
            session.guard.stop()
    return stop


def _flag_behind(backstop, e):
    """Another guard stopped the run (tracking, feedback) while the arm held at a volume: the
    ArmCollisionError naming the flag, or None. The flag is asked for every few ticks, so a joint
    held at a volume may trip the tracking guard first."""
    from ..exceptions import Alpha5Error, ArmCollisionError

    if isinstance(e, ArmCollisionError) or not isinstance(e, Alpha5Error):
        return None
    try:
        rep = backstop.check_now(timeout=0.1)
    except Exception:  # noqa: BLE001 - the port is gone: the original error stands
        return None
    if not rep.raised:
        return None
    return ArmCollisionError(f"{e}; the arm had raised its collision flag: {rep.describe()}")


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
def installed(transport, choice, record=None, *, say=print, stop=None):
    """Install ``choice`` on the arm (None: nothing) and yield the watch for ``stream(watch=...)``.

    ``stop()``: called when the run inside raises, BEFORE the old volumes are written back (the arm
    held still while it still holds its volumes: see :func:`hold`)."""
    from ..bridge.keepout import install_backstop

    if choice is None:
        yield None
        return
    boxes, cylinders = keepout_volumes(choice)
    backstop = None
    try:
        with install_backstop(transport, boxes, cylinders) as backstop:
            say(f"backstop: {len(boxes)} box(es) and {len(cylinders)} cylinder(s) sent and read back from the arm")
            try:
                yield backstop.watch
            except BaseException as e:
                if stop is not None:
                    try:
                        stop()
                    except Exception:  # noqa: BLE001 - the restore and the caller's own stop still follow
                        pass
                flagged = _flag_behind(backstop, e)
                if flagged is not None:
                    raise flagged from e
                raise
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
