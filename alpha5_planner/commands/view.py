"""``alpha5 view``: the arm, a scene and a plan in meshcat, or a standalone HTML page of them."""

from __future__ import annotations

import time

from ._common import add_deg_flag, add_q_argument, fmt_q, q_from_args


def add_arguments(parser) -> None:
    parser.add_argument("--scene", metavar="FILE.toml", help="a scene TOML file whose obstacles are drawn (default: no obstacles)")
    motion = parser.add_mutually_exclusive_group()
    motion.add_argument("--path", metavar="PLAN.json", help="a plan file (alpha5 plan --out) whose path is animated, with the end-effector trace")
    motion.add_argument(
        "--trajectory", metavar="TRAJ.csv",
        help="a trajectory CSV (t,base,...,v_wrist; seconds, radians) animated in real time; a pick's task CSV "
        "(alpha5 pick --trajectory-out, with its jaws column) moves the jaws too",
    )
    motion.add_argument(
        "--recording", metavar="RUN.csv",
        help="a recorded run (t,cmd_base,...,meas_base,...): the measured arm, the commanded arm translucent, "
        "obstacles moving as the scene's velocities say; a pick's recording (alpha5 pick --record) moves the jaws as measured",
    )
    motion.add_argument(
        "--pick", metavar="PICK.json",
        help="a planned pick (alpha5 pick --out): the arm through every phase, the fish lying until the jaws close on "
        "it, carried, let go over the drop; the finger at the task's jaw opening",
    )
    parser.add_argument("--html", metavar="OUT.html", help="write a standalone HTML page (no server) and exit, instead of opening the viewer")
    add_q_argument(parser, "--q", "the configuration shown (default: the start of the motion, else 5 90 125 0 deg)", required=False)
    add_deg_flag(parser)
    parser.add_argument(
        "--distances", action="store_true",
        help="draw the witness points and nearest-point segments between the arm and the obstacles at the shown configuration",
    )
    parser.add_argument(
        "--max-distance", type=float, default=None, metavar="M",
        help="with --distances: only pairs closer than this many metres (default: every pair)",
    )
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stretch the animation to this many seconds (default: the motion's own timing)")
    parser.add_argument("--fps", type=float, default=30.0, help="animation frames per second (default 30)")
    parser.add_argument("--no-trace", action="store_true", help="do not draw the end-effector trace of the animation")
    parser.add_argument("--open", action="store_true", help="open the live viewer in the default web browser")
    parser.add_argument(
        "--hold", type=float, default=None, metavar="S",
        help="keep the live viewer's server running this many seconds, then exit (default: until Ctrl-C)",
    )


def run(args) -> int:
    import numpy as np

    from ..robot import load_robot
    from ..scene import Scene
    from ..viewer import Viewer, ViewerError, load_plan_path

    if args.fps <= 0 or not np.isfinite(args.fps):
        raise ViewerError(f"--fps must be a positive number, got {args.fps}")
    if args.duration is not None and not (args.duration > 0):
        raise ViewerError(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.hold is not None and args.hold < 0:
        raise ViewerError(f"--hold must be a number of seconds >= 0, got {args.hold}")
    if args.max_distance is not None and not args.distances:
        raise ViewerError("--max-distance needs --distances")
    from ._common import check_output, refuse_overwriting_inputs

    check_output(args.html, "--html")
    refuse_overwriting_inputs({"--html": args.html}, {"--path": args.path, "--trajectory": args.trajectory,
                                                      "--recording": args.recording}, args.scene)
    q = q_from_args(args.q, args.deg, "--q")
    robot = load_robot()
    scene = Scene.from_toml(args.scene) if args.scene else Scene(name="no obstacles")
    motion = None
    task_csv = False
    picked = None
    if args.pick:
        from ..exceptions import TrajectoryError
        from ..task.pick import load_pick

        try:
            import json as _json

            from ..task.pick import pick_scene

            picked = load_pick(args.pick, scene=scene)  # a readable, successful pick file, or TrajectoryError
            scene = pick_scene(scene, _json.loads(open(args.pick, encoding="utf-8").read()))
        except TrajectoryError as e:
            raise ViewerError(str(e)) from None
        note = scene_note(args.pick, args.scene, scene)
        if note:
            print(f"note: {note}")
    elif args.path:
        motion = load_plan_path(args.path)  # planning.check_plan_file: readable UTF-8 JSON with an (N, 4) path
        note = scene_note(args.path, args.scene, scene)
        if note:
            print(f"note: {note}")
    elif args.trajectory:
        from ..trajectory import Trajectory
        from ..viewer.animation import is_task_csv

        task_csv = is_task_csv(args.trajectory)
        if not task_csv:
            motion = Trajectory.from_csv(args.trajectory)
    if q is not None:
        robot.check_q(q)
    viewer = Viewer(robot, scene, server=args.html is None)
    try:
        trace = None if args.no_trace else "ee"
        anim = None
        if args.recording:
            anim = viewer.animate_recording(args.recording, fps=args.fps, duration=args.duration, trace=trace)
        elif picked is not None:
            from ..viewer.pick import animate_pick

            anim = animate_pick(viewer, picked, fps=args.fps, trace=None if args.no_trace else "jaw_tip")
        elif task_csv:
            anim = viewer.animate_task_csv(args.trajectory, fps=args.fps, duration=args.duration, trace=trace)
        elif motion is not None:
            anim = viewer.animate(motion, fps=args.fps, duration=args.duration, trace=trace)
        if q is not None:
            viewer.set_configuration(q)
        if args.distances:
            D = viewer.show_distances(viewer.q, max_distance=args.max_distance)
            rows = [k for k, p in enumerate(D.pairs) if p.kind == "obstacle"]
            if rows:
                k = min(rows, key=lambda i: D.distance[i])
                print(f"closest obstacle pair at {fmt_q(viewer.q, args.deg)}: {D.pairs[k].arm_name} - "
                      f"{D.pairs[k].other_name} {D.distance[k] * 1000:.1f} mm")
        shown = f"{len(scene)} obstacle(s)"
        n_fish, has_drop = len(getattr(scene, "fish", ()) or ()), getattr(scene, "drop", None) is not None
        if n_fish or has_drop:
            shown += f", {n_fish} fish" + (" and the drop point" if has_drop else "")
        if anim is not None:
            shown += f", an animation of {anim.duration:.1f} s ({len(anim.times)} frames)"
        if args.html:
            out = viewer.save_html(args.html)
            print(f"wrote {out} ({shown}); open it in a browser")
            return 0
        print(f"showing the arm, {shown}")
        if args.open:
            viewer.open()
        if args.hold is not None:
            time.sleep(args.hold)
        else:
            print("press Ctrl-C to stop the viewer")
            while True:
                time.sleep(1.0)
    finally:
        viewer.close()
    return 0


def scene_note(plan_file, scene_path, scene) -> str:
    """What to tell about a plan shown in another scene than the one it was planned in ("" when
    they agree or the plan records none): the plan file's ``scene`` (``alpha5 plan --out``: the
    file's path and sha256; ``PlanResult.to_json()``: its obstacles' digest) against the shown one."""
    import json

    try:
        doc = json.loads(open(plan_file, encoding="utf-8").read())
    except (OSError, ValueError):
        return ""
    rec = doc.get("scene", "absent") if isinstance(doc, dict) else "absent"
    shown = f"the scene shown ({scene_path})" if scene_path else "the scene shown (no obstacles)"
    if rec == "absent":
        return ""
    if rec is None:
        return "" if len(scene) == 0 else f"{plan_file} was planned in free space, not in {shown}"
    if not isinstance(rec, dict):
        return ""
    if "sha256" in rec and scene_path is not None:
        from ..execution import scene_fingerprint

        if scene_fingerprint(scene_path)["sha256"] == rec["sha256"]:
            return ""
    if "obstacles_sha256" in rec and rec["obstacles_sha256"] == scene.obstacles_sha256():
        return ""
    where = rec.get("path") or f"a scene with other obstacles (sha256 {str(rec.get('obstacles_sha256'))[:12]}...)"
    return f"{plan_file} was planned in {where}, not in {shown}: its clearances are not the ones seen here"
